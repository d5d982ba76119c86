//! Mission files: the shipped ones, every validation rule, the errors' file, key and fix, and
//! the configuration's `missions` list.

#[path = "support/child.rs"]
mod child;

use avoharvest::config::{Config, DEFAULT_YAML};
use avoharvest::mission::file::{
    load_missions, EndAction, Limits, Mission, MissionError, Station, DEMO_NAME, DEMO_YAML,
};
use child::TempDir;
use nalgebra::Vector3;
use std::path::Path;

fn shipped(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("mission")
        .join(name)
}

fn demo() -> Mission {
    Mission::parse(DEMO_YAML, DEMO_NAME).expect("the demo mission must load")
}

fn near(a: Vector3<f64>, b: [f64; 3]) -> bool {
    (a - Vector3::from(b)).norm() < 1e-9
}

/// `m` has exactly one problem, at `key`, and its message says `fix`.
#[track_caller]
fn one_problem(m: &Mission, key: &str, fix: &[&str]) {
    let problems = m.validate();
    assert_eq!(problems.len(), 1, "{problems:?}");
    assert_eq!(problems[0].key, key, "{problems:?}");
    for f in fix {
        assert!(
            problems[0].message.contains(f),
            "`{f}` not in {}",
            problems[0]
        );
    }
}

/// `text` fails with a syntax error; returns its message (file:line:column: what).
#[track_caller]
fn syntax_error(text: &str) -> String {
    let e = Mission::parse(text, "m.yaml").unwrap_err();
    let s = e.to_string();
    match e {
        MissionError::Syntax {
            file, line, column, ..
        } => {
            assert_eq!(file, "m.yaml");
            assert!(line >= 1 && column >= 1, "{s}");
            assert!(s.starts_with(&format!("m.yaml:{line}:{column}: ")), "{s}");
        }
        other => panic!("expected a syntax error, got {other}"),
    }
    s
}

#[test]
fn the_shipped_demo_loads_with_its_golden_values() {
    let m = Mission::load(&shipped("demo.yaml")).unwrap();
    assert_eq!(m, demo(), "the compiled-in copy is the file");
    assert_eq!(m.name, "demo");
    assert_eq!(m.stations.len(), 2);
    assert_eq!(m.max_fruits, 6);
    assert_eq!(m.limits, Limits::default());
    assert_eq!(m.end, EndAction::Land);
    let names: Vec<&str> = m.stations.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["tree-1", "tree-2"]);
    for s in &m.stations {
        assert_eq!((s.heading_deg, s.altitude_m, s.standoff_m), (0.0, 3.0, 0.9));
        assert_eq!(s.max_fruits, 3);
    }
    assert_eq!(m.stations[0].tree_ne_m, [8.0, 0.0]);
    assert_eq!(m.stations[1].tree_ne_m, [8.0, 4.0]);
    assert!(near(m.stations[0].hover_ned_m(), [7.1, 0.0, -3.0]));
    assert!(near(m.stations[1].hover_ned_m(), [7.1, 4.0, -3.0]));
}

#[test]
fn the_shipped_short_mission_loads() {
    let m = Mission::load(&shipped("short.yaml")).unwrap();
    assert_eq!(m.stations.len(), 1);
    assert_eq!(m.max_fruits, 2);
    assert_eq!(m.end, EndAction::Land);
    assert_eq!(m.limits, Limits::default());
    let s = &m.stations[0];
    assert_eq!(s.name, "tree-1");
    assert_eq!(s.max_fruits, 2);
    assert_eq!(s.tree_ne_m, demo().stations[0].tree_ne_m);
    assert!(near(s.hover_ned_m(), [7.1, 0.0, -3.0]));
}

#[test]
fn limits_default_to_the_documented_values() {
    let l = Limits::default();
    assert_eq!(l.max_step_m, 1.0);
    assert_eq!(l.min_altitude_m, 1.5);
    assert_eq!(l.hover_tolerance_m, 0.05);
    assert_eq!(l.battery_reserve_pct, 35.0);
    assert_eq!(l.time_budget_s, 900.0);
    assert_eq!(l.max_attempts, 2);
    assert_eq!(l.max_repositions, 3);
    assert!(l.require_seen_stem);
    assert_eq!(l.canopy_clearance_m, 0.0);
}

