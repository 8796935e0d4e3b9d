//! A fleet in process: N vehicles through the same nodes are N independent one-vehicle runs,
//! bit for bit, whether they differ by their place in the layout (and their seeds) or by a
//! swept value.

use plant::outcomes;
use shared_types::config::{Layout, Scenario, Sweep};
use shared_types::trajectory::Row;
use sim::ClosedLoop;
use std::path::Path;

fn preset(name: &str) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(name);
    Scenario::load(&path).unwrap()
}

/// Every vehicle's rows of a run, per vehicle.
fn rows(scenario: &Scenario) -> Vec<Vec<Row>> {
    let mut sim = ClosedLoop::new(scenario).unwrap();
    let mut rows = vec![Vec::new(); sim.vehicles() as usize];
    sim.run_fleet(|s| {
        for (i, r) in s.rows().iter().enumerate() {
            rows[i].push(*r);
        }
    })
    .unwrap();
    rows
}

/// The first index where two trajectories differ, with both rows.
fn first_difference(a: &[Row], b: &[Row]) -> Option<(usize, Row, Row)> {
    if a.len() != b.len() {
        return Some((a.len().min(b.len()), Row::default(), Row::default()));
    }
    a.iter()
        .zip(b)
        .enumerate()
        .find(|(_, (x, y))| x != y)
        .map(|(k, (x, y))| (k, *x, *y))
}

#[test]
fn sixteen_vehicles_in_lanes_fly_exactly_as_sixteen_single_runs_at_their_offsets() {
    // Wind gusts and sensor noise: every vehicle has its own seeds (seed + i * stride).
    let mut fleet = preset("realistic-wind.toml");
    fleet.run.duration = 8.0;
    fleet.fleet.vehicles = 16;
    fleet.fleet.columns = 4;
    fleet.fleet.spacing = [1.5, 2.0];
    fleet.fleet.seed_stride = 7;
    fleet.validate().unwrap();
    let offsets = fleet.fleet.offsets();
    let flown = rows(&fleet);
    for (i, offset) in offsets.iter().enumerate() {
        // Built by hand, not from the fleet's expansion: one vehicle at its own point.
        let mut one = preset("realistic-wind.toml");
        one.run.duration = 8.0;
        one.fleet.layout = Layout::Points;
        one.fleet.points = vec![*offset];
        one.plant.wind.seed += 7 * i as u64;
        one.plant.state_noise.seed += 7 * i as u64;
        one.validate().unwrap();
        let single = rows(&one);
        assert_eq!(single.len(), 1);
        if let Some((k, a, b)) = first_difference(&flown[i], &single[0]) {
            panic!(
                "vehicle {i} (offset {offset:?}) differs at row {k}:\n fleet  {a:?}\n single {b:?}"
            );
        }
    }
    // The lanes differ: the offsets and the seeds were applied.
    assert_ne!(flown[0], flown[5]);
}

