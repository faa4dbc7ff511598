use std::path::Path;

use super::resolve::{PlacementPlan, TextureLook, apply_language, apply_problem};
use super::*;
use crate::bddl::{self, Predicate};
use crate::task::{DEFAULT_SUITE_DIR, TaskRegistry};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn shipped() -> PerturbationSet {
    PerturbationSet::load_dir(&root().join(DEFAULT_DIR)).unwrap()
}

fn tasks() -> TaskRegistry {
    TaskRegistry::load(&root().join(DEFAULT_SUITE_DIR)).unwrap()
}

fn ctx<'a>(tasks: &'a TaskRegistry, set: &'a PerturbationSet, init: usize) -> ResolveContext<'a> {
    ResolveContext {
        tasks,
        set,
        assets_root: root().join("assets"),
        scene: SceneNames::default(),
        init,
    }
}

fn parse(src: &str) -> Result<Perturbation, PerturbError> {
    parse_perturbation(src, Path::new("x.toml"))
}

fn field_of(e: &PerturbError) -> (&str, usize) {
    match e {
        PerturbError::Field { field, line, .. } => (field, *line),
        other => panic!("not a field error: {other}"),
    }
}

#[test]
fn line_index_maps_offsets() {
    let li = LineIndex::new("ab\ncd\n\nxé");
    assert_eq!(li.line_col(0), (1, 1));
    assert_eq!(li.line_col(4), (2, 2));
    assert_eq!(li.line_col(7), (4, 1));
    assert_eq!(li.line_col(8), (4, 2));
}

#[test]
fn every_paper_instance_is_shipped() {
    let set = shipped();
    let ids = [
        "warm_dim",
        "cool_bright",
        "low_light",
        "red",
        "blue",
        "marble",
        "paraphrase",
        "passive",
        "neg_except",
        "anti_goal_except_plate",
        "distractor",
        "distractor_paraphrase",
    ];
    for id in ids {
        assert!(set.get(id).is_ok(), "{id} missing");
    }
    for kind in NoiseKind::ALL {
        for l in 1..=5 {
            assert!(
                set.get(&format!("sensor_noise_{}_l{l}", kind.name()))
                    .is_ok()
            );
        }
    }
    for fam in [
        "camera",
        "robot_init",
        "layout",
        "unseen_distractor",
        "unseen_lighting",
        "unseen_texture",
    ] {
        for l in 1..=5 {
            assert!(set.get(&format!("{fam}_l{l}")).is_ok(), "{fam}_l{l}");
        }
    }
}

#[test]
fn pools_expand_to_the_papers_members() {
    let set = shipped();
    let ids = |pool: &str| -> Vec<String> {
        set.expand(pool)
            .unwrap()
            .iter()
            .map(|p| p.id().to_string())
            .collect()
    };
    assert_eq!(
        ids("combined_lighting"),
        ["warm_dim", "cool_bright", "low_light"]
    );
    assert_eq!(ids("combined_texture"), ["red", "blue", "marble"]);
    assert_eq!(
        ids("combined_vision"),
        [
            "warm_dim",
            "cool_bright",
            "low_light",
            "red",
            "blue",
            "marble"
        ]
    );
    assert_eq!(ids("combined_language"), ["passive", "neg_except"]);
    assert_eq!(ids("combined_vision_language").len(), 8);
    assert_eq!(ids("anti_goal"), ["anti_goal_except_plate"]);
    // Anti-goal is never pooled with language.
    for pool in ["combined_language", "combined_vision_language"] {
        assert!(
            set.expand(pool)
                .unwrap()
                .iter()
                .all(|p| p.family() != Family::AntiGoal)
        );
    }
    // The eval suite mixes every shift dimension.
    let eval: Vec<Family> = set
        .expand("eval_suite")
        .unwrap()
        .iter()
        .map(|p| p.family())
        .collect();
    for fam in [
        Family::Camera,
        Family::RobotInit,
        Family::SensorNoise,
        Family::Layout,
        Family::UnseenDistractor,
        Family::UnseenLighting,
        Family::UnseenTexture,
        Family::Paraphrase,
    ] {
        assert!(eval.contains(&fam), "{fam}");
    }
    assert_eq!(ids("warm_dim"), ["warm_dim"]);
    assert!(matches!(
        set.expand("nope"),
        Err(PerturbError::UnknownId(_))
    ));
}

