//! The slalom reference of eqs. (45)-(46), with analytic time derivatives up to snap.
//!
//! eq. (45): x_ref = v_x^* t, y_ref = A_ref sin(2 pi f_ref x_ref(t)), z_ref = const (1 m). The
//! reference is a function of time only (errata R3); v_x^* is the reference speed (the paper's
//! "v_x,ref", renamed, errata C3). With Omega = 2 pi f_ref v_x^* (rad/s) and
//! phi = 2 pi f_ref x_ref:
//!
//! * y_ref      =  A sin(phi)
//! * y_ref'     =  A Omega cos(phi)
//! * y_ref''    = -A Omega^2 sin(phi)
//! * y_ref'''   = -A Omega^3 cos(phi)
//! * y_ref''''  =  A Omega^4 sin(phi)
//!
//! x_ref has x' = v_x^* and no higher derivatives; z_ref has none.
//!
//! psi_ref is not defined by the paper (errata R6): either a constant, or the path tangent
//! psi_ref = atan2(y_ref', x_ref') with
//! psi' = (x' y'' - y' x'') / (x'^2 + y'^2) and
//! psi'' = (x' y''' - y' x''') / n - psi' n' / n, n = x'^2 + y'^2, n' = 2 (x' x'' + y' y'').
//! Since x' = v_x^* > 0, psi_ref stays in (-pi/2, pi/2) and never wraps.

use crate::photogrammetry::SceneGeometry;
use shared_types::config::{positive, FrequencyMode, InvalidValue, PlannerConfig, PsiMode};
use shared_types::{Header, ReferenceSample};
use std::f64::consts::PI;

/// f_ref as printed in eq. (46) and used in eq. (45) (2 pi f_ref = 0.250 pi), cycles/m.
pub const PAPER_ROUNDED_FREQUENCY: f64 = 0.125;

/// The slalom of eq. (45). Immutable; evaluating it allocates nothing and reads no clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slalom {
    amplitude: f64,
    speed: f64,
    altitude: f64,
    frequency: f64,
    wavenumber: f64,
    psi_mode: PsiMode,
    psi_constant: f64,
}

impl Slalom {
    /// Builds the slalom from the planner settings and the measured scene.
    ///
    /// eq. (46): f_ref = 1 / (2 (W_s1 + W_s2 + T_t)) in [`FrequencyMode::Scene`] (1/7.984 =
    /// 0.125250... cycles/m for the paper's scene, errata R1), or the printed 0.125 in
    /// [`FrequencyMode::PaperRounded`].
    pub fn new(cfg: &PlannerConfig, geometry: &SceneGeometry) -> Result<Self, InvalidValue> {
        cfg.validate()?;
        let frequency = match cfg.frequency {
            FrequencyMode::Scene => {
                let f =
                    1.0 / (2.0 * (geometry.w_s1.value + geometry.w_s2.value + geometry.t_t.value));
                positive("f_ref = 1/(2 (W_s1 + W_s2 + T_t)) of the scene", f)?;
                f
            }
            FrequencyMode::PaperRounded => PAPER_ROUNDED_FREQUENCY,
        };
        Ok(Self {
            amplitude: cfg.amplitude,
            speed: cfg.speed,
            altitude: cfg.altitude,
            frequency,
            wavenumber: 2.0 * PI * frequency,
            psi_mode: cfg.psi_mode,
            psi_constant: cfg.psi_constant,
        })
    }

    /// A_ref, m.
    pub fn amplitude(&self) -> f64 {
        self.amplitude
    }
    /// v_x^*, m/s.
    pub fn speed(&self) -> f64 {
        self.speed
    }
    /// z_ref, m.
    pub fn altitude(&self) -> f64 {
        self.altitude
    }
    /// f_ref, cycles/m.
    pub fn frequency(&self) -> f64 {
        self.frequency
    }
    /// T_ref = 1 / f_ref, m.
    pub fn period(&self) -> f64 {
        1.0 / self.frequency
    }
    /// 2 pi f_ref, rad/m.
    pub fn wavenumber(&self) -> f64 {
        self.wavenumber
    }
    /// Omega = 2 pi f_ref v_x^*, rad/s.
    pub fn angular_rate(&self) -> f64 {
        self.wavenumber * self.speed
    }
    pub fn psi_mode(&self) -> PsiMode {
        self.psi_mode
    }
    /// Largest planar speed along the path, sqrt(v^2 + (A Omega)^2), m/s.
    pub fn max_planar_speed(&self) -> f64 {
        self.speed.hypot(self.amplitude * self.angular_rate())
    }

