//! Faults injected into real processes on loopback: an impaired link, a junk flood, a
//! camera that stalls, blacks out or streams junk, a planner that takes 2 s, the
//! companion killed, the simulator stalled. Gaps are measured in real time by the proxy
//! between the two processes, as the setpoints arrive.

use std::net::UdpSocket;
use std::time::{Duration, Instant};

use hestia_e2e::{Flavour, Flown, Impairment, Run, RunOpts, note, recording_in, replay, serial};
use hestia_firmware::report::Report as FirmwareReport;

/// Longest silence allowed between setpoints (the firmware streams at 20 Hz).
pub(crate) const SETPOINT_GAP_S: f64 = 0.1;
/// Longest silence allowed between the companion's heartbeats (1 Hz).
const HEARTBEAT_GAP_S: f64 = 1.2;
const MISSION: Duration = Duration::from_secs(240);

/// The streams the companion sent, as the proxy saw them arrive. Its own account is
/// noted beside them (the longest one input held its loop, the longest it went between
/// setpoints): a gap the proxy saw and the companion did not is the machine's scheduling
/// of the processes, not the companion's loop.
fn assert_streams_kept(what: &str, run: &Run, fw: &FirmwareReport) {
    note(&format!(
        "{what}: the companion's loop was held {:.0} ms at most; its longest setpoint interval {:.0} ms",
        fw.longest_stall_ms, fw.longest_setpoint_interval_ms
    ));
    assert_streams_within(what, run, SETPOINT_GAP_S);
}

/// The streams kept, setpoints no further apart than `setpoint_gap_s`.
pub(crate) fn assert_streams_within(what: &str, run: &Run, setpoint_gap_s: f64) {
    let l = run
        .proxy
        .as_ref()
        .expect("a proxy timing the streams")
        .gaps();
    note(&format!(
        "{what}: longest setpoint gap {:.3} s ({:.1} s after the first) over {} setpoints, longest heartbeat gap {:.3} s",
        l.max_setpoint_gap_s, l.max_setpoint_gap_at_s, l.setpoints, l.max_heartbeat_gap_s
    ));
    assert!(l.setpoints > 50, "{what}: {l:?}");
    assert!(
        l.max_setpoint_gap_s <= setpoint_gap_s,
        "{what}: setpoints paused: {l:?}"
    );
    assert!(
        l.max_heartbeat_gap_s <= HEARTBEAT_GAP_S,
        "{what}: heartbeats paused: {l:?}"
    );
}

/// The impaired missions run slower than the others. PX4 leaves OFFBOARD after 1 s
/// (simulated) without a setpoint: at [`hestia_e2e::SPEEDUP`] 4 that is 250 ms real, 5
/// of the companion's 20 Hz setpoints. The proxy's seeded losses put up to 3 in a row
/// (150 ms, and up to 50 ms of jitter and 50 ms held back for reordering on top), which
/// leaves a loaded machine's scheduling next to nothing: stop 26's CI tripped it. At 2 the
/// timeout is 500 ms real; a real vehicle, at 1, waits 20 setpoints.
const IMPAIRED_SPEEDUP: f64 = 2.0;

fn impaired_mission(autopilot: Flavour, up: Impairment, down: Impairment) {
    let _one = serial();
    let mut o = RunOpts::new(autopilot, 6);
    o.speedup = IMPAIRED_SPEEDUP;
    o.link = Some((up, down));
    let Flown {
        run, report, fw, ..
    } = Run::fly(&o, MISSION);
    let c = run.proxy.as_ref().expect("the proxy").counts();
    let (up_n, down_n) = (c.upstream.get(), c.downstream.get());
    let (up_d, down_d) = (c.upstream.disorder(), c.downstream.disorder());
    note(&format!(
        "{autopilot} impaired: to the vehicle {} passed, {} lost, {} doubled, {} reordered; back {} passed, {} lost, {} doubled, {} reordered; {} views, {} command resends",
        up_n.0,
        up_n.1,
        up_d.0,
        up_d.1,
        down_n.0,
        down_n.1,
        down_d.0,
        down_d.1,
        report.views_captured,
        fw.command_resends
    ));
    assert!(
        up_n.1 > 0 && up_d.0 > 0 && up_d.1 > 0,
        "the link was impaired"
    );
    assert_eq!(down_n.1 > 0, down.loss > 0.0);
    assert!(fw.ok, "{fw:#?}");
    // `fly` checked: every view, landed, 0 setpoints outside the safe box.
    run.keep_if_asked();
}

fn bad_link(loss: f64) -> Impairment {
    Impairment {
        loss,
        duplicate: 0.05,
        reorder: 0.05,
        jitter: Duration::from_millis(50),
    }
}

