//! The daemon's state machine driven from outside as systemd, a button and
//! a helper would: "where am I?" on SIGUSR1 and the control socket, status,
//! reloads (good and broken sites), the watchdog, and a boot with no usable
//! site that must wait instead of exiting into a restart loop. Shutdown is a
//! oneshot; signals are sent on the daemon's own channel.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use image::GrayImage;
use roomsense::capture::{CaptureError, FrameSource, Speed};
use roomsense::config::Config;
use roomsense::daemon::notify::Notifier;
use roomsense::daemon::{self, FrameInput, PressureFeed, RunSpec, RunSummary, Signal, SiteInput};
use roomsense::frame::Frame;
use roomsense::recognizer::landmarks::{LANDMARKS_FILE, READ_WAIT, Site, SiteLock};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::sync::{mpsc, oneshot};

mod common;

/// Longest real time a test waits for the daemon to reach a state.
const PATIENCE: Duration = Duration::from_secs(60);

/// A camera that never ends: a frame every few milliseconds, counted.
struct Endless {
    seq: u64,
    started: Instant,
    delivered: Arc<AtomicU64>,
}

impl FrameSource for Endless {
    fn next_frame(&mut self) -> Result<Option<Frame>, CaptureError> {
        std::thread::sleep(Duration::from_millis(5));
        self.seq += 1;
        self.delivered.fetch_add(1, Ordering::Relaxed);
        let gray = GrayImage::from_fn(160, 120, |x, y| {
            image::Luma([((x * 7 + y * 13 + self.seq as u32) % 251) as u8])
        });
        Ok(Some(Frame {
            seq: self.seq,
            captured_at: self.started.elapsed(),
            gray,
        }))
    }

    fn describe(&self) -> String {
        "endless camera".into()
    }
}

/// A site of `places` places, two landmarks each, at `dir` (replacing one).
fn site(dir: &Path, places: usize) -> Site {
    let mut site = Site::create(dir, common::tiny_model(), true).unwrap();
    let len = site.model.encoder.len();
    for p in 0..places {
        for l in 0..2 {
            let d = (0..len)
                .map(|i| ((i * 7 + p * 3 + l) % 11) as f32)
                .collect();
            site.add(&format!("room{p}"), None, format!("{p}-{l}"), d)
                .unwrap();
        }
    }
    site.save_landmarks().unwrap();
    site
}

/// What a test sets up: the spec and the counters it watches.
struct Setup {
    spec: RunSpec,
    delivered: Arc<AtomicU64>,
    socket: PathBuf,
    events: PathBuf,
}

fn setup(dir: &Path, site: SiteInput, notifier: Notifier) -> Setup {
    let delivered = Arc::new(AtomicU64::new(0));
    let counter = Arc::clone(&delivered);
    let factory = Box::new(move || {
        Ok(Box::new(Endless {
            seq: 0,
            started: Instant::now(),
            delivered: Arc::clone(&counter),
        }) as Box<dyn FrameSource>)
    });
    let socket = dir.join("control.sock");
    let events = dir.join("events.jsonl");
    let mut config = Config::defaults().unwrap();
    config.speech.backend = "log";
    config.daemon.control_socket = Some(socket.clone());
    config.daemon.wearer_settings = Some(dir.join("wearer.toml"));
    Setup {
        spec: RunSpec {
            config,
            site,
            source: FrameInput::Factory(factory),
            speed: Speed::Realtime,
            events: Some(events.clone()),
            wav_dir: None,
            echo: false,
            speech_fallback: true,
            pressure: PressureFeed::None,
            notifier,
            start_cue: false,
            terminal_keys: false,
        },
        delivered,
        socket,
        events,
    }
}

/// [`setup`] with a loaded site of `places` places at `dir/site`.
fn loaded(dir: &Path, places: usize, notifier: Notifier) -> Setup {
    let site = site(&dir.join("site"), places);
    setup(dir, SiteInput::Loaded(Box::new(site)), notifier)
}

