//! Lighter visual assets for the `fast` profile: simplified visual meshes and downscaled
//! textures, written into the renderer's private copy of the model before MuJoCo uploads it
//! to OpenGL.
//!
//! **Meshes.** `mjr_uploadMesh` draws faces `mesh_faceadr .. mesh_faceadr + mesh_facenum`,
//! each corner taking its position, normal and texcoord through `mesh_face`,
//! `mesh_facenormal` and `mesh_facetexcoord`. A simplified mesh keeps its vertex, normal and
//! texcoord arrays (so its frame, UVs and material are the original's): its kept faces are
//! written into the first slots of its face arrays and `mesh_facenum` is lowered. Only
//! meshes drawn by visual geoms alone (`contype == 0 && conaffinity == 0`) are touched, and
//! only those above [`MeshBudget::min_faces`]; physics never sees this copy anyway.
//!
//! **Textures.** `mjr_uploadTexture` uploads `tex_width × tex_height` texels from
//! `tex_data + tex_adr` and builds mipmaps. A texture larger than the frame can resolve is
//! halved (2×2 box filter, what the mipmap chain does) until it fits, the smaller image
//! written at the same address. Frames sample the same mipmap levels as before, so the look
//! barely moves; the upload and mipmap generation get cheaper.

use std::collections::HashMap;

use mujoco_rs::prelude::{MjModel, MjtGeomBase};

/// Which meshes to simplify, and how far.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeshBudget {
    /// Meshes with at most this many faces are kept as they are.
    pub min_faces: usize,
    /// A simplified mesh keeps about this fraction of its faces...
    pub keep_fraction: f32,
    /// ...but never fewer than this many faces.
    pub floor_faces: usize,
    /// Largest geometric error allowed, as a fraction of the mesh's extent.
    pub max_error: f32,
}

impl Default for MeshBudget {
    fn default() -> Self {
        // Measured on LIBERO's task-0/3/7 scenes (examples/libero_fidelity.rs): PSNR ≥ 30.5 dB
        // against the real LIBERO at 256 px with about a fifth of the visual faces.
        Self {
            min_faces: 2000,
            keep_fraction: 0.05,
            floor_faces: 1000,
            max_error: 0.015,
        }
    }
}

/// What [`simplify_visual_meshes`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SimplifyReport {
    /// Meshes simplified.
    pub meshes: usize,
    /// Faces of those meshes before.
    pub faces_before: usize,
    /// Faces of those meshes after.
    pub faces_after: usize,
}

/// Per mesh id: whether only visual geoms (no contact type or affinity) draw it, and whether
/// any geom drawing it has a textured material.
fn visual_only_meshes(model: &MjModel) -> (Vec<bool>, Vec<bool>) {
    let nmesh = model.ffi().nmesh.max(0) as usize;
    let mut textured = vec![false; nmesh];
    let mut visual = vec![false; nmesh];
    let mut collision = vec![false; nmesh];
    let types = model.geom_type();
    let ids = model.geom_dataid();
    let contype = model.geom_contype();
    let conaffinity = model.geom_conaffinity();
    for g in 0..types.len() {
        if types[g] != MjtGeomBase::mjGEOM_MESH {
            continue;
        }
        let Some(m) = usize::try_from(ids[g]).ok().filter(|&m| m < nmesh) else {
            continue;
        };
        let mat = usize::try_from(model.geom_matid()[g]).ok();
        if let Some(texids) = mat.and_then(|mat| model.mat_texid().get(mat)) {
            textured[m] |= texids.iter().any(|&t| t >= 0);
        }
        if contype[g] == 0 && conaffinity[g] == 0 {
            visual[m] = true;
        } else {
            collision[m] = true;
        }
    }
    let only = visual
        .iter()
        .zip(&collision)
        .map(|(&v, &c)| v && !c)
        .collect();
    (only, textured)
}

