//! The `[speech]` config section: [`SpeechOptions`] as serde reads it, and
//! [`SpeechSpec`], the validated form the speech stage trusts.
//!
//! Validation is pure (no library is loaded, no file is touched): a voice
//! name is checked against the installed voices only when the `espeak`
//! backend opens, because only libespeak-ng knows them; one that is not
//! installed then falls back to the language's default voice.
//!
//! `language` picks a table of [`super::language`]; each `*_template` key,
//! when set, replaces that table's sentence. The sentences are parsed here
//! into [`Templates`] (see [`super::wording`]). Each template accepts
//! only its own placeholders, and the place and floor templates must use
//! theirs, so a typo is a config error rather than an announcement that
//! says "{plac}" to a blind user.

use std::path::PathBuf;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::espeak::VoiceSettings;
use super::language::Language;
use super::sink::{BACKENDS, find_backend};
use super::wording::{Templates, for_each_sentence};
use crate::options::InvalidValue;

/// espeak-ng's speaking-rate limits in words per minute (`espeakRATE_MINIMUM`
/// and `espeakRATE_MAXIMUM` in `speak_lib.h`).
pub const RATE_RANGE: std::ops::RangeInclusive<i64> = 80..=450;
/// Amplitude: espeak-ng documents 0-200, 100 being normal. 0 is silence, which
/// for this user is a broken device, not a setting: use `backend = "log"`.
pub const VOLUME_RANGE: std::ops::RangeInclusive<i64> = 1..=200;
/// Base pitch, espeak-ng's 0-100 scale, 50 being normal.
pub const PITCH_RANGE: std::ops::RangeInclusive<i64> = 0..=100;
/// How old an utterance may be when its turn comes, in milliseconds. Below
/// 100 ms nearly everything would be dropped; above a minute the answer
/// describes a room the user has long left.
pub const MAX_AGE_MS_RANGE: std::ops::RangeInclusive<i64> = 100..=60_000;

/// The `[speech]` section as written in the config file. Every key is
/// optional; [`Default`] holds the documented defaults.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SpeechOptions {
    /// Output backend, a name from [`BACKENDS`]. Default `"espeak"`: the
    /// device exists to talk.
    pub backend: String,
    /// The language of every sentence and of the names derived from
    /// labels, a code from [`Language::ALL`]: "en", "es", "de" or "fr".
    /// Default `"en"`.
    pub language: String,
    /// espeak-ng voice or language name (`espeak-ng --voices`, Language
    /// column). Default: the language's own voice ([`Language::default_voice`]:
    /// "en", "es", "de", "fr"). A voice that is not installed falls back to
    /// that one with a warning.
    pub voice: Option<String>,
    /// Words per minute, 80-450. Default 160: the value chosen on the design
    /// card, a little slower than espeak-ng's own 175 (`espeakRATE_NORMAL`)
    /// for a first-time listener. Experienced screen-reader users often
    /// prefer 250 and more: raise it.
    pub rate: i64,
    /// Amplitude, 1-200. Default 100: espeak-ng's normal; above ~150 espeak-ng
    /// compresses and may distort.
    pub volume: i64,
    /// Base pitch, 0-100. Default 50: espeak-ng's normal.
    pub pitch: i64,
    /// ALSA PCM name. Default `"default"`: whatever the system routes to
    /// (dmix, PipeWire or PulseAudio). Prefer `plughw:CARD` over `hw:CARD`,
    /// which may refuse espeak-ng's 22050 Hz mono. `"null"` discards the
    /// sound (synthesise and record only).
    pub audio_device: String,
    /// Also write each announcement as a WAV file here. Default: none.
    pub record_dir: Option<PathBuf>,
    /// Drop an utterance older than this when its turn comes, in ms. Default
    /// 3000: walking speed is ~1.4 m/s, so after 3 s the user may be in the
    /// next room and an old answer misleads more than silence.
    pub max_age_ms: i64,
    // The sentences: each key overrides the language's sentence (see
    // `Language::sentences`; `config/roomsense.toml` lists the English ones).
    /// Override of what to say for a recognised place; must contain `{place}`.
    pub template: Option<String>,
    /// What to say when only the floor is known; must contain `{floor}`,
    /// which in German and French carries its preposition ("auf Etage 10").
    pub floor_template: Option<String>,
    /// What to say when only the kind of area is known (the place could be
    /// one of several alike hallways); must contain `{area}`, which is
    /// spoken with its article ("a hallway", "an elevator").
    pub area_template: Option<String>,
    /// What to say when nothing is confident.
    pub unsure_template: Option<String>,
    /// What to say when the camera stops delivering frames: says why the
    /// device went quiet.
    pub camera_lost_template: Option<String>,
    /// What to say when frames come back.
    pub camera_back_template: Option<String>,
    /// What to say, once at start and on "where am I?", while the site is
    /// missing or broken and the daemon waits for one.
    pub no_site_template: Option<String>,
    /// What to say instead while the site is there but another program (an
    /// enrolment, a retraining) is changing it.
    pub site_busy_template: Option<String>,
    /// The start cue, once recognition runs.
    pub started_template: Option<String>,
    /// Said after a button raised the volume.
    pub louder_template: Option<String>,
    /// Said after a button lowered the volume.
    pub quieter_template: Option<String>,
    /// Said after a button raised the rate.
    pub faster_template: Option<String>,
    /// Said after a button lowered the rate.
    pub slower_template: Option<String>,
    /// Said instead of `louder_template` at the maximum volume.
    pub loudest_template: Option<String>,
    /// Said instead of `quieter_template` at the minimum volume.
    pub quietest_template: Option<String>,
    /// Said instead of `faster_template` at the maximum rate.
    pub fastest_template: Option<String>,
    /// Said instead of `slower_template` at the minimum rate.
    pub slowest_template: Option<String>,
    /// Said when announcements are paused.
    pub paused_template: Option<String>,
    /// Said when announcements are switched on again.
    pub resumed_template: Option<String>,
    /// Said at start when the camera cannot be opened.
    pub no_camera_template: Option<String>,
    /// Said when a site exists but cannot be loaded.
    pub site_broken_template: Option<String>,
    /// Part of the spoken status: the camera delivers frames.
    pub camera_working_template: Option<String>,
    /// Part of the spoken status; must contain `{count}`.
    pub places_count_template: Option<String>,
    /// Said instead of `places_count_template` when one place is enrolled.
    pub one_place_template: Option<String>,
}

