//! BDDL predicates evaluated on the simulator state (SPEC §2 semantics).
//!
//! - `On(A, B)` for an object or fixture B: A is not below B, they touch, and their origins
//!   are within [`ON_XY_TOL_M`] in xy.
//! - `On(A, site)`: A's origin lies inside the site's xy half-size, at most
//!   [`ON_SITE_HEIGHT_M`] above the site's surface, and A touches the site's owner.
//! - `On(A, table_region)`: A's origin lies within the region's ranges grown by
//!   [`TABLE_REGION_TOL_M`], and A touches the table.
//! - `In(A, site)`: A's origin lies inside the site's box (xy), no lower than its floor and
//!   at most its half height (or [`IN_SITE_HEIGHT_M`]) above it. Region sites are centred on
//!   their supporting surface.
//! - `Open(region)` / `Close(region)`: the region's drawer slide is below −0.14 m / above
//!   −0.005 m.
//! - `Up(A)`: A's origin is more than [`UP_HEIGHT_M`] above the table top and A does not
//!   touch the table.

use std::collections::BTreeMap;

use nalgebra::Vector3;

use super::SceneError;
use super::TABLE_TOP_Z_M;
use crate::bddl::{Predicate, Problem};
use crate::sim::Sim;

/// xy tolerance of object-on-object.
pub const ON_XY_TOL_M: f64 = 0.03;
/// How far above a site's surface an object may sit and still be `On` it.
pub const ON_SITE_HEIGHT_M: f64 = 0.03;
/// How far above a site's floor an object may sit and still be `In` it.
pub const IN_SITE_HEIGHT_M: f64 = 0.08;
/// Drawer slide below which a drawer is open.
pub const DRAWER_OPEN_BELOW_M: f64 = -0.14;
/// Drawer slide above which a drawer is closed.
pub const DRAWER_CLOSED_ABOVE_M: f64 = -0.005;
/// Height above the table top for `Up`.
pub const UP_HEIGHT_M: f64 = 0.10;
/// Table regions are LIBERO's 2 cm spawn squares; settled objects count as on them within
/// this margin.
pub const TABLE_REGION_TOL_M: f64 = 0.03;
/// Slack below a surface for contact penetration.
const BELOW_SLACK_M: f64 = 0.01;

/// Errors evaluating a predicate.
#[derive(Debug, thiserror::Error)]
pub enum GoalError {
    /// A name of the predicate resolves to no body, site or joint.
    #[error("`{0}` names nothing in the scene")]
    Unknown(String),
    /// The predicate (`TurnOn`, `TurnOff`) has no simulator model; holds it.
    #[error("predicate `{0}` is not modelled by this simulator")]
    Unsupported(String),
    /// The goal nests deeper than [`crate::bddl::MAX_DEPTH`].
    #[error("the goal nests deeper than {limit} predicates")]
    TooDeep {
        /// The bound.
        limit: usize,
    },
}

/// Names of the problem resolved to simulator ids.
#[derive(Debug, Clone)]
pub struct Bodies {
    by_name: BTreeMap<String, usize>,
    sites: BTreeMap<String, usize>,
    drawers: BTreeMap<String, usize>,
    table_regions: BTreeMap<String, Vec<[f64; 4]>>,
    table_root: usize,
}

impl Bodies {
    /// Resolves every declared object, fixture and region of `problem`.
    pub fn resolve(sim: &Sim, problem: &Problem) -> Result<Self, SceneError> {
        let table_root = sim
            .body_id("table")
            .map_err(|e| SceneError::Sim(e.to_string()))?;
        let mut by_name = BTreeMap::new();
        for d in problem.fixtures.iter().chain(&problem.objects) {
            let id = if d.type_name == "table" {
                table_root
            } else {
                sim.body_id(&d.name)
                    .map_err(|e| SceneError::Sim(e.to_string()))?
            };
            by_name.insert(d.name.clone(), id);
        }
        let mut sites = BTreeMap::new();
        let mut drawers = BTreeMap::new();
        let mut table_regions = BTreeMap::new();
        let tables: Vec<&str> = problem
            .fixtures
            .iter()
            .filter(|d| d.type_name == "table")
            .map(|d| d.name.as_str())
            .collect();
        for r in &problem.regions {
            if tables.contains(&r.target.as_str()) {
                table_regions.insert(r.name.clone(), r.ranges.clone());
                continue;
            }
            if let Ok(site) = sim.site_id(&r.name) {
                sites.insert(r.name.clone(), site);
            }
            // `<target>_top_region` ↔ joint `<target>_top_drawer_slide`.
            if let Some(level) = r.local_name().strip_suffix("_region") {
                let joint = format!("{}_{level}_drawer_slide", r.target);
                if let Ok(j) = sim.joint_id(&joint) {
                    drawers.insert(r.name.clone(), j);
                }
            }
        }
        Ok(Self {
            by_name,
            sites,
            drawers,
            table_regions,
            table_root,
        })
    }