/// One mesh's faces as a single indexed triangle list: a unified vertex per distinct
/// (vertex, normal, texcoord) corner.
struct Unified {
    /// Per unified vertex: the mesh-local (vertex, normal, texcoord) indices.
    corners: Vec<[i32; 3]>,
    positions: Vec<[f32; 3]>,
    /// Per unified vertex: normal xyz, then uv (zeros without texcoords).
    attributes: Vec<f32>,
    indices: Vec<u32>,
}

/// Attributes per unified vertex: normal (3) and texcoord (2).
const ATTRS: usize = 5;
/// How much the simplifier weighs normals and texcoords against positions.
const ATTR_WEIGHTS: [f32; ATTRS] = [0.5, 0.5, 0.5, 1.0, 1.0];
/// Texcoords closer than 1/65536 weld.
const UV_QUANTUM: f32 = 65536.0;

fn unify(model: &MjModel, mesh: usize, textured: bool) -> Option<Unified> {
    let vertadr = usize::try_from(model.mesh_vertadr()[mesh]).ok()?;
    let vertnum = usize::try_from(model.mesh_vertnum()[mesh]).ok()?;
    let normaladr = usize::try_from(model.mesh_normaladr()[mesh]).ok()?;
    let normalnum = usize::try_from(model.mesh_normalnum()[mesh]).ok()?;
    let texadr = usize::try_from(model.mesh_texcoordadr()[mesh]).ok();
    let texnum = usize::try_from(model.mesh_texcoordnum()[mesh]).unwrap_or(0);
    let faceadr = usize::try_from(model.mesh_faceadr()[mesh]).ok()?;
    let facenum = usize::try_from(model.mesh_facenum()[mesh]).ok()?;
    let (verts, normals, texcoords) = (
        model.mesh_vert(),
        model.mesh_normal(),
        model.mesh_texcoord(),
    );
    let (faces, facenormals, facetex) = (
        model.mesh_face(),
        model.mesh_facenormal(),
        model.mesh_facetexcoord(),
    );
    // Corners that agree in position and texcoord value become one vertex, whatever their
    // indices: MuJoCo's compiler gives a textured mesh a vertex per face corner, which would
    // leave the simplifier a soup of separate triangles. A welded vertex keeps the normal of
    // its first corner (normals also weigh in the simplifier's error). Texcoords count only
    // where a geom's material has a texture: elsewhere MuJoCo ignores them, and welding by
    // position alone lets untextured meshes simplify across their UV charts.
    let mut lookup: HashMap<[u32; 5], u32> = HashMap::new();
    let mut out = Unified {
        corners: Vec::new(),
        positions: Vec::new(),
        attributes: Vec::new(),
        indices: Vec::with_capacity(facenum * 3),
    };
    for f in faceadr..faceadr + facenum {
        for k in 0..3 {
            let corner = [faces[f][k], facenormals[f][k], facetex[f][k]];
            let v = usize::try_from(corner[0]).ok().filter(|&v| v < vertnum)?;
            let n = usize::try_from(corner[1]).ok().filter(|&n| n < normalnum)?;
            let uv = match texadr {
                Some(adr) => {
                    let t = usize::try_from(corner[2]).ok().filter(|&t| t < texnum)?;
                    texcoords[adr + t]
                }
                None => [0.0; 2],
            };
            let (p, nrm) = (verts[vertadr + v], normals[normaladr + n]);
            let q = |x: f32, scale: f32| (x * scale).round() as i32 as u32;
            let key = [
                p[0].to_bits(),
                p[1].to_bits(),
                p[2].to_bits(),
                q(uv[0], UV_QUANTUM),
                q(uv[1], UV_QUANTUM),
            ];
            let key = if textured {
                key
            } else {
                [key[0], key[1], key[2], 0, 0]
            };
            let next = out.corners.len() as u32;
            let i = *lookup.entry(key).or_insert(next);
            if i == next {
                out.corners.push(corner);
                out.positions.push(p);
                out.attributes.extend_from_slice(&nrm);
                out.attributes.extend_from_slice(&uv);
            }
            out.indices.push(i);
        }
    }
    Some(out)
}

