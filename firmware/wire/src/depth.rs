//! Depth frames: a CRC-checked header, then the depths and the grayscale intensities.

use crate::crc::{Crc32, crc32};
use crate::header::{check_header, rd_u16, rd_u32, rd_u64, seal_header};
use crate::{BYTES_PER_PIXEL, FRAME_HEADER_LEN, FRAME_MAGIC, MAX_DIM, MAX_PAYLOAD, WireError};

/// Which clock a frame's timestamp is in (header bytes 6..8, reserved and 0 before this
/// field existed: every earlier frame is [`StampClock::Vehicle`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StampClock {
    /// The flight controller's boot clock, the timebase of MAVLink `time_boot_ms`
    /// (the SITL camera, which runs inside the mock flight controller).
    #[default]
    Vehicle,
    /// The companion computer's `CLOCK_MONOTONIC` (a camera bridge on the companion:
    /// the firmware maps it to the flight controller's clock by TIMESYNC).
    Monotonic,
}

impl StampClock {
    /// The value on the wire.
    pub const fn code(self) -> u16 {
        match self {
            StampClock::Vehicle => 0,
            StampClock::Monotonic => 1,
        }
    }

    /// The clock a wire value names, `None` for one this code does not know.
    pub const fn from_code(code: u16) -> Option<Self> {
        match code {
            0 => Some(StampClock::Vehicle),
            1 => Some(StampClock::Monotonic),
            _ => None,
        }
    }
}

/// A depth frame's header fields (the CRCs are computed, not stored here).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DepthHeader {
    /// Sequence number of the request it answers.
    pub seq: u32,
    /// Capture time, microseconds of `clock`.
    pub timestamp_us: u64,
    /// Which clock `timestamp_us` is in.
    pub clock: StampClock,
    /// Width in pixels.
    pub width: u16,
    /// Height in pixels.
    pub height: u16,
}

impl DepthHeader {
    /// Pixels in the frame.
    pub fn pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Payload bytes of the frame.
    pub fn payload_len(&self) -> usize {
        self.pixels() * BYTES_PER_PIXEL
    }

    /// Total encoded bytes of the frame.
    pub fn encoded_len(&self) -> usize {
        FRAME_HEADER_LEN + self.payload_len()
    }

    fn size_ok(&self) -> bool {
        (1..=MAX_DIM).contains(&self.width)
            && (1..=MAX_DIM).contains(&self.height)
            && self.payload_len() <= MAX_PAYLOAD as usize
    }

    /// The header's bytes, given the payload CRC (see [`payload_crc`]). Lets a sender
    /// stream the payload without building the whole frame in memory.
    pub fn encode(&self, payload_crc: u32) -> Result<[u8; FRAME_HEADER_LEN], WireError> {
        if !self.size_ok() {
            return Err(WireError::Encode);
        }
        let mut h = [0u8; FRAME_HEADER_LEN];
        h[6..8].copy_from_slice(&self.clock.code().to_le_bytes());
        h[8..12].copy_from_slice(&self.seq.to_le_bytes());
        h[12..20].copy_from_slice(&self.timestamp_us.to_le_bytes());
        h[20..22].copy_from_slice(&self.width.to_le_bytes());
        h[22..24].copy_from_slice(&self.height.to_le_bytes());
        h[24..28].copy_from_slice(&(self.payload_len() as u32).to_le_bytes());
        h[28..32].copy_from_slice(&payload_crc.to_le_bytes());
        seal_header(&mut h, &FRAME_MAGIC);
        Ok(h)
    }
}

/// CRC of the payload formed by `depth` then `gray`, as the header stores it.
pub fn payload_crc(depth: &[f32], gray: &[u8]) -> u32 {
    let mut c = Crc32::new();
    for d in depth {
        c.update(&d.to_le_bytes());
    }
    c.update(gray);
    c.finish()
}

