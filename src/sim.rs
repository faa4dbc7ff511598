//! MuJoCo simulation of a composed scene: the arm (the bundled Panda, or one made from a URDF
//! by `crate::robot`), its controller and the objects. The arm is found by the names in an
//! [`ArmSpec`].
//!
//! Actions follow LIBERO: 7-D `[Δpos (3), Δaxis-angle (3), gripper]` at 20 Hz, where ±1
//! maps to ±0.05 m and ±0.5 rad, and the gripper input is −1 open, +1 close. Each action
//! runs as 25 physics substeps of 2 ms; every substep the DLS controller updates the arm's
//! joint-position targets toward the commanded tool pose.

#![warn(missing_docs)]

pub mod controller;
mod drive;
pub mod osc;

use std::sync::Arc;

use mujoco_rs::mujoco_c::mjtWarning;
use mujoco_rs::prelude::{MjData, MjModel, MjtObjBase};
use nalgebra::{SMatrix, UnitQuaternion, Vector3};

use controller::{ControllerGains, MAX_ARM_DOF, dls_step, quat_from_mat, rotation_error};

/// Physics substeps per control step.
pub const SUBSTEPS: usize = 25;
/// Control rate.
pub const CONTROL_HZ: f64 = 20.0;
/// Tool translation for an action input of 1.
pub const MAX_DPOS_M: f64 = 0.05;
/// Tool rotation for an action input of 1.
pub const MAX_DROT_RAD: f64 = 0.5;
/// Finger opening (per finger) of a fully open gripper.
pub const FINGER_OPEN_M: f64 = 0.04;
/// The Panda's home pose: its initial joints (rad, LIBERO, SPEC §2). The one definition.
pub const PANDA_INIT_QPOS: [f64; 7] = [
    0.0,
    -0.161,
    0.0,
    -2.445,
    0.0,
    2.227,
    std::f64::consts::FRAC_PI_4,
];

/// The dummy action LIBERO sends while objects settle.
pub const SETTLE_ACTION: [f64; 7] = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0];

/// A 7-D action.
pub type Action = [f64; 7];

/// Errors of the simulation layer.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// MuJoCo rejected the scene XML; holds its message.
    #[error("MuJoCo could not load the scene: {0}")]
    Load(String),
    /// The compiled model has no element of this kind and name.
    #[error("the scene has no {kind} named `{name}`")]
    MissingName {
        /// The element kind, e.g. `body` or `joint`.
        kind: &'static str,
        /// The name looked up.
        name: String,
    },
    /// An action component is NaN or infinite.
    #[error("action component {index} is not finite ({value})")]
    NonFiniteAction {
        /// Which of the 7 components.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// MuJoCo reported a bad acceleration or the state went non-finite.
    #[error("the simulation went unstable at t = {time_secs:.3} s: {what}")]
    Unstable {
        /// Simulated time of the step, seconds.
        time_secs: f64,
        /// What was detected.
        what: String,
    },
    /// A joint vector for the arm has the wrong length.
    #[error("the arm has {expected} joints but {got} joint values were given")]
    ArmLength {
        /// The arm's joint count.
        expected: usize,
        /// The values given.
        got: usize,
    },
    /// The arm spec names more joints than the controller handles.
    #[error("the arm has {got} joints; at most {max} are supported")]
    TooManyJoints {
        /// Joints named.
        got: usize,
        /// The limit ([`MAX_ARM_DOF`]).
        max: usize,
    },
    /// A full state vector has the wrong length.
    #[error("a state has {got} values, but the model needs 1 + nq + nv = {expected}")]
    StateLength {
        /// 1 + nq + nv.
        expected: usize,
        /// The values given.
        got: usize,
    },
    /// The body was expected to have a free joint (a movable object) but has none.
    #[error("body `{name}` has no free joint")]
    NotFree {
        /// The body's name.
        name: String,
    },
}

