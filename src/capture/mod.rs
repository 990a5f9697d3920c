//! Everything that yields [`Frame`]s: the live V4L2 camera ([`v4l2`]),
//! recorded video ([`video`]: H.264 MP4 and MJPEG AVI), image folders and
//! labels CSVs ([`images`]), and still-image decoding ([`still`]); the
//! capture thread that hands them to the recogniser ([`thread`]). Judging a
//! frame's quality is the recogniser's (`recognizer::quality`): capture
//! only reads and converts.
//!
//! # Layout
//! ```text
//! FrameSource (camera | video | folder | labels)   -- next_frame() -> Frame
//!     ^ reopened by a factory on transient errors
//! capture thread "capture" (thread.rs)              -- pacing, backoff, status
//!     --> slot: bounded(1), newest wins (Realtime) / blocking (Max)
//! CaptureHandle::recv()                             -- recogniser thread
//! ```
//!
//! # Invariants
//! - Every source yields owned frames, already grey (BT.601 luma, full range)
//!   and already resized with [`frame::resize_to_width`] to the processing
//!   width: nothing downstream borrows a device buffer or a decoder picture.
//! - A source's `seq` starts at 0 and counts the frames it yielded (the
//!   capture thread renumbers them so `seq` keeps rising across reopens); a
//!   frame that cannot be decoded is warned about, counted in
//!   [`FrameSource::skipped`] and skipped, never yielded and never fatal.
//! - Full range means the JPEG convention 0-255: limited-range sources
//!   (H.264 by default, YUYV the driver marks so) are expanded, so replayed
//!   and live frames match the JPEG frames the landmarks were enrolled from.
//! - A file that cannot be opened at all is an error naming it; only camera
//!   failures are transient ([`CaptureError::is_transient`]).
//! - Sources do no pacing: [`Speed::Realtime`] sleeps happen in the capture
//!   thread, from the frames' `captured_at`.

pub mod avi;
pub mod error;
pub mod h264;
pub mod images;
pub mod libopenh264;
pub mod options;
pub mod still;
pub mod thread;
pub mod v4l2;
pub mod video;

use std::path::{Path, PathBuf};

use image::GrayImage;

use crate::dataset::LabelledFrame;
use crate::frame::{self, Frame};

pub use error::CaptureError;
pub use images::{ImageFolderSource, LabelsSource};
pub use options::{BackoffSpec, CameraSpec, CaptureOptions, CaptureSpec, FormatChoice};
pub use thread::{CaptureEvent, CaptureHandle, CapturedFrame, SourceFactory, ThreadSpec};
pub use v4l2::V4l2Source;
pub use video::VideoSource;

/// Anything that yields frames, one at a time, in order.
pub trait FrameSource: Send {
    /// The next frame, or `None` at the end of the stream. An `Err` ends
    /// this source: transient ones make the capture thread reopen it.
    fn next_frame(&mut self) -> Result<Option<Frame>, CaptureError>;

    /// A short description for logs: "camera /dev/video0 640x360 YUYV @ 15 fps".
    fn describe(&self) -> String;

    /// How many frames were skipped because they could not be decoded.
    fn skipped(&self) -> u64 {
        0
    }

    /// The labels row the last frame came from (labels CSV replay only):
    /// replay tests need the ground-truth place of each frame.
    fn current_row(&self) -> Option<&LabelledFrame> {
        None
    }
}

impl<S: FrameSource + ?Sized> FrameSource for Box<S> {
    fn next_frame(&mut self) -> Result<Option<Frame>, CaptureError> {
        (**self).next_frame()
    }
    fn describe(&self) -> String {
        (**self).describe()
    }
    fn skipped(&self) -> u64 {
        (**self).skipped()
    }
    fn current_row(&self) -> Option<&LabelledFrame> {
        (**self).current_row()
    }
}

/// How fast a recorded source is replayed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Speed {
    /// As fast as the consumer takes frames; the hand-off blocks so that no
    /// frame is dropped (evaluation, enrolment, tests).
    #[default]
    Max,
    /// Honour the frames' timestamps, as if the camera were live; a slow
    /// consumer loses frames (newest wins), as it would on the board.
    Realtime,
}