/// Send one line to the control socket and read the answer.
async fn ask(socket: &Path, line: &str) -> String {
    let mut stream = tokio::net::UnixStream::connect(socket).await.unwrap();
    stream
        .write_all(format!("{line}\n").as_bytes())
        .await
        .unwrap();
    let mut answer = String::new();
    BufReader::new(stream).read_line(&mut answer).await.unwrap();
    answer.trim_end().to_owned()
}

async fn status(socket: &Path) -> serde_json::Value {
    let answer = ask(socket, "status").await;
    serde_json::from_str(&answer).unwrap_or_else(|e| panic!("status answered {answer:?}: {e}"))
}

/// Wait (real time, without blocking the runtime) until `ready` holds.
/// With the clock paused, tokio's time stands still meanwhile.
async fn until(what: &str, mut ready: impl AsyncFnMut() -> bool) {
    let started = Instant::now();
    while !ready().await {
        assert!(started.elapsed() < PATIENCE, "timed out waiting for {what}");
        // A real pause: with the clock paused a tokio sleep would not wait.
        tokio::task::spawn_blocking(|| std::thread::sleep(Duration::from_millis(20)))
            .await
            .unwrap();
    }
}

/// Wait until the control socket answers and the daemon has recognised at
/// least `n` frames.
async fn until_frames(what: &str, socket: &Path, n: u64) {
    until(what, async || {
        socket.exists() && status(socket).await["frames"].as_u64() >= Some(n)
    })
    .await;
}

/// Wait until the daemon has taken every signal sent so far.
async fn until_signals_taken(what: &str, signals: &mpsc::Sender<Signal>) {
    until(what, async || signals.capacity() == signals.max_capacity()).await;
}

/// Run the daemon while `drive` plays its part; `drive` is handed the
/// signal sender and ends the run by returning (the oneshot fires).
async fn run_while<F: Future<Output = ()>>(
    spec: RunSpec,
    drive: impl FnOnce(mpsc::Sender<Signal>) -> F,
) -> RunSummary {
    let (stop_tx, stop_rx) = oneshot::channel::<()>();
    let (signal_tx, signal_rx) = mpsc::channel(4);
    let shutdown = async {
        let _ = stop_rx.await;
    };
    let driver = async {
        drive(signal_tx).await;
        let _ = stop_tx.send(());
    };
    let run = daemon::run(spec, shutdown, signal_rx);
    tokio::pin!(run, driver);
    // A daemon that fails while the driver still waits is the failure to
    // report (the control socket's task outlives it and says "shutting down").
    tokio::select! {
        summary = &mut run => panic!("the daemon stopped before the test was done: {summary:?}"),
        () = &mut driver => {}
    }
    run.await.unwrap()
}

fn utterance_kinds(events: &Path) -> Vec<String> {
    utterance_texts(events)
        .into_iter()
        .map(|(kind, _)| kind)
        .collect()
}

#[tokio::test]
async fn where_is_answered_on_the_socket_and_on_sigusr1_and_status_tells_the_state() {
    let dir = tempfile::tempdir().unwrap();
    let s = loaded(dir.path(), 2, Notifier::disabled());
    let socket = s.socket.as_path();
    let mut answer = String::new();
    let answered = &mut answer;
    let summary = run_while(s.spec, |signals| async move {
        until_frames("frames", socket, 3).await;
        let st = status(socket).await;
        assert_eq!(st["places"], 2, "{st}");
        assert_eq!(st["waiting_for_site"], false, "{st}");
        assert!(st["uptime_seconds"].as_f64().unwrap() > 0.0, "{st}");
        *answered = ask(socket, "where").await;
        signals.send(Signal::Where).await.unwrap();
        until_signals_taken("SIGUSR1 handled", &signals).await;
    })
    .await;
    assert!(
        answer == "I am not sure where you are" || answer.starts_with("You are in room"),
        "{answer:?}"
    );
    let kinds = utterance_kinds(&s.events);
    let asked = kinds
        .iter()
        .filter(|k| *k == "repeat" || *k == "unsure")
        .count();
    assert!(asked >= 2, "{kinds:?}");
    assert!(summary.said.iter().any(|s| s.text == answer), "{summary:?}");
}

