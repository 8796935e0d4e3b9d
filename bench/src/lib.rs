//! Shared set-up for the quadsim criterion benchmarks (`benches/core.rs`).
//!
//! Every benchmark times its kernel on inputs taken from the paper's scenario in flight, not on
//! a vehicle resting on the ground: [`mid_flight`] runs the in-process closed loop
//! ([`sim::ClosedLoop`]) for a few seconds and hands back its parts together with the
//! state and reference of the next tick. [`closed_loop_tick`] is one tick of that loop, in the
//! same order and with the same arithmetic as [`ClosedLoop::run`].
//!
//! [`pingpong`] holds the protocol of the cross-process benchmarks (`benches/ipc.rs`) and of their
//! far end, the `bench-peer` binary.

pub mod pingpong;

use controller::Backstepping;
use planner::Planner;
use plant::Plant;
use shared_types::config::Scenario;
use shared_types::{ActuatorCommand, ReferenceSample, VehicleState};
use sim::{ClosedLoop, SimError};

/// Simulated time the benchmarks fly before they take their inputs, s: well past the climb to
/// z_ref = 1 m and the first transient, inside the slalom of eq. (45).
pub const MID_FLIGHT_SECONDS: f64 = 5.0;

/// One tick of the in-process closed loop ([`ClosedLoop::tick`]: the nodes of the three
/// processes, in their order). Returns u_k.
///
/// # Errors
///
/// The plant's errors (non-finite command or state); the plant then keeps its state.
#[inline]
pub fn closed_loop_tick(sim: &mut ClosedLoop) -> Result<ActuatorCommand, SimError> {
    Ok(sim.tick()?.command)
}

/// Builds the closed loop of `scenario` ([`ClosedLoop::new`]) and flies it for `seconds` of
/// simulated time (round(seconds / dt) ticks of [`closed_loop_tick`]).
///
/// # Errors
///
/// Building the loop (invalid scenario, scene or clearance), or a plant error in flight.
pub fn mid_flight_loop(scenario: &Scenario, seconds: f64) -> Result<ClosedLoop, SimError> {
    let mut sim = ClosedLoop::new(scenario)?;
    let ticks = (seconds / scenario.plant.dt).round().max(0.0) as u64;
    for _ in 0..ticks {
        closed_loop_tick(&mut sim)?;
    }
    Ok(sim)
}

/// The paper's scenario ([`Scenario::paper`]) flown for `seconds` (see [`mid_flight_loop`]).
///
/// Returns the plant (at tick k = round(seconds / dt), holding u_{k-1}), the controller (with the
/// memory of k ticks, which matters in finite-difference mode), the planner, and the inputs of
/// the next genuine tick: the state x_k = `plant.sample()` and the reference r_k =
/// `planner.sample(k, dt)`. Calling `controller.compute(&state, &reference)` is therefore the
/// call the closed loop would make next.
///
/// # Panics
///
/// If the paper's scenario cannot be built or fails in flight (a bug elsewhere in the workspace).
pub fn mid_flight(seconds: f64) -> (Plant, Backstepping, Planner, VehicleState, ReferenceSample) {
    mid_flight_in(&Scenario::paper(), seconds)
        .unwrap_or_else(|e| panic!("the paper's scenario failed after {seconds} s: {e}"))
}

/// As [`mid_flight`], for any scenario (e.g. the paper's with another derivative mode).
///
/// # Errors
///
/// As [`mid_flight_loop`].
pub fn mid_flight_in(
    scenario: &Scenario,
    seconds: f64,
) -> Result<(Plant, Backstepping, Planner, VehicleState, ReferenceSample), SimError> {
    let sim = mid_flight_loop(scenario, seconds)?;
    let (plant, controller, planner) = sim.into_parts();
    let planner = planner.into_planner();
    let state = plant.sample();
    let reference = planner.sample(plant.tick(), plant.dt());
    Ok((plant, controller, planner, state, reference))
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::config::DerivativeMode;

    /// [`closed_loop_tick`] is the loop of [`ClosedLoop::run`], bit for bit.
    #[test]
    fn tick_matches_the_reference_loop() {
        let mut scenario = Scenario::paper();
        scenario.run.duration = 1.0;
        let mut reference_run = ClosedLoop::new(&scenario).unwrap();
        let mut last_u = [0.0; 4];
        reference_run.run(|v| last_u = v.command.u).unwrap();
        let mine = mid_flight_loop(&Scenario::paper(), 1.0).unwrap();
        assert_eq!(mine.plant().tick(), reference_run.plant().tick());
        assert_eq!(mine.plant().state(), reference_run.plant().state());
        assert_eq!(*mine.plant().command(), last_u);
    }

    /// After 5 s the vehicle is airborne near z_ref = 1 m and following the slalom.
    #[test]
    fn mid_flight_is_in_flight() {
        for mode in [DerivativeMode::Analytic, DerivativeMode::FiniteDifference] {
            let mut scenario = Scenario::paper();
            scenario.controller.derivative = mode;
            let (plant, _, _, state, reference) =
                mid_flight_in(&scenario, MID_FLIGHT_SECONDS).unwrap();
            assert_eq!(plant.tick(), 5000);
            assert_eq!(state.header.seq, 5000);
            assert_eq!(reference.header.seq, 5000);
            assert!((state.position[2] - 1.0).abs() < 0.1, "{mode:?}: {state:?}");
            assert!(state.position[0] > 1.0, "{mode:?}: {state:?}");
            assert!(reference.velocity[1].abs() > 0.1, "{reference:?}");
        }
    }
}
