//! The plant's tick as a plain struct: no IPC, no clock (every time is an argument).
//!
//! One tick k, in this order, whoever runs it (`plant-proc` over iceoryx2, `sim::ClosedLoop` in
//! one thread, the tests below on a fake clock):
//! 1. [`PlantNode::outgoing_state`] (or [`PlantNode::prepare_state`], the send, then
//!    [`PlantNode::state_sent`]): state k for the controller (sensor noise, fault injection),
//!    its publication booked for the deadline accounting;
//! 2. [`PlantNode::on_command`], for every command that arrives before the deadline
//!    [`PlantNode::deadline`];
//! 3. [`PlantNode::settle`] at the deadline: on time or held, the miss attributed
//!    ([`DeadlineBook`]), the failsafe policy ([`Supervisor`]) deciding who flies, the command
//!    applied, the cycle report and the trajectory row of tick k;
//! 4. [`PlantNode::step`]: x_{k+1} = RK4(x_k, u_k, dt).

use crate::deadline::{Counts, DeadlineBook, Evidence};
use crate::dynamics::euler_rates;
use crate::failsafe::{Policy, SafeDescent, Supervisor, Transition};
use crate::trajectory::Row;
use crate::{Plant, PlantError};
use runtime::fault_injection::{Action, Injector};
use runtime::inbox::{check_version, VersionMismatch};
use shared_types::config::Scenario;
use shared_types::{
    ActuatorCommand, CycleReport, Finite, Header, VehicleState, FLAG_END_OF_RUN, FLAG_LOCKSTEP,
    NO_DURATION, OUTCOME_HELD, OUTCOME_ON_TIME,
};

/// What the plant does with a late wake-up of its own (a host stall).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum LatePolicy {
    /// The following deadlines move by the stall (the simulated world pauses with the
    /// simulator); the slip is counted.
    #[default]
    Slip,
    /// The wall-clock schedule is kept; the backlog runs with held commands.
    CatchUp,
}

/// Settings of the plant's tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Lockstep: no deadline, every command is awaited and applied.
    pub lockstep: bool,
    /// Lateness of a wake-up that counts as a host stall, ns.
    pub stall_threshold_ns: u64,
    pub late_policy: LatePolicy,
    pub failsafe: Policy,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            lockstep: false,
            stall_threshold_ns: 300_000,
            late_policy: LatePolicy::Slip,
            failsafe: Policy::default(),
        }
    }
}

/// A failsafe transition: at `tick`, the last timely command having come at `last_timely_tick`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct FailsafeTransition {
    pub tick: u64,
    pub last_timely_tick: u64,
    /// Entered the failsafe (true) or handed control back (false).
    pub entered: bool,
}

/// What [`PlantNode::settle`] decided for tick k.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settled {
    /// The cycle report of tick k (publish time left to the caller).
    pub report: CycleReport,
    /// The trajectory row of tick k: the true state and the command applied over [t_k, t_k+1).
    pub row: Row,
    /// The command applied (the controller's, the held one, or the failsafe's).
    pub applied: ActuatorCommand,
    /// Saturation flags of the plant's own actuators for the applied command.
    pub actuator_flags: u32,
    /// A command for state k came in time.
    pub timely: bool,
    /// Round trip of the command for state k (state published -> command received), ns.
    pub round_trip_ns: Option<u64>,
    /// How late the plant woke at the deadline, ns (real time only).
    pub lateness_ns: Option<u64>,
    /// Deadline minus the command's publish time, ns (real time, timely commands).
    pub slack_ns: Option<u64>,
}

/// Most failsafe transitions kept for the report.
const TRANSITIONS: usize = 256;

/// The plant process's logic: the plant, its schedule, the deadline book, the failsafe.
#[derive(Clone)]
pub struct PlantNode {
    plant: Plant,
    settings: Settings,
    ticks: u64,
    period_ns: u64,
    /// Start of the schedule: the deadline of tick k is t0 + (k + 1) period.
    t0: u64,
    /// The nominal time of the current state (its deadline's predecessor).
    nominal_ns: u64,
    book: DeadlineBook,
    supervisor: Supervisor,
    safe_descent: SafeDescent,
    state_faults: Injector,
    held: ActuatorCommand,
    answer: Option<ActuatorCommand>,
    round_trip_ns: u64,
    state_publish_ns: u64,
    truth: VehicleState,
    sim_time_ns: u64,
    slips: u64,
    slipped_ns: u64,
    failsafe_cycles: u64,
    last_timely: u64,
    transitions: Vec<FailsafeTransition>,
    fault_dropped_states: u64,
}

