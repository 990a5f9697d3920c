//! Everything that says things: espeak-ng synthesis, ALSA playback, WAV
//! recordings, and the `speech` thread that owns them.
//!
//! # Layout
//! - [`options`]: `SpeechOptions` (the `[speech]` config section) validated
//!   into a [`SpeechSpec`], including the message [`Templates`].
//! - [`language`]: the shipped languages' tables ([`Language`]): every
//!   sentence, and how a label's floor and kind of area are worded.
//! - [`wording`]: the sentences, parsed ([`Templates`]), and the
//!   language-neutral name a site stores for a label.
//! - [`espeak`]: a safe wrapper around libespeak-ng, loaded at run time.
//! - [`alsa`]: playback through ALSA's libasound, loaded at run time.
//! - [`recording`]: each announcement as a RIFF WAV file, written atomically.
//! - [`sink`]: the [`SpeechSink`] trait and the [`BACKENDS`] name table
//!   (`espeak`, `log`, `print`), plus the "also record" wrapper.
//! - [`speaker`]: the [`Speaker`] handle and its dedicated `speech` thread.
//!
//! # Invariants
//! - Only [`espeak`] calls libespeak-ng. Its state is process-global and not
//!   thread-safe, so at most one [`Espeak`] exists at a time (enforced at
//!   run time) and every call goes through `&mut Espeak`: the thread that
//!   owns it is the only one that touches the engine.
//! - Both C libraries are loaded with `libloading` when first needed: a
//!   missing library is a [`SpeechError`] naming the file and the Debian
//!   package, never a failure to start the process.
//! - Having no audio device is not an error: the announcement is still
//!   synthesised, recorded and reported, and a warning is logged once per
//!   outage.
//! - [`Speaker::say`] never blocks the caller: one pending slot, the newest
//!   utterance wins, stale ones are dropped and counted.
//!
//! # Packages (Debian)
//! - Build: none. Both libraries are opened with `dlopen`, so no headers,
//!   `pkg-config`, libclang or link-time library is needed, and the aarch64
//!   cross-build needs no target sysroot for them. The headers
//!   (`libespeak-ng-dev`: `espeak-ng/speak_lib.h`; `libasound2-dev`:
//!   `alsa/pcm.h`, `alsa/error.h`) are the reference the FFI declarations
//!   were transcribed from.
//! - Run and test: `espeak-ng` (pulls `libespeak-ng1`, `espeak-ng-data`,
//!   and through `libpcaudio0` also `libasound2`). A sound card is not
//!   needed: tests play to alsa-lib's `null` device. `alsa-utils`
//!   (`aplay -l`, `aplay -L`) helps diagnose a device, nothing uses it.

pub mod alsa;
pub mod espeak;
pub mod language;
pub mod options;
pub mod recording;
pub mod sink;
pub mod speaker;
pub mod wording;

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

pub use alsa::{AlsaOutput, AudioOutput};
pub use espeak::{Espeak, Voice, VoiceSettings};
pub use language::Language;
pub use options::{SpeechOptions, SpeechSpec};
pub use recording::{WavRecorder, read_wav, wav_bytes, write_wav_atomic};
pub use sink::{
    BACKENDS, Backend, Delivery, EspeakSink, LogSink, PrintSink, Prosody, Recording, Rendered,
    SpeechSink, find_backend, open_sink,
};
pub use speaker::{Speaker, SpeakerStats, SpeechOutcome, SpeechReport};
pub use wording::{Template, Templates};

/// Mono 16-bit PCM audio, as espeak-ng produces it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pcm {
    /// Samples per second (espeak-ng's voices use 22050 Hz).
    pub sample_rate: u32,
    /// Signed 16-bit samples, one channel.
    pub samples: Vec<i16>,
}

impl Pcm {
    /// How long the audio lasts when played at its sample rate.
    pub fn duration(&self) -> Duration {
        if self.sample_rate == 0 {
            return Duration::ZERO;
        }
        Duration::from_secs_f64(self.samples.len() as f64 / f64::from(self.sample_rate))
    }

