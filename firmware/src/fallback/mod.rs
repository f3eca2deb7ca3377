//! The one fallback path. Whatever planner flies, a plan that errors, overruns its time
//! budget or returns a viewpoint without a camera pose is replaced by `frontier`'s plan
//! of the same view; a planner that could not be built at start-up leaves `frontier`
//! flying alone. The firmware's mission, `hestia bench`, `hestia scan` and the tests all
//! plan through [`PlannerWithFallback`], so what the benchmark measures is what flies.

mod worker;

use std::sync::Arc;
use std::time::Duration;

use hestia_core::planner::{PlanContext, PlanError, Planner, Viewpoint};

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

/// Where a planner is.
enum Slot {
    /// Here, ready to plan.
    Ready(BoxedPlanner),
    /// On its worker thread since `sent_at` (the loop's clock); `abandoned`: its round
    /// went on without it, and it sits rounds out until it is back.
    Away { sent_at: Duration, abandoned: bool },
    /// It could not be built, or its thread died with it (why).
    Lost(&'static str),
}

impl Slot {
    fn take(&mut self) -> Slot {
        std::mem::replace(self, Slot::Lost("in transit"))
    }
}

/// The planners' threads (see [`PlannerWithFallback::on_worker`]).
struct Workers {
    primary: PlanWorker,
    /// `None` when there is no fallback.
    fallback: Option<PlanWorker>,
}

/// The round begun on the threads.
struct Round {
    snapshot: Snapshot,
    budget: Option<Duration>,
    /// Why the primary's plan is not flown, once the fallback plans the round.
    why: Option<String>,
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
}

impl std::fmt::Debug for PlannerWithFallback {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlannerWithFallback")
            .field("flying", &self.flying())
            .field("fallbacks", &self.fallbacks)
            .field("last_error", &self.last_error)
            .field("on_threads", &self.workers.is_some())
            .finish_non_exhaustive()
    }
}

/// A round begun on the threads: the plan now, or later from [`PlannerWithFallback::poll`].
#[derive(Debug, Clone, PartialEq)]
pub enum Begun {
    /// Planned already (no threads), or failed at once.
    Done(Result<Planned, String>),
    /// A planner is at work on its thread.
    Waiting,
}

impl From<Begun> for Option<Result<Planned, String>> {
    fn from(b: Begun) -> Self {
        match b {
            Begun::Done(r) => Some(r),
            Begun::Waiting => None,
        }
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
            primary: primary.map_or(Slot::Lost("did not start"), Slot::Ready),
            primary_name: name,
            fallback: needs_fallback.then(frontier),
            workers: None,
            round: None,
            fallbacks: 0,
            guarded: 0,
            last_error,
            last_was_fallback: false,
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

    /// From now on both planners plan on threads of their own ([`Self::begin`],
    /// [`Self::poll`]), each within the budget; when a thread cannot start, planning
    /// stays on the caller's (logged).
    pub fn on_worker(mut self) -> Self {
        let workers = PlanWorker::spawn("planner").and_then(|primary| {
            let fallback = match self.fallback {
                Some(_) => Some(PlanWorker::spawn("fallback")?),
                None => None,
            };
            Ok(Workers { primary, fallback })
        });
        match workers {
            Ok(w) => self.workers = Some(w),
            Err(e) => log::error!("no planner threads ({e}): planning in the main loop"),
        }
        self
    }

    /// The planner that flies: the primary's name, or `frontier` when it could not start.
    pub fn flying(&self) -> &'static str {
        match self.primary {
            Slot::Lost(_) => PlannerName::Frontier.as_str(),
            _ => self.primary_name.as_str(),
        }
    }

