//! The setpoint guard: the only way to make a [`SafeSetpoint`], and the link only sends
//! position targets made from one. Whatever a planner or the mission asks for, what
//! leaves is finite, inside the safe box and within `max_step` of the vehicle.

use hestia_core::camera::wrap_angle;
use hestia_core::{SceneBox, Vec3};
use thiserror::Error;

/// A position and yaw (scene ENU frame) that passed the guard. Fields are private: no
/// other code can construct one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafeSetpoint {
    position: Vec3,
    yaw: f32,
}

impl SafeSetpoint {
    /// Position (ENU metres), finite and inside the safe box.
    pub fn position(&self) -> Vec3 {
        self.position
    }

    /// Yaw (ENU radians), finite, in (-pi, pi].
    pub fn yaw(&self) -> f32 {
        self.yaw
    }
}

/// Why the guard built nothing: without a known, finite vehicle pose nothing is sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum GuardError {
    /// The vehicle's own position or yaw is not finite.
    #[error("vehicle pose is not finite: no setpoint can be made")]
    NoPose,
    /// The guard was configured with a bad box or step.
    #[error("guard needs a finite, non-empty safe box and a positive step")]
    BadLimits,
}

/// Counted here, reported in the `HESTIA_RESULT` line: the report crate owns the type.
pub use hestia_report::GuardStats;

/// A finite, non-empty safe box and a positive step limit: what a guard needs, checked
/// once (by the configuration) so the guard itself cannot fail to build.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuardLimits {
    safe: SceneBox,
    max_step: f32,
}

impl GuardLimits {
    /// Checks the box and the step.
    pub fn new(safe: SceneBox, max_step: f32) -> Result<Self, GuardError> {
        SceneBox::new(safe.min, safe.max).map_err(|_| GuardError::BadLimits)?;
        if !(max_step.is_finite() && max_step > 0.0) {
            return Err(GuardError::BadLimits);
        }
        Ok(Self { safe, max_step })
    }

    /// The safe box.
    pub fn safe_box(&self) -> SceneBox {
        self.safe
    }

    /// The step limit, metres.
    pub fn max_step(&self) -> f32 {
        self.max_step
    }

    /// The nearest point of the safe box to `target`, or `None` when it is not finite:
    /// a viewpoint the vehicle can actually reach.
    pub fn confine(&self, target: &Vec3) -> Option<Vec3> {
        target
            .iter()
            .all(|v| v.is_finite())
            .then(|| self.safe.clamp(target))
    }
}

/// Confines setpoints to the safe box and the step limit.
#[derive(Debug, Clone)]
pub struct SetpointGuard {
    safe: SceneBox,
    max_step: f32,
    stats: GuardStats,
}

impl SetpointGuard {
    /// A guard for `safe` with steps of at most `max_step` metres.
    pub fn new(safe: SceneBox, max_step: f32) -> Result<Self, GuardError> {
        GuardLimits::new(safe, max_step).map(Self::with_limits)
    }

    /// A guard for checked limits.
    pub fn with_limits(limits: GuardLimits) -> Self {
        Self {
            safe: limits.safe,
            max_step: limits.max_step,
            stats: GuardStats::default(),
        }
    }

    /// The safe box.
    pub fn safe_box(&self) -> &SceneBox {
        &self.safe
    }

    /// Counts so far.
    pub fn stats(&self) -> GuardStats {
        self.stats
    }

