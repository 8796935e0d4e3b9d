//! `quadsim-bridge`: one per host of a run spread over two hosts. Forwards the run's services
//! between this host's iceoryx2 (prefix `--prefix`) and Zenoh (keys `quadsim/<run>/...`), both
//! directions, as the contract's fixed-layout bytes; checks the peer bridge's contract version,
//! entry layouts, fleet size and mode before anything flows; mirrors the liveness of the
//! processes of the other host as iceoryx2 nodes of their names (the watchdogs of the plant,
//! the controller and the planner look their peers up by name); injects link faults on demand.
//! The forwarding engine is the library's [`bridge::link`]; this is its command line.

use anyhow::{bail, Context, Result};
use bridge::link::{open_session, Link, LinkSettings};
use bridge::{others, parse_here, parse_services, role_names, Hello, LinkFaults, Service};
use clap::Parser;
use runtime::{cli::CommonArgs, ipc, process, realtime};

/// The bridge of one host of a quadsim run spread over two hosts (controller, planner or
/// recorder on another host than the plant), over Zenoh.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// The processes of this host, comma-separated: plant, controller, planner, recorder.
    #[arg(long, value_name = "LIST")]
    here: String,
    /// The processes of the other host (default: every process not in --here; a run
    /// without recorder says so here, and nothing is forwarded for it).
    #[arg(long, value_name = "LIST")]
    there: Option<String>,
    /// Name of the run on Zenoh (keys quadsim/RUN/...): the same on both hosts; default: --prefix.
    #[arg(long, value_name = "RUN")]
    run: Option<String>,
    /// Zenoh endpoint to listen on, e.g. tcp/10.77.0.1:7447 (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Zenoh endpoint of the peer bridge to connect to, e.g. tcp/10.77.0.1:7447 (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// Seconds to wait for the peer bridge's hello.
    #[arg(long, value_name = "SECONDS", default_value_t = 30.0)]
    peer_timeout: f64,
    /// Send without Zenoh's express flag (batching allowed; for measurements).
    #[arg(long)]
    no_express: bool,
    /// Zenoh's low-latency transport: a frame is written to the socket in the forwarding
    /// thread (no hand-over to Zenoh's transmission task), without priorities and without
    /// fragmentation (a fleet's frames must fit 64 KiB). Both bridges must agree.
    #[arg(long)]
    low_latency: bool,
    /// Write "<process> ready" to --ready-file when a process of the other host first comes
    /// up (launch.sh --remote-controller print waits for the controller so).
    #[arg(long)]
    announce_ready: bool,
    /// Exit 0 even when frames were lost on the link (the losses are still counted).
    #[arg(long)]
    allow_loss: bool,
    /// Fault injection: delay every imported sample of --delay-on by this many microseconds.
    #[arg(long, value_name = "US", default_value_t = 0)]
    delay_us: u64,
    /// Fault injection: delay only samples of simulated time >= this, s.
    #[arg(long, value_name = "SECONDS", default_value_t = 0.0)]
    delay_from: f64,
    /// Fault injection: delay only samples of simulated time < this, s (default: to the end).
    #[arg(long, value_name = "SECONDS")]
    delay_until: Option<f64>,
    /// Fault injection: the services whose imports are delayed (comma-separated).
    #[arg(long, value_name = "LIST", default_value = "command")]
    delay_on: String,
    /// Fault injection: fraction of the exported samples of --loss-on not sent, in [0, 1).
    #[arg(long, value_name = "FRACTION", default_value_t = 0.0)]
    loss: f64,
    /// Fault injection: the services whose exports are lost (comma-separated).
    #[arg(long, value_name = "LIST", default_value = "state,command")]
    loss_on: String,
    /// Fault injection: seed of the loss decisions.
    #[arg(long, value_name = "N", default_value_t = 1)]
    loss_seed: u64,
}

