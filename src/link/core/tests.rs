//! The link core driven by hand: frames in, frames out, simulated time, no sockets.

use super::*;
use crate::config::{Config, SigningSettings};
use crate::link::codec::{decode, encode};
use mavlink::dialects::ardupilotmega::{CopterMode, MavAutopilot, MavModeFlag};
use std::time::Duration;

const GCS: u8 = 255;

fn t0() -> Timestamp {
    Timestamp::from_unix_us(1_800_000_000_000_000)
}

/// A core, the time, and everything it has sent so far.
struct Bench {
    core: Core,
    now: Timestamp,
    sent: Vec<(MavHeader, MavMessage, Vec<u8>)>,
    other: Vec<Output>,
    flavour: Flavour,
    mode: u32,
}

impl Bench {
    fn new(flavour: Flavour) -> Self {
        Self::with(flavour, |_| {}, None, None)
    }

    fn with(
        flavour: Flavour,
        tweak: impl FnOnce(&mut LinkConfig),
        signing: Option<SigningData>,
        operator: Option<mpsc::Sender<OperatorRequest>>,
    ) -> Self {
        let mut cfg = Config::builtin().unwrap().link;
        cfg.params_file = None;
        tweak(&mut cfg);
        // Values that persist when the config names a file (one that does not exist yet).
        let params = match &cfg.params_file {
            Some(f) => Params::load(std::path::Path::new(f)).unwrap(),
            None => Params::defaults(),
        };
        let mode = match flavour {
            Flavour::ArduPilot => CopterMode::COPTER_MODE_STABILIZE as u32,
            Flavour::Px4 => flavour.hold_mode(),
        };
        Self {
            core: Core::new(cfg, params, signing, operator, t0()),
            now: t0(),
            sent: Vec::new(),
            other: Vec::new(),
            flavour,
            mode,
        }
    }

    fn take(&mut self, outputs: Vec<Output>) {
        for o in outputs {
            match o {
                Output::Send(f) => {
                    let (h, m) = decode(&f).expect("the core sends valid frames");
                    self.sent.push((h, m, f));
                }
                other => self.other.push(other),
            }
        }
    }

    fn input(&mut self, i: Input) {
        let out = self.core.handle(i, self.now);
        self.take(out);
    }

    fn frame(&mut self, sys: u8, comp: u8, msg: &MavMessage) {
        let h = MavHeader {
            system_id: u32::from(sys),
            component_id: comp,
            sequence: 0,
        };
        self.input(Input::Frame(encode(h, msg)));
    }

    fn autopilot_sends(&mut self, msg: &MavMessage) {
        self.frame(1, AUTOPILOT_COMPONENT, msg);
    }

    fn heartbeat(&mut self) {
        let autopilot = match self.flavour {
            Flavour::ArduPilot => MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            Flavour::Px4 => MavAutopilot::MAV_AUTOPILOT_PX4,
        };
        let hb = MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
            custom_mode: self.mode,
            mavtype: apm::MavType::MAV_TYPE_QUADROTOR,
            autopilot,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
            system_status: apm::MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        self.autopilot_sends(&hb);
    }

    /// Lets `secs` pass in 20 ms ticks, the autopilot beating at 1 Hz when `alive`.
    fn run(&mut self, secs: f64, alive: bool) {
        let mut next_hb = self.now;
        self.tick_for(secs, |b| {
            if alive && b.now >= next_hb {
                b.heartbeat();
                next_hb = b.now.offset_secs(1.0);
            }
        });
    }

    /// Lets `secs` pass in 20 ms ticks, `each` before every tick.
    fn tick_for(&mut self, secs: f64, mut each: impl FnMut(&mut Self)) {
        let end = self.now.offset_secs(secs);
        while self.now < end {
            each(self);
            self.input(Input::Tick);
            self.now = self.now.plus(Duration::from_millis(20));
        }
    }

