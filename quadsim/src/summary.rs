//! The run summary: the processes' reports of a run merged into `summary.json`, what the logs
//! lost (CSV rows, MCAP messages per topic), and the one-screen text. Works from the reports
//! that exist: a process that wrote none is named with how it ended. `quadsim summary` is its
//! command line.

use serde_json::{json, Value};
use shared_types::trajectory::TrajectoryFormat;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Exit status when a log lost samples (and the loss was not allowed).
pub const LOG_LOSS_EXIT: i32 = 3;

/// Errors of reading or writing a run's files.
#[derive(Debug, thiserror::Error)]
pub enum SummaryError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path} is not valid JSON: {source}")]
    Json {
        path: PathBuf,
        source: serde_json::Error,
    },
    #[error("cannot repair {path}: {source}")]
    Repair {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// `<name>.json` of the run, or None when the process wrote no report.
pub fn read_report(dir: &Path, name: &str) -> Result<Option<Value>, SummaryError> {
    let path = dir.join(format!("{name}.json"));
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => return Err(SummaryError::Read { path, source }),
    };
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|source| SummaryError::Json { path, source })
}

/// What `trajectory.csv` holds: complete data rows, and whether a torn last row (a kill inside
/// a write) was cut off. None: there is no file.
pub fn repair_csv(path: &Path) -> Result<Option<(u64, bool)>, SummaryError> {
    let repair = |source| SummaryError::Repair {
        path: path.to_path_buf(),
        source,
    };
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(repair(e)),
    };
    let whole = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let torn = whole < bytes.len();
    if torn {
        let f = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(repair)?;
        f.set_len(whole as u64).map_err(repair)?;
    }
    let lines = bytes[..whole].iter().filter(|&&b| b == b'\n').count() as u64;
    Ok(Some((lines.saturating_sub(1), torn)))
}

/// What the run's trajectory file holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrajectoryFile {
    /// `trajectory.csv` or `trajectory.parquet`.
    pub name: &'static str,
    /// Complete rows in the file.
    pub rows: u64,
    /// A torn last CSV row was cut off.
    pub torn: bool,
    /// Rows the plant wrote that the file does not hold (a Parquet file without footer: all).
    pub missing: u64,
}

/// Checks the trajectory file in `dir` against the rows the plant's report says it wrote
/// (`trajectory.csv` is repaired, [`repair_csv`]). None: the run has no trajectory file.
pub fn check_trajectory(dir: &Path, plant: &Value) -> Result<Option<TrajectoryFile>, SummaryError> {
    let written = plant["rows_written"].as_u64();
    if let Some((rows, torn)) = repair_csv(&dir.join(TrajectoryFormat::Csv.file_name()))? {
        return Ok(Some(TrajectoryFile {
            name: TrajectoryFormat::Csv.file_name(),
            rows,
            torn,
            missing: 0,
        }));
    }
    let parquet = dir.join(TrajectoryFormat::Parquet.file_name());
    if !parquet.exists() {
        return Ok(None);
    }
    // A file without its footer (a killed plant) is unreadable: every row is lost.
    let rows = flightlog::trajectory::count_rows(&parquet).unwrap_or(0);
    Ok(Some(TrajectoryFile {
        name: TrajectoryFormat::Parquet.file_name(),
        rows,
        torn: false,
        missing: written.map_or(0, |w| w.saturating_sub(rows)),
    }))
}

fn us(v: &Value) -> String {
    v.as_f64()
        .map_or_else(|| "-".to_string(), |x| format!("{x:.1}"))
}

fn sci(v: &Value) -> String {
    v.as_f64()
        .map_or_else(|| "-".to_string(), |x| format!("{x:.2e}"))
}

/// The reports of a run (`Value::Null` for a process that wrote none).
#[derive(Debug, Clone, Default)]
pub struct Reports {
    pub plant: Value,
    pub controller: Value,
    pub planner: Value,
    pub recorder: Value,
}

/// What the logs lost, and the total (0: the logs are whole).
#[derive(Debug, Clone, PartialEq)]
pub struct LogLoss {
    pub json: Value,
    pub total: u64,
    pub csv_dropped: u64,
    pub torn: u64,
    pub mcap: Value,
    /// A recorder that wrote no report left a log whose loss nobody counted.
    pub recorder_silent: bool,
}

