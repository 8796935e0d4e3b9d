//! `quadsim log`: tools for a run's flight log (`flight.mcap`) — figures, CSV export, a check.

use anyhow::{bail, Context, Result};
use clap::Subcommand;
use figures::fleet::{read_fleet, render_fleet, FleetFigures};
use figures::{render_all, FigureData, LatencyCurve};
use flightlog::read::{fleet_tracks, read_flight, Flight};
use flightlog::topics;
use runtime::histogram::Latency;
use std::io::{BufWriter, Write};
use std::path::PathBuf;

/// Reads a quadsim flight log (MCAP), finished or cut short by a killed recorder.
#[derive(clap::Args, Debug)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Draws the paper's Figs. 5, 7, 8, the tracking errors and the latency percentiles as PNGs;
    /// for a fleet log, every lane's x-y path and the per-vehicle errors (PNG and CSV).
    Plot {
        /// The flight log.
        #[arg(long, value_name = "FILE")]
        mcap: PathBuf,
        /// Output folder (created if missing).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
    },
    /// Writes the trajectory in the trajectory.csv columns.
    Export {
        #[arg(long, value_name = "FILE")]
        mcap: PathBuf,
        /// Output CSV file ('-' for standard output).
        #[arg(long, value_name = "FILE")]
        csv: PathBuf,
    },
    /// Prints the message counts, gaps, whether the file was finished, and each per-cycle
    /// topic's completeness (messages present vs expected from their sequence numbers).
    Check {
        #[arg(long, value_name = "FILE")]
        mcap: PathBuf,
    },
    /// Writes a fleet log's states vehicle by vehicle as CSV (one row per vehicle and tick).
    Fleet {
        #[arg(long, value_name = "FILE")]
        mcap: PathBuf,
        /// Output CSV file ('-' for standard output).
        #[arg(long, value_name = "FILE")]
        csv: PathBuf,
        /// A vehicle to write (repeatable); every vehicle when none is given (a large fleet's
        /// whole log may not fit in memory: pick vehicles).
        #[arg(long, value_name = "INDEX")]
        vehicle: Vec<u32>,
    },
    /// Draws the fleet scale figure (round trip and misses against N) from the table.csv of
    /// bench/scripts/fleet-scale.sh.
    ScalePlot {
        #[arg(long, value_name = "FILE")]
        csv: PathBuf,
        /// Output PNG file.
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
    },
}

/// The CSV columns of `quadsim-log fleet`.
const FLEET_CSV_HEADER: &str =
    "vehicle,seq,t,x,y,z,vx,vy,vz,phi,theta,psi,p,q,r,omega1,omega2,omega3,omega4";

fn output(csv: &std::path::Path) -> Result<Box<dyn Write>> {
    Ok(if csv.as_os_str() == "-" {
        Box::new(BufWriter::new(std::io::stdout().lock()))
    } else {
        let f = std::fs::File::create(csv)
            .with_context(|| format!("cannot create {}", csv.display()))?;
        Box::new(BufWriter::new(f))
    })
}

/// `quadsim log`: exit status 0, or 1 with the error printed.
pub fn main(cli: Cli) -> i32 {
    crate::report_error("log", run(cli).map(|()| 0))
}

fn read(path: &std::path::Path) -> Result<Flight> {
    let flight = read_flight(path).with_context(|| format!("reading {}", path.display()))?;
    if flight.truncated {
        eprintln!(
            "quadsim log: {} has no summary (its writer was stopped hard); read {} rows up to: {}",
            path.display(),
            flight.rows.len(),
            flight
                .read_error
                .as_deref()
                .unwrap_or("the end of the flushed data")
        );
    }
    Ok(flight)
}

/// Percentile curve (HdrHistogram iteration, 5 ticks per half distance) of values in us.
fn curve(name: &str, values_us: &[f64]) -> Option<LatencyCurve> {
    if values_us.is_empty() {
        return None;
    }
    let mut h = Latency::new("curve");
    for v in values_us {
        h.record((v * 1000.0).max(0.0) as u64);
    }
    let points = h
        .histogram()
        .iter_quantiles(5)
        .map(|it| {
            (
                it.quantile_iterated_to(),
                it.value_iterated_to() as f64 / 1000.0,
            )
        })
        .filter(|(q, _)| *q < 1.0)
        .collect();
    Some(LatencyCurve {
        name: name.to_string(),
        points,
    })
}

/// `plot` for a fleet log: the fleet's path figure, its error chart and table.
fn plot_fleet(mcap: &std::path::Path, out: &std::path::Path, fleet: &FleetFigures) -> Result<()> {
    if fleet.read.truncated {
        eprintln!(
            "quadsim log: {} has no summary (its writer was stopped hard); read {} ticks up to: {}",
            mcap.display(),
            fleet.ticks,
            fleet
                .read
                .read_error
                .as_deref()
                .unwrap_or("the end of the flushed data")
        );
    }
    if fleet.ticks == 0 {
        bail!("{} holds no fleet state to plot", mcap.display());
    }
    let title = mcap.display().to_string();
    for f in render_fleet(out, fleet, &title)? {
        println!("{}", f.display());
    }
    Ok(())
}

