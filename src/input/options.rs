//! The `[input]` section: which input devices are the wearer's buttons and
//! which key does what.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::Action;
use super::evdev::{key_code, key_name};
use super::keymap::KeyMap;
use crate::options::InvalidValue;

/// `[input]` as written in the config.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InputOptions {
    /// The wearer's buttons: input device paths (a stable
    /// `/dev/input/by-path/...` or `/dev/input/by-id/...` link, or
    /// `/dev/input/eventN`) or device names as the kernel reports them
    /// (`cat /sys/class/input/event*/device/name`, e.g. `"gpio-keys"`).
    /// Default: none.
    pub devices: Vec<String>,
    /// How long a key is held to make a long press, in ms. Default 800.
    pub long_press_ms: i64,
    /// Key name -> action of a short press; replaces the default table
    /// when given (see `config/roomsense.toml`).
    pub keys: Option<BTreeMap<String, String>>,
    /// Key name -> action of a long press; replaces the default table when
    /// given.
    pub long_keys: Option<BTreeMap<String, String>>,
}

/// The default long press: longer than a deliberate click (~100-200 ms),
/// short enough not to feel stuck.
pub const DEFAULT_LONG_PRESS_MS: i64 = 800;

/// The default short presses: the keys a gpio-keys board, a numeric
/// keypad, a media remote or a presentation clicker sends, so that most
/// button devices work unconfigured.
pub const DEFAULT_KEYS: &[(&str, Action)] = &[
    ("KEY_ENTER", Action::Where),
    ("KEY_KPENTER", Action::Where),
    ("KEY_SPACE", Action::Where),
    ("KEY_OK", Action::Where),
    ("KEY_SELECT", Action::Where),
    ("BTN_0", Action::Where),
    ("KEY_KP5", Action::Where),
    ("KEY_BACKSPACE", Action::Repeat),
    ("KEY_BACK", Action::Repeat),
    ("KEY_R", Action::Repeat),
    ("BTN_1", Action::Repeat),
    ("KEY_KP0", Action::Repeat),
    ("KEY_VOLUMEUP", Action::Louder),
    ("KEY_KPPLUS", Action::Louder),
    ("KEY_UP", Action::Louder),
    ("KEY_KP8", Action::Louder),
    ("KEY_VOLUMEDOWN", Action::Quieter),
    ("KEY_KPMINUS", Action::Quieter),
    ("KEY_DOWN", Action::Quieter),
    ("KEY_KP2", Action::Quieter),
    ("KEY_NEXTSONG", Action::Faster),
    ("KEY_RIGHT", Action::Faster),
    ("KEY_PAGEDOWN", Action::Faster),
    ("KEY_KP6", Action::Faster),
    ("KEY_PREVIOUSSONG", Action::Slower),
    ("KEY_LEFT", Action::Slower),
    ("KEY_PAGEUP", Action::Slower),
    ("KEY_KP4", Action::Slower),
    ("KEY_PLAYPAUSE", Action::PauseResume),
    ("KEY_PAUSE", Action::PauseResume),
    ("KEY_MUTE", Action::PauseResume),
    ("KEY_P", Action::PauseResume),
    ("KEY_INFO", Action::Status),
    ("KEY_I", Action::Status),
];

/// The default long presses: the "where" keys give the status.
pub const DEFAULT_LONG_KEYS: &[(&str, Action)] = &[
    ("KEY_ENTER", Action::Status),
    ("KEY_KPENTER", Action::Status),
    ("KEY_SPACE", Action::Status),
    ("KEY_OK", Action::Status),
    ("KEY_SELECT", Action::Status),
    ("BTN_0", Action::Status),
    ("KEY_KP5", Action::Status),
];

impl Default for InputOptions {
    fn default() -> Self {
        InputOptions {
            devices: Vec::new(),
            long_press_ms: DEFAULT_LONG_PRESS_MS,
            keys: None,
            long_keys: None,
        }
    }
}

/// One configured device.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DeviceSelector {
    Path(PathBuf),
    /// The kernel's name of the device (`/sys/class/input/eventN/device/name`).
    Name(String),
}

impl std::fmt::Display for DeviceSelector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DeviceSelector::Path(p) => write!(f, "{}", p.display()),
            DeviceSelector::Name(n) => write!(f, "the device named {n:?}"),
        }
    }
}

/// The validated `[input]` section.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InputSpec {
    pub devices: Vec<DeviceSelector>,
    pub map: KeyMap,
    /// Where device nodes are (`/dev/input`) and where the kernel describes
    /// them (`/sys/class/input`); tests point them at a fake tree.
    pub dev_root: PathBuf,
    pub sys_root: PathBuf,
}

