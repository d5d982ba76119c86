//! `avoharvest perceive ...`: detect and locate fruit in one recorded RGB-D frame, and time
//! the pipeline (`--repeat`) and each node of the network (`--profile`) on it.

use anyhow::{bail, Context, Result};
use nalgebra::Point3;
use serde_json::json;
use std::path::PathBuf;

use avoharvest::load_validated;
use avoharvest::perception::detector::profile::{self, NodeTime};
use avoharvest::perception::detector::Detector;
use avoharvest::perception::pipeline::{median, Pipeline, Timing};
use avoharvest::perception::source::RgbdFrame;

/// Runs `--profile` times the network when `--repeat` does not say.
const PROFILE_RUNS: usize = 30;
/// Nodes `--profile` prints by name (its JSON has them all).
const PROFILE_NODES: usize = 10;

/// Arguments of `perceive`.
#[derive(clap::Args)]
pub struct PerceiveArgs {
    /// Colour image (PNG, RGB8).
    #[arg(long, value_name = "FILE.png")]
    color: PathBuf,
    /// Depth aligned to colour (16-bit PNG; units from the intrinsics file).
    #[arg(long, value_name = "FILE.png")]
    depth: PathBuf,
    /// Colour intrinsics (width, height, fx, fy, cx, cy, depth_scale_m).
    #[arg(long, value_name = "FILE.yaml")]
    intrinsics: PathBuf,
    /// An Ultralytics YOLOv8-seg ONNX export; the built-in avocado model when omitted.
    #[arg(long, value_name = "FILE.onnx")]
    model: Option<PathBuf>,
    /// Minimum detection score.
    #[arg(long, default_value_t = 0.25)]
    conf: f32,
    /// NMS IoU threshold.
    #[arg(long, default_value_t = 0.7)]
    iou: f32,
    /// Machine-readable output.
    #[arg(long)]
    json: bool,
    /// Draw masks, boxes and pose axes over the image to this PNG.
    #[arg(long, value_name = "OUT.png")]
    overlay: Option<PathBuf>,
    /// Time the pipeline: after the usual (cold) run, N more on the same frame; the times are
    /// then each stage's median over those N, with the cold run's total beside them.
    #[arg(long, value_name = "N", value_parser = run_count)]
    repeat: Option<usize>,
    /// Time each node of the network as well, over N more runs of it (`--repeat N`, else
    /// 30): the median per kind of operation and the slowest nodes.
    #[arg(long)]
    profile: bool,
}

/// `--repeat`: a number of runs, at least one.
fn run_count(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(0) => Err("at least 1 run is needed".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(e.to_string()),
    }
}

