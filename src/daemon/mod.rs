//! The tokio orchestration of capture, recognition and speech: the service
//! (`roomsense run`) and its recorded twin (`roomsense replay`, `demo`).
//!
//! ```text
//! capture thread --Frame--> bounded(1), newest wins (camera) --> recognizer thread
//!   --RecognizerMsg--> bounded mpsc --> daemon task --Utterance--> speech thread
//!                                        ^ signals, control socket, timers
//! ```
//!
//! The daemon task is a small state machine: a `Daemon` holds the state,
//! `Daemon::next_event` is one `tokio::select!` over a closed `Event`
//! (a recognizer message, a speech report, a control request, a signal, a
//! timer, shutdown), and each event has one short `handle_*` method.
//! Shutdown is injected: [`run`] takes a future and a channel of
//! [`Signal`]s; [`run_blocking`] wires them to SIGTERM/SIGINT and
//! SIGUSR1/SIGHUP ([`signals`]), tests pass a oneshot and a sender.
//!
//! A service with no usable site (nothing enrolled yet, or a broken site)
//! does not exit, which under systemd would be a restart loop: it says once
//! that no places are enrolled, logs a warning, reports ready, and waits,
//! looking for the site every [`SITE_RETRY`] and on SIGHUP. When a site
//! loads the camera opens and recognition starts as at boot.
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
pub mod signals;
mod stats;
pub mod wearer;

use std::future::Future;
use std::path::{Path, PathBuf};
use std::pin::Pin;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::Context;
use tokio::sync::mpsc;
use tokio::time::{Interval, MissedTickBehavior};

use crate::capture::{CaptureHandle, SourceFactory, SourceKind, Speed, ThreadSpec};
use crate::config::Config;
use crate::input::{Action, InputMsg};
use crate::recognizer::filter::Target;
use crate::recognizer::landmarks::{LandmarkError, Site};
use crate::recognizer::quality::FrameQuality;
use crate::recognizer::recognize::{Recognition, Recognizer};
use crate::speech::{self, Speaker, SpeechOutcome, SpeechReport, SpeechSpec, Utterance};
use announce::Announcer;
use control::{Command, ControlRequest};
use events::{EventLog, EventRecord};
use notify::Notifier;
pub use recognizer::PressureFeed;
use recognizer::{PressureInput, RecognizerMsg, RecognizerThread};
pub use signals::Signal;
use stats::{Latencies, Window};
use wearer::{Step, WearerSettings};

/// Queue between the recognizer thread and the daemon task: deep enough to
/// ride out a slow events-file write, small enough to bound memory.
const RECOGNITION_QUEUE: usize = 64;
const SPEECH_REPORT_QUEUE: usize = 64;
const CONTROL_QUEUE: usize = 8;
/// Key presses waiting for the loop; a wearer presses a few a second at most.
const INPUT_QUEUE: usize = 16;
/// How often a daemon without a usable site looks for one again: soon
/// enough that a helper who just enrolled hears the device start, rare
/// enough that a broken site's model is not re-read all the time.
pub const SITE_RETRY: Duration = Duration::from_secs(5);
/// The watchdog timer's period when systemd asks for none.
const NO_WATCHDOG: Duration = Duration::from_secs(3600);

/// Where frames come from.
pub enum FrameInput {
    /// A camera, video, folder or labels CSV, opened with the config.
    Kind(SourceKind),
    /// A source opened (and reopened after transient errors) by a factory:
    /// tests inject failing sources this way.
    Factory(SourceFactory),
}

impl std::fmt::Debug for FrameInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FrameInput::Kind(k) => write!(f, "{k:?}"),
            FrameInput::Factory(_) => write!(f, "factory"),
        }
    }
}

/// Which site to recognise.
#[derive(Debug)]
pub enum SiteInput {
    /// A site already loaded (demo, tests).
    Loaded(Box<Site>),
    /// The site in this folder (replay): a site that does not load is an
    /// error.
    Required(PathBuf),
    /// The site in this folder (the service): if it is missing or broken
    /// the daemon says so once and waits for it.
    Folder(PathBuf),
}

