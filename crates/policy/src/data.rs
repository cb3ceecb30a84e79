//! Demo tensors and batch mixing.

use funnel_core::seed::Rng;
use funnel_experts::demos::DemoSet;
use funnel_models::dynamics::Transitions;
use funnel_models::tensor::matrix;
use rand::Rng as _;
use tch::{Kind, Tensor};

/// For every demo row, the row after its episode's last (rows are in episode order).
pub fn episode_ends(episode: &[i64]) -> Vec<usize> {
    let mut ends = vec![0; episode.len()];
    let mut end = episode.len();
    for i in (0..episode.len()).rev() {
        if i + 1 < episode.len() && episode[i + 1] != episode[i] {
            end = i + 1;
        }
        ends[i] = end;
    }
    ends
}

/// The demos as tensors.
pub struct DemoTensors {
    pub obs: Tensor,
    /// The actions executed (what the dynamics models learn).
    pub act: Tensor,
    pub next_obs: Tensor,
    /// The actions the policy learns (`[demos] labels`): `act`, or the expert's intended ones.
    pub labels: Tensor,
    pub n: usize,
}

impl DemoTensors {
    /// The demos with the executed actions as the policy's labels.
    pub fn new(d: &DemoSet) -> Self {
        let n = d.len();
        let act = matrix(&d.act, n, d.meta.act_dim);
        Self {
            obs: matrix(&d.obs, n, d.meta.obs_dim),
            labels: act.shallow_clone(),
            act,
            next_obs: matrix(&d.next_obs, n, d.meta.obs_dim),
            n,
        }
    }

    /// The demos with the policy's labels chosen by `labels`.
    pub fn with_labels(
        d: &DemoSet,
        labels: funnel_config::DemoLabels,
    ) -> Result<Self, funnel_experts::demos::DemoError> {
        let chosen = d.labels(labels)?;
        let mut t = Self::new(d);
        if labels != funnel_config::DemoLabels::Executed {
            t.labels = matrix(chosen, t.n, d.meta.act_dim);
        }
        Ok(t)
    }

    pub fn transitions(&self) -> Transitions {
        Transitions {
            obs: self.obs.shallow_clone(),
            act: self.act.shallow_clone(),
            next_obs: self.next_obs.shallow_clone(),
        }
    }

    /// The (state, label) rows for policy training.
    pub fn pairs(&self) -> Pairs {
        Pairs {
            obs: self.obs.shallow_clone(),
            act: self.labels.shallow_clone(),
            n: self.n,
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

/// Rows of (state, action label) a policy is trained on: the demos, or DAgger's aggregate of
/// demos and expert-labelled states.
pub struct Pairs {
    pub obs: Tensor,
    pub act: Tensor,
    pub n: usize,
}

impl Pairs {
    /// `obs` (rows x `obs_dim`) and `act` (rows x `act_dim`), row-major.
    pub fn new(obs: &[f32], act: &[f32], obs_dim: usize, act_dim: usize) -> Self {
        let n = obs.len() / obs_dim.max(1);
        Self {
            obs: matrix(obs, n, obs_dim),
            act: matrix(act, n, act_dim),
            n,
        }
    }
}

/// One training batch, gathered in place every step: the buffers are allocated once per
/// epoch, and the rows of a step are copied into them by index (demo rows first, then model
/// rows), as concatenating the gathered parts would lay them out.
pub struct BatchBuffers {
    pub obs: Tensor,
    pub act: Tensor,
}

impl BatchBuffers {
    /// Buffers of `batch` rows as wide as `obs` and `act`.
    pub fn new(batch: usize, obs: &Tensor, act: &Tensor) -> Self {
        let rows =
            |t: &Tensor| Tensor::zeros([batch as i64, t.size()[1]], (Kind::Float, t.device()));
        Self {
            obs: rows(obs),
            act: rows(act),
        }
    }

    /// Copies rows `idx` of `obs` and `act` into the buffers from row `at` on.
    pub fn gather(&mut self, at: usize, obs: &Tensor, act: &Tensor, idx: &[usize]) {
        if idx.is_empty() {
            return;
        }
        let index: Vec<i64> = idx.iter().map(|&i| i as i64).collect();
        let index = Tensor::from_slice(&index);
        let (at, n) = (at as i64, idx.len() as i64);
        for (buf, src) in [(&self.obs, obs), (&self.act, act)] {
            let _ = src.index_select_out(&buf.narrow(0, at, n), 0, &index);
        }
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
    fn the_policy_learns_the_labels_asked_for_and_the_models_the_executed_actions() {
        use funnel_config::DemoLabels;
        use funnel_experts::demos::DemoMeta;
        let set = DemoSet {
            meta: DemoMeta {
                env: "t".into(),
                config_hash: "h".into(),
                seed: 0,
                expert: "x".into(),
                code_version: "v".into(),
                obs_dim: 1,
                act_dim: 1,
                episodes: 1,
            },
            obs: vec![0.0, 1.0],
            act: vec![0.5, -0.5],
            next_obs: vec![1.0, 2.0],
            done: vec![false, true],
            episode: vec![0, 0],
            intended: Some(vec![0.4, -0.4]),
        };
        let values = |t: &Tensor| Vec::<f32>::try_from(t.view([-1])).expect("f32");
        let t = DemoTensors::with_labels(&set, DemoLabels::Intended).expect("kept");
        assert_eq!(values(&t.pairs().act), [0.4, -0.4]);
        assert_eq!(values(&t.transitions().act), [0.5, -0.5]);
        let t = DemoTensors::with_labels(&set, DemoLabels::Executed).expect("act");
        assert_eq!(values(&t.pairs().act), [0.5, -0.5]);
        let none = DemoSet {
            intended: None,
            ..set
        };
        assert!(DemoTensors::with_labels(&none, DemoLabels::Intended).is_err());
    }

    /// Gathering in place lays the rows out as the concatenation of the gathered parts.
    #[test]
    fn gathered_batches_are_the_selected_rows() {
        let demo = Tensor::arange(12, (Kind::Float, tch::Device::Cpu)).view([6, 2]);
        let model = Tensor::arange(20, (Kind::Float, tch::Device::Cpu)).view([5, 4]) * -1.0;
        let demo_act = demo.narrow(1, 0, 1) * 10.0;
        let model_act = model.narrow(1, 0, 1) * 10.0;
        let mut b = BatchBuffers::new(4, &demo, &demo_act);
        let model_obs = model.narrow(1, 0, 2).contiguous();
        for _ in 0..2 {
            b.gather(0, &demo, &demo_act, &[5, 0, 5]);
            b.gather(3, &model_obs, &model_act.contiguous(), &[2]);
            let expect = Tensor::cat(
                &[
                    demo.index_select(0, &Tensor::from_slice(&[5i64, 0, 5])),
                    model_obs.index_select(0, &Tensor::from_slice(&[2i64])),
                ],
                0,
            );
            assert!(
                b.obs.equal(&expect),
                "{:?}",
                Vec::<f32>::try_from(b.obs.flatten(0, -1))
            );
            assert_eq!(
                Vec::<f32>::try_from(b.act.flatten(0, -1)).expect("act"),
                vec![100.0, 0.0, 100.0, -80.0]
            );
        }
    }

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
