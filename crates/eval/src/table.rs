//! The Table-1-style summary: per env and method, mean and 95% CI over seeds of robustness,
//! robustness relative to BC on the same seed (paired), the expert's robustness, and the
//! paper's number beside ours.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::Path;

use crate::stats::{PairedRatio, mean_t95, paired_ratio};

/// One run: a method on an env with a seed.
#[derive(Debug, Clone, PartialEq)]
pub struct RunRow {
    pub env: String,
    pub method: String,
    pub seed: u64,
    pub in_distribution: f64,
    pub robustness: f64,
    pub expert_robustness: f64,
    /// For envs judging success at the last step: the fraction of S_R trials that reached the
    /// goal at any step (`EvalReport::reached`).
    pub reached: Option<f64>,
}

/// The paper's numbers: env -> method -> (mean %, CI half-width %).
pub type PaperNumbers = BTreeMap<String, BTreeMap<String, (f64, f64)>>;

/// The paper's numbers could not be read.
#[derive(Debug, thiserror::Error)]
pub enum PaperNumbersError {
    #[error("cannot read {path}")]
    Io {
        path: std::path::PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("invalid {path}")]
    Parse {
        path: std::path::PathBuf,
        #[source]
        source: toml::de::Error,
    },
}

/// Reads `configs/paper/bmil-table1.toml`.
pub fn load_paper_numbers(path: &Path) -> Result<PaperNumbers, PaperNumbersError> {
    let text = std::fs::read_to_string(path).map_err(|source| PaperNumbersError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let raw: BTreeMap<String, BTreeMap<String, [f64; 2]>> =
        toml::from_str(&text).map_err(|source| PaperNumbersError::Parse {
            path: path.to_path_buf(),
            source,
        })?;
    Ok(raw
        .into_iter()
        .map(|(env, m)| (env, m.into_iter().map(|(k, [a, b])| (k, (a, b))).collect()))
        .collect())
}

/// One line of the summary: a method on an env over its seeds.
#[derive(Debug, Clone, PartialEq)]
pub struct SummaryRow {
    pub env: String,
    pub method: String,
    pub seeds: usize,
    /// Mean and 95% CI half-width over seeds (fractions).
    pub in_distribution: Option<(f64, f64)>,
    pub robustness: Option<(f64, f64)>,
    /// Mean and CI over seeds of the S_R goal reached at any step, when every run has it.
    pub reached: Option<(f64, f64)>,
    /// Mean robustness over BC's on the seeds both ran (paired: same demos and starts), with
    /// its paired bootstrap interval and the paired t-test.
    pub relative_to_bc: Option<PairedRatio>,
    /// Mean expert robustness on the same starts (fraction).
    pub expert: Option<f64>,
    /// The paper's robustness (mean %, CI %) and its ratio to the paper's BC.
    pub paper: Option<(f64, f64)>,
    pub paper_relative_to_bc: Option<f64>,
}

/// The rows of the summary, by env then method.
pub fn summarize(rows: &[RunRow], paper: &PaperNumbers) -> Vec<SummaryRow> {
    let mut groups: BTreeMap<(String, String), Vec<&RunRow>> = BTreeMap::new();
    for r in rows {
        groups
            .entry((r.env.clone(), r.method.clone()))
            .or_default()
            .push(r);
    }
    let mut out = Vec::new();
    let envs: BTreeSet<&String> = groups.keys().map(|(e, _)| e).collect();
    for env in envs {
        let bc: BTreeMap<u64, f64> = rows
            .iter()
            .filter(|r| &r.env == env && r.method == "bc")
            .map(|r| (r.seed, r.robustness))
            .collect();
        for ((_, method), runs) in groups.iter().filter(|((e, _), _)| e == env) {
            let vals = |f: fn(&RunRow) -> f64| runs.iter().map(|r| f(r)).collect::<Vec<f64>>();
            let (mine, theirs): (Vec<f64>, Vec<f64>) = runs
                .iter()
                .filter_map(|r| bc.get(&r.seed).map(|b| (r.robustness, *b)))
                .unzip();
            // the bootstrap's draws: from the env and method, the same for every report
            let boot = funnel_core::seed::derive(0, &format!("bootstrap/{env}/{method}"));
            let (paper, paper_relative_to_bc) = paper_entry(paper, env, method);
            out.push(SummaryRow {
                env: env.clone(),
                method: method.clone(),
                seeds: runs.len(),
                in_distribution: mean_t95(&vals(|r| r.in_distribution)),
                robustness: mean_t95(&vals(|r| r.robustness)),
                reached: runs
                    .iter()
                    .map(|r| r.reached)
                    .collect::<Option<Vec<f64>>>()
                    .and_then(|v| mean_t95(&v)),
                relative_to_bc: paired_ratio(&mine, &theirs, boot),
                expert: mean_t95(&vals(|r| r.expert_robustness)).map(|(m, _)| m),
                paper,
                paper_relative_to_bc,
            });
        }
    }
    out
}

/// The paper's robustness of `method` on `env` (mean %, CI %) and its ratio to the paper's BC.
pub fn paper_entry(
    paper: &PaperNumbers,
    env: &str,
    method: &str,
) -> (Option<(f64, f64)>, Option<f64>) {
    let paper_env = paper.get(env);
    let row = paper_env.and_then(|m| m.get(method)).copied();
    let bc = paper_env
        .and_then(|m| m.get("bc"))
        .map(|p| p.0)
        .filter(|b| *b > 0.0);
    (row, row.zip(bc).map(|((m, _), b)| m / b))
}

/// What the summary's numbers are (printed under every rendered table).
pub const FOOTNOTE: &str = "mean +- t(0.975, n-1) s / sqrt(n) over seeds (Student's t); rel. to BC: mean robustness over BC's on the same seeds (same demos and starts), [paired bootstrap 95% interval], paired t-test p (n.s.: p >= 0.05)";

/// Added to [`FOOTNOTE`] when the table has the reached column.
pub const REACHED_NOTE: &str =
    "; reached: S_R trials that reached the goal at any step (success is judged at the last step)";

fn footnote(rows: &[SummaryRow]) -> String {
    let reached = rows.iter().any(|r| r.reached.is_some());
    format!("{FOOTNOTE}{}", if reached { REACHED_NOTE } else { "" })
}

/// The summary table of `rows` as text.
pub fn render(rows: &[RunRow], paper: &PaperNumbers) -> String {
    let rows = summarize(rows, paper);
    let mut s = render_rows(&rows);
    let _ = writeln!(s, "({})", footnote(&rows));
    s
}

/// Summary rows as a text table (header and one line per row, no footnote). A "reached %"
/// column follows robustness when any row has it (Fetch).
pub fn render_rows(rows: &[SummaryRow]) -> String {
    summary_grid(rows, false)
}

/// The summary table of `rows` as GitHub markdown (what the docs show).
pub fn render_markdown(rows: &[RunRow], paper: &PaperNumbers) -> String {
    let rows = summarize(rows, paper);
    let mut s = render_rows_markdown(&rows);
    let _ = writeln!(s, "\n({}.)", footnote(&rows));
    s
}

/// Summary rows as a GitHub markdown table (no footnote), with the "reached %" column of
/// [`render_rows`].
pub fn render_rows_markdown(rows: &[SummaryRow]) -> String {
    summary_grid(rows, true)
}

/// The summary rows' header and cells, in either form.
fn summary_grid(rows: &[SummaryRow], markdown: bool) -> String {
    let reached = rows.iter().any(|r| r.reached.is_some());
    let mut header = vec!["env", "method", "seeds", "in-dist %", "robustness %"];
    if reached {
        header.push("reached %");
    }
    header.extend([
        "rel. to BC",
        "expert %",
        "paper robustness %",
        "paper rel. to BC",
    ]);
    // one seed has no interval
    let one = |v: Option<(f64, f64)>, seeds: usize, scale: f64, digits: usize| match v {
        Some((m, _)) if seeds < 2 => format!("{:.*}", digits, scale * m),
        Some((m, h)) => format!("{:.*} +- {:.*}", digits, scale * m, digits, scale * h),
        None => "-".into(),
    };
    let cells: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            let mut c = vec![
                r.env.clone(),
                r.method.clone(),
                r.seeds.to_string(),
                one(r.in_distribution, r.seeds, 100.0, 1),
                one(r.robustness, r.seeds, 100.0, 1),
            ];
            if reached {
                c.push(one(r.reached, r.seeds, 100.0, 1));
            }
            c.extend([
                relative(r.relative_to_bc, &r.method),
                r.expert.map_or("-".into(), |m| format!("{:.1}", 100.0 * m)),
                r.paper
                    .map_or("-".into(), |(m, h)| format!("{m:.1} +- {h:.1}")),
                r.paper_relative_to_bc
                    .map_or("-".into(), |v| format!("{v:.2}")),
            ]);
            c
        })
        .collect();
    grid(&header, &cells, 2, markdown)
}