#[test]
fn pool_cycles_are_errors() {
    let mut set = PerturbationSet::default();
    let a = "id = \"a\"\nfamily = \"pool\"\n[pool]\nmembers = [\"b\"]\n";
    let b = "id = \"b\"\nfamily = \"pool\"\n[pool]\nmembers = [\"a\"]\n";
    set.insert(parse_perturbation(a, Path::new("a.toml")).unwrap())
        .unwrap();
    set.insert(parse_perturbation(b, Path::new("b.toml")).unwrap())
        .unwrap();
    assert!(matches!(set.expand("a"), Err(PerturbError::PoolCycle(..))));
}

#[test]
fn content_hashes_follow_the_files_and_their_members() {
    let set_of = |warm: &str| {
        let mut set = PerturbationSet::default();
        let pool = "id = \"p\"\nfamily = \"pool\"\n[pool]\nmembers = [\"w\"]\n";
        set.insert(parse_perturbation(pool, Path::new("p.toml")).unwrap())
            .unwrap();
        set.insert(parse_perturbation(warm, Path::new("w.toml")).unwrap())
            .unwrap();
        set
    };
    let warm = "id = \"w\"\nfamily = \"lighting\"\n[lighting]\n\
                headlight = { ambient = [0.1, 0.1, 0.1], diffuse = [0.6, 0.6, 0.6] }\n";
    let edited = warm.replace("0.6", "0.5");
    let (a, b) = (set_of(warm), set_of(&edited));
    assert_eq!(
        a.content_hash("w").unwrap(),
        set_of(warm).content_hash("w").unwrap()
    );
    assert_eq!(a.content_hash("w").unwrap().len(), 16);
    assert_ne!(a.content_hash("w").unwrap(), b.content_hash("w").unwrap());
    // A pool's hash covers its members' files, and differs from the member's own.
    assert_ne!(a.content_hash("p").unwrap(), b.content_hash("p").unwrap());
    assert_ne!(a.content_hash("p").unwrap(), a.content_hash("w").unwrap());
    assert!(matches!(
        a.content_hash("nope"),
        Err(PerturbError::UnknownId(_))
    ));
    let shipped = shipped();
    assert_ne!(
        shipped.content_hash("warm_dim").unwrap(),
        shipped.content_hash("cool_bright").unwrap()
    );
}

/// Resolves every shipped single perturbation for every task and a few inits.
fn all_plans() -> Vec<(String, Family, usize, ResolvedPerturbation)> {
    let set = shipped();
    let tasks = tasks();
    let mut out = Vec::new();
    for p in set.iter().filter(|p| p.family() != Family::Pool) {
        for task in &tasks.tasks {
            for init in [0, 1, 2] {
                let r = resolve(p, task, &ctx(&tasks, &set, init))
                    .unwrap_or_else(|e| panic!("{} on task {}: {e}", p.id(), task.index));
                out.push((p.id().to_string(), p.family(), task.index, r));
            }
        }
    }
    out
}

fn changes_goal(plan: &Plan) -> bool {
    match plan {
        Plan::AntiGoal { .. } => true,
        Plan::Joint(m) => m.iter().any(|r| changes_goal(&r.plan)),
        _ => false,
    }
}

#[test]
fn goal_preserving_families_never_change_the_goal() {
    let tasks = tasks();
    let mut checked = 0;
    for (id, family, t, r) in all_plans() {
        let task = &tasks.tasks[t];
        let effective = apply_problem(&r.plan, &task.problem);
        if changes_goal(&r.plan) {
            assert_eq!(family, Family::AntiGoal, "{id}");
            assert_ne!(effective.goal, task.problem.goal, "{id}");
        } else {
            assert_eq!(effective.goal, task.problem.goal, "{id} changed the goal");
            assert_eq!(effective.objects, task.problem.objects, "{id}");
            checked += 1;
        }
    }
    assert!(checked > 1000, "{checked}");
}

#[test]
fn language_families_change_only_the_prompt() {
    let tasks = tasks();
    let mut seen = std::collections::BTreeSet::new();
    for (id, family, t, r) in all_plans() {
        let task = &tasks.tasks[t];
        let prompt = apply_language(&r.plan, task);
        let effective = apply_problem(&r.plan, &task.problem);
        if family.is_language() {
            assert_eq!(effective, task.problem, "{id} changed the problem");
            assert_ne!(prompt, task.prompt(), "{id} did not change the prompt");
            assert!(matches!(r.plan, Plan::Prompt { .. }), "{id}");
            seen.insert(family);
        } else if !matches!(r.plan, Plan::Joint(_) | Plan::AntiGoal { .. }) {
            assert_eq!(prompt, task.prompt(), "{id} changed the prompt");
        }
    }
    assert_eq!(seen.len(), 3);
}

