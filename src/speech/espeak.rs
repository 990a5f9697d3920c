//! A safe wrapper around libespeak-ng, loaded at run time with `libloading`.
//!
//! Why not the `tts` crate: on Linux it drives speech-dispatcher (a daemon
//! absent from a sandboxed system service, and a bindgen build needing
//! libclang) and never hands back the audio, which we keep as WAV files.
//! Why run-time loading: the board is cross-built, and a daemon that cannot
//! find libespeak-ng must still start and say so clearly.
//!
//! # Invariants
//! - espeak-ng keeps all its state in C globals and is not thread-safe. The
//!   engine is initialised once per process (on first [`Espeak::open`]) in
//!   `AUDIO_OUTPUT_SYNCHRONOUS` mode, which starts no thread of its own and
//!   runs our synthesis callback on the calling thread, inside `espeak_Synth`.
//! - At most one [`Espeak`] exists at a time (an atomic flag, released on
//!   drop); it is `Send` but not `Sync`, and every method that touches the
//!   engine takes `&mut self`. So exactly one thread, the owner, calls into
//!   espeak-ng at any moment.
//! - The library is never unloaded: it lives in a `static` for the rest of
//!   the process, so the function pointers copied out of it stay valid.
//! - `espeak_Initialize` sets the process's C `LC_CTYPE` locale to a UTF-8
//!   one (espeak-ng needs it for `iswalpha`); nothing in Rust depends on it.
//! - Text is passed as UTF-8 without the SSML flag: a `<` in a place name is
//!   spoken, never interpreted.

use std::ffi::{CStr, CString, c_char, c_int, c_short, c_uint, c_void};
use std::marker::PhantomData;
use std::path::PathBuf;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};

use libloading::Library;

use super::{Pcm, SpeechError};

/// The shared object, by its ABI-versioned name (Debian `libespeak-ng1`).
pub const LIBRARY: &str = "libespeak-ng.so.1";
const PACKAGE: &str = "libespeak-ng1";
const INSTALL: &str = "espeak-ng";

/// Longest announcement we accept, in seconds of audio. An announcement is a
/// sentence; anything near this is a runaway template or place name, and
/// stopping it keeps the speech thread responsive.
pub const MAX_UTTERANCE_SECONDS: u32 = 30;

/// Length of the sound buffers espeak-ng hands to the callback. Only the
/// number of callbacks depends on it; 0 would mean espeak-ng's 60 ms default.
const CALLBACK_BUFFER_MS: c_int = 200;

// speak_lib.h constants (ESPEAK_API_REVISION 12).
const AUDIO_OUTPUT_SYNCHRONOUS: c_int = 2;
const ESPEAK_INITIALIZE_DONT_EXIT: c_int = 0x8000;
const POS_CHARACTER: c_int = 1;
const ESPEAK_CHARS_UTF8: c_uint = 1;
const EE_OK: c_int = 0;
const EE_NOT_FOUND: c_int = 2;
const ESPEAK_RATE: c_int = 1;
const ESPEAK_VOLUME: c_int = 2;
const ESPEAK_PITCH: c_int = 3;
const CALLBACK_CONTINUE: c_int = 0;
const CALLBACK_ABORT: c_int = 1;

/// `espeak_EVENT` from speak_lib.h; only `user_data` is read.
#[repr(C)]
struct EspeakEvent {
    kind: c_int,
    unique_identifier: c_uint,
    text_position: c_int,
    length: c_int,
    audio_position: c_int,
    sample: c_int,
    user_data: *mut c_void,
    id: EventId,
}

#[repr(C)]
union EventId {
    number: c_int,
    name: *const c_char,
    string: [c_char; 8],
}

/// `espeak_VOICE` from speak_lib.h.
#[repr(C)]
struct EspeakVoice {
    name: *const c_char,
    languages: *const c_char,
    identifier: *const c_char,
    gender: u8,
    age: u8,
    variant: u8,
    xx1: u8,
    score: c_int,
    spare: *mut c_void,
}

type SynthCallback = unsafe extern "C" fn(*mut c_short, c_int, *mut EspeakEvent) -> c_int;

