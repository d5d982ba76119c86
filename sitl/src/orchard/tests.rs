//! The renderer's tests; `k()` and `frame_hash` are shared with the dataset's.

use super::*;

/// A half-size D435-like camera, for fast tests here and in the dataset module.
pub(crate) fn k() -> Intrinsics {
    Intrinsics {
        width: 320,
        height: 240,
        fx: 307.5,
        fy: 307.5,
        cx: 160.0,
        cy: 120.0,
    }
}

/// The truth's fields the pinned hashes were taken with (the fruit's size came later and is
/// the scene's, not the renderer's).
#[derive(serde::Serialize)]
struct PinnedTruth {
    id: usize,
    center_cam_m: [f64; 3],
    euler_rad: [f64; 3],
    visible_fraction: f64,
    bbox_px: [u32; 4],
    visible_px: usize,
}

/// FNV-1a over a frame's colour, depth, fruit tags and truth: a fingerprint of what the
/// renderer makes, to pin the classic look byte for byte.
pub(crate) fn frame_hash(f: &Frame) -> u64 {
    let pinned: Vec<PinnedTruth> = f
        .truth
        .iter()
        .map(|t| PinnedTruth {
            id: t.id,
            center_cam_m: t.center_cam_m,
            euler_rad: t.euler_rad,
            visible_fraction: t.visible_fraction,
            bbox_px: t.bbox_px,
            visible_px: t.visible_px,
        })
        .collect();
    let truth = serde_json::to_string(&pinned).unwrap();
    let depth = f.depth_mm.iter().flat_map(|d| d.to_le_bytes());
    let ids = f.fruit_id.iter().flat_map(|d| d.to_le_bytes());
    f.color
        .iter()
        .copied()
        .chain(depth)
        .chain(ids)
        .chain(truth.bytes())
        .fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
        })
}

#[test]
fn classic_rendering_is_unchanged() {
    // Hashes taken before the look and scene styles existed: the classic look must stay
    // byte-identical (the committed model, fixtures and demo were made with it).
    let a = render(&Scene::generate(5, 6), &k(), &Isometry3::identity());
    let b = render(
        &Scene::generate(11, 9),
        &k(),
        &camera_pose([0.03, -0.02, 0.01], [0.05, -0.04, 0.08]),
    );
    assert_eq!(frame_hash(&a), 0x318a_bede_dc17_dd2f);
    assert_eq!(frame_hash(&b), 0x1079_80b6_7f01_78b6);
}

#[test]
fn same_seed_same_frame() {
    let s = Scene::generate(5, 4);
    let a = render(&s, &k(), &Isometry3::identity());
    let b = render(&Scene::generate(5, 4), &k(), &Isometry3::identity());
    assert_eq!(a.color, b.color);
    assert_eq!(a.depth_mm, b.depth_mm);
}

#[test]
fn a_lone_fruit_renders_where_and_how_far_it_is() {
    let s = lone_fruit();
    let f = render(&s, &k(), &Isometry3::identity());
    let t = &f.truth[0];
    assert!((t.visible_fraction - 1.0).abs() < 1e-9);
    // The nearest depth under the fruit is its front surface: centre z minus about a radius.
    let zmin = f
        .depth_mm
        .iter()
        .zip(&f.fruit_id)
        .filter(|(d, id)| **id == 1 && **d > 0)
        .map(|(d, _)| *d)
        .min()
        .unwrap();
    let fr = &s.fruits[0];
    let expect = (fr.center.z - fr.radius) * 1000.0;
    assert!(
        (f64::from(zmin) - expect).abs() < fr.half_bottom * 1000.0,
        "{zmin} vs {expect}"
    );
    // Its projected centre lies inside its box.
    let (u, v) = (
        k().fx * t.center_cam_m[0] / t.center_cam_m[2] + k().cx,
        k().fy * t.center_cam_m[1] / t.center_cam_m[2] + k().cy,
    );
    assert!(
        u >= f64::from(t.bbox_px[0])
            && u <= f64::from(t.bbox_px[2])
            && v >= f64::from(t.bbox_px[1])
            && v <= f64::from(t.bbox_px[3])
    );
}

