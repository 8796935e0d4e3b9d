//! `controller-proc`: answers every state sample with the backstepping command over iceoryx2.
//!
//! Wakes on the state event (ppoll on the listener fd, no busy spinning), takes the newest state,
//! looks up the reference for its tick in a ring filled ahead of time by the planner, computes
//! and publishes the command, then (off the critical path) asks the planner for more.

use anyhow::{bail, Context, Result};
use clap::Parser;
use controller::ControlLaw;
use shared_types::rt::alloc::{live_heap_bytes, malloc_arena, thread_allocations, CountingAlloc};
use shared_types::rt::cli::{write_outputs, CommonArgs};
use shared_types::rt::clock::{monotonic_ns, thread_cpu_ns};
use shared_types::rt::faults::{Action, Injector};
use shared_types::rt::histogram::Latency;
use shared_types::rt::ipc::{self, Wake};
use shared_types::rt::realtime;
use shared_types::{
    services, Finite, Header, ReferenceRequest, ReferenceSample, VehicleState, CONTRACT_VERSION,
    FLAG_END_OF_RUN, FLAG_LOCKSTEP,
};
use std::time::Duration;

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

/// Reference ring size (a power of two above twice the largest planner lead).
const RING: usize = 4096;
/// Steady state starts after this many commands (allocation accounting).
const WARMUP: u64 = 1000;

/// The controller process of quadsim.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// Seconds to wait for the planner's first reference at start-up.
    #[arg(long, value_name = "SECONDS", default_value_t = 10.0)]
    startup_timeout: f64,
    /// Busy-poll for a state this many microseconds before blocking (0: event wake-ups only).
    #[arg(long, value_name = "US", default_value_t = 0)]
    poll_us: u64,
    /// When the plant dies, wait for a new one instead of exiting.
    #[arg(long)]
    wait_for_plant: bool,
    /// Seconds without any state before concluding the plant is gone.
    #[arg(long, value_name = "SECONDS", default_value_t = 30.0)]
    plant_timeout: f64,
}

fn main() {
    ipc::quiet_logs();
    ipc::install_termination_handler();
    if let Err(e) = run() {
        eprintln!(
            "controller-proc: error: {}",
            shared_types::rt::cli::error_text(e.as_ref())
        );
        std::process::exit(1);
    }
}

/// The references received so far, indexed by tick.
struct References {
    ring: Vec<ReferenceSample>,
    highest: Option<u64>,
    rejected: u64,
}

impl References {
    fn new() -> Self {
        let empty = ReferenceSample {
            header: Header {
                seq: u64::MAX,
                ..Header::default()
            },
            ..Default::default()
        };
        Self {
            ring: vec![empty; RING],
            highest: None,
            rejected: 0,
        }
    }

    fn insert(&mut self, r: &ReferenceSample) -> Result<()> {
        if r.header.version != CONTRACT_VERSION {
            bail!(
                "the planner was built with contract v{}, this controller has v{}; rebuild all three binaries",
                r.header.version,
                CONTRACT_VERSION
            );
        }
        if !r.is_finite() {
            self.rejected += 1;
            return Ok(());
        }
        let k = r.header.seq;
        self.ring[(k as usize) % RING] = *r;
        self.highest = Some(self.highest.map_or(k, |h| h.max(k)));
        Ok(())
    }

    fn get(&self, k: u64) -> Option<&ReferenceSample> {
        let r = &self.ring[(k as usize) % RING];
        (r.header.seq == k).then_some(r)
    }
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    let scenario = cli.common.scenario()?;
    let mut law = controller::from_scenario(&scenario).context("building the controller")?;
    let lead = u64::from(scenario.planner.lead_ticks);

    let cfg = ipc::config(&cli.common.prefix, cli.common.delivery())?;
    let node = ipc::node(&cfg, "controller")?;
    let states = ipc::subscriber::<VehicleState>(
        &node,
        services::STATE,
        ipc::STATE_BUFFER,
        ipc::STATE_BUFFER,
    )?;
    let state_event = ipc::listener(&node, services::STATE_EVENT)?;
    let commands = ipc::publisher(&node, services::COMMAND, ipc::COMMAND_BUFFER)?;
    let command_event = ipc::notifier(&node, services::COMMAND_EVENT)?;
    let refs_in = ipc::subscriber::<ReferenceSample>(
        &node,
        services::REFERENCE,
        ipc::REFERENCE_BUFFER,
        (2 * lead as usize + 64).min(ipc::REFERENCE_BUFFER),
    )?;
    let ref_event = ipc::listener(&node, services::REFERENCE_EVENT)?;
    let requests = ipc::publisher::<ReferenceRequest>(
        &node,
        services::REFERENCE_REQUEST,
        ipc::REQUEST_BUFFER,
    )?;
    let request_event = ipc::notifier(&node, services::REFERENCE_REQUEST_EVENT)?;
    let state_fd = ipc::listener_fd(&state_event);
    let ref_fd = ipc::listener_fd(&ref_event);

