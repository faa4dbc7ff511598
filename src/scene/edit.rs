//! Edits to a compiled model before the simulation is created: lights, the headlight,
//! material colours and textures, camera poses, an object's material. They change how a
//! scene looks, never its physics, so a perturbed scene settles exactly like its source.
//! The one exception is [`ModelEdit::BodyPhysics`] (mass and friction), which changes
//! physics and nothing that is rendered.

use mujoco_rs::prelude::{MjModel, MjtObjBase};
use mujoco_rs::wrappers::mj_model::MjtTextureRoleBase;
use nalgebra::{Point3, UnitQuaternion};

use super::SceneError;
use super::camera::{CameraPose, TABLE_CENTER_M, ViewShift};

/// One change to a light (absent fields keep the compiled value). `scale` multiplies diffuse
/// and specular after the absolute values are set.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LightEdit {
    /// Diffuse colour, RGB 0..1.
    pub diffuse: Option<[f64; 3]>,
    /// Specular colour, RGB 0..1.
    pub specular: Option<[f64; 3]>,
    /// Ambient colour, RGB 0..1.
    pub ambient: Option<[f64; 3]>,
    /// Position in the world frame, metres.
    pub pos_m: Option<[f64; 3]>,
    /// Direction (normalised on apply; must be non-zero).
    pub dir: Option<[f64; 3]>,
    /// Whether the light casts shadows.
    pub castshadow: Option<bool>,
    /// Whether the light is on.
    pub active: Option<bool>,
    /// Per-channel factor on diffuse and specular.
    pub scale: Option<[f64; 3]>,
}

/// A change to the compiled model.
#[derive(Debug, Clone, PartialEq)]
pub enum ModelEdit {
    /// A named `<light>`.
    Light {
        /// The light's name.
        name: String,
        /// The change.
        edit: LightEdit,
    },
    /// The visual headlight (`pos_m`, `dir`, `castshadow` do not apply).
    Headlight(LightEdit),
    /// A material's colour (alpha kept) and optionally its texture repeat.
    MaterialRgb {
        /// The material's name.
        material: String,
        /// New colour, RGB 0..1.
        rgb: [f64; 3],
        /// New texture repeat `[u, v]`, if given.
        texrepeat: Option<[f64; 2]>,
    },
    /// Binds a texture (declared through `SceneOptions::extra_assets`) to a material as its
    /// RGB map; the material colour becomes `tint_rgb`, which multiplies the texture. With
    /// `pixels`, the texture's RGB bytes are replaced (a generated image).
    MaterialTexture {
        /// The material's name.
        material: String,
        /// The texture's name.
        texture: String,
        /// Colour multiplied with the texture, RGB 0..1.
        tint_rgb: [f64; 3],
        /// New texture repeat `[u, v]`, if given.
        texrepeat: Option<[f64; 2]>,
        /// Replacement RGB8 bytes of the texture, its full size.
        pixels: Option<Vec<u8>>,
    },
    /// Every geom of a body tree (the root body named `body`) gets `material`.
    BodyMaterial {
        /// The root body's name (the object's instance name).
        body: String,
        /// The material (declared through `SceneOptions::extra_assets`).
        material: String,
    },
    /// Mass and inertia of every body of a tree scaled, and the friction of its geoms. With a
    /// friction factor the geoms take contact priority 2, so their friction decides every
    /// contact they make (the finger pads have priority 1); a movable object also takes the
    /// pads' `solref`, `solimp` and `condim`, so its grasp contacts match the source's but
    /// for the friction. Derived constants are recomputed (`mj_setConst`), the model's
    /// visual statistics kept, so nothing rendered changes.
    BodyPhysics {
        /// The root body's name (`table` for the table).
        body: String,
        /// Factor on mass and inertia.
        mass_scale: Option<f64>,
        /// Factor on the three friction coefficients.
        friction_scale: Option<f64>,
    },
    /// A viewpoint shift of a camera about the table centre.
    Camera {
        /// The camera's name.
        camera: String,
        /// The shift.
        shift: ViewShift,
    },
}

fn id_of(model: &MjModel, kind: MjtObjBase, what: &str, name: &str) -> Result<usize, SceneError> {
    model
        .name_to_id(kind, name)
        .ok_or_else(|| SceneError::Edit {
            what: format!("no {what} named `{name}` in the compiled model"),
        })
}

