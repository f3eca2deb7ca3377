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

mod finish;
mod inputs;
mod messages;
mod setup;
mod step;
mod views;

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
}

#[cfg(test)]
mod tests;
