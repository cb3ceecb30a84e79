//! The gRPC face of the store: `funnel.v1.Coordinator` over tonic, behind the bearer token.

use std::future::Future;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use funnel_proto::v1::coordinator_server::{Coordinator, CoordinatorServer};
use funnel_proto::{MAX_MESSAGE_BYTES, Token, v1};
use tonic::service::interceptor::InterceptedService;
use tonic::transport::server::TcpIncoming;
use tonic::transport::{Identity, Server, ServerTlsConfig};
use tonic::{Request, Response, Status};

use crate::store::{Store, StoreError};
use crate::sweep;
use funnel_config::method::JobKind;

/// Unix milliseconds now.
pub fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

fn status(e: StoreError) -> Status {
    match e {
        StoreError::Lease { .. } => Status::failed_precondition(e.to_string()),
        StoreError::InvalidReport(_) => Status::invalid_argument(e.to_string()),
        StoreError::NameTaken(_) => Status::already_exists(e.to_string()),
        StoreError::NoSweep(_) => Status::not_found(e.to_string()),
        other => {
            tracing::error!(error = %other, "store failure");
            Status::internal(other.to_string())
        }
    }
}

/// The service: the store plus where sweep files' configs are resolved.
pub struct CoordinatorService {
    store: Arc<Store>,
    configs_dir: PathBuf,
}

impl CoordinatorService {
    pub fn new(store: Arc<Store>, configs_dir: PathBuf) -> Self {
        Self { store, configs_dir }
    }
}

fn required(field: &str, v: &str) -> Result<(), Status> {
    if v.is_empty() || v.len() > 256 {
        return Err(Status::invalid_argument(format!(
            "{field} must be 1-256 characters"
        )));
    }
    Ok(())
}

#[tonic::async_trait]
impl Coordinator for CoordinatorService {
    async fn submit_sweep(
        &self,
        req: Request<v1::SubmitSweepRequest>,
    ) -> Result<Response<v1::SubmitSweepResponse>, Status> {
        let r = req.into_inner();
        let source = if r.source.is_empty() {
            "(submitted sweep)".to_string()
        } else {
            r.source.chars().take(256).collect()
        };
        let configs = self.configs_dir.clone();
        let text = r.sweep_toml;
        let plan = tokio::task::spawn_blocking(move || sweep::plan(&text, &source, &configs))
            .await
            .map_err(|e| Status::internal(e.to_string()))?
            .map_err(|e| Status::invalid_argument(e.to_string()))?;
        let s = self.store.submit(&plan, now_ms()).await.map_err(status)?;
        tracing::info!(sweep = s.sweep_id, name = %plan.name, jobs = s.jobs, created = s.created, "sweep submitted");
        Ok(Response::new(v1::SubmitSweepResponse {
            sweep_id: s.sweep_id,
            name: plan.name,
            jobs: s.jobs,
            created: s.created,
        }))
    }

    async fn lease_job(
        &self,
        req: Request<v1::LeaseJobRequest>,
    ) -> Result<Response<v1::LeaseJobResponse>, Status> {
        let r = req.into_inner();
        required("worker_id", &r.worker_id)?;
        funnel_config::method::parse_job_methods(&r.methods)
            .map_err(|e| Status::invalid_argument(format!("methods: {e}")))?;
        let mut kinds = r
            .kinds
            .iter()
            .map(|k| k.parse::<JobKind>())
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| Status::invalid_argument(format!("kinds: {e}")))?;
        kinds.sort();
        kinds.dedup();
        // known names only, each once: at most as many binds as there are methods
        let mut methods = r.methods;
        methods.sort();
        methods.dedup();
        let out = self
            .store
            .lease(&r.worker_id, &r.code_version, &methods, &kinds, now_ms())
            .await
            .map_err(status)?;
        Ok(Response::new(v1::LeaseJobResponse {
            job: out.job,
            drained: out.drained,
        }))
    }

    async fn heartbeat(
        &self,
        req: Request<v1::HeartbeatRequest>,
    ) -> Result<Response<v1::HeartbeatResponse>, Status> {
        let r = req.into_inner();
        required("lease_id", &r.lease_id)?;
        required("worker_id", &r.worker_id)?;
        Ok(Response::new(
            match self
                .store
                .heartbeat(&r.lease_id, &r.worker_id, &r.progress, now_ms())
                .await
            {
                Ok(deadline) => v1::HeartbeatResponse {
                    keep_going: true,
                    lease_deadline_ms: deadline,
                    reason: String::new(),
                },
                Err(StoreError::Lease { why, .. }) => v1::HeartbeatResponse {
                    keep_going: false,
                    lease_deadline_ms: 0,
                    reason: why,
                },
                Err(e) => return Err(status(e)),
            },
        ))
    }

    async fn report_result(
        &self,
        req: Request<v1::ReportResultRequest>,
    ) -> Result<Response<v1::ReportResultResponse>, Status> {
        let r = req.into_inner();
        let (run_id, duplicate) = self
            .store
            .report_result(&r, now_ms())
            .await
            .map_err(status)?;
        Ok(Response::new(v1::ReportResultResponse {
            run_id,
            duplicate,
        }))
    }

    async fn report_failure(
        &self,
        req: Request<v1::ReportFailureRequest>,
    ) -> Result<Response<v1::ReportFailureResponse>, Status> {
        let r = req.into_inner();
        required("lease_id", &r.lease_id)?;
        required("worker_id", &r.worker_id)?;
        let job_state = self
            .store
            .report_failure(&r, now_ms())
            .await
            .map_err(status)?;
        Ok(Response::new(v1::ReportFailureResponse { job_state }))
    }

    async fn sweep_status(
        &self,
        req: Request<v1::SweepStatusRequest>,
    ) -> Result<Response<v1::SweepStatusResponse>, Status> {
        let r = req.into_inner();
        let id = (r.sweep_id != 0).then_some(r.sweep_id);
        let sweeps = self
            .store
            .status(id, r.include_jobs, now_ms())
            .await
            .map_err(status)?;
        Ok(Response::new(v1::SweepStatusResponse { sweeps }))
    }

    async fn cancel_sweep(
        &self,
        req: Request<v1::CancelSweepRequest>,
    ) -> Result<Response<v1::CancelSweepResponse>, Status> {
        let id = req.into_inner().sweep_id;
        let (queued, running) = self.store.cancel(id, now_ms()).await.map_err(status)?;
        tracing::info!(sweep = id, queued, running, "sweep cancelled");
        Ok(Response::new(v1::CancelSweepResponse {
            cancelled_jobs: queued + running,
            running_jobs: running,
        }))
    }
}