    fn ack_all(&mut self) {
        let pending: Vec<MavCmd> = self
            .sent
            .iter()
            .filter_map(|(_, m, _)| match m {
                MavMessage::COMMAND_LONG(c) => Some(c.command),
                _ => None,
            })
            .collect();
        for cmd in pending {
            self.autopilot_sends(&MavMessage::COMMAND_ACK(apm::COMMAND_ACK_DATA {
                command: cmd,
                result: MavResult::MAV_RESULT_ACCEPTED,
                ..Default::default()
            }));
        }
    }

    fn connect(&mut self) {
        self.run(0.1, true);
        // Answer the stream requests, which go out one at a time.
        for _ in 0..6 {
            self.ack_all();
        }
        self.sent.clear();
        self.other.clear();
    }

    fn take_control(&mut self) -> Result<(), LinkError> {
        let (tx, mut rx) = oneshot::channel();
        self.input(Input::Request(Request::TakeControl {
            target_ned_m: Vector3::new(0.0, 0.0, -5.0),
            yaw: 0.0,
            reply: tx,
        }));
        rx.try_recv().expect("answered at once")
    }

    fn count(&self, f: impl Fn(&MavMessage) -> bool) -> usize {
        self.sent.iter().filter(|(_, m, _)| f(m)).count()
    }

    fn setpoints(&self) -> usize {
        self.count(|m| matches!(m, MavMessage::SET_POSITION_TARGET_LOCAL_NED(_)))
    }

    fn acks_to_gcs(&self, cmd: MavCmd) -> Vec<MavResult> {
        self.sent
            .iter()
            .filter_map(|(_, m, _)| match m {
                MavMessage::COMMAND_ACK(a) if a.command as u32 == cmd as u32 => Some(a.result),
                _ => None,
            })
            .collect()
    }

    fn texts(&self) -> Vec<String> {
        self.sent
            .iter()
            .filter_map(|(_, m, _)| match m {
                MavMessage::STATUSTEXT(t) => Some(crate::link::codec::text(&t.text)),
                _ => None,
            })
            .collect()
    }

    fn gcs_command(&mut self, sys: u8, cmd: MavCmd, p1: f32, p2: f32) {
        let c = MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
            param1: p1,
            param2: p2,
            command: cmd,
            target_system: 1,
            target_component: 191,
            ..Default::default()
        });
        self.frame(sys, 190, &c);
    }

    fn param_set(&mut self, sys: u8, name: &str, value: f32) {
        let m = MavMessage::PARAM_SET(apm::PARAM_SET_DATA {
            param_value: value,
            target_system: 1,
            target_component: 191,
            param_id: name.into(),
            param_type: apm::MavParamType::MAV_PARAM_TYPE_REAL32,
        });
        self.frame(sys, 190, &m);
    }

    fn param_values(&self, name: &str) -> Vec<f32> {
        self.sent
            .iter()
            .filter_map(|(_, m, _)| match m {
                MavMessage::PARAM_VALUE(p) if crate::link::codec::text(&p.param_id) == name => {
                    Some(p.param_value)
                }
                _ => None,
            })
            .collect()
    }
}

#[test]
fn announces_itself_and_requests_streams_one_at_a_time() {
    let mut b = Bench::new(Flavour::ArduPilot);
    b.run(0.05, false);
    let (h, m, _) = &b.sent[0];
    assert_eq!(h.component_id, 191);
    assert!(matches!(m, MavMessage::HEARTBEAT(hb)
        if hb.mavtype == apm::MavType::MAV_TYPE_ONBOARD_CONTROLLER));
    assert!(!b.core.status().link_up);
    b.run(0.05, true);
    assert!(b.core.status().link_up);
    assert!(b.other.contains(&Output::Event(Event::Connected {
        system_id: 1,
        flavour: Flavour::ArduPilot
    })));
    let requests = |b: &Bench| {
        b.count(|m| {
            matches!(m, MavMessage::COMMAND_LONG(c)
            if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL)
        })
    };
    // ACKs only name the command: the five streams are asked for one after another.
    assert_eq!(requests(&b), 1);
    b.ack_all();
    assert_eq!(requests(&b), 2);
}

