//! Request paths resolved against the one directory the server serves, and refused when
//! they could reach anything outside it.
//!
//! # The path convention
//!
//! A request path names a place under the served root, always. The real clients send
//! absolute-looking paths: pymavlink's mavftp lists `/` when given no directory and sends
//! `put`/`get` names as typed (`/APM/...` against ArduPilot); MAVSDK uploads to
//! `remote_folder / file_name`, so `/name` for the folder `/`, and its own FTP server
//! strips the leading `/` and joins the rest to its root directory. So a leading `/` is
//! the root here as well: `/` and the empty path are the root, `/fw/a.bin` and `fw/a.bin`
//! are the same file, and `/etc/passwd` is `ROOT/etc/passwd` (normally: not found), never
//! the host's. Both `/` and `\` separate components (MAVSDK on Windows joins with `\`);
//! empty and `.` components are ignored.
//!
//! Refused: a `..` component (anywhere, even where it would stay inside), a NUL before
//! the end (trailing NULs are padding: MAVSDK counts one in `size`, pymavlink none),
//! bytes that are not UTF-8, and any path whose deepest existing part, its symbolic links
//! followed, lies outside the root, or that runs into a symbolic link with no target
//! (creating through one would create its target, wherever that is). The virtual
//! directories of PX4 and ArduPilot (`@ROMFS`, `@SYS`, `@PARAM`) are ordinary names here,
//! which do not exist.
//!
//! A symbolic link that is the last component is not followed in the returned path (so
//! removing or renaming it acts on the link), but its target must be inside the root,
//! since opening it follows it. The checks race with anyone changing the tree between
//! the check and the use; the served directory belongs to this program, and a local user
//! able to plant links in it could do worse.

use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use thiserror::Error;

/// Why a request path is refused, or could not be checked.
#[derive(Debug, Error)]
pub enum JailError {
    /// A NUL byte before the end of the path.
    #[error("path has a NUL byte before its end")]
    InteriorNul,
    /// The path is not UTF-8.
    #[error("path is not UTF-8")]
    NotUtf8,
    /// A `..` component.
    #[error("path has a `..` component")]
    ParentComponent,
    /// Rename data without a second path after the first NUL.
    #[error("rename needs two paths, from\\0to")]
    MissingSecondPath,
    /// The path, its links followed, leaves the root.
    #[error("{0} is outside the served root")]
    Escapes(PathBuf),
    /// The path runs into a symbolic link whose target does not exist.
    #[error("{0} is a symbolic link to nothing")]
    DanglingLink(PathBuf),
    /// The file system failed while the path was checked.
    #[error("{path}: {source}")]
    Io {
        /// Where.
        path: PathBuf,
        /// What.
        source: io::Error,
    },
}

/// A request path's place under the root.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Resolved {
    /// The host path: the canonical root, its existing directories canonical, then the
    /// components that do not exist yet (or the last component, a link, as named).
    pub path: PathBuf,
    /// Whether this is the root itself (which may be listed but not removed, renamed or
    /// written).
    pub is_root: bool,
}

/// The path of a request's data: trailing NULs dropped, then it must be NUL-free UTF-8.
pub fn request_path(bytes: &[u8]) -> Result<&str, JailError> {
    let end = bytes.iter().rposition(|&b| b != 0).map_or(0, |i| i + 1);
    let bytes = &bytes[..end];
    if bytes.contains(&0) {
        return Err(JailError::InteriorNul);
    }
    std::str::from_utf8(bytes).map_err(|_| JailError::NotUtf8)
}

/// The two paths of a Rename request's data, `from\0to` (a trailing NUL or not).
pub fn request_paths(bytes: &[u8]) -> Result<(&str, &str), JailError> {
    let split = bytes
        .iter()
        .position(|&b| b == 0)
        .ok_or(JailError::MissingSecondPath)?;
    let from = std::str::from_utf8(&bytes[..split]).map_err(|_| JailError::NotUtf8)?;
    let to = request_path(&bytes[split + 1..])?;
    if to.is_empty() {
        return Err(JailError::MissingSecondPath);
    }
    Ok((from, to))
}

