//! Mission files (`mission/*.yaml`, the format is in `mission/README.md`): the trees to visit
//! in order, the fruit budgets, the limits, and what to do at the end.
//!
//! Loaded like the configuration: a syntax error, an unknown key or a value of the wrong type
//! names the file, line and column; values that parse but cannot work are all reported at
//! once, each with its key (`stations[1].altitude_m`) and what to write instead. The
//! configuration's `missions` list names the files that `MAV_CMD_USER_1` param1 = 1..N picks
//! ([`load_missions`]); param1 = 0 harvests where the vehicle is ([`Mission::here`]).
//!
//! Frames: positions are local NED from home (m north, m east), altitudes are above home, and
//! headings are degrees from north towards east (0 = north, 90 = east).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::fmt;
use std::ops::RangeInclusive;
use std::path::Path;

use crate::config::{self, Problem, Validator};

/// The built-in demo mission (mission/demo.yaml, compiled in).
pub const DEMO_YAML: &str = include_str!("../../mission/demo.yaml");

/// The `missions` entry that names [`DEMO_YAML`], and its name in messages.
pub const DEMO_NAME: &str = "builtin:demo";

/// A `missions` entry starting with this names a compiled-in mission, not a file.
const BUILTIN_PREFIX: &str = "builtin:";

/// The demo's hover distance short of the canopy face: the fruits behind it well inside the
/// camera's depth range (0.17 to 2 m by default), with room in front for the arms.
const DEFAULT_STANDOFF_M: f64 = 0.9;

/// Farther than this from the canopy face is a mistake, not a stand-off: the camera's depth
/// range ends at 2 m by default.
const STANDOFF_M: RangeInclusive<f64> = 0.0..=5.0;

/// More than one turn either way is a typing mistake, not a heading.
const HEADING_DEG: RangeInclusive<f64> = -360.0..=360.0;

/// The range of `AVO_MAX_FRUITS`, so a station never asks for more than a start can.
const MAX_STATION_FRUITS: u32 = 1000;

/// The range of `AVO_STEP_MAX`, which the runner applies too.
const MAX_STEP_M: RangeInclusive<f64> = 0.05..=5.0;

/// The range of `AVO_HOVER_TOL`, which the runner applies too.
const HOVER_TOLERANCE_M: RangeInclusive<f64> = 0.01..=0.5;

const BATTERY_RESERVE_PCT: RangeInclusive<f64> = 0.0..=100.0;

/// `limits.canopy_clearance_m`: a metre into the canopy is not a clearance, five metres short
/// of it leaves nothing in reach.
const CANOPY_CLEARANCE_M: RangeInclusive<f64> = -1.0..=5.0;

/// A harvest mission: trees to visit in order, budgets, limits, what to do at the end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mission {
    /// The mission's name in messages and logs.
    pub name: String,
    /// The trees, visited in this order.
    pub stations: Vec<Station>,
    /// Fruits over the whole mission (0 = no limit).
    #[serde(default)]
    pub max_fruits: u32,
    /// Steps, tolerances and budgets.
    #[serde(default)]
    pub limits: Limits,
    /// What the vehicle does after the last station, or when a budget runs out.
    #[serde(default)]
    pub end: EndAction,
}

/// One tree.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Station {
    /// Unique within the mission; in messages and logs.
    pub name: String,
    /// The canopy face the vehicle faces: north, east of home (m, local NED).
    pub tree_ne_m: [f64; 2],
    /// Vehicle heading while facing the tree (deg, 0 = north, 90 = east).
    pub heading_deg: f64,
    /// Above home (m), > 0.
    pub altitude_m: f64,
    /// Hover this far short of `tree_ne_m` along the heading before looking (m).
    #[serde(default = "default_standoff_m")]
    pub standoff_m: f64,
    /// Fruits from this station, 0 = no limit (still bounded by the mission's).
    #[serde(default)]
    pub max_fruits: u32,
}

fn default_standoff_m() -> f64 {
    DEFAULT_STANDOFF_M
}