/// The functions we use, copied out of the loaded library. Signatures are
/// transcribed from speak_lib.h; enums are `int` in the C ABI.
struct EspeakLib {
    initialize: unsafe extern "C" fn(c_int, c_int, *const c_char, c_int) -> c_int,
    set_synth_callback: unsafe extern "C" fn(Option<SynthCallback>),
    synth: unsafe extern "C" fn(
        *const c_void,
        usize,
        c_uint,
        c_int,
        c_uint,
        c_uint,
        *mut c_uint,
        *mut c_void,
    ) -> c_int,
    set_voice_by_name: unsafe extern "C" fn(*const c_char) -> c_int,
    set_parameter: unsafe extern "C" fn(c_int, c_int, c_int) -> c_int,
    list_voices: unsafe extern "C" fn(*mut EspeakVoice) -> *mut *const EspeakVoice,
    info: unsafe extern "C" fn(*mut *const c_char) -> *const c_char,
    /// Keeps the code mapped; never dropped (it lives in [`ENGINE`]).
    _library: Library,
}

/// The initialised engine: loaded library, sample rate, version, data path.
struct Engine {
    lib: EspeakLib,
    sample_rate: u32,
    version: String,
    data_path: PathBuf,
}

/// Loaded and initialised at most once per process; a failure is remembered
/// and returned again (it will not heal without a package install).
static ENGINE: OnceLock<Result<Engine, SpeechError>> = OnceLock::new();
/// Set while an [`Espeak`] exists.
static IN_USE: AtomicBool = AtomicBool::new(false);

/// Copy a function pointer of type `T` named `name` out of `lib`.
///
/// # Safety
/// `T` must be the function-pointer type matching the C declaration of `name`.
unsafe fn symbol<T: Copy>(lib: &Library, name: &'static str) -> Result<T, SpeechError> {
    // SAFETY: the caller guarantees the type; the pointer stays valid as long
    // as `lib` is loaded, which is forever (see the module invariants).
    let sym = unsafe { lib.get::<T>(name) }.map_err(|e| SpeechError::MissingSymbol {
        library: LIBRARY,
        symbol: name,
        cause: crate::error_line(&e),
    })?;
    Ok(*sym)
}

/// Open `library` and resolve the functions we call. Separate from
/// [`Engine::init`] so a test can name a library that does not exist.
fn load_library(library: &str) -> Result<EspeakLib, SpeechError> {
    // SAFETY: loading runs the library's ELF constructors; libespeak-ng's
    // only set up static tables.
    let lib = unsafe { Library::new(library) }.map_err(|e| SpeechError::LibraryMissing {
        library: LIBRARY,
        package: PACKAGE,
        install: INSTALL,
        cause: crate::error_line(&e),
    })?;
    // SAFETY: each type below is transcribed from speak_lib.h.
    unsafe {
        Ok(EspeakLib {
            initialize: symbol(&lib, "espeak_Initialize")?,
            set_synth_callback: symbol(&lib, "espeak_SetSynthCallback")?,
            synth: symbol(&lib, "espeak_Synth")?,
            set_voice_by_name: symbol(&lib, "espeak_SetVoiceByName")?,
            set_parameter: symbol(&lib, "espeak_SetParameter")?,
            list_voices: symbol(&lib, "espeak_ListVoices")?,
            info: symbol(&lib, "espeak_Info")?,
            _library: lib,
        })
    }
}

impl Engine {
    fn init() -> Result<Engine, SpeechError> {
        let lib = load_library(LIBRARY)?;
        // SAFETY: called once per process (inside `ENGINE.get_or_init`),
        // before any other espeak call. NULL path = the default data
        // directory; DONT_EXIT stops espeak-ng from calling exit() when its
        // data is missing: we check the data ourselves below.
        let rate = unsafe {
            (lib.initialize)(
                AUDIO_OUTPUT_SYNCHRONOUS,
                CALLBACK_BUFFER_MS,
                std::ptr::null(),
                ESPEAK_INITIALIZE_DONT_EXIT,
            )
        };
        // SAFETY: `synth_callback` matches t_espeak_callback and never unwinds.
        unsafe { (lib.set_synth_callback)(Some(synth_callback)) };
        let mut path: *const c_char = std::ptr::null();
        // SAFETY: espeak_Info writes a pointer to its static path buffer and
        // returns a static version string; both outlive the process's use.
        let version = unsafe { c_string((lib.info)(&mut path)) }.unwrap_or_default();
        // SAFETY: as above, `path` is NULL or a static NUL-terminated string.
        let data_path = PathBuf::from(unsafe { c_string(path) }.unwrap_or_default());
        if !data_path.join("phontab").is_file() {
            return Err(SpeechError::DataMissing { path: data_path });
        }
        let sample_rate = u32::try_from(rate)
            .ok()
            .filter(|&r| r > 0)
            .ok_or(SpeechError::InitFailed { code: rate })?;
        Ok(Engine {
            lib,
            sample_rate,
            version,
            data_path,
        })
    }
}

