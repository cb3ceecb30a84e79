//! Learned dynamics: the backwards model B = B_A * B_S and the forwards model.
//!
//! * B_A = p(a | s'): a [`ProbabilisticNet`] from the next state to the action.
//! * B_S = p(s | a, s'): a [`ProbabilisticNet`] from `[s', a]` to the delta `s - s'`.
//! * Forwards: p(s' | s, a) from `[s, a]` to the delta `s' - s`.
//!
//! Action means are clamped to [-1, 1] and state means to the env's observation bounds (the
//! delta is clamped so that `s' + delta` lies inside them), in sampling and in the holdout
//! error, and in the training loss too unless `clamp_in_training` is off. A clamped mean
//! passes no gradient: a net whose raw mean overshoots the bound where the target lies inside
//! it gets no signal to come back.
//! Training ([`fit_to_convergence`]) draws a fresh 80/20 holdout split each call and stops
//! when the holdout MSE has improved by at most `improvement_threshold` (relative) for more
//! than `patience` passes over the training part.

use funnel_core::seed::Rng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};
use tch::nn;
use tch::{Device, Kind, Tensor};

use crate::adam::Adam;
use crate::prob::{LogvarBound, ProbabilisticNet};
use crate::random::init_var_store;
use crate::tensor::{rows, scalar};

/// Why a model could not be trained.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("{what} became {value} at gradient step {step}: training diverged")]
    NonFinite {
        what: String,
        value: f64,
        step: usize,
    },
    #[error(
        "cannot train {what} on {n} transitions ({repeat} copies of each): its train/holdout split needs at least {min} rows"
    )]
    TooLittleData {
        what: String,
        n: usize,
        repeat: usize,
        min: usize,
    },
    #[error(transparent)]
    Torch(#[from] tch::TchError),
}

/// Transitions `(s, a, s')` as `[n, d]` tensors.
#[derive(Debug)]
pub struct Transitions {
    pub obs: Tensor,
    pub act: Tensor,
    pub next_obs: Tensor,
}

impl Transitions {
    pub fn len(&self) -> usize {
        self.obs.size()[0] as usize
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// How a dynamics model is trained (methods.md defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelTrainConfig {
    /// Hidden widths of each probabilistic net (4 x 256; the last hidden layer is linear).
    pub hidden: Vec<i64>,
    pub lr: f64,
    pub weight_decay: f64,
    pub batch_size: usize,
    /// Fraction of the data held out each call.
    pub holdout_ratio: f64,
    /// Relative holdout improvement that counts as progress.
    pub improvement_threshold: f64,
    /// Passes without progress tolerated before stopping (stop after more than this many).
    pub patience: usize,
    /// Hard cap on passes per call (a guard; convergence normally stops far earlier).
    pub max_passes: usize,
    /// Copies of every transition in the training data (the reference's
    /// `demonstration.repeat`, 10 on Fetch): a pass takes `repeat` times as many steps, and
    /// the holdout split is drawn over the copies, as the reference drew it from its buffer.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub repeat: usize,
    /// Standardise each net's inputs per column, `(x - mean) / std`, with the mean and std of
    /// the data of the first fit (the demos, which do not change between fits). Off by
    /// default, as in the reference (`use_scaler: false`).
    #[serde(default, skip_serializing_if = "is_false")]
    pub standardize_inputs: bool,
    /// How the nets bound their log-variance: `"soft"` (between the learnable limits, the
    /// default) or `"reference"` (the reference's `min - softplus(lv - min)`, which keeps it
    /// below the lower limit; see [`LogvarBound`]).
    #[serde(default, skip_serializing_if = "LogvarBound::is_soft")]
    pub logvar_bound: LogvarBound,
    /// Clamp the predicted means to the bounds in the training loss too, as the reference
    /// does (default). Off: the loss sees the raw means, so a mean past a bound still gets a
    /// gradient; sampling and the holdout error clamp either way.
    #[serde(default = "yes", skip_serializing_if = "is_true")]
    pub clamp_in_training: bool,
}

fn yes() -> bool {
    true
}

fn is_true(x: &bool) -> bool {
    *x
}

fn is_false(x: &bool) -> bool {
    !*x
}

fn one() -> usize {
    1
}

fn is_one(x: &usize) -> bool {
    *x == 1
}

impl Default for ModelTrainConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256, 256, 256],
            lr: 1e-3,
            weight_decay: 1e-5,
            batch_size: 256,
            holdout_ratio: 0.2,
            improvement_threshold: 1e-3,
            patience: 3,
            max_passes: 500,
            repeat: 1,
            standardize_inputs: false,
            logvar_bound: LogvarBound::Soft,
            clamp_in_training: true,
        }
    }
}

