//! `train-codebook`, `enroll` and `landmarks`: making and editing a site.

use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow, bail};
use roomsense::capture::options::CaptureSpec;
use roomsense::capture::{self, CaptureError, FrameSource, SourceKind};
use roomsense::config::Config;
use roomsense::dataset::Dataset;
use roomsense::enroll::retrain::{TrainingRecord, retrain};
use roomsense::enroll::{
    EnrollError, ImageFrames, SourceFrames, TrainSpec, enroll_labels, enroll_walk,
    labels_floor_spans, record_floor_heights, record_floor_reading, train_model_on,
};
use roomsense::eval::plots;
use roomsense::features::DEFAULT_PROCESSING_WIDTH;
use roomsense::features::codebook::KmeansOptions;
use roomsense::features::dsift::DsiftOptions;
use roomsense::features::training::FramePasses;
use roomsense::features::{DescriptorSpec, daemon_default, daemon_default_for};
use roomsense::pressure::{
    self, Enabled, FloorSpan, IioPressure, PressureEvent, PressureSource, PressureThread,
    PressureThreadSpec, session_floor_heights,
};
use roomsense::recognizer::floors::Merged;
use roomsense::recognizer::landmarks::{LANDMARKS_FILE, Level, Place, Site, SiteModel};
use roomsense::recognizer::report::{self, PlaceReport, SiteReport};

use crate::cli::{EnrollArgs, LandmarksAction, LandmarksArgs, TrainCodebookArgs};

/// The descriptor named on the command line ("default" = the daemon's).
pub fn descriptor_named(name: &str) -> anyhow::Result<DescriptorSpec> {
    if name == "default" {
        Ok(daemon_default())
    } else {
        DescriptorSpec::from_str(name).map_err(|e| anyhow!("--descriptor: {e}"))
    }
}

pub fn train_codebook(args: &TrainCodebookArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    // Refuse before training (minutes), not after; `create` checks again
    // under the site's lock.
    Site::check_can_create(&args.out, args.force)?;
    let mut descriptor = descriptor_named(&args.descriptor)?;
    let dsift = DsiftOptions::default()
        .validate()
        .map_err(|e| anyhow!("dense SIFT defaults: {e}"))?;
    let mut spec = TrainSpec {
        descriptor,
        processing_width: args.width,
        dsift,
        kmeans: KmeansOptions {
            seed: args.seed,
            ..KmeansOptions::default()
        },
        sample: args.sample,
    };
    let scales = spec.scales()?;
    let bars = super::progress::Bars::new(false);
    let paths: Vec<PathBuf>;
    let walks: Vec<SourceKind> = args
        .images
        .iter()
        .map(|d| SourceKind::Folder(d.clone()))
        .chain(args.video.iter().map(|v| SourceKind::Video(v.clone())))
        .collect();
    let capture = CaptureSpec::default().at_width(args.width);
    let open = |i: usize| -> Result<Box<dyn FrameSource>, CaptureError> {
        capture::open_source(&walks[i], &capture)
    };
    let passes: Box<dyn TrainingFrames> = if args.labels.is_empty() {
        for i in 0..walks.len() {
            // Opening checks that each exists and decodes, before any work
            // (its error names the file).
            open(i)?;
        }
        Box::new(SourceFrames::new(&open, walks.len(), &scales, &bars))
    } else {
        let dataset = Dataset::load_all(&args.labels)?;
        paths = dataset.frames.iter().map(|f| f.path.clone()).collect();
        Box::new(ImageFrames {
            paths: &paths,
            processing_width: args.width,
            scales: &scales,
            progress: &bars,
        })
    };
    let frames = passes.frame_count()?;
    if args.descriptor == "default" {
        descriptor = daemon_default_for(frames);
    }
    if let Some(k) = args.k {
        descriptor.k = k;
    }
    if let Some(dims) = descriptor.whiten
        && dims >= frames
    {
        bail!(
            "--descriptor {descriptor}: PCA to {dims} dimensions needs more than {dims} training frames, and there are {frames}: choose fewer whitened dimensions, or the default (sized to the frames)"
        );
    }
    spec.descriptor = descriptor;
    eprintln!("training a {descriptor} model on {frames} frames...");
    let model = passes.train(&spec)?;
    let site = Site::create(&args.out, model, args.force)?;
    outln!(
        "site {}: descriptor {}, {} values per frame, trained in {:.0} s{}; enroll places with `roomsense enroll --site {}`",
        site.dir.display(),
        site.model.encoder.spec(),
        site.model.encoder.len(),
        started.elapsed().as_secs_f64(),
        peak_memory(),
        site.dir.display()
    );
    Ok(())
}

/// Training frames of either kind, behind one object.
trait TrainingFrames {
    fn frame_count(&self) -> Result<usize, EnrollError>;
    fn train(&self, spec: &TrainSpec) -> Result<SiteModel, EnrollError>;
}

impl<P: FramePasses<Error = EnrollError>> TrainingFrames for P {
    fn frame_count(&self) -> Result<usize, EnrollError> {
        FramePasses::frame_count(self)
    }
    fn train(&self, spec: &TrainSpec) -> Result<SiteModel, EnrollError> {
        train_model_on(self, spec)
    }
}

