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
use std::io::{BufReader, Read, Seek, SeekFrom, Write};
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
    let (header, payload_len) = check_header(path, bytes, bytes.len(), magic, version)?;
    let body = &bytes[..HEADER_LEN + payload_len];
    let mut stored = [0u8; 4];
    stored.copy_from_slice(&bytes[HEADER_LEN + payload_len..]);
    check_crc(path, u32::from_le_bytes(stored), crc32fast::hash(body))?;
    Ok((header, &body[HEADER_LEN..]))
}

/// The stored checksum against the one computed over the file.
fn check_crc(path: &Path, stored: u32, computed: u32) -> Result<(), FileError> {
    if stored == computed {
        return Ok(());
    }
    Err(FileError::Checksum {
        path: path.to_owned(),
        found: stored,
        expected: computed,
    })
}

/// Check, in order, size, magic and version of the header at the start of
/// `head` (at least [`HEADER_LEN`] bytes when the file has them), and that
/// the file, `file_len` bytes, is exactly as long as the header says; the
/// header and the payload's length.
fn check_header(
    path: &Path,
    head: &[u8],
    file_len: usize,
    magic: &[u8; 8],
    version: u32,
) -> Result<(Header, usize), FileError> {
    let truncated = |expected| FileError::Truncated {
        path: path.to_owned(),
        len: file_len,
        expected,
    };
    if head.len() < 8 || &head[..8] != magic {
        let found = String::from_utf8_lossy(&head[..head.len().min(8)]).into_owned();
        if head.len() < 8 && magic.starts_with(head) {
            return Err(truncated(HEADER_LEN + 4));
        }
        return Err(FileError::Magic {
            path: path.to_owned(),
            expected: String::from_utf8_lossy(magic).into_owned(),
            found,
        });
    }
    if file_len < HEADER_LEN + 4 || head.len() < HEADER_LEN {
        return Err(truncated(HEADER_LEN + 4));
    }
    let mut r = Reader::new(&head[8..HEADER_LEN]);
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
    if file_len < expected_len {
        return Err(truncated(expected_len));
    }
    if file_len > expected_len {
        return Err(FileError::Payload {
            path: path.to_owned(),
            reason: format!(
                "{} bytes after the end of the data",
                file_len - expected_len
            ),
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
    Ok((header, expected_len - HEADER_LEN - 4))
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
    let bytes = std::fs::read(path).map_err(|source| FileError::Read {
        path: path.to_owned(),
        source,
    })?;
    let (h, payload) = decode(path, &bytes, magic, version)?;
    let len = payload.len();
    // In place, not a copy: a site's model is tens of MB, and a reload
    // already holds the site in use.
    let mut bytes = bytes;
    bytes.truncate(HEADER_LEN + len);
    bytes.drain(..HEADER_LEN);
    Ok((h, bytes))
}

/// The header alone, checked as [`read`] checks it (the payload and its
/// checksum are not read).
pub fn read_header(path: &Path, magic: &[u8; 8], version: u32) -> Result<Header, FileError> {
    open_checked(path, magic, version).map(|(header, _, _)| header)
}

/// `path` opened, its header read and checked as [`read`] checks it: the
/// header, a [`StreamReader`] at the start of the payload (the header
/// already in its checksum), and the file's length.
fn open_checked(
    path: &Path,
    magic: &[u8; 8],
    version: u32,
) -> Result<(Header, StreamReader, usize), FileError> {
    let read_error = |source| FileError::Read {
        path: path.to_owned(),
        source,
    };
    let file = File::open(path).map_err(read_error)?;
    let file_len = file.metadata().map_err(read_error)?.len();
    let file_len = usize::try_from(file_len).unwrap_or(usize::MAX);
    let mut file = BufReader::with_capacity(1 << 16, file);
    let mut head = Vec::with_capacity(HEADER_LEN);
    (&mut file)
        .take(HEADER_LEN as u64)
        .read_to_end(&mut head)
        .map_err(read_error)?;
    let (header, payload_len) = check_header(path, &head, file_len, magic, version)?;
    let mut crc = crc32fast::Hasher::new();
    crc.update(&head);
    let r = StreamReader {
        file,
        left: payload_len,
        piece: Vec::new(),
        crc,
        failed: None,
    };
    Ok((header, r, file_len))
}

/// [`read`] for a file too large to hold whole beside what it is
/// parsed into (a campus's landmarks are 200 MB): `parse` reads the payload
/// in pieces from a [`StreamReader`], which computes the checksum as it
/// goes. The checksum is checked before anything parsed is returned, and a
/// parse that failed on a corrupt file is reported as the corruption (as
/// [`read`] reports it), not as what the parse tripped on.
pub fn read_streamed<T, E: From<FileError>>(
    path: &Path,
    magic: &[u8; 8],
    version: u32,
    parse: impl FnOnce(&Header, &mut StreamReader) -> Result<T, E>,
) -> Result<(Header, T, Stamp), E> {
    // The file's Stamp (its length and stored checksum) is returned too: what
    // the journal appends names the base it follows.
    let read_error = |source| FileError::Read {
        path: path.to_owned(),
        source,
    };
    let (header, mut r, file_len) = open_checked(path, magic, version)?;
    let parsed = parse(&header, &mut r);
    // What the parse left unread (all of it after a failure) is read too:
    // the checksum covers the whole file.
    let drained = r.drain();
    if let Some(e) = r.failed.take() {
        return Err(read_error(e).into());
    }
    drained.map_err(read_error)?;
    let mut stored = [0u8; 4];
    r.file.read_exact(&mut stored).map_err(read_error)?;
    let stored = u32::from_le_bytes(stored);
    check_crc(path, stored, r.crc.finalize())?;
    let stamp = Stamp {
        len: file_len as u64,
        crc: stored,
    };
    Ok((header, parsed?, stamp))
}

/// The header, the start of the payload (as far as `parse` reads it) and
/// the file's [`Stamp`], without reading the rest: what an edit of the
/// places alone needs from a campus's 200 MB landmarks file, whose places
/// come first. The header is checked as [`read`] checks it, and what
/// `parse` reads is bounded by the payload, but the checksum is not (it
/// covers bytes not read): the next whole read, the daemon's, checks it.
pub fn read_head<T, E: From<FileError>>(
    path: &Path,
    magic: &[u8; 8],
    version: u32,
    parse: impl FnOnce(&Header, &mut StreamReader) -> Result<T, E>,
) -> Result<(Header, T, Stamp), E> {
    let read_error = |source| FileError::Read {
        path: path.to_owned(),
        source,
    };
    let (header, mut r, file_len) = open_checked(path, magic, version)?;
    let parsed = parse(&header, &mut r);
    if let Some(e) = r.failed.take() {
        return Err(read_error(e).into());
    }
    let parsed = parsed?;
    // The stored checksum, the file's last 4 bytes (its length was checked
    // against the header's payload length).
    let mut stored = [0u8; 4];
    r.file
        .seek(SeekFrom::Start(file_len as u64 - 4))
        .and_then(|_| r.file.read_exact(&mut stored))
        .map_err(read_error)?;
    let stamp = Stamp {
        len: file_len as u64,
        crc: u32::from_le_bytes(stored),
    };
    Ok((header, parsed, stamp))
}

/// A file's payload read in pieces, hashed as it is read (see
/// [`read_streamed`]). A read error is kept for [`read_streamed`] to report
/// as one; the parse sees it as running out of bytes.
#[derive(Debug)]
pub struct StreamReader {
    file: BufReader<File>,
    /// Payload bytes not read yet.
    left: usize,
    /// The last piece taken.
    piece: Vec<u8>,
    crc: crc32fast::Hasher,
    failed: Option<std::io::Error>,
}

impl StreamReader {
    /// Read and hash the rest of the payload.
    fn drain(&mut self) -> std::io::Result<()> {
        while self.left > 0 && self.failed.is_none() {
            let n = self.left.min(1 << 16);
            if let Err(e) = self.take(n) {
                return Err(self
                    .failed
                    .take()
                    .unwrap_or_else(|| std::io::Error::other(e)));
            }
        }
        Ok(())
    }

    /// Fill `buf` with the next `buf.len()` payload bytes (at most what
    /// [`StreamReader::check_left`] allows), hashed.
    fn fill(&mut self, buf: &mut [u8]) -> Result<(), String> {
        if let Err(e) = self.file.read_exact(buf) {
            let reason = format!("cannot read: {e}");
            self.failed = Some(e);
            return Err(reason);
        }
        self.crc.update(buf);
        self.left -= buf.len();
        Ok(())
    }

    /// Refuse `n` bytes past the payload's end, before anything is
    /// allocated for them.
    fn check_left(&self, n: usize) -> Result<(), String> {
        if n > self.left {
            return Err(format!(
                "needs {n} more bytes, the payload has {} left",
                self.left
            ));
        }
        Ok(())
    }
}

impl Decode for StreamReader {
    fn take(&mut self, n: usize) -> Result<&[u8], String> {
        self.check_left(n)?;
        // `n` is at most what the file holds (its length was checked).
        let mut piece = std::mem::take(&mut self.piece);
        piece.resize(n, 0);
        let filled = self.fill(&mut piece);
        self.piece = piece;
        filled?;
        Ok(&self.piece)
    }

    /// Read straight into the buffer returned, not through `piece`: a
    /// model's 8 MB projection is then held once while it loads, not twice.
    fn take_owned(&mut self, n: usize) -> Result<Vec<u8>, String> {
        self.check_left(n)?;
        let mut owned = vec![0; n];
        self.fill(&mut owned)?;
        Ok(owned)
    }

    fn remaining(&self) -> usize {
        self.left
    }
}

/// Remove `path` if it is there, and fsync its folder so the removal
/// survives a crash: what [`write_atomic`] does for a write.
pub fn remove_durably(path: &Path) -> Result<(), FileError> {
    let err = |source| FileError::Write {
        path: path.to_owned(),
        source,
    };
    match std::fs::remove_file(path) {
        Ok(()) => {
            let dir = path.parent().unwrap_or(Path::new("."));
            File::open(dir).and_then(|d| d.sync_all()).map_err(err)
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(source) => Err(err(source)),
    }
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
        // A piece at a time, not a call per byte: a model's projection is
        // 8 MB of them, hashed at every load.
        let mut piece = [0u8; 4096];
        for chunk in v.chunks(piece.len()) {
            for (b, &x) in piece.iter_mut().zip(chunk) {
                *b = x as u8;
            }
            self.put(&piece[..chunk.len()]);
        }
    }
    pub fn str(&mut self, s: &str) {
        self.u32(s.len() as u32);
        self.put(s.as_bytes());
    }
}

/// Little-endian reads of a payload, each saying what it ran out of: from
/// bytes in memory ([`Reader`]) or from a file in pieces ([`StreamReader`]).
pub trait Decode {
    /// The next `n` bytes.
    fn take(&mut self, n: usize) -> Result<&[u8], String>;
    /// Bytes not read yet: the most any declared count can still cover.
    fn remaining(&self) -> usize;

    fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1)?[0])
    }
    fn u16(&mut self) -> Result<u16, String> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }
    fn u32(&mut self) -> Result<u32, String> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self) -> Result<u64, String> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }
    fn f32(&mut self) -> Result<f32, String> {
        Ok(f32::from_bits(self.u32()?))
    }
    fn f32s(&mut self) -> Result<Vec<f32>, String> {
        let n = usize::try_from(self.u64()?).map_err(|e| e.to_string())?;
        let bytes = self.take(n.checked_mul(4).ok_or("array length overflows")?)?;
        Ok(bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect())
    }
    /// The next `n` bytes, owned.
    fn take_owned(&mut self, n: usize) -> Result<Vec<u8>, String> {
        self.take(n).map(<[u8]>::to_vec)
    }
    fn i8s(&mut self) -> Result<Vec<i8>, String> {
        let n = usize::try_from(self.u64()?).map_err(|e| e.to_string())?;
        // Collected in place: same size and alignment, no second buffer.
        Ok(self.take_owned(n)?.into_iter().map(|b| b as i8).collect())
    }
    fn str(&mut self) -> Result<String, String> {
        let n = self.u32()? as usize;
        let b = self.take(n)?;
        String::from_utf8(b.to_vec()).map_err(|e| format!("text is not UTF-8: {e}"))
    }
    fn finish(&self) -> Result<(), String> {
        match self.remaining() {
            0 => Ok(()),
            n => Err(format!("{n} unread bytes at the end")),
        }
    }
}

