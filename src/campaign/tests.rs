//! Unit tests of campaign planning.

use super::*;

fn expand(id: &str) -> Result<Vec<String>, CampaignError> {
    Ok(match id {
        "pool" => vec!["a".to_string(), "b".to_string()],
        other => vec![other.to_string()],
    })
}

#[test]
fn default_plan_covers_every_stage_and_is_sorted_by_task() {
    let mut cfg = CampaignConfig::default();
    cfg.contrast.perturbations = vec!["pool".to_string()];
    cfg.eval.perturbations = vec!["source".to_string(), "x".to_string()];
    let jobs = cfg.plan(10, &expand).unwrap();
    let count = |s: Stage| jobs.iter().filter(|j| j.stage == s).count();
    assert_eq!(count(Stage::SrcTrain), 10 * 10);
    assert_eq!(count(Stage::SrcCal), 10 * 5);
    assert_eq!(count(Stage::Contrast), 10 * 2 * 3);
    assert_eq!(count(Stage::Eval), 10 * 2);
    assert!(jobs.windows(2).all(|w| w[0].task <= w[1].task));
    let stems: std::collections::BTreeSet<String> = jobs.iter().map(Job::stem).collect();
    assert_eq!(stems.len(), jobs.len(), "stems are unique");
}

#[test]
fn overlapping_source_splits_are_refused() {
    let mut cfg = CampaignConfig::default();
    cfg.source.cal_inits = "9..12".to_string();
    let err = cfg.plan(10, &expand).unwrap_err();
    assert!(err.to_string().contains("source.cal_inits"), "{err}");
}

#[test]
fn shards_partition_the_plan() {
    assert!(Shard::parse("2/2").is_err());
    assert!(Shard::parse("x").is_err());
    let shards: Vec<Shard> = (0..3)
        .map(|i| Shard::parse(&format!("{i}/3")).unwrap())
        .collect();
    for k in 0..30 {
        assert_eq!(shards.iter().filter(|s| s.owns(k)).count(), 1);
    }
}

#[test]
fn rejection_drops_near_duplicates_and_fills_budgets() {
    let line =
        |dx: f64| -> Vec<Point> { (0..30).map(|i| [i as f64 * 0.01 + dx, 0.0, 0.0]).collect() };
    let job = |init| Job {
        stage: Stage::Contrast,
        task: 0,
        init,
        perturbation: Some("a".to_string()),
    };
    let cands = vec![
        Candidate {
            job: job(0),
            success: true,
            trajectory: line(0.0),
        },
        Candidate {
            job: job(1),
            success: true,
            trajectory: line(0.001),
        },
        Candidate {
            job: job(2),
            success: true,
            trajectory: line(0.5),
        },
        Candidate {
            job: job(3),
            success: true,
            trajectory: line(1.0),
        },
        Candidate {
            job: job(4),
            success: false,
            trajectory: line(0.0),
        },
    ];
    let params = RejectionParams {
        k_success: 2,
        k_failure: 2,
        tau: 0.02,
        radius: 1,
    };
    let v = reject(&cands, params, 2).unwrap();
    assert_eq!(v[0].split, Some("cs_train"));
    assert!(matches!(v[1].decision, Decision::TooClose { .. }));
    assert_eq!(v[2].split, Some("cs_cal"));
    assert_eq!(v[3].decision, Decision::PoolFull);
    // Failures have their own pool: the same path as an accepted success is fine.
    assert_eq!(v[4].split, Some("cs_train"));
}

#[test]
fn a_search_plans_no_fixed_contrast_jobs_and_its_fields_must_match_the_strategy() {
    let mut cfg = CampaignConfig::default();
    cfg.contrast.rounds = Some(adaptive::AtLeastOne(2));
    let err = cfg.plan(10, &expand).unwrap_err();
    assert!(err.to_string().contains("contrast.rounds"), "{err}");
    cfg.contrast.strategy = adaptive::Strategy::Adaptive;
    let err = cfg.plan(10, &expand).unwrap_err();
    assert!(err.to_string().contains("contrast.perturbations"), "{err}");
    cfg.contrast.perturbations.clear();
    let jobs = cfg.plan(10, &expand).unwrap();
    assert!(jobs.iter().all(|j| j.stage != Stage::Contrast));
    let search = adaptive::SearchPlan::of(&cfg, 10).unwrap().unwrap();
    assert_eq!(
        (search.rounds, search.per_round),
        (2, adaptive::DEFAULT_PER_ROUND)
    );
    assert_eq!(search.space.families.len(), 6, "the default box");
    // A resume may not change what steers later rounds.
    let mut other = cfg.clone();
    other.contrast.tau = 0.05;
    assert!(!cfg.rollout_fields_differing(&other).is_empty());
    other.contrast.strategy = adaptive::Strategy::Random;
    assert!(
        cfg.rollout_fields_differing(&other)
            .contains(&"contrast.strategy")
    );
}
