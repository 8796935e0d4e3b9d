//! The recorder's loop: drains the run's subscriptions every poll period into the flight log,
//! checks every topic's sequence numbers (a gap is logged as `/quadsim/gap`), pairs commands with
//! the plant's cycle reports ([`Pairing`]) and each estimator status with the state and the
//! estimate of its tick ([`StatusPairing`]), rolls the log over into segments, and flushes.

use anyhow::{Context, Result};
use flightlog::{
    segment_path, topics, Contents, FlightLog, SeqCheck, Tap, Unfinished, FLEET_SCENE_EVERY,
};
use planner::Planner;
use recorder::pairing::{Pairing, StatusPairing};
use runtime::clock::{monotonic_ns, sleep_until};
use runtime::ipc::{self, Svc};
use shared_types::report::recorder::RunInfo;
use shared_types::{
    ActuatorCommand, CycleReport, EstimateStatus, ReferenceSample, SensorSample, Stamped,
    VehicleState, FLAG_END_OF_RUN,
};
use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;

type Subscriber<T> = iceoryx2::port::subscriber::Subscriber<Svc, [T], ()>;
/// The log file of a segment.
pub type Log = FlightLog<BufWriter<File>>;

/// The recorder's subscriptions.
pub struct Ports {
    pub states: Subscriber<VehicleState>,
    pub commands: Subscriber<ActuatorCommand>,
    pub references: Subscriber<ReferenceSample>,
    pub cycles: Subscriber<CycleReport>,
    /// The sensor samples (a run with `[sensors]`), the estimates and the estimator's statuses
    /// (with `[estimator]`): vehicle 0's entries are logged.
    pub sensors: Option<Subscriber<SensorSample>>,
    pub estimates: Option<Subscriber<VehicleState>>,
    pub statuses: Option<Subscriber<EstimateStatus>>,
    /// Fleet size N: one vehicle's samples are logged as JSON, one message per sample; a
    /// fleet's as one protobuf message per sample with every vehicle.
    pub vehicles: u32,
}

/// How often the loop looks, flushes, and gives up.
pub struct Options {
    pub poll_ns: u64,
    pub flush_ns: u64,
    pub idle_ns: u64,
    /// A fleet's states, commands and cycle reports are written for the ticks k that are a
    /// multiple of this (1: every tick), and for the last state; the others are received,
    /// sequence-checked and counted as decimated.
    pub fleet_every: u64,
}

impl Options {
    /// Whether the fleet samples of tick `k` go into the log.
    fn keeps(&self, k: u64) -> bool {
        k.is_multiple_of(self.fleet_every.max(1))
    }
}

/// The segments of a long run's log: flight.mcap, flight.001.mcap, ..., each a complete file
/// with its run info and the scene window of its time span.
pub struct Segments<'a> {
    pub planner: &'a Planner,
    pub path: PathBuf,
    pub run_info: RunInfo,
    pub duration: f64,
    pub seconds: f64,
    segment: u64,
    /// Every file written, in order.
    pub files: Vec<String>,
    /// The longest roll-over from one segment to the next, ns of the recorder's loop.
    pub longest_roll_ns: u64,
    /// The process's live heap bytes at each roll-over, once the segment before the previous
    /// one is finished and freed (0s unless the binary installs `runtime::alloc::CountingAlloc`).
    /// Every segment of a run is as long, so a flat series means no leak, whatever the RSS does.
    pub live_heap_at_rolls: Vec<i64>,
    /// The thread writing the summary and footer of the previous segment and creating the
    /// next segment's file.
    closing: Option<std::thread::JoinHandle<Result<Option<Ahead>>>>,
}

impl<'a> Segments<'a> {
    pub fn new(
        planner: &'a Planner,
        path: PathBuf,
        run_info: RunInfo,
        duration: f64,
        seconds: f64,
    ) -> Self {
        let files = vec![path.display().to_string()];
        Self {
            planner,
            path,
            run_info,
            duration,
            seconds,
            segment: 0,
            files,
            longest_roll_ns: 0,
            live_heap_at_rolls: Vec::new(),
            closing: None,
        }
    }

    fn segment_ns(&self) -> u64 {
        (self.seconds * 1e9) as u64
    }

    /// The scene window (start, end) of segment `i`, s (None: one file).
    pub fn window(&self, i: u64) -> Option<(f64, f64)> {
        (self.segment_ns() > 0).then(|| {
            let a = (i * self.segment_ns()) as f64 * 1e-9;
            (a, a + self.seconds)
        })
    }

