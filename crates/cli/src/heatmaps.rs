//! Heat maps of a results store: per sweep, maze env and method, the success of every S_R
//! cell pooled over the seeds' runs (the `cells` table), and the expert's on the same starts,
//! one PNG each (`funnel report --heatmaps DIR`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use funnel_eval::report::{Counts, GroupCounts};
use sqlx::SqlitePool;

use crate::report::{ReportError, open_read_only};

/// One S_R cell of one run, as the store holds it.
#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct StoreCell {
    pub sweep: String,
    pub env: String,
    pub method: String,
    pub seed: i64,
    pub code_version: String,
    /// `policy` or `expert`.
    pub actor: String,
    pub grp: String,
    pub successes: i64,
    pub trials: i64,
}

/// The cells of every finished run of one sweep (by name or id) or of all.
pub async fn store_cells(
    pool: &SqlitePool,
    sweep: Option<&str>,
) -> Result<Vec<StoreCell>, sqlx::Error> {
    sqlx::query_as(
        "SELECT rr.sweep, rr.env, rr.method, rr.seed, rr.code_version, c.actor, c.grp,
                c.successes, c.trials
         FROM cells c JOIN run_results rr ON rr.run_id = c.run_id
         WHERE ? IS NULL OR rr.sweep = ? OR CAST(rr.sweep_id AS TEXT) = ?
         ORDER BY rr.sweep_id, rr.env, rr.method, rr.seed, c.actor, c.grp",
    )
    .bind(sweep)
    .bind(sweep)
    .bind(sweep)
    .fetch_all(pool)
    .await
}

/// One picture: a method's (or the expert's) cells of one sweep and env, pooled over seeds.
#[derive(Debug, Clone, PartialEq)]
pub struct PooledCells {
    pub sweep: String,
    pub env: String,
    /// The method, or `expert`.
    pub actor: String,
    pub seeds: Vec<i64>,
    pub code_versions: Vec<String>,
    /// Group label -> (successes, trials).
    pub groups: BTreeMap<String, (u64, u64)>,
}

/// The name of the expert's pictures.
pub const EXPERT: &str = "expert";

/// Pools `cells` per sweep, env and method over seeds. The expert is evaluated in every run
/// on that run's starts, the same for every method of a seed (paired), so its picture counts
/// each seed once: the runs of the first method of the sweep and env that has the seed.
pub fn pool(cells: &[StoreCell]) -> Vec<PooledCells> {
    let mut out: BTreeMap<(String, String, String), PooledCells> = BTreeMap::new();
    // (sweep, env, seed) -> the method whose expert cells count for that seed
    let mut expert_of: BTreeMap<(&str, &str, i64), &str> = BTreeMap::new();
    for c in cells.iter().filter(|c| c.actor == EXPERT) {
        expert_of
            .entry((&c.sweep, &c.env, c.seed))
            .or_insert(&c.method);
    }
    for c in cells {
        let actor = if c.actor == EXPERT {
            if expert_of.get(&(c.sweep.as_str(), c.env.as_str(), c.seed))
                != Some(&c.method.as_str())
            {
                continue;
            }
            EXPERT.to_string()
        } else {
            c.method.clone()
        };
        let p = out
            .entry((c.sweep.clone(), c.env.clone(), actor.clone()))
            .or_insert_with(|| PooledCells {
                sweep: c.sweep.clone(),
                env: c.env.clone(),
                actor,
                seeds: Vec::new(),
                code_versions: Vec::new(),
                groups: BTreeMap::new(),
            });
        if !p.seeds.contains(&c.seed) {
            p.seeds.push(c.seed);
        }
        if !p.code_versions.contains(&c.code_version) {
            p.code_versions.push(c.code_version.clone());
        }
        let g = p.groups.entry(c.grp.clone()).or_insert((0, 0));
        g.0 += c.successes.max(0) as u64;
        g.1 += c.trials.max(0) as u64;
    }
    out.into_values().collect()
}

