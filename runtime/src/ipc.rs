//! iceoryx2 wiring shared by the three binaries: per-run config, the services of the contract
//! with one set of QoS settings (every process must open them alike), fd-based waits and
//! termination signals.
//!
//! The hot loops never use a WaitSet (each wake-up allocates in iceoryx2 0.10) nor
//! `Listener::timed_wait` (jiffy resolution): they `ppoll` the listener's file descriptor, whose
//! timeout is exact to the microsecond with a timer slack of 1 ns.

use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::BackpressureAction;
use iceoryx2::prelude::*;
use iceoryx2::service::attribute::{AttributeKey, AttributeValue};
use shared_types::services;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

pub use iceoryx2::prelude::Config;

/// The iceoryx2 service variant of every quadsim port.
pub type Svc = ipc::Service;

/// Subscribers per service: the controller and the recorder, a restarted one while the
/// registry still holds its dead predecessor, and one spare (a monitor). Every slot costs a
/// full buffer of samples in the publisher's data segment, which mlockall keeps resident.
pub const MAX_SUBSCRIBERS: usize = 4;
/// Subscriber buffer of the state service (large enough for a recorder to ride out a host stall).
pub const STATE_BUFFER: usize = 1024;
/// Subscriber buffer of the command service.
pub const COMMAND_BUFFER: usize = 256;
/// Subscriber buffer of the reference service; `planner.lead_ticks` must fit twice.
pub const REFERENCE_BUFFER: usize = 2048;
/// Subscriber buffer of the cycle-report service.
pub const CYCLE_BUFFER: usize = 1024;
/// Subscriber buffer of the request service.
pub const REQUEST_BUFFER: usize = 64;
/// Subscriber buffer of the sensor, estimate and estimator-status services (as the state's).
pub const SENSOR_BUFFER: usize = 1024;

/// Subscriber buffers of the contract's services for a fleet of N (every process of a run
/// computes the same): the N = 1 depths above, fewer samples where N entries would not fit
/// [`SERVICE_BUDGET_BYTES`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Buffers {
    pub state: usize,
    pub command: usize,
    pub reference: usize,
    pub cycle: usize,
    pub request: usize,
    /// The sensor samples'.
    pub sensors: usize,
    /// The estimates' (VehicleState, as [`Buffers::state`]).
    pub estimate: usize,
    /// The estimator statuses'.
    pub status: usize,
}

impl Buffers {
    pub fn for_fleet(vehicles: u32) -> Self {
        use core::mem::size_of;
        use shared_types::{
            ActuatorCommand, CycleReport, EstimateStatus, SensorSample, VehicleState,
        };
        let n = vehicles as usize;
        Self {
            state: buffer_for(STATE_BUFFER, n, size_of::<VehicleState>()),
            command: buffer_for(COMMAND_BUFFER, n, size_of::<ActuatorCommand>()),
            reference: REFERENCE_BUFFER,
            cycle: buffer_for(CYCLE_BUFFER, n, size_of::<CycleReport>()),
            request: REQUEST_BUFFER,
            sensors: buffer_for(SENSOR_BUFFER, n, size_of::<SensorSample>()),
            estimate: buffer_for(SENSOR_BUFFER, n, size_of::<VehicleState>()),
            status: buffer_for(SENSOR_BUFFER, n, size_of::<EstimateStatus>()),
        }
    }
}

/// Errors of the transport.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// Creating or using a port failed; `source` is iceoryx2's own error.
    #[error("{what}: {source}")]
    Setup {
        what: String,
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    #[error(
        "service {service} exists with an incompatible sample layout: a peer was built from a \
         different contract version (this binary: v{ours}); rebuild all the binaries from one checkout"
    )]
    IncompatibleContract { service: String, ours: u32 },
    /// The service was created by a run sized for another fleet.
    #[error(
        "service {service} was created for a fleet of {theirs} vehicles, this process is sized \
         for {ours}; give every process of the run the same [fleet] vehicles"
    )]
    FleetSize {
        service: String,
        ours: u32,
        theirs: String,
    },
    /// Lossless delivery only: a subscriber's buffer stayed full for [`LOSSLESS_TIMEOUT`].
    #[error(
        "a subscriber took no sample for {} s (its buffer stayed full); see ipc::stuck_subscriber",
        LOSSLESS_TIMEOUT.as_secs()
    )]
    SubscriberStuck { port: u128 },
    /// [`IpcError::SubscriberStuck`] with the service and the subscriber's node named.
    #[error(
        "{service}: the subscriber of node '{node}' took no sample for {} s (its buffer stayed \
         full): it is stuck or stopped",
        LOSSLESS_TIMEOUT.as_secs()
    )]
    Stuck { service: String, node: String },
}

