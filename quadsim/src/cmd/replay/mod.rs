//! `quadsim replay`: replays a flight log through the controller and compares every command
//! with the recorded one, bit for bit (`crate::replay`).
//!
//! By default the real `controller-proc` answers, over iceoryx2 in lockstep: this tool plays
//! the plant (it publishes the recorded states and waits for each command) and the planner (it
//! serves the controller's reference requests from the recorded references, so the controller
//! gets exactly what it got in the run, whatever the planner's settings). `--in-process` runs
//! the controller library in this process instead.

mod wire;

use crate::replay::{self, Controller, InProcess, Plan, Recorded};
use anyhow::{Context, Result};
use shared_types::config::Scenario;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Replays a quadsim flight log (one vehicle) through the controller and compares every
/// command with the recorded one bit for bit.
///
/// Exit status: 0 every replayed command equals the recorded one and every tick was replayed
/// and compared (with --scenario: the replay ran; the first divergence is printed); 1 a command
/// differs (the tick, the time, the field and both values are printed) or the replay failed;
/// 2 every compared command is identical but some ticks could not be replayed or compared (a
/// log with gaps: they are listed).
#[derive(clap::Args, Debug)]
pub struct Cli {
    /// The flight log (flight.mcap; later segments are read with it).
    flight: PathBuf,
    /// Run the controller library in this process instead of controller-proc over iceoryx2.
    #[arg(long)]
    in_process: bool,
    /// Replay with this scenario instead of the recorded one (e.g. a changed gain); writes the
    /// new commands (commands.csv) and the figures (comparison.png, lyapunov.png) into --out.
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// Output folder for commands.csv, comparison.png, lyapunov.png and the controller's
    /// report (default with --scenario: replay/ next to the log; without: nothing is written
    /// but the controller's report, in a temporary folder).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// The controller-proc binary (default: the one next to this binary).
    #[arg(long, value_name = "FILE")]
    controller_bin: Option<PathBuf>,
    /// iceoryx2 prefix of the replay's services (default: replay<pid>_).
    #[arg(long, value_name = "PREFIX")]
    prefix: Option<String>,
    /// Seconds to wait for any one answer of the controller.
    #[arg(long, value_name = "SECONDS", default_value_t = 10.0)]
    timeout: f64,
}

/// `quadsim replay`: exit status 0, 1 or 2 (see [`Cli`]).
pub fn main(cli: Cli) -> i32 {
    runtime::ipc::quiet_logs();
    runtime::ipc::install_termination_handler();
    crate::report_error("replay", run(cli))
}

/// "3, 7-9, 12" for sorted ticks (at most `max` ranges shown).
fn ranges(ticks: &[u64], max: usize) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut i = 0;
    while i < ticks.len() {
        let mut j = i;
        while j + 1 < ticks.len() && ticks[j + 1] == ticks[j] + 1 {
            j += 1;
        }
        parts.push(if i == j {
            ticks[i].to_string()
        } else {
            format!("{}-{}", ticks[i], ticks[j])
        });
        i = j + 1;
    }
    let more = parts.len().saturating_sub(max);
    parts.truncate(max);
    let mut text = parts.join(", ");
    if more > 0 {
        text.push_str(&format!(" and {more} more ranges"));
    }
    text
}

fn describe(rec: &Recorded, plan: &Plan) {
    println!(
        "plan: {} ticks to feed ({} to compare); the controller skipped {} states in the run (not fed); {} commands lost from the log; the plant held {} ticks ({} with their late command, compared; {} without)",
        plan.steps.len(),
        plan.steps.iter().filter(|s| s.command.is_some()).count(),
        plan.skipped_by_controller,
        plan.lost_commands,
        rec.held.len(),
        plan.held_compared,
        plan.held_without_command
    );
    if !plan.unreplayable.is_empty() {
        println!(
            "could not replay {} ticks (state or reference not in the log): {}",
            plan.unreplayable.len(),
            ranges(&plan.unreplayable, 20)
        );
    }
    if !plan.uncompared.is_empty() {
        println!(
            "replayed without a recorded command to compare ({} ticks around lost commands): {}",
            plan.uncompared.len(),
            ranges(&plan.uncompared, 20)
        );
    }
    if !plan.held_reference.is_empty() {
        println!(
            "replayed, not compared ({} ticks where the run's controller held its reference): {}",
            plan.held_reference.len(),
            ranges(&plan.held_reference, 20)
        );
    }
}

