//! The sidecar pressure track: a CSV recorded beside a video or a folder of
//! frames, replayed on the same clock (`roomsense replay --pressure`,
//! `roomsense enroll --pressure`).
//!
//! ```text
//! t,hpa
//! 0.00,1009.412
//! 0.25,1009.409
//! ```
//!
//! `t` is seconds since the recording started (the first frame of the video
//! is at 0, as `Frame::captured_at`), `hpa` the pressure in hectopascal. A
//! header row naming both columns is required (other columns, such as a
//! temperature, are ignored); lines starting with `#` are comments. Times
//! must not go back; a non-finite time or pressure, a negative time, or a
//! pressure no worn barometer reads (outside 300-1100 hPa, e.g. kPa written
//! as hPa) is refused, naming the file and the line.

use std::io::Write;
use std::path::Path;

use super::{PressureError, PressureSample, plausible_hpa};

/// Read a sidecar track.
pub fn read_track(path: &Path) -> Result<Vec<PressureSample>, PressureError> {
    let text = std::fs::read_to_string(path).map_err(|source| PressureError::Read {
        path: path.to_owned(),
        source,
    })?;
    parse_track(&text, path)
}

/// Parse sidecar text (`path` names it in errors).
pub fn parse_track(text: &str, path: &Path) -> Result<Vec<PressureSample>, PressureError> {
    let mut reader = csv::ReaderBuilder::new()
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .flexible(false)
        .from_reader(text.as_bytes());
    let track_err = |problem: String| PressureError::Track {
        path: path.to_owned(),
        problem,
    };
    let headers = reader
        .headers()
        .map_err(|e| track_err(format!("cannot read the header: {e}")))?
        .clone();
    let column = |name: &str| {
        headers.iter().position(|h| h == name).ok_or_else(|| {
            track_err(format!(
                "no `{name}` column (the header must name `t` and `hpa`)"
            ))
        })
    };
    let (ti, pi) = (column("t")?, column("hpa")?);
    let mut samples: Vec<PressureSample> = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|e| {
            let line = e.position().map_or(0, |p| p.line());
            PressureError::TrackLine {
                path: path.to_owned(),
                line,
                problem: e.to_string(),
            }
        })?;
        let line = record.position().map_or(0, |p| p.line());
        let bad = |problem: String| PressureError::TrackLine {
            path: path.to_owned(),
            line,
            problem,
        };
        let number = |i: usize, what: &str| -> Result<f64, PressureError> {
            let field = record.get(i).unwrap_or("");
            field
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad(format!("{what} {field:?} is not a finite number")))
        };
        let t = number(ti, "t")?;
        let hpa = number(pi, "hpa")?;
        if t < 0.0 {
            return Err(bad(format!(
                "t {t} is negative (seconds since the recording started)"
            )));
        }
        if !plausible_hpa(hpa) {
            return Err(bad(format!(
                "hpa {hpa} is no air pressure a worn sensor reads (300-1100 hPa; kPa must be multiplied by 10)"
            )));
        }
        if let Some(prev) = samples.last()
            && t < prev.t
        {
            return Err(bad(format!(
                "t {t} goes back (the line before is at {})",
                prev.t
            )));
        }
        samples.push(PressureSample { t, hpa });
    }
    if samples.is_empty() {
        return Err(track_err("holds no sample".into()));
    }
    Ok(samples)
}

/// A track consumed in time order beside frames: before each frame, the
/// samples at or before its time that were not given yet. The daemon
/// replays `--pressure` tracks this way, so the evaluation can feed a
/// simulated track exactly as the daemon would.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrackCursor {
    samples: Vec<PressureSample>,
    next: usize,
}

impl TrackCursor {
    /// `samples` in time order (as [`read_track`] and `sim::simulate` give them).
    pub fn new(samples: Vec<PressureSample>) -> TrackCursor {
        TrackCursor { samples, next: 0 }
    }

