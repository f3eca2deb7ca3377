//! Depth cameras: a trait and its sources. The SITL camera talks to `hestia-vehicle`
//! over TCP with the camera wire format (`hestia_wire`); the replay camera serves
//! recorded frames from a directory; a [`Recorder`] writes such a directory.
//!
//! Corrupt input is reported as [`CameraError::Corrupt`] (the caller counts it; a frame
//! it may ask again for is named by [`CameraError::corrupt_frame_seq`]) and the stream
//! resynchronises; nothing a camera sends can stop the program.

use std::collections::VecDeque;
use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, TryRecvError};
use std::time::Duration;

pub use hestia_wire::StampClock;
use hestia_wire::{self as wire, CaptureRequest, DepthHeader, DepthView, WireError};
use thiserror::Error;

/// One depth frame.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthFrame {
    /// Sequence number of the request it answers.
    pub seq: u32,
    /// Capture time, microseconds of `clock`: the flight controller's (`time_boot_ms`
    /// base) once posed; a camera bridge's frames come in the companion's
    /// `CLOCK_MONOTONIC` and are mapped by TIMESYNC (`crate::timesync`) on arrival.
    pub timestamp_us: u64,
    /// Which clock `timestamp_us` is in.
    pub clock: StampClock,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Row-major z-depths, metres (0 or non-finite: no return).
    pub depth: Vec<f32>,
    /// Row-major grayscale intensities.
    pub gray: Vec<u8>,
}

impl DepthFrame {
    /// Copies a decoded wire frame.
    pub fn from_view(v: &DepthView<'_>) -> Self {
        Self {
            seq: v.header.seq,
            timestamp_us: v.header.timestamp_us,
            clock: v.header.clock,
            width: v.header.width.into(),
            height: v.header.height.into(),
            depth: v.depths().collect(),
            gray: v.gray().to_vec(),
        }
    }

    /// The grayscale image in [0, 1], row-major (`hestia_wire::gray_to_unit` of each
    /// byte); empty when `gray` does not hold `width * height` intensities.
    pub fn image(&self) -> Vec<f32> {
        let pixels = (self.width as usize).checked_mul(self.height as usize);
        if pixels != Some(self.gray.len()) {
            return Vec::new();
        }
        self.gray.iter().copied().map(wire::gray_to_unit).collect()
    }

    /// The frame in the wire format.
    pub fn encode(&self) -> Result<Vec<u8>, WireError> {
        let header = DepthHeader {
            seq: self.seq,
            timestamp_us: self.timestamp_us,
            clock: self.clock,
            width: u16::try_from(self.width).map_err(|_| WireError::Encode)?,
            height: u16::try_from(self.height).map_err(|_| WireError::Encode)?,
        };
        let mut out = vec![0u8; header.encoded_len()];
        wire::encode_frame(&header, &self.depth, &self.gray, &mut out)?;
        Ok(out)
    }
}

/// What went wrong with a camera.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CameraError {
    /// Bytes that are not a valid frame (dropped; the stream resynchronises).
    #[error("corrupt camera data: {0}")]
    Corrupt(WireError),
    /// The camera connection is down (retried at the next request).
    #[error("camera connection: {0}")]
    Disconnected(String),
    /// A recorded frame could not be read, or none is left.
    #[error("replay: {0}")]
    Replay(String),
}

impl CameraError {
    /// The request sequence number of a frame whose header arrived whole but whose
    /// payload failed its CRC (the frame was skipped: asking again for it makes sense);
    /// `None` for every other error.
    pub fn corrupt_frame_seq(&self) -> Option<u32> {
        match self {
            CameraError::Corrupt(WireError::PayloadCrc { seq, .. }) => Some(*seq),
            _ => None,
        }
    }
}

/// A depth camera the mission asks for frames.
pub trait DepthCamera {
    /// Asks for one frame answering `seq`. `fc_time_us` is the flight controller's
    /// clock now (a replay stamps its frames with it: their own times are another run's).
    fn request(&mut self, seq: u32, fc_time_us: u64) -> Result<(), CameraError>;

    /// A frame, when one has arrived.
    fn poll(&mut self) -> Result<Option<DepthFrame>, CameraError>;

    /// Most bytes the camera ever held in its receive buffer (0: it has none).
    fn buffer_peak(&self) -> usize {
        0
    }
}

impl<C: DepthCamera + ?Sized> DepthCamera for Box<C> {
    fn request(&mut self, seq: u32, fc_time_us: u64) -> Result<(), CameraError> {
        (**self).request(seq, fc_time_us)
    }

