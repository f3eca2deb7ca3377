//! The way home: the route back over the takeoff point, and the mission's end.

use super::*;

impl ViewCycle {
    /// The mission is over. A return (`mission.finish = "home"` or `"rtl"`) first flies
    /// the route back over the takeoff point; then the session lands there (`home`) or
    /// hands over to the autopilot's RTL (`rtl`). With no route back (or no position, or
    /// the straight test switch) the session's finish starts from where the vehicle is.
    pub(super) fn end<C: Clock>(
        &mut self,
        ok: bool,
        reason: String,
        at: &Now<'_, C>,
        out: &mut Vec<ViewStep>,
    ) {
        if !self.deferred.is_empty() {
            log::warn!(
                "{} configured views were never reached by a route: not flown",
                self.deferred.len()
            );
            self.counts.unreachable_views += self.deferred.len() as u64;
            self.deferred.clear();
        }
        let homing = matches!(at.cfg.mission.finish, Finish::Home | Finish::Rtl)
            && at.cfg.planner.transit == Transit::Route
            && self.ending.is_none();
        let (Some(launch), Some(here), true) =
            (self.launch, at.tel.position.map(|p| p.enu), homing)
        else {
            out.push(ViewStep::Finish { ok, reason });
            return;
        };
        let home = at.cfg.safety.takeoff_point(launch);
        if (here - home).norm() <= at.cfg.settle.position_m {
            out.push(ViewStep::Finish { ok, reason });
            return;
        }
        match self.plan_route(&here, &home, at) {
            Ok(route) => {
                log::info!(
                    "returning over the takeoff point ({:.2}, {:.2}, {:.2}) first: route {:.1} m in {} legs",
                    home.x,
                    home.y,
                    home.z,
                    route.length(),
                    route.legs()
                );
                self.counts.route_m += f64::from(route.length());
                self.goal = Some(Goal {
                    position: home,
                    yaw: at.tel.yaw.unwrap_or(0.0),
                    pitch: 0.0,
                });
                self.ending = Some((ok, reason));
                self.start_route(route, &here, at, out);
                self.state = ViewState::Return { since: at.now };
            }
            Err(e) => {
                out.push(said(
                    Level::Warning,
                    format!("no route back over the takeoff point ({e}): RTL from here"),
                ));
                out.push(ViewStep::Finish { ok, reason });
            }
        }
    }

    /// Flying the route back: replanned when the vehicle strays, finished over the
    /// takeoff point or when the flight timeout runs out.
    pub(super) fn fly_home<C: Clock>(
        &mut self,
        since: Duration,
        at: &Now<'_, C>,
        out: &mut Vec<ViewStep>,
    ) {
        let Some(goal) = self.goal else { return };
        let arrived = at
            .tel
            .position
            .is_some_and(|p| (p.enu - goal.position).norm() <= at.cfg.settle.position_m);
        let late = at.now.saturating_sub(since).as_secs_f64() > at.cfg.timeouts.fly_s;
        if !(arrived || late) && self.keep_on_route(&goal, at, out) {
            return;
        }
        if late && !arrived {
            log::warn!(
                "not over the takeoff point within {:.0} s: RTL from here",
                at.cfg.timeouts.fly_s
            );
        }
        self.transit = None;
        self.state = ViewState::Idle;
        let (ok, reason) = self.ending.take().unwrap_or((false, String::new()));
        out.push(ViewStep::Finish { ok, reason });
    }
}
