//! [`CaptureError`]: every way a frame source can fail, each saying which
//! device or file it is about and whether retrying can help.
//!
//! Invariant: [`CaptureError::is_transient`] is true only for failures a
//! reopen after a pause can cure (camera missing, unplugged, busy, a read that
//! failed or timed out); everything about a file, a format or a setting is
//! fatal, because reading the same bytes again gives the same answer.

use std::io;
use std::path::PathBuf;

use crate::dataset::DatasetError;

/// Why a frame source could not be opened or could not go on.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// The device node is not there (not plugged in, or unplugged).
    #[error("camera {device} is not there (retrying: it may be plugged in again): {source}")]
    DeviceMissing {
        device: PathBuf,
        #[source]
        source: io::Error,
    },
    /// The device exists but cannot be opened or configured.
    #[error("cannot open camera {device}{}: {source}", retry_hint(.source))]
    DeviceOpen {
        device: PathBuf,
        #[source]
        source: io::Error,
    },
    /// The device offers none of the pixel formats we can convert.
    #[error(
        "camera {device} offers none of the formats {wanted} (it offers: {offered}); \
         retrying will not help: change `capture.format` or the camera"
    )]
    FormatUnsupported {
        device: PathBuf,
        wanted: String,
        offered: String,
    },
    /// The device is not a video capture device at all.
    #[error("{device} is not a video capture device (capabilities: {capabilities})")]
    NotACamera {
        device: PathBuf,
        capabilities: String,
    },
    /// Streaming failed after the device was opened (unplugged, USB error).
    #[error("camera {device} stopped streaming (retrying: {source})")]
    Stream {
        device: PathBuf,
        #[source]
        source: io::Error,
    },
    /// A file or folder could not be opened or read at all.
    #[error("cannot open {path}: {source}")]
    Open {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    /// A file opened but is not a container we can read.
    #[error("{path} is not a readable {container} file: {reason}")]
    Container {
        path: PathBuf,
        container: &'static str,
        reason: String,
    },
    /// The container holds a video the decoder cannot decode.
    #[error("{path}: {reason}")]
    Unsupported { path: PathBuf, reason: String },
    /// The decoder itself failed to start.
    #[error("{path}: the h.264 decoder failed to start: {reason}")]
    Decoder { path: PathBuf, reason: String },
    /// A folder with no image in it.
    #[error("folder {path} has no images (looked for {extensions})")]
    NoImages { path: PathBuf, extensions: String },
    /// A labels CSV that cannot be loaded.
    #[error("cannot replay labels: {0}")]
    Labels(#[from] DatasetError),
    /// A source asked to reopen that cannot be opened twice.
    #[error("{what} cannot be reopened")]
    NotReopenable { what: String },
    /// A source panicked (a bug, or a parser defeated by a malformed file).
    #[error("a capture source panicked: {message}")]
    Panicked { message: String },
    /// The capture thread could not be started.
    #[error("cannot start the capture thread: {0}")]
    Spawn(#[source] io::Error),
}

impl CaptureError {
    /// Whether reopening the source after a pause can help: the camera may be
    /// plugged back in or released by another program. File and format
    /// problems are permanent.
    pub fn is_transient(&self) -> bool {
        match self {
            CaptureError::DeviceMissing { .. } | CaptureError::Stream { .. } => true,
            CaptureError::DeviceOpen { source, .. } => io_is_transient(source),
            _ => false,
        }
    }
}

/// Errno values a camera gives while it is being unplugged, re-enumerated or
/// held by another program: worth a retry. Permission and argument errors are not.
pub(crate) fn io_is_transient(err: &io::Error) -> bool {
    const ENOENT: i32 = 2;
    const EIO: i32 = 5;
    const ENXIO: i32 = 6;
    const EAGAIN: i32 = 11;
    const EBUSY: i32 = 16;
    const ENODEV: i32 = 19;
    const EPROTO: i32 = 71;
    const ETIMEDOUT: i32 = 110;
    // Out of file descriptors (this process or the system) or memory is the
    // state of the machine, not of the camera: it passes once whatever holds
    // them lets go, so it must never be the reason the daemon exits.
    const ENOMEM: i32 = 12;
    const ENFILE: i32 = 23;
    const EMFILE: i32 = 24;
    match err.raw_os_error() {
        Some(code) => matches!(
            code,
            ENOENT
                | EIO
                | ENXIO
                | EAGAIN
                | ENOMEM
                | EBUSY
                | ENODEV
                | ENFILE
                | EMFILE
                | EPROTO
                | ETIMEDOUT
        ),
        None => matches!(
            err.kind(),
            io::ErrorKind::NotFound
                | io::ErrorKind::TimedOut
                | io::ErrorKind::Interrupted
                | io::ErrorKind::WouldBlock
        ),
    }
}

fn retry_hint(err: &io::Error) -> &'static str {
    if io_is_transient(err) {
        " (retrying)"
    } else if err.kind() == io::ErrorKind::PermissionDenied {
        " (retrying will not help: add the user to the `video` group)"
    } else {
        " (retrying will not help)"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn device_open(code: i32) -> CaptureError {
        CaptureError::DeviceOpen {
            device: "/dev/video0".into(),
            source: io::Error::from_raw_os_error(code),
        }
    }

    #[test]
    fn running_out_of_descriptors_or_memory_is_transient() {
        for code in [12, 23, 24] {
            assert!(device_open(code).is_transient(), "errno {code}");
        }
    }

    #[test]
    fn unplugged_and_busy_are_transient() {
        for code in [2, 5, 16, 19] {
            assert!(device_open(code).is_transient(), "errno {code}");
        }
        let missing = CaptureError::DeviceMissing {
            device: "/dev/video0".into(),
            source: io::ErrorKind::NotFound.into(),
        };
        assert!(missing.is_transient());
        let stream = CaptureError::Stream {
            device: "/dev/video0".into(),
            source: io::Error::from_raw_os_error(19),
        };
        assert!(stream.is_transient());
    }

    #[test]
    fn permission_and_format_are_fatal() {
        let denied = device_open(13);
        assert!(!denied.is_transient());
        let msg = denied.to_string();
        assert!(
            msg.contains("/dev/video0") && msg.contains("video` group"),
            "{msg}"
        );
        let format = CaptureError::FormatUnsupported {
            device: "/dev/video2".into(),
            wanted: "MJPG, YUYV".into(),
            offered: "H264".into(),
        };
        assert!(!format.is_transient());
        let msg = format.to_string();
        assert!(msg.contains("/dev/video2") && msg.contains("H264"), "{msg}");
        assert!(msg.contains("will not help"), "{msg}");
    }

    #[test]
    fn file_errors_are_fatal_and_name_the_file() {
        let e = CaptureError::Open {
            path: "/x/walk.mp4".into(),
            source: io::ErrorKind::NotFound.into(),
        };
        assert!(!e.is_transient());
        assert!(e.to_string().contains("/x/walk.mp4"));
    }
}
