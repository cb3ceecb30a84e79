//! `funnel adversarial train`: one run of an adversarial method of imitation across dynamics
//! (RIME, GAIL-single, GAIL-mixture, OMME, RIME+WSD, BC on the pooled demos) on a study
//! (`configs/studies/<study>.toml`), with a progress bar, resumable.

use std::path::PathBuf;

use anyhow::{Context as _, Result};
use funnel_adversarial::run::{self, RunOptions};
use funnel_config::adversarial::{AdversarialConfig, AdversarialMethod};

use super::Context;

/// Adversarial imitation across dynamics: one policy for every sampled env.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: AdversarialCommand,
}

#[derive(Debug, clap::Subcommand)]
enum AdversarialCommand {
    /// Train from a config into a directory (run again to resume or to see the result).
    Train(TrainArgs),
    /// Evaluate a trained run over its config's grid of dynamics: grid.{json,csv,png}.
    Grid(GridArgs),
    /// One plot of the 1-D grids of several evaluated runs (return against the scale).
    Plot(PlotArgs),
}

#[derive(Debug, clap::Args)]
struct PlotArgs {
    /// Run directories holding grid.json (from `funnel adversarial grid`): a line per run.
    #[arg(long, num_args = 1.., required_unless_present = "db", conflicts_with = "db")]
    runs: Vec<PathBuf>,
    /// A results store instead: a line per study and method, each cell's return averaged
    /// over the seeds (the 1-D grids of its adversarial runs).
    #[arg(long)]
    db: Option<PathBuf>,
    /// Only this sweep of the store (its name or id).
    #[arg(long, requires = "db")]
    sweep: Option<String>,
    /// The PNG to write.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Debug, clap::Args)]
struct GridArgs {
    /// A finished run directory of `funnel adversarial train`.
    #[arg(long)]
    run: PathBuf,
    /// Episodes per grid cell instead of the config's `eval.episodes`.
    #[arg(long)]
    episodes: Option<usize>,
    /// Seed of the episodes' starts (the same in every cell).
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

#[derive(Debug, clap::Args)]
struct TrainArgs {
    /// The study (configs/studies/<study>.toml), or a whole config that names its method.
    #[arg(long)]
    config: PathBuf,
    /// The method that runs the study: rime, rime-wsd, omme, gail-mixture, gail-single or
    /// bc-pooled (needed unless the config names it).
    #[arg(long)]
    method: Option<AdversarialMethod>,
    /// Run seed: drives the demos, initialisation, actions, minibatches and starts.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output directory (default: runs/adversarial/<method>-<study>-seed<seed>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Env steps per sampled env instead of the config's `steps_per_env` (a short run).
    #[arg(long)]
    steps_per_env: Option<u64>,
    /// Write the resume state every this many updates.
    #[arg(long, default_value_t = 10)]
    checkpoint_every: usize,
}

impl Args {
    pub fn run(self, ctx: &Context) -> Result<()> {
        match self.command {
            AdversarialCommand::Train(a) => a.run(ctx),
            AdversarialCommand::Grid(a) => a.run(ctx),
            AdversarialCommand::Plot(a) => a.run(),
        }
    }
}

impl TrainArgs {
    fn run(self, ctx: &Context) -> Result<()> {
        let mut config = AdversarialConfig::load_study(&self.config, self.method)?;
        if let Some(steps) = self.steps_per_env {
            anyhow::ensure!(steps > 0, "--steps-per-env must be at least 1");
            config.steps_per_env = steps;
        }
        anyhow::ensure!(
            self.checkpoint_every > 0,
            "--checkpoint-every must be at least 1"
        );
        let stem = self
            .config
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "study".into());
        let out = self.out.unwrap_or_else(|| {
            PathBuf::from(format!(
                "runs/adversarial/{}-{stem}-seed{}",
                config.method, self.seed
            ))
        });
        let worlds = config
            .envs
            .iter()
            .map(|e| ctx.load(e))
            .collect::<Result<Vec<_>>>()?;
        let opts = RunOptions {
            config,
            seed: self.seed,
            out: out.clone(),
            checkpoint_every: self.checkpoint_every,
            checkpoint_seconds: None,
            experts_dir: funnel_core::paths::experts_dir(),
        };
        let total = opts.config.steps_per_env * opts.config.envs.len() as u64;
        let mut progress = super::rl::UpdateProgress::new(total);
        let mut on_update = |p: &funnel_rl::run::Progress| {
            let d = |k: &str| p.log.stats.get(k).copied().unwrap_or(f64::NAN);
            progress.update(
                p,
                &format!(
                    "D(expert) {:.2} D(policy) {:.2}",
                    d("d_expert"),
                    d("d_policy")
                ),
            );
            std::ops::ControlFlow::Continue(())
        };
        let outcome = run::train(worlds, &opts, &mut on_update)
            .with_context(|| format!("training into {}", out.display()))?;
        progress.finish();
        let log = &outcome.log;
        super::rl::print_outcome(
            &out,
            outcome.already_done,
            outcome.resumed_from,
            &log.config_hash,
            log.seed,
        );
        println!(
            "{} on {} (seed {}): {} env steps in {} updates, {:.0} s ({:.0} steps/s)",
            log.method,
            log.envs.join(" + "),
            log.seed,
            log.steps,
            log.updates,
            log.seconds,
            log.steps_per_second
        );
        for (env, e) in log.envs.iter().zip(&log.eval) {
            println!(
                "  {env}: mean action, {} episodes: return {:.1} +- {:.1} (min {:.1}), length {:.0}",
                e.episodes, e.return_mean, e.return_std, e.return_min, e.length_mean
            );
        }
        println!(
            "  wrote {}/{{policy.safetensors, curve.csv, train_log.json, demos/}}",
            out.display()
        );
        Ok(())
    }
}

impl GridArgs {
    fn run(self, ctx: &Context) -> Result<()> {
        let log_path = self.run.join(run::LOG_FILE);
        let text = std::fs::read_to_string(&log_path).with_context(|| {
            format!(
                "reading {} (is {} a finished `funnel adversarial train` run?)",
                log_path.display(),
                self.run.display()
            )
        })?;
        let log: run::TrainLog = serde_json::from_str(&text)
            .with_context(|| format!("parsing {}", log_path.display()))?;
        let config = AdversarialConfig::parse(&log.config, &log_path)?;
        let mut eval = config.eval.clone();
        if let Some(n) = self.episodes {
            anyhow::ensure!(n > 0, "--episodes must be at least 1");
            eval.episodes = n;
        }
        let cells = funnel_adversarial::grid::cells(&eval).len();
        let bar = funnel_worker::progress::bar(cells as u64, "grid cells");
        let grid = funnel_adversarial::grid::evaluate(
            &self.run.join(run::POLICY_FILE),
            &eval,
            &ctx.configs,
            self.seed,
            &|done, _| bar.set_position(done as u64),
        )?;
        bar.finish_and_clear();
        funnel_worker::adversarial::write_grid(&self.run, &log.method, &log.envs, log.seed, &grid)?;
        println!(
            "{} over {} cells of {} ({} episodes each): mean {:.1}, min {:.1}",
            log.method,
            grid.cells.len(),
            grid.env,
            eval.episodes,
            grid.mean,
            grid.min
        );
        println!("  wrote {}/grid.{{json,csv,png}}", self.run.display());
        Ok(())
    }
}

/// A study and method of a store's 1-D adversarial runs: the parameter its grid scales and
/// each scale's return averaged over the seeds (the fewest seeds of any scale).
struct StoreLine {
    label: String,
    parameter: String,
    points: Vec<(f64, f64)>,
    seeds: i64,
}

/// The lines of a store's 1-D adversarial runs (of one sweep, by name or id, or of all).
async fn store_lines(db: &std::path::Path, sweep: Option<&str>) -> Result<Vec<StoreLine>> {
    let pool = crate::report::open_read_only(db).await?;
    anyhow::ensure!(
        crate::report::has_grid_runs(&pool).await?,
        "{} holds no adversarial runs (a store from before them)",
        db.display()
    );
    #[derive(sqlx::FromRow)]
    struct Point {
        study: String,
        method: String,
        parameters: String,
        scale: f64,
        return_mean: f64,
        seeds: i64,
    }
    let points: Vec<Point> = sqlx::query_as(
        "SELECT r.study, r.method, r.parameters,
                COALESCE(c.gravity_scale, c.mass_scale) AS scale,
                AVG(c.return_mean) AS return_mean, COUNT(*) AS seeds
         FROM grid_cells c JOIN grid_results r ON r.run_id = c.run_id
         WHERE r.parameters NOT LIKE '%,%'
           AND (? IS NULL OR r.sweep = ? OR CAST(r.sweep_id AS TEXT) = ?)
         GROUP BY r.sweep_id, r.study, r.method, scale
         ORDER BY r.sweep_id, r.study, r.method, scale",
    )
    .bind(sweep)
    .bind(sweep)
    .bind(sweep)
    .fetch_all(&pool)
    .await
    .with_context(|| format!("querying {}", db.display()))?;
    pool.close().await;
    let mut lines: Vec<StoreLine> = Vec::new();
    for p in points {
        let label = format!("{} {}", p.study, p.method);
        match lines.last_mut() {
            Some(l) if l.label == label => {
                l.points.push((p.scale, p.return_mean));
                l.seeds = l.seeds.min(p.seeds);
            }
            _ => lines.push(StoreLine {
                label,
                parameter: p.parameters,
                points: vec![(p.scale, p.return_mean)],
                seeds: p.seeds,
            }),
        }
    }
    Ok(lines)
}

impl PlotArgs {
    fn run(self) -> Result<()> {
        if let Some(db) = &self.db {
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .context("starting the async runtime")?;
            let found = rt.block_on(store_lines(db, self.sweep.as_deref()))?;
            anyhow::ensure!(
                !found.is_empty(),
                "{} has no finished 1-D grid runs{}",
                db.display(),
                self.sweep
                    .as_deref()
                    .map(|s| format!(" in sweep '{s}'"))
                    .unwrap_or_default()
            );
            let params: Vec<&str> = found.iter().map(|l| l.parameter.as_str()).collect();
            anyhow::ensure!(
                params.iter().all(|p| *p == params[0]),
                "the store's grids scale different parameters ({params:?}): choose one --sweep"
            );
            let labels: Vec<String> = found
                .iter()
                .map(|l| format!("{} (mean of {} seeds)", l.label, l.seeds))
                .collect();
            let curves: Vec<funnel_eval::plot::Curve> = found
                .iter()
                .zip(&labels)
                .map(|(l, label)| funnel_eval::plot::Curve {
                    label,
                    points: &l.points,
                })
                .collect();
            funnel_eval::plot::scale_curves(
                "mean action over the grid of dynamics",
                &format!("{} scale", params[0]),
                "mean episode return",
                &curves,
                &self.out,
            )?;
            println!("wrote {}", self.out.display());
            return Ok(());
        }
        let mut lines: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
        let mut axis = None;
        for dir in &self.runs {
            let read = |name: &str| {
                let path = dir.join(name);
                std::fs::read_to_string(&path)
                    .with_context(|| format!("reading {}", path.display()))
            };
            let grid: funnel_adversarial::grid::Grid = serde_json::from_str(&read("grid.json")?)
                .with_context(|| format!("parsing {}", dir.join("grid.json").display()))?;
            let log: run::TrainLog = serde_json::from_str(&read(run::LOG_FILE)?)
                .with_context(|| format!("parsing {}", dir.join(run::LOG_FILE).display()))?;
            let [p] = grid.parameters.as_slice() else {
                anyhow::bail!(
                    "{}: a 2-D grid; `plot` draws 1-D grids (its grid.png is the heat map)",
                    dir.display()
                );
            };
            if axis.get_or_insert(*p) != p {
                anyhow::bail!(
                    "{}: a grid of {} among grids of another parameter",
                    dir.display(),
                    p.as_str()
                );
            }
            lines.push((
                format!("{} seed {}", log.method, log.seed),
                grid.cells
                    .iter()
                    .map(|c| (c.scales[0].1, c.eval.return_mean))
                    .collect(),
            ));
        }
        let curves: Vec<funnel_eval::plot::Curve> = lines
            .iter()
            .map(|(label, points)| funnel_eval::plot::Curve { label, points })
            .collect();
        let p = axis.map_or("scale", |p| p.as_str());
        funnel_eval::plot::scale_curves(
            "mean action over the grid of dynamics",
            &format!("{p} scale"),
            "mean episode return",
            &curves,
            &self.out,
        )?;
        println!("wrote {}", self.out.display());
        Ok(())
    }
}
