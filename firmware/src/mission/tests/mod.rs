//! Mission tests: a simulated flight controller and depth camera in the same process,
//! driven by a manual clock (no sleeping, no sockets). The rig is here; the tests sit one
//! file per concern (flight, failsafes, planning, camera).

use super::*;
use crate::clock::ManualClock;
use crate::config::Config;
use crate::enu_ned::{self, LocalFrame};
use crate::messages::SETPOINT_TYPE_MASK;
use crate::modes::{ARDUPILOT_GUIDED, PX4_OFFBOARD_MAIN};
use crate::planners::PlannerName;
use crate::report::Autopilot;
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

pub(crate) fn config(extra: &str) -> Config {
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
pub(crate) struct Vehicle {
    pub autopilot: Autopilot,
    pub ned: Vec3,
    pub yaw: f32,
    pub gimbal_pitch: f32,
    pub armed: bool,
    pub mode: u32,
    pub time_us: u64,
    pub ack: bool,
    held_acks: Vec<COMMAND_ACK_DATA>,
    /// Lose the first takeoff's ACK (the takeoff itself happens).
    lose_takeoff_ack: bool,
    /// Every DO_SET_MODE's ACK is lost (the mode is still set).
    lose_mode_acks: bool,
    hold_acks: bool,
    pub commands: Vec<(f64, COMMAND_LONG_DATA)>,
    pub setpoints: Vec<(f64, SET_POSITION_TARGET_LOCAL_NED_DATA, Vec3)>,
    pub heartbeat: bool,
    pub position: bool,
}

pub(crate) fn rx(message: MavMessage) -> Received {
    Received {
        header: MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        },
        message,
        version: MavlinkVersion::V2,
        via: hestia_mavlink::mavparse::Via::FlightController,
        from: None,
    }
}

impl Vehicle {
    pub fn new(autopilot: Autopilot) -> Self {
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
            lose_takeoff_ack: false,
            lose_mode_acks: false,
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

    // DO_MOUNT_CONTROL: deprecated in the spec, what this rig's autopilot takes.
    #[allow(deprecated)]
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
                    let mut result = MavResult::MAV_RESULT_ACCEPTED;
                    match c.command {
                        // As ArduPilot: no takeoff for a vehicle in the air.
                        MavCmd::MAV_CMD_NAV_TAKEOFF if self.ned.z < -0.5 => {
                            result = MavResult::MAV_RESULT_FAILED
                        }
                        MavCmd::MAV_CMD_DO_SET_MODE => {
                            self.mode = (c.param2 as u32)
                                << if self.autopilot == Autopilot::Px4 {
                                    16
                                } else {
                                    0
                                }
                        }
                        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => self.armed = c.param1 == 1.0,
                        // No gimbal manager answers here: DO_MOUNT_CONTROL points it.
                        MavCmd::MAV_CMD_DO_MOUNT_CONTROL => {
                            self.gimbal_pitch = c.param1.to_radians()
                        }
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
                        result,
                        ..Default::default()
                    };
                    if c.command == MavCmd::MAV_CMD_NAV_TAKEOFF && self.lose_takeoff_ack {
                        self.lose_takeoff_ack = false;
                    } else if c.command == MavCmd::MAV_CMD_DO_SET_MODE && self.lose_mode_acks {
                        // lost on the way back
                    } else if self.hold_acks {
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
                Output::Send(_)
                | Output::Reply(..)
                | Output::Announce(_)
                | Output::Model(_)
                | Output::Record(_) => {}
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
                q: enu_ned::pitch_quaternion(self.gimbal_pitch),
                ..Default::default()
            },
        )));
        v
    }

    /// Depth of a flat ground and a 2 x 2 x 3 m block at the scene centre, from the true pose.
    fn render(&self, cfg: &Config, seq: u32) -> DepthFrame {
        let frame = LocalFrame::new(cfg.scene.origin_ned);
        let pose = CameraPose::new(
            frame.ned_to_enu(&self.ned),
            enu_ned::yaw_ned_to_enu(self.yaw),
            enu_ned::gimbal_pitch_to_camera(self.gimbal_pitch),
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
                depth.push(if t.is_finite() { t } else { f32::MAX });
            }
        }
        let n = depth.len();
        DepthFrame {
            seq,
            timestamp_us: self.time_us,
            clock: crate::camera_source::StampClock::Vehicle,
            width: k.width,
            height: k.height,
            depth,
            gray: vec![128; n],
        }
    }
}

