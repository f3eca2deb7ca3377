//! The mission: a pure, clock-driven state machine. It takes inputs (MAVLink frames,
//! depth frames, camera faults, ticks, a shutdown request) and returns outputs (MAVLink
//! messages to send, capture requests). It owns no socket and never sleeps; every
//! timeout reads the injected [`Clock`], so tests drive it with a manual clock.
//!
//! Flow: wait for the flight controller (ArduPilot or PX4, told apart by its heartbeat)
//! and a position; set up (stream requests; ArduPilot: GUIDED, arm, takeoff; PX4:
//! setpoints first, OFFBOARD, arm); climb; then per view: fly (setpoints through the
//! guard), settle, capture, fuse at the pose interpolated at the frame's timestamp, plan;
//! stop at the view budget or the coverage estimate; return (or land) and confirm landing.
//!
//! Failsafes: heartbeat lost -> stop commanding; stale position -> hold; planner error or
//! over budget -> `frontier`, then hold and retry; the autopilot leaving our mode -> stop
//! commanding; shutdown -> finish the command in flight, leave the vehicle holding.

use std::collections::VecDeque;
use std::time::Duration;

use hestia_core::fusion::DepthImage;
use hestia_core::planner::{Frontier, ImageView, PlanContext, Planner, Viewpoint};
use hestia_core::wire::WireError;
use hestia_core::{CameraPose, DEFAULT_G, Vec3, VoxelGrid, VoxelState};
use mavlink::dialects::ardupilotmega::{
    GIMBAL_MANAGER_SET_PITCHYAW_DATA, GimbalManagerFlags, HEARTBEAT_DATA, MavAutopilot, MavCmd,
    MavFrame, MavLandedState, MavMessage, MavModeFlag, MavSeverity, MavState, MavType,
    PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use serde::Serialize;

use crate::camera::{CameraError, Frame};
use crate::clock::Clock;
use crate::command::{CommandOutcome, CommandPoll, CommandSpec, Commander};
use crate::config::{Config, Finish, PlannerName};
use crate::frames::{self, LocalFrame};
use crate::history::{Angle, History};
use crate::mavparse::{MalformedCounts, Received};
use crate::safety::{GuardStats, SafeSetpoint, SetpointGuard};

/// Grid resolution flown onboard (the paper's, and the default model's).
pub const G: usize = DEFAULT_G;

/// ArduCopter's GUIDED custom mode.
pub const ARDUPILOT_GUIDED: u32 = 4;
/// PX4's OFFBOARD main mode (custom mode = main << 16).
pub const PX4_OFFBOARD_MAIN: u32 = 6;
/// PX4's AUTO main mode and LOITER sub mode (hold).
const PX4_AUTO_MAIN: u32 = 4;
const PX4_LOITER_SUB: u32 = 3;
/// Position and yaw used; velocity, acceleration and yaw rate ignored.
pub const SETPOINT_TYPE_MASK: u16 = 8 | 16 | 32 | 64 | 128 | 256 | 2048;
/// How long PX4 gets setpoints before the OFFBOARD switch.
const PX4_PRESTREAM: Duration = Duration::from_secs(1);
/// Gimbal pitch commands are repeated at this interval while flying to a view.
const GIMBAL_INTERVAL: Duration = Duration::from_millis(500);
/// Frames may be stamped this far outside the pose history and still be posed.
const POSE_TOLERANCE_US: u64 = 200_000;
/// Samples kept per history (about 12 s at 20 Hz).
const HISTORY_LEN: usize = 256;
/// Climb counts as done this close to the takeoff height.
const CLIMB_TOLERANCE_M: f32 = 0.5;
/// Landed: this close to the launch height, this slow, for this long.
const LANDED_HEIGHT_M: f32 = 0.3;
const LANDED_SPEED_M_S: f32 = 0.3;
const LANDED_HOLD: Duration = Duration::from_secs(2);

/// Which autopilot flies the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Autopilot {
    /// ArduPilot (ArduCopter).
    Ardupilot,
    /// PX4.
    Px4,
}

/// One input.
#[derive(Debug)]
pub enum Input<'a> {
    /// A well-formed MAVLink frame.
    Mavlink(&'a Received),
    /// A depth frame from the camera.
    Frame(Frame),
    /// The camera reported a fault (corrupt data, a dropped connection).
    CameraFault(&'a CameraError),
    /// Time passed.
    Tick,
    /// SIGINT / SIGTERM.
    Shutdown,
}

/// One output.
// Messages are moved once, straight to the socket: boxing them buys nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// Send this message to the flight controller.
    Send(MavMessage),
    /// Ask the camera for a frame.
    Capture {
        /// Request sequence number (the frame echoes it).
        seq: u32,
        /// The flight controller's clock now (microseconds).
        fc_time_us: u64,
    },
}

/// The machine-readable summary (`HESTIA_RESULT {json}`).
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Mission completed and the vehicle landed.
    pub ok: bool,
    /// Why the mission ended.
    pub reason: String,
    /// The autopilot recognised.
    pub autopilot: Option<Autopilot>,
    /// The planner that flew (after any start-up fallback).
    pub planner: String,
    /// Views captured and fused.
    pub views_taken: usize,
    /// The view budget.
    pub view_budget: usize,
    /// Times a plan fell back (planner error or over budget).
    pub fallbacks: u64,
    /// Views on which the planner's repeated-view guard refused its first choice.
    pub guarded: u64,
    /// Rounds in which every planner failed and the vehicle held.
    pub holds: u64,
    /// Onboard coverage estimate: share of the grid's voxels observed.
    pub coverage_estimate: f32,
    /// Captures taken before the vehicle settled (fly timeout).
    pub unsettled_captures: u64,
    /// Malformed MAVLink input by kind (filled in by the program around the mission).
    pub malformed_mavlink: MalformedCounts,
    /// Corrupt camera data and camera connection faults.
    pub malformed_camera: u64,
    /// Frames whose timestamp fell outside the pose history.
    pub unposed_frames: u64,
    /// Frames the fusion refused (size mismatch).
    pub refused_frames: u64,
    /// Frames answering an older request.
    pub stale_frames: u64,
    /// Setpoints sent.
    pub setpoints_sent: u64,
    /// What the guard changed.
    pub guard: GuardStats,
    /// Commands that failed after their retries.
    pub commands_failed: u64,
    /// Command resends.
    pub command_resends: u64,
    /// Landing confirmed.
    pub landed: bool,
    /// Mission time, seconds.
    pub duration_s: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum SetupStep {
    /// `MAV_CMD_SET_MESSAGE_INTERVAL` for a message id at an interval (us); best effort.
    Stream(u32, f32),
    /// PX4: stream setpoints for a while before OFFBOARD.
    Prestream,
    SetMode,
    Arm,
    Takeoff,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Connecting,
    Setup {
        step: usize,
        since: Duration,
    },
    Climb {
        since: Duration,
    },
    Fly {
        since: Duration,
    },
    Capture {
        seq: u32,
        sent_at: Duration,
        attempts: u32,
    },
    Hold {
        until: Duration,
    },
    Finishing {
        command: MavCmd,
    },
    Landing {
        since: Duration,
        still_since: Option<Duration>,
    },
    Stopping {
        stage: u8,
    },
    Done,
}

