//! Joints <-> servos: which servo ids drive each joint, how each is mounted (offset,
//! direction) and the joint's limits. Pure: angles in, servo positions out, and back.
//!
//! The first joint of each arm is two servos in tandem, always commanded together; the
//! gripper's fingers (iris) and wrist twist and the fixer's jaw are servos too. The serde
//! struct ([`ServoMapSpec`]) is what the YAML configuration will carry under `servos:`; its
//! [`ServoMapSpec::validate`] returns problems as `(key, message)` pairs.

use serde::{Deserialize, Serialize};
use std::fmt;

use super::bus::{ServoError, ServoPort};
use super::codec;

/// One servo of a joint: its id and how it is mounted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoMount {
    /// Bus id, 0..=253.
    pub id: u8,
    /// The servo's reading (degrees from its centre) when the joint is at 0.
    #[serde(default)]
    pub offset_deg: f64,
    /// The servo turns the joint's negative way (a tandem partner mounted facing the other).
    #[serde(default)]
    pub reversed: bool,
}

/// The servos of one joint and its limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointServos {
    /// One servo, or two in tandem (commanded together).
    pub servos: Vec<ServoMount>,
    /// Joint angle limits, degrees: `[min, max]`.
    pub limits_deg: [f64; 2],
}

/// The gripper arm's servos.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripperServos {
    /// The three arm joints, base first (the first in tandem).
    pub joints: Vec<JointServos>,
    /// The iris fingers: 0 = open.
    pub fingers: JointServos,
    /// The wrist twist.
    pub wrist: JointServos,
}

/// The fixer arm's servos.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FixerServos {
    /// The four arm joints, base first (the first in tandem).
    pub joints: Vec<JointServos>,
    /// The jaw: 0 = open.
    pub jaw: JointServos,
}

/// Every servo of the robot, as configured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoMapSpec {
    /// The gripper arm.
    pub gripper: GripperServos,
    /// The fixer arm.
    pub fixer: FixerServos,
}

/// A joint driven by servos.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Joint {
    /// Gripper arm joint `0..3` (0 = base).
    Gripper(usize),
    /// Fixer arm joint `0..4` (0 = base).
    Fixer(usize),
    /// The gripper's iris fingers.
    Fingers,
    /// The gripper's wrist twist.
    Wrist,
    /// The fixer's jaw.
    Jaw,
}

impl fmt::Display for Joint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Joint::Gripper(i) => write!(f, "gripper joint {}", i + 1),
            Joint::Fixer(i) => write!(f, "fixer joint {}", i + 1),
            Joint::Fingers => f.write_str("gripper fingers"),
            Joint::Wrist => f.write_str("gripper wrist"),
            Joint::Jaw => f.write_str("fixer jaw"),
        }
    }
}

/// Arm joints per arm (SPEC: gripper 3 DoF, fixer 4 DoF).
const GRIPPER_JOINTS: usize = 3;
const FIXER_JOINTS: usize = 4;

/// Why a joint cannot be commanded or read.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    /// The map has no such joint.
    #[error("{0}: no such joint")]
    NoSuchJoint(Joint),
    /// The angle is outside the joint's limits (or not a number); nothing was sent.
    #[error("{joint}: {angle_deg} deg is outside its limits [{min_deg}, {max_deg}] deg")]
    OutOfLimits {
        /// The joint.
        joint: Joint,
        /// The angle asked for.
        angle_deg: f64,
        /// Lower limit.
        min_deg: f64,
        /// Upper limit.
        max_deg: f64,
    },
    /// Servo `id` is not one of the joint's.
    #[error("{joint}: servo {id} does not drive it")]
    NotThisJoint {
        /// The joint.
        joint: Joint,
        /// The servo.
        id: u8,
    },
    /// The two servos of a tandem pair read angles too far apart to trust either.
    #[error("{joint}: its tandem servos disagree by {spread_deg:.1} deg (one stalled or slipped)")]
    TandemDisagrees {
        /// The joint.
        joint: Joint,
        /// How far apart they read (deg).
        spread_deg: f64,
    },
    /// A servo did not take the stop command.
    #[error("servo {id}: stop failed: {cause}")]
    Stop {
        /// The servo.
        id: u8,
        /// What the bus said.
        cause: ServoError,
    },
    /// The bus failed.
    #[error("{joint}: {cause}")]
    Servo {
        /// The joint.
        joint: Joint,
        /// What the bus said.
        cause: ServoError,
    },
}

fn problem(out: &mut Vec<(String, String)>, key: String, message: impl Into<String>) {
    out.push((key, message.into()));
}

