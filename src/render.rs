//! Headless cameras: RGB, depth and segmentation frames of a running simulation.
//!
//! **Orientation.** Frames are upright: row 0 is the top of the picture as the camera sees
//! it, column 0 its left. (OpenGL reads bottom-up; we flip once.) robosuite hands out the
//! bottom-up buffer, which is why openpi's LIBERO client rotates by 180°; the policy
//! preprocessing in [`crate::policy`] reproduces what such a client sends.

#![warn(missing_docs)]

pub mod camera;
pub mod fidelity;
pub mod gl;
pub mod noise;
pub mod sheet;
pub mod simplify;
pub mod threads;

use std::mem::ManuallyDrop;

use mujoco_rs::mujoco_c::mjtRndFlag;
use mujoco_rs::prelude::{
    MjData, MjModel, MjrContext, MjrRectangle, MjtObjBase, MjvCamera, MjvOption, MjvPerturb,
    MjvScene,
};

pub use camera::CameraModel;
use gl::GlContext;

/// Errors of the render layer.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// No EGL device yields a GL context (headless rendering unavailable).
    #[error(
        "no usable EGL device for headless rendering: {detail}. Install Mesa's EGL \
         (apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri) or run without cameras"
    )]
    NoEglDevice {
        /// Why EGL could not be used.
        detail: String,
    },
    /// An OpenGL call failed; holds the GL message.
    #[error("OpenGL error: {0}")]
    Gl(String),
    /// Width or height is zero.
    #[error("render size {width}×{height} is invalid")]
    BadSize {
        /// Requested width, pixels.
        width: u32,
        /// Requested height, pixels.
        height: u32,
    },
    /// The requested size exceeds the model's offscreen framebuffer.
    #[error("render size {size_px} px exceeds the model's offscreen buffer ({offscreen_px} px)")]
    TooLarge {
        /// Requested side of the square frames, pixels.
        size_px: u32,
        /// The model's offscreen buffer size, pixels.
        offscreen_px: u32,
    },
    /// The compiled model has no camera of this name.
    #[error("the scene has no camera named `{0}`")]
    NoCamera(String),
    /// `glReadPixels` failed; holds the detail.
    #[error("reading pixels failed: {0}")]
    ReadPixels(String),
}

/// Shadow, reflection and multisampling settings.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    clap::ValueEnum,
    serde::Deserialize,
    serde::Serialize,
)]
#[serde(rename_all = "snake_case")]
pub enum RenderProfile {
    /// No shadows, reflections or multisampling: the rollout default.
    #[default]
    Fast,
    /// The scene's own look, with shadows, reflections and 4× multisampling: for pictures and
    /// for fidelity against LIBERO (`quality` is an alias).
    #[serde(alias = "quality")]
    #[value(alias = "quality")]
    Exact,
}

impl RenderProfile {
    fn offsamples(self) -> i32 {
        match self {
            RenderProfile::Fast => 0,
            RenderProfile::Exact => 4,
        }
    }
    fn shadows(self) -> bool {
        matches!(self, RenderProfile::Exact)
    }
    /// Tessellation of MuJoCo's built-in shapes: `(numslices, numstacks, numquads)`.
    ///
    /// llvmpipe is vertex-bound at rollout sizes, so `fast` halves MuJoCo's defaults
    /// (28, 16, 4). On the task-0 scene at 256 px that moves the mean pixel by 1.6/255.
    fn tessellation(self) -> (i32, i32, i32) {
        match self {
            RenderProfile::Fast => (16, 8, 2),
            RenderProfile::Exact => (28, 16, 4),
        }
    }
}

/// What to read back besides RGB.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Channels {
    /// Also read the depth buffer.
    pub depth: bool,
    /// Also read per-pixel geom ids.
    pub segmentation: bool,
}

/// One rendered image.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Row-major H×W×3, upright.
    pub rgb: Vec<u8>,
    /// Distance along the optical axis in metres, H×W, upright.
    pub depth_m: Option<Vec<f32>>,
    /// Model geom id per pixel, −1 for background, H×W, upright.
    pub segmentation: Option<Vec<i32>>,
}

