//! Pointing the camera: which gimbal protocol the vehicle speaks, found out from what it
//! says, and the messages that point the camera in it. The only place a pitch command is
//! built.
//!
//! Autopilots differ, and a command the vehicle does not take points nothing:
//! - gimbal manager v2 (PX4 1.15, later ArduPilot): it answers GIMBAL_MANAGER_INFORMATION
//!   (asked with `MAV_CMD_REQUEST_MESSAGE`) and takes `MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW`
//!   only from the station in primary control, so control is claimed first with
//!   `MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE` (PX4 1.15 denies the command otherwise, and
//!   ignores the GIMBAL_MANAGER_SET_PITCHYAW message altogether);
//! - no manager (ArduPilot 4.0): `MAV_CMD_DO_MOUNT_CONTROL` to the autopilot;
//! - no gimbal at all: a fixed mount (`camera.fixed_pitch_deg`), nothing to point.
//!
//! Evidence: GIMBAL_MANAGER_INFORMATION (the manager and the device it drives), the
//! gimbal-manager bit of AUTOPILOT_VERSION's capabilities (its information is then waited
//! for longer), heartbeats of gimbal components and GIMBAL_DEVICE_ATTITUDE_STATUS (a
//! gimbal is there). Every pitch command is a `COMMAND_LONG` whose answer is checked: a
//! refusal is noted once per command, a refused claim once, and a pitch command denied
//! after a claim was granted means control was lost: it is claimed again.

// MAV_CMD_DO_MOUNT_CONTROL (and its mount modes) are deprecated in the MAVLink spec, and
// still what ArduPilot before its gimbal manager takes.
#![allow(deprecated)]

use std::time::Duration;

use hestia_mavlink::ground::command_long;
use mavlink::dialects::ardupilotmega::{
    COMMAND_ACK_DATA, GimbalManagerFlags, MavCmd, MavMessage, MavMountMode, MavResult, MavType,
};

use crate::enu_ned;

/// How often GIMBAL_MANAGER_INFORMATION is asked for while it has not come.
const ASK_EVERY: Duration = Duration::from_secs(1);
/// Requests after which a vehicle that did not answer is taken to have no manager
/// (ArduPilot 4.0 answers `MAV_RESULT_FAILED`: "No ap_message for mavlink id (280)").
const INFO_REQUESTS: u32 = 3;
/// The same when AUTOPILOT_VERSION says a manager is there (it may start late).
const INFO_REQUESTS_ANNOUNCED: u32 = 10;
/// A refused claim is tried again this often (another station may let go).
const RECLAIM_EVERY: Duration = Duration::from_secs(5);
/// `MAV_PROTOCOL_CAPABILITY_COMPONENT_IMPLEMENTS_GIMBAL_MANAGER` (newer than this
/// dialect's enum; the capabilities' bits are kept as sent).
const CAP_GIMBAL_MANAGER: u64 = 1 << 19;
/// The MAVLink message id asked for.
const GIMBAL_MANAGER_INFORMATION: f32 = 280.0;

/// How the camera is pointed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Protocol {
    /// Not found out yet: nothing is sent.
    Unknown,
    /// Gimbal manager v2 at `manager` (system, component), driving gimbal device `device`.
    ManagerV2 { manager: (u8, u8), device: u8 },
    /// No manager: `MAV_CMD_DO_MOUNT_CONTROL` to the autopilot.
    MountControl,
    /// No gimbal: the camera's fixed mount; nothing is sent.
    Fixed,
}

/// Primary control of a gimbal manager, as far as we know.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Claim {
    /// Not asked for (or lost).
    None,
    /// `DO_GIMBAL_MANAGER_CONFIGURE` sent at this time, unanswered.
    Asked(Duration),
    /// Granted.
    Held,
    /// Refused at this time.
    Refused(Duration),
}

/// The gimbal protocol negotiation and its answers (carried in `Telemetry` from the
/// idle service to the mission and back, like the stream requests).
#[derive(Debug, Clone)]
pub struct Pointing {
    /// When the autopilot was first heard (the negotiation's clock).
    since: Option<Duration>,
    manager: Option<((u8, u8), u8)>,
    /// AUTOPILOT_VERSION says the autopilot implements a gimbal manager.
    announced: bool,
    /// A gimbal component's heartbeat or attitude was heard.
    device_heard: bool,
    info_requests: u32,
    last_request: Option<Duration>,
    claim: Claim,
    /// Who claimed it (our system and component).
    us: Option<(u8, u8)>,
    /// Commands whose refusal was noted (each once).
    noted: Vec<MavCmd>,
    decided: Option<Protocol>,
}

