//! Planning the next view through the one fallback path, and holding when none comes.

use hestia_core::planner::{LOOK_AROUNDS_IN_ROW, MIN_ROOM_VOXELS, Viewpoint, look_around};

/// Most views flown toward one configured view that waits for a route: each gets the
/// vehicle a voxel nearer it at least, and the rest of the scan is the planners'.
pub(super) const APPROACHES_PER_VIEW: usize = 4;
/// Planned views flown while a configured view waits before the first approach: what
/// the planners see for coverage often opens the route anyway (measured on the unit
/// rig's block: approaching at once took the view that would have reached it).
pub(super) const PLANNED_BEFORE_APPROACH: usize = 2;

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

    /// Flies toward the configured view that has waited longest, when no route reaches it
    /// yet, the planners have flown [`PLANNED_BEFORE_APPROACH`] views since it began to
    /// wait, and a reachable view is along the way to it (`planner::approach`): the
    /// planners choose for coverage, and would leave the operator's view waiting the whole
    /// scan. Whether
    /// a view was flown (or the round held) instead of a plan.
    pub(super) fn approach<C: Clock>(
        &mut self,
        here: &Vec3,
        at: &Now<'_, C>,
        out: &mut Vec<ViewStep>,
    ) -> bool {
        if self.approaches_to_first >= APPROACHES_PER_VIEW
            || self.planned_while_waiting < PLANNED_BEFORE_APPROACH
        {
            return false;
        }
        let Some(goal) = self
            .deferred
            .first()
            .and_then(|v| at.cfg.safety.limits.confine(&v.position))
        else {
            return false;
        };
        let Some(vp) = self.scan.approach(at.cfg, here, &goal) else {
            return false;
        };
        self.approaches_to_first += 1;
        self.counts.approaches += 1;
        let text = format!(
            "view {}: no route reaches the configured view at ({:.1}, {:.1}, {:.1}) yet: flying toward it ({} of {APPROACHES_PER_VIEW})",
            self.scan.views() + 1,
            goal.x,
            goal.y,
            goal.z,
            self.approaches_to_first
        );
        out.push(said(Level::Info, text));
        self.go_to(vp, Queued::No, at, out);
        true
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
        if !self.deferred.is_empty() {
            self.planned_while_waiting += 1;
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
            .and_then(|h| {
                look_around(
                    self.scan.grid(),
                    &h,
                    &at.cfg.camera.intrinsics,
                    self.scan.taken(),
                )
            });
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
        out.push(said(Level::Warning, text));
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
