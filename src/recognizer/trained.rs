//! `<site>/training.toml`: how the site's model was trained, so enrolment
//! knows whether (and when) to train it again as the site grows (see
//! `crate::enroll::retrain`). A site without one came from
//! `train-codebook`.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::binfile::{self, FileError};
use super::landmarks::LandmarkError;

pub const TRAINING_FILE: &str = "training.toml";

/// How a site's model was trained (`<site>/training.toml`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingRecord {
    /// Trained by enrolment, with the default descriptor sized to the
    /// frames: enrolment retrains it as the site grows.
    pub from_enrolment: bool,
    /// Landmarks the site held when the model was trained.
    pub landmarks: usize,
    /// Frames the model was trained on.
    pub frames: usize,
}

impl TrainingRecord {
    /// The site's record; None for a site without one (`train-codebook`).
    pub fn load(dir: &Path) -> Result<Option<TrainingRecord>, LandmarkError> {
        let path = dir.join(TRAINING_FILE);
        match std::fs::read_to_string(&path) {
            Ok(text) => toml::from_str(&text)
                .map(Some)
                .map_err(|e| LandmarkError::Invalid {
                    path,
                    reason: e.message().to_owned(),
                }),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(source) => Err(LandmarkError::File(FileError::Read { path, source })),
        }
    }

    pub fn save(&self, dir: &Path) -> Result<(), LandmarkError> {
        let body = toml::to_string(self).map_err(|e| LandmarkError::Invalid {
            path: dir.join(TRAINING_FILE),
            reason: e.to_string(),
        })?;
        let text = format!(
            "# How this site's model was trained (written by roomsense enroll and\n# `landmarks retrain`; enrolment retrains when the landmarks have doubled).\n{body}"
        );
        Ok(binfile::write_atomic(
            &dir.join(TRAINING_FILE),
            text.as_bytes(),
        )?)
    }

    /// Whether enrolment should retrain a site that now holds `landmarks`.
    pub fn due(&self, landmarks: usize) -> bool {
        self.from_enrolment && landmarks >= 2 * self.landmarks.max(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn enrolment_retrains_when_the_landmarks_have_doubled() {
        let record = TrainingRecord {
            from_enrolment: true,
            landmarks: 40,
            frames: 60,
        };
        assert!(!record.due(79));
        assert!(record.due(80));
        let chosen = TrainingRecord {
            from_enrolment: false,
            ..record
        };
        assert!(!chosen.due(1000));
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(TrainingRecord::load(dir.path()).unwrap(), None);
        record.save(dir.path()).unwrap();
        assert_eq!(TrainingRecord::load(dir.path()).unwrap(), Some(record));
        std::fs::write(dir.path().join(TRAINING_FILE), "landmarks = \"x\"\n").unwrap();
        let err = TrainingRecord::load(dir.path()).unwrap_err().to_string();
        assert!(err.contains(TRAINING_FILE), "{err}");
    }
}
