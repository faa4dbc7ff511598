//! The scripted expert: a privileged policy that reads the sim state and performs a rim
//! grasp of the target bowl, then places it on the plate (recipe in `assets/README.md`).
//!
//! It emits ordinary 7-D delta actions, so the physics (friction on the finger pads) is the
//! only reason a grasp holds.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use crate::sim::controller::rotation_error;
use crate::sim::{Action, MAX_DPOS_M, MAX_DROT_RAD, Sim};

/// Radius of the bowl wall's centre line at the grasp height.
pub const GRASP_RADIUS_M: f64 = 0.0483;
/// Grasp height above the bowl origin.
pub const GRASP_HEIGHT_M: f64 = 0.035;
/// Per-finger opening while approaching (half open keeps the outer finger close to the wall).
const APPROACH_GRIPPER: f64 = 0.0;
/// Pre-grasp height above the grasp point.
const PREGRASP_UP_M: f64 = 0.085;
/// Lift above the grasp point.
const LIFT_UP_M: f64 = 0.15;
/// Lowest TCP height while carrying.
const MIN_CARRY_Z_M: f64 = 1.10;
/// Where the outer finger sits, beyond the grasp radius.
const OUTER_FINGER_M: f64 = 0.03;
/// Farthest comfortable grasp x for a top-down grasp at table height.
const REACH_X_M: f64 = 0.11;
/// Pads reach down to this height above the bowl origin: lower things do not block them.
const PAD_BOTTOM_M: f64 = 0.024;

/// An obstacle for the hand, as a disc in the table plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    /// Centre x in the world frame, metres.
    pub x_m: f64,
    /// Centre y in the world frame, metres.
    pub y_m: f64,
    /// Radius, metres.
    pub radius_m: f64,
}

/// Picks the finger axis whose outer finger lands farthest from every obstacle, with a
/// mild preference for the arm's natural −y axis.
///
/// `drawer_width_axis` (the drawer's width direction toward its roomier side, for a bowl
/// inside a drawer) overrides the search: the fingers then close across the drawer, clear of
/// its front, back and walls.
pub fn choose_axis(
    bowl_xy: [f64; 2],
    obstacles: &[Obstacle],
    drawer_width_axis: Option<Vector3<f64>>,
) -> Vector3<f64> {
    let natural = Vector3::new(0.0, -1.0, 0.0);
    if let Some(w) = drawer_width_axis {
        return Vector3::new(w.x, w.y, 0.0).normalize();
    }
    let mut best = (f64::NEG_INFINITY, natural);
    // Grasps closing along world y are the ones validated (assets/tools/expert_check.py);
    // with the fingers along x the hand meets the wall before the pads straddle it.
    for u in [natural, -natural] {
        let finger = [
            bowl_xy[0] + u.x * (GRASP_RADIUS_M + OUTER_FINGER_M),
            bowl_xy[1] + u.y * (GRASP_RADIUS_M + OUTER_FINGER_M),
        ];
        let clearance = obstacles
            .iter()
            .map(|o| {
                ((finger[0] - o.x_m).powi(2) + (finger[1] - o.y_m).powi(2)).sqrt() - o.radius_m
            })
            .fold(f64::INFINITY, f64::min)
            .min(0.10);
        let turn = u.angle(&natural);
        // Top-down grasps at table height reach only to x ≈ 0.13 (assets/README.md).
        let grasp_x = bowl_xy[0] + u.x * GRASP_RADIUS_M;
        let reach_penalty = 10.0 * (grasp_x - REACH_X_M).max(0.0);
        let score = clearance - 0.01 * turn - reach_penalty;
        if score > best.0 {
            best = (score, u);
        }
    }
    best.1
}
/// Height of the plate's top surface above its origin.
const PLATE_TOP_M: f64 = 0.008;
/// Release height of the grasp point above the plate origin.
const RELEASE_ABOVE_PLATE_M: f64 = PLATE_TOP_M + GRASP_HEIGHT_M + 0.012;

