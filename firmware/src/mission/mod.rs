//! The mission: a pure, clock-driven router between the vehicle session and the view
//! cycle. It takes inputs (MAVLink frames, depth frames, camera faults, ticks, a shutdown
//! request) and returns outputs (MAVLink messages to send, capture requests). It owns no
//! socket and never sleeps; every timeout reads the injected [`Clock`], so tests drive it
//! with a manual clock.
//!
//! Flow: [`crate::telemetry`] turns MAVLink into state; [`crate::session`] finds the
//! flight controller (ArduPilot or PX4, told apart by its heartbeat), runs the handshake
//! (stream requests; ArduPilot: GUIDED, arm, takeoff; PX4: setpoints first, OFFBOARD,
//! arm) and the climb, then hands the vehicle to [`crate::views`], which per view flies
//! (setpoints through the guard), settles, captures, fuses at the pose interpolated at the
//! frame's timestamp and plans; at the view budget or the coverage estimate the session
//! returns (or lands) and confirms landing. The mission routes the cycle's
//! `ViewStep`s to the session and the encoder, and owns the outcome and the report.
//!
//! Failsafes: heartbeat lost -> stop commanding; stale position -> hold; planner error or
//! over budget -> `frontier` ([`crate::fallback`]), then hold and retry; the autopilot
//! leaving our mode -> stop commanding; shutdown -> finish the command in flight, leave
//! the vehicle holding.

use std::time::Duration;

use hestia_core::VoxelGrid;
use hestia_mavlink::mavparse::{MalformedCounts, Received};

use crate::camera_source::{CameraError, DepthFrame};
use crate::clock::Clock;
use crate::config::Config;
use crate::fallback::PlannerWithFallback;
pub use crate::output::Output;
use crate::planners::G;
use crate::recorder::{Level, Record};
use crate::report::Report;
use crate::session::{Handover, Session, State};
use crate::telemetry::{Heard, Telemetry};
use crate::views::{Now, ViewCycle, ViewState, ViewStep};

/// One input.
#[derive(Debug)]
pub enum Input<'a> {
    /// A well-formed MAVLink frame.
    Mavlink(&'a Received),
    /// A depth frame from the camera.
    DepthFrame(DepthFrame),
    /// The camera reported a fault (corrupt data, a dropped connection).
    CameraFault(&'a CameraError),
    /// Time passed.
    Tick,
    /// SIGINT / SIGTERM.
    Shutdown,
    /// A model action the service asked for is done (the service's, not the mission's).
    Model(&'a crate::models::ModelDone),
}

impl Input<'_> {
    /// What kind of input this is, in a word (for logs).
    pub fn kind(&self) -> &'static str {
        match self {
            Input::Mavlink(_) => "a MAVLink message",
            Input::DepthFrame(_) => "a depth frame",
            Input::CameraFault(_) => "a camera fault",
            Input::Tick => "a tick",
            Input::Shutdown => "the shutdown",
            Input::Model(_) => "a model action's end",
        }
    }
}

/// What the view cycle reads now (a macro: it borrows fields, not the whole mission).
macro_rules! at {
    ($m:expr, $now:expr) => {
        Now {
            now: $now,
            cfg: &$m.cfg,
            tel: &$m.telemetry,
            clock: &$m.clock,
        }
    };
}

/// The mission.
pub struct Mission<C: Clock> {
    cfg: Config,
    clock: C,
    telemetry: Telemetry,
    session: Session,
    views: ViewCycle,
}

impl<C: Clock> std::fmt::Debug for Mission<C> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mission")
            .field("session", &self.session.state())
            .field("views", &self.views)
            .finish_non_exhaustive()
    }
}

impl<C: Clock> Mission<C> {
    /// A mission under `cfg`, planning with `planner`, knowing nothing of the vehicle yet.
    pub fn new(cfg: Config, clock: C, planner: PlannerWithFallback) -> Self {
        let m = &cfg.mavlink;
        let telemetry = Telemetry::new(
            crate::enu_ned::LocalFrame::new(cfg.scene.origin_ned),
            m.target_system,
            m.target_component,
        );
        Self::starting_from(cfg, clock, planner, telemetry)
    }

    /// A mission that takes over what the service has heard of the vehicle.
    pub(crate) fn starting_from(
        cfg: Config,
        clock: C,
        planner: PlannerWithFallback,
        telemetry: Telemetry,
    ) -> Self {
        let mut session = Session::new(&cfg, clock.now());
        if telemetry.fc.is_some() {
            session.on_found(&telemetry);
        }
        Self {
            session,
            views: ViewCycle::new(&cfg, planner),
            telemetry,
            cfg,
            clock,
        }
    }

    /// The vehicle's state as heard.
    pub(crate) fn telemetry(&self) -> &Telemetry {
        &self.telemetry
    }

    /// Ends the mission, handing back what it heard of the vehicle.
    pub(crate) fn into_telemetry(self) -> Telemetry {
        self.telemetry
    }

