//! What the flight controller reports, as state: which autopilot answers, the latest
//! position, attitude, gimbal pitch and landed state, and the pose histories that pose a
//! depth frame at its timestamp. It decides nothing; the session and the view cycle read
//! it.
//!
//! Only the flight controller's link carries telemetry ([`hestia_mavlink::mavparse::Via::carries_telemetry`]):
//! frames off the ground link are never believed, whatever ids they claim. From that link
//! only the pinned autopilot (its system and component) reports position, attitude,
//! state and acknowledgements; the gimbal may be another component of its system.
//! Autopilots not heard for [`AUTOPILOT_FORGOTTEN`] are forgotten, so one stray heartbeat
//! does not block every later start.

use std::time::Duration;

use hestia_core::{CameraPose, Vec3};

use crate::mount::{BodyAttitude, MountAttitude, Posed};
use hestia_mavlink::mavparse::Received;
use mavlink::dialects::ardupilotmega::{
    COMMAND_ACK_DATA, HEARTBEAT_DATA, MavAutopilot, MavLandedState, MavMessage, MavModeFlag,
    MavSeverity, TIMESYNC_DATA,
};

use crate::enu_ned::{self, LocalFrame};
use crate::gimbal::Pointing;
use crate::reference::Reference;
use crate::report::Autopilot;
use crate::streams::{LastHeard, Streams};
use crate::timeline::{Angle, Timeline};
use crate::timesync::TimeSync;

/// Frames may be stamped this far outside the pose history and still be posed.
const POSE_TOLERANCE_US: u64 = 200_000;
/// Samples kept per history (about 12 s at 20 Hz).
const HISTORY_LEN: usize = 256;
/// A position stamped this far before the last one means the flight controller rebooted.
const REBOOT_BACKSTEP_US: u64 = 1_000_000;
/// Distinct autopilots remembered (more than one is enough to refuse a start).
const AUTOPILOTS_KEPT: usize = 8;
/// An autopilot that has not sent a heartbeat for this long is no longer counted
/// (autopilots send one a second).
pub(crate) const AUTOPILOT_FORGOTTEN: Duration = Duration::from_secs(5);

/// The autopilot we talk to.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FlightController {
    pub autopilot: Autopilot,
    pub system: u8,
    pub component: u8,
    pub custom_mode: u32,
    pub armed: bool,
    pub last_heartbeat: Duration,
}

/// The latest position report.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Position {
    /// Our clock when it arrived.
    pub received: Duration,
    pub enu: Vec3,
    pub velocity: Vec3,
    /// The flight controller's clock (microseconds since boot).
    pub fc_us: u64,
}

/// What a message meant for the rest of the mission.
#[derive(Debug)]
pub(crate) enum Heard<'a> {
    /// Telemetry only (or nothing for us).
    Nothing,
    /// The first heartbeat of the flight controller we will talk to.
    FlightControllerFound,
    /// A later heartbeat of that flight controller.
    Heartbeat { custom_mode: u32 },
    /// A command acknowledgement from it.
    Ack(&'a COMMAND_ACK_DATA),
}