/// [`Decode`] over bytes in memory.
#[derive(Debug)]
pub struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    pub fn new(buf: &'a [u8]) -> Reader<'a> {
        Reader { buf, pos: 0 }
    }
}

impl Decode for Reader<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8], String> {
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

    fn remaining(&self) -> usize {
        self.buf.len() - self.pos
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

    /// A parse that takes the whole payload.
    fn take_all(h: &Header, r: &mut StreamReader) -> Result<(Header, Vec<u8>), FileError> {
        let all = r.remaining();
        let bytes = r.take(all).map_err(|reason| FileError::Payload {
            path: "x".into(),
            reason,
        })?;
        Ok((*h, bytes.to_vec()))
    }

    #[test]
    fn a_streamed_read_reads_and_refuses_what_a_whole_read_does() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.bin");
        let bytes = encode(&header(), b"payload bytes");
        std::fs::write(&path, &bytes).unwrap();
        let (h, (parsed_h, payload), stamp) = read_streamed(&path, MAGIC, 3, take_all).unwrap();
        assert_eq!((h, parsed_h), (header(), header()));
        assert_eq!(payload, b"payload bytes");
        assert_eq!(stamp, Stamp::of(&bytes));
        let mut damaged: Vec<Vec<u8>> = (0..bytes.len()).map(|n| bytes[..n].to_vec()).collect();
        damaged.extend((0..bytes.len() * 8).map(|i| {
            let mut b = bytes.clone();
            b[i / 8] ^= 1 << (i % 8);
            b
        }));
        let mut longer = bytes.clone();
        longer.push(0);
        damaged.push(longer);
        for (i, b) in damaged.iter().enumerate() {
            std::fs::write(&path, b).unwrap();
            let whole = read(&path, MAGIC, 3).unwrap_err().to_string();
            let streamed = read_streamed(&path, MAGIC, 3, take_all)
                .unwrap_err()
                .to_string();
            assert_eq!(whole, streamed, "case {i}");
        }
    }

