//! SITL arm and fruit physics: it judges a harvest from its own truth (the scene's fruit and
//! peduncles, the arms as the servos really are), never from what the companion reports.
//! Pure and deterministic: stepped with explicit times, seeded, no I/O.
//!
//! # Placement
//! Fruit are fixed in local NED ([`HangingFruit::from_scene`], with [`tree_to_ned`] saying
//! where the tree stands). Each step the arm base frame rides on the vehicle through
//! [`Mounting`]: a staging point `p_arm` (FK, mm) is at `ned + R_att (t_mount + R_mount p_arm)`.
//!
//! # The iris hand (capture)
//! When the finger closure rises through [`FINGERS_CLOSED`], the closing is judged against
//! the nearest fruit on the tree. With `n` the hand's approach axis and `e` the fruit centre
//! minus the hand's staging point, split into axial `e·n` and lateral `e_l = e - (e·n) n`:
//! - the fingers' contact span must straddle the fruit's widest section, else closing squeezes
//!   the fruit out of the iris like a cone: `|e·n| <= FINGER_LENGTH_MM / 2`;
//! - the fruit's silhouette on the iris plane, shifted by `e_l`, must fit in the opening of
//!   radius `R = HAND_OPENING_MM / 2`: `max_v (h(v) + e_l·v) <= R` over unit `v` in that plane,
//!   with `h` the support function of the egg (two half-ellipsoids, semi-axes `r, h_top, r`
//!   and `r, h_bottom, r`): `h(v) = sqrt(r² (u_x² + u_z²) + h_half² u_y²)`, `u` = `v` in the
//!   fruit frame, `h_half = h_top` when `u_y > 0`. The centred slack `R - max_v h(v)`
//!   ([`HangingFruit::lateral_slack_mm`]) is 110 mm minus the fruit's width across the hand,
//!   halved: a big fruit has less. Side-on, a 9 cm fruit of the scene leaves ~6 mm towards its
//!   broad end (49 mm of its length lie below the centre) and ~24 mm sideways (61 mm girth).
//!
//! # The fixer's jaw (hold)
//! When the jaw closure rises through [`JAW_CLOSED`], the jaw holds the nearest peduncle iff
//! its staging point is within `(JAW_OPENING_MM - 2 PEDUNCLE_RADIUS_M) / 2` (16 mm) of the
//! peduncle's axis, at a point at least [`JAW_HALF_WIDTH_MM`] from either end (not on the
//! fruit's shoulder, not on the branch). It holds until the jaw opens past [`JAW_RELEASED`].
//! Closing pulls the peduncle into the jaw, and from then on the held point moves with the jaw:
//! the fruit below it hangs from the vehicle, translated by the jaw's displacement from that
//! point at rest, while the peduncle above and the twig bend (why the paper adds the fixer: it
//! "stabilizes" the fruit for the gripper). Carried farther than
//! [`HangingFruit::clamp_slip_m`] (the jaw's friction against those springs; ~5-11 cm over the
//! scene's peduncles, beyond the hover guard's tolerance) the peduncle slips out and the fruit
//! springs back to rest; so it does when the jaw opens.
//!
//! # What stops a tool
//! A peduncle the open jaw would hold closing now (the judgement above), or holds, stops the
//! jaw's servo at [`HELD_CLOSURE`]; a fruit the open iris would capture, or holds, stops the
//! fingers' ([`HarvestPhysics::tool_stops`], put in the servo's way by the bench's readout).
//! A tool closing on nothing turns its whole stroke: the companion reads the miss back, as it
//! would from a real servo stalled, or not, against what it grips.
//!
//! # The peduncle (an elastic spring) and detachment
//! The peduncle (diameter `d`, length `l_p` from the stem end to the branch) is a torsional
//! spring `GJ / l` (`J = π d⁴/32`) in series with the twig it hangs from (torsion
//! [`TWIG_TORSION_NM_PER_RAD`]), and a bending cantilever `3 EI / l_p³` (`I = π d⁴/64`,
//! `E = 2 (1 + ν) G`). A wrist twist `φ` (wrist angle now minus at capture, at most the servo's
//! [`WRIST_STROKE_RAD`]) loads the abscission zone at the stem end with torque `τ = k φ`:
//! - fixer holding at distance `l_f` from the stem end: `k = GJ / l_f`: the twist acts on the
//!   short clamped piece only;
//! - fixer not holding: `k = 1 / (l_p / GJ + 1 / k_twig)`: most of the twist winds up the soft
//!   peduncle and twig as elastic energy `½ k φ²` instead of loading the stem end, and unwinds
//!   when the hand lets go (why the paper adds the fixer).
//!
//! The fruit detaches when `τ >= τ_b`, its breaking torque, drawn once per fruit from the seed,
//! uniform in [`BREAKING_TORQUE_NM`]. The constants are chosen (stated as such: the paper gives
//! no stem mechanics) so that (a) with the fixer holding anywhere on any scene peduncle
//! (`l_f <= 0.17 m`), a twist of [`TWIST_THRESHOLD_RAD`] exceeds the strongest `τ_b`: it always
//! detaches; (b) without it, `k φ` at the threshold and at the full stroke lies strictly inside
//! the `τ_b` range for every scene peduncle (0.08-0.17 m), so the twist detaches the fruit with
//! probability `P = (k φ - τ_lo) / (τ_hi - τ_lo)` ([`HangingFruit::free_detach_probability`]),
//! ~0.3-0.45 at 90°, never 0 and never 1; (c) `τ_hi` is well under the wrist servo's torque
//! (LX-16A, ~17 kg·cm = 1.67 N·m at 7 V, paper Sec. II-B). The tests check (a) and (b).
//!
//! A captured fruit moves with the hand. Still attached, it is pulled out of the fingers when
//! the hand has displaced it from where it hangs (at rest, or where the jaw carries it) by more
//! than the peduncle's bending spring lets the grip hold: `δ = F_grip l_p³ / (3 EI)`
//! ([`GRIP_FORCE_N`]; 28-170 mm over the scene's peduncles); it then springs back to rest.
//! Fruit mass does not enter: the scene's fruits, at ~1 g/cm³ over their own volume
//! `(2/3) π r² (h_top + h_bottom)`, weigh ~70-380 g (~180 g at 9 cm, like a 150-300 g Hass),
//! under 4 N, far below the grip.
//!
//! # Harvest, drop
//! A detached fruit in the closed hand is harvested when the hand reaches the deposit (its
//! staging point within [`DEPOSIT_RADIUS_MM`] of the deposit point, arm frame). If the fingers
//! open past [`FINGERS_RELEASED`] before that, it is dropped. Both leave the tree
//! ([`HarvestPhysics::update_scene`] tells the renderer).
//!
//! # Safety violations
//! Counted at their onset, with the time: an arm touching the chassis or the other arm (the
//! companion's own collision model); an arm out of its stowed pose (any joint more than
//! [`STOW_TOLERANCE_RAD`] from `Arm::home()`) while the vehicle translates (speed above
//! [`TRANSLATING_SPEED_MPS`]); after [`HarvestPhysics::abort_at`], any joint moving more than
//! [`SETTLE_TOLERANCE_RAD`] from where it was at the end of the [`ABORT_GRACE_S`] in which the
//! sequence opens the hands and stows.

