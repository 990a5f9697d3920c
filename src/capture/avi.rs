//! A small RIFF/AVI reader for MJPEG recordings: the `hdrl` headers (video
//! stream number, codec, size, `dwScale/dwRate` timing) and the video
//! chunks of every `movi` list, in file order, including the OpenDML
//! `RIFF AVIX` extensions ffmpeg writes past 1 GiB.
//!
//! It reads sequentially and ignores the `idx1`/`indx` indexes: a replay
//! reads every frame in order, and a recording cut short (battery, crash)
//! has no index at all but its frames are still there.
//!
//! Invariants: a chunk's bytes are returned whole or not at all; a chunk
//! that runs past the end of the file is [`AviError::Truncated`] (the frames
//! before it are good); frame `i` of the stream is at `i * scale / rate`
//! seconds, counting empty (dropped) chunks as the AVI format does.

use std::io::{self, Read, Seek, SeekFrom};
use std::time::Duration;

/// Codec tags that mean Motion JPEG.
pub const MJPEG_TAGS: &[[u8; 4]] = &[*b"MJPG", *b"mjpg", *b"AVRn", *b"MJPA", *b"dmb1", *b"JPEG"];

/// What can go wrong reading an AVI.
#[derive(Debug, thiserror::Error)]
pub enum AviError {
    /// Not a RIFF AVI, or its headers are malformed.
    #[error("{0}")]
    Malformed(String),
    /// A well-formed AVI we cannot decode.
    #[error("{0}")]
    Unsupported(String),
    /// The file ends inside a chunk (a recording cut short).
    #[error("the file ends inside frame {frame} (at byte {offset})")]
    Truncated { frame: u64, offset: u64 },
    #[error("read failed: {0}")]
    Io(#[from] io::Error),
}

/// The video stream's header.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AviVideoInfo {
    /// Stream number: chunks are named `NNdc` / `NNdb`.
    pub stream: u32,
    pub codec: [u8; 4],
    pub width: u32,
    pub height: u32,
    /// `dwScale / dwRate` seconds per frame.
    pub scale: u32,
    pub rate: u32,
    /// Frames announced by the header (may be 0 or wrong in a cut file).
    pub frames_announced: u32,
}

impl AviVideoInfo {
    /// Timestamp of frame `index` (`index * scale / rate` s).
    pub fn timestamp(&self, index: u64) -> Duration {
        let nanos = u128::from(index) * u128::from(self.scale) * 1_000_000_000
            / u128::from(self.rate.max(1));
        Duration::from_nanos(u64::try_from(nanos).unwrap_or(u64::MAX))
    }
}

/// One video chunk: its frame index and its bytes (empty: a dropped frame).
#[derive(Debug)]
pub struct AviChunk {
    pub index: u64,
    pub data: Vec<u8>,
}

/// Sequential reader of the video chunks.
#[derive(Debug)]
pub struct AviReader<R> {
    reader: R,
    file_len: u64,
    info: AviVideoInfo,
    /// End offset of the `movi` list being read, and the next chunk offset.
    movi_end: u64,
    /// Where the `movi` list says it ends (past the file end if cut).
    declared_movi_end: u64,
    pos: u64,
    /// End of the RIFF the current movi belongs to.
    riff_end: u64,
    next_index: u64,
    done: bool,
}

fn u32_at(b: &[u8], at: usize) -> Option<u32> {
    b.get(at..at + 4)
        .map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
}

fn tag_at(b: &[u8], at: usize) -> Option<[u8; 4]> {
    b.get(at..at + 4).map(|s| [s[0], s[1], s[2], s[3]])
}

fn tag_text(t: [u8; 4]) -> String {
    t.iter()
        .map(|&b| {
            if b.is_ascii_graphic() || b == b' ' {
                b as char
            } else {
                '?'
            }
        })
        .collect()
}

fn malformed(msg: impl Into<String>) -> AviError {
    AviError::Malformed(msg.into())
}

/// A chunk header: its id and size, at `offset`.
struct Header {
    id: [u8; 4],
    size: u64,
}