    /// The first segment's file, with its scene window; `tap` (the live view) sees every
    /// message of every segment. The next segment's file is created ahead, in the background.
    pub fn create(&mut self, contents: Contents, tap: Option<Box<dyn Tap>>) -> Result<Log> {
        let info = serde_json::to_value(&self.run_info)?;
        // The MCAP writer (its indexes and zstd) on a thread of its own at ordinary priority,
        // off the recorder's real-time priority (and CPU) that it would inherit: the drain only
        // encodes into the open chunk, and waits for the writer only when CHUNKS_IN_FLIGHT full
        // chunks are queued.
        let mut log = FlightLog::create_with(&self.path, &info, contents, tap)?
            .in_background(|| runtime::realtime::demote_current_thread(None))?;
        log.write_scene_window(self.planner, self.duration, self.window(0))?;
        log.flush()?;
        self.prepare(None)?;
        Ok(log)
    }

    /// The log to write a state of simulated time `t_ns` to: `log` itself, or the next
    /// segment's file once `t_ns` is past the current segment's end.
    fn roll(&mut self, log: Log, t_ns: u64) -> Result<Log> {
        let ns = self.segment_ns();
        if ns == 0 || t_ns < (self.segment + 1) * ns {
            return Ok(log);
        }
        let started = monotonic_ns();
        self.segment = t_ns / ns;
        let next = segment_path(&self.path, self.segment as usize);
        // The file created ahead (creating one can wait for the file system's journal for tens
        // of milliseconds when the disk is busy, longer than a fleet's 16-tick buffers last).
        let file = match self.wait_closed()? {
            Some(ahead) if ahead.index == self.segment => ahead.file,
            ahead => {
                if let Some(unused) = ahead {
                    remove_unused(&unused)?;
                }
                File::create(&next).with_context(|| format!("cannot create {}", next.display()))?
            }
        };
        self.live_heap_at_rolls
            .push(runtime::alloc::live_heap_bytes());
        let info = RunInfo {
            segment: self.segment,
            ..self.run_info.clone()
        };
        let info = serde_json::to_value(&info)?;
        let (mut log, previous) =
            log.split_segment(BufWriter::with_capacity(1 << 16, file), &info)?;
        self.prepare(Some(previous))?;
        log.write_scene_window(self.planner, self.duration, self.window(self.segment))?;
        self.files.push(next.display().to_string());
        self.longest_roll_ns = self.longest_roll_ns.max(monotonic_ns() - started);
        Ok(log)
    }

    /// Off the loop that drains the buffers, in a thread of ordinary priority: writes the
    /// summary and footer of `previous` (a large segment's take milliseconds, and a fleet's
    /// 16-tick buffers do not wait), then creates the next segment's file if the run reaches it.
    fn prepare(&mut self, previous: Option<Unfinished<BufWriter<File>>>) -> Result<()> {
        let index = self.segment + 1;
        let path = segment_path(&self.path, index as usize);
        let needed = self.seconds > 0.0 && (index as f64) * self.seconds < self.duration;
        if previous.is_none() && !needed {
            return Ok(());
        }
        let thread = std::thread::Builder::new()
            .name("segment-ahead".into())
            .spawn(move || -> Result<Option<Ahead>> {
                // Below the recorder's own priority: at the same FIFO priority on its CPU
                // this thread would hold off the drain for as long as its work takes.
                runtime::realtime::demote_current_thread(None);
                if let Some(previous) = previous {
                    previous.finish().context("finishing a log segment")?;
                    // What the summary took stays in this thread's malloc arena otherwise, and
                    // a long run's recorder would grow by it (the soak's RSS check).
                    // SAFETY: malloc_trim only releases free memory of the allocator's arenas.
                    unsafe { libc::malloc_trim(0) };
                }
                if !needed {
                    return Ok(None);
                }
                let file = File::create(&path)
                    .with_context(|| format!("cannot create {}", path.display()))?;
                Ok(Some(Ahead { index, path, file }))
            })
            .context("starting the thread that finishes a log segment")?;
        self.closing = Some(thread);
        Ok(())
    }

    /// Waits for the previous segment's summary and footer, and takes the file created ahead.
    fn wait_closed(&mut self) -> Result<Option<Ahead>> {
        match self.closing.take() {
            None => Ok(None),
            Some(closing) => closing
                .join()
                .map_err(|_| anyhow::anyhow!("the thread finishing a log segment panicked"))?,
        }
    }

    /// At the end of the run: waits for the previous segment's summary and footer, and removes
    /// a file created ahead for a segment the run did not reach.
    pub fn finish(&mut self) -> Result<()> {
        if let Some(unused) = self.wait_closed()? {
            remove_unused(&unused)?;
        }
        Ok(())
    }
}

/// A segment's file, created ahead of its time.
pub struct Ahead {
    index: u64,
    path: PathBuf,
    file: File,
}

