//! `avoharvest`: the companion application's command line.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use nalgebra::Point3;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use avoharvest::mission::file::load_missions;
use avoharvest::model::robot::ArmId;
use avoharvest::{load_robot, load_validated, plot};

mod cli;

#[derive(Parser)]
#[command(
    name = "avoharvest",
    version,
    about = "Companion software for a bimanual avocado-harvesting drone"
)]
struct Cli {
    /// Configuration file (YAML); the built-in config/default.yaml when omitted.
    #[arg(long, global = true, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Compute threads shared by the detector and the workspace build (default:
    /// AVOHARVEST_THREADS, else one per core).
    #[arg(long, global = true, value_name = "N", value_parser = thread_count())]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum Arm {
    Gripper,
    Fixer,
}

impl From<Arm> for ArmId {
    fn from(a: Arm) -> Self {
        match a {
            Arm::Gripper => ArmId::Gripper,
            Arm::Fixer => ArmId::Fixer,
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Validate a configuration file and the mission files it lists, and print a short
    /// summary; non-zero exit when either is unusable.
    CheckConfig {
        /// The file to check.
        file: PathBuf,
        /// Machine-readable output.
        #[arg(long)]
        json: bool,
    },
    /// Forward kinematics: staging-point pose for joint angles.
    Fk {
        /// Which arm.
        #[arg(long, value_enum)]
        arm: Arm,
        /// Comma-separated joint angles, e.g. 0.1,-0.2,0.3 (radians unless --deg).
        #[arg(long, allow_hyphen_values = true)]
        joints: String,
        /// Angles are in degrees.
        #[arg(long)]
        deg: bool,
        /// Machine-readable output.
        #[arg(long)]
        json: bool,
    },
    /// Inverse kinematics: collision-free joint angles that put the staging point at a target.
    Ik {
        /// Which arm.
        #[arg(long, value_enum)]
        arm: Arm,
        /// Target in the arm base frame, mm: x,y,z.
        #[arg(long, allow_hyphen_values = true)]
        target_mm: String,
        /// Machine-readable output.
        #[arg(long)]
        json: bool,
    },
    /// Plan both arms for one fruit: staging, approach poses, collision-checked trajectories;
    /// or why not and how to move the vehicle (body frame). Exits 0 either way.
    Plan {
        /// Fruit centre in the arm base frame, mm: x,y,z.
        #[arg(long, allow_hyphen_values = true)]
        target_arm_mm: String,
        /// Vehicle attitude, deg: roll,pitch,yaw (body FRD -> NED); level when omitted.
        #[arg(long, allow_hyphen_values = true, default_value = "0,0,0")]
        attitude_deg: String,
        /// Machine-readable output.
        #[arg(long)]
        json: bool,
    },
    /// Run the companion service: link to the flight controller, answer the ground station.
    /// Ctrl-C stops commanding, stows the arms and exits.
    Run {
        /// Flight-controller connection (overrides link.fc), e.g. serial:/dev/ttyACM0:921600.
        #[arg(long, value_name = "CONNECTION")]
        fc: Option<String>,
        /// Write the telemetry log here (overrides link.tlog_dir).
        #[arg(long, value_name = "PATH")]
        tlog: Option<PathBuf>,
        /// An Ultralytics YOLOv8-seg ONNX export for the missions' detector; the built-in
        /// avocado model when omitted. Checked before anything connects.
        #[arg(long, value_name = "FILE.onnx")]
        model: Option<PathBuf>,
    },
    /// Detect and locate fruit in one RGB-D frame: poses in the camera and arm frames, closest
    /// first, and whether the arms can harvest each from where the vehicle is.
    Perceive(cli::perceive::PerceiveArgs),
    /// Task-feasible workspace analysis: volumes, self-collision, camera coverage.
    Workspace {
        /// Voxel edge in mm (overrides workspace.resolution_mm).
        #[arg(long)]
        resolution_mm: Option<f64>,
        /// Machine-readable output.
        #[arg(long)]
        json: bool,
        /// Draw the workspace to this PNG file.
        #[arg(long, value_name = "FILE.png")]
        plot: Option<PathBuf>,
    },
    /// Bench commands for LX-16A servos on a serial bus: scan, read, move, torque.
    Servo(cli::servo::ServoArgs),
    /// Flight logs after the flight: `log summary FILE.tlog [--json]`.
    Log(cli::log::LogArgs),
    /// Watch a harvest live from a ground-station stream (listening only): the vehicle, the
    /// companion, the alarms; `--plain` prints a status line a second instead.
    Monitor(cli::monitor::MonitorArgs),
}

/// `--threads`: a clap error for a count the compute pool would refuse.
fn thread_count() -> clap::builder::RangedU64ValueParser<usize> {
    clap::builder::RangedU64ValueParser::new().range(1..=avoharvest::threads::MAX_THREADS as u64)
}

fn parse_list(what: &str, s: &str, allowed: &[usize]) -> Result<Vec<f64>> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| {
            let t = t.trim();
            t.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .with_context(|| format!("{what}: '{t}' is not a finite number"))
        })
        .collect::<Result<_>>()?;
    if !allowed.contains(&v.len()) {
        let want: Vec<String> = allowed.iter().map(|n| n.to_string()).collect();
        bail!(
            "{what}: expected {} comma-separated values, got {}",
            want.join(" or "),
            v.len()
        );
    }
    Ok(v)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // The monitor's dashboard owns the terminal: a log line there would tear it.
    let quiet = matches!(&cli.command, Command::Monitor(a) if a.draws());
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(move || -> Box<dyn std::io::Write> {
            if quiet {
                Box::new(std::io::sink())
            } else {
                Box::new(std::io::stderr())
            }
        })
        // Colour only on a terminal: logs and pipes get plain text.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    // Sized before anything computes: the pool is made once, on first use.
    if let Some(n) = cli.threads {
        if let Err(e) = avoharvest::threads::init_shared(n) {
            eprintln!("error: --threads: {e}");
            return ExitCode::FAILURE;
        }
    }
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::CheckConfig { file, json } => check_config(file, json),
        Command::Fk {
            arm,
            joints,
            deg,
            json,
        } => fk(cli.config, arm.into(), &joints, deg, json),
        Command::Ik {
            arm,
            target_mm,
            json,
        } => ik(cli.config, arm.into(), &target_mm, json),
        Command::Workspace {
            resolution_mm,
            json,
            plot: plot_path,
        } => workspace(cli.config, resolution_mm, json, plot_path),
        Command::Run { fc, tlog, model } => run_service(cli.config, fc, tlog, model),
        Command::Plan {
            target_arm_mm,
            attitude_deg,
            json,
        } => plan(cli.config, &target_arm_mm, &attitude_deg, json),
        Command::Perceive(a) => cli::perceive::run(cli.config, &a),
        Command::Servo(a) => cli::servo::run(a),
        Command::Log(a) => cli::log::run(a),
        Command::Monitor(a) => cli::monitor::run(a, cli.config.as_deref()),
    }
}