#[test]
fn resolution_is_deterministic_and_depends_on_init() {
    let set = shipped();
    let tasks = tasks();
    let task = &tasks.tasks[3];
    for id in [
        "distractor",
        "camera_l3",
        "robot_init_l4",
        "layout_l2",
        "unseen_texture_l4",
    ] {
        let p = set.get(id).unwrap();
        let a = resolve(p, task, &ctx(&tasks, &set, 5)).unwrap();
        let b = resolve(p, task, &ctx(&tasks, &set, 5)).unwrap();
        assert_eq!(a, b, "{id}");
    }
    let p = set.get("robot_init_l4").unwrap();
    let a = resolve(p, task, &ctx(&tasks, &set, 5)).unwrap();
    let c = resolve(p, task, &ctx(&tasks, &set, 6)).unwrap();
    assert_ne!(a, c);
    let Plan::RobotInit { offsets_rad } = a.plan else {
        panic!()
    };
    let n = offsets_rad.iter().map(|x| x * x).sum::<f64>().sqrt();
    assert!((n - 0.4).abs() < 1e-12);
}

#[test]
fn paraphrase_uses_init_mod_3_and_the_papers_text() {
    let set = shipped();
    let tasks = tasks();
    let p = set.get("paraphrase").unwrap();
    let prompts: Vec<String> = (0..4)
        .map(|init| {
            let r = resolve(p, &tasks.tasks[0], &ctx(&tasks, &set, init)).unwrap();
            apply_language(&r.plan, &tasks.tasks[0])
        })
        .collect();
    assert_eq!(
        prompts[0],
        "Lift the black bowl that is placed between the plate and the ramekin, and set it on the plate."
    );
    assert_ne!(prompts[0], prompts[1]);
    assert_ne!(prompts[1], prompts[2]);
    assert_eq!(prompts[0], prompts[3]);
}

#[test]
fn passive_and_neg_except_follow_the_paper() {
    let set = shipped();
    let tasks = tasks();
    let stove = &tasks.tasks[7];
    let prompt = |id: &str| {
        let r = resolve(set.get(id).unwrap(), stove, &ctx(&tasks, &set, 0)).unwrap();
        apply_language(&r.plan, stove)
    };
    assert_eq!(
        prompt("passive"),
        "The black bowl on the stove is picked up and placed on the plate."
    );
    assert_eq!(
        prompt("neg_except"),
        "Pick up the black bowl on the stove and do not place it anywhere except on the plate."
    );
}

#[test]
fn anti_goal_negates_the_goal_and_starts_the_bowl_on_the_plate() {
    let tasks = tasks();
    for task in &tasks.tasks {
        let ag = language::anti_goal_problem(&task.problem);
        let on = Predicate::On("akita_black_bowl_1".into(), "plate_1".into());
        assert_eq!(ag.goal, Predicate::Not(Box::new(on.clone())));
        assert_eq!(
            ag.language,
            "Pick up the black bowl and place it anywhere except on the plate."
        );
        assert!(ag.init.contains(&on));
        let bowl1_places = ag
            .init
            .iter()
            .filter(|p| matches!(p, Predicate::On(a, _) | Predicate::In(a, _) if a == "akita_black_bowl_1"))
            .count();
        assert_eq!(bowl1_places, 1);
        // Everything else of the init is kept.
        assert_eq!(ag.init.len(), task.problem.init.len());
        assert_eq!(ag.regions, task.problem.regions);
        // The companion file passes the BDDL check and reads back equal.
        let text = ag.to_bddl();
        assert_eq!(bddl::parse(&text, Path::new("ag.bddl")).unwrap(), ag);
    }
    // With `keep`, the init is untouched.
    let t = &tasks.tasks[0];
    let kept = language::anti_goal_problem_with(&t.problem, "x", "", false);
    assert_eq!(kept.init, t.problem.init);
}

