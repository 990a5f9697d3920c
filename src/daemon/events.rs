//! The `--events` file: one JSON object per line, for every recognised
//! frame, every announcement decided, every speech outcome and every camera
//! status change, camera or barometer. Replay tests compare the `utterance` lines with golden
//! files; people read the rest to see why something was (not) said.
//!
//! ```text
//! {"type":"recognition","frame":12,"t":12.0,"place":"floor1__kitchen","score":0.41,...}
//! {"type":"utterance","frame":14,"t":14.0,"place":"floor1__kitchen","kind":"place","text":"You are in floor 1, kitchen"}
//! {"type":"speech","frame":14,"kind":"place","outcome":"spoken","wav":"..."}
//! {"type":"capture","t":30.2,"status":"lost","cause":"..."}
//! {"type":"pressure","t":41.0,"status":"lost","cause":"cannot read .../in_pressure_input: ..."}
//! ```

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;

/// One line of the events file.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum EventRecord {
    /// One frame, whatever came of it.
    Recognition {
        frame: u64,
        t: f64,
        /// This frame's best-correlated place (null: unusable frame; a
        /// repeat's is the picture before's).
        place: Option<String>,
        score: Option<f32>,
        runner_up: Option<String>,
        runner_up_score: Option<f32>,
        /// ok, dark, covered, blurred, or repeat (the picture before again,
        /// pixel for pixel: no new evidence).
        quality: String,
        /// The temporal filter's most probable place and its posterior.
        belief: Option<String>,
        probability: f64,
        /// What is certain now: a place label, `floor:<floor>`, `area:<area>`, or null.
        certain: Option<String>,
        /// Ground truth, when replaying a labels CSV.
        #[serde(skip_serializing_if = "Option::is_none")]
        truth: Option<String>,
        /// Recognition time of this frame.
        ms: f64,
        /// The barometer's height (m, relative to its first reading); absent
        /// without a barometer.
        #[serde(skip_serializing_if = "Option::is_none")]
        height_m: Option<f64>,
        /// Matched against the building the wearer is in alone (a site of
        /// several buildings); absent when the whole site was searched.
        #[serde(skip_serializing_if = "std::ops::Not::not")]
        one_building: bool,
    },
    /// An announcement the daemon decided to make.
    Utterance {
        frame: Option<u64>,
        t: f64,
        /// The place (or `floor:`/`area:` group) it names; null for "not sure".
        place: Option<String>,
        kind: String,
        text: String,
    },
    /// What the speech stage did with an announcement.
    Speech {
        frame: Option<u64>,
        kind: String,
        text: String,
        /// spoken, stale or failed.
        outcome: String,
        /// played, no-audio-output or text.
        #[serde(skip_serializing_if = "Option::is_none")]
        delivery: Option<String>,
        #[serde(skip_serializing_if = "Option::is_none")]
        wav: Option<PathBuf>,
        #[serde(skip_serializing_if = "Option::is_none")]
        error: Option<String>,
    },
    /// The camera went away or came back.
    Capture {
        t: f64,
        status: String,
        #[serde(skip_serializing_if = "Option::is_none")]
        cause: Option<String>,
    },
    /// The barometer went away (lost) or came back (back).
    Pressure {
        t: f64,
        status: String,
        #[serde(skip_serializing_if = "Option::is_none")]
        cause: Option<String>,
    },
}

#[derive(Debug, thiserror::Error)]
#[error("cannot write events file {path}: {source}")]
pub struct EventsError {
    pub path: PathBuf,
    #[source]
    pub source: std::io::Error,
}

/// A JSON-lines writer. Each record reaches the file as one whole line when
/// [`EventLog::write`] returns: someone following the service's events file
/// (`tail -f`, a test driving a walk) sees every line as it happens, never
/// a block of them late or half a line. One write per line costs
/// microseconds, nothing next to a recognised frame.
#[derive(Debug)]
pub struct EventLog {
    path: PathBuf,
    out: File,
    /// The line being written, reused.
    line: Vec<u8>,
}

impl EventLog {
    pub fn create(path: &Path) -> Result<EventLog, EventsError> {
        let file = File::create(path).map_err(|source| EventsError {
            path: path.to_owned(),
            source,
        })?;
        Ok(EventLog {
            path: path.to_owned(),
            out: file,
            line: Vec::new(),
        })
    }

    pub fn write(&mut self, record: &EventRecord) -> Result<(), EventsError> {
        let err = |source| EventsError {
            path: self.path.clone(),
            source,
        };
        self.line.clear();
        serde_json::to_writer(&mut self.line, record).map_err(|e| err(e.into()))?;
        self.line.push(b'\n');
        self.out.write_all(&self.line).map_err(err)
    }

    pub fn flush(&mut self) -> Result<(), EventsError> {
        self.out.flush().map_err(|source| EventsError {
            path: self.path.clone(),
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_are_tagged_json_lines() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("e.jsonl");
        let mut log = EventLog::create(&p).unwrap();
        log.write(&EventRecord::Utterance {
            frame: Some(3),
            t: 3.0,
            place: Some("kitchen".into()),
            kind: "place".into(),
            text: "You are in kitchen".into(),
        })
        .unwrap();
        log.write(&EventRecord::Capture {
            t: 4.5,
            status: "lost".into(),
            cause: None,
        })
        .unwrap();
        log.flush().unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        let lines: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines[0]["type"], "utterance");
        assert_eq!(lines[0]["frame"], 3);
        assert_eq!(lines[1]["type"], "capture");
        assert!(lines[1].get("cause").is_none());
    }

    #[test]
    fn each_line_is_in_the_file_when_write_returns() {
        // Found in the drivers VM: a buffered `run --events` lagged a live
        // walk by many lines.
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("e.jsonl");
        let mut log = EventLog::create(&p).unwrap();
        for n in 1..=3 {
            log.write(&EventRecord::Capture {
                t: f64::from(n),
                status: "back".into(),
                cause: None,
            })
            .unwrap();
            let text = std::fs::read_to_string(&p).unwrap();
            assert_eq!(text.lines().count(), n as usize, "{text}");
            assert!(text.ends_with('\n'));
        }
    }
}