/// What the logs lost. CSV: rows the plant dropped (real time, a full ring), and a torn last
/// row. MCAP: samples missing per topic (gaps in the sequence numbers), less the states the
/// plant did not publish on purpose (fault injection). `trajectory`: from
/// [`check_trajectory`]; `flight_log_exists`: the run has a `flight.mcap`.
pub fn log_loss(
    r: &Reports,
    trajectory: Option<TrajectoryFile>,
    flight_log_exists: bool,
    allowed: bool,
) -> LogLoss {
    let (plant, recorder) = (&r.plant, &r.recorder);
    let csv_dropped = plant["records_dropped"].as_u64().unwrap_or(0);
    let torn = u64::from(trajectory.is_some_and(|c| c.torn));
    let file_missing = trajectory.map_or(0, |c| c.missing);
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
    let recorder_silent = recorder.is_null() && flight_log_exists;
    let total = csv_dropped + torn + file_missing + mcap_total + u64::from(recorder_silent);
    let json = json!({
        "total": total,
        "trajectory_file": trajectory.map(|c| c.name),
        "csv_rows_dropped": csv_dropped,
        "csv_torn_rows_removed": torn,
        "csv_rows": trajectory.map(|c| c.rows),
        "trajectory_rows_missing": file_missing,
        "mcap_missing": mcap_loss,
        "mcap_gaps": m["gaps"],
        "mcap_uncounted": recorder_silent,
        "allowed": allowed,
    });
    LogLoss {
        json,
        total,
        csv_dropped: csv_dropped + file_missing,
        torn,
        mcap: mcap_loss,
        recorder_silent,
    }
}

/// A run's summary: `summary.json`'s value, the one-screen text, and the exit status.
pub struct Summary {
    pub json: Value,
    pub text: String,
    pub exit_code: i32,
}

/// Summarizes the run in `dir`. `ended`: how each process ended (from the launch script);
/// `allow_log_loss`: a loss is shown but exits 0.
/// User + system CPU seconds of a process's report (null when it has none).
fn cpu(report: &Value) -> Value {
    match (
        report["cpu_user_s"].as_f64(),
        report["cpu_system_s"].as_f64(),
    ) {
        (Some(u), Some(s)) => (u + s).into(),
        _ => Value::Null,
    }
}

