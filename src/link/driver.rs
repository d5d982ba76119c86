//! The link's tokio side: one task moves frames between the transport and the
//! [`super::core::Core`], ticks it every 20 ms, and publishes what it keeps: the status and
//! the safety state on `watch` channels (never lost, however slow the reader), the
//! parameters on a `watch`, the vehicle samples into the shared state history, display
//! events on a broadcast queue. File I/O never runs on the task: the tlog and the parameter
//! file have writer threads of their own.
//!
//! [`LinkHandle`] is the application's side: commands, control, telemetry to the ground
//! station, and the vehicle pose at any recent time.

use mavlink::dialects::ardupilotmega::{self as apm, MavCmd, MavResult};
use nalgebra::Vector3;
use std::sync::{mpsc as std_mpsc, Arc, Mutex};
use std::time::Duration;
use tokio::sync::{broadcast, mpsc, oneshot, watch};

use super::command::CommandOutcome;
use super::core::{Core, Event, Input, LinkError, OperatorRequest, Output, Request, Status};
use super::safety::Safety;
use super::transport::{self, TransportError};
use crate::config::{LinkConfig, SigningSettings};
use crate::estimate::state::{PositionSample, StateError, VehiclePose, VehicleState};
use crate::io::address::LinkAddress;
use crate::params::Params;
use crate::time::{SharedClock, Timestamp};
use crate::tlog::TlogWriter;

/// How often the core is ticked (timeouts, setpoints, heartbeats).
const TICK: Duration = Duration::from_millis(20);
/// Packets the tlog writer may fall behind by before packets are dropped (and counted).
const TLOG_QUEUE: usize = 8192;

/// Vehicle state shared with readers in other tasks (perception, harvest).
pub type SharedState = Arc<Mutex<VehicleState>>;

/// The tlog file writer as the link uses it.
pub type Tlog = TlogWriter<std::io::BufWriter<std::fs::File>>;

/// The application's side of the link.
#[derive(Debug, Clone)]
pub struct LinkHandle {
    req: mpsc::UnboundedSender<Request>,
    status: watch::Receiver<Status>,
    safety: watch::Receiver<Safety>,
    params: watch::Receiver<Params>,
    events: broadcast::Sender<Event>,
    finished: watch::Receiver<bool>,
    state: SharedState,
    clock: SharedClock,
}

impl LinkHandle {
    fn send(&self, r: Request) -> Result<(), LinkError> {
        self.req.send(r).map_err(|_| LinkError::Closed)
    }

    /// Now, on the link's clock (the clock of the vehicle state history and the tlog).
    pub fn now(&self) -> Timestamp {
        self.clock.now()
    }

    /// The clock the link runs on.
    pub fn clock(&self) -> &SharedClock {
        &self.clock
    }

    /// The vehicle state history, for pose interpolation at capture times.
    pub fn state(&self) -> &SharedState {
        &self.state
    }

    /// The vehicle pose at `t` (e.g. a frame's capture time), interpolated.
    pub fn pose_at(&self, t: Timestamp) -> Result<VehiclePose, StateError> {
        // A writer that panicked leaves no trustworthy history: no pose, so no arm motion.
        let s = self.state.lock().map_err(|_| StateError::Unavailable)?;
        s.pose_at(t)
    }

    /// The newest position sample.
    pub fn latest_position(&self) -> Option<PositionSample> {
        self.state.lock().ok().and_then(|s| s.latest_position())
    }

    /// The operator parameters now (the ground station sets them).
    pub fn params(&self) -> Params {
        self.params.borrow().clone()
    }

    /// One operator parameter, by its name in [`crate::params::SPECS`].
    pub fn param(&self, name: &str) -> f64 {
        f64::from(self.params.borrow().value(name))
    }

    /// The latest status.
    pub fn status(&self) -> Status {
        self.status.borrow().clone()
    }

    /// The latest safety state.
    pub fn safety(&self) -> Safety {
        self.safety.borrow().clone()
    }

    /// A receiver of the safety state: the latest value always, whatever was missed.
    pub fn watch_safety(&self) -> watch::Receiver<Safety> {
        self.safety.clone()
    }

