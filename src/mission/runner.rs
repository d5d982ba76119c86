//! The mission runner: one mission from start to end, on a thread of its own (the arms and
//! the camera block; the link's calls are awaited on the runtime's handle).
//!
//! In: a [`Mission`], the [`Crew`] (link, perception, planner, arms, frames). Out: setpoints
//! and commands through the link, ground-station progress (STATUSTEXT per phase, NAMED_VALUE
//! counters, `IN_PROGRESS` acks with `progress`), notes for a display, and the
//! [`MissionReport`].
//!
//! Phases: take off when landed (or take over when already flying in GUIDED/OFFBOARD); per
//! station transit (arms stowed), then look, choose, harvest, look again. A look takes the
//! first frame captured after it asked, pairs it with the vehicle pose at its capture,
//! perceives and fixes every fruit in local NED, matched to the fruits already seen there
//! (`tracks`). The choice is planned from where the vehicle holds (its hold point, level), not
//! from the pose a gust had pushed it to at the capture: the closest fruit the planner can
//! harvest from there is harvested; when none can be, the hold point moves (arms stowed) by
//! the planner's suggested displacement for the closest one, bounded by the mission's and
//! the operator's step limits and never nearer the canopy face than `canopy_clearance_m`,
//! and the vehicle settles and looks again. A fruit whose stem no look has seen is first
//! brought, once, where the camera sees its stem too ([`crate::plan::Planner::stem_view`]),
//! and so is one that must be moved anyway; one in reach at an edge of the arms' reach is
//! first moved inside by the hover margin, once ([`crate::plan::Planner::centre`]): a gust
//! towards that edge would refuse the move in. A fruit is skipped, with the reason, when it
//! stays out of reach after `max_repositions` moves, when moving cannot help, when only a
//! move past the canopy limit reaches it, when its stem stays unseen (`require_seen_stem`),
//! or after `max_attempts` failed harvests. A harvest the sequence completed counts once the
//! next look no longer sees the fruit on the tree. Budgets (fruits per station and mission,
//! the operator's maximum, time, battery reserve) end a station or the mission; the mission's
//! end action follows. A stop of the link (operator abort, link loss, pilot takeover, low
//! battery) ends it at once: the arms stow, nothing more is sent.

use nalgebra::{UnitQuaternion, Vector3};
use serde::Serialize;
use std::time::Duration;

use crate::estimate::state::VehiclePose;
use crate::harvest::aloft::{Aloft, Stopped, Target};
use crate::harvest::guard::HoverGuard;
use crate::harvest::runner;
use crate::harvest::sequence::{Outcome, Sequence, SequenceConfig};
use crate::link::flavour::Flavour;
use crate::link::safety::StopReason;
use crate::link::LinkHandle;
use crate::mission::file::{EndAction, Mission, Station};
use crate::mission::frames::Frames;
use crate::mission::reposition::{bounded_step, fly_to, CanopyLimit, RepositionError};
use crate::mission::tracks::{assign, Match, Sighting, Track};
use crate::model::frames::Mounting;
use crate::model::robot::Joints;
use crate::perception::pipeline::Pipeline;
use crate::plan::Planner;
use crate::servo::arms::ArmActuator;
use crate::time::Timestamp;

/// A fruit in reach is moved inside first when the hover margin would move it this far (mm):
/// one step of [`crate::plan::Planner::centre`] at the default margin.
const CENTRE_MIN_MM: f64 = 10.0;
/// Looks per station before the runner moves on (a detector that keeps finding new fruit
/// must not hold the vehicle at one tree for ever).
pub const MAX_LOOKS: u32 = 40;
/// Farther than this from the station's look point (m), fruit out of view send the vehicle
/// back there to look again.
const RETURN_M: f64 = 0.1;
/// How long a look waits for a fresh frame (s).
const FRAME_TIMEOUT_S: f64 = 5.0;
/// Frames a look asks for before the mission gives up on the camera.
const FRAME_TRIES: u32 = 3;
/// A frame with depth on less than this share of its pixels is a camera fault: at the
/// arms' working distance the tree fills the view.
const MIN_DEPTH_SHARE: f64 = 0.01;
/// How long a look waits for telemetry covering the frame's capture (s).
const POSE_WAIT_S: f64 = 0.5;
/// Settling after a reposition or a harvest, before looking (s, beyond the travel).
const SETTLE_TIMEOUT_S: f64 = 15.0;
/// Take-off altitude reached within this (m).
const TAKEOFF_TOL_M: f64 = 0.15;
/// Risen this far above where it stood (m), the vehicle has taken off.
const CLIMBING_M: f64 = 0.3;
/// How long a refused take-off is given to show a climb (s): one that went through rises
/// [`CLIMBING_M`] within about a second.
const CLIMB_CONFIRM_S: f64 = 3.0;
/// How long take-off, landing and disarming may take (s).
const CLIMB_TIMEOUT_S: f64 = 40.0;

/// What the runner needs, borrowed for one mission.
pub struct Crew<'a, A: ArmActuator, F: Frames> {
    /// The flight-controller link.
    pub link: &'a LinkHandle,
    /// The runtime the link runs on (the runner blocks; it awaits the link's calls here).
    pub rt: &'a tokio::runtime::Handle,
    /// Perception.
    pub pipeline: &'a Pipeline,
    /// The bimanual planner.
    pub planner: &'a Planner<'a>,
    /// The arm-to-body mounting.
    pub mounting: &'a Mounting,
    /// Both arms' stowed joints (gripper, fixer).
    pub homes: [Joints; 2],
    /// The harvest sequence's settings.
    pub sequence: SequenceConfig,
    /// The arms.
    pub arms: &'a mut A,
    /// The camera.
    pub frames: &'a mut F,
}

