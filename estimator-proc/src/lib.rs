//! quadsim's state estimator as a pure library (no IPC, no clock): the error-state EKF of an
//! INS ([`eskf`]) that fuses what the vehicle's own sensors measure (`[sensors]`,
//! docs/SENSORS.md) into the state a controller flies on.
//!
//! * [`eskf`]: the filter of one vehicle.
//! * [`node`]: the filters of a fleet, fed each tick with the sensors' readings.
//! * [`metrics`]: the estimate against the truth.
//!
//! Today the in-process loop (the `sim` crate, `quadsim sim`) runs it; the process that runs
//! it at 1 kHz between the plant and the controller comes with the sensor samples of the
//! contract.

pub mod covariance;
pub mod eskf;
pub mod metrics;
pub mod node;

pub use eskf::{Eskf, Fusion, InitialSigma, Noise, Nominal};
pub use metrics::{ErrorRow, EstimationMetrics};
pub use node::{EstimatorError, EstimatorNode};
use shared_types::config::SensorsConfig;

/// The hard-iron offset the filter expects at the start (1 sigma per axis), uT: what a
/// calibration leaves. The filter estimates it.
pub const HARD_IRON_SIGMA: f64 = 1.0;

/// How fast the filter lets the hard-iron offset wander, uT/sqrt(s) (the vehicle's own
/// currents change it; the sensor model keeps it constant).
pub const HARD_IRON_WALK: f64 = 0.01;

impl Noise {
    /// The noise of the sensors of `cfg` as the filter assumes it, under gravity `gravity`:
    /// the datasheet figures themselves (the filter knows its sensors' parts).
    pub fn from_sensors(cfg: &SensorsConfig, gravity: f64) -> Self {
        let m = &cfg.magnetometer;
        Self {
            gyro_density: cfg.imu.gyro_noise_density,
            accel_density: cfg.imu.accel_noise_density,
            gyro_walk: cfg.imu.gyro_bias_random_walk,
            accel_walk: cfg.imu.accel_bias_random_walk,
            fix: cfg.fix.noise,
            fix_correlation: cfg.fix.correlation_time,
            fix_latency: cfg.fix.latency,
            altitude: cfg.barometer.noise.max(1e-3),
            magnetometer: m.noise.max(1e-3),
            mag_walk: HARD_IRON_WALK,
            gravity,
        }
    }
}

impl InitialSigma {
    /// The uncertainty of a vehicle on its pad whose position and attitude are known to
    /// within `position` m and `attitude` rad, at rest, its IMU's biases those of the part's
    /// turn-on spread.
    pub fn on_the_pad(cfg: &SensorsConfig, position: f64, attitude: f64) -> Self {
        Self {
            position,
            velocity: 0.05,
            attitude,
            accel_bias: cfg.imu.accel_turn_on_bias.max(1e-6),
            gyro_bias: cfg.imu.gyro_turn_on_bias.max(1e-9),
            mag_bias: HARD_IRON_SIGMA,
        }
    }
}
