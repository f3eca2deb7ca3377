//! The one fallback path. Whatever planner flies, a plan that errors, overruns its time
//! budget or returns a viewpoint without a camera pose is replaced by `frontier`'s plan
//! of the same view; a planner that could not be built at start-up leaves `frontier`
//! flying alone. A learned primary whose scan has stalled (`Progress::stalled`: its last
//! views each made little newly known) hands the next view to `frontier` too, which
//! scores what each view would newly see; it is counted apart ([`Planner::stalls`]), as
//! the primary did not fail. On the vehicle the primary is built on its own thread while the mission
//! takes off ([`PlannerWithFallback::build_on_worker`]); benchmarks, replays and most
//! tests build it here ([`PlannerWithFallback::build`]). The firmware's mission, `hestia
//! bench`, `hestia scan` and the tests all plan through [`PlannerWithFallback`], so what
//! the benchmark measures is what flies.

mod rounds;
mod worker;

use std::time::Duration;

use hestia_core::planner::{
    PlanContext, PlanError, Planner, Progress, STALL_MIN_OBSERVED, STALLED_VIEWS, Viewpoint,
};

use crate::clock::Clock;
use crate::planners::{self, BoxedPlanner, G, PlannerBuildError, PlannerName};
pub use rounds::Begun;
use rounds::{Round, Slot, Workers};
pub use worker::Snapshot;

/// The fallback's seed is the mission's seed mixed with this, so it does not replay the
/// primary's random stream.
pub const FALLBACK_SEED_MIX: u64 = 0x5eed;

/// How a plan refused for overrunning its time budget is described (its reason starts so).
pub const OVER_BUDGET: &str = "over its time budget";

/// How a round is described whose primary was still busy with an abandoned plan (its
/// reason starts so): the primary did not plan it at all.
pub const PRIMARY_BUSY: &str = "still busy with an abandoned plan";

/// How a round is described whose primary was still being built on its thread when the
/// round's budget ran out (its reason starts so).
pub const BUILDING: &str = "still being built";

/// How a round is described that a stalled scan handed to the fallback (its reason
/// starts so).
pub const STALLED: &str = "stalled";

/// Why a primary that could not be built plans no round.
const DID_NOT_START: &str = "did not start";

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
    primary: Slot,
    primary_name: PlannerName,
    /// `None` when the primary is `frontier` itself: nothing else to ask.
    fallback: Option<Slot>,
    /// Plan off the loop, when enabled ([`Self::on_worker`]).
    workers: Option<Workers>,
    round: Option<Round>,
    fallbacks: usize,
    /// The primary's guard count as of its last plan (it may be away).
    guarded: usize,
    last_error: Option<String>,
    /// The last plan came from the fallback (whose candidates [`Planner::considered`] shows).
    last_was_fallback: bool,
    /// What the last views added, for the stall rule (learned primaries only).
    progress: Option<Progress>,
    /// Views the stall rule handed to the fallback.
    stalls: usize,
}

