//! Output backends: the [`SpeechSink`] trait and the [`BACKENDS`] name table
//! (the shape of librespot's `Sink` + `BACKENDS` and cpal's null host).
//!
//! A sink says an utterance in two steps so that wrappers can act between
//! them: [`SpeechSink::render`] turns text into audio (or nothing, for the
//! text-only backends), [`SpeechSink::deliver`] makes it heard. [`Recording`]
//! wraps any sink and writes the rendered audio to a WAV directory before it
//! is played, so a recording exists even if playback stalls.
//!
//! # Invariants
//! - A sink is `Send` (built at startup, then moved into the `speech`
//!   thread) and is only ever used from one thread at a time (`&mut self`).
//! - Only a broken synthesiser makes `render` fail; a missing sound card or
//!   an unwritable record directory is logged and the utterance goes on.

use std::io::Write;
use std::path::PathBuf;

use super::alsa::AudioOutput;
use super::espeak::Espeak;
use super::recording::WavRecorder;
use super::{Pcm, SpeechError, SpeechSpec, Utterance};

/// The result of [`SpeechSink::render`].
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Rendered {
    /// The synthesised audio; `None` for text-only sinks.
    pub audio: Option<Pcm>,
    /// Where the audio was recorded, if a [`Recording`] wrapper wrote it.
    pub wav: Option<PathBuf>,
}

/// How an utterance reached the user.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// The audio was played to the end on the sound device.
    Played,
    /// The audio was synthesised but no device could play it (warned once).
    NoAudioOutput,
    /// A text-only backend wrote the text (log or stdout).
    Text,
}

impl Delivery {
    /// Stable name: played, no-audio-output, text.
    pub fn as_str(self) -> &'static str {
        match self {
            Delivery::Played => "played",
            Delivery::NoAudioOutput => "no-audio-output",
            Delivery::Text => "text",
        }
    }
}

/// Something that can say an [`Utterance`].
pub trait SpeechSink: Send {
    /// The backend's name, for logs.
    fn name(&self) -> &str;

    /// Synthesise the utterance.
    fn render(&mut self, utterance: &Utterance) -> Result<Rendered, SpeechError>;

    /// Make the rendered utterance heard (blocking until it has been).
    fn deliver(
        &mut self,
        utterance: &Utterance,
        rendered: &Rendered,
    ) -> Result<Delivery, SpeechError>;

    /// Speak the next utterances at this rate and volume (the wearer's
    /// buttons). A backend without a voice ignores it.
    fn set_prosody(&mut self, _prosody: Prosody) -> Result<(), SpeechError> {
        Ok(())
    }
}

/// How fast and how loud: what the wearer changes at run time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Prosody {
    /// Words per minute.
    pub rate: u32,
    /// espeak-ng amplitude (100 normal).
    pub volume: u32,
}

impl<S: SpeechSink + ?Sized> SpeechSink for Box<S> {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn render(&mut self, utterance: &Utterance) -> Result<Rendered, SpeechError> {
        (**self).render(utterance)
    }
    fn deliver(
        &mut self,
        utterance: &Utterance,
        rendered: &Rendered,
    ) -> Result<Delivery, SpeechError> {
        (**self).deliver(utterance, rendered)
    }
    fn set_prosody(&mut self, prosody: Prosody) -> Result<(), SpeechError> {
        (**self).set_prosody(prosody)
    }
}

/// One row of the backend table.
#[derive(Debug)]
pub struct Backend {
    /// The value of `speech.backend`.
    pub name: &'static str,
    /// One line for `--help` and errors.
    pub description: &'static str,
    open: fn(&SpeechSpec) -> Result<Box<dyn SpeechSink>, SpeechError>,
}

impl Backend {
    /// Build this backend for `spec` (without the recording wrapper).
    pub fn open(&self, spec: &SpeechSpec) -> Result<Box<dyn SpeechSink>, SpeechError> {
        (self.open)(spec)
    }
}

/// Every backend, the default first.
pub const BACKENDS: &[Backend] = &[
    Backend {
        name: "espeak",
        description: "synthesise with libespeak-ng and play through ALSA (the default)",
        open: |spec| Ok(Box::new(EspeakSink::open(spec)?)),
    },
    Backend {
        name: "log",
        description: "log each utterance's text at info level; no audio (headless runs)",
        open: |_| Ok(Box::new(LogSink)),
    },
    Backend {
        name: "print",
        description: "print each utterance's text on stdout; no audio (tests, pipes)",
        open: |_| Ok(Box::new(PrintSink)),
    },
];

/// The backend called `name`, if any.
pub fn find_backend(name: &str) -> Option<&'static Backend> {
    BACKENDS.iter().find(|b| b.name == name)
}

