//! The live camera: a V4L2 device streamed through mmap buffers, each frame
//! turned into an owned grey [`Frame`] before its buffer is handed back.
//!
//! Format negotiation is a pure function ([`negotiate`]) from what the
//! device advertises to what we ask for, so it is tested without a camera.
//! YUYV frames give their Y plane directly ([`gray_from_yuyv`]); MJPEG frames
//! are decoded to luma only ([`decode_jpeg_luma`]). Both are the
//! camera's own BT.601 luma, as the frame vocabulary requires (a YUYV
//! stream the driver marks as limited range is expanded to 0-255, like the
//! JPEG frames the landmarks were enrolled from).
//!
//! Invariants: a buffer is converted and downscaled while it is dequeued and
//! never escapes `next_frame`; a corrupt frame (driver error flag, empty
//! buffer, undecodable JPEG) is counted and skipped, not returned as an
//! error; a missing or unplugged device is a transient error (the capture
//! thread reopens it), a device without a usable format is fatal.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use image::GrayImage;
use tracing::{info, warn};
use v4l::buffer::{Flags as BufferFlags, Type as BufferType};
use v4l::capability::Flags as CapFlags;
use v4l::format::FourCC;
use v4l::format::quantization::Quantization;
use v4l::frameinterval::FrameIntervalEnum;
use v4l::framesize::FrameSizeEnum;
use v4l::io::mmap::Stream;
use v4l::io::traits::CaptureStream;
use v4l::video::Capture;
use v4l::video::capture::Parameters;
use v4l::{Device, Format};

use crate::capture::options::{CameraSpec, FormatChoice};
use crate::capture::still::decode_jpeg_luma;
use crate::capture::{CaptureError, FrameSource, luma_lut, should_warn, to_processing};
use crate::frame::Frame;

/// Packed YUV 4:2:2, Y0 U Y1 V.
pub const FOURCC_YUYV: [u8; 4] = *b"YUYV";
/// Motion JPEG: one JPEG per buffer.
pub const FOURCC_MJPEG: [u8; 4] = *b"MJPG";
/// Buffers in the mmap ring: one being filled, one being converted, two
/// spare so the driver never waits on us at 30 fps.
pub const BUFFER_COUNT: u32 = 4;
/// A dequeue that waits longer than this is a stalled camera: reported as a
/// transient error so the thread reopens it (and stop requests are seen).
pub const DEQUEUE_TIMEOUT: Duration = Duration::from_secs(2);

/// The pixel formats we can convert to grey.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelFormat {
    Yuyv,
    Mjpeg,
}

impl PixelFormat {
    pub fn fourcc(self) -> [u8; 4] {
        match self {
            PixelFormat::Yuyv => FOURCC_YUYV,
            PixelFormat::Mjpeg => FOURCC_MJPEG,
        }
    }

    fn from_fourcc(fourcc: [u8; 4]) -> Option<PixelFormat> {
        match &fourcc {
            b"YUYV" => Some(PixelFormat::Yuyv),
            b"MJPG" => Some(PixelFormat::Mjpeg),
            _ => None,
        }
    }

    fn name(self) -> &'static str {
        match self {
            PixelFormat::Yuyv => "YUYV",
            PixelFormat::Mjpeg => "MJPG",
        }
    }
}

/// The formats a choice allows, in order of preference. YUYV comes first
/// under `auto`: its Y plane needs no decoding and has no JPEG artefacts.
pub fn allowed_formats(choice: FormatChoice) -> &'static [PixelFormat] {
    match choice {
        FormatChoice::Auto => &[PixelFormat::Yuyv, PixelFormat::Mjpeg],
        FormatChoice::Yuyv => &[PixelFormat::Yuyv],
        FormatChoice::Mjpeg => &[PixelFormat::Mjpeg],
    }
}

/// One frame size a device offers for a format, with its frame rates.
#[derive(Debug, Clone, PartialEq)]
pub struct Mode {
    pub width: u32,
    pub height: u32,
    /// Advertised rates in frames per second (empty: unknown, assume any).
    pub fps: Vec<f64>,
}

