//! The simulated orchard and its RGB-D camera: a seeded canopy of leaves and branches with
//! egg-shaped avocados on peduncles, ray cast at 640x480 into colour and depth aligned to
//! colour, with a D435-like depth error model (noise growing with distance squared, minimum
//! range, dropouts at depth edges).
//!
//! World frame = the camera's optical frame at the default pose (x right, y down, z forward);
//! `render` takes any camera pose, so a flying vehicle sees what it would see.

use avoharvest::model::camera::Intrinsics;
use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeSet;

mod look;
mod shade;
pub mod style;

pub use look::{CameraResponse, Light, Look, Sun, Surface};
pub use style::{Background, LeafPalette, Ripeness, SceneStyle};

/// Radius of every peduncle (m): an 8 mm stem.
pub const PEDUNCLE_RADIUS_M: f64 = 0.004;

/// One avocado.
#[derive(Debug, Clone)]
pub struct Fruit {
    /// Index in the scene.
    pub id: usize,
    /// Centre (world, m).
    pub center: Point3<f64>,
    /// Fruit frame -> world; the long axis is the frame's y (pointing to the stem end: up).
    pub rot: Rotation3<f64>,
    /// Equatorial radius (m).
    pub radius: f64,
    /// Half length towards the stem (m).
    pub half_top: f64,
    /// Half length away from the stem (m); larger: the egg's broad end.
    pub half_bottom: f64,
    /// Skin colour (linear RGB 0..1).
    pub color: [f64; 3],
    /// Where its peduncle meets the branch (world, m); the peduncle runs from here to the
    /// stem end, `center + rot * (0, half_top, 0)`.
    pub peduncle_top: Point3<f64>,
}

#[derive(Debug, Clone)]
enum Shape {
    /// An elliptical disc: centre, normal, in-plane axes (with half lengths).
    Leaf {
        c: Point3<f64>,
        n: Vector3<f64>,
        u: Vector3<f64>,
        v: Vector3<f64>,
        a: f64,
        b: f64,
    },
    /// A capsule (branch, peduncle).
    Stick {
        a: Point3<f64>,
        b: Point3<f64>,
        r: f64,
    },
    /// Index into `fruits`.
    Fruit(usize),
}

#[derive(Debug, Clone)]
struct Object {
    shape: Shape,
    color: [f64; 3],
    /// Bounding sphere for culling.
    center: Point3<f64>,
    radius: f64,
}

/// A generated scene.
#[derive(Debug, Clone)]
pub struct Scene {
    /// The avocados.
    pub fruits: Vec<Fruit>,
    objects: Vec<Object>,
    sun: Vector3<f64>,
    ambient: f64,
    background: Background,
    seed: u64,
    /// Fruits picked off the tree: no longer drawn.
    harvested: BTreeSet<usize>,
}

fn unit(rng: &mut StdRng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let n = v.norm();
        if n > 0.1 && n <= 1.0 {
            return v / n;
        }
    }
}

impl Scene {
    /// A canopy in front of the default camera: `fruits` avocados 0.25-0.9 m ahead among leaves.
    pub fn generate(seed: u64, fruits: usize) -> Self {
        Self::generate_with(seed, fruits, &SceneStyle::classic())
    }

