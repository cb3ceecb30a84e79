//! Small valid inputs for the store and the service: a sweep of six tiny jobs and the report
//! a worker would send. Used by this crate's store tests and the report tests of `funnel`;
//! nothing in the coordinator itself calls them.

use funnel_proto::v1;

use crate::sweep;

/// Six tiny jobs: BC and BMIL on point-umaze, seeds 0-2, budget 0.01, two attempts, leases
/// of 10 s.
pub const SWEEP: &str = r#"
name = "s"
envs = ["point-umaze"]
methods = ["bc", "bmil"]
seeds = [0, 1, 2]
budget = 0.01
max_attempts = 2
lease_seconds = 10
"#;

/// The plan of `text` with the checkout's configs; panics when it does not plan.
pub fn plan(text: &str) -> sweep::SweepPlan {
    sweep::plan(text, "s.toml", &funnel_core::paths::configs_dir()).expect("plan")
}

/// Counts of `robust` successes over two cells of `trials_per_cell` trials (10 of 10 from
/// S_0).
pub fn counts(robust: u64, trials_per_cell: u64) -> v1::Counts {
    // two cells splitting the successes
    let a = robust / 2;
    v1::Counts {
        in_dist_successes: 10,
        in_dist_trials: 10,
        robust_successes: robust,
        robust_trials: 2 * trials_per_cell,
        cells: vec![
            v1::Cell {
                group: "0,1".into(),
                successes: a,
                trials: trials_per_cell,
            },
            v1::Cell {
                group: "0,2".into(),
                successes: robust - a,
                trials: trials_per_cell,
            },
        ],
    }
}

/// The report a worker sends for `lease`: `robust` of 100 S_R successes, the expert 99.
pub fn report(lease: &str, worker: &str, robust: u64) -> v1::ReportResultRequest {
    v1::ReportResultRequest {
        lease_id: lease.into(),
        worker_id: worker.into(),
        policy: Some(counts(robust, 50)),
        expert: Some(counts(99, 50)),
        losses: Some(v1::LossSummary {
            epochs: 8,
            policy_steps: 2000,
            model_steps: 0,
            final_policy_loss: 0.01,
        }),
        timings: Some(v1::Timings {
            train_seconds: 1.0,
            eval_seconds: 1.0,
            total_seconds: 2.0,
        }),
        code_version: "test".into(),
        env_config_hash: "h".into(),
        artifacts: "nowhere".into(),
        result_json: "{}".into(),
        grid: None,
    }
}

/// Six tiny jobs of both kinds: BC on point-umaze, RIME and GAIL-mixture on the Hopper
/// gravity study, seeds 0-1, budget 0.01.
pub const MIXED_SWEEP: &str = r#"
name = "m"
envs = ["point-umaze"]
studies = ["hopper-gravity-2"]
methods = ["bc", "rime", "gail-mixture"]
seeds = [0, 1]
budget = 0.01
max_attempts = 2
lease_seconds = 10
"#;

/// The report of an adversarial job for `lease`: a 1-D gravity grid whose cells' mean
/// returns are `returns` (scales 0.5, 0.6, ...).
pub fn grid_report(lease: &str, worker: &str, returns: &[f64]) -> v1::ReportResultRequest {
    let cells: Vec<v1::GridCell> = returns
        .iter()
        .enumerate()
        .map(|(i, &r)| v1::GridCell {
            gravity_scale: 0.5 + 0.1 * i as f64,
            mass_scale: 0.0,
            episodes: 2,
            return_mean: r,
            return_std: 1.0,
            return_min: r - 1.0,
            return_max: r + 1.0,
            length_mean: 1000.0,
        })
        .collect();
    let mean = returns.iter().sum::<f64>() / returns.len().max(1) as f64;
    let min = returns.iter().copied().fold(f64::INFINITY, f64::min);
    v1::ReportResultRequest {
        lease_id: lease.into(),
        worker_id: worker.into(),
        policy: None,
        expert: None,
        losses: None,
        timings: Some(v1::Timings {
            train_seconds: 1.0,
            eval_seconds: 1.0,
            total_seconds: 2.0,
        }),
        code_version: "test".into(),
        env_config_hash: "h".into(),
        artifacts: "nowhere".into(),
        result_json: "{}".into(),
        grid: Some(v1::DynamicsGrid {
            env: "hopper".into(),
            parameters: vec!["gravity".into()],
            cells,
            mean,
            min,
            env_steps: 4096,
            updates: 2,
        }),
    }
}