impl PlantNode {
    pub fn new(scenario: &Scenario, settings: Settings) -> Result<Self, PlantError> {
        let mut plant = Plant::new(&scenario.vehicle, &scenario.plant)?;
        let held = ActuatorCommand::default();
        plant.set_command(&held.u)?;
        let truth = plant.sample();
        Ok(Self {
            plant,
            settings,
            ticks: scenario.ticks(),
            period_ns: (scenario.plant.dt * 1e9).round() as u64,
            t0: 0,
            nominal_ns: 0,
            book: DeadlineBook::new(settings.stall_threshold_ns),
            supervisor: Supervisor::new(settings.failsafe),
            safe_descent: SafeDescent::new(&scenario.vehicle),
            state_faults: Injector::new(&scenario.faults.state),
            held,
            answer: None,
            round_trip_ns: 0,
            state_publish_ns: 0,
            truth,
            sim_time_ns: 0,
            slips: 0,
            slipped_ns: 0,
            failsafe_cycles: 0,
            last_timely: 0,
            transitions: Vec::with_capacity(TRANSITIONS),
            fault_dropped_states: 0,
        })
    }

    /// Starts the schedule: state 0 is nominally due at `t0_ns`, the deadline of tick k is
    /// `t0_ns + (k + 1) dt`. Runs the failsafe law once, so that its code is resident when it
    /// is first needed.
    pub fn start(&mut self, t0_ns: u64) {
        self.t0 = t0_ns;
        self.nominal_ns = t0_ns;
        let s = self.plant.state();
        let rates = euler_rates(&s.euler, &s.body_rates);
        std::hint::black_box(self.safe_descent.command(
            s.position[2],
            s.velocity[2],
            &s.euler,
            &rates,
        ));
    }

    /// The current tick k.
    pub fn tick(&self) -> u64 {
        self.plant.tick()
    }

    /// Ticks of the run.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// All ticks done.
    pub fn done(&self) -> bool {
        self.tick() >= self.ticks
    }

    /// The tick period dt, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The deadline of the current tick's command, ns (real time).
    pub fn deadline(&self) -> u64 {
        self.t0 + (self.tick() + 1) * self.period_ns
    }

    /// When the current state was published, ns.
    pub fn state_publish_ns(&self) -> u64 {
        self.state_publish_ns
    }

    fn flags(&self) -> u32 {
        let lockstep = if self.settings.lockstep {
            FLAG_LOCKSTEP
        } else {
            0
        };
        let end = if self.tick() >= self.ticks {
            FLAG_END_OF_RUN
        } else {
            0
        };
        lockstep | end
    }

    /// State k as the controller sees it (with the sensor noise of `[plant.state_noise]`),
    /// stamped `version` and `now_ns`, and booked as published at `now_ns`
    /// ([`PlantNode::prepare_state`] then [`PlantNode::state_sent`]). `None`: dropped by fault
    /// injection (counted, not a loss of the log).
    pub fn outgoing_state(&mut self, now_ns: u64, version: u32) -> Option<VehicleState> {
        let state = self.prepare_state(version).map(|mut s| {
            s.header.publish_time_ns = now_ns;
            s
        });
        self.state_sent(now_ns);
        state
    }

    /// State k, stamped `version` but not yet with its publish time (a caller with a clock
    /// stamps it right before sending, then calls [`PlantNode::state_sent`]). `None`: dropped by
    /// fault injection (counted, not a loss of the log).
    pub fn prepare_state(&mut self, version: u32) -> Option<VehicleState> {
        let k = self.tick();
        self.truth = self.plant.sample();
        let mut state = self.plant.measured_sample();
        self.sim_time_ns = state.header.sim_time_ns;
        state.header.flags = self.flags();
        state.header.version = version;
        match self.state_faults.before_publish(k) {
            Action::Drop => {
                self.fault_dropped_states += 1;
                None
            }
            Action::Poison => Some(VehicleState {
                position: [f64::NAN; 3],
                ..state
            }),
            Action::Publish => Some(state),
        }
    }

