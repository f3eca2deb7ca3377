//! Monotonic time, injected: every timeout in the onboard program reads a [`Clock`], so
//! tests drive timeouts with a [`ManualClock`] instead of sleeping.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

/// A monotonic clock.
pub trait Clock {
    /// Time since an arbitrary fixed start; never goes backwards.
    fn now(&self) -> Duration;

    /// What the machine's `CLOCK_MONOTONIC` read when [`Clock::now`] read zero, so a
    /// time another process took from it (a camera bridge's frame stamps) is
    /// `stamp - monotonic_origin()` in this clock. Zero unless the clock is the system's
    /// (a test's clock is its own monotonic clock).
    fn monotonic_origin(&self) -> Duration {
        Duration::ZERO
    }
}

/// The operating system's monotonic clock, counted from construction.
#[derive(Debug, Clone, Copy)]
pub struct SystemClock {
    /// `CLOCK_MONOTONIC` at construction. `now` reads the same clock, so a bridge's
    /// stamp maps exactly (two clocks read one after the other would differ by however
    /// long the thread was preempted between the reads).
    origin: Duration,
}

/// The machine's `CLOCK_MONOTONIC` now, the clock Python's `time.monotonic_ns()` and a
/// camera bridge stamp frames in.
pub fn monotonic_now() -> Duration {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    Duration::new(
        u64::try_from(t.tv_sec).unwrap_or(0),
        u32::try_from(t.tv_nsec).unwrap_or(0),
    )
}

impl SystemClock {
    /// A clock that reads zero now.
    pub fn new() -> Self {
        Self {
            origin: monotonic_now(),
        }
    }
}

impl Default for SystemClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for SystemClock {
    fn now(&self) -> Duration {
        monotonic_now().saturating_sub(self.origin)
    }

    fn monotonic_origin(&self) -> Duration {
        self.origin
    }
}

/// A clock that moves only when told to. Clones share the same time, so a test can keep
/// one handle and give another to the code under test.
#[derive(Debug, Clone, Default)]
pub struct ManualClock {
    nanos: Arc<AtomicU64>,
}

impl ManualClock {
    /// A clock at zero.
    pub fn new() -> Self {
        Self::default()
    }

    /// Moves the clock forward by `d`.
    pub fn advance(&self, d: Duration) {
        self.nanos.fetch_add(d.as_nanos() as u64, Ordering::SeqCst);
    }

    /// Moves the clock forward by `s` seconds.
    pub fn advance_secs(&self, s: f64) {
        self.advance(Duration::from_secs_f64(s));
    }
}

impl Clock for ManualClock {
    fn now(&self) -> Duration {
        Duration::from_nanos(self.nanos.load(Ordering::SeqCst))
    }
}

impl<C: Clock + ?Sized> Clock for &C {
    fn now(&self) -> Duration {
        (**self).now()
    }

    fn monotonic_origin(&self) -> Duration {
        (**self).monotonic_origin()
    }
}

impl<C: Clock + ?Sized> Clock for Box<C> {
    fn now(&self) -> Duration {
        (**self).now()
    }

    fn monotonic_origin(&self) -> Duration {
        (**self).monotonic_origin()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn manual_clock_moves_only_when_told_and_clones_share_time() {
        let c = ManualClock::new();
        let d = c.clone();
        assert_eq!(c.now(), Duration::ZERO);
        d.advance_secs(1.5);
        assert_eq!(c.now(), Duration::from_millis(1500));
    }

    #[test]
    fn system_clock_is_monotonic() {
        let c = SystemClock::new();
        let a = c.now();
        let b = c.now();
        assert!(b >= a);
    }

    #[test]
    fn system_clock_is_clock_monotonic_less_its_origin() {
        let c = SystemClock::new();
        std::thread::sleep(Duration::from_millis(3));
        let (before, mono, after) = (c.now(), monotonic_now(), c.now());
        let here = mono - c.monotonic_origin();
        assert!(
            here + Duration::from_micros(50) >= before && here <= after + Duration::from_micros(50),
            "{before:?} {here:?} {after:?}"
        );
    }
}
