//! One evaluation episode: the protocol's first view, then `budget - 1` views chosen by
//! a planner, with every figure the benchmark reports recorded per view.
//!
//! The benchmark, `hestia scan` and the trainer's evaluation all run episodes through
//! here, so a number means the same thing wherever it is printed.
//!
//! Each planned view is reached by a transit: the route `Reach::route` gives from the
//! vehicle to the chosen viewpoint, on the same `Reach` the planner was given (its first
//! point is the previous view's position, its last the new one's). The route is recorded
//! with its check against the ground-truth mesh ([`crate::transit`]): the legs crossing
//! the object, the closest approach, and whether the body would touch (a crash). A
//! viewpoint the `Reach` has no route to stops the episode ([`EpisodeError::Route`]).

use std::time::Instant;

use hestia_core::planner::{
    ImageView, LOOK_AROUNDS_IN_ROW, PlanContext, PlanError, Planner, boxed_in, look_around,
};
use hestia_core::route::{Reach, RouteError};
use hestia_core::{CameraPose, DEFAULT_G};
use serde::{Deserialize, Serialize};

use crate::env::{EnvError, EvalEnv, ViewCost};
use crate::metrics::Chamfer;
use crate::recon::ReconScore;
use crate::transit::TransitCheck;

/// One view of an episode.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ViewRecord {
    /// 1-based image index.
    pub view: usize,
    /// Headline CR on the evaluation grid, percent (`None`: the object has no counted
    /// cell).
    pub cr: Option<f32>,
    /// CR on the planner's 1 m grid, percent.
    pub cr_1m: f32,
    /// Face coverage ratio, percent.
    pub face_cr: f32,
    /// Point coverage at 0.1 m, percent.
    pub point_cr: f32,
    /// Time the planner took to choose this view, ms (0 for the fixed first view).
    pub plan_ms: f64,
    /// Camera pose `[x, y, z, yaw, pitch]` (ENU metres, radians).
    pub pose: [f32; 5],
    /// The pose lies in the ground-truth collision set (reported, not enforced).
    pub collided: bool,
    /// Within 0.5 m and 10 degrees of an earlier view (`hestia_core::planner::repeats`).
    pub repeat: bool,
    /// The planner's fallback chose this view.
    pub fallback: bool,
    /// The planner's repeated-view guard refused its first choice for this view.
    #[serde(default)]
    pub guarded: bool,
    /// The scan had stalled, so the planner's fallback chose this view (not a failure).
    #[serde(default)]
    pub stalled: bool,
    /// Where the view's time went.
    pub cost: ViewCost,
    /// The route flown to this view (scene frame, metres): the previous view's position
    /// first, this view's last. Empty for the first view (no transit).
    #[serde(default)]
    pub route: Vec<[f32; 3]>,
    /// The route's length, m (0 for the first view).
    #[serde(default)]
    pub route_m: f32,
    /// Legs of the route that cross the object's surface (ground-truth mesh).
    #[serde(default)]
    pub crossings: u32,
    /// The route's closest approach to the object's surface, m (`None` for the first
    /// view, which has no transit).
    #[serde(default)]
    pub closest_m: Option<f32>,
    /// The closest approach is below the vehicle's body radius.
    #[serde(default)]
    pub crash: bool,
    /// The straight line from the previous view to this one crosses the object: a
    /// vehicle flying straight would have flown into it (measured, never flown).
    #[serde(default)]
    pub straight_crosses: bool,
    /// The H this view was planned under: the schedule's, or the safe box's top when
    /// nothing under the schedule's was reachable (`planner::reachable_limits`); `None`
    /// for the first view.
    #[serde(default)]
    pub max_height: Option<f32>,
    /// No planner gave a view, so this one was taken from where the vehicle was, looking
    /// where the most unknown space near it could be seen (`planner::look_around`).
    #[serde(default)]
    pub look_around: bool,
    /// The reconstruction's score after this view ([`crate::recon`]), at the
    /// [`CHECKPOINTS`] and at an episode's last view; `None` elsewhere and without a
    /// reconstruction.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recon: Option<ReconScore>,
}

/// The views at which the benchmark reports every metric, and the reconstruction is
/// scored.
pub const CHECKPOINTS: [usize; 3] = [5, 15, 30];

/// The view at which Chamfer distance is measured (the reference's last view).
pub const CHAMFER_VIEW: usize = 30;

