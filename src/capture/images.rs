//! Still images as a stream: a folder of images in file-name order
//! ([`ImageFolderSource`]) and a labels CSV in walk order
//! ([`LabelsSource`], which also says which row each frame came from).
//!
//! Images carry no timestamps: frame `i` is stamped `i * interval`
//! (1 s by default, the rate the data sets were cut at).
//!
//! Invariants: the list of files is fixed when the source opens; an image
//! that cannot be read or decoded is warned about (naming the file), counted
//! and skipped, so a replay never stops on one bad file; a folder that
//! cannot be listed, or holds no image, is an error naming it.

use std::path::{Path, PathBuf};
use std::time::Duration;

use tracing::warn;

use crate::capture::still::decode_gray_file;
use crate::capture::{CaptureError, FrameSource, should_warn, to_processing};
use crate::dataset::{Dataset, LabelledFrame};
use crate::frame::Frame;

/// File extensions a folder source picks up (compared case-insensitively).
pub const IMAGE_EXTENSIONS: &[&str] = &["jpg", "jpeg", "png", "bmp", "pgm", "ppm"];

/// Decodes a list of image files in order; shared by both sources.
#[derive(Debug)]
struct ImageSequence {
    next: usize,
    seq: u64,
    skipped: u64,
    processing_width: u32,
    interval: Duration,
}

impl ImageSequence {
    fn new(processing_width: u32, interval: Duration) -> Self {
        ImageSequence {
            next: 0,
            seq: 0,
            skipped: 0,
            processing_width,
            interval,
        }
    }

    /// Decode entries from `next` on until one decodes; returns it with its index.
    fn advance<'a>(
        &mut self,
        count: usize,
        path_of: impl Fn(usize) -> &'a Path,
    ) -> Option<(usize, Frame)> {
        while self.next < count {
            let index = self.next;
            self.next += 1;
            let path = path_of(index);
            match decode_gray_file(path) {
                Ok(gray) => {
                    let frame = Frame {
                        seq: self.seq,
                        captured_at: self.interval.saturating_mul(self.seq as u32),
                        gray: to_processing(gray, self.processing_width),
                    };
                    self.seq += 1;
                    return Some((index, frame));
                }
                Err(err) => {
                    self.skipped += 1;
                    if should_warn(self.skipped) {
                        warn!(cause = %err, file = %path.display(), skipped = self.skipped,
                            "skipping an image that cannot be decoded");
                    }
                }
            }
        }
        None
    }
}

/// Every image of one folder (not recursive), sorted by file name.
#[derive(Debug)]
pub struct ImageFolderSource {
    folder: PathBuf,
    files: Vec<PathBuf>,
    seq: ImageSequence,
}

impl ImageFolderSource {
    /// List the folder; fails if it cannot be read or has no image.
    pub fn open(
        folder: &Path,
        processing_width: u32,
        interval: Duration,
    ) -> Result<Self, CaptureError> {
        let open_err = |source| CaptureError::Open {
            path: folder.to_owned(),
            source,
        };
        let mut files = Vec::new();
        for entry in std::fs::read_dir(folder).map_err(open_err)? {
            let path = entry.map_err(open_err)?.path();
            let is_image = path
                .extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| IMAGE_EXTENSIONS.iter().any(|x| x.eq_ignore_ascii_case(e)));
            if is_image && path.is_file() {
                files.push(path);
            }
        }
        if files.is_empty() {
            return Err(CaptureError::NoImages {
                path: folder.to_owned(),
                extensions: IMAGE_EXTENSIONS.join(", "),
            });
        }
        files.sort_by(|a, b| a.file_name().cmp(&b.file_name()));
        Ok(ImageFolderSource {
            folder: folder.to_owned(),
            files,
            seq: ImageSequence::new(processing_width, interval),
        })
    }

    /// The files that will be read, in order.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }
}

impl FrameSource for ImageFolderSource {
    fn next_frame(&mut self) -> Result<Option<Frame>, CaptureError> {
        let files = &self.files;
        Ok(self
            .seq
            .advance(files.len(), |i| files[i].as_path())
            .map(|(_, f)| f))
    }

    fn describe(&self) -> String {
        format!(
            "image folder {} ({} images)",
            self.folder.display(),
            self.files.len()
        )
    }

    fn skipped(&self) -> u64 {
        self.seq.skipped
    }
}

/// The rows of a labels CSV in walk order ([`Dataset::in_walk_order`]).
#[derive(Debug)]
pub struct LabelsSource {
    csv: PathBuf,
    rows: Vec<LabelledFrame>,
    current: Option<usize>,
    seq: ImageSequence,
}

impl LabelsSource {
    /// Load the CSV (not the images); fails if it cannot be loaded.
    pub fn open(
        csv: &Path,
        processing_width: u32,
        interval: Duration,
    ) -> Result<Self, CaptureError> {
        let dataset = Dataset::load(csv)?;
        Ok(Self::from_dataset(
            csv,
            &dataset,
            processing_width,
            interval,
        ))
    }

    /// Replay an already loaded (possibly filtered) data set.
    pub fn from_dataset(
        name: &Path,
        dataset: &Dataset,
        processing_width: u32,
        interval: Duration,
    ) -> Self {
        LabelsSource {
            csv: name.to_owned(),
            rows: dataset.in_walk_order().into_iter().cloned().collect(),
            current: None,
            seq: ImageSequence::new(processing_width, interval),
        }
    }

