//! The counts a report holds: plain data, counted by the firmware (the guard, the MAVLink
//! parser, signing, telemetry) and summed into the report at a mission's end.

use serde::{Deserialize, Serialize};

/// What the guard had to change, counted over the mission.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct GuardStats {
    /// Setpoints built.
    pub built: u64,
    /// Targets that were not finite (replaced by the vehicle's position / yaw).
    pub non_finite: u64,
    /// Targets farther than the step limit (shortened).
    pub step_limited: u64,
    /// Targets outside the safe box (clamped).
    pub box_clamped: u64,
    /// Setpoints built while the vehicle was outside the safe box (the way back in counted
    /// against the step).
    #[serde(default)]
    pub outside_box: u64,
}

/// Malformed input seen on the MAVLink socket.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MalformedCounts {
    /// Bytes that start no frame (noise between or instead of frames).
    pub junk_bytes: u64,
    /// Frames whose checksum does not match.
    pub bad_crc: u64,
    /// Frames cut off by the end of the datagram.
    pub truncated: u64,
    /// Frames with incompatibility flags this program does not support.
    pub bad_header: u64,
    /// Frames of a message id the dialect does not know (their CRC cannot be checked).
    pub unknown_message: u64,
    /// Frames whose checksum is good but whose payload rust-mavlink refused.
    pub parse_errors: u64,
}

impl std::ops::Add for MalformedCounts {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self {
            junk_bytes: self.junk_bytes + o.junk_bytes,
            bad_crc: self.bad_crc + o.bad_crc,
            truncated: self.truncated + o.truncated,
            bad_header: self.bad_header + o.bad_header,
            unknown_message: self.unknown_message + o.unknown_message,
            parse_errors: self.parse_errors + o.parse_errors,
        }
    }
}

impl MalformedCounts {
    /// Malformed events of all kinds (junk counted once per run of bytes would hide
    /// volume, so bytes count individually).
    pub fn total(&self) -> u64 {
        self.junk_bytes
            + self.bad_crc
            + self.truncated
            + self.bad_header
            + self.unknown_message
            + self.parse_errors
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
    /// Timestamps not newer than their stream's (or the floor): replays.
    pub replayed: u64,
    /// Timestamps too far ahead of the wall clock and of everything accepted.
    pub future: u64,
}

impl std::ops::Add for SigningCounts {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self {
            unsigned: self.unsigned + o.unsigned,
            mavlink1: self.mavlink1 + o.mavlink1,
            bad_signature: self.bad_signature + o.bad_signature,
            replayed: self.replayed + o.replayed,
            future: self.future + o.future,
        }
    }
}

impl SigningCounts {
    /// All refusals.
    pub fn total(&self) -> u64 {
        self.unsigned + self.mavlink1 + self.bad_signature + self.replayed + self.future
    }
}

/// Telemetry refused as telemetry, by why.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct IgnoredTelemetry {
    /// Off the ground link (whatever ids it claimed).
    pub from_ground: u64,
    /// On the flight controller's link, from another sender than the pinned autopilot.
    pub foreign: u64,
}