    /// A setpoint toward `target` / `yaw` for a vehicle at `current` / `current_yaw`.
    pub fn setpoint(
        &mut self,
        target: Vec3,
        yaw: f32,
        current: Vec3,
        current_yaw: f32,
    ) -> Result<SafeSetpoint, GuardError> {
        if !(current.iter().all(|v| v.is_finite()) && current_yaw.is_finite()) {
            return Err(GuardError::NoPose);
        }
        let mut target = target;
        let mut yaw = yaw;
        if !target.iter().all(|v| v.is_finite()) {
            self.stats.non_finite += 1;
            target = current;
        }
        if !yaw.is_finite() {
            self.stats.non_finite += 1;
            yaw = current_yaw;
        }
        let clamped = self.safe.clamp(&target);
        if clamped != target {
            self.stats.box_clamped += 1;
        }
        // From outside the box the way in (to its nearest point) counts against the step:
        // the setpoint is never farther from the vehicle than the step, or than the box
        // itself when that is farther.
        let base = self.safe.clamp(&current);
        let outside = (base - current).norm();
        if outside > 0.0 {
            self.stats.outside_box += 1;
        }
        let step = (self.max_step - outside).max(0.0);
        let d = clamped - base;
        let len = d.norm();
        let mut position = clamped;
        if len > step {
            self.stats.step_limited += 1;
            position = if step > 0.0 {
                base + d * (step / len)
            } else {
                base
            };
        }
        // Rounding must never leave the box.
        let position = self.safe.clamp(&position);
        debug_assert!(position.iter().all(|v| v.is_finite()));
        self.stats.built += 1;
        Ok(SafeSetpoint {
            position,
            yaw: wrap_angle(yaw),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn guard() -> SetpointGuard {
        SetpointGuard::new(
            SceneBox::new(Vec3::new(-5.0, -5.0, 1.0), Vec3::new(5.0, 5.0, 10.0)).unwrap(),
            2.0,
        )
        .unwrap()
    }

    #[test]
    fn near_target_inside_box_is_kept() {
        let mut g = guard();
        let s = g
            .setpoint(Vec3::new(1.0, 1.0, 3.0), 0.5, Vec3::new(0.0, 1.0, 3.0), 0.0)
            .unwrap();
        assert_eq!(s.position(), Vec3::new(1.0, 1.0, 3.0));
        assert!((s.yaw() - 0.5).abs() < 1e-5);
        assert_eq!(g.stats().step_limited + g.stats().box_clamped, 0);
    }

    #[test]
    fn outside_the_box_the_way_back_in_counts_against_the_step() {
        let mut g = guard();
        // 10 m east of the box, asked to fly to its west side.
        let cur = Vec3::new(15.0, 0.0, 3.0);
        let s = g
            .setpoint(Vec3::new(-4.0, 0.0, 3.0), 0.0, cur, 0.0)
            .unwrap();
        assert_eq!(s.position(), Vec3::new(5.0, 0.0, 3.0));
        assert_eq!(g.stats().outside_box, 1);
        // Every setpoint from anywhere outside is in the box, and no farther from the
        // vehicle than the step or, when the box is farther, than its nearest point.
        for (x, y, z) in [
            (20.0, 20.0, 0.0),
            (-9.0, 0.5, 30.0),
            (0.0, -6.0, 3.0),
            (0.0, 0.0, 0.5),
        ] {
            let cur = Vec3::new(x, y, z);
            let s = g.setpoint(Vec3::new(4.0, 4.0, 9.0), 0.0, cur, 0.0).unwrap();
            assert!(g.safe_box().contains(&s.position()));
            let nearest = (g.safe_box().clamp(&cur) - cur).norm();
            assert!((s.position() - cur).norm() <= nearest.max(2.0) + 1e-5);
        }
        // Just under the floor (on the ground before takeoff): it climbs into the box and
        // on toward the target, a whole step from the vehicle.
        let cur = Vec3::new(0.0, 0.0, 0.5);
        let s = g.setpoint(Vec3::new(0.0, 0.0, 9.0), 0.0, cur, 0.0).unwrap();
        assert!(
            (s.position() - Vec3::new(0.0, 0.0, 2.5)).norm() < 1e-5,
            "{:?}",
            s.position()
        );
        // Back inside, stepping toward the target resumes.
        let s = g
            .setpoint(Vec3::new(4.0, 0.0, 3.0), 0.0, Vec3::new(0.0, 0.0, 3.0), 0.0)
            .unwrap();
        assert!((s.position() - Vec3::new(2.0, 0.0, 3.0)).norm() < 1e-5);
    }

    #[test]
    fn far_target_is_step_limited() {
        let mut g = guard();
        let cur = Vec3::new(0.0, 0.0, 3.0);
        let s = g.setpoint(Vec3::new(4.0, 0.0, 3.0), 0.0, cur, 0.0).unwrap();
        assert!(((s.position() - cur).norm() - 2.0).abs() < 1e-5);
        assert_eq!(g.stats().step_limited, 1);
    }

    #[test]
    fn outside_box_and_non_finite_targets_are_confined() {
        let mut g = guard();
        let cur = Vec3::new(4.5, 0.0, 9.5);
        let s = g
            .setpoint(Vec3::new(50.0, 0.0, 40.0), 0.0, cur, 0.0)
            .unwrap();
        assert!(g.safe_box().contains(&s.position()));
        assert!((s.position() - cur).norm() <= 2.0 + 1e-5);
        let s = g
            .setpoint(Vec3::new(f32::NAN, 0.0, 3.0), f32::INFINITY, cur, 1.0)
            .unwrap();
        assert_eq!(s.position(), cur);
        assert!((s.yaw() - 1.0).abs() < 1e-5);
        assert_eq!(g.stats().non_finite, 2);
        assert_eq!(
            g.setpoint(cur, 0.0, Vec3::new(f32::NAN, 0.0, 0.0), 0.0),
            Err(GuardError::NoPose)
        );
    }

    #[test]
    fn vehicle_outside_box_is_brought_in_within_reach() {
        // On the ground below the box: the setpoint is the box point above it, in reach.
        let mut g = guard();
        let cur = Vec3::new(0.0, 0.0, 0.0);
        let s = g.setpoint(Vec3::new(4.0, 4.0, 8.0), 0.0, cur, 0.0).unwrap();
        assert!(g.safe_box().contains(&s.position()));
        assert!((s.position() - Vec3::new(0.0, 0.0, 1.0)).norm() <= 2.0 + 1e-5);
    }

    #[test]
    fn random_targets_always_safe() {
        let mut g = guard();
        let mut rng = hestia_core::rng::SplitMix64::new(7);
        let specials = [f32::NAN, f32::INFINITY, -f32::INFINITY, 1e30, -1e30];
        for i in 0..5000 {
            let mut pick = |scale: f32| {
                if i % 7 == 0 {
                    specials[rng.below(specials.len() as u64) as usize]
                } else {
                    rng.range(-scale, scale)
                }
            };
            let t = Vec3::new(pick(100.0), pick(100.0), pick(100.0));
            let yaw = pick(10.0);
            let cur = Vec3::new(
                rng.range(-8.0, 8.0),
                rng.range(-8.0, 8.0),
                rng.range(0.0, 12.0),
            );
            let s = g.setpoint(t, yaw, cur, 0.0).unwrap();
            let p = s.position();
            assert!(p.iter().all(|v| v.is_finite()) && s.yaw().is_finite());
            assert!(g.safe_box().contains(&p), "{p:?}");
            let base = g.safe_box().clamp(&cur);
            assert!((p - base).norm() <= 2.0 + 1e-4);
        }
    }

    #[test]
    fn bad_limits_are_refused() {
        let b = SceneBox::new(Vec3::zeros(), Vec3::repeat(1.0)).unwrap();
        assert!(SetpointGuard::new(b, 0.0).is_err());
        assert!(SetpointGuard::new(b, f32::NAN).is_err());
    }
}
