//! The edge shared by the project's binaries (`whiskerd`, `hil`). The command line is parsed
//! by `clap`: `--help`/`-h` (or `help COMMAND`) and `--version` print on stdout and succeed;
//! a usage error prints the problem and the usage on stderr and exits with 2. An error of the
//! command itself is printed as its chain of causes (`{:#}`: one line, `outer: inner`),
//! without the backtrace dump that returning an error from `main` gives under
//! `RUST_BACKTRACE=1`, and exits with 1.

use std::fmt::Display;
use std::process::ExitCode;

/// Parses the command line into `P` (exiting on help, version or a usage error) and runs it.
pub fn main<P: clap::Parser, E: Display>(
    name: &str,
    run: impl FnOnce(P) -> Result<(), E>,
) -> ExitCode {
    exit(name, run(P::parse()))
}

/// The exit of a command that ran: success, or its error as one chain on stderr and 1.
pub fn exit<E: Display>(name: &str, result: Result<(), E>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{name}: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Gives SIGPIPE its default action back, for a command whose output may go to a pipe
/// that closes early (`whiskerd replay … | head`, `hil live … | head`): the command then
/// ends quietly on its next write, as other command-line tools do, where Rust's runtime
/// (which ignores SIGPIPE) would turn every later print into a panic. Call it before any
/// thread is started. Not for the daemon (`whiskerd run`): a closed pipe on its standard
/// streams (a restarted journal) must not stop it.
pub fn default_sigpipe() {
    // SAFETY: sets a signal's disposition, no handler runs Rust code; called from `main`
    // before any thread exists.
    #[cfg(unix)]
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// `completions SHELL`: the shell's completion script for a binary, on stdout.
#[derive(Debug, Clone, clap::Args)]
pub struct CompletionsArgs {
    /// The shell to complete for.
    #[arg(value_enum)]
    pub shell: clap_complete::Shell,
}

impl CompletionsArgs {
    /// Writes the completion script of `P`'s command line (binary `name`) to `out`. The
    /// script is generated in memory first (the generator panics on a failed write, such
    /// as a closed pipe); a failed write is returned.
    pub fn write<P: clap::CommandFactory>(
        &self,
        name: &str,
        out: &mut dyn std::io::Write,
    ) -> std::io::Result<()> {
        let mut script = Vec::new();
        clap_complete::generate(self.shell, &mut P::command(), name, &mut script);
        out.write_all(&script)?;
        out.flush()
    }
}

/// A finite number > 0 (durations, scales, rates), as a `clap` value parser.
pub fn positive(s: &str) -> Result<f64, String> {
    s.parse::<f64>()
        .ok()
        .filter(|x| x.is_finite() && *x > 0.0)
        .ok_or_else(|| format!("`{s}` is not a positive number"))
}

/// A whole number >= 1 (counts, lengths), as a `clap` value parser.
pub fn at_least_one(s: &str) -> Result<usize, String> {
    s.parse::<usize>()
        .ok()
        .filter(|n| *n >= 1)
        .ok_or_else(|| format!("`{s}` is not a whole number >= 1"))
}

/// A finite number >= 0, as a `clap` value parser.
pub fn non_negative(s: &str) -> Result<f64, String> {
    s.parse::<f64>()
        .ok()
        .filter(|x| x.is_finite() && *x >= 0.0)
        .ok_or_else(|| format!("`{s}` is not a number >= 0"))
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

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(clap::Parser)]
    #[command(name = "demo")]
    struct Demo {
        /// An option.
        #[arg(long)]
        speed: Option<f64>,
    }

    /// A writer whose reader has gone (a closed pipe).
    struct ClosedPipe;
    impl std::io::Write for ClosedPipe {
        fn write(&mut self, _: &[u8]) -> std::io::Result<usize> {
            Err(std::io::ErrorKind::BrokenPipe.into())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn completions_are_written_and_a_closed_pipe_is_an_error() {
        let args = CompletionsArgs {
            shell: clap_complete::Shell::Bash,
        };
        let mut out = Vec::new();
        args.write::<Demo>("demo", &mut out).unwrap();
        let script = String::from_utf8(out).unwrap();
        assert!(script.contains("complete -F _demo"), "{script}");
        assert!(script.contains("--speed"), "{script}");
        let e = args.write::<Demo>("demo", &mut ClosedPipe).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::BrokenPipe);
    }

    #[test]
    fn number_parsers_refuse_what_they_must() {
        assert_eq!(positive("2.5"), Ok(2.5));
        for bad in ["0", "-1", "nan", "inf", "x", ""] {
            assert!(positive(bad).is_err(), "{bad}");
        }
        assert_eq!(at_least_one("3"), Ok(3));
        for bad in ["0", "-1", "1.5", "x", ""] {
            assert!(at_least_one(bad).is_err(), "{bad}");
        }
        assert_eq!(non_negative("0"), Ok(0.0));
        for bad in ["-0.1", "nan", "inf", "y"] {
            assert!(non_negative(bad).is_err(), "{bad}");
        }
    }
}