/// Encodes a whole frame into `out`; returns the bytes written.
/// `depth` and `gray` must each hold `width * height` values.
pub fn encode_frame(
    header: &DepthHeader,
    depth: &[f32],
    gray: &[u8],
    out: &mut [u8],
) -> Result<usize, WireError> {
    let n = header.pixels();
    if depth.len() != n || gray.len() != n || out.len() < header.encoded_len() {
        return Err(WireError::Encode);
    }
    let h = header.encode(payload_crc(depth, gray))?;
    out[..FRAME_HEADER_LEN].copy_from_slice(&h);
    let body = &mut out[FRAME_HEADER_LEN..header.encoded_len()];
    let (dbytes, gbytes) = body.split_at_mut(n * 4);
    for (chunk, d) in dbytes.chunks_exact_mut(4).zip(depth) {
        chunk.copy_from_slice(&d.to_le_bytes());
    }
    gbytes.copy_from_slice(gray);
    Ok(header.encoded_len())
}

/// A decoded frame borrowing the receive buffer.
#[derive(Debug, Clone, Copy)]
pub struct DepthView<'a> {
    /// Header fields.
    pub header: DepthHeader,
    depth: &'a [u8],
    gray: &'a [u8],
}

impl<'a> DepthView<'a> {
    /// Depth of pixel `i` (row-major), `None` past the end.
    pub fn depth(&self, i: usize) -> Option<f32> {
        let b = self.depth.get(i * 4..i * 4 + 4)?;
        Some(f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// All depths, row-major.
    pub fn depths(&self) -> impl Iterator<Item = f32> + 'a {
        self.depth
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// Copies the depths into `out` (which must hold exactly `width * height` values).
    pub fn read_depth_into(&self, out: &mut [f32]) -> Result<(), WireError> {
        if out.len() != self.header.pixels() {
            return Err(WireError::Encode);
        }
        for (o, d) in out.iter_mut().zip(self.depths()) {
            *o = d;
        }
        Ok(())
    }

    /// Grayscale intensities, row-major.
    pub fn gray(&self) -> &'a [u8] {
        self.gray
    }
}

/// Decodes the depth frame at the front of `buf`: `Ok(Some((frame, consumed)))`,
/// `Ok(None)` when more bytes are needed, or an error telling how many bytes to drop.
pub fn decode_frame(buf: &[u8]) -> Result<Option<(DepthView<'_>, usize)>, WireError> {
    // Another version's payload length cannot be trusted: resynchronise byte by byte.
    if !check_header(buf, &FRAME_MAGIC, FRAME_HEADER_LEN, 1)? {
        return Ok(None);
    }
    let code = rd_u16(buf, 6);
    let mut header = DepthHeader {
        seq: rd_u32(buf, 8),
        timestamp_us: rd_u64(buf, 12),
        clock: StampClock::Vehicle,
        width: rd_u16(buf, 20),
        height: rd_u16(buf, 22),
    };
    let payload_len = rd_u32(buf, 24);
    if !header.size_ok() || payload_len as usize != header.payload_len() {
        return Err(WireError::Size {
            width: header.width,
            height: header.height,
            payload_len,
            skip: 1,
        });
    }
    let total = header.encoded_len();
    if buf.len() < total {
        return Ok(None);
    }
    // The header checked: its length can be trusted, so a clock this code does not know
    // costs the frame, not the stream.
    header.clock = StampClock::from_code(code).ok_or(WireError::Clock {
        code,
        seq: header.seq,
        skip: total,
    })?;
    let payload = &buf[FRAME_HEADER_LEN..total];
    if rd_u32(buf, 28) != crc32(payload) {
        return Err(WireError::PayloadCrc {
            seq: header.seq,
            skip: total,
        });
    }
    let (depth, gray) = payload.split_at(header.pixels() * 4);
    Ok(Some((
        DepthView {
            header,
            depth,
            gray,
        },
        total,
    )))
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::request::decode_request;
    use proptest::prelude::*;
    use std::vec;
    use std::vec::Vec;

    fn sample(seq: u32, w: u16, h: u16) -> Vec<u8> {
        let header = DepthHeader {
            seq,
            timestamp_us: 1_234_567_890_123,
            clock: StampClock::Vehicle,
            width: w,
            height: h,
        };
        let n = header.pixels();
        let depth: Vec<f32> = (0..n).map(|i| i as f32 * 0.25).collect();
        let gray: Vec<u8> = (0..n).map(|i| (i * 7) as u8).collect();
        let mut out = vec![0u8; header.encoded_len()];
        assert_eq!(
            encode_frame(&header, &depth, &gray, &mut out),
            Ok(out.len())
        );
        out
    }

    /// Drains `buf` like a reader would: frames decoded and errors seen.
    fn drain(mut buf: &[u8]) -> (Vec<u32>, Vec<WireError>) {
        let (mut seqs, mut errs) = (Vec::new(), Vec::new());
        loop {
            match decode_frame(buf) {
                Ok(Some((f, n))) => {
                    seqs.push(f.header.seq);
                    buf = &buf[n..];
                }
                Ok(None) => return (seqs, errs),
                Err(e) => {
                    assert!(e.discard() > 0);
                    errs.push(e);
                    buf = &buf[e.discard()..];
                }
            }
        }
    }

    #[test]
    fn frame_round_trip() {
        let bytes = sample(42, 4, 3);
        let (f, n) = decode_frame(&bytes).unwrap().unwrap();
        assert_eq!(n, bytes.len());
        assert_eq!(f.header.seq, 42);
        assert_eq!(f.header.timestamp_us, 1_234_567_890_123);
        assert_eq!((f.header.width, f.header.height), (4, 3));
        assert_eq!(f.depth(5), Some(1.25));
        assert_eq!(f.depth(12), None);
        assert_eq!(f.gray()[3], 21);
        let mut d = [0f32; 12];
        f.read_depth_into(&mut d).unwrap();
        assert_eq!(d[11], 2.75);
        assert_eq!(f.read_depth_into(&mut [0f32; 3]), Err(WireError::Encode));
    }

    #[test]
    fn incomplete_frame_waits() {
        let bytes = sample(1, 8, 8);
        for cut in [0, 3, 20, FRAME_HEADER_LEN, bytes.len() - 1] {
            assert_eq!(
                decode_frame(&bytes[..cut]).map(|o| o.is_none()),
                Ok(true),
                "cut {cut}"
            );
        }
    }

    #[test]
    fn resyncs_after_garbage_and_corruption() {
        let mut stream = b"noise HD".to_vec();
        stream.extend(sample(1, 5, 5));
        let mut bad = sample(2, 5, 5);
        bad[FRAME_HEADER_LEN + 10] ^= 0xFF;
        stream.extend(&bad);
        let mut bad_header = sample(3, 5, 5);
        bad_header[24] ^= 0x01; // a corrupt length: the header CRC catches it
        stream.extend(&bad_header);
        stream.extend(sample(4, 5, 5));
        let (seqs, errs) = drain(&stream);
        assert_eq!(seqs, vec![1, 4]);
        assert!(errs.contains(&WireError::PayloadCrc {
            seq: 2,
            skip: bad.len()
        }));
        assert!(errs.contains(&WireError::HeaderCrc { skip: 1 }));
        // "HD" looked like the start of a magic until "HDHDPF" showed it was not.
        assert!(matches!(errs[0], WireError::Garbage { skip: 8 }));
    }

    #[test]
    fn rejects_absurd_sizes_and_versions() {
        let header = DepthHeader {
            seq: 0,
            timestamp_us: 0,
            clock: StampClock::Vehicle,
            width: 0,
            height: 4,
        };
        assert_eq!(header.encode(0), Err(WireError::Encode));
        let big = DepthHeader {
            seq: 0,
            timestamp_us: 0,
            clock: StampClock::Vehicle,
            width: MAX_DIM,
            height: MAX_DIM,
        };
        assert_eq!(big.encode(0), Err(WireError::Encode));
        // Hand-built headers whose CRC checks but whose size or version is wrong.
        let edited = |edit: &dyn Fn(&mut [u8])| {
            let mut h = DepthHeader {
                seq: 0,
                timestamp_us: 0,
                clock: StampClock::Vehicle,
                width: 2,
                height: 2,
            }
            .encode(0)
            .unwrap();
            edit(&mut h);
            let c = crc32(&h[0..32]);
            h[32..36].copy_from_slice(&c.to_le_bytes());
            h
        };
        let h = edited(&|h| h[24..28].copy_from_slice(&u32::MAX.to_le_bytes()));
        assert!(matches!(
            decode_frame(&h),
            Err(WireError::Size { skip: 1, .. })
        ));
        let v = edited(&|h| h[4] = 9);
        assert!(matches!(
            decode_frame(&v),
            Err(WireError::Version { version: 9, .. })
        ));
    }

    #[test]
    fn encode_checks_sizes() {
        let header = DepthHeader {
            seq: 0,
            timestamp_us: 0,
            clock: StampClock::Vehicle,
            width: 2,
            height: 2,
        };
        let mut out = [0u8; 64];
        assert_eq!(
            encode_frame(&header, &[0.0; 3], &[0; 4], &mut out),
            Err(WireError::Encode)
        );
        assert_eq!(
            encode_frame(&header, &[0.0; 4], &[0; 4], &mut out[..40]),
            Err(WireError::Encode)
        );
    }

    #[test]
    fn the_clock_rides_in_the_reserved_field_and_old_frames_are_the_vehicles() {
        // A version-1 frame from before the field: bytes 6..8 are 0.
        let old = sample(8, 3, 2);
        assert_eq!(&old[6..8], &[0, 0]);
        let (f, _) = decode_frame(&old).unwrap().unwrap();
        assert_eq!(f.header.clock, StampClock::Vehicle);
        // The companion's monotonic clock.
        let header = DepthHeader {
            clock: StampClock::Monotonic,
            ..f.header
        };
        let mut frame = vec![0u8; header.encoded_len()];
        encode_frame(&header, &[0.5; 6], &[3; 6], &mut frame).unwrap();
        assert_eq!(rd_u16(&frame, 6), 1);
        let (g, n) = decode_frame(&frame).unwrap().unwrap();
        assert_eq!(
            (g.header.clock, g.header.seq, n),
            (StampClock::Monotonic, 8, frame.len())
        );
        // An unknown clock: the whole frame is dropped, the next one still decodes.
        let mut unknown = frame.clone();
        unknown[6] = 7;
        let c = crc32(&unknown[0..32]);
        unknown[32..36].copy_from_slice(&c.to_le_bytes());
        let mut stream = unknown.clone();
        stream.extend(sample(9, 3, 2));
        let (seqs, errs) = drain(&stream);
        assert_eq!(seqs, vec![9]);
        assert_eq!(
            errs,
            vec![WireError::Clock {
                code: 7,
                seq: 8,
                skip: unknown.len()
            }]
        );
    }

    proptest! {
        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
            let (_, errs) = drain(&bytes);
            prop_assert!(errs.iter().all(|e| e.discard() > 0));
            let mut buf = &bytes[..];
            while let Err(e) = decode_request(buf) {
                buf = &buf[e.discard()..];
            }
        }

        #[test]
        fn corrupted_frames_never_panic(flip in 0usize..200, val in any::<u8>(), cut in 0usize..300) {
            let mut bytes = sample(5, 6, 6);
            bytes.extend(sample(6, 6, 6));
            let i = flip % bytes.len();
            bytes[i] ^= val;
            let cut = cut.min(bytes.len());
            let (seqs, _) = drain(&bytes[..bytes.len() - cut]);
            prop_assert!(seqs.len() <= 2);
            if cut == 0 && i >= bytes.len() / 2 {
                prop_assert!(seqs.contains(&5));
            }
        }
    }
}
