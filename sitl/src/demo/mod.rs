//! The closed-loop SITL demo: a whole harvest mission flown by the companion against the
//! simulated world, connected exactly as on the drone.
//!
//! In: a validated configuration, the companion's perception [`Pipeline`], a [`Mission`] and
//! [`DemoConfig`]. Out: the [`DemoSummary`] (the simulator's verdict and the companion's
//! account side by side) and, with a report directory, `summary.json`, the `.tlog` of the
//! companion's link and two figures ([`plot`]): `flight.png` (the true track, trees, fruits
//! and the companion's estimates from above and from the side, whole and per tree) and
//! `timeline.png` (the phases and every seen fruit's attempts over time).
//!
//! The wiring is the deployment's: the mock autopilot serves the companion on TCP and a
//! ground station on UDP; the camera server streams frames rendered from the vehicle's true
//! pose over TCP in the frame protocol; the LX-16A servos are emulated on a pseudo-terminal;
//! the companion is started through its library entry point
//! ([`avoharvest::mission::engine::start`]) with those three addresses. The demo itself is the
//! ground station: it sends `MAV_CMD_USER_1` (param1 = 1, the mission) through the mock
//! autopilot's routing, shows every `STATUSTEXT` and progress ack as they come, and waits for
//! the one final `COMMAND_ACK`.
//!
//! Judging is the simulator's own ([`world`]): a fruit is harvested when the physics brought
//! it to the deposit, whatever the companion believes; safety violations are the physics'.

pub mod plot;
pub mod sim;
pub mod world;

use anyhow::{bail, Context, Result};
use avoharvest::link::codec::{decode, encode};
use avoharvest::link::flavour::Flavour;
use avoharvest::mission::engine::{self, EngineEvent};
use avoharvest::mission::file::{Mission, Station};
use avoharvest::mission::runner::{FruitOutcome, MissionReport, PhaseRecord};
use avoharvest::params::Params;
use avoharvest::perception::pipeline::Pipeline;
use avoharvest::tlog::lines::Reassembler;
use avoharvest::tlog::TlogWriter;
use avoharvest::Validated;
use mavlink::dialects::ardupilotmega::{self as apm, MavCmd, MavMessage, MavResult};
use mavlink::MavHeader;
use nalgebra::Point3;
use serde::Serialize;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::net::UdpSocket;

use crate::arms::Outcome;
use crate::autopilot::Faults as LinkFaults;
use crate::servos::Faults as ServoFaults;
use sim::Sim;
use world::{World, WorldFruit};

/// The ground station's system id (QGroundControl's and MAVProxy's default).
const GCS_SYSTEM_ID: u8 = 255;
/// The companion's component id (MAV_COMP_ID_ONBOARD_COMPUTER).
const COMPANION: u8 = 191;
/// Time beyond the mission's own budget before the demo gives up waiting (s).
const GRACE_S: f64 = 120.0;
/// How often the demo records the vehicle's true track (s).
const TRACK_S: f64 = 0.2;

/// What to run.
#[derive(Debug, Clone)]
pub struct DemoConfig {
    /// Seed of the trees and the wind.
    pub seed: u64,
    /// Avocados per tree.
    pub fruits: usize,
    /// The mission to fly.
    pub mission: Mission,
    /// Where `summary.json` and the companion's `.tlog` go, if anywhere.
    pub report_dir: Option<PathBuf>,
    /// A fault injected into the first harvest ([`Fault::strikes_after_s`]), if any.
    pub fault: Option<Fault>,
    /// Conditions for the whole flight.
    pub conditions: Conditions,
}

/// What can strike in the middle of a harvest.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Fault {
    /// The operator presses abort (`MAV_CMD_USER_2` from the ground station).
    Abort,
    /// The pilot flips the mode switch (LOITER).
    Takeover,
    /// The battery falls below `AVO_LOW_BATT` (to 15 %).
    LowBattery,
    /// Nothing gets through the companion's link to the autopilot for [`LINK_CUT_S`].
    LinkCut,
    /// The companion's TCP connection to the autopilot drops (the network, a router
    /// restarting); the autopilot takes a new one at once.
    TcpDrop,
    /// The autopilot reboots: silent, its port closed, for [`REBOOT_S`]; back as after a boot
    /// (no telemetry until asked, the pilot's mode).
    AutopilotReboot,
    /// The autopilot's position estimate jumps [`GLITCH_M`] sideways for [`GLITCH_S`] (a GPS
    /// glitch): to the companion the vehicle drifted out of its hover tolerance.
    GpsGlitch,
    /// A gripper-arm servo ([`FAULTY_SERVO`]) stops answering; it still obeys commands.
    ServoSilent,
    /// It answers every request with a wrong checksum.
    ServoGarbled,
    /// It stalls: each move covers only [`STALL_TRAVEL`] of the way to its goal.
    ServoStall,
    /// The camera stream stops (the cable is out).
    CameraStop,
    /// The camera's frames come without depth.
    NoDepth,
}

