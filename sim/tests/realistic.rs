//! The realistic preset (issue 7): rotors in [0, F_max] (thrust-to-weight 2), rotor speed limit,
//! first-order motor lag, rotor drag, wind and gusts, state noise; the take-off start and the
//! saturation-aware controller. Every run is the in-process closed loop ([`ClosedLoop`]), which
//! applies the same logic as the three processes.
//!
//! Run with `cargo test --release -p sim --test realistic -- --nocapture` to see the
//! metrics of each run.

use controller::ControlLaw;
use plant::metrics::{report, Metrics};
use shared_types::config::{Allocation, ControllerConfig, Scenario, StartMode};
use sim::{ClosedLoop, SimError};
use std::path::Path;

fn preset(name: &str) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(name);
    Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

fn run(s: &Scenario) -> Result<Metrics, SimError> {
    ClosedLoop::new(s)?.run(|_| {})
}

fn show(label: &str, m: &Metrics) {
    println!("--- {label}\n{}", report(m));
}

/// The paper's law and start (Table 2 gains, no allocation, no integral action, tilt guard at
/// 80 degrees, the slalom from t = 0) on the realistic vehicle.
fn paper_design_on(mut s: Scenario) -> Scenario {
    s.controller = ControllerConfig::default();
    s.planner.start = StartMode::Step;
    s
}

/// The vehicle and the law are the realistic preset's; F_max is thrust-to-weight 2.
#[test]
fn the_presets_are_the_paper_vehicle_with_realistic_actuators_and_the_paper_gains() {
    for name in ["realistic.toml", "realistic-wind.toml"] {
        let s = preset(name);
        let v = &s.vehicle;
        assert_eq!(*v, shared_types::config::VehicleParams::default(), "{name}");
        let (lo, hi) = s.plant.rotor_force_range(v);
        assert_eq!(lo, 0.0);
        assert!(
            (4.0 * hi / (v.mass * v.gravity) - 2.0).abs() < 1e-4,
            "T/W = {}",
            4.0 * hi / (v.mass * v.gravity)
        );
        assert!(s.plant.motor_time_constant > 0.0);
        // Table 2 unchanged: the paper's gains are the starting point.
        let (c, p) = (&s.controller, ControllerConfig::default());
        let gains = |c: &ControllerConfig| {
            [
                c.kz1, c.k3, c.k4, c.qz, c.kx1, c.kx2, c.ktheta1, c.ktheta2, c.ky1, c.ky2, c.kphi1,
                c.kphi2, c.kpsi1, c.kpsi2,
            ]
        };
        assert_eq!(gains(c), gains(&p), "{name}");
        assert_eq!(c.allocation, Allocation::ThrustPriority);
        assert_eq!(s.planner.start, StartMode::Takeoff);
    }
}

/// The need, shown: the printed design with the paper's step start leaves the slalom for good
/// under the realistic limits (it flips, falls and stays on the ground), while the same design
/// with ideal actuators tracks it to 1e-7 m (tests/paper_scenario.rs).
#[test]
fn the_printed_design_with_the_step_start_diverges_under_realistic_limits() {
    let mut variants = Vec::new();
    // The realistic vehicle (limits, speed limit, lag, drag), still air.
    variants.push((
        "realistic vehicle",
        paper_design_on(preset("realistic.toml")),
    ));
    // Only the force box [0, F_max]: no lag, no drag.
    let mut s = Scenario::paper();
    s.plant.rotor_force_min = Some(0.0);
    s.plant.rotor_force_max = Some(5.3955);
    variants.push(("rotor forces in [0, F_max] only", s));
    for (label, s) in variants {
        let diverged = match run(&s) {
            Err(SimError::Plant(_)) => true,
            Ok(m) => {
                show(label, &m);
                // Far outside the 0.85 m wide tree corridor long after the start, and upside down
                // at some point.
                m.position_max_tracking.unwrap() > 2.0 && m.peak_tilt.to_degrees() > 90.0
            }
            Err(e) => panic!("{label}: {e}"),
        };
        assert!(diverged, "{label}: the printed design should diverge");
    }
}