/// Gripper orientation with hand z down and the fingers closing along `axis` (xy unit vector).
///
/// The two fingers are alike, so `axis` and `-axis` give the same grasp: the hand takes the
/// one nearer the arm's natural −y yaw and never turns by π. (An expert that flipped the hand
/// for some inits made its first actions bimodal, which a behaviour-cloned policy averages
/// into a turn that neither mode makes; docs/learned.md.)
pub fn grasp_orientation(axis: &Vector3<f64>) -> UnitQuaternion<f64> {
    let mut y = Vector3::new(axis.x, axis.y, 0.0).normalize();
    if y.y > 0.0 {
        y = -y;
    }
    let z = Vector3::new(0.0, 0.0, -1.0);
    let x = y.cross(&z);
    let r = Matrix3::from_columns(&[x, y, z]);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r))
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Gripper {
    Open,
    HalfOpen,
    Closed,
}

/// How a segment ends.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Until {
    /// The TCP is within this distance of the waypoint (or the step budget ran out).
    Within { tol_m: f64, max_steps: usize },
    /// The fingers have stopped moving, after at least `min_steps` (at most `max_steps`).
    FingersStill { min_steps: usize, max_steps: usize },
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Segment {
    to_m: Vector3<f64>,
    /// Largest commanded step, in action units (1 = [`MAX_DPOS_M`]).
    speed: f64,
    gripper: Gripper,
    until: Until,
    /// Within this distance of the waypoint the gripper already takes its next setting.
    switch_within_m: Option<(f64, Gripper)>,
}

impl Segment {
    fn go(to_m: Vector3<f64>, speed: f64, gripper: Gripper, tol_m: f64) -> Self {
        Self {
            to_m,
            speed,
            gripper,
            until: Until::Within {
                tol_m,
                max_steps: SEGMENT_MAX_STEPS,
            },
            switch_within_m: None,
        }
    }

    /// The same move, with the gripper switching to `next` for the last `within_m` of it: the
    /// decision to grasp or release is then made where the hand is, over several steps, and
    /// not only at the single step of arrival (a cloned policy averages a lone switch away and
    /// waits at the waypoint forever).
    fn switching(mut self, within_m: f64, next: Gripper) -> Self {
        self.switch_within_m = Some((within_m, next));
        self
    }

    fn hold(at_m: Vector3<f64>, gripper: Gripper) -> Self {
        Self {
            to_m: at_m,
            speed: SLOW,
            gripper,
            until: Until::FingersStill {
                min_steps: 4,
                max_steps: 16,
            },
            switch_within_m: None,
        }
    }
}

/// Step budget of a moving segment (it normally ends well before, on arrival).
const SEGMENT_MAX_STEPS: usize = 80;
/// Speeds in action units: moves in free space, and moves near or with the bowl.
const FAST: f64 = 0.3;
const SLOW: f64 = 0.2;
/// Proportional gain of the position servo: the fraction of the remaining error commanded
/// per step (before the speed limit).
const SERVO_GAIN: f64 = 0.5;
/// Arrival tolerances: free-space waypoints and the grasp and release points.
const TOL_FREE_M: f64 = 0.01;
const TOL_FINE_M: f64 = 0.004;
/// Distance before the grasp and release points at which the gripper switches.
const SWITCH_AHEAD_M: f64 = 0.012;
/// Finger travel per step below which the fingers count as still (m).
const FINGERS_STILL_M: f64 = 2e-4;

/// Phases whose waypoints depend on the state when they start.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Reach,
    Carry,
    Done,
}

