//! The flight-controller link: connection addresses, byte transports, MAVLink framing, the
//! command retry state machine, autopilot flavours, and the companion service built on them.

pub mod address;
pub mod codec;
pub mod command;
pub mod companion;
pub mod flavour;
pub mod transport;
