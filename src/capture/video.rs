//! Recorded video replay: H.264 in MP4/MOV as a phone records it, and Motion
//! JPEG in AVI, decoded in-process to grey frames stamped with the
//! container's presentation times.
//!
//! # Why in-process decoding (OpenH264 + `mp4` + our AVI reader), not `ffmpeg`
//! Both were measured on the same x264 High-profile 640x360 clip (CABAC,
//! 8x8 transform, 3 B-frames with pyramid, 306 frames of ie-tower images):
//! (a) through a prototype of this module and then this module itself,
//! (b) as the very command that design would spawn, `ffmpeg -threads 1 -i
//! IN -f rawvideo -pix_fmt gray -`, whose output is also the reference:
//! - **Correctness.** OpenH264 2.7 (the `openh264` crate 0.9) decodes it
//!   bit-exactly (mean abs diff 0.000 on every frame, after the 16-235 ->
//!   0-255 expansion ffmpeg also applies), Constrained Baseline and High
//!   without B-frames too. One trap: the crate's default decoder config
//!   flushes a picture after every packet, which breaks B-frame reordering
//!   (error `Native:16384` at the first B-frame and nothing decoded after
//!   it; openh264-rs issue #50). [`Flush::NoFlush`] plus `flush_remaining`
//!   at the end fixes it, and the tests here pin it with a B-frame clip.
//! - **Speed** (user+sys CPU time per 640x360 frame, x86-64, one thread,
//!   demuxing included): OpenH264 3.4 ms with its nasm kernels (4.2 ms when
//!   built without nasm), ffmpeg/libavcodec 2.5 ms including the pipe. This
//!   module end to end: 3.9 ms/frame wall (4.4 ms with the resize to 320);
//!   MJPEG AVI 0.7 ms (luma-only JPEG decoding). All far inside the budget
//!   (the recogniser takes a few frames per second); on aarch64 OpenH264
//!   builds its NEON kernels.
//! - **Where the decoder comes from.** First the `openh264` crate's bundled
//!   C++ source (the measurements above); now Debian's `libopenh264`,
//!   loaded at run time ([`super::libopenh264`] says why and what ABI it
//!   relies on). Its decoder is the same codec (Debian 12: 2.3.1, with the
//!   x86 and NEON kernels): bit-identical to ffmpeg on a High-profile clip
//!   with B-frames, and the golden replays unchanged.
//! - **Runtime dependencies on the board.** In-process: `libopenh264-7`
//!   (1.1 MiB installed, needed only to replay MP4). The ffmpeg design
//!   needs the `ffmpeg` package: its Debian 12 `Depends` closure is 302
//!   packages, about 835 MiB installed, for a daemon that only replays
//!   recordings in development.
//! - **Errors.** In-process, a broken file is a typed error naming the file
//!   and the frame (the `mp4` crate's box errors, our AVI reader's
//!   `Truncated { frame }`, OpenH264's per-packet status); a child process
//!   reports by exit code and free-form stderr, and a truncated tail shows
//!   up only as fewer bytes on the pipe.
//! - **Timestamps.** The MP4 sample table gives each frame's pts directly;
//!   ffmpeg's raw pipe carries none (it needs a second `ffprobe` pass and
//!   care with `-fps_mode` so frames are not duplicated or dropped).
//!
//! What in-process costs: only H.264 8-bit 4:2:0 progressive video (refused up front with a clear message;
//! HEVC recordings must be re-encoded: `ffmpeg -i IN -c:v libx264 -pix_fmt yuv420p OUT.mp4`).
//!
//! # Invariants
//! - Frames come out upright, as a player shows them: a phone records
//!   portrait video as landscape frames plus a display matrix turning them
//!   a quarter turn, and [`Rotation`] applies that turn before the resize
//!   to the processing width (which is the upright frame's width).
//! - Frames come out in presentation order, `captured_at` = pts minus the
//!   first frame's pts (the first frame is at 0), strictly from the container.
//! - Luma is full range: a 16-235 stream (the H.264 default, and what phones
//!   record) is expanded as ffmpeg's `-pix_fmt gray` does, so replayed frames
//!   match the JPEG frames the landmarks were enrolled from.
//! - A packet the decoder rejects and a JPEG that does not decode are
//!   counted, warned about and skipped; a file cut short yields its frames
//!   and ends with a warning; a file that cannot be opened, is not MP4/AVI,
//!   or holds no decodable video track is an error naming it, and so is a
//!   display matrix that mirrors the picture or turns it by other than a
//!   right angle (`display_rotation` says why).

use std::collections::{BinaryHeap, VecDeque};
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::time::Duration;

use image::{GrayImage, imageops};
use openh264::decoder::{DecodedYUV, Decoder, DecoderConfig, Flush};
use openh264::formats::YUVSource;
use tracing::{debug, warn};

use crate::capture::avi::{AviError, AviReader};
use crate::capture::h264::{SpsInfo, avcc_to_annexb, parse_sps};
use crate::capture::libopenh264;
use crate::capture::still::decode_jpeg_luma;
use crate::capture::{CaptureError, FrameSource, luma_lut, should_warn, to_processing};
use crate::frame::Frame;

/// What a video file holds, for logs and for the replay command.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VideoInfo {
    /// "H.264 High" or "MJPEG".
    pub codec: String,
    /// The frames as stored, before [`Self::rotation`].
    pub width: u32,
    pub height: u32,
    /// Frames the container announces (a cut file may yield fewer).
    pub frames: u64,
    pub rotation: Rotation,
}