impl<R: Read + Seek> AviReader<R> {
    /// Read the RIFF header and `hdrl`, and position at the first `movi`.
    pub fn new(mut reader: R) -> Result<Self, AviError> {
        let file_len = reader.seek(SeekFrom::End(0))?;
        reader.seek(SeekFrom::Start(0))?;
        let mut head = [0u8; 12];
        if file_len < 12 || reader.read_exact(&mut head).is_err() {
            return Err(malformed("too short for a RIFF header"));
        }
        if &head[0..4] != b"RIFF" || &head[8..12] != b"AVI " {
            return Err(malformed(format!(
                "no RIFF AVI header (starts with {:?})",
                tag_text([head[0], head[1], head[2], head[3]])
            )));
        }
        let riff_size = u64::from(u32_at(&head, 4).unwrap_or(0));
        let riff_end = (8 + riff_size).min(file_len);
        let mut this = AviReader {
            reader,
            file_len,
            info: AviVideoInfo {
                stream: 0,
                codec: [0; 4],
                width: 0,
                height: 0,
                scale: 0,
                rate: 0,
                frames_announced: 0,
            },
            movi_end: 0,
            declared_movi_end: 0,
            pos: 12,
            riff_end,
            next_index: 0,
            done: false,
        };
        let mut info = None;
        // Top-level chunks of the first RIFF until `movi`.
        loop {
            if this.pos + 8 > riff_end {
                return Err(malformed("no `movi` list (no frames)"));
            }
            let h = this.header_at(this.pos)?;
            let body = this.pos + 8;
            if &h.id == b"LIST" {
                let kind = this.read_tag(body)?;
                if &kind == b"hdrl" {
                    let len = usize::try_from(h.size.min(1 << 20)).unwrap_or(0);
                    let mut hdrl = vec![0u8; len];
                    this.reader.seek(SeekFrom::Start(body))?;
                    this.reader
                        .read_exact(&mut hdrl)
                        .map_err(|_| malformed("the file ends inside the `hdrl` headers"))?;
                    // The list's size is outside bytes: it may not even
                    // cover the `hdrl` tag it was read for.
                    let items = hdrl
                        .get(4..)
                        .ok_or_else(|| malformed("an `hdrl` list too short for its tag"))?;
                    info = Some(parse_hdrl(items)?);
                } else if &kind == b"movi" {
                    this.declared_movi_end = body + h.size;
                    this.movi_end = (body + h.size).min(riff_end);
                    this.pos = body + 4;
                    break;
                }
            }
            this.pos = body + h.size + (h.size & 1);
        }
        this.info = info.ok_or_else(|| malformed("no `hdrl` headers before `movi`"))?;
        Ok(this)
    }

    pub fn info(&self) -> &AviVideoInfo {
        &self.info
    }

    fn read_tag(&mut self, at: u64) -> Result<[u8; 4], AviError> {
        let mut t = [0u8; 4];
        self.reader.seek(SeekFrom::Start(at))?;
        self.reader.read_exact(&mut t)?;
        Ok(t)
    }

    fn header_at(&mut self, at: u64) -> Result<Header, AviError> {
        let mut b = [0u8; 8];
        self.reader.seek(SeekFrom::Start(at))?;
        self.reader.read_exact(&mut b).map_err(|e| match e.kind() {
            io::ErrorKind::UnexpectedEof => AviError::Truncated {
                frame: self.next_index,
                offset: at,
            },
            _ => AviError::Io(e),
        })?;
        Ok(Header {
            id: [b[0], b[1], b[2], b[3]],
            size: u64::from(u32_at(&b, 4).unwrap_or(0)),
        })
    }

    fn is_our_video_chunk(&self, id: [u8; 4]) -> bool {
        let digits = [
            b'0' + (self.info.stream / 10 % 10) as u8,
            b'0' + (self.info.stream % 10) as u8,
        ];
        id[0..2] == digits && (&id[2..4] == b"dc" || &id[2..4] == b"db")
    }

