//! `.tlog` reader: never panics on bad input, counts everything it skips.

use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use mavlink::{MavHeader, MavlinkVersion, Message};

use super::frame::{self, Layout, Peek, STX_V1, STX_V2};
use super::RecordError;
use crate::dialect::MavMessage;

/// What the reader met and skipped. Every byte of the input is accounted for: it is part of
/// a returned record, or counted in `garbage_bytes` or `truncated_tail_bytes`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReadStats {
    /// Records returned with a CRC-checked frame of a known message (decoded or not).
    pub frames_ok: u64,
    /// Records whose message decoded and was returned by [`TlogReader::next_record`].
    pub records: u64,
    /// MAVLink 1 frames among `frames_ok`.
    pub v1_frames: u64,
    /// Candidate frames of a known message whose checksum did not match.
    pub bad_crc: u64,
    /// Well-formed frames of a message id the dialect does not know (CRC unverifiable).
    pub unknown_id: u64,
    /// Frames with a valid CRC whose payload did not decode (e.g. an enum value out of range).
    pub undecodable: u64,
    /// Times the reader lost the record boundary and searched for the next frame.
    pub resyncs: u64,
    /// Bytes skipped while searching (garbage, bad-CRC frames, broken headers).
    pub garbage_bytes: u64,
    /// Bytes of an incomplete record at the end of the input.
    pub truncated_tail_bytes: u64,
}

impl ReadStats {
    /// Whether anything was skipped.
    pub fn is_clean(&self) -> bool {
        self.bad_crc == 0
            && self.unknown_id == 0
            && self.undecodable == 0
            && self.resyncs == 0
            && self.garbage_bytes == 0
            && self.truncated_tail_bytes == 0
    }
}

/// One well-formed record, not necessarily of a known message.
#[derive(Debug, Clone, PartialEq)]
pub struct RawRecord {
    /// Timestamp of the record [µs since the UNIX epoch].
    pub timestamp_us: u64,
    /// Frame version.
    pub version: MavlinkVersion,
    /// Sender and sequence.
    pub header: MavHeader,
    /// Message id.
    pub message_id: u32,
    /// Whether the id is in the dialect and the CRC (with its CRC_EXTRA) was verified.
    pub crc_checked: bool,
    /// The raw frame, marker to checksum (and signature, if signed).
    pub frame: Vec<u8>,
}

impl RawRecord {
    /// The payload bytes (empty if `frame` is not a complete frame).
    pub fn payload(&self) -> &[u8] {
        match frame::peek(&self.frame) {
            Peek::Frame(l) if l.len == self.frame.len() => {
                &self.frame[l.header_len..l.header_len + l.payload_len]
            }
            _ => &[],
        }
    }
}

/// One decoded record.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// Timestamp of the record [µs since the UNIX epoch].
    pub timestamp_us: u64,
    /// Frame version.
    pub version: MavlinkVersion,
    /// Sender and sequence.
    pub header: MavHeader,
    /// The message.
    pub message: MavMessage,
    /// The raw frame as recorded.
    pub frame: Vec<u8>,
}

enum Candidate {
    /// A record of `len` bytes (timestamp included).
    Valid {
        len: usize,
        layout: Layout,
        known: bool,
    },
    BadCrc,
    Invalid,
    /// The input ends inside this candidate.
    Incomplete,
}

const CHUNK: usize = 64 * 1024;

/// Whether the dialect defines message `id`.
fn is_known(id: u32) -> bool {
    static IDS: std::sync::OnceLock<Vec<u32>> = std::sync::OnceLock::new();
    IDS.get_or_init(|| {
        let mut v = MavMessage::all_ids().to_vec();
        v.sort_unstable();
        v
    })
    .binary_search(&id)
    .is_ok()
}

/// Reads `.tlog` records from any byte source.
///
/// Resynchronisation: when the bytes at the expected record start are not a valid frame
/// (wrong marker, unsupported flags, bad CRC), the reader searches forward for the next
/// 0xFD/0xFE marker that starts a CRC-valid frame of a known message (or a well-formed
/// unknown one followed by another record or the end), and continues there.
pub struct TlogReader<R> {
    inner: R,
    source: PathBuf,
    buf: Vec<u8>,
    pos: usize,
    eof: bool,
    stats: ReadStats,
}

