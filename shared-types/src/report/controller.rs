//! `controller.json`: what the controller's run did (controller-proc's `report.rs` fills it;
//! the Python controller runtime, python/quadsim/controller.py, writes the same file with a
//! few fields less, marked below, and a few more of its own, which are not read).

use super::{Latency, Steady};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The controller's own fields of `controller.json`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Controller {
    /// The controller's counters.
    #[serde(flatten)]
    pub counts: Counts,
    /// `end of run`, `interrupted`, `the plant is gone` or `failed`.
    pub outcome: String,
    /// Why the run failed (null unless `outcome` is `failed`).
    pub failure: Option<String>,
    /// What the loop thread did over the steady part of the run.
    #[serde(flatten)]
    pub steady: Steady,
    /// The memory lock in force: `Off`, `All` or `OnFault`.
    pub memory_lock: String,
    /// Threads that computed the fleet's commands.
    pub threads: usize,
    /// What it flew on: `truth` (the plant's states) or `estimate` (the estimator's).
    #[serde(default)]
    pub input: Option<String>,
    /// Resident set size when the steady part started, bytes.
    pub rss_steady_start_bytes: Option<u64>,
    /// The controller's heap (absent from the Python controller's report).
    #[serde(default)]
    pub heap: Option<Heap>,
    /// The controller's latency histograms.
    pub histograms: Histograms,
}

/// The controller's counters (`controller::node::Counts`). A state or command sample
/// carries the whole fleet.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Counts {
    /// State samples received.
    pub states_received: u64,
    /// Gaps in the states' sequence numbers.
    pub state_gaps: u64,
    /// States skipped for a newer one.
    pub states_skipped: u64,
    /// State samples refused whole (not this fleet's layout).
    pub states_rejected: u64,
    /// Vehicle entries of answered samples that were not finite (answered with NaN).
    pub vehicle_states_rejected: u64,
    pub commands_computed: u64,
    pub commands_sent: u64,
    /// Commands not sent, or poisoned, by fault injection.
    pub fault_dropped_commands: u64,
    pub fault_poisoned_commands: u64,
    /// States answered on a held reference (none here for the state's own tick).
    pub held_references: u64,
    /// Reference samples the controller's reference store refused.
    pub rejected_references: u64,
    /// Vehicle commands with a saturation flag.
    pub saturated_commands: u64,
    /// Vehicle commands with a Lyapunov health flag (`shared_types::health`); absent from the
    /// Python controller's report, which has no health monitor.
    #[serde(default)]
    pub health_flagged_commands: Option<u64>,
    /// The same per subsystem (z, x, y, psi); absent as `health_flagged_commands`.
    #[serde(default)]
    pub health_flags: Option<[u64; 4]>,
    /// Tick of the first health flag (any vehicle), if any; absent as
    /// `health_flagged_commands`.
    #[serde(default)]
    pub first_health_flag_tick: Option<u64>,
}

/// The controller's heap, bytes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Heap {
    /// Bytes locked by the memory lock's pre-faulting (null: no lock).
    pub locked_bytes: Option<u64>,
    /// Live heap when the steady part started (null: it never did).
    pub live_steady_start_bytes: Option<i64>,
    /// Live heap at the end (0 unless the binary counts its allocations).
    pub live_bytes: i64,
    /// malloc's arena when the steady part started (null: it never did), and at the end.
    pub arena_steady_start_bytes: Option<u64>,
    pub arena_bytes: u64,
    /// Free bytes inside the arena at the end.
    pub free_in_arena_bytes: u64,
}

/// The controller's latency histograms.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Histograms {
    /// State published to the controller's wake-up.
    pub controller_wake: Latency,
    /// The controller's compute and publish.
    pub controller_compute: Latency,
}
