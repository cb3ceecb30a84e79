//! Sweep files (`configs/sweeps/*.toml`, `results/<study>/sweep.toml`): envs x methods x seeds, a budget and overrides,
//! expanded into jobs whose configs are fully resolved at submit time.
//!
//! ```toml
//! name = "default"
//! envs = ["point-umaze"]
//! methods = ["bc", "bmil"]
//! seeds = [0, 1, 2]
//! budget = 0.1            # scales every epoch count (1.0 = the paper's budget)
//! max_attempts = 3        # leases a job may use up before it is failed
//! lease_seconds = 300     # a lease expires unless heartbeated within this time
//!
//! [overrides]             # merged into every experiment config
//! eval.trials_per_group = 100
//!
//! [method_overrides.bmil] # merged into the configs of one method only
//! policy.lr = 1e-3
//! bmil.action_strategy = { kind = "none" }  # another `kind` replaces the whole table
//! ```
//!
//! `methods` lists the table's rows: a method (`bmil`) or a named variant of one (`bmil-ref`).
//! Each job's config is `configs/experiments/<row>/<env>.toml` (a variant's configs name its
//! method) with the overrides merged in, validated as an experiment config, then scaled by
//! `budget`; `method_overrides` is keyed by row. Nothing is queued unless every job resolves.
//!
//! Adversarial methods (`rime`, `gail-mixture`, ..., `bc-pooled`: one policy across several
//! dynamics, evaluated over a grid of dynamics) run on `studies` instead of `envs`: each job's
//! config is the study `configs/studies/<study>.toml` run by the method, with the overrides
//! merged in, validated as an adversarial config and scaled by `budget` (its env steps). A
//! sweep may hold both kinds:
//!
//! ```toml
//! name = "rime-hopper"
//! studies = ["hopper-gravity-2"]
//! methods = ["rime", "gail-mixture", "bc-pooled"]
//! seeds = [0, 1, 2]
//! ```

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use funnel_core::hash::short_hash;
use serde::Deserialize;

use crate::adversarial::{AdversarialConfig, AdversarialMethod};
use crate::error::FieldError;
use crate::experiment::ExperimentConfig;
use crate::method::{JobKind, JobMethod, Row};

/// Most jobs one sweep may hold.
pub const MAX_JOBS: usize = 10_000;
/// Longest sweep file accepted.
pub const MAX_SWEEP_BYTES: usize = 256 * 1024;

/// A sweep file that cannot be queued; `field` names the offending field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("sweep {source_name}: {field}: {message}")]
pub struct SweepError {
    pub source_name: String,
    pub field: String,
    pub message: String,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    name: String,
    #[serde(default)]
    description: String,
    /// The envs of the experiment methods.
    #[serde(default)]
    envs: Vec<String>,
    /// The studies of the adversarial methods.
    #[serde(default)]
    studies: Vec<String>,
    methods: Vec<String>,
    seeds: Vec<i64>,
    #[serde(default = "one")]
    budget: f64,
    #[serde(default = "three")]
    max_attempts: i64,
    #[serde(default = "five_minutes")]
    lease_seconds: i64,
    #[serde(default)]
    overrides: toml::Table,
    #[serde(default)]
    method_overrides: BTreeMap<String, toml::Table>,
}

fn one() -> f64 {
    1.0
}
fn three() -> i64 {
    3
}
fn five_minutes() -> i64 {
    300
}

/// One job of a sweep, ready to queue.
#[derive(Debug, Clone, PartialEq)]
pub struct JobPlan {
    /// The row (a method or a variant of one) or the adversarial method the job belongs to;
    /// the store's `jobs.method` (and `jobs.kind`).
    pub method: JobMethod,
    /// The env of an experiment, the study of an adversarial method; the store's `jobs.env`.
    pub env: String,
    pub seed: u64,
    pub config_toml: String,
    pub config_hash: String,
}

/// A validated, expanded sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepPlan {
    pub name: String,
    pub description: String,
    pub source: String,
    pub sweep_toml: String,
    /// Hash of the sweep text and every resolved config: equal hashes = the same jobs.
    pub hash: String,
    pub budget: f64,
    pub max_attempts: u32,
    pub lease_seconds: u32,
    pub jobs: Vec<JobPlan>,
}