/// Steps, tolerances and budgets of a mission; every key is optional.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Limits {
    /// Longest reposition step (m); the runner also applies `AVO_STEP_MAX`, the smaller wins.
    pub max_step_m: f64,
    /// No station or reposition below this (m above home).
    pub min_altitude_m: f64,
    /// Hover drift that interrupts arm work (m); the smaller of this and `AVO_HOVER_TOL` wins.
    pub hover_tolerance_m: f64,
    /// At or below this battery (%) the mission ends with its end action.
    pub battery_reserve_pct: f64,
    /// From the start to the end action (s).
    pub time_budget_s: f64,
    /// Harvest tries per fruit before it is skipped.
    pub max_attempts: u32,
    /// Reposition steps towards one fruit before it is skipped as infeasible.
    pub max_repositions: u32,
    /// Harvest only a fruit whose stem a look has seen; one whose stem stays out of sight
    /// (after the move to bring it into view) is skipped. Without a seen stem the fixer aims
    /// at a point from the fruit's shape, whose jaw missed the stem on 13 of 29 attempts over
    /// three twenty-seed demo runs, against 35 of 403 on a seen stem.
    pub require_seen_stem: bool,
    /// No move takes the vehicle's centre nearer than this to the station's canopy face
    /// (`tree_ne_m`, along the heading; m): a fruit that only a move past it brings in reach
    /// is skipped. 0 lets the body in up to its front (0.2 m ahead of the centre), the arms
    /// reach 0.26 m beyond that; negative lets the centre in that far. A vehicle already
    /// nearer (a short `standoff_m`) goes no deeper.
    pub canopy_clearance_m: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_step_m: 1.0,
            min_altitude_m: 1.5,
            hover_tolerance_m: 0.05,
            battery_reserve_pct: 35.0,
            time_budget_s: 900.0,
            max_attempts: 2,
            max_repositions: 3,
            require_seen_stem: true,
            canopy_clearance_m: 0.0,
        }
    }
}

/// What the vehicle does at the end of a mission (YAML: `land`, `rtl` or `hold`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EndAction {
    /// Land where the vehicle is.
    #[default]
    Land,
    /// Fly back to home and land there.
    #[serde(rename = "rtl")]
    ReturnToLaunch,
    /// Hover where the vehicle is, for the pilot to take over.
    Hold,
}

impl fmt::Display for EndAction {
    /// The YAML word.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            EndAction::Land => "land",
            EndAction::ReturnToLaunch => "rtl",
            EndAction::Hold => "hold",
        })
    }
}

/// A mission file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum MissionError {
    /// The file could not be read. The OS error is in the message, not a `source` too, so
    /// a report that prints the chain shows it once.
    #[error("{file}: cannot read: {cause}")]
    Io {
        /// The file.
        file: String,
        /// The OS error.
        cause: std::io::Error,
    },
    /// YAML syntax, an unknown key, a missing key, a value of the wrong type, or a document
    /// past the bounds ([`config::MAX_YAML_BYTES`], [`config::MAX_YAML_FLOW_OPENINGS`],
    /// [`config::MAX_YAML_VALUES`]).
    #[error("{file}:{line}:{column}: {message}")]
    Syntax {
        /// The file.
        file: String,
        /// 1-based line (0 when unknown).
        line: usize,
        /// 1-based column (0 when unknown).
        column: usize,
        /// What serde_yaml said, which includes the key path.
        message: String,
    },
    /// Values that parse but cannot work.
    #[error("{file}: {} invalid value(s):{}", problems.len(), config::list(problems))]
    Invalid {
        /// The file.
        file: String,
        /// Every problem found.
        problems: Vec<Problem>,
    },
    /// The entry `missions[index]` of the configuration (param1 = index + 1) failed to load;
    /// `error` names its file. In the message, not a `source`, for the same reason as `Io`.
    #[error("missions[{index}] (param1 = {}): {error}", index + 1)]
    Entry {
        /// 0-based position in the `missions` list.
        index: usize,
        /// What went wrong with its file.
        error: Box<MissionError>,
    },
}

impl Station {
    /// Where the vehicle hovers to look at the tree (local NED, m): tree - standoff * (cos h,
    /// sin h), z = -altitude.
    pub fn hover_ned_m(&self) -> Vector3<f64> {
        let (sin, cos) = self.heading_rad().sin_cos();
        Vector3::new(
            self.tree_ne_m[0] - self.standoff_m * cos,
            self.tree_ne_m[1] - self.standoff_m * sin,
            -self.altitude_m,
        )
    }