/// How a run's publish-subscribe services treat a subscriber whose buffer is full. The first
/// process of a run creates the services and so decides; every process of a run is given the
/// same mode by the launch script.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// Real time: the oldest sample is overwritten (iceoryx2's safe overflow); the publisher
    /// never waits, and the receiver finds the loss in the sequence numbers.
    Latest,
    /// Lockstep: no overflow; a publisher waits for room (iceoryx2's backpressure, retrying
    /// until delivered) for up to [`LOSSLESS_TIMEOUT`], then fails with
    /// [`IpcError::SubscriberStuck`]. Nothing is lost while every subscriber keeps reading.
    Lossless,
}

/// How long a publisher waits for a full subscriber under [`Delivery::Lossless`].
pub const LOSSLESS_TIMEOUT: Duration = Duration::from_secs(5);

/// Port id of the subscriber the last failed lossless delivery waited for (high, low halves).
static STUCK_PORT: [std::sync::atomic::AtomicU64; 2] = [
    std::sync::atomic::AtomicU64::new(0),
    std::sync::atomic::AtomicU64::new(0),
];

fn setup(what: impl Into<String>, e: impl std::error::Error + Send + Sync + 'static) -> IpcError {
    IpcError::Setup {
        what: what.into(),
        source: Box::new(e),
    }
}

/// Keeps iceoryx2 quiet unless IOX2_LOG_LEVEL says otherwise.
pub fn quiet_logs() {
    set_log_level_from_env_or(LogLevel::Error);
}

/// An iceoryx2 config whose files all start with `prefix` (one prefix per run), creating the
/// run's services with `delivery`.
pub fn config(prefix: &str, delivery: Delivery) -> Result<Config, IpcError> {
    services::validate_run_prefix(prefix).map_err(|e| setup("run prefix", e))?;
    let mut cfg = Config::default();
    // Applies to the services this process creates; an opener takes the service as it is.
    cfg.defaults.publish_subscribe.enable_safe_overflow = delivery == Delivery::Latest;
    cfg.global.prefix =
        FileName::new(prefix.as_bytes()).map_err(|e| setup(format!("run prefix {prefix:?}"), e))?;
    Ok(cfg)
}

/// A node named `name` under `cfg` (dead nodes of earlier runs are cleaned up on creation).
pub fn node(cfg: &Config, name: &str) -> Result<Node<Svc>, IpcError> {
    node_of::<Svc>(cfg, name)
}

/// A node of service variant `S` (e.g. `ipc_threadsafe::Service`, whose ports may be shared
/// between threads; it opens the same services as [`Svc`]).
pub fn node_of<S: Service>(cfg: &Config, name: &str) -> Result<Node<S>, IpcError> {
    let node_name = NodeName::new(name).map_err(|e| setup(format!("node name {name:?}"), e))?;
    NodeBuilder::new()
        .config(cfg)
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<S>()
        .map_err(|e| setup(format!("creating node {name}"), e))
}

fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(|e| setup(format!("service name {name}"), e))
}

/// The service attribute holding the fleet size N of the run that created a service.
pub const VEHICLES_KEY: &str = "quadsim.vehicles";
/// Publishers per service (a restarted one while the registry still holds its predecessor).
pub const MAX_PUBLISHERS: usize = 4;
/// Nodes per service.
pub const MAX_NODES: usize = 16;
/// Samples a subscriber may hold at once.
pub const MAX_BORROWED_SAMPLES: usize = 4;
/// Listeners and notifiers per event service.
pub const EVENT_MAX_LISTENERS: usize = 8;
pub const EVENT_MAX_NOTIFIERS: usize = 8;

fn vehicles_key() -> AttributeKey {
    // A short constant ASCII key: always a valid attribute key.
    AttributeKey::try_from(VEHICLES_KEY).expect("a valid attribute key")
}

