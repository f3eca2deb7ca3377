//! The total quota over the root, and failed uploads leaving nothing behind.

use std::fs;

use super::*;
use crate::ftp::*;

const CAP: FtpLimits = FtpLimits {
    max_file_bytes: 1000,
    max_sessions: 4,
};

/// Creates `path` on session 0 and writes `content` in 239-byte blocks until one is
/// refused: the refusal, or `None` when the whole upload was accepted and terminated.
fn try_upload(
    server: &mut FtpServer,
    client: &mut Client,
    path: &str,
    content: &[u8],
) -> Option<Payload> {
    let create = client.call(server, Opcode::CreateFile, 0, 0, path.as_bytes());
    if create.opcode == Opcode::Nak {
        return Some(create);
    }
    for (i, part) in content.chunks(239).enumerate() {
        let ack = client.call(server, Opcode::WriteFile, 0, (i * 239) as u32, part);
        if ack.opcode == Opcode::Nak {
            return Some(ack);
        }
    }
    acked(&client.call(server, Opcode::TerminateSession, 0, 0, &[]));
    None
}

#[test]
fn a_flood_of_capped_files_stops_at_the_quota_and_leaves_nothing() {
    let tree = Tree::new();
    // Already there at start: counted.
    fs::create_dir_all(tree.root().join("old")).unwrap();
    fs::write(tree.root().join("old/a.bin"), pattern(1500)).unwrap();
    let quota = 6200;
    let mut server = tree.server(CAP).with_max_total_bytes(quota);
    assert_eq!(server.used_bytes(), 1500);
    let mut client = Client::new();
    let content = pattern(1000);
    let mut accepted = 0;
    let refusal = loop {
        let name = format!("/flood-{accepted:03}.bin");
        let refused = try_upload(&mut server, &mut client, &name, &content);
        assert!(bytes_on_disk(&tree.root()) <= quota, "never past the quota");
        assert_eq!(server.used_bytes(), bytes_on_disk(&tree.root()));
        match refused {
            None => accepted += 1,
            Some(nak) => {
                assert!(
                    !tree.root().join(&name[1..]).exists(),
                    "nothing left of the refused upload"
                );
                break nak;
            }
        }
        assert!(accepted < 100, "the flood was never refused");
    };
    assert_eq!(accepted, 4, "1500 + 4 x 1000 fit in 6200, a fifth does not");
    assert_eq!(nak_of(&refusal), Nak::errno(28), "ENOSPC");
    assert_eq!(
        server.open_sessions(),
        0,
        "the refused upload's session is closed"
    );
    assert_eq!(bytes_on_disk(&tree.root()), 5500);

    // Removing a file makes room again.
    acked(&client.call(&mut server, Opcode::RemoveFile, 0, 0, b"old/a.bin"));
    assert_eq!(server.used_bytes(), 4000);
    assert!(try_upload(&mut server, &mut client, "/again.bin", &content).is_none());
    assert_eq!(server.used_bytes(), bytes_on_disk(&tree.root()));
    tree.assert_outside_untouched();
}

#[test]
fn creates_are_refused_once_the_quota_is_reached() {
    let tree = Tree::new();
    fs::create_dir_all(tree.root()).unwrap();
    fs::write(tree.root().join("full.bin"), pattern(500)).unwrap();
    let mut server = tree.server(CAP).with_max_total_bytes(500);
    let mut client = Client::new();
    let create = client.call(&mut server, Opcode::CreateFile, 0, 0, b"new.bin");
    assert_eq!(nak_of(&create), Nak::errno(28));
    let open = client.call(&mut server, Opcode::OpenFileWO, 0, 0, b"new.bin");
    assert_eq!(nak_of(&open), Nak::errno(28));
    assert!(!tree.root().join("new.bin").exists(), "nothing created");
    // An existing file may still be opened and rewritten in place, not grown.
    acked(&client.call(&mut server, Opcode::OpenFileWO, 0, 0, b"full.bin"));
    acked(&client.call(&mut server, Opcode::WriteFile, 0, 0, b"xyz"));
    let grow = client.call(&mut server, Opcode::WriteFile, 0, 500, b"+");
    assert_eq!(nak_of(&grow), Nak::errno(28));
    acked(&client.call(&mut server, Opcode::TerminateSession, 0, 0, &[]));
    let kept = fs::read(tree.root().join("full.bin")).unwrap();
    assert_eq!(kept.len(), 500);
    assert_eq!(&kept[..3], b"xyz");
    assert_eq!(server.used_bytes(), 500);
}

