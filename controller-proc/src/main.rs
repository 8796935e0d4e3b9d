//! `controller-proc`: answers every state sample with the backstepping command over iceoryx2.
//!
//! Parses the options, wires the [`controller::node::ControllerNode`] to iceoryx2 and hands it
//! to the loop ([`run_loop`]): wake on the state event, answer the newest state with the
//! reference of its tick, keep the planner ahead. Then the report.

mod report;
mod run_loop;
mod wire;

use anyhow::{bail, Context, Result};
use clap::Parser;
use runtime::alloc::CountingAlloc;
use runtime::cli::CommonArgs;
use runtime::ipc;
use runtime::liveness::Watchdog;
use runtime::process;
use std::time::Duration;

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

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
    process::main("controller-proc", run);
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    let scenario = cli.common.scenario()?;
    let mut node = controller::fleet_from_scenario(&scenario).context("building the controller")?;
    let vehicles = node.vehicles();
    // The references used are for a log in the same process (quadsim sim): not kept here.
    node.keep_references(false);
    let lead = scenario.planner.lead_ticks as usize;

    let cfg = ipc::config(&cli.common.prefix, cli.common.delivery())?;
    let ipc_node = ipc::node(&cfg, "controller")?;
    let estimate = scenario.estimator.feeds_controller();
    let mut ports = wire::open(&ipc_node, &cli.common, vehicles, lead, estimate)?;
    if !wire::start_up(
        &mut ports,
        &mut node,
        cli.startup_timeout,
        &cli.common.prefix,
    )? {
        return Ok(());
    }
    process::go_live("controller-proc", &cli.common)?;
    let watch = run_loop::Watch {
        plant: Watchdog::start(
            cfg.clone(),
            "plant",
            cli.common.core,
            Duration::from_millis(200),
        )?,
        planner: Watchdog::start(
            cfg.clone(),
            "planner",
            cli.common.core,
            Duration::from_secs(1),
        )?,
    };
    let options = run_loop::Options {
        prefix: cli.common.prefix.clone(),
        poll_ns: cli.poll_us * 1000,
        wait_for_plant: cli.wait_for_plant,
        plant_timeout: Duration::from_secs_f64(cli.plant_timeout),
        mlock: cli.common.mlock,
    };
    let run = run_loop::run(&mut node, &mut ports, &watch, &options);
    if !matches!(run.end, Ok(run_loop::End::PlantGone)) {
        // The run is over: the planner can go (after a lost plant it finds out for itself).
        let _ = ports.end_of_run();
    }
    let outcome = report::outcome(&run);
    let fields = report::fields(
        &node,
        &run,
        cli.common.mlock,
        ports.crew.threads(),
        estimate,
    );
    process::write_report(
        &cli.common.out,
        "controller",
        fields,
        &[&run.wake, &run.compute],
    )?;
    let c = node.counts();
    eprintln!(
        "controller-proc: {outcome}: {} commands, {} state gaps, {} skipped",
        c.commands_computed, c.state_gaps, c.states_skipped
    );
    match run.end {
        Ok(run_loop::End::PlantGone) => bail!(
            "the plant (plant-proc, prefix {}) is gone: its node died or left; restart it, or run with --wait-for-plant",
            cli.common.prefix
        ),
        Ok(_) => Ok(()),
        Err(e) => Err(e.into()),
    }
}
