//! The daemon's configuration: [`RawConfig`] (what serde reads, every key
//! with its default) and its validation into [`Config`], the specs the stages
//! trust.
//!
//! Each stage owns the options of its section (`capture::CaptureOptions`,
//! `speech::SpeechOptions`, `recognizer::filter::DecisionOptions`, ...) and
//! validates them into a spec; this module composes the sections, rejects
//! unknown keys, and reports a bad value with its dotted key and the line it
//! is on. An unreadable or invalid config is fatal: the daemon never falls
//! back to defaults behind the user's back.

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::capture::{CaptureOptions, CaptureSpec};
use crate::input::{InputOptions, InputSpec};
use crate::pressure::{PressureOptions, PressureSpec};
use crate::recognizer::filter::{DecisionOptions, DecisionSpec};
use crate::speech::{SpeechOptions, SpeechSpec};

pub use crate::options::InvalidValue;

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Syntax errors, unknown keys and wrong types: toml's message names the
    /// line and column and shows it.
    #[error("config {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("config {path}{}: {invalid}", line.map(|l| format!(", line {l}")).unwrap_or_default())]
    Invalid {
        path: PathBuf,
        line: Option<usize>,
        invalid: InvalidValue,
    },
}

/// Where the daemon finds its site.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SiteOptions {
    /// Folder of the enrolled site (model and landmarks), as made by
    /// `roomsense train-codebook` and `roomsense enroll`.
    pub path: PathBuf,
}

/// Where a board keeps its site (systemd's `StateDirectory=roomsense`).
pub const DEFAULT_SITE: &str = "/var/lib/roomsense/site";

impl Default for SiteOptions {
    fn default() -> Self {
        SiteOptions {
            path: PathBuf::from(DEFAULT_SITE),
        }
    }
}

/// The daemon's own settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonOptions {
    /// Unix socket answering "where" (repeat the current place) and
    /// "status"; empty disables it. Under systemd, `RuntimeDirectory=roomsense`.
    pub control_socket: PathBuf,
    /// Seconds between two `info` lines with fps, dropped frames and latency.
    pub status_interval_seconds: f64,
    /// Control clients served at once; the next is told so and closed.
    pub max_control_connections: usize,
    /// Where the rate, volume and pause the wearer set with the buttons are
    /// kept across restarts; empty keeps them only while the daemon runs.
    /// Under systemd, `StateDirectory=roomsense`.
    pub wearer_settings: PathBuf,
}

pub const DEFAULT_CONTROL_SOCKET: &str = "/run/roomsense/control.sock";
pub const DEFAULT_WEARER_SETTINGS: &str = "/var/lib/roomsense/wearer.toml";
/// Often enough to see a problem in the journal, rare enough not to flood it.
pub const DEFAULT_STATUS_INTERVAL_SECONDS: f64 = 10.0;
/// A button and a screen-reader script need one or two; 16 leaves room for
/// monitoring while staying far below the unit's `LimitNOFILE=` (the camera,
/// speech and site files need descriptors too).
pub const DEFAULT_MAX_CONTROL_CONNECTIONS: usize = 16;
/// Above this the cap no longer protects the unit's descriptor limit.
pub const MAX_CONTROL_CONNECTIONS: usize = 128;

impl Default for DaemonOptions {
    fn default() -> Self {
        DaemonOptions {
            control_socket: PathBuf::from(DEFAULT_CONTROL_SOCKET),
            status_interval_seconds: DEFAULT_STATUS_INTERVAL_SECONDS,
            max_control_connections: DEFAULT_MAX_CONTROL_CONNECTIONS,
            wearer_settings: PathBuf::from(DEFAULT_WEARER_SETTINGS),
        }
    }
}

/// Validated daemon settings.
#[derive(Debug, Clone, PartialEq)]
pub struct DaemonSpec {
    pub control_socket: Option<PathBuf>,
    pub status_interval: Duration,
    pub max_control_connections: usize,
    pub wearer_settings: Option<PathBuf>,
}

impl DaemonOptions {
    pub fn validate(&self) -> Result<DaemonSpec, InvalidValue> {
        let s = self.status_interval_seconds;
        if !(s.is_finite() && (1.0..=3600.0).contains(&s)) {
            return Err(InvalidValue::new(
                "status_interval_seconds",
                format!("is {s}, must be in 1..=3600"),
            ));
        }
        let c = self.max_control_connections;
        if !(1..=MAX_CONTROL_CONNECTIONS).contains(&c) {
            return Err(InvalidValue::new(
                "max_control_connections",
                format!("is {c}, must be in 1..={MAX_CONTROL_CONNECTIONS}"),
            ));
        }
        Ok(DaemonSpec {
            max_control_connections: c,
            control_socket: (!self.control_socket.as_os_str().is_empty())
                .then(|| self.control_socket.clone()),
            status_interval: Duration::from_secs_f64(s),
            wearer_settings: (!self.wearer_settings.as_os_str().is_empty())
                .then(|| self.wearer_settings.clone()),
        })
    }
}

/// The whole file as serde reads it. Every section and key is optional and
/// defaults to the value documented in `config/roomsense.toml`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawConfig {
    pub site: SiteOptions,
    pub capture: CaptureOptions,
    pub decision: DecisionOptions,
    pub speech: SpeechOptions,
    pub daemon: DaemonOptions,
    pub pressure: PressureOptions,
    pub input: InputOptions,
}

/// The validated configuration.
#[derive(Debug, Clone)]
pub struct Config {
    pub site: PathBuf,
    pub capture: CaptureSpec,
    pub decision: DecisionSpec,
    pub speech: SpeechSpec,
    pub daemon: DaemonSpec,
    pub pressure: PressureSpec,
    pub input: InputSpec,
    pub raw: RawConfig,
}

