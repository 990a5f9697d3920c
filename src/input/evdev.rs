//! The kernel's input event ABI (`linux/input.h`): what a read() of
//! `/dev/input/eventN` returns, and the names of the keys a config may bind.
//!
//! Each event is a `struct input_event`: a `struct timeval` (seconds and
//! microseconds, each a `long`), `__u16 type`, `__u16 code`, `__s32 value`:
//! 24 bytes where `long` is 64 bits (amd64, arm64: the boards this runs on),
//! 16 bytes on a 32-bit ABI. Only `EV_KEY` events matter here: value 1 is a
//! press, 0 a release, 2 the keyboard's autorepeat (ignored: a held key is
//! a long press, not many presses).
//!
//! Pure: decoding and encoding bytes, no I/O (the reader is
//! [`super::thread`]). Encoding exists so that tests and the demo can make
//! event streams exactly as the kernel writes them.

/// `EV_KEY`: keys and buttons.
pub const EV_KEY: u16 = 0x01;
/// `EV_SYN`: the end of one report (sent after each key event).
pub const EV_SYN: u16 = 0x00;

/// Bytes of one `struct input_event` on this ABI.
pub const EVENT_SIZE: usize = if cfg!(target_pointer_width = "64") {
    24
} else {
    16
};
const LONG: usize = EVENT_SIZE / 2 - 4;

/// One decoded input event.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputEvent {
    /// The kernel's time stamp in seconds (CLOCK_REALTIME unless the device
    /// was switched to another clock).
    pub time: f64,
    pub kind: u16,
    pub code: u16,
    pub value: i32,
}

/// What a key event says about its key.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyChange {
    Pressed,
    Released,
    /// The kernel's autorepeat while the key is held.
    Repeated,
}

impl InputEvent {
    /// A key event (`EV_KEY`) at `time`.
    pub fn key(time: f64, code: u16, change: KeyChange) -> InputEvent {
        let value = match change {
            KeyChange::Released => 0,
            KeyChange::Pressed => 1,
            KeyChange::Repeated => 2,
        };
        InputEvent {
            time,
            kind: EV_KEY,
            code,
            value,
        }
    }

    /// The `EV_SYN` report separator the kernel sends after each change.
    pub fn syn(time: f64) -> InputEvent {
        InputEvent {
            time,
            kind: EV_SYN,
            code: 0,
            value: 0,
        }
    }

    /// Whether this is a key event, and which change.
    pub fn key_change(&self) -> Option<KeyChange> {
        if self.kind != EV_KEY {
            return None;
        }
        match self.value {
            0 => Some(KeyChange::Released),
            1 => Some(KeyChange::Pressed),
            2 => Some(KeyChange::Repeated),
            _ => None,
        }
    }

    /// Decode one event from exactly [`EVENT_SIZE`] bytes.
    pub fn decode(bytes: &[u8; EVENT_SIZE]) -> InputEvent {
        let long = |at: usize| -> i64 {
            let mut b = [0u8; 8];
            b[..LONG].copy_from_slice(&bytes[at..at + LONG]);
            // Sign-extend a 32-bit long.
            if LONG == 4 {
                i64::from(i32::from_ne_bytes([b[0], b[1], b[2], b[3]]))
            } else {
                i64::from_ne_bytes(b)
            }
        };
        let at = 2 * LONG;
        let sec = long(0);
        let usec = long(LONG);
        InputEvent {
            time: sec as f64 + usec as f64 * 1e-6,
            kind: u16::from_ne_bytes([bytes[at], bytes[at + 1]]),
            code: u16::from_ne_bytes([bytes[at + 2], bytes[at + 3]]),
            value: i32::from_ne_bytes([bytes[at + 4], bytes[at + 5], bytes[at + 6], bytes[at + 7]]),
        }
    }

    /// The bytes the kernel would write for this event.
    pub fn encode(&self) -> [u8; EVENT_SIZE] {
        let mut out = [0u8; EVENT_SIZE];
        let sec = self.time.floor();
        let usec = ((self.time - sec) * 1e6).round().min(999_999.0);
        let (sec, usec) = (sec as i64, usec as i64);
        if LONG == 4 {
            out[..4].copy_from_slice(&(sec as i32).to_ne_bytes());
            out[4..8].copy_from_slice(&(usec as i32).to_ne_bytes());
        } else {
            out[..8].copy_from_slice(&sec.to_ne_bytes());
            out[8..16].copy_from_slice(&usec.to_ne_bytes());
        }
        let at = 2 * LONG;
        out[at..at + 2].copy_from_slice(&self.kind.to_ne_bytes());
        out[at + 2..at + 4].copy_from_slice(&self.code.to_ne_bytes());
        out[at + 4..at + 8].copy_from_slice(&self.value.to_ne_bytes());
        out
    }
}

