//! Cross-process round trips over iceoryx2, with the transport's floor measured in the same run.
//!
//! * `round_trip/<wake>/<placement>`: the bench publishes a [`VehicleState`] (the paper's scenario
//!   at t = 5 s, incrementing sequence number, publish time stamped as the plant does) and waits
//!   for the [`ActuatorCommand`] that answers it; the far end is the `bench-peer` process
//!   computing the real backstepping law (`--mode controller`).
//! * `raw_pingpong/<wake>/<placement>`: the same with same-size plain words and no computation in
//!   the peer (`--mode raw`): the floor of the transport.
//!
//! Wake-ups: `events` = publish + notify, the other side blocks in `ppoll` on its listener's fd
//! (the real loop's way); `polling` = publish only, the other side spins on its subscriber.
//! Placements: the bench thread is pinned to CPU 1, the peer to CPU 1 (`same_core`) or CPU 0
//! (`cross_core`). Polling on the same core is left out on purpose: two spinners on one CPU only
//! take turns when the scheduler preempts one of them (a time slice, ms), so it would measure the
//! scheduler's time slice rather than the transport, and the bench would starve its own peer.
//!
//! The peer is spawned once per configuration and the bench waits until its ports are connected.
//! All configurations share one iceoryx2 prefix per bench process, `bn<pid>_` (iceoryx2 leaves a
//! 16-byte `/dev/shm/<prefix>..global_mgmt` file behind per prefix, which must not be removed by
//! hand): the two modes have distinct service names, and a configuration starts only after the
//! previous peer has exited and the bench's own ports of it are dropped.
//!
//! `iter_custom` times each round trip from the bench's side (one `Instant` per iteration: ping
//! loan + publish (+ notify), wait, receive of the matching pong) and records every one of them
//! (criterion's warm-up included) in an HdrHistogram, because criterion's estimates hide the
//! tails. After each configuration the percentiles are printed and written to
//! `target/criterion-hdr/<group>_<wake>_<placement>.{hgrm,json}`; at the end a table compares
//! each round trip with its floor (`target/criterion-hdr/ratios.json`).
//!
//! Each configuration also prints how long the bench thread and the peer sat in the run queue
//! (`run_delay` of /proc/<pid>/schedstat) while it ran, to tell load on the machine apart from the
//! transport. Both processes run as SCHED_OTHER. `cargo test --benches` (criterion's test mode: one
//! iteration per benchmark) spawns every peer, checks the answers and writes no files.

use bench::pingpong::{self, Mode, Ping, Pong, RawPing, RawPong, WakeMode};
use bench::{mid_flight, MID_FLIGHT_SECONDS};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::Node;
use runtime::histogram::Latency;
use runtime::ipc::{self, Svc, Wake};
use shared_types::{ActuatorCommand, VehicleState, FLAG_END_OF_RUN};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The CPU of the bench thread.
const BENCH_CPU: usize = 1;
/// Round trips checked (not recorded) after the peer has connected.
const CONNECT_CHECKS: u64 = 200;
/// A pong later than this means the peer is stuck or gone.
const PONG_TIMEOUT: Duration = Duration::from_secs(10);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Placement {
    SameCore,
    CrossCore,
}

impl Placement {
    fn id(self) -> &'static str {
        match self {
            Placement::SameCore => "same_core",
            Placement::CrossCore => "cross_core",
        }
    }

    fn peer_cpu(self) -> usize {
        match self {
            Placement::SameCore => BENCH_CPU,
            Placement::CrossCore => 1 - BENCH_CPU,
        }
    }
}

/// The configurations, each measured for the real samples and then for the raw floor. No
/// `polling/same_core`: see the module documentation.
const CONFIGS: [(WakeMode, Placement); 3] = [
    (WakeMode::Events, Placement::SameCore),
    (WakeMode::Events, Placement::CrossCore),
    (WakeMode::Polling, Placement::CrossCore),
];

/// True when criterion measures (`cargo bench` passes `--bench`); false in its test mode.
fn measuring() -> bool {
    std::env::args().any(|a| a == "--bench")
}

