//! Why bytes were refused, and how many of them to drop.

use thiserror::Error;

/// Why bytes were refused. Every variant carries how many bytes to drop from the front of
/// the buffer before decoding again ([`WireError::discard`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum WireError {
    /// Bytes before the next magic number that belong to no message.
    #[error("{skip} bytes of garbage before the next magic number")]
    Garbage {
        /// Bytes to drop.
        skip: usize,
    },
    /// A header whose CRC does not match: the magic is dropped and the reader resyncs.
    #[error("header CRC mismatch")]
    HeaderCrc {
        /// Bytes to drop.
        skip: usize,
    },
    /// A version this code does not speak.
    #[error("unsupported wire version {version}")]
    Version {
        /// The version found.
        version: u16,
        /// Bytes to drop.
        skip: usize,
    },
    /// Width, height or payload length out of range or inconsistent.
    #[error("frame size out of range: {width}x{height}, payload {payload_len} bytes")]
    Size {
        /// Width found.
        width: u16,
        /// Height found.
        height: u16,
        /// Payload length found.
        payload_len: u32,
        /// Bytes to drop.
        skip: usize,
    },
    /// A frame with a valid header whose payload fails its CRC; the frame is skipped whole.
    #[error("payload CRC mismatch in frame {seq}")]
    PayloadCrc {
        /// The frame's sequence number.
        seq: u32,
        /// Bytes to drop (the whole frame).
        skip: usize,
    },
    /// A frame whose header checks but names a clock this code does not know (header
    /// bytes 6..8); the frame is skipped whole.
    #[error("frame {seq} is stamped in an unknown clock ({code})")]
    Clock {
        /// The clock's code found.
        code: u16,
        /// The frame's sequence number.
        seq: u32,
        /// Bytes to drop (the whole frame).
        skip: usize,
    },
    /// An output buffer too small or inputs of inconsistent sizes (encoding only).
    #[error("encoding buffer or inputs have the wrong size")]
    Encode,
}

impl WireError {
    /// Bytes to drop from the front of the buffer before decoding again (0 for encoding
    /// errors).
    pub fn discard(&self) -> usize {
        match *self {
            WireError::Garbage { skip }
            | WireError::HeaderCrc { skip }
            | WireError::Version { skip, .. }
            | WireError::Size { skip, .. }
            | WireError::PayloadCrc { skip, .. }
            | WireError::Clock { skip, .. } => skip,
            WireError::Encode => 0,
        }
    }
}
