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
//! state without it); the log, the metrics and the observer see the true state. Fault injection
//! (`[faults]`) belongs to the transport and is left out here.

use controller::node::{ControllerNode, Taken, Window};
use controller::{Backstepping, ControllerError};
use planner::node::{Next, NotFinite, PlannerNode};
use planner::{Planner, PlannerError};
use plant::metrics::Metrics;
use plant::node::{PlantNode, Settings};
use plant::trajectory::Row;
use plant::{Plant, PlantError};
use recorder::flightlog::{FlightLog, LogError};
use runtime::inbox::VersionMismatch;
use shared_types::config::{FaultsConfig, Scenario};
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
    Contract(#[from] VersionMismatch),
    #[error("writing the trajectory: {0}")]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Log(#[from] LogError),
}

/// One step of the loop as seen by an observer.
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

/// What one tick did (owned: see [`StepView`] for the borrowed form).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    pub state: VehicleState,
    pub measured: VehicleState,
    pub reference: ReferenceSample,
    pub command: ActuatorCommand,
    pub row: Row,
}

/// The three nodes of the loop, built from one scenario.
#[derive(Clone)]
pub struct ClosedLoop {
    plant: PlantNode,
    controller: ControllerNode<Backstepping>,
    planner: PlannerNode,
    metrics: Metrics,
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
        let mut plant = PlantNode::new(&scenario, settings)?;
        plant.start(0);
        let law = controller::from_scenario(&scenario)?;
        let mut controller = ControllerNode::new(law, &scenario);
        let planner = PlannerNode::new(&scenario)?;
        let metrics = Metrics::new(&scenario).with_trees(&planner.planner().geometry().trees);
        let first = controller.first_request();
        let mut sim = Self {
            plant,
            controller,
            planner,
            metrics,
        };
        sim.serve(first)?;
        Ok(sim)
    }

    /// The planner serves `window` to the controller.
    fn serve(&mut self, window: Window) -> Result<(), SimError> {
        self.planner
            .on_request(&window.request(CONTRACT_VERSION, 0, 0))?;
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

    /// One tick k: x_k out, u_k = controller(x_k, r_k), settled and applied, x_{k+1} = RK4.
    pub fn tick(&mut self) -> Result<Step, SimError> {
        let measured = self
            .plant
            .outgoing_state(0, CONTRACT_VERSION)
            .unwrap_or_default();
        let state = *self.plant.true_state();
        let k = measured.header.seq;
        self.controller.take_state(&measured)?;
        let mut reference = ReferenceSample::default();
        if let Some(Taken::Answer(s)) = self.controller.next_state() {
            if let Some(w) = self.controller.reference_request(k) {
                self.serve(w)?;
            }
            let answer = self.controller.answer(&s);
            reference = answer.reference;
            self.plant.on_command(&answer.command, 0)?;
            if let Some(w) = answer.then_request {
                self.serve(w)?;
            }
        }
        let settled = self.plant.settle(0, false)?;
        let command = ActuatorCommand {
            saturation: settled.applied.saturation | settled.actuator_flags,
            ..settled.applied
        };
        self.metrics.add(&settled.row);
        self.plant.step()?;
        Ok(Step {
            state,
            measured,
            reference,
            command,
            row: settled.row,
        })
    }

    /// Runs the scenario; `observe` sees every step (tick k: x_k, r_k, u_k).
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
        Ok(self.metrics.finish())
    }

    pub fn plant(&self) -> &Plant {
        self.plant.plant()
    }

    pub fn controller(&self) -> &Backstepping {
        self.controller.law()
    }

    pub fn planner(&self) -> &Planner {
        self.planner.planner()
    }

    /// The parts, for a caller that keeps them (benchmarks).
    pub fn into_parts(self) -> (Plant, Backstepping, PlannerNode) {
        let plant = self.plant.plant().clone();
        (plant, self.controller.into_law(), self.planner)
    }
}

/// Runs `scenario` in process and writes `trajectory.csv` rows to `out`.
pub fn run_to_csv<W: std::io::Write>(
    scenario: &Scenario,
    out: &mut W,
) -> Result<Metrics, SimError> {
    run_recorded::<W, std::io::Cursor<Vec<u8>>>(scenario, out, None)
}

/// Runs `scenario` in process, writing `trajectory.csv` rows to `csv` and, when given, every
/// sample to the flight log (the same kind of MCAP file the recorder process writes).
pub fn run_recorded<W: std::io::Write, L: std::io::Write + std::io::Seek>(
    scenario: &Scenario,
    csv: &mut W,
    mut log: Option<&mut FlightLog<L>>,
) -> Result<Metrics, SimError> {
    let mut sim = ClosedLoop::new(scenario)?;
    writeln!(csv, "{}", plant::trajectory::CSV_HEADER)?;
    if let Some(log) = log.as_deref_mut() {
        log.write_scene(sim.planner(), scenario.run.duration)?;
    }
    let mut failure: Option<SimError> = None;
    let metrics = sim.run(|v| {
        if failure.is_some() {
            return;
        }
        if let Err(e) = v.row.write_csv(csv) {
            failure = Some(e.into());
            return;
        }
        if let Some(log) = log.as_deref_mut() {
            let cycle = CycleReport {
                header: v.state.header,
                round_trip_ns: NO_DURATION,
                wake_jitter_ns: NO_DURATION,
                deadline_slack_ns: NO_DURATION,
                outcome: OUTCOME_ON_TIME,
                applied_u: v.command.u,
                ..CycleReport::default()
            };
            let r = log
                .write_state(v.state)
                .and_then(|_| log.write_reference(v.reference))
                .and_then(|_| log.write_command(v.command, Some(true)))
                .and_then(|_| log.write_cycle(&cycle));
            if let Err(e) = r {
                failure = Some(e.into());
            }
        }
    })?;
    match failure {
        Some(e) => Err(e),
        None => Ok(metrics),
    }
}
