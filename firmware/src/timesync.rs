//! The flight controller's clock, estimated from the companion's by MAVLink TIMESYNC, so
//! a depth frame stamped in the companion's monotonic clock (a camera bridge beside the
//! firmware: `hestia_wire::StampClock::Monotonic`) is posed at the instant telemetry's
//! time base (`time_boot_ms`) gives it.
//!
//! The exchange, as ArduPilot and PX4 answer it: the companion sends `TIMESYNC` with
//! `tc1 = 0` and `ts1 =` its own time (ns); the flight controller answers with `tc1 =`
//! its boot clock (ns) and `ts1` echoed. A sample is then (`ts1`, `tc1`, the arrival
//! time): its round trip `rtt`, and the flight controller's clock at the companion's
//! `ts1 + rtt / 2`, which is exact when both directions took the same time. Queueing on
//! a link delays one direction more than the other, and by more on a long round trip,
//! so the estimate believes only the shortest round trips: of each second's samples it
//! keeps the one with the shortest, for [`WINDOW`] seconds, and fits a line (offset and
//! drift) through the better half of those, or takes only their offset while they span
//! too little time to tell a drift.
//!
//! Pure: the companion's time comes in as arguments (the caller's injected
//! [`crate::clock::Clock`]), nothing here reads a clock or sends anything. A flight
//! controller reboot restarts its clock: [`TimeSync::reset`] (the telemetry calls it when
//! it confirms one), and a sample whose clock went back by more than
//! [`RESTART_BACKSTEP_NS`] against the estimate resets it too.

use std::collections::VecDeque;
use std::time::Duration;

/// How often a request goes out.
pub const REQUEST_EVERY: Duration = Duration::from_millis(250);
/// Seconds kept, one sample each (the shortest round trip of that second).
pub const WINDOW: usize = 30;
/// The length of one of those seconds (ns).
const SLOT_NS: i64 = 1_000_000_000;
/// Requests remembered while their answers are awaited (older answers are dropped).
const PENDING: usize = 8;
/// A round trip longer than this is no sample (a stale answer, a stalled link).
pub const MAX_RTT: Duration = Duration::from_millis(500);
/// Samples needed before there is an estimate.
pub const MIN_SAMPLES: usize = 4;
/// The believed samples must span this long before a drift is fitted.
const DRIFT_SPAN_NS: i64 = 5_000_000_000;
/// A flight-controller clock this far behind the estimate has restarted.
pub const RESTART_BACKSTEP_NS: i64 = 1_000_000_000;

/// One answered request.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Sample {
    /// The companion's time halfway through the round trip (ns).
    local_ns: i64,
    /// The flight controller's answer (ns).
    remote_ns: i64,
    rtt_ns: i64,
}

/// The flight controller's clock as a line of the companion's:
/// `remote = local + offset + drift * (local - at)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The companion's time the offset is given at (ns).
    pub at_ns: i64,
    /// The flight controller's clock minus the companion's, at `at_ns` (ns).
    pub offset_ns: f64,
    /// How much faster the flight controller's clock runs (0: none fitted), a ratio.
    pub drift: f64,
    /// The shortest round trip in the window (ns).
    pub best_rtt_ns: i64,
}

impl Estimate {
    /// The flight controller's clock (ns) at the companion's `local_ns`.
    pub fn remote_ns(&self, local_ns: i64) -> i64 {
        let dt = (local_ns - self.at_ns) as f64;
        local_ns + (self.offset_ns + self.drift * dt).round() as i64
    }
}

/// The estimator: requests to send, answers taken in, the estimate.
#[derive(Debug, Clone, Default)]
pub struct TimeSync {
    /// `ts1` of the requests awaiting an answer, oldest first.
    pending: VecDeque<i64>,
    /// The shortest round trip of each second, oldest first.
    samples: VecDeque<Sample>,
    /// Samples taken since the last reset.
    taken: usize,
    next_request: Option<Duration>,
    estimate: Option<Estimate>,
    /// Answers that matched no pending request, or came back too late.
    pub ignored: u64,
    /// Times the estimate was thrown away (reboots).
    pub resets: u32,
}

fn ns(d: Duration) -> i64 {
    i64::try_from(d.as_nanos()).unwrap_or(i64::MAX)
}

impl TimeSync {
    /// A request's `ts1` when one is due at `now` (the caller sends `TIMESYNC` with
    /// `tc1 = 0` and this `ts1`), `None` otherwise.
    pub fn request(&mut self, now: Duration) -> Option<i64> {
        if self.next_request.is_some_and(|t| now < t) {
            return None;
        }
        self.next_request = Some(now + REQUEST_EVERY);
        let ts1 = ns(now);
        if self.pending.back() == Some(&ts1) {
            return None;
        }
        if self.pending.len() >= PENDING {
            self.pending.pop_front();
        }
        self.pending.push_back(ts1);
        Some(ts1)
    }

