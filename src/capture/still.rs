//! Still images from files: JPEG (the Y plane, decoded straight to luma, as a
//! camera's MJPEG frame would be) and anything else `image` reads (converted
//! with BT.601 weights).
//!
//! Errors name the file and say what was wrong with it.

use std::path::{Path, PathBuf};

use image::GrayImage;
use zune_jpeg::JpegDecoder;
use zune_jpeg::zune_core::bytestream::ZCursor;
use zune_jpeg::zune_core::colorspace::ColorSpace;
use zune_jpeg::zune_core::options::DecoderOptions;

use crate::frame::gray_from_rgb;

#[derive(Debug, thiserror::Error)]
pub enum StillError {
    #[error("cannot read image {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot decode image {path}: {reason}")]
    Decode { path: PathBuf, reason: String },
}

/// Decode an image file to luma.
pub fn decode_gray_file(path: &Path) -> Result<GrayImage, StillError> {
    let bytes = std::fs::read(path).map_err(|source| StillError::Read {
        path: path.to_owned(),
        source,
    })?;
    decode_gray(&bytes).map_err(|reason| StillError::Decode {
        path: path.to_owned(),
        reason,
    })
}

/// Decode an in-memory image (JPEG fast path, other formats through `image`).
pub fn decode_gray(bytes: &[u8]) -> Result<GrayImage, String> {
    if bytes.starts_with(&[0xFF, 0xD8]) {
        return decode_jpeg_luma(bytes);
    }
    let img = image::load_from_memory(bytes).map_err(|e| e.to_string())?;
    let rgb = img.to_rgb8();
    Ok(gray_from_rgb(rgb.width(), rgb.height(), rgb.as_raw()))
}

/// JPEG to its luma plane, without a round trip through RGB.
pub fn decode_jpeg_luma(bytes: &[u8]) -> Result<GrayImage, String> {
    let options = DecoderOptions::default().jpeg_set_out_colorspace(ColorSpace::Luma);
    let mut decoder = JpegDecoder::new_with_options(ZCursor::new(bytes), options);
    let pixels = decoder.decode().map_err(|e| format!("{e:?}"))?;
    let info = decoder.info().ok_or("jpeg without a frame header")?;
    let (w, h) = (u32::from(info.width), u32::from(info.height));
    if w == 0 || h == 0 {
        return Err(format!("jpeg of zero size {w}x{h}"));
    }
    GrayImage::from_raw(w, h, pixels)
        .ok_or_else(|| format!("jpeg decoded to the wrong number of pixels for {w}x{h}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::ImageEncoder;

    #[test]
    fn jpeg_luma_matches_png_luma_closely() {
        // A smooth gradient survives JPEG with small error.
        let rgb = image::RgbImage::from_fn(64, 32, |x, y| {
            image::Rgb([(x * 4) as u8, (y * 8) as u8, 128])
        });
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 95)
            .encode_image(&rgb)
            .unwrap();
        let mut png = Vec::new();
        image::codecs::png::PngEncoder::new(&mut png)
            .write_image(rgb.as_raw(), 64, 32, image::ExtendedColorType::Rgb8)
            .unwrap();
        let a = decode_gray(&jpeg).unwrap();
        let b = decode_gray(&png).unwrap();
        assert_eq!(a.dimensions(), (64, 32));
        let max_diff = a
            .pixels()
            .zip(b.pixels())
            .map(|(p, q)| p.0[0].abs_diff(q.0[0]))
            .max()
            .unwrap();
        assert!(max_diff <= 6, "max diff {max_diff}");
    }

    #[test]
    fn truncated_jpeg_is_an_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("broken.jpg");
        std::fs::write(&p, [0xFF, 0xD8, 0xFF, 0xE0, 0, 16]).unwrap();
        let err = decode_gray_file(&p).unwrap_err().to_string();
        assert!(err.contains("broken.jpg"), "{err}");
    }

    #[test]
    fn missing_file_is_an_error_naming_the_file() {
        let err = decode_gray_file(Path::new("/nonexistent/x.png"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("/nonexistent/x.png"), "{err}");
    }
}