/// Copy a C string.
///
/// # Safety
/// `p` is NULL or points to a NUL-terminated string valid for the call.
unsafe fn c_string(p: *const c_char) -> Option<String> {
    if p.is_null() {
        return None;
    }
    // SAFETY: non-null and NUL-terminated per the caller.
    Some(unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned())
}

/// Where the callback puts the samples of the synthesis in progress.
struct Collector {
    samples: Vec<i16>,
    max_samples: usize,
    too_long: bool,
}

/// espeak-ng's synthesis callback (`t_espeak_callback`).
///
/// Called only from inside `espeak_Synth` on the calling thread (synchronous
/// mode), with `events[0].user_data` the `*mut Collector` that
/// [`Espeak::synthesize`] passed and still exclusively borrows. Never panics
/// (a panic cannot unwind through C).
extern "C" fn synth_callback(
    wav: *mut c_short,
    numsamples: c_int,
    events: *mut EspeakEvent,
) -> c_int {
    if events.is_null() {
        return CALLBACK_ABORT;
    }
    // SAFETY: espeak-ng always passes its event list, whose first entry (a
    // real event or the terminator) carries the user_data of this synthesis.
    let user_data = unsafe { (*events).user_data };
    if user_data.is_null() {
        return CALLBACK_ABORT;
    }
    // SAFETY: user_data is the `&mut Collector` of the running
    // `synthesize`, which does nothing else with it until espeak_Synth returns.
    let collector = unsafe { &mut *user_data.cast::<Collector>() };
    let Ok(n) = usize::try_from(numsamples) else {
        return CALLBACK_CONTINUE;
    };
    if wav.is_null() || n == 0 {
        // NULL = end of synthesis; 0 samples happen mid-stream too.
        return CALLBACK_CONTINUE;
    }
    if collector.samples.len() + n > collector.max_samples {
        collector.too_long = true;
        return CALLBACK_ABORT;
    }
    // SAFETY: espeak-ng guarantees `numsamples` valid samples at `wav` for
    // the duration of the callback.
    let chunk = unsafe { std::slice::from_raw_parts(wav, n) };
    collector.samples.extend_from_slice(chunk);
    CALLBACK_CONTINUE
}

/// Voice parameters, validated by [`SpeechOptions::validate`](super::SpeechOptions::validate).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VoiceSettings {
    /// Voice or language name, e.g. "en", "en-us", "es".
    pub voice: String,
    /// Words per minute, 80-450.
    pub rate: u32,
    /// Amplitude, 0-200 (100 normal).
    pub volume: u32,
    /// Base pitch, 0-100 (50 normal).
    pub pitch: u32,
}

impl Default for VoiceSettings {
    /// The same values as [`SpeechOptions::default`](super::SpeechOptions).
    fn default() -> Self {
        VoiceSettings {
            voice: "en".into(),
            rate: 160,
            volume: 100,
            pitch: 50,
        }
    }
}

/// An installed espeak-ng voice.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Voice {
    /// Display name, e.g. "English (America)".
    pub name: String,
    /// Language names usable as `voice`, most preferred first, e.g. ["en-us"].
    pub languages: Vec<String>,
    /// File within espeak-ng-data/voices, e.g. "gmw/en-US".
    pub identifier: String,
}

/// The one handle on espeak-ng in this process.
pub struct Espeak {
    engine: &'static Engine,
    settings: VoiceSettings,
    /// `Send` but not `Sync`: one owner thread at a time.
    _not_sync: PhantomData<std::cell::Cell<()>>,
}

impl std::fmt::Debug for Espeak {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Espeak")
            .field("version", &self.engine.version)
            .field("data_path", &self.engine.data_path)
            .field("sample_rate", &self.engine.sample_rate)
            .field("settings", &self.settings)
            .finish()
    }
}

