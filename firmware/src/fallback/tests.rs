//! The planner thread: same plans as the loop's, the deadline, a primary that sits out,
//! a primary that dies.

use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};

use hestia_core::planner::{Frontier, PlanContext, PlanError, Planner, Viewpoint};
use hestia_core::{CameraPose, Vec3, VoxelGrid};

use super::*;
use crate::clock::ManualClock;
use crate::mission::tests::config;
use crate::planners::BoxedPlanner;

const BUDGET: Option<Duration> = Some(Duration::from_millis(500));

/// A planner that plans like `frontier` once the test lets it (one message per plan),
/// or panics when told to.
struct Gated {
    inner: Frontier<G>,
    gate: mpsc::Receiver<bool>,
}

impl Planner<G> for Gated {
    fn name(&self) -> &'static str {
        "gated"
    }

    fn plan(&mut self, ctx: &PlanContext<'_, G>) -> Result<Viewpoint, PlanError> {
        match self.gate.recv() {
            Ok(true) => self.inner.plan(ctx),
            _ => panic!("the test told this planner to die"),
        }
    }
}

fn gated(seed: u64) -> (PlannerWithFallback, mpsc::Sender<bool>) {
    let (tx, gate) = mpsc::channel();
    let p = Gated {
        inner: planners::frontier(seed),
        gate,
    };
    let planner = PlannerWithFallback::new(PlannerName::Policy, Box::new(p), seed).on_worker();
    (planner, tx)
}

