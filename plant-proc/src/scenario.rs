//! The in-process closed loop: plant, controller and planner in one thread, no IPC.
//!
//! This is the deterministic reference every multi-process run is compared to: tick k takes
//! state x_k, looks up reference r_k, computes u_k = controller(x_k, r_k) and integrates
//! x_{k+1} = RK4(x_k, u_k, dt), exactly the order the three processes follow.
//!
//! The controller is given [`Plant::measured_sample`] (the state with `[plant.state_noise]`, equal
//! to [`Plant::sample`] without it); the log, the metrics and the observer see the true state.
//! The parts are built with [`controller::from_scenario`] (rotor limits for the allocation) and
//! [`Planner::from_scenario`] (the take-off from the initial state).

use crate::flightlog::{FlightLog, LogError};
use crate::metrics::Metrics;
use crate::plant::{Plant, PlantError};
use crate::trajectory::Row;
use controller::{Backstepping, ControlLaw, ControllerError};
use planner::{Planner, PlannerError};
use shared_types::config::Scenario;
use shared_types::{
    ActuatorCommand, CycleReport, ReferenceSample, VehicleState, NO_DURATION, OUTCOME_ON_TIME,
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
    pub command: &'a ActuatorCommand,
    pub row: &'a Row,
}

/// The three parts of the loop, built from one scenario.
pub struct ClosedLoop {
    pub plant: Plant,
    pub controller: Backstepping,
    pub planner: Planner,
    ticks: u64,
    metrics: Metrics,
}

impl ClosedLoop {
    pub fn new(scenario: &Scenario) -> Result<Self, SimError> {
        let plant = Plant::new(&scenario.vehicle, &scenario.plant)?;
        let controller = controller::from_scenario(scenario)?;
        let planner = Planner::from_scenario(scenario)?;
        let metrics = Metrics::new(scenario).with_trees(&planner.geometry().trees);
        Ok(Self {
            plant,
            controller,
            planner,
            ticks: scenario.ticks(),
            metrics,
        })
    }

    /// Runs the scenario; `observe` sees every step (tick k: x_k, r_k, u_k).
    pub fn run(&mut self, mut observe: impl FnMut(&StepView<'_>)) -> Result<Metrics, SimError> {
        let dt = self.plant.dt();
        let mut metrics = self.metrics;
        for k in 0..self.ticks {
            let state = self.plant.sample();
            let measured = self.plant.measured_sample();
            let reference = self.planner.sample(k, dt);
            let out = self.controller.compute(&measured, &reference);
            let command = out.to_command(&measured, &reference);
            let flags = self.plant.set_command(&command.u)?;
            let command = ActuatorCommand {
                saturation: command.saturation | flags,
                ..command
            };
            let row = Row::new(&state, &command);
            metrics.add(&row);
            observe(&StepView {
                state: &state,
                measured: &measured,
                reference: &reference,
                command: &command,
                row: &row,
            });
            self.plant.step()?;
        }
        Ok(metrics.finish())
    }
}

/// The metrics of a run of `scenario`, measuring the closest approach to its scene's trees (what
/// [`ClosedLoop`] uses; the plant process's recorder should start from the same).
pub fn metrics_for(scenario: &Scenario) -> Result<Metrics, SimError> {
    let planner = Planner::from_scenario(scenario)?;
    Ok(Metrics::new(scenario).with_trees(&planner.geometry().trees))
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
    writeln!(csv, "{}", crate::trajectory::CSV_HEADER)?;
    if let Some(log) = log.as_deref_mut() {
        log.write_scene(&sim.planner, scenario.run.duration)?;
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
