//! Fresh camera frames for the mission, read on demand from the camera's TCP stream (frame
//! protocol, [`crate::perception::source`]).
//!
//! Nothing reads the stream between looks: the camera's writes block once the socket's
//! buffers are full, and both ends keep them small, so a server renders at most a frame
//! ahead and the two cores are not spent on frames nobody looks at. A look therefore skips what was captured before it
//! asked (the vehicle was elsewhere then) and takes the first frame captured after.

use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use crate::perception::source::{read_frame, RgbdFrame, SourceError};
use crate::time::Timestamp;

/// Something that hands out frames captured no earlier than a given time.
pub trait Frames {
    /// The first frame captured at or after `not_before`, within `timeout`.
    fn fresh(&mut self, not_before: Timestamp, timeout: Duration)
        -> Result<RgbdFrame, SourceError>;
}

/// The camera's frame stream over TCP; reconnects at the next look after an error.
pub struct CameraStream {
    addr: SocketAddr,
    conn: Option<TcpStream>,
}

fn io_err(what: String, source: std::io::Error) -> SourceError {
    SourceError::Io { what, source }
}

impl CameraStream {
    /// Connects to the stream at `addr` (within `timeout`).
    pub fn connect(addr: SocketAddr, timeout: Duration) -> Result<Self, SourceError> {
        let mut s = Self { addr, conn: None };
        s.open(timeout)?;
        Ok(s)
    }

    fn what(&self) -> String {
        format!("camera stream {}", self.addr)
    }

    fn open(&mut self, timeout: Duration) -> Result<&mut TcpStream, SourceError> {
        let what = self.what();
        match &mut self.conn {
            Some(c) => Ok(c),
            slot => {
                let c = connect_small(&self.addr, timeout).map_err(|e| io_err(what, e))?;
                Ok(slot.insert(c))
            }
        }
    }
}

/// Receive buffer of the stream (bytes): a fraction of a 640x480 frame (1.5 MB), so frames
/// nobody reads wait in the camera, unrendered, rather than in the kernel.
const RECEIVE_BUFFER: usize = 256 * 1024;

/// Connects with a small receive buffer (set before connecting: the window is negotiated
/// then).
fn connect_small(addr: &SocketAddr, timeout: Duration) -> std::io::Result<TcpStream> {
    let socket = socket2::Socket::new(
        socket2::Domain::for_address(*addr),
        socket2::Type::STREAM,
        Some(socket2::Protocol::TCP),
    )?;
    socket.set_recv_buffer_size(RECEIVE_BUFFER)?;
    socket.connect_timeout(&(*addr).into(), timeout)?;
    Ok(socket.into())
}

/// A read that timed out says so in words: the socket's own "Resource temporarily
/// unavailable" (what a read timeout is on Linux) tells an operator nothing.
fn late(e: SourceError, timeout: Duration) -> SourceError {
    match e {
        SourceError::Io { what, source }
            if matches!(
                source.kind(),
                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
            ) =>
        {
            let why = format!("no fresh frame within {:.1} s", timeout.as_secs_f64());
            io_err(what, std::io::Error::new(std::io::ErrorKind::TimedOut, why))
        }
        e => e,
    }
}

impl Frames for CameraStream {
    fn fresh(
        &mut self,
        not_before: Timestamp,
        timeout: Duration,
    ) -> Result<RgbdFrame, SourceError> {
        let what = self.what();
        let deadline = Instant::now() + timeout;
        let result = (|| loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(late(
                    io_err(what.clone(), std::io::ErrorKind::TimedOut.into()),
                    timeout,
                ));
            }
            let conn = self.open(left)?;
            conn.set_read_timeout(Some(left))
                .map_err(|e| io_err(what.clone(), e))?;
            match read_frame(conn, &what).map_err(|e| late(e, timeout))? {
                Some(f) if f.capture >= not_before => return Ok(f),
                Some(_) => {} // captured before the look asked
                None => {
                    return Err(SourceError::Format {
                        what: what.clone(),
                        why: "the camera closed the stream".into(),
                    })
                }
            }
        })();
        if result.is_err() {
            // A half-read frame leaves the stream out of step: start afresh next time.
            self.conn = None;
        }
        result
    }
}
