//! Telling systemd how the daemon is doing: the `sd_notify(3)` protocol.
//!
//! The unit is `Type=notify` with `WatchdogSec=` (systemd/roomsense.service):
//! the daemon sends `READY=1` once capture, landmarks and speech are up,
//! `WATCHDOG=1` from the recognizer loop at [`Notifier::ping_period`],
//! `RELOADING=1` on SIGHUP and `STOPPING=1` on shutdown.
//!
//! Two layers, so that tests never touch the process-global environment:
//! [`Notifier::from_env`] reads `$NOTIFY_SOCKET`, `$WATCHDOG_USEC` and
//! `$WATCHDOG_PID` and hands them to [`Notifier::from_vars`];
//! [`Notifier::to_socket`] takes the socket path explicitly.
//!
//! Invariants: without `$NOTIFY_SOCKET` every call is a no-op; a failed send
//! is never an error to the caller (systemd's watchdog is the judge of a
//! daemon that stops notifying), it is logged with `warn!` the first time and
//! at `debug` after that; a send never blocks (a busy PID 1 must not stall
//! the recognizer loop).
//!
//! Messages are formatted by the `sd-notify` crate's [`NotifyState`]; the
//! socket is our own because that crate reads the environment on every call
//! and knows no abstract (`@`) socket addresses.

use std::ffi::{OsStr, OsString};
use std::io;
use std::os::linux::net::SocketAddrExt;
use std::os::unix::ffi::OsStrExt;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use sd_notify::NotifyState;

/// The environment variable naming the service manager's datagram socket.
pub const NOTIFY_SOCKET: &str = "NOTIFY_SOCKET";
/// The watchdog timeout in microseconds, set when the unit has `WatchdogSec=`.
pub const WATCHDOG_USEC: &str = "WATCHDOG_USEC";
/// The PID the watchdog applies to; absent means "the main process".
pub const WATCHDOG_PID: &str = "WATCHDOG_PID";

/// Pings per watchdog timeout: sd_watchdog_enabled(3) recommends pinging at
/// half the interval, so one late ping is not yet a kill.
const PINGS_PER_TIMEOUT: u32 = 2;

/// Talks to the service manager, or does nothing when there is none.
#[derive(Debug)]
pub struct Notifier {
    target: Option<Target>,
    watchdog: Option<Duration>,
}

#[derive(Debug)]
struct Target {
    socket: UnixDatagram,
    addr: SocketAddr,
    /// Shown in log lines: the address as systemd gave it.
    display: OsString,
    /// Set after the first failure has been logged at `warn`.
    warned: AtomicBool,
}

impl Notifier {
    /// A notifier that sends nothing: not running under systemd.
    pub fn disabled() -> Self {
        Notifier {
            target: None,
            watchdog: None,
        }
    }

    /// Read `$NOTIFY_SOCKET`, `$WATCHDOG_USEC` and `$WATCHDOG_PID`.
    pub fn from_env() -> Self {
        Self::from_vars(
            std::env::var_os(NOTIFY_SOCKET).as_deref(),
            std::env::var_os(WATCHDOG_USEC).as_deref(),
            std::env::var_os(WATCHDOG_PID).as_deref(),
            std::process::id(),
        )
    }

    /// What [`Notifier::from_env`] does, with the variables' values and this
    /// process's PID passed in.
    ///
    /// An empty or unusable socket address disables notification (logged);
    /// the watchdog is enabled only for a positive `watchdog_usec` and a
    /// `watchdog_pid` that is absent or equal to `own_pid`, as
    /// sd_watchdog_enabled(3) specifies.
    pub fn from_vars(
        notify_socket: Option<&OsStr>,
        watchdog_usec: Option<&OsStr>,
        watchdog_pid: Option<&OsStr>,
        own_pid: u32,
    ) -> Self {
        let target = notify_socket
            .filter(|s| !s.is_empty())
            .and_then(|s| match Target::new(s) {
                Ok(target) => Some(target),
                Err(err) => {
                    tracing::warn!(
                        cause = %err,
                        socket = %s.to_string_lossy(),
                        "cannot use $NOTIFY_SOCKET; systemd will not hear from the daemon"
                    );
                    None
                }
            });
        Notifier {
            watchdog: target
                .as_ref()
                .and_then(|_| watchdog_from_vars(watchdog_usec, watchdog_pid, own_pid)),
            target,
        }
    }

