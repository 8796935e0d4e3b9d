//! The in-process closed loop: plant, controller and planner in one thread, no IPC.
//!
//! This is the deterministic reference every multi-process run is compared to: tick k takes
//! state x_k, looks up reference r_k, computes u_k = controller(x_k, r_k) and integrates
//! x_{k+1} = RK4(x_k, u_k, dt), exactly the order the three processes follow.

use crate::metrics::Metrics;
use crate::plant::{Plant, PlantError};
use crate::trajectory::Row;
use controller::{Backstepping, ControlLaw, ControllerError};
use planner::{Planner, PlannerError};
use shared_types::config::Scenario;
use shared_types::{ActuatorCommand, ReferenceSample, VehicleState};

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
}

/// One step of the loop as seen by an observer.
pub struct StepView<'a> {
    pub state: &'a VehicleState,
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
        let controller =
            Backstepping::new(&scenario.vehicle, &scenario.controller, scenario.plant.dt)?;
        let planner = Planner::from_config(
            &scenario.planner,
            scenario.base_dir.as_deref(),
            scenario.vehicle.arm_length,
            scenario.run.duration,
        )?;
        Ok(Self {
            plant,
            controller,
            planner,
            ticks: scenario.ticks(),
            metrics: Metrics::new(scenario),
        })
    }

    /// Runs the scenario; `observe` sees every step (tick k: x_k, r_k, u_k).
    pub fn run(&mut self, mut observe: impl FnMut(&StepView<'_>)) -> Result<Metrics, SimError> {
        let dt = self.plant.dt();
        let mut metrics = self.metrics;
        for k in 0..self.ticks {
            let state = self.plant.sample();
            let reference = self.planner.slalom().sample(k, dt);
            let out = self.controller.compute(&state, &reference);
            let command = out.to_command(&state, &reference);
            let flags = self.plant.set_command(&command.u)?;
            let command = ActuatorCommand {
                saturation: command.saturation | flags,
                ..command
            };
            let row = Row::new(&state, &command);
            metrics.add(&row);
            observe(&StepView {
                state: &state,
                reference: &reference,
                command: &command,
                row: &row,
            });
            self.plant.step()?;
        }
        Ok(metrics.finish())
    }
}

/// Runs `scenario` in process and writes `trajectory.csv` rows to `out`.
pub fn run_to_csv<W: std::io::Write>(
    scenario: &Scenario,
    out: &mut W,
) -> Result<Metrics, SimError> {
    let mut sim = ClosedLoop::new(scenario)?;
    writeln!(out, "{}", crate::trajectory::CSV_HEADER)?;
    let mut io_error = None;
    let metrics = sim.run(|v| {
        if io_error.is_none() {
            if let Err(e) = v.row.write_csv(out) {
                io_error = Some(e);
            }
        }
    })?;
    match io_error {
        Some(e) => Err(e.into()),
        None => Ok(metrics),
    }
}