impl Fault {
    /// How long after it strikes the companion can know of it at the latest (s): an abort
    /// at once; a mode change, a battery level or a position with the telemetry; a link cut
    /// after the heartbeat timeout (`link.heartbeat_timeout_s`); a servo fault when a step
    /// fails to verify, at most the longest arm phase and `settle_s` after it strikes; a
    /// camera fault at the next look, after the harvest under way.
    pub fn known_after_s(self, v: &Validated) -> f64 {
        let seq = v.config.harvest.sequence();
        match self {
            Fault::Abort => 0.0,
            Fault::Takeover | Fault::LowBattery | Fault::GpsGlitch => TELEMETRY_DELAY_S,
            Fault::LinkCut | Fault::AutopilotReboot => {
                v.config.link.heartbeat_timeout_s + LINK_TICK_S
            }
            // Nothing to know: the link is back before it times out.
            Fault::TcpDrop => 0.0,
            Fault::ServoSilent | Fault::ServoGarbled | Fault::ServoStall => {
                LONGEST_PHASE_S + seq.settle_s
            }
            Fault::CameraStop | Fault::NoDepth => 0.0,
        }
    }

    /// Seconds into the first harvest at which it strikes: [`FAULT_DELAY_S`], the arms out;
    /// a link cut or a reboot at the harvest's start, so that the companion, which learns of
    /// it after the 3 s timeout, finds the arms out as for the others.
    pub fn strikes_after_s(self) -> f64 {
        match self {
            Fault::LinkCut | Fault::AutopilotReboot => 0.0,
            _ => FAULT_DELAY_S,
        }
    }

    /// The link's rules stop the setpoints for this fault (the others leave the vehicle
    /// held where it is).
    pub fn stops_setpoints(self) -> bool {
        matches!(
            self,
            Fault::Abort
                | Fault::Takeover
                | Fault::LowBattery
                | Fault::LinkCut
                | Fault::AutopilotReboot
        )
    }

    /// After it the arms must stow and then stand still to the end: every fault but a
    /// glitch (it ends the harvest, not the mission: the arms go out again), the camera's
    /// (they show at the next look, with the arms home from the harvest under way) and a TCP
    /// drop (the link is back before it times out: the mission goes on).
    pub fn arms_stay_stowed(self) -> bool {
        !matches!(
            self,
            Fault::GpsGlitch | Fault::CameraStop | Fault::NoDepth | Fault::TcpDrop
        )
    }
}

/// Conditions for the whole flight: the faults that do not strike at one moment.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Conditions {
    /// Share of frames lost each way on the companion's link to the autopilot (0..1).
    pub loss: f64,
    /// Extra one-way delay on that link (ms).
    pub latency_ms: u64,
    /// The companion's tlog is on a full disk (`/dev/full`): every write fails.
    pub full_disk: bool,
    /// The take-off's COMMAND_ACK is lost and the autopilot refuses its repeat
    /// ([`crate::autopilot::Faults::lose_takeoff_ack`]).
    pub takeoff_ack_lost: bool,
}

/// A disk that is always full: every write fails with "no space left on device".
const FULL_DISK: &str = "/dev/full";
/// The summary's `final_ack` when the ground station never heard it.
pub const LOST_ACK: &str = "none (lost on the link)";
/// How long after the companion reported its mission's end the ground station stops waiting
/// for the final COMMAND_ACK (s): longer than a [`LINK_CUT_S`], after which it is replayed.
const LOST_ACK_S: f64 = 10.0;
/// How long a [`Fault::LinkCut`] lasts (s).
pub const LINK_CUT_S: f64 = 5.0;
/// How long a [`Fault::AutopilotReboot`] keeps the autopilot silent (s): a flight controller
/// on an H7 boots in a few seconds.
pub const REBOOT_S: f64 = 5.0;
/// How far a [`Fault::GpsGlitch`] moves the position estimate (m, east), and for how long (s).
pub const GLITCH_M: f64 = 0.3;
/// See [`GLITCH_M`].
pub const GLITCH_S: f64 = 2.0;
/// The servo a servo fault strikes: the gripper arm's second joint (`servos.map`).
pub const FAULTY_SERVO: u8 = 3;
/// Share of each move a stalled servo covers.
pub const STALL_TRAVEL: f64 = 0.3;
/// The link core's tick (s): a timeout is seen at most this late.
const LINK_TICK_S: f64 = 0.02;
/// The longest arm phase of a plan (s): an approach from stowed across the joint ranges at
/// `harvest.planner.joint_speed_deg_s` (180 deg at 180 deg/s), with margin.
const LONGEST_PHASE_S: f64 = 1.5;

/// What a fault led to.
#[derive(Debug, Clone, Serialize)]
pub struct FaultReport {
    /// The fault.
    pub fault: Fault,
    /// When it struck (s after the ground station's start).
    pub at_s: f64,
    /// The companion's answer to the abort command, when the fault was one.
    pub abort_ack: Option<String>,
    /// From the fault to both arms stowed (as the servos really are) at or after the moment
    /// the companion could know of it ([`Fault::known_after_s`]), if they got there (s).
    pub time_to_stowed_s: Option<f64>,
    /// Setpoints the autopilot received from 0.5 s after the companion could know of the
    /// fault ([`Fault::known_after_s`]) to the end.
    pub setpoints_after: u64,
    /// Before the next start: the companion's link up and its attitude stream at rate
    /// (within 15 s of the mission's end).
    pub telemetry_back: bool,
    /// The answer to a start the ground station sent once the mission had ended: the
    /// COMMAND_ACK result (`MAV_RESULT_IN_PROGRESS` when a mission started; it is aborted at
    /// once) and the companion's STATUSTEXTs meanwhile, joined by ` | ` (a refusal's reason).
    pub restart: Option<(String, String)>,
    /// When that start was allowed: from its abort to the mission's report (s); `None` when it
    /// did not end within 20 s (the abort was lost).
    pub restart_ended_s: Option<f64>,
}

