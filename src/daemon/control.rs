//! The local control socket: a "where am I?" button (or a screen reader
//! script) connects to a unix stream socket and sends one line.
//!
//! ```text
//! where        -> says where the wearer is now; answers with what was said
//! status       -> one line of JSON: place, fps, frames, dropped, uptime, barometer height
//! <action>     -> what a button does (crate::input::Action): repeat, louder,
//!                 quieter, faster, slower, pause, resume, pause-resume;
//!                 answers with what was said
//! say-status   -> the spoken status (a long press of the "where" button)
//! ```
//!
//! `echo where | socat - UNIX-CONNECT:/run/roomsense/control.sock`, or
//! `roomsense` itself is not needed: any program that can write a line.
//! The socket file is created with mode 0660 (the group may press the button).
//!
//! Invariants (the socket is the daemon's only input from other programs, so
//! nothing a client does may cost more than a bounded amount):
//! - a line is at most [`MAX_LINE`] bytes; a longer one is answered with an
//!   error (which never echoes more than [`ECHO_LEN`] bytes of it) and the
//!   connection is closed;
//! - a client that sends no complete line, or reads no answer, for
//!   [`IDLE_TIMEOUT`] is disconnected;
//! - at most `max_connections` clients are served at once; the next one is
//!   told so and closed, so file descriptors never run out because of it;
//! - an existing file at the socket path is replaced only if it is a socket
//!   nobody answers on (left by a crash); a regular file, or a socket a live
//!   instance still serves, is an error.

use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::{UnixListener, UnixStream};
use tokio::sync::{Semaphore, mpsc, oneshot};

use crate::input::Action;

/// The longest command line (the longest command is "where am i?"; a few
/// hundred bytes leaves room for whitespace and a future argument).
pub const MAX_LINE: usize = 256;
/// How much of an unknown command is quoted back in the error.
pub const ECHO_LEN: usize = 32;
/// A connection with no complete line (or an unread answer) for this long is closed.
pub const IDLE_TIMEOUT: Duration = Duration::from_secs(10);
/// After refusing a connection's input, how long and how much of what it
/// still sends is read and dropped so that it gets the error line (closing
/// a socket with unread input resets it, and the answer is lost).
const LINGER: Duration = Duration::from_secs(1);
const LINGER_BYTES: u64 = 4 << 20;
/// Pause after a failed accept (EMFILE and the like) before the next one.
const ACCEPT_BACKOFF: Duration = Duration::from_millis(200);

/// A request from a client, with where to send the answer.
#[derive(Debug)]
pub struct ControlRequest {
    pub command: Command,
    pub reply: oneshot::Sender<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// The status as JSON, for programs.
    Status,
    /// What a button does; the answer is what was said.
    Act(Action),
}

impl Command {
    fn parse(line: &str) -> Option<Command> {
        match line.trim().to_ascii_lowercase().as_str() {
            "where am i" | "where am i?" => Some(Command::Act(Action::Where)),
            "status" => Some(Command::Status),
            "say-status" | "say status" => Some(Command::Act(Action::Status)),
            other => Action::parse(other)
                .filter(|&a| a != Action::Status)
                .map(Command::Act),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    #[error("cannot listen on control socket {path}: {source}")]
    Listen {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(
        "{path} exists and is not a socket; refusing to replace it (remove it or set [daemon] control_socket)"
    )]
    NotASocket { path: PathBuf },
    #[error(
        "another roomsense is serving on {path}; stop it first (or set another [daemon] control_socket)"
    )]
    InUse { path: PathBuf },
}

/// Remove a socket file a crashed run left behind; refuse anything else.
fn clear_stale(path: &Path) -> Result<(), ControlError> {
    let meta = match std::fs::symlink_metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(source) => {
            return Err(ControlError::Listen {
                path: path.to_owned(),
                source,
            });
        }
    };
    if !meta.file_type().is_socket() {
        return Err(ControlError::NotASocket {
            path: path.to_owned(),
        });
    }
    if std::os::unix::net::UnixStream::connect(path).is_ok() {
        return Err(ControlError::InUse {
            path: path.to_owned(),
        });
    }
    std::fs::remove_file(path).map_err(|source| ControlError::Listen {
        path: path.to_owned(),
        source,
    })
}

