//! Sockets of the mock: UDP and TCP endpoints through the `mavlink` crate's
//! connections, one reader thread per connection, frames sent raw so that every sending
//! component keeps its own sequence number.
//!
//! Endpoint strings as the `mavlink` crate spells them:
//! - `udpout:HOST:PORT` — send to HOST:PORT (from an OS-chosen local port), receive the
//!   replies there (what PX4 SITL does towards 14540/14550);
//! - `udpin:ADDR:PORT` — bind, and answer whoever sent the last datagram;
//! - `tcpin:ADDR:PORT` — listen (ArduPilot SITL's 5760); every accepted client gets
//!   every message; port 0 binds an OS-chosen port ([`Transport::local_addr`]);
//! - `tcpout:HOST:PORT` — connect, re-connecting with back-off when the link drops.
//!
//! Read timeouts, refused datagrams (ICMP port unreachable of an absent peer) and parse
//! errors are counted and skipped; a TCP client that fails is dropped.

use std::io;
use std::net::{SocketAddr, TcpListener, TcpStream, ToSocketAddrs, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::Sender;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mavlink::error::MessageReadError;
use mavlink::{
    Connectable, MAVLinkMessageRaw, MAVLinkV2MessageRaw, MavConnection, MavHeader, MavlinkVersion,
    Message, TcpConfig, UdpConfig, UdpMode,
};
use whiskerd::dialect::MavMessage;

/// A parsed endpoint string.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Endpoint {
    /// `udpout:HOST:PORT`.
    UdpOut(String),
    /// `udpin:ADDR:PORT`.
    UdpIn(String),
    /// `tcpin:ADDR:PORT`.
    TcpIn(String),
    /// `tcpout:HOST:PORT`.
    TcpOut(String),
}

/// A bad endpoint string.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("endpoint `{0}`: expected udpout:HOST:PORT, udpin:ADDR:PORT, tcpin:ADDR:PORT or tcpout:HOST:PORT")]
pub struct EndpointError(pub String);

impl std::str::FromStr for Endpoint {
    type Err = EndpointError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (kind, addr) = s.split_once(':').ok_or_else(|| EndpointError(s.into()))?;
        let ok = addr
            .rsplit_once(':')
            .is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok());
        if !ok {
            return Err(EndpointError(s.into()));
        }
        let a = addr.to_string();
        match kind {
            "udpout" | "udp" => Ok(Endpoint::UdpOut(a)),
            "udpin" => Ok(Endpoint::UdpIn(a)),
            "tcpin" => Ok(Endpoint::TcpIn(a)),
            "tcpout" | "tcp" => Ok(Endpoint::TcpOut(a)),
            _ => Err(EndpointError(s.into())),
        }
    }
}

impl std::fmt::Display for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Endpoint::UdpOut(a) => write!(f, "udpout:{a}"),
            Endpoint::UdpIn(a) => write!(f, "udpin:{a}"),
            Endpoint::TcpIn(a) => write!(f, "tcpin:{a}"),
            Endpoint::TcpOut(a) => write!(f, "tcpout:{a}"),
        }
    }
}

/// One received frame.
#[derive(Debug, Clone)]
pub struct Incoming {
    /// When it was read.
    pub at: Instant,
    /// Its header.
    pub header: MavHeader,
    /// The decoded message.
    pub message: MavMessage,
    /// The raw frame.
    pub raw: Vec<u8>,
}

/// Transport counters.
#[derive(Debug, Default)]
pub struct TransportCounters {
    /// Frames sent (per connection).
    pub frames_sent: AtomicU64,
    /// Send failures.
    pub send_errors: AtomicU64,
    /// Frames received.
    pub frames_received: AtomicU64,
    /// Frames that did not parse (unknown id, bad CRC, bad payload).
    pub parse_errors: AtomicU64,
    /// TCP clients accepted or connected.
    pub tcp_connections: AtomicU64,
}

type Conn = Box<dyn MavConnection<MavMessage> + Send + Sync>;

struct Link {
    conn: Conn,
    alive: AtomicBool,
    tcp: bool,
}

struct Inner {
    links: Mutex<Vec<Arc<Link>>>,
    stop: AtomicBool,
    counters: TransportCounters,
    tx: Mutex<Sender<Incoming>>,
}

/// The open endpoint.
pub struct Transport {
    inner: Arc<Inner>,
    local_addr: Option<SocketAddr>,
    threads: Vec<JoinHandle<()>>,
}

const READ_TIMEOUT: Duration = Duration::from_millis(20);

fn resolve(a: &str) -> io::Result<SocketAddr> {
    a.to_socket_addrs()?
        .next()
        .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, format!("cannot resolve {a}")))
}

fn transient(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::WouldBlock
            | io::ErrorKind::TimedOut
            | io::ErrorKind::Interrupted
            | io::ErrorKind::ConnectionRefused
    )
}

