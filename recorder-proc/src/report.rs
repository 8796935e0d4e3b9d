//! `recorder.json`: what the recorder's run did; and the run info at the head of every file
//! of the log.

use crate::run_loop::Segments;
use recorder::live::LiveReport;
use recorder::pairing::Pairing;
use shared_types::report::recorder::{Heap, Recorder, RunInfo};
use shared_types::CONTRACT_VERSION;

/// The run info of the log's first file (the others differ by their `segment`).
pub fn run_info(
    prefix: &str,
    scenario: &shared_types::config::Scenario,
    segment_seconds: f64,
    fleet_log_every: u64,
) -> RunInfo {
    RunInfo {
        mode: "recorded".to_string(),
        prefix: prefix.to_string(),
        scenario: scenario.clone(),
        contract_version: CONTRACT_VERSION,
        segment: 0,
        segment_seconds,
        fleet_log_every,
    }
}

/// The fields of `recorder.json` (the common fields are added by `process::write_report`):
/// how the loop ended (`outcome`, its `pairing` of commands and cycles, the simulated time of
/// the last state), the log's `segments`, its finished `counts`, the `live` view's.
pub fn fields(
    outcome: &str,
    pairing: &Pairing,
    last_sim_time_ns: u64,
    segments: &Segments<'_>,
    counts: flightlog::Counts,
    live: Option<LiveReport>,
) -> Recorder {
    Recorder {
        outcome: outcome.to_string(),
        file: segments.path.display().to_string(),
        segments: segments.files.clone(),
        longest_segment_roll_ms: segments.longest_roll_ns as f64 * 1e-6,
        segment_seconds: segments.seconds,
        fleet_log_every: segments.run_info.fleet_log_every,
        messages: counts,
        // On-time cycles whose applied command is not in the log (recorder::pairing).
        unlogged_commands: pairing.unlogged_commands(),
        last_sim_time_s: last_sim_time_ns as f64 * 1e-9,
        live,
        heap: Heap {
            live_at_rolls_bytes: segments.live_heap_at_rolls.clone(),
            live_bytes: runtime::alloc::live_heap_bytes(),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The run info is key for key what the recorder logged before its type existed.
    #[test]
    fn the_run_info_is_what_the_recorder_logged_before() {
        let scenario = shared_types::config::Scenario::default();
        let typed = serde_json::to_value(run_info("qs-1", &scenario, 600.0, 3)).unwrap();
        let before = serde_json::json!({
            "mode": "recorded",
            "prefix": "qs-1",
            "scenario": serde_json::to_value(&scenario).unwrap(),
            "contract_version": CONTRACT_VERSION,
            "segment": 0,
            "segment_seconds": 600.0,
            "fleet_log_every": 3,
        });
        assert_eq!(typed, before);
    }
}