    #[test]
    fn a_head_read_stops_where_its_parse_does_and_stamps_the_file_as_a_whole_read() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.bin");
        let bytes = encode(&header(), b"head, then a long tail");
        std::fs::write(&path, &bytes).unwrap();
        let head = |_: &Header, r: &mut StreamReader| {
            let left = r.remaining();
            let head = r.take(4).map(<[u8]>::to_vec);
            head.map(|h| (h, left, r.remaining()))
                .map_err(|reason| FileError::Payload {
                    path: "x".into(),
                    reason,
                })
        };
        let (h, (first, before, after), stamp) = read_head(&path, MAGIC, 3, head).unwrap();
        assert_eq!((h, first.as_slice()), (header(), &b"head"[..]));
        assert_eq!((before, after), (22, 18));
        let (.., whole) = read_streamed(&path, MAGIC, 3, take_all).unwrap();
        assert_eq!(stamp, whole);
        // What the head's own checks see is refused as a whole read
        // refuses it: a cut file, another format.
        for cut in [bytes.len() - 1, HEADER_LEN - 1] {
            std::fs::write(&path, &bytes[..cut]).unwrap();
            let err = read_head(&path, MAGIC, 3, head).unwrap_err();
            assert!(matches!(err, FileError::Truncated { .. }), "{err}");
        }
        std::fs::write(&path, &bytes).unwrap();
        assert!(matches!(
            read_head(&path, MAGIC, 4, head),
            Err(FileError::Version { .. })
        ));
    }

    #[test]
    fn arrays_read_from_a_stream_are_those_read_from_memory() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.bin");
        let mut w = Writer::default();
        w.i8s(&[-128, -1, 0, 1, 127]);
        w.f32s(&[0.5, -2.0]);
        w.i8s(&[]);
        w.u64(1 << 40); // an array's length beyond the payload
        std::fs::write(&path, encode(&header(), &w.buf)).unwrap();
        fn arrays(r: &mut impl Decode) -> (Vec<i8>, Vec<f32>, Vec<i8>, String) {
            let a = r.i8s().unwrap();
            let b = r.f32s().unwrap();
            let c = r.i8s().unwrap();
            (a, b, c, r.i8s().unwrap_err())
        }
        let (_, streamed, _) =
            read_streamed(&path, MAGIC, 3, |_, r| Ok::<_, FileError>(arrays(r))).unwrap();
        let in_memory = arrays(&mut Reader::new(&w.buf));
        assert_eq!(streamed.0, vec![-128, -1, 0, 1, 127]);
        assert_eq!(
            (&streamed.0, &streamed.1, &streamed.2),
            (&in_memory.0, &in_memory.1, &in_memory.2)
        );
        assert!(streamed.3.contains("more bytes"), "{}", streamed.3);
        assert!(in_memory.3.contains("more bytes"), "{}", in_memory.3);
    }

    #[test]
    fn a_parse_tripping_on_a_corrupt_payload_is_reported_as_the_corruption() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.bin");
        let mut bytes = encode(&header(), b"payload bytes");
        let trip = |_: &Header, r: &mut StreamReader| -> Result<(), FileError> {
            r.u8().map_err(|reason| FileError::Payload {
                path: "x".into(),
                reason,
            })?;
            Err(FileError::Payload {
                path: "x".into(),
                reason: "tripped".into(),
            })
        };
        std::fs::write(&path, &bytes).unwrap();
        let sound = read_streamed(&path, MAGIC, 3, trip).unwrap_err();
        assert!(sound.to_string().contains("tripped"), "{sound}");
        bytes[HEADER_LEN + 5] ^= 4;
        std::fs::write(&path, &bytes).unwrap();
        let corrupt = read_streamed(&path, MAGIC, 3, trip).unwrap_err();
        assert!(matches!(corrupt, FileError::Checksum { .. }), "{corrupt}");
        // A parse that stops early is checked all the same.
        let early = read_streamed(&path, MAGIC, 3, |_, _| Ok::<_, FileError>(())).unwrap_err();
        assert!(matches!(early, FileError::Checksum { .. }), "{early}");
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