/// The flight controller's state as last reported.
#[derive(Debug)]
pub(crate) struct Telemetry {
    frame: LocalFrame,
    /// Only this system / component is a flight controller for us (0: any).
    target: (u8, u8),
    pub fc: Option<FlightController>,
    pub position: Option<Position>,
    pub yaw: Option<f32>,
    /// When ATTITUDE last came.
    attitude_at: Option<Duration>,
    /// The stream requests (carried between the idle service and the mission with the
    /// state they watch).
    streams: Streams,
    /// The gimbal protocol, negotiated (carried likewise).
    pub pointing: Pointing,
    /// Home, the EKF origin and the build: what LOCAL_POSITION_NED is relative to.
    reference: Reference,
    /// When the gimbal last reported, and its camera pitch.
    pub gimbal: Option<(Duration, f32)>,
    pub landed_state: Option<MavLandedState>,
    /// Every autopilot (system, component) heard lately, first first, with when.
    autopilots: Vec<(u8, u8, Duration)>,
    /// Telemetry that came over the ground link or from another sender than the pinned
    /// autopilot, and was not believed.
    pub ignored: IgnoredTelemetry,
    positions: Timeline<Vec3>,
    yaws: Timeline<Angle>,
    /// The body's roll and pitch (ATTITUDE), for a camera fixed to the body.
    rolls: Timeline<Angle>,
    body_pitches: Timeline<Angle>,
    pitches: Timeline<Angle>,
    /// A position stamped far before the last one, held until the next says whether the
    /// clock restarted (it continues from this one) or this one was stale (it does not).
    restart_candidate: Option<u64>,
    /// Flight-controller clock restarts (reboots) confirmed.
    reboots: u32,
    /// Positions dropped as stale (stamped far before the last, and not a restart).
    pub stale_positions: u64,
    /// The flight controller's clock against ours (TIMESYNC), for frames stamped in the
    /// companion's monotonic clock; reset with each reboot.
    pub timesync: TimeSync,
}

impl Telemetry {
    /// Telemetry in the scene frame `frame`, from the flight controller `target`.
    pub fn new(frame: LocalFrame, target_system: u8, target_component: u8) -> Self {
        Self {
            frame,
            target: (target_system, target_component),
            fc: None,
            position: None,
            yaw: None,
            attitude_at: None,
            streams: Streams::default(),
            pointing: Pointing::default(),
            reference: Reference::default(),
            gimbal: None,
            landed_state: None,
            autopilots: Vec::new(),
            ignored: IgnoredTelemetry::default(),
            positions: Timeline::new(HISTORY_LEN, POSE_TOLERANCE_US),
            yaws: Timeline::new(HISTORY_LEN, POSE_TOLERANCE_US),
            rolls: Timeline::new(HISTORY_LEN, POSE_TOLERANCE_US),
            body_pitches: Timeline::new(HISTORY_LEN, POSE_TOLERANCE_US),
            pitches: Timeline::new(HISTORY_LEN, POSE_TOLERANCE_US),
            restart_candidate: None,
            reboots: 0,
            stale_positions: 0,
            timesync: TimeSync::default(),
        }
    }

    /// Flight-controller reboots seen (its clock restarted), since this was made.
    pub fn reboots(&self) -> u32 {
        self.reboots
    }

    /// The autopilot, once found.
    pub fn autopilot(&self) -> Option<Autopilot> {
        self.fc.map(|f| f.autopilot)
    }