/// What to run.
#[derive(Debug)]
pub struct RunSpec {
    /// The validated config; `[daemon] control_socket` is served if set.
    pub config: Config,
    pub site: SiteInput,
    pub source: FrameInput,
    pub speed: Speed,
    pub events: Option<PathBuf>,
    /// Record every announcement as a WAV file here.
    pub wav_dir: Option<PathBuf>,
    /// Print each announcement on stdout (replay, demo).
    pub echo: bool,
    /// If the configured speech backend cannot start (espeak-ng missing),
    /// warn and print instead of failing (replay, demo; never the service).
    pub speech_fallback: bool,
    /// Barometer readings: the configured sensor, a recorded track, or none.
    pub pressure: PressureFeed,
    /// systemd's notification socket ([`Notifier::from_env`]), or a test's.
    pub notifier: Notifier,
    /// Say the start cue ("Ready") once recognition runs (the service).
    pub start_cue: bool,
    /// Also take the buttons from the terminal's keys (demo, replay).
    pub terminal_keys: bool,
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
    /// Frames that repeated the picture before, pixel for pixel.
    pub repeated_frames: u64,
    /// Frames matched against the building the wearer is in alone (a site
    /// of several buildings).
    pub one_building_frames: u64,
    pub dropped_frames: u64,
    /// The first [`SAID_KEPT`] announcements.
    pub said: Vec<Said>,
    /// Every announcement decided, kept or not.
    pub said_total: u64,
    /// Per-frame recognition time (ms).
    pub mean_ms: f64,
    pub p95_ms: f64,
    pub wall_seconds: f64,
    /// From the process's start to the first frame recognised (ms).
    pub first_frame_ms: Option<f64>,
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

/// The wearer's settings: the saved ones, else the config's.
fn wearer_settings(speech: &SpeechSpec, file: Option<&Path>) -> WearerSettings {
    let from_config = WearerSettings::starting(speech.voice.rate, speech.voice.volume);
    let Some(path) = file else {
        return from_config;
    };
    match WearerSettings::load(path) {
        Ok(Some(saved)) => {
            tracing::info!(file = %path.display(), rate = saved.rate, volume = saved.volume, paused = saved.paused, "the wearer's settings");
            saved
        }
        Ok(None) => from_config,
        Err(problem) => {
            tracing::warn!(problem = %problem, "the wearer's saved settings are not usable; using the config's");
            from_config
        }
    }
}

/// Sentences said as one: "7 places enrolled. Camera working. You are in ...".
fn join_sentences(parts: &[String]) -> String {
    parts
        .iter()
        .map(|p| p.trim().trim_end_matches('.'))
        .filter(|p| !p.is_empty())
        .collect::<Vec<_>>()
        .join(". ")
}

/// Build a runtime and run with the process's signals (for the commands).
pub fn run_blocking(spec: RunSpec) -> anyhow::Result<RunSummary> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the tokio runtime")?;
    runtime.block_on(async {
        let requests = signals::requests()?;
        run(spec, signals::shutdown(), requests).await
    })
}

/// Run the pipeline until the recording ends, the source fails for good, or
/// `shutdown` completes; `signals` asks for "where am I?" and reloads.
pub async fn run(
    spec: RunSpec,
    shutdown: impl Future<Output = ()>,
    mut signals: mpsc::Receiver<Signal>,
) -> anyhow::Result<RunSummary> {
    // The site loads while the speech engine starts (espeak-ng takes about
    // 0.1 s): the first frame is recognised that much sooner.
    let loading = match &spec.site {
        SiteInput::Loaded(_) => None,
        SiteInput::Required(dir) | SiteInput::Folder(dir) => Some(load_site(dir.clone())),
    };
    let with_track = matches!(spec.pressure, PressureFeed::Track(_));
    let (mut daemon, site) = Daemon::new(spec)?;
    let site = match (site, loading) {
        (SiteInput::Loaded(site), _) => Ok(*site),
        // A replay's site must load; the service says so and waits.
        (SiteInput::Required(_), Some(loading)) => Ok(loading.await?),
        (SiteInput::Folder(_), Some(loading)) => loading.await,
        // (Started above for both.)
        (SiteInput::Required(_) | SiteInput::Folder(_), None) => {
            Err(anyhow::anyhow!("the site was not loaded"))
        }
    };
    if let Ok(site) = &site
        && with_track
        && site.floor_heights.is_empty()
    {
        tracing::warn!(
            site = %site.dir.display(),
            "the site knows no floor heights (enroll with --pressure): the track is only recorded in the events"
        );
    }
    match site {
        Ok(site) => {
            daemon.start(site)?;
            daemon.notifier.ready();
            daemon.say_start_cue()?;
        }
        Err(cause) => {
            // Ready all the same: systemd would otherwise time the start
            // out and restart the service, again and again.
            daemon.notifier.ready();
            daemon.wait_for_site(&cause)?;
        }
    }
    tokio::pin!(shutdown);
    loop {
        let event = daemon.next_event(shutdown.as_mut(), &mut signals).await;
        if daemon.handle(event).await? == Flow::Stop {
            break;
        }
    }
    if let Some(control) = daemon.control.take() {
        control.stop().await;
        // A clean stop leaves no socket file for a client to find refused.
        if let Some(path) = &daemon.config.daemon.control_socket {
            control::remove_socket(path);
        }
    }
    daemon.finish()
}

/// Why there is no site in use, for what the wearer hears.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SiteWait {
    /// Nothing is enrolled (no site folder, or no landmarks in it).
    Missing,
    /// A writer (an enrolment) holds the site's lock.
    Busy,
    /// The site is there but does not load (corrupt, unreadable).
    Broken,
}

impl SiteWait {
    fn of(cause: &anyhow::Error) -> SiteWait {
        let kind = |pred: fn(&LandmarkError) -> bool| {
            cause
                .chain()
                .any(|e| e.downcast_ref::<LandmarkError>().is_some_and(pred))
        };
        if kind(|e| matches!(e, LandmarkError::Busy { .. })) {
            SiteWait::Busy
        } else if kind(|e| matches!(e, LandmarkError::NotASite { .. })) {
            SiteWait::Missing
        } else {
            SiteWait::Broken
        }
    }
}