/// How a mission ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "result", content = "why", rename_all = "snake_case")]
pub enum MissionEnd {
    /// Every station done (or the fruit budget reached) and the end action carried out.
    Completed,
    /// It could not go on (reason); the arms were stowed.
    Failed(String),
    /// The operator aborted it.
    Cancelled(String),
}

/// What became of one fruit.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "outcome", content = "why", rename_all = "snake_case")]
pub enum FruitOutcome {
    /// Harvested (the sequence completed and the next look no longer saw it).
    Harvested,
    /// Given up on, and why.
    Skipped(String),
    /// Not finished when the station or the mission ended, and why.
    Left(String),
}

/// One harvest attempt.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Attempt {
    /// Target chosen (s from the mission's start).
    pub chosen_s: f64,
    /// Arms home again (s from the mission's start).
    pub home_s: f64,
    /// The sequence's outcome, in words.
    pub sequence: String,
    /// Where the fruit's centre was believed to be when it was chosen (local NED, m).
    pub fruit_ned_m: [f64; 3],
    /// The fixer's grasp point aimed at (local NED, m): on the seen stem, else from the shape.
    pub grasp_ned_m: [f64; 3],
    /// Where the vehicle held when it was chosen (local NED, m): where the last look was from.
    pub vehicle_ned_m: [f64; 3],
}

/// One fruit as the companion saw and handled it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FruitRecord {
    /// Number within the mission (1-based, in order of first sight).
    pub id: u32,
    /// Station index (0-based).
    pub station: usize,
    /// Where it was last seen (local NED, m).
    pub ned_m: [f64; 3],
    /// First seen (s from the mission's start).
    pub seen_s: f64,
    /// Its stem was seen (else the fixer aims by the paper's rule).
    pub stem_seen: bool,
    /// The vehicle moved to bring its stem into the camera's view (once at most).
    pub stem_look: bool,
    /// The vehicle moved to bring it, in reach at an edge, inside the arms' reach by the
    /// hover margin (once at most).
    pub centred: bool,
    /// Reposition moves made towards it (the stem look not counted).
    pub repositions: u32,
    /// Harvest attempts.
    pub attempts: Vec<Attempt>,
    /// What became of it.
    pub outcome: FruitOutcome,
}

/// A phase with its times.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PhaseRecord {
    /// The phase.
    pub phase: &'static str,
    /// Station index, where there is one.
    pub station: Option<usize>,
    /// Start and end (s from the mission's start).
    pub start_s: f64,
    /// End (s from the mission's start).
    pub end_s: f64,
}

/// The mission as the companion ran it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MissionReport {
    /// The mission's name.
    pub mission: String,
    /// How it ended.
    pub end: MissionEnd,
    /// Distinct fruits seen.
    pub seen: u32,
    /// Fruits attempted at least once.
    pub attempted: u32,
    /// Fruits harvested (as the companion judges: the sequence completed and it is gone).
    pub harvested: u32,
    /// Every fruit seen.
    pub fruits: Vec<FruitRecord>,
    /// Every phase, in order.
    pub phases: Vec<PhaseRecord>,
    /// Perception time per look (frame in -> poses out, ms).
    pub perception_ms: Vec<f64>,
    /// Start to end (s).
    pub duration_s: f64,
}

impl MissionReport {
    /// A report of mission `name` with nothing done yet, ending as `end` says.
    pub fn new(name: &str, end: MissionEnd) -> Self {
        Self {
            mission: name.to_string(),
            end,
            seen: 0,
            attempted: 0,
            harvested: 0,
            fruits: Vec::new(),
            phases: Vec::new(),
            perception_ms: Vec::new(),
            duration_s: 0.0,
        }
    }
}

/// A line for a display: the time (s from the start), the phase and what happened.
#[derive(Debug, Clone, PartialEq)]
pub struct Note {
    /// Seconds from the mission's start.
    pub t_s: f64,
    /// The phase.
    pub phase: &'static str,
    /// What happened.
    pub text: String,
}

/// Why the mission stops early.
enum Stop {
    /// The link's stop rule fired: nothing more may be commanded.
    Safety(StopReason, String),
    /// It cannot go on; the arms are stowed, the vehicle is told to hold.
    Failed(String),
    /// A mission budget (time, battery reserve) is spent: the end action follows.
    Budget(String),
}

/// Runs `mission` with `crew`; `max_fruits` is the operator's limit (0 = none). `note` gets
/// one line per step. Every safety stop counted after `stops_seen` (the link's count read
/// before the start was acknowledged) ends it: an abort pressed the moment the ground station
/// heard "started" is not lost while the mission sets up.
pub fn fly<A: ArmActuator, F: Frames>(
    crew: Crew<'_, A, F>,
    mission: &Mission,
    max_fruits: u32,
    stops_seen: u64,
    note: &mut dyn FnMut(&Note),
) -> MissionReport {
    let start = crew.link.now();
    let mut run = Run {
        stops_seen,
        crew,
        mission,
        start,
        max_fruits,
        note,
        report: MissionReport::new(&mission.name, MissionEnd::Completed),
        phase: ("start", None, 0.0),
        hold_ned: Vector3::zeros(),
        heading: 0.0,
        stations_done: 0,
        station: None,
    };
    let end = match run.go() {
        Ok(()) => MissionEnd::Completed,
        Err(Stop::Safety(StopReason::Abort, why)) => MissionEnd::Cancelled(why),
        Err(Stop::Safety(_, why)) => MissionEnd::Failed(why),
        Err(Stop::Failed(why)) => {
            run.hold();
            MissionEnd::Failed(why)
        }
        Err(Stop::Budget(why)) => match run.end_action() {
            Ok(()) => MissionEnd::Failed(why),
            Err(Stop::Safety(_, w) | Stop::Failed(w) | Stop::Budget(w)) => {
                MissionEnd::Failed(format!("{why}; then {w}"))
            }
        },
    };
    run.close_phase();
    let why = match &end {
        MissionEnd::Completed => "the mission ended".to_string(),
        MissionEnd::Failed(w) | MissionEnd::Cancelled(w) => w.clone(),
    };
    for f in &mut run.report.fruits {
        if matches!(f.outcome, FruitOutcome::Left(ref w) if w.is_empty()) {
            f.outcome = FruitOutcome::Left(why.clone());
        }
    }
    run.report.end = end;
    run.report.duration_s = run.elapsed();
    run.report
}

