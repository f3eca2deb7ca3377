//! What is refused: paths out of the root, past the caps, malformed requests.

use std::fs;

use super::*;
use crate::ftp::*;

#[test]
fn path_traversal_is_refused() {
    let tree = Tree::new();
    let mut server = tree.server(LIMITS);
    let mut client = Client::new();
    for path in [
        &b"../outside/secret"[..],
        b"/../outside/secret",
        b"a/../../outside/secret",
    ] {
        for op in [
            Opcode::OpenFileRO,
            Opcode::CreateFile,
            Opcode::RemoveFile,
            Opcode::CalcFileCRC32,
        ] {
            let reply = client.call(&mut server, op, 0, 0, path);
            assert_eq!(
                nak_error(&reply),
                NakError::FileProtected,
                "{op:?} {path:?}"
            );
        }
    }
    // A host-absolute path names a place under the root, which does not exist.
    let passwd = client.call(&mut server, Opcode::OpenFileRO, 0, 0, b"/etc/passwd");
    assert_eq!(nak_error(&passwd), NakError::FileNotFound);
    let secret = tree.outside().join("secret");
    let absolute = client.call(
        &mut server,
        Opcode::OpenFileRO,
        0,
        0,
        secret.to_str().unwrap().as_bytes(),
    );
    assert_eq!(nak_error(&absolute), NakError::FileNotFound);
    let rename = Payload::rename_request(client.seq, 0, "x", "../outside/y").unwrap();
    client.seq += 1;
    assert_eq!(
        nak_error(&Client::send(&mut server, &rename)[0]),
        NakError::FileProtected
    );
    // The root itself cannot be removed or renamed.
    let rmdir = client.call(&mut server, Opcode::RemoveDirectory, 0, 0, b"/");
    assert_eq!(nak_error(&rmdir), NakError::FileProtected);
    tree.assert_outside_untouched();
}

#[cfg(unix)]
#[test]
fn symbolic_links_out_of_the_root_are_refused_and_not_listed() {
    use std::os::unix::fs::symlink;
    let tree = Tree::new();
    let mut server = tree.server(LIMITS);
    let mut client = Client::new();
    symlink(tree.outside(), tree.root().join("out")).unwrap();
    symlink(tree.outside().join("secret"), tree.root().join("secret")).unwrap();
    symlink(tree.outside().join("created"), tree.root().join("dangling")).unwrap();
    fs::write(tree.root().join("plain"), b"p").unwrap();
    for (op, path) in [
        (Opcode::OpenFileRO, &b"out/secret"[..]),
        (Opcode::OpenFileRO, b"secret"),
        (Opcode::CalcFileCRC32, b"/secret"),
        (Opcode::CreateFile, b"out/new"),
        (Opcode::OpenFileWO, b"secret"),
        (Opcode::OpenFileWO, b"dangling"),
        (Opcode::CreateFile, b"dangling"),
        (Opcode::TruncateFile, b"secret"),
        (Opcode::ListDirectory, b"out"),
        (Opcode::CreateDirectory, b"out/d"),
    ] {
        let reply = client.call(&mut server, op, 0, 0, path);
        assert_eq!(
            nak_error(&reply),
            NakError::FileProtected,
            "{op:?} {path:?}"
        );
    }
    let (entries, _) = list_all(&mut server, &mut client, "/");
    assert_eq!(
        entries,
        vec![DirEntry::File {
            name: "plain".into(),
            size: 1
        }]
    );
    tree.assert_outside_untouched();
}

#[test]
fn size_cap_refuses_writes_and_truncation_past_it() {
    let tree = Tree::new();
    let limits = FtpLimits {
        max_file_bytes: 1000,
        ..LIMITS
    };
    let mut server = tree.server(limits);
    let mut client = Client::new();
    // A file that was there before (one the session creates goes when a write fails:
    // `quota::a_refused_upload_leaves_no_partial_file`).
    fs::write(tree.root().join("f"), b"").unwrap();
    acked(&client.call(&mut server, Opcode::OpenFileWO, 0, 0, b"f"));
    acked(&client.call(&mut server, Opcode::WriteFile, 0, 980, &[1; 20]));
    let over = client.call(&mut server, Opcode::WriteFile, 0, 990, &[1; 20]);
    assert_eq!(nak_of(&over), Nak::errno(27), "EFBIG");
    let far = client.call(&mut server, Opcode::WriteFile, 0, u32::MAX, &[1]);
    assert_eq!(nak_of(&far), Nak::errno(27));
    acked(&client.call(&mut server, Opcode::TerminateSession, 0, 0, &[]));
    assert_eq!(fs::metadata(tree.root().join("f")).unwrap().len(), 1000);

    let grow = client.call(&mut server, Opcode::TruncateFile, 0, 1001, b"f");
    assert_eq!(nak_of(&grow), Nak::errno(27));
    acked(&client.call(&mut server, Opcode::TruncateFile, 0, 10, b"f"));
    assert_eq!(fs::metadata(tree.root().join("f")).unwrap().len(), 10);
}

#[test]
fn session_cap_gives_no_sessions_available_until_one_closes() {
    let tree = Tree::new();
    let limits = FtpLimits {
        max_sessions: 2,
        ..LIMITS
    };
    let mut server = tree.server(limits);
    let mut client = Client::new();
    fs::write(tree.root().join("f"), b"x").unwrap();
    acked(&client.call(&mut server, Opcode::OpenFileRO, 0, 0, b"f"));
    acked(&client.call(&mut server, Opcode::OpenFileRO, 1, 0, b"f"));
    let third = client.request(Opcode::OpenFileRO, 2, 0, b"f");
    let refused = Client::send(&mut server, &third).remove(0);
    assert_eq!(nak_error(&refused), NakError::NoSessionsAvailable);
    acked(&client.call(&mut server, Opcode::TerminateSession, 0, 0, &[]));
    // The very same request, sent again once a session is free, is executed afresh.
    acked(&Client::send(&mut server, &third)[0]);
    assert_eq!(server.open_sessions(), 2);
    acked(&client.call(&mut server, Opcode::ResetSessions, 0, 0, &[]));
    assert_eq!(server.open_sessions(), 0);
}

