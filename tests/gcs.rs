//! Ground-station conformance of recordings: pymavlink (what MAVProxy, MAVExplorer and
//! `mavlogdump.py` are built on) decodes a `.tlog` written by [`whiskerd::record::TlogWriter`]
//! with the project XML, and `tests/gcs/test_tlog.py` checks every field value.
//!
//! Needs `python3` with `pymavlink` and `pytest`; see `tests/gcs/pytest.rs` for what
//! happens without them (a skip locally, a failure in CI).

use std::path::Path;

#[path = "gcs/pytest.rs"]
mod pytest;
#[path = "gcs/sample.rs"]
mod sample;

#[test]
fn pymavlink_decodes_a_whiskerd_recording() {
    if !pytest::available() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("whiskerd-gcs-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let tlog = dir.join("sample.tlog");
    let s = sample::write(&tlog).unwrap();
    assert_eq!(s.records, 6);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    pytest::run(
        root,
        "tests/gcs/test_tlog.py",
        &[("WHISKERD_SAMPLE_TLOG", tlog.as_os_str())],
        4,
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
