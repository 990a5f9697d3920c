//! Still images from files: JPEG (the Y plane, decoded straight to luma, as a
//! camera's MJPEG frame would be) and anything else `image` reads (converted
//! with BT.601 weights).
//!
//! Motion JPEG from UVC cameras and old AVI recordings often leaves out the
//! Huffman tables (the "AVI1" convention: every frame uses the standard
//! tables of ITU-T T.81 Annex K.3, so they are not repeated); they are put
//! back before decoding ([`with_default_huffman_tables`]).
//!
//! Errors name the file and say what was wrong with it.
//!
//! Bounds (images are outside bytes): an image wider or taller than
//! [`MAX_IMAGE_SIDE`] is refused from its header, before any pixel buffer is
//! allocated (a 30 KB JPEG may claim 16384x16384: 256 MB of luma); a JPEG
//! with no end-of-image marker after its last scan (a truncated file or
//! frame) is an error rather than a frame the decoder silently pads with grey.

use std::borrow::Cow;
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

/// The widest or tallest image decoded: 4K camera frames fit; a site's
/// frames are downscaled to a few hundred pixels anyway.
pub const MAX_IMAGE_SIDE: u32 = 4096;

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
    let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| e.to_string())?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    // RGBA8 of the largest allowed image, plus the decoder's own buffers.
    limits.max_alloc = Some(2 * 4 * u64::from(MAX_IMAGE_SIDE) * u64::from(MAX_IMAGE_SIDE));
    reader.limits(limits);
    let img = reader.decode().map_err(|e| e.to_string())?;
    // Grey and RGB8 images are taken as they are; `to_rgb8` converted them
    // pixel by pixel through f32 (7 M instructions a 320x180 frame, more
    // than decoding it) into bytes whose luma is the same: grey replicated
    // to RGB and back is itself, the weights summing to 2^16 (a test).
    let rgb = match img {
        image::DynamicImage::ImageLuma8(gray) => return Ok(gray),
        other => other.into_rgb8(),
    };
    Ok(gray_from_rgb(rgb.width(), rgb.height(), rgb.as_raw()))
}

/// JPEG to its luma plane, without a round trip through RGB.
pub fn decode_jpeg_luma(bytes: &[u8]) -> Result<GrayImage, String> {
    let bytes = with_default_huffman_tables(bytes);
    let side = MAX_IMAGE_SIDE as usize;
    let options = DecoderOptions::default()
        .jpeg_set_out_colorspace(ColorSpace::Luma)
        .set_max_width(side)
        .set_max_height(side);
    // Not the decoder's strict mode: it refuses ffmpeg's and cameras' MJPEG
    // frames over details that do not matter here.
    if !ends_after_last_scan(&bytes) {
        return Err("jpeg is cut short (no end-of-image marker after its last scan)".into());
    }
    let mut decoder = JpegDecoder::new_with_options(ZCursor::new(&bytes[..]), options);
    decoder.decode_headers().map_err(|e| format!("{e:?}"))?;
    if let Some(info) = decoder.info()
        && (u32::from(info.width) > MAX_IMAGE_SIDE || u32::from(info.height) > MAX_IMAGE_SIDE)
    {
        return Err(format!(
            "jpeg of {}x{} is larger than {MAX_IMAGE_SIDE}x{MAX_IMAGE_SIDE}",
            info.width, info.height
        ));
    }
    let pixels = decoder.decode().map_err(|e| format!("{e:?}"))?;
    let info = decoder.info().ok_or("jpeg without a frame header")?;
    let (w, h) = (u32::from(info.width), u32::from(info.height));
    if w == 0 || h == 0 {
        return Err(format!("jpeg of zero size {w}x{h}"));
    }
    GrayImage::from_raw(w, h, pixels)
        .ok_or_else(|| format!("jpeg decoded to the wrong number of pixels for {w}x{h}"))
}

/// Whether an end-of-image marker (FF D9) follows the last start of scan
/// (FF DA). In entropy-coded data FF is always followed by 00 or a restart
/// marker, so FF D9 after the scan is the real end (thumbnails in EXIF come
/// before the main image's scan).
fn ends_after_last_scan(jpeg: &[u8]) -> bool {
    let Some(sos) = jpeg.windows(2).rposition(|w| w == [0xFF, 0xDA]) else {
        return false;
    };
    jpeg[sos..].windows(2).any(|w| w == [0xFF, 0xD9])
}