/// Build the sink `spec` asks for, wrapped in [`Recording`] if
/// `spec.record_dir` is set. Fails fast at startup on a missing library,
/// a voice that is unknown and whose language's default voice is unknown
/// too, or an unusable record directory.
pub fn open_sink(spec: &SpeechSpec) -> Result<Box<dyn SpeechSink>, SpeechError> {
    let backend = find_backend(spec.backend).ok_or_else(|| SpeechError::UnknownBackend {
        name: spec.backend.to_owned(),
        known: BACKENDS
            .iter()
            .map(|b| b.name)
            .collect::<Vec<_>>()
            .join(", "),
    })?;
    let sink = backend.open(spec)?;
    match &spec.record_dir {
        Some(dir) => Ok(Box::new(Recording::new(sink, WavRecorder::create(dir)?))),
        None => Ok(sink),
    }
}

/// espeak-ng synthesis and ALSA playback: the default backend.
#[derive(Debug)]
pub struct EspeakSink {
    espeak: Espeak,
    output: AudioOutput,
}

impl EspeakSink {
    /// Open espeak-ng with `spec.voice`, or, if that voice is not
    /// installed, the language's default voice (with a warning); the audio
    /// device is opened per utterance.
    pub fn open(spec: &SpeechSpec) -> Result<Self, SpeechError> {
        let espeak = Espeak::open_with_fallback(&spec.voice, spec.language.default_voice())?;
        tracing::info!(
            version = espeak.version(),
            voice = %espeak.settings().voice,
            language = %spec.language,
            rate = spec.voice.rate,
            device = %spec.audio_device,
            "espeak-ng ready"
        );
        Ok(EspeakSink {
            espeak,
            output: AudioOutput::new(&spec.audio_device),
        })
    }

    /// The engine, e.g. to change the voice at run time.
    pub fn espeak(&mut self) -> &mut Espeak {
        &mut self.espeak
    }
}

impl SpeechSink for EspeakSink {
    fn name(&self) -> &str {
        "espeak"
    }

    fn render(&mut self, utterance: &Utterance) -> Result<Rendered, SpeechError> {
        Ok(Rendered {
            audio: Some(self.espeak.synthesize(&utterance.text)?),
            wav: None,
        })
    }

    fn deliver(
        &mut self,
        utterance: &Utterance,
        rendered: &Rendered,
    ) -> Result<Delivery, SpeechError> {
        let Some(pcm) = &rendered.audio else {
            return Ok(Delivery::NoAudioOutput);
        };
        tracing::debug!(text = %utterance.text, "speaking");
        Ok(if self.output.play(pcm) {
            Delivery::Played
        } else {
            Delivery::NoAudioOutput
        })
    }

    fn set_prosody(&mut self, prosody: Prosody) -> Result<(), SpeechError> {
        self.espeak.set_rate(prosody.rate)?;
        self.espeak.set_volume(prosody.volume)
    }
}

/// Logs the text (`info`, target `roomsense::speech`); no audio.
#[derive(Debug, Clone, Copy, Default)]
pub struct LogSink;

impl SpeechSink for LogSink {
    fn name(&self) -> &str {
        "log"
    }

    fn render(&mut self, _: &Utterance) -> Result<Rendered, SpeechError> {
        Ok(Rendered::default())
    }

    fn deliver(&mut self, u: &Utterance, _: &Rendered) -> Result<Delivery, SpeechError> {
        tracing::info!(kind = %u.kind, place = ?u.place, frame = ?u.frame, text = %u.text, "say");
        Ok(Delivery::Text)
    }
}

/// Prints the text on stdout, one line per utterance; no audio.
#[derive(Debug, Clone, Copy, Default)]
pub struct PrintSink;

impl SpeechSink for PrintSink {
    fn name(&self) -> &str {
        "print"
    }

    fn render(&mut self, _: &Utterance) -> Result<Rendered, SpeechError> {
        Ok(Rendered::default())
    }

    fn deliver(&mut self, u: &Utterance, _: &Rendered) -> Result<Delivery, SpeechError> {
        let mut out = std::io::stdout().lock();
        writeln!(out, "{}", u.text)
            .and_then(|()| out.flush())
            .map_err(|e| SpeechError::Print(e.into()))?;
        Ok(Delivery::Text)
    }
}

/// Wraps a sink: also writes each rendered announcement to a WAV directory.
#[derive(Debug)]
pub struct Recording<S> {
    inner: S,
    recorder: WavRecorder,
    name: String,
}

impl<S: SpeechSink> Recording<S> {
    pub fn new(inner: S, recorder: WavRecorder) -> Self {
        let name = format!("{}+record", inner.name());
        Recording {
            inner,
            recorder,
            name,
        }
    }
}

