//! Playback of [`Pcm`] through ALSA's libasound, loaded at run time.
//!
//! [`AlsaOutput`] is the raw device: each [`AlsaOutput::play`] opens the PCM,
//! writes the whole announcement, drains and closes. Opening per announcement
//! costs a few milliseconds, holds the device only while speaking, and picks
//! up headphones or a sound server that appear later.
//!
//! [`AudioOutput`] is what the `espeak` backend uses: it never fails. When
//! the device (or libasound itself) is missing it logs one warning per
//! outage, "no audio output: ...; announcements are still synthesised and
//! logged", then `debug` lines, and an `info` line when sound comes back.
//!
//! # Invariants
//! - libasound is loaded once and never unloaded (a `static`), so the copied
//!   function pointers stay valid. A `snd_pcm_t` never leaves [`play`](AlsaOutput::play):
//!   it is closed on every path by `PcmHandle`'s `Drop`.
//! - While `play` runs, alsa-lib's error messages on this thread go to a
//!   quiet handler (they would otherwise be printed to stderr, eight lines
//!   per attempt without a sound card); the error code we get back is what
//!   we report.
//! - Playback blocks the calling thread (the `speech` thread) until the
//!   sound has been played; it never blocks recognition.

use std::ffi::{CStr, CString, c_char, c_int, c_long, c_uint, c_ulong, c_void};
use std::sync::OnceLock;

use libloading::Library;

use super::{Pcm, SpeechError};

/// The shared object, by its ABI-versioned name (Debian `libasound2`).
pub const LIBRARY: &str = "libasound.so.2";

/// Requested device buffer, in microseconds. We write the whole utterance at
/// once, so a large buffer adds no start delay; it only protects against
/// underruns while dense SIFT keeps both cores of the board busy.
const LATENCY_US: c_uint = 250_000;

// pcm.h constants.
const SND_PCM_STREAM_PLAYBACK: c_int = 0;
const SND_PCM_NONBLOCK: c_int = 1;
const SND_PCM_ACCESS_RW_INTERLEAVED: c_int = 3;
#[cfg(target_endian = "little")]
const SND_PCM_FORMAT_S16: c_int = 2; // SND_PCM_FORMAT_S16_LE
#[cfg(target_endian = "big")]
const SND_PCM_FORMAT_S16: c_int = 3; // SND_PCM_FORMAT_S16_BE

/// `snd_local_error_handler_t` from alsa/error.h. The last parameter is a
/// `va_list`, which both x86-64 (an array type, decayed) and AArch64 (a
/// 32-byte struct, passed by reference under AAPCS64) pass as one pointer;
/// our handler never reads it.
type LocalErrorHandler =
    unsafe extern "C" fn(*const c_char, c_int, *const c_char, c_int, *const c_char, *mut c_void);

/// `snd_pcm_t`, opaque.
#[repr(C)]
struct SndPcm {
    _opaque: [u8; 0],
}

struct AlsaLib {
    open: unsafe extern "C" fn(*mut *mut SndPcm, *const c_char, c_int, c_int) -> c_int,
    nonblock: unsafe extern "C" fn(*mut SndPcm, c_int) -> c_int,
    set_params:
        unsafe extern "C" fn(*mut SndPcm, c_int, c_int, c_uint, c_uint, c_int, c_uint) -> c_int,
    writei: unsafe extern "C" fn(*mut SndPcm, *const c_void, c_ulong) -> c_long,
    recover: unsafe extern "C" fn(*mut SndPcm, c_int, c_int) -> c_int,
    drain: unsafe extern "C" fn(*mut SndPcm) -> c_int,
    close: unsafe extern "C" fn(*mut SndPcm) -> c_int,
    strerror: unsafe extern "C" fn(c_int) -> *const c_char,
    /// Optional (alsa-lib >= 1.1.6); without it ALSA's messages reach stderr.
    set_local_error_handler:
        Option<unsafe extern "C" fn(Option<LocalErrorHandler>) -> Option<LocalErrorHandler>>,
    _library: Library,
}

static ALSA: OnceLock<Result<AlsaLib, SpeechError>> = OnceLock::new();

