//! The assembled robot model: both arms' kinematics, their collision shapes, the chassis, the
//! camera and the stowed poses, built once from a validated [`Config`].

use nalgebra::{Point3, Vector3};

use crate::camera::Camera;
use crate::collision::{ArmShape, CollisionModel};
use crate::config::{ArmConfig, Config, ConfigError, Problem};
use crate::kinematics::{
    DhChain, DhLink, FixerIk, FixerPreference, GripperIk, IkSolution, Reach, Unreachable,
};

/// Which arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ArmId {
    /// The 3-DoF arm that grasps and twists the fruit.
    Gripper,
    /// The 4-DoF arm that holds the peduncle.
    Fixer,
}

impl ArmId {
    /// Lower-case name, as on the command line.
    pub fn name(self) -> &'static str {
        match self {
            ArmId::Gripper => "gripper",
            ArmId::Fixer => "fixer",
        }
    }
}

/// Radii of an arm's collision shapes (mm).
#[derive(Debug, Clone, PartialEq)]
struct ArmBody {
    link_radii: Vec<f64>,
    ee_radius: f64,
}

impl ArmBody {
    fn new(cfg: &ArmConfig) -> Self {
        Self {
            link_radii: cfg.links.iter().map(|l| l.radius_mm).collect(),
            ee_radius: cfg.end_effector_radius_mm,
        }
    }
}

/// Both arms' staging configurations for one fruit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HarvestPose {
    /// Gripper joints with its staging point at the fruit centre.
    pub gripper: IkSolution<3>,
    /// Fixer joints with its staging point at the peduncle grasp point.
    pub fixer: IkSolution<4>,
    /// The peduncle grasp point (mm, arm frame).
    pub peduncle_mm: Point3<f64>,
}

/// Why a fruit position cannot be harvested from where the vehicle is.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Infeasible {
    /// The gripper cannot stage at the fruit.
    #[error("gripper: {0}")]
    Gripper(Unreachable),
    /// The fixer cannot stage at the peduncle.
    #[error("fixer: {0}")]
    Fixer(Unreachable),
}

/// The robot model.
#[derive(Debug, Clone)]
pub struct Robot {
    /// Gripper arm kinematics.
    pub gripper: GripperIk,
    /// Fixer arm kinematics.
    pub fixer: FixerIk,
    gripper_body: ArmBody,
    fixer_body: ArmBody,
    /// Chassis obstacles.
    pub collision: CollisionModel,
    /// The camera.
    pub camera: Camera,
    /// Gripper stowed joints (rad).
    pub gripper_home: [f64; 3],
    /// Fixer stowed joints (rad).
    pub fixer_home: [f64; 4],
    /// Peduncle grasp point above the fruit centre (mm).
    pub peduncle_offset_mm: f64,
    /// "Up" (against gravity, level hover) in the arm base frame.
    pub up: Vector3<f64>,
}

fn chain<const N: usize>(cfg: &ArmConfig) -> DhChain<N> {
    DhChain {
        base: Vector3::from(cfg.base_mm),
        links: std::array::from_fn(|i| {
            let l = &cfg.links[i];
            DhLink {
                a: l.a_mm,
                d: l.d_mm,
                alpha: l.alpha_deg.to_radians(),
                min: l.limits_deg[0].to_radians(),
                max: l.limits_deg[1].to_radians(),
            }
        }),
    }
}

impl Robot {
    /// Builds the model from a configuration that passed [`Config::validate`]; checks what
    /// needs the model itself (stowed poses collision-free). `file` names it in messages.
    pub fn from_config(cfg: &Config, file: &str) -> Result<Self, ConfigError> {
        let a = &cfg.arms;
        // Up = -z of the body FRD frame (level hover), expressed in the arm frame.
        let up = cfg.mounting.rotation_matrix().inverse() * Vector3::new(0.0, 0.0, -1.0);
        let robot = Robot {
            gripper: GripperIk::new(chain::<3>(&a.gripper)),
            fixer: FixerIk::new(
                chain::<4>(&a.fixer),
                FixerPreference {
                    approach_weight: a.fixer_approach_weight,
                    margin_weight: a.fixer_margin_weight,
                    up,
                    yaw_samples: a.fixer_yaw_samples,
                },
            ),
            gripper_body: ArmBody::new(&a.gripper),
            fixer_body: ArmBody::new(&a.fixer),
            collision: CollisionModel::new(&cfg.chassis),
            camera: Camera::new(&cfg.camera),
            gripper_home: std::array::from_fn(|i| a.gripper.home_deg[i].to_radians()),
            fixer_home: std::array::from_fn(|i| a.fixer.home_deg[i].to_radians()),
            peduncle_offset_mm: a.peduncle_offset_mm,
            up,
        };
        let mut problems = Vec::new();
        if let Some(o) = robot.chassis_hit_gripper(&robot.gripper_home) {
            problems.push(Problem {
                key: "arms.gripper.home_deg".into(),
                message: format!("the stowed gripper collides with chassis shape '{o}'; choose a collision-free pose"),
            });
        }
        if let Some(o) = robot.chassis_hit_fixer(&robot.fixer_home) {
            problems.push(Problem {
                key: "arms.fixer.home_deg".into(),
                message: format!("the stowed fixer collides with chassis shape '{o}'; choose a collision-free pose"),
            });
        }
        if robot.arms_collide(&robot.gripper_home, &robot.fixer_home) {
            problems.push(Problem {
                key: "arms.fixer.home_deg".into(),
                message: "the stowed arms collide with each other; move one of the home poses"
                    .into(),
            });
        }
        if problems.is_empty() {
            Ok(robot)
        } else {
            Err(ConfigError::invalid(file, problems))
        }
    }

