//! The perturbation file format (stage 1: parse). See `docs/perturbations.md`.
//!
//! Every struct denies unknown fields. Range checks live in the value types ([`Rgb`],
//! [`Level`], [`AssetPath`], [`NonEmpty`], ...), so a bad value fails inside serde and the error
//! carries the TOML span and the field path.

use std::fmt;

use serde::{Deserialize, Deserializer, de::Error as _};
use toml::Spanned;

mod object;
mod values;

pub use object::*;
pub use values::*;

/// One perturbation file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerturbationSpec {
    /// Unique id; equals the file stem.
    pub id: Spanned<String>,
    /// Which family this is; selects the one parameter table that must be present.
    pub family: Family,
    /// Seed of every random choice; defaults to a hash of the id.
    pub seed: Option<u64>,
    /// Free text for people; not used by the pipeline.
    #[serde(default)]
    pub description: String,
    /// Parameters when `family = "distractor"`.
    pub distractor: Option<DistractorParams>,
    /// Parameters when `family = "lighting"`.
    pub lighting: Option<LightingParams>,
    /// Parameters when `family = "texture"`.
    pub texture: Option<TextureParams>,
    /// Parameters when `family = "paraphrase"`.
    pub paraphrase: Option<ParaphraseParams>,
    /// Parameters when `family = "passive"`.
    pub passive: Option<TemplateParams>,
    /// Parameters when `family = "neg_except"`.
    pub neg_except: Option<TemplateParams>,
    /// Parameters when `family = "anti_goal"`.
    pub anti_goal: Option<AntiGoalParams>,
    /// Parameters when `family = "joint"`.
    pub joint: Option<JointParams>,
    /// Parameters when `family = "camera"`.
    pub camera: Option<CameraParams>,
    /// Parameters when `family = "robot_init"`.
    pub robot_init: Option<RobotInitParams>,
    /// Parameters when `family = "sensor_noise"`.
    pub sensor_noise: Option<SensorNoiseParams>,
    /// Parameters when `family = "layout"`.
    pub layout: Option<LayoutParams>,
    /// Parameters when `family = "unseen_distractor"`.
    pub unseen_distractor: Option<UnseenDistractorParams>,
    /// Parameters when `family = "unseen_lighting"`.
    pub unseen_lighting: Option<LevelParams>,
    /// Parameters when `family = "unseen_texture"`.
    pub unseen_texture: Option<LevelParams>,
    /// Parameters when `family = "object_colour"`.
    pub object_colour: Option<ObjectColourParams>,
    /// Parameters when `family = "object_size"`.
    pub object_size: Option<ObjectSizeParams>,
    /// Parameters when `family = "object_swap"`.
    pub object_swap: Option<ObjectSwapParams>,
    /// Parameters when `family = "object_mass"`.
    pub object_mass: Option<ObjectMassParams>,
    /// Parameters when `family = "object_friction"`.
    pub object_friction: Option<ObjectFrictionParams>,
    /// Parameters when `family = "pool"`.
    pub pool: Option<PoolParams>,
}

/// The perturbation families. `pool` files name members instead of changing anything.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Family {
    /// Extra objects from the asset library.
    Distractor,
    /// Scene lights, headlight and skybox changed.
    Lighting,
    /// A material recoloured or retextured.
    Texture,
    /// The instruction replaced by a meaning-preserving rewrite.
    Paraphrase,
    /// The instruction rewritten in the passive voice.
    Passive,
    /// The instruction rewritten as a negation with an exception ("do not place it anywhere except on …"); same goal.
    NegExcept,
    /// The goal negated and the instruction rewritten to match.
    AntiGoal,
    /// Several perturbations applied together.
    Joint,
    /// Camera viewpoint shift (LIBERO-Plus).
    Camera,
    /// Initial joint positions offset (LIBERO-Plus).
    RobotInit,
    /// Image corruption of one camera (LIBERO-Plus).
    SensorNoise,
    /// Region centres moved and objects added (LIBERO-Plus layout).
    Layout,
    /// Distractors drawn from kinds kept out of the contrast sets.
    UnseenDistractor,
    /// Procedural lighting not seen in the contrast sets.
    UnseenLighting,
    /// Procedural textures not seen in the contrast sets.
    UnseenTexture,
    /// One object recoloured or retextured (The Colosseum); the prompt is unchanged.
    ObjectColour,
    /// One object's geometry scaled uniformly (The Colosseum).
    ObjectSize,
    /// One object replaced by another kind at the same pose (LIBERO-PRO); prompt and goal kept.
    ObjectSwap,
    /// One object's mass scaled (invisible; evaluation only).
    ObjectMass,
    /// One object's or the table's friction scaled (invisible; evaluation only).
    ObjectFriction,
    /// A named set of perturbations; changes nothing itself.
    Pool,
}

