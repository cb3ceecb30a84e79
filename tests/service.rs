//! The service's edges over real gRPC, no training: tokens, bad sweep files, duplicate and
//! stale reports, garbage on the port, message limits, TLS.

use std::io::{Read, Write};
use std::time::Duration;

use funnel_proto::{Token, v1};
use funnel_system_tests::*;
use tonic::Code;

fn counts() -> v1::Counts {
    v1::Counts {
        in_dist_successes: 3,
        in_dist_trials: 4,
        robust_successes: 5,
        robust_trials: 26,
        cells: Vec::new(),
    }
}

fn report(lease: &str, worker: &str) -> v1::ReportResultRequest {
    v1::ReportResultRequest {
        lease_id: lease.into(),
        worker_id: worker.into(),
        policy: Some(counts()),
        expert: Some(counts()),
        losses: Some(v1::LossSummary::default()),
        timings: Some(v1::Timings::default()),
        code_version: "test".into(),
        env_config_hash: "test".into(),
        artifacts: "none".into(),
        result_json: "{}".into(),
        grid: None,
    }
}

async fn lease(c: &funnel_proto::Client, worker: &str) -> v1::Job {
    c.clone()
        .lease_job(v1::LeaseJobRequest {
            worker_id: worker.into(),
            code_version: "test".into(),
            methods: Vec::new(),
            kinds: Vec::new(),
        })
        .await
        .expect("lease")
        .into_inner()
        .job
        .expect("a queued job")
}

#[tokio::test]
async fn a_wrong_or_missing_token_is_refused_and_changes_nothing() {
    let dir = tempfile::tempdir().expect("tmp");
    let coord = Coordinator::start(&dir.path().join("f.db"), 0, &[]);
    let wrong = funnel_proto::connect(
        &coord.url(),
        &Token::new("not-the-token-at-all", "test").expect("token"),
        None,
    )
    .expect("client");
    let sweep = tiny_sweep("t", &["bc"], &[0], 60);
    let e = wrong
        .clone()
        .submit_sweep(v1::SubmitSweepRequest {
            sweep_toml: sweep.clone(),
            source: "t".into(),
        })
        .await
        .expect_err("wrong token");
    assert_eq!(e.code(), Code::Unauthenticated);
    let e = wrong
        .clone()
        .lease_job(v1::LeaseJobRequest {
            worker_id: "w".into(),
            code_version: "v".into(),
            methods: Vec::new(),
            kinds: Vec::new(),
        })
        .await
        .expect_err("wrong token");
    assert_eq!(e.code(), Code::Unauthenticated);
    // no token at all
    let mut bare = v1::coordinator_client::CoordinatorClient::connect(coord.url())
        .await
        .expect("connect");
    let e = bare
        .sweep_status(v1::SweepStatusRequest::default())
        .await
        .expect_err("no token");
    assert_eq!(e.code(), Code::Unauthenticated);
    assert_eq!(scalar(&coord.db, "SELECT COUNT(*) FROM sweeps").await, 0);
    // the right token works
    let c = client(&coord.url());
    assert_eq!(submit(&c, &sweep).await.jobs, 1);
    let e = wrong
        .clone()
        .cancel_sweep(v1::CancelSweepRequest { sweep_id: 1 })
        .await
        .expect_err("wrong token");
    assert_eq!(e.code(), Code::Unauthenticated);
    assert_eq!(scalar(&coord.db, "SELECT cancelled FROM sweeps").await, 0);
}

#[tokio::test]
async fn a_worker_asking_for_some_methods_gets_only_those_and_unknown_ones_are_refused() {
    let dir = tempfile::tempdir().expect("tmp");
    let coord = Coordinator::start(&dir.path().join("f.db"), 0, &[]);
    let c = client(&coord.url());
    assert_eq!(
        submit(&c, &tiny_sweep("t", &["bc", "bmil"], &[0], 60))
            .await
            .jobs,
        2
    );
    let ask = |methods: &[&str]| v1::LeaseJobRequest {
        worker_id: "w".into(),
        code_version: "test".into(),
        methods: methods.iter().map(|m| m.to_string()).collect(),
        kinds: Vec::new(),
    };
    let e = c
        .clone()
        .lease_job(ask(&["bmil", "gail"]))
        .await
        .expect_err("unknown method");
    assert_eq!(e.code(), Code::InvalidArgument, "{}", e.message());
    assert!(e.message().contains("'gail'"), "{}", e.message());
    assert_eq!(
        scalar(
            &coord.db,
            "SELECT COUNT(*) FROM jobs WHERE state = 'queued'"
        )
        .await,
        2
    );
    let lease = async |methods: &[&str]| {
        c.clone()
            .lease_job(ask(methods))
            .await
            .expect("lease")
            .into_inner()
    };
    // the bc job is older, but this worker asked for bmil
    let out = lease(&["bmil"]).await;
    assert_eq!(out.job.expect("the bmil job").method, "bmil");
    let out = lease(&["bmil"]).await;
    assert!(
        out.job.is_none() && !out.drained,
        "bmil is leased, not drained"
    );
    let out = lease(&[]).await;
    assert_eq!(out.job.expect("the bc job").method, "bc");
}

