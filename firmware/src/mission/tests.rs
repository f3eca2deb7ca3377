//! Mission tests: a simulated flight controller and depth camera in the same process,
//! driven by a manual clock (no sleeping, no sockets).

use super::*;
use crate::clock::ManualClock;
use crate::config::Config;
use crate::frames::{self, LocalFrame};
use crate::messages::SETPOINT_TYPE_MASK;
use crate::planners::PlannerName;
use crate::report::Autopilot;
use crate::session::{ARDUPILOT_GUIDED, PX4_OFFBOARD_MAIN};
use hestia_core::planner::{PlanContext, PlanError, Planner, Viewpoint};
use hestia_core::{CameraPose, Vec3};
use mavlink::MavHeader;
use mavlink::MavlinkVersion;
use mavlink::dialects::ardupilotmega::{
    ATTITUDE_DATA, COMMAND_ACK_DATA, COMMAND_LONG_DATA, GIMBAL_DEVICE_ATTITUDE_STATUS_DATA,
    LOCAL_POSITION_NED_DATA, MavResult,
};
use mavlink::dialects::ardupilotmega::{
    HEARTBEAT_DATA, MavAutopilot, MavCmd, MavFrame, MavMessage, MavModeFlag, MavState, MavType,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
};

const STEP: f64 = 0.02;

fn config(extra: &str) -> Config {
    Config::parse(&format!(
        r#"
[mavlink]
endpoint = "udpout:127.0.0.1:14550"
request_streams = true
[safety]
safe_min = [-9.0, -9.0, 1.0]
safe_max = [9.0, 9.0, 10.0]
max_step_m = 2.0
takeoff_height_m = 4.0
[camera]
source = "none"
[camera.intrinsics]
width = 32
height = 32
fx = 18.4
fy = 18.4
cx = 16.0
cy = 16.0
min_range = 0.1
max_range = 60.0
[timeouts]
capture_s = 1.0
{extra}
"#
    ))
    .unwrap()
}

/// A flight controller that teleports to each setpoint (ArduPilot or PX4 flavour).
struct Vehicle {
    autopilot: Autopilot,
    ned: Vec3,
    yaw: f32,
    gimbal_pitch: f32,
    armed: bool,
    mode: u32,
    time_us: u64,
    ack: bool,
    held_acks: Vec<COMMAND_ACK_DATA>,
    hold_acks: bool,
    commands: Vec<(f64, COMMAND_LONG_DATA)>,
    setpoints: Vec<(f64, SET_POSITION_TARGET_LOCAL_NED_DATA, Vec3)>,
    heartbeat: bool,
    position: bool,
}

fn rx(message: MavMessage) -> Received {
    Received {
        header: MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        },
        message,
        version: MavlinkVersion::V2,
    }
}

impl Vehicle {
    fn new(autopilot: Autopilot) -> Self {
        Self {
            autopilot,
            ned: Vec3::new(2.0, -7.0, 0.0),
            yaw: 0.3,
            gimbal_pitch: 0.0,
            armed: false,
            mode: 0,
            time_us: 10_000_000,
            ack: true,
            held_acks: Vec::new(),
            hold_acks: false,
            commands: Vec::new(),
            setpoints: Vec::new(),
            heartbeat: true,
            position: true,
        }
    }

    fn in_control(&self) -> bool {
        match self.autopilot {
            Autopilot::Ardupilot => {
                self.mode == ARDUPILOT_GUIDED && self.armed && self.ned.z < -0.5
            }
            Autopilot::Px4 => self.mode == PX4_OFFBOARD_MAIN << 16 && self.armed,
        }
    }

