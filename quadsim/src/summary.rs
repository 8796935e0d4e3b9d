//! The run summary: the processes' reports of a run merged into `summary.json`, what the logs
//! lost (CSV rows, MCAP messages per topic), and the one-screen text. Works from the reports
//! that exist: a process that wrote none is named with how it ended. `quadsim summary` is its
//! command line. Every report is read into its type of [`shared_types::report`], and
//! `summary.json` is a [`report::summary::Summary`].

use serde::de::DeserializeOwned;
use serde::Serialize;
use shared_types::report::controller::Controller;
use shared_types::report::estimator::Estimator;
use shared_types::report::planner::Planner;
use shared_types::report::plant::{Axis, Plant, Tracking};
use shared_types::report::recorder::Recorder;
use shared_types::report::summary as out;
use shared_types::report::{self, Latency, Process, Report};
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
    /// Not JSON, or not the report's layout (serde's message says where and what).
    #[error("{path} is not a valid report: {source}")]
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

/// `<name>.json` of the run read into its type `T`, or None when the process wrote no report.
pub fn read_report<T: DeserializeOwned>(
    dir: &Path,
    name: &str,
) -> Result<Option<Report<T>>, SummaryError> {
    let path = dir.join(format!("{name}.json"));
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => return Err(SummaryError::Read { path, source }),
    };
    report::from_json(&text)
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
pub fn check_trajectory(
    dir: &Path,
    plant: Option<&Plant>,
) -> Result<Option<TrajectoryFile>, SummaryError> {
    let written = plant.map(|p| p.rows_written);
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

/// A value as the JSON text of it (`null` for None, a string in quotes), as the one-screen
/// text shows the reports' figures.
fn json<T: Serialize + ?Sized>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_else(|_| "?".to_string())
}

/// A finite number, or 0.
fn or_zero(v: Option<f64>) -> f64 {
    v.filter(|x| x.is_finite()).unwrap_or(0.0)
}

fn us(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.1}")
    } else {
        "-".to_string()
    }
}

fn sci(v: Option<f64>) -> String {
    v.filter(|x| x.is_finite())
        .map_or_else(|| "-".to_string(), |x| format!("{x:.2e}"))
}

/// The reports of a run (None for a process that wrote none).
#[derive(Debug, Clone, Default)]
pub struct Reports {
    pub plant: Option<Report<Plant>>,
    pub controller: Option<Report<Controller>>,
    pub planner: Option<Report<Planner>>,
    pub recorder: Option<Report<Recorder>>,
    pub estimator: Option<Report<Estimator>>,
}

impl Reports {
    /// Reads the reports that exist in `dir`.
    pub fn read(dir: &Path) -> Result<Self, SummaryError> {
        Ok(Self {
            plant: read_report(dir, "plant")?,
            controller: read_report(dir, "controller")?,
            planner: read_report(dir, "planner")?,
            recorder: read_report(dir, "recorder")?,
            estimator: read_report(dir, "estimator")?,
        })
    }

    pub fn plant(&self) -> Option<&Plant> {
        self.plant.as_ref().map(|r| &r.fields)
    }

    pub fn controller(&self) -> Option<&Controller> {
        self.controller.as_ref().map(|r| &r.fields)
    }

    pub fn planner(&self) -> Option<&Planner> {
        self.planner.as_ref().map(|r| &r.fields)
    }

    pub fn recorder(&self) -> Option<&Recorder> {
        self.recorder.as_ref().map(|r| &r.fields)
    }

    pub fn estimator(&self) -> Option<&Estimator> {
        self.estimator.as_ref().map(|r| &r.fields)
    }

