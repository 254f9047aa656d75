//! [`Peer`]: the other end of a mock autopilot for tests (a minimal ground station or
//! companion): a UDP socket on an OS-chosen loopback port that records every frame it
//! receives with its arrival time, and sends commands. Plus stream-rate helpers.

use std::collections::HashMap;
use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message};
use whiskerd::dialect::MavMessage;

use super::transport::Endpoint;

/// One frame a peer received.
#[derive(Debug, Clone)]
pub struct Heard {
    /// Arrival (wall) time.
    pub at: Instant,
    /// Header.
    pub header: MavHeader,
    /// Message.
    pub message: MavMessage,
    /// The raw frame.
    pub raw: Vec<u8>,
}

/// A UDP peer on 127.0.0.1 (OS-chosen port).
#[derive(Debug)]
pub struct Peer {
    sock: UdpSocket,
    remote: Option<SocketAddr>,
    header: MavHeader,
    /// Frames that did not decode.
    pub bad_frames: u64,
}

impl Peer {
    /// Binds 127.0.0.1:0; sends as system 1, component 191 (the daemon's identity).
    pub fn bind() -> io::Result<Self> {
        let sock = UdpSocket::bind("127.0.0.1:0")?;
        sock.set_read_timeout(Some(Duration::from_millis(20)))?;
        Ok(Peer {
            sock,
            remote: None,
            header: MavHeader {
                system_id: 1,
                component_id: 191,
                sequence: 0,
            },
            bad_frames: 0,
        })
    }

    /// The `udpout:` endpoint a mock should send to.
    pub fn endpoint(&self) -> Endpoint {
        Endpoint::UdpOut(self.sock.local_addr().expect("bound").to_string())
    }

    /// Sends to `remote` from now on (otherwise: to whoever sent last).
    pub fn set_remote(&mut self, remote: SocketAddr) {
        self.remote = Some(remote);
    }

    /// Sets the sender identity.
    pub fn set_identity(&mut self, system_id: u8, component_id: u8) {
        self.header.system_id = u32::from(system_id);
        self.header.component_id = component_id;
    }

    /// Receives for `d`, returning every decoded frame.
    pub fn listen(&mut self, d: Duration) -> Vec<Heard> {
        let end = Instant::now() + d;
        let mut v = Vec::new();
        while Instant::now() < end {
            if let Some(h) = self.recv_one() {
                v.push(h);
            }
        }
        v
    }

    /// Receives until `pred` matches or `timeout`; returns everything heard and the
    /// matching frame.
    pub fn listen_until(
        &mut self,
        timeout: Duration,
        pred: impl Fn(&Heard) -> bool,
    ) -> (Vec<Heard>, Option<Heard>) {
        let end = Instant::now() + timeout;
        let mut v = Vec::new();
        while Instant::now() < end {
            if let Some(h) = self.recv_one() {
                let hit = pred(&h);
                v.push(h.clone());
                if hit {
                    return (v, Some(h));
                }
            }
        }
        (v, None)
    }

    fn recv_one(&mut self) -> Option<Heard> {
        let mut buf = [0u8; 2048];
        let (n, from) = match self.sock.recv_from(&mut buf) {
            Ok(x) => x,
            Err(_) => return None,
        };
        if self.remote.is_none() {
            self.remote = Some(from);
        }
        let at = Instant::now();
        let mut reader = mavlink::MavlinkReader::new(&buf[..n]);
        match reader.read_raw_message::<MavMessage>(MavlinkVersion::V2) {
            Ok(raw) => match MavMessage::parse(MavlinkVersion::V2, raw.message_id(), raw.payload())
            {
                Ok(message) => Some(Heard {
                    at,
                    header: MavHeader {
                        system_id: raw.system_id(),
                        component_id: raw.component_id(),
                        sequence: raw.sequence(),
                    },
                    message,
                    raw: super::transport::frame_bytes(&raw),
                }),
                Err(_) => {
                    self.bad_frames += 1;
                    None
                }
            },
            Err(_) => {
                self.bad_frames += 1;
                None
            }
        }
    }

    /// Sends a message (MAVLink 2) to the mock; returns the frame.
    pub fn send(&mut self, msg: &MavMessage) -> io::Result<Vec<u8>> {
        let remote = self
            .remote
            .ok_or_else(|| io::Error::new(io::ErrorKind::NotConnected, "no remote yet"))?;
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message(self.header, msg);
        self.header.sequence = self.header.sequence.wrapping_add(1);
        self.sock.send_to(raw.raw_bytes(), remote)?;
        Ok(raw.raw_bytes().to_vec())
    }
}

/// Messages per second of each id among `heard` (from one sender component if
/// `component` is given), over the span from the first to the last frame heard.
pub fn rates_hz(heard: &[Heard], component: Option<u8>) -> HashMap<u32, f64> {
    let mut counts: HashMap<u32, (usize, Instant, Instant)> = HashMap::new();
    for h in heard
        .iter()
        .filter(|h| component.is_none_or(|c| h.header.component_id == c))
    {
        let e = counts
            .entry(h.message.message_id())
            .or_insert((0, h.at, h.at));
        e.0 += 1;
        e.2 = h.at;
    }
    let span = match (heard.first(), heard.last()) {
        (Some(a), Some(b)) => (b.at - a.at).as_secs_f64(),
        _ => 0.0,
    };
    counts
        .into_iter()
        .map(|(id, (n, _, _))| (id, if span > 0.0 { n as f64 / span } else { 0.0 }))
        .collect()
}

/// Rate of one id from its arrival times: (n − 1) / (last − first) [Hz].
pub fn rate_of(heard: &[Heard], id: u32) -> Option<f64> {
    let t: Vec<Instant> = heard
        .iter()
        .filter(|h| h.message.message_id() == id)
        .map(|h| h.at)
        .collect();
    if t.len() < 2 {
        return None;
    }
    let span = (t[t.len() - 1] - t[0]).as_secs_f64();
    (span > 0.0).then(|| (t.len() - 1) as f64 / span)
}