/// Subscriber buffer (in samples) of a service whose samples are `entries` entries of
/// `entry_bytes` each: `base` while that fits [`SERVICE_BUDGET_BYTES`] over
/// [`MAX_SUBSCRIBERS`] subscribers, fewer for a large fleet, never under [`MIN_BUFFER`]. Every
/// process of a run computes the same from the same N.
pub fn buffer_for(base: usize, entries: usize, entry_bytes: usize) -> usize {
    let sample = entries.max(1) * entry_bytes.max(1);
    (SERVICE_BUDGET_BYTES / (MAX_SUBSCRIBERS * sample)).clamp(MIN_BUFFER.min(base), base)
}

/// Shared memory a service's subscriber buffers may take together (a fleet's samples are large).
pub const SERVICE_BUDGET_BYTES: usize = 8 << 20;
/// The smallest subscriber buffer of a large fleet's service (a host stall of 10 ms is 10 ticks).
pub const MIN_BUFFER: usize = 16;

/// Opens (or creates) a publish-subscribe service of the contract with its fixed QoS: slices of
/// `T` (one entry per vehicle), for a fleet of `vehicles` (a service created for another N is
/// refused, naming both).
pub fn pubsub<T: std::fmt::Debug + ZeroCopySend + Copy + 'static, S: Service>(
    node: &Node<S>,
    name: &str,
    buffer: usize,
    vehicles: u32,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<S, [T], ()>, IpcError> {
    let value = AttributeValue::try_from(vehicles.to_string().as_str())
        .map_err(|e| setup(format!("fleet attribute of {name}"), e))?;
    let verifier = AttributeVerifier::new()
        .require(&vehicles_key(), &value)
        .map_err(|e| setup(format!("fleet attribute of {name}"), e))?;
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<[T]>()
        .subscriber_max_buffer_size(buffer)
        .subscriber_max_borrowed_samples(MAX_BORROWED_SAMPLES)
        .history_size(0)
        .max_publishers(MAX_PUBLISHERS)
        .max_subscribers(MAX_SUBSCRIBERS)
        .max_nodes(MAX_NODES)
        .open_or_create_with_attributes(&verifier)
        .map_err(|e| {
            use iceoryx2::service::builder::publish_subscribe::{
                PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
            };
            match e {
                PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::IncompatibleTypes,
                ) => IpcError::IncompatibleContract {
                    service: name.to_string(),
                    ours: shared_types::CONTRACT_VERSION,
                },
                PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::IncompatibleAttributes,
                ) => IpcError::FleetSize {
                    service: name.to_string(),
                    ours: vehicles,
                    theirs: fleet_of::<T, _>(node, name),
                },
                e => setup(format!("opening service {name}"), e),
            }
        })
}

/// The fleet size a service was created for, as its attribute says ("?" when unreadable).
fn fleet_of<T: std::fmt::Debug + ZeroCopySend + Copy + 'static, S: Service>(
    node: &Node<S>,
    name: &str,
) -> String {
    let Ok(service) = service_name(name) else {
        return "?".into();
    };
    let Ok(svc) = node
        .service_builder(&service)
        .publish_subscribe::<[T]>()
        .open()
    else {
        return "?".into();
    };
    svc.attributes()
        .key_value(&vehicles_key(), 0)
        .map_or_else(|| "?".into(), |v| v.to_string())
}

/// Opens (or creates) an event service of the contract.
pub fn event<S: Service>(
    node: &Node<S>,
    name: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<S>, IpcError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_listeners(EVENT_MAX_LISTENERS)
        .max_notifiers(EVENT_MAX_NOTIFIERS)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| setup(format!("opening event service {name}"), e))
}

/// A publisher. On a service of [`Delivery::Latest`] it never blocks: a full subscriber loses
/// its oldest sample and sees the gap in the sequence numbers. On one of
/// [`Delivery::Lossless`] it waits for room, up to [`LOSSLESS_TIMEOUT`] (or a termination
/// request), then fails with [`IpcError::SubscriberStuck`].
pub fn publisher<T: std::fmt::Debug + ZeroCopySend + Copy + 'static, S: Service>(
    node: &Node<S>,
    name: &str,
    buffer: usize,
    vehicles: u32,
    max_entries: usize,
) -> Result<Publisher<S, [T], ()>, IpcError> {
    pubsub::<T, _>(node, name, buffer, vehicles)?
        .publisher_builder()
        .initial_max_slice_len(max_entries.max(1))
        .max_loaned_samples(2)
        .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
        .set_backpressure_handler(|info: &iceoryx2::port::BackpressureInfo| {
            if termination_requested() {
                BackpressureAction::DiscardData
            } else if info.elapsed_time >= LOSSLESS_TIMEOUT {
                STUCK_PORT[0].store((info.receiver_port_id >> 64) as u64, Ordering::Relaxed);
                STUCK_PORT[1].store(info.receiver_port_id as u64, Ordering::Relaxed);
                BackpressureAction::DiscardDataAndFail
            } else {
                BackpressureAction::Retry
            }
        })
        .create()
        .map_err(|e| setup(format!("publisher on {name}"), e))
}

