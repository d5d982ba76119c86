//! The flight-controller link: how the companion reaches the autopilot and what it tracks
//! about the conversation. Pure parts so far: connection addresses and the command
//! retry/acknowledgement state machine; the tokio transport builds on them.

pub mod address;
pub mod command;
