//! Link counters: lock-free, shared between the link task and its handle.

use super::inputs::RejectReason;
use std::sync::atomic::{AtomicU64, Ordering};

macro_rules! counters {
    ($($(#[$doc:meta])* $name:ident,)*) => {
        /// Live counters of one link (atomics, updated by the link task).
        #[derive(Debug, Default)]
        pub struct LinkCounters {
            $($(#[$doc])* pub $name: AtomicU64,)*
            /// Input messages rejected, per [`RejectReason`] (index = `RejectReason::index`).
            pub input_rejects: [AtomicU64; RejectReason::ALL.len()],
        }

        /// A copy of the counters at one instant.
        #[derive(Debug, Clone, Default, PartialEq, Eq)]
        pub struct CounterSnapshot {
            $($(#[$doc])* pub $name: u64,)*
            /// Input messages rejected, per [`RejectReason`].
            pub input_rejects: [u64; RejectReason::ALL.len()],
        }

        impl LinkCounters {
            /// Reads all counters.
            pub fn snapshot(&self) -> CounterSnapshot {
                CounterSnapshot {
                    $($name: self.$name.load(Ordering::Relaxed),)*
                    input_rejects: std::array::from_fn(|i| self.input_rejects[i].load(Ordering::Relaxed)),
                }
            }
        }
    };
}

counters! {
    /// Bytes received.
    rx_bytes,
    /// Frames with a valid checksum received (any source; signing rejections included).
    rx_frames,
    /// Bytes skipped between frames (noise, start-up).
    rx_junk_bytes,
    /// Frames with a bad checksum.
    rx_crc_errors,
    /// Frames with a message id the dialect does not know.
    rx_unknown_id,
    /// Frames cut short (end of datagram, lost connection).
    rx_truncated,
    /// Frames with a valid checksum whose payload did not parse.
    rx_bad_payload,
    /// Frames with unsupported MAVLink 2 incompatibility flags.
    rx_unsupported,
    /// Valid frames not from an accepted source (another system or component).
    rx_ignored_source,
    /// Unsigned (or MAVLink 1) frames dropped by a signed-only link.
    rx_unsigned,
    /// Signed frames dropped for a wrong signature (another key, or altered).
    rx_bad_signature,
    /// Signed frames dropped as replays: a timestamp not newer than its stream's last, or
    /// a new stream more than a minute behind the link's clock.
    rx_replayed,
    /// Received frames with the daemon's own component id (any system): dropped, never
    /// recorded (impersonation, a routing loop, or another vehicle's onboard computer).
    rx_own_component,
    /// Receive errors of the transport (UDP: counted and continued).
    rx_io_errors,
    /// Input events delivered.
    inputs,
    /// Fallback input messages superseded by the preferred one.
    inputs_superseded,
    /// Events dropped because the consumer's queue was full.
    events_dropped,
    /// Frames sent.
    tx_frames,
    /// Bytes sent.
    tx_bytes,
    /// Send errors.
    tx_errors,
    /// Outgoing messages dropped because the link's queue was full.
    tx_dropped_queue_full,
    /// Outgoing messages dropped before the system id was known.
    tx_dropped_no_identity,
    /// Outgoing messages dropped because no peer is known yet (`udpin:`).
    tx_dropped_no_peer,
    /// Re-opened connections after a loss (TCP, serial).
    reconnects,
    /// Failed attempts to open the transport.
    connect_failures,
    /// Autopilot clock resets (reboots) seen by the time alignment.
    clock_resets,
    /// Autopilot re-selections: another flight controller streamed inputs while the
    /// selected one sent none.
    autopilot_reselections,
    /// Requested streams that stopped while the autopilot's HEARTBEAT was heard (silent
    /// episodes of the stream watchdog, `streams` module).
    stream_stops,
    /// SET_MESSAGE_INTERVAL re-requests the stream watchdog sent.
    stream_rerequests,
    /// PARAM_REQUEST_READ sent (first requests and retries).
    param_requests,
    /// Autopilot parameters read.
    params_read,
    /// Autopilot parameters asked for and never answered.
    params_missing,
}

impl CounterSnapshot {
    /// Rejections for `reason`.
    pub fn rejects(&self, reason: RejectReason) -> u64 {
        self.input_rejects[reason.index()]
    }

    /// All receive-side frame errors.
    pub fn rx_errors(&self) -> u64 {
        self.rx_crc_errors
            + self.rx_unknown_id
            + self.rx_truncated
            + self.rx_bad_payload
            + self.rx_unsupported
    }

    /// All frames the signing check dropped.
    pub fn rx_signing_rejects(&self) -> u64 {
        self.rx_unsigned + self.rx_bad_signature + self.rx_replayed
    }
}

pub(crate) fn inc(c: &AtomicU64) {
    c.fetch_add(1, Ordering::Relaxed);
}

pub(crate) fn add(c: &AtomicU64, n: u64) {
    c.fetch_add(n, Ordering::Relaxed);
}
