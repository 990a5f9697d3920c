//! The container every binary file of a site uses, and atomic writes.
//!
//! Layout (all little-endian):
//!
//! ```text
//! magic        8 bytes   which file this is ("RSMODEL1", "RSLANDMK")
//! version      u32       format version of that file
//! kind         u16       descriptor kind code
//! reserved     u16       0
//! dim          u32       descriptor length
//! count        u32       rows (centroids, landmarks, ...)
//! fingerprint  u64       the codebook's fingerprint
//! payload_len  u64
//! payload      payload_len bytes
//! crc32        u32       of everything above
//! ```
//!
//! [`read`] checks, in order, size, magic, version, checksum, and returns the
//! header for the caller to compare with what it expects; every failure is
//! a typed error naming the file.
//!
//! [`write_atomic`] writes a temporary file beside the target, fsyncs it,
//! renames it over the target and fsyncs the folder: a crash or a full disk
//! leaves either the old file or the new one, never a half-written one.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::features::codebook::Fnv64;

/// Bytes before the payload.
pub const HEADER_LEN: usize = 8 + 4 + 2 + 2 + 4 + 4 + 8 + 8;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    pub magic: [u8; 8],
    pub version: u32,
    pub kind: u16,
    pub dim: u32,
    pub count: u32,
    pub fingerprint: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum FileError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path} is truncated: {len} bytes, expected {expected}")]
    Truncated {
        path: PathBuf,
        len: usize,
        expected: usize,
    },
    #[error("{path} is not a {expected} file (magic {found:?})")]
    Magic {
        path: PathBuf,
        expected: String,
        found: String,
    },
    #[error("{path} has format version {found}, this roomsense reads version {supported}")]
    Version {
        path: PathBuf,
        found: u32,
        supported: u32,
    },
    #[error("{path} is corrupt: checksum {found:#010x}, expected {expected:#010x}")]
    Checksum {
        path: PathBuf,
        found: u32,
        expected: u32,
    },
    #[error("{path} is corrupt: {reason}")]
    Payload { path: PathBuf, reason: String },
}

/// Serialise header + payload + checksum.
pub fn encode(header: &Header, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_LEN + payload.len() + 4);
    out.extend_from_slice(&header.magic);
    out.extend_from_slice(&header.version.to_le_bytes());
    out.extend_from_slice(&header.kind.to_le_bytes());
    out.extend_from_slice(&0u16.to_le_bytes());
    out.extend_from_slice(&header.dim.to_le_bytes());
    out.extend_from_slice(&header.count.to_le_bytes());
    out.extend_from_slice(&header.fingerprint.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(payload);
    let crc = crc32fast::hash(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// Parse bytes read from `path`, expecting `magic` at `version`.
pub fn decode<'a>(
    path: &Path,
    bytes: &'a [u8],
    magic: &[u8; 8],
    version: u32,
) -> Result<(Header, &'a [u8]), FileError> {
    let truncated = |expected| FileError::Truncated {
        path: path.to_owned(),
        len: bytes.len(),
        expected,
    };
    if bytes.len() < 8 || &bytes[..8] != magic {
        let found = String::from_utf8_lossy(&bytes[..bytes.len().min(8)]).into_owned();
        if bytes.len() < 8 && magic.starts_with(&bytes[..bytes.len()]) {
            return Err(truncated(HEADER_LEN + 4));
        }
        return Err(FileError::Magic {
            path: path.to_owned(),
            expected: String::from_utf8_lossy(magic).into_owned(),
            found,
        });
    }
    if bytes.len() < HEADER_LEN + 4 {
        return Err(truncated(HEADER_LEN + 4));
    }
    let mut r = Reader::new(&bytes[8..HEADER_LEN]);
    // The header slice is exactly HEADER_LEN - 8 bytes, so these reads succeed.
    let found_version = r.u32().unwrap_or(0);
    let kind = r.u16().unwrap_or(0);
    let _reserved = r.u16().unwrap_or(0);
    let dim = r.u32().unwrap_or(0);
    let count = r.u32().unwrap_or(0);
    let fingerprint = r.u64().unwrap_or(0);
    let payload_len = r.u64().unwrap_or(0);
    if found_version != version {
        return Err(FileError::Version {
            path: path.to_owned(),
            found: found_version,
            supported: version,
        });
    }
    let expected_len = usize::try_from(payload_len)
        .ok()
        .and_then(|p| p.checked_add(HEADER_LEN + 4))
        .unwrap_or(usize::MAX);
    if bytes.len() < expected_len {
        return Err(truncated(expected_len));
    }
    if bytes.len() > expected_len {
        return Err(FileError::Payload {
            path: path.to_owned(),
            reason: format!(
                "{} bytes after the end of the data",
                bytes.len() - expected_len
            ),
        });
    }
    let body = &bytes[..expected_len - 4];
    let stored = u32::from_le_bytes([
        bytes[expected_len - 4],
        bytes[expected_len - 3],
        bytes[expected_len - 2],
        bytes[expected_len - 1],
    ]);
    let computed = crc32fast::hash(body);
    if stored != computed {
        return Err(FileError::Checksum {
            path: path.to_owned(),
            found: stored,
            expected: computed,
        });
    }
    let header = Header {
        magic: *magic,
        version: found_version,
        kind,
        dim,
        count,
        fingerprint,
    };
    Ok((header, &body[HEADER_LEN..]))
}

/// Which version of a file was read: its length and stored checksum. What
/// is appended to a file names the version it follows (see
/// [`super::journal`]), so a rewritten file is told from the old one
/// without reading either again.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stamp {
    pub len: u64,
    pub crc: u32,
}

