//! The design model (8): the simplified quadrotor model the backstepping laws are derived on.
//!
//! Used by the controller's analytic derivatives and, in tests, as a plant to show that each
//! subsystem's error follows its designed linear dynamics (14), (31), (42).

use shared_types::config::VehicleParams;

/// Model (8) state: (x, y, z, v_x, v_y, v_z, phi, theta, psi, omega_phi, omega_theta, omega_psi),
/// where omega_* are Euler-angle rates (errata E10: phi_dot = omega_phi, ...).
pub type DesignState = [f64; 12];

/// eq. (5): M(alpha), mapping body rates omega to Euler-angle rates alpha_dot = M(alpha) omega.
pub fn euler_rates(euler: &[f64; 3], body_rates: &[f64; 3]) -> [f64; 3] {
    let (sp, cp) = euler[0].sin_cos();
    let (st, ct) = euler[1].sin_cos();
    let tt = st / ct;
    let [p, q, r] = *body_rates;
    [
        p + sp * tt * q + cp * tt * r,
        cp * q - sp * r,
        (sp * q + cp * r) / ct,
    ]
}

/// Inverse of eq. (5): body rates omega = M(alpha)^-1 alpha_dot.
pub fn body_rates(euler: &[f64; 3], rates: &[f64; 3]) -> [f64; 3] {
    let (sp, cp) = euler[0].sin_cos();
    let (st, ct) = euler[1].sin_cos();
    let [dphi, dtheta, dpsi] = *rates;
    [
        dphi - st * dpsi,
        cp * dtheta + sp * ct * dpsi,
        -sp * dtheta + cp * ct * dpsi,
    ]
}

/// omega_phi_dot, omega_theta_dot, omega_psi_dot of model (8) for inputs (u2, u3, u4), with the
/// yaw input gain 1/J_z (errata E11). `rotor_relative_speed` is w_p of eq. (6).
pub fn angular_accelerations(
    vehicle: &VehicleParams,
    rates: &[f64; 3],
    rotor_relative_speed: f64,
    u2: f64,
    u3: f64,
    u4: f64,
) -> [f64; 3] {
    let v = vehicle;
    let [wphi, wtheta, wpsi] = *rates;
    let wp = rotor_relative_speed;
    [
        (v.jy - v.jz) / v.jx * wtheta * wpsi - v.jp / v.jx * wp * wtheta + v.arm_length / v.jx * u3,
        (v.jz - v.jx) / v.jy * wphi * wpsi + v.jp / v.jy * wp * wphi + v.arm_length / v.jy * u2,
        (v.jx - v.jy) / v.jz * wphi * wtheta + u4 / v.jz,
    ]
}

/// The time derivative of the model-(8) state for inputs u = (u1, u2, u3, u4).
pub fn derivative(
    vehicle: &VehicleParams,
    s: &DesignState,
    u: &[f64; 4],
    rotor_relative_speed: f64,
) -> DesignState {
    let (sp, cp) = s[6].sin_cos();
    let (st, ct) = s[7].sin_cos();
    let (ss, cs) = s[8].sin_cos();
    let m = vehicle.mass;
    let acc = angular_accelerations(
        vehicle,
        &[s[9], s[10], s[11]],
        rotor_relative_speed,
        u[1],
        u[2],
        u[3],
    );
    [
        s[3],
        s[4],
        s[5],
        (cp * st * cs + sp * ss) * u[0] / m,
        (cp * st * ss - sp * cs) * u[0] / m,
        -vehicle.gravity + cp * ct * u[0] / m,
        s[9],
        s[10],
        s[11],
        acc[0],
        acc[1],
        acc[2],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn body_rates_invert_euler_rates() {
        let e = [0.3, -0.4, 1.1];
        let w = [0.2, -1.5, 0.7];
        let back = body_rates(&e, &euler_rates(&e, &w));
        for i in 0..3 {
            assert!((back[i] - w[i]).abs() < 1e-14);
        }
    }

    #[test]
    fn hover_is_an_equilibrium_of_model_8() {
        let v = VehicleParams::default();
        let mut s = [0.0; 12];
        s[2] = 1.0;
        let d = derivative(&v, &s, &[v.mass * v.gravity, 0.0, 0.0, 0.0], 0.0);
        assert!(d.iter().all(|x| x.abs() < 1e-14), "{d:?}");
    }
}
