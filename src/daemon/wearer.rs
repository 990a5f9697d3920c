//! What the wearer changed with the buttons (rate, volume, pause), kept in
//! the state directory (`[daemon] wearer_settings`,
//! `/var/lib/roomsense/wearer.toml`) so that a restart or a reboot keeps
//! them. The config's `[speech]` rate and volume are the starting values
//! until the wearer changes one.
//!
//! Invariants: a change is written atomically (temporary file, fsync,
//! rename), so a power cut leaves the old settings or the new ones; a file
//! that does not parse is reported and left in place (renamed `.bad`), and
//! the config's values are used: the wearer loses a setting, never speech.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::recognizer::binfile::write_atomic;
use crate::speech::Prosody;

/// Rate steps and bounds (words per minute): espeak-ng's own range.
pub const RATE_STEP: u32 = 20;
pub const MIN_RATE: u32 = 80;
pub const MAX_RATE: u32 = 450;
/// Volume steps and bounds (espeak-ng amplitude, 100 normal). The floor is
/// above silence: a wearer who wants quiet pauses announcements, and a
/// device turned down to nothing sounds broken.
pub const VOLUME_STEP: u32 = 20;
pub const MIN_VOLUME: u32 = 20;
pub const MAX_VOLUME: u32 = 200;

/// The wearer's settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WearerSettings {
    /// Words per minute.
    pub rate: u32,
    /// espeak-ng amplitude.
    pub volume: u32,
    /// Place announcements paused (a quiet mode).
    #[serde(default)]
    pub paused: bool,
}

/// What a button did to a setting.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    Changed,
    /// Already at its bound: nothing changed.
    AtLimit,
}

impl WearerSettings {
    /// The config's values, clamped into the buttons' range.
    pub fn starting(rate: u32, volume: u32) -> WearerSettings {
        WearerSettings {
            rate: rate.clamp(MIN_RATE, MAX_RATE),
            volume: volume.clamp(MIN_VOLUME, MAX_VOLUME),
            paused: false,
        }
    }

    pub fn prosody(&self) -> Prosody {
        Prosody {
            rate: self.rate,
            volume: self.volume,
        }
    }

    pub fn louder(&mut self) -> Step {
        step(&mut self.volume, VOLUME_STEP as i64, MIN_VOLUME, MAX_VOLUME)
    }

    pub fn quieter(&mut self) -> Step {
        step(
            &mut self.volume,
            -(VOLUME_STEP as i64),
            MIN_VOLUME,
            MAX_VOLUME,
        )
    }

    pub fn faster(&mut self) -> Step {
        step(&mut self.rate, RATE_STEP as i64, MIN_RATE, MAX_RATE)
    }

    pub fn slower(&mut self) -> Step {
        step(&mut self.rate, -(RATE_STEP as i64), MIN_RATE, MAX_RATE)
    }

    /// The settings saved at `path`, or None if there are none yet. A file
    /// that cannot be used is renamed `<path>.bad` and reported in the error.
    pub fn load(path: &Path) -> Result<Option<WearerSettings>, String> {
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(format!("cannot read {}: {e}", path.display())),
        };
        let parsed = toml::from_str::<WearerSettings>(&text)
            .map_err(|e| e.message().to_owned())
            .and_then(|s| {
                let in_range = (MIN_RATE..=MAX_RATE).contains(&s.rate)
                    && (MIN_VOLUME..=MAX_VOLUME).contains(&s.volume);
                if in_range {
                    Ok(s)
                } else {
                    Err(format!(
                        "rate {} or volume {} is out of range ({MIN_RATE}-{MAX_RATE}, {MIN_VOLUME}-{MAX_VOLUME})",
                        s.rate, s.volume
                    ))
                }
            });
        parsed.map(Some).map_err(|problem| {
            let bad = path.with_extension("toml.bad");
            let kept = match std::fs::rename(path, &bad) {
                Ok(()) => format!("kept as {}", bad.display()),
                Err(e) => format!("could not be set aside: {e}"),
            };
            format!("{} is not usable ({problem}); {kept}", path.display())
        })
    }

    /// Write the settings to `path`, atomically.
    pub fn save(&self, path: &Path) -> Result<(), String> {
        let text = format!(
            "# The wearer's settings, changed with the buttons; roomsense rewrites this file.\n\
             rate = {}\nvolume = {}\npaused = {}\n",
            self.rate, self.volume, self.paused
        );
        write_atomic(path, text.as_bytes()).map_err(|e| e.to_string())
    }
}

fn step(value: &mut u32, by: i64, min: u32, max: u32) -> Step {
    let next = (i64::from(*value) + by).clamp(i64::from(min), i64::from(max)) as u32;
    if next == *value {
        Step::AtLimit
    } else {
        *value = next;
        Step::Changed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_stop_at_their_bounds() {
        let mut s = WearerSettings::starting(160, 100);
        assert_eq!(s.louder(), Step::Changed);
        assert_eq!(s.volume, 120);
        for _ in 0..10 {
            s.louder();
        }
        assert_eq!(s.volume, MAX_VOLUME);
        assert_eq!(s.louder(), Step::AtLimit);
        for _ in 0..20 {
            s.quieter();
        }
        assert_eq!((s.volume, s.quieter()), (MIN_VOLUME, Step::AtLimit));
        assert_eq!(s.faster(), Step::Changed);
        assert_eq!(s.rate, 180);
        let mut slow = WearerSettings::starting(90, 100);
        assert_eq!((slow.slower(), slow.rate), (Step::Changed, MIN_RATE));
        assert_eq!(slow.slower(), Step::AtLimit);
        // A config value outside the buttons' range starts inside it.
        assert_eq!(WearerSettings::starting(160, 5).volume, MIN_VOLUME);
    }

    #[test]
    fn settings_survive_a_save_and_a_load() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("wearer.toml");
        assert_eq!(WearerSettings::load(&path), Ok(None));
        let mut s = WearerSettings::starting(160, 100);
        s.faster();
        s.paused = true;
        s.save(&path).unwrap();
        assert_eq!(WearerSettings::load(&path), Ok(Some(s)));
    }

    #[test]
    fn a_broken_file_is_set_aside_and_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("wearer.toml");
        for text in [
            "rate = \"fast\"",
            "rate = 160\nvolume = 9000\n",
            "\u{0}\u{1}",
        ] {
            std::fs::write(&path, text).unwrap();
            let err = WearerSettings::load(&path).unwrap_err();
            assert!(err.contains("wearer.toml is not usable"), "{err}");
            assert!(dir.path().join("wearer.toml.bad").exists());
            assert!(!path.exists());
        }
    }
}
