//! Each announcement as the WAV file espeak-ng produced: RIFF, PCM format 1,
//! 16-bit, mono, at espeak-ng's sample rate. A reader for the same format
//! serves tests and evaluation.
//!
//! # Invariants
//! - A file appears under its final name complete or not at all: it is
//!   written to a hidden temporary file in the same directory, synced, and
//!   renamed (rename is atomic within a file system).
//! - File names sort in the order things were said:
//!   `{index:06}_frame{frame:06}_{label}.wav`, e.g.
//!   `000003_frame000120_floor10__hallway.wav`, or `noframe` when no frame
//!   triggered it. The index continues after the highest one already in the
//!   directory, so a restarted daemon never overwrites a recording.
//! - Labels keep letters, digits and `-`; `/` becomes `__`, anything else `_`.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use super::{Pcm, SpeechError, Utterance, UtteranceKind};

/// Bytes of the canonical 44-byte header before the samples.
const HEADER_LEN: usize = 44;
/// Longest label kept in a file name (bytes), well under NAME_MAX = 255.
const MAX_LABEL_BYTES: usize = 80;
const TEMP_SUFFIX: &str = ".tmp";

/// The complete WAV file for `pcm`: canonical 44-byte header, then the
/// samples little-endian.
pub fn wav_bytes(pcm: &Pcm) -> Vec<u8> {
    let data_len = u32::try_from(pcm.samples.len() * 2).unwrap_or(u32::MAX - 36);
    let mut out = Vec::with_capacity(HEADER_LEN + pcm.samples.len() * 2);
    out.extend_from_slice(b"RIFF");
    out.extend_from_slice(&(36 + data_len).to_le_bytes());
    out.extend_from_slice(b"WAVE");
    out.extend_from_slice(b"fmt ");
    out.extend_from_slice(&16u32.to_le_bytes()); // fmt chunk size
    out.extend_from_slice(&1u16.to_le_bytes()); // PCM
    out.extend_from_slice(&1u16.to_le_bytes()); // mono
    out.extend_from_slice(&pcm.sample_rate.to_le_bytes());
    out.extend_from_slice(&(pcm.sample_rate * 2).to_le_bytes()); // byte rate
    out.extend_from_slice(&2u16.to_le_bytes()); // block align
    out.extend_from_slice(&16u16.to_le_bytes()); // bits per sample
    out.extend_from_slice(b"data");
    out.extend_from_slice(&data_len.to_le_bytes());
    for s in &pcm.samples {
        out.extend_from_slice(&s.to_le_bytes());
    }
    out
}

