//! From a BDDL problem and an init index to a settled MuJoCo scene.

use std::collections::BTreeMap;

use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::goal::{self, Bodies};
use super::place::{self, Footprint, RegionRequest};
use super::{AssetLibrary, ExtraAssets, ModelEdit, Placed, SceneError, VisualQuality};
use crate::bddl::{Predicate, Problem};
use crate::hash::fnv1a64_str;
use crate::sim::{SETTLE_ACTION, Sim};

pub use super::TABLE_TOP_Z_M;
/// Default robot base position.
pub use crate::robot::ROBOT_BASE_M;
/// Fixed initial states per task.
pub const INITS_PER_TASK: usize = 50;
/// Drop height above a support surface.
const DROP_M: f64 = 0.002;
/// Drawer position commanded by `(Open …)` in `:init`.
const DRAWER_OPEN_M: f64 = -0.16;
/// Control steps (1 s) the objects settle for when an init state is made.
const INIT_SETTLE_STEPS: usize = 20;
/// Resamples of one init state before giving up.
const MAX_RESAMPLES: usize = 20;

/// Knobs that change a scene without changing its task (set by perturbations).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SceneOptions {
    /// Extra objects (e.g. distractors), already placed.
    pub extra_objects: Vec<Placed>,
    /// Extra `<asset>` text (e.g. a generated texture).
    pub extra_assets: ExtraAssets,
    /// Offsets (rad) added to the arm's home joints, first joint first (kept within the
    /// joint ranges); `None` starts at the home pose (LIBERO's, for the Panda).
    pub robot_init_offset_rad: Option<[f64; 7]>,
    /// Region centre shifts in metres, by full region name.
    pub region_shift_m: BTreeMap<String, [f64; 2]>,
    /// Visual quality compiled into the model.
    pub quality: VisualQuality,
    /// Edits to the compiled model (lights, materials, cameras), applied before the
    /// simulation is created.
    pub model_edits: Vec<ModelEdit>,
    /// Which seeds the init index draws from: the evaluation inits or the demonstrations'.
    pub seed_space: SeedSpace,
    /// Uniform geometry scale by instance name (visual and collision geometry and sites,
    /// about the body origin; masses are kept).
    pub object_scale: BTreeMap<String, f64>,
    /// Replacement fragment by instance name: the instance is placed where the original would
    /// be (sampled with the original's extent), then built from the replacement.
    pub object_swap: BTreeMap<String, String>,
}

/// Where placement seeds come from. The 50 inits of each task are its evaluation states (as in
/// LIBERO); demonstrations draw their scenes from a separate space so that a policy fine-tuned
/// on them is never evaluated on a scene it was trained on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SeedSpace {
    /// [`init_seed`]: the evaluation inits.
    #[default]
    Eval,
    /// [`demo_seed`]: demonstration scenes, disjoint from the evaluation inits.
    Demo,
}

impl SeedSpace {
    /// The base placement seed of init `index` of `task_name` in this space.
    pub fn seed(self, task_name: &str, index: usize) -> u64 {
        match self {
            SeedSpace::Eval => init_seed(task_name, index),
            SeedSpace::Demo => demo_seed(task_name, index),
        }
    }

    /// `eval` or `demo`.
    pub fn as_str(self) -> &'static str {
        match self {
            SeedSpace::Eval => "eval",
            SeedSpace::Demo => "demo",
        }
    }
}

/// Geometry of one kind of object, measured from its fragment.
#[derive(Debug, Clone, PartialEq)]
pub struct Extent {
    /// Footprint radius about the body origin, in metres.
    pub radius_m: f64,
    /// Height above the body origin.
    pub height_m: f64,
    /// Points whose convex hull bounds the collision geometry, in the object frame.
    pub hull_points: Vec<[f64; 3]>,
}

impl Extent {
    /// The extent of the same geometry scaled uniformly about the body origin.
    pub fn scaled(self, scale: f64) -> Extent {
        if scale == 1.0 {
            return self;
        }
        Extent {
            radius_m: self.radius_m * scale,
            height_m: self.height_m * scale,
            hull_points: self
                .hull_points
                .iter()
                .map(|p| p.map(|v| v * scale))
                .collect(),
        }
    }
}