fn check_config(file: PathBuf, json: bool) -> Result<()> {
    let v = load_validated(Some(&file), None)?;
    // The planner's own checks need the built robot (the drop pose against the chassis).
    let planner = v.planner()?;
    let p = planner.config();
    let seq = v.config.harvest.sequence();
    let s = v.workspace.summary();
    let (h, vf) = v.robot.camera.fov_deg();
    // The entries are the configuration's keys: the error names this file, then the entry.
    let missions = load_missions(&v.config.missions, file.parent())
        .with_context(|| file.display().to_string())?;
    let listed = v.config.missions.iter().zip(&missions);
    if json {
        let missions: Vec<_> = listed
            .enumerate()
            .map(|(i, (entry, m))| {
                json!({"index": i + 1, "name": m.name, "file": entry, "stations": m.stations.len(),
                       "max_fruits": m.max_fruits, "end": m.end})
            })
            .collect();
        println!(
            "{}",
            json!({"file": file.display().to_string(), "valid": true, "chassis_shapes": v.config.chassis.shapes.len(),
                   "camera_fov_deg": [h, vf], "workspace": s,
                   "harvest": {"joint_speed_deg_s": p.joint_speed_deg_s, "standoff_mm": p.standoff_mm,
                               "fix_delay_s": seq.fix_delay_s, "compensate": seq.compensate},
                   "missions": missions})
        );
    } else {
        println!("{}: OK", file.display());
        println!("  arms: gripper 3 DoF, fixer 4 DoF; stowed poses collision-free");
        println!("  chassis: {} shapes", v.config.chassis.shapes.len());
        println!("  camera: {:.1} x {:.1} deg field of view", h, vf);
        println!(
            "  task-feasible: {:.2} L, {:.2} L of it visible to the camera ({} mm voxels)",
            s.task_feasible_l, s.task_feasible_visible_l, s.resolution_mm
        );
        println!(
            "  harvest: joints at <= {} deg/s, stand-off {} mm (>= {}), fix delay {} s, \
             attitude compensation {}; drop pose clear",
            p.joint_speed_deg_s,
            p.standoff_mm,
            p.min_standoff_mm,
            seq.fix_delay_s,
            if seq.compensate { "on" } else { "off" }
        );
        println!("  missions: param1 = 0 harvests where the vehicle is");
        for (i, (entry, m)) in listed.enumerate() {
            let fruits = match m.max_fruits {
                0 => "no fruit limit".to_string(),
                n => format!("at most {n} fruits"),
            };
            println!(
                "    {} = {} ({entry}): {} station(s), {fruits}, then {}",
                i + 1,
                m.name,
                m.stations.len(),
                m.end
            );
        }
    }
    Ok(())
}

