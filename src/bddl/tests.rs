use super::*;

const TASK: &str = include_str!(
    "../../bddl/libero_spatial/pick_up_the_black_bowl_in_the_top_drawer_of_the_wooden_cabinet_and_place_it_on_the_plate.bddl"
);

fn file() -> &'static Path {
    Path::new("t.bddl")
}

fn err(src: &str) -> BddlError {
    parse(src, file()).unwrap_err()
}

#[test]
fn parses_a_task_file() {
    let p = parse(TASK, file()).unwrap();
    assert_eq!(p.name, "LIBERO_Tabletop_Manipulation");
    assert_eq!(p.domain, "robosuite");
    assert_eq!(
        p.language,
        "pick up the black bowl in the top drawer of the wooden cabinet and place it on the plate"
    );
    assert_eq!(p.regions.len(), 16);
    let cab = p.region("main_table_cabinet_region").unwrap();
    assert_eq!(cab.target, "main_table");
    assert_eq!(cab.local_name(), "cabinet_region");
    assert_eq!(cab.ranges, vec![[0.02, -0.28, 0.04, -0.26]]);
    assert_eq!(cab.yaw_rotation, Some((2.661, 2.724)));
    let top = p.region("wooden_cabinet_1_top_region").unwrap();
    assert!(top.ranges.is_empty());
    assert_eq!(p.type_of("akita_black_bowl_2"), Some("akita_black_bowl"));
    assert_eq!(p.type_of("main_table"), Some("table"));
    assert_eq!(p.obj_of_interest, vec!["akita_black_bowl_1", "plate_1"]);
    assert!(p.init.contains(&Predicate::In(
        "akita_black_bowl_1".into(),
        "wooden_cabinet_1_top_region".into()
    )));
    assert!(
        p.init
            .contains(&Predicate::Open("wooden_cabinet_1_top_region".into()))
    );
    assert_eq!(
        p.goal,
        Predicate::And(vec![Predicate::On(
            "akita_black_bowl_1".into(),
            "plate_1".into()
        )])
    );
}

#[test]
fn writer_round_trips_and_reproduces_our_layout() {
    let p = parse(TASK, file()).unwrap();
    let text = p.to_bddl();
    assert_eq!(text, TASK);
    assert_eq!(parse(&text, file()).unwrap(), p);
}

#[test]
fn writer_round_trips_every_predicate_and_rgba() {
    let mut p = parse(TASK, file()).unwrap();
    p.regions[0].rgba = Some([0.5, 0.25, 1.0, 1.0]);
    p.goal = Predicate::Or(vec![
        Predicate::Not(Box::new(Predicate::On(
            "akita_black_bowl_1".into(),
            "plate_1".into(),
        ))),
        Predicate::And(vec![
            Predicate::Close("wooden_cabinet_1_top_region".into()),
            Predicate::TurnOn("flat_stove_1".into()),
            Predicate::TurnOff("flat_stove_1".into()),
            Predicate::Up("akita_black_bowl_2".into()),
        ]),
        Predicate::Or(vec![Predicate::Up("plate_1".into())]),
    ]);
    let back = parse(&p.to_bddl(), file()).unwrap();
    assert_eq!(back, p);
}

#[test]
fn predicates_are_case_insensitive() {
    let src = TASK.replace("(And (On", "(AND (oN");
    let p = parse(&src, file()).unwrap();
    assert!(matches!(p.goal, Predicate::And(ref v) if v.len() == 1));
}

#[test]
fn empty_file_is_an_error_at_1_1() {
    let e = err("  \n ; only a comment\n");
    assert_eq!(e.kind, ErrorKind::Empty);
    assert_eq!(e.pos, Pos { line: 1, col: 1 });
    assert!(e.to_string().starts_with("t.bddl:1:1: empty file"));
}

#[test]
fn unbalanced_parens() {
    let src = TASK.replacen(
        "(On plate_1 main_table_plate_region)",
        "(On plate_1 main_table_plate_region",
        1,
    );
    let e = err(&src);
    assert!(e.to_string().contains("unbalanced parentheses"), "{e}");
    let src = format!("{TASK})");
    let e = err(&src);
    assert_eq!(e.kind, ErrorKind::UnbalancedClose);
    assert_eq!(e.pos.line, TASK.lines().count() + 1);
}

#[test]
fn unclosed_section_points_at_the_section() {
    // Drop the `)` that closes :init; the next section then opens inside it.
    let init_line = TASK.lines().position(|l| l.trim() == "(:init").unwrap() + 1;
    let mut lines: Vec<&str> = TASK.lines().collect();
    let close = init_line + lines[init_line..].iter().position(|l| *l == "  )").unwrap();
    lines.remove(close);
    let e = err(&lines.join("\n"));
    assert_eq!(
        e.pos,
        Pos {
            line: init_line,
            col: 3
        }
    );
    assert!(
        matches!(e.kind, ErrorKind::UnclosedBeforeSection { ref section, .. } if section == ":goal")
    );
}