/// The standard Huffman tables (T.81 Annex K.3, Tables K.3-K.6) as one DHT
/// segment: DC luminance, AC luminance, DC chrominance, AC chrominance.
#[rustfmt::skip]
const DEFAULT_DHT: &[u8] = &[
    0xFF, 0xC4, 0x01, 0xA2,
    // DC luminance (class 0, id 0): code counts by length, then values.
    0x00, 0, 1, 5, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0,
    0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11,
    // AC luminance (class 1, id 0).
    0x10, 0, 2, 1, 3, 3, 2, 4, 3, 5, 5, 4, 4, 0, 0, 1, 0x7d,
    0x01, 0x02, 0x03, 0x00, 0x04, 0x11, 0x05, 0x12, 0x21, 0x31, 0x41, 0x06, 0x13, 0x51, 0x61, 0x07,
    0x22, 0x71, 0x14, 0x32, 0x81, 0x91, 0xa1, 0x08, 0x23, 0x42, 0xb1, 0xc1, 0x15, 0x52, 0xd1, 0xf0,
    0x24, 0x33, 0x62, 0x72, 0x82, 0x09, 0x0a, 0x16, 0x17, 0x18, 0x19, 0x1a, 0x25, 0x26, 0x27, 0x28,
    0x29, 0x2a, 0x34, 0x35, 0x36, 0x37, 0x38, 0x39, 0x3a, 0x43, 0x44, 0x45, 0x46, 0x47, 0x48, 0x49,
    0x4a, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5a, 0x63, 0x64, 0x65, 0x66, 0x67, 0x68, 0x69,
    0x6a, 0x73, 0x74, 0x75, 0x76, 0x77, 0x78, 0x79, 0x7a, 0x83, 0x84, 0x85, 0x86, 0x87, 0x88, 0x89,
    0x8a, 0x92, 0x93, 0x94, 0x95, 0x96, 0x97, 0x98, 0x99, 0x9a, 0xa2, 0xa3, 0xa4, 0xa5, 0xa6, 0xa7,
    0xa8, 0xa9, 0xaa, 0xb2, 0xb3, 0xb4, 0xb5, 0xb6, 0xb7, 0xb8, 0xb9, 0xba, 0xc2, 0xc3, 0xc4, 0xc5,
    0xc6, 0xc7, 0xc8, 0xc9, 0xca, 0xd2, 0xd3, 0xd4, 0xd5, 0xd6, 0xd7, 0xd8, 0xd9, 0xda, 0xe1, 0xe2,
    0xe3, 0xe4, 0xe5, 0xe6, 0xe7, 0xe8, 0xe9, 0xea, 0xf1, 0xf2, 0xf3, 0xf4, 0xf5, 0xf6, 0xf7, 0xf8,
    0xf9, 0xfa,
    // DC chrominance (class 0, id 1).
    0x01, 0, 3, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0,
    0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11,
    // AC chrominance (class 1, id 1).
    0x11, 0, 2, 1, 2, 4, 4, 3, 4, 7, 5, 4, 4, 0, 1, 2, 0x77,
    0x00, 0x01, 0x02, 0x03, 0x11, 0x04, 0x05, 0x21, 0x31, 0x06, 0x12, 0x41, 0x51, 0x07, 0x61, 0x71,
    0x13, 0x22, 0x32, 0x81, 0x08, 0x14, 0x42, 0x91, 0xa1, 0xb1, 0xc1, 0x09, 0x23, 0x33, 0x52, 0xf0,
    0x15, 0x62, 0x72, 0xd1, 0x0a, 0x16, 0x24, 0x34, 0xe1, 0x25, 0xf1, 0x17, 0x18, 0x19, 0x1a, 0x26,
    0x27, 0x28, 0x29, 0x2a, 0x35, 0x36, 0x37, 0x38, 0x39, 0x3a, 0x43, 0x44, 0x45, 0x46, 0x47, 0x48,
    0x49, 0x4a, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5a, 0x63, 0x64, 0x65, 0x66, 0x67, 0x68,
    0x69, 0x6a, 0x73, 0x74, 0x75, 0x76, 0x77, 0x78, 0x79, 0x7a, 0x82, 0x83, 0x84, 0x85, 0x86, 0x87,
    0x88, 0x89, 0x8a, 0x92, 0x93, 0x94, 0x95, 0x96, 0x97, 0x98, 0x99, 0x9a, 0xa2, 0xa3, 0xa4, 0xa5,
    0xa6, 0xa7, 0xa8, 0xa9, 0xaa, 0xb2, 0xb3, 0xb4, 0xb5, 0xb6, 0xb7, 0xb8, 0xb9, 0xba, 0xc2, 0xc3,
    0xc4, 0xc5, 0xc6, 0xc7, 0xc8, 0xc9, 0xca, 0xd2, 0xd3, 0xd4, 0xd5, 0xd6, 0xd7, 0xd8, 0xd9, 0xda,
    0xe2, 0xe3, 0xe4, 0xe5, 0xe6, 0xe7, 0xe8, 0xe9, 0xea, 0xf2, 0xf3, 0xf4, 0xf5, 0xf6, 0xf7, 0xf8,
    0xf9, 0xfa,
];

