//! Service tests: the mission tests' simulated vehicle, driven through the service, plus
//! a ground station's commands.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use hestia_core::planner::{Frontier, PlanContext, PlanError, Planner, Viewpoint};
use hestia_mavlink::ground::{ModelAction, command_long, model_command};
use hestia_mavlink::mavparse::Received;
use mavlink::dialects::ardupilotmega::{MavCmd, MavMessage, MavResult};
use mavlink::{MavHeader, MavlinkVersion};

use super::*;
use crate::clock::ManualClock;
use crate::mission::tests::{Rig, Subject, config};
use crate::planners::{BoxedPlanner, G, PlannerName};
use crate::report::Autopilot;

const GCS: (u8, u8) = (255, 190);
const US: (u8, u8) = (1, 191);

impl Subject for Service<ManualClock> {
    fn handle(&mut self, input: Input<'_>) -> Vec<Output> {
        Service::handle(self, input)
    }
    fn over(&self) -> bool {
        self.ended().is_some()
    }
    fn status(&self) -> String {
        format!("{:?}", self.ended())
    }
}

fn service(policy: StartPolicy, autopilot: Autopilot, views: usize) -> Rig<Service<ManualClock>> {
    let cfg = config(&format!("[mission]\nviews = {views}"));
    let clock = ManualClock::new();
    let planners: PlannerFactory = Box::new(|cfg: &Config, _| {
        PlannerWithFallback::new(
            PlannerName::Frontier,
            Box::new(crate::planners::frontier(1)),
            cfg.mission.seed,
        )
    });
    let s = Service::new(cfg.clone(), clock.clone(), policy, None, planners);
    Rig::with(cfg, clock, s, autopilot)
}

fn from_gcs(message: MavMessage) -> Received {
    Received {
        header: MavHeader {
            system_id: GCS.0.into(),
            component_id: GCS.1,
            sequence: 0,
        },
        message,
        version: MavlinkVersion::V2,
        via: hestia_mavlink::mavparse::Via::Shared,
        from: None,
    }
}

/// Sends a command from the ground station; returns the acks and status texts it got.
fn command(rig: &mut Rig<Service<ManualClock>>, m: MavMessage) -> (Vec<MavResult>, Vec<String>) {
    let before = rig.sent.len();
    rig.feed(Input::Mavlink(&from_gcs(m)));
    answers(rig, before)
}

fn answers(rig: &Rig<Service<ManualClock>>, since: usize) -> (Vec<MavResult>, Vec<String>) {
    let mut acks = Vec::new();
    let mut texts = Vec::new();
    for (_, m) in &rig.sent[since..] {
        match m {
            MavMessage::COMMAND_ACK(a) => acks.push(a.result),
            MavMessage::STATUSTEXT(t) => texts.push(t.text.to_str().unwrap_or("").to_string()),
            _ => {}
        }
    }
    (acks, texts)
}

fn start() -> MavMessage {
    command_long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7], US, 0)
}

#[test]
fn an_idle_service_heartbeats_and_commands_nothing() {
    for autopilot in [Autopilot::Ardupilot, Autopilot::Px4] {
        let mut rig = service(StartPolicy::OnCommand, autopilot, 2);
        rig.run(30.0);
        assert!(rig.flight_commands().is_empty(), "{:?}", rig.commands());
        // Idle, it asks for the telemetry it needs, and nothing else.
        assert!(
            rig.commands()
                .contains(&MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL)
        );
        assert!(rig.vehicle.setpoints.is_empty());
        let beats = rig
            .sent
            .iter()
            .filter(|(_, m)| matches!(m, MavMessage::HEARTBEAT(_)))
            .count();
        assert!((28..=31).contains(&beats), "{beats} heartbeats in 30 s");
        assert!(!rig.subject.flying());
    }
}

#[test]
fn a_start_command_flies_one_mission_then_idles_again() {
    let mut rig = service(StartPolicy::OnCommand, Autopilot::Ardupilot, 2);
    rig.run(2.0);
    let (acks, _) = command(&mut rig, start());
    assert_eq!(acks, [MavResult::MAV_RESULT_ACCEPTED]);
    assert!(rig.subject.flying());
    // A resend of the same start (its ack lost) is the same request, not a second one.
    let resend = command_long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7], US, 1);
    assert_eq!(
        command(&mut rig, resend).0,
        [MavResult::MAV_RESULT_ACCEPTED]
    );
    rig.run_until(300.0, |r| !r.subject.flying());
    let reports = rig.subject.take_finished();
    assert_eq!(reports.len(), 1);
    assert!(reports[0].ok, "{}", reports[0].reason);
    assert_eq!(reports[0].views_taken, 2);
    assert!(rig.subject.ended().is_none(), "the service stays up");
    // Idle again: nothing more is commanded until the next start.
    let n = rig.flight_commands().len();
    rig.run(10.0);
    assert_eq!(rig.flight_commands().len(), n);
    assert_eq!(
        command(&mut rig, start()).0,
        [MavResult::MAV_RESULT_ACCEPTED]
    );
    assert!(rig.subject.flying());
}