fn main() {
    process::main("quadsim-bridge", run);
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    let here = parse_here(&cli.here)?;
    let there = match &cli.there {
        Some(list) => parse_here(list)?,
        None => others(&here),
    };
    if let Some(r) = here.iter().find(|r| there.contains(r)) {
        let r = r.node_name();
        bail!("--here and --there both name {r}: a process runs on one host");
    }
    let (vehicles, lockstep) = (cli.common.scenario()?.fleet.vehicles, cli.common.lockstep);
    let faults = LinkFaults {
        delay_us: cli.delay_us,
        delay_from_s: cli.delay_from,
        delay_until_s: cli.delay_until,
        delay_services: parse_services("delay-on", &cli.delay_on)?,
        loss: cli.loss,
        loss_services: parse_services("loss-on", &cli.loss_on)?,
        seed: cli.loss_seed,
    };
    faults.validate()?;
    let run_name = cli.run.clone().unwrap_or_else(|| cli.common.prefix.clone());
    if run_name.is_empty() || run_name.contains(['/', '*', '$', '?', '#']) {
        bail!("--run {run_name:?}: use a name without / * $ ? #");
    }
    if cli.listen.is_empty() && cli.connect.is_empty() {
        bail!("give --listen ENDPOINT or --connect ENDPOINT (e.g. tcp/10.77.0.1:7447): multicast scouting is off");
    }
    let cfg = ipc::config(&cli.common.prefix, cli.common.delivery())?;
    // Every thread of the process (Zenoh's runtime too, started by the session) inherits
    // the CPU and the scheduling (--fifo) of the thread that starts it.
    if let Some(core) = cli.common.core.filter(|&c| c >= realtime::online_cpus()) {
        bail!("--core {core}: no such CPU on this machine");
    }
    let early = realtime::RtSettings {
        core: cli.common.core,
        fifo_priority: cli.common.fifo,
        ..Default::default()
    };
    for w in realtime::apply(&early) {
        eprintln!("quadsim-bridge: warning: {w}");
    }
    if cli.low_latency && !bridge::fits_one_batch(vehicles) {
        bail!("--low-latency: a fleet of {vehicles} has frames over Zenoh's batch of {} bytes, which the low-latency transport cannot fragment; leave it off for this fleet", bridge::ZENOH_BATCH);
    }
    let session = open_session(&cli.listen, &cli.connect, cli.low_latency)
        .context("opening the Zenoh session")?;
    let settings = LinkSettings {
        cfg,
        run: run_name.clone(),
        vehicles,
        lockstep,
        express: !cli.no_express,
        faults: faults.clone(),
        announce: cli.common.ready_file.clone().filter(|_| cli.announce_ready),
    };
    let link = Link::new(settings, session);
    let services = link.start_services(&here, &there)?;
    let side = bridge::Side::of(&here);
    let ours =
        Hello::with_version(cli.common.version(), vehicles, lockstep, &here).expecting(&there);
    let endpoints = [&cli.connect[..], &cli.listen[..]].concat();
    let Some((_hello, peer)) = link.handshake(side, &ours, cli.peer_timeout, &endpoints)? else {
        return Ok(()); // a termination was requested
    };
    let mirror = link.mirror_liveness(&here, &there)?;
    let (mine, theirs) = (role_names(&here), role_names(&peer.here));
    let (peer_side, linked) = (side.peer(), services.summary());
    eprintln!("quadsim-bridge: {side} ({mine}) linked to {peer_side} ({theirs}) on quadsim/{run_name}: {linked}");
    process::go_live("quadsim-bridge", &cli.common)?;

    let end = link.wait_for_end(services.carries(Service::Request));
    link.stop();
    let tally = services.join();
    let _ = mirror.join();
    let fields = bridge::report::fields(&bridge::report::Inputs {
        side,
        here: &here,
        peer_here: &peer.here,
        there: &there,
        run: &run_name,
        end: end.as_str(),
        tally: &tally,
        listen: &cli.listen,
        connect: &cli.connect,
        express: !cli.no_express,
        low_latency: cli.low_latency,
        lockstep,
        faults: &faults,
    });
    process::write_report(&cli.common.out, &format!("bridge-{side}"), fields, &[])?;
    link.close();
    if let Some(f) = tally.failures.first() {
        bail!("{f}");
    }
    let lost = tally.lost;
    if lost > 0 {
        eprintln!("quadsim-bridge: {side}: {lost} frames lost on the link (per service in bridge-{side}.json)");
        if !cli.allow_loss {
            std::process::exit(3);
        }
    }
    Ok(())
}
