//! LSTM inference: loading a file in PyTorch's `nn.LSTM`/`nn.Linear` layout (built byte by
//! byte here, independently of the crate's writer), hand-computed outputs, the live window
//! semantics, and typed errors for bad files.

use nalgebra::{SVector, Vector3};
use whiskerd::lstm::{LstmAirflow, LstmError, LstmModel, GATES, HIDDEN_SIZE, INPUT_SIZE};

/// (name, shape, values) in PyTorch's `state_dict()` order, then the normalisation and noise.
type Entry = (&'static str, Vec<usize>, Vec<f32>);

fn zeros(shape: &[usize]) -> Vec<f32> {
    vec![0.0; shape.iter().product()]
}

/// The tensors of a model with all weights zero and identity normalisation.
fn zero_entries() -> Vec<Entry> {
    let mut e: Vec<Entry> = Vec::new();
    for (name, shape) in [
        ("lstm.weight_ih_l0", vec![GATES, INPUT_SIZE]),
        ("lstm.weight_hh_l0", vec![GATES, HIDDEN_SIZE]),
        ("lstm.bias_ih_l0", vec![GATES]),
        ("lstm.bias_hh_l0", vec![GATES]),
        ("lstm.weight_ih_l1", vec![GATES, HIDDEN_SIZE]),
        ("lstm.weight_hh_l1", vec![GATES, HIDDEN_SIZE]),
        ("lstm.bias_ih_l1", vec![GATES]),
        ("lstm.bias_hh_l1", vec![GATES]),
        ("fc.weight", vec![3, HIDDEN_SIZE]),
        ("fc.bias", vec![3]),
        ("norm.input_mean", vec![INPUT_SIZE]),
        ("norm.output_mean", vec![3]),
    ] {
        let z = zeros(&shape);
        e.push((name, shape, z));
    }
    e.push(("norm.input_std", vec![INPUT_SIZE], vec![1.0; INPUT_SIZE]));
    e.push(("norm.output_std", vec![3], vec![1.0; 3]));
    e.push(("noise.sigma_v_air_b", vec![3], vec![0.3, 0.2, 0.4]));
    e
}

fn set(e: &mut [Entry], name: &str, index: usize, v: f32) {
    e.iter_mut().find(|x| x.0 == name).unwrap().2[index] = v;
}

/// Writes a safetensors file by hand: u64 LE header length, JSON header, raw LE f32 data.
fn write_pytorch_layout(entries: &[Entry], metadata: Option<&str>) -> Vec<u8> {
    let mut parts = Vec::new();
    if let Some(m) = metadata {
        parts.push(format!("\"__metadata__\":{m}"));
    }
    let mut data = Vec::new();
    for (name, shape, values) in entries {
        let b = data.len();
        for v in values {
            data.extend_from_slice(&v.to_le_bytes());
        }
        let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
        parts.push(format!(
            "\"{name}\":{{\"dtype\":\"F32\",\"shape\":[{}],\"data_offsets\":[{b},{}]}}",
            dims.join(","),
            data.len()
        ));
    }
    let header = format!("{{{}}}", parts.join(","));
    let mut out = (header.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(&data);
    out
}

/// One hidden unit per layer in use, one step: every number below is computable by hand.
/// Layer 0, unit 0: gate pre-activations i = o = 0 (σ = ½), g = 1·x₀ = 0.5, so
/// c = ½ tanh(0.5) = 0.231059, h⁰ = ½ tanh(c) = 0.113516.
/// Layer 1, unit 0: g = 2 h⁰, c = ½ tanh(2 h⁰), h¹ = ½ tanh(c) = 0.0555721.
/// fc: y = [h¹, 0.25, 0]; de-normalised with std [2, 1, 1], mean [0, 0, −1]:
/// v_air_b = [0.111144, 0.25, −1].
fn hand_entries() -> Vec<Entry> {
    let mut e = zero_entries();
    // Row 2H + 0 is unit 0's g gate in PyTorch's (i, f, g, o) order.
    set(
        &mut e,
        "lstm.weight_ih_l0",
        2 * HIDDEN_SIZE * INPUT_SIZE,
        1.0,
    );
    set(
        &mut e,
        "lstm.weight_ih_l1",
        2 * HIDDEN_SIZE * HIDDEN_SIZE,
        2.0,
    );
    set(&mut e, "fc.weight", 0, 1.0);
    // The output bias split over bias_ih/bias_hh would be wrong: fc has one bias.
    set(&mut e, "fc.bias", 1, 0.25);
    set(&mut e, "norm.output_std", 0, 2.0);
    set(&mut e, "norm.output_mean", 2, -1.0);
    e
}

fn x_first(v: f64) -> SVector<f64, INPUT_SIZE> {
    let mut x = SVector::zeros();
    x[0] = v;
    x
}

#[test]
fn pytorch_layout_file_gives_hand_computed_output() {
    let bytes = write_pytorch_layout(&hand_entries(), Some(r#"{"seq_len":"1"}"#));
    let m = LstmModel::from_bytes(&bytes).unwrap();
    assert_eq!(m.seq_len, 1);
    let y = m.predict(&[x_first(0.5)]).unwrap();
    let want = Vector3::new(0.111_144_26, 0.25, -1.0);
    assert!((y - want).amax() < 1e-6, "{y} vs {want}");
    assert_eq!(
        m.sigma_v_air_b,
        Vector3::new(0.3f32, 0.2, 0.4).cast::<f64>()
    );
}

#[test]
fn gate_order_is_pytorch_i_f_g_o() {
    // A large negative output-gate bias (rows 3H..4H) closes layer 1: h¹ = σ(−30) tanh(c)
    // ≈ 1e−14, so only fc.bias remains.
    let mut e = hand_entries();
    set(&mut e, "lstm.bias_hh_l1", 3 * HIDDEN_SIZE, -30.0);
    let m = LstmModel::from_bytes(&write_pytorch_layout(&e, Some(r#"{"seq_len":"1"}"#))).unwrap();
    let y = m.predict(&[x_first(0.5)]).unwrap();
    assert!(y[0].abs() < 1e-9, "{y}");
    // Forget-gate bias (rows H..2H) over two equal steps, W_hh = 0 so g is the same each step.
    // b_f = −30 in both layers: the first step is forgotten, the output equals one step's.
    let mut e = hand_entries();
    set(&mut e, "lstm.bias_ih_l0", HIDDEN_SIZE, -30.0);
    set(&mut e, "lstm.bias_ih_l1", HIDDEN_SIZE, -30.0);
    let m = LstmModel::from_bytes(&write_pytorch_layout(&e, Some(r#"{"seq_len":"2"}"#))).unwrap();
    let y2 = m.predict(&[x_first(0.5), x_first(0.5)]).unwrap();
    assert!((y2[0] - 0.111_144_26).abs() < 1e-6, "{y2}");
    // b_f = +30 in layer 0 (remember all): c⁰₂ = 2 c⁰₁. Layer 1 keeps b_f = 0 (σ = ½):
    // c¹₂ = ½ c¹₁ + ½ tanh(2 h⁰₂).
    let mut e = hand_entries();
    set(&mut e, "lstm.bias_ih_l0", HIDDEN_SIZE, 30.0);
    let m = LstmModel::from_bytes(&write_pytorch_layout(&e, Some(r#"{"seq_len":"2"}"#))).unwrap();
    let y3 = m.predict(&[x_first(0.5), x_first(0.5)]).unwrap();
    let c0_1 = 0.5 * 0.5f64.tanh();
    let h0_1 = 0.5 * c0_1.tanh();
    let h0_2 = 0.5 * (2.0 * c0_1).tanh();
    let c1_1 = 0.5 * (2.0 * h0_1).tanh();
    let c1_2 = 0.5 * c1_1 + 0.5 * (2.0 * h0_2).tanh();
    let want = 2.0 * 0.5 * c1_2.tanh();
    assert!((y3[0] - want).abs() < 1e-6, "{} vs {want}", y3[0]);
    // And it differs from the forgetting case by far more than the tolerance.
    assert!((y3[0] - y2[0]).abs() > 1e-2);
}

/// Deterministic pseudo-random numbers in [−a, a] (xorshift).
struct Rng(u64);
impl Rng {
    fn next(&mut self, a: f32) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) as f32 * a
    }
}

fn random_model(seed: u64) -> LstmModel {
    let mut r = Rng(seed);
    let mut e = zero_entries();
    for (name, _, v) in e.iter_mut() {
        if name.starts_with("lstm.") || name.starts_with("fc.") {
            v.iter_mut().for_each(|x| *x = r.next(0.5));
        }
        if *name == "norm.input_mean" {
            v.iter_mut().for_each(|x| *x = r.next(1.0));
        }
        if *name == "norm.input_std" || *name == "norm.output_std" {
            v.iter_mut().for_each(|x| *x = 0.5 + r.next(0.4).abs());
        }
    }
    LstmModel::from_bytes(&write_pytorch_layout(&e, None)).unwrap()
}

#[test]
fn live_window_equals_the_last_five_samples_from_zero_state() {
    let m = random_model(7);
    assert_eq!(m.seq_len, 5, "default window without metadata");
    let mut r = Rng(99);
    let xs: Vec<SVector<f64, INPUT_SIZE>> = (0..23)
        .map(|_| SVector::from_fn(|_, _| f64::from(r.next(2.0))))
        .collect();
    let mut live = LstmAirflow::new(m.clone());
    for (k, x) in xs.iter().enumerate() {
        let out = live.push(x).unwrap();
        if k < 4 {
            assert!(out.is_none(), "window not full at {k}");
            continue;
        }
        let out = out.unwrap();
        let want = m.predict(&xs[k - 4..=k]).unwrap();
        assert!((out.v_air_b - want).amax() < 1e-6, "step {k}");
        assert_eq!(out.sigma, Some(m.sigma_v_air_b));
        // The window really is 5: a 6-sample run differs (the LSTM has memory).
        if k >= 5 {
            let six = m.predict(&xs[k - 5..=k]).unwrap();
            assert!((six - want).amax() > 1e-6, "step {k}");
        }
    }
    // A NaN feature is an error and empties the window.
    let mut bad = xs[0];
    bad[13] = f64::NAN;
    assert!(matches!(
        live.push(&bad),
        Err(LstmError::NonFiniteInput { index: 13 })
    ));
    assert!(live.is_empty());
    assert!(live.push(&xs[0]).unwrap().is_none());
}

#[test]
fn save_and_reload_is_exact() {
    let m = random_model(3);
    let back = LstmModel::from_bytes(&m.to_tensor_file().to_bytes()).unwrap();
    assert_eq!(back.weights, m.weights);
    assert_eq!(back.norm, m.norm);
    assert_eq!(back.seq_len, 5);
    assert_eq!(back.metadata["hidden_size"], "16");
}

#[test]
fn bad_files_give_typed_errors() {
    let good = zero_entries();
    // Missing tensor.
    let e: Vec<Entry> = good
        .iter()
        .filter(|x| x.0 != "lstm.bias_hh_l1")
        .cloned()
        .collect();
    match LstmModel::from_bytes(&write_pytorch_layout(&e, None)) {
        Err(LstmError::Missing { name }) => assert_eq!(name, "lstm.bias_hh_l1"),
        other => panic!("{other:?}"),
    }
    // Wrong shape (transposed fc.weight).
    let mut e = good.clone();
    e.iter_mut().find(|x| x.0 == "fc.weight").unwrap().1 = vec![HIDDEN_SIZE, 3];
    match LstmModel::from_bytes(&write_pytorch_layout(&e, None)) {
        Err(LstmError::Shape {
            name,
            found,
            expected,
        }) => {
            assert_eq!(name, "fc.weight");
            assert_eq!(found, vec![16, 3]);
            assert_eq!(expected, vec![3, 16]);
        }
        other => panic!("{other:?}"),
    }
    // Non-finite value.
    let mut e = good.clone();
    set(&mut e, "lstm.weight_hh_l0", 17, f32::INFINITY);
    assert!(matches!(
        LstmModel::from_bytes(&write_pytorch_layout(&e, None)),
        Err(LstmError::NonFinite { index: 17, .. })
    ));
    // Zero normalisation scale.
    let mut e = good.clone();
    set(&mut e, "norm.input_std", 4, 0.0);
    assert!(matches!(
        LstmModel::from_bytes(&write_pytorch_layout(&e, None)),
        Err(LstmError::NonPositiveScale { index: 4, .. })
    ));
    // Architecture mismatch in the metadata.
    assert!(matches!(
        LstmModel::from_bytes(&write_pytorch_layout(
            &good,
            Some(r#"{"hidden_size":"32"}"#)
        )),
        Err(LstmError::Metadata { .. })
    ));
    // Truncated data section and garbage header.
    let bytes = write_pytorch_layout(&good, None);
    assert!(matches!(
        LstmModel::from_bytes(&bytes[..bytes.len() - 4]),
        Err(LstmError::Format(_))
    ));
    assert!(matches!(
        LstmModel::from_bytes(&[200, 0, 0, 0, 0, 0, 0, 0, b'{']),
        Err(LstmError::Format(_))
    ));
    // f16 tensor (same header length, dtype changed).
    let mut bytes = bytes.clone();
    let pos = bytes.windows(5).position(|w| w == b"\"F32\"").unwrap();
    bytes[pos..pos + 5].copy_from_slice(b"\"F16\"");
    assert!(matches!(
        LstmModel::from_bytes(&bytes),
        Err(LstmError::Dtype { dtype, .. }) if dtype == "F16"
    ));
    // Missing file.
    assert!(matches!(
        LstmModel::load("/nonexistent/model.safetensors"),
        Err(LstmError::Io { .. })
    ));
}