/// "; peak memory N MB", as the commands end their summary.
fn peak_memory() -> String {
    super::run::peak_resident_mb().map_or(String::new(), |mb| format!(", peak memory {mb:.0} MB"))
}

pub fn enroll(args: &EnrollArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let config = load_config(args)?;
    // With the camera, the board's barometer (if it has one) reads meanwhile.
    let barometer = match &args.camera {
        Some(_) => open_barometer(&config.pressure)?,
        None => None,
    };
    // A walk into a site that does not exist yet makes it, its model
    // trained on the walk (`created`: on how many frames).
    let mut walk = None;
    let mut created = None;
    let mut site = if !args.labels.is_empty() || args.site.join(LANDMARKS_FILE).exists() {
        // Descriptors are computed on a copy without holding the site's
        // lock (a walk lasts minutes); `commit` adds them to the site as it
        // is then. The copy holds the model and the places, not the
        // landmarks: an enrolment reads and writes what it adds.
        Site::load_to_enrol(&args.site)?
    } else {
        if !args.new_place {
            bail!(
                "{} is not a site yet: to make one from this walk (its model trained on the walk), add --new-place",
                args.site.display()
            );
        }
        let new = Walk::open(args, &config, DEFAULT_PROCESSING_WIDTH, &args.site)?;
        let (site, frames) = site_from_walk(args, &new, &config)?;
        created = Some(frames);
        walk = Some(new);
        site
    };
    // Landmarks before (`was`), and where the enrolled ones start in `site`.
    let (before, from) = (site.landmark_count(), site.landmarks.len());
    let track = args
        .pressure
        .as_deref()
        .map(pressure::read_track)
        .transpose()?;
    let what = command_line();
    // What the site holds after the commit: (landmarks, places).
    let mut now;
    let commit = |scratch: &Site, rename: Option<(&str, &str)>| {
        Site::edit_places(&args.site, &what, args.dry_run, |book| {
            book.append_from(scratch, from)?;
            if let Some((place, name)) = rename {
                book.rename(place, name)?;
            }
            anyhow::Ok(())
        })
        .map(|(book, ())| (book.landmark_count(), book.places().len()))
    };
    if !args.labels.is_empty() {
        let dataset = Dataset::load_all(&args.labels)?;
        let report = enroll_labels(
            &mut site,
            &dataset,
            &args.label,
            &config.capture.quality,
            &super::progress::Bars::new(false),
        )?;
        if let Some(name) = &args.name {
            bail!(
                "--name {name:?} applies to one --place; with --labels every place keeps its derived name (rename with `roomsense landmarks rename`)"
            );
        }
        now = commit(&site, None)?;
        if args.dry_run {
            outln!(
                "dry run: would enroll {} frames from {} file(s) into {} ({} dark, covered or blurred skipped): {} places, {} landmarks; nothing written",
                report.enrolled,
                args.labels.len(),
                site.dir.display(),
                report.unusable,
                now.1,
                now.0
            );
            return Ok(());
        }
        if let Some(samples) = &track {
            let spans = labels_floor_spans(&dataset, &args.label, config.capture.image_interval);
            let session = session_floor_heights(samples, &spans);
            let merged = record_floor_heights(&mut site, &session)?;
            report_floors(&site, &session, &merged);
        }
        outln!(
            "enrolled {} frames from {} file(s) into {} ({} dark, covered or blurred skipped)",
            report.enrolled,
            args.labels.len(),
            site.dir.display(),
            report.unusable
        );
    } else {
        let place = args
            .place
            .as_deref()
            .ok_or_else(|| anyhow!("--place is required without --labels"))?;
        if !args.new_place
            && !site.places.is_empty()
            && !site.places.iter().any(|p| p.label == place)
        {
            bail!(
                "{} (a new place needs --new-place)",
                missing_place(&site.dir, &site.places, place)
            );
        }
        let cspec = config.capture.at_width(site.model.processing_width);
        let walk = match walk {
            Some(w) => w,
            None => Walk::open(args, &config, site.model.processing_width, &site.dir)?,
        };
        let mut source = capture::open_source(&walk.kind, &cspec)?;
        let report = enroll_walk(
            &mut site,
            source.as_mut(),
            place,
            args.name.as_deref(),
            args.every,
            None,
            &cspec.quality,
        )?;
        now = (site.landmark_count(), site.places.len());
        if created.is_none() || !args.dry_run {
            now = commit(&site, args.name.as_deref().map(|n| (place, n)))?;
        }
        if args.dry_run {
            let new = created.map_or(String::new(), |frames| {
                format!(
                    " (a new site, its model {} trained on the walk's {frames} frames)",
                    site.model.encoder.spec()
                )
            });
            outln!(
                "dry run: would enroll {} frames of {place} into {}{new} ({} unusable, {} undecodable, {} thinned out by --every): {} places, {} landmarks; nothing written",
                report.enrolled,
                site.dir.display(),
                report.unusable,
                report.undecodable,
                report.thinned,
                now.1,
                now.0
            );
            return Ok(());
        }
        let floor = Level::Floor.of(place);
        if let Some(samples) = &track {
            // One place, one floor: the whole track is on it.
            let span = FloorSpan {
                floor: floor.to_owned(),
                start: 0.0,
                end: f64::INFINITY,
            };
            let session = session_floor_heights(samples, &[span]);
            let merged = record_floor_heights(&mut site, &session)?;
            report_floors(&site, &session, &merged);
        }
        if let Some(thread) = barometer {
            // The newest readings (the mailbox keeps the last few seconds).
            let readings: Vec<f64> = thread
                .drain()
                .into_iter()
                .filter_map(|e| match e {
                    PressureEvent::Sample(s) => Some(s.hpa),
                    _ => None,
                })
                .collect();
            if readings.is_empty() {
                outln!("the barometer gave no reading during the walk: no floor height recorded");
            } else {
                let mean = readings.iter().sum::<f64>() / readings.len() as f64;
                let merged = record_floor_reading(&mut site, floor, mean)?;
                let session = std::collections::BTreeMap::from([(floor.to_owned(), 0.0)]);
                report_floors(&site, &session, &merged);
            }
        }
        outln!(
            "enrolled {} frames of {place} into {} ({} unusable, {} undecodable, {} thinned out by --every)",
            report.enrolled,
            site.dir.display(),
            report.unusable,
            report.undecodable,
            report.thinned
        );
    }
    if let Some(frames) = created {
        let record = TrainingRecord {
            from_enrolment: true,
            landmarks: now.0,
            frames,
        };
        record.save(&site.dir)?;
    } else if TrainingRecord::load(&site.dir)?.is_some_and(|r| r.due(now.0)) {
        outln!(
            "the site has twice the landmarks its model was trained with: training it again on every walk"
        );
        let retrained = retrain_site(&site.dir, &command_line(), false, &config.capture)?;
        now = (retrained.landmarks.len(), retrained.places.len());
    }
    outln!(
        "{} landmarks over {} places (was {before}), in {:.0} s{}; `systemctl reload roomsense` makes a running daemon use them",
        now.0,
        now.1,
        started.elapsed().as_secs_f64(),
        peak_memory()
    );
    Ok(())
}

