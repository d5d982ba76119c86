//! The `harvest` section of the configuration: the planner's settings (`harvest.planner`, the
//! [`PlannerConfig`] of [`crate::plan`]) and the sequence's (`harvest.sequence`, the
//! [`SequenceConfig`] of [`super::sequence`]). Validated here, against the arms' joint limits
//! and the servo map's tool limits too; turned into the run-time settings by `From`
//! ([`HarvestConfig::planner`], [`HarvestConfig::sequence`]).
//!
//! The fix delay is one key (`harvest.sequence.fix_delay_s`): the sequence waits it and the
//! planner's cycle-time estimate counts it, and two keys for one wait could disagree.

use serde::{Deserialize, Serialize};

use super::sequence::SequenceConfig;
use crate::config::{Problem, Validator};
use crate::model::robot::config::ArmsConfig;
use crate::plan::{Pauses, PlannerConfig, PlannerError};
use crate::servo::codec;
use crate::servo::map::{JointServos, ServoMapSpec};

/// The LX-16A's fastest joint speed: 0.16 s per 60 deg at 7.4 V, no load (data sheet). A
/// plan faster than this would fail its read-backs.
const MAX_JOINT_SPEED_DEG_S: f64 = 375.0;

/// The harvest of one fruit: how it is planned and how the sequence runs and checks it.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct HarvestConfig {
    /// Where the arms stage and how they get there.
    pub planner: PlannerSettings,
    /// The steps' tool angles, timings and read-back checks.
    pub sequence: SequenceSettings,
}

/// The planner's settings; each field is the [`PlannerConfig`] field of the same name.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerSettings {
    /// Joint speed limit (deg/s).
    pub joint_speed_deg_s: f64,
    /// Shortest time of any one phase's move (s).
    pub min_move_s: f64,
    /// How far short of its staging point each arm's approach pose is (mm).
    pub standoff_mm: f64,
    /// Shortest stand-off accepted where the full one is out of reach (mm).
    pub min_standoff_mm: f64,
    /// Spacing of the IK samples along the final straight-in move (mm).
    pub inline_step_mm: f64,
    /// Gripper joints where it drops the fruit (deg).
    pub deposit_deg: Vec<f64>,
    /// Largest motion bound of one collision-checked interval before halving (mm).
    pub sweep_step_mm: f64,
    /// Motion bound below which a touch of the inflated arm counts as a collision (mm).
    pub sweep_floor_mm: f64,
    /// Kept between each arm and the chassis or the other arm along every path (mm).
    pub path_clearance_mm: f64,
    /// Clearance beyond which more does not score better (mm).
    pub clearance_cap_mm: f64,
    /// Score weight of the clearance (per `clearance_cap_mm`).
    pub clearance_weight: f64,
    /// Score weight of the largest joint travel from the current pose (per rad).
    pub travel_weight: f64,
    /// Score weight of the fixer's jaw axis leaving the horizontal.
    pub horizontal_weight: f64,
    /// Fixer staging candidates evaluated in full per gripper branch.
    pub candidates: usize,
    /// Radius around the fruit searched for a place to bring it to (mm).
    pub reposition_radius_mm: f64,
    /// Depth into the task-feasible set wanted for that place (mm).
    pub reposition_depth_mm: f64,
    /// That place then moved this far inside where the full plan holds, where it can be (mm).
    pub hover_margin_mm: f64,
    /// Longest displacement suggested at once (m).
    pub max_step_m: f64,
    /// Nominal tool times, for the cycle-time estimate.
    pub pauses: PauseSettings,
}

/// Nominal end-effector times (s), the [`Pauses`] less the fix delay (which is
/// `harvest.sequence.fix_delay_s`).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PauseSettings {
    /// The fixer's jaw closes on the peduncle.
    pub fixer_close_s: f64,
    /// The iris closes around the fruit and the wrist twists it off.
    pub grasp_s: f64,
    /// The fixer's jaw opens.
    pub fixer_open_s: f64,
    /// The fingers open over the drop point.
    pub release_s: f64,
}

