//! `controller.json`: what the controller's run did.

use crate::run_loop::Run;
use controller::node::ControllerNode;
use controller::ControlLaw;
use runtime::alloc::{live_heap_bytes, malloc_arena};
use runtime::realtime::MemoryLock;

/// "end of run", "interrupted", "the plant is gone" or "failed".
pub fn outcome(run: &Run) -> &'static str {
    match &run.end {
        Ok(end) => end.as_str(),
        Err(_) => "failed",
    }
}

/// The fields of `controller.json` (the memory fields are added by `process::write_report`).
pub fn fields<L: ControlLaw>(
    node: &ControllerNode<L>,
    run: &Run,
    mlock: MemoryLock,
    threads: usize,
) -> serde_json::Result<serde_json::Value> {
    let steady = run.steady;
    let arena_end = malloc_arena();
    let mut fields = serde_json::to_value(node.counts())?;
    let more = serde_json::json!({
        "outcome": outcome(run),
        "failure": run.end.as_ref().err().map(|e| e.to_string()),
        "steady_allocations": steady.map(|s| s.allocations),
        "steady_loans": steady.map(|s| s.loans),
        "steady_cycles": steady.map(|s| s.cycles),
        "steady_page_faults": steady.map(|s| serde_json::json!({ "minor": s.minor_faults, "major": s.major_faults })),
        "memory_lock": format!("{mlock:?}"),
        "threads": threads,
        "rss_steady_start_bytes": run.heap.rss_start,
        "heap": {
            "locked_bytes": run.heap.locked,
            "live_steady_start_bytes": steady.map(|s| s.heap_live_start),
            "live_bytes": live_heap_bytes(),
            "arena_steady_start_bytes": steady.map(|_| run.heap.arena_start),
            "arena_bytes": arena_end.0,
            "free_in_arena_bytes": arena_end.1,
        },
        "histograms": {
            "controller_wake": run.wake.summary(),
            "controller_compute": run.compute.summary(),
        },
    });
    if let (Some(a), Some(b)) = (fields.as_object_mut(), more.as_object()) {
        a.extend(b.clone());
    }
    Ok(fields)
}
