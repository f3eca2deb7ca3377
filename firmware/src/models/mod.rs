//! The policies the companion can fly, and how a new one becomes active.
//!
//! Layout under the state directory (`service.state_directory`, default
//! `/var/lib/hestia`):
//!
//! ```text
//! models/            the MAVLink FTP root: uploads land here, nothing here is flown
//! active/state.json  which model is active and which was before (written atomically)
//! active/<sha256>.onnx  the active and previous models, copied in whole and fsynced
//! signing-timestamp.json  the MAVLink signing timestamp across restarts (hestia_mavlink::signing::persist)
//! ```
//!
//! Activation ([`store::ModelStore::activate`]) finds the upload by its CRC32, checks it
//! in a child process ([`check`]: memory and time limits, the contract, shapes, a dry run,
//! finite outputs, latency under the view budget), copies it into `active/` (write, fsync,
//! rename), then replaces `state.json` the same way. A `kill -9` at any point leaves
//! `state.json` naming the old model or the new one, each whole.

pub mod check;
pub mod store;
pub mod worker;

use std::path::PathBuf;

use hestia_mavlink::ground::ModelAction;
use serde::{Deserialize, Serialize};

/// A model the store holds.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ActiveModel {
    /// The name it was uploaded as.
    pub name: String,
    /// SHA-256 of the file, lower-case hex.
    pub sha256: String,
    /// Its observation contract version.
    pub contract_version: u32,
    /// Size in bytes.
    pub bytes: u64,
    /// Where the store keeps it (not the upload: that may be overwritten).
    pub path: PathBuf,
}

/// A model action carried out by the program, for the service to answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModelDone {
    /// What was asked.
    pub action: ModelAction,
    /// The active model afterwards, or why the action was refused (the active model is
    /// then untouched).
    pub result: Result<ActiveModel, String>,
}
