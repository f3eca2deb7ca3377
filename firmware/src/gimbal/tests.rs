use super::*;
use mavlink::dialects::ardupilotmega::{
    AUTOPILOT_VERSION_DATA, GIMBAL_MANAGER_INFORMATION_DATA, MavProtocolCapability,
};

const FC: (u8, u8) = (1, 1);
const US: (u8, u8) = (1, 191);

fn t(s: f64) -> Duration {
    Duration::from_secs_f64(s)
}

fn commands(out: &[MavMessage]) -> Vec<(MavCmd, u8, [f32; 7])> {
    out.iter()
        .filter_map(|m| match m {
            MavMessage::COMMAND_LONG(c) => Some((
                c.command,
                c.target_component,
                [
                    c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
                ],
            )),
            _ => None,
        })
        .collect()
}

fn ack(command: MavCmd, result: MavResult) -> COMMAND_ACK_DATA {
    COMMAND_ACK_DATA {
        command,
        result,
        ..Default::default()
    }
}

fn info(device: u8) -> MavMessage {
    MavMessage::GIMBAL_MANAGER_INFORMATION(GIMBAL_MANAGER_INFORMATION_DATA {
        gimbal_device_id: device,
        ..Default::default()
    })
}

#[test]
fn a_manager_is_claimed_then_pointed_with_the_command_and_a_lost_claim_is_made_again() {
    let mut p = Pointing::default();
    let asked = commands(&p.requests(t(0.0), FC));
    assert_eq!(asked[0].0, MavCmd::MAV_CMD_REQUEST_MESSAGE);
    assert_eq!(asked[0].2[0], 280.0);
    assert_eq!(p.protocol(t(0.5), None), Protocol::Unknown);
    assert!(
        p.point(0.3, t(0.5), US, FC, None).is_empty(),
        "nothing before it is known"
    );
    assert!(p.observe(&info(154), FC, FC));
    assert_eq!(
        p.protocol(t(0.6), None),
        Protocol::ManagerV2 {
            manager: FC,
            device: 154
        }
    );
    let sent = commands(&p.point(0.5, t(1.0), US, FC, None));
    assert_eq!(sent.len(), 2, "{sent:?}");
    let (cmd, to, params) = sent[0];
    assert_eq!((cmd, to), (MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, 1));
    assert_eq!(&params[..4], &[1.0, 191.0, -1.0, -1.0]);
    assert_eq!(params[6], 154.0);
    let (cmd, _, params) = sent[1];
    assert_eq!(cmd, MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW);
    // 0.5 rad down is -28.6 degrees in MAVLink's convention (positive up).
    assert!((params[0] + 0.5f32.to_degrees()).abs() < 1e-4, "{params:?}");
    assert!(p.on_ack(
        &ack(
            MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
            MavResult::MAV_RESULT_ACCEPTED
        ),
        t(1.1)
    ));
    assert!(p.claimed());
    let again = commands(&p.point(0.5, t(1.5), US, FC, None));
    assert_eq!(again.len(), 1, "claimed once: {again:?}");
    // Denied after the claim: control was lost, claimed again next time.
    p.on_ack(
        &ack(
            MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
            MavResult::MAV_RESULT_DENIED,
        ),
        t(1.6),
    );
    assert!(!p.claimed());
    assert_eq!(
        commands(&p.point(0.5, t(2.0), US, FC, None))[0].0,
        MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE
    );
    // Not a gimbal command: not ours to take.
    assert!(!p.on_ack(
        &ack(MavCmd::MAV_CMD_NAV_TAKEOFF, MavResult::MAV_RESULT_ACCEPTED),
        t(2.1)
    ));
}

#[test]
fn a_refused_claim_is_noted_once_and_tried_again_later() {
    let mut p = Pointing::default();
    p.requests(t(0.0), FC);
    p.observe(&info(0), FC, FC);
    p.point(0.0, t(0.0), US, FC, None);
    p.on_ack(
        &ack(
            MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
            MavResult::MAV_RESULT_DENIED,
        ),
        t(0.1),
    );
    p.on_ack(
        &ack(
            MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
            MavResult::MAV_RESULT_DENIED,
        ),
        t(0.2),
    );
    assert_eq!(p.noted, [MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE]);
    assert_eq!(
        commands(&p.point(0.0, t(1.0), US, FC, None)).len(),
        1,
        "not at once"
    );
    assert_eq!(
        commands(&p.point(0.0, t(5.2), US, FC, None)).len(),
        2,
        "after 5 s"
    );
}

#[test]
fn no_manager_answering_is_mount_control_or_a_fixed_mount() {
    // ArduPilot 4.0: no answer (its REQUEST_MESSAGE fails), a gimbal device heard.
    let mut p = Pointing::default();
    let hb = MavMessage::HEARTBEAT(mavlink::dialects::ardupilotmega::HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GIMBAL,
        ..Default::default()
    });
    assert!(p.observe(&hb, (1, 154), FC));
    for s in 0..3 {
        assert_eq!(commands(&p.requests(t(f64::from(s)), FC)).len(), 1);
    }
    assert!(p.requests(t(3.0), FC).is_empty(), "asked three times");
    assert_eq!(p.protocol(t(2.5), None), Protocol::Unknown);
    assert_eq!(p.protocol(t(3.0), None), Protocol::MountControl);
    let sent = commands(&p.point(0.4, t(3.0), US, FC, None));
    assert_eq!(sent[0].0, MavCmd::MAV_CMD_DO_MOUNT_CONTROL);
    assert!((sent[0].2[0] + 0.4f32.to_degrees()).abs() < 1e-4);
    assert_eq!(sent[0].2[6], 2.0, "MAV_MOUNT_MODE_MAVLINK_TARGETING");

    // Nothing heard, a fixed mount configured: nothing to point.
    let mut f = Pointing::default();
    for s in 0..3 {
        f.requests(t(f64::from(s)), FC);
    }
    assert_eq!(f.protocol(t(3.0), Some(0.3)), Protocol::Fixed);
    assert!(f.point(0.3, t(3.0), US, FC, Some(0.3)).is_empty());
    // And without one configured, mount control is tried: pointing is all it can do.
    assert_eq!(f.protocol(t(3.0), None), Protocol::MountControl);
}

#[test]
fn a_manager_announced_by_autopilot_version_is_waited_for_longer() {
    let mut p = Pointing::default();
    let v = MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
        capabilities: MavProtocolCapability::from_bits_retain(CAP_GIMBAL_MANAGER),
        ..Default::default()
    });
    assert!(p.observe(&v, FC, FC));
    for s in 0..5 {
        p.requests(t(f64::from(s)), FC);
    }
    assert_eq!(p.protocol(t(5.0), None), Protocol::Unknown);
    assert!(p.observe(&info(1), (1, 1), FC));
    assert!(matches!(
        p.protocol(t(5.0), None),
        Protocol::ManagerV2 { .. }
    ));
}
