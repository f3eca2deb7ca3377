//! A request repeated until it is answered: often at first, then seldom.
//!
//! The companion asks the autopilot for what it needs (telemetry streams, home, the EKF
//! origin, its build) fire and forget, and asks again while no answer comes. One rule for
//! all of them, so an autopilot that never answers is not flooded and one that answers late
//! is still heard.

use std::time::Duration;

/// How a request is repeated: every `fast` for the first `fast_tries` asks, then every
/// `slow`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Backoff {
    pub fast: Duration,
    pub fast_tries: u32,
    pub slow: Duration,
}

/// One request's repetition: how often it was asked, and when last.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Retry {
    asked: u32,
    last: Option<Duration>,
}

impl Retry {
    /// Never asked.
    pub const fn new() -> Self {
        Self {
            asked: 0,
            last: None,
        }
    }

    /// Whether the request is due at `now` under `b` (never asked, or its interval has
    /// passed); a due request is counted as asked.
    pub fn due(&mut self, now: Duration, b: &Backoff) -> bool {
        let every = if self.asked < b.fast_tries {
            b.fast
        } else {
            b.slow
        };
        if self.last.is_some_and(|t| now.saturating_sub(t) < every) {
            return false;
        }
        self.asked += 1;
        self.last = Some(now);
        true
    }

    /// Answered: a later silence is asked for often again (from the last ask's time).
    pub fn answered(&mut self) {
        self.asked = 0;
    }

    /// Due at once, whatever the interval (something changed that the answer depends on).
    pub fn now(&mut self) {
        self.last = None;
    }

    /// Asks since it was last answered.
    pub fn asked(&self) -> u32 {
        self.asked
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const B: Backoff = Backoff {
        fast: Duration::from_secs(1),
        fast_tries: 3,
        slow: Duration::from_secs(10),
    };

    /// The seconds, of 0..60, at which a never-answered request is asked.
    fn asks(r: &mut Retry) -> Vec<u64> {
        (0..60)
            .filter(|&s| r.due(Duration::from_secs(s), &B))
            .collect()
    }

    #[test]
    fn asked_often_then_seldom() {
        let mut r = Retry::default();
        assert_eq!(asks(&mut r), [0, 1, 2, 12, 22, 32, 42, 52]);
        assert_eq!(r.asked(), 8);
    }

    #[test]
    fn an_answer_restarts_the_fast_asks_and_now_skips_the_wait() {
        let mut r = Retry::default();
        for s in 0..3 {
            assert!(r.due(Duration::from_secs(s), &B));
        }
        assert!(!r.due(Duration::from_secs(3), &B), "slow from the fourth");
        r.answered();
        assert!(
            r.due(Duration::from_secs(3), &B),
            "fast again once answered"
        );
        assert!(!r.due(Duration::from_millis(3500), &B));
        r.now();
        assert!(r.due(Duration::from_millis(3500), &B));
    }
}
