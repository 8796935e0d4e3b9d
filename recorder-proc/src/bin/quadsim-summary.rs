//! `quadsim-summary`: merges the processes' reports of a run into `summary.json` and prints the
//! one-screen summary. It works from the reports that exist: a process that wrote none (it was
//! killed, or failed) is named with how it ended (`--ended`, from the launch script). It counts
//! what the logs lost (CSV rows, MCAP messages per topic), repairs a `trajectory.csv` whose last
//! row a kill tore, and exits with [`LOG_LOSS_EXIT`] when anything was lost, unless
//! `--allow-log-loss`.

use anyhow::{Context, Result};
use clap::Parser;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// Exit status when a log lost samples (and `--allow-log-loss` was not given).
const LOG_LOSS_EXIT: i32 = 3;

/// Merges plant.json, controller.json, planner.json and recorder.json of a run folder into
/// summary.json and prints a one-screen summary; exits 3 when a log lost samples.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Cli {
    /// The run's output folder.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// How a process ended, as NAME=TEXT (e.g. `plant=killed by signal 9 (SIGKILL)`); given by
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

fn main() {
    match run() {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!(
                "quadsim-summary: error: {}",
                runtime::cli::error_text(e.as_ref())
            );
            std::process::exit(1);
        }
    }
}

/// `<name>.json` of the run, or None when the process wrote no report.
fn read(dir: &Path, name: &str) -> Result<Option<Value>> {
    let path = dir.join(format!("{name}.json"));
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
    };
    serde_json::from_str(&text)
        .map(Some)
        .with_context(|| format!("{} is not valid JSON", path.display()))
}

/// What `trajectory.csv` holds: complete data rows, and whether a torn last row (a kill inside
/// a write) was cut off.
fn repair_csv(path: &Path) -> Result<Option<(u64, bool)>> {
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
    };
    let whole = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let torn = whole < bytes.len();
    if torn {
        let f = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .with_context(|| format!("cannot open {}", path.display()))?;
        f.set_len(whole as u64)
            .with_context(|| format!("cannot cut the torn row of {}", path.display()))?;
    }
    let lines = bytes[..whole].iter().filter(|&&b| b == b'\n').count() as u64;
    Ok(Some((lines.saturating_sub(1), torn)))
}

fn us(v: &Value) -> String {
    v.as_f64()
        .map_or_else(|| "-".to_string(), |x| format!("{x:.1}"))
}

fn sci(v: &Value) -> String {
    v.as_f64()
        .map_or_else(|| "-".to_string(), |x| format!("{x:.2e}"))
}

