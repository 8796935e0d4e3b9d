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
use runtime::ipc::{self, Config, Sender};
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
        let d = direction(service, &here);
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

    let ours = Hello::with_version(cli.common.version(), vehicles, lockstep, &here);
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
        std::thread::Builder::new()
            .name("liveness".into())
            .spawn(move || mirror_liveness(&s, &here))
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
        "run": run_name,
        "outcome": if failures.is_empty() { outcome } else { "failed" },
        "failures": failures,
        "lost_frames": lost,
        "services": report,
        "zenoh": {
            "mode": "peer", "listen": cli.listen, "connect": cli.connect,
            "multicast_scouting": false, "express": !cli.no_express,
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
    let set = |c: &mut zenoh::Config, key: &str, value: String| {
        c.insert_json5(key, &value)
            .map_err(|e| anyhow!("zenoh setting {key} = {value}: {e}"))
    };
    set(&mut c, "mode", "\"peer\"".into())?;
    set(
        &mut c,
        "listen/endpoints",
        serde_json::to_string(&cli.listen)?,
    )?;
    set(
        &mut c,
        "connect/endpoints",
        serde_json::to_string(&cli.connect)?,
    )?;
    set(
        &mut c,
        "connect/retry",
        "{ period_init_ms: 50, period_max_ms: 500, period_increase_factor: 2 }".into(),
    )?;
    set(&mut c, "scouting/multicast/enabled", "false".into())?;
    set(&mut c, "scouting/gossip/enabled", "false".into())?;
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
fn mirror_liveness(s: &Shared, here: &[Role]) {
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
    let references_in = direction(Service::Reference, here) == Direction::Import;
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
        match ipc::subscriber::<T>(&node, service.iceoryx_name(), buffer, buffer, s.vehicles) {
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
    let mut frame = Vec::with_capacity(
        bridge::FRAME_HEADER + service.max_entries(s.vehicles) * std::mem::size_of::<T>(),
    );
    let mut seq = 0u64;
    let mut last_state: Option<u64> = None;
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
        loop {
            let sample = match subscriber.receive() {
                Ok(Some(x)) => x,
                Ok(None) => break,
                Err(e) => bail!("{}: receiving: {e:?}", service.iceoryx_name()),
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
            let this = seq;
            seq += 1;
            if s.faults.drops(service, this) {
                counts.injected_losses += 1;
                continue;
            }
            encode(
                &mut frame,
                this,
                monotonic_ns(),
                entries.len() as u32,
                bytes_of(entries),
            );
            match publisher.put(frame.as_slice()).wait() {
                Ok(()) => counts.sent += 1,
                Err(_) => counts.send_errors += 1,
            }
        }
    }
    Ok(Outcome::Export(service, counts))
}

/// Zenoh -> iceoryx2 for one service.
fn import<T: Wire>(
    service: Service,
    s: Shared,
    ready: mpsc::Sender<Result<(), String>>,
) -> Result<Outcome> {
    let node = match ipc::node(&s.cfg, &format!("bridge-in-{}", service.key())) {
        Ok(n) => n,
        Err(e) => return setup_failed(&ready, e),
    };
    let max = service.max_entries(s.vehicles);
    let buffer = buffer_of(service, s.vehicles);
    let mut sender = match Sender::<T>::new(
        &node,
        service.iceoryx_name(),
        buffer,
        s.vehicles,
        max,
        service.event(),
    ) {
        Ok(x) => x,
        Err(e) => return setup_failed(&ready, e),
    };
    let key = service.zenoh_key(&s.run);
    // Stamped on arrival, in Zenoh's thread: the injected delay counts from there (a sample
    // that waited in the queue behind a delayed one is not delayed twice).
    let (arrivals, inbox) = mpsc::sync_channel::<(u64, zenoh::sample::Sample)>(buffer.max(64));
    let _subscriber = match s
        .session
        .declare_subscriber(key.clone())
        .callback(move |sample| {
            let _ = arrivals.send((monotonic_ns(), sample));
        })
        .wait()
    {
        Ok(x) => x,
        Err(e) => return setup_failed(&ready, format!("Zenoh subscriber on {key}: {e}")),
    };
    let _ = ready.send(Ok(()));
    drop(ready);
    let mut counts = ImportCounts::default();
    let mut one_way = Latency::new("bridge_one_way");
    let mut entries = vec![T::default(); max];
    let (_, entry) = service.entry();
    let mut refusal_shown = false;
    // Samples published since the last notification: the receiver is woken once for all the
    // samples that came together (a planner's answer is a burst of hundreds of references,
    // notified once by the planner; one notification each woke the controller hundreds of
    // times in a row, and the loop's states waited behind them).
    let mut unnotified = 0usize;
    while !s.stop.load(Ordering::Relaxed) {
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
        let Some((arrived, sample)) = next else {
            sender.notify();
            unnotified = 0;
            continue;
        };
        let bytes = sample.payload().to_bytes();
        let frame = match decode(&bytes, entry, max) {
            Ok(f) => f,
            Err(e) => {
                counts.refused += 1;
                if !refusal_shown {
                    refusal_shown = true;
                    eprintln!("quadsim-bridge: {key}: refused a frame: {e}");
                }
                continue;
            }
        };
        if !counts.arrived(frame.seq) {
            continue;
        }
        let n = read_entries(frame.payload, &mut entries);
        let batch = &entries[..n];
        if let Some(bad) = batch.iter().find(|e| {
            e.header().version != shared_types::CONTRACT_VERSION
                || e.header().vehicles != s.vehicles
        }) {
            counts.refused += 1;
            if !refusal_shown {
                refusal_shown = true;
                eprintln!(
                    "quadsim-bridge: {key}: refused an entry of contract v{} for a fleet of {} (this bridge: v{}, {} vehicles)",
                    bad.header().version,
                    bad.header().vehicles,
                    shared_types::CONTRACT_VERSION,
                    s.vehicles
                );
            }
            continue;
        }
        let delay = s.faults.delay_ns(service, batch[0].header().sim_time_ns);
        if delay > 0 {
            counts.delayed += 1;
            sleep_until(arrived + delay);
        }
        one_way.record(monotonic_ns().saturating_sub(frame.sent_ns));
        sender
            .publish(batch)
            .with_context(|| format!("publishing {} into iceoryx2", service.iceoryx_name()))?;
        unnotified += 1;
        counts.forwarded += 1;
        if service == Service::Reference && counts.forwarded == 1 {
            s.first_reference.store(true, Ordering::Relaxed);
        }
        note_end(service, &s, batch);
    }
    if unnotified > 0 {
        sender.notify();
    }
    Ok(Outcome::Import(service, counts, one_way))
}
