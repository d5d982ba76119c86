//! The peduncle stage against the renderer's true stems, and against the paper's rule (the
//! grasp point 100 mm straight up from the fruit centre) on the same fruits: exact instance
//! masks, the pose stage's centre estimate, the noisy, holey D435-like depth, leaves about.

use avoharvest::config::Config;
use avoharvest::model::camera::Camera;
use avoharvest::perception::peduncle::{self, PeduncleSettings};
use avoharvest::perception::pose::{estimate, PoseSettings, Roi};
use avoharvest_sitl::orchard::{camera_pose, render, Scene};
use nalgebra::{Point3, Vector3};

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Share of errors within `tol` (mm).
fn within(v: &[f64], tol: f64) -> f64 {
    v.iter().filter(|e| **e <= tol).count() as f64 / v.len().max(1) as f64
}

/// Distance from `p` to the segment `a`-`b`.
fn segment_distance(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    let ab = b - a;
    let t = ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
    (p - (a + ab * t)).norm()
}

/// 30 scenes (seeds 300-329, 6 fruits each), every fruit more than half visible whose pose the
/// pose stage finds. The error is the distance to the true stem axis point 100 mm (along up)
/// above the true centre; the distance to the axis itself is what the jaw needs (16 mm).
#[test]
fn grasp_points_on_rendered_stems_beat_the_straight_up_rule() {
    let cfg = Config::builtin().unwrap();
    let cam = Camera::new(&cfg.camera);
    let k = cam.intrinsics;
    let s = PeduncleSettings::default();
    // Per fruit: (stage error if found, rule error), and the same as distances to the axis.
    let mut errs: Vec<(Option<f64>, f64)> = Vec::new();
    let mut axis: Vec<(Option<f64>, f64)> = Vec::new();
    let mut shape_axis: Vec<f64> = Vec::new();
    for seed in 300..330u64 {
        let scene = Scene::generate(seed, 6);
        // Level and pitched down like the companion's camera, alternately, with some sway.
        let pose = if seed % 2 == 0 {
            camera_pose([0.0; 3], [0.0, 0.0, 0.05])
        } else {
            camera_pose([0.0, -0.1, 0.0], [-0.26, 0.05, 0.0])
        };
        let frame = render(&scene, &k, &pose);
        let world_to_cam = pose.inverse();
        // World y points down.
        let up = world_to_cam.rotation * -Vector3::y();
        for t in frame.truth.iter().filter(|t| t.visible_fraction > 0.5) {
            let mask: Vec<bool> = frame
                .fruit_id
                .iter()
                .map(|&i| i == t.id as u16 + 1)
                .collect();
            let Ok(p) = estimate(
                &mask,
                &frame.depth_mm,
                0.001,
                &k,
                Roi(Some(t.bbox_px)),
                &PoseSettings::default(),
            ) else {
                continue;
            };
            let f = &scene.fruits[t.id];
            let a = world_to_cam * (f.center + f.rot * Vector3::new(0.0, f.half_top, 0.0));
            let b = world_to_cam * f.peduncle_top;
            let c = world_to_cam * f.center;
            let want = a + (b - a) * ((s.grasp_height_m - (a - c).dot(&up)) / (b - a).dot(&up));
            let rule = p.center_m + up * s.grasp_height_m;
            let shape = peduncle::shape_grasp(&p, &up, &s);
            shape_axis.push(segment_distance(&shape, &a, &b) * 1e3);
            let stem = peduncle::estimate(&frame.depth_mm, 0.001, &cam, &p, Some(&mask), &up, &s)
                .ok()
                .map(|q| q.grasp_m);
            errs.push((
                stem.map(|g| (g - want).norm() * 1e3),
                (rule - want).norm() * 1e3,
            ));
            axis.push((
                stem.map(|g| segment_distance(&g, &a, &b) * 1e3),
                segment_distance(&rule, &a, &b) * 1e3,
            ));
        }
    }
    let n = errs.len();
    // The shape rule (the pipeline's fallback where no stem is seen) against the paper's,
    // within the jaw's 16 mm of the axis: on every fruit, and on those without a stem found.
    let unfound: Vec<(f64, f64)> = axis
        .iter()
        .zip(&shape_axis)
        .filter(|(a, _)| a.0.is_none())
        .map(|(a, s)| (a.1, *s))
        .collect();
    let (unfound_rule, unfound_shape): (Vec<f64>, Vec<f64>) = unfound.into_iter().unzip();
    let all_rule: Vec<f64> = axis.iter().map(|e| e.1).collect();
    let (sha, rua) = (within(&shape_axis, 16.0), within(&all_rule, 16.0));
    let (shu, ruu) = (within(&unfound_shape, 16.0), within(&unfound_rule, 16.0));
    let (shm, rum) = (
        median(&mut shape_axis.clone()),
        median(&mut all_rule.clone()),
    );
    eprintln!(
        "shape rule, within 16 mm of the axis: all {sha:.2} vs rule {rua:.2} (medians {shm:.1} vs \
         {rum:.1} mm); no stem found ({}): {shu:.2} vs {ruu:.2}",
        unfound_shape.len()
    );
    // Measured: 0.58 vs 0.42 on all 130 (medians 14.7 vs 17.2 mm), 0.48 vs 0.34 on the 29
    // without a stem found. The true axis with the true centre would reach 0.78: the rest is
    // the peduncle's own lean, which no shape shows.
    assert!(
        sha >= rua + 0.1 && shm < rum,
        "shape {sha:.2} / {shm:.1} mm, rule {rua:.2} / {rum:.1} mm"
    );
    assert!(shu >= ruu, "no stem found: shape {shu:.2}, rule {ruu:.2}");
    let found: Vec<(f64, f64)> = errs
        .iter()
        .filter_map(|(e, r)| e.map(|e| (e, *r)))
        .collect();
    let found_axis: Vec<(f64, f64)> = axis
        .iter()
        .filter_map(|(e, r)| e.map(|e| (e, *r)))
        .collect();
    let mut stage: Vec<f64> = found.iter().map(|e| e.0).collect();
    let mut rule: Vec<f64> = found.iter().map(|e| e.1).collect();
    // What the fixer would get with the rule as the fallback where no stem is seen.
    let with_fallback: Vec<f64> = errs.iter().map(|(e, r)| e.unwrap_or(*r)).collect();
    let rule_all: Vec<f64> = errs.iter().map(|e| e.1).collect();
    let axis_fallback: Vec<f64> = axis.iter().map(|(e, r)| e.unwrap_or(*r)).collect();
    let axis_rule: Vec<f64> = axis.iter().map(|e| e.1).collect();
    let share = found.len() as f64 / n.max(1) as f64;
    let (sr, rr) = (within(&stage, 10.0), within(&rule, 10.0));
    let (fr, ra) = (within(&with_fallback, 10.0), within(&rule_all, 10.0));
    let stage_axis: Vec<f64> = found_axis.iter().map(|e| e.0).collect();
    let rule_axis: Vec<f64> = found_axis.iter().map(|e| e.1).collect();
    let (sh, rh) = (within(&stage_axis, 16.0), within(&rule_axis, 16.0));
    let (fh, rah) = (within(&axis_fallback, 16.0), within(&axis_rule, 16.0));
    let (sm, rm) = (median(&mut stage), median(&mut rule));
    eprintln!(
        "{n} fruits, stem found on {} ({share:.2})\n\
         found: <= 10 mm stage {sr:.2} vs rule {rr:.2}; median stage {sm:.1} mm vs rule {rm:.1} mm; \
         within 16 mm of the axis stage {sh:.2} vs rule {rh:.2}\n\
         all, rule as fallback: <= 10 mm {fr:.2} vs rule {ra:.2}; within 16 mm of the axis {fh:.2} vs {rah:.2}",
        found.len()
    );
    // Measured: 130 fruits, found 0.78; found ones <= 10 mm 0.95 vs 0.20, medians 2.3 vs
    // 17.9 mm; with the rule as the fallback 0.76 vs 0.18 overall.
    assert!(n >= 100, "{n} fruits");
    assert!(share >= 0.65, "stem found on {share:.2} of the fruits");
    assert!(
        sr >= 0.85 && sr >= rr + 0.4,
        "<= 10 mm: stage {sr:.2}, rule {rr:.2}"
    );
    assert!(
        sm <= 5.0 && sm < rm,
        "medians: stage {sm:.1} mm, rule {rm:.1} mm"
    );
    assert!(
        sh >= 0.9 && sh >= rh,
        "jaw tolerance: stage {sh:.2}, rule {rh:.2}"
    );
    assert!(
        fr >= ra + 0.3,
        "overall: with fallback {fr:.2}, rule {ra:.2}"
    );
}
