//! The recognizer thread: takes frames from the capture thread, runs each
//! through [`Recognizer::process`], and hands the results to the daemon task.
//!
//! A named `std::thread` ("recognizer"), not a tokio task: the work is CPU
//! bound and never finishes (tokio's `spawn_blocking` is for work that does).
//! It holds the [`CaptureHandle`]; dropping the [`RecognizerThread`] stops
//! and joins it, which in turn stops and joins the capture thread.
//!
//! Barometer readings ([`PressureInput`]) reach the recognizer in the same
//! loop: a live sensor's thread is drained at every turn and before every
//! frame; a recorded track (replay) gives each sample to the recognizer
//! before the first frame at or after its time, so a replay is the same
//! whatever the speed. A lost sensor makes the filter vision-only until it
//! is back.
//!
//! Reloads are coalesced: a reloaded site waits in a one-place slot, newest
//! wins, so a burst of SIGHUPs holds at most one pending site in memory
//! (an unbounded queue of whole sites grew RSS from 70 to 300 MB).
//!
//! Liveness: the loop bumps a heartbeat at least every [`POLL`], frames or
//! not, so the daemon pets systemd's watchdog only while this loop turns.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::RecvTimeoutError;
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tokio::sync::mpsc as tokio_mpsc;

use crate::capture::{CaptureEvent, CaptureHandle};
use crate::dataset::LabelledFrame;
use crate::pressure::thread::PressureFactory;
use crate::pressure::{
    DeviceSelector, Enabled, IioPressure, PressureEvent, PressureSample, PressureSource,
    PressureSpec, PressureThread, PressureThreadSpec, TrackCursor,
};
use crate::recognizer::filter::DecisionSpec;
use crate::recognizer::landmarks::Site;
use crate::recognizer::recognize::{Recognition, Recognizer};

/// Longest wait for a frame before the loop turns anyway.
pub const POLL: Duration = Duration::from_millis(250);

/// What the recognizer thread reports.
#[derive(Debug)]
pub enum RecognizerMsg {
    Recognition {
        recognition: Box<Recognition>,
        /// The labels row of the frame (labels CSV replay).
        row: Option<Box<LabelledFrame>>,
        /// The barometer's height at the frame (m, relative to its first reading).
        height_m: Option<f64>,
    },
    /// The barometer is missing or failed (once per outage): vision only.
    PressureLost {
        cause: String,
        t: f64,
    },
    /// Barometer readings flow again.
    PressureBack {
        t: f64,
    },
    CameraLost {
        cause: String,
        t: f64,
    },
    CameraBack {
        t: f64,
    },
    /// The source failed for good.
    Failed {
        cause: String,
    },
    /// The recording ended (replay); nothing follows.
    Ended,
    /// A reloaded site is in use.
    Reloaded {
        places: usize,
        landmarks: usize,
    },
}

/// Where the daemon's barometer readings come from (see [`PressureInput`]).
pub enum PressureFeed {
    /// None: vision only (replays without a track).
    None,
    /// The board's IIO sensor as the `[pressure]` config says (`run`).
    Sensor,
    /// A recorded track on the frames' clock (`replay --pressure`).
    Track(Vec<PressureSample>),
    /// A sensor opened (and reopened) by a factory: tests inject failing ones.
    Factory(PressureFactory, PressureThreadSpec),
}

impl std::fmt::Debug for PressureFeed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PressureFeed::None => write!(f, "no barometer"),
            PressureFeed::Sensor => write!(f, "the configured barometer"),
            PressureFeed::Track(t) => write!(f, "a track of {} samples", t.len()),
            PressureFeed::Factory(_, spec) => write!(f, "factory ({spec:?})"),
        }
    }
}

/// Barometer readings as the recognizer thread takes them.
#[derive(Debug)]
pub enum PressureInput {
    None,
    /// A live sensor's thread.
    Live(PressureThread),
    /// A recorded track, consumed in time order.
    Track(TrackCursor),
}