    /// Root-mean-square amplitude over all samples (0 for silence or no samples).
    pub fn rms(&self) -> f64 {
        if self.samples.is_empty() {
            return 0.0;
        }
        let sum: f64 = self.samples.iter().map(|&s| f64::from(s).powi(2)).sum();
        (sum / self.samples.len() as f64).sqrt()
    }
}

/// Why the daemon says something; picks the template and names the recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum UtteranceKind {
    /// The recogniser is confident: "You are in the kitchen".
    Place,
    /// Only the coarse answer is known: "You are on the second floor".
    Floor,
    /// Only the kind of area is known: "You are in a hallway".
    Area,
    /// Nothing is confident enough: "I am not sure where you are".
    Unsure,
    /// The camera stopped delivering frames.
    CameraLost,
    /// The camera delivers frames again.
    CameraBack,
    /// The last place again, on the user's request.
    Repeat,
    /// The daemon has no usable site: nothing can be recognised yet.
    NoSite,
    /// The site is being changed by another program (an enrolment holds
    /// its lock): the daemon waits for it.
    SiteBusy,
    /// The start cue, once recognition runs.
    Started,
    /// A button raised the volume.
    Louder,
    /// A button lowered the volume.
    Quieter,
    /// A button raised the speaking rate.
    Faster,
    /// A button lowered the speaking rate.
    Slower,
    /// The volume is at its maximum.
    Loudest,
    /// The volume is at its minimum.
    Quietest,
    /// The rate is at its maximum.
    Fastest,
    /// The rate is at its minimum.
    Slowest,
    /// Announcements were paused.
    Paused,
    /// Announcements were switched on again.
    Resumed,
    /// The camera could not be opened at start.
    NoCamera,
    /// A site exists but could not be loaded.
    SiteBroken,
    /// Spoken status: the camera delivers frames.
    CameraWorking,
    /// Spoken status: how many places are enrolled.
    PlacesCount,
    /// The whole spoken status (a long press): places, camera, where.
    Status,
}

impl UtteranceKind {
    /// Whether this only answers a button (feedback such as "Louder", the
    /// start cue, the spoken status) rather than telling where the wearer
    /// is or what is wrong: "repeat" says the last sentence that did.
    pub fn is_feedback(self) -> bool {
        use UtteranceKind as K;
        matches!(
            self,
            K::Started
                | K::Louder
                | K::Quieter
                | K::Faster
                | K::Slower
                | K::Loudest
                | K::Quietest
                | K::Fastest
                | K::Slowest
                | K::Paused
                | K::Resumed
                | K::CameraWorking
                | K::PlacesCount
                | K::Status
        )
    }

    /// Stable lower-case name, used in file names and log fields.
    pub fn as_str(self) -> &'static str {
        match self {
            UtteranceKind::Place => "place",
            UtteranceKind::Floor => "floor",
            UtteranceKind::Area => "area",
            UtteranceKind::Unsure => "unsure",
            UtteranceKind::CameraLost => "camera-lost",
            UtteranceKind::CameraBack => "camera-back",
            UtteranceKind::Repeat => "repeat",
            UtteranceKind::NoSite => "no-site",
            UtteranceKind::SiteBusy => "site-busy",
            UtteranceKind::Started => "started",
            UtteranceKind::Louder => "louder",
            UtteranceKind::Quieter => "quieter",
            UtteranceKind::Faster => "faster",
            UtteranceKind::Slower => "slower",
            UtteranceKind::Loudest => "loudest",
            UtteranceKind::Quietest => "quietest",
            UtteranceKind::Fastest => "fastest",
            UtteranceKind::Slowest => "slowest",
            UtteranceKind::Paused => "paused",
            UtteranceKind::Resumed => "resumed",
            UtteranceKind::Status => "status",
            UtteranceKind::NoCamera => "no-camera",
            UtteranceKind::SiteBroken => "site-broken",
            UtteranceKind::CameraWorking => "camera-working",
            UtteranceKind::PlacesCount => "places-count",
        }
    }
}