#[test]
fn reopening_a_held_session_id_replaces_it() {
    let tree = Tree::new();
    let mut server = tree.server(FtpLimits {
        max_sessions: 1,
        ..LIMITS
    });
    let mut client = Client::new();
    fs::write(tree.root().join("a"), b"aaaa").unwrap();
    fs::write(tree.root().join("b"), b"bb").unwrap();
    acked(&client.call(&mut server, Opcode::OpenFileRO, 0, 0, b"a"));
    let open_b = client.call(&mut server, Opcode::OpenFileRO, 0, 0, b"b");
    assert_eq!(acked(&open_b), 2u32.to_le_bytes());
    let read = client.read_request(Opcode::ReadFile, 0, 0, 239);
    assert_eq!(acked(&Client::send(&mut server, &read)[0]), b"bb");
    assert_eq!(server.open_sessions(), 1);
}

#[test]
fn truncated_and_garbage_payloads_get_naks() {
    let tree = Tree::new();
    let mut server = tree.server(LIMITS);
    let answer = |server: &mut FtpServer, raw: [u8; PAYLOAD_LEN]| {
        let out = server.handle(&raw);
        assert_eq!(out.len(), 1);
        let reply = Payload::decode(&out[0]).unwrap();
        assert_eq!(
            reply.seq,
            u16::from_le_bytes([raw[0], raw[1]]).wrapping_add(1)
        );
        assert_eq!(reply.req_opcode, raw[3]);
        reply
    };
    // A size past the data field.
    let mut raw = Payload::request(7, 0, Opcode::OpenFileRO, 0, b"f")
        .unwrap()
        .encode();
    raw[4] = 240;
    assert_eq!(
        nak_error(&answer(&mut server, raw)),
        NakError::InvalidDataSize
    );
    raw[4] = 255;
    assert_eq!(
        nak_error(&answer(&mut server, raw)),
        NakError::InvalidDataSize
    );
    // An opcode nobody defined; the NAK echoes it.
    let mut raw = [0u8; PAYLOAD_LEN];
    raw[3] = 99;
    assert_eq!(
        nak_error(&answer(&mut server, raw)),
        NakError::UnknownCommand
    );
    // The maximum seq wraps.
    let mut raw = Payload::request(u16::MAX, 0, Opcode::None, 0, &[])
        .unwrap()
        .encode();
    assert_eq!(answer(&mut server, raw).seq, 0);
    // Paths: a NUL inside, not UTF-8, a path cut off by its size (a truncated request).
    raw = Payload::request(1, 0, Opcode::OpenFileRO, 0, b"a\0b")
        .unwrap()
        .encode();
    assert_eq!(
        nak_error(&answer(&mut server, raw)),
        NakError::InvalidDataSize
    );
    raw = Payload::request(2, 0, Opcode::CreateFile, 0, b"\xff\xfe")
        .unwrap()
        .encode();
    assert_eq!(nak_error(&answer(&mut server, raw)), NakError::Fail);
    fs::write(tree.root().join("abcdef"), b"").unwrap();
    raw = Payload::request(3, 0, Opcode::OpenFileRO, 0, b"abcdef")
        .unwrap()
        .encode();
    raw[4] = 3;
    assert_eq!(nak_error(&answer(&mut server, raw)), NakError::FileNotFound);
    // Sessions never opened.
    for op in [
        Opcode::ReadFile,
        Opcode::BurstReadFile,
        Opcode::WriteFile,
        Opcode::TerminateSession,
    ] {
        raw = Payload::request(4, 9, op, 0, b"x").unwrap().encode();
        assert_eq!(
            nak_error(&answer(&mut server, raw)),
            NakError::InvalidSession,
            "{op:?}"
        );
    }
    // A directory where a file is needed.
    raw = Payload::request(5, 0, Opcode::OpenFileRO, 0, b"/")
        .unwrap()
        .encode();
    assert_eq!(nak_of(&answer(&mut server, raw)), Nak::errno(21));
    // Stray responses are not answered.
    for op in [Opcode::Ack, Opcode::Nak] {
        let mut raw = Payload::request(6, 0, op, 0, &[]).unwrap().encode();
        assert!(server.handle(&raw).is_empty());
        raw[4] = 250;
        assert!(server.handle(&raw).is_empty());
    }
    assert_eq!(server.open_sessions(), 0);
}

#[test]
fn the_root_is_created_and_limits_are_checked() {
    let tree = Tree::new();
    let nested = tree.root().join("a/b");
    let server = FtpServer::new(nested.clone(), LIMITS).unwrap();
    assert!(nested.is_dir());
    assert_eq!(server.root(), fs::canonicalize(&nested).unwrap());
    for max_sessions in [0, 257] {
        let limits = FtpLimits {
            max_sessions,
            ..LIMITS
        };
        assert!(matches!(
            FtpServer::new(tree.root(), limits),
            Err(FtpError::MaxSessions(n)) if n == max_sessions
        ));
    }
    fs::write(tree.dir.path().join("file"), b"").unwrap();
    assert!(FtpServer::new(tree.dir.path().join("file"), LIMITS).is_err());
}
