//! The Table-1-style report, read from the store's `summary` view: per env and method, mean
//! and 95% CI over seeds, relative to BC (paired by seed), the expert, and the paper's number.

use std::fmt::Write as _;

use funnel_eval::table::{self, PaperNumbers};
use sqlx::{Row, SqlitePool};

/// One row of the `summary` view.
#[derive(Debug, Clone, PartialEq)]
pub struct SummaryRow {
    pub sweep: String,
    pub env: String,
    pub method: String,
    pub seeds: i64,
    pub robustness: f64,
    pub robustness_ci95: Option<f64>,
    pub in_dist: f64,
    pub in_dist_ci95: Option<f64>,
    pub expert_robustness: f64,
    pub vs_bc: Option<f64>,
    pub vs_bc_ci95: Option<f64>,
    /// Mean S_R goal reached at any step and its half-width (envs judging success at the
    /// last step, when every seed has it).
    pub reached: Option<f64>,
    pub reached_ci95: Option<f64>,
    pub code_version: String,
}

/// The `summary` view's rows, of one sweep (by name or id) or of all.
pub async fn summary(
    pool: &SqlitePool,
    sweep: Option<&str>,
) -> Result<Vec<SummaryRow>, sqlx::Error> {
    let rows = sqlx::query(
        "SELECT sweep, env, method, seeds, robustness, robustness_ci95, in_dist, in_dist_ci95,
                expert_robustness, vs_bc, vs_bc_ci95, code_version, code_version_max,
                reached, reached_ci95
         FROM summary WHERE ? IS NULL OR sweep = ? OR CAST(sweep_id AS TEXT) = ?
         ORDER BY sweep_id, env,
                  CASE method WHEN 'bc' THEN 0 WHEN 'vins' THEN 1 WHEN 'bmil' THEN 2
                              WHEN 'bmil-fwd' THEN 3 ELSE 4 END, method",
    )
    .bind(sweep)
    .bind(sweep)
    .bind(sweep)
    .fetch_all(pool)
    .await?;
    Ok(rows
        .into_iter()
        .map(|r| {
            let (lo, hi): (String, String) = (r.get(11), r.get(12));
            SummaryRow {
                sweep: r.get(0),
                env: r.get(1),
                method: r.get(2),
                seeds: r.get(3),
                robustness: r.get(4),
                robustness_ci95: r.get(5),
                in_dist: r.get(6),
                in_dist_ci95: r.get(7),
                expert_robustness: r.get(8),
                vs_bc: r.get(9),
                vs_bc_ci95: r.get(10),
                reached: r.get(13),
                reached_ci95: r.get(14),
                code_version: if lo == hi { lo } else { format!("{lo}..{hi}") },
            }
        })
        .collect())
}

/// A view row as a row of the runs table of [`funnel_eval::table`] (the paper's number
/// looked up in `paper`), so that the store and `funnel table` print the same table.
pub fn table_row(r: &SummaryRow, paper: &PaperNumbers) -> table::SummaryRow {
    let (paper_row, paper_relative_to_bc) = table::paper_entry(paper, &r.env, &r.method);
    table::SummaryRow {
        env: r.env.clone(),
        method: r.method.clone(),
        seeds: usize::try_from(r.seeds).unwrap_or(0),
        in_distribution: Some((r.in_dist, r.in_dist_ci95.unwrap_or(0.0))),
        robustness: Some((r.robustness, r.robustness_ci95.unwrap_or(0.0))),
        reached: r.reached.map(|m| (m, r.reached_ci95.unwrap_or(0.0))),
        relative_to_bc: r.vs_bc.map(|m| (m, r.vs_bc_ci95.unwrap_or(0.0))),
        expert: Some(r.expert_robustness),
        paper: paper_row,
        paper_relative_to_bc,
    }
}

/// The report, one table per sweep (text, or GitHub markdown as the README shows it), each
/// with the code versions of its runs.
pub fn render(rows: &[SummaryRow], paper: &PaperNumbers, markdown: bool) -> String {
    if rows.is_empty() {
        return "no finished runs yet\n".into();
    }
    let mut s = String::new();
    let mut sweeps: Vec<&str> = Vec::new();
    for r in rows {
        if !sweeps.contains(&r.sweep.as_str()) {
            sweeps.push(&r.sweep);
        }
    }
    for (i, sweep) in sweeps.into_iter().enumerate() {
        let of_sweep: Vec<&SummaryRow> = rows.iter().filter(|r| r.sweep == sweep).collect();
        let mut versions: Vec<&str> = of_sweep.iter().map(|r| r.code_version.as_str()).collect();
        versions.sort_unstable();
        versions.dedup();
        let table_rows: Vec<table::SummaryRow> =
            of_sweep.iter().map(|r| table_row(r, paper)).collect();
        if i > 0 {
            s.push('\n');
        }
        let _ = writeln!(s, "sweep '{sweep}' (code {})", versions.join(", "));
        if markdown {
            s.push('\n');
            s.push_str(&table::render_rows_markdown(&table_rows));
            s.push('\n');
        } else {
            s.push_str(&table::render_rows(&table_rows));
        }
    }
    let _ = writeln!(
        s,
        "({}; paper: Park & Wong 2022, Tables 1-2, their envs and experts)",
        table::FOOTNOTE
    );
    s
}