#[test]
fn unknown_section() {
    let src = TASK.replace("(:obj_of_interest", "(:objects_of_interest");
    let e = err(&src);
    assert_eq!(
        e.kind,
        ErrorKind::UnknownSection(":objects_of_interest".into())
    );
    let line = TASK
        .lines()
        .position(|l| l.contains("(:obj_of_interest"))
        .unwrap()
        + 1;
    assert_eq!(e.pos, Pos { line, col: 4 });
}

#[test]
fn undeclared_object_in_init() {
    let src = TASK.replace(
        "(On plate_1 main_table_plate_region)",
        "(On plate_9 main_table_plate_region)",
    );
    let e = err(&src);
    assert_eq!(
        e.kind,
        ErrorKind::Undeclared {
            name: "plate_9".into(),
            context: ":init".into()
        }
    );
    let line = TASK
        .lines()
        .position(|l| l.contains("(On plate_1 main_table_plate_region)"))
        .unwrap()
        + 1;
    assert_eq!(e.pos, Pos { line, col: 9 });
    // Syntax alone accepts it: the check is the separate resolved stage.
    assert!(parse_syntax(&src, file()).is_ok());
}

#[test]
fn undeclared_region_and_target() {
    let src = TASK.replace(
        "(On plate_1 main_table_plate_region)",
        "(On plate_1 main_table_nowhere)",
    );
    assert!(
        matches!(err(&src).kind, ErrorKind::Undeclared { ref name, .. } if name == "main_table_nowhere")
    );
    // An unused region with an undeclared target is accepted (LIBERO's libero_goal files)...
    let src = TASK.replace("(:target flat_stove_1)", "(:target flat_stove_2)");
    assert!(parse(&src, file()).is_ok());
    // ...but using it is an error.
    let src = src.replace(
        "(Open wooden_cabinet_1_top_region)",
        "(Open flat_stove_2_cook_region)",
    );
    assert_eq!(
        err(&src).kind,
        ErrorKind::UndeclaredTarget {
            region: "flat_stove_2_cook_region".into(),
            target: "flat_stove_2".into()
        }
    );
}

#[test]
fn regions_must_mean_something() {
    // A region with ranges on an undeclared target.
    let src = TASK.replacen("(:target main_table)", "(:target main_tabel)", 1);
    assert_eq!(
        err(&src).kind,
        ErrorKind::UndeclaredTarget {
            region: "plate_region".into(),
            target: "main_tabel".into()
        }
    );
    // A table region without ranges.
    let src = TASK.replace(
        "(:ranges (\n          (0.05 0.19 0.07 0.21)\n        )\n      )",
        "",
    );
    let e = err(&src);
    assert!(
        matches!(e.kind, ErrorKind::RegionWithoutRanges { ref region, .. } if region == "plate_region"),
        "{e}"
    );
    let line = TASK
        .lines()
        .position(|l| l.contains("(plate_region"))
        .unwrap()
        + 1;
    assert_eq!(e.pos, Pos { line, col: 6 });
}

#[test]
fn empty_goals_and_connectives_are_refused() {
    let e = err(&TASK.replace("(And (On akita_black_bowl_1 plate_1))", ""));
    assert_eq!(e.kind, ErrorKind::EmptyGoal);
    let e = err(&TASK.replace("(And (On akita_black_bowl_1 plate_1))", "(And)"));
    assert_eq!(e.kind, ErrorKind::EmptyConnective("And".into()));
    let e = err(&TASK.replace("(On akita_black_bowl_1 plate_1)", "(Or)"));
    assert_eq!(e.kind, ErrorKind::EmptyConnective("Or".into()));
}

#[test]
fn numbers_are_finite_and_in_their_documented_range() {
    let cases = [
        (
            "(0.05 0.19 0.07 0.21)",
            "(0.05 0.19 0.07 1e308)",
            "outside [-10, 10] m",
        ),
        (
            "(0.05 0.19 0.07 0.21)",
            "(0.05 0.19 0.07 inf)",
            "`inf` is not a number",
        ),
        (
            "(0.05 0.19 0.07 0.21)",
            "(0.05 0.19 0.07 NaN)",
            "`NaN` is not a number",
        ),
        (
            "(0.05 0.19 0.07 0.21)",
            "(0.07 0.19 0.05 0.21)",
            "x_min 0.07 > x_max 0.05",
        ),
        (
            "(0.05 0.19 0.07 0.21)",
            "(0.05 0.21 0.07 0.19)",
            "y_min 0.21 > y_max 0.19",
        ),
        (
            "(2.661 2.724)",
            "(2.724 2.661)",
            "`:yaw_rotation` is inverted",
        ),
        ("(2.661 2.724)", "(2.661 1e300)", "outside [-6.28"),
    ];
    for (from, to, want) in cases {
        let e = err(&TASK.replace(from, to)).to_string();
        assert!(e.contains(want), "{e} does not contain {want}");
        assert!(e.starts_with("t.bddl:"), "{e}");
    }
    let mut p = parse(TASK, file()).unwrap();
    p.regions[0].rgba = Some([0.5, 0.25, 1.5, 1.0]);
    let e = err(&p.to_bddl()).to_string();
    assert!(e.contains("`:rgba` value 1.5 is outside [0, 1]"), "{e}");
}

