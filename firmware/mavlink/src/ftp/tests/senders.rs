//! Several senders at once: each holds its own sessions and its own resend record.

use std::fs;

use super::*;
use crate::ftp::*;

const GCS: Sender = (255, 190);
const HOSTILE: Sender = (66, 190);

#[test]
fn a_hostile_sender_cannot_write_into_or_reset_another_senders_session() {
    let tree = Tree::new();
    let mut server = tree.server(LIMITS);
    let mut gcs = Client::from(GCS);
    let mut hostile = Client::from(HOSTILE);
    fs::write(tree.root().join("other.bin"), b"other").unwrap();
    let content = pattern(5000);

    acked(&gcs.call(&mut server, Opcode::ResetSessions, 0, 0, &[]));
    acked(&gcs.call(&mut server, Opcode::CreateFile, 0, 0, b"/up.bin"));
    for (i, part) in content.chunks(239).enumerate() {
        let offset = (i * 239) as u32;
        // Interleaved: the hostile sender names the same session id at every turn.
        let junk = hostile.call(&mut server, Opcode::WriteFile, 0, offset, &[0xEE; 239]);
        assert_eq!(nak_error(&junk), NakError::InvalidSession, "write {i}");
        let read = hostile.read_request(Opcode::ReadFile, 0, 0, 239);
        let read = Client::send_from(&mut server, HOSTILE, &read).remove(0);
        assert_eq!(nak_error(&read), NakError::InvalidSession);
        match i % 4 {
            0 => {
                acked(&hostile.call(&mut server, Opcode::ResetSessions, 0, 0, &[]));
            }
            1 => {
                let end = hostile.call(&mut server, Opcode::TerminateSession, 0, 0, &[]);
                assert_eq!(nak_error(&end), NakError::InvalidSession);
            }
            2 => {
                // Its own session 0, on another file, opened and closed: the victim's
                // session 0 is neither replaced nor closed.
                let own = hostile.call(&mut server, Opcode::OpenFileRO, 0, 0, b"other.bin");
                assert_eq!(acked(&own), 5u32.to_le_bytes());
                acked(&hostile.call(&mut server, Opcode::TerminateSession, 0, 0, &[]));
            }
            _ => {
                let create = hostile.call(&mut server, Opcode::CreateFile, 0, 0, b"/up.bin");
                assert_eq!(nak_error(&create), NakError::FileExists);
            }
        }
        acked(&gcs.call(&mut server, Opcode::WriteFile, 0, offset, part));
    }
    assert_eq!(server.open_sessions_of(GCS), 1);
    acked(&gcs.call(&mut server, Opcode::TerminateSession, 0, 0, &[]));
    assert_eq!(fs::read(tree.root().join("up.bin")).unwrap(), content);
    // The hostile sender's own session 0 came and went beside the victim's.
    assert_eq!(server.open_sessions_of(HOSTILE), 0);
    tree.assert_outside_untouched();
}

#[test]
fn terminate_and_reset_close_only_the_callers_sessions() {
    let tree = Tree::new();
    let mut server = tree.server(LIMITS);
    let mut a = Client::from(GCS);
    let mut b = Client::from(HOSTILE);
    let content = pattern(300);
    fs::write(tree.root().join("f"), &content).unwrap();
    // Both hold an id 0 and an id 1, each its own.
    for c in [&mut a, &mut b] {
        acked(&c.call(&mut server, Opcode::OpenFileRO, 0, 0, b"f"));
        acked(&c.call(&mut server, Opcode::OpenFileRO, 1, 0, b"f"));
    }
    assert_eq!(server.open_sessions(), 4);
    acked(&b.call(&mut server, Opcode::TerminateSession, 0, 0, &[]));
    assert_eq!(server.open_sessions_of(GCS), 2);
    acked(&b.call(&mut server, Opcode::ResetSessions, 0, 0, &[]));
    assert_eq!(server.open_sessions_of(GCS), 2);
    assert_eq!(server.open_sessions_of(HOSTILE), 0);
    // A's sessions still read.
    for session in [0, 1] {
        let read = a.read_request(Opcode::ReadFile, session, 0, 239);
        let reply = Client::send_from(&mut server, GCS, &read).remove(0);
        assert_eq!(acked(&reply), &content[..239]);
    }
    // The idle reset of one sender (the endpoint's, for a quiet client) is its alone.
    acked(&b.call(&mut server, Opcode::OpenFileRO, 0, 0, b"f"));
    server.reset_sender(GCS);
    assert_eq!(server.open_sessions_of(GCS), 0);
    assert_eq!(server.open_sessions_of(HOSTILE), 1);
}

#[test]
fn the_resend_record_is_per_sender() {
    let tree = Tree::new();
    let mut server = tree.server(LIMITS);
    let create = Payload::request(5, 0, Opcode::CreateFile, 0, b"/a.bin").unwrap();
    let first = server.handle_from(GCS, &create.encode());
    acked(&Payload::decode(&first[0]).unwrap());
    // The same bytes from another sender are its own request: executed, not replayed.
    let other = server.handle_from(HOSTILE, &create.encode());
    assert_eq!(
        nak_error(&Payload::decode(&other[0]).unwrap()),
        NakError::FileExists
    );
    assert_eq!(server.open_sessions_of(HOSTILE), 0);
    // And the first sender's resend still gets its own recorded answer, the other's
    // request in between notwithstanding.
    assert_eq!(server.handle_from(GCS, &create.encode()), first);
    assert_eq!(server.open_sessions_of(GCS), 1);
    let write = Payload::request(6, 0, Opcode::WriteFile, 0, b"abc").unwrap();
    let gcs_write = server.handle_from(GCS, &write.encode());
    acked(&Payload::decode(&gcs_write[0]).unwrap());
    let hostile_write = server.handle_from(HOSTILE, &write.encode());
    assert_eq!(
        nak_error(&Payload::decode(&hostile_write[0]).unwrap()),
        NakError::InvalidSession
    );
    assert_eq!(server.handle_from(GCS, &write.encode()), gcs_write);
}

#[test]
fn the_resend_record_keeps_the_most_recent_senders() {
    let tree = Tree::new();
    let mut server = tree.server(LIMITS);
    let mkdir = |name: &str| {
        Payload::request(1, 0, Opcode::CreateDirectory, 0, name.as_bytes())
            .unwrap()
            .encode()
    };
    let first = server.handle_from((1, 1), &mkdir("d0"));
    acked(&Payload::decode(&first[0]).unwrap());
    for n in 1..RESEND_SENDERS as u8 {
        let _ = server.handle_from((1 + n, 1), &mkdir(&format!("d{n}")));
    }
    // All remembered so far: the first sender's resend is replayed.
    assert_eq!(server.handle_from((1, 1), &mkdir("d0")), first);
    // One more sender: the least recently heard (now the second) is forgotten.
    let _ = server.handle_from((200, 1), &mkdir("new"));
    let again = server.handle_from((2, 1), &mkdir("d1"));
    assert_eq!(
        nak_error(&Payload::decode(&again[0]).unwrap()),
        NakError::FileExists
    );
    assert_eq!(server.handle_from((1, 1), &mkdir("d0")), first);
}