/// The cargo target directory (criterion's own rule: `CARGO_TARGET_DIR`, else the directory this
/// executable was built into, `<target>/<profile>/deps/ipc-<hash>`).
fn target_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("CARGO_TARGET_DIR") {
        return PathBuf::from(dir);
    }
    std::env::current_exe()
        .ok()
        .and_then(|exe| exe.ancestors().nth(3).map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from("target"))
}

/// `Cpus_allowed_list` of a process (or `self`), from /proc.
fn cpus_allowed(pid: &str) -> String {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
                .map(|v| v.trim().to_string())
        })
        .unwrap_or_else(|| "?".to_string())
}

/// Time spent runnable but waiting for a CPU (`run_delay` of /proc/<pid>/schedstat), ns.
fn run_delay_ns(pid: &str) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/schedstat"))
        .ok()
        .and_then(|s| s.split_whitespace().nth(1)?.parse().ok())
        .unwrap_or(0)
}

/// The bench's end of one configuration: its ports, the peer process and the histogram.
struct Link<P: Ping, Q: Pong> {
    label: String,
    pings: Publisher<Svc, [P], ()>,
    pongs: Subscriber<Svc, [Q], ()>,
    notifier: Option<Notifier<Svc>>,
    listener: Option<Listener<Svc>>,
    fd: Option<i32>,
    template: P,
    seq: u64,
    hist: Latency,
    /// Run-queue wait of (bench thread, peer) when the recorded round trips began, ns.
    run_delay_start: (u64, u64),
    child: Option<Child>,
    _node: Node<Svc>,
}

impl<P: Ping, Q: Pong> Link<P, Q> {
    /// Creates the bench's ports under `prefix`, spawns the peer and waits until it is connected.
    fn connect(
        label: String,
        prefix: &str,
        mode: Mode,
        wake: WakeMode,
        placement: Placement,
        template: P,
    ) -> Self {
        let cfg = ipc::config(prefix, ipc::Delivery::Latest).expect("bench prefix");
        let node = ipc::node(&cfg, "bench").expect("bench node");
        let names = pingpong::names(mode);
        let pings = ipc::publisher::<P, _>(&node, names.ping, pingpong::PING_BUFFER, 1, 1)
            .expect("ping publisher");
        let pongs = ipc::subscriber::<Q, _>(
            &node,
            names.pong,
            pingpong::PONG_BUFFER,
            pingpong::PONG_BUFFER,
            1,
        )
        .expect("pong subscriber");
        let (notifier, listener) = match wake {
            WakeMode::Events => (
                Some(ipc::notifier(&node, names.ping_event).expect("ping notifier")),
                Some(ipc::listener(&node, names.pong_event).expect("pong listener")),
            ),
            WakeMode::Polling => (None, None),
        };
        let fd = listener.as_ref().map(ipc::listener_fd);
        let (stray, _) =
            ipc::peers::<P, _>(&node, names.ping, pingpong::PING_BUFFER, 1).expect("ping service");
        assert_eq!(
            stray, 0,
            "{label}: another process already answers on {prefix}"
        );
        let child = Command::new(env!("CARGO_BIN_EXE_bench-peer"))
            .args(["--prefix", prefix, "--mode", mode.as_str()])
            .args(["--wake", wake.as_str()])
            .args(["--core", &placement.peer_cpu().to_string()])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .spawn()
            .expect("spawning bench-peer");
        let mut link = Link {
            label,
            pings,
            pongs,
            notifier,
            listener,
            fd,
            template,
            seq: 0,
            hist: Latency::new("round_trip"),
            run_delay_start: (0, 0),
            child: Some(child),
            _node: node,
        };
        // Connected = the peer's ping subscriber (created after all its other ports) and its
        // pong publisher are counted by the services.
        let start = Instant::now();
        loop {
            link.check_peer_alive();
            let (ping_subs, _) =
                ipc::peers::<P, _>(&link._node, names.ping, pingpong::PING_BUFFER, 1)
                    .expect("ping service");
            let (_, pong_pubs) =
                ipc::peers::<Q, _>(&link._node, names.pong, pingpong::PONG_BUFFER, 1)
                    .expect("pong service");
            if ping_subs >= 1 && pong_pubs >= 1 {
                break;
            }
            assert!(
                start.elapsed() < Duration::from_secs(30),
                "{}: bench-peer did not connect within 30 s",
                link.label
            );
            std::thread::sleep(Duration::from_millis(1));
        }
        for _ in 0..CONNECT_CHECKS {
            link.round_trip();
        }
        let pid = link.child.as_ref().map_or(0, Child::id);
        eprintln!(
            "{}: peer {pid} connected in {:.0} ms, CPUs: bench {} / peer {}",
            link.label,
            start.elapsed().as_secs_f64() * 1e3,
            cpus_allowed("thread-self"),
            cpus_allowed(&pid.to_string()),
        );
        link.run_delay_start = (run_delay_ns("thread-self"), run_delay_ns(&pid.to_string()));
        link
    }

