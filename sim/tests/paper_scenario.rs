//! The paper's scenario (Section 5) on the full Newton-Euler plant with ideal actuators.

use shared_types::config::{DerivativeMode, PsiMode, Scenario};
use sim::{ClosedLoop, SimError};

fn run(s: &Scenario) -> Result<plant::metrics::Metrics, SimError> {
    ClosedLoop::new(s)?.run(|_| {})
}

#[test]
fn x_y_z_settle_faster_than_the_paper_claims() {
    let m = run(&Scenario::paper()).unwrap();
    let settle = |c: &plant::metrics::Channel| c.settle_time.expect("settles");
    // The paper claims about 3 s for x and 6 s for y; its gains give about 0.6 s and 1.3 s
    // (5 cm band). The outer-loop poles -k1 = -5, -k2 = -2 set time constants 0.2 s and 0.5 s.
    assert!(
        (0.55..0.70).contains(&settle(&m.x)),
        "x settles at {}",
        settle(&m.x)
    );
    assert!(
        (1.15..1.40).contains(&settle(&m.y)),
        "y settles at {}",
        settle(&m.y)
    );
    assert!(settle(&m.z) < 2.5, "z settles at {}", settle(&m.z));
    assert!(settle(&m.psi) < 0.2);
    // After 10 s the tracking is exact to the integrator's error.
    for c in [&m.x, &m.y, &m.z] {
        assert!(c.rms_steady.unwrap() < 1e-6, "{c:?}");
    }
    // The first command: u1 = m (g + k3 + k4 k_z1) = 19.3 weights at t = 0.
    assert!((m.peak_u1 / m.weight - 19.35).abs() < 0.01 && m.peak_u1_time == 0.0);
}

#[test]
fn finite_difference_derivative_works_at_psi_0_and_diverges_near_1_rad() {
    let mut s = Scenario::paper();
    s.controller.derivative = DerivativeMode::FiniteDifference;
    s.run.duration = 20.0;
    let m = run(&s).unwrap();
    assert!(
        m.y.settle_time.is_some() && m.y.rms_steady.unwrap() < 1e-3,
        "{:?}",
        m.y
    );

    // errata C12: with a constant psi_ref of 1 rad, the 1 kHz finite difference diverges ...
    s.planner.psi_constant = 1.0;
    let diverged = match run(&s) {
        Err(SimError::Plant(_)) => true,
        Ok(m) => m.y.settle_time.is_none(),
        Err(e) => panic!("{e}"),
    };
    assert!(
        diverged,
        "the finite-difference loop should diverge at psi_ref = 1 rad"
    );
    // ... while the exact analytic derivative is stable there and on the path tangent.
    s.controller.derivative = DerivativeMode::Analytic;
    let m = run(&s).unwrap();
    assert!(m.y.rms_steady.unwrap() < 1e-5, "{:?}", m.y);
    s.planner.psi_mode = PsiMode::PathTangent;
    let m = run(&s).unwrap();
    assert!(m.y.rms_steady.unwrap() < 1e-3, "{:?}", m.y);
}