/// Load the site in `dir` off the async task (it reads the whole model), on
/// a blocking thread started now.
fn load_site(dir: PathBuf) -> impl Future<Output = anyhow::Result<Site>> {
    let task = tokio::task::spawn_blocking(move || Site::load_for_matching(&dir));
    async move {
        let loaded: Result<Site, LandmarkError> =
            task.await.context("the site loading task failed")?;
        Ok(loaded?)
    }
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

/// Everything the daemon task reacts to.
#[derive(Debug)]
enum Event {
    /// From the recognizer thread; None once it is gone.
    Recognizer(Option<RecognizerMsg>),
    /// The speech thread took an utterance up.
    Speech(SpeechReport),
    Control(ControlRequest),
    Input(InputMsg),
    Signal(Signal),
    Timer(Timer),
    /// A site load started by a reload or a retry has finished; `again`:
    /// a reload came meanwhile.
    SiteLoaded {
        purpose: LoadFor,
        again: bool,
        result: anyhow::Result<Box<Site>>,
    },
    Shutdown,
}

/// Why a site is being loaded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum LoadFor {
    /// SIGHUP (`systemctl reload`): systemd waits for READY=1 again.
    Reload,
    /// The periodic look for a site while there is none.
    Retry,
}

/// A site load running beside the loop: reading a site takes seconds on a
/// slow card (a 32 MiB whitening matrix, or waiting for an enrolment's
/// lock), and the loop must meanwhile pet the watchdog (WatchdogSec=10s)
/// and answer the control socket. Awaited inside `handle`, a reload under
/// the systemd VM's emulated CPU outlasted the watchdog and got the daemon
/// killed.
#[derive(Debug)]
struct Loading {
    purpose: LoadFor,
    task: tokio::task::JoinHandle<anyhow::Result<Site>>,
    /// A reload asked for while this load ran: the files may have changed
    /// since it started, so load once more after it.
    again: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Timer {
    /// Pet systemd's watchdog if the recognizer loop turns.
    Watchdog,
    /// The periodic status line.
    Status,
    /// Look for a site again (only while there is none).
    SiteRetry,
}

/// Whether the loop goes on after an event.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Flow {
    Continue,
    Stop,
}

/// Frames and barometer readings, kept until a site lets them start.
#[derive(Debug)]
struct Inputs {
    source: FrameInput,
    speed: Speed,
    pressure: PressureFeed,
}

/// The running capture and recognizer threads and their messages.
#[derive(Debug)]
struct Pipeline {
    thread: RecognizerThread,
    messages: mpsc::Receiver<RecognizerMsg>,
}

/// A task that ends with its owner.
#[derive(Debug)]
struct AbortOnDrop(Option<tokio::task::JoinHandle<()>>);

impl AbortOnDrop {
    /// Stop the task and wait until it is gone (its socket closed).
    async fn stop(mut self) {
        if let Some(task) = self.0.take() {
            task.abort();
            let _ = task.await;
        }
    }
}

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        if let Some(task) = &self.0 {
            task.abort();
        }
    }
}

/// The camera as the daemon last heard of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum CameraState {
    /// No frame and no failure yet.
    Starting,
    Working,
    Lost,
}

/// What was last decided, for "where am I?", status and the events file.
#[derive(Debug, Default)]
struct Last {
    target: Option<Target>,
    frame: Option<u64>,
    t: f64,
    height_m: Option<f64>,
}

/// The daemon task's state.
#[derive(Debug)]
struct Daemon {
    config: Config,
    speech: SpeechSpec,
    notifier: Notifier,
    echo: bool,
    started: Instant,
    site_dir: PathBuf,
    events: Option<EventLog>,
    speaker: Speaker,
    reports: mpsc::Receiver<SpeechReport>,
    requests: mpsc::Receiver<ControlRequest>,
    /// The control socket's task, stopped with the daemon (a dropped
    /// `JoinHandle` would leave it serving, answering "shutting down" and
    /// holding the socket against the next run in the same process).
    control: Option<AbortOnDrop>,
    /// Key presses and input devices coming and going.
    input: mpsc::Receiver<InputMsg>,
    /// Rate, volume and pause as the wearer set them.
    wearer: WearerSettings,
    wearer_file: Option<PathBuf>,
    /// The last announcement said, feedback aside (for "repeat": louder,
    /// then repeat, is the place again, louder), and the camera as last
    /// heard of.
    last_said: Option<Utterance>,
    camera: CameraState,
    start_cue: bool,
    /// Until the pipeline starts.
    inputs: Option<Inputs>,
    /// None while waiting for a site.
    pipeline: Option<Pipeline>,
    /// While waiting: why (so the wearer hears "being updated" or "could
    /// not be loaded", not "no places").
    site_wait: SiteWait,
    /// A site being loaded (reload, retry); at most one at a time.
    loading: Option<Loading>,
    announcer: Announcer,
    watchdog_period: Duration,
    watchdog: Interval,
    status: Interval,
    site_retry: Interval,
    last: Last,
    summary: RunSummary,
    window: Window,
    latencies: Latencies,
    failure: Option<String>,
}

/// A timer whose first tick is one period from now (an interval's first
/// tick is immediate).
fn interval(period: Duration) -> Interval {
    tokio::time::interval_at(tokio::time::Instant::now() + period, period)
}

/// The result of the site load in flight; pending forever while none is.
/// Cancel-safe (a `JoinHandle` can be polled again), so it can lose a
/// `select!` and be asked again.
async fn site_loaded(loading: &mut Option<Loading>) -> Event {
    let Some(l) = loading else {
        return std::future::pending().await;
    };
    let result = match (&mut l.task).await {
        Ok(result) => result,
        Err(e) => Err(anyhow::Error::new(e).context("the site loading task failed")),
    };
    let (purpose, again) = (l.purpose, l.again);
    *loading = None;
    Event::SiteLoaded {
        purpose,
        again,
        result: result.map(Box::new),
    }
}

