//! `plant-proc`: the simulated quadrotor, owner of the clock.
//!
//! Parses the options, wires the [`plant::node::PlantNode`] to iceoryx2 and hands it to the
//! loop ([`run_loop`]): state k out each tick, the command answering it due at the next tick
//! (absolute deadlines on CLOCK_MONOTONIC), in lockstep awaited instead. Then the report.

mod args;
mod report;
mod run_loop;
mod trajectory_writer;
mod wire;

use anyhow::{Context, Result};
use args::Cli;
use clap::Parser;
use plant::node::PlantNode;
use runtime::alloc::CountingAlloc;
use runtime::ipc;
use runtime::liveness::Watchdog;
use runtime::{process, realtime};
use shared_types::trajectory::TrajectoryFormat;
use std::sync::Arc;
use std::time::Duration;
use trajectory_writer::{Live, TrajectoryWriter};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

fn main() {
    process::main("plant-proc", run);
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    let scenario = cli.common.scenario()?;
    let lockstep = cli.common.lockstep;
    let settings = cli.settings();
    let node = PlantNode::new(&scenario, settings).context("building the plant")?;
    let vehicles = node.vehicles();
    std::fs::create_dir_all(&cli.common.out)
        .with_context(|| format!("cannot create output folder {}", cli.common.out.display()))?;

    let cfg = ipc::config(&cli.common.prefix, cli.common.delivery())?;
    let ipc_node = ipc::node(&cfg, "plant")?;
    let mut ports = wire::open(&ipc_node, &cli, vehicles, scenario.sensors.enabled)?;
    if !wire::wait_for_controller(&ipc_node, &ports, &cli, vehicles)? {
        return Ok(());
    }

    // The cycle reports are for recorders (and a bridge to a remote one), which subscribe
    // before the plant starts: with none, they are not written at all.
    let (cycle_readers, _) = ports.cycles.peers()?;
    if cycle_readers == 0 {
        eprintln!("plant-proc: no subscriber of the cycle reports: they are not written");
    }
    let live = Arc::new(Live::default());
    let trees =
        planner::Planner::from_scenario(&scenario).context("planning the scene for the metrics")?;
    let specs = scenario
        .vehicle_specs()
        .context("expanding the fleet for the metrics")?;
    // Each vehicle's metrics (its clearance of the trees) are the node's, every tick.
    let mut node = node.with_trees(&trees.geometry().trees);
    node.set_cycle_reports(cycle_readers > 0);
    let format = cli
        .trajectory_format
        .unwrap_or_else(|| TrajectoryFormat::default_for(vehicles));
    let path = cli.common.out.join(format.file_name());
    let sink = match cli.no_trajectory {
        true => None,
        false => Some(
            flightlog::trajectory::create(format, &path, vehicles)
                .with_context(|| format!("cannot create {}", path.display()))?,
        ),
    };
    let status_line = cli.status_line();
    let mut trajectory_writer = TrajectoryWriter::start(
        sink,
        trajectory_writer::ring_capacity(vehicles as usize),
        node.ticks(),
        vehicles as usize,
        live.clone(),
        status_line,
    )
    .context("starting the trajectory thread")?;
    let warnings = process::go_live("plant-proc", &cli.common)?;
    // Every 20 ms in real time (a dead controller's misses are then told apart within 20
    // cycles); in lockstep the loop waits for each command with its own timeout and the
    // watchdog only labels misses, so it looks rarely (docs/BENCHMARKS.md: its cost).
    let period = Duration::from_millis(if lockstep { 250 } else { 20 });
    let watchdog = Watchdog::start(cfg.clone(), "controller", cli.common.core, period)?;
    let options = run_loop::Options {
        lockstep,
        poll_ns: cli.poll_us * 1000,
        command_timeout: Duration::from_secs_f64(cli.command_timeout),
        version: cli.common.version(),
    };
    let steal_start = realtime::steal_ms();
    let run = run_loop::run(
        &mut node,
        &mut ports,
        &mut trajectory_writer,
        &live,
        &watchdog,
        &options,
    );
    watchdog.stop();
    let csv_rows = report::TrajectoryRows {
        dropped: trajectory_writer.dropped(),
        waits: trajectory_writer.waits(),
    };
    let written = trajectory_writer
        .finish()
        .with_context(|| format!("writing {}", path.display()))?;
    let metrics = node.metrics();
    let fleet = plant::outcomes::fleet_report(
        &node,
        &scenario,
        &specs,
        &metrics,
        &node.separation(),
        &cli.common.out,
    )
    .context("writing outcomes.csv")?;
    let fields = report::fields(&report::Inputs {
        node: &node,
        run: &run,
        rows: written.rows,
        trajectory: (!cli.no_trajectory).then_some(format),
        csv: csv_rows,
        metrics: metrics[0],
        fleet,
        steal_start,
        warnings,
        cli_late_policy: settings.late_policy,
        stall_threshold_us: cli.stall_threshold_us,
        mlock: cli.common.mlock,
        threads: ports.crew.threads(),
    });
    process::write_report(&cli.common.out, "plant", fields, &run.histograms.all())?;
    eprintln!("plant-proc: {}", report::line(&node, &run));
    if let Some(f) = run.failure {
        return Err(f.into());
    }
    Ok(())
}
