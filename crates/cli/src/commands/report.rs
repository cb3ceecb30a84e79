//! `funnel report`: the summary tables, from whatever holds the runs: a results store
//! (`--db`), a study folder (`--study`), `result.json` files of `funnel train` or `report.json`
//! files of `funnel eval`; `--update-docs` rewrites every generated table of the docs.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, Result, bail};
use funnel_eval::EvalReport;
use funnel_eval::table::{self, PaperNumbers};

use super::Context;
use crate::report;

/// Summary tables: per env and method, mean and 95% CI over seeds, relative to BC on the same
/// seed, the expert and the paper's number beside ours (on Fetch also "reached %", the S_R
/// trials that reached the goal at any step). From a results store (the default), a study
/// folder, or result.json / report.json files.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// result.json files (`funnel train`) or report.json files (`funnel eval`, one line each).
    files: Vec<PathBuf>,
    /// The SQLite results store (opened read-only).
    #[arg(long, conflicts_with_all = ["files", "study"])]
    db: Option<PathBuf>,
    /// Only this sweep of the store (its name or id).
    #[arg(long)]
    sweep: Option<String>,
    /// A study folder: results/<study>/ with a store.db or runs/*/result.json.
    #[arg(long, conflicts_with = "files")]
    study: Option<PathBuf>,
    /// GitHub markdown tables (as the docs show them) instead of aligned text.
    #[arg(long)]
    markdown: bool,
    /// One column per seed (each run's robustness, and reached where runs have it) instead
    /// of the mean over seeds (result.json files only).
    #[arg(long)]
    per_seed: bool,
    /// Rewrite every generated table in docs/*.md and results/*/README.md from its study.
    #[arg(long, conflicts_with_all = ["files", "db", "study"])]
    update_docs: bool,
    /// Print a table whose runs were made by several code versions (refused by default: a
    /// table is made by one).
    #[arg(long)]
    allow_mixed_versions: bool,
    /// Also write the store's heat maps into this directory: per sweep, maze env and method
    /// (and the expert), every S_R cell's success pooled over seeds, as
    /// `<sweep>-<env>-<method>.png` (with --db or --study).
    #[arg(long, value_name = "DIR", conflicts_with_all = ["files", "update_docs"])]
    heatmaps: Option<PathBuf>,
}

/// The store `funnel report` reads when given nothing else.
const DEFAULT_DB: &str = "runs/funnel.db";

impl Args {
    pub fn run(self, ctx: &Context) -> Result<()> {
        let papers = report::Papers::load(&ctx.configs)?;
        let paper = &papers.bmil;
        if self.update_docs {
            return update_docs(&funnel_core::paths::checkout(), &papers);
        }
        if self.per_seed && self.files.is_empty() {
            bail!("--per-seed needs result.json files");
        }
        let rt = runtime()?;
        if let Some(out) = &self.heatmaps {
            let db = match (&self.study, &self.db) {
                (Some(study), _) => study.join("store.db"),
                (None, Some(db)) => db.clone(),
                (None, None) => PathBuf::from(DEFAULT_DB),
            };
            let written = rt.block_on(crate::heatmaps::write_heatmaps(
                &db,
                self.sweep.as_deref(),
                &ctx.configs,
                out,
                self.allow_mixed_versions,
            ))?;
            if written.is_empty() {
                bail!("{} has no finished runs on a maze", db.display());
            }
            for path in &written {
                eprintln!("wrote {}", path.display());
            }
        }
        if let Some(dir) = &self.study {
            print!(
                "{}",
                rt.block_on(report::study_report(
                    dir,
                    &papers,
                    self.markdown,
                    self.allow_mixed_versions
                ))?
            );
            return Ok(());
        }
        if self.files.is_empty() {
            let db = self.db.clone().unwrap_or_else(|| PathBuf::from(DEFAULT_DB));
            if !db.exists() {
                bail!(
                    "no results store at {} (run `just sweep`, or pass --db)",
                    db.display()
                );
            }
            let text = rt.block_on(report::store_report(
                &db,
                self.sweep.as_deref(),
                &papers,
                self.markdown,
                self.allow_mixed_versions,
            ))?;
            print!("{text}");
            return Ok(());
        }
        files(
            &self.files,
            paper,
            self.markdown,
            self.per_seed,
            self.allow_mixed_versions,
        )
    }
}

fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")
}

/// result.json files give the summary table; report.json files one line each.
fn files(
    paths: &[PathBuf],
    paper: &PaperNumbers,
    markdown: bool,
    per_seed: bool,
    allow_mixed: bool,
) -> Result<()> {
    let first = &paths[0];
    let text =
        std::fs::read_to_string(first).with_context(|| format!("reading {}", first.display()))?;
    if serde_json::from_str::<EvalReport>(&text).is_ok() {
        anyhow::ensure!(
            !per_seed,
            "--per-seed needs result.json files, {} is a report.json",
            first.display()
        );
        let mut reports = Vec::new();
        for path in paths {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            let r: EvalReport = serde_json::from_str(&text).with_context(|| {
                format!(
                    "{} is not an evaluation report (report.json)",
                    path.display()
                )
            })?;
            reports.push(r);
        }
        print_eval_reports(&reports);
        return Ok(());
    }
    if per_seed {
        let rows = report::runs_from_results(paths)?;
        print!("{}", table::render_per_seed(&rows, markdown));
        return Ok(());
    }
    print!(
        "{}",
        report::results_report(paths, paper, markdown, allow_mixed)?
    );
    Ok(())
}

/// Every markdown file of `docs/` and `results/*/` with generated blocks, each block's table
/// made again from its study.
fn update_docs(root: &Path, papers: &report::Papers) -> Result<()> {
    let rt = runtime()?;
    for doc in report::generated_docs(root)? {
        let text =
            std::fs::read_to_string(&doc).with_context(|| format!("reading {}", doc.display()))?;
        let mut tables = BTreeMap::new();
        for marker in report::doc_studies(&text) {
            let (study, mixed) = report::study_marker(&marker);
            let t = rt
                .block_on(report::study_report(&root.join(study), papers, true, mixed))
                .with_context(|| format!("{}: the block of {study}", doc.display()))?;
            tables.insert(marker, t);
        }
        let new = report::update_results_doc(&doc, &text, &tables)?;
        if new != text {
            funnel_core::fs::write_atomic(&doc, new.as_bytes())
                .with_context(|| format!("writing {}", doc.display()))?;
            println!("updated {}", doc.display());
        } else {
            println!("{} is up to date", doc.display());
        }
    }
    Ok(())
}

/// One line per evaluation report.
fn print_eval_reports(reports: &[funnel_eval::EvalReport]) {
    let row = |cells: [&str; 6]| {
        println!(
            "{:<22} {:<10} {:>6} {:>26} {:>26} {:>12}",
            cells[0], cells[1], cells[2], cells[3], cells[4], cells[5]
        )
    };
    row([
        "env",
        "actor",
        "seed",
        "in-distribution [95% CI]",
        "robustness [95% CI]",
        "successes",
    ]);
    for r in reports {
        row([
            &r.env,
            &r.actor,
            &format!("{:x}", r.eval_seed >> 48),
            &r.in_distribution.display(),
            &r.robustness.display(),
            &format!("{}/{}", r.robustness.successes, r.robustness.trials),
        ]);
    }
    println!("(seed: leading hex digits of the eval seed; equal seeds mean paired start states)");
}
