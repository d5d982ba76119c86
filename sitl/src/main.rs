//! `avoharvest-sitl`: runs parts of the simulated world as processes.

use anyhow::{Context, Result};
use avoharvest::io::address::LinkAddress;
use avoharvest::link::flavour::Flavour;
use avoharvest_sitl::autopilot::{self, AutopilotConfig};
use clap::{Parser, Subcommand, ValueEnum};

#[derive(Parser)]
#[command(
    name = "avoharvest-sitl",
    version,
    about = "AvoHarvest software-in-the-loop simulator"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum Stack {
    Ardupilot,
    Px4,
}

#[derive(Subcommand)]
enum Command {
    /// Serve the simulated RGB-D camera over TCP in the companion's frame protocol.
    Camera {
        /// Address to listen on.
        #[arg(long, default_value = "127.0.0.1:5600")]
        listen: String,
        /// Scene seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Frames per second to each client.
        #[arg(long, default_value_t = 5.0)]
        rate_hz: f64,
        /// Avocados in the scene.
        #[arg(long, default_value_t = 6)]
        fruits: usize,
    },
    /// Write a YOLO-segmentation dataset of rendered orchard frames (80/10/10 split).
    Dataset {
        /// Number of images.
        #[arg(long)]
        n: usize,
        /// Output folder (created).
        #[arg(long)]
        out: std::path::PathBuf,
        /// Base seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// How the frames look: `classic` (the committed model's data) or `random` (per frame
        /// a scene style and look drawn from the documented ranges).
        #[arg(long, value_enum, default_value_t = avoharvest_sitl::dataset::Looks::Random)]
        looks: avoharvest_sitl::dataset::Looks,
    },
    /// The perception robustness suite: recall, false-positive share and centre error of the
    /// whole pipeline on rendered frames of an unseen base seed, per photometric shift
    /// (exposure, white balance, blur, motion blur, noise, saturation), `clean` first, then
    /// per scene factor (shadows, overcast, fruit colour and shape, clusters, hidden fruit,
    /// backgrounds, leaf colour, texture, all at random).
    Robustness {
        /// Base seed of the frames (the committed model was trained on 1; 777 is unseen).
        #[arg(long, default_value_t = avoharvest_sitl::robustness::UNSEEN_BASE_SEED)]
        seed: u64,
        /// Number of frames.
        #[arg(long, default_value_t = 40)]
        frames: usize,
        /// Shifts and scene factors (`scene_...`) to measure, comma-separated (`clean` is
        /// always measured first); the whole suite when omitted.
        #[arg(long, value_delimiter = ',')]
        shifts: Vec<String>,
        /// Print the report as one JSON object.
        #[arg(long)]
        json: bool,
        /// Detector (a YOLOv8-seg ONNX export); the built-in one when omitted.
        #[arg(long, value_name = "FILE")]
        model: Option<std::path::PathBuf>,
    },
    /// Render one RGB-D frame of a seeded orchard scene: color.png, depth.png (16-bit mm),
    /// intrinsics.yaml and truth.json.
    Render {
        /// Scene seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output folder (created).
        #[arg(long)]
        out: std::path::PathBuf,
        /// Camera pose in the scene: x,y,z (m), roll,pitch,yaw (rad) of the optical frame.
        #[arg(long, allow_hyphen_values = true, default_value = "0,0,0,0,0,0")]
        pose: String,
        /// Avocados in the scene.
        #[arg(long, default_value_t = 6)]
        fruits: usize,
        /// How the frame looks: `classic`, or `random` (a scene style and look drawn from the
        /// seed, as `dataset --looks random` draws them).
        #[arg(long, value_enum, default_value_t = avoharvest_sitl::dataset::Looks::Classic)]
        looks: avoharvest_sitl::dataset::Looks,
    },
    /// The SITL mock flight: mock autopilot and companion over a real socket; take off,
    /// approach the tree in bounded steps, hover under the drift guard, land.
    Flight {
        /// Companion configuration (YAML); the built-in config/default.yaml when omitted.
        #[arg(long, value_name = "FILE")]
        config: Option<std::path::PathBuf>,
        /// Telemetry log of the companion's link.
        #[arg(long, default_value = "logs/sitl-flight.tlog")]
        tlog: std::path::PathBuf,
        /// Where the mock sends ground-station traffic ("none" for nowhere).
        #[arg(long, default_value = "udpout:127.0.0.1:14550")]
        gcs: String,
        /// Hover time at the tree (s).
        #[arg(long, default_value_t = 5.0)]
        hover_s: f64,
        /// Wind seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// A mock ArduCopter (or PX4) autopilot with a simulated multicopter.
    Autopilot {
        /// Flight stack to imitate.
        #[arg(long, value_enum, default_value = "ardupilot")]
        flavour: Stack,
        /// Where the companion connects (the autopilot listens here; a tcpin: port serves
        /// every client, so a ground station may connect beside the companion).
        #[arg(long, default_value = "tcpin:127.0.0.1:5760")]
        companion: String,
        /// Where ground stations listen: repeat the option (or separate by commas) for more
        /// than one, each hearing everything; "none" for no GCS link.
        #[arg(
            long,
            value_name = "CONNECTION",
            default_value = "udpout:127.0.0.1:14550",
            value_delimiter = ','
        )]
        gcs: Vec<String>,
        /// Seed of wind and packet loss.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Packet loss on the companion link (0..1).
        #[arg(long, default_value_t = 0.0)]
        loss: f64,
        /// Extra one-way latency on the companion link (ms).
        #[arg(long, default_value_t = 0)]
        latency_ms: u64,
    },
    /// The harvest bench: per trial a seeded branch in front of the arms, the companion's
    /// perception, planner and harvest sequence over emulated LX-16A servos, judged by the
    /// arm and fruit physics.
    Bench {
        /// Companion configuration (YAML); the built-in config/default.yaml when omitted.
        #[arg(long, value_name = "FILE")]
        config: Option<std::path::PathBuf>,
        /// Detector (a YOLOv8-seg ONNX export); the built-in one when omitted.
        #[arg(long, value_name = "FILE")]
        model: Option<std::path::PathBuf>,
        /// Base seed of the scenes (and of the wind with --hover).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Number of trials.
        #[arg(long, default_value_t = 20)]
        trials: usize,
        /// Avocados per scene.
        #[arg(long, default_value_t = 4)]
        fruits: usize,
        /// Fly the vehicle on the mock autopilot in its wind instead of holding it still
        /// (real time).
        #[arg(long)]
        hover: bool,
        /// Turn the attitude and drift compensation off (correcting each arm's move in from
        /// the latest vehicle pose), to measure what it gives.
        #[arg(long)]
        no_compensation: bool,
        /// Keep each trial's frame (`DIR/trial-NNN/`: colour, depth, intrinsics, truth, the
        /// detection overlay), for `avoharvest perceive` to replay.
        #[arg(long, value_name = "DIR")]
        frames: Option<std::path::PathBuf>,
        /// Print the report as one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// The closed-loop demo: a whole harvest mission flown by the companion against the
    /// simulated world (mock autopilot, camera, emulated servos, arm and fruit physics),
    /// connected by real sockets and a pseudo-terminal, started from a ground station.
    Demo {
        /// Companion configuration (YAML); the built-in config/default.yaml when omitted.
        #[arg(long, value_name = "FILE")]
        config: Option<std::path::PathBuf>,
        /// Detector (a YOLOv8-seg ONNX export); the built-in one when omitted.
        #[arg(long, value_name = "FILE")]
        model: Option<std::path::PathBuf>,
        /// Mission file; the built-in demo mission (mission/demo.yaml) when omitted.
        #[arg(long, value_name = "FILE")]
        mission: Option<std::path::PathBuf>,
        /// Seed of the trees and the wind.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Avocados per tree.
        #[arg(long, default_value_t = 6)]
        fruits: usize,
        /// Where summary.json, the companion's .tlog and the figures (flight.png, timeline.png) go.
        #[arg(long, value_name = "DIR", default_value = "logs/demo")]
        report: std::path::PathBuf,
        /// Turn the attitude and drift compensation off, to measure what it gives.
        #[arg(long)]
        no_compensation: bool,
        /// A fault that strikes in the first harvest, the arms out (README, "Faults").
        #[arg(long, value_enum)]
        fault: Option<avoharvest_sitl::demo::Fault>,
        /// Share of frames lost each way on the companion's link to the autopilot (0..0.9).
        #[arg(long, default_value_t = 0.0)]
        link_loss: f64,
        /// Extra one-way delay on that link (ms, at most 2000).
        #[arg(long, default_value_t = 0)]
        latency_ms: u64,
        /// Print the summary as one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Only the simulated world, for attaching `avoharvest run` and a ground station by hand:
    /// the mock autopilot, a tree per mission station, the camera rendering from the flying
    /// vehicle, the LX-16A servos on a pseudo-terminal and the arm and fruit physics, at the
    /// built-in configuration's default addresses. Ctrl-C stops it and prints the verdict.
    Serve {
        /// Companion configuration (YAML) the world is built for (robot, servo map, camera).
        #[arg(long, value_name = "FILE")]
        config: Option<std::path::PathBuf>,
        /// Mission whose stations get a tree; the built-in demo mission when omitted.
        #[arg(long, value_name = "FILE")]
        mission: Option<std::path::PathBuf>,
        /// Seed of the trees and the wind.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Avocados per tree.
        #[arg(long, default_value_t = 6)]
        fruits: usize,
        /// The autopilot's companion port.
        #[arg(long, default_value = "tcpin:127.0.0.1:5760")]
        companion: String,
        /// Ground-station traffic (QGroundControl and MAVProxy listen on UDP 14550): repeat the
        /// option (or separate by commas) for more than one, e.g. a second for
        /// `avoharvest monitor udpin:127.0.0.1:14551`; each hears everything. `none` for none.
        #[arg(
            long,
            value_name = "CONNECTION",
            default_value = "udpout:127.0.0.1:14550",
            value_delimiter = ','
        )]
        gcs: Vec<String>,
        /// Where the camera listens (the configuration's `camera.stream`).
        #[arg(long, default_value = "127.0.0.1:5600")]
        camera: String,
        /// Symbolic link to the servos' pseudo-terminal (the configuration's `servos.port`).
        #[arg(long, value_name = "PATH", default_value = "/tmp/avoharvest-servos")]
        servos: std::path::PathBuf,
    },
    /// LX-16A bus servos on a pseudo-terminal, for `avoharvest servo --port` (prints the
    /// terminal's path; Ctrl-C stops them).
    Servos {
        /// Servo ids on the bus, comma-separated (0..=253).
        #[arg(long, default_value = "1", value_delimiter = ',')]
        ids: Vec<u8>,
        /// Read the master's bytes back to it, as a one-wire adapter does.
        #[arg(long)]
        echo: bool,
        /// Also make a symbolic link to the terminal here (e.g. /tmp/ttyLX16A).
        #[arg(long, value_name = "PATH")]
        link: Option<std::path::PathBuf>,
    },
}

