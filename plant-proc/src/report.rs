//! `plant.json`: what the plant's run did, for `quadsim summary` and the tests.

use crate::run_loop::Run;
use plant::metrics::Metrics;
use plant::node::{LatePolicy, PlantNode};
use runtime::alloc::live_heap_bytes;
use runtime::realtime::{self, MemoryLock};
use runtime::steady::Steady;
use shared_types::report::plant::{
    Failsafe, FailsafePolicy, Fleet, Heap, Histograms, Plant, Transition,
};
use shared_types::trajectory::TrajectoryFormat;
use std::collections::BTreeMap;

/// What the CSV writer thread counted.
pub struct TrajectoryRows {
    pub dropped: u64,
    pub waits: u64,
}

/// Everything the report is made of.
pub struct Inputs<'a> {
    pub node: &'a PlantNode,
    pub run: &'a Run,
    pub rows: u64,
    pub csv: TrajectoryRows,
    /// The trajectory file's format (None: no trajectory was written).
    pub trajectory: Option<TrajectoryFormat>,
    /// Vehicle 0's metrics.
    pub metrics: Metrics,
    /// The fleet's part of the report (None for one vehicle).
    pub fleet: Option<Fleet>,
    pub steal_start: Option<Vec<(String, u64)>>,
    pub warnings: Vec<String>,
    pub cli_late_policy: LatePolicy,
    pub stall_threshold_us: u64,
    pub mlock: MemoryLock,
    /// Threads that computed the fleet's ticks (the loop's, and a helper's).
    pub threads: usize,
}

/// "completed", "interrupted" or "failed".
pub fn outcome(run: &Run) -> &'static str {
    match (&run.failure, run.interrupted) {
        (Some(_), _) => "failed",
        (None, true) => "interrupted",
        (None, false) => "completed",
    }
}

/// The fields of `plant.json` (the common fields are added by `process::write_report`).
pub fn fields(i: &Inputs<'_>) -> Plant {
    let node = i.node;
    let run = i.run;
    let counts = *node.counts();
    let k = node.tick();
    let (slips, slipped_ns) = node.slips();
    let supervisor = node.supervisor(0);
    let failsafe = node.failsafe_counts();
    let steady = run.steady;
    let h = &run.histograms;
    Plant {
        outcome: outcome(run).to_string(),
        failure: run.failure.as_ref().map(|f| f.to_string()),
        mode: if node.settings().lockstep {
            "lockstep"
        } else {
            "real-time"
        }
        .to_string(),
        ticks_planned: node.ticks(),
        ticks: k,
        rows_written: i.rows,
        trajectory: i.trajectory.is_some(),
        trajectory_file: i.trajectory.map(|t| t.file_name().to_string()),
        records_dropped: i.csv.dropped,
        csv_writer_waits: i.csv.waits,
        fault_dropped_states: node.fault_dropped_states(),
        wall_time_s: run.wall_s,
        steps_per_second: k as f64 / run.wall_s,
        stall_threshold_us: i.stall_threshold_us,
        late_policy: match i.cli_late_policy {
            LatePolicy::Slip => "slip",
            LatePolicy::CatchUp => "catch-up",
        }
        .to_string(),
        slips,
        slipped_ms: slipped_ns as f64 * 1e-6,
        deadlines: counts,
        steal_ms: steal_since(i.steal_start.as_deref()),
        misses: counts.misses(),
        steady: Steady::report(steady),
        memory_lock: format!("{:?}", i.mlock),
        heap: Heap {
            live_steady_start_bytes: steady.map(|s| s.heap_live_start),
            live_bytes: live_heap_bytes(),
        },
        vehicles: node.vehicles(),
        threads: i.threads,
        max_touchdown_speed: node.max_touchdown_speed(),
        failsafe: Failsafe {
            trips: failsafe.trips,
            hand_backs: failsafe.hand_backs,
            cycles: failsafe.cycles,
            in_failsafe_at_end: supervisor.in_failsafe(),
            vehicles_tripped: failsafe.vehicles_tripped,
            vehicles_in_failsafe_at_end: failsafe.in_failsafe_at_end,
            transitions: node
                .transitions()
                .iter()
                .map(|t| Transition {
                    vehicle: t.vehicle,
                    tick: t.tick,
                    last_timely_tick: t.last_timely_tick,
                    entered: t.entered,
                })
                .collect(),
            policy: FailsafePolicy {
                trip_after: node.settings().failsafe.trip_after,
                hand_back_after: node.settings().failsafe.hand_back_after,
            },
        },
        rt_warnings: i.warnings.clone(),
        metrics: i.metrics.report(),
        fleet: i.fleet.clone(),
        histograms: Histograms {
            plant_wake_jitter: h.wake.summary(),
            round_trip: h.round_trip.summary(),
            deadline_slack: h.slack.summary(),
            plant_compute: h.compute.summary(),
        },
    }
}

/// Steal time per CPU since `start`, ms.
fn steal_since(start: Option<&[(String, u64)]>) -> Option<BTreeMap<String, u64>> {
    realtime::steal_ms().map(|end| {
        end.iter()
            .map(|(cpu, ms)| {
                let before = start
                    .and_then(|s| s.iter().find(|(c, _)| c == cpu).map(|(_, m)| *m))
                    .unwrap_or(0);
                (cpu.clone(), ms.saturating_sub(before))
            })
            .collect()
    })
}

/// The closing line on stderr.
pub fn line(node: &PlantNode, run: &Run) -> String {
    let c = node.counts();
    format!(
        "{}: {} ticks in {:.2} s, misses {} (host stall {}, controller woke late {}, descheduled {}, link {}, loop {}, estimator woke late {}, estimator descheduled {}, estimator loop {}, unanswered {}, controller absent {}), {} late commands",
        outcome(run),
        node.tick(),
        run.wall_s,
        c.misses(),
        c.host_stalls,
        c.controller_late_wakes,
        c.controller_descheduled,
        c.link_misses,
        c.loop_misses,
        c.estimator_late_wakes,
        c.estimator_descheduled,
        c.estimator_loop_misses,
        c.unanswered,
        c.controller_absent,
        c.late_commands
    )
}