/// The turn a player gives the stored frames to show them upright.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Rotation {
    #[default]
    Upright,
    Clockwise90,
    Clockwise180,
    Clockwise270,
}

impl Rotation {
    pub fn clockwise_degrees(self) -> u32 {
        match self {
            Rotation::Upright => 0,
            Rotation::Clockwise90 => 90,
            Rotation::Clockwise180 => 180,
            Rotation::Clockwise270 => 270,
        }
    }

    /// The stored frame as a player shows it.
    pub fn apply(self, stored: GrayImage) -> GrayImage {
        match self {
            Rotation::Upright => stored,
            Rotation::Clockwise90 => imageops::rotate90(&stored),
            Rotation::Clockwise180 => {
                // One channel, rows packed without padding: a half turn is
                // the bytes in reverse order, done in place.
                let mut turned = stored;
                turned.reverse();
                turned
            }
            Rotation::Clockwise270 => imageops::rotate270(&stored),
        }
    }
}

/// How a player turns a track's stored frames, from the track's display
/// matrix (`tkhd`) composed with the movie's (`mvhd`), as ffmpeg and
/// QuickTime compose them. ISO/IEC 14496-12 (`mvhd` §8.2.2, `tkhd` §8.3.2)
/// and QuickTime's file format map a stored point (x, y), y down, to the
/// display point (a x + c y + tx, b x + d y + ty), with a, b, c, d in
/// 16.16 fixed point: a clockwise turn by θ is a = d = cos θ, b = -c =
/// sin θ, and a phone held upright writes b = 1, c = -1 (90°). The
/// translation only places the turned picture on screen, and u, v, w
/// (projective terms) are zero in every recording; only the signs of a, b,
/// c, d matter, so a scale is ignored too. Each matrix is given as its
/// `[a, b, c, d]`.
///
/// A mirrored or oblique matrix is refused rather than replayed as stored
/// or as shown: no phone records one (it takes an editor, whose export can
/// turn the picture itself); an oblique turn has no upright frame to give,
/// and for a mirror nothing tells whether the stored or the shown picture
/// is the scene as a camera sees it. Landmarks enrolled the wrong way
/// round would never match the wearer's camera. A degenerate matrix
/// (determinant 0, a zeroed one for instance) shows nothing at all:
/// ffmpeg's autorotate ignores it and decodes the frames as stored, and so
/// does this.
fn display_rotation(track: [i32; 4], movie: [i32; 4]) -> Result<Rotation, String> {
    let [ta, tb, tc, td] = track.map(i128::from);
    let [ma, mb, mc, md] = movie.map(i128::from);
    let degenerate = |[a, b, c, d]: [i128; 4]| a * d - b * c == 0;
    if degenerate([ta, tb, tc, td]) || degenerate([ma, mb, mc, md]) {
        return Ok(Rotation::Upright);
    }
    // Row vectors, as the standard writes them: the track's matrix first.
    let [a, b, c, d] = [
        ta * ma + tb * mc,
        ta * mb + tb * md,
        tc * ma + td * mc,
        tc * mb + td * md,
    ];
    match (a.signum(), b.signum(), c.signum(), d.signum()) {
        (1, 0, 0, 1) => Ok(Rotation::Upright),
        (0, 1, -1, 0) => Ok(Rotation::Clockwise90),
        (-1, 0, 0, -1) => Ok(Rotation::Clockwise180),
        (0, -1, 1, 0) => Ok(Rotation::Clockwise270),
        _ => {
            // Both factors are 16.16: the product has 32 fraction bits.
            let show = |v: i128| format!("{:.3}", v as f64 / 2f64.powi(32));
            Err(format!(
                "the display matrix (a b c d = {} {} {} {}) mirrors the picture or turns it by \
                 other than a right angle; only turns of 0, 90, 180 or 270 degrees are replayed \
                 (export the video upright from the editor that made it)",
                show(a),
                show(b),
                show(c),
                show(d)
            ))
        }
    }
}

/// A recorded video, MP4 (H.264) or AVI (MJPEG), by its first bytes.
#[derive(Debug)]
pub struct VideoSource {
    path: PathBuf,
    info: VideoInfo,
    inner: Inner,
    processing_width: u32,
    seq: u64,
    skipped: u64,
    /// The first frame's pts, subtracted from all (None until it is seen).
    first_pts: Option<Duration>,
    ended: bool,
}

#[derive(Debug)]
enum Inner {
    Mp4(Box<Mp4H264>),
    Avi(AviReader<BufReader<File>>),
}

/// Which container the first bytes announce.
fn sniff(head: &[u8]) -> Option<&'static str> {
    if head.len() >= 12 && &head[0..4] == b"RIFF" && &head[8..12] == b"AVI " {
        return Some("avi");
    }
    let iso_boxes: [&[u8; 4]; 6] = [b"ftyp", b"moov", b"mdat", b"free", b"wide", b"skip"];
    if head.len() >= 8 && iso_boxes.iter().any(|b| &head[4..8] == *b) {
        return Some("mp4");
    }
    None
}

