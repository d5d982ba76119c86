//! The demo's two figures, drawn from its [`DemoSummary`] into the report directory.
//!
//! - `flight.png`: the top row from above (east right, north up), the bottom row from the
//!   side (north, or along the station's heading, right; altitude up), all at one scale per
//!   panel and in metres; the first column is the whole flight, then one column zoomed on each
//!   tree (its canopy face ± 1 m; the side view keeps what is within 1 m across the heading).
//!   Drawn: the vehicle's true track coloured by mission phase, each station's canopy face
//!   (brown) and hover point (square, its tick the heading), every true fruit of the world
//!   coloured by the simulator's outcome (green harvested, red attempted and failed, with the
//!   outcome in words, grey untouched) and numbered as the companion numbered it if it saw
//!   it, and the companion's estimate of each fruit it saw (a cross, joined to the true fruit).
//! - `timeline.png`: seconds from the mission's start across; on top the mission phases and
//!   the stations, then one row per fruit the companion saw: when it was first seen, its
//!   harvest attempts (target chosen to arms home) coloured by the simulator's final outcome
//!   (earlier attempts lighter), and the companion's and the simulator's verdicts in words.
//!
//! Drawn with the app's plot helpers ([`avoharvest::plot`]: text in a bitmap font, ticks,
//! panels, the palette, legend swatches, label placing, clipping), as the app's own figures.
//!
//! Each figure is drawn in a module of its own (`flight`, `timeline`); what is about both and
//! only the demo's is here: the header, the outcome colours, the fruit swatches.

use anyhow::{Context, Result};
use plotters::prelude::*;
use std::path::{Path, PathBuf};

use super::world::{Verdict, WorldFruit};
use super::{DemoFruit, DemoSummary};
use avoharvest::plot::{err, text, text_width, title_block, Area, GLYPH, TITLE_BLOCK};
use avoharvest::plot::{C_FAILED, C_HARVESTED, C_UNTOUCHED};

mod flight;
mod timeline;

use flight::draw_flight;
pub use flight::flight_size;
use timeline::draw_timeline;
pub use timeline::timeline_size;

/// The flight figure's file name in the report directory.
pub const FLIGHT_PNG: &str = "flight.png";
/// The timeline figure's file name in the report directory.
pub const TIMELINE_PNG: &str = "timeline.png";

/// The figure title's block (px).
const HEADER: i32 = TITLE_BLOCK;

/// The colour of a true fruit's outcome, as the simulator judged it.
fn verdict_color(v: Verdict) -> RGBColor {
    match v {
        Verdict::Harvested => C_HARVESTED,
        Verdict::Failed => C_FAILED,
        Verdict::Untouched => C_UNTOUCHED,
    }
}

/// Draws `flight.png` and `timeline.png` from `s` into `dir`; returns their paths.
pub fn draw(s: &DemoSummary, dir: &Path) -> Result<Vec<PathBuf>> {
    let flight = dir.join(FLIGHT_PNG);
    draw_flight(s, &flight).with_context(|| format!("drawing {}", flight.display()))?;
    let timeline = dir.join(TIMELINE_PNG);
    draw_timeline(s, &timeline).with_context(|| format!("drawing {}", timeline.display()))?;
    Ok(vec![flight, timeline])
}

/// The title and the counts, common to both figures.
fn header(root: &Area, s: &DemoSummary, what: &str) -> Result<()> {
    let num = |x: f64, unit: &str| {
        if x.is_finite() {
            format!("{x:.1}{unit}")
        } else {
            "-".into()
        }
    };
    let title = format!(
        "AVOHARVEST DEMO: MISSION '{}', SEED {}: {what}",
        s.mission, s.seed
    );
    let counts = format!(
        "{} seen, {} attempted, {} harvested (the simulator's count; the companion claims {}), mean cycle {}",
        s.fruits_seen,
        s.fruits_attempted,
        s.fruits_harvested,
        s.companion_harvested,
        num(s.mean_cycle_s, " s"),
    );
    let outcome = format!(
        "{} safety violation(s); {} in {:.0} s; final ack {}; compensation {}",
        s.safety_violations,
        s.mission_end,
        s.duration_s,
        s.final_ack,
        if s.compensation { "on" } else { "off" }
    );
    title_block(root, &title, [&counts, &outcome])?;
    Ok(())
}

/// Where a legend row's entries start (px): past its heading, at most 16 characters.
const LEGEND_KEYS: i32 = 16 + 16 * GLYPH;

