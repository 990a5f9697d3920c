//! The command line: argument types (clap) and the glue from each
//! subcommand to the library. Only this module and `main` know about clap.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

/// roomsense tells a blind person which room they are in.
///
/// A chest-worn camera watches the scene; roomsense recognises the place
/// against landmarks a sighted helper enrolled once and says it through
/// espeak-ng. Start with `roomsense demo` (no camera needed).
#[derive(Debug, Parser)]
#[command(name = "roomsense", version, about, long_about, max_term_width = 100)]
pub struct Cli {
    /// Log filter (tracing syntax), e.g. "info", "roomsense=debug".
    /// Overrides $RUST_LOG.
    #[arg(long, global = true, value_name = "FILTER")]
    pub log: Option<String>,

    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the service: camera -> recognition -> speech (what systemd starts).
    Run(RunArgs),
    /// Run the same pipeline on a recording instead of the camera.
    Replay(ReplayArgs),
    /// Build a small building, train, enroll, replay a walk and announce it.
    /// Needs no camera, no sound card and nothing outside the repository.
    Demo(DemoArgs),
    /// Train a site's codebook on labelled frames (creates the site).
    TrainCodebook(TrainCodebookArgs),
    /// Enroll landmarks into a site, from a labels CSV or a helper's walk.
    Enroll(EnrollArgs),
    /// List or remove a site's landmarks.
    Landmarks(LandmarksArgs),
    /// Measure recognition on labelled frames (the paper's Table 1 and more).
    Eval(Box<EvalArgs>),
    /// Dense SIFT of images, written as float32 .npy (n x 130: x, y, 128 values).
    Dsift(DsiftArgs),
    /// Check a configuration file: unknown keys and bad values are errors.
    CheckConfig(CheckConfigArgs),
    /// Ask the running service what a button would: `roomsense ask where`,
    /// `ask louder`, `ask status` (JSON). For button helpers and scripts in
    /// the `roomsense` group.
    Ask(AskArgs),
    /// Write the man pages and shell completions generated from these
    /// definitions (the Debian package build runs it; hidden from --help).
    #[command(hide = true)]
    GenDocs(GenDocsArgs),
}

/// Where `roomsense run` reads its configuration without `--config`: the
/// Debian package's conffile, the path the systemd unit names too.
pub const DEFAULT_CONFIG: &str = "/etc/roomsense/roomsense.toml";

/// A level of a place label.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum LevelArg {
    /// The first part: `floor10` of `floor10__hallway`.
    Floor,
    /// The last part, the kind of area: `hallway`.
    Area,
}

#[derive(Debug, Args)]
pub struct AskArgs {
    /// What to ask: where, repeat, louder, quieter, faster, slower, pause,
    /// resume, pause-resume, say-status (spoken), or status (JSON).
    pub command: String,
    /// The service's control socket (`[daemon] control_socket`).
    #[arg(long, default_value = roomsense::config::DEFAULT_CONTROL_SOCKET)]
    pub socket: PathBuf,
}

