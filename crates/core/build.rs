//! Records the code version (`git describe`) so every artefact can name the code that made it.
//!
//! `-dirty` means the checkout's tracked files differ from the commit, except under `results/`:
//! the committed stores there are written by live coordinators, and a sweep running from a
//! checkout must not make every binary built beside it claim uncommitted code.
use std::path::Path;
use std::process::Command;

fn git(root: &Path, args: &[&str]) -> Option<std::process::Output> {
    Command::new("git")
        .args(args)
        .current_dir(root)
        .output()
        .ok()
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    // (a path that does not exist makes cargo rerun this script on every build: cheap)
    for p in [".git/HEAD", ".git/index"] {
        println!("cargo:rerun-if-changed={}", root.join(p).display());
    }
    // and an edit not yet staged touches neither: watch the tracked tree itself (cargo scans
    // a directory's files), except `results/`, and `target/` is not tracked
    let tracked = git(&root, &["ls-tree", "--name-only", "HEAD"])
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .unwrap_or_default();
    for entry in tracked.lines().filter(|e| *e != "results") {
        println!("cargo:rerun-if-changed={}", root.join(entry).display());
    }
    let describe = git(&root, &["describe", "--always", "--abbrev=12"])
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty());
    let version = std::env::var("CARGO_PKG_VERSION").unwrap_or_default();
    let Some(describe) = describe else {
        println!("cargo:rustc-env=FUNNEL_CODE_VERSION={version}+unknown");
        return;
    };
    // (as `git describe --dirty` does: a touched but unchanged file is not a difference)
    let _ = git(&root, &["update-index", "-q", "--refresh"]);
    // exit status 1: differences; 0: none; anything else: unknown, counted as dirty
    let clean = git(
        &root,
        &[
            "diff-index",
            "--quiet",
            "HEAD",
            "--",
            ".",
            ":(exclude)results",
        ],
    )
    .is_some_and(|o| o.status.success());
    let dirty = if clean { "" } else { "-dirty" };
    println!("cargo:rustc-env=FUNNEL_CODE_VERSION={version}+{describe}{dirty}");
}