/// The longest a mode change or a battery level takes to reach the companion (s): ArduPilot
/// reports the mode in its 1 Hz HEARTBEAT, the battery in SYS_STATUS (2 Hz here).
pub const TELEMETRY_DELAY_S: f64 = 1.0;
/// Seconds into the first harvest at which a fault strikes: the arms are out by then.
const FAULT_DELAY_S: f64 = 2.0;
/// Setpoints already on their way when a fault strikes may still arrive within this (s).
const IN_FLIGHT_S: f64 = 0.5;

/// Median and 95th percentile.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Spread {
    /// Median.
    pub median: f64,
    /// 95th percentile (nearest rank).
    pub p95: f64,
    /// Samples.
    pub n: usize,
}

impl Spread {
    fn of(v: &[f64]) -> Self {
        let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        s.sort_by(f64::total_cmp);
        let q = |q: f64| {
            if s.is_empty() {
                f64::NAN
            } else {
                s[((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1]
            }
        };
        Self {
            median: q(0.5),
            p95: q(0.95),
            n: s.len(),
        }
    }
}

/// One fruit the companion saw, with the simulator's verdict.
#[derive(Debug, Clone, Serialize)]
pub struct DemoFruit {
    /// The companion's number for it.
    pub id: u32,
    /// Station index.
    pub station: usize,
    /// Where the companion put it (local NED, m).
    pub ned_m: [f64; 3],
    /// The companion's outcome, in words.
    pub companion: String,
    /// The simulator's outcome for the nearest true fruit, in words.
    pub truth: String,
    /// Harvest attempts: `[chosen_s, home_s]` each.
    pub attempts: Vec<[f64; 2]>,
    /// Reposition moves made for it.
    pub repositions: u32,
    /// The companion saw its stem (else its fixer aimed by the paper's 100 mm rule).
    pub stem_seen: bool,
    /// The vehicle moved to bring its stem into view.
    pub stem_look: bool,
    /// The vehicle moved to bring it, in reach at an edge, inside by the hover margin.
    pub centred: bool,
    /// First seen (s from the mission's start).
    pub seen_s: f64,
    /// The true fruit `truth` describes ([`WorldFruit::id`]), if the world has any.
    pub truth_id: Option<usize>,
    /// Per attempt, how far the companion's aim was from that true fruit at rest.
    pub aims: Vec<AimError>,
}

/// How far off the truth one attempt's aim was: what perception (and the track's merging of
/// looks) left for the arms to make up, before any arm moved.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct AimError {
    /// The believed fruit centre from the true centre (mm).
    pub centre_mm: f64,
    /// The fixer's grasp point from the true peduncle's axis (mm): the jaw holds within 16.
    pub grasp_to_stem_mm: f64,
    /// The believed centre's error along the line from the vehicle to the fruit (mm; positive
    /// beyond the true centre): depth's share of `centre_mm`, the rest is across the view.
    pub centre_along_view_mm: f64,
    /// The grasp point's error along that line (mm; positive beyond the stem's nearest point).
    pub grasp_along_view_mm: f64,
}

/// The demo's result.
#[derive(Debug, Clone, Serialize)]
pub struct DemoSummary {
    /// The mission's name.
    pub mission: String,
    /// The seed.
    pub seed: u64,
    /// Attitude and drift compensation was on.
    pub compensation: bool,
    /// The final COMMAND_ACK the ground station received, e.g. `MAV_RESULT_ACCEPTED`;
    /// [`LOST_ACK`] when it never came.
    pub final_ack: String,
    /// How the companion says the mission ended.
    pub mission_end: String,
    /// IN_PROGRESS acks with progress the ground station received.
    pub progress_acks: usize,
    /// STATUSTEXT messages the ground station received from the companion.
    pub status_texts: usize,
    /// Those messages, in order.
    pub ground_texts: Vec<String>,
    /// Distinct fruits the companion saw.
    pub fruits_seen: u32,
    /// Fruits it attempted.
    pub fruits_attempted: u32,
    /// Fruits the physics saw reach the deposit.
    pub fruits_harvested: usize,
    /// What the companion believes it harvested.
    pub companion_harvested: u32,
    /// `fruits_harvested / fruits_attempted`.
    pub success_rate: f64,
    /// Mean of target chosen to arms home over every attempt (s).
    pub mean_cycle_s: f64,
    /// Safety violations the physics counted, described.
    pub safety_violations: usize,
    /// The violations, in words, with their onset (s after the ground station's start).
    pub violations: Vec<String>,
    /// Hand staging point to the true fruit centre at each closing (mm).
    pub staging_error_mm: Spread,
    /// Seconds spent per phase (summed over its occurrences).
    pub phase_s: Vec<(String, f64)>,
    /// Perception time per look (ms).
    pub perception_ms: Spread,
    /// Mission start to end (s).
    pub duration_s: f64,
    /// Every fruit the companion saw.
    pub fruits: Vec<DemoFruit>,
    /// The vehicle's true track: `[t_s, north, east, down]` every 0.2 s.
    pub track: Vec<[f64; 4]>,
    /// The injected fault and what it led to, if one was.
    pub fault: Option<FaultReport>,
    /// The mission's stations, as flown.
    pub stations: Vec<Station>,
    /// Every phase with its times (s from the mission's start), in order.
    pub phases: Vec<PhaseRecord>,
    /// Every true fruit of the world with the simulator's outcome, seen or not.
    pub world_fruits: Vec<WorldFruit>,
}

/// The clock-free parts of the ground station: an operator command to the companion.
fn command(cmd: MavCmd, p1: f32, p2: f32, confirmation: u8) -> MavMessage {
    MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
        param1: p1,
        param2: p2,
        command: cmd,
        target_system: 1,
        target_component: COMPANION,
        confirmation,
        ..Default::default()
    })
}

