//! Command protocol (COMMAND_LONG / COMMAND_INT -> COMMAND_ACK) with MAVSDK-like retries:
//! resend after 0.5 s without an answer (MAVSDK's), at most 5 resends (MAVSDK makes 3): six
//! sends span the link's 3 s timeout, so a radio that loses 30 % each way still gets a
//! command through 98 % of the time (1 - 0.51^6), and a healthy one never waits longer;
//! once the target answers
//! `MAV_RESULT_IN_PROGRESS` it is working on it, so no more resends (a resend would restart
//! it) and a longer timeout applies, renewed by each progress report.
//! Pure state machine: the caller passes the time and does the sending.

use mavlink::dialects::ardupilotmega::MavResult;

use crate::time::Timestamp;

/// Timeouts and retries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandPolicy {
    /// Wait for an answer before resending (s).
    pub timeout_s: f64,
    /// Resends after the first send.
    pub retries: u32,
    /// Wait after an IN_PROGRESS answer before giving up (s).
    pub in_progress_timeout_s: f64,
}

impl Default for CommandPolicy {
    fn default() -> Self {
        Self {
            timeout_s: 0.5,
            retries: 5,
            in_progress_timeout_s: 3.0,
        }
    }
}

/// How a command ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CommandOutcome {
    /// Answered with a final result.
    Result(MavResult),
    /// No final answer: `sends` attempts went unanswered (or progress stopped).
    TimedOut {
        /// How many times it was sent.
        sends: u32,
    },
}

/// What the caller should do now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CommandStep {
    /// Nothing; ask again later.
    Wait,
    /// Send the command again, with this `confirmation` field (0 on the first send).
    Resend {
        /// COMMAND_LONG.confirmation for this send.
        confirmation: u8,
    },
    /// Finished.
    Done(CommandOutcome),
}

/// One command in flight.
#[derive(Debug, Clone, PartialEq)]
pub struct PendingCommand {
    policy: CommandPolicy,
    sends: u32,
    deadline: Timestamp,
    in_progress: bool,
    progress: Option<u8>,
    done: Option<CommandOutcome>,
}

impl PendingCommand {
    /// A command first sent at `now`.
    pub fn sent(policy: CommandPolicy, now: Timestamp) -> Self {
        Self {
            policy,
            sends: 1,
            deadline: now.offset_secs(policy.timeout_s),
            in_progress: false,
            progress: None,
            done: None,
        }
    }

    /// Last progress percentage reported with IN_PROGRESS, if any.
    pub fn progress(&self) -> Option<u8> {
        self.progress
    }

    /// Feeds the matching COMMAND_ACK; returns the outcome when it is final.
    pub fn on_ack(
        &mut self,
        result: MavResult,
        progress: u8,
        now: Timestamp,
    ) -> Option<CommandOutcome> {
        if self.done.is_some() {
            return self.done;
        }
        if result == MavResult::MAV_RESULT_IN_PROGRESS {
            self.in_progress = true;
            // 255 means "progress unknown" in COMMAND_ACK.
            self.progress = (progress <= 100).then_some(progress).or(self.progress);
            self.deadline = now.offset_secs(self.policy.in_progress_timeout_s);
            return None;
        }
        self.done = Some(CommandOutcome::Result(result));
        self.done
    }

    /// Advances time: resend, wait, or give up.
    pub fn poll(&mut self, now: Timestamp) -> CommandStep {
        if let Some(d) = self.done {
            return CommandStep::Done(d);
        }
        if now < self.deadline {
            return CommandStep::Wait;
        }
        if self.in_progress || self.sends > self.policy.retries {
            let d = CommandOutcome::TimedOut { sends: self.sends };
            self.done = Some(d);
            return CommandStep::Done(d);
        }
        self.sends += 1;
        self.deadline = now.offset_secs(self.policy.timeout_s);
        CommandStep::Resend {
            confirmation: (self.sends - 1).min(255) as u8,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ts(s: f64) -> Timestamp {
        Timestamp::from_secs_f64(s)
    }

    #[test]
    fn unanswered_command_is_sent_four_times_then_times_out() {
        let mut c = PendingCommand::sent(CommandPolicy::default(), ts(0.0));
        assert_eq!(c.poll(ts(0.4)), CommandStep::Wait);
        assert_eq!(c.poll(ts(0.5)), CommandStep::Resend { confirmation: 1 });
        assert_eq!(c.poll(ts(1.0)), CommandStep::Resend { confirmation: 2 });
        assert_eq!(c.poll(ts(1.5)), CommandStep::Resend { confirmation: 3 });
        assert_eq!(c.poll(ts(2.0)), CommandStep::Resend { confirmation: 4 });
        assert_eq!(c.poll(ts(2.5)), CommandStep::Resend { confirmation: 5 });
        assert_eq!(
            c.poll(ts(3.0)),
            CommandStep::Done(CommandOutcome::TimedOut { sends: 6 })
        );
    }

    #[test]
    fn in_progress_stops_resends_and_extends_the_deadline() {
        let mut c = PendingCommand::sent(CommandPolicy::default(), ts(0.0));
        assert_eq!(
            c.on_ack(MavResult::MAV_RESULT_IN_PROGRESS, 30, ts(0.2)),
            None
        );
        assert_eq!(c.progress(), Some(30));
        assert_eq!(c.poll(ts(2.0)), CommandStep::Wait);
        assert_eq!(
            c.on_ack(MavResult::MAV_RESULT_IN_PROGRESS, 255, ts(2.5)),
            None
        );
        assert_eq!(c.progress(), Some(30));
        assert_eq!(c.poll(ts(5.0)), CommandStep::Wait);
        let done = c.on_ack(MavResult::MAV_RESULT_ACCEPTED, 0, ts(5.2));
        assert_eq!(
            done,
            Some(CommandOutcome::Result(MavResult::MAV_RESULT_ACCEPTED))
        );
        assert_eq!(
            c.poll(ts(9.0)),
            CommandStep::Done(CommandOutcome::Result(MavResult::MAV_RESULT_ACCEPTED))
        );
    }

    #[test]
    fn stalled_progress_times_out_without_resending() {
        let mut c = PendingCommand::sent(CommandPolicy::default(), ts(0.0));
        c.on_ack(MavResult::MAV_RESULT_IN_PROGRESS, 10, ts(0.1));
        assert_eq!(
            c.poll(ts(3.2)),
            CommandStep::Done(CommandOutcome::TimedOut { sends: 1 })
        );
    }

    #[test]
    fn a_refusal_is_final() {
        let mut c = PendingCommand::sent(CommandPolicy::default(), ts(0.0));
        let r = c.on_ack(MavResult::MAV_RESULT_TEMPORARILY_REJECTED, 0, ts(0.1));
        assert_eq!(
            r,
            Some(CommandOutcome::Result(
                MavResult::MAV_RESULT_TEMPORARILY_REJECTED
            ))
        );
        // A late duplicate answer does not change it.
        assert_eq!(c.on_ack(MavResult::MAV_RESULT_ACCEPTED, 0, ts(0.2)), r);
    }
}