/// # Safety
/// `T` must match the C declaration of `name`.
unsafe fn symbol<T: Copy>(lib: &Library, name: &'static str) -> Result<T, SpeechError> {
    // SAFETY: per the caller; the library is never unloaded.
    let sym = unsafe { lib.get::<T>(name) }.map_err(|e| SpeechError::MissingSymbol {
        library: LIBRARY,
        symbol: name,
        cause: crate::error_line(&e),
    })?;
    Ok(*sym)
}

fn load() -> Result<AlsaLib, SpeechError> {
    // SAFETY: libasound's constructors only initialise static state.
    let lib = unsafe { Library::new(LIBRARY) }.map_err(|e| SpeechError::LibraryMissing {
        library: LIBRARY,
        package: "libasound2",
        install: "libasound2",
        cause: crate::error_line(&e),
    })?;
    // SAFETY: each type is transcribed from alsa/pcm.h and alsa/error.h
    // (snd_pcm_uframes_t = unsigned long, snd_pcm_sframes_t = long).
    unsafe {
        Ok(AlsaLib {
            open: symbol(&lib, "snd_pcm_open")?,
            nonblock: symbol(&lib, "snd_pcm_nonblock")?,
            set_params: symbol(&lib, "snd_pcm_set_params")?,
            writei: symbol(&lib, "snd_pcm_writei")?,
            recover: symbol(&lib, "snd_pcm_recover")?,
            drain: symbol(&lib, "snd_pcm_drain")?,
            close: symbol(&lib, "snd_pcm_close")?,
            strerror: symbol(&lib, "snd_strerror")?,
            set_local_error_handler: symbol(&lib, "snd_lib_error_set_local").ok(),
            _library: lib,
        })
    }
}

fn alsa() -> Result<&'static AlsaLib, SpeechError> {
    ALSA.get_or_init(load).as_ref().map_err(Clone::clone)
}

/// alsa-lib's message for an error code.
fn strerror(lib: &AlsaLib, code: c_int) -> String {
    // SAFETY: snd_strerror returns a static string for any code.
    let p = unsafe { (lib.strerror)(code) };
    if p.is_null() {
        return format!("error {code}");
    }
    // SAFETY: non-null, static, NUL-terminated.
    unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
}

/// Receives alsa-lib's messages while [`AlsaOutput::play`] runs; keeps the
/// location at `trace` level. Formatting the message would need the
/// `va_list`, which we leave alone.
unsafe extern "C" fn quiet_error_handler(
    file: *const c_char,
    line: c_int,
    function: *const c_char,
    err: c_int,
    _fmt: *const c_char,
    _args: *mut c_void,
) {
    // SAFETY: alsa-lib passes __FILE__ and __func__, static strings (or NULL).
    let (file, function) = unsafe {
        (
            if file.is_null() {
                None
            } else {
                Some(CStr::from_ptr(file))
            },
            if function.is_null() {
                None
            } else {
                Some(CStr::from_ptr(function))
            },
        )
    };
    tracing::trace!(
        ?file,
        line,
        ?function,
        err,
        "alsa-lib error message suppressed"
    );
}

/// Routes this thread's alsa-lib messages to [`quiet_error_handler`] until dropped.
struct QuietAlsa<'a> {
    lib: &'a AlsaLib,
    previous: Option<LocalErrorHandler>,
}

impl<'a> QuietAlsa<'a> {
    fn new(lib: &'a AlsaLib) -> Self {
        let previous = match lib.set_local_error_handler {
            // SAFETY: sets a thread-local pointer; the handler has the
            // declared signature and never unwinds.
            Some(set) => unsafe { set(Some(quiet_error_handler)) },
            None => None,
        };
        QuietAlsa { lib, previous }
    }
}

impl Drop for QuietAlsa<'_> {
    fn drop(&mut self) {
        if let Some(set) = self.lib.set_local_error_handler {
            // SAFETY: restores what was there before (NULL = the global handler).
            unsafe { set(self.previous) };
        }
    }
}

/// An open `snd_pcm_t`, closed on drop.
struct PcmHandle<'a> {
    lib: &'a AlsaLib,
    pcm: *mut SndPcm,
}

impl Drop for PcmHandle<'_> {
    fn drop(&mut self) {
        // SAFETY: `pcm` came from a successful snd_pcm_open and is closed once.
        unsafe { (self.lib.close)(self.pcm) };
    }
}

