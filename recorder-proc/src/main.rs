//! `quadsim-recorder`: writes every state, command, reference and cycle report of a run (and,
//! with `[sensors]` and `[estimator]`, every sensor sample, estimate and estimator status) to
//! one MCAP file, in its own process, off the 1 kHz path.
//!
//! It subscribes with buffers large enough for a stall of the host (1 s of states and cycle
//! reports, 2048 references, 256 commands), drains them every `--poll-ms`, checks every topic's
//! sequence numbers and records any gap as a `/quadsim/gap` message. Chunks are flushed at least
//! every `--flush-ms`; SIGINT/SIGTERM finish the file properly. A recorder killed with SIGKILL
//! leaves the flushed chunks readable by a streaming reader (`tests/validate_mcap.py
//! --allow-unfinished`, or `quadsim log export` which reads sequentially).

use anyhow::{bail, Context, Result};
use args::Cli;
use clap::Parser;
use planner::Planner;
use runtime::{ipc, process};

mod args;
mod report;
mod run_loop;
mod wire;

/// Counts the heap the recorder holds, so that its report proves a long run does not leak.
#[global_allocator]
static ALLOC: runtime::alloc::CountingAlloc = runtime::alloc::CountingAlloc;

fn main() {
    process::main("quadsim-recorder", run);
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
    let contents = flightlog::Contents::of(&scenario);
    let ports = wire::open(&node, vehicles, contents)?;

    let path = cli.common.out.join(&cli.mcap);
    let fleet_every = args::fleet_log_every(cli.fleet_log_every, vehicles, cli.common.lockstep);
    let segment_seconds = cli
        .segment_seconds
        .unwrap_or_else(|| flightlog::default_segment_seconds(scenario.fleet.vehicles));
    let run_info = report::run_info(&cli.common.prefix, &scenario, segment_seconds, fleet_every);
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
    let mut live = live_address
        .map(|addr| wire::start_live(addr, decimation, cli.common.core))
        .transpose()?;
    let log = segments.create(contents, live.as_mut().and_then(|l| l.tap()))?;
    process::go_live("quadsim-recorder", &cli.common)?;
    let buffers = ipc::Buffers::for_fleet(vehicles);
    let options = run_loop::Options {
        // Lockstep: the loop waits for this recorder when one of its buffers is full, so it
        // drains them every 200 us (a 256-command buffer lasts about 1 ms at lockstep speed).
        poll_ns: if cli.common.lockstep {
            200_000
        } else {
            args::real_time_poll_ms(cli.poll_ms, &buffers) * 1_000_000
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
    let fields = report::fields(
        outcome,
        &run.pairing,
        run.last_sim_time_ns,
        &segments,
        counts,
        live.clone(),
    );
    process::write_report(&cli.common.out, "recorder", fields, &[])?;
    let estimation = if contents.sensors || contents.estimator {
        format!(
            ", {} sensor samples, {} estimates, {} estimator statuses",
            counts.sensors, counts.estimates, counts.estimate_statuses
        )
    } else {
        String::new()
    };
    eprintln!(
        "quadsim-recorder: {outcome}: {} states, {} commands, {} references{estimation}, {} gaps ({} samples missing) in {}",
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
