//! Frame quality: is this frame worth recognising? A pure function of the
//! grey pixels, so the daemon can tell the wearer "the camera is covered" or
//! "it is too dark" instead of guessing a room from a useless frame.
//!
//! Three measures, computed on the frame as the recogniser sees it (the
//! processing width, 320 pixels by default; the thresholds were calibrated
//! there):
//! - **mean luma** (0-255): a dark frame has little signal left.
//! - **relative contrast**, the coefficient of variation `std / mean`: a lens
//!   covered by a hand, a pocket or a close wall is near-uniform whatever its
//!   brightness. Dividing by the mean keeps a merely dark (but structured)
//!   scene out of this class: darkening scales `std` and `mean` alike.
//! - **sharpness**, `sqrt(var(Laplacian)) / std`: the high-frequency energy
//!   of the 4-neighbour Laplacian, normalised by the contrast so that
//!   exposure does not matter; defocus and motion blur remove it.
//!
//! Classification order is Dark, Covered, Blurred. A dim frame is Dark
//! whatever else it is: below `dark_mean` a hand over the lens and an unlit
//! room cannot be told apart from the pixels (sensor noise swamps the
//! contrast), and both mean "no picture". Above it, a near-uniform frame is
//! Covered before it is Blurred, since a blank field has no edges to be sharp.
//!
//! # Calibration
//! On all 2473 ie-tower frames (640x360 JPEG, measured at 320x180), and on
//! synthetic bad versions of every one of them (`tests/frame_quality.rs`,
//! `ROOMSENSE_QUALITY_FULL=1`): darkened x0.1; Gaussian-blurred sigma 4 at
//! 640 wide; and a hand over the lens, a near-uniform image of level 8-70
//! with a 40 % radial vignette, a 20 % light leak and sensor noise of sigma 2.
//!
//! | measure   | real min | real p0.5 | real p1 | real p5 | synthetic bad          |
//! |-----------|----------|-----------|---------|---------|------------------------|
//! | mean      | 9.07     | 79.3      | 92.6    | 112.4   | darkened: max 17.9     |
//! | contrast  | 0.061    | 0.135     | 0.153   | 0.210   | hands >= 25: max 0.082 |
//! | sharpness | 0.055    | 0.165     | 0.210   | 0.332   | blurred: p99 0.113, max 0.187 |
//!
//! With the defaults 12 real frames of 2473 (0.49 %) are flagged: 1 Dark,
//! 2 Covered, 9 Blurred. Looked at, they are a black frame, a close-up of
//! the floor, blank walls and motion-smeared stairwells: frames with no
//! landmark in them. Every darkened frame is Dark; every hand is flagged
//! (1648 Covered, the 825 dimmer than `dark_mean` Dark); every blurred frame
//! is flagged (2468 Blurred, 5 blurred blank or black frames Covered/Dark).
//!
//! Caveat: sensor noise raises the Laplacian energy, so a blurred frame from
//! a noisy camera scores sharper (sigma-2 noise added after the blur: median
//! 0.130, 449 of 2473 above the threshold). Re-check `blur_sharpness` on
//! frames from the board's own camera.
//!
//! Invariants: `assess` never panics (an empty or one-pixel image is Dark
//! with mean 0) and keeps no state.

use image::GrayImage;
use serde::{Deserialize, Serialize};

use crate::options::{InvalidValue, check_f64};

/// Mean luma below which a frame is Dark: under every darkened x0.1 frame
/// (max 17.9) with margin for noise, and under every real frame but one
/// black one (real min 9.07, next 35.3).
pub const DEFAULT_DARK_MEAN: f64 = 25.0;
/// Relative contrast (`std / mean`) below which a frame is Covered: over
/// every synthetic hand brighter than `dark_mean` (max 0.082), under all
/// real frames but two blank close-ups (0.061 and 0.0996).
pub const DEFAULT_COVERED_CONTRAST: f64 = 0.10;
/// Sharpness (`sqrt(var(Laplacian)) / std`) below which a frame is Blurred:
/// over the blurred frames' p99 (0.113; the few above are Covered or Dark),
/// under all but 9 real frames (real p0.5 is 0.165).
pub const DEFAULT_BLUR_SHARPNESS: f64 = 0.15;