    /// State k left at `publish_ns` (or was dropped then): booked for the deadline accounting.
    pub fn state_sent(&mut self, publish_ns: u64) {
        let k = self.tick();
        self.state_publish_ns = publish_ns;
        self.answer = None;
        self.round_trip_ns = 0;
        self.book.state_published(k, self.nominal_ns, publish_ns);
        if k > 0 {
            self.book.expire(k, false);
        }
    }

    /// The true state of the current tick (what the log records), as of the last
    /// [`PlantNode::outgoing_state`].
    pub fn true_state(&self) -> &VehicleState {
        &self.truth
    }

    /// The last state again, marked as the end of the run (a run stopped early tells the
    /// controller, and through it the planner).
    pub fn end_of_run_state(&self, now_ns: u64, version: u32) -> VehicleState {
        let mut state = self.plant.measured_sample();
        state.header.flags = self.flags() | FLAG_END_OF_RUN;
        state.header.version = version;
        state.header.publish_time_ns = now_ns;
        state
    }

    /// A command arrived at `now_ns`. A command for the current state is its answer (the first
    /// one counts); one for an earlier state is late (and evidence for that state's miss); a
    /// non-finite one, or one for a state not yet published, is refused.
    pub fn on_command(&mut self, c: &ActuatorCommand, now_ns: u64) -> Result<(), VersionMismatch> {
        check_version(c, "a controller", "plant")?;
        let k = self.tick();
        if !c.is_finite() || c.state_seq > k {
            self.book.rejected_command();
        } else if c.state_seq == k {
            if self.answer.is_none() {
                self.answer = Some(*c);
                self.round_trip_ns = now_ns.saturating_sub(self.state_publish_ns);
                self.book.command_arrived(k, Evidence::of(c), k);
            }
        } else {
            self.book.late_command();
            self.book.command_arrived(c.state_seq, Evidence::of(c), k);
        }
        Ok(())
    }

    /// The current state has its answer.
    pub fn answered(&self) -> bool {
        self.answer.is_some()
    }

    /// Round trip of the current state's answer, ns (0: none yet).
    pub fn round_trip_ns(&self) -> u64 {
        self.round_trip_ns
    }

    /// Settles tick k at `woke_ns` (when the plant looked, at or after the deadline; lockstep:
    /// any time). `controller_dead`: the controller's node is known dead or gone.
    pub fn settle(&mut self, woke_ns: u64, controller_dead: bool) -> Result<Settled, PlantError> {
        let k = self.tick();
        let lockstep = self.settings.lockstep;
        let scheduled = self.deadline();
        let lateness = woke_ns.saturating_sub(scheduled);
        // A host stall of the plant itself: with `slip`, the deadline moves to the wake-up (the
        // simulated world paused with the simulator) and so do all later ones.
        let deadline = if !lockstep
            && self.settings.late_policy == LatePolicy::Slip
            && lateness > self.settings.stall_threshold_ns
        {
            self.slips += 1;
            self.slipped_ns += lateness;
            self.t0 += lateness;
            woke_ns
        } else {
            scheduled
        };
        let answer = self.answer;
        let timely = match &answer {
            Some(c) => lockstep || c.header.publish_time_ns <= deadline,
            None => false,
        };
        // A miss while the controller is dead, or while the failsafe flies, is a crash, not a
        // lateness: counted apart.
        let absent = controller_dead || self.supervisor.in_failsafe();
        if lockstep {
            self.book
                .settle_with_peer(k, timely, woke_ns, woke_ns, absent);
        } else {
            self.book
                .settle_with_peer(k, timely, deadline, woke_ns, absent);
        }
        let entered = match self.supervisor.cycle(timely, controller_dead) {
            Transition::Tripped => Some(true),
            Transition::HandedBack => Some(false),
            Transition::None => None,
        };
        if let Some(entered) = entered {
            if self.transitions.len() < self.transitions.capacity() {
                self.transitions.push(FailsafeTransition {
                    tick: k,
                    last_timely_tick: self.last_timely,
                    entered,
                });
            }
        }
        let mut actuator_flags = 0;
        let mut slack = None;
        match answer {
            Some(c) if timely => {
                if !lockstep {
                    slack = Some(scheduled.saturating_sub(c.header.publish_time_ns));
                }
                self.last_timely = k;
                if !self.supervisor.in_failsafe() {
                    actuator_flags = self.plant.set_command(&c.u)?;
                    self.held = c;
                }
            }
            Some(_) => self.book.late_command(),
            None => {}
        }
        if self.supervisor.in_failsafe() {
            self.failsafe_cycles += 1;
            let s = self.plant.state();
            let rates = euler_rates(&s.euler, &s.body_rates);
            let (u, flags) =
                self.safe_descent
                    .command(s.position[2], s.velocity[2], &s.euler, &rates);
            actuator_flags = self.plant.set_command(&u)?;
            self.held = ActuatorCommand {
                u,
                saturation: flags,
                state_seq: k,
                ..self.held
            };
        }
        let counts = self.book.counts();
        let round_trip = (self.round_trip_ns > 0).then_some(self.round_trip_ns);
        let mut report = CycleReport {
            header: Header::new(k, self.sim_time_ns),
            round_trip_ns: round_trip.unwrap_or(NO_DURATION),
            wake_jitter_ns: if lockstep { NO_DURATION } else { lateness },
            deadline_slack_ns: slack.unwrap_or(NO_DURATION),
            outcome: if timely {
                OUTCOME_ON_TIME
            } else {
                OUTCOME_HELD
            },
            _reserved: 0,
            // On the wire: misses not caused by our code (host stall, controller late or
            // descheduled), and true loop misses.
            host_stalls: counts.not_our_code(),
            loop_misses: counts.loop_misses,
            slips: self.slips,
            applied_u: self.held.u,
        };
        report.header.flags = self.flags() & FLAG_LOCKSTEP;
        self.nominal_ns = deadline;
        Ok(Settled {
            report,
            row: Row::new(&self.truth, &self.held),
            applied: self.held,
            actuator_flags,
            timely,
            round_trip_ns: round_trip,
            lateness_ns: (!lockstep).then_some(lateness),
            slack_ns: slack,
        })
    }

