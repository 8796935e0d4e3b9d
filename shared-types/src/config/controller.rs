//! `[controller]`: gains of Table 2, derivative mode, limits, allocation, integral action.

use super::validate::{invalid, non_negative, positive, InvalidValue};
use serde::{Deserialize, Serialize};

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
    /// The Lyapunov health monitor (`[controller.monitor]`).
    pub monitor: MonitorConfig,
}

/// `[controller.monitor]`: the Lyapunov health monitor. Along the design every subsystem's V
/// decays at least as e^(-alpha t), alpha = lambda_min(Q) / lambda_max(P) (eq. (18), errata C2).
/// Over a sliding window of `window` seconds the monitor flags subsystem i when
/// V_i(t) > `tolerance` max(V_i(t - W), `floor`) e^(-alpha_i W) and V_i(t) >= `floor`, while the
/// sum of the four V's did not decay by its own slowest rate either (V_sum(t) > `total_tolerance`
/// max(V_sum(t - W), `floor`) e^(-alpha_min W)): a subsystem gaining what another loses through
/// the coupling of the full model is not flagged. Defaults and their reasons: docs/MONITOR.md.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MonitorConfig {
    /// Monitor on (the flags and ratios are 0 when off).
    pub enabled: bool,
    /// Sliding window W, s (rounded to whole control periods, at least one).
    pub window: f64,
    /// Growth factor over the predicted decay that flags a subsystem (> 1).
    pub tolerance: f64,
    /// Growth factor of the sum of the V's over its predicted decay that must also be exceeded.
    pub total_tolerance: f64,
    /// V below this is healthy (and stands for V in the ratio's denominator when smaller).
    pub floor: f64,
}

impl Default for MonitorConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            window: 0.04,
            tolerance: 2.0,
            total_tolerance: 1.0,
            floor: 0.01,
        }
    }
}

impl MonitorConfig {
    pub fn validate(&self) -> Result<(), InvalidValue> {
        if !(self.window.is_finite() && self.window > 0.0 && self.window <= 10.0) {
            return Err(invalid(
                "controller.monitor.window",
                self.window,
                "must be in (0, 10] seconds",
            ));
        }
        if !(self.tolerance.is_finite() && self.tolerance >= 1.0) {
            return Err(invalid(
                "controller.monitor.tolerance",
                self.tolerance,
                "must be a finite factor >= 1",
            ));
        }
        if !(self.total_tolerance.is_finite() && self.total_tolerance > 0.0) {
            return Err(invalid(
                "controller.monitor.total_tolerance",
                self.total_tolerance,
                "must be a finite factor > 0",
            ));
        }
        positive("controller.monitor.floor", self.floor)
    }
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
            monitor: MonitorConfig::default(),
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
        self.monitor.validate()
    }

    /// True when some integral gain is set.
    pub fn has_integral(&self) -> bool {
        self.integral_gains.iter().any(|k| *k > 0.0)
    }
}
