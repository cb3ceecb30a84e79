//! BMIL-forwards (the ablation of the paper's Table 2): Algorithm 1 with a FORWARDS model.
//!
//! ```text
//! for N epochs:
//!     train the forwards model p(s' | s, a) on the demos to convergence
//!     from every demo state roll L(epoch) steps forwards with the current policy's action
//!     for M steps: policy step on a batch mixing demos and these samples at p_d
//! ```

use funnel_core::seed;
use funnel_models::dynamics::{ForwardModel, StateBounds};
use funnel_rollout_gen::forward_traces;

use crate::data::DemoTensors;
use crate::resume::Part;
use crate::{
    EpochLog, Mixing, ModelStep, TrainError, TrainInput, Trained, Trainer, model_based_loop,
};
use funnel_config::{ExperimentConfig, ForwardConfig, PolicyConfig};
use funnel_core::seed::Rng;
use funnel_models::dynamics::FitLog;
use funnel_models::policy::PolicyNet;
use funnel_rollout_gen::Traces;

pub struct BmilForward {
    policy: PolicyConfig,
    /// The demo actions the policy learns (`[demos] labels`).
    labels: funnel_config::DemoLabels,
    fwd: ForwardConfig,
}

impl BmilForward {
    /// # Panics
    /// If the config has no `[bmil-fwd]` section (validation guarantees it does).
    pub fn new(cfg: &ExperimentConfig) -> Self {
        Self {
            policy: cfg.policy.clone(),
            labels: cfg.demos.labels,
            fwd: cfg
                .bmil_fwd
                .clone()
                .expect("validated: bmil-fwd section present"),
        }
    }
}

impl Trainer for BmilForward {
    fn name(&self) -> &'static str {
        "bmil-fwd"
    }

    fn fit(
        &self,
        input: &TrainInput,
        progress: &mut dyn FnMut(&EpochLog),
    ) -> Result<Trained, TrainError> {
        let b = &self.fwd;
        let demos = DemoTensors::with_labels(input.demos, self.labels)?;
        let m = &input.demos.meta;
        let bounds = StateBounds::new(&input.obs_low, &input.obs_high);
        let mut init = seed::rng(seed::derive(input.seed, "model-init"));
        let model = ForwardModel::new(
            m.obs_dim as i64,
            m.act_dim as i64,
            bounds,
            &b.model,
            &mut init,
        )?;
        let mut step = ForwardStep {
            model,
            splits: seed::rng(seed::derive(input.seed, "model-splits")),
            noise: seed::rng(seed::derive(input.seed, "traces")),
            demos: &demos,
            traces_per_state: b.traces_per_state,
        };
        model_based_loop(
            self.name(),
            &self.policy,
            Mixing {
                demo_ratio: b.demo_ratio,
                rollout_length: &b.rollout_length,
            },
            input,
            &demos,
            progress,
            &mut step,
        )
    }

    fn restore(
        &self,
        shape: &crate::PolicyShape,
        path: &std::path::Path,
    ) -> Result<Box<dyn crate::Policy>, TrainError> {
        crate::restore_policy(self.name(), &self.policy, shape, path)
    }
}

/// The forwards model and its streams: what BMIL-fwd's epochs share besides the policy.
struct ForwardStep<'a> {
    model: ForwardModel,
    splits: Rng,
    noise: Rng,
    demos: &'a DemoTensors,
    traces_per_state: usize,
}

impl ModelStep for ForwardStep<'_> {
    fn step(&mut self, length: usize, policy: &PolicyNet) -> Result<(FitLog, Traces), TrainError> {
        // the forwards model, to convergence
        let fit = self
            .model
            .fit(&self.demos.transitions(), &mut self.splits)?;
        // L steps forwards from every demo state with the current policy's own actions
        let act = |s: &tch::Tensor| policy.act(s);
        let traces = forward_traces(
            &self.model,
            &act,
            &self.demos.obs,
            self.traces_per_state,
            length,
            &mut self.noise,
        );
        Ok((fit, traces))
    }

    fn parts(&mut self) -> Vec<Part<'_>> {
        let (vs, opt) = self.model.training_state();
        vec![
            Part::Vars("model", vs),
            Part::Adam("model-adam", opt),
            Part::Rng("model-splits", &mut self.splits),
            Part::Rng("traces", &mut self.noise),
        ]
    }
}