fn f32x3(v: [f64; 3]) -> [f32; 3] {
    [v[0] as f32, v[1] as f32, v[2] as f32]
}

fn scaled(v: [f32; 3], s: [f64; 3]) -> [f32; 3] {
    [
        (f64::from(v[0]) * s[0]) as f32,
        (f64::from(v[1]) * s[1]) as f32,
        (f64::from(v[2]) * s[2]) as f32,
    ]
}

/// Applies `edits` in order.
pub fn apply_edits(model: &mut MjModel, edits: &[ModelEdit]) -> Result<(), SceneError> {
    for edit in edits {
        apply_one(model, edit)?;
    }
    Ok(())
}

fn apply_one(model: &mut MjModel, edit: &ModelEdit) -> Result<(), SceneError> {
    match edit {
        ModelEdit::Light { name, edit } => edit_light(model, name, edit),
        ModelEdit::Headlight(edit) => edit_headlight(model, edit),
        ModelEdit::MaterialRgb {
            material,
            rgb,
            texrepeat,
        } => edit_material_rgb(model, material, *rgb, *texrepeat),
        ModelEdit::MaterialTexture {
            material,
            texture,
            tint_rgb,
            texrepeat,
            pixels,
        } => edit_material_texture(
            model,
            material,
            texture,
            *tint_rgb,
            *texrepeat,
            pixels.as_deref(),
        ),
        ModelEdit::Camera { camera, shift } => edit_camera(model, camera, shift),
        ModelEdit::BodyMaterial { body, material } => edit_body_material(model, body, material),
        ModelEdit::BodyPhysics {
            body,
            mass_scale,
            friction_scale,
        } => edit_body_physics(model, body, *mass_scale, *friction_scale),
    }
}

/// Geoms whose body lies in the tree of root body `root`, and those bodies.
fn tree_of(model: &MjModel, root: usize) -> (Vec<usize>, Vec<usize>) {
    let nbody = model.ffi().nbody as usize;
    let in_tree = |mut b: usize| loop {
        if b == root {
            return true;
        }
        if b == 0 {
            return false;
        }
        b = model.body_parentid()[b] as usize;
    };
    let bodies: Vec<usize> = (0..nbody).filter(|&b| in_tree(b)).collect();
    let geoms = (0..model.ffi().ngeom as usize)
        .filter(|&g| bodies.contains(&(model.geom_bodyid()[g] as usize)))
        .collect();
    (bodies, geoms)
}

/// Every geom of a body tree gets `material` (its rgba is reset so the material shows).
fn edit_body_material(model: &mut MjModel, body: &str, material: &str) -> Result<(), SceneError> {
    let root = id_of(model, MjtObjBase::mjOBJ_BODY, "body", body)?;
    let mat = id_of(model, MjtObjBase::mjOBJ_MATERIAL, "material", material)?;
    let mat = i32::try_from(mat).map_err(|_| SceneError::Edit {
        what: format!("material `{material}`: id {mat} out of range"),
    })?;
    let (_, geoms) = tree_of(model, root);
    if geoms.is_empty() {
        return Err(SceneError::Edit {
            what: format!("body `{body}` has no geoms to recolour"),
        });
    }
    for g in geoms {
        // Invisible geoms (alpha 0, e.g. collision-only helpers) stay invisible.
        if model.geom_rgba()[g][3] == 0.0 {
            continue;
        }
        // SAFETY: `mat` is a material id of this model (looked up by name above).
        unsafe {
            model.geom_matid_mut()[g] = mat;
        }
        model.geom_rgba_mut()[g] = [0.5, 0.5, 0.5, 1.0];
    }
    Ok(())
}

/// The geoms whose contact parameters a grasped object takes (see [`ModelEdit::BodyPhysics`]):
/// the Panda hand's left pad, or the first finger geom of a URDF robot's own hand.
pub const PAD_GEOMS: [&str; 2] = ["panda_leftfinger_pad", "robot/pad"];
/// Contact priority of geoms whose friction was scaled (above the pads' 1).
pub const SCALED_FRICTION_PRIORITY: i32 = 2;

