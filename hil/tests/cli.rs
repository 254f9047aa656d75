//! The `hil` command line: `--help` lists every subcommand with a description on stdout and
//! succeeds, each subcommand's `--help` describes its options; a bad option exits with 2, the
//! problem and the usage on stderr, never a backtrace dump.

use std::process::Command;

fn hil(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(args)
        .env("RUST_BACKTRACE", "1")
        .output()
        .unwrap()
}

const COMMANDS: &[(&str, &[&str])] = &[
    (
        "fly",
        &[
            "<SCENARIO>",
            "--seed <N>",
            "--record <FILE.tlog>",
            "--profile <PROFILE>",
        ],
    ),
    (
        "demo",
        &[
            "[SCENARIO]",
            "--profile <PROFILE>",
            "--bridge",
            "--seconds <S>",
            "--record <DIR>",
            "--gcs <ENDPOINT>",
            "--seed <N>",
        ],
    ),
    (
        "live",
        &[
            "<SCENARIO>",
            "--autopilot <ENDPOINT>",
            "[default: udpout:127.0.0.1:14550]",
            "--profile <PROFILE>",
            "--bridge",
            "--seed <N>",
            "--truth",
            "--sr <HZ>",
            "--speed <X>",
            "--odometry-ned",
        ],
    ),
    ("report", &["--out <DIR>", "--quick"]),
    (
        "sitl-whiskers",
        &[
            "--autopilot <ENDPOINT>",
            "--daemon <ENDPOINT>",
            "--truth-vehicle <FILE>",
            "--rate <HZ>",
            "[default: 50]",
            "--no-shield",
            "--seed <N>",
        ],
    ),
    ("completions", &["<SHELL>", "bash"]),
];

#[test]
fn help_describes_every_command_and_option() {
    for args in [&["--help"][..], &["help"]] {
        let out = hil(args);
        assert!(out.status.success(), "{args:?}: {out:?}");
        let stdout = String::from_utf8(out.stdout).unwrap();
        for (sub, _) in COMMANDS {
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
    for (sub, options) in COMMANDS {
        for args in [&[*sub, "--help"][..], &[sub, "-h"], &["help", sub]] {
            let out = hil(args);
            assert!(out.status.success(), "{args:?}: {out:?}");
            let stdout = String::from_utf8(out.stdout).unwrap();
            assert!(stdout.contains(&format!("Usage: hil {sub}")), "{stdout}");
            // The help is wrapped to the terminal's width: compare with one space per break.
            let flat = stdout.split_whitespace().collect::<Vec<_>>().join(" ");
            for o in *options {
                assert!(flat.contains(o), "{args:?}: `{o}` missing in {stdout}");
            }
        }
    }
}

#[test]
fn version_and_completions() {
    let out = hil(&["--version"]);
    assert!(out.status.success());
    assert_eq!(
        String::from_utf8(out.stdout).unwrap(),
        format!("hil {}\n", env!("CARGO_PKG_VERSION"))
    );
    let out = hil(&["completions", "bash"]);
    assert!(out.status.success());
    let script = String::from_utf8(out.stdout).unwrap();
    assert!(script.contains("complete -F _hil"), "{script}");
    assert!(script.contains("sitl-whiskers") && script.contains("--odometry-ned"));
}

#[test]
fn usage_errors_exit_2() {
    let out = hil(&["fly", "hil/scenarios/hover.toml", "--sead", "3"]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(
        stderr.starts_with("error: unexpected argument '--sead' found"),
        "{stderr}"
    );
    assert!(
        stderr.contains("a similar argument exists: '--seed'"),
        "{stderr}"
    );
    assert!(stderr.contains("Usage: hil fly"), "{stderr}");
    assert!(!stderr.contains("backtrace"), "{stderr}");
    let out = hil(&["demo", "--seconds", "-1"]);
    assert_eq!(out.status.code(), Some(2));
    let out = hil(&["demo", "--seconds", "nan"]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(
        stderr.contains("`nan` is not a positive number"),
        "{stderr}"
    );
    // A scenario that is not there: the command's own error, exit 1.
    let out = hil(&["fly", "/nonexistent/scenario.toml"]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(stderr.starts_with("hil: error: "), "{stderr}");
    assert!(stderr.contains("/nonexistent/scenario.toml"), "{stderr}");
}

#[test]
fn a_closed_output_pipe_ends_the_command_quietly() {
    use std::io::BufRead;
    use std::os::unix::process::ExitStatusExt;
    // `hil live` prints a line at start and one a second: the reader takes the first and
    // goes away (as `| head -1` does); the next print must end the process by SIGPIPE, not
    // a panic.
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut child = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(["live", "hil/scenarios/hover.toml", "--autopilot"])
        .arg(format!("udpout:127.0.0.1:{port}"))
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .env("RUST_BACKTRACE", "1")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    assert!(first.starts_with("hil live: "), "{first}");
    // The reader is dropped here: the pipe is closed.
    let start = std::time::Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > std::time::Duration::from_secs(10) {
            child.kill().ok();
            panic!("still running 10 s after its output closed");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    assert_eq!(status.signal(), Some(SIGPIPE), "{status:?}: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

/// SIGPIPE's number (Linux and the BSDs).
const SIGPIPE: i32 = 13;
