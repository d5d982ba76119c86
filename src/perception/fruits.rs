//! From detector instances and the aligned depth image to located fruits: a pose per mask in
//! the camera frame, the same point in the arm frame, whether the arms could harvest it
//! there, the peduncle grasp point seen above it when its stem is visible, closest first
//! (paper, Section III-B: the closest candidate is picked), each fruit once however many
//! boxes the detector put on it. Pure.

use nalgebra::Point3;

use super::detector::Instance;
use super::peduncle::{self, Peduncle, PeduncleError, PeduncleSearch};
use super::pose::{estimate, FruitPose, PoseSettings, Roi, HIDDEN_BORDER_SHARE};
use crate::model::camera::Camera;
use crate::model::workspace::WorkspaceMap;

/// One located fruit.
#[derive(Debug, Clone, PartialEq)]
pub struct Fruit {
    /// Index of its detector instance (box, mask) in the list given to [`locate`].
    pub instance: usize,
    /// Detector score.
    pub score: f32,
    /// Detector class.
    pub class: usize,
    /// Box `[x1, y1, x2, y2]` (px).
    pub bbox_px: [f32; 4],
    /// Mask pixels.
    pub mask_area_px: usize,
    /// Its box reaches the image's border (within [`FRAME_EDGE_PX`]): part of the fruit may
    /// lie outside the picture, and its centre is then pulled towards the part in view.
    pub at_frame_edge: bool,
    /// Pose in the camera optical frame.
    pub pose: FruitPose,
    /// Centre in the arm base frame (m).
    pub position_arm_m: Point3<f64>,
    /// Inside the task-feasible workspace (both arms reach it, collision free).
    pub feasible: bool,
    /// Its stem as seen in the depth image (camera frame), or why it was not found.
    pub peduncle: Result<Peduncle, PeduncleError>,
    /// The fixer's grasp point on the seen stem in the arm base frame (m); `None` when the
    /// stem was not found ([`Fruit::shape_grasp_arm_m`] is the fallback then).
    pub peduncle_arm_m: Option<Point3<f64>>,
    /// The grasp point from the fruit's own shape, where no stem is seen: the paper's point
    /// straight up, moved over the tilted fruit's stem end ([`peduncle::shape_grasp`]; arm
    /// base frame, m).
    pub shape_grasp_arm_m: Point3<f64>,
}

impl Fruit {
    /// The fixer's grasp point (arm base frame, m): on the seen stem, else from the shape.
    pub fn grasp_arm_m(&self) -> Point3<f64> {
        self.peduncle_arm_m.unwrap_or(self.shape_grasp_arm_m)
    }

    /// Its largest size (mm): the longest side of its pose's box, its length when it is seen
    /// whole (a hidden part makes it shorter). On rendered whole fruits it reads 1.9 mm short
    /// of the true length with exact masks (median; 5.5 mm short at the 95th percentile, never
    /// long), and with the detector's masks 2.3 mm short, median, 3.1 mm long at the 95th
    /// percentile (`sitl/tests/perception.rs`).
    pub fn longest_mm(&self) -> f64 {
        self.pose.extents_m.iter().copied().fold(0.0, f64::max) * 1000.0
    }

    /// Part of it is out of sight: its box is cut by the picture's border, or more than
    /// [`HIDDEN_BORDER_SHARE`] of its outline is hidden by something nearer. Its centre is
    /// then less sure than one seen whole (pulled towards the part in view, or found by a
    /// sphere through the part in view).
    pub fn partly_hidden(&self) -> bool {
        self.at_frame_edge || self.pose.hidden_share > HIDDEN_BORDER_SHARE
    }
}

/// What happened to each detection: a fruit, or why there is no pose for it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Located {
    /// Fruits, closest to the camera first.
    pub fruits: Vec<Fruit>,
    /// Detections not located as a fruit of their own, with the reason: too few valid depth
    /// points for a pose, or the same fruit as a larger mask ([`SAME_FRUIT_TWICE_M`]).
    pub rejected: Vec<([f32; 4], String)>,
}