#[derive(Debug, Args)]
pub struct RunArgs {
    /// Configuration file.
    #[arg(long, default_value = DEFAULT_CONFIG)]
    pub config: PathBuf,
    /// Write one JSON object per line: every recognition, utterance, speech
    /// outcome and camera change (what `replay --events` writes).
    #[arg(long, value_name = "FILE.jsonl")]
    pub events: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct GenDocsArgs {
    /// Folder to write into: man/ (section 1, one page per subcommand) and
    /// completions/ (bash, zsh, fish).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SpeedArg {
    /// As fast as the pipeline goes; every frame is recognised.
    Max,
    /// Honour the recording's timestamps, as the camera would deliver frames.
    Realtime,
}

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// Site folder (codebook and landmarks).
    #[arg(long)]
    pub site: PathBuf,
    /// A video file: H.264 MP4 as a phone records it, or MJPEG AVI.
    #[arg(long, conflicts_with = "frames", required_unless_present = "frames")]
    pub video: Option<PathBuf>,
    /// A folder of images (sorted by name) or a labels CSV (clip, frame order).
    #[arg(long)]
    pub frames: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "max")]
    pub speed: SpeedArg,
    /// A barometer track recorded beside the video or frames (CSV `t,hpa`:
    /// seconds since the recording started, hPa), replayed on the frames' clock.
    #[arg(long, value_name = "FILE.csv")]
    pub pressure: Option<PathBuf>,
    /// Write one JSON object per line: every recognition and every utterance.
    #[arg(long, value_name = "FILE.jsonl")]
    pub events: Option<PathBuf>,
    /// Keep every announcement as the WAV file espeak-ng produced.
    #[arg(long, value_name = "DIR")]
    pub wav_dir: Option<PathBuf>,
    /// Configuration file (decision thresholds, speech); defaults if absent.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Press the wearer's buttons from the terminal during the replay
    /// (best with `--speed realtime`): type a key and Enter (`w` where am
    /// I, `r` repeat, `+`/`-` louder/quieter, `f`/`s` faster/slower, `p`
    /// pause, `i` status).
    #[arg(long)]
    pub keys: bool,
}

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Write the replay's events (JSON lines) here.
    #[arg(long, value_name = "FILE.jsonl")]
    pub events: Option<PathBuf>,
    /// Work folder for the generated building (default: a temporary folder).
    #[arg(long, value_name = "DIR")]
    pub workdir: Option<PathBuf>,
    /// Keep every announcement as a WAV file here.
    #[arg(long, value_name = "DIR")]
    pub wav_dir: Option<PathBuf>,
    /// `realtime` walks at one frame a second, so every announcement is
    /// heard in turn; `max` (default) as fast as recognition goes.
    #[arg(long, value_enum, default_value = "max")]
    pub speed: SpeedArg,
    /// Press the wearer's buttons from the terminal while the walk goes on
    /// (implies `--speed realtime`): type a key and Enter, e.g. `w` where
    /// am I, `+` louder, `p` pause, `i` status; or pipe them in:
    /// `(sleep 5; echo w; sleep 3; echo i) | roomsense demo --keys`.
    #[arg(long)]
    pub keys: bool,
}

#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("frames").required(true).multiple(true).args(["labels", "images", "video"])))]
pub struct TrainCodebookArgs {
    /// Labels CSV(s) whose frames train the model.
    #[arg(long, num_args = 1.., conflicts_with_all = ["images", "video"])]
    pub labels: Vec<PathBuf>,
    /// Folder(s) of images whose frames train the model (a helper's walks).
    #[arg(long, num_args = 1..)]
    pub images: Vec<PathBuf>,
    /// Video file(s) whose frames train the model (a helper's walks).
    #[arg(long, num_args = 1..)]
    pub video: Vec<PathBuf>,
    /// Codebook size (default: the descriptor's, K = 260 for the paper's).
    #[arg(long)]
    pub k: Option<usize>,
    /// k-means seed: the same seed gives the same codebook on every machine.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Descriptor the site uses: "default" (what `eval --descriptor default`
    /// measures; its PCA whitening keeps 512 dimensions, or on 512 frames
    /// or fewer the largest power of two below their count, none below 32
    /// frames) or any eval descriptor name,
    /// e.g. "cmd" or "vlad+root+k64".
    #[arg(long, default_value = "default")]
    pub descriptor: String,
    /// Processing width frames are resized to.
    #[arg(long, default_value_t = roomsense::features::DEFAULT_PROCESSING_WIDTH)]
    pub width: u32,
    /// Descriptors sampled to train the codebook.
    #[arg(long, default_value_t = roomsense::features::codebook::DEFAULT_SAMPLE)]
    pub sample: usize,
    /// Site folder to create or update.
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing site's codebook (its landmarks are then dropped,
    /// as they were computed with the old one).
    #[arg(long)]
    pub force: bool,
}

