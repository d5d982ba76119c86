//! The harvest bench hovering on the mock autopilot, in real time: a test binary of its own,
//! so that no CPU-heavy test runs beside it on the two cores (the servo emulator, the link
//! and the runner keep real-time deadlines).

use avoharvest_sitl::bench;

mod support;
use support::bench::{assert_safe, setup};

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
        // Set up deep in the task-feasible set from the hold point and planned from there, a
        // fruit is chosen however a gust had pushed the vehicle when the frame was taken.
        assert!(t.target_arm_mm.is_some(), "{t:#?}");
        // The companion's estimate of the pose at each frame is the mock's truth to within
        // a few millimetres and a fraction of a degree (telemetry at 20-50 Hz, interpolated).
        assert!(
            t.capture_pose_error[0] < 20.0 && t.capture_pose_error[1] < 1.0,
            "{t:#?}"
        );
    }
}