impl Stamp {
    /// The stamp of an encoded file (as [`encode`] made it).
    pub fn of(bytes: &[u8]) -> Stamp {
        let mut crc = [0u8; 4];
        if let Some(tail) = bytes.len().checked_sub(4).and_then(|at| bytes.get(at..)) {
            crc.copy_from_slice(tail);
        }
        Stamp {
            len: bytes.len() as u64,
            crc: u32::from_le_bytes(crc),
        }
    }
}

/// The whole length of the record at the start of `bytes`, from its header
/// (`None` if the header is cut off): for files that are a sequence of
/// records.
pub fn record_len(bytes: &[u8]) -> Option<usize> {
    let len = bytes.get(HEADER_LEN - 8..HEADER_LEN)?;
    let mut a = [0u8; 8];
    a.copy_from_slice(len);
    usize::try_from(u64::from_le_bytes(a))
        .ok()?
        .checked_add(HEADER_LEN + 4)
}

/// Read and check a whole file.
pub fn read(path: &Path, magic: &[u8; 8], version: u32) -> Result<(Header, Vec<u8>), FileError> {
    read_stamped(path, magic, version).map(|(h, payload, _)| (h, payload))
}

/// [`read`], and the [`Stamp`] of what was read.
pub fn read_stamped(
    path: &Path,
    magic: &[u8; 8],
    version: u32,
) -> Result<(Header, Vec<u8>, Stamp), FileError> {
    let bytes = std::fs::read(path).map_err(|source| FileError::Read {
        path: path.to_owned(),
        source,
    })?;
    let stamp = Stamp::of(&bytes);
    let (h, payload) = decode(path, &bytes, magic, version)?;
    let len = payload.len();
    // In place, not a copy: a site's model is tens of MB, and a reload
    // already holds the site in use.
    let mut bytes = bytes;
    bytes.truncate(HEADER_LEN + len);
    bytes.drain(..HEADER_LEN);
    Ok((h, bytes, stamp))
}

