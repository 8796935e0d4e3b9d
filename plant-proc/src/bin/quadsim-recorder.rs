//! `quadsim-recorder`: writes every state, command, reference and cycle report of a run to one
//! MCAP file, in its own process, off the 1 kHz path.
//!
//! It subscribes with buffers large enough for a stall of the host (1 s of states and cycle
//! reports, 2048 references, 256 commands), drains them every `--poll-ms`, checks every topic's
//! sequence numbers and records any gap as a `/quadsim/gap` message. Chunks are flushed at least
//! every `--flush-ms`; SIGINT/SIGTERM finish the file properly. A recorder killed with SIGKILL
//! leaves the flushed chunks readable by a streaming reader (`tests/validate_mcap.py
//! --allow-unfinished`, or `quadsim-log export` which reads sequentially).

use anyhow::{bail, Context, Result};
use clap::Parser;
use planner::Planner;
use plant::flightlog::{segment_path, topics, FlightLog, SeqCheck};
use shared_types::rt::cli::{write_outputs, CommonArgs};
use shared_types::rt::clock::{monotonic_ns, sleep_until};
use shared_types::rt::ipc;
use shared_types::rt::realtime;
use shared_types::{
    services, ActuatorCommand, CycleReport, ReferenceSample, VehicleState, CONTRACT_VERSION,
    FLAG_END_OF_RUN, OUTCOME_ON_TIME,
};

/// The flight recorder of quadsim (one MCAP file per run).
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// File name of the log inside --out.
    #[arg(long, value_name = "NAME", default_value = "flight.mcap")]
    mcap: String,
    /// Drain the subscriptions every this many milliseconds.
    #[arg(long, value_name = "MS", default_value_t = 10)]
    poll_ms: u64,
    /// Close and flush the open chunk at least every this many milliseconds.
    #[arg(long, value_name = "MS", default_value_t = 500)]
    flush_ms: u64,
    /// Length of one log segment, seconds of simulated time (0: one file). A long run's log is a
    /// series of complete MCAP files, flight.mcap, flight.001.mcap, ..., each with its own
    /// summary and index, so that the recorder's memory stays flat for any run length and a
    /// crash loses at most the open segment's index. `quadsim-log` reads them as one.
    #[arg(long, value_name = "SECONDS", default_value_t = 600.0)]
    segment_seconds: f64,
    /// Seconds without any new sample, after the first, before the run is taken as over.
    #[arg(long, value_name = "SECONDS", default_value_t = 10.0)]
    idle_timeout: f64,
}

fn main() {
    ipc::quiet_logs();
    ipc::install_termination_handler();
    if let Err(e) = run() {
        eprintln!(
            "quadsim-recorder: error: {}",
            shared_types::rt::cli::error_text(e.as_ref())
        );
        std::process::exit(1);
    }
}

/// Outcome of cycle k, kept to mark each command as applied or held.
const OUTCOMES: usize = 4096;
/// A command waits at most this many ticks for its cycle report.
const PENDING_TICKS: u64 = 100;

