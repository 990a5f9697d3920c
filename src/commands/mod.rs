//! One function per subcommand: glue from parsed arguments to the library,
//! with `anyhow` context naming what failed.

mod check_config;
mod demo;
mod dsift;
mod eval;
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
        Command::Demo(args) => demo::run(&args),
    }
}