    /// Every process's common fields, by name (`plant`, `controller`, `planner`, `recorder`,
    /// `estimator`), with its `outcome` (None: it wrote no report).
    fn processes(&self) -> [(&'static str, Option<(&Process, &str)>); 5] {
        [
            (
                "plant",
                self.plant
                    .as_ref()
                    .map(|r| (&r.process, &*r.fields.outcome)),
            ),
            (
                "controller",
                self.controller
                    .as_ref()
                    .map(|r| (&r.process, &*r.fields.outcome)),
            ),
            (
                "planner",
                self.planner
                    .as_ref()
                    .map(|r| (&r.process, &*r.fields.outcome)),
            ),
            (
                "recorder",
                self.recorder
                    .as_ref()
                    .map(|r| (&r.process, &*r.fields.outcome)),
            ),
            (
                "estimator",
                self.estimator
                    .as_ref()
                    .map(|r| (&r.process, &*r.fields.outcome)),
            ),
        ]
    }

    /// One figure of each process's common fields.
    fn per_process<T>(&self, figure: impl Fn(&Process) -> Option<T>) -> out::PerProcess<T> {
        let [p, c, l, r, e] = self
            .processes()
            .map(|(_, r)| r.and_then(|(p, _)| figure(p)));
        out::PerProcess {
            plant: p,
            controller: c,
            planner: l,
            recorder: r,
            estimator: e,
        }
    }
}

/// What the logs lost, and the total (0: the logs are whole).
#[derive(Debug, Clone, PartialEq)]
pub struct LogLoss {
    /// `summary.json`'s `log_loss`.
    pub summary: out::LogLoss,
    pub total: u64,
    /// Trajectory rows lost: dropped by the plant, and missing from the file.
    pub csv_dropped: u64,
    pub torn: u64,
    pub mcap: out::McapMissing,
    /// The estimation topics' samples missing from flight.mcap (in `total`; `summary.json`'s
    /// `mcap_missing` has no field for them: the recorder's report has them by topic).
    pub estimation: EstimationMissing,
    /// A recorder that wrote no report left a log whose loss nobody counted.
    pub recorder_silent: bool,
}

/// Samples of the estimation topics missing from flight.mcap (gaps in their sequence numbers,
/// the recorder's `missing_sensors`, `missing_estimates`, `missing_estimate_statuses`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EstimationMissing {
    pub sensors: u64,
    pub estimates: u64,
    pub statuses: u64,
}

impl EstimationMissing {
    pub fn total(&self) -> u64 {
        self.sensors + self.estimates + self.statuses
    }
}

/// What the logs lost. CSV: rows the plant dropped (real time, a full ring), and a torn last
/// row. MCAP: samples missing per topic (gaps in the sequence numbers), less the states the
/// plant did not publish on purpose (fault injection); the estimation topics' samples
/// (sensors, estimates, estimator statuses). `trajectory`: from
/// [`check_trajectory`]; `flight_log_exists`: the run has a `flight.mcap`.
pub fn log_loss(
    r: &Reports,
    trajectory: Option<TrajectoryFile>,
    flight_log_exists: bool,
    allowed: bool,
) -> LogLoss {
    let (plant, recorder) = (r.plant(), r.recorder());
    let csv_dropped = plant.map_or(0, |p| p.records_dropped);
    let torn = u64::from(trajectory.is_some_and(|c| c.torn));
    let file_missing = trajectory.map_or(0, |c| c.missing);
    let m = recorder.map(|r| r.messages).unwrap_or_default();
    let fault_states = plant.map_or(0, |p| p.fault_dropped_states);
    let mcap = out::McapMissing {
        states: m.missing_states.saturating_sub(fault_states),
        // Two views of one loss: gaps in the commands' numbers, and on-time cycles whose
        // command is not in the log (which also sees a restarted controller's lost command).
        commands: m
            .missing_commands
            .max(recorder.map_or(0, |r| r.unlogged_commands)),
        references: m.missing_references,
        cycles: m.missing_cycles,
    };
    let estimation = EstimationMissing {
        sensors: m.missing_sensors,
        estimates: m.missing_estimates,
        statuses: m.missing_estimate_statuses,
    };
    let recorder_silent = recorder.is_none() && flight_log_exists;
    let total = csv_dropped
        + torn
        + file_missing
        + mcap.total()
        + estimation.total()
        + u64::from(recorder_silent);
    let summary = out::LogLoss {
        total,
        trajectory_file: trajectory.map(|c| c.name.to_string()),
        csv_rows_dropped: csv_dropped,
        csv_torn_rows_removed: torn,
        csv_rows: trajectory.map(|c| c.rows),
        trajectory_rows_missing: file_missing,
        mcap_missing: mcap,
        mcap_gaps: recorder.map(|r| r.messages.gaps),
        mcap_uncounted: recorder_silent,
        allowed,
    };
    LogLoss {
        summary,
        total,
        csv_dropped: csv_dropped + file_missing,
        torn,
        mcap,
        estimation,
        recorder_silent,
    }
}

/// A run's summary: `summary.json`'s value, the one-screen text, and the exit status.
pub struct Summary {
    pub summary: out::Summary,
    pub text: String,
    pub exit_code: i32,
}

impl Summary {
    /// `summary.json`'s text: the keys of every object in order, as the reports'.
    pub fn json_text(&self) -> serde_json::Result<String> {
        let value = serde_json::to_value(&self.summary)?;
        Ok(serde_json::to_string_pretty(&value)? + "\n")
    }
}