    /// eq. (45) in the plane: (x_ref, y_ref) at time t, m. Same arithmetic as [`Slalom::at_time`].
    pub fn planar_position(&self, t: f64) -> [f64; 2] {
        let x = self.speed * t;
        [x, self.amplitude * (self.wavenumber * x).sin()]
    }

    /// The reference for tick k: t = k * dt, header seq = k, sim_time_ns = round(k dt 1e9),
    /// version = CONTRACT_VERSION, publish_time_ns = 0, flags = 0.
    pub fn sample(&self, k: u64, dt: f64) -> ReferenceSample {
        let t = k as f64 * dt;
        let sim_time_ns = (k as f64 * dt * 1e9).round() as u64;
        self.evaluate(Header::new(k, sim_time_ns), t)
    }

    /// The reference at time t, s. Header: seq = 0, sim_time_ns = round(t 1e9) (0 for t < 0).
    pub fn at_time(&self, t: f64) -> ReferenceSample {
        self.evaluate(Header::new(0, (t * 1e9).round() as u64), t)
    }

    fn evaluate(&self, header: Header, t: f64) -> ReferenceSample {
        let a = self.amplitude;
        let v = self.speed;
        let omega = self.wavenumber * v;
        // eq. (45): x_ref = v t, phi = 2 pi f_ref x_ref.
        let x = v * t;
        let (s, c) = (self.wavenumber * x).sin_cos();
        let a1 = a * omega;
        let a2 = a1 * omega;
        let a3 = a2 * omega;
        let a4 = a3 * omega;
        let y = [a * s, a1 * c, -a2 * s, -a3 * c, a4 * s];
        let z = self.altitude;
        let psi = match self.psi_mode {
            PsiMode::Constant => [self.psi_constant, 0.0, 0.0],
            PsiMode::PathTangent => path_tangent([v, 0.0, 0.0], [y[1], y[2], y[3]]),
        };
        ReferenceSample {
            header,
            position: [x, y[0], z],
            velocity: [v, y[1], 0.0],
            acceleration: [0.0, y[2], 0.0],
            jerk: [0.0, y[3], 0.0],
            snap: [0.0, y[4], 0.0],
            psi,
        }
    }
}

