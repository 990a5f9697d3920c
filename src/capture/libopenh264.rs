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
//! Decoding is the same: H.264 decoding is exact by the standard, and the
//! golden replays (`tests/replay_golden.rs`) pin the frames bit for bit.
//!
//! # ABI
//! The crate's bindings come from OpenH264 2.7's headers; Debian 12 has
//! 2.3.1. The decoder's part of the ABI (`ISVCDecoder`'s vtable,
//! `SDecodingParam`, `SBufferInfo`, the decoder options) is identical in
//! both: diffing `codec_api.h`, `codec_def.h` and `codec_app_def.h`, they
//! differ only in PSNR fields of the encoder's structs, which we never
//! touch. Upstream changes the soname when it breaks the ABI, so the
//! library is opened by soname (7: 2.3-2.4, the one CI tests; 8: the 2.5+
//! series the bindings were generated from) and its major version checked.

use std::sync::OnceLock;

use openh264::OpenH264API;
use openh264_sys2::API;

/// Sonames tried in order: the newer first (the bindings' own series).
const SONAMES: &[&str] = &["libopenh264.so.8", "libopenh264.so.7"];
/// The Debian package that provides the library.
pub const PACKAGE: &str = "libopenh264-7";

/// Opens the decoder library; `Err` says what is missing and how to get it.
pub fn api() -> Result<OpenH264API, String> {
    let mut tried = Vec::new();
    for soname in SONAMES {
        // SAFETY: loading runs the library's initialisers (C++ static
        // constructors of OpenH264, which only fill tables), and the
        // sonames above are the ABI the bindings match (module doc).
        match unsafe { OpenH264API::from_blob_path_unchecked(soname) } {
            Ok(api) => {
                // SAFETY: WelsGetCodecVersion takes nothing and returns a
                // struct of four integers by value (all 2.x versions).
                let v = unsafe { api.WelsGetCodecVersion() };
                if v.uMajor != 2 {
                    return Err(format!(
                        "{soname} is OpenH264 {}.{}.{}; roomsense decodes with the 2.x API",
                        v.uMajor, v.uMinor, v.uRevision
                    ));
                }
                log_version_once(soname, v.uMajor, v.uMinor, v.uRevision);
                return Ok(api);
            }
            Err(e) => tried.push(format!("{soname}: {e}")),
        }
    }
    Err(format!(
        "H.264 replay needs the OpenH264 library (apt install {PACKAGE}); could not load it ({})",
        tried.join("; ")
    ))
}

fn log_version_once(soname: &str, major: u32, minor: u32, revision: u32) {
    static LOGGED: OnceLock<()> = OnceLock::new();
    LOGGED.get_or_init(|| {
        tracing::debug!(library = soname, version = %format!("{major}.{minor}.{revision}"),
            "OpenH264 loaded");
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_system_decoder_loads_and_is_a_2_x() {
        let api = api().unwrap();
        // SAFETY: as in `api`.
        let v = unsafe { api.WelsGetCodecVersion() };
        assert_eq!(v.uMajor, 2);
    }
}
