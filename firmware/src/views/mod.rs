//! The view cycle: fly to a viewpoint along a collision-free route, settle, capture,
//! fuse the frame at the pose interpolated at its timestamp, plan the next view through
//! the one fallback path. It owns the grid and the planner; it never talks to the flight
//! controller itself but returns `ViewStep`s (the next point on the route, a gimbal
//! pitch, a capture request, hold, finish) that the mission routes.
//!
//! Between views the vehicle flies the route `Scan::route` gives (straight legs through
//! known-free space, [`hestia_core::route`]): each loop turn the target is a point on the
//! current leg a little ahead of the vehicle, so the setpoints stream along the legs; a
//! vehicle farther than [`OFF_ROUTE_M`] from its leg gets a new route from where it is.

mod capture;
mod home;
mod plan;

use std::collections::VecDeque;
use std::time::Duration;

use hestia_core::planner::Viewpoint;
use hestia_core::route::{Follower, Route};
use hestia_core::{CameraPose, Vec3, VoxelGrid};

use crate::clock::Clock;
use crate::config::{Config, Finish, Transit};
use crate::fallback::PlannerWithFallback;
use crate::planners::G;
use crate::recorder::{Level, Record};
use crate::scan::Scan;
use crate::telemetry::Telemetry;

/// Where a view to fly came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Queued {
    /// A configured view: one no route reaches waits.
    Yes,
    /// A planner's, or a turn in place: one no route reaches is planned again.
    No,
}

/// Gimbal pitch commands are repeated at this interval while flying to a view.
const GIMBAL_INTERVAL: Duration = Duration::from_millis(500);
/// Fusion runs in slices of about this long per call: the loop's setpoints (20 Hz) wait
/// at most this on it, however slow the CPU.
const FUSION_SLICE: Duration = Duration::from_millis(10);
/// A vehicle this far from the leg it flies has left its route (well inside the clearance
/// a route keeps: at least one voxel, 1 m on the default grid): it gets a new one.
pub(crate) const OFF_ROUTE_M: f32 = 0.75;

/// What the view cycle asks for; the mission carries it out.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum ViewStep {
    /// Stream setpoints toward this position and yaw (a point on the route's leg).
    Target { position: Vec3, yaw: f32 },
    /// A route to the next view was planned (for the flight recorder and the report;
    /// boxed: a route holds its points inline).
    Route(Box<Route>),
    /// Point the camera at this pitch.
    Gimbal { pitch: f32 },
    /// Ask the camera for frame `seq`.
    Capture { seq: u32, fc_time_us: u64 },
    /// Hold where the vehicle is.
    HoldHere,
    /// The mission is over.
    Finish { ok: bool, reason: String },
    /// Hand this to the flight recorder.
    Record(crate::recorder::Record),
}

/// Where the cycle is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum ViewState {
    /// Not started (the vehicle is not up yet), or handed back.
    Idle,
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
    /// Waiting for the planner's thread (since `started`, on the mission's clock).
    Plan {
        started: Duration,
    },
    /// Fusing frame `seq`, a slice per call (the loop streams setpoints in between).
    Fuse {
        seq: u32,
    },
    /// The mission is over and the finish is a return: flying the route back over the
    /// takeoff point before the landing there, or the autopilot's RTL (its straight line
    /// home may cross the object).
    Return {
        since: Duration,
    },
}

/// The viewpoint being flown to, as a camera pose.
#[derive(Debug, Clone, Copy)]
struct Goal {
    position: Vec3,
    yaw: f32,
    pitch: f32,
}

/// What the cycle counted.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct ViewCounts {
    pub guarded: u64,
    pub holds: u64,
    pub unsettled_captures: u64,
    pub malformed_camera: u64,
    pub unposed_frames: u64,
    pub refused_frames: u64,
    pub stale_frames: u64,
    /// Routes planned again because the vehicle left its route.
    pub route_replans: u64,
    /// Views refused because no route reached them.
    pub unreachable_views: u64,
    /// Captures turned in place because no planner gave a view.
    pub look_arounds: u64,
    /// Views flown toward a configured view that waits for a route.
    pub approaches: u64,
    /// Length of the routes planned to views, metres.
    pub route_m: f64,
}

