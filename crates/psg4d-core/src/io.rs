//! Safe output: atomic file writes (a reader never sees a half-written
//! file), and output folders that a killed run leaves in a resumable state.
//!
//! A writer puts its bytes in `.NAME.tmp-PID` beside the final file and
//! renames it into place, so a file under its final name is always whole.
//! A run killed mid-write leaves such temporary files behind;
//! [`claim_output`], called when a command starts writing into a folder,
//! removes them, refuses a second process writing into the same folder,
//! and refuses symbolic links that would lead writes outside it.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Writes `bytes` to a temporary file beside `path`, syncs it, then renames
/// it over `path`. Parent folders are created.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let tmp = temp_path(path);
    let result = (|| {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Renames `tmp` over `path` after syncing it: for writers that produce
/// the temporary file themselves (see [`temp_path`]).
pub fn commit(tmp: &Path, path: &Path) -> std::io::Result<()> {
    File::open(tmp)?.sync_all()?;
    std::fs::rename(tmp, path)
}

/// The temporary file this process writes before it renames it over
/// `path`: `.NAME.tmp-PID` in the same folder.
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    dir.join(format!(".{name}.tmp-{}", std::process::id()))
}

/// Whether `name` is a temporary file of [`temp_path`]'s form
/// (`.NAME.tmp-DIGITS`).
pub fn is_temp_name(name: &str) -> bool {
    let Some(rest) = name.strip_prefix('.') else {
        return false;
    };
    match rest.rfind(".tmp-") {
        Some(i) => {
            let pid = &rest[i + 5..];
            i > 0 && !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit())
        }
        None => false,
    }
}

/// Why `name`, a path that a dataset file gives relative to the dataset
/// root (a video id, a HOI4D path, a camera name), could lead outside it:
/// `None` when it is a plain relative path.
pub fn unsafe_relative(name: &str) -> Option<&'static str> {
    if name.is_empty() {
        return Some("it is empty");
    }
    if name.contains('\0') {
        return Some("it holds a NUL character");
    }
    let p = Path::new(name);
    if p.has_root() {
        return Some("it is an absolute path");
    }
    for c in p.components() {
        match c {
            std::path::Component::ParentDir => return Some("it has a '..' component"),
            std::path::Component::Normal(_) | std::path::Component::CurDir => {}
            _ => return Some("it is not a plain relative path"),
        }
    }
    if p.components().all(|c| c == std::path::Component::CurDir) {
        return Some("it names the dataset root itself");
    }
    None
}

/// The size limit [`read_limited`] applies to JSON documents unless
/// `PSG4D_MAX_JSON_BYTES` sets another: 1 GiB, far above any scene graph or
/// annotation file we know of (PSG4D's largest is tens of MB).
pub const MAX_JSON_BYTES: u64 = 1 << 30;

/// The JSON size limit in force (`PSG4D_MAX_JSON_BYTES` or [`MAX_JSON_BYTES`]).
pub fn max_json_bytes() -> u64 {
    std::env::var("PSG4D_MAX_JSON_BYTES")
        .ok()
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(MAX_JSON_BYTES)
}

/// Reads a whole file of at most `limit` bytes; a larger one (or one that
/// grows past the limit while it is read) is refused before its contents
/// are held, with an error of kind `InvalidData` that gives both sizes.
pub fn read_limited(path: &Path, limit: u64) -> std::io::Result<Vec<u8>> {
    use std::io::Read;
    let f = File::open(path)?;
    let len = f.metadata()?.len();
    let too_big = |n: u64| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("the file is {n} bytes, over the {limit}-byte limit for this kind of file (PSG4D_MAX_JSON_BYTES raises it for JSON)"),
        )
    };
    if len > limit {
        return Err(too_big(len));
    }
    let mut bytes = Vec::with_capacity(len as usize);
    f.take(limit + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(too_big(bytes.len() as u64));
    }
    Ok(bytes)
}

/// Why an output folder cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: another psg4d process is writing into this folder (it is locked); wait for it to finish or choose another output folder")]
    Busy { path: PathBuf },
    #[error("{link}: a symbolic link to {target}, which is not inside the output folder {root}; psg4d does not write through it (remove the link or choose another output folder)")]
    Escapes {
        link: PathBuf,
        target: PathBuf,
        root: PathBuf,
    },
}

