//! Helpers of the system tests: start the real `coordinator` and `worker` binaries on
//! 127.0.0.1 with a temp SQLite file, talk gRPC to them, read the store.

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use funnel_proto::{Client, Token, v1};

pub const TOKEN: &str = "system-test-token-0123456789";

/// `target/<profile>/` of this test run (the binaries are built there by `cargo test`).
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable");
    // target/<profile>/deps/<test>-<hash>
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target dir")
        .to_path_buf();
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is missing: run the system tests with `cargo test --workspace` (it builds the binaries)",
        path.display()
    );
    path
}

/// A free port on 127.0.0.1 (bound and released).
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("free port")
}

/// A coordinator process.
pub struct Coordinator {
    pub child: Child,
    pub addr: String,
    pub db: PathBuf,
    pub log: PathBuf,
}

impl Coordinator {
    /// Starts `coordinator serve` on `port` over `db` and waits until it listens.
    pub fn start(db: &Path, port: u16, extra: &[&str]) -> Self {
        let dir = db.parent().expect("db dir");
        let addr_file = dir.join(format!("addr-{port}"));
        let _ = std::fs::remove_file(&addr_file);
        let log = dir.join(format!("coordinator-{port}.log"));
        let child = Command::new(bin("coordinator"))
            .args(["serve", "--db"])
            .arg(db)
            .args(["--listen", &format!("127.0.0.1:{port}"), "--addr-file"])
            .arg(&addr_file)
            .args(extra)
            .env("FUNNEL_TOKEN", TOKEN)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).expect("log"))
            .spawn()
            .expect("start coordinator");
        let t = Instant::now();
        let mut addr = String::new();
        while addr.is_empty() {
            addr = std::fs::read_to_string(&addr_file)
                .map(|a| a.trim().to_string())
                .unwrap_or_default();
            assert!(
                t.elapsed() < Duration::from_secs(30),
                "coordinator did not start: {}",
                std::fs::read_to_string(&log).unwrap_or_default()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        Self {
            child,
            addr,
            db: db.to_path_buf(),
            log,
        }
    }

    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// SIGKILL: no shutdown at all.
    pub fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// SIGTERM, then wait for the process to end; returns whether it exited cleanly.
    pub fn terminate(&mut self) -> bool {
        signal(&self.child, "TERM");
        let ok = wait_exit(&mut self.child, Duration::from_secs(30));
        if !ok {
            eprintln!(
                "coordinator log:\n{}",
                std::fs::read_to_string(&self.log).unwrap_or_default()
            );
        }
        ok
    }
}