fn fk(config: Option<PathBuf>, arm: ArmId, joints: &str, deg: bool, json: bool) -> Result<()> {
    let mut q = parse_list("--joints", joints, &[arm.dof()])?;
    if deg {
        q.iter_mut().for_each(|a| *a = a.to_radians());
    }
    let (_, robot, _) = load_robot(config.as_deref())?;
    let model = robot.arm(arm);
    let (t, within) = (model.fk(&q), model.within_limits(&q));
    let p = t.translation.vector;
    let r = t.rotation.matrix();
    let rot: Vec<[f64; 3]> = (0..3).map(|i| [r[(i, 0)], r[(i, 1)], r[(i, 2)]]).collect();
    if json {
        println!(
            "{}",
            json!({"arm": arm.name(), "joints_rad": q, "position_mm": [p.x, p.y, p.z], "rotation": rot,
                   "within_limits": within})
        );
    } else {
        println!(
            "{} staging point: ({:.3}, {:.3}, {:.3}) mm",
            arm.name(),
            p.x,
            p.y,
            p.z
        );
        for row in &rot {
            println!("  [{:>8.5} {:>8.5} {:>8.5}]", row[0], row[1], row[2]);
        }
        if !within {
            println!("  warning: joints outside the configured limits");
        }
    }
    Ok(())
}

fn ik(config: Option<PathBuf>, arm: ArmId, target: &str, json: bool) -> Result<()> {
    let t = parse_list("--target-mm", target, &[3])?;
    let p = Point3::new(t[0], t[1], t[2]);
    let (_, robot, _) = load_robot(config.as_deref())?;
    let result = robot.solve(arm, &p).map(|s| (s.q.to_vec(), s.error_mm));
    match (result, json) {
        (Ok((q, err)), true) => println!(
            "{}",
            json!({"arm": arm.name(), "reachable": true, "joints_rad": q, "error_mm": err})
        ),
        (Ok((q, err)), false) => {
            let deg: Vec<String> = q.iter().map(|a| format!("{:.2}", a.to_degrees())).collect();
            println!("{} reaches ({}, {}, {}) mm", arm.name(), t[0], t[1], t[2]);
            println!(
                "  joints: [{}] deg, position error {:.2e} mm",
                deg.join(", "),
                err
            );
        }
        (Err(e), true) => println!(
            "{}",
            json!({"arm": arm.name(), "reachable": false, "reason": e.to_string()})
        ),
        (Err(e), false) => println!(
            "{} cannot reach ({}, {}, {}) mm: {e}",
            arm.name(),
            t[0],
            t[1],
            t[2]
        ),
    }
    Ok(())
}

