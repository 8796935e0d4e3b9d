//! The quadsim wire contract.
//!
//! * [`wire`]: `#[repr(C)]`, `Copy`, fixed-size samples exchanged through iceoryx2 shared memory.
//! * [`services`]: service names, derived from a per-run prefix so that runs never collide.
//! * [`mixer`]: eq. (3) and its inverse, the meaning of a command's u.
//! * [`trajectory`]: a row of `trajectory.csv`, the run's plain-text file contract.
//! * [`sensors`]: what the vehicle's own sensors read at one tick (the plant's sensor models
//!   make them, the estimator fuses them).
//! * [`report`]: the processes' reports and the run's `summary.json`, one serde type each.
//! * [`config`]: the scenario file schema shared by all three processes (TOML, unknown keys rejected).
//!
//! Nothing heavy lives here: no maths library, no transport logic.

pub mod config;
pub mod mixer;
pub mod report;
pub mod sensors;
pub mod services;
pub mod trajectory;
pub mod wire;

pub use wire::*;