fn run() -> Result<()> {
    let cli = Cli::parse();
    let scenario = cli.common.scenario()?;
    let planner = Planner::from_scenario(&scenario).context("planning the scene for the log")?;
    std::fs::create_dir_all(&cli.common.out)
        .with_context(|| format!("cannot create output folder {}", cli.common.out.display()))?;

    let cfg = ipc::config(&cli.common.prefix, cli.common.delivery())?;
    let node = ipc::node(&cfg, "recorder")?;
    let states = ipc::subscriber::<VehicleState>(
        &node,
        services::STATE,
        ipc::STATE_BUFFER,
        ipc::STATE_BUFFER,
    )?;
    let commands = ipc::subscriber::<ActuatorCommand>(
        &node,
        services::COMMAND,
        ipc::COMMAND_BUFFER,
        ipc::COMMAND_BUFFER,
    )?;
    let references = ipc::subscriber::<ReferenceSample>(
        &node,
        services::REFERENCE,
        ipc::REFERENCE_BUFFER,
        ipc::REFERENCE_BUFFER,
    )?;
    let cycles = ipc::subscriber::<CycleReport>(
        &node,
        services::CYCLE,
        ipc::CYCLE_BUFFER,
        ipc::CYCLE_BUFFER,
    )?;

    let path = cli.common.out.join(&cli.mcap);
    let run_info = serde_json::json!({
        "mode": "recorded",
        "prefix": cli.common.prefix,
        "scenario": serde_json::to_value(&scenario)?,
        "contract_version": CONTRACT_VERSION,
        "segment": 0,
        "segment_seconds": cli.segment_seconds,
    });
    if !(cli.segment_seconds >= 0.0 && cli.segment_seconds.is_finite()) {
        bail!(
            "--segment-seconds {} is invalid: give a number of seconds >= 0 (0: one file)",
            cli.segment_seconds
        );
    }
    let duration = scenario.run.duration;
    let segment_ns = (cli.segment_seconds * 1e9) as u64;
    let window = |i: u64| {
        (segment_ns > 0).then(|| {
            let a = (i * segment_ns) as f64 * 1e-9;
            (a, a + cli.segment_seconds)
        })
    };
    let mut log = FlightLog::create(&path, &run_info)?;
    log.write_scene_window(&planner, duration, window(0))?;
    log.flush()?;
    let mut segment: u64 = 0;
    let mut files = vec![path.display().to_string()];
    for w in realtime::apply(&cli.common.rt_settings()) {
        eprintln!("quadsim-recorder: warning: {w}");
    }
    ipc::signal_ready(cli.common.ready_file.as_deref(), "recorder ready")
        .context("readiness file")?;

    let mut seq_state = SeqCheck::default();
    let mut seq_command = SeqCheck::default();
    let mut seq_reference = SeqCheck::default();
    let mut seq_cycle = SeqCheck::default();
    // (tick, applied on time, its command logged) of the recent cycle reports. An on-time cycle
    // whose command never reached the log is a lost command even when the commands' own numbers
    // show no gap (a controller that failed and was restarted numbers from 0 again).
    let mut outcomes = vec![(u64::MAX, false, false); OUTCOMES];
    let mut unlogged_commands: u64 = 0;
    let set_outcome =
        |outcomes: &mut Vec<(u64, bool, bool)>, seq: u64, on_time: bool, lost: &mut u64| {
            let slot = &mut outcomes[(seq as usize) % OUTCOMES];
            if slot.0 != u64::MAX && slot.1 && !slot.2 {
                *lost += 1;
            }
            *slot = (seq, on_time, false);
        };
    let mut pending: Vec<ActuatorCommand> = Vec::with_capacity(ipc::COMMAND_BUFFER);
    let mut last_t = 0u64;
    let mut end = false;
    let mut last_flush = monotonic_ns();
    let mut last_sample = None::<u64>;
    let idle_ns = (cli.idle_timeout * 1e9) as u64;
    // Lockstep: the loop waits for this recorder when one of its buffers is full, so it drains
    // them every 200 us (a 256-command buffer lasts about 1 ms at lockstep speed).
    let poll_ns = if cli.common.lockstep {
        200_000
    } else {
        cli.poll_ms.max(1) * 1_000_000
    };
    let mut next_wake = monotonic_ns();
    let outcome = loop {
        let mut any = false;
        while let Some(c) = cycles.receive().context("receiving cycle reports")? {
            any = true;
            if let Some(expected) = seq_cycle.check(c.header.seq) {
                log.write_gap(topics::CYCLE, c.header.sim_time_ns, expected, c.header.seq)?;
            }
            set_outcome(
                &mut outcomes,
                c.header.seq,
                c.outcome == OUTCOME_ON_TIME,
                &mut unlogged_commands,
            );
            log.write_cycle(&c)?;
        }
        while let Some(c) = commands.receive().context("receiving commands")? {
            any = true;
            if let Some(expected) = seq_command.check(c.header.seq) {
                log.write_gap(
                    topics::COMMAND,
                    c.header.sim_time_ns,
                    expected,
                    c.header.seq,
                )?;
            }
            pending.push(*c);
        }
        // States after cycle reports and commands: state k is published before its command and
        // its report, so every state a received command or report refers to is logged before
        // the command is (its tracking error needs it). In the other order a recorder preempted
        // between two drains logged a command without its tracking error (2 in 600 000 under
        // stress-ng).
        while let Some(s) = states.receive().context("receiving states")? {
            any = true;
            last_t = s.header.sim_time_ns;
            // The next segment starts with the first state past this one's end.
            if segment_ns > 0
                && last_t >= (segment + 1) * segment_ns
                && s.header.flags & FLAG_END_OF_RUN == 0
            {
                segment = last_t / segment_ns;
                let next = segment_path(&path, segment as usize);
                let file = std::fs::File::create(&next)
                    .with_context(|| format!("cannot create {}", next.display()))?;
                let mut info = run_info.clone();
                info["segment"] = serde_json::json!(segment);
                log = log.next_segment(std::io::BufWriter::with_capacity(1 << 16, file), &info)?;
                log.write_scene_window(&planner, duration, window(segment))?;
                files.push(next.display().to_string());
            }
            if let Some(expected) = seq_state.check(s.header.seq) {
                log.write_gap(topics::STATE, last_t, expected, s.header.seq)?;
            }
            log.write_state(&s)?;
            if s.header.flags & FLAG_END_OF_RUN != 0 {
                end = true;
            }
        }
        // A command is logged once the plant's report says whether it was applied (the report
        // of state k comes at the next tick); after PENDING_TICKS without one, as unknown.
        let newest = seq_cycle.last();
        let mut i = 0;
        while i < pending.len() {
            let c = pending[i];
            let slot = &mut outcomes[(c.state_seq as usize) % OUTCOMES];
            if slot.0 == c.state_seq {
                slot.2 = true;
                log.write_command(&c, Some(slot.1))?;
            } else if newest.is_some_and(|n| n > c.state_seq + PENDING_TICKS) {
                log.write_command(&c, None)?;
            } else {
                i += 1;
                continue;
            }
            pending.swap_remove(i);
        }
        while let Some(r) = references.receive().context("receiving references")? {
            any = true;
            if let Some(expected) = seq_reference.check(r.header.seq) {
                log.write_gap(
                    topics::REFERENCE,
                    r.header.sim_time_ns,
                    expected,
                    r.header.seq,
                )?;
            }
            log.write_reference(&r)?;
        }
        let now = monotonic_ns();
        if any {
            last_sample = Some(now);
        }
        if end {
            break "end of run";
        }
        if ipc::termination_requested() {
            break "interrupted";
        }
        if last_sample.is_some_and(|t| now - t > idle_ns) {
            break "no samples (the plant is gone)";
        }
        if now - last_flush >= cli.flush_ms * 1_000_000 {
            log.flush()?;
            last_flush = now;
        }
        next_wake = (next_wake + poll_ns).max(now);
        sleep_until(next_wake);
    };
    // Commands and cycle reports of the last tick may still be on their way.
    sleep_until(monotonic_ns() + 20_000_000);
    while let Some(c) = cycles.receive().context("receiving cycle reports")? {
        set_outcome(
            &mut outcomes,
            c.header.seq,
            c.outcome == OUTCOME_ON_TIME,
            &mut unlogged_commands,
        );
        log.write_cycle(&c)?;
    }
    while let Some(c) = commands.receive().context("receiving commands")? {
        pending.push(*c);
    }
    pending.sort_by_key(|c| c.header.seq);
    for c in &pending {
        let slot = &mut outcomes[(c.state_seq as usize) % OUTCOMES];
        let known = slot.0 == c.state_seq;
        if known {
            slot.2 = true;
        }
        log.write_command(c, known.then_some(slot.1))?;
    }
    unlogged_commands += outcomes
        .iter()
        .filter(|(seq, on_time, logged)| *seq != u64::MAX && *on_time && !*logged)
        .count() as u64;
    let counts = log
        .finish()
        .with_context(|| format!("finishing {}", path.display()))?;
    let summary = serde_json::json!({
        "process": "recorder",
        "outcome": outcome,
        "file": path.display().to_string(),
        "segments": files,
        "segment_seconds": cli.segment_seconds,
        "messages": counts,
        // On-time cycles whose applied command is not in the log (see `outcomes`).
        "unlogged_commands": unlogged_commands,
        "last_sim_time_s": last_t as f64 * 1e-9,
        "rss_bytes": realtime::rss_bytes(),
        "peak_rss_bytes": realtime::peak_rss_bytes(),
    });
    write_outputs(&cli.common.out, "recorder", &summary, &[])
        .context("writing recorder outputs")?;
    eprintln!(
        "quadsim-recorder: {outcome}: {} states, {} commands, {} references, {} gaps ({} samples missing) in {}",
        counts.states, counts.commands, counts.references, counts.gaps, counts.missing,
        path.display()
    );
    Ok(())
}
