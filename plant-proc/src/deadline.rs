//! Deadline accounting of the plant's 1 kHz loop: which commands count, and why a miss happened.
//!
//! Tick k publishes state k at P_k (nominal T_k); the command answering it is due at T_{k+1}.
//! A command counts when it was *published* by the deadline (CLOCK_MONOTONIC is shared by all
//! processes, so this does not depend on when the plant happened to look). Otherwise the plant
//! holds the last command and counts a miss, attributed by evidence to one kind:
//! * **host stall** (`host_stalls`): one of the clock owner's own wake-ups was late beyond the
//!   threshold (state k left late, or the plant woke late at the deadline);
//! * **controller woke late** (`controller_late_wakes`): the state left on time, but the
//!   controller took it later than the threshold (its vCPU did not run, or it was not scheduled);
//! * **controller descheduled** (`controller_descheduled`): it woke on time, but the wall time
//!   of its compute exceeds the CPU time its thread spent on it (CLOCK_THREAD_CPUTIME_ID, carried
//!   in the command) by more than the threshold: it was preempted, or its vCPU stalled;
//! * **loop miss** (`loop_misses`): it woke on time and ran on the CPU the whole time, and still
//!   the command came late: our code was slow. Only this kind indicts the code;
//! * **no answer** (`unanswered`): no command for that state (or a later one) within
//!   [`RESOLVE_TICKS`]: nothing to attribute by;
//! * **link miss** (`link_misses`): the command was published by the deadline and reached the
//!   plant after it: the transport between the hosts (quadsim-bridge) made it late;
//! * with an estimator between the plant and the controller (its [`StageEvidence`] per tick,
//!   from its status samples), a miss is first looked for there: **estimator woke late**
//!   (`estimator_late_wakes`: it took the sensor sample of that tick late), **estimator
//!   descheduled** (`estimator_descheduled`), or, when the estimate left in time and the
//!   controller took it in time and ran on the CPU, an **estimator loop miss**
//!   (`estimator_loop_misses`) if the estimator's compute took longer than the controller's,
//!   a loop miss otherwise; the controller's lateness is then measured from the estimate's
//!   publication, not the state's;
//! * **controller absent**: its node was dead or gone, or the failsafe flew (a crash, not a
//!   lateness) and no command published in time came for that state.
//!
//! Pure bookkeeping: no clock, no I/O, no allocation.

/// Kinds of misses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MissKind {
    HostStall,
    LoopMiss,
}

const RING: usize = 64;

/// What a command says about its own timing (all CLOCK_MONOTONIC but the CPU time).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Evidence {
    /// When the controller took the state.
    pub state_received_ns: u64,
    /// When it published the command.
    pub publish_ns: u64,
    /// CPU time of its thread in between (0: not measured).
    pub compute_cpu_ns: u64,
}

impl Evidence {
    /// The evidence a wire command carries.
    pub fn of(c: &shared_types::ActuatorCommand) -> Self {
        Self {
            state_received_ns: c.state_received_ns,
            publish_ns: c.header.publish_time_ns,
            compute_cpu_ns: c.compute_cpu_ns,
        }
    }
}
/// What an estimator's status says about its handling of one tick (CLOCK_MONOTONIC but the
/// CPU time).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StageEvidence {
    /// When it took the sensor sample.
    pub received_ns: u64,
    /// When it published the estimate.
    pub publish_ns: u64,
    /// CPU time of its thread in between (0: not measured).
    pub compute_cpu_ns: u64,
}

impl StageEvidence {
    /// The evidence a wire status carries.
    pub fn of(s: &shared_types::EstimateStatus) -> Self {
        Self {
            received_ns: s.sensors_received_ns,
            publish_ns: s.header.publish_time_ns,
            compute_cpu_ns: s.compute_cpu_ns,
        }
    }

    fn wall_ns(&self) -> u64 {
        self.publish_ns.saturating_sub(self.received_ns)
    }
}

/// A miss still waiting for the controller's answer is called a loop miss after this many ticks.
pub const RESOLVE_TICKS: u64 = 50;

/// Counters of the loop: the type `plant.json` reports them in (its `deadlines`).
pub use shared_types::report::plant::Deadlines as Counts;

#[derive(Debug, Clone, Copy, Default)]
struct Pending {
    tick: u64,
    /// The deadline the command for `tick` had to be published by.
    deadline_ns: u64,
    /// The failsafe flew the fleet: without evidence of a link miss, an absence.
    failsafe: bool,
    active: bool,
}

