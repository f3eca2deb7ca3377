//! Transfers that succeed: upload, download, bursts, listings, resends.

use std::fs;

use super::*;
use crate::ftp::*;

#[test]
fn upload_list_download_crc_remove_round_trip() {
    let tree = Tree::new();
    let mut server = tree.server(LIMITS);
    let mut client = Client::new();
    acked(&client.call(&mut server, Opcode::ResetSessions, 0, 0, &[]));
    let content = pattern(1000);

    acked(&client.call(&mut server, Opcode::CreateDirectory, 0, 0, b"/fw"));
    upload(&mut server, &mut client, 0, "/fw/image.bin", &content, 239);
    assert_eq!(fs::read(tree.root().join("fw/image.bin")).unwrap(), content);
    assert_eq!(server.open_sessions(), 0);

    let (root, _) = list_all(&mut server, &mut client, "/");
    assert_eq!(root, vec![DirEntry::Directory { name: "fw".into() }]);
    let (fw, _) = list_all(&mut server, &mut client, "/fw\0");
    assert_eq!(
        fw,
        vec![DirEntry::File {
            name: "image.bin".into(),
            size: 1000
        }]
    );

    assert_eq!(
        download(&mut server, &mut client, 0, "/fw/image.bin"),
        content
    );

    let crc = client.call(&mut server, Opcode::CalcFileCRC32, 0, 0, b"fw/image.bin\0");
    assert_eq!(
        u32::from_le_bytes(acked(&crc).try_into().unwrap()),
        ftp_crc32(&content)
    );

    acked(&client.call(&mut server, Opcode::RemoveFile, 0, 0, b"/fw/image.bin"));
    let gone = client.call(&mut server, Opcode::OpenFileRO, 0, 0, b"/fw/image.bin");
    assert_eq!(nak_error(&gone), NakError::FileNotFound);
    let (fw, pages) = list_all(&mut server, &mut client, "/fw");
    assert!(
        fw.is_empty() && pages == 0,
        "an empty directory lists as EOF at once"
    );
    acked(&client.call(&mut server, Opcode::RemoveDirectory, 0, 0, b"/fw"));
    assert!(!tree.root().join("fw").exists());
    tree.assert_outside_untouched();
}

#[test]
fn resent_create_file_gets_the_recorded_ack_not_file_exists() {
    let tree = Tree::new();
    let mut server = tree.server(LIMITS);
    let mut client = Client::new();
    let create = client.request(Opcode::CreateFile, 2, 0, b"/new.bin");
    let first = server.handle(&create.encode());
    acked(&Payload::decode(&first[0]).unwrap());
    // The ACK was lost; the client sends the same request again.
    let again = server.handle(&create.encode());
    assert_eq!(
        again, first,
        "the resend gets the recorded response, byte for byte"
    );
    assert_eq!(server.open_sessions(), 1);
    // Executed afresh it would fail: the file exists.
    let fresh = client.call(&mut server, Opcode::CreateFile, 3, 0, b"/new.bin");
    assert_eq!(nak_error(&fresh), NakError::FileExists);
    // And the session the first one opened works.
    acked(&client.call(&mut server, Opcode::WriteFile, 2, 0, b"abc"));
    acked(&client.call(&mut server, Opcode::TerminateSession, 2, 0, &[]));
    assert_eq!(fs::read(tree.root().join("new.bin")).unwrap(), b"abc");
}

