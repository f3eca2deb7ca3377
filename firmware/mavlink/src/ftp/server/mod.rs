//! The FTP server: requests in, responses out, files under one root.
//!
//! [`FtpServer::handle_from`] takes one request payload and the [`Sender`] it came from
//! (its MAVLink system and component) and returns its responses: one, or up to
//! [`BURST_PACKETS`] for a BurstReadFile, or none for a stray ACK/NAK (answering those
//! could make two FTP endpoints argue forever). It never panics on any bytes: what does
//! not decode, or asks for what may not be done, gets a NAK with the spec's code. It
//! keeps no clock; the program decides when a quiet sender's sessions should go
//! ([`FtpServer::reset_sender`]). [`FtpServer::handle`] is the same for a server with
//! one client (tests, tools on a private link).
//!
//! Behaviour where the spec leaves room, chosen to work with the real clients:
//!
//! - **Sequence numbers.** A response carries the request's `seq` plus one; each further
//!   packet of a burst one more (MAVSDK drops a packet whose `seq` it saw last). A
//!   request byte-for-byte equal to the previous one is a resend (its answer was lost):
//!   the recorded responses go out again and nothing is executed twice, so a resent
//!   CreateFile does not fail with FileExists and a resent WriteFile is not reapplied.
//!   Only each sender's previous request counts, as in ArduPilot's server; remembering
//!   more would replay stale answers to a new client run that repeats an old request
//!   (pymavlink starts every run with the same ResetSessions). The same bytes from
//!   another sender are a new request. The last [`RESEND_SENDERS`] senders are
//!   remembered.
//! - **Sessions** belong to the sender that opened them. The client picks the id: the
//!   ACK of an open carries the request's `session`, because pymavlink discards replies
//!   for another session than the one it sent and MAVSDK keeps using the id it sent; so
//!   two clients may both hold an id 0, each its own. A request naming a session its
//!   sender does not hold gets InvalidSession and touches nothing, TerminateSession and
//!   ResetSessions close only the sender's own. Opening on an id the sender holds
//!   replaces that session (its client has abandoned it: MAVSDK always opens with 0).
//!   Past `max_sessions` open sessions (all senders together), opens get
//!   NoSessionsAvailable.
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
//! - **Quota.** The regular files under the root, all together, stay within the quota
//!   ([`FtpServer::with_max_total_bytes`]; none by default): the root is walked once at
//!   start and the total kept as files grow, shrink, are replaced or removed. A write or
//!   truncation that would take it past the quota, or a create (CreateFile, or OpenFileWO
//!   of a missing file) while it is reached, gets FailErrno ENOSPC. The server assumes
//!   it is the only writer under the root (the model store only reads there).
//! - **Failed uploads leave nothing.** When a write on a session fails (EFBIG, ENOSPC or
//!   a file-system error) and that session created its file, the session is closed and
//!   the partial file removed, if the path still names it; a file that existed before
//!   its session opened it is never removed.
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
use std::io;
use std::path::{Path, PathBuf};

use thiserror::Error;

mod paths;

use super::disk::{
    EISDIR, ENOSPC, Usage, bytes_under, io_nak, jail_nak, open_answer, read_at, same_file, write_at,
};
use super::jail::{Jail, JailError, Resolved};
use super::wire::{
    Data, MAX_DATA, Nak, NakError, Opcode, PAYLOAD_LEN, Payload, RawHeader, WireError,
};

/// Packets in one burst at most: about 7.6 KiB at full size, well under a second on a
/// 57600-baud radio. The client asks for the next burst as this one completes.
pub const BURST_PACKETS: usize = 32;

/// Senders whose previous request is remembered for resends; the one heard from least
/// recently is forgotten first. Bounds the record at about 130 KiB however many senders
/// (system ids are cheap to spoof on an unsigned link).
pub const RESEND_SENDERS: usize = 16;

/// Who sent a request: its MAVLink (system, component).
pub type Sender = (u8, u8);

/// The sender [`FtpServer::handle`] serves as.
pub const ONLY_SENDER: Sender = (0, 0);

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
    /// The file's path when this session created it (removed if its upload fails).
    created: Option<PathBuf>,
}

