//! What an env kind's builder is given, and the TOML parsing every kind uses. A leaf module:
//! the kinds (`point_maze`, `fetch`) import it, and `registry` imports the kinds.

use std::path::Path;

use serde::de::DeserializeOwned;

use crate::EnvError;

/// What a kind's builder gets: the env id, its config file and text, and the text's hash.
pub struct BuildContext<'a> {
    pub id: &'a str,
    pub path: &'a Path,
    pub text: &'a str,
    pub config_hash: String,
}

/// Deserialises `text` (from `path`) into `T`; the error names the file, line and field.
pub fn parse_toml<T: DeserializeOwned>(path: &Path, text: &str) -> Result<T, EnvError> {
    toml::from_str(text).map_err(|source| EnvError::Parse {
        path: path.to_path_buf(),
        source,
    })
}