/// Deep-merges `over` into `base` (tables merge key by key; anything else replaces). A table
/// that names a different `kind` than the base's (a tagged choice such as
/// `action_strategy = { kind = "resample", b = 2.0 }` over `{ kind = "scale", c = 40.0 }`)
/// replaces it whole: the other kind's fields do not carry over.
fn merge(base: &mut toml::Table, over: &toml::Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o))
                if o.get("kind").is_none_or(|kind| b.get("kind") == Some(kind)) =>
            {
                merge(b, o)
            }
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

fn no_duplicates<'a>(
    items: impl IntoIterator<Item = &'a String>,
    field: &str,
) -> Result<(), FieldError> {
    let mut seen = BTreeSet::new();
    for (i, x) in items.into_iter().enumerate() {
        if x.is_empty() {
            return Err(FieldError::new(
                format!("{field}[{i}]"),
                "must not be empty",
            ));
        }
        if !seen.insert(x) {
            return Err(FieldError::new(
                format!("{field}[{i}]"),
                format!("'{x}' is listed twice"),
            ));
        }
    }
    Ok(())
}

/// Parses, validates and expands a sweep file. `source` names it in errors; experiment and
/// env configs are looked up under `configs_dir`.
pub fn plan(text: &str, source: &str, configs_dir: &Path) -> Result<SweepPlan, SweepError> {
    let err = |field: &str, message: String| SweepError {
        source_name: source.to_string(),
        field: field.to_string(),
        message,
    };
    // 1. the file, 2. its fields, 3. every job's resolved config
    let file = parse_file(text).map_err(|e| err(&e.field, e.message))?;
    let (methods, seeds) = check_fields(&file).map_err(|e| err(&e.field, e.message))?;
    let known_envs = crate::envs::available_envs(configs_dir);
    let mut jobs = Vec::new();
    let mut hash_input = text.to_string();
    let rows: Vec<(usize, &Row)> = methods
        .iter()
        .enumerate()
        .filter_map(|(i, m)| m.row().map(|r| (i, r)))
        .collect();
    let adversarial: Vec<(usize, AdversarialMethod)> = methods
        .iter()
        .enumerate()
        .filter_map(|(i, m)| match m {
            JobMethod::Adversarial(a) => Some((i, *a)),
            JobMethod::Experiment(_) => None,
        })
        .collect();
    for (ei, env) in file.envs.iter().enumerate() {
        if !known_envs.contains(env) {
            return Err(err(
                &format!("envs[{ei}]"),
                format!(
                    "unknown env '{env}' (no {}); known: {}",
                    crate::envs::config_path(env, configs_dir).display(),
                    known_envs.join(", ")
                ),
            ));
        }
        for &(mi, row) in &rows {
            let (config_toml, config_hash) =
                resolve_job(&file, row, env, configs_dir).map_err(|(field, message)| {
                    err(
                        field.as_deref().unwrap_or(&format!("methods[{mi}]")),
                        message,
                    )
                })?;
            hash_input.push_str(&config_hash);
            for &seed in &seeds {
                jobs.push(JobPlan {
                    method: JobMethod::Experiment(row.clone()),
                    env: env.clone(),
                    seed,
                    config_toml: config_toml.clone(),
                    config_hash: config_hash.clone(),
                });
            }
        }
    }
    for study in &file.studies {
        for &(mi, method) in &adversarial {
            let (config_toml, config_hash) =
                resolve_study(&file, method, study, configs_dir, &known_envs).map_err(
                    |(field, message)| {
                        err(
                            field.as_deref().unwrap_or(&format!("methods[{mi}]")),
                            message,
                        )
                    },
                )?;
            hash_input.push_str(&config_hash);
            for &seed in &seeds {
                jobs.push(JobPlan {
                    method: JobMethod::Adversarial(method),
                    env: study.clone(),
                    seed,
                    config_toml: config_toml.clone(),
                    config_hash: config_hash.clone(),
                });
            }
        }
    }
    Ok(SweepPlan {
        name: file.name,
        description: file.description,
        source: source.to_string(),
        sweep_toml: text.to_string(),
        hash: short_hash(hash_input.as_bytes()),
        budget: file.budget,
        max_attempts: file.max_attempts as u32,
        lease_seconds: file.lease_seconds as u32,
        jobs,
    })
}