#[tokio::main]
async fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        // Colour only on a terminal: logs and pipes get plain text.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    match Cli::parse().command {
        Command::Camera {
            listen,
            seed,
            rate_hz,
            fruits,
        } => {
            if !(rate_hz > 0.0 && rate_hz <= 60.0) {
                anyhow::bail!("--rate-hz must be in (0, 60] (got {rate_hz})");
            }
            if !(1..=50).contains(&fruits) {
                anyhow::bail!("--fruits must be in 1..=50 (got {fruits})");
            }
            let k = avoharvest::model::camera::Intrinsics::from(
                avoharvest::config::Config::builtin()?.camera.intrinsics,
            );
            let listener = std::net::TcpListener::bind(&listen)
                .with_context(|| format!("listening on {listen}"))?;
            eprintln!(
                "SITL camera on tcp {listen}: {}x{} at {rate_hz} Hz, scene seed {seed}",
                k.width, k.height
            );
            let scene = avoharvest_sitl::orchard::Scene::generate(seed, fruits);
            avoharvest_sitl::camera::serve(
                listener,
                avoharvest::time::system_clock(),
                scene,
                k,
                nalgebra::Isometry3::identity(),
                rate_hz,
                None,
            )?;
            Ok(())
        }
        Command::Dataset {
            n,
            out,
            seed,
            looks,
        } => {
            if n == 0 || n > 1_000_000 {
                anyhow::bail!("--n must be in 1..=1000000 (got {n})");
            }
            let k = avoharvest::model::camera::Intrinsics::from(
                avoharvest::config::Config::builtin()?.camera.intrinsics,
            );
            let t0 = std::time::Instant::now();
            avoharvest_sitl::dataset::write(&out, n, seed, looks, &k, |done, total| {
                let rate = done as f64 / t0.elapsed().as_secs_f64().max(1e-9);
                let eta = (total - done) as f64 / rate;
                eprint!("\r[{done:>6}/{total}] {rate:5.1} img/s, {eta:5.0} s left");
            })?;
            eprintln!();
            let (val, test) = (n / 10 + usize::from(n % 10 > 8), n / 10);
            println!(
                "{}: {n} images ({} train, {val} val, {test} test); data.yaml for Ultralytics",
                out.display(),
                n - val - test
            );
            Ok(())
        }
        Command::Robustness {
            seed,
            frames,
            shifts,
            json,
            model,
        } => {
            use avoharvest_sitl::robustness::{
                evaluate, evaluate_scenes, table, Report, Sample, Shift,
            };
            if !(1..=100_000).contains(&frames) {
                anyhow::bail!("--frames must be in 1..=100000 (got {frames})");
            }
            let (shifts, factors) =
                Shift::parse_selection(&shifts).map_err(|e| anyhow::anyhow!("--shifts: {e}"))?;
            let v = avoharvest::load_validated(None, None)?;
            let k = avoharvest::model::camera::Intrinsics::from(v.config.camera.intrinsics);
            let pipeline = pipeline(&v, model.as_deref())?;
            let t0 = std::time::Instant::now();
            // Rendered one at a time as the evaluator pulls them: one frame in memory.
            let samples = (0..frames).map(|i| Sample::dataset(seed, i, &k));
            let all = frames * (shifts.len() + factors.len());
            let tick = |done: usize| {
                let s = t0.elapsed().as_secs_f64();
                let eta = s / done as f64 * (all - done) as f64;
                eprint!("\r[{done:>6}/{all}] {s:5.0} s, {eta:5.0} s left");
            };
            let mut rows = evaluate(&pipeline, &k, samples, &shifts, |done, _| tick(done))?;
            let before = frames * shifts.len();
            rows.extend(evaluate_scenes(
                &pipeline,
                &k,
                seed,
                frames,
                &factors,
                |done, _| tick(before + done),
            )?);
            eprintln!();
            eprintln!("{all} pipeline runs in {:.0} s", t0.elapsed().as_secs_f64());
            let report = Report {
                seed,
                frames,
                model: model.map_or("builtin".into(), |p| p.display().to_string()),
                rows,
            };
            if json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                println!(
                    "robustness on {frames} frames of base seed {seed}, model {}: fruits more than half visible; found = a detection box with IoU >= 0.5",
                    report.model
                );
                print!("{}", table(&report.rows));
            }
            Ok(())
        }
        Command::Render {
            seed,
            out,
            pose,
            fruits,
            looks,
        } => {
            let v: Vec<f64> = pose
                .split(',')
                .map(|t| t.trim().parse::<f64>().ok().filter(|x| x.is_finite()))
                .collect::<Option<_>>()
                .filter(|v: &Vec<f64>| v.len() == 6)
                .with_context(|| {
                    format!("--pose: '{pose}' must be six finite numbers x,y,z,roll,pitch,yaw")
                })?;
            if !(1..=50).contains(&fruits) {
                anyhow::bail!("--fruits must be in 1..=50 (got {fruits})");
            }
            let k = avoharvest::model::camera::Intrinsics::from(
                avoharvest::config::Config::builtin()?.camera.intrinsics,
            );
            let (style, look) = looks.of(seed);
            let scene = avoharvest_sitl::orchard::Scene::generate_with(seed, fruits, &style);
            let cam = avoharvest_sitl::orchard::camera_pose([v[0], v[1], v[2]], [v[3], v[4], v[5]]);
            let frame = avoharvest_sitl::orchard::render_with(&scene, &k, &cam, &look);
            avoharvest_sitl::frames::write_frame(&out, &frame, &k)?;
            println!("{}: {} fruits in view", out.display(), frame.truth.len());
            Ok(())
        }
        Command::Flight {
            config,
            tlog,
            gcs,
            hover_s,
            seed,
        } => {
            if !(0.0..=600.0).contains(&hover_s) {
                anyhow::bail!("--hover-s must be in [0, 600] s (got {hover_s})");
            }
            let v = avoharvest::load_validated(config.as_deref(), None)?;
            let s = v.workspace.summary();
            eprintln!(
                "config OK: task-feasible {:.1} L, {:.1} L of it in the camera's view ({} mm voxels, {:.0} ms)",
                s.task_feasible_l, s.task_feasible_visible_l, s.resolution_mm, s.build_ms
            );
            let plan = avoharvest_sitl::flight::FlightPlan {
                altitude_m: 3.0,
                tree_offset_m: nalgebra::Vector3::new(2.5, 0.5, 0.0),
                hover_s,
                tlog: Some(tlog.clone()),
                gcs: (gcs != "none").then_some(gcs),
                seed,
            };
            let t0 = std::time::Instant::now();
            let say = |m: &str| eprintln!("[{:5.1} s] {m}", t0.elapsed().as_secs_f64());
            let r = avoharvest_sitl::flight::fly(&v.config, &plan, say).await?;
            println!(
                "flight complete in {:.1} s: {} approach steps, max hover drift {:.3} m, {} drift alarms, {} setpoints; log {}",
                r.duration_s,
                r.steps.len(),
                r.max_hover_drift_m,
                r.drift_alarms,
                r.setpoints,
                tlog.display()
            );
            Ok(())
        }
        Command::Autopilot {
            flavour,
            companion,
            gcs,
            seed,
            loss,
            latency_ms,
        } => {
            let companion: LinkAddress = companion.parse()?;
            let gcs = gcs_outputs(&gcs)?;
            if !(0.0..=1.0).contains(&loss) {
                anyhow::bail!("--loss must be in [0, 1] (got {loss})");
            }
            let flavour = match flavour {
                Stack::Ardupilot => Flavour::ArduPilot,
                Stack::Px4 => Flavour::Px4,
            };
            let mut cfg = AutopilotConfig::new(flavour, companion.clone());
            cfg.gcs = gcs;
            cfg.seed = seed;
            let h = autopilot::spawn(cfg)
                .await
                .context("starting the mock autopilot")?;
            h.set_faults(autopilot::Faults {
                loss,
                latency_ms,
                cut: false,
                lose_takeoff_ack: false,
            });
            // The handler is installed (first poll) before the line that promises it.
            let mut ctrl_c = std::pin::pin!(tokio::signal::ctrl_c());
            let first = std::future::poll_fn(|cx| {
                std::task::Poll::Ready(std::future::Future::poll(ctrl_c.as_mut(), cx))
            })
            .await;
            if let std::task::Poll::Ready(r) = first {
                return r.context("Ctrl-C handler");
            }
            eprintln!("mock {flavour:?} autopilot: companion link {companion}; Ctrl-C stops it");
            ctrl_c.await?;
            Ok(())
        }
        Command::Bench {
            config,
            model,
            seed,
            trials,
            fruits,
            hover,
            no_compensation,
            frames,
            json,
        } => {
            if !(1..=100_000).contains(&trials) {
                anyhow::bail!("--trials must be in 1..=100000 (got {trials})");
            }
            if !(1..=20).contains(&fruits) {
                anyhow::bail!("--fruits must be in 1..=20 (got {fruits})");
            }
            let v = avoharvest::load_validated(config.as_deref(), None)?;
            let pipeline = pipeline(&v, model.as_deref())?;
            let mut sequence = v.config.harvest.sequence();
            // The flag turns it off; the configuration may have it off already.
            sequence.compensate &= !no_compensation;
            let cfg = avoharvest_sitl::bench::BenchConfig {
                seed,
                trials,
                fruits,
                planner: v.config.harvest.planner(),
                sequence,
                frames,
            };
            let t0 = std::time::Instant::now();
            let mut done = 0;
            let mut harvested = 0;
            let progress = move |t: &avoharvest_sitl::bench::TrialReport| {
                done += 1;
                harvested += usize::from(t.harvested);
                let staging = t
                    .staging_error_mm
                    .map(|e| format!(", staging {e:.1} mm"))
                    .unwrap_or_default();
                let cycle = t
                    .cycle_s
                    .map(|c| format!(", cycle {c:.1} s"))
                    .unwrap_or_default();
                eprintln!(
                    "[{:6.1} s] trial {done}/{trials}: {}{staging}{cycle} ({harvested}/{done} harvested)",
                    t0.elapsed().as_secs_f64(),
                    t.result
                );
            };
            let report = if hover {
                let say = |m: &str| eprintln!("[{:6.1} s] {m}", t0.elapsed().as_secs_f64());
                avoharvest_sitl::bench::hovering(v, pipeline, cfg, seed, say, progress).await?
            } else {
                avoharvest_sitl::bench::still(&v, &pipeline, &cfg, progress)?
            };
            if json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                println!(
                    "{} trials ({}, compensation {}): {} harvested ({:.0} %), fixer held {:.0} %, mean cycle {:.2} s, staging error median {:.1} mm / p95 {:.1} mm, {} safety violations",
                    report.trials,
                    if report.hover { "hovering" } else { "held still" },
                    if report.compensation { "on" } else { "off" },
                    report.harvested,
                    report.success_rate * 100.0,
                    report.fixer_success_rate * 100.0,
                    report.mean_cycle_s,
                    report.staging_error_mm.median,
                    report.staging_error_mm.p95,
                    report.safety_violations
                );
            }
            Ok(())
        }
        Command::Demo {
            config,
            model,
            mission,
            seed,
            fruits,
            report,
            no_compensation,
            fault,
            link_loss,
            latency_ms,
            json,
        } => {
            if !(1..=20).contains(&fruits) {
                anyhow::bail!("--fruits must be in 1..=20 (got {fruits})");
            }
            if !(0.0..=0.9).contains(&link_loss) {
                anyhow::bail!("--link-loss must be in 0..=0.9 (got {link_loss})");
            }
            if latency_ms > 2000 {
                anyhow::bail!("--latency-ms must be at most 2000 (got {latency_ms})");
            }
            let mut v = avoharvest::load_validated(config.as_deref(), None)?;
            // The flag turns it off; the configuration may have it off already.
            v.config.harvest.sequence.compensate &= !no_compensation;
            let mission = load_mission(mission.as_deref())?;
            let pipeline = pipeline(&v, model.as_deref())?;
            let t0 = std::time::Instant::now();
            let say = |m: &str| eprintln!("[{:6.1} s] {m}", t0.elapsed().as_secs_f64());
            let cfg = avoharvest_sitl::demo::DemoConfig {
                seed,
                fruits,
                mission,
                report_dir: Some(report.clone()),
                fault,
                conditions: avoharvest_sitl::demo::Conditions {
                    loss: link_loss,
                    latency_ms,
                    full_disk: false,
                    takeoff_ack_lost: false,
                },
            };
            let s = avoharvest_sitl::demo::run(v, pipeline, cfg, say).await?;
            if json {
                println!("{}", serde_json::to_string(&s)?);
            } else {
                println!(
                    "mission '{}' (seed {}, compensation {}): {}; {} seen, {} attempted, {} harvested ({:.0} %), mean cycle {:.1} s, {} safety violations; report in {}",
                    s.mission,
                    s.seed,
                    if s.compensation { "on" } else { "off" },
                    s.final_ack,
                    s.fruits_seen,
                    s.fruits_attempted,
                    s.fruits_harvested,
                    s.success_rate * 100.0,
                    s.mean_cycle_s,
                    s.safety_violations,
                    report.display()
                );
            }
            Ok(())
        }
        Command::Serve {
            config,
            mission,
            seed,
            fruits,
            companion,
            gcs,
            camera,
            servos,
        } => {
            if !(1..=20).contains(&fruits) {
                anyhow::bail!("--fruits must be in 1..=20 (got {fruits})");
            }
            let v = avoharvest::load_validated(config.as_deref(), None)?;
            let mission = load_mission(mission.as_deref())?;
            let addr = avoharvest_sitl::demo::sim::Addresses {
                companion: companion.parse().context("--companion")?,
                gcs: gcs_outputs(&gcs)?,
                camera: camera
                    .parse()
                    .with_context(|| format!("--camera: '{camera}' is not ip:port"))?,
                servo_link: Some(servos.clone()),
            };
            let cam = avoharvest::model::camera::Camera::new(&v.config.camera);
            let mut ctrl_c = std::pin::pin!(tokio::signal::ctrl_c());
            let first = std::future::poll_fn(|cx| {
                std::task::Poll::Ready(std::future::Future::poll(ctrl_c.as_mut(), cx))
            })
            .await;
            if let std::task::Poll::Ready(r) = first {
                return r.context("Ctrl-C handler");
            }
            let clock = avoharvest::time::system_clock();
            let mut sim = avoharvest_sitl::demo::sim::Sim::start(
                &v,
                &cam,
                clock,
                addr,
                &mission.stations,
                seed,
                fruits,
            )
            .await?;
            eprintln!(
                "SITL world (seed {seed}): mock ArduCopter for the companion on {companion}, ground stations {}; camera on tcp {}; LX-16A servos on {} (linked at {}); {} tree(s) of mission '{}', {fruits} fruit each. Start `avoharvest run`, then MAV_CMD_USER_1 from the ground station. Ctrl-C stops.",
                gcs.join(", "),
                sim.camera,
                sim.pty.path().display(),
                servos.display(),
                mission.stations.len(),
                mission.name
            );
            ctrl_c.await?;
            sim.stop()?;
            let (harvested, violations) = sim.world.physics(|p| {
                (
                    p.outcomes()
                        .iter()
                        .filter(|(_, o)| *o == avoharvest_sitl::arms::Outcome::Harvested)
                        .count(),
                    p.violations().len(),
                )
            });
            println!("world: {harvested} fruit harvested, {violations} safety violations");
            Ok(())
        }
        Command::Servos { ids, echo, link } => {
            if let Some(bad) = ids
                .iter()
                .find(|id| **id > avoharvest::servo::codec::MAX_ID)
            {
                anyhow::bail!("--ids: {bad} is not a servo id (0..=253)");
            }
            let servos =
                avoharvest_sitl::servos::ServoHandle::new(&ids, avoharvest::time::system_clock());
            servos.set_echo(echo);
            let pty = avoharvest_sitl::servos::serve(servos, link.as_deref())
                .context("starting the servo emulator")?;
            let mut ctrl_c = std::pin::pin!(tokio::signal::ctrl_c());
            let first = std::future::poll_fn(|cx| {
                std::task::Poll::Ready(std::future::Future::poll(ctrl_c.as_mut(), cx))
            })
            .await;
            if let std::task::Poll::Ready(r) = first {
                return r.context("Ctrl-C handler");
            }
            let list: Vec<String> = ids.iter().map(u8::to_string).collect();
            let linked = pty
                .link()
                .map(|l| format!(" (linked at {})", l.display()))
                .unwrap_or_default();
            eprintln!(
                "LX-16A servos {} on {}{linked}{}; Ctrl-C stops them",
                list.join(","),
                pty.path().display(),
                if echo { ", echoing" } else { "" }
            );
            ctrl_c.await?;
            Ok(())
        }
    }
}