    fn take(&mut self, outs: &[Output], t: f64) -> (Vec<Received>, Vec<u32>) {
        let mut replies = Vec::new();
        let mut captures = Vec::new();
        for o in outs {
            match o {
                Output::Send(MavMessage::COMMAND_LONG(c)) => {
                    self.commands.push((t, c.clone()));
                    if !self.ack {
                        continue;
                    }
                    match c.command {
                        MavCmd::MAV_CMD_DO_SET_MODE => {
                            self.mode = (c.param2 as u32)
                                << if self.autopilot == Autopilot::Px4 {
                                    16
                                } else {
                                    0
                                }
                        }
                        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => self.armed = c.param1 == 1.0,
                        MavCmd::MAV_CMD_NAV_TAKEOFF => self.ned.z = -c.param7,
                        MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH | MavCmd::MAV_CMD_NAV_LAND => {
                            self.ned.z = 0.0;
                            self.armed = false;
                            self.mode = 6;
                        }
                        _ => {}
                    }
                    let ack = COMMAND_ACK_DATA {
                        command: c.command,
                        result: MavResult::MAV_RESULT_ACCEPTED,
                    };
                    if self.hold_acks {
                        self.held_acks.push(ack);
                    } else {
                        replies.push(rx(MavMessage::COMMAND_ACK(ack)));
                    }
                }
                Output::Send(MavMessage::SET_POSITION_TARGET_LOCAL_NED(s)) => {
                    self.setpoints.push((t, s.clone(), self.ned));
                    if self.in_control() {
                        self.ned = Vec3::new(s.x, s.y, s.z);
                        self.yaw = s.yaw;
                    }
                }
                Output::Send(MavMessage::GIMBAL_MANAGER_SET_PITCHYAW(g)) => {
                    self.gimbal_pitch = g.pitch
                }
                Output::Send(_) => {}
                Output::Capture { seq, .. } => captures.push(*seq),
            }
        }
        (replies, captures)
    }

    fn telemetry(&self) -> Vec<Received> {
        let ms = (self.time_us / 1000) as u32;
        let mut v = Vec::new();
        if self.heartbeat {
            let autopilot = match self.autopilot {
                Autopilot::Ardupilot => MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
                Autopilot::Px4 => MavAutopilot::MAV_AUTOPILOT_PX4,
            };
            let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
            if self.armed {
                base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
            }
            v.push(rx(MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: self.mode,
                mavtype: MavType::MAV_TYPE_QUADROTOR,
                autopilot,
                base_mode: base,
                system_status: MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            })));
        }
        if self.position {
            v.push(rx(MavMessage::LOCAL_POSITION_NED(
                LOCAL_POSITION_NED_DATA {
                    time_boot_ms: ms,
                    x: self.ned.x,
                    y: self.ned.y,
                    z: self.ned.z,
                    ..Default::default()
                },
            )));
            v.push(rx(MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: ms,
                yaw: self.yaw,
                ..Default::default()
            })));
        }
        v.push(rx(MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(
            GIMBAL_DEVICE_ATTITUDE_STATUS_DATA {
                time_boot_ms: ms,
                q: frames::pitch_quaternion(self.gimbal_pitch),
                ..Default::default()
            },
        )));
        v
    }

    /// Depth of a flat ground and a 2 x 2 x 3 m block at the scene centre, from the true pose.
    fn render(&self, cfg: &Config, seq: u32) -> Frame {
        let frame = LocalFrame::new(cfg.scene.origin_ned);
        let pose = CameraPose::new(
            frame.ned_to_enu(&self.ned),
            frames::yaw_ned_to_enu(self.yaw),
            frames::gimbal_pitch_to_camera(self.gimbal_pitch),
        )
        .unwrap();
        let k = cfg.camera.intrinsics;
        let rot = pose.rotation();
        let (lo, hi) = (Vec3::new(-1.0, -1.0, 0.0), Vec3::new(1.0, 1.0, 3.0));
        let mut depth = Vec::new();
        for v in 0..k.height {
            for u in 0..k.width {
                let ray = k.pixel_ray(u, v);
                let d = rot * ray;
                let o = pose.position;
                let mut t = if d.z < 0.0 { -o.z / d.z } else { f32::INFINITY };
                let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
                for a in 0..3 {
                    let (p, q) = ((lo[a] - o[a]) / d[a], (hi[a] - o[a]) / d[a]);
                    t0 = t0.max(p.min(q));
                    t1 = t1.min(p.max(q));
                }
                if t0 <= t1 && t0 > 0.0 {
                    t = t.min(t0);
                }
                // z-depth: the ray has z = 1 in the optical frame.
                depth.push(if t.is_finite() { t } else { 0.0 });
            }
        }
        let n = depth.len();
        Frame {
            seq,
            timestamp_us: self.time_us,
            width: k.width,
            height: k.height,
            depth,
            gray: vec![128; n],
        }
    }
}

struct Rig {
    clock: ManualClock,
    mission: Mission<ManualClock>,
    vehicle: Vehicle,
    cfg: Config,
    t: f64,
    sent: Vec<(f64, MavMessage)>,
    camera: bool,
}

