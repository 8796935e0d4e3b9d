//! The quadrotor plant as a pure library (no IPC, no clock), and the in-process closed loop.
//!
//! * [`dynamics`]: the Newton-Euler model of eqs. (1)-(6) and the RK4 integrator.
//! * [`plant`]: actuators, zero-order hold, ground, non-finite detection.
//! * [`scenario`]: the paper's scenario in one thread, the reference for multi-process runs.

pub mod deadline;
pub mod dynamics;
pub mod failsafe;
pub mod metrics;
pub mod node;
pub mod outcomes;
pub mod plant;
pub mod separation;
pub mod wind;

pub use plant::{Plant, PlantError};
