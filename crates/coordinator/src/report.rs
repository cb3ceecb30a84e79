//! The Table-1-style report, read from the store's `summary` view: per env and method, mean
//! and 95% CI over seeds, relative to BC (paired by seed), the expert, and the paper's number.

use std::fmt::Write as _;

use funnel_eval::table::PaperNumbers;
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
    pub code_version: String,
}

/// The `summary` view's rows, of one sweep (by name or id) or of all.
pub async fn summary(
    pool: &SqlitePool,
    sweep: Option<&str>,
) -> Result<Vec<SummaryRow>, sqlx::Error> {
    let rows = sqlx::query(
        "SELECT sweep, env, method, seeds, robustness, robustness_ci95, in_dist, in_dist_ci95,
                expert_robustness, vs_bc, vs_bc_ci95, code_version, code_version_max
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
                code_version: if lo == hi { lo } else { format!("{lo}..{hi}") },
            }
        })
        .collect())
}

fn pct(m: f64, h: Option<f64>) -> String {
    match h {
        Some(h) => format!("{:5.1} +- {:4.1}", 100.0 * m, 100.0 * h),
        None => format!("{:5.1}        ", 100.0 * m),
    }
}

/// The report as text, one block per sweep.
pub fn render(rows: &[SummaryRow], paper: &PaperNumbers) -> String {
    let mut s = String::new();
    let mut current = None;
    for r in rows {
        if current != Some(&r.sweep) {
            current = Some(&r.sweep);
            let _ = writeln!(s, "sweep '{}'", r.sweep);
            let _ = writeln!(
                s,
                "{:<20} {:<9} {:>5} {:>14} {:>14} {:>13} {:>8} {:>13}  code",
                "env",
                "method",
                "seeds",
                "in-dist %",
                "robustness %",
                "rel. to BC",
                "expert %",
                "paper robust."
            );
        }
        let rel = match (r.vs_bc, r.vs_bc_ci95) {
            (Some(m), Some(h)) => format!("{m:5.2} +- {h:4.2}"),
            (Some(m), None) => format!("{m:5.2}        "),
            _ => "-".into(),
        };
        let p = paper
            .get(&r.env)
            .and_then(|m| m.get(&r.method))
            .map_or("-".into(), |(m, h)| format!("{m:5.1} +- {h:3.1}"));
        let _ = writeln!(
            s,
            "{:<20} {:<9} {:>5} {:>14} {:>14} {:>13} {:>8.1} {:>13}  {}",
            r.env,
            r.method,
            r.seeds,
            pct(r.in_dist, r.in_dist_ci95),
            pct(r.robustness, r.robustness_ci95),
            rel,
            100.0 * r.expert_robustness,
            p,
            r.code_version
        );
    }
    if rows.is_empty() {
        s.push_str("no finished runs yet\n");
    } else {
        s.push_str(
            "(mean +- 1.96 s / sqrt(n) over seeds; rel. to BC: mean of per-seed ratios on the same demos and starts;\n paper: Park & Wong 2022, Tables 1-2, their envs and experts)\n",
        );
    }
    s
}