/// The bookkeeping.
#[derive(Debug, Clone)]
pub struct DeadlineBook {
    threshold_ns: u64,
    publish_ns: [u64; RING],
    published_late: [bool; RING],
    pending: [Pending; RING],
    /// The estimator's evidence per tick (tick, evidence), when there is an estimator.
    stage: [(u64, Option<StageEvidence>); RING],
    /// How many of `pending` are active (most ticks: none, and the scans are skipped).
    active: usize,
    counts: Counts,
}

impl DeadlineBook {
    /// `threshold_ns`: lateness of a wake-up that counts as a host stall.
    pub fn new(threshold_ns: u64) -> Self {
        Self {
            threshold_ns,
            publish_ns: [0; RING],
            published_late: [false; RING],
            pending: [Pending::default(); RING],
            stage: [(0, None); RING],
            active: 0,
            counts: Counts::default(),
        }
    }

    pub fn counts(&self) -> &Counts {
        &self.counts
    }

    /// State k left at `publish_ns` for nominal tick time `nominal_ns`.
    pub fn state_published(&mut self, k: u64, nominal_ns: u64, publish_ns: u64) {
        let i = (k % RING as u64) as usize;
        self.publish_ns[i] = publish_ns;
        self.published_late[i] = publish_ns.saturating_sub(nominal_ns) > self.threshold_ns;
    }

    /// Publish time of state k, if still remembered.
    pub fn publish_time(&self, k: u64, current: u64) -> Option<u64> {
        (current.saturating_sub(k) < RING as u64)
            .then(|| self.publish_ns[(k % RING as u64) as usize])
    }

    /// Settles the deadline of state k: `timely` when a command for k was published by the
    /// deadline; `woke_at_ns` is when the plant looked, `deadline_ns` the deadline.
    /// Returns a miss that is already attributed (the clock owner itself was late).
    pub fn settle(
        &mut self,
        k: u64,
        timely: bool,
        deadline_ns: u64,
        woke_at_ns: u64,
    ) -> Option<MissKind> {
        self.settle_with_peer(k, timely, deadline_ns, woke_at_ns, false)
    }

    /// [`DeadlineBook::settle`], knowing whether the controller's node is dead or gone: a miss
    /// then counts as `controller_absent`, neither a host stall nor a loop miss.
    pub fn settle_with_peer(
        &mut self,
        k: u64,
        timely: bool,
        deadline_ns: u64,
        woke_at_ns: u64,
        controller_absent: bool,
    ) -> Option<MissKind> {
        self.settle_flown(k, timely, deadline_ns, woke_at_ns, controller_absent, false)
    }

    /// [`DeadlineBook::settle_with_peer`], knowing also whether the failsafe flies the fleet
    /// (`failsafe`): such a miss is an absence, unless a command published by the deadline
    /// arrives later (a link miss: the controller was there, the link was slow).
    pub fn settle_flown(
        &mut self,
        k: u64,
        timely: bool,
        deadline_ns: u64,
        woke_at_ns: u64,
        controller_dead: bool,
        failsafe: bool,
    ) -> Option<MissKind> {
        self.counts.deadlines += 1;
        if timely {
            self.counts.on_time += 1;
            return None;
        }
        if controller_dead {
            self.counts.controller_absent += 1;
            return None;
        }
        let i = (k % RING as u64) as usize;
        let plant_late =
            self.published_late[i] || woke_at_ns.saturating_sub(deadline_ns) > self.threshold_ns;
        if plant_late && !failsafe {
            self.counts.host_stalls += 1;
            return Some(MissKind::HostStall);
        }
        if !self.pending[i].active {
            self.active += 1;
        }
        self.pending[i] = Pending {
            tick: k,
            deadline_ns,
            failsafe,
            active: true,
        };
        None
    }

    /// The estimator's status of tick `k` arrived, with its evidence.
    pub fn stage_arrived(&mut self, k: u64, evidence: StageEvidence) {
        self.stage[(k % RING as u64) as usize] = (k, Some(evidence));
    }

    /// The estimator's evidence of tick `k`, if it came and is still remembered.
    fn stage_of(&self, k: u64) -> Option<StageEvidence> {
        match self.stage[(k % RING as u64) as usize] {
            (tick, Some(e)) if tick == k => Some(e),
            _ => None,
        }
    }

