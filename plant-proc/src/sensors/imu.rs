//! The IMU: a 3-axis gyroscope and a 3-axis accelerometer, each Kalibr's continuous-time
//! model (the model PX4 SITL's and RotorS's IMU plugins use) discretised at the sample
//! interval dt_s:
//!
//! ```text
//! gyroscope:      omega_m[n] = sat(omega[n] + b_g[n] + sigma_g / sqrt(dt_s) w[n])
//!                 b_g[n]     = b_g[n-1] + sigma_bg sqrt(dt_s) w_b[n],   b_g[0] ~ N(0, s_g^2)
//! accelerometer:  f_m[n]     = sat(R[n]^T (a[n] - g_e) + b_a[n] + sigma_a / sqrt(dt_s) w'[n])
//!                 b_a[n]     = b_a[n-1] + sigma_ba sqrt(dt_s) w'_b[n],  b_a[0] ~ N(0, s_a^2)
//! ```
//!
//! with w unit white noise, sigma_g and sigma_a the noise densities, sigma_bg and sigma_ba the
//! bias random walks, s_g and s_a the turn-on biases, g_e = (0, 0, -g) (z up), R = R(alpha) of
//! eq. (4) (body to earth), and sat() the clip at the full-scale range. The accelerometer
//! measures the specific force: (0, 0, +g) level at rest, 0 in free fall.
//!
//! A fault, `stuck = [start, duration]`: over that window every sample repeats the last
//! reading before it (gyroscope, accelerometer and the saturation flag frozen, the time
//! stamp advancing: a hung driver handing on its last value). The biases go on walking
//! underneath, so the readings after the window are those of a run without the fault.

use super::{ImuReading, Kinematics, Stream};
use nalgebra::{Matrix3, Vector3};
use shared_types::config::ImuConfig;

/// One triad (gyroscope or accelerometer): its noise, its bias and its range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Triad {
    /// sigma / sqrt(dt_s): the standard deviation of one sample's white noise.
    white: f64,
    /// sigma_b sqrt(dt_s): the standard deviation of one step of the bias.
    walk: f64,
    range: f64,
    bias: [f64; 3],
    /// First axis of this triad's noise streams (white: axis..axis+3, walk: axis+3..axis+6).
    axis: u64,
}

impl Triad {
    /// A triad of noise density `density`, bias random walk `random_walk`, turn-on bias
    /// `turn_on` (1 sigma) and range `range`, sampled every `dt_s`.
    pub fn new(
        density: f64,
        random_walk: f64,
        turn_on: f64,
        range: f64,
        dt_s: f64,
        stream: &Stream,
        axis: u64,
    ) -> Self {
        Self {
            white: density / dt_s.sqrt(),
            walk: random_walk * dt_s.sqrt(),
            range,
            bias: [0, 1, 2].map(|i| turn_on * stream.once(axis + i)),
            axis,
        }
    }

    /// The measurement of `truth` at tick `k` (the bias steps first); whether an axis
    /// saturated.
    pub fn sample(&mut self, stream: &Stream, k: u64, truth: [f64; 3]) -> ([f64; 3], bool) {
        let mut out = [0.0; 3];
        let mut saturated = false;
        for i in 0..3 {
            let a = self.axis + i as u64;
            if self.walk > 0.0 && k > 0 {
                self.bias[i] += self.walk * stream.normal(k, a + 3);
            }
            let mut m = truth[i] + self.bias[i];
            if self.white > 0.0 {
                m += self.white * stream.normal(k, a);
            }
            if m.abs() >= self.range {
                saturated = true;
                m = m.clamp(-self.range, self.range);
            }
            out[i] = m;
        }
        (out, saturated)
    }

    pub fn bias(&self) -> [f64; 3] {
        self.bias
    }
}

/// The IMU of one vehicle.
#[derive(Debug, Clone)]
pub struct Imu {
    gyro: Triad,
    accel: Triad,
    stream: Stream,
    gravity: f64,
    /// The stuck fault: ticks [from, until) repeat `last`.
    stuck: (u64, u64),
    /// The last reading given out.
    last: Option<ImuReading>,
}

