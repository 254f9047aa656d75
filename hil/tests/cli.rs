//! The `hil` command line: `--help` prints the usage of `fly`, `demo` and `live` on stdout and
//! succeeds; a bad option fails with the message and the usage, never a backtrace dump.

use std::process::Command;

fn hil(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(args)
        .env("RUST_BACKTRACE", "1")
        .output()
        .unwrap()
}

#[test]
fn help_and_errors() {
    for args in [&["--help"][..], &["help"], &["fly", "-h"]] {
        let out = hil(args);
        assert!(out.status.success(), "{args:?}: {out:?}");
        let stdout = String::from_utf8(out.stdout).unwrap();
        for sub in ["hil fly SCENARIO", "hil demo", "hil live SCENARIO"] {
            assert!(
                stdout.contains(sub),
                "{args:?}: `{sub}` missing in {stdout}"
            );
        }
    }
    let out = hil(&["fly", "hil/scenarios/hover.toml", "--sead", "3"]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(
        stderr.starts_with("hil: error: unknown option `--sead`"),
        "{stderr}"
    );
    assert!(stderr.contains("usage: hil fly"), "{stderr}");
    assert!(!stderr.contains("backtrace"), "{stderr}");
}
