//! Test support: arbitrary-bytes inputs for the parsers of outside bytes.
//!
//! Each parser's module has a proptest that feeds it [`outside_bytes`]:
//! either random bytes or a valid example of its format with a few bytes
//! flipped, interesting integers (0, 1, 2^31 - 1, 2^32 - 1, ...) written over
//! it, a run of bytes inserted and the end cut off, which reaches far deeper
//! into a parser than random bytes do. The property is always the same: the
//! parser returns (`Ok` or a typed error) without panicking, aborting or
//! allocating more than the input justifies.
//!
//! CI runs [`cases`] (256 by default) per parser; a long run by hand:
//! `ROOMSENSE_FUZZ_CASES=1000000 cargo test --lib fuzz_`. A hang shows no
//! failing input; the video test writes each input to `$ROOMSENSE_FUZZ_LAST`
//! first, so the file left there is the one that hung.

use proptest::prelude::*;
use proptest::sample::Index;

/// Cases per parser: `ROOMSENSE_FUZZ_CASES`, or 256.
pub fn cases() -> u32 {
    std::env::var("ROOMSENSE_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(256)
}

/// A proptest config running [`cases`] cases with no persisted failures
/// file (the failing input is printed; add it to the module's corpus test).
pub fn config() -> ProptestConfig {
    ProptestConfig {
        cases: cases(),
        failure_persistence: None,
        max_shrink_iters: 2000,
        ..ProptestConfig::default()
    }
}

const INTERESTING: [u32; 10] = [
    0,
    1,
    2,
    0x7f,
    0xff,
    0xffff,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_fff0,
    0xffff_ffff,
];

#[derive(Debug, Clone)]
enum Edit {
    Flip(Index, u8),
    Int(Index, u8, bool),
    Insert(Index, Vec<u8>),
    Cut(Index),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        4 => (any::<Index>(), any::<u8>()).prop_map(|(i, b)| Edit::Flip(i, b)),
        3 => (any::<Index>(), 0..INTERESTING.len() as u8, any::<bool>())
            .prop_map(|(i, v, be)| Edit::Int(i, v, be)),
        1 => (any::<Index>(), prop::collection::vec(any::<u8>(), 1..32))
            .prop_map(|(i, b)| Edit::Insert(i, b)),
        1 => any::<Index>().prop_map(Edit::Cut),
    ]
}

fn apply(mut bytes: Vec<u8>, edits: &[Edit]) -> Vec<u8> {
    for e in edits {
        if bytes.is_empty() {
            break;
        }
        match e {
            Edit::Flip(i, b) => {
                let at = i.index(bytes.len());
                bytes[at] ^= b;
            }
            Edit::Int(i, v, be) => {
                let value = INTERESTING[usize::from(*v)];
                let raw = if *be {
                    value.to_be_bytes()
                } else {
                    value.to_le_bytes()
                };
                let at = i.index(bytes.len());
                for (k, b) in raw.iter().enumerate() {
                    if let Some(slot) = bytes.get_mut(at + k) {
                        *slot = *b;
                    }
                }
            }
            Edit::Insert(i, b) => {
                let at = i.index(bytes.len() + 1);
                bytes.splice(at..at, b.iter().copied());
            }
            Edit::Cut(i) => {
                let at = i.index(bytes.len() + 1);
                bytes.truncate(at);
            }
        }
    }
    bytes
}

/// Random bytes, or one of `seeds` (valid inputs) with a few edits.
pub fn outside_bytes(seeds: Vec<Vec<u8>>) -> impl Strategy<Value = Vec<u8>> {
    let mutated = (
        prop::sample::select(seeds),
        prop::collection::vec(edit(), 1..6),
    )
        .prop_map(|(seed, edits)| apply(seed, &edits));
    prop_oneof![
        1 => prop::collection::vec(any::<u8>(), 0..256),
        6 => mutated,
    ]
}

/// Text-ish inputs (configs, CSVs, control lines): random strings, or a
/// seed with edits, lossily back to UTF-8.
pub fn outside_text(seeds: Vec<String>) -> impl Strategy<Value = String> {
    prop_oneof![
        1 => any::<String>(),
        4 => outside_bytes(seeds.into_iter().map(String::into_bytes).collect())
            .prop_map(|b| String::from_utf8_lossy(&b).into_owned()),
    ]
}
