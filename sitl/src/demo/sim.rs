//! The simulated side of a deployment, started as one: the mock autopilot, a tree per mission
//! station with the arm and fruit physics ([`World`]), the camera server rendering from the
//! flying vehicle's true pose, and the LX-16A servos on a pseudo-terminal, the arms resting
//! stowed. `avoharvest-sitl serve` runs it for a companion and a ground station attached by
//! hand; the demo runs it beside the companion it starts itself.

use anyhow::{Context, Result};
use avoharvest::io::address::LinkAddress;
use avoharvest::link::flavour::Flavour;
use avoharvest::mission::file::Station;
use avoharvest::model::camera::Camera;
use avoharvest::model::frames::Mounting;
use avoharvest::model::robot::ArmId;
use avoharvest::servo::arms::{ArmActuator, ServoArms};
use avoharvest::servo::bus::ServoBus;
use avoharvest::servo::map::ServoMap;
use avoharvest::time::SharedClock;
use avoharvest::Validated;
use nalgebra::Point3;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use super::world::World;
use crate::autopilot::{self, AutopilotConfig, AutopilotHandle};
use crate::bench::world::Readout;
use crate::camera::{CameraFaults, Streaming};
use crate::servos::{serve, ServoHandle, ServoPty};

/// The camera's frame rate cap (Hz): a companion reads frames only when it looks.
pub const CAMERA_RATE_HZ: f64 = 5.0;

/// Where the simulated world meets the companion and the ground station.
#[derive(Debug, Clone)]
pub struct Addresses {
    /// The autopilot's companion port (it listens), e.g. `tcpin:127.0.0.1:5760`.
    pub companion: LinkAddress,
    /// Where ground-station traffic goes, e.g. `udpout:127.0.0.1:14550`: each gets all of it.
    pub gcs: Vec<LinkAddress>,
    /// Where the camera listens.
    pub camera: SocketAddr,
    /// A symbolic link to the servos' pseudo-terminal, e.g. `/tmp/avoharvest-servos`.
    pub servo_link: Option<PathBuf>,
}

/// The running simulated world.
pub struct Sim {
    /// The mock autopilot.
    pub mock: AutopilotHandle,
    /// The trees, the physics, the vehicle's truth.
    pub world: Arc<World>,
    /// The servos' pseudo-terminal (dropping it stops them).
    pub pty: ServoPty,
    /// Where the camera listens.
    pub camera: SocketAddr,
    /// The camera's faults, to switch on while it runs.
    pub camera_faults: CameraFaults,
    /// The emulated servos, for their faults.
    pub servos: ServoHandle,
    stop: Arc<AtomicBool>,
    stepper: Option<std::thread::JoinHandle<()>>,
}

impl Sim {
    /// Starts the world for `stations` (trees from `seed`, `fruits` each) at `addr`, on
    /// `clock`, for the companion configured by `v` (its robot, servo map, camera, mounting and
    /// harvest settings).
    pub async fn start(
        v: &Validated,
        camera: &Camera,
        clock: SharedClock,
        addr: Addresses,
        stations: &[Station],
        seed: u64,
        fruits: usize,
    ) -> Result<Self> {
        let mut ap = AutopilotConfig::new(Flavour::ArduPilot, addr.companion.clone());
        ap.seed = seed;
        ap.gcs = addr.gcs.clone();
        let mock = autopilot::spawn(ap).await?;

        let map = ServoMap::new(v.config.servos.map.clone(), "servos").map_err(|p| {
            let list: Vec<String> = p.iter().map(|(k, m)| format!("{k}: {m}")).collect();
            anyhow::anyhow!("servo map: {}", list.join("; "))
        })?;
        let servos = ServoHandle::new(&map.all_ids(), clock.clone());
        let pty = serve(servos.clone(), addr.servo_link.as_deref())
            .context("starting the servo emulator")?;
        rest_stowed(v, &map, &pty.path().display().to_string())?;

        let seq = v.config.harvest.sequence();
        let readout = Readout::new(
            servos.clone(),
            map,
            seq.fingers_closed_deg,
            seq.jaw_closed_deg,
        );
        let deposit_rad: Vec<f64> = v
            .config
            .harvest
            .planner()
            .deposit_deg
            .iter()
            .map(|d| d.to_radians())
            .collect();
        let deposit = v.robot.arm(ArmId::Gripper).fk(&deposit_rad);
        let world = Arc::new(World::new(
            mock.clone(),
            v.robot.clone(),
            camera.clone(),
            Mounting::new(&v.config.mounting),
            stations,
            seed,
            fruits,
            Point3::from(deposit.translation.vector),
            readout,
        ));
        let stop = Arc::new(AtomicBool::new(false));
        let stepper = world.spawn_stepper(clock.clone(), stop.clone())?;
        let listener = std::net::TcpListener::bind(addr.camera)
            .with_context(|| format!("the camera listening on {}", addr.camera))?;
        let camera_addr = listener.local_addr()?;
        let (view, k) = (world.camera_view(), camera.intrinsics);
        let camera_faults = CameraFaults::default();
        let how = Streaming {
            rate_hz: CAMERA_RATE_HZ,
            max_frames: None,
            faults: camera_faults.clone(),
        };
        std::thread::Builder::new()
            .name("sitl-camera".into())
            .spawn(move || crate::camera::serve_view(listener, clock, view, k, how))?;
        Ok(Self {
            mock,
            world,
            pty,
            camera: camera_addr,
            camera_faults,
            servos,
            stop,
            stepper: Some(stepper),
        })
    }

    /// Stops the physics (after its last step), the camera and the autopilot; the world
    /// stays readable.
    pub fn stop(&mut self) -> Result<()> {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(s) = self.stepper.take() {
            let _ = s.join();
        }
        // The camera's accept loop ends at the next client: be it.
        self.camera_faults.stop();
        let _ = std::net::TcpStream::connect_timeout(&self.camera, Duration::from_millis(200));
        self.mock.shutdown();
        match self.world.error() {
            Some(e) => anyhow::bail!("the world: {e}"),
            None => Ok(()),
        }
    }
}

/// The vehicle is powered up with its arms resting stowed, as the last flight left them: the
/// emulated servos (which power up at their centres) are moved there before the world runs.
fn rest_stowed(v: &Validated, map: &ServoMap, port: &str) -> Result<()> {
    let bus =
        ServoBus::open(port, v.config.servos.baud).context("opening the emulated servo bus")?;
    let mut arms = ServoArms::new(bus, map.clone());
    for id in ArmId::ALL {
        arms.move_arm(id, &v.robot.arm(id).home(), 0)
            .with_context(|| format!("resting the {} stowed", id.name()))?;
    }
    // At servo speed from the centres (under a second), with margin.
    std::thread::sleep(Duration::from_millis(1500));
    Ok(())
}
