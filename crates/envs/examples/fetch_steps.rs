//! Times `steps` env steps of a Fetch task from S_0 with a fixed action pattern (reset at the
//! horizon) and prints one JSON line. Used by `crates/envs/benches/compare_fetch_step.py`
//! (`just bench-fetch`), which runs the same loop in the gymnasium-robotics Python env.
//!
//! Usage: fetch_steps <env id> <steps>

use std::time::Instant;

use funnel_envs::load_world;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    funnel_core::numerics::init();
    let args: Vec<String> = std::env::args().collect();
    let (Some(id), Some(steps)) = (args.get(1), args.get(2)) else {
        return Err("usage: fetch_steps <env id> <steps>".into());
    };
    let steps: usize = steps.parse()?;
    let world = load_world(id, &funnel_core::paths::configs_dir())?;
    let start = world.sample_train_start(&mut funnel_core::seed::rng(0));
    let mut env = world.make_env();
    env.reset(&start);
    let mut acc = 0.0f64;
    let t = Instant::now();
    for i in 0..steps {
        // the same pattern as the Python side: a slow circle, fingers alternating
        let phase = i as f32 * 0.1;
        let step = env.step(&[
            phase.cos(),
            phase.sin(),
            0.2 * (phase * 0.5).sin(),
            if i % 20 < 10 { 1.0 } else { -1.0 },
        ]);
        acc += f64::from(step.obs[0]);
        if step.done {
            env.reset(&start);
        }
    }
    let secs = t.elapsed().as_secs_f64();
    println!(
        "{{\"impl\": \"funnel\", \"steps\": {steps}, \"seconds\": {secs}, \"checksum\": {acc}}}"
    );
    Ok(())
}
