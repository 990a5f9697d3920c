//! `landmarks.index`: each landmark's source, grouped by the place it is
//! of in the `landmarks.bin` it indexes, so a removal reads the landmarks
//! of the place it removes and nothing else of the site (a campus's
//! 200 MB of descriptors, or the 2 MB of every landmark's key).
//!
//! ```text
//! <site>/landmarks.index   RSLMINDX container, version 2:
//!   base      u64 length, u32 checksum of the landmarks.bin indexed
//!   places    u32 P, the base's places
//!   P entries u64 offset (from the first block), u32 bytes, u32 landmarks,
//!             u32 checksum of the block
//!   u32       checksum of the above (base to the last entry)
//!   P blocks  per landmark of the place: its index in the base (u32,
//!             increasing) and its source (string)
//! ```
//!
//! The directory is read whole (20 bytes a place, what the places at the
//! head of `landmarks.bin` cost too) and one block per place asked for,
//! each checked against its own checksum: the container's checksum covers
//! the whole file, which a removal does not read.
//!
//! It is not a commit point and holds nothing the base does not: it is
//! removed before every whole write of `landmarks.bin` and written after
//! it, and kept in the history with its base (an undo restores both). One
//! missing, damaged or naming another base (a crash between the two) is
//! read past: the keys are then read from the base, and the index written
//! again under the writer's lock.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use super::binfile::{self, Decode, FileError, HEADER_LEN, Header, Reader, Stamp, Writer};

pub const INDEX_FILE: &str = "landmarks.index";
const INDEX_MAGIC: &[u8; 8] = b"RSLMINDX";
const INDEX_VERSION: u32 = 2;
/// Bytes of the directory before its entries: the base's stamp and P.
const DIRECTORY_HEAD: usize = 8 + 4 + 4;
const ENTRY_LEN: usize = 8 + 4 + 4 + 4;

/// A landmark of a place, as a removal needs it: where it is in the base
/// and what it was recorded from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Indexed {
    pub index: u32,
    pub source: String,
}

/// Where one place's block is, and what it holds.
#[derive(Debug, Clone, Copy)]
struct Entry {
    offset: u64,
    len: u32,
    count: u32,
    crc: u32,
}

/// The index of one base, its directory read: each place's landmarks read
/// when asked for.
#[derive(Debug, Clone)]
pub struct Directory {
    path: PathBuf,
    /// File offset of the first block.
    blocks_at: u64,
    entries: Vec<Entry>,
    base_count: u32,
}

/// Remove the index (before the base it indexes is written again).
pub fn remove(dir: &Path) -> Result<(), FileError> {
    binfile::remove_durably(&dir.join(INDEX_FILE))
}

/// Write the index of the base `base` (whose header is `shape`): its
/// landmarks grouped by place, as [`grouped`] groups them.
pub fn write(
    dir: &Path,
    base: Stamp,
    shape: &Header,
    of_place: &[Vec<Indexed>],
) -> Result<(), FileError> {
    let mut blocks = Writer::default();
    let mut directory = Writer::default();
    directory.u64(base.len);
    directory.u32(base.crc);
    directory.u32(of_place.len() as u32);
    for block in of_place {
        let start = blocks.buf.len();
        for l in block {
            blocks.u32(l.index);
            blocks.str(&l.source);
        }
        directory.u64(start as u64);
        directory.u32((blocks.buf.len() - start) as u32);
        directory.u32(block.len() as u32);
        directory.u32(crc32fast::hash(&blocks.buf[start..]));
    }
    let directory_crc = crc32fast::hash(&directory.buf);
    directory.u32(directory_crc);
    directory.buf.extend_from_slice(&blocks.buf);
    let header = Header {
        magic: *INDEX_MAGIC,
        version: INDEX_VERSION,
        count: of_place.iter().map(Vec::len).sum::<usize>() as u32,
        ..*shape
    };
    binfile::write_atomic(
        &dir.join(INDEX_FILE),
        &binfile::encode(&header, &directory.buf),
    )
}

/// The directory of the index of the base `base` (`count` landmarks of
/// `places` places), or `None` when there is none of it that reads whole
/// (said at debug level: the caller reads the base instead).
pub fn open(dir: &Path, base: Stamp, count: u32, places: usize) -> Option<Directory> {
    let path = dir.join(INDEX_FILE);
    let parsed = binfile::read_head(&path, INDEX_MAGIC, INDEX_VERSION, |header, r| {
        parse_directory(header, r, base, count, places).map_err(|reason| FileError::Payload {
            path: path.clone(),
            reason,
        })
    });
    match parsed {
        Ok((_, (entries, directory_len), _)) => Some(Directory {
            path,
            blocks_at: (HEADER_LEN + directory_len) as u64,
            entries,
            base_count: count,
        }),
        Err(reason) => {
            not_used(&path, &reason);
            None
        }
    }
}

