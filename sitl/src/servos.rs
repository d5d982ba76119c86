//! LX-16A bus servos on a pseudo-terminal: the companion's servo bus talks to them exactly as
//! to the real ones (same bytes, through the companion's own codec).
//!
//! The model ([`ServoBank`]) is pure and handed the time: move-time motion limited to the servo's
//! top speed, torque on/off, stop, position/voltage/temperature/torque replies, injected faults per
//! servo ([`Faults`]), and [`Obstacle`]s the arm physics puts in a tool's way (a peduncle between
//! the jaw's pads stops them short of their goal, as a real servo under position control stalls
//! against what it grips and reads back where it stopped). [`ServoHandle`] shares a bank with the
//! clock it runs on (a [`SimClock`](avoharvest::time::SimClock) in tests, so motion is
//! deterministic; the system clock in `avoharvest-sitl servos`), and is how other simulator code
//! (the arm physics) reads the servos' positions. [`serve`] puts a handle on a pseudo-terminal.
//!
//! Facts used (see `avoharvest::servo::codec` for the protocol's sources): top speed
//! 0.16 s/60 deg at 7.4 V (375 deg/s), 0.24 deg a unit, ids 0..=253, broadcast id 0xFE.

use avoharvest::io::Framing;
use avoharvest::servo::codec::{self, Lx16aSplitter, Reply, Request};
use avoharvest::servo::{ServoBus, ServoError, ServoPort};
use avoharvest::time::{SharedClock, Timestamp};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Write};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

/// Top speed: 60 deg in 0.16 s at 7.4 V.
pub const SPEED_DEG_PER_S: f64 = 60.0 / 0.16;
/// The supply the emulated servos read (a 2S LiPo, the speed figure's voltage).
pub const SUPPLY_MV: u16 = 7400;
/// Temperature of a servo that is not overheating, deg C.
pub const AMBIENT_C: f64 = 30.0;
/// Hottest a servo reads, deg C (the byte could say more; a servo would be dead first).
const MAX_READ_C: f64 = 150.0;

/// Faults injected into one servo; several may be on at once.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Faults {
    /// Hears everything (and obeys commands) but never answers.
    pub no_reply: bool,
    /// Answers with a wrong checksum.
    pub bad_checksum: bool,
    /// Stalled: each move covers only this fraction (0..1) of the way to its goal.
    pub stall_travel: Option<f64>,
    /// Overheating: the temperature climbs at this rate (deg C/s) from when the fault is set.
    pub overheat_c_per_s: Option<f64>,
}

/// Something in a servo's way: the servo cannot turn past `units` in the direction `toward`
/// (+1: increasing units, -1: decreasing); it stops there, holding against it, and reads that
/// position back. Away from it, it turns freely.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    /// Where it stops the servo (units).
    pub units: f64,
    /// The direction it blocks: the sign of the units' change towards it.
    pub toward: f64,
}

impl Obstacle {
    /// `units` held back at the obstacle when past it.
    fn stop(&self, units: f64) -> f64 {
        if (units - self.units) * self.toward > 0.0 {
            self.units
        } else {
            units
        }
    }
}

/// A move under way: linear from `from` to `to` (units) over `duration_s` from `start`.
#[derive(Debug, Clone, Copy)]
struct Motion {
    from: f64,
    to: f64,
    start: Timestamp,
    duration_s: f64,
}

#[derive(Debug, Clone)]
struct Servo {
    /// Where it rests when not moving, units.
    at: f64,
    motion: Option<Motion>,
    goal: u16,
    time_ms: u16,
    torque: bool,
    faults: Faults,
    /// When the faults were last set (the overheating clock).
    faults_since: Timestamp,
    obstacle: Option<Obstacle>,
}

impl Servo {
    fn new() -> Self {
        Servo {
            at: f64::from(codec::CENTRE_UNITS),
            motion: None,
            goal: codec::CENTRE_UNITS,
            time_ms: 0,
            torque: true,
            faults: Faults::default(),
            faults_since: Timestamp::default(),
            obstacle: None,
        }
    }

    fn position(&self, now: Timestamp) -> f64 {
        let free = self.free_position(now);
        self.obstacle.map_or(free, |o| o.stop(free))
    }

    /// Where the motion alone would have it.
    fn free_position(&self, now: Timestamp) -> f64 {
        match self.motion {
            None => self.at,
            Some(m) if m.duration_s <= 0.0 => m.to,
            Some(m) => {
                let k = (now.secs_since(m.start) / m.duration_s).clamp(0.0, 1.0);
                m.from + (m.to - m.from) * k
            }
        }
    }