impl RawConfig {
    /// Validate every section; the first bad value is reported with its
    /// dotted key (`speech.rate`).
    pub fn validate(&self) -> Result<Config, InvalidValue> {
        if self.site.path.as_os_str().is_empty() {
            return Err(InvalidValue::new(
                "site.path",
                "is empty, expected the site folder",
            ));
        }
        Ok(Config {
            site: self.site.path.clone(),
            capture: self.capture.validate().map_err(|e| e.within("capture"))?,
            decision: self.decision.validate().map_err(|e| e.within("decision"))?,
            speech: self.speech.validate().map_err(|e| e.within("speech"))?,
            daemon: self.daemon.validate().map_err(|e| e.within("daemon"))?,
            pressure: self.pressure.validate().map_err(|e| e.within("pressure"))?,
            input: self.input.validate().map_err(|e| e.within("input"))?,
            raw: self.clone(),
        })
    }
}

impl Config {
    /// The defaults, validated.
    pub fn defaults() -> Result<Config, InvalidValue> {
        RawConfig::default().validate()
    }
}

/// Parse and validate config text read from `path`.
pub fn parse(text: &str, path: &Path) -> Result<Config, ConfigError> {
    let raw: RawConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
        path: path.to_owned(),
        message: e.to_string().trim_end().to_owned(),
    })?;
    raw.validate().map_err(|invalid| ConfigError::Invalid {
        path: path.to_owned(),
        line: line_of_key(text, &invalid.key),
        invalid,
    })
}

/// Read, parse and validate a config file.
pub fn load(path: &Path) -> Result<Config, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        path: path.to_owned(),
        source,
    })?;
    parse(&text, path)
}

/// The 1-based line on which dotted `key` is set: its last part, as a
/// `key = ...` line under the `[table]` header of the other parts. Good for
/// the flat tables a config uses; None if not found (a default was bad).
fn line_of_key(text: &str, key: &str) -> Option<usize> {
    let (table, leaf) = match key.rsplit_once('.') {
        Some((t, l)) => (t, l),
        None => ("", key),
    };
    let mut current = String::new();
    for (i, line) in text.lines().enumerate() {
        let l = line.trim();
        if let Some(h) = l.strip_prefix('[').and_then(|h| h.split(']').next()) {
            current = h.trim().to_owned();
            continue;
        }
        if current == table
            && let Some((k, _)) = l.split_once('=')
            && k.trim().trim_matches('"') == leaf
        {
            return Some(i + 1);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_err(text: &str, needles: &[&str]) {
        let err = parse(text, Path::new("test.toml")).unwrap_err().to_string();
        for n in needles {
            assert!(err.contains(n), "{n:?} not in {err:?}");
        }
    }

    #[test]
    fn empty_file_is_the_defaults() {
        let c = parse("", Path::new("x")).unwrap();
        assert_eq!(c.raw, RawConfig::default());
    }

    #[test]
    fn unknown_key_is_an_error_with_its_line() {
        check_err(
            "[speech]\nrate = 200\nvoise = \"en\"\n",
            &["test.toml", "line 3", "voise"],
        );
    }

    #[test]
    fn unknown_section_is_an_error() {
        check_err("[speach]\nrate = 200\n", &["speach", "line 1"]);
    }

    #[test]
    fn wrong_type_is_an_error_with_its_line() {
        check_err("\n[speech]\nrate = \"fast\"\n", &["line 3", "rate"]);
    }

    #[test]
    fn out_of_range_value_names_key_and_line() {
        check_err(
            "[site]\npath = \"/x\"\n\n[speech]\n# fast\nrate = 2000\n",
            &["`speech.rate`", "line 6", "2000"],
        );
        check_err(
            "[decision]\nannounce_probability = 0.3\n",
            &["`decision.announce_probability`", "line 2"],
        );
        check_err(
            "[capture.quality]\ndark_mean = -4.0\n",
            &["capture.quality.dark_mean", "line 2"],
        );
        check_err(
            "[pressure]\nenabled = \"on\"\nrate_hz = 0\n",
            &["`pressure.rate_hz`", "line 3"],
        );
        check_err("[pressure]\nenabled = \"maybe\"\n", &["line 2", "maybe"]);
        check_err("[pressure]\ndevise = \"bmp280\"\n", &["line 2", "devise"]);
    }

    #[test]
    fn missing_file_names_the_file() {
        let err = load(Path::new("/nonexistent/roomsense.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("/nonexistent/roomsense.toml"), "{err}");
    }

    #[test]
    fn key_lines_are_found_under_their_table() {
        let text = "[a]\nx = 1\n[b.c]\nx = 2\n";
        assert_eq!(line_of_key(text, "a.x"), Some(2));
        assert_eq!(line_of_key(text, "b.c.x"), Some(4));
        assert_eq!(line_of_key(text, "b.x"), None);
    }

    #[test]
    fn deeply_nested_values_are_an_error_not_a_stack_overflow() {
        for open in ["[", "{a="] {
            let text = format!("x = {}", open.repeat(100_000));
            assert!(parse(&text, Path::new("deep.toml")).is_err());
        }
    }

    proptest::proptest! {
        #![proptest_config(crate::fuzz::config())]
        #[test]
        fn fuzz_config_never_panics(text in crate::fuzz::outside_text(vec![
            include_str!("../config/roomsense.toml").to_owned(),
            "[daemon]\nmax_control_connections = 4\n[speech]\nrate = 170\n".to_owned(),
        ])) {
            let _ = parse(&text, Path::new("fuzz.toml"));
        }
    }
}