fn with_context<T>(f: impl FnOnce(&PlanContext<'_, G>) -> T) -> T {
    let cfg = config("");
    let mut grid = VoxelGrid::<G>::new(cfg.scene.bounds);
    let pose = CameraPose::look_at(Vec3::new(-6.0, 0.0, 4.0), Vec3::new(0.0, 0.0, 2.0)).unwrap();
    // One view of a wall 6 m away: free space to plan in.
    let k = cfg.camera.intrinsics;
    let depth = vec![6.0f32; (k.width * k.height) as usize];
    let frame = hestia_core::fusion::DepthImage {
        width: k.width,
        height: k.height,
        data: &depth,
    };
    grid.fuse_depth(&k, &pose, &frame, 1).unwrap();
    let image = [0.5f32; 4];
    let reach = Box::new(hestia_core::route::Reach::from_grid(
        &grid,
        &cfg.limits_for(1),
        cfg.safety.route_inflation,
        &pose.position,
    ));
    let ctx = PlanContext {
        grid: &grid,
        pose,
        limits: cfg.limits_for(1),
        intrinsics: cfg.camera.intrinsics,
        views_taken: 1,
        budget: cfg.mission.views,
        image: Some(hestia_core::planner::ImageView {
            width: 2,
            height: 2,
            data: &image,
        }),
        reach: &reach,
    };
    f(&ctx)
}

/// Polls (on a still clock) until the worker answers; real time bounds it.
fn wait(p: &mut PlannerWithFallback, clock: &ManualClock) -> Planned {
    let t0 = Instant::now();
    loop {
        if let Some(r) = p.poll(clock) {
            return r.expect("a plan");
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "no answer");
        std::thread::sleep(Duration::from_millis(1));
    }
}

#[test]
fn the_snapshot_gives_back_the_context() {
    with_context(|ctx| {
        let image: Arc<[f32]> = ctx.image.as_ref().unwrap().data.into();
        let snap = Snapshot::of(ctx, Some(image));
        let back = snap.context();
        assert!(*back.grid == *ctx.grid);
        assert_eq!(back.pose, ctx.pose);
        assert_eq!(back.limits, ctx.limits);
        assert_eq!(back.views_taken, ctx.views_taken);
        assert_eq!(back.budget, ctx.budget);
        let (a, b) = (back.image.unwrap(), ctx.image.as_ref().unwrap());
        assert_eq!((a.width, a.height, a.data), (b.width, b.height, b.data));
    });
}

#[test]
fn a_plan_on_the_worker_is_the_plan_made_here() {
    with_context(|ctx| {
        let clock = ManualClock::new();
        let mut here = PlannerWithFallback::new(
            PlannerName::Random,
            planners::build(PlannerName::Random, 7, None).unwrap(),
            7,
        );
        let mut away = PlannerWithFallback::new(
            PlannerName::Random,
            planners::build(PlannerName::Random, 7, None).unwrap(),
            7,
        )
        .on_worker();
        for _ in 0..3 {
            let a = here.plan_within(ctx, &clock, BUDGET).unwrap();
            assert_eq!(away.begin(ctx, None, &clock, BUDGET), Begun::Waiting);
            let b = wait(&mut away, &clock);
            assert_eq!(a, b);
            assert_eq!(b.fell_back, None);
        }
    });
}

#[test]
fn at_the_deadline_the_fallback_flies_and_the_primary_sits_out_until_it_is_back() {
    with_context(|ctx| {
        let clock = ManualClock::new();
        let (mut p, gate) = gated(3);
        assert_eq!(p.begin(ctx, None, &clock, BUDGET), Begun::Waiting);
        clock.advance(Duration::from_millis(400));
        assert_eq!(p.poll(&clock), None, "still within the budget");
        clock.advance(Duration::from_millis(200));
        // Abandoned: the fallback plans on its own thread.
        let abandoned = wait(&mut p, &clock);
        let why = abandoned.fell_back.as_deref().unwrap();
        assert!(why.starts_with(OVER_BUDGET), "{why}");
        assert_eq!(Planner::fallbacks(&p), 1);

        // The next round, with the primary still busy: the fallback's.
        assert_eq!(p.begin(ctx, None, &clock, BUDGET), Begun::Waiting);
        let busy = wait(&mut p, &clock);
        assert_eq!(busy.fell_back.as_deref(), Some(PRIMARY_BUSY));

        // Once its stale plan is done, the primary plans again. Each round is let through
        // before it begins: whether the stale plan is back by then is the scheduler's
        // choice, and a primary sent a round with no message would block the test.
        gate.send(true).unwrap();
        let t0 = Instant::now();
        loop {
            gate.send(true).unwrap();
            assert_eq!(p.begin(ctx, None, &clock, BUDGET), Begun::Waiting);
            let round = wait(&mut p, &clock);
            if round.fell_back.is_none() {
                break;
            }
            assert_eq!(round.fell_back.as_deref(), Some(PRIMARY_BUSY));
            assert!(t0.elapsed() < Duration::from_secs(10), "never came back");
        }
        assert!(p.has_primary());
    });
}

#[test]
fn a_fallback_past_its_own_deadline_fails_the_round_and_then_sits_out() {
    with_context(|ctx| {
        let clock = ManualClock::new();
        let gate = |seed| {
            let (tx, gate) = mpsc::channel();
            let p: BoxedPlanner = Box::new(Gated {
                inner: planners::frontier(seed),
                gate,
            });
            (p, tx)
        };
        let ((primary, _p), (fallback, _f)) = (gate(1), gate(2));
        let mut p =
            PlannerWithFallback::with_fallback(PlannerName::Policy, primary, fallback).on_worker();
        assert_eq!(p.begin(ctx, None, &clock, BUDGET), Begun::Waiting);
        clock.advance(Duration::from_millis(600));
        assert_eq!(
            p.poll(&clock),
            None,
            "the primary abandoned, the fallback sent"
        );
        clock.advance(Duration::from_millis(600));
        let failed = p.poll(&clock).expect("the round is over").unwrap_err();
        assert!(failed.starts_with(OVER_BUDGET), "{failed}");
        assert!(
            failed.contains("; frontier: over its time budget"),
            "{failed}"
        );
        // Both still away: the next round fails at once, and says so.
        let Begun::Done(Err(busy)) = p.begin(ctx, None, &clock, BUDGET) else {
            panic!("both planners are busy");
        };
        assert_eq!(busy, format!("{PRIMARY_BUSY}; frontier: {PRIMARY_BUSY}"));
    });
}

#[test]
fn a_primary_that_dies_on_its_thread_leaves_frontier_flying() {
    with_context(|ctx| {
        let clock = ManualClock::new();
        let (mut p, gate) = gated(5);
        assert_eq!(p.begin(ctx, None, &clock, BUDGET), Begun::Waiting);
        gate.send(false).unwrap();
        let planned = wait(&mut p, &clock);
        assert!(
            planned
                .fell_back
                .as_deref()
                .is_some_and(|w| w.contains("died")),
            "{planned:?}"
        );
        assert!(!p.has_primary());
        assert_eq!(p.flying(), "frontier");
        // And from then on frontier plans, on its thread.
        assert_eq!(p.begin(ctx, None, &clock, BUDGET), Begun::Waiting);
        assert!(wait(&mut p, &clock).viewpoint.pose().is_ok());
    });
}

/// A planner that reports the priority of the thread it plans on, then plans as
/// `frontier`.
#[cfg(target_os = "linux")]
struct Reporting {
    inner: Frontier<G>,
    tx: mpsc::Sender<i32>,
}

#[cfg(target_os = "linux")]
impl Planner<G> for Reporting {
    fn name(&self) -> &'static str {
        "reporting"
    }

    fn plan(&mut self, ctx: &PlanContext<'_, G>) -> Result<Viewpoint, PlanError> {
        let _ = self
            .tx
            .send(rustix::process::getpriority_process(None).unwrap());
        self.inner.plan(ctx)
    }
}

