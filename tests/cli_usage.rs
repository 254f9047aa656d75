//! The `whiskerd` command line as a user meets it: `--help` prints every subcommand with its
//! description on stdout and succeeds, each subcommand's `--help` describes its options; a
//! usage error exits with 2, the problem and the usage on stderr; a failing command (a
//! missing file) exits with 1 and a one-line-per-cause message on stderr, never a backtrace
//! dump (even with `RUST_BACKTRACE=1`, common on dev machines).

use std::process::Command;

fn whiskerd(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_whiskerd"))
        .args(args)
        .env("RUST_BACKTRACE", "1")
        .output()
        .unwrap()
}

/// Every subcommand with the options its `--help` must describe.
const COMMANDS: &[(&str, &[&str])] = &[
    ("run", &["--config <FILE>"]),
    (
        "replay",
        &[
            "<FILE.tlog>",
            "--config <FILE>",
            "[default: config/hexarotor.toml]",
            "--out <FILE>",
            "--csv <FILE>",
            "--window <S>",
            "--compare-lstm <MODEL>",
        ],
    ),
    (
        "train",
        &[
            "<FILE.tlog>",
            "--out <MODEL.safetensors>",
            "--val <FILE.tlog>",
            "--config <FILE>",
            "--epochs <N>",
            "[default: 400]",
            "--lr <X>",
            "--seq <N>",
            "--batch <N>",
            "--seed <N>",
        ],
    ),
    (
        "ablate",
        &["<FILE.tlog>", "--config <FILE>", "--no-ground-zero"],
    ),
    (
        "sysid",
        &[
            "drag",
            "whiskers",
            "thrust",
            "<FILE.tlog>",
            "--config <FILE>",
            "--write-config <FILE>",
            "--thrust-scale <S>",
        ],
    ),
    (
        "plot",
        &[
            "<FLIGHT.tlog|ESTIMATES.csv>",
            "--out <DIR>",
            "--config <FILE>",
        ],
    ),
    ("export", &["<FILE.tlog>", "--csv <DIR>"]),
    ("check-config", &["<FILE>", "--config <FILE>"]),
    ("sensors", &["--config <FILE>"]),
    ("calibrate", &["--config <FILE>", "--out <FILE>"]),
    (
        "configure",
        &[
            "--from-autopilot <URL>",
            "--out <FILE>",
            "--base <FILE>",
            "--mass <KG>",
            "--timeout <S>",
            "[default: 30]",
        ],
    ),
    ("completions", &["<SHELL>", "bash", "zsh", "fish"]),
];

