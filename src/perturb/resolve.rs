//! Stage 2: resolve a perturbation against a task (and init) into a typed [`Plan`].
//!
//! Resolution checks what parsing cannot: task names exist, scene names (lights, materials,
//! cameras) exist, asset files exist under the assets root, and distractor kinds are allowed
//! for the task. Every random choice is drawn from a ChaCha8 rng seeded by
//! [`super::episode_seed`]`(seed, task index, init)`, so the same perturbation, task, init and
//! seed give the same plan.

use crate::scene::edit::LightEdit;
use std::path::PathBuf;

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use toml::Spanned;

use super::camera::{CameraPose, TABLE_CENTER_M, ViewShift};
use super::language::{self, DEFAULT_PREFIX, DEFAULT_SUFFIX};
use super::spec::{self, AntiGoalInit, Family, Placement};
use super::texture::Marble;
use super::{PerturbError, Perturbation, episode_seed, shifts};
use crate::bddl::{Predicate, Problem};
use crate::hash::fnv1a64_str;
use crate::task::{Task, TaskRef, TaskRegistry};

/// Names the scene provides, to check perturbation targets against.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SceneNames {
    /// Names of the scene's `<light>`s.
    pub lights: Vec<String>,
    /// Names of the scene's materials.
    pub materials: Vec<String>,
    /// Names of the scene's cameras.
    pub cameras: Vec<String>,
}

impl Default for SceneNames {
    /// The names fixed by the assets contract (`assets/scene_base.xml`).
    fn default() -> Self {
        SceneNames {
            lights: vec!["light_key".into(), "light_fill".into(), "light_top".into()],
            materials: vec![
                "table_mat".into(),
                "table_leg_mat".into(),
                "floor_mat".into(),
            ],
            cameras: vec!["agentview".into(), "eye_in_hand".into()],
        }
    }
}

/// What resolution needs besides the perturbation and the task.
#[derive(Debug, Clone)]
pub struct ResolveContext<'a> {
    /// The suite the perturbation's task references resolve in.
    pub tasks: &'a TaskRegistry,
    /// The perturbation set, for joint and pool members.
    pub set: &'a super::PerturbationSet,
    /// The asset library root; asset paths must exist under it.
    pub assets_root: PathBuf,
    /// The names the scene provides.
    pub scene: SceneNames,
    /// The init (episode) index; seeds per-episode choices.
    pub init: usize,
}

/// A resolved perturbation.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedPerturbation {
    /// The perturbation's id.
    pub id: String,
    /// Its family.
    pub family: Family,
    /// The perturbation's base seed (file `seed`, or the hash of the id).
    pub seed: u64,
    /// What it does.
    pub plan: Plan,
}

impl ResolvedPerturbation {
    /// The trainer's condition label (`docs/trainer.md`): `<family>/<id>` per applied part,
    /// joined by `+` for joint perturbations. Families that rewrite the instruction
    /// (paraphrase, passive, neg_except, anti-goal) are `language`, so the trainer's
    /// `vision` / `language` / `joint` filters see them as such.
    pub fn condition(&self) -> String {
        match &self.plan {
            Plan::Joint(members) => members
                .iter()
                .map(ResolvedPerturbation::condition)
                .collect::<Vec<_>>()
                .join("+"),
            _ => {
                let family = if self.family.is_language() || self.family == Family::AntiGoal {
                    "language"
                } else {
                    self.family.name()
                };
                format!("{family}/{}", self.id)
            }
        }
    }
}

/// What to do to a scene, prompt or goal. The lead's scene code applies the visual parts.
#[derive(Debug, Clone, PartialEq)]
pub enum Plan {
    /// Add distractor objects.
    Distractor(DistractorPlan),
    /// Change lights.
    Lighting(LightingPlan),
    /// Change a material.
    Texture(TexturePlan),
    /// Replace the prompt (paraphrase, passive, neg_except); the goal is unchanged.
    Prompt {
        /// The language family that produced it.
        family: Family,
        /// The new instruction.
        prompt: String,
    },
    /// Replace the whole problem: new instruction, negated goal, maybe a new init.
    AntiGoal {
        /// The rewritten problem.
        problem: Problem,
    },
    /// Move a camera.
    Camera(CameraPlan),
    /// Offset the robot's initial joints.
    RobotInit {
        /// Per-joint offsets added to the initial arm configuration, radians.
        offsets_rad: [f64; 7],
    },
    /// Corrupt one camera's images.
    SensorNoise(SensorNoisePlan),
    /// Move regions and add objects.
    Layout(LayoutPlan),
    /// Recolour or retexture one object.
    ObjectLook(ObjectLookPlan),
    /// Scale one object's visual and collision geometry uniformly.
    ObjectScale {
        /// The object's instance name.
        object: String,
        /// The factor, 0.8–1.25.
        scale: f64,
    },
    /// Replace one object's asset by another kind (same instance name, same pose).
    ObjectSwap {
        /// The object's instance name.
        object: String,
        /// The replacement kind.
        kind: String,
        /// The replacement fragment (exists).
        asset: PathBuf,
    },
    /// Scale one object's mass or friction (the table: friction only).
    ObjectPhysics(ObjectPhysicsPlan),
    /// The members' plans, applied together.
    Joint(Vec<ResolvedPerturbation>),
}