/// The served root and the rules that keep requests under it.
#[derive(Debug, Clone)]
pub struct Jail {
    root: PathBuf,
}

impl Jail {
    /// Serves `root`, which must exist and be a directory; it is canonicalised, so links
    /// in the root's own path are fine.
    pub fn new(root: &Path) -> Result<Jail, JailError> {
        let io_err = |source| JailError::Io {
            path: root.to_path_buf(),
            source,
        };
        let root = fs::canonicalize(root).map_err(io_err)?;
        if !fs::metadata(&root).map_err(io_err)?.is_dir() {
            return Err(io_err(io::Error::new(
                io::ErrorKind::NotADirectory,
                "not a directory",
            )));
        }
        Ok(Jail { root })
    }

    /// The canonical root.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Resolves a request's path bytes.
    pub fn resolve_bytes(&self, bytes: &[u8]) -> Result<Resolved, JailError> {
        self.resolve(request_path(bytes)?)
    }

    /// Resolves a request path (see the module documentation for the rules).
    pub fn resolve(&self, path: &str) -> Result<Resolved, JailError> {
        let parts = components(path)?;
        let Some((last, _)) = parts.split_last() else {
            return Ok(Resolved {
                path: self.root.clone(),
                is_root: true,
            });
        };
        let joined = |n: usize| {
            let mut p = self.root.clone();
            p.extend(&parts[..n]);
            p
        };
        // The deepest prefix that exists, links not followed at its last component.
        let mut existing = parts.len();
        let meta = loop {
            let candidate = joined(existing);
            match fs::symlink_metadata(&candidate) {
                Ok(meta) => break meta,
                Err(e) if e.kind() == io::ErrorKind::NotFound && existing > 0 => existing -= 1,
                Err(source) => {
                    return Err(JailError::Io {
                        path: candidate,
                        source,
                    });
                }
            }
        };
        let prefix = joined(existing);
        if existing == parts.len() && meta.file_type().is_symlink() {
            // Keep the link itself as the path, but its target must stay inside.
            self.canonical_inside(&prefix)?;
            let parent = self.canonical_inside(&joined(existing - 1))?;
            return Ok(Resolved {
                path: parent.join(last),
                is_root: false,
            });
        }
        let mut path = self.canonical_inside(&prefix)?;
        path.extend(&parts[existing..]);
        let is_root = path == self.root;
        Ok(Resolved { path, is_root })
    }

    /// `path` canonicalised (links followed), refused unless inside the root.
    fn canonical_inside(&self, path: &Path) -> Result<PathBuf, JailError> {
        let canonical = fs::canonicalize(path).map_err(|source| {
            if source.kind() == io::ErrorKind::NotFound {
                JailError::DanglingLink(path.to_path_buf())
            } else {
                JailError::Io {
                    path: path.to_path_buf(),
                    source,
                }
            }
        })?;
        if canonical.starts_with(&self.root) {
            Ok(canonical)
        } else {
            Err(JailError::Escapes(path.to_path_buf()))
        }
    }
}