impl VideoSource {
    /// Open a video file and check that it can be decoded.
    pub fn open(path: &Path, processing_width: u32) -> Result<Self, CaptureError> {
        let open_err = |source| CaptureError::Open {
            path: path.to_owned(),
            source,
        };
        let mut file = File::open(path).map_err(open_err)?;
        let mut head = [0u8; 12];
        let n = read_up_to(&mut file, &mut head).map_err(open_err)?;
        file.seek(SeekFrom::Start(0)).map_err(open_err)?;
        let (inner, info) = match sniff(&head[..n]) {
            Some("avi") => {
                let reader =
                    AviReader::new(BufReader::new(file)).map_err(|e| avi_error(path, e))?;
                let i = reader.info();
                let info = VideoInfo {
                    codec: "MJPEG".to_owned(),
                    width: i.width,
                    height: i.height,
                    frames: u64::from(i.frames_announced),
                    rotation: Rotation::Upright,
                };
                (Inner::Avi(reader), info)
            }
            Some(_) => {
                let mp4 = Mp4H264::open(path, file)?;
                let info = mp4.info.clone();
                (Inner::Mp4(Box::new(mp4)), info)
            }
            None => {
                return Err(CaptureError::Container {
                    path: path.to_owned(),
                    container: "video",
                    reason: format!(
                        "it is neither MP4/MOV nor AVI (first bytes {:02x?})",
                        &head[..n.min(8)]
                    ),
                });
            }
        };
        debug!(file = %path.display(), codec = %info.codec, width = info.width,
            height = info.height, frames = info.frames,
            clockwise_degrees = info.rotation.clockwise_degrees(), "video opened");
        Ok(VideoSource {
            path: path.to_owned(),
            info,
            inner,
            processing_width,
            seq: 0,
            skipped: 0,
            first_pts: None,
            ended: false,
        })
    }

    pub fn info(&self) -> &VideoInfo {
        &self.info
    }

    fn emit(&mut self, gray: GrayImage, pts: Duration) -> Frame {
        let first = *self.first_pts.get_or_insert(pts);
        let frame = Frame {
            seq: self.seq,
            captured_at: pts.saturating_sub(first),
            gray: to_processing(self.info.rotation.apply(gray), self.processing_width),
        };
        self.seq += 1;
        frame
    }

    fn skip(&mut self, frame: u64, reason: &str) {
        self.skipped += 1;
        if should_warn(self.skipped) {
            warn!(file = %self.path.display(), frame, skipped = self.skipped, cause = reason,
                "skipping a frame that cannot be decoded");
        }
    }

    fn cut_short(&mut self, at_frame: u64, reason: &str) {
        warn!(file = %self.path.display(), frame = at_frame, cause = reason,
            "the video is cut short; replay ends at the last complete frame");
    }
}

fn read_up_to(file: &mut File, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match file.read(&mut buf[n..])? {
            0 => break,
            k => n += k,
        }
    }
    Ok(n)
}

fn avi_error(path: &Path, e: AviError) -> CaptureError {
    match e {
        AviError::Unsupported(reason) => CaptureError::Unsupported {
            path: path.to_owned(),
            reason,
        },
        AviError::Io(source) => CaptureError::Open {
            path: path.to_owned(),
            source,
        },
        other => CaptureError::Container {
            path: path.to_owned(),
            container: "avi",
            reason: other.to_string(),
        },
    }
}

impl FrameSource for VideoSource {
    fn next_frame(&mut self) -> Result<Option<Frame>, CaptureError> {
        loop {
            if self.ended {
                return Ok(None);
            }
            match &mut self.inner {
                Inner::Avi(reader) => {
                    let timing = reader.info().clone();
                    match reader.next_chunk() {
                        Ok(Some(chunk)) if chunk.data.is_empty() => {
                            // An empty chunk is a frame the recorder dropped.
                        }
                        Ok(Some(chunk)) => match decode_jpeg_luma(&chunk.data) {
                            Ok(gray) => {
                                let pts = timing.timestamp(chunk.index);
                                return Ok(Some(self.emit(gray, pts)));
                            }
                            Err(reason) => self.skip(chunk.index, &reason),
                        },
                        Ok(None) => self.ended = true,
                        Err(AviError::Truncated { frame, offset }) => {
                            self.ended = true;
                            self.cut_short(
                                frame,
                                &format!("the file ends inside frame {frame} (byte {offset})"),
                            );
                        }
                        Err(e) => {
                            self.ended = true;
                            self.cut_short(self.seq, &e.to_string());
                        }
                    }
                }
                Inner::Mp4(mp4) => match mp4.next_picture() {
                    Step::Picture(gray, pts) => return Ok(Some(self.emit(gray, pts))),
                    Step::Skipped(sample, reason) => self.skip(sample, &reason),
                    Step::CutShort(sample, reason) => self.cut_short(sample, &reason),
                    Step::End => self.ended = true,
                },
            }
        }
    }

    fn describe(&self) -> String {
        // Landmark sources are parsed by this shape, "video <path> (<details>)",
        // split at the last " (": the details must not hold one.
        let rotation = match self.info.rotation {
            Rotation::Upright => String::new(),
            turned => format!(", rotated {}° clockwise", turned.clockwise_degrees()),
        };
        format!(
            "video {} ({} {}x{}{rotation}, {} frames)",
            self.path.display(),
            self.info.codec,
            self.info.width,
            self.info.height,
            self.info.frames
        )
    }

    fn skipped(&self) -> u64 {
        self.skipped
    }
}

/// One step of the H.264 decoder loop.
enum Step {
    Picture(GrayImage, Duration),
    /// Sample number (1-based) and why it was skipped.
    Skipped(u64, String),
    /// The file ends early at this sample; pictures still buffered follow.
    CutShort(u64, String),
    End,
}