    let loans = std::cell::Cell::new(0u64);
    let version = cli.common.version();
    let request = |from: u64, horizon: u64, flags: u32| -> Result<()> {
        let mut header = Header::new(0, 0);
        header.flags = flags;
        header.version = version;
        header.publish_time_ns = monotonic_ns();
        ipc::publish(
            &requests,
            ReferenceRequest {
                header,
                from,
                horizon,
            },
        )?;
        loans.set(loans.get() + 1);
        let _ = request_event.notify();
        Ok(())
    };
    let mut refs = References::new();
    let drain_refs = |refs: &mut References| -> Result<()> {
        while let Some(r) = refs_in.receive().context("receiving references")? {
            refs.insert(&r)?;
        }
        Ok(())
    };

    // Start-up: the planner must be there and fill the first window.
    let timeout = Duration::from_secs_f64(cli.startup_timeout);
    let planner_up =
        ipc::wait_until(timeout, || {
            Ok(ipc::peers::<ReferenceRequest>(
                &node,
                services::REFERENCE_REQUEST,
                ipc::REQUEST_BUFFER,
            )?
            .0 > 0)
        })?;
    if !planner_up {
        bail!(
            "no planner after {} s: start planner-proc with --prefix {} first (or use ./launch.sh)",
            cli.startup_timeout,
            cli.common.prefix
        );
    }
    request(0, lead, 0)?;
    let t_start = monotonic_ns();
    while refs.highest.is_none() {
        if ipc::termination_requested() {
            return Ok(());
        }
        if monotonic_ns() - t_start > (cli.startup_timeout * 1e9) as u64 {
            bail!(
                "the planner did not publish the first reference within {} s",
                cli.startup_timeout
            );
        }
        if ipc::wait_readable(ref_fd, Some(10_000_000)) == Wake::Ready {
            ipc::drain(&ref_event);
        }
        drain_refs(&mut refs)?;
    }

    for w in realtime::apply(&cli.common.rt_settings()) {
        eprintln!("controller-proc: warning: {w}");
    }
    // One scan of iceoryx2's node registry before the loop. A scan makes ~27 700 allocations and
    // its first one grows the malloc arena from 264 to 448 KiB (measured): made in the loop, after
    // a 20 ms gap in the states, it grew the RSS by 100 KiB mid-run. Made here, later scans reuse
    // the space, and the warm-up's `settle_heap` finds the arena at its full size.
    let _ = ipc::peer(&cfg, "plant");
    ipc::signal_ready(cli.common.ready_file.as_deref(), "controller ready")
        .context("readiness file")?;

    let mut wake_hist = Latency::new("controller_wake");
    let mut compute_hist = Latency::new("controller_compute");
    let mut expected: Option<u64> = None;
    let mut received: u64 = 0;
    let mut gaps: u64 = 0;
    let mut skipped: u64 = 0;
    let mut answered: u64 = 0;
    let mut rejected_states: u64 = 0;
    let mut held_references: u64 = 0;
    let mut saturated: u64 = 0;
    let mut last_ref = ReferenceSample::default();
    // Whether this controller has tracked a valid reference yet (a controller that joins in
    // flight hovers where the vehicle is until its first reference arrives).
    let mut tracking = false;
    let mut requested = lead;
    let mut asked_from: Option<u64> = None;
    let mut command_faults = Injector::new(&scenario.faults.command);
    let mut plant_seen = false;
    let mut last_planner_check = 0u64;
    let mut planner_gone_reported = false;
    // (allocations, loans, commands) when the steady state began.
    let mut alloc_mark: Option<(u64, u64, u64)> = None;
    let mut last_state_ns = monotonic_ns();
    let plant_timeout_ns = (cli.plant_timeout * 1e9) as u64;
    let mut lost_plant = false;
    let mut liveness_allocations = 0u64;
    let mut rss_start: Option<u64> = None;
    let mut heap_locked: Option<u64> = None;
    let mut heap_start = (0i64, (0u64, 0u64));
    let mut fault_mark = (0u64, 0u64);