#[test]
fn truncation_and_rename_are_counted() {
    let tree = Tree::new();
    let mut server = tree.server(CAP).with_max_total_bytes(1500);
    let mut client = Client::new();
    upload(&mut server, &mut client, 0, "a", &pattern(800), 239);
    upload(&mut server, &mut client, 0, "b", &pattern(600), 239);
    assert_eq!(server.used_bytes(), 1400);
    // Growing by truncation past the quota is refused; shrinking frees.
    let grow = client.call(&mut server, Opcode::TruncateFile, 0, 1000, b"a");
    assert_eq!(nak_of(&grow), Nak::errno(28));
    assert_eq!(fs::metadata(tree.root().join("a")).unwrap().len(), 800);
    acked(&client.call(&mut server, Opcode::TruncateFile, 0, 500, b"a"));
    assert_eq!(server.used_bytes(), 1100);
    acked(&client.call(&mut server, Opcode::TruncateFile, 0, 900, b"a"));
    assert_eq!(server.used_bytes(), 1500);
    // A rename over a file frees the file replaced.
    acked(&client.call(&mut server, Opcode::Rename, 0, 0, b"b\0a"));
    assert_eq!(server.used_bytes(), 600);
    assert_eq!(server.used_bytes(), bytes_on_disk(&tree.root()));
}

#[test]
fn a_refused_upload_leaves_no_partial_file() {
    let tree = Tree::new();
    let mut server = tree.server(CAP);
    let mut client = Client::new();
    // EFBIG: past the per-file cap.
    let refusal = try_upload(&mut server, &mut client, "/big.bin", &pattern(1200)).unwrap();
    assert_eq!(nak_of(&refusal), Nak::errno(27), "EFBIG");
    assert!(
        !tree.root().join("big.bin").exists(),
        "the partial file is gone"
    );
    assert_eq!(server.open_sessions(), 0);
    let more = client.call(&mut server, Opcode::WriteFile, 0, 0, b"x");
    assert_eq!(
        nak_error(&more),
        NakError::InvalidSession,
        "its session is closed"
    );
    assert_eq!(server.used_bytes(), 0);
    // A file OpenFileWO created is the session's as well.
    acked(&client.call(&mut server, Opcode::OpenFileWO, 1, 0, b"wo.bin"));
    acked(&client.call(&mut server, Opcode::WriteFile, 1, 0, &[1; 200]));
    let over = client.call(&mut server, Opcode::WriteFile, 1, 999, &[1; 2]);
    assert_eq!(nak_of(&over), Nak::errno(27));
    assert!(!tree.root().join("wo.bin").exists());
    assert_eq!(server.used_bytes(), 0);
    assert_eq!(bytes_on_disk(&tree.root()), 0);
}

#[test]
fn a_failed_write_never_removes_a_pre_existing_file() {
    let tree = Tree::new();
    fs::create_dir_all(tree.root()).unwrap();
    fs::write(tree.root().join("keep.bin"), b"precious").unwrap();
    let mut server = tree.server(CAP).with_max_total_bytes(900);
    let mut client = Client::new();
    // Opened, not created, by the session: EFBIG and ENOSPC leave it.
    acked(&client.call(&mut server, Opcode::OpenFileWO, 0, 0, b"keep.bin"));
    let big = client.call(&mut server, Opcode::WriteFile, 0, 999, &[0; 2]);
    assert_eq!(nak_of(&big), Nak::errno(27));
    let full = client.call(&mut server, Opcode::WriteFile, 0, 800, &[0; 200]);
    assert_eq!(nak_of(&full), Nak::errno(28));
    acked(&client.call(&mut server, Opcode::TerminateSession, 0, 0, &[]));
    assert_eq!(fs::read(tree.root().join("keep.bin")).unwrap(), b"precious");

    // A session's file moved away and an existing file moved onto its path: the
    // failed write removes neither.
    acked(&client.call(&mut server, Opcode::CreateFile, 1, 0, b"up.bin"));
    acked(&client.call(&mut server, Opcode::WriteFile, 1, 0, b"partial"));
    acked(&client.call(&mut server, Opcode::Rename, 0, 0, b"up.bin\0moved.bin"));
    acked(&client.call(&mut server, Opcode::Rename, 0, 0, b"keep.bin\0up.bin"));
    let big = client.call(&mut server, Opcode::WriteFile, 1, 999, &[0; 2]);
    assert_eq!(nak_of(&big), Nak::errno(27));
    assert_eq!(fs::read(tree.root().join("up.bin")).unwrap(), b"precious");
    assert_eq!(fs::read(tree.root().join("moved.bin")).unwrap(), b"partial");
    assert_eq!(server.used_bytes(), bytes_on_disk(&tree.root()));
}
