//! The capture thread against scripted fake sources: reopen with backoff
//! after a transient failure (one `Lost`, one `Back`, frames resume with
//! increasing `seq`), newest-wins versus blocking hand-off, pacing, fatal
//! errors, and a prompt stop on drop. Backoff is set in milliseconds so the
//! whole file runs in well under a second.

// Test helpers may panic: a panic is a test failure with its message.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::VecDeque;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use image::GrayImage;
use roomsense::capture::{
    BackoffSpec, CaptureError, CaptureEvent, CaptureHandle, FrameSource, Speed, ThreadSpec,
};
use roomsense::frame::Frame;

/// What a scripted source does on each `next_frame` call.
#[derive(Debug, Clone)]
enum Step {
    /// A frame stamped at this many milliseconds.
    Frame(u64),
    /// A transient failure (the camera was unplugged).
    Unplug,
    /// A fatal failure.
    Fatal,
    /// A bug in the source.
    Panic,
}

struct Scripted {
    steps: VecDeque<Step>,
    seq: u64,
}

impl Scripted {
    fn boxed(steps: impl IntoIterator<Item = Step>) -> Box<dyn FrameSource> {
        Box::new(Scripted {
            steps: steps.into_iter().collect(),
            seq: 0,
        })
    }
}

impl FrameSource for Scripted {
    fn next_frame(&mut self) -> Result<Option<Frame>, CaptureError> {
        match self.steps.pop_front() {
            None => Ok(None),
            Some(Step::Frame(ms)) => {
                let f = Frame {
                    seq: self.seq,
                    captured_at: Duration::from_millis(ms),
                    gray: GrayImage::new(4, 4),
                };
                self.seq += 1;
                Ok(Some(f))
            }
            Some(Step::Unplug) => Err(CaptureError::Stream {
                device: "/dev/video0".into(),
                source: std::io::Error::from_raw_os_error(19),
            }),
            Some(Step::Panic) => panic!("scripted panic"),
            Some(Step::Fatal) => Err(CaptureError::FormatUnsupported {
                device: "/dev/video0".into(),
                wanted: "MJPG".into(),
                offered: "H264".into(),
            }),
        }
    }

    fn describe(&self) -> String {
        "scripted".into()
    }
}

fn fast(speed: Speed) -> ThreadSpec {
    ThreadSpec {
        speed,
        backoff: BackoffSpec {
            min: Duration::from_millis(1),
            max: Duration::from_millis(4),
        },
    }
}

fn missing() -> CaptureError {
    CaptureError::DeviceMissing {
        device: "/dev/video0".into(),
        source: std::io::ErrorKind::NotFound.into(),
    }
}

/// Everything the consumer sees, frames shown as their seq.
#[derive(Debug, PartialEq)]
enum Seen {
    Frame(u64, Duration),
    Lost,
    Back,
    Failed,
}

fn collect(handle: &CaptureHandle) -> Vec<Seen> {
    let mut seen = Vec::new();
    while let Some(ev) = handle.recv() {
        seen.push(match ev {
            CaptureEvent::Frame(f) => Seen::Frame(f.frame.seq, f.frame.captured_at),
            CaptureEvent::Lost { cause } => {
                assert!(cause.is_transient(), "{cause}");
                Seen::Lost
            }
            CaptureEvent::Back => Seen::Back,
            CaptureEvent::Failed(_) => Seen::Failed,
        });
    }
    seen
}

