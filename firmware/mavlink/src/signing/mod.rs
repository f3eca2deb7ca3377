//! MAVLink 2 message signing (mavlink.io's "Message Signing"): a 32-byte secret key shared
//! with the ground station; each frame carries a link id, a 48-bit timestamp (10 us units
//! since 2015-01-01) and the first 6 bytes of SHA-256(key, header, payload, CRC, link id,
//! timestamp). A receiver refuses a frame whose signature does not match, or whose
//! timestamp is not newer than the last one of its stream (system, component, link id): a
//! replayed frame.
//!
//! Across restarts ([`persist`]): the newest timestamp (ours or one accepted) is written
//! under the state directory; on start every stream's floor is that value, or the wall
//! clock less [`WALL_FLOOR_SLACK`] when the wall clock is trustworthy, whichever is
//! higher, and our own timestamps continue above it. A frame more than [`FUTURE_BOUND`]
//! ahead of the wall clock (or of the newest accepted) is refused, so one bad clock cannot
//! lock every later stream out.
//!
//! rust-mavlink's own signing sits inside its connection types, which this program does
//! not use (it frames datagrams itself to count malformed input), so signing is done here,
//! over the frame bytes, and pymavlink is the independent peer that proves it.

pub mod persist;

use std::collections::HashMap;
use std::path::Path;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use sha2::{Digest, Sha256};
use thiserror::Error;

/// The signature block: link id (1), timestamp (6), signature (6).
pub const SIGNATURE_LEN: usize = 13;
/// 2015-01-01T00:00:00Z in UNIX seconds: the signing timestamps' epoch.
const EPOCH_2015_S: u64 = 1_420_070_400;
/// A new stream's first timestamp may be this much older than the newest seen (the
/// spec's one minute), in 10 us units.
const NEW_STREAM_SLACK: u64 = 60 * 100_000;
/// Streams remembered (the stalest forgotten beyond this): only frames with a good
/// signature make streams, but a key holder (or a bug) must not grow memory without bound.
pub const MAX_STREAMS: usize = 256;
/// A stream silent this long (in signing time) is forgotten, 10 minutes in 10 us units.
const STREAM_TTL: u64 = 10 * 60 * 100_000;
/// On start the floor is the wall clock less this (when the wall clock is trustworthy):
/// a ground station's clock may lag ours a little. 60 s, in 10 us units.
pub const WALL_FLOOR_SLACK: u64 = 60 * 100_000;
/// A frame further than this ahead of the wall clock (or the newest accepted) is
/// refused: 60 s, in 10 us units.
pub const FUTURE_BOUND: u64 = 60 * 100_000;
/// The largest timestamp the 6-byte field holds.
pub const MAX_TIMESTAMP: u64 = (1 << 48) - 1;
/// A wall clock before this (2024-01-01T00:00:00Z, UNIX seconds) is not trusted: a
/// board without a real-time clock boots near 1970 (or 2000) until NTP or GPS sets it.
const TRUSTED_AFTER_S: u64 = 1_704_067_200;

/// Why a key could not be loaded.
#[derive(Debug, Error)]
pub enum KeyError {
    /// The file could not be read.
    #[error("signing key {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// Neither 64 hex digits nor 32 raw bytes.
    #[error("signing key {0}: expected 64 hex digits (or 32 raw bytes)")]
    Format(String),
}

/// A 32-byte signing key.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey([u8; 32]);

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never log the secret.
        f.write_str("SigningKey(..)")
    }
}

impl SigningKey {
    /// A key from its bytes.
    pub fn new(bytes: [u8; 32]) -> Self {
        Self(bytes)
    }

    /// The key of a passphrase, as MAVProxy's `signing setup` and pymavlink derive it
    /// (SHA-256 of the text).
    pub fn from_passphrase(text: &str) -> Self {
        Self(Sha256::digest(text.as_bytes()).into())
    }

    /// Reads a key file: 64 hex digits (whitespace around them ignored) or 32 raw bytes.
    pub fn load(path: &Path) -> Result<Self, KeyError> {
        let bytes = std::fs::read(path).map_err(|source| KeyError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&bytes).ok_or_else(|| KeyError::Format(path.display().to_string()))
    }