#[test]
fn a_worker_asked_for_an_unknown_method_exits_naming_it() {
    let out = std::process::Command::new(bin("worker"))
        .args([
            "run",
            "--coordinator",
            "http://127.0.0.1:9",
            "--methods",
            "bc,gail",
        ])
        .output()
        .expect("run worker");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("--methods") && err.contains("'gail'"), "{err}");
}

#[tokio::test]
async fn bad_sweep_files_are_refused_with_the_field_named_and_nothing_queued() {
    let dir = tempfile::tempdir().expect("tmp");
    let coord = Coordinator::start(&dir.path().join("f.db"), 0, &[]);
    let c = client(&coord.url());
    let good = tiny_sweep("t", &["bc"], &[0, 1], 60);
    for (bad, field) in [
        (good.replace("budget", "budgett"), "budgett"),
        (good.replace("[0, 1]", "[0, -1]"), "seeds[1]"),
        (
            good.replace("max_attempts = 3", "max_attempts = 1000"),
            "max_attempts",
        ),
        (good.replace("\"bc\"", "\"bc\", \"gail\""), "methods[1]"),
        (
            good.replace("trials_per_group", "trials_per_grup"),
            "trials_per_grup",
        ),
        (good.replace("point-umaze", "point-atlantis"), "envs[0]"),
        ("not toml at all [[[".to_string(), "line"),
    ] {
        let e = c
            .clone()
            .submit_sweep(v1::SubmitSweepRequest {
                sweep_toml: bad,
                source: "bad.toml".into(),
            })
            .await
            .expect_err("must be refused");
        assert_eq!(e.code(), Code::InvalidArgument, "{}", e.message());
        assert!(
            e.message().contains(field),
            "'{field}' not named in: {}",
            e.message()
        );
    }
    assert_eq!(scalar(&coord.db, "SELECT COUNT(*) FROM sweeps").await, 0);
    assert_eq!(scalar(&coord.db, "SELECT COUNT(*) FROM jobs").await, 0);
    // the same name with other contents is refused too
    submit(&c, &good).await;
    let e = c
        .clone()
        .submit_sweep(v1::SubmitSweepRequest {
            sweep_toml: good.replace("[0, 1]", "[0, 1, 2]"),
            source: "again.toml".into(),
        })
        .await
        .expect_err("name taken");
    assert_eq!(e.code(), Code::AlreadyExists);
    assert_eq!(scalar(&coord.db, "SELECT COUNT(*) FROM jobs").await, 2);
}

#[tokio::test]
async fn duplicate_stale_and_foreign_reports_change_nothing() {
    let dir = tempfile::tempdir().expect("tmp");
    let coord = Coordinator::start(&dir.path().join("f.db"), 0, &[]);
    let c = client(&coord.url());
    submit(&c, &tiny_sweep("t", &["bc"], &[0, 1], 1)).await;
    let db = &coord.db;

    let j = lease(&c, "w1").await;
    let first = c
        .clone()
        .report_result(report(&j.lease_id, "w1"))
        .await
        .expect("report")
        .into_inner();
    assert!(!first.duplicate);
    let again = c
        .clone()
        .report_result(report(&j.lease_id, "w1"))
        .await
        .expect("duplicate")
        .into_inner();
    assert_eq!((again.run_id, again.duplicate), (first.run_id, true));
    assert_eq!(scalar(db, "SELECT COUNT(*) FROM runs").await, 1);

    // the second job's lease (1 s) runs out before its report
    let k = lease(&c, "w2").await;
    let e = c
        .clone()
        .report_result(report(&k.lease_id, "intruder"))
        .await
        .expect_err("foreign");
    assert_eq!(e.code(), Code::FailedPrecondition);
    tokio::time::sleep(Duration::from_millis(1300)).await;
    let e = c
        .clone()
        .report_result(report(&k.lease_id, "w2"))
        .await
        .expect_err("stale");
    assert_eq!(e.code(), Code::FailedPrecondition, "{}", e.message());
    let hb = c
        .clone()
        .heartbeat(v1::HeartbeatRequest {
            lease_id: k.lease_id.clone(),
            worker_id: "w2".into(),
            progress: String::new(),
        })
        .await
        .expect("heartbeat answers")
        .into_inner();
    assert!(!hb.keep_going);
    assert_eq!(scalar(db, "SELECT COUNT(*) FROM runs").await, 1);
    assert_eq!(
        scalar(db, "SELECT COUNT(*) FROM jobs WHERE state = 'queued'").await,
        1
    );
    // a lease that never existed
    let e = c
        .clone()
        .report_result(report("feedfeed", "w2"))
        .await
        .expect_err("unknown");
    assert_eq!(e.code(), Code::FailedPrecondition);
    assert_eq!(scalar(db, "SELECT COUNT(*) FROM runs").await, 1);
}