/// What one call of the cycle reads: the time, the configuration, the telemetry.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Now<'a, C: Clock> {
    pub now: Duration,
    pub cfg: &'a Config,
    pub tel: &'a Telemetry,
    pub clock: &'a C,
}

/// The view cycle.
pub(crate) struct ViewCycle {
    scan: Scan,
    /// The configured views not flown yet (and a first planned view, after the capture
    /// from the takeoff point), in order, each with where it came from.
    pending: VecDeque<(Viewpoint, Queued)>,
    /// Configured views no route reached when their turn came: flown once one does.
    deferred: Vec<Viewpoint>,
    state: ViewState,
    goal: Option<Goal>,
    /// The route to the goal and how far along it the vehicle is.
    transit: Option<(Route, Follower)>,
    /// The last target handed out (a new one only when it moves).
    last_target: Option<Vec3>,
    next_seq: u32,
    last_gimbal_sent: Option<Duration>,
    plan_failures_in_row: u32,
    /// Look-arounds since a planner last gave a view.
    look_arounds_in_row: usize,
    /// Approaches flown toward the configured view that waits longest, since it began to.
    approaches_to_first: usize,
    /// Planned views flown since that view began to wait.
    planned_while_waiting: usize,
    warned_no_gimbal: bool,
    counts: ViewCounts,
    /// A frame that arrived before the telemetry of its moment (and since when).
    awaiting_pose: Option<(crate::camera_source::DepthFrame, Duration)>,
    /// Where the vehicle was launched (the return flies back over it).
    launch: Option<Vec3>,
    /// The mission's end, held while the vehicle flies its route back.
    ending: Option<(bool, String)>,
}

impl std::fmt::Debug for ViewCycle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ViewCycle")
            .field("state", &self.state)
            .field("counts", &self.counts)
            .finish_non_exhaustive()
    }
}

impl ViewCycle {
    /// A cycle over the configured scene, planning with `planner`.
    pub fn new(cfg: &Config, planner: PlannerWithFallback) -> Self {
        Self {
            scan: Scan::new(cfg, planner),
            pending: VecDeque::new(),
            deferred: Vec::new(),
            state: ViewState::Idle,
            goal: None,
            transit: None,
            last_target: None,
            next_seq: 1,
            last_gimbal_sent: None,
            plan_failures_in_row: 0,
            look_arounds_in_row: 0,
            approaches_to_first: 0,
            planned_while_waiting: 0,
            warned_no_gimbal: false,
            counts: ViewCounts::default(),
            awaiting_pose: None,
            launch: None,
            ending: None,
        }
    }

    /// A frame is being fused, a slice a loop turn.
    pub fn fusing(&self) -> bool {
        matches!(self.state, ViewState::Fuse { .. })
    }

    pub fn state(&self) -> ViewState {
        self.state
    }

    pub fn counts(&self) -> ViewCounts {
        self.counts
    }

    pub fn planner(&self) -> &PlannerWithFallback {
        self.scan.planner()
    }

    /// Views fused so far.
    pub fn views_taken(&self) -> usize {
        self.scan.views()
    }

    pub fn grid(&self) -> &VoxelGrid<G> {
        self.scan.grid()
    }

    pub fn coverage_estimate(&self) -> f32 {
        self.scan.coverage_estimate()
    }

    /// The vehicle is up: fly the initial views, then plan.
    pub fn begin<C: Clock>(&mut self, launch: Vec3, at: &Now<'_, C>, out: &mut Vec<ViewStep>) {
        self.launch = Some(launch);
        self.pending = initial_views(at.cfg, launch).into();
        self.deferred.clear();
        self.approaches_to_first = 0;
        self.planned_while_waiting = 0;
        self.next_view(at, out);
    }