/// Replace `path` with `bytes` atomically (temp file, fsync, rename, fsync dir).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), FileError> {
    let err = |source| FileError::Write {
        path: path.to_owned(),
        source,
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(temporary_name(&name));
    let result = (|| {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        File::open(dir)?.sync_all()
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(err)
}

/// The temporary-file name [`write_atomic`] uses for `name`.
fn temporary_name(name: &str) -> String {
    format!(".{name}{TEMP_MARK}{}", std::process::id())
}

const TEMP_MARK: &str = ".tmp-";

/// Remove temporary files a killed [`write_atomic`] left in `dir`. Only call
/// it holding the folder's writer lock (no write can be in progress then).
pub fn remove_stale_temporaries(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') && name.contains(TEMP_MARK) {
            let p = e.path();
            match std::fs::remove_file(&p) {
                Ok(()) => {
                    tracing::info!(path = %p.display(), "removed the temporary file of an interrupted write")
                }
                Err(err) => {
                    tracing::warn!(path = %p.display(), cause = %err, "cannot remove a stale temporary file")
                }
            }
        }
    }
}

/// Little-endian payload writer: into `buf`, or (made with
/// [`Writer::hashing`]) only into a running FNV-1a hash of the same bytes,
/// so a fingerprint of a payload never holds the payload.
#[derive(Debug, Default)]
pub struct Writer {
    pub buf: Vec<u8>,
    hash: Option<Fnv64>,
}

impl Writer {
    /// A writer that keeps only the hash of what it is given.
    pub fn hashing() -> Writer {
        Writer {
            buf: Vec::new(),
            hash: Some(Fnv64::new()),
        }
    }

    /// The hash of everything written (of `buf` for a buffering writer).
    pub fn hash(&self) -> u64 {
        match &self.hash {
            Some(h) => h.finish(),
            None => {
                let mut h = Fnv64::new();
                h.write(&self.buf);
                h.finish()
            }
        }
    }

    fn put(&mut self, bytes: &[u8]) {
        match &mut self.hash {
            Some(h) => h.write(bytes),
            None => self.buf.extend_from_slice(bytes),
        }
    }

    pub fn u8(&mut self, v: u8) {
        self.put(&[v]);
    }
    pub fn u16(&mut self, v: u16) {
        self.put(&v.to_le_bytes());
    }
    pub fn u32(&mut self, v: u32) {
        self.put(&v.to_le_bytes());
    }
    pub fn u64(&mut self, v: u64) {
        self.put(&v.to_le_bytes());
    }
    pub fn f32(&mut self, v: f32) {
        self.put(&v.to_le_bytes());
    }
    pub fn f32s(&mut self, v: &[f32]) {
        self.u64(v.len() as u64);
        for x in v {
            self.f32(*x);
        }
    }
    pub fn i8s(&mut self, v: &[i8]) {
        self.u64(v.len() as u64);
        for &x in v {
            self.put(&x.to_le_bytes());
        }
    }
    pub fn str(&mut self, s: &str) {
        self.u32(s.len() as u32);
        self.put(s.as_bytes());
    }
}

