//! Robustness evaluation (BMIL paper, Eq. 1) with confidence intervals and plots.
//!
//! * [`stats`]: Wilson score intervals per proportion; mean +- t s / sqrt(n) across seeds
//!   (Student's t); the paired comparison with BC (ratio of means, bootstrap, t-test).
//! * [`robustness`]: in-distribution success over S_0 and per-group success over S_R, with
//!   start states that depend only on the eval seed (paired comparisons across actors),
//!   episodes stepped in parallel with one batched actor call per step.
//! * [`report`]: the JSON result and the human-readable table.
//! * [`cache`]: expert evaluations cached on disk (deterministic experts, same starts).
//! * [`plot`]: per-cell heat maps of maze robustness (the paper's Figure 4) and start
//!   scatters for Fetch (Figure 3).
//! * [`table`]: the Table-1-style summary over seeds, paired with BC, beside the paper.
//!
//! Invariant: evaluation never trains; it only runs actors and counts.

pub mod cache;
pub mod goals;
pub mod plot;
pub mod report;
pub mod robustness;
pub mod stats;
pub mod table;

pub use goals::{GoalEvalConfig, GoalReport, evaluate_goals, goal_cells, goals_table};
pub use report::{Counts, EvalReport, GroupCounts, Reached};
pub use robustness::{EvalConfig, EvalError, evaluate};