/// Simplified faces of one mesh, as mesh-local corner triples; `None` when simplification
/// does not reduce it.
fn simplified_faces(
    model: &MjModel,
    mesh: usize,
    textured: bool,
    budget: &MeshBudget,
) -> Option<Vec<[[i32; 3]; 3]>> {
    let u = unify(model, mesh, textured)?;
    let faces = u.indices.len() / 3;
    let target = ((faces as f32 * budget.keep_fraction) as usize).max(budget.floor_faces);
    if target >= faces {
        return None;
    }
    let locks = vec![false; u.positions.len()];
    let kept = meshopt::simplify_with_attributes_and_locks_decoder(
        &u.indices,
        &u.positions,
        &u.attributes,
        &ATTR_WEIGHTS,
        ATTRS * std::mem::size_of::<f32>(),
        &locks,
        target * 3,
        budget.max_error,
        meshopt::SimplifyOptions::None,
        None,
    );
    if kept.is_empty() || kept.len() >= u.indices.len() {
        return None;
    }
    Some(
        kept.chunks_exact(3)
            .map(|t| std::array::from_fn(|k| u.corners[t[k] as usize]))
            .collect(),
    )
}

/// Simplifies, in place, every visual-only mesh of `model` over `budget.min_faces` faces.
pub fn simplify_visual_meshes(model: &mut MjModel, budget: &MeshBudget) -> SimplifyReport {
    let (visual, textured) = visual_only_meshes(model);
    let mut report = SimplifyReport::default();
    for (mesh, &only_visual) in visual.iter().enumerate() {
        let facenum = model.mesh_facenum()[mesh].max(0) as usize;
        if !only_visual || facenum <= budget.min_faces {
            continue;
        }
        let Some(kept) = simplified_faces(model, mesh, textured[mesh], budget) else {
            continue;
        };
        let faceadr = model.mesh_faceadr()[mesh].max(0) as usize;
        // SAFETY: every index written comes from this mesh's own faces, so it stays within
        // the mesh's vertex, normal and texcoord ranges; the kept faces are fewer than the
        // mesh's, so they fit in its slots and `mesh_facenum` only shrinks.
        unsafe {
            for (i, tri) in kept.iter().enumerate() {
                let f = faceadr + i;
                model.mesh_face_mut()[f] = [tri[0][0], tri[1][0], tri[2][0]];
                model.mesh_facenormal_mut()[f] = [tri[0][1], tri[1][1], tri[2][1]];
                model.mesh_facetexcoord_mut()[f] = [tri[0][2], tri[1][2], tri[2][2]];
            }
            model.mesh_facenum_mut()[mesh] = kept.len() as i32;
        }
        report.meshes += 1;
        report.faces_before += facenum;
        report.faces_after += kept.len();
    }
    report
}

/// What [`downscale_textures`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TextureReport {
    /// Textures downscaled.
    pub textures: usize,
    /// Their texels before.
    pub texels_before: usize,
    /// Their texels after.
    pub texels_after: usize,
}

/// Halves an `w × h × c` image with a 2×2 box filter (`w` and `h` even).
fn halve(src: &[u8], w: usize, h: usize, c: usize) -> Vec<u8> {
    let (ow, oh) = (w / 2, h / 2);
    let mut out = vec![0u8; ow * oh * c];
    for y in 0..oh {
        for x in 0..ow {
            for ch in 0..c {
                let at = |xx: usize, yy: usize| src[(yy * w + xx) * c + ch] as u32;
                let sum = at(2 * x, 2 * y)
                    + at(2 * x + 1, 2 * y)
                    + at(2 * x, 2 * y + 1)
                    + at(2 * x + 1, 2 * y + 1);
                out[(y * ow + x) * c + ch] = ((sum + 2) / 4) as u8;
            }
        }
    }
    out
}