#[tokio::test]
async fn a_reload_swaps_the_site_and_a_broken_one_keeps_the_site_in_use() {
    let dir = tempfile::tempdir().unwrap();
    let s = loaded(dir.path(), 2, Notifier::disabled());
    let site_dir = dir.path().join("site");
    let socket = s.socket.as_path();
    let delivered = Arc::clone(&s.delivered);
    let site_dir = site_dir.as_path();
    let summary = run_while(s.spec, |signals| async move {
        until_frames("frames", socket, 2).await;
        site(site_dir, 3);
        signals.send(Signal::Reload).await.unwrap();
        until("the reloaded site", async || {
            status(socket).await["places"] == 3
        })
        .await;
        std::fs::write(site_dir.join(LANDMARKS_FILE), b"not a landmarks file").unwrap();
        signals.send(Signal::Reload).await.unwrap();
        until_signals_taken("the broken reload handled", &signals).await;
        let before = delivered.load(Ordering::Relaxed);
        until("frames after the broken reload", async || {
            delivered.load(Ordering::Relaxed) > before + 3
                && status(socket).await["frames"].as_u64() > Some(before)
        })
        .await;
        let st = status(socket).await;
        assert_eq!(st["places"], 3, "{st}");
        assert_eq!(st["waiting_for_site"], false, "{st}");
    })
    .await;
    assert!(summary.frames > 0);
}

/// Datagrams a test's notification socket received, read on a thread
/// until `STOPPING=1`.
fn notifications(path: &Path) -> std::thread::JoinHandle<Vec<String>> {
    let socket = UnixDatagram::bind(path).unwrap();
    socket.set_read_timeout(Some(PATIENCE)).unwrap();
    std::thread::spawn(move || {
        let mut got = Vec::new();
        let mut buf = [0u8; 4096];
        while let Ok(n) = socket.recv(&mut buf) {
            let text = String::from_utf8_lossy(&buf[..n]).into_owned();
            let stopping = text == "STOPPING=1\n";
            got.push(text);
            if stopping {
                break;
            }
        }
        got
    })
}

#[tokio::test]
async fn the_watchdog_is_petted_while_frames_are_recognised() {
    let dir = tempfile::tempdir().unwrap();
    let notify_path = dir.path().join("notify.sock");
    let received = notifications(&notify_path);
    // A 200 ms timeout: pinged every 100 ms.
    let notifier = Notifier::to_socket(&notify_path, Some(Duration::from_millis(200))).unwrap();
    let s = loaded(dir.path(), 2, notifier);
    let delivered = Arc::clone(&s.delivered);
    run_while(s.spec, |_signals| async move {
        until("frames", async || delivered.load(Ordering::Relaxed) > 10).await;
        tokio::time::sleep(Duration::from_millis(500)).await;
    })
    .await;
    let got = received.join().unwrap();
    assert_eq!(
        got.first().map(String::as_str),
        Some("READY=1\n"),
        "{got:?}"
    );
    assert_eq!(
        got.last().map(String::as_str),
        Some("STOPPING=1\n"),
        "{got:?}"
    );
    let pets = got.iter().filter(|m| *m == "WATCHDOG=1\n").count();
    assert!(pets >= 3, "{got:?}");
}

