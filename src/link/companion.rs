//! The companion's MAVLink service: one task that owns the flight-controller link.
//!
//! It announces the companion (HEARTBEAT 1 Hz, MAV_TYPE_ONBOARD_CONTROLLER), learns the
//! autopilot's system id and flavour from its heartbeat, requests the telemetry streams and
//! re-requests them when their measured rates fall, keeps the vehicle state history and the
//! boot-clock mapping, runs commands with ACK matching and retries, streams position
//! setpoints while it is in control, and answers the ground station (operator commands,
//! parameters). Every packet in and out goes to the tlog.
//!
//! Safety: the companion stops commanding at once when the link is lost (no autopilot
//! heartbeat for the timeout), when the pilot changes mode, and on low battery; it never
//! resumes by itself: a new operator command (through [`LinkHandle::take_control`]) is needed.

use mavlink::dialects::ardupilotmega::{self as apm, MavCmd, MavMessage, MavResult};
use mavlink::{MavHeader, Message, MessageData};
use nalgebra::Vector3;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, SystemTime, UNIX_EPOCH};
use tokio::sync::{broadcast, mpsc, oneshot, watch};
use tokio::time::Instant;

use super::address::LinkAddress;
use super::codec::{command_int_as_long, decode_verified, encode_signed, is_signed, text};
use super::command::{CommandOutcome, CommandPolicy, CommandStep, PendingCommand};
use super::flavour::{Flavour, AUTOPILOT_COMPONENT};
use super::transport::{self, TransportError};
use crate::clock::BootClock;
use crate::config::{LinkConfig, SigningSettings};
use crate::params::{self, Params};
use crate::state::{AttitudeSample, PositionSample, VehicleState};
use crate::tlog::TlogWriter;

/// How often the loop checks timeouts and streams setpoints.
const TICK: Duration = Duration::from_millis(20);
/// Window of the stream-rate monitor.
const RATE_WINDOW_S: f64 = 2.0;
/// A stream below this share of its requested rate is re-requested.
const RATE_FLOOR: f64 = 0.5;
/// Minimum time between two stream requests.
const REREQUEST_S: f64 = 3.0;

/// Something the rest of the application must react to.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// First heartbeat from an autopilot (or again after a loss).
    Connected {
        /// Its system id.
        system_id: u8,
        /// Its flight stack.
        flavour: Flavour,
    },
    /// No autopilot heartbeat for the configured timeout; setpoints stopped.
    LinkLost,
    /// The companion stopped commanding because the vehicle left the offboard mode.
    PilotTakeover {
        /// The mode it is in now.
        mode: String,
    },
    /// Battery at or below the threshold; setpoints stopped.
    LowBattery {
        /// Remaining (%).
        percent: i8,
    },
    /// The vehicle drifted from the hover point by more than the tolerance.
    HoverDrift {
        /// Distance from the hover point (m).
        drift_m: f64,
    },
    /// The operator aborted (MAV_CMD_USER_2); setpoints stopped, the vehicle holds.
    Abort,
}

/// An operator command for the harvest engine, with the way to answer it.
#[derive(Debug)]
pub struct OperatorRequest {
    /// Mission index (0 = harvest here).
    pub mission: u32,
    /// Most fruits to pick (0 = no limit).
    pub max_fruits: u32,
    /// The answer: ACCEPTED / IN_PROGRESS to start, DENIED / TEMPORARILY_REJECTED with a reason.
    pub reply: oneshot::Sender<(MavResult, String)>,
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
    /// an upper bound of the timestamp error (see [`crate::clock`]).
    pub clock_error_ms: Option<f64>,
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
    /// The link task has stopped.
    #[error("the link task has stopped")]
    Closed,
}

/// Vehicle state shared with readers in other tasks (perception, harvest).
pub type SharedState = Arc<Mutex<VehicleState>>;

/// Operator parameters shared between the link (PARAM protocol) and its users.
pub type SharedParams = Arc<Mutex<Params>>;

/// A finished reposition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reposition {
    /// The offset asked for (m, NED).
    pub requested_m: Vector3<f64>,
    /// The offset flown, after bounding to AVO_STEP_MAX (m, NED).
    pub applied_m: Vector3<f64>,
    /// Target minus settled position (m, NED).
    pub residual_m: Vector3<f64>,
    /// Time from the command to settled (s).
    pub settle_s: f64,
}

/// Why a reposition did not complete.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RepositionError {
    /// The companion is not streaming setpoints (call take_control first).
    #[error("the companion is not in control")]
    NotInControl,
    /// Control was lost on the way (link loss, pilot takeover, low battery, abort).
    #[error("control was lost during the reposition")]
    ControlLost,
    /// No position estimate.
    #[error("no position estimate from the autopilot")]
    NoPosition,
    /// Not within tolerance and still for the dwell time before the timeout.
    #[error("not settled after {timeout_s} s: {residual_m:.3} m from the target")]
    NotSettled {
        /// Distance left (m).
        residual_m: f64,
        /// The timeout (s).
        timeout_s: f64,
    },
}

enum Request {
    Command {
        cmd: MavCmd,
        params: [f32; 7],
        reply: oneshot::Sender<Result<CommandOutcome, LinkError>>,
    },
    TakeControl(Vector3<f64>, f32),
    SetTarget(Vector3<f64>, f32),
    ReleaseControl,
    HoverAnchor(Option<Vector3<f64>>),
    StatusText(apm::MavSeverity, String),
    NamedFloat(String, f32),
    NamedInt(String, i32),
    OperatorProgress(u8),
    OperatorDone(MavResult),
}

/// The application's side of the link.
#[derive(Debug, Clone)]
pub struct LinkHandle {
    req: mpsc::UnboundedSender<Request>,
    status: watch::Receiver<Status>,
    events: broadcast::Sender<Event>,
    state: SharedState,
    params: SharedParams,
    start: Instant,
}

impl std::fmt::Debug for Request {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Request")
    }
}

