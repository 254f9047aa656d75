//! MAVLink 1/2 framing with counted errors.
//!
//! The `mavlink` crate's connection readers silently drop CRC-invalid candidates (and its
//! UDP reader retries every error), so nothing could be counted through them. This
//! decoder does the framing itself (resynchronising byte by byte on a bad frame, as the
//! protocol intends) and uses the crate for what it is good at: the dialect's CRC_EXTRA
//! table and payload parsing (`Message::parse`), and `write_v2_msg` for encoding.
//!
//! Error kinds, each counted by the caller:
//! - [`FrameError::Crc`]: checksum mismatch (corruption, or a foreign dialect's message
//!   with the same id): the start byte is skipped and the scan resumes right after it,
//!   so a good frame following a corrupt one is still found.
//! - [`FrameError::UnknownId`]: the id is not in the project dialect: the frame is skipped
//!   whole when its claimed end lines up with the next start byte or the end of data
//!   (a well-formed foreign message), else only its start byte (garbage).
//! - [`FrameError::Truncated`]: a datagram ended inside a frame.
//! - [`FrameError::BadPayload`]: CRC fine but the payload does not parse (e.g. an enum
//!   value the dialect does not know).
//! - [`FrameError::Unsupported`]: MAVLink 2 incompatibility flags other than signing.

use mavlink_core::{MavHeader, MavlinkVersion, Message};

/// MAVLink 1 start byte.
pub const STX_V1: u8 = 0xFE;
/// MAVLink 2 start byte.
pub const STX_V2: u8 = 0xFD;
const V1_HEADER: usize = 6; // stx len seq sys comp msgid
const V2_HEADER: usize = 10; // stx len incompat compat seq sys comp msgid[3]
const SIGNATURE_LEN: usize = 13;
const INCOMPAT_SIGNED: u8 = 0x01;
/// Largest possible frame (MAVLink 2, 255-byte payload, signed).
pub const MAX_FRAME: usize = V2_HEADER + 255 + 2 + SIGNATURE_LEN;

/// Why bytes were discarded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FrameError {
    /// Checksum mismatch for message `msg_id`.
    Crc {
        /// Claimed message id.
        msg_id: u32,
    },
    /// Message id not in the dialect.
    UnknownId {
        /// The id.
        msg_id: u32,
    },
    /// A datagram ended inside a frame; `len` bytes dropped.
    Truncated {
        /// Bytes dropped.
        len: usize,
    },
    /// Valid CRC but the payload did not parse.
    BadPayload {
        /// Message id.
        msg_id: u32,
        /// The parser's message.
        reason: String,
    },
    /// Unsupported MAVLink 2 incompatibility flags.
    Unsupported {
        /// The flags byte.
        incompat_flags: u8,
    },
}

/// One decoded frame.
#[derive(Debug, Clone)]
pub struct DecodedFrame<M> {
    /// Sender and sequence.
    pub header: MavHeader,
    /// Protocol version of the frame.
    pub version: MavlinkVersion,
    /// The message.
    pub msg: M,
    /// The frame's bytes exactly as received (for recording).
    pub raw: Vec<u8>,
}

/// What [`FrameDecoder::next_frame`] found.
#[derive(Debug, Clone)]
pub enum Decoded<M> {
    /// A valid frame.
    Frame(DecodedFrame<M>),
    /// Bytes discarded, with the reason.
    Error(FrameError),
}

/// Incremental frame decoder over a byte stream (TCP, serial) or datagrams (UDP).
#[derive(Debug, Default)]
pub struct FrameDecoder {
    buf: Vec<u8>,
    /// Junk bytes skipped while hunting for a start byte (not counted as frame errors).
    junk: u64,
    /// The buffer starts at a frame boundary (start of data, after a good or whole-skipped
    /// frame), not in the middle of a resync.
    at_boundary: bool,
}

enum Step {
    NeedMore,
    Skip(usize, Option<FrameError>),
    Frame { len: usize, version: MavlinkVersion },
}