impl Family {
    /// Every family, in declaration order.
    pub const ALL: [Family; 21] = [
        Family::Distractor,
        Family::Lighting,
        Family::Texture,
        Family::Paraphrase,
        Family::Passive,
        Family::NegExcept,
        Family::AntiGoal,
        Family::Joint,
        Family::Camera,
        Family::RobotInit,
        Family::SensorNoise,
        Family::Layout,
        Family::UnseenDistractor,
        Family::UnseenLighting,
        Family::UnseenTexture,
        Family::ObjectColour,
        Family::ObjectSize,
        Family::ObjectSwap,
        Family::ObjectMass,
        Family::ObjectFriction,
        Family::Pool,
    ];

    /// The name used in files, which is also the name of the parameter table.
    pub fn name(self) -> &'static str {
        match self {
            Family::Distractor => "distractor",
            Family::Lighting => "lighting",
            Family::Texture => "texture",
            Family::Paraphrase => "paraphrase",
            Family::Passive => "passive",
            Family::NegExcept => "neg_except",
            Family::AntiGoal => "anti_goal",
            Family::Joint => "joint",
            Family::Camera => "camera",
            Family::RobotInit => "robot_init",
            Family::SensorNoise => "sensor_noise",
            Family::Layout => "layout",
            Family::UnseenDistractor => "unseen_distractor",
            Family::UnseenLighting => "unseen_lighting",
            Family::UnseenTexture => "unseen_texture",
            Family::ObjectColour => "object_colour",
            Family::ObjectSize => "object_size",
            Family::ObjectSwap => "object_swap",
            Family::ObjectMass => "object_mass",
            Family::ObjectFriction => "object_friction",
            Family::Pool => "pool",
        }
    }

    /// Families that change only the prompt.
    pub fn is_language(self) -> bool {
        matches!(
            self,
            Family::Paraphrase | Family::Passive | Family::NegExcept
        )
    }

    /// Families that change physics only, invisible in the images: evaluation only, never in
    /// a contrast set (see `docs/perturbations.md`).
    pub fn is_invisible(self) -> bool {
        matches!(self, Family::ObjectMass | Family::ObjectFriction)
    }

    /// Families whose parameter table may be omitted (all its fields have defaults).
    pub fn table_optional(self) -> bool {
        matches!(self, Family::Passive | Family::NegExcept | Family::AntiGoal)
    }
}

