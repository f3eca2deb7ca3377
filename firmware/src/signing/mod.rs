//! MAVLink 2 message signing (mavlink.io's "Message Signing"): a 32-byte secret key shared
//! with the ground station; each frame carries a link id, a 48-bit timestamp (10 us units
//! since 2015-01-01) and the first 6 bytes of SHA-256(key, header, payload, CRC, link id,
//! timestamp). A receiver refuses a frame whose signature does not match, or whose
//! timestamp is not newer than the last one of its stream (system, component, link id): a
//! replayed frame.
//!
//! rust-mavlink's own signing sits inside its connection types, which this program does
//! not use (it frames datagrams itself to count malformed input), so signing is done here,
//! over the frame bytes, and pymavlink is the independent peer that proves it.

use std::collections::HashMap;
use std::path::Path;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use thiserror::Error;

/// The signature block: link id (1), timestamp (6), signature (6).
pub const SIGNATURE_LEN: usize = 13;
/// 2015-01-01T00:00:00Z in UNIX seconds: the signing timestamps' epoch.
const EPOCH_2015_S: u64 = 1_420_070_400;
/// A new stream's first timestamp may be this much older than the newest seen (the
/// spec's one minute), in 10 us units.
const NEW_STREAM_SLACK: u64 = 60 * 100_000;
/// Streams remembered (oldest forgotten beyond this).
const MAX_STREAMS: usize = 256;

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

/// Now as a signing timestamp.
pub fn timestamp_now() -> u64 {
    let unix = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or(Duration::ZERO);
    timestamp_at(unix)
}

/// A UNIX time as a signing timestamp (0 before 2015: the counter still increases).
pub fn timestamp_at(unix: Duration) -> u64 {
    let since = unix.saturating_sub(Duration::from_secs(EPOCH_2015_S));
    (since.as_micros() / 10) as u64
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
        Self {
            key,
            link_id,
            last: 0,
        }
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

/// Frames a keyed link refused, by why.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct SigningCounts {
    /// Unsigned frames of a message that must be signed (commands, FTP).
    pub unsigned: u64,
    /// MAVLink 1 frames (they cannot be signed).
    pub mavlink1: u64,
    /// Signatures that did not match (wrong key, altered frame).
    pub bad_signature: u64,
    /// Timestamps not newer than their stream's: replays.
    pub replayed: u64,
}

impl SigningCounts {
    /// All refusals.
    pub fn total(&self) -> u64 {
        self.unsigned + self.mavlink1 + self.bad_signature + self.replayed
    }
}

/// Why a signed frame was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SignatureFault {
    /// The signature does not match (wrong key, or the frame was altered).
    Mismatch,
    /// The timestamp is not newer than its stream's last: a replay.
    Replayed,
}

/// Checks incoming signed frames.
#[derive(Debug, Clone)]
pub struct Verifier {
    key: SigningKey,
    streams: HashMap<(u8, u8, u8), u64>,
    newest: u64,
}

impl Verifier {
    /// Checks against `key`.
    pub fn new(key: SigningKey) -> Self {
        Self {
            key,
            streams: HashMap::new(),
            newest: 0,
        }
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
        match self.streams.get(&stream) {
            Some(&last) if ts <= last => return Err(SignatureFault::Replayed),
            None if ts + NEW_STREAM_SLACK < self.newest => return Err(SignatureFault::Replayed),
            _ => {}
        }
        if self.streams.len() >= MAX_STREAMS && !self.streams.contains_key(&stream) {
            // Forget the stalest stream; its next frame then meets the new-stream rule.
            if let Some(k) = self
                .streams
                .iter()
                .min_by_key(|(_, t)| **t)
                .map(|(k, _)| *k)
            {
                self.streams.remove(&k);
            }
        }
        self.streams.insert(stream, ts);
        self.newest = self.newest.max(ts);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key() -> SigningKey {
        SigningKey::from_passphrase("hestia")
    }

    fn signed(signer: &mut Signer, body: &[u8], ts: u64) -> Vec<u8> {
        let mut f = body.to_vec();
        signer.sign(&mut f, ts);
        f
    }

    #[test]
    fn a_signed_frame_verifies_once() {
        let mut s = Signer::new(key(), 3);
        let body = [0xFDu8, 1, 1, 0, 7, 255, 190, 0, 0, 0, 42, 0x12, 0x34];
        let f = signed(&mut s, &body, 1_000);
        assert_eq!(f.len(), body.len() + SIGNATURE_LEN);
        let mut v = Verifier::new(key());
        assert_eq!(v.check(&f, 255, 190), Ok(()));
        assert_eq!(v.check(&f, 255, 190), Err(SignatureFault::Replayed));
        let next = signed(&mut s, &body, 1_000);
        assert_eq!(
            v.check(&next, 255, 190),
            Ok(()),
            "the signer's clock moved on"
        );
    }

    #[test]
    fn wrong_keys_and_altered_frames_are_refused() {
        let mut s = Signer::new(SigningKey::from_passphrase("other"), 0);
        let body = [0xFDu8, 1, 1, 0, 7, 255, 190, 0, 0, 0, 42, 0x12, 0x34];
        let f = signed(&mut s, &body, 5);
        let mut v = Verifier::new(key());
        assert_eq!(v.check(&f, 255, 190), Err(SignatureFault::Mismatch));
        let mut s = Signer::new(key(), 0);
        let mut f = signed(&mut s, &body, 5);
        f[10] ^= 1;
        assert_eq!(v.check(&f, 255, 190), Err(SignatureFault::Mismatch));
        assert_eq!(v.check(&f[..10], 255, 190), Err(SignatureFault::Mismatch));
    }

    #[test]
    fn a_new_stream_far_in_the_past_is_a_replay() {
        let mut v = Verifier::new(key());
        let body = [0xFDu8, 1, 1, 0, 7, 1, 1, 0, 0, 0, 42, 0x12, 0x34];
        let f = signed(&mut Signer::new(key(), 0), &body, 10_000_000);
        assert_eq!(v.check(&f, 1, 1), Ok(()));
        let old = signed(&mut Signer::new(key(), 1), &body, 10);
        assert_eq!(v.check(&old, 1, 1), Err(SignatureFault::Replayed));
    }

    #[test]
    fn key_files_are_hex_or_raw() {
        let d = tempfile::tempdir().unwrap();
        let hex = d.path().join("hex");
        std::fs::write(&hex, format!("{}\n", "0a".repeat(32))).unwrap();
        assert_eq!(SigningKey::load(&hex).unwrap(), SigningKey::new([0x0a; 32]));
        let raw = d.path().join("raw");
        std::fs::write(&raw, [7u8; 32]).unwrap();
        assert_eq!(SigningKey::load(&raw).unwrap(), SigningKey::new([7; 32]));
        let bad = d.path().join("bad");
        std::fs::write(&bad, "short").unwrap();
        assert!(matches!(SigningKey::load(&bad), Err(KeyError::Format(_))));
        assert_eq!(format!("{:?}", key()), "SigningKey(..)");
    }

    #[test]
    fn timestamps_count_from_2015_in_10_us() {
        assert_eq!(timestamp_at(Duration::from_secs(EPOCH_2015_S + 1)), 100_000);
        assert_eq!(timestamp_at(Duration::ZERO), 0);
    }
}