/// The scripted expert for `(On <bowl> <plate>)` tasks.
///
/// It is a state-feedback servo, not a timed trajectory: each step commands a speed-limited
/// proportional move toward the current waypoint, and a segment ends when the TCP arrives (or,
/// for the gripper, when the fingers stop moving). Its action is therefore a function of what
/// can be seen (where the hand is relative to the bowl and plate, how far the fingers are
/// closed), with no hidden clock, which is what behaviour cloning needs: a timed
/// minimum-jerk ramp starts every segment from rest, and a policy cloned from it stalls there.
#[derive(Debug, Clone)]
pub struct ScriptedExpert {
    bowl: usize,
    plate: usize,
    /// Finger axis: the grasp point lies on the bowl wall in this direction.
    axis: Vector3<f64>,
    orientation: UnitQuaternion<f64>,
    phase: Phase,
    plan: Vec<Segment>,
    seg: usize,
    k: usize,
    last_fingers: Option<f64>,
    /// Where the expert believes the waypoints are, relative to where they are (see
    /// [`ScriptedExpert::act_shifted`]).
    shift_m: Vector3<f64>,
    /// Whether it re-plans when someone else moved things (see [`ScriptedExpert::recovering`]).
    recovering: bool,
    /// The bowl's position when the reach was planned.
    planned_bowl_m: Vector3<f64>,
    /// Geometry scale of the bowl and of the plate (an `object_size` perturbation).
    scale: [f64; 2],
    /// A planned waypoint the arm cannot reach, once found ([`ScriptedExpert::out_of_reach`]).
    unreachable: Option<String>,
}

/// Kinematic IK steps of the reach check of a planned waypoint.
const REACH_CHECK_STEPS: usize = 400;
/// A waypoint whose IK stays farther than this (m) from it is out of reach.
const REACH_TOL_M: f64 = 0.01;
/// ... or whose orientation stays farther than this (rad).
const REACH_TOL_RAD: f64 = 0.1;

/// Bowl displacement (m) after which a recovering expert re-plans its reach.
const REPLAN_MOVED_M: f64 = 0.01;
/// Height (m) the bowl must have risen by at the end of the lift to count as grasped.
const HELD_RISE_M: f64 = 0.03;
/// Bowl-to-TCP distance (m) beyond which a carried bowl counts as dropped.
const DROPPED_M: f64 = 0.12;

impl ScriptedExpert {
    /// An expert that moves body `bowl` onto body `plate`, grasping the wall on the side
    /// `axis` points to (an xy direction; see [`choose_axis`]).
    pub fn new(bowl: usize, plate: usize, axis: Vector3<f64>) -> Self {
        let axis = Vector3::new(axis.x, axis.y, 0.0).normalize();
        Self {
            bowl,
            plate,
            axis,
            orientation: grasp_orientation(&axis),
            phase: Phase::Reach,
            plan: Vec::new(),
            seg: 0,
            k: 0,
            last_fingers: None,
            shift_m: Vector3::zeros(),
            recovering: false,
            planned_bowl_m: Vector3::zeros(),
            scale: [1.0, 1.0],
            unreachable: None,
        }
    }

    /// A waypoint of the plan that the arm cannot reach with the hand pointing down (found by
    /// a kinematic IK on a copy of the state when the reach and the carry are planned); the
    /// episode then ends as `out_of_reach`. Taken: `None` on the next call.
    pub fn out_of_reach(&mut self) -> Option<String> {
        self.unreachable.take()
    }

    fn check_reach(&mut self, sim: &Sim, what: &str, point: &Vector3<f64>) {
        if self.unreachable.is_some() {
            return;
        }
        let (pos, rot) = sim.reach_error(point, &self.orientation, REACH_CHECK_STEPS);
        if pos > REACH_TOL_M || rot > REACH_TOL_RAD {
            self.unreachable = Some(format!(
                "the {what} point ({:.3}, {:.3}, {:.3}) m is out of the arm's reach with the \
                 hand down: the closest pose stays {pos:.3} m and {rot:.3} rad from it",
                point.x, point.y, point.z
            ));
        }
    }

    /// The expert for a bowl and a plate scaled by these factors: it grasps the scaled wall
    /// at the scaled height and releases above the scaled plate.
    pub fn scaled(mut self, bowl: f64, plate: f64) -> Self {
        self.scale = [bowl, plate];
        self
    }