/// Names the service and the stuck subscriber's node of an [`IpcError::SubscriberStuck`]
/// (registry look-ups: for the error path only); other errors pass through.
pub fn name_stuck<T: std::fmt::Debug + ZeroCopySend + Copy + 'static, S: Service>(
    node: &Node<S>,
    name: &str,
    e: IpcError,
) -> IpcError {
    match e {
        IpcError::SubscriberStuck { port } => IpcError::Stuck {
            service: name.to_string(),
            node: stuck_subscriber::<T, _>(node, name, port),
        },
        e => e,
    }
}

/// The name of the node whose subscriber on service `name` is `port` (after
/// [`IpcError::SubscriberStuck`]), or "an unknown subscriber" when it is gone.
pub fn stuck_subscriber<T: std::fmt::Debug + ZeroCopySend + Copy + 'static, S: Service>(
    node: &Node<S>,
    name: &str,
    port: u128,
) -> String {
    let unknown = || "an unknown subscriber".to_string();
    let Ok(service) = service_name(name) else {
        return unknown();
    };
    let Ok(svc) = node
        .service_builder(&service)
        .publish_subscribe::<[T]>()
        .open()
    else {
        return unknown();
    };
    let mut owner = None;
    svc.dynamic_config().list_subscribers(|d| {
        if d.subscriber_id.value() == port {
            owner = Some(d.node_id);
            CallbackProgression::Stop
        } else {
            CallbackProgression::Continue
        }
    });
    let Some(owner) = owner else {
        return unknown();
    };
    let mut found = None;
    let _ = Node::<S>::list(node.config(), |state| {
        if let NodeState::Alive(view) = &state {
            if *view.id() == owner {
                found = view.details().as_ref().map(|d| d.name().to_string());
                return CallbackProgression::Stop;
            }
        }
        CallbackProgression::Continue
    });
    found.unwrap_or_else(unknown)
}

/// A subscriber with a buffer of `depth` samples.
pub fn subscriber<T: std::fmt::Debug + ZeroCopySend + Copy + 'static, S: Service>(
    node: &Node<S>,
    name: &str,
    buffer: usize,
    depth: usize,
    vehicles: u32,
) -> Result<Subscriber<S, [T], ()>, IpcError> {
    pubsub::<T, _>(node, name, buffer, vehicles)?
        .subscriber_builder()
        .buffer_size(depth.min(buffer))
        .create()
        .map_err(|e| setup(format!("subscriber on {name}"), e))
}

pub fn notifier<S: Service>(node: &Node<S>, name: &str) -> Result<Notifier<S>, IpcError> {
    event(node, name)?
        .notifier_builder()
        .create()
        .map_err(|e| setup(format!("notifier on {name}"), e))
}

pub fn listener<S: Service>(node: &Node<S>, name: &str) -> Result<Listener<S>, IpcError> {
    event(node, name)?
        .listener_builder()
        .create()
        .map_err(|e| setup(format!("listener on {name}"), e))
}

/// Publishes one sample (a slice of `entries`) through a zero-copy loan. Returns the number of
/// receivers.
#[inline]
pub fn publish<T: std::fmt::Debug + ZeroCopySend + Copy, S: Service>(
    publisher: &Publisher<S, [T], ()>,
    entries: &[T],
) -> Result<usize, IpcError> {
    let sample = publisher
        .loan_slice_uninit(entries.len())
        .map_err(|e| setup("loan", e))?;
    sample
        .write_from_slice(entries)
        .send()
        .map_err(|e| match e {
            iceoryx2::port::SendError::UnableToDeliver => IpcError::SubscriberStuck {
                port: (u128::from(STUCK_PORT[0].load(Ordering::Relaxed)) << 64)
                    | u128::from(STUCK_PORT[1].load(Ordering::Relaxed)),
            },
            e => setup("send", e),
        })
}