fn plan(config: Option<PathBuf>, target: &str, attitude: &str, json: bool) -> Result<()> {
    let t = parse_list("--target-arm-mm", target, &[3])?;
    let a = parse_list("--attitude-deg", attitude, &[3])?;
    let fruit = Point3::new(t[0], t[1], t[2]);
    let att = nalgebra::UnitQuaternion::from_euler_angles(
        a[0].to_radians(),
        a[1].to_radians(),
        a[2].to_radians(),
    );
    let v = load_validated(config.as_deref(), None)?;
    let planner = v.planner()?;
    let current = [ArmId::Gripper, ArmId::Fixer].map(|id| v.robot.arm(id).home());
    let start = std::time::Instant::now();
    let result = planner.plan(&fruit, &att, current);
    let plan_ms = start.elapsed().as_secs_f64() * 1e3;
    let p3 = |p: &Point3<f64>| [p.x, p.y, p.z];
    match (result, json) {
        (Ok(p), true) => {
            let arm = |a: &avoharvest::plan::ArmPlan| json!({"staging_joints_rad": a.staging.to_vec(), "staging_mm": p3(&a.staging_mm)});
            println!(
                "{}",
                json!({"feasible": true, "gripper": arm(&p.gripper), "fixer": arm(&p.fixer),
                       "peduncle_mm": p3(&p.peduncle_mm), "duration_s": p.duration_s, "plan_ms": plan_ms})
            );
        }
        (Ok(p), false) => {
            println!(
                "feasible: planned in {plan_ms:.2} ms, nominal cycle {:.2} s",
                p.duration_s
            );
            for (name, a) in [("gripper", &p.gripper), ("fixer", &p.fixer)] {
                let deg: Vec<String> = a
                    .staging
                    .iter()
                    .map(|q| format!("{:.1}", q.to_degrees()))
                    .collect();
                let s = a.staging_mm;
                println!(
                    "  {name}: stages at ({:.1}, {:.1}, {:.1}) mm, joints [{}] deg",
                    s.x,
                    s.y,
                    s.z,
                    deg.join(", ")
                );
            }
            let q = p.peduncle_mm;
            println!("  peduncle: ({:.1}, {:.1}, {:.1}) mm", q.x, q.y, q.z);
            for s in &p.schedule {
                println!(
                    "  {:>5.2}-{:>5.2} s  {} {:?}",
                    s.start_s,
                    s.end_s,
                    s.arm.name(),
                    s.phase
                );
            }
        }
        (Err(e), true) => {
            let d = e.reposition_body_m;
            println!(
                "{}",
                json!({"feasible": false, "reason": e.reason.to_string(),
                       "reposition_body_m": [d.x, d.y, d.z], "plan_ms": plan_ms})
            );
        }
        (Err(e), false) => {
            let d = e.reposition_body_m;
            println!("not feasible ({plan_ms:.2} ms): {}", e.reason);
            println!(
                "  move the vehicle by ({:.3}, {:.3}, {:.3}) m (body frame)",
                d.x, d.y, d.z
            );
        }
    }
    Ok(())
}

fn workspace(
    config: Option<PathBuf>,
    res: Option<f64>,
    json: bool,
    plot_path: Option<PathBuf>,
) -> Result<()> {
    if let Some(r) = res {
        if !(2.0..=100.0).contains(&r) {
            bail!("--resolution-mm must be in [2, 100] mm (got {r})");
        }
    }
    let v = load_validated(config.as_deref(), res)?;
    let map = v.workspace;
    let s = map.summary();
    if let Some(path) = &plot_path {
        plot::draw_workspace(&map, &v.robot, path)
            .with_context(|| format!("drawing {}", path.display()))?;
    }
    if json {
        println!("{}", serde_json::to_string(&s)?);
        return Ok(());
    }
    println!(
        "Workspace at {} mm voxels (built in {:.0} ms)",
        s.resolution_mm, s.build_ms
    );
    println!(
        "  gripper reach, collision-free: {:>7.2} L",
        s.gripper_reach_l
    );
    println!(
        "  fixer reach, collision-free:   {:>7.2} L",
        s.fixer_reach_l
    );
    println!(
        "  task-feasible fruit positions: {:>7.2} L",
        s.task_feasible_l
    );
    println!(
        "  ... visible to the camera:     {:>7.2} L",
        s.task_feasible_visible_l
    );
    println!(
        "  lost to chassis collision: {:.1} % (gripper {:.1} %, fixer {:.1} %)",
        100.0 * s.self_collision_fraction,
        100.0 * s.gripper_collision_fraction,
        100.0 * s.fixer_collision_fraction
    );
    if let Some(b) = s.best_visible_mm {
        println!(
            "  deepest visible task-feasible point: ({:.0}, {:.0}, {:.0}) mm",
            b[0], b[1], b[2]
        );
    }
    if let Some(p) = plot_path {
        println!("  figure: {}", p.display());
    }
    Ok(())
}