    fn poll(&mut self) -> Result<Option<DepthFrame>, CameraError> {
        (**self).poll()
    }

    fn buffer_peak(&self) -> usize {
        (**self).buffer_peak()
    }
}

/// A camera that never answers: links and interoperability are checked with it.
#[derive(Debug, Default, Clone, Copy)]
pub struct NoCamera;

impl DepthCamera for NoCamera {
    fn request(&mut self, _seq: u32, _fc_time_us: u64) -> Result<(), CameraError> {
        Ok(())
    }

    fn poll(&mut self) -> Result<Option<DepthFrame>, CameraError> {
        Ok(None)
    }
}

/// The SITL camera: a TCP client of the vehicle's camera server. Nothing it does waits:
/// it connects on a thread of its own, requests go out as the socket takes them, and
/// frames are read as they come, so a camera that is down, stalled or slow costs the
/// flight loop nothing.
#[derive(Debug)]
pub struct SitlCamera {
    address: SocketAddr,
    stream: Option<TcpStream>,
    /// A connection being made, off the loop.
    connecting: Option<Receiver<std::io::Result<TcpStream>>>,
    /// Request bytes not yet taken by the socket.
    out: Vec<u8>,
    /// Received bytes; those before `start` are consumed (compacted lazily, so junk
    /// consumed a few bytes at a time does not move the whole buffer each time).
    buf: Vec<u8>,
    start: usize,
    chunk: Vec<u8>,
    /// Most bytes ever held in `buf`.
    peak: usize,
}

/// Most bytes buffered: one largest frame and then some.
pub const MAX_BUFFER: usize = wire::FRAME_HEADER_LEN + wire::MAX_PAYLOAD as usize + 65_536;
/// Most request bytes held for a camera that does not read them (older ones are moot).
const MAX_PENDING_REQUESTS: usize = 16 * wire::REQUEST_LEN;
/// How long a connection attempt may take (on its own thread).
const CONNECT_TIMEOUT: Duration = Duration::from_secs(1);

impl SitlCamera {
    /// A camera that connects to `address` at the first request.
    pub fn new(address: SocketAddr) -> Self {
        Self {
            address,
            stream: None,
            connecting: None,
            out: Vec::new(),
            buf: Vec::new(),
            start: 0,
            chunk: vec![0u8; 256 * 1024],
            peak: 0,
        }
    }

    /// Bytes held (consumed ones not yet compacted included): at most [`MAX_BUFFER`].
    pub fn buffered(&self) -> usize {
        self.buf.len()
    }

    /// Starts connecting unless connected or connecting.
    fn start_connecting(&mut self) {
        if self.stream.is_some() || self.connecting.is_some() {
            return;
        }
        let (tx, rx) = std::sync::mpsc::channel();
        let address = self.address;
        let spawned = std::thread::Builder::new()
            .name("camera-connect".into())
            .spawn(move || {
                let _ = tx.send(TcpStream::connect_timeout(&address, CONNECT_TIMEOUT));
            });
        if spawned.is_ok() {
            self.connecting = Some(rx);
        }
    }

    /// Takes a finished connection attempt.
    fn finish_connecting(&mut self) -> Result<(), CameraError> {
        let Some(rx) = &self.connecting else {
            return Ok(());
        };
        let made = match rx.try_recv() {
            Err(TryRecvError::Empty) => return Ok(()),
            Ok(made) => made,
            Err(TryRecvError::Disconnected) => Err(std::io::Error::other("connect thread died")),
        };
        self.connecting = None;
        let s = made
            .and_then(|s| {
                s.set_nodelay(true)?;
                s.set_nonblocking(true)?;
                Ok(s)
            })
            .map_err(|e| CameraError::Disconnected(format!("{}: {e}", self.address)))?;
        self.buf.clear();
        self.start = 0;
        self.stream = Some(s);
        Ok(())
    }

    /// Writes what the socket takes now of the pending requests.
    fn flush(&mut self) -> Result<(), CameraError> {
        let Some(stream) = self.stream.as_mut() else {
            return Ok(());
        };
        while !self.out.is_empty() {
            match stream.write(&self.out) {
                Ok(0) => return Err(self.drop_connection("write: closed".into())),
                Ok(n) => {
                    self.out.drain(..n);
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => return Err(self.drop_connection(format!("write: {e}"))),
            }
        }
        Ok(())
    }

    fn drop_connection(&mut self, why: String) -> CameraError {
        self.stream = None;
        self.buf.clear();
        self.start = 0;
        CameraError::Disconnected(why)
    }
}

impl DepthCamera for SitlCamera {
    fn request(&mut self, seq: u32, _fc_time_us: u64) -> Result<(), CameraError> {
        if self.out.len() >= MAX_PENDING_REQUESTS {
            // The camera reads nothing: only the newest request still matters.
            self.out.clear();
        }
        self.out.extend_from_slice(&CaptureRequest { seq }.encode());
        self.start_connecting();
        self.finish_connecting()?;
        self.flush()
    }

