//! Paths as the file system sees them: symbolic links followed, `.` and `..` gone, so that two
//! names of one file compare equal — a state reached through a link is replaced where it
//! lives (the link stays a link) and locked beside it, and an output that is one of the
//! inputs under another name is refused before anything is written.

use std::path::{Component, Path, PathBuf};

use crate::error::{Error, Result};

/// Symbolic links followed in a row before giving up (as the operating system does).
const MAX_LINKS: usize = 40;

/// The absolute path `path` names, with every symbolic link followed (also a last component
/// that is a link to a file not created yet) and `.`/`..` resolved, whether the file exists or
/// not: its existing ancestors are resolved by the operating system and the rest appended.
///
/// ```
/// let dir = std::env::temp_dir().join(format!("qilc-resolve-doc-{}", std::process::id()));
/// std::fs::create_dir_all(dir.join("a"))?;
/// let r = qilc::hardware::resolve(&dir.join("a/../b.toml"))?;
/// assert_eq!(r, std::fs::canonicalize(&dir)?.join("b.toml"));
/// # std::fs::remove_dir_all(&dir)?;
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn resolve(path: &Path) -> Result<PathBuf> {
    let io = |e: std::io::Error| Error::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    };
    let mut current = std::path::absolute(path).map_err(io)?;
    for _ in 0..MAX_LINKS {
        if let Ok(p) = std::fs::canonicalize(&current) {
            return Ok(p);
        }
        // The file does not exist (yet): a dangling link is followed, else the parent is
        // resolved and the name appended.
        if let Ok(target) = std::fs::read_link(&current) {
            let base = current.parent().map(Path::to_path_buf).unwrap_or_default();
            current = base.join(target);
            continue;
        }
        let name = match current.file_name() {
            Some(n) => n.to_os_string(),
            None => return Ok(lexical(&current)),
        };
        let parent = current.parent().map(Path::to_path_buf).unwrap_or_default();
        let parent = if parent.as_os_str().is_empty() {
            PathBuf::from(".")
        } else {
            parent
        };
        return Ok(resolve(&parent)?.join(name));
    }
    Err(Error::Io {
        path: path.display().to_string(),
        reason: format!("more than {MAX_LINKS} symbolic links in a row"),
    })
}

/// `.` and `..` removed without asking the file system (for a path nothing of which exists).
fn lexical(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                out.pop();
            }
            other => out.push(other),
        }
    }
    out
}

/// Whether `a` and `b` are the same file: the same resolved path ([`resolve`]), or — both
/// existing — the same file on disk (hard links).
pub fn same_file(a: &Path, b: &Path) -> Result<bool> {
    if resolve(a)? == resolve(b)? {
        return Ok(true);
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt as _;
        if let (Ok(x), Ok(y)) = (std::fs::metadata(a), std::fs::metadata(b)) {
            return Ok(x.dev() == y.dev() && x.ino() == y.ino());
        }
    }
    Ok(false)
}
