//! From an instance mask and the aligned depth image to a fruit pose in the camera frame
//! (paper, Section III-B): masked depth -> 3D points -> histogram filtering on the distance
//! to the camera -> cluster centroid -> oriented bounding box by PCA with deterministic axes
//! -> Euler angles.
//!
//! One improvement over the paper: the camera sees only the front surface, so the centroid
//! of the points lies in front of the fruit's centre. For pixel-sampled points on a convex
//! roughly spherical surface of radius R the offset is 2R/3 along the viewing ray (the mean
//! height of a hemisphere over its projected disc), and R follows from the lateral spread of
//! the points (a disc of radius R has a standard deviation of R/2 along any axis).
//!
//! Pure: images in, poses out. Camera optical frame, metres.

use nalgebra::{Matrix3, Point3, Rotation3, SymmetricEigen, Vector3};

use crate::model::camera::Intrinsics;

/// Settings of the point-cloud filtering.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSettings {
    /// Depth values outside this range are ignored (m).
    pub depth_range_m: [f64; 2],
    /// Histogram bin of the distance to the camera (m).
    pub bin_m: f64,
    /// Largest depth extent a fruit can have (m); the cluster never grows past it.
    pub max_extent_m: f64,
    /// Empty bins tolerated inside a cluster (depth holes, noise).
    pub gap_bins: usize,
    /// A bin holding fewer than this share of the peak bin's points counts as empty. The
    /// slices of a fruit's visible surface hold about as many points each (on a sphere seen
    /// from the front, equal depth slices have equal areas), while what a mask's edge spills
    /// onto a branch or leaf behind is a thin tail that would otherwise join the cluster
    /// across its sparse bins and stretch the fruit's box.
    pub min_bin_share: f64,
    /// Fewest points for a pose.
    pub min_points: usize,
    /// Move the centroid back by the visible-surface bias (see the module docs).
    pub surface_correction: bool,
}

impl Default for PoseSettings {
    fn default() -> Self {
        Self {
            depth_range_m: [0.17, 2.0],
            bin_m: 0.005,
            max_extent_m: 0.12,
            gap_bins: 2,
            min_bin_share: 0.02,
            min_points: 30,
            surface_correction: true,
        }
    }
}

/// Why no pose came out of a detection.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseError {
    /// The image sizes do not match the intrinsics.
    #[error("depth has {got} pixels, the intrinsics say {want}")]
    SizeMismatch {
        /// Pixels given.
        got: usize,
        /// Pixels expected.
        want: usize,
    },
    /// Too few valid depth pixels under the mask.
    #[error("only {0} valid depth points under the mask")]
    TooFewPoints(usize),
}

/// A fruit's pose in the camera frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FruitPose {
    /// Estimated fruit centre (m).
    pub center_m: Point3<f64>,
    /// Centroid of the kept surface points, before the surface correction (m).
    pub centroid_m: Point3<f64>,
    /// Box axes as columns, each the principal axis closest to the camera's x, y, z.
    pub axes: Rotation3<f64>,
    /// Euler angles of `axes`: roll (x), pitch (y), yaw (z), Z-Y-X order (rad).
    pub euler_rad: [f64; 3],
    /// Full box sizes along the axes (m).
    pub extents_m: [f64; 3],
    /// Points kept by the histogram filter.
    pub points: usize,
    /// Points under the mask with valid depth.
    pub candidates: usize,
    /// Share of the mask's outline where something nearer or the picture's border cuts the
    /// fruit (0 seen whole; see [`HIDDEN_BORDER_SHARE`]).
    pub hidden_share: f64,
}

/// The image region a mask lives in (its detection box), `[x1, y1, x2, y2)` in pixels;
/// `None` is the whole image. Work stays inside it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Roi(pub Option<[u32; 4]>);

impl Roi {
    fn bounds(&self, k: &Intrinsics) -> [usize; 4] {
        let [x1, y1, x2, y2] = self.0.unwrap_or([0, 0, k.width, k.height]);
        [
            x1.min(k.width) as usize,
            y1.min(k.height) as usize,
            x2.min(k.width) as usize,
            y2.min(k.height) as usize,
        ]
    }
    fn rows(&self, k: &Intrinsics) -> std::ops::Range<usize> {
        let b = self.bounds(k);
        b[1]..b[3]
    }
    fn cols(&self, k: &Intrinsics) -> std::ops::Range<usize> {
        let b = self.bounds(k);
        b[0]..b[2]
    }
}