#[test]
fn a_camera_that_fails_and_comes_back_resumes_with_one_lost_and_one_back() {
    let opens = Arc::new(AtomicUsize::new(0));
    let counter = Arc::clone(&opens);
    // Open 1 streams 3 frames then is unplugged; opens 2-4 find no device;
    // open 5 streams 3 more frames and ends.
    let factory = Box::new(move || match counter.fetch_add(1, Ordering::SeqCst) {
        0 => Ok(Scripted::boxed([
            Step::Frame(0),
            Step::Frame(10),
            Step::Frame(20),
            Step::Unplug,
        ])),
        1..=3 => Err(missing()),
        _ => Ok(Scripted::boxed([
            Step::Frame(0),
            Step::Frame(10),
            Step::Frame(20),
        ])),
    });
    let handle = CaptureHandle::spawn(factory, fast(Speed::Max)).unwrap();
    let seen = collect(&handle);
    let kinds: Vec<String> = seen
        .iter()
        .map(|s| match s {
            Seen::Frame(seq, _) => format!("f{seq}"),
            other => format!("{other:?}"),
        })
        .collect();
    assert_eq!(kinds, ["f0", "f1", "f2", "Lost", "Back", "f3", "f4", "f5"]);
    assert_eq!(opens.load(Ordering::SeqCst), 5);
    // Time never goes back across the reopen.
    let times: Vec<Duration> = seen
        .iter()
        .filter_map(|s| match s {
            Seen::Frame(_, at) => Some(*at),
            _ => None,
        })
        .collect();
    assert!(times.windows(2).all(|w| w[0] <= w[1]), "{times:?}");
    assert_eq!(handle.dropped(), 0);
}

#[test]
fn a_camera_missing_at_start_is_lost_then_back() {
    let opens = Arc::new(AtomicUsize::new(0));
    let counter = Arc::clone(&opens);
    let factory = Box::new(move || match counter.fetch_add(1, Ordering::SeqCst) {
        0..=2 => Err(missing()),
        _ => Ok(Scripted::boxed([Step::Frame(0)])),
    });
    let handle = CaptureHandle::spawn(factory, fast(Speed::Max)).unwrap();
    assert_eq!(
        collect(&handle),
        [Seen::Lost, Seen::Back, Seen::Frame(0, Duration::ZERO)]
    );
}

#[test]
fn a_fatal_error_ends_the_stream_with_failed() {
    let handle = CaptureHandle::spawn_once(
        Scripted::boxed([Step::Frame(0), Step::Fatal, Step::Frame(1)]),
        fast(Speed::Max),
    )
    .unwrap();
    assert_eq!(
        collect(&handle),
        [Seen::Frame(0, Duration::ZERO), Seen::Failed]
    );
}

#[test]
fn a_panicking_source_ends_the_stream_with_failed() {
    let handle = CaptureHandle::spawn_once(
        Scripted::boxed([Step::Frame(0), Step::Panic]),
        fast(Speed::Max),
    )
    .unwrap();
    assert!(matches!(handle.recv(), Some(CaptureEvent::Frame(_))));
    match handle.recv() {
        Some(CaptureEvent::Failed(err)) => {
            assert!(err.to_string().contains("scripted panic"), "{err}")
        }
        other => panic!("expected Failed, got {other:?}"),
    }
    assert!(handle.recv().is_none());
}