/// An output folder held by this process (see [`claim_output`]); the
/// lock is released when the first claim of the folder is dropped.
#[derive(Debug)]
pub struct OutputLock {
    /// The locked folder and its canonical path; `None` for a nested claim
    /// of a folder this process already holds.
    held: Option<(File, PathBuf)>,
    /// The temporary files of killed runs that were removed.
    pub removed: Vec<PathBuf>,
}

/// Canonical paths of the output folders this process holds.
static HELD: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());

fn held() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    HELD.lock().unwrap_or_else(|p| p.into_inner())
}

impl Drop for OutputLock {
    fn drop(&mut self) {
        if let Some((_, canon)) = self.held.take() {
            held().retain(|p| *p != canon);
        }
    }
}

/// Claims `root` for writing: creates it, takes an exclusive advisory lock
/// on it (a second process claiming it gets [`OutputError::Busy`]),
/// refuses any symbolic link under it that resolves outside it (or does not
/// resolve), and removes the temporary files (`.NAME.tmp-PID`) that a
/// killed run left behind, so that a resumed run ends with the same tree
/// as an uninterrupted one. Claiming a folder this process already holds
/// (a command and the library call it makes) succeeds and does nothing.
pub fn claim_output(root: &Path) -> Result<OutputLock, OutputError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| OutputError::Io { path, source }
    };
    std::fs::create_dir_all(root).map_err(io(root))?;
    let canon = root.canonicalize().map_err(io(root))?;
    let mut list = held();
    if list.contains(&canon) {
        return Ok(OutputLock {
            held: None,
            removed: Vec::new(),
        });
    }
    let dir = File::open(root).map_err(io(root))?;
    match dir.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            return Err(OutputError::Busy {
                path: root.to_path_buf(),
            })
        }
        Err(std::fs::TryLockError::Error(e)) => return Err(io(root)(e)),
    }
    let mut removed = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        let mut entries: Vec<_> = std::fs::read_dir(&d)
            .map_err(io(&d))?
            .collect::<std::io::Result<_>>()
            .map_err(io(&d))?;
        entries.sort_by_key(|e| e.file_name());
        for e in entries {
            let path = e.path();
            let kind = e.file_type().map_err(io(&path))?;
            if kind.is_symlink() {
                let inside = path.canonicalize().ok().filter(|t| t.starts_with(&canon));
                if inside.is_none() {
                    let target = std::fs::read_link(&path).map_err(io(&path))?;
                    return Err(OutputError::Escapes {
                        link: path,
                        target,
                        root: root.to_path_buf(),
                    });
                }
            } else if kind.is_dir() {
                stack.push(path);
            } else if is_temp_name(&e.file_name().to_string_lossy()) {
                std::fs::remove_file(&path).map_err(io(&path))?;
                removed.push(path);
            }
        }
    }
    removed.sort();
    list.push(canon.clone());
    Ok(OutputLock {
        held: Some((dir, canon)),
        removed,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temp_names() {
        let p = temp_path(Path::new("out/rgb/000001.png"));
        let name = p.file_name().unwrap().to_str().unwrap().to_string();
        assert_eq!(name, format!(".000001.png.tmp-{}", std::process::id()));
        assert_eq!(p.parent().unwrap(), Path::new("out/rgb"));
        assert!(is_temp_name(&name));
        assert!(is_temp_name(".scene_graph.json.tmp-28984"));
        for not in [
            "scene_graph.json",
            ".tmp-12",
            ".a.tmp-",
            ".a.tmp-12x",
            "a.tmp-12",
            ".hidden",
            ".model.safetensors.epoch-3",
        ] {
            assert!(!is_temp_name(not), "{not}");
        }
    }

    #[test]
    fn relative_paths_from_datasets() {
        for ok in ["gta_train_0000", "ZY2021/H1/C1", "./a", "a/./b"] {
            assert_eq!(unsafe_relative(ok), None, "{ok}");
        }
        assert_eq!(unsafe_relative(""), Some("it is empty"));
        assert_eq!(
            unsafe_relative("."),
            Some("it names the dataset root itself")
        );
        assert_eq!(unsafe_relative(".."), Some("it has a '..' component"));
        assert_eq!(
            unsafe_relative("a/../../etc"),
            Some("it has a '..' component")
        );
        assert_eq!(
            unsafe_relative("/etc/passwd"),
            Some("it is an absolute path")
        );
        assert_eq!(unsafe_relative("a\0b"), Some("it holds a NUL character"));
    }

    #[test]
    fn read_limited_refuses_before_reading() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("big.json");
        std::fs::write(&p, b"[1, 2, 3]").unwrap();
        assert_eq!(read_limited(&p, 9).unwrap(), b"[1, 2, 3]");
        let e = read_limited(&p, 8).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidData);
        assert_eq!(e.to_string(), "the file is 9 bytes, over the 8-byte limit for this kind of file (PSG4D_MAX_JSON_BYTES raises it for JSON)");
    }

    #[test]
    fn claim_sweeps_debris_and_locks() {
        let d = tempfile::tempdir().unwrap();
        let root = d.path().join("out");
        write_atomic(&root.join("v/rgb/000000.png"), b"whole").unwrap();
        std::fs::write(root.join("v/rgb/.000001.png.tmp-28984"), b"half").unwrap();
        std::fs::write(root.join(".scene_graph.json.tmp-7"), b"{").unwrap();
        std::fs::write(root.join("v/.keep"), b"").unwrap();
        let lock = claim_output(&root).unwrap();
        assert_eq!(
            lock.removed,
            vec![
                root.join(".scene_graph.json.tmp-7"),
                root.join("v/rgb/.000001.png.tmp-28984")
            ]
        );
        assert_eq!(
            std::fs::read(root.join("v/rgb/000000.png")).unwrap(),
            b"whole"
        );
        assert!(root.join("v/.keep").is_file());
        // This process may claim it again (a command and its library call).
        let nested = claim_output(&root).unwrap();
        assert!(nested.held.is_none());
        drop(nested);
        // Another process may not: its own lock on the folder is refused.
        let other = File::open(&root).unwrap();
        assert!(matches!(
            other.try_lock(),
            Err(std::fs::TryLockError::WouldBlock)
        ));
        drop(other);
        // As another process would see it: forget that this one holds it.
        let canon = root.canonicalize().unwrap();
        held().retain(|p| *p != canon);
        let err = claim_output(&root).unwrap_err().to_string();
        assert_eq!(
            err,
            format!("{}: another psg4d process is writing into this folder (it is locked); wait for it to finish or choose another output folder", root.display())
        );
        held().push(canon.clone());
        drop(lock);
        assert!(!held().contains(&canon));
        assert!(claim_output(&root).unwrap().removed.is_empty());
    }

    #[test]
    fn claim_refuses_links_out_of_the_folder() {
        let d = tempfile::tempdir().unwrap();
        let root = d.path().join("out");
        let outside = d.path().join("elsewhere");
        std::fs::create_dir_all(&outside).unwrap();
        std::fs::create_dir_all(root.join("a")).unwrap();
        // A link that stays inside is fine.
        std::os::unix::fs::symlink(root.join("a"), root.join("inside")).unwrap();
        claim_output(&root).unwrap();
        std::os::unix::fs::symlink(&outside, root.join("a/video")).unwrap();
        let err = claim_output(&root).unwrap_err().to_string();
        assert_eq!(
            err,
            format!(
                "{}: a symbolic link to {}, which is not inside the output folder {}; psg4d does not write through it (remove the link or choose another output folder)",
                root.join("a/video").display(),
                outside.display(),
                root.display()
            )
        );
        // A dangling link is refused too: writing through it would create its target.
        std::fs::remove_file(root.join("a/video")).unwrap();
        std::os::unix::fs::symlink("/nonexistent/psg4d", root.join("a/video")).unwrap();
        assert!(matches!(
            claim_output(&root),
            Err(OutputError::Escapes { .. })
        ));
    }
}