/// Splits a byte stream (reads of any size) into whole events.
#[derive(Debug, Default)]
pub struct EventDecoder {
    partial: Vec<u8>,
}

impl EventDecoder {
    /// Append `bytes` and return the events they complete. The kernel
    /// returns whole events per read(); a pipe or a file replayed in chunks
    /// may not, so a partial event waits for the rest.
    pub fn push(&mut self, bytes: &[u8]) -> Vec<InputEvent> {
        self.partial.extend_from_slice(bytes);
        let whole = self.partial.len() / EVENT_SIZE * EVENT_SIZE;
        let events = self.partial[..whole]
            .chunks_exact(EVENT_SIZE)
            .filter_map(|c| c.try_into().ok().map(InputEvent::decode))
            .collect();
        self.partial.drain(..whole);
        events
    }
}

/// Key and button names of `linux/input-event-codes.h` a config may bind,
/// with their codes: the keys gpio-keys boards, keypads, media remotes and
/// presentation clickers send. (A config may also give a code as a number.)
pub const KEY_NAMES: &[(&str, u16)] = &[
    ("KEY_ESC", 1),
    ("KEY_1", 2),
    ("KEY_2", 3),
    ("KEY_3", 4),
    ("KEY_4", 5),
    ("KEY_5", 6),
    ("KEY_6", 7),
    ("KEY_7", 8),
    ("KEY_8", 9),
    ("KEY_9", 10),
    ("KEY_0", 11),
    ("KEY_MINUS", 12),
    ("KEY_EQUAL", 13),
    ("KEY_BACKSPACE", 14),
    ("KEY_TAB", 15),
    ("KEY_Q", 16),
    ("KEY_W", 17),
    ("KEY_E", 18),
    ("KEY_R", 19),
    ("KEY_T", 20),
    ("KEY_Y", 21),
    ("KEY_U", 22),
    ("KEY_I", 23),
    ("KEY_O", 24),
    ("KEY_P", 25),
    ("KEY_ENTER", 28),
    ("KEY_A", 30),
    ("KEY_S", 31),
    ("KEY_D", 32),
    ("KEY_F", 33),
    ("KEY_G", 34),
    ("KEY_H", 35),
    ("KEY_J", 36),
    ("KEY_K", 37),
    ("KEY_L", 38),
    ("KEY_Z", 44),
    ("KEY_X", 45),
    ("KEY_C", 46),
    ("KEY_V", 47),
    ("KEY_B", 48),
    ("KEY_N", 49),
    ("KEY_M", 50),
    ("KEY_KPASTERISK", 55),
    ("KEY_SPACE", 57),
    ("KEY_F1", 59),
    ("KEY_F2", 60),
    ("KEY_F3", 61),
    ("KEY_F4", 62),
    ("KEY_F5", 63),
    ("KEY_F6", 64),
    ("KEY_F7", 65),
    ("KEY_F8", 66),
    ("KEY_F9", 67),
    ("KEY_F10", 68),
    ("KEY_KP7", 71),
    ("KEY_KP8", 72),
    ("KEY_KP9", 73),
    ("KEY_KPMINUS", 74),
    ("KEY_KP4", 75),
    ("KEY_KP5", 76),
    ("KEY_KP6", 77),
    ("KEY_KPPLUS", 78),
    ("KEY_KP1", 79),
    ("KEY_KP2", 80),
    ("KEY_KP3", 81),
    ("KEY_KP0", 82),
    ("KEY_KPDOT", 83),
    ("KEY_F11", 87),
    ("KEY_F12", 88),
    ("KEY_KPENTER", 96),
    ("KEY_KPSLASH", 98),
    ("KEY_HOME", 102),
    ("KEY_UP", 103),
    ("KEY_PAGEUP", 104),
    ("KEY_LEFT", 105),
    ("KEY_RIGHT", 106),
    ("KEY_END", 107),
    ("KEY_DOWN", 108),
    ("KEY_PAGEDOWN", 109),
    ("KEY_INSERT", 110),
    ("KEY_DELETE", 111),
    ("KEY_MUTE", 113),
    ("KEY_VOLUMEDOWN", 114),
    ("KEY_VOLUMEUP", 115),
    ("KEY_POWER", 116),
    ("KEY_PAUSE", 119),
    ("KEY_HELP", 138),
    ("KEY_MENU", 139),
    ("KEY_PROG1", 148),
    ("KEY_PROG2", 149),
    ("KEY_BACK", 158),
    ("KEY_NEXTSONG", 163),
    ("KEY_PLAYPAUSE", 164),
    ("KEY_PREVIOUSSONG", 165),
    ("KEY_STOPCD", 166),
    ("KEY_PROG3", 202),
    ("KEY_PROG4", 203),
    ("KEY_PLAY", 207),
    ("BTN_0", 0x100),
    ("BTN_1", 0x101),
    ("BTN_2", 0x102),
    ("BTN_3", 0x103),
    ("BTN_4", 0x104),
    ("BTN_5", 0x105),
    ("BTN_6", 0x106),
    ("BTN_7", 0x107),
    ("BTN_8", 0x108),
    ("BTN_9", 0x109),
    ("BTN_LEFT", 0x110),
    ("BTN_RIGHT", 0x111),
    ("BTN_MIDDLE", 0x112),
    ("KEY_OK", 0x160),
    ("KEY_SELECT", 0x161),
    ("KEY_INFO", 0x166),
];