    /// Find the `movi` list of the next `RIFF AVIX`, if any.
    fn next_riff(&mut self) -> Result<bool, AviError> {
        let mut at = self.riff_end + (self.riff_end & 1);
        while at + 12 <= self.file_len {
            let h = self.header_at(at)?;
            if &h.id != b"RIFF" {
                return Ok(false);
            }
            let riff_end = (at + 8 + h.size).min(self.file_len);
            let mut p = at + 12;
            while p + 12 <= riff_end {
                let c = self.header_at(p)?;
                if &c.id == b"LIST" && &self.read_tag(p + 8)? == b"movi" {
                    self.riff_end = riff_end;
                    self.declared_movi_end = p + 8 + c.size;
                    self.movi_end = (p + 8 + c.size).min(riff_end);
                    self.pos = p + 12;
                    return Ok(true);
                }
                p += 8 + c.size + (c.size & 1);
            }
            at = riff_end + (riff_end & 1);
        }
        Ok(false)
    }

    /// The next video chunk, `None` at the end of the file.
    pub fn next_chunk(&mut self) -> Result<Option<AviChunk>, AviError> {
        while !self.done {
            if self.pos + 8 > self.movi_end {
                // A partial chunk header, or a list that claims more bytes
                // than the file has: the recording was cut short.
                let cut = self.pos < self.movi_end || self.declared_movi_end > self.file_len;
                if !cut && self.next_riff()? {
                    continue;
                }
                self.done = true;
                if cut {
                    return Err(AviError::Truncated {
                        frame: self.next_index,
                        offset: self.pos,
                    });
                }
                return Ok(None);
            }
            let h = self.header_at(self.pos)?;
            let body = self.pos + 8;
            if &h.id == b"LIST" {
                // `LIST rec ` groups chunks: step into it.
                self.pos = body + 4;
                continue;
            }
            self.pos = body + h.size + (h.size & 1);
            if !self.is_our_video_chunk(h.id) {
                continue;
            }
            let index = self.next_index;
            self.next_index += 1;
            if body + h.size > self.file_len {
                self.done = true;
                return Err(AviError::Truncated {
                    frame: index,
                    offset: body,
                });
            }
            let len = usize::try_from(h.size).map_err(|_| malformed("chunk too large"))?;
            let mut data = vec![0u8; len];
            self.reader.seek(SeekFrom::Start(body))?;
            self.reader.read_exact(&mut data)?;
            return Ok(Some(AviChunk { index, data }));
        }
        Ok(None)
    }
}

/// Find the first video stream in the `hdrl` list body (after its tag).
fn parse_hdrl(mut b: &[u8]) -> Result<AviVideoInfo, AviError> {
    let mut stream = 0u32;
    let mut us_per_frame = 0u32;
    while b.len() >= 8 {
        let id = tag_at(b, 0).unwrap_or([0; 4]);
        let size = u32_at(b, 4).unwrap_or(0) as usize;
        let body = b.get(8..8 + size.min(b.len() - 8)).unwrap_or(&[]);
        if &id == b"avih" {
            us_per_frame = u32_at(body, 0).unwrap_or(0);
        } else if &id == b"LIST" && body.get(0..4) == Some(b"strl") {
            if let Some(info) = parse_strl(&body[4..], stream, us_per_frame)? {
                return Ok(info);
            }
            stream += 1;
        }
        let next = 8 + size + (size & 1);
        if next > b.len() {
            break;
        }
        b = &b[next..];
    }
    Err(malformed("no video stream in the headers"))
}

