//! The periodic step: staleness checks, the phase machine's advance, the setpoint stream.

use super::*;

impl<C: Clock> Mission<C> {
    pub(super) fn step(&mut self, now: Duration, out: &mut Vec<Output>) {
        if self
            .last_heartbeat_sent
            .is_none_or(|t| now.saturating_sub(t) >= Duration::from_secs(1))
        {
            self.last_heartbeat_sent = Some(now);
            out.push(Output::Send(self.heartbeat()));
        }
        if self.outcome.is_some() {
            return;
        }
        if let Some(fc) = self.fc {
            let silent = now.saturating_sub(fc.last_heartbeat);
            if silent.as_secs_f64() > self.cfg.timeouts.heartbeat_s {
                self.commander.abandon();
                self.streaming = false;
                self.end(
                    false,
                    format!(
                        "flight controller heartbeat lost for {:.1} s: mission stopped, no longer commanding",
                        silent.as_secs_f64()
                    ),
                );
                return;
            }
        }
        if self.in_control()
            && self.mode_confirmed
            && let Some(fc) = self.fc
            && fc.custom_mode != self.control_mode()
        {
            self.streaming = false;
            self.commander.abandon();
            self.end(
                false,
                format!(
                    "flight controller left {} (custom mode {}): control is with the flight controller / pilot",
                    self.control_mode_name(),
                    fc.custom_mode
                ),
            );
            return;
        }
        match self.commander.poll(now) {
            CommandPoll::Wait => {}
            CommandPoll::Resend(m) => {
                log::warn!(
                    "no COMMAND_ACK yet for {:?}: resending",
                    self.commander.current()
                );
                out.push(Output::Send(m));
            }
            CommandPoll::Done(o) => self.on_command_done(o, now, out),
        }
        if self.outcome.is_some() {
            return;
        }
        self.check_staleness(now);
        if self.outcome.is_some() {
            return;
        }
        if self.holding_since.is_none() {
            self.advance(now, out);
        }
        if self.outcome.is_some() {
            return;
        }
        self.stream_setpoint(now, out);
    }

    pub(super) fn check_staleness(&mut self, now: Duration) {
        let watched = self.streaming || matches!(self.phase, Phase::Climb { .. });
        if !watched {
            self.holding_since = None;
            return;
        }
        let age = self
            .position
            .map_or(Duration::MAX, |p| now.saturating_sub(p.received));
        if age.as_secs_f64() <= self.cfg.timeouts.position_s {
            if self.holding_since.take().is_some() {
                log::info!("position fresh again: resuming");
            }
            return;
        }
        let since = *self.holding_since.get_or_insert_with(|| {
            log::warn!(
                "position older than {:.1} s: holding",
                self.cfg.timeouts.position_s
            );
            now
        });
        if now.saturating_sub(since).as_secs_f64() > self.cfg.timeouts.stale_abort_s
            && !matches!(
                self.phase,
                Phase::Finishing { .. } | Phase::Landing { .. } | Phase::Stopping { .. }
            )
        {
            self.holding_since = None;
            self.finish_mission(
                false,
                format!(
                    "position stale for over {:.0} s",
                    self.cfg.timeouts.stale_abort_s
                ),
                now,
            );
        }
    }

    pub(super) fn advance(&mut self, now: Duration, out: &mut Vec<Output>) {
        match self.phase {
            Phase::Connecting => {
                let fresh = self.position.is_some_and(|p| {
                    now.saturating_sub(p.received).as_secs_f64() <= self.cfg.timeouts.position_s
                });
                if let (Some(fc), true) = (self.fc, fresh) {
                    let launch = self.position.map(|p| p.enu).unwrap_or_default();
                    self.launch = Some(launch);
                    log::info!(
                        "launch position ({:.2}, {:.2}, {:.2})",
                        launch.x,
                        launch.y,
                        launch.z
                    );
                    self.setup = self.setup_steps(fc.autopilot);
                    self.initial_views(launch);
                    self.start_setup_step(0, now, out);
                } else if self.cfg.timeouts.connect_s > 0.0
                    && now.saturating_sub(self.started).as_secs_f64() > self.cfg.timeouts.connect_s
                {
                    let what = if self.fc.is_none() {
                        "flight controller heartbeat"
                    } else {
                        "LOCAL_POSITION_NED"
                    };
                    self.end(
                        false,
                        format!("no {what} within {:.0} s", self.cfg.timeouts.connect_s),
                    );
                }
            }
            Phase::Setup { step, since } => {
                if self.setup.get(step) == Some(&SetupStep::Prestream)
                    && now.saturating_sub(since) >= PX4_PRESTREAM
                {
                    self.start_setup_step(step + 1, now, out);
                }
            }
            Phase::Climb { since } => {
                let reached = self
                    .position
                    .is_some_and(|p| p.enu.z >= self.takeoff_point().z - CLIMB_TOLERANCE_M);
                if reached {
                    log::info!("takeoff height reached");
                    self.streaming = true;
                    self.next_view(now, out);
                } else if now.saturating_sub(since).as_secs_f64() > self.cfg.timeouts.takeoff_s {
                    self.finish_mission(false, "takeoff height not reached in time".into(), now);
                }
            }
            Phase::Fly { since } => {
                let Some(goal) = self.goal else { return };
                self.send_gimbal(goal.pitch, now, out);
                if self.settled(&goal, now) {
                    self.request_capture(now, 0, out);
                } else if now.saturating_sub(since).as_secs_f64() > self.cfg.timeouts.fly_s {
                    self.report.unsettled_captures += 1;
                    log::warn!(
                        "viewpoint not settled within {:.0} s: capturing from here",
                        self.cfg.timeouts.fly_s
                    );
                    self.request_capture(now, 0, out);
                }
            }
            Phase::Capture {
                sent_at, attempts, ..
            } => {
                if now.saturating_sub(sent_at).as_secs_f64() > self.cfg.timeouts.capture_s {
                    log::warn!("no depth frame within {:.1} s", self.cfg.timeouts.capture_s);
                    self.retry_capture(now, attempts, out);
                }
            }
            Phase::Hold { until } => {
                if now >= until {
                    self.plan_next(now);
                }
            }
            Phase::Finishing { .. } => {}
            Phase::Landing { since, still_since } => self.check_landed(now, since, still_since),
            Phase::Stopping { stage } => self.continue_stopping(stage, now, out),
            Phase::Done => {}
        }
    }
}