impl<S: SpeechSink> SpeechSink for Recording<S> {
    fn name(&self) -> &str {
        &self.name
    }

    fn render(&mut self, utterance: &Utterance) -> Result<Rendered, SpeechError> {
        let mut rendered = self.inner.render(utterance)?;
        if let Some(pcm) = &rendered.audio {
            match self.recorder.record(utterance, pcm) {
                Ok(path) => rendered.wav = Some(path),
                // A full disk must not silence the user: say it anyway.
                Err(e) => {
                    tracing::warn!(cause = %e, "cannot record the announcement; saying it anyway")
                }
            }
        }
        Ok(rendered)
    }

    fn deliver(
        &mut self,
        utterance: &Utterance,
        rendered: &Rendered,
    ) -> Result<Delivery, SpeechError> {
        self.inner.deliver(utterance, rendered)
    }

    fn set_prosody(&mut self, prosody: Prosody) -> Result<(), SpeechError> {
        self.inner.set_prosody(prosody)
    }
}

impl std::fmt::Debug for dyn SpeechSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SpeechSink({})", self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::speech::{SpeechOptions, UtteranceKind};

    /// Renders a fixed tone, delivers nothing.
    struct Tone;

    impl SpeechSink for Tone {
        fn name(&self) -> &str {
            "tone"
        }
        fn render(&mut self, _: &Utterance) -> Result<Rendered, SpeechError> {
            Ok(Rendered {
                audio: Some(Pcm {
                    sample_rate: 8000,
                    samples: vec![1, 2, 3],
                }),
                wav: None,
            })
        }
        fn deliver(&mut self, _: &Utterance, _: &Rendered) -> Result<Delivery, SpeechError> {
            Ok(Delivery::NoAudioOutput)
        }
    }

    #[test]
    fn table_has_the_documented_backends_default_first() {
        let names: Vec<_> = BACKENDS.iter().map(|b| b.name).collect();
        assert_eq!(names, ["espeak", "log", "print"]);
        assert_eq!(SpeechOptions::default().backend, BACKENDS[0].name);
        assert!(find_backend("festival").is_none());
    }

    #[test]
    fn text_backends_deliver_text() {
        let u = Utterance::new(UtteranceKind::Unsure, "I am not sure where you are");
        for name in ["log", "print"] {
            let spec = SpeechOptions {
                backend: name.into(),
                ..SpeechOptions::default()
            }
            .validate()
            .unwrap();
            let mut sink = open_sink(&spec).unwrap();
            assert_eq!(sink.name(), name);
            let r = sink.render(&u).unwrap();
            assert_eq!(r, Rendered::default());
            assert_eq!(sink.deliver(&u, &r).unwrap(), Delivery::Text);
        }
    }

    #[test]
    fn recording_wrapper_writes_the_rendered_audio() {
        let dir = tempfile::tempdir().unwrap();
        let mut sink = Recording::new(Tone, WavRecorder::create(dir.path()).unwrap());
        assert_eq!(sink.name(), "tone+record");
        let u = Utterance::new(UtteranceKind::Place, "You are in the hall")
            .with_place("hall")
            .with_frame(Some(42));
        let r = sink.render(&u).unwrap();
        let wav = r.wav.clone().unwrap();
        assert!(
            wav.ends_with("000000_frame000042_hall.wav"),
            "{}",
            wav.display()
        );
        assert_eq!(
            crate::speech::read_wav(&wav).unwrap().samples,
            vec![1, 2, 3]
        );
        assert_eq!(sink.deliver(&u, &r).unwrap(), Delivery::NoAudioOutput);
    }

    #[test]
    fn recording_failure_does_not_silence() {
        let dir = tempfile::tempdir().unwrap();
        let rec = WavRecorder::create(&dir.path().join("gone")).unwrap();
        std::fs::remove_dir(dir.path().join("gone")).unwrap();
        let mut sink = Recording::new(Tone, rec);
        let u = Utterance::new(UtteranceKind::CameraBack, "Camera back");
        let r = sink.render(&u).unwrap();
        assert!(r.audio.is_some());
        assert_eq!(r.wav, None);
    }

    #[test]
    fn text_backend_with_record_dir_records_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let spec = SpeechOptions {
            backend: "log".into(),
            record_dir: Some(dir.path().join("rec")),
            ..SpeechOptions::default()
        }
        .validate()
        .unwrap();
        let mut sink = open_sink(&spec).unwrap();
        assert_eq!(sink.name(), "log+record");
        let u = Utterance::new(UtteranceKind::CameraLost, "Camera lost");
        let r = sink.render(&u).unwrap();
        assert_eq!(r.wav, None);
        assert_eq!(
            std::fs::read_dir(dir.path().join("rec")).unwrap().count(),
            0
        );
    }
}