impl Espeak {
    /// Load and initialise espeak-ng (once per process) and apply `settings`.
    ///
    /// Errors: the library or its data is missing, another `Espeak` is alive
    /// ([`SpeechError::EngineBusy`]), or the voice is unknown.
    pub fn open(settings: &VoiceSettings) -> Result<Espeak, SpeechError> {
        if IN_USE.swap(true, Ordering::Acquire) {
            return Err(SpeechError::EngineBusy);
        }
        let engine = match ENGINE.get_or_init(Engine::init) {
            Ok(engine) => engine,
            Err(e) => {
                IN_USE.store(false, Ordering::Release);
                return Err(e.clone());
            }
        };
        // From here on, Drop releases IN_USE.
        let mut espeak = Espeak {
            engine,
            settings: settings.clone(),
            _not_sync: PhantomData,
        };
        espeak.set_voice(&settings.voice)?;
        Ok(espeak)
    }

    /// [`Espeak::open`], except that a voice that is not installed falls
    /// back to `fallback` (the language's default voice) with a warning
    /// naming both: the wearer still hears speech, the journal says why it
    /// is not the voice configured. Only when `fallback` fails too is it an
    /// error ([`SpeechError::UnknownVoice`] for the configured voice, saying
    /// that the fallback failed as well).
    pub fn open_with_fallback(
        settings: &VoiceSettings,
        fallback: &str,
    ) -> Result<Espeak, SpeechError> {
        let wanted = match Espeak::open(settings) {
            Err(SpeechError::UnknownVoice { voice, suggestions }) if voice != fallback => {
                SpeechError::UnknownVoice { voice, suggestions }
            }
            other => return other,
        };
        let fallback_settings = VoiceSettings {
            voice: fallback.to_owned(),
            ..settings.clone()
        };
        match Espeak::open(&fallback_settings) {
            Ok(espeak) => {
                tracing::warn!(
                    voice = %settings.voice,
                    fallback,
                    cause = %wanted,
                    "espeak-ng voice not installed; speaking with the language's default voice"
                );
                Ok(espeak)
            }
            Err(SpeechError::UnknownVoice { .. }) => match wanted {
                SpeechError::UnknownVoice { voice, suggestions } => {
                    Err(SpeechError::UnknownVoice {
                        voice,
                        suggestions: format!(
                            "{suggestions}, and the fallback voice {fallback:?} is not installed either"
                        ),
                    })
                }
                other => Err(other),
            },
            Err(other) => Err(other),
        }
    }

    /// Samples per second of the audio [`Espeak::synthesize`] returns.
    pub fn sample_rate(&self) -> u32 {
        self.engine.sample_rate
    }

    /// espeak-ng's version string, e.g. "1.51".
    pub fn version(&self) -> &str {
        &self.engine.version
    }

    /// The espeak-ng-data directory in use.
    pub fn data_path(&self) -> &std::path::Path {
        &self.engine.data_path
    }

    /// The settings currently applied.
    pub fn settings(&self) -> &VoiceSettings {
        &self.settings
    }

    /// Select a voice by name or language ("en", "en-us", "es"), then
    /// re-apply rate, volume and pitch so a voice change keeps them.
    pub fn set_voice(&mut self, voice: &str) -> Result<(), SpeechError> {
        let name = CString::new(voice).map_err(|_| SpeechError::UnknownVoice {
            voice: voice.to_owned(),
            suggestions: " (it contains a NUL byte)".into(),
        })?;
        // SAFETY: we are the owner thread (module invariant); `name` is a
        // NUL-terminated string that outlives the call.
        let code = unsafe { (self.engine.lib.set_voice_by_name)(name.as_ptr()) };
        if code == EE_NOT_FOUND {
            return Err(SpeechError::UnknownVoice {
                voice: voice.to_owned(),
                suggestions: suggest(voice, &self.voices()),
            });
        }
        if code != EE_OK {
            return Err(SpeechError::UnknownVoice {
                voice: voice.to_owned(),
                suggestions: format!(" (espeak_SetVoiceByName returned {code})"),
            });
        }
        self.settings.voice = voice.to_owned();
        let VoiceSettings {
            rate,
            volume,
            pitch,
            ..
        } = self.settings;
        self.set_rate(rate)?;
        self.set_volume(volume)?;
        self.set_pitch(pitch)
    }