/// Pending forever while there is no pipeline.
async fn recognizer_message(pipeline: &mut Option<Pipeline>) -> Option<RecognizerMsg> {
    match pipeline {
        Some(p) => p.messages.recv().await,
        None => std::future::pending().await,
    }
}

/// The recognizer loop is alive: its thread runs and turned within two
/// watchdog periods.
fn recognizer_alive(running: bool, since_heartbeat: Duration, period: Duration) -> bool {
    running && since_heartbeat < period * 2
}

impl Daemon {
    /// Open the events file, speech and the control socket; the pipeline
    /// starts with [`Daemon::start`].
    fn new(spec: RunSpec) -> anyhow::Result<(Daemon, SiteInput)> {
        let started = Instant::now();
        let mut speech = spec.config.speech.clone();
        if let Some(dir) = &spec.wav_dir {
            speech.record_dir = Some(dir.clone());
        }
        let events = spec
            .events
            .as_deref()
            .map(EventLog::create)
            .transpose()
            .context("cannot open the events file")?;
        let (report_tx, reports) = mpsc::channel(SPEECH_REPORT_QUEUE);
        let speaker = open_speaker(&speech, spec.speech_fallback, report_tx)?;
        let (request_tx, requests) = mpsc::channel(CONTROL_QUEUE);
        let control = match &spec.config.daemon.control_socket {
            Some(path) => Some(
                control::listen(path, spec.config.daemon.max_control_connections, request_tx)
                    .map(|task| AbortOnDrop(Some(task)))
                    .context("cannot start the control socket")?,
            ),
            None => None,
        };
        let site_dir = match &spec.site {
            SiteInput::Loaded(site) => site.dir.clone(),
            SiteInput::Required(dir) | SiteInput::Folder(dir) => dir.clone(),
        };
        let (input_tx, input) = mpsc::channel(INPUT_QUEUE);
        let send = move |msg| input_tx.blocking_send(msg).is_ok();
        crate::input::spawn_devices(&spec.config.input, &send)
            .context("cannot start the input threads")?;
        if spec.terminal_keys {
            crate::input::terminal::spawn(send.clone())
                .context("cannot start reading the terminal's keys")?;
        }
        drop(send);
        let wearer_file = spec.config.daemon.wearer_settings.clone();
        let wearer = wearer_settings(&speech, wearer_file.as_deref());
        speaker.set_prosody(wearer.prosody());
        let watchdog_period = spec.notifier.ping_period().unwrap_or(NO_WATCHDOG);
        let daemon = Daemon {
            announcer: Announcer::without_places(speech.templates.clone()),
            status: interval(spec.config.daemon.status_interval),
            config: spec.config,
            speech,
            notifier: spec.notifier,
            echo: spec.echo,
            started,
            site_dir,
            events,
            speaker,
            reports,
            requests,
            control,
            input,
            wearer,
            wearer_file,
            last_said: None,
            camera: CameraState::Starting,
            start_cue: spec.start_cue,
            inputs: Some(Inputs {
                source: spec.source,
                speed: spec.speed,
                pressure: spec.pressure,
            }),
            pipeline: None,
            site_wait: SiteWait::Missing,
            loading: None,
            watchdog_period,
            watchdog: interval(watchdog_period),
            site_retry: {
                // A slow site load must not be followed by a burst of retries.
                let mut retry = interval(SITE_RETRY);
                retry.set_missed_tick_behavior(MissedTickBehavior::Skip);
                retry
            },
            last: Last::default(),
            summary: RunSummary::default(),
            window: Window::default(),
            latencies: Latencies::default(),
            failure: None,
        };
        Ok((daemon, spec.site))
    }

    /// Open the frame source at the site's width and start recognising.
    fn start(&mut self, site: Site) -> anyhow::Result<()> {
        let Some(inputs) = self.inputs.take() else {
            // Already running: a reload, not a start.
            self.reload_running(site);
            return Ok(());
        };
        let capture_spec = self.config.capture.at_width(site.model.processing_width);
        self.announcer = Announcer::new(&site, self.speech.templates.clone());
        self.site_dir = site.dir.clone();
        let recognizer = Recognizer::new(site, &self.config.decision, capture_spec.quality);
        log_buildings(&recognizer);
        let source_name = format!("{:?}", inputs.source);
        let capture = match inputs.source {
            FrameInput::Kind(kind) => CaptureHandle::open(&kind, &capture_spec, inputs.speed),
            FrameInput::Factory(factory) => CaptureHandle::spawn(
                factory,
                ThreadSpec {
                    speed: inputs.speed,
                    backoff: capture_spec.backoff,
                },
            ),
        }
        .with_context(|| format!("cannot open {source_name}"))?;
        // The capture thread has just started: its clock is the pressure's.
        let pressure = PressureInput::start(inputs.pressure, &self.config.pressure, Instant::now())
            .context("cannot start the barometer")?;
        let (tx, messages) = mpsc::channel(RECOGNITION_QUEUE);
        let thread = RecognizerThread::spawn(
            capture,
            recognizer,
            self.config.decision.clone(),
            pressure,
            tx,
        )
        .context("cannot start the recognizer thread")?;
        self.pipeline = Some(Pipeline { thread, messages });
        tracing::info!(source = %source_name, site = %self.site_dir.display(), "roomsense running");
        Ok(())
    }