use avoharvest::estimate::state::VehiclePose;
use avoharvest::model::frames::Mounting;
use avoharvest::model::robot::{ArmId, Joints, Robot};
use avoharvest::time::Timestamp;
use nalgebra::{IsometryMatrix3, Point3, Translation3, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use crate::orchard::{Scene, PEDUNCLE_RADIUS_M};

mod fruit;
pub use fruit::*;

/// Finger closure (0 open .. 1 closed) at which the iris has closed on a fruit.
pub const FINGERS_CLOSED: f64 = 0.9;
/// Finger closure below which the iris no longer holds a fruit: lower than
/// [`FINGERS_CLOSED`] so servo jitter around one level cannot close and open it repeatedly.
pub const FINGERS_RELEASED: f64 = 0.5;
/// Jaw closure (0 open .. 1 closed) at which the jaw has closed.
pub const JAW_CLOSED: f64 = 0.9;
/// Closure at which a held peduncle stops the jaw, or a fruit in the iris the fingers: just
/// past the judged closing ([`JAW_CLOSED`], [`FINGERS_CLOSED`]) so that the closing is judged,
/// and short of the full stroke by more than a read-back's tolerance, so that the companion
/// tells a tool that holds something from one that closed on nothing.
pub const HELD_CLOSURE: f64 = 0.92;
/// Jaw closure below which it lets the peduncle go (hysteresis as for the fingers).
pub const JAW_RELEASED: f64 = 0.5;
/// Closings farther than this from every fruit (mm) touched nothing: a hand-span away.
pub const NEAR_MM: f64 = HAND_OPENING_MM;

/// How near the deposit point the hand must bring a detached fruit (mm): a hand's radius.
pub const DEPOSIT_RADIUS_MM: f64 = HAND_OPENING_MM / 2.0;
/// A joint this close to its home angle counts as stowed (rad; 5°, about twenty LX-16A
/// steps of 0.24°).
pub const STOW_TOLERANCE_RAD: f64 = 5.0 * std::f64::consts::PI / 180.0;
/// The vehicle translates above this speed (m/s): well above the hover's wind drift (a few
/// cm/s in the mock autopilot), well below an approach leg.
pub const TRANSLATING_SPEED_MPS: f64 = 0.25;
/// Time after an abort in which the arms may still move (s): the hands open, then the arms
/// unwind one at a time along the paths they came (the only checked ones). From the middle
/// of a harvest that is four moves back, both arms' approaches among them: at most 3.65 s on
/// servos that keep time (`tests/harvest.rs` aborts at every step), 4.2 s measured over the
/// emulated bus (a read-back at every waypoint), with margin.
pub const ABORT_GRACE_S: f64 = 4.5;
/// Joint motion after the grace that still counts as standing still (rad; 1°: servo jitter
/// of a few 0.24° steps).
pub const SETTLE_TOLERANCE_RAD: f64 = std::f64::consts::PI / 180.0;

/// The arms as the servos actually are.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmsState {
    /// Gripper arm joints (rad).
    pub gripper: Joints,
    /// Fixer arm joints (rad).
    pub fixer: Joints,
    /// Iris finger closure, 0 open .. 1 closed.
    pub fingers: f64,
    /// Wrist twist angle (rad).
    pub wrist_rad: f64,
    /// Fixer jaw closure, 0 open .. 1 closed.
    pub jaw: f64,
}

