//! The one fallback path. Whatever planner flies, a plan that errors, overruns its time
//! budget or returns a viewpoint without a camera pose is replaced by `frontier`'s plan
//! of the same view; a planner that could not be built at start-up leaves `frontier`
//! flying alone. The firmware's mission, `hestia bench`, `hestia scan` and the tests all
//! plan through [`PlannerWithFallback`], so what the benchmark measures is what flies.

use std::time::Duration;

use hestia_core::planner::{Frontier, PlanContext, PlanError, Planner, Viewpoint};

use crate::clock::Clock;
use crate::planners::{self, BoxedPlanner, G, PlannerBuildError, PlannerName};

/// The fallback's seed is the mission's seed mixed with this, so it does not replay the
/// primary's random stream.
pub const FALLBACK_SEED_MIX: u64 = 0x5eed;

/// How a plan refused for overrunning its time budget is described (its reason starts so).
pub const OVER_BUDGET: &str = "over its time budget";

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

/// The primary planner with `frontier` behind it.
pub struct PlannerWithFallback {
    primary: Option<BoxedPlanner>,
    primary_name: PlannerName,
    /// `None` when the primary is `frontier` itself: nothing else to ask.
    fallback: Option<Frontier<G>>,
    fallbacks: usize,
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
            .finish_non_exhaustive()
    }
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
            primary,
            primary_name: name,
            fallback: needs_fallback.then(|| planners::frontier(0)),
            fallbacks: 0,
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

    /// The planner that flies: the primary's name, or `frontier` when it could not start.
    pub fn flying(&self) -> &'static str {
        match self.primary {
            Some(_) => self.primary_name.as_str(),
            None => PlannerName::Frontier.as_str(),
        }
    }

    /// Whether the primary planner started.
    pub fn has_primary(&self) -> bool {
        self.primary.is_some()
    }

    /// The last reason the primary's plan was not flown.
    pub fn last_error(&self) -> Option<&str> {
        self.last_error.as_deref()
    }

    /// Plans one view. With a `budget`, a plan slower than it (timed on `clock`) is
    /// discarded; `Err` says why no planner gave a viewpoint.
    pub fn plan_within<C: Clock + ?Sized>(
        &mut self,
        ctx: &PlanContext<'_, G>,
        clock: &C,
        budget: Option<Duration>,
    ) -> Result<Planned, String> {
        self.last_was_fallback = false;
        let why = match self.primary.as_deref_mut() {
            Some(p) => {
                let before = p.guarded();
                let r = timed(p, ctx, clock, budget);
                let guarded = p.guarded() > before;
                match r {
                    Ok(viewpoint) => {
                        return Ok(Planned {
                            viewpoint,
                            guarded,
                            fell_back: None,
                        });
                    }
                    Err(why) => why,
                }
            }
            None => "did not start".to_string(),
        };
        let Some(fallback) = self.fallback.as_mut() else {
            log::warn!("planner {} failed: {why}", self.primary_name);
            return Err(why);
        };
        if self.primary.is_some() {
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
    match r {
        _ if budget.is_some_and(|b| took > b) => Err(format!(
            "{OVER_BUDGET} ({:.3} s > {:.3} s)",
            took.as_secs_f64(),
            budget.unwrap_or_default().as_secs_f64()
        )),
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
        self.primary.as_ref().map_or(0, |p| p.guarded())
    }

    fn considered(&self) -> &[Viewpoint] {
        match (&self.primary, &self.fallback) {
            (Some(_), Some(f)) if self.last_was_fallback => f.considered(),
            (Some(p), _) => p.considered(),
            (None, Some(f)) => f.considered(),
            (None, None) => &[],
        }
    }

    fn plan(&mut self, ctx: &PlanContext<'_, G>) -> Result<Viewpoint, PlanError> {
        self.plan_within(ctx, &Untimed, None)
            .map(|p| p.viewpoint)
            .map_err(PlanError::failed)
    }

    fn reset(&mut self, seed: u64) {
        let fallback_seed = match self.primary.as_mut() {
            Some(p) => {
                p.reset(seed);
                seed ^ FALLBACK_SEED_MIX
            }
            // Frontier flies the whole mission: it gets the mission's seed, as if chosen.
            None => seed,
        };
        if let Some(f) = self.fallback.as_mut() {
            f.reset(fallback_seed);
        }
    }
}
