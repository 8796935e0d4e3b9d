//! The plant's tick as a plain struct: no IPC, no clock (every time is an argument).
//!
//! The node flies a fleet of N vehicles (N = 1 by default) on one schedule: one state sample
//! and one command sample per tick carry all of them, one entry per vehicle. The deadline is
//! the fleet's; who flies each vehicle (its controller or its failsafe) is decided per vehicle,
//! so a bad or missing command for one vehicle affects that vehicle alone.
//!
//! One tick k, in this order, whoever runs it (`plant-proc` over iceoryx2, `sim::ClosedLoop` in
//! one thread, the tests below on a fake clock):
//! 1. [`PlantNode::outgoing_states`] (or [`PlantNode::prepare_states`], the send, then
//!    [`PlantNode::state_sent`]): the states of tick k for the controller (sensor noise, fault
//!    injection), their publication booked for the deadline accounting;
//! 2. [`PlantNode::on_commands`], for every command sample that arrives before the deadline
//!    [`PlantNode::deadline`];
//! 3. [`PlantNode::settle`] at the deadline: on time or held, the miss attributed
//!    ([`DeadlineBook`]), each vehicle's failsafe policy ([`Supervisor`]) deciding who flies
//!    it, the commands applied, the cycle reports and the trajectory rows of tick k;
//! 4. [`PlantNode::step`]: x_{k+1} = RK4(x_k, u_k, dt) for every vehicle.

use crate::deadline::{Counts, DeadlineBook, Evidence, StageEvidence};
use crate::dynamics::euler_rates;
use crate::failsafe::{Policy, SafeDescent, Supervisor, Transition};
use crate::metrics::Metrics;
use crate::sensors::{Kinematics, Readings, Sensors};
use crate::separation::Separation;
use crate::{Plant, PlantError};
use runtime::crew::{pieces, Crew, Split};
use runtime::fault_injection::{Action, Injector};
use runtime::inbox::{check_contract, Refusal};
use shared_types::config::Scenario;
use shared_types::trajectory::Row;
use shared_types::{
    ActuatorCommand, CycleReport, EstimateStatus, Finite, Header, SensorSample, VehicleState,
    CONTRACT_VERSION, FLAG_END_OF_RUN, FLAG_LOCKSTEP, NO_DURATION, OUTCOME_HELD, OUTCOME_ON_TIME,
};
use std::mem::MaybeUninit;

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

/// A failsafe transition of one vehicle: at `tick`, its last timely command having come at
/// `last_timely_tick`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct FailsafeTransition {
    pub vehicle: u32,
    pub tick: u64,
    pub last_timely_tick: u64,
    /// Entered the failsafe (true) or handed control back (false).
    pub entered: bool,
}

/// What [`PlantNode::settle`] decided for tick k, for the fleet; each vehicle's cycle report,
/// trajectory row and applied command are in [`PlantNode::reports`], [`PlantNode::rows`] and
/// [`PlantNode::applied`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settled {
    /// The tick settled.
    pub tick: u64,
    /// A command for every vehicle's state k came in time.
    pub timely: bool,
    /// Round trip of the commands for state k (states published -> the last vehicle's command
    /// received), ns.
    pub round_trip_ns: Option<u64>,
    /// How late the plant woke at the deadline, ns (real time only).
    pub lateness_ns: Option<u64>,
    /// Deadline minus the commands' publish time, ns (real time, timely commands).
    pub slack_ns: Option<u64>,
}

/// Most failsafe transitions kept for the report (over the fleet).
const TRANSITIONS: usize = 256;

/// One vehicle of the fleet: its plant and who flies it.
#[derive(Clone)]
struct Vehicle {
    plant: Plant,
    supervisor: Supervisor,
    safe_descent: SafeDescent,
    /// The command applied over the current tick.
    held: ActuatorCommand,
    /// Its valid command for the current state, when one came.
    answer: Option<ActuatorCommand>,
    /// An entry for the current state came (valid or refused).
    heard: bool,
    failsafe_cycles: u64,
    last_timely: u64,
    /// Its failsafe transition of the tick just settled, for the node's list.
    transition: Option<FailsafeTransition>,
    /// Its tracking metrics over every settled tick.
    metrics: Metrics,
    /// Its own sensors (`[sensors]`), when enabled.
    sensors: Option<Sensors>,
    /// Its true velocity at the tick before, for the accelerometer.
    last_velocity: Option<[f64; 3]>,
}

/// Chunks of the fleet handed to a [`Crew`] per tick (at most; fewer for a small fleet).
const PIECES: usize = 16;
/// Fewest vehicles in a chunk: below this, handing a chunk over costs more than it saves.
const MIN_PIECE: usize = 8;

/// The fleet-wide values each vehicle's settling needs (taken once per tick).
#[derive(Debug, Clone, Copy)]
struct SettleContext {
    tick: u64,
    lockstep: bool,
    deadline: u64,
    controller_dead: bool,
    report_flags: u32,
    sim_time_ns: u64,
    vehicles: u32,
    round_trip_ns: u64,
    wake_jitter_ns: u64,
    deadline_slack_ns: u64,
    not_our_code: u64,
    loop_misses: u64,
    slips: u64,
    /// Someone reads the cycle reports: they are written.
    cycle_reports: bool,
}

impl SettleContext {
    /// Vehicle `i`'s cycle report of the tick (`timely`: its command came in time; `applied`:
    /// the command it flies over the tick).
    #[inline]
    fn report(&self, i: usize, timely: bool, applied: &[f64; 4]) -> CycleReport {
        let mut header = Header::new(self.tick, self.sim_time_ns);
        header.flags = self.report_flags;
        header.vehicle = i as u32;
        header.vehicles = self.vehicles;
        CycleReport {
            header,
            round_trip_ns: self.round_trip_ns,
            wake_jitter_ns: self.wake_jitter_ns,
            deadline_slack_ns: self.deadline_slack_ns,
            outcome: if timely {
                OUTCOME_ON_TIME
            } else {
                OUTCOME_HELD
            },
            _reserved: 0,
            // On the wire: misses not caused by our code (host stall, controller late or
            // descheduled), and true loop misses.
            host_stalls: self.not_our_code,
            loop_misses: self.loop_misses,
            slips: self.slips,
            applied_u: *applied,
        }
    }
}

/// The fleet-wide values each vehicle's outgoing state needs.
#[derive(Debug, Clone, Copy)]
struct PrepareContext {
    flags: u32,
    version: u32,
    vehicles: u32,
    /// Fault injection poisons this tick's states (of the vehicles it names).
    poison: bool,
    /// The tick, s (the accelerometer's interval).
    dt: f64,
}