/// H.264 from an MP4/MOV video track.
struct Mp4H264 {
    reader: mp4::Mp4Reader<BufReader<File>>,
    track_id: u32,
    timescale: u32,
    sample_count: u32,
    next_sample: u32,
    length_size: usize,
    decoder: Decoder,
    /// Luma lookup: identity for full range, 16-235 -> 0-255 otherwise.
    luma_lut: [u8; 256],
    /// Pts (in timescale units) of packets fed and not yet output; the
    /// decoder outputs in presentation order, so each picture takes the smallest.
    pending_pts: BinaryHeap<std::cmp::Reverse<i64>>,
    /// Pictures decoded but not yet returned (after the final flush).
    ready: VecDeque<(GrayImage, Duration)>,
    annexb: Vec<u8>,
    flushed: bool,
    info: VideoInfo,
}

impl std::fmt::Debug for Mp4H264 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mp4H264")
            .field("track_id", &self.track_id)
            .field("next_sample", &self.next_sample)
            .field("sample_count", &self.sample_count)
            .finish_non_exhaustive()
    }
}

/// Scan the top-level boxes for `moov`: the `mp4` crate rejects a file whose
/// `mdat` claims more bytes than the file has, which is exactly a recording
/// cut short, so it is only shown the file up to the end of `moov`.
fn moov_end(file: &mut File, path: &Path) -> Result<(u64, u64), CaptureError> {
    let container_err = |reason: String| CaptureError::Container {
        path: path.to_owned(),
        container: "mp4",
        reason,
    };
    let io_err = |source| CaptureError::Open {
        path: path.to_owned(),
        source,
    };
    let len = file.seek(SeekFrom::End(0)).map_err(io_err)?;
    let mut at = 0u64;
    while at + 8 <= len {
        file.seek(SeekFrom::Start(at)).map_err(io_err)?;
        let mut h = [0u8; 16];
        let n = read_up_to(file, &mut h).map_err(io_err)?;
        let size32 = u64::from(u32::from_be_bytes([h[0], h[1], h[2], h[3]]));
        let kind = [h[4], h[5], h[6], h[7]];
        let size = match size32 {
            0 => len - at,
            1 if n >= 16 => {
                u64::from_be_bytes([h[8], h[9], h[10], h[11], h[12], h[13], h[14], h[15]])
            }
            _ => size32,
        };
        if size < 8 {
            return Err(container_err(format!("a box of {size} bytes at byte {at}")));
        }
        if &kind == b"moov" {
            if at + size > len {
                return Err(container_err(
                    "the file ends inside its index (`moov`): it was cut short".to_owned(),
                ));
            }
            return Ok((at, at + size));
        }
        if at + size > len {
            break;
        }
        at += size;
    }
    Err(container_err(
        "no `moov` index: the recording was not finished (a phone writes it when recording \
         stops) or the file is cut short"
            .to_owned(),
    ))
}

/// The largest `moov` read into memory to be checked: an hour of 30 fps
/// video has an index of a few MB.
const MAX_MOOV_LEN: u64 = 64 << 20;

/// Boxes the `mp4` crate reads children of, and the bytes of fields before
/// their first child (ISO/IEC 14496-12: `stsd` is a full box with an entry
/// count; a visual sample entry has 78 bytes of fields).
const CONTAINERS: &[(&[u8; 4], usize)] = &[
    (b"moov", 0),
    (b"trak", 0),
    (b"mdia", 0),
    (b"minf", 0),
    (b"stbl", 0),
    (b"edts", 0),
    (b"dinf", 0),
    // A full box (version, flags) with an entry count before its entries.
    (b"dref", 8),
    (b"udta", 0),
    (b"mvex", 0),
    (b"moof", 0),
    (b"traf", 0),
    (b"stsd", 8),
    (b"avc1", 78),
    (b"hev1", 78),
    (b"hvc1", 78),
    (b"mp4a", 28),
    (b"ilst", 0),
];

/// Where the children of a `kind` box start in its contents `inner`, if it
/// has children the `mp4` crate walks. `meta` is a full box in ISO files
/// and a plain container in QuickTime ones (the crate accepts both); every
/// item of an `ilst` is a container of `data` boxes.
fn children_at(kind: [u8; 4], parent: Option<[u8; 4]>, inner: &[u8]) -> Option<usize> {
    if &kind == b"meta" {
        return Some(if inner.get(0..4) == Some(&[0, 0, 0, 0]) {
            4
        } else {
            0
        });
    }
    if parent.as_ref() == Some(b"ilst") {
        return Some(0);
    }
    CONTAINERS
        .iter()
        .find(|(k, _)| **k == kind)
        .map(|(_, skip)| *skip)
}

/// Check that every box inside `body` (the contents of a box, after its
/// header and `skip` bytes of fields) has a size of at least its header
/// and fits inside its parent, recursively through [`CONTAINERS`]. The
/// `mp4` crate trusts these sizes: a child of size 0 makes it loop forever
/// (it skips 0 bytes), and a child larger than its parent lets a count in it
/// pass the crate's "fits in the box" checks and size an allocation.
fn check_boxes(body: &[u8], depth: usize) -> Result<(), String> {
    check_children(body, None, depth)
}

fn check_children(body: &[u8], parent: Option<[u8; 4]>, depth: usize) -> Result<(), String> {
    if depth > 16 {
        return Err("boxes nested more than 16 deep".to_owned());
    }
    let mut at = 0usize;
    while at < body.len() {
        let rest = &body[at..];
        if rest.len() < 8 {
            return Err(format!("{} stray bytes at the end of a box", rest.len()));
        }
        let size32 = u32::from_be_bytes([rest[0], rest[1], rest[2], rest[3]]);
        let kind = [rest[4], rest[5], rest[6], rest[7]];
        let (size, header) = match size32 {
            1 if rest.len() >= 16 => {
                let mut b = [0u8; 8];
                b.copy_from_slice(&rest[8..16]);
                (u64::from_be_bytes(b), 16)
            }
            _ => (u64::from(size32), 8),
        };
        let size = usize::try_from(size).unwrap_or(usize::MAX);
        if size < header || size > rest.len() {
            return Err(format!(
                "a `{}` box of {size} bytes where {} are left in its parent",
                String::from_utf8_lossy(&kind),
                rest.len()
            ));
        }
        let inner = &rest[header..size];
        if let Some(children) = children_at(kind, parent, inner).and_then(|at| inner.get(at..)) {
            check_children(children, Some(kind), depth + 1)?;
        }
        at += size;
    }
    Ok(())
}

