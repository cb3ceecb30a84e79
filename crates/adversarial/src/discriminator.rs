//! A discriminator network: (normalised state, action) -> a logit per head, "expert" high.
//!
//! ```text
//! trunk: in -> hidden[0] -> ... (tanh), one linear output per head
//! loss of a head on groups k of (expert batch E_k, policy batch P_k), equal sizes:
//!   sum_k [ BCE(D(E_k), 1) + BCE(D(P_k), 0) ]
//!   + lambda * mean over x of (||grad_x D(x)||_2 - 1)^2,  x = u e + (1 - u) p, u ~ U(0, 1)
//!   per row, over the rows of every group together
//! reward of a step: -ln(1 - sigmoid(D(s, a)) + 1e-8)
//! ```
//! Each head has its own Adam over the trunk and itself (one head: the whole network), as
//! RIME's weight-shared discriminator trains its heads. Initialisation is PyTorch's default
//! for linear layers, drawn from the run's seed.

use funnel_core::seed::Rng;
use funnel_models::adam::{Adam, AdamState};
use funnel_models::tensor;
use tch::nn::{self, Module};
use tch::{Kind, Tensor};

/// `-ln(1 - sigmoid(logit) + EPS)`: the reward of a step whose discriminator logit is `logit`.
pub const REWARD_EPS: f64 = 1e-8;

/// A discriminator of one or more heads sharing a trunk.
pub struct Discriminator {
    pub vs: nn::VarStore,
    trunk: nn::Sequential,
    heads: Vec<nn::Linear>,
    opts: Vec<Adam>,
    pub in_dim: usize,
}

impl std::fmt::Debug for Discriminator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Discriminator")
            .field("in_dim", &self.in_dim)
            .field("heads", &self.heads.len())
            .finish()
    }
}

/// One group of a training step: expert rows and as many policy rows, `[rows, in_dim]` each.
pub struct Group {
    pub expert: Tensor,
    pub policy: Tensor,
}

/// What a training step measured.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepLog {
    /// The cross-entropy terms plus the penalty.
    pub loss: f64,
    pub penalty: f64,
    /// Mean sigmoid(D) on the expert rows and on the policy rows.
    pub d_expert: f64,
    pub d_policy: f64,
}

impl Discriminator {
    /// A network of `heads` heads over inputs of `in_dim`, initialised from `rng`, each head
    /// with an Adam of learning rate `lr`.
    pub fn new(in_dim: usize, hidden: &[usize], heads: usize, lr: f64, rng: &mut Rng) -> Self {
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let root = vs.root();
        let mut trunk = nn::seq();
        let mut width = in_dim as i64;
        for (i, &h) in hidden.iter().enumerate() {
            trunk = trunk
                .add(nn::linear(
                    &root / "trunk" / format!("l{i}"),
                    width,
                    h as i64,
                    Default::default(),
                ))
                .add_fn(|x| x.tanh());
            width = h as i64;
        }
        let heads: Vec<nn::Linear> = (0..heads)
            .map(|j| nn::linear(&root / format!("head{j}"), width, 1, Default::default()))
            .collect();
        funnel_models::random::init_var_store(&vs, rng);
        let vars = vs.variables();
        let mut trunk_names: Vec<&String> =
            vars.keys().filter(|n| n.starts_with("trunk.")).collect();
        trunk_names.sort();
        let opts = (0..heads.len())
            .map(|j| {
                let mut params: Vec<Tensor> = trunk_names
                    .iter()
                    .map(|n| vars[*n].shallow_clone())
                    .collect();
                for part in ["weight", "bias"] {
                    params.push(vars[&format!("head{j}.{part}")].shallow_clone());
                }
                Adam::over(params, lr, 0.0)
            })
            .collect();
        Self {
            vs,
            trunk,
            heads,
            opts,
            in_dim,
        }
    }

    pub fn heads(&self) -> usize {
        self.heads.len()
    }

