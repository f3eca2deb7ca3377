//! The disk under the FTP root: the quota's count of bytes in use, and the file-level
//! steps the server's requests are made of (reads and writes at an offset, listings,
//! whether a file is still the one a session opened), with their errors as NAKs.

use std::fs::{self, File};
use std::io::{self, Read, Seek, SeekFrom, Write};
use std::path::Path;

use super::jail::JailError;
use super::listing::DirEntry;
use super::wire::{Data, MAX_DATA, Nak, NakError, Opcode};

/// `EISDIR`: a directory where a file is needed.
pub(super) const EISDIR: u8 = 21;
/// `EFBIG`: past the size cap.
pub(super) const EFBIG: u8 = 27;
/// `ENOSPC`: past the quota.
pub(super) const ENOSPC: u8 = 28;

/// Bytes in regular files under the root, and the most there may be.
#[derive(Debug, Clone, Copy)]
pub(super) struct Usage {
    pub(super) used: u64,
    pub(super) max: u64,
}

impl Usage {
    /// Whether nothing more fits (a new file would be refused).
    pub(super) fn full(&self) -> bool {
        self.used >= self.max
    }

    /// ENOSPC unless `more` bytes fit.
    pub(super) fn fits(&self, more: u64) -> Result<(), Nak> {
        match self.used.checked_add(more) {
            Some(total) if total <= self.max => Ok(()),
            _ => Err(Nak::errno(ENOSPC)),
        }
    }

    /// A file went from `before` to `after` bytes.
    pub(super) fn resized(&mut self, before: u64, after: u64) {
        self.used = if after >= before {
            self.used.saturating_add(after - before)
        } else {
            self.used.saturating_sub(before - after)
        };
    }
}

/// The ACK data of an open on `file`: nothing for CreateFile, else the file's size.
pub(super) fn open_answer(file: &File, opcode: Opcode) -> Result<Data, Nak> {
    let meta = file.metadata().map_err(|e| io_nak(&e))?;
    if !meta.is_file() {
        return Err(Nak::errno(EISDIR));
    }
    let size = u32::try_from(meta.len()).map_err(|_| Nak::errno(EFBIG));
    Ok(match opcode {
        Opcode::CreateFile => Data::EMPTY,
        _ => Data::truncated(&size?.to_le_bytes()),
    })
}

/// Writes `data` at `offset` within the per-file cap (EFBIG) and the quota (ENOSPC),
/// counting what the file grew by.
pub(super) fn write_at(
    file: &mut File,
    offset: u64,
    data: &[u8],
    max_file: u64,
    usage: &mut Usage,
) -> Result<(), Nak> {
    let end = offset + data.len() as u64;
    if end > max_file {
        return Err(Nak::errno(EFBIG));
    }
    let meta = file.metadata().map_err(|e| io_nak(&e))?;
    if !linked(&meta) {
        // Removed or renamed over since it was opened: bytes written now would be
        // nobody's (and never counted back when the session closes).
        return Err(Nak::new(NakError::FileNotFound));
    }
    let before = meta.len();
    usage.fits(end.saturating_sub(before))?;
    let written = file
        .seek(SeekFrom::Start(offset))
        .and_then(|_| file.write_all(data));
    let guess = if data.is_empty() {
        before
    } else {
        before.max(end)
    };
    let after = file.metadata().map_or(guess, |m| m.len());
    usage.resized(before, after);
    written.map_err(|e| io_nak(&e))
}

/// The length of `path` when it is a regular file (not a link), else 0.
pub(super) fn regular_len(path: &Path) -> u64 {
    fs::symlink_metadata(path).map_or(0, |m| if m.is_file() { m.len() } else { 0 })
}

