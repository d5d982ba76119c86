//! A mock autopilot that behaves like ArduCopter (or PX4, by a switch) towards a companion and
//! a ground station: quadrotor HEARTBEAT, custom modes, arming checks, takeoff, no telemetry
//! until requested (SET_MESSAGE_INTERVAL and REQUEST_DATA_STREAM), COMMAND_ACK for every
//! command, position targets flown by [`Multicopter`], battery drain, and ArduPilot-style
//! routing between the companion's link and the ground stations' (any number of them).
//! Faults can be injected while it runs.
//!
//! Towards a ground station it looks like a healthy, complete vehicle: SYS_STATUS reports a
//! copter's sensors present, enabled and healthy (and no fence), its parameters are served
//! over the PARAM protocol (`params.rs`), and MAVLink FTP is answered at once (`ftp.rs`), so a
//! parameter download falls back from FTP to PARAM_REQUEST_LIST without a timeout. A `tcpin:`
//! companion port serves every client that connects, as a MAVLink router would.
//!
//! Usable in-process ([`spawn`]) or as `avoharvest-sitl autopilot`.

mod ftp;
mod params;

use avoharvest::io::address::LinkAddress;
use avoharvest::link::codec::{command_int_as_long, decode, encode};
use avoharvest::link::flavour::{Flavour, AUTOPILOT_COMPONENT};
use avoharvest::link::transport;
use mavlink::dialects::ardupilotmega::{self as apm, MavCmd, MavMessage, MavResult};
use mavlink::{MavHeader, Message, MessageData};
use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{mpsc, watch};
use tokio::time::Instant;

use crate::multicopter::{Limits, Multicopter};
use params::ParamTable;

const PHYSICS_DT: f64 = 0.01;
/// PX4 leaves OFFBOARD when setpoints stop for this long (COM_OF_LOSS_T default).
const PX4_OFFBOARD_LOSS_S: f64 = 1.0;
/// The subsystems SYS_STATUS reports present (and enabled): ArduCopter's on a quadrotor
/// with compass, GPS, RC receiver, battery monitor and logging, without the optional ones
/// (fence, rangefinder, optical flow, terrain, airspeed).
const SENSORS: apm::MavSysStatusSensor = {
    use apm::MavSysStatusSensor as S;
    S::MAV_SYS_STATUS_SENSOR_3D_GYRO
        .union(S::MAV_SYS_STATUS_SENSOR_3D_ACCEL)
        .union(S::MAV_SYS_STATUS_SENSOR_3D_MAG)
        .union(S::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE)
        .union(S::MAV_SYS_STATUS_SENSOR_GPS)
        .union(S::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL)
        .union(S::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION)
        .union(S::MAV_SYS_STATUS_SENSOR_YAW_POSITION)
        .union(S::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL)
        .union(S::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL)
        .union(S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
        .union(S::MAV_SYS_STATUS_SENSOR_RC_RECEIVER)
        .union(S::MAV_SYS_STATUS_AHRS)
        .union(S::MAV_SYS_STATUS_LOGGING)
        .union(S::MAV_SYS_STATUS_SENSOR_BATTERY)
        .union(S::MAV_SYS_STATUS_PREARM_CHECK)
};
/// Absent subsystems whose health bit is set all the same: health means "not failed", and
/// ArduPilot sets the geofence's whenever no fence has failed, present or not. Ground
/// stations read a clear bit as a failure whatever the presence: MAVProxy's fence module
/// says "fence breach" when the geofence bit clears, its warning module flags TERR and AS.
const HEALTHY_ABSENT: apm::MavSysStatusSensor = {
    use apm::MavSysStatusSensor as S;
    S::MAV_SYS_STATUS_GEOFENCE
        .union(S::MAV_SYS_STATUS_TERRAIN)
        .union(S::MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE)
};
/// Home position (a Californian avocado orchard; the paper is from UC Riverside).
const HOME_LAT_DEG: f64 = 33.9737;
const HOME_LON_DEG: f64 = -117.3281;

/// How the mock is set up.
#[derive(Debug, Clone)]
pub struct AutopilotConfig {
    /// ArduPilot or PX4 behaviour.
    pub flavour: Flavour,
    /// Its system id.
    pub system_id: u8,
    /// Where the companion connects (the autopilot listens).
    pub companion: LinkAddress,
    /// Where ground stations listen (QGroundControl and MAVProxy use UDP 14550), as many as
    /// given: each hears everything the autopilot sends and forwards (as a second output of
    /// MAVProxy or mavlink-router), and what any of them sends reaches the companion.
    pub gcs: Vec<LinkAddress>,
    /// Seed of the wind and of the packet-loss draws.
    pub seed: u64,
    /// Wind gust strength (m/s^2).
    pub gust_sigma: f64,
    /// Battery drain while armed (% per minute).
    pub battery_drain_per_min: f64,
    /// Answer SET_MESSAGE_INTERVAL (false: UNSUPPORTED, like old firmware).
    pub message_interval_supported: bool,
}

impl AutopilotConfig {
    /// ArduCopter-like defaults on the given companion address, no GCS link.
    pub fn new(flavour: Flavour, companion: LinkAddress) -> Self {
        Self {
            flavour,
            system_id: 1,
            companion,
            gcs: Vec::new(),
            seed: 1,
            gust_sigma: 0.1,
            battery_drain_per_min: 1.0,
            message_interval_supported: true,
        }
    }
}

/// Faults on the companion link.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Faults {
    /// Probability that a frame is lost, each way.
    pub loss: f64,
    /// Extra one-way delay (ms).
    pub latency_ms: u64,
    /// Nothing gets through either way.
    pub cut: bool,
    /// The first take-off's COMMAND_ACK is lost, and its repeat is run afresh: refused, the
    /// vehicle already flying. ArduCopter keeps no memory of commands and answers a repeat
    /// so; the mock otherwise answers a repeat as it answered the first.
    pub lose_takeoff_ack: bool,
}

