//! The estimator's loop: the [`Stage`] driven by the sensor event and iceoryx2. Every sensor
//! sample is estimated, in order (a filter cannot skip an IMU sample as a controller skips a
//! state); the estimate and its status leave as soon as it is computed.

use crate::stage::{Stage, Taken};
use runtime::clock::{monotonic_ns, thread_cpu_ns};
use runtime::histogram::Latency;
use runtime::inbox::Refusal;
use runtime::ipc::{self, IpcError, Sender, Svc, Wake};
use runtime::liveness::Watchdog;
use runtime::steady::{Mark, Steady};
use shared_types::{EstimateStatus, SensorSample, VehicleState, FLAG_LOCKSTEP};
use std::time::Duration;

/// Steady state starts after this many estimates (allocation accounting).
const WARMUP: u64 = 1000;

type Subscriber<T> = iceoryx2::port::subscriber::Subscriber<Svc, [T], ()>;
type Listener = iceoryx2::port::listener::Listener<Svc>;

/// The estimator's ports.
pub struct Ports<'n> {
    pub sensors: Subscriber<SensorSample>,
    pub sensor_event: Listener,
    pub statuses: Sender<'n, EstimateStatus>,
    pub estimates: Sender<'n, VehicleState>,
}

/// Why the loop stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    #[error("no sensor sample from the plant for {} s; is plant-proc running with --prefix {prefix} and [sensors] enabled?", .timeout.as_secs_f64())]
    PlantSilent { timeout: Duration, prefix: String },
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

/// How the loop waits.
pub struct Options {
    /// The run's prefix (named in errors).
    pub prefix: String,
    /// Busy-poll for a sample this long before blocking, ns.
    pub poll_ns: u64,
    pub plant_timeout: Duration,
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

/// What the loop did.
pub struct Run {
    pub end: Result<End, LoopError>,
    pub wake: Latency,
    pub compute: Latency,
    pub steady: Option<Steady>,
}

/// Estimates every sensor sample until the end of the run.
pub fn run(stage: &mut Stage, ports: &mut Ports<'_>, plant: &Watchdog, options: &Options) -> Run {
    let mut wake = Latency::new("estimator_wake");
    let mut compute = Latency::new("estimator_compute");
    let mut mark = None;
    let end = estimate_all(
        stage,
        ports,
        plant,
        options,
        (&mut wake, &mut compute),
        &mut mark,
    );
    let loans = ports.estimates.sent + ports.statuses.sent;
    Run {
        end,
        wake,
        compute,
        steady: mark.map(|m: Mark| m.since(loans, stage.counts().estimates_published)),
    }
}

fn estimate_all(
    stage: &mut Stage,
    ports: &mut Ports<'_>,
    plant: &Watchdog,
    options: &Options,
    (wake, compute): (&mut Latency, &mut Latency),
    mark: &mut Option<Mark>,
) -> Result<End, LoopError> {
    let fd = ipc::listener_fd(&ports.sensor_event);
    let mut last_sample_ns = monotonic_ns();
    loop {
        // Found by polling: no syscall; woken by the event: drain it.
        let polled = ipc::spin_for_samples(&ports.sensors, options.poll_ns);
        let woke = if polled {
            Wake::Ready
        } else {
            ipc::wait_readable(fd, Some(20_000_000))
        };
        if ipc::termination_requested() {
            return Ok(End::Interrupted);
        }
        if woke == Wake::Timeout {
            plant.look_now();
            if plant.gone() {
                return Ok(End::PlantGone);
            }
            if monotonic_ns() - last_sample_ns > options.plant_timeout.as_nanos() as u64 {
                return Err(LoopError::PlantSilent {
                    timeout: options.plant_timeout,
                    prefix: options.prefix.clone(),
                });
            }
            continue;
        }
        if !polled {
            ipc::drain(&ports.sensor_event);
        }
        while let Some(sample) = ports.sensors.receive()? {
            let received = monotonic_ns();
            last_sample_ns = received;
            let batch = sample.payload();
            let Some(first) = batch.first() else { continue };
            // The evidence for the plant's miss attribution (not in lockstep, which has no
            // deadline: two syscalls a step would cost a third of its rate).
            let lockstep = first.header.flags & FLAG_LOCKSTEP != 0;
            let cpu_start = if lockstep { 0 } else { thread_cpu_ns() };
            wake.record(received.saturating_sub(first.header.publish_time_ns));
            let taken = stage.take(batch, received)?;
            drop(sample);
            let end = match taken {
                Taken::Stale => continue,
                Taken::EndOfRun => true,
                Taken::Estimate { end_of_run } => end_of_run,
            };
            let cpu = if lockstep {
                0
            } else {
                thread_cpu_ns().saturating_sub(cpu_start)
            };
            let t_pub = monotonic_ns();
            stage.stamp(t_pub, cpu);
            // The status first: the plant has the evidence before the command it explains.
            ports.statuses.publish(stage.statuses())?;
            ports.estimates.send(stage.estimates())?;
            compute.record(t_pub - received);
            if end {
                return Ok(End::RunOver);
            }
            if stage.counts().estimates_published == WARMUP {
                *mark = Some(Mark::take(
                    ports.estimates.sent + ports.statuses.sent,
                    WARMUP,
                ));
            }
        }
    }
}
