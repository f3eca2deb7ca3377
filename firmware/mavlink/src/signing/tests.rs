use super::*;

fn key() -> SigningKey {
    SigningKey::from_passphrase("hestia")
}

fn signed(signer: &mut Signer, body: &[u8], ts: u64) -> Vec<u8> {
    let mut f = body.to_vec();
    signer.sign(&mut f, ts);
    f
}

#[test]
fn a_signed_frame_verifies_once() {
    let mut s = Signer::new(key(), 3);
    let body = [0xFDu8, 1, 1, 0, 7, 255, 190, 0, 0, 0, 42, 0x12, 0x34];
    let f = signed(&mut s, &body, 1_000);
    assert_eq!(f.len(), body.len() + SIGNATURE_LEN);
    let mut v = Verifier::new(key());
    assert_eq!(v.check(&f, 255, 190), Ok(()));
    assert_eq!(v.check(&f, 255, 190), Err(SignatureFault::Replayed));
    let next = signed(&mut s, &body, 1_000);
    assert_eq!(
        v.check(&next, 255, 190),
        Ok(()),
        "the signer's clock moved on"
    );
}

#[test]
fn wrong_keys_and_altered_frames_are_refused() {
    let mut s = Signer::new(SigningKey::from_passphrase("other"), 0);
    let body = [0xFDu8, 1, 1, 0, 7, 255, 190, 0, 0, 0, 42, 0x12, 0x34];
    let f = signed(&mut s, &body, 5);
    let mut v = Verifier::new(key());
    assert_eq!(v.check(&f, 255, 190), Err(SignatureFault::Mismatch));
    let mut s = Signer::new(key(), 0);
    let mut f = signed(&mut s, &body, 5);
    f[10] ^= 1;
    assert_eq!(v.check(&f, 255, 190), Err(SignatureFault::Mismatch));
    assert_eq!(v.check(&f[..10], 255, 190), Err(SignatureFault::Mismatch));
}

#[test]
fn a_new_stream_far_in_the_past_is_a_replay() {
    let mut v = Verifier::new(key());
    let body = [0xFDu8, 1, 1, 0, 7, 1, 1, 0, 0, 0, 42, 0x12, 0x34];
    let f = signed(&mut Signer::new(key(), 0), &body, 10_000_000);
    assert_eq!(v.check(&f, 1, 1), Ok(()));
    let old = signed(&mut Signer::new(key(), 1), &body, 10);
    assert_eq!(v.check(&old, 1, 1), Err(SignatureFault::Replayed));
}

#[test]
fn key_files_are_hex_or_raw() {
    let d = tempfile::tempdir().unwrap();
    let hex = d.path().join("hex");
    std::fs::write(&hex, format!("{}\n", "0a".repeat(32))).unwrap();
    assert_eq!(SigningKey::load(&hex).unwrap(), SigningKey::new([0x0a; 32]));
    let raw = d.path().join("raw");
    std::fs::write(&raw, [7u8; 32]).unwrap();
    assert_eq!(SigningKey::load(&raw).unwrap(), SigningKey::new([7; 32]));
    let bad = d.path().join("bad");
    std::fs::write(&bad, "short").unwrap();
    assert!(matches!(SigningKey::load(&bad), Err(KeyError::Format(_))));
    assert_eq!(format!("{:?}", key()), "SigningKey(..)");
}

#[test]
fn timestamps_count_from_2015_in_10_us() {
    assert_eq!(timestamp_at(Duration::from_secs(EPOCH_2015_S + 1)), 100_000);
    assert_eq!(timestamp_at(Duration::ZERO), 0);
}

use super::persist::{FILE_NAME, StateError, TimestampFile, TimestampSaver};

/// 2025-06-01T00:00:00Z: a wall clock that NTP has set.
const WALL_S: u64 = 1_748_736_000;
const SECOND: u64 = 100_000;

fn wall() -> Duration {
    Duration::from_secs(WALL_S)
}

/// A MAVLink 2 layout header from `system` / `component` (the verifier signs over bytes,
/// not over a parsed message).
fn body(system: u8, component: u8) -> [u8; 13] {
    [0xFD, 1, 1, 0, 7, system, component, 0, 0, 0, 42, 0x12, 0x34]
}