#[test]
fn newest_wins_when_the_consumer_is_slow() {
    let handle = CaptureHandle::spawn_once(
        Scripted::boxed((0..200).map(|_| Step::Frame(0))),
        fast(Speed::Realtime),
    )
    .unwrap();
    // Read nothing until the source is exhausted: only the newest survives.
    let start = Instant::now();
    while !handle.is_finished() {
        assert!(
            start.elapsed() < Duration::from_secs(5),
            "capture thread hung"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    assert_eq!(collect(&handle), [Seen::Frame(199, Duration::ZERO)]);
    assert_eq!(handle.dropped(), 199);
    assert_eq!(handle.delivered(), 200);
}

#[test]
fn max_speed_blocks_instead_of_dropping() {
    let handle =
        CaptureHandle::spawn_once(Scripted::boxed((0..30).map(Step::Frame)), fast(Speed::Max))
            .unwrap();
    let mut seqs = Vec::new();
    while let Some(ev) = handle.recv() {
        if let CaptureEvent::Frame(f) = ev {
            std::thread::sleep(Duration::from_millis(1));
            seqs.push(f.frame.seq);
        }
    }
    assert_eq!(seqs, (0..30).collect::<Vec<u64>>());
    assert_eq!(handle.dropped(), 0);
}

#[test]
fn realtime_sleeps_between_timestamps() {
    let handle = CaptureHandle::spawn_once(
        Scripted::boxed([0, 50, 100, 150].map(Step::Frame)),
        fast(Speed::Realtime),
    )
    .unwrap();
    let start = Instant::now();
    let mut n = 0;
    while let Some(ev) = handle.recv() {
        if matches!(ev, CaptureEvent::Frame(_)) {
            n += 1;
        }
    }
    assert_eq!(n, 4);
    assert!(
        start.elapsed() >= Duration::from_millis(140),
        "{:?}",
        start.elapsed()
    );
}

#[test]
fn recv_timeout_times_out_then_disconnects() {
    let gate = Arc::new(Mutex::new(()));
    let held = gate.lock().unwrap();
    let inner = Arc::clone(&gate);
    let factory = Box::new(move || {
        let _wait = inner.lock().unwrap();
        Ok(Scripted::boxed([]))
    });
    let handle = CaptureHandle::spawn(factory, fast(Speed::Max)).unwrap();
    assert!(matches!(
        handle.recv_timeout(Duration::from_millis(20)),
        Err(std::sync::mpsc::RecvTimeoutError::Timeout)
    ));
    drop(held);
    assert!(matches!(
        handle.recv_timeout(Duration::from_secs(5)),
        Err(std::sync::mpsc::RecvTimeoutError::Disconnected)
    ));
}

#[test]
fn dropping_the_handle_interrupts_a_long_backoff() {
    let factory = Box::new(|| Err(missing()));
    let spec = ThreadSpec {
        speed: Speed::Realtime,
        backoff: BackoffSpec {
            min: Duration::from_secs(30),
            max: Duration::from_secs(60),
        },
    };
    let handle = CaptureHandle::spawn(factory, spec).unwrap();
    assert!(matches!(handle.recv(), Some(CaptureEvent::Lost { .. })));
    let start = Instant::now();
    drop(handle);
    assert!(
        start.elapsed() < Duration::from_secs(2),
        "{:?}",
        start.elapsed()
    );
}

#[test]
fn dropping_the_handle_releases_a_blocked_producer() {
    let handle =
        CaptureHandle::spawn_once(Scripted::boxed((0..100).map(Step::Frame)), fast(Speed::Max))
            .unwrap();
    assert!(matches!(handle.recv(), Some(CaptureEvent::Frame(_))));
    let start = Instant::now();
    drop(handle);
    assert!(start.elapsed() < Duration::from_secs(2));
}

#[test]
fn a_missing_camera_device_is_reported_lost_not_failed() {
    let spec = roomsense::capture::CaptureSpec {
        backoff: BackoffSpec {
            min: Duration::from_millis(1),
            max: Duration::from_millis(2),
        },
        ..Default::default()
    };
    let kind = roomsense::capture::SourceKind::from_path(std::path::Path::new(
        "/dev/video-roomsense-test-missing",
    ));
    let handle = CaptureHandle::open(&kind, &spec, Speed::Max).unwrap();
    match handle.recv_timeout(Duration::from_secs(5)) {
        Ok(CaptureEvent::Lost { cause }) => {
            assert!(cause.is_transient());
            assert!(
                cause
                    .to_string()
                    .contains("/dev/video-roomsense-test-missing"),
                "{cause}"
            );
        }
        other => panic!("expected Lost, got {other:?}"),
    }
    // Still retrying, and no second Lost for the same outage.
    assert!(matches!(
        handle.recv_timeout(Duration::from_millis(30)),
        Err(std::sync::mpsc::RecvTimeoutError::Timeout)
    ));
}
