//! OpenH264, the H.264 decoder of video replay, loaded at run time from
//! Debian's `libopenh264` (as espeak-ng and ALSA are), not compiled in.
//!
//! # Why the system library, not the `openh264` crate's bundled C++ source
//! - **Security.** The decoder parses files from outside; Debian ships its
//!   fixes with `apt upgrade` (bookworm's `2.3.1+dfsg-3+deb12u1` backported
//!   the fix of CVE-2025-27091, a heap overflow in decoding), where a
//!   bundled copy waits for a new roomsense.
//! - **Build.** The bundled codec is compiled again for every profile and
//!   target CI builds (clippy's check, the tests, the release binary, the
//!   arm64 binary): minutes of C++ each time on two cores.
//! - **Only replay needs it.** The daemon on a camera never loads it; a
//!   board without the package runs, and replaying an MP4 says what to
//!   install.
//!
//! Decoding is the same: H.264 decoding is exact by the standard; measured,
//! the frames of an x264 High clip with B-frames are bit-identical to
//! ffmpeg's decode, and the golden replays' announcements did not change.
//!
//! # ABI
//! The crate's bindings come from OpenH264 2.7's headers; Debian 12 has
//! 2.3.1. The decoder's part of the ABI (`ISVCDecoder`'s vtable,
//! `SDecodingParam`, `SBufferInfo`, the decoder options) is identical in
//! both: diffing `codec_api.h`, `codec_def.h` and `codec_app_def.h`, they
//! differ only in PSNR fields of the encoder's structs, which we never
//! touch. Upstream changes the soname when it breaks the ABI, so the
//! library is opened by soname (7: Debian 12's, the one CI tests; 8: the
//! next one, Debian 13's `libopenh264-8`, untested here) and its major
//! version checked.

use std::sync::OnceLock;

use libloading::Library;
use openh264::OpenH264API;

/// Sonames tried in order: the newer first (nearer the bindings' 2.7).
const SONAMES: &[&str] = &["libopenh264.so.8", "libopenh264.so.7"];
/// The Debian package that provides the library.
pub const PACKAGE: &str = "libopenh264-7";

/// Opens the decoder library; `Err` says what is missing and how to get it.
pub fn api() -> Result<OpenH264API, String> {
    let soname = pinned()?;
    // SAFETY: the library is already loaded (this only takes a reference),
    // and `soname` is an ABI the bindings match (module doc).
    unsafe { OpenH264API::from_blob_path_unchecked(soname) }.map_err(|e| format!("{soname}: {e}"))
}

/// The soname loaded, kept loaded for the rest of the process: each decoder
/// holds its own handle and drops it with the file, and without this one
/// every replayed file would unload the library and run its C++ static
/// constructors again.
fn pinned() -> Result<&'static str, String> {
    static PINNED: OnceLock<Result<(&'static str, Library), String>> = OnceLock::new();
    let pinned = PINNED.get_or_init(|| {
        let mut tried = Vec::new();
        for soname in SONAMES {
            // SAFETY: loading runs OpenH264's initialisers (C++ static
            // constructors that only fill tables).
            match unsafe { Library::new(*soname) } {
                Ok(lib) => return check_version(soname, &lib).map(|()| (*soname, lib)),
                Err(e) => tried.push(format!("{soname}: {e}")),
            }
        }
        Err(format!(
            "H.264 replay needs the OpenH264 library (apt install {PACKAGE}); could not load it ({})",
            tried.join("; ")
        ))
    });
    match pinned {
        Ok((soname, _)) => Ok(soname),
        Err(e) => Err(e.clone()),
    }
}

fn check_version(soname: &str, lib: &Library) -> Result<(), String> {
    // SAFETY: WelsGetCodecVersion takes nothing and returns a struct of four
    // 32-bit integers by value, in every OpenH264 release that has it.
    let v = unsafe {
        let get = lib
            .get::<unsafe extern "C" fn() -> openh264_sys2::OpenH264Version>(
                b"WelsGetCodecVersion\0",
            )
            .map_err(|e| format!("{soname} is not OpenH264: {e}"))?;
        get()
    };
    if v.uMajor != 2 {
        return Err(format!(
            "{soname} is OpenH264 {}.{}.{}; roomsense decodes with the 2.x API",
            v.uMajor, v.uMinor, v.uRevision
        ));
    }
    tracing::debug!(library = soname, version = %format!("{}.{}.{}", v.uMajor, v.uMinor, v.uRevision),
        "OpenH264 loaded");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use openh264_sys2::API;

    #[test]
    fn the_system_decoder_loads_and_is_a_2_x() {
        let api = api().unwrap();
        // SAFETY: as in `api`.
        let v = unsafe { api.WelsGetCodecVersion() };
        assert_eq!(v.uMajor, 2);
    }
}
