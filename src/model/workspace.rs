//! Task-feasible workspace (paper, Section II-E): voxel maps of where each arm can stage without
//! touching the chassis, and of the fruit positions where the gripper reaches the fruit while
//! the fixer reaches the peduncle point above it, at the same time and without the arms touching.
//!
//! Each voxel is classified at its centre. Queries are O(1); every task-feasible voxel carries
//! its distance to the set's boundary (an exact Euclidean distance transform), so callers can
//! ask "how deep inside" a fruit is and where the best place to put one is.
//!
//! The `workspace` section of the configuration and its validation are in [`config`].

pub mod config;

use nalgebra::Point3;
use rayon::prelude::*;
use serde::Serialize;

use crate::model::robot::{ArmId, Reach, Robot};
use crate::threads::{self, ComputePool};

/// Voxel flags.
pub mod flags {
    /// The gripper reaches the voxel within joint limits (collisions ignored).
    pub const GRIPPER_REACH: u8 = 1;
    /// ... and some such configuration is clear of the chassis.
    pub const GRIPPER_FREE: u8 = 2;
    /// The fixer reaches the voxel within joint limits (collisions ignored).
    pub const FIXER_REACH: u8 = 4;
    /// ... and some such configuration is clear of the chassis.
    pub const FIXER_FREE: u8 = 8;
    /// A fruit centred here can be harvested (both arms, collision-free, at once).
    pub const TASK: u8 = 16;
    /// The voxel is inside the camera's image and trusted depth range.
    pub const VISIBLE: u8 = 32;
}

/// What the map knows about one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cell {
    /// See [`flags`].
    pub flags: u8,
    /// For task-feasible cells: distance from the centre to the nearest voxel outside the
    /// task-feasible set (mm); 0 elsewhere.
    pub depth_mm: f32,
}

impl Cell {
    /// A fruit here can be harvested.
    pub fn task_feasible(&self) -> bool {
        self.flags & flags::TASK != 0
    }
    /// The camera sees this point.
    pub fn visible(&self) -> bool {
        self.flags & flags::VISIBLE != 0
    }
}

/// Volumes and timings of a built map (the `avoharvest workspace` report).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Voxel edge (mm).
    pub resolution_mm: f64,
    /// Collision-free reach of the gripper (L).
    pub gripper_reach_l: f64,
    /// Collision-free reach of the fixer (L).
    pub fixer_reach_l: f64,
    /// Task-feasible fruit positions (L).
    pub task_feasible_l: f64,
    /// Task-feasible positions inside the camera's view and depth range (L).
    pub task_feasible_visible_l: f64,
    /// Share of the in-limit reach of both arms lost to chassis collision.
    pub self_collision_fraction: f64,
    /// Gripper share of in-limit reach lost to chassis collision.
    pub gripper_collision_fraction: f64,
    /// Fixer share of in-limit reach lost to chassis collision.
    pub fixer_collision_fraction: f64,
    /// Deepest visible task-feasible point, arm frame (mm), if any.
    pub best_visible_mm: Option<[f64; 3]>,
    /// Wall time of the build (ms).
    pub build_ms: f64,
}

/// The voxel map.
#[derive(Debug, Clone)]
pub struct WorkspaceMap {
    origin: Point3<f64>,
    res: f64,
    dims: [usize; 3],
    cells: Vec<u8>,
    depth: Vec<f32>,
    build_ms: f64,
}

impl WorkspaceMap {
    /// Classifies every voxel of the box around both arms' reach at `resolution_mm`, on the
    /// shared compute pool ([`threads::shared`]).
    pub fn build(robot: &Robot, resolution_mm: f64) -> Self {
        Self::build_on(robot, resolution_mm, threads::shared())
    }