/// Back-projects the masked pixels with valid depth. `mask[i]` and `depth[i]` are row-major
/// images of the intrinsics' size; `depth_scale` converts raw units to metres (0.001 for Z16 mm).
pub fn masked_points(
    mask: &[bool],
    depth: &[u16],
    depth_scale: f64,
    k: &Intrinsics,
    roi: Roi,
    range_m: [f64; 2],
) -> Result<Vec<Point3<f64>>, PoseError> {
    let want = (k.width * k.height) as usize;
    if depth.len() != want || mask.len() != want {
        return Err(PoseError::SizeMismatch {
            got: depth.len().min(mask.len()),
            want,
        });
    }
    let w = k.width as usize;
    let mut pts = Vec::new();
    for v in roi.rows(k) {
        for u in roi.cols(k) {
            let i = v * w + u;
            let d = depth[i];
            if !mask[i] || d == 0 {
                continue;
            }
            let z = f64::from(d) * depth_scale;
            if !(range_m[0]..=range_m[1]).contains(&z) {
                continue;
            }
            pts.push(Point3::new(
                (u as f64 - k.cx) / k.fx * z,
                (v as f64 - k.cy) / k.fy * z,
                z,
            ));
        }
    }
    Ok(pts)
}

/// The paper's histogram filter: the densest distance-to-camera bin, grown to both sides
/// while bins hold points (at least `min_bin_share` of the peak's, allowing `gap_bins` bins
/// with fewer) and the extent stays below `max_extent_m`. Returns the kept points.
pub fn histogram_filter(points: &[Point3<f64>], s: &PoseSettings) -> Vec<Point3<f64>> {
    if points.is_empty() {
        return Vec::new();
    }
    let r: Vec<f64> = points.iter().map(|p| p.coords.norm()).collect();
    let lo = r.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = r.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let n = (((hi - lo) / s.bin_m).floor() as usize) + 1;
    let mut hist = vec![0usize; n];
    let bin = |x: f64| (((x - lo) / s.bin_m).floor() as usize).min(n - 1);
    for &x in &r {
        hist[bin(x)] += 1;
    }
    // Peak of the histogram smoothed over three bins, so one noisy bin does not win.
    let smooth = |i: usize| {
        hist[i.saturating_sub(1)..(i + 2).min(n)]
            .iter()
            .sum::<usize>()
    };
    let peak = (0..n)
        .max_by_key(|&i| (smooth(i), std::cmp::Reverse(i)))
        .unwrap_or(0);
    let max_bins = (s.max_extent_m / s.bin_m).ceil() as usize;
    let min_count = ((s.min_bin_share * hist[peak] as f64).ceil() as usize).max(1);
    let (mut a, mut b) = (peak, peak);
    loop {
        let grow = |from: usize, dir: isize| -> Option<usize> {
            (1..=s.gap_bins + 1).find_map(|k| {
                let j = from as isize + dir * k as isize;
                (j >= 0 && (j as usize) < n && hist[j as usize] >= min_count).then_some(j as usize)
            })
        };
        let left = grow(a, -1).filter(|&j| b - j < max_bins);
        let right = grow(b, 1).filter(|&j| j - a < max_bins);
        // Grow towards the fuller side first: the fruit is where the points are.
        match (left, right) {
            (Some(l), Some(rr)) if hist[l] >= hist[rr] => a = l,
            (_, Some(rr)) => b = rr,
            (Some(l), None) => a = l,
            (None, None) => break,
        }
    }
    points
        .iter()
        .zip(&r)
        .filter(|(_, &x)| (a..=b).contains(&bin(x)))
        .map(|(p, _)| *p)
        .collect()
}

/// Orders PCA axes so that column i is the one closest to camera axis i, each pointing to
/// the positive side of its camera axis, and the frame right-handed.
pub fn deterministic_axes(eigvecs: &Matrix3<f64>) -> Rotation3<f64> {
    const PERMS: [[usize; 3]; 6] = [
        [0, 1, 2],
        [0, 2, 1],
        [1, 0, 2],
        [1, 2, 0],
        [2, 0, 1],
        [2, 1, 0],
    ];
    let best = PERMS
        .iter()
        .max_by(|p, q| {
            let score = |p: &[usize; 3]| (0..3).map(|i| eigvecs[(i, p[i])].abs()).sum::<f64>();
            score(p).total_cmp(&score(q))
        })
        .copied()
        .unwrap_or([0, 1, 2]);
    let col = |i: usize| {
        let c = eigvecs.column(best[i]).into_owned();
        if c[i] < 0.0 {
            -c
        } else {
            c
        }
    };
    let x = col(0).normalize();
    // Re-orthogonalise y against x, then z = x cross y: right-handed by construction.
    let y0 = col(1);
    let y = (y0 - x * x.dot(&y0)).normalize();
    let z = x.cross(&y);
    Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]))
}