impl FrameDecoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Self {
            buf: Vec::with_capacity(4 * MAX_FRAME),
            junk: 0,
            at_boundary: true,
        }
    }

    /// Bytes skipped between frames so far (line noise, partial frames at start-up).
    pub fn junk_bytes(&self) -> u64 {
        self.junk
    }

    /// Bytes buffered but not yet decoded.
    pub fn pending(&self) -> usize {
        self.buf.len()
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// Drops a partial frame (a lost TCP/serial connection, or the end of a datagram);
    /// returns the error to count if bytes were lost.
    pub fn flush_partial(&mut self) -> Option<FrameError> {
        let n = self.buf.len();
        self.buf.clear();
        self.at_boundary = true;
        (n > 0).then_some(FrameError::Truncated { len: n })
    }

    /// Like [`FrameDecoder::next_frame`] at the end of a datagram, where no more bytes will
    /// come: an incomplete candidate is skipped by one byte and the rest rescanned, so a
    /// false start byte inside a corrupt frame cannot swallow a good frame after it. A
    /// cut frame is reported once, as [`FrameError::Truncated`], when it began at a frame
    /// boundary. Returns `None` when the buffer is empty.
    pub fn next_frame_final<M: Message>(&mut self) -> Option<Decoded<M>> {
        loop {
            if let Some(d) = self.next_frame::<M>() {
                return Some(d);
            }
            if self.buf.is_empty() {
                self.at_boundary = true;
                return None;
            }
            let report = self.at_boundary;
            let len = self.buf.len();
            self.buf.drain(..1);
            self.at_boundary = false;
            if report {
                return Some(Decoded::Error(FrameError::Truncated { len }));
            }
        }
    }

    /// The next frame or error; `None` when more bytes are needed.
    pub fn next_frame<M: Message>(&mut self) -> Option<Decoded<M>> {
        loop {
            match self.step::<M>() {
                Step::NeedMore => return None,
                Step::Skip(n, err) => {
                    self.buf.drain(..n);
                    // Skipping a whole (unknown-id) frame keeps the boundary; a one-byte
                    // resync step or junk does not.
                    self.at_boundary = matches!(err, Some(FrameError::UnknownId { .. })) && n > 1;
                    match err {
                        Some(e) => return Some(Decoded::Error(e)),
                        None => self.junk += n as u64,
                    }
                }
                Step::Frame { len, version } => {
                    self.at_boundary = true;
                    let raw: Vec<u8> = self.buf.drain(..len).collect();
                    return Some(Self::parse::<M>(raw, version));
                }
            }
        }
    }

    fn step<M: Message>(&self) -> Step {
        let b = &self.buf;
        let Some(start) = b.iter().position(|&x| x == STX_V1 || x == STX_V2) else {
            return if b.is_empty() {
                Step::NeedMore
            } else {
                Step::Skip(b.len(), None)
            };
        };
        if start > 0 {
            return Step::Skip(start, None);
        }
        let v2 = b[0] == STX_V2;
        let header = if v2 { V2_HEADER } else { V1_HEADER };
        if b.len() < header {
            return Step::NeedMore;
        }
        let payload_len = b[1] as usize;
        let (msg_id, sig) = if v2 {
            let incompat = b[2];
            if incompat & !INCOMPAT_SIGNED != 0 {
                return Step::Skip(
                    1,
                    Some(FrameError::Unsupported {
                        incompat_flags: incompat,
                    }),
                );
            }
            let sig = if incompat & INCOMPAT_SIGNED != 0 {
                SIGNATURE_LEN
            } else {
                0
            };
            (u32::from_le_bytes([b[7], b[8], b[9], 0]), sig)
        } else {
            (u32::from(b[5]), 0)
        };
        let len = header + payload_len + 2 + sig;
        let known = M::default_message_from_id(msg_id).is_some();
        if !known {
            // Skip the whole frame only if it looks well formed (its end is followed by a
            // start byte or the end of the data); otherwise it is garbage: skip one byte.
            let plausible = match b.get(len) {
                Some(&x) => x == STX_V1 || x == STX_V2,
                None => b.len() == len,
            };
            if b.len() < len {
                return Step::NeedMore;
            }
            let skip = if plausible { len } else { 1 };
            return Step::Skip(skip, Some(FrameError::UnknownId { msg_id }));
        }
        if b.len() < len {
            return Step::NeedMore;
        }
        let crc_end = header + payload_len;
        let crc = mavlink_core::calculate_crc(&b[1..crc_end], M::extra_crc(msg_id));
        let got = u16::from_le_bytes([b[crc_end], b[crc_end + 1]]);
        if crc != got {
            return Step::Skip(1, Some(FrameError::Crc { msg_id }));
        }
        Step::Frame {
            len,
            version: if v2 {
                MavlinkVersion::V2
            } else {
                MavlinkVersion::V1
            },
        }
    }

    fn parse<M: Message>(raw: Vec<u8>, version: MavlinkVersion) -> Decoded<M> {
        let (header, msg_id, payload) = match version {
            MavlinkVersion::V2 => (
                MavHeader {
                    sequence: raw[4],
                    system_id: u32::from(raw[5]),
                    component_id: raw[6],
                },
                u32::from_le_bytes([raw[7], raw[8], raw[9], 0]),
                &raw[V2_HEADER..V2_HEADER + raw[1] as usize],
            ),
            MavlinkVersion::V1 => (
                MavHeader {
                    sequence: raw[2],
                    system_id: u32::from(raw[3]),
                    component_id: raw[4],
                },
                u32::from(raw[5]),
                &raw[V1_HEADER..V1_HEADER + raw[1] as usize],
            ),
        };
        match M::parse(version, msg_id, payload) {
            Ok(msg) => Decoded::Frame(DecodedFrame {
                header,
                version,
                msg,
                raw,
            }),
            Err(e) => Decoded::Error(FrameError::BadPayload {
                msg_id,
                reason: e.to_string(),
            }),
        }
    }
}

