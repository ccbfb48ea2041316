//! DAIML (Neural-Fly's domain-adversarially invariant meta-learning), as published
//! (O'Connell et al., Science Robotics 2022; facts in docs/learn.md), on candle's CPU autograd.
//!
//! Per epoch, for each training condition in shuffled order:
//! 1. a K-shot batch of the condition's adaptation split; a = (ΦᵀΦ)⁻¹ΦᵀY by least squares,
//!    with the gradient through the solve; ‖a‖_F clipped to `a_max`;
//! 2. a batch of its training split; loss = MSE(φ(x)ᵀa, y) − α·CE(h(φ(x)), condition);
//!    one Adam step on φ;
//! 3. with probability `disc_prob`, one Adam step on the discriminator h on the same CE;
//! 4. every weight matrix of φ whose largest singular value exceeds `spectral_max` is scaled
//!    back to it (biases untouched).
//!
//! Early stopping keeps the φ with the lowest validation MSE (a fitted per validation
//! condition by least squares, the acceptance metric).
//!
//! The gradient through the solve: with C = (ΦᵀΦ)⁻¹ and a* = CΦᵀY held constant, the
//! surrogate a = a* + C·Φᵀ(Y − Φa*) has the value a* (its second term is the normal
//! equations' residual, zero) and exactly the derivative of (ΦᵀΦ)⁻¹ΦᵀY:
//! d a = C(dΦᵀ(Y − Φa*) − ΦᵀdΦ·a*). So the h × h inverse is taken in nalgebra (candle has no
//! linear solve) and autograd differentiates the rest; `tests/learn_train.rs` checks the
//! gradient against finite differences of the explicit solve.

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use nalgebra::DMatrix;

use super::evaluate::least_squares;
use super::weights::DenseLayer;
use crate::sim::rng::Rng;

#[derive(Debug, thiserror::Error)]
pub enum DaimlError {
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
    #[error("training needs at least 2 conditions (the discriminator tells them apart), got {0}")]
    TooFewConditions(usize),
    #[error(
        "condition {name}: {rows} rows, need at least {need} (K-shot {k} plus a training batch)"
    )]
    TooFewRows {
        name: String,
        rows: usize,
        need: usize,
        k: usize,
    },
    #[error("training went non-finite at epoch {0} (lower the learning rate)")]
    NonFinite(usize),
    #[error("hyperparameter `{field}`: {message}")]
    Config {
        field: &'static str,
        message: String,
    },
}

/// DAIML's hyperparameters; the defaults are the published ones.
#[derive(Clone, Debug, PartialEq)]
pub struct DaimlConfig {
    /// Basis functions including the appended constant (the last layer has h − 1 outputs).
    pub h: usize,
    pub hidden: Vec<usize>,
    pub disc_hidden: usize,
    pub k_shot: usize,
    pub batch: usize,
    /// Weight α of the adversarial term.
    pub alpha: f64,
    pub lr_phi: f64,
    pub lr_disc: f64,
    pub disc_prob: f64,
    pub a_max: f64,
    pub spectral_max: f64,
    pub epochs: usize,
    /// Validation every this many epochs.
    pub eval_every: usize,
    /// Stop when the validation MSE has not improved for this many epochs.
    pub patience: usize,
    /// Fraction of each condition used to fit a (the rest trains φ).
    pub adapt_fraction: f64,
    pub seed: u64,
}

impl Default for DaimlConfig {
    fn default() -> Self {
        DaimlConfig {
            h: 3,
            hidden: vec![50, 60, 50],
            disc_hidden: 20,
            k_shot: 32,
            batch: 256,
            alpha: 0.01,
            lr_phi: 5e-4,
            lr_disc: 5e-4,
            disc_prob: 0.5,
            a_max: 10.0,
            spectral_max: 2.0,
            epochs: 1000,
            eval_every: 10,
            patience: 300,
            adapt_fraction: 1.0 / 3.0,
            seed: 1,
        }
    }
}

