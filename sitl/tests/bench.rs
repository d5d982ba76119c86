//! The harvest bench as CI runs it: a few seeded trials with the vehicle held still (simulated
//! clock, deterministic), and two hovering on the mock autopilot in real time. The companion's
//! perception, planner, sequence and servo bus run unchanged against the emulated servos; the
//! physics judges.

use avoharvest::perception::decode::DecodeSettings;
use avoharvest::perception::detector::Detector;
use avoharvest::perception::pipeline::Pipeline;
use avoharvest::Validated;
use avoharvest_sitl::bench::{self, BenchConfig, BenchReport, TrialReport};

fn setup(seed: u64, trials: usize) -> (Validated, Pipeline, BenchConfig) {
    let v = avoharvest::load_validated(None, None).unwrap();
    let pipeline = Pipeline::new(
        Detector::builtin(DecodeSettings::default()).unwrap(),
        v.clone(),
    );
    let cfg = BenchConfig {
        seed,
        trials,
        fruits: 4,
        planner: v.config.harvest.planner(),
        sequence: v.config.harvest.sequence(),
    };
    (v, pipeline, cfg)
}

/// What every trial must show, whatever the physics decided: nothing unsafe, and a sequence
/// that ran ended with both arms stowed.
fn assert_safe(r: &BenchReport) {
    assert_eq!(r.safety_violations, 0, "{:#?}", r.per_trial);
    for t in &r.per_trial {
        assert!(t.violations.is_empty(), "{t:#?}");
        if let Some(s) = &t.sequence {
            assert!(
                s == "completed" || s.ends_with("stowed: true"),
                "trial {}: {s}",
                t.trial
            );
        }
    }
}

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

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hovering_on_the_mock_autopilot_the_bench_runs_safely_and_lands() {
    let (v, pipeline, cfg) = setup(5, 2);
    let r = bench::hovering(v, pipeline, cfg, 5, |_| {}, |_| {})
        .await
        .unwrap();
    assert!(r.hover && r.compensation);
    assert_eq!(r.trials, 2);
    assert_safe(&r);
    for t in &r.per_trial {
        // The companion's estimate of the pose at each frame is the mock's truth to within
        // a few millimetres and a fraction of a degree (telemetry at 20-50 Hz, interpolated).
        assert!(
            t.capture_pose_error[0] < 20.0 && t.capture_pose_error[1] < 1.0,
            "{t:#?}"
        );
    }
}