/// `quadsim log plot`: the figures of a flight log (one vehicle's, or a fleet's) into `out`.
pub fn plot(mcap: &std::path::Path, out: &std::path::Path) -> Result<()> {
    if let Some(fleet) = read_fleet(mcap).with_context(|| format!("reading {}", mcap.display()))? {
        return plot_fleet(mcap, out, &fleet);
    }
    let flight = read(mcap)?;
    if flight.rows.is_empty() {
        bail!("{} holds no complete cycle to plot", mcap.display());
    }
    let latencies: Vec<_> = [
        curve("round trip", &flight.round_trip_us),
        curve("plant wake jitter", &flight.wake_jitter_us),
        curve("deadline slack", &flight.deadline_slack_us),
    ]
    .into_iter()
    .flatten()
    .collect();
    let title = mcap.display().to_string();
    let data = FigureData {
        rows: &flight.rows,
        trees: &flight.trees,
        path: &flight.path,
        latencies: &latencies,
        title: &title,
    };
    let files = render_all(out, &data)?;
    for f in files {
        println!("{}", f.display());
    }
    Ok(())
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Plot { mcap, out } => plot(&mcap, &out)?,
        Command::Export { mcap, csv } => {
            let flight = read(&mcap)?;
            let mut w = output(&csv)?;
            writeln!(w, "{}", shared_types::trajectory::CSV_HEADER)?;
            for r in &flight.rows {
                r.write_csv(&mut w)?;
            }
            w.flush()?;
        }
        Command::Check { mcap } => {
            let flight = read(&mcap)?;
            for (topic, n) in &flight.counts {
                println!("{topic:<26} {n}");
            }
            println!(
                "rows {}; gaps {}; finished {}",
                flight.rows.len(),
                flight.gaps.len(),
                !flight.truncated
            );
            for g in &flight.gaps {
                println!(
                    "gap in {}: {} missing ({}..{})",
                    g.topic, g.missing, g.expected_seq, g.received_seq
                );
            }
            // Completeness of the per-cycle topics, from their consecutive sequence numbers:
            // expected = highest - lowest + 1, present = messages in the file.
            // The estimation topics, one message per tick, only in a log that has them.
            let estimation = [topics::SENSORS, topics::ESTIMATE, topics::ESTIMATE_STATUS]
                .into_iter()
                .filter(|t| flight.sequences.contains_key(*t));
            for topic in [
                topics::STATE,
                topics::TF,
                topics::COMMAND,
                topics::REFERENCE,
                topics::CYCLE,
            ]
            .into_iter()
            .chain(estimation)
            {
                let present = flight.counts.get(topic).copied().unwrap_or(0);
                match flight.sequences.get(topic) {
                    Some(&(lo, hi)) => {
                        let expected = hi - lo + 1;
                        println!(
                            "completeness {topic}: {present} of {expected} (seq {lo}..={hi}), {} missing",
                            expected.saturating_sub(present)
                        );
                    }
                    None => println!("completeness {topic}: no messages"),
                }
            }
            // What the sensor samples held, each reading at its own rate; the statuses that
            // carry the estimate's error against the true state.
            if flight.counts.contains_key(topics::SENSORS) {
                let n = |k: &str| flight.sensor_readings.get(k).copied().unwrap_or(0);
                println!(
                    "readings {}: imu {}, barometer {}, magnetometer {}, fix {}",
                    topics::SENSORS,
                    n("imu"),
                    n("barometer"),
                    n("magnetometer"),
                    n("fix")
                );
            }
            if let Some(statuses) = flight.counts.get(topics::ESTIMATE_STATUS) {
                println!(
                    "errors {}: {} of {statuses} statuses with the error against the true state",
                    topics::ESTIMATE_STATUS,
                    flight.estimation_errors
                );
            }
            // A fleet log's topics, one message per logged tick, numbered by tick: every tick,
            // or one in `fleet_log_every` of a decimated real-time log (and its last state).
            let every = flight.run["fleet_log_every"].as_u64().unwrap_or(1).max(1);
            for topic in [
                topics::FLEET_STATE,
                topics::FLEET_COMMAND,
                topics::FLEET_CYCLE,
            ] {
                if let (Some(&present), Some(&(lo, hi))) =
                    (flight.counts.get(topic), flight.sequences.get(topic))
                {
                    let last_state = topic == topics::FLEET_STATE && !hi.is_multiple_of(every);
                    let expected = (lo..=hi).filter(|k| k.is_multiple_of(every)).count() as u64
                        + u64::from(last_state);
                    let step = if every > 1 {
                        format!(", one tick in {every}")
                    } else {
                        String::new()
                    };
                    println!(
                        "completeness {topic}: {present} of {expected} (seq {lo}..={hi}{step}), {} missing",
                        expected.saturating_sub(present)
                    );
                }
            }
        }
        Command::ScalePlot { csv, out } => {
            let rows = figures::scale::read_table(&csv)?;
            figures::scale::render(&rows, &out)?;
            println!("{}", out.display());
        }
        Command::Fleet { mcap, csv, vehicle } => {
            let fleet = fleet_tracks(&mcap, |v| vehicle.is_empty() || vehicle.contains(&v))
                .with_context(|| format!("reading {}", mcap.display()))?;
            if fleet.read.truncated {
                eprintln!(
                    "quadsim log: {} has no summary (its writer was stopped hard); read up to: {}",
                    mcap.display(),
                    fleet
                        .read
                        .read_error
                        .as_deref()
                        .unwrap_or("the end of the flushed data")
                );
            }
            if fleet.read.messages == 0 {
                bail!(
                    "{} holds no fleet message (not a fleet log?)",
                    mcap.display()
                );
            }
            let mut w = output(&csv)?;
            writeln!(w, "{FLEET_CSV_HEADER}")?;
            for (v, track) in &fleet.tracks {
                for p in track {
                    let s = &p.state;
                    write!(w, "{v},{},{}", p.seq, p.t)?;
                    for x in s
                        .position
                        .iter()
                        .chain(&s.velocity)
                        .chain(&s.euler)
                        .chain(&s.body_rates)
                        .chain(&s.rotor_speeds)
                    {
                        write!(w, ",{x}")?;
                    }
                    writeln!(w)?;
                }
            }
            w.flush()?;
        }
    }
    Ok(())
}
