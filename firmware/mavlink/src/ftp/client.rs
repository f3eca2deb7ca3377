//! A MAVLink FTP client over the companion's MAVLink link: what `hestia flash` uploads a
//! model with, and what the end-to-end tests time uploads with.
//!
//! The wire format is the server's own ([`super::wire`]), and so is the CRC the upload
//! is checked with ([`ftp_crc32`], MAVLink FTP's convention, not zlib's).
//!
//! Why writes are pipelined: a ground link loses datagrams, and each WriteFile carries
//! 239 bytes, so a client that waits for every ACK before the next write spends a round
//! trip per 239 bytes and a whole retransmission timeout per loss (5 MB at 20 % loss each
//! way: many minutes). Here up to [`FtpOptions::window`] writes are outstanding, each
//! with its own `seq`, each retransmitted on its own timeout; the server writes each at
//! its offset, so a write applied twice changes nothing, and an ACK (which echoes the
//! request's offset) settles its write whichever transmission it answers. The timeout
//! follows the measured round trip (Jacobson/Karels, samples only from writes answered
//! on their first transmission, as Karn's rule says).
//!
//! Single requests (open, terminate, CRC) are resent byte for byte: the server answers a
//! request equal to its previous one from its record, so a resent CreateFile whose ACK
//! was lost is not refused as FileExists.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::{FILE_TRANSFER_PROTOCOL_DATA, MavMessage};
use thiserror::Error;

use super::{MAX_DATA, Nak, NakError, Opcode, PAYLOAD_LEN, Payload, WireError, ftp_crc32};
use crate::link::Link;
use crate::mavparse::Received;

/// Why an FTP operation failed.
#[derive(Debug, Error)]
pub enum FtpClientError {
    /// A request got no answer in all its tries.
    #[error("no answer to {op:?} after {tries} tries (is the companion serving MAVLink FTP?)")]
    NoAnswer {
        /// The request.
        op: Opcode,
        /// How many times it was sent.
        tries: u32,
    },
    /// The server refused a request.
    #[error("{op:?} refused by the server: {}", nak_text(.nak))]
    Refused {
        /// The request.
        op: Opcode,
        /// What the NAK said.
        nak: Nak,
    },
    /// An answer that cannot be what it claims (a NAK without a code, a short CRC).
    #[error("malformed answer to {op:?}: {why}")]
    Malformed {
        /// The request.
        op: Opcode,
        /// What is wrong with it.
        why: String,
    },
    /// A request that does not fit the payload (a path over 239 bytes).
    #[error("request does not fit an FTP payload: {0}")]
    Wire(#[from] WireError),
    /// Offsets are 32 bits.
    #[error("{0} bytes is more than MAVLink FTP can address")]
    TooLarge(usize),
    /// The server's CRC of the upload differs from the local one.
    #[error("upload corrupted: the server's CRC32 {server:08x} differs from the local {local:08x}")]
    CrcMismatch {
        /// CalcFileCRC32's answer.
        server: u32,
        /// The local file's.
        local: u32,
    },
}

/// A NAK in words.
fn nak_text(nak: &Nak) -> String {
    match (nak.error, nak.errno) {
        (NakError::FailErrno, Some(27)) => "file too large for the server (EFBIG)".into(),
        (NakError::FailErrno, Some(errno)) => format!("failed with errno {errno}"),
        (error, _) => format!("{error:?}"),
    }
}

/// How the client paces itself.
#[derive(Debug, Clone, Copy)]
pub struct FtpOptions {
    /// Writes outstanding at once.
    pub window: usize,
    /// Retransmission timeout of single requests, and the first one of writes (before a
    /// round trip was measured).
    pub timeout: Duration,
    /// The shortest retransmission timeout of writes, however short the round trip.
    pub min_timeout: Duration,
    /// Transmissions of one request before giving up: at 20 % loss each way a try fails
    /// 36 % of the time, so 40 tries all fail about once in 10^18.
    pub max_tries: u32,
}

impl Default for FtpOptions {
    fn default() -> Self {
        Self {
            window: 32,
            timeout: Duration::from_millis(250),
            min_timeout: Duration::from_millis(20),
            max_tries: 40,
        }
    }
}

/// How far an upload is.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    /// Bytes the server acknowledged.
    pub bytes: u64,
    /// Bytes in all.
    pub total: u64,
    /// Since the upload began.
    pub elapsed: Duration,
}

