//! The policy network: an MLP (3 x 256, ReLU by default) with one of three heads.
//!
//! * `deterministic`: `a = tanh(f(s))`, loss `mean((a - a_demo)^2)` (what the reference used).
//! * `gaussian`: `f(s) = [m, log_std]`, mean `tanh(m)`, `log_std` clamped to [-5, 2], loss the
//!   negative log-likelihood of the demo action (the paper's Eq. 2). Acting uses the mean.
//! * `gmm` (robomimic's GMM head): `K` modes, each with tanh means and softplus stds plus a
//!   floor, and mixture logits; loss the mixture's negative log-likelihood. Acting takes the
//!   mean of one mode: drawn by its weight ([`PolicyNet::act_drawn`], robomimic's low-noise
//!   evaluation) or the most probable one ([`PolicyNet::act`]).

pub use funnel_config::PolicyHead;
use tch::nn::{self, Module};
use tch::{Kind, Tensor};

use crate::{Activation, mlp};

const LOG_STD_MIN: f64 = -5.0;
const LOG_STD_MAX: f64 = 2.0;

/// A head with its parameters (the GMM's mode count and std floor; unused by the others).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Head {
    pub kind: PolicyHead,
    pub modes: i64,
    pub min_std: f64,
}

impl Head {
    /// The head a policy config asks for.
    pub fn of(cfg: &funnel_config::PolicyConfig) -> Self {
        Head {
            kind: cfg.head,
            modes: cfg.gmm.modes as i64,
            min_std: cfg.gmm.min_std,
        }
    }
}

impl From<PolicyHead> for Head {
    /// The head with the GMM defaults (5 modes, min std 1e-4).
    fn from(kind: PolicyHead) -> Self {
        let d = funnel_config::GmmConfig::default();
        Head {
            kind,
            modes: d.modes as i64,
            min_std: d.min_std,
        }
    }
}

/// A policy network on a var store path.
#[derive(Debug)]
pub struct PolicyNet {
    net: nn::Sequential,
    head: Head,
    act_dim: i64,
}

/// A GMM head's output for a batch: means `[rows, K, act]`, stds `[rows, K, act]`, logits
/// `[rows, K]`.
struct Mixture {
    means: Tensor,
    stds: Tensor,
    logits: Tensor,
}

impl PolicyNet {
    pub fn new(
        path: &nn::Path,
        obs_dim: i64,
        act_dim: i64,
        hidden: &[i64],
        head: impl Into<Head>,
    ) -> Self {
        let head = head.into();
        let out = match head.kind {
            PolicyHead::Deterministic => act_dim,
            PolicyHead::Gaussian => 2 * act_dim,
            PolicyHead::Gmm => head.modes * (2 * act_dim + 1),
        };
        Self {
            net: mlp(path, obs_dim, hidden, out, Activation::Relu),
            head,
            act_dim,
        }
    }

    pub fn head(&self) -> PolicyHead {
        self.head.kind
    }

    /// `(mean action in [-1, 1], log_std or None)`; a GMM's most probable mode's mean.
    fn dist(&self, obs: &Tensor) -> (Tensor, Option<Tensor>) {
        let out = self.net.forward(obs);
        match self.head.kind {
            PolicyHead::Deterministic => (out.tanh(), None),
            PolicyHead::Gaussian => {
                let parts = out.split(self.act_dim, 1);
                (
                    parts[0].tanh(),
                    Some(parts[1].clamp(LOG_STD_MIN, LOG_STD_MAX)),
                )
            }
            PolicyHead::Gmm => {
                let m = self.mixture(&out);
                (mode_means(&m.means, &m.logits.argmax(1, false)), None)
            }
        }
    }

    fn mixture(&self, out: &Tensor) -> Mixture {
        let (k, a) = (self.head.modes, self.act_dim);
        let parts = out.split_with_sizes([k * a, k * a, k].as_slice(), 1);
        Mixture {
            means: parts[0].view([-1, k, a]).tanh(),
            stds: parts[1].view([-1, k, a]).softplus() + self.head.min_std,
            logits: parts[2].shallow_clone(),
        }
    }

    /// The action the policy takes, `[rows, act_dim]` in [-1, 1]: its mean (a GMM: the mean of
    /// its most probable mode).
    pub fn act(&self, obs: &Tensor) -> Tensor {
        self.dist(obs).0
    }

    /// A GMM's action with each row's mode drawn by its weight from `u` (`[rows]` uniform in
    /// [0, 1)): the mean of that mode. The other heads ignore `u` and act as [`Self::act`].
    pub fn act_drawn(&self, obs: &Tensor, u: &Tensor) -> Tensor {
        if self.head.kind != PolicyHead::Gmm {
            return self.act(obs);
        }
        let m = self.mixture(&self.net.forward(obs));
        let cdf = m.logits.softmax(1, Kind::Float).cumsum(1, Kind::Float);
        // the first mode whose cumulative weight exceeds u
        let below =
            cdf.lt_tensor(&u.unsqueeze(1))
                .sum_dim_intlist([1i64].as_slice(), false, Kind::Int64);
        let mode = below.clamp_max(self.head.modes - 1);
        mode_means(&m.means, &mode)
    }

