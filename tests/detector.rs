//! The tract detector on the committed model: agreement with Ultralytics' own predictions
//! (fixtures written by `models/train.py` with Ultralytics around onnxruntime), and clear
//! errors, never panics, for bad model files and frames.

use std::path::{Path, PathBuf};

use avoharvest::config::Config;
use avoharvest::model::camera::Intrinsics;
use avoharvest::perception::decode::DecodeSettings;
use avoharvest::perception::detector::{Detector, DetectorError, BUILTIN_MODEL};
use avoharvest::perception::pipeline::Pipeline;
use avoharvest::perception::source::{load_frame_files, RgbdFrame};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/ultralytics")
}

fn iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let area = |r: &[f32; 4]| (r[2] - r[0]) * (r[3] - r[1]);
    iw * ih / (area(a) + area(b) - iw * ih)
}

#[test]
fn detections_agree_with_ultralytics_on_the_same_model_and_images() {
    let det = Detector::builtin(DecodeSettings::default()).expect("built-in model loads");
    assert_eq!(det.classes(), 1);
    let mut checked = 0;
    let mut names: Vec<PathBuf> = std::fs::read_dir(fixtures())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    names.sort();
    assert!(names.len() >= 3, "fixtures missing: {names:?}");
    for json in names {
        let want: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let img = image::open(fixtures().join(want["image"].as_str().unwrap()))
            .unwrap()
            .to_rgb8();
        let size = img.dimensions();
        let got = det.detect(img.as_raw(), size).unwrap();
        let want = want["detections"].as_array().unwrap();
        assert_eq!(got.len(), want.len(), "{}: detection count", json.display());
        for w in want {
            let wb: [f32; 4] = serde_json::from_value(w["bbox_px"].clone()).unwrap();
            let ws = w["score"].as_f64().unwrap() as f32;
            let g = got
                .iter()
                .max_by(|a, b| iou(&a.detection.bbox, &wb).total_cmp(&iou(&b.detection.bbox, &wb)))
                .unwrap();
            let d = &g.detection;
            let corner = d
                .bbox
                .iter()
                .zip(&wb)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f32::max);
            assert!(
                corner < 0.01,
                "{}: box {:?} vs {wb:?}",
                json.display(),
                d.bbox
            );
            assert!(
                (d.score - ws).abs() < 1e-4,
                "{}: score {} vs {ws}",
                json.display(),
                d.score
            );
            let m = image::open(fixtures().join(w["mask_png"].as_str().unwrap()))
                .unwrap()
                .to_luma8();
            let (mut inter, mut union) = (0usize, 0usize);
            for (a, b) in g.mask.iter().zip(m.as_raw()) {
                let b = *b > 127;
                inter += usize::from(*a && b);
                union += usize::from(*a || b);
            }
            let miou = inter as f64 / union.max(1) as f64;
            eprintln!(
                "{}: box corners within {corner:.4} px, score {:+.5}, mask IoU {miou:.4}",
                json.display(),
                d.score - ws
            );
            // The same steps as Ultralytics on the same network output: float rounding may
            // flip a pixel on the edge, no more.
            assert!(miou > 0.99, "{}: mask IoU {miou:.3}", json.display());
            checked += 1;
        }
    }
    assert!(checked >= 5, "only {checked} detections compared");
}

fn assert_model_error(bytes: &[u8], why: &str) {
    match Detector::from_bytes(
        bytes,
        Path::new("bad.onnx"),
        (320, 320),
        DecodeSettings::default(),
    ) {
        Err(e @ DetectorError::Model { .. }) => {
            let msg = e.to_string();
            assert!(msg.contains("bad.onnx"), "{why}: {msg}");
        }
        other => panic!("{why}: expected a model error, got {other:?}"),
    }
}

