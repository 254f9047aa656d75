//! Endpoints from connection strings, spelled as the `mavlink` crate spells them.
//!
//! | string                     | meaning                                                        |
//! |----------------------------|----------------------------------------------------------------|
//! | `udpin:HOST:PORT`          | bind a UDP socket on HOST:PORT, reply to the last sender       |
//! | `udpout:HOST:PORT`         | send UDP datagrams to HOST:PORT from an ephemeral local port   |
//! | `tcpin:HOST:PORT`          | listen on HOST:PORT, accept one peer at a time                 |
//! | `tcpout:HOST:PORT`         | connect to a TCP server at HOST:PORT                           |
//! | `serial:PORT:BAUD`         | a serial device, e.g. `serial:/dev/ttyACM0:921600`             |
//!
//! HOST is an IPv4 literal, a bracketed IPv6 literal (`[::1]`) or a DNS name. A listening
//! endpoint (`udpin`, `tcpin`) may use port 0 (the OS picks one, handy in tests); an
//! outgoing one (`udpout`, `tcpout`) may not.

use std::fmt;
use std::net::IpAddr;
use std::str::FromStr;

/// Lowest accepted serial baud rate [bit/s].
pub const MIN_BAUD: u32 = 50;
/// Highest accepted serial baud rate [bit/s] (USB CDC devices ignore the value anyway).
pub const MAX_BAUD: u32 = 12_000_000;

/// A connection-string parse error. Every variant names the offending input.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EndpointError {
    /// The string has no `scheme:` prefix or an unknown scheme.
    #[error("`{input}`: unknown connection type `{scheme}` (expected udpin, udpout, tcpin, tcpout or serial)")]
    UnknownScheme {
        /// The whole connection string.
        input: String,
        /// The scheme that was found.
        scheme: String,
    },
    /// The `HOST:PORT` part has no `:PORT`.
    #[error("`{input}`: missing `:PORT` after the host")]
    MissingPort {
        /// The whole connection string.
        input: String,
    },
    /// The port is not a number in 0..=65535, or 0 where a destination is required.
    #[error("`{input}`: bad port `{port}`: {reason}")]
    BadPort {
        /// The whole connection string.
        input: String,
        /// The port text.
        port: String,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// The host is empty or neither an IP literal nor a valid DNS name.
    #[error("`{input}`: bad host `{host}`: {reason}")]
    BadHost {
        /// The whole connection string.
        input: String,
        /// The host text.
        host: String,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// `serial:` without a device path.
    #[error("`{input}`: missing serial device (expected serial:PORT:BAUD)")]
    MissingDevice {
        /// The whole connection string.
        input: String,
    },
    /// The baud rate is missing, not a number or out of range.
    #[error("`{input}`: bad baud rate `{baud}`: {reason}")]
    BadBaud {
        /// The whole connection string.
        input: String,
        /// The baud text.
        baud: String,
        /// Why it is rejected.
        reason: &'static str,
    },
}

/// A network host: an IP literal or a DNS name (resolved when connecting).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Host {
    /// An IPv4 or IPv6 literal.
    Ip(IpAddr),
    /// A DNS name, validated for syntax only.
    Name(String),
}

impl fmt::Display for Host {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Host::Ip(IpAddr::V6(a)) => write!(f, "[{a}]"),
            Host::Ip(a) => write!(f, "{a}"),
            Host::Name(n) => f.write_str(n),
        }
    }
}

/// A host and port, `HOST:PORT`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct HostPort {
    /// The host.
    pub host: Host,
    /// The port (0 only for listening endpoints).
    pub port: u16,
}

impl fmt::Display for HostPort {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.host, self.port)
    }
}

impl HostPort {
    /// The string handed to `ToSocketAddrs` / tokio's `lookup_host`.
    pub fn to_socket_string(&self) -> String {
        self.to_string()
    }
}

/// A typed MAVLink endpoint.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Endpoint {
    /// Bind and listen for UDP datagrams; replies go to the most recent sender.
    UdpIn(HostPort),
    /// Send UDP datagrams to a fixed destination.
    UdpOut(HostPort),
    /// Listen for one TCP peer at a time.
    TcpIn(HostPort),
    /// Connect to a TCP server.
    TcpOut(HostPort),
    /// A serial device.
    Serial {
        /// Device path, e.g. `/dev/ttyACM0`.
        device: String,
        /// Baud rate [bit/s].
        baud: u32,
    },
}

impl Endpoint {
    /// Whether a lost connection is re-opened (TCP, serial). UDP is connectionless and
    /// never "reconnects": its socket stays bound for the life of the link.
    pub fn reconnects(&self) -> bool {
        matches!(
            self,
            Endpoint::TcpIn(_) | Endpoint::TcpOut(_) | Endpoint::Serial { .. }
        )
    }

