//! Load on one coordinator: `workers` in-process clients (each on its own connection, as
//! worker processes would be) lease tiny jobs, heartbeat once and report, for a bounded time.
//! Prints leases per second and the p50 / p99 / max latency of LeaseJob, Heartbeat and
//! ReportResult, then checks the store: every lease handed out ended in exactly one run (0
//! lost), no job has two runs (0 duplicated). Exits non-zero when a check fails.
//!
//! `just bench-load [workers] [seconds]` (the real `coordinator` binary of this build, a real
//! SQLite file in a temp dir, gRPC over 127.0.0.1).

use std::time::{Duration, Instant};

use funnel_proto::v1;
use funnel_system_tests::*;
use hdrhistogram::Histogram;

#[derive(Default)]
struct Tally {
    leased: u64,
    stored: u64,
    duplicates: u64,
    errors: Vec<String>,
}

struct Latencies {
    lease: Histogram<u64>,
    heartbeat: Histogram<u64>,
    report: Histogram<u64>,
}

impl Latencies {
    fn new() -> Self {
        let h = || Histogram::new_with_bounds(1, 60_000_000, 3).expect("histogram bounds");
        Self {
            lease: h(),
            heartbeat: h(),
            report: h(),
        }
    }

    fn add(&mut self, o: &Self) {
        for (a, b) in [
            (&mut self.lease, &o.lease),
            (&mut self.heartbeat, &o.heartbeat),
            (&mut self.report, &o.report),
        ] {
            a.add(b).expect("same bounds");
        }
    }
}

fn micros(t: Instant) -> u64 {
    u64::try_from(t.elapsed().as_micros())
        .unwrap_or(u64::MAX)
        .max(1)
}

/// Counts of 13 cells (a U-maze's S_R groups), as a point-maze job reports them.
fn counts() -> v1::Counts {
    let cells: Vec<v1::Cell> = (0..13)
        .map(|i| v1::Cell {
            group: format!("cell-{i}"),
            successes: 1,
            trials: 2,
        })
        .collect();
    v1::Counts {
        in_dist_successes: 3,
        in_dist_trials: 4,
        robust_successes: 13,
        robust_trials: 26,
        cells,
    }
}

async fn worker(url: String, id: String, until: Instant) -> (Tally, Latencies) {
    let c = client(&url);
    let (mut tally, mut lat) = (Tally::default(), Latencies::new());
    while Instant::now() < until {
        let t = Instant::now();
        let job = c
            .clone()
            .lease_job(v1::LeaseJobRequest {
                worker_id: id.clone(),
                code_version: "load".into(),
                methods: Vec::new(),
                kinds: Vec::new(),
            })
            .await;
        let job = match job {
            Ok(r) => r.into_inner().job,
            Err(s) => {
                tally.errors.push(format!("{id} LeaseJob: {}", s.message()));
                continue;
            }
        };
        let _ = lat.lease.record(micros(t));
        let Some(job) = job else {
            break;
        };
        tally.leased += 1;
        let t = Instant::now();
        let beat = c
            .clone()
            .heartbeat(v1::HeartbeatRequest {
                lease_id: job.lease_id.clone(),
                worker_id: id.clone(),
                progress: "train 1/1".into(),
            })
            .await;
        let _ = lat.heartbeat.record(micros(t));
        if let Err(s) = beat {
            tally
                .errors
                .push(format!("{id} Heartbeat: {}", s.message()));
        }
        let t = Instant::now();
        let r = c
            .clone()
            .report_result(v1::ReportResultRequest {
                lease_id: job.lease_id.clone(),
                worker_id: id.clone(),
                policy: Some(counts()),
                expert: Some(counts()),
                losses: Some(v1::LossSummary::default()),
                timings: Some(v1::Timings::default()),
                code_version: "load".into(),
                env_config_hash: "load".into(),
                artifacts: "none".into(),
                result_json: "{}".into(),
                grid: None,
            })
            .await;
        let _ = lat.report.record(micros(t));
        match r {
            Ok(r) if r.get_ref().duplicate => tally.duplicates += 1,
            Ok(_) => tally.stored += 1,
            Err(s) => tally.errors.push(format!(
                "{id} ReportResult job {}: {}",
                job.job_id,
                s.message()
            )),
        }
    }
    (tally, lat)
}