impl Frame {
    /// Pixel at column `u`, row `v`.
    pub fn rgb_at(&self, u: u32, v: u32) -> [u8; 3] {
        let i = ((v * self.width + u) * 3) as usize;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// Per-channel standard deviation of the RGB image.
    pub fn channel_std(&self) -> [f64; 3] {
        let n = (self.width * self.height) as f64;
        let mut sum = [0.0f64; 3];
        let mut sq = [0.0f64; 3];
        for px in self.rgb.chunks_exact(3) {
            for c in 0..3 {
                let v = px[c] as f64;
                sum[c] += v;
                sq[c] += v * v;
            }
        }
        std::array::from_fn(|c| (sq[c] / n - (sum[c] / n).powi(2)).max(0.0).sqrt())
    }

    /// Mean brightness over all channels, 0–255.
    pub fn mean_brightness(&self) -> f64 {
        self.rgb.iter().map(|&v| v as f64).sum::<f64>() / self.rgb.len().max(1) as f64
    }

    /// Encodes the RGB image as PNG bytes.
    pub fn to_png(&self) -> Result<Vec<u8>, image::ImageError> {
        let mut out = std::io::Cursor::new(Vec::new());
        image::write_buffer_with_format(
            &mut out,
            &self.rgb,
            self.width,
            self.height,
            image::ExtendedColorType::Rgb8,
            image::ImageFormat::Png,
        )?;
        Ok(out.into_inner())
    }

    /// The RGB image as an `image` buffer.
    pub fn to_image(&self) -> image::RgbImage {
        image::RgbImage::from_raw(self.width, self.height, self.rgb.clone())
            .unwrap_or_else(|| image::RgbImage::new(self.width, self.height))
    }
}

/// An offscreen renderer bound to one model, at one square size. Not `Send`: one per thread.
pub struct Renderer {
    // MuJoCo's context must be freed while the GL context is alive and current: `Drop` frees
    // `mjr`, then recycles `gl` (`gl::ReuseScope`).
    mjr: ManuallyDrop<MjrContext>,
    scene: MjvScene,
    opt: MjvOption,
    perturb: MjvPerturb,
    gl: ManuallyDrop<GlContext>,
    size_px: u32,
    /// Frames render at `supersample × size_px` and are box-filtered down.
    supersample: u32,
    lightening: Option<simplify::LighteningReport>,
    profile: RenderProfile,
    near_m: f64,
    far_m: f64,
    rgb: Vec<u8>,
    depth: Vec<f32>,
}

impl std::fmt::Debug for Renderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Renderer")
            .field("size_px", &self.size_px)
            .field("profile", &self.profile)
            .field("lightening", &self.lightening)
            .field("device", &self.gl.device)
            .finish_non_exhaustive()
    }
}

impl Drop for Renderer {
    fn drop(&mut self) {
        // mjr_freeContext needs the GL context current.
        let current = self.gl.make_current().is_ok();
        // SAFETY: `mjr` and `gl` are taken here, once, and never used again; `mjr` is freed
        // first, with its GL context current (when making it current failed, the context is
        // dropped, not recycled).
        unsafe { ManuallyDrop::drop(&mut self.mjr) };
        // SAFETY: as above.
        let gl = unsafe { ManuallyDrop::take(&mut self.gl) };
        if current {
            gl.recycle();
        }
    }
}

impl Renderer {
    /// Creates a renderer for square `size_px` frames. In the `fast` profile a heavy model is
    /// lightened as [`simplify::Lightening::default`] says.
    pub fn new(model: &MjModel, size_px: u32, profile: RenderProfile) -> Result<Self, RenderError> {
        Self::with_lightening(model, size_px, profile, &simplify::Lightening::default())
    }