    /// As [`WorkspaceMap::build`], on `pool`. The map is the same whatever the pool's size:
    /// each z-plane is classified on its own, and the distance transform runs after.
    pub fn build_on(robot: &Robot, resolution_mm: f64, pool: &ComputePool) -> Self {
        let start = std::time::Instant::now();
        let res = resolution_mm;
        let (lo, hi) = bounds(robot);
        // Voxel centres on multiples of the resolution, so offsets like 100 mm stay on the grid.
        let first = lo.map(|v| (v / res).floor());
        let last = hi.map(|v| (v / res).ceil());
        let dims = [0, 1, 2].map(|i| (last[i] - first[i]) as usize + 1);
        let origin = first * res;
        let slice = dims[0] * dims[1];
        let mut cells = vec![0u8; slice * dims[2]];
        pool.install(|| {
            cells
                .par_chunks_mut(slice)
                .enumerate()
                .for_each(|(k, plane)| {
                    for j in 0..dims[1] {
                        for i in 0..dims[0] {
                            let p =
                                origin + nalgebra::Vector3::new(i as f64, j as f64, k as f64) * res;
                            plane[j * dims[0] + i] = classify(robot, &p);
                        }
                    }
                })
        });
        let depth = distance_to_outside(&cells, dims, res);
        Self {
            origin,
            res,
            dims,
            cells,
            depth,
            build_ms: start.elapsed().as_secs_f64() * 1e3,
        }
    }

    /// Voxel edge (mm).
    pub fn resolution_mm(&self) -> f64 {
        self.res
    }

    /// Number of voxels along x, y, z.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Centre of voxel `(i, j, k)` (mm).
    pub fn center(&self, i: usize, j: usize, k: usize) -> Point3<f64> {
        self.origin + nalgebra::Vector3::new(i as f64, j as f64, k as f64) * self.res
    }

    fn index_of(&self, p: &Point3<f64>) -> Option<usize> {
        let mut idx = [0usize; 3];
        for a in 0..3 {
            let f = ((p[a] - self.origin[a]) / self.res).round();
            if !(f >= 0.0 && f < self.dims[a] as f64) {
                return None;
            }
            idx[a] = f as usize;
        }
        Some((idx[2] * self.dims[1] + idx[1]) * self.dims[0] + idx[0])
    }

    /// What the map says about the voxel containing `p` (mm, arm frame); `None` outside the box
    /// (nothing out there is reachable).
    pub fn query(&self, p: &Point3<f64>) -> Option<Cell> {
        self.index_of(p).map(|i| Cell {
            flags: self.cells[i],
            depth_mm: self.depth[i],
        })
    }

    /// Flags of voxel `(i, j, k)`.
    pub fn flags_at(&self, i: usize, j: usize, k: usize) -> u8 {
        self.cells[(k * self.dims[1] + j) * self.dims[0] + i]
    }

    /// Depth of voxel `(i, j, k)` into the task-feasible set (mm; as [`Cell::depth_mm`]).
    pub fn depth_at(&self, i: usize, j: usize, k: usize) -> f32 {
        self.depth[(k * self.dims[1] + j) * self.dims[0] + i]
    }

    /// The deepest task-feasible voxel the camera sees: the best place to bring a fruit to.
    pub fn best_visible(&self) -> Option<Point3<f64>> {
        let want = flags::TASK | flags::VISIBLE;
        let (i, _) = self
            .cells
            .iter()
            .zip(&self.depth)
            .enumerate()
            .filter(|(_, (c, _))| *c & want == want)
            .max_by(|a, b| a.1 .1.total_cmp(b.1 .1))?;
        let (nx, ny) = (self.dims[0], self.dims[1]);
        Some(self.center(i % nx, (i / nx) % ny, i / (nx * ny)))
    }

