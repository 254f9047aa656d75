//! MAVLink 2 message signing (the MAVLink signing specification, "Message Signing" of the
//! MAVLink developer guide): the secret key from a file, signatures on what a link sends,
//! and the check of what it receives.
//!
//! A signed frame carries 13 more bytes after its checksum: the sender's link id, a 48-bit
//! timestamp (10 µs ticks since 2015-01-01 UTC) and the first 6 bytes of SHA-256 over the
//! key, the frame from its start byte to its checksum, the link id and the timestamp.
//!
//! Rules on receive (the specification's, as the MAVLink C library and pymavlink apply
//! them), each refusal told apart so that it is counted ([`super::LinkCounters`]):
//! - a signed-only link drops every unsigned frame, MAVLink 1 included ([`Verdict::Unsigned`]);
//!   a link that accepts unsigned frames still checks the signed ones;
//! - the signature must be right under the key ([`Verdict::BadSignature`]: another key, or
//!   altered bytes);
//! - its timestamp must be newer than the last one accepted on its stream (link id, system,
//!   component) ([`Verdict::Replayed`]); the first frame of a stream may be at most one
//!   minute behind the link's clock ([`Verdict::Stale`]), the latest of the wall clock and
//!   every timestamp sent or accepted.
//!
//! The signed part is serialised by `mavlink_core` (signed flag, checksum); the hash and
//! the timestamp rules are here, with the clock passed in so that tests are exact.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use mavlink_core::consts::v2::{IFLAG_SIGNED, SIGNATURE_SIZE, SIGNATURE_VALUE_SIZE};
use mavlink_core::{MAVLinkV2MessageRaw, MavHeader, Message};

use super::framing::STX_V2;

/// MAVLink 2 header length, start byte included [bytes].
const V2_HEADER_LEN: usize = 10;

/// Length of a MAVLink signing key [bytes].
pub const KEY_LEN: usize = 32;
/// Largest key file read [bytes] (64 hex digits, a line end and some slack).
const MAX_KEY_FILE: u64 = 256;

/// A 32-byte MAVLink signing key. Its `Debug` output does not show the key.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey([u8; KEY_LEN]);

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SigningKey(..)")
    }
}

/// Why a key file was refused.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    /// Cannot be read (missing, not a regular file, too large).
    #[error("cannot read the signing key file {}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Group or others may read or write it.
    #[error(
        "the signing key file {} is open to group or others (mode {mode:03o}): `chmod 600` it",
        path.display()
    )]
    Permissions {
        /// The file.
        path: PathBuf,
        /// Its permission bits.
        mode: u32,
    },
    /// Not one key: neither 32 bytes nor 64 hex digits.
    #[error(
        "the signing key file {} holds {len} bytes: expected the 32-byte key, raw or as 64 hex digits",
        path.display()
    )]
    WrongSize {
        /// The file.
        path: PathBuf,
        /// Its length [bytes].
        len: usize,
    },
    /// The all-zero key (SETUP_SIGNING's "disable signing").
    #[error("the signing key file {} holds the all-zero key, which disables signing", path.display())]
    ZeroKey {
        /// The file.
        path: PathBuf,
    },
}

impl SigningKey {
    /// A key from its bytes.
    pub fn from_bytes(key: [u8; KEY_LEN]) -> Self {
        Self(key)
    }

    /// The key's bytes.
    pub fn bytes(&self) -> &[u8; KEY_LEN] {
        &self.0
    }

    /// Reads the key from `path`: exactly 32 bytes, or 64 hex digits (one line, as
    /// `sha256sum` prints the key MAVProxy and Mission Planner derive from a passphrase).
    /// The file must be a regular file that neither group nor others may access.
    pub fn load(path: &Path) -> Result<Self, KeyError> {
        let io = |source| KeyError::Io {
            path: path.to_path_buf(),
            source,
        };
        crate::input_file::check_regular(path).map_err(io)?;
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(path).map_err(io)?.permissions().mode() & 0o777;
            if mode & 0o077 != 0 {
                return Err(KeyError::Permissions {
                    path: path.to_path_buf(),
                    mode,
                });
            }
        }
        let bytes = crate::input_file::read(path, MAX_KEY_FILE).map_err(io)?;
        let key = parse_key(&bytes).ok_or(KeyError::WrongSize {
            path: path.to_path_buf(),
            len: bytes.len(),
        })?;
        if key == [0; KEY_LEN] {
            return Err(KeyError::ZeroKey {
                path: path.to_path_buf(),
            });
        }
        Ok(Self(key))
    }
}

