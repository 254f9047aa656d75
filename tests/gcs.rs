//! Ground-station conformance of recordings: pymavlink (what MAVProxy, MAVExplorer and
//! `mavlogdump.py` are built on) decodes a `.tlog` written by [`whiskerd::record::TlogWriter`]
//! with the project XML, and `tests/gcs/test_tlog.py` checks every field value.
//!
//! Needs `python3` with `pymavlink` and `pytest` (`.ci/run` installs them). Without them the
//! test passes with a loud "SKIPPED" note, unless `WHISKERD_REQUIRE_PYMAVLINK=1` or `CI` is
//! set (as `.ci/run` does): then a missing pymavlink is a failure, never a silent skip.
//! `WHISKERD_PYTHON` selects the interpreter (default `python3`).

use std::path::Path;
use std::process::Command;

#[path = "gcs/sample.rs"]
mod sample;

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

#[test]
fn pymavlink_decodes_a_whiskerd_recording() {
    if let Err(why) = probe() {
        assert!(
            !required(),
            "{why} (required here: WHISKERD_REQUIRE_PYMAVLINK or CI is set; `pip install pymavlink pytest`)"
        );
        eprintln!("SKIPPED pymavlink conformance test: {why}; `pip install pymavlink pytest`");
        return;
    }
    let dir = std::env::temp_dir().join(format!("whiskerd-gcs-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let tlog = dir.join("sample.tlog");
    let s = sample::write(&tlog).unwrap();
    assert_eq!(s.records, 6);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = Command::new(python())
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/gcs"])
        .current_dir(root)
        .env("WHISKERD_SAMPLE_TLOG", &tlog)
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .output()
        .unwrap();
    let report = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(out.status.success(), "pytest failed:\n{report}");
    // Every test ran: a skip inside pytest would hide a conformance gap.
    assert!(report.contains("4 passed"), "{report}");
    assert!(!report.contains("skipped"), "{report}");
}
