//! `run` (the service) and `replay` (the same pipeline on a recording).

use anyhow::{anyhow, bail};
use roomsense::capture::{SourceKind, Speed};
use roomsense::config::{self, Config};
use roomsense::daemon::notify::Notifier;
use roomsense::daemon::{self, FrameInput, PressureFeed, RunSpec, RunSummary, SiteInput};
use roomsense::pressure;

use crate::cli::{ReplayArgs, RunArgs, SpeedArg};

/// The service. A missing or broken site is not an error here: the daemon
/// says so and waits for one (see [`daemon`]), so systemd does not
/// restart it in a loop.
pub fn run(args: &RunArgs) -> anyhow::Result<()> {
    let config = config::load(&args.config)?;
    let spec = RunSpec {
        source: FrameInput::Kind(SourceKind::Camera(config.capture.camera.device.clone())),
        site: SiteInput::Folder(config.site.clone()),
        config,
        speed: Speed::Realtime,
        events: args.events.clone(),
        wav_dir: None,
        echo: false,
        speech_fallback: false,
        pressure: PressureFeed::Sensor,
        notifier: Notifier::from_env(),
        start_cue: true,
        terminal_keys: false,
    };
    let summary = daemon::run_blocking(spec)?;
    tracing::info!(
        frames = summary.frames,
        said = summary.said_total,
        "stopped"
    );
    Ok(())
}

pub fn replay(args: &ReplayArgs) -> anyhow::Result<()> {
    let mut config = match &args.config {
        Some(p) => config::load(p)?,
        None => Config::defaults().map_err(|e| anyhow!("default config: {e}"))?,
    };
    // The socket, the buttons and the wearer's saved settings belong to the
    // service; a replay takes keys from the terminal (--keys) if asked.
    config.daemon.control_socket = None;
    config.input.devices.clear();
    config.daemon.wearer_settings = None;
    if args.keys {
        eprintln!("keys: {} (then Enter)", roomsense::input::terminal::help());
    }
    let source = match (&args.video, &args.frames) {
        (Some(v), _) => SourceKind::Video(v.clone()),
        (None, Some(f)) => SourceKind::from_path(f),
        (None, None) => anyhow::bail!("say what to replay: --video FILE or --frames CSV|DIR"),
    };
    let pressure = match &args.pressure {
        Some(path) => PressureFeed::Track(pressure::read_track(path)?),
        None => PressureFeed::None,
    };
    let spec = RunSpec {
        config,
        site: SiteInput::Required(args.site.clone()),
        source: FrameInput::Kind(source),
        speed: match args.speed {
            SpeedArg::Max => Speed::Max,
            SpeedArg::Realtime => Speed::Realtime,
        },
        events: args.events.clone(),
        wav_dir: args.wav_dir.clone(),
        echo: true,
        speech_fallback: true,
        pressure,
        notifier: Notifier::from_env(),
        start_cue: false,
        terminal_keys: args.keys,
    };
    let summary = daemon::run_blocking(spec)?;
    print_summary(&summary)?;
    if summary.frames == 0 {
        bail!("no frame of the recording could be decoded: nothing was replayed");
    }
    Ok(())
}

pub fn print_summary(s: &RunSummary) -> anyhow::Result<()> {
    let memory = peak_resident_mb().map_or(String::new(), |mb| format!("; peak memory {mb:.0} MB"));
    let first = s.first_frame_ms.map_or(String::new(), |ms| {
        format!("; first frame {ms:.0} ms after start")
    });
    // Said only for a site of several buildings: the share of frames the partition spared.
    let one_building = if s.one_building_frames > 0 {
        format!(", {} against one building", s.one_building_frames)
    } else {
        String::new()
    };
    outln!(
        "{} frames ({} unusable, {} repeated, {} dropped{one_building}), {} announcements; recognition {:.1} ms per frame (p95 {:.1} ms); {:.1} s{first}{memory}",
        s.frames,
        s.unusable_frames,
        s.repeated_frames,
        s.dropped_frames,
        s.said_total,
        s.mean_ms,
        s.p95_ms,
        s.wall_seconds
    );
    Ok(())
}

/// The process's peak resident memory (VmHWM, Linux), in MB.
pub(crate) fn peak_resident_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}