impl LinkHandle {
    fn send(&self, r: Request) -> Result<(), LinkError> {
        self.req.send(r).map_err(|_| LinkError::Closed)
    }

    /// Seconds on the link's clock (the clock of the vehicle state history).
    pub fn now_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// The vehicle state history, for pose interpolation at capture times.
    pub fn state(&self) -> &SharedState {
        &self.state
    }

    /// The operator parameters (read them; the ground station sets them).
    pub fn params(&self) -> &SharedParams {
        &self.params
    }

    fn param(&self, name: &str, default: f32) -> f64 {
        param_value(&self.params, name, default)
    }

    /// Moves the vehicle by `offset_ned_m`, bounded to AVO_STEP_MAX, and waits until it has
    /// settled: within AVO_SETTLE_TOL of the target and slower than AVO_SETTLE_SPD for
    /// AVO_SETTLE_T seconds. The arms must be stowed before this is called (the vehicle
    /// translates); the harvest sequence guarantees it.
    pub async fn reposition(
        &self,
        offset_ned_m: Vector3<f64>,
        yaw: f32,
        timeout_s: f64,
    ) -> Result<Reposition, RepositionError> {
        if !self.status().in_control {
            return Err(RepositionError::NotInControl);
        }
        let start = self.now_s();
        let p0 = self.latest_position().ok_or(RepositionError::NoPosition)?;
        let max_step = self.param("AVO_STEP_MAX", 1.0);
        let n = offset_ned_m.norm();
        let applied = if n > max_step {
            offset_ned_m * (max_step / n)
        } else {
            offset_ned_m
        };
        let target = p0.ned_m + applied;
        self.set_target(target, yaw)
            .map_err(|_| RepositionError::ControlLost)?;
        let (tol, spd, dwell) = (
            self.param("AVO_SETTLE_TOL", 0.05),
            self.param("AVO_SETTLE_SPD", 0.05),
            self.param("AVO_SETTLE_T", 1.0),
        );
        let mut still_since: Option<f64> = None;
        let mut residual = target - p0.ned_m;
        while self.now_s() - start < timeout_s {
            tokio::time::sleep(Duration::from_millis(50)).await;
            if !self.status().in_control {
                return Err(RepositionError::ControlLost);
            }
            let Some(p) = self.latest_position() else {
                continue;
            };
            residual = target - p.ned_m;
            let now = self.now_s();
            if residual.norm() <= tol && p.vel_mps.norm() <= spd {
                let since = *still_since.get_or_insert(now);
                if now - since >= dwell {
                    return Ok(Reposition {
                        requested_m: offset_ned_m,
                        applied_m: applied,
                        residual_m: residual,
                        settle_s: now - start,
                    });
                }
            } else {
                still_since = None;
            }
        }
        Err(RepositionError::NotSettled {
            residual_m: residual.norm(),
            timeout_s,
        })
    }

    /// The newest position sample.
    pub fn latest_position(&self) -> Option<PositionSample> {
        self.state.lock().ok().and_then(|s| s.latest_position())
    }

    /// The latest status.
    pub fn status(&self) -> Status {
        self.status.borrow().clone()
    }

    /// A receiver of events from now on.
    pub fn events(&self) -> broadcast::Receiver<Event> {
        self.events.subscribe()
    }

    /// Sends a COMMAND_LONG to the autopilot and waits for its final answer (with retries).
    pub async fn command(
        &self,
        cmd: MavCmd,
        params: [f32; 7],
    ) -> Result<CommandOutcome, LinkError> {
        let (tx, rx) = oneshot::channel();
        self.send(Request::Command {
            cmd,
            params,
            reply: tx,
        })?;
        rx.await.map_err(|_| LinkError::Closed)?
    }

    /// Like [`LinkHandle::command`], but only MAV_RESULT_ACCEPTED is success.
    pub async fn command_ok(&self, cmd: MavCmd, params: [f32; 7]) -> Result<(), LinkError> {
        match self.command(cmd, params).await? {
            CommandOutcome::Result(MavResult::MAV_RESULT_ACCEPTED) => Ok(()),
            outcome => Err(LinkError::Command { cmd, outcome }),
        }
    }

    /// Switches the autopilot to `custom_mode` (MAV_CMD_DO_SET_MODE).
    pub async fn set_mode(&self, custom_mode: u32) -> Result<(), LinkError> {
        let flavour = self.status().flavour.ok_or(LinkError::NoLink)?;
        let (p2, p3) = flavour.set_mode_params(custom_mode);
        let p1 = apm::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32;
        self.command_ok(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [p1, p2, p3, 0.0, 0.0, 0.0, 0.0],
        )
        .await
    }

    /// Arms the motors.
    pub async fn arm(&self) -> Result<(), LinkError> {
        self.command_ok(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
        .await
    }

    /// Takes off to `altitude_m` above home (GUIDED / the autopilot's takeoff).
    pub async fn takeoff(&self, altitude_m: f32) -> Result<(), LinkError> {
        self.command_ok(
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, altitude_m],
        )
        .await
    }

    /// Lands where the vehicle is.
    pub async fn land(&self) -> Result<(), LinkError> {
        let f = self.status().flavour.ok_or(LinkError::NoLink)?;
        self.set_mode(f.land_mode()).await
    }

    /// Returns to launch.
    pub async fn rtl(&self) -> Result<(), LinkError> {
        let f = self.status().flavour.ok_or(LinkError::NoLink)?;
        self.set_mode(f.rtl_mode()).await
    }

    /// Starts streaming setpoints holding `ned_m` / `yaw`, then switches to the offboard mode
    /// (PX4 needs setpoints before the switch; ArduPilot accepts either order).
    pub async fn take_control(&self, ned_m: Vector3<f64>, yaw: f32) -> Result<(), LinkError> {
        let f = self.status().flavour.ok_or(LinkError::NoLink)?;
        self.send(Request::TakeControl(ned_m, yaw))?;
        tokio::time::sleep(Duration::from_millis(500)).await;
        if let Err(e) = self.set_mode(f.offboard_mode()).await {
            let _ = self.send(Request::ReleaseControl);
            return Err(e);
        }
        Ok(())
    }

