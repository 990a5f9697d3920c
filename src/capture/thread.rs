//! The capture thread: a named `std::thread` ("capture") that owns a
//! [`FrameSource`], paces it, reopens it when it fails transiently, and
//! hands frames to the recogniser through a one-frame slot.
//!
//! # Hand-off
//! - [`Speed::Realtime`] (the live camera, and replays that should behave
//!   like it): **newest wins**. The slot holds one frame; a new frame
//!   replaces an unread one and the replaced frame is counted in
//!   [`CaptureHandle::dropped`]. For navigation a stale frame is worthless,
//!   and the camera must never wait for a slow recogniser.
//! - [`Speed::Max`] (evaluation and enrolment replays): **blocking**. The
//!   thread waits until the consumer has taken the previous frame, so every
//!   frame is seen and `dropped()` stays 0; the replay runs exactly as fast
//!   as the consumer.
//!
//! Status events ([`CaptureEvent::Lost`], [`CaptureEvent::Back`],
//! [`CaptureEvent::Failed`]) are queued beside the slot, in order, and are
//! never replaced by frames: the daemon says "camera lost" and "camera back"
//! exactly once per transition.
//!
//! # Reopening
//! A transient error (camera missing, unplugged, stalled) drops the source
//! and reopens it through the [`SourceFactory`], pausing 1 s, then doubling
//! up to 64 s between failed attempts (as mini-redis `accept`; configurable
//! through [`BackoffSpec`], which is how tests run in milliseconds). The
//! first failure sends `Lost`, the first frame after it sends `Back`; the
//! pause resets once a frame arrives. A fatal error sends `Failed` and ends
//! the thread. All sleeps wake at once when the handle is dropped.
//!
//! # Invariants
//! - Frames reach the consumer in capture order; `seq` is renumbered here so
//!   that it keeps increasing across reopens (gaps = dropped frames), and
//!   `captured_at` never goes back (a reopened source is offset by the time
//!   since the thread started).
//! - At most one frame is buffered, and at most [`MAX_STATUS_EVENTS`] status
//!   events: nothing here is unbounded.
//! - Dropping the [`CaptureHandle`] stops and joins the thread.

use std::collections::VecDeque;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::mpsc::RecvTimeoutError;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tracing::{error, info, trace, warn};

use crate::capture::options::{BackoffSpec, CaptureSpec};
use crate::capture::{CaptureError, FrameSource, SourceKind, Speed, open_source};
use crate::dataset::LabelledFrame;
use crate::frame::Frame;

/// Status events kept for a consumer that does not read: more than this
/// many unread transitions means nobody is listening; the oldest go.
pub const MAX_STATUS_EVENTS: usize = 16;
/// How often the thread logs one `info` line with its rates and counters
/// (house style: per-frame detail at `trace`, a summary every few seconds).
pub const STATS_INTERVAL: Duration = Duration::from_secs(10);

/// Opens (and reopens) the source the thread reads from.
pub type SourceFactory = Box<dyn FnMut() -> Result<Box<dyn FrameSource>, CaptureError> + Send>;

/// How the thread runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ThreadSpec {
    /// Pacing, and with it the hand-off (see the module doc).
    pub speed: Speed,
    pub backoff: BackoffSpec,
}

/// A frame as the consumer receives it.
#[derive(Debug, Clone)]
pub struct CapturedFrame {
    pub frame: Frame,
    /// The labels row it came from (labels CSV replay only).
    pub row: Option<LabelledFrame>,
}

/// What the consumer receives.
#[derive(Debug)]
pub enum CaptureEvent {
    Frame(CapturedFrame),
    /// The source failed transiently and is being reopened (sent once per outage).
    Lost {
        cause: CaptureError,
    },
    /// Frames flow again after a `Lost`.
    Back,
    /// The source failed for good; no more events follow.
    Failed(CaptureError),
}

#[derive(Debug, Default)]
struct State {
    queue: VecDeque<CaptureEvent>,
    has_frame: bool,
    stop: bool,
    finished: bool,
    dropped: u64,
    delivered: u64,
    skipped: u64,
}

