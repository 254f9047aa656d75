//! Files the daemon and the tools read whole (configuration, calibration, LSTM model): a
//! regular file, and at most a stated size, checked before anything is read — so that a
//! path to `/dev/zero`, a FIFO or a huge file is refused at once instead of filling the
//! memory. Recordings are read as streams ([`crate::record::TlogReader`]) and only need to
//! be regular files ([`check_regular`]).

use std::io::{self, Read};
use std::path::Path;

/// Largest configuration or calibration file [bytes] (the shipped config is ~20 kB).
pub const MAX_TEXT_BYTES: u64 = 1 << 20;
/// Largest LSTM model file [bytes] (the paper's 2×16 network is ~10 kB).
pub const MAX_MODEL_BYTES: u64 = 16 << 20;

/// Why a file was refused before reading it.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum Refused {
    /// A device, FIFO, socket or directory.
    #[error("not a regular file")]
    NotRegular,
    /// Larger than the limit.
    #[error("{size} bytes, more than the {max}-byte limit")]
    TooLarge {
        /// Size [bytes].
        size: u64,
        /// Limit [bytes].
        max: u64,
    },
}

fn refused(r: Refused) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, r)
}

/// Fails unless `path` is a regular file (symbolic links followed).
pub fn check_regular(path: &Path) -> io::Result<u64> {
    let m = std::fs::metadata(path)?;
    if !m.is_file() {
        return Err(refused(Refused::NotRegular));
    }
    Ok(m.len())
}

/// The bytes of the regular file `path` of at most `max` bytes. A file that grows past
/// the limit while it is read is refused too.
pub fn read(path: &Path, max: u64) -> io::Result<Vec<u8>> {
    let size = check_regular(path)?;
    if size > max {
        return Err(refused(Refused::TooLarge { size, max }));
    }
    let mut out = Vec::with_capacity(size as usize);
    std::fs::File::open(path)?
        .take(max + 1)
        .read_to_end(&mut out)?;
    if out.len() as u64 > max {
        return Err(refused(Refused::TooLarge {
            size: out.len() as u64,
            max,
        }));
    }
    Ok(out)
}

/// The UTF-8 text of the regular file `path` of at most `max` bytes.
pub fn read_to_string(path: &Path, max: u64) -> io::Result<String> {
    String::from_utf8(read(path, max)?)
        .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e.utf8_error()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn refusal(e: &io::Error) -> Option<&Refused> {
        e.get_ref().and_then(|r| r.downcast_ref::<Refused>())
    }

    #[test]
    fn devices_and_large_files_are_refused_before_reading() {
        let e = read(Path::new("/dev/zero"), MAX_TEXT_BYTES).unwrap_err();
        assert_eq!(refusal(&e), Some(&Refused::NotRegular));
        let e = read(Path::new("/tmp"), MAX_TEXT_BYTES).unwrap_err();
        assert_eq!(refusal(&e), Some(&Refused::NotRegular));
        let dir = std::env::temp_dir().join(format!("whiskerd-input-file-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let big = dir.join("big");
        // A sparse 1 GB file: refused from its size, nothing read.
        std::fs::File::create(&big)
            .unwrap()
            .set_len(1 << 30)
            .unwrap();
        let e = read(&big, MAX_MODEL_BYTES).unwrap_err();
        assert_eq!(
            refusal(&e),
            Some(&Refused::TooLarge {
                size: 1 << 30,
                max: MAX_MODEL_BYTES
            })
        );
        let small = dir.join("small.toml");
        std::fs::write(&small, "a = 1\n").unwrap();
        assert_eq!(read_to_string(&small, 6).unwrap(), "a = 1\n");
        assert!(read(&small, 5).is_err());
        std::fs::write(&small, [0xff, 0xfe]).unwrap();
        assert_eq!(
            read_to_string(&small, 16).unwrap_err().kind(),
            io::ErrorKind::InvalidData
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
