//! Atomic file writes: temporary name, then rename.

use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// The temporary name used while `path` is being written: same folder (so
/// the rename is atomic on one file system), same extension (so GDAL picks the
/// same driver), unique per process.
pub fn temp_path_for(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let (stem, ext) = match name.rfind('.') {
        Some(i) if i > 0 => (&name[..i], &name[i..]),
        _ => (name.as_str(), ""),
    };
    path.with_file_name(format!(".{stem}.tmp-{}{ext}", std::process::id()))
}

/// Remove the temporary files that [`temp_path_for`] names in `dir` (not
/// recursive) whose writing process is gone: what a killed run leaves
/// behind. Files of live processes (e.g. another shard writing now) are
/// kept; where processes cannot be checked (no `/proc`), nothing is removed.
/// Returns how many files were removed.
pub fn sweep_stale_temps(dir: &Path) -> Result<usize> {
    if !Path::new("/proc/self").exists() {
        return Ok(0);
    }
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(Error::io(dir, e)),
    };
    let mut removed = 0;
    for entry in entries {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(pid) = temp_owner(&name) else {
            continue;
        };
        if pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists() {
            let p = entry.path();
            std::fs::remove_file(&p).map_err(|e| Error::io(&p, e))?;
            removed += 1;
        }
    }
    Ok(removed)
}

/// The process ID in a name made by [`temp_path_for`] (`.<stem>.tmp-<pid><ext>`).
fn temp_owner(name: &str) -> Option<u32> {
    let rest = name.strip_prefix('.')?;
    let i = rest.rfind(".tmp-")?;
    let digits: String = rest[i + 5..]
        .chars()
        .take_while(|c| c.is_ascii_digit())
        .collect();
    digits.parse().ok()
}

/// Run `write` on a temporary path, then rename the result to `path`.
/// On any error the temporary file is removed and `path` is untouched.
pub fn write_atomic<T>(path: &Path, write: impl FnOnce(&Path) -> Result<T>) -> Result<T> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
    }
    let tmp = temp_path_for(path);
    match write(&tmp) {
        Ok(v) => {
            std::fs::rename(&tmp, path).map_err(|e| {
                let _ = std::fs::remove_file(&tmp);
                Error::io(path, e)
            })?;
            Ok(v)
        }
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

/// Write `bytes` to `path` atomically (fsync before the rename).
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    write_atomic(path, |tmp| {
        let mut f = std::fs::File::create(tmp).map_err(|e| Error::io(path, e))?;
        f.write_all(bytes).map_err(|e| Error::io(path, e))?;
        f.sync_all().map_err(|e| Error::io(path, e))?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stale_temps_of_dead_processes_are_swept_and_others_kept() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let mine = temp_path_for(&d.join("a.tif"));
        std::fs::write(&mine, b"x").unwrap();
        // PIDs above the kernel's maximum (4194304) never exist.
        let dead = d.join(".b.tmp-4999999.png");
        std::fs::write(&dead, b"x").unwrap();
        let plain = d.join("c.tmp-4999999.png"); // not hidden: not ours
        std::fs::write(&plain, b"x").unwrap();
        assert_eq!(temp_owner(".b.tmp-4999999.png"), Some(4999999));
        assert_eq!(temp_owner(".x.points.tmp-12"), Some(12));
        assert_eq!(temp_owner("b.tmp-1.png"), None);
        assert_eq!(sweep_stale_temps(d).unwrap(), 1);
        assert!(mine.exists() && plain.exists() && !dead.exists());
        assert_eq!(sweep_stale_temps(&d.join("nope")).unwrap(), 0);
    }

    #[test]
    fn failed_write_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.csv");
        let r: Result<()> = write_atomic(&target, |tmp| {
            std::fs::write(tmp, b"half").unwrap();
            Err(Error::no_data("simulated failure"))
        });
        assert!(r.is_err());
        assert!(!target.exists());
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            0,
            "temporary file removed"
        );
    }

    #[test]
    fn successful_write_replaces_target() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("a/b/out.txt");
        write_bytes_atomic(&target, b"one").unwrap();
        write_bytes_atomic(&target, b"two").unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"two");
    }

    #[test]
    fn temp_name_keeps_extension() {
        let t = temp_path_for(Path::new("/x/y/frame_rect.tif"));
        assert_eq!(t.extension().unwrap(), "tif");
        assert!(
            t.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with(".frame_rect.tmp-")
        );
    }
}
