//! `roomsense`: parse the command line, set up logging, run the subcommand,
//! and turn its outcome into an exit code (0 ok, 1 error, 2 usage).

mod cli;
mod commands;

use std::process::ExitCode;

use clap::Parser;

use commands::logging;

fn main() -> ExitCode {
    roomsense::mark_process_start();
    let cli = cli::Cli::parse();
    let journal = logging::init(cli.log.as_deref());
    match commands::run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        // The exit status of a program killed by SIGPIPE, without the panic.
        Err(err) if err.downcast_ref::<commands::StdoutClosed>().is_some() => ExitCode::from(141),
        Err(err) => {
            // The whole chain on one line, each cause once.
            eprintln!(
                "{}roomsense: error: {}",
                logging::error_prefix(journal),
                roomsense::error_line(err.as_ref())
            );
            ExitCode::FAILURE
        }
    }
}