impl Progress {
    /// Bytes per second so far.
    pub fn rate(&self) -> f64 {
        self.bytes as f64 / self.elapsed.as_secs_f64().max(1e-9)
    }
}

/// What an upload took.
#[derive(Debug, Clone, Copy)]
pub struct UploadReport {
    /// Bytes written.
    pub bytes: u64,
    /// From the first request to the CRC's answer.
    pub elapsed: Duration,
    /// The file's MAVLink FTP CRC32, as the server computed it (equal to the local one).
    pub crc32: u32,
    /// WriteFile requests, first transmissions and resends.
    pub writes_sent: u64,
    /// Of which resends.
    pub retransmits: u64,
}

impl UploadReport {
    /// Bytes per second.
    pub fn rate(&self) -> f64 {
        self.bytes as f64 / self.elapsed.as_secs_f64().max(1e-9)
    }
}

/// A round-trip estimate and the retransmission timeout it gives (RFC 6298's rule).
#[derive(Debug, Clone, Copy)]
struct RoundTrip {
    srtt: Option<f64>,
    rttvar: f64,
    initial: Duration,
    min: Duration,
}

impl RoundTrip {
    /// The longest timeout, however slow the link looked.
    const MAX: Duration = Duration::from_secs(2);

    fn new(initial: Duration, min: Duration) -> Self {
        Self {
            srtt: None,
            rttvar: 0.0,
            initial,
            min,
        }
    }

    fn sample(&mut self, rtt: Duration) {
        let r = rtt.as_secs_f64();
        match self.srtt {
            None => {
                self.srtt = Some(r);
                self.rttvar = r / 2.0;
            }
            Some(s) => {
                self.rttvar = 0.75 * self.rttvar + 0.25 * (s - r).abs();
                self.srtt = Some(0.875 * s + 0.125 * r);
            }
        }
    }

    fn timeout(&self) -> Duration {
        match self.srtt {
            None => self.initial,
            Some(s) => Duration::from_secs_f64(s + 4.0 * self.rttvar).clamp(self.min, Self::MAX),
        }
    }
}

/// A write sent and not yet acknowledged.
#[derive(Debug)]
struct InFlight {
    raw: [u8; PAYLOAD_LEN],
    len: usize,
    sent: Instant,
    tries: u32,
}

/// A MAVLink FTP client talking to one server component.
#[derive(Debug)]
pub struct FtpClient {
    link: Link,
    /// Our system and component (what the link sends as).
    me: (u8, u8),
    /// The server's.
    target: (u8, u8),
    options: FtpOptions,
    seq: u16,
}

impl FtpClient {
    /// A client sending as `me` (the link's own ids) to the server `target`.
    pub fn new(link: Link, me: (u8, u8), target: (u8, u8), options: FtpOptions) -> Self {
        Self {
            link,
            me,
            target,
            options,
            seq: 0,
        }
    }

    /// The link, for other traffic between FTP operations.
    pub fn link_mut(&mut self) -> &mut Link {
        &mut self.link
    }

    /// The link back, once the transfers are done.
    pub fn into_link(self) -> Link {
        self.link
    }

