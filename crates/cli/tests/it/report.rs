//! The store's `summary` view and the report built on it, against the statistics computed in
//! Rust from the same runs.

use funnel_coordinator::fixtures::{SWEEP, plan, report};
use funnel_coordinator::store::Store;

#[tokio::test]
async fn the_stores_t_quantiles_are_students() {
    let dir = tempfile::tempdir().expect("tmp");
    let store = Store::open(&dir.path().join("r.db")).await.expect("open");
    let rows: Vec<(i64, f64)> = sqlx::query_as("SELECT df, t975 FROM t_quantiles ORDER BY df")
        .fetch_all(store.pool())
        .await
        .expect("table");
    assert_eq!(rows.len(), 100);
    for (df, t) in rows {
        let want = funnel_eval::stats::t95(df as usize);
        assert!((t - want).abs() < 1e-12, "df {df}: {t} vs {want}");
    }
}

#[tokio::test]
async fn summary_view_matches_the_rust_statistics() {
    let dir = tempfile::tempdir().expect("tmp");
    let store = Store::open(&dir.path().join("r.db")).await.expect("open");
    store.submit(&plan(SWEEP), 0).await.expect("submit");
    // robustness per (method, seed): bc 20, 40, 30 %; bmil 30, 40, 60 %  (of 100 trials)
    let want = |m: &str, s: u64| match (m, s) {
        ("bc", 0) => 20,
        ("bc", 1) => 40,
        ("bc", _) => 30,
        (_, 0) => 30,
        (_, 1) => 40,
        _ => 60,
    };
    // the goal reached at any step (as Fetch results have it): bmil 50, 60, 90 %; bc none
    let reached = [0.5, 0.6, 0.9];
    while let Some(j) = store
        .lease("w", "v", &[], &[], 10)
        .await
        .expect("lease")
        .job
    {
        let mut r = report(&j.lease_id, "w", want(&j.method, j.seed));
        if j.method == "bmil" {
            r.result_json = format!(
                r#"{{"policy": {{"reached": {{"robustness": {{"rate": {}}}}}}}}}"#,
                reached[j.seed as usize]
            );
        }
        store.report_result(&r, 20).await.expect("report");
    }
    let rows = funnel::report::summary(store.pool(), Some("s"))
        .await
        .expect("summary");
    assert_eq!(rows.len(), 2);
    let bc = &rows[0];
    let bmil = &rows[1];
    assert_eq!((bc.method.as_str(), bmil.method.as_str()), ("bc", "bmil"));
    let (m, h) = funnel_eval::stats::mean_t95(&[0.3, 0.4, 0.6]).expect("ci");
    assert!((bmil.robustness - m).abs() < 1e-12);
    assert!((bmil.robustness_ci95.expect("ci") - h).abs() < 1e-9);
    // relative to BC: mean robustness over BC's, 0.4333 / 0.3; the paired differences 0.1,
    // 0, 0.3: t = 0.1333 / (0.1528 / sqrt(3)) = 1.512 < t(0.975, 2) = 4.303
    let rust =
        funnel_eval::stats::paired_ratio(&[0.3, 0.4, 0.6], &[0.2, 0.4, 0.3], 0).expect("pairs");
    assert!((bmil.vs_bc.expect("ratio") - rust.ratio).abs() < 1e-9);
    assert!((bmil.vs_bc.expect("ratio") - 1.3 / 0.9).abs() < 1e-9);
    let d = [0.1f64, 0.0, 0.3];
    let md = d.iter().sum::<f64>() / 3.0;
    let sd = (d.iter().map(|v| (v - md).powi(2)).sum::<f64>() / 2.0).sqrt();
    assert!((bmil.vs_bc_t.expect("t") - md / (sd / 3f64.sqrt())).abs() < 1e-9);
    assert_eq!(bmil.vs_bc_significant, Some(false));
    assert!(rust.p_value.expect("p") > 0.05);
    assert!((bc.vs_bc.expect("bc ratio") - 1.0).abs() < 1e-12);
    assert_eq!((bc.vs_bc_t, bc.vs_bc_significant), (None, Some(false)));
    assert!((bc.expert_robustness - 0.99).abs() < 1e-12);
    let (xm, xh) = funnel_eval::stats::mean_t95(&reached).expect("ci");
    assert!((bmil.reached.expect("reached") - xm).abs() < 1e-12);
    assert!((bmil.reached_ci95.expect("reached ci") - xh).abs() < 1e-9);
    assert_eq!((bc.reached, bc.reached_ci95), (None, None));
    // the store's report prints the table the same runs' result files give
    let runs: Vec<funnel_eval::table::RunRow> = [("bc", [20, 40, 30]), ("bmil", [30, 40, 60])]
        .into_iter()
        .flat_map(|(method, r)| {
            r.into_iter()
                .enumerate()
                .map(move |(seed, k)| funnel_eval::table::RunRow {
                    env: "point-umaze".into(),
                    method: method.into(),
                    seed: seed as u64,
                    in_distribution: bc.in_dist,
                    robustness: f64::from(k) / 100.0,
                    expert_robustness: 0.99,
                    reached: (method == "bmil").then_some(reached[seed]),
                })
        })
        .collect();
    let paper = funnel_eval::table::PaperNumbers::from([(
        "point-umaze".to_string(),
        [
            ("bc".to_string(), (49.0, 1.9)),
            ("bmil".to_string(), (47.8, 3.5)),
        ]
        .into(),
    )]);
    let mut from_runs = funnel_eval::table::summarize(&runs, &paper);
    from_runs.sort_by_key(|r| r.method != "bc");
    let stored = funnel::report::store_runs(store.pool(), Some("s"))
        .await
        .expect("runs");
    assert_eq!(stored.len(), 6);
    let text = funnel::report::render(&stored, &paper, false);
    let table = funnel_eval::table::render_rows(&from_runs);
    assert!(text.starts_with("sweep 's' (code "), "{text}");
    assert!(text.contains(&table), "{text}\nwithout\n{table}");
    let md = funnel::report::render(&stored, &paper, true);
    assert!(
        md.contains(&funnel_eval::table::render_rows_markdown(&from_runs)),
        "{md}"
    );
}