    /// Sets or clears the obstacle at `now`, keeping where the servo stands: taken away, the
    /// motion goes on from there to its goal (in what is left of its time, no faster than
    /// the top speed) instead of jumping to where it would have been.
    fn obstruct(&mut self, obstacle: Option<Obstacle>, now: Timestamp) {
        if self.obstacle == obstacle {
            return;
        }
        self.at = self.position(now);
        if let Some(m) = self.motion.as_mut() {
            let elapsed = now.secs_since(m.start).clamp(0.0, m.duration_s);
            let fastest_s = (m.to - self.at).abs() * codec::DEG_PER_UNIT / SPEED_DEG_PER_S;
            *m = Motion {
                from: self.at,
                to: m.to,
                start: now,
                duration_s: (m.duration_s - elapsed).max(fastest_s),
            };
        }
        self.obstacle = obstacle;
    }

    /// Ends any move where the servo is now.
    fn freeze(&mut self, now: Timestamp) {
        self.at = self.position(now);
        self.motion = None;
    }

    fn start_move(&mut self, goal: u16, time_ms: u16, now: Timestamp) {
        self.goal = goal;
        self.time_ms = time_ms;
        if !self.torque {
            // Unloaded: the motor does nothing.
            return;
        }
        let from = self.position(now);
        let travel = self.faults.stall_travel.unwrap_or(1.0).clamp(0.0, 1.0);
        let to = from + (f64::from(goal.min(codec::MAX_UNITS)) - from) * travel;
        let fastest_s = (to - from).abs() * codec::DEG_PER_UNIT / SPEED_DEG_PER_S;
        self.motion = Some(Motion {
            from,
            to,
            start: now,
            duration_s: (f64::from(time_ms) / 1000.0).max(fastest_s),
        });
    }

    fn temperature(&self, now: Timestamp) -> f64 {
        let rise = self
            .faults
            .overheat_c_per_s
            .map_or(0.0, |r| r * now.secs_since(self.faults_since).max(0.0));
        (AMBIENT_C + rise).min(MAX_READ_C)
    }

    fn answer(&mut self, request: Request, now: Timestamp) -> Option<Reply> {
        match request {
            Request::MoveTimeWrite { position, time_ms } => {
                self.start_move(position, time_ms, now);
                None
            }
            Request::MoveStop => {
                self.freeze(now);
                None
            }
            Request::LoadOrUnloadWrite { load } => {
                // Either way it stops: unloaded it goes limp, loaded it holds where it is.
                self.freeze(now);
                self.torque = load;
                None
            }
            Request::MoveTimeRead => Some(Reply::MoveTime {
                position: self.goal,
                time_ms: self.time_ms,
            }),
            Request::IdRead => None, // answered by the bank, which knows the id
            Request::TempRead => Some(Reply::Temperature {
                celsius: self.temperature(now).round() as u8,
            }),
            Request::VinRead => Some(Reply::Voltage {
                millivolts: SUPPLY_MV,
            }),
            Request::PosRead => Some(Reply::Position(self.position(now).round() as i16)),
            Request::LoadOrUnloadRead => Some(Reply::Load(self.torque)),
        }
    }
}

/// The servos on one bus, by id: a pure model handed the time.
#[derive(Debug, Clone)]
pub struct ServoBank {
    servos: BTreeMap<u8, Servo>,
    echo: bool,
}

impl ServoBank {
    /// Servos with these ids (ids above 253 are left out), at their centre, torque on.
    pub fn new(ids: &[u8]) -> Self {
        ServoBank {
            servos: ids
                .iter()
                .filter(|id| **id <= codec::MAX_ID)
                .map(|id| (*id, Servo::new()))
                .collect(),
            echo: false,
        }
    }

    /// Puts `obstacle` in servo `id`'s way at `now`, or takes it away (`None`); false when
    /// there is no such servo. A servo already past a new obstacle is pushed back to it.
    pub fn obstruct(&mut self, id: u8, obstacle: Option<Obstacle>, now: Timestamp) -> bool {
        match self.servos.get_mut(&id) {
            Some(s) => {
                s.obstruct(obstacle, now);
                true
            }
            None => false,
        }
    }