#[tokio::test(start_paused = true)]
async fn with_no_site_it_says_so_once_stays_up_and_starts_when_one_is_enrolled() {
    let dir = tempfile::tempdir().unwrap();
    let site_dir = dir.path().join("site");
    let notify_path = dir.path().join("notify.sock");
    let received = notifications(&notify_path);
    let notifier = Notifier::to_socket(&notify_path, Some(Duration::from_secs(20))).unwrap();
    let s = setup(dir.path(), SiteInput::Folder(site_dir.clone()), notifier);
    let delivered = Arc::clone(&s.delivered);
    let site_dir = site_dir.as_path();
    let summary = run_while(s.spec, |_signals| async move {
        // Many retry periods pass (the clock is paused and jumps): the
        // daemon waits, and the camera stays closed.
        tokio::time::sleep(daemon::SITE_RETRY * 20).await;
        assert_eq!(delivered.load(Ordering::Relaxed), 0);
        site(site_dir, 2);
        // The next retries find it. (Time only jumps while no blocking task
        // runs, so this sleep, not `until`, lets the retry timer fire.)
        tokio::time::sleep(daemon::SITE_RETRY * 2).await;
        until("frames from the new site", async || {
            delivered.load(Ordering::Relaxed) > 5
        })
        .await;
    })
    .await;
    let kinds = utterance_kinds(&s.events);
    assert_eq!(
        kinds.iter().filter(|k| *k == "no-site").count(),
        1,
        "{kinds:?}"
    );
    assert_eq!(kinds.first().map(String::as_str), Some("no-site"));
    assert!(summary.frames > 0, "{summary:?}");
    let got = received.join().unwrap();
    assert_eq!(
        got.first().map(String::as_str),
        Some("READY=1\n"),
        "{got:?}"
    );
    assert!(
        got.iter()
            .any(|m| m.starts_with("STATUS=waiting for a site")),
        "{got:?}"
    );
    assert!(got.iter().any(|m| m == "WATCHDOG=1\n"), "{got:?}");
}

#[tokio::test]
async fn a_broken_site_at_boot_waits_and_sighup_loads_the_fixed_one() {
    let dir = tempfile::tempdir().unwrap();
    let site_dir = dir.path().join("site");
    site(&site_dir, 2);
    std::fs::write(site_dir.join(LANDMARKS_FILE), b"half written").unwrap();
    let s = setup(
        dir.path(),
        SiteInput::Folder(site_dir.clone()),
        Notifier::disabled(),
    );
    let socket = s.socket.as_path();
    let delivered = Arc::clone(&s.delivered);
    let site_dir = site_dir.as_path();
    run_while(s.spec, |signals| async move {
        until("the control socket", async || socket.exists()).await;
        let st = status(socket).await;
        assert_eq!(st["waiting_for_site"], true, "{st}");
        assert_eq!(st["places"], 0, "{st}");
        assert_eq!(ask(socket, "where").await, "The places could not be loaded");
        site(site_dir, 2);
        signals.send(Signal::Reload).await.unwrap();
        until_frames("frames after SIGHUP", socket, 2).await;
        let st = status(socket).await;
        assert_eq!(st["waiting_for_site"], false, "{st}");
        assert_eq!(st["places"], 2, "{st}");
        assert!(delivered.load(Ordering::Relaxed) >= 2);
    })
    .await;
    let kinds = utterance_kinds(&s.events);
    // Once at boot, once more because "where" was asked: a site that is
    // there but broken is not "no places".
    assert_eq!(
        kinds.iter().filter(|k| *k == "site-broken").count(),
        2,
        "{kinds:?}"
    );
    assert!(!kinds.iter().any(|k| k == "no-site"), "{kinds:?}");
}

#[tokio::test]
async fn a_site_locked_by_an_enrolment_at_boot_is_being_updated_not_missing() {
    // The systemd VM: the watchdog restarted the daemon during an enrolment,
    // and the wearer heard "No places are enrolled" about a site of 30.
    let dir = tempfile::tempdir().unwrap();
    let site_dir = dir.path().join("site");
    site(&site_dir, 2);
    let lock = SiteLock::exclusive(&site_dir).unwrap();
    let s = setup(
        dir.path(),
        SiteInput::Folder(site_dir.clone()),
        Notifier::disabled(),
    );
    let socket = s.socket.as_path();
    run_while(s.spec, |_signals| async move {
        until("the control socket", async || socket.exists()).await;
        assert_eq!(status(socket).await["waiting_for_site"], true);
        assert_eq!(ask(socket, "where").await, "Places are being updated");
        // The enrolment ends; the next retry loads the site.
        drop(lock);
        until_frames("frames once the lock is gone", socket, 2).await;
        assert_eq!(status(socket).await["places"], 2);
    })
    .await;
    let kinds = utterance_kinds(&s.events);
    assert_eq!(
        kinds.iter().filter(|k| *k == "site-busy").count(),
        2,
        "once at boot, once for \"where\": {kinds:?}"
    );
    assert!(!kinds.iter().any(|k| k == "no-site"), "{kinds:?}");
}