fn run(cli: Cli) -> Result<i32> {
    let started = Instant::now();
    let rec =
        replay::read(&cli.flight).with_context(|| format!("reading {}", cli.flight.display()))?;
    println!(
        "quadsim replay: {} ({}, contract v{}{}): {} commands, {} states, {} references",
        cli.flight.display(),
        rec.mode,
        rec.contract_version,
        if rec.truncated { ", cut short" } else { "" },
        rec.commands.len(),
        rec.states.len(),
        rec.references.len()
    );
    if rec.mode == "in-process" {
        println!(
            "an in-process log: the plant's rotor-limit bit in its saturation is not compared"
        );
    }
    if !rec.states_are_the_controllers() {
        println!(
            "warning: an in-process log with [plant.state_noise] holds the true states, not the noisy ones the controller was given: its commands cannot be reproduced"
        );
    }
    if !rec.has_health() {
        println!("the log predates the health flags (contract v4): health is not compared");
    }
    let scenario = match &cli.scenario {
        Some(path) => Scenario {
            faults: Default::default(),
            ..Scenario::load(path).with_context(|| format!("--scenario {}", path.display()))?
        },
        None => rec.scenario.clone(),
    };
    let plan = replay::plan(&rec);
    describe(&rec, &plan);
    let changed = cli.scenario.is_some();
    let out_dir = match (&cli.out, changed) {
        (Some(d), _) => Some(d.clone()),
        (None, true) => Some(
            cli.flight
                .parent()
                .unwrap_or_else(|| Path::new("."))
                .join("replay"),
        ),
        (None, false) => None,
    };
    if let Some(d) = &out_dir {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let keep = out_dir.is_some();
    let t0 = Instant::now();
    let (outcome, how) = if cli.in_process {
        let mut c = InProcess::new(&scenario)?;
        (
            replay::run(&rec, &plan, &mut c as &mut dyn Controller, !changed, keep)?,
            "the controller library in process",
        )
    } else {
        let work = match &out_dir {
            Some(d) => d.clone(),
            None => std::env::temp_dir().join(format!("quadsim-replay-{}", std::process::id())),
        };
        let outcome = wire::replay(&cli, &scenario, &rec, &plan, &work, !changed, keep)?;
        if out_dir.is_none() {
            let _ = std::fs::remove_dir_all(&work);
        }
        (outcome, "controller-proc over iceoryx2 (lockstep)")
    };
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "replayed {} ticks through {how} in {secs:.2} s: {} commands compared, {} differ",
        outcome.replayed, outcome.compared, outcome.differing
    );
    if let Some(d) = &out_dir {
        let csv = d.join("commands.csv");
        replay::write_csv(&csv, &rec, &outcome)?;
        let title = cli.flight.display().to_string();
        let comparison = d.join("comparison.png");
        replay::write_comparison_figure(&comparison, &rec, &outcome, &title)?;
        let lyapunov = d.join("lyapunov.png");
        replay::write_lyapunov_figure(&lyapunov, &rec, Some(&outcome), &title)?;
        println!(
            "wrote {}, {} and {}",
            csv.display(),
            comparison.display(),
            lyapunov.display()
        );
    }
    let incomplete = !plan.unreplayable.is_empty()
        || !plan.uncompared.is_empty()
        || !plan.held_reference.is_empty();
    let code = match (&outcome.first_difference, changed) {
        (Some(d), true) => {
            println!("first divergence: {d}");
            println!("result: diverged");
            0
        }
        (Some(d), false) => {
            println!("first difference: {d}");
            println!("result: different");
            1
        }
        (None, _) if incomplete => {
            println!("result: incomplete (every compared command identical)");
            2
        }
        (None, _) => {
            println!("result: identical");
            0
        }
    };
    eprintln!(
        "quadsim replay: done in {:.2} s",
        started.elapsed().as_secs_f64()
    );
    Ok(code)
}
