//! The link core: the companion's whole MAVLink behaviour with no I/O and no clock.
//!
//! In: [`Input`]s (a received frame, a request from the application, a timer tick), each
//! with the time. Out: [`Output`]s (frames to send, parameter values to persist, vehicle
//! samples for the state history, events for displays), plus the [`Status`] and the
//! [`Safety`] state it keeps, which the driver publishes after every call. The tokio driver
//! ([`super::driver`]) only moves bytes and time in and out, so everything here is tested by
//! feeding frames and reading frames.
//!
//! One file per concern, each an `impl Core` block with its own state:
//! - `heartbeat.rs`: our HEARTBEAT, the autopilot's (identity, link up/lost, mode, takeover);
//! - `streams.rs`: telemetry stream requests and the rate monitor;
//! - `commands.rs`: outgoing commands with ACK matching and retries;
//! - `setpoints.rs`: position setpoints and the stop rule (the safety state);
//! - `param_server.rs`: the PARAM protocol;
//! - `gcs.rs`: ground-station commands (start, abort), the allow-list and signing refusals.

mod commands;
#[cfg(test)]
mod fuzz;
mod gcs;
mod heartbeat;
mod param_server;
mod setpoints;
mod streams;
#[cfg(test)]
mod tests;

use mavlink::dialects::ardupilotmega::{self as apm, MavCmd, MavMessage, MavResult};
use mavlink::{MavHeader, Message, SigningData};
use nalgebra::Vector3;
use tokio::sync::{mpsc, oneshot};

use super::codec::{command_int_as_long, decode_verified, encode_signed, is_signed};
use super::command::CommandOutcome;
use super::flavour::{Flavour, AUTOPILOT_COMPONENT};
use super::safety::{Safety, StopReason};
use crate::config::LinkConfig;
use crate::estimate::boot_clock::BootClock;
use crate::estimate::state::{AttitudeSample, PositionSample};
use crate::params::Params;
use crate::time::Timestamp;

pub use gcs::OperatorRequest;

/// Something displays and logs may want to know; safety decisions read [`Safety`] instead
/// (events travel on a queue that a slow reader can lag behind).
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// First heartbeat from an autopilot (or again after a loss).
    Connected {
        /// Its system id.
        system_id: u8,
        /// Its flight stack.
        flavour: Flavour,
    },
    /// The stop rule fired: setpoints stopped, the arms must stow.
    Stopped(StopReason),
}

/// A snapshot of the link for displays and tests.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Status {
    /// An autopilot heartbeat arrived within the timeout.
    pub link_up: bool,
    /// The autopilot's system id, once known.
    pub system_id: Option<u8>,
    /// Its flight stack, once known.
    pub flavour: Option<Flavour>,
    /// Its flight mode (custom_mode).
    pub custom_mode: u32,
    /// Armed.
    pub armed: bool,
    /// Battery remaining (%), -1 unknown.
    pub battery_percent: i8,
    /// The companion is streaming setpoints.
    pub in_control: bool,
    /// Stream requests sent so far (the first one included).
    pub stream_requests: u32,
    /// Whether the autopilot refused SET_MESSAGE_INTERVAL and REQUEST_DATA_STREAM is used.
    pub legacy_streams: bool,
    /// Setpoints sent so far.
    pub setpoints_sent: u64,
    /// Measured message rates (Hz) of the requested streams, by message name.
    pub rates_hz: Vec<(&'static str, f64)>,
    /// Link losses so far.
    pub link_losses: u32,
    /// Boot-clock mapping: spread between the least- and the median-delayed message (ms),
    /// an upper bound of the timestamp error (see [`crate::estimate::boot_clock`]).
    pub clock_error_ms: Option<f64>,
    /// Received frames that failed to decode or verify (bad CRC, bad signature, unknown).
    pub rejected_frames: u64,
    /// Vehicle samples the state history refused (time going back, non-finite values).
    pub rejected_samples: u64,
    /// Packets the tlog writer could not keep up with (dropped from the log, not the link).
    pub tlog_dropped: u64,
    /// Writing the tlog failed (a full disk): logging stopped, the link goes on.
    pub tlog_failed: bool,
}

