//! The `[capture]` configuration section: [`CaptureOptions`] as serde reads
//! it, validated once into the [`CaptureSpec`] the sources trust.
//!
//! Invariant: every value in a `CaptureSpec` is inside the range documented
//! on its key, so sources never re-check them; `validate` names a bad key
//! relative to the section (`fps`, `quality.dark_mean`) with the value and
//! the accepted range.
//!
//! `[capture.quality]` is read here because that is where the config file
//! has always kept it, but the thresholds are the recogniser's quality gate
//! ([`crate::recognizer::quality`]): no source looks at them.

use std::path::PathBuf;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::options::{InvalidValue, check_f64};
use crate::recognizer::quality::{QualityOptions, QualitySpec};

/// Default camera node: the first V4L2 capture device on the board.
pub const DEFAULT_DEVICE: &str = "/dev/video0";
/// Default capture width: the enrolled ie-tower frames are 640x360, and the
/// camera should see the scene at the same resolution and aspect ratio.
pub const DEFAULT_WIDTH: u32 = 640;
/// Default capture height (16:9, like the enrolled frames).
pub const DEFAULT_HEIGHT: u32 = 360;
/// Default camera rate. The recogniser runs at a few frames per second and
/// the newest-wins hand-off drops the rest, so 15 fps keeps the newest frame
/// at most ~67 ms old while halving USB traffic and MJPEG decoding against 30.
pub const DEFAULT_FPS: u32 = 15;
/// Default processing width: frames are downscaled to 320 pixels wide (the
/// dense-SIFT grid is tuned for it; 640 -> 320 is an exact 2x2 box filter).
pub const DEFAULT_PROCESSING_WIDTH: u32 = 320;
/// Default rate given to image folders and labels CSVs: the data sets are
/// cut from video at 1 frame per second.
pub const DEFAULT_IMAGE_FPS: f64 = 1.0;
/// First pause before reopening a lost camera (mini-redis `accept`: 1 s).
pub const DEFAULT_REOPEN_MIN_SECS: f64 = 1.0;
/// Longest pause between reopen attempts (mini-redis: doubling up to 64 s).
/// A camera that comes back is found again within about a minute, and a
/// missing one costs one failed `open` per minute.
pub const DEFAULT_REOPEN_MAX_SECS: f64 = 64.0;

/// Accepted camera widths and heights.
pub const SIZE_RANGE: (u32, u32) = (16, 8192);
/// Accepted camera frame rates.
pub const FPS_RANGE: (u32, u32) = (1, 240);
/// Accepted image-folder rates.
pub const IMAGE_FPS_RANGE: (f64, f64) = (0.001, 1000.0);
/// Accepted reopen pauses, in seconds.
pub const REOPEN_SECS_RANGE: (f64, f64) = (0.001, 3600.0);

/// Which pixel format to ask the camera for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum FormatChoice {
    /// YUYV when the camera offers the size and rate in it (no decoding,
    /// no compression artefacts), otherwise MJPEG.
    #[default]
    Auto,
    /// Motion JPEG only.
    Mjpeg,
    /// Packed YUV 4:2:2 only.
    Yuyv,
}

/// The `[capture]` section as written in the config file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CaptureOptions {
    /// Camera device node. Default [`DEFAULT_DEVICE`].
    pub device: PathBuf,
    /// `"auto"`, `"mjpeg"` or `"yuyv"`. Default `"auto"` (see [`FormatChoice::Auto`]).
    pub format: FormatChoice,
    /// Requested camera width; the nearest size the camera offers is used.
    /// Default [`DEFAULT_WIDTH`].
    pub width: u32,
    /// Requested camera height. Default [`DEFAULT_HEIGHT`].
    pub height: u32,
    /// Requested camera frame rate. Default [`DEFAULT_FPS`].
    pub fps: u32,
    /// Removed: frames are always processed at the width the site was
    /// enrolled at (the key was overwritten by it). Still parsed, so that a
    /// config that sets it gets an error saying so rather than "unknown key".
    #[serde(skip_serializing_if = "Option::is_none")]
    pub processing_width: Option<u32>,
    /// Frames per second assumed for image folders and labels CSVs, which
    /// carry no timestamps. Default [`DEFAULT_IMAGE_FPS`].
    pub image_fps: f64,
    /// First pause before reopening a lost camera, doubled after each failed
    /// attempt. Default [`DEFAULT_REOPEN_MIN_SECS`].
    pub reopen_backoff_min_secs: f64,
    /// Longest pause between reopen attempts. Default [`DEFAULT_REOPEN_MAX_SECS`].
    pub reopen_backoff_max_secs: f64,
    /// Frame quality thresholds (`[capture.quality]`).
    pub quality: QualityOptions,
}

