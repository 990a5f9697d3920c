//! The wearer's buttons: what a key press asks of the daemon.
//!
//! - [`Action`]: the things a wearer (a key) or a helper program (the
//!   control socket) can ask for; both name them the same way.
//! - [`evdev`]: the kernel's input event ABI and key names (pure).
//! - [`keymap`]: key presses to actions, with a long press.
//! - [`thread`]: one reading thread per configured device
//!   (`/dev/input/by-path/...`, or a device name), reopened when it comes
//!   back (hot-plug): a blocking read() costs nothing while no key is
//!   pressed, and inotify on `/dev/input` wakes it when a device appears.
//! - [`options`]: the `[input]` section.
//! - [`terminal`]: the same actions from a terminal's keys, for the demo.
//!
//! Invariants: a key press becomes at most one [`Action`]; a device that
//! fails or disappears is reported once and waited for, never fatal.

pub mod evdev;
pub mod keymap;
pub mod options;
pub mod terminal;
pub mod thread;

pub use keymap::{KeyMap, Press, Presses};
pub use options::{InputOptions, InputSpec};
pub use thread::{InputMsg, InputSink, spawn_devices};

/// What the wearer or a helper asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Action {
    /// Say where I am now.
    Where,
    /// Say the last announcement again, whatever it was.
    Repeat,
    Louder,
    Quieter,
    Faster,
    Slower,
    /// Stop announcing places (a quiet mode for a meeting); requests are
    /// still answered and problems still said.
    Pause,
    Resume,
    /// Pause if announcing, resume if paused: one key for both.
    PauseResume,
    /// Say the state: places, camera, and where, as surely as known.
    Status,
}

impl Action {
    pub const ALL: [Action; 10] = [
        Action::Where,
        Action::Repeat,
        Action::Louder,
        Action::Quieter,
        Action::Faster,
        Action::Slower,
        Action::Pause,
        Action::Resume,
        Action::PauseResume,
        Action::Status,
    ];

    /// The name a config and the control socket use.
    pub fn as_str(self) -> &'static str {
        match self {
            Action::Where => "where",
            Action::Repeat => "repeat",
            Action::Louder => "louder",
            Action::Quieter => "quieter",
            Action::Faster => "faster",
            Action::Slower => "slower",
            Action::Pause => "pause",
            Action::Resume => "resume",
            Action::PauseResume => "pause-resume",
            Action::Status => "status",
        }
    }

    /// The action named `name` (case insensitive; `_` or `-`).
    pub fn parse(name: &str) -> Option<Action> {
        let n = name.trim().to_ascii_lowercase().replace('_', "-");
        Action::ALL.into_iter().find(|a| a.as_str() == n)
    }

    /// Every name, for error messages.
    pub fn names() -> String {
        Action::ALL.map(Action::as_str).join(", ")
    }
}

impl std::fmt::Display for Action {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn action_names_round_trip() {
        for a in Action::ALL {
            assert_eq!(Action::parse(a.as_str()), Some(a));
        }
        assert_eq!(Action::parse(" Pause_Resume "), Some(Action::PauseResume));
        assert_eq!(Action::parse("lauder"), None);
    }
}
