//! A crew of threads for one tick's per-vehicle work: the caller and up to one helper thread
//! take chunks of a slice from a shared counter until none is left.
//!
//! Made for a loop that alternates with another process (the plant steps while the controller
//! waits, and back): the helper sleeps on a futex between ticks instead of spinning on the CPU
//! the other process needs, and the caller never waits for it to wake up. It starts on the
//! chunks at once, and the helper takes what is left when it comes, so a helper that wakes late
//! (or whose CPU the host stalls) costs at most the chunk it holds, never a whole half.
//!
//! Which thread computes a chunk changes nothing in it: every chunk is computed by the same
//! code on the same data, so a run with a crew is bit-identical to a run without one.
//!
//! No allocation and no lock per tick: one atomic counter, a futex word, `FUTEX_WAKE` when the
//! helper sleeps.

use std::cell::UnsafeCell;
use std::marker::PhantomData;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

/// Stack of the helper: the loop's work, and [`crate::realtime::prefault_stack`]'s 256 KiB.
const HELPER_STACK: usize = 1024 * 1024;

/// How long the helper spins for the next job before it sleeps on the futex.
const SPIN: Duration = Duration::from_micros(20);

/// Data of a range of vehicles that splits in two at an index (several slices borrowed
/// together, split alike): what [`pieces`] cuts into chunks for a [`Crew`].
pub trait Split: Sized {
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    fn split_at(self, mid: usize) -> (Self, Self);
}

/// `whole` cut into up to `P` consecutive pieces of at least `min` items (fewer pieces for a
/// small range; the rest `None`): the chunks a tick hands to [`Crew::for_each_chunk_mut`].
pub fn pieces<S: Split, const P: usize>(whole: S, min: usize) -> [Option<S>; P] {
    let per = whole.len().div_ceil(P.max(1)).max(min.max(1));
    let mut out = [const { None }; P];
    let mut rest = Some(whole);
    for slot in &mut out {
        let Some(r) = rest.take() else { break };
        if r.len() <= per {
            *slot = Some(r);
            break;
        }
        let (a, b) = r.split_at(per);
        *slot = Some(a);
        rest = Some(b);
    }
    out
}

/// The work of one call, type-erased: `run(data, chunk)` computes chunk `chunk`.
#[derive(Clone, Copy)]
struct Job {
    run: unsafe fn(*const (), usize),
    data: *const (),
    chunks: usize,
}

struct Shared {
    /// The current job's generation (high 32 bits) and its next unclaimed chunk (low 32 bits).
    claim: AtomicU64,
    /// The job of the current generation, written before `claim` announces it.
    job: UnsafeCell<Job>,
    /// Chunks of the current generation computed so far.
    completed: AtomicU32,
    /// The futex word the helper sleeps on: the low 32 bits of the generation.
    bell: AtomicU32,
    sleeping: AtomicBool,
    quit: AtomicBool,
    /// A chunk panicked on the helper.
    panicked: AtomicBool,
}

// SAFETY: `job` is written only by the caller while no chunk of the previous generation can
// still be read (see `Crew::for_each_chunk_mut`), and read by the helper only after it claimed a
// chunk of the generation the job belongs to.
unsafe impl Sync for Shared {}
// SAFETY: as above; the raw pointer in `job` is only dereferenced under that protocol.
unsafe impl Send for Shared {}

/// The caller's thread, and a helper thread when the crew has one.
pub struct Crew {
    helper: Option<(Arc<Shared>, JoinHandle<()>)>,
    generation: u32,
}

impl Default for Crew {
    fn default() -> Self {
        Self::alone()
    }
}

impl std::fmt::Debug for Crew {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Crew({} threads)", self.threads())
    }
}

impl Crew {
    /// The caller alone: every chunk on the calling thread, in order.
    pub fn alone() -> Self {
        Self {
            helper: None,
            generation: 0,
        }
    }

