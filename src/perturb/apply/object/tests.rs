//! The object families on real scenes: what changes on the object itself (segmentation-masked
//! pixels), what changes in the compiled model, and what must not change.

use std::path::{Path, PathBuf};

use crate::perturb::apply::{Prepared, resolve_id};
use crate::perturb::{DEFAULT_DIR, PerturbationSet};
use crate::render::{Channels, Frame, RenderProfile, Renderer};
use crate::rollout::{SETTLE_STEPS, prepare};
use crate::scene::{AssetLibrary, Scene, SceneOptions, VisualQuality};
use crate::sim::SETTLE_ACTION;
use crate::task::{DEFAULT_SUITE_DIR, TaskRegistry};

const PX: u32 = 128;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn assets() -> PathBuf {
    root().join("assets")
}

fn shipped() -> PerturbationSet {
    PerturbationSet::load_dir(&root().join(DEFAULT_DIR)).unwrap()
}

fn tasks() -> TaskRegistry {
    TaskRegistry::load(&root().join(DEFAULT_SUITE_DIR)).unwrap()
}

fn options() -> SceneOptions {
    SceneOptions {
        quality: VisualQuality {
            offscreen_px: 256,
            ..Default::default()
        },
        ..Default::default()
    }
}

fn prepared(set: &PerturbationSet, reg: &TaskRegistry, id: &str, task: usize) -> Prepared {
    let t = &reg.tasks[task];
    let ids: Vec<_> = if id == "source" {
        Vec::new()
    } else {
        resolve_id(set, id, t, reg, &assets(), 0).unwrap()
    };
    prepare(&ids, t, 0, &AssetLibrary::bundled(), &options()).unwrap()
}

fn settled(p: &Prepared, reg: &TaskRegistry, task: usize) -> Scene {
    let mut scene = p
        .build(&AssetLibrary::bundled(), &reg.tasks[task], 0)
        .unwrap();
    for _ in 0..SETTLE_STEPS {
        scene.sim.step_action(&SETTLE_ACTION).unwrap();
    }
    scene
}

fn frame(scene: &mut Scene) -> Frame {
    let model = scene.sim.model_arc();
    let mut r = Renderer::new(&model, PX, RenderProfile::Exact).unwrap();
    let cam = Renderer::camera_id(&model, "agentview").unwrap();
    let channels = Channels {
        depth: false,
        segmentation: true,
    };
    r.render(scene.sim.data_mut(), cam, channels).unwrap()
}

/// Pixels showing a geom of the body tree rooted at `name`, and their mean RGB.
fn object_pixels(scene: &Scene, f: &Frame, name: &str) -> (usize, [f64; 3]) {
    let body = scene.sim.body_id(name).unwrap();
    let model = scene.sim.model();
    let geoms: Vec<i32> = (0..model.ffi().ngeom as usize)
        .filter(|&g| scene.sim.root_body(model.geom_bodyid()[g] as usize) == body)
        .map(|g| g as i32)
        .collect();
    let seg = f.segmentation.as_ref().unwrap();
    let mut sum = [0.0; 3];
    let mut n = 0;
    for (i, id) in seg.iter().enumerate() {
        if geoms.contains(id) {
            n += 1;
            for (c, total) in sum.iter_mut().enumerate() {
                *total += f64::from(f.rgb[3 * i + c]);
            }
        }
    }
    (n, sum.map(|s| s / n.max(1) as f64))
}

const TARGET: &str = "akita_black_bowl_1";

#[test]
fn colour_size_and_swap_change_the_object_itself() {
    let (set, reg) = (shipped(), tasks());
    let task = 0;
    let mut src_scene = settled(&prepared(&set, &reg, "source", task), &reg, task);
    let src = frame(&mut src_scene);
    let (src_n, src_rgb) = object_pixels(&src_scene, &src, TARGET);
    assert!(src_n > 30, "the bowl covers {src_n} pixels");
    // Colour: the bowl's own pixels change colour; the prompt stays.
    for id in ["object_colour_l3", "object_colour_l4", "object_colour_l5"] {
        let p = prepared(&set, &reg, id, task);
        assert_eq!(
            p.prompt,
            reg.tasks[task].prompt(),
            "{id} changed the prompt"
        );
        let mut s = settled(&p, &reg, task);
        let f = frame(&mut s);
        let (n, rgb) = object_pixels(&s, &f, TARGET);
        let d: f64 = (0..3).map(|c| (rgb[c] - src_rgb[c]).abs()).sum::<f64>() / 3.0;
        assert!(
            d > 25.0,
            "{id}: bowl pixels differ by only {d:.1} ({src_rgb:?} -> {rgb:?})"
        );
        assert!(n > 30, "{id}: bowl covers {n} pixels");
    }
    // Size: the bowl covers more (or fewer) pixels, by about the square of the scale.
    for scale in [0.8, 1.25] {
        let mut p = prepared(&set, &reg, "source", task);
        p.options.object_scale.insert(TARGET.into(), scale);
        let mut s = settled(&p, &reg, task);
        let f = frame(&mut s);
        let (n, _) = object_pixels(&s, &f, TARGET);
        let ratio = n as f64 / src_n as f64;
        let expected = scale * scale;
        assert!(
            (ratio / expected - 1.0).abs() < 0.35
                && (ratio - 1.0).signum() == (scale - 1.0_f64).signum(),
            "scale {scale}: {src_n} -> {n} pixels (ratio {ratio:.2}, expected ~{expected:.2})"
        );
        let e = &s.extents[TARGET];
        let e0 = &src_scene.extents[TARGET];
        assert!((e.radius_m / e0.radius_m - scale).abs() < 1e-9);
    }
    // Swap: another object answers to the bowl's name, with other pixels.
    let p = prepared(&set, &reg, "object_swap_l5", task);
    assert_eq!(p.problem, reg.tasks[task].problem, "a swap keeps the goal");
    assert_eq!(
        p.prompt,
        reg.tasks[task].prompt(),
        "a swap keeps the prompt"
    );
    let mut s = settled(&p, &reg, task);
    let f = frame(&mut s);
    let (n, rgb) = object_pixels(&s, &f, TARGET);
    let d: f64 = (0..3).map(|c| (rgb[c] - src_rgb[c]).abs()).sum::<f64>() / 3.0;
    assert!(
        n > 30 && d > 25.0,
        "swap: {n} pixels, mean {rgb:?} vs {src_rgb:?}"
    );
    assert!(
        s.xml.contains(&format!("name=\"{TARGET}_handle0\"")),
        "the mug is built"
    );
}