    /// The heading in radians.
    pub fn heading_rad(&self) -> f64 {
        self.heading_deg.to_radians()
    }

    /// Records the problems of the station mounted at `key` (`stations[i]`); its altitude is
    /// checked against the mission's `limits.min_altitude_m`.
    fn validate(&self, v: &mut Validator, key: &str, limits: &Limits) {
        let k = |name: &str| format!("{key}.{name}");
        if self.name.trim().is_empty() {
            v.problem(k("name"), "must not be empty: name the tree, e.g. tree-1");
        }
        if !self.tree_ne_m.iter().all(|c| c.is_finite()) {
            v.problem(
                k("tree_ne_m"),
                format!(
                    "both components must be finite numbers (got {:?}): metres north and east \
                     of home, e.g. [8.0, 0.0]",
                    self.tree_ne_m
                ),
            );
        }
        v.within(
            &k("heading_deg"),
            self.heading_deg,
            &HEADING_DEG,
            "deg",
            "0 = north, 90 = east",
        );
        let alt = self.altitude_m;
        let min = limits.min_altitude_m;
        if !(alt > 0.0 && alt.is_finite()) {
            v.problem(
                k("altitude_m"),
                format!("must be > 0 m above home (got {alt}), e.g. 3.0"),
            );
        } else if alt < min {
            v.problem(
                k("altitude_m"),
                format!(
                    "{alt} m is below limits.min_altitude_m ({min} m): raise the station or \
                     lower limits.min_altitude_m"
                ),
            );
        }
        v.within(
            &k("standoff_m"),
            self.standoff_m,
            &STANDOFF_M,
            "m",
            "the hover point's distance short of the canopy face; 0.9 is usual",
        );
        if self.max_fruits > MAX_STATION_FRUITS {
            v.problem(
                k("max_fruits"),
                format!(
                    "must be at most {MAX_STATION_FRUITS} (got {}); 0 = no limit",
                    self.max_fruits
                ),
            );
        }
    }
}

impl Limits {
    /// Records the problems of the section mounted at `key` (`limits`).
    fn validate(&self, v: &mut Validator, key: &str) {
        let k = |name: &str| format!("{key}.{name}");
        v.within(
            &k("max_step_m"),
            self.max_step_m,
            &MAX_STEP_M,
            "m",
            "1.0 is usual (AVO_STEP_MAX applies too, the smaller wins)",
        );
        v.positive(
            &k("min_altitude_m"),
            self.min_altitude_m,
            "metres above home; 1.5 is usual",
        );
        v.within(
            &k("hover_tolerance_m"),
            self.hover_tolerance_m,
            &HOVER_TOLERANCE_M,
            "m",
            "0.05 is usual (AVO_HOVER_TOL applies too, the smaller wins)",
        );
        v.within(
            &k("battery_reserve_pct"),
            self.battery_reserve_pct,
            &BATTERY_RESERVE_PCT,
            "%",
            "35 is usual",
        );
        v.within(
            &k("canopy_clearance_m"),
            self.canopy_clearance_m,
            &CANOPY_CLEARANCE_M,
            "m",
            "the vehicle's centre stays this far short of the canopy face; 0 is usual",
        );
        v.positive(
            &k("time_budget_s"),
            self.time_budget_s,
            "seconds from the start to the end action; 900 is usual",
        );
        if self.max_attempts < 1 {
            v.problem(
                k("max_attempts"),
                "must be at least 1 (got 0): harvest tries per fruit; 2 is usual",
            );
        }
    }
}

impl Mission {
    /// Parses and validates YAML text (within the bounds of [`config::MAX_YAML_BYTES`] and
    /// the others); `source` names the file in messages.
    pub fn parse(text: &str, source: &str) -> Result<Mission, MissionError> {
        let mission: Mission = config::parse_yaml(text).map_err(|e| MissionError::Syntax {
            file: source.to_string(),
            line: e.line,
            column: e.column,
            message: e.message,
        })?;
        let problems = mission.validate();
        if problems.is_empty() {
            Ok(mission)
        } else {
            Err(MissionError::Invalid {
                file: source.to_string(),
                problems,
            })
        }
    }