    /// No usable site at boot: say so once and wait for one.
    fn wait_for_site(&mut self, cause: &anyhow::Error) -> anyhow::Result<()> {
        self.site_wait = SiteWait::of(cause);
        if self.site_wait == SiteWait::Busy {
            tracing::warn!(
                cause = %crate::error_line(cause.as_ref()),
                site = %self.site_dir.display(),
                retry_seconds = SITE_RETRY.as_secs(),
                "the site is being changed by another program; waiting for it"
            );
        } else if self.site_wait == SiteWait::Broken {
            tracing::error!(
                cause = %crate::error_line(cause.as_ref()),
                site = %self.site_dir.display(),
                retry_seconds = SITE_RETRY.as_secs(),
                "the site does not load; waiting for a usable one (fix or re-enroll it, then send SIGHUP)"
            );
        } else {
            tracing::warn!(
                cause = %crate::error_line(cause.as_ref()),
                site = %self.site_dir.display(),
                retry_seconds = SITE_RETRY.as_secs(),
                "no places are enrolled; waiting for a site (enroll one, then send SIGHUP)"
            );
        }
        self.notifier.status(&format!(
            "waiting for a site in {}",
            self.site_dir.display()
        ));
        self.site_retry.reset();
        let utterance = self.waiting_utterance();
        self.say(utterance, 0.0)
    }

    /// What the wearer hears while there is no site in use.
    fn waiting_utterance(&self) -> Utterance {
        let t = &self.speech.templates;
        match self.site_wait {
            SiteWait::Busy => t.site_busy(),
            SiteWait::Missing => t.no_site(),
            SiteWait::Broken => t.site_broken(),
        }
    }

    /// The next thing to react to.
    async fn next_event(
        &mut self,
        shutdown: Pin<&mut impl Future<Output = ()>>,
        signals: &mut mpsc::Receiver<Signal>,
    ) -> Event {
        let waiting = self.pipeline.is_none();
        tokio::select! {
            msg = recognizer_message(&mut self.pipeline) => Event::Recognizer(msg),
            Some(report) = self.reports.recv() => Event::Speech(report),
            Some(request) = self.requests.recv() => Event::Control(request),
            Some(msg) = self.input.recv() => Event::Input(msg),
            Some(signal) = signals.recv() => Event::Signal(signal),
            _ = self.watchdog.tick() => Event::Timer(Timer::Watchdog),
            _ = self.status.tick() => Event::Timer(Timer::Status),
            _ = self.site_retry.tick(), if waiting => Event::Timer(Timer::SiteRetry),
            loaded = site_loaded(&mut self.loading) => loaded,
            () = shutdown => Event::Shutdown,
        }
    }

    async fn handle(&mut self, event: Event) -> anyhow::Result<Flow> {
        match event {
            Event::Recognizer(Some(msg)) => return self.handle_recognizer(msg),
            Event::Recognizer(None) | Event::Shutdown => return Ok(Flow::Stop),
            Event::Speech(report) => self.handle_speech(&report)?,
            Event::Control(request) => self.handle_control(request)?,
            Event::Input(msg) => self.handle_input(msg)?,
            Event::Signal(Signal::Where) => {
                tracing::info!("SIGUSR1: where am I?");
                self.say_where()?;
            }
            Event::Signal(Signal::Reload) => self.handle_reload(),
            Event::Timer(Timer::Watchdog) => self.handle_watchdog(),
            Event::Timer(Timer::Status) => self.handle_status(),
            Event::Timer(Timer::SiteRetry) => self.handle_site_retry(),
            Event::SiteLoaded {
                purpose,
                again,
                result,
            } => {
                self.handle_site_loaded(purpose, result)?;
                if again {
                    self.load(LoadFor::Reload);
                }
            }
        }
        Ok(Flow::Continue)
    }

    fn handle_recognizer(&mut self, msg: RecognizerMsg) -> anyhow::Result<Flow> {
        match msg {
            RecognizerMsg::Recognition {
                recognition,
                row,
                height_m,
            } => {
                let truth = row.and_then(|row| row.get("place").map(str::to_owned));
                self.handle_recognition(&recognition, truth, height_m)?;
            }
            RecognizerMsg::CameraLost { cause, t } => {
                tracing::warn!(cause = %cause, "camera lost");
                self.log_capture(t, "lost", Some(cause))?;
                self.last.target = None;
                let never_seen = self.camera == CameraState::Starting;
                self.camera = CameraState::Lost;
                let templates = &self.speech.templates;
                let u = if never_seen {
                    templates.no_camera()
                } else {
                    templates.camera_lost()
                };
                self.say(u, t)?;
            }
            RecognizerMsg::CameraBack { t } => {
                tracing::info!("camera back");
                self.log_capture(t, "back", None)?;
                self.camera = CameraState::Working;
                self.say(self.speech.templates.camera_back(), t)?;
            }
            RecognizerMsg::PressureLost { cause, t } => {
                tracing::warn!(cause = %cause, "barometer lost: floors by vision only");
                self.log(&EventRecord::Pressure {
                    t,
                    status: "lost".into(),
                    cause: Some(cause),
                })?;
            }
            RecognizerMsg::PressureBack { t } => {
                tracing::info!("barometer back");
                self.log(&EventRecord::Pressure {
                    t,
                    status: "back".into(),
                    cause: None,
                })?;
            }
            RecognizerMsg::Failed { cause } => {
                self.log_capture(self.last.t, "failed", Some(cause.clone()))?;
                self.failure = Some(cause);
                return Ok(Flow::Stop);
            }
            RecognizerMsg::Ended => return Ok(Flow::Stop),
            RecognizerMsg::Reloaded { places, landmarks } => {
                tracing::info!(places, landmarks, "site reloaded");
                self.notifier.ready();
            }
        }
        Ok(Flow::Continue)
    }

