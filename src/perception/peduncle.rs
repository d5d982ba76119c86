//! The peduncle (stem) above a located fruit, found in the aligned depth image, and the
//! fixer's grasp point on it.
//!
//! The paper assumes the peduncle runs straight up (against gravity) from the fruit centre.
//! Real fruit hang tilted and their stems lean, so the point 100 mm straight up is often
//! 20-30 mm off the stem, more than a jaw tolerates. Here the stem is looked for instead:
//!
//! 1. the depth pixels in the image window that covers a vertical cylinder around the fruit
//!    (radius [`PeduncleSettings::search_radius_m`], from just above the fruit's top to
//!    [`PeduncleSettings::max_height_m`] above its centre) are back-projected, the fruit's own
//!    mask left out, and only the points inside that cylinder kept;
//! 2. a 3D line is fitted by RANSAC with deterministic sampling: point pairs a few
//!    centimetres apart in height, directions within [`PeduncleSettings::max_tilt_deg`] of up.
//!    A hypothesis scores its inliers (within [`PeduncleSettings::inlier_m`]) *minus* the
//!    points in the shell around them (out to [`PeduncleSettings::shell_m`]): a stem has
//!    empty space around it, a leaf (a thin disc, everywhere in a canopy) has its own surface
//!    on both sides of any line drawn on it or along its edge, so leaves lose;
//! 3. least squares (principal axis) on the inliers, twice; the result must have enough
//!    inliers spanning enough height, be thin in *both* cross directions (the points within
//!    the shell, across in the image and in depth: a leaf seen edge-on is a thin strip in
//!    the image but deep, a branch is thin but wider than a stem), lean less than the limit,
//!    and pass near the fruit's top;
//! 4. the camera sees the stem's front surface only, which lies on average `pi/4 r` in front
//!    of its axis (the mean of `sqrt(r^2 - x^2)` over the width); the line is moved back by
//!    that along the viewing ray and evaluated at [`PeduncleSettings::grasp_height_m`] above
//!    the fruit centre, measured along up.
//!
//! Pure: images in, a line out. Camera optical frame, metres. Work and memory are bounded by
//! the window (subsampled to at most [`PeduncleSettings::max_points`] pixels).

use nalgebra::{Matrix3, Point3, SymmetricEigen, Vector3};

use super::detector::Instance;
use super::pose::FruitPose;
use crate::model::camera::Camera;

/// Settings of the peduncle search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeduncleSettings {
    /// Height of the grasp point above the fruit centre, along up (m): the paper's 100 mm.
    pub grasp_height_m: f64,
    /// Radius of the search cylinder around the vertical through the fruit centre (m).
    pub search_radius_m: f64,
    /// Gap above the fruit's estimated top where the search starts (m): its own surface out.
    pub top_margin_m: f64,
    /// Top of the search cylinder above the fruit centre (m).
    pub max_height_m: f64,
    /// RANSAC inlier distance from the line (m).
    pub inlier_m: f64,
    /// Outer radius of the shell around the line that counts against a hypothesis (m).
    pub shell_m: f64,
    /// Fewest inliers for a stem.
    pub min_inliers: usize,
    /// Least height the inliers must span (m).
    pub min_span_m: f64,
    /// Largest angle between the stem and up (deg).
    pub max_tilt_deg: f64,
    /// Largest median distance of the points in the shell from the line, across it in the
    /// image or in depth (m). A stem of radius r gives r/2 across (a branch twice as thick,
    /// or a leaf, more), and about the depth noise in depth.
    pub max_spread_m: f64,
    /// Largest distance of the line from the vertical through the fruit centre, at the
    /// fruit's top (m): the stem grows out of the fruit.
    pub max_top_offset_m: f64,
    /// Stem radius, for the visible-surface correction (m).
    pub stem_radius_m: f64,
    /// Most window pixels looked at; a larger window is subsampled evenly.
    pub max_points: usize,
    /// RANSAC point pairs drawn.
    pub iterations: usize,
}

