//! `roomsense demo`: a generated building, trained, enrolled, walked
//! through and announced, with nothing from outside the repository.

use std::path::PathBuf;
use std::str::FromStr;
use std::time::Instant;

use anyhow::{Context, anyhow};
use roomsense::capture::{SourceKind, Speed};
use roomsense::config::Config;
use roomsense::daemon::{self, FrameInput, RunSpec};
use roomsense::dataset::Dataset;
use roomsense::demo::{BuildingSpec, DESCRIPTOR, generate, write};
use roomsense::enroll::{TrainSpec, enroll_labels, train_model};
use roomsense::features::DescriptorSpec;
use roomsense::features::codebook::KmeansOptions;
use roomsense::features::dsift::DsiftOptions;
use roomsense::recognizer::landmarks::Level;
use roomsense::recognizer::landmarks::Site;

use super::run::print_summary;
use crate::cli::{DemoArgs, SpeedArg};

pub fn run(args: &DemoArgs) -> anyhow::Result<()> {
    let tmp;
    let dir: PathBuf = match &args.workdir {
        Some(d) => d.clone(),
        None => {
            tmp = tempfile::tempdir().context("cannot make a temporary folder")?;
            tmp.path().to_owned()
        }
    };
    let t = Instant::now();
    let building = generate(&BuildingSpec::default())?;
    let files = write(&building, &dir.join("building"))?;
    outln!(
        "1. generated a building of {} rooms ({} enrolment views, a walk of {} frames) in {:.1} s: {}",
        building.rooms.len(),
        building.enrolment.len(),
        building.walk.len(),
        t.elapsed().as_secs_f64(),
        files.dir.display()
    );
    for r in &building.rooms {
        outln!("     {:<22} \"{}\"", r.label, r.spoken);
    }

    let t = Instant::now();
    let enrolment = Dataset::load(&files.enroll_csv)?;
    let spec = TrainSpec {
        descriptor: DescriptorSpec::from_str(DESCRIPTOR).map_err(|e| anyhow!(e))?,
        processing_width: roomsense::features::DEFAULT_PROCESSING_WIDTH,
        dsift: DsiftOptions::default()
            .validate()
            .map_err(|e| anyhow!("dense SIFT defaults: {e}"))?,
        kmeans: KmeansOptions::default(),
        sample: roomsense::features::codebook::DEFAULT_SAMPLE,
    };
    let model = train_model(&enrolment, &spec, &roomsense::eval::Quiet)?;
    let site_dir = dir.join("site");
    let mut site = Site::create(&site_dir, model, true)?;
    let mut config = Config::defaults().map_err(|e| anyhow!("default config: {e}"))?;
    // The socket, the buttons and the wearer's saved settings belong to the
    // service; the demo takes keys from the terminal (--keys) if asked.
    config.daemon.control_socket = None;
    config.input.devices.clear();
    config.daemon.wearer_settings = None;
    enroll_labels(
        &mut site,
        &enrolment,
        "place",
        &config.capture.quality,
        &roomsense::eval::Quiet,
    )?;
    site.save_landmarks()?;
    outln!(
        "2. trained a {DESCRIPTOR} model and enrolled {} landmarks of {} places in {:.1} s: {}",
        site.landmarks.len(),
        site.places.len(),
        t.elapsed().as_secs_f64(),
        site_dir.display()
    );

    outln!("3. walking through the building (3 frames with a hand over the lens); what it says:");
    if args.keys {
        outln!(
            "   keys: {} (type one, then Enter)",
            roomsense::input::terminal::help()
        );
    }
    let summary = daemon::run_blocking(RunSpec {
        config,
        site: roomsense::daemon::SiteInput::Loaded(Box::new(site)),
        source: FrameInput::Kind(SourceKind::Labels(files.walk_csv.clone())),
        speed: match args.speed {
            _ if args.keys => Speed::Realtime,
            SpeedArg::Max => Speed::Max,
            SpeedArg::Realtime => Speed::Realtime,
        },
        events: args.events.clone(),
        wav_dir: args.wav_dir.clone(),
        echo: true,
        speech_fallback: true,
        pressure: daemon::PressureFeed::None,
        notifier: roomsense::daemon::notify::Notifier::from_env(),
        start_cue: false,
        terminal_keys: args.keys,
    })?;

    // How right was it? The walk's truth is in walk.csv.
    let walk = Dataset::load(&files.walk_csv)?;
    let truth: Vec<&str> = walk
        .frames
        .iter()
        .map(|f| f.get("place").unwrap_or(""))
        .collect();
    let (mut named, mut right) = (0, 0);
    for s in &summary.said {
        let (Some(frame), Some(place)) = (s.frame, s.place.as_deref()) else {
            continue;
        };
        let t = truth.get(frame as usize).copied().unwrap_or("");
        named += 1;
        right += usize::from(match place.split_once(':') {
            Some(("floor", f)) => Level::Floor.of(t) == f,
            Some(("area", a)) => Level::Area.of(t) == a,
            _ => place == t,
        });
    }
    outln!(
        "4. {right} of {named} announcements named the right place (or its floor / kind of area)"
    );
    print_summary(&summary)?;
    if let Some(e) = &args.events {
        outln!("   events: {}", e.display());
    }
    Ok(())
}
