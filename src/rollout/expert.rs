//! The scripted expert: a privileged policy that reads the sim state and performs a rim
//! grasp of the target bowl, then places it on the plate (recipe in `assets/README.md`).
//!
//! It emits ordinary 7-D delta actions, so the physics (friction on the finger pads) is the
//! only reason a grasp holds.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use crate::sim::controller::rotation_error;
use crate::sim::{Action, MAX_DPOS_M, MAX_DROT_RAD, Sim};

/// Grasp point relative to the bowl origin: wall centre line 35 mm up, on the −y side.
pub const GRASP_OFFSET_M: [f64; 3] = [0.0, -0.0483, 0.035];
/// Pre-grasp height above the grasp point.
const PREGRASP_UP_M: f64 = 0.085;
/// Lift above the grasp point.
const LIFT_UP_M: f64 = 0.15;
/// Lowest TCP height while carrying.
const MIN_CARRY_Z_M: f64 = 1.10;
/// Release height of the grasp point above the plate origin.
const RELEASE_ABOVE_PLATE_M: f64 = 0.008 + 0.035 + 0.012;

/// The gripper orientation used throughout: hand z down, fingers along world y.
pub fn grasp_orientation() -> UnitQuaternion<f64> {
    let r = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r))
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Gripper {
    Open,
    Closed,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Segment {
    to_m: Vector3<f64>,
    steps: usize,
    gripper: Gripper,
}

/// Phases whose waypoints depend on the state when they start.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Reach,
    Carry,
    Done,
}

/// The scripted expert for `(On <bowl> <plate>)` tasks.
#[derive(Debug, Clone)]
pub struct ScriptedExpert {
    bowl: usize,
    plate: usize,
    phase: Phase,
    plan: Vec<Segment>,
    seg: usize,
    k: usize,
    from_m: Vector3<f64>,
}

fn min_jerk(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

impl ScriptedExpert {
    /// An expert that moves body `bowl` onto body `plate`.
    pub fn new(bowl: usize, plate: usize) -> Self {
        Self {
            bowl,
            plate,
            phase: Phase::Reach,
            plan: Vec::new(),
            seg: 0,
            k: 0,
            from_m: Vector3::zeros(),
        }
    }

    fn plan_reach(&mut self, sim: &Sim) {
        let g = sim.body_pos_m(self.bowl) + Vector3::from(GRASP_OFFSET_M);
        let tcp = sim.tool_pos_m();
        let pre = g + Vector3::new(0.0, 0.0, PREGRASP_UP_M);
        let safe_z = tcp.z.max(pre.z);
        self.plan = vec![
            Segment {
                to_m: Vector3::new(tcp.x, tcp.y, safe_z),
                steps: if safe_z > tcp.z + 0.01 { 10 } else { 1 },
                gripper: Gripper::Open,
            },
            Segment {
                to_m: Vector3::new(pre.x, pre.y, safe_z),
                steps: 30,
                gripper: Gripper::Open,
            },
            Segment {
                to_m: pre,
                steps: 8,
                gripper: Gripper::Open,
            },
            Segment {
                to_m: g,
                steps: 20,
                gripper: Gripper::Open,
            },
            Segment {
                to_m: g,
                steps: 12,
                gripper: Gripper::Closed,
            },
            Segment {
                to_m: g + Vector3::new(0.0, 0.0, LIFT_UP_M),
                steps: 24,
                gripper: Gripper::Closed,
            },
            Segment {
                to_m: g + Vector3::new(0.0, 0.0, LIFT_UP_M),
                steps: 4,
                gripper: Gripper::Closed,
            },
        ];
        self.from_m = tcp;
    }

    fn plan_carry(&mut self, sim: &Sim) {
        let tcp = sim.tool_pos_m();
        let rel = sim.body_pos_m(self.bowl) - tcp;
        let plate = sim.body_pos_m(self.plate);
        let carry_z = tcp.z.max(MIN_CARRY_Z_M);
        let over = Vector3::new(plate.x - rel.x, plate.y - rel.y, carry_z);
        let release_z = plate.z + RELEASE_ABOVE_PLATE_M;
        let down = Vector3::new(over.x, over.y, release_z);
        self.plan = vec![
            Segment {
                to_m: Vector3::new(tcp.x, tcp.y, carry_z),
                steps: if carry_z > tcp.z + 0.01 { 8 } else { 1 },
                gripper: Gripper::Closed,
            },
            Segment {
                to_m: over,
                steps: 30,
                gripper: Gripper::Closed,
            },
            Segment {
                to_m: down,
                steps: 20,
                gripper: Gripper::Closed,
            },
            Segment {
                to_m: down,
                steps: 10,
                gripper: Gripper::Open,
            },
            Segment {
                to_m: down + Vector3::new(0.0, 0.0, 0.10),
                steps: 16,
                gripper: Gripper::Open,
            },
        ];
        self.from_m = tcp;
    }

    /// Next action given the current state.
    pub fn act(&mut self, sim: &Sim) -> Action {
        if self.plan.is_empty() || self.seg >= self.plan.len() {
            match self.phase {
                Phase::Reach if self.plan.is_empty() => self.plan_reach(sim),
                Phase::Reach => {
                    self.phase = Phase::Carry;
                    self.plan_carry(sim);
                }
                Phase::Carry => {
                    self.phase = Phase::Done;
                }
                Phase::Done => {}
            }
            self.seg = 0;
            self.k = 0;
        }
        let (target, gripper) = match self.plan.get(self.seg) {
            Some(seg) if self.phase != Phase::Done => {
                self.k += 1;
                let s = min_jerk(self.k as f64 / seg.steps.max(1) as f64);
                let target = self.from_m + (seg.to_m - self.from_m) * s;
                let gripper = seg.gripper;
                if self.k >= seg.steps {
                    self.from_m = seg.to_m;
                    self.seg += 1;
                    self.k = 0;
                }
                (target, gripper)
            }
            _ => (sim.tool_pos_m(), Gripper::Open),
        };
        let dpos = (target - sim.tool_pos_m()) / MAX_DPOS_M;
        let drot = rotation_error(&grasp_orientation(), &sim.tool_quat()) / MAX_DROT_RAD;
        let g = match gripper {
            Gripper::Open => -1.0,
            Gripper::Closed => 1.0,
        };
        [
            dpos.x.clamp(-1.0, 1.0),
            dpos.y.clamp(-1.0, 1.0),
            dpos.z.clamp(-1.0, 1.0),
            drot.x.clamp(-1.0, 1.0),
            drot.y.clamp(-1.0, 1.0),
            drot.z.clamp(-1.0, 1.0),
            g,
        ]
    }

    /// Whether the script has run out (the episode then times out unless it succeeded).
    pub fn finished(&self) -> bool {
        self.phase == Phase::Done
    }
}