#[cfg(target_os = "linux")]
#[test]
fn plans_run_at_a_lower_priority_than_the_loop() {
    with_context(|ctx| {
        let loop_nice = rustix::process::getpriority_process(None).unwrap();
        let clock = ManualClock::new();
        let (tx, rx) = mpsc::channel();
        let planner = Reporting {
            inner: planners::frontier(5),
            tx,
        };
        let mut p = PlannerWithFallback::new(PlannerName::Policy, Box::new(planner), 5).on_worker();
        assert_eq!(p.begin(ctx, None, &clock, BUDGET), Begun::Waiting);
        wait(&mut p, &clock);
        let want = (loop_nice + crate::priority::WORKER_NICENESS).min(19);
        assert_eq!(rx.recv().unwrap(), want);
        assert_eq!(
            rustix::process::getpriority_process(None).unwrap(),
            loop_nice
        );
    });
}

/// A builder the test lets finish (with the planner, or an error when told `false`, or
/// after 10 s: built on the caller's thread, it fails the test rather than hangs it).
fn gated_build(name: PlannerName, seed: u64) -> (PlannerWithFallback, mpsc::Sender<bool>) {
    let (tx, gate) = mpsc::channel::<bool>();
    let p = PlannerWithFallback::building(name, seed, move || {
        match gate.recv_timeout(Duration::from_secs(10)) {
            Ok(true) => planners::build(PlannerName::Random, seed, None),
            _ => Err(planners::PlannerBuildError::NoModel),
        }
    });
    (p, tx)
}

#[test]
fn a_planner_built_on_its_thread_plans_as_one_built_here() {
    with_context(|ctx| {
        let clock = ManualClock::new();
        let mut here = PlannerWithFallback::new(
            PlannerName::Random,
            planners::build(PlannerName::Random, 7, None).unwrap(),
            7,
        );
        let mut away = PlannerWithFallback::build_on_worker(PlannerName::Random, 7, None);
        for _ in 0..3 {
            let a = here.plan_within(ctx, &clock, BUDGET).unwrap();
            assert_eq!(away.begin(ctx, None, &clock, BUDGET), Begun::Waiting);
            let b = wait(&mut away, &clock);
            assert_eq!(a, b);
        }
        assert!(!away.building_primary());
        assert_eq!(Planner::fallbacks(&away), 0);
    });
}

#[test]
fn a_round_waits_for_the_build_within_its_budget() {
    with_context(|ctx| {
        let clock = ManualClock::new();
        let (mut p, gate) = gated_build(PlannerName::Random, 7);
        assert!(p.building_primary() && p.has_primary());
        assert_eq!(p.flying(), "random");
        assert_eq!(p.begin(ctx, None, &clock, BUDGET), Begun::Waiting);
        clock.advance(Duration::from_millis(300));
        assert_eq!(p.poll(&clock), None, "still building, within the budget");
        gate.send(true).unwrap();
        let planned = wait(&mut p, &clock);
        assert_eq!(
            planned.fell_back, None,
            "the primary planned its first round"
        );
        assert!(!p.building_primary());
        // Planned as one built before the round would have.
        let mut here = PlannerWithFallback::new(
            PlannerName::Random,
            planners::build(PlannerName::Random, 7, None).unwrap(),
            7,
        );
        assert_eq!(here.plan_within(ctx, &clock, BUDGET).unwrap(), planned);
    });
}

#[test]
fn a_build_past_the_budget_leaves_the_round_to_the_fallback_then_flies() {
    with_context(|ctx| {
        let clock = ManualClock::new();
        let (mut p, gate) = gated_build(PlannerName::Random, 7);
        assert_eq!(p.begin(ctx, None, &clock, BUDGET), Begun::Waiting);
        clock.advance(Duration::from_millis(600));
        let round = wait(&mut p, &clock);
        let why = round.fell_back.as_deref().unwrap();
        assert!(why.starts_with(BUILDING), "{why}");
        assert_eq!(Planner::fallbacks(&p), 1);
        assert!(p.building_primary(), "still building");
        // Built now: the next round is the primary's.
        gate.send(true).unwrap();
        let t0 = Instant::now();
        loop {
            assert_eq!(p.begin(ctx, None, &clock, BUDGET), Begun::Waiting);
            let round = wait(&mut p, &clock);
            if round.fell_back.is_none() {
                break;
            }
            clock.advance(Duration::from_millis(600));
            assert!(t0.elapsed() < Duration::from_secs(10), "never built");
        }
        assert!(p.has_primary() && !p.building_primary());
        assert_eq!(p.flying(), "random");
    });
}

