//! Replay of recorded video and labelled frames, end to end: real ie-tower
//! frames are encoded with `ffmpeg` at test time (H.264 High profile with
//! B-frames in MP4, MJPEG in AVI), replayed through `capture`, and compared
//! with the source images. Broken files (cut short, garbage, a corrupt
//! frame, an unsupported codec) must give clear errors or skip with a
//! warning, never panic.
//!
//! Needs the shared data (`$ROOMSENSE_DATA`, default
//! `<CARGO_MANIFEST_DIR>/../shared/data`) and `ffmpeg` on `PATH`; without
//! either, the tests fail saying what is missing.

// Test helpers may panic: a panic is a test failure with its message.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use image::GrayImage;
use roomsense::capture::still::decode_gray_file;
use roomsense::capture::{
    CaptureEvent, CaptureHandle, CaptureSpec, FrameSource, LabelsSource, SourceKind, Speed,
    VideoSource,
};
use roomsense::dataset::Dataset;
use roomsense::frame::{Frame, resize_to_width};

/// Frames per test clip: enough for B-frame reordering and a GOP, small
/// enough to encode and decode in well under a second.
const CLIP_FRAMES: usize = 12;
/// Frame rate the clips are encoded at.
const CLIP_FPS: u32 = 10;

mod common;
use common::data_dir;