/// Little-endian payload reader; every read says what it ran out of.
#[derive(Debug)]
pub struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    pub fn new(buf: &'a [u8]) -> Reader<'a> {
        Reader { buf, pos: 0 }
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.buf.len())
            .ok_or_else(|| {
                format!(
                    "needs {n} more bytes at offset {}, has {}",
                    self.pos,
                    self.buf.len() - self.pos
                )
            })?;
        let s = &self.buf[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    pub fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1)?[0])
    }
    pub fn u16(&mut self) -> Result<u16, String> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }
    pub fn u32(&mut self) -> Result<u32, String> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    pub fn u64(&mut self) -> Result<u64, String> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }
    pub fn f32(&mut self) -> Result<f32, String> {
        Ok(f32::from_bits(self.u32()?))
    }
    pub fn f32s(&mut self) -> Result<Vec<f32>, String> {
        let n = usize::try_from(self.u64()?).map_err(|e| e.to_string())?;
        let bytes = self.take(n.checked_mul(4).ok_or("array length overflows")?)?;
        Ok(bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect())
    }
    pub fn i8s(&mut self) -> Result<Vec<i8>, String> {
        let n = usize::try_from(self.u64()?).map_err(|e| e.to_string())?;
        Ok(self.take(n)?.iter().map(|&b| b as i8).collect())
    }
    pub fn str(&mut self) -> Result<String, String> {
        let n = self.u32()? as usize;
        let b = self.take(n)?;
        String::from_utf8(b.to_vec()).map_err(|e| format!("text is not UTF-8: {e}"))
    }
    /// Bytes not read yet: the most any declared count can still cover.
    pub fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }
    pub fn finish(&self) -> Result<(), String> {
        if self.pos == self.buf.len() {
            Ok(())
        } else {
            Err(format!(
                "{} unread bytes at the end",
                self.buf.len() - self.pos
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MAGIC: &[u8; 8] = b"RSTEST01";

    fn header() -> Header {
        Header {
            magic: *MAGIC,
            version: 3,
            kind: 2,
            dim: 4,
            count: 1,
            fingerprint: 0xdead_beef,
        }
    }

    #[test]
    fn a_hashing_writer_hashes_what_a_buffering_one_holds() {
        let (mut buffered, mut hashing) = (Writer::default(), Writer::hashing());
        for w in [&mut buffered, &mut hashing] {
            w.u8(7);
            w.u32(0xdead_beef);
            w.f32s(&[1.5, -2.0]);
            w.i8s(&[-3, 4]);
            w.str("kitchen");
        }
        assert!(hashing.buf.is_empty());
        assert_eq!(hashing.hash(), buffered.hash());
        let mut h = Fnv64::new();
        h.write(&buffered.buf);
        assert_eq!(buffered.hash(), h.finish());
    }

    #[test]
    fn round_trip() {
        let bytes = encode(&header(), b"hello");
        let (h, p) = decode(Path::new("x"), &bytes, MAGIC, 3).unwrap();
        assert_eq!(h, header());
        assert_eq!(p, b"hello");
    }

    #[test]
    fn every_truncation_is_rejected() {
        let bytes = encode(&header(), b"payload bytes");
        for len in 0..bytes.len() {
            let err = decode(Path::new("site/x.bin"), &bytes[..len], MAGIC, 3).unwrap_err();
            assert!(
                matches!(err, FileError::Truncated { .. }),
                "length {len}: {err}"
            );
            assert!(err.to_string().contains("site/x.bin"));
        }
    }

    #[test]
    fn every_flipped_bit_is_rejected() {
        let bytes = encode(&header(), b"payload");
        for i in 0..bytes.len() * 8 {
            let mut b = bytes.clone();
            b[i / 8] ^= 1 << (i % 8);
            assert!(decode(Path::new("x"), &b, MAGIC, 3).is_err(), "bit {i}");
        }
    }

    #[test]
    fn other_version_and_magic_are_typed_errors() {
        let bytes = encode(&header(), b"");
        assert!(matches!(
            decode(Path::new("x"), &bytes, MAGIC, 4),
            Err(FileError::Version {
                found: 3,
                supported: 4,
                ..
            })
        ));
        assert!(matches!(
            decode(Path::new("x"), &bytes, b"RSOTHER1", 3),
            Err(FileError::Magic { .. })
        ));
    }

    #[test]
    fn atomic_write_replaces_and_leaves_no_temp() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.bin");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn reader_reports_short_input() {
        let mut w = Writer::default();
        w.str("kitchen");
        w.f32s(&[1.0, 2.0]);
        let mut r = Reader::new(&w.buf);
        assert_eq!(r.str().unwrap(), "kitchen");
        assert_eq!(r.f32s().unwrap(), vec![1.0, 2.0]);
        r.finish().unwrap();
        let mut short = Reader::new(&w.buf[..5]);
        assert!(short.str().unwrap_err().contains("needs"));
    }
}
