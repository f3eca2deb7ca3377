//! The model store: the active model, the previous one for rollback, and the atomic swap
//! between them (see the module above for the layout).

use std::fs::{self, File};
use std::io::{Read as _, Write as _};
use std::path::{Path, PathBuf};

use hestia_mavlink::ftp::FtpCrc32;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::ActiveModel;
use super::check::Checked;

const STATE_FILE: &str = "state.json";
const INCOMING: &str = ".incoming.tmp";
const STATE_TMP: &str = ".state.json.tmp";

/// The steps of an activation, in order (a test kills the program at each).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    /// The upload is being copied into the store.
    Copy,
    /// The copy is being checked in a child process.
    Check,
    /// The checked copy is renamed to its final name.
    Place,
    /// The new state is being written.
    Commit,
}

/// Which model is active and which was before.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
struct State {
    active: Option<ActiveModel>,
    previous: Option<ActiveModel>,
}

/// The store.
#[derive(Debug)]
pub struct ModelStore {
    uploads: PathBuf,
    dir: PathBuf,
    state: State,
}

impl ModelStore {
    /// Opens (creating) the store under `state_dir`: `models/` for uploads, `active/` for
    /// the store. Leftovers of an interrupted activation are removed; a state file that
    /// does not parse, or names a file whose SHA-256 no longer matches, is logged and
    /// left out (the configured model flies), never fatal.
    pub fn open(state_dir: &Path) -> std::io::Result<Self> {
        let uploads = state_dir.join("models");
        let dir = state_dir.join("active");
        fs::create_dir_all(&uploads)?;
        fs::create_dir_all(&dir)?;
        let mut store = Self {
            uploads,
            dir,
            state: State::default(),
        };
        store.state = store.read_state();
        store.collect_garbage();
        Ok(store)
    }

    fn read_state(&self) -> State {
        let path = self.dir.join(STATE_FILE);
        let text = match fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return State::default(),
            Err(e) => {
                log::error!("model store: cannot read {}: {e}", path.display());
                return State::default();
            }
        };
        let mut state: State = match serde_json::from_str(&text) {
            Ok(s) => s,
            Err(e) => {
                log::error!(
                    "model store: {} does not parse ({e}): no active model",
                    path.display()
                );
                return State::default();
            }
        };
        let whole = |m: &Option<ActiveModel>| {
            m.as_ref()
                .is_some_and(|m| sha256_of(&m.path).is_ok_and(|h| h == m.sha256))
        };
        if state.active.is_some() && !whole(&state.active) {
            log::error!(
                "model store: the active model's file does not match its SHA-256: using the previous one"
            );
            let previous = state.previous.take();
            state.active = previous.filter(|p| whole(&Some(p.clone())));
        }
        if !whole(&state.previous) {
            state.previous = None;
        }
        state
    }

    /// Removes the temporary files of an interrupted activation and the model files the
    /// state no longer names.
    fn collect_garbage(&self) {
        let keep: Vec<&Path> = [&self.state.active, &self.state.previous]
            .into_iter()
            .flatten()
            .map(|m| m.path.as_path())
            .collect();
        let Ok(entries) = fs::read_dir(&self.dir) else {
            return;
        };
        for e in entries.flatten() {
            let p = e.path();
            let name = e.file_name();
            if name == STATE_FILE || keep.contains(&p.as_path()) {
                continue;
            }
            if let Err(err) = fs::remove_file(&p) {
                log::warn!("model store: cannot remove {}: {err}", p.display());
            }
        }
    }

    /// The uploads directory (the FTP root).
    pub fn uploads(&self) -> &Path {
        &self.uploads
    }

    /// The active model, if one was activated.
    pub fn active(&self) -> Option<&ActiveModel> {
        self.state.active.as_ref()
    }

    /// The model a rollback would restore.
    pub fn previous(&self) -> Option<&ActiveModel> {
        self.state.previous.as_ref()
    }

    /// Activates the upload whose CRC32 is `crc32`, checked by `check`. On any failure the
    /// active model is untouched. `at` is told each step before it starts.
    pub fn activate(
        &mut self,
        crc32: u32,
        check: impl FnOnce(&Path) -> Result<Checked, String>,
        mut at: impl FnMut(Step),
    ) -> Result<ActiveModel, String> {
        let upload = self.find_upload(crc32)?;
        let name = upload
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let incoming = self.dir.join(INCOMING);
        at(Step::Copy);
        // Check and keep the copy, not the upload: an FTP client may rewrite the upload
        // while this runs.
        let (copied_crc, sha256, bytes) =
            copy_synced(&upload, &incoming).map_err(|e| format!("copying {name}: {e}"))?;
        let result = (|| {
            if copied_crc != crc32 {
                return Err(format!("{name} changed during activation"));
            }
            at(Step::Check);
            let checked = check(&incoming)?;
            let path = self.dir.join(format!("{sha256}.onnx"));
            at(Step::Place);
            fs::rename(&incoming, &path).map_err(|e| format!("placing the model: {e}"))?;
            sync_dir(&self.dir).map_err(|e| format!("placing the model: {e}"))?;
            Ok(ActiveModel {
                name,
                sha256,
                contract_version: checked.contract_version,
                bytes,
                path,
            })
        })();
        let model = match result {
            Ok(m) => m,
            Err(e) => {
                let _ = fs::remove_file(&incoming);
                return Err(e);
            }
        };
        if self
            .state
            .active
            .as_ref()
            .is_some_and(|a| a.sha256 == model.sha256)
        {
            return Ok(model);
        }
        let next = State {
            previous: self.state.active.clone(),
            active: Some(model.clone()),
        };
        at(Step::Commit);
        self.commit(next)?;
        Ok(model)
    }

    /// Makes the previous model active again (the current one becomes the previous).
    pub fn rollback(&mut self) -> Result<ActiveModel, String> {
        let previous = self
            .state
            .previous
            .clone()
            .ok_or_else(|| "no previous model to roll back to".to_string())?;
        let next = State {
            active: Some(previous.clone()),
            previous: self.state.active.clone(),
        };
        self.commit(next)?;
        Ok(previous)
    }

    /// Writes `next` as the state (temporary file, fsync, rename, fsync of the directory),
    /// then adopts it.
    fn commit(&mut self, next: State) -> Result<(), String> {
        let io = |e: std::io::Error| format!("writing the model state: {e}");
        let json = serde_json::to_vec_pretty(&next).map_err(|e| e.to_string())?;
        let tmp = self.dir.join(STATE_TMP);
        let mut f = File::create(&tmp).map_err(io)?;
        f.write_all(&json).map_err(io)?;
        f.sync_all().map_err(io)?;
        drop(f);
        fs::rename(&tmp, self.dir.join(STATE_FILE)).map_err(io)?;
        sync_dir(&self.dir).map_err(io)?;
        self.state = next;
        self.collect_garbage();
        Ok(())
    }

    /// The one regular file directly in the uploads directory with this CRC32.
    fn find_upload(&self, crc32: u32) -> Result<PathBuf, String> {
        let entries = fs::read_dir(&self.uploads).map_err(|e| format!("reading uploads: {e}"))?;
        let mut found = Vec::new();
        for e in entries.flatten() {
            let p = e.path();
            // Regular files only: a symlink could point anywhere.
            if !e.file_type().is_ok_and(|t| t.is_file()) {
                continue;
            }
            if crc32_of(&p).is_ok_and(|c| c == crc32) {
                found.push(p);
            }
        }
        match found.len() {
            0 => Err(format!("no upload with CRC32 {crc32:08x}")),
            1 => Ok(found.remove(0)),
            n => Err(format!("{n} uploads with CRC32 {crc32:08x}")),
        }
    }
}

