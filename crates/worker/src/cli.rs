//! What the `funnel` and `worker` binaries share: their start-up and the arguments that
//! reach a coordinator.

use std::path::PathBuf;

use funnel_core::numerics::DenormalMode;
use funnel_proto::{Client, ProtoError, Token};

/// Start-up of every binary that runs jobs: the floating-point mode first (before any thread
/// starts, so every thread inherits it), then logging to stderr (`RUST_LOG`, default `info`),
/// then the thread limit of `--threads` when given.
pub fn start(threads: Option<usize>) -> Result<DenormalMode, crate::ThreadsError> {
    let denormals = funnel_core::numerics::init();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    tracing::debug!(?denormals, "floating-point mode");
    if let Some(n) = threads {
        crate::limit_threads(n)?;
    }
    Ok(denormals)
}

/// How to reach a coordinator: `funnel sweep ...` and `worker run` take the same flags.
#[derive(Debug, Clone, clap::Args)]
pub struct ConnectArgs {
    /// The coordinator (https:// needs --tls-ca).
    #[arg(
        long,
        env = "FUNNEL_COORDINATOR",
        default_value = "http://127.0.0.1:50051"
    )]
    pub coordinator: String,
    /// Token file (else $FUNNEL_TOKEN).
    #[arg(long)]
    pub token_file: Option<PathBuf>,
    /// PEM of the CA that signed the coordinator's certificate (for https://).
    #[arg(long)]
    pub tls_ca: Option<PathBuf>,
}

impl ConnectArgs {
    /// A client of the coordinator (lazy: nothing is sent until the first call). Needs a
    /// tokio runtime.
    pub fn client(&self) -> Result<Client, ProtoError> {
        let token = Token::load(self.token_file.as_deref())?;
        funnel_proto::connect(&self.coordinator, &token, self.tls_ca.as_deref())
    }
}