    /// The caller and one helper thread named `name`, which runs `setup` first (its CPU, its
    /// scheduling).
    pub fn with_helper(name: &str, setup: impl FnOnce() + Send + 'static) -> std::io::Result<Self> {
        let shared = Arc::new(Shared {
            claim: AtomicU64::new(0),
            job: UnsafeCell::new(Job {
                run: noop,
                data: std::ptr::null(),
                chunks: 0,
            }),
            completed: AtomicU32::new(0),
            bell: AtomicU32::new(0),
            sleeping: AtomicBool::new(false),
            quit: AtomicBool::new(false),
            panicked: AtomicBool::new(false),
        });
        let theirs = Arc::clone(&shared);
        let handle = std::thread::Builder::new()
            .name(name.to_string())
            .stack_size(HELPER_STACK)
            .spawn(move || {
                setup();
                helper_loop(&theirs);
            })?;
        Ok(Self {
            helper: Some((shared, handle)),
            generation: 0,
        })
    }

    /// Threads that take chunks: 1 or 2.
    pub fn threads(&self) -> usize {
        1 + usize::from(self.helper.is_some())
    }

    /// Calls `f(first, chunk)` for every chunk of `items` of `chunk_len` items (the last may be
    /// shorter), `first` the index of the chunk's first item; chunks on the caller's thread and
    /// on the helper's, each chunk exactly once. Returns when every chunk is done.
    ///
    /// # Panics
    /// When `f` panicked on a thread of the crew.
    pub fn for_each_chunk_mut<T: Send, F: Fn(usize, &mut [T]) + Sync>(
        &mut self,
        items: &mut [T],
        chunk_len: usize,
        f: F,
    ) {
        let chunk_len = chunk_len.max(1);
        let chunks = items.len().div_ceil(chunk_len);
        let Some((shared, _)) = &self.helper else {
            for (c, chunk) in items.chunks_mut(chunk_len).enumerate() {
                f(c * chunk_len, chunk);
            }
            return;
        };
        if chunks <= 1 {
            if let Some(chunk) = (!items.is_empty()).then_some(items) {
                f(0, chunk);
            }
            return;
        }
        let work = Work {
            base: items.as_mut_ptr(),
            len: items.len(),
            chunk_len,
            f: &f,
            _items: PhantomData,
        };
        self.generation = self.generation.wrapping_add(1);
        let generation = self.generation;
        // SAFETY: every chunk of the previous generation completed before the previous call
        // returned, and the helper reads the job only after claiming a chunk of this
        // generation, which `claim` below announces.
        unsafe {
            *shared.job.get() = Job {
                run: Work::<T, F>::run_chunk,
                data: &work as *const Work<'_, T, F> as *const (),
                chunks,
            };
        }
        shared.completed.store(0, Ordering::Relaxed);
        shared
            .claim
            .store(u64::from(generation) << 32, Ordering::Release);
        shared.bell.store(generation, Ordering::Release);
        if shared.sleeping.swap(false, Ordering::AcqRel) {
            futex_wake(&shared.bell);
        }
        // Our share: whatever the helper has not taken.
        // A panic waits for the other chunks too: `work` lives on this stack.
        let mut ours = Ok(());
        while let Some(c) = claim(shared, generation, chunks) {
            let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                // SAFETY: chunk `c` was claimed by this thread alone.
                unsafe { Work::<T, F>::run_chunk(&work as *const Work<'_, T, F> as *const (), c) }
            }));
            if ours.is_ok() {
                ours = run;
            }
            shared.completed.fetch_add(1, Ordering::AcqRel);
        }
        // The helper's last chunk: at most one chunk's work (a chunk that panicked counts).
        while shared.completed.load(Ordering::Acquire) < chunks as u32 {
            std::hint::spin_loop();
        }
        if let Err(payload) = ours {
            std::panic::resume_unwind(payload);
        }
        if shared.panicked.swap(false, Ordering::AcqRel) {
            panic!("a chunk panicked on the crew's helper thread");
        }
    }
}