/// Feeds a file to `f` in 64 KiB pieces; its size.
fn each_chunk(
    path: &Path,
    mut f: impl FnMut(&[u8]) -> std::io::Result<()>,
) -> std::io::Result<u64> {
    let mut src = File::open(path)?;
    let mut buf = vec![0u8; 1 << 16];
    let mut bytes = 0u64;
    loop {
        let n = src.read(&mut buf)?;
        if n == 0 {
            return Ok(bytes);
        }
        f(&buf[..n])?;
        bytes += n as u64;
    }
}

/// Copies `from` to `to` (fsynced), returning the copy's CRC32, SHA-256 (hex) and size.
fn copy_synced(from: &Path, to: &Path) -> std::io::Result<(u32, String, u64)> {
    let mut dst = File::create(to)?;
    let mut crc = FtpCrc32::new();
    let mut sha = Sha256::new();
    let bytes = each_chunk(from, |piece| {
        crc.update(piece);
        sha.update(piece);
        dst.write_all(piece)
    })?;
    dst.sync_all()?;
    Ok((crc.finish(), hex(&sha.finalize()), bytes))
}

/// The CRC32 MAVLink FTP's CalcFileCRC32 answers with (see [`hestia_mavlink::ftp::crc`]) of a file.
pub fn crc32_of(path: &Path) -> std::io::Result<u32> {
    let mut crc = FtpCrc32::new();
    each_chunk(path, |piece| {
        crc.update(piece);
        Ok(())
    })?;
    Ok(crc.finish())
}