    /// [`Scene::generate`] with the scene-level factors of `style`; the classic style gives
    /// the classic scene exactly.
    pub fn generate_with(seed: u64, fruits: usize, style: &SceneStyle) -> Self {
        let mut rng = StdRng::seed_from_u64(seed);
        // The style's extra draws come from their own stream: the classic stream (and so every
        // classic scene) stays as it was.
        let mut extra = StdRng::seed_from_u64(seed ^ 0x00E7_4A57_7C1E);
        let mut objects = Vec::new();
        let mut fr = Vec::new();
        // Branches hanging through the canopy.
        for _ in 0..rng.random_range(3..7) {
            let a = Point3::new(
                rng.random_range(-0.8..0.8),
                -0.7,
                rng.random_range(0.4..1.4),
            );
            let b = a + Vector3::new(
                rng.random_range(-0.4..0.4),
                1.4,
                rng.random_range(-0.3..0.3),
            );
            let r = rng.random_range(0.008..0.02);
            objects.push(stick(a, b, r, [0.25, 0.17, 0.10]));
        }
        for id in 0..fruits {
            let (l0, l1) = style.fruit_length_m;
            let length = rng.random_range(l0..l1);
            let (a0, a1) = style.fruit_aspect;
            let radius = length / 2.0 * rng.random_range(a0..a1);
            let mut center = Point3::new(
                rng.random_range(-0.22..0.22),
                rng.random_range(-0.15..0.18),
                rng.random_range(0.25..0.9),
            );
            // Hanging, tilted up to ~25 deg.
            let tilt = UnitQuaternion::from_euler_angles(
                rng.random_range(-0.45..0.45),
                rng.random_range(-3.1..3.1),
                rng.random_range(-0.45..0.45),
            );
            // Fruit y axis points up (world -y) towards the stem.
            let rot = tilt.to_rotation_matrix()
                * Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
            let half_bottom = length * style.broad_end(&mut extra);
            let half_top = length - half_bottom;
            let shade = rng.random_range(0.0..1.0);
            let color = style.fruit_color(shade, &mut extra);
            if !fr.is_empty() && extra.random_bool(style.cluster_share.clamp(0.0, 1.0)) {
                let other: &Fruit = &fr[extra.random_range(0..fr.len())];
                center = style::touching((other.center, other.radius), radius, &mut extra);
            }
            // Peduncle from the stem end up to a branch.
            let stem_end = center + rot * Vector3::new(0.0, half_top, 0.0);
            let top = stem_end
                + Vector3::new(
                    rng.random_range(-0.03..0.03),
                    -rng.random_range(0.08..0.16),
                    rng.random_range(-0.03..0.03),
                );
            objects.push(stick(stem_end, top, PEDUNCLE_RADIUS_M, [0.30, 0.28, 0.12]));
            let f = Fruit {
                id,
                center,
                rot,
                radius,
                half_top,
                half_bottom,
                color,
                peduncle_top: top,
            };
            objects.push(Object {
                shape: Shape::Fruit(id),
                color,
                center,
                radius: half_bottom.max(radius) * 1.01,
            });
            fr.push(f);
        }
        // Leaves: elliptical discs, denser at the back and around the fruit.
        let (n0, n1) = style.leaf_count;
        for _ in 0..rng.random_range(n0..n1) {
            let c = Point3::new(
                rng.random_range(-1.1..1.1),
                rng.random_range(-0.8..0.8),
                rng.random_range(0.2..2.2),
            );
            let n = unit(&mut rng);
            let u = n.cross(&unit(&mut rng)).normalize();
            let (a, b) = (rng.random_range(0.05..0.10), rng.random_range(0.02..0.04));
            let g = rng.random_range(0.0..1.0);
            let color = style.leaf_color(g, &mut extra);
            objects.push(leaf(c, n, u, a, b, color));
        }
        for f in &fr {
            if extra.random_bool(style.hidden_share.clamp(0.0, 1.0)) {
                for _ in 0..extra.random_range(2..=4) {
                    let g = extra.random_range(0.0..1.0);
                    let color = style.leaf_color(g, &mut extra);
                    objects.push(hiding_leaf(f, color, &mut extra));
                }
            }
        }
        let sun = Vector3::new(
            rng.random_range(-0.6..0.6),
            -1.0,
            rng.random_range(-0.8..0.2),
        )
        .normalize();
        Scene {
            fruits: fr,
            objects,
            sun,
            ambient: rng.random_range(0.25..0.45),
            background: style.background,
            seed,
            harvested: BTreeSet::new(),
        }
    }

    /// Records fruit `id` as picked off the tree (harvested, or dropped on the way to the
    /// deposit): the renderer stops drawing it; its peduncle stays on the branch.
    pub fn mark_harvested(&mut self, id: usize) {
        self.harvested.insert(id);
    }

    /// True once fruit `id` has been picked off the tree.
    pub fn is_harvested(&self, id: usize) -> bool {
        self.harvested.contains(&id)
    }
}

