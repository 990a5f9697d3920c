//! Where log lines go and how they look: stderr, for a terminal or for
//! journald.
//!
//! Under systemd, stderr is a stream to journald, which files each line at
//! the priority of its `<N>` prefix (sd-daemon(3): `<3>` error, `<4>`
//! warning, `<6>` info, `<7>` debug) and at `info` without one. So
//! `journalctl -u roomsense -p warning` finds the warnings only if every
//! line carries its prefix. journald time-stamps each line itself, so
//! there the lines carry no time of their own.
//!
//! The stream is journald's when `$JOURNAL_STREAM` (`<device>:<inode>`, set
//! by systemd) names the file stderr is open on; a child that inherited the
//! variable but writes elsewhere gets plain lines (systemd.exec(5) asks
//! for this check).

use std::fmt;

use tracing::{Event, Level, Subscriber};
use tracing_subscriber::EnvFilter;
use tracing_subscriber::fmt::format::{DefaultFields, Format, Writer};
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields};
use tracing_subscriber::registry::LookupSpan;

/// The variable systemd sets to the `device:inode` of the journal stream.
const JOURNAL_STREAM: &str = "JOURNAL_STREAM";

/// Start logging to stderr at `filter` (`info` by default, or `$RUST_LOG`).
/// Returns whether stderr goes to journald.
pub fn init(filter: Option<&str>) -> bool {
    let filter = match filter {
        Some(f) => EnvFilter::new(f),
        None => EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
    };
    let journal = stderr_is_journal();
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false);
    if journal {
        builder
            .with_ansi(false)
            .event_format(Journald::new())
            .init();
    } else {
        use std::io::IsTerminal;
        builder.with_ansi(std::io::stderr().is_terminal()).init();
    }
    journal
}

/// The `<N>` priority prefix (syslog's numbers) of a line at `level`.
pub fn priority(level: Level) -> u8 {
    match level {
        Level::ERROR => 3,
        Level::WARN => 4,
        Level::INFO => 6,
        Level::DEBUG | Level::TRACE => 7,
    }
}

/// The prefix for the fatal error `main` prints outside tracing: `<3>`
/// when stderr is journald's, nothing otherwise.
pub fn error_prefix(journal: bool) -> &'static str {
    if journal { "<3>" } else { "" }
}

/// Whether `$JOURNAL_STREAM` names the file stderr is open on.
fn stderr_is_journal() -> bool {
    let Some(value) = std::env::var_os(JOURNAL_STREAM) else {
        return false;
    };
    let Ok(stat) = rustix::fs::fstat(std::io::stderr()) else {
        return false;
    };
    names_stream(&value.to_string_lossy(), stat.st_dev, stat.st_ino)
}

/// `value` (`<device>:<inode>`, decimal) names the file with `dev` and `ino`.
pub fn names_stream(value: &str, dev: u64, ino: u64) -> bool {
    let Some((d, i)) = value.split_once(':') else {
        return false;
    };
    d.parse() == Ok(dev) && i.parse() == Ok(ino)
}

/// The default single-line format without a time stamp, each line opened
/// by its priority.
pub struct Journald {
    inner: Format<tracing_subscriber::fmt::format::Full, ()>,
}

impl Journald {
    pub fn new() -> Self {
        Journald {
            inner: Format::default().with_target(false).without_time(),
        }
    }
}

impl<S> FormatEvent<S, DefaultFields> for Journald
where
    S: Subscriber + for<'a> LookupSpan<'a>,
    DefaultFields: for<'a> FormatFields<'a>,
{
    fn format_event(
        &self,
        ctx: &FmtContext<'_, S, DefaultFields>,
        mut writer: Writer<'_>,
        event: &Event<'_>,
    ) -> fmt::Result {
        write!(writer, "<{}>", priority(*event.metadata().level()))?;
        self.inner.format_event(ctx, writer, event)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;
    use std::sync::{Arc, Mutex};

    /// A writer the test reads back.
    #[derive(Clone, Default)]
    struct Captured(Arc<Mutex<Vec<u8>>>);

    impl Write for Captured {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    fn journal_lines(emit: impl FnOnce()) -> Vec<String> {
        let out = Captured::default();
        let writer = out.clone();
        let subscriber = tracing_subscriber::fmt()
            .with_writer(move || writer.clone())
            .with_ansi(false)
            .with_max_level(Level::TRACE)
            .event_format(Journald::new())
            .finish();
        tracing::subscriber::with_default(subscriber, emit);
        let text = String::from_utf8(out.0.lock().unwrap().clone()).unwrap();
        text.lines().map(str::to_owned).collect()
    }

    #[test]
    fn every_line_opens_with_its_priority_and_has_no_time() {
        let lines = journal_lines(|| {
            tracing::error!("e");
            tracing::warn!(dev = "/dev/video0", "camera lost");
            tracing::info!("i");
            tracing::debug!("d");
            tracing::trace!("t");
        });
        let prefixes: Vec<&str> = lines.iter().map(|l| &l[..3]).collect();
        assert_eq!(prefixes, ["<3>", "<4>", "<6>", "<7>", "<7>"], "{lines:#?}");
        assert_eq!(lines[1], "<4> WARN camera lost dev=\"/dev/video0\"");
    }

    #[test]
    fn the_stream_is_named_by_device_and_inode() {
        assert!(names_stream("64773:123456", 64773, 123456));
        assert!(!names_stream("64773:123456", 64773, 123457));
        assert!(!names_stream("64773:123456", 1, 123456));
        assert!(!names_stream("64773", 64773, 0));
        assert!(!names_stream("", 0, 0));
        assert!(!names_stream("a:b", 0, 0));
    }

    #[test]
    fn the_fatal_error_carries_err_only_for_the_journal() {
        assert_eq!(error_prefix(true), "<3>");
        assert_eq!(error_prefix(false), "");
    }
}
