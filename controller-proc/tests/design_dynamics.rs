//! With model (8) itself as the plant, each subsystem's error must follow its designed linear
//! dynamics: (14) for altitude, (25)-(26) and (31) for x-theta, their twins (35)-(37) for y-phi,
//! and (42) for yaw. The controller is evaluated continuously (inside every RK4 stage), so the
//! only deviation is the integrator's own error.

use controller::model::{self, body_rates, DesignState};
use controller::{Backstepping, ControlLaw};
use nalgebra::{Matrix2, Vector2};
use shared_types::config::{ControllerConfig, VehicleParams};
use shared_types::{Header, ReferenceSample, VehicleState};

const ROTORS: [f64; 4] = [520.0, 500.0, 510.0, 505.0];

fn wp() -> f64 {
    ROTORS[0] - ROTORS[1] + ROTORS[2] - ROTORS[3]
}

/// A smooth reference with closed-form derivatives up to snap.
fn reference(t: f64) -> ReferenceSample {
    let w = 0.8;
    let a = 1.5;
    let (s, c) = (w * t).sin_cos();
    let (sz, cz) = t.sin_cos();
    let (sp, cp) = (0.5 * t).sin_cos();
    ReferenceSample {
        header: Header::default(),
        position: [0.5 * t, a * s, 1.0 + 0.2 * sz],
        velocity: [0.5, a * w * c, 0.2 * cz],
        acceleration: [0.0, -a * w * w * s, -0.2 * sz],
        jerk: [0.0, -a * w.powi(3) * c, -0.2 * cz],
        snap: [0.0, a * w.powi(4) * s, 0.2 * sz],
        psi: [0.3 * sp, 0.15 * cp, -0.075 * sp],
    }
}

fn to_sample(s: &DesignState) -> VehicleState {
    let euler = [s[6], s[7], s[8]];
    VehicleState {
        header: Header::default(),
        position: [s[0], s[1], s[2]],
        velocity: [s[3], s[4], s[5]],
        euler,
        body_rates: body_rates(&euler, &[s[9], s[10], s[11]]),
        rotor_speeds: ROTORS,
    }
}

fn closed_loop(ctrl: &mut Backstepping, s: &DesignState, t: f64, v: &VehicleParams) -> DesignState {
    let out = ctrl.compute(&to_sample(s), &reference(t));
    assert_eq!(
        out.saturation, 0,
        "the test must stay inside the law's domain"
    );
    model::derivative(v, s, &out.u, wp())
}

