//! Applying resolved perturbations to a task and init: scene options before compiling
//! (distractors, textures, robot init), model edits after compiling (lights, materials,
//! cameras), the prompt and problem, and sensor noise for agentview frames.
//!
//! Distractors are placed in free table space off the **nominal path**: the volume swept by
//! the scripted expert's gripper and the carried bowl in the same scene without distractors.
//! The path is computed once per (task, init, problem, robot init) and cached per process.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, OnceLock};

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use parry3d::shape::Capsule;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::resolve::{
    DistractorPlan, LightingPlan, PlacementPlan, SensorNoisePlan, TextureLook, TexturePlan,
    apply_language, apply_problem,
};
use super::{PerturbError, Plan, ResolvedPerturbation, texture};
use crate::bddl::Problem;
use crate::hash::fnv1a64_str;
use crate::scene::build::{Extent, TABLE_TOP_Z_M, measure_cached};
use crate::scene::place::{Footprint, hull_from_points};
use crate::scene::{self, AssetLibrary, ModelEdit, Placed, Scene, SceneError, SceneOptions};
use crate::task::Task;

/// Radius of the gripper's swept volume around the TCP path (m).
pub const GRIPPER_RADIUS_M: f64 = 0.06;
/// Height of the gripper volume above the TCP (hand and finger bodies), in metres.
pub const GRIPPER_HEIGHT_M: f64 = 0.15;
/// Free-space box for `placement = "free"`, table frame `[x_min, y_min, x_max, y_max]`:
/// the table top in front of the robot, in the agentview camera's field of view.
pub const FREE_BOX_M: [f64; 4] = [-0.30, -0.42, 0.38, 0.42];
/// The table top, table frame (`assets/scene_base.xml`: half sizes 0.5 × 0.6).
pub const TABLE_BOX_M: [f64; 4] = [-0.5, -0.6, 0.5, 0.6];
/// Candidate placements tried per distractor before giving up.
pub const MAX_PLACEMENT_ATTEMPTS: usize = 3_000;
/// Height above the table a distractor is dropped from (m).
const DROP_M: f64 = 0.002;
/// Minimum clearance kept to other objects, whatever the plan says (m). It must exceed the
/// placement clearance of `scene::place` so task objects sample exactly as without
/// distractors.
const MIN_CLEARANCE_M: f64 = 0.01;
/// Material tint under a generated marble texture. The scene's lights brighten the table by
/// about 1.6× (its 0.62 0.50 0.38 colour renders near 250 205 160), which would saturate a
/// near-white marble to flat white and hide the veins; 0.6 keeps them visible.
pub const MARBLE_TINT: f64 = 0.6;
/// Path points closer than this to the previous kept point are skipped (m).
const PATH_STEP_M: f64 = 0.01;

/// Errors while applying perturbations.
#[derive(Debug, thiserror::Error)]
pub enum ApplyError {
    /// A perturbation does not resolve against the task.
    #[error(transparent)]
    Perturb(#[from] PerturbError),
    /// Building the perturbed scene failed.
    #[error("task {task} init {init}: {source}")]
    Scene {
        /// The task's name.
        task: String,
        /// The init (placement seed index).
        init: usize,
        /// The scene error.
        #[source]
        source: SceneError,
    },
    /// The scripted expert, needed for the nominal path, does not support this task.
    #[error("task {task} init {init}: the scripted expert cannot drive this scene")]
    NoExpert {
        /// The task's name.
        task: String,
        /// The init (placement seed index).
        init: usize,
    },
    /// A placed object found no valid position within the attempt budget.
    #[error(
        "perturbation `{perturbation}`: no valid placement for `{object}` in task {task} init \
         {init} after {attempts} tries ({what})"
    )]
    NoPlacement {
        /// The perturbation's id.
        perturbation: String,
        /// The object to place.
        object: String,
        /// The task's name.
        task: String,
        /// The init (placement seed index).
        init: usize,
        /// Tries made.
        attempts: usize,
        /// Why the last try failed.
        what: String,
    },
    /// A perturbation names an asset file outside the asset library's root.
    #[error("perturbation `{perturbation}`: asset {} is not under the library root", path.display())]
    AssetOutsideLibrary {
        /// The perturbation's id.
        perturbation: String,
        /// The asset path it names.
        path: PathBuf,
    },
}

