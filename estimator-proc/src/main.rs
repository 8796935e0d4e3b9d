//! `estimator-proc`: the state estimator between the plant and the controller.
//!
//! Parses the options, builds the fleet's filters ([`estimator::EstimatorNode`], started on
//! each vehicle's pad), wires them to iceoryx2 and hands them to the loop ([`run_loop`]): wake
//! on the sensor event, estimate every sensor sample in order, publish the estimate (for a
//! controller whose input is the estimate) and its status (for the plant's deadline
//! accounting). Then the report.

mod report;
mod run_loop;
mod stage;
mod wire;

use anyhow::{bail, Context, Result};
use clap::Parser;
use estimator::EstimatorNode;
use runtime::alloc::CountingAlloc;
use runtime::cli::CommonArgs;
use runtime::ipc;
use runtime::liveness::Watchdog;
use runtime::process;
use std::time::Duration;

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

/// The estimator process of quadsim: an error-state EKF per vehicle, fed by the plant's
/// sensor samples (`[sensors]`), publishing the estimated states (`[estimator]`).
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// Busy-poll for a sensor sample this many microseconds before blocking (0: event
    /// wake-ups only).
    #[arg(long, value_name = "US", default_value_t = 0)]
    poll_us: u64,
    /// Seconds without any sensor sample before concluding the plant is gone.
    #[arg(long, value_name = "SECONDS", default_value_t = 30.0)]
    plant_timeout: f64,
}

fn main() {
    process::main("estimator-proc", run);
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    let scenario = cli.common.scenario()?;
    if !scenario.sensors.enabled {
        bail!(
            "the scenario has no sensors: set [sensors] enabled = true (and [estimator] enabled = true) to run an estimator"
        );
    }
    let initial = plant::node::initial_states(&scenario).context("placing the fleet")?;
    let node = EstimatorNode::new(&scenario, &initial).context("building the estimator")?;
    let vehicles = scenario.fleet.vehicles;
    let mut stage = stage::Stage::new(node, vehicles, cli.common.version());

    let cfg = ipc::config(&cli.common.prefix, cli.common.delivery())?;
    let ipc_node = ipc::node(&cfg, "estimator")?;
    let mut ports = wire::open(&ipc_node, vehicles)?;
    process::go_live("estimator-proc", &cli.common)?;
    let plant = Watchdog::start(
        cfg.clone(),
        "plant",
        cli.common.core,
        Duration::from_millis(200),
    )?;
    let options = run_loop::Options {
        prefix: cli.common.prefix.clone(),
        poll_ns: cli.poll_us * 1000,
        plant_timeout: Duration::from_secs_f64(cli.plant_timeout),
    };
    let run = run_loop::run(&mut stage, &mut ports, &plant, &options);
    plant.stop();
    let fields = report::fields(&stage, &run, cli.common.mlock);
    process::write_report(
        &cli.common.out,
        "estimator",
        fields,
        &[&run.wake, &run.compute],
    )?;
    let c = stage.counts();
    eprintln!(
        "estimator-proc: {}: {} estimates, {} sensor gaps, {} non-finite readings",
        report::outcome(&run),
        c.estimates_published,
        c.sensor_gaps,
        c.non_finite_readings
    );
    match run.end {
        Ok(run_loop::End::PlantGone) => bail!(
            "the plant (plant-proc, prefix {}) is gone: its node died or left",
            cli.common.prefix
        ),
        Ok(_) => Ok(()),
        Err(e) => Err(e.into()),
    }
}
