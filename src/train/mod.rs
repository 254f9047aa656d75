//! `whiskerd train`: training the LSTM airflow estimator (`sec:learning_based`, the paper's
//! "LSTM training") on recordings, in pure Rust.
//!
//! The paper's recipe, every part settable: 2-layer LSTM (hidden 16) + one linear layer,
//! windows of 5 samples at 50 Hz (loss on the last output, each window from a zero state),
//! MSE loss, Adam with learning rate 1e-4, 400 epochs, seeded PyTorch-style
//! initialisation, minibatches shuffled every epoch. Inputs and outputs are normalised with
//! the training set's mean and standard deviation, stored in the model file. Training and
//! validation data are split by flight. The model kept is the epoch with the lowest
//! validation loss (the last epoch without validation data); its validation residuals
//! give the measurement noise the filter fuses it with (`noise.sigma_v_air_b`, and the
//! per-axis residual variance in the metadata).
//!
//! The network runs in `f64` here ([`net`]); the saved file is the `f32` model the lean
//! inference ([`crate::lstm`]) evaluates. No ML framework is needed: on a 2-core machine a
//! framework's build costs more than this training.

pub mod net;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use nalgebra::{DMatrix, SVector, Vector3};

use crate::config::Config;
use crate::lstm::dataset::{self, DatasetError, FlightSamples};
use crate::lstm::features::FEATURE_NAMES;
use crate::lstm::{LstmError, LstmModel, Normalisation, INPUT_SIZE, MAX_SEQ_LEN, OUTPUT_SIZE};
use net::{Adam, Dims, Params, SplitMix64};

/// Errors of training.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Building the dataset failed.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// Saving the model failed.
    #[error(transparent)]
    Model(#[from] LstmError),
    /// A setting is out of range.
    #[error("{0}")]
    Options(String),
    /// Not enough data for one window.
    #[error("no training window of {seq_len} contiguous samples")]
    NoData {
        /// Window length.
        seq_len: usize,
    },
    /// The loss became NaN or infinite.
    #[error("training diverged at epoch {epoch} (loss {loss})")]
    Diverged {
        /// Epoch.
        epoch: usize,
        /// Loss.
        loss: f64,
    },
}

/// Training settings (defaults: the paper's).
#[derive(Debug, Clone, PartialEq)]
pub struct TrainOptions {
    /// Epochs. Default 400.
    pub epochs: usize,
    /// Adam learning rate. Default 1e-4.
    pub lr: f64,
    /// Window length [samples at 50 Hz]. Default 5.
    pub seq_len: usize,
    /// Minibatch size [windows]. Default 32.
    pub batch_size: usize,
    /// Seed of the initialisation and the shuffling. Default 0.
    pub seed: u64,
}

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions {
            epochs: 400,
            lr: 1e-4,
            seq_len: crate::lstm::DEFAULT_SEQ_LEN,
            batch_size: 32,
            seed: 0,
        }
    }
}

impl TrainOptions {
    fn check(&self) -> Result<(), TrainError> {
        let bad = |m: String| Err(TrainError::Options(m));
        if self.epochs == 0 {
            return bad("epochs must be at least 1".into());
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad(format!("learning rate must be > 0, got {}", self.lr));
        }
        if !(1..=MAX_SEQ_LEN).contains(&self.seq_len) {
            return bad(format!(
                "seq must be 1..={MAX_SEQ_LEN}, got {}",
                self.seq_len
            ));
        }
        if self.batch_size == 0 {
            return bad("batch size must be at least 1".into());
        }
        Ok(())
    }
}

/// One epoch's figures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpochStats {
    /// Epoch (1-based).
    pub epoch: usize,
    /// Mean training loss (normalised units).
    pub train_loss: f64,
    /// Validation loss (normalised units), when there is validation data.
    pub val_loss: Option<f64>,
    /// Validation RMSE per FRD axis [m/s].
    pub val_rmse: Option<[f64; 3]>,
    /// Seconds since training started.
    pub elapsed_s: f64,
}

