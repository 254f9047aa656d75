//! systemd service notification (`sd_notify(3)`), implemented directly: one datagram per
//! message to the unix socket named by `NOTIFY_SOCKET` (a path, or `@name` for the Linux
//! abstract namespace). `READY=1` once the daemon runs, `WATCHDOG=1` at half of
//! `WATCHDOG_USEC` (when `WATCHDOG_PID` is unset or ours), `STOPPING=1` on shutdown.
//! Without `NOTIFY_SOCKET` every call is a no-op.

use std::io;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::time::Duration;

/// Why the notification environment is unusable (logged; the daemon runs without it).
#[derive(Debug, thiserror::Error)]
pub enum NotifyError {
    /// `NOTIFY_SOCKET` is neither an absolute path nor `@abstract`.
    #[error("NOTIFY_SOCKET=`{0}` is neither an absolute path nor an @abstract name")]
    BadSocket(String),
    /// `WATCHDOG_USEC` is not a positive integer.
    #[error("WATCHDOG_USEC=`{0}` is not a positive integer")]
    BadWatchdog(String),
    /// Creating the socket failed.
    #[error("cannot create the notification socket")]
    Io(#[from] io::Error),
}

/// The service notifier.
#[derive(Debug)]
pub struct Notifier {
    target: Option<(UnixDatagram, SocketAddr)>,
    watchdog: Option<Duration>,
}

impl Notifier {
    /// A notifier that does nothing.
    pub fn disabled() -> Self {
        Self {
            target: None,
            watchdog: None,
        }
    }

    /// From the process environment (`NOTIFY_SOCKET`, `WATCHDOG_USEC`, `WATCHDOG_PID`).
    pub fn from_env() -> Result<Self, NotifyError> {
        let var = |k: &str| std::env::var(k).ok();
        Self::from_vars(
            var("NOTIFY_SOCKET").as_deref(),
            var("WATCHDOG_USEC").as_deref(),
            var("WATCHDOG_PID").as_deref(),
            std::process::id(),
        )
    }

    /// From explicit values (for tests): `pid` is this process's id.
    pub fn from_vars(
        notify_socket: Option<&str>,
        watchdog_usec: Option<&str>,
        watchdog_pid: Option<&str>,
        pid: u32,
    ) -> Result<Self, NotifyError> {
        let Some(path) = notify_socket.filter(|s| !s.is_empty()) else {
            return Ok(Self::disabled());
        };
        let addr = if let Some(name) = path.strip_prefix('@') {
            use std::os::linux::net::SocketAddrExt;
            SocketAddr::from_abstract_name(name.as_bytes())?
        } else if path.starts_with('/') {
            SocketAddr::from_pathname(path)?
        } else {
            return Err(NotifyError::BadSocket(path.to_string()));
        };
        let ours = watchdog_pid.is_none_or(|p| p.trim().parse::<u32>().ok() == Some(pid));
        let watchdog = match watchdog_usec {
            Some(v) if ours => {
                let us = v
                    .trim()
                    .parse::<u64>()
                    .ok()
                    .filter(|u| *u > 0)
                    .ok_or_else(|| NotifyError::BadWatchdog(v.to_string()))?;
                Some(Duration::from_micros(us / 2))
            }
            _ => None,
        };
        Ok(Self {
            target: Some((UnixDatagram::unbound()?, addr)),
            watchdog,
        })
    }

    /// Whether a notification socket is configured.
    pub fn enabled(&self) -> bool {
        self.target.is_some()
    }

    /// How often to send `WATCHDOG=1` (half the watchdog timeout), if a watchdog is set.
    pub fn watchdog_interval(&self) -> Option<Duration> {
        self.watchdog
    }

    /// Sends one notification (`KEY=VALUE` lines); Ok(false) when disabled.
    pub fn notify(&self, state: &str) -> io::Result<bool> {
        match &self.target {
            Some((sock, addr)) => sock.send_to_addr(state.as_bytes(), addr).map(|_| true),
            None => Ok(false),
        }
    }

    /// `READY=1` with a status line.
    pub fn ready(&self, status: &str) -> io::Result<bool> {
        self.notify(&format!("READY=1\nSTATUS={status}"))
    }

    /// `WATCHDOG=1`.
    pub fn watchdog(&self) -> io::Result<bool> {
        self.notify("WATCHDOG=1")
    }

    /// `STOPPING=1`.
    pub fn stopping(&self) -> io::Result<bool> {
        self.notify("STOPPING=1")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn recv(sock: &UnixDatagram) -> String {
        let mut buf = [0u8; 256];
        let n = sock.recv(&mut buf).unwrap();
        String::from_utf8(buf[..n].to_vec()).unwrap()
    }

    #[test]
    fn sends_the_exact_datagrams_to_a_path_socket() {
        let dir = std::env::temp_dir().join(format!("whiskerd-notify-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("notify.sock");
        let _ = std::fs::remove_file(&path);
        let server = UnixDatagram::bind(&path).unwrap();
        let n = Notifier::from_vars(path.to_str(), Some("3000000"), None, 42).unwrap();
        assert!(n.enabled());
        assert_eq!(n.watchdog_interval(), Some(Duration::from_millis(1500)));
        assert!(n.ready("estimating").unwrap());
        assert_eq!(recv(&server), "READY=1\nSTATUS=estimating");
        assert!(n.watchdog().unwrap());
        assert_eq!(recv(&server), "WATCHDOG=1");
        assert!(n.stopping().unwrap());
        assert_eq!(recv(&server), "STOPPING=1");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn abstract_socket() {
        use std::os::linux::net::SocketAddrExt;
        let name = format!("whiskerd-notify-test-{}", std::process::id());
        let addr = SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
        let server = UnixDatagram::bind_addr(&addr).unwrap();
        let n = Notifier::from_vars(Some(&format!("@{name}")), None, None, 1).unwrap();
        assert_eq!(n.watchdog_interval(), None);
        n.ready("x").unwrap();
        assert_eq!(recv(&server), "READY=1\nSTATUS=x");
    }

    #[test]
    fn environment_cases() {
        let n = Notifier::from_vars(None, Some("1000"), None, 1).unwrap();
        assert!(!n.enabled());
        assert!(!n.ready("x").unwrap());
        // The watchdog belongs to another process: none for us.
        let n = Notifier::from_vars(Some("/run/x.sock"), Some("1000000"), Some("7"), 8).unwrap();
        assert_eq!(n.watchdog_interval(), None);
        let n = Notifier::from_vars(Some("/run/x.sock"), Some("1000000"), Some("8"), 8).unwrap();
        assert_eq!(n.watchdog_interval(), Some(Duration::from_millis(500)));
        assert!(matches!(
            Notifier::from_vars(Some("relative.sock"), None, None, 1),
            Err(NotifyError::BadSocket(_))
        ));
        assert!(matches!(
            Notifier::from_vars(Some("/run/x.sock"), Some("0"), None, 1),
            Err(NotifyError::BadWatchdog(_))
        ));
        assert!(matches!(
            Notifier::from_vars(Some("/run/x.sock"), Some("soon"), None, 1),
            Err(NotifyError::BadWatchdog(_))
        ));
    }
}