#[test]
fn optional_keys_take_their_defaults() {
    let m = Mission::parse(
        "name: m\nstations:\n  - { name: a, tree_ne_m: [1, 2], heading_deg: 90, altitude_m: 2 }\n",
        "m.yaml",
    )
    .unwrap();
    assert_eq!(m.max_fruits, 0);
    assert_eq!(m.limits, Limits::default());
    assert_eq!(m.end, EndAction::Land);
    let s = &m.stations[0];
    assert_eq!((s.standoff_m, s.max_fruits), (0.9, 0));
    // Facing east: the hover point is west of the canopy face.
    assert!(near(s.hover_ned_m(), [1.0, 1.1, -2.0]));
    assert!((s.heading_rad() - std::f64::consts::FRAC_PI_2).abs() < 1e-15);

    // A partial limits section keeps the other defaults.
    let m = Mission::parse(
        &DEMO_YAML.replace("max_step_m: 1.0 ", "max_step_m: 0.5 "),
        "m.yaml",
    )
    .unwrap();
    assert_eq!(m.limits.max_step_m, 0.5);
    let l = Mission::parse(
        "name: m\nlimits: { max_attempts: 4 }\nstations:\n  - { name: a, tree_ne_m: [1, 2], heading_deg: 0, altitude_m: 2 }\n",
        "m.yaml",
    )
    .unwrap()
    .limits;
    assert_eq!(
        l,
        Limits {
            max_attempts: 4,
            ..Limits::default()
        }
    );
    // The stem rule can be turned off; anything but a boolean is refused where it stands.
    let with = |v: &str| {
        DEMO_YAML.replace(
            "require_seen_stem: true ",
            &format!("require_seen_stem: {v} "),
        )
    };
    let m = Mission::parse(&with("false"), "m.yaml").unwrap();
    assert!(!m.limits.require_seen_stem);
    let e = syntax_error(&with("3"));
    assert!(
        e.contains("require_seen_stem") || e.contains("boolean"),
        "{e}"
    );
}

#[test]
fn end_actions_are_land_rtl_and_hold_and_round_trip() {
    for (word, action) in [
        ("land", EndAction::Land),
        ("rtl", EndAction::ReturnToLaunch),
        ("hold", EndAction::Hold),
    ] {
        let m = Mission::parse(
            &DEMO_YAML.replace("end: land", &format!("end: {word}")),
            "m.yaml",
        )
        .unwrap();
        assert_eq!(m.end, action);
        assert_eq!(action.to_string(), word);
        let text = serde_yaml::to_string(&m).unwrap();
        assert!(text.contains(&format!("end: {word}")), "{text}");
        assert_eq!(Mission::parse(&text, "again.yaml").unwrap(), m);
    }
}

#[test]
fn the_mission_and_station_names_must_be_set_and_unique() {
    let mut m = demo();
    m.name = " ".into();
    one_problem(&m, "name", &["must not be empty", "name the mission"]);

    let mut m = demo();
    m.stations[1].name = String::new();
    one_problem(&m, "stations[1].name", &["must not be empty", "tree-1"]);

    let mut m = demo();
    m.stations[1].name = "tree-1".into();
    one_problem(
        &m,
        "stations[1].name",
        &["`tree-1` is also the name of stations[0]", "its own name"],
    );
}

#[test]
fn a_mission_needs_a_station() {
    let mut m = demo();
    m.stations.clear();
    one_problem(&m, "stations", &["at least one station"]);
}

#[test]
fn station_positions_must_be_finite() {
    for bad in [f64::NAN, f64::INFINITY] {
        let mut m = demo();
        m.stations[0].tree_ne_m[1] = bad;
        one_problem(&m, "stations[0].tree_ne_m", &["finite", "[8.0, 0.0]"]);
    }
}

#[test]
fn headings_must_be_within_one_turn() {
    for bad in [360.5, -400.0, f64::NAN] {
        let mut m = demo();
        m.stations[1].heading_deg = bad;
        one_problem(
            &m,
            "stations[1].heading_deg",
            &["must be in [-360, 360] deg", "0 = north, 90 = east"],
        );
    }
    let mut m = demo();
    m.stations[1].heading_deg = -360.0;
    assert!(m.validate().is_empty());
}