impl Imu {
    pub fn new(cfg: &ImuConfig, stream: Stream, dt_s: f64, gravity: f64) -> Self {
        Self {
            gyro: Triad::new(
                cfg.gyro_noise_density,
                cfg.gyro_bias_random_walk,
                cfg.gyro_turn_on_bias,
                cfg.gyro_range,
                dt_s,
                &stream,
                0,
            ),
            accel: Triad::new(
                cfg.accel_noise_density,
                cfg.accel_bias_random_walk,
                cfg.accel_turn_on_bias,
                cfg.accel_range,
                dt_s,
                &stream,
                6,
            ),
            stream,
            gravity,
            stuck: (0, 0),
            last: None,
        }
    }

    /// With the stuck fault of `cfg` on a plant of tick `dt`: the samples of ticks in its
    /// window repeat the reading before it.
    pub fn with_stuck(mut self, cfg: &ImuConfig, dt: f64) -> Self {
        if cfg.stuck[1] > 0.0 {
            let from = (cfg.stuck[0] / dt).round() as u64;
            self.stuck = (from, from + (cfg.stuck[1] / dt).round() as u64);
        }
        self
    }

    /// The sample of tick `k`, `r` = R(alpha) of the tick.
    pub fn sample(
        &mut self,
        k: u64,
        t_ns: u64,
        r: &Matrix3<f64>,
        truth: &Kinematics,
    ) -> ImuReading {
        let a = Vector3::from(truth.acceleration) + Vector3::new(0.0, 0.0, self.gravity);
        let f = r.transpose() * a;
        let (gyro, gyro_saturated) = self.gyro.sample(&self.stream, k, truth.body_rates);
        let (accel, accel_saturated) = self.accel.sample(&self.stream, k, [f.x, f.y, f.z]);
        if let Some(last) = self.last {
            if (self.stuck.0..self.stuck.1).contains(&k) {
                return ImuReading { t_ns, ..last };
            }
        }
        let reading = ImuReading {
            t_ns,
            gyro,
            accel,
            saturated: gyro_saturated || accel_saturated,
        };
        self.last = Some(reading);
        reading
    }

    /// Gyroscope and accelerometer biases now.
    pub fn biases(&self) -> ([f64; 3], [f64; 3]) {
        (self.gyro.bias(), self.accel.bias())
    }
}

#[cfg(test)]
mod tests {
    use super::super::statistics::{allan_deviation, assert_within, mean_std};
    use super::*;
    use crate::dynamics::rotation;
    use shared_types::config::ImuPart;

    const DT: f64 = 0.001;

    /// `seconds` of a static IMU's readings, one Vec per axis (gyroscope x, y, z, then
    /// accelerometer x, y, z).
    fn static_run(cfg: &ImuConfig, seed: u64, seconds: f64) -> Vec<Vec<f64>> {
        let mut imu = Imu::new(cfg, Stream::new(seed, 1), DT, 9.81);
        let r = Matrix3::identity();
        let truth = Kinematics::default();
        let n = (seconds / DT) as u64;
        let mut axes: Vec<Vec<f64>> = (0..6).map(|_| Vec::with_capacity(n as usize)).collect();
        for k in 0..n {
            let s = imu.sample(k, 0, &r, &truth);
            for i in 0..3 {
                axes[i].push(s.gyro[i]);
                axes[3 + i].push(s.accel[i]);
            }
        }
        axes
    }

    #[test]
    fn the_allan_deviation_of_a_static_run_gives_back_the_noise_density_and_the_random_walk() {
        let cfg = ImuConfig::of(ImuPart::Icm42688);
        let axes = static_run(&cfg, 11, 2000.0);
        // Each triad's three axes are three realisations of one model: their Allan variances
        // are averaged.
        let adev = |triad: &[Vec<f64>], tau: f64| {
            let m = (tau / DT).round() as usize;
            let var = triad
                .iter()
                .map(|y| allan_deviation(y, DT, m).powi(2))
                .sum::<f64>()
                / 3.0;
            var.sqrt()
        };
        for (name, triad, density, walk) in [
            (
                "gyroscope",
                &axes[0..3],
                cfg.gyro_noise_density,
                cfg.gyro_bias_random_walk,
            ),
            (
                "accelerometer",
                &axes[3..6],
                cfg.accel_noise_density,
                cfg.accel_bias_random_walk,
            ),
        ] {
            // Short clusters: the white noise, ADEV(tau) = N / sqrt(tau) (and a trace of the
            // random walk, K sqrt(tau / 3)).
            // Long clusters: the bias random walk, with what is left of the white noise.
            for tau in [0.01, 5.0] {
                let want = (density * density / tau + walk * walk * tau / 3.0).sqrt();
                assert_within(
                    &format!("{name}: ADEV at {tau} s"),
                    adev(triad, tau),
                    want,
                    0.10,
                );
            }
        }
    }

