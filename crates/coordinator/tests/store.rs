//! The results store on real SQLite files, with a hand-driven clock: leases, expiry,
//! idempotent reports, failures, cancel, restart, and the SQL views.

use funnel_config::method::JobKind;
use funnel_coordinator::fixtures::{MIXED_SWEEP, SWEEP, grid_report, plan, report};
use funnel_coordinator::store::{Store, StoreError};
use funnel_proto::v1;

async fn count(store: &Store, sql: &str) -> i64 {
    sqlx::query_scalar(sql)
        .fetch_one(store.pool())
        .await
        .expect("count")
}

/// The next job for `worker` (any method) at `now`; panics when there is none.
async fn lease_one(store: &Store, worker: &str, now: i64) -> v1::Job {
    store
        .lease(worker, "v", &[], &[], now)
        .await
        .expect("lease")
        .job
        .expect("a job")
}

#[tokio::test]
async fn lease_report_duplicate_stale_and_foreign() {
    let dir = tempfile::tempdir().expect("tmp");
    let store = Store::open(&dir.path().join("r.db")).await.expect("open");
    let s = store.submit(&plan(SWEEP), 0).await.expect("submit");
    assert_eq!((s.jobs, s.created), (6, true));
    // resubmitting the same sweep is the same sweep; other contents under the name: refused
    let again = store.submit(&plan(SWEEP), 1).await.expect("again");
    assert_eq!((again.sweep_id, again.created), (s.sweep_id, false));
    // an edited comment or description changes no job: still the same sweep, first text kept
    let edited = plan(&format!("# a comment\n{SWEEP}description = \"edited\"\n"));
    assert_ne!(edited.hash, plan(SWEEP).hash);
    let resumed = store.submit(&edited, 1).await.expect("edited");
    assert_eq!((resumed.sweep_id, resumed.created), (s.sweep_id, false));
    let stored: String = sqlx::query_scalar("SELECT sweep_toml FROM sweeps")
        .fetch_one(store.pool())
        .await
        .expect("sweep_toml");
    assert_eq!(stored, SWEEP);
    for changed in [
        SWEEP.replace("[0, 1, 2]", "[0, 1]"),
        SWEEP.replace("[0, 1, 2]", "[0, 2, 1]"),
        SWEEP.replace("budget = 0.01", "budget = 0.02"),
        SWEEP.replace("max_attempts = 2", "max_attempts = 3"),
        format!("{SWEEP}[overrides]\neval.trials_per_group = 3\n"),
    ] {
        assert!(
            matches!(
                store.submit(&plan(&changed), 1).await,
                Err(StoreError::NameTaken(_))
            ),
            "{changed}"
        );
    }
    assert_eq!(count(&store, "SELECT COUNT(*) FROM jobs").await, 6);

    let a = lease_one(&store, "wa", 1000).await;
    assert_eq!((a.attempt, a.lease_deadline_ms), (1, 11_000));
    let b = lease_one(&store, "wb", 1000).await;
    assert_ne!(a.job_id, b.job_id);

    // a foreign worker's report is refused and stores nothing
    let e = store
        .report_result(&report(&a.lease_id, "wb", 30), 2000)
        .await;
    assert!(matches!(e, Err(StoreError::Lease { .. })), "{e:?}");
    assert_eq!(count(&store, "SELECT COUNT(*) FROM runs").await, 0);
    // an inconsistent report is refused
    let mut bad = report(&a.lease_id, "wa", 30);
    if let Some(p) = bad.policy.as_mut() {
        p.robust_successes = 200;
    }
    assert!(matches!(
        store.report_result(&bad, 2000).await,
        Err(StoreError::InvalidReport(_))
    ));

    // the real report, then the same again: one row
    let (run, dup) = store
        .report_result(&report(&a.lease_id, "wa", 30), 2000)
        .await
        .expect("report");
    assert!(!dup);
    let (run2, dup2) = store
        .report_result(&report(&a.lease_id, "wa", 31), 2500)
        .await
        .expect("dup");
    assert_eq!((run2, dup2), (run, true));
    assert_eq!(count(&store, "SELECT COUNT(*) FROM runs").await, 1);
    assert_eq!(count(&store, "SELECT robust_successes FROM runs").await, 30);
    assert_eq!(count(&store, "SELECT COUNT(*) FROM cells").await, 4);

    // b stops heartbeating: at 12 s its lease has expired; its report is stale
    let hb = store
        .heartbeat(&b.lease_id, "wb", "train 1/8", 5000)
        .await
        .expect("hb");
    assert_eq!(hb, 15_000);
    let e = store
        .report_result(&report(&b.lease_id, "wb", 30), 15_001)
        .await;
    assert!(matches!(e, Err(StoreError::Lease { .. })), "{e:?}");
    assert_eq!(count(&store, "SELECT COUNT(*) FROM runs").await, 1);
    let e = store.heartbeat(&b.lease_id, "wb", "", 15_002).await;
    assert!(matches!(e, Err(StoreError::Lease { .. })));
    // the job is queued again and leased with attempt 2
    let again = loop {
        let j = lease_one(&store, "wc", 16_000).await;
        if j.job_id == b.job_id {
            break j;
        }
    };
    assert_eq!(again.attempt, 2);
    // its second lease expires too: attempts used up -> failed with the last error
    store.status(None, false, 30_000).await.expect("status");
    let st = store
        .status(Some(s.sweep_id), true, 30_000)
        .await
        .expect("status");
    let job = st[0]
        .jobs
        .iter()
        .find(|j| j.job_id == b.job_id)
        .expect("job b");
    assert_eq!(job.state, "failed");
    assert!(
        job.last_error.contains("stopped heartbeating"),
        "{}",
        job.last_error
    );
}

