//! What the README shows that flies whole missions, run as processes: the main job
//! (`avoharvest-sitl demo`, exactly as shown) and the three-terminal recipe
//! (`avoharvest-sitl serve`, `avoharvest run`, a ground station on UDP). Real time on two
//! cores: the tests take turns (one lock), in a test binary of their own.
//!
//! The companion binary is taken from next to `avoharvest-sitl` (see `support/process.rs`).

#[path = "../../tests/support/child.rs"]
mod child;
#[path = "support/process.rs"]
mod process;

use avoharvest::link::codec::decode;
use child::{run, TempDir};
use mavlink::dialects::ardupilotmega::{MavCmd, MavMessage};
use process::{
    assert_in_order, gcs_send, gcs_until, is_heartbeat_from, read_tlog, serve_and_run, sitl,
    user_command,
};
use std::sync::Mutex;
use std::time::Duration;

static TURN: Mutex<()> = Mutex::new(());

/// The README's main job, exactly as it shows it (in a directory of its own, where it writes
/// `logs/demo/`): the shipped demo mission flown to the end, judged by the world.
#[test]
fn main_job_demo_flies_the_demo_mission_and_reports() {
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    let dir = TempDir::new("proc-demo");
    let e = run(
        "avoharvest-sitl demo",
        sitl(&["demo"]).current_dir(dir.path()),
        Duration::from_secs(500),
    );
    eprintln!("demo ran {:.1} s", e.elapsed.as_secs_f64());
    assert_eq!(e.code(), 0, "{}", e.stderr);
    assert_in_order(
        &e.stderr,
        &[
            "world: 2 tree(s)",
            "sending MAV_CMD_USER_1 (mission 1)",
            "mission 'demo' started",
            "taking off",
            "station 1 'tree-1'",
            "harvesting fruit",
            "station 2 'tree-2'",
            "mission done: landing",
            "final COMMAND_ACK MAV_RESULT_ACCEPTED",
        ],
    );
    let line = e.stdout.trim();
    assert!(line.starts_with("mission 'demo' (seed 1"), "{line}");
    assert!(line.contains("MAV_RESULT_ACCEPTED"), "{line}");
    assert!(line.contains(" 0 safety violations"), "{line}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("logs/demo/summary.json")).unwrap())
            .unwrap();
    assert!(
        summary["fruits_harvested"].as_u64().unwrap() >= 2,
        "{summary}"
    );
    assert_eq!(summary["safety_violations"], 0);
    // Both stations were worked: fruit seen at each.
    let fruits = summary["fruits"].as_array().unwrap();
    let stations: std::collections::BTreeSet<u64> = fruits
        .iter()
        .map(|f| f["station"].as_u64().unwrap())
        .collect();
    assert_eq!(stations.len(), 2, "{summary}");
    // No station gave more fruit than its own budget (mission/demo.yaml: 3 each, 6 in all).
    for (i, st) in summary["stations"].as_array().unwrap().iter().enumerate() {
        let here = fruits
            .iter()
            .filter(|f| f["station"] == i && f["companion"] == "harvested")
            .count() as u64;
        let cap = st["max_fruits"].as_u64().unwrap();
        assert!(here <= cap, "station {i}: {here} harvested, budget {cap}");
    }
    let recs = read_tlog(&dir.join("logs/demo/companion.tlog"));
    assert!(recs.iter().any(|r| is_heartbeat_from(r, 191)));
}

/// The README's three terminals: the world (`serve`), the companion (`run`) on its default
/// addresses (here moved to free ports), and a ground station on UDP that starts mission 1,
/// sees it progress through the autopilot's routing, aborts it mid-harvest and gets the
/// abort's ACCEPTED and the start's one final CANCELLED.
#[test]
fn three_terminals_serve_run_and_a_ground_station_start_watch_and_abort() {
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    let dir = TempDir::new("proc-serve");
    let (gcs, world, companion) = serve_and_run(&dir);

    // The ground station sees the companion through the autopilot, and starts mission 1.
    let (_, mock) = gcs_until(&gcs, 20.0, |h, m| {
        matches!(m, MavMessage::HEARTBEAT(_) if h.component_id == 191).then_some(())
    });
    let ack = |cmd: MavCmd| {
        move |h: &mavlink::MavHeader, m: &MavMessage| match m {
            MavMessage::COMMAND_ACK(a) if h.component_id == 191 && a.command == cmd => {
                Some(a.result)
            }
            _ => None,
        }
    };
    use mavlink::dialects::ardupilotmega::MavResult;
    std::thread::sleep(Duration::from_secs(2)); // its telemetry streams start
    gcs_send(&gcs, mock, &user_command(MavCmd::MAV_CMD_USER_1, 1.0, 1.0));
    let (first, _) = gcs_until(&gcs, 10.0, ack(MavCmd::MAV_CMD_USER_1));
    assert_eq!(first, MavResult::MAV_RESULT_IN_PROGRESS);
    // It flies to the tree and begins a harvest, reporting each step and its counters.
    let mut counters = std::collections::BTreeSet::new();
    let (_, _) = gcs_until(&gcs, 120.0, |h, m| match m {
        MavMessage::NAMED_VALUE_INT(v) if h.component_id == 191 => {
            counters.insert(avoharvest::link::codec::text(&v.name));
            None
        }
        MavMessage::STATUSTEXT(s)
            if h.component_id == 191
                && avoharvest::link::codec::text(&s.text).contains("harvesting fruit") =>
        {
            Some(())
        }
        _ => None,
    });
    for name in ["AVO_SEEN", "AVO_TRIED", "AVO_HARV"] {
        assert!(counters.contains(name), "no {name} counter: {counters:?}");
    }
    std::thread::sleep(Duration::from_secs(2));
    gcs_send(&gcs, mock, &user_command(MavCmd::MAV_CMD_USER_2, 0.0, 0.0));
    // The abort is accepted and the start ends, once, CANCELLED.
    let mut finals = Vec::new();
    let mut abort = None;
    let end = std::time::Instant::now() + Duration::from_secs(8);
    let mut buf = vec![0u8; 4096];
    while std::time::Instant::now() < end {
        let Ok((n, _)) = gcs.recv_from(&mut buf) else {
            continue;
        };
        if let Ok((h, MavMessage::COMMAND_ACK(a))) = decode(&buf[..n]) {
            if h.component_id != 191 {
                continue;
            }
            match a.command {
                MavCmd::MAV_CMD_USER_2 => abort = Some(a.result),
                MavCmd::MAV_CMD_USER_1 if a.result != MavResult::MAV_RESULT_IN_PROGRESS => {
                    finals.push(a.result)
                }
                _ => {}
            }
        }
    }
    assert_eq!(abort, Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(finals, vec![MavResult::MAV_RESULT_CANCELLED]);

    companion.wait_for_sigint_handler(Duration::from_secs(5));
    companion.sigint();
    let c = companion.wait(Duration::from_secs(20));
    assert_eq!(c.code(), 0, "{}", c.stderr);
    assert_in_order(
        &c.stderr,
        &[
            "harvesting fruit",
            "safety stop: operator abort",
            "mission 'demo' ended (Cancelled",
        ],
    );
    world.wait_for_sigint_handler(Duration::from_secs(5));
    world.sigint();
    let w = world.wait(Duration::from_secs(10));
    assert_eq!(w.code(), 0, "{}", w.stderr);
    assert!(w.stdout.contains(" 0 safety violations"), "{}", w.stdout);
}