#[test]
fn a_sweep_over_kx1_flies_sixteen_variants_equal_to_sixteen_runs_with_those_gains() {
    let mut fleet = Scenario::paper();
    fleet.run.duration = 10.0;
    fleet.fleet.vehicles = 16;
    fleet.fleet.sweep = vec![Sweep {
        key: "controller.kx1".into(),
        from: Some(1.0),
        to: Some(8.5),
        ..Sweep::default()
    }];
    fleet.validate().unwrap();
    let offsets = fleet.fleet.offsets();
    let mut sim = ClosedLoop::new(&fleet).unwrap();
    let mut flown = vec![Vec::new(); 16];
    let metrics = sim
        .run_fleet(|s| {
            for (i, r) in s.rows().iter().enumerate() {
                flown[i].push(*r);
            }
        })
        .unwrap();
    let gains: Vec<f64> = (0..16).map(|i| 1.0 + 7.5 * i as f64 / 15.0).collect();
    for (i, kx1) in gains.iter().enumerate() {
        let mut one = Scenario::paper();
        one.run.duration = 10.0;
        one.controller.kx1 = *kx1;
        one.fleet.layout = Layout::Points;
        one.fleet.points = vec![offsets[i]];
        one.validate().unwrap();
        let single = rows(&one);
        if let Some((k, a, b)) = first_difference(&flown[i], &single[0]) {
            panic!("variant {i} (kx1 = {kx1}) differs at row {k}:\n fleet  {a:?}\n single {b:?}");
        }
    }
    // The outcome table names each vehicle's variant, best first.
    let specs = fleet.vehicle_specs().unwrap();
    let variants = outcomes::variants(&fleet, &specs);
    for (i, v) in variants.iter().enumerate() {
        assert_eq!(
            v,
            &format!("controller.kx1={}", toml::Value::Float(gains[i]))
        );
    }
    let table = outcomes::ranked(
        specs
            .iter()
            .zip(&metrics)
            .zip(variants)
            .map(|((spec, m), variant)| outcomes::Outcome {
                vehicle: spec.index,
                variant,
                offset: spec.offset,
                metrics: *m,
                failsafe_trips: 0,
                failsafe_time: 0.0,
            })
            .collect(),
    );
    let errors: Vec<f64> = table
        .iter()
        .map(|o| o.metrics.position_rms_tracking.unwrap())
        .collect();
    assert!(errors.windows(2).all(|w| w[0] <= w[1]), "{errors:?}");
    // The gains matter: the variants do not all track alike.
    assert!(errors[15] > errors[0] * 1.01, "{errors:?}");
    let mut csv = Vec::new();
    outcomes::write_csv(&table, &mut csv).unwrap();
    let text = String::from_utf8(csv).unwrap();
    let first = text.lines().nth(1).unwrap();
    assert!(
        first.starts_with(&format!("1,{},controller.kx1=", table[0].vehicle)),
        "{first}"
    );
    assert_eq!(text.lines().count(), 17);
}

/// The 64-vehicle fleet of the layout rule: lanes of 8 columns, wind gusts and state noise
/// seeded per vehicle (stride 3), and a sweep over controller.kx1.
fn sixty_four() -> Scenario {
    let mut fleet = preset("realistic-wind.toml");
    fleet.run.duration = 5.0;
    fleet.fleet.vehicles = 64;
    fleet.fleet.columns = 8;
    fleet.fleet.spacing = [1.5, 2.0];
    fleet.fleet.seed_stride = 3;
    fleet.plant.state_noise.position_std = 0.002;
    fleet.plant.state_noise.velocity_std = 0.01;
    fleet.fleet.sweep = vec![Sweep {
        key: "controller.kx1".into(),
        from: Some(2.0),
        to: Some(6.0),
        ..Sweep::default()
    }];
    fleet.validate().unwrap();
    fleet
}

#[test]
fn sixty_four_vehicles_with_a_sweep_gusts_and_noise_fly_as_sixty_four_single_runs() {
    let fleet = sixty_four();
    let offsets = fleet.fleet.offsets();
    let flown = rows(&fleet);
    assert_eq!(flown.len(), 64);
    for (i, offset) in offsets.iter().enumerate() {
        // Built by hand: one vehicle at its point, its seeds, its gain.
        let mut one = preset("realistic-wind.toml");
        one.run.duration = 5.0;
        one.fleet.layout = Layout::Points;
        one.fleet.points = vec![*offset];
        one.plant.state_noise.position_std = 0.002;
        one.plant.state_noise.velocity_std = 0.01;
        one.plant.wind.seed += 3 * i as u64;
        one.plant.state_noise.seed += 3 * i as u64;
        one.controller.kx1 = 2.0 + 4.0 * i as f64 / 63.0;
        one.validate().unwrap();
        let single = rows(&one);
        if let Some((k, a, b)) = first_difference(&flown[i], &single[0]) {
            panic!(
                "vehicle {i} (offset {offset:?}) differs at row {k}:\n fleet  {a:?}\n single {b:?}"
            );
        }
    }
    assert_ne!(flown[0], flown[9]);
}

#[test]
fn one_vehicle_fleet_is_the_single_vehicle_run() {
    // The default scenario is a fleet of one: the same rows as before fleets existed is checked
    // by the reference hashes; here, that an explicit one-vehicle fleet at offset zero is it.
    let mut a = Scenario::paper();
    a.run.duration = 3.0;
    let mut b = a.clone();
    b.fleet.layout = Layout::Points;
    b.fleet.points = vec![[0.0; 3]];
    assert_eq!(rows(&a), rows(&b));
}
