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

impl Timing {
    /// Each stage's median over `runs` (the mean of the middle two for an even count), or
    /// `None` without runs. Taken stage by stage, so the median total is not the sum of the
    /// median stages: each says what that stage typically costs.
    pub fn median(runs: &[Timing]) -> Option<Timing> {
        if runs.is_empty() {
            return None;
        }
        let median = |stage: fn(&Timing) -> f64| {
            let mut v: Vec<f64> = runs.iter().map(stage).collect();
            median(&mut v).unwrap_or(0.0)
        };
        Some(Timing {
            preprocess: median(|t| t.preprocess),
            inference: median(|t| t.inference),
            postprocess: median(|t| t.postprocess),
            pose: median(|t| t.pose),
            total: median(|t| t.total),
        })
    }
}

/// The median of `v` (sorted in place; the mean of the middle two for an even count), or
/// `None` when it is empty.
pub fn median(v: &mut [f64]) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(v[n / 2]),
        _ => Some((v[n / 2 - 1] + v[n / 2]) / 2.0),
    }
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
        let stem = PeduncleSearch {
            up_arm: *up_arm,
            ..self.peduncle
        };
        let located = self.detector.pool().run(|| {
            locate(
                &instances,
                &frame.depth,
                frame.depth_scale_m,
                &camera,
                &self.workspace,
                &self.pose,
                &stem,
            )
        });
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

#[cfg(test)]
mod tests {
    use super::Timing;

    fn t(total: f64) -> Timing {
        Timing {
            preprocess: total / 10.0,
            inference: total / 2.0,
            postprocess: total / 5.0,
            pose: total / 20.0,
            total,
        }
    }

    #[test]
    fn medians_are_taken_stage_by_stage() {
        assert_eq!(Timing::median(&[]), None);
        assert_eq!(Timing::median(&[t(40.0)]), Some(t(40.0)));
        // Odd count: the middle value, whatever the order.
        assert_eq!(Timing::median(&[t(90.0), t(30.0), t(40.0)]), Some(t(40.0)));
        // Even count: the mean of the middle two.
        assert_eq!(
            Timing::median(&[t(10.0), t(50.0), t(30.0), t(20.0)]),
            Some(t(25.0))
        );
        // One slow stage in one run moves only that stage.
        let mut slow = t(40.0);
        slow.inference = 1000.0;
        let m = Timing::median(&[t(40.0), slow, t(40.0)]).unwrap();
        assert_eq!(m, t(40.0));
    }
}