impl Default for SpeechOptions {
    fn default() -> Self {
        SpeechOptions {
            backend: "espeak".into(),
            language: "en".into(),
            voice: None,
            rate: 160,
            volume: 100,
            pitch: 50,
            audio_device: "default".into(),
            record_dir: None,
            max_age_ms: 3000,
            template: None,
            floor_template: None,
            area_template: None,
            unsure_template: None,
            camera_lost_template: None,
            camera_back_template: None,
            no_site_template: None,
            site_busy_template: None,
            started_template: None,
            louder_template: None,
            quieter_template: None,
            faster_template: None,
            slower_template: None,
            loudest_template: None,
            quietest_template: None,
            fastest_template: None,
            slowest_template: None,
            paused_template: None,
            resumed_template: None,
            no_camera_template: None,
            site_broken_template: None,
            camera_working_template: None,
            places_count_template: None,
            one_place_template: None,
        }
    }
}

/// The validated `[speech]` section.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SpeechSpec {
    /// A name from [`BACKENDS`].
    pub backend: &'static str,
    /// Voice, rate, volume and pitch for espeak-ng.
    pub voice: VoiceSettings,
    /// ALSA PCM name, free of NUL bytes.
    pub audio_device: String,
    /// Where to record WAV files, if anywhere.
    pub record_dir: Option<PathBuf>,
    /// Older utterances are dropped when their turn comes.
    pub max_age: Duration,
    /// The language of the messages; its default voice is the fallback
    /// for a voice that is not installed.
    pub language: Language,
    /// The messages, parsed.
    pub templates: Templates,
}

impl Default for SpeechSpec {
    fn default() -> Self {
        // The defaults are tested to be valid (`defaults_are_valid`); a
        // failure here is a bug in this file, so fall back to text output
        // rather than panic.
        match SpeechOptions::default().validate() {
            Ok(spec) => spec,
            Err(_) => SpeechSpec {
                backend: "log",
                voice: VoiceSettings::default(),
                audio_device: "default".into(),
                record_dir: None,
                max_age: Duration::from_secs(3),
                language: Language::En,
                templates: Templates::fallback(),
            },
        }
    }
}

