//! The long-lived companion service. It starts **idle**: heartbeating as an onboard
//! controller, reading telemetry (and asking for the streams it needs,
//! [`crate::streams`]), commanding nothing. A mission starts only on a ground
//! station's `MAV_CMD_MISSION_START` addressed to us (or at once with `--start`), after
//! the start [`interlock`](crate::session::interlock); when the mission is over the service is idle again. A restart
//! never resumes or starts a mission by itself.
//!
//! Like [`Mission`], the service is pure and clock-driven: inputs in, outputs out. Model
//! activation (a child process and disk writes) is asked of the program as
//! [`Output::Model`] and its result comes back as [`Input::Model`], so the loop keeps
//! heartbeating meanwhile.

pub mod refusals;

use std::time::Duration;

use hestia_mavlink::ground::{self, Addressed, GroundCommand, ModelAction, SHA_LINE};
use hestia_mavlink::mavparse::ReplyTo;
use mavlink::dialects::ardupilotmega::{MavResult, MavSeverity, MavState};

use crate::clock::Clock;
use crate::config::Config;
use crate::enu_ned::LocalFrame;
use crate::fallback::PlannerWithFallback;
use crate::messages;
use crate::mission::{Input, Mission};
use crate::models::{ActiveModel, ModelDone};
use crate::output::Output;
use crate::report::Report;
use crate::session::interlock::{self, Refusal};
use crate::telemetry::Telemetry;
use refusals::Refusals;

/// A resent start within this long of the one that started the mission is the same
/// request (its ack was lost): accepted again, not refused as busy.
const START_RESEND_WINDOW: Duration = Duration::from_secs(5);

/// When a mission starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StartPolicy {
    /// On a ground station's start command; idle again afterwards.
    OnCommand,
    /// At once (scripted runs, `--start`); the service ends after that one mission.
    AtOnce,
}

/// Builds the planner for each mission from the active model. It is called on the loop
/// as the mission starts, so it must return at once: the program's factory hands the
/// build (a model loaded and optimised) to the planner's thread
/// ([`PlannerWithFallback::build_on_worker`]).
pub type PlannerFactory = Box<dyn FnMut(&Config, Option<&std::path::Path>) -> PlannerWithFallback>;

/// The service.
pub struct Service<C: Clock + Clone> {
    cfg: Config,
    clock: C,
    policy: StartPolicy,
    planners: PlannerFactory,
    /// The flight controller's state while idle (the mission holds it while flying).
    idle: Option<Telemetry>,
    mission: Option<Mission<C>>,
    /// Who started the mission in flight, and when.
    started: Option<(u8, u8, Duration)>,
    active_model: Option<ActiveModel>,
    /// A model action handed to the program and not yet done: (action, asked by, where
    /// its answer goes).
    model_busy: Option<(ModelAction, (u8, u8), ReplyTo)>,
    /// Refused commands answered at a bounded rate.
    refusals: Refusals,
    finished: Vec<Report>,
    /// `Some(ok)` once the service is over.
    ended: Option<bool>,
    stopping: bool,
    last_heartbeat: Option<Duration>,
}

impl<C: Clock + Clone> std::fmt::Debug for Service<C> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Service")
            .field("policy", &self.policy)
            .field("flying", &self.mission.is_some())
            .field("active_model", &self.active_model)
            .field("ended", &self.ended)
            .finish_non_exhaustive()
    }
}

impl<C: Clock + Clone> Service<C> {
    /// An idle service; `active_model` is the model the store holds (if any).
    pub fn new(
        cfg: Config,
        clock: C,
        policy: StartPolicy,
        active_model: Option<ActiveModel>,
        planners: PlannerFactory,
    ) -> Self {
        let m = &cfg.mavlink;
        let telemetry = Telemetry::new(
            LocalFrame::new(cfg.scene.origin_ned),
            m.target_system,
            m.target_component,
        );
        let mut s = Self {
            cfg,
            clock,
            policy,
            planners,
            idle: Some(telemetry),
            mission: None,
            started: None,
            active_model,
            model_busy: None,
            refusals: Refusals::default(),
            finished: Vec::new(),
            ended: None,
            stopping: false,
            last_heartbeat: None,
        };
        if policy == StartPolicy::AtOnce {
            // The session checks the interlock itself before its first command.
            s.start_mission(None);
        }
        s
    }

    /// `Some(ok)` once the service is over (the program exits).
    pub fn ended(&self) -> Option<bool> {
        self.ended
    }

    /// Whether a mission is flying.
    pub fn flying(&self) -> bool {
        self.mission.is_some()
    }

    /// The model the next mission flies.
    pub fn active_model(&self) -> Option<&ActiveModel> {
        self.active_model.as_ref()
    }

    /// The file the next mission's planner loads: the active model, else the configured
    /// (`None` unless the planner is `policy`).
    pub fn model_path(&self) -> Option<&std::path::Path> {
        if self.cfg.planner.name != crate::planners::PlannerName::Policy {
            return None;
        }
        self.active_model
            .as_ref()
            .map(|m| m.path.as_path())
            .or(self.cfg.planner.model.as_deref())
    }