impl Rig {
    fn new(
        cfg: Config,
        autopilot: Autopilot,
        planner: Box<dyn Planner<G> + Send>,
        name: &str,
    ) -> Self {
        let clock = ManualClock::new();
        let planning = PlannerWithFallback::new(name.parse().unwrap(), planner, cfg.mission.seed);
        let mission = Mission::new(cfg.clone(), clock.clone(), planning);
        Self {
            clock,
            mission,
            vehicle: Vehicle::new(autopilot),
            cfg,
            t: 0.0,
            sent: Vec::new(),
            camera: true,
        }
    }

    fn frontier(cfg: Config, autopilot: Autopilot) -> Self {
        Self::new(
            cfg,
            autopilot,
            Box::new(crate::planners::frontier(1)),
            "frontier",
        )
    }

    fn feed(&mut self, input: Input<'_>) {
        let outs = self.mission.handle(input);
        self.deliver(outs);
    }

    fn deliver(&mut self, outs: Vec<Output>) {
        for o in &outs {
            if let Output::Send(m) = o {
                self.sent.push((self.t, m.clone()));
            }
        }
        let (replies, captures) = self.vehicle.take(&outs, self.t);
        for r in replies {
            let o = self.mission.handle(Input::Mavlink(&r));
            self.deliver(o);
        }
        if self.camera {
            for seq in captures {
                let f = self.vehicle.render(&self.cfg, seq);
                let o = self.mission.handle(Input::Frame(f));
                self.deliver(o);
            }
        }
    }

    /// Runs for `secs` of simulated time or until the mission ends.
    fn run(&mut self, secs: f64) {
        let end = self.t + secs;
        while self.t < end && self.mission.outcome().is_none() {
            self.step();
        }
    }

    fn step(&mut self) {
        self.clock.advance_secs(STEP);
        self.t += STEP;
        self.vehicle.time_us += (STEP * 1e6) as u64;
        for r in self.vehicle.telemetry() {
            self.feed(Input::Mavlink(&r));
        }
        self.feed(Input::Tick);
    }

    fn run_until(&mut self, secs: f64, pred: impl Fn(&Rig) -> bool) {
        let end = self.t + secs;
        while self.t < end && self.mission.outcome().is_none() && !pred(self) {
            self.step();
        }
        assert!(pred(self), "condition not reached by t = {:.2}", self.t);
    }

    fn commands(&self) -> Vec<MavCmd> {
        self.vehicle
            .commands
            .iter()
            .map(|(_, c)| c.command)
            .collect()
    }
}

fn setpoint_enu(cfg: &Config, s: &SET_POSITION_TARGET_LOCAL_NED_DATA) -> Vec3 {
    LocalFrame::new(cfg.scene.origin_ned).ned_to_enu(&Vec3::new(s.x, s.y, s.z))
}

fn assert_setpoints_safe(rig: &Rig) {
    let safe = rig.cfg.safety.safe_box();
    assert!(!rig.vehicle.setpoints.is_empty());
    for (t, s, vehicle_ned) in &rig.vehicle.setpoints {
        assert_eq!(s.coordinate_frame, MavFrame::MAV_FRAME_LOCAL_NED);
        assert_eq!(s.type_mask.bits(), SETPOINT_TYPE_MASK);
        let p = setpoint_enu(&rig.cfg, s);
        assert!(
            p.iter().all(|v| v.is_finite()) && s.yaw.is_finite(),
            "t={t}"
        );
        assert!(
            safe.contains(&p),
            "setpoint {p:?} outside the safe box at t={t}"
        );
        let vehicle =
            safe.clamp(&LocalFrame::new(rig.cfg.scene.origin_ned).ned_to_enu(vehicle_ned));
        assert!(
            (p - vehicle).norm() <= rig.cfg.safety.limits.max_step() + 1e-3,
            "step too long at t={t}"
        );
    }
}