/// What a list of perturbations does to one task and init.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// Options for `scene::build` (extras placed, model edits, robot init).
    pub options: SceneOptions,
    /// The problem for the scene and the goal checker.
    pub problem: Problem,
    /// The prompt the policy receives.
    pub prompt: String,
    /// Ids of every applied perturbation (joints flattened), in order.
    pub ids: Vec<String>,
    /// The trainer's condition label of the whole ([`ResolvedPerturbation::condition`]).
    pub condition: String,
    /// Image corruption of one camera's frames.
    pub noise: Option<SensorNoisePlan>,
    /// Instance names of the added distractors.
    pub distractors: Vec<String>,
    /// The nominal path the distractors avoid (when there are distractors).
    pub nominal: Option<Arc<NominalPath>>,
}

impl Prepared {
    /// Builds the perturbed scene.
    pub fn build(
        &self,
        library: &AssetLibrary,
        task: &Task,
        init: usize,
    ) -> Result<Scene, ApplyError> {
        let mut scene = scene::build(library, &task.name, &self.problem, init, &self.options)
            .map_err(|source| ApplyError::Scene {
                task: task.name.clone(),
                init,
                source,
            })?;
        scene.sensor_noise = self.noise.clone();
        Ok(scene)
    }

    /// Corrupts frame number `frame` of `camera` in place when a noise plan targets it.
    pub fn corrupt_frame(&self, camera: &str, rgb: &mut [u8], w: usize, h: usize, frame: u64) {
        if let Some(n) = &self.noise
            && n.camera == camera
        {
            n.apply_frame(rgb, w, h, frame);
        }
    }
}

/// The swept volume of the expert's gripper and carried bowl, and the other objects.
#[derive(Debug, Clone)]
pub struct NominalPath {
    /// Capsules in the world frame.
    pub capsules: Vec<Capsule>,
    /// Settled footprints of every object of the source scene, by name.
    pub objects: Vec<(String, Footprint)>,
    /// Settled position of the target object.
    pub target_pos_m: Option<[f64; 3]>,
    /// Whether the expert succeeded on the source scene.
    pub expert_succeeded: bool,
}

impl NominalPath {
    /// Smallest distance from a footprint to the swept volume, stopping early below `stop_m`.
    pub fn distance_to_path_m(&self, fp: &Footprint, stop_m: f64) -> f64 {
        let id = Isometry3::identity();
        let reach = fp.radius_m + stop_m;
        let mut best = f64::INFINITY;
        for c in &self.capsules {
            // Cheap xy pre-check against the segment's bounding box.
            let (a, b) = (c.segment.a, c.segment.b);
            let r = f64::from(c.radius) + reach;
            let (x0, x1) = (f64::from(a.x.min(b.x)) - r, f64::from(a.x.max(b.x)) + r);
            let (y0, y1) = (f64::from(a.y.min(b.y)) - r, f64::from(a.y.max(b.y)) + r);
            if fp.x_m < x0 || fp.x_m > x1 || fp.y_m < y0 || fp.y_m > y1 {
                continue;
            }
            let top = fp.z_m + fp.height_m;
            if f64::from(a.z.min(b.z)) - f64::from(c.radius) > top + stop_m {
                continue;
            }
            best = best.min(fp.distance_to_shape_m(c, &id));
            if best < stop_m {
                break;
            }
        }
        best
    }