/// One pixel format a device offers.
#[derive(Debug, Clone, PartialEq)]
pub struct AdvertisedFormat {
    pub fourcc: [u8; 4],
    /// Sizes offered (empty: the device did not say; ask for the request).
    pub modes: Vec<Mode>,
}

/// What [`negotiate`] chose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Negotiated {
    pub format: PixelFormat,
    pub width: u32,
    pub height: u32,
    pub fps: u32,
}

/// No advertised format is one we can use.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NoUsableFormat {
    pub wanted: String,
    pub offered: String,
}

fn fourcc_text(f: [u8; 4]) -> String {
    f.iter()
        .map(|&b| if b.is_ascii_graphic() { b as char } else { '?' })
        .collect()
}

/// The rate to ask for in a mode: the slowest advertised rate that is at
/// least the request (or the request itself when the rates are unknown),
/// else the fastest there is.
fn pick_fps(mode: &Mode, requested: u32) -> u32 {
    let req = f64::from(requested);
    if mode.fps.is_empty() {
        return requested;
    }
    let at_least = mode
        .fps
        .iter()
        .copied()
        .filter(|&f| f + 0.01 >= req)
        .fold(f64::INFINITY, f64::min);
    let chosen = if at_least.is_finite() {
        // Ask for the request itself when it is on offer (or stepwise).
        if mode.fps.iter().any(|&f| (f - req).abs() < 0.01) {
            req
        } else {
            at_least
        }
    } else {
        mode.fps.iter().copied().fold(0.0, f64::max)
    };
    (chosen.round() as u32).max(1)
}

/// Choose format, size and rate from what the device advertises.
///
/// Preference, most important first: (1) the requested aspect ratio, since
/// the enrolled frames have it and a different field of view hurts matching;
/// (2) at least the requested frame rate; (3) the size closest to the
/// request; (4) the format order of [`allowed_formats`].
pub fn negotiate(
    advertised: &[AdvertisedFormat],
    spec: &CameraSpec,
) -> Result<Negotiated, NoUsableFormat> {
    let allowed = allowed_formats(spec.format);
    let req_aspect = f64::from(spec.width) / f64::from(spec.height.max(1));
    let mut best: Option<((u64, u64, u64, usize), Negotiated)> = None;
    for adv in advertised {
        let Some(format) = PixelFormat::from_fourcc(adv.fourcc) else {
            continue;
        };
        let Some(rank) = allowed.iter().position(|&f| f == format) else {
            continue;
        };
        let fallback = [Mode {
            width: spec.width,
            height: spec.height,
            fps: Vec::new(),
        }];
        let modes = if adv.modes.is_empty() {
            &fallback[..]
        } else {
            &adv.modes[..]
        };
        for mode in modes {
            if mode.width == 0 || mode.height == 0 {
                continue;
            }
            let aspect = f64::from(mode.width) / f64::from(mode.height);
            let aspect_cost = ((aspect - req_aspect).abs() / req_aspect * 1000.0).round() as u64;
            let fps = pick_fps(mode, spec.fps);
            let fps_cost = u64::from(spec.fps.saturating_sub(fps));
            let size_cost = u64::from(mode.width.abs_diff(spec.width))
                + u64::from(mode.height.abs_diff(spec.height));
            let key = (aspect_cost, fps_cost, size_cost, rank);
            if best.as_ref().is_none_or(|(k, _)| key < *k) {
                best = Some((
                    key,
                    Negotiated {
                        format,
                        width: mode.width,
                        height: mode.height,
                        fps,
                    },
                ));
            }
        }
    }
    best.map(|(_, n)| n).ok_or_else(|| NoUsableFormat {
        wanted: allowed
            .iter()
            .map(|f| f.name())
            .collect::<Vec<_>>()
            .join(", "),
        offered: if advertised.is_empty() {
            "nothing".to_owned()
        } else {
            advertised
                .iter()
                .map(|a| fourcc_text(a.fourcc))
                .collect::<Vec<_>>()
                .join(", ")
        },
    })
}

