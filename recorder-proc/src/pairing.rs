//! The recorder's node: each command is logged with what the plant did with it, and a command
//! that never reached the log is counted; each estimator status waits for the state and the
//! estimate of its tick ([`StatusPairing`]). No IPC, no clock, no I/O: the caller writes what
//! [`Pairing::ready`] and [`Pairing::finish`] hand out.
//!
//! The plant's cycle report of state k says whether the command answering k was applied on time
//! or held; it comes a tick after the command. A command waits for its report for at most
//! [`PENDING_TICKS`] ticks, then is logged as unknown. An on-time cycle whose command is never
//! logged is a lost command even when the commands' own numbers show no gap (a controller that
//! failed and was restarted numbers from 0 again).

use shared_types::{ActuatorCommand, CycleReport, EstimateStatus, OUTCOME_ON_TIME};
use std::collections::VecDeque;

/// Outcomes of this many recent cycles are kept.
pub const OUTCOMES: usize = 4096;
/// A command waits at most this many ticks for its cycle report.
pub const PENDING_TICKS: u64 = 100;

#[derive(Debug, Clone, Copy)]
struct Outcome {
    tick: u64,
    on_time: bool,
    logged: bool,
}

const EMPTY: Outcome = Outcome {
    tick: u64::MAX,
    on_time: false,
    logged: false,
};

/// Commands waiting for their cycle reports, and the recent outcomes.
pub struct Pairing {
    outcomes: Vec<Outcome>,
    pending: Vec<ActuatorCommand>,
    newest_cycle: Option<u64>,
    unlogged: u64,
}

impl Default for Pairing {
    fn default() -> Self {
        Self::new()
    }
}

impl Pairing {
    pub fn new() -> Self {
        Self {
            outcomes: vec![EMPTY; OUTCOMES],
            pending: Vec::with_capacity(256),
            newest_cycle: None,
            unlogged: 0,
        }
    }

    /// A cycle report arrived (in order of ticks).
    pub fn on_cycle(&mut self, c: &CycleReport) {
        let k = c.header.seq;
        let slot = &mut self.outcomes[(k as usize) % OUTCOMES];
        if slot.tick != u64::MAX && slot.on_time && !slot.logged {
            self.unlogged += 1;
        }
        *slot = Outcome {
            tick: k,
            on_time: c.outcome == OUTCOME_ON_TIME,
            logged: false,
        };
        self.newest_cycle = Some(self.newest_cycle.map_or(k, |n| n.max(k)));
    }

    /// A command arrived: it waits for its cycle report.
    pub fn on_command(&mut self, c: &ActuatorCommand) {
        self.pending.push(*c);
    }

    /// Hands `write` every command whose outcome is known (`Some(applied on time)`) or that
    /// waited too long (`None`).
    pub fn ready<E>(
        &mut self,
        mut write: impl FnMut(&ActuatorCommand, Option<bool>) -> Result<(), E>,
    ) -> Result<(), E> {
        let newest = self.newest_cycle;
        let mut i = 0;
        while i < self.pending.len() {
            let c = self.pending[i];
            let slot = &mut self.outcomes[(c.state_seq as usize) % OUTCOMES];
            if slot.tick == c.state_seq {
                slot.logged = true;
                write(&c, Some(slot.on_time))?;
            } else if newest.is_some_and(|n| n > c.state_seq + PENDING_TICKS) {
                write(&c, None)?;
            } else {
                i += 1;
                continue;
            }
            self.pending.swap_remove(i);
        }
        Ok(())
    }

    /// At the end: every command still waiting, in order, with its outcome where known; then
    /// the on-time cycles whose command was never logged are counted.
    pub fn finish<E>(
        &mut self,
        mut write: impl FnMut(&ActuatorCommand, Option<bool>) -> Result<(), E>,
    ) -> Result<(), E> {
        self.pending.sort_by_key(|c| c.header.seq);
        for c in &self.pending {
            let slot = &mut self.outcomes[(c.state_seq as usize) % OUTCOMES];
            let known = slot.tick == c.state_seq;
            if known {
                slot.logged = true;
            }
            write(c, known.then_some(slot.on_time))?;
        }
        self.pending.clear();
        self.unlogged += self
            .outcomes
            .iter()
            .filter(|o| o.tick != u64::MAX && o.on_time && !o.logged)
            .count() as u64;
        self.outcomes.fill(EMPTY);
        Ok(())
    }