    /// A command answering state `seq` arrived, with its evidence. Resolves the pending misses
    /// up to `seq`.
    pub fn command_arrived(&mut self, seq: u64, evidence: Evidence, current: u64) {
        if self.active == 0 {
            return;
        }
        let wall = evidence
            .publish_ns
            .saturating_sub(evidence.state_received_ns);
        let descheduled = evidence.compute_cpu_ns > 0
            && wall.saturating_sub(evidence.compute_cpu_ns) > self.threshold_ns;
        for i in 0..RING {
            let p = self.pending[i];
            if !p.active || p.tick > seq {
                continue;
            }
            self.pending[i].active = false;
            self.active -= 1;
            // Published in time, arrived late: the link between the hosts was slow.
            if evidence.publish_ns <= p.deadline_ns {
                self.counts.link_misses += 1;
                continue;
            }
            if p.failsafe {
                self.counts.controller_absent += 1;
                continue;
            }
            let remembered = current.saturating_sub(p.tick) < RING as u64;
            // The controller's input left at the state's publication, or (an estimator in
            // between) at the estimate's.
            let mut input_ns = self.publish_ns[i];
            let mut stage_wall_ns = 0;
            if let Some(e) = self.stage_of(p.tick) {
                if e.received_ns.saturating_sub(self.publish_ns[i]) > self.threshold_ns {
                    self.counts.estimator_late_wakes += 1;
                    continue;
                }
                if e.compute_cpu_ns > 0
                    && e.wall_ns().saturating_sub(e.compute_cpu_ns) > self.threshold_ns
                {
                    self.counts.estimator_descheduled += 1;
                    continue;
                }
                input_ns = e.publish_ns;
                stage_wall_ns = e.wall_ns();
            }
            // Late for *that* state: a controller that skipped state p (it took a later one)
            // did not take p in time either.
            let controller_late = remembered
                && evidence.state_received_ns.saturating_sub(input_ns) > self.threshold_ns;
            if controller_late {
                self.counts.controller_late_wakes += 1;
            } else if descheduled {
                self.counts.controller_descheduled += 1;
            } else if stage_wall_ns > wall {
                self.counts.estimator_loop_misses += 1;
            } else {
                self.counts.loop_misses += 1;
            }
        }
    }

    /// Counts a late command.
    pub fn late_command(&mut self) {
        self.counts.late_commands += 1;
    }

    /// Counts a refused command.
    pub fn rejected_command(&mut self) {
        self.counts.rejected_commands += 1;
    }

    /// Misses with no answer for [`RESOLVE_TICKS`] are counted as unanswered; `flush`
    /// resolves all.
    pub fn expire(&mut self, current: u64, flush: bool) {
        if self.active == 0 {
            return;
        }
        for p in self.pending.iter_mut().filter(|p| p.active) {
            if flush || current.saturating_sub(p.tick) >= RESOLVE_TICKS {
                p.active = false;
                self.active -= 1;
                if p.failsafe {
                    self.counts.controller_absent += 1;
                } else {
                    self.counts.unanswered += 1;
                }
            }
        }
    }

