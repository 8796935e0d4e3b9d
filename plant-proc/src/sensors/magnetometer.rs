//! The magnetometer:
//!
//! ```text
//! m_m[n] = R[n]^T m_e + b_hi + sigma_m w[n]
//! ```
//!
//! m_e the earth's field in the earth frame, R = R(alpha) of eq. (4) (body to earth), b_hi
//! the hard-iron offset in the body frame (what calibration left), sigma_m the white noise per
//! axis. Soft iron and the vehicle's own currents are not modelled.
//!
//! A fault, `disturbance = { start, duration, field = d }`: over that window an extra field d
//! (earth frame: a power line, a steel structure) adds to the earth's,
//! m_m[n] = R[n]^T (m_e + d) + b_hi + sigma_m w[n].

use super::{MagnetometerReading, Stream};
use nalgebra::{Matrix3, Vector3};
use shared_types::config::MagnetometerConfig;

#[derive(Debug, Clone)]
pub struct Magnetometer {
    field: Vector3<f64>,
    hard_iron: [f64; 3],
    noise: f64,
    stream: Stream,
    /// The disturbance fault: ticks [from, until) read the earth's field plus `extra`.
    disturbed: (u64, u64),
    extra: Vector3<f64>,
}

impl Magnetometer {
    pub fn new(cfg: &MagnetometerConfig, stream: Stream) -> Self {
        Self {
            field: Vector3::from(cfg.field),
            hard_iron: cfg.hard_iron,
            noise: cfg.noise,
            stream,
            disturbed: (0, 0),
            extra: Vector3::zeros(),
        }
    }

    /// With the disturbance fault of `cfg` on a plant of tick `dt`.
    pub fn with_disturbance(mut self, cfg: &MagnetometerConfig, dt: f64) -> Self {
        let d = &cfg.disturbance;
        if d.duration > 0.0 {
            let from = (d.start / dt).round() as u64;
            self.disturbed = (from, from + (d.duration / dt).round() as u64);
            self.extra = Vector3::from(d.field);
        }
        self
    }

    /// The sample of tick `k`, `r` = R(alpha) of the tick.
    pub fn sample(&mut self, k: u64, t_ns: u64, r: &Matrix3<f64>) -> MagnetometerReading {
        let b = if (self.disturbed.0..self.disturbed.1).contains(&k) {
            r.transpose() * (self.field + self.extra)
        } else {
            r.transpose() * self.field
        };
        let mut field = [b.x, b.y, b.z];
        for (i, f) in field.iter_mut().enumerate() {
            *f += self.hard_iron[i];
            if self.noise > 0.0 {
                *f += self.noise * self.stream.normal(k, i as u64);
            }
        }
        MagnetometerReading { t_ns, field }
    }
}

#[cfg(test)]
mod tests {
    use super::super::statistics::{assert_within, mean_std};
    use super::*;
    use crate::dynamics::rotation;
    use shared_types::config::MagnetometerPart;

    #[test]
    fn the_field_turns_with_the_body_and_carries_the_hard_iron_and_the_noise() {
        let cfg = MagnetometerConfig::of(MagnetometerPart::Ist8310);
        let mut m = Magnetometer::new(&cfg, Stream::new(5, 3));
        let euler = [0.2, -0.1, 1.0];
        let r = rotation(&euler);
        let want = r.transpose() * Vector3::from(cfg.field);
        let mut errors = [Vec::new(), Vec::new(), Vec::new()];
        for k in 0..20_000 {
            let s = m.sample(k, 0, &r);
            for i in 0..3 {
                errors[i].push(s.field[i] - want[i] - cfg.hard_iron[i]);
            }
        }
        for e in &errors {
            let (mean, std) = mean_std(e);
            assert!(
                mean.abs() < 4.0 * cfg.noise / (e.len() as f64).sqrt(),
                "{mean}"
            );
            assert_within("noise", std, cfg.noise, 0.05);
        }
        // Ideal: the heading is in the reading: a yaw of psi turns the horizontal field by -psi.
        let mut ideal = Magnetometer::new(
            &MagnetometerConfig::of(MagnetometerPart::Ideal),
            Stream::new(0, 3),
        );
        let s = ideal.sample(0, 0, &rotation(&[0.0, 0.0, 0.5]));
        let heading = -s.field[1].atan2(s.field[0]);
        assert!((heading - 0.5).abs() < 1e-12, "{heading}");
    }

    #[test]
    fn a_disturbance_adds_its_earth_frame_field_over_its_window_only() {
        let mut cfg = MagnetometerConfig::of(MagnetometerPart::Ideal);
        cfg.disturbance.start = 0.02;
        cfg.disturbance.duration = 0.01;
        cfg.disturbance.field = [0.0, 20.0, 0.0];
        let mut m = Magnetometer::new(&cfg, Stream::new(0, 3)).with_disturbance(&cfg, 0.001);
        let r = rotation(&[0.0, 0.0, std::f64::consts::FRAC_PI_2]);
        let plain = r.transpose() * Vector3::from(cfg.field);
        let disturbed = r.transpose() * (Vector3::from(cfg.field) + Vector3::new(0.0, 20.0, 0.0));
        for k in 0..40u64 {
            let s = Vector3::from(m.sample(k, 0, &r).field);
            let want = if (20..30).contains(&k) {
                disturbed
            } else {
                plain
            };
            assert!(
                (s - want).norm() < 1e-12,
                "tick {k}: {s:?} against {want:?}"
            );
        }
        // Yawed 90 degrees: the body's x axis points along the earth's y.
        assert!((disturbed - plain - Vector3::new(20.0, 0.0, 0.0)).norm() < 1e-12);
    }
}