    /// x_{k+1} = RK4(x_k, u_k, dt): the next tick.
    pub fn step(&mut self) -> Result<(), PlantError> {
        self.plant.step()
    }

    /// A command that arrived after the last tick (the run's grace period): late when it
    /// answers a past state, refused otherwise.
    pub fn on_command_after_end(&mut self, c: &ActuatorCommand) {
        let k = self.tick();
        if c.state_seq < k {
            self.book.late_command();
            self.book.command_arrived(c.state_seq, Evidence::of(c), k);
        } else {
            self.book.rejected_command();
        }
    }

    /// Ends the accounting: misses still waiting for evidence are counted as unanswered.
    pub fn close(&mut self) {
        let k = self.tick();
        self.book.expire(k, true);
    }

    pub fn counts(&self) -> &Counts {
        self.book.counts()
    }

    pub fn supervisor(&self) -> &Supervisor {
        &self.supervisor
    }

    /// Failsafe transitions (the first [`TRANSITIONS`]).
    pub fn transitions(&self) -> &[FailsafeTransition] {
        &self.transitions
    }

    /// Cycles flown by the failsafe law.
    pub fn failsafe_cycles(&self) -> u64 {
        self.failsafe_cycles
    }

    /// Host stalls absorbed by moving the schedule, and their total, ns.
    pub fn slips(&self) -> (u64, u64) {
        (self.slips, self.slipped_ns)
    }

    /// States not published on purpose (fault injection).
    pub fn fault_dropped_states(&self) -> u64 {
        self.fault_dropped_states
    }

    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    pub fn settings(&self) -> &Settings {
        &self.settings
    }
}

#[cfg(test)]
mod tests {
    //! The plant's tick on a fake clock: times are plain numbers of nanoseconds.
    use super::*;
    use shared_types::CONTRACT_VERSION;

    const MS: u64 = 1_000_000;

    fn node(settings: Settings) -> PlantNode {
        let mut s = Scenario::paper();
        s.run.duration = 1.0;
        let mut n = PlantNode::new(&s, settings).unwrap();
        n.start(10 * MS);
        n
    }

    /// The answer to `state`, published at `publish_ns`, received at `received_ns`.
    fn answer(
        state: &VehicleState,
        u: [f64; 4],
        received_ns: u64,
        publish_ns: u64,
    ) -> ActuatorCommand {
        let mut c = ActuatorCommand {
            header: Header::new(state.header.seq, state.header.sim_time_ns),
            state_seq: state.header.seq,
            state_received_ns: received_ns,
            u,
            ..Default::default()
        };
        c.header.version = CONTRACT_VERSION;
        c.header.publish_time_ns = publish_ns;
        c
    }

