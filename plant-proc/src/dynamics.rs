//! The Newton-Euler model of eqs. (1)-(6) (full M(alpha), not the small-angle identity).

use nalgebra::{Matrix3, Vector3};
use shared_types::config::{PlantConfig, RotorSpin, VehicleParams};

/// eq. (4) as corrected (errata E3): R(alpha) = Rz(psi) Ry(theta) Rx(phi), body -> earth.
pub fn rotation(euler: &[f64; 3]) -> Matrix3<f64> {
    let (sp, cp) = euler[0].sin_cos();
    let (st, ct) = euler[1].sin_cos();
    let (ss, cs) = euler[2].sin_cos();
    Matrix3::new(
        ct * cs,
        sp * st * cs - cp * ss,
        cp * st * cs + sp * ss,
        ct * ss,
        sp * st * ss + cp * cs,
        cp * st * ss - sp * cs,
        -st,
        sp * ct,
        cp * ct,
    )
}

/// eq. (5): M(alpha), alpha_dot = M(alpha) omega.
pub fn euler_rate_matrix(euler: &[f64; 3]) -> Matrix3<f64> {
    let (sp, cp) = euler[0].sin_cos();
    let (st, ct) = euler[1].sin_cos();
    let tt = st / ct;
    Matrix3::new(1.0, sp * tt, cp * tt, 0.0, cp, -sp, 0.0, sp / ct, cp / ct)
}

/// eq. (5) applied: the Euler-angle rates alpha_dot = M(alpha) omega of body rates omega.
pub fn euler_rates(euler: &[f64; 3], body_rates: &[f64; 3]) -> [f64; 3] {
    let r = euler_rate_matrix(euler) * Vector3::from(*body_rates);
    [r.x, r.y, r.z]
}

/// eq. (2): the skew matrix w~ with w~ a = w x a.
pub fn skew(w: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -w.z, w.y, w.z, 0.0, -w.x, -w.y, w.x, 0.0)
}

/// Rigid-body state of eq. (1): p, v (earth frame), alpha (ZYX Euler), omega (body rates),
/// plus the four rotor speeds (states of the motor lag, or set by the ideal actuators).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RigidState {
    pub position: [f64; 3],
    pub velocity: [f64; 3],
    pub euler: [f64; 3],
    pub body_rates: [f64; 3],
    pub rotor_speeds: [f64; 4],
}

/// Flat vector form of [`RigidState`] for the integrator.
pub type StateVector = [f64; 16];

impl RigidState {
    pub fn to_vector(&self) -> StateVector {
        let mut x = [0.0; 16];
        x[0..3].copy_from_slice(&self.position);
        x[3..6].copy_from_slice(&self.velocity);
        x[6..9].copy_from_slice(&self.euler);
        x[9..12].copy_from_slice(&self.body_rates);
        x[12..16].copy_from_slice(&self.rotor_speeds);
        x
    }

    pub fn from_vector(x: &StateVector) -> Self {
        Self {
            position: [x[0], x[1], x[2]],
            velocity: [x[3], x[4], x[5]],
            euler: [x[6], x[7], x[8]],
            body_rates: [x[9], x[10], x[11]],
            rotor_speeds: [x[12], x[13], x[14], x[15]],
        }
    }
}

/// Constant inputs over one integration step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepInputs {
    /// Rotor forces F_i = b w_i |w_i| when the rotor speeds are not states (ideal actuators).
    pub rotor_forces: [f64; 4],
    /// Commanded rotor speeds, the motor lag's set points.
    pub rotor_speed_commands: [f64; 4],
    /// F_d, earth frame, N.
    pub disturbance_force: [f64; 3],
    /// M_d, body frame, N m.
    pub disturbance_torque: [f64; 3],
    /// Wind velocity over the step, earth frame, m/s (acts through [`NewtonEuler::drag`]).
    pub wind_velocity: [f64; 3],
}

