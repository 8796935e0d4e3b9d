//! Criterion benchmarks of the quadsim kernels on inputs from the paper's scenario in flight.
//!
//! * `controller_step`, `controller_step_finite_difference`: one backstepping step
//!   ([`ControlLaw::compute`]) at the state and reference of t = 5 s.
//! * `plant_step`: one plant tick (RK4, one substep) from the state of t = 5 s, hover command held.
//! * `reference_sample/{constant,path_tangent}`: one slalom sample at varying tick k.
//! * `closed_loop_step`: one whole in-process tick (reference, controller, plant), the loop
//!   flying the paper's scenario between 5 s and 40 s.
//! * `fleet_tick/{1,100,1000}`: one in-process tick of a fleet of N vehicles in lanes (every
//!   vehicle's controller and plant, the metrics and the separation sweep), throughput in
//!   vehicle-steps.
//! * `estimator_tick/{mocap,gnss}/{1,100}`: one tick of the estimator node of a fleet of N
//!   (every vehicle's filter predicts with its IMU sample and fuses the tick's readings), over
//!   the 200 ticks after t = 5 s of the slalom flown on the truth with those sensors (so every
//!   rate's fusions are in), throughput in vehicle-steps.
//! * `trajectory_row`: one fleet row of `trajectory.csv` formatted into the writer thread's line
//!   buffer (the thread's cost per vehicle per tick), from the state of t = 5 s.
//!
//! Plots stay off (`without_plots`): no plotters backend is built.

use bench::{closed_loop_tick, mid_flight, mid_flight_in, mid_flight_loop, MID_FLIGHT_SECONDS};
use controller::ControlLaw;
use criterion::{criterion_group, criterion_main, Criterion};
use planner::Planner;
use shared_types::config::{DerivativeMode, PsiMode, Scenario};
use std::hint::black_box;
use std::time::{Duration, Instant};

/// Ticks of `plant_step` between two resets of the state (0.256 s with the hover command held,
/// far from the ground and from any singularity; checked before timing).
const PLANT_RESET_TICKS: u64 = 256;

fn controller_step(c: &mut Criterion) {
    let (_, mut controller, _, state, reference) = mid_flight(MID_FLIGHT_SECONDS);
    c.bench_function("controller_step", |b| {
        b.iter(|| controller.compute(black_box(&state), black_box(&reference)))
    });

    let mut scenario = Scenario::paper();
    scenario.controller.derivative = DerivativeMode::FiniteDifference;
    let (_, mut controller, _, state, reference) = mid_flight_in(&scenario, MID_FLIGHT_SECONDS)
        .expect("the paper's scenario flies in finite-difference mode");
    c.bench_function("controller_step_finite_difference", |b| {
        b.iter(|| controller.compute(black_box(&state), black_box(&reference)))
    });
}

fn plant_step(c: &mut Criterion) {
    let (mut plant, ..) = mid_flight(MID_FLIGHT_SECONDS);
    let vehicle = plant.model().vehicle.clone();
    let [phi, theta, _] = plant.state().euler;
    // Hover-ish: the collective thrust that carries the weight at the current tilt, no torques.
    let hover = [
        vehicle.mass * vehicle.gravity / (phi.cos() * theta.cos()),
        0.0,
        0.0,
        0.0,
    ];
    plant.set_command(&hover).expect("finite hover command");
    // With ideal actuators set_command also sets the rotor speeds: keep them in the start state.
    let start = *plant.state();

    // Every timed tick must be a genuine flight step: check a whole reset period first.
    for _ in 0..PLANT_RESET_TICKS {
        plant.step().expect("plant step from the mid-flight state");
    }
    let end = *plant.state();
    assert!(
        end.position[2] > 0.5 && end.euler.iter().all(|a| a.abs() < 1.0),
        "the held hover command must keep the vehicle in flight for {PLANT_RESET_TICKS} ticks: \
         {start:?} -> {end:?}"
    );

    c.bench_function("plant_step", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            let mut left = iters;
            while left > 0 {
                let n = left.min(PLANT_RESET_TICKS);
                plant.set_state(black_box(start));
                let t0 = Instant::now();
                for _ in 0..n {
                    black_box(plant.step()).expect("plant step in flight");
                }
                total += t0.elapsed();
                left -= n;
            }
            total
        })
    });
}

fn reference_sample(c: &mut Criterion) {
    let scenario = Scenario::paper();
    let dt = scenario.plant.dt;
    let ticks = scenario.ticks();
    let planner_for = |psi_mode: PsiMode| {
        let mut cfg = scenario.planner.clone();
        cfg.psi_mode = psi_mode;
        Planner::from_config(
            &cfg,
            scenario.base_dir.as_deref(),
            scenario.vehicle.arm_length,
            scenario.run.duration,
        )
        .expect("the paper's planner")
    };
    let mut group = c.benchmark_group("reference_sample");
    for (name, mode) in [
        ("constant", PsiMode::Constant),
        ("path_tangent", PsiMode::PathTangent),
    ] {
        let planner = planner_for(mode);
        // k walks the whole run, 0..40 000, so every phase of the slalom is sampled.
        let mut k = 0u64;
        group.bench_function(name, |b| {
            b.iter(|| {
                k = if k + 1 >= ticks { 0 } else { k + 1 };
                planner.sample(black_box(k), black_box(dt))
            })
        });
    }
    group.finish();
}