fn leaf(
    c: Point3<f64>,
    n: Vector3<f64>,
    u: Vector3<f64>,
    a: f64,
    b: f64,
    color: [f64; 3],
) -> Object {
    Object {
        shape: Shape::Leaf {
            c,
            n,
            u,
            v: n.cross(&u),
            a,
            b,
        },
        color,
        center: c,
        radius: a,
    }
}

/// A leaf hanging just in front of fruit `f` as the default camera (at the origin) sees it:
/// 1-6 cm before its near surface, its centre within half a fruit radius of the line of
/// sight, facing the camera within about 40 deg; a few of them hide most of the fruit.
fn hiding_leaf(f: &Fruit, color: [f64; 3], rng: &mut StdRng) -> Object {
    let to_cam = -f.center.coords.normalize();
    let side = to_cam.cross(&Vector3::y()).normalize();
    let up = to_cam.cross(&side);
    let off = |rng: &mut StdRng| rng.random_range(-0.5..0.5) * f.radius;
    let c = f.center
        + to_cam * (f.radius + rng.random_range(0.01..0.06))
        + side * off(rng)
        + up * off(rng);
    let n = (to_cam + unit(rng) * 0.7).normalize();
    let u = n.cross(&unit(rng)).normalize();
    leaf(
        c,
        n,
        u,
        rng.random_range(0.05..0.10),
        rng.random_range(0.02..0.04),
        color,
    )
}

fn stick(a: Point3<f64>, b: Point3<f64>, r: f64, color: [f64; 3]) -> Object {
    Object {
        shape: Shape::Stick { a, b, r },
        color,
        center: Point3::from((a.coords + b.coords) / 2.0),
        radius: (b - a).norm() / 2.0 + r,
    }
}

/// Ray hit: distance along the ray and outward normal.
type Hit = (f64, Vector3<f64>);

fn hit_sphere_bound(o: &Point3<f64>, d: &Vector3<f64>, c: &Point3<f64>, r: f64) -> bool {
    let oc = o - c;
    let b = oc.dot(d);
    let cc = oc.norm_squared() - r * r;
    b * b - cc >= 0.0 && (-b + (b * b - cc).max(0.0).sqrt()) > 0.0
}

fn hit_ellipsoid(
    o: &Vector3<f64>,
    d: &Vector3<f64>,
    s: &Vector3<f64>,
) -> Option<(f64, Vector3<f64>)> {
    // In fruit coordinates: scale the ellipsoid to the unit sphere.
    let (os, ds) = (o.component_div(s), d.component_div(s));
    let (a, b, c) = (ds.dot(&ds), 2.0 * os.dot(&ds), os.dot(&os) - 1.0);
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return None;
    }
    let t = (-b - disc.sqrt()) / (2.0 * a);
    if t <= 1e-6 {
        return None;
    }
    let p = o + d * t;
    Some((t, p.component_div(&s.component_mul(s))))
}

fn hit_fruit(f: &Fruit, o: &Point3<f64>, d: &Vector3<f64>) -> Option<Hit> {
    // Two half-ellipsoids sharing the equator: the stem half (y > 0) and the broad half.
    let inv = f.rot.inverse();
    let (ol, dl) = (inv * (o - f.center), inv * d);
    let mut best: Option<Hit> = None;
    for (half, upper) in [(f.half_top, true), (f.half_bottom, false)] {
        let s = Vector3::new(f.radius, half, f.radius);
        if let Some((t, n)) = hit_ellipsoid(&ol, &dl, &s) {
            let y = ol.y + dl.y * t;
            if (y >= 0.0) == upper && best.is_none_or(|b| t < b.0) {
                best = Some((t, (f.rot * n).normalize()));
            }
        }
    }
    best
}

fn hit_object(obj: &Object, fruits: &[Fruit], o: &Point3<f64>, d: &Vector3<f64>) -> Option<Hit> {
    match &obj.shape {
        Shape::Leaf { c, n, u, v, a, b } => {
            let den = n.dot(d);
            if den.abs() < 1e-9 {
                return None;
            }
            let t = (c - o).dot(n) / den;
            if t <= 1e-6 {
                return None;
            }
            let p = o + d * t - c;
            let (x, y) = (p.dot(u) / a, p.dot(v) / b);
            (x * x + y * y <= 1.0).then(|| (t, if den < 0.0 { *n } else { -n }))
        }
        Shape::Stick { a, b, r } => hit_capsule(o, d, a, b, *r),
        Shape::Fruit(i) => hit_fruit(&fruits[*i], o, d),
    }
}