impl DaimlConfig {
    pub fn validate(&self) -> Result<(), DaimlError> {
        let bad = |field, message: &str| {
            Err(DaimlError::Config {
                field,
                message: message.into(),
            })
        };
        if !(2..=crate::estimate::neural_fly::MAX_H).contains(&self.h) {
            return bad(
                "h",
                &format!("expected 2..={}", crate::estimate::neural_fly::MAX_H),
            );
        }
        if self.hidden.contains(&0) || self.disc_hidden == 0 {
            return bad("hidden", "every layer needs at least one unit");
        }
        if self.k_shot < self.h || self.batch == 0 {
            return bad(
                "k_shot",
                "K must be at least h (a needs h equations) and batch > 0",
            );
        }
        for (field, v) in [
            ("alpha", self.alpha),
            ("lr_phi", self.lr_phi),
            ("lr_disc", self.lr_disc),
            ("a_max", self.a_max),
            ("spectral_max", self.spectral_max),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, &format!("expected a finite value ≥ 0, got {v}"));
            }
        }
        if !(self.adapt_fraction > 0.0 && self.adapt_fraction < 1.0) {
            return bad("adapt_fraction", "expected a value in (0, 1)");
        }
        if self.epochs == 0 || self.eval_every == 0 {
            return bad("epochs", "expected epochs and eval_every > 0");
        }
        Ok(())
    }
}

/// A condition ready for training: normalised inputs and labels in the output frame.
pub struct TrainSet {
    pub name: String,
    /// Row-major, rows × input width, already normalised.
    pub x: Vec<f64>,
    /// Row-major, rows × 3.
    pub y: Vec<f64>,
}

impl TrainSet {
    fn rows(&self) -> usize {
        self.y.len() / 3
    }
}

/// One epoch's numbers (loss curves).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpochLog {
    pub epoch: usize,
    /// Mean over the epoch's steps of the batch MSE, N².
    pub train_mse: f64,
    /// Mean cross-entropy of the discriminator (ln C is chance).
    pub disc_ce: f64,
    /// Validation MSE (a fitted per validation condition), on evaluation epochs.
    pub val_mse: Option<f64>,
}

pub struct Trained {
    pub layers: Vec<DenseLayer>,
    pub best_epoch: usize,
    pub best_val_mse: f64,
    pub log: Vec<EpochLog>,
    pub stopped_early: bool,
}

struct Mlp {
    weights: Vec<Var>,
    biases: Vec<Var>,
}

impl Mlp {
    /// PyTorch's default init for a Linear layer (U(±1/√fan_in) for weight and bias), seeded.
    fn new(dims: &[usize], rng: &mut Rng, dev: &Device) -> Result<Self, DaimlError> {
        let mut weights = Vec::new();
        let mut biases = Vec::new();
        for w in dims.windows(2) {
            let (i, o) = (w[0], w[1]);
            let bound = 1.0 / (i as f64).sqrt();
            let mut u = |n: usize| -> Vec<f64> {
                (0..n)
                    .map(|_| (rng.uniform() * 2.0 - 1.0) * bound)
                    .collect()
            };
            weights.push(Var::from_vec(u(o * i), (o, i), dev)?);
            biases.push(Var::from_vec(u(o), o, dev)?);
        }
        Ok(Mlp { weights, biases })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor, DaimlError> {
        let mut z = x.clone();
        let last = self.weights.len() - 1;
        for (k, (w, b)) in self.weights.iter().zip(&self.biases).enumerate() {
            z = z
                .matmul(&w.as_tensor().t()?)?
                .broadcast_add(b.as_tensor())?;
            if k < last {
                z = z.relu()?;
            }
        }
        Ok(z)
    }

    fn vars(&self) -> Vec<Var> {
        self.weights.iter().chain(&self.biases).cloned().collect()
    }

    fn snapshot(&self) -> Result<Vec<DenseLayer>, DaimlError> {
        let mut out = Vec::new();
        for (w, b) in self.weights.iter().zip(&self.biases) {
            let (o, i) = w.as_tensor().dims2()?;
            out.push(DenseLayer {
                inputs: i,
                outputs: o,
                weight: w.as_tensor().flatten_all()?.to_vec1::<f64>()?,
                bias: b.as_tensor().to_vec1::<f64>()?,
            });
        }
        Ok(out)
    }

    /// Scales every weight matrix whose spectral norm exceeds `max` back to `max`.
    fn bound_spectral_norm(&self, max: f64) -> Result<(), DaimlError> {
        for w in &self.weights {
            let (o, i) = w.as_tensor().dims2()?;
            let data = w.as_tensor().flatten_all()?.to_vec1::<f64>()?;
            let m = DMatrix::from_row_slice(o, i, &data);
            let sigma = m.singular_values().max();
            if sigma > max {
                w.set(&w.as_tensor().affine(max / sigma, 0.0)?)?;
            }
        }
        Ok(())
    }
}

/// φ(x) with the constant appended: rows × h.
fn phi_with_one(mlp: &Mlp, x: &Tensor) -> Result<Tensor, DaimlError> {
    let f = mlp.forward(x)?;
    let ones = Tensor::ones((f.dim(0)?, 1), DType::F64, f.device())?;
    Ok(Tensor::cat(&[&f, &ones], 1)?)
}

/// a = (ΦᵀΦ)⁻¹ΦᵀY with the gradient through the solve (module docs), then ‖a‖_F ≤ a_max.
pub fn solve_a(phi: &Tensor, y: &Tensor, a_max: f64) -> Result<Tensor, candle_core::Error> {
    let h = phi.dim(1)?;
    let g = phi.t()?.matmul(phi)?;
    let gv = g.flatten_all()?.to_vec1::<f64>()?;
    let mut gm = DMatrix::from_row_slice(h, h, &gv);
    let scale = (gm.trace() / h as f64).max(1e-12);
    for i in 0..h {
        gm[(i, i)] += 1e-9 * scale;
    }
    let c = gm
        .clone()
        .try_inverse()
        .or_else(|| gm.pseudo_inverse(1e-12).ok())
        .unwrap_or_else(|| DMatrix::zeros(h, h));
    let c: Vec<f64> = c.transpose().as_slice().to_vec(); // row-major
    let c = Tensor::from_vec(c, (h, h), phi.device())?;
    let a_star = c.matmul(&phi.t()?.matmul(y)?)?.detach();
    let resid = (y - phi.matmul(&a_star)?)?;
    let a = (&a_star + c.matmul(&phi.t()?.matmul(&resid)?)?)?;
    let norm = a.sqr()?.sum_all()?.sqrt()?;
    if norm.to_scalar::<f64>()? > a_max {
        a.broadcast_mul(&norm.recip()?.affine(a_max, 0.0)?)
    } else {
        Ok(a)
    }
}

fn shuffle(v: &mut [u32], rng: &mut Rng) {
    for i in (1..v.len()).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        v.swap(i, j);
    }
}