#[derive(Debug, Clone, Copy)]
struct FlightController {
    autopilot: Autopilot,
    system: u8,
    component: u8,
    custom_mode: u32,
    armed: bool,
    last_heartbeat: Duration,
}

#[derive(Debug, Clone, Copy)]
struct Position {
    received: Duration,
    enu: Vec3,
    velocity: Vec3,
    fc_us: u64,
}

#[derive(Debug, Clone, Copy)]
struct Goal {
    position: Vec3,
    yaw: f32,
    pitch: f32,
}

/// The mission state machine.
pub struct Mission<C: Clock> {
    cfg: Config,
    clock: C,
    frame: LocalFrame,
    guard: SetpointGuard,
    commander: Commander,
    planner: Box<dyn Planner<G> + Send>,
    planner_name: String,
    fallback: Frontier<G>,
    grid: Box<VoxelGrid<G>>,
    positions: History<Vec3>,
    yaws: History<Angle>,
    pitches: History<Angle>,
    fc: Option<FlightController>,
    position: Option<Position>,
    yaw: Option<f32>,
    gimbal: Option<(Duration, f32)>,
    landed_state: Option<MavLandedState>,
    launch: Option<Vec3>,
    phase: Phase,
    setup: Vec<SetupStep>,
    streaming: bool,
    airborne: bool,
    mode_confirmed: bool,
    holding_since: Option<Duration>,
    target: Option<(Vec3, f32)>,
    goal: Option<Goal>,
    pending_views: VecDeque<Viewpoint>,
    last_pose: Option<CameraPose>,
    image: Vec<f32>,
    image_size: (usize, usize),
    next_seq: u32,
    last_heartbeat_sent: Option<Duration>,
    last_setpoint_sent: Option<Duration>,
    last_gimbal_sent: Option<Duration>,
    plan_failures_in_row: u32,
    mission_end: Option<(bool, String)>,
    outcome: Option<(bool, String)>,
    started: Duration,
    warned_no_gimbal: bool,
    mode_accepted: bool,
    stop_hold: bool,
    deferred: Vec<Output>,
    report: Report,
}

impl<C: Clock> std::fmt::Debug for Mission<C> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mission")
            .field("phase", &self.phase)
            .field("views_taken", &self.report.views_taken)
            .finish_non_exhaustive()
    }
}

fn angle_error(a: f32, b: f32) -> f32 {
    hestia_core::camera::wrap_angle(a - b).abs()
}

impl<C: Clock> Mission<C> {
    /// A mission flying `planner` (named `planner_name`) under `cfg`.
    pub fn new(
        cfg: Config,
        clock: C,
        planner: Box<dyn Planner<G> + Send>,
        planner_name: &str,
    ) -> Self {
        let started = clock.now();
        let guard = SetpointGuard::new(cfg.safe_box(), cfg.safety.max_step_m)
            .expect("validated config gives a valid guard");
        let t = &cfg.timeouts;
        let commander = Commander::new(Duration::from_secs_f64(t.command_ack_s), t.command_retries);
        let mut planner = planner;
        planner.reset(cfg.mission.seed);
        let report = Report {
            ok: false,
            reason: "running".into(),
            autopilot: None,
            planner: planner_name.into(),
            views_taken: 0,
            view_budget: cfg.mission.views,
            fallbacks: 0,
            guarded: 0,
            holds: 0,
            coverage_estimate: 0.0,
            unsettled_captures: 0,
            malformed_mavlink: MalformedCounts::default(),
            malformed_camera: 0,
            unposed_frames: 0,
            refused_frames: 0,
            stale_frames: 0,
            setpoints_sent: 0,
            guard: GuardStats::default(),
            commands_failed: 0,
            command_resends: 0,
            landed: false,
            duration_s: 0.0,
        };
        Self {
            frame: LocalFrame::new(Vec3::from(cfg.scene.origin_ned)),
            grid: Box::new(VoxelGrid::new(cfg.scene_box())),
            fallback: crate::planners::frontier(cfg.mission.seed ^ 0x5eed),
            pending_views: VecDeque::new(),
            cfg,
            clock,
            guard,
            commander,
            planner,
            planner_name: planner_name.into(),
            positions: History::new(HISTORY_LEN, POSE_TOLERANCE_US),
            yaws: History::new(HISTORY_LEN, POSE_TOLERANCE_US),
            pitches: History::new(HISTORY_LEN, POSE_TOLERANCE_US),
            fc: None,
            position: None,
            yaw: None,
            gimbal: None,
            landed_state: None,
            launch: None,
            phase: Phase::Connecting,
            setup: Vec::new(),
            streaming: false,
            airborne: false,
            mode_confirmed: false,
            holding_since: None,
            target: None,
            goal: None,
            last_pose: None,
            image: Vec::new(),
            image_size: (0, 0),
            next_seq: 1,
            last_heartbeat_sent: None,
            last_setpoint_sent: None,
            last_gimbal_sent: None,
            plan_failures_in_row: 0,
            mission_end: None,
            outcome: None,
            started,
            warned_no_gimbal: false,
            mode_accepted: false,
            stop_hold: false,
            deferred: Vec::new(),
            report,
        }
    }

    /// `Some((ok, reason))` once the mission is over: the program may exit.
    pub fn outcome(&self) -> Option<&(bool, String)> {
        self.outcome.as_ref()
    }