#[test]
fn an_impaired_link_both_ways_ardupilot_completes_inside_the_box() {
    impaired_mission(Flavour::ArduPilot, bad_link(0.2), bad_link(0.2));
}

#[test]
fn an_impaired_link_with_one_way_loss_px4_completes_inside_the_box() {
    impaired_mission(Flavour::Px4, bad_link(0.2), bad_link(0.0));
}

/// Sends `datagram()`s to `target` at `per_second` for 5 s, paced in 10 ms batches;
/// how many were sent.
fn send_paced(
    target: std::net::SocketAddr,
    per_second: f64,
    mut datagram: impl FnMut() -> Vec<u8>,
) -> u64 {
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let (begun, mut sent) = (Instant::now(), 0u64);
    while begun.elapsed() < Duration::from_secs(5) {
        let due = (begun.elapsed().as_secs_f64() * per_second) as u64;
        while sent < due {
            let _ = sock.send_to(&datagram(), target);
            sent += 1;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    sent
}

/// Waits for the mission, which must complete: the firmware's log and report, and the
/// vehicle's.
fn completed(run: &mut Run) -> (String, FirmwareReport, hestia_sim::vehicle::Report) {
    let status = run.wait_firmware(MISSION);
    let log = run.log("firmware.log");
    assert!(status.is_some_and(|s| s.success()), "{status:?}\n{log}");
    let fw = run.firmware_result().expect("HESTIA_RESULT");
    (log, fw, run.vehicle_report())
}

#[test]
fn a_junk_flood_at_the_companion_keeps_setpoints_and_heartbeats_flowing() {
    let _one = serial();
    let mut o = RunOpts::new(Flavour::Px4, 6);
    // A clean proxy: it learns the companion's address, which the flood then hits.
    o.link = Some((Impairment::default(), Impairment::default()));
    let mut run = Run::start(&o);
    assert!(
        run.wait_view(1, Duration::from_secs(60)).is_some(),
        "{}",
        run.log("firmware.log")
    );
    let target = run
        .proxy
        .as_ref()
        .and_then(|p| p.client())
        .expect("the companion's address");
    let mut junk = vec![0u8; 1472];
    let mut s = 0x2545_f491_4f6c_dd1du64;
    // 2,000 datagrams/s of 1,472 bytes for 5 s.
    let sent = send_paced(target, 2000.0, || {
        for b in junk.iter_mut() {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            *b = s as u8;
        }
        junk.clone()
    });
    let (_, fw, report) = completed(&mut run);
    note(&format!(
        "flood: {sent} datagrams sent; malformed MAVLink counted {:?}",
        fw.malformed_mavlink
    ));
    assert!(sent >= 9_000, "{sent}");
    assert!(
        fw.malformed_mavlink.total() > 0,
        "{:?}",
        fw.malformed_mavlink
    );
    assert_streams_kept("flood", &run, &fw);
    assert_eq!(report.setpoint_violations, 0);
    assert_eq!(report.audit.offboard_losses, 0, "{:?}", report.audit);
    run.keep_if_asked();
}

#[test]
fn a_flood_of_well_formed_commands_keeps_setpoints_and_heartbeats_flowing() {
    command_flood(false);
}

#[test]
fn a_flood_of_unsigned_commands_at_a_keyed_ground_link_keeps_setpoints_flowing() {
    command_flood(true);
}

/// 200 datagrams a second of 87 valid MISSION_STARTs each, mid-mission, through the
/// vehicle's ground-station port onto the companion's one shared link (unkeyed: the
/// vehicle routes each datagram on, as an autopilot routes between its links) or at the
/// companion's own ground link (keyed: each frame refused unsigned). The mission
/// completes, the streams keep their bounds.
fn command_flood(keyed: bool) {
    use hestia_mavlink::ground::command_long;
    use hestia_mavlink::mavparse::encode_v2;
    use mavlink::MavHeader;
    use mavlink::dialects::ardupilotmega::MavCmd;
    let _one = serial();
    let what = if keyed {
        "keyed command flood"
    } else {
        "command flood"
    };
    let keys = tempfile::tempdir().unwrap();
    let mut o = RunOpts::new(Flavour::Px4, 6);
    o.link = Some((Impairment::default(), Impairment::default()));
    // The vehicle's ground-station port (a free one, taken and let go).
    let gcs: std::net::SocketAddr = std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .unwrap();
    if !keyed {
        o.vehicle_args = vec![format!("--gcs={gcs}")];
    }
    if keyed {
        let key = keys.path().join("signing.key");
        std::fs::write(&key, format!("{}\n", "c3".repeat(32))).unwrap();
        o.key = Some(key);
    }
    let mut run = Run::start(&o);
    assert!(
        run.wait_view(1, Duration::from_secs(60)).is_some(),
        "{}",
        run.log("firmware.log")
    );
    let target: std::net::SocketAddr = if keyed {
        let url = run.connect().expect("a keyed pair has its ground link");
        url.trim_start_matches("udpout:").parse().unwrap()
    } else {
        gcs
    };
    // Valid MISSION_START frames to the companion, each refused (a mission is flying):
    // 87 to a datagram, 200 datagrams a second for 5 s, as the attack that held the loop
    // 350 ms did.
    let start = command_long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7], (1, 191), 0);
    let datagram: Vec<u8> = (0..87u8)
        .flat_map(|seq| {
            encode_v2(
                MavHeader {
                    system_id: 255,
                    component_id: 190,
                    sequence: seq,
                },
                &start,
            )
        })
        .collect();
    let sent = send_paced(target, 200.0, || datagram.clone());
    let (log, fw, report) = completed(&mut run);
    let refusal_lines = log.matches("MAV_CMD_MISSION_START from").count();
    note(&format!(
        "{what}: {sent} datagrams of 87 starts sent; {refusal_lines} refusal lines logged; signing refused {:?}",
        fw.signing_refused
    ));
    assert!(sent >= 900, "{sent}");
    if keyed {
        assert!(
            fw.signing_refused.unsigned >= 87 * 900,
            "{:?}",
            fw.signing_refused
        );
        assert_eq!(
            refusal_lines, 0,
            "unsigned commands never reach the service"
        );
    } else {
        assert!(
            log.contains("more refused commands"),
            "the unanswered refusals are summed up:\n{log}"
        );
        assert!(refusal_lines <= 20, "{refusal_lines} refusal lines:\n{log}");
    }
    assert_streams_kept(what, &run, &fw);
    assert_eq!(report.setpoint_violations, 0);
    assert_eq!(report.audit.offboard_losses, 0, "{:?}", report.audit);
    run.keep_if_asked();
}

