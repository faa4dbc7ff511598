//! The object families' files: bad values fail at parse time with file:line:col and the field,
//! bad names and assets at resolve time; shipped files resolve for every task; invisible
//! families stay out of the contrast sets.

use super::*;

fn field_col(e: &PerturbError) -> (&str, usize, usize) {
    match e {
        PerturbError::Field {
            field, line, col, ..
        } => (field, *line, *col),
        other => panic!("not a field error: {other}"),
    }
}

#[test]
fn bad_object_values_fail_at_parse_time_with_position_and_field() {
    let cases = [
        (
            "id = \"x\"\nfamily = \"object_size\"\n[object_size]\nlevel = 1\nscale = 0\n",
            ("object_size.scale", 5, 9),
            "scale 0 is outside [0.8, 1.25]",
        ),
        (
            "id = \"x\"\nfamily = \"object_size\"\n[object_size]\nlevel = 1\nscale = 10.0\n",
            ("object_size.scale", 5, 9),
            "scale 10 is outside [0.8, 1.25]",
        ),
        (
            "id = \"x\"\nfamily = \"object_mass\"\n[object_mass]\nlevel = 2\nscale = -1.5\n",
            ("object_mass.scale", 5, 9),
            "mass scale -1.5 is outside [0.5, 3]",
        ),
        (
            "id = \"x\"\nfamily = \"object_friction\"\n[object_friction]\nlevel = 2\nscale = 2.0\n",
            ("object_friction.scale", 5, 9),
            "friction scale 2 is outside [0.3, 1.5]",
        ),
        (
            "id = \"x\"\nfamily = \"object_colour\"\n[object_colour]\nlevel = 3\nrgb = [0.2, 1.4, 0.0]\n",
            ("object_colour.rgb", 5, 7),
            "RGB component 1.4 is outside [0, 1]",
        ),
        (
            "id = \"x\"\nfamily = \"object_colour\"\n[object_colour]\nlevel = 3\n[object_colour.checker]\nrgb_a = [0, 0, 0]\nrgb_b = [1, 1, 1]\ncells = 0\n",
            ("object_colour.checker.cells", 8, 9),
            "cells 0 is outside 1..=64",
        ),
        (
            "id = \"x\"\nfamily = \"object_swap\"\n[object_swap]\nlevel = 9\n",
            ("object_swap.level", 4, 9),
            "level 9 is outside 1..=5",
        ),
        (
            "id = \"x\"\nfamily = \"object_mass\"\n[object_mass]\nlevel = 2\nweight = 3\n",
            ("object_mass.weight", 5, 1),
            "unknown field `weight`",
        ),
    ];
    for (src, (field, line, col), msg) in cases {
        let e = parse(src).unwrap_err();
        assert_eq!(field_col(&e), (field, line, col), "{e}");
        let text = e.to_string();
        assert!(
            text.starts_with(&format!("x.toml:{line}:{col}: field `{field}`")),
            "{text}"
        );
        assert!(text.contains(msg), "{text}");
    }
    let two_looks = "id = \"x\"\nfamily = \"object_colour\"\n[object_colour]\nlevel = 3\nrgb = [0, 0, 0]\n[object_colour.stripe]\nrgb_a = [0, 0, 0]\nrgb_b = [1, 1, 1]\ncells = 2\n";
    let e = parse(two_looks).unwrap_err();
    assert!(e.to_string().contains("at most one of"), "{e}");
}

