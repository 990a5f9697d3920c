//! The language tables end to end: every sentence of every shipped
//! language, with each known kind of area and each floor word, rendered
//! through the config and spoken by the real espeak-ng with the language's
//! default voice; no English word left in another language; every kind and
//! floor word of the benchmark's labels known; an uninstalled voice falls
//! back to the language's.
//!
//! Synthesising for real: without espeak-ng these tests fail naming the
//! package (`apt-get install espeak-ng`).

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::collections::BTreeSet;
use std::sync::{Mutex, MutexGuard, PoisonError};

use roomsense::speech::language::{KINDS, LEVELS};
use roomsense::speech::{
    Espeak, EspeakSink, Language, SpeechError, SpeechOptions, SpeechSink, Templates, Utterance,
    UtteranceKind, VoiceSettings,
};

/// English words a language genuinely shares with the English table (same
/// spelling, same meaning), so finding them is not a missed translation.
/// Numbers are digits and never words here.
fn shared_with_english(lang: Language) -> &'static [&'static str] {
    match lang {
        Language::En => &[],
        // "zona central"; "sala del piano".
        Language::Es => &["central", "piano"],
        // "Garage" is the German word.
        Language::De => &["garage"],
        // "garage", "salon du piano" are French words.
        Language::Fr => &["garage", "piano"],
    }
}

/// espeak-ng's state is process-global: one `Espeak` at a time.
fn engine_turn() -> MutexGuard<'static, ()> {
    static TURN: Mutex<()> = Mutex::new(());
    TURN.lock().unwrap_or_else(PoisonError::into_inner)
}

fn templates(lang: Language) -> Templates {
    let options = SpeechOptions {
        language: lang.code().into(),
        ..SpeechOptions::default()
    };
    options.validate().unwrap().templates
}

/// Lower-case words of at least three letters.
fn words(text: &str) -> BTreeSet<String> {
    text.split(|c: char| !c.is_alphabetic())
        .filter(|w| w.chars().count() >= 3)
        .map(str::to_lowercase)
        .collect()
}

/// Every text a language's daemon can say, with sample values: each
/// sentence once, the place sentence with a derived name of every known
/// kind on a floor of every level word, the floor sentence with every
/// level word, the area sentence with every known kind and the fallback.
fn every_text(lang: Language) -> Vec<Utterance> {
    let t = templates(lang);
    let l = t.language;
    let mut out = vec![
        t.unsure(None),
        t.camera_lost(),
        t.camera_back(),
        t.no_site(),
        t.site_busy(),
        t.started(),
        t.louder(),
        t.quieter(),
        t.faster(),
        t.slower(),
        t.loudest(),
        t.quietest(),
        t.fastest(),
        t.slowest(),
        t.paused(),
        t.resumed(),
        t.no_camera(),
        t.site_broken(),
        t.camera_working(),
        t.places_count(12),
        t.places_count(1),
    ];
    for (level, _) in LEVELS {
        out.push(t.floor(&l.floor_phrase(&format!("{level}7")), None));
    }
    out.push(t.floor(&l.floor_phrase("xyzzy"), None));
    for ((kind, _), (level, _)) in KINDS.iter().zip(LEVELS.iter().cycle()) {
        out.push(t.place(&l.spoken_name(&format!("{level}10__{kind}")), None));
        out.push(t.area(&l.area_phrase(kind), None));
    }
    out.push(t.area(&l.area_phrase("xyzzy"), None));
    out
}

#[test]
fn every_sentence_of_every_language_is_spoken() {
    let _turn = engine_turn();
    for lang in Language::ALL {
        let settings = VoiceSettings {
            voice: lang.default_voice().into(),
            ..VoiceSettings::default()
        };
        let mut espeak = Espeak::open(&settings).unwrap_or_else(|e| {
            panic!("{e}\nthis test synthesises for real: apt-get install espeak-ng")
        });
        let texts = every_text(lang);
        // The kinds, levels and sentences are all there.
        assert_eq!(texts.len(), 21 + LEVELS.len() + 1 + 2 * KINDS.len() + 1);
        let mut seconds = 0.0;
        for u in &texts {
            assert!(!u.text.contains(['{', '}']), "{lang}: {:?}", u.text);
            let pcm = espeak.synthesize(&u.text).unwrap();
            let d = pcm.duration().as_secs_f64();
            assert!(
                d > 0.2 && pcm.rms() > 300.0,
                "{lang}: {:?} gave {d:.2} s at rms {:.0}",
                u.text,
                pcm.rms()
            );
            seconds += d;
        }
        eprintln!(
            "{lang} ({}): {} sentences, {seconds:.1} s of speech at {} wpm",
            espeak.settings().voice,
            texts.len(),
            espeak.settings().rate
        );
    }
}

