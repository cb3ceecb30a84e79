//! Times one policy gradient step of the 3 x 256 MLP policy (batch 256, tanh + MSE) with
//! funnel's fused Adam and with libtorch's Adam, and
//! a large matmul in tch, and prints the result as one JSON line. Run by
//! `crates/models/benches/compare_policy_step.py` (`just bench-python`), which times the same
//! step in PyTorch in the same run and prints the ratio.
//!
//! Usage: `policy_step [steps] [obs_dim] [act_dim]`.

use std::time::Instant;

use funnel_core::seed;
use funnel_models::adam::Adam;
use funnel_models::policy::{PolicyHead, PolicyNet};
use funnel_models::random::{init_var_store, uniform};
use tch::nn::{self, OptimizerConfig};
use tch::{Device, Tensor};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    funnel_core::numerics::init();
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse())
        .collect::<Result<_, _>>()?;
    let steps = args.first().copied().unwrap_or(2000);
    let (obs_dim, act_dim) = (
        args.get(1).copied().unwrap_or(7) as i64,
        args.get(2).copied().unwrap_or(2) as i64,
    );
    let batch = 256i64;
    let mut rng = seed::rng(0);
    let vs = nn::VarStore::new(Device::Cpu);
    let net = PolicyNet::new(
        &vs.root(),
        obs_dim,
        act_dim,
        &[256, 256, 256],
        PolicyHead::Deterministic,
    );
    init_var_store(&vs, &mut rng);
    let obs = uniform(&mut rng, &[batch, obs_dim], -1.0, 1.0);
    let act = uniform(&mut rng, &[batch, act_dim], -1.0, 1.0);
    // funnel's fused Adam, then libtorch's per-tensor Adam on the same net, timed alike
    let mut fused = Adam::new(&vs, 3e-4, 0.0);
    let step_s = time_steps(steps, || fused.backward_step(&net.loss(&obs, &act)));
    let mut torch = nn::Adam::default().build(&vs, 3e-4)?;
    let torch_step_s = time_steps(steps, || torch.backward_step(&net.loss(&obs, &act)));

    let n = 1024i64;
    let a = uniform(&mut rng, &[n, n], -1.0, 1.0);
    let b = uniform(&mut rng, &[n, n], -1.0, 1.0);
    let _ = a.matmul(&b);
    let reps = 20;
    let t = Instant::now();
    let mut acc = Tensor::zeros([n, n], (tch::Kind::Float, Device::Cpu));
    for _ in 0..reps {
        acc = a.matmul(&b);
    }
    let _ = acc.sum(tch::Kind::Float).double_value(&[]);
    let mm_s = t.elapsed().as_secs_f64() / reps as f64;
    let mm_gflops = 2.0 * (n * n * n) as f64 / mm_s / 1e9;
    println!(
        "{{\"impl\": \"tch\", \"steps\": {steps}, \"step_us\": {:.3}, \"libtorch_adam_step_us\": {:.3}, \"matmul_gflops\": {:.2}, \"threads\": {}}}",
        step_s * 1e6,
        torch_step_s * 1e6,
        mm_gflops,
        tch::get_num_threads()
    );
    Ok(())
}

/// Seconds per call of `step`, after 100 calls of warm-up.
fn time_steps(steps: usize, mut step: impl FnMut()) -> f64 {
    for _ in 0..100 {
        step();
    }
    let t = Instant::now();
    for _ in 0..steps {
        step();
    }
    t.elapsed().as_secs_f64() / steps as f64
}