#[tokio::test]
async fn garbage_on_the_port_and_oversized_messages_do_not_hurt_the_server() {
    let dir = tempfile::tempdir().expect("tmp");
    let coord = Coordinator::start(&dir.path().join("f.db"), 0, &[]);
    let mut seed = 0x2545_f491_4f6c_dd1d_u64;
    for round in 0..20 {
        if let Ok(mut s) = std::net::TcpStream::connect(&coord.addr) {
            let _ = s.set_read_timeout(Some(Duration::from_millis(200)));
            let junk: Vec<u8> = (0..4096)
                .map(|_| {
                    seed ^= seed << 13;
                    seed ^= seed >> 7;
                    seed ^= seed << 17;
                    (seed & 0xff) as u8
                })
                .collect();
            if round % 4 == 0 {
                let _ = s.write_all(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n");
            } else if round % 4 == 1 {
                // an HTTP/2 preface followed by junk frames
                let _ = s.write_all(b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n");
            }
            let _ = s.write_all(&junk);
            let mut buf = [0u8; 256];
            let _ = s.read(&mut buf);
        }
    }
    // a client without our own size limit, so that the server's limit is what refuses
    let channel = tonic::transport::Endpoint::from_shared(coord.url())
        .expect("url")
        .connect()
        .await
        .expect("connect");
    let bearer: tonic::metadata::AsciiMetadataValue =
        format!("Bearer {TOKEN}").parse().expect("header");
    let mut unlimited = v1::coordinator_client::CoordinatorClient::with_interceptor(
        channel,
        move |mut r: tonic::Request<()>| {
            r.metadata_mut().insert("authorization", bearer.clone());
            Ok(r)
        },
    )
    .max_encoding_message_size(64 * 1024 * 1024);
    let huge = "#".repeat(5 * 1024 * 1024);
    let e = unlimited
        .submit_sweep(v1::SubmitSweepRequest {
            sweep_toml: huge,
            source: "huge".into(),
        })
        .await
        .expect_err("too large");
    assert!(
        matches!(
            e.code(),
            Code::OutOfRange | Code::ResourceExhausted | Code::InvalidArgument
        ),
        "{e:?}"
    );
    // still serving
    let c = client(&coord.url());
    let s = submit(&c, &tiny_sweep("after", &["bc"], &[0], 60)).await;
    assert_eq!(s.jobs, 1);
}

#[tokio::test]
async fn tls_serves_https_and_refuses_plain_http() {
    let dir = tempfile::tempdir().expect("tmp");
    let key = rcgen::generate_simple_self_signed(vec!["localhost".to_string()]).expect("cert");
    let cert = dir.path().join("cert.pem");
    let pkey = dir.path().join("key.pem");
    std::fs::write(&cert, key.cert.pem()).expect("write cert");
    std::fs::write(&pkey, key.signing_key.serialize_pem()).expect("write key");
    let port = free_port();
    let cert_s = cert.display().to_string();
    let key_s = pkey.display().to_string();
    let _coord = Coordinator::start(
        &dir.path().join("f.db"),
        port,
        &["--tls-cert", &cert_s, "--tls-key", &key_s],
    );
    let token = Token::new(TOKEN, "test").expect("token");
    let tls = funnel_proto::connect(&format!("https://localhost:{port}"), &token, Some(&cert))
        .expect("tls client");
    let r = tls
        .clone()
        .sweep_status(v1::SweepStatusRequest::default())
        .await
        .expect("status over TLS");
    assert!(r.into_inner().sweeps.is_empty());
    let plain = funnel_proto::connect(&format!("http://127.0.0.1:{port}"), &token, None)
        .expect("plain client");
    assert!(
        plain
            .clone()
            .sweep_status(v1::SweepStatusRequest::default())
            .await
            .is_err()
    );
}
