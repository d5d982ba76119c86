//! The `servos` section of the configuration: the serial bus the LX-16A servos hang on, and
//! which servo drives which joint ([`super::map::ServoMapSpec`]). Validated here, and against
//! the robot model's joint limits (every joint's range and stowed angle within its servo
//! limits); the map itself is built by [`super::map::ServoMap::new`].

use serde::{Deserialize, Serialize};

use super::bus::DEFAULT_BAUD;
use super::map::{JointServos, ServoMapSpec};
use crate::config::Validator;
use crate::model::robot::config::{ArmConfig, ArmsConfig};

fn default_baud() -> u32 {
    DEFAULT_BAUD
}

/// The arm servos.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServosConfig {
    /// Serial port of the bus adapter (a pseudo-terminal path in SITL).
    pub port: String,
    /// Bus speed; LX-16A servos talk at 115200.
    #[serde(default = "default_baud")]
    pub baud: u32,
    /// Servo ids, mounting and limits per joint.
    pub map: ServoMapSpec,
}

impl ServosConfig {
    /// Adds every problem of this section to `v`, keys under `prefix`.
    pub(crate) fn validate(&self, v: &mut Validator, prefix: &str) {
        if self.port.trim().is_empty() {
            v.problem(
                format!("{prefix}.port"),
                "name the bus adapter's serial port, e.g. /dev/ttyUSB0",
            );
        }
        if !(9_600..=1_000_000).contains(&self.baud) {
            v.problem(
                format!("{prefix}.baud"),
                format!(
                    "must be in [9600, 1000000] (got {}); LX-16A servos use 115200",
                    self.baud
                ),
            );
        }
        for (key, message) in self.map.validate(&format!("{prefix}.map")) {
            v.problem(key, message);
        }
    }

    /// The robot model must never plan a joint angle the servo map refuses: records a
    /// problem for each joint of `arms` (mounted at `arms_key`) whose range reaches beyond
    /// its servo limits here (keys under `prefix`), and for each stowed angle outside them.
    pub(crate) fn validate_against_arms(
        &self,
        v: &mut Validator,
        prefix: &str,
        arms: &ArmsConfig,
        arms_key: &str,
    ) {
        for (name, arm, joints) in [
            ("gripper", &arms.gripper, &self.map.gripper.joints),
            ("fixer", &arms.fixer, &self.map.fixer.joints),
        ] {
            let arm_key = format!("{arms_key}.{name}");
            let map_key = format!("{prefix}.map.{name}.joints");
            joints_within_servos(v, arm, &arm_key, joints, &map_key);
        }
    }
}

/// An angle range that the sections' own checks accept; others are reported there.
fn is_range([lo, hi]: [f64; 2]) -> bool {
    lo.is_finite() && hi.is_finite() && lo < hi
}

