//! From an env id to a [`World`]: reads `configs/envs/<id>.toml` and dispatches on `kind`.
//!
//! Adding a kind of env = one module with a `build` function + one line in [`KINDS`].

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::Deserialize;
use serde::de::DeserializeOwned;

use crate::{EnvError, World};

/// What a kind's builder gets: the env id, its config file and text, and the text's hash.
pub struct BuildContext<'a> {
    pub id: &'a str,
    pub path: &'a Path,
    pub text: &'a str,
    pub config_hash: String,
}

type Builder = fn(&BuildContext) -> Result<Arc<dyn World>, EnvError>;

/// Every kind of env funnel knows: `kind` value in the config file -> builder.
pub const KINDS: &[(&str, Builder)] = &[
    ("point-maze", crate::point_maze::build),
    ("fetch", crate::fetch::build),
];

/// Deserialises `text` (from `path`) into `T`; the error names the file, line and field.
pub fn parse_toml<T: DeserializeOwned>(path: &Path, text: &str) -> Result<T, EnvError> {
    toml::from_str(text).map_err(|e| EnvError::Parse {
        path: path.to_path_buf(),
        message: e.to_string().trim_end().to_string(),
    })
}

#[derive(Deserialize)]
struct KindOnly {
    kind: String,
}

/// The path of the config file of env `id` under `configs_dir`.
pub fn config_path(id: &str, configs_dir: &Path) -> PathBuf {
    configs_dir.join("envs").join(format!("{id}.toml"))
}

/// Ids of all env config files under `configs_dir/envs`, sorted.
pub fn available_envs(configs_dir: &Path) -> Vec<String> {
    let mut ids: Vec<String> = std::fs::read_dir(configs_dir.join("envs"))
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let p = e.path();
            (p.extension()? == "toml").then(|| p.file_stem()?.to_str().map(String::from))?
        })
        .collect();
    ids.sort();
    ids
}

/// Loads env `id` from `configs_dir/envs/<id>.toml`.
pub fn load_world(id: &str, configs_dir: &Path) -> Result<Arc<dyn World>, EnvError> {
    let path = config_path(id, configs_dir);
    if !path.is_file() {
        let available = available_envs(configs_dir);
        return Err(EnvError::UnknownEnv {
            id: id.to_string(),
            path,
            available: if available.is_empty() {
                format!("none in {}", configs_dir.join("envs").display())
            } else {
                available.join(", ")
            },
        });
    }
    let text = std::fs::read_to_string(&path).map_err(|source| EnvError::Io {
        path: path.clone(),
        source,
    })?;
    let kind = parse_toml::<KindOnly>(&path, &text)?.kind;
    let builder = KINDS
        .iter()
        .find(|(k, _)| *k == kind)
        .map(|(_, b)| *b)
        .ok_or_else(|| EnvError::UnknownKind {
            path: path.clone(),
            kind: kind.clone(),
            known: KINDS.iter().map(|(k, _)| *k).collect::<Vec<_>>().join(", "),
        })?;
    builder(&BuildContext {
        id,
        path: &path,
        text: &text,
        config_hash: funnel_core::hash::short_hash(text.as_bytes()),
    })
}