/// Z-Y-X Euler angles (roll, pitch, yaw) of a rotation.
pub fn euler_zyx(r: &Rotation3<f64>) -> [f64; 3] {
    let m = r.matrix();
    let pitch = (-m[(2, 0)]).clamp(-1.0, 1.0).asin();
    [
        m[(2, 1)].atan2(m[(2, 2)]),
        pitch,
        m[(1, 0)].atan2(m[(0, 0)]),
    ]
}

/// Pose of one fruit from its kept points; `hidden_share` of its outline is cut by something
/// nearer or the picture's border.
pub fn pose_from_points(
    points: &[Point3<f64>],
    candidates: usize,
    hidden_share: f64,
    s: &PoseSettings,
) -> Result<FruitPose, PoseError> {
    if points.len() < s.min_points {
        return Err(PoseError::TooFewPoints(points.len()));
    }
    let n = points.len() as f64;
    let centroid = Point3::from(points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n);
    let cov = points.iter().fold(Matrix3::zeros(), |a, p| {
        let d = p - centroid;
        a + d * d.transpose()
    }) / n;
    let eig = SymmetricEigen::new(cov);
    let axes = deterministic_axes(&eig.eigenvectors);
    // Extents along the chosen axes.
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in points {
        let d = axes.inverse() * (p - centroid);
        for i in 0..3 {
            lo[i] = lo[i].min(d[i]);
            hi[i] = hi[i].max(d[i]);
        }
    }
    let extents_m = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    let center = if s.surface_correction {
        // Lateral spread around the viewing ray gives the radius (std = R/2 on a disc).
        let ray = centroid.coords.normalize();
        let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
        let e1 = ray.cross(&Vector3::y()).normalize();
        let e2 = ray.cross(&e1);
        for p in points {
            let d = p - centroid;
            let (a, b) = (d.dot(&e1), d.dot(&e2));
            sxx += a * a;
            syy += b * b;
            sxy += a * b;
        }
        let (sxx, syy, sxy) = (sxx / n, syy / n, sxy / n);
        // Smaller eigenvalue of the 2x2 lateral covariance: the fruit's short (depth-like) radius.
        let tr = sxx + syy;
        let det = sxx * syy - sxy * sxy;
        let lmin = (tr / 2.0 - ((tr * tr / 4.0 - det).max(0.0)).sqrt()).max(0.0);
        let radius = 2.0 * lmin.sqrt();
        let spread = centroid + ray * (2.0 / 3.0 * radius);
        // When part of the fruit is hidden the lateral spread shrinks and underestimates the
        // radius, and the centroid slides towards the visible part; a sphere fitted to the
        // surface still finds the centre then. (On a whole egg the spread is the better guess:
        // the sphere's radius is a compromise between the egg's short and long radii.)
        match sphere_fit(points) {
            Some((c, r))
                if hidden_share > HIDDEN_BORDER_SHARE
                    && (0.02..=0.07).contains(&r)
                    && (c - centroid).dot(&ray) > 0.0 =>
            {
                c
            }
            _ => spread,
        }
    } else {
        centroid
    };
    Ok(FruitPose {
        center_m: center,
        centroid_m: centroid,
        euler_rad: euler_zyx(&axes),
        axes,
        extents_m,
        points: points.len(),
        candidates,
        hidden_share,
    })
}

/// Least-squares sphere through points (algebraic fit: x^2 + y^2 + z^2 + D x + E y + F z + G
/// = 0): centre and radius, or `None` when degenerate.
pub fn sphere_fit(points: &[Point3<f64>]) -> Option<(Point3<f64>, f64)> {
    if points.len() < 4 {
        return None;
    }
    // Centre the data for conditioning.
    let n = points.len() as f64;
    let m = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let mut ata = nalgebra::Matrix4::<f64>::zeros();
    let mut atb = nalgebra::Vector4::<f64>::zeros();
    for p in points {
        let d = p.coords - m;
        let row = nalgebra::Vector4::new(d.x, d.y, d.z, 1.0);
        ata += row * row.transpose();
        atb += row * -d.norm_squared();
    }
    let sol = ata.lu().solve(&atb)?;
    let c = Vector3::new(-sol[0] / 2.0, -sol[1] / 2.0, -sol[2] / 2.0);
    let r2 = c.norm_squared() - sol[3];
    (r2 > 0.0).then(|| (Point3::from(c + m), r2.sqrt()))
}

