//! The SITL mock flight end to end: companion library + mock autopilot over TCP.

use avoharvest::config::Config;
use avoharvest_sitl::flight::{fly, FlightPlan};
use nalgebra::Vector3;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mock_flight_approaches_in_bounded_steps_hovers_and_lands() {
    let dir = std::env::temp_dir().join(format!("avoharvest-flight-{}", std::process::id()));
    let tlog = dir.join("flight.tlog");
    let plan = FlightPlan {
        altitude_m: 2.0,
        tree_offset_m: Vector3::new(1.5, 0.0, 0.0),
        hover_s: 1.0,
        tlog: Some(tlog.clone()),
        gcs: None,
        seed: 3,
    };
    let r = fly(&Config::builtin().unwrap(), &plan, |m| eprintln!("{m}"))
        .await
        .unwrap();
    // AVO_STEP_MAX = 1 m: 1.5 m takes two steps, each settled within AVO_SETTLE_TOL.
    assert_eq!(r.steps.len(), 2, "{:?}", r.steps);
    for s in &r.steps {
        assert!(
            s.applied_m.norm() <= 1.0 + 1e-9 && s.residual_m.norm() <= 0.05,
            "{s:?}"
        );
    }
    assert!(r.max_hover_drift_m < 0.05, "drift {}", r.max_hover_drift_m);
    // >= 10 Hz setpoints while in control (about 8 s of it).
    assert!(r.setpoints >= 60, "{} setpoints", r.setpoints);
    assert!(std::fs::metadata(&tlog).unwrap().len() > 10_000);
    std::fs::remove_dir_all(&dir).ok();
}