fn run() -> Result<i32> {
    let cli = Cli::parse();
    let ended: std::collections::BTreeMap<_, _> = cli.ended.iter().cloned().collect();
    let names = ["plant", "controller", "planner", "recorder"];
    let mut reports = Vec::new();
    for n in names {
        reports.push(read(&cli.out, n)?);
    }
    let processes: serde_json::Map<String, Value> = names
        .iter()
        .zip(&reports)
        .filter(|(n, r)| r.is_some() || ended.contains_key(**n))
        .map(|(n, r)| {
            let v = json!({
                "report": r.is_some(),
                "outcome": r.as_ref().map_or(Value::Null, |r| r["outcome"].clone()),
                "ended": ended.get(*n),
            });
            (n.to_string(), v)
        })
        .collect();
    let [plant, controller, planner, recorder] =
        <[Option<Value>; 4]>::try_from(reports).expect("four reports");
    let no_report: Vec<String> = processes
        .iter()
        .filter(|(_, v)| v["report"] == false)
        .map(|(n, v)| format!("{n} ({})", v["ended"].as_str().unwrap_or("unknown")))
        .collect();
    let plant = plant.unwrap_or(Value::Null);
    let controller = controller.unwrap_or(Value::Null);
    let planner = planner.unwrap_or(Value::Null);
    let recorder = recorder.unwrap_or(Value::Null);

    // What the logs lost. CSV: rows the plant dropped (real time, a full ring), and a torn last
    // row. MCAP: samples missing per topic (gaps in the sequence numbers), less the states the
    // plant did not publish on purpose (fault injection).
    let csv = repair_csv(&cli.out.join("trajectory.csv"))?;
    let csv_dropped = plant["records_dropped"].as_u64().unwrap_or(0);
    let torn = u64::from(csv.is_some_and(|c| c.1));
    let m = &recorder["messages"];
    let get = |k: &str| m[k].as_u64().unwrap_or(0);
    let fault_states = plant["fault_dropped_states"].as_u64().unwrap_or(0);
    let mcap_loss = json!({
        "states": get("missing_states").saturating_sub(fault_states),
        // Two views of one loss: gaps in the commands' numbers, and on-time cycles whose
        // command is not in the log (which also sees a restarted controller's lost command).
        "commands": get("missing_commands").max(recorder["unlogged_commands"].as_u64().unwrap_or(0)),
        "references": get("missing_references"),
        "cycles": get("missing_cycles"),
    });
    let mcap_total: u64 = mcap_loss
        .as_object()
        .map_or(0, |o| o.values().filter_map(Value::as_u64).sum());
    // A recorder that wrote no report (killed) left a log whose loss nobody counted: the log is
    // not whole, and the summary says so.
    let recorder_silent = recorder.is_null() && cli.out.join("flight.mcap").exists();
    let loss_total = csv_dropped + torn + mcap_total + u64::from(recorder_silent);
    let log_loss = json!({
        "total": loss_total,
        "csv_rows_dropped": csv_dropped,
        "csv_torn_rows_removed": torn,
        "csv_rows": csv.map(|c| c.0),
        "mcap_missing": mcap_loss,
        "mcap_gaps": m["gaps"],
        "mcap_uncounted": recorder_silent,
        "allowed": cli.allow_log_loss,
    });
    let d = &plant["deadlines"];
    let summary = json!({
        "run": cli.out.display().to_string(),
        "mode": plant["mode"],
        "processes": processes,
        "log_loss": log_loss,
        "outcome": {
            "plant": plant["outcome"], "controller": controller["outcome"], "planner": planner["outcome"],
        },
        "cycles": plant["ticks"],
        "wall_time_s": plant["wall_time_s"],
        "steps_per_second": plant["steps_per_second"],
        "misses": {
            "total": plant["misses"],
            "host_stall": d["host_stalls"],
            "controller_late_wake": d["controller_late_wakes"],
            "controller_descheduled": d["controller_descheduled"],
            "loop": d["loop_misses"],
            "unanswered": d["unanswered"],
            "controller_absent": d["controller_absent"],
            "late_commands": d["late_commands"],
            "rejected_commands": d["rejected_commands"],
        },
        "steal_ms": plant["steal_ms"],
        "late_policy": plant["late_policy"],
        "slips": plant["slips"],
        "slipped_ms": plant["slipped_ms"],
        "state_gaps": controller["state_gaps"],
        "states_skipped": controller["states_skipped"],
        "commands_sent": controller["commands_sent"],
        "references_published": planner["published"],
        "held_references": controller["held_references"],
        "histograms_us": {
            "plant_wake_jitter": plant["histograms"]["plant_wake_jitter"],
            "state_to_controller_wake": controller["histograms"]["controller_wake"],
            "controller_compute": controller["histograms"]["controller_compute"],
            "round_trip": plant["histograms"]["round_trip"],
            "deadline_slack": plant["histograms"]["deadline_slack"],
        },
        "allocations": {
            "plant_steady": plant["steady_allocations"], "plant_cycles": plant["steady_cycles"],
            "controller_steady": controller["steady_allocations"], "controller_cycles": controller["steady_cycles"],
        },
        "page_faults": {
            "memory_lock": plant["memory_lock"],
            "plant_steady": plant["steady_page_faults"],
            "controller_steady": controller["steady_page_faults"],
        },
        "rss_bytes": { "plant": plant["rss_bytes"], "controller": controller["rss_bytes"], "planner": planner["rss_bytes"], "recorder": recorder["rss_bytes"] },
        "peak_rss_bytes": { "plant": plant["peak_rss_bytes"], "controller": controller["peak_rss_bytes"], "planner": planner["peak_rss_bytes"], "recorder": recorder["peak_rss_bytes"] },
        "tracking": plant["metrics"],
    });
    let path = cli.out.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&summary)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;

    println!(
        "quadsim run {}  ({})",
        cli.out.display(),
        plant["mode"].as_str().unwrap_or("?")
    );
    println!(
        "  {} cycles in {:.2} s wall ({:.0} steps/s); outcome: plant {}, controller {}, planner {}",
        plant["ticks"],
        plant["wall_time_s"].as_f64().unwrap_or(0.0),
        plant["steps_per_second"].as_f64().unwrap_or(0.0),
        plant["outcome"],
        controller["outcome"],
        planner["outcome"]
    );
    println!(
        "  misses {} (host stall {}, controller woke late {}, controller descheduled {}, loop {}, unanswered {}, controller absent {}); late commands {}; state gaps {}; states skipped {}",
        plant["misses"],
        d["host_stalls"],
        d["controller_late_wakes"],
        d["controller_descheduled"],
        d["loop_misses"],
        d["unanswered"],
        d["controller_absent"],
        d["late_commands"],
        controller["state_gaps"],
        controller["states_skipped"]
    );
    if plant["mode"] == "real-time" {
        println!(
            "  host stalls of the plant: {} slips, {:.1} ms in all (late policy: {})",
            plant["slips"],
            plant["slipped_ms"].as_f64().unwrap_or(0.0),
            plant["late_policy"].as_str().unwrap_or("?")
        );
    }
    if !no_report.is_empty() {
        println!("  NO REPORT from: {}", no_report.join(", "));
    }
    if loss_total == 0 {
        println!("  logs: complete (trajectory.csv and flight.mcap lost nothing)");
    } else {
        println!(
            "  LOG LOSS: trajectory.csv {} rows dropped{}; flight.mcap missing states {}, commands {}, references {}, cycle reports {}{}",
            csv_dropped,
            if torn > 0 { ", 1 torn row removed" } else { "" },
            mcap_loss["states"],
            mcap_loss["commands"],
            mcap_loss["references"],
            mcap_loss["cycles"],
            if cli.allow_log_loss { " (allowed)" } else { " (exit status 3; --allow-log-loss accepts it)" }
        );
        if recorder_silent {
            println!(
                "  LOG LOSS: the recorder wrote no report ({}): flight.mcap is unfinished and its loss uncounted (quadsim-log check reads what it holds)",
                ended.get("recorder").map_or("ended unknown", String::as_str)
            );
        }
    }
    println!(
        "  {:<34} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9} {:>8}",
        "hop (us)", "p50", "p90", "p99", "p99.9", "p99.99", "max", "count"
    );
    for (name, h) in [
        (
            "plant wake jitter",
            &plant["histograms"]["plant_wake_jitter"],
        ),
        (
            "state publish -> controller wake",
            &controller["histograms"]["controller_wake"],
        ),
        (
            "controller compute + publish",
            &controller["histograms"]["controller_compute"],
        ),
        (
            "round trip (state -> command)",
            &plant["histograms"]["round_trip"],
        ),
        ("deadline slack", &plant["histograms"]["deadline_slack"]),
    ] {
        println!(
            "  {:<34} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9} {:>8}",
            name,
            us(&h["p50_us"]),
            us(&h["p90_us"]),
            us(&h["p99_us"]),
            us(&h["p99_9_us"]),
            us(&h["p99_99_us"]),
            us(&h["max_us"]),
            h["count"]
        );
    }
    let m = &plant["metrics"];
    let settle = |c: &Value| {
        c["settle_time"]
            .as_f64()
            .map_or_else(|| "never".to_string(), |t| format!("{t:.3} s"))
    };
    println!(
        "  tracking: settle (5 cm) x {}, y {}, z {}; RMS after {} s: x {} y {} z {} m",
        settle(&m["x"]),
        settle(&m["y"]),
        settle(&m["z"]),
        m["steady_from"],
        sci(&m["x"]["rms_steady"]),
        sci(&m["y"]["rms_steady"]),
        sci(&m["z"]["rms_steady"])
    );
    println!(
        "  files: trajectory.csv, *.hgrm, summary.json in {}",
        cli.out.display()
    );
    Ok(if loss_total > 0 && !cli.allow_log_loss {
        LOG_LOSS_EXIT
    } else {
        0
    })
}