    /// Advances a timed state (flying, waiting for a frame, holding).
    pub fn advance<C: Clock>(&mut self, at: &Now<'_, C>, out: &mut Vec<ViewStep>) {
        match self.state {
            ViewState::Idle => {}
            ViewState::Fly { since } => self.fly(since, at, out),
            ViewState::Capture {
                sent_at, attempts, ..
            } => {
                if self.pose_waiting(attempts, at, out) {
                    return;
                }
                if at.now.saturating_sub(sent_at).as_secs_f64() > at.cfg.timeouts.capture_s {
                    log::warn!("no depth frame within {:.1} s", at.cfg.timeouts.capture_s);
                    self.retry_capture(attempts, at, out);
                }
            }
            ViewState::Hold { until } => {
                if at.now >= until {
                    self.plan_next(at, out);
                }
            }
            ViewState::Plan { started } => self.poll_plan(started, at, out),
            ViewState::Fuse { .. } => self.fuse_more(at, out),
            ViewState::Return { since } => self.fly_home(since, at, out),
        }
    }

    /// The mission is cut short (a ground station's abort): it ends as the last view
    /// would, failed, with whatever the cycle was doing dropped.
    pub fn end_early<C: Clock>(
        &mut self,
        reason: String,
        at: &Now<'_, C>,
        out: &mut Vec<ViewStep>,
    ) {
        self.pending.clear();
        self.deferred.clear();
        self.transit = None;
        self.state = ViewState::Idle;
        self.end(false, reason, at, out);
    }

    /// Follows the current route toward `goal`, routing again from where the vehicle is
    /// when it has left it. False when no route is left.
    fn keep_on_route<C: Clock>(
        &mut self,
        goal: &Goal,
        at: &Now<'_, C>,
        out: &mut Vec<ViewStep>,
    ) -> bool {
        let Some(here) = at.tel.position.map(|p| p.enu) else {
            return true;
        };
        let off = self
            .transit
            .as_ref()
            .map_or(0.0, |(r, f)| f.off_route(r, &here));
        if off <= OFF_ROUTE_M {
            self.follow(&here, at, out);
            return true;
        }
        self.counts.route_replans += 1;
        log::warn!("{off:.2} m off the route: routing again from here");
        match self.plan_route(&here, &goal.position, at) {
            Ok(route) => {
                self.start_route(route, &here, at, out);
                true
            }
            Err(why) => {
                log::warn!("{why}");
                self.transit = None;
                false
            }
        }
    }

    /// The next configured view, else a deferred one a route now reaches, else a plan.
    fn next_view<C: Clock>(&mut self, at: &Now<'_, C>, out: &mut Vec<ViewStep>) {
        if let Some((vp, queued)) = self.pending.pop_front() {
            return self.go_to(vp, queued, at, out);
        }
        if let Some(here) = at.tel.position.map(|p| p.enu) {
            let reached = (0..self.deferred.len()).find(|&i| {
                let p = self.deferred[i].position;
                at.cfg
                    .safety
                    .limits
                    .confine(&p)
                    .is_some_and(|p| self.plan_route(&here, &p, at).is_ok())
            });
            if let Some(i) = reached {
                let vp = self.deferred.remove(i);
                if i == 0 {
                    self.approaches_to_first = 0;
                    self.planned_while_waiting = 0;
                }
                log::info!("a route now reaches a configured view deferred earlier");
                return self.go_to(vp, Queued::Yes, at, out);
            }
            if self.approach(&here, at, out) {
                return;
            }
        }
        self.plan_next(at, out);
    }

