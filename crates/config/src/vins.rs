//! VINS's section (`[vins]`).

use serde::{Deserialize, Serialize};

use crate::error::FieldError;

/// VINS hyper-parameters (methods.md defaults for point mazes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VinsConfig {
    /// Passes over the demos for the value function.
    pub value_epochs: usize,
    /// Passes over the demos for the dynamics model.
    pub model_epochs: usize,
    pub value_batch_size: usize,
    pub model_batch_size: usize,
    pub value_hidden: Vec<i64>,
    pub model_hidden: Vec<i64>,
    pub value_lr: f64,
    pub model_lr: f64,
    pub model_weight_decay: f64,
    pub max_grad_norm: f64,
    pub gamma: f64,
    pub tau: f64,
    /// Reward of the transition that reaches the goal (all others get 0).
    pub goal_reward: f64,
    pub ns_coef: f64,
    pub n_perturb: usize,
    pub n_interpolations: usize,
    /// Observation dimensions perturbed for negative samples, and the scale k of the noise.
    pub perturb_dims: Vec<usize>,
    pub perturb_scale: f64,
    /// Candidate actions per state and their spread around the BC prior.
    pub candidates: usize,
    pub alpha: f64,
    /// Copies of every demo transition in the data the value and dynamics passes go over (the
    /// reference's `demonstration.repeat`: 10 on Fetch, so an epoch is 10x as many steps).
    pub repeat: usize,
}

impl Default for VinsConfig {
    fn default() -> Self {
        Self {
            value_epochs: 8000,
            model_epochs: 1500,
            value_batch_size: 256,
            model_batch_size: 256,
            value_hidden: vec![256, 256],
            model_hidden: vec![500, 500],
            value_lr: 3e-4,
            model_lr: 3e-3,
            model_weight_decay: 1e-5,
            max_grad_norm: 2.0,
            gamma: 0.99,
            tau: 5e-4,
            goal_reward: 1.0,
            ns_coef: 5.0,
            n_perturb: 2,
            n_interpolations: 6,
            perturb_dims: vec![0, 1],
            perturb_scale: 0.5,
            candidates: 500,
            alpha: 0.05,
            repeat: 1,
        }
    }
}

impl VinsConfig {
    /// Checks the fields (and `perturb_dims` against `obs_dim` when it is known); the field
    /// is named relative to the section.
    pub fn validate(&self, obs_dim: Option<usize>) -> Result<(), FieldError> {
        for (f, v) in [
            ("value_batch_size", self.value_batch_size),
            ("model_batch_size", self.model_batch_size),
            ("candidates", self.candidates),
            ("repeat", self.repeat),
        ] {
            if v == 0 {
                return Err(FieldError::new(f, "must be at least 1"));
            }
        }
        for (f, v) in [
            ("value_lr", self.value_lr),
            ("model_lr", self.model_lr),
            ("max_grad_norm", self.max_grad_norm),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(FieldError::new(
                    f,
                    format!("must be a positive number, got {v}"),
                ));
            }
        }
        if !(0.0..=1.0).contains(&self.gamma) || !(0.0..=1.0).contains(&self.tau) {
            return Err(FieldError::new("gamma/tau", "must be in [0, 1]"));
        }
        if let (Some(d), Some(&bad)) = (
            obs_dim,
            self.perturb_dims.iter().find(|&&i| Some(i) >= obs_dim),
        ) {
            return Err(FieldError::new(
                "perturb_dims",
                format!("dimension {bad} does not exist (observations have {d})"),
            ));
        }
        Ok(())
    }
}