/// The detector `run` and `perceive` use: the model at `path` (an Ultralytics YOLOv8-seg ONNX
/// export, run at 640x640 when its input is dynamic), else the built-in avocado model.
fn load_detector(
    path: Option<&Path>,
    settings: avoharvest::perception::decode::DecodeSettings,
) -> Result<avoharvest::perception::detector::Detector> {
    use avoharvest::perception::detector::Detector;
    let detector = match path {
        Some(p) => Detector::load(p, (640, 640), settings),
        None => Detector::builtin(settings),
    };
    // The message already names the OS error: not again as its source.
    detector.map_err(|e| anyhow::anyhow!("{e}"))
}

/// Resolves at the first Ctrl-C (SIGINT), SIGTERM (what `systemctl stop`, `docker stop` and
/// `kill` send) or SIGHUP (the terminal or SSH session closed), naming it: each ends the
/// service the same safe way (setpoints stop, the arms stow, the log is flushed), where the
/// default action of the last two would kill it with the arms wherever they are.
async fn stop_signal() -> std::io::Result<&'static str> {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        let mut term = signal(SignalKind::terminate())?;
        let mut hup = signal(SignalKind::hangup())?;
        tokio::select! {
            r = tokio::signal::ctrl_c() => r.map(|()| "SIGINT"),
            _ = term.recv() => Ok("SIGTERM"),
            _ = hup.recv() => Ok("SIGHUP"),
        }
    }
    #[cfg(not(unix))]
    {
        tokio::signal::ctrl_c().await.map(|()| "Ctrl-C")
    }
}

