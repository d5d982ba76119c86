//! Fruit tracking at a station: each look's sightings matched to the fruit seen before.
//!
//! In: the sightings of one look (local NED: centre, grasp point, stem seen, partly hidden,
//! size; perception locates a fruit the detector boxed twice once,
//! [`crate::perception::fruits::SAME_FRUIT_TWICE_M`]). Out: for each, the fruit it is (a
//! [`Track`], updated) or a new fruit. Pure: no clock, no I/O.

use nalgebra::Point3;

/// Two sightings closer than this are the same fruit (m): under half a fruit's length.
const SAME_FRUIT_M: f64 = 0.05;
/// A sighting of a fruit partly out of sight ([`crate::perception::fruits::Fruit::partly_hidden`])
/// is the same fruit as one seen whole closer than this (m): a fruit cut by the picture's
/// border had its centre pulled up to 45 mm towards the part in view (demo seeds 104, 108,
/// 110, 114). Matched to a neighbour by mistake, it changes nothing: such a sighting never
/// moves a fruit seen whole.
const SAME_FRUIT_PARTIAL_M: f64 = 0.08;

/// A fruit at the current station.
pub(super) struct Track {
    /// Its record in the mission report's fruit.
    pub(super) rec: usize,
    /// Its centre (local NED, m).
    pub(super) ned: Point3<f64>,
    /// The fixer's grasp point (local NED, m).
    pub(super) peduncle_ned: Point3<f64>,
    /// `peduncle_ned` is where a look saw the stem (not the 100 mm rule).
    pub(super) stem_seen: bool,
    /// The vehicle has moved once to bring the stem into view.
    pub(super) stem_looked: bool,
    /// Its place in the arms' reach was weighed once for the hover's margin (and the vehicle
    /// moved if it lay at an edge).
    pub(super) centred: bool,
    /// Seen in the latest look.
    pub(super) in_view: bool,
    /// Seen whole once (nothing of it out of sight): its estimate is from such a look.
    pub(super) whole_seen: bool,
    /// Its largest size as the latest look measured it (mm): the fruit's length, when it is
    /// seen whole.
    pub(super) size_mm: f64,
    /// The sequence completed; the next look tells whether it is gone.
    pub(super) believed_harvested: bool,
    /// Nothing more to do for it here (harvested or skipped).
    pub(super) done: bool,
}

/// One fruit as a look saw it (local NED, m).
pub(super) struct Sighting {
    pub(super) ned: Point3<f64>,
    /// The fixer's grasp point: on the stem when `stem_seen`, else from the fruit's shape.
    pub(super) peduncle_ned: Point3<f64>,
    pub(super) stem_seen: bool,
    /// Partly out of sight ([`crate::perception::fruits::Fruit::partly_hidden`]).
    pub(super) partial: bool,
    pub(super) size_mm: f64,
}

impl Track {
    /// A fruit first seen as `s`, its record at `rec`.
    pub(super) fn new(rec: usize, s: &Sighting) -> Self {
        Self {
            rec,
            ned: s.ned,
            peduncle_ned: s.peduncle_ned,
            stem_seen: s.stem_seen,
            stem_looked: false,
            centred: false,
            in_view: true,
            whole_seen: !s.partial,
            size_mm: s.size_mm,
            believed_harvested: false,
            done: false,
        }
    }

    /// Seen again as `s`: in view, and its estimate `s`'s unless `s` is partly out of sight
    /// and the fruit was seen whole before; the whole view's estimate stands. On the demo's
    /// frames (seeds 101-120, 1216 sightings) a fruit's centre was 15 mm from the truth
    /// (median) cut by the picture's border, 10 mm partly hidden by something nearer, 3.4 mm
    /// seen whole. Whether the estimate changed.
    pub(super) fn sighted(&mut self, s: &Sighting) -> bool {
        self.in_view = true;
        if s.partial && self.whole_seen {
            return false;
        }
        // A stem seen once is kept: from close in, where the arms reach the fruit, the
        // camera's field often ends below the stem, and the rule's point is worse than the
        // stem seen from farther away (README, Peduncle). It moves with the fruit's own
        // estimate.
        if s.stem_seen || !self.stem_seen {
            self.peduncle_ned = s.peduncle_ned;
        } else {
            self.peduncle_ned += s.ned - self.ned;
        }
        self.stem_seen |= s.stem_seen;
        self.ned = s.ned;
        self.whole_seen |= !s.partial;
        self.size_mm = s.size_mm;
        true
    }
}

/// How near track `t` a sighting `s` must be to be that fruit: [`SAME_FRUIT_M`], or, for a
/// sighting of a fruit partly out of sight, [`SAME_FRUIT_PARTIAL_M`] of one seen whole. Not
/// of one just harvested: a fruit seen there would count as still on the tree, and a
/// neighbour's partial sighting must not.
fn reach(t: &Track, s: &Sighting) -> f64 {
    if s.partial && t.whole_seen && !t.believed_harvested {
        SAME_FRUIT_PARTIAL_M
    } else {
        SAME_FRUIT_M
    }
}

/// What a sighting of a look is to the fruits already seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Match {
    /// That track's fruit.
    Track(usize),
    /// A fruit not seen before.
    New,
}