/// One ALSA playback device, by PCM name ("default", "plughw:1", "null").
#[derive(Debug, Clone)]
pub struct AlsaOutput {
    device: String,
    c_device: CString,
}

impl AlsaOutput {
    /// An output for `device`; nothing is opened until [`AlsaOutput::play`].
    pub fn new(device: &str) -> Result<Self, SpeechError> {
        let c_device = CString::new(device).map_err(|_| SpeechError::AudioOpen {
            device: device.to_owned(),
            call: "snd_pcm_open",
            reason: "the device name contains a NUL byte".into(),
            code: 0,
        })?;
        Ok(AlsaOutput {
            device: device.to_owned(),
            c_device,
        })
    }

    /// The PCM name.
    pub fn device(&self) -> &str {
        &self.device
    }

    /// Play `pcm` to the end (blocking), then close the device.
    pub fn play(&mut self, pcm: &Pcm) -> Result<(), SpeechError> {
        let lib = alsa()?;
        let _quiet = QuietAlsa::new(lib);
        let open_error = |call, code| SpeechError::AudioOpen {
            device: self.device.clone(),
            call,
            reason: strerror(lib, code),
            code,
        };
        let write_error = |call, code| SpeechError::AudioWrite {
            device: self.device.clone(),
            call,
            reason: strerror(lib, code),
            code,
        };
        let mut raw: *mut SndPcm = std::ptr::null_mut();
        // SAFETY: `raw` receives the handle; the name outlives the call.
        // NONBLOCK only for the open itself, so a device held by another
        // program fails fast (EBUSY) instead of hanging the speech thread.
        let code = unsafe {
            (lib.open)(
                &mut raw,
                self.c_device.as_ptr(),
                SND_PCM_STREAM_PLAYBACK,
                SND_PCM_NONBLOCK,
            )
        };
        if code < 0 || raw.is_null() {
            return Err(open_error("snd_pcm_open", code));
        }
        let handle = PcmHandle { lib, pcm: raw };
        // SAFETY (this and the calls below): `handle.pcm` is open and used
        // only by this thread until `handle` drops.
        let code = unsafe { (lib.nonblock)(handle.pcm, 0) };
        if code < 0 {
            return Err(open_error("snd_pcm_nonblock", code));
        }
        // soft_resample = 1: let the plug layer convert 22050 Hz mono to what
        // the hardware takes.
        let code = unsafe {
            (lib.set_params)(
                handle.pcm,
                SND_PCM_FORMAT_S16,
                SND_PCM_ACCESS_RW_INTERLEAVED,
                1,
                pcm.sample_rate,
                1,
                LATENCY_US,
            )
        };
        if code < 0 {
            return Err(open_error("snd_pcm_set_params", code));
        }
        let mut rest: &[i16] = &pcm.samples;
        while !rest.is_empty() {
            let frames = c_ulong::try_from(rest.len()).unwrap_or(c_ulong::MAX);
            // SAFETY: `rest` holds `frames` mono S16 frames (one i16 each).
            let written = unsafe { (lib.writei)(handle.pcm, rest.as_ptr().cast(), frames) };
            if written < 0 {
                let code = c_int::try_from(written).unwrap_or(c_int::MIN);
                // Underrun (EPIPE), suspend (ESTRPIPE) or a signal (EINTR):
                // snd_pcm_recover prepares the stream again; silent = 1.
                let recovered = unsafe { (lib.recover)(handle.pcm, code, 1) };
                if recovered < 0 {
                    return Err(write_error("snd_pcm_writei", code));
                }
                continue;
            }
            let written = usize::try_from(written).unwrap_or(0).min(rest.len());
            rest = &rest[written..];
        }
        let code = unsafe { (lib.drain)(handle.pcm) };
        if code < 0 {
            if drain_played(code) {
                tracing::debug!(device = %self.device, reason = %strerror(lib, code),
                    "snd_pcm_drain gave up waiting for the last period; the sound was written");
                return Ok(());
            }
            return Err(write_error("snd_pcm_drain", code));
        }
        Ok(())
    }
}

/// Linux's EIO (the same number on every architecture).
const EIO: c_int = 5;

