//! `quadsim-bridge`: one per host of a run spread over two hosts. Forwards the run's services
//! between this host's iceoryx2 (prefix `--prefix`) and Zenoh (keys `quadsim/<run>/...`), both
//! directions, as the contract's fixed-layout bytes; checks the peer bridge's contract version,
//! entry layouts, fleet size and mode before anything flows; mirrors the liveness of the
//! processes of the other host as iceoryx2 nodes of their names (the watchdogs of the plant,
//! the controller and the planner look their peers up by name); injects link faults on demand.
//!
//! One thread per bridged service: an exporter wakes on the service's event (the one its
//! publisher notifies) and puts every sample on Zenoh; an importer takes every Zenoh sample,
//! publishes it into iceoryx2 and notifies the event the receiver sleeps on.

use anyhow::{anyhow, bail, Context, Result};
use bridge::{
    decode, direction, encode, parse_here, side, Direction, ExportCounts, Hello, ImportCounts,
    LinkFaults, Role, Service,
};
use clap::Parser;
use iceoryx2::prelude::ZeroCopySend;
use runtime::cli::CommonArgs;
use runtime::clock::{monotonic_ns, sleep_until};
use runtime::histogram::Latency;
use runtime::ipc::{self, Config};
use runtime::process;
use serde_json::json;
use shared_types::wire::Stamped;
use shared_types::{
    ActuatorCommand, CycleReport, ReferenceRequest, ReferenceSample, VehicleState, FLAG_END_OF_RUN,
};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::SampleKind;
use zenoh::Wait;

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

fn services(option: &'static str, list: &str) -> Result<Vec<Service>> {
    list.split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| Service::parse(option, s).map_err(Into::into))
        .collect()
}

fn main() {
    process::main("quadsim-bridge", run);
}

/// What every service thread shares.
#[derive(Clone)]
struct Shared {
    cfg: Config,
    session: zenoh::Session,
    run: String,
    vehicles: u32,
    lockstep: bool,
    express: bool,
    faults: Arc<LinkFaults>,
    stop: Arc<AtomicBool>,
    end_state: Arc<AtomicBool>,
    end_request: Arc<AtomicBool>,
    /// A reference came in from the other host (a controller here is ready soon after).
    first_reference: Arc<AtomicBool>,
    /// Where to announce the other host's processes (--announce-ready).
    announce: Option<std::path::PathBuf>,
}

/// What a service thread reports at its end.
enum Outcome {
    Export(Service, ExportCounts),
    Import(Service, ImportCounts, Latency),
}

/// The Zenoh priority of a service's samples: the 1 kHz loop's first.
fn priority(service: Service) -> Priority {
    match service {
        Service::State | Service::Command => Priority::RealTime,
        Service::Reference | Service::Request => Priority::InteractiveHigh,
        Service::Cycle => Priority::DataHigh,
    }
}