fn hit_capsule(
    o: &Point3<f64>,
    d: &Vector3<f64>,
    a: &Point3<f64>,
    b: &Point3<f64>,
    r: f64,
) -> Option<Hit> {
    // Closest approach of the ray to the segment, then the exact sphere at that point: fine
    // for thin sticks, whose silhouettes are a few pixels wide.
    let ab = b - a;
    let ao = o - a;
    let (abab, abd, abao) = (ab.dot(&ab), ab.dot(d), ab.dot(&ao));
    let (dd, dao) = (d.dot(d), d.dot(&ao));
    let den = abab * dd - abd * abd;
    let s = if den.abs() < 1e-12 {
        0.0
    } else {
        ((abao * dd - abd * dao) / den).clamp(0.0, 1.0)
    };
    let q = a + ab * s;
    let oq = o - q;
    let bb = oq.dot(d);
    let cc = oq.norm_squared() - r * r;
    let disc = bb * bb - cc;
    if disc < 0.0 {
        return None;
    }
    let t = -bb - disc.sqrt();
    (t > 1e-6).then(|| (t, ((o + d * t) - q).normalize()))
}

/// Per-fruit ground truth of a rendered frame.
#[derive(Debug, Clone, Serialize)]
pub struct FruitTruth {
    /// Fruit index in the scene.
    pub id: usize,
    /// Centre in the camera optical frame (m).
    pub center_cam_m: [f64; 3],
    /// Fruit axes in the camera frame as Z-Y-X Euler angles (roll, pitch, yaw; rad).
    pub euler_rad: [f64; 3],
    /// Visible pixels over the pixels it would cover unoccluded on an unbounded image: both
    /// leaves and the image edge hide parts of a fruit.
    pub visible_fraction: f64,
    /// Box of the visible pixels `[x1, y1, x2, y2]`.
    pub bbox_px: [u32; 4],
    /// Visible pixels.
    pub visible_px: usize,
    /// Length along its long axis, stem end to broad end (mm).
    pub length_mm: f64,
    /// Equatorial diameter (mm).
    pub diameter_mm: f64,
}

/// A rendered RGB-D frame.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// RGB8, row-major.
    pub color: Vec<u8>,
    /// Depth along the optical axis (mm), aligned to colour; 0 = no data.
    pub depth_mm: Vec<u16>,
    /// Per pixel: index of the visible fruit + 1, or 0.
    pub fruit_id: Vec<u16>,
    /// Fruits in view.
    pub truth: Vec<FruitTruth>,
}

/// One rendered image row: colour, depth, visible fruit tag, and the tag of every fruit each
/// ray meets ignoring occluders (any order: only counted).
struct Row {
    color: Vec<u8>,
    depth: Vec<u16>,
    ids: Vec<u16>,
    alone: Vec<u16>,
}

/// Renders `scene` from a camera at `cam_to_world` (optical frame), in the classic look.
pub fn render(scene: &Scene, k: &Intrinsics, cam_to_world: &Isometry3<f64>) -> Frame {
    render_with(scene, k, cam_to_world, &Look::classic())
}