#[tokio::test]
async fn leases_go_seed_by_seed_so_a_sweep_cut_short_holds_whole_seeds() {
    let dir = tempfile::tempdir().expect("tmp");
    let store = Store::open(&dir.path().join("r.db")).await.expect("open");
    store.submit(&plan(SWEEP), 0).await.expect("submit");
    let mut order = Vec::new();
    for i in 0..6 {
        let j = lease_one(&store, &format!("w{i}"), 1000).await;
        order.push((j.seed, j.method));
    }
    let expected: Vec<(u64, String)> = [0, 1, 2]
        .into_iter()
        .flat_map(|s| [(s, "bc".to_string()), (s, "bmil".to_string())])
        .collect();
    assert_eq!(order, expected);
}

#[tokio::test]
async fn a_method_filter_leases_only_those_methods_and_drains_on_them_alone() {
    let dir = tempfile::tempdir().expect("tmp");
    let store = Store::open(&dir.path().join("r.db")).await.expect("open");
    store.submit(&plan(SWEEP), 0).await.expect("submit");
    let bmil = ["bmil".to_string()];
    for i in 0..3 {
        let out = store
            .lease("w", "v", &bmil, &[], 100 + i)
            .await
            .expect("lease");
        let j = out.job.expect("a bmil job");
        assert_eq!(j.method, "bmil");
        store
            .report_result(&report(&j.lease_id, "w", 40), 200 + i)
            .await
            .expect("report");
    }
    // every bmil job is done: drained for this worker, while the bc jobs wait for others
    let out = store.lease("w", "v", &bmil, &[], 300).await.expect("lease");
    assert!(out.job.is_none() && out.drained);
    let any = store.lease("w", "v", &[], &[], 300).await.expect("lease");
    assert_eq!(any.job.expect("a bc job").method, "bc");
    let both = ["bc".to_string(), "bmil".to_string()];
    let out = store
        .lease("w2", "v", &both, &[], 300)
        .await
        .expect("lease");
    assert_eq!(out.job.expect("a bc job").method, "bc");
    assert_eq!(
        count(
            &store,
            "SELECT COUNT(*) FROM jobs WHERE method = 'bc' AND state = 'queued'"
        )
        .await,
        1
    );
}

