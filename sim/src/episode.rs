//! One evaluation episode: the protocol's first view, then `budget - 1` views chosen by
//! a planner, with every figure the benchmark reports recorded per view.
//!
//! The benchmark, `hestia scan` and the trainer's evaluation all run episodes through
//! here, so a number means the same thing wherever it is printed.

use std::time::Instant;

use hestia_core::planner::{ImageView, PlanContext, PlanError, Planner};
use hestia_core::{CameraPose, DEFAULT_G};
use serde::{Deserialize, Serialize};

use crate::env::{EnvError, EvalEnv};

/// One view of an episode.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ViewRecord {
    /// 1-based image index.
    pub view: usize,
    /// Voxel coverage ratio, percent.
    pub voxel_cr: f32,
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
}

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
}

/// What an episode produced: the views it completed (even when it stopped early) and
/// the Chamfer distance at its last view.
#[derive(Debug)]
pub struct EpisodeOutcome {
    /// Views in order.
    pub views: Vec<ViewRecord>,
    /// Chamfer distance after the last view, cm.
    pub cd_cm: Option<f32>,
    /// Set when the episode stopped before its budget.
    pub error: Option<EpisodeError>,
}

fn pose_array(p: &CameraPose) -> [f32; 5] {
    [p.position.x, p.position.y, p.position.z, p.yaw, p.pitch]
}

/// Runs one episode on the object `env` was reset to (`EvalEnv::reset_eval`), calling
/// `on_view` after each view (progress output). Point CR is measured at every view,
/// CD at the end.
pub fn run_episode(
    env: &mut EvalEnv<DEFAULT_G>,
    planner: &mut dyn Planner<DEFAULT_G>,
    seed: u64,
    mut on_view: impl FnMut(&ViewRecord),
) -> EpisodeOutcome {
    planner.reset(seed);
    let mut views = Vec::with_capacity(env.budget());
    let mut record =
        |env: &mut EvalEnv<DEFAULT_G>, pose: &CameraPose, plan_ms: f64| -> Result<(), EnvError> {
            let stats = env.capture(pose)?;
            let v = ViewRecord {
                view: stats.view,
                voxel_cr: stats.voxel_cr * 100.0,
                face_cr: stats.face_cr * 100.0,
                point_cr: env.point_cr() * 100.0,
                plan_ms,
                pose: pose_array(pose),
                collided: stats.collided,
            };
            on_view(&v);
            views.push(v);
            Ok(())
        };
    let first = match env.start_pose() {
        Ok(p) => p,
        Err(e) => {
            return EpisodeOutcome {
                views,
                cd_cm: None,
                error: Some(e.into()),
            };
        }
    };
    let mut pose = first;
    let mut error = record(env, &pose, 0.0).err().map(EpisodeError::from);
    while error.is_none() && !env.done() {
        let limits = match env.limits() {
            Ok(l) => l,
            Err(e) => {
                error = Some(e.into());
                break;
            }
        };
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
        };
        let t = Instant::now();
        let planned = planner.plan(&ctx);
        let plan_ms = t.elapsed().as_secs_f64() * 1e3;
        match planned.and_then(|vp| vp.pose().map_err(|_| PlanError::NotFinite)) {
            Ok(next) => {
                pose = next;
                error = record(env, &pose, plan_ms).err().map(EpisodeError::from);
            }
            Err(e) => {
                error = Some(EpisodeError::Planner {
                    planner: planner.name(),
                    view: env.views() + 1,
                    error: e,
                })
            }
        }
    }
    let cd_cm = env.metrics().ok().and_then(|m| m.cd_cm);
    EpisodeOutcome {
        views,
        cd_cm,
        error,
    }
}
