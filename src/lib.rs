//! roomsense: tells a blind person which room they are in.
//!
//! The pipeline, in the order a frame travels: [`capture`] yields
//! [`frame::Frame`]s, [`features`] turns one into a descriptor,
//! [`recognizer`] matches it against the enrolled landmarks and decides over
//! time, [`speech`] says the result, and [`daemon`] wires the stages together.
//! [`eval`] measures the recognition on labelled data.

pub mod capture;
pub mod config;
pub mod daemon;
pub mod dataset;
pub mod demo;
pub mod enroll;
pub mod eval;
pub mod features;
pub mod frame;
#[cfg(test)]
pub(crate) mod fuzz;
pub mod input;
pub mod options;
pub mod pressure;
pub mod recognizer;
pub mod speech;

static PROCESS_START: std::sync::OnceLock<std::time::Instant> = std::sync::OnceLock::new();

/// Mark the process's start: `main` calls it first, so
/// [`since_process_start`] counts from there (the exec and the dynamic
/// loader before it, a few milliseconds, are not seen).
pub fn mark_process_start() {
    PROCESS_START.get_or_init(std::time::Instant::now);
}

/// Time since [`mark_process_start`] (or since this first call).
pub fn since_process_start() -> std::time::Duration {
    PROCESS_START.get_or_init(std::time::Instant::now).elapsed()
}

/// An error and its causes on one line, each said once: "cannot read config
/// x.toml: No such file or directory (os error 2)". A message that already
/// quotes its cause (thiserror's `"...: {source}"` beside `#[source]`) is
/// not followed by the cause again, as anyhow's `{:#}` would.
pub fn error_line(err: &dyn std::error::Error) -> String {
    let mut line = err.to_string();
    let mut cause = err.source();
    while let Some(c) = cause {
        let text = c.to_string();
        if !line.contains(&text) {
            line.push_str(": ");
            line.push_str(&text);
        }
        cause = c.source();
    }
    line
}

#[cfg(test)]
mod tests {
    #[test]
    fn an_error_line_says_each_cause_once() {
        let io = std::io::Error::from(std::io::ErrorKind::NotFound);
        let quoted = anyhow::Error::new(crate::config::ConfigError::Read {
            path: "x.toml".into(),
            source: io,
        });
        let line = super::error_line(quoted.as_ref());
        assert_eq!(line.matches("not found").count(), 1, "{line}");
        let chained = quoted.context("cannot start");
        let line = super::error_line(chained.as_ref());
        assert!(
            line.starts_with("cannot start: cannot read config x.toml: "),
            "{line}"
        );
        assert_eq!(line.matches("not found").count(), 1, "{line}");
    }
}