#[test]
fn bad_model_files_are_refused_with_the_file_named() {
    assert_model_error(b"", "empty file");
    assert_model_error(b"this is not a protobuf at all \xff\xfe", "text");
    assert_model_error(&BUILTIN_MODEL[..BUILTIN_MODEL.len() / 3], "truncated model");
    let missing = Detector::load(
        Path::new("/nonexistent/m.onnx"),
        (320, 320),
        DecodeSettings::default(),
    );
    let e = missing.expect_err("missing file");
    assert!(matches!(e, DetectorError::Read { .. }), "{e}");
    assert!(e.to_string().contains("/nonexistent/m.onnx"), "{e}");
}

#[test]
fn an_image_of_the_wrong_size_is_an_error() {
    let det = Detector::builtin(DecodeSettings::default()).unwrap();
    let e = det
        .detect(&[0u8; 100], (640, 480))
        .expect_err("short buffer");
    assert!(matches!(e, DetectorError::Image { got: 100, .. }), "{e}");
    assert!(det.detect(&[], (0, 0)).is_err());
}

#[test]
fn a_frame_without_valid_depth_gives_no_fruit() {
    let cfg = Config::builtin().unwrap();
    let k = Intrinsics::from(cfg.camera.intrinsics);
    // A real fixture image, so that there are detections, with every depth pixel missing.
    let img = image::open(fixtures().join("00009.png")).unwrap().to_rgb8();
    let frame = RgbdFrame {
        intrinsics: k,
        depth_scale_m: 0.001,
        color: img.into_raw(),
        depth: vec![0; (k.width * k.height) as usize],
        capture: avoharvest::time::Timestamp::default(),
        seq: 0,
    };
    let p = Pipeline::new(
        Detector::builtin(DecodeSettings::default()).unwrap(),
        avoharvest::load_validated(None, Some(40.0)).unwrap(),
    );
    let out = p.run(&frame).unwrap();
    assert!(!out.instances.is_empty(), "the image has fruit in it");
    assert!(out.located.fruits.is_empty());
    assert_eq!(out.located.rejected.len(), out.instances.len());
    assert!(
        out.located.rejected[0].1.contains("valid depth"),
        "{:?}",
        out.located.rejected
    );
}

#[test]
fn any_class_count_and_a_dynamic_input_size_work() {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tiny-3class-dynamic.onnx");
    let det = Detector::load(&path, (320, 256), DecodeSettings::default()).expect("loads");
    assert_eq!(det.classes(), 3);
    assert_eq!(det.input_size(), (320, 256));
    let img = vec![90u8; 640 * 480 * 3];
    let out = det.detect(&img, (640, 480)).expect("runs");
    assert!(out
        .iter()
        .all(|i| i.detection.class < 3 && i.mask.len() == 640 * 480));
    let e = Detector::load(&path, (300, 300), DecodeSettings::default()).expect_err("not /32");
    assert!(e.to_string().contains("multiple of 32"), "{e}");
}

#[test]
fn the_perception_worker_gives_what_the_pipeline_gives() {
    use avoharvest::perception::worker::{PerceptionWorker, Submitted};
    let cfg = Config::builtin().unwrap();
    let k = Intrinsics::from(cfg.camera.intrinsics);
    let img = image::open(fixtures().join("00009.png")).unwrap().to_rgb8();
    let frame = RgbdFrame {
        intrinsics: k,
        depth_scale_m: 0.001,
        color: img.into_raw(),
        depth: vec![0; (k.width * k.height) as usize],
        capture: avoharvest::time::Timestamp::default(),
        seq: 9,
    };
    let validated = avoharvest::load_validated(None, Some(40.0)).unwrap();
    let direct = Pipeline::new(
        Detector::builtin(DecodeSettings::default()).unwrap(),
        validated.clone(),
    )
    .run(&frame)
    .unwrap();
    let worker = PerceptionWorker::start(
        Pipeline::new(
            Detector::builtin(DecodeSettings::default()).unwrap(),
            validated,
        ),
        1,
    )
    .unwrap();
    assert_eq!(worker.submit(frame.clone()), Ok(Submitted::Queued));
    let out = worker.finish();
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].frame, frame);
    let got = out[0].result.as_ref().unwrap();
    assert_eq!(got.instances, direct.instances);
    assert_eq!(got.located.rejected, direct.located.rejected);
}

