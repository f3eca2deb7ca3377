//! The signing timestamp across restarts: `<service.state_directory>/signing-timestamp.json`,
//! `{"version": 1, "timestamp": N}` (N in signing units, 10 us since 2015).
//!
//! The value is the newest timestamp this side has seen, its own or one accepted, so that
//! after a restart no frame recorded before it passes (the floor) and our own timestamps
//! continue above it. It is written atomically (temporary file, fsync, rename, fsync of
//! the directory) every [`SAVE_EVERY`] and at shutdown, off the loop thread while flying:
//! an fsync on an SD card can take longer than a setpoint interval.

use std::fs::{self, File};
use std::io::{Read as _, Write as _};
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;
use std::time::Duration;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::{MAX_TIMESTAMP, start_floor, trusted_timestamp};

/// The file's name in the state directory.
pub const FILE_NAME: &str = "signing-timestamp.json";
/// How often the timestamp is written (the spec asks for at least once a minute).
pub const SAVE_EVERY: Duration = Duration::from_secs(30);
/// The file's format version.
const VERSION: u32 = 1;
/// A larger file is not ours: it is refused without reading it whole.
const MAX_FILE_BYTES: u64 = 4096;

/// Why the persisted timestamp could not be read or written.
#[derive(Debug, Error)]
pub enum StateError {
    /// Reading or writing failed.
    #[error("signing timestamp {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is there but does not hold a timestamp (corrupt, truncated, foreign).
    #[error("signing timestamp {path}: not a timestamp file: {why}")]
    Corrupt {
        /// The file.
        path: String,
        /// What is wrong with it.
        why: String,
    },
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Stored {
    version: u32,
    timestamp: u64,
}

/// The persisted signing timestamp's file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TimestampFile {
    path: PathBuf,
}

impl TimestampFile {
    /// The file in `state_directory`.
    pub fn in_dir(state_directory: &Path) -> Self {
        Self {
            path: state_directory.join(FILE_NAME),
        }
    }

    /// Where it is.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn io(&self, source: std::io::Error) -> StateError {
        StateError::Io {
            path: self.path.display().to_string(),
            source,
        }
    }

    fn corrupt(&self, why: impl Into<String>) -> StateError {
        StateError::Corrupt {
            path: self.path.display().to_string(),
            why: why.into(),
        }
    }

    /// The persisted timestamp; `Ok(None)` when there is no file yet (a first start).
    pub fn load(&self) -> Result<Option<u64>, StateError> {
        let file = match File::open(&self.path) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(self.io(e)),
        };
        let mut bytes = Vec::new();
        file.take(MAX_FILE_BYTES + 1)
            .read_to_end(&mut bytes)
            .map_err(|e| self.io(e))?;
        if bytes.len() as u64 > MAX_FILE_BYTES {
            return Err(self.corrupt(format!("longer than {MAX_FILE_BYTES} bytes")));
        }
        let stored: Stored =
            serde_json::from_slice(&bytes).map_err(|e| self.corrupt(e.to_string()))?;
        if stored.version != VERSION {
            return Err(self.corrupt(format!("version {} (expected {VERSION})", stored.version)));
        }
        if stored.timestamp > MAX_TIMESTAMP {
            return Err(self.corrupt(format!("{} does not fit 48 bits", stored.timestamp)));
        }
        Ok(Some(stored.timestamp))
    }

    /// Writes `timestamp` atomically: a reader (or a restart after a power cut) sees the
    /// old value or the new one, whole.
    pub fn save(&self, timestamp: u64) -> Result<(), StateError> {
        let dir = self.path.parent().unwrap_or(Path::new("."));
        fs::create_dir_all(dir).map_err(|e| self.io(e))?;
        let json = serde_json::to_vec(&Stored {
            version: VERSION,
            timestamp: timestamp.min(MAX_TIMESTAMP),
        })
        .map_err(|e| self.corrupt(e.to_string()))?;
        let tmp = self.path.with_extension("json.tmp");
        let mut f = File::create(&tmp).map_err(|e| self.io(e))?;
        f.write_all(&json).map_err(|e| self.io(e))?;
        f.sync_all().map_err(|e| self.io(e))?;
        drop(f);
        fs::rename(&tmp, &self.path).map_err(|e| self.io(e))?;
        // The rename itself must survive a power cut.
        File::open(dir)
            .and_then(|d| d.sync_all())
            .map_err(|e| self.io(e))
    }

    /// The persisted timestamp, with what happened logged: a missing, unreadable or
    /// corrupt file gives `None` (the floor then comes from the wall clock alone).
    pub fn load_logged(&self, wall_unix: Duration) -> Option<u64> {
        let trusted = trusted_timestamp(wall_unix).is_some();
        match self.load() {
            Ok(Some(t)) => {
                log::info!(
                    "signing: resuming above the persisted timestamp {t} ({})",
                    self.path.display()
                );
                Some(t)
            }
            Ok(None) if trusted => {
                log::info!(
                    "signing: no persisted timestamp at {} (first start): the floor is the wall clock's",
                    self.path.display()
                );
                None
            }
            Ok(None) => {
                log::warn!(
                    "signing: no persisted timestamp at {} and the wall clock is not set: frames recorded earlier are not refused until one is accepted",
                    self.path.display()
                );
                None
            }
            Err(e) => {
                log::error!(
                    "{e}; {}",
                    if trusted {
                        "the floor falls back to the wall clock's"
                    } else {
                        "the wall clock is not set either: frames recorded earlier are not refused until one is accepted"
                    }
                );
                None
            }
        }
    }

    /// Every stream's floor at start from this file and the wall clock (logged).
    pub fn start_floor(&self, wall_unix: Duration) -> u64 {
        start_floor(self.load_logged(wall_unix), wall_unix)
    }
}