impl Default for PeduncleSettings {
    fn default() -> Self {
        Self {
            grasp_height_m: 0.10,
            search_radius_m: 0.05,
            top_margin_m: 0.008,
            max_height_m: 0.15,
            inlier_m: 0.005,
            shell_m: 0.015,
            min_inliers: 15,
            min_span_m: 0.02,
            max_tilt_deg: 40.0,
            max_spread_m: 0.0035,
            max_top_offset_m: 0.035,
            stem_radius_m: 0.004,
            max_points: 8000,
            iterations: 600,
        }
    }
}

/// What [`super::fruits::locate`] needs to look for each fruit's stem.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeduncleSearch {
    /// Up (against gravity) in the arm base frame: the robot model's `up` in level hover;
    /// tilted by the vehicle's attitude when it is not level.
    pub up_arm: Vector3<f64>,
    /// The search's settings.
    pub settings: PeduncleSettings,
}

/// Why no peduncle came out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PeduncleError {
    /// The image sizes do not match the intrinsics.
    #[error("depth or mask has {got} pixels, the intrinsics say {want}")]
    SizeMismatch {
        /// Pixels given.
        got: usize,
        /// Pixels expected.
        want: usize,
    },
    /// The up direction is zero or not finite.
    #[error("no up direction")]
    NoUp,
    /// Too few depth points in the search cylinder.
    #[error("only {0} depth points above the fruit")]
    TooFewPoints(usize),
    /// No near-vertical line with enough support.
    #[error("no stem line: best has {inliers} inliers over {span_mm:.0} mm")]
    NoLine {
        /// Inliers of the best line.
        inliers: usize,
        /// Height they span (mm).
        span_mm: f64,
    },
    /// The best line's points are spread like a surface (a leaf) or a branch, not a stem.
    #[error(
        "the line's points spread {across_mm:.1} mm across and {depth_mm:.1} mm in depth: \
         a surface or a branch, not a stem"
    )]
    NotThin {
        /// Median distance from the line across it in the image (mm).
        across_mm: f64,
        /// Median distance from the line in depth (mm).
        depth_mm: f64,
    },
    /// The line passes too far from the fruit's top to be its stem.
    #[error("the line passes {offset_mm:.0} mm from the fruit's top")]
    FarFromTop {
        /// Distance at the fruit's top from the vertical through its centre (mm).
        offset_mm: f64,
    },
}

/// A peduncle seen above a fruit, camera optical frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Peduncle {
    /// The grasp point: on the stem's axis, `grasp_height_m` above the fruit centre (m).
    pub grasp_m: Point3<f64>,
    /// Lowest point of the axis the inliers cover (m).
    pub bottom_m: Point3<f64>,
    /// Highest point of the axis the inliers cover (m).
    pub top_m: Point3<f64>,
    /// Unit direction of the axis, pointing up.
    pub direction: Vector3<f64>,
    /// Points on the line.
    pub inliers: usize,
    /// Points in the search cylinder.
    pub candidates: usize,
}

/// A point in the search cylinder with its height above the fruit centre.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    p: Point3<f64>,
    h: f64,
}

/// SplitMix64: a fixed seed makes the sampling, and so the result, repeatable.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in `0..n` (`n > 0`).
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// Two unit vectors perpendicular to `u` and to each other.
fn cross_basis(u: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if u.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = u.cross(&helper).normalize();
    (e1, u.cross(&e1))
}

/// Distance of `p` from the line through `o` along unit `d`.
fn line_distance(p: &Point3<f64>, o: &Point3<f64>, d: &Vector3<f64>) -> f64 {
    (p - o).cross(d).norm()
}