/// Accepted range of `dark_mean` (luma levels).
pub const DARK_MEAN_RANGE: (f64, f64) = (0.0, 255.0);
/// Accepted range of `covered_contrast`.
pub const COVERED_CONTRAST_RANGE: (f64, f64) = (0.0, 2.0);
/// Accepted range of `blur_sharpness` (white noise is about 4.5).
pub const BLUR_SHARPNESS_RANGE: (f64, f64) = (0.0, 5.0);

/// `[capture.quality]` as written in the config file; 0 disables a test.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QualityOptions {
    /// Mean luma below which a frame is dark. Default [`DEFAULT_DARK_MEAN`].
    pub dark_mean: f64,
    /// `std / mean` below which a frame is covered. Default [`DEFAULT_COVERED_CONTRAST`].
    pub covered_contrast: f64,
    /// Normalised Laplacian energy below which a frame is blurred.
    /// Default [`DEFAULT_BLUR_SHARPNESS`].
    pub blur_sharpness: f64,
}

impl Default for QualityOptions {
    fn default() -> Self {
        QualityOptions {
            dark_mean: DEFAULT_DARK_MEAN,
            covered_contrast: DEFAULT_COVERED_CONTRAST,
            blur_sharpness: DEFAULT_BLUR_SHARPNESS,
        }
    }
}

impl QualityOptions {
    /// Check the thresholds against their ranges (keys relative to the table).
    pub fn validate(&self) -> Result<QualitySpec, InvalidValue> {
        Ok(QualitySpec {
            dark_mean: check_f64("dark_mean", self.dark_mean, DARK_MEAN_RANGE)? as f32,
            covered_contrast: check_f64(
                "covered_contrast",
                self.covered_contrast,
                COVERED_CONTRAST_RANGE,
            )? as f32,
            blur_sharpness: check_f64("blur_sharpness", self.blur_sharpness, BLUR_SHARPNESS_RANGE)?
                as f32,
        })
    }
}

/// Validated thresholds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QualitySpec {
    pub dark_mean: f32,
    pub covered_contrast: f32,
    pub blur_sharpness: f32,
}

impl Default for QualitySpec {
    fn default() -> Self {
        QualitySpec {
            dark_mean: DEFAULT_DARK_MEAN as f32,
            covered_contrast: DEFAULT_COVERED_CONTRAST as f32,
            blur_sharpness: DEFAULT_BLUR_SHARPNESS as f32,
        }
    }
}

/// The verdict on one frame, with the measure that decided it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FrameQuality {
    Ok,
    /// Mean luma below `dark_mean`.
    Dark {
        mean: f32,
    },
    /// Relative contrast below `covered_contrast`.
    Covered {
        contrast: f32,
    },
    /// Sharpness below `blur_sharpness`.
    Blurred {
        sharpness: f32,
    },
    /// The usable picture before again, pixel for pixel: a stalled sensor, a
    /// looping source, or a recognition that finished before the camera's
    /// next frame. Not a new observation (no camera's noise repeats). Set by
    /// the recognizer, never by [`assess`]; an unusable picture's repeat is
    /// unusable again.
    Repeat,
}

impl FrameQuality {
    pub fn is_ok(&self) -> bool {
        matches!(self, FrameQuality::Ok)
    }

    /// Stable lower-case name: ok, dark, covered, blurred, repeat.
    pub fn name(&self) -> &'static str {
        match self {
            FrameQuality::Ok => "ok",
            FrameQuality::Dark { .. } => "dark",
            FrameQuality::Covered { .. } => "covered",
            FrameQuality::Blurred { .. } => "blurred",
            FrameQuality::Repeat => "repeat",
        }
    }
}

