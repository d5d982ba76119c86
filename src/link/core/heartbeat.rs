//! Heartbeats: ours at 1 Hz (MAV_TYPE_ONBOARD_CONTROLLER), and the autopilot's, which give
//! its identity and flavour, say the link is up, and carry the flight mode whose change away
//! from the offboard mode is a pilot takeover. The link is lost when nothing at all came from
//! the autopilot for `link.heartbeat_timeout_s`: its heartbeats or, once they were heard, any
//! of its frames (at 30 % loss three heartbeats in a row go missing within a minute).

use mavlink::dialects::ardupilotmega::{self as apm, MavMessage};

use super::{Core, Event};
use crate::link::flavour::Flavour;
use crate::link::safety::StopReason;
use crate::time::Timestamp;

/// Where the vehicle's mode stands with respect to our control.
#[derive(Debug, Clone, Copy, PartialEq)]
enum OffboardWatch {
    /// Not in control: modes are the pilot's business.
    Idle,
    /// In control, the vehicle not yet seen in the offboard mode (our mode switch is on its
    /// way): a change to any mode other than the one it was in is the pilot's.
    Awaiting { mode_before: u32 },
    /// In control and seen in the offboard mode: leaving it is a takeover.
    Offboard,
}

/// Heartbeat bookkeeping.
#[derive(Debug)]
pub(super) struct HeartbeatState {
    next_ours: Timestamp,
    /// When the autopilot was last heard (a heartbeat, or any frame once the link is up).
    pub(super) last_fc: Option<Timestamp>,
    watch: OffboardWatch,
}

impl HeartbeatState {
    pub(super) fn new(now: Timestamp) -> Self {
        Self {
            next_ours: now,
            last_fc: None,
            watch: OffboardWatch::Idle,
        }
    }
}

impl Core {
    pub(super) fn heartbeat_tick(&mut self, now: Timestamp) {
        if now < self.heartbeat.next_ours {
            return;
        }
        self.heartbeat.next_ours = now.offset_secs(1.0);
        let msg = MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: apm::MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: apm::MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: apm::MavModeFlag::empty(),
            system_status: if self.safety.in_control {
                apm::MavState::MAV_STATE_ACTIVE
            } else {
                apm::MavState::MAV_STATE_STANDBY
            },
            mavlink_version: 3,
        });
        self.send(&msg);
    }

    /// Control was just taken: watch for the switch to the offboard mode.
    pub(super) fn watch_offboard(&mut self) {
        let f = self.status.flavour;
        self.heartbeat.watch = if f.is_some_and(|f| f.is_offboard(self.status.custom_mode)) {
            OffboardWatch::Offboard
        } else {
            OffboardWatch::Awaiting {
                mode_before: self.status.custom_mode,
            }
        };
    }

    /// The autopilot accepted a mode switch: if it was to the offboard mode while we await
    /// it, the vehicle is offboard now, whatever the next heartbeat still shows (a pilot
    /// who switches back before that heartbeat is taking over).
    pub(super) fn mode_switch_accepted(&mut self, param2: f32, param3: f32) {
        let Some(f) = self.status.flavour else { return };
        let awaiting = matches!(self.heartbeat.watch, OffboardWatch::Awaiting { .. });
        if awaiting && f.is_offboard(f.mode_from_params(param2, param3)) {
            self.heartbeat.watch = OffboardWatch::Offboard;
        }
    }

    /// Control ended: modes are no longer ours to watch.
    pub(super) fn unwatch_offboard(&mut self) {
        self.heartbeat.watch = OffboardWatch::Idle;
    }

    pub(super) fn check_link(&mut self, now: Timestamp) {
        let Some(last) = self.heartbeat.last_fc else {
            return;
        };
        if self.status.link_up && now.secs_since(last) > self.cfg.heartbeat_timeout_s {
            self.status.link_up = false;
            self.status.link_losses += 1;
            self.stop(StopReason::LinkLost, now);
            // Commands in flight cannot be answered any more.
            self.fail_pending(super::LinkError::NoLink);
        }
    }

    pub(super) fn on_fc_heartbeat(&mut self, sys: u8, hb: &apm::HEARTBEAT_DATA, now: Timestamp) {
        let Some(flavour) = Flavour::from_autopilot(hb.autopilot) else {
            return;
        };
        if self.status.system_id.is_some_and(|s| s != sys) {
            return;
        }
        self.heartbeat.last_fc = Some(now);
        let was_up = self.status.link_up;
        self.status.system_id = Some(sys);
        self.status.flavour = Some(flavour);
        self.status.link_up = true;
        self.status.armed = hb
            .base_mode
            .contains(apm::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
        self.status.custom_mode = hb.custom_mode;
        if !was_up {
            self.emit(Event::Connected {
                system_id: sys,
                flavour,
            });
            self.request_streams(now);
            self.replay_unheard();
        }
        let offboard = flavour.is_offboard(hb.custom_mode);
        let takeover = match self.heartbeat.watch {
            OffboardWatch::Idle => false,
            OffboardWatch::Offboard => !offboard,
            // Before our switch shows, the old mode is expected; any third mode is the pilot.
            OffboardWatch::Awaiting { mode_before } => !offboard && hb.custom_mode != mode_before,
        };
        if offboard && self.heartbeat.watch != OffboardWatch::Idle {
            self.heartbeat.watch = OffboardWatch::Offboard;
        }
        if takeover {
            let mode = flavour.mode_name(hb.custom_mode);
            self.stop(StopReason::PilotTakeover { mode }, now);
        }
    }
}