    /// Panics (with the peer's exit status) when the peer has exited.
    fn check_peer_alive(&mut self) {
        if let Some(child) = self.child.as_mut() {
            if let Ok(Some(status)) = child.try_wait() {
                panic!("{}: bench-peer exited early: {status}", self.label);
            }
        }
    }

    /// Sends ping `seq` and returns once its pong is in.
    #[inline]
    fn round_trip(&mut self) {
        self.seq += 1;
        let seq = self.seq;
        let mut ping = self.template;
        ping.stamp(seq);
        ipc::publish(&self.pings, &[ping]).expect("publishing a ping");
        if let Some(n) = &self.notifier {
            let _ = n.notify();
        }
        self.await_pong(seq);
    }

    #[inline]
    fn await_pong(&mut self, seq: u64) {
        let mut waited = Duration::ZERO;
        loop {
            let ready = match (self.fd, &self.listener) {
                (Some(fd), Some(l)) => match ipc::wait_readable(fd, Some(1_000_000_000)) {
                    Wake::Ready => {
                        ipc::drain(l);
                        true
                    }
                    Wake::Timeout | Wake::Interrupted => false,
                },
                _ => ipc::spin_for_samples(&self.pongs, 1_000_000_000),
            };
            while let Some(pong) = self.pongs.receive().expect("receiving a pong") {
                if pong.payload().first().is_some_and(|p| p.answers() == seq) {
                    return;
                }
            }
            if !ready {
                waited += Duration::from_secs(1);
                self.check_peer_alive();
                assert!(
                    waited < PONG_TIMEOUT,
                    "{}: no pong for ping {seq} within {PONG_TIMEOUT:?}",
                    self.label
                );
            }
        }
    }

    /// `iters` recorded round trips; their sum.
    fn run(&mut self, iters: u64) -> Duration {
        let start = Instant::now();
        let mut last = start;
        for _ in 0..iters {
            self.round_trip();
            let now = Instant::now();
            self.hist.record((now - last).as_nanos() as u64);
            last = now;
        }
        last - start
    }

    /// Ends the peer (end-of-run ping, then SIGTERM, then SIGKILL); hands back the histogram and
    /// how long the bench thread and the peer waited for a CPU while the round trips ran, ns.
    fn finish(mut self) -> (Latency, u64, u64) {
        let pid = self.child.as_ref().map_or(0, Child::id).to_string();
        let waits = (
            run_delay_ns("thread-self").saturating_sub(self.run_delay_start.0),
            run_delay_ns(&pid).saturating_sub(self.run_delay_start.1),
        );
        let mut ping = self.template;
        ping.stamp(self.seq + 1);
        ping.set_flags(FLAG_END_OF_RUN);
        let _ = ipc::publish(&self.pings, &[ping]);
        if let Some(n) = &self.notifier {
            let _ = n.notify();
        }
        self.stop_peer(Duration::from_secs(5));
        let hist = std::mem::replace(&mut self.hist, Latency::new("round_trip"));
        (hist, waits.0, waits.1)
    }

