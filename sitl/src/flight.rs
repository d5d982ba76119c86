//! The SITL mock flight: the mock autopilot and the companion (started through its library
//! entry point, linked by a real TCP socket) fly a harvest sortie's motions: link up, GUIDED,
//! arm, take off, hand control to the companion, approach the tree in bounded reposition
//! steps, hover under the drift guard where the arms would work, give control back and land.
//! Perception and the arm servos come with their own issues, so the arm phase is a hover of
//! the configured duration and says so.

use anyhow::{bail, Context, Result};
use avoharvest::config::Config;
use avoharvest::harvest::guard::HoverGuard;
use avoharvest::link::driver::LinkHandle;
use avoharvest::link::flavour::Flavour;
use avoharvest::mission::reposition::{reposition, Reposition};
use avoharvest::params::Params;
use avoharvest::time::SharedClock;
use avoharvest::tlog::TlogWriter;
use nalgebra::Vector3;
use std::path::{Path, PathBuf};
use std::time::Duration;
use tokio::time::{sleep, Instant};

use crate::autopilot::{self, AutopilotConfig, AutopilotHandle};

/// What the flight should do.
#[derive(Debug, Clone)]
pub struct FlightPlan {
    /// Take-off altitude (m).
    pub altitude_m: f64,
    /// Where the tree is, from the take-off point (m, NED).
    pub tree_offset_m: Vector3<f64>,
    /// Hover time where the arms would work (s).
    pub hover_s: f64,
    /// Telemetry log of the companion's link.
    pub tlog: Option<PathBuf>,
    /// Where the mock autopilot sends ground-station traffic (QGroundControl listens on 14550).
    pub gcs: Option<String>,
    /// Wind and loss seed.
    pub seed: u64,
}

/// What happened.
#[derive(Debug, Clone)]
pub struct FlightReport {
    /// Each approach step.
    pub steps: Vec<Reposition>,
    /// Largest distance from the hover point while hovering (m).
    pub max_hover_drift_m: f64,
    /// Hover drift alarms raised.
    pub drift_alarms: u32,
    /// Setpoints the autopilot received.
    pub setpoints: u64,
    /// Whole flight (s).
    pub duration_s: f64,
}

pub async fn until(what: &str, secs: f64, mut f: impl FnMut() -> bool) -> Result<()> {
    let end = Instant::now() + Duration::from_secs_f64(secs);
    while !f() {
        if Instant::now() > end {
            bail!("timed out after {secs} s waiting for {what}");
        }
        sleep(Duration::from_millis(50)).await;
    }
    Ok(())
}

/// A mock autopilot, and the companion linked to it, hovering at take-off altitude in the
/// companion's control.
pub struct Airborne {
    /// The mock autopilot.
    pub mock: AutopilotHandle,
    /// The companion's link.
    pub link: LinkHandle,
    /// Where the companion took control (local NED, m).
    pub here: Vector3<f64>,
}

/// Starts a mock ArduCopter (wind `seed`, ground-station traffic to `gcs`), links the companion
/// configured by `config` to it over TCP (its link section's address is replaced by the mock's;
/// `tlog` logs it), sets GUIDED, arms, takes off to `altitude_m` and takes control there.
/// `say` receives one line per step.
pub async fn launch(
    config: &Config,
    clock: SharedClock,
    altitude_m: f64,
    seed: u64,
    gcs: Option<&str>,
    tlog: Option<&Path>,
    say: &impl Fn(&str),
) -> Result<Airborne> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let mut ap = AutopilotConfig::new(
        Flavour::ArduPilot,
        format!("tcpin:127.0.0.1:{port}").parse()?,
    );
    ap.seed = seed;
    ap.gcs = gcs.map(str::parse).transpose()?.into_iter().collect();
    let mock = autopilot::spawn(ap).await?;
    say(&format!(
        "mock ArduCopter listening on tcp 127.0.0.1:{port}"
    ));

    let mut link_cfg = config.link.clone();
    link_cfg.fc = format!("tcpout:127.0.0.1:{port}");
    let tlog = tlog.map(TlogWriter::create).transpose()?;
    let link = avoharvest::link::start(clock, &link_cfg, Params::defaults(), tlog, None).await?;
    until("the autopilot's heartbeat", 10.0, || link.status().link_up).await?;
    say("companion linked: HEARTBEAT from ArduPilot system 1, streams requested");
    until("telemetry streams", 10.0, || {
        link.status()
            .rates_hz
            .iter()
            .any(|(n, hz)| *n == "ATTITUDE" && *hz >= 40.0)
    })
    .await?;
    let rates: Vec<String> = link
        .status()
        .rates_hz
        .iter()
        .map(|(n, hz)| format!("{n} {hz:.0} Hz"))
        .collect();
    say(&format!("telemetry: {}", rates.join(", ")));

    let f = Flavour::ArduPilot;
    link.set_mode(f.offboard_mode()).await.context("GUIDED")?;
    link.arm().await.context("arming")?;
    link.takeoff(altitude_m as f32).await.context("takeoff")?;
    say(&format!("GUIDED, armed, taking off to {altitude_m} m"));
    until("take-off altitude", 30.0, || {
        link.latest_position()
            .is_some_and(|p| p.ned_m.z < -(altitude_m - 0.1))
    })
    .await?;
    let here = link.latest_position().context("no position")?.ned_m;
    link.take_control(here, 0.0)
        .await
        .context("taking control")?;
    say(&format!(
        "companion in control at ({:.2}, {:.2}, {:.2}) m NED; arms stowed",
        here.x, here.y, here.z
    ));
    Ok(Airborne { mock, link, here })
}

