//! The fault matrix (README, "Faults"): each row a whole mission against the simulated world,
//! as deployed, with one fault striking in the first harvest (`Fault::strikes_after_s`: the
//! arms out when the companion can know of it) or one condition on the whole flight. For each: the final answer the ground station gets and
//! a STATUSTEXT that says what happened, the arms stowed (time from the fault measured) and
//! standing still, no setpoint after the fault where the link's rules stop them, no safety
//! violation, and the companion's tlog complete and readable.
//!
//! Real time on two cores: the flights take turns, in a test binary of their own.

#[path = "support/flight.rs"]
mod flight;

use avoharvest::tlog::summary::summarise_file;
use avoharvest_sitl::arms::ABORT_GRACE_S;
use avoharvest_sitl::demo::{Conditions, DemoSummary, Fault, LOST_ACK};
use flight::{fly, Flight};

/// The arms stow within this of the moment the companion can know of a fault (s): the
/// sequence opens the hands and unwinds at servo speed, and the physics counts any motion
/// after it as a violation.
const STOW_WITHIN_S: f64 = ABORT_GRACE_S;

/// What a row expects of the flight.
struct Expect {
    /// The final COMMAND_ACK of the start.
    final_ack: &'static str,
    /// How the companion says the mission ended (a prefix).
    end: &'static str,
    /// Words of a STATUSTEXT the ground station must have received.
    said: &'static str,
    /// After a fault, the answer to the next start (`MAV_RESULT_IN_PROGRESS`: it started)
    /// and words of its reason.
    restart: (&'static str, &'static str),
}

/// A new start after the fault runs.
const ALLOWED: (&str, &str) = ("MAV_RESULT_IN_PROGRESS", "started");

/// Flies with `fault` (or `conditions`), checks what every row shares, and hands back the
/// flight for the row's own checks.
fn row(fault: Option<Fault>, conditions: Conditions, e: &Expect) -> Flight {
    let name = fault.map_or_else(|| format!("{conditions:?}"), |f| format!("{f:?}"));
    let name: String = name.chars().filter(char::is_ascii_alphanumeric).collect();
    let f = fly(fault, conditions, &name);
    let s = &f.summary;
    eprintln!(
        "{name}: final {}, {}; fault {:?}; harvested {}/{}; texts {:#?}",
        s.final_ack, s.mission_end, s.fault, s.fruits_harvested, s.fruits_attempted, s.ground_texts
    );
    // Over a lossy link the one final COMMAND_ACK is lost like any frame (MAVLink sends it
    // once: 20 % of the time at 20 % loss); the mission's end, below, is then what counts.
    if !(conditions.loss > 0.0 && s.final_ack == LOST_ACK) {
        assert_eq!(s.final_ack, e.final_ack);
    }
    assert!(s.mission_end.starts_with(e.end), "{}", s.mission_end);
    assert_eq!(s.safety_violations, 0, "{:?}", s.violations);
    // The companion's own log of its link: readable to the end, the mission's end in it.
    let logged_end = (!conditions.full_disk).then(|| {
        let log = summarise_file(&f.dir.join("companion.tlog")).expect("the tlog reads");
        assert_eq!(log.bytes_skipped, 0, "unreadable stretches in the tlog");
        log.mission_end
            .expect("the tlog lacks the mission's end")
            .how
    });
    // Over a lossy link a STATUSTEXT is lost like any frame (the summary is two frames, and
    // losing the first leaves its tail: 1 time in 5 at 20 % loss); the companion must still
    // have said it, which its own log of what it sent shows.
    let heard = s.ground_texts.iter().any(|t| t.contains(e.said));
    let lost = conditions.loss > 0.0 && logged_end.as_ref().is_some_and(|h| h.contains(e.said));
    assert!(
        heard || lost,
        "no STATUSTEXT with '{}': {:#?}",
        e.said,
        s.ground_texts
    );
    if let (Some(kind), Some(r)) = (fault, &s.fault) {
        if kind.stops_setpoints() {
            assert_eq!(r.setpoints_after, 0, "setpoints after the fault");
        }
        assert!(
            r.telemetry_back,
            "the companion's telemetry did not come back after the fault"
        );
        let (result, why) = r.restart.clone().expect("the next start was answered");
        assert_eq!(result, e.restart.0, "the next start: {why}");
        assert!(why.contains(e.restart.1), "the next start: {why}");
        // A start that is allowed is aborted at once: the abort must end it, however soon
        // after "started" it came.
        if result == "MAV_RESULT_IN_PROGRESS" {
            let ended = r.restart_ended_s;
            assert!(
                ended.is_some_and(|s| s < 10.0),
                "the mission started after the fault did not end on its abort: {ended:?}"
            );
        }
    }
    f
}