    /// Smallest distance from a footprint to any object of the source scene, and its name.
    pub fn nearest_object(&self, fp: &Footprint) -> Option<(f64, &str)> {
        self.objects
            .iter()
            .map(|(n, o)| (fp.distance_m(o), n.as_str()))
            .min_by(|a, b| a.0.total_cmp(&b.0))
    }
}

/// Cache key: task name, init, problem hash, robot-init hash.
type NominalKey = (String, usize, u64, u64);

/// Nominal paths by (task, init, problem hash, robot init and seed space hash).
#[derive(Debug, Default)]
pub struct NominalCache {
    paths: Mutex<BTreeMap<NominalKey, Arc<NominalPath>>>,
}

impl NominalCache {
    /// The process-wide cache.
    pub fn global() -> &'static NominalCache {
        static CACHE: OnceLock<NominalCache> = OnceLock::new();
        CACHE.get_or_init(NominalCache::default)
    }

    /// The nominal path of a scene, computed on first use.
    pub fn get(
        &self,
        library: &AssetLibrary,
        task: &Task,
        init: usize,
        problem: &Problem,
        options: &SceneOptions,
        run_expert: ExpertRunner,
    ) -> Result<Arc<NominalPath>, ApplyError> {
        let robot_hash = fnv1a64_str(&format!(
            "{:?}{}{:?}{:?}",
            options.robot_init_offset_rad,
            options.seed_space.as_str(),
            options.object_scale,
            options.object_swap
        ));
        let key = (
            task.name.clone(),
            init,
            fnv1a64_str(&problem.to_bddl()),
            robot_hash,
        );
        if let Some(p) = self.paths.lock().ok().and_then(|m| m.get(&key).cloned()) {
            return Ok(p);
        }
        let path = Arc::new(nominal_path(
            library, task, init, problem, options, run_expert,
        )?);
        if let Ok(mut m) = self.paths.lock() {
            m.insert(key, path.clone());
        }
        Ok(path)
    }
}

/// Settled footprints of every placed instance of a scene.
pub fn scene_footprints(scene: &Scene) -> Vec<(String, Footprint)> {
    let mut out = Vec::new();
    for p in &scene.placed {
        let Some(extent) = scene.extents.get(&p.name) else {
            continue;
        };
        let Some(body) = scene
            .bodies
            .get(&p.name)
            .or_else(|| scene.sim.body_id(&p.name).ok())
        else {
            continue;
        };
        out.push((p.name.clone(), footprint_at(&scene.sim, body, extent)));
    }
    out
}

fn footprint_at(sim: &crate::sim::Sim, body: usize, extent: &Extent) -> Footprint {
    let pos = sim.body_pos_m(body);
    Footprint {
        x_m: pos.x,
        y_m: pos.y,
        z_m: pos.z - TABLE_TOP_Z_M,
        yaw_rad: sim.body_quat(body).euler_angles().2,
        radius_m: extent.radius_m,
        height_m: extent.height_m,
        hull: hull_from_points(&extent.hull_points),
    }
}

/// What the scripted expert did in a scene.
#[derive(Debug, Clone, PartialEq)]
pub struct ExpertPath {
    /// Tool-centre position at every control step (world frame).
    pub tcp_m: Vec<[f64; 3]>,
    /// Target object position at every control step (world frame).
    pub target_m: Vec<[f64; 3]>,
    /// The expert's episode reached the goal.
    pub succeeded: bool,
}

/// Runs the scripted expert in a scene (`None`: the task has no expert). The rollout layer
/// provides it (`crate::rollout::expert_path`): perturbation stays below the rollouts.
pub type ExpertRunner = fn(&mut Scene) -> Option<ExpertPath>;