    /// Reads, parses and validates a mission file.
    pub fn load(path: &Path) -> Result<Mission, MissionError> {
        let file = path.display().to_string();
        let text = config::read_yaml_file(path).map_err(|cause| MissionError::Io {
            file: file.clone(),
            cause,
        })?;
        Self::parse(&text, &file)
    }

    /// "Harvest here" (param1 = 0): one station where the vehicle is now: hover point =
    /// `here_ned_m`, facing `heading_rad` (standoff 0, tree_ne_m = here's north/east,
    /// altitude = -here.z), default limits, `max_fruits` for both budgets, end: hold (the
    /// pilot brought the vehicle there and takes it back). Not validated: the vehicle is
    /// already there.
    pub fn here(here_ned_m: Vector3<f64>, heading_rad: f64, max_fruits: u32) -> Mission {
        Mission {
            name: "here".to_string(),
            stations: vec![Station {
                name: "here".to_string(),
                tree_ne_m: [here_ned_m.x, here_ned_m.y],
                heading_deg: heading_rad.to_degrees(),
                altitude_m: -here_ned_m.z,
                standoff_m: 0.0,
                max_fruits,
            }],
            max_fruits,
            limits: Limits::default(),
            end: EndAction::Hold,
        }
    }

    /// Every problem with the values (empty when the mission is usable), in file order, each
    /// with its key and what to change.
    pub fn validate(&self) -> Vec<Problem> {
        let mut v = Validator::default();
        if self.name.trim().is_empty() {
            v.problem(
                "name",
                "must not be empty: name the mission (it appears in messages and logs)",
            );
        }
        if self.stations.is_empty() {
            v.problem(
                "stations",
                "is empty: list at least one station (name, tree_ne_m, heading_deg, altitude_m)",
            );
        }
        // The first station of each name, to point a duplicate at it.
        let mut first: HashMap<&str, usize> = HashMap::new();
        for (i, s) in self.stations.iter().enumerate() {
            let key = format!("stations[{i}]");
            s.validate(&mut v, &key, &self.limits);
            if let Some(j) = first.get(s.name.as_str()) {
                v.problem(
                    format!("{key}.name"),
                    format!(
                        "`{}` is also the name of stations[{j}]: give each station its own name",
                        s.name
                    ),
                );
            } else {
                first.insert(&s.name, i);
            }
        }
        self.limits.validate(&mut v, "limits");
        v.into_problems()
    }
}

/// Loads the configuration's mission files in `list` order (param1 = 1..N): [`DEMO_NAME`] is
/// the compiled-in [`DEMO_YAML`]; other entries are paths, relative ones resolved from
/// `config_dir` (the configuration file's directory; the current one when `None`). An error
/// names the entry (`missions[i]`) and its file.
pub fn load_missions(
    list: &[String],
    config_dir: Option<&Path>,
) -> Result<Vec<Mission>, MissionError> {
    list.iter()
        .enumerate()
        .map(|(index, entry)| {
            let loaded = if entry == DEMO_NAME {
                Mission::parse(DEMO_YAML, DEMO_NAME)
            } else {
                let path = Path::new(entry);
                match config_dir {
                    Some(dir) if path.is_relative() => Mission::load(&dir.join(path)),
                    _ => Mission::load(path),
                }
            };
            loaded.map_err(|e| MissionError::Entry {
                index,
                error: Box::new(e),
            })
        })
        .collect()
}

/// Records the problems of the configuration's `missions` list (mounted at `key`) that show
/// without reading the files: empty entries, and built-in names that do not exist.
pub(crate) fn validate_list(v: &mut Validator, key: &str, list: &[String]) {
    for (i, entry) in list.iter().enumerate() {
        if entry.trim().is_empty() {
            v.problem(
                format!("{key}[{i}]"),
                format!("is empty: write a mission file's path or {DEMO_NAME}"),
            );
        } else if entry.starts_with(BUILTIN_PREFIX) && entry != DEMO_NAME {
            v.problem(
                format!("{key}[{i}]"),
                format!(
                    "`{entry}` is not a built-in mission: {DEMO_NAME} is the only one; write a \
                     path for any other file"
                ),
            );
        }
    }
}

#[cfg(test)]
mod fuzz;
