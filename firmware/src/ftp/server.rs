//! The FTP server: requests in, responses out, files under one root.
//!
//! [`FtpServer::handle`] takes one request payload and returns its responses: one, or
//! up to [`BURST_PACKETS`] for a BurstReadFile, or none for a stray ACK/NAK (answering
//! those could make two FTP endpoints argue forever). It never panics on any bytes: what
//! does not decode, or asks for what may not be done, gets a NAK with the spec's code.
//! It keeps no clock; the program decides when idle sessions should go
//! ([`FtpServer::reset`]).
//!
//! Behaviour where the spec leaves room, chosen to work with the real clients:
//!
//! - **Sequence numbers.** A response carries the request's `seq` plus one; each further
//!   packet of a burst one more (MAVSDK drops a packet whose `seq` it saw last). A
//!   request byte-for-byte equal to the previous one is a resend (its answer was lost):
//!   the recorded responses go out again and nothing is executed twice, so a resent
//!   CreateFile does not fail with FileExists and a resent WriteFile is not reapplied.
//!   Only the previous request counts, as in ArduPilot's server; remembering more would
//!   replay stale answers to a new client run that repeats an old request (pymavlink
//!   starts every run with the same ResetSessions).
//! - **Sessions.** The client picks the id: the ACK of an open carries the request's
//!   `session`, because pymavlink discards replies for another session than the one it
//!   sent and MAVSDK keeps using the id it sent. Opening on an id already open replaces
//!   that session (its client has abandoned it: MAVSDK always opens with 0). Past
//!   `max_sessions` open sessions, opens get NoSessionsAvailable.
//! - **CreateFile** fails with FileExists on an existing path (PX4's `O_EXCL`; the spec
//!   says both this and "truncates"; ArduPilot truncates). OpenFileWO opens or creates
//!   without truncating; TruncateFile shortens. Its ACK, like OpenFileRO's, carries the
//!   file's current size.
//! - **Reads.** ReadFile and BurstReadFile read `size` bytes per packet (0 means the
//!   whole field); pymavlink asks for 80 and judges EOF by a short packet. A burst ends
//!   at [`BURST_PACKETS`] packets or the end of the file, its last packet flagged
//!   `burst_complete`; the client asks again from the next offset, and past the end gets
//!   a NAK EOF whose `offset` is the request's (pymavlink treats a larger one as lost
//!   data).
//! - **Writes** land at `offset` directly in the file (the activation step elsewhere
//!   checks CRC/SHA before using it), so a repeated offset is idempotent. A write ending
//!   past `max_file_bytes`, or a truncation past it, gets FailErrno EFBIG. ACKs echo the
//!   request's `offset`: pymavlink matches write ACKs to blocks by it.
//! - **Listing.** Entries are sorted by name so the `offset` (entry index) of the next
//!   request means the same list; only regular files and directories are listed
//!   (symbolic links, sockets and names the format cannot carry are left out); an
//!   `offset` at or past the end, an empty directory included, gets NAK EOF.
//! - **Errors.** Not found gives FileNotFound, exists gives FileExists, a path the jail
//!   refuses gives FileProtected (a malformed one InvalidDataSize or Fail), the root
//!   itself as the target of a remove, rename or truncation gives FileProtected; other
//!   file-system errors give FailErrno with the errno (Linux numbers).

use std::collections::BTreeMap;
use std::fs::{self, File, OpenOptions};
use std::io::{self, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use thiserror::Error;

use super::crc::FtpCrc32;
use super::jail::{Jail, JailError, Resolved, request_paths};
use super::listing::DirEntry;
use super::wire::{
    Data, MAX_DATA, Nak, NakError, Opcode, PAYLOAD_LEN, Payload, RawHeader, WireError,
};

/// Packets in one burst at most: about 7.6 KiB at full size, well under a second on a
/// 57600-baud radio. The client asks for the next burst as this one completes.
pub const BURST_PACKETS: usize = 32;

/// `EISDIR`: a directory where a file is needed.
const EISDIR: u8 = 21;
/// `EFBIG`: past the size cap.
const EFBIG: u8 = 27;

/// What the server allows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FtpLimits {
    /// Largest file a client may write (the end of a write, or a truncation length).
    pub max_file_bytes: u64,
    /// Sessions open at once (1 to 256: ids are one byte).
    pub max_sessions: usize,
}