/// The loop's samples in real time: a full link drops (counted by the receiver's sequence
/// check), never waits. Everything else, and everything in lockstep, waits: nothing is lost
/// (a planner's burst of references, 500 ahead, must not be dropped).
fn congestion(service: Service, lockstep: bool) -> CongestionControl {
    if !lockstep && matches!(service, Service::State | Service::Command) {
        CongestionControl::Drop
    } else {
        CongestionControl::Block
    }
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    let here = parse_here(&cli.here)?;
    let there = match &cli.there {
        Some(list) => parse_here(list)?,
        None => bridge::others(&here),
    };
    if let Some(r) = here.iter().find(|r| there.contains(r)) {
        bail!(
            "--here and --there both name {}: a process runs on one host",
            r.node_name()
        );
    }
    let scenario = cli.common.scenario()?;
    let vehicles = scenario.fleet.vehicles;
    let lockstep = cli.common.lockstep;
    let faults = LinkFaults {
        delay_us: cli.delay_us,
        delay_from_s: cli.delay_from,
        delay_until_s: cli.delay_until,
        delay_services: services("delay-on", &cli.delay_on)?,
        loss: cli.loss,
        loss_services: services("loss-on", &cli.loss_on)?,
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
    if let Some(core) = cli.common.core {
        if core >= runtime::realtime::online_cpus() {
            bail!("--core {core}: no such CPU on this machine");
        }
    }
    let early = runtime::realtime::RtSettings {
        core: cli.common.core,
        fifo_priority: cli.common.fifo,
        ..Default::default()
    };
    for w in runtime::realtime::apply(&early) {
        eprintln!("quadsim-bridge: warning: {w}");
    }
    if cli.low_latency && !bridge::fits_one_batch(vehicles) {
        bail!("--low-latency: a fleet of {vehicles} has frames over Zenoh's batch of {} bytes, which the low-latency transport cannot fragment; leave it off for this fleet", bridge::ZENOH_BATCH);
    }
    let session = open_zenoh(&cli).context("opening the Zenoh session")?;
    let my_side = side(&here);
    let shared = Shared {
        cfg: cfg.clone(),
        session: session.clone(),
        run: run_name.clone(),
        vehicles,
        lockstep,
        express: !cli.no_express,
        faults: Arc::new(faults.clone()),
        stop: Arc::new(AtomicBool::new(false)),
        end_state: Arc::new(AtomicBool::new(false)),
        end_request: Arc::new(AtomicBool::new(false)),
        first_reference: Arc::new(AtomicBool::new(false)),
        announce: cli
            .announce_ready
            .then(|| cli.common.ready_file.clone())
            .flatten(),
    };

    // The service threads declare their Zenoh subscribers and publishers first, so that the
    // peer, once it has our hello (declared after them), reaches them.
    let (ready_tx, ready_rx) = mpsc::channel::<Result<(), String>>();
    let mut threads = Vec::new();
    let mut table = BTreeMap::new();
    for service in Service::ALL {
        let d = direction(service, &here, &there);
        table.insert(service.key(), d);
        if d == Direction::Local {
            continue;
        }
        let s = shared.clone();
        let ready = ready_tx.clone();
        let name = format!(
            "{}-{}",
            if d == Direction::Export { "out" } else { "in" },
            service.key()
        );
        let t = std::thread::Builder::new()
            .name(name)
            .spawn(move || service_thread(service, d, s, ready))
            .context("starting a service thread")?;
        threads.push(t);
    }
    drop(ready_tx);
    for r in ready_rx.iter() {
        r.map_err(|e| anyhow!(e))?;
    }

    let ours =
        Hello::with_version(cli.common.version(), vehicles, lockstep, &here).expecting(&there);
    let hello_text = serde_json::to_string(&ours)?;
    let hello_key = format!("quadsim/{run_name}/hello/{my_side}");
    let _queryable = session
        .declare_queryable(&hello_key)
        .callback(move |query| {
            let key = query.key_expr().clone();
            let _ = query.reply(key, hello_text.clone()).wait();
        })
        .wait()
        .map_err(|e| anyhow!("declaring {hello_key}: {e}"))?;
    let peer_side = if my_side == "plant-host" {
        "remote-host"
    } else {
        "plant-host"
    };
    let peer = wait_for_hello(&session, &run_name, peer_side, cli.peer_timeout)?;
    let Some(peer) = peer else {
        if ipc::termination_requested() {
            return Ok(());
        }
        bail!(
            "no peer bridge ({peer_side}) answered on quadsim/{run_name}/hello within {} s: is it running with --run {run_name} and reachable ({})?",
            cli.peer_timeout,
            cli.connect.iter().chain(&cli.listen).cloned().collect::<Vec<_>>().join(", ")
        );
    };
    if let Err(e) = ours.check(&peer) {
        // The peer may not have our hello yet: it should refuse us too, naming both values.
        std::thread::sleep(Duration::from_secs(1));
        return Err(anyhow::Error::new(e).context("the peer bridge's hello"));
    }

    let mirror = {
        let s = shared.clone();
        let here = here.clone();
        let peer_there = there.clone();
        std::thread::Builder::new()
            .name("liveness".into())
            .spawn(move || mirror_liveness(&s, &here, &peer_there))
            .context("starting the liveness thread")?
    };
    eprintln!(
        "quadsim-bridge: {my_side} ({}) linked to {peer_side} ({}) on quadsim/{run_name}: {}",
        names(&here),
        names(&peer.here),
        table
            .iter()
            .filter(|(_, d)| **d != Direction::Local)
            .map(|(k, d)| format!("{k} {}", if *d == Direction::Export { "out" } else { "in" }))
            .collect::<Vec<_>>()
            .join(", ")
    );
    process::go_live("quadsim-bridge", &cli.common)?;

    // The run ends with the plant's last state (and, when this bridge carries requests, the
    // controller's last request to the planner); a short linger lets the last frames through.
    let carries_requests = table["request"] != Direction::Local;
    let mut end_seen_at = None;
    let outcome = loop {
        std::thread::sleep(Duration::from_millis(5));
        if ipc::termination_requested() {
            break "interrupted";
        }
        if shared.end_state.load(Ordering::Relaxed) {
            let at = *end_seen_at.get_or_insert_with(monotonic_ns);
            let waited = monotonic_ns() - at;
            let request_done = !carries_requests || shared.end_request.load(Ordering::Relaxed);
            if (request_done && waited > 300_000_000) || waited > 3_000_000_000 {
                break "end of run";
            }
        }
    };
    shared.stop.store(true, Ordering::Relaxed);
    let mut report = serde_json::Map::new();
    let mut lost = 0u64;
    let mut failures = Vec::new();
    for t in threads {
        match t.join() {
            Ok(Ok(Outcome::Export(s, c))) => {
                lost += c.send_errors + c.subscriber_gaps;
                report.insert(
                    s.key().into(),
                    json!({ "direction": "export", "counts": c }),
                );
            }
            Ok(Ok(Outcome::Import(s, c, latency))) => {
                lost += c.lost + c.refused;
                report.insert(
                    s.key().into(),
                    json!({ "direction": "import", "counts": c, "one_way_us": latency.summary() }),
                );
            }
            Ok(Err(e)) => failures.push(format!("{e:#}")),
            Err(_) => failures.push("a service thread panicked".into()),
        }
    }
    let _ = mirror.join();
    let fields = json!({
        "side": my_side,
        "here": here,
        "peer_here": peer.here,
        "there": there,
        "run": run_name,
        "outcome": if failures.is_empty() { outcome } else { "failed" },
        "failures": failures,
        "lost_frames": lost,
        "services": report,
        "zenoh": {
            "mode": "peer", "listen": cli.listen, "connect": cli.connect,
            "multicast_scouting": false, "express": !cli.no_express,
            "low_latency": cli.low_latency,
            "priority": { "state": "RealTime", "command": "RealTime", "reference": "InteractiveHigh", "request": "InteractiveHigh", "cycle": "DataHigh" },
            "congestion_control": if lockstep { "Block" } else { "Drop for states and commands, Block for the rest" },
            "reliability": "reliable (TCP link)",
        },
        "faults": {
            "delay_us": faults.delay_us, "delay_from_s": faults.delay_from_s,
            "delay_until_s": faults.delay_until_s,
            "delay_on": faults.delay_services, "loss": faults.loss, "loss_on": faults.loss_services,
        },
    });
    process::write_report(&cli.common.out, &format!("bridge-{my_side}"), fields, &[])?;
    let _ = session.close().wait();
    if let Some(f) = failures.first() {
        bail!("{f}");
    }
    if lost > 0 {
        eprintln!(
            "quadsim-bridge: {my_side}: {lost} frames lost on the link (per service in bridge-{my_side}.json)"
        );
        if !cli.allow_loss {
            std::process::exit(3);
        }
    }
    Ok(())
}

fn names(roles: &[Role]) -> String {
    roles
        .iter()
        .map(|r| r.node_name())
        .collect::<Vec<_>>()
        .join(", ")
}

/// A Zenoh peer on exactly the endpoints given: no multicast scouting, no gossip.
fn open_zenoh(cli: &Cli) -> Result<zenoh::Session> {
    let mut c = zenoh::Config::default();
    for (key, value) in bridge::zenoh_settings(&cli.listen, &cli.connect, cli.low_latency) {
        c.insert_json5(key, &value)
            .map_err(|e| anyhow!("zenoh setting {key} = {value}: {e}"))?;
    }
    zenoh::open(c).wait().map_err(|e| anyhow!("{e}"))
}

/// Asks the peer's hello every 100 ms until it answers (None: timeout or termination).
fn wait_for_hello(
    session: &zenoh::Session,
    run: &str,
    peer_side: &str,
    timeout_s: f64,
) -> Result<Option<Hello>> {
    let key = format!("quadsim/{run}/hello/{peer_side}");
    let end = monotonic_ns() + (timeout_s * 1e9) as u64;
    while monotonic_ns() < end && !ipc::termination_requested() {
        let replies = session
            .get(&key)
            .timeout(Duration::from_millis(100))
            .wait()
            .map_err(|e| anyhow!("asking {key}: {e}"))?;
        while let Ok(reply) = replies.recv() {
            if let Ok(sample) = reply.result() {
                let bytes = sample.payload().to_bytes();
                let hello: Hello = serde_json::from_slice(&bytes).with_context(|| {
                    format!("the peer's hello on {key} is not a quadsim-bridge hello")
                })?;
                return Ok(Some(hello));
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    Ok(None)
}

/// Keeps a Zenoh liveliness token for each process of this host whose iceoryx2 node is alive,
/// and an iceoryx2 node of the name of each process of the other host whose token is alive.
fn mirror_liveness(s: &Shared, here: &[Role], there: &[Role]) {
    // A registry scan takes hundreds of microseconds: never at the forwarding threads' priority.
    runtime::realtime::demote_current_thread(None);
    let key = format!("quadsim/{}/alive/*", s.run);
    let Ok(sub) = s
        .session
        .liveliness()
        .declare_subscriber(&key)
        .history(true)
        .wait()
    else {
        eprintln!("quadsim-bridge: warning: no liveliness subscriber on {key}; peers' liveness not mirrored");
        return;
    };
    let mut tokens: BTreeMap<Role, zenoh::liveliness::LivelinessToken> = BTreeMap::new();
    let mut mirrors: BTreeMap<Role, iceoryx2::node::Node<ipc::Svc>> = BTreeMap::new();
    let mut announced = Vec::new();
    let references_in = direction(Service::Reference, here, there) == Direction::Import;
    while !s.stop.load(Ordering::Relaxed) {
        while let Ok(Some(sample)) = sub.try_recv() {
            let Some(role) = sample
                .key_expr()
                .as_str()
                .rsplit('/')
                .next()
                .and_then(Role::of_name)
            else {
                continue;
            };
            if here.contains(&role) {
                continue;
            }
            match sample.kind() {
                SampleKind::Put => {
                    if let std::collections::btree_map::Entry::Vacant(v) = mirrors.entry(role) {
                        match ipc::node(&s.cfg, role.node_name()) {
                            Ok(n) => {
                                v.insert(n);
                                if !announced.contains(&role) {
                                    announced.push(role);
                                    let line = format!("{} ready", role.node_name());
                                    if let Err(e) = ipc::signal_ready(s.announce.as_deref(), &line)
                                    {
                                        eprintln!(
                                            "quadsim-bridge: warning: announcing {line}: {e}"
                                        );
                                    }
                                }
                            }
                            Err(e) => eprintln!(
                                "quadsim-bridge: warning: mirroring {}: {e}",
                                role.node_name()
                            ),
                        }
                    }
                }
                SampleKind::Delete => {
                    mirrors.remove(&role);
                }
            }
        }
        if let Ok((alive, _)) = ipc::live_nodes(&s.cfg) {
            for &role in here {
                // A controller is announced once its references flow (it is ready then).
                let started = role != Role::Controller
                    || !references_in
                    || s.first_reference.load(Ordering::Relaxed);
                let up = started && alive.iter().any(|n| n == role.node_name());
                if up && !tokens.contains_key(&role) {
                    let k = format!("quadsim/{}/alive/{}", s.run, role.node_name());
                    if let Ok(t) = s.session.liveliness().declare_token(&k).wait() {
                        tokens.insert(role, t);
                    }
                } else if !up {
                    tokens.remove(&role);
                }
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Subscriber buffer of a service for the run's fleet.
fn buffer_of(service: Service, vehicles: u32) -> usize {
    let b = ipc::Buffers::for_fleet(vehicles);
    match service {
        Service::State => b.state,
        Service::Command => b.command,
        Service::Reference => b.reference,
        Service::Request => b.request,
        Service::Cycle => b.cycle,
    }
}

fn service_thread(
    service: Service,
    d: Direction,
    s: Shared,
    ready: mpsc::Sender<Result<(), String>>,
) -> Result<Outcome> {
    match (service, d) {
        (Service::State, Direction::Export) => export::<VehicleState>(service, s, ready),
        (Service::Command, Direction::Export) => export::<ActuatorCommand>(service, s, ready),
        (Service::Reference, Direction::Export) => export::<ReferenceSample>(service, s, ready),
        (Service::Request, Direction::Export) => export::<ReferenceRequest>(service, s, ready),
        (Service::Cycle, Direction::Export) => export::<CycleReport>(service, s, ready),
        (Service::State, _) => import::<VehicleState>(service, s, ready),
        (Service::Command, _) => import::<ActuatorCommand>(service, s, ready),
        (Service::Reference, _) => import::<ReferenceSample>(service, s, ready),
        (Service::Request, _) => import::<ReferenceRequest>(service, s, ready),
        (Service::Cycle, _) => import::<CycleReport>(service, s, ready),
    }
}

/// A wire type of the contract: plain numbers, `#[repr(C)]`, no padding (shared-types asserts
/// their sizes), so every byte pattern of its size is a valid value.
trait Wire: std::fmt::Debug + ZeroCopySend + Copy + Default + Stamped + Send + 'static {}
impl<T: std::fmt::Debug + ZeroCopySend + Copy + Default + Stamped + Send + 'static> Wire for T {}

fn bytes_of<T: Wire>(entries: &[T]) -> &[u8] {
    // SAFETY: T is plain data without padding; the slice covers exactly the entries' memory.
    unsafe {
        std::slice::from_raw_parts(
            entries.as_ptr().cast::<u8>(),
            std::mem::size_of_val(entries),
        )
    }
}

/// Copies `bytes` (whole entries, checked by [`decode`]) into `out[..n]`; returns n.
fn read_entries<T: Wire>(bytes: &[u8], out: &mut [T]) -> usize {
    let n = (bytes.len() / std::mem::size_of::<T>()).min(out.len());
    // SAFETY: every byte pattern is a valid T (plain numbers); the copy stays within both
    // buffers (n entries of out, n * size_of::<T>() <= bytes.len()); out is aligned for T.
    unsafe {
        std::ptr::copy_nonoverlapping(
            bytes.as_ptr(),
            out.as_mut_ptr().cast::<u8>(),
            n * std::mem::size_of::<T>(),
        );
    }
    n
}

fn setup_failed<T>(
    ready: &mpsc::Sender<Result<(), String>>,
    e: impl std::fmt::Display,
) -> Result<T> {
    let text = e.to_string();
    let _ = ready.send(Err(text.clone()));
    Err(anyhow!(text))
}

fn note_end<T: Wire>(service: Service, s: &Shared, entries: &[T]) {
    let end = entries
        .first()
        .is_some_and(|e| e.header().flags & FLAG_END_OF_RUN != 0);
    if end {
        match service {
            Service::State => s.end_state.store(true, Ordering::Relaxed),
            Service::Request => s.end_request.store(true, Ordering::Relaxed),
            _ => {}
        }
    }
}

/// The next sample of an exporter's subscriber, if any.
fn next_sample<T: Wire>(
    subscriber: &iceoryx2::port::subscriber::Subscriber<ipc::Svc, [T], ()>,
    service: Service,
) -> Result<Option<iceoryx2::sample::Sample<ipc::Svc, [T], ()>>> {
    subscriber
        .receive()
        .map_err(|e| anyhow!("{}: receiving: {e:?}", service.iceoryx_name()))
}

/// Where an exporter's frames go: Zenoh, unless the injected loss takes them.
struct Outbox<'a> {
    service: Service,
    faults: &'a LinkFaults,
    publisher: &'a zenoh::pubsub::Publisher<'static>,
}

impl Outbox<'_> {
    /// Sends `entries` entries (`bytes`) as the frame numbered `seq` (then incremented).
    fn put(
        &self,
        frame: &mut Vec<u8>,
        seq: &mut u64,
        counts: &mut ExportCounts,
        entries: usize,
        bytes: &[u8],
    ) {
        let this = *seq;
        *seq += 1;
        if self.faults.drops(self.service, this) {
            counts.injected_losses += 1;
            return;
        }
        encode(frame, this, monotonic_ns(), entries as u32, bytes);
        match self.publisher.put(frame.as_slice()).wait() {
            Ok(()) => counts.sent += 1,
            Err(_) => counts.send_errors += 1,
        }
    }
}

/// iceoryx2 -> Zenoh for one service.
fn export<T: Wire>(
    service: Service,
    s: Shared,
    ready: mpsc::Sender<Result<(), String>>,
) -> Result<Outcome> {
    let node = match ipc::node(&s.cfg, &format!("bridge-out-{}", service.key())) {
        Ok(n) => n,
        Err(e) => return setup_failed(&ready, e),
    };
    let buffer = buffer_of(service, s.vehicles);
    let subscriber =
        match ipc::subscriber::<T, _>(&node, service.iceoryx_name(), buffer, buffer, s.vehicles) {
            Ok(x) => x,
            Err(e) => return setup_failed(&ready, e),
        };
    let listener = match service.event().map(|e| ipc::listener(&node, e)).transpose() {
        Ok(x) => x,
        Err(e) => return setup_failed(&ready, e),
    };
    let key = service.zenoh_key(&s.run);
    let publisher = match s
        .session
        .declare_publisher(key.clone())
        .express(s.express && matches!(service, Service::State | Service::Command))
        .priority(priority(service))
        .congestion_control(congestion(service, s.lockstep))
        .wait()
    {
        Ok(p) => p,
        Err(e) => return setup_failed(&ready, format!("Zenoh publisher on {key}: {e}")),
    };
    let _ = ready.send(Ok(()));
    drop(ready);
    let mut counts = ExportCounts::default();
    let limit = service.frame_entries(s.vehicles);
    let mut frame = Vec::with_capacity(bridge::FRAME_HEADER + limit * std::mem::size_of::<T>());
    let mut payload = Vec::with_capacity(if service.packs() {
        limit * std::mem::size_of::<T>()
    } else {
        0
    });
    let mut seq = 0u64;
    let mut last_state: Option<u64> = None;
    let out = Outbox {
        service,
        faults: &s.faults,
        publisher: &publisher,
    };
    let fd = listener.as_ref().map(ipc::listener_fd);
    while !s.stop.load(Ordering::Relaxed) {
        match (fd, &listener) {
            (Some(fd), Some(l)) => {
                if ipc::wait_readable(fd, Some(20_000_000)) == ipc::Wake::Ready {
                    ipc::drain(l);
                }
            }
            _ => std::thread::sleep(Duration::from_micros(200)),
        }
        if service.packs() {
            // A burst becomes frames of up to `limit` one-entry samples.
            loop {
                payload.clear();
                let mut n = 0usize;
                while n < limit {
                    let Some(sample) = next_sample(&subscriber, service)? else {
                        break;
                    };
                    let entries = sample.payload();
                    counts.received += 1;
                    note_end(service, &s, entries);
                    payload.extend_from_slice(bytes_of(entries));
                    n += entries.len();
                }
                if n == 0 {
                    break;
                }
                out.put(&mut frame, &mut seq, &mut counts, n, &payload);
            }
            continue;
        }
        loop {
            let Some(sample) = next_sample(&subscriber, service)? else {
                break;
            };
            let entries = sample.payload();
            counts.received += 1;
            if service == Service::State {
                if let Some(first) = entries.first() {
                    let k = first.header().seq;
                    if let Some(last) = last_state {
                        counts.subscriber_gaps += k.saturating_sub(last + 1);
                    }
                    last_state = Some(k);
                }
            }
            note_end(service, &s, entries);
            out.put(
                &mut frame,
                &mut seq,
                &mut counts,
                entries.len(),
                bytes_of(entries),
            );
        }
    }
    Ok(Outcome::Export(service, counts))
}

/// The service variant of the importers' ports: its publisher and notifier may be used from
/// Zenoh's thread (a mutex inside each port); it opens the same services as the processes'
/// `ipc::Service` (the Python wheel's variant too).
type Shareable = iceoryx2::service::ipc_threadsafe::Service;

/// Does an importer of `service` publish from Zenoh's callback? The loop's samples do, unless
/// their delay is injected (a delay must not hold Zenoh's receiving thread, or the samples
/// behind a delayed one would be delayed twice). References, requests and cycle reports come
/// in bursts that wake their receiver once: they go through the importer's thread.
fn publishes_in_callback(service: Service, faults: &LinkFaults) -> bool {
    matches!(service, Service::State | Service::Command)
        && (faults.delay_us == 0 || !faults.delay_services.contains(&service))
}

/// The iceoryx2 side of an importer: frames in, samples out, and the accounting.
struct Forward<T: Wire> {
    service: Service,
    key: String,
    vehicles: u32,
    max: usize,
    publisher: iceoryx2::port::publisher::Publisher<Shareable, [T], ()>,
    event: Option<iceoryx2::port::notifier::Notifier<Shareable>>,
    counts: ImportCounts,
    one_way: Latency,
    entries: Vec<T>,
    refusal_shown: bool,
    /// Why publishing into iceoryx2 failed (the importer stops).
    failure: Option<String>,
    first_reference: Arc<AtomicBool>,
    faults: Arc<LinkFaults>,
    end_state: Arc<AtomicBool>,
    end_request: Arc<AtomicBool>,
    // Last: the ports above are dropped before their node.
    node: iceoryx2::node::Node<Shareable>,
}

impl<T: Wire> Forward<T> {
    /// Decodes, checks and publishes one frame that arrived at `arrived` (CLOCK_MONOTONIC),
    /// after the injected delay if any. True when a sample was published (to be notified).
    fn frame(&mut self, arrived: u64, bytes: &[u8]) -> bool {
        if self.failure.is_some() {
            return false;
        }
        let (_, entry) = self.service.entry();
        let frame = match decode(bytes, entry, self.max) {
            Ok(f) => f,
            Err(e) => {
                self.counts.refused += 1;
                if !self.refusal_shown {
                    self.refusal_shown = true;
                    eprintln!("quadsim-bridge: {}: refused a frame: {e}", self.key);
                }
                return false;
            }
        };
        if !self.counts.arrived(frame.seq) {
            return false;
        }
        let n = read_entries(frame.payload, &mut self.entries);
        let batch = &self.entries[..n];
        if let Some(bad) = batch.iter().find(|e| {
            e.header().version != shared_types::CONTRACT_VERSION
                || e.header().vehicles != self.vehicles
        }) {
            self.counts.refused += 1;
            if !self.refusal_shown {
                self.refusal_shown = true;
                eprintln!(
                    "quadsim-bridge: {}: refused an entry of contract v{} for a fleet of {} (this bridge: v{}, {} vehicles)",
                    self.key,
                    bad.header().version,
                    bad.header().vehicles,
                    shared_types::CONTRACT_VERSION,
                    self.vehicles
                );
            }
            return false;
        }
        let delay = self
            .faults
            .delay_ns(self.service, batch[0].header().sim_time_ns);
        if delay > 0 {
            self.counts.delayed += 1;
            sleep_until(arrived + delay);
        }
        self.one_way
            .record(monotonic_ns().saturating_sub(frame.sent_ns));
        // A packed frame is one sample per entry; any other frame is one sample.
        let per_sample = if self.service.packs() { 1 } else { n };
        for sample in batch.chunks(per_sample) {
            if let Err(e) = ipc::publish(&self.publisher, sample) {
                let e = ipc::name_stuck::<T, _>(&self.node, self.service.iceoryx_name(), e);
                self.failure = Some(format!(
                    "publishing {} into iceoryx2: {e}",
                    self.service.iceoryx_name()
                ));
                return false;
            }
            self.counts.samples += 1;
        }
        self.counts.forwarded += 1;
        if self.service == Service::Reference && self.counts.forwarded == 1 {
            self.first_reference.store(true, Ordering::Relaxed);
        }
        let end = batch
            .iter()
            .any(|e| e.header().flags & FLAG_END_OF_RUN != 0);
        if end {
            match self.service {
                Service::State => self.end_state.store(true, Ordering::Relaxed),
                Service::Request => self.end_request.store(true, Ordering::Relaxed),
                _ => {}
            }
        }
        true
    }

    /// Wakes the receivers waiting on the service's event (a lost wake-up only delays them).
    fn notify(&self) {
        if let Some(n) = &self.event {
            let _ = n.notify();
        }
    }
}

/// Zenoh -> iceoryx2 for one service: from Zenoh's callback for the loop's samples
/// ([`publishes_in_callback`]: no hand-over between threads on the loop's path), else
/// through this thread, which wakes the receiver once per burst.
fn import<T: Wire>(
    service: Service,
    s: Shared,
    ready: mpsc::Sender<Result<(), String>>,
) -> Result<Outcome> {
    let node = match ipc::node_of::<Shareable>(&s.cfg, &format!("bridge-in-{}", service.key())) {
        Ok(n) => n,
        Err(e) => return setup_failed(&ready, e),
    };
    let max = service.frame_entries(s.vehicles);
    let buffer = buffer_of(service, s.vehicles);
    let name = service.iceoryx_name();
    let sample_entries = service.max_entries(s.vehicles);
    let publisher = match ipc::publisher::<T, _>(&node, name, buffer, s.vehicles, sample_entries) {
        Ok(x) => x,
        Err(e) => return setup_failed(&ready, e),
    };
    let event = match service.event().map(|e| ipc::notifier(&node, e)).transpose() {
        Ok(x) => x,
        Err(e) => return setup_failed(&ready, e),
    };
    let key = service.zenoh_key(&s.run);
    let forward = Arc::new(std::sync::Mutex::new(Forward {
        service,
        key: key.clone(),
        vehicles: s.vehicles,
        max,
        publisher,
        event,
        counts: ImportCounts::default(),
        one_way: Latency::new("bridge_one_way"),
        entries: vec![T::default(); max],
        refusal_shown: false,
        failure: None,
        first_reference: s.first_reference.clone(),
        faults: s.faults.clone(),
        end_state: s.end_state.clone(),
        end_request: s.end_request.clone(),
        node,
    }));
    let direct = publishes_in_callback(service, &s.faults);
    // Stamped on arrival, in Zenoh's thread: the injected delay counts from there (a sample
    // that waited in the queue behind a delayed one is not delayed twice).
    let (arrivals, inbox) = mpsc::sync_channel::<(u64, zenoh::sample::Sample)>(buffer.max(64));
    let in_callback = forward.clone();
    let declared = s
        .session
        .declare_subscriber(key.clone())
        .callback(move |sample| {
            let arrived = monotonic_ns();
            if direct {
                // Only Zenoh's receiving thread of this link takes the lock (and this thread
                // at the end): it never waits.
                let Ok(mut f) = in_callback.lock() else {
                    return;
                };
                if f.frame(arrived, &sample.payload().to_bytes()) {
                    f.notify();
                }
            } else {
                let _ = arrivals.send((arrived, sample));
            }
        })
        .wait();
    let _subscriber = match declared {
        Ok(x) => x,
        Err(e) => return setup_failed(&ready, format!("Zenoh subscriber on {key}: {e}")),
    };
    let _ = ready.send(Ok(()));
    drop(ready);
    // Samples published since the last notification: the receiver is woken once for all the
    // samples that came together (a planner's answer is a burst of hundreds of references,
    // notified once by the planner; one notification each woke the controller hundreds of
    // times in a row, and the loop's states waited behind them).
    let mut unnotified = 0usize;
    let failed = |f: &Forward<T>| f.failure.clone();
    while !s.stop.load(Ordering::Relaxed) {
        if direct {
            std::thread::sleep(Duration::from_millis(20));
            if let Some(e) = forward.lock().ok().and_then(|f| failed(&f)) {
                bail!("{e}");
            }
            continue;
        }
        let next = if unnotified == 0 {
            match inbox.recv_timeout(Duration::from_millis(20)) {
                Ok(x) => Some(x),
                Err(mpsc::RecvTimeoutError::Timeout) => continue,
                Err(mpsc::RecvTimeoutError::Disconnected) => break,
            }
        } else {
            match inbox.try_recv() {
                Ok(x) => Some(x),
                Err(mpsc::TryRecvError::Empty) => None,
                Err(mpsc::TryRecvError::Disconnected) => break,
            }
        };
        let Ok(mut f) = forward.lock() else {
            bail!("{key}: the importer's state was poisoned by a panic");
        };
        let Some((arrived, sample)) = next else {
            f.notify();
            unnotified = 0;
            continue;
        };
        if f.frame(arrived, &sample.payload().to_bytes()) {
            unnotified += 1;
        }
        if let Some(e) = failed(&f) {
            bail!("{e}");
        }
    }
    drop(_subscriber);
    let Ok(mut f) = forward.lock() else {
        bail!("{key}: the importer's state was poisoned by a panic");
    };
    if unnotified > 0 {
        f.notify();
    }
    if let Some(e) = failed(&f) {
        bail!("{e}");
    }
    let one_way = std::mem::replace(&mut f.one_way, Latency::new("bridge_one_way"));
    Ok(Outcome::Import(service, f.counts, one_way))
}