#[test]
fn a_camera_that_stalls_blacks_out_or_streams_junk_holds_then_returns_with_the_reason() {
    for fault in ["stall", "blackout", "junk"] {
        let _one = serial();
        let mut o = RunOpts::new(Flavour::Px4, 10);
        // The blackout (60 simulated s = 15 s real) outlasts the capture retries (4 x 2 s).
        o.vehicle_args = vec![
            format!("--camera-fault={fault}"),
            "--camera-fault-at-view=2".into(),
            "--camera-fault-s=60".into(),
        ];
        o.firmware_toml = vec!["[timeouts]".into(), "capture_s = 2.0".into()];
        o.link = Some((Impairment::default(), Impairment::default()));
        let (
            status,
            Flown {
                run,
                report,
                log,
                fw,
            },
        ) = Run::run_to_end(&o, MISSION);
        note(&format!(
            "camera {fault}: {} after {} views; camera faults counted {}, buffer peak {} bytes; vehicle {:?}",
            fw.reason, fw.views_taken, fw.malformed_camera, fw.camera_buffer_peak, report.camera
        ));
        assert!(
            status.is_some_and(|s| !s.success()),
            "{fault}: {status:?}\n{log}"
        );
        assert!(!fw.ok && fw.reason.contains("camera"), "{fault}: {fw:#?}");
        assert_eq!(fw.views_taken, 2, "{fault}");
        assert!(
            fw.camera_buffer_peak as usize <= hestia_firmware::camera_source::MAX_BUFFER,
            "{fault}: {}",
            fw.camera_buffer_peak
        );
        assert!(report.landed, "{fault}: returned and landed: {report:#?}");
        assert_eq!(report.setpoint_violations, 0);
        assert_eq!(
            report.audit.offboard_losses, 0,
            "{fault}: {:?}",
            report.audit
        );
        assert_streams_kept(&format!("camera {fault}"), &run, &fw);
        match fault {
            "junk" => assert!(report.camera.junk_sent > 0 && fw.malformed_camera > 0),
            "blackout" => assert!(report.camera.refused > 0, "{:?}", report.camera),
            _ => {}
        }
        run.keep_if_asked();
    }
}

