//! The actor-critic of PPO: a tanh MLP for the mean of a diagonal Gaussian with a
//! state-independent log std, and a tanh MLP for the value; orthogonal initialisation (gain
//! sqrt(2) for hidden layers, 0.01 for the mean's output, 1 for the value's), zero biases, as
//! CleanRL's `ppo_continuous_action.py`.

use funnel_core::seed::Rng;
use funnel_models::{Activation, mlp};
use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

/// ln(2 pi) / 2.
pub(crate) const HALF_LN_2PI: f64 = 0.918_938_533_204_672_7;

/// The networks and the log std, in one var store (`actor.*`, `critic.*`, `log_std`).
pub struct ActorCritic {
    pub vs: nn::VarStore,
    actor: nn::Sequential,
    critic: nn::Sequential,
    log_std: Tensor,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub hidden: Vec<usize>,
}

impl std::fmt::Debug for ActorCritic {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ActorCritic")
            .field("obs_dim", &self.obs_dim)
            .field("act_dim", &self.act_dim)
            .field("hidden", &self.hidden)
            .finish()
    }
}

impl ActorCritic {
    /// A new actor-critic, initialised from `rng`.
    pub fn new(obs_dim: usize, act_dim: usize, hidden: &[usize], rng: &mut Rng) -> Self {
        let ac = Self::shaped(obs_dim, act_dim, hidden);
        ac.initialise(rng);
        ac
    }

    /// The networks with zero-initialised... any values (for loading a checkpoint into).
    pub fn shaped(obs_dim: usize, act_dim: usize, hidden: &[usize]) -> Self {
        let vs = nn::VarStore::new(Device::Cpu);
        let h: Vec<i64> = hidden.iter().map(|&w| w as i64).collect();
        let root = vs.root();
        let actor = mlp(
            &(&root / "actor"),
            obs_dim as i64,
            &h,
            act_dim as i64,
            Activation::Tanh,
        );
        let critic = mlp(&(&root / "critic"), obs_dim as i64, &h, 1, Activation::Tanh);
        let log_std = root.zeros("log_std", &[1, act_dim as i64]);
        Self {
            vs,
            actor,
            critic,
            log_std,
            obs_dim,
            act_dim,
            hidden: hidden.to_vec(),
        }
    }

    fn initialise(&self, rng: &mut Rng) {
        let layers = self.hidden.len();
        let mut vars: Vec<(String, Tensor)> = self.vs.variables().into_iter().collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        tch::no_grad(|| {
            for (name, var) in &mut vars {
                let Some((prefix, kind)) = name.rsplit_once('.') else {
                    continue;
                };
                match kind {
                    "bias" => {
                        let _ = var.zero_();
                    }
                    "weight" => {
                        let last = prefix.ends_with(&format!("l{layers}"));
                        let gain = match (last, prefix.starts_with("actor")) {
                            (false, _) => std::f64::consts::SQRT_2,
                            (true, true) => 0.01,
                            (true, false) => 1.0,
                        };
                        let s = var.size();
                        var.copy_(&funnel_models::random::orthogonal(rng, s[0], s[1], gain));
                    }
                    _ => {}
                }
            }
        });
    }

    /// The mean action of each row of `obs` (`[n, obs_dim]`).
    pub fn mean(&self, obs: &Tensor) -> Tensor {
        self.actor.forward(obs)
    }

    /// The value of each row of `obs`, shape `[n]`.
    pub fn value(&self, obs: &Tensor) -> Tensor {
        self.critic.forward(obs).squeeze_dim(-1)
    }

    pub fn log_std(&self) -> &Tensor {
        &self.log_std
    }

    /// The current log std, one value per action component.
    pub fn log_std_values(&self) -> Vec<f32> {
        funnel_models::tensor::to_vec(&self.log_std.detach())
    }

    /// Log-probability of `actions` under the Gaussian at `mean` (summed over components)
    /// and the entropy per row.
    pub fn log_prob_entropy(&self, mean: &Tensor, actions: &Tensor) -> (Tensor, Tensor) {
        let log_std = self.log_std.expand_as(mean);
        let z = (actions - mean) / log_std.exp();
        let log_prob =
            (z.square() * -0.5 - &log_std - HALF_LN_2PI).sum_dim_intlist(-1, false, Kind::Float);
        let entropy = (log_std + 0.5 + HALF_LN_2PI).sum_dim_intlist(-1, false, Kind::Float);
        (log_prob, entropy)
    }

    /// Mean actions of `rows` observations (no gradient).
    pub fn means(&self, obs: &[f32], rows: usize) -> Vec<f32> {
        let x = funnel_models::tensor::matrix(obs, rows, self.obs_dim);
        tch::no_grad(|| funnel_models::tensor::to_vec(&self.mean(&x)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn initialisation_is_orthogonal_and_seeded() {
        let a = ActorCritic::new(5, 2, &[8, 8], &mut funnel_core::seed::rng(1));
        let b = ActorCritic::new(5, 2, &[8, 8], &mut funnel_core::seed::rng(1));
        let vars = a.vs.variables();
        let w = &vars["actor.l1.weight"];
        let wtw = w.matmul(&w.tr());
        let eye = Tensor::eye(8, (Kind::Float, Device::Cpu)) * 2.0;
        assert!(f64::try_from((wtw - eye).abs().max()).expect("scalar") < 1e-4);
        let out = &vars["actor.l2.weight"];
        let norm = f64::try_from(out.square().sum(Kind::Float).sqrt()).expect("scalar");
        assert!((norm - 0.01 * 2f64.sqrt()).abs() < 1e-4, "{norm}");
        assert_eq!(
            f64::try_from(vars["critic.l0.bias"].abs().sum(Kind::Float)).expect("scalar"),
            0.0
        );
        for (name, t) in &vars {
            assert!(t.equal(&b.vs.variables()[name]), "{name}");
        }
    }

    #[test]
    fn log_prob_matches_the_gaussian_density() {
        let ac = ActorCritic::new(3, 2, &[4], &mut funnel_core::seed::rng(0));
        let mean = Tensor::from_slice(&[0.5f32, -1.0]).view([1, 2]);
        let a = Tensor::from_slice(&[1.0f32, -1.0]).view([1, 2]);
        let (lp, ent) = ac.log_prob_entropy(&mean, &a);
        // log std 0: -0.5 * 0.25 - 2 * ln(2 pi)/2
        let want = -0.125 - 2.0 * HALF_LN_2PI;
        assert!((f64::try_from(lp.sum(Kind::Float)).expect("scalar") - want).abs() < 1e-6);
        let want_ent = 2.0 * (0.5 + HALF_LN_2PI);
        assert!((f64::try_from(ent.sum(Kind::Float)).expect("scalar") - want_ent).abs() < 1e-6);
    }
}
