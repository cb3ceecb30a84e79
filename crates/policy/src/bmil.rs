//! BMIL: Backwards Model-based Imitation Learning (the paper's Algorithm 1).
//!
//! ```text
//! for N epochs:
//!     train the backwards model B = B_A * B_S on the demos to convergence     (line 2)
//!     from EVERY demo state generate K traces of length L(epoch) backwards    (line 3)
//!     for M steps: policy step on a batch mixing demos and traces at p_d      (lines 4-7)
//! ```
//!
//! Lines 2-3 are below; the epoch loop and lines 4-7 are `model_based_loop` (shared with the
//! forwards ablation).

use funnel_core::seed;
use funnel_models::dynamics::{BackwardModel, StateBounds};
use funnel_rollout_gen::backward_traces;

use crate::config::{BmilConfig, ExperimentConfig, PolicyConfig};
use crate::data::DemoTensors;
use crate::{EpochLog, TrainError, TrainInput, Trained, Trainer, model_based_loop};

pub struct Bmil {
    policy: PolicyConfig,
    bmil: BmilConfig,
}

impl Bmil {
    /// # Panics
    /// If the config has no `[bmil]` section (validation guarantees it does).
    pub fn new(cfg: &ExperimentConfig) -> Self {
        Self {
            policy: cfg.policy.clone(),
            bmil: cfg.bmil.clone().expect("validated: bmil section present"),
        }
    }
}

impl Trainer for Bmil {
    fn name(&self) -> &'static str {
        "bmil"
    }

    fn fit(
        &self,
        input: &TrainInput,
        progress: &mut dyn FnMut(&EpochLog),
    ) -> Result<Trained, TrainError> {
        let b = &self.bmil;
        let demos = DemoTensors::new(input.demos);
        let m = &input.demos.meta;
        let bounds = StateBounds::new(&input.obs_low, &input.obs_high);
        let mut init = seed::rng(seed::derive(input.seed, "model-init"));
        let mut model = BackwardModel::new(
            m.obs_dim as i64,
            m.act_dim as i64,
            bounds,
            &b.model,
            &mut init,
        )?;
        let mut splits = seed::rng(seed::derive(input.seed, "model-splits"));
        let mut noise = seed::rng(seed::derive(input.seed, "traces"));
        let act_std = demos.act_std();
        model_based_loop(
            self.name(),
            &self.policy,
            b,
            input,
            &demos,
            progress,
            |length, _policy| {
                // line 2: the backwards model, to convergence (warm start, fresh holdout split)
                let fit = model.fit(&demos.transitions(), &mut splits)?;
                // line 3: K traces of length L back in time from every demo state
                let traces = backward_traces(
                    &model,
                    &demos.obs,
                    b.traces_per_state,
                    length,
                    &b.first_action,
                    &act_std,
                    &mut noise,
                );
                Ok((fit, traces))
            },
        )
    }

    fn restore(
        &self,
        input: &TrainInput,
        path: &std::path::Path,
    ) -> Result<Box<dyn crate::Policy>, TrainError> {
        crate::restore_policy(self.name(), &self.policy, input, path)
    }
}
