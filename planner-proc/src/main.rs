//! `planner-proc`: publishes the slalom reference ahead of the controller over iceoryx2.
//!
//! Never on the critical path: the controller asks for a horizon (a `ReferenceRequest`) a few
//! times a second and the [`planner::node::PlannerNode`] publishes every tick's sample up to it.

use anyhow::{bail, Context, Result};
use clap::Parser;
use planner::node::{Next, PlannerNode};
use runtime::alloc::CountingAlloc;
use runtime::cli::CommonArgs;
use runtime::clock::monotonic_ns;
use runtime::ipc::{self, Wake};
use runtime::liveness::Watchdog;
use runtime::process;
use std::time::Duration;

mod report;
mod wire;

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

/// The reference planner process of quadsim.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// Refuse to start when any live quadsim process already uses this prefix (the launch script
    /// passes it: a second launch under a prefix in use is refused).
    #[arg(long)]
    exclusive: bool,
    /// When the plant dies, wait for a new one instead of exiting.
    #[arg(long)]
    wait_for_plant: bool,
    /// Seconds to wait for requests before giving up on a silent controller.
    #[arg(long, value_name = "SECONDS", default_value_t = 30.0)]
    idle_timeout: f64,
}

fn main() {
    process::main("planner-proc", run);
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    let scenario = cli.common.scenario()?;
    let mut node = PlannerNode::new(&scenario).context("planning the reference")?;
    let cfg = ipc::config(&cli.common.prefix, cli.common.delivery())?;
    if cli.exclusive {
        wire::refuse_prefix_in_use(&cfg, &cli.common.prefix)?;
    }
    let ipc_node = ipc::node(&cfg, "planner")?;
    let wire::Ports {
        mut references,
        requests,
        request_event,
    } = wire::open(&ipc_node, scenario.fleet.vehicles)?;
    let fd = ipc::listener_fd(&request_event);
    let c = node.planner().clearance();
    eprintln!(
        "planner-proc: f_ref = {:.6} cycles/m, A_ref = {} m, closest tree clearance {:.3} m (required {:.3} m)",
        node.planner().slalom().frequency(),
        node.planner().slalom().amplitude(),
        c.min_clearance(),
        c.required
    );
    let min_clearance = c.min_clearance();
    process::go_live("planner-proc", &cli.common)?;
    // The plant left or died: the flight is over. A controller that dies may be restarted in
    // flight, so the planner waits for one (--idle-timeout).
    let plant = Watchdog::start(
        cfg.clone(),
        "plant",
        cli.common.core,
        Duration::from_millis(200),
    )?;
    let version = cli.common.version();
    let idle_ns = (cli.idle_timeout * 1e9) as u64;
    let mut idle_since = monotonic_ns();
    let outcome = loop {
        let _: Wake = ipc::wait_readable(fd, Some(100_000_000));
        if ipc::termination_requested() {
            break "interrupted";
        }
        ipc::drain(&request_event);
        let mut end = false;
        while let Some(sample) = requests
            .receive()
            .map_err(|e| anyhow::anyhow!("receiving requests: {e:?}"))?
        {
            idle_since = monotonic_ns();
            for req in sample.payload() {
                end |= node.on_request(req)?;
            }
        }
        let mut any = false;
        while let Some(next) = node.next(version) {
            if let Next::Publish(mut sample) = next? {
                sample.header.publish_time_ns = monotonic_ns();
                references.publish(&[sample])?;
            }
            any = true;
        }
        if any {
            references.notify();
        }
        if end {
            break "end of run";
        }
        if plant.gone() && !cli.wait_for_plant {
            break "the plant is gone";
        }
        if monotonic_ns().saturating_sub(idle_since) > idle_ns {
            bail!("no request from the controller for {} s; is controller-proc running with --prefix {}?", cli.idle_timeout, cli.common.prefix);
        }
    };
    let fields = report::fields(&node, outcome, min_clearance);
    process::write_report(&cli.common.out, "planner", fields, &[])?;
    eprintln!(
        "planner-proc: {outcome}: published {} samples for {} requests",
        node.published(),
        node.requests()
    );
    if outcome == "the plant is gone" {
        bail!(
            "the plant (plant-proc, prefix {}) is gone: its node died or left; run with --wait-for-plant to wait for a new one",
            cli.common.prefix
        );
    }
    Ok(())
}