impl Drop for Coordinator {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Sends a signal with kill(1) (the workspace forbids unsafe code, so no libc).
pub fn signal(child: &Child, sig: &str) {
    let _ = Command::new("kill")
        .arg(format!("-{sig}"))
        .arg(child.id().to_string())
        .status();
}

/// Waits up to `limit` for `child`; true when it exited with success.
pub fn wait_exit(child: &mut Child, limit: Duration) -> bool {
    let t = Instant::now();
    loop {
        if let Ok(Some(s)) = child.try_wait() {
            return s.success();
        }
        if t.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            return false;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// A worker process.
pub struct Worker {
    pub child: Child,
    pub log: PathBuf,
}

impl Worker {
    /// A worker with its own work dir, `work/<id>`.
    pub fn start(url: &str, id: &str, work: &Path, until_drained: bool) -> Self {
        Self::start_in(url, id, work, &work.join(id), until_drained, &[])
    }

    /// A worker with work dir `dir` (shared by workers that are given the same), its log in
    /// `work`, and `extra` arguments to `worker run`.
    pub fn start_in(
        url: &str,
        id: &str,
        work: &Path,
        dir: &Path,
        until_drained: bool,
        extra: &[&str],
    ) -> Self {
        let log = work.join(format!("{id}.log"));
        std::fs::create_dir_all(work).expect("work dir");
        let mut cmd = Command::new(bin("worker"));
        cmd.args(["run", "--coordinator", url, "--threads", "1", "--id", id])
            .args(["--poll-seconds", "0.3", "--work-dir"])
            .arg(dir)
            .args(extra);
        if until_drained {
            cmd.arg("--until-drained");
        }
        let child = cmd
            .env("FUNNEL_TOKEN", TOKEN)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).expect("log"))
            .spawn()
            .expect("start worker");
        Self { child, log }
    }

    pub fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A client with the right token.
pub fn client(url: &str) -> Client {
    funnel_proto::connect(url, &Token::new(TOKEN, "test").expect("token"), None).expect("client")
}

/// Submits sweep text; panics with the server's message on refusal.
pub async fn submit(c: &Client, text: &str) -> v1::SubmitSweepResponse {
    c.clone()
        .submit_sweep(v1::SubmitSweepRequest {
            sweep_toml: text.into(),
            source: "test.toml".into(),
        })
        .await
        .map(tonic::Response::into_inner)
        .unwrap_or_else(|s| panic!("submit refused: {}", s.message()))
}

/// The sweep's summary with its jobs (retrying while the coordinator is away).
pub async fn status(c: &Client, sweep: i64) -> v1::SweepSummary {
    for _ in 0..100 {
        if let Ok(r) = c
            .clone()
            .sweep_status(v1::SweepStatusRequest {
                sweep_id: sweep,
                include_jobs: true,
            })
            .await
        {
            return r.into_inner().sweeps.remove(0);
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    panic!("no status for sweep {sweep}");
}

/// Polls until `done(status)` or the limit passes.
pub async fn wait_for(
    c: &Client,
    sweep: i64,
    limit: Duration,
    what: &str,
    logs: &[&Path],
    done: impl Fn(&v1::SweepSummary) -> bool,
) -> v1::SweepSummary {
    let t = Instant::now();
    loop {
        let s = status(c, sweep).await;
        if done(&s) {
            return s;
        }
        if t.elapsed() > limit {
            let mut text = String::new();
            for l in logs {
                text.push_str(&format!(
                    "--- {}\n{}\n",
                    l.display(),
                    std::fs::read_to_string(l).unwrap_or_default()
                ));
            }
            panic!("timed out waiting for {what}: {s:?}\n{text}");
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
}

/// One scalar from the store file (opened beside the running coordinator; WAL allows it).
pub async fn scalar(db: &Path, sql: &str) -> i64 {
    let opts = sqlx::sqlite::SqliteConnectOptions::new()
        .filename(db)
        .read_only(true);
    let mut conn = sqlx::ConnectOptions::connect(&opts)
        .await
        .expect("open store");
    let v: i64 = sqlx::query_scalar(sql)
        .fetch_one(&mut conn)
        .await
        .unwrap_or_else(|e| panic!("{sql}: {e}"));
    v
}

/// A tiny sweep on point-umaze (seconds per job).
pub fn tiny_sweep(name: &str, methods: &[&str], seeds: &[u64], lease_seconds: u32) -> String {
    sweep_with_budget(name, methods, seeds, lease_seconds, 0.004)
}

/// [`tiny_sweep`] at another budget (for jobs that must still be training when looked at).
pub fn sweep_with_budget(
    name: &str,
    methods: &[&str],
    seeds: &[u64],
    lease_seconds: u32,
    budget: f64,
) -> String {
    let m: Vec<String> = methods.iter().map(|m| format!("\"{m}\"")).collect();
    let s: Vec<String> = seeds.iter().map(u64::to_string).collect();
    format!(
        "name = \"{name}\"\nenvs = [\"point-umaze\"]\nmethods = [{}]\nseeds = [{}]\n\
         budget = {budget}\nmax_attempts = 3\nlease_seconds = {lease_seconds}\n\
         [overrides]\neval.trials_per_group = 2\neval.in_distribution_trials = 4\n",
        m.join(", "),
        s.join(", ")
    )
}

/// A link between workers and a coordinator that a test can cut: a TCP relay on 127.0.0.1
/// that carries bytes both ways until [`Link::cut`], then holds them (nothing crosses, nothing
/// is refused or reset: a pulled cable, as a peer sees it) until [`Link::restore`]. Only the
/// connections through it are affected; traffic stays on this machine.
pub struct Link {
    pub addr: std::net::SocketAddr,
    up: tokio::sync::watch::Sender<bool>,
    task: tokio::task::JoinHandle<()>,
}

impl Link {
    /// A relay to `upstream` (`host:port`), carrying.
    pub async fn to(upstream: &str) -> Self {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("bind relay");
        let addr = listener.local_addr().expect("relay addr");
        let (up, rx) = tokio::sync::watch::channel(true);
        let upstream = upstream.to_string();
        let task = tokio::spawn(async move {
            while let Ok((inbound, _)) = listener.accept().await {
                let (upstream, rx) = (upstream.clone(), rx.clone());
                tokio::spawn(async move {
                    // a connection opened during a cut goes nowhere until it is restored
                    wait_up(&mut rx.clone()).await;
                    let Ok(outbound) = tokio::net::TcpStream::connect(&upstream).await else {
                        return;
                    };
                    let (ri, wi) = inbound.into_split();
                    let (ro, wo) = outbound.into_split();
                    tokio::join!(carry(ri, wo, rx.clone()), carry(ro, wi, rx));
                });
            }
        });
        Self { addr, up, task }
    }

    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// Stops carrying bytes, in both directions, on every connection.
    pub fn cut(&self) {
        self.up.send_replace(false);
    }

    /// Carries again: what was held goes through.
    pub fn restore(&self) {
        self.up.send_replace(true);
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        self.task.abort();
    }
}

async fn wait_up(rx: &mut tokio::sync::watch::Receiver<bool>) {
    let _ = rx.wait_for(|up| *up).await;
}

/// Copies `from` to `to`, holding each chunk while the link is cut.
async fn carry(
    mut from: tokio::net::tcp::OwnedReadHalf,
    mut to: tokio::net::tcp::OwnedWriteHalf,
    mut rx: tokio::sync::watch::Receiver<bool>,
) {
    use tokio::io::{AsyncReadExt as _, AsyncWriteExt as _};
    let mut buf = vec![0u8; 64 * 1024];
    loop {
        wait_up(&mut rx).await;
        let n = match from.read(&mut buf).await {
            Ok(0) | Err(_) => break,
            Ok(n) => n,
        };
        wait_up(&mut rx).await;
        if to.write_all(&buf[..n]).await.is_err() {
            break;
        }
    }
    let _ = to.shutdown().await;
}
