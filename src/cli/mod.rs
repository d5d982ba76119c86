//! Subcommands of the `avoharvest` binary that have grown past a few lines, one file each.

pub mod log;
pub mod monitor;
pub mod perceive;
pub mod servo;