/// What the rig drives: a mission, or the service around one.
pub(crate) trait Subject {
    fn handle(&mut self, input: Input<'_>) -> Vec<Output>;
    /// Over: the rig stops stepping.
    fn over(&self) -> bool;
    /// What a failed wait prints: how the subject stands.
    fn status(&self) -> String;
}

impl Subject for Mission<ManualClock> {
    fn handle(&mut self, input: Input<'_>) -> Vec<Output> {
        Mission::handle(self, input)
    }
    fn over(&self) -> bool {
        self.outcome().is_some()
    }
    fn status(&self) -> String {
        format!("{:?}", self.report())
    }
}

pub(crate) struct Rig<S: Subject = Mission<ManualClock>> {
    pub clock: ManualClock,
    pub subject: S,
    pub vehicle: Vehicle,
    pub cfg: Config,
    pub t: f64,
    pub sent: Vec<(f64, MavMessage)>,
    pub camera: bool,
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
        Rig::with(cfg, clock, mission, autopilot)
    }

    fn frontier(cfg: Config, autopilot: Autopilot) -> Self {
        Self::new(
            cfg,
            autopilot,
            Box::new(crate::planners::frontier(1)),
            "frontier",
        )
    }
}

impl<S: Subject> Rig<S> {
    /// A rig around `subject`, whose clock is `clock`.
    pub fn with(cfg: Config, clock: ManualClock, subject: S, autopilot: Autopilot) -> Self {
        Self {
            clock,
            subject,
            vehicle: Vehicle::new(autopilot),
            cfg,
            t: 0.0,
            sent: Vec::new(),
            camera: true,
        }
    }

    pub fn feed(&mut self, input: Input<'_>) {
        let outs = self.subject.handle(input);
        self.deliver(outs);
    }

    pub fn deliver(&mut self, outs: Vec<Output>) {
        for o in &outs {
            if let Output::Send(m) | Output::Reply(_, m) | Output::Announce(m) = o {
                self.sent.push((self.t, m.clone()));
            }
        }
        let (replies, captures) = self.vehicle.take(&outs, self.t);
        for r in replies {
            let o = self.subject.handle(Input::Mavlink(&r));
            self.deliver(o);
        }
        if self.camera {
            for seq in captures {
                let f = self.vehicle.render(&self.cfg, seq);
                let o = self.subject.handle(Input::DepthFrame(f));
                self.deliver(o);
            }
        }
    }

    /// Runs for `secs` of simulated time or until the mission ends.
    pub fn run(&mut self, secs: f64) {
        let end = self.t + secs;
        while self.t < end && !self.subject.over() {
            self.step();
        }
    }

    pub fn step(&mut self) {
        self.clock.advance_secs(STEP);
        self.t += STEP;
        self.vehicle.time_us += (STEP * 1e6) as u64;
        for r in self.vehicle.telemetry() {
            self.feed(Input::Mavlink(&r));
        }
        self.feed(Input::Tick);
    }

    pub fn run_until(&mut self, secs: f64, pred: impl Fn(&Self) -> bool) {
        let end = self.t + secs;
        while self.t < end && !self.subject.over() && !pred(self) {
            self.step();
        }
        assert!(
            pred(self),
            "condition not reached by t = {:.2}: {}",
            self.t,
            self.subject.status()
        );
    }

    pub fn commands(&self) -> Vec<MavCmd> {
        self.vehicle
            .commands
            .iter()
            .map(|(_, c)| c.command)
            .collect()
    }

    /// The commands that fly or switch the vehicle: all but the requests for messages.
    pub fn flight_commands(&self) -> Vec<MavCmd> {
        self.commands()
            .into_iter()
            // Asking for messages (streams, home, the gimbal manager) commands no flight.
            .filter(|&c| {
                !matches!(
                    c,
                    MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL | MavCmd::MAV_CMD_REQUEST_MESSAGE
                )
            })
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

fn airborne_at_a_view(autopilot: Autopilot, extra: &str) -> Rig {
    let mut rig = Rig::frontier(config(extra), autopilot);
    rig.run_until(60.0, |r| {
        r.subject.flying_to_view() && r.subject.report().views_taken >= 1
    });
    rig
}

mod camera;
mod failsafes;
mod flight;
mod planning;