/// Why the server could not start.
#[derive(Debug, Error)]
pub enum FtpError {
    /// The root could not be created.
    #[error("FTP root {path}: {source}")]
    CreateRoot {
        /// The root asked for.
        path: PathBuf,
        /// What failed.
        source: io::Error,
    },
    /// The root is not a usable directory.
    #[error("FTP root: {0}")]
    Root(#[from] JailError),
    /// `max_sessions` is outside 1..=256.
    #[error("FTP max_sessions must be 1 to 256 (session ids are one byte), not {0}")]
    MaxSessions(usize),
}

/// What a session was opened for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    Read,
    Write,
}

/// An open file.
#[derive(Debug)]
struct Session {
    file: File,
    mode: Mode,
}

/// The previous request and what was answered.
#[derive(Debug)]
struct Exchange {
    request: [u8; PAYLOAD_LEN],
    responses: Vec<[u8; PAYLOAD_LEN]>,
}

/// Where a request's responses go: the reply `seq`, the request's session, opcode byte
/// and offset.
#[derive(Debug, Clone, Copy)]
struct Reply {
    seq: u16,
    session: u8,
    req_opcode: u8,
    offset: u32,
}

impl Reply {
    fn to(header: &RawHeader) -> Reply {
        Reply {
            seq: header.seq.wrapping_add(1),
            session: header.session,
            req_opcode: header.opcode,
            offset: header.offset,
        }
    }

    fn ack(&self, data: Data) -> Payload {
        Payload::ack(self.seq, self.session, self.req_opcode, self.offset, data)
    }

    fn nak(&self, nak: Nak) -> Payload {
        Payload::nak(self.seq, self.session, self.req_opcode, self.offset, nak)
    }

    fn answer(&self, outcome: Result<Data, Nak>) -> Payload {
        match outcome {
            Ok(data) => self.ack(data),
            Err(nak) => self.nak(nak),
        }
    }
}

/// A MAVLink FTP server over one directory.
#[derive(Debug)]
pub struct FtpServer {
    jail: Jail,
    limits: FtpLimits,
    sessions: BTreeMap<u8, Session>,
    last: Option<Exchange>,
}

impl FtpServer {
    /// Serves `root`, created if missing, canonicalised.
    pub fn new(root: PathBuf, limits: FtpLimits) -> Result<FtpServer, FtpError> {
        if !(1..=256).contains(&limits.max_sessions) {
            return Err(FtpError::MaxSessions(limits.max_sessions));
        }
        fs::create_dir_all(&root).map_err(|source| FtpError::CreateRoot {
            path: root.clone(),
            source,
        })?;
        Ok(FtpServer {
            jail: Jail::new(&root)?,
            limits,
            sessions: BTreeMap::new(),
            last: None,
        })
    }

    /// The canonical root served.
    pub fn root(&self) -> &Path {
        self.jail.root()
    }

    /// The limits.
    pub fn limits(&self) -> FtpLimits {
        self.limits
    }

    /// Sessions open now.
    pub fn open_sessions(&self) -> usize {
        self.sessions.len()
    }

    /// Closes every session and forgets the previous request (for the program, when
    /// the client has gone quiet).
    pub fn reset(&mut self) {
        self.sessions.clear();
        self.last = None;
    }

    /// Answers one request payload (see the module documentation).
    pub fn handle(&mut self, request: &[u8; PAYLOAD_LEN]) -> Vec<[u8; PAYLOAD_LEN]> {
        if let Some(last) = &self.last
            && last.request == *request
        {
            return last.responses.clone();
        }
        let responses: Vec<_> = self.execute(request).iter().map(Payload::encode).collect();
        // A stray ACK/NAK (no response) leaves the record of the last real request.
        if !responses.is_empty() {
            self.last = Some(Exchange {
                request: *request,
                responses: responses.clone(),
            });
        }
        responses
    }