/// The names by which [`Sim`] finds the arm in a compiled model, and its home pose.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmSpec {
    /// Arm joints, base to flange (at most [`MAX_ARM_DOF`]).
    pub joints: Vec<String>,
    /// The position actuator of each arm joint, in the same order.
    pub actuators: Vec<String>,
    /// The two finger slide joints; each one's position is that finger's opening in metres.
    pub fingers: [String; 2],
    /// The gripper actuator: control = commanded opening per finger, in `[0, finger_open_m]`.
    pub gripper_actuator: String,
    /// The tool centre point site.
    pub tool_site: String,
    /// Per-finger opening of a fully open gripper, metres.
    pub finger_open_m: f64,
    /// Arm joints of the home pose, radians (one per joint).
    pub home_qpos: Vec<f64>,
    /// How the arm is driven.
    pub control: ArmControl,
}

/// How [`Sim`] drives the arm.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum ArmControl {
    /// Position actuators on the arm joints, targets from damped-least-squares IK each
    /// substep; one gripper actuator commanded in metres of opening.
    #[default]
    JointPosition,
    /// Torque motors on the arm joints driven by robosuite's OSC_POSE ([`osc`]), and two
    /// finger position actuators driven by the Panda gripper's integrated command.
    Osc {
        /// The second finger actuator (the first is `gripper_actuator`).
        second_gripper_actuator: String,
    },
}

impl ArmSpec {
    /// The bundled MJCF Panda (`assets/robot/panda.xml`).
    pub fn panda() -> Self {
        Self {
            joints: (1..=7).map(|i| format!("panda_joint{i}")).collect(),
            actuators: (1..=7).map(|i| format!("panda_act{i}")).collect(),
            fingers: [
                "panda_finger_joint1".to_string(),
                "panda_finger_joint2".to_string(),
            ],
            gripper_actuator: "panda_gripper".to_string(),
            tool_site: "panda_grip_site".to_string(),
            finger_open_m: FINGER_OPEN_M,
            home_qpos: PANDA_INIT_QPOS.to_vec(),
            control: ArmControl::JointPosition,
        }
    }

    /// Number of arm joints.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }
}

impl Default for ArmSpec {
    fn default() -> Self {
        Self::panda()
    }
}

/// Indices of the arm in the compiled model; entries past `dof` are unused.
#[derive(Debug, Clone)]
struct ArmIndex {
    dof: usize,
    joint: [usize; MAX_ARM_DOF],
    qpos_adr: [usize; MAX_ARM_DOF],
    dof_adr: [usize; MAX_ARM_DOF],
    actuator: [usize; MAX_ARM_DOF],
    gripper_actuator: usize,
    finger_qpos_adr: [usize; 2],
    grip_site: usize,
    finger_open_m: f64,
    /// The second finger actuator of an OSC-driven gripper.
    second_gripper_actuator: Option<usize>,
}

impl ArmIndex {
    fn resolve(model: &MjModel, spec: &ArmSpec) -> Result<Self, SimError> {
        let dof = spec.dof();
        if dof > MAX_ARM_DOF {
            return Err(SimError::TooManyJoints {
                got: dof,
                max: MAX_ARM_DOF,
            });
        }
        if spec.actuators.len() != dof {
            return Err(SimError::ArmLength {
                expected: dof,
                got: spec.actuators.len(),
            });
        }
        let mut joint_ids = [0; MAX_ARM_DOF];
        let mut qpos_adr = [0; MAX_ARM_DOF];
        let mut dof_adr = [0; MAX_ARM_DOF];
        let mut actuator = [0; MAX_ARM_DOF];
        for i in 0..dof {
            let joint = id_of(model, MjtObjBase::mjOBJ_JOINT, "joint", &spec.joints[i])?;
            joint_ids[i] = joint;
            qpos_adr[i] = model.jnt_qposadr()[joint] as usize;
            dof_adr[i] = model.jnt_dofadr()[joint] as usize;
            actuator[i] = id_of(
                model,
                MjtObjBase::mjOBJ_ACTUATOR,
                "actuator",
                &spec.actuators[i],
            )?;
        }
        let mut finger_qpos_adr = [0; 2];
        for (adr, name) in finger_qpos_adr.iter_mut().zip(&spec.fingers) {
            let joint = id_of(model, MjtObjBase::mjOBJ_JOINT, "joint", name)?;
            *adr = model.jnt_qposadr()[joint] as usize;
        }
        Ok(Self {
            dof,
            joint: joint_ids,
            qpos_adr,
            dof_adr,
            actuator,
            gripper_actuator: id_of(
                model,
                MjtObjBase::mjOBJ_ACTUATOR,
                "actuator",
                &spec.gripper_actuator,
            )?,
            finger_qpos_adr,
            grip_site: id_of(model, MjtObjBase::mjOBJ_SITE, "site", &spec.tool_site)?,
            finger_open_m: spec.finger_open_m,
            second_gripper_actuator: match &spec.control {
                ArmControl::JointPosition => None,
                ArmControl::Osc {
                    second_gripper_actuator,
                } => Some(id_of(
                    model,
                    MjtObjBase::mjOBJ_ACTUATOR,
                    "actuator",
                    second_gripper_actuator,
                )?),
            },
        })
    }
}

