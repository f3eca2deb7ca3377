//! The view cycle: flying to a viewpoint, settling, capturing, fusing and planning the next.

use super::*;

impl<C: Clock> Mission<C> {
    pub(super) fn next_view(&mut self, now: Duration, _out: &mut [Output]) {
        if let Some(vp) = self.pending_views.pop_front() {
            self.go_to(vp, now);
        } else {
            self.plan_next(now);
        }
    }

    pub(super) fn go_to(&mut self, vp: Viewpoint, now: Duration) {
        let Some(position) = self.guard.confine(&vp.position) else {
            log::warn!("viewpoint is not finite: holding");
            self.hold_for_replan(now, "viewpoint not finite".into());
            return;
        };
        let Ok(pose) = CameraPose::look_at(position, vp.look_at) else {
            self.hold_for_replan(now, "viewpoint gives no camera pose".into());
            return;
        };
        log::info!(
            "view {}: flying to ({:.2}, {:.2}, {:.2}) yaw {:.1} pitch {:.1}",
            self.report.views_taken + 1,
            position.x,
            position.y,
            position.z,
            pose.yaw.to_degrees(),
            pose.pitch.to_degrees()
        );
        self.goal = Some(Goal {
            position,
            yaw: pose.yaw,
            pitch: pose.pitch,
        });
        self.target = Some((position, pose.yaw));
        self.last_gimbal_sent = None;
        self.phase = Phase::Fly { since: now };
    }

    pub(super) fn settled(&mut self, goal: &Goal, now: Duration) -> bool {
        let s = &self.cfg.settle;
        let Some(p) = self.position else { return false };
        if now.saturating_sub(p.received).as_secs_f64() > self.cfg.timeouts.position_s {
            return false;
        }
        let Some(yaw) = self.yaw else { return false };
        let gimbal_ok = match self.gimbal {
            Some((t, pitch)) if now.saturating_sub(t) <= Duration::from_secs(1) => {
                angle_error(pitch, goal.pitch) <= s.gimbal_pitch_deg.to_radians()
            }
            Some(_) => false,
            None => {
                if !self.warned_no_gimbal {
                    self.warned_no_gimbal = true;
                    log::warn!("no GIMBAL_DEVICE_ATTITUDE_STATUS: assuming the commanded pitch");
                }
                true
            }
        };
        (p.enu - goal.position).norm() <= s.position_m
            && angle_error(yaw, goal.yaw) <= s.yaw_deg.to_radians()
            && p.velocity.norm() <= s.speed_m_s
            && gimbal_ok
    }

    pub(super) fn request_capture(&mut self, now: Duration, attempts: u32, out: &mut Vec<Output>) {
        let seq = self.next_seq;
        self.next_seq = self.next_seq.wrapping_add(1).max(1);
        let fc_time_us = self.position.map_or(0, |p| p.fc_us);
        self.phase = Phase::Capture {
            seq,
            sent_at: now,
            attempts: attempts + 1,
        };
        out.push(Output::Capture { seq, fc_time_us });
    }

    pub(super) fn retry_capture(&mut self, now: Duration, attempts: u32, out: &mut Vec<Output>) {
        if attempts > self.cfg.timeouts.capture_retries {
            self.finish_mission(
                false,
                format!("camera: no usable depth frame after {attempts} requests"),
                now,
            );
        } else {
            self.request_capture(now, attempts, out);
        }
    }

    /// Camera pose at a frame's timestamp: position and yaw interpolated from telemetry,
    /// pitch from the gimbal's reports (the commanded pitch when it never reports).
    pub(super) fn pose_at(&self, t_us: u64) -> Option<CameraPose> {
        let position = self.positions.at(t_us)?;
        let yaw = self.yaws.at(t_us)?.0;
        let pitch = match self.pitches.latest() {
            Some(_) => self.pitches.at(t_us)?.0,
            None => self.goal.map_or(0.0, |g| g.pitch),
        };
        CameraPose::new(position, yaw, pitch).ok()
    }

