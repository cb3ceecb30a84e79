//! From an env id to a [`World`]: reads `configs/envs/<id>.toml` and dispatches on `kind`.
//!
//! Adding a kind of env = one module with a `build` function + one line in [`KINDS`].

use std::path::Path;
use std::sync::Arc;

use serde::Deserialize;

use crate::build::{BuildContext, parse_toml};
use crate::{EnvError, World};

type Builder = fn(&BuildContext) -> Result<Arc<dyn World>, EnvError>;

/// Every kind of env funnel knows: `kind` value in the config file -> builder.
pub const KINDS: &[(&str, Builder)] = &[
    ("point-maze", crate::point_maze::build),
    ("fetch", crate::fetch::build),
    ("locomotion", crate::locomotion::build),
];

#[derive(Deserialize)]
struct KindOnly {
    kind: String,
}

pub use funnel_config::envs::{available_envs, config_path};

/// Loads env `id` from the configs of this checkout (or `$FUNNEL_CONFIGS`).
pub fn load_shipped(id: &str) -> Result<Arc<dyn World>, EnvError> {
    load_world(id, &funnel_core::paths::configs_dir())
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
