//! What the bench tests share: the default configuration, the built-in detector, and the
//! checks every trial must pass.

use avoharvest::perception::decode::DecodeSettings;
use avoharvest::perception::detector::Detector;
use avoharvest::perception::pipeline::Pipeline;
use avoharvest::Validated;
use avoharvest_sitl::bench::{BenchConfig, BenchReport};

/// The default configuration, its pipeline with the built-in detector, and a bench of
/// `trials` on `seed`.
pub fn setup(seed: u64, trials: usize) -> (Validated, Pipeline, BenchConfig) {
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
        frames: None,
    };
    (v, pipeline, cfg)
}

/// What every trial must show, whatever the physics decided: nothing unsafe, and a sequence
/// that ran ended with both arms stowed.
pub fn assert_safe(r: &BenchReport) {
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
