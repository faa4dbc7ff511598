//! A headless OpenGL context over EGL (Mesa's llvmpipe on CPU machines).

use std::cell::RefCell;
use std::num::NonZero;
use std::sync::Mutex;

use glutin::api::egl::device::Device;
use glutin::api::egl::display::Display;
use glutin::api::egl::{context::PossiblyCurrentContext, surface::Surface};
use glutin::config::{ConfigSurfaceTypes, ConfigTemplateBuilder};
use glutin::context::{ContextApi, ContextAttributesBuilder, GlProfile, Version};
use glutin::prelude::{GlDisplay, NotCurrentGlContext, PossiblyCurrentGlContext};
use glutin::surface::{PbufferSurface, SurfaceAttributesBuilder};

use super::RenderError;

/// An offscreen context and its pbuffer surface. Not `Send`: one per thread.
#[derive(Debug)]
pub struct GlContext {
    context: PossiblyCurrentContext,
    surface: Surface<PbufferSurface>,
    /// The pbuffer's `(width, height)`.
    size: (u32, u32),
    /// Which EGL device answered.
    pub device: String,
}

thread_local! {
    /// Inside a [`ReuseScope`]: the context the thread's last renderer left, for the next.
    /// `None` in the outer `Option`: no scope is open, so contexts are not kept.
    static SPARE: RefCell<Option<Option<GlContext>>> = const { RefCell::new(None) };
}

/// While alive, renderers made and dropped on this thread hand their GL context on to the next
/// renderer of the same size instead of making a new one ([`GlContext::reuse_or_new`]). Mesa's
/// llvmpipe compiles its shaders per context, so a fresh context per episode spent about 9% of
/// a campaign's CPU in LLVM (issue 29's profile). MuJoCo's context is still made per model;
/// only the GL context under it is kept. Dropping the scope drops the spare context, so a
/// rollout worker leaves none behind for [`shutdown`]. Scopes do not nest: an inner one is a
/// no-op.
#[derive(Debug)]
pub struct ReuseScope {
    opened: bool,
}

impl ReuseScope {
    /// Opens the scope on this thread.
    pub fn open() -> Self {
        let opened = SPARE.with(|s| {
            let mut s = s.borrow_mut();
            if s.is_some() {
                return false;
            }
            *s = Some(None);
            true
        });
        Self { opened }
    }
}

impl Drop for ReuseScope {
    fn drop(&mut self) {
        if self.opened {
            let spare = SPARE.with(|s| s.borrow_mut().take());
            drop(spare);
        }
    }
}

fn describe(device: &Device) -> String {
    if let Some(path) = device.drm_device_node_path() {
        path.display().to_string()
    } else if device.extensions().contains("EGL_MESA_device_software") {
        "software (Mesa llvmpipe)".to_string()
    } else {
        device.name().unwrap_or("unnamed EGL device").to_string()
    }
}

/// The EGL devices this process opened a display on (by [`describe`]), for [`shutdown`].
static OPENED: Mutex<Vec<String>> = Mutex::new(Vec::new());

/// Terminates the EGL displays this process opened. glutin never calls `eglTerminate` on a
/// display it cannot reference-count (Mesa's device platform), so without this the llvmpipe
/// screen and its threads (`llvmpipe-0`, …, the shader-cache queue) were still running when
/// `exit` ran the libraries' destructors, which then freed memory those threads used:
/// `corrupted size vs. prev_size in fastbins` in about one run in 140 (issue 14). Call it once
/// no [`GlContext`] is left, as `main` does before it returns; it joins those threads.
pub fn shutdown() {
    let opened = match OPENED.lock() {
        Ok(mut v) => std::mem::take(&mut *v),
        Err(_) => return,
    };
    if opened.is_empty() {
        return;
    }
    let Ok(devices) = Device::query_devices() else {
        return;
    };
    for device in devices.filter(|d| opened.contains(&describe(d))) {
        // SAFETY: `with_device` returns this process's display of the device (EGL hands out one
        // handle per device) with no native display; the caller guarantees that no context or
        // surface on it is left, so terminating it frees nothing still in use.
        if let Ok(display) = unsafe { Display::with_device(&device, None) } {
            // SAFETY: as above; every context of this process on the display is gone.
            unsafe { display.terminate() };
        }
    }
}