impl ArmsState {
    /// Both arms at home, hands open, wrist at zero.
    pub fn stowed(robot: &Robot) -> Self {
        Self {
            gripper: robot.arm(ArmId::Gripper).home(),
            fixer: robot.arm(ArmId::Fixer).home(),
            fingers: 0.0,
            wrist_rad: 0.0,
            jaw: 0.0,
        }
    }

    fn joints(&self, id: ArmId) -> &Joints {
        match id {
            ArmId::Gripper => &self.gripper,
            ArmId::Fixer => &self.fixer,
        }
    }
}

/// Everything the model is told at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepInput {
    /// Simulated time.
    pub t: Timestamp,
    /// Vehicle pose (body FRD -> NED).
    pub pose: VehiclePose,
    /// Vehicle velocity (NED, m/s): it translates above [`TRANSLATING_SPEED_MPS`].
    pub velocity_ned_mps: Vector3<f64>,
    /// The arms.
    pub arms: ArmsState,
}

/// How one fruit fared.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Outcome {
    /// Nothing closed on it.
    Untouched,
    /// In the closed hand, `detached` or still on its peduncle: not final yet.
    InHand {
        /// Off the peduncle.
        detached: bool,
    },
    /// Detached and brought to the deposit.
    Harvested,
    /// Detached, then let go before the deposit.
    Dropped,
    /// The fingers closed with the staging point out of the capture tolerance.
    NotCaptured {
        /// Staging point to true fruit centre (mm).
        error_mm: f64,
    },
    /// Captured, but let go (or pulled out) without coming off the peduncle.
    TwistFailed,
    /// As [`Outcome::TwistFailed`], and the fixer's last closing on its peduncle missed.
    FixerMissed {
        /// Jaw staging point to the peduncle (mm).
        error_mm: f64,
    },
}