#[test]
fn deep_goal_nesting_is_an_error_not_a_stack_overflow() {
    let n = 100_000;
    let deep = format!(
        "{}(On akita_black_bowl_1 plate_1){}",
        "(Not ".repeat(n),
        ")".repeat(n)
    );
    let e = err(&TASK.replace("(And (On akita_black_bowl_1 plate_1))", &deep));
    assert_eq!(e.kind, ErrorKind::TooDeep { limit: 64 });
}

#[test]
fn range_with_three_numbers() {
    let src = TASK.replace("(0.05 0.19 0.07 0.21)", "(0.05 0.19 0.07)");
    let e = err(&src);
    assert_eq!(e.kind, ErrorKind::RangeArity(3));
    let line = TASK
        .lines()
        .position(|l| l.contains("(0.05 0.19 0.07 0.21)"))
        .unwrap()
        + 1;
    assert_eq!(e.pos, Pos { line, col: 11 });
    assert_eq!(e.to_string().lines().count(), 1);
}

#[test]
fn other_shape_errors() {
    let cases = [
        (
            TASK.replace("(And (On", "(Near (On"),
            "unknown predicate `Near`",
        ),
        (
            TASK.replace(
                "(And (On akita_black_bowl_1 plate_1))",
                "(On akita_black_bowl_1)",
            ),
            "takes 2 argument(s), found 1",
        ),
        (
            TASK.replace("plate_1 - plate", "plate_1"),
            "declaration without a type",
        ),
        (
            TASK.replace("(0.05 0.19", "(0.05 abc"),
            "`abc` is not a number",
        ),
        (
            TASK.replace(
                "(:target main_table)\n      (:ranges (\n          (0.05",
                "(:targ main_table)\n      (:ranges (\n          (0.05",
            ),
            "unknown region property",
        ),
        (
            TASK.replace(
                "  (:domain robosuite)\n",
                "  (:domain robosuite)\n  (:domain robosuite)\n",
            ),
            "duplicate section",
        ),
        (TASK.replace("(:goal", "(:init"), "duplicate section"),
        (
            TASK.replace(
                "glazed_rim_porcelain_ramekin_1 - glazed",
                "plate_1 - glazed",
            ),
            "declared twice",
        ),
        (format!("{TASK}(x)"), "content after"),
    ];
    for (src, want) in cases {
        let e = err(&src).to_string();
        assert!(e.contains(want), "{e} does not contain {want}");
        assert!(e.starts_with("t.bddl:"), "{e}");
    }
}

#[test]
fn missing_goal() {
    let start = TASK.find("  (:goal").unwrap();
    let src = format!("{})\n", &TASK[..start]);
    assert_eq!(err(&src).kind, ErrorKind::MissingSection(":goal".into()));
}

#[test]
fn predicate_names_in_order() {
    let p = Predicate::And(vec![
        Predicate::On("a".into(), "b".into()),
        Predicate::Not(Box::new(Predicate::Open("c".into()))),
    ]);
    assert_eq!(p.names(), vec!["a", "b", "c"]);
    assert_eq!(p.to_string(), "(And (On a b) (Not (Open c)))");
}

/// Round-trips LIBERO's own files when `SAFECAST_LIBERO_BDDL` points to their directory.
#[test]
fn libero_files_round_trip_when_available() {
    let Ok(root) = std::env::var("SAFECAST_LIBERO_BDDL") else {
        return;
    };
    let mut stack = vec![std::path::PathBuf::from(root)];
    let mut count = 0;
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "bddl") {
                let src = std::fs::read_to_string(&path).unwrap();
                let p = parse(&src, &path).unwrap();
                assert_eq!(parse(&p.to_bddl(), &path).unwrap(), p, "{}", path.display());
                count += 1;
            }
        }
    }
    assert!(count > 0);
}

/// Every prefix and every one-character deletion of a valid file parses or fails cleanly, and a
/// failure always reads `file:line:col: message` on one line with a position inside the text.
#[test]
fn truncations_and_deletions_never_panic() {
    let boundaries: Vec<usize> = TASK.char_indices().map(|(i, _)| i).collect();
    let lines = TASK.lines().count() + 1;
    let check = |src: &str| {
        if let Err(e) = parse(src, file()) {
            let s = e.to_string();
            assert_eq!(s.lines().count(), 1, "{s}");
            assert!(
                e.pos.line >= 1 && e.pos.line <= lines && e.pos.col >= 1,
                "{s}"
            );
        }
    };
    for &i in &boundaries {
        check(&TASK[..i]);
        let mut s = TASK.to_string();
        s.remove(i);
        check(&s);
    }
}