    /// On-time cycles whose applied command is not in the log.
    pub fn unlogged_commands(&self) -> u64 {
        self.unlogged
    }
}

/// Estimator statuses waiting for the true state and the estimate of their tick, so that each
/// is logged with the estimate's error against the truth whatever order the three services
/// are drained in (the estimator publishes the estimate, then the status, of a tick while the
/// plant publishes its state). A status is handed out once the state and the estimate of its
/// tick, or later ones (the tick's own were lost: no error), have arrived, or after
/// [`PENDING_TICKS`] newer statuses.
pub struct StatusPairing {
    pending: VecDeque<EstimateStatus>,
    newest_state: Option<u64>,
    newest_estimate: Option<u64>,
    newest_status: Option<u64>,
}

impl Default for StatusPairing {
    fn default() -> Self {
        Self::new()
    }
}

fn newer(newest: &mut Option<u64>, seq: u64) {
    *newest = Some(newest.map_or(seq, |n| n.max(seq)));
}

impl StatusPairing {
    pub fn new() -> Self {
        Self {
            pending: VecDeque::with_capacity(256),
            newest_state: None,
            newest_estimate: None,
            newest_status: None,
        }
    }

    /// The true state of tick `seq` arrived (and was kept by the log).
    pub fn on_state(&mut self, seq: u64) {
        newer(&mut self.newest_state, seq);
    }

    /// The estimate of tick `seq` arrived (and was logged).
    pub fn on_estimate(&mut self, seq: u64) {
        newer(&mut self.newest_estimate, seq);
    }

    /// A status arrived: it waits for its tick's state and estimate.
    pub fn on_status(&mut self, s: &EstimateStatus) {
        newer(&mut self.newest_status, s.header.seq);
        self.pending.push_back(*s);
    }

    /// Hands `write` every status, in order, whose state and estimate are in (or known lost),
    /// or that waited too long.
    pub fn ready<E>(
        &mut self,
        mut write: impl FnMut(&EstimateStatus) -> Result<(), E>,
    ) -> Result<(), E> {
        while let Some(s) = self.pending.front() {
            let k = s.header.seq;
            let arrived = |n: Option<u64>| n.is_some_and(|n| n >= k);
            let waited = self.newest_status.is_some_and(|n| n > k + PENDING_TICKS);
            if !(arrived(self.newest_state) && arrived(self.newest_estimate) || waited) {
                break;
            }
            write(s)?;
            self.pending.pop_front();
        }
        Ok(())
    }