impl GlContext {
    /// Opens a context on the first EGL device that yields one.
    ///
    /// MuJoCo aborts the process when it is asked for a GL context that does not exist, so
    /// this runs (and fails with [`RenderError::NoEglDevice`]) before MuJoCo is involved.
    pub fn new(width: u32, height: u32) -> Result<Self, RenderError> {
        let (w, h) = match (NonZero::new(width), NonZero::new(height)) {
            (Some(w), Some(h)) => (w, h),
            _ => return Err(RenderError::BadSize { width, height }),
        };
        let devices = Device::query_devices().map_err(|e| RenderError::NoEglDevice {
            detail: format!(
                "cannot query EGL devices ({e}); is libEGL (libegl1, libegl-mesa0) installed?"
            ),
        })?;
        let mut errors = Vec::new();
        for device in devices {
            // A display is initialised on every device tried, whether a context follows or not.
            if let Ok(mut opened) = OPENED.lock()
                && !opened.contains(&describe(&device))
            {
                opened.push(describe(&device));
            }
            match Self::on_device(&device, w, h) {
                Ok((context, surface)) => {
                    return Ok(Self {
                        context,
                        surface,
                        size: (width, height),
                        device: describe(&device),
                    });
                }
                Err(e) => errors.push(format!("{}: {e}", describe(&device))),
            }
        }
        Err(RenderError::NoEglDevice {
            detail: if errors.is_empty() {
                "no EGL device found".to_string()
            } else {
                errors.join("; ")
            },
        })
    }

    fn on_device(
        device: &Device,
        width: NonZero<u32>,
        height: NonZero<u32>,
    ) -> glutin::error::Result<(PossiblyCurrentContext, Surface<PbufferSurface>)> {
        // SAFETY: `device` comes from `Device::query_devices`, and no native display is passed.
        let display = unsafe { Display::with_device(device, None)? };
        let template = ConfigTemplateBuilder::new()
            .with_surface_type(ConfigSurfaceTypes::PBUFFER)
            .with_alpha_size(0)
            .with_depth_size(24)
            .with_stencil_size(8)
            .build();
        // SAFETY: `display` is a live EGL display and the template asks only for standard attributes.
        let config = unsafe { display.find_configs(template)? }
            .next()
            .ok_or_else(|| {
                glutin::error::Error::from(glutin::error::ErrorKind::NotSupported(
                    "no pbuffer config with a 24-bit depth buffer",
                ))
            })?;
        let attrs = ContextAttributesBuilder::new()
            .with_profile(GlProfile::Compatibility)
            .with_context_api(ContextApi::OpenGl(Some(Version::new(2, 0))))
            .build(None);
        // SAFETY: `config` belongs to `display`; the attributes request a legacy-compatible profile.
        let not_current = unsafe { display.create_context(&config, &attrs)? };
        let surface_attrs = SurfaceAttributesBuilder::<PbufferSurface>::new().build(width, height);
        // SAFETY: `config` belongs to `display`, and the surface size is non-zero.
        let surface = unsafe { display.create_pbuffer_surface(&config, &surface_attrs)? };
        let context = not_current.make_current(&surface)?;
        Ok((context, surface))
    }

    /// The spare context of this thread's [`ReuseScope`] if it has this size (made current),
    /// else a new one ([`GlContext::new`]).
    pub fn reuse_or_new(width: u32, height: u32) -> Result<Self, RenderError> {
        let spare = SPARE.with(|s| match &mut *s.borrow_mut() {
            Some(slot) if slot.as_ref().is_some_and(|c| c.size == (width, height)) => slot.take(),
            _ => None,
        });
        match spare {
            Some(c) => {
                c.make_current()?;
                Ok(c)
            }
            None => Self::new(width, height),
        }
    }

    /// Leaves this context to the next [`GlContext::reuse_or_new`] on this thread if a
    /// [`ReuseScope`] is open (replacing any older spare), else drops it. Every object made in
    /// it must have been freed.
    pub fn recycle(self) {
        let rest = SPARE.with(|s| match &mut *s.borrow_mut() {
            Some(slot) => slot.replace(self),
            None => Some(self),
        });
        drop(rest);
    }

    /// True when this thread has a spare context (tests).
    #[cfg(test)]
    pub(crate) fn has_spare() -> bool {
        SPARE.with(|s| matches!(&*s.borrow(), Some(Some(_))))
    }

    /// Makes this context current on the calling thread.
    pub fn make_current(&self) -> Result<(), RenderError> {
        self.context
            .make_current(&self.surface)
            .map_err(|e| RenderError::Gl(e.to_string()))
    }
}

impl Drop for GlContext {
    fn drop(&mut self) {
        // Release the context first, so that destroying it and its surface frees them now
        // instead of leaving them to Mesa's thread-exit clean-up.
        let _ = self.context.make_not_current_in_place();
    }
}
