//! Point-maze env steps/s against the raw `mj_step` loop on the same compiled model.
//!
//! `cargo bench -p funnel-envs --bench step` runs the criterion measurements and then prints
//! the overhead ratio, measured side by side (alternating rounds, median) in the same run.

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

use criterion::{Criterion, Throughput, criterion_group};
use funnel_envs::point_maze::PointMazeWorld;
use funnel_envs::{Env, StartState, World, load_world};
use mujoco_rs::prelude::MjData;

const STEPS: u64 = 10_000;

fn world(id: &str) -> std::sync::Arc<dyn World> {
    let configs = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs"));
    load_world(id, &configs).unwrap_or_else(|e| panic!("{e}"))
}

/// Steps the env with a fixed, wall-hitting action pattern, resetting at episode ends.
fn env_steps(env: &mut dyn Env, start: &StartState, n: u64) -> f32 {
    env.reset(start);
    let mut acc = 0.0;
    for i in 0..n {
        let turn = if (i / 50) % 2 == 0 { 0.3 } else { -0.3 };
        let step = env.step(&[1.0, turn]);
        acc += step.obs[0];
        if step.done {
            env.reset(start);
        }
    }
    acc
}

fn raw_steps(data: &mut MjData<std::sync::Arc<mujoco_rs::prelude::MjModel>>, n: u64) -> f64 {
    for _ in 0..n {
        data.step();
    }
    data.qpos()[0]
}

fn bench(c: &mut Criterion) {
    let w = world("point-umaze");
    let model = w
        .as_any()
        .downcast_ref::<PointMazeWorld>()
        .expect("a point maze")
        .model();
    let start = StartState {
        qpos: vec![0.0; 3],
        qvel: vec![0.0; 3],
    };
    let mut g = c.benchmark_group("point-umaze");
    g.throughput(Throughput::Elements(STEPS));
    g.sample_size(30);
    let mut env = w.make_env();
    g.bench_function("env.step", |b| {
        b.iter(|| black_box(env_steps(env.as_mut(), &start, STEPS)))
    });
    let mut data = MjData::new(model.clone());
    g.bench_function("raw mj_step", |b| {
        b.iter(|| black_box(raw_steps(&mut data, STEPS)))
    });
    g.finish();
}

fn ratio() {
    let w = world("point-umaze");
    let model = w
        .as_any()
        .downcast_ref::<PointMazeWorld>()
        .expect("a point maze")
        .model();
    let start = StartState {
        qpos: vec![0.0; 3],
        qvel: vec![0.0; 3],
    };
    let mut env = w.make_env();
    let mut data = MjData::new(model);
    let n = 200_000;
    let (mut env_t, mut raw_t) = (Vec::new(), Vec::new());
    for _ in 0..7 {
        let t = Instant::now();
        black_box(env_steps(env.as_mut(), &start, n));
        env_t.push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        black_box(raw_steps(&mut data, n));
        raw_t.push(t.elapsed().as_secs_f64());
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (e, r) = (median(&mut env_t), median(&mut raw_t));
    println!("\npoint-umaze, side by side ({n} steps x 7 alternating rounds, median):");
    println!("  env.step     {:>12.0} steps/s", n as f64 / e);
    println!("  raw mj_step  {:>12.0} steps/s", n as f64 / r);
    println!(
        "  env.step costs {:.2}x a raw mj_step ({:.0} ns overhead per step)",
        e / r,
        (e - r) / n as f64 * 1e9
    );
}

criterion_group!(benches, bench);

fn main() {
    funnel_core::numerics::init();
    benches();
    Criterion::default().configure_from_args().final_summary();
    ratio();
}