/// The node's per-vehicle data for a range of vehicles, from `first` on: what one pass of
/// the tick works on (the whole fleet, or one chunk of it on a [`Crew`]).
struct Lanes<'a> {
    first: usize,
    fleet: &'a mut [Vehicle],
    /// Where the states for the controller are written: the node's own, or a loan of the
    /// state service ([`PlantNode::advance_into`]); only ever written.
    measured: &'a mut [MaybeUninit<VehicleState>],
    truth: &'a mut [VehicleState],
    reports: &'a mut [CycleReport],
    rows: &'a mut [Row],
    applied: &'a mut [ActuatorCommand],
    actuator_flags: &'a mut [u32],
    readings: &'a mut [Readings],
    /// Failsafe transitions of this range in the tick just settled.
    transitions: u32,
    /// The first error of this range in the pass.
    error: Option<PlantError>,
}

/// One job of a tick's pass on a [`Crew`].
enum Job<'a> {
    /// Settle, step and prepare a chunk of the fleet.
    Lanes(Lanes<'a>),
    /// The closest approach of the tick before.
    Separation {
        separation: &'a mut Separation,
        t: f64,
        positions: &'a [[f64; 3]],
    },
}

/// The node's lanes, borrowed field by field (the node's other fields stay usable).
macro_rules! lanes {
    ($node:expr) => {
        lanes!($node, as_uninit(&mut $node.measured))
    };
    ($node:expr, $measured:expr) => {
        Lanes {
            first: 0,
            fleet: &mut $node.fleet,
            measured: $measured,
            truth: &mut $node.truth,
            reports: &mut $node.reports,
            rows: &mut $node.rows,
            applied: &mut $node.applied,
            actuator_flags: &mut $node.actuator_flags,
            readings: &mut $node.readings,
            transitions: 0,
            error: None,
        }
    };
}

impl<'a> Split for Lanes<'a> {
    fn len(&self) -> usize {
        self.fleet.len()
    }

    fn split_at(self, mid: usize) -> (Self, Self) {
        let (f0, f1) = self.fleet.split_at_mut(mid);
        let (m0, m1) = self.measured.split_at_mut(mid);
        let (t0, t1) = self.truth.split_at_mut(mid);
        let (r0, r1) = self.reports.split_at_mut(mid);
        let (w0, w1) = self.rows.split_at_mut(mid);
        let (a0, a1) = self.applied.split_at_mut(mid);
        let (s0, s1) = self.actuator_flags.split_at_mut(mid);
        let (g0, g1) = self.readings.split_at_mut(mid);
        let part =
            |first, fleet, measured, truth, reports, rows, applied, actuator_flags, readings| {
                Lanes {
                    first,
                    fleet,
                    measured,
                    truth,
                    reports,
                    rows,
                    applied,
                    actuator_flags,
                    readings,
                    transitions: 0,
                    error: None,
                }
            };
        (
            part(self.first, f0, m0, t0, r0, w0, a0, s0, g0),
            part(self.first + mid, f1, m1, t1, r1, w1, a1, s1, g1),
        )
    }
}

impl Lanes<'_> {
    /// Tick k, step 3, per vehicle: who flies it (its failsafe policy), the command applied,
    /// its cycle report and trajectory row.
    fn settle(&mut self, c: &SettleContext) -> Result<(), PlantError> {
        let in_time = |publish_ns: u64| c.lockstep || publish_ns <= c.deadline;
        let k = c.tick;
        for (j, v) in self.fleet.iter_mut().enumerate() {
            let i = self.first + j;
            let answer = v.answer.filter(|a| in_time(a.header.publish_time_ns));
            let vehicle_timely = answer.is_some();
            let entered = match v.supervisor.cycle(vehicle_timely, c.controller_dead) {
                Transition::Tripped => Some(true),
                Transition::HandedBack => Some(false),
                Transition::None => None,
            };
            if let Some(entered) = entered {
                self.transitions += 1;
                v.transition = Some(FailsafeTransition {
                    vehicle: i as u32,
                    tick: k,
                    last_timely_tick: v.last_timely,
                    entered,
                });
            }
            let mut actuator_flags = 0;
            if let Some(a) = answer {
                v.last_timely = k;
                if !v.supervisor.in_failsafe() {
                    actuator_flags = v.plant.set_command(&a.u)?;
                    v.held = a;
                }
            }
            if v.supervisor.in_failsafe() {
                v.failsafe_cycles += 1;
                let s = v.plant.state();
                let rates = euler_rates(&s.euler, &s.body_rates);
                let (u, flags) =
                    v.safe_descent
                        .command(s.position[2], s.velocity[2], &s.euler, &rates);
                actuator_flags = v.plant.set_command(&u)?;
                v.held = ActuatorCommand {
                    u,
                    saturation: flags,
                    state_seq: k,
                    ..v.held
                };
            }
            if c.cycle_reports {
                self.reports[j] = c.report(i, vehicle_timely, &v.held.u);
            }
            self.rows[j] = Row::new(&self.truth[j], &v.held);
            v.metrics.add(&self.rows[j]);
            self.applied[j] = v.held;
            self.actuator_flags[j] = actuator_flags;
        }
        Ok(())
    }

    /// Tick k, step 4: x_{k+1} = RK4(x_k, u_k, dt) for every vehicle of the range.
    fn step(&mut self) -> Result<(), PlantError> {
        for v in self.fleet.iter_mut() {
            v.plant.step()?;
        }
        Ok(())
    }

    /// Tick k, step 1, per vehicle: its true state, the state the controller sees and what
    /// its sensors read.
    fn prepare(&mut self, c: &PrepareContext, faults: &Injector) {
        for (j, v) in self.fleet.iter_mut().enumerate() {
            let i = (self.first + j) as u32;
            let truth = &mut self.truth[j];
            *truth = v.plant.sample();
            truth.header.vehicle = i;
            truth.header.vehicles = c.vehicles;
            if let Some(sensors) = v.sensors.as_mut() {
                let acceleration = match v.last_velocity {
                    Some(before) => [0, 1, 2].map(|a| (truth.velocity[a] - before[a]) / c.dt),
                    None => [0.0; 3],
                };
                v.last_velocity = Some(truth.velocity);
                self.readings[j] = sensors.measure(
                    truth.header.seq,
                    &Kinematics {
                        position: truth.position,
                        velocity: truth.velocity,
                        acceleration,
                        euler: truth.euler,
                        body_rates: truth.body_rates,
                    },
                );
            }
            // The true state with the state noise of its tick (Plant::measured_sample), written
            // once into its slot.
            let slot = self.measured[j].write(*truth);
            v.plant.add_state_noise(slot);
            slot.header.flags = c.flags;
            slot.header.version = c.version;
            if c.poison && faults.poisons_vehicle(i) {
                slot.position = [f64::NAN; 3];
            }
        }
    }

    /// [`Lanes::settle`], [`Lanes::step`], [`Lanes::prepare`]; the first error kept.
    fn advance(&mut self, settle: &SettleContext, prepare: &PrepareContext, faults: &Injector) {
        let result = self.settle(settle).and_then(|()| self.step());
        match result {
            Ok(()) => self.prepare(prepare, faults),
            Err(e) => self.error = Some(e),
        }
    }
}