    /// Body of a declared name.
    pub fn body(&self, name: &str) -> Result<usize, SceneError> {
        self.by_name
            .get(name)
            .copied()
            .ok_or_else(|| SceneError::Placement {
                object: name.to_string(),
                what: "not in the scene".to_string(),
            })
    }

    /// Body id by name, if declared.
    pub fn get(&self, name: &str) -> Option<usize> {
        self.by_name.get(name).copied()
    }

    /// Site of a region, if it is a site region.
    pub fn site(&self, region: &str) -> Option<usize> {
        self.sites.get(region).copied()
    }

    /// Drawer joint of a region, if any.
    pub fn drawer_joint(&self, region: &str) -> Option<usize> {
        self.drawers.get(region).copied()
    }

    /// Declared names in sorted order.
    pub fn names(&self) -> impl Iterator<Item = (&str, usize)> {
        self.by_name.iter().map(|(k, v)| (k.as_str(), *v))
    }
}

fn body_of(bodies: &Bodies, name: &str) -> Result<usize, GoalError> {
    bodies
        .get(name)
        .ok_or_else(|| GoalError::Unknown(name.to_string()))
}

/// Evaluates a predicate on the current state. The recursion is depth-checked: a predicate
/// nested deeper than [`crate::bddl::MAX_DEPTH`] (which no parsed file reaches) is an error.
pub fn eval(sim: &Sim, bodies: &Bodies, p: &Predicate) -> Result<bool, GoalError> {
    eval_at(sim, bodies, p, 0)
}

fn eval_at(sim: &Sim, bodies: &Bodies, p: &Predicate, depth: usize) -> Result<bool, GoalError> {
    if depth >= crate::bddl::MAX_DEPTH {
        return Err(GoalError::TooDeep {
            limit: crate::bddl::MAX_DEPTH,
        });
    }
    let eval = |q: &Predicate| eval_at(sim, bodies, q, depth + 1);
    Ok(match p {
        Predicate::And(ps) => {
            for q in ps {
                if !eval(q)? {
                    return Ok(false);
                }
            }
            true
        }
        Predicate::Or(ps) => {
            for q in ps {
                if eval(q)? {
                    return Ok(true);
                }
            }
            false
        }
        Predicate::Not(q) => !eval(q)?,
        Predicate::On(a, b) => {
            let ab = body_of(bodies, a)?;
            if let Some(site) = bodies.site(b) {
                on_site(sim, ab, site)
            } else if let Some(ranges) = bodies.table_regions.get(b) {
                on_table_region(sim, ab, ranges, bodies.table_root)
            } else {
                let bb = body_of(bodies, b)?;
                on_object(sim, ab, bb)
            }
        }
        Predicate::In(a, b) => {
            let ab = body_of(bodies, a)?;
            let site = bodies
                .site(b)
                .ok_or_else(|| GoalError::Unknown(b.clone()))?;
            in_site(sim, ab, site)
        }
        Predicate::Open(r) | Predicate::Close(r) => {
            let j = bodies
                .drawer_joint(r)
                .ok_or_else(|| GoalError::Unknown(r.clone()))?;
            let q = sim.joint_qpos(j);
            if matches!(p, Predicate::Open(_)) {
                q < DRAWER_OPEN_BELOW_M
            } else {
                q > DRAWER_CLOSED_ABOVE_M
            }
        }
        Predicate::Up(a) => {
            let ab = body_of(bodies, a)?;
            let z = sim.body_pos_m(ab).z;
            z > TABLE_TOP_Z_M + UP_HEIGHT_M && !sim.body_touches_root(ab, bodies.table_root)
        }
        Predicate::TurnOn(_) | Predicate::TurnOff(_) => {
            return Err(GoalError::Unsupported(p.to_string()));
        }
    })
}

fn on_table_region(sim: &Sim, a: usize, ranges: &[[f64; 4]], table_root: usize) -> bool {
    let p = sim.body_pos_m(a);
    let t = TABLE_REGION_TOL_M;
    ranges
        .iter()
        .any(|r| p.x >= r[0] - t && p.x <= r[2] + t && p.y >= r[1] - t && p.y <= r[3] + t)
        && sim.body_touches_root(a, table_root)
}

fn on_object(sim: &Sim, a: usize, b: usize) -> bool {
    let pa = sim.body_pos_m(a);
    let pb = sim.body_pos_m(b);
    let xy = ((pa.x - pb.x).powi(2) + (pa.y - pb.y).powi(2)).sqrt();
    pa.z >= pb.z - BELOW_SLACK_M && xy <= ON_XY_TOL_M && sim.body_touches_root(a, sim.root_body(b))
}

