//! Lean LSTM inference of the relative airflow `v_air_b` (the paper's "Deep-learning based
//! approach", `sec:learning_based`): a 2-layer LSTM (input 20, hidden 16) and one fully
//! connected layer to 3 outputs, evaluated with nalgebra static sizes and no heap allocation
//! per step. Its output is fused by the filter through the UT of `eq:rel_airflow_in_body`
//! ([`crate::estimator::WindForceFilter::update_airflow`]).
//!
//! # Model file
//! A `.safetensors` file of little-endian `f32` tensors with PyTorch's parameter names
//! (`nn.LSTM` named `lstm`, `nn.Linear` named `fc`), gate order (i, f, g, o):
//!
//! | tensor | shape | meaning |
//! |---|---|---|
//! | `lstm.weight_ih_l0` | 64×20 | layer-0 input weights `[W_ii; W_if; W_ig; W_io]` |
//! | `lstm.weight_hh_l0` | 64×16 | layer-0 recurrent weights |
//! | `lstm.bias_ih_l0`, `lstm.bias_hh_l0` | 64 | layer-0 biases (summed at load) |
//! | `lstm.weight_ih_l1` | 64×16 | layer-1 input weights |
//! | `lstm.weight_hh_l1` | 64×16 | layer-1 recurrent weights |
//! | `lstm.bias_ih_l1`, `lstm.bias_hh_l1` | 64 | layer-1 biases |
//! | `fc.weight` | 3×16 | output layer |
//! | `fc.bias` | 3 | output bias |
//! | `norm.input_mean`, `norm.input_std` | 20 | input normalisation `x_n = (x − mean) / std` |
//! | `norm.output_mean`, `norm.output_std` | 3 | output de-normalisation `y = y_n · std + mean` |
//! | `noise.sigma_v_air_b` | 3 | measurement σ per FRD axis [m/s] (validation residual RMS) |
//!
//! `__metadata__` (all strings, optional for a file written by PyTorch): `input_size`,
//! `hidden_size`, `num_layers`, `output_size` (checked against 20/16/2/3), `seq_len`
//! (default 5), and free-form training provenance (`epochs`, `lr`, `seed`, `files`, …).
//!
//! # Inference semantics
//! The network is trained on windows of `seq_len` (5) consecutive 50 Hz samples, each run
//! from a zero initial state with the loss on the last output (the usual PyTorch
//! `nn.LSTM(batch_first)` + `out[:, -1]` setup). Live inference does exactly the same: every
//! step runs the last `seq_len` samples from a zero state ([`LstmAirflow`]). A stateful
//! (never-reset) LSTM would see state histories the training never produced and drift away
//! from the trained behaviour; the window form is exact and still cheap because the
//! layer-0 input projection `W_ih0 x + b0` of each sample is computed once, when it
//! arrives, and kept in the ring buffer.

pub mod dataset;
pub mod features;
pub mod safetensors;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{SMatrix, SVector, Vector3};

use crate::estimator::AirflowMeasurement;
use safetensors::{Tensor, TensorFile};

/// Network input size (features, see [`features::FEATURE_NAMES`]).
pub const INPUT_SIZE: usize = 20;
/// LSTM hidden size.
pub const HIDDEN_SIZE: usize = 16;
/// Number of stacked LSTM layers.
pub const NUM_LAYERS: usize = 2;
/// Output size (v_air_b, FRD).
pub const OUTPUT_SIZE: usize = 3;
/// Gate rows per layer (i, f, g, o).
pub const GATES: usize = 4 * HIDDEN_SIZE;
/// Default training/inference window length [samples at 50 Hz].
pub const DEFAULT_SEQ_LEN: usize = 5;
/// Metadata key of the per-axis residual variance [m²/s²] of the validation set, FRD
/// `"x,y,z"` (written by `whiskerd train`). The measurement σ is its square root when the
/// file has no `noise.sigma_v_air_b` tensor (a file written by PyTorch may carry either).
pub const RESIDUAL_VAR_KEY: &str = "val_residual_var_v_air_b";

/// Largest supported window length (ring-buffer capacity).
pub const MAX_SEQ_LEN: usize = 64;