/// Why a request to the link failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LinkError {
    /// No autopilot heard yet, or the link is lost.
    #[error("no link to the autopilot")]
    NoLink,
    /// The same command is already waiting for its answer.
    #[error("command {0:?} is already in flight")]
    Busy(MavCmd),
    /// The autopilot answered with a refusal or never answered.
    #[error("command {cmd:?}: {outcome:?}")]
    Command {
        /// The command.
        cmd: MavCmd,
        /// What happened.
        outcome: CommandOutcome,
    },
    /// The link's safety rule forbids it now.
    #[error("refused: {0}")]
    Refused(String),
    /// The link task has stopped.
    #[error("the link task has stopped")]
    Closed,
}

/// What the application asks of the link.
#[derive(Debug)]
pub enum Request {
    /// Send a COMMAND_LONG to the autopilot; the final outcome comes back on `reply`.
    Command {
        /// The command.
        cmd: MavCmd,
        /// param1..param7.
        params: [f32; 7],
        /// Where the outcome goes.
        reply: oneshot::Sender<Result<CommandOutcome, LinkError>>,
    },
    /// Start streaming setpoints holding this NED point and yaw; refused while the link is
    /// down or the battery is low.
    TakeControl {
        /// Setpoint (m, NED).
        target_ned_m: Vector3<f64>,
        /// Yaw (rad).
        yaw: f32,
        /// Accepted or why not.
        reply: oneshot::Sender<Result<(), LinkError>>,
    },
    /// Move the streamed setpoint (no effect unless in control).
    SetTarget(Vector3<f64>, f32),
    /// Stop streaming setpoints (the application's own decision, not a safety stop).
    ReleaseControl,
    /// STATUSTEXT to the ground station.
    StatusText(apm::MavSeverity, String),
    /// NAMED_VALUE_FLOAT.
    NamedFloat(String, f32),
    /// NAMED_VALUE_INT.
    NamedInt(String, i32),
    /// Progress of the running operator command (COMMAND_ACK IN_PROGRESS).
    OperatorProgress(u8),
    /// Final result of the running operator command.
    OperatorDone(MavResult),
    /// Persisting the parameters failed (reported by the driver's writer).
    ParamsNotSaved(String),
    /// Writing the tlog failed and logging stopped (reported by the driver's writer).
    TlogFailed(String),
    /// The application stops: setpoints stop (a safety stop), nothing more is accepted.
    Shutdown,
}

/// What happens to the core.
#[derive(Debug)]
pub enum Input {
    /// A whole MAVLink frame received from the autopilot link.
    Frame(Vec<u8>),
    /// A request from the application.
    Request(Request),
    /// Time passed (the driver ticks every 20 ms): heartbeats, setpoints, timeouts.
    Tick,
}

/// What the core asks the driver to do.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// Send this encoded frame (and log it).
    Send(Vec<u8>),
    /// Persist these parameter values (off the link task).
    SaveParams(Params),
    /// A new attitude sample for the vehicle state history.
    Attitude(AttitudeSample),
    /// A new position sample for the vehicle state history.
    Position(PositionSample),
    /// Something to show.
    Event(Event),
}

/// The sans-IO link. See the module documentation.
pub struct Core {
    cfg: LinkConfig,
    signing: Option<SigningData>,
    seq: u8,
    /// When the core was made: our `time_boot_ms` counts from here.
    boot: Timestamp,
    status: Status,
    safety: Safety,
    boot_clock: BootClock,
    /// When the operator was last told of an autopilot reboot: once per [`REBOOT_NOTICE_S`],
    /// however often a clock that lies says so.
    reboot_told: Option<Timestamp>,
    heartbeat: heartbeat::HeartbeatState,
    streams: streams::StreamState,
    commands: commands::CommandQueue,
    setpoints: setpoints::SetpointState,
    params: param_server::ParamServer,
    gcs: gcs::GcsState,
    text_id: u16,
    /// STATUSTEXTs sent while the link was lost (oldest first, at most [`UNHEARD_TEXTS`]):
    /// the ground station hears the companion only through the autopilot, so they are said
    /// again when the link comes back.
    unheard: std::collections::VecDeque<(apm::MavSeverity, String)>,
    out: Vec<Output>,
}