/// The Y plane of a YUYV (Y0 U Y1 V) buffer. `stride` is the driver's
/// bytes per line (at least `2 * width`).
pub fn gray_from_yuyv(
    width: u32,
    height: u32,
    stride: u32,
    data: &[u8],
) -> Result<GrayImage, String> {
    let (w, h) = (width as usize, height as usize);
    let stride = (stride as usize).max(2 * w);
    if w == 0 || h == 0 {
        return Err(format!("yuyv frame of zero size {width}x{height}"));
    }
    let needed = stride * (h - 1) + 2 * w;
    if data.len() < needed {
        return Err(format!(
            "yuyv frame {width}x{height} (stride {stride}) needs {needed} bytes, got {}",
            data.len()
        ));
    }
    let mut luma = Vec::with_capacity(w * h);
    for row in data.chunks(stride).take(h) {
        luma.extend(row[..2 * w].iter().step_by(2));
    }
    GrayImage::from_raw(width, height, luma)
        .ok_or_else(|| format!("yuyv frame {width}x{height}: wrong pixel count"))
}

/// A streaming V4L2 camera.
pub struct V4l2Source {
    // Declared before the device: the stream unmaps its buffers first.
    stream: Stream<'static>,
    _device: Device,
    path: PathBuf,
    negotiated: Negotiated,
    stride: u32,
    /// YUYV luma mapping: 16-235 -> 0-255 when the driver says the range is
    /// limited, else the identity (JPEG is always full range).
    yuyv_lut: [u8; 256],
    processing_width: u32,
    opened: Instant,
    seq: u64,
    skipped: u64,
}

impl std::fmt::Debug for V4l2Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("V4l2Source")
            .field("path", &self.path)
            .field("negotiated", &self.negotiated)
            .field("seq", &self.seq)
            .finish_non_exhaustive()
    }
}

fn open_error(device: &Path, source: std::io::Error) -> CaptureError {
    if source.kind() == std::io::ErrorKind::NotFound || source.raw_os_error() == Some(19) {
        CaptureError::DeviceMissing {
            device: device.to_owned(),
            source,
        }
    } else {
        CaptureError::DeviceOpen {
            device: device.to_owned(),
            source,
        }
    }
}

/// Ask the device what it offers in the formats we could use.
fn advertised_formats(
    dev: &Device,
    spec: &CameraSpec,
) -> Result<Vec<AdvertisedFormat>, std::io::Error> {
    let mut out = Vec::new();
    for desc in dev.enum_formats()? {
        let fourcc = desc.fourcc;
        let mut modes = Vec::new();
        if PixelFormat::from_fourcc(fourcc.repr).is_some() {
            for size in dev.enum_framesizes(fourcc).unwrap_or_default() {
                let sizes: Vec<(u32, u32)> = match size.size {
                    FrameSizeEnum::Discrete(d) => vec![(d.width, d.height)],
                    // Stepwise: the request snapped onto the grid, and the extremes.
                    FrameSizeEnum::Stepwise(s) => {
                        let snap = |v: u32, lo: u32, hi: u32, step: u32| {
                            let v = v.clamp(lo, hi);
                            lo + (v - lo) / step.max(1) * step.max(1)
                        };
                        vec![
                            (
                                snap(spec.width, s.min_width, s.max_width, s.step_width),
                                snap(spec.height, s.min_height, s.max_height, s.step_height),
                            ),
                            (s.max_width, s.max_height),
                        ]
                    }
                };
                for (w, h) in sizes {
                    let mut fps = Vec::new();
                    for iv in dev.enum_frameintervals(fourcc, w, h).unwrap_or_default() {
                        match iv.interval {
                            FrameIntervalEnum::Discrete(f) if f.numerator > 0 => {
                                fps.push(f64::from(f.denominator) / f64::from(f.numerator));
                            }
                            FrameIntervalEnum::Stepwise(s) => {
                                let rate = |f: v4l::Fraction| {
                                    if f.numerator == 0 {
                                        0.0
                                    } else {
                                        f64::from(f.denominator) / f64::from(f.numerator)
                                    }
                                };
                                let (slow, fast) = (rate(s.max), rate(s.min));
                                fps.push(slow);
                                fps.push(fast);
                                let req = f64::from(spec.fps);
                                if (slow..=fast).contains(&req) {
                                    fps.push(req);
                                }
                            }
                            FrameIntervalEnum::Discrete(_) => {}
                        }
                    }
                    modes.push(Mode {
                        width: w,
                        height: h,
                        fps,
                    });
                }
            }
        }
        out.push(AdvertisedFormat {
            fourcc: fourcc.repr,
            modes,
        });
    }
    Ok(out)
}

