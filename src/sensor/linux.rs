//! The production bus: `linux_embedded_hal::I2cdev` on `/dev/i2c-N`.
//!
//! One `I2cdev` per bus is enough: embedded-hal 1.0 passes the target address with
//! every transaction and `I2cdev` issues each as one `I2C_RDWR` transfer. Note that
//! `I2cdev` re-opens the device file (and sets the slave address) whenever the address
//! differs from the previous transaction's; with four chips at different addresses on
//! one bus that is a few `open()` calls per sampling cycle — harmless at 50 Hz. Chips
//! behind a TCA9548A usually share one address, so no re-open happens there.

use std::path::{Path, PathBuf};

pub use linux_embedded_hal::I2cdev;

/// Why a bus device could not be opened, with the fix.
#[derive(Debug, thiserror::Error)]
pub enum BusOpenError {
    /// The device file does not exist.
    #[error(
        "{}: no such I2C bus. Enable the I2C controller (Raspberry Pi: `sudo raspi-config` → \
         Interface Options → I2C, or `dtparam=i2c_arm=on` in config.txt, then reboot), load \
         the i2c-dev module (`sudo modprobe i2c-dev`), and check `ls /dev/i2c-*` for the bus \
         number",
        path.display()
    )]
    NotFound {
        /// The device path.
        path: PathBuf,
    },
    /// The user may not open the device.
    #[error(
        "{}: permission denied. Add the user to group i2c (`sudo usermod -aG i2c $USER`, then \
         log in again) or grant the device to the daemon's user with a udev rule",
        path.display()
    )]
    PermissionDenied {
        /// The device path.
        path: PathBuf,
    },
    /// Any other failure (not an I2C adapter, driver error…).
    #[error("{}: cannot open I2C bus: {message}", path.display())]
    Other {
        /// The device path.
        path: PathBuf,
        /// The OS's message.
        message: String,
    },
}

/// Classifies an I/O error from opening `path`.
pub fn classify(path: &Path, e: &std::io::Error) -> BusOpenError {
    let path = path.to_path_buf();
    match e.kind() {
        std::io::ErrorKind::NotFound => BusOpenError::NotFound { path },
        std::io::ErrorKind::PermissionDenied => BusOpenError::PermissionDenied { path },
        _ => BusOpenError::Other {
            path,
            message: e.to_string(),
        },
    }
}

/// Opens `/dev/i2c-N`, turning the common failures into errors that say what to do.
pub fn open(path: impl AsRef<Path>) -> Result<I2cdev, BusOpenError> {
    let path = path.as_ref();
    // Open once ourselves to get a clean io::ErrorKind, then hand over to I2cdev.
    std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(path)
        .map_err(|e| classify(path, &e))?;
    I2cdev::new(path).map_err(|e| BusOpenError::Other {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_bus_names_path_and_fix() {
        let Err(e) = open("/nonexistent/i2c-7") else {
            panic!("opened a nonexistent bus")
        };
        let msg = e.to_string();
        assert!(matches!(e, BusOpenError::NotFound { .. }), "{msg}");
        assert!(msg.contains("/nonexistent/i2c-7"), "{msg}");
        assert!(msg.contains("dtparam=i2c_arm=on"), "{msg}");
        assert!(msg.contains("raspi-config"), "{msg}");
    }

    #[test]
    fn permission_error_names_group() {
        let io = std::io::Error::from(std::io::ErrorKind::PermissionDenied);
        let e = classify(Path::new("/dev/i2c-1"), &io);
        let msg = e.to_string();
        assert!(matches!(e, BusOpenError::PermissionDenied { .. }));
        assert!(
            msg.contains("/dev/i2c-1") && msg.contains("group i2c"),
            "{msg}"
        );
    }

    #[test]
    fn a_regular_file_is_not_a_bus() {
        // Opening works, but the I2C ioctl fails: reported with the path.
        let dir = std::env::temp_dir().join(format!("whiskerd-i2c-{}", std::process::id()));
        std::fs::write(&dir, b"").unwrap();
        let r = open(&dir);
        std::fs::remove_file(&dir).ok();
        let Err(e) = r else {
            panic!("a regular file opened as an I2C bus")
        };
        assert!(matches!(e, BusOpenError::Other { .. }), "{e}");
        assert!(e.to_string().contains(&dir.display().to_string()));
    }
}
