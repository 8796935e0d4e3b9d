//! `quadsim-recorder`: writes every state, command, reference and cycle report of a run to one
//! MCAP file, in its own process, off the 1 kHz path.
//!
//! It subscribes with buffers large enough for a stall of the host (1 s of states and cycle
//! reports, 2048 references, 256 commands), drains them every `--poll-ms`, checks every topic's
//! sequence numbers and records any gap as a `/quadsim/gap` message. Chunks are flushed at least
//! every `--flush-ms`; SIGINT/SIGTERM finish the file properly. A recorder killed with SIGKILL
//! leaves the flushed chunks readable by a streaming reader (`tests/validate_mcap.py
//! --allow-unfinished`, or `quadsim log export` which reads sequentially).

use anyhow::{bail, Context, Result};
use clap::Parser;
use planner::Planner;
use runtime::cli::CommonArgs;
use runtime::{ipc, process};
use shared_types::{services, CONTRACT_VERSION};

mod run_loop;

/// Counts the heap the recorder holds, so that its report proves a long run does not leak.
#[global_allocator]
static ALLOC: runtime::alloc::CountingAlloc = runtime::alloc::CountingAlloc;

/// The flight recorder of quadsim (one MCAP file per run).
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// File name of the log inside --out.
    #[arg(long, value_name = "NAME", default_value = "flight.mcap")]
    mcap: String,
    /// Drain the subscriptions every this many milliseconds, at most: a large fleet's
    /// subscriber buffers hold fewer ticks (runtime::ipc::Buffers::for_fleet), and the recorder
    /// drains them at least 8 times per buffer length (every 2 ms for 1000 vehicles).
    #[arg(long, value_name = "MS", default_value_t = 10)]
    poll_ms: u64,
    /// Close and flush the open chunk at least every this many milliseconds.
    #[arg(long, value_name = "MS", default_value_t = 500)]
    flush_ms: u64,
    /// Length of one log segment, seconds of simulated time (0: one file). A long run's log is a
    /// series of complete MCAP files, flight.mcap, flight.001.mcap, ..., each with its own
    /// summary and index, so that the recorder's memory stays flat for any run length and a
    /// crash loses at most the open segment's index. `quadsim log` reads them as one. Default:
    /// 600 s, shorter for a fleet of more than 100 vehicles (flightlog::
    /// default_segment_seconds), whose chunks come faster.
    #[arg(long, value_name = "SECONDS")]
    segment_seconds: Option<f64>,
    /// A fleet's states, commands and cycle reports are logged every K ticks (the last state
    /// always); the ticks between are received, sequence-checked and counted as `decimated`,
    /// not as lost. 0 (default): every tick in lockstep and for up to 100 vehicles; in real time
    /// a larger fleet keeps one tick in ceil(N / 100), about 100 000 vehicle entries per second
    /// and topic, what this recorder sustains on two CPUs beside the loop (docs/FLEET.md). The
    /// plant's metrics and outcomes.csv always see every tick.
    #[arg(long, value_name = "K", default_value_t = 0)]
    fleet_log_every: u64,
    /// Seconds without any new sample, after the first, before the run is taken as over.
    #[arg(long, value_name = "SECONDS", default_value_t = 10.0)]
    idle_timeout: f64,
    /// Serve the live view on this address (IP:PORT, e.g. 127.0.0.1:8765; port 0: any free
    /// port): the flight log's topics over the Foxglove WebSocket protocol (subprotocol
    /// foxglove.sdk.v1), for Foxglove or any client of that protocol (docs/LIVE.md).
    #[arg(long, value_name = "ADDR")]
    live: Option<String>,
    /// The live view sends the per-tick topics (state, /tf, command, tracking error, cycle,
    /// the fleet topics) and the references every this many ticks (10: 100 Hz of a 1 kHz run;
    /// 1: every sample). The file keeps every message.
    #[arg(long, value_name = "TICKS", default_value_t = 10)]
    live_every: u64,
}

