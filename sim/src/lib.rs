//! The in-process closed loop: the plant's, the controller's and the planner's nodes in one
//! thread, no IPC, no clock.
//!
//! This is the deterministic reference every multi-process run is compared to, and it is the
//! same code: tick k is [`plant::node::PlantNode`] (state x_k out), then
//! [`controller::node::ControllerNode`] (u_k = controller(x_k, r_k), references from
//! [`planner::node::PlannerNode`] as the controller asks for them), then the plant settles and
//! integrates x_{k+1} = RK4(x_k, u_k, dt): the order and the arithmetic of a lockstep run of
//! the three processes, with function calls for the transport.
//!
//! The controller is given the measured state (with `[plant.state_noise]`, equal to the true
//! state without it), or with `[estimator] controller_input = "estimate"` the estimate that
//! the estimator fuses from the vehicle's own sensors (`[sensors]`); the log, the metrics and
//! the observer see the true state. Fault injection
//! (`[faults]`) belongs to the transport and is left out here.

use controller::node::{ControllerNode, Taken, Window};
use controller::{Backstepping, ControllerError};
use estimator::{ErrorRow, EstimationMetrics, EstimatorError, EstimatorNode};
use flightlog::{FlightLog, LogError, FLEET_SCENE_EVERY};
use planner::node::{Next, NotFinite, PlannerNode};
use planner::{Planner, PlannerError};
use plant::metrics::Metrics;
use plant::node::{PlantNode, Settings};
use plant::separation::Separation;
use plant::{Plant, PlantError};
use runtime::crew::Crew;
use runtime::inbox::Refusal;
use shared_types::config::{FaultsConfig, Scenario};
use shared_types::trajectory::{CsvTrajectory, Row, TrajectorySink};
use shared_types::{
    ActuatorCommand, CycleReport, ReferenceSample, VehicleState, CONTRACT_VERSION, NO_DURATION,
    OUTCOME_ON_TIME,
};