/// The components of a request path: `/` and `\` separate, empty and `.` vanish, `..`
/// is refused.
fn components(path: &str) -> Result<Vec<&str>, JailError> {
    let mut parts = Vec::new();
    for part in path.split(['/', '\\']) {
        match part {
            "" | "." => {}
            ".." => return Err(JailError::ParentComponent),
            part => parts.push(part),
        }
    }
    Ok(parts)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup() -> (tempfile::TempDir, Jail) {
        let dir = tempfile::tempdir().unwrap();
        fs::create_dir(dir.path().join("root")).unwrap();
        fs::create_dir(dir.path().join("outside")).unwrap();
        fs::write(dir.path().join("outside/secret"), b"s").unwrap();
        let jail = Jail::new(&dir.path().join("root")).unwrap();
        (dir, jail)
    }

    #[test]
    fn leading_slash_and_empty_path_are_the_root() {
        let (_dir, jail) = setup();
        for p in ["", "/", "//", "/./", "."] {
            let r = jail.resolve(p).unwrap();
            assert!(r.is_root, "{p:?}");
            assert_eq!(r.path, jail.root());
        }
        let a = jail.resolve("/fw/a.bin").unwrap();
        assert_eq!(a, jail.resolve("fw/a.bin").unwrap());
        assert_eq!(a.path, jail.root().join("fw").join("a.bin"));
        assert_eq!(jail.resolve("fw\\a.bin").unwrap(), a);
        assert!(!a.is_root);
    }

    #[test]
    fn host_absolute_paths_stay_under_the_root() {
        let (_dir, jail) = setup();
        let r = jail.resolve("/etc/passwd").unwrap();
        assert_eq!(r.path, jail.root().join("etc/passwd"));
        let r = jail.resolve("@ROMFS/init.d").unwrap();
        assert!(r.path.starts_with(jail.root()));
    }

    #[test]
    fn parent_components_are_refused_even_when_they_stay_inside() {
        let (_dir, jail) = setup();
        for p in ["../x", "/../outside/secret", "a/../b", "a/..", "..\\x"] {
            assert!(
                matches!(jail.resolve(p), Err(JailError::ParentComponent)),
                "{p:?}"
            );
        }
        // A name that merely contains dots is a name.
        assert!(jail.resolve("a..b/...").is_ok());
    }

    #[test]
    fn nul_utf8_and_rename_framing() {
        assert_eq!(request_path(b"/a/b\0").unwrap(), "/a/b");
        assert_eq!(request_path(b"/a/b").unwrap(), "/a/b");
        assert_eq!(request_path(b"/a/b\0\0\0").unwrap(), "/a/b");
        assert!(matches!(
            request_path(b"/a\0b"),
            Err(JailError::InteriorNul)
        ));
        assert!(matches!(request_path(b"/a\xff"), Err(JailError::NotUtf8)));
        assert_eq!(request_paths(b"a\0b\0").unwrap(), ("a", "b"));
        assert_eq!(request_paths(b"a\0b").unwrap(), ("a", "b"));
        assert!(matches!(
            request_paths(b"ab"),
            Err(JailError::MissingSecondPath)
        ));
        assert!(matches!(
            request_paths(b"a\0"),
            Err(JailError::MissingSecondPath)
        ));
        assert!(matches!(
            request_paths(b"a\0b\0c"),
            Err(JailError::InteriorNul)
        ));
    }

    #[cfg(unix)]
    #[test]
    fn symbolic_links_out_of_the_root_are_refused() {
        use std::os::unix::fs::symlink;
        let (dir, jail) = setup();
        let root = jail.root().to_path_buf();
        symlink(dir.path().join("outside"), root.join("out")).unwrap();
        symlink(dir.path().join("outside/secret"), root.join("secret")).unwrap();
        symlink(dir.path().join("outside/new"), root.join("dangling")).unwrap();
        for p in ["out", "out/secret", "out/new", "secret", "/out/x/y"] {
            assert!(
                matches!(jail.resolve(p), Err(JailError::Escapes(_))),
                "{p:?}"
            );
        }
        for p in ["dangling", "dangling/x"] {
            assert!(
                matches!(jail.resolve(p), Err(JailError::DanglingLink(_))),
                "{p:?}"
            );
        }
        // Links that stay inside are fine; the last one is kept as named.
        fs::create_dir(root.join("d")).unwrap();
        fs::write(root.join("d/f"), b"x").unwrap();
        symlink(root.join("d"), root.join("in")).unwrap();
        assert_eq!(jail.resolve("in/f").unwrap().path, root.join("d/f"));
        assert_eq!(jail.resolve("in").unwrap().path, root.join("in"));
    }

    #[test]
    fn the_root_must_be_a_directory() {
        let dir = tempfile::tempdir().unwrap();
        fs::write(dir.path().join("file"), b"").unwrap();
        assert!(Jail::new(&dir.path().join("file")).is_err());
        assert!(Jail::new(&dir.path().join("missing")).is_err());
    }
}
