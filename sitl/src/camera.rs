//! The SITL RGB-D camera: renders the orchard from the camera pose and streams the frames
//! to every client in the companion's frame protocol (`avoharvest::perception::source`).

use avoharvest::estimate::state::VehiclePose;
use avoharvest::model::camera::Camera;
use avoharvest::model::camera::Intrinsics;
use avoharvest::model::frames::Mounting;
use avoharvest::perception::source::{write_frame, RgbdFrame};
use avoharvest::time::{SharedClock, Timestamp};
use nalgebra::{Isometry3, IsometryMatrix3, Translation3, UnitQuaternion};
use std::net::{TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::orchard::{render, Frame, Scene};

/// The rendered frame in the protocol's type, stamped with its capture time.
pub fn capture(
    scene: &Scene,
    k: &Intrinsics,
    pose: &Isometry3<f64>,
    seq: u32,
    stamp: Timestamp,
) -> RgbdFrame {
    stamped(render(scene, k, pose), k, seq, stamp)
}

/// A rendered frame in the protocol's type, stamped with its capture time.
pub fn stamped(f: Frame, k: &Intrinsics, seq: u32, stamp: Timestamp) -> RgbdFrame {
    RgbdFrame {
        intrinsics: *k,
        depth_scale_m: 0.001,
        color: f.color,
        depth: f.depth_mm,
        capture: stamp,
        seq,
    }
}

/// The camera's optical frame in the scene, with the vehicle at `pose` and the tree at
/// `tree` (scene -> NED).
pub fn camera_in_scene(
    camera: &Camera,
    mounting: &Mounting,
    pose: &VehiclePose,
    tree: &Isometry3<f64>,
) -> Isometry3<f64> {
    let body = IsometryMatrix3::from_parts(
        Translation3::from(pose.ned_m),
        pose.attitude.to_rotation_matrix(),
    );
    let cam = body * mounting.arm_to_body * camera.cam_to_arm;
    let cam = Isometry3::from_parts(
        cam.translation,
        UnitQuaternion::from_rotation_matrix(&cam.rotation),
    );
    tree.inverse() * cam
}

/// Send buffer per client (bytes): a fraction of a 640x480 frame (1.5 MB).
const SEND_BUFFER: usize = 256 * 1024;

/// What the camera sees at the moment of a capture: the scene and the camera's pose in it
/// (optical frame -> scene). A fixed camera returns the same every time; a flying one asks the
/// world where the vehicle is.
pub type View = Arc<dyn Fn() -> (Arc<Scene>, Isometry3<f64>) + Send + Sync>;

/// Camera faults, switched on while it streams (the SITL fault matrix); off by default.
#[derive(Debug, Clone, Default)]
pub struct CameraFaults {
    stopped: Arc<AtomicBool>,
    no_depth: Arc<AtomicBool>,
}

impl CameraFaults {
    /// The stream stops, as when the cable comes out: every client is closed after the frame
    /// it is being sent, and the server stops listening at the next client that connects.
    pub fn stop(&self) {
        self.stopped.store(true, Ordering::Relaxed);
    }

    /// Frames come without depth (every pixel 0, "no reading"), as from a depth sensor that
    /// failed while the colour sensor goes on.
    pub fn lose_depth(&self) {
        self.no_depth.store(true, Ordering::Relaxed);
    }

    fn is_stopped(&self) -> bool {
        self.stopped.load(Ordering::Relaxed)
    }
}

fn stream(
    mut client: TcpStream,
    clock: &SharedClock,
    view: &View,
    k: &Intrinsics,
    how: &Streaming,
) {
    let period = Duration::from_secs_f64(1.0 / how.rate_hz);
    let mut seq = 0u32;
    loop {
        if how.max_frames.is_some_and(|m| seq >= m) || how.faults.is_stopped() {
            return;
        }
        // Pacing is real time (a camera's frame rate); the stamp comes from the shared clock,
        // read with the pose, so the frame shows the world at its stamp.
        let t0 = Instant::now();
        let stamp = clock.now();
        let (scene, pose) = view();
        let mut frame = capture(&scene, k, &pose, seq, stamp);
        if how.faults.no_depth.load(Ordering::Relaxed) {
            frame.depth.fill(0);
        }
        if write_frame(&mut client, &frame).is_err() {
            return; // the client left
        }
        seq = seq.wrapping_add(1);
        if let Some(rest) = period.checked_sub(t0.elapsed()) {
            std::thread::sleep(rest);
        }
    }
}

/// How the camera streams to each client.
#[derive(Debug, Clone, Default)]
pub struct Streaming {
    /// Frames per second.
    pub rate_hz: f64,
    /// At most this many frames per client, when given.
    pub max_frames: Option<u32>,
    /// Faults switched on while it runs.
    pub faults: CameraFaults,
}

/// Serves every client that connects, each on its own thread, `how.rate_hz` frames per
/// second (at most `how.max_frames` each when given), stamped by `clock` at render time,
/// showing what `view` says. A client that does not read holds its thread in the write:
/// nothing is rendered for it meanwhile. Returns when accepting fails, or at the first client
/// after [`CameraFaults::stop`].
pub fn serve_view(
    listener: TcpListener,
    clock: SharedClock,
    view: View,
    k: Intrinsics,
    how: Streaming,
) -> std::io::Result<()> {
    loop {
        let (client, from) = listener.accept()?;
        if how.faults.is_stopped() {
            // The cable is out: nothing listens any more.
            tracing::warn!("camera client {from}: the stream is stopped; the camera closes");
            return Ok(());
        }
        tracing::info!("camera client {from}");
        // A small send buffer: a client that reads only when it looks (the companion) holds
        // the renderer in its write instead of having frames rendered ahead for nothing.
        let client = socket2::Socket::from(client);
        if let Err(e) = client.set_send_buffer_size(SEND_BUFFER) {
            tracing::warn!("camera client {from}: send buffer: {e}");
        }
        let client: TcpStream = client.into();
        let (view, clock, how) = (view.clone(), clock.clone(), how.clone());
        std::thread::spawn(move || stream(client, &clock, &view, &k, &how));
    }
}

/// [`serve_view`] for a camera fixed at `pose` in `scene`.
pub fn serve(
    listener: TcpListener,
    clock: SharedClock,
    scene: Scene,
    k: Intrinsics,
    pose: Isometry3<f64>,
    rate_hz: f64,
    max_frames: Option<u32>,
) -> std::io::Result<()> {
    let scene = Arc::new(scene);
    let view: View = Arc::new(move || (scene.clone(), pose));
    let how = Streaming {
        rate_hz,
        max_frames,
        faults: CameraFaults::default(),
    };
    serve_view(listener, clock, view, k, how)
}
