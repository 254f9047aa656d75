//! The bring-up subcommands fail with clear, actionable messages on a machine without
//! the I2C bus (as on a development PC or CI), and `calibrate` names the missing output.

use std::process::Command;

fn whiskerd(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_whiskerd"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned() + &String::from_utf8_lossy(&out.stdout),
    )
}

fn config_with_bus(bus: &str, extra: &str) -> std::path::PathBuf {
    let text = include_str!("../config/hexarotor.toml").replace("/dev/i2c-1", bus) + extra;
    let p = std::env::temp_dir().join(format!(
        "whiskerd-cli-{}-{}.toml",
        std::process::id(),
        extra.len()
    ));
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn sensors_without_the_bus_names_the_device_and_the_fix() {
    let cfg = config_with_bus("/nonexistent/i2c-9", "");
    let (ok, text) = whiskerd(&["sensors", "--config", cfg.to_str().unwrap()]);
    std::fs::remove_file(&cfg).ok();
    assert!(!ok);
    assert!(text.contains("/nonexistent/i2c-9"), "{text}");
    assert!(
        text.contains("dtparam=i2c_arm=on") && text.contains("i2c-dev"),
        "{text}"
    );
    assert!(text.contains("whisker 0"), "{text}");
}

#[test]
fn calibrate_needs_an_output_file() {
    let (ok, text) = whiskerd(&["calibrate", "--config", "config/hexarotor.toml"]);
    assert!(!ok);
    assert!(
        text.contains("calibration_file") && text.contains("--out"),
        "{text}"
    );
}

#[test]
fn calibrate_without_the_bus_fails_before_writing() {
    let cfg = config_with_bus(
        "/nonexistent/i2c-8",
        "\n[sensors]\ncalibration_file = \"never-written.toml\"\n",
    );
    let (ok, text) = whiskerd(&["calibrate", "--config", cfg.to_str().unwrap()]);
    let written = cfg.with_file_name("never-written.toml").exists();
    std::fs::remove_file(&cfg).ok();
    assert!(!ok && !written);
    assert!(text.contains("/nonexistent/i2c-8"), "{text}");
}

#[test]
fn missing_config_flag_is_a_usage_error() {
    let (ok, text) = whiskerd(&["sensors"]);
    assert!(!ok);
    assert!(text.contains("--config"), "{text}");
}
