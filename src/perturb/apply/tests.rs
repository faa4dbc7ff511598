use std::path::{Path, PathBuf};

use super::*;
use crate::perturb::{DEFAULT_DIR, PerturbationSet};
use crate::render::{Channels, Frame, RenderProfile, Renderer};
use crate::rollout::{
    self, EpisodeConfig, Label, SETTLE_STEPS, expert, expert_path, prepare, sweep,
};
use crate::sim::{PANDA_INIT_QPOS, SETTLE_ACTION};
use crate::task::{DEFAULT_SUITE_DIR, TaskRegistry};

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

const PX: u32 = 128;

fn options() -> SceneOptions {
    SceneOptions {
        quality: scene::VisualQuality {
            offscreen_px: 256,
            ..Default::default()
        },
        ..Default::default()
    }
}

fn prepared(
    set: &PerturbationSet,
    reg: &TaskRegistry,
    id: &str,
    task: usize,
    init: usize,
) -> Prepared {
    let t = &reg.tasks[task];
    let resolved = resolve_id(set, id, t, reg, &assets(), init).unwrap();
    prepare(&resolved, t, init, &AssetLibrary::bundled(), &options()).unwrap()
}

/// The settled scene's first agentview frame.
fn first_frame(
    p: &Prepared,
    reg: &TaskRegistry,
    task: usize,
    init: usize,
    seg: bool,
) -> (Scene, Frame) {
    let mut scene = p
        .build(&AssetLibrary::bundled(), &reg.tasks[task], init)
        .unwrap();
    for _ in 0..SETTLE_STEPS {
        scene.sim.step_action(&SETTLE_ACTION).unwrap();
    }
    let model = scene.sim.model_arc();
    let mut r = Renderer::new(&model, PX, RenderProfile::Exact).unwrap();
    let cam = Renderer::camera_id(&model, "agentview").unwrap();
    let channels = Channels {
        depth: false,
        segmentation: seg,
    };
    let mut frame = r.render(scene.sim.data_mut(), cam, channels).unwrap();
    p.corrupt_frame("agentview", &mut frame.rgb, PX as usize, PX as usize, 0);
    (scene, frame)
}

fn source(reg: &TaskRegistry, task: usize) -> Prepared {
    prepare(
        &[],
        &reg.tasks[task],
        0,
        &AssetLibrary::bundled(),
        &options(),
    )
    .unwrap()
}

/// Mean absolute difference per channel value, 0–255.
fn mean_abs_diff(a: &Frame, b: &Frame) -> f64 {
    let sum: u64 = a
        .rgb
        .iter()
        .zip(&b.rgb)
        .map(|(x, y)| u64::from(x.abs_diff(*y)))
        .sum();
    sum as f64 / a.rgb.len() as f64
}

#[test]
fn vision_perturbations_change_the_frame() {
    let (set, reg) = (shipped(), tasks());
    let (_, src) = first_frame(&source(&reg, 0), &reg, 0, 0, false);
    let src_mean = src.mean_brightness();
    for id in [
        "warm_dim",
        "cool_bright",
        "low_light",
        "red",
        "blue",
        "marble",
    ] {
        let p = prepared(&set, &reg, id, 0, 0);
        assert!(!p.options.model_edits.is_empty(), "{id}: no model edits");
        assert_eq!(p.problem, reg.tasks[0].problem, "{id} changed the problem");
        let (_, f) = first_frame(&p, &reg, 0, 0, false);
        let d = mean_abs_diff(&src, &f);
        assert!(d > 6.0, "{id}: frame differs by only {d:.2}");
        if id == "low_light" {
            assert!(
                f.mean_brightness() < src_mean / 3.0,
                "low_light mean {:.1} vs source {src_mean:.1}",
                f.mean_brightness()
            );
        }
    }
}

#[test]
fn red_and_blue_tint_the_table() {
    let (set, reg) = (shipped(), tasks());
    // The table's front edge, seen at the bottom centre of the agentview frame.
    let at = |f: &Frame| f.rgb_at(PX / 2, PX - 4);
    let red = at(&first_frame(&prepared(&set, &reg, "red", 0, 0), &reg, 0, 0, false).1);
    let blue = at(&first_frame(&prepared(&set, &reg, "blue", 0, 0), &reg, 0, 0, false).1);
    assert!(red[0] > red[2] + 30, "red table pixel {red:?}");
    assert!(blue[2] > blue[0] + 30, "blue table pixel {blue:?}");
}

