//! The barometer, as altitude above the start:
//!
//! ```text
//! h_m[n] = z[n] + d[n] + sigma_h w[n],    d[n] = d[n-1] + sigma_d sqrt(dt_s) w_d[n],  d[0] = 0
//! ```
//!
//! sigma_h the white noise of one reading (m), sigma_d the drift's random walk (m/sqrt(s)),
//! dt_s the sample interval.

use super::{BarometerReading, Kinematics, Stream};
use shared_types::config::BarometerConfig;

#[derive(Debug, Clone)]
pub struct Barometer {
    noise: f64,
    /// sigma_d sqrt(dt_s).
    step: f64,
    offset: f64,
    stream: Stream,
}

impl Barometer {
    pub fn new(cfg: &BarometerConfig, stream: Stream, dt_s: f64) -> Self {
        Self {
            noise: cfg.noise,
            step: cfg.drift * dt_s.sqrt(),
            offset: 0.0,
            stream,
        }
    }

    pub fn sample(&mut self, k: u64, t_ns: u64, truth: &Kinematics) -> BarometerReading {
        if self.step > 0.0 && k > 0 {
            self.offset += self.step * self.stream.normal(k, 1);
        }
        let mut altitude = truth.position[2] + self.offset;
        if self.noise > 0.0 {
            altitude += self.noise * self.stream.normal(k, 0);
        }
        BarometerReading { t_ns, altitude }
    }
}

#[cfg(test)]
mod tests {
    use super::super::statistics::{assert_within, mean_std};
    use super::*;
    use shared_types::config::BarometerPart;

    #[test]
    fn the_noise_and_the_drift_are_as_configured() {
        let cfg = BarometerConfig::of(BarometerPart::Ms5611);
        let dt_s = 1.0 / cfg.rate_hz;
        let truth = Kinematics {
            position: [0.0, 0.0, 2.0],
            ..Default::default()
        };
        // Readings of 400 vehicles over 100 s: the difference of readings `lag` apart has the
        // variance sigma_d^2 lag dt_s + 2 sigma_h^2.
        let lag = 1000;
        let mut short = Vec::new();
        let mut long = Vec::new();
        for seed in 0..400 {
            let mut b = Barometer::new(&cfg, Stream::new(seed, 2), dt_s);
            let h: Vec<f64> = (0..=lag as u64 * 5)
                .map(|k| b.sample(k, 0, &truth).altitude)
                .collect();
            short.push(h[0] - 2.0);
            short.push(h[1] - h[0]);
            long.extend((0..5).map(|j| h[(j + 1) * lag] - h[j * lag]));
        }
        let lag_s = lag as f64 * dt_s;
        let (m, _) = mean_std(&short);
        assert!(m.abs() < 0.02, "{m}");
        let first: Vec<f64> = short.iter().step_by(2).copied().collect();
        assert_within("one reading's noise", mean_std(&first).1, cfg.noise, 0.05);
        let want = (cfg.drift * cfg.drift * lag_s + 2.0 * cfg.noise * cfg.noise).sqrt();
        assert_within("readings 20 s apart", mean_std(&long).1, want, 0.05);
    }
}