/// The acceptance run: the 40 s slalom with the realistic limits, the paper's gains and
/// the new design: RMS position error <= 5 cm after 5 s, every rotor command in [0, F_max], tilt
/// <= 35 degrees.
#[test]
fn the_new_design_flies_the_slalom_within_the_limits() {
    let s = preset("realistic.toml");
    assert_eq!(s.run.duration, 40.0);
    let m = run(&s).unwrap();
    show("realistic.toml", &m);
    let (_, f_max) = s.plant.rotor_force_range(&s.vehicle);
    assert_eq!(m.rows, 40_000);
    assert!(m.position_rms_tracking.unwrap() <= 0.05, "{m:?}");
    assert!(m.min_rotor_force >= 0.0, "{}", m.min_rotor_force);
    assert!(
        m.max_rotor_force <= f_max,
        "{} > {f_max}",
        m.max_rotor_force
    );
    assert!(
        m.peak_tilt.to_degrees() <= 35.0,
        "{}",
        m.peak_tilt.to_degrees()
    );
    assert!(m.min_tree_distance.unwrap() > s.vehicle.arm_length);
    // After the take-off the reference is the paper's slalom itself: the errors above are
    // against eq. (45).
    let sim = ClosedLoop::new(&s).unwrap();
    let end = sim.planner().takeoff().unwrap().end();
    assert!(end <= 5.0);
    for k in [(end / 1e-3).round() as u64, 5000, 12_345, 39_999] {
        assert_eq!(
            sim.planner().sample(k, 1e-3),
            sim.planner().slalom().sample(k, 1e-3)
        );
    }
    // The start is within thrust and tilt limits by the planner's own check.
    let check = sim.planner().takeoff_check().unwrap();
    assert!(check.thrust_ratio < 1.0 && check.max_tilt_deg < s.controller.max_tilt_deg);
}

