//! The folder a viewer may open scans from: path resolution that never leaves it, and listings.
//!
//! # Invariants
//! - [`Root::resolve`] returns only canonical paths under the canonical root: no `..`, no absolute path, no
//!   symbolic link that points outside.

use crate::protocol::Entry;
use std::io::Read;
use std::path::{Component, Path, PathBuf};

/// Most entries returned for one folder.
pub const MAX_ENTRIES: usize = 2000;

/// Why a path is refused.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RootError {
    /// The viewer was started without `--root`.
    #[error("no --root was given: opening scans is disabled")]
    NoRoot,
    /// `..`, an absolute path, a drive prefix.
    #[error("`{0}` is not a path relative to the root")]
    NotRelative(String),
    /// Resolves (through a symbolic link) outside the root.
    #[error("`{0}` lies outside the root")]
    Outside(String),
    /// Does not exist or cannot be read.
    #[error("`{path}`: {source}")]
    Io {
        /// The relative path asked for.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
}

/// The canonical root folder.
#[derive(Clone, Debug)]
pub struct Root {
    dir: PathBuf,
}

impl Root {
    /// Canonicalizes `dir`, which must be a folder.
    pub fn new(dir: &Path) -> std::io::Result<Self> {
        let dir = dir.canonicalize()?;
        if !dir.is_dir() {
            return Err(std::io::Error::new(
                std::io::ErrorKind::NotADirectory,
                format!("{} is not a folder", dir.display()),
            ));
        }
        Ok(Self { dir })
    }

    /// The canonical root.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Resolves a `/`-separated path relative to the root (`""` = the root).
    pub fn resolve(&self, rel: &str) -> Result<PathBuf, RootError> {
        let p = Path::new(rel);
        // Only plain names: `..`, `/`, `C:` and the like are refused before touching the file system.
        if rel.contains('\\')
            || p.components()
                .any(|c| !matches!(c, Component::Normal(_) | Component::CurDir))
        {
            return Err(RootError::NotRelative(rel.into()));
        }
        let joined = self.dir.join(p);
        let canon = joined.canonicalize().map_err(|source| RootError::Io {
            path: rel.into(),
            source,
        })?;
        // Symbolic links are followed by canonicalize; the result must still be under the root.
        if !canon.starts_with(&self.dir) {
            return Err(RootError::Outside(rel.into()));
        }
        Ok(canon)
    }

    /// The root-relative, `/`-separated name of a resolved path.
    pub fn relative(&self, canon: &Path) -> String {
        canon
            .strip_prefix(&self.dir)
            .map(|r| {
                r.components()
                    .map(|c| c.as_os_str().to_string_lossy().into_owned())
                    .collect::<Vec<_>>()
                    .join("/")
            })
            .unwrap_or_default()
    }

    /// `message` with the root's absolute path taken out: `/srv/scans/ct/1.dcm` becomes `ct/1.dcm` and the
    /// root itself `.`, so that error replies show the page only paths relative to the root.
    pub fn redact(&self, message: &str) -> String {
        let dir = self.dir.to_string_lossy();
        let with_sep = format!("{dir}{}", std::path::MAIN_SEPARATOR);
        message.replace(&with_sep, "").replace(dir.as_ref(), ".")
    }

    /// Lists the scans and folders of `rel`: folders (marked `dicom` when they hold DICOM files) first,
    /// then files of the formats brickcast reads; hidden names and links out of the root are left out.
    pub fn list(&self, rel: &str) -> Result<Vec<Entry>, RootError> {
        let dir = self.resolve(rel)?;
        let io = |source| RootError::Io {
            path: rel.into(),
            source,
        };
        let mut dirs = Vec::new();
        let mut files = Vec::new();
        for e in std::fs::read_dir(&dir).map_err(io)? {
            let Ok(e) = e else { continue };
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with('.') {
                continue;
            }
            let Ok(canon) = e.path().canonicalize() else {
                continue;
            };
            if !canon.starts_with(&self.dir) {
                continue;
            }
            let path = self.relative(&canon);
            if canon.is_dir() {
                let kind = if holds_dicom(&canon) { "dicom" } else { "dir" };
                dirs.push(Entry { name, path, kind });
            } else if is_scan_file(&name) {
                files.push(Entry {
                    name,
                    path,
                    kind: "file",
                });
            }
            if dirs.len() + files.len() >= MAX_ENTRIES {
                break;
            }
        }
        dirs.sort_by(|a, b| a.name.cmp(&b.name));
        files.sort_by(|a, b| a.name.cmp(&b.name));
        dirs.extend(files);
        Ok(dirs)
    }
}