/// Read the `moov` box at `start..end` and [`check_boxes`] it.
fn check_moov(file: &mut File, path: &Path, start: u64, end: u64) -> Result<(), CaptureError> {
    let container_err = |reason: String| CaptureError::Container {
        path: path.to_owned(),
        container: "mp4",
        reason,
    };
    let len = end - start;
    if len > MAX_MOOV_LEN {
        return Err(container_err(format!(
            "an index (`moov`) of {len} bytes (at most {MAX_MOOV_LEN})"
        )));
    }
    let mut moov = vec![0u8; len as usize];
    file.seek(SeekFrom::Start(start))
        .and_then(|_| file.read_exact(&mut moov))
        .map_err(|source| CaptureError::Open {
            path: path.to_owned(),
            source,
        })?;
    check_boxes(&moov, 0).map_err(|e| container_err(format!("malformed index: {e}")))
}

impl Mp4H264 {
    fn open(path: &Path, mut file: File) -> Result<Self, CaptureError> {
        let container_err = |reason: String| CaptureError::Container {
            path: path.to_owned(),
            container: "mp4",
            reason,
        };
        let unsupported = |reason: String| CaptureError::Unsupported {
            path: path.to_owned(),
            reason,
        };
        let file_len = file.metadata().map_or(u64::MAX, |m| m.len());
        let (moov_start, header_len) = moov_end(&mut file, path)?;
        check_moov(&mut file, path, moov_start, header_len)?;
        file.seek(SeekFrom::Start(0))
            .map_err(|source| CaptureError::Open {
                path: path.to_owned(),
                source,
            })?;
        // The `mp4` crate parses untrusted boxes; a panic in it must not
        // take the capture thread down.
        let parsed = catch_unwind(AssertUnwindSafe(|| {
            mp4::Mp4Reader::read_header(BufReader::new(file), header_len)
        }))
        .map_err(|_| container_err("the MP4 parser failed on a malformed box".to_owned()))?;
        let reader = parsed.map_err(|e| container_err(e.to_string()))?;

        let video_tracks: Vec<&mp4::Mp4Track> = reader
            .tracks()
            .values()
            .filter(|t| t.trak.mdia.hdlr.handler_type.to_string() == "vide")
            .collect();
        let Some(track) = video_tracks
            .iter()
            .find(|t| t.trak.mdia.minf.stbl.stsd.avc1.is_some())
        else {
            return Err(match video_tracks.first() {
                Some(t) => {
                    let stsd = &t.trak.mdia.minf.stbl.stsd;
                    let codec = if stsd.hev1.is_some() {
                        "HEVC (H.265)"
                    } else if stsd.vp09.is_some() {
                        "VP9"
                    } else {
                        "not H.264"
                    };
                    unsupported(format!(
                        "the video codec is {codec}; only H.264 is supported \
                         (re-encode with `ffmpeg -i IN -c:v libx264 -pix_fmt yuv420p OUT.mp4`)"
                    ))
                }
                None => container_err("no video track".to_owned()),
            });
        };
        let track_id = track.track_id();
        let timescale = track.timescale().max(1);
        let sample_count = track.sample_count();
        // A sample is at least a byte of the file: a larger count (a
        // constant-size `stsz` claiming 2^32 samples) would be replayed as
        // billions of empty samples, a hang found by the fuzzer.
        if u64::from(sample_count) > file_len {
            return Err(container_err(format!(
                "the sample table lists {sample_count} samples, more than the file's {file_len} bytes"
            )));
        }
        let Some(avc1) = track.trak.mdia.minf.stbl.stsd.avc1.as_ref() else {
            return Err(container_err("no avc1 entry".to_owned()));
        };
        let avcc = &avc1.avcc;
        let length_size = usize::from(avcc.length_size_minus_one & 3) + 1;
        let sps_nal = avcc.sequence_parameter_sets.first().ok_or_else(|| {
            container_err("the avcC box has no sequence parameter set".to_owned())
        })?;
        let sps: SpsInfo = parse_sps(&sps_nal.bytes).map_err(container_err)?;
        if let Some(reason) = sps.unsupported_reason() {
            return Err(unsupported(format!(
                "H.264 {} with {reason}; OpenH264 decodes 8-bit 4:2:0 progressive video",
                sps.profile_name()
            )));
        }
        let (tkhd, mvhd) = (&track.trak.tkhd.matrix, &reader.moov.mvhd.matrix);
        let rotation = display_rotation(
            [tkhd.a, tkhd.b, tkhd.c, tkhd.d],
            [mvhd.a, mvhd.b, mvhd.c, mvhd.d],
        )
        .map_err(unsupported)?;
        let mut params = Vec::new();
        for nal in avcc
            .sequence_parameter_sets
            .iter()
            .chain(avcc.picture_parameter_sets.iter())
        {
            params.extend_from_slice(&[0, 0, 0, 1]);
            params.extend_from_slice(&nal.bytes);
        }

        let config = DecoderConfig::new().flush_after_decode(Flush::NoFlush);
        let api = libopenh264::api().map_err(|reason| CaptureError::Decoder {
            path: path.to_owned(),
            reason,
        })?;
        let mut decoder =
            Decoder::with_api_config(api, config).map_err(|e| CaptureError::Decoder {
                path: path.to_owned(),
                reason: e.to_string(),
            })?;
        decoder.decode(&params).map_err(|e| CaptureError::Decoder {
            path: path.to_owned(),
            reason: format!("rejected the parameter sets: {e}"),
        })?;

        let luma_lut = luma_lut(sps.full_range);
        let info = VideoInfo {
            codec: format!("H.264 {}", sps.profile_name()),
            width: sps.width,
            height: sps.height,
            frames: u64::from(sample_count),
            rotation,
        };
        Ok(Mp4H264 {
            reader,
            track_id,
            timescale,
            sample_count,
            next_sample: 1,
            length_size,
            decoder,
            luma_lut,
            pending_pts: BinaryHeap::new(),
            ready: VecDeque::new(),
            annexb: Vec::new(),
            flushed: false,
            info,
        })
    }

