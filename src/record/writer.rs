//! `.tlog` writer with size rotation and a bounded-loss flush policy.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use mavlink::{MAVLinkV1MessageRaw, MAVLinkV2MessageRaw, MavHeader, MavlinkVersion};

use super::frame::{self, Peek};
use super::RecordError;
use crate::dialect::MavMessage;
use crate::link::FrameRecord;

/// How a [`TlogWriter`] rotates and flushes.
#[derive(Debug, Clone, PartialEq)]
pub struct WriterOptions {
    /// Start a new segment before a record would make the current one larger than this many
    /// bytes (a record is never split; a segment always holds at least one record).
    /// `None`: never rotate. Default: 256 MiB.
    pub max_segment_bytes: Option<u64>,
    /// Hand buffered records to the operating system when at least this long has passed since
    /// the last flush (checked on every write and by [`TlogWriter::flush_if_due`]). A crash of
    /// the process then loses at most this much recording. Default: 1 s.
    pub flush_interval: Duration,
    /// Also `fsync` on every periodic flush, so that a power loss loses at most
    /// `flush_interval` too (costly on SD cards). Default: off; [`TlogWriter::finish`] and
    /// rotation always sync.
    pub sync_on_flush: bool,
    /// Truncate existing files instead of refusing to start (first segment) or skipping to the
    /// next free name (later segments). Default: off.
    pub overwrite: bool,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            max_segment_bytes: Some(256 * 1024 * 1024),
            flush_interval: Duration::from_secs(1),
            sync_on_flush: false,
            overwrite: false,
        }
    }
}

/// What a finished recording consists of.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordingSummary {
    /// Segment files in order (the first one is the path given to [`TlogWriter::create`]).
    pub segments: Vec<PathBuf>,
    /// Records written.
    pub records: u64,
    /// Bytes written (timestamps + frames), all segments.
    pub bytes: u64,
}

/// Name of segment `index` of a rotated recording: index 0 is `base` itself,
/// then `name.1.tlog`, `name.2.tlog` ... (`name.N` if `base` has no extension).
pub fn segment_path(base: &Path, index: u32) -> PathBuf {
    if index == 0 {
        return base.to_path_buf();
    }
    let stem = base
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = match base.extension() {
        Some(ext) => format!("{stem}.{index}.{}", ext.to_string_lossy()),
        None => format!("{stem}.{index}"),
    };
    base.with_file_name(name)
}

/// Writes a `.tlog`: records of an 8-byte big-endian UNIX-epoch timestamp [µs] followed by
/// one raw MAVLink frame.
///
/// Durability: records are buffered and handed to the OS when `flush_interval` (1 s) has
/// passed since the last flush, at rotation, on [`TlogWriter::flush`], on
/// [`TlogWriter::close`] / [`TlogWriter::finish`] (which also sync to disk) and when the
/// writer is dropped. A process crash therefore loses only the records written since the
/// last flush: at most one `flush_interval` while records keep coming (every write checks
/// the interval). A process that may stop writing for a while (a quiet link) should call
/// [`TlogWriter::flush_if_due`] from a timer of about `flush_interval`; the daemon's
/// SIGINT/SIGTERM path calls [`TlogWriter::close`], which loses nothing.
///
/// Rotation: before a record would push the current segment past
/// [`WriterOptions::max_segment_bytes`], the segment is flushed, synced and closed and the
/// next one ([`segment_path`]) opened. Records never span segments, so every segment is a
/// valid `.tlog` on its own and the segments concatenated in order are the whole recording.
#[derive(Debug)]
pub struct TlogWriter {
    base: PathBuf,
    opts: WriterOptions,
    out: Option<BufWriter<File>>,
    segment_index: u32,
    segment_bytes: u64,
    segments: Vec<PathBuf>,
    records: u64,
    bytes: u64,
    last_flush: Instant,
    unflushed: bool,
}