/// SHA-256 (hex) of a file.
pub fn sha256_of(path: &Path) -> std::io::Result<String> {
    let mut sha = Sha256::new();
    each_chunk(path, |piece| {
        sha.update(piece);
        Ok(())
    })?;
    Ok(hex(&sha.finalize()))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Makes a rename in `dir` durable.
fn sync_dir(dir: &Path) -> std::io::Result<()> {
    File::open(dir)?.sync_all()
}

#[cfg(test)]
mod tests {
    use super::*;
    use hestia_mavlink::ftp::ftp_crc32;

    fn checked() -> Result<Checked, String> {
        Ok(Checked {
            contract_version: 3,
            latency_ms: 1.0,
        })
    }

    fn upload(store: &ModelStore, name: &str, bytes: &[u8]) -> u32 {
        fs::write(store.uploads().join(name), bytes).unwrap();
        ftp_crc32(bytes)
    }

    #[test]
    fn activation_swaps_and_rollback_restores() {
        let d = tempfile::tempdir().unwrap();
        let mut s = ModelStore::open(d.path()).unwrap();
        assert!(s.active().is_none());
        let a = upload(&s, "a.onnx", b"model a");
        let ma = s.activate(a, |_| checked(), |_| {}).unwrap();
        assert_eq!(ma.name, "a.onnx");
        assert_eq!(ma.sha256, hex(&Sha256::digest(b"model a")));
        let b = upload(&s, "b.onnx", b"model b");
        let mb = s.activate(b, |_| checked(), |_| {}).unwrap();
        assert_eq!(s.active(), Some(&mb));
        assert_eq!(s.previous(), Some(&ma));
        // The store survives a restart.
        let mut s = ModelStore::open(d.path()).unwrap();
        assert_eq!(s.active(), Some(&mb));
        assert_eq!(s.rollback().unwrap(), ma);
        assert_eq!(s.active(), Some(&ma));
        // The uploads may go: the store keeps its own copies.
        fs::remove_file(s.uploads().join("a.onnx")).unwrap();
        let s = ModelStore::open(d.path()).unwrap();
        assert_eq!(sha256_of(&s.active().unwrap().path).unwrap(), ma.sha256);
    }

    #[test]
    fn refusals_leave_the_active_model_untouched() {
        let d = tempfile::tempdir().unwrap();
        let mut s = ModelStore::open(d.path()).unwrap();
        let a = upload(&s, "a.onnx", b"model a");
        let ma = s.activate(a, |_| checked(), |_| {}).unwrap();
        let bad = upload(&s, "bad.onnx", b"not a model");
        let e = s
            .activate(bad, |_| Err("not a valid ONNX model".into()), |_| {})
            .unwrap_err();
        assert!(e.contains("ONNX"), "{e}");
        assert!(
            s.activate(0x1234_5678, |_| checked(), |_| {})
                .unwrap_err()
                .contains("no upload")
        );
        assert!(s.rollback().unwrap_err().contains("no previous"));
        assert_eq!(s.active(), Some(&ma));
        let files: Vec<_> = fs::read_dir(d.path().join("active"))
            .unwrap()
            .flatten()
            .collect();
        assert_eq!(
            files.len(),
            2,
            "state and one model, no leftovers: {files:?}"
        );
    }

    #[test]
    fn an_interrupted_activation_leaves_old_or_new() {
        // Each step "crashes" (the closure panics, like a kill at that point); reopening
        // finds the old model whole.
        for crash_at in [Step::Copy, Step::Check, Step::Place, Step::Commit] {
            let d = tempfile::tempdir().unwrap();
            let mut s = ModelStore::open(d.path()).unwrap();
            let a = upload(&s, "a.onnx", b"model a");
            let ma = s.activate(a, |_| checked(), |_| {}).unwrap();
            let b = upload(&s, "b.onnx", b"model b, longer");
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                let _ = s.activate(
                    b,
                    |_| checked(),
                    |step| {
                        if step == crash_at {
                            panic!("killed at {step:?}");
                        }
                    },
                );
            }));
            assert!(r.is_err());
            let s = ModelStore::open(d.path()).unwrap();
            assert_eq!(s.active(), Some(&ma), "{crash_at:?}");
            let files = fs::read_dir(d.path().join("active")).unwrap().count();
            assert_eq!(files, 2, "{crash_at:?}: leftovers collected");
        }
    }

    #[test]
    fn a_tampered_store_falls_back() {
        let d = tempfile::tempdir().unwrap();
        let mut s = ModelStore::open(d.path()).unwrap();
        let ma = s
            .activate(upload(&s, "a.onnx", b"model a"), |_| checked(), |_| {})
            .unwrap();
        let mb = s
            .activate(upload(&s, "b.onnx", b"model b"), |_| checked(), |_| {})
            .unwrap();
        fs::write(&mb.path, b"bit rot").unwrap();
        let s = ModelStore::open(d.path()).unwrap();
        assert_eq!(s.active(), Some(&ma));
        fs::write(d.path().join("active").join(STATE_FILE), b"{ not json").unwrap();
        let s = ModelStore::open(d.path()).unwrap();
        assert!(s.active().is_none());
    }

    #[test]
    fn symlinked_uploads_are_not_candidates() {
        let d = tempfile::tempdir().unwrap();
        let s = ModelStore::open(d.path()).unwrap();
        let outside = d.path().join("outside.onnx");
        fs::write(&outside, b"secret").unwrap();
        std::os::unix::fs::symlink(&outside, s.uploads().join("link.onnx")).unwrap();
        let mut s = s;
        let e = s
            .activate(ftp_crc32(b"secret"), |_| checked(), |_| {})
            .unwrap_err();
        assert!(e.contains("no upload"), "{e}");
    }
}