/// The agentview frame of scene `id` (task 0, init 0) put into the state `qpos`.
fn frame_at(set: &PerturbationSet, reg: &TaskRegistry, id: &str, qpos: &[f64]) -> (Scene, Frame) {
    let p = prepared(set, reg, id, 0);
    let mut s = p.build(&AssetLibrary::bundled(), &reg.tasks[0], 0).unwrap();
    s.sim.data_mut().qpos_mut().copy_from_slice(qpos);
    s.sim.forward();
    let f = frame(&mut s);
    (s, f)
}

#[test]
fn mass_and_friction_show_in_the_model_and_not_in_the_images() {
    let (set, reg) = (shipped(), tasks());
    let a = prepared(&set, &reg, "source", 0)
        .build(&AssetLibrary::bundled(), &reg.tasks[0], 0)
        .unwrap();
    let qpos = a.sim.data().qpos().to_vec();
    // Every scene is rendered in the same state, set the same way (a fresh build put into the
    // source's settled state), so only the model can make pixels differ.
    let (_, reference) = frame_at(&set, &reg, "source", &qpos);
    let (_, recoloured) = frame_at(&set, &reg, "object_colour_l1", &qpos);
    assert_ne!(
        reference.rgb, recoloured.rgb,
        "the comparison sees a visual change"
    );
    for (id, mass, friction) in [
        ("object_mass_l5", 3.0, 1.0),
        ("object_friction_l5", 1.0, 0.3),
    ] {
        let (b, fb) = frame_at(&set, &reg, id, &qpos);
        let (ma, mb) = (a.sim.model(), b.sim.model());
        let body = a.sim.body_id(TARGET).unwrap();
        assert_eq!(body, b.sim.body_id(TARGET).unwrap());
        let ratio = mb.body_mass()[body] / ma.body_mass()[body];
        assert!((ratio - mass).abs() < 1e-9, "{id}: body_mass ratio {ratio}");
        let sub = mb.body_subtreemass()[0] - ma.body_subtreemass()[0];
        let added = (mass - 1.0) * ma.body_mass()[body];
        assert!(
            (sub - added).abs() < 1e-9,
            "{id}: world subtree mass +{sub}, not +{added}"
        );
        let mut checked = 0;
        for g in 0..ma.ffi().ngeom as usize {
            let r = mb.geom_friction()[g][0] / ma.geom_friction()[g][0];
            if ma.geom_bodyid()[g] as usize == body && ma.geom_contype()[g] != 0 {
                assert!((r - friction).abs() < 1e-9, "{id}: geom {g} friction x{r}");
                checked += 1;
            } else {
                assert_eq!(r, 1.0, "{id}: geom {g} of another body changed");
            }
        }
        assert!(checked > 10);
        assert_eq!(reference.rgb, fb.rgb, "{id}: the frame changed");
        assert_eq!(
            reference.segmentation, fb.segmentation,
            "{id}: the segmentation changed"
        );
    }
}

#[test]
fn object_scenes_are_bit_identical_for_the_same_id_task_init_and_seed() {
    let (set, reg) = (shipped(), tasks());
    let lib = AssetLibrary::bundled();
    for id in [
        "object_colour_l5",
        "object_size_l3",
        "object_swap_l1",
        "object_mass_l3",
        "object_friction_l3",
        "distractor_count_l3",
    ] {
        let t = &reg.tasks[1];
        let build = || {
            let r = resolve_id(&set, id, t, &reg, &assets(), 4).unwrap();
            prepare(&r, t, 4, &lib, &options())
                .unwrap()
                .build(&lib, t, 4)
                .unwrap()
        };
        let (sa, sb) = (build(), build());
        assert_eq!(sa.xml, sb.xml, "{id}: composed XML differs");
        let (xa, xb) = (sa.sim.state(), sb.sim.state());
        assert_eq!(xa.len(), xb.len());
        assert!(
            xa.iter().zip(&xb).all(|(x, y)| x.to_bits() == y.to_bits()),
            "{id}: settled state differs"
        );
    }
}