/// Remove the socket file at `path` once nobody serves it (a clean stop);
/// anything else there is left alone.
pub fn remove_socket(path: &Path) {
    if std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_socket()) {
        let _ = std::fs::remove_file(path);
    }
}

/// Bind `path` (replacing a stale socket file) and serve requests into
/// `requests`, at most `max_connections` clients at once, until the task is
/// dropped.
pub fn listen(
    path: &Path,
    max_connections: usize,
    requests: mpsc::Sender<ControlRequest>,
) -> Result<tokio::task::JoinHandle<()>, ControlError> {
    listen_with(path, max_connections, IDLE_TIMEOUT, requests)
}

fn listen_with(
    path: &Path,
    max_connections: usize,
    idle: Duration,
    requests: mpsc::Sender<ControlRequest>,
) -> Result<tokio::task::JoinHandle<()>, ControlError> {
    let err = |source| ControlError::Listen {
        path: path.to_owned(),
        source,
    };
    clear_stale(path)?;
    let listener = UnixListener::bind(path).map_err(err)?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o660)).map_err(err)?;
    let slots = Arc::new(Semaphore::new(max_connections));
    Ok(tokio::spawn(async move {
        loop {
            match listener.accept().await {
                Ok((mut stream, _)) => {
                    let Ok(slot) = slots.clone().try_acquire_owned() else {
                        tracing::debug!("control socket busy; closing a connection");
                        tokio::spawn(async move {
                            let busy = b"error: too many connections\n";
                            let _ = tokio::time::timeout(idle, stream.write_all(busy)).await;
                        });
                        continue;
                    };
                    let requests = requests.clone();
                    tokio::spawn(async move {
                        if let Err(e) = serve(stream, requests, idle).await {
                            tracing::debug!(cause = %e, "control client went away");
                        }
                        drop(slot);
                    });
                }
                Err(e) => {
                    tracing::warn!(cause = %e, "control socket accept failed");
                    tokio::time::sleep(ACCEPT_BACKOFF).await;
                }
            }
        }
    }))
}

/// One line read from a client.
#[derive(Debug, PartialEq, Eq)]
enum Line {
    Text(String),
    TooLong,
    Idle,
    End,
}

/// Read one line of at most [`MAX_LINE`] bytes within `idle`.
async fn read_line<R: tokio::io::AsyncBufRead + Unpin>(
    reader: &mut R,
    idle: Duration,
) -> std::io::Result<Line> {
    let mut buf = Vec::new();
    let limit = (MAX_LINE + 1) as u64;
    let mut bounded = (&mut *reader).take(limit);
    let read = bounded.read_until(b'\n', &mut buf);
    let n = match tokio::time::timeout(idle, read).await {
        Ok(n) => n?,
        Err(_) => return Ok(Line::Idle),
    };
    if n == 0 {
        return Ok(Line::End);
    }
    if buf.last() == Some(&b'\n') {
        buf.pop();
    } else if buf.len() > MAX_LINE {
        return Ok(Line::TooLong);
    }
    Ok(Line::Text(String::from_utf8_lossy(&buf).into_owned()))
}

/// At most [`ECHO_LEN`] bytes of `text` (cut at a character boundary).
fn echo(text: &str) -> String {
    let text = text.trim();
    let mut end = text.len().min(ECHO_LEN);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    if end < text.len() {
        format!("{:?}...", &text[..end])
    } else {
        format!("{text:?}")
    }
}

async fn answer(line: &str, requests: &mpsc::Sender<ControlRequest>) -> String {
    let Some(command) = Command::parse(line) else {
        let actions = Action::ALL
            .iter()
            .filter(|&&a| a != Action::Status)
            .map(|a| a.as_str())
            .collect::<Vec<_>>()
            .join(", ");
        return format!(
            "error: unknown command {} (known: status, say-status, {actions})",
            echo(line)
        );
    };
    let (reply, rx) = oneshot::channel();
    if requests
        .send(ControlRequest { command, reply })
        .await
        .is_err()
    {
        return "error: shutting down".to_owned();
    }
    rx.await.unwrap_or_else(|_| "error: no answer".to_owned())
}