/// `s` seen as slots to write.
fn as_uninit<T: Copy>(s: &mut [T]) -> &mut [MaybeUninit<T>] {
    // SAFETY: MaybeUninit<T> has the layout of T, and the lanes only ever write initialised
    // values into these slots (never `MaybeUninit::uninit()`), so `s` stays initialised.
    unsafe { &mut *(s as *mut [T] as *mut [MaybeUninit<T>]) }
}

/// Counts over the fleet of the vehicles' failsafes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct FailsafeCounts {
    pub trips: u64,
    pub hand_backs: u64,
    /// Cycles flown by the failsafe law, summed over the vehicles.
    pub cycles: u64,
    /// Vehicles in their failsafe at the end.
    pub in_failsafe_at_end: u32,
    /// Vehicles whose failsafe tripped at least once.
    pub vehicles_tripped: u32,
}

/// The plant process's logic: the fleet's plants, their schedule, the deadline book, the
/// failsafes.
#[derive(Clone)]
pub struct PlantNode {
    fleet: Vec<Vehicle>,
    vehicles: u32,
    settings: Settings,
    ticks: u64,
    tick: u64,
    period_ns: u64,
    /// Start of the schedule: the deadline of tick k is t0 + (k + 1) period.
    t0: u64,
    /// The nominal time of the current state (its deadline's predecessor).
    nominal_ns: u64,
    book: DeadlineBook,
    state_faults: Injector,
    /// Vehicles heard from for the current state.
    heard: u32,
    /// Vehicle commands received for their own tick with a Lyapunov health flag.
    health_flagged: u64,
    /// The latest publish time of the commands for the current state.
    answer_publish_ns: u64,
    /// The deadline book has the evidence of the current state's answer.
    booked: bool,
    round_trip_ns: u64,
    state_publish_ns: u64,
    sim_time_ns: u64,
    slips: u64,
    slipped_ns: u64,
    transitions: Vec<FailsafeTransition>,
    fault_dropped_states: u64,
    /// Fault injection poisons the states of the current tick.
    poison: bool,
    /// The fleet's closest approach over the settled ticks but the last.
    separation: Separation,
    /// The positions of the last settled tick (a fleet), and its time: the separation's next
    /// tick, computed during the next pass.
    positions: Vec<[f64; 3]>,
    positions_t: Option<f64>,
    measured: Vec<VehicleState>,
    truth: Vec<VehicleState>,
    reports: Vec<CycleReport>,
    rows: Vec<Row>,
    applied: Vec<ActuatorCommand>,
    actuator_flags: Vec<u32>,
    /// What each vehicle's sensors read at the current tick (all `None` without `[sensors]`).
    readings: Vec<Readings>,
    /// The readings as wire samples (empty without `[sensors]`).
    sensor_samples: Vec<SensorSample>,
    /// The cycle reports are written (someone reads them).
    cycle_reports: bool,
    /// The flags and the contract version of the states last prepared (their headers are the
    /// true states' otherwise).
    prepared: (u32, u32),
}

/// Each vehicle's true state at the start of `scenario` (on its pad), as a plant node begins:
/// where an estimator starts its filters.
pub fn initial_states(scenario: &Scenario) -> Result<Vec<VehicleState>, PlantError> {
    Ok(PlantNode::new(scenario, Settings::default())?.truth)
}

impl PlantNode {
    /// The node of `scenario`'s fleet (`[fleet]`: one vehicle by default), each vehicle built
    /// from its own scenario (its place in the layout, its seeds, the sweep's values).
    pub fn new(scenario: &Scenario, settings: Settings) -> Result<Self, PlantError> {
        let specs = scenario.vehicle_specs()?;
        let fleet = specs
            .iter()
            .map(|spec| {
                let v = &spec.scenario;
                let mut plant = Plant::new(&v.vehicle, &v.plant)?;
                let held = ActuatorCommand::default();
                plant.set_command(&held.u)?;
                Ok(Vehicle {
                    plant,
                    supervisor: Supervisor::new(settings.failsafe),
                    safe_descent: SafeDescent::new(&v.vehicle),
                    held,
                    answer: None,
                    heard: false,
                    failsafe_cycles: 0,
                    last_timely: 0,
                    transition: None,
                    metrics: Metrics::new(v),
                    sensors: if v.sensors.enabled {
                        Some(Sensors::new(
                            &v.sensors,
                            v.sensors.seed,
                            v.plant.dt,
                            v.vehicle.gravity,
                        )?)
                    } else {
                        None
                    },
                    last_velocity: None,
                })
            })
            .collect::<Result<Vec<_>, PlantError>>()?;
        let n = fleet.len();
        let mut node = Self {
            fleet,
            vehicles: n as u32,
            settings,
            ticks: scenario.ticks(),
            tick: 0,
            period_ns: (scenario.plant.dt * 1e9).round() as u64,
            t0: 0,
            nominal_ns: 0,
            book: DeadlineBook::new(settings.stall_threshold_ns),
            state_faults: Injector::new(&scenario.faults.state),
            heard: 0,
            health_flagged: 0,
            answer_publish_ns: 0,
            booked: false,
            round_trip_ns: 0,
            state_publish_ns: 0,
            sim_time_ns: 0,
            slips: 0,
            slipped_ns: 0,
            transitions: Vec::with_capacity(TRANSITIONS),
            fault_dropped_states: 0,
            poison: false,
            separation: Separation::new(n, scenario.fleet.min_separation),
            positions: vec![[0.0; 3]; if n > 1 { n } else { 0 }],
            positions_t: None,
            measured: vec![VehicleState::default(); n],
            truth: vec![VehicleState::default(); n],
            reports: vec![CycleReport::default(); n],
            rows: vec![Row::default(); n],
            applied: vec![ActuatorCommand::default(); n],
            actuator_flags: vec![0; n],
            readings: vec![Readings::default(); n],
            sensor_samples: if scenario.sensors.enabled {
                vec![SensorSample::default(); n]
            } else {
                Vec::new()
            },
            cycle_reports: true,
            prepared: (0, 0),
        };
        for (i, v) in node.fleet.iter().enumerate() {
            node.truth[i] = v.plant.sample();
        }
        Ok(node)
    }

    /// Starts the schedule: state 0 is nominally due at `t0_ns`, the deadline of tick k is
    /// `t0_ns + (k + 1) dt`. Runs the failsafe law once, so that its code is resident when it
    /// is first needed.
    pub fn start(&mut self, t0_ns: u64) {
        self.t0 = t0_ns;
        self.nominal_ns = t0_ns;
        let v = &self.fleet[0];
        let s = v.plant.state();
        let rates = euler_rates(&s.euler, &s.body_rates);
        std::hint::black_box(v.safe_descent.command(
            s.position[2],
            s.velocity[2],
            &s.euler,
            &rates,
        ));
    }

    /// Fleet size N.
    pub fn vehicles(&self) -> u32 {
        self.vehicles
    }