/// Errors loading or running the LSTM model.
#[derive(Debug, thiserror::Error)]
pub enum LstmError {
    /// The model file could not be read.
    #[error("reading model file {path}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The bytes are not a valid safetensors file.
    #[error("malformed safetensors file: {0}")]
    Format(String),
    /// A tensor has a dtype other than F32.
    #[error("tensor {name:?} has dtype {dtype:?}, expected F32")]
    Dtype {
        /// Tensor.
        name: String,
        /// Found dtype.
        dtype: String,
    },
    /// A required tensor is absent.
    #[error("tensor {name:?} missing from the model file")]
    Missing {
        /// Tensor.
        name: String,
    },
    /// A tensor has the wrong shape.
    #[error("tensor {name:?} has shape {found:?}, expected {expected:?}")]
    Shape {
        /// Tensor.
        name: String,
        /// Found shape.
        found: Vec<usize>,
        /// Expected shape.
        expected: Vec<usize>,
    },
    /// A tensor holds NaN or ±∞.
    #[error("tensor {name:?} has a non-finite value at index {index}")]
    NonFinite {
        /// Tensor.
        name: String,
        /// Flat index.
        index: usize,
    },
    /// A normalisation scale is not strictly positive.
    #[error("tensor {name:?} has a non-positive scale {value} at index {index}")]
    NonPositiveScale {
        /// Tensor.
        name: String,
        /// Flat index.
        index: usize,
        /// Value.
        value: f32,
    },
    /// A metadata entry contradicts the architecture or does not parse.
    #[error("metadata {key:?} = {value:?}: {reason}")]
    Metadata {
        /// Key.
        key: String,
        /// Value.
        value: String,
        /// Why it is rejected.
        reason: String,
    },
    /// An input feature is NaN or ±∞.
    #[error("input feature {index} is not finite")]
    NonFiniteInput {
        /// Feature index.
        index: usize,
    },
}

/// Network parameters (biases summed: `b = b_ih + b_hh`).
#[derive(Debug, Clone, PartialEq)]
pub struct LstmWeights {
    /// `lstm.weight_ih_l0`.
    pub w_ih0: SMatrix<f32, GATES, INPUT_SIZE>,
    /// `lstm.weight_hh_l0`.
    pub w_hh0: SMatrix<f32, GATES, HIDDEN_SIZE>,
    /// `lstm.bias_ih_l0 + lstm.bias_hh_l0`.
    pub b0: SVector<f32, GATES>,
    /// `lstm.weight_ih_l1`.
    pub w_ih1: SMatrix<f32, GATES, HIDDEN_SIZE>,
    /// `lstm.weight_hh_l1`.
    pub w_hh1: SMatrix<f32, GATES, HIDDEN_SIZE>,
    /// `lstm.bias_ih_l1 + lstm.bias_hh_l1`.
    pub b1: SVector<f32, GATES>,
    /// `fc.weight`.
    pub fc_w: SMatrix<f32, OUTPUT_SIZE, HIDDEN_SIZE>,
    /// `fc.bias`.
    pub fc_b: SVector<f32, OUTPUT_SIZE>,
}

/// Input/output normalisation stored with the model.
#[derive(Debug, Clone, PartialEq)]
pub struct Normalisation {
    /// `norm.input_mean`.
    pub input_mean: SVector<f32, INPUT_SIZE>,
    /// `norm.input_std` (> 0).
    pub input_std: SVector<f32, INPUT_SIZE>,
    /// `norm.output_mean` [m/s].
    pub output_mean: SVector<f32, OUTPUT_SIZE>,
    /// `norm.output_std` [m/s] (> 0).
    pub output_std: SVector<f32, OUTPUT_SIZE>,
}

impl Normalisation {
    /// The identity normalisation (mean 0, std 1).
    pub fn identity() -> Self {
        Normalisation {
            input_mean: SVector::zeros(),
            input_std: SVector::repeat(1.0),
            output_mean: SVector::zeros(),
            output_std: SVector::repeat(1.0),
        }
    }
}