#[test]
fn a_harvested_fruit_is_not_rendered() {
    let mut s = Scene::generate(1, 2);
    let before = render(&s, &k(), &Isometry3::identity());
    let drawn = |f: &Frame, id: usize| f.fruit_id.iter().filter(|&&t| t == id as u16 + 1).count();
    assert!(drawn(&before, 0) > 0 && before.truth.iter().any(|t| t.id == 0));
    s.mark_harvested(0);
    assert!(s.is_harvested(0) && !s.is_harvested(1));
    let after = render(&s, &k(), &Isometry3::identity());
    assert_eq!(drawn(&after, 0), 0);
    assert!(after.truth.iter().all(|t| t.id != 0));
    // The other fruit is still drawn, at least as fully as before.
    assert!(drawn(&after, 1) >= drawn(&before, 1));
}

/// A scene of one fruit and nothing else.
fn lone_fruit() -> Scene {
    let mut s = Scene::generate(1, 1);
    s.objects.retain(|o| matches!(o.shape, Shape::Fruit(_)));
    s
}

/// The camera moved right until the first fruit's centre projects onto the left image edge.
fn on_the_left_edge(s: &Scene) -> Isometry3<f64> {
    let c = s.fruits[0].center;
    let tx = c.x + k().cx * c.z / k().fx;
    camera_pose([tx, 0.0, 0.0], [0.0; 3])
}

#[test]
fn the_image_edge_hides_part_of_a_fruit_as_a_leaf_would() {
    let s = lone_fruit();
    let f = render(&s, &k(), &on_the_left_edge(&s));
    let t = &f.truth[0];
    assert!(
        (0.35..0.65).contains(&t.visible_fraction),
        "half the fruit is off the image: {}",
        t.visible_fraction
    );
    assert_eq!(t.bbox_px[0], 0);
}

/// The lone fruit's bounding radius and the camera that sees its centre at `at` (camera
/// frame, m).
fn camera_putting_the_fruit_at(s: &Scene, at: Vector3<f64>) -> (f64, Isometry3<f64>) {
    let ob = s
        .objects
        .iter()
        .find(|o| matches!(o.shape, Shape::Fruit(0)))
        .unwrap();
    let p = ob.center - at;
    (ob.radius, camera_pose([p.x, p.y, p.z], [0.0; 3]))
}

#[test]
fn a_fruit_beside_the_lens_costs_a_frame_not_minutes() {
    // Its nearest depth 1 mm: the silhouette's box is some 37 000 pixels wide. Counted pixel
    // by pixel this held the SITL camera for up to 70 s (the companion's "no fresh frame").
    let s = lone_fruit();
    let r = camera_putting_the_fruit_at(&s, Vector3::zeros()).0;
    // Out of view beside the camera: no truth for it at all.
    let (_, aside) = camera_putting_the_fruit_at(&s, Vector3::new(0.5, 0.0, r + 0.001));
    assert!(render(&s, &k(), &aside).truth.is_empty());
    // Filling most of the view from 1 mm: in the truth, most of it off the image.
    let (_, close) = camera_putting_the_fruit_at(&s, Vector3::new(0.5 * r, 0.0, r + 0.001));
    let f = render(&s, &k(), &close);
    let t = &f.truth[0];
    assert!(
        t.visible_fraction > 0.0 && t.visible_fraction < 0.2,
        "{}",
        t.visible_fraction
    );
}

#[test]
fn the_sampled_count_off_the_image_matches_the_exact_one() {
    let s = lone_fruit();
    let pose = on_the_left_edge(&s);
    let exact = outside_silhouette(&s, &k(), &pose, 0, usize::MAX);
    let sampled = outside_silhouette(&s, &k(), &pose, 0, 500);
    assert!(exact > 500, "{exact}");
    let err = (sampled as f64 - exact as f64).abs() / exact as f64;
    assert!(err < 0.05, "sampled {sampled} vs exact {exact}");
}

