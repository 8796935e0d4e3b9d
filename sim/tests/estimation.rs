//! The paper's slalom flown on the estimate (`[estimator] controller_input = "estimate"`):
//! the controller is given what the error-state EKF fuses from the vehicle's own sensors
//! (docs/SENSORS.md), not the true state.

use shared_types::config::{ControllerInput, Scenario};
use shared_types::report::estimator::{Outcomes, SensorHealth, SourceState};
use sim::ClosedLoop;
use std::path::Path;

fn preset(name: &str) -> Scenario {
    Scenario::load(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../scenarios")
            .join(name),
    )
    .unwrap()
}

struct Flight {
    metrics: plant::metrics::Metrics,
    estimation: shared_types::report::estimator::Estimation,
    failsafe_trips: u64,
}

fn fly(s: &Scenario) -> Flight {
    let mut sim = ClosedLoop::new(s).unwrap();
    let metrics = sim.run(|_| {}).unwrap();
    Flight {
        metrics,
        estimation: sim.estimation(0).expect("an estimator"),
        failsafe_trips: sim.plant_node().failsafe_counts().trips,
    }
}

fn tracking(m: &plant::metrics::Metrics) -> f64 {
    m.position_rms_tracking.expect("a tracking window")
}

#[test]
fn on_motion_capture_the_slalom_tracks_within_2_cm_of_the_truth_fed_run() {
    let truth_fed = ClosedLoop::new(&Scenario::paper())
        .unwrap()
        .run(|_| {})
        .unwrap();
    let f = fly(&preset("mocap.toml"));
    let (a, b) = (tracking(&f.metrics), tracking(&truth_fed));
    eprintln!(
        "mocap: tracking RMS {a:.4} m (truth-fed {b:.4} m), {:?}",
        f.estimation
    );
    assert!(
        (a - b).abs() <= 0.02,
        "tracking RMS {a} m on the estimate, {b} m on the truth"
    );
    let attitude = f.estimation.attitude_rms_deg.unwrap();
    assert!(
        attitude <= 0.5,
        "attitude estimation error RMS {attitude} deg"
    );
    assert_eq!(f.failsafe_trips, 0);
}

/// GNSS beside a truth-fed controller (scenarios/gnss.toml with controller_input = "truth"):
/// the estimate stays within a few metres of the truth, the receiver's wandering error being
/// estimated as filter states from the pad's known position on.
#[test]
fn on_gnss_the_estimate_stays_within_metres_of_the_truth() {
    let mut s = preset("gnss.toml");
    s.estimator.controller_input = ControllerInput::Truth;
    let f = fly(&s);
    let e = f.estimation;
    eprintln!("gnss beside the truth: {e:?}");
    let (p, a) = (e.position_rms_m.unwrap(), e.attitude_rms_deg.unwrap());
    assert!(p <= 3.0, "position estimation error RMS {p} m");
    assert!(a <= 3.0, "attitude estimation error RMS {a} deg");
    assert_eq!(f.failsafe_trips, 0);
}

/// The GNSS preset as it stands (scenarios/gnss.toml): the slalom flown on the estimate
/// within 1 m RMS of the reference after 5 s, no failsafe. The error left is the receiver's
/// own wander (of this seed's realisation: docs/SENSORS.md), not the loop's.
#[test]
fn on_gnss_the_slalom_flown_on_the_estimate_tracks_within_1_m() {
    let s = preset("gnss.toml");
    assert_eq!(s.estimator.controller_input, ControllerInput::Estimate);
    let f = fly(&s);
    let rms = tracking(&f.metrics);
    eprintln!(
        "gnss on the estimate: tracking RMS {rms:.3} m, max {:?} m, {:?}",
        f.metrics.position_max_tracking, f.estimation
    );
    assert!(rms <= 1.0, "tracking RMS {rms} m on the GNSS estimate");
    assert_eq!(f.failsafe_trips, 0);
}

/// A 5 s loss of the fix (from t = 15 s): the filter dead-reckons on the IMU, its position
/// uncertainty grows, the slalom goes on on the estimate without a failsafe, and the fixes
/// pull the estimate back when they return.
#[test]
fn a_5_s_fix_outage_is_dead_reckoned_and_recovered() {
    let mut s = preset("mocap.toml");
    s.sensors.fix.outage = [15.0, 5.0];
    let mut sim = ClosedLoop::new(&s).unwrap();
    let (mut before, mut worst, mut last, mut after) = (None, 0.0f64, None, None);
    while !sim.done() {
        sim.advance().unwrap();
        let r = sim.estimation_row(0).unwrap();
        let error = r.position_error.iter().map(|e| e * e).sum::<f64>().sqrt();
        let sigma = r.position_sigma[0];
        let ms = (r.t * 1000.0).round() as u64;
        match ms {
            14_990 => before = Some((error, sigma)),
            15_000..=19_999 => worst = worst.max(error),
            _ => {}
        }
        if ms == 19_990 {
            last = Some((error, sigma));
        }
        if ms == 25_000 {
            after = Some(error);
        }
    }
    let (before, last, after) = (before.unwrap(), last.unwrap(), after.unwrap());
    eprintln!("outage: before {before:?}, worst {worst:.4} m, at its end {last:?}, 5 s after {after:.5} m");
    assert!(
        last.1 > 20.0 * before.1,
        "the position uncertainty grows: {before:?} -> {last:?}"
    );
    assert!(worst < 2.0, "dead reckoning for 5 s: {worst} m");
    assert!(after < 0.01, "the fixes pull the estimate back: {after} m");
    assert_eq!(sim.plant_node().failsafe_counts().trips, 0);
}

