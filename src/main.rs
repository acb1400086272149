//! The `ssgrasp` command line: parses arguments and dispatches to `ssgrasp::cli`.

use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = ssgrasp::cli::Cli::parse();
    match ssgrasp::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