    /// The summary so far.
    pub fn report(&self) -> Report {
        let mut r = self.report.clone();
        if let Some((ok, reason)) = &self.outcome {
            r.ok = *ok;
            r.reason = reason.clone();
        }
        r.guard = self.guard.stats();
        r.commands_failed = self.commander.failures;
        r.command_resends = self.commander.resends;
        r.coverage_estimate = self.coverage_estimate();
        r.duration_s = self.clock.now().saturating_sub(self.started).as_secs_f64();
        r
    }

    /// The fused grid.
    pub fn grid(&self) -> &VoxelGrid<G> {
        &self.grid
    }

    /// Whether setpoints are being streamed.
    pub fn streaming(&self) -> bool {
        self.streaming
    }

    /// Whether the mission is holding the vehicle because its position is stale.
    pub fn holding(&self) -> bool {
        self.holding_since.is_some()
    }

    /// Share of the grid's voxels observed: the onboard coverage estimate (no ground
    /// truth onboard; it rises with every view and is 1 only when nothing is unknown).
    pub fn coverage_estimate(&self) -> f32 {
        let known = self.grid.count(|s| s != VoxelState::Unknown);
        known as f32 / (G * G * G) as f32
    }

    /// Handles one input and returns what to send.
    pub fn handle(&mut self, input: Input<'_>) -> Vec<Output> {
        let now = self.clock.now();
        let mut out = Vec::new();
        if self.outcome.is_some() {
            return out;
        }
        match input {
            Input::Mavlink(r) => self.on_mavlink(r, now, &mut out),
            Input::Frame(f) => self.on_frame(f, now, &mut out),
            Input::CameraFault(e) => {
                self.report.malformed_camera += 1;
                log::warn!("camera: {e}");
                // The frame we wait for arrived corrupt: ask again now, not at the timeout.
                if let (
                    CameraError::Corrupt(WireError::PayloadCrc { seq, .. }),
                    Phase::Capture {
                        seq: want,
                        attempts,
                        ..
                    },
                ) = (e, self.phase)
                    && *seq == want
                {
                    self.retry_capture(now, attempts, &mut out);
                }
            }
            Input::Shutdown => self.on_shutdown(now),
            Input::Tick => {}
        }
        self.step(now, &mut out);
        out.append(&mut self.deferred);
        out
    }

    // ---- inputs -------------------------------------------------------------------

    fn on_mavlink(&mut self, r: &Received, now: Duration, out: &mut Vec<Output>) {
        let sys = r.header.system_id as u8;
        let comp = r.header.component_id;
        if let MavMessage::HEARTBEAT(hb) = &r.message {
            self.on_heartbeat(hb, sys, comp, now);
            return;
        }
        let Some(fc) = self.fc else { return };
        if sys != fc.system {
            return;
        }
        match &r.message {
            MavMessage::LOCAL_POSITION_NED(p) => {
                let fc_us = u64::from(p.time_boot_ms) * 1000;
                if let Some(last) = self.position
                    && fc_us + 1_000_000 < last.fc_us
                {
                    log::warn!(
                        "flight controller clock went back: it rebooted; pose history cleared"
                    );
                    self.positions.clear();
                    self.yaws.clear();
                    self.pitches.clear();
                }
                let ned = Vec3::new(p.x, p.y, p.z);
                let vel = Vec3::new(p.vx, p.vy, p.vz);
                if !(ned.iter().all(|v| v.is_finite())) {
                    return;
                }
                let enu = self.frame.ned_to_enu(&ned);
                let velocity = LocalFrame::ned_vector_to_enu(&vel);
                self.positions.push(fc_us, enu);
                self.position = Some(Position {
                    received: now,
                    enu,
                    velocity,
                    fc_us,
                });
            }
            MavMessage::ATTITUDE(a) if a.yaw.is_finite() => {
                let yaw = frames::yaw_ned_to_enu(a.yaw);
                self.yaws.push(u64::from(a.time_boot_ms) * 1000, Angle(yaw));
                self.yaw = Some(yaw);
            }
            MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(g) => {
                if let Some(p) = frames::quaternion_pitch(g.q) {
                    let pitch = frames::gimbal_pitch_to_camera(p);
                    self.pitches
                        .push(u64::from(g.time_boot_ms) * 1000, Angle(pitch));
                    self.gimbal = Some((now, pitch));
                }
            }
            MavMessage::COMMAND_ACK(ack) => {
                if let Some(outcome) = self.commander.on_ack(ack, now) {
                    self.on_command_done(outcome, now, out);
                }
            }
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
            _ => {}
        }
    }

    fn on_heartbeat(&mut self, hb: &HEARTBEAT_DATA, sys: u8, comp: u8, now: Duration) {
        let autopilot = match hb.autopilot {
            MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => Autopilot::Ardupilot,
            MavAutopilot::MAV_AUTOPILOT_PX4 => Autopilot::Px4,
            // Ground stations, gimbals, other companions: not a flight controller.
            _ => return,
        };
        let m = &self.cfg.mavlink;
        if (m.target_system != 0 && sys != m.target_system)
            || (m.target_component != 0 && comp != m.target_component)
        {
            return;
        }
        match &mut self.fc {
            None => {
                log::info!(
                    "flight controller found: {autopilot:?}, system {sys}, component {comp}"
                );
                self.commander.set_target(sys, comp);
                self.report.autopilot = Some(autopilot);
                self.fc = Some(FlightController {
                    autopilot,
                    system: sys,
                    component: comp,
                    custom_mode: hb.custom_mode,
                    armed: hb
                        .base_mode
                        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
                    last_heartbeat: now,
                });
            }
            Some(fc) if fc.system == sys && fc.component == comp => {
                fc.custom_mode = hb.custom_mode;
                fc.armed = hb
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                fc.last_heartbeat = now;
                if !self.mode_confirmed
                    && self.mode_accepted
                    && hb.custom_mode == self.control_mode()
                {
                    self.mode_confirmed = true;
                }
            }
            Some(_) => {}
        }
    }