/// The sequence's settings; each field is the [`SequenceConfig`] field of the same name.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SequenceSettings {
    /// The fixer holds this long before the gripper moves in (s; `AVO_FIX_DELAY`).
    pub fix_delay_s: f64,
    /// The jaw closed (deg).
    pub jaw_closed_deg: f64,
    /// The iris closed (deg).
    pub fingers_closed_deg: f64,
    /// The wrist twist that detaches the fruit (deg).
    pub twist_deg: f64,
    /// Time of one tool motion (ms).
    pub tool_time_ms: u16,
    /// A closing tool counts as closed past this share of its stroke (and short of its end
    /// by more than `tool_tolerance_deg`: at its end it closed on nothing).
    pub close_accept: f64,
    /// An arm phase is reached when every joint is this close (deg).
    pub joint_tolerance_deg: f64,
    /// Inside a phase, the next segment goes out once every joint is this close to the
    /// waypoint it starts from (deg).
    pub waypoint_tolerance_deg: f64,
    /// A tool step is reached when the tool is this close to an opening or twist goal (deg).
    pub tool_tolerance_deg: f64,
    /// Time allowed after a step's nominal end for its read-back to agree (s).
    pub settle_s: f64,
    /// A refused correction is asked again for this long before the step fails (s).
    pub reach_wait_s: f64,
    /// The arms wait this long at most for a steady hover before they go out (s).
    pub steady_wait_s: f64,
    /// Correct each arm's move in from the latest vehicle pose just before it moves in
    /// (attitude and drift compensation); off only to measure what it gives.
    pub compensate: bool,
}

impl From<&HarvestConfig> for PlannerConfig {
    fn from(h: &HarvestConfig) -> Self {
        let p = &h.planner;
        PlannerConfig {
            joint_speed_deg_s: p.joint_speed_deg_s,
            min_move_s: p.min_move_s,
            standoff_mm: p.standoff_mm,
            min_standoff_mm: p.min_standoff_mm,
            inline_step_mm: p.inline_step_mm,
            deposit_deg: p.deposit_deg.clone(),
            sweep_step_mm: p.sweep_step_mm,
            sweep_floor_mm: p.sweep_floor_mm,
            path_clearance_mm: p.path_clearance_mm,
            clearance_cap_mm: p.clearance_cap_mm,
            clearance_weight: p.clearance_weight,
            travel_weight: p.travel_weight,
            horizontal_weight: p.horizontal_weight,
            candidates: p.candidates,
            pauses: Pauses {
                fixer_close_s: p.pauses.fixer_close_s,
                fix_delay_s: h.sequence.fix_delay_s,
                grasp_s: p.pauses.grasp_s,
                fixer_open_s: p.pauses.fixer_open_s,
                release_s: p.pauses.release_s,
            },
            reposition_radius_mm: p.reposition_radius_mm,
            reposition_depth_mm: p.reposition_depth_mm,
            hover_margin_mm: p.hover_margin_mm,
            max_step_m: p.max_step_m,
        }
    }
}

impl From<&HarvestConfig> for SequenceConfig {
    fn from(h: &HarvestConfig) -> Self {
        let s = &h.sequence;
        SequenceConfig {
            fix_delay_s: s.fix_delay_s,
            jaw_closed_deg: s.jaw_closed_deg,
            fingers_closed_deg: s.fingers_closed_deg,
            twist_deg: s.twist_deg,
            tool_time_ms: s.tool_time_ms,
            close_accept: s.close_accept,
            joint_tolerance_deg: s.joint_tolerance_deg,
            waypoint_tolerance_deg: s.waypoint_tolerance_deg,
            tool_tolerance_deg: s.tool_tolerance_deg,
            settle_s: s.settle_s,
            reach_wait_s: s.reach_wait_s,
            steady_wait_s: s.steady_wait_s,
            compensate: s.compensate,
        }
    }
}

