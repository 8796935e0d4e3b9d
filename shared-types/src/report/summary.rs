//! `summary.json`: a run's reports merged (`quadsim summary` builds it from the reports
//! that exist), what the logs lost, and the run's figures in one place. Its JSON Schema is
//! `flightlog/schemas/quadsim/Summary.json`, generated from these types.
//!
//! A figure of a process that wrote no report is null.

use super::plant::{Fleet, Tracking};
use super::recorder::Live;
use super::{Latency, PageFaults};
use schemars::transform::RecursiveTransform;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A quadsim run's summary, `summary.json`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(
    title = "quadsim.Summary",
    extend("$comment" = "quadsim run summary, summary.json in the run's folder (quadsim summary, quadsim run). Generated from shared_types::report::summary::Summary; quadsim's unit test the_committed_schema_is_the_summarys checks this file against it (QUADSIM_BLESS=1 writes it).")
)]
pub struct Summary {
    /// Version of this layout ([`super::SCHEMA_VERSION`]).
    pub schema_version: u32,
    /// The run's output folder.
    pub run: String,
    /// `lockstep` or `real-time` (the plant's report).
    pub mode: Option<String>,
    /// Each process that wrote a report or whose end the launcher told, by name (`plant`,
    /// `controller`, `planner`, `recorder`).
    pub processes: BTreeMap<String, ProcessEnd>,
    /// What the logs lost.
    pub log_loss: LogLoss,
    /// The live view (the recorder's report; null: none was served).
    pub live: Option<Live>,
    /// How each process's report says it ended.
    pub outcome: Outcomes,
    /// Ticks flown (the plant's `ticks`).
    pub cycles: Option<u64>,
    /// The plant loop's wall time, s.
    pub wall_time_s: Option<f64>,
    /// Ticks per wall second.
    pub steps_per_second: Option<f64>,
    /// Deadlines missed, by cause (the plant's deadline book).
    pub misses: Misses,
    /// Steal time per CPU over the run, ms (the plant's `steal_ms`).
    pub steal_ms: Option<BTreeMap<String, u64>>,
    /// The fleet log's decimation (the recorder's report).
    pub fleet_log: FleetLog,
    /// The plant's late policy, `slip` or `catch-up`.
    pub late_policy: Option<String>,
    /// Host stalls that moved the plant's schedule, and by how much in all, ms.
    pub slips: Option<u64>,
    pub slipped_ms: Option<f64>,
    /// Gaps in the states' sequence numbers the controller saw, and states it skipped.
    pub state_gaps: Option<u64>,
    pub states_skipped: Option<u64>,
    /// Command samples the controller sent.
    pub commands_sent: Option<u64>,
    /// Reference samples the planner published.
    pub references_published: Option<u64>,
    /// Ticks the controller flew on a held reference.
    pub held_references: Option<u64>,
    /// The controller's Lyapunov health monitor.
    pub health: Health,
    /// Every hop's latency histogram, µs.
    pub histograms_us: Hops,
    /// Fleet size N.
    pub vehicles: Option<u32>,
    /// The fleet's part of the plant's report (null for one vehicle).
    pub fleet: Option<Fleet>,
    /// CPU time (user + system) of each process, s.
    pub cpu_s: PerProcess<f64>,
    /// Heap allocations over the steady part of the run, and the cycles it lasted.
    pub allocations: Allocations,
    /// Page faults over the steady part of the run.
    pub page_faults: Faults,
    /// Resident set size of each process at its end, bytes.
    pub rss_bytes: PerProcess<u64>,
    /// Peak resident set size of each process, bytes.
    pub peak_rss_bytes: PerProcess<u64>,
    /// Vehicle 0's tracking metrics (the plant's `metrics`).
    pub tracking: Option<Tracking>,
    /// The estimator between the plant and the controller (null: none ran).
    pub estimator: Option<EstimatorRun>,
}

/// What the estimator process did (its report, `estimator.json`).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct EstimatorRun {
    /// The controller flew on its estimate (the controller's report; null: not told).
    pub controller_input: Option<String>,
    /// The process's counters.
    pub counts: super::estimator::Counts,
    /// What became of the sensors' readings.
    pub fusions: super::estimator::Fusions,
    /// Vehicle 0's sensors as its estimator judged them at the end.
    pub health: super::estimator::SensorHealth,
    /// Vehicles with a source lost at the end.
    pub vehicles_with_a_source_lost: u64,
}

/// How a process ended.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct ProcessEnd {
    /// It wrote its report.
    pub report: bool,
    /// The `outcome` of its report (null: no report).
    pub outcome: Option<String>,
    /// How the launcher saw it end, e.g. `exit 0`, `killed by signal 9` (null: not told).
    pub ended: Option<String>,
}

/// What the logs lost. `total` is 0 when the logs are whole.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct LogLoss {
    /// Everything lost: trajectory rows dropped, torn and missing, flight log samples
    /// missing, and 1 for a flight log whose loss nobody counted.
    pub total: u64,
    /// The trajectory file, `trajectory.csv` or `trajectory.parquet` (null: none).
    pub trajectory_file: Option<String>,
    /// Trajectory rows the plant dropped (real time, a full ring).
    pub csv_rows_dropped: u64,
    /// A torn last CSV row (a kill inside a write), cut off: 0 or 1.
    pub csv_torn_rows_removed: u64,
    /// Complete rows in the trajectory file (null: none).
    pub csv_rows: Option<u64>,
    /// Rows the plant wrote that the file does not hold (a Parquet file without footer).
    pub trajectory_rows_missing: u64,
    /// Samples missing from flight.mcap, by topic.
    pub mcap_missing: McapMissing,
    /// Gaps in the flight log's sequence numbers (null: no recorder report).
    pub mcap_gaps: Option<u64>,
    /// A flight log exists but the recorder wrote no report: its loss is uncounted.
    pub mcap_uncounted: bool,
    /// `--allow-log-loss`: a loss is shown but exits 0.
    pub allowed: bool,
}