/// Runs `perceive` with the global `--config`.
pub fn run(config: Option<PathBuf>, a: &PerceiveArgs) -> Result<()> {
    use avoharvest::perception::{decode::DecodeSettings, overlay, source::load_frame_files};
    for (name, v) in [("--conf", a.conf), ("--iou", a.iou)] {
        if !(v > 0.0 && v < 1.0) {
            bail!("{name} must be in (0, 1) (got {v})");
        }
    }
    let frame = load_frame_files(&a.color, &a.depth, &a.intrinsics)?;
    let settings = DecodeSettings {
        conf: a.conf,
        iou: a.iou,
        ..DecodeSettings::default()
    };
    let v = load_validated(config.as_deref(), None)?;
    let detector = crate::load_detector(a.model.as_deref(), settings)?;
    let pipeline = Pipeline::new(detector, v);
    let out = pipeline.run(&frame)?;
    // The cold run answers (fruits, overlay); the warm runs only time the same work again.
    let warm = match a.repeat {
        Some(n) => Some(warm_timing(&pipeline, &frame, n)?),
        None => None,
    };
    let nodes = match a.profile {
        true => Some(profile_runs(
            &pipeline,
            &frame,
            a.repeat.unwrap_or(PROFILE_RUNS),
        )?),
        false => None,
    };
    if let Some(path) = &a.overlay {
        let camera = pipeline.camera_for(frame.intrinsics);
        overlay::draw(&frame.color, &camera, &out.instances, &out.located.fruits)?
            .save(path)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let r3 = |p: &Point3<f64>| [p.x, p.y, p.z].map(|c| (c * 1e4).round() / 1e4);
    if a.json {
        let fruits: Vec<_> = out
            .located
            .fruits
            .iter()
            .map(|f| {
                json!({
                    "score": f.score,
                    "class": f.class,
                    "bbox_px": f.bbox_px,
                    "mask_area_px": f.mask_area_px,
                    "position_cam_m": r3(&f.pose.center_m),
                    "position_arm_m": r3(&f.position_arm_m),
                    "euler_rad": f.pose.euler_rad,
                    "size_mm": f.pose.extents_m.map(|e| (e * 1e4).round() / 10.0),
                    "longest_mm": (f.longest_mm() * 10.0).round() / 10.0,
                    "partly_hidden": f.partly_hidden(),
                    "feasible": f.feasible,
                    "peduncle": match &f.peduncle {
                        Ok(p) => json!({
                            "grasp_cam_m": r3(&p.grasp_m),
                            "grasp_arm_m": f.peduncle_arm_m.as_ref().map(r3),
                        }),
                        Err(e) => json!({"reason": e.to_string()}),
                    },
                })
            })
            .collect();
        let unlocated: Vec<_> = out
            .located
            .rejected
            .iter()
            .map(|(b, why)| json!({"bbox_px": b, "reason": why}))
            .collect();
        let mut v = json!({"fruits": fruits, "unlocated": unlocated});
        match warm {
            None => v["timing_ms"] = timing_json(&out.timing),
            Some(t) => {
                v["timing_ms"] = timing_json(&t);
                v["first_total"] = json!(round_ms(out.timing.total));
                v["repeat"] = json!(a.repeat);
                v["threads"] = json!(pipeline.detector.threads());
            }
        }
        if let Some(runs) = &nodes {
            v["profile"] = profile_json(&pipeline.detector, runs);
        }
        println!("{v}");
        return Ok(());
    }
    let (w, h) = pipeline.detector.input_size();
    println!(
        "{} fruit(s) located, {} detection(s) without a pose (model input {w}x{h})",
        out.located.fruits.len(),
        out.located.rejected.len()
    );
    for (n, f) in out.located.fruits.iter().enumerate() {
        let c = f.pose.center_m;
        let p = f.position_arm_m * 1e3;
        println!(
            "  {}. score {:.2}  camera ({:.3}, {:.3}, {:.3}) m  arm ({:.0}, {:.0}, {:.0}) mm  {}",
            n + 1,
            f.score,
            c.x,
            c.y,
            c.z,
            p.x,
            p.y,
            p.z,
            if f.feasible {
                "harvestable here"
            } else {
                "needs a reposition"
            }
        );
    }
    for (b, why) in &out.located.rejected {
        println!("  box {b:?}: {why}");
    }
    let t = warm.unwrap_or(out.timing);
    println!(
        "  time: preprocess {:.1} ms, inference {:.1} ms, postprocess {:.1} ms, pose {:.2} ms, total {:.1} ms",
        t.preprocess, t.inference, t.postprocess, t.pose, t.total
    );
    if let Some(n) = a.repeat {
        println!(
            "  (medians of {n} warm {}, network on {} {}; the cold run took {:.1} ms)",
            if n == 1 { "run" } else { "runs" },
            pipeline.detector.threads(),
            if pipeline.detector.threads() == 1 {
                "thread"
            } else {
                "threads"
            },
            out.timing.total
        );
    }
    if let Some(runs) = &nodes {
        print_profile(&pipeline.detector, runs);
    }
    Ok(())
}

/// Each stage's median over `n` more runs of `pipeline` on `frame`. A line on stderr every
/// 10 runs of a long series says it is still going, leaving stdout to the result.
fn warm_timing(pipeline: &Pipeline, frame: &RgbdFrame, n: usize) -> Result<Timing> {
    let mut runs = Vec::with_capacity(n);
    for i in 1..=n {
        runs.push(pipeline.run(frame)?.timing);
        if n >= 20 && i % 10 == 0 {
            eprintln!(
                "perceive: {i}/{n} warm runs, last total {:.1} ms",
                runs[i - 1].total
            );
        }
    }
    Timing::median(&runs).context("--repeat: no warm run")
}

/// Milliseconds to the microsecond, as the JSON prints them.
fn round_ms(v: f64) -> f64 {
    (v * 1e3).round() / 1e3
}

fn timing_json(t: &Timing) -> serde_json::Value {
    json!({
        "preprocess": round_ms(t.preprocess),
        "inference": round_ms(t.inference),
        "postprocess": round_ms(t.postprocess),
        "pose": round_ms(t.pose),
        "total": round_ms(t.total),
    })
}

/// The network run `n` more times on `frame`, each node timed ([`NodeTime`]); a line on
/// stderr every 10 runs of a long series, as for `--repeat`.
fn profile_runs(pipeline: &Pipeline, frame: &RgbdFrame, n: usize) -> Result<Vec<Vec<NodeTime>>> {
    let k = frame.intrinsics;
    let det = &pipeline.detector;
    let mut runs = Vec::with_capacity(n);
    for i in 1..=n {
        let input = det.preprocess(&frame.color, (k.width, k.height))?;
        runs.push(det.infer_profiled(input)?.1);
        if n >= 20 && i % 10 == 0 {
            eprintln!("perceive: {i}/{n} profiled runs of the network");
        }
    }
    Ok(runs)
}

/// The median over `runs` of the network's time as the sum of its nodes' (ms).
fn network_ms(runs: &[Vec<NodeTime>]) -> f64 {
    let mut sums: Vec<f64> = runs.iter().map(|r| r.iter().map(|n| n.ms).sum()).collect();
    median(&mut sums).unwrap_or(0.0)
}

/// `--profile`'s JSON: each kind of operation, then every node, slowest first.
fn profile_json(det: &Detector, runs: &[Vec<NodeTime>]) -> serde_json::Value {
    let ops: Vec<_> = profile::by_op(runs)
        .into_iter()
        .map(|o| json!({"op": o.op, "nodes": o.nodes, "ms": round_ms(o.ms)}))
        .collect();
    let nodes: Vec<_> = profile::slowest(runs, usize::MAX)
        .into_iter()
        .map(|n| {
            json!({
                "node": n.node,
                "name": n.name,
                "op": n.op,
                "shape": n.shape,
                "ms": round_ms(n.ms),
                "info": det.node_info(n.node),
            })
        })
        .collect();
    json!({
        "runs": runs.len(),
        "threads": det.threads(),
        "network_ms": round_ms(network_ms(runs)),
        "ops": ops,
        "nodes": nodes,
    })
}

/// `--profile` for a reader: each kind of operation, then the slowest nodes with what tract
/// says of them.
fn print_profile(det: &Detector, runs: &[Vec<NodeTime>]) {
    let threads = det.threads();
    let total = network_ms(runs);
    println!(
        "  network by kind of operation (medians of {} runs on {threads} thread(s); nodes sum to {total:.1} ms):",
        runs.len()
    );
    for o in profile::by_op(runs) {
        println!(
            "    {:<24} {:>3} node(s) {:>7.2} ms {:>5.1} %",
            o.op,
            o.nodes,
            o.ms,
            100.0 * o.ms / total.max(f64::MIN_POSITIVE)
        );
    }
    println!("  slowest nodes:");
    for n in profile::slowest(runs, PROFILE_NODES) {
        println!(
            "    #{:<4} {:<24} {:<40} {:?} {:.2} ms",
            n.node, n.op, n.name, n.shape, n.ms
        );
        for line in det.node_info(n.node) {
            println!("          {line}");
        }
    }
}