fn closed_loop_step(c: &mut Criterion) {
    let scenario = Scenario::paper();
    let mut sim = mid_flight_loop(&scenario, MID_FLIGHT_SECONDS).expect("the paper's scenario");
    // Snapshot at 5 s; the loop flies on to the end of the scenario (40 s), then starts again
    // from the snapshot (outside the timed region).
    let at_start = sim.clone();
    let end_tick = scenario.ticks();
    assert!(sim.plant().tick() < end_tick);

    c.bench_function("closed_loop_step", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            let mut left = iters;
            while left > 0 {
                if sim.plant().tick() >= end_tick {
                    sim = at_start.clone();
                }
                let n = left.min(end_tick - sim.plant().tick());
                let t0 = Instant::now();
                for _ in 0..n {
                    black_box(closed_loop_tick(black_box(&mut sim)))
                        .expect("closed loop in flight");
                }
                total += t0.elapsed();
                left -= n;
            }
            total
        })
    });
}

fn fleet_tick(c: &mut Criterion) {
    let mut group = c.benchmark_group("fleet_tick");
    for n in [1u32, 100, 1000] {
        let mut scenario = Scenario::paper();
        scenario.run.duration = 20.0;
        scenario.fleet.vehicles = n;
        let mut sim = mid_flight_loop(&scenario, MID_FLIGHT_SECONDS).expect("the paper's fleet");
        let at_start = sim.clone();
        let end_tick = scenario.ticks();
        group.throughput(criterion::Throughput::Elements(u64::from(n)));
        group.bench_function(n.to_string(), |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                let mut left = iters;
                while left > 0 {
                    if sim.done() {
                        sim = at_start.clone();
                    }
                    let k = end_tick - sim.plant_node().tick();
                    let m = left.min(k);
                    let t0 = Instant::now();
                    for _ in 0..m {
                        sim.advance().expect("fleet in flight");
                        black_box(sim.commands());
                    }
                    total += t0.elapsed();
                    left -= m;
                }
                total
            })
        });
    }
    group.finish();
}

fn estimator_tick(c: &mut Criterion) {
    use shared_types::config::FixSource;
    use shared_types::sensors::Readings;
    const TICKS: usize = 200;
    let mut group = c.benchmark_group("estimator_tick");
    for (name, source) in [("mocap", FixSource::Mocap), ("gnss", FixSource::Gnss)] {
        for n in [1u32, 100] {
            let mut scenario = Scenario::paper();
            scenario.run.duration = 10.0;
            scenario.fleet.vehicles = n;
            scenario.sensors.enabled = true;
            scenario.sensors.fix = shared_types::config::FixConfig::of(source);
            scenario.estimator.enabled = true;
            let mut sim =
                mid_flight_loop(&scenario, MID_FLIGHT_SECONDS).expect("the slalom with sensors");
            let start = sim.estimator().expect("the estimator is on").clone();
            // The wire's sensor samples of the next TICKS ticks, as the plant publishes them.
            let mut ticks = Vec::with_capacity(TICKS);
            for _ in 0..TICKS {
                let node = sim.plant_node();
                let samples: Vec<_> = node
                    .readings()
                    .iter()
                    .zip(node.states())
                    .map(|(r, s)| r.to_sample(s.header, s.rotor_speeds))
                    .collect();
                ticks.push(samples);
                sim.advance().expect("in flight");
            }
            assert!(ticks
                .iter()
                .all(|t| t.iter().all(|s| Readings::of_sample(s).imu.is_some())));
            group.throughput(criterion::Throughput::Elements(u64::from(n) * TICKS as u64));
            group.bench_function(format!("{name}/{n}"), |b| {
                b.iter_batched_ref(
                    || start.clone(),
                    |node| {
                        for t in &ticks {
                            black_box(node.step_samples(black_box(t)));
                        }
                    },
                    criterion::BatchSize::LargeInput,
                )
            });
        }
    }
    group.finish();
}

fn trajectory_row(c: &mut Criterion) {
    let scenario = Scenario::paper();
    let sim = mid_flight_loop(&scenario, MID_FLIGHT_SECONDS).expect("the paper's run");
    let row = sim.plant_node().rows()[0];
    let mut line: Vec<u8> = Vec::with_capacity(512);
    c.bench_function("trajectory_row", |b| {
        b.iter(|| {
            line.clear();
            black_box(&row)
                .write_csv_row(Some(black_box(42)), &mut line)
                .expect("a Vec takes every byte");
            black_box(line.len())
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().without_plots();
    targets = controller_step, plant_step, reference_sample, closed_loop_step, fleet_tick, estimator_tick, trajectory_row
}
criterion_main!(benches);
