//! Whole missions against the simulated world, as deployed: the companion started through its
//! library entry point, linked to the mock autopilot over TCP, the camera over TCP and the
//! servos over a pseudo-terminal, started and watched from a ground station over UDP through
//! the autopilot's routing; judged by the world's physics.
//! The faults that strike in the middle of a mission are `faults.rs`.
//!
//! Real time on two cores: the tests take turns (one lock), and the test binary is their own
//! (cargo runs test binaries one at a time), so nothing CPU-heavy runs beside them.

#[path = "support/flight.rs"]
mod flight;

use avoharvest::link::codec::text;
use avoharvest::tlog::plot::{draw_all, ALTITUDE_PNG, ATTITUDE_PNG, TIMELINE_PNG, TRACK_PNG};
use avoharvest::tlog::read::{read_all, Record};
use avoharvest::tlog::series::FlightSeries;
use avoharvest::tlog::summary::{summarise_bytes, summarise_file_with};
use avoharvest_sitl::demo::Conditions;
use flight::{fly, fly_seeing, fly_with, short_mission};
use mavlink::dialects::ardupilotmega::MavMessage;
use std::path::Path;

#[test]
fn a_short_mission_harvests_reports_and_lands() {
    let flight = fly(None, Conditions::default(), "short");
    let (s, dir) = (flight.summary, flight.dir);
    eprintln!("{}", serde_json::to_string_pretty(&s).unwrap());
    // The ground station saw the whole command protocol: progress, then one final ACCEPTED.
    assert_eq!(s.final_ack, "MAV_RESULT_ACCEPTED");
    assert_eq!(s.mission_end, "Completed");
    assert!(s.progress_acks >= 3, "{} progress acks", s.progress_acks);
    assert!(s.status_texts >= 5, "{} status texts", s.status_texts);
    // The world's verdict: fruit harvested, nothing unsafe.
    assert!(s.fruits_harvested >= 1, "harvested {}", s.fruits_harvested);
    assert_eq!(s.safety_violations, 0, "{:?}", s.violations);
    assert!(s.fruits_seen >= s.fruits_attempted && s.fruits_attempted >= 1);
    // No fruit silently left: each has an outcome with its reason.
    assert_eq!(s.fruits.len(), s.fruits_seen as usize);
    for f in &s.fruits {
        assert!(
            f.companion == "harvested"
                || f.companion
                    .split(": ")
                    .nth(1)
                    .is_some_and(|w| !w.is_empty()),
            "fruit {} without a reason: {}",
            f.id,
            f.companion
        );
    }
    // Every attempt's aim is checked against the true fruit it went for: within a fruit's
    // size of it (not another fruit's), and near the stem (the jaw holds within 16 mm) on
    // at least one.
    let aims: Vec<[f64; 2]> = s
        .fruits
        .iter()
        .flat_map(|f| {
            assert_eq!(f.aims.len(), f.attempts.len(), "fruit {}", f.id);
            f.aims.iter().map(|a| {
                // The error along the view is a part of the whole.
                assert!(a.centre_along_view_mm.abs() <= a.centre_mm + 1e-9, "{a:?}");
                assert!(
                    a.grasp_along_view_mm.abs() <= a.grasp_to_stem_mm + 1e-9,
                    "{a:?}"
                );
                [a.centre_mm, a.grasp_to_stem_mm]
            })
        })
        .collect();
    assert!(
        !aims.is_empty() && aims.iter().flatten().all(|e| (0.0..100.0).contains(e)),
        "{aims:?}"
    );
    assert!(aims.iter().any(|a| a[1] <= 16.0), "{aims:?}");
    // The budget (2 fruits) ended the station: the companion harvested no more than that.
    assert!(s.companion_harvested <= 2);
    // It took off, flew to the station, looked, harvested and landed.
    for phase in ["takeoff", "transit", "look", "harvest", "end"] {
        assert!(
            s.phase_s.iter().any(|(p, t)| p == phase && *t > 0.0),
            "no {phase} phase in {:?}",
            s.phase_s
        );
    }
    assert!(
        s.track.last().is_some_and(|p| p[3] > -0.3),
        "not landed: {:?}",
        s.track.last()
    );
    // The report directory holds the summary and a readable tlog of the companion's link.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["fruits_harvested"], s.fruits_harvested);
    let tlog = std::fs::read(dir.join("companion.tlog")).unwrap();
    assert!(tlog.len() > 10_000, "tlog of {} bytes", tlog.len());
    log_summary_matches_the_demo(&summary, &tlog);
    log_plots_are_drawn(&dir);
    let _ = std::fs::remove_dir_all(dir);
}

