//! The telemetry dropout (`--telemetry-dropout-at-view`): when it starts, and what the
//! vehicle and the companion's setpoints did while the pose streams were withheld.

use hestia_core::Vec3;

use super::autopilot::Autopilot;
use super::events::DropoutReport;

/// Follows one dropout from its start to its end.
#[derive(Debug, Clone, Default)]
pub struct DropoutWatch {
    /// The dropout, once started.
    report: Option<DropoutReport>,
    /// Where the vehicle was when it started.
    anchor: Vec3,
    /// Setpoints received before it started.
    setpoints_before: u64,
    /// Setpoints received during it.
    setpoints: u64,
    /// Where the vehicle was at the start of the second half.
    late_anchor: Option<Vec3>,
    /// The first setpoint of the second half.
    late_setpoint_anchor: Option<Vec3>,
    /// Setpoints received up to the last step tracked.
    last_setpoint_count: u64,
}

impl DropoutWatch {
    /// Starts the dropout at `t` for `duration_s` unless one has started already;
    /// returns its (start, end) when it starts.
    pub fn start(&mut self, t: f64, duration_s: f64, ap: &Autopilot) -> Option<(f64, f64)> {
        if self.report.is_some() {
            return None;
        }
        self.report = Some(DropoutReport {
            start_s: t,
            end_s: t + duration_s,
            setpoints: 0,
            max_drift_m: 0.0,
            late_drift_m: 0.0,
            late_setpoint_spread_m: 0.0,
            end_offset_m: None,
        });
        self.late_anchor = None;
        self.late_setpoint_anchor = None;
        self.setpoints_before = ap.audit.setpoints;
        self.anchor = ap.body.pos;
        Some((t, t + duration_s))
    }

    /// Whether one has started.
    pub fn started(&self) -> bool {
        self.report.is_some()
    }

    /// Records the vehicle and its last setpoint at `t`; whether telemetry is withheld.
    pub fn track(&mut self, t: f64, ap: &Autopilot) -> bool {
        let in_dropout = match self.report.as_mut() {
            Some(d) if t < d.end_s => {
                d.max_drift_m = d.max_drift_m.max((ap.body.pos - self.anchor).norm());
                if t >= (d.start_s + d.end_s) / 2.0 {
                    let anchor = *self.late_anchor.get_or_insert(ap.body.pos);
                    d.late_drift_m = d.late_drift_m.max((ap.body.pos - anchor).norm());
                    if ap.audit.setpoints != self.last_setpoint_count
                        && let Some(sp) = ap.last_setpoint
                    {
                        let anchor = *self.late_setpoint_anchor.get_or_insert(sp);
                        d.late_setpoint_spread_m =
                            d.late_setpoint_spread_m.max((sp - anchor).norm());
                    }
                }
                self.last_setpoint_count = ap.audit.setpoints;
                d.end_offset_m = ap.last_setpoint.map(|sp| (ap.body.pos - sp).norm());
                true
            }
            _ => false,
        };
        if in_dropout {
            self.setpoints = ap.audit.setpoints - self.setpoints_before;
        }
        in_dropout
    }

    /// The dropout's report, if one happened.
    pub fn finish(self) -> Option<DropoutReport> {
        let setpoints = self.setpoints;
        self.report.map(|d| DropoutReport { setpoints, ..d })
    }
}