impl V4l2Source {
    /// Open the device, negotiate a format and start mmap streaming.
    pub fn open(spec: &CameraSpec, processing_width: u32) -> Result<Self, CaptureError> {
        let path = spec.device.as_path();
        let device = Device::with_path(path).map_err(|e| open_error(path, e))?;
        let caps = device.query_caps().map_err(|e| open_error(path, e))?;
        if !caps.capabilities.contains(CapFlags::VIDEO_CAPTURE)
            || !caps.capabilities.contains(CapFlags::STREAMING)
        {
            return Err(CaptureError::NotACamera {
                device: path.to_owned(),
                capabilities: caps.capabilities.to_string(),
            });
        }
        let advertised = advertised_formats(&device, spec).map_err(|e| open_error(path, e))?;
        let chosen = negotiate(&advertised, spec).map_err(|e| CaptureError::FormatUnsupported {
            device: path.to_owned(),
            wanted: e.wanted,
            offered: e.offered,
        })?;
        let wanted = Format::new(
            chosen.width,
            chosen.height,
            FourCC::new(&chosen.format.fourcc()),
        );
        let actual = device
            .set_format(&wanted)
            .map_err(|e| open_error(path, e))?;
        let Some(format) = PixelFormat::from_fourcc(actual.fourcc.repr) else {
            return Err(CaptureError::FormatUnsupported {
                device: path.to_owned(),
                wanted: chosen.format.name().to_owned(),
                offered: format!("{} after asking for it", fourcc_text(actual.fourcc.repr)),
            });
        };
        let fps = match device.set_params(&Parameters::with_fps(chosen.fps)) {
            Ok(p) if p.interval.numerator > 0 => {
                (f64::from(p.interval.denominator) / f64::from(p.interval.numerator)).round() as u32
            }
            Ok(_) => chosen.fps,
            Err(err) => {
                warn!(cause = %err, dev = %path.display(), fps = chosen.fps, "camera refused the frame rate");
                chosen.fps
            }
        };
        let negotiated = Negotiated {
            format,
            width: actual.width,
            height: actual.height,
            fps,
        };
        // V4L2 reports the range; `Default` is left as is, since UVC webcams
        // that report nothing mostly send full-range luma.
        let yuyv_lut = luma_lut(!matches!(actual.quantization, Quantization::LimitedRange));
        let mut stream = Stream::with_buffers(&device, BufferType::VideoCapture, BUFFER_COUNT)
            .map_err(|e| open_error(path, e))?;
        stream.set_timeout(DEQUEUE_TIMEOUT);
        info!(dev = %path.display(), format = format.name(), width = actual.width,
            height = actual.height, fps, "camera opened");
        Ok(V4l2Source {
            stream,
            _device: device,
            path: path.to_owned(),
            negotiated,
            stride: actual.stride,
            yuyv_lut,
            processing_width,
            opened: Instant::now(),
            seq: 0,
            skipped: 0,
        })
    }

    /// What was negotiated with the device.
    pub fn negotiated(&self) -> Negotiated {
        self.negotiated
    }