/// What the mock reports about itself.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MockState {
    /// Current custom mode.
    pub custom_mode: u32,
    /// Armed.
    pub armed: bool,
    /// True position, local NED (m).
    pub pos: Vector3<f64>,
    /// True velocity (m/s).
    pub vel: Vector3<f64>,
    /// True roll, pitch, yaw (rad; body FRD -> NED, Z-Y-X).
    pub rpy_rad: [f64; 3],
    /// Battery (%).
    pub battery: f64,
    /// Position targets accepted so far.
    pub setpoints: u64,
    /// Mock time of the last accepted position target (s).
    pub last_setpoint_s: Option<f64>,
    /// Mock time (s).
    pub time_s: f64,
    /// Current message intervals (message id -> Hz).
    pub stream_hz: Vec<(u32, f64)>,
    /// SET_MESSAGE_INTERVAL / REQUEST_DATA_STREAM requests seen.
    pub stream_requests: u32,
    /// Mock time of each HEARTBEAT it sent with a new mode (s), newest last.
    pub mode_heartbeats_s: Vec<(u32, f64)>,
}

enum Control {
    PilotMode(u32),
    Battery(f64),
    GpsGlitch(Vector3<f64>, f64),
    ResetStreams,
    DropCompanion,
    Reboot(f64),
    Shutdown,
}

/// Controls a running mock.
#[derive(Clone)]
pub struct AutopilotHandle {
    faults: Arc<Mutex<Faults>>,
    ctl: mpsc::UnboundedSender<Control>,
    state: watch::Receiver<MockState>,
    flavour: Flavour,
}

impl AutopilotHandle {
    /// Replaces the companion-link faults.
    pub fn set_faults(&self, f: Faults) {
        if let Ok(mut g) = self.faults.lock() {
            *g = f;
        }
    }

    /// The pilot flips the mode switch.
    pub fn pilot_mode(&self, custom_mode: u32) {
        let _ = self.ctl.send(Control::PilotMode(custom_mode));
    }

    /// Sets the battery level (%).
    pub fn set_battery(&self, percent: f64) {
        let _ = self.ctl.send(Control::Battery(percent));
    }

    /// The position estimate jumps by `offset` for `seconds`.
    pub fn gps_glitch(&self, offset: Vector3<f64>, seconds: f64) {
        let _ = self.ctl.send(Control::GpsGlitch(offset, seconds));
    }

    /// A ground station sets every stream rate to zero.
    pub fn reset_streams(&self) {
        let _ = self.ctl.send(Control::ResetStreams);
    }

    /// The companion's connection closes under it (a network or a router dropping a TCP
    /// link); the autopilot takes a new connection at once.
    pub fn drop_companion(&self) {
        let _ = self.ctl.send(Control::DropCompanion);
    }

    /// The autopilot reboots: for `seconds` it hears and says nothing on any link and its
    /// companion port is closed; then it is back as after a boot: the port open again, no
    /// telemetry until requested, `time_boot_ms` and sequence numbers from 0, the mode the
    /// pilot's switch gives (the flavour's hold mode), no position target. Parameters keep
    /// their values (they are in its storage). The mock goes on flying the vehicle meanwhile,
    /// holding where it was, and keeps it armed: a real autopilot rebooting in the air would
    /// not, and the vehicle would fall; what this tests is the companion's side.
    pub fn reboot(&self, seconds: f64) {
        let _ = self.ctl.send(Control::Reboot(seconds));
    }

    /// Stops the mock: its sockets close, as when an autopilot powers off.
    pub fn shutdown(&self) {
        let _ = self.ctl.send(Control::Shutdown);
    }

