//! `just bench-eval`, funnel's side: evaluation steps per second with a policy in the loop.
//!
//! It runs episodes of a point maze from S_R starts the way `funnel eval` does
//! (`run_episodes`: every live episode stepped in lockstep, the policy called once per step
//! with all their observations) with BC's network (7-256-256-256-2, ReLU, tanh head; freshly
//! initialised, so that episodes run to the horizon and both sides do the same work), on one
//! thread, and prints one JSON line. `--dump <file>` writes instead what the Python side
//! (`crates/worker/benches/compare_eval.py`) needs to build the same env: the MJCF, the maze,
//! the agent's kinematics, the goal and the starts.
//!
//! Usage: `bench_eval [--env point-umaze] [--episodes 256] [--seed 0] [--dump file.json]`
//! (from the repository root, so that `configs/` is found).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Parser;
use funnel_envs::maze::Goal;
use funnel_envs::point_maze::PointMazeWorld;
use funnel_envs::{RolloutOptions, StartState, World, run_episodes};
use funnel_policy::TorchPolicy;
use serde_json::json;

#[derive(Parser)]
struct Args {
    /// A point-maze env id.
    #[arg(long, default_value = "point-umaze")]
    env: String,
    /// Episodes per run (S_R starts, spread over the maze's cells).
    #[arg(long, default_value_t = 256)]
    episodes: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write the env and the starts as JSON for the Python side, then exit.
    #[arg(long)]
    dump: Option<PathBuf>,
}

/// `episodes` S_R starts, cycling over the groups.
fn starts(world: &dyn World, episodes: usize, seed: u64) -> Vec<StartState> {
    let mut rng = funnel_core::seed::rng(funnel_core::seed::derive(seed, "bench-eval"));
    let groups = world.robust_groups().len();
    (0..episodes)
        .map(|i| world.sample_robust_start(i % groups, &mut rng))
        .collect()
}

fn bound(x: f64) -> serde_json::Value {
    if x.is_finite() { json!(x) } else { json!(null) }
}

fn dump(world: &PointMazeWorld, starts: &[StartState], path: &Path) -> Result<()> {
    let task = world.maze_task().context("a point maze has a maze task")?;
    let maze = &task.maze;
    let walls: Vec<[usize; 2]> = (0..maze.rows())
        .flat_map(|r| (0..maze.cols()).map(move |c| [r, c]))
        .filter(|&[r, c]| maze.is_wall(r as i64, c as i64))
        .collect();
    let goal = match &task.goal {
        Goal::Region(r) => {
            json!({"x0": bound(r.x0), "x1": bound(r.x1), "y0": bound(r.y0), "y1": bound(r.y1)})
        }
        Goal::Point { xy, radius } => json!({"point": xy, "radius": radius}),
    };
    let a = world.agent();
    let spec = world.spec();
    let doc = json!({
        "env": spec.id,
        "mjcf": world.mjcf(),
        "horizon": spec.horizon,
        "maze": {
            "rows": maze.rows(),
            "cols": maze.cols(),
            "scale": maze.scale(),
            "start_cell": [maze.start_cell().0, maze.start_cell().1],
            "walls": walls,
        },
        "agent": {
            "radius": a.radius,
            "forward_step": a.forward_step,
            "turn_step": a.turn_step,
            "velocity_limit": a.velocity_limit,
        },
        "goal": goal,
        "starts": starts.iter().map(|s| json!({"qpos": s.qpos, "qvel": s.qvel})).collect::<Vec<_>>(),
    });
    funnel_core::fs::write_atomic(path, serde_json::to_string(&doc)?.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Seconds per raw `mj_step` of the maze's model (what both sides pay alike), from the starts.
fn physics_seconds(world: &PointMazeWorld, starts: &[StartState]) -> f64 {
    let model = world.model();
    let mut data = mujoco_rs::prelude::MjData::new(model);
    let (per_start, t) = (400, Instant::now());
    for s in starts {
        s.load_into(&mut data);
        for _ in 0..per_start {
            data.step();
        }
    }
    t.elapsed().as_secs_f64() / (per_start * starts.len()) as f64
}

/// Seconds per observation row of one policy call on a batch of `rows`.
fn forward_seconds(policy: &mut TorchPolicy, rows: usize, cols: usize) -> Result<f64> {
    use funnel_envs::Actor;
    let obs = funnel_envs::Batch {
        rows,
        cols,
        data: vec![0.1; rows * cols],
    };
    let calls = 400;
    let t = Instant::now();
    for _ in 0..calls {
        policy.act(&obs).map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    Ok(t.elapsed().as_secs_f64() / (calls * rows) as f64)
}

fn main() -> Result<()> {
    let args = Args::parse();
    // the floating-point mode, logging, one thread for torch and rayon: as a job runs
    funnel_worker::cli::start(Some(1))?;
    let world = funnel_envs::load_world(&args.env, Path::new("configs"))?;
    let maze = world
        .as_any()
        .downcast_ref::<PointMazeWorld>()
        .with_context(|| format!("{} is not a point maze", args.env))?;
    let starts = starts(world.as_ref(), args.episodes, args.seed);
    if let Some(path) = &args.dump {
        return dump(maze, &starts, path);
    }
    let spec = world.spec();
    let mut rng = funnel_core::seed::rng(args.seed);
    let mut policy = TorchPolicy::new(
        "bc",
        spec.obs_dim,
        spec.act_dim,
        &[256, 256, 256],
        funnel_config::PolicyHead::Deterministic,
        &mut rng,
    );
    let t = Instant::now();
    let results = run_episodes(
        world.as_ref(),
        &mut policy,
        &starts,
        RolloutOptions::default(),
        &|_| {},
    )?;
    let seconds = t.elapsed().as_secs_f64();
    let steps: usize = results.iter().map(|r| r.steps).sum();
    let (physics, forward) = (
        physics_seconds(maze, &starts),
        forward_seconds(&mut policy, starts.len(), spec.obs_dim)?,
    );
    println!(
        "{}",
        json!({
            "impl": "funnel",
            "episodes": results.len(),
            "steps": steps,
            "seconds": seconds,
            "steps_per_s": steps as f64 / seconds,
            "physics_us_per_step": 1e6 * physics,
            "policy_us_per_row": 1e6 * forward,
        })
    );
    Ok(())
}