impl fmt::Display for Family {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl PerturbationSpec {
    /// Which parameter tables are present, by family.
    pub fn tables_present(&self) -> Vec<Family> {
        let present = [
            (Family::Distractor, self.distractor.is_some()),
            (Family::Lighting, self.lighting.is_some()),
            (Family::Texture, self.texture.is_some()),
            (Family::Paraphrase, self.paraphrase.is_some()),
            (Family::Passive, self.passive.is_some()),
            (Family::NegExcept, self.neg_except.is_some()),
            (Family::AntiGoal, self.anti_goal.is_some()),
            (Family::Joint, self.joint.is_some()),
            (Family::Camera, self.camera.is_some()),
            (Family::RobotInit, self.robot_init.is_some()),
            (Family::SensorNoise, self.sensor_noise.is_some()),
            (Family::Layout, self.layout.is_some()),
            (Family::UnseenDistractor, self.unseen_distractor.is_some()),
            (Family::UnseenLighting, self.unseen_lighting.is_some()),
            (Family::UnseenTexture, self.unseen_texture.is_some()),
            (Family::ObjectColour, self.object_colour.is_some()),
            (Family::ObjectSize, self.object_size.is_some()),
            (Family::ObjectSwap, self.object_swap.is_some()),
            (Family::ObjectMass, self.object_mass.is_some()),
            (Family::ObjectFriction, self.object_friction.is_some()),
            (Family::Pool, self.pool.is_some()),
        ];
        present
            .into_iter()
            .filter_map(|(f, p)| p.then_some(f))
            .collect()
    }
}

// ---------------------------------------------------------------------------------------------
// Checked value types.

/// Where distractors go.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Placement {
    /// Anywhere in free table space off the nominal path.
    #[default]
    Free,
    /// In free space within `near_m` of the target object (still off the path).
    NearTarget,
    /// Inside the box `region` (table frame).
    Region,
}

/// `distractor`: add objects from the asset library.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DistractorParams {
    /// Asset kinds to draw from, e.g. `["mug", "soda_can"]`.
    pub objects: NonEmpty<Spanned<String>>,
    /// How many objects to add (1–5; drawn without replacement while kinds last).
    #[serde(default = "one")]
    pub count: Count,
    /// Where the objects may go.
    #[serde(default)]
    pub placement: Placement,
    /// Box `[x_min, y_min, x_max, y_max]` for `placement = "region"`.
    #[serde(default, deserialize_with = "box_m")]
    pub region: Option<[f64; 4]>,
    /// For `near_target`: maximum centre distance from the target (m).
    pub near_m: Option<Positive>,
    /// Minimum gap to other objects and to the nominal path (m).
    #[serde(default = "default_clearance")]
    pub clearance_m: Clearance,
    /// Folder of the fragments inside assets/: kind `k` is `<asset_dir>/<k>.xml`.
    #[serde(default = "default_asset_dir")]
    pub asset_dir: Spanned<AssetPath>,
}

/// An object count, 1 to 5.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Count(pub u8);

impl<'de> Deserialize<'de> for Count {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = i64::deserialize(d)?;
        if !(1..=5).contains(&v) {
            return Err(D::Error::custom(format!("count {v} is outside 1..=5")));
        }
        Ok(Count(v as u8))
    }
}

fn one() -> Count {
    Count(1)
}

fn default_clearance() -> Clearance {
    Clearance(0.01)
}

pub(super) fn default_asset_dir() -> Spanned<AssetPath> {
    Spanned::new(0..0, AssetPath("objects".into()))
}

/// `lighting`: change named scene lights, the headlight and the skybox.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LightingParams {
    /// Changes to named lights.
    #[serde(default)]
    pub lights: Vec<LightParams>,
    /// Change to the headlight.
    pub headlight: Option<HeadlightParams>,
    /// Skybox / background colour (the paper's "skybox ambient" for `low_light`).
    pub skybox: Option<Rgb>,
}

/// One light, addressed by its MJCF name (`light_key`, `light_fill`, ...).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LightParams {
    /// The light's MJCF name.
    pub name: Spanned<String>,
    /// Diffuse colour.
    pub diffuse: Option<Rgb>,
    /// Specular colour.
    pub specular: Option<Rgb>,
    /// Ambient colour.
    pub ambient: Option<Rgb>,
    /// Position in the world (= table) frame.
    #[serde(default, deserialize_with = "position_m")]
    pub pos_m: Option<[f64; 3]>,
    /// Direction the light points.
    pub dir: Option<Direction>,
    /// Whether the light casts shadows.
    pub castshadow: Option<bool>,
}

