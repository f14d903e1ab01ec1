//! Writing files so that a reader never sees half of one: write a temporary
//! file in the same directory, flush it to disk, then rename it over the target.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::cli_error::CliError;

/// An output path that cannot be written: an exit-2 error naming it (the
/// user chose the path), wrapped for the `anyhow` callers.
fn unwritable(path: &Path, what: &str, e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::Error::new(CliError::input(path, format!("{what}: {e}")))
}

/// The temporary path used while `path` is being written (same directory, so
/// the rename is atomic on POSIX file systems).
fn temp_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

/// Writes `bytes` to `path` atomically, creating parent directories. A path
/// that cannot be written (a directory in the way, no permission) is an
/// exit-2 error naming it; no temporary file is left.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        fs::create_dir_all(dir).map_err(|e| unwritable(dir, "cannot create directory", e))?;
    }
    let tmp = temp_path(path);
    let result = (|| {
        let mut f = fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result.map_err(|e| unwritable(path, "cannot write", e))
}

/// Runs `write` against a temporary file and renames it to `path` only if
/// `write` succeeds; for writers (PNG encoders, plotters) that want a path.
pub fn write_atomic_with<F>(path: &Path, write: F) -> anyhow::Result<()>
where
    F: FnOnce(&Path) -> anyhow::Result<()>,
{
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        fs::create_dir_all(dir).map_err(|e| unwritable(dir, "cannot create directory", e))?;
    }
    let tmp = temp_path(path);
    match write(&tmp).and_then(|()| fs::rename(&tmp, path).map_err(|e| unwritable(path, "cannot write", e))) {
        Ok(()) => Ok(()),
        Err(e) => {
            let _ = fs::remove_file(&tmp);
            Err(e)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_whole_file_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub/a.txt");
        write_atomic(&p, b"first version, longer").unwrap();
        write_atomic(&p, b"second").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"second");
        let names: Vec<_> = fs::read_dir(p.parent().unwrap()).unwrap().collect();
        assert_eq!(names.len(), 1, "temporary file left behind");
    }

    /// A directory where the file should go: exit 2 naming it, nothing left behind.
    #[test]
    fn a_blocked_path_is_an_input_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.dpvo");
        fs::create_dir(&p).unwrap();
        let e = CliError::from(write_atomic(&p, b"x").unwrap_err());
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains("out.dpvo"), "{e}");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1, "temporary file left behind");
        let under_a_file = dir.path().join("file");
        fs::write(&under_a_file, b"").unwrap();
        let e = CliError::from(write_atomic(&under_a_file.join("plot.png"), b"x").unwrap_err());
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains("file"), "{e}");
    }

    #[test]
    fn failed_writer_leaves_target_untouched() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("b.txt");
        write_atomic(&p, b"keep").unwrap();
        let r = write_atomic_with(&p, |tmp| {
            fs::write(tmp, b"partial")?;
            anyhow::bail!("encoder failed")
        });
        assert!(r.is_err());
        assert_eq!(fs::read(&p).unwrap(), b"keep");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}