impl<R> std::fmt::Debug for TlogReader<R> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TlogReader")
            .field("source", &self.source)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl TlogReader<BufReader<File>> {
    /// Opens a `.tlog` file.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, RecordError> {
        let path = path.as_ref();
        crate::input_file::check_regular(path).map_err(|e| RecordError::io(path, e))?;
        let file = File::open(path).map_err(|e| RecordError::io(path, e))?;
        let mut r = Self::new(BufReader::new(file));
        r.source = path.to_path_buf();
        Ok(r)
    }
}

/// The segments of a rotated recording read as one stream (records never span segments,
/// so their concatenation is a valid `.tlog`). All files are opened up front, so a
/// missing segment is an error at [`TlogReader::open_segments`], not halfway through.
#[derive(Debug)]
pub struct Segments {
    files: std::collections::VecDeque<(PathBuf, BufReader<File>)>,
}

impl Read for Segments {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        while let Some((_, f)) = self.files.front_mut() {
            let n = f.read(buf)?;
            if n > 0 || buf.is_empty() {
                return Ok(n);
            }
            self.files.pop_front();
        }
        Ok(0)
    }
}

impl TlogReader<Segments> {
    /// Opens the segments of a rotated recording, in order (e.g.
    /// [`crate::record::RecordingSummary::segments`]), to read them as one recording.
    pub fn open_segments<P: AsRef<Path>>(paths: &[P]) -> Result<Self, RecordError> {
        let mut files = std::collections::VecDeque::new();
        for p in paths {
            let p = p.as_ref();
            crate::input_file::check_regular(p).map_err(|e| RecordError::io(p, e))?;
            let f = File::open(p).map_err(|e| RecordError::io(p, e))?;
            files.push_back((p.to_path_buf(), BufReader::new(f)));
        }
        let mut r = Self::new(Segments { files });
        r.source = paths
            .first()
            .map(|p| p.as_ref().to_path_buf())
            .unwrap_or_default();
        Ok(r)
    }
}

