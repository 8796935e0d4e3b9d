//! The controller's loop: the [`ControllerNode`] driven by the state event and iceoryx2. What
//! is answered, and how, is the node's; here is only when (wake-ups, lockstep's wait for the
//! planner, the plant's liveness) and through which ports.

use controller::node::{ControllerNode, Taken, Window};
use controller::ControlLaw;
use runtime::alloc::malloc_arena;
use runtime::clock::{monotonic_ns, thread_cpu_ns};
use runtime::crew::Crew;
use runtime::histogram::Latency;
use runtime::inbox::Refusal;
use runtime::ipc::{self, IpcError, Sender, Svc, Wake};
use runtime::liveness::Watchdog;
use runtime::realtime::{self, MemoryLock};
use runtime::steady::{Mark, Steady};
use shared_types::{
    ActuatorCommand, ReferenceRequest, ReferenceSample, VehicleState, FLAG_END_OF_RUN,
    FLAG_LOCKSTEP,
};
use std::time::Duration;

/// Steady state starts after this many commands (allocation accounting).
const WARMUP: u64 = 1000;
/// Lockstep: the planner must publish the reference a state needs within this time.
const PLANNER_TIMEOUT: Duration = Duration::from_secs(5);

type Subscriber<T> = iceoryx2::port::subscriber::Subscriber<Svc, [T], ()>;
type Listener = iceoryx2::port::listener::Listener<Svc>;

/// The controller's ports.
pub struct Ports<'n> {
    pub states: Subscriber<VehicleState>,
    pub state_event: Listener,
    pub commands: Sender<'n, ActuatorCommand>,
    pub references: Subscriber<ReferenceSample>,
    pub reference_event: Listener,
    pub requests: Sender<'n, ReferenceRequest>,
    /// Contract version stamped on what this controller publishes.
    pub version: u32,
    /// Fleet size N stamped on what this controller publishes.
    pub vehicles: u32,
    /// Who computes the fleet's commands each tick: the loop's thread, and a helper.
    pub crew: Crew,
}

/// Why the loop stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    #[error("no state from the plant for {} s; is plant-proc running with --prefix {prefix}?", .timeout.as_secs_f64())]
    PlantSilent { timeout: Duration, prefix: String },
    #[error("the planner stopped publishing (no reference for tick {tick} within {} s)", PLANNER_TIMEOUT.as_secs())]
    PlannerSilent { tick: u64 },
    #[error("receiving: {0:?}")]
    Receive(iceoryx2::port::ReceiveError),
    #[error(transparent)]
    Contract(#[from] Refusal),
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

impl From<iceoryx2::port::ReceiveError> for LoopError {
    fn from(e: iceoryx2::port::ReceiveError) -> Self {
        Self::Receive(e)
    }
}

impl Ports<'_> {
    /// Asks the planner for `window`.
    pub fn request(&mut self, window: Window, flags: u32) -> Result<(), IpcError> {
        let r = window.request(self.version, self.vehicles, flags, monotonic_ns());
        self.requests.send(&[r])
    }

    /// Tells the planner the run is over.
    pub fn end_of_run(&mut self) -> Result<(), IpcError> {
        self.request(
            Window {
                from: 0,
                horizon: 0,
            },
            FLAG_END_OF_RUN,
        )
    }

    /// Hands every reference received to the node.
    pub fn take_references<L: ControlLaw>(
        &mut self,
        node: &mut ControllerNode<L>,
    ) -> Result<(), LoopError> {
        while let Some(sample) = self.references.receive()? {
            for r in sample.payload() {
                node.on_reference(r)?;
            }
        }
        Ok(())
    }

    /// Waits (10 ms at a time) until `ready(node)`, for at most `timeout`. `Ok(false)`: timed
    /// out or termination requested.
    pub fn wait_for_references<L: ControlLaw>(
        &mut self,
        node: &mut ControllerNode<L>,
        ready: impl Fn(&ControllerNode<L>) -> bool,
        timeout: Duration,
    ) -> Result<bool, LoopError> {
        let fd = ipc::listener_fd(&self.reference_event);
        let since = monotonic_ns();
        loop {
            self.take_references(node)?;
            if ready(node) {
                return Ok(true);
            }
            if ipc::termination_requested() || monotonic_ns() - since > timeout.as_nanos() as u64 {
                return Ok(false);
            }
            if ipc::wait_readable(fd, Some(10_000_000)) == Wake::Ready {
                ipc::drain(&self.reference_event);
            }
        }
    }
}

