//! The tokio orchestration of capture, recognition and speech: the service
//! (`roomsense run`) and its recorded twin (`roomsense replay`, `demo`).
//!
//! ```text
//! capture thread --Frame--> bounded(1), newest wins (camera) --> recognizer thread
//!   --RecognizerMsg--> bounded mpsc --> daemon task --Utterance--> speech thread
//!                                        ^ signals, control socket, timers
//! ```
//!
//! The daemon task is one `tokio::select!` loop over a closed set of events:
//! recognitions and camera status from the recognizer thread, speech reports,
//! "where am I?" requests (SIGUSR1 or the control socket), SIGHUP (reload the
//! site), the watchdog and status timers, and the injected shutdown future
//! (SIGTERM/SIGINT in `main`, a oneshot in tests).
//!
//! Invariants: only this module knows about tokio; speech never blocks
//! recognition (the speaker's slot is newest-wins); every decided
//! announcement is written to the events file before it is handed to speech,
//! so replays are deterministic whatever the speech stage manages to say.

pub mod announce;
pub mod control;
pub mod events;
pub mod notify;
pub mod recognizer;

use std::future::Future;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use tokio::signal::unix::{SignalKind, signal};
use tokio::sync::mpsc;

use crate::capture::{CaptureHandle, SourceFactory, SourceKind, Speed, ThreadSpec};
use crate::config::Config;
use crate::recognizer::filter::Target;
use crate::recognizer::landmarks::Site;
use crate::recognizer::recognize::Recognizer;
use crate::speech::{self, Speaker, SpeechOutcome, SpeechReport, SpeechSpec, Utterance};
use announce::Announcer;
use control::{Command, ControlRequest};
use events::{EventLog, EventRecord};
use notify::Notifier;
pub use recognizer::PressureFeed;
use recognizer::{PressureInput, RecognizerMsg, RecognizerThread};

/// Queue between the recognizer thread and the daemon task: deep enough to
/// ride out a slow events-file write, small enough to bound memory.
const RECOGNITION_QUEUE: usize = 64;
const SPEECH_REPORT_QUEUE: usize = 64;

/// Where frames come from.
pub enum FrameInput {
    /// A camera, video, folder or labels CSV, opened with the config.
    Kind(SourceKind),
    /// A source opened (and reopened after transient errors) by a factory:
    /// tests inject failing sources this way.
    Factory(SourceFactory, Speed),
}

impl std::fmt::Debug for FrameInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FrameInput::Kind(k) => write!(f, "{k:?}"),
            FrameInput::Factory(_, speed) => write!(f, "factory ({speed:?})"),
        }
    }
}

/// What to run.
#[derive(Debug)]
pub struct RunSpec {
    pub config: Config,
    pub site: Site,
    pub source: FrameInput,
    pub speed: Speed,
    pub events: Option<PathBuf>,
    /// Record every announcement as a WAV file here.
    pub wav_dir: Option<PathBuf>,
    /// Serve "where am I?" on this unix socket.
    pub control_socket: Option<PathBuf>,
    /// Print each announcement on stdout (replay, demo).
    pub echo: bool,
    /// If the configured speech backend cannot start (espeak-ng missing),
    /// warn and print instead of failing (replay, demo; never the service).
    pub speech_fallback: bool,
    /// Barometer readings: the configured sensor, a recorded track, or none.
    pub pressure: PressureFeed,
}

/// One announcement as decided.
#[derive(Debug, Clone, PartialEq)]
pub struct Said {
    pub frame: Option<u64>,
    pub t: f64,
    pub place: Option<String>,
    pub text: String,
}

/// How many announcements a [`RunSummary`] keeps: a replay or the demo says
/// far fewer; a service running for months would otherwise keep every
/// `where` request (the count goes on in [`RunSummary::said_total`]).
pub const SAID_KEPT: usize = 1024;

/// What a run did.
#[derive(Debug, Clone, Default)]
pub struct RunSummary {
    pub frames: u64,
    pub unusable_frames: u64,
    pub dropped_frames: u64,
    /// The first [`SAID_KEPT`] announcements.
    pub said: Vec<Said>,
    /// Every announcement decided, kept or not.
    pub said_total: u64,
    /// Per-frame recognition time (ms).
    pub mean_ms: f64,
    pub p95_ms: f64,
    pub wall_seconds: f64,
}

impl RunSummary {
    /// Count an announcement, keeping it while there is room.
    pub fn record(&mut self, said: Said) {
        self.said_total += 1;
        if self.said.len() < SAID_KEPT {
            self.said.push(said);
        }
    }
}