/// Renders `scene` from a camera at `cam_to_world` (optical frame) under `look`: its light,
/// surface detail and camera response change the colour only; depth, fruit tags and truth
/// are those of [`render`].
pub fn render_with(
    scene: &Scene,
    k: &Intrinsics,
    cam_to_world: &Isometry3<f64>,
    look: &Look,
) -> Frame {
    let (w, h) = (k.width as usize, k.height as usize);
    // The classic look takes exactly the classic path: its frames stay byte-identical.
    let classic = look.is_classic();
    let lighting = shade::Lighting::new(scene, look);
    let classic_background = look.light == Light::Scene && scene.background == Background::Classic;
    let o = Point3::from(cam_to_world.translation.vector);
    let ray = |u: f64, v: f64| {
        (cam_to_world.rotation * Vector3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0))
            .normalize()
    };
    let fwd = cam_to_world.rotation * Vector3::z();
    // Cull to objects in front of the camera.
    let visible: Vec<&Object> = scene
        .objects
        .iter()
        .filter(|ob| (ob.center - o).dot(&fwd) > -ob.radius)
        .filter(|ob| !matches!(ob.shape, Shape::Fruit(i) if scene.is_harvested(i)))
        .collect();
    // On the shared compute pool, like the detector and the workspace build: the SITL runs
    // beside the companion and its rows must not take every core from it.
    let rows: Vec<Row> = avoharvest::threads::shared().install(|| {
        (0..h)
            .into_par_iter()
            .map(|v| {
                let mut rng =
                    StdRng::seed_from_u64(scene.seed.wrapping_mul(0x9E37_79B9) ^ v as u64);
                let mut color = Vec::with_capacity(w * 3);
                let mut depth = Vec::with_capacity(w);
                let mut ids = Vec::with_capacity(w);
                let mut alone = Vec::with_capacity(w);
                for u in 0..w {
                    let d = ray(u as f64 + 0.5, v as f64 + 0.5);
                    let mut best: Option<(f64, Vector3<f64>, &Object)> = None;
                    // Occlusion truth: every fruit this ray meets, as if nothing were in front of
                    // it (neither leaves nor other fruit).
                    for ob in &visible {
                        if !hit_sphere_bound(&o, &d, &ob.center, ob.radius) {
                            continue;
                        }
                        if let Some((t, n)) = hit_object(ob, &scene.fruits, &o, &d) {
                            if let Shape::Fruit(i) = ob.shape {
                                alone.push(i as u16 + 1);
                            }
                            if best.is_none_or(|b| t < b.0) {
                                best = Some((t, n, ob));
                            }
                        }
                    }
                    let (rgb, z, id) = match best {
                        Some((t, n, ob)) => {
                            let rgb = if classic {
                                let lambert = (-n.dot(&scene.sun)).max(0.0);
                                let l = scene.ambient + (1.0 - scene.ambient) * lambert;
                                let noise = 1.0 + rng.random_range(-0.04..0.04);
                                ob.color.map(|c| (c * l * noise).clamp(0.0, 1.0))
                            } else {
                                lighting.shade(&o, &d, t, &n, ob, &mut rng)
                            };
                            let z = (d * t).dot(&fwd);
                            let id = if let Shape::Fruit(i) = ob.shape {
                                i as u16 + 1
                            } else {
                                0
                            };
                            (rgb, z, id)
                        }
                        None if classic_background => (background(&d, scene.seed), 0.0, 0),
                        None => (lighting.background(&d, scene), 0.0, 0),
                    };
                    for c in rgb {
                        // sRGB-ish gamma for the stored 8-bit image.
                        color.push((c.powf(1.0 / 2.2) * 255.0).round() as u8);
                    }
                    depth.push(depth_model(z, &mut rng));
                    ids.push(id);
                }
                Row {
                    color,
                    depth,
                    ids,
                    alone,
                }
            })
            .collect()
    });
    let mut color = Vec::with_capacity(w * h * 3);
    let mut depth_mm = Vec::with_capacity(w * h);
    let mut fruit_id = Vec::with_capacity(w * h);
    let mut alone = Vec::with_capacity(w * h);
    for r in rows {
        color.extend(r.color);
        depth_mm.extend(r.depth);
        fruit_id.extend(r.ids);
        alone.extend(r.alone);
    }
    if !classic {
        look.camera
            .apply(&mut color, w, h, scene.seed ^ look.seed.rotate_left(29));
    }
    edge_dropouts(&mut depth_mm, w, h, scene.seed);
    let truth = truth(scene, k, cam_to_world, &fruit_id, &alone);
    Frame {
        width: k.width,
        height: k.height,
        color,
        depth_mm,
        fruit_id,
        truth,
    }
}

/// Beyond the canopy: other trees (mottled foliage, no depth: too far) and sky above them.
fn background(d: &Vector3<f64>, seed: u64) -> [f64; 3] {
    classic_background(d, seed).0
}

