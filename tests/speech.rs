//! The speech boundary with the real libraries: libespeak-ng synthesis, ALSA
//! playback (or its absence), WAV files, and the speech thread end to end.
//!
//! These tests synthesise for real. Without espeak-ng they fail, naming the
//! package (`apt-get install espeak-ng`); they never pass silently. ALSA's
//! library (libasound2) must be installed too, a sound card need not be.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Write;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError, mpsc};
use std::time::{Duration, Instant};

use roomsense::speech::{
    AlsaOutput, AudioOutput, Delivery, Espeak, Pcm, Speaker, SpeechError, SpeechOptions,
    SpeechOutcome, Utterance, UtteranceKind, VoiceSettings, WavRecorder, open_sink, read_wav,
};

const KITCHEN: &str = "You are in the kitchen";

/// espeak-ng's state is process-global: one `Espeak` at a time, so the tests
/// that open one take turns.
fn engine_turn() -> MutexGuard<'static, ()> {
    static TURN: Mutex<()> = Mutex::new(());
    TURN.lock().unwrap_or_else(PoisonError::into_inner)
}

fn settings(voice: &str, rate: u32) -> VoiceSettings {
    VoiceSettings {
        voice: voice.into(),
        rate,
        ..VoiceSettings::default()
    }
}

/// Open espeak-ng or fail the test with the install hint.
fn espeak(settings: &VoiceSettings) -> Espeak {
    Espeak::open(settings).unwrap_or_else(|e| {
        panic!("{e}\nthese tests synthesise for real: apt-get install espeak-ng")
    })
}

fn say(espeak: &mut Espeak, text: &str) -> Pcm {
    espeak.synthesize(text).unwrap()
}

#[test]
fn the_kitchen_sentence_is_plausible_speech_and_its_wav_round_trips() {
    let _turn = engine_turn();
    let opened = Instant::now();
    let mut e = espeak(&VoiceSettings::default());
    let open_time = opened.elapsed();
    assert_eq!(e.sample_rate(), 22050);
    let first = Instant::now();
    say(&mut e, KITCHEN);
    let first_time = first.elapsed();
    let runs = 5;
    let start = Instant::now();
    let mut pcm = None;
    for _ in 0..runs {
        pcm = Some(say(&mut e, KITCHEN));
    }
    let per_run = start.elapsed() / runs;
    let pcm = pcm.unwrap();
    let seconds = pcm.duration().as_secs_f64();
    let rtf = per_run.as_secs_f64() / seconds;
    eprintln!(
        "espeak-ng {}: open {open_time:?}, first synthesis {first_time:?}; \
         {KITCHEN:?} -> {seconds:.2} s of audio in {:.2} ms (real-time factor {rtf:.4}), rms {:.0}",
        e.version(),
        per_run.as_secs_f64() * 1e3,
        pcm.rms()
    );
    assert!((0.5..4.0).contains(&seconds), "{seconds} s");
    assert!(pcm.rms() > 500.0, "rms {} is near silence", pcm.rms());
    assert!(rtf < 1.0, "synthesis slower than real time: {rtf}");

    let dir = tempfile::tempdir().unwrap();
    let mut rec = WavRecorder::create(dir.path()).unwrap();
    let u = Utterance::new(UtteranceKind::Place, KITCHEN)
        .with_place("kitchen")
        .with_frame(Some(120));
    let path = rec.record(&u, &pcm).unwrap();
    assert!(path.ends_with("000000_frame000120_kitchen.wav"));
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(bytes.len(), 44 + 2 * pcm.samples.len());
    assert_eq!(&bytes[0..4], b"RIFF");
    assert_eq!(&bytes[8..16], b"WAVEfmt ");
    assert_eq!(read_wav(&path).unwrap(), pcm);
}

#[test]
fn rate_changes_duration_as_expected() {
    let _turn = engine_turn();
    let mut e = espeak(&settings("en", 80));
    let slow = say(&mut e, KITCHEN).duration().as_secs_f64();
    e.set_rate(320).unwrap();
    let fast = say(&mut e, KITCHEN).duration().as_secs_f64();
    let ratio = slow / fast;
    eprintln!("80 wpm: {slow:.2} s, 320 wpm: {fast:.2} s, ratio {ratio:.2} (nominal 4)");
    // Nominally 4; pauses and espeak-ng's speed-up above ~ 300 wpm bend it.
    assert!((2.5..6.0).contains(&ratio), "ratio {ratio}");
}