    /// Every autopilot (system, component) heard within [`AUTOPILOT_FORGOTTEN`] of the
    /// latest heartbeat, the one we talk to first.
    pub fn autopilots_heard(&self) -> impl Iterator<Item = (u8, u8)> + '_ {
        self.autopilots.iter().map(|&(s, c, _)| (s, c))
    }

    /// Whether a flight controller to talk to was configured (not "the first heard").
    pub fn target_configured(&self) -> bool {
        self.target.0 != 0
    }

    /// System and component to address (the autopilot's defaults before it is found).
    pub fn fc_ids(&self) -> (u8, u8) {
        self.fc.map_or((1, 1), |f| (f.system, f.component))
    }

    /// The requests due at `now`: the telemetry streams ([`crate::streams`]), the gimbal
    /// manager's information ([`crate::gimbal`]), home, the EKF origin and the build
    /// ([`crate::reference`]); none before a flight controller is heard.
    pub fn requests(&mut self, now: Duration) -> Vec<MavMessage> {
        let Some(fc) = self.fc else {
            return Vec::new();
        };
        let last = LastHeard {
            position: self.position.map(|p| p.received),
            attitude: self.attitude_at,
            gimbal: self.gimbal.map(|(t, _)| t),
        };
        let ids = (fc.system, fc.component);
        let mut out = self.streams.due(now, ids, fc.autopilot, last);
        out.extend(self.pointing.requests(now, ids));
        out.extend(self.reference.requests(now, ids));
        if let Some(ts1) = self.timesync.request(now) {
            out.push(MavMessage::TIMESYNC(TIMESYNC_DATA {
                tc1: 0,
                ts1,
                target_system: fc.system,
                target_component: fc.component,
            }));
        }
        out
    }

    /// The flight controller's clock (µs) at a frame's timestamp: as it is for a frame
    /// stamped in it, through TIMESYNC for one stamped in the companion's monotonic clock
    /// (`monotonic_origin`: that clock's reading when ours read zero). `None` before
    /// TIMESYNC has an estimate.
    pub fn frame_time_us(
        &self,
        timestamp_us: u64,
        clock: crate::camera_source::StampClock,
        monotonic_origin: Duration,
    ) -> Option<u64> {
        match clock {
            crate::camera_source::StampClock::Vehicle => Some(timestamp_us),
            crate::camera_source::StampClock::Monotonic => {
                let local = Duration::from_micros(timestamp_us).checked_sub(monotonic_origin)?;
                self.timesync.remote_us(local)
            }
        }
    }

    /// The messages that point the camera at `pitch` (scene convention) now, as `us`.
    pub fn point_camera(
        &mut self,
        pitch: f32,
        now: Duration,
        us: (u8, u8),
        fixed_pitch: Option<f32>,
    ) -> Vec<MavMessage> {
        let fc = self.fc_ids();
        self.pointing.point(pitch, now, us, fc, fixed_pitch)
    }

    /// How old the latest position is (`Duration::MAX` when there is none).
    pub fn position_age(&self, now: Duration) -> Duration {
        self.position
            .map_or(Duration::MAX, |p| now.saturating_sub(p.received))
    }

    /// The latest position and yaw, when both are known.
    pub fn here(&self) -> Option<(Vec3, f32)> {
        Some((self.position?.enu, self.yaw?))
    }

    /// Takes in one message.
    pub fn on_mavlink<'a>(&mut self, r: &'a Received, now: Duration) -> Heard<'a> {
        let sys = r.header.system_id as u8;
        let comp = r.header.component_id;
        if !r.via.carries_telemetry() {
            if is_telemetry(&r.message) {
                self.ignored.from_ground += 1;
            }
            return Heard::Nothing;
        }
        if let MavMessage::HEARTBEAT(hb) = &r.message {
            if let Some(fc) = self.fc {
                // A gimbal component's heartbeat: a gimbal is there.
                self.pointing
                    .observe(&r.message, (sys, comp), (fc.system, fc.component));
            }
            return self.on_heartbeat(hb, sys, comp, now);
        }
        let Some(fc) = self.fc else {
            return Heard::Nothing;
        };
        let from_fc = (sys, comp) == (fc.system, fc.component);
        let ids = (fc.system, fc.component);
        // A gimbal device (or its manager) is another component of the autopilot's system.
        let gimbal = self.pointing.observe(&r.message, (sys, comp), ids);
        if from_fc && self.reference.observe(&r.message, fc.autopilot) {
            return Heard::Nothing;
        }
        // A gimbal manager's answers to our gimbal commands come from where it runs.
        if let MavMessage::COMMAND_ACK(ack) = &r.message
            && sys == fc.system
            && crate::gimbal::is_gimbal_command(ack.command)
        {
            return Heard::Ack(ack);
        }
        if !from_fc && !gimbal {
            if is_telemetry(&r.message) {
                self.ignored.foreign += 1;
            }
            return Heard::Nothing;
        }
        match &r.message {
            MavMessage::LOCAL_POSITION_NED(p) => {
                let fc_us = u64::from(p.time_boot_ms) * 1000;
                // In the EKF origin's frame, whatever the autopilot reports it from.
                let ned = Vec3::new(p.x, p.y, p.z) + self.reference.offset();
                let vel = Vec3::new(p.vx, p.vy, p.vz);
                self.on_position(fc_us, ned, vel, now);
            }
            MavMessage::ATTITUDE(a) if a.yaw.is_finite() => {
                let yaw = enu_ned::yaw_ned_to_enu(a.yaw);
                let t = u64::from(a.time_boot_ms) * 1000;
                self.yaws.push(t, Angle(yaw));
                // Kept as reported: a frame posed from a roll or pitch that is not finite
                // is refused (`Mount::pose`), where the mount needs them.
                self.rolls.push(t, Angle(a.roll));
                self.body_pitches.push(t, Angle(a.pitch));
                self.yaw = Some(yaw);
                self.attitude_at = Some(now);
            }
            MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(g) => {
                if let Some(p) = enu_ned::quaternion_pitch(g.q) {
                    let pitch = enu_ned::gimbal_pitch_to_camera(p);
                    self.pitches
                        .push(u64::from(g.time_boot_ms) * 1000, Angle(pitch));
                    self.gimbal = Some((now, pitch));
                }
            }
            // Only the autopilot itself completes our commands (checked above); an ack
            // addressed to someone else is not an answer to us.
            MavMessage::COMMAND_ACK(ack) => return Heard::Ack(ack),
            MavMessage::STATUSTEXT(t) => {
                let text = t.text.to_str().unwrap_or("<non-UTF-8 text>");
                match t.severity {
                    MavSeverity::MAV_SEVERITY_EMERGENCY
                    | MavSeverity::MAV_SEVERITY_ALERT
                    | MavSeverity::MAV_SEVERITY_CRITICAL
                    | MavSeverity::MAV_SEVERITY_ERROR => log::error!("flight controller: {text}"),
                    MavSeverity::MAV_SEVERITY_WARNING => log::warn!("flight controller: {text}"),
                    _ => log::info!("flight controller: {text}"),
                }
            }
            MavMessage::EXTENDED_SYS_STATE(s) => self.landed_state = Some(s.landed_state),
            // An answer to our TIMESYNC (a request has tc1 = 0: the flight controller
            // syncing itself, which we do not answer).
            MavMessage::TIMESYNC(t) if t.tc1 != 0 => {
                self.timesync.on_answer(t.tc1, t.ts1, now);
            }
            _ => {}
        }
        Heard::Nothing
    }

    fn on_position(&mut self, fc_us: u64, ned: Vec3, vel: Vec3, now: Duration) {
        if let Some(last) = self.position
            && fc_us + REBOOT_BACKSTEP_US < last.fc_us
        {
            // One such sample may be a datagram delayed in the network: a restarted clock
            // is confirmed by the next sample continuing from it.
            match self.restart_candidate {
                Some(c) if fc_us >= c && fc_us - c <= REBOOT_BACKSTEP_US => {
                    log::warn!(
                        "flight controller clock restarted: it rebooted; pose history cleared"
                    );
                    self.restart_candidate = None;
                    self.reboots += 1;
                    self.timesync.reset();
                    self.positions.clear();
                    self.yaws.clear();
                    self.pitches.clear();
                }
                _ => {
                    self.restart_candidate = Some(fc_us);
                    self.stale_positions += 1;
                    return;
                }
            }
        } else {
            self.restart_candidate = None;
        }
        if !(ned.iter().all(|v| v.is_finite())) {
            return;
        }
        let enu = self.frame.ned_to_enu(&ned);
        self.positions.push(fc_us, enu);
        self.position = Some(Position {
            received: now,
            enu,
            velocity: LocalFrame::ned_vector_to_enu(&vel),
            fc_us,
        });
    }

    fn on_heartbeat(
        &mut self,
        hb: &HEARTBEAT_DATA,
        sys: u8,
        comp: u8,
        now: Duration,
    ) -> Heard<'static> {
        let autopilot = match hb.autopilot {
            MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => Autopilot::Ardupilot,
            MavAutopilot::MAV_AUTOPILOT_PX4 => Autopilot::Px4,
            // Ground stations, gimbals, other companions: not a flight controller.
            _ => return Heard::Nothing,
        };
        self.autopilots.retain(|&(s, c, t)| {
            (s, c) == (sys, comp) || now.saturating_sub(t) < AUTOPILOT_FORGOTTEN
        });
        let kept = self.autopilots.len();
        match self
            .autopilots
            .iter_mut()
            .find(|(s, c, _)| (*s, *c) == (sys, comp))
        {
            Some(a) => a.2 = now,
            None if kept < AUTOPILOTS_KEPT => self.autopilots.push((sys, comp, now)),
            None => {}
        }
        let (want_sys, want_comp) = self.target;
        if (want_sys != 0 && sys != want_sys) || (want_comp != 0 && comp != want_comp) {
            return Heard::Nothing;
        }
        let armed = hb
            .base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
        match &mut self.fc {
            None => {
                log::info!(
                    "flight controller found: {autopilot:?}, system {sys}, component {comp}"
                );
                self.reference.on_armed(armed);
                self.fc = Some(FlightController {
                    autopilot,
                    system: sys,
                    component: comp,
                    custom_mode: hb.custom_mode,
                    armed,
                    last_heartbeat: now,
                });
                Heard::FlightControllerFound
            }
            Some(fc) if fc.system == sys && fc.component == comp => {
                self.reference.on_armed(armed);
                fc.custom_mode = hb.custom_mode;
                fc.armed = armed;
                fc.last_heartbeat = now;
                Heard::Heartbeat {
                    custom_mode: hb.custom_mode,
                }
            }
            Some(_) => Heard::Nothing,
        }
    }

    /// The camera's pose at a frame's timestamp on `camera`'s mount: position and attitude
    /// interpolated from telemetry, the camera's pitch from the gimbal's reports, or a
    /// fixed mount's `fixed_pitch` when no gimbal reports. `None` without a measured pitch
    /// (a commanded one is not a pose) or with an attitude that is not finite.
    pub fn pose_at(&self, t_us: u64, camera: &crate::config::Camera) -> Option<Posed> {
        let position = self.positions.at(t_us)?;
        let att = BodyAttitude {
            roll: self.rolls.at(t_us)?.0,
            pitch: self.body_pitches.at(t_us)?.0,
            yaw_enu: self.yaws.at(t_us)?.0,
        };
        let pitch = match (self.pitches.latest(), camera.fixed_pitch) {
            (Some(_), _) if camera.mount.attitude == MountAttitude::Gimbal => {
                self.pitches.at(t_us)?.0
            }
            (_, Some(fixed)) => fixed,
            (_, None) => return None,
        };
        camera.mount.pose(position, &att, pitch)
    }

    /// Whether telemetry has not reached `t_us` yet (a frame newer than the newest
    /// position, yaw or gimbal sample: the link delays telemetry, not the camera's frames).
    pub fn behind(&self, t_us: u64) -> bool {
        self.positions.ends_before(t_us)
            || self.yaws.ends_before(t_us)
            || (self.pitches.latest().is_some() && self.pitches.ends_before(t_us))
    }

    /// The camera pose now, from the latest samples.
    pub fn current_pose(&self) -> Option<CameraPose> {
        let p = self.position?;
        let pitch = self.gimbal.map_or(0.0, |g| g.1);
        CameraPose::new(p.enu, self.yaw?, pitch).ok()
    }
}

/// Counted here, reported in the `HESTIA_RESULT` line: the report crate owns the type.
pub use hestia_report::IgnoredTelemetry;

/// Messages that would change what the companion believes about the vehicle.
fn is_telemetry(m: &MavMessage) -> bool {
    matches!(
        m,
        MavMessage::LOCAL_POSITION_NED(_)
            | MavMessage::ATTITUDE(_)
            | MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(_)
            | MavMessage::EXTENDED_SYS_STATE(_)
            | MavMessage::COMMAND_ACK(_)
    ) || matches!(m, MavMessage::HEARTBEAT(h) if matches!(
        h.autopilot,
        MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA | MavAutopilot::MAV_AUTOPILOT_PX4
    ))
}
