//! The scenario file: one TOML file shared by all three processes.
//!
//! Every section and key has a default (the paper's scenario); unknown keys are rejected with the
//! key name and its line and column. [`Scenario::validate`] checks ranges and names the bad field.

mod faults;
mod planner;

pub use faults::{ChannelFaults, FaultsConfig};
pub use planner::{FrequencyMode, PlannerConfig, PsiMode, StartMode, TakeoffConfig};

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A value outside its allowed range: names the field, the value and what is allowed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} = {value} is invalid: {allowed}")]
pub struct InvalidValue {
    pub field: String,
    pub value: String,
    pub allowed: String,
}

/// Errors of reading a scenario file.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read scenario file {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("scenario file {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("scenario file {path}: {source}")]
    Invalid { path: PathBuf, source: InvalidValue },
}

/// Checks that `value` is finite and > 0.
pub fn positive(field: &str, value: f64) -> Result<(), InvalidValue> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(invalid(field, value, "must be a finite number > 0"))
    }
}

/// Checks that `value` is finite and >= 0.
pub fn non_negative(field: &str, value: f64) -> Result<(), InvalidValue> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(invalid(field, value, "must be a finite number >= 0"))
    }
}

/// Checks that `value` is finite.
pub fn finite(field: &str, value: f64) -> Result<(), InvalidValue> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(invalid(field, value, "must be a finite number"))
    }
}

/// Builds an [`InvalidValue`].
pub fn invalid(field: &str, value: impl std::fmt::Display, allowed: &str) -> InvalidValue {
    InvalidValue {
        field: field.to_string(),
        value: value.to_string(),
        allowed: allowed.to_string(),
    }
}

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

fn finite_array(field: &str, values: &[f64]) -> Result<(), InvalidValue> {
    for (i, v) in values.iter().enumerate() {
        finite(&format!("{field}[{i}]"), *v)?;
    }
    Ok(())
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

/// How the controller obtains the time derivatives of its virtual controls.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DerivativeMode {
    /// Exact analytic derivative along model (8), using the reference up to snap (default).
    #[default]
    Analytic,
    /// Backward finite difference over one tick (known to diverge for |psi_ref| >= 0.9 rad).
    FiniteDifference,
}

/// How the controller turns (u1, u2, u3, u4) into rotor forces it can get.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Allocation {
    /// The command is the law's (u1..u4) as is; the plant clips what its rotors cannot give (the
    /// paper's ideal actuators).
    #[default]
    None,
    /// Saturation-aware: the law limits u1 to what the rotors can give (less `torque_headroom`),
    /// then roll/pitch torque is scaled (direction kept) and yaw torque clipped so that every rotor
    /// force stays in [F_lo, F_hi] (thrust first, then roll/pitch, then yaw).
    ThrustPriority,
}

