//! Shared build script for every crate whose binaries, tests or benches link the native
//! libraries that `just setup` unpacks into `.deps/` (libtorch, MuJoCo).
//!
//! `.cargo/config.toml` sets `LIBTORCH` and `MUJOCO_DYNAMIC_LINK_DIR` to absolute paths;
//! here we bake both library directories into the rpath so that `cargo run`, `cargo test`
//! and `cargo bench` work without `LD_LIBRARY_PATH`.

fn main() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    println!("cargo:rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    let mut dirs = Vec::new();
    if let Ok(torch) = std::env::var("LIBTORCH") {
        dirs.push(format!("{torch}/lib"));
    }
    if let Ok(mujoco) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        dirs.push(mujoco);
    }
    for dir in dirs {
        if !std::path::Path::new(&dir).is_dir() {
            println!(
                "cargo:warning=native library directory {dir} is missing: run `just setup` first"
            );
        }
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