/// Share of a mask's border that must be hidden (see [`hidden_border_share`]) for the fruit
/// to count as partly hidden. On the robustness suite's hidden-fruit and cluster frames (40 of
/// base seed 777, with [`OCCLUDER_SEARCH_PX`]), 0.15 put the centre of fruit 20-80 % visible
/// about 1.4 mm nearer the truth (median) than 0.25 does, but that of fruit over 80 % visible
/// farther (p90 10.7 mm against 9.5; against the search's absence, 29 fruit worse and 11
/// better, where 0.25 makes 11 worse and 15 better).
pub const HIDDEN_BORDER_SHARE: f64 = 0.25;
/// Depth step (raw units, mm for Z16) that makes a neighbour "in front".
const IN_FRONT_MM: i32 = 20;
/// How far either side of a border pixel, across the border (px), an occluder is looked for:
/// a segmentation mask's soft edge spills a few pixels onto what hides the fruit.
const OCCLUDER_SEARCH_PX: i64 = 4;

/// Share of the mask's border pixels where the fruit is cut: the outside neighbour is the
/// image edge or valid depth clearly nearer than the pixel, or, within
/// [`OCCLUDER_SEARCH_PX`] across the border, depth clearly nearer than the fruit's `front`
/// (its nearest kept point, raw units), where the mask spilled onto the occluder and the
/// first test sees the occluder on both sides. How much of its outline an occluder (or the
/// frame) makes.
fn hidden_border_share(mask: &[bool], depth: &[u16], k: &Intrinsics, roi: Roi, front: i32) -> f64 {
    let (w, h) = (k.width as i64, k.height as i64);
    let at = |x: i64, y: i64| (x >= 0 && y >= 0 && x < w && y < h).then(|| (y * w + x) as usize);
    let nearer = |j: usize, than: i32| {
        let d = i32::from(depth[j]);
        d > 0 && than > 0 && d < than - IN_FRONT_MM
    };
    let (mut border, mut hidden) = (0usize, 0usize);
    for v in roi.rows(k) {
        for u in roi.cols(k) {
            let i = v * w as usize + u;
            if !mask[i] {
                continue;
            }
            let (mut is_border, mut is_hidden) = (false, false);
            for (du, dv) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                let (x, y) = (u as i64 + du, v as i64 + dv);
                let Some(j) = at(x, y) else {
                    is_border = true;
                    is_hidden = true;
                    continue;
                };
                if mask[j] {
                    continue;
                }
                is_border = true;
                is_hidden |= nearer(j, i32::from(depth[i]))
                    || (-OCCLUDER_SEARCH_PX..=OCCLUDER_SEARCH_PX).any(|s| {
                        at(u as i64 + du * s, v as i64 + dv * s).is_some_and(|j| nearer(j, front))
                    });
            }
            border += usize::from(is_border);
            hidden += usize::from(is_hidden);
        }
    }
    if border == 0 {
        0.0
    } else {
        hidden as f64 / border as f64
    }
}