#[test]
fn ardupilot_mission_completes_and_lands() {
    let cfg = config("[mission]\nviews = 4\n[scene]\norigin_ned = [1.0, -2.0, 0.0]");
    let mut rig = Rig::frontier(cfg, Autopilot::Ardupilot);
    rig.run(120.0);
    let (ok, reason) = rig.mission.outcome().cloned().expect("mission ended");
    assert!(ok, "{reason}");
    assert!(
        reason.contains("view budget") && reason.contains("landed"),
        "{reason}"
    );
    let r = rig.mission.report();
    assert_eq!(r.views_taken, 4);
    assert_eq!(r.autopilot, Some(Autopilot::Ardupilot));
    assert!(r.landed && r.coverage_estimate > 0.05, "{r:?}");
    let cmds = rig.commands();
    let pos = |c: MavCmd| {
        cmds.iter()
            .position(|&x| x == c)
            .unwrap_or_else(|| panic!("{c:?} not sent: {cmds:?}"))
    };
    assert!(pos(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL) < pos(MavCmd::MAV_CMD_DO_SET_MODE));
    assert!(pos(MavCmd::MAV_CMD_DO_SET_MODE) < pos(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM));
    assert!(pos(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM) < pos(MavCmd::MAV_CMD_NAV_TAKEOFF));
    assert!(pos(MavCmd::MAV_CMD_NAV_TAKEOFF) < pos(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH));
    let mode = &rig.vehicle.commands[pos(MavCmd::MAV_CMD_DO_SET_MODE)].1;
    assert_eq!((mode.param1, mode.param2), (1.0, 4.0));
    let takeoff = &rig.vehicle.commands[pos(MavCmd::MAV_CMD_NAV_TAKEOFF)].1;
    assert_eq!(takeoff.param7, 4.0);
    // ArduPilot: no setpoints before the takeoff command.
    let t_takeoff = rig.vehicle.commands[pos(MavCmd::MAV_CMD_NAV_TAKEOFF)].0;
    assert!(
        rig.vehicle
            .setpoints
            .iter()
            .all(|(t, _, _)| *t >= t_takeoff)
    );
    assert_setpoints_safe(&rig);
    // At least 10 Hz while streaming.
    let ts: Vec<f64> = rig.vehicle.setpoints.iter().map(|(t, _, _)| *t).collect();
    assert!(
        ts.windows(2).all(|w| w[1] - w[0] <= 0.1 + 1e-9),
        "setpoint gap over 100 ms"
    );
    // Heartbeats at 1 Hz from the mission itself.
    let hbs: Vec<f64> = rig
        .sent
        .iter()
        .filter(|(_, m)| matches!(m, MavMessage::HEARTBEAT(_)))
        .map(|(t, _)| *t)
        .collect();
    assert!(hbs.windows(2).all(|w| (w[1] - w[0] - 1.0).abs() < 0.05));
    // The camera pitch was commanded through the gimbal manager.
    assert!(
        rig.sent
            .iter()
            .any(|(_, m)| matches!(m, MavMessage::GIMBAL_MANAGER_SET_PITCHYAW(_)))
    );
}

#[test]
fn px4_streams_setpoints_before_offboard() {
    let cfg = config("[mission]\nviews = 3\nfinish = \"land\"");
    let mut rig = Rig::frontier(cfg, Autopilot::Px4);
    rig.run(120.0);
    let (ok, reason) = rig.mission.outcome().cloned().unwrap();
    assert!(ok, "{reason}");
    let (t_mode, mode) = rig
        .vehicle
        .commands
        .iter()
        .find(|(_, c)| c.command == MavCmd::MAV_CMD_DO_SET_MODE)
        .cloned()
        .unwrap();
    assert_eq!((mode.param1, mode.param2), (1.0, 6.0));
    let before = rig
        .vehicle
        .setpoints
        .iter()
        .filter(|(t, _, _)| *t < t_mode)
        .count();
    assert!(before >= 10, "only {before} setpoints before OFFBOARD");
    assert!(rig.commands().contains(&MavCmd::MAV_CMD_NAV_LAND));
    assert!(!rig.commands().contains(&MavCmd::MAV_CMD_NAV_TAKEOFF));
    assert_setpoints_safe(&rig);
}

fn airborne_at_a_view(autopilot: Autopilot, extra: &str) -> Rig {
    let mut rig = Rig::frontier(config(extra), autopilot);
    rig.run_until(60.0, |r| {
        r.mission.flying_to_view() && r.mission.report().views_taken >= 1
    });
    rig
}

