//! Running funnel jobs. A job is one experiment config + one seed: collect (or load) the
//! demos, train the method, save the policy, evaluate it and the expert on the same start
//! states, and write the result ([`job::run`]). `funnel train` runs one job; the `worker`
//! binary leases jobs from the coordinator ([`runner`]), runs each in a child process
//! ([`exec`]) and reports its counts. An adversarial job (RIME and its baselines: one policy
//! across several dynamics) runs through [`adversarial::run`] and reports its grid of
//! dynamics instead.
//!
//! Invariant: a worker decides nothing about what to run; everything comes from the job's
//! config and seed, and the same config + seed give the same numbers.

pub mod adversarial;
pub mod cli;
pub mod exec;
pub mod job;
pub mod progress;
pub mod runner;

/// The rayon pool could not be sized (it was already built).
#[derive(Debug, thiserror::Error)]
#[error("cannot size the rayon pool to {threads} threads")]
pub struct ThreadsError {
    pub threads: usize,
    #[source]
    source: rayon::ThreadPoolBuildError,
}

/// Limits this process to `n` threads for both torch and rayon (the env-stepping pool).
/// Call it once, before any job runs.
pub fn limit_threads(n: usize) -> Result<(), ThreadsError> {
    let n = n.max(1);
    funnel_models::set_torch_threads(n);
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build_global()
        .map_err(|source| ThreadsError { threads: n, source })
}