/// Controller settings: Table 2 gains and the guards of the law's domain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// k_{z,1}, eq. (11).
    pub kz1: f64,
    /// k_3, eq. (13).
    pub k3: f64,
    /// k_4, eq. (13).
    pub k4: f64,
    /// q_{1,z}, eq. (17).
    pub qz: f64,
    /// k_{x,1}, eq. (20).
    pub kx1: f64,
    /// k_{x,2}, eq. (23).
    pub kx2: f64,
    /// k_{theta,1}, eq. (26).
    pub ktheta1: f64,
    /// k_{theta,2}, eq. (30).
    pub ktheta2: f64,
    /// k_{y,1}, eq. (33).
    pub ky1: f64,
    /// k_{y,2}, eq. (34).
    pub ky2: f64,
    /// k_{phi,1}, eq. (35).
    pub kphi1: f64,
    /// k_{phi,2}, eq. (38).
    pub kphi2: f64,
    /// k_{psi,1}, eq. (40).
    pub kpsi1: f64,
    /// k_{psi,2}, eq. (41).
    pub kpsi2: f64,
    /// Derivatives of the virtual controls.
    pub derivative: DerivativeMode,
    /// Maximum tilt, degrees: |s_theta_ref|, |s_phi_ref| <= sin(max_tilt_deg) (flagged when hit).
    pub max_tilt_deg: f64,
    /// Lowest collective thrust u1 as a fraction of the weight m g (the law needs u1 > 0).
    pub min_thrust_ratio: f64,
    /// Cosines in denominators are kept at least this far from zero.
    pub min_cosine: f64,
    /// Rotor allocation (saturation awareness).
    pub allocation: Allocation,
    /// With `thrust-priority`: fraction of each rotor's force range kept free for torques when u1
    /// is limited: 4 (F_lo + h dF) <= u1 <= 4 (F_hi - h dF), dF = F_hi - F_lo.
    pub torque_headroom: f64,
    /// Integral gains (k_{x,i}, k_{y,i}, k_{z,i}), 1/s: the law tracks p_ref - k_i xi with
    /// xi_dot = p - p_ref; 0 = no integral action (the paper).
    pub integral_gains: [f64; 3],
    /// Anti-windup clamp: |k_i xi| <= integral_limit per axis, m.
    pub integral_limit: f64,
    /// Integration zone e_z, m: xi_dot = e / sqrt(1 + (e / e_z)^2), so |xi_dot| < e_z (large errors
    /// are left to the proportional loops).
    pub integral_zone: f64,
    /// Also freeze xi while the command is saturated (conditional integration on the saturation
    /// flags). Off: it destabilises saturated transients (docs/ACTUATORS.md).
    pub integral_freeze: bool,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            kz1: 0.5,
            k3: 120.0,
            k4: 120.0,
            qz: 1.0,
            kx1: 5.0,
            kx2: 2.0,
            ktheta1: 25.0,
            ktheta2: 46.0,
            ky1: 5.0,
            ky2: 2.0,
            kphi1: 25.0,
            kphi2: 32.0,
            kpsi1: 5.0,
            kpsi2: 9.0,
            derivative: DerivativeMode::Analytic,
            max_tilt_deg: 80.0,
            min_thrust_ratio: 0.05,
            min_cosine: 0.05,
            allocation: Allocation::None,
            torque_headroom: 0.1,
            integral_gains: [0.0; 3],
            integral_limit: 0.5,
            integral_zone: 0.1,
            integral_freeze: false,
        }
    }
}

impl ControllerConfig {
    pub fn validate(&self) -> Result<(), InvalidValue> {
        for (name, v) in [
            ("controller.kz1", self.kz1),
            ("controller.k3", self.k3),
            ("controller.k4", self.k4),
            ("controller.qz", self.qz),
            ("controller.kx1", self.kx1),
            ("controller.kx2", self.kx2),
            ("controller.ktheta1", self.ktheta1),
            ("controller.ktheta2", self.ktheta2),
            ("controller.ky1", self.ky1),
            ("controller.ky2", self.ky2),
            ("controller.kphi1", self.kphi1),
            ("controller.kphi2", self.kphi2),
            ("controller.kpsi1", self.kpsi1),
            ("controller.kpsi2", self.kpsi2),
        ] {
            positive(name, v)?;
        }
        if !(self.max_tilt_deg.is_finite() && self.max_tilt_deg > 0.0 && self.max_tilt_deg < 89.0) {
            return Err(invalid(
                "controller.max_tilt_deg",
                self.max_tilt_deg,
                "must be in (0, 89) degrees",
            ));
        }
        if !(self.min_thrust_ratio.is_finite()
            && self.min_thrust_ratio > 0.0
            && self.min_thrust_ratio < 1.0)
        {
            return Err(invalid(
                "controller.min_thrust_ratio",
                self.min_thrust_ratio,
                "must be in (0, 1)",
            ));
        }
        if !(self.min_cosine.is_finite() && self.min_cosine > 0.0 && self.min_cosine < 0.5) {
            return Err(invalid(
                "controller.min_cosine",
                self.min_cosine,
                "must be in (0, 0.5)",
            ));
        }
        if !(self.torque_headroom.is_finite()
            && self.torque_headroom >= 0.0
            && self.torque_headroom < 0.5)
        {
            return Err(invalid(
                "controller.torque_headroom",
                self.torque_headroom,
                "must be in [0, 0.5)",
            ));
        }
        for (i, k) in self.integral_gains.iter().enumerate() {
            non_negative(&format!("controller.integral_gains[{i}]"), *k)?;
        }
        non_negative("controller.integral_limit", self.integral_limit)?;
        positive("controller.integral_zone", self.integral_zone)?;
        Ok(())
    }

