//! `planner-proc`: publishes the slalom reference ahead of the controller over iceoryx2.
//!
//! Never on the critical path: the controller asks for a horizon (a [`ReferenceRequest`]) a few
//! times a second and the planner publishes every tick's sample up to it.

use anyhow::{bail, Context, Result};
use clap::Parser;
use planner::Planner;
use shared_types::rt::alloc::CountingAlloc;
use shared_types::rt::cli::{write_outputs, CommonArgs};
use shared_types::rt::clock::monotonic_ns;
use shared_types::rt::faults::{Action, Injector};
use shared_types::rt::ipc::{self, Wake};
use shared_types::rt::realtime;
use shared_types::{
    services, Finite, ReferenceRequest, ReferenceSample, CONTRACT_VERSION, FLAG_END_OF_RUN,
};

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
    ipc::quiet_logs();
    ipc::install_termination_handler();
    if let Err(e) = run() {
        eprintln!(
            "planner-proc: error: {}",
            shared_types::rt::cli::error_text(e.as_ref())
        );
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    let scenario = cli.common.scenario()?;
    let planner = Planner::from_scenario(&scenario).context("planning the reference")?;
    let dt = scenario.plant.dt;
    let last_tick = scenario.ticks();

    let cfg = ipc::config(&cli.common.prefix, cli.common.delivery())?;
    if cli.exclusive {
        let (alive, cleaned) = ipc::live_nodes(&cfg)?;
        if cleaned > 0 {
            eprintln!(
                "planner-proc: cleaned up {cleaned} dead node(s) of an earlier run under prefix {}",
                cli.common.prefix
            );
        }
        if !alive.is_empty() {
            bail!(
                "prefix {} is in use by running processes ({}); stop that run or choose another --prefix",
                cli.common.prefix,
                alive.join(", ")
            );
        }
    }
    let node = ipc::node(&cfg, "planner")?;
    let publisher =
        ipc::publisher::<ReferenceSample>(&node, services::REFERENCE, ipc::REFERENCE_BUFFER)?;
    let published_event = ipc::notifier(&node, services::REFERENCE_EVENT)?;
    let requests = ipc::subscriber::<ReferenceRequest>(
        &node,
        services::REFERENCE_REQUEST,
        ipc::REQUEST_BUFFER,
        ipc::REQUEST_BUFFER,
    )?;
    let request_event = ipc::listener(&node, services::REFERENCE_REQUEST_EVENT)?;
    let fd = ipc::listener_fd(&request_event);

    for w in realtime::apply(&cli.common.rt_settings()) {
        eprintln!("planner-proc: warning: {w}");
    }
    let c = planner.clearance();
    eprintln!(
        "planner-proc: f_ref = {:.6} cycles/m, A_ref = {} m, closest tree clearance {:.3} m (required {:.3} m)",
        planner.slalom().frequency(),
        planner.slalom().amplitude(),
        c.min_clearance(),
        c.required
    );
    ipc::signal_ready(cli.common.ready_file.as_deref(), "planner ready")
        .context("readiness file")?;

    let mut next: u64 = 0;
    let mut horizon: u64 = 0;
    let mut request_count: u64 = 0;
    let mut idle_since = monotonic_ns();
    let version = cli.common.version();
    let mut faults = Injector::new(&scenario.faults.reference);
    let mut last_peer_check = 0u64;
    let mut published: u64 = 0;
    let mut plant_seen = false;
    let mut lost_plant = false;
    let idle_ns = (cli.idle_timeout * 1e9) as u64;
    let outcome = loop {
        match ipc::wait_readable(fd, Some(100_000_000)) {
            Wake::Interrupted if ipc::termination_requested() => break "interrupted",
            _ if ipc::termination_requested() => break "interrupted",
            _ => {}
        }
        ipc::drain(&request_event);
        let mut end = false;
        while let Some(req) = requests.receive().context("receiving requests")? {
            let req = *req;
            if req.header.version != CONTRACT_VERSION {
                bail!(
                    "a request came from a controller built with contract v{}, this planner has v{}; rebuild all three binaries",
                    req.header.version,
                    CONTRACT_VERSION
                );
            }
            request_count += 1;
            idle_since = monotonic_ns();
            if req.header.flags & FLAG_END_OF_RUN != 0 {
                end = true;
                continue;
            }
            let wanted = req.horizon.min(last_tick + 1);
            if req.from < next {
                // A controller that joined in flight: publish its window again.
                next = req.from;
                horizon = wanted;
            } else {
                // Ticks before `from` are past for the controller (e.g. after a planner restart).
                next = req.from.min(wanted);
                horizon = horizon.max(wanted);
            }
        }
        let mut any = false;
        while next < horizon {
            let mut sample = planner.sample(next, dt);
            if !sample.is_finite() {
                bail!("reference sample {next} is not finite; refusing to publish it");
            }
            sample.header.version = version;
            let action = faults.before_publish(next);
            if action == Action::Poison {
                sample.snap = [f64::NAN; 3];
            }
            sample.header.publish_time_ns = monotonic_ns();
            if action != Action::Drop {
                ipc::publish(&publisher, sample).map_err(|e| {
                    ipc::name_stuck::<ReferenceSample>(
                        &node,
                        services::REFERENCE,
                        ipc::REFERENCE_BUFFER,
                        e,
                    )
                })?;
                published += 1;
            }
            next += 1;
            any = true;
        }
        if any {
            let _ = published_event.notify();
        }
        if end {
            break "end of run";
        }
        // The plant left or died (iceoryx2's node registry): the flight is over. A controller
        // that dies may be restarted in flight, so the planner waits for one (--idle-timeout).
        if monotonic_ns().saturating_sub(last_peer_check) > 200_000_000 {
            last_peer_check = monotonic_ns();
            match ipc::peer(&cfg, "plant") {
                ipc::Peer::Alive => plant_seen = true,
                _ if plant_seen && !cli.wait_for_plant => {
                    lost_plant = true;
                    break "the plant is gone";
                }
                _ => {}
            }
        }
        if monotonic_ns().saturating_sub(idle_since) > idle_ns {
            bail!("no request from the controller for {} s; is controller-proc running with --prefix {}?", cli.idle_timeout, cli.common.prefix);
        }
    };
    let summary = serde_json::json!({
        "process": "planner",
        "outcome": outcome,
        "published": published,
        "next_tick": next,
        "requests": request_count,
        "f_ref": planner.slalom().frequency(),
        "min_clearance_m": c.min_clearance(),
        "rss_bytes": realtime::rss_bytes(),
        "peak_rss_bytes": realtime::peak_rss_bytes(),
    });
    write_outputs(&cli.common.out, "planner", &summary, &[]).context("writing planner outputs")?;
    eprintln!(
        "planner-proc: {outcome}: published {published} samples for {request_count} requests"
    );
    if lost_plant {
        bail!(
            "the plant (plant-proc, prefix {}) is gone: its node died or left; run with --wait-for-plant to wait for a new one",
            cli.common.prefix
        );
    }
    Ok(())
}