#[derive(Debug, Default)]
struct Shared {
    state: Mutex<State>,
    changed: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic while holding the lock cannot leave `State` inconsistent
        // (every update is a single assignment or push), so poisoning is ignored.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn stopping(&self) -> bool {
        self.lock().stop
    }

    /// Sleep up to `d`; false if a stop was requested meanwhile.
    fn sleep(&self, d: Duration) -> bool {
        let guard = self.lock();
        let (guard, _) = self
            .changed
            .wait_timeout_while(guard, d, |s| !s.stop)
            .unwrap_or_else(|p| p.into_inner());
        !guard.stop
    }

    fn push_status(&self, event: CaptureEvent) {
        let mut s = self.lock();
        let status = s
            .queue
            .iter()
            .filter(|e| !matches!(e, CaptureEvent::Frame(_)))
            .count();
        if status >= MAX_STATUS_EVENTS
            && let Some(pos) = s
                .queue
                .iter()
                .position(|e| !matches!(e, CaptureEvent::Frame(_)))
        {
            s.queue.remove(pos);
        }
        s.queue.push_back(event);
        self.changed.notify_all();
    }

    /// Hand a frame over; false if a stop was requested.
    fn deliver(&self, frame: CapturedFrame, blocking: bool, skipped: u64) -> bool {
        let mut s = self.lock();
        s.skipped = skipped;
        if blocking {
            s = self
                .changed
                .wait_while(s, |s| s.has_frame && !s.stop)
                .unwrap_or_else(|p| p.into_inner());
        } else if s.has_frame
            && let Some(pos) = s
                .queue
                .iter()
                .position(|e| matches!(e, CaptureEvent::Frame(_)))
        {
            s.queue.remove(pos);
            s.dropped += 1;
        }
        if s.stop {
            return false;
        }
        s.queue.push_back(CaptureEvent::Frame(frame));
        s.has_frame = true;
        s.delivered += 1;
        self.changed.notify_all();
        true
    }

    fn finish(&self) {
        self.lock().finished = true;
        self.changed.notify_all();
    }

    fn pop(s: &mut State) -> Option<CaptureEvent> {
        let ev = s.queue.pop_front()?;
        if matches!(ev, CaptureEvent::Frame(_)) {
            s.has_frame = false;
        }
        Some(ev)
    }
}

/// Reopen pauses: `min`, doubling to `max`.
#[derive(Debug, Clone)]
pub struct Backoff {
    spec: BackoffSpec,
    next: Duration,
}

impl Backoff {
    pub fn new(spec: BackoffSpec) -> Self {
        Backoff {
            spec,
            next: spec.min,
        }
    }

    /// The pause before the next attempt (then doubled, up to `max`).
    pub fn next_delay(&mut self) -> Duration {
        let d = self.next;
        self.next = (self.next * 2).min(self.spec.max);
        d
    }

    pub fn reset(&mut self) {
        self.next = self.spec.min;
    }
}

/// Sleeps so that frames leave at their timestamps (Realtime).
#[derive(Debug, Default)]
struct Pacer {
    origin: Option<(Instant, Duration)>,
}

impl Pacer {
    /// Wait until `captured_at` is due; false if a stop was requested.
    fn wait(&mut self, shared: &Shared, captured_at: Duration) -> bool {
        let (wall0, media0) = *self.origin.get_or_insert((Instant::now(), captured_at));
        let due = wall0 + captured_at.saturating_sub(media0);
        let now = Instant::now();
        if due > now {
            return shared.sleep(due - now);
        }
        !shared.stopping()
    }
}

/// The consumer's end: receive frames and status events; dropping it stops
/// and joins the capture thread.
#[derive(Debug)]
pub struct CaptureHandle {
    shared: Arc<Shared>,
    join: Option<JoinHandle<()>>,
}

