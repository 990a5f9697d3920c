//! `roomsense ask`: one line to the running service's control socket, its
//! answer on stdout. What a button handler or a screen-reader script runs
//! (as a member of the `roomsense` group), instead of socat.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::time::Duration;

use anyhow::{Context, bail};

use crate::cli::AskArgs;

/// The service answers at once; a long wait means it is stuck.
const TIMEOUT: Duration = Duration::from_secs(10);

pub fn run(args: &AskArgs) -> anyhow::Result<()> {
    let path = &args.socket;
    let mut stream = UnixStream::connect(path).map_err(|e| {
        let hint = match e.kind() {
            std::io::ErrorKind::NotFound => " (is the service running? `systemctl status roomsense`)",
            std::io::ErrorKind::PermissionDenied => {
                " (only root and the roomsense group may ask: `sudo adduser $USER roomsense`, then log in again)"
            }
            std::io::ErrorKind::ConnectionRefused => " (the service is not answering on it)",
            _ => "",
        };
        anyhow::anyhow!("cannot connect to {}: {e}{hint}", path.display())
    })?;
    stream.set_read_timeout(Some(TIMEOUT))?;
    stream.set_write_timeout(Some(TIMEOUT))?;
    writeln!(stream, "{}", args.command.trim())
        .with_context(|| format!("cannot write to {}", path.display()))?;
    let mut answer = String::new();
    BufReader::new(&stream)
        .read_line(&mut answer)
        .with_context(|| format!("no answer from {}", path.display()))?;
    let answer = answer.trim_end();
    if let Some(problem) = answer.strip_prefix("error: ") {
        bail!("the service says: {problem}");
    }
    outln!("{answer}");
    Ok(())
}