impl<R: Read> TlogReader<R> {
    /// Reads from `inner`.
    pub fn new(inner: R) -> Self {
        Self {
            inner,
            source: PathBuf::from("<stream>"),
            buf: Vec::with_capacity(CHUNK),
            pos: 0,
            eof: false,
            stats: ReadStats::default(),
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> &ReadStats {
        &self.stats
    }

    /// Next decoded record; frames that are well-formed but unknown or undecodable are
    /// skipped (and counted). `Ok(None)` at the end of the input. Errors are I/O errors only.
    pub fn next_record(&mut self) -> Result<Option<Record>, RecordError> {
        while let Some(raw) = self.next_raw()? {
            if !raw.crc_checked {
                continue; // counted in unknown_id by next_raw
            }
            match MavMessage::parse(raw.version, raw.message_id, raw.payload()) {
                Ok(message) => {
                    self.stats.records += 1;
                    return Ok(Some(Record {
                        timestamp_us: raw.timestamp_us,
                        version: raw.version,
                        header: raw.header,
                        message,
                        frame: raw.frame,
                    }));
                }
                Err(e) => {
                    self.stats.undecodable += 1;
                    tracing::debug!(id = raw.message_id, error = %e, "tlog: undecodable payload");
                }
            }
        }
        Ok(None)
    }

    /// Next well-formed record, known (CRC checked) or of an unknown message id.
    pub fn next_raw(&mut self) -> Result<Option<RawRecord>, RecordError> {
        loop {
            if !self.ensure(self.pos, 1)? {
                return Ok(None);
            }
            match self.candidate(self.pos)? {
                Candidate::Valid { len, layout, known } => {
                    let rec = self.take(self.pos, len, layout, known);
                    self.pos += len;
                    self.compact();
                    return Ok(Some(rec));
                }
                Candidate::BadCrc => {
                    self.stats.bad_crc += 1;
                    self.resync(false)?;
                }
                Candidate::Invalid => self.resync(false)?,
                Candidate::Incomplete => self.resync(true)?,
            }
        }
    }

    /// Skips forward from `self.pos` to the next valid record start (or the end).
    fn resync(&mut self, incomplete_at_pos: bool) -> Result<(), RecordError> {
        self.stats.resyncs += 1;
        let mut start = self.pos;
        let mut q = start + 1;
        let mut dropped_any = false;
        loop {
            if q >= start + CHUNK {
                // A long stretch of garbage: account for it and free the buffer.
                self.stats.garbage_bytes += (q - start) as u64;
                self.buf.drain(..q);
                self.pos = 0;
                start = 0;
                q = 0;
                dropped_any = true;
            }
            if !self.ensure(q, 9)? {
                // Nothing more that could be a record: the rest is unusable.
                let rest = (self.buf.len() - start) as u64;
                if incomplete_at_pos && !dropped_any {
                    self.stats.truncated_tail_bytes += rest;
                } else {
                    self.stats.garbage_bytes += rest;
                }
                self.pos = self.buf.len();
                return Ok(());
            }
            let m = self.buf[q + 8];
            if (m == STX_V2 || m == STX_V1) && matches!(self.candidate(q)?, Candidate::Valid { .. })
            {
                self.stats.garbage_bytes += (q - start) as u64;
                self.pos = q;
                return Ok(());
            }
            q += 1;
        }
    }

    /// Whether a record could start at `p`: end of input or a frame marker after 8 bytes.
    fn followed_by_record(&mut self, p: usize) -> Result<bool, RecordError> {
        if !self.ensure(p, 1)? {
            return Ok(true);
        }
        if !self.ensure(p, 9)? {
            return Ok(false);
        }
        let m = self.buf[p + 8];
        Ok(m == STX_V2 || m == STX_V1)
    }

    fn candidate(&mut self, p: usize) -> Result<Candidate, RecordError> {
        let mut need = 9;
        let layout = loop {
            if !self.ensure(p, need)? {
                return Ok(Candidate::Incomplete);
            }
            match frame::peek(&self.buf[p + 8..]) {
                Peek::Invalid => return Ok(Candidate::Invalid),
                Peek::NeedMore(n) => need = 8 + n,
                Peek::Frame(l) => break l,
            }
        };
        if !self.ensure(p, 8 + layout.len)? {
            return Ok(Candidate::Incomplete);
        }
        let f = &self.buf[p + 8..p + 8 + layout.len];
        let id = frame::message_id(f, &layout);
        let known = is_known(id);
        if known && !frame::crc_ok(f, &layout, MavMessage::extra_crc(id)) {
            return Ok(Candidate::BadCrc);
        }
        if !known && !self.followed_by_record(p + 8 + layout.len)? {
            // An unknown id cannot be CRC-checked: trust it only where the next record
            // boundary is consistent.
            return Ok(Candidate::Invalid);
        }
        Ok(Candidate::Valid {
            len: 8 + layout.len,
            layout,
            known,
        })
    }

    fn take(&mut self, p: usize, len: usize, layout: Layout, known: bool) -> RawRecord {
        let ts = u64::from_be_bytes(self.buf[p..p + 8].try_into().expect("8 bytes"));
        let f = self.buf[p + 8..p + len].to_vec();
        let message_id = frame::message_id(&f, &layout);
        let (system_id, component_id, sequence) = frame::ids(&f, &layout);
        if known {
            self.stats.frames_ok += 1;
            if !layout.v2 {
                self.stats.v1_frames += 1;
            }
        } else {
            self.stats.unknown_id += 1;
        }
        RawRecord {
            timestamp_us: ts,
            version: if layout.v2 {
                MavlinkVersion::V2
            } else {
                MavlinkVersion::V1
            },
            header: MavHeader {
                system_id,
                component_id,
                sequence,
            },
            message_id,
            crc_checked: known,
            frame: f,
        }
    }

    /// Makes `buf[p..p + n]` available if the input has it; false if it ends before.
    fn ensure(&mut self, p: usize, n: usize) -> Result<bool, RecordError> {
        while self.buf.len() < p + n {
            if self.eof {
                return Ok(false);
            }
            let old = self.buf.len();
            self.buf.resize(old + CHUNK, 0);
            let got = loop {
                match self.inner.read(&mut self.buf[old..]) {
                    Ok(n) => break n,
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                    Err(e) => {
                        self.buf.truncate(old);
                        return Err(RecordError::io(&self.source, e));
                    }
                }
            };
            self.buf.truncate(old + got);
            if got == 0 {
                self.eof = true;
            }
        }
        Ok(true)
    }

    fn compact(&mut self) {
        if self.pos >= CHUNK {
            self.buf.drain(..self.pos);
            self.pos = 0;
        }
    }
}

impl<R: Read> Iterator for TlogReader<R> {
    type Item = Result<Record, RecordError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_record().transpose()
    }
}