fn not_used(path: &Path, reason: &dyn std::fmt::Display) {
    tracing::debug!(path = %path.display(), %reason, "not using the landmarks' index");
}

/// The entries and the directory's length in bytes, checked: its checksum,
/// the base it names, and blocks that lie in the file and hold `count`
/// landmarks in all.
fn parse_directory(
    header: &Header,
    r: &mut binfile::StreamReader,
    base: Stamp,
    count: u32,
    places: usize,
) -> Result<(Vec<Entry>, usize), String> {
    let head = r.take_owned(DIRECTORY_HEAD)?;
    let mut h = Reader::new(&head);
    let indexed = Stamp {
        len: h.u64()?,
        crc: h.u32()?,
    };
    let indexed_places = h.u32()? as usize;
    if indexed != base || header.count != count || indexed_places != places {
        return Err("it indexes another landmarks.bin".into());
    }
    let body_len = places
        .checked_mul(ENTRY_LEN)
        .filter(|&n| n <= r.remaining())
        .ok_or("its directory is longer than the file")?;
    let body = r.take_owned(body_len)?;
    let stored = r.u32()?;
    let mut crc = crc32fast::Hasher::new();
    crc.update(&head);
    crc.update(&body);
    if crc.finalize() != stored {
        return Err("its directory's checksum does not match".into());
    }
    let blocks_len = r.remaining() as u64;
    let mut b = Reader::new(&body);
    let mut entries = Vec::with_capacity(places);
    let mut total = 0u64;
    for _ in 0..places {
        let e = Entry {
            offset: b.u64()?,
            len: b.u32()?,
            count: b.u32()?,
            crc: b.u32()?,
        };
        if e.offset
            .checked_add(u64::from(e.len))
            .is_none_or(|end| end > blocks_len)
        {
            return Err("a block lies past the file's end".into());
        }
        total += u64::from(e.count);
        entries.push(e);
    }
    if total != u64::from(count) {
        return Err(format!(
            "its blocks hold {total} landmarks, the base {count}"
        ));
    }
    Ok((entries, DIRECTORY_HEAD + body_len + 4))
}

impl Directory {
    /// How many landmarks of the base are of its place `place`.
    pub fn count(&self, place: usize) -> u32 {
        self.entries.get(place).map_or(0, |e| e.count)
    }

    /// The landmarks of the base's place `place` (increasing indices), or
    /// `None` when its block does not read whole and checked.
    pub fn block(&self, place: usize) -> Option<Vec<Indexed>> {
        let entry = *self.entries.get(place)?;
        match self.read_block(entry) {
            Ok(block) => Some(block),
            Err(reason) => {
                not_used(&self.path, &format!("place {place}'s block: {reason}"));
                None
            }
        }
    }

    fn read_block(&self, entry: Entry) -> Result<Vec<Indexed>, String> {
        let mut bytes = vec![0; entry.len as usize];
        File::open(&self.path)
            .and_then(|mut f| {
                f.seek(SeekFrom::Start(self.blocks_at + entry.offset))?;
                f.read_exact(&mut bytes)
            })
            .map_err(|e| format!("cannot read: {e}"))?;
        if crc32fast::hash(&bytes) != entry.crc {
            return Err("its checksum does not match".into());
        }
        let mut r = Reader::new(&bytes);
        let mut block = Vec::with_capacity(entry.count as usize);
        for _ in 0..entry.count {
            let index = r.u32()?;
            if index >= self.base_count || block.last().is_some_and(|l: &Indexed| l.index >= index)
            {
                return Err(format!("landmark {index} out of order or range"));
            }
            block.push(Indexed {
                index,
                source: r.str()?,
            });
        }
        r.finish()?;
        Ok(block)
    }
}

/// A base's landmarks grouped by place, from their `(place, source)` keys
/// in order (`places` places; a key naming a place past them is left out,
/// and the index then holds fewer landmarks than its base: not used).
pub fn grouped<'a>(places: usize, keys: impl Iterator<Item = (u32, &'a str)>) -> Vec<Vec<Indexed>> {
    let mut blocks = vec![Vec::new(); places];
    for (index, (place, source)) in (0u32..).zip(keys) {
        if let Some(block) = blocks.get_mut(place as usize) {
            block.push(Indexed {
                index,
                source: source.to_owned(),
            });
        }
    }
    blocks
}
