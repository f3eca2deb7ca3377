//! The primary planner on a thread of its own, so a slow plan (a large model, a slow
//! CPU, a planner bug) never holds the flight loop: the loop hands the planner and an
//! owned copy of the planning context over, keeps streaming setpoints, and at the
//! deadline flies the fallback's plan instead (see [`super::PlannerWithFallback`]).
//! The same thread can first build the planner (load and optimise a model), so a mission
//! starts without waiting for it ([`super::PlannerWithFallback::building`]).

use std::sync::{Arc, mpsc};

use hestia_core::camera::Intrinsics;
use hestia_core::limits::FlightLimits;
use hestia_core::planner::{ImageView, PlanContext, PlanError, Viewpoint};
use hestia_core::route::Reach;
use hestia_core::{CameraPose, VoxelGrid};

use crate::planners::{BoxedPlanner, G, PlannerBuildError};

/// What builds a planner, on its thread.
pub(super) type BuildFn = Box<dyn FnOnce() -> Result<BoxedPlanner, PlannerBuildError> + Send>;

/// A [`PlanContext`] that owns what it refers to (the grid is copied, 48 kB, and the
/// route search, 136 kB; the image is shared), so it can cross to the worker while the loop goes on.
#[derive(Debug, Clone)]
pub struct Snapshot {
    grid: Box<VoxelGrid<G>>,
    pose: CameraPose,
    limits: FlightLimits,
    intrinsics: Intrinsics,
    views_taken: usize,
    budget: usize,
    image: Option<(usize, usize, Arc<[f32]>)>,
    reach: Box<Reach<G>>,
}

impl Snapshot {
    /// `ctx` as owned values; `image`, when it is the buffer `ctx.image` views, is
    /// shared rather than copied.
    pub fn of(ctx: &PlanContext<'_, G>, image: Option<Arc<[f32]>>) -> Self {
        let image = ctx.image.as_ref().map(|v| {
            let data = image
                .filter(|a| std::ptr::eq(a.as_ptr(), v.data.as_ptr()) && a.len() == v.data.len())
                .unwrap_or_else(|| v.data.into());
            (v.width, v.height, data)
        });
        Self {
            grid: Box::new(ctx.grid.clone()),
            pose: ctx.pose,
            limits: ctx.limits,
            intrinsics: ctx.intrinsics,
            views_taken: ctx.views_taken,
            budget: ctx.budget,
            image,
            reach: Box::new(ctx.reach.clone()),
        }
    }

    /// The context again, equal field for field to the one it was taken of.
    pub fn context(&self) -> PlanContext<'_, G> {
        PlanContext {
            grid: &self.grid,
            pose: self.pose,
            limits: self.limits,
            intrinsics: self.intrinsics,
            views_taken: self.views_taken,
            budget: self.budget,
            image: self.image.as_ref().map(|(width, height, data)| ImageView {
                width: *width,
                height: *height,
                data,
            }),
            reach: &self.reach,
        }
    }
}

struct Job {
    planner: BoxedPlanner,
    snapshot: Snapshot,
}

/// What the thread is handed.
enum Work {
    /// Build the planner (its answer comes to [`PlanWorker::poll_built`]).
    Build(BuildFn),
    /// Plan with it (its answer comes to [`PlanWorker::poll`]).
    Plan(Job),
}

/// The planner back from the worker, with its plan.
pub(super) struct Answer {
    pub planner: BoxedPlanner,
    pub result: Result<Viewpoint, PlanError>,
    /// Its repeated-view guard refused its first choice.
    pub guarded: bool,
}

/// What the worker has for the loop.
pub(super) enum Poll {
    /// The plan (and the planner) are back.
    Answer(Answer),
    /// Still planning.
    Waiting,
    /// The thread is gone (a planner panicked), and the planner with it.
    Gone,
}

/// What the worker has for the loop of a build it was handed.
pub(super) enum Build {
    /// Built, or why not.
    Done(Result<BoxedPlanner, PlannerBuildError>),
    /// Still building.
    Building,
    /// The thread is gone (the build panicked).
    Gone,
}

/// One long-lived thread that plans whatever it is handed, one job at a time.
pub(super) struct PlanWorker {
    jobs: mpsc::Sender<Work>,
    answers: mpsc::Receiver<Answer>,
    built: mpsc::Receiver<Result<BoxedPlanner, PlannerBuildError>>,
}

impl PlanWorker {
    /// Starts the thread, called `name`.
    pub fn spawn(name: &str) -> std::io::Result<Self> {
        let (jobs, job_rx) = mpsc::channel::<Work>();
        let (answer_tx, answers) = mpsc::channel();
        let (built_tx, built) = mpsc::channel();
        let label = name.to_string();
        std::thread::Builder::new()
            .name(name.into())
            .spawn(move || {
                crate::priority::lower_this_thread(&label);
                // Ends when the loop drops its sender (the mission is over).
                for work in job_rx {
                    let (mut planner, snapshot) = match work {
                        Work::Build(build) => {
                            if built_tx.send(build()).is_err() {
                                break;
                            }
                            continue;
                        }
                        Work::Plan(Job { planner, snapshot }) => (planner, snapshot),
                    };
                    let before = planner.guarded();
                    let result = super::plan_checked(planner.as_mut(), &snapshot.context());
                    let guarded = planner.guarded() > before;
                    let answer = Answer {
                        planner,
                        result,
                        guarded,
                    };
                    if answer_tx.send(answer).is_err() {
                        break;
                    }
                }
            })?;
        Ok(Self {
            jobs,
            answers,
            built,
        })
    }

    /// Hands `planner` a job; `Err` gives the planner back when the thread is gone.
    pub fn send(&self, planner: BoxedPlanner, snapshot: Snapshot) -> Result<(), BoxedPlanner> {
        self.jobs
            .send(Work::Plan(Job { planner, snapshot }))
            .map_err(|e| match e.0 {
                Work::Plan(job) => job.planner,
                Work::Build(_) => unreachable!("a plan was sent"),
            })
    }

    /// Hands the thread a planner to build; `Err` gives the builder back when the thread
    /// is gone.
    pub fn build(&self, build: BuildFn) -> Result<(), BuildFn> {
        self.jobs.send(Work::Build(build)).map_err(|e| match e.0 {
            Work::Build(build) => build,
            Work::Plan(_) => unreachable!("a build was sent"),
        })
    }

    /// The planner handed to [`Self::build`], if it is built.
    pub fn poll_built(&self) -> Build {
        match self.built.try_recv() {
            Ok(r) => Build::Done(r),
            Err(mpsc::TryRecvError::Empty) => Build::Building,
            Err(mpsc::TryRecvError::Disconnected) => Build::Gone,
        }
    }

    /// The answer, if it has come.
    pub fn poll(&self) -> Poll {
        match self.answers.try_recv() {
            Ok(a) => Poll::Answer(a),
            Err(mpsc::TryRecvError::Empty) => Poll::Waiting,
            Err(mpsc::TryRecvError::Disconnected) => Poll::Gone,
        }
    }
}

impl std::fmt::Debug for PlanWorker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlanWorker").finish_non_exhaustive()
    }
}