#[test]
fn link_loss_stops_setpoints_fails_commands_and_nothing_resumes() {
    let mut b = Bench::new(Flavour::ArduPilot);
    b.connect();
    b.mode = Flavour::ArduPilot.offboard_mode();
    b.take_control().unwrap();
    b.run(1.0, true);
    assert!(
        (9..=11).contains(&b.setpoints()),
        "{} at 10 Hz",
        b.setpoints()
    );
    b.heartbeat();
    // Silence: lost after the 3 s timeout, at most a tick late.
    b.run(2.9, false);
    assert!(b.core.safety().in_control);
    // A command sent just before the loss is answered with it.
    let (tx, mut rx) = oneshot::channel();
    b.input(Input::Request(Request::Command {
        cmd: MavCmd::MAV_CMD_NAV_TAKEOFF,
        params: [0.0; 7],
        reply: tx,
    }));
    b.run(1.2, false);
    let s = b.core.safety().clone();
    assert!(!s.in_control && s.must_stow() && s.stops == 1);
    assert_eq!(s.last_stop.unwrap().reason, StopReason::LinkLost);
    assert_eq!(rx.try_recv().unwrap(), Err(LinkError::NoLink));
    b.sent.clear();
    // The autopilot is back: no setpoint without a new request from the application.
    b.run(2.0, true);
    assert!(b.core.status().link_up);
    assert_eq!(b.setpoints(), 0);
    assert!(b.take_control().is_ok());
}

#[test]
fn telemetry_keeps_the_link_up_when_heartbeats_are_lost_and_silence_loses_it() {
    let mut b = Bench::new(Flavour::ArduPilot);
    b.connect();
    b.mode = Flavour::ArduPilot.offboard_mode();
    b.take_control().unwrap();
    // Five seconds of attitude at 50 Hz and not one heartbeat (a lossy radio).
    let attitude = MavMessage::ATTITUDE(apm::ATTITUDE_DATA::default());
    b.tick_for(5.0, |b| b.autopilot_sends(&attitude));
    assert!(b.core.status().link_up && b.core.safety().in_control);
    // Silence: lost after the timeout, control gone.
    b.run(3.1, false);
    assert!(!b.core.status().link_up);
    assert_eq!(
        b.core.safety().last_stop.as_ref().map(|s| s.reason.clone()),
        Some(StopReason::LinkLost)
    );
    // A stranger's frames (another system) do not keep it up.
    b.run(1.5, true);
    assert!(b.core.status().link_up);
    b.tick_for(4.0, |b| b.frame(42, AUTOPILOT_COMPONENT, &attitude));
    assert!(!b.core.status().link_up);
}

#[test]
fn operator_abort_stops_setpoints_and_cancels_the_running_start() {
    let (op_tx, mut op_rx) = mpsc::channel(1);
    let mut b = Bench::with(Flavour::ArduPilot, |_| {}, None, Some(op_tx));
    b.connect();
    b.gcs_command(GCS, MavCmd::MAV_CMD_USER_1, 0.0, 2.0);
    let req = op_rx.try_recv().unwrap();
    assert_eq!((req.mission, req.max_fruits), (0, 2));
    req.reply
        .send((MavResult::MAV_RESULT_IN_PROGRESS, "harvest started".into()))
        .unwrap();
    b.run(0.1, true);
    b.mode = Flavour::ArduPilot.offboard_mode();
    b.take_control().unwrap();
    b.run(0.5, true);
    assert!(b.setpoints() > 0);
    b.gcs_command(GCS, MavCmd::MAV_CMD_USER_2, 0.0, 0.0);
    assert_eq!(b.core.safety().stops, 1);
    assert_eq!(
        b.acks_to_gcs(MavCmd::MAV_CMD_USER_1),
        [
            MavResult::MAV_RESULT_IN_PROGRESS,
            MavResult::MAV_RESULT_CANCELLED
        ]
    );
    assert_eq!(
        b.acks_to_gcs(MavCmd::MAV_CMD_USER_2),
        [MavResult::MAV_RESULT_ACCEPTED]
    );
    assert!(b.texts().iter().any(|t| t.contains("harvest started")));
    b.sent.clear();
    b.run(1.0, true);
    assert_eq!(b.setpoints(), 0, "a setpoint after the abort");
}