    fn execute(&mut self, raw: &[u8; PAYLOAD_LEN]) -> Vec<Payload> {
        let header = RawHeader::read(raw);
        if header.opcode == Opcode::Ack as u8 || header.opcode == Opcode::Nak as u8 {
            return Vec::new();
        }
        let reply = Reply::to(&header);
        let request = match Payload::decode(raw) {
            Ok(request) => request,
            Err(WireError::SizeTooLarge { .. }) => {
                return vec![reply.nak(Nak::new(NakError::InvalidDataSize))];
            }
            Err(_) => return vec![reply.nak(Nak::new(NakError::UnknownCommand))],
        };
        let outcome = match request.opcode {
            Opcode::BurstReadFile => return self.burst(&request, reply),
            Opcode::Ack | Opcode::Nak => return Vec::new(),
            Opcode::None => Ok(Data::EMPTY),
            Opcode::TerminateSession => self.terminate(request.session),
            Opcode::ResetSessions => {
                self.sessions.clear();
                Ok(Data::EMPTY)
            }
            Opcode::OpenFileRO | Opcode::CreateFile | Opcode::OpenFileWO => self.open(&request),
            Opcode::ReadFile => self.read(&request),
            Opcode::WriteFile => self.write(&request),
            Opcode::ListDirectory => self.list(&request),
            Opcode::RemoveFile => self.remove(&request, false),
            Opcode::RemoveDirectory => self.remove(&request, true),
            Opcode::CreateDirectory => self.create_directory(&request),
            Opcode::TruncateFile => self.truncate(&request),
            Opcode::Rename => self.rename(&request),
            Opcode::CalcFileCRC32 => self.crc32(&request),
        };
        vec![reply.answer(outcome)]
    }

    /// The request's path under the root.
    fn resolve(&self, request: &Payload) -> Result<Resolved, Nak> {
        self.jail
            .resolve_bytes(request.data.as_slice())
            .map_err(|e| jail_nak(&e, request.opcode))
    }

    fn terminate(&mut self, session: u8) -> Result<Data, Nak> {
        let session = self
            .sessions
            .remove(&session)
            .ok_or(Nak::new(NakError::InvalidSession))?;
        if session.mode == Mode::Write {
            // The upload is complete as far as the client is concerned.
            session.file.sync_all().map_err(|e| io_nak(&e))?;
        }
        Ok(Data::EMPTY)
    }

    fn open(&mut self, request: &Payload) -> Result<Data, Nak> {
        // A client opening on an id it holds has abandoned the old transfer.
        self.sessions.remove(&request.session);
        if self.sessions.len() >= self.limits.max_sessions {
            return Err(Nak::new(NakError::NoSessionsAvailable));
        }
        let target = self.resolve(request)?;
        let (file, mode) = match request.opcode {
            Opcode::OpenFileRO => (File::open(&target.path), Mode::Read),
            Opcode::CreateFile if target.is_root => return Err(Nak::new(NakError::FileExists)),
            Opcode::CreateFile => (
                OpenOptions::new()
                    .write(true)
                    .create_new(true)
                    .open(&target.path),
                Mode::Write,
            ),
            _ if target.is_root => return Err(Nak::errno(EISDIR)),
            _ => (
                OpenOptions::new()
                    .write(true)
                    .create(true)
                    .truncate(false)
                    .open(&target.path),
                Mode::Write,
            ),
        };
        let file = file.map_err(|e| io_nak(&e))?;
        let meta = file.metadata().map_err(|e| io_nak(&e))?;
        if !meta.is_file() {
            return Err(Nak::errno(EISDIR));
        }
        let size = u32::try_from(meta.len()).map_err(|_| Nak::errno(EFBIG));
        let data = match request.opcode {
            Opcode::CreateFile => Data::EMPTY,
            _ => Data::truncated(&size?.to_le_bytes()),
        };
        self.sessions
            .insert(request.session, Session { file, mode });
        Ok(data)
    }

    /// The file of an open session in `mode`.
    fn session_file(&mut self, session: u8, mode: Mode) -> Result<&mut File, Nak> {
        let session = self
            .sessions
            .get_mut(&session)
            .ok_or(Nak::new(NakError::InvalidSession))?;
        if session.mode != mode {
            return Err(Nak::new(NakError::Fail));
        }
        Ok(&mut session.file)
    }

    fn read(&mut self, request: &Payload) -> Result<Data, Nak> {
        let count = read_count(request);
        let file = self.session_file(request.session, Mode::Read)?;
        let offset = u64::from(request.offset);
        if offset >= file.metadata().map_err(|e| io_nak(&e))?.len() {
            return Err(Nak::new(NakError::Eof));
        }
        let mut buf = [0u8; MAX_DATA];
        let n = read_at(file, offset, &mut buf[..count]).map_err(|e| io_nak(&e))?;
        if n == 0 {
            return Err(Nak::new(NakError::Eof));
        }
        Ok(Data::truncated(&buf[..n]))
    }