/// Parse a 16-bit mono PCM WAV file (any chunk order, unknown chunks skipped).
pub fn parse_wav(bytes: &[u8]) -> Result<Pcm, String> {
    let u16_at = |at: usize| -> Option<u16> {
        bytes
            .get(at..at + 2)
            .map(|b| u16::from_le_bytes([b[0], b[1]]))
    };
    let u32_at = |at: usize| -> Option<u32> {
        bytes
            .get(at..at + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    };
    if bytes.get(0..4) != Some(b"RIFF") || bytes.get(8..12) != Some(b"WAVE") {
        return Err("no RIFF/WAVE header".into());
    }
    let mut at = 12;
    let mut sample_rate = None;
    while at + 8 <= bytes.len() {
        let id = &bytes[at..at + 4];
        let len = u32_at(at + 4).ok_or("truncated chunk header")? as usize;
        let body = at + 8;
        let end = body
            .checked_add(len)
            .filter(|&e| e <= bytes.len())
            .ok_or_else(|| {
                format!(
                    "chunk {:?} claims {len} bytes, only {} left",
                    String::from_utf8_lossy(id),
                    bytes.len() - body
                )
            })?;
        match id {
            b"fmt " => {
                let format = u16_at(body).ok_or("short fmt chunk")?;
                let channels = u16_at(body + 2).ok_or("short fmt chunk")?;
                let rate = u32_at(body + 4).ok_or("short fmt chunk")?;
                let bits = u16_at(body + 14).ok_or("short fmt chunk")?;
                if (format, channels, bits) != (1, 1, 16) {
                    return Err(format!(
                        "format {format}, {channels} channels, {bits} bits; expected PCM (1), 1 channel, 16 bits"
                    ));
                }
                sample_rate = Some(rate);
            }
            b"data" => {
                let rate = sample_rate.ok_or("data chunk before fmt chunk")?;
                if len % 2 != 0 {
                    return Err(format!("data chunk of odd length {len}"));
                }
                let samples = bytes[body..end]
                    .chunks_exact(2)
                    .map(|b| i16::from_le_bytes([b[0], b[1]]))
                    .collect();
                return Ok(Pcm {
                    sample_rate: rate,
                    samples,
                });
            }
            _ => {}
        }
        // Chunks are padded to an even length.
        at = end + (len & 1);
    }
    Err("no data chunk".into())
}

/// Read a WAV file written by [`write_wav_atomic`] (or any 16-bit mono PCM WAV).
pub fn read_wav(path: &Path) -> Result<Pcm, SpeechError> {
    let bytes = fs::read(path).map_err(|e| SpeechError::io("read", path, e))?;
    parse_wav(&bytes).map_err(|problem| SpeechError::BadWav {
        path: path.to_owned(),
        problem,
    })
}

/// Write `pcm` to `path` atomically: hidden temp file beside it, fsync, rename.
pub fn write_wav_atomic(path: &Path, pcm: &Pcm) -> Result<(), SpeechError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let temp = dir.join(format!(".{name}{TEMP_SUFFIX}"));
    let write = || -> std::io::Result<()> {
        let mut file = fs::File::create(&temp)?;
        file.write_all(&wav_bytes(pcm))?;
        // Durable before it becomes visible: on a battery-powered board a
        // power cut must not leave an empty file under the final name.
        file.sync_all()
    };
    if let Err(e) = write() {
        let _ = fs::remove_file(&temp);
        return Err(SpeechError::io("write", &temp, e));
    }
    fs::rename(&temp, path).map_err(|e| {
        let _ = fs::remove_file(&temp);
        SpeechError::io("rename into place", path, e)
    })
}

/// `place` as a file-name label: see the module invariants.
pub fn label(text: &str) -> String {
    let mut out = String::new();
    for c in text.trim().chars() {
        match c {
            '/' => out.push_str("__"),
            c if c.is_alphanumeric() || c == '-' => out.extend(c.to_lowercase()),
            _ => out.push('_'),
        }
        if out.len() >= MAX_LABEL_BYTES {
            break;
        }
    }
    while out.len() > MAX_LABEL_BYTES {
        out.pop();
    }
    out
}

/// The label of an utterance: the place for [`UtteranceKind::Place`], else
/// the kind, followed by the place if there is one.
fn utterance_label(u: &Utterance) -> String {
    let place = u.place.as_deref().map(label).filter(|l| !l.is_empty());
    match (u.kind, place) {
        (UtteranceKind::Place, Some(p)) => p,
        // "floor_2", not "floor_floor_2": a floor's label may already say so.
        (kind, Some(p)) if p.starts_with(&format!("{kind}_")) => p,
        (kind, Some(p)) => format!("{kind}_{p}"),
        (kind, None) => kind.as_str().to_owned(),
    }
}

/// The file name for the `index`-th recording of `u`.
pub fn file_name(index: u64, u: &Utterance) -> String {
    let frame = match u.frame {
        Some(f) => format!("frame{f:06}"),
        None => "noframe".to_owned(),
    };
    format!("{index:06}_{frame}_{}.wav", utterance_label(u))
}

/// Writes each announcement into one directory, in order.
#[derive(Debug)]
pub struct WavRecorder {
    dir: PathBuf,
    next_index: u64,
}