#[test]
fn a_mission_that_ends_while_the_link_is_lost_is_reported_when_it_is_back() {
    let (op_tx, mut op_rx) = mpsc::channel(1);
    let mut b = Bench::with(Flavour::ArduPilot, |_| {}, None, Some(op_tx));
    b.connect();
    b.gcs_command(GCS, MavCmd::MAV_CMD_USER_1, 1.0, 0.0);
    let req = op_rx.try_recv().unwrap();
    req.reply
        .send((MavResult::MAV_RESULT_IN_PROGRESS, "started".into()))
        .unwrap();
    b.run(0.5, true);
    // Lost: the engine ends the mission meanwhile, into a link nobody hears.
    b.run(4.0, false);
    assert!(!b.core.status().link_up);
    b.input(Input::Request(Request::StatusText(
        apm::MavSeverity::MAV_SEVERITY_WARNING,
        "mission failed: link lost".into(),
    )));
    b.input(Input::Request(Request::OperatorDone(
        MavResult::MAV_RESULT_FAILED,
    )));
    b.sent.clear();
    // Back: the text and the final answer again, once, under a line that says why.
    b.run(2.5, true);
    let texts = b.texts();
    let back = texts
        .iter()
        .position(|t| t.starts_with("AvoHarvest: link back"));
    let said = texts.iter().position(|t| t == "mission failed: link lost");
    assert!(back.is_some() && said > back, "{texts:?}");
    assert_eq!(texts.iter().filter(|t| t.contains("link lost")).count(), 1);
    assert_eq!(
        b.acks_to_gcs(MavCmd::MAV_CMD_USER_1),
        [MavResult::MAV_RESULT_FAILED]
    );
    // A second loss and return has nothing left to say.
    b.run(4.0, false);
    b.sent.clear();
    b.run(1.5, true);
    assert!(b.acks_to_gcs(MavCmd::MAV_CMD_USER_1).is_empty());
    assert!(
        !b.texts().iter().any(|t| t.contains("mission failed")),
        "{:?}",
        b.texts()
    );
}

#[test]
fn a_failed_flight_log_is_told_to_the_ground_station_and_the_link_goes_on() {
    let mut b = Bench::new(Flavour::ArduPilot);
    b.connect();
    b.mode = Flavour::ArduPilot.offboard_mode();
    b.take_control().unwrap();
    b.input(Input::Request(Request::TlogFailed(
        "No space left on device".into(),
    )));
    assert!(b.core.status().tlog_failed);
    let said = b.texts().concat();
    assert!(said.contains("flight log write failed"), "{said}");
    assert!(said.contains("No space left"), "{said}");
    b.sent.clear();
    b.run(1.0, true);
    assert!(b.core.safety().in_control && b.setpoints() > 0);
}

#[test]
fn low_battery_stops_setpoints_and_control_stays_refused_while_low() {
    let mut b = Bench::new(Flavour::ArduPilot);
    b.connect();
    b.take_control().unwrap();
    let battery = |pct: i8| {
        MavMessage::SYS_STATUS(apm::SYS_STATUS_DATA {
            battery_remaining: pct,
            ..Default::default()
        })
    };
    b.autopilot_sends(&battery(60));
    assert!(b.core.safety().in_control);
    b.autopilot_sends(&battery(20));
    let s = b.core.safety().clone();
    assert!(!s.in_control && s.battery_low);
    assert_eq!(
        s.last_stop.unwrap().reason,
        StopReason::LowBattery { percent: 20 }
    );
    assert!(b.texts().iter().any(|t| t.contains("battery 20%")));
    assert!(matches!(b.take_control(), Err(LinkError::Refused(_))));
    b.sent.clear();
    b.run(1.0, true);
    assert_eq!(b.setpoints(), 0);
    // Still low: one stop, one warning; recovered: control may be taken again.
    b.autopilot_sends(&battery(19));
    assert_eq!(b.core.safety().stops, 1);
    b.autopilot_sends(&battery(40));
    assert!(b.take_control().is_ok());
}