    /// The next frame with the row it came from.
    pub fn next_labelled(&mut self) -> Result<Option<(Frame, &LabelledFrame)>, CaptureError> {
        match self.next_frame()? {
            Some(frame) => Ok(self.current_row().map(|row| (frame, row))),
            None => Ok(None),
        }
    }

    /// The rows in replay order.
    pub fn rows(&self) -> &[LabelledFrame] {
        &self.rows
    }
}

impl FrameSource for LabelsSource {
    fn next_frame(&mut self) -> Result<Option<Frame>, CaptureError> {
        let rows = &self.rows;
        match self.seq.advance(rows.len(), |i| rows[i].path.as_path()) {
            Some((index, frame)) => {
                self.current = Some(index);
                Ok(Some(frame))
            }
            None => {
                self.current = None;
                Ok(None)
            }
        }
    }

    fn describe(&self) -> String {
        format!("labels {} ({} rows)", self.csv.display(), self.rows.len())
    }

    fn skipped(&self) -> u64 {
        self.seq.skipped
    }

    fn current_row(&self) -> Option<&LabelledFrame> {
        self.current.and_then(|i| self.rows.get(i))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{GrayImage, Luma};

    fn write_png(dir: &Path, name: &str, value: u8, w: u32, h: u32) {
        GrayImage::from_pixel(w, h, Luma([value]))
            .save(dir.join(name))
            .unwrap();
    }

    fn drain(src: &mut dyn FrameSource) -> Vec<Frame> {
        let mut out = Vec::new();
        while let Some(f) = src.next_frame().unwrap() {
            out.push(f);
        }
        out
    }

    #[test]
    fn folder_is_read_in_name_order_resized_and_stamped() {
        let dir = tempfile::tempdir().unwrap();
        write_png(dir.path(), "b.png", 20, 640, 360);
        write_png(dir.path(), "a.png", 10, 640, 360);
        write_png(dir.path(), "c.PNG", 30, 640, 360);
        std::fs::write(dir.path().join("notes.txt"), "not an image").unwrap();
        let mut src = ImageFolderSource::open(dir.path(), 320, Duration::from_millis(500)).unwrap();
        let frames = drain(&mut src);
        let values: Vec<u8> = frames.iter().map(|f| f.gray.get_pixel(0, 0).0[0]).collect();
        assert_eq!(values, [10, 20, 30]);
        assert!(frames.iter().all(|f| f.gray.dimensions() == (320, 180)));
        let seqs: Vec<u64> = frames.iter().map(|f| f.seq).collect();
        assert_eq!(seqs, [0, 1, 2]);
        assert_eq!(frames[2].captured_at, Duration::from_secs(1));
        assert!(src.describe().contains("3 images"));
    }

    #[test]
    fn an_undecodable_image_is_skipped_not_fatal() {
        let dir = tempfile::tempdir().unwrap();
        write_png(dir.path(), "1.png", 10, 32, 32);
        std::fs::write(dir.path().join("2.jpg"), [0xFF, 0xD8, 0xFF, 0x00, 1, 2]).unwrap();
        write_png(dir.path(), "3.png", 30, 32, 32);
        let mut src = ImageFolderSource::open(dir.path(), 0, Duration::from_secs(1)).unwrap();
        let frames = drain(&mut src);
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[1].seq, 1);
        assert_eq!(src.skipped(), 1);
    }

    #[test]
    fn missing_or_empty_folder_is_an_error_naming_it() {
        let err = ImageFolderSource::open(Path::new("/nonexistent/walk"), 0, Duration::ZERO)
            .unwrap_err()
            .to_string();
        assert!(err.contains("/nonexistent/walk"), "{err}");
        let dir = tempfile::tempdir().unwrap();
        let err = ImageFolderSource::open(dir.path(), 0, Duration::ZERO)
            .unwrap_err()
            .to_string();
        assert!(err.contains("no images"), "{err}");
    }

    #[test]
    fn labels_replay_in_walk_order_with_their_rows() {
        let dir = tempfile::tempdir().unwrap();
        for (name, v) in [("k1.png", 1), ("k2.png", 2), ("h1.png", 3)] {
            write_png(dir.path(), name, v, 16, 16);
        }
        let csv = dir.path().join("labels.csv");
        std::fs::write(
            &csv,
            "path,place,clip,frame\nh1.png,hall,h,1\nk2.png,kitchen,k,2\nmissing.png,kitchen,k,3\nk1.png,kitchen,k,1\n",
        )
        .unwrap();
        let mut src = LabelsSource::open(&csv, 320, Duration::from_secs(1)).unwrap();
        let mut got = Vec::new();
        while let Some((frame, row)) = src.next_labelled().unwrap() {
            got.push((
                frame.gray.get_pixel(0, 0).0[0],
                row.get("place").unwrap().to_owned(),
            ));
        }
        assert_eq!(
            got,
            [
                (3, "hall".to_owned()),
                (1, "kitchen".to_owned()),
                (2, "kitchen".to_owned())
            ]
        );
        assert_eq!(src.skipped(), 1);
        assert!(src.current_row().is_none());
    }

    #[test]
    fn missing_labels_file_is_an_error_naming_it() {
        let err = LabelsSource::open(Path::new("/nonexistent/labels.csv"), 0, Duration::ZERO)
            .unwrap_err()
            .to_string();
        assert!(err.contains("/nonexistent/labels.csv"), "{err}");
    }
}