/// Progress reports during training.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Progress {
    /// A minibatch finished.
    Batch {
        /// Epoch (1-based).
        epoch: usize,
        /// Batches done in this epoch.
        done: usize,
        /// Batches per epoch.
        total: usize,
    },
    /// An epoch finished.
    Epoch(EpochStats),
}

/// Windows of one data split, normalised, ready for batching.
#[derive(Debug, Clone)]
pub struct WindowSet {
    /// Normalised inputs per flight, `INPUT_SIZE` per sample.
    x: Vec<Vec<f64>>,
    /// Normalised labels per flight, `OUTPUT_SIZE` per sample.
    y: Vec<Vec<f64>>,
    /// (flight, index of the window's last sample).
    windows: Vec<(usize, usize)>,
    seq_len: usize,
}

impl WindowSet {
    /// Windows of `seq_len` of `flights`, normalised with `norm`.
    pub fn new(flights: &[FlightSamples], norm: &NormF64, seq_len: usize) -> Self {
        let mut s = WindowSet {
            x: Vec::new(),
            y: Vec::new(),
            windows: Vec::new(),
            seq_len,
        };
        for (fi, f) in flights.iter().enumerate() {
            s.x.push(
                f.x.iter()
                    .flat_map(|x| {
                        (0..INPUT_SIZE).map(|k| (x[k] - norm.in_mean[k]) / norm.in_std[k])
                    })
                    .collect(),
            );
            s.y.push(
                f.y.iter()
                    .flat_map(|y| {
                        (0..OUTPUT_SIZE).map(|k| (y[k] - norm.out_mean[k]) / norm.out_std[k])
                    })
                    .collect(),
            );
            s.windows
                .extend(f.windows(seq_len).into_iter().map(|e| (fi, e)));
        }
        s
    }

    /// Number of windows.
    pub fn len(&self) -> usize {
        self.windows.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.windows.is_empty()
    }

    /// The batch of windows `idx`: one `INPUT_SIZE × B` matrix per step and the
    /// `OUTPUT_SIZE × B` targets.
    pub fn batch(&self, idx: &[usize]) -> (Vec<DMatrix<f64>>, DMatrix<f64>) {
        let b = idx.len();
        let mut xs = vec![DMatrix::zeros(INPUT_SIZE, b); self.seq_len];
        let mut y = DMatrix::zeros(OUTPUT_SIZE, b);
        for (j, &w) in idx.iter().enumerate() {
            let (f, end) = self.windows[w];
            let start = end + 1 - self.seq_len;
            for (t, x) in xs.iter_mut().enumerate() {
                let s = (start + t) * INPUT_SIZE;
                x.column_mut(j)
                    .copy_from_slice(&self.x[f][s..s + INPUT_SIZE]);
            }
            y.column_mut(j)
                .copy_from_slice(&self.y[f][end * OUTPUT_SIZE..(end + 1) * OUTPUT_SIZE]);
        }
        (xs, y)
    }
}

/// Normalisation in `f64` (converted to the model's `f32` [`Normalisation`] when saved).
#[derive(Debug, Clone, PartialEq)]
pub struct NormF64 {
    /// Input means.
    pub in_mean: [f64; INPUT_SIZE],
    /// Input standard deviations (1 for a constant input).
    pub in_std: [f64; INPUT_SIZE],
    /// Output means [m/s].
    pub out_mean: [f64; OUTPUT_SIZE],
    /// Output standard deviations [m/s] (1 for a constant output).
    pub out_std: [f64; OUTPUT_SIZE],
}