/// "ratio [low, high] p" (or "n.s." for p >= 0.05); BC's own row is its ratio alone.
fn relative(v: Option<PairedRatio>, method: &str) -> String {
    let Some(r) = v else {
        return "-".into();
    };
    let mut s = format!("{:.2}", r.ratio);
    if method == "bc" {
        return s;
    }
    if let Some((lo, hi)) = r.interval {
        let _ = write!(s, " [{lo:.2}, {hi:.2}]");
    }
    match r.p_value {
        Some(p) if p >= 0.05 => s.push_str(" n.s."),
        Some(p) if p < 0.001 => s.push_str(" p<0.001"),
        Some(p) => {
            let _ = write!(s, " p={p:.3}");
        }
        None => {}
    }
    s
}

/// One adversarial run (RIME and its baselines): a method on a study with a seed, and its
/// policy's mean and minimum over the grid of dynamics of each cell's mean return.
#[derive(Debug, Clone, PartialEq)]
pub struct GridRunRow {
    pub study: String,
    pub method: String,
    pub seed: u64,
    pub grid_mean: f64,
    pub grid_min: f64,
}

/// One line of the grid summary: a method on a study over its seeds.
#[derive(Debug, Clone, PartialEq)]
pub struct GridSummaryRow {
    pub study: String,
    pub method: String,
    pub seeds: usize,
    /// Mean and 95% CI half-width over seeds of the grid mean, and of the grid minimum.
    pub mean: Option<(f64, f64)>,
    pub min: Option<(f64, f64)>,
    /// The published (mean, min) for this study and method (`configs/paper/rime-table.toml`).
    pub paper: Option<(f64, f64)>,
}

