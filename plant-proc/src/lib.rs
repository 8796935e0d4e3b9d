//! The quadrotor plant as a pure library (no IPC, no clock); the in-process closed loop is the
//! `sim` crate's.
//!
//! * [`dynamics`]: the Newton-Euler model of eqs. (1)-(6) and the RK4 integrator.
//! * [`plant`]: actuators, zero-order hold, ground, non-finite detection.
//! * [`sensors`]: what the vehicle's own sensors measure (IMU, barometer, magnetometer, position
//!   fix), from the true state.
//! * [`node`]: the plant node of a run (every vehicle's tick, its deadlines, its reports), on
//!   time given as an argument.

pub mod deadline;
pub mod dynamics;
pub mod failsafe;
pub mod metrics;
pub mod node;
pub mod outcomes;
pub mod plant;
pub mod sensors;
pub mod separation;
pub mod wind;

pub use plant::{Plant, PlantError};
