//! The `avoharvest` command line, run as a user would.

#[path = "support/child.rs"]
mod child;

use child::{Proc, TempDir};
use serde_json::Value;
use std::process::Command;
use std::time::{Duration, Instant};

fn avoharvest(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_avoharvest"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("binary runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn json(s: &str) -> Value {
    serde_json::from_str(s).unwrap_or_else(|e| panic!("not JSON ({e}): {s}"))
}

#[test]
fn fk_prints_the_zero_pose() {
    let (rc, out, err) = avoharvest(&["fk", "--arm", "gripper", "--joints", "0,0,0", "--json"]);
    assert_eq!(rc, 0, "{err}");
    let v = json(&out);
    assert_eq!(v["arm"], "gripper");
    let p: Vec<f64> = v["position_mm"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert!(
        (p[0] - 453.0).abs() < 1e-9 && (p[1] - 15.975).abs() < 1e-9 && (p[2] - 116.76).abs() < 1e-9
    );
    assert_eq!(v["rotation"].as_array().unwrap().len(), 3);
}

#[test]
fn fk_accepts_negative_degrees() {
    let (rc, out, err) = avoharvest(&[
        "fk",
        "--arm",
        "fixer",
        "--joints",
        "-10,20,-30,40",
        "--deg",
        "--json",
    ]);
    assert_eq!(rc, 0, "{err}");
    let q = json(&out)["joints_rad"][0].as_f64().unwrap();
    assert!((q + 10f64.to_radians()).abs() < 1e-12);
}

#[test]
fn ik_reports_reachable_and_unreachable_with_exit_zero() {
    let (rc, out, _) = avoharvest(&[
        "ik",
        "--arm",
        "fixer",
        "--target-mm",
        "380,60,-40",
        "--json",
    ]);
    assert_eq!(rc, 0);
    let v = json(&out);
    assert_eq!(v["reachable"], true);
    assert!(v["error_mm"].as_f64().unwrap() < 0.1);
    assert_eq!(v["joints_rad"].as_array().unwrap().len(), 4);

    let (rc, out, _) = avoharvest(&["ik", "--arm", "gripper", "--target-mm", "900,0,0", "--json"]);
    assert_eq!(rc, 0);
    let v = json(&out);
    assert_eq!(v["reachable"], false);
    assert!(v["reason"].as_str().unwrap().contains("reach"), "{v}");
}

#[test]
fn bad_arguments_exit_non_zero_with_a_message() {
    for args in [
        vec!["ik", "--arm", "gripper", "--target-mm", "1,x,3"],
        vec!["ik", "--arm", "gripper", "--target-mm", "1,2"],
        vec!["fk", "--arm", "gripper", "--joints", "0,0,0,0"],
        vec!["fk", "--arm", "elbow", "--joints", "0,0,0"],
        vec!["workspace", "--resolution-mm", "0.5"],
    ] {
        let (rc, out, err) = avoharvest(&args);
        assert_ne!(rc, 0, "{args:?} should fail");
        assert!(out.is_empty(), "{args:?} printed to stdout: {out}");
        assert!(
            !err.is_empty() && !err.contains("panicked"),
            "{args:?}: {err}"
        );
    }
}

#[test]
fn check_config_accepts_the_default_and_refuses_broken_files() {
    let (rc, out, err) = avoharvest(&["check-config", "config/default.yaml"]);
    assert_eq!(rc, 0, "{err}");
    assert!(out.contains("OK") && out.contains("task-feasible"), "{out}");
    assert!(out.contains("attitude compensation on"), "{out}");

    let (rc, _, err) = avoharvest(&["check-config", "config/paper-literal-camera.yaml"]);
    assert_ne!(rc, 0);
    assert!(err.contains("camera.extrinsics.rotation"), "{err}");

    let dir = std::env::temp_dir().join(format!("avoharvest-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.yaml");
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.yaml"))
        .unwrap();
    std::fs::write(
        &bad,
        text.replace("resolution_mm: 10", "resolution_mm: [10"),
    )
    .unwrap();
    let (rc, _, err) = avoharvest(&["check-config", bad.to_str().unwrap()]);
    assert_ne!(rc, 0);
    assert!(
        err.contains("bad.yaml:") && !err.contains("panicked"),
        "{err}"
    );

    std::fs::write(&bad, text.replace("a_mm: 200.0", "a_mm: -200.0")).unwrap();
    let (rc, _, err) = avoharvest(&["check-config", bad.to_str().unwrap()]);
    assert_ne!(rc, 0);
    assert!(err.contains("arms.gripper.links[2].a_mm"), "{err}");

    // The planner's own check, which needs the built robot: a drop pose in the landing gear.
    std::fs::write(
        &bad,
        text.replace("deposit_deg: [60, 0, 45]", "deposit_deg: [0, 90, 0]"),
    )
    .unwrap();
    let (rc, _, err) = avoharvest(&["check-config", bad.to_str().unwrap()]);
    assert_ne!(rc, 0);
    assert!(
        err.contains("bad.yaml")
            && err.contains("harvest.planner.deposit_deg: the gripper collides"),
        "{err}"
    );

    let (rc, _, err) = avoharvest(&["check-config", "no/such/file.yaml"]);
    assert_ne!(rc, 0);
    assert!(
        err.contains("no/such/file.yaml") && err.contains("cannot read"),
        "{err}"
    );
    // The OS error once: in the message, not repeated as its source.
    assert_eq!(err.matches("os error").count(), 1, "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// The configuration's missions are checked too: listed in the summary, and a bad mission file
/// fails the check, naming the configuration, the `missions` entry, the file and the key.
#[test]
fn check_config_loads_and_lists_the_missions() {
    let (rc, out, err) = avoharvest(&["check-config", "config/default.yaml", "--json"]);
    assert_eq!(rc, 0, "{err}");
    let v = json(&out);
    assert_eq!(
        v["missions"],
        serde_json::json!([{"index": 1, "name": "demo", "file": "builtin:demo", "stations": 2,
                            "max_fruits": 6, "end": "land"}]),
        "{v}"
    );

    let dir = TempDir::new("cli-missions");
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.yaml"))
        .unwrap();
    assert!(text.contains("missions: [builtin:demo]"));
    std::fs::create_dir_all(dir.join("config")).unwrap();
    let cfg = dir.join("config/orchard.yaml");
    // Relative to the configuration's directory.
    std::fs::write(
        &cfg,
        text.replace(
            "missions: [builtin:demo]",
            "missions: [builtin:demo, ../mission/rows.yaml]",
        ),
    )
    .unwrap();
    std::fs::create_dir_all(dir.join("mission")).unwrap();
    let mission = dir.join("mission/rows.yaml");
    let demo =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/mission/demo.yaml")).unwrap();
    std::fs::write(&mission, demo.replace("name: demo", "name: rows")).unwrap();
    let (rc, out, err) = avoharvest(&["check-config", cfg.to_str().unwrap()]);
    assert_eq!(rc, 0, "{err}");
    assert!(
        out.contains("missions: param1 = 0 harvests where the vehicle is")
            && out.contains("1 = demo (builtin:demo): 2 station(s), at most 6 fruits, then land")
            && out.contains("2 = rows (../mission/rows.yaml): 2 station(s)"),
        "{out}"
    );

    std::fs::write(
        &mission,
        demo.replace("heading_deg: 0 ", "heading_deg: 400 "),
    )
    .unwrap();
    let (rc, out, err) = avoharvest(&["check-config", cfg.to_str().unwrap(), "--json"]);
    assert_ne!(rc, 0);
    assert!(out.is_empty(), "{out}");
    assert!(
        err.contains("orchard.yaml: missions[1] (param1 = 2): ")
            && err.contains("rows.yaml: 1 invalid value(s)")
            && err.contains("stations[0].heading_deg: must be in [-360, 360] deg"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");

    std::fs::remove_file(&mission).unwrap();
    let (rc, _, err) = avoharvest(&["check-config", cfg.to_str().unwrap()]);
    assert_ne!(rc, 0);
    assert!(
        err.contains("missions[1]") && err.contains("rows.yaml: cannot read"),
        "{err}"
    );
}

#[test]
fn workspace_reports_json_and_draws_a_png() {
    let png = std::env::temp_dir().join(format!("avoharvest-ws-{}.png", std::process::id()));
    let (rc, out, err) = avoharvest(&[
        "workspace",
        "--resolution-mm",
        "20",
        "--json",
        "--plot",
        png.to_str().unwrap(),
    ]);
    assert_eq!(rc, 0, "{err}");
    let v = json(&out);
    for k in [
        "resolution_mm",
        "gripper_reach_l",
        "fixer_reach_l",
        "task_feasible_l",
        "task_feasible_visible_l",
        "self_collision_fraction",
        "build_ms",
    ] {
        assert!(v[k].is_number(), "missing {k}: {v}");
    }
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    assert!(bytes.len() > 10_000);
    std::fs::remove_file(&png).ok();
}

#[test]
fn run_starts_without_an_autopilot_and_stops_cleanly_on_ctrl_c() {
    let dir = TempDir::new("run");
    // Port 9 (discard) on loopback: nothing answers, so the link keeps retrying. With a
    // model of its own (any YOLOv8-seg export; the sitl tests run the built-in one).
    let model = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/tiny-3class-dynamic.onnx"
    );
    let child = Proc::spawn(
        "avoharvest run",
        Command::new(env!("CARGO_BIN_EXE_avoharvest"))
            .args(["run", "--fc", "tcpout:127.0.0.1:9", "--model", model])
            .current_dir(dir.path()),
    );
    child.wait_for_line("Ctrl-C stops", Duration::from_secs(60));
    child.sigint();
    let out = child.wait(Duration::from_secs(10));
    assert_eq!(out.code(), 0, "{}", out.stderr);
    assert!(
        out.stderr.contains("0 = harvest here, 1 = demo")
            && out.stderr.contains(&format!("detector {model},"))
            && out.stderr.contains("stopped: setpoints stopped"),
        "{}",
        out.stderr
    );
    let logs: Vec<_> = std::fs::read_dir(dir.join("logs")).unwrap().collect();
    assert_eq!(logs.len(), 1, "one tlog per run");

    let (rc, _, err) = avoharvest(&["run", "--fc", "radio:433"]);
    assert_ne!(rc, 0);
    assert!(
        err.contains("--fc") && err.contains("unknown scheme"),
        "{err}"
    );
}

/// Ctrl-C while `run` still checks the configuration (building the workspace, here at 4 mm
/// voxels: many seconds) ends it at once with a message and exit code 0, not death by SIGINT.
#[test]
fn run_stops_cleanly_on_ctrl_c_during_the_configuration_check() {
    let dir = TempDir::new("run-early");
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.yaml"))
        .unwrap();
    assert!(text.contains("resolution_mm: 10"));
    let cfg = dir.join("fine.yaml");
    std::fs::write(&cfg, text.replace("resolution_mm: 10", "resolution_mm: 4")).unwrap();
    let child = Proc::spawn(
        "avoharvest run",
        Command::new(env!("CARGO_BIN_EXE_avoharvest"))
            .args(["--config", cfg.to_str().unwrap()])
            .args(["run", "--fc", "tcpout:127.0.0.1:9"])
            .current_dir(dir.path()),
    );
    // The handler is in place at once, long before the check ends (about 35 s on two cores).
    child.wait_for_sigint_handler(Duration::from_secs(5));
    let t = Instant::now();
    child.sigint();
    let out = child.wait(Duration::from_secs(10));
    assert_eq!(out.code(), 0, "{}", out.stderr);
    assert!(
        out.stderr
            .contains("interrupted while checking the configuration; nothing started"),
        "{}",
        out.stderr
    );
    assert!(!out.stderr.contains("flight controller"), "{}", out.stderr);
    assert!(
        t.elapsed() < Duration::from_secs(5),
        "took {:?} to stop",
        t.elapsed()
    );
    assert!(!dir.join("logs").exists(), "a log was started");
}

/// `avoharvest ARGS` (run against a port nothing listens on) refuses within a few seconds,
/// before anything connects, with `why` on stderr: a clean exit with an error, no panic.
fn refuses_before_connecting(dir: &TempDir, args: &[&str], why: &str) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_avoharvest"));
    cmd.args(args).current_dir(dir.path());
    // Bounded: a file taken for good would have the companion run on (and be killed).
    let out = Proc::spawn("avoharvest", &mut cmd).wait(Duration::from_secs(5));
    let err = &out.stderr;
    assert_ne!(out.code(), 0, "{err}");
    assert!(err.contains(why) && !err.contains("panicked"), "{err}");
    assert!(!err.contains("flight controller"), "{err}");
}

/// `run --model` checks the model (the same detector `perceive` uses) right after the
/// workspace build and before anything connects (no log started): a missing file, one that
/// is not ONNX, and a real one cut short (a full card, a pulled cable).
#[test]
fn run_refuses_a_bad_model_before_connecting() {
    let dir = TempDir::new("run-model");
    let garbage = dir.join("garbage.onnx");
    std::fs::write(&garbage, b"this is not an ONNX model\n").unwrap();
    let garbage = garbage.to_str().unwrap().to_string();
    let real = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/models/avocado-yolov8n-seg.onnx"
    ))
    .unwrap();
    let cut = dir.join("cut.onnx");
    std::fs::write(&cut, &real[..real.len() / 2]).unwrap();
    let cut = cut.to_str().unwrap().to_string();
    for (model, why) in [
        ("/nonexistent.onnx", "cannot read the model"),
        (garbage.as_str(), "not a usable YOLOv8-seg ONNX model"),
        (cut.as_str(), "not a usable YOLOv8-seg ONNX model"),
    ] {
        let args = ["run", "--fc", "tcpout:127.0.0.1:9", "--model", model];
        refuses_before_connecting(&dir, &args, &format!("{model}: {why}"));
    }
    assert!(!dir.join("logs").exists(), "a log was started");
}

/// A configuration cut short, and one whose mission file is cut short: refused by name
/// before anything connects. (A file cut between two lines may still be a valid, shorter
/// one: YAML cannot tell.)
#[test]
fn run_refuses_a_corrupt_config_or_mission_before_connecting() {
    let dir = TempDir::new("run-files");
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.yaml"))
        .unwrap();
    let cut = dir.join("cut.yaml");
    std::fs::write(&cut, &text[..text.len() / 2]).unwrap();
    let mission =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/mission/demo.yaml")).unwrap();
    // Cut inside a value: a cut between lines can leave a shorter mission that is valid.
    let at = mission.rfind("[8.0, 4.0]").unwrap() + "[8.0, 4".len();
    std::fs::write(dir.join("cut-mission.yaml"), &mission[..at]).unwrap();
    let listing = dir.join("listing.yaml");
    std::fs::write(
        &listing,
        text.replace("missions: [builtin:demo]", "missions: [cut-mission.yaml]"),
    )
    .unwrap();
    for (config, why) in [(&cut, "cut.yaml"), (&listing, "cut-mission.yaml")] {
        let config = config.to_str().unwrap();
        let args = ["--config", config, "run", "--fc", "tcpout:127.0.0.1:9"];
        refuses_before_connecting(&dir, &args, why);
    }
    assert!(!dir.join("logs").exists(), "a log was started");
}

/// The fixture frames' intrinsics file (the built-in D435 colour stream at 640x480).
const FIXTURE_INTRINSICS: &str = "tests/fixtures/ultralytics/intrinsics.yaml";

#[test]
fn perceive_locates_fruit_closest_first_and_draws_an_overlay() {
    let png = std::env::temp_dir().join(format!("avoharvest-ov-{}.png", std::process::id()));
    let perceive = |color: &str, depth: &str, more: &[&str]| {
        let mut args = vec![
            "perceive",
            "--color",
            color,
            "--depth",
            depth,
            "--intrinsics",
            FIXTURE_INTRINSICS,
        ];
        args.extend_from_slice(more);
        avoharvest(&args)
    };
    let (color, depth) = (
        "tests/fixtures/ultralytics/00009.png",
        "tests/fixtures/ultralytics/00009_depth.png",
    );
    let (rc, out, err) = perceive(
        color,
        depth,
        &["--json", "--overlay", png.to_str().unwrap()],
    );
    assert_eq!(rc, 0, "{err}");
    let v = json(&out);
    let fruits = v["fruits"].as_array().expect("fruits");
    assert!(!fruits.is_empty(), "{v}");
    let mut last = 0.0;
    for f in fruits {
        let p: Vec<f64> = serde_json::from_value(f["position_cam_m"].clone()).unwrap();
        let d = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        assert!(d >= last, "not closest first: {v}");
        last = d;
        assert!(f["position_arm_m"].as_array().unwrap().len() == 3);
        assert!(f["euler_rad"].as_array().unwrap().len() == 3);
        // The longest side of the box is one of its sides, and what the iris rule reads.
        let size: Vec<f64> = serde_json::from_value(f["size_mm"].clone()).unwrap();
        let longest = f["longest_mm"].as_f64().unwrap();
        assert!(size.len() == 3 && size.iter().all(|s| *s > 0.0 && *s <= longest + 0.05));
        assert!(size.iter().any(|s| (s - longest).abs() <= 0.05), "{f}");
        assert!(f["partly_hidden"].is_boolean());
        assert!(f["peduncle"].is_object(), "{f}");
        assert!(f["feasible"].is_boolean() && f["score"].as_f64().unwrap() > 0.25);
        assert!(f["mask_area_px"].as_u64().unwrap() > 0);
    }
    for stage in ["preprocess", "inference", "postprocess", "pose", "total"] {
        assert!(
            v["timing_ms"][stage].as_f64().unwrap() >= 0.0,
            "{stage}: {v}"
        );
    }
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    std::fs::remove_file(&png).ok();

    // A file that is not a model: a clear error naming it, non-zero exit.
    let (rc, _, err) = perceive(color, depth, &["--model", color]);
    assert_ne!(rc, 0);
    assert!(
        err.contains("00009.png: not a usable YOLOv8-seg ONNX model"),
        "{err}"
    );
    // A depth image that is not 16-bit.
    let (rc, _, err) = perceive(color, "tests/fixtures/ultralytics/00009_mask0.png", &[]);
    assert_ne!(rc, 0);
    assert!(err.contains("16-bit"), "{err}");
}

#[test]
fn perceive_repeat_reports_warm_medians_beside_the_cold_run() {
    let perceive = |more: &[&str]| {
        let mut args = vec![
            "perceive",
            "--color",
            "tests/fixtures/ultralytics/00019.png",
            "--depth",
            "tests/fixtures/ultralytics/00019_depth.png",
            "--intrinsics",
            FIXTURE_INTRINSICS,
            "--json",
        ];
        args.extend_from_slice(more);
        avoharvest(&args)
    };
    let (rc, out, err) = perceive(&[]);
    assert_eq!(rc, 0, "{err}");
    let once = json(&out);
    // Without --repeat the output is what it always was.
    for key in ["first_total", "repeat", "threads"] {
        assert!(once.get(key).is_none(), "{key}: {once}");
    }
    let (rc, out, err) = perceive(&["--repeat", "3"]);
    assert_eq!(rc, 0, "{err}");
    let v = json(&out);
    assert_eq!(v["repeat"], 3, "{v}");
    assert!(v["first_total"].as_f64().unwrap() > 0.0, "{v}");
    assert!(v["threads"].as_u64().unwrap() >= 1, "{v}");
    for stage in ["preprocess", "inference", "postprocess", "pose", "total"] {
        assert!(
            v["timing_ms"][stage].as_f64().unwrap() > 0.0,
            "{stage}: {v}"
        );
    }
    assert!(!once["fruits"].as_array().unwrap().is_empty(), "{once}");
    assert_eq!(v["fruits"], once["fruits"]);
    assert_eq!(v["unlocated"], once["unlocated"]);
    assert!(once.get("profile").is_none() && v.get("profile").is_none());
    // --profile: each kind of operation and the slowest nodes, over the --repeat runs.
    let (rc, out, err) = perceive(&["--repeat", "3", "--profile"]);
    assert_eq!(rc, 0, "{err}");
    let p = json(&out)["profile"].clone();
    assert_eq!(p["runs"], 3, "{p}");
    assert!(p["network_ms"].as_f64().unwrap() > 0.0, "{p}");
    let ops = p["ops"].as_array().unwrap();
    let nodes: u64 = ops.iter().map(|o| o["nodes"].as_u64().unwrap()).sum();
    assert!(nodes > 100, "{nodes} nodes: {p}");
    let ms = |v: &Value| v["ms"].as_f64().unwrap();
    assert!(
        ops.windows(2).all(|w| ms(&w[0]) >= ms(&w[1])),
        "slowest first: {p}"
    );
    let all = p["nodes"].as_array().unwrap();
    assert_eq!(all.len() as u64, nodes, "every node once: {p}");
    assert!(all.windows(2).all(|w| ms(&w[0]) >= ms(&w[1])), "{p}");
    assert!(
        ms(&all[0]) <= ms(&ops[0]) + 1e-9,
        "one node within its kind: {p}"
    );
    // A matrix product says what it multiplies.
    let says_k = |n: &Value| {
        let info = n["info"].as_array().unwrap();
        info.iter().any(|l| l.as_str().unwrap().contains(" k:"))
    };
    assert!(
        all.iter().any(|n| n["op"] == "OptMatMul" && says_k(n)),
        "{p}"
    );
    assert_eq!(json(&out)["fruits"], once["fruits"]);
    // A count the command cannot use: clap's error naming the option, non-zero exit.
    for (flag, bad) in [("--repeat", "0"), ("--repeat", "three"), ("--threads", "0")] {
        let (rc, out, err) = perceive(&[flag, bad]);
        assert_ne!(rc, 0, "{flag} {bad}: {out}");
        assert!(
            err.contains(&format!("invalid value '{bad}' for '{flag} <N>'")),
            "{flag} {bad}: {err}"
        );
        assert!(out.is_empty(), "{flag} {bad}: {out}");
    }
}

#[test]
fn plan_reports_both_arms_or_why_not_with_exit_zero() {
    let keys = |v: &Value| -> Vec<String> {
        let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
        k.sort();
        k
    };
    let (rc, out, err) = avoharvest(&["plan", "--target-arm-mm", "380,40,80", "--json"]);
    assert_eq!(rc, 0, "{err}");
    let v = json(&out);
    assert_eq!(
        keys(&v),
        [
            "duration_s",
            "feasible",
            "fixer",
            "gripper",
            "peduncle_mm",
            "plan_ms"
        ]
    );
    assert_eq!(v["feasible"], true);
    for (arm, n) in [("gripper", 3), ("fixer", 4)] {
        assert_eq!(keys(&v[arm]), ["staging_joints_rad", "staging_mm"]);
        assert_eq!(v[arm]["staging_joints_rad"].as_array().unwrap().len(), n);
    }
    let z = |k: &str| v[k][2].as_f64().unwrap();
    assert!((v["peduncle_mm"][2].as_f64().unwrap() - (80.0 - 100.0)).abs() < 1e-6);
    assert!((v["gripper"]["staging_mm"][2].as_f64().unwrap() - 80.0).abs() < 1.0);
    assert!((v["fixer"]["staging_mm"][2].as_f64().unwrap() - z("peduncle_mm")).abs() < 1.0);
    assert!(v["duration_s"].as_f64().unwrap() > 1.0 && v["plan_ms"].as_f64().unwrap() > 0.0);

    let (rc, out, err) = avoharvest(&[
        "plan",
        "--target-arm-mm",
        "800,0,0",
        "--attitude-deg",
        "5,-5,30",
        "--json",
    ]);
    assert_eq!(rc, 0, "{err}");
    let v = json(&out);
    assert_eq!(
        keys(&v),
        ["feasible", "plan_ms", "reason", "reposition_body_m"]
    );
    assert_eq!(v["feasible"], false);
    assert!(v["reason"].as_str().unwrap().contains("reach"), "{v}");
    // Backwards in the body frame: the fruit is too far forward.
    assert!(v["reposition_body_m"][0].as_f64().unwrap() > 0.1, "{v}");
}

#[test]
fn plan_refuses_bad_input_with_a_message() {
    for args in [
        &["plan", "--target-arm-mm", "380,40"][..],
        &["plan", "--target-arm-mm", "380,nan,80"],
        &[
            "plan",
            "--target-arm-mm",
            "380,40,80",
            "--attitude-deg",
            "1,2",
        ],
        &[
            "plan",
            "--target-arm-mm",
            "380,40,80",
            "--attitude-deg",
            "inf,0,0",
        ],
    ] {
        let (rc, out, err) = avoharvest(args);
        assert_ne!(rc, 0, "{args:?}: {out}");
        assert!(
            err.contains("--target-arm-mm") || err.contains("--attitude-deg"),
            "{args:?}: {err}"
        );
    }
}

/// A small log: the autopilot's heartbeats, one companion line, its counters and final ack,
/// then a torn record.
fn small_tlog(path: &std::path::Path) {
    use avoharvest::tlog::TlogWriter;
    use mavlink::dialects::ardupilotmega::{self as apm, MavMessage};
    use mavlink::MavHeader;
    let mut log = TlogWriter::create(path).unwrap();
    let t0: u64 = 1_797_000_000_000_000;
    let mut put = |t_ms: u64, comp: u8, m: MavMessage| {
        let mut frame = Vec::new();
        let h = MavHeader {
            system_id: 1,
            component_id: comp,
            sequence: 0,
        };
        mavlink::write_v2_msg(&mut frame, h, &m).unwrap();
        log.record(t0 + t_ms * 1000, &frame).unwrap();
    };
    for s in 0..=10u64 {
        put(
            s * 1000,
            1,
            MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
                base_mode: apm::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
                mavlink_version: 3,
                ..Default::default()
            }),
        );
    }
    let mut text = [0u8; 50];
    let line = b"AvoHarvest: look: 1 fruit located (1 new), perception 250 ms";
    text.copy_from_slice(&line[..50]);
    let mut rest = [0u8; 50];
    rest[..line.len() - 50].copy_from_slice(&line[50..]);
    for (k, t) in [text, rest].into_iter().enumerate() {
        put(
            4000,
            191,
            MavMessage::STATUSTEXT(apm::STATUSTEXT_DATA {
                severity: apm::MavSeverity::MAV_SEVERITY_INFO,
                text: t.into(),
                id: 7,
                chunk_seq: k as u8,
            }),
        );
    }
    for (name, v) in [("AVO_SEEN", 1), ("AVO_TRIED", 1), ("AVO_HARV", 1)] {
        put(
            5000,
            191,
            MavMessage::NAMED_VALUE_INT(apm::NAMED_VALUE_INT_DATA {
                time_boot_ms: 0,
                value: v,
                name: name.into(),
            }),
        );
    }
    put(
        9000,
        191,
        MavMessage::COMMAND_ACK(apm::COMMAND_ACK_DATA {
            command: apm::MavCmd::MAV_CMD_USER_1,
            result: apm::MavResult::MAV_RESULT_ACCEPTED,
            progress: 100,
            ..Default::default()
        }),
    );
    log.flush().unwrap();
    drop(log);
    // Torn at the end: half a record.
    let mut f = std::fs::OpenOptions::new().append(true).open(path).unwrap();
    std::io::Write::write_all(&mut f, &(t0 + 10_500_000).to_be_bytes()).unwrap();
    std::io::Write::write_all(&mut f, &[0xFD, 9, 0, 0]).unwrap();
}

#[test]
fn log_summary_reads_a_small_tlog_and_refuses_a_missing_file() {
    let dir = TempDir::new("logsum");
    let path = dir.join("flight.tlog");
    small_tlog(&path);
    let p = path.to_str().unwrap();
    let (rc, out, err) = avoharvest(&["log", "summary", p, "--json"]);
    assert_eq!(rc, 0, "{err}");
    let v = json(&out);
    assert_eq!(v["records"], 17);
    assert_eq!(v["bytes_skipped"], 12);
    assert!(err.contains("12 bytes"), "{err}");
    // First to last record: the ack at 9 s is written last.
    assert_eq!(v["duration_s"], 9.0);
    assert_eq!(v["armed"]["heartbeats"], 11);
    assert_eq!(v["fruits_seen"], 1);
    assert_eq!(v["fruits_attempted"], 1);
    assert_eq!(v["fruits_harvested"], 1);
    assert_eq!(v["final_ack"], "MAV_RESULT_ACCEPTED");
    assert_eq!(v["perception_ms"]["median"], 250.0);
    assert_eq!(v["perception_ms"]["n"], 1);
    assert_eq!(v["link_dropouts"]["count"], 0);
    let (rc, out, err) = avoharvest(&["log", "summary", p]);
    assert_eq!(rc, 0, "{err}");
    assert!(out.contains("1 seen, 1 attempted, 1 harvested"), "{out}");
    // All garbage: a summary of nothing, a warning, exit 0.
    let junk = dir.join("junk.tlog");
    std::fs::write(&junk, vec![0xA5u8; 5000]).unwrap();
    let (rc, out, err) = avoharvest(&["log", "summary", junk.to_str().unwrap(), "--json"]);
    assert_eq!(rc, 0, "{err}");
    assert_eq!(json(&out)["records"], 0);
    assert_eq!(json(&out)["bytes_skipped"], 5000);
    assert!(
        err.contains("warning") && err.contains("no MAVLink records"),
        "{err}"
    );
    // A missing file: non-zero, naming it.
    let missing = dir.join("nope.tlog");
    let (rc, _, err) = avoharvest(&["log", "summary", missing.to_str().unwrap()]);
    assert_ne!(rc, 0);
    assert!(
        err.contains("nope.tlog") && err.contains("cannot open"),
        "{err}"
    );
}

/// `--plot DIR` on a log with the companion's lines but no telemetry: the summary as without
/// it, the timeline drawn into a directory it creates, the figures it cannot draw named on
/// stderr; a directory it cannot create fails, naming it.
#[test]
fn log_summary_plots_what_the_log_has_and_says_what_it_skipped() {
    let dir = TempDir::new("logplot");
    let path = dir.join("flight.tlog");
    small_tlog(&path);
    let plots = dir.join("new/plots");
    let (rc, out, err) = avoharvest(&[
        "log",
        "summary",
        path.to_str().unwrap(),
        "--json",
        "--plot",
        plots.to_str().unwrap(),
    ]);
    assert_eq!(rc, 0, "{err}");
    assert_eq!(json(&out)["fruits_seen"], 1);
    let timeline = plots.join("timeline.png");
    assert!(
        err.contains(&format!("plot: wrote {}", timeline.display())),
        "{err}"
    );
    let img = image::open(&timeline)
        .unwrap_or_else(|e| panic!("{}: {e}", timeline.display()))
        .to_rgb8();
    assert!(
        img.width() > 1000 && img.height() > 200,
        "{:?}",
        img.dimensions()
    );
    for skipped in ["track.png", "altitude.png", "attitude.png"] {
        let p = plots.join(skipped);
        assert!(!p.exists(), "{}", p.display());
        assert!(
            err.contains(&format!("plot: skipped {}: no ", p.display())),
            "{skipped}: {err}"
        );
    }
    // Under a file: no directory there.
    let under_file = dir.join("flight.tlog/plots");
    let (rc, _, err) = avoharvest(&[
        "log",
        "summary",
        path.to_str().unwrap(),
        "--plot",
        under_file.to_str().unwrap(),
    ]);
    assert_ne!(rc, 0);
    assert!(err.contains(under_file.to_str().unwrap()), "{err}");
}