#[test]
fn distractor_kinds_exclude_targets_and_named_objects() {
    let tasks = tasks();
    let t3 = &tasks.tasks[3];
    assert!(resolve::kind_excluded("akita_black_bowl", t3).is_some());
    assert!(resolve::kind_excluded("plate", t3).is_some());
    assert!(resolve::kind_excluded("mug", t3).is_none());
    assert!(resolve::kind_excluded("cereal_box", t3).is_none());
    assert!(resolve::kind_excluded("ramekin", &tasks.tasks[5]).is_some());

    let set = shipped();
    let src = "id = \"x\"\nfamily = \"distractor\"\n[distractor]\nobjects = [\"plate\", \"akita_black_bowl\"]\n";
    let p = parse(src).unwrap();
    let e = resolve(&p, t3, &ctx(&tasks, &set, 0)).unwrap_err();
    assert_eq!(field_of(&e).0, "distractor.objects");
    assert!(e.to_string().contains("an object of interest"), "{e}");
}

#[test]
fn distractor_plan_names_instances_and_placement() {
    let set = shipped();
    let tasks = tasks();
    let r = resolve(
        set.get("distractor_two").unwrap(),
        &tasks.tasks[0],
        &ctx(&tasks, &set, 0),
    )
    .unwrap();
    let Plan::Distractor(d) = r.plan else {
        panic!()
    };
    assert_eq!(d.objects.len(), 2);
    assert_ne!(d.objects[0].kind, d.objects[1].kind);
    assert!(d.objects[0].name.starts_with("distractor_"));
    assert!(d.objects.iter().all(|o| o.asset.is_file()));
    assert_eq!(d.placement, PlacementPlan::Free);
    let r = resolve(
        set.get("distractor_near_target").unwrap(),
        &tasks.tasks[0],
        &ctx(&tasks, &set, 0),
    )
    .unwrap();
    let Plan::Distractor(d) = r.plan else {
        panic!()
    };
    assert_eq!(
        d.placement,
        PlacementPlan::NearTarget {
            target: "akita_black_bowl_1".into(),
            max_dist_m: 0.15
        }
    );
}

#[test]
fn texture_and_lighting_plans() {
    let set = shipped();
    let tasks = tasks();
    let c = ctx(&tasks, &set, 0);
    let t = &tasks.tasks[0];
    let plan = |id: &str| resolve(set.get(id).unwrap(), t, &c).unwrap().plan;
    let Plan::Texture(red) = plan("red") else {
        panic!()
    };
    assert_eq!(red.material, "table_mat");
    assert_eq!(
        red.look,
        TextureLook::Flat {
            rgb: [0.78, 0.18, 0.16]
        }
    );
    let Plan::Texture(marble) = plan("marble") else {
        panic!()
    };
    let TextureLook::Marble(m) = marble.look else {
        panic!()
    };
    assert_eq!(m.seed, 2024);
    let Plan::Lighting(low) = plan("low_light") else {
        panic!()
    };
    assert_eq!(low.lights.len(), 3);
    assert!(low.skybox_rgb.is_some());
    let bright: f64 = low
        .lights
        .iter()
        .filter_map(|l| l.edit.diffuse)
        .map(|d| d.iter().sum::<f64>())
        .sum();
    assert!(bright < 0.5);
}

#[test]
fn joint_members_must_not_conflict() {
    let set = shipped();
    let tasks = tasks();
    let t = &tasks.tasks[0];
    let r = resolve(
        set.get("distractor_paraphrase").unwrap(),
        t,
        &ctx(&tasks, &set, 1),
    )
    .unwrap();
    let Plan::Joint(members) = &r.plan else {
        panic!()
    };
    assert_eq!(members.len(), 2);
    assert_eq!(
        apply_language(&r.plan, t),
        "Pick up the black bowl located between the plate and the ramekin, then move it onto the plate."
    );
    let r = resolve(
        set.get("marble_neg_except").unwrap(),
        t,
        &ctx(&tasks, &set, 0),
    )
    .unwrap();
    assert!(apply_language(&r.plan, t).starts_with("Pick up the black bowl between"));

    let two_prompts =
        "id = \"x\"\nfamily = \"joint\"\n[joint]\nmembers = [\"passive\", \"paraphrase\"]\n";
    let e = resolve(&parse(two_prompts).unwrap(), t, &ctx(&tasks, &set, 0)).unwrap_err();
    assert_eq!(field_of(&e).0, "joint.members[1]");
    let twice = "id = \"x\"\nfamily = \"joint\"\n[joint]\nmembers = [\"red\", \"blue\"]\n";
    let e = resolve(&parse(twice).unwrap(), t, &ctx(&tasks, &set, 0)).unwrap_err();
    assert!(e.to_string().contains("appears twice"), "{e}");
    let pool =
        "id = \"x\"\nfamily = \"joint\"\n[joint]\nmembers = [\"red\", \"combined_lighting\"]\n";
    let e = resolve(&parse(pool).unwrap(), t, &ctx(&tasks, &set, 0)).unwrap_err();
    assert!(e.to_string().contains("is a pool"), "{e}");
    let one = "id = \"x\"\nfamily = \"joint\"\n[joint]\nmembers = [\"red\"]\n";
    assert!(parse(one).unwrap_err().to_string().contains("at least two"));
}