/// What the grid summary's numbers are.
pub const GRID_FOOTNOTE: &str = "grid mean / min: over the grid's cells of each cell's mean return (deterministic policy, the env's own return); mean +- t(0.975, n-1) s / sqrt(n) over seeds; paper: RIME slides (Chae et al. 2022), their envs and experts";

/// The grid summary of `rows`, by study then method (in the order of `rows`' first
/// appearance of each); `paper` maps study -> method -> (mean, min).
pub fn summarize_grid(rows: &[GridRunRow], paper: &PaperNumbers) -> Vec<GridSummaryRow> {
    let mut keys: Vec<(&str, &str)> = Vec::new();
    for r in rows {
        let k = (r.study.as_str(), r.method.as_str());
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    keys.into_iter()
        .map(|(study, method)| {
            let runs: Vec<&GridRunRow> = rows
                .iter()
                .filter(|r| r.study == study && r.method == method)
                .collect();
            let vals = |f: fn(&GridRunRow) -> f64| runs.iter().map(|r| f(r)).collect::<Vec<f64>>();
            GridSummaryRow {
                study: study.to_string(),
                method: method.to_string(),
                seeds: runs.len(),
                mean: mean_t95(&vals(|r| r.grid_mean)),
                min: mean_t95(&vals(|r| r.grid_min)),
                paper: paper.get(study).and_then(|m| m.get(method)).copied(),
            }
        })
        .collect()
}

/// The grid summary as a table (text or GitHub markdown).
pub fn render_grid_rows(rows: &[GridSummaryRow], markdown: bool) -> String {
    let header = [
        "study",
        "method",
        "seeds",
        "grid mean",
        "grid min",
        "paper mean",
        "paper min",
    ];
    let one = |v: Option<(f64, f64)>, seeds: usize| match v {
        Some((m, _)) if seeds < 2 => format!("{m:.0}"),
        Some((m, h)) => format!("{m:.0} +- {h:.0}"),
        None => "-".into(),
    };
    let cells: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            vec![
                r.study.clone(),
                r.method.clone(),
                r.seeds.to_string(),
                one(r.mean, r.seeds),
                one(r.min, r.seeds),
                r.paper.map_or("-".into(), |(m, _)| format!("{m:.1}")),
                r.paper.map_or("-".into(), |(_, n)| format!("{n:.1}")),
            ]
        })
        .collect();
    grid(&header, &cells, 2, markdown)
}

