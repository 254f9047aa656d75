//! The training-side network: a stacked LSTM plus one linear layer in `f64` on dynamic
//! nalgebra matrices, batched (one column per sequence), with the forward pass,
//! backpropagation through time and Adam.
//!
//! Equations (PyTorch's `nn.LSTM`, gate order i, f, g, o, two bias vectors per layer), for
//! layer `l` at step `t` with input `x_t` (the layer below's `h_t`, or the features):
//!
//! ```text
//! z  = W_ih x_t + b_ih + W_hh h_{t−1} + b_hh          (4H rows: i, f, g, o)
//! i = σ(z_i)  f = σ(z_f)  g = tanh(z_g)  o = σ(z_o)
//! c_t = f ⊙ c_{t−1} + i ⊙ g          h_t = o ⊙ tanh(c_t)
//! y  = W_fc h^{top}_T + b_fc                           (the last step only)
//! ```
//!
//! from `h_0 = c_0 = 0`, exactly what the lean inference ([`crate::lstm`]) evaluates in
//! `f32`. The backward pass is the chain rule through these lines, layer by layer from the
//! top (a layer's step `t` feeds the layer above only at step `t`, so the top layer's
//! complete backward pass gives every input gradient the layer below needs).

use nalgebra::{DMatrix, SMatrix, SVector};

use crate::lstm::{
    LstmModel, LstmWeights, Normalisation, GATES, HIDDEN_SIZE, INPUT_SIZE, OUTPUT_SIZE,
};

/// Number of stacked LSTM layers of the training network (as the paper and the inference).
pub const LAYERS: usize = 2;

/// Parameter tensors in PyTorch `state_dict()` order (layer 0 then 1, then `fc`).
pub const PARAM_NAMES: [&str; 4 * LAYERS + 2] = [
    "lstm.weight_ih_l0",
    "lstm.weight_hh_l0",
    "lstm.bias_ih_l0",
    "lstm.bias_hh_l0",
    "lstm.weight_ih_l1",
    "lstm.weight_hh_l1",
    "lstm.bias_ih_l1",
    "lstm.bias_hh_l1",
    "fc.weight",
    "fc.bias",
];

/// Layer sizes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dims {
    /// Input features.
    pub input: usize,
    /// Hidden size H.
    pub hidden: usize,
    /// Outputs.
    pub output: usize,
}

impl Dims {
    /// The deployed architecture (20 → 2×16 → 3).
    pub const PAPER: Dims = Dims {
        input: INPUT_SIZE,
        hidden: HIDDEN_SIZE,
        output: OUTPUT_SIZE,
    };
}

/// A small seeded generator (SplitMix64): reproducible initialisation and shuffling
/// without a dependency.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// Seeded.
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in [0, n).
    pub fn below(&mut self, n: usize) -> usize {
        (((self.next_u64() >> 11) as u128 * n as u128) >> 53) as usize
    }
    /// Fisher–Yates shuffle.
    pub fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            v.swap(i, self.below(i + 1));
        }
    }
}

/// The parameters (or gradients, or Adam moments): one matrix per [`PARAM_NAMES`] entry,
/// biases as column vectors, weights `rows × cols` as PyTorch shapes them.
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    /// Tensors in [`PARAM_NAMES`] order.
    pub t: Vec<DMatrix<f64>>,
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

impl Params {
    /// PyTorch's default initialisation: every LSTM tensor U(−1/√H, 1/√H); `nn.Linear`'s
    /// weight and bias U(−1/√fan_in, 1/√fan_in) with fan_in = H. Seeded.
    pub fn init(d: Dims, seed: u64) -> Self {
        let mut rng = SplitMix64::new(seed);
        let k = 1.0 / (d.hidden as f64).sqrt();
        let mut t = Vec::with_capacity(PARAM_NAMES.len());
        for (r, c) in Self::shapes(d) {
            t.push(DMatrix::from_fn(r, c, |_, _| {
                (2.0 * rng.uniform() - 1.0) * k
            }));
        }
        Params { t }
    }