#[tokio::test]
async fn the_loop_pets_the_watchdog_and_answers_while_a_reload_reads_the_site() {
    // Found in the systemd VM: the reload awaited the site load inside the
    // loop, and a load slower than WatchdogSec (there: the emulated CPU)
    // got the daemon killed by the watchdog. Here an enrolment holding the
    // site's lock makes the reload's load wait (up to READ_WAIT).
    let dir = tempfile::tempdir().unwrap();
    let site_dir = dir.path().join("site");
    let first = site(&site_dir, 2);
    let notify_path = dir.path().join("notify.sock");
    let notify = UnixDatagram::bind(&notify_path).unwrap();
    notify.set_read_timeout(Some(PATIENCE)).unwrap();
    let (tx, messages) = std::sync::mpsc::channel::<(Instant, String)>();
    std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        while let Ok(n) = notify.recv(&mut buf) {
            let text = String::from_utf8_lossy(&buf[..n]).into_owned();
            if tx.send((Instant::now(), text)).is_err() {
                break;
            }
        }
    });
    // Pinged every 50 ms.
    let notifier = Notifier::to_socket(&notify_path, Some(Duration::from_millis(100))).unwrap();
    let s = setup(dir.path(), SiteInput::Loaded(Box::new(first)), notifier);
    let socket = s.socket.as_path();
    let site_dir = site_dir.as_path();
    let messages = std::sync::Mutex::new(messages);
    let next = |what: &'static str| {
        let messages = &messages;
        async move {
            let deadline = Instant::now() + PATIENCE;
            loop {
                let got = messages.lock().unwrap().try_recv();
                match got {
                    // RELOADING=1 comes with MONOTONIC_USEC= in one message.
                    Ok((at, m)) if m.starts_with(what) => return at,
                    Ok(_) => {}
                    Err(_) => {
                        assert!(Instant::now() < deadline, "no {what:?}");
                        tokio::task::spawn_blocking(|| {
                            std::thread::sleep(Duration::from_millis(5))
                        })
                        .await
                        .unwrap();
                    }
                }
            }
        }
    };
    run_while(s.spec, |signals| async move {
        until("frames", async || {
            socket.exists() && status(socket).await["frames"].as_u64() >= Some(2)
        })
        .await;
        let lock = SiteLock::exclusive(site_dir).unwrap();
        signals.send(Signal::Reload).await.unwrap();
        let reloading = next("RELOADING=1\n").await;
        // While the load waits for the lock, the loop turns.
        let asked = Instant::now();
        assert_eq!(status(socket).await["places"], 2);
        assert!(
            asked.elapsed() < READ_WAIT / 4,
            "status took {:?}",
            asked.elapsed()
        );
        let mut pets = 0;
        while reloading.elapsed() < READ_WAIT / 2 {
            let at = next("WATCHDOG=1\n").await;
            if at < reloading + READ_WAIT / 2 {
                pets += 1;
            }
        }
        assert!(
            pets >= 3,
            "{pets} watchdog pings while the reload waited for the site"
        );
        drop(lock);
        next("READY=1\n").await;
        assert_eq!(status(socket).await["waiting_for_site"], false);
    })
    .await;
}

fn utterance_texts(events: &Path) -> Vec<(String, String)> {
    std::fs::read_to_string(events)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|e| e["type"] == "utterance")
        .map(|e| {
            (
                e["kind"].as_str().unwrap().to_owned(),
                e["text"].as_str().unwrap().to_owned(),
            )
        })
        .collect()
}

/// A key press and release, as evdev delivers them.
fn click(code: u16) -> Vec<u8> {
    use roomsense::input::evdev::{InputEvent, KeyChange};
    [
        InputEvent::key(1.0, code, KeyChange::Pressed),
        InputEvent::syn(1.0),
        InputEvent::key(1.1, code, KeyChange::Released),
        InputEvent::syn(1.1),
    ]
    .iter()
    .flat_map(InputEvent::encode)
    .collect()
}