struct Run<'a, 'n, A: ArmActuator, F: Frames> {
    crew: Crew<'a, A, F>,
    mission: &'a Mission,
    start: Timestamp,
    max_fruits: u32,
    note: &'n mut dyn FnMut(&Note),
    report: MissionReport,
    stops_seen: u64,
    /// The phase in progress: name, station, start (s).
    phase: (&'static str, Option<usize>, f64),
    /// Where the vehicle is held (NED, m) and facing (rad).
    hold_ned: Vector3<f64>,
    heading: f64,
    stations_done: usize,
    /// The station flown to last.
    station: Option<usize>,
}

impl<A: ArmActuator, F: Frames> Run<'_, '_, A, F> {
    fn elapsed(&self) -> f64 {
        self.crew.link.now().secs_since(self.start)
    }

    fn say(&mut self, text: String) {
        let link = self.crew.link;
        // The ground station may miss a line (the link may be down); the note keeps it.
        let _ = link.status_text(
            mavlink::dialects::ardupilotmega::MavSeverity::MAV_SEVERITY_INFO,
            &format!("AvoHarvest: {text}"),
        );
        tracing::info!("mission: {text}");
        let note = Note {
            t_s: self.elapsed(),
            phase: self.phase.0,
            text,
        };
        (self.note)(&note);
    }

    fn close_phase(&mut self) {
        let end_s = self.elapsed();
        let (phase, station, start_s) = self.phase;
        self.report.phases.push(PhaseRecord {
            phase,
            station,
            start_s,
            end_s,
        });
    }

    /// Enters `phase` (closing the previous one), tells the ground station the progress.
    fn enter(&mut self, phase: &'static str, station: Option<usize>) {
        if self.phase.0 != phase || self.phase.1 != station {
            self.close_phase();
            self.phase = (phase, station, self.elapsed());
        }
        self.progress();
    }

    fn progress(&self) {
        let n = self.mission.stations.len().max(1) as f64;
        let here = match self.phase.0 {
            "transit" => 0.1,
            "look" | "reposition" | "harvest" => 0.5,
            _ => 0.0,
        };
        let pct = (100.0 * (self.stations_done as f64 + here) / n).clamp(0.0, 99.0);
        let _ = self.crew.link.operator_progress(pct as u8);
    }

    fn counters(&self) {
        let link = self.crew.link;
        let r = &self.report;
        // Counters are telemetry; a lost one is replaced by the next.
        let _ = link.named_int("AVO_SEEN", r.seen as i32);
        let _ = link.named_int("AVO_TRIED", r.attempted as i32);
        let _ = link.named_int("AVO_HARV", r.harvested as i32);
    }

    /// The link's stop rule, if it fired since the mission started.
    fn check_safety(&self) -> Result<(), Stop> {
        let s = self.crew.link.safety();
        if s.stopped_since(self.stops_seen) {
            let (reason, why) = s
                .last_stop
                .map_or((StopReason::Abort, "link stop".to_string()), |st| {
                    (st.reason.clone(), st.reason.to_string())
                });
            return Err(Stop::Safety(reason, why));
        }
        Ok(())
    }

    fn check_budgets(&self) -> Result<(), Stop> {
        self.check_safety()?;
        let l = &self.mission.limits;
        if self.elapsed() > l.time_budget_s {
            return Err(Stop::Budget(format!(
                "the time budget of {:.0} s is spent",
                l.time_budget_s
            )));
        }
        let battery = self.crew.link.status().battery_percent;
        if battery >= 0 && f64::from(battery) <= l.battery_reserve_pct {
            return Err(Stop::Budget(format!(
                "battery {battery}% reached the mission's reserve of {:.0}%",
                l.battery_reserve_pct
            )));
        }
        Ok(())
    }

    /// The fruit budget left for the mission (operator's and mission's), `u32::MAX` if none.
    fn mission_fruits_left(&self) -> u32 {
        let cap = |n: u32| if n == 0 { u32::MAX } else { n };
        let limit = cap(self.mission.max_fruits).min(cap(self.max_fruits));
        limit.saturating_sub(self.report.harvested)
    }

    fn link_call<T>(
        &self,
        what: &str,
        f: impl std::future::Future<Output = Result<T, crate::link::LinkError>>,
    ) -> Result<T, Stop> {
        self.crew.rt.block_on(f).map_err(|e| {
            self.check_safety()
                .err()
                .unwrap_or_else(|| Stop::Failed(format!("{what}: {e}")))
        })
    }

