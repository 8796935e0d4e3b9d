//! The steady-state probe of a loop thread: marks taken when the steady state begins (after the
//! warm-up), and what the thread did since: its allocations (counted by
//! [`crate::alloc::CountingAlloc`]), its zero-copy loans (iceoryx2 0.10 allocates one small
//! object per loan), its cycles and its page faults. "No allocation of ours in the loop" is
//! `allocations == loans`.

use crate::alloc::{live_heap_bytes, thread_allocations};
use crate::realtime;
use shared_types::report;

/// What the loop thread did over the steady state.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Steady {
    pub allocations: u64,
    pub loans: u64,
    pub cycles: u64,
    pub minor_faults: u64,
    pub major_faults: u64,
    /// Live heap bytes (all threads) when the steady state began.
    pub heap_live_start: i64,
}

impl Steady {
    /// The report's entry (`plant.json`'s and `controller.json`'s `steady_*` fields) of a
    /// run's steady part (`None`: the run ended in its warm-up).
    pub fn report(steady: Option<Self>) -> report::Steady {
        report::Steady {
            steady_allocations: steady.map(|s| s.allocations),
            steady_loans: steady.map(|s| s.loans),
            steady_cycles: steady.map(|s| s.cycles),
            steady_page_faults: steady.map(|s| report::PageFaults {
                minor: s.minor_faults,
                major: s.major_faults,
            }),
        }
    }
}

/// The marks of the calling thread at the start of the steady state.
#[derive(Debug, Clone, Copy)]
pub struct Mark {
    allocations: u64,
    loans: u64,
    cycles: u64,
    faults: (u64, u64),
    heap_live_start: i64,
}

impl Mark {
    /// Takes the marks now, on the loop thread, with the loop's counts of loans and cycles (the
    /// allocation count last: the other readings allocate).
    pub fn take(loans: u64, cycles: u64) -> Self {
        Self {
            heap_live_start: live_heap_bytes(),
            faults: realtime::thread_page_faults(),
            allocations: thread_allocations(),
            loans,
            cycles,
        }
    }

    /// What the calling (loop) thread did since the mark.
    pub fn since(&self, loans: u64, cycles: u64) -> Steady {
        // Allocations first: reading the page faults allocates.
        let allocations = thread_allocations() - self.allocations;
        let faults = realtime::thread_page_faults();
        Steady {
            allocations,
            loans: loans - self.loans,
            cycles: cycles - self.cycles,
            minor_faults: faults.0 - self.faults.0,
            major_faults: faults.1 - self.faults.1,
            heap_live_start: self.heap_live_start,
        }
    }
}