/// Two located fruits whose centres are closer than this are one fruit the detector boxed
/// twice (m): a leaf across a fruit splits it into pieces the detector boxes on their own
/// besides the whole, whose boxes overlap too little for its suppression to merge them (the
/// hovering bench's scenes 42012 and 43010: three boxes on one fruit each, centres 4-21 mm
/// apart). Two fruit side by side are 5 cm or more apart centre to centre.
pub const SAME_FRUIT_TWICE_M: f64 = 0.025;

/// A box this close to the image's border (px) may be cut by it. On the demo's frames
/// (seeds 104, 108, 110, 114) fruit with a box within 4 px of the border had their centre
/// 17 mm from the truth (median of 167 sightings; p90 34 mm), those farther in 3.4 mm (312;
/// none within 4-16 px over 20 mm).
pub const FRAME_EDGE_PX: f32 = 4.0;

/// Whether box `b` reaches within [`FRAME_EDGE_PX`] of the border of a `width` x `height`
/// image.
pub fn at_frame_edge(b: &[f32; 4], width: u32, height: u32) -> bool {
    b[0] < FRAME_EDGE_PX
        || b[1] < FRAME_EDGE_PX
        || b[2] > width as f32 - FRAME_EDGE_PX
        || b[3] > height as f32 - FRAME_EDGE_PX
}

/// Integer pixel box `[x1, y1, x2, y2)` covering a float box.
fn roi(b: &[f32; 4]) -> Roi {
    Roi(Some([
        b[0].floor().max(0.0) as u32,
        b[1].floor().max(0.0) as u32,
        b[2].ceil().max(0.0) as u32,
        b[3].ceil().max(0.0) as u32,
    ]))
}

