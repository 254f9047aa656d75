//! PyTorch interop: a model file written by Python (`tests/lstm_pytorch_layout.py`, numpy +
//! the `safetensors` package) in `nn.LSTM`/`nn.Linear` layout, with a reference output
//! computed in numpy from PyTorch's LSTM equations, loads into [`LstmModel`] and gives the
//! same v_air_b within 1e-5 m/s; its noise comes from the metadata's residual variance.
//!
//! Needs `python3` with `numpy` and `safetensors` (`.ci/run` installs them). Without them
//! the test passes with a loud "SKIPPED" note, unless `WHISKERD_REQUIRE_PYMAVLINK=1` or
//! `CI` is set: then a missing package is a failure.

use nalgebra::SVector;
use std::path::PathBuf;
use std::process::Command;
use whiskerd::lstm::{LstmModel, INPUT_SIZE};

fn required() -> bool {
    ["WHISKERD_REQUIRE_PYMAVLINK", "CI"].iter().any(|k| {
        std::env::var(k)
            .map(|v| !v.is_empty() && v != "0" && !v.eq_ignore_ascii_case("false"))
            .unwrap_or(false)
    })
}

fn python() -> String {
    std::env::var("WHISKERD_PYTHON").unwrap_or_else(|_| "python3".into())
}

#[test]
fn a_file_in_pytorch_layout_matches_the_numpy_reference() {
    let py = python();
    let probe = Command::new(&py)
        .args(["-c", "import numpy, safetensors.numpy"])
        .output();
    let missing = match &probe {
        Err(e) => Some(format!("cannot run {py}: {e}")),
        Ok(o) if !o.status.success() => Some(format!(
            "{py} cannot import numpy/safetensors: {}",
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Ok(_) => None,
    };
    if let Some(why) = missing {
        assert!(
            !required(),
            "{why} (required here: WHISKERD_REQUIRE_PYMAVLINK or CI is set; `pip install numpy safetensors`)"
        );
        eprintln!("SKIPPED PyTorch-layout interop test: {why}; `pip install numpy safetensors`");
        return;
    }
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let dir = std::env::temp_dir();
    let model_path = dir.join(format!(
        "whiskerd-pylayout-{}.safetensors",
        std::process::id()
    ));
    let ref_path = dir.join(format!("whiskerd-pylayout-{}.json", std::process::id()));
    let out = Command::new(&py)
        .arg(root.join("tests/lstm_pytorch_layout.py"))
        .arg(&model_path)
        .arg(&ref_path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "python failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let model = LstmModel::load(&model_path).unwrap();
    let reference: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&ref_path).unwrap()).unwrap();
    let _ = std::fs::remove_file(&model_path);
    let _ = std::fs::remove_file(&ref_path);
    assert_eq!(model.seq_len, 5);
    // σ = √(residual variance) from the metadata (the file has no noise tensor).
    let sigma: Vec<f64> = reference["sigma"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    for (k, want) in sigma.iter().enumerate() {
        assert!(
            (model.sigma_v_air_b[k] - want).abs() < 1e-6,
            "{}",
            model.sigma_v_air_b
        );
    }
    let cases = reference["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 8);
    let mut worst = 0.0f64;
    for c in cases {
        let seq: Vec<SVector<f64, INPUT_SIZE>> = c["x"]
            .as_array()
            .unwrap()
            .iter()
            .map(|row| {
                let v: Vec<f64> = row
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect();
                SVector::from_column_slice(&v)
            })
            .collect();
        let y = model.predict(&seq).unwrap();
        for k in 0..3 {
            let want = c["y"][k].as_f64().unwrap();
            assert!(want.abs() > 1e-3, "degenerate reference");
            worst = worst.max((y[k] - want).abs());
        }
    }
    assert!(worst < 1e-5, "Rust vs numpy reference: {worst:e} m/s");
    eprintln!("PyTorch layout: worst difference {worst:e} m/s");
}