impl PressureInput {
    /// Start what `feed` asks for; times are seconds since `origin` (the
    /// frames' clock). With `enabled = "auto"` a sensor not found now means
    /// no barometer (logged once); with "on" it is retried with backoff.
    pub fn start(
        feed: PressureFeed,
        spec: &PressureSpec,
        origin: Instant,
    ) -> Result<PressureInput, crate::pressure::PressureError> {
        let thread_spec = PressureThreadSpec {
            period: spec.period,
            backoff: spec.backoff,
        };
        match feed {
            PressureFeed::None => Ok(PressureInput::None),
            PressureFeed::Track(samples) => Ok(PressureInput::Track(TrackCursor::new(samples))),
            PressureFeed::Factory(factory, spec) => {
                PressureThread::spawn(factory, spec, origin).map(PressureInput::Live)
            }
            PressureFeed::Sensor => {
                match spec.enabled {
                    Enabled::Off => return Ok(PressureInput::None),
                    Enabled::Auto => {
                        if let Err(e) = IioPressure::find(&spec.sysfs_root, &spec.device) {
                            tracing::info!(cause = %e, "no barometer: floors by vision only");
                            return Ok(PressureInput::None);
                        }
                    }
                    Enabled::On => {}
                }
                let (root, device): (std::path::PathBuf, DeviceSelector) =
                    (spec.sysfs_root.clone(), spec.device.clone());
                let factory: PressureFactory = Box::new(move || {
                    IioPressure::find(&root, &device)
                        .map(|p| Box::new(p) as Box<dyn PressureSource>)
                });
                PressureThread::spawn(factory, thread_spec, origin).map(PressureInput::Live)
            }
        }
    }
}

/// Counters shared with the daemon task.
#[derive(Debug, Default)]
pub struct Counters {
    /// Milliseconds since the thread started, at the last loop turn.
    pub heartbeat_ms: AtomicU64,
    /// Frames the capture thread dropped because recognition was busy.
    pub dropped: AtomicU64,
}

/// The site waiting to be used: one place, the newest reload wins.
#[derive(Debug, Default)]
pub struct ReloadSlot {
    pending: Mutex<Option<Site>>,
}

impl ReloadSlot {
    /// Offer `site`, dropping any site offered before and not yet taken.
    /// True if one was dropped (coalesced).
    pub fn put(&self, site: Site) -> bool {
        let mut pending = self.pending.lock().unwrap_or_else(PoisonError::into_inner);
        pending.replace(site).is_some()
    }

    pub fn take(&self) -> Option<Site> {
        self.pending
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .take()
    }
}

/// Handle of the running thread.
#[derive(Debug)]
pub struct RecognizerThread {
    reload: Arc<ReloadSlot>,
    stop: Arc<AtomicBool>,
    counters: Arc<Counters>,
    started: Instant,
    join: Option<JoinHandle<()>>,
}

impl RecognizerThread {
    /// Start recognising `capture`'s frames; results go to `out`.
    pub fn spawn(
        capture: CaptureHandle,
        recognizer: Recognizer,
        decision: DecisionSpec,
        pressure: PressureInput,
        out: tokio_mpsc::Sender<RecognizerMsg>,
    ) -> std::io::Result<RecognizerThread> {
        let reload = Arc::new(ReloadSlot::default());
        let reloads = reload.clone();
        let stop = Arc::new(AtomicBool::new(false));
        let counters = Arc::new(Counters::default());
        let started = Instant::now();
        let worker = Worker {
            capture,
            recognizer,
            decision,
            pressure,
            out,
            reloads,
            stop: stop.clone(),
            counters: counters.clone(),
            started,
            last_t: 0.0,
        };
        let join = std::thread::Builder::new()
            .name("recognizer".into())
            .spawn(move || worker.run())?;
        Ok(RecognizerThread {
            reload,
            stop,
            counters,
            started,
            join: Some(join),
        })
    }

    /// Use `site` from the next frame on.
    pub fn reload(&self, site: Site) {
        if self.reload.put(site) {
            tracing::info!("an earlier reload was not in use yet; only the newest is kept");
        }
    }

    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// How long ago the loop last turned.
    pub fn since_heartbeat(&self) -> Duration {
        let now = self.started.elapsed().as_millis() as u64;
        Duration::from_millis(
            now.saturating_sub(self.counters.heartbeat_ms.load(Ordering::Relaxed)),
        )
    }

    /// True while the thread runs.
    pub fn is_running(&self) -> bool {
        self.join.as_ref().is_some_and(|j| !j.is_finished())
    }
}

impl Drop for RecognizerThread {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(j) = self.join.take() {
            let _ = j.join();
        }
    }
}

struct Worker {
    capture: CaptureHandle,
    recognizer: Recognizer,
    decision: DecisionSpec,
    pressure: PressureInput,
    out: tokio_mpsc::Sender<RecognizerMsg>,
    reloads: Arc<ReloadSlot>,
    stop: Arc<AtomicBool>,
    counters: Arc<Counters>,
    started: Instant,
    last_t: f64,
}

