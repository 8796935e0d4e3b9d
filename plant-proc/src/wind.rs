//! The air and the sensors: steady wind plus Dryden turbulence (the disturbances F_d, M_d of
//! eq. (1) through the vehicle's drag), and white noise on the state the controller is given.
//!
//! Everything random here is a pure function of a seed and a tick index (a counter-based
//! splitmix64 hash, no crate, no global state): the same scenario gives the same gusts and the
//! same noise in process and through the three processes, bit for bit.
//!
//! # Dryden gusts
//!
//! Taylor's frozen-turbulence hypothesis with airspeed V turns the Dryden spatial spectra into time
//! filters with time constants T_i = L_i / V. Driven by unit two-sided white noise n(t):
//!
//! * longitudinal: H_u(s) = sigma_u sqrt(2 T_u) / (1 + T_u s)
//! * lateral, vertical: H_v(s) = sigma_v sqrt(T_v) (1 + sqrt(3) T_v s) / (1 + T_v s)^2
//!
//! (the MIL-F-8785C forms; the factors make the variances exactly sigma^2: for H_v,
//! (1/2 pi) int |H_v|^2 dw = sigma^2 T_v (1/2 pi) (2 pi / T_v)). The second-order filter is the
//! cascade x1 = n / (1 + T s), x2 = x1 / (1 + T s), y = K (sqrt(3) x1 + (1 - sqrt(3)) x2),
//! discretised exactly for white noise held over a tick (ZOH), and started in its stationary
//! distribution (covariance P = [[1/2T, 1/4T], [1/4T, 1/4T]] from A P + P A^T + B B^T = 0), so
//! gusts are present from t = 0. V = max(|v_steady|, 1 m/s). Wind axes: u along the horizontal
//! mean wind (earth x without one), v horizontal across it, w up.

use shared_types::config::{StateNoiseConfig, WindConfig};
use shared_types::VehicleState;

/// Lowest airspeed V used to turn the length scales into time constants, m/s.
pub const MIN_GUST_AIRSPEED: f64 = 1.0;