impl InputOptions {
    pub fn validate(&self) -> Result<InputSpec, InvalidValue> {
        let devices = self
            .devices
            .iter()
            .map(|d| {
                let d = d.trim();
                if d.is_empty() {
                    Err(InvalidValue::new("devices", "holds an empty name"))
                } else if d.starts_with('/') {
                    Ok(DeviceSelector::Path(PathBuf::from(d)))
                } else {
                    Ok(DeviceSelector::Name(d.to_owned()))
                }
            })
            .collect::<Result<_, _>>()?;
        let ms = self.long_press_ms;
        if !(200..=5000).contains(&ms) {
            return Err(InvalidValue::new(
                "long_press_ms",
                format!("is {ms}, must be in 200..=5000"),
            ));
        }
        let defaults = |table: &[(&str, Action)]| -> BTreeMap<u16, Action> {
            table
                .iter()
                // Every default name is in the key table (a test says so).
                .filter_map(|&(k, a)| key_code(k).map(|code| (code, a)))
                .collect()
        };
        let short = match &self.keys {
            Some(t) => bindings("keys", t)?,
            None => defaults(DEFAULT_KEYS),
        };
        let long = match &self.long_keys {
            Some(t) => bindings("long_keys", t)?,
            None => defaults(DEFAULT_LONG_KEYS),
        };
        Ok(InputSpec {
            devices,
            map: KeyMap {
                short,
                long,
                long_press: Duration::from_millis(ms as u64),
            },
            dev_root: PathBuf::from("/dev/input"),
            sys_root: PathBuf::from("/sys/class/input"),
        })
    }
}

/// A `key = "action"` table, each name checked.
fn bindings(
    table: &str,
    entries: &BTreeMap<String, String>,
) -> Result<BTreeMap<u16, Action>, InvalidValue> {
    let mut out = BTreeMap::new();
    for (key, action) in entries {
        let Some(code) = key_code(key) else {
            return Err(InvalidValue::new(
                format!("{table}.{key}"),
                "is not a key name (e.g. KEY_ENTER, KEY_VOLUMEUP, BTN_0; see linux/input-event-codes.h) or a key code".to_owned(),
            ));
        };
        let Some(a) = Action::parse(action) else {
            return Err(InvalidValue::new(
                format!("{table}.{key}"),
                format!("is {action:?}, expected one of {}", Action::names()),
            ));
        };
        if let Some(previous) = out.insert(code, a)
            && previous != a
        {
            return Err(InvalidValue::new(
                format!("{table}.{key}"),
                format!("binds {} a second time", key_name(code)),
            ));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn options(text: &str) -> InputOptions {
        toml::from_str(text).unwrap()
    }

    #[test]
    fn the_defaults_bind_the_common_buttons() {
        let spec = InputOptions::default().validate().unwrap();
        assert!(spec.devices.is_empty());
        assert_eq!(spec.map.short.get(&28), Some(&Action::Where));
        assert_eq!(spec.map.long.get(&28), Some(&Action::Status));
        assert_eq!(spec.map.short.get(&115), Some(&Action::Louder));
        assert_eq!(spec.map.long_press, Duration::from_millis(800));
        // Every action but the explicit pause/resume has a default key.
        for a in Action::ALL {
            if !matches!(a, Action::Pause | Action::Resume) {
                assert!(spec.map.short.values().any(|&b| b == a), "{a}");
            }
        }
    }

    #[test]
    fn every_default_key_is_known_and_documented() {
        let shipped = include_str!("../../config/roomsense.toml");
        for (name, _) in DEFAULT_KEYS.iter().chain(DEFAULT_LONG_KEYS) {
            assert!(key_code(name).is_some(), "{name}");
            assert!(
                shipped.contains(name),
                "config/roomsense.toml does not list {name}"
            );
        }
    }

    #[test]
    fn devices_are_paths_or_names() {
        let spec =
            options("devices = [\"/dev/input/by-path/platform-gpio-keys-event\", \"gpio-keys\"]")
                .validate()
                .unwrap();
        assert_eq!(
            spec.devices,
            vec![
                DeviceSelector::Path("/dev/input/by-path/platform-gpio-keys-event".into()),
                DeviceSelector::Name("gpio-keys".into()),
            ]
        );
    }

    #[test]
    fn a_given_table_replaces_the_default_and_is_checked() {
        let spec = options("[keys]\nKEY_F1 = \"where\"\nenter = \"louder\"\n")
            .validate()
            .unwrap();
        assert_eq!(spec.map.short.len(), 2);
        assert_eq!(spec.map.short.get(&28), Some(&Action::Louder));
        let err = |text: &str| options(text).validate().unwrap_err().to_string();
        assert!(err("[keys]\nKEY_ENTRE = \"where\"").contains("keys.KEY_ENTRE"));
        assert!(err("[long_keys]\nKEY_ENTER = \"stats\"").contains("expected one of where"));
        assert!(err("[keys]\nenter = \"where\"\nKEY_ENTER = \"status\"").contains("second time"));
        assert!(err("long_press_ms = 50").contains("200..=5000"));
        assert!(err("devices = [\" \"]").contains("empty"));
    }
}