    fn burst(&mut self, request: &Payload, reply: Reply) -> Vec<Payload> {
        let count = read_count(request);
        let file = match self.session_file(request.session, Mode::Read) {
            Ok(file) => file,
            Err(nak) => return vec![reply.nak(nak)],
        };
        let len = match file.metadata() {
            Ok(meta) => meta.len(),
            Err(e) => return vec![reply.nak(io_nak(&e))],
        };
        let mut out = Vec::new();
        let mut packet = reply;
        let mut offset = request.offset;
        let mut buf = [0u8; MAX_DATA];
        loop {
            packet.offset = offset;
            let n = match read_at(file, u64::from(offset), &mut buf[..count]) {
                Ok(n) => n,
                Err(e) => {
                    out.push(packet.nak(io_nak(&e)));
                    break;
                }
            };
            if n == 0 {
                // At the end already (or the file shrank): the end of the transfer.
                if out.is_empty() {
                    out.push(packet.nak(Nak::new(NakError::Eof)));
                }
                break;
            }
            let next = u64::from(offset) + n as u64;
            let mut ack = packet.ack(Data::truncated(&buf[..n]));
            let next = u32::try_from(next).ok().filter(|&next| {
                out.len() + 1 < BURST_PACKETS && n == count && u64::from(next) < len
            });
            ack.burst_complete = next.is_none();
            out.push(ack);
            let Some(next) = next else { break };
            offset = next;
            packet.seq = packet.seq.wrapping_add(1);
        }
        if let Some(last) = out.last_mut() {
            // A burst cut short (the file shrank) still ends with its flag.
            last.burst_complete = last.opcode == Opcode::Ack;
        }
        out
    }

    fn write(&mut self, request: &Payload) -> Result<Data, Nak> {
        let max = self.limits.max_file_bytes;
        let file = self.session_file(request.session, Mode::Write)?;
        let data = request.data.as_slice();
        let offset = u64::from(request.offset);
        if offset + data.len() as u64 > max {
            return Err(Nak::errno(EFBIG));
        }
        file.seek(SeekFrom::Start(offset))
            .and_then(|_| file.write_all(data))
            .map_err(|e| io_nak(&e))?;
        Ok(Data::EMPTY)
    }

    fn list(&self, request: &Payload) -> Result<Data, Nak> {
        let dir = self.resolve(request)?;
        let entries = listable_entries(&dir.path).map_err(|e| io_nak(&e))?;
        let first = usize::try_from(request.offset).unwrap_or(usize::MAX);
        let rest = entries.get(first..).filter(|rest| !rest.is_empty());
        let rest = rest.ok_or(Nak::new(NakError::Eof))?;
        let mut out = Vec::with_capacity(MAX_DATA);
        for entry in rest {
            let bytes = entry.encode();
            if out.len() + bytes.len() > MAX_DATA {
                break;
            }
            out.extend_from_slice(&bytes);
        }
        Ok(Data::truncated(&out))
    }

    fn remove(&self, request: &Payload, directory: bool) -> Result<Data, Nak> {
        let target = self.resolve(request)?;
        if target.is_root {
            return Err(Nak::new(NakError::FileProtected));
        }
        let removed = if directory {
            fs::remove_dir(&target.path)
        } else {
            fs::remove_file(&target.path)
        };
        removed.map_err(|e| io_nak(&e))?;
        Ok(Data::EMPTY)
    }

    fn create_directory(&self, request: &Payload) -> Result<Data, Nak> {
        let target = self.resolve(request)?;
        if target.is_root {
            return Err(Nak::new(NakError::FileExists));
        }
        fs::create_dir(&target.path).map_err(|e| io_nak(&e))?;
        Ok(Data::EMPTY)
    }

    fn truncate(&self, request: &Payload) -> Result<Data, Nak> {
        let target = self.resolve(request)?;
        if target.is_root {
            return Err(Nak::new(NakError::FileProtected));
        }
        let len = u64::from(request.offset);
        if len > self.limits.max_file_bytes {
            return Err(Nak::errno(EFBIG));
        }
        let file = OpenOptions::new()
            .write(true)
            .open(&target.path)
            .map_err(|e| io_nak(&e))?;
        if !file.metadata().map_err(|e| io_nak(&e))?.is_file() {
            return Err(Nak::errno(EISDIR));
        }
        file.set_len(len).map_err(|e| io_nak(&e))?;
        Ok(Data::EMPTY)
    }