/// Build a runtime and run (for `main`, which passes SIGTERM/SIGINT).
pub fn run_blocking(spec: RunSpec) -> anyhow::Result<RunSummary> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the tokio runtime")?;
    runtime.block_on(async {
        let shutdown = async {
            let term = signal(SignalKind::terminate());
            let int = signal(SignalKind::interrupt());
            match (term, int) {
                (Ok(mut t), Ok(mut i)) => {
                    tokio::select! {
                        _ = t.recv() => tracing::info!("SIGTERM: shutting down"),
                        _ = i.recv() => tracing::info!("SIGINT: shutting down"),
                    }
                }
                _ => std::future::pending::<()>().await,
            }
        };
        run(spec, shutdown).await
    })
}

/// Open the speech sink the spec asks for (with the optional fallback).
fn open_speaker(
    spec: &SpeechSpec,
    fallback: bool,
    reports: mpsc::Sender<SpeechReport>,
) -> anyhow::Result<Speaker> {
    let sink = match speech::open_sink(spec) {
        Ok(s) => s,
        Err(e) if fallback => {
            tracing::warn!(cause = %e, "speech backend unavailable; printing announcements instead");
            let printing = SpeechSpec {
                backend: "log",
                ..spec.clone()
            };
            speech::open_sink(&printing).context("cannot open even the log speech backend")?
        }
        Err(e) => return Err(e).context("cannot start speech"),
    };
    Speaker::spawn(sink, spec, move |r| {
        // The daemon task is gone during shutdown: nothing left to record.
        let _ = reports.try_send(r);
    })
    .context("cannot start the speech thread")
}

/// Rolling per-frame statistics for the periodic status line.
#[derive(Debug, Default)]
struct Window {
    started: Option<Instant>,
    frames: u64,
    ms: Vec<f64>,
}

impl Window {
    fn add(&mut self, ms: f64) {
        self.started.get_or_insert_with(Instant::now);
        self.frames += 1;
        self.ms.push(ms);
    }

    /// (fps, p95 ms), and restart.
    fn take(&mut self) -> (f64, f64) {
        let secs = self.started.map_or(0.0, |s| s.elapsed().as_secs_f64());
        let fps = if secs > 0.0 {
            self.frames as f64 / secs
        } else {
            0.0
        };
        let p95 = percentile(&mut self.ms, 0.95);
        *self = Window::default();
        (fps, p95)
    }
}

/// Per-frame latencies of a whole run in fixed memory: counts in buckets
/// [`LATENCY_GROWTH`] apart (1 %), from [`LATENCY_FLOOR_MS`] to past an
/// hour, so a run of any length costs the same few KB (keeping every
/// frame's time grew ~9 bytes a frame, forever).
#[derive(Debug, Clone)]
struct Latencies {
    count: u64,
    sum: f64,
    buckets: Vec<u64>,
}

const LATENCY_FLOOR_MS: f64 = 0.01;
const LATENCY_GROWTH: f64 = 1.01;
/// 0.01 ms * 1.01^2200 is about 3.2e7 ms: nine hours, beyond any frame.
const LATENCY_BUCKETS: usize = 2200;

impl Default for Latencies {
    fn default() -> Self {
        Latencies {
            count: 0,
            sum: 0.0,
            buckets: vec![0; LATENCY_BUCKETS],
        }
    }
}

impl Latencies {
    fn bucket(ms: f64) -> usize {
        if ms.is_nan() || ms <= LATENCY_FLOOR_MS {
            return 0;
        }
        let i = ((ms / LATENCY_FLOOR_MS).ln() / LATENCY_GROWTH.ln()) as usize;
        i.min(LATENCY_BUCKETS - 1)
    }

    fn add(&mut self, ms: f64) {
        self.count += 1;
        self.sum += ms;
        self.buckets[Self::bucket(ms)] += 1;
    }

    fn mean(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum / self.count as f64
        }
    }

    /// The `q` quantile, to within a bucket (1 %).
    fn quantile(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((self.count - 1) as f64 * q).round() as u64;
        let mut seen = 0;
        for (i, &n) in self.buckets.iter().enumerate() {
            seen += n;
            if seen > rank {
                // The bucket's geometric middle.
                return LATENCY_FLOOR_MS * LATENCY_GROWTH.powf(i as f64 + 0.5);
            }
        }
        LATENCY_FLOOR_MS * LATENCY_GROWTH.powf(LATENCY_BUCKETS as f64)
    }
}