/// Gives control back, lands, waits for the disarm and shuts the link down.
pub async fn land(air: &Airborne, say: &impl Fn(&str)) -> Result<()> {
    air.link.release_control()?;
    air.link.land().await.context("landing")?;
    say("control released, LAND");
    until("touchdown and disarm", 60.0, || !air.mock.state().armed).await?;
    say("landed and disarmed");
    air.link.shutdown().await;
    Ok(())
}

/// Flies the plan with the companion configured by `config` (its link section's address is
/// replaced by the mock's). `say` receives one line per step.
pub async fn fly(config: &Config, plan: &FlightPlan, say: impl Fn(&str)) -> Result<FlightReport> {
    let start = Instant::now();
    let air = launch(
        config,
        avoharvest::time::system_clock(),
        plan.altitude_m,
        plan.seed,
        plan.gcs.as_deref(),
        plan.tlog.as_deref(),
        &say,
    )
    .await?;
    let (link, here) = (&air.link, air.here);

    // Approach in bounded steps (AVO_STEP_MAX each); the arms stay stowed while translating.
    let goal = here + plan.tree_offset_m;
    let mut steps = Vec::new();
    loop {
        let pos = link.latest_position().context("no position")?.ned_m;
        let left = goal - pos;
        if left.norm() < 0.05 || steps.len() >= 20 {
            break;
        }
        let r = reposition(link, left, 0.0, 20.0)
            .await
            .context("reposition")?;
        say(&format!(
            "reposition step {}: {:.2} m flown, settled in {:.1} s, residual {:.3} m",
            steps.len() + 1,
            r.applied_m.norm(),
            r.settle_s,
            r.residual_m.norm()
        ));
        steps.push(r);
    }

    // Hover where the arms would work, under the drift guard.
    let anchor = link.latest_position().context("no position")?.ned_m;
    let mut guard = HoverGuard::new(anchor, link.param("AVO_HOVER_TOL"));
    // At its own hover point it engages at once.
    let _ = guard.engage(&anchor);
    let stops_before = link.safety().stops;
    say(&format!(
        "hovering {:.0} s at the tree under the drift guard (arm work needs perception and servos: not in this build)",
        plan.hover_s
    ));
    let mut worst: f64 = 0.0;
    let mut alarms = 0;
    let hover_end = Instant::now() + Duration::from_secs_f64(plan.hover_s);
    let mut sample = tokio::time::interval(Duration::from_millis(50));
    while Instant::now() < hover_end {
        sample.tick().await;
        let safety = link.safety();
        if safety.stopped_since(stops_before) {
            let why = safety.last_stop.map(|s| s.reason.to_string());
            bail!("flight interrupted: {}", why.unwrap_or_default());
        }
        if let Some(p) = link.latest_position() {
            worst = worst.max(guard.drift_m(&p.ned_m));
            if let Some(drift_m) = guard.check(&p.ned_m) {
                alarms += 1;
                say(&format!(
                    "hover drift alarm: {drift_m:.3} m (arms would pause and stow)"
                ));
            }
        }
    }
    say(&format!("hover done: max drift {:.3} m", worst));

    let setpoints = air.mock.state().setpoints;
    land(&air, &say).await?;
    Ok(FlightReport {
        steps,
        max_hover_drift_m: worst,
        drift_alarms: alarms,
        setpoints,
        duration_s: start.elapsed().as_secs_f64(),
    })
}
