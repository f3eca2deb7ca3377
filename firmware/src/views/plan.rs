//! Planning the next view through the one fallback path, and holding when none comes.

use hestia_core::planner::{ImageView, PlanContext};

use super::*;
use crate::recorder::{Level, PlanRecord, Record};

impl ViewCycle {
    pub(super) fn plan_next<C: Clock>(&mut self, at: &Now<'_, C>, out: &mut Vec<ViewStep>) {
        let Some(pose) = self.last_pose.or_else(|| at.tel.current_pose()) else {
            self.hold_for_replan("no camera pose to plan from".into(), at, out);
            return;
        };
        let views = self.counts.views_taken;
        let image = (!self.image.is_empty()).then(|| ImageView {
            width: self.image_size.0,
            height: self.image_size.1,
            data: &self.image,
        });
        let ctx = PlanContext {
            grid: &self.grid,
            pose,
            limits: at.cfg.limits_for(views),
            intrinsics: at.cfg.camera.intrinsics,
            views_taken: views,
            budget: at.cfg.mission.views,
            image,
        };
        let budget = Duration::from_secs_f64(at.cfg.planner.time_budget_s);
        let started = at.clock.now();
        match self.planner.plan_within(&ctx, at.clock, Some(budget)) {
            Ok(planned) => {
                out.push(ViewStep::Record(Record::Plan(PlanRecord::new(
                    views,
                    self.planner.flying(),
                    &planned.viewpoint,
                    planned.guarded,
                    planned.fell_back.clone(),
                    at.clock.now().saturating_sub(started).as_secs_f64(),
                ))));
                if planned.guarded {
                    self.counts.guarded += 1;
                    log::info!(
                        "view {}: the planner's first choice repeated an earlier view; took its next best",
                        views + 1
                    );
                }
                self.plan_failures_in_row = 0;
                self.go_to(planned.viewpoint, at, out);
            }
            Err(why) => self.hold_for_replan(why, at, out),
        }
    }

    pub(super) fn hold_for_replan<C: Clock>(
        &mut self,
        why: String,
        at: &Now<'_, C>,
        out: &mut Vec<ViewStep>,
    ) {
        self.plan_failures_in_row += 1;
        self.counts.holds += 1;
        let p = &at.cfg.planner;
        if self.plan_failures_in_row >= p.max_failures {
            out.push(ViewStep::Finish {
                ok: false,
                reason: format!(
                    "no viewpoint after {} planning rounds: {why}",
                    self.plan_failures_in_row
                ),
            });
            return;
        }
        log::warn!(
            "no viewpoint ({why}): holding position, planning again in {:.1} s",
            p.retry_s
        );
        out.push(ViewStep::Record(Record::Event {
            level: Level::Warning,
            text: format!("no viewpoint ({why}): holding"),
        }));
        out.push(ViewStep::HoldHere);
        self.state = ViewState::Hold {
            until: at.now + Duration::from_secs_f64(p.retry_s),
        };
    }
}
