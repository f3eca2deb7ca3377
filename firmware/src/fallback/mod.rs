//! The one fallback path. Whatever planner flies, a plan that errors, overruns its time
//! budget or returns a viewpoint without a camera pose is replaced by `frontier`'s plan
//! of the same view; a planner that could not be built at start-up leaves `frontier`
//! flying alone. The firmware's mission, `hestia bench`, `hestia scan` and the tests all
//! plan through [`PlannerWithFallback`], so what the benchmark measures is what flies.

mod worker;

use std::sync::Arc;
use std::time::Duration;

use hestia_core::planner::{Frontier, PlanContext, PlanError, Planner, Viewpoint};

use crate::clock::Clock;
use crate::planners::{self, BoxedPlanner, G, PlannerBuildError, PlannerName};
pub use worker::Snapshot;
use worker::{Answer, PlanWorker, Poll};

/// The fallback's seed is the mission's seed mixed with this, so it does not replay the
/// primary's random stream.
pub const FALLBACK_SEED_MIX: u64 = 0x5eed;

/// How a plan refused for overrunning its time budget is described (its reason starts so).
pub const OVER_BUDGET: &str = "over its time budget";

/// How a round is described whose primary was still busy with an abandoned plan (its
/// reason starts so): the primary did not plan it at all.
pub const PRIMARY_BUSY: &str = "still busy with an abandoned plan";

/// One view's plan.
#[derive(Debug, Clone, PartialEq)]
pub struct Planned {
    /// Where to fly and what to look at (finite, with a camera pose).
    pub viewpoint: Viewpoint,
    /// The primary's repeated-view guard refused its first choice.
    pub guarded: bool,
    /// Why the primary's plan was not flown (`None`: it was).
    pub fell_back: Option<String>,
}

/// Where the primary planner is.
enum Primary {
    /// Here, ready to plan.
    Ready(BoxedPlanner),
    /// On the worker thread, handed over at this time (the loop's clock).
    Away { sent_at: Duration, abandoned: bool },
    /// It could not be built, or its thread died with it (why).
    Lost(&'static str),
}

/// The primary planner with `frontier` behind it.
pub struct PlannerWithFallback {
    primary: Primary,
    primary_name: PlannerName,
    /// `None` when the primary is `frontier` itself: nothing else to ask.
    fallback: Option<Frontier<G>>,
    /// Plans the primary off the loop, when enabled ([`Self::on_worker`]).
    worker: Option<PlanWorker>,
    fallbacks: usize,
    /// The primary's guard count as of its last plan (it may be away).
    guarded: usize,
    last_error: Option<String>,
    /// The last plan came from the fallback (whose candidates [`Planner::considered`] shows).
    last_was_fallback: bool,
}

impl std::fmt::Debug for PlannerWithFallback {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlannerWithFallback")
            .field("flying", &self.flying())
            .field("fallbacks", &self.fallbacks)
            .field("last_error", &self.last_error)
            .field("worker", &self.worker.is_some())
            .finish_non_exhaustive()
    }
}

/// A round begun on the worker: the plan now, or later from [`PlannerWithFallback::poll`].
#[derive(Debug, Clone, PartialEq)]
pub enum Begun {
    /// Planned already (the fallback, or no worker).
    Done(Result<Planned, String>),
    /// The primary is planning on the worker.
    Waiting,
}

impl PlannerWithFallback {
    /// `primary` (called `name`) with a `frontier` fallback, both seeded from `seed`.
    pub fn new(name: PlannerName, primary: BoxedPlanner, seed: u64) -> Self {
        Self::assemble(name, Some(primary), None, seed)
    }

    /// The one constructor: a fallback unless the primary is `frontier` itself.
    fn assemble(
        name: PlannerName,
        primary: Option<BoxedPlanner>,
        last_error: Option<String>,
        seed: u64,
    ) -> Self {
        let needs_fallback = primary.is_none() || name != PlannerName::Frontier;
        let mut s = Self {
            primary: primary.map_or(Primary::Lost("did not start"), Primary::Ready),
            primary_name: name,
            fallback: needs_fallback.then(|| planners::frontier(0)),
            worker: None,
            fallbacks: 0,
            guarded: 0,
            last_error,
            last_was_fallback: false,
        };
        s.reset(seed);
        s
    }

    /// The planner start-up built, or, when building failed, `frontier` alone (the error
    /// is logged and kept as [`Self::last_error`]).
    pub fn start(
        name: PlannerName,
        built: Result<BoxedPlanner, PlannerBuildError>,
        seed: u64,
    ) -> Self {
        match built {
            Ok(p) => Self::new(name, p, seed),
            Err(e) => {
                log::error!("planner {name}: {e}; flying frontier instead");
                Self::assemble(name, None, Some(e.to_string()), seed)
            }
        }
    }

    /// Builds `name` (loading `model` for `policy`) and wraps it.
    pub fn build(name: PlannerName, seed: u64, model: Option<&std::path::Path>) -> Self {
        Self::start(name, planners::build(name, seed, model), seed)
    }