#[test]
fn leaves_occlude_fruit_and_depth_noise_grows_with_distance() {
    let s = Scene::generate(9, 6);
    let f = render(&s, &k(), &Isometry3::identity());
    assert!(!f.truth.is_empty());
    assert!(
        f.truth.iter().any(|t| t.visible_fraction < 0.999),
        "some fruit should be partly hidden"
    );
    let mut rng = StdRng::seed_from_u64(1);
    let spread = |z: f64, rng: &mut StdRng| {
        let v: Vec<f64> = (0..2000)
            .map(|_| f64::from(depth_model(z, rng)))
            .filter(|d| *d > 0.0)
            .collect();
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|d| (d - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
    };
    assert!(spread(1.5, &mut rng) > 3.0 * spread(0.3, &mut rng));
    assert_eq!(depth_model(0.1, &mut rng), 0);
}

/// A sun from straight above (a little toward the camera), with or without shadows.
fn overhead(shadows: bool) -> Look {
    Look {
        light: Light::Sun(Sun {
            elevation_deg: 80.0,
            azimuth_deg: 180.0,
            ambient: 0.3,
            shadows,
        }),
        ..Look::classic()
    }
}

#[test]
fn a_styled_look_is_deterministic_and_differs_from_classic() {
    let style = SceneStyle::sample(8);
    let look = Look::sample(8);
    let s = Scene::generate_with(8, 6, &style);
    let a = render_with(&s, &k(), &Isometry3::identity(), &look);
    let b = render_with(
        &Scene::generate_with(8, 6, &style),
        &k(),
        &Isometry3::identity(),
        &look,
    );
    assert_eq!(frame_hash(&a), frame_hash(&b));
    let c = render(&Scene::generate(8, 6), &k(), &Isometry3::identity());
    assert_ne!(a.color, c.color);
    // The classic look through render_with is render.
    let d = render_with(
        &Scene::generate(8, 6),
        &k(),
        &Isometry3::identity(),
        &Look::classic(),
    );
    assert_eq!(frame_hash(&c), frame_hash(&d));
}

#[test]
fn a_shadowed_point_is_darker_than_the_same_point_lit() {
    let mut s = lone_fruit();
    let f = s.fruits[0].clone();
    // A broad level leaf 12 cm above the fruit: seen edge on, it hides nothing from the
    // camera, but it shades the fruit from the overhead sun.
    let above = f.center - Vector3::new(0.0, 0.12, 0.0);
    s.objects.push(leaf(
        above,
        Vector3::y(),
        Vector3::x(),
        0.12,
        0.12,
        [0.1, 0.3, 0.1],
    ));
    let lit = render_with(&s, &k(), &Isometry3::identity(), &overhead(false));
    let dark = render_with(&s, &k(), &Isometry3::identity(), &overhead(true));
    // Same geometry, same truth.
    assert_eq!(lit.fruit_id, dark.fruit_id);
    assert_eq!(lit.depth_mm, dark.depth_mm);
    assert_eq!(
        serde_json::to_string(&lit.truth).unwrap(),
        serde_json::to_string(&dark.truth).unwrap()
    );
    let fruit_px: Vec<usize> = (0..lit.fruit_id.len())
        .filter(|&i| lit.fruit_id[i] == 1)
        .collect();
    assert!(fruit_px.len() > 200);
    let sum = |f: &Frame, i: usize| {
        f.color[3 * i..3 * i + 3]
            .iter()
            .map(|&c| u32::from(c))
            .sum::<u32>()
    };
    // Every fruit pixel at most as bright in shadow, and the sunlit top much darker.
    assert!(fruit_px.iter().all(|&i| sum(&dark, i) <= sum(&lit, i)));
    let darker = fruit_px
        .iter()
        .filter(|&&i| sum(&dark, i) + 10 < sum(&lit, i))
        .count();
    assert!(
        darker * 3 > fruit_px.len(),
        "{darker} of {}",
        fruit_px.len()
    );
    // Without the leaf the shadowed render is the lit one: the fruit does not shadow itself.
    s.objects.pop();
    let a = render_with(&s, &k(), &Isometry3::identity(), &overhead(false));
    let b = render_with(&s, &k(), &Isometry3::identity(), &overhead(true));
    assert_eq!(a.color, b.color);
}

#[test]
fn camera_effects_change_colour_but_not_depth_or_truth() {
    let s = Scene::generate_with(3, 6, &SceneStyle::sample(3));
    let base = Look::sample(3);
    let mut sharp = base;
    sharp.camera = CameraResponse::IDENTITY;
    let mut blurred = base;
    blurred.camera = CameraResponse {
        lens_blur_px: 2.0,
        motion_blur_px: 6.0,
        motion_angle_rad: 0.4,
        noise_sigma: 10.0,
        ..CameraResponse::IDENTITY
    };
    let pose = camera_pose([0.02, 0.0, 0.0], [0.0, 0.05, 0.0]);
    let a = render_with(&s, &k(), &pose, &sharp);
    let b = render_with(&s, &k(), &pose, &blurred);
    let c = render_with(&s, &k(), &pose, &base);
    assert_ne!(a.color, b.color);
    for f in [&b, &c] {
        assert_eq!(a.depth_mm, f.depth_mm);
        assert_eq!(a.fruit_id, f.fruit_id);
        assert_eq!(
            serde_json::to_string(&a.truth).unwrap(),
            serde_json::to_string(&f.truth).unwrap()
        );
    }
}

#[test]
fn styled_scenes_keep_fruit_in_range_and_cluster_and_hide_them() {
    let style = SceneStyle::sample(1);
    let mut touching = 0;
    for seed in 0..40 {
        let s = Scene::generate_with(
            seed,
            8,
            &SceneStyle {
                cluster_share: 1.0,
                ..style
            },
        );
        for f in &s.fruits {
            let length = f.half_top + f.half_bottom;
            assert!((0.065..=0.13).contains(&length), "{length}");
            assert!((0.56..=0.80).contains(&(2.0 * f.radius / length)));
            assert!((0.50..=0.60).contains(&(f.half_bottom / length)));
        }
        // Every fruit after the first touches one before it.
        touching += s.fruits[1..]
            .iter()
            .filter(|f| {
                s.fruits.iter().any(|g| {
                    g.id < f.id
                        && ((g.center - f.center).norm() - 0.97 * (g.radius + f.radius)).abs()
                            < 1e-9
                })
            })
            .count();
    }
    assert_eq!(touching, 40 * 7);
    // Hiding leaves: on average much less of each fruit shows.
    let mean_visible = |hidden: f64| {
        let v: Vec<f64> = (0..12)
            .flat_map(|seed| {
                let st = SceneStyle {
                    hidden_share: hidden,
                    ..SceneStyle::classic()
                };
                render(
                    &Scene::generate_with(seed, 6, &st),
                    &k(),
                    &Isometry3::identity(),
                )
                .truth
            })
            .map(|t| t.visible_fraction)
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    let (open, hidden) = (mean_visible(0.0), mean_visible(1.0));
    assert!(hidden < 0.7 * open, "{hidden:.2} vs {open:.2}");
}

#[test]
fn ripe_fruit_renders_darker_than_unripe_and_open_sky_is_blue() {
    let mean_fruit = |lo: f64, hi: f64| {
        let st = SceneStyle {
            ripeness: Ripeness::Range { lo, hi },
            ..SceneStyle::classic()
        };
        let f = render(
            &Scene::generate_with(4, 6, &st),
            &k(),
            &Isometry3::identity(),
        );
        let px: Vec<u32> = (0..f.fruit_id.len())
            .filter(|&i| f.fruit_id[i] > 0)
            .map(|i| {
                f.color[3 * i..3 * i + 3]
                    .iter()
                    .map(|&c| u32::from(c))
                    .sum()
            })
            .collect();
        px.iter().sum::<u32>() as f64 / px.len() as f64
    };
    assert!(mean_fruit(0.9, 1.0) < 0.6 * mean_fruit(0.0, 0.1));
    // Sky down to well below the axis: the image's top rows, where no leaf is, are blue.
    let st = SceneStyle {
        background: Background::Open {
            horizon: 0.5,
            ground: 0.9,
            tree_tone: 0.5,
        },
        ..SceneStyle::classic()
    };
    let mut s = Scene::generate_with(4, 1, &st);
    s.objects.clear();
    let f = render(&s, &k(), &Isometry3::identity());
    let top = &f.color[..3 * k().width as usize * 20];
    let (r, b): (u32, u32) = top.chunks(3).fold((0, 0), |(r, b), p| {
        (r + u32::from(p[0]), b + u32::from(p[2]))
    });
    assert!(b > r, "sky is blue: r {r} b {b}");
    assert!(
        f.depth_mm.iter().all(|&d| d == 0),
        "the background has no depth"
    );
}