#[test]
fn a_planner_that_fails_to_build_on_its_thread_leaves_frontier_flying() {
    with_context(|ctx| {
        let clock = ManualClock::new();
        let (mut p, gate) = gated_build(PlannerName::Policy, 3);
        assert_eq!(p.begin(ctx, None, &clock, BUDGET), Begun::Waiting);
        gate.send(false).unwrap();
        let planned = wait(&mut p, &clock);
        let why = planned.fell_back.as_deref().unwrap();
        assert!(why.contains("needs a model"), "{why}");
        assert!(!p.has_primary() && !p.building_primary());
        assert_eq!(p.flying(), "frontier");
        // Frontier flies the mission with the mission's seed, as after a failed build here.
        let mut here = PlannerWithFallback::build(PlannerName::Policy, 3, None);
        let failed_here = here.plan_within(ctx, &clock, BUDGET).unwrap();
        assert_eq!(planned.viewpoint, failed_here.viewpoint);
        // And from then on, on its thread.
        assert_eq!(p.begin(ctx, None, &clock, BUDGET), Begun::Waiting);
        let next = wait(&mut p, &clock);
        assert_eq!(next, here.plan_within(ctx, &clock, BUDGET).unwrap());
        assert_eq!(p.last_error(), here.last_error());
        assert_eq!(Planner::fallbacks(&p), Planner::fallbacks(&here));
    });
}

/// A planner that plans like `frontier` and counts how often it was asked.
struct Counted {
    inner: Frontier<G>,
    asked: Arc<std::sync::atomic::AtomicUsize>,
}

impl Planner<G> for Counted {
    fn name(&self) -> &'static str {
        "counted"
    }

    fn plan(&mut self, ctx: &PlanContext<'_, G>) -> Result<Viewpoint, PlanError> {
        self.asked.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        self.inner.plan(ctx)
    }
}

/// The same grid after views 1, 2 and 3 (nothing newly observed): the policy is not
/// asked for the fourth view, `frontier` plans it, and no failure is counted; on the
/// loop and on the threads alike. A baseline (`orbit` here) is flown as it is.
#[test]
fn a_stalled_scan_hands_the_policys_next_view_to_frontier() {
    use std::sync::atomic::{AtomicUsize, Ordering::SeqCst};
    with_context(|ctx| {
        for (name, threads) in [
            (PlannerName::Policy, false),
            (PlannerName::Policy, true),
            (PlannerName::Orbit, false),
        ] {
            let asked = Arc::new(AtomicUsize::new(0));
            let primary = Counted {
                inner: planners::frontier(3),
                asked: asked.clone(),
            };
            let mut p = PlannerWithFallback::new(name, Box::new(primary), 3);
            if threads {
                p = p.on_worker();
            }
            let clock = ManualClock::new();
            let plan = |p: &mut PlannerWithFallback, views_taken| {
                let c = PlanContext {
                    views_taken,
                    ..*ctx
                };
                match p.begin(&c, None, &clock, BUDGET) {
                    Begun::Done(r) => r.unwrap(),
                    Begun::Waiting => wait(p, &clock),
                }
            };
            for views in 1..=2 {
                assert_eq!(plan(&mut p, views).fell_back, None, "{name:?} view {views}");
            }
            let stalled = plan(&mut p, 3);
            assert_eq!(Planner::fallbacks(&p), 0, "{name:?}: not a failure");
            if name == PlannerName::Orbit {
                assert_eq!(stalled.fell_back, None);
                assert_eq!((Planner::stalls(&p), asked.load(SeqCst)), (0, 3));
                continue;
            }
            let why = stalled.fell_back.as_deref().unwrap();
            assert!(why.starts_with(STALLED), "{why}");
            assert_eq!(
                (Planner::stalls(&p), asked.load(SeqCst)),
                (1, 2),
                "{name:?}"
            );
            // The same view planned again is the same round's answer, counted once.
            assert!(plan(&mut p, 3).fell_back.is_some());
            assert_eq!(Planner::stalls(&p), 2);
        }
    });
}