#[tokio::test]
async fn failures_give_backs_cancel_and_restart() {
    let dir = tempfile::tempdir().expect("tmp");
    let db = dir.path().join("r.db");
    let id;
    let kept;
    {
        let store = Store::open(&db).await.expect("open");
        id = store
            .submit(&plan(SWEEP), 0)
            .await
            .expect("submit")
            .sweep_id;
        let j = lease_one(&store, "w", 0).await;
        // given back: queued again, attempt not used up
        let st = store
            .report_failure(
                &v1::ReportFailureRequest {
                    lease_id: j.lease_id.clone(),
                    worker_id: "w".into(),
                    error: "stopping".into(),
                    give_back: true,
                },
                100,
            )
            .await
            .expect("give back");
        assert_eq!(st, "queued");
        let j2 = lease_one(&store, "w", 200).await;
        assert_eq!((j2.job_id, j2.attempt), (j.job_id, 1));
        // failed twice = max_attempts -> failed with the error text
        let fail = |lease: String| v1::ReportFailureRequest {
            lease_id: lease,
            worker_id: "w".into(),
            error: "training diverged at epoch 3".into(),
            give_back: false,
        };
        assert_eq!(
            store
                .report_failure(&fail(j2.lease_id.clone()), 300)
                .await
                .expect("f"),
            "queued"
        );
        let j3 = lease_one(&store, "w", 400).await;
        assert_eq!((j3.job_id, j3.attempt), (j.job_id, 2));
        assert_eq!(
            store
                .report_failure(&fail(j3.lease_id.clone()), 500)
                .await
                .expect("f"),
            "failed"
        );
        // a second failure report on the same lease is refused
        assert!(store.report_failure(&fail(j3.lease_id), 600).await.is_err());
        kept = lease_one(&store, "w", 700).await;
        store.close().await;
    }
    // restart: the leased job is still leased to its worker, and its heartbeat works
    let store = Store::open(&db).await.expect("reopen");
    let st = store.status(Some(id), true, 800).await.expect("status");
    assert_eq!((st[0].failed, st[0].leased, st[0].queued), (1, 1, 4));
    store
        .heartbeat(&kept.lease_id, "w", "x", 900)
        .await
        .expect("heartbeat after restart");
    // cancel: queued and running jobs are cancelled; the runner is told at its heartbeat
    let (queued, running) = store.cancel(id, 1000).await.expect("cancel");
    assert_eq!((queued, running), (4, 1));
    let e = store.heartbeat(&kept.lease_id, "w", "x", 1100).await;
    assert!(
        matches!(e, Err(StoreError::Lease { ref why, .. }) if why.contains("cancelled")),
        "{e:?}"
    );
    let out = store.lease("w", "v", &[], &[], 1200).await.expect("lease");
    assert!(out.job.is_none() && out.drained);
    assert!(matches!(
        store.cancel(999, 0).await,
        Err(StoreError::NoSweep(999))
    ));
}