    fn wait_until(&self, what: &str, timeout_s: f64, done: impl Fn() -> bool) -> Result<(), Stop> {
        let t0 = self.crew.link.now();
        while !done() {
            self.check_safety()?;
            if self.crew.link.now().secs_since(t0) > timeout_s {
                return Err(Stop::Failed(format!("{what}: not within {timeout_s:.0} s")));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        Ok(())
    }

    /// The pose the vehicle holds: its hold point, level, at its heading (the wind tilts and
    /// pushes it about that pose).
    fn held(&self) -> VehiclePose {
        VehiclePose {
            attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, self.heading),
            ned_m: self.hold_ned,
        }
    }

    fn yaw_now(&self) -> f64 {
        let link = self.crew.link;
        link.pose_at(link.now())
            .map(|p| p.attitude.euler_angles().2)
            .unwrap_or(self.heading)
    }

    fn go(&mut self) -> Result<(), Stop> {
        self.enter("start", None);
        self.say(format!(
            "mission '{}': {} station(s)",
            self.mission.name,
            self.mission.stations.len()
        ));
        self.take_off_or_over()?;
        let stations = self.mission.stations.clone();
        for (i, st) in stations.iter().enumerate() {
            if self.mission_fruits_left() == 0 {
                self.say("fruit budget reached".into());
                break;
            }
            self.check_budgets()?;
            self.transit(i, st)?;
            self.work(i, st)?;
            self.stations_done += 1;
        }
        self.end_action()
    }

    fn take_off_or_over(&mut self) -> Result<(), Stop> {
        let link = self.crew.link;
        let status = link.status();
        let flavour = status
            .flavour
            .ok_or_else(|| Stop::Failed("no autopilot on the link".into()))?;
        self.check_budgets()?;
        if !status.armed {
            let altitude = self
                .mission
                .stations
                .first()
                .map_or(self.mission.limits.min_altitude_m, |s| s.altitude_m);
            self.enter("takeoff", None);
            self.say(format!("landed: taking off to {altitude:.1} m"));
            self.link_call("mode", link.set_mode(flavour.offboard_mode()))?;
            self.link_call("arming", link.arm())?;
            let ground_z = link.latest_position().map(|p| p.ned_m.z);
            if let Err(stop) = self.link_call("take-off", link.takeoff(altitude as f32)) {
                // A take-off whose ACK was lost is sent again, and an autopilot already
                // climbing refuses the repeat (ArduCopter's user take-off fails once the
                // vehicle flies): the climb, not the last answer, says whether it took off.
                let climbing = || {
                    ground_z
                        .zip(link.latest_position())
                        .is_some_and(|(z0, p)| p.ned_m.z < z0 - CLIMBING_M)
                };
                if matches!(stop, Stop::Safety(..)) {
                    return Err(stop);
                }
                match self.wait_until("a climb", CLIMB_CONFIRM_S, climbing) {
                    Ok(()) => self.say(
                        "take-off: the repeated command was refused, but the vehicle is climbing"
                            .into(),
                    ),
                    Err(Stop::Failed(_)) => return Err(stop),
                    Err(other) => return Err(other),
                }
            }
            self.wait_until("take-off altitude", CLIMB_TIMEOUT_S, || {
                link.latest_position()
                    .is_some_and(|p| p.ned_m.z < -(altitude - TAKEOFF_TOL_M))
            })?;
        } else if !flavour.is_offboard(status.custom_mode) {
            return Err(Stop::Failed(format!(
                "flying in {}: switch to {} to let the companion take over",
                flavour.mode_name(status.custom_mode),
                flavour.mode_name(flavour.offboard_mode())
            )));
        }
        let here = link
            .latest_position()
            .ok_or_else(|| Stop::Failed("no position estimate".into()))?
            .ned_m;
        self.heading = self.yaw_now();
        self.link_call(
            "taking control",
            link.take_control(here, self.heading as f32),
        )?;
        self.hold_ned = here;
        self.say(format!(
            "in control at ({:.1}, {:.1}, {:.1}) m",
            here.x, here.y, here.z
        ));
        Ok(())
    }

    /// Flies to `target` facing `heading` (arms stowed) and waits until settled.
    fn move_to(&mut self, target: Vector3<f64>, heading: f64) -> Result<(), Stop> {
        let link = self.crew.link;
        let dist = link
            .latest_position()
            .map_or(0.0, |p| (target - p.ned_m).norm());
        let timeout = SETTLE_TIMEOUT_S + 2.0 * dist;
        match self
            .crew
            .rt
            .block_on(fly_to(link, target, heading as f32, timeout))
        {
            Ok(_) => {
                self.hold_ned = target;
                self.heading = heading;
                Ok(())
            }
            Err(RepositionError::ControlLost) => Err(self
                .check_safety()
                .err()
                .unwrap_or_else(|| Stop::Failed("control lost".into()))),
            Err(e) => Err(self
                .check_safety()
                .err()
                .unwrap_or(Stop::Failed(e.to_string()))),
        }
    }

    fn transit(&mut self, i: usize, st: &Station) -> Result<(), Stop> {
        self.enter("transit", Some(i));
        self.station = Some(i);
        let target = st.hover_ned_m();
        self.say(format!(
            "station {} '{}': flying to ({:.1}, {:.1}, {:.1}) m, heading {:.0} deg",
            i + 1,
            st.name,
            target.x,
            target.y,
            target.z,
            st.heading_deg
        ));
        self.move_to(target, st.heading_rad())
    }

    /// Looks, harvests, repositions at station `i` until nothing is left to do there.
    fn work(&mut self, i: usize, st: &Station) -> Result<(), Stop> {
        let mut tracks: Vec<Track> = Vec::new();
        let mut harvested_here = 0u32;
        let station_cap = if st.max_fruits == 0 {
            u32::MAX
        } else {
            st.max_fruits
        };
        let mut looks = 0;
        // Why the station's work ended, for the fruit it leaves.
        let mut ended = String::new();
        let result = loop {
            if let Err(s) = self.check_budgets() {
                break Err(s);
            }
            if looks >= MAX_LOOKS {
                ended = format!("the station's {MAX_LOOKS} looks were spent first");
                self.say(format!("station {}: {MAX_LOOKS} looks, moving on", i + 1));
                break Ok(());
            }
            looks += 1;
            self.enter("look", Some(i));
            if let Err(s) = self.look(i, &mut tracks, &mut harvested_here) {
                break Err(s);
            }
            // After the look: it confirms (or not) the last harvest before the budget counts it.
            if harvested_here >= station_cap || self.mission_fruits_left() == 0 {
                ended = "the fruit budget was reached first".into();
                self.say(format!("station {}: fruit budget reached", i + 1));
                break Ok(());
            }
            // Planned from where the vehicle holds, not from the pose a gust had pushed it to
            // when the frame was taken: a reposition is a move of the hold point, and a fruit
            // the arms reach only from a gust's far side would be refused once the vehicle
            // comes back.
            let held = self.held();
            match self.next_step(&mut tracks, &held, st) {
                Some(step) => {
                    if let Err(s) = self.carry_out(i, step, &mut tracks, &held, &mut harvested_here)
                    {
                        break Err(s);
                    }
                }
                None => {
                    ended = "not seen in the station's last look".into();
                    self.say(format!("station {}: nothing left to harvest", i + 1));
                    break Ok(());
                }
            }
        };
        // A fruit the sequence completed is counted once a look no longer sees it; only a
        // station ended by a stop has no look after its last harvest: its completion counts.
        for t in tracks.iter().filter(|t| !t.done) {
            let rec = &mut self.report.fruits[t.rec];
            if t.believed_harvested {
                rec.outcome = FruitOutcome::Harvested;
            } else if result.is_ok() {
                rec.outcome = FruitOutcome::Left(ended.clone());
            }
        }
        result
    }

    /// One look: a fresh frame, its pose, perception; sightings matched to `tracks`.
    fn look(
        &mut self,
        station: usize,
        tracks: &mut Vec<Track>,
        harvested_here: &mut u32,
    ) -> Result<(), Stop> {
        let link = self.crew.link;
        let asked = link.now();
        // A late or broken frame is tried again (the stream reconnects) before the mission
        // gives up on the camera.
        let mut tries = 0;
        let frame = loop {
            tries += 1;
            let got = self
                .crew
                .frames
                .fresh(asked, Duration::from_secs_f64(FRAME_TIMEOUT_S))
                .map_err(|e| e.to_string())
                .and_then(|f| match f.valid_depth_share() {
                    // A depth sensor that stopped seeing would otherwise look like a tree
                    // without fruit.
                    share if share < MIN_DEPTH_SHARE => Err(format!(
                        "frame {} has depth on {:.1} % of its pixels (the depth sensor is not \
                         seeing)",
                        f.seq,
                        share * 100.0
                    )),
                    _ => Ok(f),
                });
            match got {
                Ok(f) => break f,
                Err(e) if tries < FRAME_TRIES => {
                    self.check_safety()?;
                    self.say(format!("camera: {e}; looking again"));
                }
                Err(e) => {
                    return Err(Stop::Failed(format!("camera: {e} ({tries} tries)")));
                }
            }
        };
        let mut pose = link.pose_at(frame.capture);
        let t0 = link.now();
        while pose.is_err() && link.now().secs_since(t0) < POSE_WAIT_S {
            std::thread::sleep(Duration::from_millis(20));
            pose = link.pose_at(frame.capture);
        }
        let pose = pose.map_err(|e| Stop::Failed(format!("no vehicle pose at the frame: {e}")))?;
        let up = self.crew.planner.up_arm(&pose.attitude);
        let perceived = self
            .crew
            .pipeline
            .run_up(&frame, &up)
            .map_err(|e| Stop::Failed(format!("perception: {e}")))?;
        self.report.perception_ms.push(perceived.timing.total);
        for t in tracks.iter_mut() {
            t.in_view = false;
        }
        let mount = self.crew.mounting;
        let sightings: Vec<Sighting> = perceived
            .located
            .fruits
            .iter()
            .map(|f| Sighting {
                ned: mount.to_ned(&pose, &f.position_arm_m),
                peduncle_ned: mount.to_ned(&pose, &f.grasp_arm_m()),
                stem_seen: f.peduncle_arm_m.is_some(),
                partial: f.partly_hidden(),
                size_mm: f.longest_mm(),
            })
            .collect();
        let seen_s = self.elapsed();
        let mut new = 0;
        for (seen, m) in sightings.iter().zip(assign(tracks, &sightings)) {
            match m {
                Match::Track(k) => {
                    let t = &mut tracks[k];
                    if t.sighted(seen) {
                        let rec = &mut self.report.fruits[t.rec];
                        rec.ned_m = t.ned.coords.into();
                        rec.stem_seen = t.stem_seen;
                    }
                }
                Match::New => {
                    new += 1;
                    self.report.seen += 1;
                    self.report.fruits.push(FruitRecord {
                        id: self.report.seen,
                        station,
                        ned_m: seen.ned.coords.into(),
                        seen_s,
                        stem_seen: seen.stem_seen,
                        stem_look: false,
                        centred: false,
                        repositions: 0,
                        attempts: Vec::new(),
                        outcome: FruitOutcome::Left(String::new()),
                    });
                    tracks.push(Track::new(self.report.fruits.len() - 1, seen));
                }
            }
        }
        // Completed harvests: gone from the tree, or still there (the attempt failed).
        let mut gone = 0;
        for t in tracks.iter_mut().filter(|t| t.believed_harvested) {
            t.believed_harvested = false;
            let rec = &mut self.report.fruits[t.rec];
            if t.in_view {
                rec.outcome = FruitOutcome::Left(String::new());
                if let Some(a) = rec.attempts.last_mut() {
                    a.sequence.push_str("; still on the tree at the next look");
                }
                self.report.harvested = self.report.harvested.saturating_sub(1);
                *harvested_here = harvested_here.saturating_sub(1);
                if rec.attempts.len() as u32 >= self.mission.limits.max_attempts {
                    t.done = true;
                    rec.outcome = FruitOutcome::Skipped(format!(
                        "still on the tree after {} attempts",
                        rec.attempts.len()
                    ));
                }
            } else {
                t.done = true;
                rec.outcome = FruitOutcome::Harvested;
                gone += 1;
            }
        }
        self.counters();
        self.say(format!(
            "look: {} fruit located ({new} new{}), perception {:.0} ms",
            perceived.located.fruits.len(),
            if gone > 0 {
                format!(", {gone} harvested fruit gone")
            } else {
                String::new()
            },
            perceived.timing.total
        ));
        Ok(())
    }

    /// Skips fruit `t` for good: its record says `why`, the ground station hears `short`.
    fn skip(&mut self, t: &mut Track, why: String, short: &str) {
        t.done = true;
        let rec = &mut self.report.fruits[t.rec];
        rec.outcome = FruitOutcome::Skipped(why);
        let id = rec.id;
        self.say(format!("fruit {id} skipped: {short}"));
    }

    /// Whether the fruit of `t` plans from the `held` pose moved by `body` (m, its axes).
    fn plans_from(&self, held: &VehiclePose, body: &Vector3<f64>, t: &Track) -> bool {
        let there = VehiclePose {
            ned_m: held.ned_m + held.attitude * body,
            ..*held
        };
        let m = self.crew.mounting;
        let fruit_mm = m.to_arm(&there, &t.ned) * 1000.0;
        let ped_mm = m.to_arm(&there, &t.peduncle_ned) * 1000.0;
        let homes = self.crew.homes;
        (self.crew.planner)
            .plan_grasp(&fruit_mm, &ped_mm, &there.attitude, homes)
            .is_ok()
    }

    /// How near station `st`'s canopy this mission lets the vehicle.
    fn canopy(&self, st: &Station) -> CanopyLimit {
        CanopyLimit {
            face_ne: st.tree_ne_m,
            heading_rad: st.heading_rad(),
            clearance_m: self.mission.limits.canopy_clearance_m,
        }
    }

    /// What to do next at station `st`, planned at the vehicle's `held` pose: harvest the
    /// closest fruit the planner can reach, or move towards the closest one, never past the
    /// canopy limit; `None` when nothing is left.
    fn next_step(
        &mut self,
        tracks: &mut [Track],
        held: &VehiclePose,
        st: &Station,
    ) -> Option<StepChoice> {
        let mount = self.crew.mounting;
        let planner = self.crew.planner;
        let canopy = self.canopy(st);
        let clearance = canopy.clearance_m;
        // A move of `body` (m, the held pose's axes) within the canopy limit, and how far past
        // the limit the asked one went (m).
        let within = |body: &Vector3<f64>| {
            let (to, past) = canopy.bound(&held.ned_m, &(held.ned_m + held.attitude * body));
            (held.attitude.inverse() * (to - held.ned_m), past)
        };
        let mut order: Vec<usize> = (0..tracks.len())
            .filter(|&k| tracks[k].in_view && !tracks[k].done)
            .collect();
        order.sort_by(|&a, &b| {
            let d = |k: usize| mount.to_arm(held, &tracks[k].ned).coords.norm();
            d(a).total_cmp(&d(b))
        });
        let camera = &self.crew.pipeline.camera;
        let mut reposition = None;
        let fruit_max_mm = planner.robot().fruit_max_mm;
        for k in order {
            if tracks[k].size_mm > fruit_max_mm {
                // Side-on, the fruit passes through the iris lengthwise: a longer one is
                // squeezed, not engulfed (README, SITL arm and fruit physics).
                let size = tracks[k].size_mm;
                let why = format!(
                    "too long for the iris: {size:.0} mm as measured, over arms.fruit_max_mm \
                     ({fruit_max_mm:.0} mm)"
                );
                self.skip(
                    &mut tracks[k],
                    why,
                    &format!("too long for the iris ({size:.0} mm)"),
                );
                continue;
            }
            let fruit_mm = mount.to_arm(held, &tracks[k].ned) * 1000.0;
            let ped_mm = mount.to_arm(held, &tracks[k].peduncle_ned) * 1000.0;
            let unseen = !tracks[k].stem_seen;
            // Brought where its stem is in view, the stem can be seen (on 78 % of fruit,
            // README Peduncle): the fruit's shape alone misses the jaw about half the time.
            let see_stem = || {
                planner
                    .stem_view(&fruit_mm, &ped_mm, &held.attitude, self.crew.homes, camera)
                    .filter(|p| within(&p.unbounded_body_m).1 == 0.0)
            };
            match planner.plan_grasp(&fruit_mm, &ped_mm, &held.attitude, self.crew.homes) {
                Ok(plan) => {
                    // Once at most: from there the stem may still not be found.
                    if unseen && !tracks[k].stem_looked {
                        if let Some(p) = see_stem() {
                            tracks[k].stem_looked = true;
                            return Some(StepChoice::SeeStem(k, p.body_m));
                        }
                    }
                    if unseen && self.mission.limits.require_seen_stem {
                        let why = if tracks[k].stem_looked {
                            "stem not seen, also from where it should be in view"
                        } else {
                            "stem not seen, and no place in reach shows it"
                        };
                        let full = format!(
                            "{why} (limits.require_seen_stem: the fixer would aim at a \
                             point from the fruit's shape)"
                        );
                        self.skip(&mut tracks[k], full, why);
                        continue;
                    }
                    // Once: at an edge of the arms' reach, moved inside by the hover margin
                    // first, or a gust towards that edge refuses the move in.
                    if !tracks[k].centred {
                        tracks[k].centred = true;
                        let stem = ped_mm - fruit_mm;
                        let to = planner.centre(
                            &fruit_mm,
                            &ped_mm,
                            &held.attitude,
                            self.crew.homes,
                            |c| {
                                camera.sees_arm_point(&(c / 1000.0))
                                    && camera.sees_arm_point(&((c + stem) / 1000.0))
                            },
                        );
                        let p = planner.placement(&fruit_mm, to);
                        // Short of the canopy limit only: the fruit plans from here anyway.
                        if (to - fruit_mm).norm() >= CENTRE_MIN_MM
                            && within(&p.unbounded_body_m).1 == 0.0
                        {
                            return Some(StepChoice::Centre(k, p.body_m));
                        }
                    }
                    return Some(StepChoice::Harvest(k, Box::new(plan)));
                }
                Err(nf) => {
                    let rec = &mut self.report.fruits[tracks[k].rec];
                    let helps = nf.reposition_body_m.norm() > 1e-3;
                    if !helps {
                        tracks[k].done = true;
                        rec.outcome = FruitOutcome::Skipped(format!(
                            "out of reach, moving cannot help: {}",
                            nf.reason
                        ));
                    } else if rec.repositions >= self.mission.limits.max_repositions {
                        tracks[k].done = true;
                        rec.outcome = FruitOutcome::Skipped(format!(
                            "still out of reach after {} repositions: {}",
                            rec.repositions, nf.reason
                        ));
                    } else if reposition.is_none() {
                        // Moving anyway: to where the stem is in view too, if the arms reach
                        // the fruit there.
                        let stem_place = unseen.then(see_stem).flatten();
                        let (short, past) = within(&nf.reposition_unbounded_body_m);
                        let body = match stem_place {
                            Some(p) => p.body_m,
                            None if past == 0.0 => nf.reposition_body_m,
                            // Drawn back to the limit, the place may still do.
                            None if self.plans_from(held, &short, &tracks[k]) => short,
                            None => {
                                let why = format!(
                                    "too deep in the canopy: reaching it takes the vehicle \
                                     {past:.2} m nearer the canopy face than \
                                     limits.canopy_clearance_m ({clearance} m) lets it"
                                );
                                self.skip(&mut tracks[k], why, "too deep in the canopy");
                                continue;
                            }
                        };
                        reposition = Some(StepChoice::Reposition(k, body));
                    }
                }
            }
        }
        // Fruit seen from the station's look point but out of view from here (the camera's
        // field narrows as the vehicle closes in): look again from there.
        let pending = tracks.iter().any(|t| !t.done && !t.in_view);
        let away = (self.hold_ned - st.hover_ned_m()).norm() > RETURN_M;
        reposition.or((pending && away).then_some(StepChoice::Return))
    }

    fn carry_out(
        &mut self,
        station: usize,
        step: StepChoice,
        tracks: &mut [Track],
        held: &VehiclePose,
        harvested_here: &mut u32,
    ) -> Result<(), Stop> {
        match step {
            StepChoice::Reposition(k, body)
            | StepChoice::SeeStem(k, body)
            | StepChoice::Centre(k, body) => {
                self.enter("reposition", Some(station));
                let rec = &mut self.report.fruits[tracks[k].rec];
                let (why, what) = match step {
                    StepChoice::SeeStem(..) => {
                        rec.stem_look = true;
                        (
                            format!("fruit {} stem out of view", rec.id),
                            "to see it".to_string(),
                        )
                    }
                    StepChoice::Centre(..) => {
                        rec.centred = true;
                        (
                            format!("fruit {} at the edge of reach", rec.id),
                            "to centre it".to_string(),
                        )
                    }
                    _ => {
                        rec.repositions += 1;
                        (
                            format!("fruit {} out of reach", rec.id),
                            format!("move {}", rec.repositions),
                        )
                    }
                };
                // `held` is level: the move is along its heading's axes, from its hold point.
                let limit = self
                    .mission
                    .limits
                    .max_step_m
                    .min(self.crew.link.param("AVO_STEP_MAX"));
                let step = bounded_step(held.attitude * body, limit);
                // Never below the mission's floor, never past the canopy limit (the choice
                // kept within it already; this is where every move goes through).
                let mut target = self.hold_ned + step;
                target.z = target.z.min(-self.mission.limits.min_altitude_m);
                let (target, _) = self
                    .canopy(&self.mission.stations[station])
                    .bound(&self.hold_ned, &target);
                let step = target - self.hold_ned;
                self.say(format!(
                    "{why}: moving ({:.2}, {:.2}, {:.2}) m, arms stowed ({what})",
                    step.x, step.y, step.z
                ));
                self.move_to(target, self.heading)
            }
            StepChoice::Harvest(k, plan) => self.harvest(station, k, *plan, tracks, harvested_here),
            StepChoice::Return => {
                self.enter("reposition", Some(station));
                let look_point = self.mission.stations[station].hover_ned_m();
                self.say("fruit seen before are out of view: back to the look point".into());
                self.move_to(look_point, self.heading)
            }
        }
    }

    fn harvest(
        &mut self,
        station: usize,
        k: usize,
        plan: crate::plan::BimanualPlan,
        tracks: &mut [Track],
        harvested_here: &mut u32,
    ) -> Result<(), Stop> {
        self.enter("harvest", Some(station));
        let link = self.crew.link;
        let rec_i = tracks[k].rec;
        let first = self.report.fruits[rec_i].attempts.is_empty();
        if first {
            self.report.attempted += 1;
            self.counters();
        }
        let chosen = link.now();
        let chosen_s = self.elapsed();
        let id = self.report.fruits[rec_i].id;
        let attempt = self.report.fruits[rec_i].attempts.len() + 1;
        self.say(format!("harvesting fruit {id} (attempt {attempt})"));
        let mut seq = match Sequence::new(plan, self.crew.sequence.clone(), chosen) {
            Ok(s) => s,
            Err(e) => return Err(Stop::Failed(format!("harvest sequence: {e}"))),
        };
        let tol = self
            .mission
            .limits
            .hover_tolerance_m
            .min(link.param("AVO_HOVER_TOL"));
        let mut aloft = Aloft::new(
            link,
            self.crew.planner,
            self.crew.mounting,
            Target {
                fruit_ned: tracks[k].ned,
                peduncle_ned: tracks[k].peduncle_ned,
            },
            HoverGuard::new(self.hold_ned, tol),
            self.stops_seen,
        );
        let clock = link.clock().clone();
        let outcome = runner::run(&mut seq, self.crew.arms, clock.as_ref(), &mut aloft);
        let stopped = aloft.stopped().cloned();
        // When the arms could not stow, why (a stalled or silent servo) is what the operator
        // must read.
        let stow = |stowed: bool| match seq.stow_failure() {
            Some(why) if !stowed => format!("stowed: false, stowing failed: {why}"),
            _ => format!("stowed: {stowed}"),
        };
        let words = match &outcome {
            Outcome::Completed => "completed".to_string(),
            Outcome::Failed { why, stowed } => format!("failed ({why}); {}", stow(*stowed)),
            Outcome::Aborted { reason, stowed } => {
                format!("aborted ({reason}); {}", stow(*stowed))
            }
        };
        let home_s = self.elapsed();
        let rec = &mut self.report.fruits[rec_i];
        rec.attempts.push(Attempt {
            chosen_s,
            home_s,
            sequence: words.clone(),
            fruit_ned_m: tracks[k].ned.coords.into(),
            grasp_ned_m: tracks[k].peduncle_ned.coords.into(),
            vehicle_ned_m: self.hold_ned.into(),
        });
        self.say(format!(
            "fruit {id}: {words}, {:.1} s target to home",
            home_s - chosen_s
        ));
        let stowed = match &outcome {
            Outcome::Completed => true,
            Outcome::Failed { stowed, .. } | Outcome::Aborted { stowed, .. } => *stowed,
        };
        if let Some(Stopped::Link(_)) = stopped {
            self.check_safety()?;
        }
        if !stowed {
            return Err(Stop::Failed(format!(
                "the arms did not reach their stowed pose after fruit {id}: not flying on"
            )));
        }
        match outcome {
            Outcome::Completed => {
                // Counted for the mission and the station now; the next look takes it back
                // if the fruit is still on the tree.
                tracks[k].believed_harvested = true;
                self.report.harvested += 1;
                *harvested_here += 1;
                self.counters();
            }
            _ => {
                let rec = &mut self.report.fruits[rec_i];
                if rec.attempts.len() as u32 >= self.mission.limits.max_attempts {
                    tracks[k].done = true;
                    let n = rec.attempts.len();
                    rec.outcome =
                        FruitOutcome::Skipped(format!("{n} failed attempts, the last: {words}"));
                    self.say(format!("fruit {id} skipped after {n} attempts"));
                }
            }
        }
        // Back to the hold point and still before the next look (a drift may have
        // interrupted the harvest).
        let (hold, heading) = (self.hold_ned, self.heading);
        self.move_to(hold, heading)
    }

    fn end_action(&mut self) -> Result<(), Stop> {
        self.enter("end", None);
        let link = self.crew.link;
        // Clear of the canopy first: harvesting may have brought the vehicle in among it.
        if let Some(i) = self.station {
            let back = self.mission.stations[i].hover_ned_m();
            if (self.hold_ned - back).norm() > RETURN_M {
                self.say("backing away from the tree to the look point".into());
                self.move_to(back, self.heading)?;
            }
        }
        match self.mission.end {
            EndAction::Hold => {
                self.say("mission done: holding position".into());
                self.hold();
                Ok(())
            }
            EndAction::Land => {
                self.say("mission done: landing".into());
                let _ = link.release_control();
                self.link_call("landing", link.land())?;
                self.wait_until("touchdown and disarm", CLIMB_TIMEOUT_S * 2.0, || {
                    !link.status().armed
                })
            }
            EndAction::ReturnToLaunch => {
                self.say("mission done: returning to launch".into());
                let _ = link.release_control();
                self.link_call("return to launch", link.rtl())
            }
        }
    }

    /// Gives control back and has the autopilot hold position (its own hold mode: PX4 leaves
    /// OFFBOARD without setpoints, ArduPilot keeps the last GUIDED target either way).
    fn hold(&mut self) {
        let link = self.crew.link;
        let _ = link.release_control();
        if let Some(f) = link.status().flavour {
            if f != Flavour::ArduPilot {
                let _ = self.crew.rt.block_on(link.set_mode(f.hold_mode()));
            }
        }
    }
}

/// The next step at a station.
enum StepChoice {
    /// Harvest track `k` with this plan.
    Harvest(usize, Box<crate::plan::BimanualPlan>),
    /// Move towards track `k` by this displacement (body frame, m).
    Reposition(usize, Vector3<f64>),
    /// Move by this displacement (body frame, m) to where track `k`'s stem is in view, its
    /// fruit still in reach.
    SeeStem(usize, Vector3<f64>),
    /// Move by this displacement (body frame, m) that brings track `k`'s fruit, in reach at
    /// an edge, inside by the hover margin ([`crate::plan::Planner::centre`]).
    Centre(usize, Vector3<f64>),
    /// Back to the station's look point, where every fruit there was first seen.
    Return,
}