impl std::fmt::Debug for PlannerWithFallback {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlannerWithFallback")
            .field("flying", &self.flying())
            .field("building", &self.building_primary())
            .field("fallbacks", &self.fallbacks)
            .field("last_error", &self.last_error)
            .field("on_threads", &self.workers.is_some())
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
        let frontier = || Slot::Ready(Box::new(planners::frontier(0)) as BoxedPlanner);
        let mut s = Self {
            primary: primary.map_or(Slot::Lost(DID_NOT_START), Slot::Ready),
            primary_name: name,
            fallback: needs_fallback.then(frontier),
            workers: None,
            round: None,
            fallbacks: 0,
            guarded: 0,
            last_error,
            last_was_fallback: false,
            // The classical planners are the benchmark's baselines, flown as they are.
            progress: (name == PlannerName::Policy).then(Progress::default),
            stalls: 0,
        };
        s.reset(seed);
        s
    }

    /// `primary` with `fallback` standing in for `frontier` (tests of the fallback's own
    /// deadline).
    #[cfg(test)]
    pub(crate) fn with_fallback(
        name: PlannerName,
        primary: BoxedPlanner,
        fallback: BoxedPlanner,
    ) -> Self {
        let mut s = Self::new(name, primary, 0);
        s.fallback = Some(Slot::Ready(fallback));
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
            Slot::Lost(_) => PlannerName::Frontier.as_str(),
            _ => self.primary_name.as_str(),
        }
    }

    /// Whether the primary planner started (and its thread, if it has one, lives); one
    /// still being built on its thread counts (see [`Self::building_primary`]).
    pub fn has_primary(&self) -> bool {
        !matches!(self.primary, Slot::Lost(_))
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
        if let Some(why) = self.stalled(ctx) {
            return self.fall_back(why, ctx, clock, budget);
        }
        let why = match &mut self.primary {
            Slot::Ready(p) => {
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
            Slot::Away { .. } => PRIMARY_BUSY.to_string(),
            Slot::Building { .. } => BUILDING.to_string(),
            Slot::Lost(why) => why.to_string(),
        };
        self.fall_back(why, ctx, clock, budget)
    }

    /// Plans one view here with the fallback alone, saying `why` (replays use it for the
    /// rounds the primary sat out).
    pub fn fall_back<C: Clock + ?Sized>(
        &mut self,
        why: String,
        ctx: &PlanContext<'_, G>,
        clock: &C,
        budget: Option<Duration>,
    ) -> Result<Planned, String> {
        self.note_fallback(&why);
        let viewpoint = match &mut self.fallback {
            None => return Err(why),
            Some(Slot::Ready(f)) => timed(f.as_mut(), ctx, clock, budget),
            Some(Slot::Away { .. }) => Err(PRIMARY_BUSY.to_string()),
            Some(Slot::Building { .. }) => Err(BUILDING.to_string()),
            Some(Slot::Lost(w)) => Err(w.to_string()),
        }
        .map_err(|e| format!("{why}; frontier: {e}"))?;
        Ok(Planned {
            viewpoint,
            guarded: false,
            fell_back: Some(why),
        })
    }

    /// Why this round goes to the fallback because the scan has stalled, if it does:
    /// the primary is there to ask, and its last views each observed little.
    fn stalled(&mut self, ctx: &PlanContext<'_, G>) -> Option<String> {
        let progress = self.progress.as_mut()?;
        progress.record(ctx.views_taken, ctx.grid);
        let asked = !matches!(self.primary, Slot::Lost(_)) && self.fallback.is_some();
        (asked && progress.stalled()).then(|| {
            format!(
                "{STALLED}: the last {STALLED_VIEWS} views newly observed fewer than \
                 {STALL_MIN_OBSERVED} voxels each on average"
            )
        })
    }

    /// The fallback takes over a round: counted, logged, kept.
    fn note_fallback(&mut self, why: &str) {
        self.last_was_fallback = false;
        if why.starts_with(STALLED) && self.fallback.is_some() {
            log::info!(
                "planner {}: {why}; frontier plans this view",
                self.primary_name
            );
            self.stalls += 1;
            self.last_was_fallback = true;
            return;
        }
        if self.fallback.is_none() {
            log::warn!("planner {} failed: {why}", self.primary_name);
            return;
        }
        if self.has_primary() {
            log::warn!(
                "planner {} failed: {why}; falling back to frontier",
                self.primary_name
            );
        }
        self.fallbacks += 1;
        self.last_error = Some(why.to_string());
        self.last_was_fallback = true;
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
    let r = plan_checked(planner, ctx);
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

/// A planner's answer, refused unless it is finite, flyable and reachable by a route
/// from where the vehicle is: whatever a planner returns (a wild model, a bug), only
/// such a view is flown; anything else falls back.
pub(crate) fn plan_checked(
    planner: &mut dyn Planner<G>,
    ctx: &PlanContext<'_, G>,
) -> Result<Viewpoint, PlanError> {
    planner
        .plan(ctx)
        .and_then(|vp| hestia_core::planner::check_viewpoint(ctx, vp))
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

    fn stalls(&self) -> usize {
        self.stalls
    }

    fn considered(&self) -> &[Viewpoint] {
        match (&self.primary, &self.fallback) {
            (Slot::Ready(p), _) if !self.last_was_fallback => p.considered(),
            (_, Some(Slot::Ready(f))) => f.considered(),
            (Slot::Ready(p), None) => p.considered(),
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
            Slot::Ready(p) => {
                p.reset(seed);
                seed ^ FALLBACK_SEED_MIX
            }
            // A planner away on its thread keeps its state (only built ones are reset).
            Slot::Away { .. } => seed ^ FALLBACK_SEED_MIX,
            // One being built is reset to the seed once it is here.
            Slot::Building { seed: s } => {
                *s = seed;
                seed ^ FALLBACK_SEED_MIX
            }
            // Frontier flies the whole mission: it gets the mission's seed, as if chosen.
            Slot::Lost(_) => seed,
        };
        if let Some(Slot::Ready(f)) = self.fallback.as_mut() {
            f.reset(fallback_seed);
        }
        if let Some(p) = self.progress.as_mut() {
            *p = Progress::default();
        }
    }
}

#[cfg(test)]
mod tests;
