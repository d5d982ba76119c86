//! The harvest engine: the companion's answer to the ground station's harvest starts, and the
//! companion service that `avoharvest run` and the SITL demo start alike ([`start`]).
//!
//! In: [`OperatorRequest`]s from the link (`MAV_CMD_USER_1`: param1 = mission 1..N in the
//! configuration's order, 0 = harvest here; param2 = most fruits). Out: each mission run on a
//! thread of its own ([`runner::fly`]), its final COMMAND_ACK and summary through the link,
//! and [`EngineEvent`]s (notes and reports) for a display or a test.
//!
//! The camera stream and the servo bus are opened at the first start, not at launch: the
//! service runs (and answers the ground station) without them, and a start without them is
//! refused with the reason. Every start checks them first (each servo answers, both arms are
//! stowed, the camera streams): a start after a servo or camera fault is refused, with the
//! reason, until it is mended. While a mission runs, further starts are refused; an abort
//! (`MAV_CMD_USER_2`) is the link's, which stops everything at once.

use mavlink::dialects::ardupilotmega::{MavResult, MavSeverity};
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::mpsc;

use crate::link::driver::{StartError, Tlog};
use crate::link::{LinkHandle, OperatorRequest};
use crate::mission::file::Mission;
use crate::mission::frames::{CameraStream, Frames};
use crate::mission::runner::{self, Crew, MissionEnd, MissionReport, Note};
use crate::model::frames::Mounting;
use crate::model::robot::{ArmId, Joints};
use crate::params::Params;
use crate::perception::pipeline::Pipeline;
use crate::plan::Planner;
use crate::servo::arms::{ArmActuator, ServoArms, Tool};
use crate::servo::bus::ServoBus;
use crate::servo::map::ServoMap;
use crate::time::{SharedClock, Timestamp};
use crate::Validated;

/// Time given to the arms to stow when the servo bus is opened (ms).
const STOW_MS: u16 = 1000;
/// How long opening the camera stream may take (s).
const CONNECT_S: f64 = 2.0;
/// An arm joint this close to home is stowed (deg): twenty servo steps, the SITL judge's
/// tolerance too.
const STOWED_DEG: f64 = 5.0;
/// How long the check before a mission waits for a frame (s): well inside the link's wait
/// for the engine's first answer (two seconds), many frame periods of any camera.
const CHECK_FRAME_S: f64 = 1.0;

/// What the engine tells its owner.
#[derive(Debug, Clone)]
pub enum EngineEvent {
    /// A step of the running mission.
    Note(Note),
    /// A mission ended.
    Report(Box<MissionReport>),
}

/// The running companion: its link and what its engine reports.
pub struct Companion {
    /// The flight-controller link.
    pub link: LinkHandle,
    /// Notes and reports of the missions, in order.
    pub events: mpsc::UnboundedReceiver<EngineEvent>,
}

/// The camera and the arms, opened at the first start and kept.
struct Hardware {
    frames: CameraStream,
    arms: ServoArms<ServoBus>,
}

struct Engine {
    v: Arc<Validated>,
    pipeline: Arc<Pipeline>,
    missions: Vec<Mission>,
    link: LinkHandle,
    hardware: Option<Hardware>,
    events: mpsc::UnboundedSender<EngineEvent>,
}

/// Starts the companion on the current tokio runtime: the link to the flight controller
/// (`v.config.link`), and the engine that runs `missions` when the ground station asks.
pub async fn start(
    clock: SharedClock,
    v: Arc<Validated>,
    pipeline: Arc<Pipeline>,
    missions: Vec<Mission>,
    params: Params,
    tlog: Option<Tlog>,
) -> Result<Companion, StartError> {
    // One start at a time: a second waits in the link (which answers it) rather than here.
    let (op_tx, op_rx) = mpsc::channel(1);
    let link = crate::link::start(clock, &v.config.link, params, tlog, Some(op_tx)).await?;
    let (ev_tx, ev_rx) = mpsc::unbounded_channel();
    let engine = Engine {
        v,
        pipeline,
        missions,
        link: link.clone(),
        hardware: None,
        events: ev_tx,
    };
    tokio::spawn(engine.serve(op_rx));
    Ok(Companion {
        link,
        events: ev_rx,
    })
}