    /// The running mission's report so far.
    pub fn mission_report(&self) -> Option<Report> {
        self.mission.as_ref().map(Mission::report)
    }

    /// Reports of the missions finished since the last call.
    pub fn take_finished(&mut self) -> Vec<Report> {
        std::mem::take(&mut self.finished)
    }

    /// Telemetry not believed since the service started (ground link, foreign senders).
    pub fn telemetry_ignored(&self) -> crate::telemetry::IgnoredTelemetry {
        self.telemetry().ignored
    }

    /// The telemetry, idle or flying.
    fn telemetry(&self) -> &Telemetry {
        match (&self.mission, &self.idle) {
            (Some(m), _) => m.telemetry(),
            (None, Some(t)) => t,
            (None, None) => unreachable!("the telemetry is always with the mission or idle"),
        }
    }

    /// Handles one input and returns what to do.
    pub fn handle(&mut self, input: Input<'_>) -> Vec<Output> {
        let mut out = Vec::new();
        if self.ended.is_some() {
            return out;
        }
        let now = self.clock.now();
        match input {
            Input::Mavlink(r) => {
                let us = (self.cfg.mavlink.system_id, self.cfg.mavlink.component_id);
                if let Some(cmd) = ground::addressed_to(&r.message, us) {
                    let from = (r.header.system_id as u8, r.header.component_id);
                    self.on_command(cmd, from, r.reply_to(), now, &mut out);
                } else if let Some(m) = &mut self.mission {
                    out.extend(m.handle(Input::Mavlink(r)));
                } else if let Some(t) = &mut self.idle {
                    t.on_mavlink(r, now);
                }
            }
            Input::Model(done) => self.on_model_done(done, &mut out),
            Input::Shutdown => {
                self.stopping = true;
                match &mut self.mission {
                    Some(m) => out.extend(m.handle(Input::Shutdown)),
                    None => {
                        if let Some(line) = self.refusals.summary_now() {
                            log::warn!("{line}");
                        }
                        log::info!("shutdown while idle");
                        self.ended = Some(true);
                    }
                }
            }
            other => {
                if let Some(m) = &mut self.mission {
                    out.extend(m.handle(other));
                }
            }
        }
        self.step(now, &mut out);
        out
    }

    /// After each input: a finished mission hands back to idle; idle, our heartbeat. A
    /// flying mission stepped itself on the input it was given.
    fn step(&mut self, now: Duration, out: &mut Vec<Output>) {
        if self.mission.as_ref().is_some_and(|m| m.outcome().is_some()) {
            self.end_mission();
        }
        if self.mission.is_none()
            && self.ended.is_none()
            && self
                .last_heartbeat
                .is_none_or(|t| now.saturating_sub(t) >= Duration::from_secs(1))
        {
            self.last_heartbeat = Some(now);
            out.push(Output::Announce(messages::heartbeat(
                MavState::MAV_STATE_STANDBY,
            )));
        }
        if let Some(line) = self.refusals.summary(now) {
            log::warn!("{line}");
        }
        // Idle too: an autopilot that streams nothing until asked gives no position,
        // and a start waits for one. Flying, the mission asks.
        if self.cfg.mavlink.request_streams
            && let Some(t) = &mut self.idle
        {
            out.extend(t.requests(now).into_iter().map(Output::Send));
        }
    }

    fn end_mission(&mut self) {
        let Some(m) = self.mission.take() else {
            return;
        };
        if let Some(line) = self.refusals.summary_now() {
            log::warn!("{line}");
        }
        let report = m.report();
        let ok = report.ok;
        self.idle = Some(m.into_telemetry());
        self.started = None;
        self.finished.push(report);
        if self.stopping || self.policy == StartPolicy::AtOnce {
            self.ended = Some(ok);
        } else {
            log::info!("mission over: idle, waiting for a start command");
        }
    }

    fn start_mission(&mut self, by: Option<(u8, u8)>) {
        let Some(telemetry) = self.idle.take() else {
            return;
        };
        let model = self.model_path().map(std::path::Path::to_path_buf);
        let planner = (self.planners)(&self.cfg, model.as_deref());
        log::info!("mission starting: planner {}", planner.flying());
        let now = self.clock.now();
        self.started = by.map(|(s, c)| (s, c, now));
        self.mission = Some(Mission::starting_from(
            self.cfg.clone(),
            self.clock.clone(),
            planner,
            telemetry,
        ));
    }