/// The vector field of eqs. (1)-(6).
#[derive(Debug, Clone)]
pub struct NewtonEuler {
    pub vehicle: VehicleParams,
    /// Motor lag time constant, s (0: the rotor speeds follow their commands at once).
    pub motor_time_constant: f64,
    pub gyroscopic: bool,
    pub rotor_spin: RotorSpin,
    pub ground: bool,
    /// Linear drag k_d, N s/m: F_d += k_d (v_wind - v) (0: no air, the paper).
    pub drag: f64,
    /// Height of the drag's centre of pressure above the centre of mass, m.
    pub torque_arm: f64,
    inertia: Vector3<f64>,
}

pub use shared_types::mixer::{forces_to_inputs, inputs_to_forces};

impl NewtonEuler {
    pub fn new(vehicle: &VehicleParams, cfg: &PlantConfig) -> Self {
        Self {
            vehicle: vehicle.clone(),
            motor_time_constant: cfg.motor_time_constant,
            gyroscopic: cfg.gyroscopic,
            rotor_spin: cfg.rotor_spin,
            ground: cfg.ground,
            drag: cfg.wind.drag,
            torque_arm: cfg.wind.torque_arm,
            inertia: Vector3::new(vehicle.jx, vehicle.jy, vehicle.jz),
        }
    }

    /// F_i for rotor speeds w_i: F_i = b w_i |w_i| (reversible ideal rotors keep the sign).
    pub fn rotor_force(&self, w: f64) -> f64 {
        self.vehicle.thrust_coefficient * w * w.abs()
    }

    /// dx/dt of eq. (1).
    pub fn derivative(&self, x: &StateVector, inp: &StepInputs) -> StateVector {
        let veh = &self.vehicle;
        let lagged = self.motor_time_constant > 0.0;
        let forces = if lagged {
            [
                self.rotor_force(x[12]),
                self.rotor_force(x[13]),
                self.rotor_force(x[14]),
                self.rotor_force(x[15]),
            ]
        } else {
            inp.rotor_forces
        };
        let u = forces_to_inputs(&forces, veh.yaw_moment_ratio());
        let euler = [x[6], x[7], x[8]];
        let v = Vector3::new(x[3], x[4], x[5]);
        let w = Vector3::new(x[9], x[10], x[11]);

        // Translation, eq. (1) with F_prop = (0, 0, u1) and F_grav = (0, 0, -m g).
        let r = rotation(&euler);
        let thrust = r.column(2) * u[0];
        let mut fd = Vector3::from(inp.disturbance_force);
        let mut md = Vector3::from(inp.disturbance_torque);
        if self.drag > 0.0 {
            // The air: F_drag = k_d (v_wind - v), acting at h e3 above the centre of mass.
            let f_drag = (Vector3::from(inp.wind_velocity) - v) * self.drag;
            fd += f_drag;
            if self.torque_arm != 0.0 {
                let fb = r.transpose() * f_drag;
                md += Vector3::new(-fb.y, fb.x, 0.0) * self.torque_arm;
            }
        }
        let mut acc = (thrust + fd) / veh.mass - Vector3::new(0.0, 0.0, veh.gravity);

        // Rotation, eq. (1): omega_dot = J^-1 (-w~ J w + tau_prop - tau_gyro + M_d).
        let jw = self.inertia.component_mul(&w);
        let tau_prop = Vector3::new(veh.arm_length * u[2], veh.arm_length * u[1], u[3]);
        // eq. (6) as corrected (errata E4): tau_gyro = J_p w_p w~ e3 = J_p w_p (q, -p, 0).
        let tau_gyro = if self.gyroscopic {
            let spin = match self.rotor_spin {
                RotorSpin::Paper => 1.0,
                RotorSpin::Reversed => -1.0,
            };
            let rotor_speeds = if lagged {
                [x[12], x[13], x[14], x[15]]
            } else {
                inp.rotor_speed_commands
            };
            let wp = spin * (rotor_speeds[0] - rotor_speeds[1] + rotor_speeds[2] - rotor_speeds[3]);
            veh.jp * wp * Vector3::new(w.y, -w.x, 0.0)
        } else {
            Vector3::zeros()
        };
        let mut w_dot = (-w.cross(&jw) + tau_prop - tau_gyro + md).component_div(&self.inertia);

        // The ground z = 0 carries the vehicle while thrust does not lift it.
        let mut v_out = v;
        if self.ground && x[2] <= 0.0 && acc.z <= 0.0 && v.z <= 0.0 {
            acc = Vector3::zeros();
            v_out = Vector3::zeros();
            w_dot = Vector3::zeros();
        }
        let alpha_dot = euler_rate_matrix(&euler) * w;

        let mut dx = [0.0; 16];
        dx[0..3].copy_from_slice(v_out.as_slice());
        dx[3..6].copy_from_slice(acc.as_slice());
        dx[6..9].copy_from_slice(alpha_dot.as_slice());
        dx[9..12].copy_from_slice(w_dot.as_slice());
        if lagged {
            for i in 0..4 {
                dx[12 + i] = (inp.rotor_speed_commands[i] - x[12 + i]) / self.motor_time_constant;
            }
        }
        dx
    }
}

