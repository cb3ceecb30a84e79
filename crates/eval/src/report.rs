//! Evaluation results: JSON (serde) and a human-readable table.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use crate::stats::{Z95, wilson};

/// Successes out of trials, with the rate and its Wilson 95% interval.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Counts {
    pub successes: u64,
    pub trials: u64,
    pub rate: f64,
    pub ci_low: f64,
    pub ci_high: f64,
}

impl Counts {
    pub fn new(successes: u64, trials: u64) -> Self {
        let (ci_low, ci_high) = wilson(successes, trials, Z95);
        let rate = if trials == 0 {
            0.0
        } else {
            successes as f64 / trials as f64
        };
        Self {
            successes,
            trials,
            rate,
            ci_low,
            ci_high,
        }
    }

    /// `rate% [low, high]` with one decimal.
    pub fn display(&self) -> String {
        format!(
            "{:5.1}% [{:5.1}, {:5.1}]",
            100.0 * self.rate,
            100.0 * self.ci_low,
            100.0 * self.ci_high
        )
    }
}

/// Success counts of one S_R group (a maze cell).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupCounts {
    pub label: String,
    pub cell: Option<(usize, usize)>,
    #[serde(flatten)]
    pub counts: Counts,
}

/// Trials in which the goal was reached at some step, success at the last step or not.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reached {
    pub in_distribution: Counts,
    pub robustness: Counts,
}

/// Everything one evaluation reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    pub env: String,
    pub config_hash: String,
    pub actor: String,
    /// The seed the start states were drawn from (derived from the run seed and "eval").
    pub eval_seed: u64,
    pub code_version: String,
    pub horizon: usize,
    /// Success over S_0.
    pub in_distribution: Counts,
    /// Robustness: the unweighted mean of the per-group rates. `successes`/`trials` are pooled;
    /// with equal trials per group the pooled rate equals that mean, and the interval is the
    /// Wilson interval of the pooled counts.
    pub robustness: Counts,
    pub groups: Vec<GroupCounts>,
    /// For envs that judge success at the last step (Fetch): the goal reached at any step,
    /// the paper's definition of robustness (Eq. 3, "exists t <= T"), over S_0 and S_R.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reached: Option<Reached>,
    pub episodes: u64,
    pub env_steps: u64,
    pub seconds: f64,
    /// Every S_R trial's start point and outcome, for worlds with start scatter plots (not
    /// written to JSON: 10,000 Fetch trials per report).
    #[serde(skip)]
    pub points: Vec<TrialPoint>,
}

/// Where one S_R trial started (see `World::start_point`) and whether it succeeded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrialPoint {
    pub xy: [f64; 2],
    pub success: bool,
}

impl EvalReport {
    /// A table: the two headline numbers, then per-group rates laid out on the maze grid when
    /// groups are cells.
    pub fn table(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "env {}  actor {}  eval seed {}  ({} episodes, {} env steps, {:.1} s)",
            self.env, self.actor, self.eval_seed, self.episodes, self.env_steps, self.seconds
        );
        let _ = writeln!(
            s,
            "  {:<18} {:>26}  {:>12}",
            "metric", "rate [95% CI]", "trials"
        );
        let mut rows = vec![
            ("in-distribution", &self.in_distribution),
            ("robustness", &self.robustness),
        ];
        if let Some(r) = &self.reached {
            rows.push(("reached, S_0", &r.in_distribution));
            rows.push(("reached, S_R", &r.robustness));
        }
        for (name, c) in rows {
            let _ = writeln!(
                s,
                "  {:<18} {:>26}  {:>12}",
                name,
                c.display(),
                format!("{}/{}", c.successes, c.trials)
            );
        }
        if self.reached.is_some() {
            let _ = writeln!(
                s,
                "  (reached: the goal at any step; success above is judged at step {})",
                self.horizon
            );
        }
        let cells: Vec<_> = self
            .groups
            .iter()
            .filter_map(|g| g.cell.map(|c| (c, g.counts.rate)))
            .collect();
        if !cells.is_empty() && cells.len() == self.groups.len() {
            let rows = cells.iter().map(|((r, _), _)| r).max().map_or(0, |r| r + 1);
            let cols = cells.iter().map(|((_, c), _)| c).max().map_or(0, |c| c + 1);
            let _ = writeln!(
                s,
                "  per-cell success % (rows top to bottom, '  #' = wall):"
            );
            for r in 0..rows + 1 {
                let mut line = String::from("   ");
                for c in 0..cols + 1 {
                    match cells.iter().find(|((cr, cc), _)| *cr == r && *cc == c) {
                        Some((_, rate)) => {
                            let _ = write!(line, " {:>3.0}", 100.0 * rate);
                        }
                        None => line.push_str("   #"),
                    }
                }
                let _ = writeln!(s, "{line}");
            }
        }
        s
    }
}