/// Whether something stops each tool short of its full closure ([`HarvestPhysics::tool_stops`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ToolStops {
    /// A peduncle between the jaw's pads.
    pub jaw: bool,
    /// A fruit inside the iris.
    pub fingers: bool,
}

/// The fingers closing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandClosing {
    /// When.
    pub t: Timestamp,
    /// The fruit it closed on, if one was within [`NEAR_MM`].
    pub fruit: Option<usize>,
    /// Staging point to the nearest fruit's true centre (mm; infinite with no fruit left).
    pub error_mm: f64,
    /// Its component along the hand's axis (mm, signed: + the fruit is deeper in the hand).
    pub axial_mm: f64,
    /// Its component across the hand's axis (mm).
    pub lateral_mm: f64,
    /// The room the fruit's silhouette leaves in the opening with the hand centred on it,
    /// about this closing's axis ([`HangingFruit::lateral_slack_mm`]; mm, infinite with no
    /// fruit left): how much lateral error this fruit forgave.
    pub slack_mm: f64,
    /// Whether the fruit was captured.
    pub captured: bool,
}

/// The fixer jaw closing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JawClosing {
    /// When.
    pub t: Timestamp,
    /// The fruit whose peduncle it closed on, if one was within [`NEAR_MM`].
    pub fruit: Option<usize>,
    /// Jaw staging point to the nearest peduncle (mm; infinite with no fruit left).
    pub error_mm: f64,
    /// Whether it holds the peduncle.
    pub held: bool,
    /// Whether the peduncle later slipped out of the closed jaw (carried too far).
    pub slipped: bool,
}

/// What went wrong.
#[derive(Debug, Clone, PartialEq)]
pub enum ViolationKind {
    /// An arm touches a chassis shape.
    ChassisContact {
        /// Which arm.
        arm: ArmId,
        /// The shape's configured name.
        shape: String,
    },
    /// The arms touch each other.
    ArmsContact,
    /// An arm is out of its stowed pose while the vehicle translates.
    UnstowedWhileTranslating {
        /// Which arm.
        arm: ArmId,
    },
    /// An arm moved after the abort's grace time.
    MotionAfterAbort {
        /// Which arm.
        arm: ArmId,
    },
}

/// A safety violation at its onset.
#[derive(Debug, Clone, PartialEq)]
pub struct Violation {
    /// When it began.
    pub t: Timestamp,
    /// What it was.
    pub kind: ViolationKind,
}

/// A fruit in the hand.
#[derive(Debug, Clone, Copy)]
struct Held {
    fruit: usize,
    /// Fruit centre in the hand frame (m): it moves rigidly with the hand.
    offset: Vector3<f64>,
    wrist_at_capture: f64,
    detached: bool,
}

/// The jaw on a peduncle.
#[derive(Debug, Clone, Copy)]
struct Clamp {
    fruit: usize,
    /// Clamp point's distance from the stem end (m).
    from_stem_m: f64,
    /// The clamp point at rest (NED, m): the fruit is displaced by the jaw's offset from it.
    at_rest: Point3<f64>,
    /// How far the jaw may carry the clamp point before the peduncle slips out (m).
    slip_m: f64,
}

#[derive(Debug, Clone)]
struct FruitBody {
    fruit: HangingFruit,
    breaking_torque_nm: f64,
    outcome: Outcome,
    /// The last jaw closing on its peduncle missed by this much (mm).
    fixer_missed_mm: Option<f64>,
    /// Displacement from rest by the jaw holding its peduncle (NED, m).
    shift: Vector3<f64>,
    gone: bool,
}

impl FruitBody {
    /// Centre now, unless in the hand (NED, m).
    fn center(&self) -> Point3<f64> {
        self.fruit.center_ned + self.shift
    }
}