    /// A receiver of display events from now on (lossy for slow readers: react to safety
    /// through [`LinkHandle::watch_safety`], not here).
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
    /// (PX4 needs setpoints before the switch; ArduPilot accepts either order). Refused
    /// without a link or while the battery is low.
    pub async fn take_control(&self, ned_m: Vector3<f64>, yaw: f32) -> Result<(), LinkError> {
        let f = self.status().flavour.ok_or(LinkError::NoLink)?;
        let sent_before = self.status().setpoints_sent;
        let stops_before = self.safety().stops;
        let (tx, rx) = oneshot::channel();
        self.send(Request::TakeControl {
            target_ned_m: ned_m,
            yaw,
            reply: tx,
        })?;
        rx.await.map_err(|_| LinkError::Closed)??;
        // PX4 switches to OFFBOARD only with setpoints already streaming (> 2 Hz): wait
        // until a few have gone out (each one changes the status), or a stop.
        let mut status = self.status.clone();
        let safety = self.safety.clone();
        let stopped = move || safety.borrow().stopped_since(stops_before);
        let streaming = status.wait_for(|s| s.setpoints_sent >= sent_before + 4 || stopped());
        match tokio::time::timeout(Duration::from_secs(3), streaming).await {
            Ok(Ok(_)) if !self.safety().stopped_since(stops_before) => {}
            Ok(Ok(_)) => {
                let why = self.safety().last_stop.map(|s| s.reason.to_string());
                return Err(LinkError::Refused(why.unwrap_or_default()));
            }
            Ok(Err(_)) => return Err(LinkError::Closed),
            Err(_) => {
                let _ = self.send(Request::ReleaseControl);
                return Err(LinkError::NoLink);
            }
        }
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

    /// Stops commanding (a safety stop), flushes the tlog and the parameters, and waits
    /// until the link task has finished.
    pub async fn shutdown(&self) {
        let _ = self.send(Request::Shutdown);
        let mut finished = self.finished.clone();
        // An error means the task is gone already: finished either way.
        let _ = finished.wait_for(|f| *f).await;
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

/// Starts the link service on the current tokio runtime, on `clock`. `operator` receives
/// the harvest starts from the ground station; when it is `None` (no camera or servos),
/// starts are refused with a reason.
pub async fn start(
    clock: SharedClock,
    cfg: &LinkConfig,
    params: Params,
    tlog: Option<Tlog>,
    operator: Option<mpsc::Sender<OperatorRequest>>,
) -> Result<LinkHandle, StartError> {
    let address: LinkAddress = cfg
        .fc
        .parse()
        .map_err(|e: crate::io::address::AddressError| TransportError {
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
    let core = Core::new(cfg.clone(), params, signing, operator, clock.now());
    let (status_tx, status_rx) = watch::channel(core.status().clone());
    let (safety_tx, safety_rx) = watch::channel(core.safety().clone());
    let (params_tx, params_rx) = watch::channel(core.params().clone());
    let (finished_tx, finished_rx) = watch::channel(false);
    let (events, _) = broadcast::channel(64);
    let state: SharedState = Arc::new(Mutex::new(VehicleState::new(5.0, 0.1)));
    let driver = Driver {
        core,
        clock: clock.clone(),
        out: tr.tx,
        tlog: tlog.map(|t| TlogThread::spawn(t, req_tx.downgrade())),
        saver: ParamSaver::spawn(req_tx.downgrade()),
        status_tx,
        safety_tx,
        params_tx,
        events: events.clone(),
        state: state.clone(),
        rejected_samples: 0,
    };
    tokio::spawn(async move {
        driver.run(tr.rx, req_rx).await;
        let _ = finished_tx.send(true);
    });
    Ok(LinkHandle {
        req: req_tx,
        status: status_rx,
        safety: safety_rx,
        params: params_rx,
        events,
        finished: finished_rx,
        state,
        clock,
    })
}

struct Driver {
    core: Core,
    clock: SharedClock,
    out: mpsc::Sender<Vec<u8>>,
    tlog: Option<TlogThread>,
    saver: ParamSaver,
    status_tx: watch::Sender<Status>,
    safety_tx: watch::Sender<Safety>,
    params_tx: watch::Sender<Params>,
    events: broadcast::Sender<Event>,
    state: SharedState,
    rejected_samples: u64,
}

impl Driver {
    async fn run(
        mut self,
        mut rx: mpsc::Receiver<Vec<u8>>,
        mut req: mpsc::UnboundedReceiver<Request>,
    ) {
        let mut tick = tokio::time::interval(TICK);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            let input = tokio::select! {
                f = rx.recv() => match f {
                    Some(f) => {
                        self.log(&f);
                        Input::Frame(f)
                    }
                    None => Input::Request(Request::Shutdown),
                },
                r = req.recv() => match r {
                    Some(r) => Input::Request(r),
                    None => Input::Request(Request::Shutdown),
                },
                _ = tick.tick() => Input::Tick,
            };
            let last = matches!(input, Input::Request(Request::Shutdown));
            let outputs = self.core.handle(input, self.clock.now());
            self.apply(outputs);
            if last {
                break;
            }
        }
        // Writers finish what they were given; their joins block, so not on a worker.
        let (tlog, saver) = (self.tlog.take(), self.saver);
        let _ = tokio::task::spawn_blocking(move || {
            if let Some(t) = tlog {
                t.finish();
            }
            saver.finish();
        })
        .await;
    }

    fn log(&mut self, frame: &[u8]) {
        if let Some(t) = &mut self.tlog {
            t.record(self.clock.now(), frame);
        }
    }

    fn apply(&mut self, outputs: Vec<Output>) {
        let mut events = Vec::new();
        for o in outputs {
            match o {
                Output::Send(frame) => {
                    self.log(&frame);
                    // A full queue means the link is down or saturated: dropping is what a
                    // radio would do.
                    let _ = self.out.try_send(frame);
                }
                Output::SaveParams(p) => self.saver.save(p),
                Output::Attitude(s) => self.push_sample(|st| st.push_attitude(s)),
                Output::Position(s) => self.push_sample(|st| st.push_position(s)),
                Output::Event(e) => events.push(e),
            }
        }
        // State first, so a reader reacting to an event sees the state that caused it.
        let mut status = self.core.status().clone();
        status.rejected_samples = self.rejected_samples;
        status.tlog_dropped = self.tlog.as_ref().map_or(0, TlogThread::dropped);
        publish(&self.status_tx, status);
        publish(&self.safety_tx, self.core.safety().clone());
        publish(&self.params_tx, self.core.params().clone());
        for e in events {
            let _ = self.events.send(e);
        }
    }

    fn push_sample(&mut self, push: impl FnOnce(&mut VehicleState) -> Result<(), StateError>) {
        let result = match self.state.lock() {
            Ok(mut st) => push(&mut st),
            // Poisoned: stop feeding it; readers then get no recent pose and stay stowed.
            Err(_) => Err(StateError::Unavailable),
        };
        if let Err(e) = result {
            self.rejected_samples += 1;
            tracing::debug!("state sample not stored: {e}");
        }
    }
}

fn publish<T: PartialEq>(tx: &watch::Sender<T>, value: T) {
    tx.send_if_modified(|old| {
        if *old != value {
            *old = value;
            true
        } else {
            false
        }
    });
}

/// The tlog on a thread of its own: the link task only queues packets. A write failure (a
/// full disk) stops the logging, never the link, and comes back to the core as a request so
/// the ground station hears of it.
struct TlogThread {
    tx: std_mpsc::SyncSender<(Timestamp, Vec<u8>)>,
    dropped: u64,
    join: std::thread::JoinHandle<()>,
}

impl TlogThread {
    fn spawn(mut w: Tlog, back: mpsc::WeakUnboundedSender<Request>) -> Self {
        let (tx, rx) = std_mpsc::sync_channel::<(Timestamp, Vec<u8>)>(TLOG_QUEUE);
        let join = std::thread::spawn(move || {
            let mut failed = false;
            loop {
                // Flush whenever the link goes quiet for a moment, so a crash loses little.
                let item = match rx.recv_timeout(Duration::from_millis(500)) {
                    Ok(item) => Some(item),
                    Err(std_mpsc::RecvTimeoutError::Timeout) => None,
                    Err(std_mpsc::RecvTimeoutError::Disconnected) => break,
                };
                if failed {
                    continue;
                }
                let r = match item {
                    Some((t, frame)) => w.record(t.unix_us(), &frame),
                    None => w.flush(),
                };
                if let Err(e) = r {
                    tracing::error!("tlog write failed, logging stops: {e}");
                    failed = true;
                    if let Some(back) = back.upgrade() {
                        let _ = back.send(Request::TlogFailed(e.to_string()));
                    }
                }
            }
            if !failed {
                if let Err(e) = w.flush() {
                    tracing::error!("tlog flush failed: {e}");
                }
            }
        });
        Self {
            tx,
            dropped: 0,
            join,
        }
    }

    fn record(&mut self, t: Timestamp, frame: &[u8]) {
        if self.tx.try_send((t, frame.to_vec())).is_err() {
            self.dropped += 1;
        }
    }

    fn dropped(&self) -> u64 {
        self.dropped
    }

    fn finish(self) {
        drop(self.tx);
        let _ = self.join.join();
    }
}

/// Saves parameter values on a thread of its own; a failure comes back to the core as a
/// request, so the ground station hears of it.
struct ParamSaver {
    tx: std_mpsc::Sender<Params>,
    join: std::thread::JoinHandle<()>,
}

impl ParamSaver {
    fn spawn(back: mpsc::WeakUnboundedSender<Request>) -> Self {
        let (tx, rx) = std_mpsc::channel::<Params>();
        let join = std::thread::spawn(move || {
            while let Ok(mut p) = rx.recv() {
                // Only the newest values matter.
                while let Ok(newer) = rx.try_recv() {
                    p = newer;
                }
                if let Err(e) = p.save() {
                    if let Some(back) = back.upgrade() {
                        let _ = back.send(Request::ParamsNotSaved(e.to_string()));
                    }
                }
            }
        });
        Self { tx, join }
    }

    fn save(&self, p: Params) {
        let _ = self.tx.send(p);
    }

    fn finish(self) {
        drop(self.tx);
        let _ = self.join.join();
    }
}
