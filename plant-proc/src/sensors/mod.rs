//! The vehicle's own sensors (`[sensors]`, docs/SENSORS.md): what a real vehicle knows of its
//! state, measured from the plant's true state tick by tick. One [`Sensors`] per vehicle holds
//! each sensor's state (biases, drifts, the fixes in flight); [`Sensors::measure`] takes the
//! true kinematics of tick k and returns the readings sampled at k, each at its own rate.
//!
//! * [`imu`]: gyroscope and accelerometer (white noise, bias random walk, turn-on bias,
//!   saturation), the accelerometer measuring the specific force in the body frame.
//! * [`barometer`]: altitude with white noise and a drifting offset.
//! * [`magnetometer`]: the earth's field in the body frame, hard iron, white noise.
//! * [`fix`]: a position fix (GNSS or motion capture), white or Gauss-Markov error, late by
//!   its latency.
//!
//! Every random number is a pure function of (the vehicle's seed, the sensor, the axis, the
//! tick) ([`crate::wind::gaussian`]): the same scenario gives the same readings, whichever
//! process computes them. Nothing here allocates after [`Sensors::new`].

pub mod barometer;
pub mod fix;
pub mod imu;
pub mod magnetometer;

use crate::dynamics::rotation;
use crate::wind::{gaussian, mix64};
use shared_types::config::{period_ticks, FixSource, SensorsConfig};

/// The true kinematics of one vehicle at tick k, from which the sensors measure.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Kinematics {
    /// Position p, earth frame, m.
    pub position: [f64; 3],
    /// Velocity v, earth frame, m/s.
    pub velocity: [f64; 3],
    /// Acceleration dv/dt over the tick that ended at k, earth frame, m/s^2 (what an
    /// integrating accelerometer sees: the change of velocity over its sample interval).
    pub acceleration: [f64; 3],
    /// ZYX Euler angles alpha = (phi, theta, psi), rad.
    pub euler: [f64; 3],
    /// Body rates omega = (p, q, r), rad/s.
    pub body_rates: [f64; 3],
}

pub use shared_types::sensors::{
    BarometerReading, FixReading, ImuReading, MagnetometerReading, Readings,
};

/// The noise streams of one sensor of one vehicle: a standard normal number per (axis, tick).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stream {
    seed: u64,
}

impl Stream {
    /// Sensor `sensor`'s stream of the vehicle whose seed is `vehicle_seed`.
    pub fn new(vehicle_seed: u64, sensor: u64) -> Self {
        Self {
            seed: mix64(vehicle_seed ^ mix64(sensor.wrapping_add(0x5E75_0125))),
        }
    }

    /// A standard normal number of `axis` at tick `k`.
    #[inline]
    pub fn normal(&self, k: u64, axis: u64) -> f64 {
        gaussian(self.seed, k, axis)
    }

    /// A standard normal number of `axis` drawn once, at power-on.
    #[inline]
    pub fn once(&self, axis: u64) -> f64 {
        gaussian(self.seed, u64::MAX, axis)
    }
}

/// Sensor numbers of the noise streams.
const IMU: u64 = 1;
const BAROMETER: u64 = 2;
const MAGNETOMETER: u64 = 3;
const FIX: u64 = 4;

/// Every sensor of one vehicle.
#[derive(Debug, Clone)]
pub struct Sensors {
    imu: imu::Imu,
    barometer: barometer::Barometer,
    magnetometer: magnetometer::Magnetometer,
    fix: Option<fix::Fix>,
    /// Sample periods in ticks: IMU, barometer, magnetometer, fix.
    periods: [u64; 4],
    dt: f64,
    /// The readings of the last tick measured (asking again for it gives them again).
    last: Option<(u64, Readings)>,
}

/// A `[sensors]` table that the plant cannot sample (a rate that is not a whole number of
/// ticks: the scenario's validation refuses it first).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("sensors.{sensor}.rate_hz = {rate_hz} is not a whole number of ticks of {dt} s")]
pub struct RateError {
    pub sensor: &'static str,
    pub rate_hz: f64,
    pub dt: f64,
}

