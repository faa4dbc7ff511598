//! The two LIBERO cameras as a policy sees them.
//!
//! **What we send.** [`crate::render`] returns upright frames (row 0 = top of the picture).
//! robosuite hands its clients the raw OpenGL buffer, which is bottom-up: row 0 is the
//! *bottom* row, i.e. the upright image with its rows reversed (a vertical flip, not a 180°
//! rotation). openpi's LIBERO client then applies `img[::-1, ::-1]` (a 180° rotation) and
//! `resize_with_pad(224, 224)`. [`client_image`] reproduces that chain exactly:
//! `resize_with_pad(rotate_180(flip_rows(upright)))`, which is the upright image mirrored
//! left-right, padded to a square of the configured side. Both `rotate_180` and the size come
//! from [`PreprocessConfig`] (`rotate_180 = false` sends robosuite's bottom-up buffer as is).

use crate::policy::{Image, PreprocessConfig, preprocess};
use crate::render::{Channels, RenderProfile, Renderer};
use crate::scene::Scene;

use super::ActError;

/// Name of the third-person camera (`observation/image`).
pub const AGENTVIEW: &str = "agentview";
/// Name of the wrist camera (`observation/wrist_image`).
pub const EYE_IN_HAND: &str = "eye_in_hand";

/// Render settings of an actor that looks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CameraConfig {
    /// Square render side (pixels) before preprocessing; LIBERO renders 128 or 256.
    pub size_px: u32,
    /// Render quality.
    pub profile: RenderProfile,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            size_px: 256,
            profile: RenderProfile::Fast,
        }
    }
}

/// Upright frames of both cameras at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraFrames {
    /// The agentview (third-person) camera.
    pub agentview: Image,
    /// The wrist camera.
    pub eye_in_hand: Image,
}

/// A renderer bound to one scene's model with the ids of both cameras. Not `Send`: create it
/// on the thread that runs the episode (`Actor::begin` does).
pub struct Cameras {
    renderer: Renderer,
    agentview: usize,
    eye_in_hand: usize,
    /// Frames rendered so far (seeds per-frame sensor noise).
    frame: u64,
}

impl std::fmt::Debug for Cameras {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Cameras")
            .field("renderer", &self.renderer)
            .finish_non_exhaustive()
    }
}

fn render_err(e: crate::render::RenderError) -> ActError {
    ActError::Render(e.to_string())
}

impl Cameras {
    /// A renderer for `scene`'s model.
    pub fn new(scene: &Scene, cfg: &CameraConfig) -> Result<Self, ActError> {
        let model = scene.sim.model_arc();
        let renderer = Renderer::new(&model, cfg.size_px, cfg.profile).map_err(render_err)?;
        let agentview = Renderer::camera_id(&model, AGENTVIEW).map_err(render_err)?;
        let eye_in_hand = Renderer::camera_id(&model, EYE_IN_HAND).map_err(render_err)?;
        Ok(Self {
            renderer,
            agentview,
            eye_in_hand,
            frame: 0,
        })
    }

    /// Renders both cameras, upright, with the scene's sensor noise (if any) applied.
    pub fn render(&mut self, scene: &mut Scene) -> Result<CameraFrames, ActError> {
        let frame = self.frame;
        self.frame += 1;
        let noise = scene.sensor_noise.clone();
        let mut one = |id: usize, name: &str| -> Result<Image, ActError> {
            let mut f = self
                .renderer
                .render(scene.sim.data_mut(), id, Channels::default())
                .map_err(render_err)?;
            if let Some(n) = noise.as_ref().filter(|n| n.camera == name) {
                n.apply_frame(&mut f.rgb, f.width as usize, f.height as usize, frame);
            }
            Ok(Image {
                width: f.width,
                height: f.height,
                rgb: f.rgb,
            })
        };
        let agentview = one(self.agentview, AGENTVIEW)?;
        let eye_in_hand = one(self.eye_in_hand, EYE_IN_HAND)?;
        Ok(CameraFrames {
            agentview,
            eye_in_hand,
        })
    }
}

/// robosuite's buffer for an upright image: the rows reversed (OpenGL is bottom-up).
pub fn robosuite_buffer(upright: &Image) -> Image {
    let row = upright.width as usize * 3;
    if row == 0 || !upright.is_consistent() {
        return upright.clone();
    }
    let mut rgb = Vec::with_capacity(upright.rgb.len());
    for r in upright.rgb.chunks_exact(row).rev() {
        rgb.extend_from_slice(r);
    }
    Image {
        width: upright.width,
        height: upright.height,
        rgb,
    }
}

/// The image openpi's LIBERO client would send for an upright frame (see the module docs).
pub fn client_image(upright: &Image, cfg: &PreprocessConfig) -> Image {
    preprocess(&robosuite_buffer(upright), cfg)
}

#[cfg(test)]
mod tests {

    #[test]
    fn sensor_noise_corrupts_only_its_camera() {
        use crate::perturb::resolve::SensorNoisePlan;
        use crate::perturb::spec::NoiseKind;
        use crate::scene::{AssetLibrary, SceneOptions, build};
        use crate::task::TaskRegistry;
        let reg = TaskRegistry::load_default().unwrap();
        let t = &reg.tasks[0];
        let mut scene = build(
            &AssetLibrary::bundled(),
            &t.name,
            &t.problem,
            0,
            &SceneOptions::default(),
        )
        .unwrap();
        let cfg = CameraConfig {
            size_px: 128,
            ..CameraConfig::default()
        };
        let clean = Cameras::new(&scene, &cfg)
            .unwrap()
            .render(&mut scene)
            .unwrap();
        scene.sensor_noise = Some(SensorNoisePlan {
            camera: AGENTVIEW.to_string(),
            kind: NoiseKind::Gaussian,
            level: 5,
            seed: 3,
        });
        let noisy = Cameras::new(&scene, &cfg)
            .unwrap()
            .render(&mut scene)
            .unwrap();
        assert_ne!(clean.agentview.rgb, noisy.agentview.rgb);
        assert_eq!(clean.eye_in_hand.rgb, noisy.eye_in_hand.rgb);
    }

    use super::*;

    #[test]
    fn client_image_is_the_left_right_mirror_of_the_upright_frame() {
        let (w, h) = (4u32, 3u32);
        let rgb: Vec<u8> = (0..w * h * 3).map(|i| i as u8).collect();
        let up = Image {
            width: w,
            height: h,
            rgb,
        };
        let cfg = PreprocessConfig {
            rotate_180: true,
            size: None,
        };
        let sent = client_image(&up, &cfg);
        for y in 0..h as usize {
            for x in 0..w as usize {
                let src = &up.rgb[(y * w as usize + x) * 3..][..3];
                let dst = &sent.rgb[(y * w as usize + (w as usize - 1 - x)) * 3..][..3];
                assert_eq!(src, dst, "pixel ({x}, {y})");
            }
        }
        // Without the rotation the client sends robosuite's bottom-up buffer.
        let raw = client_image(
            &up,
            &PreprocessConfig {
                rotate_180: false,
                size: None,
            },
        );
        assert_eq!(&raw.rgb[..12], &up.rgb[(2 * 4) * 3..][..12]);
    }
}