#[test]
fn a_distractor_is_seen_by_its_segmentation_id() {
    let (set, reg) = (shipped(), tasks());
    for task in [0, 5] {
        let p = prepared(&set, &reg, "distractor_mug", task, 0);
        assert_eq!(p.distractors.len(), 1);
        let (scene, f) = first_frame(&p, &reg, task, 0, true);
        let body = scene.sim.body_id(&p.distractors[0]).unwrap();
        let model = scene.sim.model();
        let geoms: Vec<i32> = (0..model.ffi().ngeom as usize)
            .filter(|&g| scene.sim.root_body(model.geom_bodyid()[g] as usize) == body)
            .map(|g| g as i32)
            .collect();
        assert!(!geoms.is_empty());
        let seg = f.segmentation.unwrap();
        let pixels = seg.iter().filter(|id| geoms.contains(id)).count();
        assert!(
            pixels > 20,
            "task {task}: distractor covers {pixels} pixels"
        );
        // The source frame has none of it.
        assert!(
            !source(&reg, task)
                .options
                .extra_objects
                .iter()
                .any(|o| o.name == p.distractors[0])
        );
    }
}

#[test]
fn camera_and_robot_init_shifts_render_and_run() {
    let (set, reg) = (shipped(), tasks());
    let (_, src) = first_frame(&source(&reg, 0), &reg, 0, 0, false);
    let cam = prepared(&set, &reg, "camera_l3", 0, 0);
    let (_, f) = first_frame(&cam, &reg, 0, 0, false);
    assert!(mean_abs_diff(&src, &f) > 6.0);
    assert!(
        f.channel_std().iter().all(|&s| s > 10.0),
        "blank shifted frame"
    );
    let robot = prepared(&set, &reg, "robot_init_l3", 0, 0);
    let offset = robot.options.robot_init_offset_rad.unwrap();
    assert!(offset.iter().any(|&o| o != 0.0));
    let q: Vec<f64> = PANDA_INIT_QPOS
        .iter()
        .zip(offset)
        .map(|(a, b)| a + b)
        .collect();
    let mut scene = robot
        .build(&AssetLibrary::bundled(), &reg.tasks[0], 0)
        .unwrap();
    let start = scene.sim.arm_qpos();
    assert!(
        start.iter().zip(&q).all(|(a, b)| (a - b).abs() < 0.05),
        "{start:?} vs {q:?}"
    );
    let mut actor = expert::for_scene(&scene).unwrap();
    let ep = rollout::run_episode(&mut scene, &mut actor, &EpisodeConfig::default());
    assert!(ep.label() != Label::Aborted, "{:?}", ep.termination);
}

#[test]
fn sensor_noise_changes_agentview_frames() {
    let (set, reg) = (shipped(), tasks());
    let (_, src) = first_frame(&source(&reg, 0), &reg, 0, 0, false);
    let p = prepared(&set, &reg, "sensor_noise_gaussian_l3", 0, 0);
    assert!(p.noise.is_some());
    let (_, f) = first_frame(&p, &reg, 0, 0, false);
    assert!(mean_abs_diff(&src, &f) > 3.0);
}

#[test]
fn anti_goal_scene_starts_with_the_bowl_on_the_plate() {
    let (set, reg) = (shipped(), tasks());
    for task in 0..reg.len() {
        let p = prepared(&set, &reg, "anti_goal_except_plate", task, 0);
        assert_ne!(p.prompt, reg.tasks[task].prompt());
        let scene = p
            .build(&AssetLibrary::bundled(), &reg.tasks[task], 0)
            .unwrap();
        let on = crate::bddl::Predicate::On("akita_black_bowl_1".into(), "plate_1".into());
        assert!(p.problem.init.contains(&on));
        assert!(scene::goal::eval(&scene.sim, &scene.bodies, &on).unwrap());
        assert!(!scene::goal::eval(&scene.sim, &scene.bodies, &p.problem.goal).unwrap());
    }
}