/// Encodes `msg` as a MAVLink 2 frame.
pub fn encode_v2<M: Message>(header: MavHeader, msg: &M) -> Vec<u8> {
    let mut out = Vec::with_capacity(MAX_FRAME);
    // Writing into a Vec cannot fail for a dialect message with a valid id.
    if let Err(e) = mavlink_core::write_v2_msg(&mut out, header, msg) {
        tracing::error!(error = %e, msg = msg.message_name(), "cannot encode MAVLink frame");
        out.clear();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dialect::{self as d, MavMessage};

    fn hb(sys: u32, seq: u8) -> Vec<u8> {
        let msg = MavMessage::HEARTBEAT(d::HEARTBEAT_DATA {
            custom_mode: 7,
            mavtype: d::MavType::MAV_TYPE_HEXAROTOR,
            autopilot: d::MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: d::MavModeFlag::empty(),
            system_status: d::MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        encode_v2(
            MavHeader {
                system_id: sys,
                component_id: 1,
                sequence: seq,
            },
            &msg,
        )
    }

    fn collect(dec: &mut FrameDecoder) -> Vec<Decoded<MavMessage>> {
        std::iter::from_fn(|| dec.next_frame::<MavMessage>()).collect()
    }

    #[test]
    fn heartbeat_bytes_are_exact() {
        // Byte-exact MAVLink 2 HEARTBEAT: magic, len 9, flags 0/0, seq 5, sys 1, comp 1,
        // id 0, payload custom_mode=7 (u32 LE), type 13 (hexarotor), autopilot 12 (PX4),
        // base_mode 0, status 4 (active), version 3, then CRC (CRC_EXTRA 50).
        let f = hb(1, 5);
        assert_eq!(
            &f[..19],
            &[0xFD, 9, 0, 0, 5, 1, 1, 0, 0, 0, 7, 0, 0, 0, 13, 12, 0, 4, 3]
        );
        let crc = mavlink_core::calculate_crc(&f[1..19], 50);
        assert_eq!(&f[19..], &crc.to_le_bytes());
    }

    #[test]
    fn split_stream_and_junk() {
        let mut dec = FrameDecoder::new();
        let mut bytes = vec![0x00, 0x11, 0x22];
        bytes.extend(hb(1, 0));
        bytes.extend(hb(2, 1));
        // Byte by byte, as a slow serial line would deliver them.
        let mut frames = Vec::new();
        for b in &bytes {
            dec.push(&[*b]);
            frames.extend(collect(&mut dec));
        }
        assert_eq!(frames.len(), 2);
        for (i, f) in frames.iter().enumerate() {
            let Decoded::Frame(f) = f else {
                panic!("{f:?}")
            };
            assert_eq!(f.header.system_id, i as u32 + 1);
            assert_eq!(f.raw, hb(i as u32 + 1, i as u8));
        }
        assert_eq!(dec.junk_bytes(), 3);
    }

    #[test]
    fn corrupt_frame_is_reported_and_next_one_found() {
        let mut bad = hb(1, 0);
        bad[12] ^= 0x40; // flip a payload bit
        let mut dec = FrameDecoder::new();
        dec.push(&bad);
        dec.push(&hb(1, 1));
        let out = collect(&mut dec);
        assert!(matches!(
            out[0],
            Decoded::Error(FrameError::Crc { msg_id: 0 })
        ));
        let frames: Vec<_> = out
            .iter()
            .filter_map(|d| match d {
                Decoded::Frame(f) => Some(f.header.sequence),
                _ => None,
            })
            .collect();
        assert_eq!(frames, vec![1]);
    }

    #[test]
    fn unknown_id_and_truncation() {
        // A well-formed frame of an id no dialect here knows (id 0x00ABCD): skipped whole.
        let mut foreign = vec![
            0xFD, 2, 0, 0, 0, 1, 1, 0xCD, 0xAB, 0x00, 0xAA, 0xBB, 0x12, 0x34,
        ];
        foreign.extend(hb(1, 9));
        let mut dec = FrameDecoder::new();
        dec.push(&foreign);
        let out = collect(&mut dec);
        assert!(matches!(
            out[0],
            Decoded::Error(FrameError::UnknownId { msg_id: 0xABCD })
        ));
        assert!(matches!(&out[1], Decoded::Frame(f) if f.header.sequence == 9));
        assert_eq!(out.len(), 2);
        // A datagram cut short: nothing decoded, the partial frame is reported on flush.
        let f = hb(1, 0);
        dec.push(&f[..15]);
        assert!(collect(&mut dec).is_empty());
        assert_eq!(dec.flush_partial(), Some(FrameError::Truncated { len: 15 }));
        assert_eq!(dec.pending(), 0);
    }

    #[test]
    fn false_start_byte_in_a_corrupt_datagram() {
        // A corrupt frame whose checksum bytes contain a start byte that claims a long
        // frame, followed by a good frame, all in one datagram.
        let mut bad = hb(1, 0);
        let n = bad.len();
        bad[n - 2] = STX_V1;
        bad[n - 1] = 200; // claims a 200-byte payload
        let mut dec = FrameDecoder::new();
        dec.push(&bad);
        dec.push(&hb(1, 1));
        let out: Vec<_> = std::iter::from_fn(|| dec.next_frame_final::<MavMessage>()).collect();
        let kinds: Vec<String> = out
            .iter()
            .map(|d| match d {
                Decoded::Frame(f) => format!("frame {}", f.header.sequence),
                Decoded::Error(e) => format!("{e:?}"),
            })
            .collect();
        assert_eq!(
            kinds,
            vec!["Crc { msg_id: 0 }".to_string(), "frame 1".to_string()]
        );
        // A genuinely cut frame at a datagram boundary: one Truncated.
        let f = hb(1, 2);
        dec.push(&f[..f.len() - 3]);
        let out: Vec<_> = std::iter::from_fn(|| dec.next_frame_final::<MavMessage>()).collect();
        assert_eq!(out.len(), 1);
        assert!(matches!(
            out[0],
            Decoded::Error(FrameError::Truncated { .. })
        ));
        assert_eq!(dec.pending(), 0);
    }

    #[test]
    fn signed_and_unsupported_flags() {
        let mut dec = FrameDecoder::new();
        // Unknown incompatibility flag 0x02: cannot be framed, skipped.
        let mut f = hb(1, 0);
        f[2] = 0x02;
        dec.push(&f);
        let out = collect(&mut dec);
        assert!(matches!(
            out[0],
            Decoded::Error(FrameError::Unsupported { incompat_flags: 2 })
        ));
        // Signed frame: CRC covers header+payload only; the 13 signature bytes are framed
        // (signature not verified: links are not keyed).
        let mut s = hb(1, 3);
        s[2] = INCOMPAT_SIGNED;
        let crc = mavlink_core::calculate_crc(&s[1..19], 50);
        s[19..21].copy_from_slice(&crc.to_le_bytes());
        s.extend([0u8; SIGNATURE_LEN]);
        let mut dec = FrameDecoder::new();
        dec.push(&s);
        let out = collect(&mut dec);
        assert!(matches!(&out[0], Decoded::Frame(f) if f.raw.len() == 21 + 13));
    }
}