/// `jpeg` itself, or, when no Huffman table (DHT) precedes its scan, a copy
/// with the standard tables inserted before the start of scan. Only the
/// marker segments are walked; a malformed header is returned unchanged for
/// the decoder to report.
pub fn with_default_huffman_tables(jpeg: &[u8]) -> Cow<'_, [u8]> {
    if !jpeg.starts_with(&[0xFF, 0xD8]) {
        return Cow::Borrowed(jpeg);
    }
    let mut p = 2;
    while p + 4 <= jpeg.len() {
        if jpeg[p] != 0xFF {
            return Cow::Borrowed(jpeg);
        }
        match jpeg[p + 1] {
            // Fill bytes before a marker.
            0xFF => p += 1,
            0xC4 => return Cow::Borrowed(jpeg),
            0xDA => {
                let mut fixed = Vec::with_capacity(jpeg.len() + DEFAULT_DHT.len());
                fixed.extend_from_slice(&jpeg[..p]);
                fixed.extend_from_slice(DEFAULT_DHT);
                fixed.extend_from_slice(&jpeg[p..]);
                return Cow::Owned(fixed);
            }
            _ => p += 2 + usize::from(u16::from_be_bytes([jpeg[p + 2], jpeg[p + 3]])),
        }
    }
    Cow::Borrowed(jpeg)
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
    fn a_png_decodes_to_the_luma_of_its_rgb8_conversion() {
        // RGB8 is handed over as it is; the other layouts are converted.
        // Either way, the luma of what `to_rgb8` gives, byte for byte.
        let rgba = image::RgbaImage::from_fn(37, 21, |x, y| {
            image::Rgba([(x * 7) as u8, (y * 11) as u8, ((x * y) % 251) as u8, 200])
        });
        let images = [
            image::DynamicImage::ImageRgb8(image::DynamicImage::ImageRgba8(rgba.clone()).to_rgb8()),
            image::DynamicImage::ImageRgba8(rgba.clone()),
            image::DynamicImage::ImageLuma8(image::DynamicImage::ImageRgba8(rgba).to_luma8()),
        ];
        for img in images {
            let mut png = Vec::new();
            img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
                .unwrap();
            let rgb = img.to_rgb8();
            let want = gray_from_rgb(rgb.width(), rgb.height(), rgb.as_raw());
            assert_eq!(decode_gray(&png).unwrap(), want, "{:?}", img.color());
        }
    }

    fn gradient_jpeg(w: u32, h: u32) -> Vec<u8> {
        let rgb = image::RgbImage::from_fn(w, h, |x, y| {
            image::Rgb([
                (x * 4 % 256) as u8,
                (y * 8 % 256) as u8,
                ((x ^ y) % 256) as u8,
            ])
        });
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 90)
            .encode_image(&rgb)
            .unwrap();
        jpeg
    }

    #[test]
    fn a_truncated_jpeg_is_an_error_not_a_padded_frame() {
        let jpeg = gradient_jpeg(256, 128);
        assert!(decode_gray(&jpeg).is_ok());
        for keep in [jpeg.len() * 3 / 4, jpeg.len() / 2, jpeg.len() - 20] {
            assert!(
                decode_gray(&jpeg[..keep]).is_err(),
                "cut at {keep} of {}",
                jpeg.len()
            );
        }
    }

    #[test]
    fn an_image_claiming_a_huge_size_is_refused_from_its_header() {
        let mut jpeg = gradient_jpeg(64, 32);
        // Rewrite the frame header (SOF0: FF C0, len, precision, height, width).
        let sof = jpeg.windows(2).position(|w| w == [0xFF, 0xC0]).unwrap();
        jpeg[sof + 5..sof + 7].copy_from_slice(&16384u16.to_be_bytes());
        jpeg[sof + 7..sof + 9].copy_from_slice(&16384u16.to_be_bytes());
        let err = decode_gray(&jpeg).unwrap_err();
        assert!(err.contains("16384"), "{err}");
        // And a PNG (through `image`) the same.
        let mut png = Vec::new();
        image::codecs::png::PngEncoder::new(&mut png)
            .write_image(&vec![0u8; 5000], 5000, 1, image::ExtendedColorType::L8)
            .unwrap();
        assert!(decode_gray(&png).is_err());
    }

    /// Remove every DHT segment, as a UVC camera's MJPEG frames come.
    fn strip_huffman_tables(jpeg: &[u8]) -> Vec<u8> {
        let mut out = vec![0xFF, 0xD8];
        let mut p = 2;
        while p + 4 <= jpeg.len() {
            let len = usize::from(u16::from_be_bytes([jpeg[p + 2], jpeg[p + 3]]));
            match jpeg[p + 1] {
                0xDA => {
                    out.extend_from_slice(&jpeg[p..]);
                    break;
                }
                0xC4 => {}
                _ => out.extend_from_slice(&jpeg[p..p + 2 + len]),
            }
            p += 2 + len;
        }
        out
    }

    #[test]
    fn mjpeg_without_huffman_tables_decodes_like_the_original() {
        // The `image` encoder writes the standard tables: stripping them and
        // putting ours back must give the same pixels.
        let rgb = image::RgbImage::from_fn(64, 48, |x, y| {
            image::Rgb([(x * 4) as u8, (y * 5) as u8, ((x * y) % 256) as u8])
        });
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 90)
            .encode_image(&rgb)
            .unwrap();
        let stripped = strip_huffman_tables(&jpeg);
        assert!(stripped.len() < jpeg.len() && !stripped.windows(2).any(|w| w == [0xFF, 0xC4]));
        assert!(matches!(
            with_default_huffman_tables(&jpeg),
            Cow::Borrowed(_)
        ));
        let a = decode_jpeg_luma(&jpeg).unwrap();
        let b = decode_jpeg_luma(&stripped).unwrap();
        assert_eq!(a.as_raw(), b.as_raw());
    }

    #[test]
    fn default_tables_are_well_formed() {
        // Segment length, and code counts that add up to the value counts.
        assert_eq!(DEFAULT_DHT.len(), 2 + 0x01A2);
        let mut p = 4;
        let mut tables = 0;
        while p < DEFAULT_DHT.len() {
            let counts: usize = DEFAULT_DHT[p + 1..p + 17]
                .iter()
                .map(|&c| usize::from(c))
                .sum();
            p += 17 + counts;
            tables += 1;
        }
        assert_eq!((p, tables), (DEFAULT_DHT.len(), 4));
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

    proptest::proptest! {
        #![proptest_config(crate::fuzz::config())]
        #[test]
        fn fuzz_images_never_panic(bytes in crate::fuzz::outside_bytes({
            let mut png = Vec::new();
            image::codecs::png::PngEncoder::new(&mut png)
                .write_image(&[7u8; 48], 8, 6, image::ExtendedColorType::L8)
                .unwrap();
            vec![
                gradient_jpeg(16, 8),
                strip_huffman_tables(&gradient_jpeg(24, 16)),
                png,
            ]
        })) {
            if let Ok(img) = decode_gray(&bytes) {
                proptest::prop_assert!(img.width() <= MAX_IMAGE_SIDE && img.height() <= MAX_IMAGE_SIDE);
            }
        }
    }
}