/// The peers the loop watches (from their own threads).
pub struct Watch {
    pub plant: Watchdog,
    pub planner: Watchdog,
}

/// How the loop waits.
pub struct Options {
    /// The run's prefix (named in errors).
    pub prefix: String,
    pub poll_ns: u64,
    pub wait_for_plant: bool,
    pub plant_timeout: Duration,
    pub mlock: MemoryLock,
}

/// How the loop ended without an error.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum End {
    RunOver,
    Interrupted,
    PlantGone,
}

impl End {
    pub fn as_str(&self) -> &'static str {
        match self {
            End::RunOver => "end of run",
            End::Interrupted => "interrupted",
            End::PlantGone => "the plant is gone",
        }
    }
}

/// The heap when the steady state began (the controller settles it then).
#[derive(Debug, Clone, Copy, Default)]
pub struct Heap {
    pub rss_start: Option<u64>,
    pub locked: Option<u64>,
    pub arena_start: u64,
}

/// What the loop did.
pub struct Run {
    pub end: Result<End, LoopError>,
    pub wake: Latency,
    pub compute: Latency,
    pub steady: Option<Steady>,
    pub heap: Heap,
}

/// Answers states until the end of the run.
pub fn run<L: ControlLaw>(
    node: &mut ControllerNode<L>,
    ports: &mut Ports<'_>,
    watch: &Watch,
    options: &Options,
) -> Run {
    let mut h = (
        Latency::new("controller_wake"),
        Latency::new("controller_compute"),
    );
    let mut marks = None;
    let end = answer_all(node, ports, watch, options, &mut h, &mut marks);
    let loans = ports.commands.sent + ports.requests.sent;
    let cycles = node.counts().commands_computed;
    Run {
        end,
        wake: h.0,
        compute: h.1,
        steady: marks.map(|(m, _): (Mark, Heap)| m.since(loans, cycles)),
        heap: marks.map(|(_, heap)| heap).unwrap_or_default(),
    }
}

