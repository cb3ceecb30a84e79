//! What an env kind's builder is given, and the TOML parsing every kind uses. A leaf module:
//! the kinds (`point_maze`, `fetch`) import it, and `registry` imports the kinds.

use std::path::{Path, PathBuf};

use mujoco_rs::prelude::{MjModel, MjtObjBase as MjtObj};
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

/// The error of field `field` of the config at `path`.
pub(crate) fn invalid(path: &Path, field: &str, message: impl Into<String>) -> EnvError {
    EnvError::Invalid {
        path: path.to_path_buf(),
        field: field.to_string(),
        message: message.into(),
    }
}

/// The id of the `kind` element `name` of `model`; an error on the config's `model` field.
pub(crate) fn id_of(
    model: &MjModel,
    path: &Path,
    kind: MjtObj,
    name: &str,
) -> Result<usize, EnvError> {
    model.name_to_id(kind, name).ok_or_else(|| {
        invalid(
            path,
            "model",
            format!("the MJCF has no {kind:?} named '{name}'"),
        )
    })
}

/// The MJCF file `model` under `assets` (where setup unpacked the wheels); an error on the
/// config's `model` field when it is not there.
pub(crate) fn asset(path: &Path, assets: &Path, model: &str) -> Result<PathBuf, EnvError> {
    let xml = assets.join(model);
    if !xml.is_file() {
        return Err(invalid(
            path,
            "model",
            format!(
                "{} does not exist (run `just setup`, or set FUNNEL_DEPS_DIR)",
                xml.display()
            ),
        ));
    }
    Ok(xml)
}
