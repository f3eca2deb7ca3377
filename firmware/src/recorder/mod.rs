//! The flight recorder: every mission in one MCAP file (`recorder.directory`), which
//! Foxglove opens without configuration.
//!
//! The flight loop hands [`Record`]s to [`Recorder::record`], which never blocks: a bounded
//! queue feeds a writer thread ([`writer`]), and a full queue drops the record and counts
//! it. Past the size cap or under the free-disk floor the recorder stops, says so (log and
//! the file's last event) and the vehicle flies on.

pub mod cloud;
pub mod read;
pub mod record;
pub mod schema;
pub mod writer;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::{SystemTime, UNIX_EPOCH};

pub use read::{ReadError, RecordedCapture, Recording, Step};
pub use record::{CaptureRecord, ExactPose, ExactView, Level, PlanRecord, Record};

/// Records queued at most (a whole view's records fit many times over).
const QUEUE: usize = 256;

/// Where and how much to record.
#[derive(Debug, Clone, PartialEq)]
pub struct RecorderSettings {
    /// One `mission-<unix s>-<n>.mcap` per mission here.
    pub directory: PathBuf,
    /// A file stops growing past this many bytes of payload.
    pub max_bytes: u64,
    /// Recording stops when the disk has less free than this.
    pub min_free_bytes: u64,
    /// The end-of-mission cloud (`None`: none).
    pub cloud: Option<cloud::CloudSettings>,
}

/// What the recorder is doing.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Status {
    /// No mission recorded yet.
    Idle,
    /// Writing this file.
    Recording(PathBuf),
    /// Stopped, and why (the mission flies on).
    Stopped(String),
}

mod shared {
    use std::sync::atomic::{AtomicU64, Ordering};
    use std::sync::{Arc, Mutex};

    /// The writer's status, readable from the loop.
    #[derive(Debug, Clone)]
    pub struct Status {
        status: Arc<Mutex<super::Status>>,
        bytes: Arc<AtomicU64>,
    }

    impl Status {
        pub fn new() -> Self {
            Self {
                status: Arc::new(Mutex::new(super::Status::Idle)),
                bytes: Arc::new(AtomicU64::new(0)),
            }
        }
        pub fn set(&self, s: super::Status) {
            if let Ok(mut g) = self.status.lock() {
                *g = s;
            }
        }
        pub fn get(&self) -> super::Status {
            self.status
                .lock()
                .map(|g| g.clone())
                .unwrap_or(super::Status::Idle)
        }
        pub fn set_bytes(&self, b: u64) {
            self.bytes.store(b, Ordering::Relaxed);
        }
        pub fn bytes(&self) -> u64 {
            self.bytes.load(Ordering::Relaxed)
        }
    }
}

/// A record with its wall-clock time (MCAP log time, ns since the UNIX epoch).
#[derive(Debug)]
struct Stamped {
    t_ns: u64,
    record: Record,
}

/// The recorder's handle on the flight loop's side.
#[derive(Debug)]
pub struct Recorder {
    tx: Option<SyncSender<Stamped>>,
    dropped: Arc<AtomicU64>,
    status: shared::Status,
    thread: Option<JoinHandle<()>>,
}

impl Recorder {
    /// Starts the writer thread.
    pub fn start(settings: RecorderSettings) -> Self {
        let (tx, rx) = sync_channel(QUEUE);
        let status = shared::Status::new();
        let s = status.clone();
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || {
                crate::priority::lower_this_thread("recorder");
                writer::run(rx, settings, s)
            })
            .map_err(|e| log::error!("recorder thread: {e}: not recording"))
            .ok();
        Self {
            tx: thread.as_ref().map(|_| tx),
            dropped: Arc::new(AtomicU64::new(0)),
            status,
            thread,
        }
    }

    /// Queues `record` (stamped now); a full queue drops it and counts it.
    pub fn record(&self, record: Record) {
        let Some(tx) = &self.tx else { return };
        let t_ns = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        match tx.try_send(Stamped { t_ns, record }) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Records dropped because the writer fell behind.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// What the writer is doing.
    pub fn status(&self) -> Status {
        self.status.get()
    }

    /// Payload bytes in the current file.
    pub fn bytes(&self) -> u64 {
        self.status.bytes()
    }
}

impl Drop for Recorder {
    /// Closes the queue and waits for the writer to finish its file.
    fn drop(&mut self) {
        self.tx = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests;
