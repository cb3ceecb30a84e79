//! `coordinator serve`: the sweep service on one SQLite file.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use funnel_coordinator::{ServeOptions, serve};
use funnel_proto::Token;

#[derive(Parser)]
#[command(name = "coordinator", version = funnel_core::code_version(), about = "The funnel sweep coordinator (gRPC + SQLite results store)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Serve the sweep service until SIGTERM / Ctrl-C.
    Serve {
        /// The SQLite results store (created if missing; a restart resumes from it).
        #[arg(long, default_value = "runs/funnel.db")]
        db: PathBuf,
        /// Address to listen on (port 0 picks a free port; see --addr-file).
        #[arg(long, default_value = "127.0.0.1:50051")]
        listen: SocketAddr,
        /// Token file (else $FUNNEL_TOKEN); every call must carry this bearer token.
        #[arg(long)]
        token_file: Option<PathBuf>,
        /// Serve TLS with this PEM certificate chain (needs --tls-key).
        #[arg(long, requires = "tls_key")]
        tls_cert: Option<PathBuf>,
        /// The PEM private key of --tls-cert.
        #[arg(long, requires = "tls_cert")]
        tls_key: Option<PathBuf>,
        /// Write the bound address here once listening.
        #[arg(long)]
        addr_file: Option<PathBuf>,
        /// Where sweep files' experiment and env configs are resolved (default: the checkout's
        /// configs/, or $FUNNEL_CONFIGS).
        #[arg(long)]
        configs: Option<PathBuf>,
    },
}

async fn shutdown_signal() {
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(e) => {
                tracing::error!(error = %e, "cannot watch SIGTERM");
                std::future::pending::<()>().await;
            }
        }
    };
    tokio::select! {
        () = term => tracing::info!("SIGTERM: shutting down"),
        r = tokio::signal::ctrl_c() => {
            if r.is_ok() { tracing::info!("interrupted: shutting down") }
        }
    }
}

fn read(path: &PathBuf, what: &str) -> Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("reading the TLS {what} {}", path.display()))
}

#[tokio::main]
async fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    funnel_core::exit(
        run()
            .await
            .map_err(|e| e.chain().map(|c| c.to_string()).collect::<Vec<_>>()),
    )
}

async fn run() -> Result<()> {
    match Cli::parse().command {
        Command::Serve {
            db,
            listen,
            token_file,
            tls_cert,
            tls_key,
            addr_file,
            configs,
        } => {
            let token = Token::load(token_file.as_deref())?;
            let tls = match (tls_cert, tls_key) {
                (Some(c), Some(k)) => Some((read(&c, "certificate")?, read(&k, "key")?)),
                _ => None,
            };
            let opts = ServeOptions {
                db,
                listen,
                configs_dir: configs.unwrap_or_else(funnel_core::paths::configs_dir),
                token,
                tls,
                addr_file,
            };
            serve(opts, shutdown_signal()).await?;
            Ok(())
        }
    }
}