    /// An answer (`tc1 != 0`) arrived at `now`. `true` when it made a sample.
    pub fn on_answer(&mut self, tc1: i64, ts1: i64, now: Duration) -> bool {
        let Some(i) = self.pending.iter().position(|&t| t == ts1) else {
            self.ignored += 1;
            return false;
        };
        // Earlier requests are unanswered: their answers would be the older ones.
        self.pending.drain(..=i);
        let rtt_ns = ns(now) - ts1;
        if tc1 <= 0 || !(0..=ns(MAX_RTT)).contains(&rtt_ns) {
            self.ignored += 1;
            return false;
        }
        let sample = Sample {
            local_ns: ts1 + rtt_ns / 2,
            remote_ns: tc1,
            rtt_ns,
        };
        if let Some(e) = self.estimate
            && sample.remote_ns < e.remote_ns(sample.local_ns) - RESTART_BACKSTEP_NS
        {
            log::warn!("TIMESYNC: the flight controller's clock went back: estimate reset");
            self.reset();
        }
        let slot = |s: &Sample| s.local_ns.div_euclid(SLOT_NS);
        match self.samples.back_mut() {
            Some(last) if slot(last) == slot(&sample) => {
                if sample.rtt_ns < last.rtt_ns {
                    *last = sample;
                }
            }
            _ => {
                if self.samples.len() >= WINDOW {
                    self.samples.pop_front();
                }
                self.samples.push_back(sample);
            }
        }
        self.taken += 1;
        self.estimate = self.fit();
        true
    }

    /// Forgets every sample (the flight controller rebooted: its clock restarted).
    pub fn reset(&mut self) {
        self.samples.clear();
        self.pending.clear();
        self.taken = 0;
        self.estimate = None;
        self.resets += 1;
    }

    /// The estimate, once [`MIN_SAMPLES`] answers came.
    pub fn estimate(&self) -> Option<Estimate> {
        self.estimate
    }

    /// The flight controller's clock (µs) at the companion's time `local`, `None` before
    /// there is an estimate or for a time before the flight controller's boot.
    pub fn remote_us(&self, local: Duration) -> Option<u64> {
        let r = self.estimate?.remote_ns(ns(local));
        u64::try_from(r).ok().map(|r| r / 1000)
    }