#[derive(Debug, Args)]
pub struct EnrollArgs {
    /// Site folder: made by train-codebook, or by a first walk enrolled
    /// with --new-place into a folder that holds no site yet (its model is
    /// then trained on that walk, and again as the site grows).
    #[arg(long)]
    pub site: PathBuf,
    /// Describe the frames and say what would be enrolled; change nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// Batch: labels CSV(s); every row becomes a landmark of its label.
    #[arg(long, num_args = 1.., conflicts_with_all = ["place", "images", "video", "camera"])]
    pub labels: Vec<PathBuf>,
    /// Column naming the place in --labels.
    #[arg(long, default_value = "place")]
    pub label: String,
    /// A helper's walk: the place being enrolled (e.g. floor10__hallway).
    #[arg(long, required_unless_present = "labels", value_parser = parse_place)]
    pub place: Option<String>,
    /// The name to speak (default: derived from the label, "floor 10, hallway").
    #[arg(long, value_parser = parse_name)]
    pub name: Option<String>,
    /// --place is a place the site does not have yet. Without it such a
    /// name is refused, with the nearest one the site has: a typo must not
    /// make a new place the wearer will hear.
    #[arg(long, requires = "place")]
    pub new_place: bool,
    /// Frames of the walk: a folder of images.
    #[arg(long, conflicts_with_all = ["video", "camera"])]
    pub images: Option<PathBuf>,
    /// Frames of the walk: a video file.
    #[arg(long, conflicts_with = "camera")]
    pub video: Option<PathBuf>,
    /// Frames of the walk: a V4L2 camera, for --seconds.
    #[arg(long, value_name = "DEV")]
    pub camera: Option<PathBuf>,
    #[arg(long, default_value_t = 10.0, requires = "camera", value_parser = parse_seconds)]
    pub seconds: f64,
    /// Keep one frame in N of a video or camera walk (consecutive frames are near duplicates).
    #[arg(long, default_value_t = 1)]
    pub every: usize,
    /// A barometer track recorded during the enrolled walk or clips (CSV
    /// `t,hpa`, seconds since the recording started): records the floors'
    /// heights. With --labels, row i of the walk order is at i / image_fps.
    /// With --camera the board's barometer is read instead, if it has one.
    #[arg(long, value_name = "FILE.csv", conflicts_with = "camera")]
    pub pressure: Option<PathBuf>,
    /// Configuration file (camera settings for --camera).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct LandmarksArgs {
    #[command(subcommand)]
    pub action: LandmarksAction,
}