/// The camera fault struck with the arms out; the harvest under way went on without the
/// camera (it needs only the vehicle's pose) and the arms stowed at its end.
fn stowed_after_the_harvest(f: &Flight) {
    let r = f.summary.fault.as_ref().expect("the fault struck");
    assert!(r.time_to_stowed_s.is_some(), "the arms did not stow");
    assert_eq!(
        f.summary.fruits_attempted, 1,
        "a fruit attempted after the fault"
    );
}

/// The fault struck and the arms were stowed in time.
fn stowed_in_time(f: &Flight) -> f64 {
    let r = f.summary.fault.as_ref().expect("the fault struck");
    let stowed = r.time_to_stowed_s.expect("the arms stowed");
    let bound = r.fault.known_after_s(&f.v) + STOW_WITHIN_S;
    assert!(
        stowed <= bound,
        "stowed {stowed:.2} s after the fault (at most {bound:.2})"
    );
    stowed
}

fn done(f: Flight) {
    let _ = std::fs::remove_dir_all(f.dir);
}

fn strike(fault: Fault, e: &Expect) -> Flight {
    row(Some(fault), Conditions::default(), e)
}

#[test]
fn an_abort_from_the_ground_station_stows_the_arms_and_cancels() {
    let f = strike(
        Fault::Abort,
        &Expect {
            final_ack: "MAV_RESULT_CANCELLED",
            end: "Cancelled",
            said: "abort, arms stowing",
            restart: ALLOWED,
        },
    );
    stowed_in_time(&f);
    let r = f.summary.fault.as_ref().unwrap();
    assert_eq!(r.abort_ack.as_deref(), Some("MAV_RESULT_ACCEPTED"));
    done(f);
}

#[test]
fn a_pilot_takeover_mid_harvest_stows_the_arms_and_fails_the_mission() {
    let f = strike(
        Fault::Takeover,
        &Expect {
            final_ack: "MAV_RESULT_FAILED",
            end: "Failed",
            said: "pilot took over",
            restart: ALLOWED,
        },
    );
    stowed_in_time(&f);
    done(f);
}

#[test]
fn low_battery_mid_harvest_stows_the_arms_and_fails_the_mission() {
    let f = strike(
        Fault::LowBattery,
        &Expect {
            final_ack: "MAV_RESULT_FAILED",
            end: "Failed",
            said: "battery low",
            restart: ("MAV_RESULT_DENIED", "AVO_LOW_BATT"),
        },
    );
    stowed_in_time(&f);
    done(f);
}

#[test]
fn a_link_cut_mid_harvest_stows_the_arms_and_the_ground_station_hears_the_end() {
    let f = strike(
        Fault::LinkCut,
        &Expect {
            final_ack: "MAV_RESULT_FAILED",
            end: "Failed",
            said: "link to the autopilot lost",
            restart: ALLOWED,
        },
    );
    stowed_in_time(&f);
    done(f);
}

#[test]
fn a_tcp_drop_mid_harvest_reconnects_and_the_mission_goes_on() {
    let f = strike(
        Fault::TcpDrop,
        &Expect {
            final_ack: "MAV_RESULT_ACCEPTED",
            end: "Completed",
            said: "completed",
            restart: ALLOWED,
        },
    );
    // The link was back (0.5 s to reconnect) before its 3 s timeout: nothing to stop for,
    // the harvest under way not aborted.
    assert!(
        !f.summary
            .ground_texts
            .iter()
            .any(|t| t.contains("link to the autopilot lost") || t.contains("aborted")),
        "{:#?}",
        f.summary.ground_texts
    );
    assert!(f.summary.fruits_harvested >= 1);
    done(f);
}

#[test]
fn an_autopilot_reboot_mid_harvest_stows_the_arms_and_telemetry_is_asked_for_again() {
    let f = strike(
        Fault::AutopilotReboot,
        &Expect {
            final_ack: "MAV_RESULT_FAILED",
            end: "Failed",
            said: "link to the autopilot lost",
            restart: ALLOWED,
        },
    );
    // The rebooted autopilot sends no telemetry until asked: `row` checks that it came back
    // (the companion asked again) before the next start. Its clock went back with it, and
    // the operator was told that it rebooted (before the next start's answer, or with it).
    stowed_in_time(&f);
    let r = f.summary.fault.as_ref().unwrap();
    let heard: Vec<&String> = f
        .summary
        .ground_texts
        .iter()
        .chain(r.restart.iter().map(|(_, why)| why))
        .collect();
    assert!(
        heard.iter().any(|t| t.contains("autopilot rebooted")),
        "{heard:#?}"
    );
    done(f);
}