#[tokio::test]
async fn every_button_action_is_said_back_and_the_settings_outlive_a_restart() {
    use std::io::Write;
    let dir = tempfile::tempdir().unwrap();
    let mut s = loaded(dir.path(), 2, Notifier::disabled());
    // A keypad: a FIFO in a fake /dev/input (tests/input_devices.rs).
    let dev = dir.path().join("input");
    std::fs::create_dir(&dev).unwrap();
    let node = dev.join("keypad");
    assert!(
        std::process::Command::new("mkfifo")
            .arg(&node)
            .status()
            .unwrap()
            .success()
    );
    s.spec.config.input.devices = vec![roomsense::input::options::DeviceSelector::Path(
        node.clone(),
    )];
    s.spec.config.input.dev_root = dev.clone();
    let socket = s.socket.as_path();
    let events = s.events.clone();
    let node = node.as_path();
    let said = |kind: &'static str| {
        let events = events.clone();
        move || {
            utterance_kinds(&events)
                .iter()
                .filter(|k| *k == kind)
                .count()
        }
    };
    run_while(s.spec, |_signals| async move {
        until_frames("frames", socket, 2).await;
        // The keypad: louder, pause and resume (one key), quieter.
        let mut keypad = tokio::task::spawn_blocking({
            let node = node.to_owned();
            move || std::fs::OpenOptions::new().write(true).open(node).unwrap()
        })
        .await
        .unwrap();
        for (code, kind) in [
            (115, "louder"),
            (164, "paused"),
            (164, "resumed"),
            (114, "quieter"),
        ] {
            let before = said(kind)();
            keypad.write_all(&click(code)).unwrap();
            until(kind, async || said(kind)() > before).await;
        }
        // The socket does what the keys do, and answers with what was said.
        assert_eq!(ask(socket, "louder").await, "Louder");
        assert_eq!(ask(socket, "faster").await, "Faster");
        assert_eq!(ask(socket, "slower").await, "Slower");
        assert_eq!(ask(socket, "faster").await, "Faster");
        // Repeat says the last announcement again, not the feedback.
        let here = ask(socket, "where").await;
        assert_eq!(ask(socket, "faster").await, "Faster");
        assert_eq!(ask(socket, "slower").await, "Slower");
        assert_eq!(ask(socket, "repeat").await, here);
        assert_eq!(ask(socket, "pause").await, "Announcements paused");
        let status = ask(socket, "say-status").await;
        assert!(
            status.starts_with("2 places enrolled. Camera working. Announcements paused. "),
            "{status}"
        );
        assert_eq!(ask(socket, "resume").await, "Announcements on");
        for _ in 0..10 {
            ask(socket, "louder").await;
        }
        assert_eq!(ask(socket, "louder").await, "Loudest");
        for _ in 0..10 {
            ask(socket, "quieter").await;
        }
        assert_eq!(ask(socket, "louder").await, "Louder");
        assert!(
            ask(socket, "lauder")
                .await
                .starts_with("error: unknown command")
        );
    })
    .await;
    let texts = utterance_texts(&s.events);
    for kind in [
        "louder", "quieter", "paused", "resumed", "faster", "slower", "repeat", "status", "loudest",
    ] {
        assert!(texts.iter().any(|(k, _)| k == kind), "no {kind}: {texts:?}");
    }
    // Kept: volume 100 + 20 - 20 + 20, then to the top, the bottom and one
    // up; the rate one step faster; announcing.
    let saved = std::fs::read_to_string(dir.path().join("wearer.toml")).unwrap();
    assert!(saved.contains("volume = 40\n"), "{saved}");
    assert!(saved.contains("rate = 180\n"), "{saved}");
    assert!(saved.contains("paused = false\n"), "{saved}");

    // A restart keeps them: paused now, the next start's cue says so.
    let s = loaded(dir.path(), 2, Notifier::disabled());
    let mut spec = s.spec;
    spec.start_cue = true;
    let socket = s.socket.as_path();
    run_while(spec, |_signals| async move {
        until_frames("frames", socket, 1).await;
        assert_eq!(ask(socket, "pause").await, "Announcements paused");
        assert_eq!(ask(socket, "quieter").await, "Quieter");
    })
    .await;
    let saved = std::fs::read_to_string(dir.path().join("wearer.toml")).unwrap();
    assert!(
        saved.contains("volume = 20\n") && saved.contains("rate = 180\n"),
        "{saved}"
    );
    let s = loaded(dir.path(), 2, Notifier::disabled());
    let mut spec = s.spec;
    spec.start_cue = true;
    let socket = s.socket.as_path();
    run_while(spec, |_signals| async move {
        until_frames("frames", socket, 1).await;
    })
    .await;
    let texts = utterance_texts(&s.events);
    assert_eq!(
        texts.first(),
        Some(&("paused".to_owned(), "Announcements paused".to_owned())),
        "{texts:?}"
    );
}