impl Sensors {
    /// The sensors of the vehicle whose noise seed is `seed` (`sensors.seed + i * stride` for
    /// vehicle i), on a plant of tick `dt`, under gravity `gravity` (m/s^2).
    pub fn new(cfg: &SensorsConfig, seed: u64, dt: f64, gravity: f64) -> Result<Self, RateError> {
        let period = |sensor: &'static str, rate_hz: f64| {
            period_ticks(rate_hz, dt).ok_or(RateError {
                sensor,
                rate_hz,
                dt,
            })
        };
        let periods = [
            period("imu", cfg.imu.rate_hz)?,
            period("barometer", cfg.barometer.rate_hz)?,
            period("magnetometer", cfg.magnetometer.rate_hz)?,
            period("fix", cfg.fix.rate_hz)?,
        ];
        let fix = (cfg.fix.source != FixSource::None).then(|| {
            fix::Fix::new(
                &cfg.fix,
                Stream::new(seed, FIX),
                periods[3] as f64 * dt,
                cfg.fix.latency_ticks(dt),
                periods[3],
            )
            .with_outage(&cfg.fix, dt)
        });
        Ok(Self {
            imu: imu::Imu::new(
                &cfg.imu,
                Stream::new(seed, IMU),
                periods[0] as f64 * dt,
                gravity,
            )
            .with_stuck(&cfg.imu, dt),
            barometer: barometer::Barometer::new(
                &cfg.barometer,
                Stream::new(seed, BAROMETER),
                periods[1] as f64 * dt,
            ),
            magnetometer: magnetometer::Magnetometer::new(
                &cfg.magnetometer,
                Stream::new(seed, MAGNETOMETER),
            )
            .with_disturbance(&cfg.magnetometer, dt),
            fix,
            periods,
            dt,
            last: None,
        })
    }

    /// The readings of tick `k` from the true kinematics `truth` of tick k, ticks in order
    /// (the biases and the fixes in flight advance with k); the same tick again gives the
    /// same readings.
    pub fn measure(&mut self, k: u64, truth: &Kinematics) -> Readings {
        if let Some((last, readings)) = self.last {
            if last == k {
                return readings;
            }
        }
        let readings = self.sample(k, truth);
        self.last = Some((k, readings));
        readings
    }

    fn sample(&mut self, k: u64, truth: &Kinematics) -> Readings {
        let t_ns = (k as f64 * self.dt * 1e9).round() as u64;
        let due = |p: u64| k.is_multiple_of(p);
        let needs_rotation = due(self.periods[0]) || due(self.periods[2]);
        let r = if needs_rotation {
            rotation(&truth.euler)
        } else {
            nalgebra::Matrix3::identity()
        };
        Readings {
            imu: due(self.periods[0]).then(|| self.imu.sample(k, t_ns, &r, truth)),
            barometer: due(self.periods[1]).then(|| self.barometer.sample(k, t_ns, truth)),
            magnetometer: due(self.periods[2]).then(|| self.magnetometer.sample(k, t_ns, &r)),
            fix: match self.fix.as_mut() {
                Some(f) => f.step(k, self.dt, truth),
                None => None,
            },
        }
    }
}

#[cfg(test)]
pub(crate) mod statistics {
    //! Statistics of the sensor tests: the overlapping Allan deviation, sample variance.

    /// Overlapping Allan deviation of the rate samples `y` (sample interval `dt`) at cluster
    /// time `m dt` (IEEE Std 952 / 1554 form, from the integrated signal).
    pub fn allan_deviation(y: &[f64], dt: f64, m: usize) -> f64 {
        let mut theta = Vec::with_capacity(y.len() + 1);
        theta.push(0.0);
        let mut sum = 0.0;
        for v in y {
            sum += v * dt;
            theta.push(sum);
        }
        let n = theta.len();
        let tau = m as f64 * dt;
        let mut acc = 0.0;
        let terms = n - 2 * m;
        for k in 0..terms {
            let d = theta[k + 2 * m] - 2.0 * theta[k + m] + theta[k];
            acc += d * d;
        }
        (acc / (2.0 * tau * tau * terms as f64)).sqrt()
    }

    /// Sample mean and standard deviation.
    pub fn mean_std(x: &[f64]) -> (f64, f64) {
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n - 1.0);
        (mean, var.sqrt())
    }

    /// Asserts |got / want - 1| <= tolerance.
    #[track_caller]
    pub fn assert_within(what: &str, got: f64, want: f64, tolerance: f64) {
        let ratio = got / want;
        assert!(
            (ratio - 1.0).abs() <= tolerance,
            "{what}: {got:e} against {want:e} (ratio {ratio:.4}, allowed 1 +- {tolerance})"
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::config::{ImuConfig, ImuPart};

    #[test]
    fn each_sensor_samples_at_its_own_rate_and_the_same_seed_gives_the_same_readings() {
        let cfg = SensorsConfig {
            enabled: true,
            ..Default::default()
        };
        let mut a = Sensors::new(&cfg, 3, 0.001, 9.81).unwrap();
        let mut b = Sensors::new(&cfg, 3, 0.001, 9.81).unwrap();
        let mut c = Sensors::new(&cfg, 4, 0.001, 9.81).unwrap();
        let truth = Kinematics {
            position: [1.0, 2.0, 3.0],
            ..Default::default()
        };
        let mut counts = [0; 4];
        let mut differs = false;
        for k in 0..1000 {
            let r = a.measure(k, &truth);
            assert_eq!(r, b.measure(k, &truth), "tick {k}");
            differs |= r.imu != c.measure(k, &truth).imu;
            counts[0] += usize::from(r.imu.is_some());
            counts[1] += usize::from(r.barometer.is_some());
            counts[2] += usize::from(r.magnetometer.is_some());
            counts[3] += usize::from(r.fix.is_some());
        }
        // 1 s: IMU 1 kHz, barometer 50 Hz, magnetometer 100 Hz, GNSS 10 Hz of which the
        // first arrives 0.1 s late.
        assert_eq!(counts, [1000, 50, 100, 9]);
        assert!(differs, "another seed gives other noise");
    }

    #[test]
    fn a_rate_that_is_not_whole_ticks_is_an_error_naming_the_sensor() {
        let cfg = SensorsConfig {
            imu: ImuConfig {
                rate_hz: 300.0,
                ..ImuConfig::of(ImuPart::Ideal)
            },
            ..Default::default()
        };
        let e = Sensors::new(&cfg, 0, 0.001, 9.81).unwrap_err();
        assert_eq!(e.sensor, "imu");
    }

    #[test]
    fn the_allan_deviation_of_white_noise_is_its_density_over_root_tau() {
        let dt: f64 = 0.001;
        let density = 0.01;
        let s = Stream::new(1, 1);
        let y: Vec<f64> = (0..400_000)
            .map(|k| density / dt.sqrt() * s.normal(k, 0))
            .collect();
        for m in [10, 100, 1000] {
            let tau = m as f64 * dt;
            statistics::assert_within(
                &format!("ADEV at {tau} s"),
                statistics::allan_deviation(&y, dt, m),
                density / tau.sqrt(),
                0.05,
            );
        }
    }
}
