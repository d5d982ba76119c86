//! The `link` section of the configuration: where the flight controller is, who may command
//! the companion, how telemetry and setpoints are paced, signing. Validated here, used by
//! [`super::core`] and [`super::driver`].

use serde::{Deserialize, Serialize};

use crate::config::Validator;

/// The flight-controller link and the ground-station side of the companion.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct LinkConfig {
    /// Connection string: serial:PORT:BAUD, udpin:, udpout:, tcpout:, tcpin:HOST:PORT.
    pub fc: String,
    /// System id used until the autopilot's heartbeat is heard (then the autopilot's).
    pub system_id: u8,
    /// The companion's component id (MAV_COMP_ID_ONBOARD_COMPUTER = 191).
    pub component_id: u8,
    /// Link lost after this long without a frame from the autopilot (its heartbeats, or any of
    /// its frames once the link is up) (s).
    pub heartbeat_timeout_s: f64,
    /// Telemetry rates requested from the autopilot.
    pub stream_rates_hz: StreamRates,
    /// Position setpoints per second while the companion is in control.
    pub setpoint_rate_hz: f64,
    /// Ground-station system ids whose commands are accepted.
    pub gcs_system_ids: Vec<u8>,
    /// Folder for `.tlog` files (one per run); none = no log.
    #[serde(default)]
    pub tlog_dir: Option<String>,
    /// Where operator-set parameters are kept; none = defaults every start.
    #[serde(default)]
    pub params_file: Option<String>,
    /// MAVLink 2 message signing; none = unsigned.
    #[serde(default)]
    pub signing: Option<SigningSettings>,
}

/// MAVLink 2 signing of the companion's link.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SigningSettings {
    /// File holding the 32-byte secret key as 64 hex digits (the same key as the GCS's).
    pub key_file: String,
    /// Refuse operator commands and parameter changes that are not signed with the key.
    pub require_signed_commands: bool,
}

/// Requested telemetry rates (Hz).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct StreamRates {
    /// ATTITUDE.
    pub attitude: f64,
    /// LOCAL_POSITION_NED.
    pub local_position: f64,
    /// GLOBAL_POSITION_INT.
    pub global_position: f64,
    /// SYS_STATUS.
    pub sys_status: f64,
    /// EXTENDED_SYS_STATE.
    pub extended_sys_state: f64,
}

impl LinkConfig {
    /// Adds every problem of this section to `v`, keys under `prefix`.
    pub(crate) fn validate(&self, v: &mut Validator, prefix: &str) {
        let l = self;
        if let Err(e) = l.fc.parse::<crate::io::address::LinkAddress>() {
            v.problem(format!("{prefix}.fc"), e.to_string());
        }
        if l.system_id == 0 {
            v.problem(
                format!("{prefix}.system_id"),
                "must be 1..=255 (0 is broadcast)",
            );
        }
        if l.component_id == 0 || l.component_id == 1 {
            v.problem(
                format!("{prefix}.component_id"),
                format!(
                    "{} is broadcast or the autopilot; the companion uses 191",
                    l.component_id
                ),
            );
        }
        if !(0.5..=30.0).contains(&l.heartbeat_timeout_s) {
            v.problem(
                format!("{prefix}.heartbeat_timeout_s"),
                format!(
                    "must be in [0.5, 30] s (got {}); 3 s is usual",
                    l.heartbeat_timeout_s
                ),
            );
        }
        let r = &l.stream_rates_hz;
        if !(r.attitude >= 50.0 && r.attitude <= 400.0) {
            v.problem(
                format!("{prefix}.stream_rates_hz.attitude"),
                format!(
                    "must be in [50, 400] Hz (got {}): pose interpolation at capture time needs it",
                    r.attitude
                ),
            );
        }
        if !(r.local_position >= 20.0 && r.local_position <= 200.0) {
            v.problem(
                format!("{prefix}.stream_rates_hz.local_position"),
                format!("must be in [20, 200] Hz (got {})", r.local_position),
            );
        }
        for (k, x) in [
            ("global_position", r.global_position),
            ("sys_status", r.sys_status),
            ("extended_sys_state", r.extended_sys_state),
        ] {
            if !(x > 0.0 && x <= 100.0) {
                v.problem(
                    format!("link.stream_rates_hz.{k}"),
                    format!("must be in (0, 100] Hz (got {x})"),
                );
            }
        }
        if !(10.0..=50.0).contains(&l.setpoint_rate_hz) {
            v.problem(
                format!("{prefix}.setpoint_rate_hz"),
                format!(
                    "must be in [10, 50] Hz (got {}); offboard control needs >= 10 Hz",
                    l.setpoint_rate_hz
                ),
            );
        }
        if l.gcs_system_ids.is_empty() || l.gcs_system_ids.contains(&0) {
            v.problem(format!("{prefix}.gcs_system_ids"), "list the ground stations' system ids (1..=255), e.g. [255] for QGroundControl and MAVProxy");
        }
    }
}