impl JointServos {
    fn validate(&self, key: &str, tandem: bool, out: &mut Vec<(String, String)>) {
        let want = if tandem {
            "2 (the base joint is two servos in tandem)"
        } else {
            "1 or 2"
        };
        let ok = if tandem {
            self.servos.len() == 2
        } else {
            (1..=2).contains(&self.servos.len())
        };
        if !ok {
            problem(
                out,
                format!("{key}.servos"),
                format!("{} servos listed; expected {want}", self.servos.len()),
            );
        }
        let [lo, hi] = self.limits_deg;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            problem(
                out,
                format!("{key}.limits_deg"),
                format!("[{lo}, {hi}] must be two finite angles, min < max"),
            );
            return;
        }
        for (i, s) in self.servos.iter().enumerate() {
            let k = format!("{key}.servos[{i}]");
            if s.id > codec::MAX_ID {
                problem(
                    out,
                    format!("{k}.id"),
                    format!("{} is not a servo id (0..=253)", s.id),
                );
            }
            if !(-codec::MAX_DEG_FROM_CENTRE..=codec::MAX_DEG_FROM_CENTRE).contains(&s.offset_deg) {
                problem(
                    out,
                    format!("{k}.offset_deg"),
                    format!(
                        "{} must be within +-120 deg (the servo's range)",
                        s.offset_deg
                    ),
                );
                continue;
            }
            for limit in [lo, hi] {
                let at = servo_deg(s, limit);
                if at.abs() > codec::MAX_DEG_FROM_CENTRE + 1e-9 {
                    problem(
                        out,
                        format!("{key}.limits_deg"),
                        format!(
                            "at {limit} deg servo {} would be at {at:.1} deg, beyond its +-120 deg: \
                             narrow the limits or change offset_deg",
                            s.id
                        ),
                    );
                }
            }
        }
    }
}

/// The servo's angle from its centre for joint angle `joint_deg`.
fn servo_deg(s: &ServoMount, joint_deg: f64) -> f64 {
    s.offset_deg + if s.reversed { -joint_deg } else { joint_deg }
}

impl ServoMapSpec {
    /// Every joint with its key under `prefix` (e.g. `servos`).
    fn joints<'a>(&'a self, prefix: &str) -> Vec<(Joint, String, &'a JointServos)> {
        let mut v = Vec::new();
        for (i, j) in self.gripper.joints.iter().enumerate() {
            v.push((
                Joint::Gripper(i),
                format!("{prefix}.gripper.joints[{i}]"),
                j,
            ));
        }
        v.push((
            Joint::Fingers,
            format!("{prefix}.gripper.fingers"),
            &self.gripper.fingers,
        ));
        v.push((
            Joint::Wrist,
            format!("{prefix}.gripper.wrist"),
            &self.gripper.wrist,
        ));
        for (i, j) in self.fixer.joints.iter().enumerate() {
            v.push((Joint::Fixer(i), format!("{prefix}.fixer.joints[{i}]"), j));
        }
        v.push((Joint::Jaw, format!("{prefix}.fixer.jaw"), &self.fixer.jaw));
        v
    }

    /// Everything wrong with the map, as `(key, message)` with keys under `prefix`: joint
    /// counts (gripper 3, fixer 4), the base joints in tandem, ids valid and each used once,
    /// limits ordered and reachable by every servo from its offset. Empty when usable.
    pub fn validate(&self, prefix: &str) -> Vec<(String, String)> {
        let mut out = Vec::new();
        for (arm, n, want) in [
            ("gripper", self.gripper.joints.len(), GRIPPER_JOINTS),
            ("fixer", self.fixer.joints.len(), FIXER_JOINTS),
        ] {
            if n != want {
                problem(
                    &mut out,
                    format!("{prefix}.{arm}.joints"),
                    format!("{n} joints listed; the {arm} arm has {want}"),
                );
            }
        }
        let mut seen: Vec<(u8, String)> = Vec::new();
        for (joint, key, j) in self.joints(prefix) {
            let tandem = matches!(joint, Joint::Gripper(0) | Joint::Fixer(0));
            j.validate(&key, tandem, &mut out);
            for (i, s) in j.servos.iter().enumerate() {
                let k = format!("{key}.servos[{i}].id");
                if let Some((_, first)) = seen.iter().find(|(id, _)| *id == s.id) {
                    problem(
                        &mut out,
                        k,
                        format!("servo {} is already used at {first}", s.id),
                    );
                } else {
                    seen.push((s.id, k));
                }
            }
        }
        out
    }
}

/// A validated map: commands joints in degrees, reads them back.
#[derive(Debug, Clone, PartialEq)]
pub struct ServoMap {
    spec: ServoMapSpec,
}

