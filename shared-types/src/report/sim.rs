//! `quadsim sim`'s `summary.json`: the in-process run of a scenario (no IPC, no clock).

use super::estimator::{Estimation, Fusions};
use super::plant::{Fleet, Tracking};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// What an in-process run did (`quadsim sim`, the sim crate's loop).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Sim {
    /// Always `in-process`.
    pub mode: String,
    /// Ticks flown.
    pub ticks: u64,
    /// Wall time of the run (the loop, the trajectory and the log), s.
    pub wall_time_s: f64,
    /// Ticks per second of wall time.
    pub steps_per_second: f64,
    /// Fleet size N.
    pub vehicles: u32,
    /// Vehicle-steps (ticks x N) per second of wall time.
    pub vehicle_steps_per_second: f64,
    /// The first vehicle's tracking metrics.
    pub metrics: Tracking,
    /// The fleet's outcomes (null for one vehicle).
    pub fleet: Option<Fleet>,
    /// The first vehicle's estimate against the truth (absent without `[estimator]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimation: Option<Estimation>,
    /// What became of the sensors' readings (absent without `[estimator]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fusions: Option<Fusions>,
}
