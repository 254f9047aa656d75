//! One driver per transport behind a small trait: UDP (in/out), TCP (in/out), serial.
//!
//! Drivers move bytes only; framing, identity and retries live in the link task. A TCP
//! listener (`tcpin:`) is bound once and kept across peers, so the port stays the same
//! (and port 0 keeps the port the OS chose).

use super::endpoint::{Endpoint, HostPort};
use std::future::Future;
use std::io;
use std::net::SocketAddr;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream, UdpSocket};

/// A byte transport.
pub trait Transport: Send {
    /// Receives bytes into `buf` (one datagram for UDP). `Ok(0)` never happens: end of
    /// stream is an `UnexpectedEof` error.
    fn recv<'a>(
        &'a mut self,
        buf: &'a mut [u8],
    ) -> impl Future<Output = io::Result<usize>> + Send + 'a;

    /// Sends one frame. `Ok(false)` if there is nobody to send to yet (`udpin:` before
    /// the first datagram).
    fn send<'a>(
        &'a mut self,
        frame: &'a [u8],
    ) -> impl Future<Output = io::Result<bool>> + Send + 'a;

    /// Whether `recv` returns whole datagrams (a partial frame at the end is lost).
    fn is_datagram(&self) -> bool;
}

/// UDP: `udpin` replies to the most recent sender of an accepted frame (see
/// [`AnyTransport::adopt_sender`]), `udpout` sends to a fixed address (and accepts
/// datagrams from anyone, as MAVLink routers do).
#[derive(Debug)]
pub struct UdpTransport {
    socket: UdpSocket,
    peer: Option<SocketAddr>,
    learn_peer: bool,
    /// The sender of the last datagram received.
    last_from: Option<SocketAddr>,
}

impl UdpTransport {
    /// The local address (useful with port 0).
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }
}

impl Transport for UdpTransport {
    async fn recv(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let (n, from) = self.socket.recv_from(buf).await?;
        self.last_from = Some(from);
        Ok(n)
    }

    async fn send(&mut self, frame: &[u8]) -> io::Result<bool> {
        let Some(peer) = self.peer else {
            return Ok(false);
        };
        self.socket.send_to(frame, peer).await?;
        Ok(true)
    }

    fn is_datagram(&self) -> bool {
        true
    }
}

/// A byte stream (TCP or serial).
pub struct StreamTransport<S> {
    stream: S,
}

impl<S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send> Transport
    for StreamTransport<S>
{
    async fn recv(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = self.stream.read(buf).await?;
        if n == 0 {
            return Err(io::Error::new(
                io::ErrorKind::UnexpectedEof,
                "peer closed the connection",
            ));
        }
        Ok(n)
    }

    async fn send(&mut self, frame: &[u8]) -> io::Result<bool> {
        self.stream.write_all(frame).await?;
        Ok(true)
    }

    fn is_datagram(&self) -> bool {
        false
    }
}

/// Any of the drivers (static dispatch).
pub enum AnyTransport {
    /// UDP.
    Udp(UdpTransport),
    /// TCP.
    Tcp(StreamTransport<TcpStream>),
    /// Serial port.
    Serial(StreamTransport<tokio_serial::SerialStream>),
}

impl Transport for AnyTransport {
    async fn recv(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        match self {
            AnyTransport::Udp(t) => t.recv(buf).await,
            AnyTransport::Tcp(t) => t.recv(buf).await,
            AnyTransport::Serial(t) => t.recv(buf).await,
        }
    }

    async fn send(&mut self, frame: &[u8]) -> io::Result<bool> {
        match self {
            AnyTransport::Udp(t) => t.send(frame).await,
            AnyTransport::Tcp(t) => t.send(frame).await,
            AnyTransport::Serial(t) => t.send(frame).await,
        }
    }

    fn is_datagram(&self) -> bool {
        matches!(self, AnyTransport::Udp(_))
    }
}

impl AnyTransport {
    /// The last datagram held a frame the link accepted: `udpin` replies to its sender
    /// from now on (a datagram of junk, or of frames the link refused, cannot redirect
    /// them). Nothing to do for the other transports.
    pub fn adopt_sender(&mut self) {
        if let AnyTransport::Udp(u) = self {
            if u.learn_peer && u.last_from.is_some() {
                u.peer = u.last_from;
            }
        }
    }
}

async fn resolve(hp: &HostPort) -> io::Result<SocketAddr> {
    tokio::net::lookup_host(hp.to_socket_string())
        .await?
        .next()
        .ok_or_else(|| {
            io::Error::new(
                io::ErrorKind::NotFound,
                format!("`{hp}` resolves to no address"),
            )
        })
}

/// Opens (or re-opens) the transport of `endpoint`. `listener` keeps a `tcpin:` listener
/// across calls.
pub async fn open(
    endpoint: &Endpoint,
    listener: &mut Option<TcpListener>,
) -> io::Result<AnyTransport> {
    match endpoint {
        Endpoint::UdpIn(hp) => {
            let socket = UdpSocket::bind(resolve(hp).await?).await?;
            Ok(AnyTransport::Udp(UdpTransport {
                socket,
                peer: None,
                learn_peer: true,
                last_from: None,
            }))
        }
        Endpoint::UdpOut(hp) => {
            let dest = resolve(hp).await?;
            let local: SocketAddr = if dest.is_ipv4() {
                (std::net::Ipv4Addr::UNSPECIFIED, 0).into()
            } else {
                (std::net::Ipv6Addr::UNSPECIFIED, 0).into()
            };
            let socket = UdpSocket::bind(local).await?;
            Ok(AnyTransport::Udp(UdpTransport {
                socket,
                peer: Some(dest),
                learn_peer: false,
                last_from: None,
            }))
        }
        Endpoint::TcpOut(hp) => {
            let stream = TcpStream::connect(resolve(hp).await?).await?;
            stream.set_nodelay(true)?;
            Ok(AnyTransport::Tcp(StreamTransport { stream }))
        }
        Endpoint::TcpIn(hp) => {
            if listener.is_none() {
                *listener = Some(TcpListener::bind(resolve(hp).await?).await?);
            }
            let l = listener
                .as_ref()
                .ok_or_else(|| io::Error::other("no listener"))?;
            let (stream, from) = l.accept().await?;
            tracing::info!(%from, "tcpin: peer connected");
            stream.set_nodelay(true)?;
            Ok(AnyTransport::Tcp(StreamTransport { stream }))
        }
        Endpoint::Serial { device, baud } => {
            use tokio_serial::SerialPortBuilderExt;
            let port = tokio_serial::new(device, *baud)
                .open_native_async()
                .map_err(|e| io::Error::other(format!("serial {device}: {e}")))?;
            Ok(AnyTransport::Serial(StreamTransport { stream: port }))
        }
    }
}

/// The local address of a `udpin:`/`udpout:` transport or a `tcpin:` listener.
pub fn local_addr(t: Option<&AnyTransport>, listener: Option<&TcpListener>) -> Option<SocketAddr> {
    if let Some(l) = listener {
        return l.local_addr().ok();
    }
    match t? {
        AnyTransport::Udp(u) => u.local_addr().ok(),
        AnyTransport::Tcp(s) => s.stream.local_addr().ok(),
        AnyTransport::Serial(_) => None,
    }
}
