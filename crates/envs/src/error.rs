use std::path::PathBuf;

/// Why an environment could not be loaded or built.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error("unknown env '{id}' (no file {path}); available envs: {available}")]
    UnknownEnv {
        id: String,
        path: PathBuf,
        available: String,
    },
    #[error("cannot read env config {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("invalid env config {path}")]
    Parse {
        path: PathBuf,
        #[source]
        source: toml::de::Error,
    },
    #[error("invalid env config {path}: field `{field}`: {message}")]
    Invalid {
        path: PathBuf,
        field: String,
        message: String,
    },
    #[error("env config {path}: unknown kind '{kind}'; known kinds: {known}")]
    UnknownKind {
        path: PathBuf,
        kind: String,
        known: String,
    },
    #[error("MuJoCo could not compile the world of env '{id}': {message}")]
    Mujoco { id: String, message: String },
}
