//! `avoharvest-sitl`: the simulated world the companion is flown against (mock autopilot,
//! orchard, RGB-D camera, LX-16A servos). This crate is the shell the simulator grows in; it
//! already links the companion's robot model, which the simulator reuses.

use clap::Parser;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "avoharvest-sitl",
    version,
    about = "AvoHarvest software-in-the-loop simulator"
)]
struct Cli {}

fn main() -> ExitCode {
    let _ = Cli::parse();
    match avoharvest::config::Config::builtin() {
        Ok(_) => {
            eprintln!("avoharvest-sitl: no simulator commands exist yet (mock autopilot, orchard, camera and servos are planned)");
            ExitCode::from(2)
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
