//! Byte transports for a MAVLink link, each turned into two channels of whole frames.
//!
//! One task per link owns the socket or port and keeps it alive: TCP clients reconnect,
//! TCP servers accept the next client, a serial port that disappears (unplugged) is reopened.
//! A frame sent while nothing is connected is dropped: MAVLink is a lossy protocol and the
//! layers above detect loss by heartbeat timeout, never by socket errors.

use std::io::{Read, Write};
use std::net::SocketAddr;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream, UdpSocket};
use tokio::sync::mpsc;

use super::address::LinkAddress;
use super::codec::FrameSplitter;

/// Frames waiting in either direction before the oldest are dropped.
const QUEUE: usize = 512;
/// Pause before reconnecting or reopening.
const RETRY: Duration = Duration::from_millis(500);

/// The two ends of a running transport.
#[derive(Debug)]
pub struct Transport {
    /// Complete frames received.
    pub rx: mpsc::Receiver<Vec<u8>>,
    /// Frames to send; `try_send` never blocks the caller.
    pub tx: mpsc::Sender<Vec<u8>>,
}

/// A transport could not be started (bad bind address, port in use).
#[derive(Debug, thiserror::Error)]
#[error("cannot open {address}: {source}")]
pub struct TransportError {
    /// The link.
    pub address: String,
    /// What the OS said.
    #[source]
    pub source: std::io::Error,
}

fn resolve(addr: &str) -> std::io::Result<SocketAddr> {
    use std::net::ToSocketAddrs;
    addr.to_socket_addrs()?
        .next()
        .ok_or_else(|| std::io::Error::other(format!("'{addr}' resolves to no address")))
}

/// Starts the transport for `address` on the current tokio runtime.
pub async fn open(address: &LinkAddress) -> Result<Transport, TransportError> {
    let err = |source| TransportError {
        address: address.to_string(),
        source,
    };
    let (in_tx, rx) = mpsc::channel(QUEUE);
    let (tx, out_rx) = mpsc::channel(QUEUE);
    match address {
        LinkAddress::UdpIn(a) => {
            let sock = UdpSocket::bind(resolve(a).map_err(err)?)
                .await
                .map_err(err)?;
            tokio::spawn(udp(sock, None, in_tx, out_rx));
        }
        LinkAddress::UdpOut(a) => {
            let peer = resolve(a).map_err(err)?;
            let local: SocketAddr = if peer.is_ipv4() {
                "0.0.0.0:0"
            } else {
                "[::]:0"
            }
            .parse()
            .map_err(|e| err(std::io::Error::other(e)))?;
            let sock = UdpSocket::bind(local).await.map_err(err)?;
            tokio::spawn(udp(sock, Some(peer), in_tx, out_rx));
        }
        LinkAddress::TcpOut(a) => {
            let peer = a.clone();
            tokio::spawn(tcp_client(peer, in_tx, out_rx));
        }
        LinkAddress::TcpIn(a) => {
            let listener = TcpListener::bind(resolve(a).map_err(err)?)
                .await
                .map_err(err)?;
            tokio::spawn(tcp_server(listener, in_tx, out_rx));
        }
        LinkAddress::Serial { port, baud } => {
            let (port, baud) = (port.clone(), *baud);
            std::thread::Builder::new()
                .name(format!("serial {port}"))
                .spawn(move || serial(port, baud, in_tx, out_rx))
                .map_err(err)?;
        }
    }
    Ok(Transport { rx, tx })
}

fn deliver(split: &mut FrameSplitter, data: &[u8], to: &mpsc::Sender<Vec<u8>>) -> bool {
    split.push(data);
    while let Some(f) = split.next_frame() {
        match to.try_send(f) {
            Ok(()) | Err(mpsc::error::TrySendError::Full(_)) => {}
            Err(mpsc::error::TrySendError::Closed(_)) => return false,
        }
    }
    true
}

async fn udp(
    sock: UdpSocket,
    mut peer: Option<SocketAddr>,
    to_app: mpsc::Sender<Vec<u8>>,
    mut from_app: mpsc::Receiver<Vec<u8>>,
) {
    let fixed = peer.is_some();
    let mut buf = vec![0u8; 65_536];
    loop {
        tokio::select! {
            r = sock.recv_from(&mut buf) => match r {
                Ok((n, from)) => {
                    if !fixed {
                        // udpin answers whoever spoke last, as MAVProxy does.
                        peer = Some(from);
                    }
                    // Each datagram holds whole frames; a fresh splitter drops any torn tail.
                    let mut split = FrameSplitter::default();
                    if !deliver(&mut split, &buf[..n], &to_app) {
                        return;
                    }
                }
                Err(e) => {
                    tracing::debug!("udp receive: {e}");
                    tokio::time::sleep(RETRY).await;
                }
            },
            f = from_app.recv() => match f {
                None => return,
                Some(f) => {
                    if let Some(p) = peer {
                        if let Err(e) = sock.send_to(&f, p).await {
                            tracing::debug!("udp send to {p}: {e}");
                        }
                    }
                }
            },
        }
    }
}