    fn parse(bytes: &[u8]) -> Option<Self> {
        if let Ok(text) = std::str::from_utf8(bytes) {
            let t = text.trim();
            if t.len() == 64 && t.bytes().all(|b| b.is_ascii_hexdigit()) {
                let mut key = [0u8; 32];
                for (i, k) in key.iter_mut().enumerate() {
                    *k = u8::from_str_radix(&t[2 * i..2 * i + 2], 16).ok()?;
                }
                return Some(Self(key));
            }
        }
        <[u8; 32]>::try_from(bytes).ok().map(Self)
    }

    /// The 6-byte signature of `signed_part` (the frame from its start byte through the
    /// link id and timestamp).
    fn signature(&self, signed_part: &[u8]) -> [u8; 6] {
        let mut h = Sha256::new();
        h.update(self.0);
        h.update(signed_part);
        let d = h.finalize();
        [d[0], d[1], d[2], d[3], d[4], d[5]]
    }
}

/// The wall clock (UNIX time). Read only at the edges (the link, the program's start):
/// the logic here takes the time as an argument.
pub fn wall_now() -> Duration {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or(Duration::ZERO)
}

/// Now as a signing timestamp.
pub fn timestamp_now() -> u64 {
    timestamp_at(wall_now())
}

/// A UNIX time as a signing timestamp (0 before 2015: the counter still increases).
pub fn timestamp_at(unix: Duration) -> u64 {
    let since = unix.saturating_sub(Duration::from_secs(EPOCH_2015_S));
    ((since.as_micros() / 10) as u64).min(MAX_TIMESTAMP)
}

/// The wall clock `unix` as a signing timestamp when it can be believed (after
/// 2024-01-01), else `None`.
pub fn trusted_timestamp(unix: Duration) -> Option<u64> {
    (unix.as_secs() >= TRUSTED_AFTER_S).then(|| timestamp_at(unix))
}

/// Every stream's floor at start: the persisted timestamp, or the trustworthy wall clock
/// less [`WALL_FLOOR_SLACK`], whichever is higher (0 with neither).
pub fn start_floor(persisted: Option<u64>, wall_unix: Duration) -> u64 {
    let wall = trusted_timestamp(wall_unix).map_or(0, |w| w.saturating_sub(WALL_FLOOR_SLACK));
    persisted.unwrap_or(0).max(wall).min(MAX_TIMESTAMP)
}

/// Signs outgoing frames.
#[derive(Debug, Clone)]
pub struct Signer {
    key: SigningKey,
    link_id: u8,
    last: u64,
}

impl Signer {
    /// Signs as `link_id` with `key`.
    pub fn new(key: SigningKey, link_id: u8) -> Self {
        Self::resume(key, link_id, 0)
    }

    /// Signs as `link_id` with `key`, every timestamp above `after` (the persisted one):
    /// ours never go backwards across a restart, whatever the wall clock says.
    pub fn resume(key: SigningKey, link_id: u8, after: u64) -> Self {
        Self {
            key,
            link_id,
            last: after.min(MAX_TIMESTAMP),
        }
    }

    /// The last timestamp signed (or the one resumed above).
    pub fn last(&self) -> u64 {
        self.last
    }

    /// Appends the signature block to `frame`, an unsigned-layout MAVLink 2 frame whose
    /// incompatibility flags already say "signed" and whose CRC covers them. Timestamps
    /// strictly increase, whatever the wall clock does.
    pub fn sign(&mut self, frame: &mut Vec<u8>, now: u64) {
        self.last = now.max(self.last + 1);
        frame.push(self.link_id);
        frame.extend_from_slice(&self.last.to_le_bytes()[..6]);
        let sig = self.key.signature(frame);
        frame.extend_from_slice(&sig);
    }
}

/// Counted here, reported in the `HESTIA_RESULT` line: the report crate owns the type.
pub use hestia_report::SigningCounts;

/// Why a signed frame was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SignatureFault {
    /// The signature does not match (wrong key, or the frame was altered).
    Mismatch,
    /// The timestamp is not newer than its stream's last, or than the floor: a replay.
    Replayed,
    /// The timestamp is more than [`FUTURE_BOUND`] ahead of the wall clock and of the
    /// newest accepted.
    Future,
}