#[test]
fn a_start_is_denied_while_the_battery_is_low() {
    let (op_tx, mut op_rx) = mpsc::channel(1);
    let mut b = Bench::with(Flavour::ArduPilot, |_| {}, None, Some(op_tx));
    b.connect();
    b.autopilot_sends(&MavMessage::SYS_STATUS(apm::SYS_STATUS_DATA {
        battery_remaining: 10,
        ..Default::default()
    }));
    b.gcs_command(GCS, MavCmd::MAV_CMD_USER_1, 0.0, 0.0);
    assert_eq!(
        b.acks_to_gcs(MavCmd::MAV_CMD_USER_1),
        [MavResult::MAV_RESULT_DENIED]
    );
    assert!(op_rx.try_recv().is_err());
}

fn takeover_after_offboard(flavour: Flavour) {
    let mut b = Bench::new(flavour);
    b.connect();
    b.take_control().unwrap();
    b.mode = flavour.offboard_mode();
    b.run(1.5, true);
    assert!(b.core.safety().in_control);
    b.mode = flavour.hold_mode();
    b.heartbeat();
    let s = b.core.safety().clone();
    assert!(!s.in_control);
    assert!(matches!(
        s.last_stop.unwrap().reason,
        StopReason::PilotTakeover { .. }
    ));
    b.sent.clear();
    b.run(1.0, true);
    assert_eq!(b.setpoints(), 0);
}

#[test]
fn pilot_mode_change_stops_setpoints_on_ardupilot() {
    takeover_after_offboard(Flavour::ArduPilot);
}

#[test]
fn pilot_mode_change_stops_setpoints_on_px4() {
    takeover_after_offboard(Flavour::Px4);
}

#[test]
fn a_pilot_mode_change_during_our_pending_mode_switch_is_a_takeover() {
    for flavour in [Flavour::ArduPilot, Flavour::Px4] {
        let mut b = Bench::new(flavour);
        b.connect();
        b.take_control().unwrap();
        let (tx, _rx) = oneshot::channel();
        let (p2, p3) = flavour.set_mode_params(flavour.offboard_mode());
        b.input(Input::Request(Request::Command {
            cmd: MavCmd::MAV_CMD_DO_SET_MODE,
            params: [1.0, p2, p3, 0.0, 0.0, 0.0, 0.0],
            reply: tx,
        }));
        // The old mode still shows while the switch is on its way: not a takeover.
        b.run(1.5, true);
        assert!(b.core.safety().in_control, "{flavour:?}");
        // The pilot picks a third mode before our switch is acknowledged.
        b.mode = flavour.land_mode();
        b.heartbeat();
        assert!(!b.core.safety().in_control, "{flavour:?}");
        assert!(b.core.command_pending(MavCmd::MAV_CMD_DO_SET_MODE));
    }
}

#[test]
fn a_pilot_who_switches_back_before_our_accepted_switch_shows_is_taking_over() {
    for flavour in [Flavour::ArduPilot, Flavour::Px4] {
        let mut b = Bench::new(flavour);
        b.connect();
        b.take_control().unwrap();
        let (tx, mut rx) = oneshot::channel();
        let (p2, p3) = flavour.set_mode_params(flavour.offboard_mode());
        b.input(Input::Request(Request::Command {
            cmd: MavCmd::MAV_CMD_DO_SET_MODE,
            params: [1.0, p2, p3, 0.0, 0.0, 0.0, 0.0],
            reply: tx,
        }));
        b.ack_all();
        assert!(rx.try_recv().unwrap().is_ok());
        // The next heartbeat still shows the mode from before: the pilot switched back.
        b.heartbeat();
        let s = b.core.safety().clone();
        assert!(!s.in_control, "{flavour:?}");
        assert!(matches!(
            s.last_stop.unwrap().reason,
            StopReason::PilotTakeover { .. }
        ));
    }
}