/// What one call of [`fit_to_convergence`] did.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FitLog {
    pub passes: usize,
    pub grad_steps: usize,
    /// Mean training loss of the last pass.
    pub train_loss: f64,
    /// Best holdout MSE reached.
    pub holdout_mse: f64,
}

/// Per-dimension observation bounds used to clamp predicted state means.
#[derive(Debug)]
pub struct StateBounds {
    pub low: Tensor,
    pub high: Tensor,
}

impl StateBounds {
    pub fn new(low: &[f32], high: &[f32]) -> Self {
        Self {
            low: Tensor::from_slice(low).view([1, -1]),
            high: Tensor::from_slice(high).view([1, -1]),
        }
    }

    /// Clamps a predicted delta so that `base + delta` stays inside the bounds.
    pub fn clamp_delta(&self, delta: &Tensor, base: &Tensor) -> Tensor {
        delta.clamp_tensor(Some(&(&self.low - base)), Some(&(&self.high - base)))
    }
}

/// Per-column standardisation of a net's inputs, `(x - mean) / std`; a column whose std is
/// below 1e-6 (a constant one) is only centred.
#[derive(Debug)]
pub struct InputScale {
    pub mean: Tensor,
    pub std: Tensor,
}

impl InputScale {
    /// The mean and std of each column of `x` (`[n, d]`).
    pub fn fit(x: &Tensor) -> Self {
        let x = x.to_kind(Kind::Float);
        let dims = [0i64];
        let mean = x.mean_dim(dims.as_slice(), true, Kind::Float);
        let std = x.std_dim(dims.as_slice(), false, true);
        let std = std.where_self(&std.ge(1e-6), &std.ones_like());
        Self { mean, std }
    }

    pub fn apply(&self, x: &Tensor) -> Tensor {
        (x - &self.mean) / &self.std
    }
}

/// `x`, standardised when a scale has been fitted.
fn scaled(scale: &Option<InputScale>, x: &Tensor) -> Tensor {
    match scale {
        Some(s) => s.apply(x),
        None => x.shallow_clone(),
    }
}

/// Trains with minibatches of `train_loss(idx)` until the holdout MSE stops improving.
///
/// `train_loss` returns the loss on the given rows; `holdout_mse` the MSE on the given rows
/// (of the `n` rows; with `cfg.repeat` copies a row can appear in both parts and in a batch).
/// `opt` is [`Adam`], which keeps no subnormal parameters (they slow every matmul several
/// times over).
pub fn fit_to_convergence(
    n: usize,
    cfg: &ModelTrainConfig,
    rng: &mut Rng,
    opt: &mut Adam,
    what: &str,
    train_loss: impl Fn(&[usize]) -> Tensor,
    holdout_mse: impl Fn(&[usize]) -> f64,
) -> Result<FitLog, ModelError> {
    // the rows of the split are the copies, as in the reference's replay buffer (a Push demo
    // that stops at success is 1 to 4 steps: 5 demos can hold fewer than 10 transitions)
    let min = 10;
    let copies = n * cfg.repeat.max(1);
    if copies < min {
        return Err(ModelError::TooLittleData {
            what: what.into(),
            n,
            repeat: cfg.repeat.max(1),
            min,
        });
    }
    let mut idx: Vec<usize> = (0..copies).map(|i| i % n).collect();
    idx.shuffle(rng);
    let n_hold = ((copies as f64 * cfg.holdout_ratio).round() as usize).clamp(1, copies - 1);
    let (hold, train) = idx.split_at(n_hold);
    let mut train = train.to_vec();
    let mut log = FitLog {
        holdout_mse: f64::INFINITY,
        ..Default::default()
    };
    let mut since = 0;
    let bs = cfg.batch_size.max(1);
    while log.passes < cfg.max_passes {
        train.shuffle(rng);
        let mut total = 0.0;
        let mut batches = 0;
        for chunk in train.chunks(bs) {
            let loss = train_loss(chunk);
            let value = scalar(&loss);
            if !value.is_finite() {
                return Err(ModelError::NonFinite {
                    what: format!("{what} loss"),
                    value,
                    step: log.grad_steps,
                });
            }
            opt.backward_step(&loss);
            total += value;
            batches += 1;
            log.grad_steps += 1;
        }
        log.passes += 1;
        log.train_loss = total / batches.max(1) as f64;
        let mse = tch::no_grad(|| holdout_mse(hold));
        if !mse.is_finite() {
            return Err(ModelError::NonFinite {
                what: format!("{what} holdout mse"),
                value: mse,
                step: log.grad_steps,
            });
        }
        let improvement = if log.holdout_mse.is_finite() {
            (log.holdout_mse - mse) / log.holdout_mse
        } else {
            f64::INFINITY
        };
        if improvement > cfg.improvement_threshold {
            log.holdout_mse = mse;
            since = 0;
        } else {
            since += 1;
            if since > cfg.patience {
                break;
            }
        }
    }
    Ok(log)
}