    /// The expert as a DAgger labeller. When another controller drives, the scene and the hand
    /// may not be where the plan expects them, and a label that depends on how far the plan has
    /// got (rather than on what can be seen) teaches the learner to hesitate. So the reach
    /// follows the bowl when it has been pushed; a hand already on the path of a later move is
    /// told to go on (`skip_ahead`); and a missed or dropped grasp sends the expert
    /// back to reach for it. On its own episodes it is the plain expert, except that it may
    /// take a later move a few steps early.
    pub fn recovering(mut self) -> Self {
        self.recovering = true;
        self
    }

    /// For a recovering expert: whether the scene has left the current plan behind.
    fn plan_stale(&self, sim: &Sim) -> bool {
        if !self.recovering || self.plan.is_empty() {
            return false;
        }
        let bowl = sim.body_pos_m(self.bowl);
        match self.phase {
            Phase::Reach => {
                // Before the grasp closes (segments 0..=3), follow a pushed bowl.
                self.seg <= 3 && (bowl - self.planned_bowl_m).norm() > REPLAN_MOVED_M
            }
            // Before the release (segments 0..=2), a bowl far from the hand was dropped.
            Phase::Carry => self.seg <= 2 && (bowl - sim.tool_pos_m()).norm() > DROPPED_M,
            Phase::Done => false,
        }
    }

    /// For a recovering expert: a later moving segment of this phase whose path the TCP is
    /// already on (within the free-space tolerance), so that a learner ahead of the plan is told
    /// to go on, not to go back to a waypoint it has passed. Only segments up to the grasp
    /// (reach) or the release (carry) are skipped to; a gripper hold never is.
    fn skip_ahead(&self, sim: &Sim) -> Option<usize> {
        if !self.recovering {
            return None;
        }
        let last = match self.phase {
            Phase::Reach => 3,
            Phase::Carry => 2,
            Phase::Done => return None,
        };
        let tcp = sim.tool_pos_m() - self.shift_m;
        ((self.seg + 1)..=last.min(self.plan.len().saturating_sub(1)))
            .rev()
            .find(|&j| {
                let (a, b) = (self.plan[j - 1].to_m, self.plan[j].to_m);
                distance_to_segment_m(&tcp, &a, &b) < TOL_FREE_M
            })
    }

    /// For a recovering expert, at the end of the reach: whether the lift left the bowl behind.
    fn grasp_missed(&self, sim: &Sim) -> bool {
        self.recovering && sim.body_pos_m(self.bowl).z < self.planned_bowl_m.z + HELD_RISE_M
    }

    fn plan_reach(&mut self, sim: &Sim) {
        self.planned_bowl_m = sim.body_pos_m(self.bowl);
        let s = self.scale[0];
        let g = sim.body_pos_m(self.bowl)
            + self.axis * (GRASP_RADIUS_M * s)
            + Vector3::new(0.0, 0.0, GRASP_HEIGHT_M * s);
        let tcp = sim.tool_pos_m();
        let pre = g + Vector3::new(0.0, 0.0, PREGRASP_UP_M);
        let safe_z = tcp.z.max(pre.z);
        let lift = g + Vector3::new(0.0, 0.0, LIFT_UP_M);
        self.check_reach(sim, "grasp", &g);
        self.plan = vec![
            Segment::go(
                Vector3::new(tcp.x, tcp.y, safe_z),
                FAST,
                Gripper::Open,
                TOL_FREE_M,
            ),
            Segment::go(
                Vector3::new(pre.x, pre.y, safe_z),
                FAST,
                Gripper::HalfOpen,
                TOL_FREE_M,
            ),
            Segment::go(pre, SLOW, Gripper::HalfOpen, TOL_FREE_M),
            Segment::go(g, SLOW, Gripper::HalfOpen, TOL_FINE_M)
                .switching(SWITCH_AHEAD_M, Gripper::Closed),
            Segment::hold(g, Gripper::Closed),
            Segment::go(lift, SLOW, Gripper::Closed, TOL_FREE_M),
        ];
    }