/// Writes the timestamp every [`SAVE_EVERY`] from the loop (on a thread of its own) and
/// once more at the end.
#[derive(Debug)]
pub struct TimestampSaver {
    file: TimestampFile,
    next_at: Duration,
    saved: Option<u64>,
    writing: Option<JoinHandle<Result<(), StateError>>>,
}

impl TimestampSaver {
    /// Saves to `file`; the first [`tick`](Self::tick) writes at once.
    pub fn new(file: TimestampFile) -> Self {
        Self {
            file,
            next_at: Duration::ZERO,
            saved: None,
            writing: None,
        }
    }

    /// Called every loop turn with the monotonic time and the timestamp to keep: starts
    /// a write when one is due and none is still running (never waits for one).
    pub fn tick(&mut self, now: Duration, timestamp: u64) {
        if now < self.next_at {
            return;
        }
        if self.writing.as_ref().is_some_and(|w| !w.is_finished()) {
            return;
        }
        self.reap();
        self.next_at = now + SAVE_EVERY;
        if self.saved == Some(timestamp) {
            return;
        }
        let file = self.file.clone();
        self.saved = Some(timestamp);
        let spawned = std::thread::Builder::new()
            .name("signing-timestamp".into())
            .spawn(move || file.save(timestamp));
        match spawned {
            Ok(h) => self.writing = Some(h),
            Err(e) => {
                self.saved = None;
                log::error!("signing timestamp: cannot start its writer: {e}");
            }
        }
    }

    /// The last write: waits for one in flight, then writes `timestamp` here and now.
    pub fn finish(&mut self, timestamp: u64) -> Result<(), StateError> {
        self.reap();
        self.file.save(timestamp)?;
        self.saved = Some(timestamp);
        Ok(())
    }

    /// Joins a finished (or, from `finish`, a running) write and logs its failure.
    fn reap(&mut self) {
        let Some(h) = self.writing.take() else { return };
        match h.join() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                // Written again at the next tick.
                self.saved = None;
                log::error!("{e}");
            }
            Err(_) => {
                self.saved = None;
                log::error!("signing timestamp: its writer panicked");
            }
        }
    }
}

impl Drop for TimestampSaver {
    fn drop(&mut self) {
        // A write in flight is finished, not abandoned half-way (the rename is atomic
        // anyway: this only keeps its error from being lost).
        self.reap();
    }
}