impl Default for Pointing {
    fn default() -> Self {
        Self {
            since: None,
            manager: None,
            announced: false,
            device_heard: false,
            info_requests: 0,
            last_request: None,
            claim: Claim::None,
            us: None,
            noted: Vec::new(),
            decided: None,
        }
    }
}

impl Pointing {
    /// Takes in a message from the autopilot's system (`sys`, `comp` sent it; `fc` is the
    /// autopilot). Whether it was one of the gimbal's.
    pub fn observe(&mut self, m: &MavMessage, (sys, comp): (u8, u8), fc: (u8, u8)) -> bool {
        if sys != fc.0 {
            return false;
        }
        match m {
            MavMessage::HEARTBEAT(h) if h.mavtype == MavType::MAV_TYPE_GIMBAL => {
                self.device_heard = true;
            }
            MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(_) => self.device_heard = true,
            MavMessage::GIMBAL_MANAGER_INFORMATION(i) => {
                if self.manager.is_none() {
                    log::info!(
                        "gimbal manager v2 at system {sys}, component {comp} (device {})",
                        i.gimbal_device_id
                    );
                }
                self.manager = Some(((sys, comp), i.gimbal_device_id));
            }
            MavMessage::GIMBAL_MANAGER_STATUS(s) if self.claim == Claim::Held => {
                // Someone else took primary control: ours is gone, claimed again when
                // the camera is next pointed.
                let primary = (s.primary_control_sysid, s.primary_control_compid);
                let from_manager = self.manager.is_some_and(|(m, _)| m == (sys, comp));
                if from_manager && primary.0 != 0 && Some(primary) != self.us {
                    self.claim = Claim::None;
                    log::warn!(
                        "gimbal control taken by {}/{}: claiming it again",
                        s.primary_control_sysid,
                        s.primary_control_compid
                    );
                }
            }
            MavMessage::AUTOPILOT_VERSION(v) if (sys, comp) == fc => {
                self.announced = v.capabilities.bits() & CAP_GIMBAL_MANAGER != 0;
            }
            _ => return false,
        }
        true
    }

    /// What is due at `now` to the autopilot `fc`: the requests for GIMBAL_MANAGER_INFORMATION
    /// while no manager is known, up to their limit (AUTOPILOT_VERSION is asked for by
    /// [`crate::reference`]). Fire and forget: the answer is the message itself.
    pub fn requests(&mut self, now: Duration, fc: (u8, u8)) -> Vec<MavMessage> {
        self.since.get_or_insert(now);
        let limit = self.info_limit();
        if self.manager.is_some()
            || self.info_requests >= limit
            || self
                .last_request
                .is_some_and(|t| now.saturating_sub(t) < ASK_EVERY)
        {
            return Vec::new();
        }
        self.info_requests += 1;
        self.last_request = Some(now);
        vec![request_message(GIMBAL_MANAGER_INFORMATION, fc)]
    }

    fn info_limit(&self) -> u32 {
        if self.announced {
            INFO_REQUESTS_ANNOUNCED
        } else {
            INFO_REQUESTS
        }
    }

    /// The protocol at `now`, given the configured fixed mount's pitch: a manager once
    /// one answered; otherwise, once it had its chances (the requests made and a second
    /// for the last answer, or the same time heard when nothing is asked), mount control
    /// where a gimbal was heard or no fixed mount is configured, else the fixed mount.
    pub fn protocol(&mut self, now: Duration, fixed_pitch: Option<f32>) -> Protocol {
        if let Some((manager, device)) = self.manager {
            return self.decide(Protocol::ManagerV2 { manager, device });
        }
        // Without requests (`mavlink.request_streams = false`) the clock starts here.
        let since = *self.since.get_or_insert(now);
        let waited = ASK_EVERY * (self.info_limit() + 1);
        let asked_out = self.info_requests >= self.info_limit()
            && self
                .last_request
                .is_some_and(|t| now.saturating_sub(t) >= ASK_EVERY);
        if !(asked_out || now.saturating_sub(since) >= waited) {
            return Protocol::Unknown;
        }
        if self.device_heard || fixed_pitch.is_none() {
            self.decide(Protocol::MountControl)
        } else {
            self.decide(Protocol::Fixed)
        }
    }

    fn decide(&mut self, p: Protocol) -> Protocol {
        if self.decided != Some(p) {
            self.decided = Some(p);
            match p {
                Protocol::ManagerV2 { .. } => log::info!(
                    "gimbal: manager v2 (control claimed with DO_GIMBAL_MANAGER_CONFIGURE, pointed with DO_GIMBAL_MANAGER_PITCHYAW)"
                ),
                Protocol::MountControl => {
                    log::info!("gimbal: no gimbal manager answered: pointed with DO_MOUNT_CONTROL")
                }
                Protocol::Fixed => log::info!(
                    "gimbal: none heard and no manager: the camera's fixed mount, not pointed"
                ),
                Protocol::Unknown => {}
            }
        }
        p
    }

