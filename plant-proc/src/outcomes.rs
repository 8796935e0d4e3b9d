//! The per-vehicle outcome table of a fleet run (`outcomes.csv`): one row per vehicle, its
//! variant (the sweep's values it flew with), its tracking metrics and its failsafe, sorted by
//! the 3-D position RMS tracking error so that the best and the worst variants are the first
//! and the last rows.

use crate::metrics::Metrics;
use crate::node::PlantNode;
use crate::separation::Separation;
use shared_types::config::{Scenario, VehicleSpec};
use shared_types::report::plant::{Fleet, FleetVehicle};
use std::io::{self, Write};
use std::path::Path;

/// One vehicle's outcome.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Outcome {
    pub vehicle: u32,
    /// `key=value` of every sweep of the fleet for this vehicle, `;`-separated (empty without a
    /// sweep).
    pub variant: String,
    /// Its offset in the layout, m.
    pub offset: [f64; 3],
    pub metrics: Metrics,
    pub failsafe_trips: u64,
    /// Time flown by the failsafe law, s.
    pub failsafe_time: f64,
}

/// The CSV header of [`write_csv`].
pub const CSV_HEADER: &str = "rank,vehicle,variant,offset_x,offset_y,offset_z,settle_x_s,settle_y_s,settle_z_s,settle_psi_s,rms_x_m,rms_y_m,rms_z_m,rms_psi_rad,position_rms_m,position_max_m,peak_tilt_rad,rotor_saturation_s,failsafe_trips,failsafe_s";

/// The variant labels of a fleet: for each vehicle, the value of every sweep key in its own
/// scenario.
pub fn variants(scenario: &Scenario, specs: &[VehicleSpec]) -> Vec<String> {
    if scenario.fleet.sweep.is_empty() {
        return vec![String::new(); specs.len()];
    }
    specs
        .iter()
        .map(|spec| {
            let table = toml::Value::try_from(&spec.scenario).ok();
            scenario
                .fleet
                .sweep
                .iter()
                .map(|s| {
                    let value = table
                        .as_ref()
                        .and_then(|t| s.key.split('.').try_fold(t, |v, part| v.get(part)))
                        .map_or_else(|| "?".to_string(), |v| v.to_string());
                    format!("{}={value}", s.key)
                })
                .collect::<Vec<_>>()
                .join(";")
        })
        .collect()
}

/// The sort key: position RMS tracking error, runs without one last.
fn rank_key(o: &Outcome) -> f64 {
    o.metrics.position_rms_tracking.unwrap_or(f64::INFINITY)
}

/// `outcomes` sorted best first (stable: equal errors keep the vehicle order).
pub fn ranked(mut outcomes: Vec<Outcome>) -> Vec<Outcome> {
    outcomes.sort_by(|a, b| rank_key(a).total_cmp(&rank_key(b)));
    outcomes
}

fn opt(v: Option<f64>) -> String {
    v.map_or_else(String::new, |v| v.to_string())
}

/// Writes the table, best first.
pub fn write_csv<W: Write>(outcomes: &[Outcome], w: &mut W) -> io::Result<()> {
    writeln!(w, "{CSV_HEADER}")?;
    for (rank, o) in outcomes.iter().enumerate() {
        let m = &o.metrics;
        let variant = if o.variant.contains(',') || o.variant.contains('"') {
            format!("\"{}\"", o.variant.replace('"', "\"\""))
        } else {
            o.variant.clone()
        };
        writeln!(
            w,
            "{},{},{variant},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            rank + 1,
            o.vehicle,
            o.offset[0],
            o.offset[1],
            o.offset[2],
            opt(m.x.settle_time),
            opt(m.y.settle_time),
            opt(m.z.settle_time),
            opt(m.psi.settle_time),
            m.x.rms,
            m.y.rms,
            m.z.rms,
            m.psi.rms,
            opt(m.position_rms_tracking),
            opt(m.position_max_tracking),
            m.peak_tilt,
            m.rotor_saturation_time,
            o.failsafe_trips,
            o.failsafe_time,
        )?;
    }
    Ok(())
}

/// The fleet's part of a run's report, and `outcomes.csv` in `out` (one row per vehicle, best
/// first), for a fleet of more than one vehicle (None for one); warns on stderr when two
/// vehicles came closer than `[fleet] min_separation`. `metrics`: each vehicle's, finished.
pub fn fleet_report(
    node: &PlantNode,
    scenario: &Scenario,
    specs: &[VehicleSpec],
    metrics: &[Metrics],
    separation: &Separation,
    out: &Path,
) -> io::Result<Option<Fleet>> {
    if node.vehicles() <= 1 {
        return Ok(None);
    }
    let variants = variants(scenario, specs);
    let dt = scenario.plant.dt;
    let table = ranked(
        specs
            .iter()
            .zip(metrics)
            .zip(variants)
            .enumerate()
            .map(|(i, ((spec, m), variant))| Outcome {
                vehicle: spec.index,
                variant,
                offset: spec.offset,
                metrics: *m,
                failsafe_trips: node.supervisor(i).trips(),
                failsafe_time: node.failsafe_cycles(i) as f64 * dt,
            })
            .collect(),
    );
    let path = out.join("outcomes.csv");
    let mut f = io::BufWriter::new(std::fs::File::create(&path)?);
    write_csv(&table, &mut f)?;
    f.flush()?;
    if let Some(first) = separation.first_below() {
        eprintln!(
            "WARNING: vehicles {} and {} came {:.3} m apart at t = {:.3} s, under fleet.min_separation = {} m ({} ticks under it)",
            first.vehicles.0,
            first.vehicles.1,
            first.distance,
            first.t,
            separation.threshold(),
            separation.ticks_below()
        );
    }
    let summary = |o: &Outcome| FleetVehicle {
        vehicle: o.vehicle,
        variant: o.variant.clone(),
        position_rms_m: o.metrics.position_rms_tracking,
        failsafe_trips: o.failsafe_trips,
    };
    Ok(Some(Fleet {
        vehicles: node.vehicles(),
        min_separation_m: separation.threshold(),
        closest_approach: separation.closest().map(|c| c.report()),
        ticks_below_min_separation: separation.ticks_below(),
        separation_ticks_checked: separation.ticks(),
        best: table.first().map(summary),
        worst: table.last().map(summary),
        outcomes: "outcomes.csv".to_string(),
    }))
}
