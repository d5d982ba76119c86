//! The harvest: the bimanual sequence and the guards that interrupt it.
//!
//! In: a plan for one fruit ([`crate::plan::BimanualPlan`]), the time, read-backs of the arms
//! ([`crate::servo::arms::ArmActuator`] as the runner drives it), vehicle positions and, from
//! the link, the safety state. Out: one servo command per trajectory segment, tool moves,
//! read-back requests, stops, and how the harvest ended.
//! - [`sequence`]: fixer holds, gripper grasps and twists, both home; every step verified;
//!   abort or failure at any step stops, opens the hands and stows along the checked paths;
//! - [`moves`]: an arm move, or both arms' on one clock, and how the moves made are undone;
//! - [`runner`]: carries the sequence's actions out on the arms, on a thread of its own;
//! - [`config`]: the `harvest` section of the configuration, the planner's and the
//!   sequence's settings;
//! - [`guard`]: the hover-drift guard. The link already stops setpoints on link loss,
//!   takeover, low battery and abort ([`crate::link::safety`]); the guard here watches what
//!   only arm work cares about: drifting away from the hover point.

pub mod aloft;
pub mod config;
pub mod guard;
pub mod moves;
pub mod runner;
pub mod sequence;