/// psi = atan2(y', x') and its first two derivatives, from (x', x'', x''') and (y', y'', y''').
fn path_tangent(x: [f64; 3], y: [f64; 3]) -> [f64; 3] {
    let psi = y[0].atan2(x[0]);
    let n = x[0] * x[0] + y[0] * y[0];
    let n_dot = 2.0 * (x[0] * x[1] + y[0] * y[1]);
    let psi_dot = (x[0] * y[1] - y[0] * x[1]) / n;
    let psi_ddot = (x[0] * y[2] - y[0] * x[2]) / n - psi_dot * n_dot / n;
    [psi, psi_dot, psi_ddot]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::photogrammetry::Scene;
    use shared_types::CONTRACT_VERSION;

    fn geometry() -> SceneGeometry {
        Scene::paper().unwrap().measure().unwrap()
    }

    fn slalom(cfg: &PlannerConfig) -> Slalom {
        Slalom::new(cfg, &geometry()).unwrap()
    }

    fn tangent() -> PlannerConfig {
        PlannerConfig {
            psi_mode: PsiMode::PathTangent,
            ..PlannerConfig::default()
        }
    }

    /// eq. (46), errata R1: 1/(2 (0.75 + 0.522 + 2.72)) = 1/7.984 = 0.1252505... cycles/m in
    /// Scene mode; the printed 0.125 in PaperRounded mode.
    #[test]
    fn frequency_modes_eq46() {
        let s = slalom(&PlannerConfig::default());
        assert!(
            (s.frequency() - 1.0 / 7.984).abs() < 1e-15,
            "{}",
            s.frequency()
        );
        assert!((s.frequency() - 0.125_250_501).abs() < 1e-9);
        assert!((s.wavenumber() - 0.786_97).abs() < 1e-5);
        let rounded = slalom(&PlannerConfig {
            frequency: FrequencyMode::PaperRounded,
            ..PlannerConfig::default()
        });
        assert_eq!(rounded.frequency(), 0.125);
        // eq. (45) as printed: 2 pi f_ref = 0.250 pi.
        assert!((rounded.wavenumber() - 0.25 * PI).abs() < 1e-15);
    }

    /// eq. (45) at t = 0: x_ref = y_ref = 0, z_ref = 1, y_ref' = A_ref 2 pi f_ref v_x^*.
    #[test]
    fn initial_point_eq45() {
        let s = slalom(&tangent());
        let r = s.at_time(0.0);
        assert_eq!(r.position, [0.0, 0.0, 1.0]);
        let y_dot = 4.25 * 2.0 * PI * (1.0 / 7.984) * 0.5;
        assert!((r.velocity[1] - y_dot).abs() < 1e-14, "{}", r.velocity[1]);
        assert_eq!(r.velocity[0], 0.5);
        // Path tangent at t = 0: atan(A 2 pi f) = 1.28 rad (errata R6).
        assert!((r.psi[0] - (y_dot / 0.5).atan()).abs() < 1e-15);
        assert!((r.psi[0] - 1.280).abs() < 1e-3, "{}", r.psi[0]);
    }

    /// eq. (45): x_ref = v t and y_ref = A sin(2 pi f x_ref) at arbitrary times; the apexes
    /// x = T_ref/4 + n T_ref/2 give y_ref = +-A_ref.
    #[test]
    fn position_follows_eq45() {
        let s = slalom(&PlannerConfig::default());
        for t in [0.3, 7.0, 19.1, 39.999] {
            let r = s.at_time(t);
            assert!((r.position[0] - 0.5 * t).abs() < 1e-15);
            let y = 4.25 * (2.0 * PI * (0.5 * t) / 7.984).sin();
            assert!((r.position[1] - y).abs() < 1e-12, "{t}");
            assert_eq!(r.position[2], 1.0);
        }
        for n in 0..5u32 {
            let x_apex = 7.984 / 4.0 + n as f64 * 7.984 / 2.0;
            let y = s.planar_position(x_apex / 0.5)[1];
            let expected = if n.is_multiple_of(2) { 4.25 } else { -4.25 };
            assert!((y - expected).abs() < 1e-12, "{n}: {y}");
        }
    }

    /// Analytic derivatives of eq. (45) (velocity, acceleration, jerk, snap of x, y, z) and of the
    /// path tangent psi_ref (psi', psi'') against central finite differences of the next lower
    /// derivative, (g(t+h) - g(t-h)) / 2h, with h = 1e-4 s: truncation (h Omega)^2/6 ~ 3e-10 and
    /// rounding ~1e-12 relative. Tolerance: 1e-6 of the derivative's amplitude.
    #[test]
    fn analytic_derivatives_match_central_differences() {
        let s = slalom(&tangent());
        let h = 1e-4;
        let omega = s.angular_rate();
        let a = s.amplitude();
        // Amplitude scale of each y derivative (A Omega^n) and of psi', psi'' (their sup norm over
        // a period, estimated on a grid).
        let grid: Vec<ReferenceSample> = (0..4000).map(|i| s.at_time(i as f64 * 0.01)).collect();
        let sup = |f: &dyn Fn(&ReferenceSample) -> f64| {
            grid.iter().map(f).fold(0.0, |m: f64, v| m.max(v.abs()))
        };
        let psi_dot_scale = sup(&|r| r.psi[1]);
        let psi_ddot_scale = sup(&|r| r.psi[2]);
        assert!(psi_dot_scale > 0.1 && psi_ddot_scale > 0.01);
        type Get = fn(&ReferenceSample) -> [f64; 3];
        let chain: [(&str, Get, Get, [f64; 3]); 4] = [
            (
                "velocity",
                |r| r.position,
                |r| r.velocity,
                [0.5, a * omega, 1.0],
            ),
            (
                "acceleration",
                |r| r.velocity,
                |r| r.acceleration,
                [1.0, a * omega.powi(2), 1.0],
            ),
            (
                "jerk",
                |r| r.acceleration,
                |r| r.jerk,
                [1.0, a * omega.powi(3), 1.0],
            ),
            (
                "snap",
                |r| r.jerk,
                |r| r.snap,
                [1.0, a * omega.powi(4), 1.0],
            ),
        ];
        for t in [0.0, 0.77, 3.9, 10.0, 17.3, 25.51, 39.9] {
            let (rp, r, rm) = (s.at_time(t + h), s.at_time(t), s.at_time(t - h));
            for (name, lower, upper, scale) in chain {
                let analytic = upper(&r);
                for i in 0..3 {
                    let fd = (lower(&rp)[i] - lower(&rm)[i]) / (2.0 * h);
                    assert!(
                        (fd - analytic[i]).abs() <= 1e-6 * scale[i],
                        "{name}[{i}] at t = {t}: analytic {} vs central difference {fd}",
                        analytic[i]
                    );
                }
            }
            let fd = (rp.psi[0] - rm.psi[0]) / (2.0 * h);
            assert!(
                (fd - r.psi[1]).abs() <= 1e-6 * psi_dot_scale,
                "psi' at {t}: {} vs {fd}",
                r.psi[1]
            );
            let fd = (rp.psi[1] - rm.psi[1]) / (2.0 * h);
            assert!(
                (fd - r.psi[2]).abs() <= 1e-6 * psi_ddot_scale,
                "psi'' at {t}: {} vs {fd}",
                r.psi[2]
            );
        }
    }

    /// Constant psi_ref mode: (psi, 0, 0).
    #[test]
    fn constant_psi_mode() {
        let s = slalom(&PlannerConfig {
            psi_constant: 0.5,
            ..PlannerConfig::default()
        });
        for t in [0.0, 1.0, 33.3] {
            assert_eq!(s.at_time(t).psi, [0.5, 0.0, 0.0]);
        }
    }

    /// sample(k, dt): t_k = k dt, header seq = k, sim_time_ns = round(k dt 1e9), contract version;
    /// bit-identical to at_time(k dt) in every field and across calls.
    #[test]
    fn sample_header_and_determinism() {
        let s = slalom(&tangent());
        let dt = 1e-3;
        for k in [0u64, 1, 999, 12_345, 39_999, 40_000] {
            let r = s.sample(k, dt);
            assert_eq!(r.header.seq, k);
            assert_eq!(r.header.sim_time_ns, (k as f64 * dt * 1e9).round() as u64);
            assert_eq!(r.header.sim_time_ns, k * 1_000_000);
            assert_eq!(r.header.version, CONTRACT_VERSION);
            assert_eq!(r.header.publish_time_ns, 0);
            let again = s.sample(k, dt);
            assert_eq!(r, again);
            let mut at = s.at_time(k as f64 * dt);
            at.header = r.header;
            assert_eq!(at, r);
        }
    }

    /// The two frequency modes differ by up to 0.134 m in y_ref over 40 s (errata R1).
    #[test]
    fn rounded_frequency_drift_matches_errata_r1() {
        let scene = slalom(&PlannerConfig::default());
        let rounded = slalom(&PlannerConfig {
            frequency: FrequencyMode::PaperRounded,
            ..PlannerConfig::default()
        });
        let max = (0..=40_000)
            .map(|k| {
                (scene.sample(k, 1e-3).position[1] - rounded.sample(k, 1e-3).position[1]).abs()
            })
            .fold(0.0, f64::max);
        assert!((max - 0.134).abs() < 0.001, "{max}");
    }

    #[test]
    fn invalid_config_is_refused() {
        let err = Slalom::new(
            &PlannerConfig {
                speed: 0.0,
                ..PlannerConfig::default()
            },
            &geometry(),
        )
        .unwrap_err();
        assert_eq!(err.field, "planner.speed");
    }
}