fn main() {
    process::main("quadsim-recorder", run);
}

/// Vehicle entries per tick and topic a real-time fleet log keeps by default (100 000 per
/// second at 1 kHz).
const FLEET_LOG_ENTRIES_PER_TICK: u64 = 100;

/// The fleet log's tick step: `asked`, or by default (0) every tick in lockstep and for up to
/// [`FLEET_LOG_ENTRIES_PER_TICK`] vehicles, one tick in ceil(N / 100) for a larger real-time fleet.
fn fleet_log_every(asked: u64, vehicles: u32, lockstep: bool) -> u64 {
    match asked {
        0 if lockstep => 1,
        0 => u64::from(vehicles)
            .div_ceil(FLEET_LOG_ENTRIES_PER_TICK)
            .max(1),
        k => k,
    }
}

/// The drain period in real time: `poll_ms`, or less when a subscriber buffer of the state,
/// command or cycle service holds fewer than 8 periods of ticks (a tick is 1 ms), so that a late
/// wake-up or a long drain does not overflow it; never under 1 ms.
fn real_time_poll_ms(poll_ms: u64, buffers: &ipc::Buffers) -> u64 {
    let ticks = buffers.state.min(buffers.command).min(buffers.cycle) as u64;
    poll_ms.min(ticks / 8).max(1)
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    // The live view's options are checked before anything starts.
    let decimation = recorder::live::Decimation::new(cli.live_every)?;
    let live_address = cli
        .live
        .as_deref()
        .map(recorder::live::parse_address)
        .transpose()?;
    let scenario = cli.common.scenario()?;
    let planner = Planner::from_scenario(&scenario).context("planning the scene for the log")?;
    std::fs::create_dir_all(&cli.common.out)
        .with_context(|| format!("cannot create output folder {}", cli.common.out.display()))?;

    let cfg = ipc::config(&cli.common.prefix, cli.common.delivery())?;
    let node = ipc::node(&cfg, "recorder")?;
    let vehicles = scenario.fleet.vehicles;
    let b = ipc::Buffers::for_fleet(vehicles);
    let ports = run_loop::Ports {
        states: ipc::subscriber(&node, services::STATE, b.state, b.state, vehicles)?,
        commands: ipc::subscriber(&node, services::COMMAND, b.command, b.command, vehicles)?,
        references: ipc::subscriber(
            &node,
            services::REFERENCE,
            b.reference,
            b.reference,
            vehicles,
        )?,
        cycles: ipc::subscriber(&node, services::CYCLE, b.cycle, b.cycle, vehicles)?,
        vehicles,
    };

    let path = cli.common.out.join(&cli.mcap);
    let fleet_every = fleet_log_every(cli.fleet_log_every, vehicles, cli.common.lockstep);
    let segment_seconds = cli
        .segment_seconds
        .unwrap_or_else(|| flightlog::default_segment_seconds(scenario.fleet.vehicles));
    let run_info = serde_json::json!({
        "mode": "recorded",
        "prefix": cli.common.prefix,
        "scenario": serde_json::to_value(&scenario)?,
        "contract_version": CONTRACT_VERSION,
        "segment": 0,
        "segment_seconds": segment_seconds,
        "fleet_log_every": fleet_every,
    });
    if !(segment_seconds >= 0.0 && segment_seconds.is_finite()) {
        bail!(
            "--segment-seconds {segment_seconds} is invalid: give a number of seconds >= 0 (0: one file)"
        );
    }
    let mut segments = run_loop::Segments::new(
        &planner,
        path.clone(),
        run_info,
        scenario.run.duration,
        segment_seconds,
    );
    let mut live = match live_address {
        None => None,
        Some(addr) => {
            // The server's threads are started on the recorder's CPU, before the recorder's
            // thread takes its real-time priority: they keep the normal priority, below the
            // file's writing whenever SCHED_FIFO is granted (launch.sh as root: --fifo 10).
            let placement = runtime::realtime::RtSettings {
                core: cli.common.core,
                ..Default::default()
            };
            for w in runtime::realtime::apply(&placement) {
                eprintln!("quadsim-recorder: warning: {w}");
            }
            let server = recorder::live::LiveServer::start(addr, decimation)?;
            eprintln!(
                "quadsim-recorder: live view on ws://{} (per-tick topics every {} ticks)",
                server.address(),
                decimation.every()
            );
            Some(server)
        }
    };
    let log = segments.create(vehicles, live.as_mut().and_then(|l| l.tap()))?;
    process::go_live("quadsim-recorder", &cli.common)?;
    let options = run_loop::Options {
        // Lockstep: the loop waits for this recorder when one of its buffers is full, so it
        // drains them every 200 us (a 256-command buffer lasts about 1 ms at lockstep speed).
        poll_ns: if cli.common.lockstep {
            200_000
        } else {
            real_time_poll_ms(cli.poll_ms, &b) * 1_000_000
        },
        flush_ns: cli.flush_ms * 1_000_000,
        idle_ns: (cli.idle_timeout * 1e9) as u64,
        fleet_every,
    };
    let run = run_loop::run(&ports, log, &mut segments, &options)?;
    segments.finish()?;
    let outcome = run.outcome;
    let counts = run
        .log
        .finish()
        .with_context(|| format!("finishing {}", path.display()))?;
    let live = live.map(recorder::live::LiveServer::finish);
    let summary = serde_json::json!({
        "outcome": outcome,
        "file": path.display().to_string(),
        "segments": segments.files,
        "longest_segment_roll_ms": segments.longest_roll_ns as f64 * 1e-6,
        "segment_seconds": segment_seconds,
        "fleet_log_every": fleet_every,
        "messages": counts,
        // On-time cycles whose applied command is not in the log (recorder::pairing).
        "unlogged_commands": run.pairing.unlogged_commands(),
        "last_sim_time_s": run.last_sim_time_ns as f64 * 1e-9,
        "live": live,
        "heap": {
            "live_at_rolls_bytes": segments.live_heap_at_rolls,
            "live_bytes": runtime::alloc::live_heap_bytes(),
        },
    });
    process::write_report(&cli.common.out, "recorder", summary, &[])?;
    eprintln!(
        "quadsim-recorder: {outcome}: {} states, {} commands, {} references, {} gaps ({} samples missing) in {}",
        counts.states, counts.commands, counts.references, counts.gaps, counts.missing,
        path.display()
    );
    if let Some(live) = &live {
        eprintln!(
            "quadsim-recorder: live view {}: {} connections, {} messages dropped for the live view (none for the file)",
            live.address, live.connections, live.dropped
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_large_real_time_fleet_log_is_decimated_by_default_and_lockstep_never() {
        assert_eq!(fleet_log_every(0, 1, false), 1);
        assert_eq!(fleet_log_every(0, 100, false), 1);
        assert_eq!(fleet_log_every(0, 101, false), 2);
        assert_eq!(fleet_log_every(0, 1000, false), 10);
        assert_eq!(fleet_log_every(0, 1000, true), 1);
        assert_eq!(fleet_log_every(3, 1000, true), 3);
        assert_eq!(fleet_log_every(1, 1000, false), 1);
    }

    #[test]
    fn the_poll_period_shrinks_with_the_buffers_of_a_large_fleet() {
        // One vehicle: buffers of 256 ticks or more, the period asked for.
        assert_eq!(real_time_poll_ms(10, &ipc::Buffers::for_fleet(1)), 10);
        assert_eq!(real_time_poll_ms(0, &ipc::Buffers::for_fleet(1)), 1);
        // 1000 vehicles: 16-tick buffers, drained every 2 ms.
        let b = ipc::Buffers::for_fleet(1000);
        assert_eq!(b.state.min(b.command).min(b.cycle), 16);
        assert_eq!(real_time_poll_ms(10, &b), 2);
        assert_eq!(real_time_poll_ms(1, &b), 1);
    }
}
