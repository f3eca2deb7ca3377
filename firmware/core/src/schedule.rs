//! The H schedule: the maximum flyable height H as a function of how many views have
//! been taken. One type for the simulator's evaluation protocol, the trainer and the
//! vehicle's configuration, so that the height a planner is given for a view is the
//! same wherever it flies.
//!
//! The paper's evaluation (reference notes §7) plans the view after image `i`
//! (0-based) with H = 10 m for `i <= 20`, 5 m for `21..=25` and 2 m after, for 30
//! views: in views taken (`i + 1`), H = 10 up to 21 views, 5 from 22, 2 from 27.
//! [`HSchedule::evaluation`] scales the thresholds to other budgets.

use thiserror::Error;

/// Most steps a schedule holds (fixed storage: the core does not allocate).
pub const MAX_STEPS: usize = 8;

/// One step: from `from_view` views taken on, H is `max_height`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct HStep {
    /// Views taken (the first image counts) from which this height applies.
    pub from_view: usize,
    /// Maximum flyable height H (scene z, metres).
    pub max_height: f32,
}

/// Why a schedule was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum ScheduleError {
    /// No step at all.
    #[error("the schedule has no step")]
    Empty,
    /// More than [`MAX_STEPS`] steps.
    #[error("the schedule has more than {MAX_STEPS} steps")]
    TooLong,
    /// The first step does not start at view 0.
    #[error("the first step must have from_view = 0")]
    FirstNotZero,
    /// `from_view` does not increase from one step to the next.
    #[error("from_view must increase from step to step")]
    NotIncreasing,
    /// A height is NaN or infinite.
    #[error("max_height must be finite")]
    NotFinite,
}

/// A validated H schedule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HSchedule {
    steps: [HStep; MAX_STEPS],
    len: usize,
}

impl HSchedule {
    /// A schedule from its steps (first at view 0, `from_view` increasing).
    pub fn new(steps: &[HStep]) -> Result<Self, ScheduleError> {
        let first = steps.first().ok_or(ScheduleError::Empty)?;
        if steps.len() > MAX_STEPS {
            return Err(ScheduleError::TooLong);
        }
        if first.from_view != 0 {
            return Err(ScheduleError::FirstNotZero);
        }
        if steps.windows(2).any(|w| w[1].from_view <= w[0].from_view) {
            return Err(ScheduleError::NotIncreasing);
        }
        if !steps.iter().all(|s| s.max_height.is_finite()) {
            return Err(ScheduleError::NotFinite);
        }
        let mut out = Self {
            steps: [HStep::default(); MAX_STEPS],
            len: steps.len(),
        };
        out.steps[..steps.len()].copy_from_slice(steps);
        Ok(out)
    }

    /// The same H for every view.
    pub fn constant(max_height: f32) -> Self {
        let mut steps = [HStep::default(); MAX_STEPS];
        steps[0].max_height = max_height;
        Self { steps, len: 1 }
    }

    /// The paper's evaluation schedule for a budget of `budget` views (see the module
    /// doc): H = 10 while `30 (v - 1) <= 20 budget` for `v` views taken, then 5 while
    /// `30 (v - 1) <= 25 budget`, then 2. A step that no view reaches is dropped.
    pub fn evaluation(budget: usize) -> Self {
        let from = |share: usize| share * budget / 30 + 2;
        let mut steps = [HStep::default(); MAX_STEPS];
        steps[0].max_height = 10.0;
        let mut len = 1;
        for (from_view, max_height) in [(from(20), 5.0), (from(25), 2.0)] {
            if from_view > budget {
                break;
            }
            if steps[len - 1].from_view == from_view {
                steps[len - 1].max_height = max_height;
            } else {
                steps[len] = HStep {
                    from_view,
                    max_height,
                };
                len += 1;
            }
        }
        Self { steps, len }
    }

    /// H for planning the next view after `views_taken` views.
    pub fn max_height(&self, views_taken: usize) -> f32 {
        self.steps()
            .iter()
            .rev()
            .find(|s| s.from_view <= views_taken)
            .map_or(self.steps[0].max_height, |s| s.max_height)
    }

    /// The steps.
    pub fn steps(&self) -> &[HStep] {
        &self.steps[..self.len]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evaluation_schedule_matches_the_reference_at_30_views() {
        let s = HSchedule::evaluation(30);
        let steps = [(0, 10.0), (22, 5.0), (27, 2.0)].map(|(from_view, max_height)| HStep {
            from_view,
            max_height,
        });
        assert_eq!(s.steps(), &steps);
        // Planning after image i (0-based) = after i + 1 views taken.
        for i in 0..30 {
            let want = if i <= 20 {
                10.0
            } else if i <= 25 {
                5.0
            } else {
                2.0
            };
            assert_eq!(s.max_height(i + 1), want, "after image {i}");
        }
        assert_eq!(s.max_height(0), 10.0);
    }

    #[test]
    fn evaluation_schedule_scales_with_the_budget() {
        let s = HSchedule::evaluation(60);
        assert_eq!(s.max_height(41), 10.0);
        assert_eq!(s.max_height(42), 5.0);
        assert_eq!(s.max_height(52), 2.0);
        // Short budgets keep only the steps a view reaches.
        assert_eq!(HSchedule::evaluation(5).steps().len(), 2);
        assert_eq!(HSchedule::evaluation(1).steps().len(), 1);
        for b in 1..100 {
            assert!(
                HSchedule::new(HSchedule::evaluation(b).steps()).is_ok(),
                "{b}"
            );
        }
    }

    #[test]
    fn bad_schedules_are_refused() {
        let s = |v: &[(usize, f32)]| {
            let mut steps = [HStep::default(); 10];
            for (i, &(from_view, max_height)) in v.iter().enumerate() {
                steps[i] = HStep {
                    from_view,
                    max_height,
                };
            }
            HSchedule::new(&steps[..v.len()])
        };
        assert_eq!(s(&[]), Err(ScheduleError::Empty));
        assert_eq!(s(&[(1, 5.0)]), Err(ScheduleError::FirstNotZero));
        assert_eq!(s(&[(0, 5.0), (0, 2.0)]), Err(ScheduleError::NotIncreasing));
        assert_eq!(s(&[(0, f32::NAN)]), Err(ScheduleError::NotFinite));
        assert_eq!(s(&[(0, 1.0); 9]), Err(ScheduleError::TooLong));
        assert_eq!(s(&[(0, 9.0), (3, 4.0)]).unwrap().max_height(2), 9.0);
        assert_eq!(HSchedule::constant(7.0).max_height(100), 7.0);
    }
}