impl std::fmt::Display for UtteranceKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One thing to say, with where it came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Utterance {
    /// The exact text handed to the synthesiser.
    pub text: String,
    /// The place (or floor) it is about, if any; names the recording.
    pub place: Option<String>,
    /// The frame whose recognition triggered it, if any.
    pub frame: Option<u64>,
    /// When it was decided; the speaker drops it once it is too old.
    pub created_at: Instant,
    /// Why it is said.
    pub kind: UtteranceKind,
}

impl Utterance {
    /// An utterance created now, about no place and no frame.
    pub fn new(kind: UtteranceKind, text: impl Into<String>) -> Self {
        Utterance {
            text: text.into(),
            place: None,
            frame: None,
            created_at: Instant::now(),
            kind,
        }
    }

    /// The same utterance, about `place`.
    pub fn with_place(mut self, place: impl Into<String>) -> Self {
        self.place = Some(place.into());
        self
    }

    /// The same utterance, triggered by frame `frame`.
    pub fn with_frame(mut self, frame: Option<u64>) -> Self {
        self.frame = frame;
        self
    }
}

/// Everything that can go wrong while saying something.
///
/// Each variant's doc says whether retrying helps; [`SpeechError::retry_helps`]
/// answers it in code.
#[derive(Debug, Clone, thiserror::Error)]
pub enum SpeechError {
    /// A C library could not be loaded. Retrying does not help: install the package.
    #[error(
        "cannot load {library}: {cause}; install the Debian package {package} (`apt-get install {install}`)"
    )]
    LibraryMissing {
        library: &'static str,
        package: &'static str,
        install: &'static str,
        cause: String,
    },
    /// The library loaded but lacks a function. Retrying does not help: the
    /// installed version is too old.
    #[error("{library} has no function {symbol}: {cause} (is the installed version too old?)")]
    MissingSymbol {
        library: &'static str,
        symbol: &'static str,
        cause: String,
    },
    /// `espeak_Initialize` failed. Retrying does not help.
    #[error("espeak-ng failed to initialise: espeak_Initialize returned {code}")]
    InitFailed { code: i32 },
    /// espeak-ng's data directory has no phoneme data. Retrying does not help.
    #[error(
        "espeak-ng data not found in {}: install the Debian package espeak-ng-data",
        path.display()
    )]
    DataMissing { path: PathBuf },
    /// No installed voice has this name. Retrying does not help: fix `voice`.
    #[error(
        "unknown espeak-ng voice {voice:?}{suggestions}; `espeak-ng --voices` lists the installed voices (use a name from its Language column, e.g. \"en\", \"en-us\", \"es\")"
    )]
    UnknownVoice {
        voice: String,
        /// Either empty or `" (did you mean ...?)"`.
        suggestions: String,
    },
    /// Another [`Espeak`] is alive in this process. Retrying helps once it is dropped.
    #[error(
        "espeak-ng is already in use in this process: its state is global, so only one Espeak may exist at a time"
    )]
    EngineBusy,
    /// A parameter was refused by espeak-ng. Retrying does not help.
    #[error("espeak-ng refused {parameter} = {value} (espeak error code {code})")]
    ParameterRefused {
        parameter: &'static str,
        value: i64,
        code: i32,
    },
    /// The text cannot be passed to C. Retrying does not help.
    #[error("cannot synthesise {text:?}: it contains a NUL byte")]
    InvalidText { text: String },
    /// espeak-ng gave up on the text. Retrying is unlikely to help.
    #[error("espeak-ng failed to synthesise {text:?}: espeak_Synth returned {code}")]
    SynthFailed { text: String, code: i32 },
    /// The text would produce more audio than an announcement may last.
    /// Retrying does not help: shorten the template or the place name.
    #[error("{text:?} is longer than {max_seconds} s of speech; synthesis aborted")]
    TooLong { text: String, max_seconds: u32 },
    /// The ALSA device could not be opened or configured. Retrying helps when
    /// the device comes back (headphones plugged in, sound server restarted).
    #[error("cannot open ALSA device {device:?}: {call} failed: {reason} (error {code})")]
    AudioOpen {
        device: String,
        call: &'static str,
        reason: String,
        code: i32,
    },
    /// Playback failed after the device opened. Retrying usually helps.
    #[error("ALSA playback on {device:?} failed: {call}: {reason} (error {code})")]
    AudioWrite {
        device: String,
        call: &'static str,
        reason: String,
        code: i32,
    },
    /// A file could not be written or read. Retrying helps if the cause
    /// (a full disk, a missing directory) goes away.
    #[error("cannot {action} {}: {source}", path.display())]
    Io {
        action: &'static str,
        path: PathBuf,
        #[source]
        source: Arc<std::io::Error>,
    },
    /// A WAV file is not the format this module writes. Retrying does not help.
    #[error("{} is not a 16-bit mono PCM WAV file: {problem}", path.display())]
    BadWav { path: PathBuf, problem: String },
    /// A backend name not in [`BACKENDS`]. Retrying does not help.
    #[error("unknown speech backend {name:?}; known backends: {known}")]
    UnknownBackend { name: String, known: String },
    /// Text output (the `print` backend) failed. Retrying may help.
    #[error("cannot print the utterance: {0}")]
    Print(Arc<std::io::Error>),
    /// The `speech` thread could not be started. Retrying may help (resource limits).
    #[error("cannot start the speech thread: {0}")]
    Thread(Arc<std::io::Error>),
}