    /// Whether the primary planner started (and its thread, if it has one, lives).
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
            Some(Slot::Lost(w)) => Err(w.to_string()),
        }
        .map_err(|e| format!("{why}; frontier: {e}"))?;
        Ok(Planned {
            viewpoint,
            guarded: false,
            fell_back: Some(why),
        })
    }

    /// The fallback takes over a round: counted, logged, kept.
    fn note_fallback(&mut self, why: &str) {
        self.last_was_fallback = false;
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

    /// Begins one view's plan: on the threads when there are any (then [`Self::poll`]
    /// gives it), otherwise here, as [`Self::plan_within`]. A planner still busy with an
    /// abandoned plan sits the round out. `image` is the buffer `ctx.image` views.
    pub fn begin<C: Clock + ?Sized>(
        &mut self,
        ctx: &PlanContext<'_, G>,
        image: Option<Arc<[f32]>>,
        clock: &C,
        budget: Option<Duration>,
    ) -> Begun {
        self.collect_late();
        self.last_was_fallback = false;
        let Some(workers) = &self.workers else {
            return Begun::Done(self.plan_within(ctx, clock, budget));
        };
        let snapshot = Snapshot::of(ctx, image);
        let why = match self.primary.take() {
            Slot::Ready(p) => match workers.primary.send(p, snapshot.clone()) {
                Ok(()) => {
                    self.primary = Slot::Away {
                        sent_at: clock.now(),
                        abandoned: false,
                    };
                    self.round = Some(Round {
                        snapshot,
                        budget,
                        why: None,
                    });
                    return Begun::Waiting;
                }
                Err(p) => {
                    self.primary = Slot::Ready(p);
                    self.lose_workers();
                    return Begun::Done(self.plan_within(ctx, clock, budget));
                }
            },
            away @ Slot::Away { .. } => {
                self.primary = away;
                PRIMARY_BUSY.to_string()
            }
            Slot::Lost(why) => {
                self.primary = Slot::Lost(why);
                why.to_string()
            }
        };
        self.begin_fallback(why, snapshot, budget, clock)
    }

    /// The fallback's turn at a round the primary failed (`why`).
    fn begin_fallback<C: Clock + ?Sized>(
        &mut self,
        why: String,
        snapshot: Snapshot,
        budget: Option<Duration>,
        clock: &C,
    ) -> Begun {
        self.note_fallback(&why);
        let worker = self.workers.as_ref().and_then(|w| w.fallback.as_ref());
        let (Some(slot), Some(worker)) = (self.fallback.as_mut(), worker) else {
            return Begun::Done(Err(why));
        };
        let busy = match slot.take() {
            Slot::Ready(f) => match worker.send(f, snapshot.clone()) {
                Ok(()) => {
                    *slot = Slot::Away {
                        sent_at: clock.now(),
                        abandoned: false,
                    };
                    self.round = Some(Round {
                        snapshot,
                        budget,
                        why: Some(why),
                    });
                    return Begun::Waiting;
                }
                Err(_) => {
                    *slot = Slot::Lost(DIED);
                    DIED
                }
            },
            Slot::Away { sent_at, abandoned } => {
                *slot = Slot::Away { sent_at, abandoned };
                PRIMARY_BUSY
            }
            Slot::Lost(w) => {
                *slot = Slot::Lost(w);
                w
            }
        };
        Begun::Done(Err(format!("{why}; frontier: {busy}")))
    }

    /// The round begun on the threads: `None` while a planner is at work within the
    /// budget. At the deadline the primary is abandoned (it comes back when it finishes)
    /// and the fallback plans; a fallback past its own deadline fails the round.
    pub fn poll<C: Clock + ?Sized>(&mut self, clock: &C) -> Option<Result<Planned, String>> {
        let (budget, why) = {
            let r = self.round.as_ref()?;
            (r.budget, r.why.clone())
        };
        let over = |sent_at: Duration| {
            let waited = clock.now().saturating_sub(sent_at);
            budget.filter(|b| waited > *b).map(|b| {
                format!(
                    "{OVER_BUDGET} (abandoned after {:.3} s > {:.3} s)",
                    waited.as_secs_f64(),
                    b.as_secs_f64()
                )
            })
        };
        let Some(why) = why else {
            // The primary's turn.
            let Slot::Away { sent_at, .. } = self.primary else {
                return None;
            };
            let failed = match self.workers.as_ref()?.primary.poll() {
                Poll::Answer(a) => match self.welcome_primary(a) {
                    Ok(planned) => {
                        self.round = None;
                        return Some(Ok(planned));
                    }
                    Err(why) => why,
                },
                Poll::Waiting => {
                    let why = over(sent_at)?;
                    self.primary = Slot::Away {
                        sent_at,
                        abandoned: true,
                    };
                    why
                }
                Poll::Gone => {
                    self.primary = Slot::Lost(DIED);
                    log::error!(
                        "planner {} {DIED}: flying frontier from now on",
                        self.primary_name
                    );
                    DIED.to_string()
                }
            };
            let Round {
                snapshot, budget, ..
            } = self.round.take()?;
            return self.begin_fallback(failed, snapshot, budget, clock).into();
        };
        // The fallback's turn.
        let Some(Slot::Away { sent_at, .. }) = self.fallback else {
            return None;
        };
        let answer = self.workers.as_ref()?.fallback.as_ref()?.poll();
        let (slot, result) = match answer {
            Poll::Answer(a) => (Slot::Ready(a.planner), checked(a.result)),
            Poll::Waiting => {
                let late = over(sent_at)?;
                (
                    Slot::Away {
                        sent_at,
                        abandoned: true,
                    },
                    Err(late),
                )
            }
            Poll::Gone => (Slot::Lost(DIED), Err(DIED.to_string())),
        };
        self.fallback = Some(slot);
        self.round = None;
        Some(
            result
                .map(|viewpoint| Planned {
                    viewpoint,
                    guarded: false,
                    fell_back: Some(why.clone()),
                })
                .map_err(|e| format!("{why}; frontier: {e}")),
        )
    }

    /// The primary is back: its plan, checked as [`timed`] checks one.
    fn welcome_primary(&mut self, a: Answer) -> Result<Planned, String> {
        let Answer {
            planner,
            result,
            guarded,
        } = a;
        self.guarded = planner.guarded();
        self.primary = Slot::Ready(planner);
        checked(result).map(|viewpoint| Planned {
            viewpoint,
            guarded,
            fell_back: None,
        })
    }

    /// Takes back a planner that finished an abandoned plan (the plan is stale).
    fn collect_late(&mut self) {
        let Some(w) = &self.workers else { return };
        let abandoned = |s: &Slot| {
            matches!(
                s,
                Slot::Away {
                    abandoned: true,
                    ..
                }
            )
        };
        let primary = abandoned(&self.primary).then(|| w.primary.poll());
        let fallback = match (&self.fallback, &w.fallback) {
            (Some(s), Some(fw)) if abandoned(s) => Some(fw.poll()),
            _ => None,
        };
        match primary {
            Some(Poll::Answer(a)) => {
                log::info!("planner {}: back from an abandoned plan", self.primary_name);
                let _stale = self.welcome_primary(a);
            }
            Some(Poll::Gone) => self.primary = Slot::Lost(DIED),
            _ => {}
        }
        match fallback {
            Some(Poll::Answer(a)) => self.fallback = Some(Slot::Ready(a.planner)),
            Some(Poll::Gone) => self.fallback = Some(Slot::Lost(DIED)),
            _ => {}
        }
    }

    /// The threads are gone: plan here from now on.
    fn lose_workers(&mut self) {
        log::error!("the planner threads are gone: planning in the main loop");
        self.workers = None;
    }
}

/// Why a planner that died on its thread no longer plans.
const DIED: &str = "died on its thread";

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
            // Frontier flies the whole mission: it gets the mission's seed, as if chosen.
            Slot::Lost(_) => seed,
        };
        if let Some(Slot::Ready(f)) = self.fallback.as_mut() {
            f.reset(fallback_seed);
        }
    }
}

#[cfg(test)]
mod tests;
