//! The Table-1-style summary: per env and method, mean and 95% CI over seeds of robustness,
//! robustness relative to BC on the same seed (paired), the expert's robustness, and the
//! paper's number beside ours.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::Path;

use crate::stats::mean_ci95;

/// One run: a method on an env with a seed.
#[derive(Debug, Clone, PartialEq)]
pub struct RunRow {
    pub env: String,
    pub method: String,
    pub seed: u64,
    pub in_distribution: f64,
    pub robustness: f64,
    pub expert_robustness: f64,
}

/// The paper's numbers: env -> method -> (mean %, CI half-width %).
pub type PaperNumbers = BTreeMap<String, BTreeMap<String, (f64, f64)>>;

/// Reads `configs/paper/bmil-table1.toml`.
pub fn load_paper_numbers(path: &Path) -> Result<PaperNumbers, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let raw: BTreeMap<String, BTreeMap<String, [f64; 2]>> =
        toml::from_str(&text).map_err(|e| format!("invalid {}: {e}", path.display()))?;
    Ok(raw
        .into_iter()
        .map(|(env, m)| (env, m.into_iter().map(|(k, [a, b])| (k, (a, b))).collect()))
        .collect())
}

fn pct(v: Option<(f64, f64)>) -> String {
    match v {
        Some((m, h)) => format!("{:5.1} +- {:4.1}", 100.0 * m, 100.0 * h),
        None => "-".into(),
    }
}

/// The summary table as text.
pub fn render(rows: &[RunRow], paper: &PaperNumbers) -> String {
    let mut groups: BTreeMap<(String, String), Vec<&RunRow>> = BTreeMap::new();
    for r in rows {
        groups
            .entry((r.env.clone(), r.method.clone()))
            .or_default()
            .push(r);
    }
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<20} {:<9} {:>5} {:>16} {:>16} {:>16} {:>10} {:>16}",
        "env",
        "method",
        "seeds",
        "in-dist %",
        "robustness %",
        "rel. to BC",
        "expert %",
        "paper robust. %"
    );
    let envs: BTreeSet<&String> = groups.keys().map(|(e, _)| e).collect();
    for env in envs {
        let bc: BTreeMap<u64, f64> = rows
            .iter()
            .filter(|r| &r.env == env && r.method == "bc")
            .map(|r| (r.seed, r.robustness))
            .collect();
        for ((_, method), runs) in groups.iter().filter(|((e, _), _)| e == env) {
            let vals = |f: fn(&RunRow) -> f64| runs.iter().map(|r| f(r)).collect::<Vec<f64>>();
            let ratios: Vec<f64> = runs
                .iter()
                .filter_map(|r| {
                    bc.get(&r.seed)
                        .filter(|b| **b > 0.0)
                        .map(|b| r.robustness / b)
                })
                .collect();
            let rel = mean_ci95(&ratios).map_or("-".into(), |(m, h)| format!("{m:5.2} +- {h:4.2}"));
            let paper = paper
                .get(env.as_str())
                .and_then(|m| m.get(method.as_str()))
                .map_or("-".into(), |(m, h)| format!("{m:5.1} +- {h:3.1}"));
            let expert = mean_ci95(&vals(|r| r.expert_robustness))
                .map_or("-".into(), |(m, _)| format!("{:5.1}", 100.0 * m));
            let _ = writeln!(
                s,
                "{:<20} {:<9} {:>5} {:>16} {:>16} {:>16} {:>10} {:>16}",
                env,
                method,
                runs.len(),
                pct(mean_ci95(&vals(|r| r.in_distribution))),
                pct(mean_ci95(&vals(|r| r.robustness))),
                rel,
                expert,
                paper
            );
        }
    }
    let _ = writeln!(
        s,
        "(mean +- 1.96 s / sqrt(n) over seeds; relative to BC: mean of per-seed ratios, same demos and starts)"
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(method: &str, seed: u64, robustness: f64) -> RunRow {
        RunRow {
            env: "point-umaze".into(),
            method: method.into(),
            seed,
            in_distribution: 1.0,
            robustness,
            expert_robustness: 0.99,
        }
    }

    #[test]
    fn pairs_with_bc_by_seed_and_prints_the_paper() {
        let rows = vec![
            row("bc", 0, 0.2),
            row("bc", 1, 0.4),
            row("bmil", 0, 0.3),
            row("bmil", 1, 0.4),
        ];
        let mut paper = PaperNumbers::new();
        paper
            .entry("point-umaze".into())
            .or_default()
            .insert("bmil".into(), (47.8, 3.5));
        let t = render(&rows, &paper);
        let bmil = t.lines().find(|l| l.contains("bmil")).expect("bmil row");
        // ratios 1.5 and 1.0 -> mean 1.25
        assert!(bmil.contains(" 1.25 +-"), "{bmil}");
        assert!(bmil.contains("35.0 +-"), "{bmil}");
        assert!(bmil.contains("47.8 +- 3.5"), "{bmil}");
        let bc = t.lines().find(|l| l.contains(" bc ")).expect("bc row");
        assert!(bc.contains(" 1.00 +- 0.00"), "{bc}");
    }

    #[test]
    fn shipped_paper_numbers_load() {
        let p = Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../configs/paper/bmil-table1.toml"
        ));
        let n = load_paper_numbers(p).expect("paper numbers");
        assert_eq!(n["fetch-pick-and-place"]["bmil"], (17.5, 0.9));
        assert_eq!(n.len(), 9);
    }
}
