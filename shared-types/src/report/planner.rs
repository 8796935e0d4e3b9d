//! `planner.json`: what the planner's run did (planner-proc's `report.rs` fills it).

use super::real;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The planner's own fields of `planner.json`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Planner {
    /// `end of run`, `interrupted` or `the plant is gone`.
    pub outcome: String,
    /// Reference samples published.
    pub published: u64,
    /// The tick of the next sample it would publish.
    pub next_tick: u64,
    /// Requests (horizons) the controller sent.
    pub requests: u64,
    /// The slalom's frequency f_ref, cycles/m.
    pub f_ref: f64,
    /// The path's closest clearance of a tree, m (infinite, written null, without trees).
    #[serde(deserialize_with = "real")]
    #[schemars(with = "Option<f64>")]
    pub min_clearance_m: f64,
}