    /// From now on the primary plans on a worker thread ([`Self::begin`], [`Self::poll`]);
    /// when the thread cannot start, planning stays on the caller's (logged).
    pub fn on_worker(mut self) -> Self {
        match PlanWorker::spawn() {
            Ok(w) => self.worker = Some(w),
            Err(e) => log::error!("no planner thread ({e}): planning in the main loop"),
        }
        self
    }

    /// The planner that flies: the primary's name, or `frontier` when it could not start.
    pub fn flying(&self) -> &'static str {
        match self.primary {
            Primary::Lost(_) => PlannerName::Frontier.as_str(),
            _ => self.primary_name.as_str(),
        }
    }

    /// Whether the primary planner started (and its thread, if it has one, lives).
    pub fn has_primary(&self) -> bool {
        !matches!(self.primary, Primary::Lost(_))
    }

    /// The last reason the primary's plan was not flown.
    pub fn last_error(&self) -> Option<&str> {
        self.last_error.as_deref()
    }

    /// Plans one view here. With a `budget`, a plan slower than it (timed on `clock`) is
    /// discarded; `Err` says why no planner gave a viewpoint.
    pub fn plan_within<C: Clock + ?Sized>(
        &mut self,
        ctx: &PlanContext<'_, G>,
        clock: &C,
        budget: Option<Duration>,
    ) -> Result<Planned, String> {
        self.last_was_fallback = false;
        let why = match &mut self.primary {
            Primary::Ready(p) => {
                let before = p.guarded();
                let r = timed(p.as_mut(), ctx, clock, budget);
                self.guarded = p.guarded();
                match r {
                    Ok(viewpoint) => {
                        return Ok(Planned {
                            viewpoint,
                            guarded: self.guarded > before,
                            fell_back: None,
                        });
                    }
                    Err(why) => why,
                }
            }
            Primary::Away { .. } => PRIMARY_BUSY.to_string(),
            Primary::Lost(why) => why.to_string(),
        };
        self.fall_back(why, ctx, clock, budget)
    }

    /// Plans one view with the fallback alone, saying `why` (replays use it for the
    /// rounds the primary sat out).
    pub fn fall_back<C: Clock + ?Sized>(
        &mut self,
        why: String,
        ctx: &PlanContext<'_, G>,
        clock: &C,
        budget: Option<Duration>,
    ) -> Result<Planned, String> {
        self.last_was_fallback = false;
        let has_primary = self.has_primary();
        let Some(fallback) = self.fallback.as_mut() else {
            log::warn!("planner {} failed: {why}", self.primary_name);
            return Err(why);
        };
        if has_primary {
            log::warn!(
                "planner {} failed: {why}; falling back to frontier",
                self.primary_name
            );
        }
        self.fallbacks += 1;
        self.last_error = Some(why.clone());
        self.last_was_fallback = true;
        let viewpoint =
            timed(fallback, ctx, clock, budget).map_err(|e| format!("{why}; frontier: {e}"))?;
        Ok(Planned {
            viewpoint,
            guarded: false,
            fell_back: Some(why),
        })
    }

    /// Begins one view's plan: on the worker when there is one and the primary is free
    /// (then [`Self::poll`] gives it); otherwise it is planned now, as [`Self::plan_within`]
    /// would, except that a primary still busy with an abandoned plan sits the round out.
    /// `image` is the buffer `ctx.image` views.
    pub fn begin<C: Clock + ?Sized>(
        &mut self,
        ctx: &PlanContext<'_, G>,
        image: Option<Arc<[f32]>>,
        clock: &C,
        budget: Option<Duration>,
    ) -> Begun {
        self.collect_late();
        let Some(worker) = &self.worker else {
            return Begun::Done(self.plan_within(ctx, clock, budget));
        };
        let planner = match std::mem::replace(&mut self.primary, Primary::Lost("in transit")) {
            Primary::Ready(p) => p,
            other => {
                self.primary = other;
                return Begun::Done(self.plan_within(ctx, clock, budget));
            }
        };
        match worker.send(planner, Snapshot::of(ctx, image)) {
            Ok(()) => {
                self.primary = Primary::Away {
                    sent_at: clock.now(),
                    abandoned: false,
                };
                Begun::Waiting
            }
            Err(planner) => {
                log::error!("the planner thread is gone: planning in the main loop");
                self.worker = None;
                self.primary = Primary::Ready(planner);
                Begun::Done(self.plan_within(ctx, clock, budget))
            }
        }
    }

    /// The plan begun on the worker: `None` while the primary plans within `budget`;
    /// at the deadline the primary is abandoned (it comes back when it finishes) and the
    /// fallback plans `ctx`, which must be the context the round began with.
    pub fn poll<C: Clock + ?Sized>(
        &mut self,
        ctx: &PlanContext<'_, G>,
        clock: &C,
        budget: Option<Duration>,
    ) -> Option<Result<Planned, String>> {
        let Primary::Away {
            sent_at,
            abandoned: false,
        } = self.primary
        else {
            return None;
        };
        let worker = self.worker.as_ref()?;
        self.last_was_fallback = false;
        let why = match worker.poll() {
            Poll::Answer(a) => match self.welcome(a) {
                Ok(planned) => return Some(Ok(planned)),
                Err(why) => why,
            },
            Poll::Waiting => {
                let waited = clock.now().saturating_sub(sent_at);
                match budget {
                    Some(b) if waited > b => {
                        self.primary = Primary::Away {
                            sent_at,
                            abandoned: true,
                        };
                        format!(
                            "{OVER_BUDGET} (abandoned after {:.3} s > {:.3} s)",
                            waited.as_secs_f64(),
                            b.as_secs_f64()
                        )
                    }
                    _ => return None,
                }
            }
            Poll::Gone => self.lose_worker(),
        };
        Some(self.fall_back(why, ctx, clock, budget))
    }

    /// The primary is back: its plan, checked as [`timed`] checks one.
    fn welcome(&mut self, a: Answer) -> Result<Planned, String> {
        let Answer {
            planner,
            result,
            guarded,
        } = a;
        self.guarded = planner.guarded();
        self.primary = Primary::Ready(planner);
        checked(result).map(|viewpoint| Planned {
            viewpoint,
            guarded,
            fell_back: None,
        })
    }

    /// Takes the primary back if it has finished an abandoned plan (the plan is stale).
    fn collect_late(&mut self) {
        let (
            Primary::Away {
                abandoned: true, ..
            },
            Some(worker),
        ) = (&self.primary, &self.worker)
        else {
            return;
        };
        match worker.poll() {
            Poll::Answer(a) => {
                log::info!("planner {}: back from an abandoned plan", self.primary_name);
                let _stale = self.welcome(a);
            }
            Poll::Waiting => {}
            Poll::Gone => {
                self.lose_worker();
            }
        }
    }

    /// The worker thread died, and the primary with it: `frontier` flies from now on.
    fn lose_worker(&mut self) -> String {
        const WHY: &str = "died on its thread";
        log::error!(
            "planner {} {WHY}: flying frontier from now on",
            self.primary_name
        );
        self.worker = None;
        self.primary = Primary::Lost(WHY);
        WHY.to_string()
    }
}