#[test]
fn heartbeat_loss_stops_commanding_within_3_s() {
    let mut rig = airborne_at_a_view(Autopilot::Ardupilot, "[mission]\nviews = 10");
    rig.vehicle.heartbeat = false;
    rig.vehicle.position = false;
    let lost_at = rig.t;
    let n = rig.sent.len();
    rig.run(5.0);
    let (ok, reason) = rig.mission.outcome().cloned().unwrap();
    assert!(!ok && reason.contains("heartbeat lost"), "{reason}");
    let last_command = rig.sent[n..]
        .iter()
        .filter(|(_, m)| !matches!(m, MavMessage::HEARTBEAT(_)))
        .map(|(t, _)| *t)
        .fold(lost_at, f64::max);
    assert!(
        last_command - lost_at <= 3.0 + 2.0 * STEP,
        "commanded {:.2} s after the loss",
        last_command - lost_at
    );
    // Nothing at all comes out once stopped.
    for _ in 0..100 {
        rig.clock.advance_secs(0.1);
        assert!(rig.mission.handle(Input::Tick).is_empty());
    }
}

#[test]
fn stale_position_holds_then_resumes() {
    let mut rig = airborne_at_a_view(Autopilot::Ardupilot, "[mission]\nviews = 3");
    rig.camera = false;
    rig.vehicle.position = false;
    let last = rig.vehicle.ned;
    rig.run(1.5);
    assert!(rig.mission.holding());
    let since = rig.vehicle.setpoints.len();
    let views = rig.mission.report().views_taken;
    rig.run(3.0);
    let held = &rig.vehicle.setpoints[since..];
    assert!(
        held.len() >= 25,
        "hold setpoints keep streaming: {}",
        held.len()
    );
    for (_, s, _) in held {
        assert!(
            (Vec3::new(s.x, s.y, s.z) - last).norm() < 1e-4,
            "hold at the last known position"
        );
    }
    assert_eq!(rig.mission.report().views_taken, views);
    rig.vehicle.position = true;
    rig.camera = true;
    rig.run(120.0);
    let (ok, reason) = rig.mission.outcome().cloned().unwrap();
    assert!(ok, "{reason}");
}

/// A planner that always fails, or sleeps past its budget on the manual clock, or
/// returns a wild point.
struct BadPlanner {
    mode: u8,
    clock: ManualClock,
}

impl Planner<G> for BadPlanner {
    fn name(&self) -> &'static str {
        "bad"
    }

    fn plan(&mut self, ctx: &PlanContext<'_, G>) -> Result<Viewpoint, PlanError> {
        match self.mode {
            0 => Err(PlanError::failed("model exploded")),
            1 => {
                self.clock.advance_secs(2.0);
                Ok(Viewpoint {
                    position: ctx.pose.position,
                    look_at: Vec3::zeros(),
                })
            }
            2 => Ok(Viewpoint {
                position: Vec3::new(f32::NAN, 0.0, 0.0),
                look_at: Vec3::zeros(),
            }),
            _ => Ok(Viewpoint {
                position: Vec3::new(1e6, -1e6, 1e6),
                look_at: Vec3::zeros(),
            }),
        }
    }
}

fn bad_rig(mode: u8, name: &str, extra: &str) -> Rig {
    let clock = ManualClock::new();
    let cfg = config(extra);
    let planner = Box::new(BadPlanner {
        mode,
        clock: clock.clone(),
    });
    let planning = PlannerWithFallback::new(name.parse().unwrap(), planner, cfg.mission.seed);
    let mission = Mission::new(cfg.clone(), clock.clone(), planning);
    Rig {
        clock,
        mission,
        vehicle: Vehicle::new(Autopilot::Ardupilot),
        cfg,
        t: 0.0,
        sent: Vec::new(),
        camera: true,
    }
}

#[test]
fn planner_errors_and_overruns_fall_back_to_frontier() {
    for mode in [0u8, 1, 2] {
        let mut rig = bad_rig(mode, "policy", "[mission]\nviews = 3");
        rig.run(120.0);
        let (ok, reason) = rig.mission.outcome().cloned().unwrap();
        assert!(ok, "mode {mode}: {reason}");
        let r = rig.mission.report();
        assert_eq!(r.fallbacks, 2, "mode {mode}: two plans, both fell back");
        assert_eq!(r.views_taken, 3);
        assert_setpoints_safe(&rig);
    }
}