/// Why an episode stopped early.
#[derive(Debug, thiserror::Error)]
pub enum EpisodeError {
    /// The environment refused (bad pose, render failure...).
    #[error("environment: {0}")]
    Env(#[from] EnvError),
    /// The planner gave no viewpoint.
    #[error("planner {planner} at view {view}: {error}")]
    Planner {
        /// Planner name.
        planner: &'static str,
        /// The view it was asked for (1-based).
        view: usize,
        /// What it said.
        error: PlanError,
    },
    /// The planner chose a viewpoint its round's `Reach` has no route to (a planner bug:
    /// planners choose only what the `Reach` reaches).
    #[error("planner {planner} at view {view}: no route to its viewpoint {position:?}: {error}")]
    Route {
        /// Planner name.
        planner: &'static str,
        /// The view it chose (1-based).
        view: usize,
        /// The viewpoint it chose (scene frame).
        position: [f32; 3],
        /// Why the route was refused.
        error: RouteError,
    },
}

/// The route flown to a view, with its check.
#[derive(Debug, Clone, Default)]
struct Transit {
    route: Vec<[f32; 3]>,
    check: TransitCheck,
    /// The H the view was planned under.
    max_height: Option<f32>,
    /// A turn in place, not a planned view.
    look_around: bool,
}

/// What an episode produced: the views it completed (even when it stopped early) and
/// the Chamfer distance at view [`CHAMFER_VIEW`] (or at its last view, if it ended
/// sooner).
#[derive(Debug)]
pub struct EpisodeOutcome {
    /// Views in order.
    pub views: Vec<ViewRecord>,
    /// Chamfer distance and the view it was measured at.
    pub chamfer: Option<(usize, Chamfer)>,
    /// Time the Chamfer pass took, ms.
    pub chamfer_ms: f64,
    /// Set when the episode stopped before its budget.
    pub error: Option<EpisodeError>,
}

fn pose_array(p: &CameraPose) -> [f32; 5] {
    [p.position.x, p.position.y, p.position.z, p.yaw, p.pitch]
}

/// Runs one episode on the object `env` was reset to (`EvalEnv::reset_eval`), calling
/// `on_view` after each view (progress output).
pub fn run_episode(
    env: &mut EvalEnv<DEFAULT_G>,
    planner: &mut dyn Planner<DEFAULT_G>,
    seed: u64,
    mut on_view: impl FnMut(&ViewRecord),
) -> EpisodeOutcome {
    planner.reset(seed);
    let mut views = Vec::with_capacity(env.budget());
    let mut poses: Vec<CameraPose> = Vec::with_capacity(env.budget());
    let mut chamfer = None;
    let mut chamfer_ms = 0.0;
    let mut record = |env: &mut EvalEnv<DEFAULT_G>,
                      poses: &mut Vec<CameraPose>,
                      pose: &CameraPose,
                      plan_ms: f64,
                      (fallback, guarded, stalled): (bool, bool, bool),
                      transit: Transit|
     -> Result<(), EnvError> {
        let stats = env.capture(pose)?;
        let f = stats.figures;
        let mut v = ViewRecord {
            view: stats.view,
            cr: f.cr,
            cr_1m: f.cr_1m,
            face_cr: f.face_cr,
            point_cr: f.point_cr,
            plan_ms,
            pose: pose_array(pose),
            collided: stats.collided,
            repeat: hestia_core::planner::repeats(poses, &pose.position, &pose.forward()),
            fallback,
            guarded,
            stalled,
            cost: stats.cost,
            route: transit.route,
            route_m: transit.check.length_m,
            crossings: transit.check.crossings,
            closest_m: transit.check.closest_m,
            crash: transit.check.crash,
            straight_crosses: transit.check.straight_crosses,
            max_height: transit.max_height,
            look_around: transit.look_around,
            recon: None,
        };
        if CHECKPOINTS.contains(&v.view) {
            let t = Instant::now();
            v.recon = env.recon_score();
            v.cost.recon_ms += t.elapsed().as_secs_f64() * 1e3;
        }
        poses.push(*pose);
        if v.view == CHAMFER_VIEW {
            let t = Instant::now();
            chamfer = env.chamfer().map(|c| (v.view, c));
            chamfer_ms = t.elapsed().as_secs_f64() * 1e3;
        }
        on_view(&v);
        views.push(v);
        Ok(())
    };
    let first = match env.start_pose() {
        Ok(p) => p,
        Err(e) => {
            return EpisodeOutcome {
                views,
                chamfer: None,
                chamfer_ms: 0.0,
                error: Some(e.into()),
            };
        }
    };
    let mut pose = first;
    let mut look_arounds = 0;
    let mut reach = Box::new(Reach::<DEFAULT_G>::new(*env.grid().scene()));
    let mut error = record(
        env,
        &mut poses,
        &pose,
        0.0,
        (false, false, false),
        Transit::default(),
    )
    .err()
    .map(EpisodeError::from);
    while error.is_none() && !env.done() {
        let limits = match env.limits() {
            Ok(l) => l,
            Err(e) => {
                error = Some(e.into());
                break;
            }
        };
        reach.compute(env.grid(), &limits, env.inflation(), &pose.position);
        let limits = hestia_core::planner::reachable_limits(env.grid(), &limits, &reach);
        let ctx = PlanContext {
            grid: env.grid(),
            pose,
            limits,
            intrinsics: env.config().camera,
            views_taken: env.views(),
            budget: env.budget(),
            image: Some(ImageView {
                width: env.frame().width as usize,
                height: env.frame().height as usize,
                data: &env.frame().gray,
            }),
            reach: &reach,
        };
        let (fallbacks, guarded, stalls) =
            (planner.fallbacks(), planner.guarded(), planner.stalls());
        // Boxed in, the vehicle turns in place instead of asking the planner, as onboard.
        let boxed = (look_arounds < LOOK_AROUNDS_IN_ROW)
            .then(|| {
                boxed_in(
                    env.grid(),
                    &reach,
                    &pose.position,
                    &env.config().camera,
                    &poses,
                )
            })
            .flatten();
        let t = Instant::now();
        let planned = boxed.map_or_else(|| planner.plan(&ctx), Ok);
        let plan_ms = t.elapsed().as_secs_f64() * 1e3;
        let flags = (
            planner.fallbacks() > fallbacks,
            planner.guarded() > guarded,
            planner.stalls() > stalls,
        );
        let turn = |t: CameraPose| (t, vec![t.position; 2], true);
        // The view flown to, its route, and whether it is a turn in place: with no view
        // from the planner, the vehicle turns toward the unseen space nearby, as it does
        // onboard, before giving up.
        let flight = match planned.and_then(|vp| vp.pose().map_err(|_| PlanError::NotFinite)) {
            Ok(turned) if boxed.is_some() => Ok(turn(turned)),
            Ok(next) => reach
                .route(&next.position)
                .map(|r| (next, r.points().to_vec(), false))
                .map_err(|e| {
                    let p = next.position;
                    EpisodeError::Route {
                        planner: planner.name(),
                        view: env.views() + 1,
                        position: [p.x, p.y, p.z],
                        error: e,
                    }
                }),
            Err(e) => (look_arounds < LOOK_AROUNDS_IN_ROW)
                .then(|| look_around(env.grid(), &pose.position, &env.config().camera, &poses))
                .flatten()
                .and_then(|vp| vp.pose().ok())
                .map(turn)
                .ok_or(EpisodeError::Planner {
                    planner: planner.name(),
                    view: env.views() + 1,
                    error: e,
                }),
        };
        match flight {
            Ok((next, points, turn)) => {
                look_arounds = if turn { look_arounds + 1 } else { 0 };
                error = env
                    .check_transit(&points)
                    .and_then(|check| {
                        let transit = Transit {
                            route: points.iter().map(|p| [p.x, p.y, p.z]).collect(),
                            check,
                            max_height: Some(limits.max_height),
                            look_around: turn,
                        };
                        pose = next;
                        record(env, &mut poses, &pose, plan_ms, flags, transit)
                    })
                    .err()
                    .map(EpisodeError::from);
            }
            Err(e) => error = Some(e),
        }
    }
    let last = env.views();
    // An episode that stopped early, or a budget off the checkpoints: its last view is
    // scored too, so every checkpoint has a value to hold.
    if let Some(v) = views.last_mut().filter(|v| v.recon.is_none()) {
        let t = Instant::now();
        v.recon = env.recon_score();
        v.cost.recon_ms += t.elapsed().as_secs_f64() * 1e3;
    }
    if chamfer.is_none() && last < CHAMFER_VIEW {
        let t = Instant::now();
        chamfer = env.chamfer().map(|c| (last, c));
        chamfer_ms = t.elapsed().as_secs_f64() * 1e3;
    }
    EpisodeOutcome {
        views,
        chamfer,
        chamfer_ms,
        error,
    }
}