    /// Moves the streamed setpoint (no effect unless in control).
    pub fn set_target(&self, ned_m: Vector3<f64>, yaw: f32) -> Result<(), LinkError> {
        self.send(Request::SetTarget(ned_m, yaw))
    }

    /// Stops streaming setpoints (the autopilot holds; PX4 falls back to its failsafe mode).
    pub fn release_control(&self) -> Result<(), LinkError> {
        self.send(Request::ReleaseControl)
    }

    /// Starts (Some) or stops (None) watching hover drift around a point.
    pub fn hover_guard(&self, anchor: Option<Vector3<f64>>) -> Result<(), LinkError> {
        self.send(Request::HoverAnchor(anchor))
    }

    /// Sends STATUSTEXT to the ground station (split into chunks when longer than 50 bytes).
    pub fn status_text(&self, severity: apm::MavSeverity, text: &str) -> Result<(), LinkError> {
        self.send(Request::StatusText(severity, text.to_string()))
    }

    /// Sends a NAMED_VALUE_FLOAT (name at most 10 characters).
    pub fn named_float(&self, name: &str, value: f32) -> Result<(), LinkError> {
        self.send(Request::NamedFloat(name.to_string(), value))
    }

    /// Sends a NAMED_VALUE_INT (name at most 10 characters).
    pub fn named_int(&self, name: &str, value: i32) -> Result<(), LinkError> {
        self.send(Request::NamedInt(name.to_string(), value))
    }

    /// Reports progress of the running operator command (COMMAND_ACK IN_PROGRESS).
    pub fn operator_progress(&self, percent: u8) -> Result<(), LinkError> {
        self.send(Request::OperatorProgress(percent.min(100)))
    }

    /// Ends the running operator command with a final result.
    pub fn operator_done(&self, result: MavResult) -> Result<(), LinkError> {
        self.send(Request::OperatorDone(result))
    }
}

/// The link service could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// The transport could not be opened.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The signing key could not be used.
    #[error("signing key {path}: {why}")]
    Key {
        /// The key file.
        path: String,
        /// What is wrong.
        why: String,
    },
}

/// Reads a 32-byte signing key written as 64 hex digits.
pub fn load_signing_key(path: &str) -> Result<[u8; 32], StartError> {
    let err = |why: String| StartError::Key {
        path: path.to_string(),
        why,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
    let hex = text.trim();
    if hex.len() != 64 || !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(err(format!(
            "must hold exactly 64 hex digits (a 32-byte key); found {} characters",
            hex.len()
        )));
    }
    let mut key = [0u8; 32];
    for (i, k) in key.iter_mut().enumerate() {
        *k = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).map_err(|e| err(e.to_string()))?;
    }
    Ok(key)
}

/// Starts the link service on the current tokio runtime. `operator` receives the harvest
/// starts from the ground station; when it is `None` (no camera or servos), starts are
/// refused with a reason.
pub async fn start(
    cfg: &LinkConfig,
    params: Params,
    tlog: Option<TlogWriter<std::io::BufWriter<std::fs::File>>>,
    operator: Option<mpsc::Sender<OperatorRequest>>,
) -> Result<LinkHandle, StartError> {
    let address: LinkAddress =
        cfg.fc
            .parse()
            .map_err(|e: super::address::AddressError| TransportError {
                address: cfg.fc.clone(),
                source: std::io::Error::new(std::io::ErrorKind::InvalidInput, e.to_string()),
            })?;
    let signing = match &cfg.signing {
        Some(SigningSettings { key_file, .. }) => {
            let key = load_signing_key(key_file)?;
            // Sign everything sent; accept unsigned telemetry, reject bad signatures.
            Some(mavlink::SigningData::from_config(
                mavlink::SigningConfig::new(key, 0, true, true),
            ))
        }
        None => None,
    };
    let tr = transport::open(&address).await?;
    let (req_tx, req_rx) = mpsc::unbounded_channel();
    let (status_tx, status_rx) = watch::channel(Status {
        battery_percent: -1,
        ..Status::default()
    });
    let (events, _) = broadcast::channel(64);
    let state: SharedState = Arc::new(Mutex::new(VehicleState::new(5.0, 0.1)));
    let params: SharedParams = Arc::new(Mutex::new(params));
    let start = Instant::now();
    let core = Core {
        cfg: cfg.clone(),
        params: params.clone(),
        tlog,
        operator,
        out: tr.tx,
        seq: 0,
        start,
        state: state.clone(),
        clock: BootClock::new(10.0),
        status: Status {
            battery_percent: -1,
            ..Status::default()
        },
        status_tx,
        events: events.clone(),
        last_fc_heartbeat: None,
        pending: HashMap::new(),
        control: None,
        hover: None,
        hover_alarm: false,
        low_battery_sent: false,
        rate_counts: HashMap::new(),
        rate_window_start: 0.0,
        last_stream_request: f64::NEG_INFINITY,
        operator_cmd: None,
        signing,
        deferred: Default::default(),
        text_id: 0,
        req_self: req_tx.downgrade(),
    };
    tokio::spawn(core.run(tr.rx, req_rx));
    Ok(LinkHandle {
        req: req_tx,
        status: status_rx,
        events,
        state,
        params,
        start,
    })
}

struct Pending {
    tracker: PendingCommand,
    data: apm::COMMAND_LONG_DATA,
    reply: Option<oneshot::Sender<Result<CommandOutcome, LinkError>>>,
}

struct Control {
    target: Vector3<f64>,
    yaw: f32,
}

/// The GCS command being worked on, for progress ACKs.
struct OperatorCmd {
    sysid: u8,
    compid: u8,
}