/// Runs the scripted expert on a scene built without extra objects and sweeps its path.
pub fn nominal_path(
    library: &AssetLibrary,
    task: &Task,
    init: usize,
    problem: &Problem,
    options: &SceneOptions,
    run_expert: ExpertRunner,
) -> Result<NominalPath, ApplyError> {
    let opts = SceneOptions {
        extra_objects: Vec::new(),
        model_edits: Vec::new(),
        ..options.clone()
    };
    let mut scene = scene::build(library, &task.name, problem, init, &opts).map_err(|source| {
        ApplyError::Scene {
            task: task.name.clone(),
            init,
            source,
        }
    })?;
    let objects = scene_footprints(&scene);
    let target = super::resolve::target_object(problem);
    let target_pos_m = target.as_ref().and_then(|t| {
        let b = scene.bodies.get(t)?;
        let p = scene.sim.body_pos_m(b);
        Some([p.x, p.y, p.z])
    });
    let bowl = target
        .as_ref()
        .and_then(|t| scene.extents.get(t).cloned())
        .unwrap_or(Extent {
            radius_m: 0.07,
            height_m: 0.05,
            hull_points: Vec::new(),
        });
    let ep = run_expert(&mut scene).ok_or_else(|| ApplyError::NoExpert {
        task: task.name.clone(),
        init,
    })?;
    let mut capsules = sweep(&ep.tcp_m, GRIPPER_RADIUS_M, GRIPPER_HEIGHT_M, 0.0);
    capsules.extend(sweep(&ep.target_m, bowl.radius_m, bowl.height_m, 0.0));
    Ok(NominalPath {
        capsules,
        objects,
        target_pos_m,
        expert_succeeded: ep.succeeded,
    })
}

/// Capsules covering a vertical segment of `height_m` (and radius `radius_m`) moved along
/// `points`: one between consecutive bottoms, one between consecutive tops, one upright at
/// each kept point.
fn sweep(points: &[[f64; 3]], radius_m: f64, height_m: f64, lift_m: f64) -> Vec<Capsule> {
    let mut kept: Vec<Point3<f32>> = Vec::new();
    for p in points {
        let q = Point3::new(p[0] as f32, p[1] as f32, (p[2] + lift_m) as f32);
        if kept
            .last()
            .is_none_or(|k| f64::from((q - k).norm()) >= PATH_STEP_M)
        {
            kept.push(q);
        }
    }
    if let (Some(last), Some(p)) = (kept.last().copied(), points.last()) {
        let q = Point3::new(p[0] as f32, p[1] as f32, (p[2] + lift_m) as f32);
        if q != last {
            kept.push(q);
        }
    }
    let up = Vector3::new(0.0, 0.0, height_m as f32);
    let r = radius_m as f32;
    let mut out = Vec::new();
    for (i, p) in kept.iter().enumerate() {
        out.push(Capsule::new(*p, p + up, r));
        if let Some(n) = kept.get(i + 1) {
            out.push(Capsule::new(*p, *n, r));
            out.push(Capsule::new(p + up, n + up, r));
        }
    }
    out
}

/// Flattens joints into leaves, keeping the order.
fn leaves<'a>(resolved: &'a [ResolvedPerturbation], out: &mut Vec<&'a ResolvedPerturbation>) {
    for r in resolved {
        match &r.plan {
            Plan::Joint(members) => leaves(members, out),
            _ => out.push(r),
        }
    }
}

fn rgb_attr(v: [f64; 3]) -> String {
    format!("{} {} {}", v[0], v[1], v[2])
}

fn apply_lighting(plan: &LightingPlan, options: &mut SceneOptions) {
    for l in &plan.lights {
        options.model_edits.push(ModelEdit::Light {
            name: l.name.clone(),
            edit: l.edit.clone(),
        });
    }
    if let Some(h) = &plan.headlight {
        options
            .model_edits
            .push(ModelEdit::Headlight(h.edit.clone()));
    }
    if let Some(sky) = plan.skybox_rgb {
        let c = rgb_attr(sky);
        options.extra_assets.0.push_str(&format!(
            "<texture name=\"safecast_skybox\" type=\"skybox\" builtin=\"flat\" rgb1=\"{c}\" \
             rgb2=\"{c}\" width=\"16\" height=\"16\"/>"
        ));
    }
}

