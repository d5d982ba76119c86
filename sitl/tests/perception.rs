//! The pose stage against the renderer's ground truth, with exact instance masks (an upper
//! bound for what a detector's masks allow) and the noisy, holey D435-like depth.

use avoharvest::config::Config;
use avoharvest::perception::pose::{estimate, PoseSettings, Roi};
use avoharvest_sitl::orchard::{camera_pose, render, Frame, Scene};

/// The renderer's own mask of fruit `id` in `frame`: an upper bound for a detector's.
fn exact_mask(frame: &Frame, id: usize) -> Vec<bool> {
    frame.fruit_id.iter().map(|&i| i == id as u16 + 1).collect()
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

#[test]
fn centre_error_on_rendered_frames_with_and_without_the_surface_correction() {
    let k =
        avoharvest::model::camera::Intrinsics::from(Config::builtin().unwrap().camera.intrinsics);
    let corrected = PoseSettings::default();
    let plain = PoseSettings {
        surface_correction: false,
        ..corrected
    };
    let (mut with, mut without) = (Vec::new(), Vec::new());
    for seed in 100..130u64 {
        let frame = render(
            &Scene::generate(seed, 6),
            &k,
            &camera_pose([0.0; 3], [0.0; 3]),
        );
        for t in frame.truth.iter().filter(|t| t.visible_fraction > 0.5) {
            let mask = exact_mask(&frame, t.id);
            let c = nalgebra::Vector3::from(t.center_cam_m);
            for (s, out) in [(&corrected, &mut with), (&plain, &mut without)] {
                if let Ok(p) = estimate(&mask, &frame.depth_mm, 0.001, &k, Roi(Some(t.bbox_px)), s)
                {
                    out.push((p.center_m.coords - c).norm() * 1e3);
                }
            }
        }
    }
    assert!(with.len() > 60, "{} fruits", with.len());
    let (m1, p1) = (percentile(&mut with, 0.5), percentile(&mut with, 0.95));
    let (m0, p0) = (
        percentile(&mut without, 0.5),
        percentile(&mut without, 0.95),
    );
    eprintln!("centre error over {} fruits: corrected median {m1:.1} mm, p95 {p1:.1} mm; plain centroid median {m0:.1} mm, p95 {p0:.1} mm", with.len());
    // Targets of the perception issue: median <= 10 mm, 95th percentile <= 25 mm.
    assert!(
        m1 <= 10.0 && p1 <= 25.0,
        "median {m1:.1} mm, p95 {p1:.1} mm"
    );
    assert!(
        m1 < 0.5 * m0,
        "the correction should at least halve the median error"
    );
}

/// The pose's box measures a fruit seen whole: its longest side is the fruit's length (the
/// mission skips fruit too long for the iris by it), a little short, never long.
#[test]
fn the_longest_side_of_the_box_measures_a_whole_fruits_length() {
    let k =
        avoharvest::model::camera::Intrinsics::from(Config::builtin().unwrap().camera.intrinsics);
    let s = PoseSettings::default();
    let mut short_mm = Vec::new();
    for seed in 100..130u64 {
        let scene = Scene::generate(seed, 6);
        let frame = render(&scene, &k, &camera_pose([0.0; 3], [0.0; 3]));
        for t in frame.truth.iter().filter(|t| t.visible_fraction > 0.9) {
            let mask = exact_mask(&frame, t.id);
            if let Ok(p) = estimate(&mask, &frame.depth_mm, 0.001, &k, Roi(Some(t.bbox_px)), &s) {
                let f = &scene.fruits[t.id];
                let longest = p.extents_m.iter().copied().fold(0.0, f64::max);
                short_mm.push((f.half_top + f.half_bottom - longest) * 1e3);
            }
        }
    }
    assert!(short_mm.len() > 60, "{} fruits", short_mm.len());
    let (lo, med, hi) = (
        percentile(&mut short_mm, 0.0),
        percentile(&mut short_mm, 0.5),
        percentile(&mut short_mm, 0.95),
    );
    eprintln!(
        "longest box side short of the length over {} whole fruits: median {med:.1} mm, p95 \
         {hi:.1} mm, least {lo:.1} mm",
        short_mm.len()
    );
    assert!(lo > -2.0, "a box {:.1} mm longer than its fruit", -lo);
    assert!(
        med < 3.0 && hi < 6.0,
        "median {med:.1} mm, p95 {hi:.1} mm short"
    );
}

/// The same through the whole pipeline, the detector's masks instead of exact ones: a mask
/// that runs over its fruit's edge (or onto a neighbour's) makes the box a little long.
#[test]
fn through_the_detector_the_box_measures_a_whole_fruit_within_a_few_millimetres() {
    use avoharvest::perception::decode::DecodeSettings;
    use avoharvest::perception::detector::Detector;
    use avoharvest::perception::pipeline::Pipeline;
    use avoharvest::perception::source::RgbdFrame;
    use nalgebra::Point3;

    let k =
        avoharvest::model::camera::Intrinsics::from(Config::builtin().unwrap().camera.intrinsics);
    let p = Pipeline::new(
        Detector::builtin(DecodeSettings::default()).unwrap(),
        avoharvest::load_validated(None, Some(40.0)).unwrap(),
    );
    let mut long_mm = Vec::new();
    for seed in 100..140u64 {
        let scene = Scene::generate(seed, 6);
        let frame = render(&scene, &k, &camera_pose([0.0; 3], [0.0; 3]));
        let rgbd = RgbdFrame {
            intrinsics: k,
            depth_scale_m: 0.001,
            color: frame.color.clone(),
            depth: frame.depth_mm.clone(),
            capture: Default::default(),
            seq: 0,
        };
        for f in &p.run(&rgbd).unwrap().located.fruits {
            // The whole fruit this detection is: its centre within 3 cm of the estimate.
            let c = f.pose.center_m;
            let whole = frame.truth.iter().find(|t| {
                t.visible_fraction > 0.9 && (Point3::from(t.center_cam_m) - c).norm() < 0.03
            });
            if let Some(t) = whole {
                let fruit = &scene.fruits[t.id];
                long_mm.push(f.longest_mm() - (fruit.half_top + fruit.half_bottom) * 1e3);
            }
        }
    }
    assert!(long_mm.len() > 80, "{} fruits", long_mm.len());
    let (med, hi) = (
        percentile(&mut long_mm, 0.5),
        percentile(&mut long_mm, 0.95),
    );
    eprintln!(
        "longest box side over the length, detector masks, {} whole fruits: median {med:.1} \
         mm, p95 {hi:.1} mm",
        long_mm.len()
    );
    assert!(
        med.abs() < 3.0 && hi < 8.0,
        "median {med:.1} mm, p95 {hi:.1} mm"
    );
}

/// Detection against the renderer's truth on 40 frames like the training data's but of a base
/// seed never trained on, counted by the robustness suite's clean row: relevant fruits are
/// more than half visible, counting what leaves, other fruit and the image edge hide; a fruit
/// is found when a detection's box has IoU >= 0.5 with its visible pixels' box.
#[test]
fn the_whole_pipeline_on_frames_of_unseen_seeds() {
    use avoharvest::perception::decode::DecodeSettings;
    use avoharvest::perception::detector::Detector;
    use avoharvest::perception::pipeline::Pipeline;
    use avoharvest_sitl::robustness::{evaluate, Sample, Shift, UNSEEN_BASE_SEED};

    let cfg = Config::builtin().unwrap();
    let k = avoharvest::model::camera::Intrinsics::from(cfg.camera.intrinsics);
    let p = Pipeline::new(
        Detector::builtin(DecodeSettings::default()).unwrap(),
        avoharvest::load_validated(None, Some(40.0)).unwrap(),
    );
    // The committed model was trained on base seed 1.
    let frames = (0..40).map(|i| Sample::dataset(UNSEEN_BASE_SEED, i, &k));
    let rows = evaluate(&p, &k, frames, &[Shift::Clean], |_, _| {}).unwrap();
    let r = &rows[0];
    let precision = 1.0 - r.false_positive_share;
    let (med, p95) = (r.centre_median_mm.unwrap(), r.centre_p95_mm.unwrap());
    eprintln!(
        "unseen seeds: {} fruits > half visible, recall {:.3}; {} detections, precision \
         {precision:.3}; centre error median {med:.1} mm, p95 {p95:.1} mm",
        r.relevant, r.recall, r.detections
    );
    assert!(r.relevant > 100, "{} fruits", r.relevant);
    // Targets of the perception issue.
    assert!(r.recall >= 0.98, "recall {:.3}", r.recall);
    assert!(precision >= 0.97, "precision {precision:.3}");
    assert!(
        med <= 10.0 && p95 <= 25.0,
        "median {med:.1} mm, p95 {p95:.1} mm"
    );
}
