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

pub use funnel_config::ModelTrainConfig;
use funnel_core::seed::Rng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};
use tch::nn;
use tch::{Device, Kind, Tensor};

use crate::adam::Adam;
use crate::prob::ProbabilisticNet;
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

/// What one call of [`fit_to_convergence`] did.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FitLog {
    pub passes: usize,
    pub grad_steps: usize,
    /// Mean training loss of the last pass.
    pub train_loss: f64,
    /// Best holdout MSE reached.
    pub holdout_mse: f64,
    /// Rows of the holdout part (each pass evaluates them once).
    #[serde(default)]
    pub holdout_rows: usize,
    /// Wall-clock seconds of the fit.
    #[serde(default)]
    pub seconds: f64,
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

/// Trains with minibatches of `train_loss(idx)` until the holdout MSE stops improving.
///
/// `train_loss` returns the loss on the given rows; `holdout_mse` the MSE on the given rows
/// (of the `n` rows; with `cfg.repeat` copies a row can appear in both parts and in a batch).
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
    let started = std::time::Instant::now();
    let mut log = FitLog {
        holdout_mse: f64::INFINITY,
        holdout_rows: n_hold,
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
    log.seconds = started.elapsed().as_secs_f64();
    Ok(log)
}

/// The backwards model B(a, s | s') = B_A(a | s') B_S(s | a, s').
pub struct BackwardModel {
    pub vs: nn::VarStore,
    pub act_net: ProbabilisticNet,
    pub obs_net: ProbabilisticNet,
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
            opt,
            bounds,
            cfg: cfg.clone(),
        })
    }

    /// B_A: `(mu, logvar)` of the previous action, mean clamped to [-1, 1].
    pub fn action_dist(&self, next_obs: &Tensor) -> (Tensor, Tensor) {
        let (mu, lv) = self.act_net.forward(next_obs);
        (mu.clamp(-1.0, 1.0), lv)
    }

    /// B_S: `(mu, logvar)` of the delta `s - s'`, mean clamped to the state bounds.
    pub fn state_dist(&self, next_obs: &Tensor, act: &Tensor) -> (Tensor, Tensor) {
        let input = Tensor::cat(&[next_obs, act], 1);
        let (mu, lv) = self.obs_net.forward(&input);
        (self.bounds.clamp_delta(&mu, next_obs), lv)
    }

    /// The parameters and the optimiser that continue this model's training (warm starts
    /// carry both from one fit to the next): what a resumable training state saves.
    pub fn training_state(&mut self) -> (&nn::VarStore, &mut Adam) {
        (&self.vs, &mut self.opt)
    }

    /// Algorithm 1, line 2: trains both nets (one optimizer) to convergence on `data`.
    pub fn fit(&mut self, data: &Transitions, rng: &mut Rng) -> Result<FitLog, ModelError> {
        let label = &data.obs - &data.next_obs;
        let (act_net, obs_net, bounds) = (&self.act_net, &self.obs_net, &self.bounds);
        let clamp_in_training = self.cfg.clamp_in_training;
        let pieces = |idx: &[usize], clamp: bool| {
            let s_next = rows(&data.next_obs, idx);
            let a = rows(&data.act, idx);
            let d = rows(&label, idx);
            let (amu, alv) = act_net.forward(&s_next);
            let (smu, slv) = obs_net.forward(&Tensor::cat(&[&s_next, &a], 1));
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
            opt,
            bounds,
            cfg: cfg.clone(),
        })
    }

    /// `(mu, logvar)` of the delta `s' - s`, mean clamped to the state bounds.
    pub fn state_dist(&self, obs: &Tensor, act: &Tensor) -> (Tensor, Tensor) {
        let input = Tensor::cat(&[obs, act], 1);
        let (mu, lv) = self.obs_net.forward(&input);
        (self.bounds.clamp_delta(&mu, obs), lv)
    }

    /// The parameters and the optimiser that continue this model's training (warm starts
    /// carry both from one fit to the next): what a resumable training state saves.
    pub fn training_state(&mut self) -> (&nn::VarStore, &mut Adam) {
        (&self.vs, &mut self.opt)
    }

    pub fn fit(&mut self, data: &Transitions, rng: &mut Rng) -> Result<FitLog, ModelError> {
        let label = &data.next_obs - &data.obs;
        let (net, bounds) = (&self.obs_net, &self.bounds);
        let clamp_in_training = self.cfg.clamp_in_training;
        let pieces = |idx: &[usize], clamp: bool| {
            let s = rows(&data.obs, idx);
            let input = Tensor::cat(&[&s, &rows(&data.act, idx)], 1);
            let (mu, lv) = net.forward(&input);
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