    /// Creates a renderer whose `fast` profile lightens a heavy model as `lightening` says
    /// (the `exact` profile ignores it).
    pub fn with_lightening(
        model: &MjModel,
        size_px: u32,
        profile: RenderProfile,
        lightening: &simplify::Lightening,
    ) -> Result<Self, RenderError> {
        let offscreen_px = model
            .vis()
            .global
            .offwidth
            .min(model.vis().global.offheight)
            .max(0) as u32;
        if size_px > offscreen_px {
            return Err(RenderError::TooLarge {
                size_px,
                offscreen_px,
            });
        }
        // The context reads multisampling, shadow and tessellation settings, meshes and
        // textures from the model when it is created.
        let mut tuned = model.clone();
        // The layout snapshot is taken before the lightening edits: the scene (made from
        // `model`) and the context must agree on it, and the edits change only how many faces
        // and texels the context uploads, not the ids `mjr_render` indexes by.
        let _ = tuned.layout();
        let report = match profile {
            RenderProfile::Fast => lightening.apply(&mut tuned, size_px),
            RenderProfile::Exact => None,
        };
        let supersample = report.map_or(1, |r| r.supersample);
        let render_px = size_px * supersample;
        if render_px > offscreen_px {
            let global = &mut tuned.vis_mut().global;
            global.offwidth = global.offwidth.max(render_px as i32);
            global.offheight = global.offheight.max(render_px as i32);
        }
        let gl = GlContext::reuse_or_new(render_px, render_px)?;
        let (numslices, numstacks, numquads) = profile.tessellation();
        let quality = &mut tuned.vis_mut().quality;
        quality.offsamples = profile.offsamples();
        quality.numslices = numslices;
        quality.numstacks = numstacks;
        quality.numquads = numquads;
        // SAFETY: `GlContext::new` just made an EGL context current on this thread.
        let mut mjr = unsafe { MjrContext::new(&tuned) };
        mjr.offscreen();
        let mut scene = MjvScene::new(model, model.ffi().ngeom as usize + 100);
        {
            // SAFETY: only the render flags of our own scene are written.
            let flags = unsafe { &mut scene.ffi_mut().flags };
            flags[mjtRndFlag::mjRND_SHADOW as usize] = profile.shadows() as u8;
            let reflection = profile.shadows() || report.is_some_and(|r| r.reflection);
            flags[mjtRndFlag::mjRND_REFLECTION as usize] = reflection as u8;
            flags[mjtRndFlag::mjRND_SKYBOX as usize] = 0;
        }
        let extent = model.stat().extent;
        let near_m = model.vis().map.znear as f64 * extent;
        let far_m = model.vis().map.zfar as f64 * extent;
        let n = (render_px * render_px) as usize;
        Ok(Self {
            mjr: ManuallyDrop::new(mjr),
            scene,
            opt: MjvOption::default(),
            perturb: MjvPerturb::default(),
            gl: ManuallyDrop::new(gl),
            size_px,
            supersample,
            lightening: report,
            profile,
            near_m,
            far_m,
            rgb: vec![0; n * 3],
            depth: vec![0.0; n],
        })
    }

    /// Frame side in pixels.
    pub fn size_px(&self) -> u32 {
        self.size_px
    }

    /// The profile in use.
    pub fn profile(&self) -> RenderProfile {
        self.profile
    }

    /// What the `fast` profile did to lighten a heavy model, if anything.
    pub fn lightening(&self) -> Option<&simplify::LighteningReport> {
        self.lightening.as_ref()
    }

    /// Which EGL device renders.
    pub fn device(&self) -> &str {
        &self.gl.device
    }

    /// Id of a named camera.
    pub fn camera_id(model: &MjModel, name: &str) -> Result<usize, RenderError> {
        model
            .name_to_id(MjtObjBase::mjOBJ_CAMERA, name)
            .ok_or_else(|| RenderError::NoCamera(name.to_string()))
    }

    /// Shows or hides a geom group (0..6). LIBERO's world hides group 0, its collision geoms,
    /// as robosuite's renderer does.
    pub fn set_geom_group(&mut self, group: usize, visible: bool) {
        if let Some(g) = self.opt.geomgroup.get_mut(group) {
            *g = visible as u8;
        }
    }