#[test]
fn wild_planner_output_never_leaves_the_safe_box() {
    let mut rig = bad_rig(3, "policy", "[mission]\nviews = 3");
    rig.run(200.0);
    assert!(
        rig.mission.outcome().is_some_and(|o| o.0),
        "{:?}",
        rig.mission.outcome()
    );
    assert!(rig.mission.report().guard.box_clamped + rig.mission.report().guard.step_limited > 0);
    assert_setpoints_safe(&rig);
}

#[test]
fn every_planner_failing_holds_then_returns() {
    // The failing planner is the fallback itself: nothing to fall back to but holding.
    let mut rig = bad_rig(
        0,
        "frontier",
        "[mission]\nviews = 5\n[planner]\nmax_failures = 3\nretry_s = 1.0",
    );
    rig.run(200.0);
    let (ok, reason) = rig.mission.outcome().cloned().unwrap();
    assert!(
        !ok && reason.contains("no viewpoint after 3 planning rounds") && reason.contains("landed"),
        "{reason}"
    );
    assert_eq!(rig.mission.report().holds, 3);
    assert!(
        rig.commands()
            .contains(&MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH)
    );
}

#[test]
fn unacknowledged_command_is_retried_then_fails_with_reason() {
    let mut cfg = config("");
    cfg.mavlink.request_streams = false;
    let mut rig = Rig::frontier(cfg, Autopilot::Ardupilot);
    rig.vehicle.ack = false;
    rig.run(30.0);
    let (ok, reason) = rig.mission.outcome().cloned().unwrap();
    assert!(
        !ok && reason.contains("no COMMAND_ACK after 4 tries"),
        "{reason}"
    );
    let modes = rig
        .vehicle
        .commands
        .iter()
        .filter(|(_, c)| c.command == MavCmd::MAV_CMD_DO_SET_MODE)
        .count();
    assert_eq!(modes, 4, "sent once, resent three times");
    let confirmations: Vec<u8> = rig
        .vehicle
        .commands
        .iter()
        .map(|(_, c)| c.confirmation)
        .collect();
    assert_eq!(confirmations, vec![0, 1, 2, 3]);
}

#[test]
fn shutdown_finishes_the_command_then_holds() {
    let mut cfg = config("[mission]\nviews = 5");
    cfg.mavlink.request_streams = false;
    let mut rig = Rig::frontier(cfg, Autopilot::Ardupilot);
    // Acks are held back and released one by one until the takeoff is in flight.
    rig.vehicle.hold_acks = true;
    for _ in 0..50 {
        rig.run(0.1);
        if rig.commands().contains(&MavCmd::MAV_CMD_NAV_TAKEOFF) {
            break;
        }
        for ack in std::mem::take(&mut rig.vehicle.held_acks) {
            let r = rx(MavMessage::COMMAND_ACK(ack));
            rig.feed(Input::Mavlink(&r));
        }
    }
    assert!(rig.commands().contains(&MavCmd::MAV_CMD_NAV_TAKEOFF));
    let n = rig.vehicle.setpoints.len();
    rig.feed(Input::Shutdown);
    rig.run(0.5);
    assert!(
        rig.mission.outcome().is_none(),
        "must not leave mid-command"
    );
    rig.vehicle.hold_acks = false;
    for ack in std::mem::take(&mut rig.vehicle.held_acks) {
        let r = rx(MavMessage::COMMAND_ACK(ack));
        rig.feed(Input::Mavlink(&r));
    }
    rig.run(1.0);
    let (ok, reason) = rig.mission.outcome().cloned().unwrap();
    assert!(!ok && reason.contains("holding"), "{reason}");
    assert_eq!(
        rig.vehicle.setpoints.len(),
        n + 1,
        "one hold setpoint after the ack"
    );

    // Mid-mission: the last thing sent is a hold setpoint where the vehicle is.
    let mut rig = airborne_at_a_view(Autopilot::Ardupilot, "[mission]\nviews = 10");
    let n = rig.vehicle.setpoints.len();
    rig.feed(Input::Shutdown);
    rig.run(1.0);
    let (ok, reason) = rig.mission.outcome().cloned().unwrap();
    assert!(!ok && reason.contains("vehicle left holding"), "{reason}");
    let (_, last, at) = rig.vehicle.setpoints.last().unwrap();
    assert!(rig.vehicle.setpoints.len() > n);
    assert!((Vec3::new(last.x, last.y, last.z) - *at).norm() < 1e-4);
}