#[test]
fn a_frame_accepted_before_a_restart_is_refused_after_it() {
    let d = tempfile::tempdir().unwrap();
    let file = TimestampFile::in_dir(d.path());
    // A board whose clock is not set: only the persisted value can refuse the replay.
    let unset = Duration::from_secs(60);
    let mut v = Verifier::resume(key(), file.start_floor(unset));
    let f = signed(&mut Signer::new(key(), 4), &body(255, 190), 5_000 * SECOND);
    assert_eq!(v.check(&f, 255, 190), Ok(()));
    file.save(v.newest()).unwrap();
    // The restart: a new verifier from what was persisted.
    let mut v = Verifier::resume(key(), file.start_floor(unset));
    assert_eq!(v.check(&f, 255, 190), Err(SignatureFault::Replayed));
    let later = signed(&mut Signer::new(key(), 4), &body(255, 190), 5_001 * SECOND);
    assert_eq!(v.check(&later, 255, 190), Ok(()), "newer frames still pass");
}

#[test]
fn a_frame_signed_30_days_ago_is_refused_when_the_wall_clock_is_trusted() {
    let now = timestamp_at(wall());
    let old = signed(
        &mut Signer::new(key(), 4),
        &body(255, 190),
        now - 30 * 86_400 * SECOND,
    );
    let mut v = Verifier::resume(key(), start_floor(None, wall()));
    v.set_wall(trusted_timestamp(wall()));
    assert_eq!(v.check(&old, 255, 190), Err(SignatureFault::Replayed));
    let fresh = signed(
        &mut Signer::new(key(), 4),
        &body(255, 190),
        now - 5 * SECOND,
    );
    assert_eq!(
        v.check(&fresh, 255, 190),
        Ok(()),
        "a clock 5 s behind is fine"
    );
    // Before 2024 the wall clock is not believed (a board without a real-time clock).
    assert_eq!(start_floor(None, Duration::from_secs(1_000)), 0);
    assert_eq!(trusted_timestamp(Duration::from_secs(1_000)), None);
}

#[test]
fn a_frame_from_the_future_is_refused_and_does_not_poison_later_streams() {
    let now = timestamp_at(wall());
    let mut v = Verifier::resume(key(), start_floor(None, wall()));
    v.set_wall(trusted_timestamp(wall()));
    let ahead = signed(
        &mut Signer::new(key(), 1),
        &body(255, 190),
        now + 86_400 * SECOND,
    );
    assert_eq!(v.check(&ahead, 255, 190), Err(SignatureFault::Future));
    assert!(v.newest() < now, "the refused frame moved nothing");
    // Another station with a good clock, on a new stream: accepted.
    let good = signed(&mut Signer::new(key(), 2), &body(254, 190), now);
    assert_eq!(v.check(&good, 254, 190), Ok(()));
    // Within the bound of the clock is fine.
    let close = signed(
        &mut Signer::new(key(), 3),
        &body(253, 190),
        now + 30 * SECOND,
    );
    assert_eq!(v.check(&close, 253, 190), Ok(()));
    // With no trustworthy wall clock the newest accepted is the reference.
    let mut v = Verifier::resume(key(), 0);
    let first = signed(&mut Signer::new(key(), 1), &body(255, 190), now);
    assert_eq!(v.check(&first, 255, 190), Ok(()), "the first sets the time");
    assert_eq!(v.check(&ahead, 255, 190), Err(SignatureFault::Future));
    let next = signed(&mut Signer::new(key(), 2), &body(254, 190), now + SECOND);
    assert_eq!(v.check(&next, 254, 190), Ok(()));
}

#[test]
fn the_outgoing_timestamp_after_a_restart_is_above_the_last_signed_before() {
    let d = tempfile::tempdir().unwrap();
    let file = TimestampFile::in_dir(d.path());
    let unset = Duration::ZERO;
    let mut s = Signer::resume(key(), 0, file.start_floor(unset));
    let mut last = 0;
    for i in 0..5 {
        let f = signed(&mut s, &body(1, 191), 7_000 * SECOND + i);
        last = u64::from_le_bytes([f[14], f[15], f[16], f[17], f[18], f[19], 0, 0]);
    }
    assert_eq!(last, s.last());
    file.save(s.last()).unwrap();
    // Restarted before NTP: the wall clock says 1970, the signer starts above the file.
    let mut s = Signer::resume(key(), 0, file.start_floor(unset));
    let f = signed(&mut s, &body(1, 191), timestamp_at(unset));
    let first = u64::from_le_bytes([f[14], f[15], f[16], f[17], f[18], f[19], 0, 0]);
    assert!(first > last, "{first} after {last}");
}