/// A composed, compiled and settled scene.
#[derive(Debug)]
pub struct Scene {
    /// The settled simulation, ready to step.
    pub sim: Sim,
    /// The problem the scene was built from (the perturbed one, if any).
    pub problem: Problem,
    /// The problem's names resolved to model ids.
    pub bodies: Bodies,
    /// The composed MJCF (for inspection and hashing).
    pub xml: String,
    /// Seed the placement was drawn from.
    pub seed: u64,
    /// Every placed instance (task objects, fixtures, extras) with its pre-settle pose.
    pub placed: Vec<Placed>,
    /// Measured extent of each placed instance, by name.
    pub extents: BTreeMap<String, Extent>,
    /// Image corruption the cameras apply (a sensor-noise evaluation shift).
    pub sensor_noise: Option<crate::render::noise::SensorNoisePlan>,
    /// Geometry scale of scaled instances, by name (the expert grasps at the scaled rim).
    pub object_scale: BTreeMap<String, f64>,
}

/// The seed of init `index` of task `task_name`.
pub fn init_seed(task_name: &str, index: usize) -> u64 {
    fnv1a64_str(task_name) ^ (index as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)
}

/// The seed of demonstration scene `index` of task `task_name` ([`SeedSpace::Demo`]): hashed
/// from `demo/<task>` so that it shares no seed with the evaluation inits (checked by a test
/// over every resample of both spaces).
pub fn demo_seed(task_name: &str, index: usize) -> u64 {
    fnv1a64_str(&format!("demo/{task_name}")) ^ (index as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)
}

/// Placement seeds [`build`] may try for one init, in order (the base seed, then resamples).
pub fn candidate_seeds(base_seed: u64) -> impl Iterator<Item = u64> {
    (0..MAX_RESAMPLES).map(move |a| base_seed.wrapping_add(a as u64))
}

/// The fragment of a declared type, if the library has one.
pub fn fragment_of(library: &AssetLibrary, type_name: &str) -> Option<String> {
    ["objects", "fixtures"]
        .iter()
        .map(|dir| format!("{dir}/{type_name}.xml"))
        .find(|rel| library.has(rel))
}

/// How one thing is supported at init.
#[derive(Debug, Clone, PartialEq)]
enum Support {
    /// A region of the table (sampled before compiling).
    TableRegion(String),
    /// A site of a fixture or object (`On`/`In` a site region).
    Site(String),
    /// The top of another object.
    Object(String),
}

fn supports(problem: &Problem) -> Result<BTreeMap<String, Support>, SceneError> {
    let mut out = BTreeMap::new();
    let table_names: Vec<&str> = problem
        .fixtures
        .iter()
        .filter(|d| d.type_name == "table")
        .map(|d| d.name.as_str())
        .collect();
    for p in &problem.init {
        let (Predicate::On(a, b) | Predicate::In(a, b)) = p else {
            continue;
        };
        let support = if let Some(region) = problem.region(b) {
            if table_names.contains(&region.target.as_str()) {
                Support::TableRegion(b.clone())
            } else {
                Support::Site(b.clone())
            }
        } else if problem.type_of(b).is_some() {
            Support::Object(b.clone())
        } else {
            return Err(SceneError::Placement {
                object: a.clone(),
                what: format!("its support `{b}` is neither a region nor a declared name"),
            });
        };
        out.insert(a.clone(), support);
    }
    Ok(out)
}

/// [`measure`], cached per process by (library root, fragment): fragments are measured once.
pub fn measure_cached(library: &AssetLibrary, fragment: &str) -> Result<Extent, SceneError> {
    use std::sync::{Mutex, OnceLock};
    type Cache = Mutex<BTreeMap<(std::path::PathBuf, String), Extent>>;
    static CACHE: OnceLock<Cache> = OnceLock::new();
    let cache = CACHE.get_or_init(Default::default);
    let key = (library.root().to_path_buf(), fragment.to_string());
    if let Some(e) = cache.lock().ok().and_then(|m| m.get(&key).cloned()) {
        return Ok(e);
    }
    let e = measure(library, fragment)?;
    if let Ok(mut m) = cache.lock() {
        m.insert(key, e.clone());
    }
    Ok(e)
}