/// Number of subscribers and publishers currently connected to a service.
pub fn peers<T: std::fmt::Debug + ZeroCopySend + Copy + 'static, S: Service>(
    node: &Node<S>,
    name: &str,
    buffer: usize,
    vehicles: u32,
) -> Result<(usize, usize), IpcError> {
    let svc = pubsub::<T, _>(node, name, buffer, vehicles)?;
    let d = svc.dynamic_config();
    Ok((d.number_of_subscribers(), d.number_of_publishers()))
}

/// Why a wait ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// The listener has events.
    Ready,
    /// The timeout passed.
    Timeout,
    /// A signal arrived (check [`termination_requested`]).
    Interrupted,
}

/// Raw fd of a listener, for `ppoll`.
pub fn listener_fd(listener: &Listener<Svc>) -> i32 {
    // SAFETY: the fd stays valid as long as the listener lives; we only poll it.
    unsafe { listener.file_descriptor().native_handle() }
}

/// Waits until `fd` is readable or `timeout_ns` passes (None: forever). One `ppoll`.
#[inline]
pub fn wait_readable(fd: i32, timeout_ns: Option<u64>) -> Wake {
    let mut pfd = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let ts;
    let ts_ptr = match timeout_ns {
        Some(ns) => {
            ts = libc::timespec {
                tv_sec: (ns / 1_000_000_000) as libc::time_t,
                tv_nsec: (ns % 1_000_000_000) as libc::c_long,
            };
            &ts as *const libc::timespec
        }
        None => std::ptr::null(),
    };
    // SAFETY: one valid pollfd; ts_ptr is null or points to a live timespec.
    let rc = unsafe { libc::ppoll(&mut pfd, 1, ts_ptr, std::ptr::null()) };
    if rc > 0 {
        Wake::Ready
    } else if rc == 0 {
        Wake::Timeout
    } else {
        Wake::Interrupted
    }
}

/// Drains every pending event of a listener (non-blocking); returns how many there were.
#[inline]
pub fn drain(listener: &Listener<Svc>) -> u64 {
    listener.try_wait(|_| {}).unwrap_or(0)
}

static TERMINATE: AtomicBool = AtomicBool::new(false);

extern "C" fn on_terminate(_: libc::c_int) {
    TERMINATE.store(true, Ordering::SeqCst);
}

/// Installs SIGINT/SIGTERM handlers that only set a flag (no SA_RESTART, so a blocked `ppoll`
/// returns at once), and sets this thread's timer slack to 1 ns.
pub fn install_termination_handler() {
    // SAFETY: installs an async-signal-safe handler (one atomic store).
    unsafe {
        let mut action: libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = on_terminate as *const () as usize;
        libc::sigemptyset(&mut action.sa_mask);
        action.sa_flags = 0;
        libc::sigaction(libc::SIGINT, &action, std::ptr::null_mut());
        libc::sigaction(libc::SIGTERM, &action, std::ptr::null_mut());
        libc::prctl(libc::PR_SET_TIMERSLACK, 1, 0, 0, 0);
    }
}

/// True once SIGINT or SIGTERM arrived.
#[inline]
pub fn termination_requested() -> bool {
    TERMINATE.load(Ordering::Relaxed)
}

/// Writes `line` to the readiness file (a FIFO opened by the launch script), if one was given.
pub fn signal_ready(path: Option<&std::path::Path>, line: &str) -> std::io::Result<()> {
    use std::io::Write;
    if let Some(p) = path {
        let mut f = std::fs::OpenOptions::new().write(true).open(p)?;
        writeln!(f, "{line}")?;
    }
    Ok(())
}