impl Drop for Crew {
    fn drop(&mut self) {
        if let Some((shared, handle)) = self.helper.take() {
            shared.quit.store(true, Ordering::Release);
            shared.bell.fetch_add(1, Ordering::AcqRel);
            futex_wake(&shared.bell);
            let _ = handle.join();
        }
    }
}

/// One call's items and function, behind the type-erased [`Job`].
struct Work<'a, T, F> {
    base: *mut T,
    len: usize,
    chunk_len: usize,
    f: &'a F,
    _items: PhantomData<&'a mut [T]>,
}

impl<T: Send, F: Fn(usize, &mut [T]) + Sync> Work<'_, T, F> {
    /// # Safety
    /// `data` points to a live `Work<T, F>`, and chunk `c` is not being computed elsewhere.
    unsafe fn run_chunk(data: *const (), c: usize) {
        // SAFETY: by the caller's contract.
        let work = unsafe { &*(data as *const Self) };
        let first = c * work.chunk_len;
        let len = work.chunk_len.min(work.len - first);
        // SAFETY: chunks are disjoint ranges of the caller's `&mut [T]`, which outlives the call.
        let chunk = unsafe { std::slice::from_raw_parts_mut(work.base.add(first), len) };
        (work.f)(first, chunk);
    }
}

unsafe fn noop(_: *const (), _: usize) {}

/// Claims the next chunk of `generation`, if any is left.
fn claim(shared: &Shared, generation: u32, chunks: usize) -> Option<usize> {
    let mut current = shared.claim.load(Ordering::Acquire);
    loop {
        if (current >> 32) as u32 != generation || (current as u32) as usize >= chunks {
            return None;
        }
        match shared.claim.compare_exchange_weak(
            current,
            current + 1,
            Ordering::AcqRel,
            Ordering::Acquire,
        ) {
            Ok(_) => return Some(current as u32 as usize),
            Err(now) => current = now,
        }
    }
}

fn helper_loop(shared: &Shared) {
    let mut seen = 0u32;
    loop {
        // Wait for a new generation: spin a little, then sleep on the bell.
        let spin_until = std::time::Instant::now() + SPIN;
        loop {
            if shared.quit.load(Ordering::Acquire) {
                return;
            }
            let bell = shared.bell.load(Ordering::Acquire);
            if bell != seen {
                seen = bell;
                break;
            }
            if std::time::Instant::now() < spin_until {
                // The other process's thread on this CPU (lockstep) runs meanwhile.
                crate::ipc::yield_cpu();
                continue;
            }
            shared.sleeping.store(true, Ordering::Release);
            // Re-check after announcing the sleep: a bell rung in between is not lost.
            if shared.bell.load(Ordering::Acquire) == seen && !shared.quit.load(Ordering::Acquire) {
                futex_wait(&shared.bell, seen);
            }
            shared.sleeping.store(false, Ordering::Release);
        }
        let current = shared.claim.load(Ordering::Acquire);
        let generation = (current >> 32) as u32;
        loop {
            // The job is read after the claim is seen and before the chunk is claimed: a
            // successful claim proves the job still belongs to this generation.
            // SAFETY: see `Shared`; a job of a newer generation makes the claim below fail.
            let job = unsafe { *shared.job.get() };
            let Some(c) = claim(shared, generation, job.chunks) else {
                break;
            };
            // SAFETY: chunk `c` of this generation was claimed by this thread alone, and the
            // caller waits for its completion before the job's data goes away.
            let ok = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| unsafe {
                (job.run)(job.data, c)
            }))
            .is_ok();
            if !ok {
                shared.panicked.store(true, Ordering::Release);
            }
            shared.completed.fetch_add(1, Ordering::AcqRel);
        }
    }
}