/// Measures the footprint of a fragment by compiling it alone.
pub fn measure(library: &AssetLibrary, fragment: &str) -> Result<Extent, SceneError> {
    let xml = library.compose_single(fragment)?;
    let sim_model =
        mujoco_rs::prelude::MjModel::from_xml_string(&xml).map_err(|e| SceneError::Fragment {
            path: library.root().join(fragment),
            what: format!("does not compile alone: {e}"),
        })?;
    let mut data = mujoco_rs::prelude::MjData::new(&sim_model);
    data.forward();
    let body = sim_model
        .name_to_id(mujoco_rs::prelude::MjtObjBase::mjOBJ_BODY, "probe")
        .ok_or_else(|| SceneError::Fragment {
            path: library.root().join(fragment),
            what: "has no body `probe` once compiled alone".to_string(),
        })?;
    let (mut radius, mut top) = (0.0f64, 0.0f64);
    let mut hull_points = Vec::new();
    for g in 0..sim_model.ffi().ngeom as usize {
        let b = sim_model.geom_bodyid()[g] as usize;
        if sim_model.body_rootid()[b] as usize != body {
            continue;
        }
        // Only colliding geoms define the footprint.
        if sim_model.geom_contype()[g] == 0 && sim_model.geom_conaffinity()[g] == 0 {
            continue;
        }
        let pos = data.geom_xpos()[g];
        let m = data.geom_xmat()[g];
        for l in geom_points(
            sim_model.geom_type()[g],
            &sim_model.geom_size()[g],
            &sim_model.geom_aabb()[g],
        ) {
            let w = [
                pos[0] + m[0] * l[0] + m[1] * l[1] + m[2] * l[2],
                pos[1] + m[3] * l[0] + m[4] * l[1] + m[5] * l[2],
                pos[2] + m[6] * l[0] + m[7] * l[1] + m[8] * l[2],
            ];
            radius = radius.max((w[0] * w[0] + w[1] * w[1]).sqrt());
            top = top.max(w[2]);
            hull_points.push(w);
        }
    }
    Ok(Extent {
        radius_m: radius,
        height_m: top,
        hull_points,
    })
}

/// Points on a geom's surface (geom frame) whose hull bounds it.
fn geom_points(
    kind: mujoco_rs::prelude::MjtGeomBase,
    size: &[f64; 3],
    aabb: &[f64; 6],
) -> Vec<[f64; 3]> {
    use mujoco_rs::prelude::MjtGeomBase as MjtGeom;
    let ring = |r: f64, z: f64, out: &mut Vec<[f64; 3]>| {
        for i in 0..16 {
            let a = i as f64 * std::f64::consts::TAU / 16.0;
            // Circumscribe the circle with the 16-gon.
            let rr = r / (std::f64::consts::PI / 16.0).cos();
            out.push([rr * a.cos(), rr * a.sin(), z]);
        }
    };
    let mut out = Vec::new();
    match kind {
        MjtGeom::mjGEOM_CYLINDER => {
            ring(size[0], -size[1], &mut out);
            ring(size[0], size[1], &mut out);
        }
        MjtGeom::mjGEOM_CAPSULE => {
            for z in [-size[1] - size[0], -size[1], size[1], size[1] + size[0]] {
                ring(size[0], z, &mut out);
            }
        }
        MjtGeom::mjGEOM_SPHERE | MjtGeom::mjGEOM_ELLIPSOID => {
            let (rx, ry, rz) = if matches!(kind, MjtGeom::mjGEOM_SPHERE) {
                (size[0], size[0], size[0])
            } else {
                (size[0], size[1], size[2])
            };
            for z in [-rz, -0.7 * rz, 0.0, 0.7 * rz, rz] {
                let f = (1.0 - (z / rz).powi(2)).max(0.0).sqrt();
                for i in 0..16 {
                    let a = i as f64 * std::f64::consts::TAU / 16.0;
                    let c = 1.0 / (std::f64::consts::PI / 16.0).cos();
                    out.push([c * rx * f * a.cos(), c * ry * f * a.sin(), z]);
                }
            }
        }
        _ => {
            for corner in 0..8 {
                let sx = if corner & 1 == 0 { -1.0 } else { 1.0 };
                let sy = if corner & 2 == 0 { -1.0 } else { 1.0 };
                let sz = if corner & 4 == 0 { -1.0 } else { 1.0 };
                out.push([
                    aabb[0] + sx * aabb[3],
                    aabb[1] + sy * aabb[4],
                    aabb[2] + sz * aabb[5],
                ]);
            }
        }
    }
    out
}

