//! The local control socket: a "where am I?" button (or a screen reader
//! script) connects to a unix stream socket and sends one line.
//!
//! ```text
//! where    -> repeats the current place aloud at once; answers with its text
//! status   -> one line of JSON: place, fps, frames, dropped, uptime, barometer height
//! ```
//!
//! `echo where | socat - UNIX-CONNECT:/run/roomsense/control.sock`, or
//! `roomsense` itself is not needed: any program that can write a line.
//! The socket file is created with mode 0660 (the group may press the button).

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};

use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::{UnixListener, UnixStream};
use tokio::sync::{mpsc, oneshot};

/// A request from a client, with where to send the answer.
#[derive(Debug)]
pub struct ControlRequest {
    pub command: Command,
    pub reply: oneshot::Sender<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    Where,
    Status,
}

impl Command {
    fn parse(line: &str) -> Option<Command> {
        match line.trim().to_ascii_lowercase().as_str() {
            "where" | "where am i" | "where am i?" => Some(Command::Where),
            "status" => Some(Command::Status),
            _ => None,
        }
    }
}

#[derive(Debug, thiserror::Error)]
#[error("cannot listen on control socket {path}: {source}")]
pub struct ControlError {
    pub path: PathBuf,
    #[source]
    pub source: std::io::Error,
}

/// Bind `path` (replacing a stale socket file) and serve requests into
/// `requests` until the task is dropped.
pub fn listen(
    path: &Path,
    requests: mpsc::Sender<ControlRequest>,
) -> Result<tokio::task::JoinHandle<()>, ControlError> {
    let err = |source| ControlError {
        path: path.to_owned(),
        source,
    };
    if path.exists() {
        // A socket left by a previous run (a crash) would make bind fail.
        std::fs::remove_file(path).map_err(err)?;
    }
    let listener = UnixListener::bind(path).map_err(err)?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o660)).map_err(err)?;
    Ok(tokio::spawn(async move {
        loop {
            match listener.accept().await {
                Ok((stream, _)) => {
                    let requests = requests.clone();
                    tokio::spawn(async move {
                        if let Err(e) = serve(stream, requests).await {
                            tracing::debug!(cause = %e, "control client went away");
                        }
                    });
                }
                Err(e) => {
                    tracing::warn!(cause = %e, "control socket accept failed");
                    tokio::time::sleep(std::time::Duration::from_millis(200)).await;
                }
            }
        }
    }))
}

async fn serve(stream: UnixStream, requests: mpsc::Sender<ControlRequest>) -> std::io::Result<()> {
    let (read, mut write) = stream.into_split();
    let mut lines = BufReader::new(read).lines();
    while let Some(line) = lines.next_line().await? {
        let answer = match Command::parse(&line) {
            Some(command) => {
                let (reply, rx) = oneshot::channel();
                if requests
                    .send(ControlRequest { command, reply })
                    .await
                    .is_err()
                {
                    "error: shutting down".to_owned()
                } else {
                    rx.await.unwrap_or_else(|_| "error: no answer".to_owned())
                }
            }
            None => format!(
                "error: unknown command {:?} (known: where, status)",
                line.trim()
            ),
        };
        write.write_all(answer.as_bytes()).await?;
        write.write_all(b"\n").await?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_parse() {
        assert_eq!(Command::parse("where\n"), Some(Command::Where));
        assert_eq!(Command::parse("Where am I?"), Some(Command::Where));
        assert_eq!(Command::parse("status"), Some(Command::Status));
        assert_eq!(Command::parse("reboot"), None);
    }

    #[tokio::test]
    async fn a_client_gets_the_daemons_answer() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.sock");
        let (tx, mut rx) = mpsc::channel(4);
        let _server = listen(&path, tx).unwrap();
        let answerer = tokio::spawn(async move {
            let req = rx.recv().await.unwrap();
            assert_eq!(req.command, Command::Where);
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
}