/// 32 raw bytes, or 64 hex digits with an optional line end.
fn parse_key(bytes: &[u8]) -> Option<[u8; KEY_LEN]> {
    if bytes.len() == KEY_LEN {
        return bytes.try_into().ok();
    }
    let text = bytes
        .strip_suffix(b"\n")
        .map(|b| b.strip_suffix(b"\r").unwrap_or(b))
        .unwrap_or(bytes);
    if text.len() != 2 * KEY_LEN {
        return None;
    }
    let digit = |c: u8| (c as char).to_digit(16).map(|d| d as u8);
    let mut key = [0u8; KEY_LEN];
    for (k, pair) in key.iter_mut().zip(text.chunks_exact(2)) {
        *k = digit(pair[0])? << 4 | digit(pair[1])?;
    }
    Some(key)
}

/// The MAVLink signing clock: 10 µs ticks since 2015-01-01 00:00 UTC.
pub const EPOCH_2015_UNIX_US: u64 = 1_420_070_400_000_000;
/// How far behind the link's clock the first frame of a stream may be [ticks] (one minute).
pub const NEW_STREAM_WINDOW: u64 = 60 * 100_000;
/// Streams (link id, system, component) remembered per link; past this the one heard
/// longest ago is forgotten (only frames signed with the key create streams).
pub const MAX_STREAMS: usize = 256;

/// The wall clock in signing ticks (0 before 2015: a clock that is not set).
pub fn ticks_now() -> u64 {
    crate::record::now_us().saturating_sub(EPOCH_2015_UNIX_US) / 10
}

/// What the signing check says about one received frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Signed and verified, or unsigned on a link that accepts unsigned frames.
    Accepted,
    /// Unsigned (or MAVLink 1) on a signed-only link.
    Unsigned,
    /// Signed, but the signature is wrong (another key, or altered bytes).
    BadSignature,
    /// Signed with the key, but its timestamp is not newer than the last one accepted on
    /// its stream: a replay.
    Replayed,
    /// Signed with the key, the first frame of its stream, but more than a minute behind
    /// the link's clock: a replay of an old session (or a sender whose clock is behind).
    Stale,
}

impl Verdict {
    /// Whether the frame goes on.
    pub fn accepted(self) -> bool {
        self == Verdict::Accepted
    }
}

/// How a link signs, as configured.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SigningSetup {
    /// The key.
    pub key: SigningKey,
    /// The link id put in the signatures this link sends.
    pub link_id: u8,
    /// Drop every unsigned frame received.
    pub signed_only: bool,
}

/// Signing on one link: signs what it sends, checks what it receives (the specification's
/// timestamp rules, with the link's own clock).
pub struct LinkSigning {
    key: SigningKey,
    link_id: u8,
    signed_only: bool,
    /// The link's clock [ticks]: the latest of the wall clock, the last timestamp sent + 1
    /// and every timestamp accepted.
    clock: u64,
    /// Last accepted timestamp of each stream (link id, system, component).
    streams: HashMap<(u8, u8, u8), u64>,
}

impl std::fmt::Debug for LinkSigning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LinkSigning")
            .field("link_id", &self.link_id)
            .field("signed_only", &self.signed_only)
            .field("streams", &self.streams.len())
            .finish_non_exhaustive()
    }
}

impl LinkSigning {
    /// Signing with `setup`'s key: every frame sent is signed with its link id.
    pub fn new(setup: &SigningSetup) -> Self {
        Self {
            key: setup.key.clone(),
            link_id: setup.link_id,
            signed_only: setup.signed_only,
            clock: 0,
            streams: HashMap::new(),
        }
    }

    /// Whether unsigned frames are dropped.
    pub fn signed_only(&self) -> bool {
        self.signed_only
    }

    /// Checks one whole frame as the framer returned it (CRC already verified), now.
    pub fn check(&mut self, frame: &[u8]) -> Verdict {
        self.check_at(frame, ticks_now())
    }