/// The classic background's colour, and whether it is sky there.
fn classic_background(d: &Vector3<f64>, seed: u64) -> ([f64; 3], bool) {
    // Value noise on a coarse grid of view directions.
    let cell = |x: f64, y: f64| {
        let h = ((x.floor() as i64).wrapping_mul(73_856_093)
            ^ (y.floor() as i64).wrapping_mul(19_349_663)
            ^ seed as i64) as u64;
        (h.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 40) as f64 / (1u64 << 24) as f64
    };
    // Bilinear between cell values, so the foliage is blotchy rather than blocky.
    let smooth = |x: f64, y: f64| {
        let (fx, fy) = (x - x.floor(), y - y.floor());
        let (a, b) = (cell(x, y), cell(x + 1.0, y));
        let (c, e) = (cell(x, y + 1.0), cell(x + 1.0, y + 1.0));
        (a * (1.0 - fx) + b * fx) * (1.0 - fy) + (c * (1.0 - fx) + e * fx) * fy
    };
    let (x, y) = (d.x / d.z.max(0.05) * 9.0, d.y / d.z.max(0.05) * 9.0);
    let n = 0.6 * smooth(x, y) + 0.4 * smooth(x * 3.1, y * 3.1);
    let horizon = -0.35 + 0.1 * cell(x * 0.5, 0.0);
    if d.y / d.z.max(0.05) < horizon {
        ([0.55 + 0.1 * n, 0.65 + 0.1 * n, 0.80], true)
    } else {
        ([0.10 + 0.12 * n, 0.16 + 0.20 * n, 0.06 + 0.06 * n], false)
    }
}

