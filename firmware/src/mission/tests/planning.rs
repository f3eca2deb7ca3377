//! Planning failures: errors, overruns and wild output fall back, then hold, never leave the box.

use super::*;

/// A planner that always fails, or sleeps past its budget on the manual clock, or
/// returns a wild point.
struct BadPlanner {
    mode: u8,
    clock: ManualClock,
}

impl Planner<G> for BadPlanner {
    fn name(&self) -> &'static str {
        "bad"
    }

    fn plan(&mut self, ctx: &PlanContext<'_, G>) -> Result<Viewpoint, PlanError> {
        match self.mode {
            0 => Err(PlanError::failed("model exploded")),
            1 => {
                self.clock.advance_secs(2.0);
                Ok(Viewpoint {
                    position: ctx.pose.position,
                    look_at: Vec3::zeros(),
                })
            }
            2 => Ok(Viewpoint {
                position: Vec3::new(f32::NAN, 0.0, 0.0),
                look_at: Vec3::zeros(),
            }),
            _ => Ok(Viewpoint {
                position: Vec3::new(1e6, -1e6, 1e6),
                look_at: Vec3::zeros(),
            }),
        }
    }
}

fn bad_rig(mode: u8, name: &str, extra: &str) -> Rig {
    let clock = ManualClock::new();
    let cfg = config(extra);
    let planner = Box::new(BadPlanner {
        mode,
        clock: clock.clone(),
    });
    let planning = PlannerWithFallback::new(name.parse().unwrap(), planner, cfg.mission.seed);
    let mission = Mission::new(cfg.clone(), clock.clone(), planning);
    Rig::with(cfg, clock, mission, Autopilot::Ardupilot)
}

#[test]
fn planner_errors_and_overruns_fall_back_to_frontier() {
    for mode in [0u8, 1, 2] {
        let mut rig = bad_rig(mode, "policy", "[mission]\nviews = 3");
        rig.run(120.0);
        let (ok, reason) = rig.subject.outcome().cloned().unwrap();
        assert!(ok, "mode {mode}: {reason}");
        let r = rig.subject.report();
        assert_eq!(r.fallbacks, 2, "mode {mode}: two plans, both fell back");
        assert_eq!(r.views_taken, 3);
        assert_setpoints_safe(&rig);
    }
}

/// A view a million metres out is not flown at all: it is not reachable, so the round
/// falls back (the setpoint guard would only have clamped it to the box's corner).
#[test]
fn wild_planner_output_is_refused_and_never_leaves_the_safe_box() {
    let mut rig = bad_rig(3, "policy", "[mission]\nviews = 3");
    rig.run(200.0);
    let r = rig.subject.report();
    assert!(r.ok, "{r:?}");
    assert_eq!(r.fallbacks, 2, "{r:?}");
    assert_eq!(r.views_taken, 3);
    assert_eq!(r.guard.box_clamped, 0, "{r:?}");
    assert_setpoints_safe(&rig);
}

#[test]
fn every_planner_failing_looks_around_then_holds_then_returns() {
    // The failing planner is the fallback itself: nothing to fall back to but turning in
    // place to look (at most LOOK_AROUNDS_IN_ROW captures), then holding.
    let mut rig = bad_rig(
        0,
        "frontier",
        "[mission]\nviews = 10\n[planner]\nmax_failures = 3\nretry_s = 1.0",
    );
    rig.run(200.0);
    let (ok, reason) = rig.subject.outcome().cloned().unwrap();
    assert!(
        !ok && reason.contains("no viewpoint after 3 planning rounds") && reason.contains("landed"),
        "{reason}"
    );
    let r = rig.subject.report();
    assert_eq!(r.holds, 3);
    let most = hestia_core::planner::LOOK_AROUNDS_IN_ROW as u64;
    assert!((1..=most).contains(&r.look_arounds), "{r:?}");
    assert_eq!(r.views_taken as u64, 1 + r.look_arounds, "{r:?}");
    assert_setpoints_safe(&rig);
    assert!(rig.commands().contains(&MavCmd::MAV_CMD_NAV_LAND));
}

/// A planner that never answers (it waits on a channel nobody sends on).
struct Wedged(std::sync::mpsc::Receiver<()>);

impl Planner<G> for Wedged {
    fn name(&self) -> &'static str {
        "wedged"
    }

    fn plan(&mut self, _ctx: &PlanContext<'_, G>) -> Result<Viewpoint, PlanError> {
        let _ = self.0.recv();
        Err(PlanError::failed("let go"))
    }
}

