//! The policy network: an MLP (3 x 256, ReLU by default) with one of two heads.
//!
//! * `deterministic`: `a = tanh(f(s))`, loss `mean((a - a_demo)^2)` (what the reference used).
//! * `gaussian`: `f(s) = [m, log_std]`, mean `tanh(m)`, `log_std` clamped to [-5, 2], loss the
//!   negative log-likelihood of the demo action (the paper's Eq. 2). Acting uses the mean.

pub use funnel_config::PolicyHead;
use tch::nn::{self, Module};
use tch::{Kind, Tensor};

use crate::{Activation, mlp};

const LOG_STD_MIN: f64 = -5.0;
const LOG_STD_MAX: f64 = 2.0;

/// A policy network on a var store path.
#[derive(Debug)]
pub struct PolicyNet {
    net: nn::Sequential,
    head: PolicyHead,
    act_dim: i64,
}

impl PolicyNet {
    pub fn new(
        path: &nn::Path,
        obs_dim: i64,
        act_dim: i64,
        hidden: &[i64],
        head: PolicyHead,
    ) -> Self {
        let out = match head {
            PolicyHead::Deterministic => act_dim,
            PolicyHead::Gaussian => 2 * act_dim,
        };
        Self {
            net: mlp(path, obs_dim, hidden, out, Activation::Relu),
            head,
            act_dim,
        }
    }

    pub fn head(&self) -> PolicyHead {
        self.head
    }

    /// `(mean action in [-1, 1], log_std or None)`.
    fn dist(&self, obs: &Tensor) -> (Tensor, Option<Tensor>) {
        let out = self.net.forward(obs);
        match self.head {
            PolicyHead::Deterministic => (out.tanh(), None),
            PolicyHead::Gaussian => {
                let parts = out.split(self.act_dim, 1);
                (
                    parts[0].tanh(),
                    Some(parts[1].clamp(LOG_STD_MIN, LOG_STD_MAX)),
                )
            }
        }
    }

    /// The action the policy takes (its mean), `[rows, act_dim]` in [-1, 1].
    pub fn act(&self, obs: &Tensor) -> Tensor {
        self.dist(obs).0
    }

    /// The training loss on `(obs, act)` pairs.
    pub fn loss(&self, obs: &Tensor, act: &Tensor) -> Tensor {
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

    #[test]
    fn both_heads_learn_a_smooth_map() {
        assert!(fit(PolicyHead::Deterministic) < 0.03);
        assert!(fit(PolicyHead::Gaussian) < 0.05);
    }
}