impl NormF64 {
    /// Mean and standard deviation of every input and output over the training samples.
    /// The stored values are the `f32` ones, so training and inference normalise alike.
    pub fn from_flights(flights: &[FlightSamples]) -> Self {
        fn stats<const N: usize>(it: impl Iterator<Item = [f64; N]>) -> ([f64; N], [f64; N]) {
            let (mut n, mut s, mut s2) = (0.0, [0.0; N], [0.0; N]);
            for v in it {
                n += 1.0;
                for k in 0..N {
                    s[k] += v[k];
                    s2[k] += v[k] * v[k];
                }
            }
            let mut mean = [0.0; N];
            let mut std = [1.0; N];
            for k in 0..N {
                if n > 0.0 {
                    mean[k] = f64::from((s[k] / n) as f32);
                    let var = (s2[k] / n - (s[k] / n).powi(2)).max(0.0);
                    let sd = var.sqrt();
                    // A constant input carries no information: scale 1 keeps it harmless.
                    std[k] = if sd > 1e-9 { f64::from(sd as f32) } else { 1.0 };
                }
            }
            (mean, std)
        }
        let (in_mean, in_std) = stats(
            flights
                .iter()
                .flat_map(|f| f.x.iter().map(|x| std::array::from_fn(|k| x[k]))),
        );
        let (out_mean, out_std) = stats(
            flights
                .iter()
                .flat_map(|f| f.y.iter().map(|y| std::array::from_fn(|k| y[k]))),
        );
        NormF64 {
            in_mean,
            in_std,
            out_mean,
            out_std,
        }
    }

    /// The model's normalisation.
    pub fn to_model(&self) -> Normalisation {
        let c = |a: &[f64]| a.iter().map(|v| *v as f32).collect::<Vec<_>>();
        Normalisation {
            input_mean: SVector::from_column_slice(&c(&self.in_mean)),
            input_std: SVector::from_column_slice(&c(&self.in_std)),
            output_mean: SVector::from_column_slice(&c(&self.out_mean)),
            output_std: SVector::from_column_slice(&c(&self.out_std)),
        }
    }
}

/// The result of training.
#[derive(Debug, Clone)]
pub struct Trained {
    /// The model to save (best validation epoch).
    pub model: LstmModel,
    /// Per-epoch figures.
    pub history: Vec<EpochStats>,
    /// The epoch kept (1-based).
    pub best_epoch: usize,
    /// Training windows.
    pub train_windows: usize,
    /// Validation windows.
    pub val_windows: usize,
    /// Wall-clock training time [s].
    pub train_time_s: f64,
    /// RMSE per axis of the saved `f32` model on the validation windows (the training
    /// windows without validation data) [m/s].
    pub residual_rmse: [f64; 3],
}

/// Loss and de-normalised squared errors per axis over every window of `set`.
fn evaluate(p: &Params, set: &WindowSet, norm: &NormF64) -> (f64, [f64; 3]) {
    let (mut loss, mut se, mut n) = (0.0, [0.0; 3], 0usize);
    let idx: Vec<usize> = (0..set.len()).collect();
    for chunk in idx.chunks(256) {
        let (xs, y) = set.batch(chunk);
        let (out, _) = net::forward(p, &xs);
        let (l, _) = net::mse(&out, &y);
        loss += l * chunk.len() as f64;
        for j in 0..chunk.len() {
            for k in 0..3 {
                let e = (out[(k, j)] - y[(k, j)]) * norm.out_std[k];
                se[k] += e * e;
            }
        }
        n += chunk.len();
    }
    let n = n.max(1) as f64;
    (loss / n, se.map(|s| (s / n).sqrt()))
}