impl SpeechOptions {
    /// Check every key; errors name the key relative to `[speech]`.
    pub fn validate(&self) -> Result<SpeechSpec, InvalidValue> {
        let backend = match find_backend(&self.backend) {
            Some(b) => b.name,
            None => {
                let known: Vec<_> = BACKENDS.iter().map(|b| format!("{:?}", b.name)).collect();
                return Err(InvalidValue::new(
                    "backend",
                    format!(
                        "is {:?}; known backends: {}",
                        self.backend,
                        known.join(", ")
                    ),
                ));
            }
        };
        let Some(language) = Language::from_code(&self.language) else {
            let shipped: Vec<_> = Language::ALL
                .iter()
                .map(|l| format!("{:?}", l.code()))
                .collect();
            return Err(InvalidValue::new(
                "language",
                format!(
                    "is {:?}; shipped languages: {}",
                    self.language,
                    shipped.join(", ")
                ),
            ));
        };
        let given_voice = self.voice.as_deref();
        let voice = given_voice.unwrap_or(language.default_voice()).trim();
        if voice.is_empty() {
            return Err(InvalidValue::new(
                "voice",
                "is empty; use an espeak-ng voice such as \"en\", \"en-us\" or \"es\" (`espeak-ng --voices` lists them)",
            ));
        }
        if voice.contains('\0') {
            return Err(InvalidValue::new(
                "voice",
                format!("is {:?}, which contains a NUL byte", voice),
            ));
        }
        let rate = in_range("rate", self.rate, &RATE_RANGE, "words per minute")?;
        let volume = in_range(
            "volume",
            self.volume,
            &VOLUME_RANGE,
            "(espeak-ng amplitude)",
        )?;
        let pitch = in_range("pitch", self.pitch, &PITCH_RANGE, "(espeak-ng base pitch)")?;
        let max_age_ms = in_range("max_age_ms", self.max_age_ms, &MAX_AGE_MS_RANGE, "ms")?;
        if self.audio_device.is_empty() {
            return Err(InvalidValue::new(
                "audio_device",
                "is empty; use \"default\" or an ALSA PCM name from `aplay -L`",
            ));
        }
        if self.audio_device.contains('\0') {
            return Err(InvalidValue::new(
                "audio_device",
                format!("is {:?}, which contains a NUL byte", self.audio_device),
            ));
        }
        if let Some(dir) = &self.record_dir
            && dir.as_os_str().is_empty()
        {
            return Err(InvalidValue::new(
                "record_dir",
                "is empty; remove the key to record nothing",
            ));
        }
        let templates = Templates::new(language, |key| self.sentence_override(key))?;
        Ok(SpeechSpec {
            backend,
            voice: VoiceSettings {
                voice: voice.to_owned(),
                rate,
                volume,
                pitch,
            },
            audio_device: self.audio_device.clone(),
            record_dir: self.record_dir.clone(),
            max_age: Duration::from_millis(u64::from(max_age_ms)),
            language,
            templates,
        })
    }
}

impl SpeechOptions {
    /// The `*_template` override called `key`, if set.
    fn sentence_override(&self, key: &str) -> Option<&str> {
        macro_rules! lookup {
            ($($field:ident: $key:ident, [$($ph:expr),*];)*) => {{
                $(if key == stringify!($key) {
                    return self.$key.as_deref();
                })*
                None
            }};
        }
        for_each_sentence!(lookup)
    }
}