    /// One recognised frame: counted, written to the events file, and
    /// announced if the decision says so.
    fn handle_recognition(
        &mut self,
        r: &Recognition,
        truth: Option<String>,
        height_m: Option<f64>,
    ) -> anyhow::Result<()> {
        self.summary.frames += 1;
        self.summary
            .first_frame_ms
            .get_or_insert_with(|| crate::since_process_start().as_secs_f64() * 1e3);
        if self.camera == CameraState::Starting {
            self.camera = CameraState::Working;
        }
        self.summary.one_building_frames += u64::from(r.one_building);
        match r.quality {
            FrameQuality::Ok => {}
            FrameQuality::Repeat => self.summary.repeated_frames += 1,
            _ => self.summary.unusable_frames += 1,
        }
        let ms = r.timings.total() * 1e3;
        // A repeat costs one comparison: it would flatter the cost of a frame.
        if r.quality != FrameQuality::Repeat {
            self.window.add(ms);
            self.latencies.add(ms);
        }
        self.last.frame = Some(r.seq);
        self.last.t = r.t;
        self.last.height_m = height_m;
        if let Some(log) = self.events.as_mut() {
            let a = &self.announcer;
            log.write(&EventRecord::Recognition {
                frame: r.seq,
                t: r.t,
                place: r.best.map(|(p, _)| a.label(p).to_owned()),
                score: r.best.map(|(_, s)| s),
                runner_up: r.runner_up.map(|(p, _)| a.label(p).to_owned()),
                runner_up_score: r.runner_up.map(|(_, s)| s),
                quality: r.quality.to_string(),
                belief: r.best.map(|_| a.label(r.decision.best).to_owned()),
                probability: r.decision.probability,
                certain: a.target_label(&r.decision.certain),
                truth,
                ms,
                height_m,
                one_building: r.one_building,
            })?;
        }
        if let Some(target) = &r.decision.announce {
            self.last.target = Some(target.clone());
            let u = self.announcer.utterance(target, Some(r.seq));
            if self.wearer.paused {
                tracing::debug!(text = %u.text, "announcements paused; not said");
            } else {
                self.say(u, r.t)?;
            }
        }
        Ok(())
    }

    fn handle_speech(&mut self, report: &SpeechReport) -> anyhow::Result<()> {
        if !self.echo {
            journal_speech(report);
        }
        self.log(&speech_event(report))
    }

    fn handle_control(&mut self, request: ControlRequest) -> anyhow::Result<()> {
        let answer = match request.command {
            Command::Act(action) => {
                tracing::info!(action = %action, "control socket");
                self.act(action)?
            }
            Command::Status => self.status_json(),
        };
        // The client may have gone; nothing to do about it.
        let _ = request.reply.send(answer);
        Ok(())
    }

    /// A key press, or an input device coming or going.
    fn handle_input(&mut self, msg: InputMsg) -> anyhow::Result<()> {
        match msg {
            InputMsg::Press { device, press } => {
                tracing::info!(
                    device = %device,
                    key = %crate::input::evdev::key_name(press.key),
                    long = press.long,
                    action = %press.action,
                    "button"
                );
                self.act(press.action)?;
            }
            InputMsg::Opened {
                device,
                node,
                again,
            } => {
                let how = if again { "back" } else { "open" };
                tracing::info!(device = %device, node = %node.display(), "input device {how}");
            }
            InputMsg::Unavailable {
                device,
                cause,
                was_open,
            } => {
                let how = if was_open { "lost" } else { "missing" };
                tracing::warn!(device = %device, cause = %cause, "input device {how}; waiting for it");
            }
        }
        Ok(())
    }

    /// Do what a button or the control socket asks; returns what was said.
    fn act(&mut self, action: Action) -> anyhow::Result<String> {
        let before = self.wearer;
        let t = &self.speech.templates;
        let u = match action {
            Action::Where => return self.say_where(),
            Action::Repeat => match &self.last_said {
                Some(last) => {
                    let mut again =
                        Utterance::new(speech::UtteranceKind::Repeat, last.text.clone());
                    again.place.clone_from(&last.place);
                    again
                }
                None => return self.say_where(),
            },
            Action::Louder => match self.wearer.louder() {
                Step::Changed => t.louder(),
                Step::AtLimit => t.loudest(),
            },
            Action::Quieter => match self.wearer.quieter() {
                Step::Changed => t.quieter(),
                Step::AtLimit => t.quietest(),
            },
            Action::Faster => match self.wearer.faster() {
                Step::Changed => t.faster(),
                Step::AtLimit => t.fastest(),
            },
            Action::Slower => match self.wearer.slower() {
                Step::Changed => t.slower(),
                Step::AtLimit => t.slowest(),
            },
            Action::Pause | Action::Resume | Action::PauseResume => {
                self.wearer.paused = match action {
                    Action::Pause => true,
                    Action::Resume => false,
                    _ => !self.wearer.paused,
                };
                if self.wearer.paused {
                    t.paused()
                } else {
                    t.resumed()
                }
            }
            Action::Status => self.status_utterance(),
        };
        if self.wearer != before {
            self.speaker.set_prosody(self.wearer.prosody());
            self.save_wearer();
        }
        let text = u.text.clone();
        self.say(u, self.last.t)?;
        Ok(text)
    }