/// A sender's previous request and what was answered.
#[derive(Debug)]
struct Exchange {
    sender: Sender,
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

/// Sessions by sender and id.
type Sessions = BTreeMap<(Sender, u8), Session>;

/// A MAVLink FTP server over one directory.
#[derive(Debug)]
pub struct FtpServer {
    jail: Jail,
    limits: FtpLimits,
    sessions: Sessions,
    /// Each recent sender's previous exchange, the least recently heard first.
    last: Vec<Exchange>,
    usage: Usage,
}

impl FtpServer {
    /// Serves `root`, created if missing, canonicalised, with no quota; the regular files
    /// already under it are counted (for [`FtpServer::with_max_total_bytes`]).
    pub fn new(root: PathBuf, limits: FtpLimits) -> Result<FtpServer, FtpError> {
        if !(1..=256).contains(&limits.max_sessions) {
            return Err(FtpError::MaxSessions(limits.max_sessions));
        }
        fs::create_dir_all(&root).map_err(|source| FtpError::CreateRoot {
            path: root.clone(),
            source,
        })?;
        let jail = Jail::new(&root)?;
        let used = bytes_under(jail.root());
        Ok(FtpServer {
            jail,
            limits,
            sessions: BTreeMap::new(),
            last: Vec::new(),
            usage: Usage {
                used,
                max: u64::MAX,
            },
        })
    }

    /// The same server with the regular files under the root, all together, kept within
    /// `max_total_bytes` (see the module documentation).
    pub fn with_max_total_bytes(mut self, max_total_bytes: u64) -> FtpServer {
        self.usage.max = max_total_bytes;
        if self.usage.full() {
            log::warn!(
                "FTP root {} holds {} bytes, the quota is {max_total_bytes}: uploads are refused until files are removed",
                self.root().display(),
                self.usage.used
            );
        }
        self
    }

    /// Bytes in regular files under the root, as counted.
    pub fn used_bytes(&self) -> u64 {
        self.usage.used
    }

    /// The quota (`u64::MAX`: none).
    pub fn max_total_bytes(&self) -> u64 {
        self.usage.max
    }

    /// The canonical root served.
    pub fn root(&self) -> &Path {
        self.jail.root()
    }

    /// The limits.
    pub fn limits(&self) -> FtpLimits {
        self.limits
    }

    /// Sessions open now, all senders'.
    pub fn open_sessions(&self) -> usize {
        self.sessions.len()
    }

    /// Sessions `sender` holds now.
    pub fn open_sessions_of(&self, sender: Sender) -> usize {
        self.sessions.keys().filter(|(s, _)| *s == sender).count()
    }

    /// Closes every session and forgets every previous request.
    pub fn reset(&mut self) {
        self.sessions.clear();
        self.last.clear();
    }

    /// Closes `sender`'s sessions and forgets its previous request (for the program,
    /// when that client has gone quiet); the others' are kept.
    pub fn reset_sender(&mut self, sender: Sender) {
        self.sessions.retain(|(s, _), _| *s != sender);
        self.last.retain(|e| e.sender != sender);
    }

    /// Answers one request payload from the one client ([`ONLY_SENDER`]).
    pub fn handle(&mut self, request: &[u8; PAYLOAD_LEN]) -> Vec<[u8; PAYLOAD_LEN]> {
        self.handle_from(ONLY_SENDER, request)
    }

    /// Answers one request payload from `sender` (see the module documentation).
    pub fn handle_from(
        &mut self,
        sender: Sender,
        request: &[u8; PAYLOAD_LEN],
    ) -> Vec<[u8; PAYLOAD_LEN]> {
        let previous = self.last.iter().position(|e| e.sender == sender);
        if let Some(i) = previous
            && self.last[i].request == *request
        {
            let resent = self.last.remove(i);
            let responses = resent.responses.clone();
            self.last.push(resent);
            return responses;
        }
        let responses: Vec<_> = self
            .execute(sender, request)
            .iter()
            .map(Payload::encode)
            .collect();
        // A stray ACK/NAK (no response) leaves the record of the last real request.
        if !responses.is_empty() {
            if let Some(i) = previous {
                self.last.remove(i);
            } else if self.last.len() >= RESEND_SENDERS {
                self.last.remove(0);
            }
            self.last.push(Exchange {
                sender,
                request: *request,
                responses: responses.clone(),
            });
        }
        responses
    }