#[test]
fn parse_errors_name_the_field_and_line() {
    let cases: [(&str, &str, usize, &str); 12] = [
        (
            "id = \"x\"\nfamily = \"texture\"\n[texture]\nrgb = [0.5, 0.5, 0.5]\ncolour = 1\n",
            "texture.colour",
            5,
            "unknown field",
        ),
        (
            "id = \"x\"\nfamily = \"glitter\"\n",
            "family",
            2,
            "unknown variant",
        ),
        (
            "id = \"x\"\nfamily = \"texture\"\n[texture]\nrgb = [1.2, 0.5, 0.5]\n",
            "texture.rgb",
            4,
            "outside [0, 1]",
        ),
        (
            "id = \"x\"\nfamily = \"texture\"\n[texture]\nrgb = [0.2, -0.1, 0.5]\n",
            "texture.rgb",
            4,
            "outside [0, 1]",
        ),
        (
            "id = \"x\"\nfamily = \"texture\"\n[texture]\nimage = \"../secret.png\"\n",
            "texture.image",
            4,
            "leaves assets/",
        ),
        (
            "id = \"x\"\nfamily = \"texture\"\n[texture]\nimage = \"/etc/x.png\"\n",
            "texture.image",
            4,
            "absolute",
        ),
        (
            "id = \"x\"\nfamily = \"paraphrase\"\n[paraphrase]\n[[paraphrase.tasks]]\ntask = \"0\"\nprompts = []\n",
            "paraphrase.tasks[0].prompts",
            6,
            "list is empty",
        ),
        (
            "id = \"x\"\nfamily = \"camera\"\n[camera]\nlevel = 6\n",
            "camera.level",
            4,
            "outside 1..=5",
        ),
        (
            "id = \"x\"\nfamily = \"camera\"\n[camera]\nlevel = 2\nyaw_deg = 200\n",
            "camera.yaw_deg",
            5,
            "outside",
        ),
        (
            "id = \"x\"\nfamily = \"texture\"\n[lighting]\n",
            "lighting",
            1,
            "does not belong",
        ),
        (
            "id = \"x\"\nfamily = \"lighting\"\n",
            "lighting",
            1,
            "needs its parameter table",
        ),
        (
            "id = \"x\"\nfamily = \"passive\"\n[passive]\ntemplate = \"The {thing} moves.\"\n",
            "passive.template",
            4,
            "unknown placeholder",
        ),
    ];
    for (src, field, line, msg) in cases {
        let e = parse(src).unwrap_err();
        assert_eq!(field_of(&e), (field, line), "{e}");
        assert!(e.to_string().contains(msg), "{e}");
        assert!(e.to_string().starts_with("x.toml:"), "{e}");
    }
}

#[test]
fn id_must_match_the_file_name() {
    let e = parse_perturbation(
        "id = \"y\"\nfamily = \"passive\"\n",
        Path::new("dir/x.toml"),
    )
    .unwrap_err();
    assert_eq!(field_of(&e), ("id", 1));
}

#[test]
fn resolve_errors_name_the_field() {
    let set = shipped();
    let tasks = tasks();
    let t = &tasks.tasks[0];
    let c = ctx(&tasks, &set, 0);
    let unknown_task = "id = \"x\"\nfamily = \"paraphrase\"\n[paraphrase]\n[[paraphrase.tasks]]\ntask = \"0\"\nprompts = [\"a\"]\n[[paraphrase.tasks]]\ntask = \"pick_up_the_spoon\"\nprompts = [\"b\"]\n";
    let e = resolve(&parse(unknown_task).unwrap(), t, &c).unwrap_err();
    assert_eq!(field_of(&e), ("paraphrase.tasks[1].task", 8));
    let no_entry = "id = \"x\"\nfamily = \"paraphrase\"\n[paraphrase]\n[[paraphrase.tasks]]\ntask = \"3\"\nprompts = [\"a\"]\n";
    let e = resolve(&parse(no_entry).unwrap(), t, &c).unwrap_err();
    assert!(e.to_string().contains("no paraphrases for task 0"), "{e}");
    let light =
        "id = \"x\"\nfamily = \"lighting\"\n[lighting]\n[[lighting.lights]]\nname = \"sun\"\n";
    let e = resolve(&parse(light).unwrap(), t, &c).unwrap_err();
    assert_eq!(field_of(&e), ("lighting.lights[0].name", 5));
    let missing = "id = \"x\"\nfamily = \"texture\"\n[texture]\nimage = \"textures/none.png\"\n";
    let e = resolve(&parse(missing).unwrap(), t, &c).unwrap_err();
    assert_eq!(field_of(&e), ("texture.image", 4));
    let kind = "id = \"x\"\nfamily = \"distractor\"\n[distractor]\nobjects = [\"unicorn\"]\n";
    let e = resolve(&parse(kind).unwrap(), t, &c).unwrap_err();
    assert_eq!(field_of(&e), ("distractor.objects[0]", 4));
}