/// One classical RK4 step of `dt` for dx/dt = f(x).
#[inline]
pub fn rk4<F: Fn(&StateVector) -> StateVector>(x: &StateVector, dt: f64, f: F) -> StateVector {
    let add = |a: &StateVector, b: &StateVector, k: f64| {
        let mut o = [0.0; 16];
        for i in 0..16 {
            o[i] = a[i] + k * b[i];
        }
        o
    };
    let k1 = f(x);
    let k2 = f(&add(x, &k1, dt / 2.0));
    let k3 = f(&add(x, &k2, dt / 2.0));
    let k4 = f(&add(x, &k3, dt));
    let mut o = [0.0; 16];
    for i in 0..16 {
        o[i] = x[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    o
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Vector3};

    fn free_body() -> NewtonEuler {
        let vehicle = VehicleParams {
            jx: 0.005,
            jy: 0.007,
            jz: 0.012,
            ..VehicleParams::default()
        };
        let cfg = PlantConfig {
            ground: false,
            gyroscopic: false,
            ..PlantConfig::default()
        };
        NewtonEuler::new(&vehicle, &cfg)
    }

    #[test]
    fn eq4_rotation_is_orthonormal_and_equals_rz_ry_rx() {
        for euler in [
            [0.3, -0.2, 1.1],
            [-1.0, 0.7, -2.5],
            [0.0, 0.0, 0.0],
            [2.0, -1.2, 3.0],
        ] {
            let r = rotation(&euler);
            assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-14);
            assert!((r.determinant() - 1.0).abs() < 1e-14);
            let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), euler[2]);
            let ry = Rotation3::from_axis_angle(&Vector3::y_axis(), euler[1]);
            let rx = Rotation3::from_axis_angle(&Vector3::x_axis(), euler[0]);
            let zyx = (rz * ry * rx).into_inner();
            assert!((r - zyx).norm() < 1e-14, "{r} vs {zyx}");
        }
    }

    #[test]
    fn eq5_maps_body_rates_to_euler_rates() {
        // Along alpha_dot = M(alpha) omega, the rotation must move as R_dot = R w~ (eq. (2)).
        let h = 1e-6;
        for (euler, w) in [
            ([0.3, -0.2, 1.1], Vector3::new(0.5, -1.0, 2.0)),
            ([-0.9, 1.2, -2.0], Vector3::new(-2.0, 0.3, 0.7)),
        ] {
            let rate = euler_rate_matrix(&euler) * w;
            let plus = [
                euler[0] + h * rate.x,
                euler[1] + h * rate.y,
                euler[2] + h * rate.z,
            ];
            let minus = [
                euler[0] - h * rate.x,
                euler[1] - h * rate.y,
                euler[2] - h * rate.z,
            ];
            let r_dot = (rotation(&plus) - rotation(&minus)) / (2.0 * h);
            let expected = rotation(&euler) * skew(&w);
            assert!((r_dot - expected).norm() < 1e-8, "{r_dot} vs {expected}");
        }
    }

    /// The air: hovering in a wind w, the drag k_d (w - v) pushes the vehicle along w, and acting
    /// h above the centre of mass it pitches the nose into a wind along +x: M_d = h e3 x F_b.
    #[test]
    fn drag_force_and_its_torque() {
        let vehicle = VehicleParams::default();
        let mut cfg = PlantConfig {
            ground: false,
            ..PlantConfig::default()
        };
        cfg.wind.drag = 0.35;
        cfg.wind.torque_arm = 0.05;
        let model = NewtonEuler::new(&vehicle, &cfg);
        let hover = vehicle.mass * vehicle.gravity / 4.0;
        let inp = StepInputs {
            rotor_forces: [hover; 4],
            wind_velocity: [3.0, 0.0, 0.0],
            ..StepInputs::default()
        };
        let mut x = RigidState::default().to_vector();
        x[2] = 1.0;
        x[3] = 1.0; // v_x = 1 m/s: relative air speed 2 m/s
        let dx = model.derivative(&x, &inp);
        assert!(
            (dx[3] - 0.35 * 2.0 / vehicle.mass).abs() < 1e-12,
            "{}",
            dx[3]
        );
        assert!(dx[4].abs() < 1e-15 && dx[5].abs() < 1e-12);
        // (0, 0, h) x (F, 0, 0) = (0, h F, 0): a pitch torque.
        assert!(
            (dx[10] - 0.05 * 0.35 * 2.0 / vehicle.jy).abs() < 1e-12,
            "{}",
            dx[10]
        );
        assert!(dx[9].abs() < 1e-15 && dx[11].abs() < 1e-15);
        // No drag: the wind does nothing.
        let still = NewtonEuler::new(
            &vehicle,
            &PlantConfig {
                ground: false,
                ..PlantConfig::default()
            },
        );
        assert_eq!(still.derivative(&x, &inp)[3], 0.0);
    }

    #[test]
    fn torque_free_spin_conserves_angular_momentum() {
        let model = free_body();
        let j = Vector3::new(0.005, 0.007, 0.012);
        let mut x = RigidState {
            position: [0.0, 0.0, 10.0],
            body_rates: [0.4, 0.3, 3.0],
            ..RigidState::default()
        }
        .to_vector();
        // No thrust, no gravity effect on rotation: only the body's own -w~Jw acts.
        let inp = StepInputs::default();
        let momentum = |x: &StateVector| {
            let w = Vector3::new(x[9], x[10], x[11]);
            rotation(&[x[6], x[7], x[8]]) * j.component_mul(&w)
        };
        let h0 = momentum(&x);
        for _ in 0..2000 {
            x = rk4(&x, 1e-3, |s| model.derivative(s, &inp));
        }
        let drift = (momentum(&x) - h0).norm() / h0.norm();
        assert!(drift < 1e-9, "relative drift of H = {drift}");
        // The spin is not trivial: the body rates changed.
        assert!((x[9] - 0.4).abs() > 1e-3);
    }

    #[test]
    fn rk4_error_falls_sixteen_fold_when_dt_halves() {
        let model = free_body();
        let inp = StepInputs::default();
        let x0 = RigidState {
            position: [0.0, 0.0, 10.0],
            body_rates: [2.0, 1.5, 4.0],
            ..RigidState::default()
        }
        .to_vector();
        let run = |dt: f64| {
            let n = (1.0 / dt).round() as usize;
            let mut x = x0;
            for _ in 0..n {
                x = rk4(&x, dt, |s| model.derivative(s, &inp));
            }
            x
        };
        let truth = run(1e-4);
        let err = |dt: f64| {
            let x = run(dt);
            (6..12)
                .map(|i| (x[i] - truth[i]).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        let (e1, e2, e3) = (err(0.02), err(0.01), err(0.005));
        let (r1, r2) = (e1 / e2, e2 / e3);
        assert!(
            (12.0..20.0).contains(&r1),
            "ratios {r1} {r2} ({e1:e} {e2:e} {e3:e})"
        );
        assert!(
            (12.0..20.0).contains(&r2),
            "ratios {r1} {r2} ({e1:e} {e2:e} {e3:e})"
        );
    }
}