    /// Speaking rate in words per minute (espeak-ng accepts 80-450).
    pub fn set_rate(&mut self, wpm: u32) -> Result<(), SpeechError> {
        self.set_parameter("rate", ESPEAK_RATE, wpm)?;
        self.settings.rate = wpm;
        Ok(())
    }

    /// Amplitude 0-200, 100 normal.
    pub fn set_volume(&mut self, volume: u32) -> Result<(), SpeechError> {
        self.set_parameter("volume", ESPEAK_VOLUME, volume)?;
        self.settings.volume = volume;
        Ok(())
    }

    /// Base pitch 0-100, 50 normal.
    pub fn set_pitch(&mut self, pitch: u32) -> Result<(), SpeechError> {
        self.set_parameter("pitch", ESPEAK_PITCH, pitch)?;
        self.settings.pitch = pitch;
        Ok(())
    }

    fn set_parameter(
        &mut self,
        parameter: &'static str,
        id: c_int,
        value: u32,
    ) -> Result<(), SpeechError> {
        let refused = |code| SpeechError::ParameterRefused {
            parameter,
            value: i64::from(value),
            code,
        };
        let v = c_int::try_from(value).map_err(|_| refused(-1))?;
        // SAFETY: owner thread; plain integers.
        let code = unsafe { (self.engine.lib.set_parameter)(id, v, 0) };
        if code != EE_OK {
            return Err(refused(code));
        }
        Ok(())
    }

    /// The installed voices, as `espeak-ng --voices` lists them.
    pub fn voices(&mut self) -> Vec<Voice> {
        let mut out = Vec::new();
        // SAFETY: owner thread. NULL spec = all voices. espeak-ng returns a
        // NULL-terminated array of pointers into its own voice table, valid
        // until the next ListVoices call; we copy everything before returning.
        unsafe {
            let list = (self.engine.lib.list_voices)(std::ptr::null_mut());
            if list.is_null() {
                return out;
            }
            let mut i = 0;
            loop {
                let v = *list.add(i);
                if v.is_null() {
                    break;
                }
                let v = &*v;
                out.push(Voice {
                    name: c_string(v.name).unwrap_or_default(),
                    languages: languages(v.languages),
                    identifier: c_string(v.identifier).unwrap_or_default(),
                });
                i += 1;
            }
        }
        out
    }

    /// Synthesise `text` (UTF-8, no SSML) into PCM with the current settings.
    pub fn synthesize(&mut self, text: &str) -> Result<Pcm, SpeechError> {
        let c_text = CString::new(text).map_err(|_| SpeechError::InvalidText {
            text: text.to_owned(),
        })?;
        let sample_rate = self.engine.sample_rate;
        let max_samples = sample_rate as usize * MAX_UTTERANCE_SECONDS as usize;
        let mut collector = Collector {
            // An announcement is about 1-2 s: reserve 2 s to avoid regrowth.
            samples: Vec::with_capacity(sample_rate as usize * 2),
            max_samples,
            too_long: false,
        };
        let bytes = c_text.as_bytes_with_nul();
        // SAFETY: owner thread (module invariant). In synchronous mode
        // espeak_Synth returns only after the last callback, so the
        // `&mut collector` handed over as user_data is not used after this
        // statement, and `c_text` outlives the call.
        let code = unsafe {
            (self.engine.lib.synth)(
                bytes.as_ptr().cast(),
                bytes.len(),
                0,
                POS_CHARACTER,
                0,
                ESPEAK_CHARS_UTF8,
                std::ptr::null_mut(),
                (&raw mut collector).cast(),
            )
        };
        if collector.too_long {
            return Err(SpeechError::TooLong {
                text: text.to_owned(),
                max_seconds: MAX_UTTERANCE_SECONDS,
            });
        }
        if code != EE_OK {
            return Err(SpeechError::SynthFailed {
                text: text.to_owned(),
                code,
            });
        }
        Ok(Pcm {
            sample_rate,
            samples: collector.samples,
        })
    }
}

impl Drop for Espeak {
    fn drop(&mut self) {
        IN_USE.store(false, Ordering::Release);
    }
}

/// Parse espeak_VOICE.languages: repeated (priority byte, NUL-terminated
/// name), ended by a zero priority byte.
///
/// # Safety
/// `p` is NULL or points to such a list.
unsafe fn languages(mut p: *const c_char) -> Vec<String> {
    let mut out = Vec::new();
    if p.is_null() {
        return out;
    }
    // SAFETY: we stay within the list as its format describes.
    unsafe {
        while *p != 0 {
            p = p.add(1);
            let name = CStr::from_ptr(p);
            out.push(name.to_string_lossy().into_owned());
            p = p.add(name.to_bytes().len() + 1);
        }
    }
    out
}

