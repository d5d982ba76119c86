//! The companion's STATUSTEXT lines as a ground station hears them: chunks joined back into
//! lines ([`Reassembler`]) and the `AvoHarvest: ...` lines read ([`parse`]).
//!
//! The lines are written by `src/mission/runner.rs` and `src/mission/engine.rs` (and the link's
//! own in `src/link/core/`); both the flight summary ([`super::summary`]) and the live monitor
//! ([`crate::monitor`]) read them here, so a change of wording is fixed in one place.

use mavlink::dialects::ardupilotmega as apm;

use serde::Serialize;

use crate::link::codec::text;

/// What the companion's STATUSTEXT lines start with.
pub const COMPANION_PREFIX: &str = "AvoHarvest: ";
/// STATUSTEXTs being reassembled at once at most.
const MAX_PARTIAL: usize = 8;
/// A STATUSTEXT chunk's text length; a shorter one ends its line.
pub const CHUNK: usize = 50;

/// What one companion line says (its [`COMPANION_PREFIX`] removed), as [`parse`] reads it.
#[derive(Debug, Clone, PartialEq)]
pub enum Line {
    /// `mission 'NAME': N station(s)`: a mission started.
    Start(String),
    /// `mission 'NAME' HOW; H harvested, A attempted, S seen in D s`: name, how (`completed`,
    /// `failed: why`, `cancelled: why`), the counts (harvested, attempted, seen) and the
    /// duration (s).
    Final(String, String, [u32; 3], f64),
    /// `landed: taking off to ...`.
    Takeoff,
    /// `station N 'NAME': flying to (X, Y, Z) m, heading H deg`: the station.
    Transit(StationLine),
    /// `look: K fruit located (N new[, G harvested fruit gone]), perception P ms`.
    Look {
        /// Fruits seen for the first time.
        new: u32,
        /// Fruits harvested before and no longer on the tree.
        gone: u32,
        /// The look's perception time (ms).
        perception_ms: Option<f64>,
    },
    /// `fruit N out of reach: moving ...`, `fruit N stem out of view: moving ...`, `fruit N
    /// at the edge of reach: moving ...` (the fruit) or `fruit seen before are out of view`.
    Reposition(Option<u32>),
    /// `harvesting fruit N (attempt K)`: the fruit.
    Attempt(u32),
    /// `fruit N: WORDS, T s target to home`: the fruit and the sequence's outcome in the
    /// companion's words (`completed`, `failed (why); stowed: B`, `aborted (why); stowed: B`).
    AttemptEnd(u32, String),
    /// `fruit N skipped after K attempts`: the fruit and the attempts.
    Skipped(u32, u32),
    /// `backing away from the tree ...` or `mission done: ...`: the end action.
    End,
    /// Any other line (none of the above, or one of them garbled).
    Other,
}

/// A station as the companion's transit line names it: `station N 'NAME': flying to (X, Y,
/// Z) m, heading H deg`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StationLine {
    /// Station index (0-based).
    pub index: usize,
    /// Its name in the mission file.
    pub name: String,
    /// The hover point in the autopilot's local NED frame (m), if the line has it.
    pub hover_ned_m: Option<[f64; 3]>,
    /// The heading held there (deg from north), if the line has it.
    pub heading_deg: Option<f64>,
}

fn num<T: std::str::FromStr>(s: &str) -> Option<T> {
    s.trim().parse().ok()
}

/// `fruit N...`: the number and the rest.
fn fruit_id(s: &str) -> Option<(u32, &str)> {
    let rest = s.strip_prefix("fruit ")?;
    let digits = rest
        .find(|c: char| !c.is_ascii_digit())
        .unwrap_or(rest.len());
    Some((num(&rest[..digits])?, &rest[digits..]))
}

fn parse_final(rest: &str) -> Option<Line> {
    let (head, counts) = rest.rsplit_once("; ")?;
    let how_at = ["' completed", "' failed", "' cancelled"]
        .iter()
        .filter_map(|k| head.rfind(k))
        .max()?;
    let name = head[..how_at].to_string();
    let how = head[how_at + 2..].to_string();
    let (h, rest) = counts.split_once(" harvested, ")?;
    let (a, rest) = rest.split_once(" attempted, ")?;
    let (s, rest) = rest.split_once(" seen in ")?;
    let d = rest.strip_suffix(" s")?;
    Some(Line::Final(name, how, [num(h)?, num(a)?, num(s)?], num(d)?))
}

