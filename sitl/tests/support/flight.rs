//! One whole mission against the simulated world, for the mission and fault tests: the
//! short mission (`mission/short.yaml`) on a seed whose first fruit needs one reposition,
//! with a fault or flight conditions when given, the report written to a temporary folder.

use avoharvest::mission::file::Mission;
use avoharvest::perception::decode::DecodeSettings;
use avoharvest::perception::detector::Detector;
use avoharvest::perception::pipeline::Pipeline;
use avoharvest::Validated;
use avoharvest_sitl::demo::{self, Conditions, DemoConfig, DemoSummary, Fault};
use std::path::PathBuf;
use std::sync::Mutex;

/// Real time on two cores: the flights take turns, and the test binaries are their own
/// (cargo runs test binaries one at a time), so nothing CPU-heavy runs beside them.
static TURN: Mutex<()> = Mutex::new(());

/// Fruits per tree, and the seed: a tree whose first fruit needs one reposition.
pub const FRUITS: usize = 6;
/// See [`FRUITS`].
pub const SEED: u64 = 1;

/// The short mission.
pub fn short_mission() -> Mission {
    Mission::load(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../mission/short.yaml"))
        .expect("mission/short.yaml")
}

/// A flight: its summary, its report folder, and the configuration it flew.
pub struct Flight {
    /// The demo's summary.
    pub summary: DemoSummary,
    /// Where `summary.json`, `companion.tlog` and the figures are.
    pub dir: PathBuf,
    /// The companion's configuration (the fault tests read it; the mission test, which
    /// includes this module too, does not).
    #[allow(dead_code)]
    pub v: Validated,
}

/// Flies the short mission with `fault` and `conditions` on the built-in configuration;
/// `name` names the report folder.
pub fn fly(fault: Option<Fault>, conditions: Conditions, name: &str) -> Flight {
    fly_with(
        avoharvest::load_validated(None, None).unwrap(),
        fault,
        conditions,
        name,
    )
}

/// As [`fly`], the companion configured by `v`.
pub fn fly_with(v: Validated, fault: Option<Fault>, conditions: Conditions, name: &str) -> Flight {
    fly_seeing(v, |_| {}, short_mission(), fault, conditions, name)
}

/// As [`fly_with`], the companion's perception changed by `tweak` first, flying `mission`.
pub fn fly_seeing(
    v: Validated,
    tweak: impl FnOnce(&mut Pipeline),
    mission: Mission,
    fault: Option<Fault>,
    conditions: Conditions,
    name: &str,
) -> Flight {
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    let detector = Detector::builtin(DecodeSettings::default()).unwrap();
    let mut pipeline = Pipeline::new(detector, v.clone());
    tweak(&mut pipeline);
    let dir =
        std::env::temp_dir().join(format!("avoharvest-mission-{}-{name}", std::process::id()));
    let cfg = DemoConfig {
        seed: SEED,
        fruits: FRUITS,
        mission,
        report_dir: Some(dir.clone()),
        fault,
        conditions,
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let summary = rt
        .block_on(demo::run(v.clone(), pipeline, cfg, |l| eprintln!("{l}")))
        .unwrap();
    Flight { summary, dir, v }
}
