//! The paper's slalom flown on the estimate (`[estimator] controller_input = "estimate"`):
//! the controller is given what the error-state EKF fuses from the vehicle's own sensors
//! (docs/SENSORS.md), not the true state.

use shared_types::config::{ControllerInput, Scenario};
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
