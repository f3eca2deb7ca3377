//! Refusals, rate-limited: a flood of well-formed commands must not cost a log line, an
//! acknowledgement and a status text each (that held the loop for a third of a second).
//! A sender gets at most one answer per command a second, everyone together at most
//! [`ANSWERS_PER_SECOND`]; the rest are counted and summed up in one log line every
//! [`SUMMARY_EVERY`].

use std::time::Duration;

use mavlink::dialects::ardupilotmega::MavCmd;

/// One answer per sender and command within this long.
const PER_SENDER: Duration = Duration::from_secs(1);
/// Answers to refused commands, all senders together, per second.
pub const ANSWERS_PER_SECOND: u32 = 20;
/// Senders remembered (the oldest is forgotten first).
const SENDERS_KEPT: usize = 64;
/// How often the unanswered refusals are summed up in the log.
pub const SUMMARY_EVERY: Duration = Duration::from_secs(10);

/// The refusal limiter.
#[derive(Debug, Default)]
pub struct Refusals {
    /// (sender, command) and when it was last answered.
    answered: Vec<((u8, u8), MavCmd, Duration)>,
    /// The current one-second window: its start and the answers in it.
    window: (Duration, u32),
    /// Refusals not answered since the last summary, and from how many senders at most.
    quiet: u64,
    quiet_senders: Vec<(u8, u8)>,
    next_summary: Option<Duration>,
    /// Refusals not answered, over the service's life.
    pub unanswered: u64,
}

impl Refusals {
    /// Whether a refusal of `command` from `from` is answered (and logged) now; `false`:
    /// counted instead.
    pub fn answer(&mut self, from: (u8, u8), command: MavCmd, now: Duration) -> bool {
        let recent = self
            .answered
            .iter()
            .any(|&(f, c, t)| (f, c) == (from, command) && now.saturating_sub(t) < PER_SENDER);
        if now.saturating_sub(self.window.0) >= Duration::from_secs(1) {
            self.window = (now, 0);
        }
        if recent || self.window.1 >= ANSWERS_PER_SECOND {
            self.quiet += 1;
            self.unanswered += 1;
            if !self.quiet_senders.contains(&from) && self.quiet_senders.len() < SENDERS_KEPT {
                self.quiet_senders.push(from);
            }
            self.next_summary.get_or_insert(now + SUMMARY_EVERY);
            return false;
        }
        self.window.1 += 1;
        self.answered.retain(|&(f, c, _)| (f, c) != (from, command));
        if self.answered.len() >= SENDERS_KEPT {
            self.answered.remove(0);
        }
        self.answered.push((from, command, now));
        true
    }

    /// The log line summing up the refusals not answered, once [`SUMMARY_EVERY`] has
    /// passed since the first of them.
    pub fn summary(&mut self, now: Duration) -> Option<String> {
        let due = self.next_summary.is_some_and(|t| now >= t);
        if !due {
            return None;
        }
        self.summary_now()
    }

    /// The summing-up line now, due or not (`None`: nothing went unanswered): at the end
    /// of a mission, so no count is lost to an exit.
    pub fn summary_now(&mut self) -> Option<String> {
        self.next_summary?;
        let senders = self.quiet_senders.len();
        let more = if senders >= SENDERS_KEPT { "+" } else { "" };
        let line = format!(
            "{} more refused commands from {senders}{more} senders were not answered (at most one answer per sender and command a second, {ANSWERS_PER_SECOND} a second in all)",
            self.quiet
        );
        self.quiet = 0;
        self.quiet_senders.clear();
        self.next_summary = None;
        Some(line)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const START: MavCmd = MavCmd::MAV_CMD_MISSION_START;

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    #[test]
    fn one_answer_per_sender_and_command_a_second() {
        let mut r = Refusals::default();
        let gcs = (255, 190);
        let answered = (0..100)
            .filter(|i| r.answer(gcs, START, ms(i * 10)))
            .count();
        assert_eq!(answered, 1, "100 starts in a second get one answer");
        assert!(
            r.answer(gcs, MavCmd::MAV_CMD_USER_1, ms(995)),
            "another command is answered"
        );
        assert!(r.answer(gcs, START, ms(1000)), "a second later, again");
        assert_eq!(r.unanswered, 99);
    }

    #[test]
    fn many_senders_together_get_a_bounded_number_of_answers() {
        let mut r = Refusals::default();
        let answered = (0..=255u8)
            .flat_map(|s| (0..=255u8).map(move |c| (s, c)))
            .enumerate()
            .filter(|&(i, from)| r.answer(from, START, ms(i as u64 / 100)))
            .count();
        // 65,536 senders in 655 ms: one window's worth.
        assert_eq!(answered, ANSWERS_PER_SECOND as usize);
        assert_eq!(r.unanswered, 65_536 - u64::from(ANSWERS_PER_SECOND));
    }

    #[test]
    fn the_unanswered_are_summed_up_once_per_period() {
        let mut r = Refusals::default();
        assert!(r.summary(ms(0)).is_none());
        for i in 0..50 {
            r.answer((1, 2), START, ms(i));
        }
        assert!(r.summary(ms(5_000)).is_none(), "not yet due");
        let line = r.summary(ms(10_001)).expect("due");
        assert!(
            line.starts_with("49 more refused commands from 1 senders"),
            "{line}"
        );
        assert!(r.summary(ms(20_000)).is_none(), "nothing new to say");
    }
}