/// File names brickcast opens as one scan.
fn is_scan_file(name: &str) -> bool {
    let n = name.to_ascii_lowercase();
    [".nii", ".nii.gz", ".nrrd", ".nhdr", ".mha", ".mhd", ".dcm"]
        .iter()
        .any(|e| n.ends_with(e))
}

/// Whether one of the first files of a folder is DICOM (the `DICM` magic at byte 128).
fn holds_dicom(dir: &Path) -> bool {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return false;
    };
    rd.flatten()
        .filter(|e| e.file_type().map(|t| t.is_file()).unwrap_or(false))
        .take(16)
        .any(|e| {
            let mut b = [0u8; 132];
            std::fs::File::open(e.path())
                .and_then(|mut f| f.read_exact(&mut b))
                .map(|_| &b[128..] == b"DICM")
                .unwrap_or(false)
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tree(tag: &str) -> (PathBuf, Root) {
        let base =
            std::env::temp_dir().join(format!("brickcast-root-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        std::fs::create_dir_all(base.join("root/sub")).unwrap();
        std::fs::create_dir_all(base.join("outside")).unwrap();
        std::fs::write(base.join("root/a.nii.gz"), b"x").unwrap();
        std::fs::write(base.join("root/notes.txt"), b"x").unwrap();
        std::fs::write(base.join("outside/secret.nrrd"), b"x").unwrap();
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(base.join("outside"), base.join("root/escape")).unwrap();
            std::os::unix::fs::symlink(base.join("root/sub"), base.join("root/inside")).unwrap();
        }
        let root = Root::new(&base.join("root")).unwrap();
        (base, root)
    }

    #[test]
    fn issue12_redact_leaves_only_relative_paths() {
        let (base, root) = tree("redact");
        let d = root.dir().display().to_string();
        assert_eq!(
            root.redact(&format!("{d}/scans/a.nii: bad header; in {d}")),
            "scans/a.nii: bad header; in ."
        );
        let _ = std::fs::remove_dir_all(base);
    }

    #[test]
    fn traversal_attempts_are_refused() {
        let (base, root) = tree("traversal");
        for bad in [
            "..",
            "../outside",
            "sub/../../outside",
            "/etc/passwd",
            "sub\\..\\..",
        ] {
            assert!(
                matches!(root.resolve(bad), Err(RootError::NotRelative(_))),
                "{bad}"
            );
        }
        let abs = base.join("outside/secret.nrrd");
        assert!(root.resolve(abs.to_str().unwrap()).is_err());
        #[cfg(unix)]
        {
            assert!(matches!(root.resolve("escape"), Err(RootError::Outside(_))));
            assert!(matches!(
                root.resolve("escape/secret.nrrd"),
                Err(RootError::Outside(_))
            ));
            assert_eq!(root.resolve("inside").unwrap(), root.dir().join("sub"));
        }
        assert!(matches!(root.resolve("missing"), Err(RootError::Io { .. })));
        assert_eq!(root.resolve("").unwrap(), root.dir());
        assert_eq!(
            root.resolve("./a.nii.gz").unwrap(),
            root.dir().join("a.nii.gz")
        );
        let _ = std::fs::remove_dir_all(&base);
    }

    #[test]
    fn listing_shows_scans_and_hides_links_out() {
        let (base, root) = tree("listing");
        let names: Vec<_> = root
            .list("")
            .unwrap()
            .into_iter()
            .map(|e| (e.name, e.kind))
            .collect();
        // `inside` links to `sub` (kept: it resolves under the root); `escape` is left out; notes.txt is no scan.
        assert_eq!(
            names,
            vec![
                ("inside".into(), "dir"),
                ("sub".into(), "dir"),
                ("a.nii.gz".into(), "file")
            ]
        );
        let _ = std::fs::remove_dir_all(&base);
    }
}