/// Checks incoming signed frames.
#[derive(Debug, Clone)]
pub struct Verifier {
    key: SigningKey,
    streams: HashMap<(u8, u8, u8), u64>,
    /// Every frame's timestamp must exceed this: the start floor, raised to the last
    /// timestamp of each stream forgotten (so forgetting never reopens a replay).
    floor: u64,
    /// The newest timestamp accepted, at least the floor.
    newest: u64,
    /// Whether `newest` is a frame's (not only the floor): then it is a clock reading.
    heard: bool,
    /// The wall clock as a signing timestamp, when trustworthy (the link sets it).
    wall: Option<u64>,
}

impl Verifier {
    /// Checks against `key`, with no floor (no persisted state).
    pub fn new(key: SigningKey) -> Self {
        Self::resume(key, 0)
    }

    /// Checks against `key`; every stream's first frame must be newer than `floor`
    /// (see [`start_floor`]).
    pub fn resume(key: SigningKey, floor: u64) -> Self {
        Self {
            key,
            streams: HashMap::new(),
            floor,
            newest: floor,
            heard: false,
            wall: None,
        }
    }

    /// Tells the time: the wall clock as a signing timestamp when trustworthy (see
    /// [`trusted_timestamp`]). Without one, the first frame accepted sets the reference
    /// that later frames are held to (the spec's behaviour).
    pub fn set_wall(&mut self, wall: Option<u64>) {
        self.wall = wall;
    }

    /// The newest timestamp accepted (at least the start floor): what to persist.
    pub fn newest(&self) -> u64 {
        self.newest
    }

    /// Streams remembered.
    pub fn streams(&self) -> usize {
        self.streams.len()
    }

    /// Checks one whole signed frame (`frame` ends with the 13-byte block) from `system`
    /// / `component`; a good frame advances its stream's timestamp.
    pub fn check(&mut self, frame: &[u8], system: u8, component: u8) -> Result<(), SignatureFault> {
        if frame.len() < SIGNATURE_LEN + 12 {
            return Err(SignatureFault::Mismatch);
        }
        let (signed_part, sig) = frame.split_at(frame.len() - 6);
        if self.key.signature(signed_part) != sig {
            return Err(SignatureFault::Mismatch);
        }
        let block = &frame[frame.len() - SIGNATURE_LEN..];
        let link = block[0];
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&block[1..7]);
        let ts = u64::from_le_bytes(ts);
        let stream = (system, component, link);
        if ts <= self.floor {
            return Err(SignatureFault::Replayed);
        }
        match self.streams.get(&stream) {
            Some(&last) if ts <= last => return Err(SignatureFault::Replayed),
            None if ts + NEW_STREAM_SLACK < self.newest => return Err(SignatureFault::Replayed),
            _ => {}
        }
        // Refused before it can raise `newest`: a far-future frame would otherwise
        // make every later stream's first frame look like a replay.
        let reference = self.wall.max(self.heard.then_some(self.newest));
        if reference.is_some_and(|r| ts > r.saturating_add(FUTURE_BOUND)) {
            return Err(SignatureFault::Future);
        }
        if !self.streams.contains_key(&stream) {
            self.make_room(ts);
        }
        self.streams.insert(stream, ts);
        self.newest = self.newest.max(ts);
        self.heard = true;
        Ok(())
    }

    /// Before a new stream at `ts`: forgets streams silent for [`STREAM_TTL`], and the
    /// stalest beyond [`MAX_STREAMS`], raising the floor to what each had reached.
    fn make_room(&mut self, ts: u64) {
        let cutoff = self.newest.max(ts).saturating_sub(STREAM_TTL);
        let mut floor = self.floor;
        self.streams.retain(|_, t| {
            let keep = *t >= cutoff;
            if !keep {
                floor = floor.max(*t);
            }
            keep
        });
        if self.streams.len() >= MAX_STREAMS
            && let Some((k, t)) = self
                .streams
                .iter()
                .min_by_key(|(_, t)| **t)
                .map(|(k, t)| (*k, *t))
        {
            self.streams.remove(&k);
            floor = floor.max(t);
        }
        self.floor = floor;
    }
}

#[cfg(test)]
mod tests;