fn reader(inner: Arc<Inner>, link: Arc<Link>) {
    while !inner.stop.load(Ordering::Relaxed) && link.alive.load(Ordering::Relaxed) {
        match link.conn.recv_raw() {
            Ok(raw) => {
                inner
                    .counters
                    .frames_received
                    .fetch_add(1, Ordering::Relaxed);
                let header = MavHeader {
                    system_id: raw.system_id(),
                    component_id: raw.component_id(),
                    sequence: raw.sequence(),
                };
                match MavMessage::parse(raw.version(), raw.message_id(), raw.payload()) {
                    Ok(message) => {
                        let bytes = frame_bytes(&raw);
                        let inc = Incoming {
                            at: Instant::now(),
                            header,
                            message,
                            raw: bytes,
                        };
                        let tx = inner.tx.lock().unwrap_or_else(|p| p.into_inner()).clone();
                        if tx.send(inc).is_err() {
                            return;
                        }
                    }
                    Err(e) => {
                        inner.counters.parse_errors.fetch_add(1, Ordering::Relaxed);
                        tracing::debug!("mock autopilot: undecodable frame: {e}");
                    }
                }
            }
            Err(MessageReadError::Io(e)) if transient(&e) => {}
            Err(MessageReadError::Io(e)) => {
                if link.tcp {
                    tracing::info!("mock autopilot: TCP client gone: {e}");
                    link.alive.store(false, Ordering::Relaxed);
                    return;
                }
                tracing::debug!("mock autopilot: UDP read error: {e}");
                std::thread::sleep(Duration::from_millis(5));
            }
            Err(MessageReadError::Parse(e)) => {
                inner.counters.parse_errors.fetch_add(1, Ordering::Relaxed);
                tracing::debug!("mock autopilot: parse error: {e}");
            }
        }
    }
}

/// The bytes of a raw frame.
pub fn frame_bytes(raw: &MAVLinkMessageRaw) -> Vec<u8> {
    match raw {
        MAVLinkMessageRaw::V1(r) => r.raw_bytes().to_vec(),
        MAVLinkMessageRaw::V2(r) => r.raw_bytes().to_vec(),
    }
}

fn add_tcp(inner: &Arc<Inner>, stream: TcpStream) -> io::Result<(Arc<Link>, JoinHandle<()>)> {
    stream.set_nodelay(true)?;
    stream.set_read_timeout(Some(READ_TIMEOUT))?;
    let conn = TcpConfig::from_stream(stream)?.connect::<MavMessage>()?;
    let link = Arc::new(Link {
        conn: Box::new(conn),
        alive: AtomicBool::new(true),
        tcp: true,
    });
    inner
        .counters
        .tcp_connections
        .fetch_add(1, Ordering::Relaxed);
    inner
        .links
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .push(link.clone());
    let (i, l) = (inner.clone(), link.clone());
    let h = std::thread::Builder::new()
        .name("mock-ap-tcp-rx".into())
        .spawn(move || reader(i, l))?;
    Ok((link, h))
}

