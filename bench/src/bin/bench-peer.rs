//! `bench-peer`: the far end of the cross-process benchmarks (`benches/ipc.rs`).
//!
//! Answers every ping of the bench with one pong, over iceoryx2 under `--prefix`:
//!
//! * `--mode controller`: a [`VehicleState`] in, the real backstepping [`ActuatorCommand`] out
//!   (`ControlLaw::compute` at the fixed reference of the paper's scenario at t = 5 s, plus the
//!   two clock reads `controller-proc` makes), as the controller answers the plant;
//! * `--mode raw`: same-size words in and out, no computation (the transport's floor).
//!
//! `--wake events`: blocks in `ppoll` on the ping listener's fd, drains it only after a wake-up,
//! publishes and notifies. `--wake polling`: spins on the subscriber (`ipc::spin_for_samples`),
//! publishes, no events.
//!
//! It exits cleanly (dropping its node, so nothing stale is left) on a ping flagged
//! `FLAG_END_OF_RUN`, on SIGINT/SIGTERM, when the bench process dies (`PR_SET_PDEATHSIG` sends
//! SIGTERM; the parent pid is also checked) or when the bench's ping publisher disappears.

use bench::pingpong::{self, Mode, Names, Ping, Pong, RawPing, RawPong, WakeMode};
use bench::{mid_flight, MID_FLIGHT_SECONDS};
use clap::Parser;
use controller::ControlLaw;
use iceoryx2::prelude::*;
use runtime::clock::monotonic_ns;
use runtime::ipc::{self, Wake};
use runtime::realtime::{self, RtSettings};
use shared_types::{ActuatorCommand, VehicleState};
use std::error::Error;

/// How long one wait lasts before the peer checks that the bench is still there, ns.
const IDLE_CHECK_NS: u64 = 100_000_000;

type Res<T> = Result<T, Box<dyn Error>>;

/// The far end of the quadsim iceoryx2 benchmarks.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Cli {
    /// iceoryx2 prefix of the benchmark run (the bench passes a unique one per configuration).
    #[arg(long, value_name = "PREFIX")]
    prefix: String,
    /// What to answer with.
    #[arg(long, value_enum, default_value_t = Mode::Controller)]
    mode: Mode,
    /// How to wait for a ping.
    #[arg(long, value_enum, default_value_t = WakeMode::Events)]
    wake: WakeMode,
    /// Pin this process to CPU N.
    #[arg(long, value_name = "N")]
    core: Option<usize>,
}

fn main() {
    ipc::quiet_logs();
    ipc::install_termination_handler();
    // SAFETY: plain prctl; SIGTERM only sets the flag of the handler installed above.
    unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) };
    if let Err(e) = run() {
        eprintln!("bench-peer: error: {e}");
        std::process::exit(1);
    }
}

fn run() -> Res<()> {
    let cli = Cli::parse();
    // The parent as it was before PR_SET_PDEATHSIG took effect (a parent that died before that
    // shows up as a changed parent pid).
    let parent = std::os::unix::process::parent_id();
    for w in realtime::apply(&RtSettings {
        core: cli.core,
        ..RtSettings::default()
    }) {
        eprintln!("bench-peer: warning: {w}");
    }
    let cfg = ipc::config(&cli.prefix, ipc::Delivery::Latest)?;
    let node = ipc::node(&cfg, "bench-peer")?;
    let names = pingpong::names(cli.mode);
    let (outcome, answered) = match cli.mode {
        Mode::Controller => {
            let (_, mut law, _, _, reference) = mid_flight(MID_FLIGHT_SECONDS);
            serve::<VehicleState, ActuatorCommand>(&node, names, cli.wake, parent, |state| {
                let t_wake = monotonic_ns();
                let out = law.compute(state, &reference);
                let mut command = out.to_command(state, &reference);
                command.state_received_ns = t_wake;
                command.header.publish_time_ns = monotonic_ns();
                command
            })?
        }
        Mode::Raw => serve::<RawPing, RawPong>(&node, names, cli.wake, parent, |ping| {
            RawPong::answering(ping.seq())
        })?,
    };
    if outcome != "end of run" {
        eprintln!(
            "bench-peer ({} {}): {outcome} after {answered} answers",
            cli.mode.as_str(),
            cli.wake.as_str()
        );
    }
    Ok(())
}

/// Answers pings with `answer` until the run ends; returns why it ended and how many pongs
/// went out.
fn serve<P: Ping, Q: Pong>(
    node: &Node<ipc::Svc>,
    names: Names,
    wake: WakeMode,
    parent: u32,
    mut answer: impl FnMut(&P) -> Q,
) -> Res<(&'static str, u64)> {
    // Kept to watch the bench's publisher.
    let ping_service = ipc::pubsub::<P, _>(node, names.ping, pingpong::PING_BUFFER, 1)?;
    let pongs = ipc::publisher::<Q, _>(node, names.pong, pingpong::PONG_BUFFER, 1, 1)?;
    let (listener, notifier) = match wake {
        WakeMode::Events => (
            Some(ipc::listener(node, names.ping_event)?),
            Some(ipc::notifier(node, names.pong_event)?),
        ),
        WakeMode::Polling => (None, None),
    };
    let fd = listener.as_ref().map(ipc::listener_fd);
    // The subscriber comes last: the bench takes its appearance to mean "every port is up".
    let pings = ipc::subscriber::<P, _>(
        node,
        names.ping,
        pingpong::PING_BUFFER,
        pingpong::PING_BUFFER,
        1,
    )?;

    let mut answered = 0u64;
    let outcome = loop {
        let ready = match (fd, &listener) {
            (Some(fd), Some(l)) => match ipc::wait_readable(fd, Some(IDLE_CHECK_NS)) {
                Wake::Ready => {
                    ipc::drain(l);
                    true
                }
                Wake::Timeout | Wake::Interrupted => false,
            },
            _ => ipc::spin_for_samples(&pings, IDLE_CHECK_NS),
        };
        if ipc::termination_requested() {
            break "terminated by a signal";
        }
        if !ready {
            if std::os::unix::process::parent_id() != parent {
                break "the bench process is gone";
            }
            if ping_service.dynamic_config().number_of_publishers() == 0 {
                break "the ping publisher is gone";
            }
        }
        // Answer the newest ping (the bench has one in flight at a time).
        let mut latest: Option<P> = None;
        while let Some(sample) = pings.receive().map_err(|e| format!("receive: {e:?}"))? {
            latest = sample.payload().first().copied().or(latest);
        }
        let Some(ping) = latest else { continue };
        if ping.is_end_of_run() {
            break "end of run";
        }
        ipc::publish(&pongs, &[answer(&ping)])?;
        if let Some(n) = &notifier {
            let _ = n.notify();
        }
        answered += 1;
    };
    Ok((outcome, answered))
}