/// The file's TOML; an error names the field serde names (or the text at the error's span)
/// and the line.
fn parse_file(text: &str) -> Result<SweepFile, FieldError> {
    if text.len() > MAX_SWEEP_BYTES {
        return Err(FieldError::new(
            "(file)",
            format!("{} bytes, more than {MAX_SWEEP_BYTES}", text.len()),
        ));
    }
    toml::from_str(text).map_err(|e| {
        let msg = e.message().to_string();
        // serde names unknown/missing fields in its message; the span gives the line.
        let line = e.span().map(|s| {
            1 + text.as_bytes()[..s.start.min(text.len())]
                .iter()
                .filter(|&&b| b == b'\n')
                .count()
        });
        let field = e
            .span()
            .and_then(|s| text.get(s.clone()))
            .map(|t| t.trim().to_string())
            .filter(|t| !t.is_empty() && t.len() < 64)
            .unwrap_or_else(|| "(file)".into());
        match line {
            Some(l) => FieldError::new(field, format!("{msg} (line {l})")),
            None => FieldError::new(field, msg),
        }
    })
}

/// Every field of the file that needs no config to check: the name, the lists, the counts.
/// Returns the methods and the seeds.
fn check_fields(file: &SweepFile) -> Result<(Vec<JobMethod>, Vec<u64>), FieldError> {
    let name_ok = !file.name.is_empty()
        && file.name.len() <= 64
        && file
            .name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c));
    if !name_ok {
        return Err(FieldError::new(
            "name",
            format!(
                "'{}' must be 1-64 characters of letters, digits, '-', '_' or '.'",
                file.name
            ),
        ));
    }
    if file.methods.is_empty() {
        return Err(FieldError::new("methods", "must list at least one"));
    }
    no_duplicates(file.methods.iter(), "methods")?;
    let mut methods = Vec::with_capacity(file.methods.len());
    for (i, name) in file.methods.iter().enumerate() {
        let m: JobMethod = name.parse().map_err(|e: crate::method::UnknownJobMethod| {
            FieldError::new(format!("methods[{i}]"), e.to_string())
        })?;
        methods.push(m);
    }
    // experiment methods run on envs, adversarial ones on studies: each list is there when
    // (and only when) a method of its kind is
    let count = |kind| methods.iter().filter(|m| m.kind() == kind).count();
    let (n_rows, n_adversarial) = (count(JobKind::Experiment), count(JobKind::Adversarial));
    for (field, list, n, kind, other) in [
        ("envs", &file.envs, n_rows, "experiment", "studies"),
        (
            "studies",
            &file.studies,
            n_adversarial,
            "adversarial",
            "envs",
        ),
    ] {
        match (list.is_empty(), n > 0) {
            (true, true) => {
                return Err(FieldError::new(
                    field,
                    format!("must list at least one: methods has {n} {kind} method(s)"),
                ));
            }
            (false, false) => {
                return Err(FieldError::new(
                    field,
                    format!(
                        "no {kind} method in methods = {:?} runs on {field} (the other kind runs on {other})",
                        file.methods
                    ),
                ));
            }
            _ => no_duplicates(list.iter(), field)?,
        }
    }
    for (i, study) in file.studies.iter().enumerate() {
        let ok = study.len() <= 64
            && study
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c));
        if !ok {
            return Err(FieldError::new(
                format!("studies[{i}]"),
                format!("'{study}' must be 1-64 characters of letters, digits, '-', '_' or '.'"),
            ));
        }
    }
    if file.seeds.is_empty() {
        return Err(FieldError::new("seeds", "must list at least one seed"));
    }
    let mut seeds = Vec::with_capacity(file.seeds.len());
    for (i, &s) in file.seeds.iter().enumerate() {
        if s < 0 {
            return Err(FieldError::new(
                format!("seeds[{i}]"),
                format!("must be >= 0, got {s}"),
            ));
        }
        if seeds.contains(&(s as u64)) {
            return Err(FieldError::new(
                format!("seeds[{i}]"),
                format!("{s} is listed twice"),
            ));
        }
        seeds.push(s as u64);
    }
    if !(file.budget.is_finite() && file.budget > 0.0 && file.budget <= 10.0) {
        return Err(FieldError::new(
            "budget",
            format!("must be in (0, 10], got {}", file.budget),
        ));
    }
    if !(1..=20).contains(&file.max_attempts) {
        return Err(FieldError::new(
            "max_attempts",
            format!("must be 1..=20, got {}", file.max_attempts),
        ));
    }
    if !(1..=7 * 24 * 3600).contains(&file.lease_seconds) {
        return Err(FieldError::new(
            "lease_seconds",
            format!("must be 1..=604800 (a week), got {}", file.lease_seconds),
        ));
    }
    let n_jobs = (file.envs.len() * n_rows + file.studies.len() * n_adversarial) * seeds.len();
    if n_jobs > MAX_JOBS {
        return Err(FieldError::new(
            "seeds",
            format!(
                "{n_jobs} jobs ((envs x methods + studies x adversarial methods) x seeds), more than {MAX_JOBS}"
            ),
        ));
    }
    for m in file.method_overrides.keys() {
        if !file.methods.contains(m) {
            return Err(FieldError::new(
                format!("method_overrides.{m}"),
                format!("'{m}' is not one of methods = {:?}", file.methods),
            ));
        }
    }
    Ok((methods, seeds))
}