/// splitmix64's output function (Steele, Lea, Flood 2014): a bijective 64-bit mixer.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A uniform number in (0, 1] from 64 random bits (53 of them).
#[inline]
fn unit_interval(bits: u64) -> f64 {
    ((bits >> 11) + 1) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A standard normal number that depends only on (seed, k, i): chained splitmix64 hashing of the
/// three counters, then Box-Muller on two derived uniforms.
#[inline]
pub fn gaussian(seed: u64, k: u64, i: u64) -> f64 {
    let h = mix64(mix64(mix64(seed ^ 0x9E37_79B9_7F4A_7C15) ^ k) ^ i);
    let u1 = unit_interval(mix64(h ^ 0x2545_F491_4F6C_DD1D));
    let u2 = unit_interval(mix64(h ^ 0x6A09_E667_F3BC_C909));
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// One Dryden component as a discrete filter (first order for u, second order for v and w).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Component {
    /// Output gain K (sigma sqrt(2T) or sigma sqrt(T)).
    gain: f64,
    /// a = exp(-dt / T).
    a: f64,
    /// Input gain of x1 per unit-variance sample: (1 - a) / sqrt(dt).
    b1: f64,
    /// x2 <- a x2 + c21 x1 + b2 n (second order only).
    c21: f64,
    b2: f64,
    second_order: bool,
    x1: f64,
    x2: f64,
}

impl Component {
    fn new(
        sigma: f64,
        length: f64,
        airspeed: f64,
        dt: f64,
        second_order: bool,
        n: [f64; 2],
    ) -> Self {
        let t = length / airspeed;
        let a = (-dt / t).exp();
        let h = dt / t;
        let inv_sqrt_dt = 1.0 / dt.sqrt();
        let (gain, x1, x2) = if second_order {
            let s = 1.0 / (8.0 * t).sqrt();
            (
                sigma * t.sqrt(),
                (0.5 / t).sqrt() * n[0],
                s * n[0] + s * n[1],
            )
        } else {
            (sigma * (2.0 * t).sqrt(), (0.5 / t).sqrt() * n[0], 0.0)
        };
        Self {
            gain,
            a,
            b1: (1.0 - a) * inv_sqrt_dt,
            c21: h * a,
            b2: (1.0 - a - h * a) * inv_sqrt_dt,
            second_order,
            x1,
            x2,
        }
    }

    #[inline]
    fn output(&self) -> f64 {
        if self.second_order {
            self.gain * (3f64.sqrt() * self.x1 + (1.0 - 3f64.sqrt()) * self.x2)
        } else {
            self.gain * self.x1
        }
    }

    /// One tick with the unit-variance sample `n` held over it.
    #[inline]
    fn advance(&mut self, n: f64) {
        if self.second_order {
            self.x2 = self.a * self.x2 + self.c21 * self.x1 + self.b2 * n;
        }
        self.x1 = self.a * self.x1 + self.b1 * n;
    }
}

/// Steady wind plus Dryden gusts, advanced once per tick; the wind velocity is held over a tick.
#[derive(Debug, Clone, PartialEq)]
pub struct Wind {
    steady: [f64; 3],
    /// (cos chi, sin chi) of the mean wind's heading chi.
    heading: [f64; 2],
    components: Option<[Component; 3]>,
    seed: u64,
    tick: u64,
    velocity: [f64; 3],
}

impl Wind {
    /// The wind of `cfg` for tick period `dt`, at tick 0.
    pub fn new(cfg: &WindConfig, dt: f64) -> Self {
        let [wx, wy, _] = cfg.steady;
        let horizontal = wx.hypot(wy);
        let heading = if horizontal > 0.0 {
            [wx / horizontal, wy / horizontal]
        } else {
            [1.0, 0.0]
        };
        let airspeed = norm3(&cfg.steady).max(MIN_GUST_AIRSPEED);
        let init = |i: u64| {
            [
                gaussian(cfg.seed, u64::MAX, 2 * i),
                gaussian(cfg.seed, u64::MAX, 2 * i + 1),
            ]
        };
        let components = cfg.has_gusts().then(|| {
            [0usize, 1, 2].map(|i| {
                Component::new(
                    cfg.gust_intensity[i],
                    cfg.gust_length_scale[i],
                    airspeed,
                    dt,
                    i > 0,
                    init(i as u64),
                )
            })
        });
        let mut wind = Self {
            steady: cfg.steady,
            heading,
            components,
            seed: cfg.seed,
            tick: 0,
            velocity: cfg.steady,
        };
        wind.update_velocity();
        wind
    }

    /// Wind velocity over the current tick, earth frame, m/s.
    pub fn velocity(&self) -> [f64; 3] {
        self.velocity
    }

    /// The gust part (velocity - steady), earth frame, m/s.
    pub fn gust(&self) -> [f64; 3] {
        [
            self.velocity[0] - self.steady[0],
            self.velocity[1] - self.steady[1],
            self.velocity[2] - self.steady[2],
        ]
    }

    /// Moves to the next tick.
    pub fn advance(&mut self) {
        if let Some(c) = self.components.as_mut() {
            for (i, comp) in c.iter_mut().enumerate() {
                comp.advance(gaussian(self.seed, self.tick, i as u64));
            }
        }
        self.tick += 1;
        self.update_velocity();
    }

    fn update_velocity(&mut self) {
        let Some(c) = &self.components else {
            self.velocity = self.steady;
            return;
        };
        let (u, v, w) = (c[0].output(), c[1].output(), c[2].output());
        let [ch, sh] = self.heading;
        self.velocity = [
            self.steady[0] + ch * u - sh * v,
            self.steady[1] + sh * u + ch * v,
            self.steady[2] + w,
        ];
    }
}

fn norm3(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// White Gaussian noise on the state given to the controller; the noise of tick k depends only on
/// the seed and k (so every caller at tick k sees the same measured state).
#[derive(Debug, Clone, PartialEq)]
pub struct StateNoise {
    cfg: StateNoiseConfig,
}

impl StateNoise {
    /// None when every standard deviation is 0.
    pub fn new(cfg: &StateNoiseConfig) -> Option<Self> {
        (!cfg.is_off()).then(|| Self { cfg: cfg.clone() })
    }

    /// Adds the noise of tick `k` to `s` (position, velocity, Euler angles with psi wrapped into
    /// (-pi, pi], body rates; the rotor speeds are left exact).
    pub fn apply(&self, k: u64, s: &mut VehicleState) {
        let c = &self.cfg;
        let seed = c.seed;
        let groups: [(&mut [f64; 3], f64, u64); 4] = [
            (&mut s.position, c.position_std, 0),
            (&mut s.velocity, c.velocity_std, 3),
            (&mut s.euler, c.angle_std, 6),
            (&mut s.body_rates, c.rate_std, 9),
        ];
        for (values, std, first) in groups {
            if std > 0.0 {
                for (j, v) in values.iter_mut().enumerate() {
                    *v += std * gaussian(seed, k, first + j as u64);
                }
            }
        }
        s.euler[2] = crate::plant::wrap_pi(s.euler[2]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats(x: &[f64]) -> (f64, f64) {
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        (mean, var.sqrt())
    }

    #[test]
    fn gaussian_is_standard_normal_and_deterministic() {
        let x: Vec<f64> = (0..200_000).map(|k| gaussian(7, k, 3)).collect();
        let (m, s) = stats(&x);
        assert!(m.abs() < 0.01 && (s - 1.0).abs() < 0.01, "{m} {s}");
        // Fourth moment 3 (normal), neighbours uncorrelated.
        let k4 = x.iter().map(|v| v.powi(4)).sum::<f64>() / x.len() as f64;
        assert!((k4 - 3.0).abs() < 0.1, "{k4}");
        let c1 = x.windows(2).map(|w| w[0] * w[1]).sum::<f64>() / x.len() as f64;
        assert!(c1.abs() < 0.01, "{c1}");
        assert_eq!(gaussian(7, 12, 3), gaussian(7, 12, 3));
        assert_ne!(gaussian(7, 12, 3), gaussian(8, 12, 3));
        assert_ne!(gaussian(7, 12, 3), gaussian(7, 12, 4));
    }

    /// The gusts have the configured standard deviations and the Dryden correlations: the
    /// longitudinal autocorrelation is exp(-tau/T), the lateral one (1 - tau/2T) exp(-tau/T)
    /// (zero at tau = 2T).
    #[test]
    fn dryden_gusts_have_the_configured_statistics() {
        let cfg = WindConfig {
            drag: 0.3,
            steady: [0.0, 3.0, 0.0],
            gust_intensity: [1.0, 0.8, 0.5],
            gust_length_scale: [3.0, 3.0, 1.5],
            seed: 11,
            ..WindConfig::default()
        };
        let dt = 1e-3;
        let mut w = Wind::new(&cfg, dt);
        let n = 2_000_000;
        let mut g = vec![[0.0; 3]; n];
        for row in g.iter_mut() {
            *row = w.gust();
            w.advance();
        }
        // Wind axes: u along +y (the mean wind), v along -x, w up.
        let u: Vec<f64> = g.iter().map(|r| r[1]).collect();
        let v: Vec<f64> = g.iter().map(|r| -r[0]).collect();
        let ww: Vec<f64> = g.iter().map(|r| r[2]).collect();
        for (x, sigma) in [(&u, 1.0), (&v, 0.8), (&ww, 0.5)] {
            let (m, s) = stats(x);
            // 2000 s of a process with T = 1 s: about 1000 correlation times, a few % of spread.
            assert!(m.abs() < 0.1 * sigma, "mean {m}");
            assert!((s / sigma - 1.0).abs() < 0.06, "std {s} vs {sigma}");
        }
        let corr = |x: &[f64], lag: usize| {
            let (m, s) = stats(x);
            x.iter()
                .zip(&x[lag..])
                .map(|(a, b)| (a - m) * (b - m))
                .sum::<f64>()
                / ((x.len() - lag) as f64 * s * s)
        };
        // T = L / V = 1 s (u, v), 0.5 s (w).
        assert!(
            (corr(&u, 1000) - (-1f64).exp()).abs() < 0.06,
            "{}",
            corr(&u, 1000)
        );
        assert!(corr(&v, 2000).abs() < 0.06, "{}", corr(&v, 2000));
        assert!((corr(&v, 1000) - 0.5 * (-1f64).exp()).abs() < 0.06);
        // Same seed, same gusts.
        let mut a = Wind::new(&cfg, dt);
        let mut b = Wind::new(&cfg, dt);
        for _ in 0..1000 {
            a.advance();
            b.advance();
        }
        assert_eq!(a.velocity(), b.velocity());
    }

    #[test]
    fn steady_wind_without_gusts_is_constant() {
        let cfg = WindConfig {
            drag: 0.3,
            steady: [3.0, 0.0, 0.0],
            ..WindConfig::default()
        };
        let mut w = Wind::new(&cfg, 1e-3);
        for _ in 0..10 {
            assert_eq!(w.velocity(), [3.0, 0.0, 0.0]);
            w.advance();
        }
    }

    #[test]
    fn state_noise_depends_on_the_tick_only() {
        let cfg = StateNoiseConfig {
            position_std: 0.01,
            angle_std: 0.002,
            ..StateNoiseConfig::default()
        };
        let noise = StateNoise::new(&cfg).unwrap();
        let mut a = VehicleState::default();
        let mut b = VehicleState::default();
        noise.apply(5, &mut a);
        noise.apply(5, &mut b);
        assert_eq!(a, b);
        assert_ne!(a.position, [0.0; 3]);
        assert_eq!(
            a.velocity, [0.0; 3],
            "velocity_std = 0 leaves velocity exact"
        );
        assert!(StateNoise::new(&StateNoiseConfig::default()).is_none());
    }
}