/// Trains on `train` flights, validating on `val` flights (may be empty).
pub fn train(
    train: &[FlightSamples],
    val: &[FlightSamples],
    opts: &TrainOptions,
    mut progress: impl FnMut(Progress),
) -> Result<Trained, TrainError> {
    opts.check()?;
    let started = Instant::now();
    let norm = NormF64::from_flights(train);
    let tr = WindowSet::new(train, &norm, opts.seq_len);
    let va = WindowSet::new(val, &norm, opts.seq_len);
    if tr.is_empty() {
        return Err(TrainError::NoData {
            seq_len: opts.seq_len,
        });
    }
    let mut p = Params::init(Dims::PAPER, opts.seed);
    let mut adam = Adam::new(&p, opts.lr);
    let mut rng = SplitMix64::new(opts.seed ^ 0x5EED_5EED_5EED_5EED);
    let mut order: Vec<usize> = (0..tr.len()).collect();
    let n_batches = tr.len().div_ceil(opts.batch_size);
    let mut history = Vec::with_capacity(opts.epochs);
    let mut best: Option<(f64, usize, Params)> = None;
    for epoch in 1..=opts.epochs {
        rng.shuffle(&mut order);
        let mut sum = 0.0;
        for (bi, chunk) in order.chunks(opts.batch_size).enumerate() {
            let (xs, y) = tr.batch(chunk);
            let (out, cache) = net::forward(&p, &xs);
            let (loss, d_out) = net::mse(&out, &y);
            if !loss.is_finite() {
                return Err(TrainError::Diverged { epoch, loss });
            }
            let g = net::backward(&p, &cache, &d_out);
            adam.step(&mut p, &g);
            sum += loss * chunk.len() as f64;
            progress(Progress::Batch {
                epoch,
                done: bi + 1,
                total: n_batches,
            });
        }
        let (val_loss, val_rmse) = if va.is_empty() {
            (None, None)
        } else {
            let (l, r) = evaluate(&p, &va, &norm);
            (Some(l), Some(r))
        };
        let stats = EpochStats {
            epoch,
            train_loss: sum / tr.len() as f64,
            val_loss,
            val_rmse,
            elapsed_s: started.elapsed().as_secs_f64(),
        };
        history.push(stats);
        progress(Progress::Epoch(stats));
        let score = val_loss.unwrap_or(f64::NEG_INFINITY);
        if best.as_ref().is_none_or(|b| score <= b.0) {
            best = Some((score, epoch, p.clone()));
        }
    }
    let (_, best_epoch, best_p) = best.expect("at least one epoch");
    let train_time_s = started.elapsed().as_secs_f64();
    // Residuals of the saved f32 model (what the daemon runs) on the validation flights.
    let resid_flights = if va.is_empty() { train } else { val };
    let mut model = best_p
        .to_model(
            norm.to_model(),
            Vector3::repeat(1.0),
            opts.seq_len,
            BTreeMap::new(),
        )
        .expect("the paper's dimensions");
    let residual_rmse = residual_rmse(&model, resid_flights, opts.seq_len);
    model.sigma_v_air_b = Vector3::from(residual_rmse.map(|r| r.max(1e-3)));
    let md = &mut model.metadata;
    md.insert("epochs".into(), opts.epochs.to_string());
    md.insert("lr".into(), opts.lr.to_string());
    md.insert("batch_size".into(), opts.batch_size.to_string());
    md.insert("seed".into(), opts.seed.to_string());
    md.insert("best_epoch".into(), best_epoch.to_string());
    md.insert("train_time_s".into(), format!("{train_time_s:.1}"));
    md.insert("train_windows".into(), tr.len().to_string());
    md.insert("val_windows".into(), va.len().to_string());
    md.insert("inputs".into(), FEATURE_NAMES.join(","));
    md.insert(
        "train_files".into(),
        train
            .iter()
            .map(|f| f.name.as_str())
            .collect::<Vec<_>>()
            .join(","),
    );
    md.insert(
        "val_files".into(),
        val.iter()
            .map(|f| f.name.as_str())
            .collect::<Vec<_>>()
            .join(","),
    );
    md.insert(
        "residual_source".into(),
        if va.is_empty() { "train" } else { "validation" }.into(),
    );
    md.insert(
        RESIDUAL_VAR_KEY.into(),
        residual_rmse
            .iter()
            .map(|r| format!("{:.6e}", r * r))
            .collect::<Vec<_>>()
            .join(","),
    );
    Ok(Trained {
        model,
        history,
        best_epoch,
        train_windows: tr.len(),
        val_windows: va.len(),
        train_time_s,
        residual_rmse,
    })
}

/// Metadata key of the per-axis residual variance [m²/s²] (FRD x, y, z).
pub const RESIDUAL_VAR_KEY: &str = crate::lstm::RESIDUAL_VAR_KEY;