/// Objects to add, and where they may go.
#[derive(Debug, Clone, PartialEq)]
pub struct DistractorPlan {
    /// The objects to add.
    pub objects: Vec<DistractorObject>,
    /// Where they may go.
    pub placement: PlacementPlan,
    /// Minimum gap to other objects and to the nominal path (m).
    pub clearance_m: f64,
    /// Seed for the placement sampler.
    pub seed: u64,
}

/// One added object.
#[derive(Debug, Clone, PartialEq)]
pub struct DistractorObject {
    /// Instance name, e.g. `distractor_mug_1`.
    pub name: String,
    /// Asset kind, e.g. `mug`.
    pub kind: String,
    /// Fragment file (exists).
    pub asset: PathBuf,
}

/// Where distractors may be placed (always in free space off the nominal path).
#[derive(Debug, Clone, PartialEq)]
pub enum PlacementPlan {
    /// Anywhere in the free part of the table.
    Free,
    /// Within `max_dist_m` of the task's target, in x and y.
    NearTarget {
        /// The target's name.
        target: String,
        /// Largest offset from the target centre per axis, metres.
        max_dist_m: f64,
    },
    /// Inside a box.
    Region {
        /// `[x_min, y_min, x_max, y_max]` in the world (= table) frame, metres.
        box_m: [f64; 4],
    },
}

/// Light changes. Absolute values replace; `scale` then multiplies diffuse and specular.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LightingPlan {
    /// Changes to named lights.
    pub lights: Vec<LightChange>,
    /// Change to the headlight.
    pub headlight: Option<LightChange>,
    /// Background colour, RGB 0..1.
    pub skybox_rgb: Option<[f64; 3]>,
}

/// A change to one light (`name` is `headlight` for the headlight).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LightChange {
    /// The light's MJCF name, or `headlight`.
    pub name: String,
    /// The change.
    pub edit: crate::scene::edit::LightEdit,
}

/// A material change.
#[derive(Debug, Clone, PartialEq)]
pub struct TexturePlan {
    /// The material's name.
    pub material: String,
    /// Its new look.
    pub look: TextureLook,
    /// Texture repeat `[u, v]`, if given.
    pub texrepeat: Option<[f64; 2]>,
}

/// How the material looks.
#[derive(Debug, Clone, PartialEq)]
pub enum TextureLook {
    /// A flat colour.
    Flat {
        /// Colour, RGB 0..1.
        rgb: [f64; 3],
    },
    /// Generate with [`super::texture::marble`].
    Marble(Marble),
    /// A PNG under the asset root.
    Image {
        /// The image file (exists).
        path: PathBuf,
    },
}

/// A viewpoint shift of one camera.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraPlan {
    /// The camera's name.
    pub camera: String,
    /// The shift.
    pub shift: ViewShift,
}

impl CameraPlan {
    /// The shifted pose of a camera whose base pose is `base` (pivot: the table centre).
    pub fn apply(&self, base: &CameraPose) -> CameraPose {
        self.shift
            .apply(base, nalgebra::Point3::from(TABLE_CENTER_M))
    }
}

/// Image corruption of one camera's frames (in [`crate::render::noise`]).
pub use crate::render::noise::SensorNoisePlan;

/// Layout shift: regions moved and objects added.
#[derive(Debug, Clone, PartialEq)]
pub struct LayoutPlan {
    /// Per region (full name): the shift `[dx, dy]` of its ranges, metres.
    pub region_shifts: Vec<(String, [f64; 2])>,
    /// The objects added.
    pub added: DistractorPlan,
}