    fn execute(&mut self, sender: Sender, raw: &[u8; PAYLOAD_LEN]) -> Vec<Payload> {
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
        let session = (sender, request.session);
        let outcome = match request.opcode {
            Opcode::BurstReadFile => return self.burst(session, &request, reply),
            Opcode::Ack | Opcode::Nak => return Vec::new(),
            Opcode::None => Ok(Data::EMPTY),
            Opcode::TerminateSession => self.terminate(session),
            Opcode::ResetSessions => {
                self.sessions.retain(|(s, _), _| *s != sender);
                Ok(Data::EMPTY)
            }
            Opcode::OpenFileRO | Opcode::CreateFile | Opcode::OpenFileWO => {
                self.open(session, &request)
            }
            Opcode::ReadFile => self.read(session, &request),
            Opcode::WriteFile => self.write(session, &request),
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

    fn terminate(&mut self, session: SessionKey) -> Result<Data, Nak> {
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

    fn open(&mut self, key: SessionKey, request: &Payload) -> Result<Data, Nak> {
        // A client opening on an id it holds has abandoned the old transfer.
        self.sessions.remove(&key);
        if self.sessions.len() >= self.limits.max_sessions {
            return Err(Nak::new(NakError::NoSessionsAvailable));
        }
        let target = self.resolve(request)?;
        let create = || {
            OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&target.path)
        };
        let (file, mode, created) = match request.opcode {
            Opcode::OpenFileRO => (File::open(&target.path), Mode::Read, false),
            Opcode::CreateFile if target.is_root => return Err(Nak::new(NakError::FileExists)),
            Opcode::CreateFile if self.usage.full() => return Err(Nak::errno(ENOSPC)),
            Opcode::CreateFile => (create(), Mode::Write, true),
            _ if target.is_root => return Err(Nak::errno(EISDIR)),
            // OpenFileWO: the existing file, or a new one while there is room.
            _ => {
                let existing = || OpenOptions::new().write(true).open(&target.path);
                if self.usage.full() {
                    match existing() {
                        Err(e) if e.kind() == io::ErrorKind::NotFound => {
                            return Err(Nak::errno(ENOSPC));
                        }
                        opened => (opened, Mode::Write, false),
                    }
                } else {
                    match create() {
                        Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {
                            (existing(), Mode::Write, false)
                        }
                        made => (made, Mode::Write, true),
                    }
                }
            }
        };
        let file = file.map_err(|e| io_nak(&e))?;
        let created = created.then(|| target.path.clone());
        let opened = open_answer(&file, request.opcode);
        if opened.is_err()
            && let Some(path) = &created
        {
            // Nothing to leave behind of an open that failed after creating.
            let _ = fs::remove_file(path);
        }
        let data = opened?;
        let session = Session {
            file,
            mode,
            created,
        };
        self.sessions.insert(key, session);
        Ok(data)
    }

    fn read(&mut self, key: SessionKey, request: &Payload) -> Result<Data, Nak> {
        let count = read_count(request);
        let file = &mut session_in(&mut self.sessions, key, Mode::Read)?.file;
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

    fn burst(&mut self, key: SessionKey, request: &Payload, reply: Reply) -> Vec<Payload> {
        let count = read_count(request);
        let file = match session_in(&mut self.sessions, key, Mode::Read) {
            Ok(session) => &mut session.file,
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

    fn write(&mut self, key: SessionKey, request: &Payload) -> Result<Data, Nak> {
        let max_file = self.limits.max_file_bytes;
        let session = session_in(&mut self.sessions, key, Mode::Write)?;
        let written = write_at(
            &mut session.file,
            u64::from(request.offset),
            request.data.as_slice(),
            max_file,
            &mut self.usage,
        );
        if written.is_err() && session.created.is_some() {
            self.abandon(key);
        }
        written.map(|()| Data::EMPTY)
    }

    /// Closes a session whose upload failed and removes the file it created, if its
    /// path still names that file (a file renamed over it since is not ours to remove).
    fn abandon(&mut self, key: SessionKey) {
        let Some(session) = self.sessions.remove(&key) else {
            return;
        };
        let Some(path) = session.created else { return };
        let Ok(ours) = session.file.metadata() else {
            return;
        };
        let named = fs::symlink_metadata(&path).is_ok_and(|m| same_file(&m, &ours));
        if !named {
            return;
        }
        match fs::remove_file(&path) {
            Ok(()) => {
                self.usage.resized(ours.len(), 0);
                log::info!("FTP: failed upload {} removed", path.display());
            }
            Err(e) => log::warn!("FTP: cannot remove failed upload {}: {e}", path.display()),
        }
    }
}

/// A session's key: its sender and id.
type SessionKey = (Sender, u8);

/// The sender's session `key`, open in `mode`.
fn session_in(sessions: &mut Sessions, key: SessionKey, mode: Mode) -> Result<&mut Session, Nak> {
    let session = sessions
        .get_mut(&key)
        .ok_or(Nak::new(NakError::InvalidSession))?;
    if session.mode != mode {
        return Err(Nak::new(NakError::Fail));
    }
    Ok(session)
}

/// Bytes a read request asks for: its `size`, 0 meaning the whole data field.
fn read_count(request: &Payload) -> usize {
    match usize::from(request.data.len()) {
        0 => MAX_DATA,
        n => n.min(MAX_DATA),
    }
}