fn rk4(ctrl: &mut Backstepping, s: &DesignState, t: f64, h: f64, v: &VehicleParams) -> DesignState {
    let add = |a: &DesignState, b: &DesignState, k: f64| {
        let mut o = *a;
        for i in 0..12 {
            o[i] += k * b[i];
        }
        o
    };
    let k1 = closed_loop(ctrl, s, t, v);
    let k2 = closed_loop(ctrl, &add(s, &k1, h / 2.0), t + h / 2.0, v);
    let k3 = closed_loop(ctrl, &add(s, &k2, h / 2.0), t + h / 2.0, v);
    let k4 = closed_loop(ctrl, &add(s, &k3, h), t + h, v);
    let mut o = *s;
    for i in 0..12 {
        o[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    o
}

fn start() -> DesignState {
    [
        0.3, -0.2, 0.8, 0.1, 0.0, -0.1, 0.05, -0.04, 0.1, 0.1, -0.1, 0.05,
    ]
}

fn setup() -> (VehicleParams, ControllerConfig, Backstepping) {
    let v = VehicleParams::default();
    let g = ControllerConfig::default();
    let c = Backstepping::new(&v, &g, 1e-3).unwrap();
    (v, g, c)
}

#[test]
fn error_derivatives_equal_the_designed_linear_dynamics_at_any_state() {
    let (v, g, mut ctrl) = setup();
    let h = 1e-6;
    for (i, t) in [0.0, 0.7, 2.3].into_iter().enumerate() {
        let mut s = start();
        s[6] += 0.03 * i as f64;
        s[10] -= 0.2 * i as f64;
        let out = ctrl.compute(&to_sample(&s), &reference(t));
        let e = *ctrl.errors();
        let f = model::derivative(&v, &s, &out.u, wp());
        let at = |sign: f64, ctrl: &mut Backstepping| {
            let mut p = s;
            for j in 0..12 {
                p[j] += sign * h * f[j];
            }
            ctrl.compute(&to_sample(&p), &reference(t + sign * h));
            *ctrl.errors()
        };
        let (ep, em) = (at(1.0, &mut ctrl), at(-1.0, &mut ctrl));
        let d = |a: [f64; 2], b: [f64; 2]| [(a[0] - b[0]) / (2.0 * h), (a[1] - b[1]) / (2.0 * h)];
        let close = |what: &str, got: f64, want: f64| {
            assert!(
                (got - want).abs() <= 1e-6 * want.abs().max(1.0),
                "{what} at t={t}: d/dt = {got}, designed {want}"
            );
        };
        // eq. (14).
        let dz = d(ep.z, em.z);
        close("e_z1 (14)", dz[0], -g.kz1 * e.z[0] + e.z[1]);
        close("e_z2 (14)", dz[1], -g.k3 * e.z[0] - g.k4 * e.z[1]);
        // eqs. (20), (25), (26), (31).
        let (c_phi, c_theta, c_psi) = (s[6].cos(), s[7].cos(), s[8].cos());
        let u1 = out.u[0];
        let dx = d(ep.x, em.x);
        close("e_x1 (20)", dx[0], -g.kx1 * e.x[0] + e.x[1]);
        close(
            "e_x2 (25)",
            dx[1],
            -g.kx2 * e.x[1] + c_phi * c_psi * u1 / v.mass * e.theta[0],
        );
        let dth = d(ep.theta, em.theta);
        close(
            "e_theta1 (26)",
            dth[0],
            -g.ktheta1 * e.theta[0] + c_theta * e.theta[1],
        );
        close("e_theta2 (31)", dth[1], -g.ktheta2 * e.theta[1]);
        // eqs. (33)-(37).
        let dy = d(ep.y, em.y);
        close("e_y1 (33)", dy[0], -g.ky1 * e.y[0] + e.y[1]);
        close(
            "e_y2 (34)",
            dy[1],
            -g.ky2 * e.y[1] - c_psi * u1 / v.mass * e.phi[0],
        );
        let dph = d(ep.phi, em.phi);
        close(
            "e_phi1 (35)",
            dph[0],
            -g.kphi1 * e.phi[0] + c_phi * e.phi[1],
        );
        close("e_phi2 (37)", dph[1], -g.kphi2 * e.phi[1]);
        // eq. (42).
        let dps = d(ep.psi, em.psi);
        close("e_psi1 (42)", dps[0], -g.kpsi1 * e.psi[0] + e.psi[1]);
        close("e_psi2 (42)", dps[1], -g.kpsi2 * e.psi[1]);
    }
}

#[test]
fn errors_follow_eqs_14_31_42_along_a_run_and_v_z_decreases() {
    let (v, g, mut ctrl) = setup();
    let h = 1e-4;
    let mut s = start();
    ctrl.compute(&to_sample(&s), &reference(0.0));
    let e0 = *ctrl.errors();
    let az = Matrix2::new(-g.kz1, 1.0, -g.k3, -g.k4);
    let apsi = Matrix2::new(-g.kpsi1, 1.0, 0.0, -g.kpsi2);
    let ez0 = Vector2::new(e0.z[0], e0.z[1]);
    let epsi0 = Vector2::new(e0.psi[0], e0.psi[1]);
    let mut last_vz = f64::INFINITY;
    let mut worst: f64 = 0.0;
    for k in 1..=20_000 {
        let t0 = (k - 1) as f64 * h;
        s = rk4(&mut ctrl, &s, t0, h, &v);
        let t = k as f64 * h;
        let out = ctrl.compute(&to_sample(&s), &reference(t));
        let e = *ctrl.errors();
        let ez = (az * t).exp() * ez0;
        let epsi = (apsi * t).exp() * epsi0;
        let checks = [
            (e.z[0], ez[0]),
            (e.z[1], ez[1]),
            (e.theta[1], e0.theta[1] * (-g.ktheta2 * t).exp()),
            (e.phi[1], e0.phi[1] * (-g.kphi2 * t).exp()),
            (e.psi[0], epsi[0]),
            (e.psi[1], epsi[1]),
        ];
        for (i, (got, want)) in checks.iter().enumerate() {
            worst = worst.max((got - want).abs());
            assert!(
                (got - want).abs() < 1e-6,
                "check {i} at t={t}: {got} vs {want}"
            );
        }
        // eqs. (15)-(18): V_z decreases along the run.
        let vz = out.lyapunov[0];
        assert!(vz <= last_vz + 1e-15, "V_z rose at t={t}: {vz} > {last_vz}");
        last_vz = vz;
    }
    assert!(worst > 0.0);
    // The run is not trivial: the errors started away from zero.
    assert!(e0.z[0].abs() > 0.1 && e0.theta[1].abs() > 1e-3 && e0.psi[0].abs() > 0.05);
}

#[test]
fn analytic_derivatives_of_the_virtual_controls_match_central_differences() {
    let (v, _g, mut ctrl) = setup();
    let h = 1e-6;
    let s = start();
    let t = 1.1;
    let out = ctrl.compute(&to_sample(&s), &reference(t));
    let e = *ctrl.errors();
    let f = model::derivative(&v, &s, &out.u, wp());
    let mut at = |sign: f64| {
        let mut p = s;
        for j in 0..12 {
            p[j] += sign * h * f[j];
        }
        ctrl.compute(&to_sample(&p), &reference(t + sign * h));
        *ctrl.errors()
    };
    let (ep, em) = (at(1.0), at(-1.0));
    let cd = |a: f64, b: f64| (a - b) / (2.0 * h);
    let close = |what: &str, got: f64, want: f64| {
        assert!(
            (got - want).abs() <= 1e-6 * want.abs().max(1.0),
            "{what}: {got} vs {want}"
        );
    };
    close(
        "s_theta_ref_dot",
        e.s_theta_ref[1],
        cd(ep.s_theta_ref[0], em.s_theta_ref[0]),
    );
    close(
        "s_theta_ref_ddot",
        e.s_theta_ref[2],
        cd(ep.s_theta_ref[1], em.s_theta_ref[1]),
    );
    close(
        "s_phi_ref_dot",
        e.s_phi_ref[1],
        cd(ep.s_phi_ref[0], em.s_phi_ref[0]),
    );
    close(
        "s_phi_ref_ddot",
        e.s_phi_ref[2],
        cd(ep.s_phi_ref[1], em.s_phi_ref[1]),
    );
    close(
        "omega_theta_ref_dot",
        e.omega_theta_ref[1],
        cd(ep.omega_theta_ref[0], em.omega_theta_ref[0]),
    );
    close(
        "omega_phi_ref_dot",
        e.omega_phi_ref[1],
        cd(ep.omega_phi_ref[0], em.omega_phi_ref[0]),
    );
    assert!(e.s_phi_ref[2].abs() > 1e-3, "non-trivial point");
}