fn remove_unused(ahead: &Ahead) -> Result<()> {
    std::fs::remove_file(&ahead.path)
        .with_context(|| format!("removing the unused {}", ahead.path.display()))
}

/// What the loop did.
pub struct Run {
    pub outcome: &'static str,
    pub last_sim_time_ns: u64,
    pub pairing: Pairing,
    /// The open segment, to finish.
    pub log: Log,
}

/// Vehicle 0's entry of a batch (the first, in vehicle order).
fn vehicle0<T: Stamped>(batch: &[T]) -> Option<&T> {
    batch
        .iter()
        .find(|e| e.header().vehicle == 0)
        .or(batch.first())
}

/// The sequence checks of the estimation topics, and the statuses waiting for their tick.
#[derive(Default)]
struct Estimation {
    sensors: SeqCheck,
    estimates: SeqCheck,
    statuses: SeqCheck,
    pairing: StatusPairing,
}

/// Whether a sample numbered `seq` is new on its topic (not a repeat, e.g. an end-of-run
/// sample sent again): a repeat is neither logged nor counted.
fn is_new(check: &SeqCheck, seq: u64) -> bool {
    check.last().is_none_or(|last| seq > last)
}

impl Estimation {
    /// Drains the estimation services into `log`: sensor samples, estimates, then statuses,
    /// each status once its tick's state and estimate are in. Returns whether any came.
    fn drain(&mut self, ports: &Ports, log: &mut Log) -> Result<bool> {
        let mut any = false;
        if let Some(sub) = ports.sensors.as_ref() {
            while let Some(sample) = sub.receive().context("receiving sensor samples")? {
                let Some(s) = vehicle0(sample.payload()) else {
                    continue;
                };
                any = true;
                let (seq, t) = (s.header.seq, s.header.sim_time_ns);
                if !is_new(&self.sensors, seq) {
                    continue;
                }
                if let Some(expected) = self.sensors.check(seq) {
                    log.write_gap(topics::SENSORS, t, expected, seq)?;
                }
                log.write_sensors(s)?;
            }
        }
        if let Some(sub) = ports.estimates.as_ref() {
            while let Some(sample) = sub.receive().context("receiving estimates")? {
                let Some(e) = vehicle0(sample.payload()) else {
                    continue;
                };
                any = true;
                let (seq, t) = (e.header.seq, e.header.sim_time_ns);
                if !is_new(&self.estimates, seq) {
                    continue;
                }
                if let Some(expected) = self.estimates.check(seq) {
                    log.write_gap(topics::ESTIMATE, t, expected, seq)?;
                }
                log.write_estimate(e)?;
                self.pairing.on_estimate(seq);
            }
        }
        if let Some(sub) = ports.statuses.as_ref() {
            while let Some(sample) = sub.receive().context("receiving estimator statuses")? {
                let Some(s) = vehicle0(sample.payload()) else {
                    continue;
                };
                any = true;
                let (seq, t) = (s.header.seq, s.header.sim_time_ns);
                if !is_new(&self.statuses, seq) {
                    continue;
                }
                if let Some(expected) = self.statuses.check(seq) {
                    log.write_gap(topics::ESTIMATE_STATUS, t, expected, seq)?;
                }
                self.pairing.on_status(s);
            }
        }
        self.pairing.ready(|s| log.write_estimate_status(s))?;
        Ok(any)
    }
}