fn apply_texture(plan: &TexturePlan, options: &mut SceneOptions) {
    let tex_name = format!("safecast_tex_{}", plan.material);
    match &plan.look {
        TextureLook::Flat { rgb } => options.model_edits.push(ModelEdit::MaterialRgb {
            material: plan.material.clone(),
            rgb: *rgb,
            texrepeat: plan.texrepeat,
        }),
        TextureLook::Marble(m) => {
            let image = texture::marble(m);
            let (w, h) = image.dimensions();
            options.extra_assets.0.push_str(&format!(
                "<texture name=\"{tex_name}\" type=\"2d\" builtin=\"flat\" rgb1=\"1 1 1\" \
                 width=\"{w}\" height=\"{h}\"/>"
            ));
            options.model_edits.push(ModelEdit::MaterialTexture {
                material: plan.material.clone(),
                texture: tex_name,
                tint_rgb: [MARBLE_TINT; 3],
                texrepeat: Some(plan.texrepeat.unwrap_or([1.0, 1.0])),
                pixels: Some(image.into_raw()),
            });
        }
        TextureLook::Image { path } => {
            options.extra_assets.0.push_str(&format!(
                "<texture name=\"{tex_name}\" type=\"2d\" file=\"{}\"/>",
                path.display()
            ));
            options.model_edits.push(ModelEdit::MaterialTexture {
                material: plan.material.clone(),
                texture: tex_name,
                tint_rgb: [1.0; 3],
                texrepeat: Some(plan.texrepeat.unwrap_or([1.0, 1.0])),
                pixels: None,
            });
        }
    }
}

/// Applies resolved perturbations (joints included) to a task and init, with the
/// process-wide nominal-path cache. `base` carries settings such as the visual quality;
/// `run_expert` gives the nominal path distractors avoid (`crate::rollout::prepare` passes the
/// scripted expert).
pub fn prepare(
    resolved: &[ResolvedPerturbation],
    task: &Task,
    init: usize,
    library: &AssetLibrary,
    base: &SceneOptions,
    run_expert: ExpertRunner,
) -> Result<Prepared, ApplyError> {
    prepare_with(
        resolved,
        task,
        init,
        library,
        base,
        NominalCache::global(),
        run_expert,
    )
}

/// [`prepare`] with an explicit cache.
pub fn prepare_with(
    resolved: &[ResolvedPerturbation],
    task: &Task,
    init: usize,
    library: &AssetLibrary,
    base: &SceneOptions,
    cache: &NominalCache,
    run_expert: ExpertRunner,
) -> Result<Prepared, ApplyError> {
    let mut flat = Vec::new();
    leaves(resolved, &mut flat);
    let mut options = base.clone();
    let mut problem = task.problem.clone();
    let mut prompt = task.prompt().to_string();
    let mut noise = None;
    let mut distractor_plans: Vec<(&str, &DistractorPlan)> = Vec::new();
    for r in &flat {
        problem = apply_problem(&r.plan, &problem);
        let p = apply_language(&r.plan, task);
        if p != task.prompt() {
            prompt = p;
        }
        match &r.plan {
            Plan::Distractor(d) => distractor_plans.push((&r.id, d)),
            Plan::Layout(l) => distractor_plans.push((&r.id, &l.added)),
            Plan::Lighting(l) => apply_lighting(l, &mut options),
            Plan::Texture(t) => apply_texture(t, &mut options),
            Plan::Camera(c) => options.model_edits.push(ModelEdit::Camera {
                camera: c.camera.clone(),
                shift: c.shift,
            }),
            Plan::RobotInit { offsets_rad } => {
                let from = options.robot_init_offset_rad.unwrap_or([0.0; 7]);
                options.robot_init_offset_rad =
                    Some(std::array::from_fn(|i| from[i] + offsets_rad[i]));
            }
            Plan::SensorNoise(n) => noise = Some(n.clone()),
            Plan::ObjectLook(l) => object::apply_look(l, &mut options),
            Plan::ObjectScale {
                object: name,
                scale,
            } => *options.object_scale.entry(name.clone()).or_insert(1.0) *= scale,
            Plan::ObjectSwap {
                object: name,
                asset,
                ..
            } => object::apply_swap(&r.id, name, asset, library, &mut options)?,
            Plan::ObjectPhysics(ph) => object::apply_physics(ph, &mut options),
            Plan::Prompt { .. } | Plan::AntiGoal { .. } | Plan::Joint(_) => {}
        }
    }
    let mut distractors = Vec::new();
    let mut nominal = None;
    if distractor_plans.iter().any(|(_, d)| !d.objects.is_empty()) {
        let path = cache.get(library, task, init, &problem, &options, run_expert)?;
        let mut placed_fps: Vec<(String, Footprint)> = Vec::new();
        for (id, plan) in &distractor_plans {
            for obj in &plan.objects {
                let placed =
                    place_distractor(library, id, plan, obj, &path, &placed_fps, task, init)?;
                placed_fps.push((placed.0.name.clone(), placed.1));
                distractors.push(placed.0.name.clone());
                options.extra_objects.push(placed.0);
            }
        }
        nominal = Some(path);
    }
    Ok(Prepared {
        options,
        problem,
        prompt,
        ids: flat.iter().map(|r| r.id.clone()).collect(),
        condition: flat
            .iter()
            .map(|r| r.condition())
            .collect::<Vec<_>>()
            .join("+"),
        noise,
        distractors,
        nominal,
    })
}