    /// Checks one frame with the wall clock at `now` [ticks]. An accepted signed frame
    /// advances its stream's timestamp and the link's clock; a refused one changes nothing.
    pub fn check_at(&mut self, frame: &[u8], now: u64) -> Verdict {
        let signed = frame.len() > 2 && frame[0] == STX_V2 && frame[2] & IFLAG_SIGNED != 0;
        if !signed {
            return if self.signed_only {
                Verdict::Unsigned
            } else {
                Verdict::Accepted
            };
        }
        let Some(sig) = Signature::of(frame) else {
            return Verdict::BadSignature;
        };
        if signature(&self.key, &frame[..sig.start], sig.link_id, sig.timestamp) != sig.value {
            return Verdict::BadSignature;
        }
        self.clock = self.clock.max(now);
        let stream = (sig.link_id, frame[5], frame[6]);
        match self.streams.get(&stream) {
            Some(&last) if sig.timestamp <= last => return Verdict::Replayed,
            Some(_) => {}
            None if sig.timestamp + NEW_STREAM_WINDOW < self.clock => return Verdict::Stale,
            None => {
                if self.streams.len() >= MAX_STREAMS {
                    if let Some(oldest) = self
                        .streams
                        .iter()
                        .min_by_key(|(_, t)| **t)
                        .map(|(k, _)| *k)
                    {
                        self.streams.remove(&oldest);
                    }
                }
            }
        }
        self.streams.insert(stream, sig.timestamp);
        self.clock = self.clock.max(sig.timestamp);
        Verdict::Accepted
    }

    /// `msg` as a signed MAVLink 2 frame, now.
    pub fn encode<M: Message>(&mut self, header: MavHeader, msg: &M) -> Vec<u8> {
        self.encode_at(header, msg, ticks_now())
    }

    /// `msg` as a signed frame with the wall clock at `now` [ticks]: its timestamp is the
    /// link's clock, which then moves one tick on (every frame's timestamp is newer than
    /// the previous one's, even within one tick of the wall clock).
    pub fn encode_at<M: Message>(&mut self, header: MavHeader, msg: &M, now: u64) -> Vec<u8> {
        self.clock = self.clock.max(now);
        let ts = self.clock;
        self.clock += 1;
        encode_signed(&self.key, self.link_id, ts, header, msg)
    }
}

/// The signature block of a signed MAVLink 2 frame.
struct Signature {
    /// Where it starts (the length of the signed part).
    start: usize,
    link_id: u8,
    timestamp: u64,
    value: [u8; SIGNATURE_VALUE_SIZE],
}

impl Signature {
    /// The signature block of a signed MAVLink 2 frame (`None`: the frame is too short
    /// for the length it claims).
    fn of(frame: &[u8]) -> Option<Self> {
        let start = V2_HEADER_LEN + usize::from(frame[1]) + 2;
        let b = frame.get(start..start + SIGNATURE_SIZE)?;
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&b[1..7]);
        Some(Self {
            start,
            link_id: b[0],
            timestamp: u64::from_le_bytes(ts),
            value: b[7..13].try_into().ok()?,
        })
    }
}

/// The 48-bit signature of the signed part of a frame (start byte to checksum) with its
/// link id and timestamp: the first 6 bytes of SHA-256(key, frame, link id, timestamp).
fn signature(
    key: &SigningKey,
    signed_part: &[u8],
    link_id: u8,
    timestamp: u64,
) -> [u8; SIGNATURE_VALUE_SIZE] {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    h.update(key.bytes());
    h.update(signed_part);
    h.update([link_id]);
    h.update(&timestamp.to_le_bytes()[..6]);
    let mut out = [0u8; SIGNATURE_VALUE_SIZE];
    out.copy_from_slice(&h.finalize()[..SIGNATURE_VALUE_SIZE]);
    out
}