/// The frames of a helper's walk, as a source that can be read again: a
/// video or a folder (by absolute path, as the landmarks' sources name
/// them), or the camera's frames recorded into the site's `walks/`
/// folder first (a dry run records into a temporary one).
struct Walk {
    kind: SourceKind,
    /// Holds a dry run's recording until the walk is enrolled.
    _scratch: Option<tempfile::TempDir>,
}

impl Walk {
    fn open(args: &EnrollArgs, config: &Config, width: u32, site: &Path) -> anyhow::Result<Walk> {
        let place = args.place.as_deref().unwrap_or("walk");
        let absolute = |p: &PathBuf| {
            std::fs::canonicalize(p).with_context(|| format!("cannot open {}", p.display()))
        };
        let (kind, scratch) = match (&args.images, &args.video, &args.camera) {
            (Some(dir), _, _) => (SourceKind::Folder(absolute(dir)?), None),
            (_, Some(video), _) => (SourceKind::Video(absolute(video)?), None),
            (_, _, Some(dev)) => {
                let scratch = if args.dry_run {
                    Some(tempfile::tempdir().context("cannot make a temporary folder")?)
                } else {
                    None
                };
                let folder = match &scratch {
                    Some(t) => t.path().to_owned(),
                    None => walk_folder(site, place)?,
                };
                let camera = SourceKind::Camera(dev.clone());
                let mut source = capture::open_source(&camera, &config.capture.at_width(width))?;
                let seconds = Duration::from_secs_f64(args.seconds);
                let frames = record(source.as_mut(), seconds, &folder)?;
                outln!(
                    "recorded {frames} frames of {place} into {}",
                    folder.display()
                );
                (SourceKind::Folder(folder), scratch)
            }
            _ => bail!(
                "say where the frames of {place:?} come from: --images DIR, --video FILE or --camera DEV"
            ),
        };
        Ok(Walk {
            kind,
            _scratch: scratch,
        })
    }
}