    fn hover(n: &PlantNode) -> [f64; 4] {
        let v = shared_types::config::VehicleParams::default();
        let _ = n;
        [v.mass * v.gravity, 0.0, 0.0, 0.0]
    }

    /// One tick: the state leaves at `t`, the answer is published `answer_after` later (None:
    /// no answer), the plant looks at `woke`.
    fn tick(n: &mut PlantNode, t: u64, answer_after: Option<u64>, woke: u64) -> Settled {
        let s = n.outgoing_state(t, CONTRACT_VERSION).unwrap();
        if let Some(d) = answer_after {
            let c = answer(&s, hover(n), t + 10_000, t + d);
            n.on_command(&c, t + d).unwrap();
        }
        let settled = n.settle(woke, false).unwrap();
        n.step().unwrap();
        settled
    }

    #[test]
    fn a_timely_command_is_applied_and_a_late_one_is_held_and_attributed() {
        let mut n = node(Settings::default());
        let d0 = n.deadline();
        assert_eq!(d0, 11 * MS);
        let s = tick(&mut n, 10 * MS, Some(100_000), d0);
        assert!(s.timely);
        assert_eq!(s.report.outcome, OUTCOME_ON_TIME);
        assert_eq!(s.round_trip_ns, Some(100_000));
        assert_eq!(s.applied.u, hover(&n));
        // Tick 1: the answer is published after the deadline: held, and once it arrives
        // (at tick 2) the miss is the loop's (the controller woke in time, no CPU evidence).
        let d1 = n.deadline();
        let s1 = n.outgoing_state(d0, CONTRACT_VERSION).unwrap();
        let s = n.settle(d1, false).unwrap();
        assert!(!s.timely);
        assert_eq!(s.report.outcome, OUTCOME_HELD);
        n.step().unwrap();
        let _ = n.outgoing_state(d1, CONTRACT_VERSION).unwrap();
        let late = answer(&s1, [0.0; 4], d0 + 10_000, d1 + 50_000);
        n.on_command(&late, d1 + 50_000).unwrap();
        assert_eq!(n.counts().late_commands, 1);
        assert_eq!(n.counts().loop_misses, 1);
        assert_eq!(n.counts().misses(), 1);
    }

    #[test]
    fn a_late_wake_of_the_plant_is_a_host_stall_and_slips_the_schedule() {
        let mut n = node(Settings::default());
        let d0 = n.deadline();
        // The plant wakes 2 ms late; the command, published 0.5 ms after the nominal deadline,
        // is on time for the slipped one: the simulated world paused with the simulator.
        let s = tick(&mut n, 10 * MS, Some(MS + MS / 2), d0 + 2 * MS);
        assert!(s.timely);
        assert_eq!(n.counts().misses(), 0);
        assert_eq!(n.slips(), (1, 2 * MS));
        // The next deadline is one period after the wake-up.
        assert_eq!(n.deadline(), d0 + 2 * MS + MS);
    }

    #[test]
    fn catch_up_keeps_the_wall_clock_schedule() {
        let mut n = node(Settings {
            late_policy: LatePolicy::CatchUp,
            ..Settings::default()
        });
        let d0 = n.deadline();
        let s = tick(&mut n, 10 * MS, Some(MS + MS / 2), d0 + 2 * MS);
        assert!(!s.timely, "late for the wall-clock deadline");
        assert_eq!(n.counts().host_stalls, 1, "the plant's own late wake-up");
        assert_eq!(n.slips(), (0, 0));
        assert_eq!(n.deadline(), d0 + MS);
    }

    #[test]
    fn a_dead_controller_trips_the_failsafe_at_once_and_its_misses_are_absences() {
        let mut n = node(Settings::default());
        let d = n.deadline();
        tick(&mut n, 10 * MS, Some(100_000), d);
        let t = n.deadline() - MS;
        let _ = n.outgoing_state(t, CONTRACT_VERSION).unwrap();
        let s = n.settle(n.deadline(), true).unwrap();
        assert!(n.supervisor().in_failsafe());
        assert_ne!(s.applied.saturation & shared_types::saturation::FAILSAFE, 0);
        assert_eq!(n.counts().controller_absent, 1);
        assert!(n.transitions()[0].entered);
        assert_eq!(n.transitions()[0].last_timely_tick, 0);
        assert_eq!(n.failsafe_cycles(), 1);
    }