impl Engine {
    async fn serve(mut self, mut requests: mpsc::Receiver<OperatorRequest>) {
        while let Some(req) = requests.recv().await {
            // Read before anything is answered: a stop from now on (an abort sent the moment
            // "started" is heard, while the mission thread still sets up) ends this mission.
            let stops_at_start = self.link.safety().stops;
            let mission = match self.prepare(&req).await {
                Ok(m) => m,
                Err((result, why)) => {
                    tracing::warn!("harvest start refused: {why}");
                    // The link stopped waiting: the refusal is in its log.
                    let _ = req.reply.send((result, format!("AvoHarvest: {why}")));
                    continue;
                }
            };
            let started = format!(
                "AvoHarvest: mission '{}' started: {} station(s)",
                mission.name,
                mission.stations.len()
            );
            if req
                .reply
                .send((MavResult::MAV_RESULT_IN_PROGRESS, started))
                .is_err()
            {
                // The link gave up waiting for this answer; it has already told the GCS.
                continue;
            }
            let Some(hw) = self.hardware.take() else {
                // prepare() opened it: not reached, but the start must still end.
                let _ = self.link.operator_done(MavResult::MAV_RESULT_FAILED);
                continue;
            };
            // param2 = 0: the operator's standing limit, AVO_MAX_FRUITS (0 = none).
            let max_fruits = match req.max_fruits {
                0 => self.link.param("AVO_MAX_FRUITS").max(0.0) as u32,
                n => n,
            };
            let job = launch(
                (self.v.clone(), self.pipeline.clone(), self.link.clone()),
                self.events.clone(),
                mission,
                (max_fruits, stops_at_start),
                hw,
            );
            tokio::pin!(job);
            let (report, hw) = loop {
                tokio::select! {
                    done = &mut job => break done,
                    Some(other) = requests.recv() => {
                        // Stopped (an abort, a safety stop) but still stowing, or running.
                        let why = if self.link.safety().stopped_since(stops_at_start) {
                            "AvoHarvest: the last mission is still stowing its arms; start again in a moment"
                        } else {
                            "AvoHarvest: a mission is running; abort it first (MAV_CMD_USER_2)"
                        };
                        let _ = other.reply.send((MavResult::MAV_RESULT_TEMPORARILY_REJECTED, why.into()));
                    }
                }
            };
            self.hardware = hw;
            let Some(report) = report else {
                let _ = self.link.operator_done(MavResult::MAV_RESULT_FAILED);
                continue;
            };
            self.finish(&report);
            let _ = self.events.send(EngineEvent::Report(Box::new(report)));
        }
    }

    /// The mission a request names, with the hardware opened; or the answer and why not.
    async fn prepare(&mut self, req: &OperatorRequest) -> Result<Mission, (MavResult, String)> {
        let n = self.missions.len();
        let mission = match req.mission as usize {
            0 => {
                let link = &self.link;
                let flying = link.status().armed;
                let here = link.latest_position();
                let pose = link.pose_at(link.now());
                match (flying, here, pose) {
                    (true, Some(p), Ok(pose)) => {
                        Mission::here(p.ned_m, pose.attitude.euler_angles().2, req.max_fruits)
                    }
                    (false, ..) => {
                        return Err((
                            MavResult::MAV_RESULT_DENIED,
                            "harvest here (param1 = 0) needs the vehicle flying in front of the tree"
                                .into(),
                        ))
                    }
                    _ => {
                        return Err((
                            MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
                            "harvest here: no position estimate yet".into(),
                        ))
                    }
                }
            }
            i if i <= n => self.missions[i - 1].clone(),
            i => {
                return Err((
                    MavResult::MAV_RESULT_DENIED,
                    format!("no mission {i}: the configuration lists {n} (param1 = 1..{n}, 0 = harvest here)"),
                ))
            }
        };
        // The hardware is opened at the first start and checked at every start: a servo
        // that stopped answering or a camera that stopped streaming refuses the start, and
        // is opened afresh at the next one (a replugged cable is found again).
        let v = self.v.clone();
        let kept = self.hardware.take();
        let now = self.link.now();
        let checked = tokio::task::spawn_blocking(move || {
            let mut hw = match kept {
                Some(hw) => hw,
                None => open_hardware(&v)?,
            };
            check_hardware(&mut hw, v.robot.homes(), now).map(|()| hw)
        })
        .await
        .map_err(|e| (MavResult::MAV_RESULT_FAILED, e.to_string()))?;
        self.hardware = Some(checked.map_err(|why| (MavResult::MAV_RESULT_DENIED, why))?);
        Ok(mission)
    }
}

/// Runs `mission` on a thread of its own, with the operator's fruit limit and the link's stop
/// count read when the start came ([`runner::fly`]); the hardware comes back with the report
/// (`None` when the thread died: then it is lost and opened afresh at the next start).
async fn launch(
    (v, pipeline, link): (Arc<Validated>, Arc<Pipeline>, LinkHandle),
    events: mpsc::UnboundedSender<EngineEvent>,
    mission: Mission,
    (max_fruits, stops_seen): (u32, u64),
    mut hw: Hardware,
) -> (Option<MissionReport>, Option<Hardware>) {
    let rt = tokio::runtime::Handle::current();
    let job = tokio::task::spawn_blocking(move || {
        let mounting = Mounting::new(&v.config.mounting);
        let planner = match Planner::new(
            &v.robot,
            &v.workspace,
            &mounting,
            v.config.harvest.planner(),
        ) {
            Ok(p) => p,
            Err(e) => {
                let why = format!("planner: {}: {}", e.key, e.message);
                return (
                    MissionReport::new(&mission.name, MissionEnd::Failed(why)),
                    hw,
                );
            }
        };
        let crew = Crew {
            link: &link,
            rt: &rt,
            pipeline: &pipeline,
            planner: &planner,
            mounting: &mounting,
            homes: v.robot.homes(),
            sequence: v.config.harvest.sequence(),
            arms: &mut hw.arms,
            frames: &mut hw.frames,
        };
        let mut note = |n: &Note| {
            let _ = events.send(EngineEvent::Note(n.clone()));
        };
        let report = runner::fly(crew, &mission, max_fruits, stops_seen, &mut note);
        (report, hw)
    });
    match job.await {
        Ok((report, hw)) => (Some(report), Some(hw)),
        Err(e) => {
            tracing::error!("the mission thread died: {e}");
            (None, None)
        }
    }
}

