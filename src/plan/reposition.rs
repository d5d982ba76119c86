//! Where to bring a fruit the arms cannot harvest from here: the nearest point among the
//! deepest task-feasible voxels within a search radius (the workspace's depth to the set's
//! boundary), so the vehicle moves little and the fruit ends up with margin on every side.

use std::ops::Range;

use nalgebra::{Point3, Vector3};

use crate::model::workspace::{flags, WorkspaceMap};

/// Candidate fruit positions (mm, arm frame), best first: voxels within `radius_mm` of
/// `fruit_mm` at least `want_depth_mm` deep (or as deep as any there is within the radius,
/// if shallower), nearest first. Falls back to the deepest voxels of the whole map when none
/// is within the radius. Lazily past the sort: callers take the first few that suit them.
pub(crate) fn candidates(
    map: &WorkspaceMap,
    fruit_mm: &Point3<f64>,
    radius_mm: f64,
    want_depth_mm: f64,
) -> impl Iterator<Item = Point3<f64>> {
    // Only the voxels in the box around the search sphere can be within it (one voxel more
    // each way, so that rounding never leaves one out).
    let (origin, res) = (map.center(0, 0, 0), map.resolution_mm());
    let dims = map.dims();
    let range = |a: usize| {
        // Saturating (floor for the non-negative): a sphere off the map gives an empty range.
        let index = |v: f64| ((v - origin[a]) / res).max(0.0) as usize;
        let lo = index(fruit_mm[a] - radius_mm - res).min(dims[a]);
        lo..index(fruit_mm[a] + radius_mm + res)
            .saturating_add(1)
            .min(dims[a])
    };
    let near = feasible(map, [range(0), range(1), range(2)], |p| {
        (p - fruit_mm).norm() <= radius_mm
    });
    let pool = if near.is_empty() {
        feasible(map, dims.map(|d| 0..d), |_| true)
    } else {
        near
    };
    let deepest = pool.iter().map(|c| c.1).fold(0.0, f64::max);
    let want = want_depth_mm.min(deepest);
    let mut deep: Vec<(Point3<f64>, f64)> = pool
        .into_iter()
        .filter(|c| c.1 >= want)
        .map(|(p, _)| (p, (p - fruit_mm).norm()))
        .collect();
    deep.sort_by(|a, b| a.1.total_cmp(&b.1));
    deep.into_iter().map(|c| c.0)
}

/// Task-feasible voxel centres with their depth (mm) among the voxels with indices in `box_`
/// (x, y, z) where `keep` holds.
fn feasible(
    map: &WorkspaceMap,
    box_: [Range<usize>; 3],
    keep: impl Fn(&Point3<f64>) -> bool,
) -> Vec<(Point3<f64>, f64)> {
    let [x, y, z] = box_;
    let mut out = Vec::new();
    for k in z {
        for j in y.clone() {
            for i in x.clone() {
                if map.flags_at(i, j, k) & flags::TASK == 0 {
                    continue;
                }
                let p = map.center(i, j, k);
                if keep(&p) {
                    out.push((p, f64::from(map.depth_at(i, j, k))));
                }
            }
        }
    }
    out
}

/// `v` shortened to at most `max` (same direction).
pub(crate) fn bounded(v: Vector3<f64>, max: f64) -> Vector3<f64> {
    let n = v.norm();
    if n > max && n > 0.0 {
        v * (max / n)
    } else {
        v
    }
}