/// Why the server could not run.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("cannot listen on {addr}: {source}")]
    Listen {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("cannot write the address file {path}: {source}")]
    AddrFile {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("TLS: {0}")]
    Tls(String),
    #[error("server: {0}")]
    Transport(#[from] tonic::transport::Error),
}

/// How long calls in flight may take to finish after a shutdown signal.
pub const GRACE: Duration = Duration::from_secs(5);

/// Everything `coordinator serve` needs.
pub struct ServeOptions {
    pub db: PathBuf,
    pub listen: SocketAddr,
    pub configs_dir: PathBuf,
    pub token: Token,
    /// PEM certificate chain and private key: serve TLS instead of plain HTTP/2.
    pub tls: Option<(Vec<u8>, Vec<u8>)>,
    /// Where to write the bound address (useful with port 0).
    pub addr_file: Option<PathBuf>,
}

/// Serves until `shutdown` resolves, then finishes the calls in flight, checkpoints the WAL
/// and returns.
pub async fn serve(
    opts: ServeOptions,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), ServeError> {
    let store = Arc::new(Store::open(&opts.db).await?);
    let listener = tokio::net::TcpListener::bind(opts.listen)
        .await
        .map_err(|source| ServeError::Listen {
            addr: opts.listen,
            source,
        })?;
    let local = listener.local_addr().map_err(|source| ServeError::Listen {
        addr: opts.listen,
        source,
    })?;
    if let Some(path) = &opts.addr_file {
        funnel_core::fs::write_atomic(path, format!("{local}\n").as_bytes()).map_err(|source| {
            ServeError::AddrFile {
                path: path.clone(),
                source,
            }
        })?;
    }
    let token = opts.token.clone();
    let auth = move |req: Request<()>| -> Result<Request<()>, Status> {
        token.check(req.metadata())?;
        Ok(req)
    };
    let svc = CoordinatorServer::new(CoordinatorService::new(
        store.clone(),
        opts.configs_dir.clone(),
    ))
    .max_decoding_message_size(MAX_MESSAGE_BYTES)
    .max_encoding_message_size(MAX_MESSAGE_BYTES);
    let mut builder = Server::builder()
        .timeout(Duration::from_secs(120))
        .concurrency_limit_per_connection(64)
        .http2_keepalive_interval(Some(Duration::from_secs(30)));
    let scheme = if let Some((cert, key)) = &opts.tls {
        builder = builder
            .tls_config(ServerTlsConfig::new().identity(Identity::from_pem(cert, key)))
            .map_err(|e| ServeError::Tls(e.to_string()))?;
        "https"
    } else {
        "http"
    };
    tracing::info!(addr = %format!("{scheme}://{local}"), db = %opts.db.display(), "coordinator serving");
    let incoming = TcpIncoming::from(listener).with_nodelay(Some(true));
    // On shutdown, calls in flight get GRACE to finish; connections that stay open after it
    // (an idle client that never hangs up) do not keep the process alive.
    let (tx, rx) = tokio::sync::watch::channel(false);
    let mut rx_serve = rx.clone();
    let mut rx_grace = rx;
    let serve = builder
        .add_service(InterceptedService::new(svc, auth))
        .serve_with_incoming_shutdown(incoming, async move {
            let _ = rx_serve.wait_for(|stop| *stop).await;
        });
    let signal = async move {
        shutdown.await;
        let _ = tx.send(true);
    };
    let grace = async move {
        let _ = rx_grace.wait_for(|stop| *stop).await;
        tokio::time::sleep(GRACE).await;
    };
    tokio::select! {
        r = serve => r?,
        ((), ()) = async { tokio::join!(signal, grace) } => {
            tracing::warn!(grace = ?GRACE, "connections still open after the grace period: closing them");
        }
    }
    tracing::info!("coordinator stopping: closing the store");
    store.close().await;
    Ok(())
}