/// The flight completed, saw fruit and attempted none, safely; its summary.
fn nothing_attempted(flight: &flight::Flight) -> &avoharvest_sitl::demo::DemoSummary {
    let s = &flight.summary;
    eprintln!("{}", serde_json::to_string_pretty(s).unwrap());
    assert_eq!(s.final_ack, "MAV_RESULT_ACCEPTED");
    assert!(s.fruits_seen >= 1);
    assert_eq!(s.fruits_attempted, 0, "{:?}", s.fruits);
    assert_eq!(s.safety_violations, 0, "{:?}", s.violations);
    s
}

#[test]
fn fruit_too_long_for_the_iris_are_skipped_and_said_so() {
    let mut v = avoharvest::load_validated(None, None).unwrap();
    // Shorter than any fruit of the scene (70-110 mm long): each is too long to be sent for.
    v.robot.fruit_max_mm = 40.0;
    let flight = fly_with(v, None, Conditions::default(), "too-long");
    let s = nothing_attempted(&flight);
    for f in &s.fruits {
        assert!(
            f.companion.contains("too long for the iris") && f.companion.contains("40 mm"),
            "fruit {}: {}",
            f.id,
            f.companion
        );
    }
    let _ = std::fs::remove_dir_all(flight.dir);
}

#[test]
fn fruit_whose_stem_is_never_seen_are_skipped_and_said_so() {
    let v = avoharvest::load_validated(None, None).unwrap();
    // A stem search that never finds one: the fixer could only aim from the fruit's shape.
    let blind = |p: &mut avoharvest::perception::pipeline::Pipeline| {
        p.peduncle.settings.min_inliers = usize::MAX;
    };
    let flight = fly_seeing(
        v,
        blind,
        short_mission(),
        None,
        Conditions::default(),
        "no-stem",
    );
    let s = nothing_attempted(&flight);
    let (mut skipped, mut looked) = (0, 0);
    for f in &s.fruits {
        assert!(!f.stem_seen, "fruit {}", f.id);
        if f.companion.contains("stem not seen") {
            assert!(f.companion.contains("require_seen_stem"), "{}", f.companion);
            skipped += 1;
            // Brought where its stem should be in view first, where such a place is in reach.
            looked += usize::from(f.stem_look);
        } else {
            // Else skipped or left for a reason of its own (too long for the iris, out of
            // reach after the repositions, out of view at the last look: which, depends on
            // how the flight went), never harvested.
            let reason = f.companion.split_once(": ").map(|(_, w)| w);
            assert!(
                (f.companion.starts_with("skipped: ") || f.companion.starts_with("left: "))
                    && reason.is_some_and(|w| !w.is_empty()),
                "fruit {}: {}",
                f.id,
                f.companion
            );
        }
    }
    assert!(skipped >= 1 && looked >= 1, "{:?}", s.fruits);
    let _ = std::fs::remove_dir_all(flight.dir);
}

#[test]
fn fruit_only_a_move_into_the_canopy_reaches_are_skipped_and_the_vehicle_stays_out() {
    let v = avoharvest::load_validated(None, None).unwrap();
    // Hovering 0.9 m short of the face, the arms reach 0.46 m ahead of the vehicle's centre
    // and the fruit hang 0-0.65 m behind the face: kept 0.75 m short of it, none is in reach.
    let mut mission = short_mission();
    mission.limits.canopy_clearance_m = 0.75;
    let st = &mission.stations[0];
    let (face_north, hover_north) = (st.tree_ne_m[0], st.hover_ned_m().x);
    assert_eq!(st.heading_deg, 0.0, "the check below measures along north");
    let flight = fly_seeing(v, |_| {}, mission, None, Conditions::default(), "canopy");
    let s = nothing_attempted(&flight);
    let mut deep = 0;
    for f in &s.fruits {
        if f.companion.contains("too deep in the canopy") {
            assert!(
                f.companion.contains("limits.canopy_clearance_m (0.75 m)"),
                "{}",
                f.companion
            );
            deep += 1;
        }
    }
    assert!(deep >= 1, "{:?}", s.fruits);
    // Its true track never went nearer the tree than the limit, give or take the hover's
    // drift (the guard's 5 cm).
    let nearest = s.track.iter().map(|p| p[1]).fold(f64::MIN, f64::max);
    assert!(
        nearest <= face_north - 0.75 + 0.05,
        "{nearest} m north (face {face_north}, hover {hover_north})"
    );
    let _ = std::fs::remove_dir_all(flight.dir);
}

