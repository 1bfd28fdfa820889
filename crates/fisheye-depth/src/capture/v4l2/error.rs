//! Why a V4L2 device could not be opened, negotiated or read. Every variant names the device and
//! says what it offers where a setting did not fit.

use std::io;
use std::path::PathBuf;

use super::convert::ConvertError;

// Linux errno values (the source is Linux-only, like V4L2 itself).
const EPERM: i32 = 1;
const ENOENT: i32 = 2;
const EIO: i32 = 5;
const ENXIO: i32 = 6;
const EACCES: i32 = 13;
const EBUSY: i32 = 16;
const ENODEV: i32 = 19;
const ENOTTY: i32 = 25;
const ESHUTDOWN: i32 = 108;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum V4l2Error {
    #[error("{device}: no such V4L2 device (`fisheye-depth devices` lists them)")]
    NotFound { device: String },
    #[error("no V4L2 capture device has {selector}; found: {found}")]
    NoMatch { selector: String, found: String },
    #[error(
        "{path}: permission denied: add the user to the `video` group \
         (`sudo usermod -aG video $USER`, then log in again)"
    )]
    PermissionDenied { path: PathBuf },
    #[error("{path}: device busy: another process is capturing from it (EBUSY)")]
    Busy { path: PathBuf },
    #[error("{path}: not a V4L2 device (VIDIOC_QUERYCAP refused)")]
    NotV4l2 { path: PathBuf },
    #[error("{path} ({card}): not a video capture device with streaming I/O")]
    NotCapture { path: PathBuf, card: String },
    #[error("{path} ({card}): pixel format {wanted} not offered; the device offers {offered}")]
    FormatNotOffered {
        path: PathBuf,
        card: String,
        wanted: String,
        offered: String,
    },
    #[error(
        "{path} ({card}): {format} at {width}x{height} (the camera's calibration size) not \
         offered; the device offers {offered}"
    )]
    SizeNotOffered {
        path: PathBuf,
        card: String,
        format: String,
        width: u32,
        height: u32,
        offered: String,
    },
    #[error(
        "{path} ({card}): {wanted_hz} Hz not offered at {width}x{height} {format}; the driver \
         chose {chosen_hz:.3} Hz; the device offers {offered}"
    )]
    RateNotOffered {
        path: PathBuf,
        card: String,
        format: String,
        width: u32,
        height: u32,
        wanted_hz: f64,
        chosen_hz: f64,
        offered: String,
    },
    #[error("{path}: control `{control}` = {value}")]
    Control {
        path: PathBuf,
        control: &'static str,
        value: i64,
        source: io::Error,
    },
    #[error("{path}: {operation}")]
    Io {
        path: PathBuf,
        operation: &'static str,
        source: io::Error,
    },
    #[error("{device}: device lost {down_for_ms} ms ago; reconnecting (try {tries})")]
    Disconnected {
        device: String,
        down_for_ms: u64,
        tries: u32,
    },
    #[error("{path}: no frame within {timeout_ms} ms")]
    Timeout { path: PathBuf, timeout_ms: u64 },
    #[error("{path}: the driver marked frame {driver_sequence} as corrupted")]
    CorruptFrame { path: PathBuf, driver_sequence: u32 },
    #[error("{path}: cannot convert the frame")]
    Frame {
        path: PathBuf,
        #[source]
        error: ConvertError,
    },
}

impl V4l2Error {
    /// Sorts an error of a system call on `path` into the cases a person can act on.
    pub fn from_io(path: PathBuf, operation: &'static str, source: io::Error) -> Self {
        match source.raw_os_error() {
            Some(ENOENT) => Self::NotFound {
                device: path.display().to_string(),
            },
            Some(EACCES | EPERM) => Self::PermissionDenied { path },
            Some(EBUSY) => Self::Busy { path },
            Some(ENOTTY) if operation == "VIDIOC_QUERYCAP" => Self::NotV4l2 { path },
            _ => Self::Io {
                path,
                operation,
                source,
            },
        }
    }

    /// Whether the device went away (unplugged, driver reset): reconnecting may bring it back.
    pub fn is_device_lost(&self) -> bool {
        match self {
            Self::NotFound { .. } | Self::NoMatch { .. } | Self::Disconnected { .. } => true,
            Self::Io { source, .. } | Self::Control { source, .. } => {
                is_lost_errno(source.raw_os_error())
            }
            _ => false,
        }
    }
}

/// The errno values a vanished or reset device gives.
pub(crate) fn is_lost_errno(code: Option<i32>) -> bool {
    matches!(code, Some(ENODEV | ENXIO | EIO | ENOENT | ESHUTDOWN))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn os(code: i32) -> io::Error {
        io::Error::from_raw_os_error(code)
    }

    #[test]
    fn system_errors_become_actionable_variants() {
        let path = PathBuf::from("/dev/video2");
        let message = V4l2Error::from_io(path.clone(), "open", os(EACCES)).to_string();
        assert!(
            message.contains("/dev/video2") && message.contains("`video` group"),
            "{message}"
        );
        assert!(matches!(
            V4l2Error::from_io(path.clone(), "VIDIOC_REQBUFS", os(EBUSY)),
            V4l2Error::Busy { .. }
        ));
        assert!(matches!(
            V4l2Error::from_io(path.clone(), "open", os(ENOENT)),
            V4l2Error::NotFound { .. }
        ));
        let lost = V4l2Error::from_io(path, "VIDIOC_DQBUF", os(ENODEV));
        assert!(lost.is_device_lost(), "{lost}");
        assert!(!V4l2Error::Busy {
            path: PathBuf::from("/dev/video0")
        }
        .is_device_lost());
    }
}