#[tokio::test]
async fn a_table_of_two_code_versions_is_refused_unless_asked() {
    let dir = tempfile::tempdir().expect("tmp");
    let db = dir.path().join("mixed.db");
    let store = Store::open(&db).await.expect("open");
    store.submit(&plan(SWEEP), 0).await.expect("submit");
    let mut n = 0;
    loop {
        let version = if n % 2 == 0 {
            "0.1.0+aaaa"
        } else {
            "0.1.0+bbbb"
        };
        let Some(j) = store
            .lease("w", version, &[], &[], 10)
            .await
            .expect("lease")
            .job
        else {
            break;
        };
        let mut r = report(&j.lease_id, "w", 40);
        r.code_version = version.into();
        store.report_result(&r, 20).await.expect("report");
        n += 1;
    }
    store.close().await;
    let paper = funnel::report::Papers::default();
    let e = funnel::report::store_report(&db, None, &paper, false, false)
        .await
        .expect_err("two versions");
    let msg = e.to_string();
    assert!(
        msg.contains("sweep 's'")
            && msg.contains("0.1.0+aaaa")
            && msg.contains("--allow-mixed-versions"),
        "{msg}"
    );
    let text = funnel::report::store_report(&db, None, &paper, false, true)
        .await
        .expect("asked for");
    assert!(text.contains("0.1.0+aaaa, 0.1.0+bbbb"), "{text}");
    assert_eq!(
        funnel::report::study_marker(" results/x mixed-versions "),
        ("results/x", true)
    );
    assert_eq!(
        funnel::report::study_marker("results/x"),
        ("results/x", false)
    );
}

/// `just sweep` prints the report while its coordinator still has the store open: the rows
/// still in the write-ahead log must be in the report.
#[tokio::test]
async fn a_live_store_is_reported_with_the_rows_in_its_log() {
    let dir = tempfile::tempdir().expect("tmp");
    let db = dir.path().join("live.db");
    let store = Store::open(&db).await.expect("open");
    store.submit(&plan(SWEEP), 0).await.expect("submit");
    while let Some(j) = store
        .lease("w", "v", &[], &[], 10)
        .await
        .expect("lease")
        .job
    {
        store
            .report_result(&report(&j.lease_id, "w", 40), 20)
            .await
            .expect("report");
    }
    let paper = funnel::report::Papers::default();
    let text = funnel::report::store_report(&db, None, &paper, false, false)
        .await
        .expect("report of a live store");
    assert!(text.starts_with("sweep 's' (code "), "{text}");
    assert!(
        text.lines()
            .any(|l| l.starts_with("point-umaze") && l.contains("bmil")),
        "{text}"
    );
    store.close().await;
    // closed: the log is folded into the file, which is then read as immutable
    let text = funnel::report::store_report(&db, None, &paper, false, false)
        .await
        .expect("report of a closed store");
    assert!(
        text.lines()
            .any(|l| l.starts_with("point-umaze") && l.contains(" bc ")),
        "{text}"
    );
}