    /// Shapes in [`PARAM_NAMES`] order.
    pub fn shapes(d: Dims) -> Vec<(usize, usize)> {
        let g = 4 * d.hidden;
        let mut s = Vec::new();
        for l in 0..LAYERS {
            let n_in = if l == 0 { d.input } else { d.hidden };
            s.extend([(g, n_in), (g, d.hidden), (g, 1), (g, 1)]);
        }
        s.extend([(d.output, d.hidden), (d.output, 1)]);
        s
    }

    /// All zeros with the same shapes.
    pub fn zeros_like(&self) -> Self {
        Params {
            t: self
                .t
                .iter()
                .map(|m| DMatrix::zeros(m.nrows(), m.ncols()))
                .collect(),
        }
    }

    /// Sizes.
    pub fn dims(&self) -> Dims {
        Dims {
            input: self.t[0].ncols(),
            hidden: self.t[1].ncols(),
            output: self.t[4 * LAYERS].nrows(),
        }
    }

    /// Number of scalar parameters.
    pub fn len(&self) -> usize {
        self.t.iter().map(|m| m.len()).sum()
    }

    /// Whether there are no parameters.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Scalar `k` in a flat enumeration (tensor by tensor, column-major inside).
    pub fn get(&self, mut k: usize) -> f64 {
        for m in &self.t {
            if k < m.len() {
                return m.as_slice()[k];
            }
            k -= m.len();
        }
        panic!("parameter index out of range")
    }

    /// Sets scalar `k` of the flat enumeration.
    pub fn set(&mut self, mut k: usize, v: f64) {
        for m in &mut self.t {
            if k < m.len() {
                m.as_mut_slice()[k] = v;
                return;
            }
            k -= m.len();
        }
        panic!("parameter index out of range")
    }

    /// The lean inference model for these parameters (the deployed sizes only), with the
    /// normalisation, measurement σ and window length to store with it.
    pub fn to_model(
        &self,
        norm: Normalisation,
        sigma_v_air_b: nalgebra::Vector3<f64>,
        seq_len: usize,
        metadata: std::collections::BTreeMap<String, String>,
    ) -> Option<LstmModel> {
        if self.dims() != Dims::PAPER {
            return None;
        }
        fn m<const R: usize, const C: usize>(d: &DMatrix<f64>) -> SMatrix<f32, R, C> {
            SMatrix::from_iterator(d.iter().map(|v| *v as f32))
        }
        fn b<const R: usize>(a: &DMatrix<f64>, c: &DMatrix<f64>) -> SVector<f32, R> {
            SVector::from_iterator(a.iter().zip(c.iter()).map(|(x, y)| (x + y) as f32))
        }
        let t = &self.t;
        Some(LstmModel {
            weights: LstmWeights {
                w_ih0: m::<GATES, INPUT_SIZE>(&t[0]),
                w_hh0: m::<GATES, HIDDEN_SIZE>(&t[1]),
                b0: b::<GATES>(&t[2], &t[3]),
                w_ih1: m::<GATES, HIDDEN_SIZE>(&t[4]),
                w_hh1: m::<GATES, HIDDEN_SIZE>(&t[5]),
                b1: b::<GATES>(&t[6], &t[7]),
                fc_w: m::<OUTPUT_SIZE, HIDDEN_SIZE>(&t[8]),
                fc_b: SVector::from_iterator(t[9].iter().map(|v| *v as f32)),
            },
            norm,
            sigma_v_air_b,
            seq_len,
            metadata,
        })
    }
}

/// What the forward pass keeps for the backward pass, per layer and step.
#[derive(Debug, Clone)]
pub struct Cache {
    /// `x[l][t]`: layer `l`'s input at step `t` (n_in × B).
    x: Vec<Vec<DMatrix<f64>>>,
    /// Gate activations `[i; f; g; o]` (4H × B).
    gates: Vec<Vec<DMatrix<f64>>>,
    /// Cell states.
    c: Vec<Vec<DMatrix<f64>>>,
    /// `tanh(c)`.
    tanh_c: Vec<Vec<DMatrix<f64>>>,
    /// Hidden states.
    h: Vec<Vec<DMatrix<f64>>>,
}