/// Object origin in the site's frame.
fn in_site_frame(sim: &Sim, a: usize, site: usize) -> Vector3<f64> {
    let q = sim.site_quat(site);
    q.inverse() * (sim.body_pos_m(a) - sim.site_pos_m(site))
}

// Region sites are centred on their supporting surface (assets/README.md).
fn on_site(sim: &Sim, a: usize, site: usize) -> bool {
    let local = in_site_frame(sim, a, site);
    let half = sim.site_size_m(site);
    local.x.abs() <= half.x
        && local.y.abs() <= half.y
        && local.z >= -BELOW_SLACK_M
        && local.z <= ON_SITE_HEIGHT_M
        && sim.body_touches_root(a, sim.root_body(sim.site_body(site)))
}

fn in_site(sim: &Sim, a: usize, site: usize) -> bool {
    let local = in_site_frame(sim, a, site);
    let half = sim.site_size_m(site);
    local.x.abs() <= half.x
        && local.y.abs() <= half.y
        && local.z >= -BELOW_SLACK_M
        && local.z <= half.z.max(IN_SITE_HEIGHT_M)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{AssetLibrary, SceneOptions, build};
    use crate::sim::SETTLE_ACTION;
    use crate::task::TaskRegistry;
    use nalgebra::UnitQuaternion;

    fn scene() -> crate::scene::Scene {
        let reg = TaskRegistry::load_default().unwrap();
        let t = &reg.tasks[2];
        build(
            &AssetLibrary::bundled(),
            &t.name,
            &t.problem,
            0,
            &SceneOptions::default(),
        )
        .unwrap()
    }

    fn settle(s: &mut crate::scene::Scene, steps: usize) {
        for _ in 0..steps {
            s.sim.step_action(&SETTLE_ACTION).unwrap();
        }
    }

    #[test]
    fn a_bowl_dropped_on_the_table_away_from_the_plate_is_not_on_it() {
        let mut s = scene();
        let bowl = s.bodies.get("akita_black_bowl_1").unwrap();
        s.sim
            .set_free_pose(
                bowl,
                &Vector3::new(-0.3, 0.1, 1.0),
                &UnitQuaternion::identity(),
            )
            .unwrap();
        settle(&mut s, 30);
        assert!(
            (s.sim.body_pos_m(bowl).z - TABLE_TOP_Z_M).abs() < 0.01,
            "bowl rests on the table"
        );
        assert!(!eval(&s.sim, &s.bodies, &s.problem.goal).unwrap());
    }

    #[test]
    fn a_bowl_held_in_the_air_above_the_plate_is_not_on_it() {
        let mut s = scene();
        let bowl = s.bodies.get("akita_black_bowl_1").unwrap();
        let plate = s.bodies.get("plate_1").unwrap();
        let above = s.sim.body_pos_m(plate) + Vector3::new(0.0, 0.0, 0.10);
        s.sim
            .set_free_pose(bowl, &above, &UnitQuaternion::identity())
            .unwrap();
        s.sim.forward();
        // Centred over the plate, but not touching it.
        assert!(!eval(&s.sim, &s.bodies, &s.problem.goal).unwrap());
    }

    #[test]
    fn a_bowl_resting_on_the_plate_is_on_it() {
        let mut s = scene();
        let bowl = s.bodies.get("akita_black_bowl_1").unwrap();
        let plate = s.bodies.get("plate_1").unwrap();
        let above = s.sim.body_pos_m(plate) + Vector3::new(0.0, 0.0, 0.03);
        s.sim
            .set_free_pose(bowl, &above, &UnitQuaternion::identity())
            .unwrap();
        settle(&mut s, 30);
        assert!(eval(&s.sim, &s.bodies, &s.problem.goal).unwrap());
        let not = Predicate::Not(Box::new(s.problem.goal.clone()));
        assert!(!eval(&s.sim, &s.bodies, &not).unwrap());
    }

    #[test]
    fn init_predicates_hold_in_every_task() {
        let reg = TaskRegistry::load_default().unwrap();
        for t in &reg.tasks {
            let s = build(
                &AssetLibrary::bundled(),
                &t.name,
                &t.problem,
                3,
                &SceneOptions::default(),
            )
            .unwrap();
            for p in &t.problem.init {
                if let Predicate::Open(_) | Predicate::Close(_) = p {
                    assert!(eval(&s.sim, &s.bodies, p).unwrap(), "task {}: {p}", t.index);
                }
            }
            assert!(
                !eval(&s.sim, &s.bodies, &t.problem.goal).unwrap(),
                "task {} starts solved",
                t.index
            );
        }
    }
}