impl Default for CaptureOptions {
    fn default() -> Self {
        CaptureOptions {
            device: PathBuf::from(DEFAULT_DEVICE),
            format: FormatChoice::Auto,
            width: DEFAULT_WIDTH,
            height: DEFAULT_HEIGHT,
            fps: DEFAULT_FPS,
            processing_width: None,
            image_fps: DEFAULT_IMAGE_FPS,
            reopen_backoff_min_secs: DEFAULT_REOPEN_MIN_SECS,
            reopen_backoff_max_secs: DEFAULT_REOPEN_MAX_SECS,
            quality: QualityOptions::default(),
        }
    }
}

/// Reopen pauses: `min`, doubled after every failed attempt, capped at `max`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BackoffSpec {
    pub min: Duration,
    pub max: Duration,
}

impl Default for BackoffSpec {
    fn default() -> Self {
        BackoffSpec {
            min: Duration::from_secs_f64(DEFAULT_REOPEN_MIN_SECS),
            max: Duration::from_secs_f64(DEFAULT_REOPEN_MAX_SECS),
        }
    }
}

/// What the camera is asked for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CameraSpec {
    pub device: PathBuf,
    pub format: FormatChoice,
    pub width: u32,
    pub height: u32,
    pub fps: u32,
}

/// Validated capture settings.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptureSpec {
    pub camera: CameraSpec,
    /// Width every source resizes to (0 = keep): a site's width, set with
    /// [`CaptureSpec::at_width`] by whoever opens a source for a site;
    /// [`DEFAULT_PROCESSING_WIDTH`] from the config (it has no such key).
    pub processing_width: u32,
    /// Time between two images of a folder or labels CSV.
    pub image_interval: Duration,
    pub backoff: BackoffSpec,
    pub quality: QualitySpec,
}

impl CaptureSpec {
    /// The same settings, resizing frames to `processing_width` (a site's:
    /// descriptors are only comparable at the width it was enrolled at).
    pub fn at_width(&self, processing_width: u32) -> CaptureSpec {
        CaptureSpec {
            processing_width,
            ..self.clone()
        }
    }
}

impl Default for CaptureSpec {
    /// The spec of [`CaptureOptions::default`] (a test checks they agree).
    fn default() -> Self {
        CaptureSpec {
            camera: CameraSpec {
                device: PathBuf::from(DEFAULT_DEVICE),
                format: FormatChoice::Auto,
                width: DEFAULT_WIDTH,
                height: DEFAULT_HEIGHT,
                fps: DEFAULT_FPS,
            },
            processing_width: DEFAULT_PROCESSING_WIDTH,
            image_interval: Duration::from_secs_f64(1.0 / DEFAULT_IMAGE_FPS),
            backoff: BackoffSpec::default(),
            quality: QualitySpec::default(),
        }
    }
}

pub(crate) fn check_u32(key: &str, value: u32, (lo, hi): (u32, u32)) -> Result<u32, InvalidValue> {
    if (lo..=hi).contains(&value) {
        Ok(value)
    } else {
        Err(InvalidValue::new(
            key,
            format!("is {value}, expected {lo} to {hi}"),
        ))
    }
}