    /// The latest state.
    pub fn state(&self) -> MockState {
        self.state.borrow().clone()
    }

    /// The flight stack it imitates.
    pub fn flavour(&self) -> Flavour {
        self.flavour
    }
}

/// Starts the mock on the current tokio runtime.
pub async fn spawn(cfg: AutopilotConfig) -> Result<AutopilotHandle, transport::TransportError> {
    let comp = transport::open(&cfg.companion).await?;
    let mut gcs = Vec::with_capacity(cfg.gcs.len());
    for a in &cfg.gcs {
        gcs.push(transport::open(a).await?);
    }
    let faults = Arc::new(Mutex::new(Faults::default()));
    let (ctl_tx, ctl_rx) = mpsc::unbounded_channel();
    let (state_tx, state_rx) = watch::channel(MockState::default());
    let flavour = cfg.flavour;
    let mock = Mock::new(cfg, faults.clone(), state_tx);
    tokio::spawn(mock.run(comp, gcs, ctl_rx));
    Ok(AutopilotHandle {
        faults,
        ctl: ctl_tx,
        state: state_rx,
        flavour,
    })
}

/// The next frame from the companion; never, while its port is closed.
async fn companion_frame(comp: &mut Option<transport::Transport>) -> Option<Vec<u8>> {
    match comp {
        Some(c) => c.rx.recv().await,
        None => std::future::pending().await,
    }
}

/// What the companion-link faults do to one frame.
enum Gate {
    /// Lost (cut link or packet loss).
    Drop,
    /// Through at once.
    Now,
    /// Through at this mock time (latency).
    Later(f64),
}

#[derive(Clone, Copy, PartialEq)]
enum Port {
    Companion,
    Gcs,
}

struct Mock {
    cfg: AutopilotConfig,
    faults: Arc<Mutex<Faults>>,
    state_tx: watch::Sender<MockState>,
    start: Instant,
    rng: StdRng,
    seq: u8,
    vehicle: Multicopter,
    mode: u32,
    armed: bool,
    airborne: bool,
    target: Option<(Vector3<f64>, f64)>,
    battery: f64,
    glitch: Option<(Vector3<f64>, f64)>,
    streams: HashMap<u32, (f64, f64)>,
    stream_requests: u32,
    setpoints: u64,
    last_setpoint: Option<f64>,
    mode_heartbeats: Vec<(u32, f64)>,
    last_heartbeat_mode: Option<u32>,
    delayed: VecDeque<(f64, Vec<u8>, bool)>,
    to_companion: Option<mpsc::Sender<Vec<u8>>>,
    to_gcs: Vec<mpsc::Sender<Vec<u8>>>,
    last_command: Option<(u32, MavResult, f64)>,
    /// A take-off's ACK was lost to [`Faults::lose_takeoff_ack`] (it strikes once).
    takeoff_ack_lost: bool,
    params: ParamTable,
    /// Rebooting until this mock time (s).
    booting_until: Option<f64>,
    /// Mock time of the last boot (s): `time_boot_ms` counts from it.
    booted_at: f64,
}

impl Mock {
    fn new(
        cfg: AutopilotConfig,
        faults: Arc<Mutex<Faults>>,
        state_tx: watch::Sender<MockState>,
    ) -> Self {
        let f = cfg.flavour;
        let seed = cfg.seed;
        let gust = cfg.gust_sigma;
        let params = ParamTable::new(f, cfg.system_id);
        Self {
            cfg,
            faults,
            state_tx,
            start: Instant::now(),
            rng: StdRng::seed_from_u64(seed ^ 0x5eed),
            seq: 0,
            vehicle: Multicopter::new(Limits::default(), gust, seed),
            mode: match f {
                Flavour::ArduPilot => apm::CopterMode::COPTER_MODE_STABILIZE as u32,
                Flavour::Px4 => 3 << 16, // POSCTL
            },
            armed: false,
            airborne: false,
            target: None,
            battery: 100.0,
            glitch: None,
            streams: HashMap::new(),
            stream_requests: 0,
            setpoints: 0,
            last_setpoint: None,
            mode_heartbeats: Vec::new(),
            last_heartbeat_mode: None,
            delayed: VecDeque::new(),
            to_companion: None,
            to_gcs: Vec::new(),
            last_command: None,
            takeoff_ack_lost: false,
            params,
            booting_until: None,
            booted_at: 0.0,
        }
    }

