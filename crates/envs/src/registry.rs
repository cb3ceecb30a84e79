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
    ("adroit-relocate", crate::adroit::build),
    ("ant-maze", crate::ant_maze::build),
    ("ant-arena", crate::ant_arena::build),
];

#[derive(Deserialize)]
struct KindOnly {
    kind: String,
}

/// Longest `extends` chain followed (a longer one is taken for a cycle).
const MAX_EXTENDS: usize = 8;

/// The text of the env config at `path`. A file with `extends = "<id>"` is a variant: the
/// parent's fields (its own chain resolved first) with this file's on top, tables merged key
/// by key, written out again as one TOML document. A file without it is used as it is.
fn resolved_text(path: &Path, configs_dir: &Path, depth: usize) -> Result<String, EnvError> {
    let text = std::fs::read_to_string(path).map_err(|source| EnvError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut child: toml::Table = parse_toml(path, &text)?;
    let Some(parent) = child.remove("extends") else {
        return Ok(text);
    };
    let invalid = |message: String| EnvError::Invalid {
        path: path.to_path_buf(),
        field: "extends".into(),
        message,
    };
    let parent = parent
        .as_str()
        .ok_or_else(|| invalid("must be the id of another env".into()))?
        .to_string();
    if depth >= MAX_EXTENDS {
        return Err(invalid(format!(
            "more than {MAX_EXTENDS} files deep: a cycle?"
        )));
    }
    let parent_path = config_path(&parent, configs_dir);
    if !parent_path.is_file() {
        return Err(invalid(format!(
            "no env '{parent}' ({} does not exist)",
            parent_path.display()
        )));
    }
    let mut merged: toml::Table = parse_toml(
        &parent_path,
        &resolved_text(&parent_path, configs_dir, depth + 1)?,
    )?;
    merge(&mut merged, child);
    toml::to_string(&merged).map_err(|e| invalid(format!("cannot write the merged config: {e}")))
}

/// `over`'s keys replace `base`'s; tables present in both are merged the same way.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

pub use funnel_config::envs::{available_envs, config_path};

/// Loads env `id` from the configs of this checkout (or `$FUNNEL_CONFIGS`).
pub fn load_shipped(id: &str) -> Result<Arc<dyn World>, EnvError> {
    load_world(id, &funnel_core::paths::configs_dir())
}

/// Loads env `id` from `configs_dir/envs/<id>.toml`.
pub fn load_world(id: &str, configs_dir: &Path) -> Result<Arc<dyn World>, EnvError> {
    load_world_with(id, configs_dir, &toml::Table::new())
}

/// Loads env `id` with `overrides` merged over its resolved config as an `extends` child's
/// fields are (a grid of dynamics: `gravity_scale = 0.35`). The world keeps the id; its config
/// hash is that of the merged text, so results of different overrides are told apart.
pub fn load_world_with(
    id: &str,
    configs_dir: &Path,
    overrides: &toml::Table,
) -> Result<Arc<dyn World>, EnvError> {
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
    let mut text = resolved_text(&path, configs_dir, 0)?;
    if !overrides.is_empty() {
        let mut merged: toml::Table = parse_toml(&path, &text)?;
        merge(&mut merged, overrides.clone());
        text = toml::to_string(&merged).map_err(|e| EnvError::Invalid {
            path: path.clone(),
            field: "overrides".into(),
            message: format!("cannot write the merged config: {e}"),
        })?;
    }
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