fn ffmpeg(args: &[&str]) {
    let out = Command::new("ffmpeg")
        .args(["-hide_banner", "-loglevel", "error", "-y"])
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run ffmpeg ({e}): install it (apt-get install ffmpeg)"));
    assert!(
        out.status.success(),
        "ffmpeg {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The first `CLIP_FRAMES` frames of one gallery clip, in walk order.
fn clip_frames() -> Vec<PathBuf> {
    let ds = Dataset::load(&data_dir().join("ie-tower/labels.csv")).unwrap();
    let walk = ds.in_walk_order();
    let clip = walk
        .iter()
        .find(|f| f.get("split") == Some("gallery"))
        .unwrap()
        .clip();
    let frames: Vec<PathBuf> = walk
        .iter()
        .filter(|f| f.clip() == clip)
        .take(CLIP_FRAMES)
        .map(|f| f.path.clone())
        .collect();
    assert_eq!(frames.len(), CLIP_FRAMES, "clip {clip} is too short");
    frames
}

/// A temp dir with the clip's frames as f000.jpg, f001.jpg, ...
fn staged_frames() -> (tempfile::TempDir, Vec<PathBuf>) {
    let dir = tempfile::tempdir().unwrap();
    let sources = clip_frames();
    for (i, src) in sources.iter().enumerate() {
        std::fs::copy(src, dir.path().join(format!("f{i:03}.jpg"))).unwrap();
    }
    (dir, sources)
}

fn encode(dir: &Path, name: &str, codec_args: &[&str]) -> PathBuf {
    let out = dir.join(name);
    let pattern = dir.join("f%03d.jpg");
    let rate = CLIP_FPS.to_string();
    let mut args = vec!["-framerate", &rate, "-i", pattern.to_str().unwrap()];
    args.extend_from_slice(codec_args);
    args.push(out.to_str().unwrap());
    ffmpeg(&args);
    out
}

/// x264 High profile with B-frames (the decoder's hard case), as a phone
/// would record it but with the index up front so a cut file keeps it.
const H264_HIGH: &[&str] = &[
    "-c:v",
    "libx264",
    "-profile:v",
    "high",
    "-preset",
    "veryfast",
    "-bf",
    "3",
    "-crf",
    "18",
    "-pix_fmt",
    "yuv420p",
    "-movflags",
    "+faststart",
];
const MJPEG: &[&str] = &["-c:v", "mjpeg", "-q:v", "2", "-pix_fmt", "yuvj420p"];

/// Offsets of the `00dc` video chunks inside the `movi` list (the headers
/// mention `00dc` too, in the OpenDML index).
fn video_chunks(avi: &[u8]) -> Vec<usize> {
    let movi = avi.windows(4).position(|w| w == b"movi").unwrap();
    avi.windows(4)
        .enumerate()
        .filter(|&(i, w)| i > movi && w == b"00dc")
        .map(|(i, _)| i)
        .collect()
}

fn drain(src: &mut dyn FrameSource) -> Vec<Frame> {
    let mut frames = Vec::new();
    while let Some(f) = src.next_frame().unwrap() {
        frames.push(f);
    }
    frames
}

fn mean_abs_diff(a: &GrayImage, b: &GrayImage) -> f64 {
    assert_eq!(a.dimensions(), b.dimensions());
    let sum: u64 = a
        .as_raw()
        .iter()
        .zip(b.as_raw())
        .map(|(&x, &y)| u64::from(x.abs_diff(y)))
        .sum();
    sum as f64 / a.as_raw().len() as f64
}

/// Replayed frames match the images they were encoded from.
fn check_replay(frames: &[Frame], sources: &[PathBuf], max_diff: f64, what: &str) {
    assert_eq!(frames.len(), sources.len(), "{what}: frame count");
    for (i, (f, src)) in frames.iter().zip(sources).enumerate() {
        assert_eq!(f.seq, i as u64, "{what}: seq");
        assert_eq!(f.gray.dimensions(), (320, 180), "{what}: size");
        let expected_at = Duration::from_millis(1000 / u64::from(CLIP_FPS) * i as u64);
        let err = f.captured_at.abs_diff(expected_at);
        assert!(
            err <= Duration::from_millis(1),
            "{what}: frame {i} at {:?}",
            f.captured_at
        );
        let reference = resize_to_width(&decode_gray_file(src).unwrap(), 320);
        let diff = mean_abs_diff(&f.gray, &reference);
        eprintln!("{what}: frame {i} mean abs diff {diff:.2}");
        assert!(
            diff < max_diff,
            "{what}: frame {i} differs by {diff:.2} from {}",
            src.display()
        );
    }
}

#[test]
fn h264_high_profile_mp4_replays_every_frame_close_to_the_source() {
    let (dir, sources) = staged_frames();
    let mp4 = encode(dir.path(), "walk.mp4", H264_HIGH);
    let mut src = VideoSource::open(&mp4, 320).unwrap();
    assert_eq!(src.info().codec, "H.264 High");
    assert_eq!((src.info().width, src.info().height), (640, 360));
    let frames = drain(&mut src);
    // crf 18 on 640x360 and the 16-235 round trip: ~1-2 levels on average.
    check_replay(&frames, &sources, 3.0, "h264");
    assert_eq!(src.skipped(), 0);
}

/// 1.0 in the 16.16 fixed point of a display matrix.
const ONE: i32 = 0x1_0000;

/// `bytes` (an MP4 with one track and its index first) with the track's
/// display matrix set: `[a, b, c, d]` and the translation `[tx, ty]`, in
/// 16.16 (ISO/IEC 14496-12 §8.3.2: `tkhd` holds it after 40 bytes of fields
/// in version 0, 52 in version 1).
fn with_display_matrix(bytes: &[u8], [a, b, c, d]: [i32; 4], [tx, ty]: [i32; 2]) -> Vec<u8> {
    let tkhd = bytes.windows(4).position(|w| w == b"tkhd").unwrap() + 4;
    let at = tkhd + if bytes[tkhd] == 1 { 52 } else { 40 };
    let mut out = bytes.to_vec();
    for (i, v) in [a, b, 0, c, d, 0, tx, ty, 0x4000_0000].iter().enumerate() {
        out[at + 4 * i..at + 4 * i + 4].copy_from_slice(&v.to_be_bytes());
    }
    out
}

/// Every frame of `video` as ffmpeg shows it (autorotate is its default),
/// `width` x `height` after the turn.
fn ffmpeg_shown_frames(video: &Path, width: u32, height: u32) -> Vec<GrayImage> {
    let raw = video.with_extension("gray");
    ffmpeg(&[
        "-i",
        video.to_str().unwrap(),
        "-f",
        "rawvideo",
        "-pix_fmt",
        "gray",
        raw.to_str().unwrap(),
    ]);
    std::fs::read(&raw)
        .unwrap()
        .chunks_exact((width * height) as usize)
        .map(|f| GrayImage::from_raw(width, height, f.to_vec()).unwrap())
        .collect()
}

#[test]
fn turned_mp4s_replay_upright_as_ffmpeg_shows_them() {
    let (dir, _) = staged_frames();
    let stored = std::fs::read(encode(dir.path(), "walk.mp4", H264_HIGH)).unwrap();
    let (w, h) = (640 * ONE, 360 * ONE);
    // Clockwise turns as a phone writes them: a = d = cos, b = -c = sin,
    // and the translation that keeps the turned picture on screen.
    let turns = [
        (0, [ONE, 0, 0, ONE], [0, 0]),
        (90, [0, ONE, -ONE, 0], [h, 0]),
        (180, [-ONE, 0, 0, -ONE], [w, h]),
        (270, [0, -ONE, ONE, 0], [0, w]),
    ];
    for (degrees, linear, translation) in turns {
        let video = dir.path().join(format!("turned{degrees}.mp4"));
        std::fs::write(&video, with_display_matrix(&stored, linear, translation)).unwrap();
        let (shown_w, shown_h) = if degrees % 180 == 0 {
            (640, 360)
        } else {
            (360, 640)
        };
        let shown = ffmpeg_shown_frames(&video, shown_w, shown_h);
        assert_eq!(shown.len(), CLIP_FRAMES, "{degrees}°: ffmpeg's frames");

        let mut src = VideoSource::open(&video, 320).unwrap();
        assert_eq!(src.info().rotation.clockwise_degrees(), degrees);
        let details = format!("(H.264 High 640x360, rotated {degrees}° clockwise, 12 frames)");
        let plain = "(H.264 High 640x360, 12 frames)";
        let describe = src.describe();
        assert!(
            describe.ends_with(if degrees == 0 { plain } else { &details }),
            "{describe}"
        );
        let frames = drain(&mut src);
        assert_eq!(frames.len(), CLIP_FRAMES, "{degrees}°: frames");
        for (i, (frame, shown)) in frames.iter().zip(&shown).enumerate() {
            // The processing width is the upright frame's.
            let expected = resize_to_width(shown, 320);
            assert_eq!(frame.gray.dimensions(), expected.dimensions(), "{degrees}°");
            let diff = mean_abs_diff(&frame.gray, &expected);
            // The decoders agree bit for bit; a wrong turn differs by tens.
            assert!(diff < 1.0, "{degrees}°: frame {i} differs by {diff:.2}");
        }
    }
}

#[test]
fn a_mirrored_mp4_is_refused_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("tiny.mp4");
    ffmpeg(&[
        "-f",
        "lavfi",
        "-i",
        "testsrc=size=64x48:rate=5",
        "-frames:v",
        "1",
        "-c:v",
        "libx264",
        "-pix_fmt",
        "yuv420p",
        "-movflags",
        "+faststart",
        video.to_str().unwrap(),
    ]);
    let mirrored = dir.path().join("mirrored.mp4");
    let bytes = std::fs::read(&video).unwrap();
    std::fs::write(
        &mirrored,
        with_display_matrix(&bytes, [-ONE, 0, 0, ONE], [64 * ONE, 0]),
    )
    .unwrap();
    let err = VideoSource::open(&mirrored, 320).unwrap_err();
    assert!(!err.is_transient());
    let msg = err.to_string();
    assert!(
        msg.contains("mirrored.mp4") && msg.contains("mirrors the picture"),
        "{msg}"
    );
}

#[test]
fn mjpeg_avi_replays_every_frame_close_to_the_source() {
    let (dir, sources) = staged_frames();
    let avi = encode(dir.path(), "walk.avi", MJPEG);
    let mut src = VideoSource::open(&avi, 320).unwrap();
    assert_eq!(src.info().codec, "MJPEG");
    let frames = drain(&mut src);
    check_replay(&frames, &sources, 3.0, "mjpeg");
    assert!(src.describe().contains("walk.avi"));
}

#[test]
fn max_speed_through_the_thread_drops_nothing() {
    let (dir, _) = staged_frames();
    let mp4 = encode(dir.path(), "walk.mp4", H264_HIGH);
    let spec = CaptureSpec::default();
    let handle = CaptureHandle::open(&SourceKind::from_path(&mp4), &spec, Speed::Max).unwrap();
    let mut seqs = Vec::new();
    while let Some(ev) = handle.recv() {
        match ev {
            CaptureEvent::Frame(f) => {
                std::thread::sleep(Duration::from_millis(5)); // a slow consumer
                seqs.push(f.frame.seq);
            }
            other => panic!("unexpected {other:?}"),
        }
    }
    assert_eq!(seqs, (0..CLIP_FRAMES as u64).collect::<Vec<_>>());
    assert_eq!(handle.dropped(), 0);
}

#[test]
fn realtime_speed_honours_the_timestamps() {
    let (dir, _) = staged_frames();
    let avi = encode(dir.path(), "walk.avi", MJPEG);
    let spec = CaptureSpec::default();
    let start = Instant::now();
    let handle = CaptureHandle::open(&SourceKind::Video(avi), &spec, Speed::Realtime).unwrap();
    let mut last_at = Duration::ZERO;
    while let Some(ev) = handle.recv() {
        if let CaptureEvent::Frame(f) = ev {
            last_at = f.frame.captured_at;
        }
    }
    let elapsed = start.elapsed();
    // 12 frames at 10 fps: the last is due 1.1 s after the first.
    assert_eq!(last_at, Duration::from_millis(1100));
    assert!(
        elapsed >= Duration::from_millis(1050),
        "took only {elapsed:?}"
    );
}

#[test]
fn a_cut_mp4_yields_its_complete_frames_then_ends() {
    let (dir, _) = staged_frames();
    let mp4 = encode(dir.path(), "walk.mp4", H264_HIGH);
    let bytes = std::fs::read(&mp4).unwrap();
    let cut = dir.path().join("cut.mp4");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let mut src = VideoSource::open(&cut, 320).unwrap();
    let frames = drain(&mut src);
    assert!(
        !frames.is_empty() && frames.len() < CLIP_FRAMES,
        "{} frames from a file cut at 60%",
        frames.len()
    );
    assert!(
        frames
            .windows(2)
            .all(|w| w[0].captured_at < w[1].captured_at)
    );
}

#[test]
fn a_cut_mp4_with_its_index_at_the_end_is_an_error_saying_why() {
    let (dir, _) = staged_frames();
    let phone_like: Vec<&str> = H264_HIGH[..H264_HIGH.len() - 2].to_vec(); // no faststart
    let mp4 = encode(dir.path(), "phone.mp4", &phone_like);
    let bytes = std::fs::read(&mp4).unwrap();
    let cut = dir.path().join("phone_cut.mp4");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let err = VideoSource::open(&cut, 320).unwrap_err().to_string();
    assert!(
        err.contains("phone_cut.mp4") && err.contains("moov"),
        "{err}"
    );
}

#[test]
fn a_cut_avi_yields_its_complete_frames_then_ends() {
    let (dir, _) = staged_frames();
    let avi = encode(dir.path(), "walk.avi", MJPEG);
    let bytes = std::fs::read(&avi).unwrap();
    let cut = dir.path().join("cut.avi");
    let cut_at = bytes.len() / 2;
    std::fs::write(&cut, &bytes[..cut_at]).unwrap();
    // The video chunks that end before the cut.
    let complete = video_chunks(&bytes)
        .into_iter()
        .filter(|&i| {
            let size = u32::from_le_bytes(bytes[i + 4..i + 8].try_into().unwrap()) as usize;
            i + 8 + size <= cut_at
        })
        .count();
    assert!(complete > 0 && complete < CLIP_FRAMES);
    let mut src = VideoSource::open(&cut, 320).unwrap();
    let frames = drain(&mut src);
    assert_eq!(frames.len(), complete, "frames from half a file");
    assert_eq!(src.skipped(), 0);
}

#[test]
fn a_broken_jpeg_in_an_avi_is_skipped_and_counted() {
    let (dir, sources) = staged_frames();
    let avi = encode(dir.path(), "walk.avi", MJPEG);
    let mut bytes = std::fs::read(&avi).unwrap();
    // Overwrite the 5th video chunk's JPEG (keeping its size) with zeros.
    let chunk = video_chunks(&bytes)[4];
    let size = u32::from_le_bytes(bytes[chunk + 4..chunk + 8].try_into().unwrap()) as usize;
    bytes[chunk + 8..chunk + 8 + size].fill(0);
    let broken = dir.path().join("broken.avi");
    std::fs::write(&broken, &bytes).unwrap();
    let mut src = VideoSource::open(&broken, 320).unwrap();
    let frames = drain(&mut src);
    assert_eq!(frames.len(), CLIP_FRAMES - 1);
    assert_eq!(src.skipped(), 1);
    // Frame 4 is gone; frame 5 keeps its own timestamp.
    assert_eq!(frames[3].captured_at, Duration::from_millis(300));
    assert_eq!(frames[4].captured_at, Duration::from_millis(500));
    let reference = resize_to_width(&decode_gray_file(&sources[5]).unwrap(), 320);
    assert!(mean_abs_diff(&frames[4].gray, &reference) < 3.0);
}

#[test]
fn a_corrupt_h264_packet_never_aborts_the_replay() {
    let (dir, _) = staged_frames();
    let mp4 = encode(dir.path(), "walk.mp4", H264_HIGH);
    let mut bytes = std::fs::read(&mp4).unwrap();
    // Scribble over the middle of the media data.
    let mdat = bytes.windows(4).position(|w| w == b"mdat").unwrap();
    let mid = mdat + (bytes.len() - mdat) / 2;
    for (i, b) in bytes[mid..mid + 2000].iter_mut().enumerate() {
        *b = (i * 37 % 251) as u8;
    }
    let broken = dir.path().join("scribbled.mp4");
    std::fs::write(&broken, &bytes).unwrap();
    let mut src = VideoSource::open(&broken, 320).unwrap();
    let frames = drain(&mut src);
    assert!(
        frames.len() >= CLIP_FRAMES / 3,
        "only {} frames",
        frames.len()
    );
    assert!(frames.windows(2).all(|w| w[0].seq + 1 == w[1].seq));
}

#[test]
fn garbage_and_unsupported_files_are_errors_naming_them() {
    let dir = tempfile::tempdir().unwrap();
    let garbage = dir.path().join("garbage.mp4");
    std::fs::write(&garbage, vec![0x42u8; 4096]).unwrap();
    let err = VideoSource::open(&garbage, 320).unwrap_err().to_string();
    assert!(err.contains("garbage.mp4"), "{err}");

    let missing = dir.path().join("missing.avi");
    let err = VideoSource::open(&missing, 320).unwrap_err().to_string();
    assert!(err.contains("missing.avi"), "{err}");

    // An iPhone-style HEVC recording: refused up front, with advice.
    let hevc = dir.path().join("hevc.mp4");
    ffmpeg(&[
        "-f",
        "lavfi",
        "-i",
        "testsrc=size=320x240:rate=5",
        "-frames:v",
        "3",
        "-c:v",
        "libx265",
        "-x265-params",
        "log-level=error",
        "-tag:v",
        "hvc1",
        hevc.to_str().unwrap(),
    ]);
    let err = VideoSource::open(&hevc, 320).unwrap_err();
    assert!(!err.is_transient());
    let msg = err.to_string();
    assert!(
        msg.contains("hevc.mp4") && msg.contains("only H.264"),
        "{msg}"
    );
}

#[test]
fn labels_replay_tells_each_frame_its_row() {
    let data = data_dir();
    let ds = Dataset::load(&data.join("ie-tower/labels.csv")).unwrap();
    // Two short walks from two places, rows deliberately out of order.
    let mut picked = Vec::new();
    for clip in ds
        .in_walk_order()
        .iter()
        .map(|f| f.clip())
        .fold(Vec::new(), |mut v, c| {
            if !v.contains(&c) {
                v.push(c);
            }
            v
        })
        .into_iter()
        .take(2)
    {
        picked.extend(
            ds.frames
                .iter()
                .filter(|f| f.clip() == clip)
                .take(3)
                .cloned(),
        );
    }
    picked.reverse();
    let subset = Dataset {
        frames: picked,
        columns: ds.columns.clone(),
    };
    let mut src =
        LabelsSource::from_dataset(Path::new("subset"), &subset, 320, Duration::from_secs(1));
    let mut got = Vec::new();
    while let Some((frame, row)) = src.next_labelled().unwrap() {
        assert_eq!(frame.gray.dimensions(), (320, 180));
        assert_eq!(frame.captured_at, Duration::from_secs(frame.seq));
        got.push((
            row.clip(),
            row.frame_index(),
            row.get("place").unwrap().to_owned(),
        ));
    }
    assert_eq!(got.len(), 6);
    // Walk order: clip by first appearance, then frame index.
    assert!(got[..3].iter().all(|g| g.0 == got[0].0));
    assert!(got[..3].windows(2).all(|w| w[0].1 < w[1].1));
    assert_ne!(got[0].0, got[3].0);

    // Through the thread the row travels with the frame.
    let csv = data.join("ie-tower/labels.csv");
    let handle = CaptureHandle::open(
        &SourceKind::from_path(&csv),
        &CaptureSpec::default(),
        Speed::Max,
    )
    .unwrap();
    match handle.recv() {
        Some(CaptureEvent::Frame(f)) => {
            let row = f.row.expect("a labels frame carries its row");
            assert_eq!(row.frame_index(), 1);
            assert!(row.get("place").is_some());
        }
        other => panic!("expected a frame, got {other:?}"),
    }
}