impl HarvestConfig {
    /// The planner's settings.
    pub fn planner(&self) -> PlannerConfig {
        self.into()
    }

    /// The sequence's settings.
    pub fn sequence(&self) -> SequenceConfig {
        self.into()
    }

    /// What the planner refused in these settings ([`crate::plan::Planner::new`] also checks
    /// what needs the built robot, e.g. a drop pose clear of the chassis), as the setting of
    /// this section mounted at `key` (`harvest`): the YAML keys are the field names.
    pub fn planner_problem(key: &str, e: PlannerError) -> Problem {
        Problem {
            key: format!("{key}.planner.{}", e.key),
            message: e.message,
        }
    }

    /// Records every problem of the section mounted at `key` (`harvest`). The drop pose must
    /// lie within the joint limits of `arms` (mounted at `arms_key`), the tool angles within
    /// the servo limits of `map` (mounted at `map_key`).
    pub(crate) fn validate(
        &self,
        v: &mut Validator,
        key: &str,
        arms: &ArmsConfig,
        arms_key: &str,
        map: &ServoMapSpec,
        map_key: &str,
    ) {
        self.planner
            .validate(v, &format!("{key}.planner"), arms, arms_key);
        self.sequence
            .validate(v, &format!("{key}.sequence"), map, map_key);
    }
}

impl PlannerSettings {
    fn validate(&self, v: &mut Validator, key: &str, arms: &ArmsConfig, arms_key: &str) {
        let k = |name: &str| format!("{key}.{name}");
        let s = self.joint_speed_deg_s;
        if !(s > 0.0 && s <= MAX_JOINT_SPEED_DEG_S) {
            v.problem(
                k("joint_speed_deg_s"),
                format!(
                    "must be in (0, {MAX_JOINT_SPEED_DEG_S}] deg/s (got {s}): the LX-16A turns \
                     at most 60 deg in 0.16 s; 180 leaves room for the load"
                ),
            );
        }
        v.non_negative(&k("min_move_s"), self.min_move_s);
        v.positive(
            &k("min_standoff_mm"),
            self.min_standoff_mm,
            "the arms need room to come in straight; 20 is usual",
        );
        v.positive(&k("standoff_mm"), self.standoff_mm, "60 is usual");
        if self.standoff_mm < self.min_standoff_mm {
            v.problem(
                k("standoff_mm"),
                format!(
                    "{} mm is shorter than min_standoff_mm ({} mm): raise it or lower that",
                    self.standoff_mm, self.min_standoff_mm
                ),
            );
        }
        for (name, x, hint) in [
            ("inline_step_mm", self.inline_step_mm, "15 is usual"),
            ("sweep_step_mm", self.sweep_step_mm, "48 is usual"),
            ("sweep_floor_mm", self.sweep_floor_mm, "0.5 is usual"),
            ("clearance_cap_mm", self.clearance_cap_mm, "40 is usual"),
            (
                "reposition_radius_mm",
                self.reposition_radius_mm,
                "600 is usual",
            ),
            ("max_step_m", self.max_step_m, "1.0 is usual"),
        ] {
            v.positive(&k(name), x, hint);
        }
        for (name, x) in [
            ("path_clearance_mm", self.path_clearance_mm),
            ("clearance_weight", self.clearance_weight),
            ("travel_weight", self.travel_weight),
            ("horizontal_weight", self.horizontal_weight),
            ("reposition_depth_mm", self.reposition_depth_mm),
            ("hover_margin_mm", self.hover_margin_mm),
        ] {
            v.non_negative(&k(name), x);
        }
        if self.candidates == 0 {
            v.problem(k("candidates"), "must be at least 1; 6 is usual");
        }
        let p = &self.pauses;
        for (name, x) in [
            ("fixer_close_s", p.fixer_close_s),
            ("grasp_s", p.grasp_s),
            ("fixer_open_s", p.fixer_open_s),
            ("release_s", p.release_s),
        ] {
            v.non_negative(&k(&format!("pauses.{name}")), x);
        }
        self.validate_deposit(v, &k("deposit_deg"), arms, arms_key);
    }

