//! Rounds on the planners' threads: a round begins with the primary on its thread, the
//! loop polls it every turn, and at the deadline the primary is abandoned (it sits
//! rounds out until it is back) and the fallback gets the round on its own thread.
//!
//! A primary still being built on its thread ([`PlannerWithFallback::building`]: a
//! model loaded and optimised while the mission takes off) is waited for as a plan is,
//! within the round's budget from the round's start: built in time, it plans the round
//! (the rest of the budget is its deadline); not built by then, the fallback plans the
//! round and the primary joins the first round that begins once it is built. A build
//! that fails leaves `frontier` flying, as a failed build at start-up does.

use std::sync::Arc;
use std::time::Duration;

use hestia_core::planner::{PlanContext, Planner};

use super::worker::{Answer, Build, BuildFn, PlanWorker, Poll, Snapshot};
use super::{
    BUILDING, DID_NOT_START, OVER_BUDGET, PRIMARY_BUSY, Planned, PlannerWithFallback, checked,
};
use crate::clock::Clock;
use crate::planners::{self, BoxedPlanner, G, PlannerBuildError, PlannerName};

/// Why a planner that died on its thread no longer plans.
pub(super) const DIED: &str = "died on its thread";

/// Where a planner is.
pub(super) enum Slot {
    /// Here, ready to plan.
    Ready(BoxedPlanner),
    /// On its worker thread since `sent_at` (the loop's clock); `abandoned`: its round
    /// went on without it, and it sits rounds out until it is back.
    Away { sent_at: Duration, abandoned: bool },
    /// Being built on its worker thread (the primary only); `seed` is what it is reset
    /// to once it is here, as [`PlannerWithFallback::new`] resets the one it is given.
    Building { seed: u64 },
    /// It could not be built, or its thread died with it (why).
    Lost(&'static str),
}

impl Slot {
    pub(super) fn take(&mut self) -> Slot {
        std::mem::replace(self, Slot::Lost("in transit"))
    }
}

/// The planners' threads (see [`PlannerWithFallback::on_worker`]).
pub(super) struct Workers {
    primary: PlanWorker,
    /// `None` when there is no fallback.
    fallback: Option<PlanWorker>,
}

/// The round begun on the threads.
pub(super) struct Round {
    snapshot: Snapshot,
    budget: Option<Duration>,
    /// When it began (the loop's clock): a primary still being built is waited for
    /// from then, within `budget`.
    begun_at: Duration,
    /// Why the primary's plan is not flown, once the fallback plans the round.
    why: Option<String>,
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
    /// `name`, built by `build` on the primary's thread, with a `frontier` fallback on
    /// its own, both seeded from `seed` as [`Self::new`] seeds them: returns at once, and
    /// the rounds plan as [`Self::on_worker`]'s do, the first ones waiting for the build
    /// within their budget. A failed build leaves `frontier` flying (logged, kept as
    /// [`Self::last_error`]), as [`Self::start`] does. `frontier` itself, and everything
    /// when the threads cannot start, is built here.
    pub fn building(
        name: PlannerName,
        seed: u64,
        build: impl FnOnce() -> Result<BoxedPlanner, PlannerBuildError> + Send + 'static,
    ) -> Self {
        if name == PlannerName::Frontier {
            return Self::start(name, build(), seed).on_worker();
        }
        let mut s = Self::assemble(name, None, None, seed);
        s.primary = Slot::Building { seed };
        // Seeded as if the primary were here (`reset` with a primary building).
        s.reset(seed);
        let s = s.on_worker();
        let build: BuildFn = Box::new(build);
        let unsent = match &s.workers {
            Some(w) => match w.primary.build(build) {
                Ok(()) => return s,
                Err(build) => {
                    log::error!("the planner thread is gone: building the planner here");
                    build
                }
            },
            None => build,
        };
        Self::start(name, unsent(), seed)
    }

    /// [`planners::build`] on the primary's thread ([`Self::building`]): what the
    /// vehicle flies, so a model's load and optimisation never holds the flight loop.
    pub fn build_on_worker(name: PlannerName, seed: u64, model: Option<&std::path::Path>) -> Self {
        let model = model.map(std::path::Path::to_path_buf);
        Self::building(name, seed, move || {
            planners::build(name, seed, model.as_deref())
        })
    }

    /// Whether the primary is still being built on its thread.
    pub fn building_primary(&self) -> bool {
        matches!(self.primary, Slot::Building { .. })
    }

