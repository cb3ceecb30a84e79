//! Sweeps with real training: two workers, a worker killed mid-job (and its job continued
//! from its training state), a coordinator killed and restarted mid-sweep. Budgets are tiny (a few seconds per job).

use std::path::Path;
use std::time::Duration;

use funnel_system_tests::*;

/// One training-heavy test at a time (two cores).
static HEAVY: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

const NO_DUPLICATES: &str =
    "SELECT COUNT(*) FROM (SELECT job_id FROM runs GROUP BY job_id HAVING COUNT(*) > 1)";

/// Processes whose command line mentions `needle` (the jobs of a worker's work dir).
fn processes_mentioning(needle: &str) -> usize {
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return 0;
    };
    dir.filter_map(Result::ok)
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .bytes()
                .all(|b| b.is_ascii_digit())
        })
        .filter_map(|e| std::fs::read(e.path().join("cmdline")).ok())
        .filter(|c| String::from_utf8_lossy(c).contains(needle))
        .count()
}

#[tokio::test]
async fn two_workers_store_every_result_exactly_once() {
    let _heavy = HEAVY.lock().await;
    let dir = tempfile::tempdir().expect("tmp");
    let coord = Coordinator::start(&dir.path().join("f.db"), 0, &[]);
    let c = client(&coord.url());
    let s = submit(&c, &tiny_sweep("two", &["bc", "bmil"], &[0, 1], 60)).await;
    assert_eq!((s.jobs, s.created), (4, true));
    let work = dir.path().join("work");
    let mut a = Worker::start(&coord.url(), "wa", &work, true);
    let mut b = Worker::start(&coord.url(), "wb", &work, true);
    let st = wait_for(
        &c,
        s.sweep_id,
        Duration::from_secs(600),
        "4 jobs done",
        &[&a.log, &b.log, &coord.log],
        |s| s.done == 4,
    )
    .await;
    assert_eq!((st.failed, st.queued, st.leased), (0, 0, 0));
    // both workers leave once the coordinator is drained
    assert!(
        wait_exit(&mut a.child, Duration::from_secs(30)),
        "worker a did not exit"
    );
    assert!(
        wait_exit(&mut b.child, Duration::from_secs(30)),
        "worker b did not exit"
    );
    let db = &coord.db;
    assert_eq!(scalar(db, "SELECT COUNT(*) FROM runs").await, 4);
    assert_eq!(scalar(db, NO_DUPLICATES).await, 0);
    assert_eq!(
        scalar(db, "SELECT COUNT(DISTINCT worker_id) FROM runs").await,
        2
    );
    // 13 U-maze cells for the policy and for the expert, per run
    assert_eq!(scalar(db, "SELECT COUNT(*) FROM cells").await, 4 * 2 * 13);
    assert_eq!(
        scalar(db, "SELECT COUNT(*) FROM leases WHERE outcome = 'done'").await,
        4
    );
    assert_eq!(scalar(db, "SELECT COUNT(*) FROM summary").await, 2);
    // each run's artifacts are on disk
    let n = std::fs::read_dir(work.join("wa"))
        .into_iter()
        .chain(std::fs::read_dir(work.join("wb")))
        .flatten()
        .filter_map(Result::ok)
        .filter(|e| {
            e.path().join("result.json").exists() && e.path().join("policy.safetensors").exists()
        })
        .count();
    assert_eq!(n, 4);
}