    fn now(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// Applies the companion-link faults to one frame, either way.
    fn fault_gate(&mut self) -> Gate {
        let f = *self.faults.lock().unwrap_or_else(|e| e.into_inner());
        if f.cut || self.rng.random_bool(f.loss.clamp(0.0, 1.0)) {
            Gate::Drop
        } else if f.latency_ms > 0 {
            Gate::Later(self.now() + f.latency_ms as f64 * 1e-3)
        } else {
            Gate::Now
        }
    }

    fn flavour(&self) -> Flavour {
        self.cfg.flavour
    }

    async fn run(
        mut self,
        comp: transport::Transport,
        gcs: Vec<transport::Transport>,
        mut ctl: mpsc::UnboundedReceiver<Control>,
    ) {
        self.to_companion = Some(comp.tx.clone());
        // None while the companion's port is closed (a dropped connection being reopened, a
        // reboot).
        let mut comp = Some(comp);
        // One stream of what the ground stations send, whichever sent it.
        let (from_gcs, mut gcs_rx) = mpsc::channel(512);
        for mut t in gcs {
            self.to_gcs.push(t.tx);
            let into = from_gcs.clone();
            tokio::spawn(async move {
                while let Some(f) = t.rx.recv().await {
                    if into.send(f).await.is_err() {
                        return;
                    }
                }
            });
        }
        drop(from_gcs);
        let mut physics = tokio::time::interval(Duration::from_secs_f64(PHYSICS_DT));
        let mut heartbeat = tokio::time::interval(Duration::from_secs(1));
        loop {
            tokio::select! {
                f = companion_frame(&mut comp) => match f {
                    Some(f) => match self.fault_gate() {
                        Gate::Drop => {}
                        Gate::Now => self.on_frame(&f, Port::Companion),
                        Gate::Later(due) => self.delayed.push_back((due, f, true)),
                    },
                    None => return,
                },
                Some(f) = gcs_rx.recv() => if self.booting_until.is_none() {
                    self.on_frame(&f, Port::Gcs);
                },
                c = ctl.recv() => match c {
                    Some(Control::Shutdown) | None => return,
                    Some(Control::DropCompanion) => {
                        tracing::info!("mock: the companion's connection drops");
                        self.close_companion(&mut comp);
                        comp = self.open_companion().await;
                    }
                    Some(Control::Reboot(secs)) => {
                        tracing::info!("mock: rebooting ({secs:.1} s)");
                        self.close_companion(&mut comp);
                        self.booting_until = Some(self.now() + secs);
                    }
                    Some(c) => self.on_control(c),
                },
                _ = heartbeat.tick() => self.send_heartbeat(),
                _ = physics.tick() => {
                    if self.booting_until.is_some_and(|t| self.now() >= t) {
                        self.booted();
                        comp = self.open_companion().await;
                    }
                    self.step();
                }
            }
        }
    }

    /// Closes the companion's port: every connection on it ends when its transport goes, and
    /// what was in flight on it (held back by latency) is lost with it.
    fn close_companion(&mut self, comp: &mut Option<transport::Transport>) {
        self.to_companion = None;
        self.delayed.clear();
        *comp = None;
    }

    /// Opens the companion's port again. The old listener closes as its task ends, a moment
    /// after [`Self::close_companion`]: binding is retried for up to 2 s.
    async fn open_companion(&mut self) -> Option<transport::Transport> {
        let mut last = None;
        for _ in 0..40 {
            match transport::open(&self.cfg.companion).await {
                Ok(t) => {
                    self.to_companion = Some(t.tx.clone());
                    return Some(t);
                }
                Err(e) => last = Some(e),
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        if let Some(e) = last {
            tracing::warn!("mock: the companion's port stays closed: {e}");
        }
        None
    }

    /// Back from a reboot: what a boot resets.
    fn booted(&mut self) {
        self.booting_until = None;
        self.booted_at = self.now();
        self.seq = 0;
        self.streams.clear();
        self.last_command = None;
        self.last_heartbeat_mode = None;
        let hold = self.flavour().hold_mode();
        self.mode = hold;
        self.target = Some((self.vehicle.pos, self.vehicle.yaw));
        tracing::info!("mock: booted in {}", self.flavour().mode_name(hold));
    }

    fn on_control(&mut self, c: Control) {
        match c {
            Control::PilotMode(m) => {
                self.set_mode(m);
                self.status_text(apm::MavSeverity::MAV_SEVERITY_INFO, "Mode changed by pilot");
            }
            Control::Battery(p) => self.battery = p.clamp(0.0, 100.0),
            Control::GpsGlitch(offset, secs) => self.glitch = Some((offset, self.now() + secs)),
            Control::ResetStreams => self.streams.clear(),
            Control::DropCompanion | Control::Reboot(_) | Control::Shutdown => {}
        }
    }

    /// Sends one of the autopilot's own messages to both links (nothing while it reboots).
    fn send(&mut self, msg: &MavMessage) {
        if self.booting_until.is_some() {
            return;
        }
        let h = MavHeader {
            system_id: u32::from(self.cfg.system_id),
            component_id: AUTOPILOT_COMPONENT,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        let frame = encode(h, msg);
        self.out(Port::Companion, frame.clone());
        self.out(Port::Gcs, frame);
    }

    fn out(&mut self, port: Port, frame: Vec<u8>) {
        match port {
            Port::Gcs => {
                for t in &self.to_gcs {
                    let _ = t.try_send(frame.clone());
                }
            }
            Port::Companion => match self.fault_gate() {
                Gate::Drop => {}
                Gate::Later(due) => self.delayed.push_back((due, frame, false)),
                Gate::Now => {
                    if let Some(t) = &self.to_companion {
                        let _ = t.try_send(frame);
                    }
                }
            },
        }
    }

    fn on_frame(&mut self, frame: &[u8], from: Port) {
        let Ok((h, msg)) = decode(frame) else { return };
        // ArduPilot routing: what is not for the autopilot alone goes to the other link.
        let (tsys, tcomp) = (
            msg.target_system_id().unwrap_or(0),
            msg.target_component_id().unwrap_or(0),
        );
        let for_me_only = tsys == self.cfg.system_id && tcomp == AUTOPILOT_COMPONENT;
        if !for_me_only {
            let other = if from == Port::Companion {
                Port::Gcs
            } else {
                Port::Companion
            };
            self.out(other, frame.to_vec());
        }
        let for_me = (tsys == 0 || tsys == self.cfg.system_id)
            && (tcomp == 0 || tcomp == AUTOPILOT_COMPONENT);
        let targeted = msg.target_system_id().is_some();
        if targeted && !for_me {
            return;
        }
        match msg {
            MavMessage::COMMAND_LONG(c) => self.on_command(&h, &c),
            MavMessage::COMMAND_INT(c) => self.on_command(&h, &command_int_as_long(&c)),
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(t) => self.on_target(&t),
            #[allow(deprecated)]
            MavMessage::REQUEST_DATA_STREAM(r) => self.on_data_stream(&r),
            MavMessage::PARAM_REQUEST_LIST(_) => {
                for i in 0..self.params.len() {
                    self.send_param(i);
                }
            }
            MavMessage::PARAM_REQUEST_READ(r) => {
                if let Some(i) = self.params.lookup(&r) {
                    self.send_param(i);
                }
            }
            MavMessage::PARAM_SET(p) => {
                if let Some(i) = self.params.set(&p) {
                    self.send_param(i);
                }
            }
            MavMessage::FILE_TRANSFER_PROTOCOL(f) => {
                if let Some(payload) = ftp::reply(&f.payload) {
                    self.send(&MavMessage::FILE_TRANSFER_PROTOCOL(
                        apm::FILE_TRANSFER_PROTOCOL_DATA {
                            target_network: 0,
                            target_system: h.system_id as u8,
                            target_component: h.component_id,
                            payload,
                        },
                    ));
                }
            }
            MavMessage::TIMESYNC(t) if t.tc1 == 0 => {
                let now_ns = (self.now() * 1e9) as i64;
                self.send(&MavMessage::TIMESYNC(apm::TIMESYNC_DATA {
                    tc1: now_ns,
                    ts1: t.ts1,
                    target_system: h.system_id as u8,
                    target_component: h.component_id,
                }));
            }
            _ => {}
        }
    }

    /// Sends parameter `i` to both links, as ArduPilot sends every PARAM_VALUE.
    fn send_param(&mut self, i: usize) {
        if let Some(v) = self.params.value(i) {
            self.send(&MavMessage::PARAM_VALUE(v));
        }
    }

    fn ack(&mut self, h: &MavHeader, command: MavCmd, result: MavResult) {
        self.send(&MavMessage::COMMAND_ACK(apm::COMMAND_ACK_DATA {
            command,
            result,
            progress: 0,
            result_param2: 0,
            target_system: h.system_id as u8,
            target_component: h.component_id,
        }));
    }

    fn on_command(&mut self, h: &MavHeader, c: &apm::COMMAND_LONG_DATA) {
        // A retransmission (confirmation > 0) of the command just executed gets the same
        // answer again instead of running twice (its ACK was lost, not the command).
        let now = self.now();
        if c.confirmation > 0 {
            if let Some((cmd, result, t)) = self.last_command {
                // The companion resends for 3 s (six sends, 0.5 s apart).
                if cmd == c.command as u32 && now - t < 3.5 {
                    self.ack(h, c.command, result);
                    return;
                }
            }
        }
        let r = match c.command {
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                if self.cfg.message_interval_supported {
                    self.stream_requests += 1;
                    let id = c.param1 as u32;
                    if c.param2 > 0.0 {
                        self.streams
                            .insert(id, (1e6 / f64::from(c.param2), self.now()));
                    } else {
                        self.streams.remove(&id);
                    }
                    MavResult::MAV_RESULT_ACCEPTED
                } else {
                    MavResult::MAV_RESULT_UNSUPPORTED
                }
            }
            MavCmd::MAV_CMD_DO_SET_MODE => {
                let mode = self.flavour().mode_from_params(c.param2, c.param3);
                self.request_mode(mode)
            }
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => self.arm(c.param1 > 0.5),
            MavCmd::MAV_CMD_NAV_TAKEOFF => self.takeoff(f64::from(c.param7)),
            MavCmd::MAV_CMD_NAV_LAND => {
                let m = self.flavour().land_mode();
                self.request_mode(m)
            }
            MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => {
                let m = self.flavour().rtl_mode();
                self.request_mode(m)
            }
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        };
        let lose = c.command == MavCmd::MAV_CMD_NAV_TAKEOFF
            && !self.takeoff_ack_lost
            && self
                .faults
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .lose_takeoff_ack;
        if lose {
            // Forgotten as well as unanswered, so the repeat runs afresh.
            self.takeoff_ack_lost = true;
            return;
        }
        self.last_command = Some((c.command as u32, r, now));
        self.ack(h, c.command, r);
    }

    /// A mode change asked for over MAVLink (the pilot's switch bypasses these checks).
    fn request_mode(&mut self, mode: u32) -> MavResult {
        let f = self.flavour();
        if f == Flavour::Px4 && f.is_offboard(mode) {
            // PX4 only enters OFFBOARD while setpoints are arriving.
            let fresh = self.last_setpoint.is_some_and(|t| self.now() - t < 0.5);
            if !fresh {
                self.status_text(
                    apm::MavSeverity::MAV_SEVERITY_CRITICAL,
                    "Switching to Offboard is currently not available",
                );
                return MavResult::MAV_RESULT_DENIED;
            }
        }
        self.set_mode(mode);
        MavResult::MAV_RESULT_ACCEPTED
    }

    fn set_mode(&mut self, mode: u32) {
        if mode == self.mode {
            return;
        }
        self.mode = mode;
        // Every mode starts by holding where the vehicle is.
        self.target = Some((self.vehicle.pos, self.vehicle.yaw));
        tracing::info!("mock: mode {}", self.flavour().mode_name(mode));
    }

    fn arm(&mut self, arm: bool) -> MavResult {
        if !arm {
            if self.airborne {
                return MavResult::MAV_RESULT_DENIED;
            }
            self.armed = false;
            return MavResult::MAV_RESULT_ACCEPTED;
        }
        if let Some(w) = self.prearm_failure() {
            self.status_text(apm::MavSeverity::MAV_SEVERITY_CRITICAL, w);
            return MavResult::MAV_RESULT_FAILED;
        }
        self.armed = true;
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// Why arming would be refused now, in ArduPilot's words; `None` while the pre-arm
    /// checks pass.
    fn prearm_failure(&self) -> Option<&'static str> {
        if self.battery < 20.0 {
            Some("PreArm: Battery below minimum")
        } else if self.glitch.is_some() {
            Some("PreArm: GPS glitch")
        } else {
            None
        }
    }

    fn takeoff(&mut self, alt: f64) -> MavResult {
        let f = self.flavour();
        let guided = f.is_offboard(self.mode) || f == Flavour::Px4;
        let can = self.armed && !self.airborne && guided && alt > 0.5 && alt < 100.0;
        if !can {
            return MavResult::MAV_RESULT_FAILED;
        }
        self.airborne = true;
        let p = self.vehicle.pos;
        self.target = Some((Vector3::new(p.x, p.y, -alt), self.vehicle.yaw));
        if f == Flavour::Px4 {
            self.mode = f.hold_mode();
        }
        MavResult::MAV_RESULT_ACCEPTED
    }

    fn on_target(&mut self, t: &apm::SET_POSITION_TARGET_LOCAL_NED_DATA) {
        use apm::PositionTargetTypemask as M;
        if t.coordinate_frame != apm::MavFrame::MAV_FRAME_LOCAL_NED
            || t.type_mask.intersects(
                M::POSITION_TARGET_TYPEMASK_X_IGNORE
                    | M::POSITION_TARGET_TYPEMASK_Y_IGNORE
                    | M::POSITION_TARGET_TYPEMASK_Z_IGNORE,
            )
        {
            return;
        }
        self.setpoints += 1;
        self.last_setpoint = Some(self.now());
        if self.flavour().is_offboard(self.mode) && self.airborne {
            let yaw = if t.type_mask.contains(M::POSITION_TARGET_TYPEMASK_YAW_IGNORE) {
                self.vehicle.yaw
            } else {
                f64::from(t.yaw)
            };
            self.target = Some((
                Vector3::new(f64::from(t.x), f64::from(t.y), f64::from(t.z)),
                yaw,
            ));
        }
    }

    #[allow(deprecated)]
    fn on_data_stream(&mut self, r: &apm::REQUEST_DATA_STREAM_DATA) {
        use apm::MavDataStream as S;
        self.stream_requests += 1;
        let ids: &[u32] = match r.req_stream_id {
            S::MAV_DATA_STREAM_EXTRA1 => &[apm::ATTITUDE_DATA::ID],
            S::MAV_DATA_STREAM_POSITION => &[
                apm::LOCAL_POSITION_NED_DATA::ID,
                apm::GLOBAL_POSITION_INT_DATA::ID,
            ],
            S::MAV_DATA_STREAM_EXTENDED_STATUS => {
                &[apm::SYS_STATUS_DATA::ID, apm::EXTENDED_SYS_STATE_DATA::ID]
            }
            _ => &[],
        };
        let now = self.now();
        for id in ids {
            if r.start_stop == 0 || r.req_message_rate == 0 {
                self.streams.remove(id);
            } else {
                self.streams
                    .insert(*id, (f64::from(r.req_message_rate), now));
            }
        }
    }

    fn status_text(&mut self, severity: apm::MavSeverity, text: &str) {
        let mut buf = [0u8; 50];
        let b = text.as_bytes();
        let n = b.len().min(50);
        buf[..n].copy_from_slice(&b[..n]);
        self.send(&MavMessage::STATUSTEXT(apm::STATUSTEXT_DATA {
            severity,
            text: buf.into(),
            id: 0,
            chunk_seq: 0,
        }));
    }

    fn send_heartbeat(&mut self) {
        let mut base = apm::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        if self.armed {
            base |= apm::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        let autopilot = match self.flavour() {
            Flavour::ArduPilot => apm::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            Flavour::Px4 => apm::MavAutopilot::MAV_AUTOPILOT_PX4,
        };
        self.send(&MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
            custom_mode: self.mode,
            mavtype: apm::MavType::MAV_TYPE_QUADROTOR,
            autopilot,
            base_mode: base,
            system_status: if self.airborne {
                apm::MavState::MAV_STATE_ACTIVE
            } else {
                apm::MavState::MAV_STATE_STANDBY
            },
            mavlink_version: 3,
        }));
        if self.last_heartbeat_mode != Some(self.mode) {
            self.last_heartbeat_mode = Some(self.mode);
            let t = self.now();
            self.mode_heartbeats.push((self.mode, t));
        }
    }

    fn step(&mut self) {
        let now = self.now();
        // Delayed frames whose time has come.
        while self.delayed.front().is_some_and(|d| d.0 <= now) {
            if let Some((_, f, inbound)) = self.delayed.pop_front() {
                if inbound {
                    self.on_frame(&f, Port::Companion);
                } else if let Some(t) = &self.to_companion {
                    let _ = t.try_send(f);
                }
            }
        }
        self.fly(now);
        if self.glitch.is_some_and(|g| now > g.1) {
            self.glitch = None;
        }
        if self.armed {
            self.battery =
                (self.battery - self.cfg.battery_drain_per_min / 60.0 * PHYSICS_DT).max(0.0);
        }
        self.streams_due(now);
        let s = MockState {
            custom_mode: self.mode,
            armed: self.armed,
            pos: self.vehicle.pos,
            vel: self.vehicle.vel,
            rpy_rad: [self.vehicle.roll, self.vehicle.pitch, self.vehicle.yaw],
            battery: self.battery,
            setpoints: self.setpoints,
            last_setpoint_s: self.last_setpoint,
            time_s: now,
            stream_hz: self.streams.iter().map(|(k, v)| (*k, v.0)).collect(),
            stream_requests: self.stream_requests,
            mode_heartbeats_s: self.mode_heartbeats.clone(),
        };
        self.state_tx.send_replace(s);
    }

    fn fly(&mut self, now: f64) {
        let f = self.flavour();
        // PX4's offboard-loss failsafe.
        if f == Flavour::Px4
            && f.is_offboard(self.mode)
            && self
                .last_setpoint
                .is_none_or(|t| now - t > PX4_OFFBOARD_LOSS_S)
        {
            self.set_mode(f.hold_mode());
            self.status_text(
                apm::MavSeverity::MAV_SEVERITY_CRITICAL,
                "Failsafe: offboard lost, holding",
            );
        }
        let target = if self.mode == f.land_mode() {
            let p = self.vehicle.pos;
            Some((Vector3::new(p.x, p.y, p.z + 0.5), self.vehicle.yaw))
        } else if self.mode == f.rtl_mode() {
            let p = self.vehicle.pos;
            if p.xy().norm() > 0.3 {
                Some((Vector3::new(0.0, 0.0, p.z.min(-5.0)), self.vehicle.yaw))
            } else {
                Some((Vector3::new(0.0, 0.0, p.z + 0.5), self.vehicle.yaw))
            }
        } else {
            self.target
        };
        self.vehicle.step(PHYSICS_DT, target, self.airborne);
        let descending = self.mode == f.land_mode() || self.mode == f.rtl_mode();
        if self.airborne && descending && self.vehicle.pos.z > -0.05 {
            self.airborne = false;
            self.armed = false;
            self.vehicle.pos.z = 0.0;
        }
    }

    fn streams_due(&mut self, now: f64) {
        let due: Vec<u32> = self
            .streams
            .iter_mut()
            .filter_map(|(id, (hz, next))| {
                if now >= *next {
                    *next = (*next + 1.0 / *hz).max(now - 0.5 / *hz);
                    Some(*id)
                } else {
                    None
                }
            })
            .collect();
        for id in due {
            if let Some(m) = self.telemetry(id, now) {
                self.send(&m);
            }
        }
    }

    fn telemetry(&self, id: u32, now: f64) -> Option<MavMessage> {
        let v = &self.vehicle;
        let boot_ms = ((now - self.booted_at) * 1e3) as u32;
        let est = v.pos + self.glitch.map_or(Vector3::zeros(), |g| g.0);
        Some(match id {
            apm::ATTITUDE_DATA::ID => MavMessage::ATTITUDE(apm::ATTITUDE_DATA {
                time_boot_ms: boot_ms,
                roll: v.roll as f32,
                pitch: v.pitch as f32,
                yaw: v.yaw as f32,
                rollspeed: v.rates.0 as f32,
                pitchspeed: v.rates.1 as f32,
                yawspeed: v.yaw_rate as f32,
            }),
            apm::LOCAL_POSITION_NED_DATA::ID => {
                MavMessage::LOCAL_POSITION_NED(apm::LOCAL_POSITION_NED_DATA {
                    time_boot_ms: boot_ms,
                    x: est.x as f32,
                    y: est.y as f32,
                    z: est.z as f32,
                    vx: v.vel.x as f32,
                    vy: v.vel.y as f32,
                    vz: v.vel.z as f32,
                })
            }
            apm::GLOBAL_POSITION_INT_DATA::ID => {
                let lat = HOME_LAT_DEG + est.x / 111_320.0;
                let lon = HOME_LON_DEG + est.y / (111_320.0 * HOME_LAT_DEG.to_radians().cos());
                MavMessage::GLOBAL_POSITION_INT(apm::GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: boot_ms,
                    lat: (lat * 1e7) as i32,
                    lon: (lon * 1e7) as i32,
                    alt: ((300.0 - est.z) * 1e3) as i32,
                    relative_alt: (-est.z * 1e3) as i32,
                    vx: (v.vel.x * 100.0) as i16,
                    vy: (v.vel.y * 100.0) as i16,
                    vz: (v.vel.z * 100.0) as i16,
                    hdg: ((v.yaw.to_degrees().rem_euclid(360.0)) * 100.0) as u16,
                })
            }
            apm::SYS_STATUS_DATA::ID => {
                let mut health = SENSORS | HEALTHY_ABSENT;
                // As ArduPilot: the pre-arm check is healthy while armed or while it passes.
                if !self.armed && self.prearm_failure().is_some() {
                    health.remove(apm::MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK);
                }
                // Every bitmap named: the generated default of a bitmap field is its first
                // flag, not empty.
                let none = apm::MavSysStatusSensorExtended::empty();
                MavMessage::SYS_STATUS(apm::SYS_STATUS_DATA {
                    onboard_control_sensors_present: SENSORS,
                    onboard_control_sensors_enabled: SENSORS,
                    onboard_control_sensors_health: health,
                    voltage_battery: (22_200.0 + 3_000.0 * self.battery / 100.0) as u16,
                    current_battery: if self.airborne { 4_500 } else { 200 },
                    battery_remaining: self.battery.round() as i8,
                    onboard_control_sensors_present_extended: none,
                    onboard_control_sensors_enabled_extended: none,
                    onboard_control_sensors_health_extended: none,
                    ..Default::default()
                })
            }
            apm::EXTENDED_SYS_STATE_DATA::ID => {
                MavMessage::EXTENDED_SYS_STATE(apm::EXTENDED_SYS_STATE_DATA {
                    vtol_state: apm::MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                    landed_state: if self.airborne {
                        apm::MavLandedState::MAV_LANDED_STATE_IN_AIR
                    } else {
                        apm::MavLandedState::MAV_LANDED_STATE_ON_GROUND
                    },
                })
            }
            _ => return None,
        })
    }
}