    #[test]
    fn the_turn_on_biases_of_many_vehicles_have_the_configured_spread() {
        let cfg = ImuConfig::of(ImuPart::Icm42688);
        let mut gyro = Vec::new();
        let mut accel = Vec::new();
        for seed in 0..2000 {
            let imu = Imu::new(&cfg, Stream::new(seed, 1), DT, 9.81);
            let (g, a) = imu.biases();
            gyro.extend(g);
            accel.extend(a);
        }
        let (m, s) = mean_std(&gyro);
        assert!(m.abs() < 4.0 * cfg.gyro_turn_on_bias / (gyro.len() as f64).sqrt());
        assert_within("gyro turn-on bias", s, cfg.gyro_turn_on_bias, 0.05);
        assert_within(
            "accel turn-on bias",
            mean_std(&accel).1,
            cfg.accel_turn_on_bias,
            0.05,
        );
    }

    #[test]
    fn the_accelerometer_measures_the_specific_force_in_the_body_frame() {
        let cfg = ImuConfig::of(ImuPart::Ideal);
        let mut imu = Imu::new(&cfg, Stream::new(0, 1), DT, 9.81);
        // Level at rest: +g up the body z axis.
        let at_rest = Kinematics::default();
        let s = imu.sample(0, 0, &Matrix3::identity(), &at_rest);
        assert_eq!(s.accel, [0.0, 0.0, 9.81]);
        // Free fall: nothing.
        let falling = Kinematics {
            acceleration: [0.0, 0.0, -9.81],
            ..Default::default()
        };
        assert_eq!(
            imu.sample(1, 0, &Matrix3::identity(), &falling).accel,
            [0.0; 3]
        );
        // Rolled 90 degrees (and yawed) at rest: R^T (0, 0, g) = (0, g, 0), the body's y axis
        // pointing up.
        let euler = [std::f64::consts::FRAC_PI_2, 0.0, 0.3];
        let rolled = Kinematics {
            euler,
            body_rates: [0.1, -0.2, 0.3],
            ..Default::default()
        };
        let s = imu.sample(2, 0, &rotation(&euler), &rolled);
        assert!((s.accel[0]).abs() < 1e-12 && (s.accel[1] - 9.81).abs() < 1e-12);
        assert!(s.accel[2].abs() < 1e-12, "{:?}", s.accel);
        assert_eq!(s.gyro, [0.1, -0.2, 0.3]);
        assert!(!s.saturated);
    }

    #[test]
    fn a_stuck_imu_repeats_its_last_reading_over_the_window_and_then_reads_on() {
        let cfg = ImuConfig {
            stuck: [0.010, 0.005],
            ..ImuConfig::of(ImuPart::Icm42688)
        };
        let mut stuck = Imu::new(&cfg, Stream::new(3, 1), DT, 9.81).with_stuck(&cfg, DT);
        let mut healthy = Imu::new(&cfg, Stream::new(3, 1), DT, 9.81);
        let r = Matrix3::identity();
        let truth = Kinematics::default();
        let mut frozen = None;
        for k in 0..30u64 {
            let t_ns = k * 1_000_000;
            let (a, b) = (
                stuck.sample(k, t_ns, &r, &truth),
                healthy.sample(k, t_ns, &r, &truth),
            );
            assert_eq!(a.t_ns, t_ns);
            match k {
                9 => frozen = Some(a),
                10..=14 => {
                    let f = frozen.unwrap();
                    assert_eq!((a.gyro, a.accel), (f.gyro, f.accel), "tick {k}");
                    assert_ne!(a.gyro, b.gyro);
                }
                // Outside the window: the readings of the IMU without the fault.
                _ => assert_eq!(a, b, "tick {k}"),
            }
        }
    }

    #[test]
    fn a_reading_beyond_the_range_is_clipped_and_flagged() {
        let cfg = ImuConfig {
            gyro_range: 1.0,
            ..ImuConfig::of(ImuPart::Ideal)
        };
        let mut imu = Imu::new(&cfg, Stream::new(0, 1), DT, 9.81);
        let spinning = Kinematics {
            body_rates: [0.5, -3.0, 2.0],
            ..Default::default()
        };
        let s = imu.sample(0, 0, &Matrix3::identity(), &spinning);
        assert_eq!(s.gyro, [0.5, -1.0, 1.0]);
        assert!(s.saturated);
    }
}
