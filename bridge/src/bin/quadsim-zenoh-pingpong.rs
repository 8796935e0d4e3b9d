//! `quadsim-zenoh-pingpong`: the raw Zenoh floor under the bridge. `ping` puts a frame of one
//! state's size every period and times the answer of `pong`, which answers every frame with a
//! frame of one command's size; both with the bridge's Zenoh settings (peer mode, the given
//! endpoints only, express, priority RealTime, congestion control Drop). No iceoryx2, no
//! controller: what Zenoh alone costs between the two hosts.

use anyhow::{anyhow, bail, Result};
use bridge::{decode, encode, Service, FRAME_HEADER};
use clap::{Parser, ValueEnum};
use runtime::clock::{monotonic_ns, sleep_until};
use runtime::histogram::Latency;
use std::time::Duration;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::Wait;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Role {
    Ping,
    Pong,
}

/// Round trips of raw Zenoh frames of the bridge's sizes (state out, command back).
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Cli {
    #[arg(value_enum)]
    role: Role,
    /// Zenoh endpoint to listen on (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Zenoh endpoint to connect to (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// ping: seconds of round trips.
    #[arg(long, value_name = "SECONDS", default_value_t = 30.0)]
    seconds: f64,
    /// ping: one frame every this many microseconds (the loop's period).
    #[arg(long, value_name = "US", default_value_t = 1000)]
    period_us: u64,
    /// Pin every thread (Zenoh's too) to this CPU.
    #[arg(long, value_name = "CPU")]
    core: Option<usize>,
    /// SCHED_FIFO with this priority for every thread (Zenoh's too), as the bridge under --rt.
    #[arg(long, value_name = "PRIO", value_parser = clap::value_parser!(i32).range(1..=99))]
    fifo: Option<i32>,
    /// ping: write the histogram's summary as JSON here.
    #[arg(long, value_name = "FILE")]
    json: Option<std::path::PathBuf>,
    /// Without Zenoh's express flag.
    #[arg(long)]
    no_express: bool,
    /// Zenoh's low-latency transport (no priorities, no fragmentation), as `quadsim-bridge
    /// --low-latency`; both ends must agree.
    #[arg(long)]
    low_latency: bool,
}

fn main() {
    runtime::ipc::install_termination_handler();
    if let Err(e) = run() {
        eprintln!("quadsim-zenoh-pingpong: error: {e:#}");
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    if let Some(core) = cli.core {
        if core >= runtime::realtime::online_cpus() {
            bail!("--core {core}: no such CPU");
        }
    }
    let settings = runtime::realtime::RtSettings {
        core: cli.core,
        fifo_priority: cli.fifo,
        ..Default::default()
    };
    for w in runtime::realtime::apply(&settings) {
        eprintln!("quadsim-zenoh-pingpong: warning: {w}");
    }
    if cli.listen.is_empty() && cli.connect.is_empty() {
        bail!("give --listen or --connect (multicast scouting is off)");
    }
    let mut c = zenoh::Config::default();
    for (key, value) in bridge::zenoh_settings(&cli.listen, &cli.connect, cli.low_latency) {
        c.insert_json5(key, &value)
            .map_err(|e| anyhow!("zenoh setting {key} = {value}: {e}"))?;
    }
    let session = zenoh::open(c).wait().map_err(|e| anyhow!("{e}"))?;
    let (out_key, in_key) = match cli.role {
        Role::Ping => ("quadsim/pingpong/ping", "quadsim/pingpong/pong"),
        Role::Pong => ("quadsim/pingpong/pong", "quadsim/pingpong/ping"),
    };
    let publisher = session
        .declare_publisher(out_key)
        .express(!cli.no_express)
        .priority(Priority::RealTime)
        .congestion_control(CongestionControl::Drop)
        .wait()
        .map_err(|e| anyhow!("{e}"))?;
    let subscriber = session
        .declare_subscriber(in_key)
        .wait()
        .map_err(|e| anyhow!("{e}"))?;
    let (_, state_size) = Service::State.entry();
    let (_, command_size) = Service::Command.entry();
    let mut frame = Vec::with_capacity(FRAME_HEADER + state_size);
    match cli.role {
        Role::Pong => {
            let reply = vec![0u8; command_size];
            while !runtime::ipc::termination_requested() {
                let Ok(Some(s)) = subscriber.recv_timeout(Duration::from_millis(100)) else {
                    continue;
                };
                let bytes = s.payload().to_bytes();
                let Ok(f) = decode(&bytes, state_size, 1) else {
                    continue;
                };
                encode(&mut frame, f.seq, f.sent_ns, 1, &reply);
                let _ = publisher.put(frame.as_slice()).wait();
            }
        }
        Role::Ping => {
            let payload = vec![0u8; state_size];
            // Until pong answers (its subscriber may not be declared yet).
            let mut warm = 0u64;
            loop {
                encode(&mut frame, warm, monotonic_ns(), 1, &payload);
                publisher
                    .put(frame.as_slice())
                    .wait()
                    .map_err(|e| anyhow!("{e}"))?;
                if let Ok(Some(_)) = subscriber.recv_timeout(Duration::from_millis(100)) {
                    break;
                }
                warm += 1;
                if warm > 300 || runtime::ipc::termination_requested() {
                    bail!("no pong within 30 s");
                }
            }
            while subscriber.try_recv().ok().flatten().is_some() {}
            let mut rtt = Latency::new("zenoh_round_trip");
            let (mut lost, mut sent) = (0u64, 0u64);
            let period = cli.period_us * 1000;
            let n = (cli.seconds * 1e6 / cli.period_us as f64) as u64;
            let mut next = monotonic_ns() + period;
            for seq in 0..n {
                sleep_until(next);
                next += period;
                let t = monotonic_ns();
                encode(&mut frame, seq, t, 1, &payload);
                publisher
                    .put(frame.as_slice())
                    .wait()
                    .map_err(|e| anyhow!("{e}"))?;
                sent += 1;
                // The answer, or a loss after one period.
                loop {
                    match subscriber.recv_timeout(Duration::from_nanos(period)) {
                        Ok(Some(s)) => {
                            let bytes = s.payload().to_bytes();
                            if let Ok(f) = decode(&bytes, command_size, 1) {
                                if f.seq == seq {
                                    rtt.record(monotonic_ns() - t);
                                    break;
                                }
                            }
                        }
                        _ => {
                            lost += 1;
                            break;
                        }
                    }
                }
                if runtime::ipc::termination_requested() {
                    break;
                }
            }
            let summary = rtt.summary();
            let text = serde_json::to_string_pretty(&serde_json::json!({
                "sent": sent, "late_or_lost": lost, "round_trip_us": summary,
                "express": !cli.no_express, "low_latency": cli.low_latency, "period_us": cli.period_us,
            }))?;
            println!("{text}");
            if let Some(p) = cli.json {
                std::fs::write(&p, text + "\n")?;
            }
        }
    }
    let _ = session.close().wait();
    Ok(())
}
