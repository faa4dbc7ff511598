use super::*;
use crate::dataset::synth::SynthSpec;
use crate::dataset::{Dataset, Split};
use crate::eval::threshold_auc;

/// Demo data with a clearly visible failure signal (3 noise sd at the last step).
fn visible(seed: u64) -> Dataset {
    let mut spec = SynthSpec::demo(seed);
    spec.signal = 3.0;
    spec.generate().unwrap()
}

fn sets(ds: &Dataset) -> (PaddedSet, Vec<usize>, PaddedSet) {
    let train: Vec<&RolloutData> = ds
        .rollouts()
        .iter()
        .filter(|r| r.split == Split::SrcTrain)
        .collect();
    let eval: Vec<&RolloutData> = ds
        .rollouts()
        .iter()
        .filter(|r| r.split == Split::Eval && r.condition == "source")
        .collect();
    let train = PaddedSet::from_rollouts(&train, Pooling::Mean).unwrap();
    let rows = (0..train.n).collect();
    (
        train,
        rows,
        PaddedSet::from_rollouts(&eval, Pooling::Mean).unwrap(),
    )
}

fn eval_auc(probe: &Probe, eval: &PaddedSet) -> f64 {
    let rows: Vec<usize> = (0..eval.n).collect();
    let curves = probe.score(eval, &rows).unwrap();
    let max: Vec<f64> = curves
        .iter()
        .map(|c| c.iter().fold(f32::MIN, |a, &b| a.max(b)) as f64)
        .collect();
    threshold_auc(&max, &eval.failure)
}

fn small_cfg(kind: ProbeKind) -> ProbeConfig {
    ProbeConfig {
        kind,
        hidden_units: 32,
        max_epochs: 60,
        patience: 8,
        batch_rollouts: 16,
        ..ProbeConfig::default()
    }
}

#[test]
fn mlp_learns_visible_failure() {
    let ds = visible(11);
    let (train, rows, eval) = sets(&ds);
    let (probe, report) = train_probe(&train, &rows, &small_cfg(ProbeKind::Mlp), 1);
    let auc = eval_auc(&probe, &eval);
    assert!(auc >= 0.9, "AUC {auc}, {report:?}");
    assert!(report.epochs < 60 || report.best_epoch > 0);
}

#[test]
fn lstm_learns_visible_failure() {
    let ds = visible(12);
    let (train, rows, eval) = sets(&ds);
    let cfg = ProbeConfig {
        max_epochs: 30,
        ..small_cfg(ProbeKind::Lstm)
    };
    let (probe, report) = train_probe(&train, &rows, &cfg, 2);
    let auc = eval_auc(&probe, &eval);
    assert!(auc >= 0.9, "AUC {auc}, {report:?}");
}

#[test]
fn shuffled_labels_give_chance() {
    let ds = visible(13);
    let (mut train, rows, eval) = sets(&ds);
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    train.failure.shuffle(&mut rng);
    let mut aucs = Vec::new();
    for seed in 0..3 {
        let (probe, _) = train_probe(&train, &rows, &small_cfg(ProbeKind::Mlp), seed);
        aucs.push(eval_auc(&probe, &eval));
    }
    let mean = aucs.iter().sum::<f64>() / aucs.len() as f64;
    // 3 seeds × 90 rollouts: the null sd of one AUC is ≈ 0.065, of the mean ≈ 0.04.
    assert!((mean - 0.5).abs() < 0.12, "AUCs {aucs:?}");
}

#[test]
fn same_seed_same_probe() {
    let ds = SynthSpec::demo(14).generate().unwrap();
    let (train, rows, eval) = sets(&ds);
    let cfg = ProbeConfig {
        max_epochs: 3,
        min_epochs: 1,
        ..small_cfg(ProbeKind::Mlp)
    };
    let (a, _) = train_probe(&train, &rows, &cfg, 7);
    let (b, _) = train_probe(&train, &rows, &cfg, 7);
    let rows_e: Vec<usize> = (0..eval.n).collect();
    assert_eq!(
        a.score(&eval, &rows_e).unwrap(),
        b.score(&eval, &rows_e).unwrap()
    );
}

#[test]
fn config_validation_names_field() {
    let cfg = ProbeConfig {
        val_fraction: 1.5,
        ..ProbeConfig::default()
    };
    let e = cfg.validate().unwrap_err().to_string();
    assert!(e.contains("val_fraction"), "{e}");
}

fn train_probe(
    set: &PaddedSet,
    rows: &[usize],
    cfg: &ProbeConfig,
    seed: u64,
) -> (Probe, TrainReport) {
    train(set, rows, cfg, seed, |_| {}).unwrap()
}

#[test]
fn folded_normalisation_scores_like_normalised_inputs() {
    let ds = visible(15);
    let (train, rows, eval) = sets(&ds);
    // Shift and scale the features so that normalisation matters.
    let shifted = |s: &PaddedSet| PaddedSet {
        x: ((&s.x * 3.0).unwrap() + 5.0).unwrap(),
        ..s.clone()
    };
    let (train, eval) = (shifted(&train), shifted(&eval));
    for kind in [ProbeKind::Mlp, ProbeKind::Lstm] {
        let cfg = ProbeConfig {
            max_epochs: 2,
            min_epochs: 1,
            ..small_cfg(kind)
        };
        let (probe, _) = train_probe(&train, &rows, &cfg, 3);
        let n = probe.norm.clone().unwrap();
        let normed = PaddedSet {
            x: n.apply(&eval.x).unwrap(),
            ..eval.clone()
        };
        let raw = Probe {
            model: probe.model.clone(),
            norm: None,
        };
        let r: Vec<usize> = (0..eval.n).collect();
        let (a, b) = (
            probe.score(&eval, &r).unwrap(),
            raw.score(&normed, &r).unwrap(),
        );
        for (ca, cb) in a.iter().zip(&b) {
            for (x, y) in ca.iter().zip(cb) {
                assert!(
                    (x - y).abs() <= 1e-3 * (1.0 + y.abs()),
                    "{kind:?}: {x} vs {y}"
                );
            }
        }
    }
}