/// Forward pass over `xs` (one n_in × B matrix per step, oldest first) from a zero state;
/// returns the output of the last step (n_out × B) and the cache.
pub fn forward(p: &Params, xs: &[DMatrix<f64>]) -> (DMatrix<f64>, Cache) {
    let d = p.dims();
    let hsz = d.hidden;
    let batch = xs.first().map_or(0, |x| x.ncols());
    let mut cache = Cache {
        x: Vec::with_capacity(LAYERS),
        gates: Vec::with_capacity(LAYERS),
        c: Vec::with_capacity(LAYERS),
        tanh_c: Vec::with_capacity(LAYERS),
        h: Vec::with_capacity(LAYERS),
    };
    let mut input: Vec<DMatrix<f64>> = xs.to_vec();
    for l in 0..LAYERS {
        let (w_ih, w_hh) = (&p.t[4 * l], &p.t[4 * l + 1]);
        let bias = &p.t[4 * l + 2] + &p.t[4 * l + 3];
        let mut h = DMatrix::<f64>::zeros(hsz, batch);
        let mut c = DMatrix::<f64>::zeros(hsz, batch);
        let (mut gs, mut cs, mut tcs, mut hs) = (vec![], vec![], vec![], vec![]);
        for x in &input {
            let mut z = w_ih * x + w_hh * &h;
            for mut col in z.column_iter_mut() {
                col += bias.column(0);
            }
            let mut g = z;
            for j in 0..batch {
                for k in 0..4 * hsz {
                    let v = g[(k, j)];
                    g[(k, j)] = if (2 * hsz..3 * hsz).contains(&k) {
                        v.tanh()
                    } else {
                        sigmoid(v)
                    };
                }
            }
            let mut c_new = DMatrix::<f64>::zeros(hsz, batch);
            let mut tc = DMatrix::<f64>::zeros(hsz, batch);
            let mut h_new = DMatrix::<f64>::zeros(hsz, batch);
            for j in 0..batch {
                for k in 0..hsz {
                    let (i, f, gg, o) = (
                        g[(k, j)],
                        g[(hsz + k, j)],
                        g[(2 * hsz + k, j)],
                        g[(3 * hsz + k, j)],
                    );
                    let cv = f * c[(k, j)] + i * gg;
                    c_new[(k, j)] = cv;
                    tc[(k, j)] = cv.tanh();
                    h_new[(k, j)] = o * tc[(k, j)];
                }
            }
            c = c_new.clone();
            h = h_new.clone();
            gs.push(g);
            cs.push(c_new);
            tcs.push(tc);
            hs.push(h_new);
        }
        cache.x.push(std::mem::take(&mut input));
        input = hs.clone();
        cache.gates.push(gs);
        cache.c.push(cs);
        cache.tanh_c.push(tcs);
        cache.h.push(hs);
    }
    let last = input
        .last()
        .cloned()
        .unwrap_or_else(|| DMatrix::zeros(hsz, batch));
    let mut y = &p.t[4 * LAYERS] * last;
    for mut col in y.column_iter_mut() {
        col += p.t[4 * LAYERS + 1].column(0);
    }
    (y, cache)
}