#[test]
fn voices_change_the_audio_and_keep_the_rate() {
    let _turn = engine_turn();
    let mut e = espeak(&settings("en", 160));
    let en = say(&mut e, KITCHEN);
    e.set_voice("en-us").unwrap();
    let en_us = say(&mut e, KITCHEN);
    e.set_voice("es").unwrap();
    let es = say(&mut e, "Estás en la cocina");
    assert_ne!(en.samples, en_us.samples);
    assert!(es.rms() > 500.0);
    assert_eq!(e.settings().voice, "es");
    // The rate survives the voice change: 320 wpm is much shorter than 80.
    e.set_rate(80).unwrap();
    let es_slow = say(&mut e, "Estás en la cocina").duration();
    e.set_voice("es").unwrap();
    let es_slow_again = say(&mut e, "Estás en la cocina").duration();
    // espeak-ng seeds a random generator per process, so the audio varies
    // by a few samples; the duration must stay within 2 %.
    let drift = es_slow.abs_diff(es_slow_again).as_secs_f64() / es_slow.as_secs_f64();
    assert!(drift < 0.02, "{es_slow:?} vs {es_slow_again:?}");
    e.set_rate(320).unwrap();
    assert!(say(&mut e, "Estás en la cocina").duration() * 2 < es_slow);
}

#[test]
fn volume_changes_loudness() {
    let _turn = engine_turn();
    let mut e = espeak(&VoiceSettings {
        volume: 50,
        ..VoiceSettings::default()
    });
    let quiet = say(&mut e, KITCHEN).rms();
    e.set_volume(150).unwrap();
    let loud = say(&mut e, KITCHEN).rms();
    assert!(
        loud > quiet * 1.8,
        "volume 50: rms {quiet:.0}, volume 150: rms {loud:.0}"
    );
}

#[test]
fn an_unknown_voice_is_a_clear_error() {
    let _turn = engine_turn();
    let err = Espeak::open(&settings("xx-klingon", 160)).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, SpeechError::UnknownVoice { .. }), "{msg}");
    assert!(
        msg.starts_with("unknown espeak-ng voice \"xx-klingon\""),
        "{msg}"
    );
    assert!(
        msg.contains("`espeak-ng --voices` lists the installed voices"),
        "{msg}"
    );
    assert!(!err.retry_helps());

    let mut e = espeak(&VoiceSettings::default());
    let msg = e.set_voice("en-zz").unwrap_err().to_string();
    assert!(
        msg.contains("did you mean") && msg.contains("en-us"),
        "{msg}"
    );
    // The failed change left a working voice behind.
    assert!(say(&mut e, KITCHEN).rms() > 500.0);
    assert!(
        e.voices()
            .iter()
            .any(|v| v.languages.iter().any(|l| l == "es"))
    );
}

#[test]
fn one_engine_at_a_time() {
    let _turn = engine_turn();
    let first = espeak(&VoiceSettings::default());
    let err = Espeak::open(&VoiceSettings::default()).unwrap_err();
    assert!(matches!(err, SpeechError::EngineBusy), "{err}");
    assert!(err.retry_helps());
    drop(first);
    let mut again = espeak(&VoiceSettings::default());
    assert!(say(&mut again, KITCHEN).rms() > 500.0);
}

#[test]
fn odd_texts() {
    let _turn = engine_turn();
    let mut e = espeak(&settings("en", 80));
    assert!(matches!(
        e.synthesize("nul\0byte"),
        Err(SpeechError::InvalidText { .. })
    ));
    assert!(say(&mut e, "").duration() < Duration::from_millis(200));
    // No SSML: markup-looking text is read, not interpreted.
    assert!(say(&mut e, "<speak>kitchen</speak>").duration() > Duration::from_millis(500));
    let long = "kitchen hallway bedroom bathroom ".repeat(40);
    let err = e.synthesize(&long).unwrap_err();
    assert!(
        matches!(
            err,
            SpeechError::TooLong {
                max_seconds: 30,
                ..
            }
        ),
        "{err}"
    );
    // The aborted synthesis left the engine usable.
    assert!(say(&mut e, KITCHEN).rms() > 500.0);
}

/// An `io::Write` into a shared buffer, for capturing log lines.
#[derive(Clone, Default)]
struct Captured(Arc<Mutex<Vec<u8>>>);