    fn go_to<C: Clock>(
        &mut self,
        vp: Viewpoint,
        queued: Queued,
        at: &Now<'_, C>,
        out: &mut Vec<ViewStep>,
    ) {
        let Some(position) = at.cfg.safety.limits.confine(&vp.position) else {
            log::warn!("viewpoint is not finite: holding");
            self.hold_for_replan("viewpoint not finite".into(), at, out);
            return;
        };
        let Ok(pose) = CameraPose::look_at(position, vp.look_at) else {
            self.hold_for_replan("viewpoint gives no camera pose".into(), at, out);
            return;
        };
        let Some(here) = at.tel.position.map(|p| p.enu) else {
            self.hold_for_replan("no vehicle position to route from".into(), at, out);
            return;
        };
        let route = match self.plan_route(&here, &position, at) {
            Ok(r) => r,
            Err(why) if self.scan.views() == 0 && vp.position != here => {
                // Nothing is seen yet, so nothing is reachable: the first capture is
                // from where the vehicle is (the takeoff's own climb), looking where the
                // view looks; the view is flown after it, if a route then reaches it.
                log::info!("view 1: {why}; nothing seen yet, capturing from here first");
                self.pending.push_front((vp, queued));
                let here_view = Viewpoint {
                    position: here,
                    look_at: vp.look_at,
                };
                return self.go_to(here_view, Queued::No, at, out);
            }
            Err(why) if queued == Queued::Yes => {
                // A configured view no route reaches yet (behind the object, say) waits
                // until what the next views see opens one; the planners fly meanwhile.
                log::warn!(
                    "view {}: {why}; the configured view waits until a route reaches it",
                    self.scan.views() + 1
                );
                self.deferred.push(vp);
                return self.next_view(at, out);
            }
            Err(why) => {
                self.counts.unreachable_views += 1;
                log::warn!("view {}: {why}", self.scan.views() + 1);
                // A planned view is planned again (the planners choose only reachable
                // views: the grid or the vehicle moved since).
                return self.hold_for_replan(why, at, out);
            }
        };
        log::info!(
            "view {}: flying to ({:.2}, {:.2}, {:.2}) yaw {:.1} pitch {:.1}, route {:.1} m in {} legs",
            self.scan.views() + 1,
            position.x,
            position.y,
            position.z,
            pose.yaw.to_degrees(),
            pose.pitch.to_degrees(),
            route.length(),
            route.legs()
        );
        // A view is flown: the planning rounds that failed in a row are over.
        self.plan_failures_in_row = 0;
        self.counts.route_m += f64::from(route.length());
        self.goal = Some(Goal {
            position,
            yaw: pose.yaw,
            pitch: pose.pitch,
        });
        self.start_route(route, &here, at, out);
        self.last_gimbal_sent = None;
        self.state = ViewState::Fly { since: at.now };
    }

    /// The route from `here` to `goal`: collision-free through known-free space, or, with
    /// the test switch `planner.transit = "straight"`, the straight line.
    fn plan_route<C: Clock>(
        &mut self,
        here: &Vec3,
        goal: &Vec3,
        at: &Now<'_, C>,
    ) -> Result<Route, String> {
        // A goal within the settle tolerance is a hover, not a transit: the body is
        // already there (the first view, at the takeoff point, before anything is seen).
        if (goal - here).norm() <= at.cfg.settle.position_m {
            return Ok(Route::direct(*here, *goal));
        }
        match at.cfg.planner.transit {
            Transit::Straight => Ok(Route::direct(*here, *goal)),
            Transit::Route => self
                .scan
                .route(at.cfg, here, goal)
                .map_err(|e| format!("no route to the view: {e}")),
        }
    }

    fn start_route<C: Clock>(
        &mut self,
        route: Route,
        here: &Vec3,
        at: &Now<'_, C>,
        out: &mut Vec<ViewStep>,
    ) {
        out.push(ViewStep::Route(Box::new(route.clone())));
        self.transit = Some((route, Follower::default()));
        self.last_target = None;
        self.follow(here, at, out);
    }

    /// The next target on the route for a vehicle at `here`.
    fn follow<C: Clock>(&mut self, here: &Vec3, at: &Now<'_, C>, out: &mut Vec<ViewStep>) {
        let (Some((route, follower)), Some(goal)) = (self.transit.as_mut(), self.goal) else {
            return;
        };
        let lookahead = at.cfg.safety.limits.max_step();
        let target = follower.carrot(route, here, lookahead, at.cfg.settle.position_m);
        if self.last_target != Some(target) {
            self.last_target = Some(target);
            out.push(ViewStep::Target {
                position: target,
                yaw: goal.yaw,
            });
        }
    }