fn parse_look(rest: &str) -> Option<Line> {
    let (_, counts) = rest.split_once(" fruit located (")?;
    let (new, more) = counts.split_once(" new")?;
    let gone = more
        .strip_prefix(", ")
        .and_then(|g| g.split_once(" harvested fruit gone"))
        .and_then(|(g, _)| num(g))
        .unwrap_or(0);
    let perception_ms = rest
        .rsplit_once(", perception ")
        .and_then(|(_, p)| p.strip_suffix(" ms"))
        .and_then(num);
    Some(Line::Look {
        new: num(new)?,
        gone,
        perception_ms,
    })
}

/// `N 'NAME': flying to (X, Y, Z) m, heading H deg` (after `station `): the station, 1-based
/// in the line, 0-based here; the hover point and heading where the line has them whole.
fn parse_transit(rest: &str) -> Option<Line> {
    let (n, more) = rest.split_once(" '")?;
    let (name, to) = more.rsplit_once("': flying to ")?;
    let hover_ned_m = to
        .strip_prefix('(')
        .and_then(|r| r.split_once(") m"))
        .and_then(|(xyz, _)| {
            let v: Vec<f64> = xyz.split(", ").map(num).collect::<Option<_>>()?;
            <[f64; 3]>::try_from(v).ok()
        })
        .filter(|p| p.iter().all(|x| x.is_finite()));
    let heading_deg = to
        .rsplit_once(", heading ")
        .and_then(|(_, h)| h.strip_suffix(" deg"))
        .and_then(num::<f64>)
        .filter(|h| h.is_finite());
    Some(Line::Transit(StationLine {
        index: num::<usize>(n)?.saturating_sub(1),
        name: name.to_string(),
        hover_ned_m,
        heading_deg,
    }))
}

/// Reads one companion line (its [`COMPANION_PREFIX`] removed); never fails: what it cannot
/// read is [`Line::Other`].
pub fn parse(line: &str) -> Line {
    let parsed = if let Some(rest) = line.strip_prefix("mission '") {
        if let Some(name) = rest
            .strip_suffix(" station(s)")
            .and_then(|r| r.rsplit_once("': "))
            .map(|(n, _)| n)
        {
            Some(Line::Start(name.to_string()))
        } else {
            parse_final(rest)
        }
    } else if line.starts_with("landed: taking off") {
        Some(Line::Takeoff)
    } else if let Some(rest) = line.strip_prefix("station ") {
        parse_transit(rest)
    } else if let Some(rest) = line.strip_prefix("look: ") {
        parse_look(rest)
    } else if line.starts_with("fruit seen before are out of view") {
        Some(Line::Reposition(None))
    } else if let Some(rest) = line.strip_prefix("harvesting fruit ") {
        rest.split_once(' ')
            .and_then(|(n, _)| num(n))
            .or_else(|| num(rest))
            .map(Line::Attempt)
    } else if line.starts_with("backing away from the tree") || line.starts_with("mission done") {
        Some(Line::End)
    } else if let Some((id, rest)) = fruit_id(line) {
        if [
            " out of reach",
            " stem out of view",
            " at the edge of reach",
        ]
        .iter()
        .any(|p| rest.starts_with(p))
        {
            Some(Line::Reposition(Some(id)))
        } else if let Some(n) = rest
            .strip_prefix(" skipped after ")
            .and_then(|r| r.strip_suffix(" attempts"))
        {
            num(n).map(|n| Line::Skipped(id, n))
        } else if let Some(words) = rest.strip_prefix(": ") {
            let words = words
                .rsplit_once(", ")
                .filter(|(_, t)| t.ends_with(" s target to home"))
                .map_or(words, |(w, _)| w);
            Some(Line::AttemptEnd(id, words.to_string()))
        } else {
            None
        }
    } else {
        None
    };
    parsed.unwrap_or(Line::Other)
}

/// Joins STATUSTEXT chunks (MAVLink 2 `id`/`chunk_seq`) back into lines, per sender; holds
/// at most a few lines open at once, so a lost last chunk cannot make it grow.
#[derive(Debug, Default)]
pub struct Reassembler {
    /// Lines being reassembled: sender, id, text so far.
    partial: Vec<(u32, u8, u16, String)>,
}