#[derive(Debug, Subcommand)]
pub enum LandmarksAction {
    /// Places enrolled in a site, with their spoken names and sources.
    List {
        #[arg(long)]
        site: PathBuf,
        /// One line per landmark instead of per place.
        #[arg(long)]
        all: bool,
    },
    /// Remove every landmark of a place (or only those from one source).
    Remove {
        #[arg(long)]
        site: PathBuf,
        #[arg(long)]
        place: String,
        /// Only landmarks of this source, named whole: a row or frame as
        /// `list --all` prints it (`gallery.csv:12`), a recording
        /// (`gallery.csv`, `clips/kitchen.mp4`) or its file name
        /// (`kitchen.mp4`); never a part of a name (`gallery.csv:1` is not
        /// `gallery.csv:10`).
        #[arg(long)]
        source: Option<String>,
        /// Say what would be removed; change nothing.
        #[arg(long)]
        dry_run: bool,
    },
    /// Change the name spoken for a place (in one language with --language).
    Rename {
        #[arg(long)]
        site: PathBuf,
        #[arg(long)]
        place: String,
        #[arg(long, value_parser = parse_name)]
        name: String,
        /// The name in this language only (en, es, de, fr: what `[speech]
        /// language` says), kept in the site's names.toml; without it the
        /// name is the place's own, said in every language.
        #[arg(long)]
        language: Option<String>,
        /// Say what would change; change nothing.
        #[arg(long)]
        dry_run: bool,
    },
    /// Rename a floor or a kind of area in every place label
    /// (`--level floor --from floor10 --to floor11`: floor10__hallway becomes
    /// floor11__hallway), with the floor's stored height and the names.
    Relabel {
        #[arg(long)]
        site: PathBuf,
        #[arg(long, value_enum)]
        level: LevelArg,
        #[arg(long)]
        from: String,
        #[arg(long)]
        to: String,
        /// Say what would change; change nothing.
        #[arg(long)]
        dry_run: bool,
    },
    /// What the daemon will confuse, from the enrolment alone: each walk of
    /// each place held out in turn and matched against the rest, per place
    /// how often it is named right, what it is taken for, which floors look
    /// alike, and what to enrol next.
    Check {
        #[arg(long)]
        site: PathBuf,
        /// How many of the weakest places to list.
        #[arg(long, default_value_t = 15)]
        top: usize,
        /// Also draw the held-out confusions as a PNG: places grouped by
        /// floor, rows the true place, columns what it was taken for.
        #[arg(long, value_name = "FILE.png")]
        plot: Option<PathBuf>,
    },
    /// Train the site's model again on every recording its landmarks came
    /// from (videos, image folders, labels files, recorded camera walks) and
    /// describe each landmark again. Enrolment does this by itself for a
    /// site it made, each time the landmarks have doubled.
    Retrain {
        #[arg(long)]
        site: PathBuf,
        /// Train and say what the model would be; change nothing.
        #[arg(long)]
        dry_run: bool,
    },
    /// Undo the last edit (enroll, remove, rename, relabel): the site as it was
    /// before it. The last 10 edits are kept (in the site's history/).
    Undo {
        #[arg(long)]
        site: PathBuf,
        /// Say what would be undone; change nothing.
        #[arg(long)]
        dry_run: bool,
    },
    /// The kept edits, newest first (what `undo` would undo, in turn).
    History {
        #[arg(long)]
        site: PathBuf,
    },
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Labels CSV(s), split by --protocol.
    #[arg(long, num_args = 1.., conflicts_with_all = ["gallery", "queries", "scores"])]
    pub data: Vec<PathBuf>,
    /// source-split (the CSV's split column), cross-clip (leave one clip out),
    /// or a sequence protocol, whose walks go through the daemon's decision
    /// filter, one row per kind of walk: sequence (second visits: each clip
    /// of a place filmed twice left out), sequence-source (enrolled routes:
    /// the source split's queries clip by clip), sequence-open (unenrolled
    /// floors: five splits, each leaving a fifth of the floors out of the
    /// site), or sequence-all (all three kinds: what the decision defaults
    /// are calibrated on, for the worst row).
    #[arg(long, default_value = "source-split")]
    pub protocol: String,
    /// Replay walks from score files of --dump-scores instead of computing
    /// descriptors: the decision and its calibration alone, in seconds.
    #[arg(long, num_args = 1.., value_name = "FILE.json", conflicts_with_all = ["gallery", "queries"])]
    pub scores: Vec<PathBuf>,
    /// With --scores of several dumps (e.g. the runs of `--runs N`, one
    /// codebook each): calibrate the decision on all of them at once, each
    /// clip held out of every dump together, so that the chosen setting holds
    /// the worst row of the codebooks' pooled walks (with --pressure-sim: the
    /// floor level's settings too, each walk held out of every dump together,
    /// a setting qualifying only where every codebook alone keeps the target
    /// on its worst row; each codebook's held-out rows are printed beside the
    /// pool's).
    #[arg(long, requires = "scores")]
    pub pool_scores: bool,
    /// Gallery CSV(s): every row is enrolled (split ignored).
    #[arg(long, num_args = 1.., requires = "queries", conflicts_with = "site")]
    pub gallery: Vec<PathBuf>,
    /// Query CSV(s): every row is recognised (split ignored); with --site, a
    /// recorded test walk (its `clip` and `frame` columns give the walks).
    #[arg(long, num_args = 1..)]
    pub queries: Vec<PathBuf>,
    /// An enrolled site to score --queries against as it is: nothing is
    /// trained; each frame is described with the site's model and matched
    /// with its landmarks, and each walk goes through the daemon's decision
    /// (per kind of walk: enrolled route, second visit, unenrolled floor).
    #[arg(long, requires = "queries", conflicts_with_all = ["data", "scores"])]
    pub site: Option<PathBuf>,
    /// Label column to classify (e.g. floor, place, area).
    #[arg(long, default_value = "place")]
    pub label: String,
    /// Descriptors, comma separated: hbof, mdt, cmd, default (what the daemon uses).
    #[arg(long, default_value = "hbof,mdt,cmd", value_delimiter = ',')]
    pub descriptor: Vec<String>,
    /// Classifiers, comma separated: knn, svm.
    #[arg(long, default_value = "knn", value_delimiter = ',')]
    pub classifier: Vec<String>,
    /// Neighbours in the k-NN vote (ties go to the best correlation).
    #[arg(long, default_value_t = 1)]
    pub k: usize,
    /// Runs with different codebook seeds (mean ± std as the paper reports).
    #[arg(long, default_value_t = 1)]
    pub runs: usize,
    /// First codebook seed (run i uses seed + i).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Codebook size K.
    #[arg(long, default_value_t = roomsense::features::codebook::DEFAULT_K)]
    pub codebook_k: usize,
    /// Descriptors sampled to train the codebook.
    #[arg(long, default_value_t = roomsense::features::codebook::DEFAULT_SAMPLE)]
    pub codebook_sample: usize,
    /// Processing width frames are resized to (0 = keep the size).
    #[arg(long, default_value_t = roomsense::features::DEFAULT_PROCESSING_WIDTH)]
    pub width: u32,
    /// Dense SIFT grid step (pixels).
    #[arg(long, default_value_t = 8)]
    pub step: u32,
    /// Dense SIFT bin size (pixels; a patch is 4 bins wide).
    #[arg(long, default_value_t = 4)]
    pub bin: u32,
    /// CMD reading for the cmd column: learned (the covariance of each
    /// sub-part over the gallery) or per-frame (the literal rank-one one).
    #[arg(long, default_value = "learned")]
    pub cmd_reading: String,
    /// CMD sub-part length (Fig. 1).
    #[arg(long, default_value_t = roomsense::features::cmd::DEFAULT_PART_LEN)]
    pub cmd_part_len: usize,
    /// CMD gain: paper (e^(mean+std)/(mean*std) per part) or none.
    #[arg(long, default_value = "paper")]
    pub cmd_gain: String,
    /// SVM cost C.
    #[arg(long, default_value_t = roomsense::recognizer::svm::DEFAULT_C)]
    pub svm_c: f64,
    /// Take the [decision] settings (sequence protocols) and the
    /// [capture.quality] gate from this config (default: the built-in
    /// defaults, which the shipped config repeats).
    #[arg(long, value_name = "FILE")]
    pub decision_config: Option<PathBuf>,
    /// Sequence protocol: precision the calibration must reach.
    #[arg(long, default_value_t = roomsense::eval::sequence::TARGET_PRECISION)]
    pub target_precision: f64,
    /// Sequence protocols: how the decision's calibration picks among the
    /// settings that reach the target: the most coverage (best), or the
    /// one-standard-error rule (one-se: the one that says least within one
    /// standard error of the most coverage).
    #[arg(long, value_enum, default_value = "best")]
    pub selection: roomsense::eval::select::Rule,
    /// With --pressure-sim: the same for the floor level's calibration.
    #[arg(long, value_enum, default_value = "one-se")]
    pub floor_selection: roomsense::eval::select::Rule,
    /// Sequence protocols with routes and second visits (sequence-all, or
    /// --scores of it): also replay walks of three floors in a row (an
    /// enrolled route, then two second visits, with lift and stair rides
    /// between) with a simulated BMP280 barometer, side by side with vision
    /// only and with the sensor dying after the first clip.
    #[arg(long)]
    pub pressure_sim: bool,
    /// Sequence protocol: dump each clip's per-frame place scores (JSON)
    /// into this folder, for offline analysis.
    #[arg(long, value_name = "DIR")]
    pub dump_scores: Option<PathBuf>,
    /// An experiment (not what the daemon does): average each frame's
    /// descriptor with those of the same clip in the seconds before it, on
    /// the queries and the gallery, before matching (table and sequence
    /// protocols; frames are one second apart). Raises per-frame top-1 on
    /// second visits but makes wrong matches persist: see the README.
    #[arg(
        long,
        value_name = "SECONDS",
        value_parser = parse_seconds,
        conflicts_with_all = ["site", "scores"]
    )]
    pub window_seconds: Option<f64>,
    /// With --window-seconds: average the queries only, not the gallery.
    #[arg(long, requires = "window_seconds")]
    pub window_queries_only: bool,
    /// An experiment (not what the daemon does): in the gallery, each
    /// frame's VLAD words whose block has a cosine above COSINE with the
    /// same word of a training frame on another floor count for nothing
    /// (Knopp et al.'s confusing features, per word). VLAD descriptors of
    /// one pyramid level with whitening (the default) only; see the README.
    #[arg(
        long,
        value_name = "COSINE",
        value_parser = parse_cosine,
        conflicts_with_all = ["site", "scores", "window_seconds"]
    )]
    pub suppress_confusing: Option<f32>,
    /// With --suppress-confusing: only the words that also resemble another
    /// floor more than any other clip of their own floor (Knopp et al.'s
    /// far-against-near comparison).
    #[arg(long, requires = "suppress_confusing")]
    pub suppress_relative: bool,
    /// An experiment (not what the daemon does): leave out of the gallery
    /// each frame whose descriptor correlates above CORRELATION with a
    /// training frame on another floor (each clip keeps its least confusing
    /// frame). See the README.
    #[arg(
        long,
        value_name = "CORRELATION",
        value_parser = parse_cosine,
        conflicts_with_all = ["site", "scores", "window_seconds", "suppress_confusing"]
    )]
    pub drop_confusing: Option<f32>,
    /// Sequence protocols (or --scores): replay each walk from SECONDS,
    /// 2 x SECONDS, ... into it instead of from its start, as when the
    /// daemon starts, or the camera comes back, with the wearer already in
    /// the middle of a place. Reported and calibrated on these walks alone.
    #[arg(
        long,
        value_name = "SECONDS",
        value_parser = parse_start_into,
        conflicts_with = "pressure_sim"
    )]
    pub start_into: Option<f64>,
    /// Sequence protocols (or --scores): match each walk as a site of the
    /// buildings in FILE (a `buildings.toml`: building = its floors) would,
    /// one building at a time once three frames agree on it, to measure
    /// what the partition costs in the rows.
    #[arg(long, value_name = "FILE", conflicts_with = "pressure_sim")]
    pub buildings: Option<PathBuf>,
    /// Write the results as JSON.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Write confusion matrices and retrieval sheets (PNG) into this folder.
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Debug, Args)]
pub struct DsiftArgs {
    /// Images to describe.
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    /// Grid step in pixels.
    #[arg(long, default_value_t = 8)]
    pub step: u32,
    /// Bin size in pixels (VLFeat's binSize; a descriptor spans 4 bins).
    #[arg(long, default_value_t = 4)]
    pub bin: u32,
    /// Resize to this width first (aspect kept), as the pipeline does.
    #[arg(long, default_value_t = roomsense::features::DEFAULT_PROCESSING_WIDTH, conflicts_with = "no_resize")]
    pub width: u32,
    /// Describe the image at its own size.
    #[arg(long)]
    pub no_resize: bool,
    /// Compute each image N times (for timing); written once.
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
    /// Output file (one image only).
    #[arg(long, conflicts_with = "out_dir", required_unless_present = "out_dir")]
    pub out: Option<PathBuf>,
    /// Output folder: <image stem>.npy per image.
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct CheckConfigArgs {
    pub file: PathBuf,
}

/// The longest camera walk `enroll --seconds` takes: an hour is far more than
/// a place needs (a few seconds of walking), and bounds the landmarks kept.
pub const MAX_ENROLL_SECONDS: f64 = 3600.0;

fn parse_seconds(text: &str) -> Result<f64, String> {
    let s: f64 = text.trim().parse().map_err(|e| format!("{e}"))?;
    if s.is_finite() && s > 0.0 && s <= MAX_ENROLL_SECONDS {
        Ok(s)
    } else {
        Err(format!(
            "is {s}, must be a number of seconds in (0, {MAX_ENROLL_SECONDS}]"
        ))
    }
}

/// `--suppress-confusing`: a cosine in (-1, 1].
fn parse_cosine(text: &str) -> Result<f32, String> {
    let c: f32 = text.trim().parse().map_err(|e| format!("{e}"))?;
    if c > -1.0 && c <= 1.0 {
        Ok(c)
    } else {
        Err(format!("is {c}, must be a cosine in (-1, 1]"))
    }
}

/// `--start-into`: at least a frame apart (closer starts repeat the same
/// walks, and there are as many walks as starts), at most an hour.
fn parse_start_into(text: &str) -> Result<f64, String> {
    let min = roomsense::eval::sequence::FRAME_INTERVAL;
    let s = parse_seconds(text)?;
    if s >= min {
        Ok(s)
    } else {
        Err(format!(
            "is {s}, must be at least the {min} s between two frames of a clip"
        ))
    }
}

fn parse_place(text: &str) -> Result<String, String> {
    roomsense::recognizer::landmarks::check_label(text)?;
    Ok(text.to_owned())
}

fn parse_name(text: &str) -> Result<String, String> {
    roomsense::recognizer::landmarks::check_spoken(text)?;
    Ok(text.to_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn enroll(extra: &[&str]) -> Result<Cli, clap::Error> {
        let mut args = vec!["roomsense", "enroll", "--site", "s"];
        args.extend_from_slice(extra);
        Cli::try_parse_from(args)
    }

    #[test]
    fn enroll_seconds_must_be_a_sane_duration() {
        for bad in ["NaN", "inf", "-inf", "1e300", "-1", "0", "3601"] {
            let seconds = format!("--seconds={bad}");
            let err = enroll(&["--place", "kitchen", "--camera", "/dev/video0", &seconds])
                .err()
                .unwrap_or_else(|| panic!("--seconds {bad} accepted"));
            assert!(err.to_string().contains("seconds"), "{bad}: {err}");
        }
        assert!(
            enroll(&[
                "--place",
                "kitchen",
                "--camera",
                "/dev/video0",
                "--seconds",
                "20"
            ])
            .is_ok()
        );
    }

    fn eval(extra: &[&str]) -> Result<Cli, clap::Error> {
        let mut args = vec!["roomsense", "eval", "--data", "labels.csv"];
        args.extend_from_slice(extra);
        Cli::try_parse_from(args)
    }

    #[test]
    fn the_confusing_features_experiments_take_a_cosine_and_exclude_each_other() {
        for bad in ["NaN", "-1", "1.5", "inf"] {
            let arg = format!("--suppress-confusing={bad}");
            assert!(
                eval(&[&arg]).is_err(),
                "--suppress-confusing {bad} accepted"
            );
            let arg = format!("--drop-confusing={bad}");
            assert!(eval(&[&arg]).is_err(), "--drop-confusing {bad} accepted");
        }
        assert!(eval(&["--suppress-confusing", "0.8", "--suppress-relative"]).is_ok());
        assert!(eval(&["--drop-confusing", "0.4"]).is_ok());
        assert!(eval(&["--suppress-relative"]).is_err());
        assert!(eval(&["--drop-confusing", "0.4", "--suppress-confusing", "0.8"]).is_err());
        assert!(eval(&["--drop-confusing", "0.4", "--scores", "s.json"]).is_err());
        assert!(eval(&["--drop-confusing", "0.4", "--window-seconds", "9"]).is_err());
    }

    #[test]
    fn pooled_scores_parse_with_score_files() {
        let scores = |extra: &[&str]| {
            let mut args = vec!["roomsense", "eval", "--scores", "a.json", "b.json"];
            args.extend_from_slice(extra);
            Cli::try_parse_from(args)
        };
        assert!(scores(&["--pool-scores"]).is_ok());
        assert!(scores(&["--pool-scores", "--pressure-sim"]).is_ok());
    }

    #[test]
    fn the_eval_window_is_a_sane_duration_over_descriptors_it_computes() {
        for bad in ["NaN", "0", "-3", "1e300"] {
            let window = format!("--window-seconds={bad}");
            assert!(eval(&[&window]).is_err(), "--window-seconds {bad} accepted");
        }
        assert!(eval(&["--window-seconds", "9", "--window-queries-only"]).is_ok());
        // Scores from dumps and enrolled sites have no descriptors to average.
        assert!(eval(&["--window-seconds", "9", "--scores", "s.json"]).is_err());
        assert!(eval(&["--window-seconds", "9", "--site", "s"]).is_err());
        assert!(eval(&["--window-queries-only"]).is_err());
        for bad in ["NaN", "0", "-3", "0.001", "1e6"] {
            let start = format!("--start-into={bad}");
            assert!(eval(&[&start]).is_err(), "--start-into {bad} accepted");
        }
        assert!(eval(&["--start-into", "5"]).is_ok());
        // The barometer walks are whole clips in a row, started at their starts.
        assert!(eval(&["--start-into", "5", "--pressure-sim"]).is_err());
        // So are they with --buildings: the search would run across the walk.
        assert!(eval(&["--buildings", "b.toml"]).is_ok());
        assert!(eval(&["--buildings", "b.toml", "--pressure-sim"]).is_err());
    }

    #[test]
    fn places_and_names_that_say_nothing_are_usage_errors() {
        for (flag, value) in [
            ("--place", ""),
            ("--place", "____"),
            ("--place", "__ __"),
            ("--name", ""),
            ("--name", "   "),
        ] {
            let mut args = vec!["--video", "v.mp4", flag, value];
            if flag == "--name" {
                args.extend_from_slice(&["--place", "kitchen"]);
            }
            assert!(enroll(&args).is_err(), "{flag} {value:?} accepted");
        }
        assert!(
            Cli::try_parse_from([
                "roomsense",
                "landmarks",
                "rename",
                "--site",
                "s",
                "--place",
                "a",
                "--name",
                " "
            ])
            .is_err()
        );
        assert!(
            enroll(&[
                "--video",
                "v.mp4",
                "--place",
                "kitchen",
                "--name",
                "the kitchen"
            ])
            .is_ok()
        );
    }
}