#[test]
fn bad_object_names_and_assets_fail_at_resolve_time() {
    let set = shipped();
    let tasks = tasks();
    let t = &tasks.tasks[0];
    let c = ctx(&tasks, &set, 0);
    let cases = [
        (
            "id = \"x\"\nfamily = \"object_colour\"\n[object_colour]\nlevel = 1\nobject = \"teapot_1\"\n",
            ("object_colour.object", 5, 10),
            "unknown object `teapot_1`",
        ),
        (
            "id = \"x\"\nfamily = \"object_size\"\n[object_size]\nlevel = 1\nobject = \"wooden_cabinet_1\"\n",
            ("object_size.object", 5, 10),
            "unknown object `wooden_cabinet_1`",
        ),
        (
            "id = \"x\"\nfamily = \"object_swap\"\n[object_swap]\nlevel = 1\nwith = [\"mug\", \"teapot\"]\n",
            ("object_swap.with[1]", 5, 16),
            "asset `objects/teapot.xml` does not exist",
        ),
        (
            "id = \"x\"\nfamily = \"object_swap\"\n[object_swap]\nlevel = 1\nwith = [\"akita_black_bowl\"]\n",
            ("object_swap.with", 5, 9),
            "it is the object's own kind",
        ),
        (
            "id = \"x\"\nfamily = \"object_mass\"\n[object_mass]\nlevel = 1\nobject = \"table\"\n",
            ("object_mass.object", 5, 10),
            "the table is fixed to the world",
        ),
    ];
    for (src, (field, line, col), msg) in cases {
        let e = resolve(&parse(src).unwrap(), t, &c).unwrap_err();
        assert_eq!(field_col(&e), (field, line, col), "{e}");
        assert!(e.to_string().contains(msg), "{e}");
    }
    // The table's friction is fine, and `plate` names the goal's plate.
    let table = "id = \"x\"\nfamily = \"object_friction\"\n[object_friction]\nlevel = 1\nobject = \"table\"\n";
    let r = resolve(&parse(table).unwrap(), t, &c).unwrap();
    assert!(matches!(&r.plan, Plan::ObjectPhysics(p) if p.object == "table"));
    let plate =
        "id = \"x\"\nfamily = \"object_mass\"\n[object_mass]\nlevel = 1\nobject = \"plate\"\n";
    let r = resolve(&parse(plate).unwrap(), t, &c).unwrap();
    assert!(matches!(&r.plan, Plan::ObjectPhysics(p) if p.object == "plate_1"));
}

#[test]
fn shipped_object_levels_resolve_to_their_documented_parameters() {
    let set = shipped();
    let tasks = tasks();
    for task in &tasks.tasks {
        let c = ctx(&tasks, &set, 3);
        let target = resolve::target_object(&task.problem).unwrap();
        for l in 1..=5u8 {
            let plan = |id: String| resolve(set.get(&id).unwrap(), task, &c).unwrap().plan;
            match plan(format!("object_size_l{l}")) {
                Plan::ObjectScale { object, scale } => {
                    assert_eq!(object, target);
                    let (g, s) = (spec::size_scale(l, true), spec::size_scale(l, false));
                    assert!(scale == g || scale == s, "{scale}");
                }
                other => panic!("{other:?}"),
            }
            match plan(format!("object_mass_l{l}")) {
                Plan::ObjectPhysics(p) => {
                    assert_eq!(p.mass_scale, Some(spec::mass_scale(l)));
                    assert_eq!(p.friction_scale, None);
                }
                other => panic!("{other:?}"),
            }
            match plan(format!("object_friction_l{l}")) {
                Plan::ObjectPhysics(p) => {
                    assert_eq!(p.friction_scale, Some(spec::friction_scale(l)))
                }
                other => panic!("{other:?}"),
            }
            match plan(format!("object_swap_l{l}")) {
                Plan::ObjectSwap { object, kind, .. } => {
                    assert_eq!(object, target);
                    assert!(spec::swap_kinds(l).contains(&kind.as_str()), "{kind}");
                    assert!(resolve::kind_excluded(&kind, task).is_none());
                }
                other => panic!("{other:?}"),
            }
            assert!(matches!(
                plan(format!("object_colour_l{l}")),
                Plan::ObjectLook(ref p) if p.object == target
            ));
        }
    }
}

#[test]
fn invisible_families_stay_out_of_the_contrast_sets() {
    let set = shipped();
    for pool in [
        "combined_vision_language",
        "combined_vision",
        "combined_language",
        "distractors",
        "variations_figure",
    ] {
        for p in set.expand(pool).unwrap() {
            assert!(!p.family().is_invisible(), "{pool} holds {}", p.id());
        }
    }
    let suite: Vec<&str> = set
        .expand("colosseum_suite")
        .unwrap()
        .iter()
        .map(|p| p.id())
        .collect();
    assert_eq!(suite.len(), 18);
    for fam in ["colour", "size", "swap", "mass", "friction"] {
        for l in [1, 3, 5] {
            assert!(suite.contains(&format!("object_{fam}_l{l}").as_str()));
        }
    }
    let eval: Vec<&str> = set
        .expand("eval_suite")
        .unwrap()
        .iter()
        .map(|p| p.id())
        .collect();
    for id in [
        "object_colour_l3",
        "object_mass_l3",
        "object_friction_l3",
        "object_swap_l3",
    ] {
        assert!(eval.contains(&id), "{id}");
    }
}