#[test]
fn an_armed_airborne_vehicle_gets_no_mode_arm_or_takeoff() {
    let mut rig = service(StartPolicy::OnCommand, Autopilot::Ardupilot, 2);
    rig.vehicle.armed = true;
    rig.vehicle.ned.z = -6.0;
    rig.run(2.0);
    let (acks, texts) = command(&mut rig, start());
    assert_eq!(acks, [MavResult::MAV_RESULT_DENIED]);
    assert_eq!(texts, ["vehicle already armed"]);
    rig.run(10.0);
    assert!(rig.flight_commands().is_empty(), "{:?}", rig.commands());
    assert!(rig.vehicle.setpoints.is_empty());
    assert!(!rig.subject.flying());
}

#[test]
fn a_scripted_start_checks_the_interlock_too() {
    let mut rig = service(StartPolicy::AtOnce, Autopilot::Px4, 2);
    rig.vehicle.armed = true;
    rig.run(10.0);
    assert_eq!(rig.subject.ended(), Some(false));
    let reports = rig.subject.take_finished();
    assert!(
        reports[0]
            .reason
            .contains("start refused: vehicle already armed"),
        "{}",
        reports[0].reason
    );
    assert!(rig.flight_commands().is_empty(), "{:?}", rig.commands());
}

#[test]
fn a_foreign_guided_mode_refuses_the_start() {
    let mut rig = service(StartPolicy::OnCommand, Autopilot::Ardupilot, 2);
    rig.vehicle.mode = crate::modes::ARDUPILOT_GUIDED;
    rig.run(2.0);
    let (acks, texts) = command(&mut rig, start());
    assert_eq!(acks, [MavResult::MAV_RESULT_DENIED]);
    assert_eq!(texts, ["vehicle in GUIDED mode, not set by us"]);
}

#[test]
fn abort_flies_the_route_back_lands_and_the_service_idles() {
    let mut rig = service(StartPolicy::OnCommand, Autopilot::Ardupilot, 30);
    rig.run(2.0);
    command(&mut rig, start());
    rig.run_until(120.0, |r| {
        r.subject
            .mission_report()
            .is_some_and(|m| m.views_taken >= 1)
    });
    let abort = command_long(MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, [0.0; 7], US, 0);
    assert_eq!(command(&mut rig, abort).0, [MavResult::MAV_RESULT_ACCEPTED]);
    rig.run_until(120.0, |r| !r.subject.flying());
    // The default finish: the route back over the takeoff point and a landing there,
    // never the autopilot's RTL (which climbs to its own height, over the box's top).
    let cmds = rig.commands();
    assert!(cmds.contains(&MavCmd::MAV_CMD_NAV_LAND), "{cmds:?}");
    assert!(
        !cmds.contains(&MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH),
        "{cmds:?}"
    );
    let r = rig.subject.take_finished().remove(0);
    assert!(!r.ok);
    assert!(
        r.reason.contains("aborted by ground station"),
        "{}",
        r.reason
    );
    // Nothing to abort now.
    let abort = command_long(MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, [0.0; 7], US, 0);
    assert_eq!(command(&mut rig, abort).0, [MavResult::MAV_RESULT_DENIED]);
}

#[test]
fn model_actions_are_handed_out_and_answered() {
    let mut rig = service(StartPolicy::OnCommand, Autopilot::Ardupilot, 2);
    rig.run(2.0);
    let activate = ModelAction::Activate { crc32: 0xdead_beef };
    let before = rig.sent.len();
    let outs = rig
        .subject
        .handle(Input::Mavlink(&from_gcs(model_command(activate, US, 0))));
    assert!(outs.contains(&Output::Model(activate)));
    rig.deliver(outs);
    assert_eq!(answers(&rig, before).0, [MavResult::MAV_RESULT_IN_PROGRESS]);
    // While it runs, a start waits.
    assert_eq!(command(&mut rig, start()).0, [MavResult::MAV_RESULT_DENIED]);
    let model = ActiveModel {
        name: "new.onnx".into(),
        sha256: "ab".repeat(32),
        contract_version: 3,
        bytes: 10,
        path: "/x/abab.onnx".into(),
    };
    let before = rig.sent.len();
    let done = ModelDone {
        action: activate,
        result: Ok(model.clone()),
    };
    rig.feed(Input::Model(&done));
    let (acks, texts) = answers(&rig, before);
    assert_eq!(acks, [MavResult::MAV_RESULT_ACCEPTED]);
    assert_eq!(texts[1], format!("sha256 1/2 {}", "ab".repeat(16)));
    assert_eq!(rig.subject.active_model(), Some(&model));
}