impl CaptureHandle {
    /// Start the thread; it opens the source itself through `factory`, so a
    /// camera missing at start-up is a `Lost` event, not an error here.
    pub fn spawn(factory: SourceFactory, spec: ThreadSpec) -> Result<CaptureHandle, CaptureError> {
        let shared = Arc::new(Shared::default());
        let inner = Arc::clone(&shared);
        let join = std::thread::Builder::new()
            .name("capture".into())
            .spawn(move || {
                // Whatever happens in a source, the consumer must learn that
                // the stream is over rather than wait for ever.
                let outcome = catch_unwind(AssertUnwindSafe(|| run(&inner, factory, spec)));
                if let Err(panic) = outcome {
                    let message = panic
                        .downcast_ref::<&str>()
                        .map(|s| (*s).to_owned())
                        .or_else(|| panic.downcast_ref::<String>().cloned())
                        .unwrap_or_else(|| "unknown panic".to_owned());
                    error!(%message, "the capture source panicked");
                    inner.push_status(CaptureEvent::Failed(CaptureError::Panicked { message }));
                }
                inner.finish();
            })
            .map_err(CaptureError::Spawn)?;
        Ok(CaptureHandle {
            shared,
            join: Some(join),
        })
    }

    /// Start the thread on an already open source that is not reopened (a
    /// file: its errors are never transient).
    pub fn spawn_once(
        source: Box<dyn FrameSource>,
        spec: ThreadSpec,
    ) -> Result<CaptureHandle, CaptureError> {
        let what = source.describe();
        let mut once = Some(source);
        Self::spawn(
            Box::new(move || {
                once.take()
                    .ok_or_else(|| CaptureError::NotReopenable { what: what.clone() })
            }),
            spec,
        )
    }

    /// Start capturing from `kind`: a camera is opened (and reopened) by the
    /// thread; a file, folder or CSV is opened here, so that a file that
    /// cannot be opened is an error now. `speed` applies to recordings; a
    /// camera always runs newest-wins ([`Speed::Realtime`]): a live camera
    /// that waits for its consumer only serves stale frames.
    pub fn open(
        kind: &SourceKind,
        spec: &CaptureSpec,
        speed: Speed,
    ) -> Result<CaptureHandle, CaptureError> {
        let mut thread_spec = ThreadSpec {
            speed,
            backoff: spec.backoff,
        };
        match kind {
            SourceKind::Camera(_) => {
                thread_spec.speed = Speed::Realtime;
                let (kind, spec) = (kind.clone(), spec.clone());
                Self::spawn(Box::new(move || open_source(&kind, &spec)), thread_spec)
            }
            _ => Self::spawn_once(open_source(kind, spec)?, thread_spec),
        }
    }

    /// The next event, waiting as long as it takes; `None` once the thread
    /// has ended (end of stream, fatal error, stop) and everything was read.
    pub fn recv(&self) -> Option<CaptureEvent> {
        let mut s = self.shared.lock();
        loop {
            if let Some(ev) = Shared::pop(&mut s) {
                self.shared.changed.notify_all();
                return Some(ev);
            }
            if s.finished {
                return None;
            }
            s = self
                .shared
                .changed
                .wait(s)
                .unwrap_or_else(|p| p.into_inner());
        }
    }

    /// The next event, waiting at most `timeout`.
    pub fn recv_timeout(&self, timeout: Duration) -> Result<CaptureEvent, RecvTimeoutError> {
        let deadline = Instant::now() + timeout;
        let mut s = self.shared.lock();
        loop {
            if let Some(ev) = Shared::pop(&mut s) {
                self.shared.changed.notify_all();
                return Ok(ev);
            }
            if s.finished {
                return Err(RecvTimeoutError::Disconnected);
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(RecvTimeoutError::Timeout);
            }
            s = self
                .shared
                .changed
                .wait_timeout(s, deadline - now)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }

    /// Frames replaced in the slot before the consumer took them.
    pub fn dropped(&self) -> u64 {
        self.shared.lock().dropped
    }

    /// Frames handed to the slot (taken or dropped).
    pub fn delivered(&self) -> u64 {
        self.shared.lock().delivered
    }

    /// Frames the current source skipped as undecodable.
    pub fn skipped(&self) -> u64 {
        self.shared.lock().skipped
    }

    /// Whether the thread has ended (events may still be unread).
    pub fn is_finished(&self) -> bool {
        self.shared.lock().finished
    }
}

impl Drop for CaptureHandle {
    fn drop(&mut self) {
        self.shared.lock().stop = true;
        self.shared.changed.notify_all();
        if let Some(join) = self.join.take()
            && join.join().is_err()
        {
            error!("the capture thread could not be joined");
        }
    }
}

/// Frames per second and counters, logged every [`STATS_INTERVAL`].
struct Stats {
    since: Instant,
    frames: u64,
}

impl Stats {
    fn new() -> Self {
        Stats {
            since: Instant::now(),
            frames: 0,
        }
    }

