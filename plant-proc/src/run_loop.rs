//! The plant's loop: the [`PlantNode`] driven by CLOCK_MONOTONIC and iceoryx2. What happens in
//! a tick is the node's; here is only when (absolute deadlines, waiting on the command event,
//! lockstep's wait for every command) and through which ports.

use crate::trajectory_writer::{Live, TimedOut, TrajectoryWriter};
use plant::node::PlantNode;
use plant::PlantError;
use runtime::clock::{monotonic_ns, sleep_until};
use runtime::crew::Crew;
use runtime::histogram::Latency;
use runtime::inbox::Refusal;
use runtime::ipc::{self, IpcError, Sender, Svc, Wake};
use runtime::liveness::Watchdog;
use runtime::steady::{Mark, Steady};
use shared_types::{
    ActuatorCommand, CycleReport, EstimateStatus, SensorSample, VehicleState, FLAG_END_OF_RUN,
};
use std::sync::atomic::Ordering;
use std::time::Duration;

/// Steady state starts after this many ticks (allocation accounting).
const WARMUP: u64 = 1000;

/// The plant's ports.
pub struct Ports<'n> {
    pub states: Sender<'n, VehicleState>,
    /// The sensors' readings, before each state (`[sensors]` enabled).
    pub sensors: Option<Sender<'n, SensorSample>>,
    /// The estimator's statuses (`[sensors]` enabled): its deadline evidence.
    pub statuses: Option<iceoryx2::port::subscriber::Subscriber<Svc, [EstimateStatus], ()>>,
    pub cycles: Sender<'n, CycleReport>,
    pub commands: iceoryx2::port::subscriber::Subscriber<Svc, [ActuatorCommand], ()>,
    pub command_event: iceoryx2::port::listener::Listener<Svc>,
    /// Who computes the fleet's chunks each tick: the loop's thread, and a helper.
    pub crew: Crew,
}

/// How the loop waits.
pub struct Options {
    pub lockstep: bool,
    /// Busy-poll for the command this long before blocking, ns.
    pub poll_ns: u64,
    /// Lockstep: no command for this long and the controller is gone.
    pub command_timeout: Duration,
    /// Contract version stamped on the states.
    pub version: u32,
}

