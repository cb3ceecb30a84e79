//! SAC's gradient steps against the machine's matmul rate, measured in one run: a real SAC
//! run on an env (default Hopper, CleanRL's settings) acts at random for one update, then
//! trains; the gradient part of each update (its seconds minus acting and env steps) gives
//! gradient steps/s, set against the multiply-adds a step does and a 1024^3 sgemm measured
//! just before. `just bench-sac [--env hopper] [--updates 5] [--threads 1]`.
//!
//! Multiply-adds per batch row of one gradient step, p = the actor's MLP, q = one Q net's
//! (a backward pass counted as twice its forward; the actor steps once per Q step on
//! average, with `policy_frequency` steps every `policy_frequency` Q steps):
//! target: actor p + two target Qs 2q; Q loss: 2q forward + 4q backward; actor loss: 3p + 2q
//! forward + 2q backward to the action; temperature: p. Total 5p + 12q.

use std::path::Path;

use clap::Parser;
use funnel_config::rl::RlConfig;
use funnel_models::speed::{mlp_macs, sgemm_gflops};
use funnel_rl::sac::Sac;

#[derive(Debug, Parser)]
struct Args {
    /// The env (configs/envs/<env>.toml).
    #[arg(long, default_value = "hopper")]
    env: String,
    /// Timed updates of 1,000 steps (one gradient step each) after the random one.
    #[arg(long, default_value_t = 5)]
    updates: u64,
    /// Threads of torch and rayon.
    #[arg(long, default_value_t = 1)]
    threads: usize,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    anyhow::ensure!(args.updates > 0, "--updates must be at least 1");
    funnel_models::set_torch_threads(args.threads);
    rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads)
        .build_global()?;
    let world = funnel_envs::load_shipped(&args.env)?;
    let text = format!(
        "env = \"{}\"\nalgorithm = \"sac\"\ntotal_steps = {}\n[sac]\nlearning_starts = 1000\nsteps_per_update = 1000\n",
        args.env,
        1000 * (args.updates + 1)
    );
    let cfg = RlConfig::parse(&text, Path::new("bench.toml"))?;
    let sac_cfg = cfg.sac().cloned().unwrap_or_default();
    let spec = world.spec().clone();
    let (od, ad) = (spec.obs_dim as i64, spec.act_dim as i64);
    let h: Vec<i64> = sac_cfg.hidden.iter().map(|&w| w as i64).collect();
    let p = mlp_macs(od, &h, 2 * ad);
    let q = mlp_macs(od + ad, &h, 1);
    let flops_per_step = 2.0 * sac_cfg.batch_size as f64 * (5.0 * p + 12.0 * q);

    let sgemm = sgemm_gflops();
    let mut run = Sac::new(world, &sac_cfg, cfg.total_steps, 0);
    let _random = run.train_update();
    let mut grad_seconds = 0.0;
    let mut act_seconds = 0.0;
    let mut steps = 0.0;
    for _ in 0..args.updates {
        let log = run.train_update();
        grad_seconds += log.seconds - log.rollout_seconds;
        act_seconds += log.rollout_seconds;
        steps += 1000.0;
    }
    let rate = steps / grad_seconds;
    let gflops = rate * flops_per_step / 1e9;
    println!(
        "SAC on {} (batch {}, hidden {:?}, {} thread(s)): {:.0} gradient steps/s ({:.2} ms each, {:.0} MFLOP), {:.1} GFLOP/s = {:.0}% of sgemm ({sgemm:.1} GFLOP/s); acting and env steps {:.0} µs/step; {:.0} env steps/s overall",
        args.env,
        sac_cfg.batch_size,
        sac_cfg.hidden,
        args.threads,
        rate,
        1e3 / rate,
        flops_per_step / 1e6,
        gflops,
        100.0 * gflops / sgemm,
        1e6 * act_seconds / steps,
        steps / (grad_seconds + act_seconds)
    );
    Ok(())
}