/// The whole chain for one detection (`roi`: its box, to keep the work inside it).
pub fn estimate(
    mask: &[bool],
    depth: &[u16],
    depth_scale: f64,
    k: &Intrinsics,
    roi: Roi,
    s: &PoseSettings,
) -> Result<FruitPose, PoseError> {
    let pts = masked_points(mask, depth, depth_scale, k, roi, s.depth_range_m)?;
    let kept = histogram_filter(&pts, s);
    // The fruit's nearest kept point (raw units; 0 without points, which turns the search off).
    let front = kept
        .iter()
        .map(|p| (p.z / depth_scale).round() as i32)
        .min()
        .unwrap_or(0);
    let hidden = hidden_border_share(mask, depth, k, roi, front);
    pose_from_points(&kept, pts.len(), hidden, s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn k() -> Intrinsics {
        Intrinsics {
            width: 640,
            height: 480,
            fx: 615.0,
            fy: 615.0,
            cx: 320.0,
            cy: 240.0,
        }
    }

    /// Renders an ellipsoid (semi-axes `abc`, rotated by `rot`, centred at `c`) in front of a
    /// wall at `wall_z`; the mask covers the fruit's silhouette dilated by `leak` pixels, so
    /// some wall pixels leak in, as a real segmentation mask's edge does.
    fn scene(
        c: Vector3<f64>,
        abc: [f64; 3],
        rot: Rotation3<f64>,
        wall_z: f64,
        leak: i64,
    ) -> (Vec<bool>, Vec<u16>) {
        let k = k();
        let (w, h) = (k.width as usize, k.height as usize);
        let mut depth = vec![(wall_z * 1000.0) as u16; w * h];
        let mut hit = vec![false; w * h];
        let inv = rot.inverse();
        let s = Vector3::new(1.0 / abc[0], 1.0 / abc[1], 1.0 / abc[2]);
        for v in 0..h {
            for u in 0..w {
                let d = Vector3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0)
                    .normalize();
                // Ray-ellipsoid: scale into the unit sphere.
                let o = (inv * -c).component_mul(&s);
                let dd = (inv * d).component_mul(&s);
                let (a, b, cc) = (dd.dot(&dd), 2.0 * o.dot(&dd), o.dot(&o) - 1.0);
                let disc = b * b - 4.0 * a * cc;
                if disc >= 0.0 {
                    let t = (-b - disc.sqrt()) / (2.0 * a);
                    let z = (d * t).z;
                    depth[v * w + u] = (z * 1000.0).round() as u16;
                    hit[v * w + u] = true;
                }
            }
        }
        (dilate(&hit, leak), depth)
    }

    /// `hit` grown by `leak` pixels in every direction (a square of side 2 `leak` + 1).
    fn dilate(hit: &[bool], leak: i64) -> Vec<bool> {
        let k = k();
        let (w, h) = (k.width as usize, k.height as usize);
        let mut mask = vec![false; w * h];
        for v in 0..h as i64 {
            for u in 0..w as i64 {
                let near = (-leak..=leak).any(|dv| {
                    (-leak..=leak).any(|du| {
                        let (uu, vv) = (u + du, v + dv);
                        uu >= 0
                            && vv >= 0
                            && uu < w as i64
                            && vv < h as i64
                            && hit[vv as usize * w + uu as usize]
                    })
                });
                mask[v as usize * w + u as usize] = near;
            }
        }
        mask
    }

    #[test]
    fn wall_leaks_are_filtered_and_the_centre_is_corrected() {
        let c = Vector3::new(0.03, -0.02, 0.32);
        let (mask, depth) = scene(c, [0.034, 0.048, 0.034], Rotation3::identity(), 0.60, 3);
        let s = PoseSettings::default();
        let p = estimate(&mask, &depth, 0.001, &k(), Roi::default(), &s).unwrap();
        assert!(p.candidates > p.points, "the wall leak should be cut");
        assert_eq!(p.hidden_share, 0.0, "a wall behind hides nothing");
        let err = (p.center_m.coords - c).norm();
        let raw = (p.centroid_m.coords - c).norm();
        eprintln!(
            "centre error {:.1} mm corrected, {:.1} mm uncorrected",
            err * 1e3,
            raw * 1e3
        );
        assert!(err < 0.004, "corrected centre off by {err} m");
        assert!(
            raw > 0.015,
            "the surface centroid should be biased forward ({raw} m)"
        );
        // Long axis is vertical (camera y): the y extent is the largest.
        assert!(
            p.extents_m[1] > p.extents_m[0] && p.extents_m[1] > 0.08,
            "{:?}",
            p.extents_m
        );
    }

    /// Points along the viewing axis at distances `from..to` mm, `n` of them evenly spaced.
    fn slab(from: f64, to: f64, n: usize) -> Vec<Point3<f64>> {
        (0..n)
            .map(|i| Point3::new(0.0, 0.0, (from + (to - from) * i as f64 / n as f64) / 1e3))
            .collect()
    }

    #[test]
    fn a_sparse_tail_behind_the_fruit_does_not_join_it() {
        // Seed 32's bench trial 19: a 73 mm fruit 350-385 mm away, 1 % of its mask's points
        // spilled onto a branch behind, sparse out to 466 mm; the box came out 112 mm long.
        let fruit = slab(350.0, 385.0, 7000);
        let mut pts = fruit.clone();
        pts.extend(slab(385.0, 466.0, 70));
        let s = PoseSettings::default();
        let kept = histogram_filter(&pts, &s);
        let far = kept.iter().map(|p| p.z).fold(0.0, f64::max);
        assert!(far < 0.390, "kept out to {:.0} mm", far * 1e3);
        assert!(kept.len() >= fruit.len() - 10, "{} kept", kept.len());
        // Without the share test every bin with a point joins, as before.
        let all = PoseSettings {
            min_bin_share: 0.0,
            ..s
        };
        assert_eq!(histogram_filter(&pts, &all).len(), pts.len());
    }

    #[test]
    fn a_far_fruit_with_few_points_per_bin_is_kept_whole() {
        let pts = slab(1500.0, 1530.0, 120);
        assert_eq!(
            histogram_filter(&pts, &PoseSettings::default()).len(),
            pts.len()
        );
    }

    #[test]
    fn a_mask_spilling_onto_the_leaf_that_hides_the_fruit_still_counts_it_hidden() {
        let c = Vector3::new(-0.02, 0.01, 0.5);
        let (fruit, mut depth) = scene(c, [0.034, 0.048, 0.034], Rotation3::identity(), 0.9, 0);
        // A leaf at 0.2 m in front of every pixel from row 265 down (the centre projects to
        // row 252), and the mask the fruit's visible part grown by 3 px: onto the wall around
        // it and onto the leaf below.
        let k = k();
        let w = k.width as usize;
        let mut visible = fruit;
        for i in 265 * w..visible.len() {
            visible[i] = false;
            depth[i] = 200;
        }
        let mask = dilate(&visible, 3);
        let front = ((c.z - 0.034) * 1000.0).round() as i32;
        let share = hidden_border_share(&mask, &depth, &k, Roi::default(), front);
        assert!(share > HIDDEN_BORDER_SHARE, "{share:.2}");
        let p = estimate(
            &mask,
            &depth,
            0.001,
            &k,
            Roi::default(),
            &PoseSettings::default(),
        )
        .unwrap();
        assert!(
            p.hidden_share > HIDDEN_BORDER_SHARE,
            "{:.2}",
            p.hidden_share
        );
        // Without the search across the border (no front known) the leaf lies on both sides
        // of the spilled edge and hides nothing.
        let plain = hidden_border_share(&mask, &depth, &k, Roi::default(), 0);
        assert!(plain < 0.05, "{plain:.2}");
    }

    #[test]
    fn sphere_fit_recovers_a_cap() {
        let c = Point3::new(0.01, -0.02, 0.4);
        let pts: Vec<Point3<f64>> = (0..200)
            .map(|i| {
                let (a, b) = (i as f64 * 0.37, (i % 20) as f64 / 20.0 * 1.2);
                c + Vector3::new(b.sin() * a.cos(), b.sin() * a.sin(), -b.cos()) * 0.035
            })
            .collect();
        let (fc, r) = sphere_fit(&pts).unwrap();
        assert!((fc - c).norm() < 1e-9 && (r - 0.035).abs() < 1e-9);
    }

    #[test]
    fn axes_are_deterministic_and_right_handed() {
        // Eigenvectors in shuffled order with flipped signs: same box axes.
        let m = Matrix3::from_columns(&[-Vector3::z(), Vector3::x(), -Vector3::y()]);
        let r = deterministic_axes(&m);
        assert!((r.matrix() - Matrix3::identity()).norm() < 1e-12);
        assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_tilted_fruit_gives_its_roll() {
        let rot = Rotation3::from_euler_angles(0.0, 0.0, 0.35);
        let c = Vector3::new(0.0, 0.0, 0.30);
        let (mask, depth) = scene(c, [0.033, 0.05, 0.033], rot, 0.8, 0);
        let p = estimate(
            &mask,
            &depth,
            0.001,
            &k(),
            Roi::default(),
            &PoseSettings::default(),
        )
        .unwrap();
        // The long axis is tilted 0.35 rad in the image plane: yaw about the optical axis.
        assert!((p.euler_rad[2] - 0.35).abs() < 0.05, "{:?}", p.euler_rad);
    }

    #[test]
    fn no_valid_depth_is_an_error_not_a_panic() {
        let k = k();
        let n = (k.width * k.height) as usize;
        let e = estimate(
            &vec![true; n],
            &vec![0; n],
            0.001,
            &k,
            Roi::default(),
            &PoseSettings::default(),
        )
        .unwrap_err();
        assert_eq!(e, PoseError::TooFewPoints(0));
        let e = estimate(
            &[true; 10],
            &[1000; 10],
            0.001,
            &k,
            Roi::default(),
            &PoseSettings::default(),
        )
        .unwrap_err();
        assert!(matches!(e, PoseError::SizeMismatch { .. }));
    }
}