impl Engine {
    /// The final COMMAND_ACK and the summary line.
    fn finish(&self, r: &MissionReport) {
        let (result, how) = match &r.end {
            MissionEnd::Completed => (MavResult::MAV_RESULT_ACCEPTED, "completed".to_string()),
            MissionEnd::Failed(w) => (MavResult::MAV_RESULT_FAILED, format!("failed: {w}")),
            MissionEnd::Cancelled(w) => {
                (MavResult::MAV_RESULT_CANCELLED, format!("cancelled: {w}"))
            }
        };
        let severity = if result == MavResult::MAV_RESULT_ACCEPTED {
            MavSeverity::MAV_SEVERITY_INFO
        } else {
            MavSeverity::MAV_SEVERITY_WARNING
        };
        let text = format!(
            "AvoHarvest: mission '{}' {how}; {} harvested, {} attempted, {} seen in {:.0} s",
            r.mission, r.harvested, r.attempted, r.seen, r.duration_s
        );
        let _ = self.link.status_text(severity, &text);
        let _ = self.link.operator_done(result);
    }
}

/// Before a mission: every servo answers a position read (both arms and the three tools),
/// both arms are stowed (`homes`: gripper, fixer), and the camera hands out a fresh frame.
fn check_hardware(hw: &mut Hardware, homes: [Joints; 2], now: Timestamp) -> Result<(), String> {
    for id in ArmId::ALL {
        let q = hw
            .arms
            .read_arm(id)
            .map_err(|e| format!("cannot harvest: the {} does not answer: {e}", id.name()))?;
        let home = &homes[id as usize];
        if let Some((j, off)) = q
            .iter()
            .zip(home.iter())
            .map(|(a, b)| (a - b).abs().to_degrees())
            .enumerate()
            .find(|(_, off)| *off > STOWED_DEG)
        {
            return Err(format!(
                "cannot harvest: the {} is not stowed (joint {} is {off:.0} deg from home): \
                 the last harvest left it out; look at it before flying",
                id.name(),
                j + 1
            ));
        }
    }
    for (tool, name) in [
        (Tool::Fingers, "gripper's fingers"),
        (Tool::Wrist, "gripper's wrist"),
        (Tool::Jaw, "fixer's jaw"),
    ] {
        hw.arms
            .read_tool(tool)
            .map_err(|e| format!("cannot harvest: the {name} does not answer: {e}"))?;
    }
    // Only that it streams: its depth is judged at the looks, in front of the tree (on the
    // ground, or facing the sky, a camera may rightly see nothing within range).
    hw.frames
        .fresh(now, Duration::from_secs_f64(CHECK_FRAME_S))
        .map_err(|e| format!("cannot harvest: no frame from the camera: {e}"))?;
    Ok(())
}

/// Opens the camera stream and the servo bus, and stows the arms.
fn open_hardware(v: &Validated) -> Result<Hardware, String> {
    let addr: SocketAddr = v
        .config
        .camera
        .stream
        .parse()
        .map_err(|_| format!("camera.stream '{}' is not ip:port", v.config.camera.stream))?;
    let frames = CameraStream::connect(addr, Duration::from_secs_f64(CONNECT_S))
        .map_err(|e| format!("cannot harvest: {e} (start the camera, or set camera.stream)"))?;
    let servos = &v.config.servos;
    let map = ServoMap::new(servos.map.clone(), "servos").map_err(|p| {
        let list: Vec<String> = p.iter().map(|(k, m)| format!("{k}: {m}")).collect();
        format!("servo map: {}", list.join("; "))
    })?;
    let bus = ServoBus::open(&servos.port, servos.baud).map_err(|e| {
        format!(
            "cannot harvest: servo bus {}: {e} (plug the adapter in, or set servos.port)",
            servos.port
        )
    })?;
    let mut arms = ServoArms::new(bus, map);
    for id in ArmId::ALL {
        arms.move_arm(id, &v.robot.arm(id).home(), STOW_MS)
            .map_err(|e| format!("cannot harvest: stowing the {}: {e}", id.name()))?;
    }
    std::thread::sleep(Duration::from_millis(u64::from(STOW_MS) + 300));
    Ok(Hardware { frames, arms })
}
