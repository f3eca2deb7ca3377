//! The SITL depth camera: a TCP server on loopback speaking `hestia_wire`, and the
//! ground-truth score of what it has handed out.
//!
//! One client at a time (the onboard program); a new connection replaces the old one.
//! Requests are decoded from a streaming buffer; garbage and corrupt requests are
//! dropped and counted. Rendering is not done here: the caller renders at the true pose
//! with a [`crate::render::DepthRenderer`] and passes the encoded frame in.

use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::time::Duration;

use hestia_core::coverage::Coverage;
use hestia_core::fusion::{FusionError, FusionStats};
use hestia_core::{CameraFrame, Grid20, Intrinsics};
use hestia_wire::{self as wire, CaptureRequest, DepthHeader};
use serde::Serialize;

use crate::metrics::{self, EpisodeMetrics, Metrics};
use crate::render::Image;
use crate::truth::GroundTruth;

/// Largest request backlog kept from one client before it is dropped (a client that
/// sends megabytes of garbage is not a camera client).
const MAX_PENDING: usize = 64 * 1024;

/// Counters of the camera link.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct CameraStats {
    /// Connections accepted.
    pub connections: u64,
    /// Valid capture requests.
    pub requests: u64,
    /// Garbage or corrupt request bytes dropped (events).
    pub bad_requests: u64,
    /// Frames sent.
    pub frames_sent: u64,
    /// Frames deliberately corrupted before sending (`--corrupt-every`).
    pub frames_corrupted: u64,
    /// Answers of junk (`--camera-fault junk`).
    #[serde(default)]
    pub junk_sent: u64,
    /// Connections refused in a blackout (`--camera-fault blackout`).
    #[serde(default)]
    pub refused: u64,
}

/// The camera's TCP server.
#[derive(Debug)]
pub struct CameraServer {
    listener: TcpListener,
    client: Option<(TcpStream, Vec<u8>)>,
    /// Drop the client and refuse new ones (a blackout).
    pub refuse: bool,
    /// Counters.
    pub stats: CameraStats,
}

impl CameraServer {
    /// Binds `addr` (port 0 for a free port).
    pub fn bind(addr: SocketAddr) -> io::Result<Self> {
        let listener = TcpListener::bind(addr)?;
        listener.set_nonblocking(true)?;
        Ok(Self {
            listener,
            client: None,
            refuse: false,
            stats: CameraStats::default(),
        })
    }

    /// The bound address.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.listener.local_addr()
    }

    /// Accepts a new client and returns the capture requests received since last time.
    pub fn poll(&mut self) -> Vec<CaptureRequest> {
        if self.refuse {
            self.client = None;
            while self.listener.accept().is_ok() {
                self.stats.refused += 1;
            }
            return Vec::new();
        }
        if let Ok((s, _)) = self.listener.accept()
            && s.set_nonblocking(true).is_ok()
        {
            let _ = s.set_nodelay(true);
            self.stats.connections += 1;
            self.client = Some((s, Vec::new()));
        }
        let mut out = Vec::new();
        let Some((stream, buf)) = self.client.as_mut() else {
            return out;
        };
        let mut chunk = [0u8; 4096];
        let mut closed = false;
        loop {
            match stream.read(&mut chunk) {
                Ok(0) => {
                    closed = true;
                    break;
                }
                Ok(n) => buf.extend_from_slice(&chunk[..n]),
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(_) => {
                    closed = true;
                    break;
                }
            }
        }
        loop {
            match wire::decode_request(buf) {
                Ok(Some((r, n))) => {
                    self.stats.requests += 1;
                    out.push(r);
                    buf.drain(..n);
                }
                Ok(None) => break,
                Err(e) => {
                    self.stats.bad_requests += 1;
                    buf.drain(..e.discard().min(buf.len()));
                }
            }
        }
        if closed || buf.len() > MAX_PENDING {
            self.client = None;
        }
        out
    }

    /// Sends an encoded frame to the client (blocking, with a timeout).
    pub fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.send_raw(bytes)?;
        self.stats.frames_sent += 1;
        Ok(())
    }

    /// Sends bytes to the client as they are (blocking, with a timeout).
    pub fn send_raw(&mut self, bytes: &[u8]) -> io::Result<()> {
        let Some((stream, _)) = self.client.as_mut() else {
            return Err(io::Error::new(
                io::ErrorKind::NotConnected,
                "no camera client",
            ));
        };
        stream.set_nonblocking(false)?;
        stream.set_write_timeout(Some(Duration::from_secs(2)))?;
        let r = stream.write_all(bytes).and_then(|_| stream.flush());
        stream.set_nonblocking(true)?;
        if r.is_err() {
            self.client = None;
        }
        r
    }
}

