//! Robustness evaluation (BMIL paper, Eq. 1) with confidence intervals and plots.
//!
//! * [`stats`]: Wilson score intervals per proportion; mean +- 1.96 s / sqrt(n) across seeds.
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
pub mod plot;
pub mod report;
pub mod robustness;
pub mod stats;
pub mod table;

pub use report::{Counts, EvalReport, GroupCounts, Reached};
pub use robustness::{EvalConfig, EvalError, evaluate};