    /// The logits of head `head` for each row of `x` (`[n, in_dim]`), shape `[n]`.
    pub fn logits(&self, head: usize, x: &Tensor) -> Tensor {
        self.heads[head]
            .forward(&self.trunk.forward(x))
            .squeeze_dim(-1)
    }

    /// The reward of each row of `x` (`[n, in_dim]`: state and action side by side) under
    /// head `head` (no gradient).
    pub fn rewards(&self, head: usize, x: &Tensor) -> Vec<f32> {
        tch::no_grad(|| {
            let d = self.logits(head, x).sigmoid();
            let r = (-d + (1.0 + REWARD_EPS)).log().neg();
            tensor::to_vec(&r)
        })
    }

    /// One Adam step of head `head` on `groups` with penalty weight `penalty`; the
    /// interpolation weights are drawn from `rng`.
    pub fn step(&mut self, head: usize, groups: &[Group], penalty: f64, rng: &mut Rng) -> StepLog {
        let expert = Tensor::cat(&groups.iter().map(|g| &g.expert).collect::<Vec<_>>(), 0);
        let policy = Tensor::cat(&groups.iter().map(|g| &g.policy).collect::<Vec<_>>(), 0);
        let (mut bce, mut d_e, mut d_p) = (Tensor::from(0f32), 0.0, 0.0);
        for g in groups {
            let le = self.logits(head, &g.expert);
            let lp = self.logits(head, &g.policy);
            // BCE(x, 1) = softplus(-x), BCE(x, 0) = softplus(x)
            bce = bce + (-&le).softplus().mean(Kind::Float) + lp.softplus().mean(Kind::Float);
            tch::no_grad(|| {
                d_e += tensor::scalar(&le.sigmoid().mean(Kind::Float));
                d_p += tensor::scalar(&lp.sigmoid().mean(Kind::Float));
            });
        }
        let gp = if penalty > 0.0 {
            let n = expert.size()[0];
            let u = funnel_models::random::uniform(rng, &[n, 1], 0.0, 1.0);
            let mix = (&u * &expert + (-&u + 1.0) * &policy)
                .detach()
                .set_requires_grad(true);
            let out = self.logits(head, &mix).sum(Kind::Float);
            let grad = Tensor::run_backward(&[&out], &[&mix], true, true)
                .into_iter()
                .next()
                .expect("one input, one gradient");
            let norm = grad.square().sum_dim_intlist(1, false, Kind::Float).sqrt();
            (norm - 1.0).square().mean(Kind::Float) * penalty
        } else {
            Tensor::from(0f32)
        };
        let loss = &bce + &gp;
        let log = StepLog {
            loss: tensor::scalar(&loss.detach()),
            penalty: tensor::scalar(&gp.detach()),
            d_expert: d_e / groups.len() as f64,
            d_policy: d_p / groups.len() as f64,
        };
        self.opts[head].backward_step(&loss);
        log
    }

    /// The optimisers' states, head by head (to save with the run).
    pub fn opt_states(&self) -> Vec<AdamState> {
        self.opts.iter().map(Adam::state).collect()
    }

    /// Restores [`Discriminator::opt_states`] of a network of the same shape.
    pub fn restore_opts(
        &mut self,
        states: Vec<AdamState>,
    ) -> Result<(), funnel_models::adam::AdamStateMismatch> {
        if states.len() != self.opts.len() {
            return Err(funnel_models::adam::AdamStateMismatch);
        }
        for (o, s) in self.opts.iter_mut().zip(states) {
            o.restore(s)?;
        }
        Ok(())
    }

