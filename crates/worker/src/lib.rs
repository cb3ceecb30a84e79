//! Running funnel jobs. A job is one experiment config + one seed: collect (or load) the
//! demos, train the method, save the policy, evaluate it and the expert on the same start
//! states, and write the result ([`job::run`]). `funnel train` runs one job; the sweep worker
//! (with the coordinator, later) leases jobs and reports their counts.
//!
//! Invariant: a job decides nothing about what to run; everything comes from its config and
//! seed, and the same config + seed give the same numbers.

pub mod job;

/// Limits this process to `n` threads for both torch and rayon (the env-stepping pool).
/// Call it once, before any job runs.
pub fn limit_threads(n: usize) -> Result<(), String> {
    let n = n.max(1);
    funnel_models::set_torch_threads(n);
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build_global()
        .map_err(|e| format!("cannot size the rayon pool to {n} threads: {e}"))
}