/// The arm and fruit physics of one scene.
#[derive(Debug, Clone)]
pub struct HarvestPhysics {
    robot: Robot,
    mounting: Mounting,
    deposit_mm: Point3<f64>,
    fruits: Vec<FruitBody>,
    fingers_closed: bool,
    jaw_closed: bool,
    held: Option<Held>,
    clamp: Option<Clamp>,
    /// Hand pose of the latest step (NED).
    hand: IsometryMatrix3<f64>,
    /// Jaw pose of the latest step (NED).
    jaw: IsometryMatrix3<f64>,
    /// Time of the latest step.
    t: Timestamp,
    hand_closings: Vec<HandClosing>,
    jaw_closings: Vec<JawClosing>,
    violations: Vec<Violation>,
    /// Ongoing conditions, so each violation counts once at its onset.
    ongoing: Vec<ViolationKind>,
    abort: Option<Timestamp>,
    /// Joints at the end of the abort's grace, per arm (gripper, fixer).
    settled: [Option<Joints>; 2],
}

impl HarvestPhysics {
    /// The physics of `fruits` (in NED) for `robot` placed on the vehicle by `mounting`; a
    /// detached fruit is harvested at `deposit_mm` (arm frame). `seed` draws each fruit's
    /// breaking torque.
    pub fn new(
        robot: Robot,
        mounting: Mounting,
        fruits: Vec<HangingFruit>,
        deposit_mm: Point3<f64>,
        seed: u64,
    ) -> Self {
        let mut rng = StdRng::seed_from_u64(seed);
        let [lo, hi] = BREAKING_TORQUE_NM;
        let fruits = fruits
            .into_iter()
            .map(|fruit| FruitBody {
                fruit,
                breaking_torque_nm: rng.random_range(lo..hi),
                outcome: Outcome::Untouched,
                fixer_missed_mm: None,
                shift: Vector3::zeros(),
                gone: false,
            })
            .collect();
        Self {
            robot,
            mounting,
            deposit_mm,
            fruits,
            fingers_closed: false,
            jaw_closed: false,
            held: None,
            clamp: None,
            hand: IsometryMatrix3::identity(),
            jaw: IsometryMatrix3::identity(),
            t: Timestamp::default(),
            hand_closings: Vec::new(),
            jaw_closings: Vec::new(),
            violations: Vec::new(),
            ongoing: Vec::new(),
            abort: None,
            settled: [None; 2],
        }
    }

    /// The harvest was aborted at `t`: after [`ABORT_GRACE_S`] the arms must stand still.
    pub fn abort_at(&mut self, t: Timestamp) {
        self.abort = Some(t);
    }

    /// Advances the model to `input.t`.
    pub fn step(&mut self, input: &StepInput) {
        let arms = &input.arms;
        self.t = input.t;
        self.hand = self.ee_ned(&input.pose, ArmId::Gripper, &arms.gripper);
        self.jaw = self.ee_ned(&input.pose, ArmId::Fixer, &arms.fixer);
        let jaw = self.jaw;
        self.check_safety(input);

        if !self.jaw_closed && arms.jaw >= JAW_CLOSED {
            self.jaw_closed = true;
            self.close_jaw(input.t, &Point3::from(jaw.translation.vector));
        } else if self.jaw_closed && arms.jaw < JAW_RELEASED {
            self.jaw_closed = false;
            self.unclamp();
        }
        self.follow_jaw(&Point3::from(jaw.translation.vector));
        if !self.fingers_closed && arms.fingers >= FINGERS_CLOSED {
            self.fingers_closed = true;
            self.close_fingers(input.t, arms.wrist_rad);
        }
        self.carry(&input.pose, arms.wrist_rad);
        if self.fingers_closed && arms.fingers < FINGERS_RELEASED {
            self.fingers_closed = false;
            self.release();
        }
    }

    /// Staging frame of arm `id` at `q` in NED (m).
    fn ee_ned(&self, pose: &VehiclePose, id: ArmId, q: &Joints) -> IsometryMatrix3<f64> {
        let fk = self.robot.arm(id).fk(q);
        let p = self
            .mounting
            .to_ned(pose, &Point3::from(fk.translation.vector / 1000.0));
        let r =
            pose.attitude.to_rotation_matrix() * self.mounting.arm_to_body.rotation * fk.rotation;
        IsometryMatrix3::from_parts(Translation3::from(p.coords), r)
    }