#[test]
fn a_planner_that_takes_2_s_is_abandoned_at_the_deadline_and_px4_keeps_offboard() {
    let _one = serial();
    let mut o = RunOpts::new(Flavour::Px4, 4);
    o.planner = "slow".into();
    o.link = Some((Impairment::default(), Impairment::default()));
    let Flown {
        run,
        report,
        fw,
        log,
    } = Run::fly(&o, MISSION);
    note(&format!(
        "slow planner: {} fallbacks over {} views, OFFBOARD losses {}",
        fw.fallbacks, fw.views_taken, report.audit.offboard_losses
    ));
    // Every view after the first fell back, but for a boxed-in turn in place (no plan).
    assert!(
        fw.ok && fw.fallbacks + fw.look_arounds >= 3,
        "every plan fell back: {fw:#?}"
    );
    assert_eq!(fw.planner, "slow");
    assert!(
        log.contains(hestia_firmware::fallback::OVER_BUDGET),
        "{log}"
    );
    assert_eq!(report.audit.offboard_losses, 0, "{:?}", report.audit);
    assert_streams_kept("slow planner", &run, &fw);
    // The flight's recording replays bit for bit, abandoned plans included.
    let rec = recording_in(&run.dir.path().join("state/recordings"));
    let (ok, shown) = replay(&rec, &[]);
    assert!(ok && shown.contains("bit-identical"), "{shown}");
    run.keep_if_asked();
}

/// The simulator itself stalled: its process stopped for 0.6 s (2.4 simulated s), as a
/// loaded CI machine may deschedule it. Its clock pauses rather than fast-forward, so
/// its PX4 keeps OFFBOARD: a catch-up would step the physics past the setpoints queued
/// in its socket and blame the companion for the silence (seen once as a flake: PX4
/// left OFFBOARD before the first view).
#[test]
fn a_stalled_simulator_pauses_its_clock_and_px4_keeps_offboard() {
    let _one = serial();
    let mut run = Run::start(&RunOpts::new(Flavour::Px4, 3));
    assert!(
        run.wait_view(1, Duration::from_secs(60)).is_some(),
        "{}",
        run.log("firmware.log")
    );
    run.pause_vehicle(Duration::from_millis(600));
    let status = run.wait_firmware(MISSION);
    let log = run.log("firmware.log");
    assert!(status.is_some_and(|s| s.success()), "{status:?}\n{log}");
    let report = run.vehicle_report();
    note(&format!(
        "stalled simulator: its clock paused {:.2} s; OFFBOARD losses {}, {} views",
        report.slipped_s, report.audit.offboard_losses, report.views_captured
    ));
    assert!(report.slipped_s >= 0.3, "{report:#?}");
    assert_eq!(report.audit.offboard_losses, 0, "{:?}", report.audit);
    assert!(report.landed && report.views_captured >= 3, "{report:#?}");
    assert_eq!(report.setpoint_violations, 0);
    run.keep_if_asked();
}

/// `kill -9` of the companion mid-mission: PX4 leaves OFFBOARD within its loss timeout
/// (1 s of setpoints missing), ArduPilot stays in GUIDED holding its last target.
#[test]
fn the_companion_killed_mid_mission_px4_leaves_offboard_ardupilot_holds() {
    for autopilot in [Flavour::Px4, Flavour::ArduPilot] {
        let _one = serial();
        let mut run = Run::start(&RunOpts::new(autopilot, 30));
        assert!(
            run.wait_view(2, Duration::from_secs(60)).is_some(),
            "{}",
            run.log("firmware.log")
        );
        run.kill_firmware();
        // 16 simulated seconds with nobody commanding.
        std::thread::sleep(Duration::from_secs(4));
        let r = run.vehicle_report();
        let a = &r.audit;
        let last = a.last_setpoint_at.expect("setpoints came");
        note(&format!(
            "{autopilot} after kill -9: mode {}, OFFBOARD lost at {:?} (last setpoint {last:.2}), drift {:?} m, landed {}",
            r.mode, a.offboard_lost_at, a.drift_after_last_setpoint_m, r.landed
        ));
        assert!(r.sim_time_s - last > 10.0, "the vehicle ran on: {r:#?}");
        assert!(!r.landed, "still in the air");
        match autopilot {
            Flavour::Px4 => {
                let lost = a.offboard_lost_at.expect("PX4 left OFFBOARD");
                assert_eq!(a.offboard_losses, 1);
                assert!(
                    lost - last <= 1.05,
                    "left OFFBOARD {:.2} s after the last setpoint",
                    lost - last
                );
                assert_eq!(r.mode, "Hold");
            }
            Flavour::ArduPilot => {
                assert_eq!(r.mode, "Guided");
                assert_eq!(a.offboard_losses, 0);
                // It finishes the step it was given, then stays there.
                let drift = a.drift_after_last_setpoint_m.expect("a drift");
                assert!(drift < 3.5, "{drift}");
            }
        }
        run.keep_if_asked();
    }
}