/// Sensors and the estimator running beside a truth-fed controller change nothing of the
/// flight: every row is the paper run's, bit for bit.
#[test]
fn with_the_estimator_beside_a_truth_fed_controller_the_flight_is_bit_identical() {
    let mut s = preset("mocap.toml");
    s.estimator.controller_input = ControllerInput::Truth;
    s.run.duration = 10.0;
    let mut paper = Scenario::paper();
    paper.run.duration = 10.0;
    let mut a = ClosedLoop::new(&s).unwrap();
    let mut b = ClosedLoop::new(&paper).unwrap();
    while !b.done() {
        let (x, y) = (a.tick().unwrap(), b.tick().unwrap());
        assert_eq!(x.row, y.row);
        assert_eq!(x.command, y.command);
    }
    assert!(a.done());
    assert!(a.estimation(0).unwrap().rows > 0);
}

/// What a faulted flight on the estimate did, vehicle 0, tick by tick.
#[derive(Debug, Default)]
struct FaultFlight {
    /// Largest |p - p_ref| (truth) before the fault, during it and from its end on, m.
    tracking_before: f64,
    tracking_during: f64,
    tracking_after: f64,
    /// |p - p_ref| at the end of the run, m.
    tracking_end: f64,
    /// Largest attitude error (the rotation from the estimate to the truth) during the fault
    /// and after it, deg; and the largest yaw error during it, deg.
    attitude_during_deg: f64,
    attitude_after_deg: f64,
    yaw_during_deg: f64,
    /// First time (s) the IMU was taken as stuck.
    stuck_at: Option<f64>,
    /// The health states seen, in order of change (source, state, t).
    changes: Vec<(&'static str, SourceState, f64)>,
    health: Option<SensorHealth>,
    magnetometer: Outcomes,
    failsafe_trips: u64,
    attitude_rms_deg: f64,
}

fn fly_fault(s: &Scenario, window: (f64, f64)) -> FaultFlight {
    let mut sim = ClosedLoop::new(s).unwrap();
    let mut out = FaultFlight::default();
    let mut last = SensorHealth::default();
    while !sim.done() {
        sim.advance().unwrap();
        let truth = sim.states()[0];
        let reference = sim.references()[0];
        let t = truth.header.sim_time_ns as f64 * 1e-9;
        let tracking = (0..3)
            .map(|j| (truth.position[j] - reference.position[j]).powi(2))
            .sum::<f64>()
            .sqrt();
        let e = sim.estimator().unwrap();
        let est = e.filter(0).state();
        let attitude = e
            .filter(0)
            .errors(truth.position, truth.velocity, truth.euler)[2]
            .norm()
            .to_degrees();
        let yaw = estimator::eskf::wrap_pi(truth.euler[2] - est.euler()[2])
            .abs()
            .to_degrees();
        let (from, until) = window;
        if t >= 5.0 && t < from {
            out.tracking_before = out.tracking_before.max(tracking);
        } else if t >= from && t < until {
            out.tracking_during = out.tracking_during.max(tracking);
            out.attitude_during_deg = out.attitude_during_deg.max(attitude);
            out.yaw_during_deg = out.yaw_during_deg.max(yaw);
        } else if t >= until {
            out.tracking_after = out.tracking_after.max(tracking);
            out.attitude_after_deg = out.attitude_after_deg.max(attitude);
        }
        out.tracking_end = tracking;
        if out.stuck_at.is_none() && e.imu_stuck(0) {
            out.stuck_at = Some(t);
        }
        let h = *e.health(0);
        for (name, a, b) in [
            ("imu", last.imu, h.imu),
            ("barometer", last.barometer, h.barometer),
            ("magnetometer", last.magnetometer, h.magnetometer),
            ("fix", last.fix, h.fix),
        ] {
            if a.state != b.state {
                out.changes.push((name, b.state, t));
            }
        }
        last = h;
    }
    out.health = Some(last);
    out.magnetometer = sim.estimator().unwrap().fusions().magnetometer;
    out.failsafe_trips = sim.plant_node().failsafe_counts().trips;
    let e = sim.estimation(0).unwrap();
    out.attitude_rms_deg = e.attitude_rms_deg.unwrap();
    out
}

/// A 2 s stuck IMU from t = 15 s (scenarios/faults-imu.toml): the repeats are caught within
/// 20 ms, the filter coasts on the fixes and the magnetometer without a failsafe, and the
/// tracking comes back once the IMU reads again.
#[test]
fn a_2_s_stuck_imu_is_detected_within_20_ms_and_the_slalom_recovers() {
    let s = preset("faults-imu.toml");
    assert_eq!(s.sensors.imu.stuck, [15.0, 2.0]);
    let f = fly_fault(&s, (15.0, 17.0));
    eprintln!("stuck IMU: {f:#?}");
    let at = f.stuck_at.expect("the stuck IMU is detected");
    assert!((15.0..=15.020).contains(&at), "detected at {at} s");
    assert_eq!(f.failsafe_trips, 0);
    let h = f.health.unwrap();
    // 2 s at 1 kHz less the 5 samples it took to see the repeats (15.000-15.004 s).
    assert_eq!(h.imu_stuck_samples, 1996);
    assert!(f.changes.contains(&("imu", SourceState::Lost, at)));
    assert!(
        f.changes
            .iter()
            .any(|&(s, st, t)| s == "imu" && st == SourceState::Ok && (17.0..17.01).contains(&t)),
        "{:?}",
        f.changes
    );
    assert_eq!(h.imu.state, SourceState::Ok);
    // Measured (docs/SENSORS.md): 3.8 mm during the fault, 5.9 mm before and after it.
    assert!(f.tracking_during < 0.01, "{}", f.tracking_during);
    assert!(f.tracking_after < 0.01, "{}", f.tracking_after);
    assert!(f.attitude_during_deg < 1.0, "{}", f.attitude_during_deg);
}

/// A 20 uT disturbance for 5 s from t = 15 s (scenarios/faults-magnetometer.toml): every
/// disturbed reading is gated, the attitude stays within a bound, the magnetometer goes lost
/// and comes back to ok.
#[test]
fn a_20_ut_magnetometer_disturbance_is_gated_and_the_attitude_holds() {
    let s = preset("faults-magnetometer.toml");
    let d = s.sensors.magnetometer.disturbance;
    assert_eq!((d.start, d.duration), (15.0, 5.0));
    let f = fly_fault(&s, (15.0, 20.0));
    eprintln!("magnetometer disturbance: {f:#?}");
    assert_eq!(f.failsafe_trips, 0);
    // 5 s at 100 Hz, every reading gated (the undisturbed run gates 1 of 4000).
    assert!(f.magnetometer.gated >= 500, "{:?}", f.magnetometer);
    assert!(f.magnetometer.gated <= 502, "{:?}", f.magnetometer);
    // Measured: yaw error at most 0.28 deg, attitude 0.36 deg (undisturbed: 0.53 deg max).
    assert!(f.yaw_during_deg < 1.0, "{}", f.yaw_during_deg);
    assert!(f.attitude_during_deg < 1.0, "{}", f.attitude_during_deg);
    assert!(f.tracking_during < 0.01, "{}", f.tracking_during);
    let m: Vec<_> = f
        .changes
        .iter()
        .filter(|c| c.0 == "magnetometer" && c.2 < 25.0)
        .map(|c| (c.1, (c.2 * 100.0).round() / 100.0))
        .collect();
    assert_eq!(
        m,
        [
            (SourceState::Degraded, 15.0),
            (SourceState::Lost, 15.49),
            (SourceState::Degraded, 20.0),
            (SourceState::Ok, 20.99),
        ]
    );
}

/// Without a fault the mocap run is what it was (docs/SENSORS.md: tracking 0.38 cm RMS,
/// attitude 0.22 deg RMS), and its health shows only the IMU's clipping at the paper's step
/// start (degraded, then ok) and the one gated fix.
#[test]
fn without_faults_the_mocap_run_is_unchanged_and_healthy() {
    let s = preset("mocap.toml");
    let f = fly(&s);
    let rms = tracking(&f.metrics);
    assert!((rms - 0.003833449553).abs() < 1e-12, "{rms}");
    let a = f.estimation.attitude_rms_deg.unwrap();
    assert!((a - 0.222569980739).abs() < 1e-9, "{a}");
    let g = fly_fault(&s, (15.0, 17.0));
    let h = g.health.unwrap();
    assert_eq!(h.imu_stuck_samples, 0);
    assert_eq!((h.imu.to_degraded, h.imu.to_lost, h.imu.to_ok), (1, 0, 1));
    assert_eq!(h.barometer.to_degraded + h.barometer.to_lost, 0);
    assert_eq!((h.fix.to_degraded, h.fix.to_lost), (1, 0));
}
