//! `plant-proc`: the simulated quadrotor, owner of the clock.
//!
//! Each tick k it publishes state k; the command answering it is due at the next tick
//! (absolute deadlines on CLOCK_MONOTONIC, no drift). A command published by the deadline is
//! applied; otherwise the last one is held and the miss is attributed (see `plant::deadline`).
//! In lockstep mode the plant waits for every command instead of the clock: deterministic, and
//! as fast as the loop allows.

#[path = "app/recorder.rs"]
mod recorder;

use anyhow::{bail, Context, Result};
use clap::Parser;
use controller::model::euler_rates;
use plant::deadline::{DeadlineBook, Evidence};
use plant::failsafe::{Policy, SafeDescent, Supervisor, Transition};
use plant::trajectory::Row;
use plant::Plant;
use recorder::{CycleRecord, Live, Recorder};
use shared_types::rt::alloc::{live_heap_bytes, thread_allocations, CountingAlloc};
use shared_types::rt::cli::{write_outputs, CommonArgs};
use shared_types::rt::clock::{monotonic_ns, sleep_until};
use shared_types::rt::faults::{Action, Injector};
use shared_types::rt::histogram::Latency;
use shared_types::rt::ipc::{self, Wake};
use shared_types::rt::realtime;
use shared_types::{
    services, ActuatorCommand, CycleReport, Finite, Header, VehicleState, CONTRACT_VERSION,
    FLAG_END_OF_RUN, FLAG_LOCKSTEP, NO_DURATION, OUTCOME_HELD, OUTCOME_ON_TIME,
};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

/// Steady state starts after this many ticks (allocation accounting).
const WARMUP: u64 = 1000;

/// The plant process of quadsim (owns the simulation clock).
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// Lateness of a wake-up, in microseconds, that counts as a host stall.
    #[arg(long, value_name = "US", default_value_t = 300)]
    stall_threshold_us: u64,
    /// Seconds to wait for the controller at start-up.
    #[arg(long, value_name = "SECONDS", default_value_t = 10.0)]
    startup_timeout: f64,
    /// What a late wake-up of the plant itself (a host stall) does to the schedule: `slip` moves
    /// the following deadlines by the stall (the simulated world pauses with the simulator, the
    /// slip is counted); `catch-up` keeps the wall-clock schedule and runs the backlog with held
    /// commands (every tick of the backlog is a host-stall miss).
    #[arg(long, value_enum, default_value_t = LatePolicy::Slip)]
    late_policy: LatePolicy,
    /// Failsafe: consecutive cycles without a timely command that hand the vehicle to the
    /// plant's safe descent (level attitude, bounded descent, motors off on the ground).
    #[arg(long, value_name = "N", default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..))]
    failsafe_after: u32,
    /// Failsafe: consecutive timely commands after which control is handed back.
    #[arg(long, value_name = "M", default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..))]
    hand_back_after: u32,
    /// Live status line on stderr (cycles, misses by kind, round-trip p99 so far); `auto`: when
    /// stderr is a terminal.
    #[arg(long, value_enum, default_value_t = StatusLine::Auto)]
    status_line: StatusLine,
    /// Busy-poll for the command this many microseconds before blocking (0: event wake-ups).
    #[arg(long, value_name = "US", default_value_t = 0)]
    poll_us: u64,
    /// Lockstep only: seconds without a command before the controller is declared gone.
    #[arg(long, value_name = "SECONDS", default_value_t = 5.0)]
    command_timeout: f64,
}