    fn plan_carry(&mut self, sim: &Sim) {
        let tcp = sim.tool_pos_m();
        let rel = sim.body_pos_m(self.bowl) - tcp;
        let plate = sim.body_pos_m(self.plate);
        let carry_z = tcp.z.max(MIN_CARRY_Z_M);
        let over = Vector3::new(plate.x - rel.x, plate.y - rel.y, carry_z);
        let release_z = plate.z
            + RELEASE_ABOVE_PLATE_M
            + (self.scale[1] - 1.0) * PLATE_TOP_M
            + (self.scale[0] - 1.0) * GRASP_HEIGHT_M;
        let down = Vector3::new(over.x, over.y, release_z);
        self.check_reach(sim, "release", &down);
        self.plan = vec![
            Segment::go(
                Vector3::new(tcp.x, tcp.y, carry_z),
                SLOW,
                Gripper::Closed,
                TOL_FREE_M,
            ),
            Segment::go(over, FAST, Gripper::Closed, TOL_FREE_M),
            Segment::go(down, SLOW, Gripper::Closed, TOL_FINE_M)
                .switching(SWITCH_AHEAD_M, Gripper::Open),
            Segment::hold(down, Gripper::Open),
            Segment::go(
                down + Vector3::new(0.0, 0.0, 0.10),
                SLOW,
                Gripper::Open,
                TOL_FREE_M,
            ),
        ];
    }

    /// Whether the current segment is over, given the state after `k` of its steps.
    fn segment_over(&mut self, seg: &Segment, sim: &Sim) -> bool {
        let f = sim.finger_qpos();
        let fingers = (f[0] + f[1]).abs();
        let moved = self
            .last_fingers
            .map_or(f64::INFINITY, |l| (fingers - l).abs());
        self.last_fingers = Some(fingers);
        match seg.until {
            Until::Within { tol_m, max_steps } => {
                (seg.to_m + self.shift_m - sim.tool_pos_m()).norm() < tol_m || self.k >= max_steps
            }
            Until::FingersStill {
                min_steps,
                max_steps,
            } => (self.k >= min_steps && moved < FINGERS_STILL_M) || self.k >= max_steps,
        }
    }

    /// Advances past finished segments and phases; the segment to act on, if any.
    fn current(&mut self, sim: &Sim) -> Option<Segment> {
        loop {
            if self.phase == Phase::Done {
                return None;
            }
            if self.plan_stale(sim) {
                if self.phase == Phase::Reach {
                    // Same segment, waypoints moved with the bowl.
                    let (seg, k) = (self.seg, self.k);
                    self.plan_reach(sim);
                    (self.seg, self.k) = (seg, k);
                } else {
                    self.phase = Phase::Reach;
                    self.plan.clear();
                }
            }
            if self.plan.is_empty() {
                match self.phase {
                    Phase::Reach => self.plan_reach(sim),
                    _ => self.plan_carry(sim),
                }
                self.seg = 0;
                self.k = 0;
            }
            let Some(seg) = self.plan.get(self.seg).copied() else {
                self.phase = match self.phase {
                    Phase::Reach if self.grasp_missed(sim) => Phase::Reach,
                    Phase::Reach => Phase::Carry,
                    _ => Phase::Done,
                };
                self.plan.clear();
                continue;
            };
            if self.segment_over(&seg, sim) {
                self.seg += 1;
                self.k = 0;
                continue;
            }
            if let Some(j) = self.skip_ahead(sim) {
                self.seg = j;
                self.k = 0;
                continue;
            }
            self.k += 1;
            return Some(seg);
        }
    }

    /// Next action given the current state.
    pub fn act(&mut self, sim: &Sim) -> Action {
        self.act_shifted(sim, Vector3::zeros())
    }

