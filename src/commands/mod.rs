//! One function per subcommand: glue from parsed arguments to the library,
//! with `anyhow` context naming what failed.

/// `println!` that returns [`StdoutClosed`] (through `?`) instead of
/// panicking when stdout is a closed pipe (`roomsense landmarks list | head -1`).
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::commands::write_out(format_args!($($arg)*))?
    };
}

mod ask;
mod check_config;
mod demo;
mod dsift;
mod eval;
mod gen_docs;
pub mod logging;
mod progress;
mod run;
mod site;

use crate::cli::Command;

pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Dsift(args) => dsift::run(&args),
        Command::Eval(args) => eval::run(&args),
        Command::Run(args) => run::run(&args),
        Command::Replay(args) => run::replay(&args),
        Command::TrainCodebook(args) => site::train_codebook(&args),
        Command::Enroll(args) => site::enroll(&args),
        Command::Landmarks(args) => site::landmarks(&args),
        Command::CheckConfig(args) => check_config::run(&args),
        Command::Ask(args) => ask::run(&args),
        Command::Demo(args) => demo::run(&args),
        Command::GenDocs(args) => gen_docs::run(&args),
    }
}

/// Whoever read stdout went away: stop quietly (as a program killed by
/// SIGPIPE would), there is nobody left to tell.
#[derive(Debug, thiserror::Error)]
#[error("stdout is closed")]
pub struct StdoutClosed;

/// One line on stdout; a closed pipe is [`StdoutClosed`], not a panic.
pub fn write_out(args: std::fmt::Arguments<'_>) -> anyhow::Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_fmt(args).and_then(|()| out.write_all(b"\n")) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Err(StdoutClosed.into()),
        Err(e) => Err(anyhow::Error::new(e).context("cannot write to stdout")),
    }
}