#[test]
fn ground_stations_outside_the_allow_list_change_nothing() {
    let (op_tx, mut op_rx) = mpsc::channel(1);
    let mut b = Bench::with(
        Flavour::ArduPilot,
        |c| c.params_file = Some("/nonexistent/params.yaml".into()),
        None,
        Some(op_tx),
    );
    b.connect();
    b.gcs_command(77, MavCmd::MAV_CMD_USER_1, 0.0, 0.0);
    let int = MavMessage::COMMAND_INT(apm::COMMAND_INT_DATA {
        command: MavCmd::MAV_CMD_USER_2,
        target_system: 1,
        target_component: 191,
        ..Default::default()
    });
    b.frame(77, 190, &int);
    assert_eq!(
        b.acks_to_gcs(MavCmd::MAV_CMD_USER_1),
        [MavResult::MAV_RESULT_DENIED]
    );
    assert_eq!(
        b.acks_to_gcs(MavCmd::MAV_CMD_USER_2),
        [MavResult::MAV_RESULT_DENIED]
    );
    assert!(op_rx.try_recv().is_err());
    assert_eq!(b.core.safety().stops, 0, "a stranger's abort was obeyed");
    b.param_set(77, "AVO_STEP_MAX", 4.5);
    assert_eq!(b.core.params().get("AVO_STEP_MAX"), Some(1.0));
    assert_eq!(b.param_values("AVO_STEP_MAX"), [1.0]);
    assert!(!b.other.iter().any(|o| matches!(o, Output::SaveParams(_))));
    // The configured ground station may; the new value is handed to the driver to save.
    b.param_set(GCS, "AVO_STEP_MAX", 4.5);
    assert_eq!(b.core.params().get("AVO_STEP_MAX"), Some(4.5));
    assert_eq!(b.param_values("AVO_STEP_MAX"), [1.0, 4.5]);
    assert!(b.other.iter().any(|o| matches!(o, Output::SaveParams(p)
        if p.get("AVO_STEP_MAX") == Some(4.5))));
}

#[test]
fn with_signing_required_unsigned_sets_and_bad_signatures_change_nothing() {
    let key = [0x11; 32];
    let ours = SigningData::from_config(mavlink::SigningConfig::new(key, 0, true, true));
    let mut b = Bench::with(
        Flavour::ArduPilot,
        |c| {
            c.signing = Some(SigningSettings {
                key_file: "unused-here".into(),
                require_signed_commands: true,
            })
        },
        Some(ours),
        None,
    );
    b.connect();
    // Unsigned PARAM_SET: the current value comes back, and the GCS is told why.
    b.param_set(GCS, "AVO_HOVER_TOL", 0.2);
    assert_eq!(b.core.params().get("AVO_HOVER_TOL"), Some(0.05));
    assert_eq!(b.param_values("AVO_HOVER_TOL"), [0.05]);
    assert!(b.texts().iter().any(|t| t.contains("unsigned PARAM_SET")));
    // A frame signed with the wrong key is dropped unseen: no ACK, no abort.
    let wrong = SigningData::from_config(mavlink::SigningConfig::new([0x22; 32], 1, true, false));
    let h = MavHeader {
        system_id: u32::from(GCS),
        component_id: 190,
        sequence: 0,
    };
    let abort = MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_USER_2,
        target_system: 1,
        target_component: 191,
        ..Default::default()
    });
    let rejected = b.core.status().rejected_frames;
    b.input(Input::Frame(encode_signed(h, &abort, Some(&wrong))));
    assert_eq!(b.core.status().rejected_frames, rejected + 1);
    assert!(b.acks_to_gcs(MavCmd::MAV_CMD_USER_2).is_empty());
    assert_eq!(b.core.safety().stops, 0);
    // Everything the companion sends is signed.
    assert!(b.sent.iter().all(|(_, _, f)| is_signed(f)));
}