impl Write for Captured {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Captured {
    fn text(&self) -> String {
        String::from_utf8_lossy(&self.0.lock().unwrap()).into_owned()
    }
}

/// Run `f` with this thread's log lines (warn and up) captured.
fn capture_warnings(f: impl FnOnce()) -> String {
    let captured = Captured::default();
    let writer = captured.clone();
    let subscriber = tracing_subscriber::fmt()
        .with_max_level(tracing::Level::WARN)
        .with_ansi(false)
        .with_writer(move || writer.clone())
        .finish();
    tracing::subscriber::with_default(subscriber, f);
    captured.text()
}

#[test]
fn no_sound_card_warns_once_and_goes_on() {
    let _turn = engine_turn();
    let spec = SpeechOptions {
        audio_device: "roomsense_no_such_pcm".into(),
        ..SpeechOptions::default()
    }
    .validate()
    .unwrap();
    let mut sink = open_sink(&spec).unwrap_or_else(|e| panic!("{e}\napt-get install espeak-ng"));
    let logs = capture_warnings(|| {
        for _ in 0..3 {
            let u = Utterance::new(UtteranceKind::Place, KITCHEN);
            let rendered = sink.render(&u).unwrap();
            assert!(rendered.audio.as_ref().unwrap().rms() > 500.0);
            assert_eq!(
                sink.deliver(&u, &rendered).unwrap(),
                Delivery::NoAudioOutput
            );
        }
    });
    eprintln!("{logs}");
    assert_eq!(logs.matches("no audio output").count(), 1, "{logs}");
    assert!(logs.contains("WARN"), "{logs}");
    assert!(logs.contains("\"roomsense_no_such_pcm\""), "{logs}");
    assert!(
        logs.contains("announcements are still synthesised and logged"),
        "{logs}"
    );
}

#[test]
fn the_default_device_here_plays_or_fails_to_open_cleanly() {
    // On a machine without a sound card (CI, this container) alsa-lib cannot
    // resolve "default": snd_pcm_open returns -ENOENT. With a card it plays.
    let tone = Pcm {
        sample_rate: 22050,
        samples: vec![0; 2205],
    };
    match AlsaOutput::new("default").unwrap().play(&tone) {
        Ok(()) => eprintln!("\"default\" played"),
        Err(e @ SpeechError::AudioOpen { .. }) => eprintln!("\"default\": {e}"),
        Err(e) => panic!("unexpected error from \"default\": {e}"),
    }
    // Whatever happened, the never-failing wrapper just reports it.
    let mut out = AudioOutput::new("default");
    let _ = out.play(&tone);
    assert_eq!(out.played() + out.failed(), 1);
}

#[test]
fn the_speech_thread_speaks_records_and_reports() {
    let _turn = engine_turn();
    let dir = tempfile::tempdir().unwrap();
    let spec = SpeechOptions {
        // alsa-lib's "null" device exists everywhere and discards the sound:
        // the whole playback path runs without a sound card.
        audio_device: "null".into(),
        record_dir: Some(dir.path().join("utterances")),
        ..SpeechOptions::default()
    }
    .validate()
    .unwrap();
    let sink = open_sink(&spec).unwrap_or_else(|e| panic!("{e}\napt-get install espeak-ng"));
    assert_eq!(sink.name(), "espeak+record");
    let (tx, rx) = mpsc::sync_channel(8);
    let speaker = Speaker::spawn(sink, &spec, move |r| {
        let _ = tx.try_send(r);
    })
    .unwrap();
    let t = Instant::now();
    speaker.say(spec.templates.place("the kitchen", Some(120)));
    assert!(t.elapsed() < Duration::from_millis(20));
    let report = rx.recv_timeout(Duration::from_secs(20)).unwrap();
    assert_eq!(report.utterance.text, KITCHEN);
    let SpeechOutcome::Spoken {
        delivery,
        wav,
        audio,
        synthesis,
        ..
    } = report.outcome
    else {
        panic!("not spoken: {:?}", report.outcome);
    };
    assert_eq!(delivery, Delivery::Played);
    let wav = wav.unwrap();
    assert!(
        wav.ends_with("000000_frame000120_the_kitchen.wav"),
        "{}",
        wav.display()
    );
    let pcm = read_wav(&wav).unwrap();
    assert_eq!(Some(pcm.duration()), audio);
    eprintln!("speech thread: synthesis + recording {synthesis:?} for {audio:?} of audio");

    speaker.say(spec.templates.unsure(Some(130)));
    let report = rx.recv_timeout(Duration::from_secs(20)).unwrap();
    let SpeechOutcome::Spoken { wav, .. } = report.outcome else {
        panic!("not spoken: {:?}", report.outcome);
    };
    assert!(wav.unwrap().ends_with("000001_frame000130_unsure.wav"));
    drop(speaker);
}