    /// Whether the endpoint is a UDP one.
    pub fn is_udp(&self) -> bool {
        matches!(self, Endpoint::UdpIn(_) | Endpoint::UdpOut(_))
    }
}

impl fmt::Display for Endpoint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Endpoint::UdpIn(hp) => write!(f, "udpin:{hp}"),
            Endpoint::UdpOut(hp) => write!(f, "udpout:{hp}"),
            Endpoint::TcpIn(hp) => write!(f, "tcpin:{hp}"),
            Endpoint::TcpOut(hp) => write!(f, "tcpout:{hp}"),
            Endpoint::Serial { device, baud } => write!(f, "serial:{device}:{baud}"),
        }
    }
}

impl FromStr for Endpoint {
    type Err = EndpointError;

    fn from_str(input: &str) -> Result<Self, Self::Err> {
        let (scheme, rest) = match input.split_once(':') {
            Some((s, r)) => (s, r),
            None => (input, ""),
        };
        let listening = match scheme {
            "udpin" | "tcpin" => true,
            "udpout" | "tcpout" => false,
            "serial" => return parse_serial(input, rest),
            _ => {
                return Err(EndpointError::UnknownScheme {
                    input: input.to_string(),
                    scheme: scheme.to_string(),
                })
            }
        };
        let hp = parse_host_port(input, rest, listening)?;
        Ok(match scheme {
            "udpin" => Endpoint::UdpIn(hp),
            "udpout" => Endpoint::UdpOut(hp),
            "tcpin" => Endpoint::TcpIn(hp),
            _ => Endpoint::TcpOut(hp),
        })
    }
}

fn parse_serial(input: &str, rest: &str) -> Result<Endpoint, EndpointError> {
    let Some((device, baud)) = rest.rsplit_once(':') else {
        if rest.is_empty() {
            return Err(EndpointError::MissingDevice {
                input: input.to_string(),
            });
        }
        return Err(EndpointError::BadBaud {
            input: input.to_string(),
            baud: String::new(),
            reason: "missing (expected serial:PORT:BAUD)",
        });
    };
    if device.is_empty() {
        return Err(EndpointError::MissingDevice {
            input: input.to_string(),
        });
    }
    let bad = |reason| EndpointError::BadBaud {
        input: input.to_string(),
        baud: baud.to_string(),
        reason,
    };
    if baud.is_empty() {
        return Err(bad("missing"));
    }
    if !baud.bytes().all(|b| b.is_ascii_digit()) {
        return Err(bad("not a decimal number"));
    }
    let value: u32 = baud.parse().map_err(|_| bad("too large"))?;
    if !(MIN_BAUD..=MAX_BAUD).contains(&value) {
        return Err(bad("out of range 50..=12000000"));
    }
    Ok(Endpoint::Serial {
        device: device.to_string(),
        baud: value,
    })
}

fn parse_host_port(input: &str, rest: &str, listening: bool) -> Result<HostPort, EndpointError> {
    let bad_host = |host: &str, reason| EndpointError::BadHost {
        input: input.to_string(),
        host: host.to_string(),
        reason,
    };
    let (host_text, port_text) = if let Some(after) = rest.strip_prefix('[') {
        let Some((v6, tail)) = after.split_once(']') else {
            return Err(bad_host(rest, "unclosed `[` in IPv6 literal"));
        };
        let Some(port) = tail.strip_prefix(':') else {
            return Err(EndpointError::MissingPort {
                input: input.to_string(),
            });
        };
        let ip: std::net::Ipv6Addr = v6
            .parse()
            .map_err(|_| bad_host(v6, "not a valid IPv6 address"))?;
        (Host::Ip(IpAddr::V6(ip)), port)
    } else {
        let Some((h, p)) = rest.rsplit_once(':') else {
            return Err(EndpointError::MissingPort {
                input: input.to_string(),
            });
        };
        if h.contains(':') {
            return Err(bad_host(
                h,
                "IPv6 literals must be bracketed, e.g. [::1]:14550",
            ));
        }
        (parse_host(h).map_err(|reason| bad_host(h, reason))?, p)
    };
    let bad_port = |reason| EndpointError::BadPort {
        input: input.to_string(),
        port: port_text.to_string(),
        reason,
    };
    if port_text.is_empty() {
        return Err(bad_port("missing"));
    }
    if !port_text.bytes().all(|b| b.is_ascii_digit()) {
        return Err(bad_port("not a decimal number"));
    }
    let port: u16 = port_text
        .parse()
        .map_err(|_| bad_port("out of range 0..=65535"))?;
    if port == 0 && !listening {
        return Err(bad_port("0 is not a valid destination port"));
    }
    Ok(HostPort {
        host: host_text,
        port,
    })
}