pub fn summarize(
    dir: &Path,
    ended: &BTreeMap<String, String>,
    allow_log_loss: bool,
) -> Result<Summary, SummaryError> {
    let names = ["plant", "controller", "planner", "recorder"];
    let mut reports = Vec::new();
    for n in names {
        reports.push(read_report(dir, n)?);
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

    let reports = Reports {
        plant: plant.clone(),
        controller: controller.clone(),
        planner: planner.clone(),
        recorder: recorder.clone(),
    };
    let trajectory = check_trajectory(dir, &plant)?;
    let trajectory_name = trajectory.map_or("trajectory.csv", |t| t.name);
    let loss = log_loss(
        &reports,
        trajectory,
        dir.join("flight.mcap").exists(),
        allow_log_loss,
    );
    let (log_loss, loss_total, csv_dropped, torn, mcap_loss, recorder_silent) = (
        loss.json.clone(),
        loss.total,
        loss.csv_dropped,
        loss.torn,
        &loss.mcap,
        loss.recorder_silent,
    );
    let d = &plant["deadlines"];
    let summary = json!({
        "run": dir.display().to_string(),
        "mode": plant["mode"],
        "processes": processes,
        "log_loss": log_loss,
        "live": recorder["live"],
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
            "link": d["link_misses"],
            "loop": d["loop_misses"],
            "unanswered": d["unanswered"],
            "controller_absent": d["controller_absent"],
            "late_commands": d["late_commands"],
            "rejected_commands": d["rejected_commands"],
        },
        "steal_ms": plant["steal_ms"],
        "fleet_log": {
            "every": recorder["fleet_log_every"],
            "decimated": recorder["messages"]["decimated"],
        },
        "late_policy": plant["late_policy"],
        "slips": plant["slips"],
        "slipped_ms": plant["slipped_ms"],
        "state_gaps": controller["state_gaps"],
        "states_skipped": controller["states_skipped"],
        "commands_sent": controller["commands_sent"],
        "references_published": planner["published"],
        "held_references": controller["held_references"],
        "health": {
            "flagged_commands": controller["health_flagged_commands"],
            "by_subsystem": controller["health_flags"],
            "first_flag_tick": controller["first_health_flag_tick"],
        },
        "histograms_us": {
            "plant_wake_jitter": plant["histograms"]["plant_wake_jitter"],
            "state_to_controller_wake": controller["histograms"]["controller_wake"],
            "controller_compute": controller["histograms"]["controller_compute"],
            "round_trip": plant["histograms"]["round_trip"],
            "deadline_slack": plant["histograms"]["deadline_slack"],
            "plant_compute": plant["histograms"]["plant_compute"],
        },
        "vehicles": plant["vehicles"],
        "fleet": plant["fleet"],
        "cpu_s": {
            "plant": cpu(&plant), "controller": cpu(&controller), "planner": cpu(&planner), "recorder": cpu(&recorder),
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
    let mut out = String::new();
    let _ = writeln!(
        out,
        "quadsim run {}  ({})",
        dir.display(),
        plant["mode"].as_str().unwrap_or("?")
    );
    let _ = writeln!(
        out,
        "  {} cycles in {:.2} s wall ({:.0} steps/s); outcome: plant {}, controller {}, planner {}",
        plant["ticks"],
        plant["wall_time_s"].as_f64().unwrap_or(0.0),
        plant["steps_per_second"].as_f64().unwrap_or(0.0),
        plant["outcome"],
        controller["outcome"],
        planner["outcome"]
    );
    let _ = writeln!(
        out,

        "  misses {} (host stall {}, controller woke late {}, controller descheduled {}, link {}, loop {}, unanswered {}, controller absent {}); late commands {}; state gaps {}; states skipped {}",
        plant["misses"],
        d["host_stalls"],
        d["controller_late_wakes"],
        d["controller_descheduled"],
        d["link_misses"],
        d["loop_misses"],
        d["unanswered"],
        d["controller_absent"],
        d["late_commands"],
        controller["state_gaps"],
        controller["states_skipped"]
    );
    if let Some(n) = controller["health_flagged_commands"].as_u64() {
        let by = &controller["health_flags"];
        let _ = writeln!(
            out,
            "  Lyapunov health: {n} flagged commands (z {}, x {}, y {}, psi {}){}",
            by[0],
            by[1],
            by[2],
            by[3],
            match controller["first_health_flag_tick"].as_u64() {
                Some(k) => format!(", the first at tick {k}"),
                None => String::new(),
            }
        );
    }
    if plant["mode"] == "real-time" {
        let _ = writeln!(
            out,
            "  host stalls of the plant: {} slips, {:.1} ms in all (late policy: {})",
            plant["slips"],
            plant["slipped_ms"].as_f64().unwrap_or(0.0),
            plant["late_policy"].as_str().unwrap_or("?")
        );
    }
    if !no_report.is_empty() {
        let _ = writeln!(out, "  NO REPORT from: {}", no_report.join(", "));
    }
    if loss_total == 0 {
        let _ = writeln!(
            out,
            "  logs: complete ({} and flight.mcap lost nothing)",
            if plant["trajectory"] == false {
                "the plant's metrics (no trajectory file)"
            } else {
                trajectory_name
            }
        );
    } else {
        let _ = writeln!(
        out,

            "  LOG LOSS: {} {} rows dropped{}; flight.mcap missing states {}, commands {}, references {}, cycle reports {}{}",
            if plant["trajectory"] == false {
                "the plant's metrics (no trajectory file)"
            } else {
                trajectory_name
            },
            csv_dropped,
            if torn > 0 { ", 1 torn row removed" } else { "" },
            mcap_loss["states"],
            mcap_loss["commands"],
            mcap_loss["references"],
            mcap_loss["cycles"],
            if allow_log_loss { " (allowed)" } else { " (exit status 3; --allow-log-loss accepts it)" }
        );
        if recorder_silent {
            let _ = writeln!(
        out,

                "  LOG LOSS: the recorder wrote no report ({}): flight.mcap is unfinished and its loss uncounted (quadsim log check reads what it holds)",
                ended.get("recorder").map_or("ended unknown", String::as_str)
            );
        }
    }
    if let Some(every) = recorder["fleet_log_every"].as_u64().filter(|k| *k > 1) {
        let _ = writeln!(
            out,
            "  fleet log: one tick in {every} in flight.mcap ({} fleet samples decimated by design, not lost; --log-every 1 keeps every tick)",
            recorder["messages"]["decimated"].as_u64().unwrap_or(0)
        );
    }
    // The live view is not a log: what it dropped for its clients is shown, the logs are whole.
    if let Some(live) = recorder["live"].as_object() {
        let _ = writeln!(
            out,
            "  live view {}: {} connections, {} messages dropped for the live view (per-tick topics every {} ticks; the logs are not affected)",
            live.get("address").and_then(Value::as_str).unwrap_or("?"),
            live.get("connections").unwrap_or(&Value::Null),
            live.get("dropped").unwrap_or(&Value::Null),
            live.get("every").unwrap_or(&Value::Null),
        );
    }
    let _ = writeln!(
        out,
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
        (
            "plant compute (settle -> states)",
            &plant["histograms"]["plant_compute"],
        ),
    ] {
        if h.is_null() {
            continue;
        }
        let _ = writeln!(
            out,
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
    let _ = writeln!(
        out,
        "  tracking: settle (5 cm) x {}, y {}, z {}; RMS after {} s: x {} y {} z {} m",
        settle(&m["x"]),
        settle(&m["y"]),
        settle(&m["z"]),
        m["steady_from"],
        sci(&m["x"]["rms_steady"]),
        sci(&m["y"]["rms_steady"]),
        sci(&m["z"]["rms_steady"])
    );
    let _ = writeln!(
        out,
        "  files: {}*.hgrm, summary.json in {}",
        trajectory.map_or(String::new(), |t| format!("{}, ", t.name)),
        dir.display()
    );
    Ok(Summary {
        json: summary,
        text: out,
        exit_code: if loss_total > 0 && !allow_log_loss {
            LOG_LOSS_EXIT
        } else {
            0
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn csv(rows: u64, torn: bool) -> TrajectoryFile {
        TrajectoryFile {
            name: "trajectory.csv",
            rows,
            torn,
            missing: 0,
        }
    }

    #[test]
    fn a_parquet_file_without_its_footer_loses_every_row_the_plant_wrote() {
        let dir = std::env::temp_dir().join(format!("qs-summary-pq-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("trajectory.parquet");
        let plant = json!({"rows_written": 3, "records_dropped": 0});
        let mut file = flightlog::trajectory::ParquetTrajectory::create(&path).unwrap();
        for v in 0..3 {
            file.push(v, &shared_types::trajectory::Row::default())
                .unwrap();
        }
        file.finish().unwrap();
        let whole = check_trajectory(&dir, &plant).unwrap().unwrap();
        assert_eq!((whole.rows, whole.missing), (3, 0));
        // Cut off the footer, as a killed plant leaves it.
        let len = std::fs::metadata(&path).unwrap().len();
        std::fs::OpenOptions::new()
            .write(true)
            .open(&path)
            .unwrap()
            .set_len(len - 8)
            .unwrap();
        let cut = check_trajectory(&dir, &plant).unwrap().unwrap();
        assert_eq!((cut.rows, cut.missing), (0, 3));
        let l = log_loss(&reports(plant, Value::Null), Some(cut), false, false);
        assert_eq!(l.total, 3);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn reports(plant: Value, recorder: Value) -> Reports {
        Reports {
            plant,
            recorder,
            ..Reports::default()
        }
    }

    #[test]
    fn whole_logs_lose_nothing() {
        let r = reports(
            json!({"records_dropped": 0}),
            json!({"messages": {"missing_states": 0, "gaps": 0}, "unlogged_commands": 0}),
        );
        let l = log_loss(&r, Some(csv(40_000, false)), true, false);
        assert_eq!(l.total, 0);
        assert_eq!(l.json["csv_rows"], 40_000);
    }

    #[test]
    fn states_dropped_by_fault_injection_are_not_a_loss_but_a_torn_row_is() {
        let r = reports(
            json!({"records_dropped": 2, "fault_dropped_states": 5}),
            json!({"messages": {"missing_states": 5, "missing_commands": 1}, "unlogged_commands": 3}),
        );
        let l = log_loss(&r, Some(csv(10, true)), true, false);
        assert_eq!(l.mcap["states"], 0);
        // The larger of the two views of the commands' loss.
        assert_eq!(l.mcap["commands"], 3);
        assert_eq!(l.total, 2 + 1 + 3);
    }

    #[test]
    fn a_recorder_without_a_report_is_an_uncounted_loss() {
        let r = reports(json!({"records_dropped": 0}), Value::Null);
        let l = log_loss(&r, Some(csv(10, false)), true, false);
        assert!(l.recorder_silent);
        assert_eq!(l.total, 1);
        // No flight log at all (--no-record): nothing to count.
        assert_eq!(log_loss(&r, Some(csv(10, false)), false, false).total, 0);
    }

    #[test]
    fn a_torn_last_row_is_cut_and_counted() {
        let dir = std::env::temp_dir().join(format!("qs-summary-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let csv = dir.join("trajectory.csv");
        std::fs::write(&csv, "t,x\n0,1\n0.001,1.5\n0.002,").unwrap();
        assert_eq!(repair_csv(&csv).unwrap(), Some((2, true)));
        assert_eq!(
            std::fs::read_to_string(&csv).unwrap(),
            "t,x\n0,1\n0.001,1.5\n"
        );
        assert_eq!(repair_csv(&csv).unwrap(), Some((2, false)));
        assert_eq!(repair_csv(&dir.join("none.csv")).unwrap(), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