    /// Send to the socket at `path` (a test's own socket, say), with the
    /// given watchdog timeout.
    pub fn to_socket(path: &Path, watchdog: Option<Duration>) -> io::Result<Self> {
        Ok(Notifier {
            target: Some(Target::new(path.as_os_str())?),
            watchdog,
        })
    }

    /// Whether notifications go anywhere.
    pub fn is_enabled(&self) -> bool {
        self.target.is_some()
    }

    /// Start-up (or a reload) is complete: `READY=1`. systemd arms the
    /// watchdog from this moment; until then `TimeoutStartSec=` applies.
    pub fn ready(&self) {
        self.send(&[NotifyState::Ready]);
    }

    /// The daemon is alive: `WATCHDOG=1`. Call it from the loop whose progress
    /// matters (the recognizer), every [`Notifier::ping_period`].
    pub fn watchdog(&self) {
        self.send(&[NotifyState::Watchdog]);
    }

    /// A one-line status for `systemctl status`: `STATUS=...`. Newlines would
    /// end the assignment, so they become spaces.
    pub fn status(&self, status: &str) {
        let line = status.replace(['\n', '\r'], " ");
        self.send(&[NotifyState::Status(&line)]);
    }

    /// Shutdown has begun: `STOPPING=1`.
    pub fn stopping(&self) {
        self.send(&[NotifyState::Stopping]);
    }

    /// A reload (SIGHUP) has begun: `RELOADING=1` with `MONOTONIC_USEC=`,
    /// which systemd ≥ 253 requires for `Type=notify-reload` and older ones
    /// ignore. Send [`Notifier::ready`] when the reload is done.
    pub fn reloading(&self) {
        if self.target.is_none() {
            return;
        }
        match NotifyState::monotonic_usec_now() {
            Ok(now) => self.send(&[NotifyState::Reloading, now]),
            Err(err) => {
                // Without the timestamp systemd ≥ 253 would reject the
                // message; RELOADING=1 alone still shows the state to
                // older ones and to `systemctl status`.
                tracing::warn!(cause = %err, "cannot read CLOCK_MONOTONIC for MONOTONIC_USEC");
                self.send(&[NotifyState::Reloading]);
            }
        }
    }

    /// The watchdog timeout systemd enforces (`WatchdogSec=`), if it applies
    /// to this process. Ping at [`Notifier::ping_period`], not at this.
    pub fn watchdog_interval(&self) -> Option<Duration> {
        self.watchdog
    }

    /// How often to send [`Notifier::watchdog`]: half the timeout.
    pub fn ping_period(&self) -> Option<Duration> {
        self.watchdog.map(|timeout| timeout / PINGS_PER_TIMEOUT)
    }

    fn send(&self, states: &[NotifyState<'_>]) {
        let Some(target) = &self.target else {
            return;
        };
        let message = format_message(states);
        if let Err(err) = target.send(message.as_bytes()) {
            if target.warned.swap(true, Ordering::Relaxed) {
                tracing::debug!(cause = %err, message = %message.trim_end(), "sd_notify failed again");
            } else {
                tracing::warn!(
                    cause = %err,
                    socket = %target.display.to_string_lossy(),
                    message = %message.trim_end(),
                    "sd_notify failed; later failures are logged at debug"
                );
            }
        }
    }
}

impl Target {
    fn new(address: &OsStr) -> io::Result<Self> {
        let bytes = address.as_bytes();
        // A leading '@' names a socket in the abstract namespace (systemd's
        // user and container managers use them), sd_notify(3).
        let addr = match bytes.strip_prefix(b"@") {
            Some(name) => SocketAddr::from_abstract_name(name)?,
            None => SocketAddr::from_pathname(Path::new(address))?,
        };
        let socket = UnixDatagram::unbound()?;
        socket.set_nonblocking(true)?;
        Ok(Target {
            socket,
            addr,
            display: address.to_owned(),
            warned: AtomicBool::new(false),
        })
    }