impl ServoMap {
    /// Checks `spec` ([`ServoMapSpec::validate`], keys under `prefix`) and keeps it.
    pub fn new(spec: ServoMapSpec, prefix: &str) -> Result<Self, Vec<(String, String)>> {
        let problems = spec.validate(prefix);
        if problems.is_empty() {
            Ok(ServoMap { spec })
        } else {
            Err(problems)
        }
    }

    fn joint(&self, joint: Joint) -> Result<&JointServos, MapError> {
        let s = &self.spec;
        match joint {
            Joint::Gripper(i) => s.gripper.joints.get(i),
            Joint::Fixer(i) => s.fixer.joints.get(i),
            Joint::Fingers => Some(&s.gripper.fingers),
            Joint::Wrist => Some(&s.gripper.wrist),
            Joint::Jaw => Some(&s.fixer.jaw),
        }
        .ok_or(MapError::NoSuchJoint(joint))
    }

    /// The servo ids of `joint` (two for a tandem pair).
    pub fn ids(&self, joint: Joint) -> Result<Vec<u8>, MapError> {
        Ok(self.joint(joint)?.servos.iter().map(|s| s.id).collect())
    }

    /// Every servo id in the map.
    pub fn all_ids(&self) -> Vec<u8> {
        self.spec
            .joints("")
            .iter()
            .flat_map(|(_, _, j)| j.servos.iter().map(|s| s.id))
            .collect()
    }

    /// The servo positions (units) that put `joint` at `angle_deg`: one `(id, units)` per
    /// servo, both of a tandem pair. Refused outside the joint's limits.
    pub fn targets(&self, joint: Joint, angle_deg: f64) -> Result<Vec<(u8, u16)>, MapError> {
        let j = self.joint(joint)?;
        let [lo, hi] = j.limits_deg;
        if !(lo..=hi).contains(&angle_deg) {
            return Err(MapError::OutOfLimits {
                joint,
                angle_deg,
                min_deg: lo,
                max_deg: hi,
            });
        }
        Ok(j.servos
            .iter()
            .map(|s| (s.id, codec::deg_to_units(servo_deg(s, angle_deg))))
            .collect())
    }

    /// The joint angle (degrees) that servo `id`'s reading `units` means.
    pub fn angle_deg(&self, joint: Joint, id: u8, units: i16) -> Result<f64, MapError> {
        self.angle_from_servo_deg(joint, id, codec::units_to_deg(units))
    }

    /// The joint angle (degrees) of servo `id` standing at `servo_deg` from its centre (not
    /// rounded to whole units: what a simulator knows of its servos).
    pub fn angle_from_servo_deg(
        &self,
        joint: Joint,
        id: u8,
        servo_deg: f64,
    ) -> Result<f64, MapError> {
        let s = self
            .joint(joint)?
            .servos
            .iter()
            .find(|s| s.id == id)
            .ok_or(MapError::NotThisJoint { joint, id })?;
        let d = servo_deg - s.offset_deg;
        Ok(if s.reversed { -d } else { d })
    }