/// The prompt the policy receives under `plan` for `task`.
pub fn apply_language(plan: &Plan, task: &Task) -> String {
    prompt_of(plan).unwrap_or_else(|| task.prompt().to_string())
}

fn prompt_of(plan: &Plan) -> Option<String> {
    match plan {
        Plan::Prompt { prompt, .. } => Some(prompt.clone()),
        Plan::AntiGoal { problem } => Some(problem.language.clone()),
        Plan::Joint(members) => members.iter().find_map(|m| prompt_of(&m.plan)),
        _ => None,
    }
}

/// The problem the scene and the goal checker use under `plan`: the anti-goal's companion
/// problem, or the source with layout shifts applied; otherwise the source unchanged.
pub fn apply_problem(plan: &Plan, source: &Problem) -> Problem {
    match plan {
        Plan::AntiGoal { problem } => problem.clone(),
        Plan::Layout(l) => shifts::apply_region_shifts(source, &l.region_shifts),
        Plan::Joint(members) => members
            .iter()
            .fold(source.clone(), |p, m| apply_problem(&m.plan, &p)),
        _ => source.clone(),
    }
}

/// Stage 2 for one perturbation (not a pool: expand pools first).
pub fn resolve(
    p: &Perturbation,
    task: &Task,
    ctx: &ResolveContext,
) -> Result<ResolvedPerturbation, PerturbError> {
    Resolver {
        ctx,
        task,
        stack: Vec::new(),
    }
    .resolve(p, "")
}

struct Resolver<'a> {
    ctx: &'a ResolveContext<'a>,
    task: &'a Task,
    /// Joint ids being resolved (cycle guard).
    stack: Vec<String>,
}