/// `" (did you mean a, b?)"` listing installed languages that share the
/// requested one's base language, or the closest common ones.
fn suggest(voice: &str, voices: &[Voice]) -> String {
    let wanted = voice.to_ascii_lowercase();
    let base = wanted.split(['-', '_']).next().unwrap_or("");
    let mut close: Vec<&str> = voices
        .iter()
        .flat_map(|v| v.languages.iter())
        .map(String::as_str)
        .filter(|l| !base.is_empty() && l.split('-').next() == Some(base))
        .collect();
    close.sort_unstable();
    close.dedup();
    close.truncate(8);
    if close.is_empty() {
        return format!(" ({} voices installed)", voices.len());
    }
    format!(" (did you mean {}?)", close.join(", "))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_library_names_file_and_package() {
        let Err(e) = load_library("libespeak-ng-not-installed.so.1") else {
            panic!("a library that does not exist loaded");
        };
        let msg = e.to_string();
        assert!(msg.starts_with("cannot load libespeak-ng.so.1: "), "{msg}");
        assert!(
            msg.contains("install the Debian package libespeak-ng1 (`apt-get install espeak-ng`)"),
            "{msg}"
        );
        assert!(!e.retry_helps());
    }

    #[test]
    fn suggestions_share_the_base_language() {
        let voices = vec![
            Voice {
                name: "English (America)".into(),
                languages: vec!["en-us".into(), "en".into()],
                identifier: "gmw/en-US".into(),
            },
            Voice {
                name: "Spanish".into(),
                languages: vec!["es".into()],
                identifier: "roa/es".into(),
            },
        ];
        assert_eq!(suggest("en-xx", &voices), " (did you mean en, en-us?)");
        assert_eq!(suggest("ES_ar", &voices), " (did you mean es?)");
        assert_eq!(suggest("klingon", &voices), " (2 voices installed)");
    }

    fn event(user_data: *mut c_void) -> EspeakEvent {
        EspeakEvent {
            kind: 0,
            unique_identifier: 0,
            text_position: 0,
            length: 0,
            audio_position: 0,
            sample: 0,
            user_data,
            id: EventId { number: 0 },
        }
    }

    #[test]
    fn the_callback_collects_stops_at_the_limit_and_rejects_foreign_calls() {
        let mut c = Collector {
            samples: Vec::new(),
            max_samples: 5,
            too_long: false,
        };
        let mut ev = event((&raw mut c).cast());
        let mut wav = [1i16, 2, 3];
        let ev_ptr = &raw mut ev;
        assert_eq!(
            synth_callback(wav.as_mut_ptr(), 3, ev_ptr),
            CALLBACK_CONTINUE
        );
        // Zero samples and the NULL end-of-synthesis buffer change nothing.
        assert_eq!(
            synth_callback(wav.as_mut_ptr(), 0, ev_ptr),
            CALLBACK_CONTINUE
        );
        assert_eq!(
            synth_callback(std::ptr::null_mut(), 0, ev_ptr),
            CALLBACK_CONTINUE
        );
        // 3 + 3 > 5: abort, flag, keep what fitted.
        assert_eq!(synth_callback(wav.as_mut_ptr(), 3, ev_ptr), CALLBACK_ABORT);
        assert!(c.too_long);
        assert_eq!(c.samples, vec![1, 2, 3]);
        // No events or no user_data: not our synthesis, stop it.
        assert_eq!(
            synth_callback(wav.as_mut_ptr(), 3, std::ptr::null_mut()),
            CALLBACK_ABORT
        );
        let mut foreign = event(std::ptr::null_mut());
        assert_eq!(
            synth_callback(wav.as_mut_ptr(), 3, &raw mut foreign),
            CALLBACK_ABORT
        );
    }

    #[test]
    fn languages_list_is_parsed() {
        let raw = b"\x05en-us\0\x06en\0\0";
        // SAFETY: a well-formed list.
        let parsed = unsafe { languages(raw.as_ptr().cast()) };
        assert_eq!(parsed, vec!["en-us".to_owned(), "en".to_owned()]);
    }
}
