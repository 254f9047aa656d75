//! MAVLink frame layout: what the writer validates and the reader resynchronises on.
//!
//! The link's [`crate::link::framing::FrameDecoder`] scans a byte stream for frames; a
//! `.tlog` interleaves 8-byte timestamps (which may contain start bytes) with the frames,
//! so the reader needs the layout of one candidate frame at a known offset instead. The
//! start bytes are the link's.

use mavlink::consts::v2::{IFLAG_SIGNED, IFLAG_SYSID32, SIGNATURE_SIZE, SUPPORTED_IFLAGS};

pub(crate) use crate::link::framing::{STX_V1, STX_V2};

/// Layout of one frame, known from its first bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Layout {
    /// Whole frame length (marker to checksum, plus signature if any).
    pub len: usize,
    /// Bytes from the marker up to the payload.
    pub header_len: usize,
    /// Payload length.
    pub payload_len: usize,
    /// MAVLink 2 (else 1).
    pub v2: bool,
}

/// Result of looking at the start of a candidate frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Peek {
    /// Not a frame start (wrong marker or unsupported incompatibility flags).
    Invalid,
    /// Need at least this many bytes to know.
    NeedMore(usize),
    /// The layout, valid if `len` bytes are available.
    Frame(Layout),
}

/// Looks at `b` (starting at the marker) and tells the frame layout.
pub(crate) fn peek(b: &[u8]) -> Peek {
    match b.first() {
        None => Peek::NeedMore(1),
        Some(&STX_V1) => {
            if b.len() < 2 {
                return Peek::NeedMore(2);
            }
            let payload_len = b[1] as usize;
            Peek::Frame(Layout {
                len: 6 + payload_len + 2,
                header_len: 6,
                payload_len,
                v2: false,
            })
        }
        Some(&STX_V2) => {
            if b.len() < 3 {
                return Peek::NeedMore(3);
            }
            let payload_len = b[1] as usize;
            let iflags = b[2];
            if iflags & !SUPPORTED_IFLAGS != 0 {
                return Peek::Invalid;
            }
            let header_len = if iflags & IFLAG_SYSID32 != 0 { 13 } else { 10 };
            let sig = if iflags & IFLAG_SIGNED != 0 {
                SIGNATURE_SIZE
            } else {
                0
            };
            Peek::Frame(Layout {
                len: header_len + payload_len + 2 + sig,
                header_len,
                payload_len,
                v2: true,
            })
        }
        Some(_) => Peek::Invalid,
    }
}

/// Message id of a complete frame.
pub(crate) fn message_id(frame: &[u8], l: &Layout) -> u32 {
    if l.v2 {
        let o = l.header_len - 3;
        u32::from_le_bytes([frame[o], frame[o + 1], frame[o + 2], 0])
    } else {
        frame[5] as u32
    }
}

/// (system id, component id, sequence) of a complete frame.
pub(crate) fn ids(frame: &[u8], l: &Layout) -> (u32, u8, u8) {
    if !l.v2 {
        (frame[3] as u32, frame[4], frame[2])
    } else if l.header_len == 13 {
        (
            u32::from_le_bytes([frame[5], frame[6], frame[7], frame[8]]),
            frame[9],
            frame[4],
        )
    } else {
        (frame[5] as u32, frame[6], frame[4])
    }
}

/// Whether the checksum of a complete frame matches, with the message's CRC_EXTRA.
pub(crate) fn crc_ok(frame: &[u8], l: &Layout, crc_extra: u8) -> bool {
    let end = l.header_len + l.payload_len;
    let want = u16::from_le_bytes([frame[end], frame[end + 1]]);
    mavlink::calculate_crc(&frame[1..end], crc_extra) == want
}