    /// The training loss on `(obs, act)` pairs.
    pub fn loss(&self, obs: &Tensor, act: &Tensor) -> Tensor {
        if self.head.kind == PolicyHead::Gmm {
            let m = self.mixture(&self.net.forward(obs));
            let z = (act.unsqueeze(1) - &m.means) / &m.stds;
            let log_n =
                (z.square() * -0.5 - m.stds.log() - 0.5 * (2.0 * std::f64::consts::PI).ln())
                    .sum_dim_intlist([2i64].as_slice(), false, Kind::Float);
            let log_mix = m.logits.log_softmax(1, Kind::Float) + log_n;
            return -log_mix
                .logsumexp([1i64].as_slice(), false)
                .mean(Kind::Float);
        }
        match self.dist(obs) {
            (mean, None) => (mean - act).square().mean(Kind::Float),
            (mean, Some(log_std)) => {
                let z = (act - mean) * (-&log_std).exp();
                let nll = z.square() * 0.5 + &log_std + 0.5 * (2.0 * std::f64::consts::PI).ln();
                nll.sum_dim_intlist([1i64].as_slice(), false, Kind::Float)
                    .mean(Kind::Float)
            }
        }
    }
}

/// Row i's mean of mode `mode[i]`: `[rows, act]` from `[rows, K, act]`.
fn mode_means(means: &Tensor, mode: &Tensor) -> Tensor {
    let a = means.size()[2];
    let index = mode.view([-1, 1, 1]).expand([-1, 1, a], false);
    means.gather(1, &index, false).squeeze_dim(1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, nn::OptimizerConfig};

    fn fit(head: PolicyHead) -> f64 {
        let mut rng = funnel_core::seed::rng(3);
        let vs = nn::VarStore::new(Device::Cpu);
        let net = PolicyNet::new(&vs.root(), 2, 1, &[64, 64], head);
        crate::random::init_var_store(&vs, &mut rng);
        let mut opt = nn::Adam::default().build(&vs, 1e-3).expect("adam");
        let obs = crate::random::uniform(&mut rng, &[256, 2], -1.0, 1.0);
        let act = obs
            .sum_dim_intlist([1i64].as_slice(), true, Kind::Float)
            .tanh()
            * 0.8;
        for _ in 0..800 {
            opt.backward_step(&net.loss(&obs, &act));
        }
        let a = tch::no_grad(|| net.act(&obs));
        assert_eq!(a.size(), [256, 1]);
        assert!(a.abs().max().double_value(&[]) <= 1.0);
        (a - act).abs().mean(Kind::Float).double_value(&[])
    }

    /// Demo actions of +-0.6 at random whatever the state: two equally likely modes.
    fn two_modes(head: PolicyHead) -> (PolicyNet, Tensor, Tensor, nn::VarStore) {
        let mut rng = funnel_core::seed::rng(5);
        let vs = nn::VarStore::new(Device::Cpu);
        let net = PolicyNet::new(&vs.root(), 2, 1, &[64, 64], head);
        crate::random::init_var_store(&vs, &mut rng);
        let mut opt = nn::Adam::default().build(&vs, 3e-3).expect("adam");
        let obs = crate::random::uniform(&mut rng, &[512, 2], -1.0, 1.0);
        let sign = crate::random::uniform(&mut rng, &[512, 1], -1.0, 1.0).sign();
        let act = sign * 0.6;
        for _ in 0..600 {
            opt.backward_step(&net.loss(&obs, &act));
        }
        (net, obs, act, vs)
    }

    #[test]
    fn the_gmm_fits_two_modes_that_the_mse_head_averages() {
        let (gmm, obs, act, _vs) = two_modes(PolicyHead::Gmm);
        let (gauss, _, _, _vs2) = two_modes(PolicyHead::Gaussian);
        let nll = |n: &PolicyNet| tch::no_grad(|| n.loss(&obs, &act)).double_value(&[]);
        assert!(
            nll(&gmm) < nll(&gauss) - 0.5,
            "gmm nll {} vs gaussian {}",
            nll(&gmm),
            nll(&gauss)
        );
        // drawn modes land on both demo actions, about half each
        let mut rng = funnel_core::seed::rng(6);
        let u = crate::random::uniform(&mut rng, &[512], 0.0, 1.0);
        let a = tch::no_grad(|| gmm.act_drawn(&obs, &u));
        assert_eq!(a.size(), [512, 1]);
        let near = |x: f64| {
            (&a - x)
                .abs()
                .lt(0.1)
                .to_kind(Kind::Float)
                .mean(Kind::Float)
                .double_value(&[])
        };
        let (up, down) = (near(0.6), near(-0.6));
        assert!(up + down > 0.95, "{up} + {down}");
        assert!((0.3..0.7).contains(&up), "{up}");
        // the most probable mode is one of the two demo actions too
        let best = tch::no_grad(|| gmm.act(&obs));
        let on_a_mode = (best.abs() - 0.6)
            .abs()
            .lt(0.1)
            .to_kind(Kind::Float)
            .mean(Kind::Float);
        assert!(on_a_mode.double_value(&[]) > 0.95);
        // the MSE head averages the two modes
        let (det, _, _, _vs3) = two_modes(PolicyHead::Deterministic);
        let mean_abs = tch::no_grad(|| det.act(&obs))
            .abs()
            .mean(Kind::Float)
            .double_value(&[]);
        assert!(mean_abs < 0.25, "{mean_abs}");
    }

    #[test]
    fn both_heads_learn_a_smooth_map() {
        assert!(fit(PolicyHead::Deterministic) < 0.03);
        assert!(fit(PolicyHead::Gaussian) < 0.05);
    }
}