    fn on_frame(&mut self, f: Frame, now: Duration, out: &mut Vec<Output>) {
        let Phase::Capture { seq, attempts, .. } = self.phase else {
            self.report.stale_frames += 1;
            return;
        };
        if f.seq != seq {
            self.report.stale_frames += 1;
            return;
        }
        let Some(pose) = self.pose_at(f.timestamp_us) else {
            self.report.unposed_frames += 1;
            log::warn!(
                "frame {seq} at t={} us is outside the pose history: captured again",
                f.timestamp_us
            );
            self.retry_capture(now, attempts, out);
            return;
        };
        let k = self.cfg.intrinsics();
        let image = DepthImage {
            width: f.width,
            height: f.height,
            data: &f.depth,
        };
        match self
            .grid
            .fuse_depth(&k, &pose, &image, self.cfg.mission.fusion_stride)
        {
            Ok(stats) => {
                self.report.views_taken += 1;
                self.last_pose = Some(pose);
                self.image = f.gray.iter().map(|&g| f32::from(g) / 255.0).collect();
                self.image_size = (f.width as usize, f.height as usize);
                if self.image.len() != self.image_size.0 * self.image_size.1 {
                    self.image.clear();
                }
                log::info!(
                    "view {}/{} fused at ({:.2}, {:.2}, {:.2}) yaw {:.1} pitch {:.1}: {} hits, {} new faces, coverage estimate {:.3}",
                    self.report.views_taken,
                    self.cfg.mission.views,
                    pose.position.x,
                    pose.position.y,
                    pose.position.z,
                    pose.yaw.to_degrees(),
                    pose.pitch.to_degrees(),
                    stats.hits,
                    stats.faces_newly_seen,
                    self.coverage_estimate()
                );
                self.after_capture(now);
            }
            Err(e) => {
                self.report.refused_frames += 1;
                log::warn!("frame {seq} refused by fusion: {e}");
                self.retry_capture(now, attempts, out);
            }
        }
    }

    fn on_shutdown(&mut self, now: Duration) {
        if matches!(self.phase, Phase::Stopping { .. } | Phase::Done) {
            return;
        }
        log::warn!(
            "shutdown requested: finishing the command in flight, then leaving the vehicle holding"
        );
        if !self.airborne {
            self.commander.abandon();
            self.end(false, "interrupted by signal before takeoff".into());
            return;
        }
        // Returning or landing: the flight controller carries on by itself. Otherwise the
        // vehicle is ours to leave holding.
        self.stop_hold = !matches!(self.phase, Phase::Finishing { .. } | Phase::Landing { .. });
        if self.stop_hold {
            self.hold_here();
        }
        let _ = now;
        self.phase = Phase::Stopping { stage: 0 };
    }

    // ---- the periodic step --------------------------------------------------------

    fn step(&mut self, now: Duration, out: &mut Vec<Output>) {
        if self
            .last_heartbeat_sent
            .is_none_or(|t| now.saturating_sub(t) >= Duration::from_secs(1))
        {
            self.last_heartbeat_sent = Some(now);
            out.push(Output::Send(self.heartbeat()));
        }
        if self.outcome.is_some() {
            return;
        }
        if let Some(fc) = self.fc {
            let silent = now.saturating_sub(fc.last_heartbeat);
            if silent.as_secs_f64() > self.cfg.timeouts.heartbeat_s {
                self.commander.abandon();
                self.streaming = false;
                self.end(
                    false,
                    format!(
                        "flight controller heartbeat lost for {:.1} s: mission stopped, no longer commanding",
                        silent.as_secs_f64()
                    ),
                );
                return;
            }
        }
        if self.in_control()
            && self.mode_confirmed
            && let Some(fc) = self.fc
            && fc.custom_mode != self.control_mode()
        {
            self.streaming = false;
            self.commander.abandon();
            self.end(
                false,
                format!(
                    "flight controller left {} (custom mode {}): control is with the flight controller / pilot",
                    self.control_mode_name(),
                    fc.custom_mode
                ),
            );
            return;
        }
        match self.commander.poll(now) {
            CommandPoll::Wait => {}
            CommandPoll::Resend(m) => {
                log::warn!(
                    "no COMMAND_ACK yet for {:?}: resending",
                    self.commander.current()
                );
                out.push(Output::Send(m));
            }
            CommandPoll::Done(o) => self.on_command_done(o, now, out),
        }
        if self.outcome.is_some() {
            return;
        }
        self.check_staleness(now);
        if self.outcome.is_some() {
            return;
        }
        if self.holding_since.is_none() {
            self.advance(now, out);
        }
        if self.outcome.is_some() {
            return;
        }
        self.stream_setpoint(now, out);
    }

    fn check_staleness(&mut self, now: Duration) {
        let watched = self.streaming || matches!(self.phase, Phase::Climb { .. });
        if !watched {
            self.holding_since = None;
            return;
        }
        let age = self
            .position
            .map_or(Duration::MAX, |p| now.saturating_sub(p.received));
        if age.as_secs_f64() <= self.cfg.timeouts.position_s {
            if self.holding_since.take().is_some() {
                log::info!("position fresh again: resuming");
            }
            return;
        }
        let since = *self.holding_since.get_or_insert_with(|| {
            log::warn!(
                "position older than {:.1} s: holding",
                self.cfg.timeouts.position_s
            );
            now
        });
        if now.saturating_sub(since).as_secs_f64() > self.cfg.timeouts.stale_abort_s
            && !matches!(
                self.phase,
                Phase::Finishing { .. } | Phase::Landing { .. } | Phase::Stopping { .. }
            )
        {
            self.holding_since = None;
            self.finish_mission(
                false,
                format!(
                    "position stale for over {:.0} s",
                    self.cfg.timeouts.stale_abort_s
                ),
                now,
            );
        }
    }