/// Encodes a rendered frame: depth as rendered, grayscale quantised to u8
/// ([`wire::quantise_gray`]), stamped `timestamp_us` of `clock`.
pub fn encode(
    frame: &Image,
    seq: u32,
    timestamp_us: u64,
    clock: wire::StampClock,
) -> Result<Vec<u8>, wire::WireError> {
    let header = DepthHeader {
        seq,
        timestamp_us,
        clock,
        width: u16::try_from(frame.width).map_err(|_| wire::WireError::Encode)?,
        height: u16::try_from(frame.height).map_err(|_| wire::WireError::Encode)?,
    };
    let gray: Vec<u8> = frame
        .gray
        .iter()
        .copied()
        .map(wire::quantise_gray)
        .collect();
    let mut out = vec![0u8; header.encoded_len()];
    wire::encode_frame(&header, &frame.depth, &gray, &mut out)?;
    Ok(out)
}

/// Flips one payload byte so the frame fails its payload CRC (the header stays valid, so
/// the receiver skips exactly this frame).
pub fn corrupt(bytes: &mut [u8]) {
    if bytes.len() > wire::FRAME_HEADER_LEN {
        let i = wire::FRAME_HEADER_LEN + (bytes.len() - wire::FRAME_HEADER_LEN) / 2;
        bytes[i] ^= 0x5A;
    }
}

/// Scores the frames the camera handed out: fused with the core into the vehicle's own
/// grid, counted against the ground truth with [`crate::metrics`], as the benchmark does
/// (with the camera's own frames as the metric frames).
#[derive(Debug)]
pub struct Scorer {
    truth: GroundTruth,
    grid: Box<Grid20>,
    k: Intrinsics,
    metrics: EpisodeMetrics,
    voxel_cr: Vec<f32>,
    /// Frames fused.
    pub views: u32,
}

impl Scorer {
    /// A scorer over `truth` for a camera with intrinsics `k`.
    pub fn new(truth: GroundTruth, k: Intrinsics) -> Self {
        let grid = Box::new(Grid20::new(*truth.scene()));
        let metrics = EpisodeMetrics::new(&truth);
        Self {
            truth,
            grid,
            k,
            metrics,
            voxel_cr: Vec::new(),
            views: 0,
        }
    }

    /// Fuses a frame taken from `pose`.
    pub fn add(&mut self, pose: &CameraFrame, frame: &Image) -> Result<FusionStats, FusionError> {
        let s = self
            .grid
            .fuse_depth(&self.k, pose, &frame.depth_image(), 1)?;
        self.metrics.add_frame(&self.truth, frame, &self.k, pose);
        self.views += 1;
        self.voxel_cr.push(self.coverage().voxel_ratio());
        Ok(s)
    }

    /// All metrics so far (CR on the evaluation grid and at 1 m, face and point CR,
    /// Chamfer distance, AUC).
    pub fn metrics(&self) -> Metrics {
        Metrics {
            views: self.voxel_cr.len(),
            figures: self.metrics.figures(&self.truth, &self.grid),
            chamfer: self.metrics.chamfer(&self.truth),
            auc_1m: metrics::auc_percent(&self.voxel_cr),
            coverage: self.coverage(),
        }
    }

    /// Ground-truth coverage so far.
    pub fn coverage(&self) -> Coverage {
        self.truth.surface().coverage(&self.grid)
    }

    /// The ground truth.
    pub fn truth(&self) -> &GroundTruth {
        &self.truth
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_frames_and_garbage_over_tcp() {
        let mut server = CameraServer::bind("127.0.0.1:0".parse().unwrap()).unwrap();
        let mut c = TcpStream::connect(server.local_addr().unwrap()).unwrap();
        c.write_all(b"junk").unwrap();
        c.write_all(&CaptureRequest { seq: 3 }.encode()).unwrap();
        let mut got = Vec::new();
        for _ in 0..200 {
            got.extend(server.poll());
            if !got.is_empty() {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(got, vec![CaptureRequest { seq: 3 }]);
        assert_eq!(server.stats.bad_requests, 1);
        let mut f = Image::new(4, 2);
        f.depth[1] = 2.5;
        f.gray[1] = 0.5;
        let mut bytes = encode(&f, 3, 99, wire::StampClock::Vehicle).unwrap();
        server.send(&bytes).unwrap();
        let mut back = vec![0u8; bytes.len()];
        c.read_exact(&mut back).unwrap();
        let (v, n) = wire::decode_frame(&back).unwrap().unwrap();
        assert_eq!(
            (n, v.header.seq, v.header.timestamp_us),
            (bytes.len(), 3, 99)
        );
        assert_eq!(v.depth(1), Some(2.5));
        assert_eq!(v.gray()[1], 128);
        corrupt(&mut bytes);
        assert!(matches!(
            wire::decode_frame(&bytes),
            Err(wire::WireError::PayloadCrc { seq: 3, .. })
        ));
    }
}