/// RMSE per axis [m/s] of `model` (the lean `f32` inference) over every window of the
/// flights.
pub fn residual_rmse(model: &LstmModel, flights: &[FlightSamples], seq_len: usize) -> [f64; 3] {
    let (mut se, mut n) = ([0.0; 3], 0usize);
    for f in flights {
        for end in f.windows(seq_len) {
            let Ok(v) = model.predict(&f.x[end + 1 - seq_len..=end]) else {
                continue;
            };
            let e = v - f.y[end];
            for k in 0..3 {
                se[k] += e[k] * e[k];
            }
            n += 1;
        }
    }
    let n = n.max(1) as f64;
    se.map(|s| (s / n).sqrt())
}

/// Options of `whiskerd train`.
#[derive(Debug, Clone, Default)]
pub struct TrainCommand {
    /// Training recordings (one flight each).
    pub files: Vec<PathBuf>,
    /// Validation recordings (one flight each).
    pub val: Vec<PathBuf>,
    /// Output model file.
    pub out: PathBuf,
    /// Settings.
    pub opts: TrainOptions,
    /// Show a progress bar over the batches (on a terminal); epoch lines are always logged.
    pub progress_line: bool,
}

/// The `whiskerd train` command: builds the datasets, trains with a progress line on
/// stderr and the validation RMSE per epoch, saves the model, returns a summary.
pub fn command(
    cfg: &Config,
    offsets: &[[f64; 2]],
    c: &TrainCommand,
    log: &mut dyn std::io::Write,
) -> Result<String, TrainError> {
    let train_f = dataset::load_flights(cfg, offsets, &c.files)?;
    let val_f = dataset::load_flights(cfg, offsets, &c.val)?;
    for (role, f) in train_f
        .iter()
        .map(|f| ("train", f))
        .chain(val_f.iter().map(|f| ("val", f)))
    {
        let _ = writeln!(
            log,
            "{role} {}: {} samples ({} s, labels from {}), {} of {} whisker cycles incomplete, {} unlabelled",
            f.name,
            f.len(),
            f.len() as f64 * dataset::SAMPLE_PERIOD_US as f64 * 1e-6,
            f.label,
            f.incomplete,
            f.cycles,
            f.unlabelled
        );
    }
    // On a terminal a bar over every batch; the epoch lines are printed above it.
    let mut bar = c
        .progress_line
        .then(|| crate::progress::Progress::new("training", c.opts.epochs as u64, "batches"));
    let t = train(&train_f, &val_f, &c.opts, |p| match p {
        Progress::Batch { epoch, done, total } => {
            if let Some(b) = bar.as_mut() {
                if epoch == 1 && done == 1 {
                    b.set_total((c.opts.epochs * total) as u64);
                }
                b.set(((epoch - 1) * total + done) as u64);
            }
        }
        Progress::Epoch(s) => {
            let val = match s.val_rmse {
                Some(r) => format!(
                    "val loss {:.4} RMSE x {:.3} y {:.3} z {:.3} m/s",
                    s.val_loss.unwrap_or(f64::NAN),
                    r[0],
                    r[1],
                    r[2]
                ),
                None => "no validation data".into(),
            };
            let line = format!(
                "epoch {:>4}/{}  train loss {:.4}  {val}  [{:.0} s]",
                s.epoch, c.opts.epochs, s.train_loss, s.elapsed_s
            );
            match &bar {
                Some(b) => b.println(&line),
                None => {
                    let _ = writeln!(log, "{line}");
                }
            }
        }
    })?;
    if let Some(b) = bar {
        b.finish();
    }
    t.model.save(&c.out)?;
    let r = t.residual_rmse;
    Ok(format!(
        "trained {} epochs on {} windows ({} validation) in {:.1} s; kept epoch {}\n\
         residual RMSE ({}) x {:.3} y {:.3} z {:.3} m/s (the fusion σ)\nwrote {}\n",
        c.opts.epochs,
        t.train_windows,
        t.val_windows,
        t.train_time_s,
        t.best_epoch,
        t.model
            .metadata
            .get("residual_source")
            .map_or("", String::as_str),
        r[0],
        r[1],
        r[2],
        c.out.display()
    ))
}

#[cfg(test)]
mod tests;