/// A table of `header` and `rows`: GitHub markdown, or text with the first `left` columns
/// aligned left and the others right.
pub fn grid<S: AsRef<str>>(
    header: &[S],
    rows: &[Vec<String>],
    left: usize,
    markdown: bool,
) -> String {
    use comfy_table::{CellAlignment, ContentArrangement, Table, presets};
    let mut t = Table::new();
    t.load_style(if markdown {
        presets::ASCII_MARKDOWN
    } else {
        presets::NOTHING
    });
    t.set_content_arrangement(ContentArrangement::Disabled);
    t.set_header(header.iter().map(AsRef::as_ref));
    for r in rows {
        t.add_row(r);
    }
    for (i, col) in t.column_iter_mut().enumerate() {
        col.set_cell_alignment(if i < left {
            CellAlignment::Left
        } else {
            CellAlignment::Right
        });
        if !markdown {
            col.set_padding((0, 2));
        }
    }
    let mut s = String::new();
    for line in t.lines() {
        s.push_str(line.trim_end());
        s.push('\n');
    }
    s
}

/// One line per env and method, one column per seed: each run's robustness (and, when the
/// runs have it, "/ reached"), in percent. The seeds behind a summary row's mean, side by side.
pub fn render_per_seed(rows: &[RunRow], markdown: bool) -> String {
    let seeds: BTreeSet<u64> = rows.iter().map(|r| r.seed).collect();
    let reached = rows.iter().any(|r| r.reached.is_some());
    let mut cells: BTreeMap<(&str, &str), BTreeMap<u64, String>> = BTreeMap::new();
    for r in rows {
        let mut cell = format!("{:.1}", 100.0 * r.robustness);
        if reached {
            match r.reached {
                Some(x) => {
                    let _ = write!(cell, " / {:.1}", 100.0 * x);
                }
                None => cell.push_str(" / -"),
            }
        }
        cells
            .entry((&r.env, &r.method))
            .or_default()
            .insert(r.seed, cell);
    }
    let what = if reached {
        "robustness % / reached %"
    } else {
        "robustness %"
    };
    let mut header = vec!["env".to_string(), "method".to_string()];
    header.extend(seeds.iter().map(|k| format!("seed {k}")));
    let body: Vec<Vec<String>> = cells
        .iter()
        .map(|((env, method), by_seed)| {
            let mut row = vec![env.to_string(), method.to_string()];
            row.extend(
                seeds
                    .iter()
                    .map(|k| by_seed.get(k).cloned().unwrap_or_else(|| "-".into())),
            );
            row
        })
        .collect();
    let mut s = grid(&header, &body, 2, markdown);
    let _ = writeln!(
        s,
        "{}({what} of each run)",
        if markdown { "\n" } else { "" }
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_rows_average_over_seeds_beside_the_papers() {
        let row = |method: &str, seed, mean, min| GridRunRow {
            study: "hopper-gravity-2".into(),
            method: method.into(),
            seed,
            grid_mean: mean,
            grid_min: min,
        };
        let rows = [
            row("rime", 0, 2000.0, 400.0),
            row("rime", 1, 3000.0, 600.0),
            row("bc-pooled", 0, 1000.0, 200.0),
        ];
        let mut paper = PaperNumbers::new();
        paper
            .entry("hopper-gravity-2".into())
            .or_default()
            .insert("rime".into(), (3043.3, 2430.8));
        let s = summarize_grid(&rows, &paper);
        assert_eq!(s.len(), 2);
        assert_eq!((s[0].method.as_str(), s[0].seeds), ("rime", 2));
        let (m, h) = s[0].mean.expect("mean");
        // t_{0.975, 1} * sd / sqrt(2), sd = 707.1
        assert!(
            (m - 2500.0).abs() < 1e-9 && (h - 12.7062 * 500.0).abs() < 1.0,
            "{h}"
        );
        assert_eq!(s[0].paper, Some((3043.3, 2430.8)));
        assert_eq!((s[1].seeds, s[1].paper), (1, None));
        let text = render_grid_rows(&s, false);
        assert!(text.contains("2500 +- 6353"), "{text}");
        assert!(text.contains("3043.3") && text.contains("2430.8"), "{text}");
        // one seed: no interval
        assert!(
            text.lines()
                .any(|l| l.contains("bc-pooled") && l.contains("1000  ")),
            "{text}"
        );
    }

    fn row(method: &str, seed: u64, robustness: f64) -> RunRow {
        RunRow {
            env: "point-umaze".into(),
            method: method.into(),
            seed,
            in_distribution: 1.0,
            robustness,
            expert_robustness: 0.99,
            reached: None,
        }
    }

    /// The cells of a markdown table line, trimmed.
    fn cells(line: &str) -> Vec<&str> {
        let inner = line.trim().trim_start_matches('|').trim_end_matches('|');
        inner.split('|').map(str::trim).collect()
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
        // mean robustness 0.35 over BC's 0.3 (not the mean of the ratios 1.5 and 1.0, 1.25);
        // resampling the two seeds gives the ratios 1.0, 1.17 and 1.5; differences 0.1 and
        // 0: not significant
        assert!(bmil.contains("1.17 [1.00, 1.50] n.s."), "{bmil}");
        // two seeds: t(0.975, 1) = 12.71 times s / sqrt(2) = 0.05
        assert!(bmil.contains("35.0 +- 63.5"), "{bmil}");
        assert!(bmil.contains("47.8 +- 3.5"), "{bmil}");
        let bc = t.lines().find(|l| l.contains(" bc ")).expect("bc row");
        assert!(bc.contains(" 1.00 "), "{bc}");
        // the columns line up: every line has its robustness cell at the same place
        let at = |l: &str| l.find("+-");
        assert_eq!(at(bc).map(|_| ()), at(bmil).map(|_| ()));
    }

    #[test]
    fn markdown_rows_carry_the_paper_ratio_to_bc() {
        let rows = vec![row("bc", 0, 0.2), row("bmil", 0, 0.5), row("vins", 0, 0.1)];
        let mut paper = PaperNumbers::new();
        let env = paper.entry("point-umaze".into()).or_default();
        env.insert("bc".into(), (4.0, 0.1));
        env.insert("bmil".into(), (17.0, 0.9));
        let md = render_markdown(&rows, &paper);
        let lines: Vec<&str> = md.lines().collect();
        assert_eq!(cells(lines[0])[..2], ["env", "method"], "{md}");
        assert_eq!(
            cells(lines[3]),
            [
                "point-umaze",
                "bmil",
                "1",
                "100.0",
                "50.0",
                "2.50",
                "99.0",
                "17.0 +- 0.9",
                "4.25"
            ],
            "{md}"
        );
        // no paper number: no paper ratio
        assert_eq!(cells(lines[4])[7..], ["-", "-"], "{md}");
        let s = summarize(&rows, &paper);
        assert_eq!(s[0].paper_relative_to_bc, Some(1.0));
    }

    #[test]
    fn a_reached_column_appears_when_the_runs_have_it() {
        let paper = PaperNumbers::new();
        let plain = render_markdown(&[row("bc", 0, 0.2)], &paper);
        assert!(!plain.contains("reached"), "{plain}");
        let rows: Vec<RunRow> = [(0, 0.2, 0.5), (1, 0.4, 0.7)]
            .into_iter()
            .map(|(seed, r, reached)| RunRow {
                env: "fetch-push".into(),
                reached: Some(reached),
                ..row("bmil", seed, r)
            })
            .collect();
        let md = render_markdown(&rows, &paper);
        let lines: Vec<&str> = md.lines().collect();
        assert_eq!(
            cells(lines[0])[4..7],
            ["robustness %", "reached %", "rel. to BC"],
            "{md}"
        );
        assert_eq!(lines[0].matches('|').count(), lines[1].matches('|').count());
        let (_, robust_h) = mean_t95(&[20.0, 40.0]).expect("ci");
        let (_, reached_h) = mean_t95(&[50.0, 70.0]).expect("ci");
        let want = [
            format!("30.0 +- {robust_h:.1}"),
            format!("60.0 +- {reached_h:.1}"),
        ];
        assert_eq!(cells(lines[2])[4..6], want, "{md}");
        let text = render(&rows, &paper);
        assert!(
            text.lines().next().expect("head").contains("reached %"),
            "{text}"
        );
        // a run without it (an older result file): no number rather than a partial mean
        let mut mixed = rows.clone();
        mixed[1].reached = None;
        assert_eq!(summarize(&mixed, &paper)[0].reached, None);
    }

    #[test]
    fn per_seed_rows_put_each_run_under_its_seed() {
        let mut rows = vec![row("bc", 0, 0.2), row("bc", 2, 0.4), row("bmil", 1, 0.123)];
        let text = render_per_seed(&rows, false);
        let lines: Vec<&str> = text.lines().collect();
        assert!(
            lines[0].contains("seed 0") && lines[0].contains("seed 2"),
            "{text}"
        );
        let bc: Vec<&str> = lines[1].split_whitespace().collect();
        assert_eq!(bc, ["point-umaze", "bc", "20.0", "-", "40.0"], "{text}");
        let bmil: Vec<&str> = lines[2].split_whitespace().collect();
        assert_eq!(bmil, ["point-umaze", "bmil", "-", "12.3", "-"], "{text}");
        assert!(!text.contains("reached"), "{text}");
        rows[0].reached = Some(0.5);
        let md = render_per_seed(&rows, true);
        let lines: Vec<&str> = md.lines().collect();
        assert_eq!(
            cells(lines[0]),
            ["env", "method", "seed 0", "seed 1", "seed 2"],
            "{md}"
        );
        assert_eq!(lines[1].matches('|').count(), lines[0].matches('|').count());
        assert_eq!(
            cells(lines[2]),
            ["point-umaze", "bc", "20.0 / 50.0", "-", "40.0 / -"],
            "{md}"
        );
        assert!(
            md.ends_with("(robustness % / reached % of each run)\n"),
            "{md}"
        );
        // no runs: header and rule still agree
        let empty = render_per_seed(&[], true);
        let lines: Vec<&str> = empty.lines().collect();
        assert_eq!(cells(lines[0]), ["env", "method"], "{empty}");
        assert_eq!(lines[0].matches('|').count(), lines[1].matches('|').count());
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