struct Core {
    cfg: LinkConfig,
    params: SharedParams,
    tlog: Option<TlogWriter<std::io::BufWriter<std::fs::File>>>,
    operator: Option<mpsc::Sender<OperatorRequest>>,
    out: mpsc::Sender<Vec<u8>>,
    seq: u8,
    start: Instant,
    state: SharedState,
    clock: BootClock,
    status: Status,
    status_tx: watch::Sender<Status>,
    events: broadcast::Sender<Event>,
    last_fc_heartbeat: Option<f64>,
    /// Commands in flight, by command number (MavCmd is not hashable).
    pending: HashMap<u32, Pending>,
    control: Option<Control>,
    hover: Option<Vector3<f64>>,
    hover_alarm: bool,
    low_battery_sent: bool,
    rate_counts: HashMap<u32, u32>,
    rate_window_start: f64,
    last_stream_request: f64,
    operator_cmd: Option<OperatorCmd>,
    signing: Option<mavlink::SigningData>,
    deferred: std::collections::VecDeque<(MavCmd, [f32; 7])>,
    text_id: u16,
    req_self: mpsc::WeakUnboundedSender<Request>,
}

/// The telemetry streams requested with SET_MESSAGE_INTERVAL: (message id, name, rate).
fn streams(cfg: &LinkConfig) -> [(u32, &'static str, f64); 5] {
    let r = &cfg.stream_rates_hz;
    [
        (apm::ATTITUDE_DATA::ID, "ATTITUDE", r.attitude),
        (
            apm::LOCAL_POSITION_NED_DATA::ID,
            "LOCAL_POSITION_NED",
            r.local_position,
        ),
        (
            apm::GLOBAL_POSITION_INT_DATA::ID,
            "GLOBAL_POSITION_INT",
            r.global_position,
        ),
        (apm::SYS_STATUS_DATA::ID, "SYS_STATUS", r.sys_status),
        (
            apm::EXTENDED_SYS_STATE_DATA::ID,
            "EXTENDED_SYS_STATE",
            r.extended_sys_state,
        ),
    ]
}

/// An operator parameter's value, or `default` if the store is unavailable.
fn param_value(params: &SharedParams, name: &str, default: f32) -> f64 {
    f64::from(
        params
            .lock()
            .ok()
            .and_then(|p| p.get(name))
            .unwrap_or(default),
    )
}

fn unix_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

impl Core {
    fn now(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    fn sysid(&self) -> u8 {
        self.status.system_id.unwrap_or(self.cfg.system_id)
    }

    fn emit(&mut self, e: Event) {
        // Status first, so a reader reacting to the event sees the state that caused it.
        self.publish();
        if matches!(e, Event::Connected { .. }) {
            tracing::info!("link event: {e:?}");
        } else {
            tracing::warn!("link event: {e:?}");
        }
        let _ = self.events.send(e);
    }

    fn record(&mut self, frame: &[u8]) {
        if let Some(t) = &mut self.tlog {
            if let Err(e) = t.record(unix_us(), frame) {
                tracing::error!("tlog write failed, logging stops: {e}");
                self.tlog = None;
            }
        }
    }

    fn send(&mut self, msg: &MavMessage) {
        let header = MavHeader {
            system_id: u32::from(self.sysid()),
            component_id: self.cfg.component_id,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        let frame = encode_signed(header, msg, self.signing.as_ref());
        self.record(&frame);
        // A full queue means the link is down or saturated: dropping is what a radio would do.
        let _ = self.out.try_send(frame);
    }

    async fn run(
        mut self,
        mut rx: mpsc::Receiver<Vec<u8>>,
        mut req: mpsc::UnboundedReceiver<Request>,
    ) {
        let mut heartbeat = tokio::time::interval(Duration::from_secs(1));
        let mut tick = tokio::time::interval(TICK);
        let mut setpoints =
            tokio::time::interval(Duration::from_secs_f64(1.0 / self.cfg.setpoint_rate_hz));
        setpoints.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            tokio::select! {
                f = rx.recv() => match f {
                    Some(f) => self.on_frame(&f),
                    None => return,
                },
                r = req.recv() => match r {
                    Some(r) => self.on_request(r),
                    None => {
                        self.release("the application stopped");
                        if let Some(t) = &mut self.tlog { let _ = t.flush(); }
                        return;
                    }
                },
                _ = heartbeat.tick() => {
                    self.send_heartbeat();
                    if let Some(t) = &mut self.tlog { let _ = t.flush(); }
                },
                _ = tick.tick() => {
                    let now = self.now();
                    self.check_link(now);
                    self.poll_commands(now);
                    self.check_rates(now);
                    self.publish();
                },
                _ = setpoints.tick() => self.send_setpoint(),
            }
        }
    }

    fn publish(&mut self) {
        self.status.in_control = self.control.is_some();
        self.status.clock_error_ms = self.clock.offset().map(|o| o.error_bound_s * 1e3);
        let s = self.status.clone();
        self.status_tx.send_if_modified(|old| {
            if *old != s {
                *old = s;
                true
            } else {
                false
            }
        });
    }

    fn send_heartbeat(&mut self) {
        let msg = MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: apm::MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: apm::MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: apm::MavModeFlag::empty(),
            system_status: if self.control.is_some() {
                apm::MavState::MAV_STATE_ACTIVE
            } else {
                apm::MavState::MAV_STATE_STANDBY
            },
            mavlink_version: 3,
        });
        self.send(&msg);
    }

    fn release(&mut self, why: &str) {
        if self.control.take().is_some() {
            tracing::info!("setpoints stopped: {why}");
        }
        self.hover = None;
        self.publish();
    }

    fn check_link(&mut self, now: f64) {
        let Some(last) = self.last_fc_heartbeat else {
            return;
        };
        if self.status.link_up && now - last > self.cfg.heartbeat_timeout_s {
            self.status.link_up = false;
            self.status.link_losses += 1;
            self.release("link lost");
            // Commands in flight cannot be answered any more.
            for (_, p) in self.pending.drain() {
                if let Some(r) = p.reply {
                    let _ = r.send(Err(LinkError::NoLink));
                }
            }
            self.emit(Event::LinkLost);
        }
    }

    fn on_frame(&mut self, frame: &[u8]) {
        self.record(frame);
        let (h, msg) = match decode_verified(frame, self.signing.as_ref()) {
            Ok(x) => x,
            Err(e) => {
                tracing::debug!("{e}");
                return;
            }
        };
        let msg = match msg {
            MavMessage::COMMAND_INT(c) => MavMessage::COMMAND_LONG(command_int_as_long(&c)),
            other => other,
        };
        let unsigned_refused = self
            .cfg
            .signing
            .as_ref()
            .is_some_and(|s| s.require_signed_commands)
            && !is_signed(frame);
        let now = self.now();
        let sys = h.system_id as u8;
        let from_fc =
            h.component_id == AUTOPILOT_COMPONENT && self.status.system_id.is_none_or(|s| s == sys);
        if from_fc {
            *self.rate_counts.entry(msg.message_id()).or_insert(0) += 1;
        }
        match msg {
            MavMessage::HEARTBEAT(hb) if h.component_id == AUTOPILOT_COMPONENT => {
                self.on_fc_heartbeat(sys, &hb, now)
            }
            MavMessage::ATTITUDE(a) if from_fc => {
                let boot = f64::from(a.time_boot_ms) * 1e-3;
                self.clock.observe(boot, now);
                let t = self.clock.to_local(boot).unwrap_or(now);
                let s = AttitudeSample::from_euler(
                    t,
                    f64::from(a.roll),
                    f64::from(a.pitch),
                    f64::from(a.yaw),
                );
                if let Ok(mut st) = self.state.lock() {
                    let _ = st.push_attitude(s);
                }
            }
            MavMessage::LOCAL_POSITION_NED(p) if from_fc => {
                let boot = f64::from(p.time_boot_ms) * 1e-3;
                self.clock.observe(boot, now);
                let t = self.clock.to_local(boot).unwrap_or(now);
                let ned = Vector3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z));
                let s = PositionSample {
                    t,
                    ned_m: ned,
                    vel_mps: Vector3::new(f64::from(p.vx), f64::from(p.vy), f64::from(p.vz)),
                };
                if let Ok(mut st) = self.state.lock() {
                    let _ = st.push_position(s);
                }
                self.check_hover(ned);
            }
            MavMessage::SYS_STATUS(s) if from_fc => self.on_battery(s.battery_remaining),
            MavMessage::COMMAND_ACK(ack) if from_fc => self.on_ack(&ack, now),
            MavMessage::COMMAND_LONG(c)
                if unsigned_refused
                    && self.addressed_to_us(c.target_system, c.target_component)
                    && c.target_component != 0 =>
            {
                let (sys, comp) = (h.system_id as u8, h.component_id);
                self.ack_gcs(sys, comp, c.command, MavResult::MAV_RESULT_DENIED, 0);
                self.status_text(
                    apm::MavSeverity::MAV_SEVERITY_WARNING,
                    "AvoHarvest: unsigned command refused (signing required)",
                );
            }
            MavMessage::PARAM_SET(p)
                if unsigned_refused
                    && self.addressed_to_us(p.target_system, p.target_component) =>
            {
                self.status_text(
                    apm::MavSeverity::MAV_SEVERITY_WARNING,
                    "AvoHarvest: unsigned PARAM_SET refused (signing required)",
                );
            }
            MavMessage::COMMAND_LONG(c) => self.on_gcs_command(&h, &c),
            MavMessage::PARAM_REQUEST_LIST(p)
                if self.addressed_to_us(p.target_system, p.target_component) =>
            {
                for i in 0..params::SPECS.len() {
                    self.send_param(i);
                }
            }
            MavMessage::PARAM_REQUEST_READ(p)
                if self.addressed_to_us(p.target_system, p.target_component) =>
            {
                let by_name = params::spec_index(&text(&p.param_id));
                let i = if p.param_index >= 0 {
                    Some(p.param_index as usize)
                } else {
                    by_name
                };
                if let Some(i) = i.filter(|i| *i < params::SPECS.len()) {
                    self.send_param(i);
                }
            }
            MavMessage::PARAM_SET(p)
                if self.addressed_to_us(p.target_system, p.target_component) =>
            {
                let name = text(&p.param_id);
                let value = match params::spec_index(&name).map(|i| &params::SPECS[i]) {
                    // INT32 parameters travel bit-cast in the float field.
                    Some(s)
                        if s.integer && p.param_type == apm::MavParamType::MAV_PARAM_TYPE_INT32 =>
                    {
                        p.param_value.to_bits() as i32 as f32
                    }
                    _ => p.param_value,
                };
                let result = match self.params.lock() {
                    Ok(mut params) => params.set(&name, value).map_err(|e| e.to_string()),
                    Err(_) => Err("parameter store unavailable".to_string()),
                };
                match result {
                    Ok(i) => self.send_param(i),
                    Err(e) => {
                        tracing::warn!("PARAM_SET: {e}");
                        self.status_text(apm::MavSeverity::MAV_SEVERITY_WARNING, &e);
                        // The protocol answers a refused set with the unchanged value.
                        if let Some(i) = params::spec_index(&name) {
                            self.send_param(i);
                        }
                    }
                }
            }
            _ => {}
        }
    }

    fn addressed_to_us(&self, sys: u8, comp: u8) -> bool {
        (sys == 0 || sys == self.sysid()) && (comp == 0 || comp == self.cfg.component_id)
    }

    fn on_fc_heartbeat(&mut self, sys: u8, hb: &apm::HEARTBEAT_DATA, now: f64) {
        let Some(flavour) = Flavour::from_autopilot(hb.autopilot) else {
            return;
        };
        if self.status.system_id.is_some_and(|s| s != sys) {
            return;
        }
        self.last_fc_heartbeat = Some(now);
        let was_up = self.status.link_up;
        self.status.system_id = Some(sys);
        self.status.flavour = Some(flavour);
        self.status.link_up = true;
        self.status.armed = hb
            .base_mode
            .contains(apm::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
        let mode_changed = self.status.custom_mode != hb.custom_mode;
        self.status.custom_mode = hb.custom_mode;
        if !was_up {
            self.emit(Event::Connected {
                system_id: sys,
                flavour,
            });
            self.request_streams(now);
        }
        if mode_changed
            && self.control.is_some()
            && !flavour.is_offboard(hb.custom_mode)
            && self.offboard_confirmed()
        {
            let mode = flavour.mode_name(hb.custom_mode);
            self.release("the pilot (or a failsafe) changed mode");
            self.emit(Event::PilotTakeover { mode });
        }
    }

    /// True once the offboard mode switch was acknowledged (before that, the vehicle is
    /// expected not to be in the offboard mode yet).
    fn offboard_confirmed(&self) -> bool {
        !self
            .pending
            .contains_key(&(MavCmd::MAV_CMD_DO_SET_MODE as u32))
    }

    fn on_battery(&mut self, pct: i8) {
        self.status.battery_percent = pct;
        let limit = self.param("AVO_LOW_BATT", 25.0) as f32;
        if pct >= 0 && f32::from(pct) <= limit {
            if !self.low_battery_sent {
                self.low_battery_sent = true;
                self.release("low battery");
                self.status_text(
                    apm::MavSeverity::MAV_SEVERITY_CRITICAL,
                    &format!("AvoHarvest: battery {pct}% <= {limit}%, arms stow, companion stops commanding"),
                );
                self.emit(Event::LowBattery { percent: pct });
            }
        } else {
            self.low_battery_sent = false;
        }
    }

    fn check_hover(&mut self, ned: Vector3<f64>) {
        let Some(anchor) = self.hover else { return };
        let drift = (ned - anchor).norm();
        let tol = self.param("AVO_HOVER_TOL", 0.05);
        if drift > tol && !self.hover_alarm {
            self.hover_alarm = true;
            self.emit(Event::HoverDrift { drift_m: drift });
        } else if drift <= tol {
            self.hover_alarm = false;
        }
    }

    fn request_streams(&mut self, now: f64) {
        self.last_stream_request = now;
        self.status.stream_requests += 1;
        self.rate_counts.clear();
        self.rate_window_start = now;
        if self.status.legacy_streams {
            self.request_data_streams();
            return;
        }
        for (id, _, hz) in streams(&self.cfg) {
            let interval_us = if hz > 0.0 { 1e6 / hz } else { -1.0 };
            let params = [id as f32, interval_us as f32, 0.0, 0.0, 0.0, 0.0, 0.0];
            // One SET_MESSAGE_INTERVAL per stream: the command id alone cannot tell the ACKs
            // apart, so they go out one after another through the retry machinery.
            self.queue_command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, params, None);
        }
    }

    /// ArduPilot's older stream groups, for autopilots that refuse SET_MESSAGE_INTERVAL.
    /// Deprecated in MAVLink since 2015 but still honoured by ArduPilot: it is the fallback.
    #[allow(deprecated)]
    fn request_data_streams(&mut self) {
        let r = &self.cfg.stream_rates_hz;
        let groups = [
            (apm::MavDataStream::MAV_DATA_STREAM_EXTRA1, r.attitude),
            (
                apm::MavDataStream::MAV_DATA_STREAM_POSITION,
                r.local_position.max(r.global_position),
            ),
            (
                apm::MavDataStream::MAV_DATA_STREAM_EXTENDED_STATUS,
                r.sys_status.max(r.extended_sys_state),
            ),
        ];
        let target = self.sysid();
        for (stream, hz) in groups {
            self.send(&MavMessage::REQUEST_DATA_STREAM(
                apm::REQUEST_DATA_STREAM_DATA {
                    req_message_rate: hz.round() as u16,
                    target_system: target,
                    target_component: AUTOPILOT_COMPONENT,
                    req_stream_id: stream,
                    start_stop: 1,
                },
            ));
        }
    }

    fn check_rates(&mut self, now: f64) {
        if now - self.rate_window_start < RATE_WINDOW_S {
            return;
        }
        let span = now - self.rate_window_start;
        let rates: Vec<(&'static str, f64, f64)> = streams(&self.cfg)
            .iter()
            .map(|(id, name, hz)| {
                (
                    *name,
                    f64::from(*self.rate_counts.get(id).unwrap_or(&0)) / span,
                    *hz,
                )
            })
            .collect();
        self.status.rates_hz = rates.iter().map(|(n, r, _)| (*n, *r)).collect();
        self.rate_counts.clear();
        self.rate_window_start = now;
        let low = rates.iter().any(|(_, r, want)| *r < RATE_FLOOR * want);
        if low
            && self.status.link_up
            && now - self.last_stream_request > REREQUEST_S
            && self.pending.is_empty()
        {
            tracing::warn!(
                "telemetry rates fell ({:?}); requesting the streams again",
                self.status.rates_hz
            );
            self.request_streams(now);
        }
    }

    fn queue_command(
        &mut self,
        cmd: MavCmd,
        params: [f32; 7],
        reply: Option<oneshot::Sender<Result<CommandOutcome, LinkError>>>,
    ) {
        if !self.status.link_up {
            if let Some(r) = reply {
                let _ = r.send(Err(LinkError::NoLink));
            }
            return;
        }
        if self.pending.contains_key(&(cmd as u32)) {
            match reply {
                // The link's own requests wait their turn: ACKs only name the command.
                None => self.deferred.push_back((cmd, params)),
                Some(r) => {
                    let _ = r.send(Err(LinkError::Busy(cmd)));
                }
            }
            return;
        }
        let data = apm::COMMAND_LONG_DATA {
            param1: params[0],
            param2: params[1],
            param3: params[2],
            param4: params[3],
            param5: params[4],
            param6: params[5],
            param7: params[6],
            command: cmd,
            target_system: self.sysid(),
            target_component: AUTOPILOT_COMPONENT,
            confirmation: 0,
        };
        self.send(&MavMessage::COMMAND_LONG(data.clone()));
        let tracker = PendingCommand::sent(CommandPolicy::default(), self.now());
        self.pending.insert(
            cmd as u32,
            Pending {
                tracker,
                data,
                reply,
            },
        );
    }

    fn finish_command(&mut self, cmd: MavCmd, outcome: CommandOutcome) {
        let Some(p) = self.pending.remove(&(cmd as u32)) else {
            return;
        };
        tracing::debug!("command {cmd:?}: {outcome:?}");
        if let Some(r) = p.reply {
            let _ = r.send(Ok(outcome));
        } else if cmd == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL
            && outcome != CommandOutcome::Result(MavResult::MAV_RESULT_ACCEPTED)
            && !self.status.legacy_streams
        {
            tracing::warn!(
                "SET_MESSAGE_INTERVAL refused ({outcome:?}); falling back to REQUEST_DATA_STREAM"
            );
            self.status.legacy_streams = true;
            self.deferred
                .retain(|(c, _)| *c != MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL);
            self.request_data_streams();
        }
        if let Some(i) = self
            .deferred
            .iter()
            .position(|(c, _)| *c as u32 == cmd as u32)
        {
            if let Some((c, p)) = self.deferred.remove(i) {
                self.queue_command(c, p, None);
            }
        }
    }

    fn on_ack(&mut self, ack: &apm::COMMAND_ACK_DATA, now: f64) {
        let done = match self.pending.get_mut(&(ack.command as u32)) {
            Some(p) => p.tracker.on_ack(ack.result, ack.progress, now),
            None => return,
        };
        if let Some(outcome) = done {
            self.finish_command(ack.command, outcome);
        }
    }

    fn poll_commands(&mut self, now: f64) {
        let mut resend = Vec::new();
        let mut done = Vec::new();
        for p in self.pending.values_mut() {
            match p.tracker.poll(now) {
                CommandStep::Wait => {}
                CommandStep::Resend { confirmation } => {
                    p.data.confirmation = confirmation;
                    resend.push(MavMessage::COMMAND_LONG(p.data.clone()));
                }
                CommandStep::Done(o) => done.push((p.data.command, o)),
            }
        }
        for m in resend {
            self.send(&m);
        }
        for (cmd, o) in done {
            self.finish_command(cmd, o);
        }
    }

    fn send_setpoint(&mut self) {
        if !self.status.link_up {
            return;
        }
        let Some(c) = &self.control else { return };
        use apm::PositionTargetTypemask as M;
        // Position and yaw only: every velocity, acceleration and yaw-rate field ignored.
        let mask = M::POSITION_TARGET_TYPEMASK_VX_IGNORE
            | M::POSITION_TARGET_TYPEMASK_VY_IGNORE
            | M::POSITION_TARGET_TYPEMASK_VZ_IGNORE
            | M::POSITION_TARGET_TYPEMASK_AX_IGNORE
            | M::POSITION_TARGET_TYPEMASK_AY_IGNORE
            | M::POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | M::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
        let msg =
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(apm::SET_POSITION_TARGET_LOCAL_NED_DATA {
                time_boot_ms: (self.now() * 1e3) as u32,
                x: c.target.x as f32,
                y: c.target.y as f32,
                z: c.target.z as f32,
                vx: 0.0,
                vy: 0.0,
                vz: 0.0,
                afx: 0.0,
                afy: 0.0,
                afz: 0.0,
                yaw: c.yaw,
                yaw_rate: 0.0,
                type_mask: mask,
                target_system: self.sysid(),
                target_component: AUTOPILOT_COMPONENT,
                coordinate_frame: apm::MavFrame::MAV_FRAME_LOCAL_NED,
            });
        self.send(&msg);
        self.status.setpoints_sent += 1;
    }

    fn on_request(&mut self, r: Request) {
        match r {
            Request::Command { cmd, params, reply } => self.queue_command(cmd, params, Some(reply)),
            Request::TakeControl(target, yaw) => {
                if self.status.link_up {
                    self.control = Some(Control { target, yaw });
                    self.send_setpoint();
                }
            }
            Request::SetTarget(target, yaw) => {
                if let Some(c) = &mut self.control {
                    c.target = target;
                    c.yaw = yaw;
                }
            }
            Request::ReleaseControl => self.release("released by the application"),
            Request::HoverAnchor(a) => {
                self.hover = a;
                self.hover_alarm = false;
            }
            Request::StatusText(sev, text) => self.status_text(sev, &text),
            Request::NamedFloat(name, value) => {
                let msg = MavMessage::NAMED_VALUE_FLOAT(apm::NAMED_VALUE_FLOAT_DATA {
                    time_boot_ms: (self.now() * 1e3) as u32,
                    value,
                    name: name.as_str().into(),
                });
                self.send(&msg);
            }
            Request::NamedInt(name, value) => {
                let msg = MavMessage::NAMED_VALUE_INT(apm::NAMED_VALUE_INT_DATA {
                    time_boot_ms: (self.now() * 1e3) as u32,
                    value,
                    name: name.as_str().into(),
                });
                self.send(&msg);
            }
            Request::OperatorProgress(pct) => {
                if let Some(o) = &self.operator_cmd {
                    let (s, c) = (o.sysid, o.compid);
                    self.ack_gcs(
                        s,
                        c,
                        MavCmd::MAV_CMD_USER_1,
                        MavResult::MAV_RESULT_IN_PROGRESS,
                        pct,
                    );
                }
            }
            Request::OperatorDone(result) => {
                if let Some(o) = self.operator_cmd.take() {
                    self.ack_gcs(o.sysid, o.compid, MavCmd::MAV_CMD_USER_1, result, 100);
                }
            }
        }
    }

    fn ack_gcs(&mut self, sys: u8, comp: u8, command: MavCmd, result: MavResult, progress: u8) {
        self.send(&MavMessage::COMMAND_ACK(apm::COMMAND_ACK_DATA {
            command,
            result,
            progress,
            result_param2: 0,
            target_system: sys,
            target_component: comp,
        }));
    }

    fn on_gcs_command(&mut self, h: &MavHeader, c: &apm::COMMAND_LONG_DATA) {
        if !self.addressed_to_us(c.target_system, c.target_component) || c.target_component == 0 {
            return;
        }
        let (sys, comp) = (h.system_id as u8, h.component_id);
        if !self.cfg.gcs_system_ids.contains(&sys) {
            tracing::warn!(
                "command {:?} from system {sys}, which is not a configured ground station",
                c.command
            );
            self.ack_gcs(sys, comp, c.command, MavResult::MAV_RESULT_DENIED, 0);
            return;
        }
        match c.command {
            MavCmd::MAV_CMD_USER_1 => self.on_start(sys, comp, c),
            MavCmd::MAV_CMD_USER_2 => {
                self.release("operator abort");
                if let Some(o) = self.operator_cmd.take() {
                    self.ack_gcs(
                        o.sysid,
                        o.compid,
                        MavCmd::MAV_CMD_USER_1,
                        MavResult::MAV_RESULT_CANCELLED,
                        0,
                    );
                }
                self.ack_gcs(sys, comp, c.command, MavResult::MAV_RESULT_ACCEPTED, 0);
                self.status_text(
                    apm::MavSeverity::MAV_SEVERITY_WARNING,
                    "AvoHarvest: abort, arms stowing, holding position",
                );
                self.emit(Event::Abort);
            }
            other => self.ack_gcs(sys, comp, other, MavResult::MAV_RESULT_UNSUPPORTED, 0),
        }
    }

    fn on_start(&mut self, sys: u8, comp: u8, c: &apm::COMMAND_LONG_DATA) {
        if self.operator_cmd.is_some() {
            // A retry of the running start, or a second start: report the one in progress.
            let result = if c.confirmation > 0 {
                MavResult::MAV_RESULT_IN_PROGRESS
            } else {
                MavResult::MAV_RESULT_TEMPORARILY_REJECTED
            };
            self.ack_gcs(sys, comp, c.command, result, 0);
            return;
        }
        let valid = |v: f32| v.is_finite() && v >= 0.0 && v.fract() == 0.0;
        if !valid(c.param1) || !valid(c.param2) {
            self.ack_gcs(sys, comp, c.command, MavResult::MAV_RESULT_DENIED, 0);
            self.status_text(
                apm::MavSeverity::MAV_SEVERITY_ERROR,
                "AvoHarvest: start needs param1 = mission index >= 0 and param2 = max fruits >= 0 (whole numbers)",
            );
            return;
        }
        let Some(op) = self.operator.clone() else {
            self.ack_gcs(sys, comp, c.command, MavResult::MAV_RESULT_DENIED, 0);
            self.status_text(
                apm::MavSeverity::MAV_SEVERITY_ERROR,
                "AvoHarvest: cannot harvest: no camera and no arm servos are attached to this companion",
            );
            return;
        };
        let (tx, rx) = oneshot::channel();
        let req = OperatorRequest {
            mission: c.param1 as u32,
            max_fruits: c.param2 as u32,
            reply: tx,
        };
        // No autopilot, or the engine is busy with a previous start: try again later.
        if !self.status.link_up || op.try_send(req).is_err() {
            let result = MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
            self.ack_gcs(sys, comp, c.command, result, 0);
            return;
        }
        // The engine answers within its own time; until then the GCS sees IN_PROGRESS.
        self.operator_cmd = Some(OperatorCmd {
            sysid: sys,
            compid: comp,
        });
        self.ack_gcs(sys, comp, c.command, MavResult::MAV_RESULT_IN_PROGRESS, 0);
        let this = self.req_self.clone();
        tokio::spawn(async move {
            let (result, text) = match tokio::time::timeout(Duration::from_secs(2), rx).await {
                Ok(Ok(x)) => x,
                _ => (
                    MavResult::MAV_RESULT_FAILED,
                    "AvoHarvest: the harvest engine did not answer".to_string(),
                ),
            };
            let Some(this) = this.upgrade() else { return };
            if !text.is_empty() {
                let _ = this.send(Request::StatusText(
                    apm::MavSeverity::MAV_SEVERITY_INFO,
                    text,
                ));
            }
            if result != MavResult::MAV_RESULT_IN_PROGRESS {
                let _ = this.send(Request::OperatorDone(result));
            }
        });
    }

    fn param(&self, name: &str, default: f32) -> f64 {
        param_value(&self.params, name, default)
    }

    fn send_param(&mut self, i: usize) {
        let Some((spec, value)) = self.params.lock().ok().and_then(|p| p.at(i)) else {
            return;
        };
        let (param_value, param_type) = if spec.integer {
            // MAVLink carries INT32 parameters bit-cast inside the float field.
            (
                f32::from_bits(value as i32 as u32),
                apm::MavParamType::MAV_PARAM_TYPE_INT32,
            )
        } else {
            (value, apm::MavParamType::MAV_PARAM_TYPE_REAL32)
        };
        let msg = MavMessage::PARAM_VALUE(apm::PARAM_VALUE_DATA {
            param_value,
            param_count: params::SPECS.len() as u16,
            param_index: i as u16,
            param_id: spec.name.into(),
            param_type,
        });
        self.send(&msg);
    }

    /// STATUSTEXT, split into 50-byte chunks sharing an id when longer (MAVLink 2 extension).
    fn status_text(&mut self, severity: apm::MavSeverity, text: &str) {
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