/// Autopilot reboots are told at most once in this long (s).
const REBOOT_NOTICE_S: f64 = 10.0;

/// STATUSTEXTs kept while the link is lost, to say again when it is back: a mission's end
/// takes a few (the stop, the sequence's outcome, the summary); older ones are dropped.
const UNHEARD_TEXTS: usize = 8;

impl Core {
    /// A core for the configured link, created at `now`. `operator` receives harvest starts
    /// from the ground station; `None` (no camera, no servos) refuses them with a reason.
    pub fn new(
        cfg: LinkConfig,
        params: Params,
        signing: Option<SigningData>,
        operator: Option<mpsc::Sender<OperatorRequest>>,
        now: Timestamp,
    ) -> Self {
        Self {
            setpoints: setpoints::SetpointState::new(cfg.setpoint_rate_hz, now),
            heartbeat: heartbeat::HeartbeatState::new(now),
            streams: streams::StreamState::new(now),
            cfg,
            signing,
            seq: 0,
            boot: now,
            status: Status {
                battery_percent: -1,
                ..Status::default()
            },
            safety: Safety::default(),
            boot_clock: BootClock::new(10.0),
            reboot_told: None,
            commands: commands::CommandQueue::default(),
            params: param_server::ParamServer::new(params),
            gcs: gcs::GcsState::new(operator),
            text_id: 0,
            unheard: std::collections::VecDeque::new(),
            out: Vec::new(),
        }
    }

    /// Feeds one input at time `now`; returns what to do.
    pub fn handle(&mut self, input: Input, now: Timestamp) -> Vec<Output> {
        match input {
            Input::Frame(f) => self.on_frame(&f, now),
            Input::Request(r) => self.on_request(r, now),
            Input::Tick => self.on_tick(now),
        }
        self.status.in_control = self.safety.in_control;
        self.status.clock_error_ms = self.boot_clock.offset().map(|o| o.error_bound_s * 1e3);
        std::mem::take(&mut self.out)
    }

    /// The link's status now.
    pub fn status(&self) -> &Status {
        &self.status
    }

    /// The safety state now.
    pub fn safety(&self) -> &Safety {
        &self.safety
    }

    /// The operator parameters now.
    pub fn params(&self) -> &Params {
        self.params.values()
    }

    fn sysid(&self) -> u8 {
        self.status.system_id.unwrap_or(self.cfg.system_id)
    }

    /// Milliseconds since the core started, for the `time_boot_ms` of what we send.
    fn boot_ms(&self, now: Timestamp) -> u32 {
        (now.secs_since(self.boot).max(0.0) * 1e3) as u32
    }

    fn param(&self, name: &str) -> f64 {
        f64::from(self.params.values().value(name))
    }

    fn emit(&mut self, e: Event) {
        if matches!(e, Event::Connected { .. }) {
            tracing::info!("link event: {e:?}");
        } else {
            tracing::warn!("link event: {e:?}");
        }
        self.out.push(Output::Event(e));
    }