/// Records until the end of the run, the plant's silence, or a termination request.
pub fn run(
    ports: &Ports,
    mut log: Log,
    segments: &mut Segments<'_>,
    options: &Options,
) -> Result<Run> {
    let mut seq_state = SeqCheck::default();
    let mut seq_command = SeqCheck::default();
    let mut seq_reference = SeqCheck::default();
    let mut seq_cycle = SeqCheck::default();
    let mut pairing = Pairing::new();
    let mut estimation = Estimation::default();
    let mut last_t = 0u64;
    let mut end = false;
    let mut last_flush = monotonic_ns();
    let mut last_sample = None::<u64>;
    let (idle_ns, poll_ns) = (options.idle_ns, options.poll_ns);
    let mut next_wake = monotonic_ns();
    let fleet = ports.vehicles > 1;
    let outcome = loop {
        let mut any = false;
        while let Some(sample) = ports.cycles.receive().context("receiving cycle reports")? {
            let batch = sample.payload();
            let Some(c) = batch.first() else { continue };
            any = true;
            if let Some(expected) = seq_cycle.check(c.header.seq) {
                log.write_gap(topics::CYCLE, c.header.sim_time_ns, expected, c.header.seq)?;
            }
            if !fleet {
                pairing.on_cycle(c);
                log.write_cycle(c)?;
            } else if options.keeps(c.header.seq) {
                log.write_fleet_cycles(batch)?;
            } else {
                log.skip_fleet_sample();
            }
        }
        while let Some(sample) = ports.commands.receive().context("receiving commands")? {
            let batch = sample.payload();
            let Some(c) = batch.first() else { continue };
            any = true;
            if let Some(expected) = seq_command.check(c.header.seq) {
                log.write_gap(
                    topics::COMMAND,
                    c.header.sim_time_ns,
                    expected,
                    c.header.seq,
                )?;
            }
            if !fleet {
                pairing.on_command(c);
            } else if options.keeps(c.state_seq) {
                // Whether each vehicle's command was applied is in its cycle entry.
                log.write_fleet_commands(batch, None)?;
            } else {
                log.skip_fleet_sample();
            }
        }
        // States after cycle reports and commands: state k is published before its command and
        // its report, so every state a received command or report refers to is logged before
        // the command is (its tracking error needs it). In the other order a recorder preempted
        // between two drains logs a command without its tracking error (docs/REALTIME.md).
        while let Some(sample) = ports.states.receive().context("receiving states")? {
            let batch = sample.payload();
            let Some(s) = batch.first() else { continue };
            any = true;
            last_t = s.header.sim_time_ns;
            // The next segment starts with the first state past this one's end.
            if s.header.flags & FLAG_END_OF_RUN == 0 {
                log = segments.roll(log, last_t)?;
            }
            if let Some(expected) = seq_state.check(s.header.seq) {
                log.write_gap(topics::STATE, last_t, expected, s.header.seq)?;
            }
            if let Some(v0) = vehicle0(batch) {
                // The true state of the estimation errors (a fleet's vehicle 0, every tick).
                log.keep_truth(v0);
                estimation.pairing.on_state(v0.header.seq);
            }
            if fleet {
                if options.keeps(s.header.seq) || s.header.flags & FLAG_END_OF_RUN != 0 {
                    log.write_fleet_states(batch)?;
                } else {
                    log.skip_fleet_sample();
                }
                if s.header.seq.is_multiple_of(FLEET_SCENE_EVERY) {
                    log.write_fleet_scene(batch)?;
                }
            } else {
                log.write_state(s)?;
            }
            if s.header.flags & FLAG_END_OF_RUN != 0 {
                end = true;
            }
        }
        // The sensors, estimates and statuses after the states, whose truth the statuses'
        // errors need.
        any |= estimation.drain(ports, &mut log)?;
        // A command is logged once the plant's report says whether it was applied (the report
        // of state k comes at the next tick); after a while without one, as unknown.
        pairing.ready(|c, applied| log.write_command(c, applied))?;
        while let Some(sample) = ports.references.receive().context("receiving references")? {
            for r in sample.payload() {
                any = true;
                if let Some(expected) = seq_reference.check(r.header.seq) {
                    log.write_gap(
                        topics::REFERENCE,
                        r.header.sim_time_ns,
                        expected,
                        r.header.seq,
                    )?;
                }
                log.write_reference(r)?;
            }
        }
        let now = monotonic_ns();
        if any {
            last_sample = Some(now);
        }
        if end {
            break "end of run";
        }
        if ipc::termination_requested() {
            break "interrupted";
        }
        if last_sample.is_some_and(|t| now - t > idle_ns) {
            break "no samples (the plant is gone)";
        }
        if now - last_flush >= options.flush_ns {
            log.flush()?;
            last_flush = now;
        }
        next_wake = (next_wake + poll_ns).max(now);
        sleep_until(next_wake);
    };
    // Commands and cycle reports of the last tick may still be on their way.
    sleep_until(monotonic_ns() + 20_000_000);
    while let Some(sample) = ports.cycles.receive().context("receiving cycle reports")? {
        let batch = sample.payload();
        let Some(c) = batch.first() else { continue };
        if !fleet {
            pairing.on_cycle(c);
            log.write_cycle(c)?;
        } else if options.keeps(c.header.seq) {
            log.write_fleet_cycles(batch)?;
        } else {
            log.skip_fleet_sample();
        }
    }
    while let Some(sample) = ports.commands.receive().context("receiving commands")? {
        let batch = sample.payload();
        let Some(c) = batch.first() else { continue };
        if !fleet {
            pairing.on_command(c);
        } else if options.keeps(c.state_seq) {
            log.write_fleet_commands(batch, None)?;
        } else {
            log.skip_fleet_sample();
        }
    }
    pairing.finish(|c, applied| log.write_command(c, applied))?;
    // The estimator answers the last sensor sample after the plant's last state.
    estimation.drain(ports, &mut log)?;
    estimation
        .pairing
        .finish(|s| log.write_estimate_status(s))?;
    Ok(Run {
        outcome,
        last_sim_time_ns: last_t,
        pairing,
        log,
    })
}