impl Resolver<'_> {
    fn resolve(
        &mut self,
        p: &Perturbation,
        prefix: &str,
    ) -> Result<ResolvedPerturbation, PerturbError> {
        let spec = &p.spec;
        let seed = spec.seed.unwrap_or_else(|| fnv1a64_str(p.id()));
        let ep_seed = episode_seed(seed, self.task.index, self.ctx.init);
        let mut rng = ChaCha8Rng::seed_from_u64(ep_seed);
        let f = |name: &str| format!("{prefix}{name}");
        let err =
            |span: std::ops::Range<usize>, field: &str, msg: String| p.error(span, &f(field), msg);
        let plan = match spec.family {
            Family::Pool => {
                return Err(err(
                    spec.id.span(),
                    "family",
                    format!("`{}` is a pool; expand it into its members first", p.id()),
                ));
            }
            Family::Distractor => self.distractor(p, prefix, &mut rng)?,
            Family::UnseenDistractor => self.unseen_distractor(p, prefix, &mut rng)?,
            Family::Layout => self.layout(p, prefix, &mut rng)?,
            Family::Lighting => self.lighting(p, prefix)?,
            Family::UnseenLighting => self.unseen_lighting_level(p, prefix, &mut rng)?,
            Family::Texture => self.texture(p, prefix, seed)?,
            Family::UnseenTexture => self.unseen_texture_level(p, prefix, &mut rng)?,
            Family::Paraphrase => self.paraphrase(p, prefix)?,
            Family::Passive | Family::NegExcept => self.templated_prompt(p, prefix)?,
            Family::AntiGoal => self.anti_goal(p, prefix)?,
            Family::Camera => self.camera(p, prefix, &mut rng)?,
            Family::RobotInit => self.robot_init(p, prefix, &mut rng)?,
            Family::SensorNoise => self.sensor_noise(p, prefix, ep_seed)?,
            Family::Joint => self.joint(p, prefix)?,
            Family::ObjectColour => self.object_colour(p, prefix)?,
            Family::ObjectSize => self.object_size(p, prefix, &mut rng)?,
            Family::ObjectSwap => self.object_swap(p, prefix)?,
            Family::ObjectMass | Family::ObjectFriction => self.object_physics(p, prefix)?,
        };
        Ok(ResolvedPerturbation {
            id: p.id().to_string(),
            family: spec.family,
            seed,
            plan,
        })
    }

    fn joint(&mut self, p: &Perturbation, prefix: &str) -> Result<Plan, PerturbError> {
        let j = p.spec.joint.as_ref().ok_or_else(|| missing(p, prefix))?;
        if self.stack.iter().any(|s| s == p.id()) {
            return Err(p.error(
                p.spec.id.span(),
                &format!("{prefix}joint.members"),
                format!(
                    "joint `{}` contains itself (through {})",
                    p.id(),
                    self.stack.join(" -> ")
                ),
            ));
        }
        self.stack.push(p.id().to_string());
        let mut members = Vec::new();
        for (i, m) in j.members.iter().enumerate() {
            let field = format!("{prefix}joint.members[{i}]");
            let member = self.ctx.set.get(m.get_ref()).map_err(|_| {
                p.error(
                    m.span(),
                    &field,
                    format!("unknown perturbation `{}`", m.get_ref()),
                )
            })?;
            if member.family() == Family::Pool {
                return Err(p.error(
                    m.span(),
                    &field,
                    format!(
                        "`{}` is a pool; a joint combines single perturbations",
                        m.get_ref()
                    ),
                ));
            }
            members.push((member.clone(), String::new(), m.span(), field));
        }
        for (i, inline) in p.inline_members().into_iter().enumerate() {
            let field = format!("{prefix}joint.inline[{i}]");
            let span = inline.spec.id.span();
            members.push((inline, format!("{field}."), span, field));
        }
        let mut resolved: Vec<ResolvedPerturbation> = Vec::new();
        for (member, member_prefix, span, field) in members {
            let r = if member.file == p.file {
                self.resolve(&member, &member_prefix)?
            } else {
                // A member from another file: report it against this file's field.
                self.resolve(&member, "").map_err(|e| {
                    p.error(
                        span.clone(),
                        &field,
                        format!("member `{}`: {e}", member.id()),
                    )
                })?
            };
            let mut families = Vec::new();
            flatten_families(&r, &mut families);
            let mut existing = Vec::new();
            for other in &resolved {
                flatten_families(other, &mut existing);
            }
            for fam in &families {
                let changes_prompt = |f: &Family| f.is_language() || *f == Family::AntiGoal;
                if existing.contains(fam) {
                    return Err(p.error(
                        span,
                        &field,
                        format!("family `{fam}` appears twice in the joint"),
                    ));
                }
                if changes_prompt(fam) && existing.iter().any(changes_prompt) {
                    return Err(p.error(
                        span,
                        &field,
                        "only one member of a joint may change the prompt",
                    ));
                }
            }
            resolved.push(r);
        }
        self.stack.pop();
        Ok(Plan::Joint(resolved))
    }

    #[allow(clippy::too_many_arguments)]
    fn distractors(
        &self,
        p: &Perturbation,
        field: &str,
        kinds: &[Spanned<String>],
        asset_dir: &Spanned<spec::AssetPath>,
        count: usize,
        placement: PlacementPlan,
        clearance_m: f64,
        rng: &mut ChaCha8Rng,
    ) -> Result<DistractorPlan, PerturbError> {
        let mut allowed = Vec::new();
        let mut excluded = Vec::new();
        for (i, kind) in kinds.iter().enumerate() {
            let k = kind.get_ref();
            let kfield = format!("{field}.objects[{i}]");
            if k.is_empty() || !k.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
                return Err(p.error(
                    kind.span(),
                    &kfield,
                    format!("object kind `{k}` may use only letters, digits and `_`"),
                ));
            }
            let rel = format!("{}/{k}.xml", asset_dir.get_ref().0.trim_end_matches('/'));
            let asset = self.asset(p, &kfield, kind.span(), &rel)?;
            match kind_excluded(k, self.task) {
                Some(reason) => excluded.push(format!("`{k}` ({reason})")),
                None => allowed.push((k.clone(), asset)),
            }
        }
        if allowed.is_empty() {
            return Err(p.error(
                kinds.first().map_or(0..0, |k| k.span()),
                &format!("{field}.objects"),
                format!(
                    "no object kind may be used as a distractor for task {} `{}`: {}",
                    self.task.index,
                    self.task.name,
                    excluded.join(", ")
                ),
            ));
        }
        allowed.shuffle(rng);
        let objects = (0..count)
            .map(|i| {
                let (kind, asset) = allowed[i % allowed.len()].clone();
                DistractorObject {
                    name: format!("distractor_{kind}_{}", i + 1),
                    kind,
                    asset,
                }
            })
            .collect();
        Ok(DistractorPlan {
            objects,
            placement,
            clearance_m,
            seed: rng.r#gen(),
        })
    }

    /// `rel` under the assets root; the file must exist.
    fn asset(
        &self,
        p: &Perturbation,
        field: &str,
        span: std::ops::Range<usize>,
        rel: &str,
    ) -> Result<PathBuf, PerturbError> {
        spec::AssetPath::check(rel).map_err(|m| p.error(span.clone(), field, m))?;
        let path = self.ctx.assets_root.join(rel);
        if !path.is_file() {
            return Err(p.error(
                span,
                field,
                format!(
                    "asset `{rel}` does not exist under {}",
                    self.ctx.assets_root.display()
                ),
            ));
        }
        Ok(path)
    }

    fn check_material(
        &self,
        p: &Perturbation,
        prefix: &str,
        material: &Spanned<String>,
    ) -> Result<(), PerturbError> {
        if self.ctx.scene.materials.contains(material.get_ref()) {
            return Ok(());
        }
        Err(p.error(
            material.span(),
            &format!("{prefix}texture.material"),
            format!(
                "unknown material `{}` (scene materials: {})",
                material.get_ref(),
                self.ctx.scene.materials.join(", ")
            ),
        ))
    }

    fn check_camera(
        &self,
        p: &Perturbation,
        field: &str,
        camera: &Spanned<String>,
    ) -> Result<(), PerturbError> {
        if self.ctx.scene.cameras.contains(camera.get_ref()) {
            return Ok(());
        }
        Err(p.error(
            camera.span(),
            field,
            format!(
                "unknown camera `{}` (scene cameras: {})",
                camera.get_ref(),
                self.ctx.scene.cameras.join(", ")
            ),
        ))
    }

    fn task_ref<'t>(
        &'t self,
        p: &Perturbation,
        field: &str,
        name: &Spanned<String>,
    ) -> Result<&'t Task, PerturbError> {
        self.ctx
            .tasks
            .get(&TaskRef::parse(name.get_ref()))
            .map_err(|e| {
                p.error(
                    name.span(),
                    field,
                    format!("unknown task `{}`: {e}", name.get_ref()),
                )
            })
    }

    /// The source description for `{object}` (only required when the template uses it).
    fn object(
        &self,
        p: &Perturbation,
        field: &str,
        template: &str,
        prefix: Option<&str>,
        suffix: Option<&str>,
    ) -> Result<String, PerturbError> {
        let (pre, suf) = (
            prefix.unwrap_or(DEFAULT_PREFIX),
            suffix.unwrap_or(DEFAULT_SUFFIX),
        );
        match language::source_description(self.task.prompt(), pre, suf) {
            Some(o) => Ok(o),
            None if !template.contains("{object}") => Ok(String::new()),
            None => Err(p.error(
                p.spec.id.span(),
                &format!("{field}.prefix"),
                format!(
                    "prompt `{}` of task {} is not of the form `{pre}<object>{suf}`",
                    self.task.prompt(),
                    self.task.index
                ),
            )),
        }
    }
}