fn parse_strl(
    mut b: &[u8],
    stream: u32,
    us_per_frame: u32,
) -> Result<Option<AviVideoInfo>, AviError> {
    let mut strh: Option<&[u8]> = None;
    let mut strf: Option<&[u8]> = None;
    while b.len() >= 8 {
        let id = tag_at(b, 0).unwrap_or([0; 4]);
        let size = u32_at(b, 4).unwrap_or(0) as usize;
        let body = b.get(8..8 + size.min(b.len() - 8)).unwrap_or(&[]);
        match &id {
            b"strh" => strh = Some(body),
            b"strf" => strf = Some(body),
            _ => {}
        }
        let next = 8 + size + (size & 1);
        if next > b.len() {
            break;
        }
        b = &b[next..];
    }
    let strh = strh.ok_or_else(|| malformed("a stream without `strh`"))?;
    if strh.get(0..4) != Some(b"vids") {
        return Ok(None);
    }
    let handler = tag_at(strh, 4).unwrap_or([0; 4]);
    let compression = strf.and_then(|f| tag_at(f, 16)).unwrap_or([0; 4]);
    let (mut scale, mut rate) = (u32_at(strh, 20).unwrap_or(0), u32_at(strh, 24).unwrap_or(0));
    if scale == 0 || rate == 0 {
        // Fall back to the main header's microseconds per frame.
        (scale, rate) = (us_per_frame.max(1), 1_000_000);
    }
    let width = strf.and_then(|f| u32_at(f, 4)).unwrap_or(0);
    let height = strf
        .and_then(|f| u32_at(f, 8))
        .map(|h| (h as i32).unsigned_abs())
        .unwrap_or(0);
    let codec = if MJPEG_TAGS.contains(&compression) {
        compression
    } else if MJPEG_TAGS.contains(&handler) {
        handler
    } else {
        return Err(AviError::Unsupported(format!(
            "the AVI video codec is {:?} (handler {:?}); only Motion JPEG AVI is supported \
             (re-encode with `ffmpeg -i IN -c:v mjpeg -q:v 3 OUT.avi`, or use H.264 MP4)",
            tag_text(compression),
            tag_text(handler)
        )));
    };
    Ok(Some(AviVideoInfo {
        stream,
        codec,
        width,
        height,
        scale,
        rate,
        frames_announced: u32_at(strh, 32).unwrap_or(0),
    }))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::io::Cursor;

    fn chunk(id: &[u8; 4], body: &[u8]) -> Vec<u8> {
        let mut v = id.to_vec();
        v.extend_from_slice(&(body.len() as u32).to_le_bytes());
        v.extend_from_slice(body);
        if body.len() % 2 == 1 {
            v.push(0);
        }
        v
    }

    fn list(kind: &[u8; 4], items: &[Vec<u8>]) -> Vec<u8> {
        let mut body = kind.to_vec();
        for i in items {
            body.extend_from_slice(i);
        }
        chunk(b"LIST", &body)
    }

    /// A minimal MJPEG AVI around the given frame payloads, at `rate` fps.
    pub(crate) fn build_avi(frames: &[Vec<u8>], rate: u32, codec: &[u8; 4]) -> Vec<u8> {
        let mut avih = vec![0u8; 56];
        avih[0..4].copy_from_slice(&(1_000_000 / rate).to_le_bytes());
        let mut strh = vec![0u8; 56];
        strh[0..4].copy_from_slice(b"vids");
        strh[4..8].copy_from_slice(codec);
        strh[20..24].copy_from_slice(&1u32.to_le_bytes());
        strh[24..28].copy_from_slice(&rate.to_le_bytes());
        strh[32..36].copy_from_slice(&(frames.len() as u32).to_le_bytes());
        let mut strf = vec![0u8; 40];
        strf[0..4].copy_from_slice(&40u32.to_le_bytes());
        strf[4..8].copy_from_slice(&64u32.to_le_bytes());
        strf[8..12].copy_from_slice(&32u32.to_le_bytes());
        strf[16..20].copy_from_slice(codec);
        let hdrl = list(
            b"hdrl",
            &[
                chunk(b"avih", &avih),
                list(b"strl", &[chunk(b"strh", &strh), chunk(b"strf", &strf)]),
            ],
        );
        let mut movi_items = Vec::new();
        for f in frames {
            movi_items.push(chunk(b"00dc", f));
            movi_items.push(chunk(b"01wb", &[1, 2, 3]));
        }
        let movi = list(b"movi", &movi_items);
        let mut body = b"AVI ".to_vec();
        body.extend_from_slice(&hdrl);
        body.extend_from_slice(&chunk(b"JUNK", &[0; 10]));
        body.extend_from_slice(&movi);
        body.extend_from_slice(&chunk(b"idx1", &[0; 16]));
        chunk(b"RIFF", &body)
    }

    fn read_all(bytes: Vec<u8>) -> (AviVideoInfo, Vec<AviChunk>, Option<AviError>) {
        let mut r = AviReader::new(Cursor::new(bytes)).unwrap();
        let info = r.info().clone();
        let mut chunks = Vec::new();
        loop {
            match r.next_chunk() {
                Ok(Some(c)) => chunks.push(c),
                Ok(None) => return (info, chunks, None),
                Err(e) => return (info, chunks, Some(e)),
            }
        }
    }

    #[test]
    fn reads_headers_and_video_chunks_in_order() {
        let frames = vec![vec![1u8; 5], vec![], vec![3u8; 8]];
        let (info, chunks, err) = read_all(build_avi(&frames, 10, b"MJPG"));
        assert!(err.is_none(), "{err:?}");
        assert_eq!(
            (info.width, info.height, info.scale, info.rate),
            (64, 32, 1, 10)
        );
        assert_eq!(chunks.len(), 3);
        assert_eq!(chunks[0].data, vec![1u8; 5]);
        assert!(chunks[1].data.is_empty());
        assert_eq!(chunks[2].index, 2);
        assert_eq!(info.timestamp(2), Duration::from_millis(200));
    }

    #[test]
    fn a_cut_file_gives_its_frames_then_truncated() {
        let frames = vec![vec![1u8; 100], vec![2u8; 100], vec![3u8; 100]];
        let mut bytes = build_avi(&frames, 25, b"MJPG");
        // Cut inside the third frame (before the trailing idx1 and audio).
        let third = bytes.windows(4).rposition(|w| w == b"00dc").unwrap();
        bytes.truncate(third + 50);
        let (_, chunks, err) = read_all(bytes);
        assert_eq!(chunks.len(), 2);
        assert!(
            matches!(err, Some(AviError::Truncated { frame: 2, .. })),
            "{err:?}"
        );
    }

    #[test]
    fn other_codecs_are_unsupported_with_advice() {
        let bytes = build_avi(&[vec![0; 4]], 25, b"XVID");
        let err = AviReader::new(Cursor::new(bytes)).unwrap_err();
        assert!(matches!(err, AviError::Unsupported(_)));
        assert!(err.to_string().contains("XVID"), "{err}");
    }

    #[test]
    fn an_hdrl_list_shorter_than_its_tag_is_malformed() {
        // The 88-byte file found by attacking main: `LIST` of size 0..3
        // whose body still starts with `hdrl` (the bytes of what follows).
        for size in 0u32..4 {
            let mut bytes = b"RIFF\x50\0\0\0AVI LIST".to_vec();
            bytes.extend_from_slice(&size.to_le_bytes());
            bytes.extend_from_slice(b"hdrl");
            bytes.resize(88, 0);
            let err = AviReader::new(Cursor::new(bytes)).unwrap_err();
            assert!(
                matches!(err, AviError::Malformed(_)),
                "size {size}: {err:?}"
            );
        }
    }

    #[test]
    fn garbage_is_malformed() {
        for bytes in [
            vec![],
            b"not a video at all, just text".to_vec(),
            b"RIFF\x04\0\0\0WAVE".to_vec(),
        ] {
            let err = AviReader::new(Cursor::new(bytes)).unwrap_err();
            assert!(matches!(err, AviError::Malformed(_)), "{err:?}");
        }
    }

    fn read_everything(bytes: Vec<u8>) {
        let Ok(mut r) = AviReader::new(Cursor::new(bytes)) else {
            return;
        };
        // Every chunk is at least 8 bytes, so a reader that makes progress
        // ends within len / 8 steps; more means it loops.
        for _ in 0..100_000 {
            match r.next_chunk() {
                Ok(Some(_)) => {}
                Ok(None) | Err(_) => return,
            }
        }
        panic!("the reader does not end");
    }

    fn seeds() -> Vec<Vec<u8>> {
        vec![
            build_avi(&[vec![1u8; 5], vec![], vec![3u8; 8]], 10, b"MJPG"),
            build_avi(&[vec![7u8; 3]], 25, b"mjpg"),
            // The 88-byte crash found on main.
            {
                let mut b = b"RIFF\x50\0\0\0AVI LIST\x02\0\0\0hdrl".to_vec();
                b.resize(88, 0);
                b
            },
        ]
    }

    #[test]
    fn fuzz_corpus_is_read_without_panicking() {
        for s in seeds() {
            read_everything(s);
        }
    }

    proptest::proptest! {
        #![proptest_config(crate::fuzz::config())]
        #[test]
        fn fuzz_avi_never_panics(bytes in crate::fuzz::outside_bytes(seeds())) {
            read_everything(bytes);
        }
    }
}