    fn frame(&mut self, shared: &Shared, skipped: u64) {
        self.frames += 1;
        let elapsed = self.since.elapsed();
        if elapsed >= STATS_INTERVAL {
            let dropped = shared.lock().dropped;
            info!(
                fps = format_args!("{:.1}", self.frames as f64 / elapsed.as_secs_f64()),
                dropped, skipped, "capture"
            );
            *self = Stats::new();
        }
    }
}

/// The thread body.
fn run(shared: &Shared, mut factory: SourceFactory, spec: ThreadSpec) {
    let blocking = spec.speed == Speed::Max;
    let started = Instant::now();
    let mut backoff = Backoff::new(spec.backoff);
    let mut source: Option<Box<dyn FrameSource>> = None;
    let mut lost = false;
    let mut opened_before = false;
    let mut seq = 0u64;
    let mut offset = Duration::ZERO;
    let mut last_at = Duration::ZERO;
    let mut pacer = Pacer::default();
    let mut skipped_before = 0u64;
    let mut stats = Stats::new();

    loop {
        if shared.stopping() {
            return;
        }
        let src = match source.as_mut() {
            Some(src) => src,
            None => match factory() {
                Ok(src) => {
                    info!(source = %src.describe(), "capture source opened");
                    if opened_before {
                        offset = started.elapsed().max(last_at);
                        pacer = Pacer::default();
                    }
                    opened_before = true;
                    source.insert(src)
                }
                Err(err) if err.is_transient() => {
                    let delay = backoff.next_delay();
                    warn!(cause = %err, retry_in_ms = delay.as_millis() as u64, "capture source unavailable");
                    if !lost {
                        lost = true;
                        shared.push_status(CaptureEvent::Lost { cause: err });
                    }
                    if !shared.sleep(delay) {
                        return;
                    }
                    continue;
                }
                Err(err) => {
                    error!(cause = %err, "capture source cannot be opened");
                    shared.push_status(CaptureEvent::Failed(err));
                    return;
                }
            },
        };
        match src.next_frame() {
            Ok(Some(mut frame)) => {
                if lost {
                    lost = false;
                    info!(source = %src.describe(), "capture source back");
                    shared.push_status(CaptureEvent::Back);
                }
                backoff.reset();
                frame.seq = seq;
                seq += 1;
                frame.captured_at += offset;
                last_at = last_at.max(frame.captured_at);
                if spec.speed == Speed::Realtime && !pacer.wait(shared, frame.captured_at) {
                    return;
                }
                let row = src.current_row().cloned();
                let skipped = skipped_before + src.skipped();
                trace!(
                    seq = frame.seq,
                    at_ms = frame.captured_at.as_millis() as u64,
                    "frame captured"
                );
                if !shared.deliver(CapturedFrame { frame, row }, blocking, skipped) {
                    return;
                }
                stats.frame(shared, skipped);
            }
            Ok(None) => {
                info!(source = %src.describe(), frames = seq, skipped = skipped_before + src.skipped(),
                    "capture source ended");
                return;
            }
            Err(err) if err.is_transient() => {
                skipped_before += src.skipped();
                source = None;
                let delay = backoff.next_delay();
                warn!(cause = %err, retry_in_ms = delay.as_millis() as u64, "capture source lost");
                if !lost {
                    lost = true;
                    shared.push_status(CaptureEvent::Lost { cause: err });
                }
                if !shared.sleep(delay) {
                    return;
                }
            }
            Err(err) => {
                error!(cause = %err, "capture source failed");
                shared.push_status(CaptureEvent::Failed(err));
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_to_the_cap_and_resets() {
        let mut b = Backoff::new(BackoffSpec::default());
        let secs: Vec<u64> = (0..9).map(|_| b.next_delay().as_secs()).collect();
        assert_eq!(secs, [1, 2, 4, 8, 16, 32, 64, 64, 64]);
        b.reset();
        assert_eq!(b.next_delay(), Duration::from_secs(1));
    }
}