    /// The bytes the bus carries back for one request `frame` heard at `now` (not counting
    /// the echo): nothing for a command, for a servo that is absent or not answering, or for
    /// bytes that are not a request we know; else the reply. A command to the broadcast id
    /// reaches every servo; a read to it is answered only when one servo is on the bus (more
    /// would talk at once).
    pub fn answer(&mut self, frame: &[u8], now: Timestamp) -> Vec<u8> {
        let Ok((id, request)) = Request::decode(frame) else {
            return Vec::new();
        };
        let ids: Vec<u8> = if id == codec::BROADCAST_ID {
            self.servos.keys().copied().collect()
        } else {
            vec![id]
        };
        let lone = ids.len() == 1;
        let mut out = Vec::new();
        for sid in ids {
            let Some(s) = self.servos.get_mut(&sid) else {
                continue;
            };
            let reply = match request {
                Request::IdRead => Some(Reply::Id(sid)),
                r => s.answer(r, now),
            };
            let Some(reply) = reply.filter(|_| lone && !s.faults.no_reply) else {
                continue;
            };
            let mut bytes = reply.encode(sid).as_bytes().to_vec();
            if s.faults.bad_checksum {
                if let Some(last) = bytes.last_mut() {
                    *last = last.wrapping_add(1);
                }
            }
            out.extend(bytes);
        }
        out
    }
}

/// A servo bank shared with the clock it runs on; clones share both.
#[derive(Debug, Clone)]
pub struct ServoHandle {
    bank: Arc<Mutex<ServoBank>>,
    clock: SharedClock,
}

impl ServoHandle {
    /// Servos with these ids, running on `clock`.
    pub fn new(ids: &[u8], clock: SharedClock) -> Self {
        ServoHandle {
            bank: Arc::new(Mutex::new(ServoBank::new(ids))),
            clock,
        }
    }

    fn bank(&self) -> MutexGuard<'_, ServoBank> {
        // A panic elsewhere while holding the lock leaves the model whole (every update is
        // a few assignments), so keep serving.
        self.bank.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The ids on the bus, ascending.
    pub fn ids(&self) -> Vec<u8> {
        self.bank().servos.keys().copied().collect()
    }

    /// Servo `id`'s position now, units (fractional: the physics sees the motion between
    /// the whole units a read reports).
    pub fn position_units(&self, id: u8) -> Option<f64> {
        let now = self.clock.now();
        self.bank().servos.get(&id).map(|s| s.position(now))
    }

    /// Servo `id`'s position now, degrees from centre.
    pub fn position_deg(&self, id: u8) -> Option<f64> {
        self.position_units(id)
            .map(|u| (u - f64::from(codec::CENTRE_UNITS)) * codec::DEG_PER_UNIT)
    }

    /// Whether servo `id` has torque on.
    pub fn torque_on(&self, id: u8) -> Option<bool> {
        self.bank().servos.get(&id).map(|s| s.torque)
    }

    /// Servo `id`'s temperature now, deg C.
    pub fn temperature_c(&self, id: u8) -> Option<f64> {
        let now = self.clock.now();
        self.bank().servos.get(&id).map(|s| s.temperature(now))
    }

    /// Puts `obstacle` in servo `id`'s way, or takes it away (`None`); false when there is
    /// no such servo ([`ServoBank::obstruct`]).
    pub fn obstruct(&self, id: u8, obstacle: Option<Obstacle>) -> bool {
        let now = self.clock.now();
        self.bank().obstruct(id, obstacle, now)
    }

    /// Replaces servo `id`'s faults (the overheating clock starts now); false when there is
    /// no such servo.
    pub fn set_faults(&self, id: u8, faults: Faults) -> bool {
        let now = self.clock.now();
        match self.bank().servos.get_mut(&id) {
            Some(s) => {
                s.faults = faults;
                s.faults_since = now;
                true
            }
            None => false,
        }
    }

    /// Whether the bus reads the master's bytes back to it (a one-wire adapter ties TX to
    /// RX); the serving thread echoes every byte it hears, before any reply.
    pub fn set_echo(&self, on: bool) {
        self.bank().echo = on;
    }

    fn echo(&self) -> bool {
        self.bank().echo
    }

    fn answer(&self, frame: &[u8]) -> Vec<u8> {
        let now = self.clock.now();
        self.bank().answer(frame, now)
    }
}

/// The servos served on a pseudo-terminal; dropping it stops the thread, closes the
/// terminal (the bus master sees the port gone) and removes the link.
#[derive(Debug)]
pub struct ServoPty {
    path: PathBuf,
    link: Option<PathBuf>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl ServoPty {
    /// The terminal's device path, to open as a serial port.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The symbolic link made to it, if any.
    pub fn link(&self) -> Option<&Path> {
        self.link.as_deref()
    }
}

impl Drop for ServoPty {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        if let Some(l) = &self.link {
            let _ = std::fs::remove_file(l);
        }
    }
}