    /// True when some integral gain is set.
    pub fn has_integral(&self) -> bool {
        self.integral_gains.iter().any(|k| *k > 0.0)
    }
}

/// Run settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Simulated duration, s (the paper's scenario: 40 s).
    pub duration: f64,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self { duration: 40.0 }
    }
}

impl RunConfig {
    pub fn validate(&self) -> Result<(), InvalidValue> {
        positive("run.duration", self.duration)?;
        if self.duration > 7.0 * 24.0 * 3600.0 {
            return Err(invalid(
                "run.duration",
                self.duration,
                "must be at most one week (604800 s)",
            ));
        }
        Ok(())
    }
}

/// The whole scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    pub vehicle: VehicleParams,
    pub plant: PlantConfig,
    pub controller: ControllerConfig,
    pub planner: PlannerConfig,
    pub run: RunConfig,
    pub faults: FaultsConfig,
    /// Directory of the scenario file; relative paths inside it (the scene) resolve against it.
    #[serde(skip)]
    pub base_dir: Option<PathBuf>,
}

impl Scenario {
    /// The paper's scenario (all defaults).
    pub fn paper() -> Self {
        Self::default()
    }

    /// Parses TOML text; `origin` names the source in messages.
    pub fn from_toml_str(text: &str, origin: &Path) -> Result<Self, ConfigError> {
        let mut scenario: Scenario = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: origin.to_path_buf(),
            message: describe_toml_error(text, &e),
        })?;
        scenario.base_dir = origin.parent().map(Path::to_path_buf);
        scenario.validate().map_err(|source| ConfigError::Invalid {
            path: origin.to_path_buf(),
            source,
        })?;
        Ok(scenario)
    }

    /// Reads, parses and validates a scenario file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Loads `path`, or the paper's scenario when `None`.
    pub fn load_or_paper(path: Option<&Path>) -> Result<Self, ConfigError> {
        match path {
            Some(p) => Self::load(p),
            None => Ok(Self::paper()),
        }
    }

    pub fn validate(&self) -> Result<(), InvalidValue> {
        self.vehicle.validate()?;
        self.plant.validate()?;
        self.controller.validate()?;
        self.planner.validate()?;
        self.run.validate()?;
        self.faults.validate()?;
        Ok(())
    }

    /// Number of ticks in the run: round(duration / dt).
    pub fn ticks(&self) -> u64 {
        (self.run.duration / self.plant.dt).round() as u64
    }

    /// Simulation time of tick k, ns.
    pub fn tick_time_ns(&self, k: u64) -> u64 {
        (k as f64 * self.plant.dt * 1e9).round() as u64
    }
}