#[test]
fn a_profiled_run_gives_what_a_plain_run_gives_and_times_every_node_once() {
    let det = Detector::builtin(DecodeSettings::default()).expect("built-in model loads");
    let img = image::open(fixtures().join("00019.png")).unwrap().to_rgb8();
    let size = img.dimensions();
    let plain = det
        .postprocess(
            &det.infer(det.preprocess(img.as_raw(), size).unwrap())
                .unwrap(),
        )
        .unwrap();
    let (raw, nodes) = det
        .infer_profiled(det.preprocess(img.as_raw(), size).unwrap())
        .unwrap();
    assert!(!plain.is_empty());
    assert_eq!(det.postprocess(&raw).unwrap(), plain);
    // Every node ran once, in an order, each with its kind and output shape.
    assert!(nodes.len() > 100, "{} nodes", nodes.len());
    let mut ids: Vec<usize> = nodes.iter().map(|n| n.node).collect();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), nodes.len(), "a node timed twice");
    assert!(nodes.iter().all(|n| !n.op.is_empty() && n.ms >= 0.0));
    assert!(nodes.iter().any(|n| n.shape.len() == 4 && n.shape[1] == 32));
}

#[test]
fn more_networks_than_threads_on_one_pool_at_once_give_what_each_gives_alone() {
    // A perception worker and a bench, or tests side by side, may run networks on the shared
    // pool at the same moment; each must get its own answer, and none may panic (tract's
    // per-thread scratch is borrowed once per thread, so a pool thread must never take up a
    // waiting network while it waits inside another one's matrix product).
    let pool = avoharvest::threads::ComputePool::new(2).unwrap();
    let img = image::open(fixtures().join("00019.png")).unwrap().to_rgb8();
    let size = img.dimensions();
    let alone = Detector::builtin(DecodeSettings::default())
        .unwrap()
        .detect(img.as_raw(), size)
        .unwrap();
    std::thread::scope(|s| {
        let runs: Vec<_> = (0..4)
            .map(|_| {
                let (pool, img) = (&pool, &img);
                s.spawn(move || {
                    let mut det = Detector::builtin(DecodeSettings::default()).unwrap();
                    det.set_pool(pool);
                    (0..3)
                        .map(|_| det.detect(img.as_raw(), size).unwrap())
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        for r in runs {
            for got in r.join().expect("no panic") {
                assert_eq!(got, alone);
            }
        }
    });
}

#[test]
fn the_whole_pipeline_gives_the_same_on_one_thread_and_on_two() {
    // The letterbox's rows, the masks and the poses are shared out over the pool's threads,
    // the network runs inside the pool: none of that may show in the answer.
    let frame = load_frame_files(
        &fixtures().join("00019.png"),
        &fixtures().join("00019_depth.png"),
        &fixtures().join("intrinsics.yaml"),
    )
    .unwrap();
    let builtin = Intrinsics::from(Config::builtin().unwrap().camera.intrinsics);
    assert_eq!(frame.intrinsics, builtin, "the fixtures' intrinsics.yaml");
    let mut p = Pipeline::new(
        Detector::builtin(DecodeSettings::default()).unwrap(),
        avoharvest::load_validated(None, Some(40.0)).unwrap(),
    );
    let [one, two] = [1, 2].map(|threads| {
        p.detector
            .set_pool(&avoharvest::threads::ComputePool::new(threads).unwrap());
        p.run(&frame).unwrap()
    });
    assert!(one.located.fruits.len() >= 3, "{:?}", one.located.rejected);
    assert_eq!(one.instances, two.instances);
    assert_eq!(one.located, two.located);
}