    fn advance(&mut self, now: Duration, out: &mut Vec<Output>) {
        match self.phase {
            Phase::Connecting => {
                let fresh = self.position.is_some_and(|p| {
                    now.saturating_sub(p.received).as_secs_f64() <= self.cfg.timeouts.position_s
                });
                if let (Some(fc), true) = (self.fc, fresh) {
                    let launch = self.position.map(|p| p.enu).unwrap_or_default();
                    self.launch = Some(launch);
                    log::info!(
                        "launch position ({:.2}, {:.2}, {:.2})",
                        launch.x,
                        launch.y,
                        launch.z
                    );
                    self.setup = self.setup_steps(fc.autopilot);
                    self.initial_views(launch);
                    self.start_setup_step(0, now, out);
                } else if self.cfg.timeouts.connect_s > 0.0
                    && now.saturating_sub(self.started).as_secs_f64() > self.cfg.timeouts.connect_s
                {
                    let what = if self.fc.is_none() {
                        "flight controller heartbeat"
                    } else {
                        "LOCAL_POSITION_NED"
                    };
                    self.end(
                        false,
                        format!("no {what} within {:.0} s", self.cfg.timeouts.connect_s),
                    );
                }
            }
            Phase::Setup { step, since } => {
                if self.setup.get(step) == Some(&SetupStep::Prestream)
                    && now.saturating_sub(since) >= PX4_PRESTREAM
                {
                    self.start_setup_step(step + 1, now, out);
                }
            }
            Phase::Climb { since } => {
                let reached = self
                    .position
                    .is_some_and(|p| p.enu.z >= self.takeoff_point().z - CLIMB_TOLERANCE_M);
                if reached {
                    log::info!("takeoff height reached");
                    self.streaming = true;
                    self.next_view(now, out);
                } else if now.saturating_sub(since).as_secs_f64() > self.cfg.timeouts.takeoff_s {
                    self.finish_mission(false, "takeoff height not reached in time".into(), now);
                }
            }
            Phase::Fly { since } => {
                let Some(goal) = self.goal else { return };
                self.send_gimbal(goal.pitch, now, out);
                if self.settled(&goal, now) {
                    self.request_capture(now, 0, out);
                } else if now.saturating_sub(since).as_secs_f64() > self.cfg.timeouts.fly_s {
                    self.report.unsettled_captures += 1;
                    log::warn!(
                        "viewpoint not settled within {:.0} s: capturing from here",
                        self.cfg.timeouts.fly_s
                    );
                    self.request_capture(now, 0, out);
                }
            }
            Phase::Capture {
                sent_at, attempts, ..
            } => {
                if now.saturating_sub(sent_at).as_secs_f64() > self.cfg.timeouts.capture_s {
                    log::warn!("no depth frame within {:.1} s", self.cfg.timeouts.capture_s);
                    self.retry_capture(now, attempts, out);
                }
            }
            Phase::Hold { until } => {
                if now >= until {
                    self.plan_next(now);
                }
            }
            Phase::Finishing { .. } => {}
            Phase::Landing { since, still_since } => self.check_landed(now, since, still_since),
            Phase::Stopping { stage } => self.continue_stopping(stage, now, out),
            Phase::Done => {}
        }
    }

    // ---- setup --------------------------------------------------------------------

    fn setup_steps(&self, autopilot: Autopilot) -> Vec<SetupStep> {
        let mut steps = Vec::new();
        if self.cfg.mavlink.request_streams {
            // LOCAL_POSITION_NED and ATTITUDE at 20 Hz, the gimbal's attitude at 10 Hz.
            steps.push(SetupStep::Stream(32, 50_000.0));
            steps.push(SetupStep::Stream(30, 50_000.0));
            steps.push(SetupStep::Stream(285, 100_000.0));
        }
        match autopilot {
            Autopilot::Ardupilot => {
                steps.extend([SetupStep::SetMode, SetupStep::Arm, SetupStep::Takeoff])
            }
            Autopilot::Px4 => {
                steps.extend([SetupStep::Prestream, SetupStep::SetMode, SetupStep::Arm])
            }
        }
        steps
    }

    fn control_mode(&self) -> u32 {
        match self.fc.map(|f| f.autopilot) {
            Some(Autopilot::Px4) => PX4_OFFBOARD_MAIN << 16,
            _ => ARDUPILOT_GUIDED,
        }
    }