    /// Keep the wearer's settings for the next start; a failure is logged
    /// (the setting holds while running).
    fn save_wearer(&self) {
        if let Some(path) = &self.wearer_file
            && let Err(e) = self.wearer.save(path)
        {
            tracing::warn!(file = %path.display(), cause = %e, "cannot keep the wearer's settings for the next start");
        }
    }

    /// The spoken status: how many places (or why none), the camera, a
    /// paused mode, and where the wearer is as surely as it is known.
    fn status_utterance(&self) -> Utterance {
        let t = &self.speech.templates;
        let mut parts = Vec::new();
        if self.pipeline.is_none() {
            parts.push(self.waiting_utterance().text);
        } else {
            parts.push(t.places_count(self.announcer.place_count()).text);
            parts.push(match self.camera {
                CameraState::Lost => t.camera_lost().text,
                CameraState::Working | CameraState::Starting => t.camera_working().text,
            });
            if self.wearer.paused {
                parts.push(t.paused().text);
            }
            parts.push(
                self.announcer
                    .repeat(self.last.target.as_ref(), self.last.frame)
                    .text,
            );
        }
        Utterance::new(speech::UtteranceKind::Status, join_sentences(&parts))
    }

    /// The start cue, once recognition runs (the service only).
    fn say_start_cue(&mut self) -> anyhow::Result<()> {
        if !self.start_cue {
            return Ok(());
        }
        let u = if self.wearer.paused {
            self.speech.templates.paused()
        } else {
            self.speech.templates.started()
        };
        self.say(u, 0.0)
    }

    /// Say the current place again (or that there is no site); returns the text.
    fn say_where(&mut self) -> anyhow::Result<String> {
        let utterance = if self.pipeline.is_none() {
            self.waiting_utterance()
        } else {
            self.announcer
                .repeat(self.last.target.as_ref(), self.last.frame)
        };
        let text = utterance.text.clone();
        self.say(utterance, self.last.t)?;
        Ok(text)
    }

    fn status_json(&self) -> String {
        serde_json::json!({
            "place": self.last.target.as_ref().and_then(|t| self.announcer.target_label(t)),
            "places": self.announcer.place_count(),
            "waiting_for_site": self.pipeline.is_none(),
            "frames": self.summary.frames,
            "dropped": self.dropped(),
            "uptime_seconds": self.started.elapsed().as_secs_f64(),
            "height_m": self.last.height_m,
        })
        .to_string()
    }

    /// SIGHUP: load the site again, beside the loop; a site that does not
    /// load leaves the current one in use (or the daemon waiting).
    fn handle_reload(&mut self) {
        tracing::info!(site = %self.site_dir.display(), "SIGHUP: reloading the site");
        self.notifier.reloading();
        match &mut self.loading {
            Some(l) => {
                l.again = true;
            }
            None => self.load(LoadFor::Reload),
        }
    }

    /// Waiting for a site: look again, quietly (the first failure was said).
    fn handle_site_retry(&mut self) {
        if self.loading.is_none() {
            self.load(LoadFor::Retry);
        }
    }

    /// Start loading the site folder off the loop ([`Event::SiteLoaded`]).
    fn load(&mut self, purpose: LoadFor) {
        let dir = self.site_dir.clone();
        self.loading = Some(Loading {
            purpose,
            task: tokio::spawn(async move { load_site(dir).await }),
            again: false,
        });
    }

    fn handle_site_loaded(
        &mut self,
        purpose: LoadFor,
        result: anyhow::Result<Box<Site>>,
    ) -> anyhow::Result<()> {
        match (purpose, result.map(|site| *site)) {
            // READY=1 follows once the recognizer uses it (Reloaded).
            (_, Ok(site)) if self.pipeline.is_some() => self.reload_running(site),
            (LoadFor::Reload, Ok(site)) => {
                self.start(site)?;
                self.notifier.ready();
                self.say_start_cue()?;
            }
            (LoadFor::Retry, Ok(site)) => {
                tracing::info!(site = %self.site_dir.display(), "a site is enrolled now");
                self.start(site)?;
                self.say_start_cue()?;
            }
            (LoadFor::Reload, Err(cause)) if self.pipeline.is_some() => {
                // Keep the site in use: a half-enrolled site must not silence the device.
                tracing::error!(cause = %crate::error_line(cause.as_ref()), "reload failed; keeping the current site");
                self.notifier.ready();
            }
            (LoadFor::Reload, Err(cause)) => {
                tracing::error!(cause = %crate::error_line(cause.as_ref()), "reload failed; still waiting for a site");
                self.site_wait = SiteWait::of(&cause);
                self.notifier.ready();
            }
            (LoadFor::Retry, Err(cause)) => {
                tracing::debug!(cause = %crate::error_line(cause.as_ref()), "still no usable site");
                self.site_wait = SiteWait::of(&cause);
            }
        }
        Ok(())
    }

    /// Hand a reloaded site to the recognizer thread; it reports back
    /// [`RecognizerMsg::Reloaded`] once the site is in use.
    fn reload_running(&mut self, site: Site) {
        self.announcer = Announcer::new(&site, self.speech.templates.clone());
        self.last.target = None;
        if let Some(p) = &self.pipeline {
            p.thread.reload(site);
        }
    }

