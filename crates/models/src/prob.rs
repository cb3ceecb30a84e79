//! The probabilistic net: an MLP trunk whose last hidden layer is linear, then a mean head and
//! a log-variance head soft-bounded between two learnable limits.
//!
//! `logvar = max - softplus(max - raw)`, then `logvar = min + softplus(logvar - min)`
//! (limits initialised to `max = 0.5`, `min = -10`): [`LogvarBound::Soft`], the default.
//!
//! The reference code writes the second line as `min - softplus(logvar - min)`
//! ([`LogvarBound::Reference`]). That form does not bound from below: it keeps the
//! log-variance at or *under* `min` (`0.69` under it at a raw output of `min`, more above), so
//! `max` never binds and the learnable `min` acts as a per-dimension ceiling. A fresh net, raw
//! output near 0, predicts a log-variance near `2 min - (max - softplus(max)) = -19.5` on
//! every dimension, where the soft form starts near -0.5. The squared error is then weighed
//! up enormously, so the means are fitted first; the log-variance rises to the ceiling and
//! the ceiling with it, at the optimizer's pace, only on dimensions whose errors demand it.

pub use funnel_config::LogvarBound;
use tch::Tensor;
use tch::nn::{self, Module};

use crate::{Activation, mlp};

/// Initial upper limit of the log-variance.
pub const INIT_MAX_LOGVAR: f64 = 0.5;
/// Initial lower limit of the log-variance.
pub const INIT_MIN_LOGVAR: f64 = -10.0;
/// Weight of the limits' penalty in the loss.
pub const LOGVAR_BOUNDS_WEIGHT: f64 = 0.01;

/// Mean and bounded log-variance for each input row.
#[derive(Debug)]
pub struct ProbabilisticNet {
    trunk: nn::Sequential,
    mu: nn::Linear,
    logvar: nn::Linear,
    pub max_logvar: Tensor,
    pub min_logvar: Tensor,
    pub in_dim: i64,
    pub out_dim: i64,
    pub bound: LogvarBound,
}

impl ProbabilisticNet {
    /// `hidden` lists every hidden width; the trunk is `in -> hidden[..n-1] (ReLU) -> hidden[n-1]`
    /// with no nonlinearity after its last layer, as in the reference.
    pub fn new(path: &nn::Path, in_dim: i64, out_dim: i64, hidden: &[i64]) -> Self {
        Self::with_bound(path, in_dim, out_dim, hidden, LogvarBound::Soft)
    }

    /// As [`new`](Self::new), with the log-variance bounded by `bound`.
    pub fn with_bound(
        path: &nn::Path,
        in_dim: i64,
        out_dim: i64,
        hidden: &[i64],
        bound: LogvarBound,
    ) -> Self {
        let (last, inner) = hidden
            .split_last()
            .map_or((in_dim, &[][..]), |(l, i)| (*l, i));
        let trunk = if hidden.is_empty() {
            nn::seq()
        } else {
            mlp(&(path / "trunk"), in_dim, inner, last, Activation::Relu)
        };
        let width = if hidden.is_empty() { in_dim } else { last };
        Self {
            trunk,
            mu: nn::linear(path / "mu", width, out_dim, Default::default()),
            logvar: nn::linear(path / "logvar", width, out_dim, Default::default()),
            max_logvar: path.var(
                "max_logvar",
                &[1, out_dim],
                nn::Init::Const(INIT_MAX_LOGVAR),
            ),
            min_logvar: path.var(
                "min_logvar",
                &[1, out_dim],
                nn::Init::Const(INIT_MIN_LOGVAR),
            ),
            in_dim,
            out_dim,
            bound,
        }
    }

    /// `(mu, logvar)`, each `[rows, out_dim]`.
    pub fn forward(&self, x: &Tensor) -> (Tensor, Tensor) {
        let h = self.trunk.forward(x);
        let mu = self.mu.forward(&h);
        let raw = self.logvar.forward(&h);
        let lv = &self.max_logvar - (&self.max_logvar - raw).softplus();
        let lv = match self.bound {
            LogvarBound::Soft => &self.min_logvar + (lv - &self.min_logvar).softplus(),
            LogvarBound::Reference => &self.min_logvar - (lv - &self.min_logvar).softplus(),
        };
        (mu, lv)
    }

