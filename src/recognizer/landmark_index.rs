//! `landmarks.index`: each landmark's place and source, in the order of
//! the `landmarks.bin` it indexes, so a removal finds a place's landmarks
//! without reading their descriptors (a campus's 200 MB).
//!
//! ```text
//! <site>/landmarks.index   RSLMINDX container: the base's stamp (length,
//!                          checksum), then per landmark its place (u32)
//!                          and source (string)
//! ```
//!
//! It is not a commit point and holds nothing the base does not: it is
//! removed before every whole write of `landmarks.bin` and written after
//! it, and kept in the history with its base (an undo restores both). One
//! missing, damaged or naming another base (a crash between the two) is
//! ignored: the keys are then read from the base, and the index written
//! again under the writer's lock.

use std::path::Path;

use super::binfile::{self, Decode, FileError, Header, Reader, Stamp, Writer};

pub const INDEX_FILE: &str = "landmarks.index";
const INDEX_MAGIC: &[u8; 8] = b"RSLMINDX";
const INDEX_VERSION: u32 = 1;

/// What a removal needs of a landmark.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Key {
    pub place: u32,
    pub source: String,
}

/// Remove the index (before the base it indexes is written again).
pub fn remove(dir: &Path) -> Result<(), FileError> {
    binfile::remove_durably(&dir.join(INDEX_FILE))
}

/// Write the index of the base `base` (whose header is `shape`).
pub fn write<'a>(
    dir: &Path,
    base: Stamp,
    shape: &Header,
    keys: impl ExactSizeIterator<Item = (u32, &'a str)>,
) -> Result<(), FileError> {
    let header = Header {
        magic: *INDEX_MAGIC,
        version: INDEX_VERSION,
        count: keys.len() as u32,
        ..*shape
    };
    let mut w = Writer::default();
    w.u64(base.len);
    w.u32(base.crc);
    for (place, source) in keys {
        w.u32(place);
        w.str(source);
    }
    binfile::write_atomic(&dir.join(INDEX_FILE), &binfile::encode(&header, &w.buf))
}

/// The keys of the base `base` (`count` landmarks), or `None` when there
/// is no index of it that reads whole (said at debug level: the caller
/// reads the base instead).
pub fn read(dir: &Path, base: Stamp, count: u32) -> Option<Vec<Key>> {
    let path = dir.join(INDEX_FILE);
    let parsed = binfile::read(&path, INDEX_MAGIC, INDEX_VERSION)
        .map_err(|e| e.to_string())
        .and_then(|(header, payload)| {
            let mut r = Reader::new(&payload);
            let indexed = Stamp {
                len: r.u64()?,
                crc: r.u32()?,
            };
            if indexed != base || header.count != count {
                return Err("it indexes another landmarks.bin".into());
            }
            let keys = (0..count)
                .map(|_| {
                    Ok(Key {
                        place: r.u32()?,
                        source: r.str()?,
                    })
                })
                .collect::<Result<Vec<_>, String>>()?;
            r.finish()?;
            Ok(keys)
        });
    match parsed {
        Ok(keys) => Some(keys),
        Err(reason) => {
            tracing::debug!(path = %path.display(), %reason, "not using the landmarks' index");
            None
        }
    }
}