/// `summary.json` of the run in `dir` from its `reports`, and `log_loss`; `ended`: how each
/// process ended (from the launcher).
pub fn summary_of(
    dir: &Path,
    r: &Reports,
    ended: &BTreeMap<String, String>,
    log_loss: out::LogLoss,
) -> out::Summary {
    let (plant, controller, planner, recorder) =
        (r.plant(), r.controller(), r.planner(), r.recorder());
    let processes = r
        .processes()
        .into_iter()
        .filter(|(n, r)| r.is_some() || ended.contains_key(*n))
        .map(|(n, r)| {
            let end = out::ProcessEnd {
                report: r.is_some(),
                outcome: r.map(|(_, o)| o.to_string()),
                ended: ended.get(n).cloned(),
            };
            (n.to_string(), end)
        })
        .collect();
    let d = plant.map(|p| p.deadlines);
    let dl = |f: fn(&report::plant::Deadlines) -> u64| d.as_ref().map(f);
    out::Summary {
        schema_version: report::SCHEMA_VERSION,
        run: dir.display().to_string(),
        mode: plant.map(|p| p.mode.clone()),
        processes,
        log_loss,
        live: recorder.and_then(|r| r.live.clone()),
        outcome: out::Outcomes {
            plant: plant.map(|p| p.outcome.clone()),
            controller: controller.map(|c| c.outcome.clone()),
            planner: planner.map(|p| p.outcome.clone()),
            estimator: r.estimator().map(|e| e.outcome.clone()),
        },
        cycles: plant.map(|p| p.ticks),
        wall_time_s: plant.map(|p| p.wall_time_s),
        steps_per_second: plant.map(|p| p.steps_per_second),
        misses: out::Misses {
            total: plant.map(|p| p.misses),
            host_stall: dl(|d| d.host_stalls),
            controller_late_wake: dl(|d| d.controller_late_wakes),
            controller_descheduled: dl(|d| d.controller_descheduled),
            link: dl(|d| d.link_misses),
            loop_: dl(|d| d.loop_misses),
            estimator_late_wake: dl(|d| d.estimator_late_wakes),
            estimator_descheduled: dl(|d| d.estimator_descheduled),
            estimator_loop: dl(|d| d.estimator_loop_misses),
            unanswered: dl(|d| d.unanswered),
            controller_absent: dl(|d| d.controller_absent),
            late_commands: dl(|d| d.late_commands),
            rejected_commands: dl(|d| d.rejected_commands),
        },
        steal_ms: plant.and_then(|p| p.steal_ms.clone()),
        fleet_log: out::FleetLog {
            every: recorder.map(|r| r.fleet_log_every),
            // Not in the recorder's report when zero.
            decimated: recorder.map(|r| r.messages.decimated).filter(|&n| n > 0),
        },
        late_policy: plant.map(|p| p.late_policy.clone()),
        slips: plant.map(|p| p.slips),
        slipped_ms: plant.map(|p| p.slipped_ms),
        state_gaps: controller.map(|c| c.counts.state_gaps),
        states_skipped: controller.map(|c| c.counts.states_skipped),
        commands_sent: controller.map(|c| c.counts.commands_sent),
        references_published: planner.map(|p| p.published),
        held_references: controller.map(|c| c.counts.held_references),
        health: out::Health {
            flagged_commands: controller.and_then(|c| c.counts.health_flagged_commands),
            by_subsystem: controller.and_then(|c| c.counts.health_flags),
            first_flag_tick: controller.and_then(|c| c.counts.first_health_flag_tick),
        },
        histograms_us: out::Hops {
            plant_wake_jitter: plant.map(|p| p.histograms.plant_wake_jitter),
            state_to_controller_wake: controller.map(|c| c.histograms.controller_wake),
            controller_compute: controller.map(|c| c.histograms.controller_compute),
            sensors_to_estimator_wake: r.estimator().map(|e| e.histograms.estimator_wake),
            estimator_compute: r.estimator().map(|e| e.histograms.estimator_compute),
            round_trip: plant.map(|p| p.histograms.round_trip),
            deadline_slack: plant.map(|p| p.histograms.deadline_slack),
            plant_compute: plant.map(|p| p.histograms.plant_compute),
        },
        vehicles: plant.map(|p| p.vehicles),
        fleet: plant.and_then(|p| p.fleet.clone()),
        cpu_s: r.per_process(Process::cpu_s),
        allocations: out::Allocations {
            plant_steady: plant.and_then(|p| p.steady.steady_allocations),
            plant_cycles: plant.and_then(|p| p.steady.steady_cycles),
            controller_steady: controller.and_then(|c| c.steady.steady_allocations),
            controller_cycles: controller.and_then(|c| c.steady.steady_cycles),
            estimator_steady: r.estimator().and_then(|e| e.steady.steady_allocations),
            estimator_cycles: r.estimator().and_then(|e| e.steady.steady_cycles),
        },
        page_faults: out::Faults {
            memory_lock: plant.map(|p| p.memory_lock.clone()),
            plant_steady: plant.and_then(|p| p.steady.steady_page_faults),
            controller_steady: controller.and_then(|c| c.steady.steady_page_faults),
        },
        rss_bytes: r.per_process(|p| p.rss_bytes),
        peak_rss_bytes: r.per_process(|p| p.peak_rss_bytes),
        tracking: plant.map(|p| p.metrics),
        estimator: r.estimator().map(|e| out::EstimatorRun {
            controller_input: controller.and_then(|c| c.input.clone()),
            counts: e.counts,
            fusions: e.fusions,
            health: e.health,
            vehicles_with_a_source_lost: e.vehicles_with_a_source_lost,
        }),
    }
}