    /// `mean((mu - y)^2 * exp(-logvar)) + mean(logvar) + 0.01 * (sum max - sum min)`.
    pub fn loss(&self, mu: &Tensor, logvar: &Tensor, y: &Tensor) -> Tensor {
        let mse = ((mu - y).square() * (-logvar).exp()).mean(tch::Kind::Float);
        let var = logvar.mean(tch::Kind::Float);
        let bounds = self.max_logvar.sum(tch::Kind::Float) - self.min_logvar.sum(tch::Kind::Float);
        mse + var + bounds * LOGVAR_BOUNDS_WEIGHT
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind, nn::OptimizerConfig};

    #[test]
    fn logvar_stays_within_the_limits() {
        let vs = nn::VarStore::new(Device::Cpu);
        let net = ProbabilisticNet::new(&vs.root(), 3, 2, &[16, 16]);
        let x = crate::random::normal(&mut funnel_core::seed::rng(0), &[100, 3]) * 1000.0;
        let (mu, lv) = net.forward(&x);
        assert_eq!(mu.size(), [100, 2]);
        let (lo, hi) = (lv.min().double_value(&[]), lv.max().double_value(&[]));
        assert!(
            lo >= INIT_MIN_LOGVAR - 1e-4 && hi <= INIT_MAX_LOGVAR + 1e-4,
            "{lo} {hi}"
        );
    }

    #[test]
    fn the_reference_bound_keeps_logvar_below_the_lower_limit() {
        let mut rng = funnel_core::seed::rng(0);
        let vs = nn::VarStore::new(Device::Cpu);
        let net = ProbabilisticNet::with_bound(&vs.root(), 3, 2, &[16, 16], LogvarBound::Reference);
        // seeded, so the test does not depend on torch's global generator (shared by the
        // tests running beside it)
        crate::random::init_var_store(&vs, &mut rng);
        let x = crate::random::normal(&mut rng, &[100, 3]);
        // softplus is positive, so `min - softplus(..)` never exceeds `min`, whatever the input
        let (_, lv) = net.forward(&(&x * 1000.0));
        let hi = lv.max().double_value(&[]);
        assert!(hi <= INIT_MIN_LOGVAR, "{hi}");
        // a fresh net's raw output is small, so it starts well below `min` on average
        let (_, lv) = net.forward(&x);
        let mean = lv.mean(Kind::Float).double_value(&[]);
        assert!(mean < INIT_MIN_LOGVAR - 5.0, "{mean}");
        // at a raw output of exactly 0 it is 2 min - (max - softplus(max)) = -19.53
        tch::no_grad(|| {
            let _ = net.logvar.ws.shallow_clone().zero_();
            if let Some(b) = &net.logvar.bs {
                let _ = b.shallow_clone().zero_();
            }
        });
        let (_, lv) = net.forward(&x);
        let at_zero = 2.0 * INIT_MIN_LOGVAR - (INIT_MAX_LOGVAR - INIT_MAX_LOGVAR.exp().ln_1p());
        for v in [lv.min().double_value(&[]), lv.max().double_value(&[])] {
            assert!((v - at_zero).abs() < 1e-3, "{v} vs {at_zero}");
        }
        // the soft form stays above the lower limit
        let soft = ProbabilisticNet::new(&(vs.root() / "soft"), 3, 2, &[16, 16]);
        let (_, lv) = soft.forward(&(&x * 1000.0));
        assert!(lv.min().double_value(&[]) >= INIT_MIN_LOGVAR - 1e-4);
    }

    #[test]
    fn learns_mean_and_noise_level() {
        let mut rng = funnel_core::seed::rng(1);
        let vs = nn::VarStore::new(Device::Cpu);
        let net = ProbabilisticNet::new(&vs.root(), 1, 1, &[32, 32]);
        crate::random::init_var_store(&vs, &mut rng);
        let mut opt = nn::Adam::default().build(&vs, 3e-3).expect("adam");
        let x = crate::random::uniform(&mut rng, &[512, 1], 0.0, 1.0);
        let y = &x * 2.0 + crate::random::normal(&mut rng, &[512, 1]) * 0.1;
        for _ in 0..1500 {
            let (mu, lv) = net.forward(&x);
            opt.backward_step(&net.loss(&mu, &lv, &y));
        }
        let (mu, lv) = tch::no_grad(|| net.forward(&x));
        let err = (&mu - &x * 2.0).abs().mean(Kind::Float).double_value(&[]);
        let std = lv.exp().sqrt().mean(Kind::Float).double_value(&[]);
        assert!(err < 0.05, "mean error {err}");
        assert!((std - 0.1).abs() < 0.05, "learned std {std}, true 0.1");
    }
}
