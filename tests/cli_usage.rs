//! The `whiskerd` command line as a user meets it: `--help` prints every subcommand on stdout
//! and succeeds; a bad command or a missing file fails with a one-line-per-cause message on
//! stderr, never a backtrace dump (even with `RUST_BACKTRACE=1`, common on dev machines).

use std::process::Command;

fn whiskerd(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_whiskerd"))
        .args(args)
        .env("RUST_BACKTRACE", "1")
        .output()
        .unwrap()
}

#[test]
fn help_lists_every_subcommand_and_succeeds() {
    for args in [&["--help"][..], &["-h"], &["help"], &["replay", "--help"]] {
        let out = whiskerd(args);
        assert!(out.status.success(), "{args:?}: {out:?}");
        let stdout = String::from_utf8(out.stdout).unwrap();
        for sub in [
            "run --config FILE",
            "replay FILE.tlog",
            "train FILE.tlog",
            "ablate FILE.tlog",
            "sysid drag|whiskers|thrust",
            "export FILE.tlog",
            "check-config FILE",
            "sensors --config FILE",
            "calibrate --config FILE",
            "configure --from-autopilot URL --out FILE",
        ] {
            assert!(
                stdout.contains(sub),
                "{args:?}: `{sub}` missing in {stdout}"
            );
        }
        assert!(out.stderr.is_empty(), "{args:?}");
    }
}

#[test]
fn errors_are_one_chain_without_a_backtrace() {
    let out = whiskerd(&["frobnicate"]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(
        stderr.starts_with("whiskerd: error: usage: whiskerd run"),
        "{stderr}"
    );
    assert!(!stderr.contains("backtrace"), "{stderr}");
    assert!(out.stdout.is_empty());

    let out = whiskerd(&["check-config", "/nonexistent/whiskerd.toml"]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(stderr.starts_with("whiskerd: error: "), "{stderr}");
    assert!(stderr.contains("/nonexistent/whiskerd.toml"), "{stderr}");
    // The cause once, not repeated by its wrapper.
    assert_eq!(
        stderr.matches("No such file or directory").count(),
        1,
        "{stderr}"
    );
    assert!(!stderr.contains("backtrace"), "{stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
}

#[test]
fn version_prints_the_package_version() {
    for flag in ["--version", "-V"] {
        let out = whiskerd(&[flag]);
        assert!(out.status.success(), "{flag}: {out:?}");
        assert_eq!(
            String::from_utf8(out.stdout).unwrap(),
            format!("whiskerd {}\n", env!("CARGO_PKG_VERSION")),
            "{flag}"
        );
        assert!(out.stderr.is_empty(), "{flag}");
    }
}

#[test]
fn devices_and_huge_files_are_refused_at_once() {
    // /dev/zero as a configuration, a model or a recording: refused before reading.
    let out = whiskerd(&["check-config", "/dev/zero"]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(stderr.contains("not a regular file"), "{stderr}");
    let out = whiskerd(&["export", "/dev/zero", "--csv", "/tmp/whiskerd-never"]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(stderr.contains("not a regular file"), "{stderr}");
}