/// A running simulation.
pub struct Sim {
    data: MjData<Arc<MjModel>>,
    arm: ArmIndex,
    gains: ControllerGains,
    /// Commanded tool pose in the world frame.
    target_pos_m: Vector3<f64>,
    target_quat: UnitQuaternion<f64>,
    gripper_ctrl_m: f64,
    bad_qacc_count: i32,
    /// Wall time spent inside `mj_step`, for benchmarks.
    step_secs: f64,
    /// The OSC drive, for [`ArmControl::Osc`] arms.
    osc: Option<OscDrive>,
}

/// An OSC-driven arm's controller state and its gripper's integrated command.
#[derive(Debug, Clone)]
struct OscDrive {
    osc: osc::Osc,
    gripper: [f64; 2],
}

impl std::fmt::Debug for Sim {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sim")
            .field("time_secs", &self.time_secs())
            .finish_non_exhaustive()
    }
}

fn id_of(
    model: &MjModel,
    kind: MjtObjBase,
    kind_name: &'static str,
    name: &str,
) -> Result<usize, SimError> {
    model
        .name_to_id(kind, name)
        .ok_or_else(|| SimError::MissingName {
            kind: kind_name,
            name: name.to_string(),
        })
}

impl Sim {
    /// Compiles an MJCF string and resolves the arm.
    pub fn from_xml(xml: &str) -> Result<Self, SimError> {
        let model = MjModel::from_xml_string(xml).map_err(|e| SimError::Load(e.to_string()))?;
        Self::from_model(Arc::new(model))
    }

    /// Wraps an already compiled model holding the bundled Panda.
    pub fn from_model(model: Arc<MjModel>) -> Result<Self, SimError> {
        Self::from_model_with(model, &ArmSpec::panda())
    }

    /// Wraps a compiled model whose arm `spec` names, and puts the arm at its home pose.
    pub fn from_model_with(model: Arc<MjModel>, spec: &ArmSpec) -> Result<Self, SimError> {
        let arm = ArmIndex::resolve(&model, spec)?;
        let data = MjData::new(model);
        let mut sim = Self {
            data,
            gripper_ctrl_m: arm.finger_open_m,
            arm,
            gains: ControllerGains::default(),
            target_pos_m: Vector3::zeros(),
            target_quat: UnitQuaternion::identity(),
            bad_qacc_count: 0,
            step_secs: 0.0,
            osc: None,
        };
        sim.set_arm_qpos(&spec.home_qpos)?;
        if sim.arm.second_gripper_actuator.is_some() {
            let home = osc::Joints::from_iterator(
                spec.home_qpos.iter().copied().chain(std::iter::repeat(0.0)),
            );
            sim.osc = Some(OscDrive {
                osc: osc::Osc::new(&sim.osc_state(), home),
                gripper: [0.0; 2],
            });
        }
        Ok(sim)
    }