    /// The current tick k.
    pub fn tick(&self) -> u64 {
        self.tick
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

    /// The deadline of the current tick's commands, ns (real time).
    pub fn deadline(&self) -> u64 {
        self.t0 + (self.tick() + 1) * self.period_ns
    }

    /// When the current states were published, ns.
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

    /// The states of tick k as the controller sees them, stamped `version` and `now_ns`, and
    /// booked as published at `now_ns` ([`PlantNode::prepare_states`] then
    /// [`PlantNode::state_sent`]). `None`: dropped by fault injection (counted, not a loss of
    /// the log).
    pub fn outgoing_states(&mut self, now_ns: u64, version: u32) -> Option<&[VehicleState]> {
        let publish = self.prepare_states(version);
        if publish {
            self.stamp_states(now_ns);
        }
        self.state_sent(now_ns);
        publish.then_some(&self.measured[..])
    }

    /// The states of tick k (with the sensor noise of `[plant.state_noise]`, one entry per
    /// vehicle), stamped `version` but not yet with their publish time, in
    /// [`PlantNode::states`] (a caller with a clock stamps them right before sending
    /// ([`PlantNode::stamp_states`]), then calls [`PlantNode::state_sent`]). `false`: the
    /// sample is dropped by fault injection (counted, not a loss of the log).
    pub fn prepare_states(&mut self, version: u32) -> bool {
        let publish = self.state_faults_decide();
        let context = self.prepare_context(version);
        let mut lanes = lanes!(self);
        lanes.prepare(&context, &self.state_faults);
        self.prepared = (context.flags, version);
        self.sim_time_ns = self.truth[0].header.sim_time_ns;
        publish
    }

    /// The fault decision for the states of the current tick, taken once: `false`, they are
    /// dropped.
    fn state_faults_decide(&mut self) -> bool {
        let action = self.state_faults.before_publish(self.tick());
        self.poison = action == Action::Poison;
        if action == Action::Drop {
            self.fault_dropped_states += 1;
            false
        } else {
            true
        }
    }

    /// What preparing the states of the current tick needs beyond each vehicle.
    fn prepare_context(&self, version: u32) -> PrepareContext {
        PrepareContext {
            flags: self.flags(),
            version,
            vehicles: self.vehicles,
            poison: self.poison,
            dt: self.fleet[0].plant.dt(),
        }
    }

    /// Stamps the prepared states with their publish time.
    #[inline]
    pub fn stamp_states(&mut self, publish_ns: u64) {
        for s in &mut self.measured {
            s.header.publish_time_ns = publish_ns;
        }
    }

    /// The states last prepared, one entry per vehicle.
    pub fn states(&self) -> &[VehicleState] {
        &self.measured
    }

    /// The states of tick k left at `publish_ns` (or were dropped then): booked for the
    /// deadline accounting.
    pub fn state_sent(&mut self, publish_ns: u64) {
        let k = self.tick();
        self.state_publish_ns = publish_ns;
        for v in &mut self.fleet {
            v.answer = None;
            v.heard = false;
        }
        self.heard = 0;
        self.booked = false;
        self.answer_publish_ns = 0;
        self.round_trip_ns = 0;
        self.book.state_published(k, self.nominal_ns, publish_ns);
        if k > 0 {
            self.book.expire(k, false);
        }
    }

    /// The true states of the current tick (what the log records), as of the last
    /// [`PlantNode::prepare_states`].
    pub fn true_states(&self) -> &[VehicleState] {
        &self.truth
    }

    /// What each vehicle's sensors read at the current tick, as of the last
    /// [`PlantNode::prepare_states`] (every reading `None` without `[sensors]`).
    pub fn readings(&self) -> &[Readings] {
        &self.readings
    }

    /// The sensor samples of the current tick for the wire (empty without `[sensors]`): each
    /// vehicle's readings with the header of its state (as last prepared, or marked as the end
    /// of the run) stamped `publish_ns`, and its rotor speeds (the motors' telemetry).
    pub fn sensor_samples(&mut self, publish_ns: u64) -> &[SensorSample] {
        let (flags, version) = self.prepared;
        // The state's header is the true state's, with the flags and version it was prepared
        // with; the state noise leaves the rotor speeds as they are.
        for ((out, r), s) in self
            .sensor_samples
            .iter_mut()
            .zip(&self.readings)
            .zip(&self.truth)
        {
            let mut header = s.header;
            header.flags = flags;
            header.version = version;
            header.publish_time_ns = publish_ns;
            *out = r.to_sample(header, s.rotor_speeds);
        }
        &self.sensor_samples
    }

    /// The last states again, marked as the end of the run (a run stopped early tells the
    /// controller, and through it the planner).
    pub fn end_of_run_states(&mut self, now_ns: u64, version: u32) -> &[VehicleState] {
        let flags = self.flags() | FLAG_END_OF_RUN;
        self.prepared = (flags, version);
        for (i, v) in self.fleet.iter().enumerate() {
            let mut state = v.plant.measured_sample();
            state.header.flags = flags;
            state.header.version = version;
            state.header.publish_time_ns = now_ns;
            state.header.vehicle = i as u32;
            state.header.vehicles = self.vehicles;
            self.measured[i] = state;
        }
        &self.measured
    }

    /// One vehicle's command arrived at `now_ns` ([`PlantNode::on_commands`] of one entry).
    pub fn on_command(&mut self, c: &ActuatorCommand, now_ns: u64) -> Result<(), Refusal> {
        self.on_commands(std::slice::from_ref(c), now_ns)
    }

    /// A command sample arrived at `now_ns` (entries for some or all of the vehicles). An entry
    /// for the current state is its vehicle's answer (the first one counts); one for an earlier
    /// state is late (and evidence for that state's miss); a non-finite one, one for a state
    /// not yet published or for a vehicle not in the fleet is refused (and its vehicle, when
    /// it has one, is not answered: its failsafe decides). A peer of another contract or fleet
    /// size is an error.
    pub fn on_commands(&mut self, batch: &[ActuatorCommand], now_ns: u64) -> Result<(), Refusal> {
        let k = self.tick();
        let mut current: Option<&ActuatorCommand> = None;
        let mut late: Option<&ActuatorCommand> = None;
        for c in batch {
            check_contract(c, self.vehicles, "a controller", "plant")?;
            let i = c.header.vehicle as usize;
            if c.state_seq > k || i >= self.fleet.len() {
                self.book.rejected_command();
            } else if c.state_seq == k {
                current.get_or_insert(c);
                let v = &mut self.fleet[i];
                if !v.heard {
                    v.heard = true;
                    self.heard += 1;
                    self.answer_publish_ns = self.answer_publish_ns.max(c.header.publish_time_ns);
                    if c.is_finite() {
                        v.answer = Some(*c);
                        self.health_flagged += u64::from(c.health != 0);
                    } else {
                        self.book.rejected_command();
                    }
                }
            } else {
                late.get_or_insert(c);
            }
        }
        if let Some(c) = current {
            if self.heard == self.vehicles && !self.booked {
                self.booked = true;
                self.round_trip_ns = now_ns.saturating_sub(self.state_publish_ns);
                self.book.command_arrived(k, Evidence::of(c), k);
            }
        }
        if let Some(c) = late {
            self.book.late_command();
            self.book.command_arrived(c.state_seq, Evidence::of(c), k);
        }
        Ok(())
    }

    /// Every vehicle's command for the current state has come (valid or refused).
    pub fn answered(&self) -> bool {
        self.heard == self.vehicles
    }

    /// Round trip of the current states' answer, ns (0: not complete yet).
    pub fn round_trip_ns(&self) -> u64 {
        self.round_trip_ns
    }

    /// Settles tick k at `woke_ns` (when the plant looked, at or after the deadline; lockstep:
    /// any time). `controller_dead`: the controller's node is known dead or gone.
    pub fn settle(&mut self, woke_ns: u64, controller_dead: bool) -> Result<Settled, PlantError> {
        let (settled, context) = self.settle_context(woke_ns, controller_dead);
        let mut lanes = lanes!(self);
        let result = lanes.settle(&context);
        let transitions = lanes.transitions;
        self.collect_transitions(transitions);
        if let Some(t) = self.positions_t.take() {
            self.separation.add(t, &self.positions);
        }
        self.keep_positions();
        result.map(|()| settled)
    }

    /// Steps 3 and 4 of tick k and step 1 of tick k + 1 in one pass over the fleet, its chunks
    /// shared by `crew`: settles tick k at `woke_ns` ([`PlantNode::settle`]), steps every
    /// vehicle ([`PlantNode::step`]) and prepares the states of tick k + 1, stamped `version`
    /// ([`PlantNode::prepare_states`]). The same values as those three calls, whatever the
    /// crew. Returns the settled tick and whether the new states are to be published.
    pub fn advance(
        &mut self,
        crew: &mut Crew,
        woke_ns: u64,
        controller_dead: bool,
        version: u32,
    ) -> Result<(Settled, bool), PlantError> {
        let mut measured = std::mem::take(&mut self.measured);
        let result = self.advance_into(
            crew,
            woke_ns,
            controller_dead,
            version,
            as_uninit(&mut measured),
        );
        self.measured = measured;
        result
    }

    /// [`PlantNode::advance`], the states of tick k + 1 for the controller written into
    /// `out` (one slot per vehicle, every one written: a loan of the state service, written
    /// in place) instead of the node's own ([`PlantNode::states`] keeps the ones before).
    /// Their publish time is left to the caller.
    pub fn advance_into(
        &mut self,
        crew: &mut Crew,
        woke_ns: u64,
        controller_dead: bool,
        version: u32,
        out: &mut [MaybeUninit<VehicleState>],
    ) -> Result<(Settled, bool), PlantError> {
        assert_eq!(out.len(), self.fleet.len(), "one state slot per vehicle");
        let (settled, settle) = self.settle_context(woke_ns, controller_dead);
        self.tick += 1;
        let publish = self.state_faults_decide();
        let prepare = self.prepare_context(version);
        let faults = &self.state_faults;
        let (transitions, error) = if crew.threads() == 1 || self.fleet.len() <= MIN_PIECE {
            // One thread: the same jobs in the same order, without cutting the fleet.
            if let Some(t) = self.positions_t.take() {
                self.separation.add(t, &self.positions);
            }
            let mut lanes = lanes!(self, out);
            lanes.advance(&settle, &prepare, faults);
            (lanes.transitions, lanes.error.take())
        } else {
            // The separation of the tick before (a sweep over the fleet) is one more job of the
            // pass, the first taken; the vehicles' chunks follow.
            let mut jobs: [Option<Job<'_>>; PIECES + 1] = [const { None }; PIECES + 1];
            jobs[0] = self.positions_t.take().map(|t| Job::Separation {
                separation: &mut self.separation,
                t,
                positions: &self.positions,
            });
            let lanes = pieces::<_, PIECES>(lanes!(self, out), MIN_PIECE);
            for (slot, piece) in jobs[1..].iter_mut().zip(lanes) {
                *slot = piece.map(Job::Lanes);
            }
            crew.for_each_chunk_mut(&mut jobs, 1, |_, job| match &mut job[0] {
                Some(Job::Lanes(lanes)) => lanes.advance(&settle, &prepare, faults),
                Some(Job::Separation {
                    separation,
                    t,
                    positions,
                }) => separation.add(*t, positions),
                None => {}
            });
            let mut transitions = 0;
            let mut error = None;
            for job in jobs.iter_mut() {
                if let Some(Job::Lanes(lanes)) = job {
                    transitions += lanes.transitions;
                    if error.is_none() {
                        error = lanes.error.take();
                    }
                }
            }
            (transitions, error)
        };
        self.collect_transitions(transitions);
        self.keep_positions();
        self.prepared = (prepare.flags, version);
        self.sim_time_ns = self.truth[0].header.sim_time_ns;
        match error {
            Some(e) => Err(e),
            None => Ok((settled, publish)),
        }
    }

    /// The fleet-wide part of settling tick k at `woke_ns`: the schedule, the deadline book;
    /// what each vehicle's part needs.
    fn settle_context(&mut self, woke_ns: u64, controller_dead: bool) -> (Settled, SettleContext) {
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
        let in_time = |publish_ns: u64| lockstep || publish_ns <= deadline;
        let heard_all = self.heard == self.vehicles;
        let timely = heard_all && in_time(self.answer_publish_ns);
        // A miss while the controller is dead, or while the failsafe flies every vehicle, is a
        // crash, not a lateness: counted apart.
        // Under the failsafe a command published in time that arrives late still is the link's.
        let failsafe = self.fleet.iter().all(|v| v.supervisor.in_failsafe());
        if lockstep {
            self.book
                .settle_flown(k, timely, woke_ns, woke_ns, controller_dead, failsafe);
        } else {
            self.book
                .settle_flown(k, timely, deadline, woke_ns, controller_dead, failsafe);
        }
        if self.heard > 0 && !in_time(self.answer_publish_ns) {
            self.book.late_command();
        }
        let slack = (timely && !lockstep).then(|| scheduled.saturating_sub(self.answer_publish_ns));
        let counts = *self.book.counts();
        let round_trip = (self.round_trip_ns > 0).then_some(self.round_trip_ns);
        self.nominal_ns = deadline;
        let settled = Settled {
            tick: k,
            timely,
            round_trip_ns: round_trip,
            lateness_ns: (!lockstep).then_some(lateness),
            slack_ns: slack,
        };
        let context = SettleContext {
            tick: k,
            lockstep,
            deadline,
            controller_dead,
            report_flags: self.flags() & FLAG_LOCKSTEP,
            sim_time_ns: self.sim_time_ns,
            vehicles: self.vehicles,
            round_trip_ns: round_trip.unwrap_or(NO_DURATION),
            wake_jitter_ns: if lockstep { NO_DURATION } else { lateness },
            deadline_slack_ns: slack.unwrap_or(NO_DURATION),
            not_our_code: counts.not_our_code(),
            loop_misses: counts.code_misses(),
            slips: self.slips,
            cycle_reports: self.cycle_reports,
        };
        (settled, context)
    }

    /// Keeps the positions of the tick just settled for the separation (a fleet).
    fn keep_positions(&mut self) {
        if self.positions.is_empty() {
            return;
        }
        for (p, row) in self.positions.iter_mut().zip(&self.rows) {
            *p = row.position;
        }
        self.positions_t = Some(self.rows[0].t);
    }

    /// Each vehicle's tracking metrics over the settled ticks, completed, in index order.
    pub fn metrics(&self) -> Vec<Metrics> {
        self.fleet.iter().map(|v| v.metrics.finish()).collect()
    }

    /// Vehicle `i`'s tracking metrics so far (not completed).
    pub fn metrics_of(&self, i: usize) -> &Metrics {
        &self.fleet[i].metrics
    }

    /// Gives every vehicle's metrics the trees of the scene (the clearance).
    pub fn with_trees(mut self, trees: &[planner::Tree]) -> Self {
        for v in &mut self.fleet {
            v.metrics = v.metrics.with_trees(trees);
        }
        self
    }

    /// The fleet's closest approach over every settled tick.
    pub fn separation(&self) -> Separation {
        let mut s = self.separation.clone();
        if let Some(t) = self.positions_t {
            s.add(t, &self.positions);
        }
        s
    }

    /// Moves the failsafe transitions of the tick just settled (`pending` of them) into the
    /// node's list, in vehicle order.
    fn collect_transitions(&mut self, pending: u32) {
        if pending == 0 {
            return;
        }
        for v in &mut self.fleet {
            if let Some(t) = v.transition.take() {
                // The bound, not the capacity: a cloned node's list has none.
                if self.transitions.len() < TRANSITIONS {
                    self.transitions.push(t);
                }
            }
        }
    }

    /// Whether the cycle reports are written (default: yes). A loop whose cycle reports
    /// nobody reads (no recorder) turns them off: settling skips them, [`PlantNode::reports`]
    /// then keeps the last ones written.
    pub fn set_cycle_reports(&mut self, on: bool) {
        self.cycle_reports = on;
    }

    /// The cycle reports are written.
    pub fn cycle_reports(&self) -> bool {
        self.cycle_reports
    }

    /// Each vehicle's cycle report of the last settled tick (publish time left to the caller).
    pub fn reports(&self) -> &[CycleReport] {
        &self.reports
    }

    /// The same, to stamp.
    pub fn reports_mut(&mut self) -> &mut [CycleReport] {
        &mut self.reports
    }

    /// Each vehicle's trajectory row of the last settled tick: the true state and the command
    /// applied over [t_k, t_k+1).
    pub fn rows(&self) -> &[Row] {
        &self.rows
    }

    /// Each vehicle's command applied over the last settled tick (its controller's, the held
    /// one, or its failsafe's).
    pub fn applied(&self) -> &[ActuatorCommand] {
        &self.applied
    }

    /// Saturation flags of each vehicle's own actuators for its applied command.
    pub fn actuator_flags(&self) -> &[u32] {
        &self.actuator_flags
    }

    /// x_{k+1} = RK4(x_k, u_k, dt) for every vehicle: the next tick.
    pub fn step(&mut self) -> Result<(), PlantError> {
        let result = lanes!(self).step();
        self.tick += 1;
        result
    }

    /// An estimator's status sample arrived (entries for the fleet, all with the same
    /// timing): the evidence its miss attribution needs. Statuses of another contract, or
    /// with no entry, are ignored (they carry evidence only).
    pub fn on_estimator_statuses(&mut self, batch: &[EstimateStatus]) {
        if let Some(s) = batch.first() {
            if s.header.version == CONTRACT_VERSION {
                self.book.stage_arrived(s.header.seq, StageEvidence::of(s));
            }
        }
    }

    /// A command sample that arrived after the last tick (the run's grace period): late when
    /// it answers a past state, refused otherwise.
    pub fn on_commands_after_end(&mut self, batch: &[ActuatorCommand]) {
        let k = self.tick();
        match batch.first() {
            Some(c) if c.state_seq < k => {
                self.book.late_command();
                self.book.command_arrived(c.state_seq, Evidence::of(c), k);
            }
            Some(_) => self.book.rejected_command(),
            None => {}
        }
    }

    /// Ends the accounting: misses still waiting for evidence are counted as unanswered.
    pub fn close(&mut self) {
        let k = self.tick();
        self.book.expire(k, true);
    }

    /// Vehicle commands received with a Lyapunov health flag (`shared_types::health`).
    pub fn health_flagged(&self) -> u64 {
        self.health_flagged
    }

    pub fn counts(&self) -> &Counts {
        self.book.counts()
    }

    /// The failsafe of vehicle `i`.
    pub fn supervisor(&self, i: usize) -> &Supervisor {
        &self.fleet[i].supervisor
    }

    /// The failsafes over the fleet.
    pub fn failsafe_counts(&self) -> FailsafeCounts {
        let mut c = FailsafeCounts::default();
        for v in &self.fleet {
            c.trips += v.supervisor.trips();
            c.hand_backs += v.supervisor.hand_backs();
            c.cycles += v.failsafe_cycles;
            c.in_failsafe_at_end += u32::from(v.supervisor.in_failsafe());
            c.vehicles_tripped += u32::from(v.supervisor.trips() > 0);
        }
        c
    }

    /// Failsafe transitions (the first [`TRANSITIONS`] over the fleet).
    pub fn transitions(&self) -> &[FailsafeTransition] {
        &self.transitions
    }

    /// Cycles flown by the failsafe law of vehicle `i`.
    pub fn failsafe_cycles(&self, i: usize) -> u64 {
        self.fleet[i].failsafe_cycles
    }

    /// Host stalls absorbed by moving the schedule, and their total, ns.
    pub fn slips(&self) -> (u64, u64) {
        (self.slips, self.slipped_ns)
    }

    /// States not published on purpose (fault injection).
    pub fn fault_dropped_states(&self) -> u64 {
        self.fault_dropped_states
    }

    /// The plant of vehicle `i`.
    pub fn plant(&self, i: usize) -> &Plant {
        &self.fleet[i].plant
    }

    /// The highest touchdown speed over the fleet, m/s.
    pub fn max_touchdown_speed(&self) -> f64 {
        self.fleet
            .iter()
            .map(|v| v.plant.max_touchdown_speed())
            .fold(0.0, f64::max)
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

    /// Vehicle 0's view of a settled tick.
    struct One {
        timely: bool,
        round_trip_ns: Option<u64>,
        lateness_ns: Option<u64>,
        report: CycleReport,
        applied: ActuatorCommand,
    }

    fn settle(n: &mut PlantNode, woke: u64, dead: bool) -> One {
        let s = n.settle(woke, dead).unwrap();
        One {
            timely: s.timely,
            round_trip_ns: s.round_trip_ns,
            lateness_ns: s.lateness_ns,
            report: n.reports()[0],
            applied: n.applied()[0],
        }
    }

    fn out(n: &mut PlantNode, t: u64) -> Option<VehicleState> {
        n.outgoing_states(t, CONTRACT_VERSION).map(|s| s[0])
    }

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
    fn tick(n: &mut PlantNode, t: u64, answer_after: Option<u64>, woke: u64) -> One {
        let s = out(n, t).unwrap();
        if let Some(d) = answer_after {
            let c = answer(&s, hover(n), t + 10_000, t + d);
            n.on_command(&c, t + d).unwrap();
        }
        let settled = settle(n, woke, false);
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
        let s1 = out(&mut n, d0).unwrap();
        let s = settle(&mut n, d1, false);
        assert!(!s.timely);
        assert_eq!(s.report.outcome, OUTCOME_HELD);
        n.step().unwrap();
        let _ = out(&mut n, d1).unwrap();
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
        let _ = out(&mut n, t).unwrap();
        let d = n.deadline();
        let s = settle(&mut n, d, true);
        assert!(n.supervisor(0).in_failsafe());
        assert_ne!(s.applied.saturation & shared_types::saturation::FAILSAFE, 0);
        assert_eq!(n.counts().controller_absent, 1);
        assert!(n.transitions()[0].entered);
        assert_eq!(n.transitions()[0].last_timely_tick, 0);
        assert_eq!(n.failsafe_cycles(0), 1);
    }

    #[test]
    fn commands_published_in_time_that_arrive_two_ticks_late_are_link_misses() {
        let mut n = node(Settings::default());
        let mut in_flight: Vec<ActuatorCommand> = Vec::new();
        for _ in 0..200 {
            let t = n.deadline() - MS;
            let s = out(&mut n, t).unwrap();
            // Published 100 us after the state, delivered 2 ms later.
            in_flight.push(answer(&s, hover(&n), t + 10_000, t + 100_000));
            let due: Vec<_> = in_flight
                .iter()
                .filter(|c| c.header.publish_time_ns + 2 * MS <= t + 50_000)
                .copied()
                .collect();
            in_flight.retain(|c| c.header.publish_time_ns + 2 * MS > t + 50_000);
            for c in &due {
                n.on_command(c, t + 50_000).unwrap();
            }
            let d = n.deadline();
            settle(&mut n, d, false);
            n.step().unwrap();
        }
        n.close();
        assert!(n.supervisor(0).in_failsafe());
        assert_eq!(n.counts().deadlines, 200);
        assert_eq!(n.counts().on_time, 0);
        assert!(n.counts().link_misses >= 195, "{:?}", n.counts());
        assert!(n.counts().controller_absent <= 3, "{:?}", n.counts());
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
        assert!(n.supervisor(0).in_failsafe());
        assert_eq!(n.supervisor(0).trips(), 1);
        for i in 0..10 {
            assert!(n.supervisor(0).in_failsafe(), "handed back after {i}");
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
        assert!(!n.supervisor(0).in_failsafe());
        assert_eq!(n.supervisor(0).hand_backs(), 1);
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
        let s = out(&mut n, 10 * MS).unwrap();
        let mut c = answer(&s, [f64::NAN, 0.0, 0.0, 0.0], 10 * MS, 10 * MS + 1);
        n.on_command(&c, 10 * MS + 1).unwrap();
        c.u[0] = 1.0;
        c.state_seq = 5;
        n.on_command(&c, 10 * MS + 2).unwrap();
        assert_eq!(n.counts().rejected_commands, 2);
        // The refused command was its vehicle's answer: the tick is on time, the vehicle holds
        // its command (its failsafe counts the miss), and nothing else is awaited.
        assert!(n.answered());
        let d = n.deadline();
        let settled = settle(&mut n, d, false);
        assert!(settled.timely);
        assert_eq!(settled.report.outcome, OUTCOME_HELD);
        assert_eq!(n.counts().misses(), 0);
        c.state_seq = 0;
        c.header.version = 99;
        let e = n.on_command(&c, 10 * MS + 3).unwrap_err();
        let Refusal::Version(e) = e else {
            panic!("{e:?}")
        };
        assert_eq!((e.theirs, e.ours), (99, CONTRACT_VERSION));
        c.header.version = CONTRACT_VERSION;
        c.header.vehicles = 2;
        assert!(matches!(
            n.on_command(&c, 10 * MS + 4),
            Err(Refusal::Fleet(f)) if (f.theirs, f.ours) == (2, 1)
        ));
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
            if out(&mut n, t).is_some() {
                published += 1;
            }
            let d = n.deadline();
            settle(&mut n, d, false);
            n.step().unwrap();
        }
        // Three ticks: states 0 and 2 published, state 1 (the 2nd) dropped.
        assert_eq!((published, n.fault_dropped_states()), (2, 1));
        // The final state (tick 3, the 4th) is dropped too; the end-of-run state says so.
        let t = n.deadline() - MS;
        assert_eq!(out(&mut n, t), None);
        assert_eq!(n.fault_dropped_states(), 2);
        let end = n.end_of_run_states(0, CONTRACT_VERSION)[0];
        assert_ne!(end.header.flags & FLAG_END_OF_RUN, 0);
    }

    #[test]
    fn a_bad_or_missing_command_for_one_vehicle_fails_that_vehicle_alone() {
        let mut sc = Scenario::paper();
        sc.run.duration = 1.0;
        sc.fleet.vehicles = 4;
        let mut n = PlantNode::new(&sc, Settings::default()).unwrap();
        n.start(10 * MS);
        assert_eq!(n.vehicles(), 4);
        let hover = hover(&n);
        for k in 0..5u64 {
            let t = n.deadline() - MS;
            let states = n.outgoing_states(t, CONTRACT_VERSION).unwrap().to_vec();
            assert!(states.iter().enumerate().all(|(i, s)| (
                s.header.vehicle,
                s.header.vehicles,
                s.header.seq
            ) == (i as u32, 4, k)));
            // Vehicle 1 gets NaN, vehicle 3 no entry at all (a controller split that stalled).
            let batch: Vec<_> = states
                .iter()
                .filter(|s| s.header.vehicle != 3)
                .map(|s| {
                    let u = if s.header.vehicle == 1 {
                        [f64::NAN; 4]
                    } else {
                        hover
                    };
                    let mut c = answer(s, u, t + 10_000, t + 100_000);
                    c.header.vehicle = s.header.vehicle;
                    c.header.vehicles = 4;
                    c
                })
                .collect();
            n.on_commands(&batch, t + 100_000).unwrap();
            assert!(!n.answered(), "vehicle 3 not heard");
            let d = n.deadline();
            let settled = n.settle(d, false).unwrap();
            assert!(!settled.timely, "the fleet's answer was incomplete");
            let outcomes: Vec<_> = n.reports().iter().map(|r| r.outcome).collect();
            assert_eq!(
                outcomes,
                [OUTCOME_ON_TIME, OUTCOME_HELD, OUTCOME_ON_TIME, OUTCOME_HELD]
            );
            n.step().unwrap();
        }
        // Three misses trip vehicles 1 and 3; vehicles 0 and 2 still fly their commands.
        for (i, failed) in [(0, false), (1, true), (2, false), (3, true)] {
            assert_eq!(n.supervisor(i).in_failsafe(), failed, "vehicle {i}");
        }
        assert_eq!(n.applied()[0].u, hover);
        assert_eq!(n.applied()[2].u, hover);
        assert_ne!(
            n.applied()[1].saturation & shared_types::saturation::FAILSAFE,
            0
        );
        let c = n.failsafe_counts();
        assert_eq!(
            (c.trips, c.vehicles_tripped, c.in_failsafe_at_end),
            (2, 2, 2)
        );
        assert!(n
            .transitions()
            .iter()
            .all(|t| t.vehicle == 1 || t.vehicle == 3));
        // The tick misses are the fleet's: each counted once (at the close: no late answer
        // came as evidence).
        n.close();
        assert_eq!(n.counts().misses(), 5);
    }

    /// The fleet's commands for the current states: hover, but vehicle 3 gets NaN from tick
    /// 20 to 29 (its failsafe trips and hands back) and vehicle 17 is silent from tick 50.
    fn fleet_answer(n: &PlantNode, states: &[VehicleState], t: u64) -> Vec<ActuatorCommand> {
        let hover = hover(n);
        states
            .iter()
            .filter(|s| !(s.header.vehicle == 17 && s.header.seq >= 50))
            .map(|s| {
                let k = s.header.seq;
                let u = if s.header.vehicle == 3 && (20..30).contains(&k) {
                    [f64::NAN; 4]
                } else {
                    let w = 1.0 + 1e-3 * f64::from(s.header.vehicle) * ((k % 7) as f64);
                    hover.map(|h| h * w)
                };
                let mut c = answer(s, u, t, t);
                c.header.vehicle = s.header.vehicle;
                c.header.vehicles = n.vehicles();
                c
            })
            .collect()
    }

    #[test]
    fn advance_on_a_crew_is_bit_identical_to_settle_step_and_prepare() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../scenarios/realistic-wind.toml"
        );
        let mut sc = Scenario::load_or_paper(Some(std::path::Path::new(path))).unwrap();
        sc.run.duration = 0.2;
        sc.fleet.vehicles = 40;
        let settings = Settings {
            lockstep: true,
            ..Settings::default()
        };
        let mut one = PlantNode::new(&sc, settings).unwrap();
        let mut two = one.clone();
        let mut crew = Crew::with_helper("test-helper", || {}).unwrap();
        assert_eq!(crew.threads(), 2);
        one.start(0);
        two.start(0);
        let bits = |s: &[VehicleState]| format!("{s:?}");
        assert!(two.prepare_states(CONTRACT_VERSION));
        let mut t = 1_000;
        while !one.done() {
            t += 1_000;
            let states = one.outgoing_states(t, CONTRACT_VERSION).unwrap().to_vec();
            two.stamp_states(t);
            two.state_sent(t);
            assert_eq!(bits(&states), bits(two.states()), "tick {}", one.tick());
            assert_eq!(bits(one.true_states()), bits(two.true_states()));
            let batch = fleet_answer(&one, &states, t);
            one.on_commands(&batch, t).unwrap();
            two.on_commands(&batch, t).unwrap();
            let a = one.settle(t, false).unwrap();
            let (b, publish) = two.advance(&mut crew, t, false, CONTRACT_VERSION).unwrap();
            assert!(publish);
            assert_eq!(a, b);
            assert_eq!(format!("{:?}", one.rows()), format!("{:?}", two.rows()));
            assert_eq!(
                format!("{:?}", one.reports()),
                format!("{:?}", two.reports())
            );
            assert_eq!(
                format!("{:?}", one.applied()),
                format!("{:?}", two.applied())
            );
            one.step().unwrap();
        }
        assert!(two.done());
        assert_eq!(one.transitions(), two.transitions());
        assert!(one
            .transitions()
            .iter()
            .any(|t| t.vehicle == 3 && !t.entered));
        assert!(one
            .transitions()
            .iter()
            .any(|t| t.vehicle == 17 && t.entered));
        assert_eq!(one.failsafe_counts(), two.failsafe_counts());
        assert_eq!(one.counts(), two.counts());
        // The metrics and the closest approach (computed a tick late on the crew) agree too.
        assert_eq!(
            format!("{:?}", one.metrics()),
            format!("{:?}", two.metrics())
        );
        let (a, b) = (one.separation(), two.separation());
        assert_eq!(a.ticks(), one.ticks());
        assert_eq!((a.ticks(), a.closest()), (b.ticks(), b.closest()));
        assert!(a.closest().is_some());
    }

    #[test]
    fn states_written_in_place_equal_the_nodes_own_and_so_do_the_sensor_samples() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/mocap.toml");
        let mut sc = Scenario::load_or_paper(Some(std::path::Path::new(path))).unwrap();
        sc.run.duration = 0.1;
        sc.fleet.vehicles = 24;
        let settings = Settings {
            lockstep: true,
            ..Settings::default()
        };
        let mut own = PlantNode::new(&sc, settings).unwrap();
        let mut in_place = own.clone();
        let mut crew = Crew::with_helper("test-helper", || {}).unwrap();
        own.start(0);
        in_place.start(0);
        assert!(own.prepare_states(CONTRACT_VERSION));
        assert!(in_place.prepare_states(CONTRACT_VERSION));
        let bits = |s: &[VehicleState]| format!("{s:?}");
        // A loan's slots hold whatever was there: garbage, not zeros.
        let mut slots = vec![MaybeUninit::new(VehicleState::default()); 24];
        let mut loaned: Vec<VehicleState> = own.states().to_vec();
        let mut t = 1_000;
        while !own.done() {
            t += 1_000;
            assert_eq!(bits(own.states()), bits(&loaned), "tick {}", own.tick());
            assert_eq!(
                format!("{:?}", own.sensor_samples(t)),
                format!("{:?}", in_place.sensor_samples(t))
            );
            own.stamp_states(t);
            // Each sensor sample carries its state's header (and its rotor speeds).
            let samples = own.sensor_samples(t).to_vec();
            for (sample, state) in samples.iter().zip(own.states()) {
                assert_eq!(sample.header, state.header);
                assert_eq!(sample.rotor_speeds, state.rotor_speeds);
            }
            own.state_sent(t);
            in_place.state_sent(t);
            let batch = fleet_answer(&own, own.states(), t);
            own.on_commands(&batch, t).unwrap();
            in_place.on_commands(&batch, t).unwrap();
            for slot in slots.iter_mut() {
                slot.write(VehicleState {
                    position: [f64::NAN; 3],
                    ..VehicleState::default()
                });
            }
            let a = own.advance(&mut crew, t, false, CONTRACT_VERSION).unwrap();
            let b = in_place
                .advance_into(&mut crew, t, false, CONTRACT_VERSION, &mut slots)
                .unwrap();
            assert_eq!(a, b);
            // SAFETY: every slot was written above (and again by advance_into).
            loaned = slots.iter().map(|s| unsafe { s.assume_init() }).collect();
        }
        assert!(own
            .sensor_samples(t)
            .iter()
            .all(|s| s.header.vehicles == 24));
    }
}
