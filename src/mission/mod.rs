//! Missions: the harvest as the operator starts it, from mission file to the final ack.
//!
//! In: a mission file or "harvest here", the link ([`crate::link::LinkHandle`]: position,
//! control, safety state, the ground station's starts), camera frames, the arms. Out:
//! setpoints and commands through the link, the harvest sequence on the arms, progress to the
//! ground station and a report per mission.
//! - [`file`](mod@file): mission files (`mission/*.yaml`): the trees in order, budgets,
//!   limits, the end action; loaded and validated like the configuration, picked by
//!   `MAV_CMD_USER_1` param1.
//! - [`engine`]: the companion service: the link, and the engine that answers harvest starts
//!   and runs each mission on a thread of its own.
//! - [`runner`]: one mission: take off or take over, transit, look, choose, reposition,
//!   harvest, skip, the end action.
//! - `tracks`: each look's sightings matched to the fruit seen before at the station.
//! - [`frames`]: fresh camera frames, read on demand from the camera's stream.
//! - [`reposition`]: flying to a point or by a bounded step (`AVO_STEP_MAX`), then waiting
//!   until settled (`AVO_SETTLE_TOL`, `AVO_SETTLE_SPD`, `AVO_SETTLE_T`); the arms are stowed
//!   meanwhile.

pub mod engine;
pub mod file;
pub mod frames;
pub mod reposition;
pub mod runner;
mod tracks;