    fn skip(&mut self, reason: &str) {
        self.skipped += 1;
        if should_warn(self.skipped) {
            warn!(dev = %self.path.display(), seq = self.seq, skipped = self.skipped,
                cause = reason, "skipping a corrupt camera frame");
        }
    }
}

impl FrameSource for V4l2Source {
    fn next_frame(&mut self) -> Result<Option<Frame>, CaptureError> {
        loop {
            let (buf, meta) = self.stream.next().map_err(|source| CaptureError::Stream {
                device: self.path.clone(),
                source,
            })?;
            let captured_at = self.opened.elapsed();
            let used = (meta.bytesused as usize).min(buf.len());
            let flags = meta.flags;
            let converted = if flags.contains(BufferFlags::ERROR) {
                Err("the driver flagged the buffer as corrupt".to_owned())
            } else if used == 0 {
                Err("empty buffer".to_owned())
            } else {
                let data = &buf[..used];
                match self.negotiated.format {
                    PixelFormat::Yuyv => gray_from_yuyv(
                        self.negotiated.width,
                        self.negotiated.height,
                        self.stride,
                        data,
                    )
                    .map(|mut g| {
                        let lut = &self.yuyv_lut;
                        g.iter_mut().for_each(|v| *v = lut[usize::from(*v)]);
                        g
                    }),
                    PixelFormat::Mjpeg => decode_jpeg_luma(data),
                }
            };
            match converted {
                Ok(gray) => {
                    let frame = Frame {
                        seq: self.seq,
                        captured_at,
                        gray: to_processing(gray, self.processing_width),
                    };
                    self.seq += 1;
                    return Ok(Some(frame));
                }
                Err(reason) => self.skip(&reason),
            }
        }
    }

    fn describe(&self) -> String {
        let n = self.negotiated;
        format!(
            "camera {} {}x{} {} @ {} fps",
            self.path.display(),
            n.width,
            n.height,
            n.format.name(),
            n.fps
        )
    }