/// A loaded model: weights, normalisation, measurement noise, window length.
#[derive(Debug, Clone, PartialEq)]
pub struct LstmModel {
    /// Network parameters.
    pub weights: LstmWeights,
    /// Normalisation.
    pub norm: Normalisation,
    /// Measurement σ per FRD axis [m/s] (`noise.sigma_v_air_b`).
    pub sigma_v_air_b: Vector3<f64>,
    /// Window length [samples].
    pub seq_len: usize,
    /// The file's `__metadata__`.
    pub metadata: BTreeMap<String, String>,
}

/// `e^x` in `f32` without branches (the gate loops vectorise): `x = n ln2 + r` with
/// `|r| ≤ ln2/2`, `e^r` by its Taylor series to degree 7 (truncation below 5e-9 relative),
/// `2^n` through the exponent bits. `x` is clamped to ±87 (the result stays normal; the
/// sigmoid and tanh built on it are saturated there anyway). Relative error ~1e-7, like
/// the library's `expf`.
#[inline(always)]
fn exp_f32(x: f32) -> f32 {
    // Round to nearest by the float-add trick: exact for |x log2 e| < 2^22.
    const SHIFT: f32 = 12_582_912.0; // 1.5 · 2^23
                                     // ln 2 = LN2_HI + LN2_LO with LN2_HI = 355/512 (9 significant bits, so n · LN2_HI is
                                     // exact for |n| ≤ 128).
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    let x = x.clamp(-87.0, 87.0);
    let t = x * std::f32::consts::LOG2_E + SHIFT;
    let n = t - SHIFT;
    let n_i = t.to_bits().wrapping_sub(SHIFT.to_bits()) as i32;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (1.0 / 2.0
                + r * (1.0 / 6.0
                    + r * (1.0 / 24.0
                        + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    p * f32::from_bits(((n_i + 127) as u32) << 23)
}

#[inline(always)]
fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp_f32(-x))
}

/// Pre-activation scale per gate row: tanh(z) = 2σ(2z) − 1 for the g rows, so one
/// vectorised sigmoid serves all four gates.
const GATE_SCALE: [f32; GATES] = {
    let mut s = [1.0; GATES];
    let mut k = 2 * HIDDEN_SIZE;
    while k < 3 * HIDDEN_SIZE {
        s[k] = 2.0;
        k += 1;
    }
    s
};

/// One LSTM cell step in PyTorch's formulation, gates `z = pre + W_hh h` in order
/// (i, f, g, o): `c' = σ(f) c + σ(i) tanh(g)`, `h' = σ(o) tanh(c')`.
#[inline]
fn cell(
    pre: &SVector<f32, GATES>,
    w_hh: &SMatrix<f32, GATES, HIDDEN_SIZE>,
    h: &mut SVector<f32, HIDDEN_SIZE>,
    c: &mut SVector<f32, HIDDEN_SIZE>,
) {
    let z = pre + w_hh * *h;
    activate(&z, h, c);
}

/// The gate nonlinearities and the state update for pre-activations `z`.
#[inline(always)]
fn activate(
    z: &SVector<f32, GATES>,
    h: &mut SVector<f32, HIDDEN_SIZE>,
    c: &mut SVector<f32, HIDDEN_SIZE>,
) {
    let mut a = [0.0f32; GATES];
    for (k, ak) in a.iter_mut().enumerate() {
        *ak = sigmoid(GATE_SCALE[k] * z[k]);
    }
    const H: usize = HIDDEN_SIZE;
    for k in 0..H {
        let g = 2.0 * a[2 * H + k] - 1.0;
        let cv = a[H + k] * c[k] + a[k] * g;
        c[k] = cv;
        h[k] = a[3 * H + k] * (2.0 * sigmoid(2.0 * cv) - 1.0);
    }
}

fn tensor<'a>(f: &'a TensorFile, name: &str, shape: &[usize]) -> Result<&'a Tensor, LstmError> {
    let t = f.tensors.get(name).ok_or_else(|| LstmError::Missing {
        name: name.to_owned(),
    })?;
    if t.shape != shape {
        return Err(LstmError::Shape {
            name: name.to_owned(),
            found: t.shape.clone(),
            expected: shape.to_vec(),
        });
    }
    if let Some(index) = t.data.iter().position(|v| !v.is_finite()) {
        return Err(LstmError::NonFinite {
            name: name.to_owned(),
            index,
        });
    }
    Ok(t)
}