    /// Centres (mm) of the task-feasible voxels the camera sees that lie at least
    /// `min_depth_mm` inside the set: where a fruit can be brought and harvested with margin.
    pub fn visible_task_points(&self, min_depth_mm: f64) -> Vec<Point3<f64>> {
        let want = flags::TASK | flags::VISIBLE;
        let (nx, ny) = (self.dims[0], self.dims[1]);
        self.cells
            .iter()
            .zip(&self.depth)
            .enumerate()
            .filter(|(_, (c, d))| *c & want == want && f64::from(**d) >= min_depth_mm)
            .map(|(i, _)| self.center(i % nx, (i / nx) % ny, i / (nx * ny)))
            .collect()
    }

    fn litres(&self, mask: u8) -> f64 {
        let n = self.cells.iter().filter(|c| *c & mask == mask).count();
        n as f64 * self.res.powi(3) * 1e-6
    }

    /// Volumes, collision fractions and build time.
    pub fn summary(&self) -> Summary {
        let count = |m: u8| self.cells.iter().filter(|c| *c & m == m).count() as f64;
        let (gk, gf) = (count(flags::GRIPPER_REACH), count(flags::GRIPPER_FREE));
        let (fk, ff) = (count(flags::FIXER_REACH), count(flags::FIXER_FREE));
        let frac = |lost: f64, all: f64| if all > 0.0 { lost / all } else { 0.0 };
        Summary {
            resolution_mm: self.res,
            gripper_reach_l: self.litres(flags::GRIPPER_FREE),
            fixer_reach_l: self.litres(flags::FIXER_FREE),
            task_feasible_l: self.litres(flags::TASK),
            task_feasible_visible_l: self.litres(flags::TASK | flags::VISIBLE),
            self_collision_fraction: frac(gk - gf + fk - ff, gk + fk),
            gripper_collision_fraction: frac(gk - gf, gk),
            fixer_collision_fraction: frac(fk - ff, fk),
            best_visible_mm: self.best_visible().map(|p| [p.x, p.y, p.z]),
            build_ms: self.build_ms,
        }
    }
}

/// Box (mm) that holds every point either arm can reach.
fn bounds(robot: &Robot) -> (Point3<f64>, Point3<f64>) {
    let g = robot.arm(ArmId::Gripper);
    let f = robot.arm(ArmId::Fixer);
    let (rg, rf) = (g.max_reach_mm(), f.max_reach_mm());
    let (gb, fb) = (g.base_mm(), f.base_mm());
    let lo = Point3::from((gb.add_scalar(-rg)).inf(&fb.add_scalar(-rf)));
    let hi = Point3::from((gb.add_scalar(rg)).sup(&fb.add_scalar(rf)));
    (lo, hi)
}

fn classify(robot: &Robot, p: &Point3<f64>) -> u8 {
    let mut c = 0u8;
    let g_free = match robot.free_configs(ArmId::Gripper, p) {
        None => Vec::new(),
        Some(free) => {
            c |= flags::GRIPPER_REACH;
            free
        }
    };
    if !g_free.is_empty() {
        c |= flags::GRIPPER_FREE;
    }
    match robot.reach(ArmId::Fixer, p, &[]) {
        Reach::Unreachable => {}
        Reach::Rejected => c |= flags::FIXER_REACH,
        Reach::Free(_) => c |= flags::FIXER_REACH | flags::FIXER_FREE,
    }
    if !g_free.is_empty() {
        let ped = robot.peduncle_point(p);
        if matches!(robot.reach(ArmId::Fixer, &ped, &g_free), Reach::Free(_)) {
            c |= flags::TASK;
        }
    }
    if robot.camera.sees_arm_point(&(p * 1e-3)) {
        c |= flags::VISIBLE;
    }
    c
}