#[test]
fn resent_write_is_answered_from_the_record_not_reapplied() {
    let tree = Tree::new();
    let mut server = tree.server(LIMITS);
    let mut client = Client::new();
    acked(&client.call(&mut server, Opcode::CreateFile, 0, 0, b"f"));
    let write = client.request(Opcode::WriteFile, 0, 0, b"aaa");
    let first = server.handle(&write.encode());
    acked(&Payload::decode(&first[0]).unwrap());
    // Change the bytes behind the server's back: a re-executed write would restore them.
    fs::write(tree.root().join("f"), b"zzz").unwrap();
    assert_eq!(server.handle(&write.encode()), first);
    assert_eq!(fs::read(tree.root().join("f")).unwrap(), b"zzz");
    // A new write (new seq) to the same offset is applied, and is idempotent.
    acked(&client.call(&mut server, Opcode::WriteFile, 0, 0, b"aaa"));
    acked(&client.call(&mut server, Opcode::WriteFile, 0, 0, b"aaa"));
    assert_eq!(fs::read(tree.root().join("f")).unwrap(), b"aaa");
}

#[test]
fn the_same_seq_with_a_different_request_is_executed() {
    let tree = Tree::new();
    let mut server = tree.server(LIMITS);
    let a = Payload::request(0, 0, Opcode::CreateDirectory, 0, b"a").unwrap();
    let b = Payload::request(0, 0, Opcode::CreateDirectory, 0, b"b").unwrap();
    acked(&Payload::decode(&server.handle(&a.encode())[0]).unwrap());
    acked(&Payload::decode(&server.handle(&b.encode())[0]).unwrap());
    assert!(tree.root().join("a").is_dir() && tree.root().join("b").is_dir());
}

#[test]
fn burst_read_reassembles_a_multi_packet_file() {
    let tree = Tree::new();
    let mut server = tree.server(LIMITS);
    let mut client = Client::new();
    // 80-byte packets (pymavlink's default) over several bursts, a short last packet.
    let content = pattern(80 * 70 + 17);
    fs::write(tree.root().join("big.bin"), &content).unwrap();
    let (got, bursts) = burst_download(&mut server, &mut client, "/big.bin", 80);
    assert_eq!(got, content);
    assert_eq!(bursts, 3, "70 full packets and a short one: 32 + 32 + 7");

    // Whole-field packets (size 0 or 239, MAVSDK), the file a multiple of the packet:
    // the last burst ends at the end, and asking past it gets EOF.
    let content = pattern(239 * 40);
    fs::write(tree.root().join("even.bin"), &content).unwrap();
    let (got, _) = burst_download(&mut server, &mut client, "even.bin", 0);
    assert_eq!(got, content);
    acked(&client.call(&mut server, Opcode::OpenFileRO, 1, 0, b"even.bin"));
    let past = client.read_request(Opcode::BurstReadFile, 1, content.len() as u32, 239);
    let eof = Client::send(&mut server, &past);
    assert_eq!(eof.len(), 1);
    assert_eq!(nak_error(&eof[0]), NakError::Eof);
    assert_eq!(eof[0].offset as usize, content.len());
}

#[test]
fn a_resent_burst_is_replayed_whole() {
    let tree = Tree::new();
    let mut server = tree.server(LIMITS);
    let mut client = Client::new();
    fs::write(tree.root().join("f"), pattern(5000)).unwrap();
    acked(&client.call(&mut server, Opcode::OpenFileRO, 0, 0, b"f"));
    let burst = client.read_request(Opcode::BurstReadFile, 0, 0, 239);
    let first = server.handle(&burst.encode());
    assert_eq!(first.len(), 21);
    assert_eq!(server.handle(&burst.encode()), first);
}

#[test]
fn read_file_honours_offset_and_size_and_ends_with_eof() {
    let tree = Tree::new();
    let mut server = tree.server(LIMITS);
    let mut client = Client::new();
    let content = pattern(300);
    fs::write(tree.root().join("f"), &content).unwrap();
    let open = client.call(&mut server, Opcode::OpenFileRO, 0, 0, b"f");
    assert_eq!(acked(&open), 300u32.to_le_bytes());
    let read = client.read_request(Opcode::ReadFile, 0, 250, 80);
    let reply = Client::send(&mut server, &read).remove(0);
    assert_eq!(acked(&reply), &content[250..]);
    assert_eq!(reply.offset, 250);
    let read = client.read_request(Opcode::ReadFile, 0, 100, 10);
    assert_eq!(
        acked(&Client::send(&mut server, &read)[0]),
        &content[100..110]
    );
    let read = client.read_request(Opcode::ReadFile, 0, 300, 10);
    assert_eq!(
        nak_error(&Client::send(&mut server, &read)[0]),
        NakError::Eof
    );
    // Writing on a read session is refused.
    let write = client.call(&mut server, Opcode::WriteFile, 0, 0, b"x");
    assert_eq!(nak_error(&write), NakError::Fail);
}