fn row(name: &str, h: &Histogram<u64>) -> String {
    let ms = |v: u64| v as f64 / 1000.0;
    format!(
        "| {name:<12} | {:>7} | {:>8.2} | {:>8.2} | {:>8.2} |",
        h.len(),
        ms(h.value_at_quantile(0.5)),
        ms(h.value_at_quantile(0.99)),
        ms(h.max())
    )
}

#[tokio::main]
async fn main() {
    // `cargo bench` passes `--bench`; the rest are ours
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let workers: usize = args.first().and_then(|a| a.parse().ok()).unwrap_or(64);
    let seconds: f64 = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(20.0);
    // a sweep holds at most 10,000 jobs
    let (sweeps, per_sweep) = (3, 10_000usize);

    let dir = tempfile::tempdir().expect("tmp");
    let coord = Coordinator::start(&dir.path().join("load.db"), 0, &[]);
    let c = client(&coord.url());
    let seeds: Vec<String> = (0..per_sweep).map(|s| s.to_string()).collect();
    let t = Instant::now();
    let mut queued = 0;
    for i in 0..sweeps {
        let sweep = format!(
            "name = \"load-{i}\"\nenvs = [\"point-umaze\"]\nmethods = [\"bc\"]\nseeds = [{}]\n\
             budget = 0.001\nmax_attempts = 3\nlease_seconds = 60\n",
            seeds.join(", ")
        );
        queued += submit(&c, &sweep).await.jobs;
    }
    println!(
        "coordinator {} over {}: {queued} jobs queued in {:.1} s",
        coord.addr,
        coord.db.display(),
        t.elapsed().as_secs_f64()
    );

    let start = Instant::now();
    let until = start + Duration::from_secs_f64(seconds);
    let tasks: Vec<_> = (0..workers)
        .map(|i| tokio::spawn(worker(coord.url(), format!("load-{i}"), until)))
        .collect();
    let (mut tally, mut lat) = (Tally::default(), Latencies::new());
    for task in tasks {
        let (t, l) = task.await.expect("worker task");
        tally.leased += t.leased;
        tally.stored += t.stored;
        tally.duplicates += t.duplicates;
        tally.errors.extend(t.errors);
        lat.add(&l);
    }
    let wall = start.elapsed().as_secs_f64();

    let db = &coord.db;
    let runs = scalar(db, "SELECT COUNT(*) FROM runs").await;
    let double = scalar(
        db,
        "SELECT COUNT(*) FROM (SELECT job_id FROM runs GROUP BY job_id HAVING COUNT(*) > 1)",
    )
    .await;
    let held = scalar(db, "SELECT COUNT(*) FROM jobs WHERE state = 'leased'").await;
    let leases = scalar(db, "SELECT COUNT(*) FROM leases").await;
    let done = scalar(db, "SELECT COUNT(*) FROM leases WHERE outcome = 'done'").await;

    println!(
        "\n{workers} workers for {wall:.1} s: {} leases, {:.0} leases/s, {} results stored\n",
        tally.leased,
        tally.leased as f64 / wall,
        tally.stored
    );
    println!("| call         |   calls | p50 (ms) | p99 (ms) | max (ms) |");
    println!("|--------------|---------|----------|----------|----------|");
    println!("{}", row("LeaseJob", &lat.lease));
    println!("{}", row("Heartbeat", &lat.heartbeat));
    println!("{}", row("ReportResult", &lat.report));

    let lost = tally.leased.saturating_sub(tally.stored);
    println!(
        "\nstore: {runs} runs, {leases} leases ({done} done), {held} jobs still leased; \
         lost {lost}, duplicated {double}, duplicate reports {}, call errors {}",
        tally.duplicates,
        tally.errors.len()
    );
    let ok = lost == 0
        && double == 0
        && held == 0
        && runs == i64::try_from(tally.stored).unwrap_or(-1)
        && leases == i64::try_from(tally.leased).unwrap_or(-1)
        && done == runs
        && tally.duplicates == 0
        && tally.errors.is_empty();
    for e in tally.errors.iter().take(10) {
        eprintln!("error: {e}");
    }
    if !ok {
        eprintln!("FAILED: a lease was lost, a result duplicated or a call failed");
        std::process::exit(1);
    }
    println!("ok: 0 lost, 0 duplicated");
}
