//! The harvest bench as CI runs it, held still: a few seeded trials on a simulated clock
//! (deterministic). The companion's perception, planner, sequence and servo bus run unchanged
//! against the emulated servos; the physics judges. The hovering bench, in real time, is
//! `bench_hover.rs`: a test binary of its own, so no CPU-heavy test runs beside it.

use avoharvest_sitl::bench::{self, BenchReport, TrialReport};

mod support;
use support::bench::{assert_safe, setup};

#[test]
fn held_still_the_bench_harvests_most_fruit_with_no_safety_violation() {
    let (v, pipeline, cfg) = setup(11, 6);
    let mut seen: Vec<TrialReport> = Vec::new();
    let r = bench::still(&v, &pipeline, &cfg, |t| seen.push(t.clone())).unwrap();
    // Progress came trial by trial, and the totals are those of the trials.
    assert_eq!(seen.len(), 6);
    assert_eq!(r.trials, 6);
    assert_eq!(r.per_trial.len(), 6);
    let harvested = r.per_trial.iter().filter(|t| t.harvested).count();
    assert_eq!(r.harvested, harvested);
    assert!((r.success_rate - harvested as f64 / 6.0).abs() < 1e-12);
    assert_safe(&r);
    // The paper's static experiments: 8/10 for the gripper, 10/10 for the fixer. On 80
    // trials of other seeds the bench harvests 90 % and the fixer holds 97 %: five of these
    // six at least (one may be a fruit too big for the iris side-on), the fixer every time.
    assert!(r.harvested >= 5, "{:#?}", r.per_trial);
    assert_eq!(r.fixer_success_rate, 1.0, "{:#?}", r.per_trial);
    // Held still, the pose is exact: what is left is perception's error.
    assert!(r.staging_error_mm.median < 10.0, "{:?}", r.staging_error_mm);
    for t in r.per_trial.iter().filter(|t| t.harvested) {
        // A fruit reached the deposit only after the fingers closed on it and the cycle ran.
        assert!(
            t.staging_error_mm.is_some() && t.cycle_s.is_some(),
            "{t:#?}"
        );
        assert_eq!(t.sequence.as_deref(), Some("completed"));
    }
    // Deterministic: the same seed gives the same trials.
    let again = bench::still(&v, &pipeline, &cfg, |_| {}).unwrap();
    let outcome = |r: &BenchReport| -> Vec<(bool, String)> {
        r.per_trial
            .iter()
            .map(|t| (t.harvested, t.result.clone()))
            .collect()
    };
    assert_eq!(outcome(&r), outcome(&again));
}
