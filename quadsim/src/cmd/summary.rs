//! `quadsim summary`: merges the processes' reports of a run into `summary.json` and prints the
//! one-screen summary ([`crate::summary`]). It works from the reports that exist: a process
//! that wrote none (it was killed, or failed) is named with how it ended (`--ended`, from the
//! launch script). It counts what the logs lost (CSV rows, MCAP messages per topic), repairs a
//! `trajectory.csv` whose last row a kill tore, and exits with status 3 when anything was lost,
//! unless `--allow-log-loss`.

use crate::summary::summarize;
use anyhow::{Context, Result};
use std::path::PathBuf;

/// Merges plant.json, controller.json, planner.json and recorder.json of a run folder into
/// summary.json and prints a one-screen summary; exits 3 when a log lost samples.
#[derive(clap::Args, Debug)]
pub struct Cli {
    /// The run's output folder.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// How a process ended, as NAME=HOW (e.g. `plant=killed by signal 9 (SIGKILL)`); given by
    /// the launch script for every process it started.
    #[arg(long, value_name = "NAME=HOW", value_parser = parse_ended)]
    ended: Vec<(String, String)>,
    /// Exit 0 even when a log lost samples (the loss is still counted and shown).
    #[arg(long)]
    allow_log_loss: bool,
}

fn parse_ended(s: &str) -> Result<(String, String), String> {
    s.split_once('=')
        .map(|(n, h)| (n.to_string(), h.to_string()))
        .ok_or_else(|| format!("'{s}' is not NAME=HOW (e.g. plant=exit status 0)"))
}

/// `quadsim summary`: exit status 0, 3 when a log lost samples, 1 on an error.
pub fn main(cli: Cli) -> i32 {
    crate::report_error("summary", run(cli))
}

fn run(cli: Cli) -> Result<i32> {
    let ended = cli.ended.iter().cloned().collect();
    let s = summarize(&cli.out, &ended, cli.allow_log_loss)?;
    let path = cli.out.join("summary.json");
    std::fs::write(&path, s.json_text()?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    print!("{}", s.text);
    Ok(s.exit_code)
}