    /// Uploads `bytes` as `path` on the server (created, or opened and truncated when it
    /// exists), checks the server's CRC32 of it against the local one, and reports.
    /// `progress` is called as writes are acknowledged (at most every 250 ms, and once
    /// at the end).
    pub fn upload(
        &mut self,
        path: &str,
        bytes: &[u8],
        progress: &mut dyn FnMut(&Progress),
    ) -> Result<UploadReport, FtpClientError> {
        if u32::try_from(bytes.len()).is_err() {
            return Err(FtpClientError::TooLarge(bytes.len()));
        }
        let start = Instant::now();
        self.request(Opcode::ResetSessions, 0, 0, &[])?;
        let path_bytes = path.as_bytes();
        let session = match self.request(Opcode::CreateFile, 0, 0, path_bytes) {
            Ok(ack) => ack.session,
            Err(FtpClientError::Refused { nak, .. }) if nak.error == NakError::FileExists => {
                let ack = self.request(Opcode::OpenFileWO, 0, 0, path_bytes)?;
                self.request(Opcode::TruncateFile, 0, 0, path_bytes)?;
                ack.session
            }
            Err(e) => return Err(e),
        };
        let (writes_sent, retransmits) = self.write_all(session, bytes, start, progress)?;
        self.request(Opcode::TerminateSession, session, 0, &[])?;
        let server = self.crc32(path)?;
        let local = ftp_crc32(bytes);
        if server != local {
            return Err(FtpClientError::CrcMismatch { server, local });
        }
        Ok(UploadReport {
            bytes: bytes.len() as u64,
            elapsed: start.elapsed(),
            crc32: server,
            writes_sent,
            retransmits,
        })
    }

    /// The server's CRC32 of `path` (CalcFileCRC32).
    pub fn crc32(&mut self, path: &str) -> Result<u32, FtpClientError> {
        let op = Opcode::CalcFileCRC32;
        let ack = self.request(op, 0, 0, path.as_bytes())?;
        let crc: [u8; 4] =
            ack.data
                .as_slice()
                .try_into()
                .map_err(|_| FtpClientError::Malformed {
                    op,
                    why: format!("{} bytes where a CRC32 has 4", ack.data.len()),
                })?;
        Ok(u32::from_le_bytes(crc))
    }

    /// Writes every 239-byte chunk of `bytes` in session `session`, a window of them in
    /// flight; (writes sent, of which resends).
    fn write_all(
        &mut self,
        session: u8,
        bytes: &[u8],
        start: Instant,
        progress: &mut dyn FnMut(&Progress),
    ) -> Result<(u64, u64), FtpClientError> {
        let op = Opcode::WriteFile;
        let total = bytes.len() as u64;
        let mut chunks = bytes.chunks(MAX_DATA).enumerate();
        let mut in_flight: BTreeMap<u32, InFlight> = BTreeMap::new();
        let mut rtt = RoundTrip::new(self.options.timeout, self.options.min_timeout);
        let (mut acked, mut sent, mut resent) = (0u64, 0u64, 0u64);
        let mut shown = start;
        let mut more = true;
        let window = self.options.window.max(1);
        while more || !in_flight.is_empty() {
            while more && in_flight.len() < window {
                let Some((i, chunk)) = chunks.next() else {
                    more = false;
                    break;
                };
                // i * 239 < bytes.len(), which fits a u32 (checked by `upload`).
                let offset = (i * MAX_DATA) as u32;
                let seq = self.next_seq();
                let raw = Payload::request(seq, session, op, offset, chunk)?.encode();
                self.send_raw(&raw);
                sent += 1;
                let f = InFlight {
                    raw,
                    len: chunk.len(),
                    sent: Instant::now(),
                    tries: 1,
                };
                in_flight.insert(offset, f);
            }
            let timeout = rtt.timeout();
            let now = Instant::now();
            for f in in_flight.values_mut() {
                if now.duration_since(f.sent) < timeout {
                    continue;
                }
                if f.tries >= self.options.max_tries {
                    return Err(FtpClientError::NoAnswer { op, tries: f.tries });
                }
                let raw = f.raw;
                f.tries += 1;
                f.sent = now;
                self.send_raw(&raw);
                sent += 1;
                resent += 1;
            }
            let next_due = in_flight
                .values()
                .map(|f| (f.sent + timeout).saturating_duration_since(now))
                .min()
                .unwrap_or(Duration::ZERO);
            for p in self.receive(next_due.max(Duration::from_millis(1))) {
                if p.req_opcode != op.as_u8() || p.session != session {
                    continue;
                }
                // An answer to a write already settled (a resend's) changes nothing.
                let Some(f) = in_flight.get(&p.offset) else {
                    continue;
                };
                if let Some(nak) = nak_of(&p, op)? {
                    return Err(FtpClientError::Refused { op, nak });
                }
                if f.tries == 1 {
                    rtt.sample(f.sent.elapsed());
                }
                acked += f.len as u64;
                in_flight.remove(&p.offset);
            }
            if shown.elapsed() >= Duration::from_millis(250) {
                shown = Instant::now();
                progress(&Progress {
                    bytes: acked,
                    total,
                    elapsed: start.elapsed(),
                });
            }
        }
        progress(&Progress {
            bytes: acked,
            total,
            elapsed: start.elapsed(),
        });
        Ok((sent, resent))
    }