fn mat<const R: usize, const C: usize>(
    f: &TensorFile,
    name: &str,
) -> Result<SMatrix<f32, R, C>, LstmError> {
    let t = tensor(f, name, &[R, C])?;
    Ok(SMatrix::from_row_slice(&t.data))
}

fn vec<const R: usize>(f: &TensorFile, name: &str) -> Result<SVector<f32, R>, LstmError> {
    let t = tensor(f, name, &[R])?;
    Ok(SVector::from_column_slice(&t.data))
}

fn positive<const R: usize>(f: &TensorFile, name: &str) -> Result<SVector<f32, R>, LstmError> {
    let v = vec::<R>(f, name)?;
    if let Some(index) = v.iter().position(|x| *x <= 0.0) {
        return Err(LstmError::NonPositiveScale {
            name: name.to_owned(),
            index,
            value: v[index],
        });
    }
    Ok(v)
}

fn put_mat<const R: usize, const C: usize>(f: &mut TensorFile, name: &str, m: &SMatrix<f32, R, C>) {
    // Row-major, as PyTorch stores it.
    let data = (0..R)
        .flat_map(|r| (0..C).map(move |c| m[(r, c)]))
        .collect();
    f.tensors.insert(
        name.to_owned(),
        Tensor {
            shape: vec![R, C],
            data,
        },
    );
}

fn put_vec(f: &mut TensorFile, name: &str, v: &[f32]) {
    f.tensors.insert(
        name.to_owned(),
        Tensor {
            shape: vec![v.len()],
            data: v.to_vec(),
        },
    );
}

/// σ per axis from the metadata's `"x,y,z"` residual variances (each finite and > 0).
fn sigma_from_variance(v: &str) -> Result<SVector<f32, 3>, LstmError> {
    let bad = |reason: &str| LstmError::Metadata {
        key: RESIDUAL_VAR_KEY.into(),
        value: v.to_owned(),
        reason: reason.into(),
    };
    let parts: Vec<f32> = v
        .split(',')
        .map(|p| p.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad("expected three comma-separated numbers"))?;
    if parts.len() != 3 {
        return Err(bad("expected three comma-separated numbers"));
    }
    if parts.iter().any(|x| !(x.is_finite() && *x > 0.0)) {
        return Err(bad("variances must be finite and > 0"));
    }
    Ok(SVector::from_iterator(parts.iter().map(|x| x.sqrt())))
}