/// The last `AVO_SEEN`, `AVO_TRIED`, `AVO_HARV` among `records`.
fn last_counters<'a>(records: impl Iterator<Item = &'a Record>) -> [u32; 3] {
    let mut c = [0; 3];
    for r in records {
        if let MavMessage::NAMED_VALUE_INT(v) = &r.msg {
            let k = ["AVO_SEEN", "AVO_TRIED", "AVO_HARV"]
                .iter()
                .position(|n| text(&v.name) == *n);
            if let Some(k) = k {
                c[k] = v.value as u32;
            }
        }
    }
    c
}

/// `avoharvest log summary` of the flight's `.tlog` tells the demo's numbers (`summary.json`:
/// the companion's counts and the ground station's final ack); torn at 70 % with 1 KiB of
/// garbage spliced in at 30 %, it still reads, with the counts of what is left.
fn log_summary_matches_the_demo(demo: &serde_json::Value, tlog: &[u8]) {
    let t = std::time::Instant::now();
    let s = summarise_bytes(tlog);
    eprintln!("log summary ({:.2} s):\n{s}", t.elapsed().as_secs_f64());
    assert_eq!(s.bytes_skipped, 0);
    assert_eq!(s.bytes, tlog.len() as u64);
    assert_eq!(s.fruits_seen, demo["fruits_seen"]);
    assert_eq!(s.fruits_attempted, demo["fruits_attempted"]);
    assert_eq!(s.fruits_harvested, demo["companion_harvested"]);
    assert_eq!(s.final_ack.as_deref(), demo["final_ack"].as_str());
    let end = s.mission_end.as_ref().expect("the final line");
    assert_eq!(end.how, "completed");
    assert_eq!(
        (end.seen, end.attempted, end.harvested),
        (s.fruits_seen, s.fruits_attempted, s.fruits_harvested)
    );
    assert_eq!(s.mission.as_deref(), demo["mission"].as_str());
    // Perception: the look lines carry whole milliseconds.
    let p = &demo["perception_ms"];
    assert_eq!(s.perception_ms.n as u64, p["n"].as_u64().unwrap());
    let median = s.perception_ms.median.unwrap();
    assert!(
        (median - p["median"].as_f64().unwrap()).abs() <= 0.5 + 1e-9,
        "{median} vs {p}"
    );
    // Every fruit the companion reported, harvested where it says so.
    let fruits = demo["fruits"].as_array().unwrap();
    assert_eq!(s.fruits.len(), fruits.len());
    for (f, d) in s.fruits.iter().zip(fruits) {
        assert_eq!(u64::from(f.id), d["id"].as_u64().unwrap());
        assert_eq!(
            f.outcome.as_deref() == Some("harvested"),
            d["companion"] == "harvested",
            "fruit {}: {:?} vs {}",
            f.id,
            f.outcome,
            d["companion"]
        );
        assert_eq!(f.attempts.len(), d["attempts"].as_array().unwrap().len());
    }
    for (phase, secs) in demo["phase_s"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p[0].as_str().unwrap(), p[1].as_f64().unwrap()))
    {
        let ours = s
            .phase_s
            .iter()
            .find(|(n, _)| n == phase)
            .map_or(0.0, |p| p.1);
        eprintln!("phase {phase}: {secs:.1} s in the report, {ours:.1} s from the log");
        // The log's phases start at the companion's progress acks: its own clock, within
        // a trip through the link's queue.
        assert!(
            (ours - secs).abs() < 0.5,
            "{phase}: {ours:.2} s vs {secs:.2} s"
        );
    }
    assert!(
        s.armed.armed_s > 10.0 && s.armed.heartbeats > 10,
        "{:?}",
        s.armed
    );
    assert_eq!(s.link_dropouts.count, 0);
    assert!(s
        .rates
        .iter()
        .any(|r| r.message == "ATTITUDE" && r.hz > 20.0));

    // Torn at 70 %, 1 KiB of garbage at 30 %.
    let (clean, _) = read_all(tlog);
    let (cut, splice) = (tlog.len() * 7 / 10, tlog.len() * 3 / 10);
    let mut bad = tlog[..cut].to_vec();
    let mut x: u32 = 12345;
    let junk: Vec<u8> = (0..1024)
        .map(|_| {
            x = x.wrapping_mul(1_103_515_245).wrapping_add(12_345);
            (x >> 16) as u8
        })
        .collect();
    bad.splice(splice..splice, junk);
    let b = summarise_bytes(&bad);
    eprintln!(
        "torn and spliced: {} records, {} bytes skipped",
        b.records, b.bytes_skipped
    );
    assert!(b.bytes_skipped >= 1024, "{}", b.bytes_skipped);
    assert_eq!(b.bytes, bad.len() as u64);
    // What is left: the records wholly before the cut, but the one the garbage went into.
    let left = clean.iter().filter(|r| {
        let (start, end) = (r.offset as usize, r.offset as usize + 8 + r.frame_len);
        end <= cut && !(start < splice && splice < end)
    });
    let want = last_counters(left.clone());
    assert_eq!(b.records, left.count() as u64);
    assert_eq!(
        [b.fruits_seen, b.fruits_attempted, b.fruits_harvested],
        want
    );
    assert!(b.fruits_seen <= s.fruits_seen && b.duration_s < s.duration_s);
}