    fn skipped(&self) -> u64 {
        self.skipped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(format: FormatChoice, width: u32, height: u32, fps: u32) -> CameraSpec {
        CameraSpec {
            device: "/dev/video0".into(),
            format,
            width,
            height,
            fps,
        }
    }

    fn mode(width: u32, height: u32, fps: &[f64]) -> Mode {
        Mode {
            width,
            height,
            fps: fps.to_vec(),
        }
    }

    fn adv(fourcc: &[u8; 4], modes: Vec<Mode>) -> AdvertisedFormat {
        AdvertisedFormat {
            fourcc: *fourcc,
            modes,
        }
    }

    /// A typical UVC webcam: YUYV is slow at large sizes, MJPEG is fast.
    fn webcam() -> Vec<AdvertisedFormat> {
        vec![
            adv(
                b"YUYV",
                vec![
                    mode(640, 480, &[30.0, 15.0]),
                    mode(640, 360, &[30.0, 15.0]),
                    mode(1280, 720, &[10.0, 5.0]),
                ],
            ),
            adv(
                b"MJPG",
                vec![
                    mode(640, 480, &[30.0]),
                    mode(640, 360, &[30.0]),
                    mode(1280, 720, &[30.0]),
                ],
            ),
        ]
    }

    fn check(adv: &[AdvertisedFormat], spec: &CameraSpec, expected: (PixelFormat, u32, u32, u32)) {
        let n = negotiate(adv, spec).unwrap();
        assert_eq!((n.format, n.width, n.height, n.fps), expected, "{spec:?}");
    }

    #[test]
    fn auto_prefers_yuyv_when_it_has_size_and_rate() {
        check(
            &webcam(),
            &spec(FormatChoice::Auto, 640, 360, 15),
            (PixelFormat::Yuyv, 640, 360, 15),
        );
    }

    #[test]
    fn auto_takes_mjpeg_when_yuyv_is_too_slow() {
        check(
            &webcam(),
            &spec(FormatChoice::Auto, 1280, 720, 30),
            (PixelFormat::Mjpeg, 1280, 720, 30),
        );
    }

    #[test]
    fn explicit_choice_is_honoured() {
        check(
            &webcam(),
            &spec(FormatChoice::Mjpeg, 640, 360, 15),
            (PixelFormat::Mjpeg, 640, 360, 30),
        );
        // YUYV only: the rate beats the size (640x360 and 1280x720 both
        // give the same 320x180 processing frame).
        check(
            &webcam(),
            &spec(FormatChoice::Yuyv, 1280, 720, 30),
            (PixelFormat::Yuyv, 640, 360, 30),
        );
    }

    #[test]
    fn aspect_ratio_beats_size() {
        let adv = vec![adv(
            b"MJPG",
            vec![mode(640, 480, &[30.0]), mode(1280, 720, &[30.0])],
        )];
        check(
            &adv,
            &spec(FormatChoice::Auto, 640, 360, 15),
            (PixelFormat::Mjpeg, 1280, 720, 30),
        );
    }

    #[test]
    fn unknown_modes_ask_for_the_request() {
        let adv = vec![adv(b"YUYV", vec![])];
        check(
            &adv,
            &spec(FormatChoice::Auto, 640, 360, 15),
            (PixelFormat::Yuyv, 640, 360, 15),
        );
    }

    #[test]
    fn no_usable_format_lists_what_is_offered() {
        let adv = vec![
            adv(b"H264", vec![mode(640, 360, &[30.0])]),
            adv(b"YUYV", vec![]),
        ];
        let err = negotiate(&adv, &spec(FormatChoice::Mjpeg, 640, 360, 15)).unwrap_err();
        assert_eq!(err.wanted, "MJPG");
        assert_eq!(err.offered, "H264, YUYV");
        let err = negotiate(&[], &spec(FormatChoice::Auto, 640, 360, 15)).unwrap_err();
        assert_eq!(err.offered, "nothing");
    }

    #[test]
    fn yuyv_y_plane_is_every_other_byte_respecting_stride() {
        // 2x2 image, stride 6 (2 bytes of padding per line).
        let data = [10, 128, 20, 128, 0, 0, 30, 128, 40, 128, 0, 0];
        let g = gray_from_yuyv(2, 2, 6, &data).unwrap();
        assert_eq!(g.as_raw(), &vec![10, 20, 30, 40]);
        // The last line may omit its padding.
        let g = gray_from_yuyv(2, 2, 6, &data[..10]).unwrap();
        assert_eq!(g.as_raw(), &vec![10, 20, 30, 40]);
    }

    #[test]
    fn short_yuyv_buffer_is_an_error() {
        let err = gray_from_yuyv(4, 4, 8, &[0; 20]).unwrap_err();
        assert!(err.contains("needs 32 bytes, got 20"), "{err}");
        assert!(gray_from_yuyv(0, 4, 8, &[0; 20]).is_err());
    }

    #[test]
    fn opening_a_missing_device_is_transient_and_names_it() {
        let err = V4l2Source::open(
            &CameraSpec {
                device: "/dev/video-roomsense-missing".into(),
                ..spec(FormatChoice::Auto, 640, 360, 15)
            },
            320,
        )
        .unwrap_err();
        assert!(err.is_transient(), "{err}");
        assert!(
            err.to_string().contains("/dev/video-roomsense-missing"),
            "{err}"
        );
    }

    #[test]
    fn opening_a_non_camera_is_fatal() {
        // /dev/null opens but answers no V4L2 ioctl.
        let err = V4l2Source::open(
            &CameraSpec {
                device: "/dev/null".into(),
                ..spec(FormatChoice::Auto, 640, 360, 15)
            },
            320,
        )
        .unwrap_err();
        assert!(!err.is_transient(), "{err}");
        assert!(err.to_string().contains("/dev/null"), "{err}");
    }
}
