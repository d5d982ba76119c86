//! Perception benchmarks on a committed frame, one per stage that `perceive`'s `timing_ms`
//! reports, each at 1 and 2 threads (`models/bench_ort.py` runs onnxruntime so):
//! `preprocess` (letterbox into the network input), `inference` (the network),
//! `postprocess` (boxes, NMS, masks), `pose` (a pose, a workspace check and a stem fit per
//! mask) and `total` (the whole pipeline, frame in to poses out).
//!
//! The frame is `tests/fixtures/ultralytics/00019` (640x480 colour and 16-bit depth, the
//! built-in D435 intrinsics), so the numbers do not move when the renderer changes;
//! `sitl/benches/perception.rs` measures the same stages on rendered frames. Quick by design
//! (10 samples, 3 s each). Run: `cargo bench --bench perception`.

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use avoharvest::perception::decode::DecodeSettings;
use avoharvest::perception::detector::Detector;
use avoharvest::perception::fruits::locate;
use avoharvest::perception::pipeline::Pipeline;
use avoharvest::perception::source::{load_frame_files, RgbdFrame};
use avoharvest::threads::ComputePool;
use criterion::{criterion_group, criterion_main, BatchSize, Criterion};

/// The fixture frame the `perceive` process tests use too.
fn fixture_frame() -> RgbdFrame {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/ultralytics");
    load_frame_files(
        &dir.join("00019.png"),
        &dir.join("00019_depth.png"),
        &dir.join("intrinsics.yaml"),
    )
    .expect("fixture frame")
}

fn bench(c: &mut Criterion) {
    let frame = fixture_frame();
    let k = frame.intrinsics;
    let size = (k.width, k.height);
    // The workspace at the configured resolution, as `perceive` builds it.
    let mut p = Pipeline::new(
        Detector::builtin(DecodeSettings::default()).expect("model"),
        avoharvest::load_validated(None, None).expect("config"),
    );
    let (w, h) = p.detector.input_size();
    let pools = [1, 2].map(|n| ComputePool::new(n).expect("compute pool"));

    let mut g = c.benchmark_group("perception");
    for pool in &pools {
        p.detector.set_pool(pool);
        let name = format!("preprocess/640x480_to_{w}x{h}_{}_threads", pool.threads());
        g.bench_function(name, |b| {
            b.iter(|| {
                p.detector
                    .preprocess(black_box(&frame.color), size)
                    .expect("input")
            })
        });
    }
    for pool in &pools {
        p.detector.set_pool(pool);
        let det = &p.detector;
        g.bench_function(format!("inference/{}_threads", pool.threads()), |b| {
            // The network consumes its input: letterboxing it again stays out of the timing.
            b.iter_batched(
                || det.preprocess(&frame.color, size).expect("input"),
                |input| det.infer(input).expect("run"),
                BatchSize::SmallInput,
            )
        });
    }
    let raw = p
        .detector
        .infer(p.detector.preprocess(&frame.color, size).expect("input"))
        .expect("run");
    let instances = p.detector.postprocess(&raw).expect("decode");
    let camera = p.camera_for(k);
    for pool in &pools {
        p.detector.set_pool(pool);
        let (det, threads) = (&p.detector, pool.threads());
        let name = format!("postprocess/{}_masks_{threads}_threads", instances.len());
        g.bench_function(name, |b| {
            b.iter(|| det.postprocess(black_box(&raw)).expect("decode"))
        });
        let located = || {
            pool.run(|| {
                locate(
                    black_box(&instances),
                    &frame.depth,
                    frame.depth_scale_m,
                    &camera,
                    &p.workspace,
                    &p.pose,
                    &p.peduncle,
                )
            })
        };
        // A frame where nothing gets a pose would time only the rejections.
        let fruits = located().fruits.len();
        assert!(fruits > 0, "no fruit located in the fixture frame");
        g.bench_function(format!("pose/{fruits}_fruits_{threads}_threads"), |b| {
            b.iter(located)
        });
    }
    for pool in &pools {
        p.detector.set_pool(pool);
        g.bench_function(format!("total/{}_threads", pool.threads()), |b| {
            b.iter(|| p.run(black_box(&frame)).expect("run"))
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    targets = bench
}
criterion_main!(benches);