    /// Renders one camera into the internal buffers (bottom-up), returning nothing.
    ///
    /// This is the raw `mjv_updateScene` + `mjr_render` + `mjr_readPixels` path, exposed for
    /// benchmarks; [`Renderer::render`] adds the flip and copies.
    pub fn render_raw<M: mujoco_rs::wrappers::mj_model::traits::ModelType>(
        &mut self,
        data: &mut MjData<M>,
        camera_id: usize,
        depth: bool,
    ) -> Result<(), RenderError> {
        self.gl.make_current()?;
        let mut cam = MjvCamera::new_fixed(camera_id);
        self.scene.update(data, &self.opt, &self.perturb, &mut cam);
        let s = (self.size_px * self.supersample) as i32;
        let vp = MjrRectangle::new(0, 0, s, s);
        self.scene.render(&vp, &self.mjr);
        let depth_buf = if depth {
            Some(self.depth.as_mut_slice())
        } else {
            None
        };
        self.mjr
            .read_pixels(Some(self.rgb.as_mut_slice()), depth_buf, &vp)
            .map_err(|e| RenderError::ReadPixels(e.to_string()))
    }

    /// Renders one camera.
    pub fn render<M: mujoco_rs::wrappers::mj_model::traits::ModelType>(
        &mut self,
        data: &mut MjData<M>,
        camera_id: usize,
        channels: Channels,
    ) -> Result<Frame, RenderError> {
        self.render_raw(data, camera_id, channels.depth)?;
        let w = self.size_px as usize;
        let k = self.supersample as usize;
        let rgb = if k > 1 {
            flip_rows(&box_down_rgb(&self.rgb, w, k), w * 3)
        } else {
            flip_rows(&self.rgb, w * 3)
        };
        let depth_m = channels.depth.then(|| {
            let (near, far) = (self.near_m, self.far_m);
            let linear: Vec<f32> = self
                .depth
                .iter()
                .map(|&z| {
                    let z = z as f64;
                    (near / (1.0 - z * (1.0 - near / far))) as f32
                })
                .collect();
            flip_rows(&pick_samples(&linear, w, k), w)
        });
        let segmentation = if channels.segmentation {
            Some(self.segmentation(data, camera_id)?)
        } else {
            None
        };
        Ok(Frame {
            width: self.size_px,
            height: self.size_px,
            rgb,
            depth_m,
            segmentation,
        })
    }

    fn segmentation<M: mujoco_rs::wrappers::mj_model::traits::ModelType>(
        &mut self,
        data: &mut MjData<M>,
        camera_id: usize,
    ) -> Result<Vec<i32>, RenderError> {
        let set = |scene: &mut MjvScene, on: u8| {
            // SAFETY: only the render flags of our own scene are written.
            let flags = unsafe { &mut scene.ffi_mut().flags };
            flags[mjtRndFlag::mjRND_SEGMENT as usize] = on;
            flags[mjtRndFlag::mjRND_IDCOLOR as usize] = on;
        };
        set(&mut self.scene, 1);
        let result = self.render_raw(data, camera_id, false);
        set(&mut self.scene, 0);
        result?;
        let ffi = self.scene.ffi();
        let ngeom = ffi.ngeom.max(0) as usize;
        // SAFETY: `geoms` holds `ngeom` initialised entries after `mjv_updateScene`.
        let geoms = unsafe { std::slice::from_raw_parts(ffi.geoms, ngeom) };
        let mut by_segid = vec![-1i32; ngeom + 1];
        for g in geoms {
            let seg = g.segid;
            if seg >= 0
                && (seg as usize) < by_segid.len()
                && g.objtype == MjtObjBase::mjOBJ_GEOM as i32
            {
                by_segid[seg as usize] = g.objid;
            }
        }
        let w = self.size_px as usize;
        let k = self.supersample as usize;
        let ids: Vec<i32> = self
            .rgb
            .chunks_exact(3)
            .map(|p| {
                let code = p[0] as usize + ((p[1] as usize) << 8) + ((p[2] as usize) << 16);
                if code == 0 {
                    -1
                } else {
                    by_segid.get(code - 1).copied().unwrap_or(-1)
                }
            })
            .collect();
        Ok(flip_rows(&pick_samples(&ids, w, k), w))
    }
}