#[tokio::test(start_paused = true)]
async fn a_start_without_a_site_says_so_and_the_cue_follows_once_one_is_enrolled() {
    let dir = tempfile::tempdir().unwrap();
    let site_dir = dir.path().join("site");
    let mut s = setup(
        dir.path(),
        SiteInput::Folder(site_dir.clone()),
        Notifier::disabled(),
    );
    s.spec.start_cue = true;
    let delivered = Arc::clone(&s.delivered);
    let site_dir = site_dir.as_path();
    run_while(s.spec, |_signals| async move {
        tokio::time::sleep(daemon::SITE_RETRY * 3).await;
        site(site_dir, 2);
        tokio::time::sleep(daemon::SITE_RETRY * 2).await;
        until("frames", async || delivered.load(Ordering::Relaxed) > 2).await;
    })
    .await;
    let kinds = utterance_kinds(&s.events);
    assert_eq!(kinds[..2], ["no-site", "started"], "{kinds:?}");
}

/// A camera that is not there (every open fails, as a missing
/// /dev/video0) until the test plugs it in.
#[tokio::test]
async fn a_start_without_a_camera_says_no_camera_keeps_answering_and_recovers() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = loaded(dir.path(), 2, Notifier::disabled());
    let plugged = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let (camera, delivered) = (Arc::clone(&plugged), Arc::clone(&s.delivered));
    s.spec.source = FrameInput::Factory(Box::new(move || {
        if camera.load(Ordering::Relaxed) {
            return Ok(Box::new(Endless {
                seq: 0,
                started: Instant::now(),
                delivered: Arc::clone(&delivered),
            }) as Box<dyn FrameSource>);
        }
        Err(CaptureError::DeviceOpen {
            device: "/dev/video0".into(),
            source: std::io::Error::from(std::io::ErrorKind::NotFound),
        })
    }));
    s.spec.config.capture.backoff.min = Duration::from_millis(20);
    s.spec.config.capture.backoff.max = Duration::from_millis(50);
    s.spec.start_cue = true;
    let socket = s.socket.as_path();
    let events = s.events.clone();
    run_while(s.spec, |_signals| async move {
        until("no camera said", async || {
            events.exists() && utterance_kinds(&events).iter().any(|k| k == "no-camera")
        })
        .await;
        let status = ask(socket, "say-status").await;
        assert!(
            status.starts_with("2 places enrolled. Camera lost. "),
            "{status}"
        );
        plugged.store(true, Ordering::Relaxed);
        until("camera back said", async || {
            utterance_kinds(&events).iter().any(|k| k == "camera-back")
        })
        .await;
        until_frames("frames from the camera", socket, 2).await;
        let status = ask(socket, "say-status").await;
        assert!(
            status.starts_with("2 places enrolled. Camera working. "),
            "{status}"
        );
    })
    .await;
    let kinds = utterance_kinds(&s.events);
    assert!(kinds.contains(&"started".to_owned()), "{kinds:?}");
    assert!(!kinds.contains(&"camera-lost".to_owned()), "{kinds:?}");
}