fn missing(p: &Perturbation, prefix: &str) -> PerturbError {
    let fam = p.family();
    p.error(
        p.spec.id.span(),
        &format!("{prefix}{fam}"),
        format!("family `{fam}` needs its parameter table `[{fam}]`"),
    )
}

fn flatten_families(r: &ResolvedPerturbation, out: &mut Vec<Family>) {
    match &r.plan {
        Plan::Joint(members) => members.iter().for_each(|m| flatten_families(m, out)),
        _ => out.push(r.family),
    }
}

/// The object the goal is about: the first argument of the goal's first atom.
pub fn target_object(problem: &Problem) -> Option<String> {
    problem.goal.names().first().map(|s| s.to_string())
}

/// Why a kind may not be a distractor for `task`: it is the type of an object of interest
/// (the target or the plate), or the instruction names it.
pub fn kind_excluded(kind: &str, task: &Task) -> Option<String> {
    let problem = &task.problem;
    if problem
        .obj_of_interest
        .iter()
        .any(|o| problem.type_of(o) == Some(kind))
    {
        return Some("an object of interest has this type".into());
    }
    let spoken = kind.replace('_', " ").to_lowercase();
    let prompt = format!(" {} ", task.prompt().to_lowercase());
    if prompt.contains(&format!(" {spoken} ")) {
        return Some("the instruction names it".into());
    }
    None
}