/// Why the loop stopped before the last tick.
#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    #[error("the controller stopped answering: no command for state {tick} within {} s", .timeout.as_secs_f64())]
    ControllerSilent { tick: u64, timeout: Duration },
    #[error("tick {tick}: {source} ({} s)", ipc::LOSSLESS_TIMEOUT.as_secs())]
    TrajectoryWriter { tick: u64, source: TimedOut },
    #[error("tick {tick}: {what}: {source}")]
    Delivery {
        tick: u64,
        what: &'static str,
        source: IpcError,
    },
    #[error("receiving commands: {0:?}")]
    Receive(iceoryx2::port::ReceiveError),
    #[error(transparent)]
    Contract(#[from] Refusal),
    #[error(transparent)]
    Plant(#[from] PlantError),
}

/// The loop's histograms.
pub struct Histograms {
    pub wake: Latency,
    pub round_trip: Latency,
    pub slack: Latency,
    /// The plant's own work of a tick: from its look at the deadline to the next states sent
    /// (settle, trajectory hand-over, cycle reports, RK4 of every vehicle, the states).
    pub compute: Latency,
}

impl Histograms {
    pub fn all(&self) -> [&Latency; 4] {
        [&self.wake, &self.round_trip, &self.slack, &self.compute]
    }
}

/// What the loop did.
pub struct Run {
    pub failure: Option<LoopError>,
    pub interrupted: bool,
    pub wall_s: f64,
    pub histograms: Histograms,
    pub steady: Option<Steady>,
}

/// Runs every tick of `node`, then the grace period for commands still in flight.
pub fn run(
    node: &mut PlantNode,
    ports: &mut Ports<'_>,
    csv: &mut TrajectoryWriter,
    live: &Live,
    watchdog: &Watchdog,
    options: &Options,
) -> Run {
    let mut h = Histograms {
        wake: Latency::new("plant_wake_jitter"),
        round_trip: Latency::new("round_trip"),
        slack: Latency::new("deadline_slack"),
        compute: Latency::new("plant_compute"),
    };
    let t0 = monotonic_ns() + 2 * node.period_ns();
    node.start(t0);
    if !options.lockstep {
        sleep_until(t0);
    }
    let wall_start = monotonic_ns();
    let mut mark: Option<Mark> = None;
    let mut interrupted = false;
    let failure = (|| -> Result<(), LoopError> {
        let publish = node.prepare_states(options.version);
        send_state(node, ports, publish)?;
        while !node.done() {
            if !wait_for_answer(node, ports, options, &mut h)? {
                interrupted = true;
                return Ok(());
            }
            let deadline = node.deadline();
            if !options.lockstep {
                sleep_until(deadline);
            }
            let looked = monotonic_ns();
            // Settle tick k, step, and prepare the states of k + 1, in one pass over the fleet,
            // the states written straight into their loan (no staging copy).
            let mut loan = ports
                .states
                .loan(node.vehicles() as usize)
                .map_err(|source| LoopError::Delivery {
                    tick: node.tick(),
                    what: "state",
                    source,
                })?;
            let (settled, publish) = node.advance_into(
                &mut ports.crew,
                looked,
                watchdog.gone(),
                options.version,
                loan.entries(),
            )?;
            let k = settled.tick;
            if let Some(l) = settled.lateness_ns {
                h.wake.record(l);
            }
            if let Some(s) = settled.slack_ns {
                h.slack.record(s);
            }
            let round_trip_ns = settled.round_trip_ns.unwrap_or(0);
            // Lockstep has no deadline: the loop waits for the CSV writer, so no row is lost.
            let wait = options.lockstep.then_some(ipc::LOSSLESS_TIMEOUT);
            csv.push_tick(node.rows(), round_trip_ns, wait)
                .map_err(|source| LoopError::TrajectoryWriter { tick: k, source })?;
            let counts = node.counts();
            live.host_stalls
                .store(counts.not_our_code(), Ordering::Relaxed);
            live.loop_misses
                .store(counts.code_misses(), Ordering::Relaxed);
            live.health_flagged
                .store(node.health_flagged(), Ordering::Relaxed);
            live.link_misses
                .store(counts.link_misses, Ordering::Relaxed);
            // For recorders: what happened to the states of tick k (no wake-up event:
            // recorders poll). Not written when nobody reads them.
            if node.cycle_reports() {
                let t = monotonic_ns();
                for report in node.reports_mut() {
                    report.header.publish_time_ns = t;
                }
                // A failed delivery (lockstep: a stuck subscriber) ends the run with its report.
                ports
                    .cycles
                    .publish(node.reports())
                    .map_err(|source| LoopError::Delivery {
                        tick: k,
                        what: "cycle report",
                        source,
                    })?;
            }
            let sent = send_state_loan(node, ports, publish.then_some(loan))?;
            h.compute.record(sent.saturating_sub(looked));
            if node.tick() == WARMUP {
                mark = Some(Mark::take(loans(ports), node.tick()));
            }
        }
        Ok(())
    })()
    .err();
    let wall_s = (monotonic_ns() - wall_start) as f64 * 1e-9;
    let steady = mark.map(|m| m.since(loans(ports), node.tick()));
    finish(node, ports, options);
    Run {
        failure,
        interrupted,
        wall_s,
        histograms: h,
        steady,
    }
}

fn loans(ports: &Ports<'_>) -> u64 {
    ports.states.sent + ports.cycles.sent + ports.sensors.as_ref().map_or(0, |s| s.sent)
}

/// Publishes the node's prepared states (unless fault injection dropped them, `publish`
/// false), stamped right before the send; returns that time.
fn send_state(
    node: &mut PlantNode,
    ports: &mut Ports<'_>,
    publish: bool,
) -> Result<u64, LoopError> {
    let t = monotonic_ns();
    // The sensors first: the estimator between the plant and the controller starts sooner.
    if let Some(sensors) = ports.sensors.as_mut() {
        sensors
            .send(node.sensor_samples(t))
            .map_err(|source| LoopError::Delivery {
                tick: node.tick(),
                what: "sensor sample",
                source,
            })?;
    }
    if publish {
        node.stamp_states(t);
        ports
            .states
            .send(node.states())
            .map_err(|source| LoopError::Delivery {
                tick: node.tick(),
                what: "state",
                source,
            })?;
    }
    node.state_sent(t);
    Ok(t)
}

/// Publishes the states written into `loan` by [`PlantNode::advance_into`] (`None`: fault
/// injection dropped them), stamped right before the send; returns that time.
fn send_state_loan(
    node: &mut PlantNode,
    ports: &mut Ports<'_>,
    loan: Option<ipc::Loan<VehicleState>>,
) -> Result<u64, LoopError> {
    let t = monotonic_ns();
    // The sensors first: the estimator between the plant and the controller starts sooner.
    if let Some(sensors) = ports.sensors.as_mut() {
        sensors
            .send(node.sensor_samples(t))
            .map_err(|source| LoopError::Delivery {
                tick: node.tick(),
                what: "sensor sample",
                source,
            })?;
    }
    if let Some(loan) = loan {
        // SAFETY: advance_into wrote every vehicle's slot of the loan.
        unsafe {
            ports
                .states
                .send_loan(loan, |s| s.header.publish_time_ns = t)
        }
        .map_err(|source| LoopError::Delivery {
            tick: node.tick(),
            what: "state",
            source,
        })?;
    }
    node.state_sent(t);
    Ok(t)
}

/// Takes commands until the current state has its answer, its deadline passes (real time) or
/// the controller is silent too long (lockstep). `Ok(false)`: termination requested.
fn wait_for_answer(
    node: &mut PlantNode,
    ports: &mut Ports<'_>,
    options: &Options,
    h: &mut Histograms,
) -> Result<bool, LoopError> {
    let deadline = node.deadline();
    let fd = ipc::listener_fd(&ports.command_event);
    loop {
        let t = monotonic_ns();
        // The estimator's evidence of a tick comes before the command that answers it.
        if let Some(statuses) = ports.statuses.as_ref() {
            while let Some(s) = statuses.receive().map_err(LoopError::Receive)? {
                node.on_estimator_statuses(s.payload());
            }
        }
        while let Some(c) = ports.commands.receive().map_err(LoopError::Receive)? {
            let had = node.answered();
            node.on_commands(c.payload(), t)?;
            if !had && node.answered() {
                h.round_trip.record(node.round_trip_ns());
            }
        }
        if ipc::termination_requested() {
            return Ok(false);
        }
        if node.answered() {
            return Ok(true);
        }
        let now = monotonic_ns();
        let spin = if options.lockstep {
            options.poll_ns
        } else {
            options.poll_ns.min(deadline.saturating_sub(now))
        };
        // With a crew helper, the controller's helper computes on this CPU meanwhile.
        let polled = if ports.crew.threads() > 1 {
            ipc::spin_for_samples_giving_way(&ports.commands, spin)
        } else {
            ipc::spin_for_samples(&ports.commands, spin)
        };
        if polled {
            continue;
        }
        let timeout = if options.lockstep {
            if now - node.state_publish_ns() > options.command_timeout.as_nanos() as u64 {
                return Err(LoopError::ControllerSilent {
                    tick: node.tick(),
                    timeout: options.command_timeout,
                });
            }
            100_000_000
        } else {
            if now >= deadline {
                return Ok(true);
            }
            deadline - now
        };
        // Events are drained only after a wake-up: when commands are found by polling, notify
        // and receive make no syscall at all.
        if ipc::wait_readable(fd, Some(timeout)) == Wake::Ready {
            ipc::drain(&ports.command_event);
        }
    }
}

/// After the loop: tells a run stopped early that it is over, then settles the commands still
/// in flight (a short grace period) and closes the accounting.
fn finish(node: &mut PlantNode, ports: &mut Ports<'_>, options: &Options) {
    if !node.done() {
        // Stopped early: tell the controller (and through it the planner) the run is over.
        let states = node.end_of_run_states(monotonic_ns(), options.version);
        debug_assert!(states.iter().all(|s| s.header.flags & FLAG_END_OF_RUN != 0));
        let _ = ports.states.send(states);
        if let Some(sensors) = ports.sensors.as_mut() {
            // The end of the run reaches a controller on the estimate through the estimator.
            let _ = sensors.send(node.sensor_samples(monotonic_ns()));
        }
    }
    let fd = ipc::listener_fd(&ports.command_event);
    let grace_end = monotonic_ns() + 2 * node.period_ns();
    while monotonic_ns() < grace_end {
        ipc::wait_readable(fd, Some(grace_end.saturating_sub(monotonic_ns())));
        ipc::drain(&ports.command_event);
        while let Ok(Some(c)) = ports.commands.receive() {
            node.on_commands_after_end(c.payload());
        }
    }
    node.close();
}