    /// One angle per gripper joint, each within that joint's limits.
    fn validate_deposit(&self, v: &mut Validator, key: &str, arms: &ArmsConfig, arms_key: &str) {
        let links = &arms.gripper.links;
        if self.deposit_deg.len() != links.len() {
            v.problem(
                key,
                format!(
                    "{} angles given; the gripper has {} joints ({arms_key}.gripper.links)",
                    self.deposit_deg.len(),
                    links.len()
                ),
            );
            return;
        }
        for (i, (d, l)) in self.deposit_deg.iter().zip(links).enumerate() {
            let [lo, hi] = l.limits_deg;
            if !(*d >= lo && *d <= hi) {
                v.problem(
                    format!("{key}[{i}]"),
                    format!(
                        "{d} deg is outside the joint's limits [{lo}, {hi}] deg \
                         ({arms_key}.gripper.links[{i}].limits_deg): choose a drop pose within them"
                    ),
                );
            }
        }
    }
}

impl SequenceSettings {
    fn validate(&self, v: &mut Validator, key: &str, map: &ServoMapSpec, map_key: &str) {
        let k = |name: &str| format!("{key}.{name}");
        v.non_negative(&k("fix_delay_s"), self.fix_delay_s);
        // A closed tool stands on the far side of the open one (0 deg), inside the servo's
        // limits; the twist only inside them.
        for (name, deg, tool, servos, closes) in [
            (
                "jaw_closed_deg",
                self.jaw_closed_deg,
                "fixer.jaw",
                &map.fixer.jaw,
                true,
            ),
            (
                "fingers_closed_deg",
                self.fingers_closed_deg,
                "gripper.fingers",
                &map.gripper.fingers,
                true,
            ),
            (
                "twist_deg",
                self.twist_deg,
                "gripper.wrist",
                &map.gripper.wrist,
                false,
            ),
        ] {
            tool_angle(
                v,
                &k(name),
                deg,
                closes,
                servos,
                &format!("{map_key}.{tool}"),
            );
        }
        if !(1..=codec::MAX_TIME_MS).contains(&self.tool_time_ms) {
            v.problem(
                k("tool_time_ms"),
                format!(
                    "must be in 1..={} ms (got {}); 300 is usual",
                    codec::MAX_TIME_MS,
                    self.tool_time_ms
                ),
            );
        }
        let c = self.close_accept;
        if !(c > 0.0 && c <= 1.0) {
            v.problem(
                k("close_accept"),
                format!(
                    "must be in (0, 1] (got {c}): the share of the closing stroke that counts as \
                     closed on the fruit or peduncle; 0.5 is usual"
                ),
            );
        }
        v.positive(
            &k("joint_tolerance_deg"),
            self.joint_tolerance_deg,
            "2 is usual",
        );
        let (w, j) = (self.waypoint_tolerance_deg, self.joint_tolerance_deg);
        // Compared only with a valid joint tolerance (a bad one is reported on its own).
        let joint_ok = j > 0.0 && j.is_finite();
        if !(w > 0.0 && w.is_finite() && (w <= j || !joint_ok)) {
            v.problem(
                k("waypoint_tolerance_deg"),
                format!(
                    "must be above 0 and at most joint_tolerance_deg ({}) (got {w}): a servo is \
                     this close to a waypoint before the next segment goes out; 1 is usual",
                    self.joint_tolerance_deg
                ),
            );
        }
        v.positive(
            &k("tool_tolerance_deg"),
            self.tool_tolerance_deg,
            "3 is usual",
        );
        let tol = self.tool_tolerance_deg;
        for (name, deg) in [
            ("jaw_closed_deg", self.jaw_closed_deg),
            ("fingers_closed_deg", self.fingers_closed_deg),
        ] {
            // Compared only with valid parts (a bad one is reported on its own).
            let window = deg * (1.0 - c);
            let parts_ok = tol > 0.0 && deg > 0.0 && c > 0.0 && c <= 1.0;
            if parts_ok && tol >= window {
                v.problem(
                    k("tool_tolerance_deg"),
                    format!(
                        "must be under {name} x (1 - close_accept) ({window:.1} deg; got {tol}): \
                         a closing read back within it of its goal closed on nothing, so no \
                         reading would count as holding; 3 is usual"
                    ),
                );
            }
        }
        v.positive(&k("settle_s"), self.settle_s, "0.6 is usual");
        v.non_negative(&k("reach_wait_s"), self.reach_wait_s);
        v.non_negative(&k("steady_wait_s"), self.steady_wait_s);
    }
}

