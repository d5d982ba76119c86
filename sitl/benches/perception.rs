//! Pose-stage benchmark on a rendered 640x480 frame: masked depth to poses for every fruit
//! in view (exact masks from the renderer). Run: `cargo bench -p avoharvest-sitl`.

use avoharvest::config::Config;
use avoharvest::perception::pose::{estimate, PoseSettings, Roi};
use avoharvest_sitl::orchard::{render, Scene};
use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Isometry3;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let k = Config::builtin().expect("config").camera.intrinsics;
    let frame = render(&Scene::generate(100, 6), &k, &Isometry3::identity());
    let masks: Vec<(Vec<bool>, Roi)> = frame
        .truth
        .iter()
        .map(|t| {
            (
                frame
                    .fruit_id
                    .iter()
                    .map(|&i| i == t.id as u16 + 1)
                    .collect(),
                Roi(Some(t.bbox_px)),
            )
        })
        .collect();
    let s = PoseSettings::default();
    c.bench_function(&format!("pose/all_{}_fruits_640x480", masks.len()), |b| {
        b.iter(|| {
            masks
                .iter()
                .filter_map(|(m, roi)| {
                    estimate(black_box(m), &frame.depth_mm, 0.001, &k, *roi, &s).ok()
                })
                .count()
        })
    });
    c.bench_function("render/orchard_640x480", |b| {
        b.iter(|| render(&Scene::generate(100, 6), &k, &Isometry3::identity()))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