/// Polls `ready` every millisecond until it returns true or `timeout` passes (start-up only).
pub fn wait_until(
    timeout: Duration,
    mut ready: impl FnMut() -> Result<bool, IpcError>,
) -> Result<bool, IpcError> {
    let start = std::time::Instant::now();
    loop {
        if ready()? {
            return Ok(true);
        }
        if start.elapsed() >= timeout || termination_requested() {
            return Ok(false);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// Names of the live nodes under `cfg`'s prefix; dead nodes (of a process killed with SIGKILL)
/// are cleaned up on the way through iceoryx2's own stale-resource removal, never by hand.
pub fn live_nodes(cfg: &Config) -> Result<(Vec<String>, u64), IpcError> {
    let mut alive = Vec::new();
    let mut cleaned = 0u64;
    Node::<Svc>::list(cfg, |state| {
        match state {
            NodeState::Alive(view) => {
                let name = view
                    .details()
                    .as_ref()
                    .map_or_else(|| "?".to_string(), |d| d.name().to_string());
                alive.push(name);
            }
            NodeState::Dead(view) => {
                if view.try_remove_stale_resources().is_ok() {
                    cleaned += 1;
                }
            }
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
        }
        CallbackProgression::Continue
    })
    .map_err(|e| setup("listing nodes", e))?;
    Ok((alive, cleaned))
}

/// Busy-polls `subscriber` for up to `spin_ns` (the polling wake-up setting); true when samples
/// are there. 0 returns at once. Spinning suits a loop with a CPU of its own under SCHED_OTHER
/// (under SCHED_FIFO the kernel's RT throttling stops a spinner for 50 ms of every second).
#[inline]
pub fn spin_for_samples<T: std::fmt::Debug + ZeroCopySend>(
    subscriber: &Subscriber<Svc, [T], ()>,
    spin_ns: u64,
) -> bool {
    spin(subscriber, spin_ns, u64::MAX)
}

/// [`spin_for_samples`] for a loop whose CPU a thread of the other process needs meanwhile (a
/// lockstep fleet on two CPUs, each loop with a crew helper on the other one): after the first
/// [`PURE_SPIN_NS`], each look that finds nothing yields the CPU (`sched_yield`), so that the
/// peer's helper computes instead of waiting for the spinner's time slice to end. Not for a
/// loop alone on its CPU: there a yield buys nothing, and under a CPU hog (stress-ng) each one
/// hands it a whole time slice.
#[inline]
pub fn spin_for_samples_giving_way<T: std::fmt::Debug + ZeroCopySend>(
    subscriber: &Subscriber<Svc, [T], ()>,
    spin_ns: u64,
) -> bool {
    spin(subscriber, spin_ns, PURE_SPIN_NS)
}

#[inline]
fn spin<T: std::fmt::Debug + ZeroCopySend>(
    subscriber: &Subscriber<Svc, [T], ()>,
    spin_ns: u64,
    pure_ns: u64,
) -> bool {
    if spin_ns == 0 {
        return false;
    }
    let start = crate::clock::monotonic_ns();
    let end = start + spin_ns;
    let pure_until = start.saturating_add(pure_ns);
    loop {
        if subscriber.has_samples().unwrap_or(false) {
            return true;
        }
        let now = crate::clock::monotonic_ns();
        if now >= end {
            return false;
        }
        if now < pure_until {
            std::hint::spin_loop();
        } else {
            yield_cpu();
        }
    }
}

/// How long [`spin_for_samples_giving_way`] spins without yielding the CPU, ns.
pub const PURE_SPIN_NS: u64 = 5_000;

/// Gives the CPU to another runnable thread of this CPU, if there is one (`sched_yield`).
#[inline]
pub fn yield_cpu() {
    // SAFETY: sched_yield takes no argument and cannot fail on Linux.
    unsafe {
        libc::sched_yield();
    }
}

/// Liveness of a peer node, by name, under `cfg`'s prefix.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Peer {
    Alive,
    /// Only dead nodes of that name (their stale resources were removed on the way).
    Dead,
    Absent,
}

/// Looks a peer up in iceoryx2's node registry (not for a 1 kHz path: it scans a directory).
pub fn peer(cfg: &Config, name: &str) -> Peer {
    let mut alive = false;
    let mut dead = false;
    let _ = Node::<Svc>::list(cfg, |state| {
        match state {
            NodeState::Alive(view) => {
                if view
                    .details()
                    .as_ref()
                    .is_some_and(|d| d.name().as_str() == name)
                {
                    alive = true;
                }
            }
            NodeState::Dead(view) => {
                if view
                    .details()
                    .as_ref()
                    .is_some_and(|d| d.name().as_str() == name)
                {
                    dead = true;
                }
                let _ = view.try_remove_stale_resources();
            }
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
        }
        CallbackProgression::Continue
    });
    if alive {
        Peer::Alive
    } else if dead {
        Peer::Dead
    } else {
        Peer::Absent
    }
}

/// A sample loaned from a [`Sender`]: its entries are written where its subscribers read them.
pub struct Loan<T: std::fmt::Debug + ZeroCopySend + Copy + 'static> {
    sample: iceoryx2::sample_mut_uninit::SampleMutUninit<Svc, [std::mem::MaybeUninit<T>], ()>,
}

impl<T: std::fmt::Debug + ZeroCopySend + Copy + 'static> Loan<T> {
    /// The entries, to write.
    #[inline]
    pub fn entries(&mut self) -> &mut [std::mem::MaybeUninit<T>] {
        self.sample.payload_mut()
    }
}