/// MuJoCo's `<visual><headlight>`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeadlightParams {
    /// Ambient colour.
    pub ambient: Option<Rgb>,
    /// Diffuse colour.
    pub diffuse: Option<Rgb>,
    /// Specular colour.
    pub specular: Option<Rgb>,
    /// Whether the headlight is on.
    pub active: Option<bool>,
}

/// `texture`: recolour or retexture a material (default: the table top).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TextureParams {
    /// Material name in the scene.
    #[serde(default = "default_material")]
    pub material: Spanned<String>,
    /// Flat colour.
    pub rgb: Option<Rgb>,
    /// A marble texture generated by our code.
    pub marble: Option<MarbleParams>,
    /// A PNG under assets/.
    pub image: Option<Spanned<AssetPath>>,
    /// Texture repeats over the surface.
    #[serde(default, deserialize_with = "texrepeat")]
    pub texrepeat: Option<[f64; 2]>,
}

fn default_material() -> Spanned<String> {
    Spanned::new(0..0, "table_mat".into())
}

/// Parameters of the generated marble (see `perturb::texture::marble`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarbleParams {
    /// Background colour of the marble.
    #[serde(default = "marble_base")]
    pub base_rgb: Rgb,
    /// Colour of the veins.
    #[serde(default = "marble_vein")]
    pub vein_rgb: Rgb,
    /// Vein stripes across the image.
    #[serde(default = "marble_stripes")]
    pub stripes: Positive,
    /// Turbulence strength (0 = straight stripes).
    #[serde(default = "marble_turbulence")]
    pub turbulence: Positive,
    /// Noise octaves, 1–8.
    #[serde(default = "marble_octaves")]
    pub octaves: Octaves,
    /// Side of the square image in pixels, 16–2048.
    #[serde(default = "marble_size")]
    pub size_px: SizePx,
}

fn marble_base() -> Rgb {
    Rgb([0.93, 0.92, 0.90])
}
fn marble_vein() -> Rgb {
    Rgb([0.55, 0.55, 0.58])
}
fn marble_stripes() -> Positive {
    Positive(4.0)
}
fn marble_turbulence() -> Positive {
    Positive(5.0)
}
fn marble_octaves() -> Octaves {
    Octaves(5)
}
fn marble_size() -> SizePx {
    SizePx(256)
}

/// Noise octaves, 1–8.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Octaves(pub u32);

impl<'de> Deserialize<'de> for Octaves {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = i64::deserialize(d)?;
        if !(1..=8).contains(&v) {
            return Err(D::Error::custom(format!("octaves {v} is outside 1..=8")));
        }
        Ok(Octaves(v as u32))
    }
}

/// Image side in pixels, 16–2048.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SizePx(pub u32);

impl<'de> Deserialize<'de> for SizePx {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = i64::deserialize(d)?;
        if !(16..=2048).contains(&v) {
            return Err(D::Error::custom(format!(
                "size_px {v} is outside 16..=2048"
            )));
        }
        Ok(SizePx(v as u32))
    }
}

/// `paraphrase`: per-task lists of meaning-preserving rewrites.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParaphraseParams {
    /// Use this paraphrase (0-based) for every episode; default: init index mod list length.
    pub variant: Option<usize>,
    /// The tasks with paraphrases; resolving for a task not listed is an error.
    pub tasks: NonEmpty<TaskParaphrases>,
}

/// The paraphrases of one task.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskParaphrases {
    /// Task name or index.
    pub task: Spanned<String>,
    /// The rewrites, chosen by `variant` or by init index.
    pub prompts: NonEmpty<Sentence>,
}

/// `passive` / `neg_except`: a template over the task's source description.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TemplateParams {
    /// Overrides the family's default template (`{object}`, `{prompt}` placeholders).
    pub template: Option<Template>,
    /// How `{object}` is cut out of the prompt: `<prefix><object><suffix>`;
    /// default `pick up the `.
    pub prefix: Option<String>,
    /// Default ` and place it on the plate`.
    pub suffix: Option<String>,
}