async fn serve(
    stream: UnixStream,
    requests: mpsc::Sender<ControlRequest>,
    idle: Duration,
) -> std::io::Result<()> {
    let (read, mut write) = stream.into_split();
    let mut reader = BufReader::new(read);
    loop {
        let (text, last) = match read_line(&mut reader, idle).await? {
            Line::Text(line) => (answer(&line, &requests).await, false),
            Line::TooLong => (format!("error: line longer than {MAX_LINE} bytes"), true),
            Line::Idle => (format!("error: idle for {:.1} s", idle.as_secs_f64()), true),
            Line::End => return Ok(()),
        };
        let reply = async {
            write.write_all(text.as_bytes()).await?;
            write.write_all(b"\n").await
        };
        match tokio::time::timeout(idle, reply).await {
            Ok(r) => r?,
            Err(_) => return Ok(()),
        }
        if last {
            write.shutdown().await?;
            let mut rest = (&mut reader).take(LINGER_BYTES);
            let _ =
                tokio::time::timeout(LINGER, tokio::io::copy(&mut rest, &mut tokio::io::sink()))
                    .await;
            return Ok(());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_parse() {
        let act = |a| Some(Command::Act(a));
        assert_eq!(Command::parse("where\n"), act(Action::Where));
        assert_eq!(Command::parse("Where am I?"), act(Action::Where));
        assert_eq!(Command::parse("status"), Some(Command::Status));
        assert_eq!(Command::parse("say-status"), act(Action::Status));
        assert_eq!(Command::parse("louder"), act(Action::Louder));
        assert_eq!(Command::parse("pause-resume"), act(Action::PauseResume));
        assert_eq!(Command::parse("reboot"), None);
    }

    #[tokio::test]
    async fn a_client_gets_the_daemons_answer() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.sock");
        let (tx, mut rx) = mpsc::channel(4);
        let _server = listen(&path, 4, tx).unwrap();
        let answerer = tokio::spawn(async move {
            let req = rx.recv().await.unwrap();
            assert_eq!(req.command, Command::Act(Action::Where));
            req.reply.send("You are in the kitchen".into()).unwrap();
        });
        let mut s = UnixStream::connect(&path).await.unwrap();
        s.write_all(b"where\nnonsense\n").await.unwrap();
        let mut lines = BufReader::new(s).lines();
        assert_eq!(
            lines.next_line().await.unwrap().unwrap(),
            "You are in the kitchen"
        );
        assert!(
            lines
                .next_line()
                .await
                .unwrap()
                .unwrap()
                .starts_with("error: unknown command")
        );
        answerer.await.unwrap();
    }

    async fn connect(path: &Path) -> BufReader<UnixStream> {
        BufReader::new(UnixStream::connect(path).await.unwrap())
    }

    async fn reply(s: &mut BufReader<UnixStream>) -> Option<String> {
        let mut line = String::new();
        let n = s.read_line(&mut line).await.unwrap();
        (n > 0).then(|| line.trim_end().to_owned())
    }

    /// A server whose daemon answers every request with "here".
    fn serve_here(path: &Path, max: usize) -> tokio::task::JoinHandle<()> {
        serve_here_idle(path, max, IDLE_TIMEOUT)
    }

    fn serve_here_idle(path: &Path, max: usize, idle: Duration) -> tokio::task::JoinHandle<()> {
        let (tx, mut rx) = mpsc::channel::<ControlRequest>(4);
        tokio::spawn(async move {
            while let Some(r) = rx.recv().await {
                let _ = r.reply.send("here".into());
            }
        });
        listen_with(path, max, idle, tx).unwrap()
    }

    #[tokio::test]
    async fn a_line_longer_than_the_cap_is_refused_without_echoing_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.sock");
        let _server = serve_here(&path, 4);
        let s = connect(&path).await;
        // A megabyte with no newline: refused after MAX_LINE bytes, not buffered.
        let (read, mut write) = s.into_inner().into_split();
        let writer = tokio::spawn(async move {
            let big = vec![b'x'; 1 << 20];
            let _ = write.write_all(&big).await;
            write
        });
        let mut s = BufReader::new(read);
        let mut answer = String::new();
        s.read_line(&mut answer).await.unwrap();
        let answer = answer.trim_end();
        assert_eq!(answer, format!("error: line longer than {MAX_LINE} bytes"));
        let mut rest = String::new();
        assert_eq!(
            s.read_line(&mut rest).await.unwrap(),
            0,
            "the connection is closed"
        );
        drop(writer.await.unwrap());
        // An unknown command is quoted, but only its start.
        let mut s = connect(&path).await;
        let line = format!("{}\n", "y".repeat(MAX_LINE - 1));
        s.get_mut().write_all(line.as_bytes()).await.unwrap();
        let answer = reply(&mut s).await.unwrap();
        assert!(answer.starts_with("error: unknown command"), "{answer}");
        assert!(!answer.contains(&"y".repeat(ECHO_LEN + 1)), "{answer}");
        assert!(answer.len() < 200, "{answer}");
        s.get_mut().write_all(b"where\n").await.unwrap();
        assert_eq!(reply(&mut s).await.unwrap(), "here");
    }

    #[tokio::test]
    async fn an_idle_connection_is_closed() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.sock");
        let _server = serve_here_idle(&path, 4, Duration::from_millis(100));
        let mut s = connect(&path).await;
        s.get_mut().write_all(b"wh").await.unwrap();
        let answer = reply(&mut s).await.unwrap();
        assert!(answer.starts_with("error: idle"), "{answer}");
        assert_eq!(reply(&mut s).await, None);
    }

    #[tokio::test]
    async fn connections_past_the_cap_are_told_and_closed_and_the_slots_come_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.sock");
        let _server = serve_here(&path, 2);
        let mut held = Vec::new();
        for _ in 0..2 {
            let mut s = connect(&path).await;
            s.get_mut().write_all(b"where\n").await.unwrap();
            assert_eq!(reply(&mut s).await.unwrap(), "here");
            held.push(s);
        }
        let mut third = connect(&path).await;
        assert_eq!(
            reply(&mut third).await.unwrap(),
            "error: too many connections"
        );
        assert_eq!(reply(&mut third).await, None);
        drop(held);
        // The freed slots are usable again (the server notices the hang-ups).
        for _ in 0..100 {
            let mut s = connect(&path).await;
            if s.get_mut().write_all(b"where\n").await.is_ok()
                && reply(&mut s).await.as_deref() == Some("here")
            {
                return;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        panic!("slots never came back");
    }

    #[tokio::test]
    async fn a_regular_file_or_a_live_socket_is_not_replaced_a_stale_one_is() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("notes.txt");
        std::fs::write(&file, "keep me").unwrap();
        let (tx, _rx) = mpsc::channel(4);
        assert!(matches!(
            listen(&file, 4, tx.clone()),
            Err(ControlError::NotASocket { .. })
        ));
        assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep me");

        let path = dir.path().join("c.sock");
        let live = serve_here(&path, 4);
        assert!(matches!(
            listen(&path, 4, tx.clone()),
            Err(ControlError::InUse { .. })
        ));
        // The live instance still answers.
        let mut s = connect(&path).await;
        s.get_mut().write_all(b"status\n").await.unwrap();
        assert_eq!(reply(&mut s).await.unwrap(), "here");
        drop(s);

        // A socket left by a crash (bound, nobody listening) is replaced.
        live.abort();
        let _ = live.await;
        let stale = dir.path().join("stale.sock");
        drop(std::os::unix::net::UnixListener::bind(&stale).unwrap());
        assert!(stale.exists());
        let _server = listen(&stale, 4, tx).unwrap();
        assert!(UnixStream::connect(&stale).await.is_ok());
    }

    proptest::proptest! {
        #![proptest_config(crate::fuzz::config())]
        #[test]
        fn fuzz_control_lines_never_panic_and_stay_bounded(bytes in crate::fuzz::outside_bytes(vec![
            b"where\nstatus\n".to_vec(),
            b"Where am I?\r\n".to_vec(),
            [b"where ".repeat(60), b"\n".to_vec()].concat(),
        ])) {
            thread_local! {
                static RT: tokio::runtime::Runtime = tokio::runtime::Builder::new_current_thread()
                    .enable_time()
                    .build()
                    .unwrap();
            }
            RT.with(|rt| rt.block_on(async {
                let mut input = &bytes[..];
                for _ in 0..=bytes.len() {
                    match read_line(&mut input, IDLE_TIMEOUT).await.unwrap() {
                        Line::Text(line) => {
                            assert!(line.len() <= MAX_LINE * 3, "{}", line.len());
                            let _ = Command::parse(&line);
                            assert!(echo(&line).len() <= ECHO_LEN * 4 + 8);
                        }
                        Line::TooLong | Line::End | Line::Idle => return,
                    }
                }
            }));
        }
    }
}