    /// The shapes of the parameters head `head`'s optimiser steps, in its order.
    pub fn opt_shapes(&self, head: usize) -> Vec<Vec<i64>> {
        let vars = self.vs.variables();
        let mut names: Vec<&String> = vars.keys().filter(|n| n.starts_with("trunk.")).collect();
        names.sort();
        let mut shapes: Vec<Vec<i64>> = names.iter().map(|n| vars[*n].size()).collect();
        for part in ["weight", "bias"] {
            shapes.push(vars[&format!("head{head}.{part}")].size());
        }
        shapes
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use funnel_core::seed;

    /// Rows of N(mean, 0.5^2) per component, drawn from `rng`.
    fn gaussian_rows(rng: &mut Rng, rows: i64, dim: i64, mean: f32) -> Tensor {
        funnel_models::random::normal(rng, &[rows, dim]) * 0.5 + f64::from(mean)
    }

    #[test]
    fn the_penalised_discriminator_separates_two_known_distributions() {
        let mut rng = seed::rng(3);
        let mut d = Discriminator::new(3, &[32, 32], 1, 1e-3, &mut rng);
        let mut last = StepLog::default();
        for _ in 0..400 {
            let g = Group {
                expert: gaussian_rows(&mut rng, 64, 3, 1.0),
                policy: gaussian_rows(&mut rng, 64, 3, -1.0),
            };
            last = d.step(0, &[g], 10.0, &mut rng);
        }
        assert!(last.loss.is_finite() && last.penalty >= 0.0);
        // held-out draws: the expert side scores higher and earns more reward
        let e = gaussian_rows(&mut rng, 500, 3, 1.0);
        let p = gaussian_rows(&mut rng, 500, 3, -1.0);
        let re = d.rewards(0, &e);
        let rp = d.rewards(0, &p);
        let mean = |v: &[f32]| v.iter().map(|&x| f64::from(x)).sum::<f64>() / v.len() as f64;
        assert!(
            mean(&re) > mean(&rp) + 0.5,
            "{} vs {}",
            mean(&re),
            mean(&rp)
        );
        let right = re.iter().zip(&rp).filter(|(a, b)| a > b).count();
        assert!(right > 450, "{right} of 500 pairs ranked right");
        // the penalty keeps the slope near 1: logits do not run off to infinity
        let logits = tch::no_grad(|| d.logits(0, &e));
        assert!(tensor::scalar(&logits.abs().max()) < 20.0);
    }

    #[test]
    fn the_penalty_pulls_the_gradient_norm_to_one() {
        // with identical expert and policy data the cross-entropy has nothing to learn; the
        // penalty alone shapes D, toward a unit gradient norm
        let mut rng = seed::rng(5);
        let mut d = Discriminator::new(2, &[16], 1, 1e-2, &mut rng);
        let mut penalty = Vec::new();
        for _ in 0..300 {
            let x = gaussian_rows(&mut rng, 64, 2, 0.0);
            let g = Group {
                expert: x.shallow_clone(),
                policy: x,
            };
            penalty.push(d.step(0, &[g], 10.0, &mut rng).penalty);
        }
        let late: f64 = penalty[250..].iter().sum::<f64>() / 50.0;
        assert!(
            late < 0.05 * penalty[0].max(1e-3) || late < 1e-3,
            "{} -> {late}",
            penalty[0]
        );
    }

    #[test]
    fn a_head_steps_only_the_trunk_and_itself() {
        let mut rng = seed::rng(1);
        let mut d = Discriminator::new(2, &[8], 2, 1e-2, &mut rng);
        let before: Vec<(String, Tensor)> =
            d.vs.variables()
                .into_iter()
                .map(|(k, v)| (k, v.detach().copy()))
                .collect();
        let g = Group {
            expert: gaussian_rows(&mut rng, 16, 2, 1.0),
            policy: gaussian_rows(&mut rng, 16, 2, -1.0),
        };
        d.step(1, &[g], 10.0, &mut rng);
        let after = d.vs.variables();
        for (name, old) in before {
            let moved = !old.equal(&after[&name]);
            assert_eq!(moved, !name.starts_with("head0"), "{name}");
        }
    }
}
