//! How a dynamics model is trained (`[bmil.model]`).

use serde::{Deserialize, Serialize};

use crate::error::FieldError;

/// How a probabilistic net bounds its raw log-variance head between the learnable limits
/// `min` and `max` (see `funnel_models::prob`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LogvarBound {
    /// `min + softplus(lv - min)`: between the two limits.
    #[default]
    Soft,
    /// `min - softplus(lv - min)`, as the reference computes it: below `min`, which then acts
    /// as a per-dimension ceiling.
    Reference,
}

/// How a dynamics model is trained (methods.md defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelTrainConfig {
    /// Hidden widths of each probabilistic net (4 x 256; the last hidden layer is linear).
    pub hidden: Vec<i64>,
    pub lr: f64,
    pub weight_decay: f64,
    pub batch_size: usize,
    /// Fraction of the data held out each call.
    pub holdout_ratio: f64,
    /// Relative holdout improvement that counts as progress.
    pub improvement_threshold: f64,
    /// Passes without progress tolerated before stopping (stop after more than this many).
    pub patience: usize,
    /// Hard cap on passes per call (a guard; convergence normally stops far earlier).
    pub max_passes: usize,
    /// Copies of every transition in the training data (the reference's
    /// `demonstration.repeat`, 10 on Fetch): a pass takes `repeat` times as many steps, and
    /// the holdout split is drawn over the copies, as the reference drew it from its buffer.
    #[serde(default = "one")]
    pub repeat: usize,
    /// How the nets bound their log-variance: `"soft"` (between the learnable limits, the
    /// default) or `"reference"` (the reference's `min - softplus(lv - min)`, which keeps it
    /// below the lower limit).
    #[serde(default)]
    pub logvar_bound: LogvarBound,
    /// Clamp the predicted means to the bounds in the training loss too, as the reference
    /// does (default). Off: the loss sees the raw means, so a mean past a bound still gets a
    /// gradient; sampling and the holdout error clamp either way.
    #[serde(default = "yes")]
    pub clamp_in_training: bool,
}

fn yes() -> bool {
    true
}

fn one() -> usize {
    1
}

impl Default for ModelTrainConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256, 256, 256],
            lr: 1e-3,
            weight_decay: 1e-5,
            batch_size: 256,
            holdout_ratio: 0.2,
            improvement_threshold: 1e-3,
            patience: 3,
            max_passes: 500,
            repeat: 1,
            logvar_bound: LogvarBound::Soft,
            clamp_in_training: true,
        }
    }
}

impl ModelTrainConfig {
    /// Checks the fields; the field is named relative to the section (`hidden`, `lr`, ...).
    pub fn validate(&self) -> Result<(), FieldError> {
        if self.hidden.iter().any(|&h| h <= 0) {
            return Err(FieldError::new(
                "hidden",
                format!("widths must be positive, got {:?}", self.hidden),
            ));
        }
        if !(self.holdout_ratio > 0.0 && self.holdout_ratio < 1.0) {
            return Err(FieldError::new(
                "holdout_ratio",
                format!("must be in (0, 1), got {}", self.holdout_ratio),
            ));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(FieldError::new(
                "lr",
                format!("must be a positive number, got {}", self.lr),
            ));
        }
        for (field, v) in [
            ("batch_size", self.batch_size),
            ("max_passes", self.max_passes),
            ("repeat", self.repeat),
        ] {
            if v == 0 {
                return Err(FieldError::new(field, "must be at least 1"));
            }
        }
        Ok(())
    }
}