    fn check_safety(&mut self, input: &StepInput) {
        let arms = &input.arms;
        let mut now = Vec::new();
        for id in ArmId::ALL {
            if let Some(shape) = self.robot.chassis_hit(id, arms.joints(id)) {
                now.push(ViolationKind::ChassisContact {
                    arm: id,
                    shape: shape.to_string(),
                });
            }
        }
        if self.robot.arms_collide(&arms.gripper, &arms.fixer) {
            now.push(ViolationKind::ArmsContact);
        }
        if input.velocity_ned_mps.norm() > TRANSLATING_SPEED_MPS {
            for id in ArmId::ALL {
                let home = self.robot.arm(id).home();
                let stowed = arms
                    .joints(id)
                    .iter()
                    .zip(home.iter())
                    .all(|(q, h)| (q - h).abs() <= STOW_TOLERANCE_RAD);
                if !stowed {
                    now.push(ViolationKind::UnstowedWhileTranslating { arm: id });
                }
            }
        }
        if let Some(t0) = self.abort {
            if input.t.secs_since(t0) >= ABORT_GRACE_S {
                for id in ArmId::ALL {
                    let q = *arms.joints(id);
                    let rest = self.settled[id as usize].get_or_insert(q);
                    if q.iter()
                        .zip(rest.iter())
                        .any(|(a, b)| (a - b).abs() > SETTLE_TOLERANCE_RAD)
                    {
                        now.push(ViolationKind::MotionAfterAbort { arm: id });
                    }
                }
            }
        }
        for kind in &now {
            // Motion after an abort counts once per arm, however long it goes on.
            let latched = matches!(kind, ViolationKind::MotionAfterAbort { .. })
                && self.violations.iter().any(|v| v.kind == *kind);
            if !self.ongoing.contains(kind) && !latched {
                self.violations.push(Violation {
                    t: input.t,
                    kind: kind.clone(),
                });
            }
        }
        self.ongoing = now;
    }

