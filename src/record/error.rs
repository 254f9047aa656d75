use std::path::PathBuf;

/// Errors of the recording layer.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// An I/O operation on a recording file failed.
    #[error("{path}")]
    Io {
        /// The file (or directory) concerned.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The target file exists and [`crate::record::WriterOptions::overwrite`] is off.
    #[error("{0}: file exists (refusing to overwrite a recording)")]
    Exists(PathBuf),
    /// Bytes given to [`crate::record::TlogWriter::write_raw`] are not one MAVLink frame.
    #[error("not a single MAVLink frame: {0}")]
    InvalidFrame(String),
    /// The writer was already finished (or failed during rotation) and cannot write.
    #[error("the recording is closed")]
    Closed,
    /// A message could not be turned into CSV cells.
    #[error("CSV export of {message}: {reason}")]
    Export {
        /// Message name.
        message: String,
        /// What went wrong.
        reason: String,
    },
}

impl RecordError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }
}