/// Procedural unseen lighting: every scene light and the headlight scaled by one intensity
/// factor 1 ± 0.1·level and tinted towards a random hue by 0.06·level.
pub fn unseen_lighting<R: Rng + ?Sized>(
    scene: &SceneNames,
    level: u8,
    rng: &mut R,
) -> LightingPlan {
    let l = f64::from(level.clamp(1, 5));
    let sign = if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
    let k = 1.0 + sign * 0.1 * l;
    let hue = hsv(rng.gen_range(0.0..1.0), 1.0, 1.0);
    let t = 0.06 * l;
    let scale = [0, 1, 2].map(|c| k * ((1.0 - t) + t * hue[c]));
    LightingPlan {
        lights: scene
            .lights
            .iter()
            .map(|n| LightChange {
                name: n.clone(),
                edit: LightEdit {
                    scale: Some(scale),
                    ..LightEdit::default()
                },
            })
            .collect(),
        headlight: Some(LightChange {
            name: "headlight".into(),
            edit: LightEdit {
                scale: Some([k; 3]),
                ..LightEdit::default()
            },
        }),
        skybox_rgb: None,
    }
}

/// Procedural unseen table texture: a flat random colour at levels 1–2, a tinted marble at 3–5
/// with more turbulence at higher levels.
pub fn unseen_texture<R: Rng + ?Sized>(material: String, level: u8, rng: &mut R) -> TexturePlan {
    let l = f64::from(level.clamp(1, 5));
    let h = rng.gen_range(0.0..1.0);
    let look = if level <= 2 {
        TextureLook::Flat {
            rgb: hsv(h, 0.3 + 0.1 * l, rng.gen_range(0.4..0.9)),
        }
    } else {
        TextureLook::Marble(Marble {
            base_rgb: hsv(h, 0.1 * l - 0.2, 0.85),
            vein_rgb: hsv((h + 0.5) % 1.0, 0.5, 0.35),
            stripes: 2.0 + l,
            turbulence: 2.0 + l,
            octaves: 5,
            size_px: 256,
            seed: rng.r#gen(),
        })
    };
    TexturePlan {
        material,
        look,
        texrepeat: None,
    }
}

/// HSV (all in [0, 1]) to RGB.
pub(crate) fn hsv(h: f64, s: f64, v: f64) -> [f64; 3] {
    let h6 = (h.rem_euclid(1.0)) * 6.0;
    let c = v * s;
    let x = c * (1.0 - ((h6 % 2.0) - 1.0).abs());
    let (r, g, b) = match h6 as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [r + m, g + m, b + m]
}

/// The source goal, unwrapped from a one-element `And` (for reports).
pub fn goal_atom(problem: &Problem) -> &Predicate {
    match &problem.goal {
        Predicate::And(v) if v.len() == 1 => &v[0],
        g => g,
    }
}
/// Largest side of a texture image, in pixels.
pub const MAX_TEXTURE_PX: u32 = 4096;

/// A texture image must be a PNG (what MuJoCo reads) of at most [`MAX_TEXTURE_PX`] a side;
/// the size is checked from the header before the image is decoded.
fn check_png(path: &std::path::Path) -> Result<(), String> {
    let reader = image::ImageReader::open(path)
        .and_then(|r| r.with_guessed_format())
        .map_err(|e| format!("cannot read `{}`: {e}", path.display()))?;
    if reader.format() != Some(image::ImageFormat::Png) {
        return Err(format!(
            "`{}` is not a PNG image (MuJoCo textures are PNG files)",
            path.display()
        ));
    }
    let (w, h) = reader
        .into_dimensions()
        .map_err(|e| format!("`{}` is not a readable PNG: {e}", path.display()))?;
    if w == 0 || h == 0 || w > MAX_TEXTURE_PX || h > MAX_TEXTURE_PX {
        return Err(format!(
            "`{}` is {w}x{h} px; textures are 1 to {MAX_TEXTURE_PX} px a side",
            path.display()
        ));
    }
    // The header is sound and the size bounded: decode it all, as MuJoCo will.
    image::ImageReader::open(path)
        .and_then(|r| r.with_guessed_format())
        .map_err(|e| format!("cannot read `{}`: {e}", path.display()))?
        .decode()
        .map_err(|e| format!("`{}` is not a readable PNG: {e}", path.display()))?;
    Ok(())
}

mod family;
mod object;
pub use object::{OBJECT_TEXTURE_PX, ObjectLook, ObjectLookPlan, ObjectPhysicsPlan};