impl SpeechError {
    /// Whether trying the same thing again later can succeed without a change
    /// of configuration or installed packages.
    pub fn retry_helps(&self) -> bool {
        match self {
            SpeechError::EngineBusy
            | SpeechError::AudioOpen { .. }
            | SpeechError::AudioWrite { .. }
            | SpeechError::Io { .. }
            | SpeechError::Print(_)
            | SpeechError::Thread(_) => true,
            SpeechError::LibraryMissing { .. }
            | SpeechError::MissingSymbol { .. }
            | SpeechError::InitFailed { .. }
            | SpeechError::DataMissing { .. }
            | SpeechError::UnknownVoice { .. }
            | SpeechError::ParameterRefused { .. }
            | SpeechError::InvalidText { .. }
            | SpeechError::SynthFailed { .. }
            | SpeechError::TooLong { .. }
            | SpeechError::BadWav { .. }
            | SpeechError::UnknownBackend { .. } => false,
        }
    }

    pub(crate) fn io(
        action: &'static str,
        path: impl Into<PathBuf>,
        source: std::io::Error,
    ) -> Self {
        SpeechError::Io {
            action,
            path: path.into(),
            source: Arc::new(source),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pcm_duration_and_rms() {
        let pcm = Pcm {
            sample_rate: 10,
            samples: vec![3, -3, 3, -3, 3],
        };
        assert_eq!(pcm.duration(), Duration::from_millis(500));
        assert!((pcm.rms() - 3.0).abs() < 1e-9);
        let empty = Pcm {
            sample_rate: 0,
            samples: vec![],
        };
        assert_eq!(empty.duration(), Duration::ZERO);
        assert_eq!(empty.rms(), 0.0);
    }

    #[test]
    fn library_missing_names_the_package() {
        let e = SpeechError::LibraryMissing {
            library: "libespeak-ng.so.1",
            package: "libespeak-ng1",
            install: "espeak-ng",
            cause: "not found".into(),
        };
        let msg = e.to_string();
        assert!(msg.contains("libespeak-ng.so.1"), "{msg}");
        assert!(msg.contains("apt-get install espeak-ng"), "{msg}");
        assert!(!e.retry_helps());
    }
}