impl LstmModel {
    /// Reads a model file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, LstmError> {
        let path = path.as_ref();
        let bytes = crate::input_file::read(path, crate::input_file::MAX_MODEL_BYTES).map_err(
            |source| LstmError::Io {
                path: path.to_owned(),
                source,
            },
        )?;
        Self::from_bytes(&bytes)
    }

    /// Parses a model from safetensors bytes.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, LstmError> {
        Self::from_tensor_file(&TensorFile::parse(bytes)?)
    }

    /// Builds a model from decoded tensors, checking names, shapes, finiteness and metadata.
    pub fn from_tensor_file(f: &TensorFile) -> Result<Self, LstmError> {
        for (key, want) in [
            ("input_size", INPUT_SIZE),
            ("hidden_size", HIDDEN_SIZE),
            ("num_layers", NUM_LAYERS),
            ("output_size", OUTPUT_SIZE),
        ] {
            if let Some(v) = f.metadata.get(key) {
                if v.trim().parse::<usize>().ok() != Some(want) {
                    return Err(LstmError::Metadata {
                        key: key.into(),
                        value: v.clone(),
                        reason: format!("this build supports {want} only"),
                    });
                }
            }
        }
        let seq_len = match f.metadata.get("seq_len") {
            None => DEFAULT_SEQ_LEN,
            Some(v) => match v.trim().parse::<usize>() {
                Ok(n) if (1..=MAX_SEQ_LEN).contains(&n) => n,
                _ => {
                    return Err(LstmError::Metadata {
                        key: "seq_len".into(),
                        value: v.clone(),
                        reason: format!("must be an integer in 1..={MAX_SEQ_LEN}"),
                    })
                }
            },
        };
        let weights = LstmWeights {
            w_ih0: mat(f, "lstm.weight_ih_l0")?,
            w_hh0: mat(f, "lstm.weight_hh_l0")?,
            b0: vec::<GATES>(f, "lstm.bias_ih_l0")? + vec::<GATES>(f, "lstm.bias_hh_l0")?,
            w_ih1: mat(f, "lstm.weight_ih_l1")?,
            w_hh1: mat(f, "lstm.weight_hh_l1")?,
            b1: vec::<GATES>(f, "lstm.bias_ih_l1")? + vec::<GATES>(f, "lstm.bias_hh_l1")?,
            fc_w: mat(f, "fc.weight")?,
            fc_b: vec(f, "fc.bias")?,
        };
        let norm = Normalisation {
            input_mean: vec(f, "norm.input_mean")?,
            input_std: positive(f, "norm.input_std")?,
            output_mean: vec(f, "norm.output_mean")?,
            output_std: positive(f, "norm.output_std")?,
        };
        let sigma: SVector<f32, 3> = match (
            f.tensors.contains_key("noise.sigma_v_air_b"),
            f.metadata.get(RESIDUAL_VAR_KEY),
        ) {
            (false, Some(v)) => sigma_from_variance(v)?,
            _ => positive(f, "noise.sigma_v_air_b")?,
        };
        Ok(LstmModel {
            weights,
            norm,
            sigma_v_air_b: sigma.cast::<f64>(),
            seq_len,
            metadata: f.metadata.clone(),
        })
    }

    /// The model as safetensors tensors with PyTorch names (`bias_hh_lN` is written as zero,
    /// `bias_ih_lN` as the summed bias: the same network) and the architecture metadata.
    pub fn to_tensor_file(&self) -> TensorFile {
        let w = &self.weights;
        let mut f = TensorFile::default();
        put_mat(&mut f, "lstm.weight_ih_l0", &w.w_ih0);
        put_mat(&mut f, "lstm.weight_hh_l0", &w.w_hh0);
        put_vec(&mut f, "lstm.bias_ih_l0", w.b0.as_slice());
        put_vec(&mut f, "lstm.bias_hh_l0", &[0.0; GATES]);
        put_mat(&mut f, "lstm.weight_ih_l1", &w.w_ih1);
        put_mat(&mut f, "lstm.weight_hh_l1", &w.w_hh1);
        put_vec(&mut f, "lstm.bias_ih_l1", w.b1.as_slice());
        put_vec(&mut f, "lstm.bias_hh_l1", &[0.0; GATES]);
        put_mat(&mut f, "fc.weight", &w.fc_w);
        put_vec(&mut f, "fc.bias", w.fc_b.as_slice());
        let n = &self.norm;
        put_vec(&mut f, "norm.input_mean", n.input_mean.as_slice());
        put_vec(&mut f, "norm.input_std", n.input_std.as_slice());
        put_vec(&mut f, "norm.output_mean", n.output_mean.as_slice());
        put_vec(&mut f, "norm.output_std", n.output_std.as_slice());
        let s = self.sigma_v_air_b.cast::<f32>();
        put_vec(&mut f, "noise.sigma_v_air_b", s.as_slice());
        f.metadata = self.metadata.clone();
        for (k, v) in [
            ("input_size", INPUT_SIZE),
            ("hidden_size", HIDDEN_SIZE),
            ("num_layers", NUM_LAYERS),
            ("output_size", OUTPUT_SIZE),
            ("seq_len", self.seq_len),
        ] {
            f.metadata.insert(k.into(), v.to_string());
        }
        f
    }

    /// Writes the model file.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), LstmError> {
        let path = path.as_ref();
        std::fs::write(path, self.to_tensor_file().to_bytes()).map_err(|source| LstmError::Io {
            path: path.to_owned(),
            source,
        })
    }

    /// Normalised input `(x − mean) / std` as f32; rejects non-finite features.
    pub fn normalise_input(
        &self,
        x: &SVector<f64, INPUT_SIZE>,
    ) -> Result<SVector<f32, INPUT_SIZE>, LstmError> {
        if let Some(index) = x.iter().position(|v| !v.is_finite()) {
            return Err(LstmError::NonFiniteInput { index });
        }
        Ok((x.cast::<f32>() - self.norm.input_mean).component_div(&self.norm.input_std))
    }

    /// Layer-0 input projection `W_ih0 x_n + b_ih0 + b_hh0` of one normalised sample.
    #[inline]
    pub fn project_input(&self, x_n: &SVector<f32, INPUT_SIZE>) -> SVector<f32, GATES> {
        self.weights.w_ih0 * x_n + self.weights.b0
    }

    /// Both layers' first step from the zero state for one pre-projected sample (no
    /// recurrent product: `W_hh · 0 = 0`). Every window starting at this sample starts
    /// from this state, so the live source computes it once, when the sample arrives.
    #[inline]
    fn first_step(&self, pre0: &SVector<f32, GATES>) -> FirstStep {
        let w = &self.weights;
        let (mut h0, mut c0) = (SVector::zeros(), SVector::zeros());
        activate(pre0, &mut h0, &mut c0);
        let pre1 = w.w_ih1 * h0 + w.b1;
        let (mut h1, mut c1) = (SVector::zeros(), SVector::zeros());
        activate(&pre1, &mut h1, &mut c1);
        FirstStep { h0, c0, h1, c1 }
    }

    /// Continues from the window's first step over the remaining pre-projected samples
    /// (oldest first) and returns the normalised output of the last step.
    #[inline]
    fn run_from<'a>(
        &self,
        first: &FirstStep,
        rest: impl Iterator<Item = &'a SVector<f32, GATES>>,
    ) -> SVector<f32, OUTPUT_SIZE> {
        let w = &self.weights;
        let FirstStep {
            mut h0,
            mut c0,
            mut h1,
            mut c1,
        } = *first;
        for p in rest {
            cell(p, &w.w_hh0, &mut h0, &mut c0);
            let pre1 = w.w_ih1 * h0 + w.b1;
            cell(&pre1, &w.w_hh1, &mut h1, &mut c1);
        }
        w.fc_w * h1 + w.fc_b
    }

    /// Runs the network from a zero state over pre-projected layer-0 inputs (oldest first)
    /// and returns the normalised output of the last step (zeros for no input).
    fn run_projected(&self, pre0: &[SVector<f32, GATES>]) -> SVector<f32, OUTPUT_SIZE> {
        match pre0.split_first() {
            Some((first, rest)) => self.run_from(&self.first_step(first), rest.iter()),
            None => self.weights.fc_b,
        }
    }

    /// Network output (normalised units) for a sequence of normalised inputs, oldest first,
    /// from a zero initial state: PyTorch's `fc(lstm(x)[0][:, -1])`.
    pub fn forward_normalised(
        &self,
        seq: &[SVector<f32, INPUT_SIZE>],
    ) -> SVector<f32, OUTPUT_SIZE> {
        let pre: Vec<_> = seq.iter().map(|x| self.project_input(x)).collect();
        self.run_projected(&pre)
    }

    /// De-normalised output `y_n · std + mean` [m/s].
    pub fn denormalise_output(&self, y_n: &SVector<f32, OUTPUT_SIZE>) -> Vector3<f64> {
        (y_n.component_mul(&self.norm.output_std) + self.norm.output_mean).cast::<f64>()
    }

    /// v_air_b [m/s] for a window of raw features (oldest first).
    pub fn predict(&self, seq: &[SVector<f64, INPUT_SIZE>]) -> Result<Vector3<f64>, LstmError> {
        let xs = seq
            .iter()
            .map(|x| self.normalise_input(x))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(self.denormalise_output(&self.forward_normalised(&xs)))
    }
}

