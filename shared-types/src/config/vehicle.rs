//! `[vehicle]`: the physical vehicle, Table 1.

use super::validate::{non_negative, positive, InvalidValue};
use serde::{Deserialize, Serialize};

/// The physical vehicle, Table 1 (SI units). Used by the plant, and by the controller as its
/// design model (8).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleParams {
    /// m, kg.
    pub mass: f64,
    /// l, distance from the centre of mass to a rotor shaft, m.
    pub arm_length: f64,
    /// J_x, kg m^2.
    pub jx: f64,
    /// J_y, kg m^2.
    pub jy: f64,
    /// J_z, kg m^2.
    pub jz: f64,
    /// J_p, propeller inertia about its axis, kg m^2.
    pub jp: f64,
    /// g, m/s^2.
    pub gravity: f64,
    /// b in F_i = b w_i^2, N s^2 rad^-2. Missing from Table 1 (errata E7); 1e-5 gives a hover
    /// rotor speed of 519 rad/s (about 4960 rpm), plausible for a 1.1 kg, 0.45 m quadrotor.
    pub thrust_coefficient: f64,
    /// d in Q_i = d w_i^2, N m s^2 rad^-2. Table 1's "c = 1.1e-6 N s^2 rad^-2" read as the drag
    /// coefficient (errata E7); the mixer's c of eq. (3) is d / b, in metres.
    pub drag_coefficient: f64,
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self {
            mass: 1.1,
            arm_length: 0.223,
            jx: 6.825e-3,
            jy: 6.825e-3,
            jz: 12.39e-3,
            jp: 6e-5,
            gravity: 9.81,
            thrust_coefficient: 1e-5,
            drag_coefficient: 1.1e-6,
        }
    }
}

impl VehicleParams {
    /// c of eq. (3): yaw torque per unit rotor force, m (errata E7).
    pub fn yaw_moment_ratio(&self) -> f64 {
        self.drag_coefficient / self.thrust_coefficient
    }

    pub fn validate(&self) -> Result<(), InvalidValue> {
        positive("vehicle.mass", self.mass)?;
        positive("vehicle.arm_length", self.arm_length)?;
        positive("vehicle.jx", self.jx)?;
        positive("vehicle.jy", self.jy)?;
        positive("vehicle.jz", self.jz)?;
        non_negative("vehicle.jp", self.jp)?;
        positive("vehicle.gravity", self.gravity)?;
        positive("vehicle.thrust_coefficient", self.thrust_coefficient)?;
        positive("vehicle.drag_coefficient", self.drag_coefficient)?;
        Ok(())
    }
}
