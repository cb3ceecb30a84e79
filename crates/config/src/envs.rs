//! Env ids: the file stems of `configs/envs/*.toml`. What an env config holds is the env
//! kind's business (`funnel-envs`); here only which ids exist and where their files are.

use std::path::{Path, PathBuf};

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
