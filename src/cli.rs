//! The edge shared by the project's binaries (`whiskerd`, `hil`): `-h`/`--help` anywhere or
//! a first argument `help` prints the usage on stdout and succeeds; an error is printed as
//! its chain of causes (`{:#}`: one line, `outer: inner`), without the backtrace dump that
//! returning an error from `main` gives under `RUST_BACKTRACE=1`, and exits with failure.

use std::fmt::Display;
use std::process::ExitCode;

/// Runs a command line: `args` are the arguments after the program name.
pub fn main<E: Display>(
    name: &str,
    usage: &str,
    args: &[String],
    run: impl FnOnce() -> Result<(), E>,
) -> ExitCode {
    if args.first().map(String::as_str) == Some("help")
        || args.iter().any(|a| a == "-h" || a == "--help")
    {
        println!("{usage}");
        return ExitCode::SUCCESS;
    }
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{name}: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// An error and its causes on one line (`outer: inner: …`), as the command line prints
/// them: for logs, where `%e` alone would drop the causes.
pub fn chain(e: &dyn std::error::Error) -> String {
    let mut out = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        out.push_str(": ");
        out.push_str(&c.to_string());
        cause = c.source();
    }
    out
}