    /// Next action of an expert that misperceives every waypoint by `shift_m` (the hand then
    /// servoes to the plan shifted by `shift_m`; the reference policy's perception error).
    pub fn act_shifted(&mut self, sim: &Sim, shift_m: Vector3<f64>) -> Action {
        self.shift_m = shift_m;
        let tcp = sim.tool_pos_m();
        let (dpos, gripper) = match self.current(sim) {
            Some(seg) => {
                let err = seg.to_m + shift_m - tcp;
                let mut d = err * (SERVO_GAIN / MAX_DPOS_M);
                let n = d.norm();
                if n > seg.speed {
                    d *= seg.speed / n;
                }
                let gripper = match seg.switch_within_m {
                    Some((within_m, next)) if err.norm() < within_m => next,
                    _ => seg.gripper,
                };
                (d, gripper)
            }
            None => (Vector3::zeros(), Gripper::Open),
        };
        let drot = rotation_error(&self.orientation, &sim.tool_quat()) / MAX_DROT_RAD;
        let g = match gripper {
            Gripper::Open => -1.0,
            Gripper::HalfOpen => APPROACH_GRIPPER,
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

/// Distance from `p` to the segment from `a` to `b`.
fn distance_to_segment_m(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + ab * t)).norm()
}

/// Builds the expert for a scene whose first two objects of interest are the bowl and
/// the plate; `None` when the task has no such pair.
pub fn for_scene(scene: &crate::scene::Scene) -> Option<ScriptedExpert> {
    use crate::bddl::Predicate;
    let problem = &scene.problem;
    let bowl_name = problem.obj_of_interest.first()?;
    let plate_name = problem.obj_of_interest.get(1)?;
    let bowl = scene.bodies.get(bowl_name)?;
    let plate = scene.bodies.get(plate_name)?;
    let bowl_pos = scene.sim.body_pos_m(bowl);
    let mut obstacles = Vec::new();
    for (name, extent) in &scene.extents {
        if name == bowl_name {
            continue;
        }
        let Some(body) = scene
            .bodies
            .get(name)
            .or_else(|| scene.sim.body_id(name).ok())
        else {
            continue;
        };
        let p = scene.sim.body_pos_m(body);
        // Things the bowl stands on cannot block the fingers.
        if p.z + extent.height_m <= bowl_pos.z + PAD_BOTTOM_M {
            continue;
        }
        obstacles.push(Obstacle {
            x_m: p.x,
            y_m: p.y,
            radius_m: extent.radius_m,
        });
    }
    let drawer_axis = problem.init.iter().find_map(|p| match p {
        Predicate::In(a, region) if a == bowl_name => {
            scene.bodies.drawer_joint(region)?;
            let site = scene.bodies.site(region)?;
            let q = scene.sim.site_quat(site);
            // Close across the drawer, on the side with more room to the drawer's wall.
            let local = q.inverse() * (bowl_pos - scene.sim.site_pos_m(site));
            let w = q * Vector3::y();
            Some(if local.y > 0.0 { -w } else { w })
        }
        _ => None,
    });
    let axis = choose_axis([bowl_pos.x, bowl_pos.y], &obstacles, drawer_axis);
    let scale_of = |name: &str| scene.object_scale.get(name).copied().unwrap_or(1.0);
    Some(ScriptedExpert::new(bowl, plate, axis).scaled(scale_of(bowl_name), scale_of(plate_name)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_to_a_segment_is_to_its_nearest_point() {
        let (a, b) = (Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.0, 0.0, 0.0));
        let d = |x: f64, y: f64, z: f64| distance_to_segment_m(&Vector3::new(x, y, z), &a, &b);
        assert!((d(0.003, 0.004, 0.5) - 0.005).abs() < 1e-12);
        assert!((d(0.0, 0.0, 1.5) - 0.5).abs() < 1e-12);
        assert!((d(0.0, 0.0, -0.2) - 0.2).abs() < 1e-12);
        assert!(
            (distance_to_segment_m(&Vector3::new(1.0, 0.0, 0.0), &a, &a) - 2f64.sqrt()).abs()
                < 1e-12
        );
    }
}