/// The backwards model B(a, s | s') = B_A(a | s') B_S(s | a, s').
pub struct BackwardModel {
    pub vs: nn::VarStore,
    pub act_net: ProbabilisticNet,
    pub obs_net: ProbabilisticNet,
    /// Input standardisation of B_A (`s'`) and B_S (`[s', a]`), fitted at the first fit when
    /// `standardize_inputs` is on.
    act_in: Option<InputScale>,
    obs_in: Option<InputScale>,
    opt: Adam,
    bounds: StateBounds,
    cfg: ModelTrainConfig,
}

impl BackwardModel {
    /// A fresh model whose weights are drawn from `rng`.
    pub fn new(
        obs_dim: i64,
        act_dim: i64,
        bounds: StateBounds,
        cfg: &ModelTrainConfig,
        rng: &mut Rng,
    ) -> Result<Self, ModelError> {
        let vs = nn::VarStore::new(Device::Cpu);
        let act_net = ProbabilisticNet::with_bound(
            &(vs.root() / "b_a"),
            obs_dim,
            act_dim,
            &cfg.hidden,
            cfg.logvar_bound,
        );
        let obs_net = ProbabilisticNet::with_bound(
            &(vs.root() / "b_s"),
            obs_dim + act_dim,
            obs_dim,
            &cfg.hidden,
            cfg.logvar_bound,
        );
        init_var_store(&vs, rng);
        let opt = Adam::new(&vs, cfg.lr, cfg.weight_decay);
        Ok(Self {
            vs,
            act_net,
            obs_net,
            act_in: None,
            obs_in: None,
            opt,
            bounds,
            cfg: cfg.clone(),
        })
    }

    /// B_A: `(mu, logvar)` of the previous action, mean clamped to [-1, 1].
    pub fn action_dist(&self, next_obs: &Tensor) -> (Tensor, Tensor) {
        let (mu, lv) = self.act_net.forward(&scaled(&self.act_in, next_obs));
        (mu.clamp(-1.0, 1.0), lv)
    }

    /// B_S: `(mu, logvar)` of the delta `s - s'`, mean clamped to the state bounds.
    pub fn state_dist(&self, next_obs: &Tensor, act: &Tensor) -> (Tensor, Tensor) {
        let input = Tensor::cat(&[next_obs, act], 1);
        let (mu, lv) = self.obs_net.forward(&scaled(&self.obs_in, &input));
        (self.bounds.clamp_delta(&mu, next_obs), lv)
    }