fn joints_within_servos(
    v: &mut Validator,
    arm: &ArmConfig,
    arm_key: &str,
    joints: &[JointServos],
    map_key: &str,
) {
    // Each section checks its joint count against the arm's DoF (gripper 3, fixer 4), so
    // counts that differ are already reported; the joints compared here are those of both.
    // The same for a stowed pose without one angle per joint.
    let home = (arm.home_deg.len() == arm.links.len()).then_some(&arm.home_deg);
    for (i, (link, servos)) in arm.links.iter().zip(joints).enumerate() {
        let [slo, shi] = servos.limits_deg;
        if !is_range(servos.limits_deg) {
            continue;
        }
        let servo_key = format!("{map_key}[{i}].limits_deg");
        let [lo, hi] = link.limits_deg;
        if is_range(link.limits_deg) && (lo < slo || hi > shi) {
            v.problem(
                format!("{arm_key}.links[{i}].limits_deg"),
                format!(
                    "[{lo}, {hi}] deg reaches beyond the servo limits [{slo}, {shi}] deg \
                     ({servo_key}): the planner could choose an angle the servos refuse; narrow \
                     this range to within them, or widen those if the servos can turn that far"
                ),
            );
        }
        if let Some(h) = home.map(|home| home[i]) {
            if !(h >= slo && h <= shi) {
                v.problem(
                    format!("{arm_key}.home_deg[{i}]"),
                    format!(
                        "{h} deg is outside the servo limits [{slo}, {shi}] deg ({servo_key}): \
                         the arm could not be stowed; choose a stowed angle within them"
                    ),
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::config::{Config, ConfigError, Problem, DEFAULT_YAML};

    /// The problems found when `from` is replaced by `to` in the default file.
    fn problems(from: &str, to: &str) -> Vec<Problem> {
        let text = DEFAULT_YAML.replacen(from, to, 1);
        assert_ne!(text, DEFAULT_YAML, "the default config has {from:?}");
        match Config::from_yaml(&text, "t.yaml") {
            Err(ConfigError::Invalid { problems, .. }) => problems,
            other => panic!("expected an invalid setting, got {other:?}"),
        }
    }

    fn keys(problems: &[Problem]) -> Vec<&str> {
        problems.iter().map(|p| p.key.as_str()).collect()
    }

    #[test]
    fn a_robot_joint_wider_than_its_servos_names_both_keys() {
        let p = problems(
            "alpha_deg: -90.0, limits_deg: [-90, 90]",
            "alpha_deg: -90.0, limits_deg: [-90, 100]",
        );
        assert_eq!(keys(&p), vec!["arms.gripper.links[1].limits_deg"]);
        assert!(
            p[0].message
                .contains("servos.map.gripper.joints[1].limits_deg"),
            "{}",
            p[0]
        );
    }

    #[test]
    fn servo_limits_narrower_than_the_robot_joint_are_refused() {
        let p = problems(
            "{ servos: [{ id: 15 }], limits_deg: [-90, 90] }",
            "{ servos: [{ id: 15 }], limits_deg: [-80, 80] }",
        );
        assert_eq!(keys(&p), vec!["arms.fixer.links[3].limits_deg"]);
        assert!(
            p[0].message
                .contains("servos.map.fixer.joints[3].limits_deg"),
            "{}",
            p[0]
        );
    }

    #[test]
    fn a_stowed_angle_outside_the_servo_limits_is_named() {
        // The gripper stows its base joint at 85 deg.
        let p = problems(
            "servos: [{ id: 1 }, { id: 2, reversed: true }], limits_deg: [-90, 90]",
            "servos: [{ id: 1 }, { id: 2, reversed: true }], limits_deg: [-80, 80]",
        );
        assert_eq!(
            keys(&p),
            vec![
                "arms.gripper.links[0].limits_deg",
                "arms.gripper.home_deg[0]"
            ]
        );
        assert!(
            p[1].message
                .contains("servos.map.gripper.joints[0].limits_deg"),
            "{}",
            p[1]
        );
    }

    #[test]
    fn a_servo_map_short_of_a_joint_is_reported_once() {
        let p = problems(
            "        - { servos: [{ id: 15 }], limits_deg: [-90, 90] }\n",
            "",
        );
        assert_eq!(keys(&p), vec!["servos.map.fixer.joints"]);
    }

    #[test]
    fn a_servo_id_used_twice_is_named_with_its_key() {
        let text = DEFAULT_YAML.replacen("id: 3,", "id: 4,", 1);
        assert_ne!(text, DEFAULT_YAML, "the default map lists id 3");
        let e = Config::from_yaml(&text, "t.yaml").unwrap_err().to_string();
        assert!(e.contains("t.yaml") && e.contains("servos.map."), "{e}");
    }

    #[test]
    fn a_bad_baud_rate_is_refused() {
        let text = DEFAULT_YAML.replace("baud: 115200", "baud: 12");
        let e = Config::from_yaml(&text, "t.yaml").unwrap_err().to_string();
        assert!(e.contains("servos.baud") && e.contains("115200"), "{e}");
    }
}