/// Exact Euclidean distance (mm) from each task-feasible voxel centre to the nearest voxel
/// centre outside the set (Felzenszwalb-Huttenlocher separable transform).
fn distance_to_outside(cells: &[u8], dims: [usize; 3], res: f64) -> Vec<f32> {
    let inf = 1e20f64;
    let [nx, ny, nz] = dims;
    let mut d: Vec<f64> = cells
        .iter()
        .map(|c| if c & flags::TASK != 0 { inf } else { 0.0 })
        .collect();
    let mut line = Vec::new();
    let mut out = Vec::new();
    let mut pass = |d: &mut Vec<f64>, n: usize, stride: usize, starts: Vec<usize>| {
        for s in starts {
            line.clear();
            line.extend((0..n).map(|t| d[s + t * stride]));
            edt_1d(&line, &mut out);
            for t in 0..n {
                d[s + t * stride] = out[t];
            }
        }
    };
    pass(&mut d, nx, 1, (0..ny * nz).map(|r| r * nx).collect());
    pass(
        &mut d,
        ny,
        nx,
        (0..nz)
            .flat_map(|k| (0..nx).map(move |i| k * nx * ny + i))
            .collect(),
    );
    pass(&mut d, nz, nx * ny, (0..nx * ny).collect());
    d.iter().map(|v| (v.sqrt() * res) as f32).collect()
}

/// 1D squared distance transform of sampled function `f` (lower envelope of parabolas).
fn edt_1d(f: &[f64], out: &mut Vec<f64>) {
    let n = f.len();
    out.clear();
    out.resize(n, 0.0);
    let mut v = vec![0usize; n];
    let mut z = vec![0f64; n + 1];
    let mut k = 0usize;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in 1..n {
        // z[0] = -inf, so the search always stops at k = 0 at the latest.
        let mut s;
        loop {
            let p = v[k];
            s = ((f[q] + (q * q) as f64) - (f[p] + (p * p) as f64)) / (2.0 * (q as f64 - p as f64));
            if s > z[k] {
                break;
            }
            k -= 1;
        }
        k += 1;
        v[k] = q;
        z[k] = s;
        z[k + 1] = f64::INFINITY;
    }
    let mut k = 0;
    for (q, o) in out.iter_mut().enumerate() {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let dq = q as f64 - v[k] as f64;
        *o = dq * dq + f[v[k]];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edt_1d_matches_brute_force() {
        let inf = 1e20;
        let f = [0.0, inf, inf, inf, 0.0, inf, inf, inf, inf, inf];
        let mut out = Vec::new();
        edt_1d(&f, &mut out);
        for (q, o) in out.iter().enumerate() {
            let brute = f
                .iter()
                .enumerate()
                .map(|(p, fp)| (q as f64 - p as f64).powi(2) + fp)
                .fold(f64::INFINITY, f64::min);
            assert_eq!(*o, brute, "at {q}");
        }
    }

    #[test]
    fn the_map_is_the_same_on_one_and_two_threads() {
        let robot =
            Robot::from_config(&crate::config::Config::builtin().unwrap(), "builtin").unwrap();
        let one = WorkspaceMap::build_on(&robot, 40.0, &ComputePool::new(1).unwrap());
        let two = WorkspaceMap::build_on(&robot, 40.0, &ComputePool::new(2).unwrap());
        assert_eq!((one.origin, one.dims), (two.origin, two.dims));
        assert!(one.cells.iter().any(|c| c & flags::TASK != 0));
        assert_eq!(one.cells, two.cells);
        assert_eq!(one.depth, two.depth);
    }

    #[test]
    fn distance_transform_of_a_cube_is_its_depth() {
        // A 5x5x5 task-feasible cube inside a 7x7x7 grid: the centre is 3 voxels from outside.
        let n = 7;
        let mut cells = vec![0u8; n * n * n];
        for k in 1..6 {
            for j in 1..6 {
                for i in 1..6 {
                    cells[(k * n + j) * n + i] = flags::TASK;
                }
            }
        }
        let d = distance_to_outside(&cells, [n, n, n], 10.0);
        assert_eq!(d[(3 * n + 3) * n + 3], 30.0);
        assert_eq!(d[(n + 1) * n + 1], 10.0);
        assert_eq!(d[0], 0.0);
    }
}