/// `log summary --plot`'s figures of the flight, read from the file in one pass as the command
/// does: the station where the mission put it, all four figures drawn, none skipped, each a
/// PNG with more than a background in it.
fn log_plots_are_drawn(dir: &Path) {
    let t = std::time::Instant::now();
    let mut series = FlightSeries::new();
    let s = summarise_file_with(&dir.join("companion.tlog"), |r| series.push(r)).unwrap();
    let stations = short_mission().stations;
    assert_eq!(s.stations.len(), stations.len(), "{:?}", s.stations);
    let (hover, said) = (
        stations[0].hover_ned_m(),
        s.stations[0].hover_ned_m.unwrap(),
    );
    // The transit line gives decimetres.
    assert!(
        (0..3).all(|i| (hover[i] - said[i]).abs() <= 0.051),
        "{said:?} vs {hover:?}"
    );
    // The mock autopilot streams position and attitude to the companion at 5 Hz or more.
    let n = s.duration_s as u64 * 4;
    for (what, offered) in [
        ("LOCAL_POSITION_NED", series.local_ned.offered()),
        ("GLOBAL_POSITION_INT", series.global.offered()),
        ("ATTITUDE", series.attitude.offered()),
    ] {
        assert!(
            offered >= n,
            "{what}: {offered} samples in {:.0} s",
            s.duration_s
        );
    }
    let plots = dir.join("plots");
    let report = draw_all(&s, &series, "companion.tlog", &plots).unwrap();
    eprintln!("plots ({:.2} s): {report:?}", t.elapsed().as_secs_f64());
    assert!(report.skipped.is_empty(), "{:?}", report.skipped);
    let names = [TRACK_PNG, ALTITUDE_PNG, ATTITUDE_PNG, TIMELINE_PNG];
    assert_eq!(report.written, names.map(|n| plots.join(n)));
    for p in &report.written {
        let img = image::open(p)
            .unwrap_or_else(|e| panic!("{} does not decode: {e}", p.display()))
            .to_rgb8();
        // The timeline's height follows the fruit count (22 px a row; 384 px with 6 fruit):
        // its exact size is the unit tests' (src/tlog/plot/tests.rs).
        assert!(
            img.width() >= 900 && img.height() >= 250,
            "{}: {} x {}",
            p.display(),
            img.width(),
            img.height()
        );
        let colours: std::collections::HashSet<[u8; 3]> = img.pixels().map(|p| p.0).collect();
        assert!(
            colours.len() >= 8,
            "{}: {} colours",
            p.display(),
            colours.len()
        );
    }
}