    /// At the end: every status still waiting, in order.
    pub fn finish<E>(
        &mut self,
        mut write: impl FnMut(&EstimateStatus) -> Result<(), E>,
    ) -> Result<(), E> {
        for s in self.pending.drain(..) {
            write(&s)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::{Header, OUTCOME_HELD};

    fn cycle(k: u64, on_time: bool) -> CycleReport {
        CycleReport {
            header: Header::new(k, 0),
            outcome: if on_time {
                OUTCOME_ON_TIME
            } else {
                OUTCOME_HELD
            },
            ..Default::default()
        }
    }

    fn command(seq: u64, state: u64) -> ActuatorCommand {
        ActuatorCommand {
            header: Header::new(seq, 0),
            state_seq: state,
            ..Default::default()
        }
    }

    fn ready(p: &mut Pairing) -> Vec<(u64, Option<bool>)> {
        let mut out = Vec::new();
        p.ready(|c, o| {
            out.push((c.state_seq, o));
            Ok::<(), ()>(())
        })
        .unwrap();
        out
    }

    #[test]
    fn a_command_waits_for_its_report_and_is_logged_with_it() {
        let mut p = Pairing::new();
        p.on_command(&command(0, 0));
        assert!(ready(&mut p).is_empty(), "no report yet");
        p.on_cycle(&cycle(0, true));
        assert_eq!(ready(&mut p), vec![(0, Some(true))]);
        p.on_command(&command(1, 1));
        p.on_cycle(&cycle(1, false));
        assert_eq!(ready(&mut p), vec![(1, Some(false))]);
        p.finish(|_, _| Ok::<(), ()>(())).unwrap();
        assert_eq!(p.unlogged_commands(), 0);
    }

    #[test]
    fn a_command_without_a_report_is_logged_as_unknown_after_the_wait() {
        let mut p = Pairing::new();
        p.on_command(&command(0, 5));
        for k in 0..=PENDING_TICKS + 6 {
            if k != 5 {
                p.on_cycle(&cycle(k, false));
            }
        }
        assert_eq!(ready(&mut p), vec![(5, None)]);
    }

    #[test]
    fn an_on_time_cycle_whose_command_never_came_is_a_lost_command() {
        let mut p = Pairing::new();
        // Cycles 0..3 on time; the commands of 1 and 2 never reach the recorder (a controller
        // restarted after a failure numbers its commands from 0 again: no gap in their numbers).
        for k in 0..3 {
            p.on_cycle(&cycle(k, true));
        }
        p.on_command(&command(0, 0));
        ready(&mut p);
        p.finish(|_, _| Ok::<(), ()>(())).unwrap();
        assert_eq!(p.unlogged_commands(), 2);
    }

    #[test]
    fn a_slot_reused_before_its_command_was_logged_counts_the_loss() {
        let mut p = Pairing::new();
        p.on_cycle(&cycle(7, true));
        p.on_cycle(&cycle(7 + OUTCOMES as u64, true));
        assert_eq!(p.unlogged_commands(), 1);
    }

    fn status(k: u64) -> EstimateStatus {
        EstimateStatus {
            header: Header::new(k, 0),
            ..Default::default()
        }
    }

    fn ready_statuses(p: &mut StatusPairing) -> Vec<u64> {
        let mut out = Vec::new();
        p.ready(|s| {
            out.push(s.header.seq);
            Ok::<(), ()>(())
        })
        .unwrap();
        out
    }

    #[test]
    fn a_status_waits_for_the_state_and_the_estimate_of_its_tick() {
        let mut p = StatusPairing::new();
        p.on_estimate(0);
        p.on_status(&status(0));
        assert!(ready_statuses(&mut p).is_empty(), "no state yet");
        p.on_state(0);
        assert_eq!(ready_statuses(&mut p), vec![0]);
        // The state first, then the status, then its estimate.
        p.on_state(1);
        p.on_status(&status(1));
        assert!(ready_statuses(&mut p).is_empty(), "no estimate yet");
        p.on_estimate(1);
        assert_eq!(ready_statuses(&mut p), vec![1]);
    }

    #[test]
    fn a_lost_state_or_estimate_does_not_hold_the_status_back() {
        let mut p = StatusPairing::new();
        // State 3 was lost (or dropped by fault injection): state 4 says it will not come.
        p.on_estimate(3);
        p.on_status(&status(3));
        p.on_state(4);
        assert_eq!(ready_statuses(&mut p), vec![3]);
        // Neither comes: the status is written after PENDING_TICKS newer statuses.
        p.on_status(&status(5));
        for k in 6..=5 + PENDING_TICKS {
            p.on_status(&status(k));
        }
        assert!(ready_statuses(&mut p).is_empty());
        p.on_status(&status(6 + PENDING_TICKS));
        assert_eq!(ready_statuses(&mut p), vec![5]);
        let mut rest = 0;
        p.finish(|_| {
            rest += 1;
            Ok::<(), ()>(())
        })
        .unwrap();
        assert_eq!(rest, PENDING_TICKS + 1, "finish hands out what still waits");
    }

    #[test]
    fn finish_writes_what_waits_in_command_order() {
        let mut p = Pairing::new();
        p.on_command(&command(3, 3));
        p.on_command(&command(2, 2));
        p.on_cycle(&cycle(2, true));
        let mut out = Vec::new();
        p.finish(|c, o| {
            out.push((c.header.seq, o));
            Ok::<(), ()>(())
        })
        .unwrap();
        assert_eq!(out, vec![(2, Some(true)), (3, None)]);
    }
}