/// Runs one connected stream until it fails; returns false when the application has gone.
async fn pump(
    stream: TcpStream,
    to_app: &mpsc::Sender<Vec<u8>>,
    from_app: &mut mpsc::Receiver<Vec<u8>>,
) -> bool {
    let _ = stream.set_nodelay(true);
    let (mut rd, mut wr) = stream.into_split();
    let mut split = FrameSplitter::default();
    let mut buf = vec![0u8; 4096];
    loop {
        tokio::select! {
            r = rd.read(&mut buf) => match r {
                Ok(0) | Err(_) => return true,
                Ok(n) => if !deliver(&mut split, &buf[..n], to_app) { return false },
            },
            f = from_app.recv() => match f {
                None => return false,
                Some(f) => if wr.write_all(&f).await.is_err() { return true },
            },
        }
    }
}

/// Drops frames the application sends while nothing is connected, until `wait` ends.
async fn drain_while<F: std::future::Future>(
    from_app: &mut mpsc::Receiver<Vec<u8>>,
    wait: F,
) -> Option<F::Output> {
    tokio::pin!(wait);
    loop {
        tokio::select! {
            out = &mut wait => return Some(out),
            f = from_app.recv() => { f.as_ref()?; }
        }
    }
}

async fn tcp_client(
    peer: String,
    to_app: mpsc::Sender<Vec<u8>>,
    mut from_app: mpsc::Receiver<Vec<u8>>,
) {
    loop {
        match drain_while(&mut from_app, TcpStream::connect(peer.clone())).await {
            None => return,
            Some(Ok(s)) => {
                tracing::info!("tcp connected to {peer}");
                if !pump(s, &to_app, &mut from_app).await {
                    return;
                }
                tracing::warn!("tcp link to {peer} dropped; reconnecting");
            }
            Some(Err(e)) => tracing::debug!("tcp connect {peer}: {e}"),
        }
        if drain_while(&mut from_app, tokio::time::sleep(RETRY))
            .await
            .is_none()
        {
            return;
        }
    }
}

async fn tcp_server(
    listener: TcpListener,
    to_app: mpsc::Sender<Vec<u8>>,
    mut from_app: mpsc::Receiver<Vec<u8>>,
) {
    loop {
        match drain_while(&mut from_app, listener.accept()).await {
            None => return,
            Some(Ok((s, from))) => {
                tracing::info!("tcp client {from} connected");
                if !pump(s, &to_app, &mut from_app).await {
                    return;
                }
                tracing::warn!("tcp client {from} left");
            }
            Some(Err(e)) => tracing::debug!("tcp accept: {e}"),
        }
    }
}

/// Blocking serial loop on its own thread: the `serialport` crate has no async API.
fn serial(
    port: String,
    baud: u32,
    to_app: mpsc::Sender<Vec<u8>>,
    mut from_app: mpsc::Receiver<Vec<u8>>,
) {
    let mut warned = false;
    loop {
        let opened = serialport::new(&port, baud)
            .timeout(Duration::from_millis(5))
            .open();
        let mut dev = match opened {
            Ok(d) => d,
            Err(e) => {
                if !warned {
                    tracing::warn!("serial {port}: {e}; retrying");
                    warned = true;
                }
                std::thread::sleep(RETRY);
                // Drop what the application queued meanwhile; stop when it has gone.
                loop {
                    match from_app.try_recv() {
                        Ok(_) => {}
                        Err(mpsc::error::TryRecvError::Empty) => break,
                        Err(mpsc::error::TryRecvError::Disconnected) => return,
                    }
                }
                continue;
            }
        };
        warned = false;
        tracing::info!("serial {port} open at {baud} baud");
        let mut split = FrameSplitter::default();
        let mut buf = [0u8; 1024];
        'open: loop {
            match dev.read(&mut buf) {
                Ok(0) => {}
                Ok(n) => {
                    if !deliver(&mut split, &buf[..n], &to_app) {
                        return;
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                Err(e) => {
                    tracing::warn!("serial {port}: {e}; reopening");
                    break 'open;
                }
            }
            loop {
                match from_app.try_recv() {
                    Ok(f) => {
                        if let Err(e) = dev.write_all(&f) {
                            tracing::warn!("serial {port}: {e}; reopening");
                            break 'open;
                        }
                    }
                    Err(mpsc::error::TryRecvError::Empty) => break,
                    Err(mpsc::error::TryRecvError::Disconnected) => return,
                }
            }
        }
        std::thread::sleep(RETRY);
    }
}