fn run_service(
    config: Option<PathBuf>,
    fc: Option<String>,
    tlog: Option<PathBuf>,
    model: Option<PathBuf>,
) -> Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    // Ctrl-C (and SIGTERM, SIGHUP: see `stop_signal`) is caught from the start, not only
    // once the link runs: the configuration check builds the workspace (seconds), and a stop
    // during it must end the process cleanly too. One future serves the whole run: it
    // installs the handlers when first polled and keeps a signal that arrives while nothing
    // waits on it.
    let mut ctrl_c = Box::pin(stop_signal());
    let path = config.clone();
    let model_label = model.clone();
    let checked = rt.block_on(async {
        let check = async {
            let (tx, rx) = tokio::sync::oneshot::channel();
            // On its own thread, so that an interrupted process exits without waiting for it.
            // The detector first: a bad --model fails in a second, not after the workspace
            // build, and before anything connects.
            std::thread::spawn(move || {
                let checked = load_detector(
                    model.as_deref(),
                    avoharvest::perception::decode::DecodeSettings::default(),
                )
                .and_then(|d| Ok((d, load_validated(path.as_deref(), None)?)));
                // Nobody listens any more only when interrupted.
                let _ = tx.send(checked);
            });
            rx.await.context("the configuration check stopped")
        };
        tokio::select! {
            // Polled in this order: the handler is in place before the check starts.
            biased;
            r = &mut ctrl_c => r.context("installing the signal handlers").map(|_| None),
            v = check => v.map(Some),
        }
    })?;
    let Some(v) = checked else {
        eprintln!(
            "avoharvest: interrupted while checking the configuration; nothing started, stopping"
        );
        return Ok(());
    };
    let (detector, mut v) = v?;
    let model_name = model_label.map_or(
        avoharvest::perception::detector::BUILTIN_MODEL_NAME.to_string(),
        |p| p.display().to_string(),
    );
    let source = config
        .as_ref()
        .map_or(avoharvest::config::BUILTIN_NAME.to_string(), |p| {
            p.display().to_string()
        });
    if let Some(fc) = fc {
        fc.parse::<avoharvest::io::address::LinkAddress>()
            .context("--fc")?;
        v.config.link.fc = fc;
    }
    let link_cfg = v.config.link.clone();
    let params = match &link_cfg.params_file {
        Some(f) => avoharvest::params::Params::load(std::path::Path::new(f))?,
        None => avoharvest::params::Params::defaults(),
    };
    let tlog_path = tlog.or_else(|| {
        link_cfg.tlog_dir.as_ref().map(|d| {
            let secs = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs());
            PathBuf::from(d).join(format!("avoharvest-{secs}.tlog"))
        })
    });
    // Missions are checked before anything starts (the log included): a bad file is an error
    // now, not at the operator's first start in the field.
    let missions = load_missions(&v.config.missions, config.as_deref().and_then(Path::parent))?;
    let tlog = tlog_path
        .as_deref()
        .map(avoharvest::tlog::TlogWriter::create)
        .transpose()?;
    let pipeline = avoharvest::perception::pipeline::Pipeline::new(detector, v.clone());
    let names: Vec<String> = missions
        .iter()
        .enumerate()
        .map(|(i, m)| format!("{} = {}", i + 1, m.name))
        .collect();
    rt.block_on(async move {
        let clock = avoharvest::time::system_clock();
        let v = std::sync::Arc::new(v);
        let mut companion = avoharvest::mission::engine::start(
            clock,
            v.clone(),
            std::sync::Arc::new(pipeline),
            missions,
            params,
            tlog,
        )
        .await?;
        let link = companion.link.clone();
        eprintln!(
            "avoharvest: config {source}, detector {model_name}, flight controller {}",
            link_cfg.fc
        );
        if let Some(p) = &tlog_path {
            eprintln!("avoharvest: logging every packet to {}", p.display());
        }
        eprintln!(
            "avoharvest: missions (MAV_CMD_USER_1 param1): 0 = harvest here{}{}; camera {} and servos {} are opened at the first start. Ctrl-C stops.",
            if names.is_empty() { "" } else { ", " },
            names.join(", "),
            v.config.camera.stream,
            v.config.servos.port
        );
        // Display events may be missed by a slow terminal; safety comes from the watch.
        let mut events = link.events();
        let mut safety = link.watch_safety();
        let mut stops_seen = safety.borrow().stops;
        let mut mission_running = false;
        loop {
            tokio::select! {
                sig = &mut ctrl_c => {
                    if let Ok(name) = sig {
                        eprintln!("avoharvest: {name}: stopping");
                    }
                    break;
                }
                e = events.recv() => match e {
                    Ok(e) => eprintln!("avoharvest: {e:?}"),
                    Err(tokio::sync::broadcast::error::RecvError::Lagged(n)) => {
                        eprintln!("avoharvest: {n} link events not shown");
                    }
                    Err(_) => break,
                },
                Some(e) = companion.events.recv() => match e {
                    avoharvest::mission::engine::EngineEvent::Note(n) => {
                        mission_running = true;
                        eprintln!("avoharvest: [{:6.1} s] {}: {}", n.t_s, n.phase, n.text);
                    }
                    avoharvest::mission::engine::EngineEvent::Report(r) => {
                        mission_running = false;
                        eprintln!(
                            "avoharvest: mission '{}' ended ({:?}): {} harvested, {} attempted, {} seen",
                            r.mission, r.end, r.harvested, r.attempted, r.seen
                        );
                    }
                },
                changed = safety.changed() => {
                    if changed.is_err() {
                        break;
                    }
                    let s = safety.borrow_and_update().clone();
                    let new_stop = s.stopped_since(stops_seen);
                    if let Some(stop) = s.last_stop.as_ref().filter(|_| new_stop) {
                        eprintln!("avoharvest: safety stop: {}; not commanding, arms stowing", stop.reason);
                    }
                    stops_seen = s.stops;
                }
            }
        }
        // The link's stop first (setpoints end at once), then the running mission sees it,
        // aborts its harvest and stows: wait for that before exiting.
        link.shutdown().await;
        if mission_running {
            eprintln!("avoharvest: stopping: setpoints stopped; waiting for the arms to stow");
            let stowed = tokio::time::timeout(std::time::Duration::from_secs(10), async {
                while let Some(e) = companion.events.recv().await {
                    if let avoharvest::mission::engine::EngineEvent::Report(r) = e {
                        return Some(r);
                    }
                }
                None
            })
            .await;
            match stowed {
                Ok(Some(r)) => eprintln!("avoharvest: mission '{}' ended ({:?})", r.mission, r.end),
                _ => eprintln!("avoharvest: the mission did not report within 10 s"),
            }
        }
        eprintln!("avoharvest: stopped: setpoints stopped, arms stowed, log flushed");
        Ok::<(), anyhow::Error>(())
    })
}