impl Worker {
    fn run(mut self) {
        while !self.stop.load(Ordering::Relaxed) {
            self.beat();
            if let Some(site) = self.reloads.take() {
                let (places, landmarks) = (site.places.len(), site.landmark_count());
                self.recognizer.replace_site(site, &self.decision);
                super::log_buildings(&self.recognizer);
                if !self.send(RecognizerMsg::Reloaded { places, landmarks }) {
                    return;
                }
            }
            if !self.drain_pressure(None) {
                return;
            }
            let msg = match self.capture.recv_timeout(POLL) {
                Ok(CaptureEvent::Frame(captured)) => {
                    let t = captured.frame.captured_at.as_secs_f64();
                    if !self.drain_pressure(Some(t)) {
                        return;
                    }
                    let recognition = self.recognizer.process(&captured.frame);
                    self.last_t = recognition.t;
                    tracing::trace!(
                        frame = recognition.seq,
                        quality = %recognition.quality,
                        ms = recognition.timings.total() * 1e3,
                        "recognised"
                    );
                    self.counters
                        .dropped
                        .store(self.capture.dropped(), Ordering::Relaxed);
                    RecognizerMsg::Recognition {
                        recognition: Box::new(recognition),
                        row: captured.row.map(Box::new),
                        height_m: self.recognizer.height_m(),
                    }
                }
                Ok(CaptureEvent::Lost { cause }) => {
                    // The belief is about where the user was; after an outage
                    // it says nothing about where they are.
                    self.recognizer.reset();
                    RecognizerMsg::CameraLost {
                        cause: cause.to_string(),
                        t: self.last_t,
                    }
                }
                Ok(CaptureEvent::Back) => RecognizerMsg::CameraBack { t: self.last_t },
                Ok(CaptureEvent::Failed(e)) => {
                    let _ = self.send(RecognizerMsg::Failed {
                        cause: e.to_string(),
                    });
                    return;
                }
                Err(RecvTimeoutError::Timeout) => continue,
                Err(RecvTimeoutError::Disconnected) => {
                    let _ = self.send(RecognizerMsg::Ended);
                    return;
                }
            };
            if !self.send(msg) {
                return;
            }
        }
    }

    /// Give the recognizer the barometer readings due: a live sensor's
    /// unread events, or a track's samples up to `frame_t` (before a frame;
    /// None between frames, when a track waits). False once the daemon task
    /// is gone.
    fn drain_pressure(&mut self, frame_t: Option<f64>) -> bool {
        let events: Vec<PressureEvent> = match &mut self.pressure {
            PressureInput::None => return true,
            PressureInput::Live(thread) => thread.drain(),
            PressureInput::Track(cursor) => {
                let Some(t) = frame_t else { return true };
                cursor
                    .due(t)
                    .iter()
                    .map(|&s| PressureEvent::Sample(s))
                    .collect()
            }
        };
        for event in events {
            let msg = match event {
                PressureEvent::Sample(s) => {
                    self.recognizer.observe_pressure(s);
                    continue;
                }
                PressureEvent::Lost { cause } => {
                    self.recognizer.lose_pressure();
                    RecognizerMsg::PressureLost {
                        cause,
                        t: self.last_t,
                    }
                }
                PressureEvent::Back => RecognizerMsg::PressureBack { t: self.last_t },
            };
            if !self.send(msg) {
                return false;
            }
        }
        true
    }

    fn beat(&self) {
        let ms = self.started.elapsed().as_millis() as u64;
        self.counters.heartbeat_ms.store(ms, Ordering::Relaxed);
    }

    /// Hand a message to the daemon task (blocking while its queue is full:
    /// in a replay every recognition must be recorded). False once the
    /// daemon task is gone or a stop was requested.
    fn send(&self, msg: RecognizerMsg) -> bool {
        let mut msg = msg;
        loop {
            match self.out.try_send(msg) {
                Ok(()) => return true,
                Err(tokio_mpsc::error::TrySendError::Closed(_)) => return false,
                Err(tokio_mpsc::error::TrySendError::Full(m)) => {
                    if self.stop.load(Ordering::Relaxed) {
                        return false;
                    }
                    self.beat();
                    msg = m;
                    std::thread::sleep(Duration::from_millis(2));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recognizer::landmarks::tests::tiny_model;

    fn site(width: u32) -> Site {
        let mut model = tiny_model();
        model.processing_width = width;
        Site {
            dir: "site".into(),
            model,
            places: Vec::new(),
            landmarks: Vec::new(),
            floor_heights: Default::default(),
            names: Default::default(),
            buildings: Default::default(),
            matching: None,
            landmarks_on_disk: None,
        }
    }

    #[test]
    fn a_burst_of_reloads_keeps_one_pending_site_the_newest() {
        let slot = ReloadSlot::default();
        assert!(!slot.put(site(100)));
        for w in 101..140 {
            assert!(slot.put(site(w)), "coalesced");
        }
        assert_eq!(slot.take().map(|s| s.model.processing_width), Some(139));
        assert!(slot.take().is_none());
    }
}