#[tokio::test]
async fn adversarial_jobs_go_to_workers_that_run_them_and_their_grids_to_grid_runs() {
    let dir = tempfile::tempdir().expect("tmp");
    let store = Store::open(&dir.path().join("r.db")).await.expect("open");
    let s = store.submit(&plan(MIXED_SWEEP), 0).await.expect("submit");
    assert_eq!(s.jobs, 6);
    assert_eq!(
        count(
            &store,
            "SELECT COUNT(*) FROM jobs WHERE kind = 'adversarial'"
        )
        .await,
        4
    );
    // a worker that names no kinds runs experiments only (as before adversarial jobs were)
    for i in 0..2 {
        let j = lease_one(&store, "old", 10 + i).await;
        assert_eq!((j.kind.as_str(), j.method.as_str()), ("experiment", "bc"));
        // an experiment's report needs counts, not a grid
        let e = store
            .report_result(&grid_report(&j.lease_id, "old", &[1.0]), 20)
            .await
            .expect_err("a grid for an experiment");
        assert!(e.to_string().contains("experiment job"), "{e}");
        store
            .report_result(&report(&j.lease_id, "old", 40), 20 + i)
            .await
            .expect("report");
    }
    let out = store.lease("old", "v", &[], &[], 30).await.expect("lease");
    assert!(
        out.job.is_none() && out.drained,
        "the adversarial jobs wait"
    );
    let both = [JobKind::Experiment, JobKind::Adversarial];
    let rime = ["rime".to_string()];
    let mut leased = Vec::new();
    for i in 0..2 {
        let j = store
            .lease("new", "v", &rime, &both, 40 + i)
            .await
            .expect("lease")
            .job
            .expect("a rime job");
        assert_eq!(
            (j.kind.as_str(), j.method.as_str(), j.env.as_str()),
            ("adversarial", "rime", "hopper-gravity-2")
        );
        leased.push(j);
    }
    // counts for a grid job, and grids that do not add up, are refused
    let j = &leased[0];
    let e = store
        .report_result(&report(&j.lease_id, "new", 40), 50)
        .await
        .expect_err("counts for an adversarial job");
    assert!(e.to_string().contains("adversarial job"), "{e}");
    let mut wrong = grid_report(&j.lease_id, "new", &[100.0, 300.0]);
    if let Some(g) = wrong.grid.as_mut() {
        g.min = 150.0;
    }
    assert!(matches!(
        store.report_result(&wrong, 50).await,
        Err(StoreError::InvalidReport(_))
    ));
    let mut mass = grid_report(&j.lease_id, "new", &[100.0]);
    if let Some(g) = mass.grid.as_mut() {
        g.cells[0].mass_scale = 1.5;
    }
    assert!(matches!(
        store.report_result(&mass, 50).await,
        Err(StoreError::InvalidReport(_))
    ));
    let (run, dup) = store
        .report_result(&grid_report(&j.lease_id, "new", &[100.0, 300.0]), 60)
        .await
        .expect("grid");
    assert!(!dup);
    // the same report again is the same run
    let again = store
        .report_result(&grid_report(&j.lease_id, "new", &[100.0, 300.0]), 61)
        .await
        .expect("again");
    assert_eq!(again, (run, true));
    store
        .report_result(
            &grid_report(&leased[1].lease_id, "new", &[200.0, 500.0, 800.0]),
            62,
        )
        .await
        .expect("grid");
    assert_eq!(count(&store, "SELECT COUNT(*) FROM grid_cells").await, 5);
    assert_eq!(
        count(
            &store,
            "SELECT COUNT(*) FROM grid_cells WHERE mass_scale IS NULL AND gravity_scale > 0"
        )
        .await,
        5
    );
    let (seeds, mean, mean_ci, min, min_ci): (i64, f64, f64, f64, f64) = sqlx::query_as(
        "SELECT seeds, grid_mean, grid_mean_ci95, grid_min, grid_min_ci95 FROM grid_summary
         WHERE method = 'rime' AND study = 'hopper-gravity-2'",
    )
    .fetch_one(store.pool())
    .await
    .expect("summary");
    // seed means 200 and 500, mins 100 and 200: t_{0.975, 1} * s / sqrt(2) = t * 150, t * 50
    let t = t975_1();
    assert_eq!((seeds, mean, min), (2, 350.0, 150.0));
    assert!((mean_ci - t * 150.0).abs() < 1e-6, "{mean_ci}");
    assert!((min_ci - t * 50.0).abs() < 1e-6, "{min_ci}");
    // the experiments' views hold the experiments only
    assert_eq!(count(&store, "SELECT COUNT(*) FROM run_results").await, 2);
}

/// t_{0.975, 1}, as the store's `t_quantiles` holds it.
fn t975_1() -> f64 {
    12.706_204_736_174_69
}