impl TlogWriter {
    /// Creates the recording at `path` (its first segment).
    pub fn create(path: impl AsRef<Path>, opts: WriterOptions) -> Result<Self, RecordError> {
        let base = path.as_ref().to_path_buf();
        let file = open_segment(&base, opts.overwrite)?;
        Ok(Self {
            segments: vec![base.clone()],
            base,
            opts,
            out: Some(BufWriter::with_capacity(64 * 1024, file)),
            segment_index: 0,
            segment_bytes: 0,
            records: 0,
            bytes: 0,
            last_flush: Instant::now(),
            unflushed: false,
        })
    }

    /// Writes one record: `timestamp_us` (µs since the UNIX epoch) and `frame`, which must be
    /// exactly one MAVLink 1 or 2 frame (marker to checksum, with signature if signed). The
    /// checksum is not verified (the writer records messages it may not know).
    pub fn write_raw(&mut self, timestamp_us: u64, frame: &[u8]) -> Result<(), RecordError> {
        match frame::peek(frame) {
            Peek::Frame(l) if l.len == frame.len() => {}
            Peek::Frame(l) => {
                return Err(RecordError::InvalidFrame(format!(
                    "{} bytes given, the frame header says {}",
                    frame.len(),
                    l.len
                )))
            }
            Peek::NeedMore(_) => {
                return Err(RecordError::InvalidFrame(format!(
                    "only {} bytes",
                    frame.len()
                )))
            }
            Peek::Invalid => {
                return Err(RecordError::InvalidFrame(format!(
                    "starts with 0x{:02X}{}",
                    frame[0],
                    if frame.len() > 2 {
                        format!(" (flags 0x{:02X})", frame[2])
                    } else {
                        String::new()
                    }
                )))
            }
        }
        if self.out.is_none() {
            return Err(RecordError::Closed);
        }
        let record_len = 8 + frame.len() as u64;
        if let Some(max) = self.opts.max_segment_bytes {
            if self.segment_bytes > 0 && self.segment_bytes + record_len > max {
                self.rotate()?;
            }
        }
        let path = self.current_path().to_path_buf();
        let out = self.out.as_mut().ok_or(RecordError::Closed)?;
        out.write_all(&timestamp_us.to_be_bytes())
            .and_then(|()| out.write_all(frame))
            .map_err(|e| RecordError::io(&path, e))?;
        self.segment_bytes += record_len;
        self.bytes += record_len;
        self.records += 1;
        self.unflushed = true;
        self.flush_if_due()?;
        Ok(())
    }

    /// Serialises `msg` as a MAVLink 2 frame with `header` (its sequence number is written as
    /// given) and writes it with `timestamp_us`.
    pub fn write_message(
        &mut self,
        timestamp_us: u64,
        header: MavHeader,
        msg: &MavMessage,
    ) -> Result<(), RecordError> {
        self.write_message_versioned(timestamp_us, MavlinkVersion::V2, header, msg)
    }

    /// As [`TlogWriter::write_message`], in the given MAVLink version (MAVLink 1 only for
    /// message ids up to 255 and system ids up to 255).
    pub fn write_message_versioned(
        &mut self,
        timestamp_us: u64,
        version: MavlinkVersion,
        header: MavHeader,
        msg: &MavMessage,
    ) -> Result<(), RecordError> {
        use mavlink::Message;
        match version {
            MavlinkVersion::V2 => {
                let mut raw = MAVLinkV2MessageRaw::new();
                raw.serialize_message(header, msg);
                self.write_raw(timestamp_us, raw.raw_bytes())
            }
            MavlinkVersion::V1 => {
                if msg.message_id() > 255 || header.system_id > 255 {
                    return Err(RecordError::InvalidFrame(format!(
                        "{} (id {}) from system {} cannot be framed as MAVLink 1",
                        msg.message_name(),
                        msg.message_id(),
                        header.system_id
                    )));
                }
                let mut raw = MAVLinkV1MessageRaw::new();
                raw.serialize_message(header, msg);
                self.write_raw(timestamp_us, raw.raw_bytes())
            }
        }
    }