    fn rename(&self, request: &Payload) -> Result<Data, Nak> {
        let (from, to) =
            request_paths(request.data.as_slice()).map_err(|e| jail_nak(&e, request.opcode))?;
        let resolve = |p| {
            self.jail
                .resolve(p)
                .map_err(|e| jail_nak(&e, request.opcode))
        };
        let (from, to) = (resolve(from)?, resolve(to)?);
        if from.is_root || to.is_root {
            return Err(Nak::new(NakError::FileProtected));
        }
        fs::rename(&from.path, &to.path).map_err(|e| io_nak(&e))?;
        Ok(Data::EMPTY)
    }

    fn crc32(&self, request: &Payload) -> Result<Data, Nak> {
        let target = self.resolve(request)?;
        let mut file = File::open(&target.path).map_err(|e| io_nak(&e))?;
        if !file.metadata().map_err(|e| io_nak(&e))?.is_file() {
            return Err(Nak::errno(EISDIR));
        }
        let mut crc = FtpCrc32::new();
        let mut buf = vec![0u8; 64 * 1024];
        loop {
            match file.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => crc.update(&buf[..n]),
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(io_nak(&e)),
            }
        }
        Ok(Data::truncated(&crc.finish().to_le_bytes()))
    }
}

/// Bytes a read request asks for: its `size`, 0 meaning the whole data field.
fn read_count(request: &Payload) -> usize {
    match usize::from(request.data.len()) {
        0 => MAX_DATA,
        n => n.min(MAX_DATA),
    }
}

/// Reads from `offset` until `buf` is full or the file ends.
fn read_at(file: &mut File, offset: u64, buf: &mut [u8]) -> io::Result<usize> {
    file.seek(SeekFrom::Start(offset))?;
    let mut filled = 0;
    while filled < buf.len() {
        match file.read(&mut buf[filled..]) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(filled)
}

/// The entries of `dir` a listing shows, sorted by name: regular files and directories
/// whose names the format can carry and whose entry fits one packet.
fn listable_entries(dir: &Path) -> io::Result<Vec<DirEntry>> {
    let mut named = Vec::new();
    for entry in fs::read_dir(dir)? {
        // An entry that vanished or cannot be read is left out, not fatal.
        let Ok(entry) = entry else { continue };
        let Ok(name) = entry.file_name().into_string() else {
            continue;
        };
        let Ok(kind) = entry.file_type() else {
            continue;
        };
        if !DirEntry::sendable_name(&name) {
            continue;
        }
        let listed = if kind.is_file() {
            let Ok(meta) = entry.metadata() else { continue };
            DirEntry::File {
                name: name.clone(),
                size: meta.len(),
            }
        } else if kind.is_dir() {
            DirEntry::Directory { name: name.clone() }
        } else {
            // Symbolic links (which could point anywhere) and special files.
            continue;
        };
        if listed.encode().len() <= MAX_DATA {
            named.push((name, listed));
        }
    }
    named.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(named.into_iter().map(|(_, entry)| entry).collect())
}

/// The NAK for a file-system error.
fn io_nak(e: &io::Error) -> Nak {
    match e.kind() {
        io::ErrorKind::NotFound => Nak::new(NakError::FileNotFound),
        io::ErrorKind::AlreadyExists => Nak::new(NakError::FileExists),
        _ => match e.raw_os_error().and_then(|n| u8::try_from(n).ok()) {
            Some(errno) => Nak::errno(errno),
            None => Nak::new(NakError::Fail),
        },
    }
}

/// The NAK for a refused or unreadable request path.
fn jail_nak(e: &JailError, opcode: Opcode) -> Nak {
    match e {
        JailError::InteriorNul | JailError::MissingSecondPath => {
            Nak::new(NakError::InvalidDataSize)
        }
        JailError::NotUtf8 => Nak::new(NakError::Fail),
        JailError::ParentComponent | JailError::Escapes(_) | JailError::DanglingLink(_) => {
            log::warn!("FTP {opcode:?} refused: {e}");
            Nak::new(NakError::FileProtected)
        }
        JailError::Io { source, .. } => io_nak(source),
    }
}