#[test]
fn listing_pages_by_entry_index() {
    let tree = Tree::new();
    let mut server = tree.server(LIMITS);
    let mut client = Client::new();
    let mut expected = Vec::new();
    for i in 0..40 {
        let name = format!("file-with-a-longish-name-{i:02}.bin");
        fs::write(tree.root().join(&name), vec![0u8; i]).unwrap();
        expected.push(DirEntry::File {
            name,
            size: i as u64,
        });
    }
    fs::create_dir(tree.root().join("zz-dir")).unwrap();
    expected.push(DirEntry::Directory {
        name: "zz-dir".into(),
    });
    let (entries, pages) = list_all(&mut server, &mut client, "/");
    assert_eq!(entries, expected);
    assert!(pages > 1, "41 entries do not fit one packet");
    let past = client.call(&mut server, Opcode::ListDirectory, 0, 41, b"/");
    assert_eq!(nak_error(&past), NakError::Eof);
    let missing = client.call(&mut server, Opcode::ListDirectory, 0, 0, b"/zz-dir/missing");
    assert_eq!(nak_error(&missing), NakError::FileNotFound);
}

#[test]
fn rename_mkdir_rmdir_and_open_for_writing() {
    let tree = Tree::new();
    let mut server = tree.server(LIMITS);
    let mut client = Client::new();
    acked(&client.call(&mut server, Opcode::CreateDirectory, 0, 0, b"d"));
    let again = client.call(&mut server, Opcode::CreateDirectory, 0, 0, b"d");
    assert_eq!(nak_error(&again), NakError::FileExists);
    upload(&mut server, &mut client, 0, "d/a", b"hello", 239);
    let rename = Payload::rename_request(client.seq, 0, "/d/a", "/d/b").unwrap();
    client.seq += 1;
    acked(&Client::send(&mut server, &rename)[0]);
    // pymavlink's framing: no trailing NUL.
    acked(&client.call(&mut server, Opcode::Rename, 0, 0, b"d/b\0c"));
    assert_eq!(fs::read(tree.root().join("c")).unwrap(), b"hello");
    let one_path = client.call(&mut server, Opcode::Rename, 0, 0, b"c");
    assert_eq!(nak_error(&one_path), NakError::InvalidDataSize);

    acked(&client.call(&mut server, Opcode::RemoveDirectory, 0, 0, b"d"));
    let missing = client.call(&mut server, Opcode::RemoveDirectory, 0, 0, b"d");
    assert_eq!(nak_error(&missing), NakError::FileNotFound);

    // OpenFileWO keeps the content and reports the size; the write patches in place.
    let open = client.call(&mut server, Opcode::OpenFileWO, 5, 0, b"c");
    assert_eq!(acked(&open), 5u32.to_le_bytes());
    acked(&client.call(&mut server, Opcode::WriteFile, 5, 1, b"EL"));
    acked(&client.call(&mut server, Opcode::TerminateSession, 5, 0, &[]));
    assert_eq!(fs::read(tree.root().join("c")).unwrap(), b"hELlo");
    let stale = client.call(&mut server, Opcode::TerminateSession, 5, 0, &[]);
    assert_eq!(nak_error(&stale), NakError::InvalidSession);
    acked(&client.call(&mut server, Opcode::None, 0, 0, &[]));
}