/// Each sighting of one look against `tracks`: pairs in reach ([`reach`]) are taken nearest
/// first, each track and each sighting once, since one look cannot see one fruit twice: a
/// neighbour 4-5 cm away (clusters put fruit that close) is not taken for the fruit beside
/// it, nor the fruit's estimate moved onto it. A sighting left over is a new fruit.
pub(super) fn assign(tracks: &[Track], seen: &[Sighting]) -> Vec<Match> {
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (i, s) in seen.iter().enumerate() {
        for (k, t) in tracks.iter().enumerate() {
            let d = (t.ned - s.ned).norm();
            if d < reach(t, s) {
                pairs.push((d, i, k));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out: Vec<Option<Match>> = vec![None; seen.len()];
    let mut taken = vec![false; tracks.len()];
    for (_, i, k) in pairs {
        if out[i].is_none() && !taken[k] {
            out[i] = Some(Match::Track(k));
            taken[k] = true;
        }
    }
    out.into_iter().map(|m| m.unwrap_or(Match::New)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn sighting(x_mm: f64, partial: bool, stem_seen: bool) -> Sighting {
        let ned = Point3::new(x_mm / 1000.0, 0.0, -2.0);
        Sighting {
            ned,
            peduncle_ned: ned - Vector3::new(0.0, 0.0, 0.1),
            stem_seen,
            partial,
            size_mm: if partial { 60.0 } else { 90.0 },
        }
    }

    /// Where each sighting went, one look at a time.
    fn one(tracks: &[Track], s: Sighting) -> Match {
        assign(tracks, &[s])[0]
    }

    #[test]
    fn a_sighting_belongs_to_the_nearest_track_in_reach() {
        let tracks = [
            Track::new(0, &sighting(0.0, false, false)),
            Track::new(1, &sighting(70.0, false, false)),
        ];
        // 40 mm from the first, 30 from the second: the nearer, not the first in the list.
        assert_eq!(one(&tracks, sighting(40.0, false, false)), Match::Track(1));
        assert_eq!(one(&tracks, sighting(-45.0, false, false)), Match::Track(0));
        assert_eq!(one(&tracks, sighting(-55.0, false, false)), Match::New);
    }

    #[test]
    fn a_partial_sighting_reaches_farther_to_a_fruit_seen_whole_and_not_just_harvested() {
        let whole = [Track::new(0, &sighting(0.0, false, false))];
        let partial_only = [Track::new(0, &sighting(0.0, true, false))];
        assert_eq!(one(&whole, sighting(70.0, true, false)), Match::Track(0));
        assert_eq!(one(&whole, sighting(70.0, false, false)), Match::New);
        assert_eq!(one(&whole, sighting(85.0, true, false)), Match::New);
        assert_eq!(one(&partial_only, sighting(70.0, true, false)), Match::New);
        let mut harvested = whole;
        harvested[0].believed_harvested = true;
        assert_eq!(one(&harvested, sighting(70.0, true, false)), Match::New);
        assert_eq!(
            one(&harvested, sighting(45.0, true, false)),
            Match::Track(0)
        );
    }

    #[test]
    fn one_look_gives_each_fruit_one_sighting_and_a_neighbour_its_own() {
        let tracks = [Track::new(0, &sighting(0.0, false, false))];
        // The fruit and, 44 mm beside it, a neighbour partly behind it: the nearer pair first,
        // whatever the look's order, and the neighbour is a fruit of its own.
        let look = [sighting(44.0, true, false), sighting(3.0, false, false)];
        assert_eq!(assign(&tracks, &look), vec![Match::New, Match::Track(0)]);
        // Seen alone, the neighbour would be taken for the fruit (within 8 cm, partly hidden).
        assert_eq!(one(&tracks, sighting(44.0, true, false)), Match::Track(0));
        // Two sightings in reach of the fruit: the nearer is it, the other a fruit of its own.
        let look = [sighting(30.0, false, false), sighting(6.0, false, false)];
        assert_eq!(assign(&tracks, &look), vec![Match::New, Match::Track(0)]);
        assert!(assign(&tracks, &[]).is_empty());
    }

    #[test]
    fn a_partial_sighting_never_moves_a_fruit_seen_whole() {
        let mut t = Track::new(0, &sighting(0.0, false, false));
        t.in_view = false;
        assert!(!t.sighted(&sighting(30.0, true, true)));
        assert!(t.in_view);
        assert_eq!(t.ned, sighting(0.0, false, false).ned);
        assert!(!t.stem_seen, "nothing of the partial sighting is taken");
        assert_eq!(t.size_mm, 90.0);
        // Seen whole again, it moves there.
        assert!(t.sighted(&sighting(10.0, false, true)));
        assert_eq!(t.ned, sighting(10.0, false, false).ned);
        assert!(t.stem_seen);
    }

    #[test]
    fn a_fruit_only_ever_partly_seen_follows_its_latest_sighting_until_seen_whole() {
        let mut t = Track::new(0, &sighting(0.0, true, false));
        assert!(t.sighted(&sighting(20.0, true, false)));
        assert_eq!(t.ned.x, 0.02);
        assert!(!t.whole_seen);
        assert!(t.sighted(&sighting(30.0, false, false)));
        assert!(t.whole_seen);
        assert!(!t.sighted(&sighting(40.0, true, false)));
        assert_eq!(t.ned.x, 0.03);
    }

    #[test]
    fn a_stem_seen_once_is_kept_and_moves_with_the_fruit() {
        let mut t = Track::new(0, &sighting(0.0, false, true));
        let mut later = sighting(10.0, false, false);
        later.peduncle_ned.z += 0.05; // the shape rule's point, elsewhere
        assert!(t.sighted(&later));
        let moved = sighting(0.0, false, true).peduncle_ned + Vector3::new(0.01, 0.0, 0.0);
        assert!((t.peduncle_ned - moved).norm() < 1e-12);
        assert!(t.stem_seen);
    }
}
