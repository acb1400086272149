//! The `ssgrasp` command line: parses arguments and dispatches to `ssgrasp::cli`.

use clap::Parser;

/// A panic is a bug: one line naming where, exit code 2, and what to send with a report.
fn report_bugs() {
    std::panic::set_hook(Box::new(|info| {
        let what = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "panic".into());
        let at = info
            .location()
            .map(|l| format!(" at {}:{}", l.file(), l.line()))
            .unwrap_or_default();
        eprintln!(
            "error: internal error (a bug in ssgrasp): {}{at}; please report it with the command \
             line (RUST_BACKTRACE=1 shows where it came from)",
            what.replace('\n', " ")
        );
        if std::env::var_os("RUST_BACKTRACE").is_some() {
            eprintln!("{}", std::backtrace::Backtrace::force_capture());
        }
        std::process::exit(2);
    }));
}

fn main() -> std::process::ExitCode {
    report_bugs();
    let cli = ssgrasp::cli::Cli::parse();
    match ssgrasp::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