/// Mass/inertia and friction of a body tree.
fn edit_body_physics(
    model: &mut MjModel,
    body: &str,
    mass_scale: Option<f64>,
    friction_scale: Option<f64>,
) -> Result<(), SceneError> {
    let root = id_of(model, MjtObjBase::mjOBJ_BODY, "body", body)?;
    let (bodies, geoms) = tree_of(model, root);
    let movable = model.body_weldid()[root] != 0;
    if let Some(s) = mass_scale {
        if !movable {
            return Err(SceneError::Edit {
                what: format!("body `{body}` is fixed to the world; its mass cannot change"),
            });
        }
        for &b in &bodies {
            model.body_mass_mut()[b] *= s;
            let i = model.body_inertia()[b];
            model.body_inertia_mut()[b] = [i[0] * s, i[1] * s, i[2] * s];
        }
    }
    if let Some(s) = friction_scale {
        let pad = PAD_GEOMS
            .iter()
            .find_map(|n| model.name_to_id(MjtObjBase::mjOBJ_GEOM, n))
            .map_or_else(
                || id_of(model, MjtObjBase::mjOBJ_GEOM, "geom", PAD_GEOMS[0]),
                Ok,
            )?;
        let (pad_ref, pad_imp, pad_condim) = (
            model.geom_solref()[pad],
            model.geom_solimp()[pad],
            model.geom_condim()[pad],
        );
        for &g in &geoms {
            if model.geom_contype()[g] == 0 && model.geom_conaffinity()[g] == 0 {
                continue;
            }
            let f = model.geom_friction()[g];
            model.geom_friction_mut()[g] = [f[0] * s, f[1] * s, f[2] * s];
            model.geom_priority_mut()[g] = SCALED_FRICTION_PRIORITY;
            if movable {
                model.geom_solref_mut()[g] = pad_ref;
                model.geom_solimp_mut()[g] = pad_imp;
                // SAFETY: the value is another geom's compiled condim, so a valid one.
                unsafe {
                    model.geom_condim_mut()[g] = pad_condim;
                }
            }
        }
    }
    if mass_scale.is_some() {
        // Subtree masses and the solver's inverse weights follow the mass (`mj_setConst`).
        // It also recomputes the model's extent and centre, which the renderer's clip planes
        // and shadow map use; they are put back so nothing rendered changes.
        let (extent, center, meansize) = {
            let st = &model.ffi().stat;
            (st.extent, st.center, st.meansize)
        };
        mujoco_rs::prelude::MjData::new(&mut *model).set_const();
        // SAFETY: plain numbers of the model's statistics are restored; no pointer is touched.
        let st = unsafe { &mut model.ffi_mut().stat };
        st.extent = extent;
        st.center = center;
        st.meansize = meansize;
    }
    Ok(())
}

/// A named light's colours, pose, shadow, activity and scale.
fn edit_light(model: &mut MjModel, name: &str, edit: &LightEdit) -> Result<(), SceneError> {
    let id = id_of(model, MjtObjBase::mjOBJ_LIGHT, "light", name)?;
    if let Some(v) = edit.diffuse {
        model.light_diffuse_mut()[id] = f32x3(v);
    }
    if let Some(v) = edit.specular {
        model.light_specular_mut()[id] = f32x3(v);
    }
    if let Some(v) = edit.ambient {
        model.light_ambient_mut()[id] = f32x3(v);
    }
    if let Some(v) = edit.pos_m {
        model.light_pos_mut()[id] = v;
        model.light_pos0_mut()[id] = v;
    }
    if let Some(v) = edit.dir {
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if n < 1e-12 {
            return Err(SceneError::Edit {
                what: format!("light `{name}`: zero direction"),
            });
        }
        let d = [v[0] / n, v[1] / n, v[2] / n];
        model.light_dir_mut()[id] = d;
        model.light_dir0_mut()[id] = d;
    }
    if let Some(b) = edit.castshadow {
        model.light_castshadow_mut()[id] = b;
    }
    if let Some(b) = edit.active {
        model.light_active_mut()[id] = b;
    }
    if let Some(s) = edit.scale {
        let d = model.light_diffuse()[id];
        let sp = model.light_specular()[id];
        model.light_diffuse_mut()[id] = scaled(d, s);
        model.light_specular_mut()[id] = scaled(sp, s);
    }
    Ok(())
}