impl WavRecorder {
    /// Record into `dir`, creating it if needed. Numbering continues after
    /// the highest index already there; temp files left by a crash are removed.
    pub fn create(dir: &Path) -> Result<Self, SpeechError> {
        fs::create_dir_all(dir).map_err(|e| SpeechError::io("create directory", dir, e))?;
        let mut next_index = 0;
        let entries = fs::read_dir(dir).map_err(|e| SpeechError::io("list", dir, e))?;
        for entry in entries.flatten() {
            let name = entry.file_name();
            let name = name.to_string_lossy();
            if name.starts_with('.') && name.ends_with(TEMP_SUFFIX) {
                let _ = fs::remove_file(entry.path());
                continue;
            }
            if !name.ends_with(".wav") {
                continue;
            }
            let digits = name.split('_').next().unwrap_or("");
            if let Ok(index) = digits.parse::<u64>() {
                next_index = next_index.max(index + 1);
            }
        }
        Ok(WavRecorder {
            dir: dir.to_owned(),
            next_index,
        })
    }

    /// The directory recordings go to.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Write `pcm` for `u`; returns the file's path.
    pub fn record(&mut self, u: &Utterance, pcm: &Pcm) -> Result<PathBuf, SpeechError> {
        let path = self.dir.join(file_name(self.next_index, u));
        write_wav_atomic(&path, pcm)?;
        self.next_index += 1;
        Ok(path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pcm(samples: Vec<i16>) -> Pcm {
        Pcm {
            sample_rate: 22050,
            samples,
        }
    }

    #[test]
    fn header_is_canonical() {
        let bytes = wav_bytes(&pcm(vec![1, -2, 300]));
        assert_eq!(bytes.len(), 44 + 6);
        assert_eq!(&bytes[0..4], b"RIFF");
        assert_eq!(u32::from_le_bytes(bytes[4..8].try_into().unwrap()), 36 + 6);
        assert_eq!(&bytes[8..16], b"WAVEfmt ");
        assert_eq!(u32::from_le_bytes(bytes[16..20].try_into().unwrap()), 16);
        assert_eq!(u16::from_le_bytes(bytes[20..22].try_into().unwrap()), 1);
        assert_eq!(u16::from_le_bytes(bytes[22..24].try_into().unwrap()), 1);
        assert_eq!(u32::from_le_bytes(bytes[24..28].try_into().unwrap()), 22050);
        assert_eq!(u32::from_le_bytes(bytes[28..32].try_into().unwrap()), 44100);
        assert_eq!(u16::from_le_bytes(bytes[32..34].try_into().unwrap()), 2);
        assert_eq!(u16::from_le_bytes(bytes[34..36].try_into().unwrap()), 16);
        assert_eq!(&bytes[36..40], b"data");
        assert_eq!(u32::from_le_bytes(bytes[40..44].try_into().unwrap()), 6);
        assert_eq!(&bytes[44..], &[1, 0, 0xfe, 0xff, 0x2c, 0x01]);
    }

    #[test]
    fn reader_skips_unknown_chunks_and_rejects_other_formats() {
        let mut bytes = wav_bytes(&pcm(vec![7, 8]));
        // Insert an odd-length LIST chunk (padded) between fmt and data.
        let list = [b"LIST".as_slice(), &3u32.to_le_bytes(), b"abc\0"].concat();
        bytes.splice(36..36, list);
        assert_eq!(parse_wav(&bytes).unwrap().samples, vec![7, 8]);

        let mut stereo = wav_bytes(&pcm(vec![7, 8]));
        stereo[22] = 2;
        assert!(parse_wav(&stereo).unwrap_err().contains("2 channels"));
        assert!(parse_wav(b"RIFX....WAVE").is_err());
        let truncated = &wav_bytes(&pcm(vec![1; 10]))[..50];
        assert!(
            parse_wav(truncated)
                .unwrap_err()
                .contains("claims 20 bytes")
        );
    }

    proptest::proptest! {
        #[test]
        fn write_then_read_is_identity(samples in proptest::collection::vec(proptest::num::i16::ANY, 0..500),
                                       rate in 8000u32..48000) {
            let p = Pcm { sample_rate: rate, samples };
            proptest::prop_assert_eq!(parse_wav(&wav_bytes(&p)).unwrap(), p);
        }

        #[test]
        fn labels_are_safe_file_name_parts(s in ".{0,200}") {
            let l = label(&s);
            proptest::prop_assert!(l.len() <= MAX_LABEL_BYTES);
            proptest::prop_assert!(!l.contains('/') && !l.contains('\0') && !l.contains('.'));
        }
    }

    #[test]
    fn labels_and_names() {
        assert_eq!(label("floor10/hallway"), "floor10__hallway");
        assert_eq!(label("the Kitchen"), "the_kitchen");
        assert_eq!(label("baño"), "baño");
        assert_eq!(label("../etc"), "____etc");
        let u = Utterance::new(UtteranceKind::Place, "You are in the hallway")
            .with_place("floor10/hallway")
            .with_frame(Some(120));
        assert_eq!(file_name(3, &u), "000003_frame000120_floor10__hallway.wav");
        let lost = Utterance::new(UtteranceKind::CameraLost, "Camera lost");
        assert_eq!(file_name(4, &lost), "000004_noframe_camera-lost.wav");
        let floor = Utterance::new(UtteranceKind::Floor, "You are on floor 2")
            .with_place("floor 2")
            .with_frame(Some(7));
        assert_eq!(file_name(12, &floor), "000012_frame000007_floor_2.wav");
        let area = Utterance::new(UtteranceKind::Area, "You are in a hallway")
            .with_place("area:hallway")
            .with_frame(Some(8));
        assert_eq!(file_name(13, &area), "000013_frame000008_area_hallway.wav");
        let basement = Utterance::new(UtteranceKind::Floor, "You are on basement 3")
            .with_place("floor:basement3")
            .with_frame(Some(9));
        assert_eq!(
            file_name(14, &basement),
            "000014_frame000009_floor_basement3.wav"
        );
    }

    #[test]
    fn recorder_numbers_in_order_resumes_and_leaves_no_temp_files() {
        let dir = tempfile::tempdir().unwrap();
        let sub = dir.path().join("utterances");
        let mut rec = WavRecorder::create(&sub).unwrap();
        let u = |place: &str, frame| {
            Utterance::new(UtteranceKind::Place, format!("You are in {place}"))
                .with_place(place)
                .with_frame(Some(frame))
        };
        let a = rec.record(&u("kitchen", 5), &pcm(vec![1, 2])).unwrap();
        let b = rec.record(&u("hall", 9), &pcm(vec![3])).unwrap();
        assert!(a.ends_with("000000_frame000005_kitchen.wav"));
        assert!(b.ends_with("000001_frame000009_hall.wav"));
        assert_eq!(read_wav(&b).unwrap().samples, vec![3]);

        // A crash left a temp file; a restart removes it and continues at 2.
        fs::write(sub.join(".000002_frame000010_x.wav.tmp"), b"partial").unwrap();
        let mut again = WavRecorder::create(&sub).unwrap();
        let c = again.record(&u("kitchen", 11), &pcm(vec![4])).unwrap();
        assert!(c.ends_with("000002_frame000011_kitchen.wav"));
        let mut names: Vec<_> = fs::read_dir(&sub)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        assert_eq!(
            names,
            [
                "000000_frame000005_kitchen.wav",
                "000001_frame000009_hall.wav",
                "000002_frame000011_kitchen.wav"
            ]
        );
    }

    #[test]
    fn unwritable_directory_is_an_io_error_with_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("not-a-dir");
        fs::write(&file, b"").unwrap();
        let err = WavRecorder::create(&file.join("sub")).unwrap_err();
        assert!(err.to_string().contains("not-a-dir"), "{err}");
        assert!(err.retry_helps());
    }
}