/// Builds init `init_index` of a task (in `options.seed_space`).
pub fn build(
    library: &AssetLibrary,
    task_name: &str,
    problem: &Problem,
    init_index: usize,
    options: &SceneOptions,
) -> Result<Scene, SceneError> {
    let base_seed = options.seed_space.seed(task_name, init_index);
    let mut last_err = None;
    for seed in candidate_seeds(base_seed) {
        match build_with_seed(library, problem, seed, options) {
            Ok(scene) => return Ok(scene),
            Err(e @ SceneError::InitViolated { .. }) => last_err = Some(e),
            Err(e) => return Err(e),
        }
    }
    Err(last_err.unwrap_or(SceneError::Placement {
        object: task_name.to_string(),
        what: "no valid initial state".to_string(),
    }))
}

/// Builds a scene from an explicit placement seed.
pub fn build_with_seed(
    library: &AssetLibrary,
    problem: &Problem,
    seed: u64,
    options: &SceneOptions,
) -> Result<Scene, SceneError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let parts = Parts::measure(library, problem, options)?;
    let mut footprints = extra_footprints(library, options)?;
    let placed = place_on_table(problem, &parts, options, &mut footprints, &mut rng)?;
    let mut all = placed.clone();
    all.extend(options.extra_objects.iter().cloned());
    let base = Vector3::new(ROBOT_BASE_M[0], ROBOT_BASE_M[1], ROBOT_BASE_M[2]);
    let xml = library.compose_scaled(
        &base,
        &all,
        &options.quality,
        &options.extra_assets,
        &options.object_scale,
    )?;
    let mut model = mujoco_rs::prelude::MjModel::from_xml_string(&xml)
        .map_err(|e| SceneError::Sim(format!("cannot compile the scene: {e}")))?;
    super::edit::apply_edits(&mut model, &options.model_edits)?;
    let arm = library.arm();
    let mut sim = Sim::from_model_with(std::sync::Arc::new(model), &arm)
        .map_err(|e| SceneError::Sim(e.to_string()))?;
    let start =
        super::arm::start_qpos(&sim, &arm.home_qpos, options.robot_init_offset_rad.as_ref());
    sim.set_arm_qpos(&start)
        .map_err(|e| SceneError::Sim(e.to_string()))?;
    let bodies = Bodies::resolve(&sim, problem)?;
    set_init_joints(&mut sim, &bodies, problem)?;
    sim.forward();
    place_supported(&mut sim, &bodies, &parts, &mut rng)?;
    settle_and_check(&mut sim, &bodies, problem, seed)?;
    let extents = extents_by_name(library, &all, &options.object_scale)?;
    Ok(Scene {
        sim,
        problem: problem.clone(),
        bodies,
        xml,
        seed,
        placed: all,
        extents,
        sensor_noise: None,
        object_scale: options.object_scale.clone(),
    })
}

/// The things a problem places (fixtures first, then objects, in declaration order, the table
/// excepted), their supports, asset fragments and measured extents.
struct Parts<'p> {
    /// `(name, type)` of each thing.
    things: Vec<(&'p str, &'p str)>,
    support: BTreeMap<String, Support>,
    /// Extent each thing is placed with, by name (the original kind's, scaled).
    extents: BTreeMap<String, Extent>,
    /// Extent of what is built, by name (a swapped thing's replacement, scaled).
    built: BTreeMap<String, Extent>,
    /// Fragment each thing is built from (a swapped thing's replacement).
    fragments: BTreeMap<String, String>,
}

impl<'p> Parts<'p> {
    fn measure(
        library: &AssetLibrary,
        problem: &'p Problem,
        options: &SceneOptions,
    ) -> Result<Self, SceneError> {
        let support = supports(problem)?;
        let mut extents = BTreeMap::new();
        let mut built = BTreeMap::new();
        let mut fragments: BTreeMap<String, String> = BTreeMap::new();
        // Fixtures first, then objects, in declaration order.
        let things: Vec<(&str, &str)> = problem
            .fixtures
            .iter()
            .chain(&problem.objects)
            .filter(|d| d.type_name != "table")
            .map(|d| (d.name.as_str(), d.type_name.as_str()))
            .collect();
        for (name, type_name) in &things {
            let fragment =
                fragment_of(library, type_name).ok_or_else(|| SceneError::Placement {
                    object: name.to_string(),
                    what: format!(
                        "no asset for type `{type_name}` under {}",
                        library.root().display()
                    ),
                })?;
            let scale = options.object_scale.get(*name).copied().unwrap_or(1.0);
            let placed_with = measure_cached(library, &fragment)?.scaled(scale);
            let fragment = match options.object_swap.get(*name) {
                Some(swap) => swap.clone(),
                None => fragment,
            };
            built.insert(
                name.to_string(),
                measure_cached(library, &fragment)?.scaled(scale),
            );
            extents.insert(name.to_string(), placed_with);
            fragments.insert(name.to_string(), fragment);
        }
        Ok(Parts {
            things,
            support,
            extents,
            built,
            fragments,
        })
    }
}