/// `table` (the config read from `path`) with the sweep's `[overrides]` and then
/// `[method_overrides.<method>]` merged in: `(TOML text, the label naming it in errors)`.
fn with_overrides(
    file: &SweepFile,
    method: &str,
    mut table: toml::Table,
    path: &Path,
) -> Result<(String, String), (Option<String>, String)> {
    merge(&mut table, &file.overrides);
    if let Some(o) = file.method_overrides.get(method) {
        merge(&mut table, o);
    }
    let merged = toml::to_string(&table).map_err(|e| {
        (
            Some("overrides".to_string()),
            format!("cannot apply to {}: {e}", path.display()),
        )
    })?;
    Ok((
        merged,
        format!("{} with the sweep's overrides", path.display()),
    ))
}

/// The resolved config of `method` on `env`: its experiment config with the overrides merged
/// in, validated, scaled by the budget; `(TOML text, hash)`. An error is `(field, message)`,
/// the field `None` when it is the method's entry in `methods`.
fn resolve_job(
    file: &SweepFile,
    row: &Row,
    env: &str,
    configs_dir: &Path,
) -> Result<(String, String), (Option<String>, String)> {
    let path = crate::experiment::config_path(row, env, configs_dir);
    let method = row.method();
    let base = std::fs::read_to_string(&path).map_err(|e| {
        (
            None,
            format!(
                "no experiment config for '{row}' on '{env}': {}: {e}",
                path.display()
            ),
        )
    })?;
    let table: toml::Table =
        toml::from_str(&base).map_err(|e| (None, format!("{}: {e}", path.display())))?;
    let (merged, label) = with_overrides(file, row.as_str(), table, &path)?;
    let overrides = Some("overrides".to_string());
    let cfg = ExperimentConfig::parse(&merged, Path::new(&label))
        .map_err(|e| (overrides.clone(), funnel_core::error_chain(&e)))?;
    if cfg.env != env || cfg.row() != *row {
        return Err((
            None,
            format!(
                "{} says method '{}'{} env '{}', expected '{row}' (method '{method}'{}) on '{env}'",
                path.display(),
                cfg.method,
                cfg.variant
                    .as_deref()
                    .map(|v| format!(" variant '{v}'"))
                    .unwrap_or_default(),
                cfg.env,
                row.variant()
                    .map(|v| format!(" variant '{v}'"))
                    .unwrap_or_default(),
            ),
        ));
    }
    let resolved = cfg.with_budget(file.budget);
    Ok((resolved.to_toml(), resolved.identity()))
}

