//! What the RL tests share: the real Hopper, run options, a callback that never stops.

use std::ops::ControlFlow;
use std::path::Path;
use std::sync::Arc;

use funnel_config::rl::RlConfig;
use funnel_envs::World;
use funnel_rl::run::{self, RunOptions};

pub fn hopper() -> Arc<dyn World> {
    funnel_envs::load_shipped("hopper").expect("hopper")
}

/// A run of `config` with `seed` into `out`, its state saved after every update.
pub fn options(config: RlConfig, seed: u64, out: &Path) -> RunOptions {
    RunOptions {
        config,
        seed,
        out: out.to_path_buf(),
        checkpoint_every: 1,
        init: None,
    }
}

pub fn go(_: &run::Progress) -> ControlFlow<()> {
    ControlFlow::Continue(())
}