/// One outgoing service of a node: its publisher, the event that wakes its subscribers (if
/// any), and the count of samples sent (one zero-copy loan each, a slice of entries). A failed
/// delivery names the service and the stuck subscriber's node ([`name_stuck`]).
pub struct Sender<'n, T: std::fmt::Debug + ZeroCopySend + Copy + 'static> {
    node: &'n Node<Svc>,
    name: String,
    buffer: usize,
    vehicles: u32,
    publisher: Publisher<Svc, [T], ()>,
    event: Option<Notifier<Svc>>,
    /// Samples sent.
    pub sent: u64,
}

impl<'n, T: std::fmt::Debug + ZeroCopySend + Copy + 'static> Sender<'n, T> {
    /// A publisher on service `name` (subscriber buffers of `buffer`, a fleet of `vehicles`,
    /// slices of up to `max_entries`), and a notifier on `event` when given.
    pub fn new(
        node: &'n Node<Svc>,
        name: &str,
        buffer: usize,
        vehicles: u32,
        max_entries: usize,
        event: Option<&str>,
    ) -> Result<Self, IpcError> {
        Ok(Self {
            node,
            name: name.to_string(),
            buffer,
            vehicles,
            publisher: publisher::<T, _>(node, name, buffer, vehicles, max_entries)?,
            event: event.map(|e| notifier(node, e)).transpose()?,
            sent: 0,
        })
    }

    /// Publishes `entries` as one sample without waking anyone.
    #[inline]
    pub fn publish(&mut self, entries: &[T]) -> Result<(), IpcError> {
        publish(&self.publisher, entries)
            .map_err(|e| name_stuck::<T, _>(self.node, &self.name, e))?;
        self.sent += 1;
        Ok(())
    }

    /// Loans a sample of `entries` entries, to be written in place (in the shared memory, no
    /// staging copy) and sent by [`Sender::send_loan`]; dropped unsent, it goes back.
    #[inline]
    pub fn loan(&mut self, entries: usize) -> Result<Loan<T>, IpcError> {
        let sample = self
            .publisher
            .loan_slice_uninit(entries)
            .map_err(|e| setup("loan", e))?;
        Ok(Loan { sample })
    }

    /// Sends `loan`, each entry passed through `stamp` first (its publish time), and wakes
    /// the subscribers.
    ///
    /// # Safety
    /// Every entry of `loan` has been written ([`Loan::entries`]).
    #[inline]
    pub unsafe fn send_loan(
        &mut self,
        loan: Loan<T>,
        stamp: impl FnMut(&mut T),
    ) -> Result<(), IpcError> {
        // SAFETY: the caller wrote every entry.
        let mut sample = unsafe { loan.sample.assume_init() };
        sample.payload_mut().iter_mut().for_each(stamp);
        sample
            .send()
            .map_err(|e| match e {
                iceoryx2::port::SendError::UnableToDeliver => IpcError::SubscriberStuck {
                    port: (u128::from(STUCK_PORT[0].load(Ordering::Relaxed)) << 64)
                        | u128::from(STUCK_PORT[1].load(Ordering::Relaxed)),
                },
                e => setup("send", e),
            })
            .map_err(|e| name_stuck::<T, _>(self.node, &self.name, e))?;
        self.sent += 1;
        self.notify();
        Ok(())
    }

    /// Wakes the subscribers waiting on the event (a lost wake-up only delays them).
    #[inline]
    pub fn notify(&self) {
        if let Some(n) = &self.event {
            let _ = n.notify();
        }
    }

    /// Publishes `entries` as one sample and wakes the subscribers.
    #[inline]
    pub fn send(&mut self, entries: &[T]) -> Result<(), IpcError> {
        self.publish(entries)?;
        self.notify();
        Ok(())
    }

    /// (subscribers, publishers) connected to the service now.
    pub fn peers(&self) -> Result<(usize, usize), IpcError> {
        peers::<T, _>(self.node, &self.name, self.buffer, self.vehicles)
    }
}