/// Watches a peer's node in iceoryx2's registry from its own thread (every `period`, off the
/// loop): once the peer was seen alive, its disappearance (dead or gone) sets a flag the loop
/// reads.
struct Watchdog {
    dead: Arc<std::sync::atomic::AtomicBool>,
    stop: Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Watchdog {
    fn start(
        cfg: ipc::Config,
        peer: &'static str,
        loop_core: Option<usize>,
        period: Duration,
    ) -> Result<Self> {
        use std::sync::atomic::AtomicBool;
        let dead = Arc::new(AtomicBool::new(false));
        let stop = Arc::new(AtomicBool::new(false));
        let (d, st) = (dead.clone(), stop.clone());
        let thread = std::thread::Builder::new()
            .name("watchdog".into())
            .stack_size(realtime::AUX_THREAD_STACK)
            .spawn(move || {
                // Off the loop's CPU and priority: a registry scan takes hundreds of us.
                realtime::demote_current_thread(loop_core);
                let mut seen = false;
                while !st.load(Ordering::Relaxed) {
                    let alive = ipc::peer(&cfg, peer) == ipc::Peer::Alive;
                    seen |= alive;
                    d.store(seen && !alive, Ordering::Relaxed);
                    std::thread::sleep(period);
                }
            })?;
        Ok(Self {
            dead,
            stop,
            thread: Some(thread),
        })
    }

    #[inline]
    fn controller_dead(&self) -> bool {
        self.dead.load(Ordering::Relaxed)
    }

    fn stop(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum StatusLine {
    Auto,
    Always,
    Never,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum LatePolicy {
    Slip,
    CatchUp,
}

fn main() {
    ipc::quiet_logs();
    ipc::install_termination_handler();
    if let Err(e) = run() {
        eprintln!(
            "plant-proc: error: {}",
            shared_types::rt::cli::error_text(e.as_ref())
        );
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    let scenario = cli.common.scenario()?;
    let mut plant = Plant::new(&scenario.vehicle, &scenario.plant).context("building the plant")?;
    let ticks = scenario.ticks();
    let period = (scenario.plant.dt * 1e9).round() as u64;
    let lockstep = cli.common.lockstep;
    std::fs::create_dir_all(&cli.common.out)
        .with_context(|| format!("cannot create output folder {}", cli.common.out.display()))?;

    let cfg = ipc::config(&cli.common.prefix, cli.common.delivery())?;
    let node = ipc::node(&cfg, "plant")?;
    let states = ipc::publisher::<VehicleState>(&node, services::STATE, ipc::STATE_BUFFER)?;
    let cycles = ipc::publisher::<CycleReport>(&node, services::CYCLE, ipc::CYCLE_BUFFER)?;
    let state_event = ipc::notifier(&node, services::STATE_EVENT)?;
    let commands =
        ipc::subscriber::<ActuatorCommand>(&node, services::COMMAND, ipc::COMMAND_BUFFER, 64)?;
    let command_event = ipc::listener(&node, services::COMMAND_EVENT)?;
    let fd = ipc::listener_fd(&command_event);

    let controller_up = ipc::wait_until(Duration::from_secs_f64(cli.startup_timeout), || {
        let (subs, _) = ipc::peers::<VehicleState>(&node, services::STATE, ipc::STATE_BUFFER)?;
        let (_, pubs) =
            ipc::peers::<ActuatorCommand>(&node, services::COMMAND, ipc::COMMAND_BUFFER)?;
        Ok(subs > 0 && pubs > 0)
    })?;
    if !controller_up {
        if ipc::termination_requested() {
            return Ok(());
        }
        bail!(
            "no controller after {} s: start controller-proc with --prefix {} first (or use ./launch.sh)",
            cli.startup_timeout,
            cli.common.prefix
        );
    }

    let live = Arc::new(Live::default());
    let metrics =
        plant::scenario::metrics_for(&scenario).context("planning the scene for the metrics")?;
    let csv = cli.common.out.join("trajectory.csv");
    let status_line = match cli.status_line {
        StatusLine::Auto => None,
        StatusLine::Always => Some(true),
        StatusLine::Never => Some(false),
    };
    let mut recorder = Recorder::start(&csv, 1 << 12, ticks, metrics, live.clone(), status_line)
        .with_context(|| format!("cannot create {}", csv.display()))?;
    let warnings = realtime::apply(&cli.common.rt_settings());
    for w in &warnings {
        eprintln!("plant-proc: warning: {w}");
    }
    ipc::signal_ready(cli.common.ready_file.as_deref(), "plant ready").context("readiness file")?;

    let mut wake_hist = Latency::new("plant_wake_jitter");
    let mut rtt_hist = Latency::new("round_trip");
    let mut slack_hist = Latency::new("deadline_slack");
    let mut book = DeadlineBook::new(cli.stall_threshold_us * 1000);
    let slip = cli.late_policy == LatePolicy::Slip;
    let poll_ns = cli.poll_us * 1000;
    let flags = if lockstep { FLAG_LOCKSTEP } else { 0 };
    let mut held = ActuatorCommand::default();
    plant.set_command(&held.u)?;
    let mut supervisor = Supervisor::new(Policy {
        trip_after: cli.failsafe_after,
        hand_back_after: cli.hand_back_after,
    });
    let safe_descent = SafeDescent::new(&scenario.vehicle);
    // Runs the failsafe law once before the loop, so that its code is resident when it is first
    // needed (under `--mlock on-fault` a page is locked only once touched).
    {
        let s = plant.state();
        let rates = euler_rates(&s.euler, &s.body_rates);
        std::hint::black_box(safe_descent.command(s.position[2], s.velocity[2], &s.euler, &rates));
    }
    // Every 20 ms in real time (a dead controller's misses are then told apart within 20
    // cycles). In lockstep the loop waits for each command with its own timeout and the
    // watchdog only labels misses; there a scan every 20 ms, on the CPU of the busy-polling
    // controller, cost a fifth of the step rate (245 000 -> 194 000 steps/s).
    let watchdog_period = Duration::from_millis(if lockstep { 250 } else { 20 });
    let watchdog = Watchdog::start(cfg.clone(), "controller", cli.common.core, watchdog_period)?;
    // (tick, last tick with a timely command, entered?) of each failsafe transition.
    let mut failsafe_log: Vec<(u64, u64, bool)> = Vec::with_capacity(256);
    let mut failsafe_cycles: u64 = 0;
    let mut last_timely: u64 = 0;
    let mut failure: Option<String> = None;
    let mut interrupted = false;
    // (allocations, loans, tick) when the steady state began.
    let mut alloc_mark: Option<(u64, u64, u64)> = None;
    let mut heap_live_start: Option<i64> = None;
    // (minor, major) page faults of the loop thread when the steady state began.
    let mut fault_mark = (0u64, 0u64);

    let loans = std::cell::Cell::new(0u64);
    let version = cli.common.version();
    let mut state_faults = Injector::new(&scenario.faults.state);
    // States not published on purpose (fault injection): not a loss of the log.
    let fault_drops = std::cell::Cell::new(0u64);
    let mut publish = |state: &mut VehicleState| -> Result<u64> {
        let action = state_faults.before_publish(state.header.seq);
        let t = monotonic_ns();
        state.header.publish_time_ns = t;
        state.header.version = version;
        let sample = match action {
            Action::Drop => {
                fault_drops.set(fault_drops.get() + 1);
                return Ok(t);
            }
            Action::Poison => VehicleState {
                position: [f64::NAN; 3],
                ..*state
            },
            Action::Publish => *state,
        };
        ipc::publish(&states, sample).map_err(|e| {
            ipc::name_stuck::<VehicleState>(&node, services::STATE, ipc::STATE_BUFFER, e)
        })?;
        loans.set(loans.get() + 1);
        let _ = state_event.notify();
        Ok(t)
    };

    let mut t0 = monotonic_ns() + 2 * period;
    let threshold_ns = cli.stall_threshold_us * 1000;
    let mut slips: u64 = 0;
    let mut slipped_ns: u64 = 0;
    if !lockstep {
        sleep_until(t0);
    }
    let wall_start = monotonic_ns();
    let steal_start = realtime::steal_ms();
    // `state` is what the controller sees (with the sensor noise of [plant.state_noise], if any);
    // `truth` is what the log records.
    let mut truth = plant.sample();
    let mut state = plant.measured_sample();
    state.header.flags = flags;
    let p0 = publish(&mut state)?;
    book.state_published(0, t0, p0);
    let mut k: u64 = 0;
    while k < ticks {
        let deadline = t0 + (k + 1) * period;
        let p_k = state.header.publish_time_ns;
        let mut answer: Option<ActuatorCommand> = None;
        let mut round_trip = 0;
        loop {
            let t = monotonic_ns();
            while let Some(c) = commands.receive().context("receiving commands")? {
                let c = *c;
                if c.header.version != CONTRACT_VERSION {
                    bail!(
                        "a command came from a controller built with contract v{}, this plant has v{}; rebuild all three binaries",
                        c.header.version,
                        CONTRACT_VERSION
                    );
                }
                if !c.is_finite() || c.state_seq > k {
                    book.rejected_command();
                } else if c.state_seq == k {
                    if answer.is_none() {
                        answer = Some(c);
                        round_trip = t.saturating_sub(p_k);
                        rtt_hist.record(round_trip);
                        book.command_arrived(k, Evidence::of(&c), k);
                    }
                } else {
                    book.late_command();
                    book.command_arrived(c.state_seq, Evidence::of(&c), k);
                }
            }
            if answer.is_some() || ipc::termination_requested() {
                break;
            }
            let now = monotonic_ns();
            let spin = if lockstep {
                poll_ns
            } else {
                poll_ns.min(deadline.saturating_sub(now))
            };
            if ipc::spin_for_samples(&commands, spin) {
                continue;
            }
            if lockstep {
                if now - p_k > (cli.command_timeout * 1e9) as u64 {
                    failure = Some(format!(
                        "the controller stopped answering: no command for state {k} within {} s",
                        cli.command_timeout
                    ));
                    break;
                }
                if ipc::wait_readable(fd, Some(100_000_000)) == Wake::Ready {
                    ipc::drain(&command_event);
                }
            } else {
                if now >= deadline {
                    break;
                }
                // Events are drained only after a wake-up: when commands are found by polling,
                // notify and receive make no syscall at all.
                if ipc::wait_readable(fd, Some(deadline - now)) == Wake::Ready {
                    ipc::drain(&command_event);
                }
            }
        }
        if ipc::termination_requested() {
            interrupted = true;
            break;
        }
        if failure.is_some() {
            break;
        }
        if !lockstep {
            sleep_until(deadline);
        }
        let woke = monotonic_ns();
        let lateness = woke.saturating_sub(deadline);
        if !lockstep {
            wake_hist.record(lateness);
        }
        // A host stall of the plant itself: with `slip`, the deadline moves to the wake-up (the
        // simulated world paused with the simulator) and so do all later ones.
        let scheduled = deadline;
        let deadline = if !lockstep && slip && lateness > threshold_ns {
            slips += 1;
            slipped_ns += lateness;
            t0 += lateness;
            woke
        } else {
            deadline
        };
        let timely = match &answer {
            Some(c) => lockstep || c.header.publish_time_ns <= deadline,
            None => false,
        };
        // A miss while the controller is dead, or while the failsafe flies, is a crash, not a
        // lateness: counted apart.
        let absent = watchdog.controller_dead() || supervisor.in_failsafe();
        if lockstep {
            book.settle_with_peer(k, timely, woke, woke, absent);
        } else {
            book.settle_with_peer(k, timely, deadline, woke, absent);
        }
        // The failsafe policy decides who flies (plant::failsafe).
        match supervisor.cycle(timely, watchdog.controller_dead()) {
            Transition::Tripped => {
                if failsafe_log.len() < failsafe_log.capacity() {
                    failsafe_log.push((k, last_timely, true));
                }
            }
            Transition::HandedBack => {
                if failsafe_log.len() < failsafe_log.capacity() {
                    failsafe_log.push((k, last_timely, false));
                }
            }
            Transition::None => {}
        }
        match answer {
            Some(c) if timely => {
                if !lockstep {
                    slack_hist.record(scheduled.saturating_sub(c.header.publish_time_ns));
                }
                last_timely = k;
                if !supervisor.in_failsafe() {
                    plant.set_command(&c.u)?;
                    held = c;
                }
            }
            Some(_) => book.late_command(),
            None => {}
        }
        if supervisor.in_failsafe() {
            failsafe_cycles += 1;
            let s = plant.state();
            let rates = euler_rates(&s.euler, &s.body_rates);
            let (u, flags) = safe_descent.command(s.position[2], s.velocity[2], &s.euler, &rates);
            plant.set_command(&u)?;
            held = ActuatorCommand {
                u,
                saturation: flags,
                state_seq: k,
                ..held
            };
        }
        let record = CycleRecord {
            row: Row::new(&truth, &held),
            round_trip_ns: round_trip,
        };
        if lockstep {
            // No deadline in lockstep: the loop waits for the CSV writer, so no row is lost.
            if let Err(e) = recorder.push_waiting(record, ipc::LOSSLESS_TIMEOUT) {
                failure = Some(format!(
                    "tick {k}: {e} ({} s)",
                    ipc::LOSSLESS_TIMEOUT.as_secs()
                ));
                break;
            }
        } else {
            recorder.push(record);
        }
        let counts = *book.counts();
        live.host_stalls
            .store(counts.not_our_code(), Ordering::Relaxed);
        live.loop_misses
            .store(counts.loop_misses, Ordering::Relaxed);
        // For recorders: what happened to state k (no wake-up event: recorders poll).
        let slack = match &answer {
            Some(c) if timely && !lockstep => scheduled.saturating_sub(c.header.publish_time_ns),
            _ => NO_DURATION,
        };
        let mut report = CycleReport {
            header: Header::new(k, state.header.sim_time_ns),
            round_trip_ns: if round_trip > 0 {
                round_trip
            } else {
                NO_DURATION
            },
            wake_jitter_ns: if lockstep { NO_DURATION } else { lateness },
            deadline_slack_ns: slack,
            outcome: if timely {
                OUTCOME_ON_TIME
            } else {
                OUTCOME_HELD
            },
            _reserved: 0,
            // On the wire: misses not caused by our code (host stall, controller late or
            // descheduled), and true loop misses.
            host_stalls: counts.not_our_code(),
            loop_misses: counts.loop_misses,
            slips,
            applied_u: held.u,
        };
        report.header.flags = flags;
        report.header.publish_time_ns = monotonic_ns();
        // A failed delivery (lockstep: a stuck subscriber) ends the run with its report written.
        if let Err(e) = ipc::publish(&cycles, report) {
            let e = ipc::name_stuck::<CycleReport>(&node, services::CYCLE, ipc::CYCLE_BUFFER, e);
            failure = Some(format!("tick {k}: cycle report: {e}"));
            break;
        }
        loans.set(loans.get() + 1);
        if let Err(e) = plant.step() {
            failure = Some(format!("{e}"));
            break;
        }
        k += 1;
        truth = plant.sample();
        state = plant.measured_sample();
        state.header.flags = flags | if k == ticks { FLAG_END_OF_RUN } else { 0 };
        let p = match publish(&mut state) {
            Ok(p) => p,
            Err(e) => {
                failure = Some(format!("tick {k}: state: {e:#}"));
                break;
            }
        };
        book.state_published(k, deadline, p);
        book.expire(k, false);
        if k == WARMUP {
            heap_live_start = Some(live_heap_bytes());
            alloc_mark = Some((thread_allocations(), loans.get(), k));
            fault_mark = realtime::thread_page_faults();
        }
    }
    let wall = (monotonic_ns() - wall_start) as f64 * 1e-9;
    watchdog.stop();
    let steady = alloc_mark.map(|(a, l, k0)| (thread_allocations() - a, loans.get() - l, k - k0));
    let faults = realtime::thread_page_faults();
    let steady_faults = alloc_mark.map(|_| (faults.0 - fault_mark.0, faults.1 - fault_mark.1));
    if state.header.flags & FLAG_END_OF_RUN == 0 {
        // Stopped early: tell the controller (and through it the planner) the run is over.
        state.header.flags |= FLAG_END_OF_RUN;
        let _ = publish(&mut state);
    }
    // Commands still in flight are counted, not lost: a short grace period, then settle all.
    let grace_end = monotonic_ns() + 2 * period;
    while monotonic_ns() < grace_end {
        ipc::wait_readable(fd, Some(grace_end.saturating_sub(monotonic_ns())));
        ipc::drain(&command_event);
        while let Ok(Some(c)) = commands.receive() {
            if c.state_seq < k {
                book.late_command();
                book.command_arrived(c.state_seq, Evidence::of(&c), k);
            } else {
                book.rejected_command();
            }
        }
    }
    book.expire(k, true);

    let dropped = recorder.dropped();
    let csv_waits = recorder.waits();
    let (rows, metrics) = recorder.finish().context("writing trajectory.csv")?;
    let counts = *book.counts();
    let outcome = match (&failure, interrupted) {
        (Some(_), _) => "failed",
        (None, true) => "interrupted",
        (None, false) => "completed",
    };
    let summary = serde_json::json!({
        "process": "plant",
        "outcome": outcome,
        "failure": failure,
        "mode": if lockstep { "lockstep" } else { "real-time" },
        "ticks_planned": ticks,
        "ticks": k,
        "rows_written": rows,
        "records_dropped": dropped,
        "csv_writer_waits": csv_waits,
        "fault_dropped_states": fault_drops.get(),
        "wall_time_s": wall,
        "steps_per_second": k as f64 / wall,
        "stall_threshold_us": cli.stall_threshold_us,
        "late_policy": format!("{:?}", cli.late_policy).to_lowercase(),
        "slips": slips,
        "slipped_ms": slipped_ns as f64 * 1e-6,
        "deadlines": counts,
        // Time the hypervisor ran something else on our vCPUs during the run (/proc/stat, in
        // USER_HZ ticks: 10 ms resolution), per CPU: the host's share of the misses.
        "steal_ms": realtime::steal_ms().map(|end| {
            end.iter()
                .map(|(cpu, ms)| {
                    let start = steal_start
                        .as_ref()
                        .and_then(|s| s.iter().find(|(c, _)| c == cpu).map(|(_, m)| *m))
                        .unwrap_or(0);
                    (cpu.clone(), serde_json::json!(ms.saturating_sub(start)))
                })
                .collect::<serde_json::Map<_, _>>()
        }),
        "misses": counts.misses(),
        "steady_allocations": steady.map(|s| s.0),
        // One zero-copy loan per published state (iceoryx2 0.10 allocates one small object per loan).
        "steady_loans": steady.map(|s| s.1),
        "steady_cycles": steady.map(|s| s.2),
        "steady_page_faults": steady_faults.map(|f| serde_json::json!({ "minor": f.0, "major": f.1 })),
        "memory_lock": format!("{:?}", cli.common.mlock),
        "heap": {
            "live_steady_start_bytes": heap_live_start,
            "live_bytes": live_heap_bytes(),
        },
        "max_touchdown_speed": plant.max_touchdown_speed(),
        "failsafe": {
            "trips": supervisor.trips(),
            "hand_backs": supervisor.hand_backs(),
            "cycles": failsafe_cycles,
            "in_failsafe_at_end": supervisor.in_failsafe(),
            "transitions": failsafe_log.iter().map(|(k, last, entered)| serde_json::json!({
                "tick": k, "last_timely_tick": last, "entered": entered,
            })).collect::<Vec<_>>(),
            "policy": { "trip_after": cli.failsafe_after, "hand_back_after": cli.hand_back_after },
        },
        "rss_bytes": realtime::rss_bytes(),
        "peak_rss_bytes": realtime::peak_rss_bytes(),
        "rt_warnings": warnings,
        "metrics": metrics,
        "histograms": {
            "plant_wake_jitter": wake_hist.summary(),
            "round_trip": rtt_hist.summary(),
            "deadline_slack": slack_hist.summary(),
        },
    });
    write_outputs(
        &cli.common.out,
        "plant",
        &summary,
        &[&wake_hist, &rtt_hist, &slack_hist],
    )
    .context("writing plant outputs")?;
    eprintln!(
        "plant-proc: {outcome}: {k} ticks in {wall:.2} s, misses {} (host stall {}, controller woke late {}, descheduled {}, loop {}, unanswered {}, controller absent {}), {} late commands",
        counts.misses(),
        counts.host_stalls,
        counts.controller_late_wakes,
        counts.controller_descheduled,
        counts.loop_misses,
        counts.unanswered,
        counts.controller_absent,
        counts.late_commands
    );
    if let Some(f) = failure {
        bail!("{f}");
    }
    Ok(())
}