/// Poses (and stems, see [`peduncle`]) for every instance; `depth` is Z16 aligned to colour
/// with `depth_scale` m per unit. The instances are located in parallel when this is called on
/// a compute pool ([`crate::threads::map`]); the answer is the same on any number of threads.
pub fn locate(
    instances: &[Instance],
    depth: &[u16],
    depth_scale: f64,
    camera: &Camera,
    workspace: &WorkspaceMap,
    s: &PoseSettings,
    stem: &PeduncleSearch,
) -> Located {
    let one = |(i, inst): (usize, &Instance)| {
        let d = &inst.detection;
        let roi = roi(&d.bbox);
        let pose = estimate(&inst.mask, depth, depth_scale, &camera.intrinsics, roi, s)
            .map_err(|e| (d.bbox, e.to_string()))?;
        let arm = camera.cam_to_arm * pose.center_m;
        let feasible = workspace
            .query(&(arm * 1000.0))
            .is_some_and(|c| c.task_feasible());
        let ped = peduncle::for_instance(inst, depth, depth_scale, camera, &pose, stem);
        let peduncle_arm_m = ped.as_ref().ok().map(|p| camera.cam_to_arm * p.grasp_m);
        let up = camera.cam_to_arm.inverse_transform_vector(&stem.up_arm);
        let shape_grasp_arm_m =
            camera.cam_to_arm * peduncle::shape_grasp(&pose, &up, &stem.settings);
        Ok(Fruit {
            instance: i,
            score: d.score,
            class: d.class,
            bbox_px: d.bbox,
            mask_area_px: inst.mask_area(),
            at_frame_edge: at_frame_edge(
                &d.bbox,
                camera.intrinsics.width,
                camera.intrinsics.height,
            ),
            pose,
            position_arm_m: arm,
            feasible,
            peduncle: ped,
            peduncle_arm_m,
            shape_grasp_arm_m,
        })
    };
    let each = crate::threads::map(instances.iter().enumerate().collect(), one);
    let mut out = Located::default();
    for r in each {
        match r {
            Ok(f) => out.fruits.push(f),
            Err(rejected) => out.rejected.push(rejected),
        }
    }
    // Of one fruit boxed more than once, the largest mask stands for it: the more of the
    // fruit its points cover, the surer its centre (a piece's centre is pulled towards the
    // piece: on scene 43010 the companion took the piece nearest the camera, and the iris
    // closed 23 mm from the fruit's centre).
    out.fruits
        .sort_by_key(|f| std::cmp::Reverse(f.mask_area_px));
    let mut kept: Vec<Fruit> = Vec::with_capacity(out.fruits.len());
    for f in std::mem::take(&mut out.fruits) {
        let twin = kept
            .iter()
            .find(|k| (k.pose.center_m - f.pose.center_m).norm() < SAME_FRUIT_TWICE_M);
        match twin {
            Some(k) => out.rejected.push((
                f.bbox_px,
                format!(
                    "the same fruit as the larger mask ({} px) {:.0} mm away",
                    k.mask_area_px,
                    (k.pose.center_m - f.pose.center_m).norm() * 1000.0
                ),
            )),
            None => kept.push(f),
        }
    }
    out.fruits = kept;
    out.fruits.sort_by(|a, b| {
        a.pose
            .center_m
            .coords
            .norm()
            .total_cmp(&b.pose.center_m.coords.norm())
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::model::robot::Robot;
    use crate::perception::decode::Detection;

    /// Draws a sphere (centre `c` in the camera frame, radius `r`) into `depth` (mm) and
    /// returns its instance with an exact mask and box.
    fn sphere(cam: &Camera, depth: &mut [u16], c: Point3<f64>, r: f64) -> Instance {
        let k = &cam.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let mut mask = vec![false; w * h];
        let mut b = [f32::MAX, f32::MAX, 0.0f32, 0.0f32];
        for v in 0..h {
            for u in 0..w {
                let d = cam
                    .deproject(u as f64 + 0.5, v as f64 + 0.5, 1.0)
                    .coords
                    .normalize();
                let tc = d.dot(&c.coords);
                let disc = tc * tc - (c.coords.norm_squared() - r * r);
                if disc < 0.0 {
                    continue;
                }
                let z = (d * (tc - disc.sqrt())).z;
                depth[v * w + u] = (z * 1000.0).round() as u16;
                mask[v * w + u] = true;
                b = [
                    b[0].min(u as f32),
                    b[1].min(v as f32),
                    b[2].max(u as f32 + 1.0),
                    b[3].max(v as f32 + 1.0),
                ];
            }
        }
        Instance {
            detection: Detection {
                score: 0.9,
                class: 0,
                bbox: b,
                bbox_input: [0.0; 4],
                coefficients: vec![0.0; 32],
            },
            mask,
        }
    }

    /// The built-in robot's workspace and camera, to locate fruit with default settings.
    struct Rig {
        robot: Robot,
        ws: WorkspaceMap,
        cam: Camera,
    }

    impl Rig {
        fn builtin() -> Self {
            let cfg = Config::builtin().unwrap();
            let robot = Robot::from_config(&cfg, "built-in").unwrap();
            let ws = WorkspaceMap::build(&robot, 20.0);
            let cam = Camera::new(&cfg.camera);
            Self { robot, ws, cam }
        }

        /// A depth image with nothing in it (mm).
        fn empty_depth(&self) -> Vec<u16> {
            let k = self.cam.intrinsics;
            vec![0u16; (k.width * k.height) as usize]
        }

        fn locate(&self, instances: &[Instance], depth: &[u16]) -> Located {
            let stem = PeduncleSearch {
                up_arm: self.robot.up,
                settings: Default::default(),
            };
            let pose = PoseSettings::default();
            locate(instances, depth, 0.001, &self.cam, &self.ws, &pose, &stem)
        }
    }

    #[test]
    fn a_box_within_four_pixels_of_the_border_is_at_the_frame_edge() {
        let inside = [4.0, 4.0, 636.0, 476.0];
        assert!(!at_frame_edge(&inside, 640, 480));
        for (i, v) in [3.9, 3.9, 636.1, 476.1].into_iter().enumerate() {
            let mut b = inside;
            b[i] = v;
            assert!(at_frame_edge(&b, 640, 480), "side {i} at {v}");
        }
    }

    #[test]
    fn fruits_come_closest_first_in_the_arm_frame_with_feasibility() {
        let rig = Rig::builtin();
        let cam = &rig.cam;
        let best_arm = rig.ws.best_visible().unwrap() / 1000.0;
        let best_cam = cam.cam_to_arm.inverse_transform_point(&best_arm);
        let mut depth = rig.empty_depth();
        // Far fruit first in the list, so the sort has work to do.
        let far = sphere(cam, &mut depth, Point3::new(0.1, 0.0, 1.5), 0.045);
        let near = sphere(cam, &mut depth, best_cam, 0.045);
        // A detection over a part of the image with no depth at all.
        let mut empty = far.clone();
        empty.mask = vec![false; depth.len()];
        empty.mask[..2000].iter_mut().for_each(|m| *m = true);
        empty.detection.bbox = [0.0, 0.0, 640.0, 4.0];
        let out = rig.locate(&[far, near, empty], &depth);
        assert_eq!(out.fruits.len(), 2);
        assert_eq!(out.rejected.len(), 1, "{:?}", out.rejected);
        let (a, b) = (&out.fruits[0], &out.fruits[1]);
        assert!(a.pose.center_m.z < b.pose.center_m.z);
        assert_eq!(
            (a.instance, b.instance),
            (1, 0),
            "each fruit names its instance"
        );
        let err = (a.position_arm_m - best_arm).norm();
        assert!(err < 0.01, "near fruit {err:.4} m from the truth");
        assert!(
            a.feasible,
            "the deepest visible task-feasible point is feasible"
        );
        assert!(!b.feasible, "1.5 m ahead is out of reach");
        assert!(a.mask_area_px > 1000);
        assert!(
            !a.at_frame_edge && !b.at_frame_edge,
            "both inside the picture"
        );
        assert!(!a.partly_hidden() && !b.partly_hidden(), "nothing in front");
        let mut cut = a.clone();
        cut.at_frame_edge = true;
        assert!(cut.partly_hidden());
        let mut behind = a.clone();
        behind.pose.hidden_share = HIDDEN_BORDER_SHARE;
        assert!(!behind.partly_hidden(), "at the share, not past it");
        behind.pose.hidden_share = HIDDEN_BORDER_SHARE + 0.01;
        assert!(behind.partly_hidden());
        // Bare spheres: no stem above them.
        assert!(a.peduncle.is_err() && a.peduncle_arm_m.is_none());
    }

    #[test]
    fn a_fruit_boxed_twice_is_located_once_from_its_larger_mask() {
        let rig = Rig::builtin();
        let cam = &rig.cam;
        let width = cam.intrinsics.width as usize;
        let mut depth = rig.empty_depth();
        let c = Point3::new(0.0, 0.0, 0.4);
        let whole = sphere(cam, &mut depth, c, 0.045);
        // Its left 70 % boxed on its own, as a leaf across it makes the detector do, with the
        // higher score, listed first; and a neighbour 10.5 cm to the right, a fruit of its own.
        let mut piece = whole.clone();
        let b = whole.detection.bbox;
        let cut = b[0] + 0.7 * (b[2] - b[0]);
        for (i, m) in piece.mask.iter_mut().enumerate() {
            *m &= ((i % width) as f32) < cut;
        }
        piece.detection.bbox[2] = cut;
        piece.detection.score = 0.95;
        let neighbour = sphere(cam, &mut depth, Point3::new(0.105, 0.0, 0.4), 0.045);
        let out = rig.locate(&[piece, whole, neighbour], &depth);
        let instances: Vec<usize> = out.fruits.iter().map(|f| f.instance).collect();
        assert_eq!(instances.len(), 2, "{:?}", out.rejected);
        assert!(
            instances.contains(&1) && instances.contains(&2),
            "{instances:?}"
        );
        let whole = out.fruits.iter().find(|f| f.instance == 1).unwrap();
        assert!(
            (whole.pose.center_m - c).norm() < 0.005,
            "{:?}",
            whole.pose.center_m
        );
        assert_eq!(out.rejected.len(), 1);
        let (bbox, why) = &out.rejected[0];
        assert_eq!(bbox[2], cut);
        assert!(
            why.starts_with("the same fruit as the larger mask"),
            "{why}"
        );
    }
}