fn draw(pool: &[u32], n: usize, rng: &mut Rng) -> Vec<u32> {
    (0..n)
        .map(|_| pool[(rng.next_u64() % pool.len() as u64) as usize])
        .collect()
}

struct Prepared {
    x: Tensor,
    y: Tensor,
    train_idx: Vec<u32>,
    adapt_idx: Vec<u32>,
}

/// Validation MSE of φ on each set: a fitted by least squares on the whole set.
fn validation_mse(mlp: &Mlp, sets: &[(Tensor, DMatrix<f64>)]) -> Result<f64, DaimlError> {
    let mut sum = 0.0;
    for (x, y) in sets {
        let phi = phi_with_one(mlp, x)?;
        let (r, h) = phi.dims2()?;
        let m = DMatrix::from_row_slice(r, h, &phi.flatten_all()?.to_vec1::<f64>()?);
        sum += least_squares(&m, y).1;
    }
    Ok(sum / sets.len().max(1) as f64)
}

/// Trains φ on `train`, stopping early on `validation`. `progress(epoch, log)` is called once
/// per epoch.
pub fn train(
    train: &[TrainSet],
    validation: &[TrainSet],
    input_width: usize,
    cfg: &DaimlConfig,
    mut progress: impl FnMut(&EpochLog),
) -> Result<Trained, DaimlError> {
    cfg.validate()?;
    if train.len() < 2 {
        return Err(DaimlError::TooFewConditions(train.len()));
    }
    let dev = Device::Cpu;
    let mut rng = Rng::new(cfg.seed);
    let mut prepared = Vec::new();
    for s in train {
        let n = s.rows();
        let need = (cfg.k_shot as f64 / cfg.adapt_fraction).ceil() as usize + 2;
        if n < need {
            return Err(DaimlError::TooFewRows {
                name: s.name.clone(),
                rows: n,
                need,
                k: cfg.k_shot,
            });
        }
        let mut idx: Vec<u32> = (0..n as u32).collect();
        shuffle(&mut idx, &mut rng);
        let n_adapt = ((n as f64) * cfg.adapt_fraction).round() as usize;
        prepared.push(Prepared {
            x: Tensor::from_vec(s.x.clone(), (n, input_width), &dev)?,
            y: Tensor::from_vec(s.y.clone(), (n, 3), &dev)?,
            adapt_idx: idx[..n_adapt].to_vec(),
            train_idx: idx[n_adapt..].to_vec(),
        });
    }
    let val_sets: Vec<(Tensor, DMatrix<f64>)> = validation
        .iter()
        .map(|s| {
            let n = s.rows();
            Ok((
                Tensor::from_vec(s.x.clone(), (n, input_width), &dev)?,
                DMatrix::from_row_slice(n, 3, &s.y),
            ))
        })
        .collect::<Result<_, DaimlError>>()?;

    let mut dims = vec![input_width];
    dims.extend(&cfg.hidden);
    dims.push(cfg.h - 1);
    let phi = Mlp::new(&dims, &mut rng, &dev)?;
    phi.bound_spectral_norm(cfg.spectral_max)?;
    let classes = train.len();
    let disc = Mlp::new(&[cfg.h, cfg.disc_hidden, classes], &mut rng, &dev)?;
    let adam = |lr| ParamsAdamW {
        lr,
        weight_decay: 0.0,
        ..ParamsAdamW::default()
    };
    let mut opt_phi = AdamW::new(phi.vars(), adam(cfg.lr_phi))?;
    let mut opt_disc = AdamW::new(disc.vars(), adam(cfg.lr_disc))?;

    let mut best = (f64::INFINITY, 0usize, phi.snapshot()?);
    let mut log = Vec::new();
    let mut order: Vec<u32> = (0..classes as u32).collect();
    let mut stopped_early = false;
    for epoch in 1..=cfg.epochs {
        shuffle(&mut order, &mut rng);
        let (mut mse_sum, mut ce_sum) = (0.0, 0.0);
        for &c in &order {
            let p = &prepared[c as usize];
            // 1. K-shot least-squares fit of a, differentiable.
            let k_idx =
                Tensor::from_vec(draw(&p.adapt_idx, cfg.k_shot, &mut rng), cfg.k_shot, &dev)?;
            let phi_k = phi_with_one(&phi, &p.x.index_select(&k_idx, 0)?)?;
            let a = solve_a(&phi_k, &p.y.index_select(&k_idx, 0)?, cfg.a_max)?;
            // 2. Prediction loss minus α·(discriminator cross-entropy); a step on φ.
            let b_idx = Tensor::from_vec(draw(&p.train_idx, cfg.batch, &mut rng), cfg.batch, &dev)?;
            let phi_b = phi_with_one(&phi, &p.x.index_select(&b_idx, 0)?)?;
            let y_b = p.y.index_select(&b_idx, 0)?;
            let mse = (phi_b.matmul(&a)? - &y_b)?.sqr()?.mean_all()?;
            let target = Tensor::from_vec(vec![c; cfg.batch], cfg.batch, &dev)?;
            let ce = candle_nn::loss::cross_entropy(&disc.forward(&phi_b)?, &target)?;
            let loss = (&mse - ce.affine(cfg.alpha, 0.0)?)?;
            opt_phi.backward_step(&loss)?;
            // 3. Sometimes a step on the discriminator, φ held.
            if rng.uniform() < cfg.disc_prob {
                let ce_d =
                    candle_nn::loss::cross_entropy(&disc.forward(&phi_b.detach())?, &target)?;
                opt_disc.backward_step(&ce_d)?;
            }
            // 4. Spectral-norm bound per layer.
            phi.bound_spectral_norm(cfg.spectral_max)?;
            mse_sum += mse.to_scalar::<f64>()?;
            ce_sum += ce.to_scalar::<f64>()?;
        }
        let n = classes as f64;
        let mut entry = EpochLog {
            epoch,
            train_mse: mse_sum / n,
            disc_ce: ce_sum / n,
            val_mse: None,
        };
        if !entry.train_mse.is_finite() {
            return Err(DaimlError::NonFinite(epoch));
        }
        if epoch % cfg.eval_every == 0 || epoch == cfg.epochs {
            let v = if val_sets.is_empty() {
                entry.train_mse
            } else {
                validation_mse(&phi, &val_sets)?
            };
            entry.val_mse = Some(v);
            if v < best.0 {
                best = (v, epoch, phi.snapshot()?);
            } else if epoch - best.1 >= cfg.patience {
                log.push(entry);
                progress(&entry);
                stopped_early = true;
                break;
            }
        }
        log.push(entry);
        progress(&entry);
    }
    Ok(Trained {
        layers: best.2,
        best_epoch: best.1,
        best_val_mse: best.0,
        log,
        stopped_early,
    })
}