/// Height of the fruit's top above its centre: the pose box's support along up.
/// The grasp point where no stem is seen, from the fruit's own shape (camera optical frame,
/// m): the paper's rule (`grasp_height_m` straight up from the centre) moved to the vertical
/// through the fruit's stem end. A hanging fruit is tilted (up to ~25 deg in the orchard), so
/// its stem end, and the peduncle growing out of it, are off the vertical through its centre
/// by up to half its length times the tilt's sine: 20-30 mm, more than the jaw forgives. The
/// long axis is the pose's principal axis of largest extent, turned up; the stem end lies
/// half that extent along it. A fruit too round to show an axis (longest extent under
/// [`SHAPE_MIN_ELONGATION`] times the next) or leaning more than [`SHAPE_MAX_TILT_DEG`] keeps
/// the paper's point.
pub fn shape_grasp(pose: &FruitPose, up: &Vector3<f64>, s: &PeduncleSettings) -> Point3<f64> {
    let c = pose.center_m;
    let Some(up) = up.try_normalize(1e-9) else {
        return c;
    };
    let straight_up = c + up * s.grasp_height_m;
    let mut order = [0, 1, 2];
    order.sort_by(|&i, &j| pose.extents_m[j].total_cmp(&pose.extents_m[i]));
    let (long, next) = (pose.extents_m[order[0]], pose.extents_m[order[1]]);
    let mut axis: Vector3<f64> = pose.axes.matrix().column(order[0]).into_owned();
    if axis.dot(&up) < 0.0 {
        axis = -axis;
    }
    if long < SHAPE_MIN_ELONGATION * next || axis.dot(&up) < SHAPE_MAX_TILT_DEG.to_radians().cos() {
        return straight_up;
    }
    let stem_end = c + axis * (long / 2.0);
    stem_end + up * (s.grasp_height_m - (stem_end - c).dot(&up))
}

/// See [`shape_grasp`]: the orchard's fruit are 1.35-1.6 times as long as wide.
pub const SHAPE_MIN_ELONGATION: f64 = 1.15;
/// See [`shape_grasp`].
pub const SHAPE_MAX_TILT_DEG: f64 = 40.0;

fn fruit_top(pose: &FruitPose, up: &Vector3<f64>) -> f64 {
    (0..3)
        .map(|i| pose.axes.matrix().column(i).dot(up).abs() * pose.extents_m[i] / 2.0)
        .sum()
}

/// Pixel window `[u0, v0, u1, v1)` covering the search cylinder; the whole image when part of
/// it is at or behind the camera.
fn window(camera: &Camera, corners: &[Point3<f64>]) -> [usize; 4] {
    let k = &camera.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let mut b = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for c in corners {
        let Some((u, v)) = camera.project(c).filter(|_| c.z > 1e-3) else {
            return [0, 0, w, h];
        };
        b = [b[0].min(u), b[1].min(v), b[2].max(u), b[3].max(v)];
    }
    // Saturating float-to-int casts: NaN and out-of-range values land on the image bounds.
    let clamp = |x: f64, n: usize| (x.max(0.0) as usize).min(n);
    [
        clamp(b[0].floor(), w),
        clamp(b[1].floor(), h),
        clamp(b[2].ceil() + 1.0, w),
        clamp(b[3].ceil() + 1.0, h),
    ]
}

/// Principal axis through `pts`: centroid and unit direction (oriented towards `up`).
fn principal_line(pts: &[Point3<f64>], up: &Vector3<f64>) -> Option<(Point3<f64>, Vector3<f64>)> {
    if pts.len() < 2 {
        return None;
    }
    let n = pts.len() as f64;
    let m = Point3::from(pts.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n);
    let cov = pts.iter().fold(Matrix3::zeros(), |a, p| {
        let d = p - m;
        a + d * d.transpose()
    }) / n;
    let eig = SymmetricEigen::new(cov);
    let (i, _) = eig.eigenvalues.argmax();
    let d = eig
        .eigenvectors
        .column(i)
        .into_owned()
        .try_normalize(1e-12)?;
    Some((m, if d.dot(up) < 0.0 { -d } else { d }))
}

/// Median of `v` (reordered), 0 when empty.
fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    *v.select_nth_unstable_by(mid, f64::total_cmp).1
}

/// Median distances of `pts` from the line through `o` along unit `d`, across the line in the
/// image (`[0]`) and in depth (`[1]`, along the viewing ray). Medians, so that a leaf
/// touching a stem does not make it look thick, while a surface through the line does.
fn cross_spread(pts: &[Point3<f64>], o: &Point3<f64>, d: &Vector3<f64>) -> [f64; 2] {
    let ray = o.coords.normalize();
    let Some(depth) = (ray - d * ray.dot(d)).try_normalize(1e-9) else {
        return [f64::INFINITY; 2];
    };
    let across = d.cross(&depth);
    let (mut a, mut b): (Vec<f64>, Vec<f64>) = pts
        .iter()
        .map(|p| ((p - o).dot(&across).abs(), (p - o).dot(&depth).abs()))
        .unzip();
    [median(&mut a), median(&mut b)]
}