    pub(super) fn after_capture(&mut self, now: Duration) {
        let views = self.report.views_taken;
        if views >= self.cfg.mission.views {
            self.finish_mission(true, format!("view budget reached ({views} views)"), now);
        } else if self.cfg.mission.target_coverage < 1.0
            && self.coverage_estimate() >= self.cfg.mission.target_coverage
        {
            self.finish_mission(
                true,
                format!(
                    "coverage estimate {:.3} reached the target",
                    self.coverage_estimate()
                ),
                now,
            );
        } else if let Some(vp) = self.pending_views.pop_front() {
            self.go_to(vp, now);
        } else {
            self.plan_next(now);
        }
    }

    pub(super) fn plan_next(&mut self, now: Duration) {
        let Some(pose) = self.last_pose.or_else(|| self.current_pose()) else {
            self.hold_for_replan(now, "no camera pose to plan from".into());
            return;
        };
        let views = self.report.views_taken;
        let image = (!self.image.is_empty()).then(|| ImageView {
            width: self.image_size.0,
            height: self.image_size.1,
            data: &self.image,
        });
        let ctx = PlanContext {
            grid: &self.grid,
            pose,
            limits: self.cfg.limits_for(views),
            intrinsics: self.cfg.intrinsics(),
            views_taken: views,
            budget: self.cfg.mission.views,
            image,
        };
        let budget = Duration::from_secs_f64(self.cfg.planner.time_budget_s);
        let run = |planner: &mut dyn Planner<G>, clock: &C| -> Result<Viewpoint, String> {
            let t0 = clock.now();
            let r = planner.plan(&ctx);
            let took = clock.now().saturating_sub(t0);
            match r {
                _ if took > budget => Err(format!(
                    "over its time budget ({:.3} s > {:.3} s)",
                    took.as_secs_f64(),
                    budget.as_secs_f64()
                )),
                Ok(vp) if vp.pose().is_ok() => Ok(vp),
                Ok(_) => Err("returned a non-finite viewpoint".into()),
                Err(e) => Err(e.to_string()),
            }
        };
        let guarded = self.planner.guarded();
        let mut result = run(self.planner.as_mut(), &self.clock);
        if self.planner.guarded() > guarded {
            self.report.guarded += 1;
            log::info!(
                "view {}: the planner's first choice repeated an earlier view; took its next best",
                views + 1
            );
        }
        if let Err(why) = &result {
            self.report.fallbacks += 1;
            if self.planner_name != PlannerName::Frontier.as_str() {
                log::warn!(
                    "planner {} failed: {why}; falling back to frontier",
                    self.planner_name
                );
                result = run(&mut self.fallback, &self.clock)
                    .map_err(|e| format!("{why}; frontier: {e}"));
            } else {
                log::warn!("planner frontier failed: {why}");
            }
        }
        match result {
            Ok(vp) => {
                self.plan_failures_in_row = 0;
                self.go_to(vp, now);
            }
            Err(why) => self.hold_for_replan(now, why),
        }
    }

    pub(super) fn hold_for_replan(&mut self, now: Duration, why: String) {
        self.plan_failures_in_row += 1;
        self.report.holds += 1;
        if self.plan_failures_in_row >= self.cfg.planner.max_failures {
            self.finish_mission(
                false,
                format!(
                    "no viewpoint after {} planning rounds: {why}",
                    self.plan_failures_in_row
                ),
                now,
            );
            return;
        }
        log::warn!(
            "no viewpoint ({why}): holding position, planning again in {:.1} s",
            self.cfg.planner.retry_s
        );
        self.hold_here();
        self.phase = Phase::Hold {
            until: now + Duration::from_secs_f64(self.cfg.planner.retry_s),
        };
    }

    pub(super) fn current_pose(&self) -> Option<CameraPose> {
        let p = self.position?;
        let pitch = self.gimbal.map_or(0.0, |g| g.1);
        CameraPose::new(p.enu, self.yaw?, pitch).ok()
    }

    pub(super) fn hold_here(&mut self) {
        if let (Some(p), Some(yaw)) = (self.position, self.yaw) {
            self.target = Some((p.enu, yaw));
        }
    }
}
