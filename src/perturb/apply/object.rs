//! Applying the object families: a material of its own for a recoloured object, geometry
//! scale and replacement fragments in the scene options, mass and friction as model edits.

use super::{ApplyError, rgb_attr};
use crate::perturb::resolve::{ObjectLook, ObjectLookPlan, ObjectPhysicsPlan};
use crate::perturb::texture;
use crate::scene::{AssetLibrary, ModelEdit, SceneOptions};

/// The material a recoloured object gets.
pub fn look_material(object: &str) -> String {
    format!("safecast_look_{object}")
}

/// Declares the object's own material (and generated texture) and binds it to every geom of
/// the object.
pub(super) fn apply_look(plan: &ObjectLookPlan, options: &mut SceneOptions) {
    let material = look_material(&plan.object);
    match &plan.look {
        ObjectLook::Flat { rgb } => {
            options.extra_assets.0.push_str(&format!(
                "<material name=\"{material}\" rgba=\"{} 1\" specular=\"0.3\" shininess=\"0.5\"/>",
                rgb_attr(*rgb)
            ));
        }
        ObjectLook::Pattern {
            pattern,
            repeat_per_m,
        } => {
            let image = texture::pattern(pattern);
            let (w, h) = image.dimensions();
            let tex = format!("{material}_tex");
            options.extra_assets.0.push_str(&format!(
                "<texture name=\"{tex}\" type=\"2d\" builtin=\"flat\" rgb1=\"1 1 1\" \
                 width=\"{w}\" height=\"{h}\"/><material name=\"{material}\" texture=\"{tex}\" \
                 specular=\"0.3\" shininess=\"0.5\"/>"
            ));
            options.model_edits.push(ModelEdit::MaterialTexture {
                material: material.clone(),
                texture: tex,
                tint_rgb: [1.0; 3],
                texrepeat: Some([*repeat_per_m, *repeat_per_m]),
                pixels: Some(image.into_raw()),
            });
        }
    }
    options.model_edits.push(ModelEdit::BodyMaterial {
        body: plan.object.clone(),
        material,
    });
}

/// Builds `object` from the replacement fragment `asset` (a file under the library root).
pub(super) fn apply_swap(
    id: &str,
    object: &str,
    asset: &std::path::Path,
    library: &AssetLibrary,
    options: &mut SceneOptions,
) -> Result<(), ApplyError> {
    let fragment = asset
        .strip_prefix(library.root())
        .map_err(|_| ApplyError::AssetOutsideLibrary {
            perturbation: id.to_string(),
            path: asset.to_path_buf(),
        })?
        .to_string_lossy()
        .replace('\\', "/");
    options.object_swap.insert(object.to_string(), fragment);
    Ok(())
}

/// Mass and friction factors as a model edit (factors of several plans multiply).
pub(super) fn apply_physics(plan: &ObjectPhysicsPlan, options: &mut SceneOptions) {
    for e in &mut options.model_edits {
        if let ModelEdit::BodyPhysics {
            body,
            mass_scale,
            friction_scale,
        } = e
            && *body == plan.object
        {
            *mass_scale = mul(*mass_scale, plan.mass_scale);
            *friction_scale = mul(*friction_scale, plan.friction_scale);
            return;
        }
    }
    options.model_edits.push(ModelEdit::BodyPhysics {
        body: plan.object.clone(),
        mass_scale: plan.mass_scale,
        friction_scale: plan.friction_scale,
    });
}

fn mul(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(x), Some(y)) => Some(x * y),
        (x, None) => x,
        (None, y) => y,
    }
}

#[cfg(test)]
mod tests;