/// What to read frames from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SourceKind {
    /// A V4L2 device node (the live camera).
    Camera(PathBuf),
    /// A recorded video: `.mp4`/`.m4v`/`.mov` (H.264) or `.avi` (MJPEG).
    Video(PathBuf),
    /// A folder of images, in file-name order.
    Folder(PathBuf),
    /// A labels CSV, in walk order (clip, then frame).
    Labels(PathBuf),
}

impl SourceKind {
    /// Guess the kind from a path as the `replay`/`enroll` commands get it:
    /// a folder, `*.csv`, `/dev/*`, or a video file.
    pub fn from_path(path: &Path) -> SourceKind {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        if path.starts_with("/dev") {
            SourceKind::Camera(path.to_owned())
        } else if path.is_dir() {
            SourceKind::Folder(path.to_owned())
        } else if ext.as_deref() == Some("csv") {
            SourceKind::Labels(path.to_owned())
        } else {
            SourceKind::Video(path.to_owned())
        }
    }
}

/// Open a source of `kind` with the validated settings.
pub fn open_source(
    kind: &SourceKind,
    spec: &CaptureSpec,
) -> Result<Box<dyn FrameSource>, CaptureError> {
    Ok(match kind {
        SourceKind::Camera(device) => {
            let camera = CameraSpec {
                device: device.clone(),
                ..spec.camera.clone()
            };
            Box::new(V4l2Source::open(&camera, spec.processing_width)?)
        }
        SourceKind::Video(path) => Box::new(VideoSource::open(path, spec.processing_width)?),
        SourceKind::Folder(path) => Box::new(ImageFolderSource::open(
            path,
            spec.processing_width,
            spec.image_interval,
        )?),
        SourceKind::Labels(path) => Box::new(LabelsSource::open(
            path,
            spec.processing_width,
            spec.image_interval,
        )?),
    })
}

/// The last step of every source: downscale to the processing width.
pub(crate) fn to_processing(gray: GrayImage, processing_width: u32) -> GrayImage {
    if processing_width == 0 || gray.width() <= processing_width {
        gray
    } else {
        frame::resize_to_width(&gray, processing_width)
    }
}

/// Luma lookup: 16-235 -> 0-255 (rounded, clamped, as ffmpeg's
/// `-pix_fmt gray` does), or the identity for full range.
pub(crate) fn luma_lut(full_range: bool) -> [u8; 256] {
    let mut lut = [0u8; 256];
    for (v, out) in lut.iter_mut().enumerate() {
        *out = if full_range {
            v as u8
        } else {
            let scaled = ((v as i32 - 16) * 255 * 2 + 219) / (219 * 2);
            scaled.clamp(0, 255) as u8
        };
    }
    lut
}

/// Warn about a skipped frame, but not about every one of a long run of
/// them: the 1st-10th, then every 100th.
pub(crate) fn should_warn(skipped: u64) -> bool {
    skipped <= 10 || skipped % 100 == 0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn source_kind_from_path() {
        let dir = tempfile::tempdir().unwrap();
        let check = |p: &Path, expected: fn(&SourceKind) -> bool| {
            let kind = SourceKind::from_path(p);
            assert!(expected(&kind), "{} -> {kind:?}", p.display());
        };
        check(Path::new("/dev/video0"), |k| {
            matches!(k, SourceKind::Camera(_))
        });
        check(dir.path(), |k| matches!(k, SourceKind::Folder(_)));
        check(Path::new("walk/labels.CSV"), |k| {
            matches!(k, SourceKind::Labels(_))
        });
        check(Path::new("walk.mp4"), |k| matches!(k, SourceKind::Video(_)));
        check(Path::new("walk.avi"), |k| matches!(k, SourceKind::Video(_)));
    }

    #[test]
    fn warnings_thin_out_in_a_long_run_of_bad_frames() {
        let warned: Vec<u64> = (1..=1000).filter(|&n| should_warn(n)).collect();
        assert_eq!(warned.len(), 10 + 10);
        assert_eq!(warned[10], 100);
    }
}