    /// Flushes if `flush_interval` has passed since the last flush and records are buffered.
    /// Returns whether it flushed.
    pub fn flush_if_due(&mut self) -> Result<bool, RecordError> {
        if self.unflushed && self.last_flush.elapsed() >= self.opts.flush_interval {
            self.flush_inner(self.opts.sync_on_flush)?;
            return Ok(true);
        }
        Ok(false)
    }

    /// Hands every buffered record to the operating system now.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.flush_inner(self.opts.sync_on_flush)
    }

    /// Records a frame the link received or sent, at its wall-clock time
    /// ([`FrameRecord::wall_us`]), with its exact bytes.
    pub fn write_link_frame(&mut self, frame: &FrameRecord) -> Result<(), RecordError> {
        self.write_raw(frame.wall_us, &frame.raw)
    }

    /// Flushes, syncs to disk and closes the recording; later writes fail with
    /// [`RecordError::Closed`]. For a shutdown path that holds the writer by reference (a
    /// SIGINT/SIGTERM handler); closing twice is harmless.
    pub fn close(&mut self) -> Result<RecordingSummary, RecordError> {
        self.close_current()?;
        Ok(self.summary())
    }

    /// Whether [`TlogWriter::close`] (or a failed rotation) closed the recording.
    pub fn is_closed(&self) -> bool {
        self.out.is_none()
    }

    /// Flushes, syncs to disk and closes the recording.
    pub fn finish(mut self) -> Result<RecordingSummary, RecordError> {
        self.close()
    }

    /// Segments so far, records and bytes written.
    pub fn summary(&self) -> RecordingSummary {
        RecordingSummary {
            segments: self.segments.clone(),
            records: self.records,
            bytes: self.bytes,
        }
    }

    /// Path of the segment being written.
    pub fn current_path(&self) -> &Path {
        self.segments
            .last()
            .map(PathBuf::as_path)
            .unwrap_or(&self.base)
    }

    fn flush_inner(&mut self, sync: bool) -> Result<(), RecordError> {
        let path = self.current_path().to_path_buf();
        let out = self.out.as_mut().ok_or(RecordError::Closed)?;
        out.flush().map_err(|e| RecordError::io(&path, e))?;
        if sync {
            out.get_ref()
                .sync_data()
                .map_err(|e| RecordError::io(&path, e))?;
        }
        self.last_flush = Instant::now();
        self.unflushed = false;
        Ok(())
    }

    fn close_current(&mut self) -> Result<(), RecordError> {
        if self.out.is_none() {
            return Ok(());
        }
        let res = self.flush_inner(true);
        self.out = None;
        res
    }

    fn rotate(&mut self) -> Result<(), RecordError> {
        self.close_current()?;
        loop {
            self.segment_index += 1;
            let path = segment_path(&self.base, self.segment_index);
            match open_segment(&path, self.opts.overwrite) {
                Ok(file) => {
                    tracing::info!(segment = %path.display(), "tlog rotated");
                    self.out = Some(BufWriter::with_capacity(64 * 1024, file));
                    self.segments.push(path);
                    self.segment_bytes = 0;
                    return Ok(());
                }
                Err(RecordError::Exists(p)) => {
                    tracing::warn!(segment = %p.display(), "tlog segment exists, skipping to the next name");
                }
                Err(e) => return Err(e),
            }
        }
    }
}

impl Drop for TlogWriter {
    fn drop(&mut self) {
        if let Err(e) = self.close_current() {
            tracing::error!(error = %crate::cli::chain(&e), "tlog: final flush failed");
        }
    }
}

fn open_segment(path: &Path, overwrite: bool) -> Result<File, RecordError> {
    let mut o = OpenOptions::new();
    o.write(true);
    if overwrite {
        o.create(true).truncate(true);
    } else {
        o.create_new(true);
    }
    o.open(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::AlreadyExists {
            RecordError::Exists(path.to_path_buf())
        } else {
            RecordError::io(path, e)
        }
    })
}