#[test]
fn no_english_word_is_left_in_another_language() {
    let english: BTreeSet<String> = every_text(Language::En)
        .iter()
        .flat_map(|u| words(&u.text))
        .collect();
    assert!(english.contains("hallway") && english.contains("enrolled"));
    // The samples are placeholders' values, not words of the table.
    let english: BTreeSet<String> = english.into_iter().filter(|w| w != "xyzzy").collect();
    for lang in [Language::Es, Language::De, Language::Fr] {
        let allowed = shared_with_english(lang);
        let mut found = BTreeSet::new();
        for u in every_text(lang) {
            for w in words(&u.text) {
                if english.contains(&w) && !allowed.contains(&w.as_str()) {
                    found.insert(format!("{w:?} in {:?}", u.text));
                }
            }
        }
        assert!(found.is_empty(), "{lang} says English words: {found:#?}");
    }
}

#[test]
fn the_benchmark_kinds_and_floors_are_all_known() {
    let labels = std::fs::read_to_string(common::data_dir().join("ie-tower/labels.csv")).unwrap();
    let mut rows = labels.lines();
    let header: Vec<&str> = rows.next().unwrap().split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (floor, area) = (column("floor"), column("area"));
    let mut kinds = BTreeSet::new();
    let mut floors = BTreeSet::new();
    for row in rows {
        let cells: Vec<&str> = row.split(',').collect();
        floors.insert(cells[floor].to_owned());
        kinds.insert(cells[area].to_owned());
    }
    assert!(
        kinds.len() > 30 && floors.len() > 20,
        "{kinds:?} {floors:?}"
    );
    for kind in &kinds {
        assert!(KINDS.iter().any(|(k, _)| k == kind), "unknown kind {kind}");
    }
    for f in &floors {
        let word: String = f.chars().take_while(char::is_ascii_alphabetic).collect();
        assert!(LEVELS.iter().any(|(w, _)| *w == word), "unknown floor {f}");
        // The number is kept in every language.
        let number: String = f.chars().filter(char::is_ascii_digit).collect();
        for lang in Language::ALL {
            assert!(lang.floor_phrase(f).ends_with(&format!(" {number}")));
        }
    }
}

#[test]
fn an_uninstalled_voice_falls_back_to_the_language_voice() {
    let _turn = engine_turn();
    let options = SpeechOptions {
        language: "es".into(),
        voice: Some("xx-klingon".into()),
        backend: "espeak".into(),
        audio_device: "null".into(),
        ..SpeechOptions::default()
    };
    let spec = options.validate().unwrap();
    assert_eq!(spec.voice.voice, "xx-klingon");
    let mut sink = EspeakSink::open(&spec).unwrap();
    assert_eq!(sink.espeak().settings().voice, "es");
    assert_eq!(sink.espeak().settings().rate, spec.voice.rate);
    let rendered = sink.render(&spec.templates.started()).unwrap();
    let audio = rendered.audio.unwrap();
    assert!(audio.rms() > 300.0, "rms {}", audio.rms());
    assert_eq!(spec.templates.started().kind, UtteranceKind::Started);
    drop(sink);

    // Only when the fallback is missing too is it an error, naming both.
    let settings = VoiceSettings {
        voice: "xx-klingon".into(),
        ..VoiceSettings::default()
    };
    let err = Espeak::open_with_fallback(&settings, "yy-vulcan").unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, SpeechError::UnknownVoice { .. }), "{msg}");
    assert!(
        msg.contains("\"xx-klingon\"") && msg.contains("fallback voice \"yy-vulcan\""),
        "{msg}"
    );
    // An installed voice is used as configured.
    let settings = VoiceSettings {
        voice: "en-us".into(),
        ..VoiceSettings::default()
    };
    let e = Espeak::open_with_fallback(&settings, "en").unwrap();
    assert_eq!(e.settings().voice, "en-us");
}
