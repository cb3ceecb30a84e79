//! `bc-pooled`, the baseline of RIME's tables: behaviour cloning on the demos of every
//! sampled env pooled together. The policy is PPO's Gaussian actor-critic (only its mean is
//! fitted, by MSE to the demo actions, its log std left at 0), so that the trained policy is
//! read, run and evaluated on the grid exactly as the adversarial methods' are. Inputs are
//! normalised by the pooled demo states' mean and std (the normaliser saved, frozen, with the
//! policy).

use funnel_config::adversarial::AdversarialConfig;
use funnel_core::seed;
use funnel_models::adam::Adam;
use funnel_models::tensor;
use funnel_rl::agent::ActorCritic;
use funnel_rl::normalize::ObsNormalizer;
use rand::seq::SliceRandom;
use tch::{Kind, Tensor};

use crate::train::Demos;

/// The fitted policy, its normaliser and the mean loss of each epoch.
pub struct Fitted {
    pub ac: ActorCritic,
    pub obs_norm: ObsNormalizer,
    pub losses: Vec<f64>,
}

/// Fits the policy to `demos` (every env's, pooled) as `cfg.bc` says; `progress` is told each
/// epoch's mean loss.
pub fn fit(
    demos: &[Demos],
    obs_dim: usize,
    act_dim: usize,
    cfg: &AdversarialConfig,
    seed: u64,
    progress: &mut dyn FnMut(usize, f64),
) -> Fitted {
    let bc = cfg.bc.clone().unwrap_or_default();
    let mut obs: Vec<f32> = demos.iter().flat_map(|d| d.obs.iter().copied()).collect();
    let act: Vec<f32> = demos.iter().flat_map(|d| d.act.iter().copied()).collect();
    let rows: usize = demos.iter().map(|d| d.rows).sum();
    let mut obs_norm = ObsNormalizer::new(obs_dim, cfg.ppo.obs_clip, cfg.ppo.normalize_obs);
    obs_norm.observe(&obs, rows);
    obs_norm.frozen = true;
    obs_norm.apply(&mut obs);
    let x = tensor::matrix(&obs, rows, obs_dim);
    let y = tensor::matrix(&act, rows, act_dim);
    let ac = ActorCritic::new(
        obs_dim,
        act_dim,
        &cfg.ppo.hidden,
        &mut seed::rng(seed::derive(seed, "bc-init")),
    );
    let vars = ac.vs.variables();
    let mut names: Vec<&String> = vars.keys().filter(|n| n.starts_with("actor.")).collect();
    names.sort();
    let mut opt = Adam::over(
        names.iter().map(|n| vars[*n].shallow_clone()).collect(),
        bc.learning_rate,
        0.0,
    );
    let mut order: Vec<i64> = (0..rows as i64).collect();
    let mut losses = Vec::with_capacity(bc.epochs);
    for epoch in 0..bc.epochs {
        order.shuffle(&mut seed::rng(seed::derive_indexed(
            seed,
            "bc-batches",
            epoch as u64,
        )));
        let (mut sum, mut n) = (0.0, 0usize);
        for chunk in order.chunks(bc.batch_size) {
            let idx = Tensor::from_slice(chunk);
            let pred = ac.mean(&x.index_select(0, &idx));
            let loss = (pred - y.index_select(0, &idx)).square().mean(Kind::Float);
            sum += tensor::scalar(&loss.detach());
            n += 1;
            opt.backward_step(&loss);
        }
        let mean = sum / n.max(1) as f64;
        losses.push(mean);
        progress(epoch + 1, mean);
    }
    Fitted {
        ac,
        obs_norm,
        losses,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn the_mean_learns_a_linear_map_of_the_pooled_demos() {
        let cfg = AdversarialConfig::parse(
            "method = \"bc-pooled\"\nenvs = [\"a\", \"b\"]\nsteps_per_env = 1\n\
             [bc]\nepochs = 60\nbatch_size = 64\n[eval]\nenv = \"a\"\n",
            Path::new("t.toml"),
        )
        .expect("config");
        // two "envs" whose demos cover different halves of the state space: a = 0.5 s0 - s1
        let demos: Vec<Demos> = [0.0f32, 3.0]
            .iter()
            .map(|&offset| {
                let obs: Vec<f32> = (0..400)
                    .flat_map(|i| [offset + (i % 20) as f32 * 0.1, (i / 20) as f32 * 0.1])
                    .collect();
                let act = obs.chunks(2).map(|s| 0.5 * s[0] - s[1]).collect();
                Demos {
                    obs,
                    act,
                    rows: 400,
                }
            })
            .collect();
        let mut seen = 0;
        let f = fit(&demos, 2, 1, &cfg, 1, &mut |_, _| seen += 1);
        assert_eq!((seen, f.losses.len()), (60, 60));
        assert!(
            f.losses[59] < 0.05 * f.losses[0],
            "{:?}",
            (f.losses[0], f.losses[59])
        );
        assert!(f.obs_norm.frozen);
        // the fitted mean on both halves
        for (s0, s1) in [(0.7f32, 1.2f32), (4.0, 0.3)] {
            let mut x = vec![s0, s1];
            f.obs_norm.apply(&mut x);
            let a = f.ac.means(&x, 1)[0];
            assert!((a - (0.5 * s0 - s1)).abs() < 0.15, "{s0} {s1}: {a}");
        }
    }
}