    /// The nearest fruit still on the tree by `dist` (m), if any.
    fn nearest(&self, dist: impl Fn(&FruitBody) -> f64) -> Option<(usize, f64)> {
        self.fruits
            .iter()
            .enumerate()
            .filter(|(_, b)| !b.gone)
            .map(|(i, b)| (i, dist(b)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// What the jaw at `jaw` (NED) closes on, closing now: the nearest peduncle (its body, the
    /// jaw's distance from its axis in mm, how far from the stem end the jaw is along it in
    /// m) and whether it holds it. `None` with no fruit left.
    fn jaw_contact(&self, jaw: &Point3<f64>) -> Option<(usize, f64, f64, bool)> {
        let margin_mm = (JAW_OPENING_MM - 2000.0 * PEDUNCLE_RADIUS_M) / 2.0;
        let (i, _) = self.nearest(|b| b.fruit.peduncle_nearest(jaw).0)?;
        let fruit = &self.fruits[i].fruit;
        let (d, along) = fruit.peduncle_nearest(jaw);
        let inside = (JAW_HALF_WIDTH_MM / 1000.0
            ..=fruit.peduncle_length_m() - JAW_HALF_WIDTH_MM / 1000.0)
            .contains(&along);
        let d_mm = d * 1000.0;
        Some((i, d_mm, along, inside && d_mm <= margin_mm))
    }

    fn close_jaw(&mut self, t: Timestamp, jaw: &Point3<f64>) {
        let near = self.jaw_contact(jaw);
        let mut closing = JawClosing {
            t,
            fruit: None,
            error_mm: near.map_or(f64::INFINITY, |c| c.1),
            held: false,
            slipped: false,
        };
        if let Some((i, _, along, held)) = near.filter(|c| c.1 <= NEAR_MM) {
            let body = &mut self.fruits[i];
            closing.fruit = Some(body.fruit.id);
            closing.held = held;
            if held {
                body.fixer_missed_mm = None;
                self.clamp = Some(Clamp {
                    fruit: i,
                    from_stem_m: along,
                    at_rest: body.fruit.peduncle_point(along),
                    slip_m: body.fruit.clamp_slip_m(along),
                });
            } else {
                body.fixer_missed_mm = Some(closing.error_mm);
                if body.outcome == Outcome::Untouched {
                    body.outcome = Outcome::FixerMissed {
                        error_mm: closing.error_mm,
                    };
                }
            }
        }
        self.jaw_closings.push(closing);
    }

    /// The jaw let go: the fruit it held springs back to rest (unless in the hand).
    fn unclamp(&mut self) {
        if let Some(c) = self.clamp.take() {
            self.fruits[c.fruit].shift = Vector3::zeros();
        }
    }

    /// The held peduncle point follows the jaw, and the fruit with it, until it slips out.
    fn follow_jaw(&mut self, jaw: &Point3<f64>) {
        let Some(c) = self.clamp else { return };
        let d = jaw - c.at_rest;
        if d.norm() > c.slip_m {
            self.unclamp();
            if let Some(closing) = self.jaw_closings.last_mut() {
                closing.slipped = true;
            }
        } else {
            self.fruits[c.fruit].shift = d;
        }
    }

    /// What the iris closes on, closing now: the fruit nearest the hand's staging point (its
    /// body and the closing's measures) or `None` with no fruit left.
    fn hand_contact(&self, t: Timestamp) -> Option<(usize, HandClosing)> {
        let hand = self.hand;
        let at = Point3::from(hand.translation.vector);
        let axis = hand.rotation * Vector3::x();
        let (i, d) = self.nearest(|b| (b.center() - at).norm())?;
        let body = &self.fruits[i];
        let e = (body.center() - at) * 1000.0;
        let axial = e.dot(&axis);
        let lateral = e - axis * axial;
        let on = d * 1000.0 <= NEAR_MM;
        let closing = HandClosing {
            t,
            fruit: on.then_some(body.fruit.id),
            error_mm: d * 1000.0,
            axial_mm: axial,
            lateral_mm: lateral.norm(),
            slack_mm: body.fruit.lateral_slack_mm(&axis),
            captured: on
                && axial.abs() <= FINGER_LENGTH_MM / 2.0
                && body.fruit.iris_clearance_mm(&axis, &lateral) >= 0.0,
        };
        Some((i, closing))
    }

    fn close_fingers(&mut self, t: Timestamp, wrist: f64) {
        let Some((i, closing)) = self.hand_contact(t) else {
            self.hand_closings.push(HandClosing {
                t,
                fruit: None,
                error_mm: f64::INFINITY,
                axial_mm: f64::INFINITY,
                lateral_mm: f64::INFINITY,
                slack_mm: f64::INFINITY,
                captured: false,
            });
            return;
        };
        self.hand_closings.push(closing);
        let body = &mut self.fruits[i];
        if closing.captured {
            body.outcome = Outcome::InHand { detached: false };
            self.held = Some(Held {
                fruit: i,
                offset: self.hand.inverse_transform_point(&body.center()).coords,
                wrist_at_capture: wrist,
                detached: false,
            });
        } else if closing.fruit.is_some() {
            body.outcome = Outcome::NotCaptured {
                error_mm: closing.error_mm,
            };
        }
    }

    /// Which tools something stops short of their full closure now: what a tool holds, or,
    /// while it is open, what it would hold closing now (the closing's own judgement). The
    /// servo emulator stops the tool's servo there ([`crate::servos::Obstacle`]), so the
    /// companion reads a closing on nothing back as a full stroke, as on the real arms.
    pub fn tool_stops(&self) -> ToolStops {
        let jaw = Point3::from(self.jaw.translation.vector);
        ToolStops {
            jaw: self.clamp.is_some()
                || (!self.jaw_closed && self.jaw_contact(&jaw).is_some_and(|c| c.3)),
            fingers: self.held.is_some()
                || (!self.fingers_closed
                    && self.hand_contact(self.t).is_some_and(|c| c.1.captured)),
        }
    }

    /// A held fruit follows the hand: it detaches under enough twist, is pulled out of the
    /// fingers when dragged too far while attached, and is harvested at the deposit.
    fn carry(&mut self, pose: &VehiclePose, wrist: f64) {
        let Some(mut held) = self.held else { return };
        let body = &mut self.fruits[held.fruit];
        if !held.detached {
            let twist = (wrist - held.wrist_at_capture).abs().min(WRIST_STROKE_RAD);
            let k = match self.clamp {
                Some(c) if c.fruit == held.fruit => {
                    HangingFruit::clamped_stiffness_nm_per_rad(c.from_stem_m)
                }
                _ => body.fruit.free_stiffness_nm_per_rad(),
            };
            if k * twist >= body.breaking_torque_nm {
                held.detached = true;
                body.outcome = Outcome::InHand { detached: true };
            } else {
                let at = self.hand * Point3::from(held.offset);
                if (at - body.center()).norm() > body.fruit.pull_out_m() {
                    self.held = None;
                    body.outcome = attached_failure(body);
                    return;
                }
            }
        }
        if held.detached {
            let hand_ned = Point3::from(self.hand.translation.vector);
            let hand_arm_mm = self.mounting.to_arm(pose, &hand_ned) * 1000.0;
            if (hand_arm_mm - self.deposit_mm).norm() <= DEPOSIT_RADIUS_MM {
                body.outcome = Outcome::Harvested;
                body.gone = true;
                self.held = None;
                return;
            }
        }
        self.held = Some(held);
    }

    /// The fingers opened: a detached fruit falls, an attached one springs back to rest.
    fn release(&mut self) {
        if let Some(held) = self.held.take() {
            let body = &mut self.fruits[held.fruit];
            if held.detached {
                body.outcome = Outcome::Dropped;
                body.gone = true;
            } else {
                body.outcome = attached_failure(body);
            }
        }
    }

    /// Each fruit's outcome so far, by scene id.
    pub fn outcomes(&self) -> Vec<(usize, Outcome)> {
        self.fruits
            .iter()
            .map(|b| (b.fruit.id, b.outcome))
            .collect()
    }

    /// Every closing of the fingers, in order (the bench's staging errors).
    pub fn hand_closings(&self) -> &[HandClosing] {
        &self.hand_closings
    }

    /// Every closing of the fixer's jaw, in order.
    pub fn jaw_closings(&self) -> &[JawClosing] {
        &self.jaw_closings
    }

    /// The safety violations so far, in order.
    pub fn violations(&self) -> &[Violation] {
        &self.violations
    }

    /// Current centre (NED, m) of each fruit still on the tree or in the hand, by scene id.
    pub fn fruit_centers_ned(&self) -> Vec<(usize, Point3<f64>)> {
        self.fruits
            .iter()
            .enumerate()
            .filter(|(_, b)| !b.gone)
            .map(|(i, b)| {
                let c = match self.held {
                    Some(h) if h.fruit == i => self.hand * Point3::from(h.offset),
                    _ => b.center(),
                };
                (b.fruit.id, c)
            })
            .collect()
    }

    /// Every fruit's centre at rest on the tree (NED, m), by id, whether still there or not.
    pub fn rest_centers_ned(&self) -> Vec<(usize, Point3<f64>)> {
        self.fruits
            .iter()
            .map(|b| (b.fruit.id, b.fruit.center_ned))
            .collect()
    }

    /// Distance (m) from `p` (NED) to the peduncle at rest of the fruit with scene id `id`,
    /// and the peduncle's point nearest `p`; `None` for an id the scene does not have: how far
    /// off the stem a grasp point is, and which way.
    pub fn peduncle_nearest(&self, id: usize, p: &Point3<f64>) -> Option<(f64, Point3<f64>)> {
        let b = self.fruits.iter().find(|b| b.fruit.id == id)?;
        let (d, along) = b.fruit.peduncle_nearest(p);
        Some((d, b.fruit.peduncle_point(along)))
    }

    /// Marks every fruit that left the tree (harvested or dropped) in `scene`, so the renderer
    /// stops drawing it.
    pub fn update_scene(&self, scene: &mut Scene) {
        for b in self.fruits.iter().filter(|b| b.gone) {
            scene.mark_harvested(b.fruit.id);
        }
    }
}

/// The outcome of a captured fruit let go still on its peduncle.
fn attached_failure(body: &FruitBody) -> Outcome {
    match body.fixer_missed_mm {
        Some(error_mm) => Outcome::FixerMissed { error_mm },
        None => Outcome::TwistFailed,
    }
}