    #[test]
    fn three_misses_trip_the_failsafe_and_ten_timely_commands_hand_back() {
        let mut n = node(Settings::default());
        for _ in 0..3 {
            let t = n.deadline() - MS;
            {
                let d = n.deadline();
                tick(&mut n, t, None, d)
            };
        }
        assert!(n.supervisor().in_failsafe());
        assert_eq!(n.supervisor().trips(), 1);
        for i in 0..10 {
            assert!(n.supervisor().in_failsafe(), "handed back after {i}");
            let t = n.deadline() - MS;
            let s = {
                let d = n.deadline();
                tick(&mut n, t, Some(100_000), d)
            };
            assert!(s.timely);
            if i < 9 {
                // The failsafe law flies, not the timely command.
                assert_ne!(s.applied.u, hover(&n));
            }
        }
        assert!(!n.supervisor().in_failsafe());
        assert_eq!(n.supervisor().hand_backs(), 1);
        let t = n.deadline() - MS;
        let s = {
            let d = n.deadline();
            tick(&mut n, t, Some(100_000), d)
        };
        assert_eq!(s.applied.u, hover(&n), "the controller flies again");
    }

    #[test]
    fn non_finite_and_future_commands_are_refused_and_another_version_is_an_error() {
        let mut n = node(Settings::default());
        let s = n.outgoing_state(10 * MS, CONTRACT_VERSION).unwrap();
        let mut c = answer(&s, [f64::NAN, 0.0, 0.0, 0.0], 10 * MS, 10 * MS + 1);
        n.on_command(&c, 10 * MS + 1).unwrap();
        c.u[0] = 1.0;
        c.state_seq = 5;
        n.on_command(&c, 10 * MS + 2).unwrap();
        assert_eq!(n.counts().rejected_commands, 2);
        assert!(!n.answered());
        c.state_seq = 0;
        c.header.version = 99;
        let e = n.on_command(&c, 10 * MS + 3).unwrap_err();
        assert_eq!((e.theirs, e.ours), (99, CONTRACT_VERSION));
    }

    #[test]
    fn an_unanswered_miss_is_counted_after_the_resolve_window_or_at_close() {
        let mut n = node(Settings::default());
        let t = n.deadline() - MS;
        {
            let d = n.deadline();
            tick(&mut n, t, None, d)
        };
        assert_eq!(n.counts().unanswered, 0);
        n.close();
        assert_eq!(n.counts().unanswered, 1);
    }

    #[test]
    fn lockstep_applies_every_answer_whatever_the_time() {
        let mut n = node(Settings {
            lockstep: true,
            ..Settings::default()
        });
        let s = tick(&mut n, 0, Some(5 * MS), 0);
        assert!(s.timely);
        assert_eq!(s.lateness_ns, None);
        assert_eq!(s.report.header.flags & FLAG_LOCKSTEP, FLAG_LOCKSTEP);
        assert_eq!(n.counts().misses(), 0);
    }

    #[test]
    fn fault_injection_drops_states_and_the_last_state_says_end_of_run() {
        let mut s = Scenario::paper();
        s.run.duration = 0.003;
        s.faults.state.drop_every = 2;
        let mut n = PlantNode::new(&s, Settings::default()).unwrap();
        n.start(0);
        let mut published = 0;
        while !n.done() {
            let t = n.deadline() - MS;
            if n.outgoing_state(t, CONTRACT_VERSION).is_some() {
                published += 1;
            }
            n.settle(n.deadline(), false).unwrap();
            n.step().unwrap();
        }
        // Three ticks: states 0 and 2 published, state 1 (the 2nd) dropped.
        assert_eq!((published, n.fault_dropped_states()), (2, 1));
        // The final state (tick 3, the 4th) is dropped too; the end-of-run state says so.
        assert_eq!(n.outgoing_state(n.deadline() - MS, CONTRACT_VERSION), None);
        assert_eq!(n.fault_dropped_states(), 2);
        let end = n.end_of_run_state(0, CONTRACT_VERSION);
        assert_ne!(end.header.flags & FLAG_END_OF_RUN, 0);
    }
}