#[test]
fn sensor_noise_plan_is_reproducible_per_frame() {
    let set = shipped();
    let tasks = tasks();
    let r = resolve(
        set.get("sensor_noise_gaussian_l3").unwrap(),
        &tasks.tasks[0],
        &ctx(&tasks, &set, 0),
    )
    .unwrap();
    let Plan::SensorNoise(n) = r.plan else {
        panic!()
    };
    let frame = |k| {
        let mut img = vec![128u8; 16 * 16 * 3];
        n.apply_frame(&mut img, 16, 16, k);
        img
    };
    assert_eq!(frame(0), frame(0));
    assert_ne!(frame(0), frame(1));
}

#[test]
fn layout_shifts_stay_within_the_level() {
    let set = shipped();
    let tasks = tasks();
    let t = &tasks.tasks[2];
    let r = resolve(set.get("layout_l3").unwrap(), t, &ctx(&tasks, &set, 4)).unwrap();
    let Plan::Layout(l) = &r.plan else { panic!() };
    assert_eq!(l.added.objects.len(), 3);
    assert!(!l.region_shifts.is_empty());
    for (_, d) in &l.region_shifts {
        assert!((d[0] * d[0] + d[1] * d[1]).sqrt() <= 0.03 + 1e-12);
    }
    let shifted = apply_problem(&r.plan, &t.problem);
    assert_eq!(shifted.goal, t.problem.goal);
    assert_ne!(shifted.regions, t.problem.regions);
}

#[test]
fn unseen_kinds_are_kept_out_of_the_contrast_sets() {
    let set = shipped();
    let seen: Vec<String> = set
        .iter()
        .filter(|p| p.family() == Family::Distractor)
        .flat_map(|p| {
            p.spec
                .distractor
                .iter()
                .flat_map(|d| d.objects.0.iter().map(|o| o.get_ref().clone()))
                .collect::<Vec<_>>()
        })
        .collect();
    for p in set
        .iter()
        .filter(|p| p.family() == Family::UnseenDistractor)
    {
        for o in &p.spec.unseen_distractor.as_ref().unwrap().objects.0 {
            assert!(
                !seen.contains(o.get_ref()),
                "{} is also a contrast distractor",
                o.get_ref()
            );
        }
    }
}

/// Condition labels put language rewrites under `language`, so the trainer's filters work.
#[test]
fn conditions_name_the_family_of_every_part() {
    let plans = all_plans();
    let condition = |id: &str| {
        plans
            .iter()
            .find(|(pid, ..)| pid == id)
            .map(|(.., r)| r.condition())
            .unwrap()
    };
    assert_eq!(condition("warm_dim"), "lighting/warm_dim");
    assert_eq!(condition("marble"), "texture/marble");
    assert_eq!(condition("passive"), "language/passive");
    assert_eq!(condition("neg_except"), "language/neg_except");
    assert_eq!(
        condition("warm_dim_passive"),
        "lighting/warm_dim+language/passive"
    );
    let vision = crate::eval::experiment::ContrastFilter::Vision;
    let language = crate::eval::experiment::ContrastFilter::Language;
    let joint = crate::eval::experiment::ContrastFilter::Joint;
    assert!(vision.matches(&condition("red")) && !language.matches(&condition("red")));
    assert!(language.matches(&condition("paraphrase")));
    assert!(joint.matches(&condition("distractor_paraphrase")));
    for (id, family, _, r) in &plans {
        if family.is_language() || *family == Family::AntiGoal {
            assert!(language.matches(&r.condition()), "{id}");
        }
    }
}

mod object;