    /// Algorithm 1, line 2: trains both nets (one optimizer) to convergence on `data`.
    pub fn fit(&mut self, data: &Transitions, rng: &mut Rng) -> Result<FitLog, ModelError> {
        if self.cfg.standardize_inputs && self.act_in.is_none() {
            self.act_in = Some(InputScale::fit(&data.next_obs));
            self.obs_in = Some(InputScale::fit(&Tensor::cat(
                &[&data.next_obs, &data.act],
                1,
            )));
        }
        let label = &data.obs - &data.next_obs;
        let (act_net, obs_net, bounds) = (&self.act_net, &self.obs_net, &self.bounds);
        let (act_in, obs_in) = (&self.act_in, &self.obs_in);
        let clamp_in_training = self.cfg.clamp_in_training;
        let pieces = |idx: &[usize], clamp: bool| {
            let s_next = rows(&data.next_obs, idx);
            let a = rows(&data.act, idx);
            let d = rows(&label, idx);
            let (amu, alv) = act_net.forward(&scaled(act_in, &s_next));
            let (smu, slv) = obs_net.forward(&scaled(obs_in, &Tensor::cat(&[&s_next, &a], 1)));
            let (amu, smu) = if clamp {
                (amu.clamp(-1.0, 1.0), bounds.clamp_delta(&smu, &s_next))
            } else {
                (amu, smu)
            };
            (amu, alv, a, smu, slv, d)
        };
        fit_to_convergence(
            data.len(),
            &self.cfg,
            rng,
            &mut self.opt,
            "backward model",
            |idx| {
                let (amu, alv, a, smu, slv, d) = pieces(idx, clamp_in_training);
                act_net.loss(&amu, &alv, &a) + obs_net.loss(&smu, &slv, &d)
            },
            |idx| {
                let (amu, _, a, smu, _, d) = pieces(idx, true);
                scalar(
                    &((amu - a).square().mean(Kind::Float) + (smu - d).square().mean(Kind::Float)),
                )
            },
        )
    }
}

/// The forwards model p(s' | s, a), predicting `s' - s` (the BMIL-forwards ablation).
pub struct ForwardModel {
    pub vs: nn::VarStore,
    pub obs_net: ProbabilisticNet,
    /// Input standardisation of `[s, a]`, fitted at the first fit when `standardize_inputs`
    /// is on.
    obs_in: Option<InputScale>,
    opt: Adam,
    bounds: StateBounds,
    cfg: ModelTrainConfig,
}

impl ForwardModel {
    /// A fresh model whose weights are drawn from `rng`.
    pub fn new(
        obs_dim: i64,
        act_dim: i64,
        bounds: StateBounds,
        cfg: &ModelTrainConfig,
        rng: &mut Rng,
    ) -> Result<Self, ModelError> {
        let vs = nn::VarStore::new(Device::Cpu);
        let obs_net = ProbabilisticNet::with_bound(
            &(vs.root() / "f_s"),
            obs_dim + act_dim,
            obs_dim,
            &cfg.hidden,
            cfg.logvar_bound,
        );
        init_var_store(&vs, rng);
        let opt = Adam::new(&vs, cfg.lr, cfg.weight_decay);
        Ok(Self {
            vs,
            obs_net,
            obs_in: None,
            opt,
            bounds,
            cfg: cfg.clone(),
        })
    }

    /// `(mu, logvar)` of the delta `s' - s`, mean clamped to the state bounds.
    pub fn state_dist(&self, obs: &Tensor, act: &Tensor) -> (Tensor, Tensor) {
        let input = Tensor::cat(&[obs, act], 1);
        let (mu, lv) = self.obs_net.forward(&scaled(&self.obs_in, &input));
        (self.bounds.clamp_delta(&mu, obs), lv)
    }

    pub fn fit(&mut self, data: &Transitions, rng: &mut Rng) -> Result<FitLog, ModelError> {
        if self.cfg.standardize_inputs && self.obs_in.is_none() {
            self.obs_in = Some(InputScale::fit(&Tensor::cat(&[&data.obs, &data.act], 1)));
        }
        let label = &data.next_obs - &data.obs;
        let (net, bounds, obs_in) = (&self.obs_net, &self.bounds, &self.obs_in);
        let clamp_in_training = self.cfg.clamp_in_training;
        let pieces = |idx: &[usize], clamp: bool| {
            let s = rows(&data.obs, idx);
            let input = Tensor::cat(&[&s, &rows(&data.act, idx)], 1);
            let (mu, lv) = net.forward(&scaled(obs_in, &input));
            let mu = if clamp {
                bounds.clamp_delta(&mu, &s)
            } else {
                mu
            };
            (mu, lv, rows(&label, idx))
        };
        fit_to_convergence(
            data.len(),
            &self.cfg,
            rng,
            &mut self.opt,
            "forward model",
            |idx| {
                let (mu, lv, d) = pieces(idx, clamp_in_training);
                net.loss(&mu, &lv, &d)
            },
            |idx| {
                let (mu, _, d) = pieces(idx, true);
                scalar(&(mu - d).square().mean(Kind::Float))
            },
        )
    }
}
