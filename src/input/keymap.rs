//! Key presses to actions: which key does what, and a long press.
//!
//! A key bound only to a short press acts on the press itself (the
//! quickest answer). A key that also has a long-press action acts on
//! release (short) or once it has been held for `long_press` (long), which
//! the kernel's autorepeat or the release tells, whichever comes first.
//! Times are the kernel's event time stamps, so a recorded stream behaves
//! as it did live.

use std::collections::{BTreeMap, HashMap};
use std::time::Duration;

use super::Action;
use super::evdev::{InputEvent, KeyChange};

/// Which key code does what.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeyMap {
    pub short: BTreeMap<u16, Action>,
    pub long: BTreeMap<u16, Action>,
    pub long_press: Duration,
}

/// A key press that asks for an action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Press {
    pub key: u16,
    pub action: Action,
    pub long: bool,
}

/// Tracks held keys of one device.
#[derive(Debug, Clone)]
pub struct Presses {
    map: KeyMap,
    /// Keys with a long-press action, held since this time; `fired` once
    /// their long action went out (the release then does nothing).
    held: HashMap<u16, Held>,
}

#[derive(Debug, Clone, Copy)]
struct Held {
    since: f64,
    fired: bool,
}

impl Presses {
    pub fn new(map: KeyMap) -> Presses {
        Presses {
            map,
            held: HashMap::new(),
        }
    }

    /// The action `event` completes, if any.
    pub fn feed(&mut self, event: &InputEvent) -> Option<Press> {
        let change = event.key_change()?;
        let key = event.code;
        let long = self.map.long.get(&key).copied();
        let short = self.map.short.get(&key).copied();
        let press = |action, long| Press { key, action, long };
        match (change, long) {
            (KeyChange::Pressed, None) => short.map(|a| press(a, false)),
            (KeyChange::Pressed, Some(_)) => {
                self.held.insert(
                    key,
                    Held {
                        since: event.time,
                        fired: false,
                    },
                );
                None
            }
            (KeyChange::Repeated, Some(action)) => {
                let long_press = self.map.long_press;
                let h = self.held.get_mut(&key)?;
                if !h.fired && held_long(long_press, h.since, event.time) {
                    h.fired = true;
                    return Some(press(action, true));
                }
                None
            }
            (KeyChange::Repeated, None) => None,
            (KeyChange::Released, Some(action)) => {
                let h = self.held.remove(&key)?;
                if h.fired {
                    None
                } else if held_long(self.map.long_press, h.since, event.time) {
                    Some(press(action, true))
                } else {
                    short.map(|a| press(a, false))
                }
            }
            (KeyChange::Released, None) => None,
        }
    }

    /// A device that went away releases everything it held, silently.
    pub fn forget(&mut self) {
        self.held.clear();
    }
}

/// Held from `since` to `now` for at least `long_press`; a clock stepped
/// backwards makes a negative hold: a short press.
fn held_long(long_press: Duration, since: f64, now: f64) -> bool {
    now - since >= long_press.as_secs_f64()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::evdev::InputEvent;

    const ENTER: u16 = 28;
    const UP: u16 = 115;

    fn map() -> KeyMap {
        KeyMap {
            short: [(ENTER, Action::Where), (UP, Action::Louder)].into(),
            long: [(ENTER, Action::Status)].into(),
            long_press: Duration::from_millis(800),
        }
    }

    fn key(t: f64, code: u16, change: KeyChange) -> InputEvent {
        InputEvent::key(t, code, change)
    }

    #[test]
    fn a_key_without_a_long_action_acts_on_the_press() {
        let mut p = Presses::new(map());
        let got = p.feed(&key(1.0, UP, KeyChange::Pressed));
        assert_eq!(
            got,
            Some(Press {
                key: UP,
                action: Action::Louder,
                long: false
            })
        );
        assert_eq!(p.feed(&key(1.1, UP, KeyChange::Released)), None);
        assert_eq!(p.feed(&key(1.5, UP, KeyChange::Repeated)), None);
    }

    #[test]
    fn a_short_press_of_a_long_key_acts_on_release() {
        let mut p = Presses::new(map());
        assert_eq!(p.feed(&key(1.0, ENTER, KeyChange::Pressed)), None);
        let got = p.feed(&key(1.2, ENTER, KeyChange::Released)).unwrap();
        assert_eq!((got.action, got.long), (Action::Where, false));
    }

    #[test]
    fn a_long_press_acts_once_on_autorepeat_or_release() {
        let mut p = Presses::new(map());
        p.feed(&key(1.0, ENTER, KeyChange::Pressed));
        assert_eq!(p.feed(&key(1.5, ENTER, KeyChange::Repeated)), None);
        let got = p.feed(&key(1.85, ENTER, KeyChange::Repeated)).unwrap();
        assert_eq!((got.action, got.long), (Action::Status, true));
        assert_eq!(p.feed(&key(1.9, ENTER, KeyChange::Repeated)), None);
        assert_eq!(p.feed(&key(2.5, ENTER, KeyChange::Released)), None);
        // gpio-keys sends no autorepeat: the release tells.
        p.feed(&key(3.0, ENTER, KeyChange::Pressed));
        let got = p.feed(&key(4.0, ENTER, KeyChange::Released)).unwrap();
        assert_eq!((got.action, got.long), (Action::Status, true));
    }

    #[test]
    fn unbound_keys_other_events_and_stray_releases_do_nothing() {
        let mut p = Presses::new(map());
        assert_eq!(p.feed(&key(1.0, 30, KeyChange::Pressed)), None);
        assert_eq!(p.feed(&InputEvent::syn(1.0)), None);
        assert_eq!(p.feed(&key(1.0, ENTER, KeyChange::Released)), None);
        // Held when the device went away: its release never comes.
        p.feed(&key(2.0, ENTER, KeyChange::Pressed));
        p.forget();
        assert_eq!(p.feed(&key(9.0, ENTER, KeyChange::Released)), None);
    }

    #[test]
    fn a_clock_stepped_back_makes_a_short_press() {
        let mut p = Presses::new(map());
        p.feed(&key(100.0, ENTER, KeyChange::Pressed));
        let got = p.feed(&key(50.0, ENTER, KeyChange::Released)).unwrap();
        assert_eq!(got.action, Action::Where);
    }
}