/// A worker killed mid-training, twice over. First the next worker has a work dir of its
/// own: the job is leased again and done once, trained from the start (the killed worker's
/// training state is out of its reach). Then, in a second store, the next worker shares the
/// killed one's work dir (a cluster's shared file system): the job continues from the
/// training state the killed worker saved, and gives the same numbers as the run from the
/// start.
#[tokio::test]
async fn a_worker_killed_mid_job_has_its_job_done_once_continuing_in_a_shared_work_dir() {
    let _heavy = HEAVY.lock().await;
    let dir = tempfile::tempdir().expect("tmp");
    let every_epoch = ["--save-state-seconds", "0"];
    let mut stores = Vec::new();
    for shared in [false, true] {
        let name = if shared { "shared" } else { "own" };
        let base = dir.path().join(name);
        std::fs::create_dir_all(&base).expect("dir");
        let (coord, c) = one_job_sweep(&base, "kill").await;
        let work = base.join("work");
        let doomed_dir = work.join("doomed");
        let mut a = Worker::start_in(
            &coord.url(),
            "doomed",
            &work,
            &doomed_dir,
            false,
            &every_epoch,
        );
        wait_training(&c, &coord, &a, "doomed").await;
        // killed once the job has saved a training state
        let state = job_dir_of(&doomed_dir).join("train_state.safetensors");
        let t = std::time::Instant::now();
        while !state.is_file() {
            assert!(
                t.elapsed() < Duration::from_secs(120),
                "no training state at {}",
                state.display()
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        a.kill9();
        // its job process notices and exits too: no orphan keeps training
        let needle = doomed_dir.display().to_string();
        let t = std::time::Instant::now();
        while processes_mentioning(&needle) > 0 {
            assert!(
                t.elapsed() < Duration::from_secs(10),
                "the killed worker's job process lives on"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let rescuer_dir = if shared {
            doomed_dir.clone()
        } else {
            work.join("rescuer")
        };
        let b = Worker::start_in(
            &coord.url(),
            "rescuer",
            &work,
            &rescuer_dir,
            true,
            &every_epoch,
        );
        let st = wait_rescued(&c, &coord, &b).await;
        assert_eq!(st.jobs[0].attempts, 2);
        assert_done_once_by_rescuer(&coord.db, "doomed").await;
        let resumed = scalar(
            &coord.db,
            "SELECT COUNT(*) FROM runs WHERE json_extract(result_json, '$.train.resumed_at') IS NOT NULL",
        )
        .await;
        assert_eq!(resumed, i64::from(shared), "{name}");
        if shared {
            let at = scalar(
                &coord.db,
                "SELECT json_extract(result_json, '$.train.resumed_at[0].epoch') FROM runs",
            )
            .await;
            assert!((1..16).contains(&at), "resumed at epoch {at} of 16");
        }
        // attempt 2's state served and is gone; its policy and log are there
        let done = rescuer_dir
            .read_dir()
            .expect("work dir")
            .filter_map(Result::ok)
            .map(|e| e.path())
            .find(|p| p.to_string_lossy().ends_with("attempt2"))
            .expect("attempt 2's dir");
        assert!(!done.join("train_state.safetensors").exists());
        assert!(done.join("policy.safetensors").is_file());
        stores.push(coord);
    }
    // continued or from the start: the same numbers, the final loss to the bit
    for sql in [
        "SELECT robust_successes FROM runs",
        "SELECT in_dist_successes FROM runs",
        "SELECT CAST(final_policy_loss * 1e12 AS INTEGER) FROM runs",
    ] {
        assert_eq!(
            scalar(&stores[0].db, sql).await,
            scalar(&stores[1].db, sql).await,
            "{sql}"
        );
    }
}

/// A store with one BMIL job (16 epochs: still training at a heartbeat) and a 2 s lease:
/// long enough to heartbeat, short enough to expire quickly.
async fn one_job_sweep(dir: &Path, name: &str) -> (Coordinator, funnel_proto::Client) {
    let coord = Coordinator::start(&dir.join("f.db"), 0, &[]);
    let c = client(&coord.url());
    let s = submit(&c, &sweep_with_budget(name, &["bmil"], &[0], 2, 0.02)).await;
    assert_eq!(s.sweep_id, 1);
    (coord, c)
}

/// Until the job trains on `worker`.
async fn wait_training(c: &funnel_proto::Client, coord: &Coordinator, w: &Worker, worker: &str) {
    wait_for(
        c,
        1,
        Duration::from_secs(120),
        &format!("the job training on worker '{worker}'"),
        &[&w.log, &coord.log],
        |s| s.jobs[0].state == "leased" && s.jobs[0].progress.starts_with("train"),
    )
    .await;
}

/// Until the job is done (by the second worker `w`).
async fn wait_rescued(
    c: &funnel_proto::Client,
    coord: &Coordinator,
    w: &Worker,
) -> funnel_proto::v1::SweepSummary {
    wait_for(
        c,
        1,
        Duration::from_secs(300),
        "the job done by the second worker",
        &[&w.log, &coord.log],
        |s| s.done == 1,
    )
    .await
}

/// One run, by 'rescuer'; the lease of `lost` expired.
async fn assert_done_once_by_rescuer(db: &Path, lost: &str) {
    assert_eq!(scalar(db, "SELECT COUNT(*) FROM runs").await, 1);
    assert_eq!(scalar(db, NO_DUPLICATES).await, 0);
    assert_eq!(
        scalar(db, "SELECT COUNT(*) FROM runs WHERE worker_id = 'rescuer'").await,
        1
    );
    let expired =
        format!("SELECT COUNT(*) FROM leases WHERE worker_id = '{lost}' AND outcome = 'expired'");
    assert_eq!(scalar(db, &expired).await, 1);
}

#[tokio::test]
async fn a_coordinator_killed_and_restarted_mid_sweep_loses_and_duplicates_nothing() {
    let _heavy = HEAVY.lock().await;
    let dir = tempfile::tempdir().expect("tmp");
    let db = dir.path().join("f.db");
    let port = free_port();
    let mut coord = Coordinator::start(&db, port, &[]);
    let url = coord.url();
    let c = client(&url);
    let s = submit(&c, &tiny_sweep("restart", &["bc"], &[0, 1, 2], 20)).await;
    let work = dir.path().join("work");
    let mut w = Worker::start(&url, "steady", &work, true);
    wait_for(
        &c,
        s.sweep_id,
        Duration::from_secs(300),
        "the first result",
        &[&w.log, &coord.log],
        |s| s.done >= 1,
    )
    .await;
    coord.kill9();
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let mut coord = Coordinator::start(&db, port, &[]);
    let st = wait_for(
        &c,
        s.sweep_id,
        Duration::from_secs(300),
        "all 3 jobs after the restart",
        &[&w.log, &coord.log],
        |s| s.done == 3,
    )
    .await;
    assert_eq!((st.failed, st.total), (0, 3));
    assert!(
        wait_exit(&mut w.child, Duration::from_secs(30)),
        "worker did not exit"
    );
    // graceful shutdown on SIGTERM, then the file holds everything
    assert!(
        coord.terminate(),
        "coordinator did not exit cleanly on SIGTERM"
    );
    assert_eq!(scalar(&db, "SELECT COUNT(*) FROM runs").await, 3);
    assert_eq!(scalar(&db, NO_DUPLICATES).await, 0);
    assert_eq!(
        scalar(&db, "SELECT COUNT(*) FROM jobs WHERE state = 'done'").await,
        3
    );
    assert!(Path::new(&db).exists());
}

#[tokio::test]
async fn a_worker_stopped_with_sigterm_gives_its_job_back() {
    let _heavy = HEAVY.lock().await;
    let dir = tempfile::tempdir().expect("tmp");
    let coord = Coordinator::start(&dir.path().join("f.db"), 0, &[]);
    let c = client(&coord.url());
    // long enough (16 BMIL epochs, over a minute in a debug build) to be seen training: a
    // heartbeat reports progress every lease/3 = 5 s; short enough for the next worker to
    // train it again well within the limit below on a loaded host
    let s = submit(&c, &sweep_with_budget("term", &["bmil"], &[0], 15, 0.02)).await;
    let work = dir.path().join("work");
    let mut a = Worker::start(&coord.url(), "leaving", &work, false);
    wait_for(
        &c,
        s.sweep_id,
        Duration::from_secs(120),
        "the job training on worker 'leaving'",
        &[&a.log, &coord.log],
        |s| s.jobs[0].state == "leased" && s.jobs[0].progress.starts_with("train"),
    )
    .await;
    signal(&a.child, "TERM");
    assert!(
        wait_exit(&mut a.child, Duration::from_secs(20)),
        "worker did not exit cleanly on SIGTERM: {}",
        std::fs::read_to_string(&a.log).unwrap_or_default()
    );
    // back in the queue at once (no lease expiry needed), the attempt not counted
    let st = status(&c, s.sweep_id).await;
    assert_eq!(
        (st.jobs[0].state.as_str(), st.jobs[0].attempts),
        ("queued", 0)
    );
    assert_eq!(
        scalar(
            &coord.db,
            "SELECT COUNT(*) FROM leases WHERE outcome = 'given_back'"
        )
        .await,
        1
    );
    let needle = work.join("leaving").display().to_string();
    assert_eq!(processes_mentioning(&needle), 0, "its job process lives on");
    let b = Worker::start(&coord.url(), "next", &work, true);
    let st = wait_for(
        &c,
        s.sweep_id,
        Duration::from_secs(300),
        "the job done by the next worker",
        &[&b.log, &coord.log],
        |s| s.done == 1,
    )
    .await;
    assert_eq!(st.jobs[0].attempts, 1);
}

/// The directory of a job that already holds the checkpoint this code trained for it (the
/// same job run again into another store here; in practice an attempt stopped after
/// training) is evaluated without training again, with the same counts. Job 1 of a third
/// store is another seed: it gets its own directory, trains, and leaves the first one alone.
#[tokio::test]
async fn a_job_dir_with_its_own_checkpoint_is_evaluated_without_training_again() {
    let _heavy = HEAVY.lock().await;
    let dir = tempfile::tempdir().expect("tmp");
    let work = dir.path().join("work");
    let sweep = tiny_sweep("again", &["bmil"], &[0], 60);
    let mut robust = Vec::new();
    // the job dirs' files after the second store: (path, bytes)
    let mut kept: Vec<(std::path::PathBuf, Vec<u8>)> = Vec::new();
    for (store, sweep) in [
        ("first.db", sweep.clone()),
        ("second.db", sweep),
        ("third.db", tiny_sweep("seed1", &["bmil"], &[1], 60)),
    ] {
        let coord = Coordinator::start(&dir.path().join(store), 0, &[]);
        let c = client(&coord.url());
        let s = submit(&c, &sweep).await;
        let mut w = Worker::start(&coord.url(), "w", &work, true);
        wait_for(
            &c,
            s.sweep_id,
            Duration::from_secs(300),
            "the job done",
            &[&w.log, &coord.log],
            |s| s.done == 1,
        )
        .await;
        assert!(
            wait_exit(&mut w.child, Duration::from_secs(30)),
            "worker did not exit"
        );
        let resumed = scalar(
            &coord.db,
            "SELECT COUNT(*) FROM runs WHERE json_extract(result_json, '$.train.resumed_from') IS NOT NULL",
        )
        .await;
        assert_eq!(resumed, i64::from(store == "second.db"), "{store}");
        robust.push(scalar(&coord.db, "SELECT robust_successes FROM runs").await);
        if store == "second.db" {
            for e in std::fs::read_dir(work.join("w")).expect("work dir") {
                let d = e.expect("entry").path();
                for f in ["policy.safetensors", "result.json"] {
                    if d.join(f).is_file() {
                        let bytes = std::fs::read(d.join(f)).expect("read");
                        kept.push((d.join(f), bytes));
                    }
                }
            }
        }
    }
    assert_eq!(robust[0], robust[1]);
    // the third store's job 1 wrote nothing over the first job's files
    assert_eq!(
        kept.len(),
        2,
        "{:?}",
        kept.iter().map(|k| &k.0).collect::<Vec<_>>()
    );
    for (path, bytes) in &kept {
        assert!(
            std::fs::read(path).expect("still there") == *bytes,
            "{} was rewritten",
            path.display()
        );
    }
    let work = work.join("w");
    let dirs: Vec<String> = std::fs::read_dir(&work)
        .expect("work dir")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .filter(|d| d.starts_with("job"))
        .collect();
    assert_eq!(dirs.len(), 2, "{dirs:?}");
    for seed in ["seed0", "seed1"] {
        let d = dirs
            .iter()
            .find(|d| d.starts_with("job1-bmil-point-umaze-") && d.contains(seed))
            .unwrap_or_else(|| panic!("no {seed} dir in {dirs:?}"));
        assert!(work.join(d).join("result.json").is_file(), "{d}");
    }
}

/// The link between a worker and the coordinator cut mid-job for longer than the lease (a
/// relay that stops carrying bytes; traffic stays on this machine): the lease expires, a
/// second worker does the job, the cut-off worker's job process runs to its end, and its
/// report, which gets through once the link is back, is refused (or, when a heartbeat gets
/// through first, never sent: the lease is over). One run, the live lease's.
#[tokio::test]
async fn a_worker_cut_off_mid_job_has_its_late_report_refused_and_the_job_done_once() {
    let _heavy = HEAVY.lock().await;
    let dir = tempfile::tempdir().expect("tmp");
    let (coord, c) = one_job_sweep(dir.path(), "cut").await;
    let link = Link::to(&coord.addr).await;
    let work = dir.path().join("work");
    let a = Worker::start(&link.url(), "cut-off", &work, false);
    wait_training(&c, &coord, &a, "cut-off").await;
    link.cut();
    wait_for(
        &c,
        1,
        Duration::from_secs(30),
        "the cut-off worker's lease expired",
        &[&a.log, &coord.log],
        |s| s.jobs[0].state == "queued",
    )
    .await;
    let b = Worker::start(&coord.url(), "rescuer", &work, true);
    wait_rescued(&c, &coord, &b).await;
    // the cut-off worker knows nothing yet: its job process finishes and writes its result
    let result = job_dir_of(&work.join("cut-off")).join("result.json");
    let t = std::time::Instant::now();
    while !result.is_file() {
        assert!(
            t.elapsed() < Duration::from_secs(300),
            "the cut-off worker's job did not finish:\n{}",
            std::fs::read_to_string(&a.log).unwrap_or_default()
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    link.restore();
    let t = std::time::Instant::now();
    loop {
        let log = std::fs::read_to_string(&a.log).unwrap_or_default();
        if log.contains("result refused") {
            assert!(log.contains("lease"), "{log}");
            break;
        }
        // or a heartbeat got through first and told it the lease is over, so it never sent
        // the result (on a loaded machine the heartbeat can win the race to the coordinator)
        if log.contains("lease lost") {
            break;
        }
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "the late report was neither refused nor dropped for the lost lease:\n{log}"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let db = &coord.db;
    assert_done_once_by_rescuer(db, "cut-off").await;
    // the run is the live lease's
    assert_eq!(
        scalar(
            db,
            "SELECT COUNT(*) FROM runs r JOIN leases l ON l.lease_id = r.lease_id \
             WHERE l.worker_id = 'rescuer' AND l.outcome = 'done'"
        )
        .await,
        1
    );
}

/// The one job directory under a worker's work dir.
fn job_dir_of(work: &Path) -> std::path::PathBuf {
    let t = std::time::Instant::now();
    loop {
        if let Some(d) = std::fs::read_dir(work)
            .into_iter()
            .flatten()
            .filter_map(Result::ok)
            .map(|e| e.path())
            .find(|p| {
                p.is_dir()
                    && p.file_name()
                        .is_some_and(|n| n.to_string_lossy().starts_with("job"))
            })
        {
            return d;
        }
        assert!(
            t.elapsed() < Duration::from_secs(30),
            "no job dir in {}",
            work.display()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// A tiny RIME job on the Hopper gravity study (1.0x and 1.5x, whose experts are committed):
/// 40 PPO updates, a two-value grid of one episode each.
fn rime_sweep(name: &str, lease_seconds: u32) -> String {
    format!(
        r#"name = "{name}"
studies = ["hopper-gravity-2"]
methods = ["rime"]
seeds = [0]
max_attempts = 3
lease_seconds = {lease_seconds}
[method_overrides.rime]
envs = ["hopper", "hopper-gravity1.5"]
steps_per_env = 2560
demos.episodes = 1
ppo = {{ num_steps = 64, num_minibatches = 4, update_epochs = 2 }}
discriminator = {{ batch_size = 32, epochs = 1, warmup_updates = 1, warmup_epochs = 2 }}
eval = {{ scales = [0.5, 1.0], episodes = 1 }}
"#
    )
}

/// An adversarial job through the service: a worker that names no kinds (one that predates
/// them) is never handed it; a worker killed mid-training loses its lease, and a second
/// worker sharing its work dir continues the run from the saved state (not from the start);
/// the grid lands in grid_runs and grid_cells, once.
#[tokio::test]
async fn an_adversarial_job_killed_mid_training_continues_and_stores_its_grid() {
    let _heavy = HEAVY.lock().await;
    let dir = tempfile::tempdir().expect("tmp");
    let coord = Coordinator::start(&dir.path().join("f.db"), 0, &[]);
    let c = client(&coord.url());
    let s = submit(&c, &rime_sweep("adv", 3)).await;
    assert_eq!(s.jobs, 1);
    let old = c
        .clone()
        .lease_job(funnel_proto::v1::LeaseJobRequest {
            worker_id: "old".into(),
            code_version: "old".into(),
            methods: Vec::new(),
            kinds: Vec::new(),
        })
        .await
        .expect("lease")
        .into_inner();
    assert!(old.job.is_none() && old.drained, "{old:?}");
    let work = dir.path().join("work");
    let shared = work.join("shared");
    let every_update = ["--save-state-seconds", "0"];
    let mut lost = Worker::start_in(&coord.url(), "lost", &work, &shared, false, &every_update);
    // until its training state is past a few updates
    let t = std::time::Instant::now();
    let state = loop {
        let found = std::fs::read_dir(&shared)
            .into_iter()
            .flatten()
            .filter_map(Result::ok)
            .map(|e| e.path().join("state.safetensors"))
            .find(|p| p.is_file());
        if let Some(p) = found {
            break p;
        }
        assert!(
            t.elapsed() < Duration::from_secs(300),
            "no training state: {}",
            std::fs::read_to_string(&lost.log).unwrap_or_default()
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    tokio::time::sleep(Duration::from_millis(500)).await;
    lost.kill9();
    assert!(state.is_file());
    let mut rescuer = Worker::start_in(&coord.url(), "rescuer", &work, &shared, true, &[]);
    wait_for(
        &c,
        s.sweep_id,
        Duration::from_secs(300),
        "the adversarial job done by the rescuer",
        &[&rescuer.log, &coord.log],
        |s| s.done == 1,
    )
    .await;
    assert!(wait_exit(&mut rescuer.child, Duration::from_secs(30)));
    let db = &coord.db;
    assert_eq!(scalar(db, "SELECT COUNT(*) FROM runs").await, 0);
    assert_eq!(
        scalar(
            db,
            "SELECT COUNT(*) FROM grid_runs WHERE worker_id = 'rescuer'"
        )
        .await,
        1
    );
    assert_eq!(
        scalar(
            db,
            "SELECT COUNT(*) FROM grid_cells WHERE gravity_scale IN (0.5, 1.0) AND mass_scale IS NULL"
        )
        .await,
        2
    );
    assert_eq!(
        scalar(
            db,
            "SELECT COUNT(*) FROM leases WHERE worker_id = 'lost' AND outcome = 'expired'"
        )
        .await,
        1
    );
    assert_eq!(scalar(db, "SELECT updates FROM grid_runs").await, 40);
    assert_eq!(scalar(db, "SELECT COUNT(*) FROM grid_summary").await, 1);
    // the rescuer continued the run where the lost worker's state left it
    let result_dir = std::fs::read_dir(&shared)
        .expect("work dir")
        .filter_map(Result::ok)
        .map(|e| e.path())
        .find(|p| p.join("result.json").is_file())
        .expect("a result");
    let result: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(result_dir.join("result.json")).expect("result.json"),
    )
    .expect("json");
    let resumed = result["train"]["resumed_at_updates"]
        .as_array()
        .expect("resumed_at_updates");
    assert_eq!(resumed.len(), 1, "{result}");
    assert!(
        resumed[0].as_u64().is_some_and(|u| u > 0 && u < 40),
        "{result}"
    );
    assert!(result_dir.join("grid.png").is_file());
}