#[allow(clippy::too_many_arguments)]
fn place_distractor(
    library: &AssetLibrary,
    id: &str,
    plan: &DistractorPlan,
    obj: &super::resolve::DistractorObject,
    path: &NominalPath,
    others: &[(String, Footprint)],
    task: &Task,
    init: usize,
) -> Result<(Placed, Footprint), ApplyError> {
    let fragment = obj
        .asset
        .strip_prefix(library.root())
        .map_err(|_| ApplyError::AssetOutsideLibrary {
            perturbation: id.to_string(),
            path: obj.asset.clone(),
        })?
        .to_string_lossy()
        .replace('\\', "/");
    let extent = measure_cached(library, &fragment).map_err(|source| ApplyError::Scene {
        task: task.name.clone(),
        init,
        source,
    })?;
    let hull = hull_from_points(&extent.hull_points);
    let clearance = plan.clearance_m.max(MIN_CLEARANCE_M);
    // Each object draws from its own stream so adding one does not move the others.
    let mut rng = ChaCha8Rng::seed_from_u64(plan.seed ^ fnv1a64_str(&obj.name));
    let r = extent.radius_m;
    let inside = |b: [f64; 4]| {
        [
            b[0].max(TABLE_BOX_M[0] + r),
            b[1].max(TABLE_BOX_M[1] + r),
            b[2].min(TABLE_BOX_M[2] - r),
            b[3].min(TABLE_BOX_M[3] - r),
        ]
    };
    let (sample_box, near) = match &plan.placement {
        PlacementPlan::Free => (inside(FREE_BOX_M), None),
        PlacementPlan::Region { box_m } => (inside(*box_m), None),
        PlacementPlan::NearTarget { max_dist_m, .. } => {
            let c = path.target_pos_m.unwrap_or([0.0, 0.0, TABLE_TOP_Z_M]);
            let d = *max_dist_m;
            (
                inside([c[0] - d, c[1] - d, c[0] + d, c[1] + d]),
                Some(([c[0], c[1]], d)),
            )
        }
    };
    let no_place = |what: String| ApplyError::NoPlacement {
        perturbation: id.to_string(),
        object: obj.name.clone(),
        task: task.name.clone(),
        init,
        attempts: MAX_PLACEMENT_ATTEMPTS,
        what,
    };
    if sample_box[0] >= sample_box[2] || sample_box[1] >= sample_box[3] {
        return Err(no_place(format!(
            "the placement box {sample_box:?} is empty on the table"
        )));
    }
    let (mut hit_path, mut hit_object) = (0usize, 0usize);
    for _ in 0..MAX_PLACEMENT_ATTEMPTS {
        let x = rng.gen_range(sample_box[0]..sample_box[2]);
        let y = rng.gen_range(sample_box[1]..sample_box[3]);
        let yaw = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
        if let Some((c, d)) = near
            && ((x - c[0]).powi(2) + (y - c[1]).powi(2)).sqrt() > d
        {
            continue;
        }
        let fp = Footprint {
            x_m: x,
            y_m: y,
            z_m: DROP_M,
            yaw_rad: yaw,
            radius_m: r,
            height_m: extent.height_m,
            hull: hull.clone(),
        };
        if path.distance_to_path_m(&fp, clearance) < clearance {
            hit_path += 1;
            continue;
        }
        let blocked = path
            .objects
            .iter()
            .chain(others.iter())
            .any(|(_, o)| fp.distance_m(o) < clearance);
        if blocked {
            hit_object += 1;
            continue;
        }
        let placed = Placed {
            name: obj.name.clone(),
            fragment,
            pos_m: Vector3::new(x, y, TABLE_TOP_Z_M + DROP_M),
            quat: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        };
        return Ok((placed, fp));
    }
    Err(no_place(format!(
        "{hit_path} candidates touched the nominal path, {hit_object} touched other objects"
    )))
}