    let outcome = loop {
        // Found by polling: no syscall; woken by the event: drain it.
        let polled = ipc::spin_for_samples(&states, cli.poll_us * 1000);
        let wake = if polled {
            Wake::Ready
        } else {
            ipc::wait_readable(state_fd, Some(20_000_000))
        };
        let t_wake = monotonic_ns();
        if ipc::termination_requested() {
            break "interrupted";
        }
        if wake == Wake::Timeout {
            // 20 ms without a state: is the plant still there? (iceoryx2's node registry; off
            // the 1 kHz path, so its allocations are counted apart)
            let a0 = thread_allocations();
            let plant = ipc::peer(&cfg, "plant");
            liveness_allocations += thread_allocations() - a0;
            match plant {
                ipc::Peer::Alive => plant_seen = true,
                _ if plant_seen && !cli.wait_for_plant => {
                    lost_plant = true;
                    break "the plant is gone";
                }
                _ => {}
            }
            if t_wake - last_state_ns > plant_timeout_ns && !cli.wait_for_plant {
                bail!(
                    "no state from the plant for {} s; is plant-proc running with --prefix {}?",
                    cli.plant_timeout,
                    cli.common.prefix
                );
            }
            continue;
        }
        if wake == Wake::Ready && !polled {
            ipc::drain(&state_event);
        }
        let mut latest: Option<VehicleState> = None;
        while let Some(s) = states.receive().context("receiving states")? {
            let s = *s;
            plant_seen = true;
            if s.header.version != CONTRACT_VERSION {
                bail!(
                    "the plant was built with contract v{}, this controller has v{}; rebuild all three binaries",
                    s.header.version,
                    CONTRACT_VERSION
                );
            }
            received += 1;
            if let Some(e) = expected {
                if s.header.seq > e {
                    gaps += s.header.seq - e;
                }
            }
            expected = Some(s.header.seq + 1);
            if latest.is_some() {
                skipped += 1;
            }
            latest = Some(s);
        }
        let Some(state) = latest else { continue };
        // The evidence for the plant's miss attribution: this thread's CPU time over the compute
        // (a syscall each end; not in lockstep, which has no deadline and where two syscalls a
        // step cost a third of the step rate).
        let lockstep = state.header.flags & FLAG_LOCKSTEP != 0;
        let cpu_wake = if lockstep { 0 } else { thread_cpu_ns() };
        last_state_ns = t_wake;
        if state.header.flags & FLAG_END_OF_RUN != 0 {
            break "end of run";
        }
        wake_hist.record(t_wake.saturating_sub(state.header.publish_time_ns));
        if !state.is_finite() {
            rejected_states += 1;
            continue;
        }
        let k = state.header.seq;
        drain_refs(&mut refs)?;
        if refs.get(k).is_none() && asked_from.is_none_or(|a| a > k || k >= a + lead) {
            // Joined in flight, or fell out of the window: ask from this tick on.
            asked_from = Some(k);
            requested = k + lead;
            request(k, requested, 0)?;
        }
        if refs.get(k).is_none() && state.header.flags & FLAG_LOCKSTEP != 0 {
            // Lockstep is exact: wait for the planner rather than hold a reference.
            let since = monotonic_ns();
            while refs.get(k).is_none() {
                if ipc::termination_requested() {
                    break;
                }
                if monotonic_ns() - since > 5_000_000_000 {
                    bail!("the planner stopped publishing (no reference for tick {k} within 5 s)");
                }
                if ipc::wait_readable(ref_fd, Some(10_000_000)) == Wake::Ready {
                    ipc::drain(&ref_event);
                }
                drain_refs(&mut refs)?;
            }
        }
        let reference = match refs.get(k) {
            // A reference counts only for its own tick: same sequence number, same time.
            Some(r) if r.header.sim_time_ns == state.header.sim_time_ns => {
                last_ref = *r;
                tracking = true;
                last_ref
            }
            _ => {
                // Stale or missing reference: hover, no extrapolation: at the last reference
                // position, or where the vehicle is when this controller has none yet.
                held_references += 1;
                if tracking && !planner_gone_reported && t_wake - last_planner_check > 1_000_000_000
                {
                    last_planner_check = t_wake;
                    let a0 = thread_allocations();
                    let planner = ipc::peer(&cfg, "planner");
                    liveness_allocations += thread_allocations() - a0;
                    if planner != ipc::Peer::Alive {
                        planner_gone_reported = true;
                        eprintln!(
                            "controller-proc: the planner is gone at tick {k}: holding the last reference position ({:.3}, {:.3}, {:.3})",
                            last_ref.position[0], last_ref.position[1], last_ref.position[2]
                        );
                    }
                }
                let (position, psi) = if tracking {
                    (last_ref.position, last_ref.psi[0])
                } else {
                    (state.position, state.euler[2])
                };
                ReferenceSample {
                    header: state.header,
                    position,
                    psi: [psi, 0.0, 0.0],
                    ..ReferenceSample::default()
                }
            }
        };
        let out = law.compute(&state, &reference);
        let mut command = out.to_command(&state, &reference);
        command.state_received_ns = t_wake;
        let action = command_faults.before_publish(k);
        // The command's own sequence number, over the commands published (consecutive, so
        // recorders find a lost one; a command dropped by fault injection is not lost).
        command.header.seq = answered - command_faults.dropped;
        command.header.flags = state.header.flags & FLAG_LOCKSTEP;
        if out.saturation != 0 {
            saturated += 1;
        }
        command.header.version = version;
        command.compute_cpu_ns = if lockstep {
            0
        } else {
            thread_cpu_ns().saturating_sub(cpu_wake)
        };
        let t_pub = monotonic_ns();
        command.header.publish_time_ns = t_pub;
        if action != Action::Drop {
            if action == Action::Poison {
                command.u[0] = f64::NAN;
            }
            ipc::publish(&commands, command).map_err(|e| {
                ipc::name_stuck::<shared_types::ActuatorCommand>(
                    &node,
                    services::COMMAND,
                    ipc::COMMAND_BUFFER,
                    e,
                )
            })?;
            loans.set(loans.get() + 1);
            let _ = command_event.notify();
        }
        compute_hist.record(t_pub - t_wake);
        answered += 1;
        // Off the critical path: keep the planner ahead.
        if k + lead / 2 > requested {
            let from = requested;
            requested = k + lead;
            request(from, requested, 0)?;
        }
        if answered == WARMUP {
            heap_locked = realtime::settle_heap(cli.common.mlock);
            rss_start = realtime::rss_bytes();
            heap_start = (live_heap_bytes(), malloc_arena());
            fault_mark = realtime::thread_page_faults();
            alloc_mark = Some((
                thread_allocations() - liveness_allocations,
                loans.get(),
                answered,
            ));
        }
    };
    let faults = realtime::thread_page_faults();
    let arena_end = malloc_arena();
    // The steady state ends with the last state (what follows is shutdown).
    let steady = alloc_mark.map(|(a, l, n)| {
        (
            thread_allocations() - liveness_allocations - a,
            loans.get() - l,
            answered - n,
        )
    });
    if !lost_plant {
        // The run is over: the planner can go (after a lost plant it finds out for itself).
        let _ = request(0, 0, FLAG_END_OF_RUN);
    }
    let summary = serde_json::json!({
        "process": "controller",
        "outcome": outcome,
        "states_received": received,
        "state_gaps": gaps,
        "states_skipped": skipped,
        "states_rejected": rejected_states,
        "commands_sent": answered - command_faults.dropped,
        "commands_computed": answered,
        "fault_dropped_commands": command_faults.dropped,
        "fault_poisoned_commands": command_faults.poisoned,
        "held_references": held_references,
        "rejected_references": refs.rejected,
        "saturated_commands": saturated,
        "steady_allocations": steady.map(|s| s.0),
        "steady_loans": steady.map(|s| s.1),
        "steady_cycles": steady.map(|s| s.2),
        "steady_page_faults": steady.map(|_| serde_json::json!({ "minor": faults.0 - fault_mark.0, "major": faults.1 - fault_mark.1 })),
        "memory_lock": format!("{:?}", cli.common.mlock),
        "liveness_check_allocations": liveness_allocations,
        "rss_bytes": realtime::rss_bytes(),
        "peak_rss_bytes": realtime::peak_rss_bytes(),
        "rss_steady_start_bytes": rss_start,
        "heap": {
            "locked_bytes": heap_locked,
            "live_steady_start_bytes": heap_start.0,
            "live_bytes": live_heap_bytes(),
            "arena_steady_start_bytes": heap_start.1 .0,
            "arena_bytes": arena_end.0,
            "free_in_arena_bytes": arena_end.1,
        },
        "histograms": {
            "controller_wake": wake_hist.summary(),
            "controller_compute": compute_hist.summary(),
        },
    });
    write_outputs(
        &cli.common.out,
        "controller",
        &summary,
        &[&wake_hist, &compute_hist],
    )
    .context("writing controller outputs")?;
    eprintln!(
        "controller-proc: {outcome}: {answered} commands, {gaps} state gaps, {skipped} skipped"
    );
    if lost_plant {
        bail!(
            "the plant (plant-proc, prefix {}) is gone: its node died or left; restart it, or run with --wait-for-plant",
            cli.common.prefix
        );
    }
    Ok(())
}