/// Writes one heat map per sweep, maze env and actor of the store `db` into `dir`, named
/// `<sweep>-<env>-<actor>.png`, and returns their paths. Envs without a maze (Hopper, Fetch)
/// are left out; the env's layout is read from `configs`. A sweep whose runs were made by
/// several code versions is refused unless `allow_mixed`.
pub async fn write_heatmaps(
    db: &Path,
    sweep: Option<&str>,
    configs: &Path,
    dir: &Path,
    allow_mixed: bool,
) -> Result<Vec<PathBuf>, ReportError> {
    let pool_db = open_read_only(db).await?;
    let cells = store_cells(&pool_db, sweep)
        .await
        .map_err(|source| ReportError::Store {
            path: db.to_path_buf(),
            source,
        })?;
    pool_db.close().await;
    let pictures = pool(&cells);
    std::fs::create_dir_all(dir).map_err(|source| ReportError::CreateDir {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut worlds = BTreeMap::new();
    let mut written = Vec::new();
    for p in &pictures {
        let mut versions: Vec<&str> = p.code_versions.iter().map(String::as_str).collect();
        versions.sort_unstable();
        crate::report::one_version(&format!("sweep '{}'", p.sweep), &versions, allow_mixed)?;
        if !worlds.contains_key(&p.env) {
            let world =
                funnel_envs::load_world(&p.env, configs).map_err(|source| ReportError::Env {
                    env: p.env.clone(),
                    source: Box::new(source),
                })?;
            worlds.insert(p.env.clone(), world);
        }
        let world = &worlds[&p.env];
        let Some(task) = world.maze_task() else {
            continue;
        };
        let cell_of: BTreeMap<&str, (usize, usize)> = world
            .robust_groups()
            .iter()
            .filter_map(|g| g.cell.map(|c| (g.label.as_str(), c)))
            .collect();
        let groups: Vec<GroupCounts> = p
            .groups
            .iter()
            .map(|(label, &(k, n))| GroupCounts {
                label: label.clone(),
                cell: cell_of.get(label.as_str()).copied(),
                counts: Counts::new(k, n),
            })
            .collect();
        let (k, n) = p
            .groups
            .values()
            .fold((0, 0), |(a, b), &(k, n)| (a + k, b + n));
        let robustness = if n == 0 { 0.0 } else { k as f64 / n as f64 };
        let seeds = p
            .seeds
            .iter()
            .map(i64::to_string)
            .collect::<Vec<_>>()
            .join(", ");
        let title = format!(
            "{} / {}: robustness {:.1}% ({})",
            p.env,
            p.actor,
            100.0 * robustness,
            p.sweep
        );
        let per_cell = p.groups.values().map(|&(_, n)| n).max().unwrap_or(0);
        let seeds = if p.seeds.len() == 1 {
            format!("of seed {seeds}")
        } else {
            format!("pooled over seeds {seeds}")
        };
        let caption = format!(
            "per-cell success % {seeds} (up to {per_cell} trials/cell); blue frame: start cell, black: goal"
        );
        let path = dir.join(format!("{}-{}-{}.png", p.sweep, p.env, p.actor));
        funnel_eval::plot::cells_heatmap(task, &groups, &title, &caption, &path)
            .map_err(|source| ReportError::Plot(Box::new(source)))?;
        written.push(path);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(method: &str, seed: i64, actor: &str, grp: &str, k: i64) -> StoreCell {
        StoreCell {
            sweep: "s".into(),
            env: "point-umaze".into(),
            method: method.into(),
            seed,
            code_version: "v".into(),
            actor: actor.into(),
            grp: grp.into(),
            successes: k,
            trials: 10,
        }
    }

    #[test]
    fn a_methods_cells_add_up_over_seeds_and_the_expert_counts_each_seed_once() {
        let cells = [
            cell("bc", 0, "policy", "r1c1", 3),
            cell("bc", 1, "policy", "r1c1", 5),
            cell("bc", 0, "expert", "r1c1", 9),
            cell("bc", 1, "expert", "r1c1", 10),
            cell("bmil", 0, "policy", "r1c1", 7),
            cell("bmil", 0, "expert", "r1c1", 9),
            // a seed only bmil has: its expert cells are bmil's
            cell("bmil", 2, "policy", "r1c1", 1),
            cell("bmil", 2, "expert", "r1c1", 8),
        ];
        let pooled = pool(&cells);
        let by: BTreeMap<&str, &PooledCells> =
            pooled.iter().map(|p| (p.actor.as_str(), p)).collect();
        assert_eq!(by.len(), 3, "{pooled:?}");
        assert_eq!(by["bc"].groups["r1c1"], (8, 20));
        assert_eq!(by["bc"].seeds, [0, 1]);
        assert_eq!(by["bmil"].groups["r1c1"], (8, 20));
        assert_eq!(by[EXPERT].groups["r1c1"], (27, 30));
        assert_eq!(by[EXPERT].seeds, [0, 1, 2]);
    }
}