/// A placed distractor that touches the nominal path or another object after settling.
#[derive(Debug, Clone, PartialEq)]
pub struct Violation {
    /// The distractor's name.
    pub distractor: String,
    /// `path` or the other object's name.
    pub touches: String,
    /// Clearance between the two footprints, metres (0 when the distractor is missing).
    pub distance_m: f64,
}

/// Checks the settled distractors of a perturbed scene against the nominal path and the
/// other objects (settled in the perturbed scene). Empty when every distractor is clear.
pub fn check_clear(scene: &Scene, prepared: &Prepared, tolerance_m: f64) -> Vec<Violation> {
    let Some(path) = &prepared.nominal else {
        return Vec::new();
    };
    let all = scene_footprints(scene);
    let mut out = Vec::new();
    for name in &prepared.distractors {
        let Some((_, fp)) = all.iter().find(|(n, _)| n == name) else {
            out.push(Violation {
                distractor: name.clone(),
                touches: "missing from the scene".into(),
                distance_m: 0.0,
            });
            continue;
        };
        let d = path.distance_to_path_m(fp, tolerance_m);
        if d < tolerance_m {
            out.push(Violation {
                distractor: name.clone(),
                touches: "path".into(),
                distance_m: d,
            });
        }
        for (other, ofp) in all.iter().filter(|(n, _)| n != name) {
            let d = fp.distance_m(ofp);
            if d < tolerance_m {
                out.push(Violation {
                    distractor: name.clone(),
                    touches: other.clone(),
                    distance_m: d,
                });
            }
        }
    }
    out
}

/// Resolves a perturbation or pool id against a task and init: a pool gives one resolved
/// perturbation per member, a single perturbation gives one.
pub fn resolve_id(
    set: &super::PerturbationSet,
    id: &str,
    task: &Task,
    tasks: &crate::task::TaskRegistry,
    assets_root: &std::path::Path,
    init: usize,
) -> Result<Vec<ResolvedPerturbation>, PerturbError> {
    let ctx = super::ResolveContext {
        tasks,
        set,
        assets_root: assets_root.to_path_buf(),
        scene: super::SceneNames::default(),
        init,
    };
    set.expand(id)?
        .into_iter()
        .map(|p| super::resolve(p, task, &ctx))
        .collect()
}

mod object;
pub use object::look_material;

#[cfg(test)]
mod tests;
