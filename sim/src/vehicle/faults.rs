//! What the vehicle can do wrong on purpose: the fault-injection side of the end-to-end
//! tests.
//!
//! - Camera faults (`--camera-fault`, from a view on): `stall` reads every request and
//!   answers none; `blackout` drops the connection and refuses new ones for
//!   `--camera-fault-s` simulated seconds; `junk` answers each request with bytes that
//!   are no frame.

use serde::{Deserialize, Serialize};

/// A camera fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
pub enum CameraFault {
    /// Accepts requests, never answers.
    Stall,
    /// Connection dropped and refused for a while.
    Blackout,
    /// Answers with junk.
    Junk,
}

/// Junk sent per request in the `junk` fault: more than the companion's camera buffer.
pub const JUNK_BYTES: usize = 1 << 20;

/// `n` bytes that never decode as a frame (an xorshift stream without the magic).
pub fn junk(n: usize, seed: u64) -> Vec<u8> {
    let mut s = seed | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s as u8
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn junk_is_not_a_frame() {
        let j = junk(1 << 16, 9);
        // The companion's decoder (`hestia_firmware::camera::decode_next`) refuses
        // exactly what the wire format's does.
        let first = hestia_wire::decode_frame(&j);
        assert!(first.is_err(), "junk decoded as a frame");
    }
}