    fn handle_watchdog(&self) {
        match &self.pipeline {
            Some(p)
                if !recognizer_alive(
                    p.thread.is_running(),
                    p.thread.since_heartbeat(),
                    self.watchdog_period,
                ) =>
            {
                tracing::error!(since = ?p.thread.since_heartbeat(), "recognizer loop is stuck; not petting the watchdog");
            }
            // Running, or waiting for a site: this task turns, which is all
            // there is to watch.
            _ => self.notifier.watchdog(),
        }
    }

    fn handle_status(&mut self) {
        let (fps, p95) = self.window.take();
        let dropped = self.dropped();
        // What `systemctl status` shows: what is wrong first.
        let place = match (&self.pipeline, &self.last.target) {
            (None, _) => format!("waiting for a site in {}", self.site_dir.display()),
            (Some(_), _) if self.camera == CameraState::Lost => {
                "camera lost; waiting for it".into()
            }
            (Some(_), Some(t)) => self.announcer.utterance(t, None).text,
            (Some(_), None) => "no place yet".into(),
        };
        let place = if self.wearer.paused {
            format!("{place} (announcements paused)")
        } else {
            place
        };
        tracing::info!(fps = format!("{fps:.1}"), dropped, p95_ms = format!("{p95:.1}"), place = %place, "status");
        self.notifier.status(&format!(
            "{place}; {fps:.1} fps, {dropped} dropped, p95 {p95:.0} ms"
        ));
    }

    /// Frames the capture thread dropped so far.
    fn dropped(&self) -> u64 {
        self.pipeline
            .as_ref()
            .map_or(0, |p| p.thread.counters().dropped.load(Ordering::Relaxed))
    }

    fn log(&mut self, record: &EventRecord) -> anyhow::Result<()> {
        if let Some(log) = self.events.as_mut() {
            log.write(record)?;
        }
        Ok(())
    }

    fn log_capture(&mut self, t: f64, status: &str, cause: Option<String>) -> anyhow::Result<()> {
        self.log(&EventRecord::Capture {
            t,
            status: status.into(),
            cause,
        })
    }

    /// Record an announcement (events file, echo, summary), then hand it to speech.
    fn say(&mut self, u: Utterance, t: f64) -> anyhow::Result<()> {
        self.log(&EventRecord::Utterance {
            frame: u.frame,
            t,
            place: u.place.clone(),
            kind: u.kind.as_str().to_owned(),
            text: u.text.clone(),
        })?;
        if self.echo {
            // A closed stdout (`replay | head`) stops the echo, not the replay.
            use std::io::Write;
            let _ = writeln!(std::io::stdout().lock(), "[{t:7.1} s] {}", u.text);
        }
        self.summary.record(Said {
            frame: u.frame,
            t,
            place: u.place.clone(),
            text: u.text.clone(),
        });
        if !u.kind.is_feedback() {
            self.last_said = Some(u.clone());
        }
        self.speaker.say(u);
        Ok(())
    }

    /// Stop the threads in order, write what speech still reports, and sum up.
    fn finish(mut self) -> anyhow::Result<RunSummary> {
        self.notifier.stopping();
        self.summary.dropped_frames = self.dropped();
        drop(self.pipeline.take());
        let Daemon {
            speaker,
            mut reports,
            mut events,
            mut summary,
            latencies,
            started,
            failure,
            echo,
            ..
        } = self;
        // The speaker says what is still pending and fresh, then joins.
        drop(speaker);
        while let Ok(r) = reports.try_recv() {
            // What was said while stopping is in the journal too (the
            // systemd VM heard an announcement the journal did not list).
            if !echo {
                journal_speech(&r);
            }
            if let Some(log) = events.as_mut() {
                log.write(&speech_event(&r))?;
            }
        }
        if let Some(log) = events.as_mut() {
            log.flush()?;
        }
        summary.mean_ms = latencies.mean();
        summary.p95_ms = latencies.quantile(0.95);
        summary.wall_seconds = started.elapsed().as_secs_f64();
        if let Some(cause) = failure {
            anyhow::bail!("the frame source failed: {cause}");
        }
        Ok(summary)
    }
}

/// The service's journal says what the wearer heard: one `info` line per
/// announcement with audio (replay and demo echo it on stdout instead; the
/// log backend logs it itself).
fn journal_speech(report: &SpeechReport) {
    if let SpeechOutcome::Spoken {
        delivery,
        audio: Some(audio),
        ..
    } = &report.outcome
    {
        tracing::info!(
            kind = report.utterance.kind.as_str(),
            delivery = delivery.as_str(),
            audio_ms = u64::try_from(audio.as_millis()).unwrap_or(u64::MAX),
            text = %report.utterance.text,
            "spoken"
        );
    }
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

/// Says, once per site, that frames are matched one building at a time.
pub(crate) fn log_buildings(recognizer: &Recognizer) {
    if let Some(n) = recognizer.buildings() {
        tracing::info!(
            buildings = n,
            "a site of buildings: each frame is matched against the one the wearer is in, once it clearly leads"
        );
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
    fn the_watchdog_is_petted_only_while_the_recognizer_loop_turns() {
        let period = Duration::from_secs(10);
        assert!(recognizer_alive(true, Duration::from_secs(1), period));
        assert!(recognizer_alive(true, Duration::from_secs(19), period));
        assert!(!recognizer_alive(true, Duration::from_secs(20), period));
        assert!(!recognizer_alive(false, Duration::ZERO, period));
    }
}