impl Reassembler {
    /// Takes one STATUSTEXT from `(sys, comp)`; the whole line once its last chunk is in.
    pub fn push(&mut self, sys: u32, comp: u8, s: &apm::STATUSTEXT_DATA) -> Option<String> {
        let piece = text(&s.text);
        let last = piece.len() < CHUNK;
        if s.id == 0 {
            return Some(piece);
        }
        let at = match self
            .partial
            .iter()
            .position(|p| (p.0, p.1, p.2) == (sys, comp, s.id))
        {
            Some(i) => i,
            None => {
                if self.partial.len() >= MAX_PARTIAL {
                    self.partial.remove(0);
                }
                self.partial.push((sys, comp, s.id, String::new()));
                self.partial.len() - 1
            }
        };
        self.partial[at].3.push_str(&piece);
        // 256 chunks at most: a line never grows past that.
        if last || s.chunk_seq == u8::MAX {
            return Some(self.partial.remove(at).3);
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_runners_lines_parse() {
        assert_eq!(
            parse("mission 'short': 1 station(s)"),
            Line::Start("short".into())
        );
        assert_eq!(
            parse(
                "mission 'short' failed: link lost; then x; 1 harvested, 2 attempted, 3 seen in 57 s"
            ),
            Line::Final(
                "short".into(),
                "failed: link lost; then x".into(),
                [1, 2, 3],
                57.0
            )
        );
        assert_eq!(parse("landed: taking off to 3.0 m"), Line::Takeoff);
        assert_eq!(
            parse("station 2 'tree 2's': flying to (7.1, 0.0, -3.0) m, heading 90 deg"),
            Line::Transit(StationLine {
                index: 1,
                name: "tree 2's".into(),
                hover_ned_m: Some([7.1, 0.0, -3.0]),
                heading_deg: Some(90.0),
            })
        );
        // A line cut short still names the station.
        assert_eq!(
            parse("station 3 'x': flying to (7.1, 0.0"),
            Line::Transit(StationLine {
                index: 2,
                name: "x".into(),
                hover_ned_m: None,
                heading_deg: None,
            })
        );
        assert_eq!(parse("station 1: nothing left to harvest"), Line::Other);
        assert_eq!(
            parse("look: 3 fruit located (2 new, 1 harvested fruit gone), perception 412 ms"),
            Line::Look {
                new: 2,
                gone: 1,
                perception_ms: Some(412.0)
            }
        );
        assert_eq!(
            parse("look: 0 fruit located (0 new), perception 97 ms"),
            Line::Look {
                new: 0,
                gone: 0,
                perception_ms: Some(97.0)
            }
        );
        assert_eq!(
            parse("fruit 3 out of reach: moving (0.10, 0.00, 0.00) m, arms stowed (move 1)"),
            Line::Reposition(Some(3))
        );
        assert_eq!(
            parse(
                "fruit 4 stem out of view: moving (0.04, -0.02, -0.04) m, arms stowed (to see it)"
            ),
            Line::Reposition(Some(4))
        );
        assert_eq!(
            parse("fruit 5 at the edge of reach: moving (0.01, 0.00, 0.01) m, arms stowed (to centre it)"),
            Line::Reposition(Some(5))
        );
        assert_eq!(parse("harvesting fruit 12 (attempt 2)"), Line::Attempt(12));
        assert_eq!(
            parse(
                "fruit 12: failed (drift 0.08 m, hover guard); stowed: true, 6.2 s target to home"
            ),
            Line::AttemptEnd(
                12,
                "failed (drift 0.08 m, hover guard); stowed: true".into()
            )
        );
        assert_eq!(
            parse("fruit 4 skipped after 2 attempts"),
            Line::Skipped(4, 2)
        );
        assert_eq!(parse("mission done: landing"), Line::End);
        assert_eq!(parse("in control at (0.0, 0.0, -3.0) m"), Line::Other);
        assert_eq!(parse("fruit 999999999999999999999 skipped"), Line::Other);
    }

    fn chunk(id: u16, seq: u8, text: &str) -> apm::STATUSTEXT_DATA {
        let mut buf = [0u8; 50];
        buf[..text.len()].copy_from_slice(text.as_bytes());
        apm::STATUSTEXT_DATA {
            severity: apm::MavSeverity::MAV_SEVERITY_INFO,
            text: buf.into(),
            id,
            chunk_seq: seq,
        }
    }

    #[test]
    fn chunks_join_per_sender_and_id() {
        let long = "x".repeat(CHUNK);
        let mut r = Reassembler::default();
        assert_eq!(r.push(1, 191, &chunk(0, 0, "whole")), Some("whole".into()));
        assert_eq!(r.push(1, 191, &chunk(7, 0, &long)), None);
        // Another sender's line with the same id does not mix in.
        assert_eq!(r.push(1, 1, &chunk(7, 0, "other")), Some("other".into()));
        assert_eq!(
            r.push(1, 191, &chunk(7, 1, "end")),
            Some(format!("{long}end"))
        );
        // Lines whose last chunk never comes are dropped, oldest first.
        for id in 100..120 {
            assert_eq!(r.push(1, 191, &chunk(id, 0, &long)), None);
        }
        assert!(r.partial.len() <= MAX_PARTIAL);
    }
}