#[test]
fn activation_is_refused_while_armed_or_flying() {
    let mut rig = service(StartPolicy::OnCommand, Autopilot::Ardupilot, 2);
    rig.vehicle.armed = true;
    rig.run(2.0);
    let (acks, texts) = command(&mut rig, model_command(ModelAction::Rollback, US, 0));
    assert_eq!(acks, [MavResult::MAV_RESULT_DENIED]);
    assert_eq!(texts, ["refused while armed"]);
    rig.vehicle.armed = false;
    rig.run(2.0);
    command(&mut rig, start());
    let activate = model_command(ModelAction::Activate { crc32: 1 }, US, 0);
    let (acks, texts) = command(&mut rig, activate);
    assert_eq!(acks, [MavResult::MAV_RESULT_DENIED]);
    assert_eq!(texts, ["refused during a mission"]);
}

/// Plans as `frontier` and counts its plans.
struct Counted(Frontier<G>, Arc<AtomicUsize>);

impl Planner<G> for Counted {
    fn name(&self) -> &'static str {
        "counted"
    }

    fn plan(&mut self, ctx: &PlanContext<'_, G>) -> Result<Viewpoint, PlanError> {
        self.1.fetch_add(1, Ordering::SeqCst);
        self.0.plan(ctx)
    }

    fn reset(&mut self, seed: u64) {
        self.0.reset(seed);
    }

    fn considered(&self) -> &[Viewpoint] {
        self.0.considered()
    }
}

/// Issue 29: the planner (a model loaded and optimised by tract) was built on the loop
/// as the start command was handled, and the setpoint stream waited on it. Built on its
/// thread, the start is answered at once and the mission plans with it once it is built.
#[test]
fn a_start_is_answered_while_the_planner_builds_and_the_mission_flies_it() {
    const BUILD: Duration = Duration::from_millis(500);
    // The longest deadline the config allows: the rounds wait on real threads against
    // the manual clock (see the mission test of a wedged planner).
    let cfg = config("[mission]\nviews = 3\n[planner]\ntime_budget_s = 0.8");
    let clock = ManualClock::new();
    let plans = Arc::new(AtomicUsize::new(0));
    let built = Arc::new(AtomicBool::new(false));
    let (counter, done) = (Arc::clone(&plans), Arc::clone(&built));
    let planners: PlannerFactory = Box::new(move |cfg: &Config, _| {
        let (counter, done) = (Arc::clone(&counter), Arc::clone(&done));
        PlannerWithFallback::building(PlannerName::Policy, cfg.mission.seed, move || {
            std::thread::sleep(BUILD);
            done.store(true, Ordering::SeqCst);
            let p = Counted(crate::planners::frontier(1), counter);
            Ok(Box::new(p) as BoxedPlanner)
        })
    });
    let s = Service::new(
        cfg.clone(),
        clock.clone(),
        StartPolicy::OnCommand,
        None,
        planners,
    );
    let mut rig = Rig::with(cfg, clock, s, Autopilot::Px4);
    rig.run(2.0);
    let t0 = Instant::now();
    let (acks, _) = command(&mut rig, start());
    let took = t0.elapsed();
    assert_eq!(acks, [MavResult::MAV_RESULT_ACCEPTED]);
    assert!(rig.subject.flying());
    assert!(
        took < Duration::from_millis(100),
        "the start held the loop {took:?}: the planner was built on it"
    );
    assert!(!built.load(Ordering::SeqCst), "built meanwhile, elsewhere");
    while rig.t < 300.0 && rig.subject.flying() {
        rig.step();
        let planning = rig.subject.mission.as_ref().is_some_and(Mission::planning);
        if planning {
            // Real time for the threads: the build, then the plan.
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    let r = rig.subject.take_finished().remove(0);
    assert!(r.ok, "{}", r.reason);
    assert_eq!(r.views_taken, 3);
    assert_eq!(r.planner, "policy");
    assert!(built.load(Ordering::SeqCst));
    let planned = plans.load(Ordering::SeqCst);
    assert!(planned >= 1, "the built planner planned no view");
    // Two rounds after the first capture: at least one flew the built planner's view.
    assert!(r.fallbacks < 2, "{r:?}");
}

#[test]
fn a_flood_of_refused_commands_gets_one_answer_per_sender_a_second() {
    let mut rig = service(StartPolicy::OnCommand, Autopilot::Ardupilot, 2);
    rig.vehicle.armed = true;
    rig.run(2.0);
    let before = rig.sent.len();
    for _ in 0..1000 {
        rig.feed(Input::Mavlink(&from_gcs(start())));
    }
    let (acks, texts) = answers(&rig, before);
    assert_eq!(
        acks,
        [MavResult::MAV_RESULT_DENIED],
        "1000 refusals, one answer"
    );
    assert_eq!(texts, ["vehicle already armed"]);
    rig.run(1.5);
    assert_eq!(
        command(&mut rig, start()).0,
        [MavResult::MAV_RESULT_DENIED],
        "a second later the sender is answered again"
    );
    assert!(!rig.subject.flying());
}