/// Both layers' (h, c) after one step from the zero state.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct FirstStep {
    h0: SVector<f32, HIDDEN_SIZE>,
    c0: SVector<f32, HIDDEN_SIZE>,
    h1: SVector<f32, HIDDEN_SIZE>,
    c1: SVector<f32, HIDDEN_SIZE>,
}

/// Live LSTM airflow source: keeps the last `seq_len` samples (as layer-0 projections) and
/// evaluates the window from a zero state at every step (see the module docs). No heap
/// allocation per step.
#[derive(Debug, Clone)]
pub struct LstmAirflow {
    model: LstmModel,
    ring: [SVector<f32, GATES>; MAX_SEQ_LEN],
    /// Both layers' state after each sample's first step from zero ([`LstmModel::first_step`]).
    first: [FirstStep; MAX_SEQ_LEN],
    head: usize,
    len: usize,
}

impl LstmAirflow {
    /// A source with an empty window.
    pub fn new(model: LstmModel) -> Self {
        LstmAirflow {
            model,
            ring: [SVector::zeros(); MAX_SEQ_LEN],
            first: [FirstStep::default(); MAX_SEQ_LEN],
            head: 0,
            len: 0,
        }
    }

    /// The model.
    pub fn model(&self) -> &LstmModel {
        &self.model
    }

