//! Capture requests: the onboard program asks for one frame.

use crate::header::{check_header, rd_u32, seal_header};
use crate::{REQUEST_LEN, REQUEST_MAGIC, WireError};

/// A request for one depth frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CaptureRequest {
    /// Sequence number, echoed by the frame that answers.
    pub seq: u32,
}

impl CaptureRequest {
    /// The request's bytes.
    pub fn encode(&self) -> [u8; REQUEST_LEN] {
        let mut out = [0u8; REQUEST_LEN];
        out[8..12].copy_from_slice(&self.seq.to_le_bytes());
        seal_header(&mut out, &REQUEST_MAGIC);
        out
    }
}

/// Decodes the capture request at the front of `buf`: `Ok(Some((request, consumed)))`,
/// `Ok(None)` when more bytes are needed, or an error telling how many bytes to drop.
pub fn decode_request(buf: &[u8]) -> Result<Option<(CaptureRequest, usize)>, WireError> {
    // A request of another version has our length: drop it whole.
    if !check_header(buf, &REQUEST_MAGIC, REQUEST_LEN, REQUEST_LEN)? {
        return Ok(None);
    }
    Ok(Some((
        CaptureRequest {
            seq: rd_u32(buf, 8),
        },
        REQUEST_LEN,
    )))
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use std::vec;
    use std::vec::Vec;

    #[test]
    fn request_round_trip_and_resync() {
        let mut stream = b"xx".to_vec();
        stream.extend(CaptureRequest { seq: 7 }.encode());
        let mut bad = CaptureRequest { seq: 8 }.encode();
        bad[9] ^= 1;
        stream.extend(bad);
        stream.extend(CaptureRequest { seq: 9 }.encode());
        let mut buf = &stream[..];
        let mut seqs = Vec::new();
        let mut errors = 0;
        loop {
            match decode_request(buf) {
                Ok(Some((r, n))) => {
                    seqs.push(r.seq);
                    buf = &buf[n..];
                }
                Ok(None) => break,
                Err(e) => {
                    errors += 1;
                    buf = &buf[e.discard()..];
                }
            }
        }
        assert_eq!(seqs, vec![7, 9]);
        assert!(errors >= 2);
        assert_eq!(
            decode_request(&CaptureRequest { seq: 1 }.encode()[..10]),
            Ok(None)
        );
    }
}