#[test]
fn altitudes_must_be_positive_and_above_the_minimum() {
    for bad in [0.0, -3.0, f64::NAN, f64::INFINITY] {
        let mut m = demo();
        m.stations[0].altitude_m = bad;
        one_problem(&m, "stations[0].altitude_m", &["must be > 0 m", "e.g. 3.0"]);
    }
    let mut m = demo();
    m.stations[1].altitude_m = 1.2;
    one_problem(
        &m,
        "stations[1].altitude_m",
        &[
            "1.2 m is below limits.min_altitude_m (1.5 m)",
            "raise the station or lower limits.min_altitude_m",
        ],
    );
    // The minimum is the mission's own.
    m.limits.min_altitude_m = 1.0;
    assert!(m.validate().is_empty());
}

#[test]
fn standoffs_must_be_within_five_metres() {
    for bad in [-0.1, 5.5, f64::NAN] {
        let mut m = demo();
        m.stations[0].standoff_m = bad;
        one_problem(
            &m,
            "stations[0].standoff_m",
            &["must be in [0, 5] m", "0.9 is usual"],
        );
    }
}

#[test]
fn station_fruit_budgets_are_bounded() {
    let mut m = demo();
    m.stations[0].max_fruits = 1001;
    one_problem(
        &m,
        "stations[0].max_fruits",
        &["at most 1000 (got 1001)", "0 = no limit"],
    );
    m.stations[0].max_fruits = 1000;
    assert!(m.validate().is_empty());
}

#[test]
fn every_limit_is_checked_with_its_range() {
    type Set = fn(&mut Limits);
    let cases: [(Set, &str, &[&str]); 12] = [
        (
            |l| l.max_step_m = 0.01,
            "limits.max_step_m",
            &["[0.05, 5] m", "1.0 is usual"],
        ),
        (
            |l| l.max_step_m = 6.0,
            "limits.max_step_m",
            &["[0.05, 5] m", "AVO_STEP_MAX"],
        ),
        (
            |l| l.min_altitude_m = 0.0,
            "limits.min_altitude_m",
            &["must be > 0", "1.5 is usual"],
        ),
        (
            |l| l.hover_tolerance_m = 0.6,
            "limits.hover_tolerance_m",
            &["[0.01, 0.5] m", "0.05 is usual"],
        ),
        (
            |l| l.hover_tolerance_m = f64::NAN,
            "limits.hover_tolerance_m",
            &["[0.01, 0.5] m"],
        ),
        (
            |l| l.battery_reserve_pct = 101.0,
            "limits.battery_reserve_pct",
            &["[0, 100] %", "35 is usual"],
        ),
        (
            |l| l.battery_reserve_pct = -1.0,
            "limits.battery_reserve_pct",
            &["[0, 100] %"],
        ),
        (
            |l| l.time_budget_s = 0.0,
            "limits.time_budget_s",
            &["must be > 0", "900 is usual"],
        ),
        (
            |l| l.time_budget_s = f64::INFINITY,
            "limits.time_budget_s",
            &["must be > 0"],
        ),
        (
            |l| l.canopy_clearance_m = -1.5,
            "limits.canopy_clearance_m",
            &["[-1, 5] m", "0 is usual"],
        ),
        (
            |l| l.canopy_clearance_m = f64::NAN,
            "limits.canopy_clearance_m",
            &["[-1, 5] m"],
        ),
        (
            |l| l.max_attempts = 0,
            "limits.max_attempts",
            &["at least 1", "2 is usual"],
        ),
    ];
    for (set, key, fix) in cases {
        let mut m = demo();
        set(&mut m.limits);
        one_problem(&m, key, fix);
    }
    // Zero repositions is a choice (skip what is out of reach), not a mistake.
    let mut m = demo();
    m.limits.max_repositions = 0;
    assert!(m.validate().is_empty());
}

#[test]
fn every_problem_is_reported_at_once_with_the_file() {
    let text = DEMO_YAML
        .replacen("altitude_m: 3.0", "altitude_m: 1.0", 1)
        .replace("heading_deg: 0\n", "heading_deg: 720\n")
        .replace("name: tree-2", "name: tree-1")
        .replace("standoff_m: 0.9  ", "standoff_m: .nan  ")
        .replace("max_attempts: 2 ", "max_attempts: 0 ");
    let e = Mission::parse(&text, "orchard.yaml").unwrap_err();
    let s = e.to_string();
    let MissionError::Invalid { file, problems } = e else {
        panic!("expected invalid values, got {s}");
    };
    assert_eq!(file, "orchard.yaml");
    let keys: Vec<&str> = problems.iter().map(|p| p.key.as_str()).collect();
    assert_eq!(
        keys,
        [
            "stations[0].altitude_m",
            "stations[0].standoff_m",
            "stations[1].heading_deg",
            "stations[1].name",
            "limits.max_attempts",
        ],
        "file order: {s}"
    );
    assert!(s.starts_with("orchard.yaml: 5 invalid value(s):"), "{s}");
    for p in &problems {
        assert!(
            s.contains(&format!("\n  - {}: {}", p.key, p.message)),
            "{s}"
        );
    }
}

