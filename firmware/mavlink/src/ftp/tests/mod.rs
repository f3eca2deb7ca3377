//! The server through `handle`/`handle_from` only, as a client sees it: transfers
//! (uploads, downloads, bursts, listings, resends), refusals (paths, caps, garbage),
//! several senders at once, the quota, and a fixed-seed fuzz loop.

mod fuzz;
mod quota;
mod refusals;
mod senders;
mod transfer;

use std::fs;
use std::path::{Path, PathBuf};

use super::*;

const LIMITS: FtpLimits = FtpLimits {
    max_file_bytes: 64 * 1024,
    max_sessions: 4,
};

/// A temporary tree: `root/` served, `outside/secret` beside it.
struct Tree {
    dir: tempfile::TempDir,
}

impl Tree {
    fn new() -> Tree {
        let dir = tempfile::tempdir().unwrap();
        fs::create_dir(dir.path().join("outside")).unwrap();
        fs::write(dir.path().join("outside/secret"), b"do not touch").unwrap();
        Tree { dir }
    }

    fn root(&self) -> PathBuf {
        self.dir.path().join("root")
    }

    fn outside(&self) -> PathBuf {
        self.dir.path().join("outside")
    }

    fn server(&self, limits: FtpLimits) -> FtpServer {
        FtpServer::new(self.root(), limits).unwrap()
    }

    /// The outside directory is as it was made, and nothing appeared beside the root.
    fn assert_outside_untouched(&self) {
        let names = |p: &Path| {
            let mut v: Vec<_> = fs::read_dir(p)
                .unwrap()
                .map(|e| e.unwrap().file_name().into_string().unwrap())
                .collect();
            v.sort();
            v
        };
        assert_eq!(names(self.dir.path()), ["outside", "root"]);
        assert_eq!(names(&self.outside()), ["secret"]);
        assert_eq!(
            fs::read(self.outside().join("secret")).unwrap(),
            b"do not touch"
        );
    }
}

/// A client that numbers its requests, sending as one MAVLink sender.
struct Client {
    seq: u16,
    sender: Sender,
}

impl Client {
    fn new() -> Client {
        Client::from(ONLY_SENDER)
    }

    fn from(sender: Sender) -> Client {
        Client { seq: 0, sender }
    }

    /// The next request (not sent).
    fn request(&mut self, opcode: Opcode, session: u8, offset: u32, data: &[u8]) -> Payload {
        let p = Payload::request(self.seq, session, opcode, offset, data).unwrap();
        self.seq = self.seq.wrapping_add(1);
        p
    }

    /// The next read request for `count` bytes (not sent).
    fn read_request(&mut self, opcode: Opcode, session: u8, offset: u32, count: u8) -> Payload {
        let p = Payload::read_request(self.seq, session, opcode, offset, count).unwrap();
        self.seq = self.seq.wrapping_add(1);
        p
    }

    /// Sends one request as the one client; every response must decode, answer it and
    /// keep its session.
    fn send(server: &mut FtpServer, request: &Payload) -> Vec<Payload> {
        Client::send_from(server, ONLY_SENDER, request)
    }

    /// Sends one request as `sender` (checked as [`Client::send`]).
    fn send_from(server: &mut FtpServer, sender: Sender, request: &Payload) -> Vec<Payload> {
        let responses: Vec<_> = server
            .handle_from(sender, &request.encode())
            .iter()
            .map(|raw| Payload::decode(raw).unwrap())
            .collect();
        for (i, r) in responses.iter().enumerate() {
            assert_eq!(r.seq, request.seq.wrapping_add(1 + i as u16));
            assert_eq!(r.req_opcode, request.opcode.as_u8());
            assert_eq!(r.session, request.session);
            assert!(matches!(r.opcode, Opcode::Ack | Opcode::Nak));
        }
        responses
    }

    /// Sends a request that has exactly one response.
    fn call(
        &mut self,
        server: &mut FtpServer,
        opcode: Opcode,
        session: u8,
        offset: u32,
        data: &[u8],
    ) -> Payload {
        let request = self.request(opcode, session, offset, data);
        let mut responses = Client::send_from(server, self.sender, &request);
        assert_eq!(responses.len(), 1, "{opcode:?}");
        responses.remove(0)
    }
}

fn acked(p: &Payload) -> &[u8] {
    assert_eq!(
        p.opcode,
        Opcode::Ack,
        "expected an ACK, got {:?}",
        p.nak_info()
    );
    p.data.as_slice()
}

fn nak_of(p: &Payload) -> Nak {
    p.nak_info().unwrap().expect("expected a NAK, got an ACK")
}