/// Downscales, in place, every embedded texture whose width exceeds `max_side` texels, by
/// halving until it fits (both sides must stay even to halve). Cube textures keep their
/// layout: six stacked faces halve into six stacked faces.
pub fn downscale_textures(model: &mut MjModel, max_side: usize) -> TextureReport {
    let mut report = TextureReport::default();
    let ntex = model.ffi().ntex.max(0) as usize;
    let ntexdata = model.ffi().ntexdata.max(0) as usize;
    for t in 0..ntex {
        let (Ok(mut w), Ok(mut h), Ok(c), Ok(adr)) = (
            usize::try_from(model.tex_width()[t]),
            usize::try_from(model.tex_height()[t]),
            usize::try_from(model.tex_nchannel()[t]),
            usize::try_from(model.tex_adr()[t]),
        ) else {
            continue;
        };
        if w <= max_side || !(3..=4).contains(&c) || adr + w * h * c > ntexdata {
            continue;
        }
        let before = w * h;
        let mut img = model.tex_data()[adr..adr + w * h * c].to_vec();
        while w > max_side && w % 2 == 0 && h % 2 == 0 {
            img = halve(&img, w, h, c);
            w /= 2;
            h /= 2;
        }
        if w * h == before {
            continue;
        }
        // SAFETY: the smaller image is written over the start of this texture's own slot of
        // `tex_data` (checked in bounds above), and the new sizes describe exactly it.
        unsafe {
            let data = std::slice::from_raw_parts_mut(model.ffi_mut().tex_data, ntexdata);
            data[adr..adr + img.len()].copy_from_slice(&img);
            model.tex_width_mut()[t] = w as i32;
            model.tex_height_mut()[t] = h as i32;
        }
        report.textures += 1;
        report.texels_before += before;
        report.texels_after += w * h;
    }
    report
}

/// Faces of the meshes that only visual geoms draw.
pub fn visual_face_count(model: &MjModel) -> usize {
    let (visual, _) = visual_only_meshes(model);
    visual
        .iter()
        .zip(model.mesh_facenum())
        .filter(|(v, _)| **v)
        .map(|(_, &n)| n.max(0) as usize)
        .sum()
}

/// How the `fast` profile lightens a heavy model, such as LIBERO's world with its scanned
/// objects: simplified visual meshes, textures no larger than the frame resolves,
/// supersampling instead of multisampling, and the scene's reflections kept. A model whose
/// visual meshes hold at most [`Lightening::heavy_faces`] faces renders as it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lightening {
    /// A model is heavy when its visual-only meshes hold more faces than this.
    pub heavy_faces: usize,
    /// Which meshes to simplify, and how far.
    pub budget: MeshBudget,
    /// Largest texture side kept, in texels per frame pixel (0: textures as they are).
    pub texels_per_px: usize,
    /// Side of the supersampling grid: frames render at `supersample × size` pixels and are
    /// box-filtered down (1: none). llvmpipe is vertex-bound on such scenes, so 2 costs
    /// little, where 4× multisampling costs half a frame more.
    pub supersample: u32,
    /// Keep the scene's reflections (one more pass over the scene; LIBERO's table reflects).
    pub reflection: bool,
}

impl Default for Lightening {
    fn default() -> Self {
        Self {
            heavy_faces: 100_000,
            budget: MeshBudget::default(),
            texels_per_px: 8,
            supersample: 2,
            reflection: true,
        }
    }
}

/// What [`Lightening::apply`] did to a heavy model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LighteningReport {
    /// The meshes simplified.
    pub meshes: SimplifyReport,
    /// The textures downscaled.
    pub textures: TextureReport,
    /// The supersampling grid side.
    pub supersample: u32,
    /// Whether reflections are kept.
    pub reflection: bool,
}