#[test]
fn an_engine_that_never_answers_fails_the_start_after_two_seconds() {
    let (op_tx, mut op_rx) = mpsc::channel(1);
    let mut b = Bench::with(Flavour::ArduPilot, |_| {}, None, Some(op_tx));
    b.connect();
    b.gcs_command(GCS, MavCmd::MAV_CMD_USER_1, 0.0, 0.0);
    let _held = op_rx.try_recv().unwrap();
    b.run(1.9, true);
    assert_eq!(
        b.acks_to_gcs(MavCmd::MAV_CMD_USER_1),
        [MavResult::MAV_RESULT_IN_PROGRESS]
    );
    b.run(0.2, true);
    assert_eq!(
        b.acks_to_gcs(MavCmd::MAV_CMD_USER_1),
        [
            MavResult::MAV_RESULT_IN_PROGRESS,
            MavResult::MAV_RESULT_FAILED
        ]
    );
    assert!(b.texts().iter().any(|t| t.contains("did not answer")));
}

#[test]
fn shutdown_is_a_stop_and_fails_what_is_in_flight() {
    let mut b = Bench::new(Flavour::ArduPilot);
    b.connect();
    b.take_control().unwrap();
    let (tx, mut rx) = oneshot::channel();
    b.input(Input::Request(Request::Command {
        cmd: MavCmd::MAV_CMD_NAV_LAND,
        params: [0.0; 7],
        reply: tx,
    }));
    b.input(Input::Request(Request::Shutdown));
    assert_eq!(
        b.core.safety().last_stop.clone().unwrap().reason,
        StopReason::Shutdown
    );
    assert_eq!(rx.try_recv().unwrap(), Err(LinkError::Closed));
}

#[test]
fn telemetry_becomes_samples_on_the_companion_clock() {
    let mut b = Bench::new(Flavour::ArduPilot);
    b.connect();
    b.other.clear();
    // The autopilot booted 100 s before now: its 100.000 s is our now.
    b.autopilot_sends(&MavMessage::ATTITUDE(apm::ATTITUDE_DATA {
        time_boot_ms: 100_000,
        yaw: 0.5,
        ..Default::default()
    }));
    let Some(Output::Attitude(s)) = b.other.first() else {
        panic!("{:?}", b.other)
    };
    assert_eq!(s.t, b.now);
    assert!((s.q.euler_angles().2 - 0.5).abs() < 1e-6);
}

#[test]
fn an_autopilot_clock_that_goes_back_is_told_as_a_reboot() {
    let mut b = Bench::new(Flavour::ArduPilot);
    b.connect();
    let attitude = |ms| {
        MavMessage::ATTITUDE(apm::ATTITUDE_DATA {
            time_boot_ms: ms,
            ..Default::default()
        })
    };
    // Reordered by a few milliseconds is not a reboot.
    b.autopilot_sends(&attitude(100_000));
    b.autopilot_sends(&attitude(99_990));
    assert!(
        !b.texts().iter().any(|t| t.contains("rebooted")),
        "{:?}",
        b.texts()
    );
    b.autopilot_sends(&attitude(1_500));
    let told = |b: &Bench| -> Vec<String> {
        b.texts()
            .into_iter()
            .filter(|t| t.contains("rebooted"))
            .collect()
    };
    assert_eq!(told(&b), ["AvoHarvest: autopilot rebooted (up 1.5 s)"]);
    // A clock that keeps jumping (a lying stream) is told once per 10 s, not per message.
    for ms in [90_000, 1_000, 90_000, 1_000] {
        b.autopilot_sends(&attitude(ms));
    }
    assert_eq!(told(&b).len(), 1);
    b.run(10.0, true);
    b.autopilot_sends(&attitude(90_000));
    b.autopilot_sends(&attitude(500));
    assert_eq!(told(&b).len(), 2);
}
