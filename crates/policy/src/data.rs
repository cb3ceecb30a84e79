//! Demo tensors and batch mixing.

use funnel_core::seed::Rng;
use funnel_experts::demos::DemoSet;
use funnel_models::dynamics::Transitions;
use funnel_models::tensor::matrix;
use rand::Rng as _;
use tch::{Kind, Tensor};

/// The demos as tensors.
pub struct DemoTensors {
    pub obs: Tensor,
    pub act: Tensor,
    pub next_obs: Tensor,
    pub n: usize,
}

impl DemoTensors {
    pub fn new(d: &DemoSet) -> Self {
        let n = d.len();
        Self {
            obs: matrix(&d.obs, n, d.meta.obs_dim),
            act: matrix(&d.act, n, d.meta.act_dim),
            next_obs: matrix(&d.next_obs, n, d.meta.obs_dim),
            n,
        }
    }

    pub fn transitions(&self) -> Transitions {
        Transitions {
            obs: self.obs.shallow_clone(),
            act: self.act.shallow_clone(),
            next_obs: self.next_obs.shallow_clone(),
        }
    }

    /// Per-dimension std of the demo actions (population std, floored at 1e-6).
    pub fn act_std(&self) -> Tensor {
        self.act
            .std_dim([0i64].as_slice(), false, true)
            .clamp_min(1e-6)
            .to_kind(Kind::Float)
    }
}

/// How many of a batch of `batch` come from the demos: `round(p_d * batch)`.
pub fn demo_count(batch: usize, p_d: f64) -> usize {
    ((p_d * batch as f64).round() as usize).min(batch)
}

/// Indices (with replacement) for one mixed batch: `demo_count(batch, p_d)` demo rows out of
/// `n_demo` and the rest model rows out of `n_model` (all demo rows if there is no model data).
pub fn mixed_indices(
    batch: usize,
    p_d: f64,
    n_demo: usize,
    n_model: usize,
    rng: &mut Rng,
) -> (Vec<usize>, Vec<usize>) {
    let nd = if n_model == 0 {
        batch
    } else {
        demo_count(batch, p_d)
    };
    let demo = (0..nd).map(|_| rng.random_range(0..n_demo)).collect();
    let model = (0..batch - nd)
        .map(|_| rng.random_range(0..n_model))
        .collect();
    (demo, model)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mix_respects_the_demo_ratio() {
        let mut rng = funnel_core::seed::rng(0);
        for (batch, p, expect) in [
            (256, 0.8, 205),
            (64, 0.5, 32),
            (256, 0.95, 243),
            (256, 1.0, 256),
            (256, 0.0, 0),
        ] {
            let (d, m) = mixed_indices(batch, p, 100, 1000, &mut rng);
            assert_eq!((d.len(), m.len()), (expect, batch - expect), "p_d {p}");
            assert!(d.iter().all(|&i| i < 100) && m.iter().all(|&i| i < 1000));
        }
        // without model samples the whole batch is demos
        let (d, m) = mixed_indices(256, 0.8, 100, 0, &mut rng);
        assert_eq!((d.len(), m.len()), (256, 0));
    }
}