    /// Empties the window (after a gap in the inputs: the next `seq_len − 1` steps give no
    /// output, like the start of a recording).
    pub fn reset(&mut self) {
        self.len = 0;
        self.head = 0;
    }

    /// Samples in the window.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the window is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Adds one 50 Hz feature sample (see [`features`]) and, once the window is full,
    /// returns the airflow measurement `v_air_b` with the model's σ. A non-finite feature
    /// is an error and empties the window.
    pub fn push(
        &mut self,
        x: &SVector<f64, INPUT_SIZE>,
    ) -> Result<Option<AirflowMeasurement>, LstmError> {
        let x_n = match self.model.normalise_input(x) {
            Ok(v) => v,
            Err(e) => {
                self.reset();
                return Err(e);
            }
        };
        let n = self.model.seq_len;
        let pre0 = self.model.project_input(&x_n);
        self.first[self.head] = self.model.first_step(&pre0);
        self.ring[self.head] = pre0;
        self.head = (self.head + 1) % n;
        self.len = (self.len + 1).min(n);
        if self.len < n {
            return Ok(None);
        }
        // Oldest sample sits at `head` once the ring is full.
        let oldest = self.head;
        let (newer, older) = self.ring[..n].split_at(oldest);
        let y_n = self
            .model
            .run_from(&self.first[oldest], older[1..].iter().chain(newer.iter()));
        Ok(Some(AirflowMeasurement {
            v_air_b: self.model.denormalise_output(&y_n),
            sigma: Some(self.model.sigma_v_air_b),
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn branch_free_exp_sigmoid_and_tanh_match_the_library() {
        let (mut worst_exp, mut worst_sig, mut worst_tanh) = (0.0f64, 0.0f64, 0.0f64);
        let mut x = -87.0f32;
        while x <= 87.0 {
            let want = f64::from(x).exp();
            let got = f64::from(exp_f32(x));
            worst_exp = worst_exp.max(((got - want) / want).abs());
            let s = 1.0 / (1.0 + (-f64::from(x)).exp());
            worst_sig = worst_sig.max((f64::from(sigmoid(x)) - s).abs());
            let t = f64::from(x).tanh();
            worst_tanh = worst_tanh.max((f64::from(2.0 * sigmoid(2.0 * x) - 1.0) - t).abs());
            x += 0.00731;
        }
        // f32 itself resolves 6e-8 relative; the library's expf is within ~1 ulp.
        assert!(worst_exp < 3e-7, "exp relative error {worst_exp:e}");
        assert!(worst_sig < 2e-7, "sigmoid error {worst_sig:e}");
        assert!(worst_tanh < 3e-7, "tanh error {worst_tanh:e}");
        // Saturation beyond the clamp, no NaN or infinity.
        for v in [-1e30f32, -200.0, 200.0, 1e30] {
            let s = sigmoid(v);
            assert!(s.is_finite() && (0.0..=1.0).contains(&s), "{v}: {s}");
        }
        assert_eq!(sigmoid(200.0), 1.0);
        assert!(sigmoid(-200.0) < 1e-37);
    }
}