impl std::fmt::Display for FrameQuality {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The three measures of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QualityMeasures {
    /// Mean luma, 0-255.
    pub mean: f32,
    /// Standard deviation of luma over mean luma (0 for a black frame).
    pub contrast: f32,
    /// `sqrt(var(Laplacian)) / std` (0 for a uniform frame).
    pub sharpness: f32,
}

/// Measure mean, relative contrast and sharpness.
pub fn measure(gray: &GrayImage) -> QualityMeasures {
    crate::features::avx2::run(
        #[inline(always)]
        || measure_inlined(gray),
    )
}

/// [`measure`], inlined into the AVX2 build where the CPU has it.
#[inline(always)]
fn measure_inlined(gray: &GrayImage) -> QualityMeasures {
    let (w, h) = gray.dimensions();
    let px = gray.as_raw();
    let n = px.len();
    if n == 0 {
        return QualityMeasures {
            mean: 0.0,
            contrast: 0.0,
            sharpness: 0.0,
        };
    }
    // Exact integer sums, as before, but each run of at most ROW_RUN pixels
    // summed in 32 bits first (no run's sum can overflow them) and then added
    // in 64: 32-bit lanes vectorise, 64-bit products did not. The same
    // totals, to the bit (a test holds them to plain 64-bit sums).
    let (mut sum, mut sum2) = (0u64, 0u64);
    for run in px.chunks(ROW_RUN) {
        let (s, s2) = luma_sums(run);
        sum += u64::from(s);
        sum2 += u64::from(s2);
    }
    let mean = sum as f64 / n as f64;
    let var = (sum2 as f64 / n as f64 - mean * mean).max(0.0);
    let std = var.sqrt();
    let contrast = if mean > 0.0 { std / mean } else { 0.0 };

    // Variance of the 4-neighbour Laplacian over the interior pixels.
    let (w, h) = (w as usize, h as usize);
    let (mut lsum, mut lsum2) = (0i64, 0u64);
    let count = if w >= 3 && h >= 3 {
        (w - 2) * (h - 2)
    } else {
        0
    };
    if count > 0 {
        for y in 1..h - 1 {
            let up = &px[(y - 1) * w..y * w];
            let row = &px[y * w..(y + 1) * w];
            let down = &px[(y + 1) * w..(y + 2) * w];
            for x0 in (1..w - 1).step_by(ROW_RUN) {
                let x1 = (x0 + ROW_RUN).min(w - 1);
                let (s, s2) = laplacian_sums(&up[x0..x1], &down[x0..x1], &row[x0 - 1..x1 + 1]);
                lsum += i64::from(s);
                lsum2 += u64::from(s2);
            }
        }
    }
    let sharpness = if count > 0 && std > 0.0 {
        let lmean = lsum as f64 / count as f64;
        let lvar = (lsum2 as f64 / count as f64 - lmean * lmean).max(0.0);
        lvar.sqrt() / std
    } else {
        0.0
    };
    QualityMeasures {
        mean: mean as f32,
        contrast: contrast as f32,
        sharpness: sharpness as f32,
    }
}

/// Pixels summed in 32 bits before their sums go into 64: 1024 * 255^2
/// and 1024 * 1020^2 (a Laplacian's largest square) stay below 2^31.
const ROW_RUN: usize = 1024;

/// Sum and sum of squares of at most [`ROW_RUN`] pixels.
#[inline(always)]
fn luma_sums(px: &[u8]) -> (u32, u32) {
    debug_assert!(px.len() <= ROW_RUN);
    // Wrapping adds, which cannot wrap within a run: the release build's
    // overflow checks would keep the loop scalar.
    px.iter().fold((0u32, 0u32), |(s, s2), &p| {
        let p = u32::from(p);
        (s.wrapping_add(p), s2.wrapping_add(p * p))
    })
}

/// Sum and sum of squares of the 4-neighbour Laplacian along a run of at
/// most [`ROW_RUN`] pixels: `up` and `down` the rows above and below, `row`
/// the run's own row with one pixel more on either side.
#[inline(always)]
fn laplacian_sums(up: &[u8], down: &[u8], row: &[u8]) -> (i32, u32) {
    let n = up.len();
    debug_assert!(n <= ROW_RUN && down.len() == n && row.len() == n + 2);
    let (down, row) = (&down[..n], &row[..n + 2]);
    let (mut s, mut s2) = (0i32, 0u32);
    for x in 0..n {
        let l = i32::from(up[x]) + i32::from(down[x]) + i32::from(row[x]) + i32::from(row[x + 2])
            - 4 * i32::from(row[x + 1]);
        // As above: no run's sum wraps.
        s = s.wrapping_add(l);
        s2 = s2.wrapping_add(l.unsigned_abs() * l.unsigned_abs());
    }
    (s, s2)
}

/// Classify measures against thresholds: Dark, then Covered, then Blurred.
pub fn classify(m: &QualityMeasures, spec: &QualitySpec) -> FrameQuality {
    if m.mean < spec.dark_mean {
        FrameQuality::Dark { mean: m.mean }
    } else if m.contrast < spec.covered_contrast {
        FrameQuality::Covered {
            contrast: m.contrast,
        }
    } else if m.sharpness < spec.blur_sharpness {
        FrameQuality::Blurred {
            sharpness: m.sharpness,
        }
    } else {
        FrameQuality::Ok
    }
}

/// Is this frame worth recognising?
pub fn assess(gray: &GrayImage, spec: &QualitySpec) -> FrameQuality {
    classify(&measure(gray), spec)
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Luma;

    /// A deterministic textured scene: edges, a gradient and a checker.
    fn scene(w: u32, h: u32) -> GrayImage {
        GrayImage::from_fn(w, h, |x, y| {
            let checker = if (x / 8 + y / 8) % 2 == 0 { 60 } else { 0 };
            let grad = (x * 120 / w) as u8;
            Luma([40 + grad + checker])
        })
    }

    /// The measures as plain 64-bit sums pixel by pixel compute them.
    fn measure_in_64_bits(gray: &GrayImage) -> QualityMeasures {
        let (w, h) = (gray.width() as usize, gray.height() as usize);
        let px = gray.as_raw();
        let n = px.len() as f64;
        let sum: u64 = px.iter().map(|&p| u64::from(p)).sum();
        let sum2: u64 = px.iter().map(|&p| u64::from(p) * u64::from(p)).sum();
        let mean = sum as f64 / n;
        let std = (sum2 as f64 / n - mean * mean).max(0.0).sqrt();
        let (mut lsum, mut lsum2, mut count) = (0i64, 0i64, 0i64);
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                let at = |x: usize, y: usize| i64::from(px[y * w + x]);
                let l = at(x, y - 1) + at(x, y + 1) + at(x - 1, y) + at(x + 1, y) - 4 * at(x, y);
                (lsum, lsum2, count) = (lsum + l, lsum2 + l * l, count + 1);
            }
        }
        let lmean = lsum as f64 / count as f64;
        let lvar = (lsum2 as f64 / count as f64 - lmean * lmean).max(0.0);
        QualityMeasures {
            mean: mean as f32,
            contrast: if mean > 0.0 { (std / mean) as f32 } else { 0.0 },
            sharpness: if std > 0.0 {
                (lvar.sqrt() / std) as f32
            } else {
                0.0
            },
        }
    }

    #[test]
    fn run_sums_are_the_plain_64_bit_sums() {
        // Wider than a run (its seams), the worst Laplacians (a 0/255
        // checker), noise, and the processing width.
        let checker = GrayImage::from_fn(2500, 5, |x, y| Luma([255 * ((x + y) % 2) as u8]));
        let mut state = 7u32;
        let noise = GrayImage::from_fn(1100, 9, |_, _| {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            Luma([(state >> 24) as u8])
        });
        for img in [checker, noise, scene(320, 180), scene(3, 3)] {
            let (got, want) = (measure(&img), measure_in_64_bits(&img));
            assert_eq!(
                (
                    got.mean.to_bits(),
                    got.contrast.to_bits(),
                    got.sharpness.to_bits()
                ),
                (
                    want.mean.to_bits(),
                    want.contrast.to_bits(),
                    want.sharpness.to_bits()
                ),
                "{}x{}",
                img.width(),
                img.height()
            );
        }
    }

    fn box_blur(img: &GrayImage, radius: u32, passes: u32) -> GrayImage {
        let mut cur = img.clone();
        let (w, h) = cur.dimensions();
        for _ in 0..passes {
            let src = cur.clone();
            cur = GrayImage::from_fn(w, h, |x, y| {
                let (mut s, mut n) = (0u32, 0u32);
                for dy in 0..=2 * radius {
                    for dx in 0..=2 * radius {
                        let xx = (x + dx).saturating_sub(radius).min(w - 1);
                        let yy = (y + dy).saturating_sub(radius).min(h - 1);
                        s += u32::from(src.get_pixel(xx, yy).0[0]);
                        n += 1;
                    }
                }
                Luma([(s / n) as u8])
            });
        }
        cur
    }

    fn check(img: &GrayImage, expected: fn(&FrameQuality) -> bool) {
        let q = assess(img, &QualitySpec::default());
        assert!(expected(&q), "got {q:?} for {:?}", measure(img));
    }

    #[test]
    fn a_textured_scene_is_ok() {
        check(&scene(320, 180), |q| q.is_ok());
    }

    #[test]
    fn darkened_scene_is_dark() {
        let mut img = scene(320, 180);
        img.pixels_mut().for_each(|p| p.0[0] /= 10);
        check(
            &img,
            |q| matches!(q, FrameQuality::Dark { mean } if *mean < 25.0),
        );
    }

    #[test]
    fn uniform_frames_above_dark_are_covered_at_any_brightness() {
        for v in [30u8, 128, 250] {
            check(&GrayImage::from_pixel(320, 180, Luma([v])), |q| {
                matches!(q, FrameQuality::Covered { .. })
            });
        }
    }

    #[test]
    fn hand_over_the_lens_is_covered() {
        // Dim, with a soft vignette and a little noise.
        let img = GrayImage::from_fn(320, 180, |x, y| {
            let dx = x as f32 - 160.0;
            let dy = y as f32 - 90.0;
            let vignette = 6.0 * (dx * dx + dy * dy) / (160.0 * 160.0 + 90.0 * 90.0);
            let noise = ((x * 7 + y * 13) % 5) as f32 - 2.0;
            Luma([(45.0 - vignette + noise) as u8])
        });
        check(&img, |q| matches!(q, FrameQuality::Covered { .. }));
    }

    #[test]
    fn blurred_scene_is_blurred() {
        let img = box_blur(&scene(320, 180), 3, 3);
        check(&img, |q| matches!(q, FrameQuality::Blurred { .. }));
    }

    #[test]
    fn measures_are_scale_free_for_contrast_and_sharpness() {
        let a = measure(&scene(320, 180));
        let mut half = scene(320, 180);
        half.pixels_mut().for_each(|p| p.0[0] /= 2);
        let b = measure(&half);
        assert!((a.contrast - b.contrast).abs() < 0.02, "{a:?} {b:?}");
        assert!((a.sharpness - b.sharpness).abs() < 0.1, "{a:?} {b:?}");
    }

    #[test]
    fn degenerate_images_do_not_panic() {
        for (w, h) in [(0, 0), (1, 1), (2, 50), (50, 2)] {
            let q = assess(&GrayImage::new(w, h), &QualitySpec::default());
            assert!(matches!(q, FrameQuality::Dark { .. }), "{w}x{h}: {q:?}");
        }
    }

    #[test]
    fn zero_thresholds_disable_the_tests() {
        let off = QualitySpec {
            dark_mean: 0.0,
            covered_contrast: 0.0,
            blur_sharpness: 0.0,
        };
        assert_eq!(
            assess(&GrayImage::from_pixel(8, 8, Luma([3])), &off),
            FrameQuality::Ok
        );
    }

    #[test]
    fn options_validate() {
        assert_eq!(
            QualityOptions::default().validate().unwrap(),
            QualitySpec::default()
        );
        let bad = QualityOptions {
            covered_contrast: 3.0,
            ..QualityOptions::default()
        };
        let err = bad.validate().unwrap_err();
        assert_eq!(err.key, "covered_contrast");
        assert!(err.to_string().contains("0 to 2"), "{err}");
    }
}