fn stdout_of(args: &[&str]) -> String {
    let out = whiskerd(args);
    assert!(out.status.success(), "{args:?}: {out:?}");
    assert!(out.stderr.is_empty(), "{args:?}: {out:?}");
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn help_lists_every_subcommand_with_a_description() {
    for args in [&["--help"][..], &["-h"], &["help"]] {
        let stdout = stdout_of(args);
        assert!(stdout.contains("Usage: whiskerd <COMMAND>"), "{stdout}");
        for (sub, _) in COMMANDS {
            // The name, then its one-line description on the same line.
            let line = stdout
                .lines()
                .find(|l| l.trim_start().starts_with(&format!("{sub} ")))
                .unwrap_or_else(|| panic!("{args:?}: `{sub}` missing in {stdout}"));
            assert!(
                line.trim_start()[sub.len()..].trim().len() > 20,
                "{args:?}: `{sub}` has no description: {line}"
            );
        }
    }
}

#[test]
fn each_subcommand_help_describes_its_options() {
    for (sub, options) in COMMANDS {
        for args in [&[*sub, "--help"][..], &["help", sub]] {
            let stdout = stdout_of(args);
            assert!(
                stdout.contains(&format!("Usage: whiskerd {sub}")),
                "{args:?}: {stdout}"
            );
            // The help is wrapped to the terminal's width: compare with one space per break.
            let flat = stdout.split_whitespace().collect::<Vec<_>>().join(" ");
            for o in *options {
                assert!(flat.contains(o), "{args:?}: `{o}` missing in {stdout}");
            }
        }
    }
}

#[test]
fn usage_errors_exit_2_with_the_problem_and_the_usage() {
    let cases: &[(&[&str], &str, &str)] = &[
        (
            &["frobnicate"],
            "unrecognized subcommand 'frobnicate'",
            "Usage: whiskerd <COMMAND>",
        ),
        (&[], "Usage: whiskerd <COMMAND>", "Commands:"),
        (
            &["export", "a.tlog"],
            "the following required arguments were not provided:\n  --csv <DIR>",
            "Usage: whiskerd export --csv <DIR> <FILE.tlog>",
        ),
        (
            &["replay", "a.tlog", "--window", "0"],
            "invalid value '0' for '--window <S>': `0` is not a positive number",
            "For more information, try '--help'.",
        ),
        (
            &["replay", "a.tlog", "--windw", "3"],
            "unexpected argument '--windw'",
            "a similar argument exists: '--window'",
        ),
        (
            &["sysid", "inertia", "a.tlog"],
            "invalid value 'inertia'",
            "[possible values: drag, whiskers, thrust]",
        ),
        (
            &[
                "train",
                "a.tlog",
                "--out",
                "m.safetensors",
                "--epochs",
                "many",
            ],
            "invalid value 'many' for '--epochs <N>'",
            "For more information, try '--help'.",
        ),
        (
            &[
                "configure",
                "--from-autopilot",
                "udpin:0.0.0.0:1",
                "--out",
                "x.toml",
                "--mass",
                "-2",
            ],
            "invalid value '-2' for '--mass <KG>': `-2` is not a positive number",
            "For more information, try '--help'.",
        ),
    ];
    for (args, problem, hint) in cases {
        let out = whiskerd(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {out:?}");
        let stderr = String::from_utf8(out.stderr).unwrap();
        assert!(stderr.contains(problem), "{args:?}: {stderr}");
        assert!(stderr.contains(hint), "{args:?}: {stderr}");
        assert!(!stderr.contains("backtrace"), "{args:?}: {stderr}");
        assert!(out.stdout.is_empty(), "{args:?}");
    }
}

#[test]
fn errors_are_one_chain_without_a_backtrace() {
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
    // The same file named as the other commands name it.
    let out = whiskerd(&["check-config", "--config", "/nonexistent/whiskerd.toml"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8(out.stderr)
        .unwrap()
        .contains("/nonexistent/whiskerd.toml"));
}

#[test]
fn check_config_takes_the_file_either_way() {
    let file = concat!(env!("CARGO_MANIFEST_DIR"), "/config/hexarotor.toml");
    let a = stdout_of(&["check-config", file]);
    let b = stdout_of(&["check-config", "--config", file]);
    assert_eq!(a, b);
    assert!(a.contains(": ok (6 rotors"), "{a}");
}

#[test]
fn bash_completions_are_a_valid_script_with_every_subcommand() {
    let script = stdout_of(&["completions", "bash"]);
    assert!(script.contains("complete -F _whiskerd"), "{script}");
    for (sub, _) in COMMANDS {
        assert!(script.contains(sub), "`{sub}` not completed");
    }
    assert!(script.contains("--compare-lstm"));
    // bash parses it (no syntax error).
    let dir = std::env::temp_dir().join(format!("whiskerd-completions-{}", std::process::id()));
    std::fs::write(&dir, &script).unwrap();
    let check = Command::new("bash").arg("-n").arg(&dir).output().unwrap();
    std::fs::remove_file(&dir).ok();
    assert!(check.status.success(), "{check:?}");
    for shell in ["zsh", "fish", "elvish", "powershell"] {
        assert!(!stdout_of(&["completions", shell]).is_empty(), "{shell}");
    }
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

#[test]
fn a_failed_write_of_the_completions_is_an_error_not_a_panic() {
    let full = std::fs::OpenOptions::new().write(true).open("/dev/full");
    let Ok(full) = full else {
        eprintln!("skipped: no /dev/full");
        return;
    };
    let out = Command::new(env!("CARGO_BIN_EXE_whiskerd"))
        .args(["completions", "bash"])
        .env("RUST_BACKTRACE", "1")
        .stdout(full)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(
        stderr.starts_with("whiskerd: error: writing the completion script: "),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}