/// A toml error as "line L, column C: message" (toml's own text carries a source excerpt).
fn describe_toml_error(text: &str, e: &toml::de::Error) -> String {
    let message = e.message().to_string();
    match e.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
            format!("line {line}, column {column}: {message}")
        }
        None => message,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Scenario, ConfigError> {
        Scenario::from_toml_str(text, Path::new("test.toml"))
    }

    #[test]
    fn empty_file_is_the_paper_scenario() {
        let s = parse("").unwrap();
        assert_eq!(s.vehicle, VehicleParams::default());
        assert_eq!(s.ticks(), 40_000);
        assert!((s.vehicle.yaw_moment_ratio() - 0.11).abs() < 1e-12);
    }

    #[test]
    fn unknown_key_is_named_with_its_position() {
        let err = parse("[controller]\nkx1 = 5.0\nkx9 = 1.0\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("kx9"), "{err}");
        assert!(err.contains("line 3"), "{err}");
    }

    #[test]
    fn unknown_section_is_rejected() {
        let err = parse("[controler]\nkx1 = 5.0\n").unwrap_err().to_string();
        assert!(err.contains("controler"), "{err}");
    }

    #[test]
    fn wrong_type_is_rejected() {
        let err = parse("[vehicle]\nmass = \"heavy\"\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("line 2"), "{err}");
    }

    #[test]
    fn bad_values_name_the_field_and_the_range() {
        for (text, field) in [
            ("[vehicle]\nmass = 0.0\n", "vehicle.mass"),
            ("[vehicle]\njx = -1e-3\n", "vehicle.jx"),
            ("[vehicle]\njz = nan\n", "vehicle.jz"),
            ("[controller]\nkx1 = -5.0\n", "controller.kx1"),
            ("[controller]\nktheta2 = inf\n", "controller.ktheta2"),
            ("[controller]\nk3 = 0.0\n", "controller.k3"),
            ("[plant]\ndt = 0.0\n", "plant.dt"),
            ("[plant]\ndt = -0.001\n", "plant.dt"),
            ("[run]\nduration = -1.0\n", "run.duration"),
            ("[plant.wind]\ndrag = -0.1\n", "plant.wind.drag"),
            (
                "[plant.wind]\nsteady = [3.0, 0.0, 0.0]\n",
                "plant.wind.drag",
            ),
            (
                "[plant.wind]\ndrag = 0.3\ngust_length_scale = [0.0, 1.0, 1.0]\n",
                "plant.wind.gust_length_scale[0]",
            ),
            (
                "[plant.state_noise]\nangle_std = -1.0\n",
                "plant.state_noise.angle_std",
            ),
            (
                "[controller]\ntorque_headroom = 0.5\n",
                "controller.torque_headroom",
            ),
            (
                "[controller]\nintegral_gains = [1.0, -1.0, 0.0]\n",
                "controller.integral_gains[1]",
            ),
            (
                "[controller]\nintegral_zone = 0.0\n",
                "controller.integral_zone",
            ),
            (
                "[planner.takeoff]\nclimb_time = 0.0\n",
                "planner.takeoff.climb_time",
            ),
        ] {
            let err = parse(text).unwrap_err();
            let ConfigError::Invalid { source, .. } = &err else {
                panic!("{text}: {err}")
            };
            assert_eq!(source.field, field, "{text}");
            assert!(err.to_string().contains("must"), "{err}");
        }
    }
}

#[cfg(test)]
mod rotor_range_tests {
    use super::*;

    #[test]
    fn rotor_force_range_combines_force_and_speed_limits() {
        let v = VehicleParams::default();
        let mut p = PlantConfig::default();
        assert_eq!(p.rotor_force_range(&v), (f64::NEG_INFINITY, f64::INFINITY));
        p.rotor_speed_max = Some(700.0);
        assert_eq!(p.rotor_force_range(&v), (-4.9, 4.9));
        p.rotor_force_min = Some(0.0);
        p.rotor_force_max = Some(4.0);
        assert_eq!(p.rotor_force_range(&v), (0.0, 4.0));
    }
}

#[cfg(test)]
mod paper_file_tests {
    use super::*;

    #[test]
    fn scenarios_paper_toml_lists_exactly_the_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper.toml");
        let mut s = Scenario::load(&path).unwrap();
        s.base_dir = None;
        assert_eq!(s, Scenario::paper());
    }
}
