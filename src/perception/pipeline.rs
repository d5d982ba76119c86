//! The whole perception step for one frame: detector (letterbox, network, decode), then a
//! pose per mask and its place in the arm's workspace, with each stage timed.

use std::time::Instant;

use nalgebra::Vector3;

use super::detector::{Detector, DetectorError, Instance};
use super::fruits::{locate, Located};
use super::peduncle::PeduncleSearch;
use super::pose::PoseSettings;
use super::source::RgbdFrame;
use crate::model::camera::Camera;
use crate::model::camera::Intrinsics;
use crate::model::workspace::WorkspaceMap;
use crate::Validated;

/// Wall time of each stage (ms).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Timing {
    /// Letterbox into the network input.
    pub preprocess: f64,
    /// The network.
    pub inference: f64,
    /// Boxes, NMS, masks.
    pub postprocess: f64,
    /// Poses of all detections.
    pub pose: f64,
    /// Frame in to poses out.
    pub total: f64,
}

/// One frame's result.
#[derive(Debug, Clone)]
pub struct Perceived {
    /// Detector instances (best score first), masks at the frame's size.
    pub instances: Vec<Instance>,
    /// Fruits closest first, and detections without a pose.
    pub located: Located,
    /// Stage times.
    pub timing: Timing,
}

/// Detector, camera extrinsics and workspace: everything to turn frames into targets.
#[derive(Debug)]
pub struct Pipeline {
    /// The network.
    pub detector: Detector,
    /// Camera extrinsics (and nominal intrinsics; each frame brings its own).
    pub camera: Camera,
    /// The task-feasible workspace.
    pub workspace: WorkspaceMap,
    /// Point-cloud settings.
    pub pose: PoseSettings,
    /// Up and the settings of the stem search above each fruit.
    pub peduncle: PeduncleSearch,
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

impl Pipeline {
    /// The pipeline for a validated configuration: its camera and workspace, default
    /// point-cloud and stem-search settings, up as in level hover.
    pub fn new(detector: Detector, v: Validated) -> Self {
        Self {
            detector,
            camera: Camera::new(&v.config.camera),
            workspace: v.workspace,
            pose: PoseSettings::default(),
            peduncle: PeduncleSearch {
                up_arm: v.robot.up,
                settings: Default::default(),
            },
        }
    }

    /// The configured camera with a frame's own intrinsics.
    pub fn camera_for(&self, k: Intrinsics) -> Camera {
        Camera {
            intrinsics: k,
            ..self.camera.clone()
        }
    }

    /// Runs every stage on `frame`, with up as in level hover.
    pub fn run(&self, frame: &RgbdFrame) -> Result<Perceived, DetectorError> {
        self.run_up(frame, &self.peduncle.up_arm)
    }

    /// Runs every stage on `frame`, searching for each stem along `up_arm` (up in the arm
    /// frame at the vehicle's attitude when the frame was captured).
    pub fn run_up(
        &self,
        frame: &RgbdFrame,
        up_arm: &Vector3<f64>,
    ) -> Result<Perceived, DetectorError> {
        let k = frame.intrinsics;
        let t0 = Instant::now();
        let input = self
            .detector
            .preprocess(&frame.color, (k.width, k.height))?;
        let preprocess = ms(t0);
        let t = Instant::now();
        let raw = self.detector.infer(input)?;
        let inference = ms(t);
        let t = Instant::now();
        let instances = self.detector.postprocess(&raw)?;
        let postprocess = ms(t);
        let t = Instant::now();
        let camera = self.camera_for(k);
        let located = locate(
            &instances,
            &frame.depth,
            frame.depth_scale_m,
            &camera,
            &self.workspace,
            &self.pose,
            &PeduncleSearch {
                up_arm: *up_arm,
                ..self.peduncle
            },
        );
        let pose = ms(t);
        Ok(Perceived {
            instances,
            located,
            timing: Timing {
                preprocess,
                inference,
                postprocess,
                pose,
                total: ms(t0),
            },
        })
    }
}
