//! The plant's recorder thread: fed by the 1 kHz loop through a lock-free single-producer ring
//! (no allocation, no lock, no I/O on the loop), it writes `trajectory.csv` and, on a terminal,
//! a live status line. A full ring drops records and counts them; nothing is lost silently.

use plant::metrics::Metrics;
use plant::trajectory::{Row, CSV_HEADER};
use shared_types::rt::histogram::Latency;
use std::fs::File;
use std::io::{BufWriter, IsTerminal, Write};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

/// What the loop hands over each cycle.
#[derive(Debug, Clone, Copy, Default)]
pub struct CycleRecord {
    pub row: Row,
    /// State publish -> command received at the plant, ns (0: no command this cycle).
    pub round_trip_ns: u64,
}

/// Counters the loop shares with the status line (relaxed atomics, written once per cycle).
#[derive(Debug, Default)]
pub struct Live {
    pub host_stalls: AtomicU64,
    pub loop_misses: AtomicU64,
}

/// Handle of the recorder thread.
pub struct Recorder {
    producer: rtrb::Producer<CycleRecord>,
    dropped: u64,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<std::io::Result<(u64, Metrics)>>>,
}

impl Recorder {
    /// Starts the thread; `capacity` records of buffer (4 s at 1 kHz for 4096; the thread drains it every 20 ms).
    pub fn start(
        csv: &Path,
        capacity: usize,
        total_ticks: u64,
        mut metrics: Metrics,
        live: Arc<Live>,
        status_line: Option<bool>,
    ) -> std::io::Result<Self> {
        let (mut producer, mut consumer) = rtrb::RingBuffer::<CycleRecord>::new(capacity);
        // Writes every slot once before the loop starts, so that no page of the ring faults in
        // on the loop (under mlockall(MCL_ONFAULT) an allocation is resident only once written).
        while producer.push(CycleRecord::default()).is_ok() {}
        while consumer.pop().is_ok() {}
        let file = File::create(csv)?;
        let stop = Arc::new(AtomicBool::new(false));
        let stop_thread = stop.clone();
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .stack_size(shared_types::rt::realtime::AUX_THREAD_STACK)
            .spawn(move || {
            // 20 ms of rows between drains is about 6 KB.
            let mut out = BufWriter::with_capacity(64 * 1024, file);
            writeln!(out, "{CSV_HEADER}")?;
            let tty = status_line.unwrap_or_else(|| std::io::stderr().is_terminal());
            let mut rtt = Latency::new("status_round_trip");
            let mut written = 0u64;
            let mut last_status = std::time::Instant::now();
            loop {
                let done = stop_thread.load(Ordering::Acquire);
                while let Ok(rec) = consumer.pop() {
                    rec.row.write_csv(&mut out)?;
                    metrics.add(&rec.row);
                    if rec.round_trip_ns > 0 {
                        rtt.record(rec.round_trip_ns);
                    }
                    written += 1;
                }
                if tty && last_status.elapsed() >= Duration::from_secs(1) {
                    last_status = std::time::Instant::now();
                    let mut err = std::io::stderr().lock();
                    let _ = write!(
                        err,
                        "\r[plant] cycle {written}/{total_ticks}  misses: host stall {}  loop {}  round trip p99 {:.1} us   ",
                        live.host_stalls.load(Ordering::Relaxed),
                        live.loop_misses.load(Ordering::Relaxed),
                        rtt.quantile_us(0.99)
                    );
                    let _ = err.flush();
                }
                if done {
                    break;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            if tty {
                eprintln!();
            }
            out.flush()?;
            Ok((written, metrics.finish()))
        })?;
        Ok(Self {
            producer,
            dropped: 0,
            stop,
            thread: Some(thread),
        })
    }

    /// Hands a record over (never blocks; a full ring counts a drop).
    #[inline]
    pub fn push(&mut self, rec: CycleRecord) {
        if self.producer.push(rec).is_err() {
            self.dropped += 1;
        }
    }

    /// Records dropped because the ring was full.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Stops the thread after it wrote everything; returns the rows written and their metrics.
    pub fn finish(mut self) -> std::io::Result<(u64, Metrics)> {
        self.stop.store(true, Ordering::Release);
        match self.thread.take().map(|t| t.join()) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(std::io::Error::other("the recorder thread panicked")),
            None => Err(std::io::Error::other("the recorder thread is gone")),
        }
    }
}
