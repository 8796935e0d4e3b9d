//! `quadsim-summary`: merges the three processes' reports of a run into `summary.json` and
//! prints the one-screen summary.

use anyhow::{Context, Result};
use clap::Parser;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// Merges plant.json, controller.json and planner.json of a run folder into summary.json and
/// prints a one-screen summary.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Cli {
    /// The run's output folder.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
}

fn main() {
    if let Err(e) = run() {
        eprintln!(
            "quadsim-summary: error: {}",
            shared_types::rt::cli::error_text(e.as_ref())
        );
        std::process::exit(1);
    }
}

fn read(dir: &Path, name: &str) -> Result<Value> {
    let path = dir.join(format!("{name}.json"));
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {} (did {name}-proc finish?)", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not valid JSON", path.display()))
}

fn us(v: &Value) -> String {
    v.as_f64()
        .map_or_else(|| "-".to_string(), |x| format!("{x:.1}"))
}

fn sci(v: &Value) -> String {
    v.as_f64()
        .map_or_else(|| "-".to_string(), |x| format!("{x:.2e}"))
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    let plant = read(&cli.out, "plant")?;
    let controller = read(&cli.out, "controller")?;
    let planner = read(&cli.out, "planner")?;
    // The recorder's report exists only for a recorded run that finished its log.
    let recorder = read(&cli.out, "recorder").unwrap_or(Value::Null);
    let d = &plant["deadlines"];
    let summary = json!({
        "run": cli.out.display().to_string(),
        "mode": plant["mode"],
        "outcome": {
            "plant": plant["outcome"], "controller": controller["outcome"], "planner": planner["outcome"],
        },
        "cycles": plant["ticks"],
        "wall_time_s": plant["wall_time_s"],
        "steps_per_second": plant["steps_per_second"],
        "misses": {
            "total": plant["misses"],
            "host_stall": d["host_stalls"],
            "loop": d["loop_misses"],
            "controller_absent": d["controller_absent"],
            "late_commands": d["late_commands"],
            "rejected_commands": d["rejected_commands"],
        },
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
        "  misses {} (host stall {}, loop {}, controller absent {}); late commands {}; state gaps {}; states skipped {}",
        plant["misses"],
        d["host_stalls"],
        d["loop_misses"],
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
    Ok(())
}
