//! The `bel` command line: one subcommand per job over the library API.

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("bel: {e}");
            ExitCode::FAILURE
        }
    }
}
