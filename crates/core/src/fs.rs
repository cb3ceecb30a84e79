//! Writing files so that nothing is ever half-written: a temporary file next to the target,
//! flushed to disk, then renamed over it.

use std::io::Write;
use std::path::Path;

/// Writes `bytes` to `path` atomically: `.<name>.<pid>.tmp` in the same directory (created if
/// missing), fsync, rename. On failure the temporary file is removed and `path` is untouched.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir)?;
    let name = path
        .file_name()
        .map_or_else(|| "file".into(), |n| n.to_string_lossy().into_owned());
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

#[cfg(test)]
mod tests {
    #[test]
    fn replaces_the_file_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("funnel-fs-{}", std::process::id()));
        let path = dir.join("sub").join("a.json");
        super::write_atomic(&path, b"one").expect("write");
        super::write_atomic(&path, b"two").expect("rewrite");
        assert_eq!(std::fs::read(&path).expect("read"), b"two");
        let names: Vec<_> = std::fs::read_dir(dir.join("sub"))
            .expect("dir")
            .flatten()
            .map(|e| e.file_name())
            .collect();
        assert_eq!(names.len(), 1, "{names:?}");
        // a target inside a missing directory that cannot be created fails cleanly
        let bad = path.join("not-a-dir").join("b.json");
        assert!(super::write_atomic(&bad, b"x").is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
