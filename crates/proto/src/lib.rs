//! The `funnel.v1` sweep protocol: messages and the `Coordinator` service generated from
//! `proto/funnel/v1/coordinator.proto`, the bearer token every call carries, and the client
//! connection the worker and the CLI use.
//!
//! Invariant: no business logic; this crate only names things both sides must agree on.

use std::path::{Path, PathBuf};
use std::time::Duration;

use tonic::metadata::{AsciiMetadataValue, MetadataMap};
use tonic::service::Interceptor;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint};
use tonic::{Request, Status};

#[allow(clippy::all, clippy::pedantic, missing_docs)]
pub mod v1 {
    tonic::include_proto!("funnel.v1");
}

/// Largest message either side accepts (a result with every cell is a few kB).
pub const MAX_MESSAGE_BYTES: usize = 4 * 1024 * 1024;

/// The environment variable that holds the token when no token file is given.
pub const TOKEN_ENV: &str = "FUNNEL_TOKEN";

/// What can go wrong with tokens and connections.
#[derive(Debug, thiserror::Error)]
pub enum ProtoError {
    #[error("no token: set {TOKEN_ENV} or pass --token-file")]
    NoToken,
    #[error("cannot read token file {path}")]
    TokenFile {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("the token {where_} {problem}")]
    BadToken {
        where_: String,
        problem: &'static str,
    },
    #[error("invalid coordinator address '{url}': {message}")]
    Url { url: String, message: String },
    #[error("cannot read CA certificate {path}")]
    Ca {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// A shared secret. Compared in constant time; never printed.
#[derive(Clone)]
pub struct Token(String);

impl std::fmt::Debug for Token {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Token(..)")
    }
}

impl Token {
    /// At least 16 visible ASCII characters (it travels in an HTTP header).
    pub fn new(text: &str, where_: &str) -> Result<Self, ProtoError> {
        let text = text.trim();
        let bad = |problem| ProtoError::BadToken {
            where_: where_.to_string(),
            problem,
        };
        if text.len() < 16 {
            return Err(bad("is shorter than 16 characters"));
        }
        if !text.bytes().all(|b| b.is_ascii_graphic()) {
            return Err(bad("holds characters other than visible ASCII"));
        }
        Ok(Self(text.to_string()))
    }

    /// The token file if one is given, else `$FUNNEL_TOKEN`.
    pub fn load(file: Option<&Path>) -> Result<Self, ProtoError> {
        match file {
            Some(path) => {
                let text =
                    std::fs::read_to_string(path).map_err(|source| ProtoError::TokenFile {
                        path: path.to_path_buf(),
                        source,
                    })?;
                Self::new(&text, &format!("in {}", path.display()))
            }
            None => match std::env::var(TOKEN_ENV) {
                Ok(v) if !v.trim().is_empty() => Self::new(&v, &format!("in ${TOKEN_ENV}")),
                _ => Err(ProtoError::NoToken),
            },
        }
    }

    /// Server side: `Ok` only when the request carries `authorization: Bearer <this token>`.
    pub fn check(&self, metadata: &MetadataMap) -> Result<(), Status> {
        let presented = metadata
            .get("authorization")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "))
            .ok_or_else(|| Status::unauthenticated("missing bearer token"))?;
        if constant_time_eq(presented.as_bytes(), self.0.as_bytes()) {
            Ok(())
        } else {
            Err(Status::unauthenticated("wrong bearer token"))
        }
    }

    fn header(&self) -> AsciiMetadataValue {
        // `new` admits visible ASCII only, which is always a valid header value.
        format!("Bearer {}", self.0)
            .parse()
            .unwrap_or_else(|_| AsciiMetadataValue::from_static("Bearer -"))
    }
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    let mut diff = a.len() ^ b.len();
    for (i, &x) in a.iter().enumerate() {
        diff |= usize::from(x ^ b.get(i % b.len().max(1)).copied().unwrap_or(0));
    }
    diff == 0
}

/// Adds the bearer token to every outgoing call.
#[derive(Clone)]
pub struct Bearer(AsciiMetadataValue);

impl Interceptor for Bearer {
    fn call(&mut self, mut request: Request<()>) -> Result<Request<()>, Status> {
        request
            .metadata_mut()
            .insert("authorization", self.0.clone());
        Ok(request)
    }
}

/// A coordinator client that sends the token with every call.
pub type Client = v1::coordinator_client::CoordinatorClient<InterceptedService<Channel, Bearer>>;

/// A client for `url` (`http://host:port`, or `https://` with `ca` the PEM of the CA that
/// signed the coordinator's certificate). The channel connects lazily and reconnects after a
/// lost connection, so a worker can start before its coordinator. Call it inside a tokio
/// runtime.
pub fn connect(url: &str, token: &Token, ca: Option<&Path>) -> Result<Client, ProtoError> {
    let bad_url = |message: String| ProtoError::Url {
        url: url.to_string(),
        message,
    };
    let mut endpoint = Endpoint::from_shared(url.to_string())
        .map_err(|e| bad_url(e.to_string()))?
        .connect_timeout(Duration::from_secs(5))
        .timeout(Duration::from_secs(60))
        .tcp_nodelay(true);
    match (url.starts_with("https://"), ca) {
        (true, Some(path)) => {
            let pem = std::fs::read(path).map_err(|source| ProtoError::Ca {
                path: path.to_path_buf(),
                source,
            })?;
            let tls = ClientTlsConfig::new().ca_certificate(Certificate::from_pem(pem));
            endpoint = endpoint
                .tls_config(tls)
                .map_err(|e| bad_url(e.to_string()))?;
        }
        (true, None) => {
            return Err(bad_url("https needs the CA certificate (--tls-ca)".into()));
        }
        (false, Some(_)) => {
            return Err(bad_url(
                "a CA certificate was given but the address is not https://".into(),
            ));
        }
        (false, None) => {
            if !url.starts_with("http://") {
                return Err(bad_url(
                    "expected http://host:port or https://host:port".into(),
                ));
            }
        }
    }
    let channel = endpoint.connect_lazy();
    Ok(
        v1::coordinator_client::CoordinatorClient::with_interceptor(
            channel,
            Bearer(token.header()),
        )
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_compare_exactly() {
        let t = Token::new("0123456789abcdef", "test").expect("token");
        let mut m = MetadataMap::new();
        assert!(t.check(&m).is_err());
        m.insert(
            "authorization",
            "Bearer 0123456789abcdeX".parse().expect("v"),
        );
        assert!(t.check(&m).is_err());
        m.insert(
            "authorization",
            "Bearer 0123456789abcdef0".parse().expect("v"),
        );
        assert!(t.check(&m).is_err());
        m.insert(
            "authorization",
            "Bearer 0123456789abcdef".parse().expect("v"),
        );
        assert!(t.check(&m).is_ok());
    }

    #[test]
    fn short_or_odd_tokens_are_refused() {
        assert!(Token::new("short", "test").is_err());
        assert!(Token::new("0123456789 abcdefgh", "test").is_err());
        assert!(Token::new("  0123456789abcdef\n", "test").is_ok());
    }
}