/// Gradients of a scalar loss with respect to every parameter, given the loss gradient
/// `d_y` with respect to the output (n_out × B) of [`forward`].
pub fn backward(p: &Params, cache: &Cache, d_y: &DMatrix<f64>) -> Params {
    let d = p.dims();
    let hsz = d.hidden;
    let batch = d_y.ncols();
    let steps = cache.h[0].len();
    let mut grad = p.zeros_like();
    let top_h = &cache.h[LAYERS - 1][steps - 1];
    grad.t[4 * LAYERS] = d_y * top_h.transpose();
    grad.t[4 * LAYERS + 1] = DMatrix::from_iterator(d.output, 1, d_y.row_iter().map(|r| r.sum()));
    // dL/dh of the top layer per step: only the last step feeds the output.
    let mut dh_above: Vec<DMatrix<f64>> = vec![DMatrix::zeros(hsz, batch); steps];
    dh_above[steps - 1] = p.t[4 * LAYERS].transpose() * d_y;
    for l in (0..LAYERS).rev() {
        let (w_ih, w_hh) = (&p.t[4 * l], &p.t[4 * l + 1]);
        let mut dh_next = DMatrix::<f64>::zeros(hsz, batch);
        let mut dc_next = DMatrix::<f64>::zeros(hsz, batch);
        let mut dx: Vec<DMatrix<f64>> = vec![DMatrix::zeros(0, 0); steps];
        let mut dw_ih = DMatrix::<f64>::zeros(w_ih.nrows(), w_ih.ncols());
        let mut dw_hh = DMatrix::<f64>::zeros(w_hh.nrows(), w_hh.ncols());
        let mut db = DMatrix::<f64>::zeros(4 * hsz, 1);
        for t in (0..steps).rev() {
            let g = &cache.gates[l][t];
            let tc = &cache.tanh_c[l][t];
            let mut dz = DMatrix::<f64>::zeros(4 * hsz, batch);
            for j in 0..batch {
                for k in 0..hsz {
                    let (i, f, gg, o) = (
                        g[(k, j)],
                        g[(hsz + k, j)],
                        g[(2 * hsz + k, j)],
                        g[(3 * hsz + k, j)],
                    );
                    let c_prev = if t > 0 {
                        cache.c[l][t - 1][(k, j)]
                    } else {
                        0.0
                    };
                    let dh = dh_above[t][(k, j)] + dh_next[(k, j)];
                    let th = tc[(k, j)];
                    let d_o = dh * th;
                    let dc = dh * o * (1.0 - th * th) + dc_next[(k, j)];
                    dc_next[(k, j)] = dc * f;
                    dz[(k, j)] = dc * gg * i * (1.0 - i);
                    dz[(hsz + k, j)] = dc * c_prev * f * (1.0 - f);
                    dz[(2 * hsz + k, j)] = dc * i * (1.0 - gg * gg);
                    dz[(3 * hsz + k, j)] = d_o * o * (1.0 - o);
                }
            }
            dw_ih += &dz * cache.x[l][t].transpose();
            if t > 0 {
                dw_hh += &dz * cache.h[l][t - 1].transpose();
            }
            for (k, row) in dz.row_iter().enumerate() {
                db[k] += row.sum();
            }
            dx[t] = w_ih.transpose() * &dz;
            dh_next = w_hh.transpose() * &dz;
        }
        grad.t[4 * l] = dw_ih;
        grad.t[4 * l + 1] = dw_hh;
        grad.t[4 * l + 2] = db.clone();
        grad.t[4 * l + 3] = db;
        dh_above = dx;
    }
    grad
}

/// Mean squared error `mean((y − target)²)` over every element (PyTorch's `MSELoss`) and
/// its gradient with respect to `y`.
pub fn mse(y: &DMatrix<f64>, target: &DMatrix<f64>) -> (f64, DMatrix<f64>) {
    let e = y - target;
    let n = e.len().max(1) as f64;
    (e.norm_squared() / n, e * (2.0 / n))
}

/// Adam (Kingma & Ba) with PyTorch's defaults β1 0.9, β2 0.999, ε 1e-8, no weight decay.
#[derive(Debug, Clone)]
pub struct Adam {
    /// Learning rate.
    pub lr: f64,
    m: Params,
    v: Params,
    step: i32,
}

impl Adam {
    /// Moments zero.
    pub fn new(p: &Params, lr: f64) -> Self {
        Adam {
            lr,
            m: p.zeros_like(),
            v: p.zeros_like(),
            step: 0,
        }
    }

    /// One update of `p` with gradient `g`.
    pub fn step(&mut self, p: &mut Params, g: &Params) {
        const B1: f64 = 0.9;
        const B2: f64 = 0.999;
        const EPS: f64 = 1e-8;
        self.step += 1;
        let c1 = 1.0 - B1.powi(self.step);
        let c2 = 1.0 - B2.powi(self.step);
        for (((pt, gt), mt), vt) in
            p.t.iter_mut()
                .zip(&g.t)
                .zip(&mut self.m.t)
                .zip(&mut self.v.t)
        {
            for (((w, gr), m), v) in pt
                .iter_mut()
                .zip(gt.iter())
                .zip(mt.iter_mut())
                .zip(vt.iter_mut())
            {
                *m = B1 * *m + (1.0 - B1) * gr;
                *v = B2 * *v + (1.0 - B2) * gr * gr;
                *w -= self.lr * (*m / c1) / ((*v / c2).sqrt() + EPS);
            }
        }
    }
}