/// Footprints of the extra objects (distractors), which table placement must avoid.
fn extra_footprints(
    library: &AssetLibrary,
    options: &SceneOptions,
) -> Result<Vec<Footprint>, SceneError> {
    let mut footprints: Vec<Footprint> = Vec::new();
    for p in &options.extra_objects {
        let e = measure_cached(library, &p.fragment)?;
        footprints.push(Footprint {
            x_m: p.pos_m.x,
            y_m: p.pos_m.y,
            z_m: p.pos_m.z - TABLE_TOP_Z_M,
            yaw_rad: p.quat.euler_angles().2,
            radius_m: e.radius_m,
            height_m: e.height_m,
            hull: place::hull_from_points(&e.hull_points),
        });
    }
    Ok(footprints)
}

/// Samples every table-region thing into its (shifted) region, away from `footprints`; parks
/// the things with another support on the floor until that support exists.
fn place_on_table(
    problem: &Problem,
    parts: &Parts<'_>,
    options: &SceneOptions,
    footprints: &mut Vec<Footprint>,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Placed>, SceneError> {
    let mut placed = Vec::new();
    let mut parked = 0usize;
    for (name, _) in &parts.things {
        let fragment = &parts.fragments[*name];
        let extent = &parts.extents[*name];
        match parts.support.get(*name) {
            Some(Support::TableRegion(region_name)) => {
                let region = problem
                    .region(region_name)
                    .ok_or_else(|| SceneError::Placement {
                        object: name.to_string(),
                        what: format!("unknown region `{region_name}`"),
                    })?;
                let shift = options
                    .region_shift_m
                    .get(region_name)
                    .copied()
                    .unwrap_or([0.0, 0.0]);
                let req = RegionRequest {
                    name: name.to_string(),
                    ranges: region
                        .ranges
                        .iter()
                        .map(|r| {
                            [
                                r[0] + shift[0],
                                r[1] + shift[1],
                                r[2] + shift[0],
                                r[3] + shift[1],
                            ]
                        })
                        .collect(),
                    yaw_rad: region.yaw_rotation,
                    radius_m: extent.radius_m,
                    height_m: extent.height_m,
                    hull: place::hull_from_points(&extent.hull_points),
                };
                let fp = place::sample(&req, footprints, rng)?;
                footprints.push(fp.clone());
                // Fixtures are welded to the world: set them on the surface, do not drop them.
                let drop = if problem.fixtures.iter().any(|d| d.name == *name) {
                    0.0
                } else {
                    DROP_M
                };
                placed.push(Placed {
                    name: name.to_string(),
                    fragment: fragment.clone(),
                    pos_m: Vector3::new(fp.x_m, fp.y_m, TABLE_TOP_Z_M + drop),
                    quat: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), fp.yaw_rad),
                });
            }
            Some(_) => {
                // Parked on the floor beside the table until its support exists.
                placed.push(Placed {
                    name: name.to_string(),
                    fragment: fragment.clone(),
                    pos_m: Vector3::new(1.5 + 0.4 * parked as f64, 2.0, 0.01),
                    quat: UnitQuaternion::from_axis_angle(
                        &Vector3::z_axis(),
                        std::f64::consts::FRAC_PI_2,
                    ),
                });
                parked += 1;
            }
            None => {
                return Err(SceneError::Placement {
                    object: name.to_string(),
                    what: "no (On …)/(In …) placement in :init".to_string(),
                });
            }
        }
    }
    Ok(placed)
}

/// Sets the drawer joints `(Open …)`/`(Close …)` of `:init` name.
fn set_init_joints(sim: &mut Sim, bodies: &Bodies, problem: &Problem) -> Result<(), SceneError> {
    for p in &problem.init {
        if let Predicate::Open(region) | Predicate::Close(region) = p {
            let joint = bodies
                .drawer_joint(region)
                .ok_or_else(|| SceneError::Placement {
                    object: region.clone(),
                    what: "Open/Close names a region with no drawer joint".to_string(),
                })?;
            let value = if matches!(p, Predicate::Open(_)) {
                DRAWER_OPEN_M
            } else {
                0.0
            };
            sim.set_joint_qpos(joint, value);
        }
    }
    Ok(())
}