/// The resolved config of adversarial `method` on `study`: `configs/studies/<study>.toml`
/// with the method and the overrides merged in, validated, its envs known, scaled by the
/// budget; `(TOML text, hash)`. Errors as [`resolve_job`]'s.
fn resolve_study(
    file: &SweepFile,
    method: AdversarialMethod,
    study: &str,
    configs_dir: &Path,
    known_envs: &[String],
) -> Result<(String, String), (Option<String>, String)> {
    let path = study_path(study, configs_dir);
    let base = std::fs::read_to_string(&path)
        .map_err(|e| (None, format!("no study '{study}': {}: {e}", path.display())))?;
    let mut table: toml::Table =
        toml::from_str(&base).map_err(|e| (None, format!("{}: {e}", path.display())))?;
    if table.contains_key("method") {
        return Err((
            None,
            format!(
                "{} names a method: a study is every field but `method` (the sweep's methods run it)",
                path.display()
            ),
        ));
    }
    table.insert("method".into(), method.as_str().into());
    let (merged, label) = with_overrides(file, method.as_str(), table, &path)?;
    let overrides = Some("overrides".to_string());
    let cfg = AdversarialConfig::parse(&merged, Path::new(&label))
        .map_err(|e| (overrides.clone(), funnel_core::error_chain(&e)))?;
    if cfg.method != method {
        return Err((
            Some(format!("method_overrides.{method}")),
            format!("sets method '{}' on a job of '{method}'", cfg.method),
        ));
    }
    for env in cfg.envs.iter().chain([&cfg.eval.env]) {
        if !known_envs.contains(env) {
            return Err((
                None,
                format!(
                    "{} names env '{env}', which has no {}",
                    path.display(),
                    crate::envs::config_path(env, configs_dir).display()
                ),
            ));
        }
    }
    let resolved = cfg.with_budget(file.budget);
    Ok((resolved.to_toml(), resolved.hash()))
}