    fn fly<C: Clock>(&mut self, since: Duration, at: &Now<'_, C>, out: &mut Vec<ViewStep>) {
        let Some(goal) = self.goal else { return };
        if !self.keep_on_route(&goal, at, out) {
            return self.hold_for_replan("no route from where the vehicle strayed".into(), at, out);
        }
        if self
            .last_gimbal_sent
            .is_none_or(|t| at.now.saturating_sub(t) >= GIMBAL_INTERVAL)
        {
            self.last_gimbal_sent = Some(at.now);
            out.push(ViewStep::Gimbal { pitch: goal.pitch });
        }
        if self.settled(&goal, at) {
            self.request_capture(0, at, out);
        } else if at.now.saturating_sub(since).as_secs_f64() > at.cfg.timeouts.fly_s {
            self.counts.unsettled_captures += 1;
            log::warn!(
                "viewpoint not settled within {:.0} s: capturing from here",
                at.cfg.timeouts.fly_s
            );
            self.request_capture(0, at, out);
        }
    }

    fn settled<C: Clock>(&mut self, goal: &Goal, at: &Now<'_, C>) -> bool {
        let s = &at.cfg.settle;
        let Some(p) = at.tel.position else {
            return false;
        };
        if at.now.saturating_sub(p.received).as_secs_f64() > at.cfg.timeouts.position_s {
            return false;
        }
        let Some(yaw) = at.tel.yaw else { return false };
        let gimbal_ok = match at.tel.gimbal {
            Some((t, pitch)) if at.now.saturating_sub(t) <= Duration::from_secs(1) => {
                angle_error(pitch, goal.pitch) <= s.gimbal_pitch_deg.to_radians()
            }
            Some(_) => false,
            // No gimbal reports: a fixed mount's pitch is what it is; without one, the
            // capture is refused (`pose_and_fuse`), so waiting for a pitch gains nothing.
            None => {
                if !self.warned_no_gimbal {
                    self.warned_no_gimbal = true;
                    match at.cfg.camera.fixed_pitch {
                        Some(p) => log::info!(
                            "no GIMBAL_DEVICE_ATTITUDE_STATUS: the camera's fixed mount, {:.1} degrees",
                            p.to_degrees()
                        ),
                        None => log::warn!(
                            "no GIMBAL_DEVICE_ATTITUDE_STATUS and no camera.fixed_pitch_deg: captures will be refused"
                        ),
                    }
                }
                true
            }
        };
        (p.enu - goal.position).norm() <= s.position_m
            && angle_error(yaw, goal.yaw) <= s.yaw_deg.to_radians()
            && p.velocity.norm() <= s.speed_m_s
            && gimbal_ok
    }
}

/// `text` logged at `level` and recorded as an event: what is read live and what the
/// recording keeps say the same.
fn said(level: Level, text: String) -> ViewStep {
    match level {
        Level::Info => log::info!("{text}"),
        Level::Warning => log::warn!("{text}"),
        Level::Error => log::error!("{text}"),
    }
    ViewStep::Record(Record::Event { level, text })
}

fn angle_error(a: f32, b: f32) -> f32 {
    hestia_core::camera::wrap_angle(a - b).abs()
}

/// The views flown first: the configured ones (each waits for a route), else one over the
/// takeoff point looking at the scene centre 2 m above its floor (captured from where the takeoff left the vehicle,
/// and not flown again later).
fn initial_views(cfg: &Config, launch: Vec3) -> Vec<(Viewpoint, Queued)> {
    if !cfg.mission.initial_views.is_empty() {
        return cfg
            .mission
            .initial_views
            .iter()
            .map(|&vp| (vp, Queued::Yes))
            .collect();
    }
    let s = cfg.scene.bounds;
    let c = s.centre();
    let over_takeoff = Viewpoint {
        position: cfg.safety.takeoff_point(launch),
        look_at: Vec3::new(c.x, c.y, s.min.z + 2.0),
    };
    vec![(over_takeoff, Queued::No)]
}
