//! Where funnel finds its configs and the assets `just setup` unpacked.
//!
//! Resolution order for each: an explicit environment variable, then the directory of the
//! checkout this binary was built from.

use std::path::PathBuf;

/// The checkout this binary was built from.
pub fn checkout() -> PathBuf {
    let core = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    // crates/core -> the checkout
    core.parent()
        .and_then(|crates| crates.parent())
        .map_or_else(|| core.join("../.."), PathBuf::from)
}

/// The `configs/` directory: `$FUNNEL_CONFIGS`, else `<checkout>/configs`.
pub fn configs_dir() -> PathBuf {
    match std::env::var_os("FUNNEL_CONFIGS") {
        Some(dir) => PathBuf::from(dir),
        None => checkout().join("configs"),
    }
}

/// The `experts/` directory (experts funnel trained itself, committed with the command that
/// made each): `$FUNNEL_EXPERTS`, else `<checkout>/experts`.
pub fn experts_dir() -> PathBuf {
    match std::env::var_os("FUNNEL_EXPERTS") {
        Some(dir) => PathBuf::from(dir),
        None => checkout().join("experts"),
    }
}

/// The `.deps/` directory that setup fills: `$FUNNEL_DEPS_DIR`, else `<checkout>/.deps`.
pub fn deps_dir() -> PathBuf {
    match std::env::var_os("FUNNEL_DEPS_DIR") {
        Some(dir) => PathBuf::from(dir),
        None => checkout().join(".deps"),
    }
}
