//! Requests on paths rather than sessions: listing, removing, making directories,
//! truncating, renaming and the CRC32 of a file.

use std::fs::{self, File, OpenOptions};
use std::io::{self, Read};

use super::FtpServer;
use crate::ftp::crc::FtpCrc32;
use crate::ftp::disk::{EFBIG, EISDIR, io_nak, jail_nak, listable_entries, regular_len, same_file};
use crate::ftp::jail::request_paths;
use crate::ftp::wire::{Data, MAX_DATA, Nak, NakError, Payload};

impl FtpServer {
    pub(super) fn list(&self, request: &Payload) -> Result<Data, Nak> {
        let dir = self.resolve(request)?;
        let entries = listable_entries(&dir.path).map_err(|e| io_nak(&e))?;
        let first = usize::try_from(request.offset).unwrap_or(usize::MAX);
        let rest = entries.get(first..).filter(|rest| !rest.is_empty());
        let rest = rest.ok_or(Nak::new(NakError::Eof))?;
        let mut out = Vec::with_capacity(MAX_DATA);
        for entry in rest {
            let bytes = entry.encode();
            if out.len() + bytes.len() > MAX_DATA {
                break;
            }
            out.extend_from_slice(&bytes);
        }
        Ok(Data::truncated(&out))
    }

    pub(super) fn remove(&mut self, request: &Payload, directory: bool) -> Result<Data, Nak> {
        let target = self.resolve(request)?;
        if target.is_root {
            return Err(Nak::new(NakError::FileProtected));
        }
        if directory {
            // Only an empty directory goes: no bytes with it.
            fs::remove_dir(&target.path).map_err(|e| io_nak(&e))?;
        } else {
            let bytes = regular_len(&target.path);
            fs::remove_file(&target.path).map_err(|e| io_nak(&e))?;
            self.usage.resized(bytes, 0);
        }
        Ok(Data::EMPTY)
    }

    pub(super) fn create_directory(&self, request: &Payload) -> Result<Data, Nak> {
        let target = self.resolve(request)?;
        if target.is_root {
            return Err(Nak::new(NakError::FileExists));
        }
        fs::create_dir(&target.path).map_err(|e| io_nak(&e))?;
        Ok(Data::EMPTY)
    }

    pub(super) fn truncate(&mut self, request: &Payload) -> Result<Data, Nak> {
        let target = self.resolve(request)?;
        if target.is_root {
            return Err(Nak::new(NakError::FileProtected));
        }
        let len = u64::from(request.offset);
        if len > self.limits.max_file_bytes {
            return Err(Nak::errno(EFBIG));
        }
        let file = OpenOptions::new()
            .write(true)
            .open(&target.path)
            .map_err(|e| io_nak(&e))?;
        let meta = file.metadata().map_err(|e| io_nak(&e))?;
        if !meta.is_file() {
            return Err(Nak::errno(EISDIR));
        }
        let before = meta.len();
        self.usage.fits(len.saturating_sub(before))?;
        let cut = file.set_len(len);
        let after = file.metadata().map_or(len, |m| m.len());
        self.usage.resized(before, after);
        cut.map_err(|e| io_nak(&e))?;
        Ok(Data::EMPTY)
    }

    pub(super) fn rename(&mut self, request: &Payload) -> Result<Data, Nak> {
        let (from, to) =
            request_paths(request.data.as_slice()).map_err(|e| jail_nak(&e, request.opcode))?;
        let resolve = |p| {
            self.jail
                .resolve(p)
                .map_err(|e| jail_nak(&e, request.opcode))
        };
        let (from, to) = (resolve(from)?, resolve(to)?);
        if from.is_root || to.is_root {
            return Err(Nak::new(NakError::FileProtected));
        }
        // A regular file renamed over goes with its bytes (unless it is the one moved).
        let moved = fs::symlink_metadata(&from.path).ok();
        let replaced = fs::symlink_metadata(&to.path)
            .ok()
            .filter(|m| m.is_file() && !moved.as_ref().is_some_and(|f| same_file(f, m)));
        fs::rename(&from.path, &to.path).map_err(|e| io_nak(&e))?;
        if let Some(replaced) = replaced {
            self.usage.resized(replaced.len(), 0);
        }
        Ok(Data::EMPTY)
    }

    pub(super) fn crc32(&self, request: &Payload) -> Result<Data, Nak> {
        let target = self.resolve(request)?;
        let mut file = File::open(&target.path).map_err(|e| io_nak(&e))?;
        if !file.metadata().map_err(|e| io_nak(&e))?.is_file() {
            return Err(Nak::errno(EISDIR));
        }
        let mut crc = FtpCrc32::new();
        let mut buf = vec![0u8; 64 * 1024];
        loop {
            match file.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => crc.update(&buf[..n]),
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(io_nak(&e)),
            }
        }
        Ok(Data::truncated(&crc.finish().to_le_bytes()))
    }
}