    fn buffer_peak(&self) -> usize {
        self.peak
    }

    fn poll(&mut self) -> Result<Option<DepthFrame>, CameraError> {
        self.finish_connecting()?;
        self.flush()?;
        // Compact once the consumed part is most of the buffer: amortised O(1) a byte.
        if self.start > 0 && (self.start >= self.buf.len() / 2 || self.buf.len() >= MAX_BUFFER) {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        if let Some(stream) = self.stream.as_mut() {
            loop {
                // Never past the cap, however much the camera sends.
                let room = MAX_BUFFER
                    .saturating_sub(self.buf.len())
                    .min(self.chunk.len());
                if room == 0 {
                    break;
                }
                match stream.read(&mut self.chunk[..room]) {
                    Ok(0) => return Err(self.drop_connection("closed by the camera".into())),
                    Ok(n) => {
                        self.buf.extend_from_slice(&self.chunk[..n]);
                        self.peak = self.peak.max(self.buf.len());
                    }
                    Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                    Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                    Err(e) => return Err(self.drop_connection(format!("read: {e}"))),
                }
            }
        }
        let (used, frame) = decode_next(&self.buf[self.start..]);
        self.start = (self.start + used).min(self.buf.len());
        frame
    }
}

/// The next frame of a received stream, and the bytes it consumed: a frame and its
/// length, nothing (0: wait for more bytes), or corrupt data and at least one byte to
/// skip, so the stream resynchronises and every call makes progress.
pub fn decode_next(pending: &[u8]) -> (usize, Result<Option<DepthFrame>, CameraError>) {
    match wire::decode_frame(pending) {
        Ok(Some((view, used))) => (used, Ok(Some(DepthFrame::from_view(&view)))),
        Ok(None) => (0, Ok(None)),
        Err(e) => (
            e.discard().clamp(1, pending.len().max(1)),
            Err(CameraError::Corrupt(e)),
        ),
    }
}

/// Recorded frames, served in file-name order, one per request.
#[derive(Debug)]
pub struct ReplayCamera {
    files: VecDeque<PathBuf>,
    ready: Option<DepthFrame>,
}

/// File extension of recorded frames.
pub const FRAME_EXTENSION: &str = "hdpf";

impl ReplayCamera {
    /// The frames (`*.hdpf`) of `dir`.
    pub fn open(dir: &Path) -> Result<Self, CameraError> {
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(|e| CameraError::Replay(format!("{}: {e}", dir.display())))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == FRAME_EXTENSION))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(CameraError::Replay(format!(
                "no .{FRAME_EXTENSION} frames in {}",
                dir.display()
            )));
        }
        Ok(Self {
            files: files.into(),
            ready: None,
        })
    }

    /// Frames not served yet.
    pub fn remaining(&self) -> usize {
        self.files.len()
    }
}

impl DepthCamera for ReplayCamera {
    fn request(&mut self, seq: u32, fc_time_us: u64) -> Result<(), CameraError> {
        let path = self
            .files
            .pop_front()
            .ok_or_else(|| CameraError::Replay("no recorded frames left".into()))?;
        let bytes = std::fs::read(&path)
            .map_err(|e| CameraError::Replay(format!("{}: {e}", path.display())))?;
        match wire::decode_frame(&bytes) {
            Ok(Some((view, _))) => {
                let mut f = DepthFrame::from_view(&view);
                f.seq = seq;
                f.timestamp_us = fc_time_us;
                f.clock = StampClock::Vehicle;
                self.ready = Some(f);
                Ok(())
            }
            Ok(None) => Err(CameraError::Corrupt(WireError::Garbage {
                skip: bytes.len(),
            })),
            Err(e) => Err(CameraError::Corrupt(e)),
        }
    }

    fn poll(&mut self) -> Result<Option<DepthFrame>, CameraError> {
        Ok(self.ready.take())
    }
}

/// Writes frames into a directory as `frame-NNNNN.hdpf`, wire format, for replays.
#[derive(Debug)]
pub struct Recorder {
    dir: PathBuf,
    next: u32,
}