/// Each phase of `s` as `(phase, seconds)`, as the legends take them.
fn phase_lengths(s: &DemoSummary) -> impl Iterator<Item = (&'static str, f64)> + '_ {
    s.phases.iter().map(|p| (p.phase, p.end_s - p.start_s))
}

/// A row of the true fruits' outcome swatches from `(x, y)`; returns where the row ends.
fn fruit_swatches(root: &Area, x: i32, y: i32) -> Result<i32> {
    let mut cx = x;
    for (c, label) in [
        (C_HARVESTED, "harvested"),
        (C_FAILED, "attempted, failed (outcome in words)"),
        (C_UNTOUCHED, "untouched"),
    ] {
        root.draw(&Circle::new((cx + 5, y + 5), 5, c.filled()))
            .map_err(err)?;
        text(root, cx + 16, y + 1, label, 1, &BLACK)?;
        cx += 16 + text_width(label) + 20;
    }
    Ok(cx)
}

/// The true fruit the companion's `d` was judged against, if the simulator found one near.
fn true_fruit<'a>(s: &'a DemoSummary, d: &DemoFruit) -> Option<&'a WorldFruit> {
    d.truth_id
        .and_then(|id| s.world_fruits.iter().find(|w| w.id == id))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demo::Spread;
    use avoharvest::mission::file::Station;
    use avoharvest::mission::runner::PhaseRecord;
    use std::collections::HashSet;

    fn station(name: &str, east: f64) -> Station {
        Station {
            name: name.into(),
            tree_ne_m: [8.0, east],
            heading_deg: 0.0,
            altitude_m: 3.0,
            standoff_m: 0.9,
            max_fruits: 2,
        }
    }

    fn phase(phase: &'static str, station: Option<usize>, start_s: f64, end_s: f64) -> PhaseRecord {
        PhaseRecord {
            phase,
            station,
            start_s,
            end_s,
        }
    }

    fn world_fruit(id: usize, ned_m: [f64; 3], verdict: Verdict, outcome: &str) -> WorldFruit {
        WorldFruit {
            id,
            station: id / crate::demo::world::IDS_PER_TREE,
            ned_m,
            verdict,
            outcome: outcome.into(),
        }
    }

    fn seen(
        id: u32,
        station: usize,
        ned_m: [f64; 3],
        truth_id: usize,
        attempts: Vec<[f64; 2]>,
        companion: &str,
    ) -> DemoFruit {
        DemoFruit {
            id,
            station,
            ned_m,
            companion: companion.into(),
            truth: "Harvested".into(),
            attempts,
            repositions: 1,
            stem_seen: true,
            stem_look: false,
            centred: false,
            seen_s: 10.0 + f64::from(id),
            truth_id: Some(truth_id),
            aims: Vec::new(),
        }
    }

    /// Two trees: a fruit harvested at the second try, one missed that the companion
    /// believes harvested, one seen and never touched, one never seen.
    fn summary() -> DemoSummary {
        let spread = Spread {
            median: 10.0,
            p95: 15.0,
            n: 3,
        };
        let track: Vec<[f64; 4]> = (0..300)
            .map(|k| {
                let t = f64::from(k) * 0.2;
                let n = (t / 10.0).min(1.0) * 7.1;
                let e = if t > 40.0 {
                    ((t - 40.0) / 5.0).min(1.0) * 4.0
                } else {
                    0.0
                };
                [t, n, e, -(t / 3.0).min(1.0) * 3.0]
            })
            .collect();
        DemoSummary {
            mission: "test".into(),
            seed: 7,
            compensation: true,
            final_ack: "MAV_RESULT_ACCEPTED".into(),
            mission_end: "Completed".into(),
            progress_acks: 3,
            status_texts: 4,
            ground_texts: Vec::new(),
            fruits_seen: 3,
            fruits_attempted: 2,
            fruits_harvested: 1,
            companion_harvested: 1,
            success_rate: 0.5,
            mean_cycle_s: 9.0,
            safety_violations: 0,
            violations: Vec::new(),
            staging_error_mm: spread,
            phase_s: Vec::new(),
            perception_ms: spread,
            fault: None,
            duration_s: 60.0,
            fruits: vec![
                seen(
                    1,
                    0,
                    [8.2, 0.05, -2.5],
                    3,
                    vec![[12.0, 20.0], [21.0, 30.0]],
                    "harvested",
                ),
                seen(2, 0, [8.3, -0.1, -2.6], 5, vec![[31.0, 39.0]], "harvested"),
                seen(3, 1, [8.4, 4.1, -2.4], 1002, Vec::new(), "left: the budget"),
            ],
            track,
            stations: vec![station("tree-1", 0.0), station("tree-2", 4.0)],
            phases: vec![
                phase("start", None, 0.0, 0.001),
                phase("takeoff", None, 0.001, 3.0),
                phase("transit", Some(0), 3.0, 10.0),
                phase("look", Some(0), 10.0, 11.0),
                phase("harvest", Some(0), 12.0, 39.0),
                phase("transit", Some(1), 40.0, 45.0),
                phase("look", Some(1), 45.0, 47.0),
                phase("reposition", Some(1), 47.0, 50.0),
                phase("end", None, 50.0, 60.0),
            ],
            world_fruits: vec![
                world_fruit(3, [8.21, 0.04, -2.51], Verdict::Harvested, "harvested"),
                world_fruit(
                    5,
                    [8.31, -0.12, -2.6],
                    Verdict::Failed,
                    "fixer missed (23 mm)",
                ),
                world_fruit(1002, [8.41, 4.1, -2.4], Verdict::Untouched, "untouched"),
                world_fruit(1004, [8.6, 3.9, -2.7], Verdict::Untouched, "untouched"),
            ],
        }
    }

    fn check(path: &Path, size: (u32, u32)) {
        let img = image::open(path)
            .unwrap_or_else(|e| panic!("{} does not decode: {e}", path.display()))
            .to_rgb8();
        assert_eq!(img.dimensions(), size, "{}", path.display());
        let colours: HashSet<[u8; 3]> = img.pixels().map(|p| p.0).collect();
        assert!(
            colours.len() >= 8,
            "{}: only {} colours",
            path.display(),
            colours.len()
        );
    }

    #[test]
    fn both_figures_are_drawn() {
        let dir = std::env::temp_dir().join(format!("avoharvest-demo-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let s = summary();
        let files = draw(&s, &dir).expect("drawing");
        assert_eq!(files, vec![dir.join(FLIGHT_PNG), dir.join(TIMELINE_PNG)]);
        check(&files[0], flight_size(2));
        check(&files[1], timeline_size(3));
        std::fs::remove_dir_all(&dir).expect("cleaning up");
    }
}