/// The headlight's colours, activity and scale.
fn edit_headlight(model: &mut MjModel, edit: &LightEdit) -> Result<(), SceneError> {
    let h = &mut model.vis_mut().headlight;
    if let Some(v) = edit.diffuse {
        h.diffuse = f32x3(v);
    }
    if let Some(v) = edit.specular {
        h.specular = f32x3(v);
    }
    if let Some(v) = edit.ambient {
        h.ambient = f32x3(v);
    }
    if let Some(b) = edit.active {
        h.active = i32::from(b);
    }
    if let Some(s) = edit.scale {
        h.diffuse = scaled(h.diffuse, s);
        h.specular = scaled(h.specular, s);
        h.ambient = scaled(h.ambient, s);
    }
    Ok(())
}

/// A material's flat colour (keeping its alpha) and texture repeat.
fn edit_material_rgb(
    model: &mut MjModel,
    material: &str,
    rgb: [f64; 3],
    texrepeat: Option<[f64; 2]>,
) -> Result<(), SceneError> {
    let id = id_of(model, MjtObjBase::mjOBJ_MATERIAL, "material", material)?;
    let alpha = model.mat_rgba()[id][3];
    let c = f32x3(rgb);
    model.mat_rgba_mut()[id] = [c[0], c[1], c[2], alpha];
    if let Some(r) = texrepeat {
        model.mat_texrepeat_mut()[id] = [r[0] as f32, r[1] as f32];
    }
    Ok(())
}

/// A material's texture (pixels replaced in place), tint and repeat.
fn edit_material_texture(
    model: &mut MjModel,
    material: &str,
    texture: &str,
    tint_rgb: [f64; 3],
    texrepeat: Option<[f64; 2]>,
    pixels: Option<&[u8]>,
) -> Result<(), SceneError> {
    let mat = id_of(model, MjtObjBase::mjOBJ_MATERIAL, "material", material)?;
    let tex = id_of(model, MjtObjBase::mjOBJ_TEXTURE, "texture", texture)?;
    if let Some(px) = pixels {
        let adr = model.tex_adr()[tex];
        let len = model.tex_width()[tex] as usize
            * model.tex_height()[tex] as usize
            * model.tex_nchannel()[tex] as usize;
        if adr < 0 || model.tex_nchannel()[tex] != 3 || px.len() != len {
            return Err(SceneError::Edit {
                what: format!(
                    "texture `{texture}`: cannot take {} bytes (needs an embedded RGB \
                     texture of {len} bytes)",
                    px.len()
                ),
            });
        }
        let adr = adr as usize;
        model.tex_data_mut()[adr..adr + len].copy_from_slice(px);
    }
    let alpha = model.mat_rgba()[mat][3];
    let t = f32x3(tint_rgb);
    model.mat_rgba_mut()[mat] = [t[0], t[1], t[2], alpha];
    if let Some(r) = texrepeat {
        model.mat_texrepeat_mut()[mat] = [r[0] as f32, r[1] as f32];
        // Repeats per metre, so the pattern keeps its scale on every face.
        model.mat_texuniform_mut()[mat] = true;
    }
    let tex_id = i32::try_from(tex).map_err(|_| SceneError::Edit {
        what: format!("texture `{texture}`: id {tex} out of range"),
    })?;
    // SAFETY: `tex` is a valid texture id of this model (looked up by name above), so
    // MuJoCo's renderer indexes a texture that exists; `mat` is a valid material row.
    unsafe {
        model.mat_texid_mut()[mat][MjtTextureRoleBase::mjTEXROLE_RGB as usize] = tex_id;
    }
    Ok(())
}

/// A world-fixed camera moved by a view shift about the table centre.
fn edit_camera(model: &mut MjModel, camera: &str, shift: &ViewShift) -> Result<(), SceneError> {
    let id = id_of(model, MjtObjBase::mjOBJ_CAMERA, "camera", camera)?;
    if model.cam_bodyid()[id] != 0 {
        return Err(SceneError::Edit {
            what: format!("camera `{camera}` is not fixed to the world"),
        });
    }
    let p = model.cam_pos()[id];
    let q = model.cam_quat()[id];
    let base = CameraPose {
        pos_m: Point3::new(p[0], p[1], p[2]),
        world_from_camera: UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            q[0], q[1], q[2], q[3],
        )),
    };
    let moved = shift.apply(&base, Point3::from(TABLE_CENTER_M));
    let pos = [moved.pos_m.x, moved.pos_m.y, moved.pos_m.z];
    model.cam_pos_mut()[id] = pos;
    model.cam_pos0_mut()[id] = pos;
    model.cam_quat_mut()[id] = moved.quat_wxyz();
    Ok(())
}