/// `deg` (at `key`) must be within the limits of the tool's `servos` (at `servos_key`); a
/// closing angle must be above 0, where the sequence opens the tool.
fn tool_angle(
    v: &mut Validator,
    key: &str,
    deg: f64,
    closes: bool,
    servos: &JointServos,
    servos_key: &str,
) {
    let [lo, hi] = servos.limits_deg;
    if !(deg >= lo && deg <= hi) {
        v.problem(
            key,
            format!(
                "{deg} deg is outside the servo limits [{lo}, {hi}] deg \
                 ({servos_key}.limits_deg): the servos would refuse it; choose an angle within them"
            ),
        );
    } else if closes && deg <= 0.0 {
        v.problem(
            key,
            format!("must be > 0 deg (got {deg}): 0 is open, the closed tool turns past it"),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Config, ConfigError, DEFAULT_YAML};

    /// The problems' keys when `from` is replaced by `to` in the default file.
    fn invalid_keys(from: &str, to: &str) -> Vec<String> {
        let text = DEFAULT_YAML.replacen(from, to, 1);
        assert_ne!(text, DEFAULT_YAML, "the default config has {from:?}");
        match Config::from_yaml(&text, "t.yaml") {
            Err(ConfigError::Invalid { file, problems }) => {
                assert_eq!(file, "t.yaml");
                problems.into_iter().map(|p| p.key).collect()
            }
            other => panic!("expected an invalid setting, got {other:?}"),
        }
    }

    #[test]
    fn the_shipped_values_are_the_code_defaults() {
        let c = Config::builtin().unwrap();
        assert_eq!(c.harvest.planner(), PlannerConfig::default());
        assert_eq!(c.harvest.sequence(), SequenceConfig::default());
        let literal = Config::from_yaml(
            include_str!("../../config/paper-literal-camera.yaml"),
            "paper-literal-camera.yaml",
        )
        .unwrap();
        assert_eq!(literal.harvest, c.harvest);
    }

    #[test]
    fn compensation_can_be_switched_off() {
        let text = DEFAULT_YAML.replace("compensate: true", "compensate: false");
        let c = Config::from_yaml(&text, "t.yaml").unwrap();
        assert!(!c.harvest.sequence().compensate);
    }

    #[test]
    fn every_bad_planner_setting_is_named_by_its_key() {
        for (from, to, key) in [
            (
                "joint_speed_deg_s: 180",
                "joint_speed_deg_s: 0",
                "harvest.planner.joint_speed_deg_s",
            ),
            (
                "joint_speed_deg_s: 180",
                "joint_speed_deg_s: 500",
                "harvest.planner.joint_speed_deg_s",
            ),
            (
                "standoff_mm: 60",
                "standoff_mm: 10",
                "harvest.planner.standoff_mm",
            ),
            (
                "min_standoff_mm: 20",
                "min_standoff_mm: 0",
                "harvest.planner.min_standoff_mm",
            ),
            (
                "deposit_deg: [60, 0, 45]",
                "deposit_deg: [60, 0]",
                "harvest.planner.deposit_deg",
            ),
            (
                "deposit_deg: [60, 0, 45]",
                "deposit_deg: [60, 0, 95]",
                "harvest.planner.deposit_deg[2]",
            ),
            (
                "candidates: 6",
                "candidates: 0",
                "harvest.planner.candidates",
            ),
            (
                "grasp_s: 1.0",
                "grasp_s: -1",
                "harvest.planner.pauses.grasp_s",
            ),
            (
                "sweep_floor_mm: 0.5",
                "sweep_floor_mm: .nan",
                "harvest.planner.sweep_floor_mm",
            ),
            (
                "path_clearance_mm: 1.0",
                "path_clearance_mm: -1",
                "harvest.planner.path_clearance_mm",
            ),
            (
                "hover_margin_mm: 20",
                "hover_margin_mm: -5",
                "harvest.planner.hover_margin_mm",
            ),
        ] {
            assert_eq!(invalid_keys(from, to), vec![key], "{to}");
        }
    }

    #[test]
    fn every_bad_sequence_setting_is_named_by_its_key() {
        for (from, to, key) in [
            (
                "fix_delay_s: 0.2",
                "fix_delay_s: -0.1",
                "harvest.sequence.fix_delay_s",
            ),
            (
                "jaw_closed_deg: 50",
                "jaw_closed_deg: 70",
                "harvest.sequence.jaw_closed_deg",
            ),
            (
                "fingers_closed_deg: 80",
                "fingers_closed_deg: 0",
                "harvest.sequence.fingers_closed_deg",
            ),
            (
                "twist_deg: 100",
                "twist_deg: 120",
                "harvest.sequence.twist_deg",
            ),
            (
                "tool_time_ms: 300",
                "tool_time_ms: 0",
                "harvest.sequence.tool_time_ms",
            ),
            (
                "close_accept: 0.5",
                "close_accept: 1.5",
                "harvest.sequence.close_accept",
            ),
            (
                "close_accept: 0.5",
                "close_accept: 0",
                "harvest.sequence.close_accept",
            ),
            (
                "joint_tolerance_deg: 2.0",
                "joint_tolerance_deg: 0",
                "harvest.sequence.joint_tolerance_deg",
            ),
            (
                "waypoint_tolerance_deg: 1.0",
                "waypoint_tolerance_deg: 0",
                "harvest.sequence.waypoint_tolerance_deg",
            ),
            (
                "waypoint_tolerance_deg: 1.0",
                "waypoint_tolerance_deg: 5",
                "harvest.sequence.waypoint_tolerance_deg",
            ),
            (
                "tool_tolerance_deg: 3.0",
                "tool_tolerance_deg: -3",
                "harvest.sequence.tool_tolerance_deg",
            ),
            (
                "tool_tolerance_deg: 3.0",
                "tool_tolerance_deg: 30",
                "harvest.sequence.tool_tolerance_deg",
            ),
            ("settle_s: 0.6", "settle_s: 0", "harvest.sequence.settle_s"),
            (
                "reach_wait_s: 3.0",
                "reach_wait_s: -1",
                "harvest.sequence.reach_wait_s",
            ),
            (
                "steady_wait_s: 3.0",
                "steady_wait_s: -1",
                "harvest.sequence.steady_wait_s",
            ),
        ] {
            assert_eq!(invalid_keys(from, to), vec![key], "{to}");
        }
    }

    #[test]
    fn a_tool_angle_beyond_the_servo_map_names_both_keys() {
        let text = DEFAULT_YAML.replacen("jaw_closed_deg: 50", "jaw_closed_deg: 70", 1);
        let e = Config::from_yaml(&text, "t.yaml").unwrap_err().to_string();
        assert!(
            e.contains("t.yaml")
                && e.contains("harvest.sequence.jaw_closed_deg")
                && e.contains("servos.map.fixer.jaw.limits_deg"),
            "{e}"
        );
    }

    #[test]
    fn a_planner_refusal_is_named_by_its_yaml_key() {
        let p = HarvestConfig::planner_problem(
            "harvest",
            PlannerError {
                key: "deposit_deg",
                message: "the gripper collides with 'body' there".into(),
            },
        );
        assert_eq!(p.key, "harvest.planner.deposit_deg");
    }
}