/// The stem above a fruit. `depth` is the aligned depth image (`depth_scale` m per unit) of
/// the camera's intrinsics size; `pose` the fruit's pose from [`super::pose::estimate`];
/// `mask` its instance mask when there is one (its pixels are the fruit, never the stem);
/// `up` the direction against gravity in the camera frame (any length).
pub fn estimate(
    depth: &[u16],
    depth_scale: f64,
    camera: &Camera,
    pose: &FruitPose,
    mask: Option<&[bool]>,
    up: &Vector3<f64>,
    s: &PeduncleSettings,
) -> Result<Peduncle, PeduncleError> {
    let k = &camera.intrinsics;
    let want = k.width as usize * k.height as usize;
    let got = depth.len().min(mask.map_or(want, <[bool]>::len));
    if depth.len() != want || mask.is_some_and(|m| m.len() != want) {
        return Err(PeduncleError::SizeMismatch { got, want });
    }
    let up = up
        .try_normalize(1e-9)
        .filter(|u| u.iter().all(|x| x.is_finite()))
        .ok_or(PeduncleError::NoUp)?;
    let c = pose.center_m;
    let top = fruit_top(pose, &up);
    let (h_lo, h_hi) = (top + s.top_margin_m, s.max_height_m);
    let r = s.search_radius_m;
    let (e1, e2) = cross_basis(&up);
    let corners: Vec<Point3<f64>> = [h_lo, h_hi]
        .iter()
        .flat_map(|&h| {
            [(-r, -r), (-r, r), (r, -r), (r, r)].map(|(a, b)| c + up * h + e1 * a + e2 * b)
        })
        .collect();
    let [u0, v0, u1, v1] = window(camera, &corners);
    let area = (u1.saturating_sub(u0)) * (v1.saturating_sub(v0));
    // Even subsampling keeps the work bounded however close the fruit is.
    let stride = ((area as f64 / s.max_points.max(1) as f64).sqrt().ceil() as usize).max(1);
    let w = k.width as usize;
    let [zmin, zmax] = camera.depth_range_m;
    let mut pts = Vec::with_capacity(area.div_ceil(stride * stride) + w);
    for v in (v0..v1).step_by(stride) {
        for u in (u0..u1).step_by(stride) {
            let i = v * w + u;
            if depth[i] == 0 || mask.is_some_and(|m| m[i]) {
                continue;
            }
            let z = f64::from(depth[i]) * depth_scale;
            if !(zmin..=zmax).contains(&z) {
                continue;
            }
            let p = camera.deproject(u as f64, v as f64, z);
            let rel = p - c;
            let h = rel.dot(&up);
            if (h_lo..=h_hi).contains(&h) && (rel - up * h).norm() <= r {
                pts.push(Candidate { p, h });
            }
        }
    }
    let candidates = pts.len();
    if candidates < s.min_inliers.max(2) {
        return Err(PeduncleError::TooFewPoints(candidates));
    }
    pts.sort_by(|a, b| a.h.total_cmp(&b.h));

    // RANSAC. The second point of a pair is drawn a few centimetres above the first, so the
    // pair defines a direction well and is often on the same (near-vertical) stem.
    let cos_tilt = s.max_tilt_deg.to_radians().cos();
    // The point of the line through `o` along `d` at height `h` above the fruit centre
    // (callers keep d . up >= cos_tilt > 0), and its distance from the vertical through the
    // centre at the fruit's top.
    let at =
        |o: &Point3<f64>, d: &Vector3<f64>, h: f64| o + d * ((h - (o - c).dot(&up)) / d.dot(&up));
    let top_offset = |o: &Point3<f64>, d: &Vector3<f64>| {
        let rel = at(o, d, top) - c;
        (rel - up * rel.dot(&up)).norm()
    };
    let (pair_lo, pair_hi) = (s.min_span_m / 2.0, s.min_span_m * 3.0);
    let score = |o: &Point3<f64>, d: &Vector3<f64>| {
        pts.iter().fold(0i64, |acc, q| {
            let dist = line_distance(&q.p, o, d);
            acc + if dist <= s.inlier_m {
                1
            } else {
                -i64::from(dist <= s.shell_m)
            }
        })
    };
    let mut rng = SplitMix(0x005E_ED0F_57E4);
    let mut best: Option<(i64, Point3<f64>, Vector3<f64>)> = None;
    for _ in 0..s.iterations {
        let a = pts[rng.below(candidates)];
        let lo = pts.partition_point(|q| q.h < a.h + pair_lo);
        let hi = pts.partition_point(|q| q.h <= a.h + pair_hi);
        if hi <= lo {
            continue;
        }
        let b = pts[lo + rng.below(hi - lo)];
        let Some(d) = (b.p - a.p).try_normalize(1e-9) else {
            continue;
        };
        // Lines that do not come out of this fruit never compete: a neighbour's stem through
        // the cylinder may have more points than this fruit's own, partly hidden one.
        if d.dot(&up) < cos_tilt || top_offset(&a.p, &d) > s.max_top_offset_m {
            continue;
        }
        let sc = score(&a.p, &d);
        if best.is_none_or(|(bs, _, _)| sc > bs) {
            best = Some((sc, a.p, d));
        }
    }
    let no_line = PeduncleError::NoLine {
        inliers: 0,
        span_mm: 0.0,
    };
    let (_, mut o, mut d) = best.ok_or(no_line.clone())?;

    // Least squares on the inliers, re-selected once with the refined line.
    let near = |o: &Point3<f64>, d: &Vector3<f64>, tol: f64| -> Vec<Candidate> {
        pts.iter()
            .filter(|q| line_distance(&q.p, o, d) <= tol)
            .copied()
            .collect()
    };
    for _ in 0..2 {
        let p: Vec<Point3<f64>> = near(&o, &d, s.inlier_m).iter().map(|q| q.p).collect();
        (o, d) = principal_line(&p, &up).ok_or(no_line.clone())?;
    }
    let inliers = near(&o, &d, s.inlier_m);
    let (h_min, h_max) = inliers
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), q| {
            (a.min(q.h), b.max(q.h))
        });
    let span = h_max - h_min;
    if inliers.len() < s.min_inliers || span < s.min_span_m || d.dot(&up) < cos_tilt {
        return Err(PeduncleError::NoLine {
            inliers: inliers.len(),
            span_mm: span.max(0.0) * 1e3,
        });
    }
    // Thin in both cross directions: everything in the shell, over the inliers' height.
    let shell: Vec<Point3<f64>> = near(&o, &d, s.shell_m)
        .iter()
        .filter(|q| (h_min..=h_max).contains(&q.h))
        .map(|q| q.p)
        .collect();
    let [across, deep] = cross_spread(&shell, &o, &d);
    if across.max(deep) > s.max_spread_m {
        return Err(PeduncleError::NotThin {
            across_mm: across * 1e3,
            depth_mm: deep * 1e3,
        });
    }
    // Visible-surface correction: back along the viewing ray, across the axis.
    let ray = o.coords.normalize();
    if let Some(back) = (ray - d * ray.dot(&d)).try_normalize(1e-9) {
        o += back * (std::f64::consts::FRAC_PI_4 * s.stem_radius_m);
    }
    let offset = top_offset(&o, &d);
    if offset > s.max_top_offset_m {
        return Err(PeduncleError::FarFromTop {
            offset_mm: offset * 1e3,
        });
    }
    Ok(Peduncle {
        grasp_m: at(&o, &d, s.grasp_height_m),
        bottom_m: at(&o, &d, h_min),
        top_m: at(&o, &d, h_max),
        direction: d,
        inliers: inliers.len(),
        candidates,
    })
}

