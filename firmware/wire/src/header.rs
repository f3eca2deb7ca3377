//! What requests and frames share: little-endian reads, the magic search, and the header
//! checks and seal every message starts and ends with.

use crate::crc::crc32;
use crate::{WIRE_VERSION, WireError};

pub(crate) fn rd_u16(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

pub(crate) fn rd_u32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

pub(crate) fn rd_u64(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

/// Where the first possible start of `magic` is: a full match, or a prefix of it at the
/// very end of `buf` (which more bytes may complete). `buf.len()` when there is none.
fn find_magic(buf: &[u8], magic: &[u8; 4]) -> usize {
    (0..buf.len())
        .find(|&i| {
            let n = (buf.len() - i).min(4);
            buf[i..i + n] == magic[..n]
        })
        .unwrap_or(buf.len())
}

/// Writes the fields every header shares: magic and version at the front, the CRC of
/// everything before it in the last four bytes.
pub(crate) fn seal_header(h: &mut [u8], magic: &[u8; 4]) {
    h[0..4].copy_from_slice(magic);
    h[4..6].copy_from_slice(&WIRE_VERSION.to_le_bytes());
    let crc_at = h.len() - 4;
    let crc = crc32(&h[..crc_at]);
    h[crc_at..].copy_from_slice(&crc.to_le_bytes());
}

/// The checks every message starts with, in order: `magic` at the front (else drop up
/// to the next candidate), the whole header present (`Ok(false)`: more bytes needed),
/// its CRC (the header's last four bytes), the wire version (else drop `version_skip`).
pub(crate) fn check_header(
    buf: &[u8],
    magic: &[u8; 4],
    header_len: usize,
    version_skip: usize,
) -> Result<bool, WireError> {
    let start = find_magic(buf, magic);
    if start > 0 {
        return Err(WireError::Garbage { skip: start });
    }
    if buf.len() < header_len {
        return Ok(false);
    }
    let crc_at = header_len - 4;
    if rd_u32(buf, crc_at) != crc32(&buf[..crc_at]) {
        return Err(WireError::HeaderCrc { skip: 1 });
    }
    let version = rd_u16(buf, 4);
    if version != WIRE_VERSION {
        return Err(WireError::Version {
            version,
            skip: version_skip,
        });
    }
    Ok(true)
}