/// Flies `cfg.mission` on a fresh world; `say` gets the live display's lines.
pub async fn run(
    v: Validated,
    pipeline: Pipeline,
    cfg: DemoConfig,
    say: impl Fn(&str),
) -> Result<DemoSummary> {
    let t0 = Instant::now();
    let clock = avoharvest::time::system_clock();
    let compensation = v.config.harvest.sequence().compensate;

    // The world: the autopilot (companion on TCP, this demo as the ground station on UDP),
    // the trees, the camera and the servos.
    let gcs = UdpSocket::bind("127.0.0.1:0").await?;
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let addr = sim::Addresses {
        companion: format!("tcpin:127.0.0.1:{port}").parse()?,
        gcs: vec![format!("udpout:{}", gcs.local_addr()?).parse()?],
        camera: "127.0.0.1:0".parse()?,
        servo_link: None,
    };
    let mut sim = Sim::start(
        &v,
        &pipeline.camera,
        clock.clone(),
        addr,
        &cfg.mission.stations,
        cfg.seed,
        cfg.fruits,
    )
    .await?;
    let world = sim.world.clone();
    let link_faults = LinkFaults {
        loss: cfg.conditions.loss,
        latency_ms: cfg.conditions.latency_ms,
        cut: false,
        lose_takeoff_ack: cfg.conditions.takeoff_ack_lost,
    };
    sim.mock.set_faults(link_faults);
    say(&format!(
        "world: {} tree(s), {} fruit each (seed {}); autopilot tcp 127.0.0.1:{port}, camera tcp {}, servos {}",
        cfg.mission.stations.len(),
        cfg.fruits,
        cfg.seed,
        sim.camera,
        sim.pty.path().display()
    ));

    // The companion, as deployed, on those three addresses.
    let mut companion_cfg = v.clone();
    companion_cfg.config.link.fc = format!("tcpout:127.0.0.1:{port}");
    companion_cfg.config.link.params_file = None;
    companion_cfg.config.camera.stream = sim.camera.to_string();
    companion_cfg.config.servos.port = sim.pty.path().display().to_string();
    if let Some(d) = &cfg.report_dir {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let tlog = match &cfg.report_dir {
        _ if cfg.conditions.full_disk => Some(TlogWriter::create(std::path::Path::new(FULL_DISK))?),
        Some(d) => Some(TlogWriter::create(&d.join("companion.tlog"))?),
        None => None,
    };
    let mut companion = engine::start(
        clock.clone(),
        Arc::new(companion_cfg),
        Arc::new(pipeline),
        vec![cfg.mission.clone()],
        Params::defaults(),
        tlog,
    )
    .await?;

    // The ground station: wait for the companion's heartbeat through the autopilot.
    let mut buf = vec![0u8; 4096];
    let mock_addr = tokio::time::timeout(Duration::from_secs(15), async {
        loop {
            let (n, from) = gcs.recv_from(&mut buf).await?;
            if let Ok((h, MavMessage::HEARTBEAT(_))) = decode(&buf[..n]) {
                if h.component_id == COMPANION {
                    return Ok::<_, std::io::Error>(from);
                }
            }
        }
    })
    .await
    .context("the companion's heartbeat never reached the ground station")??;
    // As an operator would: press the button once the companion has its telemetry.
    let link = companion.link.clone();
    // Attitude at 50 Hz (40 Hz counts), less what a lossy link drops.
    let attitude_hz = 40.0 * (1.0 - cfg.conditions.loss);
    let telemetry = || {
        let s = link.status();
        s.link_up
            && s.rates_hz
                .iter()
                .any(|(n, hz)| *n == "ATTITUDE" && *hz >= attitude_hz)
    };
    crate::flight::until("the companion's telemetry", 15.0, telemetry).await?;
    say("ground station: companion seen through the autopilot; sending MAV_CMD_USER_1 (mission 1)");
    let header = MavHeader {
        system_id: u32::from(GCS_SYSTEM_ID),
        component_id: 190,
        sequence: 0,
    };
    let sent_at = clock.now();
    let start = command(MavCmd::MAV_CMD_USER_1, 1.0, 0.0, 0);
    gcs.send_to(&encode(header, &start), mock_addr).await?;

    let deadline = cfg.mission.limits.time_budget_s + GRACE_S;
    let mut texts = Reassembler::default();
    let (mut progress_acks, mut status_texts, mut pct) = (0usize, 0usize, 0u8);
    let mut ground_texts = Vec::new();
    let mut first_answer = false;
    let mut resends = 0u8;
    let mut track = Vec::new();
    let mut next_track = 0.0;
    let mission_t0 = Instant::now();
    // The fault: when it is due, when it struck, the setpoint count once in-flight ones landed.
    let mut fault_due: Option<f64> = None;
    let mut fault: Option<FaultReport> = None;
    let mut setpoints_at_fault: Option<u64> = None;
    let mut cut_until: Option<f64> = None;
    // The companion's own report once its mission ended (what a real ground station lacks):
    // MAVLink sends the final COMMAND_ACK once, and a lossy link may drop it.
    let mut reported: Option<(MissionReport, f64)> = None;
    let final_ack = loop {
        let el = mission_t0.elapsed().as_secs_f64();
        if reported.is_none() {
            while let Ok(e) = companion.events.try_recv() {
                if let EngineEvent::Report(r) = e {
                    reported = Some((*r, el));
                    break;
                }
            }
        }
        if reported
            .as_ref()
            .is_some_and(|(_, at)| el > at + LOST_ACK_S)
        {
            say(&format!(
                "ground station: no final COMMAND_ACK {LOST_ACK_S:.0} s after the mission ended: \
                 lost on the link"
            ));
            break None;
        }
        if let (Some(due), Some(kind), None) = (fault_due, cfg.fault, &fault) {
            if el >= due {
                say(&format!("[{el:5.1} s] world: fault {kind:?}"));
                // The companion can know of a fault only when it shows (the telemetry, a
                // timeout, a failed read-back): the judge's grace starts when it could.
                if kind.arms_stay_stowed() {
                    world.abort_at(clock.now().offset_secs(kind.known_after_s(&v)));
                }
                let servo = |f: ServoFaults| sim.servos.set_faults(FAULTY_SERVO, f);
                match kind {
                    Fault::Abort => {
                        let abort = command(MavCmd::MAV_CMD_USER_2, 0.0, 0.0, 0);
                        gcs.send_to(&encode(header, &abort), mock_addr).await?;
                    }
                    Fault::Takeover => sim.mock.pilot_mode(Flavour::ArduPilot.hold_mode()),
                    Fault::LowBattery => sim.mock.set_battery(15.0),
                    Fault::LinkCut => {
                        sim.mock.set_faults(LinkFaults {
                            cut: true,
                            ..link_faults
                        });
                        cut_until = Some(el + LINK_CUT_S);
                    }
                    Fault::TcpDrop => sim.mock.drop_companion(),
                    Fault::AutopilotReboot => sim.mock.reboot(REBOOT_S),
                    Fault::GpsGlitch => {
                        sim.mock
                            .gps_glitch(nalgebra::Vector3::new(0.0, GLITCH_M, 0.0), GLITCH_S);
                    }
                    Fault::ServoSilent => {
                        servo(ServoFaults {
                            no_reply: true,
                            ..ServoFaults::default()
                        });
                    }
                    Fault::ServoGarbled => {
                        servo(ServoFaults {
                            bad_checksum: true,
                            ..ServoFaults::default()
                        });
                    }
                    Fault::ServoStall => {
                        servo(ServoFaults {
                            stall_travel: Some(STALL_TRAVEL),
                            ..ServoFaults::default()
                        });
                    }
                    Fault::CameraStop => sim.camera_faults.stop(),
                    Fault::NoDepth => sim.camera_faults.lose_depth(),
                }
                fault = Some(FaultReport {
                    fault: kind,
                    at_s: el,
                    abort_ack: None,
                    time_to_stowed_s: None,
                    setpoints_after: 0,
                    telemetry_back: false,
                    restart: None,
                    restart_ended_s: None,
                });
            }
        }
        if cut_until.is_some_and(|t| el >= t) {
            say(&format!("[{el:5.1} s] world: the link is back"));
            sim.mock.set_faults(link_faults);
            cut_until = None;
        }
        if let Some(f) = &mut fault {
            let known = f.fault.known_after_s(&v);
            if setpoints_at_fault.is_none() && el >= f.at_s + known + IN_FLIGHT_S {
                setpoints_at_fault = Some(sim.mock.state().setpoints);
            }
            // Stowed once the companion could know of it (the arms may still be stowed when
            // a link cut strikes at the harvest's start).
            if f.time_to_stowed_s.is_none() && el >= f.at_s + known && world.stowed() {
                f.time_to_stowed_s = Some(el - f.at_s);
            }
        }
        if el > deadline {
            bail!("no final COMMAND_ACK within {deadline:.0} s");
        }
        if el >= next_track {
            let (pose, _) = world.truth();
            track.push([el, pose.ned_m.x, pose.ned_m.y, pose.ned_m.z]);
            next_track += TRACK_S;
        }
        if !first_answer && el > 1.5 * f64::from(resends + 1) {
            if resends == 3 {
                bail!("the companion never answered MAV_CMD_USER_1");
            }
            resends += 1;
            let again = command(MavCmd::MAV_CMD_USER_1, 1.0, 0.0, resends);
            gcs.send_to(&encode(header, &again), mock_addr).await?;
        }
        let got =
            tokio::time::timeout(Duration::from_secs_f64(TRACK_S), gcs.recv_from(&mut buf)).await;
        let Ok(got) = got else { continue };
        let (n, _) = got?;
        let Ok((h, msg)) = decode(&buf[..n]) else {
            continue;
        };
        if h.component_id != COMPANION {
            continue;
        }
        match msg {
            MavMessage::COMMAND_ACK(a) if a.command == MavCmd::MAV_CMD_USER_2 => {
                if let Some(f) = &mut fault {
                    f.abort_ack = Some(format!("{:?}", a.result));
                }
            }
            MavMessage::COMMAND_ACK(a) if a.command == MavCmd::MAV_CMD_USER_1 => {
                first_answer = true;
                if a.result == MavResult::MAV_RESULT_IN_PROGRESS {
                    progress_acks += 1;
                    pct = a.progress;
                } else if a.result == MavResult::MAV_RESULT_TEMPORARILY_REJECTED
                    && progress_acks == 0
                {
                    // Not ready yet: the next resend asks again.
                    first_answer = false;
                } else {
                    break Some(a.result);
                }
            }
            MavMessage::STATUSTEXT(s) => {
                if let Some(line) = texts.push(h.system_id, h.component_id, &s) {
                    status_texts += 1;
                    ground_texts.push(line.clone());
                    if fault_due.is_none() && line.contains("harvesting fruit") {
                        fault_due = cfg.fault.map(|f| el + f.strikes_after_s());
                    }
                    say(&format!("[{:5.1} s] {pct:3}% | {line}", el));
                }
            }
            _ => {}
        }
    };
    let final_ack = final_ack.map_or_else(|| LOST_ACK.to_string(), |r| format!("{r:?}"));
    say(&format!("ground station: final COMMAND_ACK {final_ack}"));
    // An abort's own ack (and its STATUSTEXT) follows the start's CANCELLED: keep listening a
    // moment for them.
    if let Some(f) = fault
        .as_mut()
        .filter(|f| f.fault == Fault::Abort && f.abort_ack.is_none())
    {
        if let Some((result, said)) =
            ground_answer(&gcs, &mut texts, MavCmd::MAV_CMD_USER_2, 2.0).await
        {
            f.abort_ack = Some(result);
            status_texts += said.len();
            ground_texts.extend(said);
        }
    }

    let report = match reported {
        Some((r, _)) => r,
        None => mission_report(&mut companion.events, 10.0)
            .await
            .context("the companion sent no mission report")?,
    };

    // After a fault the mission ends once the arms have stowed; the world watches on a
    // little to see them stand still and no setpoint arrive.
    if let Some(f) = &mut fault {
        let t_end = Instant::now() + Duration::from_secs(5);
        while f.time_to_stowed_s.is_none() && Instant::now() < t_end {
            if world.stowed() {
                f.time_to_stowed_s = Some(mission_t0.elapsed().as_secs_f64() - f.at_s);
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        tokio::time::sleep(Duration::from_secs(1)).await;
        let now = sim.mock.state().setpoints;
        f.setpoints_after = now.saturating_sub(setpoints_at_fault.unwrap_or(now));
    }
    // After a fault, the next start: refused while the fault stands (a servo, the camera,
    // the battery), allowed otherwise; one that starts is aborted at once. It is sent once
    // the companion has its telemetry again, or after 15 s without.
    if let Some(f) = fault.as_mut() {
        f.telemetry_back = crate::flight::until("telemetry", 15.0, telemetry)
            .await
            .is_ok();
        if !f.telemetry_back {
            say("warning: the companion's telemetry did not come back within 15 s");
        }
        // What reached the ground station before it asks again (the link's replay of what it
        // could not hear, a final answer said again among it) is read first, as a ground
        // station that reads all the time would have: only what comes after answers the start.
        ground_texts.extend(waiting_texts(&gcs, &mut texts).await);
        let again = command(MavCmd::MAV_CMD_USER_1, 1.0, 0.0, 0);
        gcs.send_to(&encode(header, &again), mock_addr).await?;
        let answer = ground_answer(&gcs, &mut texts, MavCmd::MAV_CMD_USER_1, 10.0)
            .await
            .map(|(r, said)| (r, said.join(" | ")));
        say(&format!(
            "ground station: a new start after the fault: {answer:?}"
        ));
        if answer
            .as_ref()
            .is_some_and(|a| a.0 == "MAV_RESULT_IN_PROGRESS")
        {
            let abort = command(MavCmd::MAV_CMD_USER_2, 0.0, 0.0, 0);
            let aborted = Instant::now();
            gcs.send_to(&encode(header, &abort), mock_addr).await?;
            ground_answer(&gcs, &mut texts, MavCmd::MAV_CMD_USER_2, 10.0).await;
            // That mission ends before the world stops under it.
            f.restart_ended_s = mission_report(&mut companion.events, 20.0)
                .await
                .map(|_| aborted.elapsed().as_secs_f64());
            if f.restart_ended_s.is_none() {
                say("warning: the mission started after the fault did not end within 20 s");
            }
        }
        f.restart = answer;
    }

    // Let the last steps settle in the physics, then stop the world.
    tokio::time::sleep(Duration::from_millis(200)).await;
    companion.link.shutdown().await;
    sim.stop()?;

    let seen = Ground {
        fault,
        final_ack,
        progress_acks,
        status_texts,
        ground_texts,
        track,
        sent_at,
    };
    let summary = summarise(&world, &report, &cfg, compensation, seen);
    if let Some(d) = &cfg.report_dir {
        let path = d.join("summary.json");
        std::fs::write(&path, serde_json::to_string_pretty(&summary)?)
            .with_context(|| format!("writing {}", path.display()))?;
        // The figures are a view of the summary: without them the demo still stands.
        match plot::draw(&summary, d) {
            Ok(files) => {
                let names: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
                say(&format!("figures: {}", names.join(", ")));
            }
            Err(e) => say(&format!("warning: no figures: {e:#}")),
        }
    }
    say(&format!("demo done in {:.0} s", t0.elapsed().as_secs_f64()));
    Ok(summary)
}

/// The next mission report among the companion's events within `secs`, if one comes.
async fn mission_report(
    events: &mut tokio::sync::mpsc::UnboundedReceiver<EngineEvent>,
    secs: f64,
) -> Option<MissionReport> {
    tokio::time::timeout(Duration::from_secs_f64(secs), async {
        while let Some(e) = events.recv().await {
            if let EngineEvent::Report(r) = e {
                return Some(*r);
            }
        }
        None
    })
    .await
    .ok()
    .flatten()
}

/// The companion's answer to `cmd` within `secs`: its final COMMAND_ACK result, or
/// `MAV_RESULT_IN_PROGRESS` once it says a mission started; with the STATUSTEXT lines it
/// sent meanwhile (and for half a second after a final answer: a refusal's reason may
/// follow it).
async fn ground_answer(
    gcs: &UdpSocket,
    texts: &mut Reassembler,
    cmd: MavCmd,
    secs: f64,
) -> Option<(String, Vec<String>)> {
    let mut buf = vec![0u8; 4096];
    let (mut said, mut result) = (Vec::new(), None);
    let mut until = Instant::now() + Duration::from_secs_f64(secs);
    while Instant::now() < until {
        let Ok(Ok((n, _))) =
            tokio::time::timeout(Duration::from_millis(100), gcs.recv_from(&mut buf)).await
        else {
            continue;
        };
        let answer = match decode(&buf[..n]) {
            Ok((h, MavMessage::STATUSTEXT(s))) if h.component_id == COMPANION => {
                let Some(line) = texts.push(h.system_id, h.component_id, &s) else {
                    continue;
                };
                let started = line.contains("started");
                said.push(line);
                started.then_some(MavResult::MAV_RESULT_IN_PROGRESS)
            }
            Ok((h, MavMessage::COMMAND_ACK(a)))
                if h.component_id == COMPANION
                    && a.command == cmd
                    && a.result != MavResult::MAV_RESULT_IN_PROGRESS =>
            {
                Some(a.result)
            }
            _ => None,
        };
        if let (Some(r), None) = (answer, &result) {
            result = Some(format!("{r:?}"));
            until = Instant::now() + Duration::from_millis(500);
        }
    }
    result.map(|r| (r, said))
}

/// The companion's texts among what reaches the ground station in the next second (the
/// autopilot's telemetry never stops coming: a second, not a quiet spell, bounds it).
async fn waiting_texts(gcs: &UdpSocket, texts: &mut Reassembler) -> Vec<String> {
    let mut buf = vec![0u8; 4096];
    let mut said = Vec::new();
    let until = tokio::time::Instant::now() + Duration::from_secs(1);
    while let Ok(Ok((n, _))) = tokio::time::timeout_at(until, gcs.recv_from(&mut buf)).await {
        if let Ok((h, MavMessage::STATUSTEXT(s))) = decode(&buf[..n]) {
            if h.component_id == COMPANION {
                said.extend(texts.push(h.system_id, h.component_id, &s));
            }
        }
    }
    said
}

/// The true fruit (scene id, rest centre) nearest `ned_m`.
fn nearest(centres: &[(usize, Point3<f64>)], ned_m: &[f64; 3]) -> Option<(usize, Point3<f64>)> {
    let at = Point3::from(nalgebra::Vector3::from(*ned_m));
    centres
        .iter()
        .min_by(|a, b| (a.1 - at).norm().total_cmp(&(b.1 - at).norm()))
        .copied()
}

/// Which harvest attempt (or phase) was under way `t_s` after the start, in words.
fn during(report: &MissionReport, t_s: f64) -> String {
    for f in &report.fruits {
        for (i, a) in f.attempts.iter().enumerate() {
            if (a.chosen_s..=a.home_s + 0.5).contains(&t_s) {
                return format!(
                    "fruit {} attempt {}, {:.1} s in",
                    f.id,
                    i + 1,
                    t_s - a.chosen_s
                );
            }
        }
    }
    report
        .phases
        .iter()
        .find(|p| (p.start_s..=p.end_s).contains(&t_s))
        .map_or_else(
            || "outside the mission".into(),
            |p| format!("phase {}", p.phase),
        )
}

/// What the ground station saw.
struct Ground {
    fault: Option<FaultReport>,
    final_ack: String,
    progress_acks: usize,
    status_texts: usize,
    ground_texts: Vec<String>,
    track: Vec<[f64; 4]>,
    /// When it sent the start.
    sent_at: avoharvest::time::Timestamp,
}

fn summarise(
    world: &World,
    report: &MissionReport,
    cfg: &DemoConfig,
    compensation: bool,
    ground: Ground,
) -> DemoSummary {
    let Ground {
        fault,
        final_ack,
        progress_acks,
        status_texts,
        ground_texts,
        track,
        sent_at,
    } = ground;
    let (outcomes, closings, violations, centres, aims) = world.physics(|p| {
        let rest = p.rest_centers_ned();
        let aims: Vec<Vec<AimError>> = report
            .fruits
            .iter()
            .map(|f| {
                let Some((id, centre)) = nearest(&rest, &f.ned_m) else {
                    return Vec::new();
                };
                f.attempts
                    .iter()
                    .filter_map(|a| {
                        let at = Point3::from(nalgebra::Vector3::from(a.fruit_ned_m));
                        let grasp = Point3::from(nalgebra::Vector3::from(a.grasp_ned_m));
                        let view = (at - Point3::from(nalgebra::Vector3::from(a.vehicle_ned_m)))
                            .try_normalize(1e-9)?;
                        let (stem_m, stem_at) = p.peduncle_nearest(id, &grasp)?;
                        Some(AimError {
                            centre_mm: (centre - at).norm() * 1000.0,
                            grasp_to_stem_mm: stem_m * 1000.0,
                            centre_along_view_mm: (at - centre).dot(&view) * 1000.0,
                            grasp_along_view_mm: (grasp - stem_at).dot(&view) * 1000.0,
                        })
                    })
                    .collect()
            })
            .collect();
        (
            p.outcomes(),
            p.hand_closings().to_vec(),
            p.violations().to_vec(),
            rest,
            aims,
        )
    });
    let harvested = outcomes
        .iter()
        .filter(|(_, o)| *o == Outcome::Harvested)
        .count();
    let cycles: Vec<f64> = report
        .fruits
        .iter()
        .flat_map(|f| f.attempts.iter().map(|a| a.home_s - a.chosen_s))
        .collect();
    let mut phase_s: Vec<(String, f64)> = Vec::new();
    for p in &report.phases {
        let d = p.end_s - p.start_s;
        match phase_s.iter_mut().find(|(n, _)| n == p.phase) {
            Some(e) => e.1 += d,
            None => phase_s.push((p.phase.to_string(), d)),
        }
    }
    let fruits = report
        .fruits
        .iter()
        .zip(aims)
        .map(|(f, aims)| {
            let at = Point3::from(nalgebra::Vector3::from(f.ned_m));
            let nearest = nearest(&centres, &f.ned_m);
            let truth = nearest
                .and_then(|(id, c)| {
                    let o = outcomes.iter().find(|(i, _)| *i == id)?.1;
                    Some(format!(
                        "{o:?} ({:.0} mm from the companion's estimate)",
                        (c - at).norm() * 1000.0
                    ))
                })
                .unwrap_or_else(|| "no fruit near".into());
            DemoFruit {
                id: f.id,
                station: f.station,
                ned_m: f.ned_m,
                companion: match &f.outcome {
                    FruitOutcome::Harvested => "harvested".into(),
                    FruitOutcome::Skipped(w) => format!("skipped: {w}"),
                    FruitOutcome::Left(w) => format!("left: {w}"),
                },
                truth,
                attempts: f.attempts.iter().map(|a| [a.chosen_s, a.home_s]).collect(),
                repositions: f.repositions,
                stem_seen: f.stem_seen,
                stem_look: f.stem_look,
                centred: f.centred,
                seen_s: f.seen_s,
                truth_id: nearest.map(|(id, _)| id),
                aims,
            }
        })
        .collect();
    let attempted = report.attempted;
    DemoSummary {
        mission: report.mission.clone(),
        seed: cfg.seed,
        compensation,
        final_ack,
        mission_end: format!("{:?}", report.end),
        progress_acks,
        status_texts,
        ground_texts,
        fruits_seen: report.seen,
        fruits_attempted: attempted,
        fruits_harvested: harvested,
        companion_harvested: report.harvested,
        success_rate: if attempted == 0 {
            f64::NAN
        } else {
            harvested as f64 / f64::from(attempted)
        },
        mean_cycle_s: if cycles.is_empty() {
            f64::NAN
        } else {
            cycles.iter().sum::<f64>() / cycles.len() as f64
        },
        safety_violations: violations.len(),
        violations: violations
            .iter()
            .zip(world.violation_arms())
            .map(|(v, arms)| {
                format!(
                    "{:?} at {:.1} s ({})",
                    v.kind,
                    v.t.secs_since(sent_at),
                    during(report, v.t.secs_since(sent_at))
                ) + &format!(", {arms}")
            })
            .collect(),
        staging_error_mm: Spread::of(&closings.iter().map(|c| c.error_mm).collect::<Vec<_>>()),
        phase_s,
        perception_ms: Spread::of(&report.perception_ms),
        duration_s: report.duration_s,
        fruits,
        track,
        fault,
        stations: cfg.mission.stations.clone(),
        phases: report.phases.clone(),
        world_fruits: world.fruits(),
    }
}