    fn on_command(
        &mut self,
        cmd: Addressed,
        from: (u8, u8),
        reply: ReplyTo,
        now: Duration,
        out: &mut Vec<Output>,
    ) {
        let verdict = match cmd.command {
            GroundCommand::Start => self.on_start(cmd, from, now),
            GroundCommand::Abort => match &mut self.mission {
                Some(m) => {
                    log::warn!("abort commanded by {from:?}");
                    out.extend(m.abort());
                    Ok(MavResult::MAV_RESULT_ACCEPTED)
                }
                None => Err("no mission to abort".to_string()),
            },
            GroundCommand::Model(action) => self.on_model_command(action, from),
            GroundCommand::Unsupported(c) => {
                if self.refusals.answer(from, c, now) {
                    out.push(Output::Reply(
                        reply,
                        messages::command_ack(c, MavResult::MAV_RESULT_UNSUPPORTED, from),
                    ));
                }
                return;
            }
        };
        match verdict {
            Ok(result) => {
                out.push(Output::Reply(
                    reply,
                    messages::command_ack(cmd.id, result, from),
                ));
                if let (GroundCommand::Model(action), MavResult::MAV_RESULT_IN_PROGRESS) =
                    (cmd.command, result)
                    && self.model_busy.is_none()
                {
                    self.model_busy = Some((action, from, reply));
                    out.push(Output::Model(action));
                }
            }
            // A flood of refused commands gets a bounded number of answers and log lines.
            Err(reason) if self.refusals.answer(from, cmd.id, now) => {
                log::warn!("{:?} from {from:?} refused: {reason}", cmd.id);
                out.push(Output::Reply(
                    reply,
                    messages::command_ack(cmd.id, MavResult::MAV_RESULT_DENIED, from),
                ));
                out.push(Output::Reply(
                    reply,
                    messages::status_text(MavSeverity::MAV_SEVERITY_WARNING, &reason),
                ));
            }
            Err(_) => {}
        }
    }

    fn on_start(
        &mut self,
        cmd: Addressed,
        from: (u8, u8),
        now: Duration,
    ) -> Result<MavResult, String> {
        if self.mission.is_some() {
            let same = self.started.is_some_and(|(s, c, t)| {
                (s, c) == from && cmd.resend && now.saturating_sub(t) < START_RESEND_WINDOW
            });
            return if same {
                Ok(MavResult::MAV_RESULT_ACCEPTED)
            } else {
                Err(Refusal::Busy.to_string())
            };
        }
        if self.model_busy.is_some() {
            return Err("model activation in progress".into());
        }
        interlock::check(self.telemetry()).map_err(|r| r.to_string())?;
        log::info!("start commanded by {from:?}");
        self.start_mission(Some(from));
        Ok(MavResult::MAV_RESULT_ACCEPTED)
    }

    fn on_model_command(
        &mut self,
        action: ModelAction,
        from: (u8, u8),
    ) -> Result<MavResult, String> {
        if let Some((busy, by, _)) = self.model_busy {
            // A resend of the request in progress gets "in progress" again.
            return if busy == action && by == from {
                Ok(MavResult::MAV_RESULT_IN_PROGRESS)
            } else {
                Err("another model action in progress".into())
            };
        }
        if matches!(action, ModelAction::Activate { .. } | ModelAction::Rollback) {
            if self.mission.is_some() {
                return Err("refused during a mission".into());
            }
            if self.telemetry().fc.is_some_and(|fc| fc.armed) {
                return Err("refused while armed".into());
            }
        }
        Ok(MavResult::MAV_RESULT_IN_PROGRESS)
    }

    fn on_model_done(&mut self, done: &ModelDone, out: &mut Vec<Output>) {
        let Some((action, by, reply)) = self.model_busy.take() else {
            return;
        };
        match &done.result {
            Ok(m) => {
                log::info!("{action:?}: active model {} sha256 {}", m.name, m.sha256);
                self.active_model = Some(m.clone());
                out.push(Output::Reply(
                    reply,
                    messages::command_ack(
                        ground::MODEL_COMMAND,
                        MavResult::MAV_RESULT_ACCEPTED,
                        by,
                    ),
                ));
                for line in model_status_lines(m) {
                    out.push(Output::Reply(
                        reply,
                        messages::status_text(MavSeverity::MAV_SEVERITY_INFO, &line),
                    ));
                }
            }
            Err(why) => {
                log::warn!("{action:?} refused: {why}");
                out.push(Output::Reply(
                    reply,
                    messages::command_ack(ground::MODEL_COMMAND, MavResult::MAV_RESULT_DENIED, by),
                ));
                out.push(Output::Reply(
                    reply,
                    messages::status_text(MavSeverity::MAV_SEVERITY_WARNING, why),
                ));
            }
        }
    }
}

/// The active model as STATUSTEXT lines (50 bytes each): the name and contract, then the
/// SHA-256 in two halves, which `hestia flash` joins.
pub fn model_status_lines(m: &ActiveModel) -> [String; 3] {
    let half = m.sha256.len() / 2;
    [
        format!("model {} contract {}", short(&m.name), m.contract_version),
        format!("{}{}", SHA_LINE[0], &m.sha256[..half]),
        format!("{}{}", SHA_LINE[1], &m.sha256[half..]),
    ]
}

/// A name short enough to leave room for the hash in a STATUSTEXT.
fn short(name: &str) -> &str {
    let mut end = name.len().min(24);
    while !name.is_char_boundary(end) {
        end -= 1;
    }
    &name[..end]
}

#[cfg(test)]
mod tests;
