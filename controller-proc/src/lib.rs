//! The paper's backstepping controller as a pure library: no IPC, no clock, no allocation per step.
//!
//! * [`ControlLaw`]: state + reference -> command, so another law can be added later without
//!   touching the plant or the transport.
//! * [`Backstepping`]: eqs. (11)-(42) with Table 2 gains, errata corrected.
//! * [`model`]: the design model (8).
//! * [`allocation`]: thrust-priority rotor allocation (`controller.allocation`).
//! * [`from_scenario`]: the controller of a scenario, with the rotor limits its allocation needs.

pub mod allocation;
pub mod backstepping;
pub mod jet;
pub mod lyapunov;
pub mod model;
pub mod monitor;
pub mod node;

pub use allocation::{Allocator, RotorLimits};
pub use backstepping::{rotor_relative_speed, Backstepping, ControllerError, Errors};

use shared_types::config::Scenario;
use shared_types::{ActuatorCommand, Header, ReferenceSample, VehicleState};

/// The controller of `scenario`: [`Backstepping::with_limits`] with the rotor force box of the
/// vehicle's actuators (`plant.rotor_force_min/max`, `plant.rotor_speed_max`; see
/// [`shared_types::config::PlantConfig::rotor_force_range`]). With every new setting at its
/// default this is exactly `Backstepping::new(&vehicle, &controller, dt)`.
pub fn from_scenario(scenario: &Scenario) -> Result<Backstepping, ControllerError> {
    let (lo, hi) = scenario.plant.rotor_force_range(&scenario.vehicle);
    let limits = (lo.is_finite() && hi.is_finite() && lo < hi).then_some(RotorLimits {
        force_min: lo,
        force_max: hi,
    });
    Backstepping::with_limits(
        &scenario.vehicle,
        &scenario.controller,
        scenario.plant.dt,
        limits,
    )
}

/// The controller node of `scenario`'s fleet: one [`from_scenario`] law per vehicle, each with
/// its own scenario (the fleet's sweep applied) and its reference offset of the layout.
pub fn fleet_from_scenario(
    scenario: &Scenario,
) -> Result<node::ControllerNode<Backstepping>, ControllerError> {
    let laws = scenario
        .vehicle_specs()?
        .iter()
        .map(|v| Ok((from_scenario(&v.scenario)?, v.offset)))
        .collect::<Result<Vec<_>, ControllerError>>()?;
    Ok(node::ControllerNode::fleet(laws, scenario))
}

/// What a control law produces each step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControlOutput {
    /// (u1, u2, u3, u4) of eq. (3).
    pub u: [f64; 4],
    /// Bit set of [`shared_types::saturation`] flags.
    pub saturation: u32,
    /// Lyapunov values (V_z, V_x, V_y, V_psi).
    pub lyapunov: [f64; 4],
    /// Bit set of [`shared_types::health`] flags (the law's health monitor; 0 without one).
    pub health: u32,
    /// The health monitor's ratios per subsystem ([`monitor::Verdict::ratio`]).
    pub lyapunov_ratio: [f64; 4],
}

impl ControlOutput {
    /// The wire command answering `state`, computed for `reference`.
    pub fn to_command(&self, state: &VehicleState, reference: &ReferenceSample) -> ActuatorCommand {
        ActuatorCommand {
            header: Header::new(state.header.seq, state.header.sim_time_ns),
            state_seq: state.header.seq,
            state_received_ns: 0,
            compute_cpu_ns: 0,
            u: self.u,
            saturation: self.saturation,
            health: self.health,
            lyapunov: self.lyapunov,
            reference: [
                reference.position[0],
                reference.position[1],
                reference.position[2],
                reference.psi[0],
            ],
            lyapunov_ratio: self.lyapunov_ratio,
        }
    }
}

/// A control law: state + reference -> command.
pub trait ControlLaw: Send {
    fn compute(&mut self, state: &VehicleState, reference: &ReferenceSample) -> ControlOutput;
    /// Forgets any memory (e.g. when control is handed back after a failsafe).
    fn reset(&mut self);
}