/// Places the things supported by a site or another object, supports first.
fn place_supported(
    sim: &mut Sim,
    bodies: &Bodies,
    parts: &Parts<'_>,
    rng: &mut ChaCha8Rng,
) -> Result<(), SceneError> {
    let mut unplaced: std::collections::BTreeSet<&str> = parts
        .things
        .iter()
        .map(|(n, _)| *n)
        .filter(|n| !matches!(parts.support.get(*n), Some(Support::TableRegion(_))))
        .collect();
    while !unplaced.is_empty() {
        let ready: Vec<&str> = unplaced
            .iter()
            .copied()
            .filter(|n| match &parts.support[*n] {
                Support::Object(under) => !unplaced.contains(under.as_str()),
                _ => true,
            })
            .collect();
        if ready.is_empty() {
            let name = unplaced.iter().next().copied().unwrap_or_default();
            return Err(SceneError::Placement {
                object: name.to_string(),
                what: "its support chain is circular".to_string(),
            });
        }
        for name in ready {
            unplaced.remove(name);
            let extent = &parts.extents[name];
            let body = bodies.body(name)?;
            let pos = match &parts.support[name] {
                Support::Site(site_name) => {
                    let site = sim
                        .site_id(site_name)
                        .map_err(|e| SceneError::Sim(e.to_string()))?;
                    let c = sim.site_pos_m(site);
                    let half = sim.site_size_m(site);
                    let q = sim.site_quat(site);
                    let hx = (half.x - extent.radius_m).max(0.0);
                    let hy = (half.y - extent.radius_m).max(0.0);
                    // In a drawer (which slides out along its local +x), only the front half
                    // is clear of the cabinet above it: keep objects there.
                    let x_lo = if bodies.drawer_joint(site_name).is_some() {
                        0.0
                    } else {
                        -hx
                    };
                    let local = Vector3::new(
                        if hx > 0.0 {
                            rng.gen_range(x_lo..=hx)
                        } else {
                            0.0
                        },
                        if hy > 0.0 {
                            rng.gen_range(-hy..=hy)
                        } else {
                            0.0
                        },
                        0.0,
                    );
                    q * local + c + Vector3::new(0.0, 0.0, DROP_M)
                }
                Support::Object(under) => {
                    let ub = bodies.body(under)?;
                    let p = sim.body_pos_m(ub);
                    let under_extent = &parts.built[under.as_str()];
                    Vector3::new(p.x, p.y, p.z + under_extent.height_m + DROP_M)
                }
                Support::TableRegion(_) => continue,
            };
            let yaw =
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
            sim.set_free_pose(body, &pos, &yaw)
                .map_err(|e| SceneError::Sim(e.to_string()))?;
            sim.forward();
        }
    }
    Ok(())
}

/// Lets the objects settle, then checks the placement predicates of `:init` hold.
fn settle_and_check(
    sim: &mut Sim,
    bodies: &Bodies,
    problem: &Problem,
    seed: u64,
) -> Result<(), SceneError> {
    for _ in 0..INIT_SETTLE_STEPS {
        sim.step_action(&SETTLE_ACTION)
            .map_err(|e| SceneError::Sim(e.to_string()))?;
    }
    // The settled state must satisfy the placement predicates of :init.
    let fixtures: Vec<&str> = problem.fixtures.iter().map(|d| d.name.as_str()).collect();
    for p in &problem.init {
        let placed_fixture = matches!(p, Predicate::On(a, _) | Predicate::In(a, _) if fixtures.contains(&a.as_str()));
        if matches!(p, Predicate::On(..) | Predicate::In(..)) && !placed_fixture {
            let holds = goal::eval(sim, bodies, p).map_err(|e| SceneError::Sim(e.to_string()))?;
            if !holds {
                return Err(SceneError::InitViolated {
                    predicate: p.to_string(),
                    seed,
                });
            }
        }
    }
    Ok(())
}

/// The extent of every placed object, by name (scaled instances scaled).
fn extents_by_name(
    library: &AssetLibrary,
    all: &[Placed],
    scales: &BTreeMap<String, f64>,
) -> Result<BTreeMap<String, Extent>, SceneError> {
    let mut by_name = BTreeMap::new();
    for p in all {
        let scale = scales.get(&p.name).copied().unwrap_or(1.0);
        let e = measure_cached(library, &p.fragment)?.scaled(scale);
        by_name.insert(p.name.clone(), e);
    }
    Ok(by_name)
}