/// The companion's perception for `v`, with the detector at `model` or the built-in one.
fn pipeline(
    v: &avoharvest::Validated,
    model: Option<&std::path::Path>,
) -> Result<avoharvest::perception::pipeline::Pipeline> {
    let settings = avoharvest::perception::decode::DecodeSettings::default();
    let detector = match model {
        Some(p) => avoharvest::perception::detector::Detector::load(p, (640, 640), settings)
            .with_context(|| format!("loading the detector {}", p.display()))?,
        None => avoharvest::perception::detector::Detector::builtin(settings)?,
    };
    Ok(avoharvest::perception::pipeline::Pipeline::new(
        detector,
        v.clone(),
    ))
}

/// The mission file at `path`, or the built-in demo mission.
/// The `--gcs` outputs: each a connection, or `none` alone for no ground-station link.
fn gcs_outputs(list: &[String]) -> Result<Vec<LinkAddress>> {
    if list.len() == 1 && list[0] == "none" {
        return Ok(Vec::new());
    }
    list.iter()
        .map(|a| a.parse::<LinkAddress>().context("--gcs"))
        .collect()
}

fn load_mission(path: Option<&std::path::Path>) -> Result<avoharvest::mission::file::Mission> {
    use avoharvest::mission::file::{Mission, DEMO_NAME, DEMO_YAML};
    Ok(match path {
        Some(p) => Mission::load(p)?,
        None => Mission::parse(DEMO_YAML, DEMO_NAME)?,
    })
}
