//! `funnel inspect-demos`: check a demo file against its env and summarise it.

use std::path::PathBuf;

use anyhow::Result;
use funnel_experts::demos::DemoSet;

use super::Context;

/// Check a demo file against an env and summarise it.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The demo file.
    file: PathBuf,
    /// Env id it must belong to (default: the one it names).
    #[arg(long)]
    env: Option<String>,
    /// Also print the episode length range and mean, and per-dimension action statistics.
    #[arg(long)]
    stats: bool,
}

impl Args {
    pub fn run(self, ctx: &Context) -> Result<()> {
        let (file, env, stats) = (self.file.as_path(), self.env.as_deref(), self.stats);

        let set = DemoSet::load(file)?;
        let id = env.unwrap_or(&set.meta.env).to_string();
        let world = ctx.load(&id)?;
        set.check_env(world.spec(), file)?;
        let m = &set.meta;
        println!(
            "{}: env {} (config {}), expert {}, seed {}, code {}",
            file.display(),
            m.env,
            m.config_hash,
            m.expert,
            m.seed,
            m.code_version
        );
        println!(
            "  {} episodes, {} transitions, obs_dim {}, act_dim {}: valid for env '{id}'",
            m.episodes,
            set.len(),
            m.obs_dim,
            m.act_dim
        );
        if let Some(s) = stats.then(|| set.stats()).flatten() {
            let (min, max) = (s.lengths.iter().min(), s.lengths.iter().max());
            if let (Some(min), Some(max)) = (min, max) {
                let mean = s.lengths.iter().sum::<usize>() as f64 / s.lengths.len() as f64;
                println!("  episode length: min {min}, mean {mean:.1}, max {max}");
            }
            println!(
                "  {:<6} {:>8} {:>8} {:>8} {:>8} {:>8} {:>10}",
                "action", "mean", "std", "min", "max", "mean |a|", "at bound %"
            );
            for (j, a) in s.actions.iter().enumerate() {
                println!(
                    "  a{j:<5} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>10.1}",
                    a.mean,
                    a.std,
                    a.min,
                    a.max,
                    a.mean_abs,
                    100.0 * a.at_bound
                );
            }
        }
        Ok(())
    }
}