/// `msg` as a MAVLink 2 frame signed with `key`, `link_id` and `timestamp` [ticks].
pub fn encode_signed<M: Message>(
    key: &SigningKey,
    link_id: u8,
    timestamp: u64,
    header: MavHeader,
    msg: &M,
) -> Vec<u8> {
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message_for_signing(header, msg);
    let mut frame = raw.raw_bytes().to_vec();
    let start = frame.len() - SIGNATURE_SIZE;
    frame[start] = link_id;
    frame[start + 1..start + 7].copy_from_slice(&timestamp.to_le_bytes()[..6]);
    let sig = signature(key, &frame[..start], link_id, timestamp);
    frame[start + 7..].copy_from_slice(&sig);
    frame
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dialect::{self as d, MavMessage};
    use crate::link::framing::{encode_v2, Decoded, FrameDecoder};

    fn key(b: u8) -> SigningKey {
        SigningKey::from_bytes([b; KEY_LEN])
    }

    fn signing(k: u8, link_id: u8, signed_only: bool) -> LinkSigning {
        LinkSigning::new(&SigningSetup {
            key: key(k),
            link_id,
            signed_only,
        })
    }

    fn hb() -> MavMessage {
        MavMessage::HEARTBEAT(d::HEARTBEAT_DATA {
            mavtype: d::MavType::MAV_TYPE_QUADROTOR,
            autopilot: d::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            ..Default::default()
        })
    }

    fn header(seq: u8) -> MavHeader {
        MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: seq,
        }
    }

    fn hex(s: &str) -> Vec<u8> {
        (0..s.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
            .collect()
    }

    /// The daemon's HEARTBEAT, system 1, component 191, sequence 5.
    fn daemon_heartbeat() -> (MavHeader, MavMessage) {
        let h = MavHeader {
            system_id: 1,
            component_id: 191,
            sequence: 5,
        };
        let m = MavMessage::HEARTBEAT(d::HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: d::MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: d::MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: d::MavModeFlag::empty(),
            system_status: d::MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        (h, m)
    }

    /// pymavlink's signing of that HEARTBEAT with the key 01 02 … 20, link id 3, at
    /// timestamp 0x0123456789ab and the next tick (`MAVLink.signing` with `sign_outgoing`).
    const PYMAVLINK_FRAMES: [&str; 2] = [
        "fd0901000501bf0000000000000012080004033b9803ab8967452301bd60c9f5c9e6",
        "fd0901000501bf0000000000000012080004033b9803ac89674523010ae7bbab4cf8",
    ];
    const PY_TS: u64 = 0x0123_4567_89ab;

    fn py_key() -> SigningKey {
        SigningKey::from_bytes(std::array::from_fn(|i| i as u8 + 1))
    }

    #[test]
    fn signed_frames_are_byte_exact_with_pymavlink() {
        let (h, m) = daemon_heartbeat();
        let mut tx = LinkSigning::new(&SigningSetup {
            key: py_key(),
            link_id: 3,
            signed_only: true,
        });
        // Two frames within one tick of the wall clock: the second one's timestamp is the
        // next tick.
        let f1 = tx.encode_at(h, &m, PY_TS);
        let f2 = tx.encode_at(h, &m, PY_TS);
        assert_eq!(f1, hex(PYMAVLINK_FRAMES[0]));
        assert_eq!(f2, hex(PYMAVLINK_FRAMES[1]));
        assert_eq!(
            encode_signed(&py_key(), 3, PY_TS, h, &m),
            hex(PYMAVLINK_FRAMES[0])
        );
        // Same frame as the unsigned one, with the signed flag (and so another checksum),
        // then link id, timestamp, signature.
        let plain = encode_v2(h, &m);
        assert_eq!(f1.len(), plain.len() + SIGNATURE_SIZE);
        assert_eq!(f1[2], IFLAG_SIGNED);
        assert_eq!(f1[3..plain.len() - 2], plain[3..plain.len() - 2]);
        // The framer takes it whole; a receiver with the key accepts both, in order.
        let mut dec = FrameDecoder::new();
        dec.push(&f1);
        let Some(Decoded::Frame(got)) = dec.next_frame::<MavMessage>() else {
            panic!("signed frame not framed")
        };
        assert_eq!(got.raw, f1);
        assert_eq!(got.msg, m);
        let mut rx = signing(0, 0, true);
        rx.key = py_key();
        assert_eq!(rx.check_at(&f1, PY_TS), Verdict::Accepted);
        assert_eq!(rx.check_at(&f2, PY_TS), Verdict::Accepted);
        // Now, on the wall clock: the timestamp is within a second of it.
        let f = tx.encode(h, &m);
        let n = f.len();
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&f[n - 12..n - 6]);
        let ts = u64::from_le_bytes(ts);
        assert!(
            ts.abs_diff(ticks_now()) < 100_000,
            "{ts} vs {}",
            ticks_now()
        );
    }

    #[test]
    fn every_altered_bit_is_refused() {
        let frame = hex(PYMAVLINK_FRAMES[0]);
        let mut refused = [0usize; 5];
        for byte in 0..frame.len() {
            for bit in 0..8 {
                let mut rx = signing(0, 0, true);
                rx.key = py_key();
                let mut t = frame.clone();
                t[byte] ^= 1 << bit;
                let v = rx.check_at(&t, PY_TS);
                assert_ne!(v, Verdict::Accepted, "byte {byte} bit {bit}");
                refused[v as usize] += 1;
                // Altered payload, checksum and signature bytes are wrong signatures.
                if byte >= 10 {
                    assert_eq!(v, Verdict::BadSignature, "byte {byte} bit {bit}");
                }
            }
        }
        // 272 altered frames: a wrong start byte makes eight unsigned, the signed flag
        // cleared one more; everything else is a wrong signature.
        assert_eq!(refused, [0, 9, 263, 0, 0]);
        // Another key, and the unaltered frame.
        assert_eq!(
            signing(7, 0, true).check_at(&frame, PY_TS),
            Verdict::BadSignature
        );
        let mut rx = signing(0, 0, true);
        rx.key = py_key();
        assert_eq!(rx.check_at(&frame, PY_TS), Verdict::Accepted);
        // A frame that claims more payload than it has.
        assert_eq!(
            rx.check_at(&frame[..frame.len() - 1], PY_TS),
            Verdict::BadSignature
        );
    }

    #[test]
    fn unsigned_frames_only_where_allowed() {
        let mut rx = signing(7, 0, true);
        let mut lax = signing(7, 0, false);
        let v2 = encode_v2(header(0), &hb());
        let mut v1 = Vec::new();
        mavlink_core::write_v1_msg(&mut v1, header(0), &hb()).unwrap();
        for f in [&v2, &v1] {
            assert_eq!(rx.check_at(f, 0), Verdict::Unsigned);
            assert_eq!(lax.check_at(f, 0), Verdict::Accepted);
        }
        // A link that accepts unsigned frames still refuses wrong signatures and replays.
        let t0 = 400_000_000_000;
        let bad = encode_signed(&key(8), 1, t0, header(0), &hb());
        assert_eq!(lax.check_at(&bad, t0), Verdict::BadSignature);
        let good = encode_signed(&key(7), 1, t0, header(0), &hb());
        assert_eq!(lax.check_at(&good, t0), Verdict::Accepted);
        assert_eq!(lax.check_at(&good, t0), Verdict::Replayed);
    }

    #[test]
    fn replays_and_stale_streams() {
        let t0: u64 = 400_000_000_000; // 2027-09
        let k = key(7);
        let at = |link, sys: u32, ts| {
            let h = MavHeader {
                system_id: sys,
                component_id: 1,
                sequence: 0,
            };
            encode_signed(&k, link, ts, h, &hb())
        };
        let mut rx = signing(7, 0, true);
        assert_eq!(rx.check_at(&at(1, 1, t0), t0), Verdict::Accepted);
        // The same bytes again, and an older or equal timestamp of the stream: replays.
        assert_eq!(rx.check_at(&at(1, 1, t0), t0), Verdict::Replayed);
        assert_eq!(rx.check_at(&at(1, 1, t0 - 1), t0), Verdict::Replayed);
        assert_eq!(rx.check_at(&at(1, 1, t0 + 1), t0), Verdict::Accepted);
        assert_eq!(rx.check_at(&at(1, 1, t0), t0 + 10), Verdict::Replayed);
        // Another link id or system is another stream, with the one-minute rule: 59.99 s
        // behind the clock is accepted, 60.01 s behind is stale.
        assert_eq!(
            rx.check_at(&at(2, 1, t0 + 1 - NEW_STREAM_WINDOW + 1000), t0 + 1),
            Verdict::Accepted
        );
        assert_eq!(
            rx.check_at(&at(1, 2, t0 + 1 - NEW_STREAM_WINDOW - 1000), t0 + 1),
            Verdict::Stale
        );
        // A refused frame opened no stream: an older frame of system 2 is still stale, a
        // current one is accepted.
        assert_eq!(
            rx.check_at(&at(1, 2, t0 - NEW_STREAM_WINDOW - 2000), t0 + 1),
            Verdict::Stale
        );
        assert_eq!(rx.check_at(&at(1, 2, t0), t0 + 1), Verdict::Accepted);
        // The clock follows accepted timestamps: a sender 10 minutes ahead moves it, and a
        // new stream on the wall clock is then stale; what the link sends is newer still.
        let ahead = t0 + 10 * NEW_STREAM_WINDOW;
        assert_eq!(rx.check_at(&at(1, 3, ahead), t0 + 2), Verdict::Accepted);
        assert_eq!(rx.check_at(&at(1, 4, t0 + 2), t0 + 2), Verdict::Stale);
        let sent = rx.encode_at(header(0), &hb(), t0 + 3);
        let n = sent.len();
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&sent[n - 12..n - 6]);
        assert_eq!(u64::from_le_bytes(ts), ahead);
        // The wall clock going back never makes a timestamp repeat.
        let mut tx = signing(7, 1, true);
        let mut rx = signing(7, 0, true);
        for now in [t0, t0 - 5, t0 - 5, t0 + 1, t0] {
            assert_eq!(
                rx.check_at(&tx.encode_at(header(0), &hb(), now), t0),
                Verdict::Accepted
            );
        }
    }

    #[test]
    fn streams_are_bounded() {
        let t0: u64 = 400_000_000_000;
        let k = key(7);
        let mut rx = signing(7, 0, true);
        // MAX_STREAMS + 1 streams: the first one heard is forgotten (and its next frame
        // opens it again), the others keep their timestamps.
        for i in 0..=MAX_STREAMS {
            let h = MavHeader {
                system_id: (i / 200) as u32 + 1,
                component_id: (i % 200) as u8,
                sequence: 0,
            };
            let f = encode_signed(&k, 0, t0 + i as u64, h, &hb());
            assert_eq!(rx.check_at(&f, t0), Verdict::Accepted);
        }
        assert_eq!(rx.streams.len(), MAX_STREAMS);
        let h = |comp| MavHeader {
            system_id: 1,
            component_id: comp,
            sequence: 0,
        };
        assert_eq!(
            rx.check_at(&encode_signed(&k, 0, t0, h(0), &hb()), t0),
            Verdict::Accepted
        );
        assert_eq!(
            rx.check_at(&encode_signed(&k, 0, t0 + 5, h(5), &hb()), t0),
            Verdict::Replayed
        );
    }

    #[test]
    fn key_files() {
        use std::os::unix::fs::PermissionsExt;
        let dir = std::env::temp_dir().join(format!("whiskerd-key-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let write = |name: &str, bytes: &[u8], mode: u32| {
            let p = dir.join(name);
            std::fs::write(&p, bytes).unwrap();
            std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode)).unwrap();
            p
        };
        let raw: Vec<u8> = (1..=32).collect();
        let want = SigningKey::from_bytes(raw.clone().try_into().unwrap());
        assert_eq!(SigningKey::load(&write("raw", &raw, 0o600)).unwrap(), want);
        let hex: String = raw.iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(
            SigningKey::load(&write("hex", format!("{hex}\n").as_bytes(), 0o400)).unwrap(),
            want
        );
        assert_eq!(
            SigningKey::load(&write("HEX", hex.to_uppercase().as_bytes(), 0o600)).unwrap(),
            want
        );
        for mode in [0o640, 0o604, 0o620, 0o644, 0o666] {
            let e = SigningKey::load(&write("open", &raw, mode)).unwrap_err();
            assert!(
                matches!(e, KeyError::Permissions { mode: m, .. } if m == mode),
                "{mode:o}: {e}"
            );
        }
        for (name, bytes) in [
            ("short", &raw[..31]),
            ("long", &[raw.as_slice(), &[0]].concat()[..]),
            ("hex63", &hex.as_bytes()[..63]),
            ("empty", &[][..]),
        ] {
            let e = SigningKey::load(&write(name, bytes, 0o600)).unwrap_err();
            assert!(matches!(e, KeyError::WrongSize { .. }), "{name}: {e}");
        }
        let e = SigningKey::load(&write("nothex", "g".repeat(64).as_bytes(), 0o600)).unwrap_err();
        assert!(matches!(e, KeyError::WrongSize { len: 64, .. }), "{e}");
        let e = SigningKey::load(&write("zero", &[0; 32], 0o600)).unwrap_err();
        assert!(matches!(e, KeyError::ZeroKey { .. }), "{e}");
        let e = SigningKey::load(&dir.join("missing")).unwrap_err();
        assert!(matches!(e, KeyError::Io { .. }), "{e}");
        let e = SigningKey::load(Path::new("/dev/zero")).unwrap_err();
        assert!(matches!(e, KeyError::Io { .. }), "{e}");
        assert_eq!(format!("{want:?}"), "SigningKey(..)");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
