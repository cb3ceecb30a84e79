//! Writing files so that nothing is ever half-written: a uniquely named temporary file next to
//! the target, flushed to disk, then renamed over it.

use std::io::Write;
use std::path::Path;

/// A new empty file beside `path` (its directory created if missing), named
/// `.<name>.<random><suffix>` so that writers on several hosts of a shared file system never
/// share one; rename it onto `path` once written (`persist`); dropped first, it is removed.
/// Created with the mode a plain `File::create` gives (0666 less the umask).
pub fn temp_beside(path: &Path, suffix: &str) -> std::io::Result<tempfile::NamedTempFile> {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir)?;
    let name = path
        .file_name()
        .map_or_else(|| "file".into(), |n| n.to_string_lossy().into_owned());
    let prefix = format!(".{name}.");
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(suffix);
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    builder.tempfile_in(dir)
}

/// Writes `bytes` to `path` atomically: a [`temp_beside`] file, fsync, rename. On failure the
/// temporary file is removed and `path` is untouched.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut tmp = temp_beside(path, ".tmp")?;
    tmp.write_all(bytes)?;
    tmp.as_file().sync_all()?;
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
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