    fn send(&mut self, msg: &MavMessage) {
        let header = MavHeader {
            system_id: u32::from(self.sysid()),
            component_id: self.cfg.component_id,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        self.out.push(Output::Send(encode_signed(
            header,
            msg,
            self.signing.as_ref(),
        )));
    }

    fn addressed_to_us(&self, sys: u8, comp: u8) -> bool {
        (sys == 0 || sys == self.sysid()) && (comp == 0 || comp == self.cfg.component_id)
    }

    fn on_tick(&mut self, now: Timestamp) {
        self.heartbeat_tick(now);
        self.check_link(now);
        self.poll_commands(now);
        self.check_rates(now);
        self.poll_operator(now);
        self.setpoint_tick(now);
    }

    fn on_frame(&mut self, frame: &[u8], now: Timestamp) {
        let (h, msg) = match decode_verified(frame, self.signing.as_ref()) {
            Ok(x) => x,
            Err(e) => {
                self.status.rejected_frames += 1;
                tracing::debug!("{e}");
                return;
            }
        };
        let msg = match msg {
            MavMessage::COMMAND_INT(c) => MavMessage::COMMAND_LONG(command_int_as_long(&c)),
            other => other,
        };
        let sys = h.system_id as u8;
        let from_fc =
            h.component_id == AUTOPILOT_COMPONENT && self.status.system_id.is_none_or(|s| s == sys);
        if from_fc {
            self.count_rate(msg.message_id());
            // Once the link is up, any frame from the autopilot says it is alive: a lossy
            // radio that drops three heartbeats in a row still carries 50 Hz telemetry.
            if self.status.link_up {
                self.heartbeat.last_fc = Some(now);
            }
        }
        let signed = is_signed(frame);
        match msg {
            MavMessage::HEARTBEAT(hb) if h.component_id == AUTOPILOT_COMPONENT => {
                self.on_fc_heartbeat(sys, &hb, now)
            }
            MavMessage::ATTITUDE(a) if from_fc => {
                let t = self.stamp(a.time_boot_ms, now);
                let s = AttitudeSample::from_euler(
                    t,
                    f64::from(a.roll),
                    f64::from(a.pitch),
                    f64::from(a.yaw),
                );
                self.out.push(Output::Attitude(s));
            }
            MavMessage::LOCAL_POSITION_NED(p) if from_fc => {
                let t = self.stamp(p.time_boot_ms, now);
                self.out.push(Output::Position(PositionSample {
                    t,
                    ned_m: Vector3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z)),
                    vel_mps: Vector3::new(f64::from(p.vx), f64::from(p.vy), f64::from(p.vz)),
                }));
            }
            MavMessage::SYS_STATUS(s) if from_fc => self.on_battery(s.battery_remaining, now),
            MavMessage::COMMAND_ACK(ack) if from_fc => self.on_ack(&ack, now),
            MavMessage::COMMAND_LONG(c) => self.on_gcs_command(&h, &c, signed, now),
            MavMessage::PARAM_REQUEST_LIST(p)
                if self.addressed_to_us(p.target_system, p.target_component) =>
            {
                self.send_all_params()
            }
            MavMessage::PARAM_REQUEST_READ(p)
                if self.addressed_to_us(p.target_system, p.target_component) =>
            {
                self.on_param_read(&p)
            }
            MavMessage::PARAM_SET(p)
                if self.addressed_to_us(p.target_system, p.target_component) =>
            {
                self.on_param_set(&h, &p, signed)
            }
            _ => {}
        }
    }

    /// The companion time of an autopilot timestamp; the arrival feeds the boot-clock map.
    /// A clock that went back means the autopilot rebooted: the operator is told, since a
    /// reboot resets what the companion had set up there (streams, mode) and looks from here
    /// like any link loss.
    fn stamp(&mut self, time_boot_ms: u32, now: Timestamp) -> Timestamp {
        let boot = f64::from(time_boot_ms) * 1e-3;
        let resets = self.boot_clock.resets();
        self.boot_clock.observe(boot, now.as_secs_f64());
        let told_lately = self
            .reboot_told
            .is_some_and(|t| now.secs_since(t) < REBOOT_NOTICE_S);
        if self.boot_clock.resets() > resets && !told_lately {
            self.reboot_told = Some(now);
            tracing::warn!("the autopilot's boot clock went back to {boot:.1} s: it rebooted");
            self.status_text(
                apm::MavSeverity::MAV_SEVERITY_WARNING,
                &format!("AvoHarvest: autopilot rebooted (up {boot:.1} s)"),
            );
        }
        self.boot_clock.local_time(boot).unwrap_or(now)
    }

    fn on_request(&mut self, r: Request, now: Timestamp) {
        match r {
            Request::Command { cmd, params, reply } => {
                self.queue_command(cmd, params, Some(reply), now)
            }
            Request::TakeControl {
                target_ned_m,
                yaw,
                reply,
            } => {
                let r = self.take_control(target_ned_m, yaw, now);
                let _ = reply.send(r);
            }
            Request::SetTarget(target, yaw) => self.set_target(target, yaw),
            Request::ReleaseControl => self.release("released by the application"),
            Request::StatusText(sev, text) => self.status_text(sev, &text),
            Request::NamedFloat(name, value) => {
                let msg = MavMessage::NAMED_VALUE_FLOAT(apm::NAMED_VALUE_FLOAT_DATA {
                    time_boot_ms: self.boot_ms(now),
                    value,
                    name: name.as_str().into(),
                });
                self.send(&msg);
            }
            Request::NamedInt(name, value) => {
                let msg = MavMessage::NAMED_VALUE_INT(apm::NAMED_VALUE_INT_DATA {
                    time_boot_ms: self.boot_ms(now),
                    value,
                    name: name.as_str().into(),
                });
                self.send(&msg);
            }
            Request::OperatorProgress(pct) => self.operator_progress(pct),
            Request::OperatorDone(result) => self.operator_done(result),
            Request::ParamsNotSaved(why) => {
                tracing::error!("parameters not saved: {why}");
                self.status_text(
                    apm::MavSeverity::MAV_SEVERITY_ERROR,
                    &format!("AvoHarvest: parameters applied but not saved: {why}"),
                );
            }
            Request::TlogFailed(why) => {
                self.status.tlog_failed = true;
                self.status_text(
                    apm::MavSeverity::MAV_SEVERITY_ERROR,
                    &format!("AvoHarvest: flight log write failed, logging stopped: {why}"),
                );
            }
            Request::Shutdown => {
                self.stop(StopReason::Shutdown, now);
                self.fail_pending(LinkError::Closed);
            }
        }
    }

    /// STATUSTEXT, split into 50-byte chunks sharing an id when longer (MAVLink 2 extension).
    /// Sent while the link is lost, it is also kept to be said again ([`Core::replay_unheard`]).
    fn status_text(&mut self, severity: apm::MavSeverity, text: &str) {
        if !self.status.link_up && self.status.link_losses > 0 {
            if self.unheard.len() == UNHEARD_TEXTS {
                self.unheard.pop_front();
            }
            self.unheard.push_back((severity, text.to_string()));
        }
        let bytes = text.as_bytes();
        let chunks: Vec<&[u8]> = if bytes.is_empty() {
            vec![&[][..]]
        } else {
            bytes.chunks(50).collect()
        };
        self.text_id = self.text_id.wrapping_add(1).max(1);
        let id = if chunks.len() > 1 { self.text_id } else { 0 };
        for (seq, chunk) in chunks.iter().enumerate() {
            let mut buf = [0u8; 50];
            buf[..chunk.len()].copy_from_slice(chunk);
            self.send(&MavMessage::STATUSTEXT(apm::STATUSTEXT_DATA {
                severity,
                text: buf.into(),
                id,
                chunk_seq: seq as u8,
            }));
        }
    }
}

impl Core {
    /// The link is back after a loss: what the ground station could not hear meanwhile (the
    /// texts, and a start's final answer) is said again, under a line that says why.
    fn replay_unheard(&mut self) {
        let texts = std::mem::take(&mut self.unheard);
        if texts.is_empty() && !self.gcs_final_unheard() {
            return;
        }
        self.status_text(
            apm::MavSeverity::MAV_SEVERITY_WARNING,
            &format!(
                "AvoHarvest: link back; {} message(s) sent while it was lost follow",
                texts.len()
            ),
        );
        for (severity, text) in texts {
            self.status_text(severity, &text);
        }
        self.resend_final();
    }
}

#[cfg(test)]
impl Core {
    /// What the core keeps that outside input could grow, for the random-input tests:
    /// commands in flight, commands deferred, stream counters, boot-clock arrivals.
    fn held(&self) -> [usize; 4] {
        let (pending, deferred) = self.commands.sizes();
        [
            pending,
            deferred,
            self.streams.counters(),
            self.boot_clock.held(),
        ]
    }
}