    /// A ground station's abort: hold here, then return (or land).
    pub fn abort(&mut self) -> Vec<Output> {
        let now = self.clock.now();
        let mut out = Vec::new();
        if self.outcome().is_some() {
            return out;
        }
        if self.session.state() == State::Views {
            // Among the views: the mission's own end, so the return is the route back
            // (inside the box), not the autopilot's RTL from wherever the vehicle is.
            if matches!(self.views.state(), ViewState::Return { .. }) {
                log::warn!("abort commanded while returning: the return goes on");
                return out;
            }
            let mut steps = Vec::new();
            self.views.end_early(
                "aborted by ground station".into(),
                &at!(self, now),
                &mut steps,
            );
            self.route(steps, now, &mut out);
        } else {
            self.session
                .abort(now, &self.telemetry, &self.cfg, &mut out);
        }
        out
    }

    /// `Some((ok, reason))` once the mission is over: the program may exit.
    pub fn outcome(&self) -> Option<&(bool, String)> {
        self.session.outcome()
    }

    /// The summary so far.
    pub fn report(&self) -> Report {
        let v = self.views.counts();
        let (commands_failed, command_resends) = self.session.command_counts();
        let (ok, reason) = self.outcome().cloned().unwrap_or((false, "running".into()));
        Report {
            ok,
            reason,
            autopilot: self.telemetry.autopilot(),
            planner: self.views.planner().flying().into(),
            views_taken: self.views.views_taken(),
            view_budget: self.cfg.mission.views,
            fallbacks: hestia_core::planner::Planner::fallbacks(self.views.planner()) as u64,
            stall_views: hestia_core::planner::Planner::stalls(self.views.planner()) as u64,
            guarded: v.guarded,
            holds: v.holds,
            coverage_estimate: self.coverage_estimate(),
            unsettled_captures: v.unsettled_captures,
            malformed_mavlink: MalformedCounts::default(),
            signing_refused: Default::default(),
            telemetry_ignored: self.telemetry.ignored,
            recorder_dropped: 0,
            malformed_camera: v.malformed_camera,
            camera_buffer_peak: 0,
            longest_stall_ms: 0.0,
            unposed_frames: v.unposed_frames,
            refused_frames: v.refused_frames,
            stale_frames: v.stale_frames,
            route_m: v.route_m,
            route_replans: v.route_replans,
            unreachable_views: v.unreachable_views,
            look_arounds: v.look_arounds,
            approaches: v.approaches,
            setpoints_sent: self.session.setpoints_sent(),
            longest_setpoint_interval_ms: self.session.longest_setpoint_interval().as_secs_f64()
                * 1e3,
            guard: self.session.guard_stats(),
            commands_failed,
            command_resends,
            landed: self.session.landed(),
            duration_s: self
                .clock
                .now()
                .saturating_sub(self.session.started())
                .as_secs_f64(),
        }
    }

    /// The fused grid.
    pub fn grid(&self) -> &VoxelGrid<G> {
        self.views.grid()
    }

    /// Whether setpoints are being streamed.
    pub fn streaming(&self) -> bool {
        self.session.streaming()
    }

    /// Whether the mission is holding the vehicle because its position is stale.
    pub fn holding(&self) -> bool {
        self.session.holding()
    }

    /// The onboard coverage estimate (share of the grid's voxels observed).
    pub fn coverage_estimate(&self) -> f32 {
        self.views.coverage_estimate()
    }

    /// The request sequence of the frame the mission waits for, if it waits for one.
    pub fn awaited_frame(&self) -> Option<u32> {
        match (self.session.state(), self.views.state()) {
            (State::Views, ViewState::Capture { seq, .. }) => Some(seq),
            _ => None,
        }
    }

    /// Whether a plan is being waited for (the planners are at work on their threads).
    pub fn planning(&self) -> bool {
        matches!(self.views.state(), ViewState::Plan { .. })
    }

    /// Whether the vehicle is flying to a viewpoint.
    pub fn flying_to_view(&self) -> bool {
        matches!(
            (self.session.state(), self.views.state()),
            (State::Views, ViewState::Fly { .. })
        )
    }

    /// Handles one input and returns what to send.
    pub fn handle(&mut self, input: Input<'_>) -> Vec<Output> {
        let now = self.clock.now();
        let mut out = Vec::new();
        if self.outcome().is_some() {
            return out;
        }
        let tick = matches!(input, Input::Tick);
        match input {
            Input::Mavlink(r) => self.on_mavlink(r, now, &mut out),
            Input::DepthFrame(f) => self.on_frame(f, now, &mut out),
            Input::CameraFault(e) => self.on_camera_fault(e, now, &mut out),
            Input::Shutdown => self.session.on_shutdown(&self.telemetry),
            Input::Tick | Input::Model(_) => {}
        }
        self.step(now, tick, &mut out);
        out
    }

