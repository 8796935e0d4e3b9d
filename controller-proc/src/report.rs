//! `controller.json`: what the controller's run did.

use crate::run_loop::Run;
use controller::node::ControllerNode;
use controller::ControlLaw;
use runtime::alloc::{live_heap_bytes, malloc_arena};
use runtime::realtime::MemoryLock;
use runtime::steady::Steady;
use shared_types::report::controller::{Controller, Heap, Histograms};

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
    estimate: bool,
) -> Controller {
    let steady = run.steady;
    let arena_end = malloc_arena();
    Controller {
        counts: *node.counts(),
        outcome: outcome(run).to_string(),
        failure: run.end.as_ref().err().map(|e| e.to_string()),
        steady: Steady::report(steady),
        memory_lock: format!("{mlock:?}"),
        threads,
        input: Some(if estimate { "estimate" } else { "truth" }.to_string()),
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