    fn pts_duration(&self, ticks: i64) -> Duration {
        let ticks = ticks.max(0) as u128;
        let nanos = ticks * 1_000_000_000 / u128::from(self.timescale);
        Duration::from_nanos(u64::try_from(nanos).unwrap_or(u64::MAX))
    }

    fn take_pts(&mut self) -> Duration {
        let ticks = self.pending_pts.pop().map(|r| r.0).unwrap_or(0);
        self.pts_duration(ticks)
    }

    /// Drain the decoder's reorder buffer into `ready`.
    fn flush(&mut self) {
        self.flushed = true;
        let lut = self.luma_lut;
        let pictures: Vec<GrayImage> = match self.decoder.flush_remaining() {
            Ok(pics) => pics.iter().map(|p| gray_from_decoded(p, &lut)).collect(),
            Err(e) => {
                debug!(cause = %e, "flushing the decoder failed");
                Vec::new()
            }
        };
        for gray in pictures {
            let pts = self.take_pts();
            self.ready.push_back((gray, pts));
        }
    }

    fn next_picture(&mut self) -> Step {
        loop {
            if let Some((gray, pts)) = self.ready.pop_front() {
                return Step::Picture(gray, pts);
            }
            if self.flushed {
                return Step::End;
            }
            if self.next_sample > self.sample_count {
                self.flush();
                continue;
            }
            let index = self.next_sample;
            self.next_sample += 1;
            // The `mp4` crate walks untrusted sample tables: contain a panic.
            let (reader, track_id) = (&mut self.reader, self.track_id);
            let read = catch_unwind(AssertUnwindSafe(|| reader.read_sample(track_id, index)))
                .unwrap_or_else(|_| Err(mp4::Error::InvalidData("malformed sample table")));
            let sample = match read {
                Ok(Some(s)) => s,
                Ok(None) => return Step::Skipped(u64::from(index), "empty sample".to_owned()),
                Err(e) => {
                    // Past the end of a cut file: stop feeding, output what is buffered.
                    self.flush();
                    return Step::CutShort(
                        u64::from(index),
                        format!(
                            "sample {index} of {} cannot be read: {e}",
                            self.sample_count
                        ),
                    );
                }
            };
            let pts_ticks = sample.start_time as i64 + i64::from(sample.rendering_offset);
            self.annexb.clear();
            if let Err(reason) = avcc_to_annexb(&sample.bytes, self.length_size, &mut self.annexb) {
                return Step::Skipped(u64::from(index), reason);
            }
            self.pending_pts.push(std::cmp::Reverse(pts_ticks));
            let lut = self.luma_lut;
            let decoded = match self.decoder.decode(&self.annexb) {
                Ok(Some(picture)) => Ok(Some(gray_from_decoded(&picture, &lut))),
                Ok(None) => Ok(None),
                Err(e) => Err(e.to_string()),
            };
            match decoded {
                Ok(Some(gray)) => {
                    let pts = self.take_pts();
                    return Step::Picture(gray, pts);
                }
                // Held back for reordering: feed the next packet.
                Ok(None) => {}
                Err(reason) => {
                    // This packet will never come out: forget its pts.
                    let mut kept: Vec<_> = self.pending_pts.drain().collect();
                    if let Some(pos) = kept.iter().position(|r| r.0 == pts_ticks) {
                        kept.swap_remove(pos);
                    }
                    self.pending_pts = kept.into_iter().collect();
                    return Step::Skipped(
                        u64::from(index),
                        format!("the decoder rejected it: {reason}"),
                    );
                }
            }
        }
    }
}