fn in_range(
    key: &str,
    value: i64,
    range: &std::ops::RangeInclusive<i64>,
    unit: &str,
) -> Result<u32, InvalidValue> {
    if range.contains(&value) {
        // The ranges above lie within u32; `try_from` cannot fail for them.
        if let Ok(v) = u32::try_from(value) {
            return Ok(v);
        }
    }
    Err(InvalidValue::new(
        key,
        format!(
            "is {value}, outside the allowed {}..={} {unit}",
            range.start(),
            range.end()
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn options(toml_text: &str) -> SpeechOptions {
        toml::from_str(toml_text).unwrap()
    }

    /// Validate `toml_text`; `expected` is `Ok(())` or the error's Display.
    fn check(toml_text: &str, expected: Result<(), &str>) {
        let got = options(toml_text)
            .validate()
            .map(|_| ())
            .map_err(|e| e.to_string());
        match (&got, expected) {
            (Ok(()), Ok(())) => {}
            (Err(msg), Err(want)) => assert!(msg.contains(want), "{msg:?} lacks {want:?}"),
            _ => panic!("{toml_text:?}: got {got:?}, expected {expected:?}"),
        }
    }

    #[test]
    fn defaults_are_valid() {
        let spec = SpeechOptions::default().validate().unwrap();
        assert_eq!(spec.backend, "espeak");
        assert_eq!(spec.voice.voice, "en");
        assert_eq!(spec.voice.rate, 160);
        assert_eq!(spec.voice.volume, 100);
        assert_eq!(spec.voice.pitch, 50);
        assert_eq!(spec.audio_device, "default");
        assert_eq!(spec.max_age, Duration::from_secs(3));
        assert_eq!(spec.record_dir, None);
        assert_eq!(SpeechSpec::default(), spec);
        assert_eq!(options(""), SpeechOptions::default());
    }

    #[test]
    fn ranges_name_key_value_and_range() {
        check(
            "rate = 79",
            Err("`rate` is 79, outside the allowed 80..=450 words per minute"),
        );
        check("rate = 451", Err("`rate` is 451"));
        check("rate = 80", Ok(()));
        check("rate = 450", Ok(()));
        check(
            "volume = 0",
            Err("`volume` is 0, outside the allowed 1..=200"),
        );
        check("volume = 201", Err("`volume` is 201"));
        check(
            "pitch = -1",
            Err("`pitch` is -1, outside the allowed 0..=100"),
        );
        check("pitch = 100", Ok(()));
        check(
            "max_age_ms = 50",
            Err("`max_age_ms` is 50, outside the allowed 100..=60000 ms"),
        );
    }

    #[test]
    fn names_are_checked() {
        check(
            "backend = \"festival\"",
            Err("`backend` is \"festival\"; known backends: \"espeak\", \"log\", \"print\""),
        );
        check("backend = \"log\"", Ok(()));
        check("voice = \"\"", Err("`voice` is empty"));
        check("voice = \"es\"", Ok(()));
        check("audio_device = \"\"", Err("`audio_device` is empty"));
        check("record_dir = \"\"", Err("`record_dir` is empty"));
        check("record_dir = \"/var/lib/roomsense/utterances\"", Ok(()));
    }

    #[test]
    fn language_selects_the_sentences_and_the_voice() {
        let spec = options("language = \"de\"").validate().unwrap();
        assert_eq!(spec.language, Language::De);
        assert_eq!(spec.voice.voice, "de");
        assert_eq!(
            spec.templates.unsure(None).text,
            "Ich weiß nicht genau, wo Sie sind"
        );
        let spec = options("language = \"fr\"\nvoice = \"fr-be\"")
            .validate()
            .unwrap();
        assert_eq!(spec.voice.voice, "fr-be");
        assert_eq!(spec.templates.camera_lost().text, "Caméra perdue");
        for lang in Language::ALL {
            let text = format!("language = {:?}", lang.code());
            let spec = options(&text).validate().unwrap();
            assert_eq!(spec.voice.voice, lang.default_voice());
            assert_eq!(spec.templates.language, lang);
        }
        check(
            "language = \"it\"",
            Err("`language` is \"it\"; shipped languages: \"en\", \"es\", \"de\", \"fr\""),
        );
        check("language = \"EN\"", Err("`language` is \"EN\""));
        check("language = \"es\"\nvoice = \" \"", Err("`voice` is empty"));
    }

    #[test]
    fn overrides_replace_the_language_sentence() {
        // An old English config keeps working, in any language.
        let spec = options("template = \"You are in {place}\"\nlanguage = \"es\"")
            .validate()
            .unwrap();
        assert_eq!(spec.templates.place("x", None).text, "You are in x");
        assert_eq!(
            spec.templates.floor("la planta 2", None).text,
            "Estás en la planta 2"
        );
        let spec = options("louder_template = \"More\"\nplaces_count_template = \"{count} rooms\"")
            .validate()
            .unwrap();
        assert_eq!(spec.templates.louder().text, "More");
        assert_eq!(spec.templates.places_count(4).text, "4 rooms");
        assert_eq!(spec.templates.places_count(1).text, "1 place enrolled");
        check(
            "places_count_template = \"{place} rooms\"",
            Err(
                "`places_count_template` is \"{place} rooms\": placeholder {place} is not available here; allowed: {count}",
            ),
        );
        check(
            "one_place_template = \"{count} room\"",
            Err("placeholder {count} is not available here; this message takes no placeholders"),
        );
        check(
            "started_template = \"\"",
            Err("`started_template` is \"\": it is empty"),
        );
        // Every override key exists and is checked.
        for key in Templates::keys() {
            check(&format!("{key} = \"  \""), Err(&format!("`{key}` is")));
        }
    }

    #[test]
    fn unknown_keys_are_errors() {
        let err = toml::from_str::<SpeechOptions>("speed = 200").unwrap_err();
        assert!(err.to_string().contains("unknown field `speed`"), "{err}");
    }

    #[test]
    fn templates_are_checked() {
        check("template = \"Here: {place}\"", Ok(()));
        check(
            "template = \"You are in {plac}\"",
            Err(
                "`template` is \"You are in {plac}\": unknown placeholder {plac}; allowed: {place}",
            ),
        );
        check(
            "template = \"You are somewhere\"",
            Err("it must contain {place}"),
        );
        check(
            "template = \"{place} on {floor}\"",
            Err("placeholder {floor} is not available here"),
        );
        check("template = \"You are in {place\"", Err("is never closed"));
        check("template = \"You are in place}\"", Err("unmatched `}`"));
        check("template = \"   \"", Err("it is empty"));
        check("floor_template = \"Floor {floor}\"", Ok(()));
        check(
            "floor_template = \"Floor\"",
            Err("`floor_template` is \"Floor\": it must contain {floor}"),
        );
        check(
            "unsure_template = \"No idea about {place}\"",
            Err(
                "`unsure_template` is \"No idea about {place}\": placeholder {place} is not available here; this message takes no placeholders",
            ),
        );
        check(
            "camera_lost_template = \"\"",
            Err("`camera_lost_template` is \"\": it is empty"),
        );
    }
}