fn answer_all<L: ControlLaw>(
    node: &mut ControllerNode<L>,
    ports: &mut Ports<'_>,
    watch: &Watch,
    options: &Options,
    (wake, compute): &mut (Latency, Latency),
    marks: &mut Option<(Mark, Heap)>,
) -> Result<End, LoopError> {
    let state_fd = ipc::listener_fd(&ports.state_event);
    let mut last_state_ns = monotonic_ns();
    let mut planner_gone_reported = false;
    loop {
        // Found by polling: no syscall; woken by the event: drain it.
        // With a crew helper, the plant's helper computes on this CPU meanwhile.
        let polled = if ports.crew.threads() > 1 {
            ipc::spin_for_samples_giving_way(&ports.states, options.poll_ns)
        } else {
            ipc::spin_for_samples(&ports.states, options.poll_ns)
        };
        let woke = if polled {
            Wake::Ready
        } else {
            ipc::wait_readable(state_fd, Some(20_000_000))
        };
        let t_wake = monotonic_ns();
        if ipc::termination_requested() {
            return Ok(End::Interrupted);
        }
        if woke == Wake::Timeout {
            // 20 ms without a state: is the plant still there? (its watchdog looks now; the
            // answer is read at this or the next timeout)
            watch.plant.look_now();
            if watch.plant.gone() && !options.wait_for_plant {
                return Ok(End::PlantGone);
            }
            if t_wake - last_state_ns > options.plant_timeout.as_nanos() as u64
                && !options.wait_for_plant
            {
                return Err(LoopError::PlantSilent {
                    timeout: options.plant_timeout,
                    prefix: options.prefix.clone(),
                });
            }
            continue;
        }
        if woke == Wake::Ready && !polled {
            ipc::drain(&ports.state_event);
        }
        // The newest state sample is answered where it arrived (zero copy); older ones go
        // back to the plant as soon as a newer one is here.
        let mut newest = None;
        while let Some(s) = ports.states.receive()? {
            node.take_state(s.payload())?;
            newest = Some(s);
        }
        let (k, flags, publish_time_ns) = match node.next_state() {
            None => continue,
            Some(Taken::EndOfRun) => return Ok(End::RunOver),
            Some(Taken::Rejected { publish_time_ns }) => {
                last_state_ns = t_wake;
                wake.record(t_wake.saturating_sub(publish_time_ns));
                continue;
            }
            Some(Taken::Answer {
                seq,
                flags,
                publish_time_ns,
                ..
            }) => (seq, flags, publish_time_ns),
        };
        let Some(batch) = newest else { continue };
        // The evidence for the plant's miss attribution: this thread's CPU time over the
        // compute (a syscall each end; not in lockstep, which has no deadline and where two
        // syscalls a step cost a third of the step rate).
        let lockstep = flags & FLAG_LOCKSTEP != 0;
        let cpu_wake = if lockstep { 0 } else { thread_cpu_ns() };
        last_state_ns = t_wake;
        wake.record(t_wake.saturating_sub(publish_time_ns));
        ports.take_references(node)?;
        if let Some(w) = node.reference_request(k) {
            ports.request(w, 0)?;
        }
        if lockstep
            && !node.has_reference(k)
            && !ports.wait_for_references(node, |n| n.has_reference(k), PLANNER_TIMEOUT)?
            && !ipc::termination_requested()
        {
            // Lockstep is exact: wait for the planner rather than hold a reference.
            return Err(LoopError::PlannerSilent { tick: k });
        }
        // The commands are written straight into their loan (no staging copy).
        let mut loan = ports.commands.loan(node.vehicles() as usize)?;
        let answer = node.answer_into(&mut ports.crew, batch.payload(), loan.entries());
        drop(batch);
        let compute_cpu_ns = if lockstep {
            0
        } else {
            thread_cpu_ns().saturating_sub(cpu_wake)
        };
        let t_pub = monotonic_ns();
        if answer.publish {
            let version = ports.version;
            // SAFETY: answer_into wrote every vehicle's slot of the loan.
            unsafe {
                ports.commands.send_loan(loan, |command| {
                    command.state_received_ns = t_wake;
                    command.header.version = version;
                    command.compute_cpu_ns = compute_cpu_ns;
                    command.header.publish_time_ns = t_pub;
                })
            }?;
        }
        compute.record(t_pub - t_wake);
        if answer.held_reference
            && node.tracking()
            && !planner_gone_reported
            && watch.planner.gone()
        {
            planner_gone_reported = true;
            let p = node.last_reference().position;
            eprintln!(
                "controller-proc: the planner is gone at tick {k}: holding the last reference position ({:.3}, {:.3}, {:.3})",
                p[0], p[1], p[2]
            );
        }
        // Off the critical path: keep the planner ahead.
        if let Some(w) = answer.then_request {
            ports.request(w, 0)?;
        }
        if node.counts().commands_computed == WARMUP {
            // The steady state begins: settle the heap, then take the marks.
            let heap = Heap {
                locked: realtime::settle_heap(options.mlock),
                rss_start: realtime::rss_bytes(),
                arena_start: malloc_arena().0,
            };
            // The marks last: what the heap readings above allocate is not the loop's.
            let mark = Mark::take(
                ports.commands.sent + ports.requests.sent,
                node.counts().commands_computed,
            );
            *marks = Some((mark, heap));
        }
    }
}