    /// The compiled model.
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    /// Shared handle to the compiled model.
    pub fn model_arc(&self) -> Arc<MjModel> {
        self.data.model_clone()
    }

    /// Raw MuJoCo data, for rendering and inspection.
    pub fn data(&self) -> &MjData<Arc<MjModel>> {
        &self.data
    }

    /// Mutable raw data (renderers sync from it).
    pub fn data_mut(&mut self) -> &mut MjData<Arc<MjModel>> {
        &mut self.data
    }

    /// Simulated time.
    pub fn time_secs(&self) -> f64 {
        self.data.time()
    }

    /// Sets the arm joints, zeroes velocities, opens the gripper and holds that pose.
    pub fn set_arm_qpos(&mut self, qpos: &[f64]) -> Result<(), SimError> {
        let arm = self.arm.clone();
        if qpos.len() != arm.dof {
            return Err(SimError::ArmLength {
                expected: arm.dof,
                got: qpos.len(),
            });
        }
        {
            let q = self.data.qpos_mut();
            for i in 0..arm.dof {
                q[arm.qpos_adr[i]] = qpos[i];
            }
            for adr in arm.finger_qpos_adr {
                q[adr] = arm.finger_open_m;
            }
        }
        for i in 0..arm.dof {
            self.data.qvel_mut()[arm.dof_adr[i]] = 0.0;
        }
        if arm.second_gripper_actuator.is_none() {
            let ctrl = self.data.ctrl_mut();
            for i in 0..arm.dof {
                ctrl[arm.actuator[i]] = qpos[i];
            }
            ctrl[arm.gripper_actuator] = arm.finger_open_m;
        }
        self.gripper_ctrl_m = arm.finger_open_m;
        self.data.forward();
        self.target_pos_m = self.tool_pos_m();
        self.target_quat = self.tool_quat();
        Ok(())
    }

    /// Number of arm joints.
    pub fn arm_dof(&self) -> usize {
        self.arm.dof
    }

    /// Arm joint positions (one per joint, base to flange).
    pub fn arm_qpos(&self) -> Vec<f64> {
        let q = self.data.qpos();
        (0..self.arm.dof).map(|i| q[self.arm.qpos_adr[i]]).collect()
    }

    /// Per-finger opening of a fully open gripper, metres.
    pub fn finger_open_m(&self) -> f64 {
        self.arm.finger_open_m
    }

    /// Finger joint positions (per-finger opening).
    pub fn finger_qpos(&self) -> [f64; 2] {
        let q = self.data.qpos();
        [
            q[self.arm.finger_qpos_adr[0]],
            q[self.arm.finger_qpos_adr[1]],
        ]
    }

    /// Tool centre point in the world frame.
    pub fn tool_pos_m(&self) -> Vector3<f64> {
        let p = self.data.site_xpos()[self.arm.grip_site];
        Vector3::new(p[0], p[1], p[2])
    }

    /// Tool orientation in the world frame.
    pub fn tool_quat(&self) -> UnitQuaternion<f64> {
        quat_from_mat(&self.data.site_xmat()[self.arm.grip_site])
    }

    /// The 8-float proprio state: tool pos (3), tool axis-angle (3), finger qpos (2).
    pub fn proprio(&self) -> [f32; 8] {
        let p = self.tool_pos_m();
        let aa = controller::axis_angle(&self.tool_quat());
        let f = self.finger_qpos();
        [
            p.x as f32,
            p.y as f32,
            p.z as f32,
            aa.x as f32,
            aa.y as f32,
            aa.z as f32,
            f[0] as f32,
            f[1] as f32,
        ]
    }

    /// Id of a named body.
    pub fn body_id(&self, name: &str) -> Result<usize, SimError> {
        id_of(self.model(), MjtObjBase::mjOBJ_BODY, "body", name)
    }

    /// Id of a named site.
    pub fn site_id(&self, name: &str) -> Result<usize, SimError> {
        id_of(self.model(), MjtObjBase::mjOBJ_SITE, "site", name)
    }