impl Transport {
    /// Opens `endpoint`; received frames go to `tx`.
    pub fn open(endpoint: &Endpoint, tx: Sender<Incoming>) -> io::Result<Self> {
        let inner = Arc::new(Inner {
            links: Mutex::new(Vec::new()),
            stop: AtomicBool::new(false),
            counters: TransportCounters::default(),
            tx: Mutex::new(tx),
        });
        let mut threads = Vec::new();
        let local_addr;
        match endpoint {
            Endpoint::UdpOut(a) | Endpoint::UdpIn(a) => {
                let out = matches!(endpoint, Endpoint::UdpOut(_));
                let sock = if out {
                    let peer = resolve(a)?;
                    let any: SocketAddr = if peer.is_ipv4() {
                        "0.0.0.0:0".parse().expect("literal")
                    } else {
                        "[::]:0".parse().expect("literal")
                    };
                    let s = UdpSocket::bind(any)?;
                    s.connect(peer)?;
                    s
                } else {
                    UdpSocket::bind(resolve(a)?)?
                };
                sock.set_read_timeout(Some(READ_TIMEOUT))?;
                local_addr = Some(sock.local_addr()?);
                let mode = if out { UdpMode::Udpout } else { UdpMode::Udpin };
                let conn = UdpConfig::from_socket(sock, mode)?.connect::<MavMessage>()?;
                let link = Arc::new(Link {
                    conn: Box::new(conn),
                    alive: AtomicBool::new(true),
                    tcp: false,
                });
                inner
                    .links
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .push(link.clone());
                let i = inner.clone();
                threads.push(
                    std::thread::Builder::new()
                        .name("mock-ap-udp-rx".into())
                        .spawn(move || reader(i, link))?,
                );
            }
            Endpoint::TcpIn(a) => {
                let listener = TcpListener::bind(resolve(a)?)?;
                listener.set_nonblocking(true)?;
                local_addr = Some(listener.local_addr()?);
                let i = inner.clone();
                threads.push(
                    std::thread::Builder::new()
                        .name("mock-ap-accept".into())
                        .spawn(move || {
                            let mut readers = Vec::new();
                            while !i.stop.load(Ordering::Relaxed) {
                                match listener.accept() {
                                    Ok((stream, peer)) => {
                                        tracing::info!(%peer, "mock autopilot: TCP client");
                                        let r = stream
                                            .set_nonblocking(false)
                                            .and_then(|_| add_tcp(&i, stream));
                                        match r {
                                            Ok((_, h)) => readers.push(h),
                                            Err(e) => tracing::warn!("TCP client setup: {e}"),
                                        }
                                    }
                                    Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                                        std::thread::sleep(Duration::from_millis(10))
                                    }
                                    Err(e) => {
                                        tracing::warn!("TCP accept: {e}");
                                        std::thread::sleep(Duration::from_millis(50))
                                    }
                                }
                            }
                            for h in readers {
                                let _ = h.join();
                            }
                        })?,
                );
            }
            Endpoint::TcpOut(a) => {
                let addr = resolve(a)?;
                local_addr = None;
                let i = inner.clone();
                threads.push(
                    std::thread::Builder::new()
                        .name("mock-ap-connect".into())
                        .spawn(move || {
                            let mut backoff = Duration::from_millis(50);
                            while !i.stop.load(Ordering::Relaxed) {
                                match TcpStream::connect_timeout(&addr, Duration::from_millis(500))
                                    .and_then(|s| add_tcp(&i, s))
                                {
                                    Ok((link, h)) => {
                                        backoff = Duration::from_millis(50);
                                        while link.alive.load(Ordering::Relaxed)
                                            && !i.stop.load(Ordering::Relaxed)
                                        {
                                            std::thread::sleep(Duration::from_millis(20));
                                        }
                                        let _ = h.join();
                                    }
                                    Err(e) => {
                                        tracing::debug!(%addr, "TCP connect: {e}");
                                        std::thread::sleep(backoff);
                                        backoff = (backoff * 2).min(Duration::from_secs(1));
                                    }
                                }
                            }
                        })?,
                );
            }
        }
        Ok(Transport {
            inner,
            local_addr,
            threads,
        })
    }

    /// The bound local address (UDP, `tcpin`).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.local_addr
    }

    /// Counters.
    pub fn counters(&self) -> &TransportCounters {
        &self.inner.counters
    }

    /// Live connections (UDP: 1; TCP: connected clients).
    pub fn connections(&self) -> usize {
        let mut links = self.inner.links.lock().unwrap_or_else(|p| p.into_inner());
        links.retain(|l| l.alive.load(Ordering::Relaxed));
        links.len()
    }

    /// Serialises `msg` as MAVLink 2 with `header` and sends it on every connection;
    /// returns the frame's bytes.
    pub fn send(&self, header: MavHeader, msg: &MavMessage) -> Vec<u8> {
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message(header, msg);
        let bytes = raw.raw_bytes().to_vec();
        let raw = MAVLinkMessageRaw::V2(raw);
        let links: Vec<Arc<Link>> = self
            .inner
            .links
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone();
        for l in links.iter().filter(|l| l.alive.load(Ordering::Relaxed)) {
            match l.conn.send_raw(&raw) {
                Ok(_) => {
                    self.inner
                        .counters
                        .frames_sent
                        .fetch_add(1, Ordering::Relaxed);
                }
                Err(e) => {
                    self.inner
                        .counters
                        .send_errors
                        .fetch_add(1, Ordering::Relaxed);
                    tracing::debug!("mock autopilot: send failed: {e}");
                    if l.tcp {
                        l.alive.store(false, Ordering::Relaxed);
                    }
                }
            }
        }
        bytes
    }

    /// Stops the threads.
    pub fn close(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.inner.stop.store(true, Ordering::Relaxed);
        for h in self.threads.drain(..) {
            let _ = h.join();
        }
    }
}

impl Drop for Transport {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// MAVLink 2 (the only version the mock speaks).
pub const VERSION: MavlinkVersion = MavlinkVersion::V2;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoint_strings() {
        let cases: &[(&str, Option<Endpoint>)] = &[
            (
                "udpout:127.0.0.1:14550",
                Some(Endpoint::UdpOut("127.0.0.1:14550".into())),
            ),
            (
                "udpin:0.0.0.0:14540",
                Some(Endpoint::UdpIn("0.0.0.0:14540".into())),
            ),
            (
                "tcpin:127.0.0.1:0",
                Some(Endpoint::TcpIn("127.0.0.1:0".into())),
            ),
            (
                "tcpout:localhost:5760",
                Some(Endpoint::TcpOut("localhost:5760".into())),
            ),
            ("serial:/dev/ttyS0:57600", None),
            ("udpout:127.0.0.1", None),
            ("udpout::14550", None),
            ("udpout:127.0.0.1:99999", None),
            ("14550", None),
        ];
        for (s, want) in cases {
            let got = s.parse::<Endpoint>().ok();
            assert_eq!(&got, want, "{s}");
            if let Some(e) = got {
                assert_eq!(
                    e.to_string().split_once(':').unwrap().1,
                    s.split_once(':').unwrap().1
                );
            }
        }
    }
}
