//! `hil report --quick` end to end: it succeeds, writes every figure the page shows as a
//! real PNG, and every table on the page equals its CSV (the report's own check, run again
//! here on the files); its numbers are those of the simulated world (the drag fit near the
//! simulator's truth, the model-based filter's airflow error below the paper's).

use hil::report::check::{self, Csv, MIN_FIGURE_BYTES, PNG_SIGNATURE};
use std::path::Path;
use std::process::Command;

/// The cell of `table` in `column`, in the first row whose first cells begin with `key`.
fn cell(dir: &Path, table: &str, key: &[&str], column: &str) -> f64 {
    let csv = Csv::parse(&std::fs::read_to_string(dir.join(table)).unwrap());
    let c = csv
        .column(column)
        .unwrap_or_else(|| panic!("{table}: no {column}"));
    let row = csv
        .rows
        .iter()
        .find(|r| key.iter().enumerate().all(|(i, k)| r[i].starts_with(k)))
        .unwrap_or_else(|| panic!("{table}: no row {key:?}"));
    row[c]
        .parse()
        .unwrap_or_else(|_| panic!("{table} {key:?} {column}: {}", row[c]))
}

#[test]
fn quick_report_writes_every_figure_and_consistent_tables() {
    let dir = std::env::temp_dir().join(format!("hil-report-quick-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(["report", "--quick", "--out"])
        .arg(&dir)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("(6 figures, "), "{stdout}");
    // Not a terminal: plain progress lines, ending with the finished count.
    let last = stderr
        .lines()
        .rev()
        .find(|l| l.starts_with("report: "))
        .unwrap_or_else(|| panic!("no progress line in {stderr}"));
    assert!(
        last.starts_with("report: 8/8 steps (100 %), ") && last.ends_with(" s done"),
        "{last}"
    );

    for f in [
        "drag.png",
        "whiskers.png",
        "lstm_loss.png",
        "table1.png",
        "gust.png",
        "four_phase.png",
    ] {
        let bytes = std::fs::read(dir.join(f)).unwrap();
        assert_eq!(&bytes[..8], PNG_SIGNATURE, "{f}");
        assert!(
            bytes.len() as u64 >= MIN_FIGURE_BYTES,
            "{f}: {} bytes",
            bytes.len()
        );
    }
    let summary = check::check(&dir).unwrap();
    assert_eq!(summary.figures, 6);
    assert!(summary.tables >= 9, "{summary:?}");
    assert!(summary.numbers > 200, "{summary:?}");

    // The paper's numbers beside ours.
    assert_eq!(cell(&dir, "drag.csv", &["paper (hardware)"], "mu1"), 0.2);
    assert_eq!(
        cell(&dir, "table1.csv", &["UKF, whisker model"], "paper x"),
        0.44
    );
    assert_eq!(
        cell(&dir, "table1.csv", &["UKF fed by the LSTM"], "paper z"),
        0.28
    );
    // The heaving circles separate rotor drag from μ1: the fit lands near the truth.
    let mu2 = cell(&dir, "drag.csv", &["heave", "isotropic + rotor"], "mu2");
    assert!((mu2 - 0.07).abs() < 0.02, "μ2 {mu2}");
    // The model-based filter knows the simulated whiskers: its airflow error is small.
    for axis in ["x [m/s]", "y [m/s]", "z [m/s]"] {
        let e = cell(&dir, "table1.csv", &["UKF, whisker model"], axis);
        assert!(e > 0.0 && e < 0.3, "{axis}: {e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
