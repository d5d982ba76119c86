//! The pose stage against the renderer's ground truth, with exact instance masks (an upper
//! bound for what a detector's masks allow) and the noisy, holey D435-like depth.

use avoharvest::config::Config;
use avoharvest::perception::pose::{estimate, PoseSettings, Roi};
use avoharvest_sitl::orchard::{camera_pose, render, Scene};

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

#[test]
fn centre_error_on_rendered_frames_with_and_without_the_surface_correction() {
    let k = Config::builtin().unwrap().camera.intrinsics;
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
            let mask: Vec<bool> = frame
                .fruit_id
                .iter()
                .map(|&i| i == t.id as u16 + 1)
                .collect();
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
