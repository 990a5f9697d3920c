//! One function per subcommand: glue from parsed arguments to the library,
//! with `anyhow` context naming what failed.

mod dsift;
mod eval;
mod progress;

use crate::cli::Command;

pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Dsift(args) => dsift::run(&args),
        Command::Eval(args) => eval::run(&args),
        other => anyhow::bail!("{other:?} is not available yet"),
    }
}
