//! Running the Python ground-station tests (`tests/gcs/*.py`) from a Rust integration test;
//! shared by `tests/gcs.rs` and `hil/tests/recording.rs` (included with `#[path]`).
//!
//! Needs `python3` with `pymavlink` and `pytest` (`.ci/run` installs them). Without them a
//! test passes with a loud "SKIPPED" note, unless `WHISKERD_REQUIRE_PYMAVLINK=1` or `CI` is
//! set (as `.ci/run` does): then a missing pymavlink is a failure, never a silent skip.
//! `WHISKERD_PYTHON` selects the interpreter (default `python3`).

// Each including test uses its part.
#![allow(dead_code)]

use std::ffi::OsStr;
use std::path::Path;
use std::process::Command;

fn python() -> String {
    std::env::var("WHISKERD_PYTHON").unwrap_or_else(|_| "python3".into())
}

fn required() -> bool {
    let set = |k: &str| {
        std::env::var(k)
            .map(|v| !v.is_empty() && v != "0" && !v.eq_ignore_ascii_case("false"))
            .unwrap_or(false)
    };
    set("WHISKERD_REQUIRE_PYMAVLINK") || set("CI")
}

/// Whether pymavlink and pytest import; the reason when not.
fn probe() -> Result<(), String> {
    let py = python();
    match Command::new(&py)
        .args(["-c", "import pymavlink, pytest"])
        .output()
    {
        Err(e) => Err(format!("cannot run {py}: {e}")),
        Ok(o) if !o.status.success() => Err(format!(
            "{py} cannot import pymavlink/pytest: {}",
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Ok(_) => Ok(()),
    }
}

/// `false` (after printing why) if pymavlink is missing and not required here; panics if
/// it is missing and required.
pub fn available() -> bool {
    match probe() {
        Ok(()) => true,
        Err(why) => {
            assert!(
                !required(),
                "{why} (required here: WHISKERD_REQUIRE_PYMAVLINK or CI is set; `pip install pymavlink pytest`)"
            );
            eprintln!("SKIPPED pymavlink conformance test: {why}; `pip install pymavlink pytest`");
            false
        }
    }
}

/// Runs pytest on `file` (relative to the workspace root `root`) with `env`, and asserts
/// that it passed `n_tests` tests and skipped none.
pub fn run(root: &Path, file: &str, env: &[(&str, &OsStr)], n_tests: usize) {
    finish(spawn(root, file, env), file, n_tests);
}

/// Starts pytest on `file` in the background (output captured); see [`finish`].
pub fn spawn(root: &Path, file: &str, env: &[(&str, &OsStr)]) -> std::process::Child {
    let mut cmd = Command::new(python());
    cmd.args(["-m", "pytest", "-q", "-p", "no:cacheprovider", file])
        .current_dir(root)
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.spawn().expect("running pytest")
}

/// Waits for a pytest started by [`spawn`] and asserts that it passed `n_tests` tests and
/// skipped none.
pub fn finish(child: std::process::Child, file: &str, n_tests: usize) {
    let out = child.wait_with_output().expect("waiting for pytest");
    let report = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "pytest {file} failed:\n{report}");
    // Every test ran: a skip inside pytest would hide a conformance gap.
    assert!(report.contains(&format!("{n_tests} passed")), "{report}");
    assert!(!report.contains("skipped"), "{report}");
}