/// D435-like depth: Gaussian noise with sigma = 0.5 mm + 4 mm * z^2 (z in m), nothing under
/// the 0.17 m minimum range or past 6 m, 0.5 % random dropouts.
fn depth_model(z: f64, rng: &mut StdRng) -> u16 {
    if !(0.17..=6.0).contains(&z) || rng.random_bool(0.005) {
        return 0;
    }
    let sigma = 0.0005 + 0.004 * z * z;
    let (u1, u2): (f64, f64) = (rng.random_range(1e-12..1.0), rng.random_range(0.0..1.0));
    let g = (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos();
    ((z + sigma * g) * 1000.0).round().clamp(0.0, 65_535.0) as u16
}

/// Stereo matching fails at depth discontinuities: drop half the pixels next to a jump of
/// more than 3 cm.
fn edge_dropouts(depth: &mut [u16], w: usize, h: usize, seed: u64) {
    let mut rng = StdRng::seed_from_u64(seed ^ 0xED6E);
    let src = depth.to_vec();
    for v in 1..h - 1 {
        for u in 1..w - 1 {
            let i = v * w + u;
            let z = i32::from(src[i]);
            if z == 0 {
                continue;
            }
            let jump = [i - 1, i + 1, i - w, i + w]
                .iter()
                .any(|&j| (i32::from(src[j]) - z).abs() > 30);
            if jump && rng.random_bool(0.5) {
                depth[i] = 0;
            }
        }
    }
}

/// Rays [`outside_silhouette`] casts at most: a frame's worth. A fruit beside the lens
/// projects to a box thousands of pixels wide (its nearest depth near zero), and counting
/// every pixel of it took a camera thread minutes.
const OUTSIDE_RAYS: usize = 1 << 18;

/// Pixels of fruit `i`'s unoccluded silhouette that fall outside the image: the image edge
/// hides them as a leaf would. Rays through the pixel grid extended past the image, cast at
/// the fruit alone, over its bounding sphere's projection; past `max_rays` pixels in that box,
/// every `s`-th pixel each way is cast and counts for `s * s` (an estimate where the exact
/// count would cost more than the frame).
fn outside_silhouette(
    scene: &Scene,
    k: &Intrinsics,
    cam_to_world: &Isometry3<f64>,
    i: usize,
    max_rays: usize,
) -> usize {
    let Some(ob) = scene
        .objects
        .iter()
        .find(|ob| matches!(ob.shape, Shape::Fruit(j) if j == i))
    else {
        return 0;
    };
    let c = cam_to_world.inverse() * ob.center;
    if c.z <= ob.radius {
        return 0; // Around or behind the camera: not a fruit in view.
    }
    let o = Point3::from(cam_to_world.translation.vector);
    let (w, h) = (f64::from(k.width), f64::from(k.height));
    // Bounding sphere -> pixel box (generous: the sphere's nearest depth).
    let zn = c.z - ob.radius;
    let (ru, rv) = (k.fx * ob.radius / zn, k.fy * ob.radius / zn);
    let (cu, cv) = (k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy);
    let (u0, u1) = ((cu - ru * 1.5).floor(), (cu + ru * 1.5).ceil());
    let (v0, v1) = ((cv - rv * 1.5).floor(), (cv + rv * 1.5).ceil());
    if u0 >= 0.0 && v0 >= 0.0 && u1 <= w && v1 <= h {
        return 0;
    }
    let area = (u1 - u0) * (v1 - v0);
    let step = (area / max_rays.max(1) as f64).sqrt().ceil().max(1.0);
    let outside = |u: f64, v: f64| !(0.0..w).contains(&u) || !(0.0..h).contains(&v);
    let hits = |u: f64, v: f64| {
        let d = (cam_to_world.rotation
            * Vector3::new((u + 0.5 - k.cx) / k.fx, (v + 0.5 - k.cy) / k.fy, 1.0))
        .normalize();
        hit_object(ob, &scene.fruits, &o, &d).is_some()
    };
    let (nu, nv) = (((u1 - u0) / step).ceil(), ((v1 - v0) / step).ceil());
    let cast = (0..nv as i64)
        .flat_map(|j| (0..nu as i64).map(move |i| (u0 + i as f64 * step, v0 + j as f64 * step)))
        .filter(|&(u, v)| outside(u, v) && hits(u, v))
        .count();
    cast * (step * step) as usize
}

fn truth(
    scene: &Scene,
    k: &Intrinsics,
    cam_to_world: &Isometry3<f64>,
    ids: &[u16],
    alone: &[u16],
) -> Vec<FruitTruth> {
    // `alone` holds one entry per (pixel, fruit) hit, so a count is that fruit's silhouette.
    let w = k.width as usize;
    let world_to_cam = cam_to_world.inverse();
    scene
        .fruits
        .iter()
        .filter(|f| !scene.is_harvested(f.id))
        .filter_map(|f| {
            let tag = f.id as u16 + 1;
            let mut n = 0;
            let (mut x1, mut y1, mut x2, mut y2) = (u32::MAX, u32::MAX, 0, 0);
            for (i, _) in ids.iter().enumerate().filter(|(_, &id)| id == tag) {
                let (x, y) = ((i % w) as u32, (i / w) as u32);
                n += 1;
                x1 = x1.min(x);
                y1 = y1.min(y);
                x2 = x2.max(x);
                y2 = y2.max(y);
            }
            if n == 0 {
                return None; // Not in the image: no truth to give, nothing to count.
            }
            let unoccluded = alone.iter().filter(|&&a| a == tag).count()
                + outside_silhouette(scene, k, cam_to_world, f.id, OUTSIDE_RAYS);
            let c = world_to_cam * f.center;
            let r = world_to_cam.rotation.to_rotation_matrix() * f.rot;
            let m = r.matrix();
            let euler = [
                m[(2, 1)].atan2(m[(2, 2)]),
                (-m[(2, 0)]).clamp(-1.0, 1.0).asin(),
                m[(1, 0)].atan2(m[(0, 0)]),
            ];
            Some(FruitTruth {
                id: f.id,
                center_cam_m: [c.x, c.y, c.z],
                euler_rad: euler,
                visible_fraction: n as f64 / unoccluded.max(1) as f64,
                bbox_px: [x1, y1, x2 + 1, y2 + 1],
                visible_px: n,
                length_mm: (f.half_top + f.half_bottom) * 1000.0,
                diameter_mm: f.radius * 2000.0,
            })
        })
        .collect()
}

/// A camera pose from position (m) and roll, pitch, yaw (rad) of the optical frame.
pub fn camera_pose(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

#[cfg(test)]
pub(crate) mod tests;
