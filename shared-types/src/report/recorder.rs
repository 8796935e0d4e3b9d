//! `recorder.json`: what the flight recorder's run did (recorder-proc's `report.rs` fills
//! it), and the run info it logs at the start of every file of the log.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The recorder's own fields of `recorder.json`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Recorder {
    /// `end of run`, `interrupted` or `no samples (the plant is gone)`.
    pub outcome: String,
    /// The log's first file (`flight.mcap`).
    pub file: String,
    /// Every file of the log, in order.
    pub segments: Vec<String>,
    /// The longest roll-over from one segment to the next, ms of the recorder's loop.
    pub longest_segment_roll_ms: f64,
    /// Length of one segment, s of simulated time (0: one file).
    pub segment_seconds: f64,
    /// A fleet's states, commands and cycle reports are logged every this many ticks.
    pub fleet_log_every: u64,
    /// Messages logged, and lost, per topic.
    pub messages: Messages,
    /// On-time cycles whose applied command is not in the log.
    pub unlogged_commands: u64,
    /// Simulated time of the last state logged, s.
    pub last_sim_time_s: f64,
    /// The live view (null: none was served).
    pub live: Option<Live>,
    /// The recorder's heap.
    pub heap: Heap,
}

/// Message counts per topic (`flightlog::Counts`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Messages {
    pub states: u64,
    pub references: u64,
    pub commands: u64,
    pub tracking_errors: u64,
    pub cycles: u64,
    pub gaps: u64,
    /// Health messages: vehicle commands the Lyapunov monitor flagged.
    pub health: u64,
    /// Samples lost, summed over the gaps.
    pub missing: u64,
    /// `missing` by topic: states, commands, references, cycle reports.
    pub missing_states: u64,
    pub missing_commands: u64,
    pub missing_references: u64,
    pub missing_cycles: u64,
    /// Samples not logged because they held a non-finite number.
    pub rejected: u64,
    /// Vehicle entries written in the fleet messages, by topic. Not written when zero (a
    /// one-vehicle run's counts read as before), so absent means 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub state_entries: u64,
    #[serde(default, skip_serializing_if = "is_zero")]
    pub command_entries: u64,
    #[serde(default, skip_serializing_if = "is_zero")]
    pub cycle_entries: u64,
    /// Fleet samples received but not written by design (`fleet_log_every`): neither lost
    /// nor in the file. Not written when zero, so absent means 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub decimated: u64,
    /// The estimation topics (a run with `[sensors]` and `[estimator]`; a fleet's: vehicle
    /// 0's): sensor samples, and the readings they held by kind; estimates; estimator
    /// statuses, and those written with their error against the true state. Not written when
    /// zero (a run without them reads as before), so absent means 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub sensors: u64,
    #[serde(default, skip_serializing_if = "is_zero")]
    pub imu_readings: u64,
    #[serde(default, skip_serializing_if = "is_zero")]
    pub barometer_readings: u64,
    #[serde(default, skip_serializing_if = "is_zero")]
    pub magnetometer_readings: u64,
    #[serde(default, skip_serializing_if = "is_zero")]
    pub fix_readings: u64,
    #[serde(default, skip_serializing_if = "is_zero")]
    pub estimates: u64,
    #[serde(default, skip_serializing_if = "is_zero")]
    pub estimate_statuses: u64,
    #[serde(default, skip_serializing_if = "is_zero")]
    pub estimation_errors: u64,
    /// `missing` of the estimation topics: sensor samples, estimates, estimator statuses. Not
    /// written when zero, so absent means 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub missing_sensors: u64,
    #[serde(default, skip_serializing_if = "is_zero")]
    pub missing_estimates: u64,
    #[serde(default, skip_serializing_if = "is_zero")]
    pub missing_estimate_statuses: u64,
}

fn is_zero(n: &u64) -> bool {
    *n == 0
}

/// The live view's part of the recorder's report.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Live {
    /// Where it was served, `ws://IP:PORT`.
    pub address: String,
    /// Every how many ticks the decimated topics are sent.
    pub every: u64,
    /// Clients that connected over the run.
    pub connections: u64,
    /// Messages dropped for the live view over all topics (never for the file).
    pub dropped: u64,
    /// Per topic.
    pub topics: BTreeMap<String, LiveTopic>,
}

/// One topic's counts of the live view.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct LiveTopic {
    /// Messages queued for the clients.
    pub queued: u64,
    /// Messages dropped because the live thread had not taken the previous ones.
    pub dropped: u64,
    /// How the topic reaches the live view.
    pub rate: LiveRate,
}

/// How a topic reaches the live view.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum LiveRate {
    /// Every `every`-th sample, by sequence number.
    Decimated,
    /// Every message.
    Every,
    /// Every message, and again to each client that subscribes later.
    Latched,
}

/// The recorder's heap, bytes (0s unless the binary counts its allocations).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Heap {
    /// Live heap at each roll-over to a new segment: flat means no leak.
    pub live_at_rolls_bytes: Vec<i64>,
    /// Live heap at the end.
    pub live_bytes: i64,
}

/// The run info logged once at the start of every file of a run's log (`/quadsim/run`,
/// schema `flightlog/schemas/quadsim/RunInfo.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    /// `recorded` (the recorder process) or `in-process` (`quadsim sim`).
    pub mode: String,
    /// The run's iceoryx2 service prefix.
    pub prefix: String,
    /// The resolved scenario.
    pub scenario: crate::config::Scenario,
    /// `shared_types::CONTRACT_VERSION` of the writer.
    pub contract_version: u32,
    /// Index of this file among the log's segments: 0 for flight.mcap, N for flight.NNN.mcap.
    pub segment: u64,
    /// Simulated seconds per segment (0: the log is one file).
    pub segment_seconds: f64,
    /// A fleet's state, command and cycle topics hold the ticks that are a multiple of this.
    pub fleet_log_every: u64,
}
