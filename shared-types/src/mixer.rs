//! eq. (3): the mixer, which gives [`crate::ActuatorCommand::u`] its meaning.
//!
//! u1 is the collective thrust, u2 and u3 the roll and pitch force differences, u4 the yaw
//! moment; the plant turns u into rotor forces with the inverse, the controller's allocation
//! checks rotor forces with it.

/// eq. (3): the mixer. Rotor forces -> (u1, u2, u3, u4) = (sum F_i, F3 - F1, F2 - F4,
/// c (F1 - F2 + F3 - F4)); the torques are tau = (l u3, l u2, u4) (errata E6).
pub fn forces_to_inputs(forces: &[f64; 4], yaw_moment_ratio: f64) -> [f64; 4] {
    let [f1, f2, f3, f4] = *forces;
    [
        f1 + f2 + f3 + f4,
        f3 - f1,
        f2 - f4,
        yaw_moment_ratio * (f1 - f2 + f3 - f4),
    ]
}

/// Inverse of eq. (3): (u1, u2, u3, u4) -> rotor forces.
pub fn inputs_to_forces(u: &[f64; 4], yaw_moment_ratio: f64) -> [f64; 4] {
    let q = u[0] / 4.0;
    let yaw = u[3] / (4.0 * yaw_moment_ratio);
    [
        q - u[1] / 2.0 + yaw,
        q + u[2] / 2.0 - yaw,
        q + u[1] / 2.0 + yaw,
        q - u[2] / 2.0 - yaw,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mixer_of_eq3_inverts() {
        let c = crate::config::VehicleParams::default().yaw_moment_ratio();
        let u = [12.0, 0.3, -0.4, 0.02];
        let back = forces_to_inputs(&inputs_to_forces(&u, c), c);
        for i in 0..4 {
            assert!((back[i] - u[i]).abs() < 1e-14);
        }
    }
}
