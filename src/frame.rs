//! The shared vocabulary of the pipeline: a [`Frame`] is one owned grey image
//! at the processing size, with its sequence number and capture time.
//!
//! Every source (camera, video file, image folder, labels CSV) ends in the
//! same two steps, [`gray_from_rgb`] (or the Y plane straight from the camera)
//! and [`resize_to_width`], so that enrolment, evaluation and the live daemon
//! compute descriptors from identically prepared pixels.
//!
//! Invariants: a `Frame`'s image is never empty; pixels are BT.601 luma
//! (the Y' plane of the camera's YCbCr), which is what YUYV and JPEG carry.

use std::time::Duration;

use image::GrayImage;

/// One grey frame at the processing size, owned by whoever holds it.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Position in the stream, starting at 0 and counting every frame the
    /// source produced (dropped frames leave gaps downstream).
    pub seq: u64,
    /// Time since the source started: the media timestamp for a recording,
    /// monotonic time since opening for a camera.
    pub captured_at: Duration,
    /// BT.601 luma at the processing width.
    pub gray: GrayImage,
}

/// BT.601 luma weights scaled by 2^16, as the camera's YCbCr uses them.
const LUMA_R: u32 = 19_595; // 0.299
const LUMA_G: u32 = 38_470; // 0.587
const LUMA_B: u32 = 7_471; // 0.114

/// Convert interleaved RGB8 to BT.601 luma (rounded), the grey a camera's Y
/// plane would have held.
pub fn gray_from_rgb(width: u32, height: u32, rgb: &[u8]) -> GrayImage {
    debug_assert_eq!(rgb.len(), (width * height * 3) as usize);
    let luma = rgb
        .chunks_exact(3)
        .map(|p| {
            let y = LUMA_R * u32::from(p[0]) + LUMA_G * u32::from(p[1]) + LUMA_B * u32::from(p[2]);
            ((y + (1 << 15)) >> 16) as u8
        })
        .collect();
    GrayImage::from_raw(width, height, luma).unwrap_or_else(|| GrayImage::new(width, height))
}

/// Height of an image of `width` x `height` resized to `target_width`,
/// keeping the aspect ratio (rounded, at least 1).
pub fn scaled_height(width: u32, height: u32, target_width: u32) -> u32 {
    let h = (u64::from(height) * u64::from(target_width) + u64::from(width) / 2) / u64::from(width);
    h.max(1) as u32
}

/// Resize to `target_width` (aspect kept) by area averaging: every output
/// pixel is the mean of the input area it covers. For the usual integer
/// factors (640 -> 320) this is an exact box filter, which avoids the aliasing
/// a point sampler would feed into the gradient histograms. Images already at
/// or below the target width are returned unchanged (never upsampled).
pub fn resize_to_width(gray: &GrayImage, target_width: u32) -> GrayImage {
    let (w, h) = gray.dimensions();
    if target_width == 0 || w <= target_width {
        return gray.clone();
    }
    let th = scaled_height(w, h, target_width);
    let src = gray.as_raw();
    let spans_x = area_spans(w, target_width);
    let spans_y = area_spans(h, th);
    let mut out = Vec::with_capacity((target_width * th) as usize);
    let mut row_acc = vec![0f32; target_width as usize];
    for span_y in &spans_y {
        row_acc.iter_mut().for_each(|v| *v = 0.0);
        for &(sy, wy) in &span_y.taps {
            let row = &src[(sy * w) as usize..((sy + 1) * w) as usize];
            for (acc, span_x) in row_acc.iter_mut().zip(&spans_x) {
                let mut s = 0.0;
                for &(sx, wx) in &span_x.taps {
                    s += wx * f32::from(row[sx as usize]);
                }
                *acc += wy * s;
            }
        }
        out.extend(row_acc.iter().map(|v| v.round().clamp(0.0, 255.0) as u8));
    }
    GrayImage::from_raw(target_width, th, out).unwrap_or_else(|| GrayImage::new(target_width, th))
}

/// The input pixels (index, weight) one output pixel averages over.
struct AreaSpan {
    taps: Vec<(u32, f32)>,
}

fn area_spans(src_len: u32, dst_len: u32) -> Vec<AreaSpan> {
    let scale = f64::from(src_len) / f64::from(dst_len);
    (0..dst_len)
        .map(|i| {
            let start = f64::from(i) * scale;
            let end = (start + scale).min(f64::from(src_len));
            let mut taps = Vec::new();
            let mut p = start.floor() as u32;
            while f64::from(p) < end && p < src_len {
                let lo = start.max(f64::from(p));
                let hi = end.min(f64::from(p + 1));
                if hi > lo {
                    taps.push((p, ((hi - lo) / scale) as f32));
                }
                p += 1;
            }
            AreaSpan { taps }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn halving_is_a_two_by_two_mean() {
        let img = GrayImage::from_raw(4, 2, vec![0, 10, 20, 30, 40, 50, 60, 70]).unwrap();
        let out = resize_to_width(&img, 2);
        assert_eq!(out.dimensions(), (2, 1));
        // (0+10+40+50)/4 = 25, (20+30+60+70)/4 = 45
        assert_eq!(out.as_raw(), &vec![25, 45]);
    }

    #[test]
    fn no_upsampling() {
        let img = GrayImage::new(100, 50);
        assert_eq!(resize_to_width(&img, 320).dimensions(), (100, 50));
    }

    #[test]
    fn aspect_is_kept() {
        assert_eq!(scaled_height(640, 360, 320), 180);
        assert_eq!(scaled_height(1920, 1080, 320), 180);
        assert_eq!(scaled_height(1000, 1, 10), 1);
    }

    #[test]
    fn constant_image_stays_constant_at_any_ratio() {
        let img = GrayImage::from_pixel(641, 359, image::Luma([77]));
        let out = resize_to_width(&img, 320);
        assert!(out.pixels().all(|p| p.0[0] == 77));
    }

    #[test]
    fn luma_weights_match_bt601() {
        let g = gray_from_rgb(3, 1, &[255, 0, 0, 0, 255, 0, 255, 255, 255]);
        assert_eq!(g.as_raw(), &vec![76, 150, 255]);
    }

    #[test]
    fn grey_replicated_to_rgb_is_its_own_luma() {
        // Decoding takes a grey image as it is on the strength of this.
        let grey: Vec<u8> = (0..=255).collect();
        let rgb: Vec<u8> = grey.iter().flat_map(|&l| [l, l, l]).collect();
        assert_eq!(gray_from_rgb(256, 1, &rgb).as_raw(), &grey);
    }
}