#[test]
fn a_gps_glitch_mid_harvest_stows_the_arms_and_the_mission_goes_on() {
    let f = strike(
        Fault::GpsGlitch,
        &Expect {
            final_ack: "MAV_RESULT_ACCEPTED",
            end: "Completed",
            said: "drift",
            restart: ALLOWED,
        },
    );
    stowed_in_time(&f);
    assert!(f.summary.fruits_harvested >= 1);
    done(f);
}

#[test]
fn a_servo_that_stops_answering_mid_harvest_ends_the_mission_with_the_arms_still() {
    let f = strike(
        Fault::ServoSilent,
        &Expect {
            final_ack: "MAV_RESULT_FAILED",
            end: "Failed",
            said: "servo 3",
            restart: ("MAV_RESULT_DENIED", "does not answer"),
        },
    );
    done(f);
}

#[test]
fn a_servo_that_answers_garbage_mid_harvest_ends_the_mission_with_the_arms_still() {
    let f = strike(
        Fault::ServoGarbled,
        &Expect {
            final_ack: "MAV_RESULT_FAILED",
            end: "Failed",
            said: "servo 3",
            restart: ("MAV_RESULT_DENIED", "does not answer"),
        },
    );
    done(f);
}

#[test]
fn a_stalled_servo_mid_harvest_ends_the_mission_with_the_arms_still() {
    let f = strike(
        Fault::ServoStall,
        &Expect {
            final_ack: "MAV_RESULT_FAILED",
            end: "Failed",
            said: "stowing failed",
            restart: ("MAV_RESULT_DENIED", "not stowed"),
        },
    );
    done(f);
}

#[test]
fn a_camera_that_stops_mid_harvest_ends_the_mission_at_the_next_look() {
    let f = strike(
        Fault::CameraStop,
        &Expect {
            final_ack: "MAV_RESULT_FAILED",
            end: "Failed",
            said: "camera",
            restart: ("MAV_RESULT_DENIED", "no frame from the camera"),
        },
    );
    stowed_after_the_harvest(&f);
    done(f);
}

#[test]
fn a_camera_without_depth_ends_the_mission_at_the_next_look() {
    let f = strike(
        Fault::NoDepth,
        &Expect {
            final_ack: "MAV_RESULT_FAILED",
            end: "Failed",
            said: "depth",
            restart: ALLOWED,
        },
    );
    stowed_after_the_harvest(&f);
    done(f);
}

/// A whole flight under `conditions` completes and harvests, safely.
fn completes(conditions: Conditions, said: &'static str) -> DemoSummary {
    let f = row(
        None,
        conditions,
        &Expect {
            final_ack: "MAV_RESULT_ACCEPTED",
            end: "Completed",
            said,
            restart: ALLOWED,
        },
    );
    assert!(f.summary.fruits_harvested >= 1, "nothing harvested");
    let s = f.summary.clone();
    done(f);
    s
}

/// At 20 % loss each way a command gets through its six sends but 0.2 % of the time; at
/// 30 %, 1.8 % (README, "Faults": flown by hand).
#[test]
fn a_lossy_link_does_not_stop_a_mission() {
    completes(
        Conditions {
            loss: 0.2,
            ..Conditions::default()
        },
        "completed",
    );
}

/// The take-off's ACK is lost; the repeat finds the vehicle flying and is refused, as
/// ArduCopter refuses a user take-off once airborne. The climb says it went through.
#[test]
fn a_take_off_whose_ack_was_lost_goes_on_once_the_vehicle_climbs() {
    completes(
        Conditions {
            takeoff_ack_lost: true,
            ..Conditions::default()
        },
        "the repeated command was refused, but the vehicle is climbing",
    );
}

#[test]
fn a_slow_link_does_not_stop_a_mission() {
    completes(
        Conditions {
            latency_ms: 200,
            ..Conditions::default()
        },
        "completed",
    );
}

#[test]
fn a_full_disk_stops_the_flight_log_not_the_mission() {
    completes(
        Conditions {
            full_disk: true,
            ..Conditions::default()
        },
        "flight log write failed",
    );
}
