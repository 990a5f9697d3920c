//! The validation error every stage's `*Options::validate` returns: a leaf
//! module, so that `features`, `capture`, `recognizer`, `speech` and
//! `pressure` need not import `config` (which imports all of them) to say
//! that a value is out of range, and the range check they share. `config`
//! adds the section and the line.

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

/// `value` if it is finite and within `lo..=hi`, else the error naming `key`,
/// the value and the range.
pub(crate) fn check_f64(key: &str, value: f64, (lo, hi): (f64, f64)) -> Result<f64, InvalidValue> {
    if value.is_finite() && (lo..=hi).contains(&value) {
        Ok(value)
    } else {
        Err(InvalidValue::new(
            key,
            format!("is {value}, expected {lo} to {hi}"),
        ))
    }
}