/// A store holding experiments and adversarial runs reports both: the robustness table and
/// the grid table (mean and min over seeds beside the slides' numbers).
#[tokio::test]
async fn a_mixed_store_reports_robustness_and_grid_tables() {
    use funnel_config::method::JobKind;
    use funnel_coordinator::fixtures::{MIXED_SWEEP, grid_report};
    let dir = tempfile::tempdir().expect("tmp");
    let db = dir.path().join("mixed.db");
    let store = Store::open(&db).await.expect("open");
    store.submit(&plan(MIXED_SWEEP), 0).await.expect("submit");
    let kinds = [JobKind::Experiment, JobKind::Adversarial];
    while let Some(j) = store
        .lease("w", "v", &[], &kinds, 10)
        .await
        .expect("lease")
        .job
    {
        // RIME seeds 0 and 1: cells (3000, 1500) and (4000, 2000); GAIL-mixture's higher
        let n = j.seed as f64 + if j.method == "rime" { 3.0 } else { 5.0 };
        let r = if j.kind == "adversarial" {
            grid_report(&j.lease_id, "w", &[1000.0 * n, 500.0 * n])
        } else {
            report(&j.lease_id, "w", 40)
        };
        store.report_result(&r, 20).await.expect("report");
    }
    store.close().await;
    let mut papers = funnel::report::Papers::default();
    papers
        .rime
        .entry("hopper-gravity-2".into())
        .or_default()
        .insert("rime".into(), (3000.0, 2000.0));
    let text = funnel::report::store_report(&db, None, &papers, false, false)
        .await
        .expect("report");
    assert!(text.contains("sweep 'm' (code test)"), "{text}");
    assert!(
        text.lines()
            .any(|l| l.starts_with("point-umaze") && l.contains(" bc ")),
        "{text}"
    );
    // RIME's grid means 2250 and 3000, mins 1500 and 2000
    let rime = text
        .lines()
        .find(|l| l.starts_with("hopper-gravity-2") && l.contains(" rime "))
        .unwrap_or_else(|| panic!("{text}"));
    assert!(rime.contains("2625 +- 4765"), "{rime}");
    assert!(rime.contains("3000.0") && rime.contains("2000.0"), "{rime}");
    let rime_at = text.find(" rime ").expect("rime");
    let gail_at = text.find(" gail-mixture ").expect("gail");
    assert!(rime_at < gail_at, "the slides' order: {text}");
    // the store's grids as one picture: a line per study and method, averaged over seeds
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_funnel"))
        .args(["adversarial", "plot", "--db"])
        .arg(&db)
        .args(["--out", "grid.png"])
        .current_dir(dir.path())
        .output()
        .expect("funnel runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(dir.path().join("grid.png").is_file());
    // a store of experiments only has nothing to draw
    let only = dir.path().join("only.db");
    let store = Store::open(&only).await.expect("open");
    store.close().await;
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_funnel"))
        .args(["adversarial", "plot", "--db"])
        .arg(&only)
        .args(["--out", "none.png"])
        .current_dir(dir.path())
        .output()
        .expect("funnel runs");
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("no finished 1-D grid runs"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Runs with a multi-goal evaluation get its table: per env and method the mean success
/// towards every other cell over seeds with its t-interval, beside the expert's; runs
/// without one add nothing.
#[tokio::test]
async fn the_multi_goal_table_follows_the_runs_goal_results() {
    let dir = tempfile::tempdir().expect("tmp");
    let db = dir.path().join("r.db");
    let store = Store::open(&db).await.expect("open");
    store.submit(&plan(SWEEP), 0).await.expect("submit");
    // bmil's seeds (standing in for a goal-conditioned row) carry goal results: 25, 50, 60 %
    // of the goals, the expert 100, 95, 100 %
    let goals = [(0.25, 1.0), (0.5, 0.95), (0.6, 1.0)];
    while let Some(j) = store
        .lease("w", "v", &[], &[], 10)
        .await
        .expect("lease")
        .job
    {
        let mut r = report(&j.lease_id, "w", 30);
        if j.method == "bmil" {
            let (p, e) = goals[j.seed as usize];
            r.result_json = format!(
                r#"{{"goals": {{"policy": {{"success": {{"rate": {p}}}}}, "expert": {{"success": {{"rate": {e}}}}}}}}}"#
            );
        }
        store.report_result(&r, 20).await.expect("report");
    }
    let runs = funnel::report::store_goal_runs(store.pool(), None)
        .await
        .expect("goal runs");
    assert_eq!(runs.len(), 3, "only the runs that have goal results");
    assert!(runs.iter().all(|r| r.method == "bmil"));
    let text = funnel::report::render_goals(&runs, false);
    let (m, h) = funnel_eval::stats::mean_t95(&[0.25, 0.5, 0.6]).expect("ci");
    let (em, eh) = funnel_eval::stats::mean_t95(&[1.0, 0.95, 1.0]).expect("ci");
    let cell = format!("{:.1} +- {:.1}", 100.0 * m, 100.0 * h);
    let expert = format!("{:.1} +- {:.1}", 100.0 * em, 100.0 * eh);
    assert!(
        text.contains(&cell) && text.contains(&expert),
        "{text}\nwithout {cell} / {expert}"
    );
    assert!(text.contains("multi-goal"), "{text}");
    // and the store's whole report carries it after the robustness table
    let papers = funnel::report::Papers::default();
    let whole = funnel::report::store_report(&db, None, &papers, false, true)
        .await
        .expect("report");
    let (robust, rest) = whole
        .split_once("towards every other free cell")
        .expect("goals table");
    assert!(robust.contains("sweep 's' (code "), "{whole}");
    assert!(rest.contains(&cell), "{whole}");
}

/// `funnel report --heatmaps`: one picture per method and one of the expert per maze env, the
/// cells pooled over seeds, from a store of real cell labels; a sweep of two code versions is
/// refused as its table is.
#[tokio::test]
async fn the_stores_heat_maps_pool_each_methods_cells_over_seeds() {
    let dir = tempfile::tempdir().expect("tmp");
    let db = dir.path().join("r.db");
    let store = Store::open(&db).await.expect("open");
    store.submit(&plan(SWEEP), 0).await.expect("submit");
    let mut n = 0;
    while let Some(j) = store
        .lease("w", "v", &[], &[], 10)
        .await
        .expect("lease")
        .job
    {
        let mut r = report(&j.lease_id, "w", 40);
        for counts in [r.policy.as_mut(), r.expert.as_mut()].into_iter().flatten() {
            for (cell, label) in counts.cells.iter_mut().zip(["r1c1", "r3c3"]) {
                cell.group = label.into();
            }
        }
        if n == 5 {
            r.code_version = "other".into();
        }
        store.report_result(&r, 20).await.expect("report");
        n += 1;
    }
    store.close().await;
    let configs = funnel_core::paths::configs_dir();
    let out = dir.path().join("maps");
    let e = funnel::heatmaps::write_heatmaps(&db, None, &configs, &out, false)
        .await
        .expect_err("two versions");
    assert!(e.to_string().contains("--allow-mixed-versions"), "{e}");
    // an output path that is a file is refused by name, before any picture is drawn
    let file = dir.path().join("a-file");
    std::fs::write(&file, b"").expect("write");
    let e = funnel::heatmaps::write_heatmaps(&db, None, &configs, &file, true)
        .await
        .expect_err("a file for a directory");
    assert!(
        e.to_string().contains("cannot create the directory") && e.to_string().contains("a-file"),
        "{e}"
    );
    let written = funnel::heatmaps::write_heatmaps(&db, None, &configs, &out, true)
        .await
        .expect("heat maps");
    let names: Vec<String> = written
        .iter()
        .map(|p| p.file_name().expect("name").to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        [
            "s-point-umaze-bc.png",
            "s-point-umaze-bmil.png",
            "s-point-umaze-expert.png"
        ]
    );
    for path in &written {
        let bytes = std::fs::read(path).expect("png");
        assert!(bytes.starts_with(b"\x89PNG"), "{}", path.display());
    }
    // the pooled counts behind them: 3 seeds x 20 of 50 per cell for each method
    let pool = funnel::report::open_read_only(&db).await.expect("open");
    let cells = funnel::heatmaps::store_cells(&pool, Some("s"))
        .await
        .expect("cells");
    let pooled = funnel::heatmaps::pool(&cells);
    let bc = pooled.iter().find(|p| p.actor == "bc").expect("bc");
    assert_eq!(bc.seeds, [0, 1, 2]);
    assert_eq!(bc.groups["r1c1"], (60, 150));
    let expert = pooled.iter().find(|p| p.actor == "expert").expect("expert");
    // the expert's 99 of 100 split 49 + 50 in each of 3 seeds, counted once per seed
    assert_eq!(expert.groups["r1c1"], (3 * 49, 150));
}
