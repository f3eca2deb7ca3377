//! Planning the next view through the one fallback path, and holding when none comes.

use hestia_core::planner::{LOOK_AROUNDS_IN_ROW, MIN_ROOM_VOXELS, Viewpoint, look_around};

use super::*;
use crate::recorder::{Level, PlanRecord, Record};
use crate::scan::PlanRound;

impl ViewCycle {
    /// Begins planning the next view; on a planner thread the answer comes to
    /// [`Self::poll_plan`] while the loop goes on.
    pub(super) fn plan_next<C: Clock>(&mut self, at: &Now<'_, C>, out: &mut Vec<ViewStep>) {
        let boxed_in = at
            .tel
            .position
            .filter(|_| self.look_arounds_in_row < LOOK_AROUNDS_IN_ROW)
            .and_then(|h| self.scan.boxed_in(at.cfg, &h.enu));
        if let Some(vp) = boxed_in {
            let why = format!("fewer than {MIN_ROOM_VOXELS} voxels reachable from here");
            return self.turn_in_place(vp, why, at, out);
        }
        let started = at.clock.now();
        match self
            .scan
            .begin_plan(at.cfg, at.tel.current_pose(), at.clock)
        {
            Some(round) => self.planned(round, started, at, out),
            None => self.state = ViewState::Plan { started },
        }
    }

    /// The plan begun at `started`, once it has come.
    pub(super) fn poll_plan<C: Clock>(
        &mut self,
        started: Duration,
        at: &Now<'_, C>,
        out: &mut Vec<ViewStep>,
    ) {
        if let Some(round) = self.scan.poll_plan(at.tel.current_pose(), at.clock) {
            self.planned(round, started, at, out);
        }
    }

    fn planned<C: Clock>(
        &mut self,
        round: PlanRound,
        started: Duration,
        at: &Now<'_, C>,
        out: &mut Vec<ViewStep>,
    ) {
        let views = self.scan.views();
        if let Some(from) = &round.from {
            out.push(ViewStep::Record(Record::Plan(PlanRecord::new(
                views,
                self.scan.planner(),
                from,
                &round.result,
                at.clock.now().saturating_sub(started).as_secs_f64(),
            ))));
        }
        let planned = match round.result {
            Ok(p) => p,
            Err(why) => return self.look_around_or_hold(why, at, out),
        };
        self.look_arounds_in_row = 0;
        if planned.guarded {
            self.counts.guarded += 1;
            log::info!(
                "view {}: the planner's first choice repeated an earlier view; took its next best",
                views + 1
            );
        }
        self.go_to(planned.viewpoint, Queued::No, at, out);
    }

    /// No planner gave a view: before holding, turn in place toward the unseen space
    /// near the vehicle and capture (`planner::look_around`, the simulator's rule too),
    /// at most `LOOK_AROUNDS_IN_ROW` times before a view is flown. Turning in place is
    /// safe; what it sees may make somewhere reachable.
    fn look_around_or_hold<C: Clock>(
        &mut self,
        why: String,
        at: &Now<'_, C>,
        out: &mut Vec<ViewStep>,
    ) {
        let here = at.tel.position.map(|p| p.enu);
        let turn = here
            .filter(|_| self.look_arounds_in_row < LOOK_AROUNDS_IN_ROW)
            .and_then(|h| look_around(self.scan.grid(), &h, &at.cfg.camera.intrinsics));
        let Some(vp) = turn else {
            return self.hold_for_replan(why, at, out);
        };
        self.turn_in_place(vp, format!("no viewpoint ({why})"), at, out);
    }

    /// Captures from where the vehicle is, turned to `vp`, because of `why`.
    fn turn_in_place<C: Clock>(
        &mut self,
        vp: Viewpoint,
        why: String,
        at: &Now<'_, C>,
        out: &mut Vec<ViewStep>,
    ) {
        self.look_arounds_in_row += 1;
        self.counts.look_arounds += 1;
        let text = format!(
            "{why}: looking around from here first ({} of {LOOK_AROUNDS_IN_ROW})",
            self.look_arounds_in_row
        );
        log::warn!("{text}");
        out.push(ViewStep::Record(Record::Event {
            level: Level::Warning,
            text,
        }));
        self.go_to(vp, Queued::No, at, out);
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
            self.end(
                false,
                format!(
                    "no viewpoint after {} planning rounds: {why}",
                    self.plan_failures_in_row
                ),
                at,
                out,
            );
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