/// `<site>/walks/<seconds since the epoch>-<place>`, made.
fn walk_folder(site: &Path, place: &str) -> anyhow::Result<PathBuf> {
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let name: String = place
        .chars()
        .map(|c| {
            if c.is_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    let folder = site.join("walks").join(format!("{stamp}-{name}"));
    std::fs::create_dir_all(&folder)
        .with_context(|| format!("cannot make {}", folder.display()))?;
    Ok(folder)
}

/// Record `seconds` of `source` (the camera) into `folder`, a PNG per
/// frame (lossless: what is enrolled from them is what the camera saw).
/// Returns the frames.
fn record(source: &mut dyn FrameSource, seconds: Duration, folder: &Path) -> anyhow::Result<usize> {
    let started = Instant::now();
    let mut n = 0usize;
    while started.elapsed() < seconds {
        let Some(frame) = source.next_frame()? else {
            break;
        };
        let path = folder.join(format!("{n:06}.png"));
        frame
            .gray
            .save(&path)
            .with_context(|| format!("cannot write {}", path.display()))?;
        n += 1;
    }
    Ok(n)
}

/// A new site for `walk`: its model trained on the walk's frames (the
/// default descriptor sized to them), created on disk unless a dry run.
/// Returns the site and how many frames trained it.
fn site_from_walk(
    args: &EnrollArgs,
    walk: &Walk,
    config: &Config,
) -> anyhow::Result<(Site, usize)> {
    let capture = config.capture.at_width(DEFAULT_PROCESSING_WIDTH);
    let open = |_| capture::open_source(&walk.kind, &capture);
    let mut spec = TrainSpec {
        descriptor: daemon_default(),
        processing_width: DEFAULT_PROCESSING_WIDTH,
        dsift: DsiftOptions::default()
            .validate()
            .map_err(|e| anyhow!("dense SIFT defaults: {e}"))?,
        kmeans: KmeansOptions::default(),
        sample: roomsense::features::codebook::DEFAULT_SAMPLE,
    };
    let scales = spec.scales()?;
    let bars = super::progress::Bars::new(false);
    let frames = SourceFrames::new(&open, 1, &scales, &bars);
    let n = FramePasses::frame_count(&frames)?;
    spec.descriptor = daemon_default_for(n);
    eprintln!(
        "{} is a new site: training a {} model on the walk's {n} frames...",
        args.site.display(),
        spec.descriptor
    );
    let model = train_model_on(&frames, &spec)?;
    let site = if args.dry_run {
        Site {
            dir: args.site.clone(),
            model,
            places: Vec::new(),
            landmarks: Vec::new(),
            floor_heights: Default::default(),
            names: Default::default(),
            buildings: Default::default(),
            matching: None,
            landmarks_on_disk: None,
        }
    } else {
        Site::create(&args.site, model, false)?
    };
    Ok((site, n))
}

/// Train the site's model again on its recordings and describe every
/// landmark again (`landmarks retrain`, and enrolment once the site has
/// doubled); the site as saved.
fn retrain_site(
    dir: &Path,
    what: &str,
    dry_run: bool,
    capture: &CaptureSpec,
) -> anyhow::Result<Site> {
    let started = Instant::now();
    let snapshot = Site::load(dir)?;
    // A site without a record came from train-codebook: its descriptor is
    // the helper's choice and is kept.
    let from_enrolment = TrainingRecord::load(dir)?.is_some_and(|r| r.from_enrolment);
    let bars = super::progress::Bars::new(false);
    let retrained = retrain(&snapshot, from_enrolment, capture, &bars)?;
    let summary = format!(
        "the model {} on {} frames of {} recording(s), and the {} landmarks described again",
        retrained.model.encoder.spec(),
        retrained.record.frames,
        retrained.recordings,
        retrained.descriptors.len()
    );
    if dry_run {
        outln!("dry run: would train {summary}; nothing written");
        return Ok(snapshot);
    }
    let record = retrained.record;
    let (site, ()) = Site::edit(dir, what, false, |site| {
        let same = site.landmarks.len() == snapshot.landmarks.len()
            && site
                .landmarks
                .iter()
                .zip(&snapshot.landmarks)
                .all(|(a, b)| a.source == b.source);
        if !same {
            bail!(
                "{} changed while retraining; nothing was saved, retrain again",
                dir.display()
            );
        }
        site.replace_model(retrained.model, retrained.descriptors)?;
        anyhow::Ok(())
    })?;
    site.remove_stale_models();
    record.save(dir)?;
    outln!(
        "trained {summary}, in {:.0} s{}",
        started.elapsed().as_secs_f64(),
        peak_memory()
    );
    Ok(site)
}

/// "no place X in S", with the nearest label the site has when one is
/// close enough to be a typo of it.
fn missing_place(dir: &Path, places: &[Place], place: &str) -> String {
    let nearest = places
        .iter()
        .map(|p| (strsim::levenshtein(&p.label, place), p.label.as_str()))
        .min();
    match nearest {
        Some((d, label)) if d <= 3.max(place.len() / 4) => format!(
            "no place {place:?} in {}; did you mean {label}?",
            dir.display()
        ),
        _ => format!("no place {place:?} in {}", dir.display()),
    }
}

fn load_config(args: &EnrollArgs) -> anyhow::Result<Config> {
    match &args.config {
        Some(p) => Ok(roomsense::config::load(p)?),
        None => Config::defaults().map_err(|e| anyhow!("default config: {e}")),
    }
}

/// The board's barometer as `[pressure]` says, read by its thread; None
/// when disabled or (with "auto") absent.
fn open_barometer(
    spec: &roomsense::pressure::PressureSpec,
) -> anyhow::Result<Option<PressureThread>> {
    if spec.enabled == Enabled::Off {
        return Ok(None);
    }
    let sensor = match IioPressure::find(&spec.sysfs_root, &spec.device) {
        Ok(s) => s,
        Err(e) if spec.enabled == Enabled::Auto => {
            tracing::info!(cause = %e, "no barometer: no floor height recorded");
            return Ok(None);
        }
        Err(e) => return Err(e).context("[pressure] enabled = \"on\""),
    };
    let mut once = Some(sensor);
    let (root, device) = (spec.sysfs_root.clone(), spec.device.clone());
    let factory = Box::new(move || match once.take() {
        Some(s) => Ok(Box::new(s) as Box<dyn PressureSource>),
        None => IioPressure::find(&root, &device).map(|s| Box::new(s) as Box<dyn PressureSource>),
    });
    let thread_spec = PressureThreadSpec {
        period: spec.period,
        backoff: spec.backoff,
    };
    Ok(Some(PressureThread::spawn(
        factory,
        thread_spec,
        std::time::Instant::now(),
    )?))
}

/// Say what the session's pressure added to the site's floor heights.
fn report_floors(site: &Site, session: &std::collections::BTreeMap<String, f64>, merged: &Merged) {
    let floors: Vec<&str> = session.keys().map(String::as_str).collect();
    match merged {
        Merged::Empty => println!("pressure: nothing new about the floors' heights"),
        Merged::First => println!(
            "pressure: the site's first floor heights: {}",
            floors.join(", ")
        ),
        Merged::KeptApart => println!(
            "pressure: {} share no floor with the heights the site knows; kept apart until an enrolment walks between them",
            floors.join(", ")
        ),
        Merged::Aligned { shared, worst_m } => {
            println!(
                "pressure: {} aligned through {} (largest disagreement {worst_m:.1} m)",
                floors.join(", "),
                shared.join(", ")
            );
            if *worst_m > roomsense::recognizer::floors::DISAGREEMENT_M {
                println!(
                    "warning: a floor is {worst_m:.1} m from where earlier enrolments put it: check the floor labels"
                );
            }
        }
    }
    let known: Vec<String> = site
        .floor_heights
        .iter()
        .map(|(f, h)| format!("{f} {h:+.1} m"))
        .collect();
    println!(
        "floor heights the daemon uses: {}",
        if known.is_empty() {
            "none".into()
        } else {
            known.join(", ")
        }
    );
}

pub fn landmarks(args: &LandmarksArgs) -> anyhow::Result<()> {
    match &args.action {
        LandmarksAction::List { site, all } => {
            let site = Site::load(site)?;
            let spec = site.model.encoder.spec();
            outln!(
                "site {}: descriptor {} ({} values), processing width {}, {} places, {} landmarks",
                site.dir.display(),
                spec,
                site.model.encoder.len(),
                site.model.processing_width,
                site.places.len(),
                site.landmarks.len()
            );
            if let Some(line) = buildings_line(&site) {
                outln!("{line}");
            }
            let counts = site.counts();
            let w = site
                .places
                .iter()
                .map(|p| p.label.len())
                .max()
                .unwrap_or(5)
                .max(5);
            outln!("{:<w$}  {:>9}  spoken as", "place", "landmarks");
            for (p, n) in site.places.iter().zip(&counts) {
                outln!("{:<w$}  {:>9}  \"{}\"", p.label, n, p.spoken);
            }
            if *all {
                for l in &site.landmarks {
                    outln!("{}\t{}", site.places[l.place as usize].label, l.source);
                }
            }
        }
        LandmarksAction::Remove {
            site,
            place,
            source,
            dry_run,
        } => {
            // The landmarks' places and sources are read, not their descriptors.
            let (book, n) = Site::edit_removing(site, &command_line(), *dry_run, |book| {
                let n = book.remove(place, source.as_deref())?;
                if n == 0 {
                    // Nothing was removed: the place's recordings are as they were.
                    let recordings = book.recordings_of(place)?;
                    match source {
                        Some(s) if !recordings.is_empty() => bail!(
                            "no landmark of {place:?} from {s:?} in {} (sources are matched whole; {place:?} has: {})",
                            book.dir.display(),
                            recordings.join("; ")
                        ),
                        _ => bail!("{}", missing_place(&book.dir, book.places(), place)),
                    }
                }
                Ok(n)
            })?;
            if *dry_run {
                outln!(
                    "dry run: would remove {n} landmarks of {place}, leaving {}; nothing written",
                    book.landmark_count()
                );
            } else {
                outln!(
                    "removed {n} landmarks of {place}; {} left (`roomsense landmarks undo` restores them)",
                    book.landmark_count()
                );
            }
        }
        LandmarksAction::Rename {
            site,
            place,
            name,
            language,
            dry_run,
        } => {
            use roomsense::speech::Language;
            let language = match language.as_deref() {
                Some(code) => Some(Language::from_code(code).ok_or_else(|| {
                    let shipped = Language::ALL.map(Language::code).join(", ");
                    anyhow::anyhow!("--language {code:?} is not a shipped language ({shipped})")
                })?),
                None => None,
            };
            // The places alone are read and written, not the landmarks.
            Site::edit_places(site, &command_line(), *dry_run, |book| {
                if !book.places().iter().any(|p| &p.label == place) {
                    bail!("{}", missing_place(&book.dir, book.places(), place));
                }
                match language {
                    Some(l) => book.names.set(l.code(), place, name),
                    None => {
                        book.rename(place, name)?;
                    }
                }
                Ok(())
            })?;
            let how = match language {
                Some(l) => format!("\"{name}\" in {}", l.code()),
                None => format!("\"{name}\""),
            };
            if *dry_run {
                outln!("dry run: {place} would be spoken as {how}; nothing written");
            } else {
                outln!("{place} is now spoken as {how}");
            }
        }
        LandmarksAction::Relabel {
            site,
            level,
            from,
            to,
            dry_run,
        } => {
            for (flag, v) in [("--from", from), ("--to", to)] {
                if v.is_empty() || v.contains("__") || v.contains(char::is_whitespace) {
                    bail!(
                        "{flag} {v:?} must be one level of a label: no \"__\", no spaces (e.g. floor10, hallway)"
                    );
                }
            }
            let (lvl, what) = match level {
                crate::cli::LevelArg::Floor => (Level::Floor, "floor"),
                crate::cli::LevelArg::Area => (Level::Area, "kind of area"),
            };
            let (edited, relabelled) = Site::edit_places(
                site,
                &command_line(),
                *dry_run,
                |book| {
                    let relabelled = book.relabel(lvl, from, to)?;
                    if relabelled.is_empty() {
                        bail!(
                            "no place of {} has the {what} {from:?} (see `roomsense landmarks list`)",
                            book.dir.display()
                        );
                    }
                    anyhow::Ok(relabelled)
                },
            )?;
            let verb = if *dry_run {
                "dry run: would relabel"
            } else {
                "relabelled"
            };
            outln!(
                "{verb} {} places: the {what} {from:?} is {to:?} now",
                relabelled.len()
            );
            for p in relabelled.iter().map(|&i| &edited.places()[i]) {
                outln!("  {}  \"{}\"", p.label, p.spoken);
            }
            if *dry_run {
                outln!("nothing written");
            }
        }
        LandmarksAction::Check { site, top, plot } => check(site, *top, plot.as_deref())?,
        LandmarksAction::Retrain { site, dry_run } => {
            let capture = CaptureSpec::default();
            retrain_site(site, &command_line(), *dry_run, &capture)?;
        }
        LandmarksAction::Undo { site, dry_run } => {
            if *dry_run {
                let entry = roomsense::recognizer::history::newest(site)?;
                outln!("dry run: would undo `{}`; nothing written", entry.what);
            } else {
                let entry = Site::undo(site)?;
                let now = roomsense::recognizer::place_edits::PlaceBook::read(site)?;
                outln!(
                    "undid `{}`: {} places, {} landmarks (`systemctl reload roomsense` makes a running daemon use them)",
                    entry.what,
                    now.places().len(),
                    now.landmark_count()
                );
            }
        }
        LandmarksAction::History { site } => {
            let entries = roomsense::recognizer::history::entries(site);
            if entries.is_empty() {
                outln!("no edit of {} is kept", site.display());
            }
            for (i, e) in entries.iter().enumerate() {
                outln!("{:>2}. {}  {}", i + 1, format_time(e.at), e.what);
            }
        }
    }
    Ok(())
}

/// The command line as typed (without the program), naming an edit in the
/// site's history.
fn command_line() -> String {
    std::env::args().skip(1).collect::<Vec<_>>().join(" ")
}

/// Seconds since the epoch as UTC, "2026-12-17T16:20:00Z".
fn format_time(secs: u64) -> String {
    let at = std::time::UNIX_EPOCH + std::time::Duration::from_secs(secs);
    humantime::format_rfc3339_seconds(at).to_string()
}

/// `landmarks check`: the site report, printed.
fn check(dir: &std::path::Path, top: usize, plot: Option<&Path>) -> anyhow::Result<()> {
    let site = Site::load(dir)?;
    let clips = landmark_clips(&site);
    let r = report::report(&site, &clips);
    let walked = r.places.iter().filter(|p| p.tested > 0).count();
    outln!(
        "site {}: {} places, {} landmarks; {} frames of the {walked} places walked more than once held out",
        site.dir.display(),
        site.places.len(),
        site.landmarks.len(),
        r.tested
    );
    if r.tested == 0 {
        outln!(
            "no place has two walks: enrol each place twice (the other way round) for the report to tell anything"
        );
    } else {
        outln!(
            "a held-out frame names its place {:.1} % of the time, its floor {:.1} % (one frame at a time; the daemon decides over seconds)",
            100.0 * r.place_right,
            100.0 * r.floor_right
        );
    }
    if !r.alike_floors.is_empty() {
        outln!("alike floors (frames taken for the same kind of area on the other floor):");
        for ((a, b), n) in r.alike_floors.iter().take(top) {
            outln!("  {a} ~ {b}: {n} frames");
        }
    }
    let weak = weakest(&r);
    if !weak.is_empty() {
        outln!("weakest places (named right / floor right, of the held-out frames):");
        let w = weak.iter().map(|p| p.label.len()).max().unwrap_or(5);
        for p in weak.iter().take(top) {
            let taken: Vec<String> = p
                .confused_with
                .iter()
                .take(3)
                .map(|(l, n)| format!("{l} ({n})"))
                .collect();
            outln!(
                "  {:<w$}  {:>5.1} % / {:>5.1} % of {:>4}{}",
                p.label,
                100.0 * p.place_right,
                100.0 * p.floor_right,
                p.tested,
                if taken.is_empty() {
                    String::new()
                } else {
                    format!("; taken for {}", taken.join(", "))
                }
            );
        }
    }
    // Confusions first: they cost the wearer wrong answers; a single walk
    // only leaves a place untested.
    let mut advice: Vec<&String> = r.places.iter().flat_map(|p| &p.advice).collect();
    advice.sort_by_key(|a| !a.contains(" is taken for "));
    if !advice.is_empty() {
        outln!("what to do ({} suggestions):", advice.len());
        for a in advice.iter().take(top) {
            outln!("  - {a}");
        }
        if advice.len() > top {
            outln!(
                "  ... and {} more (--top {})",
                advice.len() - top,
                advice.len()
            );
        }
    }
    if let Some(line) = summary(&r, &weak) {
        outln!("{line}");
    }
    if let Some(path) = plot {
        let classes: Vec<String> = r.places.iter().map(|p| p.label.clone()).collect();
        let title = format!(
            "site {}: held-out walks, {} frames; place named right {:.1} %",
            site.dir.display(),
            r.tested,
            100.0 * r.place_right
        );
        plots::write_confusion(path, &title, &classes, held_out_shares(&r))?;
        outln!("wrote {}", path.display());
    }
    Ok(())
}

/// The places with held-out frames, least often named right first.
fn weakest(r: &SiteReport) -> Vec<&PlaceReport> {
    let mut weak: Vec<&PlaceReport> = r.places.iter().filter(|p| p.tested > 0).collect();
    weak.sort_by(|a, b| {
        a.place_right
            .total_cmp(&b.place_right)
            .then(a.label.cmp(&b.label))
    });
    weak
}

/// How many places and floor pairs the report's last line names.
const SUMMARY_PLACES: usize = 3;
const SUMMARY_FLOORS: usize = 2;

/// The report in one line, at its end where the eye lands after scrolling:
/// the weakest places and the floors most taken for each other. None when
/// nothing was held out (the report has said so).
fn summary(r: &SiteReport, weak: &[&PlaceReport]) -> Option<String> {
    if r.tested == 0 {
        return None;
    }
    let places: Vec<String> = weak
        .iter()
        .take(SUMMARY_PLACES)
        .map(|p| format!("{} {:.1} %", p.label, 100.0 * p.place_right))
        .collect();
    let floors: Vec<String> = r
        .alike_floors
        .iter()
        .take(SUMMARY_FLOORS)
        .map(|((a, b), n)| format!("{a} ~ {b} ({n} frames)"))
        .collect();
    let floors = if floors.is_empty() {
        "none".to_owned()
    } else {
        floors.join(", ")
    };
    Some(format!(
        "summary: weakest {}; most alike floors {floors}",
        places.join(", ")
    ))
}

/// The report's held-out confusions as shares of each true place's
/// held-out frames (row `t`, the place named `p`), None for a place with
/// nothing held out: what `plots::write_confusion` draws.
fn held_out_shares(r: &SiteReport) -> impl Fn(usize, usize) -> Option<f64> + '_ {
    use std::collections::HashMap;
    let index: HashMap<&str, usize> = r
        .places
        .iter()
        .enumerate()
        .map(|(i, p)| (p.label.as_str(), i))
        .collect();
    let taken: HashMap<(usize, usize), usize> = r
        .places
        .iter()
        .enumerate()
        .flat_map(|(t, p)| {
            p.confused_with
                .iter()
                .filter_map(|(label, n)| Some(((t, *index.get(label.as_str())?), *n)))
                .collect::<Vec<_>>()
        })
        .collect();
    move |t, p| {
        let place = &r.places[t];
        if place.tested == 0 {
            None
        } else if t == p {
            Some(place.place_right)
        } else {
            let n = taken.get(&(t, p)).copied().unwrap_or(0);
            Some(n as f64 / place.tested as f64)
        }
    }
}

/// The walk each landmark came from: its recording, or for a labels CSV
/// with a `clip` column, that row's clip (read back from the CSV; a CSV
/// that is gone makes the whole file one walk).
fn landmark_clips(site: &Site) -> Vec<String> {
    use std::collections::HashMap;
    let mut csv_clips: HashMap<String, Option<HashMap<u64, String>>> = HashMap::new();
    site.landmarks
        .iter()
        .map(|l| {
            let rec = roomsense::recognizer::landmarks::recording(&l.source);
            let line = l.source[rec.len()..]
                .trim_start_matches(':')
                .parse::<u64>()
                .ok();
            let (Some(line), true) = (line, rec.ends_with(".csv")) else {
                return rec.to_owned();
            };
            let clips = csv_clips.entry(rec.to_owned()).or_insert_with(|| {
                let data = Dataset::load(std::path::Path::new(rec)).ok()?;
                Some(
                    data.frames
                        .iter()
                        .filter_map(|f| f.get("clip").map(|c| (f.line, c.to_owned())))
                        .collect(),
                )
            });
            match clips.as_ref().and_then(|c| c.get(&line)) {
                Some(clip) => format!("{rec}:{clip}"),
                None => rec.to_owned(),
            }
        })
        .collect()
}

/// What `buildings.toml` makes of the site's places, for `landmarks list`
/// (None for a site of one building): each building's places, and those
/// on floors no building lists (matched with every building).
fn buildings_line(site: &Site) -> Option<String> {
    if site.buildings.0.len() < 2 {
        return None;
    }
    let labels: Vec<&str> = site.places.iter().map(|p| p.label.as_str()).collect();
    let of_place = site.buildings.of_places(&labels);
    let mut parts: Vec<String> = site
        .buildings
        .names()
        .enumerate()
        .map(|(b, name)| {
            let n = of_place.iter().filter(|o| **o == Some(b as u32)).count();
            format!("{name} {}", places(n))
        })
        .collect();
    let mut unlisted: Vec<&str> = labels
        .iter()
        .zip(&of_place)
        .filter(|(_, o)| o.is_none())
        .map(|(l, _)| Level::Floor.of(l))
        .collect();
    unlisted.sort_unstable();
    unlisted.dedup();
    if !unlisted.is_empty() {
        let n = of_place.iter().filter(|o| o.is_none()).count();
        parts.push(format!(
            "{} on floors no building lists, matched with every building: {}",
            places(n),
            unlisted.join(", ")
        ));
    }
    Some(format!(
        "buildings ({}): {}",
        roomsense::recognizer::buildings::BUILDINGS_FILE,
        parts.join("; ")
    ))
}

fn places(n: usize) -> String {
    if n == 1 {
        "1 place".to_owned()
    } else {
        format!("{n} places")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_list_says_how_the_buildings_hold_the_places() {
        use roomsense::features::codebook::Codebook;
        use roomsense::features::descriptor::{DescriptorKind, Encoder};
        let dir = tempfile::tempdir().unwrap();
        let centroids = (0..128 * 4).map(|i| (i % 7) as f32 / 7.0).collect();
        let model = SiteModel {
            processing_width: 160,
            dsift: DsiftOptions::default().validate().unwrap(),
            encoder: Encoder::untrained(
                DescriptorKind::Mdt,
                Codebook::from_centroids(128, centroids).unwrap(),
            ),
        };
        let mut site = Site::create(dir.path(), model, false).unwrap();
        for label in ["n1__hall", "n2__hall", "s1__hall", "lobby"] {
            site.add(
                label,
                None,
                format!("{label}.jpg"),
                vec![0.5, 0.1, 0.2, 0.3],
            )
            .unwrap();
        }
        assert_eq!(buildings_line(&site), None);
        site.buildings = roomsense::recognizer::buildings::Buildings(
            [
                ("north".to_owned(), vec!["n1".to_owned(), "n2".to_owned()]),
                ("south".to_owned(), vec!["s1".to_owned()]),
            ]
            .into(),
        );
        assert_eq!(
            buildings_line(&site).unwrap(),
            "buildings (buildings.toml): north 2 places; south 1 place; 1 place on floors no \
             building lists, matched with every building: lobby"
        );
    }
    use roomsense::capture::images::ImageFolderSource;

    /// A camera walk is kept as lossless frames the site can read again:
    /// the recorded folder gives back exactly what the source gave.
    #[test]
    fn a_recorded_walk_reads_back_frame_for_frame() {
        let dir = tempfile::tempdir().unwrap();
        let walk = dir.path().join("walk");
        std::fs::create_dir(&walk).unwrap();
        for i in 0..4u32 {
            image::GrayImage::from_fn(40, 30, |x, y| {
                image::Luma([((x * 5 + y * 3 + i * 40) % 256) as u8])
            })
            .save(walk.join(format!("{i}.png")))
            .unwrap();
        }
        let folder = dir.path().join("recorded");
        std::fs::create_dir(&folder).unwrap();
        let mut camera = ImageFolderSource::open(&walk, 0, Duration::from_secs(1)).unwrap();
        let n = record(&mut camera, Duration::from_secs(60), &folder).unwrap();
        assert_eq!(n, 4);
        let mut original = ImageFolderSource::open(&walk, 0, Duration::from_secs(1)).unwrap();
        let mut again = ImageFolderSource::open(&folder, 0, Duration::from_secs(1)).unwrap();
        for _ in 0..4 {
            let (a, b) = (
                original.next_frame().unwrap().unwrap(),
                again.next_frame().unwrap().unwrap(),
            );
            assert_eq!(a.seq, b.seq);
            assert_eq!(a.gray, b.gray);
        }
        assert!(again.next_frame().unwrap().is_none());
    }

    #[test]
    fn walk_folders_are_named_by_time_and_a_safe_place_name() {
        let dir = tempfile::tempdir().unwrap();
        let folder = walk_folder(dir.path(), "floor1__kitchen/../x y").unwrap();
        let name = folder.file_name().unwrap().to_str().unwrap();
        assert!(name.ends_with("-floor1__kitchen____x_y"), "{name}");
        assert_eq!(folder.parent().unwrap(), dir.path().join("walks"));
    }
}