/// Summarizes the run in `dir`. `ended`: how each process ended (from the launch script);
/// `allow_log_loss`: a loss is shown but exits 0.
pub fn summarize(
    dir: &Path,
    ended: &BTreeMap<String, String>,
    allow_log_loss: bool,
) -> Result<Summary, SummaryError> {
    let r = Reports::read(dir)?;
    let trajectory = check_trajectory(dir, r.plant())?;
    let loss = log_loss(
        &r,
        trajectory,
        dir.join("flight.mcap").exists(),
        allow_log_loss,
    );
    let summary = summary_of(dir, &r, ended, loss.summary.clone());
    let text = text(dir, &r, &summary, &loss, trajectory, ended, allow_log_loss);
    Ok(Summary {
        summary,
        text,
        exit_code: if loss.total > 0 && !allow_log_loss {
            LOG_LOSS_EXIT
        } else {
            0
        },
    })
}

/// The one-screen text of the run in `dir`.
fn text(
    dir: &Path,
    r: &Reports,
    summary: &out::Summary,
    loss: &LogLoss,
    trajectory: Option<TrajectoryFile>,
    ended: &BTreeMap<String, String>,
    allow_log_loss: bool,
) -> String {
    let (plant, recorder) = (r.plant(), r.recorder());
    let no_report: Vec<String> = summary
        .processes
        .iter()
        .filter(|(_, v)| !v.report)
        .map(|(n, v)| format!("{n} ({})", v.ended.as_deref().unwrap_or("unknown")))
        .collect();
    let trajectory_name = trajectory.map_or("trajectory.csv", |t| t.name);
    let m = &summary.misses;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "quadsim run {}  ({})",
        dir.display(),
        plant.map_or("?", |p| p.mode.as_str())
    );
    let _ = writeln!(
        out,
        "  {} cycles in {:.2} s wall ({:.0} steps/s); outcome: plant {}, controller {}, planner {}{}",
        json(&summary.cycles),
        or_zero(summary.wall_time_s),
        or_zero(summary.steps_per_second),
        json(&summary.outcome.plant),
        json(&summary.outcome.controller),
        json(&summary.outcome.planner),
        match &summary.outcome.estimator {
            Some(o) => format!(", estimator {}", json(o)),
            None => String::new(),
        }
    );
    let _ = writeln!(
        out,
        "  misses {} (host stall {}, controller woke late {}, controller descheduled {}, link {}, loop {}{}, unanswered {}, controller absent {}); late commands {}; state gaps {}; states skipped {}",
        json(&m.total),
        json(&m.host_stall),
        json(&m.controller_late_wake),
        json(&m.controller_descheduled),
        json(&m.link),
        json(&m.loop_),
        match &summary.estimator {
            Some(_) => format!(
                ", estimator woke late {}, estimator descheduled {}, estimator loop {}",
                json(&m.estimator_late_wake),
                json(&m.estimator_descheduled),
                json(&m.estimator_loop)
            ),
            None => String::new(),
        },
        json(&m.unanswered),
        json(&m.controller_absent),
        json(&m.late_commands),
        json(&summary.state_gaps),
        json(&summary.states_skipped)
    );
    if let Some(n) = summary.health.flagged_commands {
        let by = |i: usize| json(&summary.health.by_subsystem.map(|b| b[i]));
        let _ = writeln!(
            out,
            "  Lyapunov health: {n} flagged commands (z {}, x {}, y {}, psi {}){}",
            by(0),
            by(1),
            by(2),
            by(3),
            match summary.health.first_flag_tick {
                Some(k) => format!(", the first at tick {k}"),
                None => String::new(),
            }
        );
    }
    if let Some(e) = &summary.estimator {
        let f = &e.fusions;
        let h = &e.health;
        let state = |s: report::estimator::SourceState| {
            serde_json::to_value(s)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_default()
        };
        let _ = writeln!(
            out,
            "  estimator ({} input): {} estimates, {} sensor gaps; fused/gated fixes {}/{}, barometer {}/{}, magnetometer {}/{}; IMU samples clipped {}, stuck {}; vehicle 0's sources at the end: IMU {}, barometer {}, magnetometer {}, fix {}{}",
            e.controller_input.as_deref().unwrap_or("?"),
            e.counts.estimates_published,
            e.counts.sensor_gaps,
            f.position.fused,
            f.position.gated,
            f.altitude.fused,
            f.altitude.gated,
            f.magnetometer.fused,
            f.magnetometer.gated,
            f.imu_saturated,
            h.imu_stuck_samples,
            state(h.imu.state),
            state(h.barometer.state),
            state(h.magnetometer.state),
            state(h.fix.state),
            match e.vehicles_with_a_source_lost {
                0 => String::new(),
                n => format!("; {n} vehicles with a source lost"),
            }
        );
    }
    if let Some(p) = plant.filter(|p| p.mode == "real-time") {
        let _ = writeln!(
            out,
            "  host stalls of the plant: {} slips, {:.1} ms in all (late policy: {})",
            p.slips,
            or_zero(Some(p.slipped_ms)),
            p.late_policy
        );
    }
    if !no_report.is_empty() {
        let _ = writeln!(out, "  NO REPORT from: {}", no_report.join(", "));
    }
    let logged = if plant.is_some_and(|p| !p.trajectory) {
        "the plant's metrics (no trajectory file)"
    } else {
        trajectory_name
    };
    if loss.total == 0 {
        let _ = writeln!(
            out,
            "  logs: complete ({logged} and flight.mcap lost nothing)"
        );
    } else {
        let _ = writeln!(
            out,
            "  LOG LOSS: {logged} {} rows dropped{}; flight.mcap missing states {}, commands {}, references {}, cycle reports {}{}{}",
            loss.csv_dropped,
            if loss.torn > 0 { ", 1 torn row removed" } else { "" },
            loss.mcap.states,
            loss.mcap.commands,
            loss.mcap.references,
            loss.mcap.cycles,
            match loss.estimation {
                e if e.total() > 0 => format!(
                    ", sensor samples {}, estimates {}, estimator statuses {}",
                    e.sensors, e.estimates, e.statuses
                ),
                _ => String::new(),
            },
            if allow_log_loss { " (allowed)" } else { " (exit status 3; --allow-log-loss accepts it)" }
        );
        if loss.recorder_silent {
            let _ = writeln!(
                out,
                "  LOG LOSS: the recorder wrote no report ({}): flight.mcap is unfinished and its loss uncounted (quadsim log check reads what it holds)",
                ended.get("recorder").map_or("ended unknown", String::as_str)
            );
        }
    }
    if let Some(rec) = recorder.filter(|r| r.fleet_log_every > 1) {
        let _ = writeln!(
            out,
            "  fleet log: one tick in {} in flight.mcap ({} fleet samples decimated by design, not lost; --log-every 1 keeps every tick)",
            rec.fleet_log_every,
            rec.messages.decimated
        );
    }
    // The live view is not a log: what it dropped for its clients is shown, the logs are whole.
    if let Some(live) = recorder.and_then(|r| r.live.as_ref()) {
        let _ = writeln!(
            out,
            "  live view {}: {} connections, {} messages dropped for the live view (per-tick topics every {} ticks; the logs are not affected)",
            live.address, live.connections, live.dropped, live.every,
        );
    }
    let _ = writeln!(
        out,
        "  {:<34} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9} {:>8}",
        "hop (us)", "p50", "p90", "p99", "p99.9", "p99.99", "max", "count"
    );
    let h = &summary.histograms_us;
    for (name, h) in [
        ("plant wake jitter", h.plant_wake_jitter),
        (
            "sensors publish -> estimator wake",
            h.sensors_to_estimator_wake,
        ),
        ("estimator compute + publish", h.estimator_compute),
        (
            if summary.estimator.is_some() {
                "input publish -> controller wake"
            } else {
                "state publish -> controller wake"
            },
            h.state_to_controller_wake,
        ),
        ("controller compute + publish", h.controller_compute),
        ("round trip (state -> command)", h.round_trip),
        ("deadline slack", h.deadline_slack),
        ("plant compute (settle -> states)", h.plant_compute),
    ] {
        let Some(h): Option<Latency> = h else {
            continue;
        };
        let _ = writeln!(
            out,
            "  {:<34} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9} {:>8}",
            name,
            us(h.p50_us),
            us(h.p90_us),
            us(h.p99_us),
            us(h.p99_9_us),
            us(h.p99_99_us),
            us(h.max_us),
            h.count
        );
    }
    let m: Option<&Tracking> = plant.map(|p| &p.metrics);
    let axis = |a: fn(&Tracking) -> &Axis| m.map(a);
    let settle = |c: Option<&Axis>| {
        c.and_then(|c| c.settle_time)
            .map_or_else(|| "never".to_string(), |t| format!("{t:.3} s"))
    };
    let rms = |c: Option<&Axis>| sci(c.and_then(|c| c.rms_steady));
    let (x, y, z) = (axis(|m| &m.x), axis(|m| &m.y), axis(|m| &m.z));
    let _ = writeln!(
        out,
        "  tracking: settle (5 cm) x {}, y {}, z {}; RMS after {} s: x {} y {} z {} m",
        settle(x),
        settle(y),
        settle(z),
        json(&m.map(|m| m.steady_from)),
        rms(x),
        rms(y),
        rms(z)
    );
    let _ = writeln!(
        out,
        "  files: {}*.hgrm, summary.json in {}",
        trajectory.map_or(String::new(), |t| format!("{}, ", t.name)),
        dir.display()
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::report::recorder::Messages;

    fn csv(rows: u64, torn: bool) -> TrajectoryFile {
        TrajectoryFile {
            name: "trajectory.csv",
            rows,
            torn,
            missing: 0,
        }
    }

    fn report<T>(fields: T) -> Option<Report<T>> {
        Some(Report {
            process: Process::default(),
            fields,
        })
    }

    fn plant(records_dropped: u64, fault_dropped_states: u64) -> Plant {
        Plant {
            records_dropped,
            fault_dropped_states,
            ..Plant::default()
        }
    }

    fn recorder(messages: Messages, unlogged_commands: u64) -> Recorder {
        Recorder {
            messages,
            unlogged_commands,
            ..Recorder::default()
        }
    }

    fn reports(plant: Plant, recorder: Option<Recorder>) -> Reports {
        Reports {
            plant: report(plant),
            recorder: recorder.and_then(report),
            ..Reports::default()
        }
    }

    #[test]
    fn a_parquet_file_without_its_footer_loses_every_row_the_plant_wrote() {
        let dir = std::env::temp_dir().join(format!("qs-summary-pq-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("trajectory.parquet");
        let plant = Plant {
            rows_written: 3,
            ..Plant::default()
        };
        let mut file = flightlog::trajectory::ParquetTrajectory::create(&path).unwrap();
        for v in 0..3 {
            file.push(v, &shared_types::trajectory::Row::default())
                .unwrap();
        }
        file.finish().unwrap();
        let whole = check_trajectory(&dir, Some(&plant)).unwrap().unwrap();
        assert_eq!((whole.rows, whole.missing), (3, 0));
        // Cut off the footer, as a killed plant leaves it.
        let len = std::fs::metadata(&path).unwrap().len();
        std::fs::OpenOptions::new()
            .write(true)
            .open(&path)
            .unwrap()
            .set_len(len - 8)
            .unwrap();
        let cut = check_trajectory(&dir, Some(&plant)).unwrap().unwrap();
        assert_eq!((cut.rows, cut.missing), (0, 3));
        let l = log_loss(&reports(plant, None), Some(cut), false, false);
        assert_eq!(l.total, 3);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn whole_logs_lose_nothing() {
        let r = reports(plant(0, 0), Some(recorder(Messages::default(), 0)));
        let l = log_loss(&r, Some(csv(40_000, false)), true, false);
        assert_eq!(l.total, 0);
        assert_eq!(l.summary.csv_rows, Some(40_000));
    }

    #[test]
    fn states_dropped_by_fault_injection_are_not_a_loss_but_a_torn_row_is() {
        let messages = Messages {
            missing_states: 5,
            missing_commands: 1,
            ..Messages::default()
        };
        let r = reports(plant(2, 5), Some(recorder(messages, 3)));
        let l = log_loss(&r, Some(csv(10, true)), true, false);
        assert_eq!(l.mcap.states, 0);
        // The larger of the two views of the commands' loss.
        assert_eq!(l.mcap.commands, 3);
        assert_eq!(l.total, 2 + 1 + 3);
    }

    #[test]
    fn the_estimation_topics_losses_are_a_log_loss() {
        let messages = Messages {
            sensors: 100,
            estimates: 98,
            estimate_statuses: 97,
            missing_sensors: 1,
            missing_estimates: 3,
            missing_estimate_statuses: 4,
            ..Messages::default()
        };
        let r = reports(plant(0, 0), Some(recorder(messages, 0)));
        let l = log_loss(&r, Some(csv(10, false)), true, false);
        assert_eq!(
            l.estimation,
            EstimationMissing {
                sensors: 1,
                estimates: 3,
                statuses: 4
            }
        );
        assert_eq!(l.total, 8);
        assert_eq!(l.summary.total, 8);
        assert_eq!(l.mcap.total(), 0);
    }

    #[test]
    fn a_recorder_without_a_report_is_an_uncounted_loss() {
        let r = reports(plant(0, 0), None);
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

    /// A run folder holding the reports of the tests above, written as the processes write
    /// them.
    fn run_folder(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("qs-summary-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let write = |role: &str, fields: serde_json::Value| {
            let mut v = fields;
            let common = serde_json::to_value(Process {
                process: role.to_string(),
                rss_bytes: Some(1 << 20),
                peak_rss_bytes: Some(2 << 20),
                cpu_user_s: Some(0.5),
                cpu_system_s: Some(0.25),
            })
            .unwrap();
            v.as_object_mut()
                .unwrap()
                .extend(common.as_object().unwrap().clone());
            let text = serde_json::to_string_pretty(&v).unwrap();
            std::fs::write(dir.join(format!("{role}.json")), text).unwrap();
        };
        let plant = Plant {
            outcome: "completed".into(),
            mode: "real-time".into(),
            ticks: 40_000,
            late_policy: "slip".into(),
            trajectory: true,
            ..plant(0, 0)
        };
        write("plant", serde_json::to_value(plant).unwrap());
        let mut controller = Controller {
            outcome: "end of run".into(),
            ..Controller::default()
        };
        controller.counts.health_flagged_commands = Some(2);
        controller.counts.health_flags = Some([2, 0, 0, 0]);
        write("controller", serde_json::to_value(controller).unwrap());
        write(
            "recorder",
            serde_json::to_value(recorder(Messages::default(), 0)).unwrap(),
        );
        dir
    }

    #[test]
    fn the_summary_reads_the_reports_into_their_types() {
        let dir = run_folder("typed");
        let ended = BTreeMap::from([("planner".to_string(), "exit status 1".to_string())]);
        let s = summarize(&dir, &ended, false).unwrap();
        assert_eq!(s.summary.schema_version, 1);
        assert_eq!(s.summary.cycles, Some(40_000));
        assert_eq!(s.summary.cpu_s.plant, Some(0.75));
        assert_eq!(s.summary.cpu_s.planner, None);
        assert_eq!(s.summary.health.by_subsystem, Some([2, 0, 0, 0]));
        assert!(!s.summary.processes["planner"].report);
        assert_eq!(s.exit_code, 0);
        let text = &s.text;
        assert!(
            text.contains("outcome: plant \"completed\", controller \"end of run\", planner null"),
            "{text}"
        );
        assert!(
            text.contains("Lyapunov health: 2 flagged commands (z 2, x 0, y 0, psi 0)"),
            "{text}"
        );
        assert!(
            text.contains("host stalls of the plant: 0 slips, 0.0 ms in all (late policy: slip)"),
            "{text}"
        );
        assert!(
            text.contains("NO REPORT from: planner (exit status 1)"),
            "{text}"
        );
        assert!(
            text.contains("logs: complete (trajectory.csv and flight.mcap lost nothing)"),
            "{text}"
        );
        assert!(text.contains("RMS after 0.0 s"), "{text}");
        let json: serde_json::Value = serde_json::from_str(&s.json_text().unwrap()).unwrap();
        assert_eq!(json["schema_version"], 1);
        assert_eq!(json["misses"]["loop"], 0);
        assert_eq!(json["fleet_log"]["decimated"], serde_json::Value::Null);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_report_of_another_layout_is_an_error_naming_its_file() {
        let dir = run_folder("bad");
        let planner = r#"{"process": "planner", "rss_bytes": null, "peak_rss_bytes": null,
            "outcome": 3, "published": 1, "next_tick": 1, "requests": 1, "f_ref": 0.1,
            "min_clearance_m": 1.0}"#;
        std::fs::write(dir.join("planner.json"), planner).unwrap();
        let e = summarize(&dir, &BTreeMap::new(), false).err().unwrap();
        let text = e.to_string();
        assert!(
            text.contains("planner.json is not a valid report: "),
            "{text}"
        );
        assert!(text.contains("invalid type"), "{text}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_python_controllers_report_reads_without_the_rust_only_fields() {
        // python/quadsim/controller.py: no heap, no health monitor, fields of its own.
        let text = r#"{"states_received": 10, "state_gaps": 0, "states_skipped": 0,
            "states_rejected": 0, "vehicle_states_rejected": 0, "commands_computed": 10,
            "commands_sent": 10, "fault_dropped_commands": 0, "fault_poisoned_commands": 0,
            "held_references": 0, "rejected_references": 0, "saturated_commands": 0,
            "outcome": "end of run", "failure": null, "runtime": "python", "python": "3.11.2",
            "steady_allocations": null, "steady_loans": null, "steady_cycles": null,
            "steady_page_faults": null, "memory_lock": "Off", "threads": 1,
            "rss_steady_start_bytes": null, "warnings": [],
            "histograms": {"controller_wake": {"count": 1, "p50_us": 1.0, "p90_us": 1.0,
                "p99_us": 1.0, "p99_9_us": 1.0, "p99_99_us": 1.0, "max_us": 1.0,
                "mean_us": 1.0, "clamped": 0},
              "controller_compute": {"count": 1, "p50_us": 1.0, "p90_us": 1.0, "p99_us": 1.0,
                "p99_9_us": 1.0, "p99_99_us": 1.0, "max_us": 1.0, "mean_us": 1.0, "clamped": 0},
              "controller_compute_cpu": {}},
            "process": "controller", "rss_bytes": null, "peak_rss_bytes": 1024,
            "cpu_user_s": 0.1, "cpu_system_s": 0.2}"#;
        let r: Report<Controller> = report::from_json(text).unwrap();
        assert_eq!(r.fields.counts.commands_sent, 10);
        assert_eq!(r.fields.counts.health_flagged_commands, None);
        assert_eq!(r.fields.heap, None);
        assert_eq!(r.process.rss_bytes, None);
    }

    /// The schema's text as committed.
    fn schema_text() -> String {
        serde_json::to_string_pretty(&out::Summary::schema()).unwrap() + "\n"
    }

    /// `flightlog/schemas/quadsim/Summary.json` is the schema of [`out::Summary`]; run with
    /// QUADSIM_BLESS=1 to write it anew after a change of the types.
    #[test]
    fn the_committed_schema_is_the_summarys() {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../flightlog/schemas/quadsim/Summary.json");
        let generated = schema_text();
        if std::env::var_os("QUADSIM_BLESS").is_some() {
            std::fs::write(&path, &generated).unwrap();
        }
        let committed = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            committed == generated,
            "{} differs from the schema of the Summary type: run this test with QUADSIM_BLESS=1",
            path.display()
        );
    }

    #[test]
    fn a_summary_has_every_key_its_schema_requires() {
        let dir = run_folder("schema");
        let s = summarize(&dir, &BTreeMap::new(), false).unwrap();
        let json: serde_json::Value = serde_json::from_str(&s.json_text().unwrap()).unwrap();
        let schema: serde_json::Value = serde_json::from_str(&schema_text()).unwrap();
        let required = schema["required"].as_array().unwrap();
        assert!(required.len() > 20);
        for key in required {
            assert!(json.get(key.as_str().unwrap()).is_some(), "{key}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The reports of a 16-vehicle lockstep run (testdata/fleet16, as the processes wrote
    /// them before their types existed) read into their types and written back byte for byte.
    #[test]
    fn the_types_write_the_reports_key_for_key() {
        fn same<T: Serialize + DeserializeOwned>(name: &str) {
            let path = Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("testdata/fleet16")
                .join(name);
            let text = std::fs::read_to_string(&path).unwrap();
            let typed: Report<T> = report::from_json(&text).unwrap();
            let value = serde_json::to_value(&typed).unwrap();
            assert_eq!(
                serde_json::to_string_pretty(&value).unwrap(),
                text.trim_end(),
                "{name}"
            );
        }
        same::<Plant>("plant.json");
        same::<Controller>("controller.json");
        same::<Planner>("planner.json");
        same::<Recorder>("recorder.json");
    }

    /// The summary of those reports is the one written before the types existed, but for
    /// `schema_version`, and for what the folder lacks (the launcher's word, the trajectory).
    #[test]
    fn the_summary_of_a_run_is_what_it_was() {
        let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("testdata/fleet16");
        let dir = std::env::temp_dir().join(format!("qs-summary-fleet16-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for name in ["plant", "controller", "planner", "recorder"] {
            let name = format!("{name}.json");
            std::fs::copy(data.join(&name), dir.join(&name)).unwrap();
        }
        std::fs::write(dir.join("flight.mcap"), "").unwrap();
        let s = summarize(&dir, &BTreeMap::new(), false).unwrap();
        let mut new: serde_json::Value = serde_json::from_str(&s.json_text().unwrap()).unwrap();
        let text = std::fs::read_to_string(data.join("summary.json")).unwrap();
        let mut old: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(new["schema_version"], 1);
        for v in [&mut old, &mut new] {
            let o = v.as_object_mut().unwrap();
            for key in ["schema_version", "run", "processes"] {
                o.remove(key);
            }
            let loss = o["log_loss"].as_object_mut().unwrap();
            for key in ["csv_rows", "trajectory_file"] {
                loss.remove(key);
            }
        }
        assert_eq!(old, new);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