    fn control_mode_name(&self) -> &'static str {
        match self.fc.map(|f| f.autopilot) {
            Some(Autopilot::Px4) => "OFFBOARD",
            _ => "GUIDED",
        }
    }

    fn in_control(&self) -> bool {
        self.mode_accepted
            && matches!(
                self.phase,
                Phase::Setup { .. }
                    | Phase::Climb { .. }
                    | Phase::Fly { .. }
                    | Phase::Capture { .. }
                    | Phase::Hold { .. }
            )
    }

    fn takeoff_point(&self) -> Vec3 {
        let l = self.launch.unwrap_or_default();
        let p = Vec3::new(l.x, l.y, self.cfg.safety.takeoff_height_m);
        self.guard.confine(&p).unwrap_or(p)
    }

    fn initial_views(&mut self, launch: Vec3) {
        self.pending_views.clear();
        if self.cfg.mission.initial_views.is_empty() {
            let s = self.cfg.scene_box();
            let c = s.centre();
            let takeoff = Vec3::new(launch.x, launch.y, self.cfg.safety.takeoff_height_m);
            self.pending_views.push_back(Viewpoint {
                position: self.guard.confine(&takeoff).unwrap_or(takeoff),
                look_at: Vec3::new(c.x, c.y, s.min.z + 2.0),
            });
        } else {
            for v in &self.cfg.mission.initial_views {
                self.pending_views.push_back(Viewpoint {
                    position: v.position.into(),
                    look_at: v.look_at.into(),
                });
            }
        }
    }

    fn start_setup_step(&mut self, step: usize, now: Duration, out: &mut Vec<Output>) {
        let Some(&s) = self.setup.get(step) else {
            // Setup done.
            let takeoff = self.takeoff_point();
            self.target = Some((takeoff, self.yaw.unwrap_or(0.0)));
            self.phase = Phase::Climb { since: now };
            log::info!("climbing to {:.1} m", takeoff.z);
            return;
        };
        self.phase = Phase::Setup { step, since: now };
        let autopilot = self.fc.map_or(Autopilot::Ardupilot, |f| f.autopilot);
        let spec = match s {
            SetupStep::Stream(id, us) => CommandSpec::new(
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                [id as f32, us, 0.0, 0.0, 0.0, 0.0, 0.0],
            ),
            SetupStep::Prestream => {
                log::info!("PX4: streaming setpoints before OFFBOARD");
                let here = self.position.map(|p| p.enu).unwrap_or_default();
                self.target = Some((here, self.yaw.unwrap_or(0.0)));
                self.streaming = true;
                return;
            }
            SetupStep::SetMode => {
                let (main, name) = match autopilot {
                    Autopilot::Ardupilot => (ARDUPILOT_GUIDED, "GUIDED"),
                    Autopilot::Px4 => (PX4_OFFBOARD_MAIN, "OFFBOARD"),
                };
                log::info!("setting mode {name}");
                let flag = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32;
                CommandSpec::new(
                    MavCmd::MAV_CMD_DO_SET_MODE,
                    [flag, main as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
                )
            }
            SetupStep::Arm => {
                log::info!("arming");
                CommandSpec::new(
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                )
            }
            SetupStep::Takeoff => {
                let alt = self.frame.altitude_of(self.takeoff_point().z);
                log::info!("takeoff to {alt:.1} m");
                self.airborne = true;
                CommandSpec::new(
                    MavCmd::MAV_CMD_NAV_TAKEOFF,
                    [0.0, 0.0, 0.0, f32::NAN, 0.0, 0.0, alt],
                )
            }
        };
        if let Some(m) = self.commander.start(spec, now) {
            out.push(Output::Send(m));
        }
    }

    fn on_command_done(&mut self, outcome: CommandOutcome, now: Duration, out: &mut Vec<Output>) {
        match self.phase {
            Phase::Setup { step, .. } => {
                let s = self.setup[step];
                match (&outcome, s) {
                    (CommandOutcome::Accepted(_), SetupStep::SetMode) => {
                        self.mode_accepted = true;
                        self.start_setup_step(step + 1, now, out);
                    }
                    (CommandOutcome::Accepted(_), SetupStep::Arm) => {
                        self.airborne =
                            self.airborne || self.fc.is_some_and(|f| f.autopilot == Autopilot::Px4);
                        self.start_setup_step(step + 1, now, out);
                    }
                    (CommandOutcome::Accepted(_), _) => self.start_setup_step(step + 1, now, out),
                    (CommandOutcome::Failed(_, why), SetupStep::Stream(id, _)) => {
                        log::warn!(
                            "stream request for message {id} not accepted ({why}): continuing"
                        );
                        self.start_setup_step(step + 1, now, out);
                    }
                    (CommandOutcome::Failed(_, why), SetupStep::Takeoff) => {
                        self.finish_mission(false, format!("takeoff failed: {why}"), now);
                    }
                    (CommandOutcome::Failed(_, why), SetupStep::Arm) if self.airborne => {
                        self.finish_mission(false, format!("arming failed: {why}"), now);
                    }
                    (CommandOutcome::Failed(_, why), _) => {
                        self.streaming = false;
                        self.end(false, format!("setup failed: {why}"));
                    }
                }
            }
            Phase::Finishing { command } => match outcome {
                CommandOutcome::Accepted(_) => {
                    log::info!("{command:?} accepted: waiting for landing");
                    self.phase = Phase::Landing {
                        since: now,
                        still_since: None,
                    };
                }
                CommandOutcome::Failed(_, why)
                    if command == MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH =>
                {
                    log::error!("return to launch failed ({why}): landing here instead");
                    self.start_finish(MavCmd::MAV_CMD_NAV_LAND, now, out);
                }
                CommandOutcome::Failed(_, why) => {
                    let (_, reason) = self.mission_end.clone().unwrap_or((false, String::new()));
                    self.end(
                        false,
                        format!("{reason}; landing command failed: {why}; vehicle left holding"),
                    );
                }
            },
            _ => match outcome {
                CommandOutcome::Accepted(c) => log::info!("{c:?} accepted"),
                CommandOutcome::Failed(c, why) => log::warn!("{c:?} failed: {why}"),
            },
        }
    }

    // ---- views --------------------------------------------------------------------

    fn next_view(&mut self, now: Duration, _out: &mut [Output]) {
        if let Some(vp) = self.pending_views.pop_front() {
            self.go_to(vp, now);
        } else {
            self.plan_next(now);
        }
    }

    fn go_to(&mut self, vp: Viewpoint, now: Duration) {
        let Some(position) = self.guard.confine(&vp.position) else {
            log::warn!("viewpoint is not finite: holding");
            self.hold_for_replan(now, "viewpoint not finite".into());
            return;
        };
        let Ok(pose) = CameraPose::look_at(position, vp.look_at) else {
            self.hold_for_replan(now, "viewpoint gives no camera pose".into());
            return;
        };
        log::info!(
            "view {}: flying to ({:.2}, {:.2}, {:.2}) yaw {:.1} pitch {:.1}",
            self.report.views_taken + 1,
            position.x,
            position.y,
            position.z,
            pose.yaw.to_degrees(),
            pose.pitch.to_degrees()
        );
        self.goal = Some(Goal {
            position,
            yaw: pose.yaw,
            pitch: pose.pitch,
        });
        self.target = Some((position, pose.yaw));
        self.last_gimbal_sent = None;
        self.phase = Phase::Fly { since: now };
    }

    fn settled(&mut self, goal: &Goal, now: Duration) -> bool {
        let s = &self.cfg.settle;
        let Some(p) = self.position else { return false };
        if now.saturating_sub(p.received).as_secs_f64() > self.cfg.timeouts.position_s {
            return false;
        }
        let Some(yaw) = self.yaw else { return false };
        let gimbal_ok = match self.gimbal {
            Some((t, pitch)) if now.saturating_sub(t) <= Duration::from_secs(1) => {
                angle_error(pitch, goal.pitch) <= s.gimbal_pitch_deg.to_radians()
            }
            Some(_) => false,
            None => {
                if !self.warned_no_gimbal {
                    self.warned_no_gimbal = true;
                    log::warn!("no GIMBAL_DEVICE_ATTITUDE_STATUS: assuming the commanded pitch");
                }
                true
            }
        };
        (p.enu - goal.position).norm() <= s.position_m
            && angle_error(yaw, goal.yaw) <= s.yaw_deg.to_radians()
            && p.velocity.norm() <= s.speed_m_s
            && gimbal_ok
    }

    fn request_capture(&mut self, now: Duration, attempts: u32, out: &mut Vec<Output>) {
        let seq = self.next_seq;
        self.next_seq = self.next_seq.wrapping_add(1).max(1);
        let fc_time_us = self.position.map_or(0, |p| p.fc_us);
        self.phase = Phase::Capture {
            seq,
            sent_at: now,
            attempts: attempts + 1,
        };
        out.push(Output::Capture { seq, fc_time_us });
    }

    fn retry_capture(&mut self, now: Duration, attempts: u32, out: &mut Vec<Output>) {
        if attempts > self.cfg.timeouts.capture_retries {
            self.finish_mission(
                false,
                format!("camera: no usable depth frame after {attempts} requests"),
                now,
            );
        } else {
            self.request_capture(now, attempts, out);
        }
    }

    /// Camera pose at a frame's timestamp: position and yaw interpolated from telemetry,
    /// pitch from the gimbal's reports (the commanded pitch when it never reports).
    fn pose_at(&self, t_us: u64) -> Option<CameraPose> {
        let position = self.positions.at(t_us)?;
        let yaw = self.yaws.at(t_us)?.0;
        let pitch = match self.pitches.latest() {
            Some(_) => self.pitches.at(t_us)?.0,
            None => self.goal.map_or(0.0, |g| g.pitch),
        };
        CameraPose::new(position, yaw, pitch).ok()
    }

    fn after_capture(&mut self, now: Duration) {
        let views = self.report.views_taken;
        if views >= self.cfg.mission.views {
            self.finish_mission(true, format!("view budget reached ({views} views)"), now);
        } else if self.cfg.mission.target_coverage < 1.0
            && self.coverage_estimate() >= self.cfg.mission.target_coverage
        {
            self.finish_mission(
                true,
                format!(
                    "coverage estimate {:.3} reached the target",
                    self.coverage_estimate()
                ),
                now,
            );
        } else if let Some(vp) = self.pending_views.pop_front() {
            self.go_to(vp, now);
        } else {
            self.plan_next(now);
        }
    }

    fn plan_next(&mut self, now: Duration) {
        let Some(pose) = self.last_pose.or_else(|| self.current_pose()) else {
            self.hold_for_replan(now, "no camera pose to plan from".into());
            return;
        };
        let views = self.report.views_taken;
        let image = (!self.image.is_empty()).then(|| ImageView {
            width: self.image_size.0,
            height: self.image_size.1,
            data: &self.image,
        });
        let ctx = PlanContext {
            grid: &self.grid,
            pose,
            limits: self.cfg.limits_for(views),
            intrinsics: self.cfg.intrinsics(),
            views_taken: views,
            budget: self.cfg.mission.views,
            image,
        };
        let budget = Duration::from_secs_f64(self.cfg.planner.time_budget_s);
        let run = |planner: &mut dyn Planner<G>, clock: &C| -> Result<Viewpoint, String> {
            let t0 = clock.now();
            let r = planner.plan(&ctx);
            let took = clock.now().saturating_sub(t0);
            match r {
                _ if took > budget => Err(format!(
                    "over its time budget ({:.3} s > {:.3} s)",
                    took.as_secs_f64(),
                    budget.as_secs_f64()
                )),
                Ok(vp) if vp.pose().is_ok() => Ok(vp),
                Ok(_) => Err("returned a non-finite viewpoint".into()),
                Err(e) => Err(e.to_string()),
            }
        };
        let guarded = self.planner.guarded();
        let mut result = run(self.planner.as_mut(), &self.clock);
        if self.planner.guarded() > guarded {
            self.report.guarded += 1;
            log::info!(
                "view {}: the planner's first choice repeated an earlier view; took its next best",
                views + 1
            );
        }
        if let Err(why) = &result {
            self.report.fallbacks += 1;
            if self.planner_name != PlannerName::Frontier.as_str() {
                log::warn!(
                    "planner {} failed: {why}; falling back to frontier",
                    self.planner_name
                );
                result = run(&mut self.fallback, &self.clock)
                    .map_err(|e| format!("{why}; frontier: {e}"));
            } else {
                log::warn!("planner frontier failed: {why}");
            }
        }
        match result {
            Ok(vp) => {
                self.plan_failures_in_row = 0;
                self.go_to(vp, now);
            }
            Err(why) => self.hold_for_replan(now, why),
        }
    }

    fn hold_for_replan(&mut self, now: Duration, why: String) {
        self.plan_failures_in_row += 1;
        self.report.holds += 1;
        if self.plan_failures_in_row >= self.cfg.planner.max_failures {
            self.finish_mission(
                false,
                format!(
                    "no viewpoint after {} planning rounds: {why}",
                    self.plan_failures_in_row
                ),
                now,
            );
            return;
        }
        log::warn!(
            "no viewpoint ({why}): holding position, planning again in {:.1} s",
            self.cfg.planner.retry_s
        );
        self.hold_here();
        self.phase = Phase::Hold {
            until: now + Duration::from_secs_f64(self.cfg.planner.retry_s),
        };
    }

    fn current_pose(&self) -> Option<CameraPose> {
        let p = self.position?;
        let pitch = self.gimbal.map_or(0.0, |g| g.1);
        CameraPose::new(p.enu, self.yaw?, pitch).ok()
    }

    fn hold_here(&mut self) {
        if let (Some(p), Some(yaw)) = (self.position, self.yaw) {
            self.target = Some((p.enu, yaw));
        }
    }

    // ---- the end ------------------------------------------------------------------

    fn finish_mission(&mut self, ok: bool, reason: String, now: Duration) {
        if ok {
            log::info!("mission complete: {reason}");
        } else {
            log::error!("mission ends: {reason}");
        }
        self.mission_end = Some((ok, reason.clone()));
        if !self.airborne {
            self.end(ok, reason);
            return;
        }
        self.commander.abandon();
        let cmd = match self.cfg.mission.finish {
            Finish::Rtl => MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
            Finish::Land => MavCmd::MAV_CMD_NAV_LAND,
        };
        let mut out = Vec::new();
        self.start_finish(cmd, now, &mut out);
        self.deferred.extend(out);
    }

    fn start_finish(&mut self, cmd: MavCmd, now: Duration, out: &mut Vec<Output>) {
        self.streaming = false;
        self.phase = Phase::Finishing { command: cmd };
        let params = match cmd {
            MavCmd::MAV_CMD_NAV_LAND => [0.0, 0.0, 0.0, f32::NAN, 0.0, 0.0, 0.0],
            _ => [0.0; 7],
        };
        log::info!("{cmd:?}");
        if let Some(m) = self.commander.start(CommandSpec::new(cmd, params), now) {
            out.push(Output::Send(m));
        }
    }

    fn check_landed(&mut self, now: Duration, since: Duration, still_since: Option<Duration>) {
        let disarmed = self.fc.is_some_and(|f| !f.armed);
        let on_ground = self.landed_state == Some(MavLandedState::MAV_LANDED_STATE_ON_GROUND);
        let launch_z = self.launch.map_or(0.0, |l| l.z);
        let still = self.position.is_some_and(|p| {
            (p.enu.z - launch_z).abs() < LANDED_HEIGHT_M && p.velocity.norm() < LANDED_SPEED_M_S
        });
        let still_since = if still {
            Some(still_since.unwrap_or(now))
        } else {
            None
        };
        let settled_down = still_since.is_some_and(|t| now.saturating_sub(t) >= LANDED_HOLD);
        if disarmed || on_ground || settled_down {
            self.report.landed = true;
            let (ok, reason) = self.mission_end.clone().unwrap_or((false, "landed".into()));
            self.end(ok, format!("{reason}; landed"));
        } else if now.saturating_sub(since).as_secs_f64() > self.cfg.timeouts.landing_s {
            let (_, reason) = self.mission_end.clone().unwrap_or_default();
            self.end(
                false,
                format!(
                    "{reason}; landing not confirmed within {:.0} s",
                    self.cfg.timeouts.landing_s
                ),
            );
        } else {
            self.phase = Phase::Landing { since, still_since };
        }
    }

    fn continue_stopping(&mut self, stage: u8, now: Duration, out: &mut Vec<Output>) {
        if self.commander.busy() {
            // Never leave mid-command: wait for its ack or its timeout.
            return;
        }
        let reason = match &self.mission_end {
            Some((_, r)) => format!("{r}; interrupted by signal"),
            None => "interrupted by signal".into(),
        };
        match stage {
            0 if self.stop_hold => {
                // One last hold setpoint where the vehicle is (ArduPilot keeps it in GUIDED).
                self.hold_here();
                self.last_setpoint_sent = None;
                self.streaming = true;
                self.stream_setpoint(now, out);
                self.streaming = false;
                if self.fc.is_some_and(|f| f.autopilot == Autopilot::Px4) {
                    // PX4 leaves OFFBOARD without a stream: switch it to hold explicitly.
                    let flag = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32;
                    let spec = CommandSpec::new(
                        MavCmd::MAV_CMD_DO_SET_MODE,
                        [
                            flag,
                            PX4_AUTO_MAIN as f32,
                            PX4_LOITER_SUB as f32,
                            0.0,
                            0.0,
                            0.0,
                            0.0,
                        ],
                    );
                    if let Some(m) = self.commander.start(spec, now) {
                        out.push(Output::Send(m));
                    }
                    self.phase = Phase::Stopping { stage: 1 };
                } else {
                    self.end(false, format!("{reason}; vehicle left holding in GUIDED"));
                }
            }
            0 => self.end(
                false,
                format!("{reason}; the flight controller continues its return / landing"),
            ),
            _ => self.end(
                false,
                format!("{reason}; vehicle left holding (PX4 hold mode requested)"),
            ),
        }
    }

    fn end(&mut self, ok: bool, reason: String) {
        if ok {
            log::info!("done: {reason}");
        } else {
            log::error!("done: {reason}");
        }
        self.streaming = false;
        self.phase = Phase::Done;
        self.outcome = Some((ok, reason));
    }

    // ---- messages -----------------------------------------------------------------

    fn heartbeat(&self) -> MavMessage {
        let status = match (&self.outcome, self.phase) {
            (Some((false, _)), _) => MavState::MAV_STATE_CRITICAL,
            (_, Phase::Connecting) => MavState::MAV_STATE_STANDBY,
            _ => MavState::MAV_STATE_ACTIVE,
        };
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: status,
            mavlink_version: 3,
        })
    }

    fn stream_setpoint(&mut self, now: Duration, out: &mut Vec<Output>) {
        if !self.streaming {
            return;
        }
        let period = Duration::from_secs_f64(1.0 / self.cfg.mavlink.setpoint_rate_hz);
        if self
            .last_setpoint_sent
            .is_some_and(|t| now.saturating_sub(t) < period)
        {
            return;
        }
        let (Some(p), Some(yaw)) = (self.position, self.yaw) else {
            return;
        };
        let (target, target_yaw) = if self.holding_since.is_some() {
            (p.enu, yaw)
        } else {
            self.target.unwrap_or((p.enu, yaw))
        };
        match self.guard.setpoint(target, target_yaw, p.enu, yaw) {
            Ok(sp) => {
                self.last_setpoint_sent = Some(now);
                self.report.setpoints_sent += 1;
                out.push(Output::Send(self.setpoint_message(&sp, now)));
            }
            Err(e) => log::warn!("no setpoint sent: {e}"),
        }
    }

    fn setpoint_message(&self, sp: &SafeSetpoint, now: Duration) -> MavMessage {
        let ned = self.frame.enu_to_ned(&sp.position());
        let fc = self.fc.map_or((1, 1), |f| (f.system, f.component));
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms: now.as_millis() as u32,
            x: ned.x,
            y: ned.y,
            z: ned.z,
            vx: 0.0,
            vy: 0.0,
            vz: 0.0,
            afx: 0.0,
            afy: 0.0,
            afz: 0.0,
            yaw: frames::yaw_enu_to_ned(sp.yaw()),
            yaw_rate: 0.0,
            type_mask: PositionTargetTypemask::from_bits_truncate(SETPOINT_TYPE_MASK),
            target_system: fc.0,
            target_component: fc.1,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        })
    }

    fn send_gimbal(&mut self, pitch: f32, now: Duration, out: &mut Vec<Output>) {
        if self
            .last_gimbal_sent
            .is_some_and(|t| now.saturating_sub(t) < GIMBAL_INTERVAL)
        {
            return;
        }
        self.last_gimbal_sent = Some(now);
        let fc = self.fc.map_or((1, 1), |f| (f.system, f.component));
        out.push(Output::Send(MavMessage::GIMBAL_MANAGER_SET_PITCHYAW(
            GIMBAL_MANAGER_SET_PITCHYAW_DATA {
                // Yaw follows the vehicle: the camera looks where the vehicle heads.
                flags: GimbalManagerFlags::GIMBAL_MANAGER_FLAGS_YAW_IN_VEHICLE_FRAME,
                pitch: frames::camera_pitch_to_gimbal(pitch),
                yaw: 0.0,
                pitch_rate: f32::NAN,
                yaw_rate: f32::NAN,
                target_system: fc.0,
                target_component: fc.1,
                gimbal_device_id: 0,
            },
        )));
    }
}

#[cfg(test)]
#[path = "mission_tests.rs"]
mod tests;