/// Bytes in the regular files under `root` (links not followed; what cannot be read is
/// left out, with a warning).
pub(super) fn bytes_under(root: &Path) -> u64 {
    let mut total = 0u64;
    let mut dirs = vec![root.to_path_buf()];
    while let Some(dir) = dirs.pop() {
        let entries = match fs::read_dir(&dir) {
            Ok(entries) => entries,
            Err(e) => {
                log::warn!("FTP quota: cannot read {}: {e}", dir.display());
                continue;
            }
        };
        for entry in entries.flatten() {
            let Ok(kind) = entry.file_type() else {
                continue;
            };
            if kind.is_dir() {
                dirs.push(entry.path());
            } else if kind.is_file() {
                total = total.saturating_add(entry.metadata().map_or(0, |m| m.len()));
            }
        }
    }
    total
}

/// Whether two metadata are of the same file.
#[cfg(unix)]
pub(super) fn same_file(a: &fs::Metadata, b: &fs::Metadata) -> bool {
    use std::os::unix::fs::MetadataExt;
    (a.dev(), a.ino()) == (b.dev(), b.ino())
}

/// Whether two metadata are of the same file (unknown here: never assumed).
#[cfg(not(unix))]
pub(super) fn same_file(_: &fs::Metadata, _: &fs::Metadata) -> bool {
    false
}

/// Whether an open file still has a name.
#[cfg(unix)]
pub(super) fn linked(meta: &fs::Metadata) -> bool {
    use std::os::unix::fs::MetadataExt;
    meta.nlink() > 0
}

/// Whether an open file still has a name (unknown here: assumed).
#[cfg(not(unix))]
pub(super) fn linked(_: &fs::Metadata) -> bool {
    true
}

/// Reads from `offset` until `buf` is full or the file ends.
pub(super) fn read_at(file: &mut File, offset: u64, buf: &mut [u8]) -> io::Result<usize> {
    file.seek(SeekFrom::Start(offset))?;
    let mut filled = 0;
    while filled < buf.len() {
        match file.read(&mut buf[filled..]) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(filled)
}

/// The entries of `dir` a listing shows, sorted by name: regular files and directories
/// whose names the format can carry and whose entry fits one packet.
pub(super) fn listable_entries(dir: &Path) -> io::Result<Vec<DirEntry>> {
    let mut named = Vec::new();
    for entry in fs::read_dir(dir)? {
        // An entry that vanished or cannot be read is left out, not fatal.
        let Ok(entry) = entry else { continue };
        let Ok(name) = entry.file_name().into_string() else {
            continue;
        };
        let Ok(kind) = entry.file_type() else {
            continue;
        };
        if !DirEntry::sendable_name(&name) {
            continue;
        }
        let listed = if kind.is_file() {
            let Ok(meta) = entry.metadata() else { continue };
            DirEntry::File {
                name: name.clone(),
                size: meta.len(),
            }
        } else if kind.is_dir() {
            DirEntry::Directory { name: name.clone() }
        } else {
            // Symbolic links (which could point anywhere) and special files.
            continue;
        };
        if listed.encode().len() <= MAX_DATA {
            named.push((name, listed));
        }
    }
    named.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(named.into_iter().map(|(_, entry)| entry).collect())
}

/// The NAK for a file-system error.
pub(super) fn io_nak(e: &io::Error) -> Nak {
    match e.kind() {
        io::ErrorKind::NotFound => Nak::new(NakError::FileNotFound),
        io::ErrorKind::AlreadyExists => Nak::new(NakError::FileExists),
        _ => match e.raw_os_error().and_then(|n| u8::try_from(n).ok()) {
            Some(errno) => Nak::errno(errno),
            None => Nak::new(NakError::Fail),
        },
    }
}

/// The NAK for a refused or unreadable request path.
pub(super) fn jail_nak(e: &JailError, opcode: Opcode) -> Nak {
    match e {
        JailError::InteriorNul | JailError::MissingSecondPath => {
            Nak::new(NakError::InvalidDataSize)
        }
        JailError::NotUtf8 => Nak::new(NakError::Fail),
        JailError::ParentComponent | JailError::Escapes(_) | JailError::DanglingLink(_) => {
            log::warn!("FTP {opcode:?} refused: {e}");
            Nak::new(NakError::FileProtected)
        }
        JailError::Io { source, .. } => io_nak(source),
    }
}