impl Recorder {
    /// A recorder into `dir` (created if missing).
    pub fn new(dir: &Path) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        Ok(Self {
            dir: dir.to_path_buf(),
            next: 0,
        })
    }

    /// Writes one frame; returns its path.
    pub fn record(&mut self, frame: &DepthFrame) -> std::io::Result<PathBuf> {
        let bytes = frame
            .encode()
            .map_err(|e| std::io::Error::new(ErrorKind::InvalidData, e.to_string()))?;
        let path = self
            .dir
            .join(format!("frame-{:05}.{FRAME_EXTENSION}", self.next));
        std::fs::write(&path, bytes)?;
        self.next += 1;
        Ok(path)
    }
}

/// A camera whose frames are also recorded.
#[derive(Debug)]
pub struct RecordingCamera<C> {
    inner: C,
    recorder: Recorder,
}

impl<C: DepthCamera> RecordingCamera<C> {
    /// Records what `inner` delivers.
    pub fn new(inner: C, recorder: Recorder) -> Self {
        Self { inner, recorder }
    }
}

impl<C: DepthCamera> DepthCamera for RecordingCamera<C> {
    fn request(&mut self, seq: u32, fc_time_us: u64) -> Result<(), CameraError> {
        self.inner.request(seq, fc_time_us)
    }

    fn buffer_peak(&self) -> usize {
        self.inner.buffer_peak()
    }