/// How long the serving thread waits for input before looking at its stop flag.
const POLL_MS: i32 = 20;

fn os_err(what: &str) -> std::io::Error {
    let e = std::io::Error::last_os_error();
    std::io::Error::new(e.kind(), format!("{what}: {e}"))
}

/// Opens a pseudo-terminal in raw mode: the master (non-blocking) and the slave, whose path
/// a bus master opens as a serial port.
fn open_pty() -> std::io::Result<(File, OwnedFd, PathBuf)> {
    let (mut master, mut slave) = (0, 0);
    let mut name = [0 as libc::c_char; 128];
    // SAFETY: openpty writes two descriptors and a NUL-terminated name (well under 128
    // bytes on Linux) into the buffers given.
    let rc = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            name.as_mut_ptr(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    if rc != 0 {
        return Err(os_err("openpty"));
    }
    // SAFETY: both descriptors are fresh and owned by nobody else.
    let (master, slave) = unsafe { (File::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
    // SAFETY: `name` was NUL-terminated by openpty.
    let path = unsafe { std::ffi::CStr::from_ptr(name.as_ptr()) }
        .to_string_lossy()
        .into_owned();
    // Raw from the start: a terminal in its default (cooked, echoing) mode would send our
    // replies back to us before a bus master opens it and sets raw mode itself.
    // SAFETY: termios is plain data; tcgetattr fills it, cfmakeraw edits it.
    unsafe {
        let mut t: libc::termios = std::mem::zeroed();
        if libc::tcgetattr(slave.as_raw_fd(), &mut t) != 0 {
            return Err(os_err("tcgetattr"));
        }
        libc::cfmakeraw(&mut t);
        if libc::tcsetattr(slave.as_raw_fd(), libc::TCSANOW, &t) != 0 {
            return Err(os_err("tcsetattr"));
        }
        // Non-blocking master: with nobody reading the bus, replies are lost (as on a real
        // bus) instead of blocking the thread once the terminal's buffer is full.
        let flags = libc::fcntl(master.as_raw_fd(), libc::F_GETFL);
        if flags < 0
            || libc::fcntl(master.as_raw_fd(), libc::F_SETFL, flags | libc::O_NONBLOCK) != 0
        {
            return Err(os_err("fcntl O_NONBLOCK"));
        }
    }
    Ok((master, slave, PathBuf::from(path)))
}

/// Serves `servos` on a new pseudo-terminal until the returned [`ServoPty`] is dropped;
/// with `link`, also makes a symbolic link there to the terminal (replacing a link, never a
/// file). Bus masters may come and go: the slave side is held open meanwhile.
pub fn serve(servos: ServoHandle, link: Option<&Path>) -> std::io::Result<ServoPty> {
    let (mut master, slave, path) = open_pty()?;
    if let Some(l) = link {
        if std::fs::symlink_metadata(l).is_ok_and(|m| m.file_type().is_symlink()) {
            std::fs::remove_file(l)?;
        }
        std::os::unix::fs::symlink(&path, l)
            .map_err(|e| std::io::Error::new(e.kind(), format!("linking {}: {e}", l.display())))?;
    }
    let stop = Arc::new(AtomicBool::new(false));
    let stopped = stop.clone();
    let thread = std::thread::Builder::new()
        .name("servo emulator".into())
        .spawn(move || {
            // Held so that the master never reads EIO between two bus masters.
            let _slave = slave;
            let mut splitter = Lx16aSplitter::default();
            let mut buf = [0u8; 512];
            while !stopped.load(Ordering::Relaxed) {
                let mut pfd = libc::pollfd {
                    fd: master.as_raw_fd(),
                    events: libc::POLLIN,
                    revents: 0,
                };
                // SAFETY: one valid pollfd for the duration of the call.
                if unsafe { libc::poll(&mut pfd, 1, POLL_MS) } <= 0 {
                    continue;
                }
                let n = match master.read(&mut buf) {
                    Ok(0) => continue,
                    Ok(n) => n,
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => continue,
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                    Err(e) => {
                        tracing::warn!("servo emulator: {e}; stopping");
                        return;
                    }
                };
                let mut out = Vec::new();
                if servos.echo() {
                    out.extend_from_slice(&buf[..n]);
                }
                splitter.push(&buf[..n]);
                while let Some(frame) = splitter.next_frame() {
                    out.extend(servos.answer(&frame));
                }
                // A full buffer (nobody reading) drops the bytes, as a bus would.
                if let Err(e) = master.write_all(&out) {
                    if e.kind() != std::io::ErrorKind::WouldBlock {
                        tracing::warn!("servo emulator: {e}");
                    }
                }
            }
        })?;
    Ok(ServoPty {
        path,
        link: link.map(Path::to_path_buf),
        stop,
        thread: Some(thread),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(ms: u64) -> Timestamp {
        Timestamp::from_unix_us(1_000_000_000 + ms * 1000)
    }

    fn read_pos(bank: &mut ServoBank, id: u8, now: Timestamp) -> Option<i16> {
        let out = bank.answer(Request::PosRead.encode(id).as_bytes(), now);
        match Reply::decode(&out).ok()? {
            (_, Reply::Position(p)) => Some(p),
            _ => None,
        }
    }

    fn send(bank: &mut ServoBank, id: u8, r: Request, now: Timestamp) -> Vec<u8> {
        bank.answer(r.encode(id).as_bytes(), now)
    }

    #[test]
    fn a_move_is_linear_over_its_time_and_no_faster_than_the_top_speed() {
        let mut b = ServoBank::new(&[1]);
        let mv = |position, time_ms| Request::MoveTimeWrite { position, time_ms };
        assert!(send(&mut b, 1, mv(800, 1000), t(0)).is_empty(), "no reply");
        assert_eq!(read_pos(&mut b, 1, t(0)), Some(500));
        assert_eq!(read_pos(&mut b, 1, t(500)), Some(650));
        assert_eq!(read_pos(&mut b, 1, t(1000)), Some(800));
        assert_eq!(read_pos(&mut b, 1, t(5000)), Some(800));
        // 800 -> 0 (192 deg) asked in 100 ms takes 192/375 s = 512 ms.
        send(&mut b, 1, mv(0, 100), t(5000));
        assert_eq!(read_pos(&mut b, 1, t(5256)), Some(400));
        assert_eq!(read_pos(&mut b, 1, t(5512)), Some(0));
        // A new move starts from where the servo is.
        send(&mut b, 1, mv(1000, 1000), t(6000));
        send(&mut b, 1, mv(0, 500), t(6500));
        assert_eq!(read_pos(&mut b, 1, t(6500)), Some(500));
        assert_eq!(read_pos(&mut b, 1, t(6750)), Some(250));
        let out = send(&mut b, 1, Request::MoveTimeRead, t(7000));
        assert_eq!(
            Reply::decode(&out).unwrap(),
            (
                1,
                Reply::MoveTime {
                    position: 0,
                    time_ms: 500
                }
            )
        );
    }

    #[test]
    fn an_obstacle_stops_a_servo_short_and_taken_away_lets_it_go_on() {
        let mut b = ServoBank::new(&[1]);
        let blocked = Obstacle {
            units: 600.0,
            toward: 1.0,
        };
        assert!(b.obstruct(1, Some(blocked), t(0)));
        assert!(!b.obstruct(2, Some(blocked), t(0)), "no servo 2");
        let mv = |position, time_ms| Request::MoveTimeWrite { position, time_ms };
        send(&mut b, 1, mv(700, 1000), t(0));
        assert_eq!(read_pos(&mut b, 1, t(500)), Some(600), "stopped short");
        assert_eq!(read_pos(&mut b, 1, t(2000)), Some(600), "held there");
        // Away from it, the servo turns freely.
        send(&mut b, 1, mv(400, 1000), t(2000));
        assert_eq!(read_pos(&mut b, 1, t(2500)), Some(500));
        assert_eq!(read_pos(&mut b, 1, t(3000)), Some(400));
        // Taken away mid-move, the motion goes on from where it stopped, within its time.
        send(&mut b, 1, mv(700, 600), t(4000));
        assert_eq!(read_pos(&mut b, 1, t(4500)), Some(600));
        b.obstruct(1, None, t(4500));
        assert_eq!(read_pos(&mut b, 1, t(4500)), Some(600), "no jump");
        assert_eq!(read_pos(&mut b, 1, t(4550)), Some(650));
        assert_eq!(read_pos(&mut b, 1, t(4600)), Some(700));
        // Taken away after the move's time, the rest goes at the top speed (24 deg: 64 ms).
        b.obstruct(1, Some(blocked), t(6000));
        assert_eq!(read_pos(&mut b, 1, t(6000)), Some(600), "pushed back to it");
        b.obstruct(1, None, t(6000));
        assert_eq!(read_pos(&mut b, 1, t(6032)), Some(650));
        assert_eq!(read_pos(&mut b, 1, t(6064)), Some(700));
        // One blocking the other way stops a servo turning down.
        let below = Obstacle {
            units: 650.0,
            toward: -1.0,
        };
        b.obstruct(1, Some(below), t(7000));
        send(&mut b, 1, mv(500, 100), t(7000));
        assert_eq!(read_pos(&mut b, 1, t(8000)), Some(650));
    }

    #[test]
    fn stop_and_torque_off_hold_the_servo_where_it_is() {
        let mut b = ServoBank::new(&[4]);
        send(
            &mut b,
            4,
            Request::MoveTimeWrite {
                position: 900,
                time_ms: 400,
            },
            t(0),
        );
        send(&mut b, 4, Request::MoveStop, t(100));
        assert_eq!(read_pos(&mut b, 4, t(1000)), Some(600));
        send(
            &mut b,
            4,
            Request::LoadOrUnloadWrite { load: false },
            t(1000),
        );
        send(
            &mut b,
            4,
            Request::MoveTimeWrite {
                position: 100,
                time_ms: 0,
            },
            t(1000),
        );
        assert_eq!(
            read_pos(&mut b, 4, t(3000)),
            Some(600),
            "unloaded: no motion"
        );
        let out = send(&mut b, 4, Request::LoadOrUnloadRead, t(3000));
        assert_eq!(Reply::decode(&out).unwrap(), (4, Reply::Load(false)));
        send(
            &mut b,
            4,
            Request::LoadOrUnloadWrite { load: true },
            t(3000),
        );
        send(
            &mut b,
            4,
            Request::MoveTimeWrite {
                position: 100,
                time_ms: 0,
            },
            t(3000),
        );
        assert_eq!(read_pos(&mut b, 4, t(4000)), Some(100));
    }

    #[test]
    fn absent_ids_broadcasts_and_junk() {
        let mut b = ServoBank::new(&[1, 2, 254]);
        assert!(read_pos(&mut b, 3, t(0)).is_none());
        assert!(b.answer(&[0x55, 0x55, 1, 3, 99, 0], t(0)).is_empty());
        // A broadcast move reaches both; a broadcast read gets no answer from two servos.
        send(
            &mut b,
            codec::BROADCAST_ID,
            Request::MoveTimeWrite {
                position: 700,
                time_ms: 0,
            },
            t(0),
        );
        assert_eq!(read_pos(&mut b, 1, t(1000)), Some(700));
        assert_eq!(read_pos(&mut b, 2, t(1000)), Some(700));
        assert!(send(&mut b, codec::BROADCAST_ID, Request::IdRead, t(0)).is_empty());
        let mut lone = ServoBank::new(&[9]);
        let out = send(&mut lone, codec::BROADCAST_ID, Request::IdRead, t(0));
        assert_eq!(Reply::decode(&out).unwrap(), (9, Reply::Id(9)));
    }
}

/// The companion's bus with a read after every command that has no reply, for a simulated
/// clock: the emulator answers in order, so when the read is back it has taken the command at
/// the current simulated time, before the clock moves on. (On hardware time does not wait for
/// anyone, and the plain bus is used.)
#[derive(Debug)]
pub struct SyncedBus(pub ServoBus);

impl ServoPort for SyncedBus {
    fn move_to(&mut self, id: u8, position: u16, time_ms: u16) -> Result<(), ServoError> {
        self.0.move_to(id, position, time_ms)?;
        self.0.position(id).map(|_| ())
    }
    fn position(&mut self, id: u8) -> Result<i16, ServoError> {
        self.0.position(id)
    }
    fn voltage_mv(&mut self, id: u8) -> Result<u16, ServoError> {
        self.0.voltage_mv(id)
    }
    fn temperature_c(&mut self, id: u8) -> Result<u8, ServoError> {
        self.0.temperature_c(id)
    }
    fn torque(&mut self, id: u8, on: bool) -> Result<(), ServoError> {
        self.0.torque(id, on)?;
        self.0.position(id).map(|_| ())
    }
    fn stop(&mut self, id: u8) -> Result<(), ServoError> {
        self.0.stop(id)?;
        self.0.position(id).map(|_| ())
    }
}
