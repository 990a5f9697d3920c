//! Filming: a chest camera's view of a panorama (jitter, zoom, roll,
//! exposure, noise and sometimes a slight blur), and the frame of a hand
//! over the lens.

use image::GrayImage;
use rand_chacha::ChaCha8Rng;

use super::random::{chance, gaussish, uniform};
use super::{PANORAMA_HEIGHT, VIEW_HEIGHT, VIEW_WIDTH};

/// Perturbations of a chest camera, per view, drawn uniformly.
/// Vertical jitter (pixels either way): the wearer's gait.
const JITTER_Y: f32 = 10.0;
/// Zoom range: the wearer a little nearer or farther from the wall.
const ZOOM: (f32, f32) = (0.95, 1.05);
/// Roll (degrees either way): the body sways.
const ROLL_DEG: f32 = 1.0;
/// Exposure gain and contrast around mid-grey: auto exposure hunting.
const GAIN: (f32, f32) = (0.85, 1.15);
const CONTRAST: (f32, f32) = (0.85, 1.15);
/// Sensor noise, Gaussian sigma in luma levels.
const NOISE_SIGMA: (f32, f32) = (1.5, 3.5);
/// Share of views with a slight (binomial 3x3, sigma about 0.7) blur. Mild
/// enough that `recognizer::quality` does not call them blurred.
const BLUR_PROBABILITY: f32 = 0.25;
/// A covered frame: a hand over the lens, lit through the fingers at this
/// luma, with a vignette and sensor noise.
const COVERED_LEVEL: (f32, f32) = (6.0, 14.0);
const COVERED_NOISE_SIGMA: f32 = 2.0;

/// Film one view of `pano` with its left edge at `offset`: random jitter,
/// zoom and roll (bilinear), exposure, noise, sometimes a slight blur.
pub(super) fn film(pano: &GrayImage, offset: f32, rng: &mut ChaCha8Rng) -> GrayImage {
    let dy = uniform(rng, (-JITTER_Y, JITTER_Y));
    let scale = 1.0 / uniform(rng, ZOOM);
    let roll = uniform(rng, (-ROLL_DEG, ROLL_DEG)).to_radians();
    let gain = uniform(rng, GAIN);
    let contrast = uniform(rng, CONTRAST);
    let sigma = uniform(rng, NOISE_SIGMA);
    let blur = chance(rng, BLUR_PROBABILITY);

    let (vw, vh) = (VIEW_WIDTH as usize, VIEW_HEIGHT as usize);
    let cx = offset + VIEW_WIDTH as f32 / 2.0;
    let cy = PANORAMA_HEIGHT as f32 / 2.0 + dy;
    let (sin, cos) = roll.sin_cos();
    let mut px = vec![0f32; vw * vh];
    for v in 0..vh {
        let dv = v as f32 + 0.5 - vh as f32 / 2.0;
        for u in 0..vw {
            let du = u as f32 + 0.5 - vw as f32 / 2.0;
            let sx = cx + scale * (cos * du - sin * dv) - 0.5;
            let sy = cy + scale * (sin * du + cos * dv) - 0.5;
            px[v * vw + u] = bilinear(pano, sx, sy);
        }
    }
    if blur {
        px = binomial_blur(&px, vw, vh);
    }
    let out = px
        .iter()
        .map(|&p| {
            let noise = gaussish(rng);
            to_luma(((p - 128.0) * contrast + 128.0) * gain + sigma * noise)
        })
        .collect();
    GrayImage::from_raw(VIEW_WIDTH, VIEW_HEIGHT, out)
        .unwrap_or_else(|| GrayImage::new(VIEW_WIDTH, VIEW_HEIGHT))
}

/// Round and clamp to a luma byte (adding 0.5 and truncating is rounding
/// once the value is clamped non-negative, without a libm call).
pub(super) fn to_luma(v: f32) -> u8 {
    (v.clamp(0.0, 255.0) + 0.5) as u8
}

/// Bilinear sample, coordinates clamped to the image.
fn bilinear(img: &GrayImage, x: f32, y: f32) -> f32 {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let px = img.as_raw();
    let x = x.clamp(0.0, (w - 1) as f32);
    let y = y.clamp(0.0, (h - 1) as f32);
    // Non-negative after the clamp: truncation is floor (and needs no libm
    // call on x86-64 without SSE4.1).
    let (x0, y0) = (x as usize, y as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let at = |xx: usize, yy: usize| f32::from(px[yy * w + xx]);
    let top = at(x0, y0) + fx * (at(x1, y0) - at(x0, y0));
    let bottom = at(x0, y1) + fx * (at(x1, y1) - at(x0, y1));
    top + fy * (bottom - top)
}

/// Separable [1 2 1] / 4 blur (edges clamped).
fn binomial_blur(px: &[f32], w: usize, h: usize) -> Vec<f32> {
    let mut tmp = vec![0f32; px.len()];
    for y in 0..h {
        let row = &px[y * w..(y + 1) * w];
        for x in 0..w {
            let l = row[x.saturating_sub(1)];
            let r = row[(x + 1).min(w - 1)];
            tmp[y * w + x] = 0.25 * l + 0.5 * row[x] + 0.25 * r;
        }
    }
    let mut out = vec![0f32; px.len()];
    for y in 0..h {
        let up = y.saturating_sub(1) * w;
        let down = (y + 1).min(h - 1) * w;
        for x in 0..w {
            out[y * w + x] = 0.25 * tmp[up + x] + 0.5 * tmp[y * w + x] + 0.25 * tmp[down + x];
        }
    }
    out
}

/// A hand over the lens: a dim, near-uniform field with a vignette, a faint
/// light leak from one side and sensor noise.
pub(super) fn covered_frame(rng: &mut ChaCha8Rng) -> GrayImage {
    let level = uniform(rng, COVERED_LEVEL);
    let leak_left = chance(rng, 0.5);
    let (w, h) = (VIEW_WIDTH as f32, VIEW_HEIGHT as f32);
    let r2 = (w / 2.0).powi(2) + (h / 2.0).powi(2);
    let mut out = Vec::with_capacity((VIEW_WIDTH * VIEW_HEIGHT) as usize);
    for y in 0..VIEW_HEIGHT {
        for x in 0..VIEW_WIDTH {
            let dx = x as f32 - w / 2.0;
            let dy = y as f32 - h / 2.0;
            let vignette = 1.0 - 0.4 * (dx * dx + dy * dy) / r2;
            let across = x as f32 / w;
            let leak = 0.2 * if leak_left { 1.0 - across } else { across };
            let noise = gaussish(rng);
            let v = level * (vignette + leak) + COVERED_NOISE_SIGMA * noise;
            out.push(to_luma(v));
        }
    }
    GrayImage::from_raw(VIEW_WIDTH, VIEW_HEIGHT, out)
        .unwrap_or_else(|| GrayImage::new(VIEW_WIDTH, VIEW_HEIGHT))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blur_keeps_a_constant_image() {
        let px = vec![77.0; 12];
        assert!(
            binomial_blur(&px, 4, 3)
                .iter()
                .all(|&v| (v - 77.0).abs() < 1e-4)
        );
    }

    #[test]
    fn bilinear_interpolates_between_pixels() {
        let img = GrayImage::from_raw(2, 1, vec![0, 100]).unwrap();
        assert!((bilinear(&img, 0.25, 0.0) - 25.0).abs() < 1e-4);
        assert_eq!(bilinear(&img, -5.0, 3.0), 0.0);
        assert_eq!(bilinear(&img, 9.0, 0.0), 100.0);
    }
}