#[test]
fn non_finite_numbers_in_the_file_are_refused() {
    for (from, to, key) in [
        (
            "altitude_m: 3.0",
            "altitude_m: .inf",
            "stations[0].altitude_m",
        ),
        ("[8.0, 0.0]", "[.nan, 0.0]", "stations[0].tree_ne_m"),
        (
            "time_budget_s: 900",
            "time_budget_s: .nan",
            "limits.time_budget_s",
        ),
    ] {
        let s = Mission::parse(&DEMO_YAML.replacen(from, to, 1), "m.yaml")
            .unwrap_err()
            .to_string();
        assert!(s.contains(&format!("  - {key}: ")), "{s}");
    }
}

#[test]
fn syntax_errors_carry_the_file_line_and_column() {
    syntax_error("name: m\nstations: [ { name: a\n");
    // A value of the wrong type, where it is.
    let s = syntax_error(&DEMO_YAML.replacen("altitude_m: 3.0", "altitude_m: high", 1));
    assert!(s.contains("stations[0].altitude_m"), "{s}");
    let line = 1 + DEMO_YAML
        .lines()
        .position(|l| l.contains("altitude_m: 3.0"))
        .unwrap();
    assert!(s.starts_with(&format!("m.yaml:{line}:")), "{s}");
    // A negative count.
    let s = syntax_error(&DEMO_YAML.replace("max_fruits: 6 ", "max_fruits: -6 "));
    assert!(s.contains("max_fruits"), "{s}");
    // A missing key.
    let s = syntax_error(&DEMO_YAML.replacen("altitude_m: 3.0", "", 1));
    assert!(s.contains("altitude_m"), "{s}");
}

#[test]
fn unknown_keys_and_end_actions_are_refused_by_name() {
    let s = syntax_error(&DEMO_YAML.replacen("heading_deg:", "hedding_deg:", 1));
    assert!(
        s.contains("stations[0]") && s.contains("unknown field `hedding_deg`"),
        "{s}"
    );
    let s = syntax_error(&DEMO_YAML.replace("max_step_m:", "max_stp_m:"));
    assert!(
        s.contains("limits") && s.contains("`max_stp_m`") && s.contains("max_step_m"),
        "{s}"
    );
    let s = syntax_error(&format!("{DEMO_YAML}speed_m_s: 2\n"));
    assert!(s.contains("unknown field `speed_m_s`"), "{s}");
    let s = syntax_error(&DEMO_YAML.replace("end: land", "end: fly"));
    assert!(
        s.contains("`fly`") && s.contains("`land`, `rtl`, `hold`"),
        "{s}"
    );
}

#[test]
fn harvest_here_is_one_station_where_the_vehicle_is() {
    let here = Vector3::new(3.5, -2.0, -4.25);
    let heading = 0.75;
    let m = Mission::here(here, heading, 4);
    assert_eq!(m.stations.len(), 1);
    assert_eq!((m.max_fruits, m.end), (4, EndAction::Hold));
    assert_eq!(m.limits, Limits::default());
    let s: &Station = &m.stations[0];
    assert_eq!(s.tree_ne_m, [3.5, -2.0]);
    assert_eq!((s.altitude_m, s.standoff_m, s.max_fruits), (4.25, 0.0, 4));
    assert!(near(s.hover_ned_m(), [3.5, -2.0, -4.25]));
    assert!((s.heading_rad() - heading).abs() < 1e-12);
    assert!((s.heading_deg - 42.971_834_635_446_24).abs() < 1e-9);
    assert!(m.validate().is_empty(), "{:?}", m.validate());
    // No limit is no limit for both budgets.
    let m = Mission::here(here, heading, 0);
    assert_eq!((m.max_fruits, m.stations[0].max_fruits), (0, 0));
}

