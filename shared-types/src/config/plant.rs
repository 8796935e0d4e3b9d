//! `[plant]`: integration, actuators, ground, wind and sensor noise.

use super::validate::{finite, finite_array, invalid, non_negative, positive, InvalidValue};
use serde::{Deserialize, Serialize};

use super::vehicle::VehicleParams;

/// Sense of rotor spin used by the gyroscopic torque (errata E5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RotorSpin {
    /// As printed: w_p = w1 - w2 + w3 - w4 in eq. (6), yaw torque of eq. (3).
    #[default]
    Paper,
    /// The opposite sense: the gyroscopic torque changes sign (the physically consistent reading
    /// of "rotors 1 and 3 counterclockwise" with eq. (3)'s yaw torque; see errata E5).
    Reversed,
}

/// Plant settings: integration, actuators, disturbances, initial state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantConfig {
    /// Tick period, s (1 kHz by default). The command is held constant over a tick (ZOH).
    pub dt: f64,
    /// RK4 substeps per tick.
    pub substeps: u32,
    /// Include the gyroscopic torque of eq. (6) (as corrected, errata E4).
    pub gyroscopic: bool,
    /// Sense of rotor spin for eq. (6) (errata E5).
    pub rotor_spin: RotorSpin,
    /// Lowest rotor force, N. None: ideal reversible rotors (the paper). 0 for real rotors.
    pub rotor_force_min: Option<f64>,
    /// Highest rotor force, N. None: unlimited (the paper).
    pub rotor_force_max: Option<f64>,
    /// Highest rotor speed, rad/s. None: unlimited.
    pub rotor_speed_max: Option<f64>,
    /// First-order motor lag time constant, s. 0: ideal actuators (the paper).
    pub motor_time_constant: f64,
    /// Constant disturbance force F_d in the earth frame, N.
    pub disturbance_force: [f64; 3],
    /// Constant disturbance torque M_d in the body frame, N m.
    pub disturbance_torque: [f64; 3],
    /// The ground plane z = 0: the vehicle rests on it and cannot fall through it.
    pub ground: bool,
    /// Initial position p(0), m.
    pub initial_position: [f64; 3],
    /// Initial velocity v(0), m/s.
    pub initial_velocity: [f64; 3],
    /// Initial Euler angles alpha(0), rad.
    pub initial_euler: [f64; 3],
    /// Initial body rates omega(0), rad/s.
    pub initial_body_rates: [f64; 3],
    /// Initial rotor speeds w_i(0), rad/s: the states of the motor lag (ignored without it).
    pub initial_rotor_speeds: [f64; 4],
    /// The air: the vehicle's drag through it, steady wind and Dryden gusts (all off by default).
    pub wind: WindConfig,
    /// Noise on the state the controller is given (off by default; the true state is logged).
    pub state_noise: StateNoiseConfig,
}

/// `[plant.wind]`: translational drag, steady wind and Dryden turbulence, entering the model as
/// the disturbances F_d (earth frame) and M_d (body frame) of eq. (1). Everything is zero (off)
/// by default; see docs/ACTUATORS.md for the model and its derivation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WindConfig {
    /// Linear (rotor) drag coefficient k_d, N s/m: F_d += k_d (v_wind - v), earth frame.
    pub drag: f64,
    /// Height h of the centre of pressure above the centre of mass, m: the drag force acting there
    /// adds M_d += (0, 0, h) x (R^T F_drag) in the body frame.
    pub torque_arm: f64,
    /// Mean wind velocity, earth frame, m/s.
    pub steady: [f64; 3],
    /// Dryden gust standard deviations (sigma_u, sigma_v, sigma_w), m/s, in wind axes: u along the
    /// horizontal mean wind (earth x when there is none), v horizontal across it, w vertical.
    pub gust_intensity: [f64; 3],
    /// Dryden length scales (L_u, L_v, L_w), m.
    pub gust_length_scale: [f64; 3],
    /// Seed of the gusts' white noise (splitmix64 stream; same seed, same gusts).
    pub seed: u64,
}

impl Default for WindConfig {
    fn default() -> Self {
        Self {
            drag: 0.0,
            torque_arm: 0.0,
            steady: [0.0; 3],
            gust_intensity: [0.0; 3],
            gust_length_scale: [10.0; 3],
            seed: 1,
        }
    }
}

impl WindConfig {
    /// True when the air exerts no force at all (the model then skips it: bit-identical runs).
    pub fn is_off(&self) -> bool {
        self.drag == 0.0
    }

    /// True when gusts are generated.
    pub fn has_gusts(&self) -> bool {
        self.gust_intensity.iter().any(|s| *s > 0.0)
    }

    pub fn validate(&self) -> Result<(), InvalidValue> {
        non_negative("plant.wind.drag", self.drag)?;
        finite("plant.wind.torque_arm", self.torque_arm)?;
        if self.torque_arm.abs() > 1.0 {
            return Err(invalid(
                "plant.wind.torque_arm",
                self.torque_arm,
                "must be in [-1, 1] m",
            ));
        }
        finite_array("plant.wind.steady", &self.steady)?;
        for (i, s) in self.gust_intensity.iter().enumerate() {
            non_negative(&format!("plant.wind.gust_intensity[{i}]"), *s)?;
        }
        for (i, l) in self.gust_length_scale.iter().enumerate() {
            positive(&format!("plant.wind.gust_length_scale[{i}]"), *l)?;
        }
        if self.drag == 0.0 && (self.has_gusts() || self.steady.iter().any(|v| *v != 0.0)) {
            return Err(invalid(
                "plant.wind.drag",
                self.drag,
                "must be > 0 when plant.wind.steady or plant.wind.gust_intensity is set \
                 (the wind acts on the vehicle only through its drag)",
            ));
        }
        Ok(())
    }
}