/// One planner's plan, refused when over `budget` or without a camera pose.
fn timed<C: Clock + ?Sized>(
    planner: &mut dyn Planner<G>,
    ctx: &PlanContext<'_, G>,
    clock: &C,
    budget: Option<Duration>,
) -> Result<Viewpoint, String> {
    let t0 = clock.now();
    let r = planner.plan(ctx);
    let took = clock.now().saturating_sub(t0);
    match budget {
        Some(b) if took > b => Err(format!(
            "{OVER_BUDGET} ({:.3} s > {:.3} s)",
            took.as_secs_f64(),
            b.as_secs_f64()
        )),
        _ => checked(r),
    }
}

/// A plan as flown: an error, or a viewpoint with a camera pose.
fn checked(r: Result<Viewpoint, PlanError>) -> Result<Viewpoint, String> {
    match r {
        Ok(vp) if vp.pose().is_ok() => Ok(vp),
        Ok(_) => Err("returned a non-finite viewpoint".into()),
        Err(e) => Err(e.to_string()),
    }
}

/// A clock that never moves: planning without a time budget (benchmarks, replays) is
/// reproducible, and nothing is timed.
#[derive(Debug, Clone, Copy, Default)]
pub struct Untimed;

impl Clock for Untimed {
    fn now(&self) -> Duration {
        Duration::ZERO
    }
}

impl Planner<G> for PlannerWithFallback {
    fn name(&self) -> &'static str {
        self.flying()
    }

    fn fallbacks(&self) -> usize {
        self.fallbacks
    }

    fn guarded(&self) -> usize {
        self.guarded
    }

    fn considered(&self) -> &[Viewpoint] {
        match (&self.primary, &self.fallback) {
            (Primary::Ready(p), _) if !self.last_was_fallback => p.considered(),
            (_, Some(f)) => f.considered(),
            (Primary::Ready(p), None) => p.considered(),
            _ => &[],
        }
    }

    fn plan(&mut self, ctx: &PlanContext<'_, G>) -> Result<Viewpoint, PlanError> {
        self.plan_within(ctx, &Untimed, None)
            .map(|p| p.viewpoint)
            .map_err(PlanError::failed)
    }

    fn reset(&mut self, seed: u64) {
        let fallback_seed = match &mut self.primary {
            Primary::Ready(p) => {
                p.reset(seed);
                seed ^ FALLBACK_SEED_MIX
            }
            // A primary away on the worker keeps its state: this is a bug's only path.
            Primary::Away { .. } => seed ^ FALLBACK_SEED_MIX,
            // Frontier flies the whole mission: it gets the mission's seed, as if chosen.
            Primary::Lost(_) => seed,
        };
        if let Some(f) = self.fallback.as_mut() {
            f.reset(fallback_seed);
        }
    }
}

#[cfg(test)]
mod tests;
