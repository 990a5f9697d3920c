//! `roomsense`: parse the command line, set up logging, run the subcommand,
//! and turn its outcome into an exit code (0 ok, 1 error, 2 usage).

mod cli;
mod commands;

use std::process::ExitCode;

use clap::Parser;
use tracing_subscriber::EnvFilter;

fn main() -> ExitCode {
    let cli = cli::Cli::parse();
    init_logging(cli.log.as_deref());
    match commands::run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        // The exit status of a program killed by SIGPIPE, without the panic.
        Err(err) if err.downcast_ref::<commands::StdoutClosed>().is_some() => ExitCode::from(141),
        Err(err) => {
            // `{:#}` prints the whole context chain on one line.
            eprintln!("roomsense: error: {err:#}");
            ExitCode::FAILURE
        }
    }
}

/// Logs go to stderr (journald collects them under systemd), `info` by default.
fn init_logging(filter: Option<&str>) {
    let filter = match filter {
        Some(f) => EnvFilter::new(f),
        None => EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
    };
    use std::io::IsTerminal;
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .with_target(false)
        .init();
}
