//! `quadsim sim`: the paper's scenario in one process, no IPC, deterministic.

use anyhow::{Context, Result};
use flightlog::FlightLog;
use shared_types::config::Scenario;
use shared_types::report::recorder::RunInfo;
use shared_types::report::sim::Sim;
use shared_types::trajectory::TrajectoryFormat;
use sim::run_recorded;
use std::fs;
use std::path::PathBuf;

/// Runs a scenario in process (plant, controller and planner in one thread) and writes
/// trajectory.csv (a fleet: trajectory.parquet), flight.mcap and summary.json into the output
/// folder.
#[derive(clap::Args, Debug)]
pub struct Cli {
    /// Scenario file (TOML); the paper's scenario when omitted.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Output folder (created if missing).
    #[arg(long, value_name = "DIR", default_value = "runs/in-process")]
    out: PathBuf,
    /// Overrides run.duration, seconds.
    #[arg(long, value_name = "SECONDS")]
    duration: Option<f64>,
    /// Overrides fleet.vehicles: the number of vehicles N.
    #[arg(long, value_name = "N")]
    vehicles: Option<u32>,
    /// The trajectory file's format: csv (trajectory.csv, the default for one vehicle) or
    /// parquet (trajectory.parquet, the default for a fleet).
    #[arg(long, value_name = "FORMAT", value_parser = TrajectoryFormat::parse)]
    trajectory_format: Option<TrajectoryFormat>,
}

/// `quadsim sim`: exit status 0, or 1 with the error printed.
pub fn main(cli: Cli) -> i32 {
    crate::report_error("sim", run(cli).map(|()| 0))
}

fn run(cli: Cli) -> Result<()> {
    let mut scenario = Scenario::load_or_paper(cli.config.as_deref())?;
    if let Some(d) = cli.duration {
        scenario.run.duration = d;
        scenario.run.validate().context("--duration")?;
    }
    if let Some(n) = cli.vehicles {
        scenario.fleet.vehicles = n;
        scenario.validate().context("--vehicles")?;
    }
    fs::create_dir_all(&cli.out)
        .with_context(|| format!("cannot create output folder {}", cli.out.display()))?;
    let vehicles = scenario.fleet.vehicles;
    let format = cli
        .trajectory_format
        .unwrap_or_else(|| TrajectoryFormat::default_for(vehicles));
    let path = cli.out.join(format.file_name());
    let mut out = flightlog::trajectory::create(format, &path, vehicles)
        .with_context(|| format!("cannot create {}", path.display()))?;
    let mcap_path = cli.out.join("flight.mcap");
    let run_info = serde_json::to_value(RunInfo {
        mode: "in-process".to_string(),
        prefix: String::new(),
        scenario: scenario.clone(),
        contract_version: shared_types::CONTRACT_VERSION,
        segment: 0,
        segment_seconds: 0.0,
        fleet_log_every: 1,
    })?;
    let mut log = if vehicles > 1 {
        FlightLog::create_fleet(&mcap_path, &run_info, vehicles)?
    } else {
        FlightLog::create(&mcap_path, &run_info)?
    };
    let started = std::time::Instant::now();
    let flown = run_recorded(&scenario, out.as_mut(), Some(&mut log))?;
    let metrics = flown.metrics[0];
    let specs = scenario.vehicle_specs()?;
    let fleet = plant::outcomes::fleet_report(
        flown.sim.plant_node(),
        &scenario,
        &specs,
        &flown.metrics,
        &flown.sim.separation(),
        &cli.out,
    )
    .context("writing outcomes.csv")?;
    let vehicle_steps = metrics.rows * u64::from(flown.sim.vehicles());
    out.finish()
        .with_context(|| format!("cannot write {}", path.display()))?;
    log.finish()
        .with_context(|| format!("cannot finish {}", mcap_path.display()))?;
    let elapsed = started.elapsed().as_secs_f64();
    let summary = Sim {
        mode: "in-process".to_string(),
        ticks: metrics.rows,
        wall_time_s: elapsed,
        steps_per_second: metrics.rows as f64 / elapsed,
        vehicles: flown.sim.vehicles(),
        vehicle_steps_per_second: vehicle_steps as f64 / elapsed,
        metrics: metrics.report(),
        fleet,
        estimation: flown.sim.estimation(0),
        fusions: flown.sim.estimator().map(|e| *e.fusions()),
    };
    let summary_path = cli.out.join("summary.json");
    fs::write(
        &summary_path,
        serde_json::to_string_pretty(&summary)? + "\n",
    )
    .with_context(|| format!("cannot write {}", summary_path.display()))?;
    print!("{}", plant::metrics::report(&metrics));
    let mut written = vec![path.display().to_string(), mcap_path.display().to_string()];
    if let Some(e) = &summary.estimation {
        println!("{}", estimation_line(e));
        let csv = cli.out.join("estimation.csv");
        write_estimation_csv(&csv, &flown.estimation)
            .with_context(|| format!("cannot write {}", csv.display()))?;
        let title = cli
            .config
            .as_deref()
            .and_then(|p| p.file_stem())
            .map_or("paper".to_string(), |s| s.to_string_lossy().into_owned());
        let png = figures::estimation::render_estimation(&cli.out, &flown.estimation, &title)
            .context("drawing the estimation-error figure")?;
        written.push(csv.display().to_string());
        written.push(png.display().to_string());
    }
    written.push(summary_path.display().to_string());
    println!("wrote {}", written.join(", "));
    Ok(())
}

/// `estimation.csv`: vehicle 0's estimate against the truth every tick, with the filter's own
/// standard deviations (m and rad).
fn write_estimation_csv(
    path: &std::path::Path,
    rows: &[estimator::ErrorRow],
) -> std::io::Result<()> {
    use std::io::Write;
    let mut w = std::io::BufWriter::new(fs::File::create(path)?);
    writeln!(w, "t,ex,ey,ez,sx,sy,sz,ephi,etheta,epsi,sphi,stheta,spsi")?;
    for r in rows {
        let v: Vec<String> = std::iter::once(r.t)
            .chain(r.position_error)
            .chain(r.position_sigma)
            .chain(r.attitude_error)
            .chain(r.attitude_sigma)
            .map(|x| x.to_string())
            .collect();
        writeln!(w, "{}", v.join(","))?;
    }
    w.flush()
}

/// One line of the estimate against the truth, as `quadsim sim` prints it.
fn estimation_line(e: &shared_types::report::estimator::Estimation) -> String {
    let f = |x: Option<f64>, unit: &str, scale: f64| match x {
        Some(x) => format!("{:.3} {unit}", x * scale),
        None => "-".to_string(),
    };
    format!(
        "estimate (t >= {} s): position RMS {} (max {}), velocity RMS {}, attitude RMS {} (max {})",
        e.from_s,
        f(e.position_rms_m, "cm", 100.0),
        f(e.position_max_m, "cm", 100.0),
        f(e.velocity_rms_mps, "cm/s", 100.0),
        f(e.attitude_rms_deg, "deg", 1.0),
        f(e.attitude_max_deg, "deg", 1.0),
    )
}