/// Whether a failed `snd_pcm_drain` still means the announcement reached
/// the device. Every frame was written by then; the kernel answers EIO
/// when no period interrupt came within 1.1 buffer times while draining
/// ("playback drain error (DMA or IRQ trouble?)"). snd-aloop under a busy
/// CPU does that although the whole sentence arrived at the other end (the
/// systemd and drivers VMs), and a wearer who heard the sentence must not
/// be told there is no audio output. Any other code (the device gone,
/// EBADFD) is a failure.
fn drain_played(code: c_int) -> bool {
    code == -EIO
}

/// Playback that never fails: warns once per outage and carries on.
#[derive(Debug)]
pub struct AudioOutput {
    alsa: Option<AlsaOutput>,
    device: String,
    /// True after a warning, until a play succeeds again.
    warned: bool,
    played: u64,
    failed: u64,
}

impl AudioOutput {
    /// Playback on `device` (an ALSA PCM name).
    pub fn new(device: &str) -> Self {
        AudioOutput {
            alsa: AlsaOutput::new(device).ok(),
            device: device.to_owned(),
            warned: false,
            played: 0,
            failed: 0,
        }
    }

    /// Play `pcm`; `true` if it reached the device.
    pub fn play(&mut self, pcm: &Pcm) -> bool {
        let result = match &mut self.alsa {
            Some(alsa) => alsa.play(pcm),
            None => Err(SpeechError::AudioOpen {
                device: self.device.clone(),
                call: "snd_pcm_open",
                reason: "the device name contains a NUL byte".into(),
                code: 0,
            }),
        };
        match result {
            Ok(()) => {
                if self.warned {
                    tracing::info!(device = %self.device, "audio output is back");
                }
                self.warned = false;
                self.played += 1;
                true
            }
            Err(e) => {
                self.failed += 1;
                if self.warned {
                    tracing::debug!(cause = %e, failed = self.failed, "still no audio output");
                } else {
                    tracing::warn!(
                        device = %self.device,
                        "no audio output: {e}; announcements are still synthesised and logged"
                    );
                    self.warned = true;
                }
                false
            }
        }
    }

    /// Announcements that reached the device.
    pub fn played(&self) -> u64 {
        self.played
    }

    /// Announcements that did not.
    pub fn failed(&self) -> u64 {
        self.failed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tone() -> Pcm {
        Pcm {
            sample_rate: 22050,
            samples: (0..2205).map(|i| ((i % 50) as i16 - 25) * 400).collect(),
        }
    }

    #[test]
    fn a_nonexistent_device_is_an_open_error() {
        let mut out = AlsaOutput::new("roomsense_no_such_device").unwrap();
        let err = out.play(&tone()).unwrap_err();
        assert!(
            matches!(
                err,
                SpeechError::AudioOpen {
                    call: "snd_pcm_open",
                    ..
                }
            ),
            "{err}"
        );
        assert!(
            err.to_string().contains("\"roomsense_no_such_device\""),
            "{err}"
        );
        assert!(err.retry_helps());
    }

    #[test]
    fn the_null_device_plays() {
        // alsa-lib's own config defines pcm.null on every system, sound card or not.
        AlsaOutput::new("null").unwrap().play(&tone()).unwrap();
    }

    #[test]
    fn audio_output_counts_and_carries_on() {
        let mut out = AudioOutput::new("roomsense_no_such_device");
        assert!(!out.play(&tone()));
        assert!(!out.play(&tone()));
        assert_eq!((out.played(), out.failed()), (0, 2));
        let mut null = AudioOutput::new("null");
        assert!(null.play(&tone()));
        assert_eq!(null.played(), 1);
    }

    #[test]
    fn a_drain_that_times_out_still_played_the_sound() {
        assert!(drain_played(-EIO));
        // ENODEV (19: unplugged), EBADFD (77), EPIPE (32): not played.
        for code in [-19, -77, -32] {
            assert!(!drain_played(code), "{code}");
        }
    }

    #[test]
    fn a_nul_in_the_device_name_is_refused() {
        assert!(AlsaOutput::new("de\0fault").is_err());
        assert!(!AudioOutput::new("de\0fault").play(&tone()));
    }
}