fn percentile(values: &mut [f64], q: f64) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.sort_by(f64::total_cmp);
    let i = ((values.len() as f64 - 1.0) * q).round() as usize;
    values[i.min(values.len() - 1)]
}

/// Run the pipeline until the recording ends, the source fails for good, or
/// `shutdown` completes.
pub async fn run(spec: RunSpec, shutdown: impl Future<Output = ()>) -> anyhow::Result<RunSummary> {
    let started = Instant::now();
    let notifier = Notifier::from_env();
    let config = spec.config;
    let mut speech_spec = config.speech.clone();
    if let Some(dir) = &spec.wav_dir {
        speech_spec.record_dir = Some(dir.clone());
    }
    let mut events = spec
        .events
        .as_deref()
        .map(EventLog::create)
        .transpose()
        .context("cannot open the events file")?;

    let site_dir = spec.site.dir.clone();
    let mut capture_spec = config.capture.clone();
    // Descriptors are only comparable at the size the site was enrolled at.
    capture_spec.processing_width = spec.site.model.processing_width;
    capture_spec.camera.processing_width = spec.site.model.processing_width;
    let mut announcer = Announcer::new(&spec.site, speech_spec.templates.clone());
    let recognizer = Recognizer::new(spec.site, &config.decision, capture_spec.quality);
    let source_name = format!("{:?}", spec.source);
    let capture = match spec.source {
        FrameInput::Kind(kind) => CaptureHandle::open(&kind, &capture_spec, spec.speed),
        FrameInput::Factory(factory, speed) => CaptureHandle::spawn(
            factory,
            ThreadSpec {
                speed,
                backoff: capture_spec.backoff,
            },
        ),
    }
    .with_context(|| format!("cannot open {source_name}"))?;
    // The capture thread has just started: its clock is the pressure's.
    let pressure = PressureInput::start(spec.pressure, &config.pressure, Instant::now())
        .context("cannot start the barometer")?;

    let (rec_tx, mut rec_rx) = mpsc::channel(RECOGNITION_QUEUE);
    let thread = RecognizerThread::spawn(
        capture,
        recognizer,
        config.decision.clone(),
        pressure,
        rec_tx,
    )
    .context("cannot start the recognizer thread")?;
    let (report_tx, mut report_rx) = mpsc::channel(SPEECH_REPORT_QUEUE);
    let speaker = open_speaker(&speech_spec, spec.speech_fallback, report_tx)?;
    let (ctl_tx, mut ctl_rx) = mpsc::channel::<ControlRequest>(8);
    let _control = match &spec.control_socket {
        Some(path) => Some(
            control::listen(path, config.daemon.max_control_connections, ctl_tx.clone())
                .context("cannot start the control socket")?,
        ),
        None => None,
    };
    let mut usr1 = signal(SignalKind::user_defined1()).context("cannot watch SIGUSR1")?;
    let mut hup = signal(SignalKind::hangup()).context("cannot watch SIGHUP")?;
    let watchdog_period = notifier.ping_period().unwrap_or(Duration::from_secs(3600));
    // First ticks one period from now (an interval's first tick is immediate).
    let mut watchdog = tokio::time::interval_at(
        tokio::time::Instant::now() + watchdog_period,
        watchdog_period,
    );
    let mut status = tokio::time::interval_at(
        tokio::time::Instant::now() + config.daemon.status_interval,
        config.daemon.status_interval,
    );
    tokio::pin!(shutdown);

    notifier.ready();
    tracing::info!(source = %source_name, site = %site_dir.display(), "roomsense running");

    let mut summary = RunSummary::default();
    let mut window = Window::default();
    let mut all_ms = Latencies::default();
    let mut last: Option<Target> = None;
    let mut last_frame: Option<u64> = None;
    let mut last_t = 0.0;
    let mut last_height: Option<f64> = None;
    let mut failure: Option<String> = None;

    let say = |u: Utterance,
               t: f64,
               events: &mut Option<EventLog>,
               summary: &mut RunSummary|
     -> anyhow::Result<()> {
        if let Some(log) = events.as_mut() {
            log.write(&EventRecord::Utterance {
                frame: u.frame,
                t,
                place: u.place.clone(),
                kind: u.kind.as_str().to_owned(),
                text: u.text.clone(),
            })?;
        }
        if spec.echo {
            // A closed stdout (`replay | head`) stops the echo, not the replay.
            use std::io::Write;
            let _ = writeln!(std::io::stdout().lock(), "[{t:7.1} s] {}", u.text);
        }
        summary.record(Said {
            frame: u.frame,
            t,
            place: u.place.clone(),
            text: u.text.clone(),
        });
        speaker.say(u);
        Ok(())
    };

    loop {
        tokio::select! {
            msg = rec_rx.recv() => {
                let Some(msg) = msg else { break };
                match msg {
                    RecognizerMsg::Recognition { recognition: r, row, height_m } => {
                        summary.frames += 1;
                        if !r.quality.is_ok() {
                            summary.unusable_frames += 1;
                        }
                        let ms = r.timings.total() * 1e3;
                        window.add(ms);
                        all_ms.add(ms);
                        last_frame = Some(r.seq);
                        last_t = r.t;
                        last_height = height_m;
                        if let Some(log) = events.as_mut() {
                            log.write(&EventRecord::Recognition {
                                frame: r.seq,
                                t: r.t,
                                place: r.best.map(|(p, _)| announcer.label(p).to_owned()),
                                score: r.best.map(|(_, s)| s),
                                runner_up: r.runner_up.map(|(p, _)| announcer.label(p).to_owned()),
                                runner_up_score: r.runner_up.map(|(_, s)| s),
                                quality: r.quality.to_string(),
                                belief: r.best.map(|_| announcer.label(r.decision.best).to_owned()),
                                probability: r.decision.probability,
                                certain: announcer.target_label(&r.decision.certain),
                                truth: row.as_ref().and_then(|row| row.get("place").map(str::to_owned)),
                                ms,
                                height_m,
                            })?;
                        }
                        if let Some(target) = &r.decision.announce {
                            last = Some(target.clone());
                            say(announcer.utterance(target, Some(r.seq)), r.t, &mut events, &mut summary)?;
                        }
                    }
                    RecognizerMsg::CameraLost { cause, t } => {
                        tracing::warn!(cause = %cause, "camera lost");
                        if let Some(log) = events.as_mut() {
                            log.write(&EventRecord::Capture { t, status: "lost".into(), cause: Some(cause) })?;
                        }
                        last = None;
                        say(speech_spec.templates.camera_lost(), t, &mut events, &mut summary)?;
                    }
                    RecognizerMsg::CameraBack { t } => {
                        tracing::info!("camera back");
                        if let Some(log) = events.as_mut() {
                            log.write(&EventRecord::Capture { t, status: "back".into(), cause: None })?;
                        }
                        say(speech_spec.templates.camera_back(), t, &mut events, &mut summary)?;
                    }
                    RecognizerMsg::PressureLost { cause, t } => {
                        tracing::warn!(cause = %cause, "barometer lost: floors by vision only");
                        if let Some(log) = events.as_mut() {
                            log.write(&EventRecord::Pressure { t, status: "lost".into(), cause: Some(cause) })?;
                        }
                    }
                    RecognizerMsg::PressureBack { t } => {
                        tracing::info!("barometer back");
                        if let Some(log) = events.as_mut() {
                            log.write(&EventRecord::Pressure { t, status: "back".into(), cause: None })?;
                        }
                    }
                    RecognizerMsg::Failed { cause } => {
                        if let Some(log) = events.as_mut() {
                            log.write(&EventRecord::Capture { t: last_t, status: "failed".into(), cause: Some(cause.clone()) })?;
                        }
                        failure = Some(cause);
                        break;
                    }
                    RecognizerMsg::Ended => break,
                    RecognizerMsg::Reloaded { places, landmarks } => {
                        tracing::info!(places, landmarks, "site reloaded");
                        notifier.ready();
                    }
                }
            }
            report = report_rx.recv() => {
                if let (Some(r), Some(log)) = (report, events.as_mut()) {
                    log.write(&speech_event(&r))?;
                }
            }
            request = ctl_rx.recv() => {
                let Some(req) = request else { continue };
                let answer = match req.command {
                    Command::Where => {
                        let u = announcer.repeat(last.as_ref(), last_frame);
                        let text = u.text.clone();
                        say(u, last_t, &mut events, &mut summary)?;
                        text
                    }
                    Command::Status => serde_json::json!({
                        "place": last.as_ref().and_then(|t| announcer.target_label(t)),
                        "frames": summary.frames,
                        "dropped": thread.counters().dropped.load(std::sync::atomic::Ordering::Relaxed),
                        "uptime_seconds": started.elapsed().as_secs_f64(),
                        "height_m": last_height,
                    })
                    .to_string(),
                };
                let _ = req.reply.send(answer);
            }
            _ = usr1.recv() => {
                tracing::info!("SIGUSR1: where am I?");
                say(announcer.repeat(last.as_ref(), last_frame), last_t, &mut events, &mut summary)?;
            }
            _ = hup.recv() => {
                tracing::info!(site = %site_dir.display(), "SIGHUP: reloading the site");
                notifier.reloading();
                let dir = site_dir.clone();
                match tokio::task::spawn_blocking(move || Site::load(&dir)).await {
                    Ok(Ok(site)) => {
                        announcer = Announcer::new(&site, speech_spec.templates.clone());
                        last = None;
                        thread.reload(site);
                    }
                    Ok(Err(e)) => {
                        // Keep the site in use: a half-enrolled site must not silence the device.
                        tracing::error!(cause = %e, "reload failed; keeping the current site");
                        notifier.ready();
                    }
                    Err(e) => tracing::error!(cause = %e, "reload task failed"),
                }
            }
            _ = watchdog.tick() => {
                if thread.is_running() && thread.since_heartbeat() < watchdog_period * 2 {
                    notifier.watchdog();
                } else {
                    tracing::error!(since = ?thread.since_heartbeat(), "recognizer loop is stuck; not petting the watchdog");
                }
            }
            _ = status.tick() => {
                let (fps, p95) = window.take();
                let dropped = thread.counters().dropped.load(std::sync::atomic::Ordering::Relaxed);
                let place = last.as_ref().map(|t| announcer.utterance(t, None).text).unwrap_or_else(|| "no place yet".into());
                tracing::info!(fps = format!("{fps:.1}"), dropped, p95_ms = format!("{p95:.1}"), place = %place, "status");
                notifier.status(&format!("{place}; {fps:.1} fps, {dropped} dropped, p95 {p95:.0} ms"));
            }
            _ = &mut shutdown => break,
        }
    }
    notifier.stopping();
    summary.dropped_frames = thread
        .counters()
        .dropped
        .load(std::sync::atomic::Ordering::Relaxed);
    drop(thread);
    // The speaker says what is still pending and fresh, then joins.
    drop(speaker);
    while let Ok(r) = report_rx.try_recv() {
        if let Some(log) = events.as_mut() {
            log.write(&speech_event(&r))?;
        }
    }
    if let Some(log) = events.as_mut() {
        log.flush()?;
    }
    summary.mean_ms = all_ms.mean();
    summary.p95_ms = all_ms.quantile(0.95);
    summary.wall_seconds = started.elapsed().as_secs_f64();
    if let Some(cause) = failure {
        anyhow::bail!("the frame source failed: {cause}");
    }
    Ok(summary)
}