#[test]
fn same_perturbation_task_init_seed_give_the_same_scene() {
    let (set, reg) = (shipped(), tasks());
    for id in [
        "distractor_two",
        "marble_neg_except",
        "layout_l3",
        "robot_init_l2",
    ] {
        let t = &reg.tasks[3];
        let r = resolve_id(&set, id, t, &reg, &assets(), 7).unwrap();
        let lib = AssetLibrary::bundled();
        let a = prepare_with(
            &r,
            t,
            7,
            &lib,
            &options(),
            &NominalCache::default(),
            expert_path,
        )
        .unwrap();
        let b = prepare_with(
            &r,
            t,
            7,
            &lib,
            &options(),
            &NominalCache::default(),
            expert_path,
        )
        .unwrap();
        let (sa, sb) = (a.build(&lib, t, 7).unwrap(), b.build(&lib, t, 7).unwrap());
        assert_eq!(sa.xml, sb.xml, "{id}: composed XML differs");
        let (xa, xb) = (sa.sim.state(), sb.sim.state());
        assert_eq!(xa.len(), xb.len());
        assert!(
            xa.iter().zip(&xb).all(|(x, y)| x.to_bits() == y.to_bits()),
            "{id}: settled state differs"
        );
    }
    // A different init moves the distractors.
    let t = &reg.tasks[3];
    let lib = AssetLibrary::bundled();
    let pos = |init: usize| {
        let r = resolve_id(&set, "distractor_mug", t, &reg, &assets(), init).unwrap();
        prepare(&r, t, init, &lib, &options())
            .unwrap()
            .options
            .extra_objects[0]
            .pos_m
    };
    assert_ne!(pos(1), pos(2));
}

#[test]
fn unplaceable_distractors_fail_loudly() {
    let (set, reg) = (shipped(), tasks());
    let t = &reg.tasks[0];
    let mut r = resolve_id(&set, "distractor_mug", t, &reg, &assets(), 0).unwrap();
    let Plan::Distractor(d) = &mut r[0].plan else {
        panic!("not a distractor plan");
    };
    // A box on the robot's side of the table, entirely under the gripper's start.
    d.placement = PlacementPlan::Region {
        box_m: [-0.5, -0.6, -0.45, -0.55],
    };
    let e = prepare(&r, t, 0, &AssetLibrary::bundled(), &options()).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("distractor_mug") && msg.contains(&t.name),
        "{msg}"
    );
}

#[test]
fn distractors_leave_the_nominal_path_clear() {
    // 10 tasks × 50 inits: no settled distractor touches the nominal path or another object.
    let (set, reg) = (shipped(), tasks());
    let cases: Vec<(usize, usize)> = (0..reg.len())
        .flat_map(|t| (0..crate::scene::INITS_PER_TASK).map(move |i| (t, i)))
        .collect();
    let out = sweep::run(
        &set,
        &reg,
        &assets(),
        "distractor",
        &cases,
        false,
        2,
        &|| {},
    )
    .unwrap();
    assert_eq!(out.len(), 500);
    assert!(out.iter().all(|c| c.distractors == 1));
    let bad: Vec<_> = out.iter().filter(|c| !c.violations.is_empty()).collect();
    assert!(
        bad.is_empty(),
        "{} cases with violations: {:#?}",
        bad.len(),
        &bad[..bad.len().min(5)]
    );
}

#[test]
fn the_expert_still_succeeds_with_a_distractor() {
    // A subset in CI (10 tasks × 5 inits); `safecast perturb sweep` measures all 500.
    let (set, reg) = (shipped(), tasks());
    let cases: Vec<(usize, usize)> = (0..reg.len())
        .flat_map(|t| (0..5).map(move |i| (t, i)))
        .collect();
    let out = sweep::run(&set, &reg, &assets(), "distractor", &cases, true, 2, &|| {}).unwrap();
    let ok = out.iter().filter(|c| c.success).count();
    assert!(
        ok * 10 >= out.len() * 9,
        "expert success {ok}/{} with one distractor",
        out.len()
    );
}

#[test]
fn every_shipped_perturbation_applies_and_renders() {
    let (set, reg) = (shipped(), tasks());
    let lib = AssetLibrary::bundled();
    for p in set
        .iter()
        .filter(|p| p.family() != crate::perturb::Family::Pool)
    {
        let (task, init) = (2, 1);
        let t = &reg.tasks[task];
        let r = resolve_id(&set, p.id(), t, &reg, &assets(), init).unwrap();
        let prepared =
            prepare(&r, t, init, &lib, &options()).unwrap_or_else(|e| panic!("{}: {e}", p.id()));
        let mut scene = prepared.build(&lib, t, init).unwrap();
        let model = scene.sim.model_arc();
        let mut r = Renderer::new(&model, 64, RenderProfile::Fast).unwrap();
        let cam = Renderer::camera_id(&model, "agentview").unwrap();
        let f = r
            .render(scene.sim.data_mut(), cam, Channels::default())
            .unwrap();
        assert!(
            f.channel_std().iter().any(|&s| s > 1.0),
            "{}: blank frame",
            p.id()
        );
    }
}