fn nak_error(p: &Payload) -> NakError {
    nak_of(p).error
}

fn pattern(len: usize) -> Vec<u8> {
    (0..len).map(|i| (i * 31 + i / 7) as u8).collect()
}

/// Bytes in the regular files under `dir`, as the disk has them.
fn bytes_on_disk(dir: &Path) -> u64 {
    let mut total = 0;
    for entry in fs::read_dir(dir).unwrap() {
        let entry = entry.unwrap();
        let kind = entry.file_type().unwrap();
        if kind.is_dir() {
            total += bytes_on_disk(&entry.path());
        } else if kind.is_file() {
            total += entry.metadata().unwrap().len();
        }
    }
    total
}

/// Uploads `content` to `path` in `chunk`-byte writes on session `session`.
fn upload(
    server: &mut FtpServer,
    client: &mut Client,
    session: u8,
    path: &str,
    content: &[u8],
    chunk: usize,
) {
    acked(&client.call(server, Opcode::CreateFile, session, 0, path.as_bytes()));
    for (i, part) in content.chunks(chunk).enumerate() {
        let offset = (i * chunk) as u32;
        let ack = client.call(server, Opcode::WriteFile, session, offset, part);
        acked(&ack);
        assert_eq!(ack.offset, offset, "write ACKs echo the offset");
    }
    acked(&client.call(server, Opcode::TerminateSession, session, 0, &[]));
}

/// Lists `path` page by page as the clients do; the entries and the number of pages.
fn list_all(server: &mut FtpServer, client: &mut Client, path: &str) -> (Vec<DirEntry>, usize) {
    let mut entries = Vec::new();
    let mut pages = 0;
    loop {
        let reply = client.call(
            server,
            Opcode::ListDirectory,
            0,
            entries.len() as u32,
            path.as_bytes(),
        );
        if reply.opcode == Opcode::Nak {
            assert_eq!(nak_error(&reply), NakError::Eof);
            return (entries, pages);
        }
        pages += 1;
        let page = DirEntry::parse_all(acked(&reply)).unwrap();
        assert!(!page.is_empty());
        entries.extend(page);
    }
}

/// Downloads `path` by OpenFileRO + ReadFile, as MAVSDK's plain download does.
fn download(server: &mut FtpServer, client: &mut Client, session: u8, path: &str) -> Vec<u8> {
    let open = client.call(server, Opcode::OpenFileRO, session, 0, path.as_bytes());
    let size = u32::from_le_bytes(acked(&open).try_into().unwrap()) as usize;
    let mut out = Vec::new();
    loop {
        let request = client.read_request(Opcode::ReadFile, session, out.len() as u32, 239);
        let reply = Client::send(server, &request).remove(0);
        if reply.opcode == Opcode::Nak {
            assert_eq!(nak_error(&reply), NakError::Eof);
            break;
        }
        assert_eq!(reply.offset as usize, out.len());
        out.extend_from_slice(acked(&reply));
    }
    assert_eq!(out.len(), size);
    acked(&client.call(server, Opcode::TerminateSession, session, 0, &[]));
    out
}

/// Downloads `path` by bursts of `chunk`-byte packets, asking again from the next offset
/// after each `burst_complete` (pymavlink's way); also the number of bursts.
fn burst_download(
    server: &mut FtpServer,
    client: &mut Client,
    path: &str,
    chunk: u8,
) -> (Vec<u8>, usize) {
    let open = client.call(server, Opcode::OpenFileRO, 1, 0, path.as_bytes());
    let size = u32::from_le_bytes(acked(&open).try_into().unwrap()) as usize;
    let mut out = Vec::new();
    let mut bursts = 0;
    'bursts: loop {
        let request = client.read_request(Opcode::BurstReadFile, 1, out.len() as u32, chunk);
        let packets = Client::send(server, &request);
        assert!(!packets.is_empty() && packets.len() <= BURST_PACKETS);
        bursts += 1;
        for (i, p) in packets.iter().enumerate() {
            if p.opcode == Opcode::Nak {
                assert_eq!(nak_error(p), NakError::Eof);
                assert_eq!(p.offset as usize, out.len(), "EOF at the request's offset");
                assert_eq!(i, packets.len() - 1);
                break 'bursts;
            }
            assert_eq!(p.offset as usize, out.len(), "packets are contiguous");
            out.extend_from_slice(acked(p));
            assert_eq!(
                p.burst_complete,
                i == packets.len() - 1,
                "only the last is flagged"
            );
            if out.len() == size {
                break 'bursts;
            }
        }
    }
    acked(&client.call(server, Opcode::TerminateSession, 1, 0, &[]));
    (out, bursts)
}