    /// Misses not yet attributed.
    pub fn unresolved(&self) -> u64 {
        debug_assert_eq!(
            self.active,
            self.pending.iter().filter(|p| p.active).count()
        );
        self.active as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;
    const THR: u64 = 300_000;

    #[test]
    fn on_time_commands_are_not_misses() {
        let mut b = DeadlineBook::new(THR);
        b.state_published(0, 0, 10_000);
        assert_eq!(b.settle(0, true, MS, MS + 5_000), None);
        assert_eq!(b.counts().on_time, 1);
        assert_eq!(b.counts().misses(), 0);
    }

    #[test]
    fn a_late_state_is_a_host_stall() {
        let mut b = DeadlineBook::new(THR);
        b.state_published(3, 3 * MS, 3 * MS + 2 * MS);
        assert_eq!(
            b.settle(3, false, 4 * MS, 4 * MS),
            Some(MissKind::HostStall)
        );
        assert_eq!(b.counts().host_stalls, 1);
    }

    #[test]
    fn a_late_plant_wake_at_the_deadline_is_a_host_stall() {
        let mut b = DeadlineBook::new(THR);
        b.state_published(3, 3 * MS, 3 * MS + 20_000);
        assert_eq!(
            b.settle(3, false, 4 * MS, 4 * MS + 9 * MS),
            Some(MissKind::HostStall)
        );
    }

    #[test]
    fn controller_wake_decides_a_pending_miss() {
        let mut b = DeadlineBook::new(THR);
        b.state_published(5, 5 * MS, 5 * MS + 20_000);
        assert_eq!(b.settle(5, false, 6 * MS, 6 * MS + 10_000), None);
        assert_eq!(b.unresolved(), 1);
        // The controller took state 5 only 8 ms after it left: its vCPU was stalled.
        b.command_arrived(
            5,
            answer(5 * MS + 8 * MS, 5 * MS + 8 * MS + 20_000, 20_000),
            13,
        );
        assert_eq!(b.counts().controller_late_wakes, 1);
        assert_eq!(b.counts().loop_misses, 0);
        assert_eq!(b.unresolved(), 0);

        // It skipped state 9 (missed) and answered state 10, taken 1.5 ms after state 9 left.
        b.state_published(9, 9 * MS, 9 * MS + 20_000);
        b.settle(9, false, 10 * MS, 10 * MS);
        b.state_published(10, 10 * MS, 10 * MS + 20_000);
        b.command_arrived(10, answer(10 * MS + 500_000, 10 * MS + 520_000, 20_000), 10);
        assert_eq!(b.counts().controller_late_wakes, 2);

        b.state_published(20, 20 * MS, 20 * MS + 20_000);
        b.settle(20, false, 21 * MS, 21 * MS);
        // It woke in time and was on the CPU for the whole 1.2 ms: our loop was slow.
        let woke = 20 * MS + 60_000;
        b.command_arrived(20, answer(woke, woke + 1_200_000, 1_190_000), 21);
        assert_eq!(b.counts().loop_misses, 1);
    }

    /// Tick k's miss, with the estimator's evidence (took the sensors at `received`,
    /// published at `published` after `cpu` ns on the CPU) and the controller's answer.
    fn miss_through_an_estimator(stage: StageEvidence, controller: Evidence) -> Counts {
        let mut b = DeadlineBook::new(THR);
        b.state_published(5, 5 * MS, 5 * MS + 20_000);
        assert_eq!(b.settle(5, false, 6 * MS, 6 * MS + 10_000), None);
        b.stage_arrived(5, stage);
        b.command_arrived(5, controller, 6);
        assert_eq!(b.unresolved(), 0);
        assert_eq!(b.counts().misses(), 1);
        *b.counts()
    }

    fn stage(received: u64, published: u64, cpu: u64) -> StageEvidence {
        StageEvidence {
            received_ns: received,
            publish_ns: published,
            compute_cpu_ns: cpu,
        }
    }

    #[test]
    fn a_miss_through_an_estimator_is_told_apart_by_its_evidence() {
        let t = 5 * MS + 20_000;
        // It took the sensors 2 ms late.
        let c = miss_through_an_estimator(
            stage(t + 2 * MS, t + 2 * MS + 10_000, 9_000),
            answer(t + 2 * MS + 20_000, t + 2 * MS + 30_000, 9_000),
        );
        assert_eq!(c.estimator_late_wakes, 1);
        // It woke in time but spent 1.5 ms of wall time on 10 us of CPU.
        let c = miss_through_an_estimator(
            stage(t + 10_000, t + 1_510_000, 10_000),
            answer(t + 1_520_000, t + 1_530_000, 9_000),
        );
        assert_eq!(c.estimator_descheduled, 1);
        // Everyone in time and on the CPU, the estimator's 1.1 ms the longer compute.
        let c = miss_through_an_estimator(
            stage(t + 10_000, t + 1_110_000, 1_100_000),
            answer(t + 1_120_000, t + 1_130_000, 9_000),
        );
        assert_eq!(c.estimator_loop_misses, 1);
        assert_eq!(c.code_misses(), 1);
        // The estimate left in time; the controller took it 1 ms later: its lateness is
        // measured from the estimate, not the state.
        let c = miss_through_an_estimator(
            stage(t + 10_000, t + 30_000, 19_000),
            answer(t + 1_030_000, t + 1_040_000, 9_000),
        );
        assert_eq!(c.controller_late_wakes, 1);
        // The controller's compute was the long one: a loop miss.
        let c = miss_through_an_estimator(
            stage(t + 10_000, t + 30_000, 19_000),
            answer(t + 40_000, t + 1_240_000, 1_190_000),
        );
        assert_eq!((c.loop_misses, c.estimator_loop_misses), (1, 0));
        assert_eq!(c.not_our_code(), 0);
    }

    fn answer(received: u64, published: u64, cpu: u64) -> Evidence {
        Evidence {
            state_received_ns: received,
            publish_ns: published,
            compute_cpu_ns: cpu,
        }
    }

    #[test]
    fn a_controller_off_the_cpu_during_its_compute_is_descheduled_not_slow() {
        let mut b = DeadlineBook::new(THR);
        b.state_published(7, 7 * MS, 7 * MS + 20_000);
        assert_eq!(b.settle(7, false, 8 * MS, 8 * MS + 5_000), None);
        // Woke 30 us after the state, published 9.5 ms later having run 15 us on the CPU.
        let woke = 7 * MS + 50_000;
        b.command_arrived(7, answer(woke, woke + 9_500_000, 15_000), 17);
        assert_eq!(b.counts().controller_descheduled, 1);
        assert_eq!(b.counts().loop_misses, 0);
        assert_eq!(b.counts().not_our_code(), 1);
        assert_eq!(b.counts().misses(), 1);
    }

    #[test]
    fn a_command_without_cpu_time_is_judged_by_its_wake_up_only() {
        let mut b = DeadlineBook::new(THR);
        b.state_published(2, 2 * MS, 2 * MS + 20_000);
        b.settle(2, false, 3 * MS, 3 * MS);
        let woke = 2 * MS + 40_000;
        b.command_arrived(2, answer(woke, woke + 5 * MS, 0), 8);
        assert_eq!(b.counts().loop_misses, 1);
    }

    #[test]
    fn a_dead_controller_is_neither_host_nor_loop() {
        let mut b = DeadlineBook::new(THR);
        b.state_published(1, MS, MS + 1_000);
        assert_eq!(b.settle_with_peer(1, false, 2 * MS, 2 * MS, true), None);
        b.expire(1 + RESOLVE_TICKS, true);
        assert_eq!(b.counts().controller_absent, 1);
        assert_eq!(
            b.counts().host_stalls + b.counts().loop_misses + b.counts().unanswered,
            0
        );
        assert_eq!(b.counts().misses(), 1);
    }

    #[test]
    fn a_command_published_in_time_that_arrives_late_is_a_link_miss() {
        let mut b = DeadlineBook::new(THR);
        b.state_published(4, 4 * MS, 4 * MS + 20_000);
        assert_eq!(b.settle(4, false, 5 * MS, 5 * MS + 5_000), None);
        // Taken 40 us after the state, published 60 us later: 2 ms in the link after that.
        let woke = 4 * MS + 60_000;
        b.command_arrived(4, answer(woke, woke + 60_000, 50_000), 7);
        assert_eq!(b.counts().link_misses, 1);
        assert_eq!(b.counts().loop_misses, 0);
        assert_eq!(b.counts().not_our_code(), 1);
        assert_eq!(b.counts().misses(), 1);
    }

    #[test]
    fn under_the_failsafe_a_late_link_is_a_link_miss_and_silence_an_absence() {
        let mut b = DeadlineBook::new(THR);
        b.state_published(4, 4 * MS, 4 * MS + 20_000);
        assert_eq!(b.settle_flown(4, false, 5 * MS, 5 * MS, false, true), None);
        b.state_published(5, 5 * MS, 5 * MS + 20_000);
        assert_eq!(b.settle_flown(5, false, 6 * MS, 6 * MS, false, true), None);
        let woke = 4 * MS + 60_000;
        b.command_arrived(4, answer(woke, woke + 60_000, 50_000), 7);
        assert_eq!(b.counts().link_misses, 1);
        // A slow controller under the failsafe: an absence, as before.
        b.command_arrived(5, answer(6 * MS + 500_000, 6 * MS + 600_000, 50_000), 7);
        assert_eq!(b.counts().controller_absent, 1);
        b.state_published(6, 6 * MS, 6 * MS + 20_000);
        b.settle_flown(6, false, 7 * MS, 7 * MS, false, true);
        b.expire(6 + RESOLVE_TICKS, false);
        assert_eq!(b.counts().controller_absent, 2);
        assert_eq!(b.counts().misses(), 3);
    }

    #[test]
    fn an_unanswered_miss_is_counted_as_unanswered() {
        let mut b = DeadlineBook::new(THR);
        b.state_published(1, MS, MS + 1_000);
        b.settle(1, false, 2 * MS, 2 * MS);
        b.expire(1 + RESOLVE_TICKS - 1, false);
        assert_eq!(b.unresolved(), 1);
        b.expire(1 + RESOLVE_TICKS, false);
        assert_eq!(b.counts().unanswered, 1);
        assert_eq!(b.counts().loop_misses, 0);
        assert_eq!(b.counts().deadlines, 1);
    }
}