fn parse_host(h: &str) -> Result<Host, &'static str> {
    if h.is_empty() {
        return Err("empty");
    }
    if let Ok(ip) = h.parse::<std::net::Ipv4Addr>() {
        return Ok(Host::Ip(IpAddr::V4(ip)));
    }
    // Looks numeric but did not parse as IPv4: a typo like 127.0.0.256 or 10.0.1.
    if h.bytes().all(|b| b.is_ascii_digit() || b == b'.') {
        return Err("not a valid IPv4 address");
    }
    if h.len() > 253 {
        return Err("DNS name longer than 253 characters");
    }
    for label in h.split('.') {
        if label.is_empty() {
            return Err("empty DNS label");
        }
        if label.len() > 63 {
            return Err("DNS label longer than 63 characters");
        }
        if !label
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-')
        {
            return Err("invalid character in DNS name");
        }
        if label.starts_with('-') || label.ends_with('-') {
            return Err("DNS label starts or ends with `-`");
        }
    }
    Ok(Host::Name(h.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::{Ipv4Addr, Ipv6Addr};

    fn hp(host: Host, port: u16) -> HostPort {
        HostPort { host, port }
    }
    fn v4(a: u8, b: u8, c: u8, d: u8) -> Host {
        Host::Ip(IpAddr::V4(Ipv4Addr::new(a, b, c, d)))
    }

    #[test]
    fn good_connection_strings() {
        let cases: Vec<(&str, Endpoint)> = vec![
            (
                "udpin:0.0.0.0:14550",
                Endpoint::UdpIn(hp(v4(0, 0, 0, 0), 14550)),
            ),
            (
                "udpin:127.0.0.1:0",
                Endpoint::UdpIn(hp(v4(127, 0, 0, 1), 0)),
            ),
            (
                "udpout:127.0.0.1:14550",
                Endpoint::UdpOut(hp(v4(127, 0, 0, 1), 14550)),
            ),
            (
                "udpout:[::1]:14551",
                Endpoint::UdpOut(hp(Host::Ip(IpAddr::V6(Ipv6Addr::LOCALHOST)), 14551)),
            ),
            (
                "tcpout:localhost:5760",
                Endpoint::TcpOut(hp(Host::Name("localhost".into()), 5760)),
            ),
            (
                "tcpout:fc-01.local:65535",
                Endpoint::TcpOut(hp(Host::Name("fc-01.local".into()), 65535)),
            ),
            (
                "tcpin:0.0.0.0:5760",
                Endpoint::TcpIn(hp(v4(0, 0, 0, 0), 5760)),
            ),
            (
                "serial:/dev/ttyACM0:921600",
                Endpoint::Serial {
                    device: "/dev/ttyACM0".into(),
                    baud: 921_600,
                },
            ),
            (
                "serial:COM3:57600",
                Endpoint::Serial {
                    device: "COM3".into(),
                    baud: 57_600,
                },
            ),
            (
                "serial:/dev/serial/by-id/usb-Holybro:ab:115200",
                Endpoint::Serial {
                    device: "/dev/serial/by-id/usb-Holybro:ab".into(),
                    baud: 115_200,
                },
            ),
        ];
        for (text, want) in cases {
            let got: Endpoint = text.parse().unwrap_or_else(|e| panic!("{text}: {e}"));
            assert_eq!(got, want, "{text}");
            // Display round-trips to the same string and the same endpoint.
            assert_eq!(got.to_string(), text, "{text}");
            assert_eq!(got.to_string().parse::<Endpoint>().unwrap(), want);
        }
    }

    #[test]
    fn bad_connection_strings() {
        use EndpointError as E;
        type Check = fn(&E) -> bool;
        let cases: Vec<(&str, Check)> = vec![
            ("", |e| matches!(e, E::UnknownScheme { .. })),
            (
                "udp:127.0.0.1:14550",
                |e| matches!(e, E::UnknownScheme { scheme, .. } if scheme == "udp"),
            ),
            ("UDPIN:0.0.0.0:14550", |e| {
                matches!(e, E::UnknownScheme { .. })
            }),
            ("/dev/ttyUSB0", |e| matches!(e, E::UnknownScheme { .. })),
            ("udpin:0.0.0.0", |e| matches!(e, E::MissingPort { .. })),
            ("udpout:127.0.0.1:", |e| {
                matches!(
                    e,
                    E::BadPort {
                        reason: "missing",
                        ..
                    }
                )
            }),
            (
                "udpout:127.0.0.1:0",
                |e| matches!(e, E::BadPort { port, .. } if port == "0"),
            ),
            ("tcpout:127.0.0.1:0", |e| matches!(e, E::BadPort { .. })),
            ("udpin:0.0.0.0:65536", |e| {
                matches!(
                    e,
                    E::BadPort {
                        reason: "out of range 0..=65535",
                        ..
                    }
                )
            }),
            ("udpin:0.0.0.0:99999999999", |e| {
                matches!(e, E::BadPort { .. })
            }),
            ("udpin:0.0.0.0:-1", |e| {
                matches!(
                    e,
                    E::BadPort {
                        reason: "not a decimal number",
                        ..
                    }
                )
            }),
            ("udpin:0.0.0.0:14550x", |e| matches!(e, E::BadPort { .. })),
            ("udpin:0.0.0.0: 14550", |e| matches!(e, E::BadPort { .. })),
            ("udpout::14550", |e| {
                matches!(
                    e,
                    E::BadHost {
                        reason: "empty",
                        ..
                    }
                )
            }),
            ("udpout:127.0.0.256:14550", |e| {
                matches!(
                    e,
                    E::BadHost {
                        reason: "not a valid IPv4 address",
                        ..
                    }
                )
            }),
            ("udpout:10.0.1:14550", |e| matches!(e, E::BadHost { .. })),
            ("tcpout:bad_host:5760", |e| {
                matches!(
                    e,
                    E::BadHost {
                        reason: "invalid character in DNS name",
                        ..
                    }
                )
            }),
            ("tcpout:-lead.example:5760", |e| {
                matches!(e, E::BadHost { .. })
            }),
            ("tcpout:a..b:5760", |e| {
                matches!(
                    e,
                    E::BadHost {
                        reason: "empty DNS label",
                        ..
                    }
                )
            }),
            ("udpout:::1:14550", |e| matches!(e, E::BadHost { .. })),
            ("udpout:[::1:14550", |e| matches!(e, E::BadHost { .. })),
            ("udpout:[::g]:14550", |e| {
                matches!(
                    e,
                    E::BadHost {
                        reason: "not a valid IPv6 address",
                        ..
                    }
                )
            }),
            ("udpout:[::1]", |e| matches!(e, E::MissingPort { .. })),
            ("serial:", |e| matches!(e, E::MissingDevice { .. })),
            ("serial::57600", |e| matches!(e, E::MissingDevice { .. })),
            ("serial:/dev/ttyUSB0", |e| matches!(e, E::BadBaud { .. })),
            ("serial:/dev/ttyUSB0:", |e| {
                matches!(
                    e,
                    E::BadBaud {
                        reason: "missing",
                        ..
                    }
                )
            }),
            ("serial:/dev/ttyUSB0:fast", |e| {
                matches!(
                    e,
                    E::BadBaud {
                        reason: "not a decimal number",
                        ..
                    }
                )
            }),
            ("serial:/dev/ttyUSB0:0", |e| matches!(e, E::BadBaud { .. })),
            ("serial:/dev/ttyUSB0:-57600", |e| {
                matches!(e, E::BadBaud { .. })
            }),
            ("serial:/dev/ttyUSB0:99999999999", |e| {
                matches!(
                    e,
                    E::BadBaud {
                        reason: "too large",
                        ..
                    }
                )
            }),
            ("serial:/dev/ttyUSB0:20000000", |e| {
                matches!(e, E::BadBaud { .. })
            }),
        ];
        for (text, check) in cases {
            match text.parse::<Endpoint>() {
                Ok(ep) => panic!("{text:?} parsed as {ep:?}"),
                Err(e) => {
                    assert!(check(&e), "{text:?}: unexpected error {e:?}");
                    // Messages quote the input so the user sees what was wrong.
                    assert!(e.to_string().contains(&format!("`{text}`")), "{e}");
                }
            }
        }
    }

    #[test]
    fn reconnect_policy_by_transport() {
        let table = [
            ("udpin:0.0.0.0:14550", false),
            ("udpout:127.0.0.1:14550", false),
            ("tcpin:0.0.0.0:5760", true),
            ("tcpout:127.0.0.1:5760", true),
            ("serial:/dev/ttyS0:57600", true),
        ];
        for (text, reconnects) in table {
            let ep: Endpoint = text.parse().unwrap();
            assert_eq!(ep.reconnects(), reconnects, "{text}");
            assert_eq!(ep.is_udp(), !reconnects, "{text}");
        }
    }
}
