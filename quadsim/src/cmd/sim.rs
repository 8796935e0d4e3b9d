//! `quadsim sim`: the paper's scenario in one process, no IPC, deterministic.

use anyhow::{Context, Result};
use flightlog::{Contents, FlightLog};
use shared_types::config::{FaultsConfig, Scenario};
use shared_types::report::recorder::RunInfo;
use shared_types::report::sim::Sim;
use shared_types::trajectory::{TrajectoryFormat, TrajectorySink};
use shared_types::{CycleReport, SensorSample, CONTRACT_VERSION, NO_DURATION, OUTCOME_ON_TIME};
use sim::{run_recorded, ClosedLoop, Flown, SimError};
use std::fs;
use std::io::{Seek, Write};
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
    let contents = Contents::of(&scenario);
    // The MCAP writer (its indexes and zstd) on a thread of its own: the loop only encodes.
    let mut log =
        FlightLog::create_with(&mcap_path, &run_info, contents, None)?.in_background(|| {})?;
    let started = std::time::Instant::now();
    let flown = if contents.sensors || contents.estimator {
        run_with_estimation(&scenario, out.as_mut(), &mut log)?
    } else {
        run_recorded(&scenario, out.as_mut(), Some(&mut log))?
    };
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

/// [`sim::run_recorded`] with the estimation topics in the log (`[sensors]`, `[estimator]`):
/// vehicle 0's sensor sample, estimate and estimator status of every tick, as the recorder
/// logs them from the processes of a lockstep run (`/quadsim/sensors`, `/quadsim/estimate`,
/// `/quadsim/estimate/status`, ticks 0..ticks-1 as `/quadsim/state`); every other message
/// as `run_recorded` writes it.
fn run_with_estimation<L: Write + Seek>(
    scenario: &Scenario,
    trajectory: &mut dyn TrajectorySink,
    log: &mut FlightLog<L>,
) -> Result<Flown> {
    let mut sim = ClosedLoop::new(scenario)?;
    log.write_scene(sim.planner(), scenario.run.duration)?;
    // The sensor sample of tick k is taken inside the tick, and the plant has prepared tick
    // k + 1's by the time the tick is observed: each observation keeps the next tick's sample,
    // and tick 0's comes from a plant of the same scenario prepared once (the readings are a
    // function of the scenario and the states so far).
    let mut next_sample = if scenario.sensors.enabled {
        first_sensor_sample(scenario)?
    } else {
        None
    };
    let mut failure: Option<anyhow::Error> = None;
    let mut estimation = Vec::new();
    let metrics = sim.run_fleet(|sim| {
        if failure.is_some() {
            return;
        }
        if let Some(row) = sim.estimation_row(0) {
            estimation.push(row);
        }
        let mut tick = || -> Result<()> {
            for (i, row) in sim.rows().iter().enumerate() {
                trajectory.row(i as u32, row)?;
            }
            log_tick(log, sim)?;
            let truth = &sim.states()[0];
            log.keep_truth(truth);
            if let Some(sample) = next_sample.take() {
                if sample.header.seq == truth.header.seq {
                    log.write_sensors(&sample)?;
                }
            }
            if scenario.sensors.enabled {
                let plant = sim.plant_node();
                next_sample = plant
                    .readings()
                    .first()
                    .zip(plant.states().first())
                    .map(|(r, s)| r.to_sample(s.header, s.rotor_speeds));
            }
            if let Some(e) = sim.estimator() {
                log.write_estimate(&e.estimates()[0])?;
                log.write_estimate_status(&e.status(0))?;
            }
            Ok(())
        };
        if let Err(e) = tick() {
            failure = Some(e);
        }
    })?;
    match failure {
        Some(e) => Err(e),
        None => Ok(Flown {
            metrics,
            sim,
            estimation,
        }),
    }
}

/// Vehicle 0's sensor sample of tick 0: a plant of `scenario` (without fault injection, as
/// the in-process loop's) prepares its first states.
fn first_sensor_sample(scenario: &Scenario) -> Result<Option<SensorSample>> {
    let scenario = Scenario {
        faults: FaultsConfig::default(),
        ..scenario.clone()
    };
    let settings = plant::node::Settings {
        lockstep: true,
        ..Default::default()
    };
    let mut plant = plant::node::PlantNode::new(&scenario, settings).map_err(SimError::from)?;
    plant.start(0);
    plant.prepare_states(CONTRACT_VERSION);
    Ok(plant.sensor_samples(0).first().copied())
}

/// One tick of the loop into the log as [`sim::run_recorded`] writes it: for one vehicle its
/// state, reference, command and cycle as JSON; for a fleet the shared reference and one
/// message per topic with every vehicle.
fn log_tick<L: Write + Seek>(log: &mut FlightLog<L>, sim: &ClosedLoop) -> Result<()> {
    if sim.vehicles() > 1 {
        let states = sim.states();
        let k = states[0].header.seq;
        log.write_fleet_states(states)?;
        if k.is_multiple_of(flightlog::FLEET_SCENE_EVERY) {
            log.write_fleet_scene(states)?;
        }
        log.write_reference(sim.planner_reference())?;
        log.write_fleet_commands(sim.commands(), Some(true))?;
        log.write_fleet_cycles(sim.cycles())?;
        return Ok(());
    }
    let v = sim.step_of(0);
    let cycle = CycleReport {
        header: v.state.header,
        round_trip_ns: NO_DURATION,
        wake_jitter_ns: NO_DURATION,
        deadline_slack_ns: NO_DURATION,
        outcome: OUTCOME_ON_TIME,
        applied_u: v.command.u,
        ..CycleReport::default()
    };
    log.write_state(&v.state)?;
    log.write_reference(&v.reference)?;
    log.write_command(&v.command, Some(true))?;
    log.write_cycle(&cycle)?;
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