impl Lightening {
    /// Lightens `model` for `size_px` frames when it is heavy; `None` leaves it untouched.
    pub fn apply(&self, model: &mut MjModel, size_px: u32) -> Option<LighteningReport> {
        if visual_face_count(model) <= self.heavy_faces {
            return None;
        }
        let meshes = simplify_visual_meshes(model, &self.budget);
        let supersample = self.supersample.max(1);
        let textures = if self.texels_per_px == 0 {
            TextureReport::default()
        } else {
            let side = self.texels_per_px * (size_px * supersample) as usize;
            downscale_textures(model, side)
        };
        Some(LighteningReport {
            meshes,
            textures,
            supersample,
            reflection: self.reflection,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A `n × n` grid of quads as an XML mesh (2·n² faces), with texcoords.
    fn grid_mesh(name: &str, n: usize) -> String {
        let mut verts = String::new();
        let mut uv = String::new();
        for y in 0..=n {
            for x in 0..=n {
                let (u, v) = (x as f64 / n as f64, y as f64 / n as f64);
                let z = 0.02 * (6.0 * u).sin() * (4.0 * v).cos();
                verts += &format!("{} {} {z} ", u * 0.2, v * 0.2);
                uv += &format!("{u} {v} ");
            }
        }
        let mut faces = String::new();
        for y in 0..n {
            for x in 0..n {
                let a = y * (n + 1) + x;
                let (b, c, d) = (a + 1, a + n + 1, a + n + 2);
                faces += &format!("{a} {b} {d} {a} {d} {c} ");
            }
        }
        format!(r#"<mesh name="{name}" vertex="{verts}" texcoord="{uv}" face="{faces}"/>"#)
    }

    fn model() -> MjModel {
        let xml = format!(
            r#"<mujoco><asset>{}{}
                 <texture name="t" type="2d" builtin="checker" width="64" height="64"
                   rgb1="1 1 1" rgb2="0 0 0"/>
                 <material name="m" texture="t"/></asset>
               <worldbody>
                 <geom type="mesh" mesh="visual" material="m" contype="0" conaffinity="0"
                   group="1"/>
                 <body pos="1 0 0"><geom type="mesh" mesh="shared" contype="0"
                   conaffinity="0" group="1"/>
                   <geom type="mesh" mesh="shared" group="0"/></body>
               </worldbody></mujoco>"#,
            grid_mesh("visual", 40),
            grid_mesh("shared", 40)
        );
        MjModel::from_xml_string(&xml).unwrap()
    }

    /// The visual-only mesh loses most of its faces and keeps valid indices; the mesh a
    /// collision geom also uses is untouched.
    #[test]
    fn only_visual_meshes_simplify_and_stay_valid() {
        let mut m = model();
        let before: Vec<i32> = m.mesh_facenum().to_vec();
        let shared_faces = m.mesh_face()[before[0] as usize..].to_vec();
        assert_eq!(visual_face_count(&m), 3200);
        let budget = MeshBudget {
            min_faces: 1000,
            keep_fraction: 0.1,
            floor_faces: 100,
            max_error: 0.05,
        };
        let r = simplify_visual_meshes(&mut m, &budget);
        assert_eq!(r.meshes, 1);
        let after = m.mesh_facenum();
        assert!(after[0] < before[0] / 4 && after[0] > 0, "{after:?}");
        assert_eq!(after[1], before[1]);
        assert_eq!(&m.mesh_face()[before[0] as usize..], &shared_faces[..]);
        let (vn, tn) = (m.mesh_vertnum()[0], m.mesh_texcoordnum()[0]);
        for f in 0..after[0] as usize {
            assert!(m.mesh_face()[f].iter().all(|&v| (0..vn).contains(&v)));
            assert!(
                m.mesh_facetexcoord()[f]
                    .iter()
                    .all(|&t| (0..tn).contains(&t))
            );
        }
    }

    #[test]
    fn a_light_model_is_left_alone_and_large_textures_shrink() {
        let mut m = model();
        let faces = m.mesh_facenum().to_vec();
        assert!(Lightening::default().apply(&mut m, 128).is_none());
        assert_eq!(m.mesh_facenum(), &faces[..]);
        let r = downscale_textures(&mut m, 16);
        assert_eq!(
            (r.textures, r.texels_before, r.texels_after),
            (1, 4096, 256)
        );
        assert_eq!((m.tex_width()[0], m.tex_height()[0]), (16, 16));
    }

    #[test]
    fn halving_averages_blocks() {
        // 2×2 RGB: one output texel, the rounded mean.
        let src = [0, 10, 255, 2, 10, 255, 4, 10, 0, 5, 11, 0];
        assert_eq!(halve(&src, 2, 2, 3), vec![3, 10, 128]);
    }
}