/// With a 3 m/s steady wind plus Dryden gusts the vehicle stays within 20 cm of the reference
/// over the whole run and clears every tree, for the preset and for other wind directions and
/// gust seeds.
#[test]
fn with_wind_and_gusts_it_stays_within_20_cm_and_clears_every_tree() {
    let base = preset("realistic-wind.toml");
    let speed = |w: &[f64; 3]| (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
    assert!((speed(&base.plant.wind.steady) - 3.0).abs() < 1e-12);
    assert!(base.plant.wind.has_gusts());
    let (_, f_max) = base.plant.rotor_force_range(&base.vehicle);
    let required = base.vehicle.arm_length + base.planner.clearance_margin;
    let mut worst: f64 = 0.0;
    for (i, heading_deg) in [90.0f64, 0.0, 45.0, 135.0, 180.0, 270.0]
        .into_iter()
        .enumerate()
    {
        for seed in [1u64, 2, 3] {
            let mut s = base.clone();
            if i > 0 {
                let h = heading_deg.to_radians();
                s.plant.wind.steady = [3.0 * h.cos(), 3.0 * h.sin(), 0.0];
            }
            s.plant.wind.seed = seed;
            let m = run(&s).unwrap();
            if i == 0 && seed == 1 {
                show("realistic-wind.toml", &m);
                assert_eq!(s, base, "heading 90 degrees, seed 1 is the preset");
            }
            let label = format!("wind from heading {heading_deg} deg, seed {seed}");
            assert!(m.position_max <= 0.20, "{label}: {} m", m.position_max);
            assert!(m.position_rms_tracking.unwrap() <= 0.05, "{label}");
            assert!(m.min_tree_distance.unwrap() >= required, "{label}");
            assert!(
                m.min_rotor_force >= 0.0 && m.max_rotor_force <= f_max,
                "{label}"
            );
            assert!(m.peak_tilt.to_degrees() <= 35.0, "{label}");
            worst = worst.max(m.position_max);
        }
    }
    println!(
        "worst |p - p_ref| over 18 wind runs: {:.2} cm",
        100.0 * worst
    );
}

/// Noise on the state the controller sees (the log keeps the truth): the limits still hold.
#[test]
fn with_state_noise_the_limits_still_hold() {
    let mut s = preset("realistic-wind.toml");
    let n = &mut s.plant.state_noise;
    n.position_std = 0.002;
    n.velocity_std = 0.01;
    n.angle_std = 0.002;
    n.rate_std = 0.01;
    let m = run(&s).unwrap();
    show("realistic-wind.toml + state noise", &m);
    let (_, f_max) = s.plant.rotor_force_range(&s.vehicle);
    assert!(m.position_rms_tracking.unwrap() <= 0.05);
    assert!(m.position_max <= 0.20);
    assert!(m.min_rotor_force >= 0.0 && m.max_rotor_force <= f_max);
    assert!(m.peak_tilt.to_degrees() <= 35.0);
    // The controller really saw another state than the truth.
    let sim = ClosedLoop::new(&s).unwrap();
    assert_ne!(sim.plant().measured_sample(), sim.plant().sample());
    assert_eq!(sim.plant().measured_sample(), sim.plant().measured_sample());
    // Without noise the measured state is the state.
    let sim = ClosedLoop::new(&preset("realistic-wind.toml")).unwrap();
    assert_eq!(sim.plant().measured_sample(), sim.plant().sample());
}

/// The margin of the paper's gains against the motor lag (docs/ACTUATORS.md): the preset's
/// 20 ms flies; 30 ms still flies; 50 ms diverges (the sweep in the docs: from 40 ms).
#[test]
fn motor_lag_margin_of_the_paper_gains() {
    for (tau, flies) in [(0.02, true), (0.03, true), (0.05, false)] {
        let mut s = preset("realistic.toml");
        s.plant.motor_time_constant = tau;
        let ok = match run(&s) {
            Ok(m) => m.position_max_tracking.unwrap() < 0.2,
            Err(SimError::Plant(_)) => false,
            Err(e) => panic!("{e}"),
        };
        assert_eq!(ok, flies, "tau = {tau} s");
    }
}

/// Time of one controller step of the realistic preset (allocation and integral action on), at
/// the state of t = 5 s. Not a benchmark: run it alone with
/// `cargo test --release -p sim --test realistic -- --ignored --nocapture`.
#[test]
#[ignore]
fn realistic_controller_step_time() {
    for name in ["realistic.toml", "paper"] {
        let s = if name == "paper" {
            Scenario::paper()
        } else {
            preset(name)
        };
        let mut sim = ClosedLoop::new(&s).unwrap();
        let dt = s.plant.dt;
        for _ in 0..5000 {
            sim.tick().unwrap();
        }
        let state = sim.plant().measured_sample();
        let reference = sim.planner().sample(5000, dt);
        let n = 2_000_000;
        let mut best = f64::INFINITY;
        for _ in 0..5 {
            let mut c = sim.controller().clone();
            let t0 = std::time::Instant::now();
            for _ in 0..n {
                std::hint::black_box(c.compute(
                    std::hint::black_box(&state),
                    std::hint::black_box(&reference),
                ));
            }
            best = best.min(t0.elapsed().as_secs_f64() / n as f64);
        }
        println!(
            "{name}: controller step {:.1} ns (best of 5 x {n})",
            best * 1e9
        );
    }
}

/// One row of the comparison table in docs/ACTUATORS.md.
fn table_row(label: &str, s: &Scenario) -> String {
    const TOL: f64 = plant::metrics::SATURATION_TOLERANCE;
    // The realistic preset's box (T/W = 2), for every row: for the paper's ideal rotors it is
    // the time a real vehicle would saturate.
    let realistic = preset("realistic.toml");
    let (f_min, f_max) = realistic.plant.rotor_force_range(&realistic.vehicle);
    let c = s.vehicle.yaw_moment_ratio();
    let dt = s.plant.dt;
    let mut outside_box = 0.0;
    let m = ClosedLoop::new(s)
        .unwrap()
        .run(|v| {
            let f = plant::dynamics::inputs_to_forces(&v.command.u, c);
            if f.iter().any(|f| *f <= f_min + TOL || *f >= f_max - TOL) {
                outside_box += dt;
            }
        })
        .unwrap();
    let settle = |ch: &plant::metrics::Channel| {
        ch.settle_time
            .map_or_else(|| "never".to_string(), |t| format!("{t:.2}"))
    };
    let len = |x: f64| {
        if x >= 1.0 {
            format!("{x:.1} m")
        } else if x >= 1e-3 {
            format!("{:.2} cm", 100.0 * x)
        } else {
            format!("{x:.0e} m")
        }
    };
    format!(
        "| {label} | {} / {} / {} | {} | {} | {} | {:.1} | {:.1} ({:.2}) | {:.3} | {:.3} | {:.2} |",
        settle(&m.x),
        settle(&m.y),
        settle(&m.z),
        len(m.position_rms_tracking.unwrap()),
        len(m.position_max_tracking.unwrap()),
        len(m.position_max),
        m.peak_tilt.to_degrees(),
        m.peak_u1,
        m.peak_u1 / m.weight,
        outside_box,
        m.negative_rotor_time,
        m.min_tree_distance.unwrap(),
    )
}

/// Prints the comparison table of docs/ACTUATORS.md (markdown):
/// `cargo test --release -p sim --test realistic -- --ignored --nocapture comparison_table`
#[test]
#[ignore]
fn comparison_table() {
    let realistic = preset("realistic.toml");
    let windy = preset("realistic-wind.toml");
    let mut paper_wind = Scenario::paper();
    paper_wind.plant.wind = windy.plant.wind.clone();
    let mut noisy = windy.clone();
    noisy.plant.state_noise.position_std = 0.002;
    noisy.plant.state_noise.velocity_std = 0.01;
    noisy.plant.state_noise.angle_std = 0.002;
    noisy.plant.state_noise.rate_std = 0.01;
    let mut takeoff_only = paper_design_on(realistic.clone());
    takeoff_only.planner.start = StartMode::Takeoff;
    let mut step_start = realistic.clone();
    step_start.planner.start = StartMode::Step;
    let mut step_freeze = step_start.clone();
    step_freeze.controller.integral_freeze = true;
    let mut no_integral = realistic.clone();
    no_integral.controller.integral_gains = [0.0; 3];
    println!(
        "| run | settle x / y / z (s) | RMS after 5 s | max after 5 s | max over the run | \
         peak tilt (deg) | peak u1 asked, N (x m g) | at/beyond [0, F_max] (s) | F_i < 0 asked (s) | \
         closest tree (m) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for (label, s) in [
        ("paper.toml (ideal rotors)", Scenario::paper()),
        ("paper.toml + the wind of realistic-wind.toml", paper_wind),
        (
            "printed design, step start, realistic vehicle",
            paper_design_on(realistic.clone()),
        ),
        (
            "printed design, step start, realistic vehicle + wind",
            paper_design_on(windy.clone()),
        ),
        ("**realistic.toml**", realistic.clone()),
        ("**realistic-wind.toml**", windy.clone()),
        ("realistic-wind.toml + state noise", noisy),
        ("ablation: printed law, take-off start", takeoff_only),
        ("ablation: realistic.toml without integral", no_integral),
        ("ablation: realistic.toml with the step start", step_start),
        ("ablation: same, integral_freeze = true", step_freeze),
    ] {
        println!("{}", table_row(label, &s));
    }
    let sim = ClosedLoop::new(&realistic).unwrap();
    println!(
        "\ntake-off check: {:?}",
        sim.planner().takeoff_check().unwrap()
    );
    println!("\nintegral gain sweep (k_i on x, y, z):");
    for ki in [0.0, 1.0, 2.0, 3.0, 5.0] {
        for (name, base) in [
            ("realistic.toml", &realistic),
            ("realistic-wind.toml", &windy),
        ] {
            let mut s = base.clone();
            s.controller.integral_gains = [ki; 3];
            println!("{}", table_row(&format!("{name}, k_i = {ki}"), &s));
            s.planner.start = StartMode::Step;
            println!(
                "{}",
                table_row(&format!("{name}, k_i = {ki}, step start"), &s)
            );
        }
    }
    println!("\nmotor lag sweep (realistic.toml):");
    for tau in [0.0, 0.01, 0.02, 0.03, 0.035, 0.04, 0.045, 0.05] {
        let mut s = realistic.clone();
        s.plant.motor_time_constant = tau;
        println!("{}", table_row(&format!("tau = {tau} s"), &s));
    }
}

/// Which state noise moves the commands: the standard deviation of u1..u4 over t >= 10 s and the
/// mean yaw error, one noise component at a time (realistic.toml), and the yaw error with the
/// full noise without motor lag.
/// `cargo test --release -p sim --test realistic -- --ignored --nocapture noise_sensitivity`
#[test]
#[ignore]
fn noise_sensitivity() {
    let stats = |s: &Scenario| {
        let mut n = 0.0;
        let mut sum = [0.0; 5];
        let mut sq = [0.0; 4];
        ClosedLoop::new(s)
            .unwrap()
            .run(|v| {
                if v.row.t >= 10.0 {
                    n += 1.0;
                    for i in 0..4 {
                        sum[i] += v.row.u[i];
                        sq[i] += v.row.u[i] * v.row.u[i];
                    }
                    sum[4] += v.row.euler[2] - v.row.reference[3];
                }
            })
            .unwrap();
        let std: Vec<String> = (0..4)
            .map(|i| format!("{:.3}", (sq[i] / n - (sum[i] / n).powi(2)).max(0.0).sqrt()))
            .collect();
        format!(
            "std(u1..u4) = {}; mean psi error {:.4} rad",
            std.join(", "),
            sum[4] / n
        )
    };
    let base = preset("realistic.toml");
    println!("no noise: {}", stats(&base));
    for (name, value) in [
        ("position_std", 0.002),
        ("velocity_std", 0.01),
        ("angle_std", 0.002),
        ("rate_std", 0.01),
    ] {
        let mut s = base.clone();
        let n = &mut s.plant.state_noise;
        match name {
            "position_std" => n.position_std = value,
            "velocity_std" => n.velocity_std = value,
            "angle_std" => n.angle_std = value,
            _ => n.rate_std = value,
        }
        println!("{name} = {value}: {}", stats(&s));
    }
    let mut all = base.clone();
    all.plant.state_noise.position_std = 0.002;
    all.plant.state_noise.velocity_std = 0.01;
    all.plant.state_noise.angle_std = 0.002;
    all.plant.state_noise.rate_std = 0.01;
    println!("all four: {}", stats(&all));
    all.plant.motor_time_constant = 0.0;
    println!("all four, no motor lag: {}", stats(&all));
}