#[test]
fn frame_pose_is_interpolated_at_its_timestamp() {
    let cfg = config("");
    let clock = ManualClock::new();
    let frontier = Box::new(crate::planners::frontier(1));
    let planning = PlannerWithFallback::new(PlannerName::Frontier, frontier, 0);
    let mut m = Mission::new(cfg, clock.clone(), planning);
    let hb = Vehicle::new(Autopilot::Ardupilot).telemetry().remove(0);
    m.handle(Input::Mavlink(&hb));
    for (ms, north, yaw) in [(1000u32, 0.0f32, 0.0f32), (1100, 1.0, 0.2)] {
        let p = rx(MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: ms,
            x: north,
            z: -5.0,
            ..Default::default()
        }));
        let a = rx(MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: ms,
            yaw,
            ..Default::default()
        }));
        let g = rx(MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(
            GIMBAL_DEVICE_ATTITUDE_STATUS_DATA {
                time_boot_ms: ms,
                q: frames::pitch_quaternion(-0.4),
                ..Default::default()
            },
        ));
        for r in [p, a, g] {
            m.handle(Input::Mavlink(&r));
        }
    }
    let pose = m.telemetry.pose_at(1_050_000, 0.0).unwrap();
    // Half-way north (ENU y), yaw half-way (NED 0.1 -> ENU pi/2 - 0.1), pitch 0.4 down.
    assert!(
        (pose.position - Vec3::new(0.0, 0.5, 5.0)).norm() < 1e-5,
        "{:?}",
        pose.position
    );
    assert!((pose.yaw - (core::f32::consts::FRAC_PI_2 - 0.1)).abs() < 1e-5);
    assert!((pose.pitch - 0.4).abs() < 1e-5);
    assert!(
        m.telemetry.pose_at(2_000_000, 0.0).is_none(),
        "outside the history"
    );
}

#[test]
fn camera_faults_and_stale_frames_are_counted_not_fatal() {
    let mut rig = airborne_at_a_view(Autopilot::Ardupilot, "[mission]\nviews = 3");
    let e = CameraError::Corrupt(hestia_wire::WireError::HeaderCrc { skip: 1 });
    for _ in 0..5 {
        rig.feed(Input::CameraFault(&e));
    }
    let f = rig.vehicle.render(&rig.cfg, 9999);
    rig.feed(Input::Frame(f));
    rig.run(120.0);
    let r = rig.mission.report();
    assert!(r.ok, "{}", r.reason);
    assert_eq!(r.malformed_camera, 5);
    assert_eq!(r.stale_frames, 1);
}

#[test]
fn leaving_guided_stops_commanding() {
    let mut rig = airborne_at_a_view(Autopilot::Ardupilot, "[mission]\nviews = 10");
    rig.vehicle.mode = 6; // RTL, e.g. a geofence breach
    rig.run(2.0);
    let (ok, reason) = rig.mission.outcome().cloned().unwrap();
    assert!(!ok && reason.contains("left GUIDED"), "{reason}");
}

#[test]
fn corrupt_awaited_frame_is_requested_again_at_once() {
    let mut rig = Rig::frontier(config("[mission]\nviews = 3"), Autopilot::Ardupilot);
    rig.camera = false;
    rig.run_until(60.0, |r| r.mission.awaited_frame().is_some());
    let seq = rig.mission.awaited_frame().unwrap();
    let e = CameraError::Corrupt(hestia_wire::WireError::PayloadCrc { seq, skip: 100 });
    let outs = rig.mission.handle(Input::CameraFault(&e));
    assert!(
        outs.iter()
            .any(|o| matches!(o, Output::Capture { seq: s, .. } if *s != seq)),
        "no immediate new request: {outs:?}"
    );
    // A corrupt frame for another request changes nothing.
    let now_waiting = rig.mission.awaited_frame().unwrap();
    let other = CameraError::Corrupt(hestia_wire::WireError::PayloadCrc {
        seq: now_waiting + 50,
        skip: 100,
    });
    assert!(
        !rig.mission
            .handle(Input::CameraFault(&other))
            .iter()
            .any(|o| matches!(o, Output::Capture { .. }))
    );
    assert_eq!(rig.mission.report().malformed_camera, 2);
}
