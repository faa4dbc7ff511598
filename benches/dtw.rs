//! DTW speed: time per 220-point FastDTW pair (radius 1, SPEC target ≤ 0.05 ms; Python's C
//! fastdtw takes 0.46 ms here) and one active-rejection run over 1,000 candidates.
//! Run: `cargo bench --bench dtw`.

use std::hint::black_box;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use safecast::dtw::{Candidate, Dtw, OutcomePool, Point, RejectionParams, run_active_rejection};

/// A smooth random reach: a few random waypoints, linear in between, plus jitter.
fn trajectory(rng: &mut ChaCha8Rng, n: usize) -> Vec<Point> {
    let goal = [
        rng.gen_range(-0.3..0.3),
        rng.gen_range(-0.3..0.3),
        rng.gen_range(-0.2..0.1),
    ];
    (0..n)
        .map(|i| {
            let t = i as f64 / (n - 1) as f64;
            [
                goal[0] * t + rng.gen_range(-0.002..0.002),
                goal[1] * t + rng.gen_range(-0.002..0.002),
                goal[2] * (t * std::f64::consts::PI).sin() + rng.gen_range(-0.002..0.002),
            ]
        })
        .collect()
}

fn main() {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let pairs: Vec<(Vec<Point>, Vec<Point>)> = (0..200)
        .map(|_| (trajectory(&mut rng, 220), trajectory(&mut rng, 220)))
        .collect();
    let mut dtw = Dtw::new();
    // Warm-up (buffers grow once).
    for (a, b) in &pairs {
        black_box(dtw.fast(a, b, 1).ok());
    }
    for radius in [1usize, 2, 5] {
        let reps = 20;
        let t0 = Instant::now();
        for _ in 0..reps {
            for (a, b) in &pairs {
                black_box(dtw.fast(black_box(a), black_box(b), radius).ok());
            }
        }
        let per_pair_ms = t0.elapsed().as_secs_f64() * 1e3 / (reps * pairs.len()) as f64;
        println!("fastdtw 220x220 radius {radius}: {per_pair_ms:.4} ms/pair");
    }
    let t0 = Instant::now();
    for (a, b) in pairs.iter().take(50) {
        black_box(dtw.exact(a, b).ok());
    }
    println!(
        "exact dtw 220x220: {:.4} ms/pair",
        t0.elapsed().as_secs_f64() * 1e3 / 50.0
    );

    // Active rejection: 1,000 candidates over 10 tasks × 2 outcomes, budgets 50/50, τ = 0.02.
    let candidates: Vec<Candidate> = (0..1000)
        .map(|i| Candidate {
            task: format!("task{}", i % 10),
            outcome: if rng.gen_bool(0.6) {
                OutcomePool::Success
            } else {
                OutcomePool::Failure
            },
            trajectory: {
                let n = rng.gen_range(120..=220);
                trajectory(&mut rng, n)
            },
        })
        .collect();
    let params = RejectionParams {
        k_success: 50,
        k_failure: 50,
        tau: 0.02,
        radius: 1,
    };
    let t0 = Instant::now();
    let decisions = run_active_rejection(params, &candidates).unwrap_or_default();
    let secs = t0.elapsed().as_secs_f64();
    let accepted = decisions.iter().filter(|d| d.is_accepted()).count();
    println!(
        "active rejection, 1000 candidates (K 50/50, tau 0.02): {:.1} ms total, {accepted} accepted",
        secs * 1e3
    );
}
