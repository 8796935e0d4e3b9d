//! `controller.json`: what the controller's run did.

use crate::run_loop::Run;
use controller::node::ControllerNode;
use controller::ControlLaw;
use runtime::alloc::{live_heap_bytes, malloc_arena};
use runtime::realtime::MemoryLock;
use shared_types::report::controller::{Controller, Counts, Heap, Histograms};
use shared_types::report::PageFaults;

/// "end of run", "interrupted", "the plant is gone" or "failed".
pub fn outcome(run: &Run) -> &'static str {
    match &run.end {
        Ok(end) => end.as_str(),
        Err(_) => "failed",
    }
}

/// The fields of `controller.json` (the common fields are added by `process::write_report`).
pub fn fields<L: ControlLaw>(
    node: &ControllerNode<L>,
    run: &Run,
    mlock: MemoryLock,
    threads: usize,
) -> Controller {
    let steady = run.steady;
    let arena_end = malloc_arena();
    let c = node.counts();
    Controller {
        counts: Counts {
            states_received: c.states_received,
            state_gaps: c.state_gaps,
            states_skipped: c.states_skipped,
            states_rejected: c.states_rejected,
            vehicle_states_rejected: c.vehicle_states_rejected,
            commands_computed: c.commands_computed,
            commands_sent: c.commands_sent,
            fault_dropped_commands: c.fault_dropped_commands,
            fault_poisoned_commands: c.fault_poisoned_commands,
            held_references: c.held_references,
            rejected_references: c.rejected_references,
            saturated_commands: c.saturated_commands,
            health_flagged_commands: Some(c.health_flagged_commands),
            health_flags: Some(c.health_flags),
            first_health_flag_tick: c.first_health_flag_tick,
        },
        outcome: outcome(run).to_string(),
        failure: run.end.as_ref().err().map(|e| e.to_string()),
        steady_allocations: steady.map(|s| s.allocations),
        steady_loans: steady.map(|s| s.loans),
        steady_cycles: steady.map(|s| s.cycles),
        steady_page_faults: steady.map(|s| PageFaults {
            minor: s.minor_faults,
            major: s.major_faults,
        }),
        memory_lock: format!("{mlock:?}"),
        threads,
        rss_steady_start_bytes: run.heap.rss_start,
        heap: Some(Heap {
            locked_bytes: run.heap.locked,
            live_steady_start_bytes: steady.map(|s| s.heap_live_start),
            live_bytes: live_heap_bytes(),
            arena_steady_start_bytes: steady.map(|_| run.heap.arena_start),
            arena_bytes: arena_end.0,
            free_in_arena_bytes: arena_end.1,
        }),
        histograms: Histograms {
            controller_wake: run.wake.summary(),
            controller_compute: run.compute.summary(),
        },
    }
}
