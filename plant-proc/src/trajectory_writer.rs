//! The plant's trajectory thread: fed by the 1 kHz loop through a lock-free single-producer ring
//! (no allocation, no lock, no I/O on the loop), it writes the run's trajectory (a
//! [`TrajectorySink`]: `trajectory.csv`, or a fleet's `trajectory.parquet`) and, on a terminal,
//! a live status line. In real time a full ring drops records and counts them (nothing is lost
//! silently); in lockstep the loop waits for room instead ([`TrajectoryWriter::push_tick`]).
//!
//! CSV rows reach the file whole ([`shared_types::trajectory::CsvTrajectory`] hands each row to the buffered writer in
//! one piece), so a killed plant leaves a file of complete rows (but for a kill inside a
//! write(2) itself, which the run's summary repairs and reports); a killed plant's Parquet file
//! has no footer, and the summary reports its rows as lost.

use runtime::histogram::Latency;
use shared_types::trajectory::{Row, TrajectorySink};
use std::io::{IsTerminal, Write};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

/// What the loop hands over each cycle.
#[derive(Debug, Clone, Copy, Default)]
pub struct CycleRecord {
    pub row: Row,
    /// The vehicle of the row (a fleet's rows of one tick come in index order).
    pub vehicle: u32,
    /// State publish -> command received at the plant, ns (0: no command this cycle).
    pub round_trip_ns: u64,
}

/// Counters the loop shares with the status line (relaxed atomics, written once per cycle).
#[derive(Debug, Default)]
pub struct Live {
    /// Misses not caused by our code (host stall, controller woke late or was descheduled).
    pub host_stalls: AtomicU64,
    pub loop_misses: AtomicU64,
    /// Vehicle commands with a Lyapunov health flag so far.
    pub health_flagged: AtomicU64,
    /// Misses of the link between hosts (part of `host_stalls`' count of not our code).
    pub link_misses: AtomicU64,
}

/// [`TrajectoryWriter::push_tick`] wakes the writer thread once per this many records, or per
/// quarter of the ring when that is more (a fleet's ticks: one wake-up per tick would cost the
/// loop a futex wake per tick).
pub const WAKE_EVERY: u64 = 1024;

/// Records of the ring for a fleet of `vehicles`: one second of a fleet's rows at 1 kHz (at
/// least 4096, 4 s of one vehicle's), at most [`MAX_RING`]. The writer thread runs below every
/// loop and below the recorder: on a host that stalls the machine, it gets no CPU for as long as
/// the loops catch up, and a ring of a fraction of a second dropped a 100-vehicle fleet's rows.
pub fn ring_capacity(vehicles: usize) -> usize {
    (vehicles.max(1) * 1000).clamp(1 << 12, MAX_RING)
}

/// Largest ring, in records (about 36 MB; 262 ms of a 1000-vehicle fleet's rows, whose
/// trajectory is off by default in real time).
pub const MAX_RING: usize = 1 << 18;

/// The CSV writer took no record within the timeout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error(
    "the trajectory writer thread took no row for the whole timeout (is the disk full or stuck?)"
)]
pub struct TimedOut;

/// Handle of the recorder thread.
pub struct TrajectoryWriter {
    /// A trajectory is written (every row goes to the thread; else vehicle 0's alone).
    all_rows: bool,
    producer: rtrb::Producer<CycleRecord>,
    dropped: u64,
    pushed: u64,
    /// Records since the writer was last woken, and the count that wakes it.
    unwoken: u64,
    wake_every: u64,
    waits: u64,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<std::io::Result<Written>>>,
}

/// What the thread wrote.
pub struct Written {
    pub rows: u64,
}