    fn on_mavlink(&mut self, r: &Received, now: Duration, out: &mut Vec<Output>) {
        match self.telemetry.on_mavlink(r, now) {
            Heard::Nothing => {}
            Heard::FlightControllerFound => self.session.on_found(&self.telemetry),
            Heard::Heartbeat { custom_mode } => {
                self.session.on_heartbeat(custom_mode, &self.telemetry)
            }
            // An answer to another station's command (the autopilot passes those to every
            // link) is not ours, even for the same command.
            Heard::Ack(ack)
                if !crate::messages::ack_is_for(
                    ack,
                    (self.cfg.mavlink.system_id, self.cfg.mavlink.component_id),
                ) => {}
            // The gimbal's answers are the negotiation's; the rest the session's.
            Heard::Ack(ack) if self.telemetry.pointing.on_ack(ack, now) => {}
            Heard::Ack(ack) => self
                .session
                .on_ack(ack, now, &self.telemetry, &self.cfg, out),
        }
    }

    fn on_frame(&mut self, f: DepthFrame, now: Duration, out: &mut Vec<Output>) {
        if self.session.state() != State::Views {
            self.views.on_late_frame();
            return;
        }
        let mut steps = Vec::new();
        self.views.on_frame(f, &at!(self, now), &mut steps);
        self.route(steps, now, out);
    }

    fn on_camera_fault(&mut self, e: &CameraError, now: Duration, out: &mut Vec<Output>) {
        let active = self.session.state() == State::Views;
        let mut steps = Vec::new();
        self.views
            .on_camera_fault(e, active, &at!(self, now), &mut steps);
        self.route(steps, now, out);
    }

    /// The periodic step: heartbeat, failsafes, the state machines' advance, setpoints.
    /// Fusion goes one slice further only on `tick`, the loop's once-a-turn input: every
    /// MAVLink message and frame also steps the mission, and a slice on each held the loop
    /// for several slices a turn (measured: a frame's input 24 ms, two slices; setpoint
    /// gaps of 86 ms against the 50 ms period).
    fn step(&mut self, now: Duration, tick: bool, out: &mut Vec<Output>) {
        self.session.send_heartbeat(now, out);
        if self.outcome().is_some() {
            return;
        }
        if self.cfg.mavlink.request_streams {
            out.extend(self.telemetry.requests(now).into_iter().map(Output::Send));
        }
        self.session.supervise(now, &self.telemetry, &self.cfg, out);
        if self.outcome().is_some() {
            return;
        }
        // A setpoint that is due goes before the fusion slice, not after it (the one
        // after the advance is for a stream the advance begins).
        self.session
            .stream_setpoint(now, &self.telemetry, &self.cfg, out);
        if !self.session.holding() && (tick || !self.views.fusing()) {
            self.advance(now, out);
        }
        if self.outcome().is_some() {
            return;
        }
        self.session
            .stream_setpoint(now, &self.telemetry, &self.cfg, out);
    }

    fn advance(&mut self, now: Duration, out: &mut Vec<Output>) {
        let mut steps = Vec::new();
        if self.session.state() == State::Views {
            self.views.advance(&at!(self, now), &mut steps);
        } else if let Handover::BeginViews { launch } =
            self.session.advance(now, &self.telemetry, &self.cfg, out)
        {
            self.views.begin(launch, &at!(self, now), &mut steps);
        }
        self.route(steps, now, out);
    }

    /// Carries out what the view cycle asked for, in order; after a finish the session
    /// owns the vehicle and the rest is moot.
    fn route(&mut self, steps: Vec<ViewStep>, now: Duration, out: &mut Vec<Output>) {
        for s in steps {
            if self.session.state() != State::Views {
                break;
            }
            match s {
                ViewStep::Target { position, yaw } => self.session.set_target(position, yaw),
                ViewStep::Route(route) => out.push(Output::Record(Record::Event {
                    level: Level::Info,
                    text: describe_route(&route),
                })),
                ViewStep::Gimbal { pitch } => {
                    let us = (self.cfg.mavlink.system_id, self.cfg.mavlink.component_id);
                    let fixed = self.cfg.camera.fixed_pitch;
                    let sent = self.telemetry.point_camera(pitch, now, us, fixed);
                    out.extend(sent.into_iter().map(Output::Send));
                }
                ViewStep::Capture { seq, fc_time_us } => {
                    out.push(Output::Capture { seq, fc_time_us })
                }
                ViewStep::HoldHere => self.session.hold_here(&self.telemetry),
                ViewStep::Finish { ok, reason } => {
                    out.push(Output::Record(Record::Event {
                        level: if ok { Level::Info } else { Level::Warning },
                        text: format!("mission ends: {reason}"),
                    }));
                    self.session
                        .finish_mission(ok, reason, now, &self.telemetry, &self.cfg, out)
                }
                ViewStep::Record(r) => out.push(Output::Record(r)),
            }
        }
    }
}

/// A route as the flight recorder's event shows it: its length and its points.
fn describe_route(route: &hestia_core::route::Route) -> String {
    let points: Vec<String> = route
        .points()
        .iter()
        .map(|p| format!("({:.2}, {:.2}, {:.2})", p.x, p.y, p.z))
        .collect();
    format!(
        "route {:.2} m in {} legs: {}",
        route.length(),
        route.legs(),
        points.join(" -> ")
    )
}

#[cfg(test)]
pub(crate) mod tests;