/// Errors of an in-process run.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("plant: {0}")]
    Plant(#[from] PlantError),
    #[error("controller: {0}")]
    Controller(#[from] ControllerError),
    #[error("planner: {0}")]
    Planner(#[from] PlannerError),
    #[error("planner: {0}")]
    Reference(#[from] NotFinite),
    #[error(transparent)]
    Contract(#[from] Refusal),
    #[error("writing the trajectory: {0}")]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Log(#[from] LogError),
    #[error("estimator: {0}")]
    Estimator(#[from] EstimatorError),
}

/// One step of the loop as seen by an observer (one vehicle's view).
pub struct StepView<'a> {
    /// The true state x_k.
    pub state: &'a VehicleState,
    /// The state the controller was given (x_k plus the state noise).
    pub measured: &'a VehicleState,
    pub reference: &'a ReferenceSample,
    /// The command applied over [t_k, t_k+1), with the plant's actuator flags.
    pub command: &'a ActuatorCommand,
    pub row: &'a Row,
}

/// What one tick did for one vehicle (owned: see [`StepView`] for the borrowed form).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    pub state: VehicleState,
    pub measured: VehicleState,
    pub reference: ReferenceSample,
    pub command: ActuatorCommand,
    pub row: Row,
}

/// The three nodes of the loop, built from one scenario, flying its whole fleet.
#[derive(Clone)]
pub struct ClosedLoop {
    plant: PlantNode,
    controller: ControllerNode<Backstepping>,
    planner: PlannerNode,
    truth: Vec<VehicleState>,
    measured: Vec<VehicleState>,
    commands: Vec<ActuatorCommand>,
    /// The states of the next tick are prepared (and to be published: `Some(true)`).
    next_published: Option<bool>,
    /// The estimator (`[estimator]`), its metrics per vehicle, and whether the controller
    /// flies on its estimate.
    estimator: Option<EstimatorNode>,
    estimation: Vec<EstimationMetrics>,
    feed_estimate: bool,
}

impl ClosedLoop {
    pub fn new(scenario: &Scenario) -> Result<Self, SimError> {
        let scenario = Scenario {
            faults: FaultsConfig::default(),
            ..scenario.clone()
        };
        let settings = Settings {
            lockstep: true,
            ..Settings::default()
        };
        let planner = PlannerNode::new(&scenario)?;
        let mut plant =
            PlantNode::new(&scenario, settings)?.with_trees(&planner.planner().geometry().trees);
        plant.start(0);
        let mut controller = controller::fleet_from_scenario(&scenario)?;
        let n = plant.vehicles() as usize;
        let first = controller.first_request();
        let estimator = if scenario.estimator.enabled {
            Some(EstimatorNode::new(&scenario, plant.true_states())?)
        } else {
            None
        };
        let estimation = match estimator {
            Some(_) => vec![EstimationMetrics::new(scenario.estimator.metrics_from); n],
            None => Vec::new(),
        };
        let mut sim = Self {
            plant,
            controller,
            planner,
            truth: vec![VehicleState::default(); n],
            measured: vec![VehicleState::default(); n],
            commands: vec![ActuatorCommand::default(); n],
            next_published: None,
            estimator,
            estimation,
            feed_estimate: scenario.estimator.feeds_controller(),
        };
        sim.serve(first)?;
        Ok(sim)
    }

    /// The planner serves `window` to the controller.
    fn serve(&mut self, window: Window) -> Result<(), SimError> {
        let vehicles = self.plant.vehicles();
        self.planner
            .on_request(&window.request(CONTRACT_VERSION, vehicles, 0, 0))?;
        while let Some(next) = self.planner.next(CONTRACT_VERSION) {
            if let Next::Publish(r) = next? {
                self.controller.on_reference(&r)?;
            }
        }
        Ok(())
    }

    /// Ticks of the scenario.
    pub fn ticks(&self) -> u64 {
        self.plant.ticks()
    }

    /// Fleet size N.
    pub fn vehicles(&self) -> u32 {
        self.plant.vehicles()
    }

    /// One tick k for the whole fleet: x_k out, u_k = controller(x_k, r_k), settled and
    /// applied, x_{k+1} = RK4. The tick's values are then in [`ClosedLoop::states`],
    /// [`ClosedLoop::measured`], [`ClosedLoop::references`], [`ClosedLoop::commands`] and
    /// [`ClosedLoop::rows`].
    pub fn advance(&mut self) -> Result<(), SimError> {
        let published = match self.next_published.take() {
            Some(p) => {
                // Prepared by the last tick's [`PlantNode::advance`]: now sent.
                if p {
                    self.plant.stamp_states(0);
                }
                self.plant.state_sent(0);
                p
            }
            None => self.plant.outgoing_states(0, CONTRACT_VERSION).is_some(),
        };
        self.truth.copy_from_slice(self.plant.true_states());
        self.measured.copy_from_slice(self.plant.states());
        if let Some(e) = self.estimator.as_mut() {
            // The wire's sensor samples, as estimator-proc takes them from plant-proc.
            e.step_samples(self.plant.sensor_samples(0));
            for (i, m) in self.estimation.iter_mut().enumerate() {
                m.add(&self.truth[i], e.filter(i));
            }
            if self.feed_estimate {
                self.measured.copy_from_slice(e.estimates());
            }
        }
        let k = self.plant.tick();
        if published {
            self.controller.take_state(&self.measured)?;
        }
        if let Some(Taken::Answer { .. }) = self.controller.next_state() {
            if let Some(w) = self.controller.reference_request(k) {
                self.serve(w)?;
            }
            let answer = self.controller.answer(&self.measured);
            self.plant.on_commands(self.controller.commands(), 0)?;
            if let Some(w) = answer.then_request {
                self.serve(w)?;
            }
        }
        // Settle tick k, step, prepare the states of k + 1: the plant process's pass.
        let (_, next) = self
            .plant
            .advance(&mut Crew::alone(), 0, false, CONTRACT_VERSION)?;
        self.next_published = Some(next);
        for (i, (c, flags)) in self
            .plant
            .applied()
            .iter()
            .zip(self.plant.actuator_flags())
            .enumerate()
        {
            self.commands[i] = ActuatorCommand {
                saturation: c.saturation | flags,
                ..*c
            };
        }
        Ok(())
    }

    /// One tick k ([`ClosedLoop::advance`]); what it did for vehicle 0.
    pub fn tick(&mut self) -> Result<Step, SimError> {
        self.advance()?;
        Ok(self.step_of(0))
    }

    /// What the last tick did for vehicle `i`.
    pub fn step_of(&self, i: usize) -> Step {
        Step {
            state: self.truth[i],
            measured: self.measured[i],
            reference: self.controller.references()[i],
            command: self.commands[i],
            row: self.plant.rows()[i],
        }
    }

    /// The true states x_k of the last tick, one per vehicle.
    pub fn states(&self) -> &[VehicleState] {
        &self.truth
    }

    /// The states the controller was given in the last tick.
    pub fn measured(&self) -> &[VehicleState] {
        &self.measured
    }

    /// The references of the last tick (each vehicle's, its offset included).
    pub fn references(&self) -> &[ReferenceSample] {
        self.controller.references()
    }

    /// The commands applied over the last tick, with the plant's actuator flags.
    pub fn commands(&self) -> &[ActuatorCommand] {
        &self.commands
    }

    /// The shared reference of the last tick (vehicle 0's without its offset).
    pub fn planner_reference(&self) -> &ReferenceSample {
        self.controller.last_reference()
    }

    /// The plant's cycle reports of the last tick, one per vehicle.
    pub fn cycles(&self) -> &[CycleReport] {
        self.plant.reports()
    }

    /// The trajectory rows of the last tick.
    pub fn rows(&self) -> &[Row] {
        self.plant.rows()
    }

    /// All ticks done.
    pub fn done(&self) -> bool {
        self.plant.done()
    }

    /// Runs the scenario; `observe` sees every step of vehicle 0 (tick k: x_k, r_k, u_k).
    /// Returns vehicle 0's metrics.
    pub fn run(&mut self, mut observe: impl FnMut(&StepView<'_>)) -> Result<Metrics, SimError> {
        while !self.plant.done() {
            let s = self.tick()?;
            observe(&StepView {
                state: &s.state,
                measured: &s.measured,
                reference: &s.reference,
                command: &s.command,
                row: &s.row,
            });
        }
        Ok(self.plant.metrics_of(0).finish())
    }

    /// Runs the scenario; `observe` sees the loop after every tick. Returns every vehicle's
    /// metrics.
    pub fn run_fleet(
        &mut self,
        mut observe: impl FnMut(&ClosedLoop),
    ) -> Result<Vec<Metrics>, SimError> {
        while !self.plant.done() {
            self.advance()?;
            observe(self);
        }
        Ok(self.plant.metrics())
    }

    /// Vehicle `i`'s estimate against the truth so far (`None` without `[estimator]`).
    pub fn estimation(&self, i: usize) -> Option<shared_types::report::estimator::Estimation> {
        self.estimation.get(i).map(EstimationMetrics::report)
    }

    /// Vehicle `i`'s estimate against the truth at the last tick (`None` without
    /// `[estimator]`).
    pub fn estimation_row(&self, i: usize) -> Option<ErrorRow> {
        let e = self.estimator.as_ref()?;
        Some(ErrorRow::of(self.truth.get(i)?, e.filter(i)))
    }

    /// The estimator (`None` without `[estimator]`).
    pub fn estimator(&self) -> Option<&EstimatorNode> {
        self.estimator.as_ref()
    }

    /// The closest approach of two vehicles so far.
    pub fn separation(&self) -> Separation {
        self.plant.separation()
    }

    /// The plant node (every vehicle's failsafe, the deadline book).
    pub fn plant_node(&self) -> &PlantNode {
        &self.plant
    }

    /// The plant of vehicle 0.
    pub fn plant(&self) -> &Plant {
        self.plant.plant(0)
    }

    /// The law of vehicle 0.
    pub fn controller(&self) -> &Backstepping {
        self.controller.law()
    }

    pub fn planner(&self) -> &Planner {
        self.planner.planner()
    }

    /// The parts, for a caller that keeps them (benchmarks): vehicle 0's plant and law.
    pub fn into_parts(self) -> (Plant, Backstepping, PlannerNode) {
        let plant = self.plant.plant(0).clone();
        (plant, self.controller.into_law(), self.planner)
    }
}

/// Runs `scenario` in process and writes `trajectory.csv` rows to `out`; vehicle 0's metrics.
pub fn run_to_csv<W: std::io::Write>(
    scenario: &Scenario,
    out: &mut W,
) -> Result<Metrics, SimError> {
    let vehicles = scenario.fleet.vehicles;
    let mut csv = CsvTrajectory::new(out, vehicles)?;
    let flown = run_recorded::<std::io::Cursor<Vec<u8>>>(scenario, &mut csv, None)?;
    csv.finish()?;
    Ok(flown.metrics[0])
}

/// A finished in-process run: every vehicle's metrics and the loop as it ended.
pub struct Flown {
    pub metrics: Vec<Metrics>,
    pub sim: ClosedLoop,
    /// Vehicle 0's estimate against the truth, every tick (empty without `[estimator]`).
    pub estimation: Vec<ErrorRow>,
}

/// Runs `scenario` in process, writing every vehicle's row of every tick to `trajectory` (a
/// fleet's in vehicle order) and, when given, every sample to the flight log (the same kind of MCAP
/// file the recorder process writes).
pub fn run_recorded<L: std::io::Write + std::io::Seek>(
    scenario: &Scenario,
    trajectory: &mut dyn TrajectorySink,
    mut log: Option<&mut FlightLog<L>>,
) -> Result<Flown, SimError> {
    let mut sim = ClosedLoop::new(scenario)?;
    if let Some(log) = log.as_deref_mut() {
        log.write_scene(sim.planner(), scenario.run.duration)?;
    }
    let mut failure: Option<SimError> = None;
    let mut estimation = Vec::new();
    let metrics = sim.run_fleet(|sim| {
        if failure.is_some() {
            return;
        }
        if let Some(row) = sim.estimation_row(0) {
            estimation.push(row);
        }
        for (i, row) in sim.rows().iter().enumerate() {
            if let Err(e) = trajectory.row(i as u32, row) {
                failure = Some(e.into());
                return;
            }
        }
        if let Some(log) = log.as_deref_mut() {
            if let Err(e) = log_tick(log, sim) {
                failure = Some(e.into());
            }
        }
    })?;
    match failure {
        Some(e) => Err(e),
        None => Ok(Flown {
            metrics,
            sim,
            estimation,
        }),
    }
}

/// Logs one tick of the loop: for one vehicle its state, reference, command and cycle as JSON;
/// for a fleet the shared reference and one message per topic with every vehicle (the log must
/// have been made for the fleet: [`FlightLog::create_fleet`]).
fn log_tick<L: std::io::Write + std::io::Seek>(
    log: &mut FlightLog<L>,
    sim: &ClosedLoop,
) -> Result<(), LogError> {
    if sim.vehicles() > 1 {
        let states = sim.states();
        let k = states[0].header.seq;
        log.write_fleet_states(states)?;
        if k.is_multiple_of(FLEET_SCENE_EVERY) {
            log.write_fleet_scene(states)?;
        }
        log.write_reference(sim.planner_reference())?;
        log.write_fleet_commands(sim.commands(), Some(true))?;
        return log.write_fleet_cycles(sim.cycles());
    }
    let v = sim.step_of(0);
    let cycle = CycleReport {
        header: v.state.header,
        round_trip_ns: NO_DURATION,
        wake_jitter_ns: NO_DURATION,
        deadline_slack_ns: NO_DURATION,
        outcome: OUTCOME_ON_TIME,
        applied_u: v.command.u,
        ..CycleReport::default()
    };
    log.write_state(&v.state)?;
    log.write_reference(&v.reference)?;
    log.write_command(&v.command, Some(true))?;
    log.write_cycle(&cycle)
}
