//! Crash-safe file writes: a reader, or a later run, sees a file's previous complete version or
//! its new complete one, never a torn one.
//!
//! Every file `run` writes that a later command loads goes through [`write_atomic`]: the
//! bytes go to a temporary file in the same directory (`.NAME.tmp-PID`), the file is synced,
//! renamed over `NAME`, and the directory is synced, so the rename itself survives a power
//! loss. A failure at any step (disk full, read-only directory, permissions) is an error
//! naming the file and the problem; the temporary file is removed and the previous `NAME`, if
//! any, is untouched.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

/// The temporary sibling a write of `path` goes to first: hidden, named for the file and the
/// process, in the same directory (so the rename stays on one file system).
pub fn tmp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// Syncs the directory holding `path` (so a rename into it is durable). A directory that
/// cannot be opened for syncing (some file systems refuse it) is not an error: the rename has
/// happened and readers see the new file.
///
/// # Errors
/// The directory was opened but its sync failed (naming it).
pub fn sync_parent(path: &Path) -> Result<()> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if let Ok(d) = File::open(dir) {
        d.sync_all()
            .with_context(|| format!("{}: cannot sync the directory", dir.display()))?;
    }
    Ok(())
}

/// Writes `bytes` to `path` atomically and durably (see the [module docs](self)).
///
/// # Errors
/// As [`write_atomic_with`].
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// Writes `path` atomically and durably with `write`, which gets a buffered writer on the
/// temporary file (see the [module docs](self)).
///
/// # Errors
/// `PATH: cannot write (…)` naming the file and the operating system's reason (`No space left
/// on device`, `Read-only file system`, `Permission denied`, …) for a failure creating,
/// writing or syncing the temporary file or renaming it into place; the previous `PATH` is
/// then as it was and the temporary file is gone.
pub fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    let tmp = tmp_path(path);
    let body = || -> std::io::Result<()> {
        let mut w = BufWriter::new(File::create(&tmp)?);
        write(&mut w)?;
        let f = w.into_inner().map_err(|e| e.into_error())?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)
    };
    if let Err(e) = body() {
        let _ = std::fs::remove_file(&tmp);
        return Err(anyhow::Error::new(e).context(format!(
            "{}: cannot write (the previous file, if any, is kept)",
            path.display()
        )));
    }
    sync_parent(path)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use std::io::{Error, ErrorKind, Write};

    use super::{tmp_path, write_atomic, write_atomic_with};

    /// A writer that takes `room` bytes and then fails as a full disk does.
    struct FullAfter<'a> {
        inner: &'a mut dyn Write,
        room: usize,
    }

    impl Write for FullAfter<'_> {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            if self.room == 0 {
                return Err(Error::new(
                    ErrorKind::StorageFull,
                    "No space left on device",
                ));
            }
            let n = buf.len().min(self.room);
            self.room -= n;
            self.inner.write(&buf[..n])
        }
        fn flush(&mut self) -> std::io::Result<()> {
            self.inner.flush()
        }
    }

    fn leftovers(dir: &std::path::Path) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }

    #[test]
    fn a_write_replaces_the_file_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("report.json");
        write_atomic(&path, b"first").unwrap();
        write_atomic(&path, b"second, longer").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"second, longer");
        assert_eq!(leftovers(dir.path()), ["report.json"]);
    }

    #[test]
    fn a_full_disk_is_an_error_naming_the_file_and_keeps_the_previous_one() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("graph.og");
        write_atomic(&path, b"the last good graph").unwrap();
        let big = vec![7u8; 1 << 20];
        let e = write_atomic_with(&path, |w| {
            let mut full = FullAfter {
                inner: w,
                room: 1000,
            };
            full.write_all(&big)?;
            full.flush()
        })
        .unwrap_err();
        let message = format!("{e:#}");
        assert!(message.contains(&path.display().to_string()), "{message}");
        assert!(message.contains("No space left on device"), "{message}");
        assert_eq!(std::fs::read(&path).unwrap(), b"the last good graph");
        assert_eq!(leftovers(dir.path()), ["graph.og"]);
        assert!(!tmp_path(&path).exists());
    }

    #[test]
    fn the_real_dev_full_fails_with_the_file_named() {
        // /dev/full is the kernel's full disk: every write fails with ENOSPC. Writing through
        // it (the temporary file holds what was written before) must fail and keep the old file.
        let Ok(mut full) = std::fs::OpenOptions::new().write(true).open("/dev/full") else {
            eprintln!("no /dev/full on this system");
            return;
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("te_cloud.ply");
        write_atomic(&path, b"old").unwrap();
        let e = write_atomic_with(&path, |w| {
            w.write_all(b"new")?;
            full.write_all(b"x")?;
            full.flush()
        })
        .unwrap_err();
        let message = format!("{e:#}");
        assert!(message.contains("te_cloud.ply"), "{message}");
        assert!(message.contains("No space left"), "{message}");
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert_eq!(leftovers(dir.path()), ["te_cloud.ply"]);
    }

    #[test]
    fn a_missing_directory_is_an_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("gone").join("costmap.npy");
        let message = format!("{:#}", write_atomic(&path, b"x").unwrap_err());
        assert!(message.contains("costmap.npy"), "{message}");
        assert!(message.contains("No such file"), "{message}");
    }

    #[test]
    fn a_target_that_is_a_directory_is_kept() {
        // rename(2) refuses to put a file over a non-empty directory: the error names it and
        // the directory keeps its content.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("report.json");
        std::fs::create_dir(&path).unwrap();
        std::fs::write(path.join("keep"), b"k").unwrap();
        let message = format!("{:#}", write_atomic(&path, b"x").unwrap_err());
        assert!(message.contains("report.json: cannot write"), "{message}");
        assert_eq!(std::fs::read(path.join("keep")).unwrap(), b"k");
        assert!(!tmp_path(&path).exists());
    }
}