    /// Collision shapes of the gripper at `q`.
    pub fn gripper_shape(&self, q: &[f64; 3]) -> ArmShape {
        let pts = self.gripper.chain().joint_points(q);
        ArmShape::new(
            &pts,
            &self.gripper_body.link_radii,
            self.gripper_body.ee_radius,
        )
    }

    /// Collision shapes of the fixer at `q`.
    pub fn fixer_shape(&self, q: &[f64; 4]) -> ArmShape {
        let pts = self.fixer.chain().joint_points(q);
        ArmShape::new(&pts, &self.fixer_body.link_radii, self.fixer_body.ee_radius)
    }

    /// Name of the chassis shape the gripper touches at `q`, if any.
    pub fn chassis_hit_gripper(&self, q: &[f64; 3]) -> Option<&str> {
        self.collision
            .arm_vs_chassis(&self.gripper_shape(q))
            .map(|o| o.name.as_str())
    }

    /// Name of the chassis shape the fixer touches at `q`, if any.
    pub fn chassis_hit_fixer(&self, q: &[f64; 4]) -> Option<&str> {
        self.collision
            .arm_vs_chassis(&self.fixer_shape(q))
            .map(|o| o.name.as_str())
    }

    /// True when the arms touch each other at these configurations.
    pub fn arms_collide(&self, g: &[f64; 3], f: &[f64; 4]) -> bool {
        self.collision
            .arm_vs_arm(&self.gripper_shape(g), &self.fixer_shape(f))
    }

    /// Collision-free gripper IK (joint-limit margin preferred).
    pub fn solve_gripper(&self, target_mm: &Point3<f64>) -> Result<IkSolution<3>, Unreachable> {
        self.gripper
            .solve(target_mm, |q| match self.chassis_hit_gripper(q) {
                Some(o) => Err(format!("collides with chassis shape '{o}'")),
                None => Ok(()),
            })
    }

    /// Collision-free fixer IK (stated redundancy preference).
    pub fn solve_fixer(&self, target_mm: &Point3<f64>) -> Result<IkSolution<4>, Unreachable> {
        self.fixer
            .solve(target_mm, |q| match self.chassis_hit_fixer(q) {
                Some(o) => Err(format!("collides with chassis shape '{o}'")),
                None => Ok(()),
            })
    }

    /// Where the fixer grasps the peduncle of a fruit centred at `fruit_mm`.
    pub fn peduncle_point(&self, fruit_mm: &Point3<f64>) -> Point3<f64> {
        fruit_mm + self.up * self.peduncle_offset_mm
    }

    /// Staging configurations of both arms for a fruit: gripper at the fruit, fixer at the
    /// peduncle, neither touching the chassis nor each other.
    pub fn solve_harvest(&self, fruit_mm: &Point3<f64>) -> Result<HarvestPose, Infeasible> {
        let gripper = self.solve_gripper(fruit_mm).map_err(Infeasible::Gripper)?;
        let gshape = self.gripper_shape(&gripper.q);
        let ped = self.peduncle_point(fruit_mm);
        let fixer = self
            .fixer
            .solve(&ped, |q| {
                let fshape = self.fixer_shape(q);
                if let Some(o) = self.collision.arm_vs_chassis(&fshape) {
                    Err(format!("collides with chassis shape '{}'", o.name))
                } else if self.collision.arm_vs_arm(&gshape, &fshape) {
                    Err("collides with the gripper arm".into())
                } else {
                    Ok(())
                }
            })
            .map_err(Infeasible::Fixer)?;
        Ok(HarvestPose {
            gripper,
            fixer,
            peduncle_mm: ped,
        })
    }

    /// Workspace question for one voxel: is the gripper able to stage here without touching the
    /// chassis? Returns every collision-free in-limit configuration (for the pairing step).
    pub fn gripper_reach(&self, p: &Point3<f64>) -> (bool, Vec<[f64; 3]>) {
        match self.gripper.candidates(p) {
            Err(_) => (false, Vec::new()),
            Ok(_)
                if self
                    .collision
                    .ball_vs_chassis(p, self.gripper_body.ee_radius)
                    .is_some() =>
            {
                (true, Vec::new())
            }
            Ok(c) => (
                true,
                c.into_iter()
                    .filter(|q| self.chassis_hit_gripper(q).is_none())
                    .collect(),
            ),
        }
    }

    /// Workspace question for one voxel: can the fixer stage here without touching the chassis
    /// (and, when `gripper` configurations are given, without touching the gripper in one of them)?
    pub fn fixer_reach(&self, p: &Point3<f64>, gripper: &[[f64; 3]]) -> Reach<4> {
        if self
            .collision
            .ball_vs_chassis(p, self.fixer_body.ee_radius)
            .is_some()
        {
            return match self.fixer.any(p, |_| true) {
                Reach::Free(_) => Reach::Rejected,
                other => other,
            };
        }
        let gshapes: Vec<ArmShape> = gripper.iter().map(|g| self.gripper_shape(g)).collect();
        self.fixer.any(p, |q| {
            let f = self.fixer_shape(q);
            self.collision.arm_vs_chassis(&f).is_none()
                && (gshapes.is_empty() || gshapes.iter().any(|g| !self.collision.arm_vs_arm(g, &f)))
        })
    }
}