    /// The samples with `t` at or before `frame_t` not given yet (empty
    /// once the track is past `frame_t` or used up).
    pub fn due(&mut self, frame_t: f64) -> &[PressureSample] {
        let start = self.next;
        while self.samples.get(self.next).is_some_and(|s| s.t <= frame_t) {
            self.next += 1;
        }
        &self.samples[start..self.next]
    }

    /// Samples not given yet.
    pub fn remaining(&self) -> usize {
        self.samples.len() - self.next
    }
}

/// Write a sidecar track (what [`read_track`] reads).
pub fn write_track(path: &Path, samples: &[PressureSample]) -> Result<(), PressureError> {
    let err = |source| PressureError::Write {
        path: path.to_owned(),
        source,
    };
    let mut out = std::io::BufWriter::new(std::fs::File::create(path).map_err(err)?);
    writeln!(out, "t,hpa").map_err(err)?;
    for s in samples {
        writeln!(out, "{:.3},{:.4}", s.t, s.hpa).map_err(err)?;
    }
    out.flush().map_err(err)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_err(text: &str, needles: &[&str]) {
        let err = parse_track(text, Path::new("walk.pressure.csv"))
            .unwrap_err()
            .to_string();
        for n in needles {
            assert!(err.contains(n), "{n:?} not in {err:?}");
        }
    }

    #[test]
    fn a_good_track_parses_with_comments_and_extra_columns() {
        let text = "# recorded by a bmp280\nt,hpa,celsius\n0.0,1009.5,21.0\n0.25, 1009.49 ,21.0\n\n1.0,1009.4,21.1\n";
        let s = parse_track(text, Path::new("x.csv")).unwrap();
        assert_eq!(s.len(), 3);
        assert_eq!(
            s[1],
            PressureSample {
                t: 0.25,
                hpa: 1009.49
            }
        );
        // Column order does not matter.
        let s = parse_track("hpa,t\n1000,2\n", Path::new("x.csv")).unwrap();
        assert_eq!(
            s,
            [PressureSample {
                t: 2.0,
                hpa: 1000.0
            }]
        );
    }

    #[test]
    fn a_bad_line_is_named() {
        check_err(
            "t,hpa\n0,1000\n1,abc\n",
            &["walk.pressure.csv", "line 3", "abc"],
        );
        check_err("t,hpa\n0,1000\n1,NaN\n", &["line 3", "NaN"]);
        check_err("t,hpa\n0,1000\n1,inf\n", &["line 3"]);
        check_err("t,hpa\n0,101.3\n", &["line 2", "101.3", "kPa"]);
        check_err("t,hpa\n-1,1000\n", &["line 2", "negative"]);
        check_err("t,hpa\n0,1000\n2,1000\n1,1000\n", &["line 4", "goes back"]);
        check_err("t,hpa\n0,1000\n1,1000,3\n", &["line 3"]);
    }

    #[test]
    fn a_bad_header_or_empty_track_is_refused() {
        check_err("time,pressure\n0,1000\n", &["walk.pressure.csv", "`t`"]);
        check_err("t,hpa\n", &["no sample"]);
    }

    #[test]
    fn a_cursor_gives_each_sample_once_before_the_first_frame_at_or_after_it() {
        let s = |t| PressureSample { t, hpa: 1000.0 };
        let mut c = TrackCursor::new(vec![s(0.0), s(0.25), s(0.5), s(1.0), s(1.5)]);
        assert_eq!(c.due(0.4), [s(0.0), s(0.25)]);
        assert!(c.due(0.4).is_empty());
        assert_eq!(c.due(1.0), [s(0.5), s(1.0)]);
        assert_eq!(c.remaining(), 1);
        assert_eq!(c.due(9.0), [s(1.5)]);
        assert!(c.due(10.0).is_empty());
    }

    #[test]
    fn written_tracks_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.csv");
        let samples = [
            PressureSample {
                t: 0.0,
                hpa: 1001.2345,
            },
            PressureSample {
                t: 0.25,
                hpa: 1001.2,
            },
        ];
        write_track(&p, &samples).unwrap();
        assert_eq!(read_track(&p).unwrap(), samples);
        let err = read_track(&dir.path().join("missing.csv"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("missing.csv"), "{err}");
    }
}