/// `[plant.state_noise]`: zero-mean Gaussian white noise, independent per tick and component,
/// added to the state the controller is given (`Plant::measured_sample` in plant-proc). All
/// standard deviations are 0 (off) by default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StateNoiseConfig {
    /// Position, m.
    pub position_std: f64,
    /// Velocity, m/s.
    pub velocity_std: f64,
    /// Euler angles, rad.
    pub angle_std: f64,
    /// Body rates, rad/s.
    pub rate_std: f64,
    /// Seed (the noise of tick k is a pure function of the seed and k).
    pub seed: u64,
}

impl Default for StateNoiseConfig {
    fn default() -> Self {
        Self {
            position_std: 0.0,
            velocity_std: 0.0,
            angle_std: 0.0,
            rate_std: 0.0,
            seed: 2,
        }
    }
}

impl StateNoiseConfig {
    /// True when no noise is added.
    pub fn is_off(&self) -> bool {
        self.position_std == 0.0
            && self.velocity_std == 0.0
            && self.angle_std == 0.0
            && self.rate_std == 0.0
    }

    pub fn validate(&self) -> Result<(), InvalidValue> {
        non_negative("plant.state_noise.position_std", self.position_std)?;
        non_negative("plant.state_noise.velocity_std", self.velocity_std)?;
        non_negative("plant.state_noise.angle_std", self.angle_std)?;
        non_negative("plant.state_noise.rate_std", self.rate_std)?;
        Ok(())
    }
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            dt: 1e-3,
            substeps: 1,
            gyroscopic: true,
            rotor_spin: RotorSpin::Paper,
            rotor_force_min: None,
            rotor_force_max: None,
            rotor_speed_max: None,
            motor_time_constant: 0.0,
            disturbance_force: [0.0; 3],
            disturbance_torque: [0.0; 3],
            ground: true,
            initial_position: [0.0; 3],
            initial_velocity: [0.0; 3],
            initial_euler: [0.0; 3],
            initial_body_rates: [0.0; 3],
            initial_rotor_speeds: [0.0; 4],
            wind: WindConfig::default(),
            state_noise: StateNoiseConfig::default(),
        }
    }
}

impl PlantConfig {
    pub fn validate(&self) -> Result<(), InvalidValue> {
        positive("plant.dt", self.dt)?;
        if self.dt > 0.1 {
            return Err(invalid("plant.dt", self.dt, "must be in (0, 0.1] s"));
        }
        if self.substeps == 0 || self.substeps > 1000 {
            return Err(invalid(
                "plant.substeps",
                self.substeps,
                "must be in 1..=1000",
            ));
        }
        if let Some(min) = self.rotor_force_min {
            finite("plant.rotor_force_min", min)?;
        }
        if let Some(max) = self.rotor_force_max {
            positive("plant.rotor_force_max", max)?;
            if let Some(min) = self.rotor_force_min {
                if min >= max {
                    return Err(invalid(
                        "plant.rotor_force_min",
                        min,
                        "must be below plant.rotor_force_max",
                    ));
                }
            }
        }
        if let Some(w) = self.rotor_speed_max {
            positive("plant.rotor_speed_max", w)?;
        }
        non_negative("plant.motor_time_constant", self.motor_time_constant)?;
        finite_array("plant.disturbance_force", &self.disturbance_force)?;
        finite_array("plant.disturbance_torque", &self.disturbance_torque)?;
        finite_array("plant.initial_position", &self.initial_position)?;
        finite_array("plant.initial_velocity", &self.initial_velocity)?;
        finite_array("plant.initial_euler", &self.initial_euler)?;
        finite_array("plant.initial_body_rates", &self.initial_body_rates)?;
        finite_array("plant.initial_rotor_speeds", &self.initial_rotor_speeds)?;
        self.wind.validate()?;
        self.state_noise.validate()?;
        if self.initial_euler[1].abs() >= 1.5 {
            return Err(invalid(
                "plant.initial_euler[1]",
                self.initial_euler[1],
                "theta must satisfy |theta| < 1.5 rad (M(alpha) of eq. (5) is singular at pi/2)",
            ));
        }
        if self.ground && self.initial_position[2] < 0.0 {
            return Err(invalid(
                "plant.initial_position[2]",
                self.initial_position[2],
                "must be >= 0 with plant.ground = true (the ground is z = 0)",
            ));
        }
        Ok(())
    }

    /// Ticks per second.
    pub fn rate_hz(&self) -> f64 {
        1.0 / self.dt
    }

    /// The rotor force box [F_lo, F_hi] the actuators can give, N: `rotor_force_min/max`, and
    /// F = b w_max^2 from `rotor_speed_max` (the lower of the two highs). Infinite where unset.
    pub fn rotor_force_range(&self, vehicle: &VehicleParams) -> (f64, f64) {
        let mut lo = self.rotor_force_min.unwrap_or(f64::NEG_INFINITY);
        let mut hi = self.rotor_force_max.unwrap_or(f64::INFINITY);
        if let Some(w) = self.rotor_speed_max {
            // |w_i| <= w_max bounds F_i = b w_i |w_i| on both sides (reversible ideal rotors).
            let f = vehicle.thrust_coefficient * w * w;
            hi = hi.min(f);
            lo = lo.max(-f);
        }
        (lo, hi)
    }
}
