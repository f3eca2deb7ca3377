//! The SITL camera's wire format: capture requests and depth frames over a byte stream.
//!
//! The onboard program asks the camera for a frame with a [`CaptureRequest`]; the camera
//! answers with one depth frame. Both travel over a stream socket (TCP on loopback in
//! SITL), so decoding works on a growing buffer: [`decode_frame`] and [`decode_request`]
//! return `Ok(None)` while a message is incomplete, and every error says how many bytes
//! to drop ([`WireError::discard`]) so the reader resynchronises on the next magic
//! number after garbage or a corrupt message. Nothing here allocates or panics on any
//! input.
//!
//! All integers and floats are little-endian. Version [`WIRE_VERSION`] = 1.
//!
//! Capture request, [`REQUEST_LEN`] = 16 bytes:
//!
//! | offset | size | field                                   |
//! |-------:|-----:|-----------------------------------------|
//! | 0      | 4    | magic `b"HCRQ"` ([`REQUEST_MAGIC`])      |
//! | 4      | 2    | version (u16) = 1                        |
//! | 6      | 2    | reserved, 0                              |
//! | 8      | 4    | sequence number (u32)                    |
//! | 12     | 4    | CRC-32 of bytes 0..12                    |
//!
//! Depth frame, a [`FRAME_HEADER_LEN`] = 36-byte header then the payload:
//!
//! | offset | size | field                                                      |
//! |-------:|-----:|------------------------------------------------------------|
//! | 0      | 4    | magic `b"HDPF"` ([`FRAME_MAGIC`])                           |
//! | 4      | 2    | version (u16) = 1                                           |
//! | 6      | 2    | clock (u16) of the timestamp, [`StampClock`]: see below     |
//! | 8      | 4    | sequence number (u32): the request's                        |
//! | 12     | 8    | capture timestamp (u64, microseconds of that clock)        |
//! | 20     | 2    | width (u16), 1..=[`MAX_DIM`]                                |
//! | 22     | 2    | height (u16), 1..=[`MAX_DIM`]                               |
//! | 24     | 4    | payload length (u32) = `width * height * 5`                 |
//! | 28     | 4    | CRC-32 of the payload                                       |
//! | 32     | 4    | CRC-32 of header bytes 0..32                                |
//! | 36     | len  | payload                                                     |
//!
//! The clock field was reserved (0) when it was added, so the version stays 1 and every
//! earlier frame decodes as the vehicle's clock:
//!
//! | clock | the timestamp is                                                             |
//! |------:|------------------------------------------------------------------------------|
//! | 0     | the flight controller's boot clock, the timebase of MAVLink `time_boot_ms` / `time_usec` (the SITL camera inside the mock flight controller) |
//! | 1     | the companion computer's `CLOCK_MONOTONIC` (a camera bridge beside the firmware, e.g. Python's `time.monotonic_ns() // 1000`); the firmware maps it into the flight controller's clock by TIMESYNC |
//! | other | refused: [`WireError::Clock`], the frame skipped whole                       |
//!
//! The payload is `width * height` z-depths (f32, metres, row-major, the
//! `hestia_core::fusion::DepthImage` convention; 0 or non-finite = no return) followed by
//! `width * height` grayscale intensities (u8, row-major; [`quantise_gray`] and
//! [`gray_to_unit`] map them to and from the [0, 1] image the planner reads). The header has its own CRC so
//! a corrupt length is caught before the reader waits for a payload that never comes;
//! a frame whose header checks but whose payload does not is skipped whole
//! ([`WireError::PayloadCrc`]), keeping the stream in step.
//!
//! CRC-32 is CRC-32/IEEE (reflected, polynomial 0xEDB88320, init and xor-out
//! 0xFFFFFFFF; check value 0xCBF43926 for `b"123456789"`).

//!
//! The crate is `#![no_std]` without `alloc`, like `hestia-core`: the onboard program,
//! the vehicle simulator and any other camera can speak it.

#![no_std]
#![forbid(unsafe_code)]

mod crc;
mod depth;
mod error;
mod gray;
mod header;
mod request;

pub use crc::{Crc32, crc32};
pub use depth::{DepthHeader, DepthView, StampClock, decode_frame, encode_frame, payload_crc};
pub use error::WireError;
pub use gray::{gray_to_unit, quantise_gray};
pub use request::{CaptureRequest, decode_request};

/// The wire format version this code reads and writes.
pub const WIRE_VERSION: u16 = 1;
/// Magic number that starts a capture request.
pub const REQUEST_MAGIC: [u8; 4] = *b"HCRQ";
/// Magic number that starts a depth frame.
pub const FRAME_MAGIC: [u8; 4] = *b"HDPF";
/// Length of an encoded capture request.
pub const REQUEST_LEN: usize = 16;
/// Length of a depth frame header.
pub const FRAME_HEADER_LEN: usize = 36;
/// Largest accepted width or height, in pixels.
pub const MAX_DIM: u16 = 2048;
/// Largest accepted payload, in bytes (caps what a reader ever buffers for one frame).
pub const MAX_PAYLOAD: u32 = 8 * 1024 * 1024;
/// Bytes per pixel in the payload: an f32 depth and a u8 intensity.
pub const BYTES_PER_PIXEL: usize = 5;