impl CaptureOptions {
    /// Check every value against its range and build the spec.
    pub fn validate(&self) -> Result<CaptureSpec, InvalidValue> {
        if self.device.as_os_str().is_empty() {
            return Err(InvalidValue::new(
                "device",
                "is empty, expected a device path such as /dev/video0",
            ));
        }
        let width = check_u32("width", self.width, SIZE_RANGE)?;
        let height = check_u32("height", self.height, SIZE_RANGE)?;
        let fps = check_u32("fps", self.fps, FPS_RANGE)?;
        if self.processing_width.is_some() {
            return Err(InvalidValue::new(
                "processing_width",
                "is no longer a setting: frames are processed at the width the site was \
                 enrolled at (`roomsense train-codebook --width`); remove the key",
            ));
        }
        let image_fps = check_f64("image_fps", self.image_fps, IMAGE_FPS_RANGE)?;
        let min = check_f64(
            "reopen_backoff_min_secs",
            self.reopen_backoff_min_secs,
            REOPEN_SECS_RANGE,
        )?;
        let max = check_f64(
            "reopen_backoff_max_secs",
            self.reopen_backoff_max_secs,
            REOPEN_SECS_RANGE,
        )?;
        if max < min {
            return Err(InvalidValue::new(
                "reopen_backoff_max_secs",
                format!(
                    "is {max}, expected at least reopen_backoff_min_secs ({min}) and at most {}",
                    REOPEN_SECS_RANGE.1
                ),
            ));
        }
        let quality = self.quality.validate().map_err(|e| e.within("quality"))?;
        Ok(CaptureSpec {
            camera: CameraSpec {
                device: self.device.clone(),
                format: self.format,
                width,
                height,
                fps,
            },
            processing_width: DEFAULT_PROCESSING_WIDTH,
            image_interval: Duration::from_secs_f64(1.0 / image_fps),
            backoff: BackoffSpec {
                min: Duration::from_secs_f64(min),
                max: Duration::from_secs_f64(max),
            },
            quality,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_rejects(toml_body: &str, key: &str, mentions: &[&str]) {
        let opts: CaptureOptions = toml::from_str(toml_body).unwrap();
        let err = opts.validate().unwrap_err();
        assert_eq!(err.key, key, "{err}");
        let msg = err.to_string();
        for m in mentions {
            assert!(msg.contains(m), "{msg:?} should mention {m:?}");
        }
    }

    #[test]
    fn defaults_are_valid() {
        let spec = CaptureOptions::default().validate().unwrap();
        assert_eq!(spec.processing_width, 320);
        assert_eq!(spec.image_interval, Duration::from_secs(1));
        assert_eq!(spec.backoff.min, Duration::from_secs(1));
        assert_eq!(spec.backoff.max, Duration::from_secs(64));
        assert_eq!(spec, CaptureSpec::default());
    }

    #[test]
    fn empty_section_is_the_defaults() {
        let opts: CaptureOptions = toml::from_str("").unwrap();
        assert_eq!(opts, CaptureOptions::default());
    }

    #[test]
    fn keys_parse() {
        let opts: CaptureOptions = toml::from_str(
            "device = \"/dev/video2\"\nformat = \"yuyv\"\nwidth = 1280\nheight = 720\nfps = 30\n\
             image_fps = 2.0\n[quality]\ndark_mean = 20.0\n",
        )
        .unwrap();
        let spec = opts.validate().unwrap();
        assert_eq!(spec.camera.format, FormatChoice::Yuyv);
        assert_eq!(spec.processing_width, DEFAULT_PROCESSING_WIDTH);
        assert_eq!(spec.at_width(0).processing_width, 0);
        assert_eq!(spec.image_interval, Duration::from_millis(500));
        assert_eq!(spec.quality.dark_mean, 20.0);
    }

    #[test]
    fn unknown_keys_are_errors() {
        assert!(toml::from_str::<CaptureOptions>("fsp = 30").is_err());
        assert!(toml::from_str::<CaptureOptions>("format = \"h264\"").is_err());
        assert!(toml::from_str::<CaptureOptions>("[quality]\ndark = 3.0").is_err());
    }

    #[test]
    fn out_of_range_values_name_key_value_and_range() {
        check_rejects("fps = 0", "fps", &["0", "1 to 240"]);
        check_rejects("width = 5", "width", &["5", "16 to 8192"]);
        check_rejects(
            "processing_width = 320",
            "processing_width",
            &["no longer a setting", "the width the site was enrolled at"],
        );
        check_rejects("image_fps = -1.0", "image_fps", &["-1"]);
        check_rejects(
            "reopen_backoff_min_secs = 10.0\nreopen_backoff_max_secs = 2.0",
            "reopen_backoff_max_secs",
            &["2", "10"],
        );
        check_rejects(
            "[quality]\ndark_mean = 300.0",
            "quality.dark_mean",
            &["300"],
        );
        check_rejects("device = \"\"", "device", &["empty"]);
    }
}