#[test]
fn a_planner_that_never_answers_on_its_thread_holds_nothing_up() {
    // The longest deadline the config allows: the fallback plans on a real thread
    // against the manual clock, and a slow CPU (these tests run under qemu for the Pi)
    // needs the headroom. A fast one answers early and waits for nothing.
    let cfg = config("[mission]\nviews = 4\n[planner]\ntime_budget_s = 0.8");
    let clock = ManualClock::new();
    let (_keep, rx) = std::sync::mpsc::channel();
    let planning =
        PlannerWithFallback::new(PlannerName::Policy, Box::new(Wedged(rx)), 1).on_worker();
    let mission = Mission::new(cfg.clone(), clock.clone(), planning);
    let mut rig = Rig::with(cfg, clock, mission, Autopilot::Ardupilot);
    while rig.t < 200.0 && !rig.subject.over() {
        rig.step();
        if rig.subject.planning() {
            // The fallback plans on a real thread: give it real time, 160 steps to its
            // deadline make 3.2 s (frontier takes milliseconds natively; under qemu,
            // beside a build, it missed 0.8 s). Only the wedged primary's round waits
            // them all out.
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    }
    let (ok, reason) = rig.subject.outcome().cloned().unwrap();
    assert!(ok, "{reason}");
    let r = rig.subject.report();
    assert_eq!(r.views_taken, 4);
    // The first plan is abandoned at the deadline; the primary, still away, sits out the rest.
    assert_eq!(r.fallbacks, 3);
    assert_eq!(r.planner, "policy");
    let times: Vec<f64> = rig.vehicle.setpoints.iter().map(|(t, ..)| *t).collect();
    let gap = times.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max);
    assert!(gap <= 0.1 + 1e-9, "setpoints paused {gap:.2} s");
    assert_setpoints_safe(&rig);
}

/// Wind, a slow autopilot: the vehicle is pushed off the leg it flies. The next turn
/// routes again from where it is, and the mission flies on.
#[test]
fn a_vehicle_pushed_off_its_route_is_routed_again_from_where_it_is() {
    let mut rig = Rig::frontier(config("[mission]\nviews = 4"), Autopilot::Ardupilot);
    let frame = LocalFrame::new(rig.cfg.scene.origin_ned);
    let first_view = rig
        .cfg
        .safety
        .takeoff_point(frame.ned_to_enu(&rig.vehicle.ned));
    // On its way to the third view (the route from the second), it is pushed back
    // over the first: space the first capture saw free, off the legs it was flying.
    rig.run_until(60.0, |r| {
        r.subject.flying_to_view() && r.subject.report().views_taken == 2
    });
    assert_eq!(rig.subject.report().route_replans, 0);
    rig.vehicle.ned = frame.enu_to_ned(&first_view);
    rig.run(120.0);
    let r = rig.subject.report();
    assert!(r.ok, "{r:?}");
    assert!(r.route_replans >= 1, "{r:?}");
    assert_eq!(r.views_taken, 4);
    assert!(r.route_m > 0.0, "{r:?}");
    assert_setpoints_safe(&rig);
}

/// `[[mission.initial_views]]` at `near`, then at `far`, both looking at the block.
fn two_configured_views(views: usize, near: [f32; 3], far: [f32; 3]) -> Config {
    let view = |p: [f32; 3]| {
        format!(
            "[[mission.initial_views]]\nposition = [{}, {}, {}]\nlook_at = [0.0, 0.0, 1.5]\n",
            p[0], p[1], p[2]
        )
    };
    config(&format!(
        "[mission]\nviews = {views}\n{}{}",
        view(near),
        view(far)
    ))
}

/// Behind the block from the first view, the second configured view has no route when its
/// turn comes: it waits while the planner flies, and is flown once a route reaches it.
#[test]
fn a_configured_view_no_route_reaches_yet_waits_and_is_flown_later() {
    let (near, far) = ([0.0, -5.0, 2.0], [0.0, 8.0, 2.0]);
    let views = 12;
    let mut rig = Rig::frontier(two_configured_views(views, near, far), Autopilot::Ardupilot);
    rig.run(240.0);
    let r = rig.subject.report();
    assert!(r.ok && r.views_taken == views, "{r:?}");
    assert_eq!(r.unreachable_views, 0, "{r:?}");
    let nearest = |p: Vec3| {
        rig.vehicle
            .setpoints
            .iter()
            .map(|(_, s, _)| (setpoint_enu(&rig.cfg, s) - p).norm())
            .fold(f32::INFINITY, f32::min)
    };
    assert!(
        nearest(Vec3::from(far)) < 0.05,
        "the far view was flown: {r:?}"
    );
    assert_setpoints_safe(&rig);
}

/// A configured view inside the block is never reached: the mission flies its budget with
/// the planner and reports the view unreachable.
#[test]
fn a_configured_view_no_route_ever_reaches_is_reported_not_flown() {
    let (near, inside) = ([0.0, -5.0, 2.0], [0.0, 0.0, 1.5]);
    let mut rig = Rig::frontier(two_configured_views(4, near, inside), Autopilot::Ardupilot);
    rig.run(240.0);
    let r = rig.subject.report();
    assert!(r.ok && r.views_taken == 4, "{r:?}");
    assert_eq!(r.unreachable_views, 1, "{r:?}");
    assert_setpoints_safe(&rig);
}