fn gray_from_decoded(picture: &DecodedYUV<'_>, lut: &[u8; 256]) -> GrayImage {
    let (w, h) = picture.dimensions();
    let (stride, _, _) = picture.strides();
    let y = picture.y();
    let mut out = Vec::with_capacity(w * h);
    for row in y.chunks(stride.max(1)).take(h) {
        out.extend(row.iter().take(w).map(|&v| lut[usize::from(v)]));
    }
    let (w32, h32) = (w as u32, h as u32);
    GrayImage::from_raw(w32, h32, out).unwrap_or_else(|| GrayImage::new(w32, h32))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limited_range_expands_like_ffmpeg() {
        let lut = luma_lut(false);
        assert_eq!(
            (lut[0], lut[16], lut[126], lut[235], lut[255]),
            (0, 0, 128, 255, 255)
        );
        let full = luma_lut(true);
        assert!(full.iter().enumerate().all(|(i, &v)| usize::from(v) == i));
    }

    /// 1.0 in the 16.16 fixed point of a display matrix.
    const ONE: i32 = 0x1_0000;
    const IDENTITY: [i32; 4] = [ONE, 0, 0, ONE];
    /// `[a, b, c, d]` of a clockwise turn: a = d = cos, b = -c = sin. The
    /// quarter turn is what a phone writes for portrait video, and ffmpeg
    /// autorotates it with `transpose=clock`.
    const TURNS: [([i32; 4], Rotation); 4] = [
        (IDENTITY, Rotation::Upright),
        ([0, ONE, -ONE, 0], Rotation::Clockwise90),
        ([-ONE, 0, 0, -ONE], Rotation::Clockwise180),
        ([0, -ONE, ONE, 0], Rotation::Clockwise270),
    ];

    fn check_rotation(track: [i32; 4], movie: [i32; 4], expected: Rotation) {
        assert_eq!(
            display_rotation(track, movie),
            Ok(expected),
            "track {track:?}, movie {movie:?}"
        );
    }

    fn check_refused(track: [i32; 4], expected_matrix: &str) {
        let err = display_rotation(track, IDENTITY).unwrap_err();
        assert!(
            err.contains(expected_matrix) && err.contains("mirrors"),
            "{err}"
        );
    }

    #[test]
    fn each_right_angle_turn_is_read_from_the_track_matrix() {
        for (track, turn) in TURNS {
            check_rotation(track, IDENTITY, turn);
        }
    }

    #[test]
    fn the_movie_matrix_turns_every_track_further() {
        let quarter = [0, ONE, -ONE, 0];
        check_rotation(quarter, quarter, Rotation::Clockwise180);
        check_rotation(quarter, [0, -ONE, ONE, 0], Rotation::Upright);
        check_rotation(IDENTITY, [-ONE, 0, 0, -ONE], Rotation::Clockwise180);
    }

    #[test]
    fn a_scale_does_not_change_the_turn() {
        check_rotation([0, 2 * ONE, -ONE / 2, 0], IDENTITY, Rotation::Clockwise90);
    }

    #[test]
    fn a_degenerate_matrix_replays_as_stored() {
        check_rotation([0; 4], IDENTITY, Rotation::Upright);
        check_rotation([ONE, ONE, ONE, ONE], IDENTITY, Rotation::Upright);
        check_rotation(IDENTITY, [0; 4], Rotation::Upright);
    }

    #[test]
    fn mirrored_and_oblique_matrices_are_refused_with_their_values() {
        check_refused([-ONE, 0, 0, ONE], "-1.000 0.000 0.000 1.000");
        check_refused([0, ONE, ONE, 0], "0.000 1.000 1.000 0.000");
        // 45°: cos = sin = 0.7071.
        check_refused([46341, 46341, -46341, 46341], "0.707 0.707 -0.707 0.707");
    }

    #[test]
    fn apply_moves_each_pixel_where_its_matrix_sends_it() {
        let (w, h) = (3u32, 2u32);
        let stored = GrayImage::from_fn(w, h, |x, y| image::Luma([(10 * y + x) as u8]));
        for ([a, b, c, d], turn) in TURNS.map(|(m, t)| (m.map(|v| v / ONE), t)) {
            let shown = turn.apply(stored.clone());
            // Pixel centres at doubled coordinates, mapped by
            // (a x + c y, b x + d y), then moved back to start at 0.
            let centres: Vec<(i32, i32, u8)> = stored
                .enumerate_pixels()
                .map(|(x, y, p)| {
                    let (x, y) = (2 * x as i32 + 1, 2 * y as i32 + 1);
                    (a * x + c * y, b * x + d * y, p.0[0])
                })
                .collect();
            let min_x = centres.iter().map(|c| c.0).min().unwrap();
            let min_y = centres.iter().map(|c| c.1).min().unwrap();
            for (x, y, value) in centres {
                let at = (((x - min_x) / 2) as u32, ((y - min_y) / 2) as u32);
                assert_eq!(
                    shown.get_pixel(at.0, at.1).0[0],
                    value,
                    "{turn:?} at {at:?}"
                );
            }
            let upright_width = if a == 0 { h } else { w };
            assert_eq!(shown.width(), upright_width, "{turn:?}");
        }
    }

    #[test]
    fn a_quarter_turn_clockwise_puts_the_bottom_left_on_top() {
        let stored = GrayImage::from_raw(3, 2, vec![1, 2, 3, 4, 5, 6]).unwrap();
        let raw = |t: Rotation| t.apply(stored.clone()).into_raw();
        assert_eq!(raw(Rotation::Clockwise90), [4, 1, 5, 2, 6, 3]);
        assert_eq!(raw(Rotation::Clockwise180), [6, 5, 4, 3, 2, 1]);
        assert_eq!(raw(Rotation::Clockwise270), [3, 6, 2, 5, 1, 4]);
        assert_eq!(raw(Rotation::Upright), [1, 2, 3, 4, 5, 6]);
    }

    #[test]
    fn sniffing() {
        assert_eq!(sniff(b"RIFF\0\0\0\0AVI LIST"), Some("avi"));
        assert_eq!(sniff(b"\0\0\0\x20ftypisom"), Some("mp4"));
        assert_eq!(sniff(b"GIF89a......"), None);
        assert_eq!(sniff(b""), None);
    }

    #[test]
    fn garbage_and_missing_files_are_errors_naming_them() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("garbage.mp4");
        std::fs::write(&p, b"this is not a video file at all").unwrap();
        let err = VideoSource::open(&p, 320).unwrap_err().to_string();
        assert!(
            err.contains("garbage.mp4") && err.contains("neither"),
            "{err}"
        );
        let err = VideoSource::open(&dir.path().join("none.mp4"), 320)
            .unwrap_err()
            .to_string();
        assert!(err.contains("none.mp4"), "{err}");
    }

    #[test]
    fn an_mp4_without_moov_says_so() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("unfinished.mp4");
        let mut bytes = vec![0, 0, 0, 16];
        bytes.extend_from_slice(b"ftypisom\0\0\0\0");
        bytes.extend_from_slice(&[0, 0, 0x10, 0]);
        bytes.extend_from_slice(b"mdat");
        bytes.extend_from_slice(&[0u8; 100]);
        std::fs::write(&p, &bytes).unwrap();
        let err = VideoSource::open(&p, 320).unwrap_err().to_string();
        assert!(
            err.contains("unfinished.mp4") && err.contains("moov"),
            "{err}"
        );
    }

    /// Kept corpus: 3 frames of 64x48 H.264 High (ffmpeg testsrc,
    /// `-movflags +faststart`) and 2 of MJPEG AVI.
    const TINY_MP4: &[u8] = include_bytes!("../../tests/data/fuzz/tiny.mp4");
    const TINY_AVI: &[u8] = include_bytes!("../../tests/data/fuzz/tiny.avi");

    fn open_and_drain(path: &Path, bytes: &[u8]) -> usize {
        std::fs::write(path, bytes).unwrap();
        let Ok(mut src) = VideoSource::open(path, 32) else {
            return 0;
        };
        let mut frames = 0;
        // A few frames reach the decoder; a source that never ends is a bug.
        for _ in 0..64 {
            match src.next_frame() {
                Ok(Some(_)) => frames += 1,
                Ok(None) | Err(_) => return frames,
            }
        }
        frames
    }

    /// The error of opening a kept fuzz input that must be refused.
    fn refusal(bytes: &[u8]) -> String {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("input.mp4");
        std::fs::write(&p, bytes).unwrap();
        VideoSource::open(&p, 32).unwrap_err().to_string()
    }

    #[test]
    fn a_box_of_size_zero_inside_moov_is_malformed_not_a_hang() {
        // Found by the fuzzer: the `mp4` crate skips a child of size 0 by 0
        // bytes, forever.
        let err = refusal(include_bytes!(
            "../../tests/data/fuzz/moov-child-of-size-0.mp4"
        ));
        assert!(err.contains("malformed index"), "{err}");
    }

    #[test]
    fn a_box_of_size_zero_inside_dref_is_malformed_not_a_hang() {
        // Found by 1M-case fuzzing: the `mp4` crate skips a `dref` entry of
        // size 0 by 0 bytes, once per entry of a count of up to 2^32.
        let err = refusal(include_bytes!(
            "../../tests/data/fuzz/dref-child-of-size-0.mp4"
        ));
        assert!(err.contains("malformed index"), "{err}");
    }

    #[test]
    fn a_sample_count_larger_than_the_file_is_malformed_not_a_hang() {
        // Found by the fuzzer: `stsz` with a constant sample size and a
        // count of 2^32 - 1-ish, in 2437 bytes.
        let err = refusal(include_bytes!(
            "../../tests/data/fuzz/sample-count-past-the-file.mp4"
        ));
        assert!(err.contains("more than the file"), "{err}");
    }

    #[test]
    fn box_sizes_are_checked_against_their_parent() {
        let boxed = |kind: &[u8; 4], body: &[u8]| {
            let mut v = ((body.len() + 8) as u32).to_be_bytes().to_vec();
            v.extend_from_slice(kind);
            v.extend_from_slice(body);
            v
        };
        let good = boxed(b"trak", &boxed(b"tkhd", &[0; 12]));
        assert_eq!(check_boxes(&good, 0), Ok(()));
        let mut zero = good.clone();
        zero[8..12].copy_from_slice(&0u32.to_be_bytes());
        assert!(check_boxes(&zero, 0).is_err());
        let mut big = good.clone();
        big[8..12].copy_from_slice(&1000u32.to_be_bytes());
        assert!(check_boxes(&big, 0).is_err());
        assert!(check_boxes(&good[..good.len() - 1], 0).is_err());
    }

    /// Triage: `ROOMSENSE_FUZZ_ONE=FILE cargo test --lib fuzz_one_file`.
    #[test]
    fn fuzz_one_file() {
        if let Some(p) = std::env::var_os("ROOMSENSE_FUZZ_ONE") {
            let dir = tempfile::tempdir().unwrap();
            let frames = open_and_drain(&dir.path().join("v"), &std::fs::read(p).unwrap());
            eprintln!("{frames} frames");
        }
    }

    #[test]
    fn the_fuzz_corpus_decodes() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("v");
        assert_eq!(open_and_drain(&p, TINY_MP4), 3);
        assert_eq!(open_and_drain(&p, TINY_AVI), 2);
    }

    proptest::proptest! {
        #![proptest_config(crate::fuzz::config())]
        #[test]
        fn fuzz_mp4_and_avi_files_never_panic(
            bytes in crate::fuzz::outside_bytes(vec![TINY_MP4.to_vec(), TINY_AVI.to_vec()])
        ) {
            thread_local! {
                static DIR: tempfile::TempDir = tempfile::tempdir().unwrap();
            }
            if let Ok(p) = std::env::var("ROOMSENSE_FUZZ_LAST") {
                std::fs::write(p, &bytes).unwrap();
            }
            DIR.with(|d| open_and_drain(&d.path().join("v"), &bytes));
        }
    }
}