    /// Takes the primary in once it is built: `Some(Err(why))` when the build failed
    /// (`frontier` flies from now on), `None` while it is still building (or was not).
    fn built(&mut self) -> Option<Result<(), String>> {
        let Slot::Building { seed } = self.primary else {
            return None;
        };
        let w = self.workers.as_ref()?;
        match w.primary.poll_built() {
            Build::Building => None,
            Build::Done(Ok(mut p)) => {
                p.reset(seed);
                log::info!("planner {}: built on its thread", self.primary_name);
                self.primary = Slot::Ready(p);
                Some(Ok(()))
            }
            Build::Done(Err(e)) => {
                log::error!(
                    "planner {}: {e}; flying frontier instead",
                    self.primary_name
                );
                Some(Err(self.lose_primary(DID_NOT_START, e.to_string(), seed)))
            }
            Build::Gone => {
                log::error!(
                    "planner {}: its build {DIED}; flying frontier instead",
                    self.primary_name
                );
                Some(Err(self.lose_primary(DIED, DIED.to_string(), seed)))
            }
        }
    }

    /// The primary will not be here (`lost`, for the rounds to come; `why`, kept): as
    /// [`Self::start`] leaves a planner that could not be built, `frontier` flies the
    /// mission with the mission's seed, unless it has planned already.
    fn lose_primary(&mut self, lost: &'static str, why: String, seed: u64) -> String {
        self.primary = Slot::Lost(lost);
        self.last_error = Some(why.clone());
        if self.fallbacks == 0
            && let Some(Slot::Ready(f)) = self.fallback.as_mut()
        {
            f.reset(seed);
        }
        why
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

    /// The round waits on the primary (its plan, or its build), as `poll` then says.
    fn wait(&mut self, snapshot: Snapshot, budget: Option<Duration>, begun_at: Duration) -> Begun {
        self.round = Some(Round {
            snapshot,
            budget,
            begun_at,
            why: None,
        });
        Begun::Waiting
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
        // Asked again by `plan_within` without threads: the same answer (once per view).
        let stalled = self.stalled(ctx);
        let Some(workers) = &self.workers else {
            return Begun::Done(self.plan_within(ctx, clock, budget));
        };
        let snapshot = Snapshot::of(ctx, image);
        if let Some(why) = stalled {
            return self.begin_fallback(why, snapshot, budget, clock);
        }
        let begun_at = clock.now();
        let why = match self.primary.take() {
            Slot::Ready(p) => match workers.primary.send(p, snapshot.clone()) {
                Ok(()) => {
                    self.primary = Slot::Away {
                        sent_at: begun_at,
                        abandoned: false,
                    };
                    return self.wait(snapshot, budget, begun_at);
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
            // Waited for, as a plan is (`poll`).
            building @ Slot::Building { .. } => {
                self.primary = building;
                return self.wait(snapshot, budget, begun_at);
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
                        begun_at: clock.now(),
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
            Slot::Building { .. } => unreachable!("only the primary is built on its thread"),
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
            if self.building_primary() {
                return self.poll_building(clock);
            }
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

    /// The round's primary is still being built: once it is, it is sent the round (its
    /// deadline the round's); past the round's budget, or when the build failed, the
    /// fallback plans it.
    fn poll_building<C: Clock + ?Sized>(&mut self, clock: &C) -> Option<Result<Planned, String>> {
        let (budget, begun_at) = {
            let r = self.round.as_ref()?;
            (r.budget, r.begun_at)
        };
        let failed = match self.built() {
            Some(Ok(())) => return self.send_round(clock),
            Some(Err(why)) => why,
            None => {
                let waited = clock.now().saturating_sub(begun_at);
                let b = budget.filter(|b| waited > *b)?;
                format!(
                    "{BUILDING} (waited {:.3} s > {:.3} s)",
                    waited.as_secs_f64(),
                    b.as_secs_f64()
                )
            }
        };
        let Round {
            snapshot, budget, ..
        } = self.round.take()?;
        self.begin_fallback(failed, snapshot, budget, clock).into()
    }

    /// The primary, built while its round waited, is sent the round.
    fn send_round<C: Clock + ?Sized>(&mut self, clock: &C) -> Option<Result<Planned, String>> {
        let (Some(round), Some(workers)) = (&self.round, &self.workers) else {
            return None;
        };
        let Slot::Ready(p) = self.primary.take() else {
            unreachable!("the primary was just built");
        };
        match workers.primary.send(p, round.snapshot.clone()) {
            Ok(()) => {
                self.primary = Slot::Away {
                    sent_at: round.begun_at,
                    abandoned: false,
                };
                None
            }
            Err(p) => {
                self.primary = Slot::Ready(p);
                self.lose_workers();
                let Round {
                    snapshot, budget, ..
                } = self.round.take()?;
                Some(self.plan_within(&snapshot.context(), clock, budget))
            }
        }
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
        // A build that is done (or failed: logged) is taken in now.
        let _ = self.built();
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
