//! The Lyapunov health monitor: does each subsystem's V still decay as the design predicts?
//!
//! Along the design each subsystem's error obeys a Hurwitz linear system ((14), (31), (42)) and
//! its V decays at least as e^(-alpha t), alpha = lambda_min(Q) / lambda_max(P) (eq. (18) as
//! corrected by errata C2). Over a sliding window of W ticks the monitor compares V_i(t) with the
//! bound predicted from W ticks earlier, V_i(t - W) e^(-alpha_i W); see
//! [`shared_types::config::MonitorConfig`] for the test and docs/MONITOR.md for the defaults.
//! A fixed ring of the last W values, allocated once: nothing is allocated per tick.

use shared_types::config::MonitorConfig;
use shared_types::health;

/// The monitor's verdict on one command.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Verdict {
    /// Bit set of [`shared_types::health`] flags.
    pub flags: u32,
    /// Per subsystem (z, x, y, psi): V over its predicted bound (0 below the floor, or before
    /// a full window).
    pub ratio: [f64; 4],
}

/// One monitor per control law (per vehicle).
#[derive(Debug, Clone)]
pub struct Monitor {
    enabled: bool,
    /// e^(-alpha_i W) per subsystem.
    decay: [f64; 4],
    /// e^(-alpha_min W) for the sum of the V's.
    total_decay: f64,
    tolerance: f64,
    total_tolerance: f64,
    floor: f64,
    /// The last W values of (V_z, V_x, V_y, V_psi), oldest at `next` once full.
    ring: Box<[[f64; 4]]>,
    next: usize,
    filled: usize,
}

impl Monitor {
    /// A monitor for decay rates `alpha` (1/s, per subsystem z, x, y, psi) at control period `dt`.
    pub fn new(config: &MonitorConfig, alpha: [f64; 4], dt: f64) -> Self {
        let ticks = ((config.window / dt).round() as usize).max(1);
        let span = ticks as f64 * dt;
        let slowest = alpha.iter().copied().fold(f64::INFINITY, f64::min);
        Self {
            enabled: config.enabled,
            decay: alpha.map(|a| (-a * span).exp()),
            total_decay: (-slowest * span).exp(),
            tolerance: config.tolerance,
            total_tolerance: config.total_tolerance,
            floor: config.floor,
            ring: vec![[0.0; 4]; ticks].into_boxed_slice(),
            next: 0,
            filled: 0,
        }
    }

    /// The window, ticks.
    pub fn window_ticks(&self) -> usize {
        self.ring.len()
    }

    /// Forgets the history (a law handed control back after a failsafe starts afresh).
    pub fn reset(&mut self) {
        self.next = 0;
        self.filled = 0;
    }

    /// Takes this tick's (V_z, V_x, V_y, V_psi) and judges it against the value one window ago.
    pub fn observe(&mut self, v: [f64; 4]) -> Verdict {
        if !self.enabled {
            return Verdict::default();
        }
        let w = self.ring.len();
        let verdict = if self.filled == w {
            let old = self.ring[self.next];
            self.judge(&old, &v)
        } else {
            Verdict::default()
        };
        self.ring[self.next] = v;
        self.next = (self.next + 1) % w;
        self.filled = (self.filled + 1).min(w);
        verdict
    }