    /// Moves `joint` to `angle_deg` in `time_ms`: every servo of a tandem pair is sent its
    /// move back to back, with the same time, before anything else goes on the bus.
    pub fn move_joint(
        &self,
        port: &mut impl ServoPort,
        joint: Joint,
        angle_deg: f64,
        time_ms: u16,
    ) -> Result<(), MapError> {
        for (id, units) in self.targets(joint, angle_deg)? {
            port.move_to(id, units, time_ms)
                .map_err(|cause| MapError::Servo { joint, cause })?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const YAML: &str = "
gripper:
  joints:
    - servos: [{ id: 1 }, { id: 2, reversed: true }]
      limits_deg: [-90, 90]
    - { servos: [{ id: 3, offset_deg: 2.4 }], limits_deg: [-90, 90] }
    - { servos: [{ id: 4 }], limits_deg: [-90, 90] }
  fingers: { servos: [{ id: 5, offset_deg: -60 }], limits_deg: [0, 120] }
  wrist: { servos: [{ id: 6 }], limits_deg: [-120, 120] }
fixer:
  joints:
    - servos: [{ id: 11 }, { id: 12, reversed: true }]
      limits_deg: [-90, 90]
    - { servos: [{ id: 13 }], limits_deg: [-90, 90] }
    - { servos: [{ id: 14 }], limits_deg: [-90, 90] }
    - { servos: [{ id: 15 }], limits_deg: [-90, 90] }
  jaw: { servos: [{ id: 16 }], limits_deg: [0, 60] }
";

    fn spec() -> ServoMapSpec {
        serde_yaml::from_str(YAML).unwrap()
    }

    #[test]
    fn a_good_map_has_no_problems_and_maps_both_tandem_servos() {
        let m = ServoMap::new(spec(), "servos").unwrap();
        assert_eq!(m.ids(Joint::Gripper(0)).unwrap(), vec![1, 2]);
        assert_eq!(m.all_ids().len(), 12);
        // +30 deg: the reversed partner turns the other way.
        assert_eq!(
            m.targets(Joint::Gripper(0), 30.0).unwrap(),
            vec![(1, 625), (2, 375)]
        );
        // Offset 2.4 deg = 10 units.
        assert_eq!(m.targets(Joint::Gripper(1), 0.0).unwrap(), vec![(3, 510)]);
        assert_eq!(m.targets(Joint::Fingers, 0.0).unwrap(), vec![(5, 250)]);
        assert_eq!(m.targets(Joint::Fingers, 120.0).unwrap(), vec![(5, 750)]);
        for (id, u) in m.targets(Joint::Gripper(0), -47.5).unwrap() {
            let back = m.angle_deg(Joint::Gripper(0), id, u as i16).unwrap();
            assert!((back + 47.5).abs() <= 0.12 + 1e-9, "servo {id}: {back}");
        }
        assert!((m.angle_deg(Joint::Gripper(1), 3, 510).unwrap()).abs() < 1e-9);
    }

    #[test]
    fn commands_outside_the_limits_or_to_unknown_joints_are_refused() {
        let m = ServoMap::new(spec(), "servos").unwrap();
        let e = m.targets(Joint::Jaw, 61.0).unwrap_err();
        assert_eq!(
            e.to_string(),
            "fixer jaw: 61 deg is outside its limits [0, 60] deg"
        );
        assert!(m.targets(Joint::Jaw, f64::NAN).is_err());
        assert!(matches!(
            m.targets(Joint::Gripper(3), 0.0),
            Err(MapError::NoSuchJoint(Joint::Gripper(3)))
        ));
        assert!(matches!(
            m.angle_deg(Joint::Wrist, 1, 500),
            Err(MapError::NotThisJoint { id: 1, .. })
        ));
    }

    fn keys(s: &ServoMapSpec) -> Vec<String> {
        s.validate("servos").into_iter().map(|(k, _)| k).collect()
    }

    #[test]
    fn every_problem_is_named_by_its_key() {
        let mut s = spec();
        s.gripper.joints[0].servos.pop();
        assert_eq!(keys(&s), vec!["servos.gripper.joints[0].servos"]);

        let mut s = spec();
        s.fixer.joints.pop();
        assert_eq!(keys(&s), vec!["servos.fixer.joints"]);

        let mut s = spec();
        s.fixer.jaw.servos[0].id = 3;
        let p = s.validate("servos");
        assert_eq!(p.len(), 1);
        assert_eq!(p[0].0, "servos.fixer.jaw.servos[0].id");
        assert!(
            p[0].1.contains("servos.gripper.joints[1].servos[0].id"),
            "{}",
            p[0].1
        );

        let mut s = spec();
        s.gripper.wrist.servos[0].id = 254;
        assert_eq!(keys(&s), vec!["servos.gripper.wrist.servos[0].id"]);

        let mut s = spec();
        s.gripper.wrist.limits_deg = [10.0, -10.0];
        assert_eq!(keys(&s), vec!["servos.gripper.wrist.limits_deg"]);

        // An offset that pushes a limit past the servo's end.
        let mut s = spec();
        s.gripper.joints[2].servos[0].offset_deg = 40.0;
        let p = s.validate("servos");
        assert_eq!(p.len(), 1, "{p:?}");
        assert_eq!(p[0].0, "servos.gripper.joints[2].limits_deg");
        assert!(p[0].1.contains("130.0 deg"), "{}", p[0].1);

        let mut s = spec();
        s.gripper.joints[1].servos[0].offset_deg = f64::NAN;
        assert_eq!(
            keys(&s),
            vec!["servos.gripper.joints[1].servos[0].offset_deg"]
        );

        let mut s = spec();
        s.gripper.wrist.servos.clear();
        assert_eq!(keys(&s), vec!["servos.gripper.wrist.servos"]);

        assert!(ServoMap::new(s, "servos").is_err());
        assert!(
            serde_yaml::from_str::<ServoMapSpec>(&YAML.replace("reversed", "flipped")).is_err()
        );
    }

    #[test]
    fn a_tandem_pair_is_commanded_together_and_a_refused_move_sends_nothing() {
        let m = ServoMap::new(spec(), "servos").unwrap();
        let mut r = crate::servo::testing::Instant::default();
        m.move_joint(&mut r, Joint::Fixer(0), -12.0, 800).unwrap();
        assert_eq!(r.sent, vec![(11, 450, 800), (12, 550, 800)]);
        assert!(m.move_joint(&mut r, Joint::Fixer(0), 100.0, 800).is_err());
        assert_eq!(r.sent.len(), 2);
    }
}