#[test]
fn load_missions_resolves_builtin_relative_and_absolute_entries() {
    let dir = TempDir::new("missions");
    std::fs::create_dir_all(dir.join("m")).unwrap();
    std::fs::copy(shipped("short.yaml"), dir.join("m/one.yaml")).unwrap();
    let absolute = shipped("demo.yaml").display().to_string();
    let list = [DEMO_NAME.to_string(), "m/one.yaml".to_string(), absolute];
    let m = load_missions(&list, Some(dir.path())).unwrap();
    let names: Vec<&str> = m.iter().map(|m| m.name.as_str()).collect();
    assert_eq!(names, ["demo", "short", "demo"]);
    assert_eq!(m[0], demo());
    assert!(load_missions(&[], Some(dir.path())).unwrap().is_empty());

    // Relative to the configuration's directory, not the current one.
    let e = load_missions(&list, None).unwrap_err();
    let s = e.to_string();
    let MissionError::Entry { index, error } = e else {
        panic!("expected the entry named, got {s}");
    };
    assert_eq!(index, 1);
    assert!(matches!(*error, MissionError::Io { ref file, .. } if file == "m/one.yaml"));
    assert!(
        s.starts_with("missions[1] (param1 = 2): m/one.yaml: cannot read:"),
        "{s}"
    );
}

#[test]
fn load_missions_names_the_entry_and_file_of_a_bad_mission() {
    let dir = TempDir::new("missions-bad");
    std::fs::write(
        dir.join("low.yaml"),
        DEMO_YAML.replacen("altitude_m: 3.0", "altitude_m: 1.0", 1),
    )
    .unwrap();
    let list = [
        DEMO_NAME.to_string(),
        "absent.yaml".to_string(),
        "low.yaml".to_string(),
    ];
    let s = load_missions(&list, Some(dir.path()))
        .unwrap_err()
        .to_string();
    let absent = dir.join("absent.yaml").display().to_string();
    assert!(
        s.starts_with(&format!("missions[1] (param1 = 2): {absent}: cannot read")),
        "{s}"
    );
    let s = load_missions(&list[2..], Some(dir.path()))
        .unwrap_err()
        .to_string();
    let low = dir.join("low.yaml").display().to_string();
    assert!(
        s.starts_with(&format!(
            "missions[0] (param1 = 1): {low}: 1 invalid value(s)"
        )) && s.contains("stations[0].altitude_m: 1 m is below limits.min_altitude_m"),
        "{s}"
    );
}

#[test]
fn the_builtin_configuration_lists_the_demo_and_it_loads() {
    let c = Config::builtin().unwrap();
    assert_eq!(c.missions, [DEMO_NAME]);
    let m = load_missions(&c.missions, None).unwrap();
    assert_eq!(m, [demo()]);
}

#[test]
fn the_missions_list_is_optional_and_its_entries_are_checked() {
    let without = DEFAULT_YAML.replace("missions: [builtin:demo]", "");
    assert!(Config::from_yaml(&without, "c.yaml")
        .unwrap()
        .missions
        .is_empty());

    let text = DEFAULT_YAML.replace(
        "missions: [builtin:demo]",
        "missions: [builtin:demo, '', builtin:orchard, mission/short.yaml]",
    );
    let s = Config::from_yaml(&text, "c.yaml").unwrap_err().to_string();
    assert!(s.starts_with("c.yaml: 2 invalid setting(s):"), "{s}");
    assert!(
        s.contains("missions[1]: is empty: write a mission file's path or builtin:demo"),
        "{s}"
    );
    assert!(
        s.contains("missions[2]: `builtin:orchard` is not a built-in mission"),
        "{s}"
    );
}

/// The format's example in mission/README.md is a valid mission, with the hover point it says.
#[test]
fn the_readme_example_loads() {
    let readme = std::fs::read_to_string(shipped("README.md")).unwrap();
    let example = readme
        .split("## Example")
        .nth(1)
        .and_then(|s| s.split("```yaml\n").nth(1))
        .and_then(|s| s.split("```").next())
        .expect("an example block");
    let m = Mission::parse(example, "mission/README.md").unwrap();
    assert_eq!(
        (m.name.as_str(), m.end),
        ("row-3", EndAction::ReturnToLaunch)
    );
    assert!(near(m.stations[0].hover_ned_m(), [12.0, -3.9, -2.5]));
    assert!(near(m.stations[1].hover_ned_m(), [12.0, 7.2, -2.5]));
    assert_eq!(m.limits.time_budget_s, 600.0);
}
