//! The position fix (GNSS or motion capture), measured at its rate and delivered late:
//!
//! ```text
//! p_m[n] = p[n] + e[n],   e[n] = a e[n-1] + sigma sqrt(1 - a^2) w[n],   a = exp(-dt_s / T_c)
//! ```
//!
//! per axis, with sigma the horizontal (x, y) or vertical (z) standard deviation and T_c the
//! correlation time: e is a first-order Gauss-Markov process started in its stationary
//! distribution (e[0] = sigma w[0]), white noise when T_c = 0 (a = 0). A fix measured at tick
//! k is available at tick k + the latency in ticks; its reading carries both times.

use super::{FixReading, Kinematics, Stream};
use shared_types::config::FixConfig;
use std::collections::VecDeque;

#[derive(Debug, Clone)]
pub struct Fix {
    sigma: [f64; 3],
    /// a = exp(-dt_s / T_c) (0: white).
    a: f64,
    error: [f64; 3],
    started: bool,
    latency_ticks: u64,
    stream: Stream,
    /// Fixes measured and not yet available, oldest first; sized once for the latency.
    in_flight: VecDeque<FixReading>,
    period: u64,
    /// The outage fault: ticks [from, until) measure no fix.
    outage: (u64, u64),
}

impl Fix {
    /// A fix of sample interval `dt_s` (= `period` ticks), late by `latency_ticks`.
    pub fn new(
        cfg: &FixConfig,
        stream: Stream,
        dt_s: f64,
        latency_ticks: u64,
        period: u64,
    ) -> Self {
        let a = if cfg.correlation_time > 0.0 {
            (-dt_s / cfg.correlation_time).exp()
        } else {
            0.0
        };
        let capacity = (latency_ticks / period.max(1)) as usize + 2;
        Self {
            sigma: [cfg.noise[0], cfg.noise[0], cfg.noise[1]],
            a,
            error: [0.0; 3],
            started: false,
            latency_ticks,
            stream,
            in_flight: VecDeque::with_capacity(capacity),
            period: period.max(1),
            outage: (0, 0),
        }
    }

    /// With the outage fault of `cfg` on a plant of tick `dt`: ticks in it measure no fix.
    pub fn with_outage(mut self, cfg: &FixConfig, dt: f64) -> Self {
        if cfg.outage[1] > 0.0 {
            let from = (cfg.outage[0] / dt).round() as u64;
            self.outage = (from, from + (cfg.outage[1] / dt).round() as u64);
        }
        self
    }

    /// Tick `k`: measures when a fix is due, and returns the fix that becomes available at
    /// k, if any.
    /// `dt` is the plant's tick.
    pub fn step(&mut self, k: u64, dt: f64, truth: &Kinematics) -> Option<FixReading> {
        let t_ns = (k as f64 * dt * 1e9).round() as u64;
        let lost = (self.outage.0..self.outage.1).contains(&k);
        if k.is_multiple_of(self.period) && !lost {
            let drive = (1.0 - self.a * self.a).sqrt();
            let mut position = truth.position;
            for (i, p) in position.iter_mut().enumerate() {
                let w = self.stream.normal(k, i as u64);
                self.error[i] = if self.started {
                    self.a * self.error[i] + self.sigma[i] * drive * w
                } else {
                    self.sigma[i] * w
                };
                *p += self.error[i];
            }
            self.started = true;
            let available = k + self.latency_ticks;
            // The queue holds at most latency / period + 1 fixes: never grows past its size.
            if self.in_flight.len() == self.in_flight.capacity() {
                self.in_flight.pop_front();
            }
            self.in_flight.push_back(FixReading {
                measured_ns: t_ns,
                available_ns: (available as f64 * dt * 1e9).round() as u64,
                position,
            });
        }
        match self.in_flight.front() {
            Some(f) if f.available_ns <= t_ns => self.in_flight.pop_front(),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::statistics::{assert_within, mean_std};
    use super::*;
    use shared_types::config::FixSource;

    fn ns(k: u64) -> u64 {
        k * 1_000_000
    }

    /// Every fix of `ticks` ticks of `dt`, each available at once.
    fn fixes(f: &mut Fix, ticks: u64, dt: f64) -> Vec<FixReading> {
        let truth = Kinematics::default();
        (0..ticks)
            .map(|k| f.step(k, dt, &truth).expect("a fix every tick"))
            .collect()
    }

    #[test]
    fn a_fix_arrives_its_latency_after_it_was_measured_with_both_times() {
        let cfg = FixConfig::of(FixSource::Gnss);
        let mut f = Fix::new(&cfg, Stream::new(0, 4), 0.1, 100, 100);
        let truth = Kinematics::default();
        let mut got = Vec::new();
        for k in 0..1000 {
            if let Some(r) = f.step(k, 0.001, &truth) {
                got.push((k, r.measured_ns, r.available_ns));
            }
        }
        assert_eq!(got.len(), 9);
        for (k, measured, available) in got {
            assert_eq!(available, ns(k));
            assert_eq!(measured, ns(k - 100));
        }
    }

    #[test]
    fn an_outage_measures_no_fix_and_the_fixes_come_back_after_it() {
        let cfg = FixConfig {
            outage: [0.3, 0.4],
            ..FixConfig::of(FixSource::Mocap)
        };
        let mut f = Fix::new(&cfg, Stream::new(0, 4), 0.005, 5, 5).with_outage(&cfg, 0.001);
        let truth = Kinematics::default();
        let measured: Vec<u64> = (0..1000)
            .filter_map(|k| f.step(k, 0.001, &truth))
            .map(|r| r.measured_ns / 1_000_000)
            .collect();
        assert!(
            measured.iter().all(|&ms| !(300..700).contains(&ms)),
            "{measured:?}"
        );
        assert!(measured.contains(&295) && measured.contains(&700));
    }

    #[test]
    fn the_error_has_the_configured_spread_and_correlation_time() {
        // A correlation time of 1 s at 10 Hz over 10 000 s: the lag-1 s autocorrelation is
        // exp(-1).
        let cfg = FixConfig {
            correlation_time: 1.0,
            ..FixConfig::of(FixSource::Gnss)
        };
        let mut f = Fix::new(&cfg, Stream::new(9, 4), 0.1, 0, 1);
        let all = fixes(&mut f, 100_000, 0.1);
        let x: Vec<f64> = all.iter().map(|r| r.position[0]).collect();
        let z: Vec<f64> = all.iter().map(|r| r.position[2]).collect();
        assert_within("horizontal", mean_std(&x).1, cfg.noise[0], 0.05);
        assert_within("vertical", mean_std(&z).1, cfg.noise[1], 0.05);
        let (_, s) = mean_std(&x);
        let lag = 10;
        let c = x.windows(lag + 1).map(|w| w[0] * w[lag]).sum::<f64>()
            / ((x.len() - lag) as f64 * s * s);
        assert!((c - (-1.0f64).exp()).abs() < 0.04, "autocorrelation {c}");
        // White (T_c = 0): no correlation from one fix to the next.
        let white = FixConfig::of(FixSource::Mocap);
        let mut f = Fix::new(&white, Stream::new(9, 4), 0.005, 0, 1);
        let x: Vec<f64> = fixes(&mut f, 50_000, 0.005)
            .iter()
            .map(|r| r.position[0])
            .collect();
        let (_, s) = mean_std(&x);
        let c = x.windows(2).map(|w| w[0] * w[1]).sum::<f64>() / ((x.len() - 1) as f64 * s * s);
        assert!(c.abs() < 0.02, "{c}");
        assert_within("mocap", s, white.noise[0], 0.05);
    }
}