    fn send(&self, message: &[u8]) -> io::Result<()> {
        // Addressed per datagram, not connected: a re-executed systemd
        // re-creates its socket and the next ping still arrives.
        let sent = self.socket.send_to_addr(message, &self.addr)?;
        if sent == message.len() {
            Ok(())
        } else {
            Err(io::Error::new(
                io::ErrorKind::WriteZero,
                format!("sent {sent} of {} bytes", message.len()),
            ))
        }
    }
}

/// One assignment per line, each ending in a newline, as libsystemd sends them.
fn format_message(states: &[NotifyState<'_>]) -> String {
    states.iter().map(|state| format!("{state}\n")).collect()
}

fn watchdog_from_vars(usec: Option<&OsStr>, pid: Option<&OsStr>, own_pid: u32) -> Option<Duration> {
    let usec = usec?;
    let Some(usec) = usec.to_str().and_then(|s| s.parse::<u64>().ok()) else {
        tracing::warn!(value = %usec.to_string_lossy(), "ignoring unparsable $WATCHDOG_USEC");
        return None;
    };
    if usec == 0 {
        return None;
    }
    if let Some(pid) = pid {
        match pid.to_str().and_then(|s| s.parse::<u32>().ok()) {
            Some(pid) if pid == own_pid => {}
            // Meant for another process (we were forked by the main one).
            Some(_) => return None,
            None => {
                tracing::warn!(value = %pid.to_string_lossy(), "ignoring unparsable $WATCHDOG_PID");
                return None;
            }
        }
    }
    Some(Duration::from_micros(usec))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A socket standing in for systemd's, in its own temporary folder.
    struct Manager {
        _dir: tempfile::TempDir,
        path: std::path::PathBuf,
        socket: UnixDatagram,
    }

    impl Manager {
        fn new() -> Manager {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("notify");
            let socket = UnixDatagram::bind(&path).unwrap();
            socket.set_nonblocking(true).unwrap();
            Manager {
                _dir: dir,
                path,
                socket,
            }
        }

        fn notifier(&self) -> Notifier {
            Notifier::to_socket(&self.path, None).unwrap()
        }

        /// Every datagram received so far, in order.
        fn received(&self) -> Vec<String> {
            let mut out = Vec::new();
            let mut buf = [0u8; 4096];
            loop {
                match self.socket.recv(&mut buf) {
                    Ok(n) => out.push(String::from_utf8(buf[..n].to_vec()).unwrap()),
                    Err(err) if err.kind() == io::ErrorKind::WouldBlock => return out,
                    Err(err) => panic!("recv failed: {err}"),
                }
            }
        }
    }

    fn check(send: impl FnOnce(&Notifier), expected: &[&str]) {
        let manager = Manager::new();
        send(&manager.notifier());
        assert_eq!(manager.received(), expected);
    }

    #[test]
    fn ready() {
        check(|n| n.ready(), &["READY=1\n"]);
    }

    #[test]
    fn watchdog() {
        check(|n| n.watchdog(), &["WATCHDOG=1\n"]);
    }

    #[test]
    fn stopping() {
        check(|n| n.stopping(), &["STOPPING=1\n"]);
    }

    #[test]
    fn status() {
        check(|n| n.status("kitchen (0.91)"), &["STATUS=kitchen (0.91)\n"]);
    }

    #[test]
    fn status_newlines_cannot_inject_assignments() {
        check(|n| n.status("ok\nREADY=1"), &["STATUS=ok READY=1\n"]);
    }

    #[test]
    fn one_datagram_per_call_in_order() {
        check(
            |n| {
                n.ready();
                n.watchdog();
                n.watchdog();
                n.stopping();
            },
            &["READY=1\n", "WATCHDOG=1\n", "WATCHDOG=1\n", "STOPPING=1\n"],
        );
    }

    #[test]
    fn reloading_carries_the_monotonic_time() {
        let manager = Manager::new();
        let notifier = manager.notifier();
        let before = monotonic_usec();
        notifier.reloading();
        let after = monotonic_usec();

        let received = manager.received();
        assert_eq!(received.len(), 1, "{received:?}");
        let usec = received[0]
            .strip_prefix("RELOADING=1\nMONOTONIC_USEC=")
            .and_then(|rest| rest.strip_suffix('\n'))
            .unwrap_or_else(|| panic!("unexpected datagram {:?}", received[0]));
        let usec: i128 = usec.parse().unwrap();
        assert!(
            before <= usec && usec <= after,
            "{before} <= {usec} <= {after}"
        );
    }

    fn monotonic_usec() -> i128 {
        match NotifyState::monotonic_usec_now().unwrap() {
            NotifyState::MonotonicUsec(usec) => usec,
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn abstract_socket_address() {
        let name = format!("roomsense-notify-test-{}", std::process::id());
        let addr = SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
        let manager = UnixDatagram::bind_addr(&addr).unwrap();
        let notifier = Notifier::from_vars(Some(OsStr::new(&format!("@{name}"))), None, None, 1);
        notifier.ready();
        let mut buf = [0u8; 64];
        let n = manager.recv(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"READY=1\n");
    }

    #[test]
    fn without_a_socket_everything_is_a_no_op() {
        let notifier = Notifier::from_vars(None, Some(OsStr::new("10000000")), None, 1);
        assert!(!notifier.is_enabled());
        assert_eq!(notifier.watchdog_interval(), None);
        notifier.ready();
        notifier.watchdog();
        notifier.status("x");
        notifier.reloading();
        notifier.stopping();
        assert!(!Notifier::from_vars(Some(OsStr::new("")), None, None, 1).is_enabled());
        assert!(!Notifier::disabled().is_enabled());
    }

    #[test]
    fn a_missing_socket_warns_once_and_never_fails() {
        let dir = tempfile::tempdir().unwrap();
        let notifier = Notifier::to_socket(&dir.path().join("gone"), None).unwrap();
        let warned = || {
            notifier
                .target
                .as_ref()
                .unwrap()
                .warned
                .load(Ordering::Relaxed)
        };
        assert!(!warned());
        notifier.ready();
        assert!(warned());
        notifier.watchdog();
        assert!(warned());
    }

    fn watchdog_of(usec: Option<&str>, pid: Option<&str>, own_pid: u32) -> Option<Duration> {
        watchdog_from_vars(usec.map(OsStr::new), pid.map(OsStr::new), own_pid)
    }

    #[test]
    fn watchdog_interval_from_vars() {
        assert_eq!(
            watchdog_of(Some("10000000"), None, 7),
            Some(Duration::from_secs(10))
        );
        assert_eq!(
            watchdog_of(Some("10000000"), Some("7"), 7),
            Some(Duration::from_secs(10))
        );
        // For another process, disabled, zero, garbage: no watchdog.
        assert_eq!(watchdog_of(Some("10000000"), Some("8"), 7), None);
        assert_eq!(watchdog_of(None, Some("7"), 7), None);
        assert_eq!(watchdog_of(Some("0"), None, 7), None);
        assert_eq!(watchdog_of(Some("ten"), None, 7), None);
        assert_eq!(watchdog_of(Some("10000000"), Some("seven"), 7), None);
    }

    #[test]
    fn pings_at_half_the_timeout() {
        let manager = Manager::new();
        let notifier = Notifier::from_vars(
            Some(manager.path.as_os_str()),
            Some(OsStr::new("10000000")),
            Some(OsStr::new("42")),
            42,
        );
        assert_eq!(notifier.watchdog_interval(), Some(Duration::from_secs(10)));
        assert_eq!(notifier.ping_period(), Some(Duration::from_secs(5)));
        let no_watchdog = Notifier::to_socket(&manager.path, None).unwrap();
        assert_eq!(no_watchdog.ping_period(), None);
    }
}