    fn poll(&mut self) -> Result<Option<DepthFrame>, CameraError> {
        let f = self.inner.poll()?;
        if let Some(frame) = &f
            && let Err(e) = self.recorder.record(frame)
        {
            log::warn!("recording frame {} failed: {e}", frame.seq);
        }
        Ok(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::TcpListener;

    fn frame(seq: u32) -> DepthFrame {
        DepthFrame {
            seq,
            timestamp_us: 5_000_000,
            clock: StampClock::Vehicle,
            width: 4,
            height: 3,
            depth: (0..12).map(|i| i as f32).collect(),
            gray: (0..12).map(|i| i as u8 * 10).collect(),
        }
    }

    #[test]
    fn image_is_the_gray_in_unit_range() {
        let f = frame(1);
        let image = f.image();
        assert_eq!(image.len(), 12);
        for (v, &g) in image.iter().zip(&f.gray) {
            assert_eq!(v.to_bits(), (f32::from(g) / 255.0).to_bits());
        }
        let mut short = frame(2);
        short.gray.pop();
        assert!(short.image().is_empty());
        let mut wide = frame(3);
        wide.width = 5;
        assert!(wide.image().is_empty());
    }

    #[test]
    fn only_a_payload_crc_names_a_frame() {
        let crc = CameraError::Corrupt(WireError::PayloadCrc { seq: 9, skip: 40 });
        assert_eq!(crc.corrupt_frame_seq(), Some(9));
        for e in [
            CameraError::Corrupt(WireError::HeaderCrc { skip: 1 }),
            CameraError::Corrupt(WireError::Garbage { skip: 3 }),
            CameraError::Disconnected("down".into()),
            CameraError::Replay("none left".into()),
        ] {
            assert_eq!(e.corrupt_frame_seq(), None, "{e}");
        }
        assert_eq!(
            crc.to_string(),
            "corrupt camera data: payload CRC mismatch in frame 9"
        );
    }

    #[test]
    fn frame_round_trips_through_the_wire() {
        let f = frame(3);
        let bytes = f.encode().unwrap();
        let (v, _) = wire::decode_frame(&bytes).unwrap().unwrap();
        assert_eq!(DepthFrame::from_view(&v), f);
    }

    /// Accepts the camera's connection and reads one request, polling the camera (which
    /// connects and writes only as it is polled).
    fn accept_request(server: &TcpListener, cam: &mut SitlCamera) -> (TcpStream, u32) {
        server.set_nonblocking(true).unwrap();
        let mut conn = None;
        let mut req = Vec::new();
        for _ in 0..5000 {
            assert!(matches!(cam.poll(), Ok(None)));
            if conn.is_none()
                && let Ok((c, _)) = server.accept()
            {
                c.set_nonblocking(true).unwrap();
                conn = Some(c);
            }
            if let Some(c) = conn.as_mut() {
                let mut b = [0u8; wire::REQUEST_LEN];
                if let Ok(n) = c.read(&mut b) {
                    req.extend_from_slice(&b[..n]);
                }
                if req.len() >= wire::REQUEST_LEN {
                    let seq = wire::decode_request(&req).unwrap().unwrap().0.seq;
                    let c = conn.take().unwrap();
                    c.set_nonblocking(false).unwrap();
                    return (c, seq);
                }
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        panic!("no request reached the camera server");
    }

    #[test]
    fn a_stalled_camera_never_holds_the_caller() {
        let server = TcpListener::bind("127.0.0.1:0").unwrap();
        let mut cam = SitlCamera::new(server.local_addr().unwrap());
        cam.request(1, 0).unwrap();
        let (_conn, seq) = accept_request(&server, &mut cam);
        assert_eq!(seq, 1);
        // It accepts and never answers nor reads: requests and polls still return at once,
        // and what is held for it stays bounded.
        for s in 2..2000 {
            cam.request(s, 0).unwrap();
            assert!(matches!(cam.poll(), Ok(None)));
            assert!(cam.out.len() <= MAX_PENDING_REQUESTS);
        }
    }

    #[test]
    fn sitl_camera_gets_frames_and_counts_corruption() {
        let server = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = server.local_addr().unwrap();
        let mut cam = SitlCamera::new(addr);
        cam.request(7, 0).unwrap();
        let (mut conn, seq) = accept_request(&server, &mut cam);
        assert_eq!(seq, 7);
        let mut corrupt = frame(6).encode().unwrap();
        let n = corrupt.len();
        corrupt[n - 1] ^= 0xFF;
        conn.write_all(b"junk").unwrap();
        conn.write_all(&corrupt).unwrap();
        conn.write_all(&frame(7).encode().unwrap()).unwrap();
        let (mut got, mut errors) = (None, 0);
        for _ in 0..2000 {
            match cam.poll() {
                Ok(Some(f)) => {
                    got = Some(f);
                    break;
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(1)),
                Err(CameraError::Corrupt(_)) => errors += 1,
                Err(e) => panic!("{e}"),
            }
        }
        assert_eq!(got.unwrap(), frame(7));
        assert!(errors >= 2, "garbage and payload CRC: {errors}");
        drop(conn);
        let mut closed = false;
        for _ in 0..2000 {
            if let Err(CameraError::Disconnected(_)) = cam.poll() {
                closed = true;
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        assert!(closed);
    }

    #[test]
    fn a_camera_streaming_junk_stays_bounded_and_a_frame_after_it_still_arrives() {
        let server = TcpListener::bind("127.0.0.1:0").unwrap();
        let mut cam = SitlCamera::new(server.local_addr().unwrap());
        cam.request(1, 0).unwrap();
        let (mut conn, _) = accept_request(&server, &mut cam);
        // Junk twice the buffer's cap, then magic-looking junk (a header CRC fails at
        // every 4 bytes), then a good frame.
        let mut junk = vec![0u8; 2 * MAX_BUFFER];
        junk.extend(wire::FRAME_MAGIC.iter().copied().cycle().take(4096));
        let writer = std::thread::spawn(move || {
            conn.write_all(&junk).unwrap();
            conn.write_all(&frame(1).encode().unwrap()).unwrap();
            conn
        });
        let t = std::time::Instant::now();
        let mut got = None;
        while got.is_none() && t.elapsed() < Duration::from_secs(60) {
            match cam.poll() {
                Ok(Some(f)) => got = Some(f),
                Ok(None) => std::thread::sleep(Duration::from_micros(200)),
                Err(CameraError::Corrupt(_)) => {}
                Err(e) => panic!("{e}"),
            }
            assert!(cam.buffered() <= MAX_BUFFER, "{} buffered", cam.buffered());
        }
        assert_eq!(got, Some(frame(1)), "after {:?}", t.elapsed());
        drop(writer.join().unwrap());
    }

    #[test]
    fn recorder_and_replay_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let mut rec = Recorder::new(dir.path()).unwrap();
        rec.record(&frame(1)).unwrap();
        rec.record(&frame(2)).unwrap();
        std::fs::write(dir.path().join("frame-00002.hdpf"), b"not a frame").unwrap();
        let mut cam = ReplayCamera::open(dir.path()).unwrap();
        assert_eq!(cam.remaining(), 3);
        cam.request(40, 123).unwrap();
        let f = cam.poll().unwrap().unwrap();
        assert_eq!((f.seq, f.timestamp_us, f.depth[5]), (40, 123, 5.0));
        assert_eq!(cam.poll().unwrap(), None);
        cam.request(41, 124).unwrap();
        assert!(matches!(cam.request(42, 125), Err(CameraError::Corrupt(_))));
        assert!(matches!(cam.request(43, 126), Err(CameraError::Replay(_))));
        assert!(ReplayCamera::open(&dir.path().join("missing")).is_err());
    }
}