    /// Id of a named joint.
    pub fn joint_id(&self, name: &str) -> Result<usize, SimError> {
        id_of(self.model(), MjtObjBase::mjOBJ_JOINT, "joint", name)
    }

    /// World position of a body frame.
    pub fn body_pos_m(&self, body: usize) -> Vector3<f64> {
        let p = self.data.xpos()[body];
        Vector3::new(p[0], p[1], p[2])
    }

    /// World orientation of a body frame.
    pub fn body_quat(&self, body: usize) -> UnitQuaternion<f64> {
        let q = self.data.xquat()[body];
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]))
    }

    /// World position of a site.
    pub fn site_pos_m(&self, site: usize) -> Vector3<f64> {
        let p = self.data.site_xpos()[site];
        Vector3::new(p[0], p[1], p[2])
    }

    /// World orientation of a site.
    pub fn site_quat(&self, site: usize) -> UnitQuaternion<f64> {
        quat_from_mat(&self.data.site_xmat()[site])
    }

    /// Half sizes of a site.
    pub fn site_size_m(&self, site: usize) -> Vector3<f64> {
        let s = self.model().site_size()[site];
        Vector3::new(s[0], s[1], s[2])
    }

    /// The body a site is attached to.
    pub fn site_body(&self, site: usize) -> usize {
        self.model().site_bodyid()[site] as usize
    }

    /// The world-child ancestor of a body (the object or fixture it belongs to).
    pub fn root_body(&self, body: usize) -> usize {
        self.model().body_rootid()[body] as usize
    }

    /// Position of a scalar joint (slide or hinge).
    pub fn joint_qpos(&self, joint: usize) -> f64 {
        self.data.qpos()[self.model().jnt_qposadr()[joint] as usize]
    }

    /// Sets a scalar joint's position.
    pub fn set_joint_qpos(&mut self, joint: usize, value: f64) {
        let adr = self.model().jnt_qposadr()[joint] as usize;
        self.data.qpos_mut()[adr] = value;
    }

    /// Places a free body and zeroes its velocity.
    pub fn set_free_pose(
        &mut self,
        body: usize,
        pos_m: &Vector3<f64>,
        quat: &UnitQuaternion<f64>,
    ) -> Result<(), SimError> {
        let model = self.model();
        let jnt = model.body_jntadr()[body];
        if jnt < 0 || model.jnt_type()[jnt as usize] != mujoco_rs::prelude::MjtJoint::mjJNT_FREE {
            let name = model
                .id_to_name(MjtObjBase::mjOBJ_BODY, body)
                .unwrap_or("?")
                .to_string();
            return Err(SimError::NotFree { name });
        }
        let qadr = model.jnt_qposadr()[jnt as usize] as usize;
        let dadr = model.jnt_dofadr()[jnt as usize] as usize;
        let q = quat.quaternion();
        let qpos = self.data.qpos_mut();
        qpos[qadr..qadr + 3].copy_from_slice(&[pos_m.x, pos_m.y, pos_m.z]);
        qpos[qadr + 3..qadr + 7].copy_from_slice(&[q.w, q.i, q.j, q.k]);
        self.data.qvel_mut()[dadr..dadr + 6].fill(0.0);
        Ok(())
    }

    /// Recomputes positions and contacts after a state edit.
    pub fn forward(&mut self) {
        self.data.forward();
    }

    /// Whether any geom of `root_a`'s tree touches any geom of `root_b`'s tree.
    pub fn roots_in_contact(&self, root_a: usize, root_b: usize) -> bool {
        let model = self.model();
        let body_of = model.geom_bodyid();
        let root_of = model.body_rootid();
        self.data.contact().iter().any(|c| {
            let ra = root_of[body_of[c.geom[0] as usize] as usize] as usize;
            let rb = root_of[body_of[c.geom[1] as usize] as usize] as usize;
            (ra == root_a && rb == root_b) || (ra == root_b && rb == root_a)
        })
    }

    /// Whether any geom of body `body` touches any geom of the tree rooted at `root`.
    pub fn body_touches_root(&self, body: usize, root: usize) -> bool {
        let model = self.model();
        let body_of = model.geom_bodyid();
        let root_of = model.body_rootid();
        self.data.contact().iter().any(|c| {
            let ba = body_of[c.geom[0] as usize] as usize;
            let bb = body_of[c.geom[1] as usize] as usize;
            (ba == body && root_of[bb] as usize == root)
                || (bb == body && root_of[ba] as usize == root)
        })
    }

    /// Runs one 20 Hz control step: 25 substeps tracking the commanded pose.
    pub fn step_action(&mut self, action: &Action) -> Result<(), SimError> {
        for (index, &value) in action.iter().enumerate() {
            if !value.is_finite() {
                return Err(SimError::NonFiniteAction { index, value });
            }
        }
        if self.osc.is_some() {
            return self.step_osc(action);
        }
        let clip = |v: f64| v.clamp(-1.0, 1.0);
        let dpos = Vector3::new(clip(action[0]), clip(action[1]), clip(action[2])) * MAX_DPOS_M;
        let drot = Vector3::new(clip(action[3]), clip(action[4]), clip(action[5])) * MAX_DROT_RAD;
        self.target_pos_m = self.tool_pos_m() + dpos;
        self.target_quat = UnitQuaternion::from_scaled_axis(drot) * self.tool_quat();
        self.gripper_ctrl_m = self.arm.finger_open_m * (1.0 - clip(action[6])) / 2.0;
        for _ in 0..SUBSTEPS {
            self.substep()?;
        }
        Ok(())
    }

    /// Wall time spent inside MuJoCo's `mj_step` by [`Sim::step_action`] so far.
    pub fn mj_step_secs(&self) -> f64 {
        self.step_secs
    }

    /// Runs `n` raw physics steps with the current controls (no controller update).
    pub fn raw_steps(&mut self, n: usize) {
        for _ in 0..n {
            self.data.step();
        }
    }

    /// The arm's columns of the tool site's Jacobian (position rows, rotation rows).
    fn arm_jacobian(&self) -> (SMatrix<f64, 3, MAX_ARM_DOF>, SMatrix<f64, 3, MAX_ARM_DOF>) {
        let (jp, jr) = self.data.jac_site(true, true, self.arm.grip_site);
        let nv = self.model().ffi().nv as usize;
        // Columns past the arm's joint count stay zero: they add exact zeros to JJᵀ and get
        // a zero offset, so a 6-joint arm runs the same fixed-size solve as the 7-joint Panda.
        let mut jac_pos = SMatrix::<f64, 3, MAX_ARM_DOF>::zeros();
        let mut jac_rot = SMatrix::<f64, 3, MAX_ARM_DOF>::zeros();
        for r in 0..3 {
            for (c, &dof) in self.arm.dof_adr[..self.arm.dof].iter().enumerate() {
                jac_pos[(r, c)] = jp[r * nv + dof];
                jac_rot[(r, c)] = jr[r * nv + dof];
            }
        }
        (jac_pos, jac_rot)
    }

    /// Joint ranges of the arm joints (`None`: unlimited), radians or metres.
    pub fn arm_joint_ranges(&self) -> Vec<Option<(f64, f64)>> {
        let model = self.model();
        (0..self.arm.dof)
            .map(|i| {
                let j = self.arm.joint[i];
                let r = model.jnt_range()[j];
                model.jnt_limited()[j].then_some((r[0], r[1]))
            })
            .collect()
    }

    /// How far the tool stays from a pose after at most `steps` kinematic IK steps from the
    /// current joints ([`Sim::ik_step`]; it stops once within 0.1 mm and 1 mrad), run on a
    /// copy of the state: position (m) and rotation (rad) errors. Nothing of this simulation
    /// changes.
    pub fn reach_error(
        &self,
        pos_m: &Vector3<f64>,
        quat: &UnitQuaternion<f64>,
        steps: usize,
    ) -> (f64, f64) {
        let mut scratch = self.clone_state();
        let mut err = (f64::INFINITY, f64::INFINITY);
        for _ in 0..steps {
            err = scratch.ik_step(pos_m, quat);
            if err.0 < 1e-4 && err.1 < 1e-3 {
                break;
            }
        }
        let tool = scratch.tool_pos_m();
        let rot = rotation_error(quat, &scratch.tool_quat());
        if err.0.is_finite() {
            err = ((pos_m - tool).norm(), rot.norm());
        }
        err
    }

    /// One kinematic damped-least-squares step of the arm toward a tool pose: the joints
    /// move by the DLS offset (kept within their ranges) and positions are recomputed;
    /// nothing is simulated. Returns the position (m) and rotation (rad) errors before it.
    pub fn ik_step(&mut self, pos_m: &Vector3<f64>, quat: &UnitQuaternion<f64>) -> (f64, f64) {
        let (jac_pos, jac_rot) = self.arm_jacobian();
        let pos_err = pos_m - self.tool_pos_m();
        let rot_err = rotation_error(quat, &self.tool_quat());
        let dq = dls_step(&jac_pos, &jac_rot, &pos_err, &rot_err, &self.gains);
        let arm = &self.arm;
        let next: [f64; MAX_ARM_DOF] = {
            let model = self.data.model();
            let qpos = self.data.qpos();
            std::array::from_fn(|i| {
                if i >= arm.dof {
                    return 0.0;
                }
                let (j, v) = (arm.joint[i], qpos[arm.qpos_adr[i]] + dq[i]);
                let r = model.jnt_range()[j];
                if model.jnt_limited()[j] {
                    v.clamp(r[0], r[1])
                } else {
                    v
                }
            })
        };
        let q = self.data.qpos_mut();
        for i in 0..arm.dof {
            q[arm.qpos_adr[i]] = next[i];
        }
        self.data.forward();
        (pos_err.norm(), rot_err.norm())
    }

    fn substep(&mut self) -> Result<(), SimError> {
        let (jac_pos, jac_rot) = self.arm_jacobian();
        let pos_err = self.target_pos_m - self.tool_pos_m();
        let rot_err = rotation_error(&self.target_quat, &self.tool_quat());
        let dq = dls_step(&jac_pos, &jac_rot, &pos_err, &rot_err, &self.gains);
        let arm = &self.arm;
        let q: [f64; MAX_ARM_DOF] = {
            let qpos = self.data.qpos();
            std::array::from_fn(|i| {
                if i < arm.dof {
                    qpos[arm.qpos_adr[i]]
                } else {
                    0.0
                }
            })
        };
        let ctrl = self.data.ctrl_mut();
        for i in 0..arm.dof {
            ctrl[arm.actuator[i]] = q[i] + dq[i];
        }
        ctrl[arm.gripper_actuator] = self.gripper_ctrl_m;
        let t = std::time::Instant::now();
        self.data.step();
        self.step_secs += t.elapsed().as_secs_f64();
        self.check_stable()
    }

    fn check_stable(&mut self) -> Result<(), SimError> {
        let bad = self.data.warning()[mjtWarning::mjWARN_BADQACC as usize].number;
        if bad != self.bad_qacc_count {
            self.bad_qacc_count = bad;
            return Err(SimError::Unstable {
                time_secs: self.time_secs(),
                what: "MuJoCo reported a bad acceleration (mjWARN_BADQACC)".to_string(),
            });
        }
        if let Some(i) = self.data.qpos().iter().position(|v| !v.is_finite()) {
            return Err(SimError::Unstable {
                time_secs: self.time_secs(),
                what: format!("qpos[{i}] is not finite"),
            });
        }
        Ok(())
    }

    /// Full physics state (qpos then qvel), for determinism checks and snapshots.
    pub fn state(&self) -> Vec<f64> {
        let mut s = self.data.qpos().to_vec();
        s.extend_from_slice(self.data.qvel());
        s
    }
}
