//! A timeline of timestamped samples, interpolated at a past instant: the pose a
//! depth frame is fused with is the vehicle's pose at the frame's capture time, not at
//! its arrival.

use std::collections::VecDeque;

use hestia_core::Vec3;
use hestia_core::camera::wrap_angle;

/// Something that can be interpolated.
pub trait Lerp: Copy {
    /// The value a share `t` in [0, 1] of the way from `a` to `b`.
    fn lerp(a: Self, b: Self, t: f32) -> Self;
}

impl Lerp for Vec3 {
    fn lerp(a: Self, b: Self, t: f32) -> Self {
        a + (b - a) * t
    }
}

/// An angle in radians: interpolated along the shorter arc.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Angle(pub f32);

impl Lerp for Angle {
    fn lerp(a: Self, b: Self, t: f32) -> Self {
        Angle(wrap_angle(a.0 + wrap_angle(b.0 - a.0) * t))
    }
}

/// A ring buffer of `(time in microseconds, value)`, times non-decreasing.
#[derive(Debug, Clone)]
pub struct Timeline<T> {
    samples: VecDeque<(u64, T)>,
    capacity: usize,
    /// How far outside the sampled span a query may fall and still get the end value.
    tolerance_us: u64,
}

impl<T: Lerp> Timeline<T> {
    /// A history keeping `capacity` samples.
    pub fn new(capacity: usize, tolerance_us: u64) -> Self {
        Self {
            samples: VecDeque::with_capacity(capacity),
            capacity: capacity.max(2),
            tolerance_us,
        }
    }

    /// Adds a sample; one older than the newest is ignored (reordered datagrams), one at
    /// the same time replaces it.
    pub fn push(&mut self, t_us: u64, value: T) {
        if let Some(&(last, _)) = self.samples.back() {
            if t_us < last {
                return;
            }
            if t_us == last {
                self.samples.pop_back();
            }
        }
        if self.samples.len() == self.capacity {
            self.samples.pop_front();
        }
        self.samples.push_back((t_us, value));
    }

    /// The newest sample.
    pub fn latest(&self) -> Option<(u64, T)> {
        self.samples.back().copied()
    }

    /// Whether `t_us` is past the newest sample by more than the tolerance: a query
    /// there may succeed once later samples arrive.
    pub fn ends_before(&self, t_us: u64) -> bool {
        self.samples
            .back()
            .is_none_or(|&(last, _)| t_us > last.saturating_add(self.tolerance_us))
    }

    /// Forgets everything (the flight controller rebooted: its clock restarted).
    pub fn clear(&mut self) {
        self.samples.clear();
    }

    /// The value at `t_us`, interpolated between the samples around it; `None` when
    /// `t_us` is farther than the tolerance outside what the history holds.
    pub fn at(&self, t_us: u64) -> Option<T> {
        let (first_t, first) = *self.samples.front()?;
        let (last_t, last) = *self.samples.back()?;
        if t_us <= first_t {
            return (first_t - t_us <= self.tolerance_us).then_some(first);
        }
        if t_us >= last_t {
            return (t_us - last_t <= self.tolerance_us).then_some(last);
        }
        // First sample later than t: the one before it is at or before t.
        let idx = self.samples.partition_point(|&(t, _)| t <= t_us);
        let (t0, a) = self.samples[idx - 1];
        let (t1, b) = self.samples[idx];
        let share = if t1 > t0 {
            (t_us - t0) as f32 / (t1 - t0) as f32
        } else {
            0.0
        };
        Some(T::lerp(a, b, share))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolates_between_samples() {
        let mut h = Timeline::new(8, 1000);
        h.push(1_000_000, Vec3::new(0.0, 0.0, 0.0));
        h.push(1_100_000, Vec3::new(1.0, 2.0, 0.0));
        let p = h.at(1_025_000).unwrap();
        assert!((p - Vec3::new(0.25, 0.5, 0.0)).norm() < 1e-6);
        assert_eq!(h.at(1_100_500), Some(Vec3::new(1.0, 2.0, 0.0)));
        assert_eq!(h.at(1_200_000), None);
        assert_eq!(h.at(900_000), None);
    }

    #[test]
    fn keeps_capacity_and_ignores_old_samples() {
        let mut h = Timeline::new(3, 0);
        for i in 0..10u64 {
            h.push(i * 10, Vec3::repeat(i as f32));
        }
        h.push(5, Vec3::repeat(-1.0));
        assert_eq!(h.at(60), None, "evicted");
        assert_eq!(h.at(85), Some(Vec3::repeat(8.5)));
        assert_eq!(h.latest(), Some((90, Vec3::repeat(9.0))));
    }

    #[test]
    fn angles_take_the_short_way() {
        let mut h = Timeline::new(4, 0);
        h.push(0, Angle(3.0));
        h.push(100, Angle(-3.0));
        let mid = h.at(50).unwrap().0;
        assert!(mid.abs() > 3.1, "{mid}");
    }
}