/// Where study `study` lives: `configs/studies/<study>.toml`.
pub fn study_path(study: &str, configs_dir: &Path) -> std::path::PathBuf {
    configs_dir.join("studies").join(format!("{study}.toml"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Method;

    fn configs() -> std::path::PathBuf {
        funnel_core::paths::configs_dir()
    }

    const GOOD: &str = r#"
name = "t"
envs = ["point-umaze"]
methods = ["bc", "bmil"]
seeds = [0, 1]
budget = 0.01
[overrides]
eval.trials_per_group = 3
"#;

    /// `configs/sweeps/*.toml` and every study's `results/<study>/sweep.toml` (not the
    /// archive's: those name settings no current config has).
    #[test]
    fn every_shipped_sweep_plans() {
        let root = configs().join("..");
        let mut files: Vec<std::path::PathBuf> = std::fs::read_dir(configs().join("sweeps"))
            .expect("configs/sweeps")
            .flatten()
            .map(|f| f.path())
            .collect();
        for study in std::fs::read_dir(root.join("results"))
            .expect("results")
            .flatten()
        {
            let sweep = study.path().join("sweep.toml");
            if sweep.is_file() {
                files.push(sweep);
            }
        }
        for file in &files {
            let text = std::fs::read_to_string(file).expect("read");
            let p = plan(&text, &file.display().to_string(), &configs())
                .unwrap_or_else(|e| panic!("{}: {e}", file.display()));
            assert!(!p.jobs.is_empty());
        }
        assert!(files.len() >= 4, "{} sweep files", files.len());
    }

    #[test]
    fn expands_envs_methods_seeds_with_overrides_and_budget() {
        let p = plan(GOOD, "t.toml", &configs()).expect("plan");
        assert_eq!(p.jobs.len(), 4);
        assert_eq!(p.max_attempts, 3);
        let cfg = ExperimentConfig::parse(&p.jobs[0].config_toml, Path::new("job")).expect("cfg");
        assert_eq!(cfg.eval.trials_per_group, 3);
        assert_eq!(cfg.policy.epochs, 8); // 800 x 0.01
        let method = |j: &JobPlan| j.method.row().map(Row::method);
        assert_eq!((method(&p.jobs[0]), p.jobs[0].seed), (Some(Method::Bc), 0));
        assert_eq!(
            (method(&p.jobs[3]), p.jobs[3].seed),
            (Some(Method::Bmil), 1)
        );
        // the same text gives the same hash; other overrides another one
        assert_eq!(plan(GOOD, "t.toml", &configs()).expect("plan").hash, p.hash);
        let other = GOOD.replace("= 3", "= 4");
        assert_ne!(
            plan(&other, "t.toml", &configs()).expect("plan").hash,
            p.hash
        );
    }

    #[test]
    fn an_override_of_another_kind_replaces_the_table() {
        let bmil = |over: &str| {
            let text = format!(
                "name = \"t\"\nenvs = [\"point-umaze\"]\nmethods = [\"bmil\"]\nseeds = [0]\n\
                 budget = 0.01\n[method_overrides.bmil]\n{over}\n"
            );
            let p = plan(&text, "t.toml", &configs()).expect("plan");
            let cfg =
                ExperimentConfig::parse(&p.jobs[0].config_toml, Path::new("job")).expect("config");
            let b = cfg.bmil.expect("bmil section");
            (b.action_strategy, b.rollout_length)
        };
        use crate::trace::ActionStrategy;
        // the shipped umaze config scales with c = 40: resample's table replaces it whole
        let (first, _) = bmil("bmil.action_strategy = { kind = \"resample\", b = 1.0 }");
        assert_eq!(first, ActionStrategy::Resample { b: 1.0 });
        // the same kind, or no kind, merges key by key
        let (first, _) = bmil("bmil.action_strategy = { kind = \"scale\", c = 3.0 }");
        assert_eq!(first, ActionStrategy::Scale { c: 3.0 });
        let (first, length) = bmil("bmil.action_strategy.c = 0.5\nbmil.rollout_length.end = 5");
        assert_eq!(first, ActionStrategy::Scale { c: 0.5 });
        assert_eq!((length.start, length.end), (1, 5));
    }

    #[test]
    fn variants_are_rows_of_their_own_with_their_own_configs_and_overrides() {
        use crate::trace::{ActionStrategy, PerturbSteps, TraceNoise};
        let text = "name = \"t\"\nenvs = [\"point-umaze\"]\n\
                    methods = [\"bc\", \"bmil\", \"bmil-ref\", \"bmil-resample\"]\nseeds = [0, 1]\n\
                    budget = 0.01\n[method_overrides.bmil-ref]\npolicy.lr = 1e-3\n";
        let p = plan(text, "t.toml", &configs()).expect("plan");
        assert_eq!(p.jobs.len(), 8);
        let job = |row: &str| {
            let j = p.jobs.iter().find(|j| j.method.as_str() == row).expect(row);
            let cfg = ExperimentConfig::parse(&j.config_toml, Path::new("job")).expect("config");
            let jrow = j.method.row().expect("an experiment").clone();
            assert_eq!(cfg.row(), jrow);
            (jrow.method(), cfg)
        };
        let (method, paper) = job("bmil");
        assert_eq!(method, Method::Bmil);
        let b = paper.bmil.as_ref().expect("bmil");
        assert_eq!(b.action_strategy, ActionStrategy::Scale { c: 40.0 });
        assert_eq!(
            (b.perturb, b.trace_noise),
            (PerturbSteps::First, TraceNoise::Std)
        );
        let (method, reference) = job("bmil-ref");
        assert_eq!(method, Method::Bmil);
        let b = reference.bmil.as_ref().expect("bmil");
        assert_eq!(b.action_strategy, ActionStrategy::Scale { c: 40.0 });
        assert_eq!(
            (b.perturb, b.trace_noise),
            (PerturbSteps::Every, TraceNoise::Reference)
        );
        assert!(b.model.clamp_in_training);
        // the override is the row's only
        assert_eq!((reference.policy.lr, paper.policy.lr), (1e-3, 3e-4));
        let (_, resample) = job("bmil-resample");
        let b = resample.bmil.as_ref().expect("bmil");
        assert_eq!(b.action_strategy, ActionStrategy::Resample { b: 2.0 });
        // each row its own identity, the same seeds
        let hashes: BTreeSet<&str> = p.jobs.iter().map(|j| j.config_hash.as_str()).collect();
        assert_eq!(hashes.len(), 4);
        // a variant without configs names the path it looked for
        let e = refused(&text.replace("\"bmil-resample\"]", "\"bmil-nope\"]"));
        assert_eq!(e.field, "methods[3]");
        assert!(e.message.contains("bmil-nope/point-umaze.toml"), "{e}");
        let e = refused(&text.replace("\"bmil-resample\"]", "\"gail\"]"));
        assert!(e.message.contains("<method>-<variant>"), "{e}");
    }

    #[test]
    fn adversarial_methods_run_on_studies_beside_experiments() {
        let text = "name = \"t\"\nenvs = [\"point-umaze\"]\nstudies = [\"hopper-gravity-2\"]\n\
                    methods = [\"bc\", \"rime\", \"bc-pooled\"]\nseeds = [0, 1]\nbudget = 0.01\n\
                    [method_overrides.rime]\ndiscriminator.epochs = 3\n";
        let p = plan(text, "t.toml", &configs()).expect("plan");
        assert_eq!(p.jobs.len(), 6);
        let kinds: Vec<(&str, &str, JobKind)> = p
            .jobs
            .iter()
            .map(|j| (j.method.as_str(), j.env.as_str(), j.method.kind()))
            .collect();
        assert_eq!(kinds[0], ("bc", "point-umaze", JobKind::Experiment));
        assert_eq!(kinds[2], ("rime", "hopper-gravity-2", JobKind::Adversarial));
        assert_eq!(
            kinds[4],
            ("bc-pooled", "hopper-gravity-2", JobKind::Adversarial)
        );
        let rime =
            AdversarialConfig::parse(&p.jobs[2].config_toml, Path::new("job")).expect("rime");
        assert_eq!(rime.discriminator.epochs, 3);
        let shipped = AdversarialConfig::load_study(
            &study_path("hopper-gravity-2", &configs()),
            Some(AdversarialMethod::Rime),
        )
        .expect("shipped");
        assert_eq!(
            rime.steps_per_env,
            ((shipped.steps_per_env as f64 * 0.01).round() as u64).max(2048)
        );
        assert_eq!(rime.hash(), p.jobs[2].config_hash);
        // each list belongs to its kind
        let e = refused(&text.replace("studies = [\"hopper-gravity-2\"]\n", ""));
        assert_eq!(e.field, "studies");
        let e = refused(&text.replace("\"bc\", ", ""));
        assert_eq!(e.field, "envs", "{e}");
        let e = refused(&text.replace("hopper-gravity-2\"]", "hopper-nowhere\"]"));
        assert_eq!(e.field, "methods[1]");
        assert!(e.message.contains("studies/hopper-nowhere.toml"), "{e}");
        let e = refused(&text.replace("epochs = 3", "epochz = 3"));
        assert_eq!(e.field, "overrides");
        assert!(e.message.contains("epochz"), "{e}");
    }

    fn refused(text: &str) -> SweepError {
        plan(text, "bad.toml", &configs()).expect_err("must be refused")
    }

    #[test]
    fn bad_files_name_the_field() {
        let e = refused(&GOOD.replace("budget = 0.01", "budget = 0.01\nbudgett = 1"));
        assert!(e.to_string().contains("budgett"), "{e}");
        let e = refused(&GOOD.replace("seeds = [0, 1]", "seeds = [0, -1]"));
        assert_eq!(e.field, "seeds[1]", "{e}");
        let e = refused(&GOOD.replace("budget = 0.01", "budget = 1e9"));
        assert_eq!(e.field, "budget");
        let e = refused(&GOOD.replace("\"bmil\"]", "\"bmil\", \"nope\"]"));
        assert_eq!(e.field, "methods[2]");
        assert!(e.message.contains("nope"), "{e}");
        let e = refused(&GOOD.replace("point-umaze", "point-nowhere"));
        assert_eq!(e.field, "envs[0]");
        let e = refused(&GOOD.replace("trials_per_group = 3", "trials_per_grup = 3"));
        assert_eq!(e.field, "overrides");
        assert!(e.message.contains("trials_per_grup"), "{e}");
        let e = refused(&GOOD.replace("name = \"t\"", "name = \"a b\""));
        assert_eq!(e.field, "name");
        let e = refused(&GOOD.replace("budget = 0.01", "budget = 0.01\nmax_attempts = 0"));
        assert_eq!(e.field, "max_attempts");
        let many: Vec<String> = (0..6000).map(|i| i.to_string()).collect();
        let e = refused(&GOOD.replace("[0, 1]", &format!("[{}]", many.join(","))));
        assert_eq!(e.field, "seeds");
        let e = refused("name = \"t\"\nenvs = [\"point-umaze\"]\nmethods = [\"bc\"]");
        assert!(e.message.contains("seeds"), "{e}");
    }
}