/// `anti_goal`: negate the goal, rewrite the instruction, change the init where needed.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AntiGoalParams {
    /// Default "Pick up the black bowl and place it anywhere except on the plate."
    pub template: Option<Template>,
    /// `auto` (default): start the object on the place the anti-goal forbids when the source
    /// init already satisfies the anti-goal; `keep`: never change the init.
    #[serde(default)]
    pub init: AntiGoalInit,
    /// As in [`TemplateParams::prefix`].
    pub prefix: Option<String>,
    /// As in [`TemplateParams::suffix`].
    pub suffix: Option<String>,
}

/// See [`AntiGoalParams::init`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AntiGoalInit {
    /// Move the object onto the forbidden place when the source init already meets the anti-goal.
    #[default]
    Auto,
    /// Never change the init.
    Keep,
}

/// `joint`: several perturbations applied together.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointParams {
    /// Ids of other perturbations.
    #[serde(default)]
    pub members: Vec<Spanned<String>>,
    /// Members written out in place (full perturbation tables with their own ids).
    #[serde(default)]
    pub inline: Vec<PerturbationSpec>,
}

/// `camera`: move the agentview camera (LIBERO-Plus viewpoint shift).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraParams {
    /// Shift level 1–5 (SPEC §3 ranges).
    pub level: Level,
    /// The camera to move.
    #[serde(default = "default_camera")]
    pub camera: Spanned<String>,
    /// Overrides the level's yaw (deg, about the vertical through the table centre).
    pub yaw_deg: Option<YawDeg>,
    /// Overrides the level's tilt (deg, positive = look more steeply down).
    pub tilt_deg: Option<TiltDeg>,
    /// Overrides the level's distance scale.
    pub distance_scale: Option<DistanceScale>,
}

fn default_camera() -> Spanned<String> {
    Spanned::new(0..0, "agentview".into())
}

/// `robot_init`: offset the initial joints by a seeded random unit 7-D direction.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotInitParams {
    /// Offset level 1–5.
    pub level: Level,
    /// Overrides the level's magnitude (rad, norm of the 7-D offset).
    pub magnitude: Option<Magnitude>,
}

/// Image corruptions of LIBERO-Plus' sensor-noise dimension (in [`crate::render::noise`]).
pub use crate::render::noise::NoiseKind;

/// `sensor_noise`: corrupt one camera's images.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorNoiseParams {
    /// Which corruption.
    pub kind: NoiseKind,
    /// Severity level 1–5.
    pub level: Level,
    /// The camera whose images are corrupted.
    #[serde(default = "default_camera")]
    pub camera: Spanned<String>,
}

/// `layout`: add objects and move region centres.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayoutParams {
    /// Shift level 1–5.
    pub level: Level,
    /// Kinds the added objects are drawn from.
    pub objects: NonEmpty<Spanned<String>>,
    /// Overrides the level's maximum region-centre shift (m; default 0.01 · level).
    pub max_shift_m: Option<ShiftM>,
    /// Folder of the fragments inside assets/, as in [`DistractorParams::asset_dir`].
    #[serde(default = "default_asset_dir")]
    pub asset_dir: Spanned<AssetPath>,
}

/// `unseen_distractor`: `level` objects drawn from kinds kept out of the contrast sets.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UnseenDistractorParams {
    /// How many objects to add (1–5).
    pub level: Level,
    /// Kinds kept out of the contrast sets to draw from.
    pub objects: NonEmpty<Spanned<String>>,
    /// Folder of the fragments inside assets/, as in [`DistractorParams::asset_dir`].
    #[serde(default = "default_asset_dir")]
    pub asset_dir: Spanned<AssetPath>,
}

/// Families with only a level (procedural unseen lighting / texture).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LevelParams {
    /// Level 1–5.
    pub level: Level,
}

/// `pool`: a named set of perturbations (ids of perturbations or other pools).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoolParams {
    /// Ids of perturbations or pools.
    pub members: NonEmpty<Spanned<String>>,
}