/// The stem of a located fruit, from what [`super::fruits::locate`] has: its detector
/// instance (the mask), the depth image, the camera (its `cam_to_arm` turns up into the
/// camera frame) and the fruit's pose.
pub fn for_instance(
    instance: &Instance,
    depth: &[u16],
    depth_scale: f64,
    camera: &Camera,
    pose: &FruitPose,
    search: &PeduncleSearch,
) -> Result<Peduncle, PeduncleError> {
    let up = camera.cam_to_arm.inverse_transform_vector(&search.up_arm);
    estimate(
        depth,
        depth_scale,
        camera,
        pose,
        Some(&instance.mask),
        &up,
        &search.settings,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::camera::Intrinsics;
    use crate::perception::pose::{self, PoseSettings, Roi};
    use nalgebra::IsometryMatrix3;

    fn camera() -> Camera {
        Camera {
            intrinsics: Intrinsics {
                width: 640,
                height: 480,
                fx: 615.0,
                fy: 615.0,
                cx: 320.0,
                cy: 240.0,
            },
            depth_range_m: [0.17, 2.0],
            cam_to_arm: IsometryMatrix3::identity(),
        }
    }

    /// Camera y points down: up is -y.
    const UP: Vector3<f64> = Vector3::new(0.0, -1.0, 0.0);

    enum Shape {
        /// The fruit: centre, radius.
        Sphere(Point3<f64>, f64),
        /// A stem: axis ends, radius.
        Cylinder(Point3<f64>, Point3<f64>, f64),
        /// A leaf: centre, in-plane half axes.
        Disc(Point3<f64>, Vector3<f64>, Vector3<f64>),
    }

    /// Distance along the unit ray `d` from the camera to `s`, if it hits.
    fn hit(s: &Shape, d: &Vector3<f64>) -> Option<f64> {
        let t = match s {
            Shape::Sphere(c, r) => {
                let tc = d.dot(&c.coords);
                let disc = tc * tc - (c.coords.norm_squared() - r * r);
                (disc >= 0.0).then(|| tc - disc.sqrt())?
            }
            Shape::Cylinder(a, b, r) => {
                let (w, len) = ((b - a).normalize(), (b - a).norm());
                let m = -a.coords;
                let dp = d - w * d.dot(&w);
                let mp = m - w * m.dot(&w);
                let (qa, qb, qc) = (dp.dot(&dp), 2.0 * dp.dot(&mp), mp.dot(&mp) - r * r);
                let disc = qb * qb - 4.0 * qa * qc;
                let t = (disc >= 0.0).then(|| (-qb - disc.sqrt()) / (2.0 * qa))?;
                (0.0..=len)
                    .contains(&(d * t - a.coords).dot(&w))
                    .then_some(t)?
            }
            Shape::Disc(c, a, b) => {
                let n = a.cross(b).normalize();
                let t = c.coords.dot(&n) / d.dot(&n);
                let q = d * t - c.coords;
                let (x, y) = (q.dot(a) / a.norm_squared(), q.dot(b) / b.norm_squared());
                (x * x + y * y <= 1.0).then_some(t)?
            }
        };
        (t > 0.0).then_some(t)
    }

    /// Ray casts `shapes` (the first is the fruit) into depth (mm) and the fruit's mask.
    fn render(shapes: &[Shape]) -> (Vec<u16>, Vec<bool>) {
        let k = camera().intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let (mut depth, mut mask) = (vec![0u16; w * h], vec![false; w * h]);
        for v in 0..h {
            for u in 0..w {
                let d = camera()
                    .deproject(u as f64, v as f64, 1.0)
                    .coords
                    .normalize();
                let nearest = shapes
                    .iter()
                    .enumerate()
                    .filter_map(|(i, s)| hit(s, &d).map(|t| (i, t)))
                    .min_by(|a, b| a.1.total_cmp(&b.1));
                if let Some((i, t)) = nearest {
                    depth[v * w + u] = ((d * t).z * 1000.0).round() as u16;
                    mask[v * w + u] = i == 0;
                }
            }
        }
        (depth, mask)
    }

    const R: f64 = 0.035;

    fn fruit() -> (Point3<f64>, Shape) {
        let c = Point3::new(0.02, 0.03, 0.45);
        (c, Shape::Sphere(c, R))
    }

    /// The fruit's pose as the pose stage estimates it from the rendered mask.
    fn run(shapes: &[Shape]) -> Result<Peduncle, PeduncleError> {
        let (depth, mask) = render(shapes);
        let cam = camera();
        let p = pose::estimate(
            &mask,
            &depth,
            0.001,
            &cam.intrinsics,
            Roi::default(),
            &PoseSettings::default(),
        )
        .unwrap();
        estimate(
            &depth,
            0.001,
            &cam,
            &p,
            Some(&mask),
            &UP,
            &PeduncleSettings::default(),
        )
    }

    /// Where the stem `a -> b` is 100 mm above the fruit centre `c`.
    fn truth(c: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> Point3<f64> {
        let d = b - a;
        a + d * ((0.10 - (a - c).dot(&UP)) / d.dot(&UP))
    }

    fn check_stem(top_offset: Vector3<f64>, lean: Vector3<f64>) {
        let (c, f) = fruit();
        let a = c + top_offset;
        let b = a + Vector3::new(0.0, -0.12, 0.0) + lean;
        let p = run(&[f, Shape::Cylinder(a, b, 0.004)]).unwrap();
        let err = (p.grasp_m - truth(&c, &a, &b)).norm();
        eprintln!(
            "grasp error {:.2} mm, {} inliers of {}",
            err * 1e3,
            p.inliers,
            p.candidates
        );
        assert!(err < 0.003, "{err} m off: {p:?}");
        assert!(p.direction.dot(&(b - a).normalize()) > 0.999);
    }

    #[test]
    fn a_vertical_stem_above_a_fruit() {
        check_stem(Vector3::new(0.0, -R, 0.0), Vector3::zeros());
    }

    #[test]
    fn a_tilted_fruit_with_a_leaning_stem() {
        // Stem end off to the side and back (a fruit tilted ~25 deg); the stem leans 3 cm
        // sideways and 2 cm towards the camera over its 12 cm.
        check_stem(
            Vector3::new(0.015, -0.032, 0.006),
            Vector3::new(-0.03, 0.0, -0.02),
        );
    }

    #[test]
    fn a_stem_in_front_of_a_leaf_is_still_found() {
        let (c, f) = fruit();
        let a = c + Vector3::new(0.0, -R, 0.0);
        let b = a + Vector3::new(0.01, -0.12, 0.0);
        // A leaf facing the camera 3 cm behind the stem, filling much of the search window.
        let leaf = Shape::Disc(
            a + Vector3::new(0.0, -0.06, 0.03),
            Vector3::new(0.07, 0.0, 0.0),
            Vector3::new(0.0, 0.03, 0.01),
        );
        let p = run(&[f, Shape::Cylinder(a, b, 0.004), leaf]).unwrap();
        let err = (p.grasp_m - truth(&c, &a, &b)).norm();
        assert!(err < 0.003, "{err} m off: {p:?}");
    }

    #[test]
    fn no_stem_is_an_error() {
        let (_, f) = fruit();
        assert_eq!(run(&[f]), Err(PeduncleError::TooFewPoints(0)));
    }

    #[test]
    fn a_leaf_above_the_fruit_is_not_a_stem() {
        let c = fruit().0;
        // Leaves through the search cylinder: facing the camera, one whose vertical edge runs
        // up the cylinder's middle, nearly edge-on (a narrow strip in the image, spread in
        // depth) and oblique; never a line.
        for (dx, a, b) in [
            (
                0.0,
                Vector3::new(0.06, 0.0, 0.0),
                Vector3::new(0.0, 0.025, 0.0),
            ),
            (
                0.03,
                Vector3::new(0.0, 0.06, 0.0),
                Vector3::new(0.03, 0.0, 0.0),
            ),
            (
                0.0,
                Vector3::new(0.016, 0.0, 0.058),
                Vector3::new(0.0, 0.025, 0.0),
            ),
            (
                0.0,
                Vector3::new(0.04, 0.0, 0.04),
                Vector3::new(0.0, 0.025, 0.01),
            ),
        ] {
            let leaf = Shape::Disc(c + Vector3::new(dx, -0.09, 0.0), a, b);
            let e = run(&[fruit().1, leaf]).unwrap_err();
            eprintln!("{e}");
            assert!(
                matches!(
                    e,
                    PeduncleError::NotThin { .. } | PeduncleError::NoLine { .. }
                ),
                "{e}"
            );
        }
    }

    #[test]
    fn a_stem_beside_the_fruit_is_not_its_own() {
        // A neighbour's stem leaning into the search cylinder from 80 mm to the side: it
        // would meet the fruit's top 60 mm off.
        let (c, f) = fruit();
        let a = c + Vector3::new(0.06, -0.04, 0.0);
        let b = a + Vector3::new(-0.03, -0.12, 0.0);
        let e = run(&[f, Shape::Cylinder(a, b, 0.004)]).unwrap_err();
        assert!(matches!(e, PeduncleError::FarFromTop { .. }), "{e}");
    }

    #[test]
    fn bad_inputs_are_errors_not_panics() {
        let (c, f) = fruit();
        let stem = Shape::Cylinder(c - Vector3::y() * R, c - Vector3::y() * 0.16, 0.004);
        let (depth, mask) = render(&[f, stem]);
        let cam = camera();
        let s = PeduncleSettings::default();
        let pose = pose::estimate(
            &mask,
            &depth,
            0.001,
            &cam.intrinsics,
            Roi::default(),
            &PoseSettings::default(),
        )
        .unwrap();
        let call = |depth: &[u16], mask: Option<&[bool]>, pose: &FruitPose, up: Vector3<f64>| {
            estimate(depth, 0.001, &cam, pose, mask, &up, &s)
        };
        assert!(call(&depth, Some(&mask), &pose, UP).is_ok());
        assert!(
            call(&depth, None, &pose, UP).is_ok(),
            "the mask is optional"
        );
        assert!(matches!(
            call(&depth[1..], None, &pose, UP),
            Err(PeduncleError::SizeMismatch { .. })
        ));
        assert!(matches!(
            call(&depth, Some(&mask[..5]), &pose, UP),
            Err(PeduncleError::SizeMismatch { .. })
        ));
        assert_eq!(
            call(&depth, None, &pose, Vector3::zeros()),
            Err(PeduncleError::NoUp)
        );
        assert_eq!(
            call(&depth, None, &pose, Vector3::new(f64::NAN, 0.0, 0.0)),
            Err(PeduncleError::NoUp)
        );
        // Up pointing down: the "stem" would be under the fruit, where there is none.
        assert!(call(&depth, Some(&mask), &pose, -UP).is_err());
        let mut broken = pose.clone();
        broken.center_m = Point3::new(f64::NAN, 0.0, f64::INFINITY);
        assert!(call(&depth, None, &broken, UP).is_err());
        broken.center_m = Point3::new(0.0, 0.0, -0.5);
        assert!(call(&depth, None, &broken, UP).is_err());
        assert!(call(&vec![u16::MAX; depth.len()], None, &pose, UP).is_err());
    }

    /// A fruit pose with its long axis (extent `long`) along `axis`, the others 60 mm.
    fn egg(axis: Vector3<f64>, long: f64) -> FruitPose {
        let a = axis.normalize();
        let b = a.cross(&Vector3::z()).normalize();
        let c = a.cross(&b);
        FruitPose {
            center_m: Point3::new(0.0, 0.0, 0.5),
            centroid_m: Point3::new(0.0, 0.0, 0.47),
            axes: nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[
                b, a, c,
            ])),
            euler_rad: [0.0; 3],
            extents_m: [0.06, long, 0.06],
            points: 500,
            candidates: 500,
            hidden_share: 0.0,
        }
    }

    #[test]
    fn the_shape_rule_moves_the_grasp_point_over_a_tilted_fruits_stem_end() {
        let s = PeduncleSettings::default();
        // Camera optical frame: up is -y.
        let up = -Vector3::y();
        // 90 mm long, its axis given pointing down and 20 deg towards +x: turned up, the stem
        // end leans towards -x.
        let tilt = 20f64.to_radians();
        let axis = Vector3::new(tilt.sin(), tilt.cos(), 0.0);
        let g = shape_grasp(&egg(axis, 0.09), &up, &s);
        // Over the stem end, 45 mm along the axis: sideways by 45 sin(20 deg) = 15.4 mm; at
        // the grasp height above the centre.
        assert!((g.x + 0.045 * tilt.sin()).abs() < 1e-9, "{g:?}");
        assert!((g.y + s.grasp_height_m).abs() < 1e-9, "{g:?}");
        assert!((g.z - 0.5).abs() < 1e-9, "{g:?}");
        // A round fruit shows no axis, and one lying on its side is no hanging fruit: both
        // keep the paper's point straight up.
        let straight = Point3::new(0.0, -s.grasp_height_m, 0.5);
        assert_eq!(shape_grasp(&egg(axis, 0.065), &up, &s), straight);
        let lying = Vector3::new(1.0, 0.2, 0.0);
        assert_eq!(shape_grasp(&egg(lying, 0.09), &up, &s), straight);
    }
}
