//! DAgger's section (`[dagger]`).

use serde::{Deserialize, Serialize};

use crate::error::FieldError;

/// How often round `i` (0 = the demos) executes the expert's action instead of the learner's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum BetaSchedule {
    /// beta_i = max(0, 1 - i / rounds): from 1 down to 0 over `rounds` rounds (the `imitation`
    /// library's default ramps down over 15).
    Linear { rounds: usize },
    /// beta_1 = start, squared every later round (DART's DAgger baseline: 0.5, 0.25, 0.0625...).
    Squared { start: f64 },
}

impl BetaSchedule {
    /// beta of round `round` (0 = the demos, always 1).
    pub fn at(self, round: usize) -> f64 {
        if round == 0 {
            return 1.0;
        }
        match self {
            BetaSchedule::Linear { rounds } => (1.0 - round as f64 / rounds as f64).max(0.0),
            BetaSchedule::Squared { start } => {
                let mut b = start;
                for _ in 1..round {
                    b *= b;
                }
                b
            }
        }
    }
}

/// DAgger hyper-parameters. The policy's gradient steps (`policy.epochs` x
/// `policy.steps_per_epoch`, as every method) are split evenly over the rounds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaggerConfig {
    /// Rounds, the first on the demos alone; each later one first collects
    /// `episodes_per_round` episodes from S_0 starts with the beta mixture, labels every state
    /// they visit with the expert and adds them to the data.
    pub rounds: usize,
    pub episodes_per_round: usize,
    pub beta: BetaSchedule,
}

impl Default for DaggerConfig {
    fn default() -> Self {
        Self {
            rounds: 10,
            episodes_per_round: 20,
            beta: BetaSchedule::Linear { rounds: 15 },
        }
    }
}

impl DaggerConfig {
    /// Checks the fields; the field is named relative to the section (`rounds`, `beta.start`).
    pub fn validate(&self) -> Result<(), FieldError> {
        if !(1..=1000).contains(&self.rounds) {
            return Err(FieldError::new(
                "rounds",
                format!("must be 1..=1000, got {}", self.rounds),
            ));
        }
        if !(1..=100_000).contains(&self.episodes_per_round) {
            return Err(FieldError::new(
                "episodes_per_round",
                format!("must be 1..=100000, got {}", self.episodes_per_round),
            ));
        }
        match self.beta {
            BetaSchedule::Linear { rounds: 0 } => {
                Err(FieldError::new("beta.rounds", "must be at least 1"))
            }
            BetaSchedule::Squared { start } if !(0.0..=1.0).contains(&start) => Err(
                FieldError::new("beta.start", format!("must be in [0, 1], got {start}")),
            ),
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_schedules_of_the_two_papers() {
        let lin = BetaSchedule::Linear { rounds: 15 };
        assert_eq!(lin.at(0), 1.0);
        assert!((lin.at(3) - 0.8).abs() < 1e-12);
        assert_eq!(lin.at(15), 0.0);
        assert_eq!(lin.at(20), 0.0);
        let sq = BetaSchedule::Squared { start: 0.5 };
        let got: Vec<f64> = (0..5).map(|i| sq.at(i)).collect();
        assert_eq!(got, [1.0, 0.5, 0.25, 0.0625, 0.00390625]);
    }

    #[test]
    fn bad_fields_are_named() {
        let bad = |c: DaggerConfig| c.validate().expect_err("refused").field;
        let d = DaggerConfig::default();
        assert_eq!(
            bad(DaggerConfig {
                rounds: 0,
                ..d.clone()
            }),
            "rounds"
        );
        assert_eq!(
            bad(DaggerConfig {
                episodes_per_round: 0,
                ..d.clone()
            }),
            "episodes_per_round"
        );
        assert_eq!(
            bad(DaggerConfig {
                beta: BetaSchedule::Squared { start: 1.5 },
                ..d.clone()
            }),
            "beta.start"
        );
        assert_eq!(
            bad(DaggerConfig {
                beta: BetaSchedule::Linear { rounds: 0 },
                ..d
            }),
            "beta.rounds"
        );
    }
}