fn futex_wait(word: &AtomicU32, expected: u32) {
    // SAFETY: a valid, aligned u32 for the duration of the call; no timeout.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAIT | libc::FUTEX_PRIVATE_FLAG,
            expected,
            std::ptr::null::<libc::timespec>(),
        );
    }
}

fn futex_wake(word: &AtomicU32) {
    // SAFETY: a valid, aligned u32; wakes at most one waiter.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAKE | libc::FUTEX_PRIVATE_FLAG,
            1,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square_all(crew: &mut Crew, items: &mut [u64], chunk: usize) {
        crew.for_each_chunk_mut(items, chunk, |first, c| {
            for (i, x) in c.iter_mut().enumerate() {
                *x = *x * *x + (first + i) as u64;
            }
        });
    }

    #[test]
    fn every_item_once_alone_and_with_a_helper() {
        for mut crew in [Crew::alone(), Crew::with_helper("t", || {}).unwrap()] {
            for (len, chunk) in [(0, 4), (1, 4), (4, 4), (5, 4), (1000, 64), (1000, 1)] {
                for round in 0..200u64 {
                    let mut items: Vec<u64> = (0..len as u64).map(|i| i + round).collect();
                    square_all(&mut crew, &mut items, chunk);
                    for (i, x) in items.iter().enumerate() {
                        let v = i as u64 + round;
                        assert_eq!(*x, v * v + i as u64, "len {len} chunk {chunk} item {i}");
                    }
                }
            }
        }
    }

    #[test]
    fn a_helper_that_sleeps_between_calls_is_woken() {
        let mut crew = Crew::with_helper("t", || {}).unwrap();
        let helper_ran = AtomicU32::new(0);
        let me = std::thread::current().id();
        for _ in 0..20 {
            std::thread::sleep(Duration::from_millis(2));
            let mut items = vec![0u8; 64];
            crew.for_each_chunk_mut(&mut items, 1, |_, c| {
                if std::thread::current().id() != me {
                    helper_ran.fetch_add(1, Ordering::Relaxed);
                }
                std::thread::sleep(Duration::from_micros(50));
                c[0] = 1;
            });
            assert!(items.iter().all(|x| *x == 1));
        }
        assert!(
            helper_ran.load(Ordering::Relaxed) > 0,
            "the helper never took a chunk"
        );
    }

    #[test]
    #[should_panic(expected = "panicked on the crew's helper")]
    fn a_panic_on_the_helper_reaches_the_caller() {
        let mut crew = Crew::with_helper("t", || {}).unwrap();
        let me = std::thread::current().id();
        let mut items = vec![0u8; 256];
        crew.for_each_chunk_mut(&mut items, 1, |_, _| {
            std::thread::sleep(Duration::from_micros(100));
            if std::thread::current().id() != me {
                panic!("boom");
            }
        });
    }

    struct Range(std::ops::Range<usize>);

    impl Split for Range {
        fn len(&self) -> usize {
            self.0.len()
        }
        fn split_at(self, mid: usize) -> (Self, Self) {
            let at = self.0.start + mid;
            (Range(self.0.start..at), Range(at..self.0.end))
        }
    }

    #[test]
    fn pieces_cover_the_range_in_order_with_at_least_min_items() {
        for (n, expect) in [
            (0, 1),
            (1, 1),
            (8, 1),
            (9, 2),
            (100, 13),
            (1000, 16),
            (4096, 16),
        ] {
            let p = pieces::<_, 16>(Range(0..n), 8);
            let got: Vec<_> = p.iter().flatten().map(|r| r.0.clone()).collect();
            assert_eq!(got.len(), expect, "n = {n}");
            assert_eq!(got.first().map(|r| r.start), Some(0));
            assert_eq!(got.last().map(|r| r.end), Some(n));
            for w in got.windows(2) {
                assert_eq!(w[0].end, w[1].start);
                assert!(w[0].len() >= 8);
            }
        }
    }
}
