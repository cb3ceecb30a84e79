//! `funnel envs`: the envs of the configs directory, each checked by loading it.

use anyhow::Result;

use super::Context;

/// List the envs defined in the configs directory.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Also list each env's observation components by label (what `[learner] hide` names).
    #[arg(long)]
    labels: bool,
}

impl Args {
    pub fn run(self, ctx: &Context) -> Result<()> {
        let configs = &ctx.configs;

        let ids = funnel_envs::available_envs(configs);
        if ids.is_empty() {
            anyhow::bail!("no env configs in {}", configs.join("envs").display());
        }
        for id in ids {
            match funnel_envs::load_world(&id, configs) {
                Ok(w) => {
                    let s = w.spec();
                    println!(
                        "{id:<22} obs {:>2}  act {}  horizon {:>4}  {:?}  S_R groups {}",
                        s.obs_dim,
                        s.act_dim,
                        s.horizon,
                        s.success_rule,
                        w.robust_groups().len()
                    );
                    if self.labels {
                        println!("{:<22} observation: {}", "", s.obs_labels.join(", "));
                    }
                }
                Err(e) => println!("{id:<22} INVALID: {e}"),
            }
        }
        Ok(())
    }
}