    fn judge(&self, old: &[f64; 4], v: &[f64; 4]) -> Verdict {
        let mut verdict = Verdict::default();
        let total_now: f64 = v.iter().sum();
        let total_old: f64 = old.iter().sum();
        let total_ratio = total_now / (total_old.max(self.floor) * self.total_decay);
        // A non-finite V is growth without bound (NaN compares false, so test it apart).
        let total_grows = !total_ratio.is_finite() || total_ratio > self.total_tolerance;
        for i in 0..4 {
            let ratio = if !v[i].is_finite() {
                f64::INFINITY
            } else if v[i] < self.floor {
                0.0
            } else {
                v[i] / (old[i].max(self.floor) * self.decay[i])
            };
            verdict.ratio[i] = ratio;
            if ratio > self.tolerance && total_grows {
                verdict.flags |= health::SUBSYSTEMS[i];
            }
        }
        verdict
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> MonitorConfig {
        MonitorConfig {
            window: 0.01,
            ..MonitorConfig::default()
        }
    }

    const ALPHA: [f64; 4] = [1.5, 3.9, 3.9, 9.9];
    const DT: f64 = 1e-3;

    #[test]
    fn decay_at_the_designed_rate_is_never_flagged() {
        let mut m = Monitor::new(&config(), ALPHA, DT);
        assert_eq!(m.window_ticks(), 10);
        for k in 0..2000 {
            let t = k as f64 * DT;
            let v = ALPHA.map(|a| 5.0 * (-a * t).exp());
            let verdict = m.observe(v);
            assert_eq!(verdict.flags, 0, "tick {k}: {verdict:?}");
            if k >= 10 {
                // Exactly the predicted decay: ratio 1 while above the floor.
                for (i, r) in verdict.ratio.iter().enumerate() {
                    assert!(*r == 0.0 || (r - 1.0).abs() < 1e-9, "{i}: {r}");
                }
            }
        }
    }

    #[test]
    fn growth_is_flagged_within_one_window_and_names_the_subsystem() {
        let mut m = Monitor::new(&config(), ALPHA, DT);
        let mut first = None;
        for k in 0..200u64 {
            let t = k as f64 * DT;
            // y decays until 50 ms, then grows at 100 1/s; the others decay.
            let mut v = ALPHA.map(|a| 0.5 * (-a * t).exp());
            if k >= 50 {
                v[2] = 0.5 * (-ALPHA[2] * 0.05).exp() * (100.0 * (t - 0.05)).exp();
            }
            let verdict = m.observe(v);
            assert_eq!(verdict.flags & !health::LYAPUNOV_Y, 0, "{verdict:?}");
            if verdict.flags != 0 && first.is_none() {
                first = Some(k);
            }
        }
        // e^(100 W + alpha W) > 2 needs W > 6.7 ms: flagged within the 10-tick window.
        let k = first.expect("the growth must be flagged");
        assert!((50..=60).contains(&k), "first flag at tick {k}");
    }

    #[test]
    fn tiny_values_below_the_floor_are_healthy_however_they_grow() {
        let mut m = Monitor::new(&config(), ALPHA, DT);
        for k in 0..100 {
            // Integrator noise: 1e-14 growing a million-fold stays under the floor.
            let v = [1e-14 * 1.2f64.powi(k), 0.0, 1e-9, 1e-12];
            assert_eq!(m.observe(v), Verdict::default(), "tick {k}");
        }
    }

    #[test]
    fn one_subsystem_gaining_what_another_loses_is_coupling_not_divergence() {
        let mut m = Monitor::new(&config(), ALPHA, DT);
        for k in 0..100 {
            let t = k as f64 * DT;
            // The sum decays faster than its slowest rate while psi grows from zero.
            let moved = 0.3 * (1.0 - (-20.0 * t).exp());
            let v = [
                0.2 * (-ALPHA[0] * t).exp(),
                0.0,
                (-10.0 * t).exp() - moved,
                moved,
            ];
            let verdict = m.observe(v);
            assert_eq!(verdict.flags, 0, "tick {k}: {verdict:?}");
            if k == 10 {
                assert!(verdict.ratio[3] > 2.0, "psi grew: {verdict:?}");
            }
        }
    }

    #[test]
    fn a_non_finite_value_is_flagged_and_reset_forgets_the_history() {
        let mut m = Monitor::new(&config(), ALPHA, DT);
        for _ in 0..10 {
            m.observe([1.0; 4]);
        }
        let verdict = m.observe([1.0, f64::NAN, 1.0, 1.0]);
        assert_eq!(verdict.flags, health::LYAPUNOV_X, "{verdict:?}");
        m.reset();
        assert_eq!(m.observe([1e6; 4]), Verdict::default());
    }

    #[test]
    fn a_disabled_monitor_says_nothing() {
        let c = MonitorConfig {
            enabled: false,
            ..config()
        };
        let mut m = Monitor::new(&c, ALPHA, DT);
        for k in 0..50 {
            assert_eq!(m.observe([f64::from(k).exp(); 4]), Verdict::default());
        }
    }
}