/// The largest key code the kernel has (`KEY_MAX`).
pub const KEY_MAX: u16 = 0x2ff;

/// The code of a key named in a config: a name of [`KEY_NAMES`] (case
/// insensitive, `KEY_` optional: "enter", "KEY_ENTER") or a number.
pub fn key_code(name: &str) -> Option<u16> {
    let n = name.trim();
    if let Ok(code) = n.parse::<u16>() {
        return (code <= KEY_MAX).then_some(code);
    }
    let upper = n.to_ascii_uppercase();
    KEY_NAMES
        .iter()
        .find(|(k, _)| *k == upper || k.strip_prefix("KEY_") == Some(upper.as_str()))
        .map(|&(_, code)| code)
}

/// The name of a key code, for logs ("KEY_ENTER"), or its number.
pub fn key_name(code: u16) -> String {
    KEY_NAMES
        .iter()
        .find(|&&(_, c)| c == code)
        .map_or_else(|| code.to_string(), |(n, _)| (*n).to_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn events_round_trip_through_the_kernel_layout() {
        let events = [
            InputEvent::key(1_765_000_000.25, 28, KeyChange::Pressed),
            InputEvent::syn(1_765_000_000.25),
            InputEvent::key(1_765_000_000.5, 28, KeyChange::Released),
        ];
        let bytes: Vec<u8> = events.iter().flat_map(InputEvent::encode).collect();
        assert_eq!(bytes.len(), 3 * EVENT_SIZE);
        let mut decoder = EventDecoder::default();
        // Byte by byte: a partial event waits for the rest.
        let mut decoded = Vec::new();
        for b in &bytes {
            decoded.extend(decoder.push(std::slice::from_ref(b)));
        }
        assert_eq!(decoded, events);
        assert_eq!(decoded[0].key_change(), Some(KeyChange::Pressed));
        assert_eq!(decoded[1].key_change(), None);
        assert_eq!(decoded[2].key_change(), Some(KeyChange::Released));
    }

    #[test]
    fn the_layout_is_the_kernels() {
        // struct input_event { struct timeval time; __u16 type; __u16 code; __s32 value; }
        let e = InputEvent {
            time: 3.000_004,
            kind: 1,
            code: 0x73,
            value: 2,
        };
        let b = e.encode();
        if EVENT_SIZE == 24 {
            assert_eq!(&b[..8], &3i64.to_ne_bytes());
            assert_eq!(&b[8..16], &4i64.to_ne_bytes());
        }
        let at = EVENT_SIZE - 8;
        assert_eq!(&b[at..at + 2], &1u16.to_ne_bytes());
        assert_eq!(&b[at + 2..at + 4], &0x73u16.to_ne_bytes());
        assert_eq!(&b[at + 4..], &2i32.to_ne_bytes());
    }

    #[test]
    fn key_names_parse_loosely_and_print_exactly() {
        assert_eq!(key_code("KEY_ENTER"), Some(28));
        assert_eq!(key_code("enter"), Some(28));
        assert_eq!(key_code("VolumeUp"), Some(115));
        assert_eq!(key_code("BTN_0"), Some(0x100));
        assert_eq!(key_code("352"), Some(352));
        assert_eq!(key_code("KEY_ENTRE"), None);
        assert_eq!(key_code("70000"), None);
        assert_eq!(key_name(164), "KEY_PLAYPAUSE");
        assert_eq!(key_name(600), "600");
    }

    /// The table agrees with the kernel's header where the machine has it
    /// (linux-libc-dev, which gcc pulls in on Debian).
    #[test]
    fn key_codes_match_the_kernel_header() {
        let Ok(header) = std::fs::read_to_string("/usr/include/linux/input-event-codes.h") else {
            eprintln!("no /usr/include/linux/input-event-codes.h; skipped");
            return;
        };
        for (name, code) in KEY_NAMES {
            let defined = header.lines().find_map(|l| {
                let mut w = l.split_whitespace();
                (w.next() == Some("#define") && w.next() == Some(name))
                    .then(|| w.next().unwrap_or("").to_owned())
            });
            let value = defined.unwrap_or_else(|| panic!("{name} is not in the header"));
            let parsed = match value.strip_prefix("0x") {
                Some(hex) => u16::from_str_radix(hex, 16).unwrap(),
                None => value.parse().unwrap(),
            };
            assert_eq!(parsed, *code, "{name}");
        }
    }
}
