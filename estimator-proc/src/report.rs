//! `estimator.json`: what the estimator's run did.

use crate::run_loop::Run;
use crate::stage::Stage;
use runtime::realtime::MemoryLock;
use runtime::steady::Steady;
use shared_types::report::estimator::{Estimator, Histograms, SourceState};

/// "end of run", "interrupted", "the plant is gone" or "failed".
pub fn outcome(run: &Run) -> &'static str {
    match &run.end {
        Ok(end) => end.as_str(),
        Err(_) => "failed",
    }
}

/// The fields of `estimator.json` (the common fields are added by `process::write_report`).
pub fn fields(stage: &Stage, run: &Run, mlock: MemoryLock) -> Estimator {
    Estimator {
        counts: *stage.counts(),
        fusions: *stage.node().fusions(),
        health: *stage.node().health(0),
        vehicles_with_a_source_lost: (0..stage.vehicles())
            .filter(|&i| {
                let h = stage.node().health(i);
                [h.imu, h.barometer, h.magnetometer, h.fix]
                    .iter()
                    .any(|s| s.state == SourceState::Lost)
            })
            .count() as u64,
        outcome: outcome(run).to_string(),
        failure: run.end.as_ref().err().map(|e| e.to_string()),
        steady: Steady::report(run.steady),
        memory_lock: format!("{mlock:?}"),
        histograms: Histograms {
            estimator_wake: run.wake.summary(),
            estimator_compute: run.compute.summary(),
        },
    }
}
