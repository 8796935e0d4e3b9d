//! A counting global allocator: every binary installs it so the 1 kHz loop can prove, per thread,
//! how many heap allocations it makes in steady state.
//!
//! ```ignore
//! #[global_allocator]
//! static ALLOC: runtime::alloc::CountingAlloc = runtime::alloc::CountingAlloc;
//! ```

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicI64, Ordering};

thread_local! {
    static THREAD_ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

/// Bytes allocated and not yet freed, all threads (a relaxed atomic add per call: no lock).
static LIVE_BYTES: AtomicI64 = AtomicI64::new(0);

/// Delegates to the system allocator and counts allocations of the calling thread.
pub struct CountingAlloc;

// SAFETY: delegates every call unchanged to `System`; the counter is a const-initialised
// thread-local Cell (no lazy initialisation, no destructor, no allocation).
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        THREAD_ALLOCATIONS.with(|c| c.set(c.get() + 1));
        LIVE_BYTES.fetch_add(layout.size() as i64, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        THREAD_ALLOCATIONS.with(|c| c.set(c.get() + 1));
        LIVE_BYTES.fetch_add(layout.size() as i64, Ordering::Relaxed);
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        THREAD_ALLOCATIONS.with(|c| c.set(c.get() + 1));
        LIVE_BYTES.fetch_add(new_size as i64 - layout.size() as i64, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE_BYTES.fetch_sub(layout.size() as i64, Ordering::Relaxed);
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Allocations made so far by the calling thread (0 unless [`CountingAlloc`] is installed).
pub fn thread_allocations() -> u64 {
    THREAD_ALLOCATIONS.with(|c| c.get())
}

/// Heap bytes allocated and not yet freed by the whole process (0 unless [`CountingAlloc`] is
/// installed). Flat from the warm-up on means no leak, whatever the RSS does.
pub fn live_heap_bytes() -> i64 {
    LIVE_BYTES.load(Ordering::Relaxed)
}

/// What glibc's allocator holds: `(arena, free)` bytes from `mallinfo2` (main arena plus
/// thread arenas, mmapped chunks excluded). Arena growing while [`live_heap_bytes`] stays flat
/// is fragmentation, not a leak. Takes malloc's lock: for reports, never the loop.
pub fn malloc_arena() -> (u64, u64) {
    // SAFETY: mallinfo2 has no preconditions and returns a plain struct.
    let info = unsafe { libc::mallinfo2() };
    (info.arena as u64, info.fordblks as u64)
}
