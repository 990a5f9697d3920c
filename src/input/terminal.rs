//! The buttons from a terminal, for `roomsense demo --keys` and `replay
//! --keys`: each character of a line typed on standard input is one key
//! (`w` Enter asks "where am I?"), so a newcomer hears what the buttons do
//! without a keypad, and a script can press them through a pipe:
//! `(sleep 3; echo w; sleep 2; echo +) | roomsense demo --keys`.

use std::io::BufRead;
use std::thread::JoinHandle;

use super::Action;
use super::keymap::Press;
use super::thread::{InputMsg, InputSink};

/// The terminal's keys and what they do.
pub const TERMINAL_KEYS: &[(char, Action)] = &[
    ('w', Action::Where),
    ('r', Action::Repeat),
    ('+', Action::Louder),
    ('-', Action::Quieter),
    ('f', Action::Faster),
    ('s', Action::Slower),
    ('p', Action::PauseResume),
    ('i', Action::Status),
];

/// One line of help: "w where, r repeat, ...".
pub fn help() -> String {
    TERMINAL_KEYS
        .iter()
        .map(|(c, a)| format!("{c} {a}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The actions of one typed line, in order; unknown characters are skipped.
pub fn actions(line: &str) -> Vec<Action> {
    line.chars()
        .filter_map(|c| {
            let c = c.to_ascii_lowercase();
            TERMINAL_KEYS.iter().find(|(k, _)| *k == c).map(|&(_, a)| a)
        })
        .collect()
}

/// Read standard input on a thread ("keys") until it ends or the daemon
/// is gone.
pub fn spawn(send: impl InputSink) -> std::io::Result<JoinHandle<()>> {
    std::thread::Builder::new()
        .name("keys".into())
        .spawn(move || {
            for line in std::io::stdin().lock().lines() {
                let Ok(line) = line else { return };
                for action in actions(&line) {
                    let press = Press {
                        key: 0,
                        action,
                        long: false,
                    };
                    let msg = InputMsg::Press {
                        device: "terminal".into(),
                        press,
                    };
                    if !send(msg) {
                        return;
                    }
                }
            }
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_character_is_a_key() {
        assert_eq!(
            actions("w+x P"),
            vec![Action::Where, Action::Louder, Action::PauseResume]
        );
        assert!(help().starts_with("w where, r repeat, + louder"));
        // Every action a wearer has a key for is on the terminal too.
        for a in Action::ALL {
            if !matches!(a, Action::Pause | Action::Resume) {
                assert!(TERMINAL_KEYS.iter().any(|&(_, b)| b == a), "{a}");
            }
        }
    }
}