    /// The messages that point the camera at `pitch` (scene convention, positive down),
    /// yaw following the vehicle, as the station `us` to the autopilot `fc`.
    pub fn point(
        &mut self,
        pitch: f32,
        now: Duration,
        us: (u8, u8),
        fc: (u8, u8),
        fixed_pitch: Option<f32>,
    ) -> Vec<MavMessage> {
        let up_deg = enu_ned::camera_pitch_to_gimbal(pitch).to_degrees();
        match self.protocol(now, fixed_pitch) {
            Protocol::Unknown | Protocol::Fixed => Vec::new(),
            Protocol::MountControl => {
                let mode = MavMountMode::MAV_MOUNT_MODE_MAVLINK_TARGETING as u32 as f32;
                vec![command_long(
                    MavCmd::MAV_CMD_DO_MOUNT_CONTROL,
                    [up_deg, 0.0, 0.0, 0.0, 0.0, 0.0, mode],
                    fc,
                    0,
                )]
            }
            Protocol::ManagerV2 { manager, device } => {
                let mut out = Vec::new();
                let claim_due = match self.claim {
                    Claim::None => true,
                    Claim::Asked(t) | Claim::Refused(t) => now.saturating_sub(t) >= RECLAIM_EVERY,
                    Claim::Held => false,
                };
                if claim_due {
                    self.claim = Claim::Asked(now);
                    self.us = Some(us);
                    // Primary control: us; secondary left as it is; every device.
                    let (s, c) = (f32::from(us.0), f32::from(us.1));
                    out.push(command_long(
                        MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
                        [s, c, -1.0, -1.0, 0.0, 0.0, f32::from(device)],
                        manager,
                        0,
                    ));
                }
                let flags =
                    GimbalManagerFlags::GIMBAL_MANAGER_FLAGS_YAW_IN_VEHICLE_FRAME.bits() as f32;
                // Yaw 0 in the vehicle frame: the camera looks where the vehicle heads;
                // rates NaN: not used.
                out.push(command_long(
                    MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
                    [
                        up_deg,
                        0.0,
                        f32::NAN,
                        f32::NAN,
                        flags,
                        0.0,
                        f32::from(device),
                    ],
                    manager,
                    0,
                ));
                out
            }
        }
    }

    /// An answer addressed to us. Whether it answered a gimbal command (then it is
    /// handled here, and not a mission command's).
    pub fn on_ack(&mut self, ack: &COMMAND_ACK_DATA, now: Duration) -> bool {
        if !is_gimbal_command(ack.command) {
            return false;
        }
        let accepted = ack.result == MavResult::MAV_RESULT_ACCEPTED;
        match ack.command {
            MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE => {
                if accepted {
                    if self.claim != Claim::Held {
                        log::info!("gimbal control claimed");
                    }
                    self.claim = Claim::Held;
                } else {
                    self.claim = Claim::Refused(now);
                    self.note(
                        ack,
                        "claiming gimbal control: pitch commands may be ignored",
                    );
                }
            }
            MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW | MavCmd::MAV_CMD_DO_MOUNT_CONTROL => {
                if ack.result == MavResult::MAV_RESULT_DENIED && self.claim == Claim::Held {
                    // Denied though we held control: it was lost (another station, a
                    // reboot). Claimed again with the next pitch; said once.
                    self.claim = Claim::None;
                    self.note(ack, "gimbal control lost: claiming it again");
                } else if !accepted && ack.result != MavResult::MAV_RESULT_IN_PROGRESS {
                    self.note(ack, "the camera is not pointed");
                }
            }
            _ => {}
        }
        true
    }

    /// Logs a refusal of `ack.command` once.
    fn note(&mut self, ack: &COMMAND_ACK_DATA, what: &str) {
        if !self.noted.contains(&ack.command) {
            self.noted.push(ack.command);
            log::warn!("{:?} refused ({:?}): {what}", ack.command, ack.result);
        }
    }

    /// Whether control of a gimbal manager is held.
    pub fn claimed(&self) -> bool {
        self.claim == Claim::Held
    }
}

/// Whether `cmd` is one of the commands that point the camera or claim its gimbal.
pub fn is_gimbal_command(cmd: MavCmd) -> bool {
    matches!(
        cmd,
        MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE
            | MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW
            | MavCmd::MAV_CMD_DO_MOUNT_CONTROL
    )
}

/// `MAV_CMD_REQUEST_MESSAGE` for message `id` from `to`.
pub(crate) fn request_message(id: f32, to: (u8, u8)) -> MavMessage {
    command_long(
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [id, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        to,
        0,
    )
}

#[cfg(test)]
mod tests;