fn speech_event(r: &SpeechReport) -> EventRecord {
    let u = &r.utterance;
    let (outcome, delivery, wav, error) = match &r.outcome {
        SpeechOutcome::Spoken { delivery, wav, .. } => (
            "spoken",
            Some(delivery.as_str().to_owned()),
            wav.clone(),
            None,
        ),
        SpeechOutcome::Stale { .. } => ("stale", None, None, None),
        SpeechOutcome::Failed { error } => ("failed", None, None, Some(error.to_string())),
    };
    EventRecord::Speech {
        frame: u.frame,
        kind: u.kind.as_str().to_owned(),
        text: u.text.clone(),
        outcome: outcome.to_owned(),
        delivery,
        wav,
        error,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_summary_keeps_a_bounded_number_of_announcements_and_counts_all() {
        let mut summary = RunSummary::default();
        for i in 0..SAID_KEPT as u64 * 3 {
            summary.record(Said {
                frame: Some(i),
                t: i as f64,
                place: None,
                text: "You are in the kitchen".into(),
            });
        }
        assert_eq!(summary.said.len(), SAID_KEPT);
        assert_eq!(summary.said_total, SAID_KEPT as u64 * 3);
    }

    #[test]
    fn latencies_use_fixed_memory_and_quantiles_are_within_a_bucket() {
        let mut l = Latencies::default();
        let mut exact = Vec::new();
        for i in 0..200_000u32 {
            let ms = 20.0 + f64::from(i % 1000) * 0.1;
            l.add(ms);
            exact.push(ms);
        }
        assert_eq!(l.buckets.len(), LATENCY_BUCKETS);
        let want = percentile(&mut exact, 0.95);
        let got = l.quantile(0.95);
        assert!((got / want - 1.0).abs() < 0.011, "{got} vs {want}");
        assert!((l.mean() - 69.95).abs() < 1e-6, "{}", l.mean());
        for odd in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e300] {
            l.add(odd);
        }
        assert_eq!(Latencies::default().quantile(0.95), 0.0);
    }
}
