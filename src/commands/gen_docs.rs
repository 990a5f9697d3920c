//! `roomsense gen-docs --out DIR`: the man pages (clap_mangen) and shell
//! completions (clap_complete) the Debian package ships, generated from the
//! clap definitions in `cli`, so they cannot drift from `--help`.
//!
//! A hidden subcommand rather than a build script: the pages describe the
//! binary that was built, a build script would have to compile `cli` twice,
//! and the cross-built board binary needs none of it (the package build runs
//! the host's binary; the command line is the same on both architectures).

use std::fs;

use anyhow::Context;
use clap::CommandFactory;
use clap_complete::Shell;

use crate::cli::{Cli, GenDocsArgs};

/// The shells whose completion files the package installs, each with the
/// file name its completion loader looks for (bash-completion: the command's
/// name; zsh: `_command`; fish: `command.fish`).
const SHELLS: [Shell; 3] = [Shell::Bash, Shell::Zsh, Shell::Fish];

pub fn run(args: &GenDocsArgs) -> anyhow::Result<()> {
    let man = args.out.join("man");
    let completions = args.out.join("completions");
    for dir in [&man, &completions] {
        fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    // One page per visible subcommand (roomsense-run.1, ...) and roomsense.1.
    clap_mangen::generate_to(Cli::command(), &man)
        .with_context(|| format!("cannot write the man pages into {}", man.display()))?;
    for shell in SHELLS {
        let mut cmd = Cli::command();
        clap_complete::generate_to(shell, &mut cmd, "roomsense", &completions).with_context(
            || {
                format!(
                    "cannot write the {shell} completion into {}",
                    completions.display()
                )
            },
        )?;
    }
    Ok(())
}