    /// Sends one request and waits for its answer, resending the same bytes on each
    /// timeout: the ACK, or the NAK as [`FtpClientError::Refused`].
    fn request(
        &mut self,
        op: Opcode,
        session: u8,
        offset: u32,
        data: &[u8],
    ) -> Result<Payload, FtpClientError> {
        let seq = self.next_seq();
        let raw = Payload::request(seq, session, op, offset, data)?.encode();
        for _ in 0..self.options.max_tries {
            self.send_raw(&raw);
            let deadline = Instant::now() + self.options.timeout;
            while let Some(left) = deadline.checked_duration_since(Instant::now()) {
                for p in self.receive(left) {
                    if p.seq != seq.wrapping_add(1) || p.req_opcode != op.as_u8() {
                        continue;
                    }
                    return match nak_of(&p, op)? {
                        None => Ok(p),
                        Some(nak) => Err(FtpClientError::Refused { op, nak }),
                    };
                }
            }
        }
        Err(FtpClientError::NoAnswer {
            op,
            tries: self.options.max_tries,
        })
    }

    fn next_seq(&mut self) -> u16 {
        let seq = self.seq;
        self.seq = self.seq.wrapping_add(1);
        seq
    }

    /// One FILE_TRANSFER_PROTOCOL to the server (a lost one is what the resends are for).
    fn send_raw(&mut self, raw: &[u8; PAYLOAD_LEN]) {
        let (target_system, target_component) = self.target;
        self.link.send(&MavMessage::FILE_TRANSFER_PROTOCOL(
            FILE_TRANSFER_PROTOCOL_DATA {
                target_network: 0,
                target_system,
                target_component,
                payload: *raw,
            },
        ));
    }

    /// The FTP answers from the server to us that arrive within `wait` (after the
    /// first datagram, whatever else is queued); other traffic is dropped.
    fn receive(&mut self, wait: Duration) -> Vec<Payload> {
        let frames = self.link.recv(wait);
        frames
            .iter()
            .filter_map(|r| ftp_answer(r, self.me, self.target))
            .collect()
    }
}

/// The payload of a FILE_TRANSFER_PROTOCOL from `server` to `me` (or to all), if `r` is
/// one and it decodes.
fn ftp_answer(r: &Received, me: (u8, u8), server: (u8, u8)) -> Option<Payload> {
    let MavMessage::FILE_TRANSFER_PROTOCOL(f) = &r.message else {
        return None;
    };
    let from = (
        u8::try_from(r.header.system_id).ok()?,
        r.header.component_id,
    );
    let to_me = matches!(f.target_system, 0) || f.target_system == me.0;
    let to_me = to_me && (f.target_component == 0 || f.target_component == me.1);
    if from != server || !to_me {
        return None;
    }
    Payload::decode(&f.payload).ok()
}

/// What a NAK answering `op` says; `None` for an ACK.
fn nak_of(p: &Payload, op: Opcode) -> Result<Option<Nak>, FtpClientError> {
    p.nak_info().map_err(|e| FtpClientError::Malformed {
        op,
        why: e.to_string(),
    })
}

#[cfg(test)]
mod tests;
