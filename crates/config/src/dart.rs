//! DART's section (`[dart]`).

use serde::{Deserialize, Serialize};

use crate::error::FieldError;

/// DART hyper-parameters (Laskey et al. 2017): the demonstrator executes pi*(s) + eps,
/// eps ~ N(0, Sigma), and the label is its intended action pi*(s).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DartConfig {
    /// Iterations of collection; the first is noise-free (Sigma = 0).
    pub iterations: usize,
    /// Episodes of the noisy demonstrator per iteration.
    pub episodes_per_iteration: usize,
    /// The iterations before which Sigma is re-estimated (each needs `holdout` + 1 episodes
    /// collected before it).
    pub update_at: Vec<usize>,
    /// Episodes held out for an estimate: Sigma is the mean of (pi*(s) - pi_hat(s))(...)^T over
    /// the states of the last `holdout` episodes, pi_hat trained on the episodes before them.
    pub holdout: usize,
    /// Factor on the estimated covariance (1 = the estimate as it is).
    pub scale: f64,
    /// pi_hat's epochs as a fraction of `policy.epochs` (at least 1 epoch).
    pub estimate_fraction: f64,
}

impl Default for DartConfig {
    fn default() -> Self {
        Self {
            iterations: 20,
            episodes_per_iteration: 1,
            update_at: vec![6, 12],
            holdout: 5,
            scale: 1.0,
            estimate_fraction: 0.25,
        }
    }
}

impl DartConfig {
    /// Checks the fields; the field is named relative to the section.
    pub fn validate(&self) -> Result<(), FieldError> {
        if !(1..=1000).contains(&self.iterations) {
            return Err(FieldError::new(
                "iterations",
                format!("must be 1..=1000, got {}", self.iterations),
            ));
        }
        if !(1..=10_000).contains(&self.episodes_per_iteration) {
            return Err(FieldError::new(
                "episodes_per_iteration",
                format!("must be 1..=10000, got {}", self.episodes_per_iteration),
            ));
        }
        if self.holdout == 0 {
            return Err(FieldError::new("holdout", "must be at least 1 episode"));
        }
        for (i, &at) in self.update_at.iter().enumerate() {
            let before = at * self.episodes_per_iteration;
            if at >= self.iterations || before <= self.holdout {
                return Err(FieldError::new(
                    format!("update_at[{i}]"),
                    format!(
                        "iteration {at}: must be below iterations ({}) with more than holdout ({}) episodes before it ({before})",
                        self.iterations, self.holdout
                    ),
                ));
            }
            if i > 0 && at <= self.update_at[i - 1] {
                return Err(FieldError::new(
                    format!("update_at[{i}]"),
                    "must be increasing",
                ));
            }
        }
        if !(self.scale.is_finite() && self.scale >= 0.0) {
            return Err(FieldError::new(
                "scale",
                format!("must be a finite factor >= 0, got {}", self.scale),
            ));
        }
        if !(self.estimate_fraction > 0.0 && self.estimate_fraction <= 1.0) {
            return Err(FieldError::new(
                "estimate_fraction",
                format!("must be in (0, 1], got {}", self.estimate_fraction),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_hold_and_bad_fields_are_named() {
        DartConfig::default().validate().expect("defaults");
        let bad = |c: DartConfig| c.validate().expect_err("refused").field;
        let d = DartConfig::default();
        assert_eq!(
            bad(DartConfig {
                update_at: vec![3],
                ..d.clone()
            }),
            "update_at[0]"
        );
        assert_eq!(
            bad(DartConfig {
                update_at: vec![12, 6],
                ..d.clone()
            }),
            "update_at[1]"
        );
        assert_eq!(
            bad(DartConfig {
                update_at: vec![20],
                ..d.clone()
            }),
            "update_at[0]"
        );
        assert_eq!(
            bad(DartConfig {
                holdout: 0,
                ..d.clone()
            }),
            "holdout"
        );
        assert_eq!(
            bad(DartConfig {
                scale: -1.0,
                ..d.clone()
            }),
            "scale"
        );
        assert_eq!(
            bad(DartConfig {
                estimate_fraction: 0.0,
                ..d
            }),
            "estimate_fraction"
        );
    }
}