    /// Waits up to `grace` for the peer to exit, then SIGTERM, then SIGKILL.
    fn stop_peer(&mut self, grace: Duration) {
        let Some(mut child) = self.child.take() else {
            return;
        };
        let wait = |child: &mut Child, limit: Duration| {
            let start = Instant::now();
            while start.elapsed() < limit {
                if let Ok(Some(status)) = child.try_wait() {
                    return Some(status);
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            None
        };
        if let Some(status) = wait(&mut child, grace) {
            if !status.success() {
                eprintln!("{}: bench-peer exited with {status}", self.label);
            }
            return;
        }
        eprintln!(
            "{}: bench-peer ignored the end-of-run ping; SIGTERM",
            self.label
        );
        // SAFETY: plain kill(2) on our own child, which has not been reaped yet.
        unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
        if wait(&mut child, Duration::from_secs(2)).is_none() {
            eprintln!("{}: bench-peer ignored SIGTERM; SIGKILL", self.label);
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

impl<P: Ping, Q: Pong> Drop for Link<P, Q> {
    fn drop(&mut self) {
        // Only after a panic (finish() took the child otherwise): no end-of-run ping, just stop.
        self.stop_peer(Duration::ZERO);
    }
}

/// The hdr result of one benchmark.
struct Outcome {
    group: &'static str,
    wake: WakeMode,
    placement: Placement,
    summary: serde_json::Value,
}

/// Benchmarks one configuration: `group/<wake>/<placement>`, the peer spawned lazily (so that a
/// criterion filter that skips the benchmark also skips the peer).
fn bench_config<P: Ping, Q: Pong>(
    c: &mut Criterion,
    group_name: &'static str,
    mode: Mode,
    wake: WakeMode,
    placement: Placement,
    template: P,
    outcomes: &mut Vec<Outcome>,
) {
    let id = format!("{}/{}", wake.as_str(), placement.id());
    let label = format!("{group_name}/{id}");
    let prefix = format!("bn{}_", std::process::id());
    let mut link: Option<Link<P, Q>> = None;
    let mut group = c.benchmark_group(group_name);
    group.bench_function(BenchmarkId::new(wake.as_str(), placement.id()), |b| {
        let link = link.get_or_insert_with(|| {
            Link::connect(label.clone(), &prefix, mode, wake, placement, template)
        });
        b.iter_custom(|iters| link.run(iters));
    });
    group.finish();
    let Some(link) = link else { return };
    let (hist, bench_wait_ns, peer_wait_ns) = link.finish();
    let summary = serde_json::to_value(hist.summary()).unwrap_or_default();
    let per_trip = |ns: u64| ns as f64 / 1e3 / hist.count().max(1) as f64;
    eprintln!(
        "{label}: hdr (us) p50 {:.2}  p90 {:.2}  p99 {:.2}  p99.9 {:.2}  max {:.1}  count {}",
        hist.quantile_us(0.5),
        hist.quantile_us(0.9),
        hist.quantile_us(0.99),
        hist.quantile_us(0.999),
        hist.histogram().max() as f64 / 1e3,
        hist.count()
    );
    // Time runnable but not running. On the same core this includes the hand-off itself (the
    // woken side waits until the waker blocks in ppoll); across cores it is other load on the
    // machine holding the CPU a wake-up or a spinner needs: the scheduler, not the transport.
    eprintln!(
        "{label}: waited for a CPU (run queue): bench {:.1} ms, peer {:.1} ms \
         ({:.2} + {:.2} us per round trip)",
        bench_wait_ns as f64 / 1e6,
        peer_wait_ns as f64 / 1e6,
        per_trip(bench_wait_ns),
        per_trip(peer_wait_ns),
    );
    if measuring() {
        let dir = target_dir().join("criterion-hdr");
        let stem = format!("{group_name}_{}_{}", wake.as_str(), placement.id());
        let json = serde_json::json!({
            "benchmark": label,
            "peer_mode": mode.as_str(),
            "wake": wake.as_str(),
            "bench_cpu": BENCH_CPU,
            "peer_cpu": placement.peer_cpu(),
            "round_trip": summary,
            "run_queue_wait_ms": {
                "bench": bench_wait_ns as f64 / 1e6,
                "peer": peer_wait_ns as f64 / 1e6,
            },
        });
        let written = std::fs::create_dir_all(&dir)
            .and_then(|()| std::fs::write(dir.join(format!("{stem}.hgrm")), hist.to_hgrm()))
            .and_then(|()| {
                std::fs::write(
                    dir.join(format!("{stem}.json")),
                    format!("{json:#}\n").as_bytes(),
                )
            });
        match written {
            Ok(()) => eprintln!("{label}: wrote {}/{stem}.{{hgrm,json}}", dir.display()),
            Err(e) => eprintln!("{label}: could not write {}: {e}", dir.display()),
        }
    }
    outcomes.push(Outcome {
        group: group_name,
        wake,
        placement,
        summary,
    });
}

/// Criterion's point estimates (mean, median) of a benchmark, ns, from its `new/estimates.json`.
fn criterion_estimates(group: &str, wake: WakeMode, placement: Placement) -> Option<(f64, f64)> {
    let path = target_dir()
        .join("criterion")
        .join(group)
        .join(wake.as_str())
        .join(placement.id())
        .join("new/estimates.json");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()?;
    Some((
        v["mean"]["point_estimate"].as_f64()?,
        v["median"]["point_estimate"].as_f64()?,
    ))
}

/// Round trip / floor, per configuration, from criterion's estimates and the hdr percentiles.
fn report_ratios(outcomes: &[Outcome]) {
    if !measuring() {
        eprintln!("ipc: criterion test mode (one round trip per benchmark): no ratios, no files");
        return;
    }
    let mut rows = Vec::new();
    eprintln!("\nround_trip / raw_pingpong (goal <= 1.5):");
    for &(wake, placement) in &CONFIGS {
        let find = |group: &str| {
            outcomes
                .iter()
                .find(|o| o.group == group && o.wake == wake && o.placement == placement)
        };
        let (Some(rt), Some(raw)) = (find("round_trip"), find("raw_pingpong")) else {
            continue;
        };
        let ratio = |key: &str| {
            let (a, b) = (rt.summary[key].as_f64()?, raw.summary[key].as_f64()?);
            (b > 0.0).then(|| a / b)
        };
        let crit = match (
            criterion_estimates("round_trip", wake, placement),
            criterion_estimates("raw_pingpong", wake, placement),
        ) {
            (Some(a), Some(b)) => Some((a.0 / b.0, a.1 / b.1)),
            _ => None,
        };
        let fmt = |r: Option<f64>| r.map_or_else(|| "-".to_string(), |r| format!("{r:.2}"));
        eprintln!(
            "  {}/{}: criterion mean {}  median {} | hdr p50 {}  p90 {}  p99 {}  p99.9 {}",
            wake.as_str(),
            placement.id(),
            fmt(crit.map(|c| c.0)),
            fmt(crit.map(|c| c.1)),
            fmt(ratio("p50_us")),
            fmt(ratio("p90_us")),
            fmt(ratio("p99_us")),
            fmt(ratio("p99_9_us")),
        );
        rows.push(serde_json::json!({
            "id": format!("{}/{}", wake.as_str(), placement.id()),
            "criterion_mean": crit.map(|c| c.0),
            "criterion_median": crit.map(|c| c.1),
            "hdr_p50": ratio("p50_us"),
            "hdr_p90": ratio("p90_us"),
            "hdr_p99": ratio("p99_us"),
            "hdr_p99_9": ratio("p99_9_us"),
        }));
    }
    if !rows.is_empty() {
        let dir = target_dir().join("criterion-hdr");
        let json = serde_json::json!({ "round_trip_over_raw": rows });
        let _ = std::fs::create_dir_all(&dir)
            .and_then(|()| std::fs::write(dir.join("ratios.json"), format!("{json:#}\n")));
    }
}

fn ipc_round_trips(c: &mut Criterion) {
    ipc::quiet_logs();
    if !core_affinity::set_for_current(core_affinity::CoreId { id: BENCH_CPU }) {
        eprintln!("ipc: could not pin the bench thread to CPU {BENCH_CPU}");
    }
    let (_, _, _, state, _) = mid_flight(MID_FLIGHT_SECONDS);
    let mut outcomes = Vec::new();
    // Each round trip right before its floor, so both see the same machine load.
    for &(wake, placement) in &CONFIGS {
        bench_config::<VehicleState, ActuatorCommand>(
            c,
            "round_trip",
            Mode::Controller,
            wake,
            placement,
            state,
            &mut outcomes,
        );
        bench_config::<RawPing, RawPong>(
            c,
            "raw_pingpong",
            Mode::Raw,
            wake,
            placement,
            RawPing::default(),
            &mut outcomes,
        );
    }
    report_ratios(&outcomes);
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .without_plots()
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(5));
    targets = ipc_round_trips
}
criterion_main!(benches);