/// Samples missing from the flight log, by topic.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct McapMissing {
    /// States missing, less those the plant did not publish on purpose (fault injection).
    pub states: u64,
    /// Commands: the larger of the gaps in their numbers and the on-time cycles whose
    /// command is not in the log.
    pub commands: u64,
    pub references: u64,
    /// Cycle reports.
    pub cycles: u64,
}

impl McapMissing {
    /// Over every topic.
    pub fn total(&self) -> u64 {
        self.states + self.commands + self.references + self.cycles
    }
}

/// The `outcome` of each report (null: no report).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Outcomes {
    pub plant: Option<String>,
    pub controller: Option<String>,
    pub planner: Option<String>,
    pub estimator: Option<String>,
}

/// Deadlines missed, by cause (null: no plant report).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Misses {
    /// Every cause.
    pub total: Option<u64>,
    /// The plant's clock owner woke late.
    pub host_stall: Option<u64>,
    /// The controller took the on-time state late.
    pub controller_late_wake: Option<u64>,
    /// The controller was off the CPU during its compute.
    pub controller_descheduled: Option<u64>,
    /// The command arrived late over the link between the hosts.
    pub link: Option<u64>,
    /// Our own loop was late.
    #[serde(rename = "loop")]
    pub loop_: Option<u64>,
    /// The estimator took the sensor sample late.
    pub estimator_late_wake: Option<u64>,
    /// The estimator woke on time but was off the CPU during its compute.
    pub estimator_descheduled: Option<u64>,
    /// The estimator's own code was late.
    pub estimator_loop: Option<u64>,
    /// Never answered in time to be told apart.
    pub unanswered: Option<u64>,
    /// The controller's node was dead or gone.
    pub controller_absent: Option<u64>,
    /// Commands that arrived after their deadline (already counted as misses).
    pub late_commands: Option<u64>,
    /// Commands the plant refused.
    pub rejected_commands: Option<u64>,
}

/// The fleet log's decimation.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct FleetLog {
    /// A fleet's ticks are logged every this many (null: no recorder report).
    pub every: Option<u64>,
    /// Fleet samples received but not logged by design (null: none, or no recorder report).
    pub decimated: Option<u64>,
}

/// The controller's Lyapunov health monitor (null: no report, or a controller without one).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Health {
    /// Vehicle commands flagged.
    pub flagged_commands: Option<u64>,
    /// The same per subsystem (z, x, y, psi).
    pub by_subsystem: Option<[u64; 4]>,
    /// The tick of the first flag.
    pub first_flag_tick: Option<u64>,
}

/// Every hop's latency histogram, µs (null: the process wrote no report).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Hops {
    /// Lateness of the plant's wake-up at each deadline.
    pub plant_wake_jitter: Option<Latency>,
    /// State published to the controller's wake-up.
    pub state_to_controller_wake: Option<Latency>,
    /// The controller's compute and publish.
    pub controller_compute: Option<Latency>,
    /// Sensor sample published to the estimator's wake-up.
    pub sensors_to_estimator_wake: Option<Latency>,
    /// The estimator's compute and publish.
    pub estimator_compute: Option<Latency>,
    /// State published to its command received by the plant.
    pub round_trip: Option<Latency>,
    /// Time left to the deadline when the command came.
    pub deadline_slack: Option<Latency>,
    /// The plant's compute per tick.
    pub plant_compute: Option<Latency>,
}

/// One figure of each process (null: no report, or the report has none).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(rename = "PerProcess_{T}")]
pub struct PerProcess<T> {
    pub plant: Option<T>,
    pub controller: Option<T>,
    pub planner: Option<T>,
    pub recorder: Option<T>,
    pub estimator: Option<T>,
}

/// Heap allocations over the steady part of the run and the cycles it lasted (null: no
/// report, or the run ended in its warm-up).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Allocations {
    pub plant_steady: Option<u64>,
    pub plant_cycles: Option<u64>,
    pub controller_steady: Option<u64>,
    pub controller_cycles: Option<u64>,
    pub estimator_steady: Option<u64>,
    pub estimator_cycles: Option<u64>,
}

/// Page faults over the steady part of the run.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Faults {
    /// The plant's memory lock: `Off`, `All` or `OnFault`.
    pub memory_lock: Option<String>,
    pub plant_steady: Option<PageFaults>,
    pub controller_steady: Option<PageFaults>,
}

impl Summary {
    /// The JSON Schema of `summary.json` (draft 2020-12), as committed at
    /// `flightlog/schemas/quadsim/Summary.json`: every field of every object is required (a
    /// figure without a value is null) and no other field is allowed.
    pub fn schema() -> serde_json::Value {
        let schema = schemars::generate::SchemaSettings::draft2020_12()
            .with_transform(RecursiveTransform(closed as fn(&mut schemars::Schema)))
            .into_generator()
            .into_root_schema_for::<Summary>();
        serde_json::to_value(schema).unwrap_or_default()
    }
}

/// Makes every property of an object schema required and forbids others (a map, whose
/// schema has no `properties`, keeps its `additionalProperties`).
fn closed(schema: &mut schemars::Schema) {
    let Some(object) = schema.as_object_mut() else {
        return;
    };
    let Some(names) = object
        .get("properties")
        .and_then(|p| p.as_object())
        .map(|p| {
            p.keys()
                .cloned()
                .map(serde_json::Value::from)
                .collect::<Vec<_>>()
        })
    else {
        return;
    };
    object.insert("required".into(), names.into());
    object.entry("additionalProperties").or_insert(false.into());
}
