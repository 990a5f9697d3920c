//! The daemon's configuration: `RawConfig` (what serde reads, every key with
//! its default) and its validation into specs the stages trust.
//!
//! Each stage owns the options of its section (`capture::CaptureOptions`,
//! `speech::SpeechOptions`, ...) and validates them into a spec; this module
//! composes the sections, rejects unknown keys, and reports a bad value with
//! its dotted key and the line it is on.

/// A value that parsed but is not acceptable, named by its dotted key.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{key}` {problem}")]
pub struct InvalidValue {
    /// Dotted key, relative to the section until [`InvalidValue::within`] adds it.
    pub key: String,
    /// What is wrong, with the value and the accepted range.
    pub problem: String,
}

impl InvalidValue {
    pub fn new(key: impl Into<String>, problem: impl Into<String>) -> Self {
        InvalidValue {
            key: key.into(),
            problem: problem.into(),
        }
    }

    /// Prefix the key with the section it was found in.
    pub fn within(mut self, section: &str) -> Self {
        self.key = format!("{section}.{}", self.key);
        self
    }
}