/// Box-filters a `(side·k)²` RGB image down to `side²`.
fn box_down_rgb(src: &[u8], side: usize, k: usize) -> Vec<u8> {
    let big = side * k;
    let area = (k * k) as u32;
    let mut out = vec![0u8; side * side * 3];
    for y in 0..side {
        for x in 0..side {
            for c in 0..3 {
                let mut sum = 0u32;
                for dy in 0..k {
                    let row = (y * k + dy) * big;
                    for dx in 0..k {
                        sum += src[(row + x * k + dx) * 3 + c] as u32;
                    }
                }
                out[(y * side + x) * 3 + c] = ((sum + area / 2) / area) as u8;
            }
        }
    }
    out
}

/// One sample of each `k×k` block of a `(side·k)²` buffer (depth and geom ids do not
/// average): the block's first.
fn pick_samples<T: Copy>(src: &[T], side: usize, k: usize) -> Vec<T> {
    if k <= 1 {
        return src.to_vec();
    }
    let big = side * k;
    (0..side * side)
        .map(|i| src[(i / side) * k * big + (i % side) * k])
        .collect()
}

/// Reverses the row order of a row-major buffer.
fn flip_rows<T: Copy>(buf: &[T], row_len: usize) -> Vec<T> {
    let mut out = Vec::with_capacity(buf.len());
    for row in buf.chunks_exact(row_len).rev() {
        out.extend_from_slice(row);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A recycled GL context renders the bytes a fresh one does, after another model's
    /// renderer used it; outside a scope nothing is kept.
    #[test]
    fn a_reused_gl_context_renders_what_a_fresh_one_does() {
        use crate::scene::{AssetLibrary, SceneOptions, build};
        use crate::task::TaskRegistry;
        let reg = TaskRegistry::load_default().unwrap();
        let scene = |task: usize| {
            let t = &reg.tasks[task];
            build(
                &AssetLibrary::bundled(),
                &t.name,
                &t.problem,
                1,
                &SceneOptions::default(),
            )
            .unwrap()
        };
        let frame = |s: &mut crate::scene::Scene, camera: &str| {
            let model = s.sim.model_arc();
            let mut r = Renderer::new(&model, 96, RenderProfile::Fast).unwrap();
            let cam = Renderer::camera_id(&model, camera).unwrap();
            let channels = Channels {
                depth: true,
                segmentation: false,
            };
            let f = r.render(s.sim.data_mut(), cam, channels).unwrap();
            (f.rgb.clone(), f.depth_m.clone())
        };
        let (mut a, mut b) = (scene(0), scene(7));
        let fresh_a = frame(&mut a, "agentview");
        assert!(!GlContext::has_spare());
        let scope = gl::ReuseScope::open();
        let first = frame(&mut b, "eye_in_hand");
        assert!(GlContext::has_spare());
        let reused_a = frame(&mut a, "agentview");
        let reused_b = frame(&mut b, "eye_in_hand");
        assert!(
            fresh_a == reused_a,
            "the reused context rendered other bytes"
        );
        assert!(first == reused_b);
        assert!(fresh_a != first);
        drop(scope);
        assert!(!GlContext::has_spare());
    }

    /// Every task's first frame is not blank, and the target bowl is where the camera model
    /// projects it: the pixel at its projected centre is dark.
    #[test]
    fn first_frames_show_the_bowl_where_the_camera_model_says() {
        use crate::scene::{AssetLibrary, SceneOptions, build};
        use crate::sim::SETTLE_ACTION;
        use crate::task::TaskRegistry;
        let reg = TaskRegistry::load_default().unwrap();
        for t in &reg.tasks {
            let mut s = build(
                &AssetLibrary::bundled(),
                &t.name,
                &t.problem,
                0,
                &SceneOptions::default(),
            )
            .unwrap();
            for _ in 0..10 {
                s.sim.step_action(&SETTLE_ACTION).unwrap();
            }
            let model = s.sim.model_arc();
            let mut r = Renderer::new(&model, 128, RenderProfile::Fast).unwrap();
            let cam = Renderer::camera_id(&model, "agentview").unwrap();
            let channels = Channels {
                depth: true,
                segmentation: false,
            };
            let frame = r.render(s.sim.data_mut(), cam, channels).unwrap();
            let std = frame.channel_std();
            assert!(
                std.iter().all(|&v| v > 10.0),
                "task {}: blank frame {std:?}",
                t.index
            );
            let bowl = s.bodies.get("akita_black_bowl_1").unwrap();
            // Centre of the bowl's inside, 1 cm above its bottom.
            let centre = s.sim.body_pos_m(bowl) + nalgebra::Vector3::new(0.0, 0.0, 0.01);
            let cm = CameraModel::from_mujoco(
                &s.sim.data().cam_xpos()[cam],
                &s.sim.data().cam_xmat()[cam],
                model.cam_fovy()[cam],
            );
            let (u, v) = cm.project(&centre, 128).unwrap();
            let (pu, pv) = (u.round() as u32, v.round() as u32);
            let px = frame.rgb_at(pu, pv);
            let luma = (px[0] as u32 + px[1] as u32 + px[2] as u32) / 3;
            // The point's depth along the optical axis, and what the depth buffer saw there.
            let along = -(cm.world_from_cam_rot.transpose() * (centre - cm.world_from_cam_pos_m)).z;
            let seen = frame.depth_m.as_ref().unwrap()[(pv * 128 + pu) as usize] as f64;
            let in_drawer = t.problem.init.iter().any(
                |p| matches!(p, crate::bddl::Predicate::In(a, _) if a == "akita_black_bowl_1"),
            );
            if in_drawer {
                // The drawer's front covers the bowl: the depth buffer must see something nearer.
                assert!(
                    seen < along - 0.02,
                    "task {}: drawer bowl not occluded",
                    t.index
                );
            } else {
                assert!(
                    luma < 60,
                    "task {}: pixel at ({u:.1}, {v:.1}) is {px:?}",
                    t.index
                );
            }
        }
    }

    #[test]
    fn supersampled_buffers_filter_down() {
        // 2×2 RGB → 1×1: the rounded mean; ids and depths take the block's first sample.
        let rgb = [0, 0, 0, 10, 10, 10, 20, 20, 20, 31, 31, 31];
        assert_eq!(box_down_rgb(&rgb, 1, 2), vec![15, 15, 15]);
        let ids = [7, 1, 2, 3, 8, 4, 5, 6, 9, 9, 9, 9, 9, 9, 9, 9];
        assert_eq!(pick_samples(&ids, 2, 2), vec![7, 2, 9, 9]);
        assert_eq!(pick_samples(&ids, 4, 1), ids.to_vec());
    }

    /// The own world is not heavy: its `fast` frames render its meshes and textures as they
    /// are, without supersampling.
    #[test]
    fn the_own_world_is_not_lightened() {
        use crate::scene::{AssetLibrary, SceneOptions, build};
        use crate::task::TaskRegistry;
        let reg = TaskRegistry::load_default().unwrap();
        let t = &reg.tasks[0];
        let s = build(
            &AssetLibrary::bundled(),
            &t.name,
            &t.problem,
            0,
            &SceneOptions::default(),
        )
        .unwrap();
        let model = s.sim.model_arc();
        let faces = simplify::visual_face_count(&model);
        assert!(
            faces <= simplify::Lightening::default().heavy_faces,
            "{faces}"
        );
        let r = Renderer::new(&model, 64, RenderProfile::Fast).unwrap();
        assert!(r.lightening().is_none());
    }

    #[test]
    fn flip_rows_reverses_rows() {
        assert_eq!(flip_rows(&[1, 2, 3, 4, 5, 6], 2), vec![5, 6, 3, 4, 1, 2]);
    }

    #[test]
    fn channel_std_of_a_flat_image_is_zero() {
        let f = Frame {
            width: 2,
            height: 1,
            rgb: vec![10, 20, 30, 10, 20, 30],
            depth_m: None,
            segmentation: None,
        };
        assert_eq!(f.channel_std(), [0.0; 3]);
        assert!((f.mean_brightness() - 20.0).abs() < 1e-12);
    }
}