impl TrajectoryWriter {
    /// Starts the thread; `capacity` records of buffer ([`ring_capacity`]; the thread drains
    /// it every 20 ms) for a fleet of `vehicles`. Without a `sink`, only vehicle 0's record of
    /// each tick comes, for the status line.
    pub fn start(
        sink: Option<Box<dyn TrajectorySink + Send>>,
        capacity: usize,
        total_ticks: u64,
        vehicles: usize,
        live: Arc<Live>,
        status_line: Option<bool>,
    ) -> std::io::Result<Self> {
        let (mut producer, mut consumer) = rtrb::RingBuffer::<CycleRecord>::new(capacity);
        // Writes every slot once before the loop starts, so that no page of the ring faults in
        // on the loop (under mlockall(MCL_ONFAULT) an allocation is resident only once written).
        while producer.push(CycleRecord::default()).is_ok() {}
        while consumer.pop().is_ok() {}
        let all_rows = sink.is_some();
        let stop = Arc::new(AtomicBool::new(false));
        let stop_thread = stop.clone();
        let thread = std::thread::Builder::new()
            .name("trajectory".into())
            .stack_size(runtime::realtime::AUX_THREAD_STACK)
            .spawn(move || {
            let mut out = sink;
            let per_tick = if out.is_some() { vehicles.max(1) } else { 1 } as u64;
            let tty = status_line.unwrap_or_else(|| std::io::stderr().is_terminal());
            let mut rtt = Latency::new("status_round_trip");
            let mut written = 0u64;
            let mut seen = 0u64;
            let mut last_status = std::time::Instant::now();
            loop {
                let done = stop_thread.load(Ordering::Acquire);
                while let Ok(rec) = consumer.pop() {
                    if let Some(out) = out.as_mut() {
                        out.row(rec.vehicle, &rec.row)?;
                        written += 1;
                    }
                    if rec.round_trip_ns > 0 {
                        rtt.record(rec.round_trip_ns);
                    }
                    seen += 1;
                }
                if tty && last_status.elapsed() >= Duration::from_secs(1) {
                    last_status = std::time::Instant::now();
                    let link = live.link_misses.load(Ordering::Relaxed);
                    let not_ours = live.host_stalls.load(Ordering::Relaxed);
                    let mut err = std::io::stderr().lock();
                    let _ = write!(
                        err,
                        "\r[plant] cycle {}/{total_ticks}  misses: host/scheduler {}  link {}  loop {}  round trip p99 {:.1} us  health flags {}   ",
                        seen / per_tick,
                        not_ours.saturating_sub(link),
                        link,
                        live.loop_misses.load(Ordering::Relaxed),
                        rtt.quantile_us(0.99),
                        live.health_flagged.load(Ordering::Relaxed)
                    );
                    let _ = err.flush();
                }
                if done {
                    break;
                }
                // The loop unparks the thread when it waits for room (lockstep).
                std::thread::park_timeout(Duration::from_millis(20));
            }
            if tty {
                eprintln!();
            }
            if let Some(out) = out.as_mut() {
                out.finish()?;
            }
            Ok(Written { rows: written })
        })?;
        Ok(Self {
            all_rows,
            producer,
            dropped: 0,
            pushed: 0,
            unwoken: 0,
            wake_every: WAKE_EVERY.max(capacity as u64 / 4),
            waits: 0,
            stop,
            thread: Some(thread),
        })
    }

    /// Hands over the rows of one tick, vehicle i's row at `rows[i]` (vehicle 0's record
    /// carries the round trip), in chunks of the ring. `wait` (lockstep): waits for room as
    /// [`TrajectoryWriter::push_tick`]; without, what does not fit is dropped and counted.
    pub fn push_tick(
        &mut self,
        rows: &[Row],
        round_trip_ns: u64,
        wait: Option<Duration>,
    ) -> Result<(), TimedOut> {
        let rows = if self.all_rows {
            rows
        } else {
            &rows[..rows.len().min(1)]
        };
        let mut next = 0;
        let mut since: Option<std::time::Instant> = None;
        while next < rows.len() {
            let room = self.producer.slots().min(rows.len() - next);
            if room > 0 {
                if let Ok(chunk) = self.producer.write_chunk_uninit(room) {
                    let written = chunk.fill_from_iter((next..next + room).map(|i| CycleRecord {
                        row: rows[i],
                        vehicle: i as u32,
                        round_trip_ns: if i == 0 { round_trip_ns } else { 0 },
                    }));
                    next += written;
                    self.pushed += written as u64;
                    self.unwoken += written as u64;
                    if self.unwoken >= self.wake_every {
                        self.unwoken = 0;
                        self.wake_writer();
                    }
                    continue;
                }
            }
            let Some(timeout) = wait else {
                self.dropped += (rows.len() - next) as u64;
                return Ok(());
            };
            let start = *since.get_or_insert_with(std::time::Instant::now);
            if start.elapsed() > timeout {
                self.dropped += (rows.len() - next) as u64;
                return Err(TimedOut);
            }
            self.waits += 1;
            self.wake_writer();
            std::thread::sleep(Duration::from_micros(50));
        }
        Ok(())
    }

    fn wake_writer(&self) {
        if let Some(t) = &self.thread {
            t.thread().unpark();
        }
    }

    /// How many times [`TrajectoryWriter::push_tick`] found the ring full and waited.
    pub fn waits(&self) -> u64 {
        self.waits
    }

    /// Records dropped because the ring was full.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Stops the thread after it wrote everything; returns the rows written and their metrics.
    pub fn finish(mut self) -> std::io::Result<Written> {
        self.stop.store(true, Ordering::Release);
        match self.thread.take().map(|t| t.join()) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(std::io::Error::other("the trajectory thread panicked")),
            None => Err(std::io::Error::other("the trajectory thread is gone")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ring_holds_a_second_of_a_fleet_within_its_bounds() {
        assert_eq!(ring_capacity(0), 4096);
        assert_eq!(ring_capacity(1), 4096);
        assert_eq!(ring_capacity(100), 100_000);
        assert_eq!(ring_capacity(1000), MAX_RING);
        assert!(std::mem::size_of::<CycleRecord>() * MAX_RING <= 40 << 20);
    }
}
