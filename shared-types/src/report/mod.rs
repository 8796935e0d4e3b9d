//! The reports of a run, one serde type per file: `plant.json` ([`plant::Plant`]),
//! `controller.json` ([`controller::Controller`]), `planner.json` ([`planner::Planner`]),
//! `recorder.json` ([`recorder::Recorder`]), `bridge-<side>.json` ([`bridge::Bridge`]), the
//! run's `summary.json` ([`summary::Summary`]), which `quadsim summary` builds from the others,
//! and `quadsim sim`'s `summary.json` ([`sim::Sim`]).
//!
//! Every process report is its own fields with the [`Process`] fields beside them
//! ([`Report`], as `runtime::process::write_report` writes it). The writers fill these types;
//! the summary and the tests read them back. Parts that another crate computes (the plant's
//! deadline counts and metrics, the recorder's message counts, the histograms) are plain
//! structs here, filled by the writer: this crate depends on no other crate of the workspace.
//!
//! A non-finite `f64` is written as `null` (serde_json); the fields where one may occur read
//! `null` back as NaN ([`real`]) and are `number` or `null` in the JSON Schema.

pub mod bridge;
pub mod controller;
pub mod estimator;
pub mod planner;
pub mod plant;
pub mod recorder;
pub mod sim;
pub mod summary;

use schemars::JsonSchema;
use serde::{Deserialize, Deserializer, Serialize};

/// `summary.json`'s `schema_version`: raised when a key changes meaning or goes away.
pub const SCHEMA_VERSION: u32 = 1;

/// The fields every process report carries (`runtime::process::write_report` adds them).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Process {
    /// The process's role: `plant`, `controller`, `planner`, `recorder`, `bridge-<side>`.
    pub process: String,
    /// Resident set size at the end, bytes (VmRSS; null where /proc is not readable).
    pub rss_bytes: Option<u64>,
    /// Peak resident set size, bytes (VmHWM; null where /proc is not readable).
    pub peak_rss_bytes: Option<u64>,
    /// CPU time the process used in user mode, s (getrusage). Absent in reports written
    /// before every report carried its CPU time.
    #[serde(default)]
    pub cpu_user_s: Option<f64>,
    /// CPU time the process used in the kernel, s. Absent as `cpu_user_s`.
    #[serde(default)]
    pub cpu_system_s: Option<f64>,
}

impl Process {
    /// User + system CPU seconds (None when the report has no CPU time).
    pub fn cpu_s(&self) -> Option<f64> {
        Some(self.cpu_user_s? + self.cpu_system_s?)
    }
}

/// A process report as written to `<role>.json`: the [`Process`] fields and the process's
/// own fields `T`, side by side in one JSON object.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Report<T> {
    #[serde(flatten)]
    pub process: Process,
    #[serde(flatten)]
    pub fields: T,
}

/// One latency histogram's summary (`runtime::histogram::Latency::summary`), µs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Latency {
    /// Values recorded.
    pub count: u64,
    /// Percentiles 50, 90, 99, 99.9 and 99.99, µs.
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub p99_9_us: f64,
    pub p99_99_us: f64,
    /// Largest value, µs.
    pub max_us: f64,
    /// Mean, µs.
    pub mean_us: f64,
    /// Values beyond the histogram's range, recorded at its top.
    pub clamped: u64,
}

/// What a loop thread did over the steady part of its run (after the warm-up): every field is
/// null when the run ended in its warm-up (`runtime::steady::Steady::report` fills it).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Steady {
    /// Heap allocations (null also for the Python controller, which does not count them).
    pub steady_allocations: Option<u64>,
    /// Zero-copy loans: one per published sample (iceoryx2 0.10 allocates one small object
    /// per loan).
    pub steady_loans: Option<u64>,
    /// Ticks (the plant) or commands computed (the controller).
    pub steady_cycles: Option<u64>,
    /// Page faults.
    pub steady_page_faults: Option<PageFaults>,
}

/// Page faults over the steady part of a run (after the warm-up).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct PageFaults {
    /// Minor faults (a page mapped without I/O).
    pub minor: u64,
    /// Major faults (a page read from disk).
    pub major: u64,
}

/// Reads an `f64` written by serde_json, where `null` stands for a non-finite value (NaN).
pub fn real<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Reads the common fields and the fields `T` of a report from its JSON text.
pub fn from_json<T: serde::de::DeserializeOwned>(text: &str) -> serde_json::Result<Report<T>> {
    serde_json::from_str(text)
}