    fn fit(&self) -> Option<Estimate> {
        if self.taken < MIN_SAMPLES {
            return None;
        }
        let mut best: Vec<Sample> = self.samples.iter().copied().collect();
        best.sort_by_key(|s| s.rtt_ns);
        best.truncate(self.samples.len().div_ceil(2));
        let best_rtt_ns = best[0].rtt_ns;
        // Times relative to the believed samples' mean, in f64 (exact to the ns over
        // weeks of differences).
        let at_ns = best.iter().map(|s| s.local_ns).sum::<i64>() / best.len() as i64;
        let points: Vec<(f64, f64)> = best
            .iter()
            .map(|s| {
                (
                    (s.local_ns - at_ns) as f64,
                    (s.remote_ns - s.local_ns) as f64,
                )
            })
            .collect();
        let n = points.len() as f64;
        let mean_x = points.iter().map(|p| p.0).sum::<f64>() / n;
        let mean_y = points.iter().map(|p| p.1).sum::<f64>() / n;
        let sxx: f64 = points.iter().map(|p| (p.0 - mean_x).powi(2)).sum();
        let sxy: f64 = points.iter().map(|p| (p.0 - mean_x) * (p.1 - mean_y)).sum();
        let (lo, hi) = best.iter().fold((i64::MAX, i64::MIN), |(lo, hi), s| {
            (lo.min(s.local_ns), hi.max(s.local_ns))
        });
        let drift = if hi - lo >= DRIFT_SPAN_NS && sxx > 0.0 {
            sxy / sxx
        } else {
            0.0
        };
        Some(Estimate {
            at_ns,
            offset_ns: mean_y - drift * mean_x,
            drift,
            best_rtt_ns,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A flight controller whose clock is `offset` ahead of the companion's and runs
    /// `ppm` faster, answering after `up` and heard back after `down`.
    struct Fc {
        offset_s: f64,
        ppm: f64,
    }

    impl Fc {
        fn clock_ns(&self, local: Duration) -> i64 {
            let t = local.as_secs_f64();
            ((self.offset_s + t * (1.0 + self.ppm * 1e-6)) * 1e9) as i64
        }
    }

    /// A small deterministic generator (xorshift), uniform in [0, 1).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// Runs `secs` of requests every 10 ms of the companion's clock against `fc`,
    /// with one-way delays drawn from `delay`; the estimator at the end.
    fn exchange(fc: &Fc, secs: f64, mut delay: impl FnMut() -> (f64, f64)) -> TimeSync {
        let mut ts = TimeSync::default();
        let mut now = Duration::from_secs(100);
        let end = now + Duration::from_secs_f64(secs);
        while now < end {
            if let Some(ts1) = ts.request(now) {
                let (up, down) = delay();
                let answered = now + Duration::from_secs_f64(up);
                let back = answered + Duration::from_secs_f64(down);
                ts.on_answer(fc.clock_ns(answered), ts1, back);
            }
            now += Duration::from_millis(10);
        }
        ts
    }

    #[test]
    fn a_skewed_drifting_clock_behind_jittery_round_trips_is_found_within_5_ms() {
        let fc = Fc {
            offset_s: 37.0,
            ppm: 50.0,
        };
        let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
        // Each way 0.2 ms to 40 ms, independently: round trips up to 80 ms, and most of
        // them lopsided.
        let ts = exchange(&fc, 120.0, || {
            let mut d = || 0.0002 + 0.04 * rng.next().powi(2);
            (d(), d())
        });
        let e = ts.estimate().expect("an estimate");
        // Where it is asked: now, and frames from a moment ago.
        for ago in [0.0, 0.5, 2.0] {
            let local = Duration::from_secs_f64(100.0 + 120.0 - ago);
            let want = fc.clock_ns(local) / 1000;
            let got = ts.remote_us(local).unwrap() as i64;
            assert!(
                (got - want).abs() < 5_000,
                "{ago} s ago: {got} us against {want} us"
            );
        }
        // The drift is the one measured with such jitter over 30 s (87 ppm here for 50:
        // each second's best round trip is still a few ms lopsided); the offset it carries
        // is what keeps the estimate within 0.6 ms, and a steady link finds it exactly
        // (below).
        assert!(
            e.drift > 0.0 && e.drift < 150e-6,
            "drift {} ppm",
            e.drift * 1e6
        );
    }

    #[test]
    fn a_steady_link_is_exact_and_nothing_before_enough_samples() {
        let fc = Fc {
            offset_s: -50.0 + 137.0,
            ppm: 0.0,
        };
        let ts = exchange(&fc, 0.6, || (0.001, 0.001));
        assert!(ts.estimate().is_none(), "3 samples are not enough");
        let ts = exchange(&fc, 10.0, || (0.001, 0.001));
        let local = Duration::from_secs(105);
        let want = fc.clock_ns(local) / 1000;
        assert!((ts.remote_us(local).unwrap() as i64 - want).abs() <= 1);
        // A drifting clock on a steady link: the drift itself.
        let fc = Fc {
            offset_s: 37.0,
            ppm: 50.0,
        };
        let ts = exchange(&fc, 40.0, || (0.001, 0.001));
        let drift = ts.estimate().unwrap().drift * 1e6;
        assert!((drift - 50.0).abs() < 0.5, "{drift} ppm");
    }

    #[test]
    fn stray_and_late_answers_are_no_samples() {
        let mut ts = TimeSync::default();
        let ts1 = ts.request(Duration::from_secs(1)).unwrap();
        assert!(ts.request(Duration::from_millis(1100)).is_none(), "not due");
        // Someone else's request answered: no ts1 of ours.
        assert!(!ts.on_answer(5, ts1 + 1, Duration::from_millis(1001)));
        // Ours, but a second late.
        assert!(!ts.on_answer(5, ts1, Duration::from_secs(2)));
        // Answered once only.
        assert!(!ts.on_answer(5, ts1, Duration::from_millis(1002)));
        assert_eq!(ts.ignored, 3);
    }

    #[test]
    fn a_restarted_flight_controller_clock_resets_the_estimate() {
        let fc = Fc {
            offset_s: 37.0,
            ppm: 0.0,
        };
        let mut ts = exchange(&fc, 5.0, || (0.001, 0.001));
        assert!(ts.estimate().is_some());
        // It rebooted: its clock now reads 2 s at our 106 s.
        let now = Duration::from_secs(106);
        let ts1 = ts.request(now).unwrap();
        ts.on_answer(2_000_000_000, ts1, now + Duration::from_millis(2));
        assert_eq!(ts.resets, 1);
        assert!(ts.estimate().is_none(), "one sample of the new clock");
        ts.reset();
        assert_eq!(ts.remote_us(now), None);
    }
}