#[test]
fn a_bad_persisted_file_is_an_error_and_the_floor_falls_back_to_the_wall_clock() {
    let d = tempfile::tempdir().unwrap();
    let file = TimestampFile::in_dir(d.path());
    let wall_floor = start_floor(None, wall());
    assert_eq!(file.load().unwrap(), None, "missing: a first start");
    assert_eq!(file.start_floor(wall()), wall_floor);
    let far = timestamp_at(wall()) + 3_600 * SECOND;
    file.save(far).unwrap();
    assert_eq!(
        file.start_floor(wall()),
        far,
        "a good file wins over the clock"
    );
    let whole = std::fs::read(file.path()).unwrap();
    let bad: [&[u8]; 7] = [
        b"",
        &whole[..whole.len() / 2],
        b"\xff\xfe garbage",
        br#"{"version":1,"timestamp":-5}"#,
        br#"{"version":2,"timestamp":5}"#,
        br#"{"version":1,"timestamp":281474976710656}"#,
        &[b' '; 5000],
    ];
    for b in bad {
        std::fs::write(file.path(), b).unwrap();
        let e = file.load().unwrap_err();
        assert!(matches!(e, StateError::Corrupt { .. }), "{e}");
        assert!(e.to_string().contains(FILE_NAME), "{e}");
        assert_eq!(file.start_floor(wall()), wall_floor);
    }
    // A directory where the file should be: an I/O error, the same fallback.
    std::fs::remove_file(file.path()).unwrap();
    std::fs::create_dir(file.path()).unwrap();
    assert!(file.load().is_err());
    assert_eq!(file.start_floor(wall()), wall_floor);
    assert!(file.save(5).is_err(), "cannot replace a directory");
}

#[test]
fn the_saver_writes_at_once_then_every_interval_and_at_the_end() {
    let d = tempfile::tempdir().unwrap();
    let file = TimestampFile::in_dir(&d.path().join("state"));
    let mut saver = TimestampSaver::new(file.clone());
    saver.tick(Duration::ZERO, 10);
    saver.tick(Duration::from_secs(1), 20);
    saver.finish(10).unwrap();
    assert_eq!(
        file.load().unwrap(),
        Some(10),
        "the second tick was not due"
    );
    let mut saver = TimestampSaver::new(file.clone());
    saver.tick(Duration::ZERO, 30);
    let now = persist::SAVE_EVERY;
    // The first write may still be running: the due write starts at a later turn.
    for _ in 0..2000 {
        saver.tick(now, 40);
        if file.load().unwrap() == Some(40) {
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    drop(saver);
    assert_eq!(file.load().unwrap(), Some(40));
    let mut saver = TimestampSaver::new(file.clone());
    saver.finish(50).unwrap();
    assert_eq!(file.load().unwrap(), Some(50));
    let names: Vec<_> = std::fs::read_dir(d.path().join("state"))
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, [FILE_NAME], "no temporary file left");
}

#[test]
fn streams_are_bounded_and_a_forgotten_stream_cannot_be_replayed() {
    let now = timestamp_at(wall());
    let mut v = Verifier::resume(key(), start_floor(None, wall()));
    v.set_wall(trusted_timestamp(wall()));
    let first = signed(&mut Signer::new(key(), 0), &body(1, 1), now);
    assert_eq!(v.check(&first, 1, 1), Ok(()));
    for i in 0..(2 * MAX_STREAMS) {
        let (sys, link) = ((i / 256) as u8 + 2, (i % 256) as u8);
        let f = signed(
            &mut Signer::new(key(), link),
            &body(sys, 1),
            now + i as u64 + 1,
        );
        assert_eq!(v.check(&f, sys, 1), Ok(()));
        assert!(v.streams() <= MAX_STREAMS);
    }
    assert_eq!(v.streams(), MAX_STREAMS);
    assert_eq!(v.check(&first, 1, 1), Err(SignatureFault::Replayed));
    // A stream silent past its time to live is forgotten at the next new stream.
    let later = now + 11 * 60 * SECOND;
    v.set_wall(Some(later));
    let f = signed(&mut Signer::new(key(), 9), &body(99, 1), later);
    assert_eq!(v.check(&f, 99, 1), Ok(()));
    assert_eq!(v.streams(), 1);
}
