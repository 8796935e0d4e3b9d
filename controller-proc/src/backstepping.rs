//! The backstepping laws of Section 4: altitude (13), longitudinal x via theta (24)+(30),
//! lateral y via phi (34)+(38) and yaw (41), errata C7, C8 and E11 corrected.
//!
//! Saturation awareness (all off by default, the paper's law unchanged):
//!
//! * `controller.allocation = "thrust-priority"`: u1 is limited to what the rotors can give
//!   before the attitude references are computed from it (so s_ref uses the thrust the vehicle
//!   will get), and the command then goes through [`Allocator`] (rotor forces in [F_lo, F_hi]).
//! * `controller.integral_gains`: integral action on the position errors. The law tracks the
//!   shifted reference p_ref - k_i xi with xi_dot = zeta(e), e = p - p_ref, where
//!   zeta(e) = e / sqrt(1 + (e/e_z)^2) is a smooth integration zone (zeta ~ e for |e| << e_z,
//!   |zeta| < e_z = `controller.integral_zone`). The shift's derivatives, k_i d^n/dt^n zeta(e)
//!   for n = 0..3, follow from the state and model (8) (e', e'', e''' are what the exact
//!   derivatives already use), so the derivatives stay exact: for |e| << e_z each error obeys
//!   (s^2 + (k_1 + k_2) s + k_1 k_2)(s + k_i) e = 0 on model (8), and e -> 0 under a constant
//!   disturbance. Anti-windup: the zone bounds the integration rate (a smooth conditional
//!   integration: xi integrates at full rate only while the error is small), and
//!   |k_i xi| <= `controller.integral_limit` (clamping). `controller.integral_freeze = true` also
//!   freezes xi while the command is saturated (rotor, tilt or thrust limit); it is off by default
//!   because switching the shift's derivative terms on and off every tick of a saturated transient
//!   injects steps of k_i zeta into the reference velocity (docs/ACTUATORS.md: with the paper's step
//!   start it turns a recovery into a divergence).

use crate::allocation::{Allocator, RotorLimits};
use crate::jet::{Affine, Jet};
use crate::lyapunov::{LyapunovError, Quadratic};
use crate::model::euler_rates;
use crate::monitor::Monitor;
use crate::{ControlLaw, ControlOutput};
use nalgebra::Matrix2;
use shared_types::config::{
    Allocation, ControllerConfig, DerivativeMode, InvalidValue, VehicleParams,
};
use shared_types::{saturation, ReferenceSample, VehicleState};

/// Errors of building a controller.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControllerError {
    #[error(transparent)]
    Invalid(#[from] InvalidValue),
    #[error("Lyapunov function of the {subsystem} subsystem: {source}")]
    Lyapunov {
        subsystem: &'static str,
        source: LyapunovError,
    },
}

/// The tracking errors and virtual controls of the last step (for tests, logs and plots).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Errors {
    /// eq. (11): (e_z1, e_z2).
    pub z: [f64; 2],
    /// eqs. (20)-(21): (e_x1, e_x2).
    pub x: [f64; 2],
    /// eqs. (25), (28): (e_theta1, e_theta2).
    pub theta: [f64; 2],
    /// eqs. (32)-(33): (e_y1, e_y2).
    pub y: [f64; 2],
    /// eqs. (34), (36): (e_phi1, e_phi2).
    pub phi: [f64; 2],
    /// eq. (39): (e_psi1, e_psi2).
    pub psi: [f64; 2],
    /// eq. (24): s_theta_ref and its first two time derivatives (after the tilt limit).
    pub s_theta_ref: [f64; 3],
    /// eq. (34): s_phi_ref and its first two time derivatives (after the tilt limit).
    pub s_phi_ref: [f64; 3],
    /// eq. (27): omega_theta_ref and its time derivative.
    pub omega_theta_ref: [f64; 2],
    /// eq. (36): omega_phi_ref and its time derivative.
    pub omega_phi_ref: [f64; 2],
    /// The integral states' reference shifts k_i xi = (x, y, z), m.
    pub integral_shift: [f64; 3],
}

/// Memory of the finite-difference variant.
#[derive(Debug, Clone, Copy, Default)]
struct FiniteDifference {
    valid: bool,
    theta: DifferenceAxis,
    phi: DifferenceAxis,
}

/// Memory of the finite-difference variant for one tilt axis (theta or phi).
#[derive(Debug, Clone, Copy, Default)]
struct DifferenceAxis {
    s: f64,
    omega_ref: f64,
}

impl DifferenceAxis {
    /// Finite-difference variant: replaces the analytic first derivatives of s_ref.
    fn sine(&mut self, s: Jet, valid: bool, dt: f64) -> Jet {
        let d = if valid { (s.v - self.s) / dt } else { 0.0 };
        self.s = s.v;
        Jet::known(s.v, d, 0.0)
    }

    /// Finite-difference variant: replaces omega_ref_dot by a backward difference.
    fn rate(&mut self, w_ref: f64, valid: bool, dt: f64) -> Affine {
        let out = if valid {
            Affine::constant((w_ref - self.omega_ref) / dt)
        } else {
            Affine::default()
        };
        self.omega_ref = w_ref;
        out
    }
}

/// The position reference the law tracks, p_ref - k_i xi (the reference itself without integral
/// action), up to its second derivative, and what its higher derivatives need.
#[derive(Debug, Clone, Copy)]
struct TrackedReference {
    /// p_ref - k_i xi, m.
    position: [f64; 3],
    /// Its first derivative, m/s.
    velocity: [f64; 3],
    /// Its second derivative, m/s^2.
    acceleration: [f64; 3],
    /// zeta and its e-derivatives per axis (zero without integral action).
    zeta: [[f64; 4]; 3],
    /// e' = v - v_ref per axis (zero without integral action).
    e_d: [f64; 3],
}

/// The attitude along model (8), shared by the subsystems.
#[derive(Debug, Clone, Copy)]
struct Attitude {
    /// Euler-angle rates, eq. (5).
    w_phi: f64,
    w_theta: f64,
    w_psi: f64,
    /// w_p of eq. (6).
    wp: f64,
    s_phi: Jet,
    c_phi: Jet,
    s_theta: Jet,
    c_theta: Jet,
    s_psi: Jet,
    c_psi: Jet,
    /// The cosines kept away from zero (divisors).
    c_phi_g: Jet,
    c_theta_g: Jet,
    c_psi_g: Jet,
}

/// Result of the yaw law, eq. (41).
#[derive(Debug, Clone, Copy)]
struct YawLaw {
    /// (e_psi1, e_psi2).
    errors: [f64; 2],
    u4: f64,
    /// psi_ddot along model (8) under u4.
    psi_dd: f64,
}

/// Result of the altitude law, eq. (13).
#[derive(Debug, Clone, Copy)]
struct AltitudeLaw {
    /// (e_z1, e_z2).
    errors: [f64; 2],
    /// u1 (after the thrust limits) with its derivatives along model (8).
    u1: Jet,
}

/// Result of one horizontal chain: x via theta (u2) or y via phi (u3).
#[derive(Debug, Clone, Copy)]
struct TiltChain {
    /// Position errors (e_1, e_2).
    position: [f64; 2],
    /// Angle errors (e_1, e_2).
    angle: [f64; 2],
    /// s_ref after the tilt limit (and the finite-difference variant).
    s_ref: Jet,
    /// omega_ref and its time derivative (affine in (u2, u3)).
    w_ref: f64,
    w_ref_d: Affine,
    /// The input law, affine in (u2, u3) through omega_ref_dot.
    input: Affine,
}

/// Which tilt axis a step is for (its finite-difference memory).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TiltAxis {
    Theta,
    Phi,
}

/// One tilt angle's state along model (8): sine and cosine (jets), Euler-angle rate, the
/// guarded cosine (divisor), and its first gain.
#[derive(Debug, Clone, Copy)]
struct Tilt {
    s: Jet,
    c: Jet,
    w: f64,
    c_g: Jet,
    k1: f64,
}

/// The paper's backstepping controller, designed on model (8).
#[derive(Debug, Clone)]
pub struct Backstepping {
    vehicle: VehicleParams,
    gains: ControllerConfig,
    dt: f64,
    max_sine: f64,
    min_thrust: f64,
    v_z: Quadratic,
    v_x: Quadratic,
    v_theta: Quadratic,
    v_y: Quadratic,
    v_phi: Quadratic,
    v_psi: Quadratic,
    fd: FiniteDifference,
    last: Errors,
    /// Highest u1 the law asks for (infinite without allocation), N.
    max_thrust: f64,
    allocator: Option<Allocator>,
    /// Integral action is configured.
    integral: bool,
    /// xi = int (p - p_ref) dt per axis, m s.
    xi: [f64; 3],
    /// k_i where xi is integrating (its derivative terms), 0 where it is frozen.
    xi_rate_gain: [f64; 3],
    /// The Lyapunov health monitor of this law.
    monitor: Monitor,
}

/// Saturation flags that freeze the integrators (anti-windup by conditional integration).
const WINDUP_FLAGS: u32 = saturation::ROTOR_LIMIT
    | saturation::TILT_THETA
    | saturation::TILT_PHI
    | saturation::THRUST_MIN;

/// A cosine kept at least `min` away from zero, sign preserved; flags when it had to act.
fn guard_cosine(c: Jet, min: f64, flags: &mut u32) -> Jet {
    if c.v.abs() < min {
        *flags |= saturation::COSINE_GUARD;
        Jet::constant(if c.v < 0.0 { -min } else { min })
    } else {
        c
    }
}

/// Wraps an angle difference into (-pi, pi].
fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w <= -PI {
        w + TAU
    } else {
        w
    }
}

/// w_p of eq. (6): w_{p,1} - w_{p,2} + w_{p,3} - w_{p,4}.
pub fn rotor_relative_speed(rotor_speeds: &[f64; 4]) -> f64 {
    rotor_speeds[0] - rotor_speeds[1] + rotor_speeds[2] - rotor_speeds[3]
}

impl Backstepping {
    /// `dt` is the control period (used by the finite-difference variant and the integrators).
    /// Refuses `allocation = "thrust-priority"`, which needs the rotor limits: use
    /// [`Backstepping::with_limits`] or [`crate::from_scenario`].
    pub fn new(
        vehicle: &VehicleParams,
        gains: &ControllerConfig,
        dt: f64,
    ) -> Result<Self, ControllerError> {
        Self::with_limits(vehicle, gains, dt, None)
    }

    /// As [`Backstepping::new`], knowing the rotor force limits the allocation works with
    /// (required by `allocation = "thrust-priority"`, ignored otherwise).
    pub fn with_limits(
        vehicle: &VehicleParams,
        gains: &ControllerConfig,
        dt: f64,
        limits: Option<RotorLimits>,
    ) -> Result<Self, ControllerError> {
        vehicle.validate()?;
        gains.validate()?;
        shared_types::config::positive("plant.dt", dt)?;
        let g = gains;
        let identity = Matrix2::identity();
        let quad = |subsystem: &'static str, a: Matrix2<f64>, q: Matrix2<f64>| {
            Quadratic::new(a, q).map_err(|source| ControllerError::Lyapunov { subsystem, source })
        };
        let cascade = |k1: f64, k2: f64| Matrix2::new(-k1, 1.0, 0.0, -k2);
        let weight = vehicle.mass * vehicle.gravity;
        let mut min_thrust = g.min_thrust_ratio * weight;
        let mut max_thrust = f64::INFINITY;
        let allocator = match g.allocation {
            Allocation::None => None,
            Allocation::ThrustPriority => {
                let Some(limits) = limits else {
                    return Err(ControllerError::Invalid(shared_types::config::invalid(
                        "controller.allocation",
                        "\"thrust-priority\"",
                        "needs the rotor force limits: build the controller with \
                         controller::from_scenario (or Backstepping::with_limits)",
                    )));
                };
                let limits = RotorLimits::new(limits.force_min, limits.force_max)?;
                let a = Allocator::new(limits, vehicle.yaw_moment_ratio(), g.torque_headroom);
                let (lo, hi) = a.thrust_range();
                if hi <= weight {
                    return Err(ControllerError::Invalid(shared_types::config::invalid(
                        "controller.torque_headroom",
                        g.torque_headroom,
                        "leaves no thrust above the weight: 4 (F_hi - h (F_hi - F_lo)) <= m g",
                    )));
                }
                min_thrust = min_thrust.max(lo);
                max_thrust = hi;
                Some(a)
            }
        };
        let xi_rate_gain = g.integral_gains;
        let v_z = quad(
            "altitude",
            Matrix2::new(-g.kz1, 1.0, -g.k3, -g.k4),
            identity * g.qz,
        )?;
        let v_x = quad("x", cascade(g.kx1, g.kx2), identity)?;
        let v_theta = quad("theta", cascade(g.ktheta1, g.ktheta2), identity)?;
        let v_y = quad("y", cascade(g.ky1, g.ky2), identity)?;
        let v_phi = quad("phi", cascade(g.kphi1, g.kphi2), identity)?;
        let v_psi = quad("yaw", cascade(g.kpsi1, g.kpsi2), identity)?;
        // eq. (18): each V decays at alpha = lambda_min(Q) / lambda_max(P); a cascade's sum
        // at the slower of its two rates.
        let alpha = [
            v_z.decay_rate(&(identity * g.qz)),
            v_x.decay_rate(&identity).min(v_theta.decay_rate(&identity)),
            v_y.decay_rate(&identity).min(v_phi.decay_rate(&identity)),
            v_psi.decay_rate(&identity),
        ];
        Ok(Self {
            vehicle: vehicle.clone(),
            gains: gains.clone(),
            dt,
            max_sine: g.max_tilt_deg.to_radians().sin(),
            min_thrust,
            // eq. (14) and (17); eq. (42) for yaw.
            v_z,
            v_x,
            v_theta,
            v_y,
            v_phi,
            v_psi,
            monitor: Monitor::new(&g.monitor, alpha, dt),
            fd: FiniteDifference::default(),
            last: Errors::default(),
            max_thrust,
            allocator,
            integral: g.has_integral(),
            xi: [0.0; 3],
            xi_rate_gain,
        })
    }

    /// The integral states xi = int (p - p_ref) dt, m s.
    pub fn integral_state(&self) -> [f64; 3] {
        self.xi
    }

    /// Errors and virtual controls of the last step.
    pub fn errors(&self) -> &Errors {
        &self.last
    }

    /// The altitude Lyapunov function V_z of eq. (15) (P_z from eq. (17)).
    pub fn altitude_lyapunov(&self) -> &Quadratic {
        &self.v_z
    }

    fn step(&mut self, state: &VehicleState, r: &ReferenceSample) -> ControlOutput {
        let mut flags = 0u32;
        // Model (8) is written in Euler-angle rates; the plant reports body rates: eq. (5).
        let rates = euler_rates(&state.euler, &state.body_rates);
        let tracked = self.tracked_reference(state, r);
        let yaw = self.yaw(state.euler[2], rates, r.psi);
        let att = self.attitude(state, rates, yaw.psi_dd, &mut flags);
        let altitude = self.altitude(state, r, &tracked, &att, &mut flags);
        let u1_j = altitude.u1;
        let u1 = u1_j.v;
        let x = self.x_via_theta(state, r, &tracked, &att, u1_j, &mut flags);
        let y = self.y_via_phi(state, r, &tracked, &att, u1_j, &mut flags);
        if self.gains.derivative != DerivativeMode::Analytic {
            self.fd.valid = true;
        }

        let (u2, u3) = solve_inputs(x.input, y.input, &mut flags);
        let mut u = [u1, u2, u3, yaw.u4];
        if let Some(a) = &self.allocator {
            u = a.allocate(u, &mut flags);
        }
        if self.integral {
            self.integrate(state, r, flags);
        }

        // Evaluate the affine second derivatives at the chosen inputs for the diagnostics.
        let ki = self.gains.integral_gains;
        let [e_z1, e_z2] = altitude.errors;
        let [e_x1, e_x2] = x.position;
        let [e_theta1, e_theta2] = x.angle;
        let [e_y1, e_y2] = y.position;
        let [e_phi1, e_phi2] = y.angle;
        let [e_psi1, e_psi2] = yaw.errors;
        let (s_theta_ref, s_phi_ref) = (x.s_ref, y.s_ref);
        self.last = Errors {
            z: [e_z1, e_z2],
            x: [e_x1, e_x2],
            theta: [e_theta1, e_theta2],
            y: [e_y1, e_y2],
            phi: [e_phi1, e_phi2],
            psi: [e_psi1, e_psi2],
            s_theta_ref: [s_theta_ref.v, s_theta_ref.d, s_theta_ref.dd.eval(u2, u3)],
            s_phi_ref: [s_phi_ref.v, s_phi_ref.d, s_phi_ref.dd.eval(u2, u3)],
            omega_theta_ref: [x.w_ref, x.w_ref_d.eval(u2, u3)],
            omega_phi_ref: [y.w_ref, y.w_ref_d.eval(u2, u3)],
            integral_shift: [ki[0] * self.xi[0], ki[1] * self.xi[1], ki[2] * self.xi[2]],
        };
        let lyapunov = [
            self.v_z.value(e_z1, e_z2),
            self.v_x.value(e_x1, e_x2) + self.v_theta.value(e_theta1, e_theta2),
            self.v_y.value(e_y1, e_y2) + self.v_phi.value(e_phi1, e_phi2),
            self.v_psi.value(e_psi1, e_psi2),
        ];
        let verdict = self.monitor.observe(lyapunov);
        ControlOutput {
            u,
            saturation: flags,
            lyapunov,
            health: verdict.flags,
            lyapunov_ratio: verdict.ratio,
        }
    }

    /// The position reference the law tracks. Integral action: the law tracks p_ref - k_i xi. Its
    /// derivatives, -k_i (p - p_ref)^(n), are known from the state (n <= 1) or along model (8)
    /// (n = 2, 3: set in the subsystems, once the thrust accelerations are known).
    fn tracked_reference(&self, state: &VehicleState, r: &ReferenceSample) -> TrackedReference {
        let mut t = TrackedReference {
            position: r.position,
            velocity: r.velocity,
            acceleration: r.acceleration,
            zeta: [[0.0; 4]; 3],
            e_d: [0.0; 3],
        };
        if self.integral {
            let ki = self.gains.integral_gains;
            let kd = self.xi_rate_gain;
            let [p0, v0, a0] = [r.position, r.velocity, r.acceleration];
            // zeta and its e-derivatives per axis, and e' = v - v_ref.
            for i in 0..3 {
                t.zeta[i] = integration_zone(state.position[i] - p0[i], self.gains.integral_zone);
                t.e_d[i] = state.velocity[i] - v0[i];
                t.position[i] = p0[i] - ki[i] * self.xi[i];
                t.velocity[i] = v0[i] - kd[i] * t.zeta[i][0];
                t.acceleration[i] = a0[i] - kd[i] * t.zeta[i][1] * t.e_d[i];
            }
        }
        t
    }

    /// Yaw, eqs. (39)-(41): e_psi1, e_psi2 and the input u4 of eq. (41).
    fn yaw(&self, psi: f64, rates: [f64; 3], psi_ref: [f64; 3]) -> YawLaw {
        let g = &self.gains;
        let (jx, jy, jz) = (self.vehicle.jx, self.vehicle.jy, self.vehicle.jz);
        let [w_phi, w_theta, w_psi] = rates;
        let [psi_r, psi_r_d, psi_r_dd] = psi_ref;
        let e_psi1 = wrap_angle(psi - psi_r);
        let w_psi_ref = psi_r_d - g.kpsi1 * e_psi1;
        let e_psi2 = w_psi - w_psi_ref;
        let w_psi_ref_d = psi_r_dd + g.kpsi1 * g.kpsi1 * e_psi1 - g.kpsi1 * e_psi2;
        let u4 = -(jx - jy) * w_phi * w_theta + jz * w_psi_ref_d - g.kpsi2 * jz * e_psi2;
        // psi_ddot along model (8) (errata E11: gain 1/J_z) under u4: eq. (42).
        let psi_dd = w_psi_ref_d - g.kpsi2 * e_psi2;
        YawLaw {
            errors: [e_psi1, e_psi2],
            u4,
            psi_dd,
        }
    }

    /// Angle jets along model (8): omega_dot is affine in (u2, u3). `psi_dd` is psi_ddot under
    /// the yaw law (42).
    fn attitude(
        &self,
        state: &VehicleState,
        rates: [f64; 3],
        psi_dd: f64,
        flags: &mut u32,
    ) -> Attitude {
        let veh = &self.vehicle;
        let l = veh.arm_length;
        let (jx, jy, jz, jp) = (veh.jx, veh.jy, veh.jz, veh.jp);
        let min_cosine = self.gains.min_cosine;
        let [phi, theta, psi] = state.euler;
        let [w_phi, w_theta, w_psi] = rates;
        let wp = rotor_relative_speed(&state.rotor_speeds);
        let f_phi = (jy - jz) / jx * w_theta * w_psi - jp / jx * wp * w_theta;
        let f_theta = (jz - jx) / jy * w_phi * w_psi + jp / jy * wp * w_phi;
        let phi_j = Jet::new(
            phi,
            w_phi,
            Affine {
                c: f_phi,
                u2: 0.0,
                u3: l / jx,
            },
        );
        let theta_j = Jet::new(
            theta,
            w_theta,
            Affine {
                c: f_theta,
                u2: l / jy,
                u3: 0.0,
            },
        );
        let psi_j = Jet::known(psi, w_psi, psi_dd);
        let (s_phi, c_phi) = (phi_j.sin(), phi_j.cos());
        let (s_theta, c_theta) = (theta_j.sin(), theta_j.cos());
        let (s_psi, c_psi) = (psi_j.sin(), psi_j.cos());
        Attitude {
            w_phi,
            w_theta,
            w_psi,
            wp,
            s_phi,
            c_phi,
            s_theta,
            c_theta,
            s_psi,
            c_psi,
            c_phi_g: guard_cosine(c_phi, min_cosine, flags),
            c_theta_g: guard_cosine(c_theta, min_cosine, flags),
            c_psi_g: guard_cosine(c_psi, min_cosine, flags),
        }
    }

    /// Altitude, eqs. (11)-(13): e_z1, e_z2 and the thrust u1 of eq. (13), with its first two
    /// derivatives along model (8) (from eq. (14)) for the horizontal chains.
    fn altitude(
        &self,
        state: &VehicleState,
        r: &ReferenceSample,
        t: &TrackedReference,
        att: &Attitude,
        flags: &mut u32,
    ) -> AltitudeLaw {
        let veh = &self.vehicle;
        let g = &self.gains;
        let m = veh.mass;
        let z = state.position[2];
        let vz = state.velocity[2];
        let (zr, zr_d, zr_dd) = (t.position[2], t.velocity[2], t.acceleration[2]);
        let mut zr_ddd = r.jerk[2];
        let mut zr_dddd = r.snap[2];
        let (zeta, e_d, kd) = (&t.zeta[2], t.e_d[2], self.xi_rate_gain[2]);

        // Altitude, eqs. (11)-(13); v_z,ref := z_ref_dot, so (13)'s v_zref - z_ref_dot = 0 (C1).
        let kz1 = g.kz1;
        let e_z1 = z - zr;
        let e_z2 = vz - zr_d + kz1 * e_z1;
        let n = veh.gravity + zr_dd - kz1 * (e_z2 - kz1 * e_z1) - g.k3 * e_z1 - g.k4 * e_z2;
        let tilt = att.c_phi_g * att.c_theta_g;
        let u1_raw = m * n / tilt.v;
        let u1_j = if u1_raw < self.min_thrust {
            *flags |= saturation::THRUST_MIN;
            Jet::constant(self.min_thrust)
        } else if u1_raw > self.max_thrust {
            // Thrust-priority allocation: the law uses the thrust the rotors can give.
            *flags |= saturation::ROTOR_LIMIT;
            Jet::constant(self.max_thrust)
        } else {
            // Along model (8) with (13): v_z_dot = N - g exactly, so N's derivatives follow (14).
            let e_z1_d = vz - zr_d;
            let e_z2_d = (n - veh.gravity) - zr_dd + kz1 * e_z1_d;
            // z_dd = N - g along model (8) with (13).
            let e_dd = (n - veh.gravity) - r.acceleration[2];
            if self.integral {
                zr_ddd = r.jerk[2] - kd * zeta_rate2(zeta, e_d, e_dd);
            }
            let n_d = zr_ddd - kz1 * (e_z2_d - kz1 * e_z1_d) - g.k3 * e_z1_d - g.k4 * e_z2_d;
            if self.integral {
                let e_ddd = n_d - r.jerk[2];
                zr_dddd = r.snap[2] - kd * zeta_rate3(zeta, e_d, e_dd, e_ddd);
            }
            let e_z1_dd = (n - veh.gravity) - zr_dd;
            let e_z2_dd = n_d - zr_ddd + kz1 * e_z1_dd;
            let n_dd = zr_dddd - kz1 * (e_z2_dd - kz1 * e_z1_dd) - g.k3 * e_z1_dd - g.k4 * e_z2_dd;
            Jet::known(n, n_d, n_dd).scale(m).over(tilt)
        };
        AltitudeLaw {
            errors: [e_z1, e_z2],
            u1: u1_j,
        }
    }

    /// The tracked reference's third and fourth derivatives on the horizontal axis `i` (0: x,
    /// 1: y), given the thrust acceleration `a` of model (8) on that axis (the reference's own
    /// jerk and snap without integral action).
    fn reference_jerk_snap(
        &self,
        r: &ReferenceSample,
        t: &TrackedReference,
        i: usize,
        a: Jet,
    ) -> (f64, f64) {
        if !self.integral {
            return (r.jerk[i], r.snap[i]);
        }
        // x_dd = a_x, x_ddd = a_x' along model (8) (y likewise).
        let (zeta, e_d, kd) = (&t.zeta[i], t.e_d[i], self.xi_rate_gain[i]);
        let e2 = a.v - r.acceleration[i];
        let e3 = a.d - r.jerk[i];
        (
            r.jerk[i] - kd * zeta_rate2(zeta, e_d, e2),
            r.snap[i] - kd * zeta_rate3(zeta, e_d, e2, e3),
        )
    }

    /// The tilt angle's own step, one form for pitch (eqs. (25)-(29)) and roll (eqs. (35)-(37)):
    /// e_1 = sin(angle) - s_ref, omega_ref = (s_ref' - k_1 e_1) / cos(angle), e_2 = omega -
    /// omega_ref, and omega_ref' (affine in (u2, u3)); in the finite-difference variant s_ref'
    /// and omega_ref' are backward differences. Returns (s_ref as used, (e_1, e_2), omega_ref,
    /// omega_ref').
    fn angle_chain(&mut self, axis: TiltAxis, s_ref: Jet, a: Tilt) -> (Jet, [f64; 2], f64, Affine) {
        let finite_difference = self.gains.derivative != DerivativeMode::Analytic;
        let (valid, dt) = (self.fd.valid, self.dt);
        let memory = match axis {
            TiltAxis::Theta => &mut self.fd.theta,
            TiltAxis::Phi => &mut self.fd.phi,
        };
        let s_ref = if finite_difference {
            memory.sine(s_ref, valid, dt)
        } else {
            s_ref
        };
        let e1 = a.s.v - s_ref.v;
        let e1_d = a.c.v * a.w - s_ref.d;
        let w_ref = (s_ref.d - a.k1 * e1) / a.c_g.v;
        let e2 = a.w - w_ref;
        let w_ref_d = s_ref
            .dd
            .plus(-a.k1 * e1_d)
            .scale(1.0 / a.c_g.v)
            .plus(w_ref * a.s.v * a.w / a.c_g.v);
        let w_ref_d = if finite_difference {
            memory.rate(w_ref, valid, dt)
        } else {
            w_ref_d
        };
        (s_ref, [e1, e2], w_ref, w_ref_d)
    }

    /// Longitudinal x via theta: the x errors of eqs. (19)-(23), the reference s_theta_ref of
    /// eq. (24), the pitch errors and omega_theta_ref of eqs. (25)-(29) and the pitch input u2 of
    /// eq. (30) (errata C7), affine in (u2, u3).
    fn x_via_theta(
        &mut self,
        state: &VehicleState,
        r: &ReferenceSample,
        t: &TrackedReference,
        att: &Attitude,
        u1_j: Jet,
        flags: &mut u32,
    ) -> TiltChain {
        let g = &self.gains;
        let veh = &self.vehicle;
        let (m, l) = (veh.mass, veh.arm_length);
        let (jx, jy, jz, jp) = (veh.jx, veh.jy, veh.jz, veh.jp);
        let (s_phi, c_phi, s_theta, c_theta) = (att.s_phi, att.c_phi, att.s_theta, att.c_theta);
        let (s_psi, c_psi) = (att.s_psi, att.c_psi);
        let (w_phi, w_theta, w_psi, wp) = (att.w_phi, att.w_theta, att.w_psi, att.wp);
        let (c_phi_g, c_theta_g, c_psi_g) = (att.c_phi_g, att.c_theta_g, att.c_psi_g);
        let x = state.position[0];
        let vx = state.velocity[0];
        let (xr, xr_d, xr_dd) = (t.position[0], t.velocity[0], t.acceleration[0]);

        // Thrust acceleration of model (8) (as a jet: its first derivative is x''').
        let a_x = (c_phi * s_theta * c_psi + s_phi * s_psi) * u1_j.scale(1.0 / m);
        let (xr_ddd, xr_dddd) = self.reference_jerk_snap(r, t, 0, a_x);

        // Longitudinal x, eqs. (19)-(24).
        let (kx1, kx2) = (g.kx1, g.kx2);
        let e_x1 = Jet::known(x - xr, vx - xr_d, a_x.v - xr_dd);
        let e_x2 = Jet::known(
            vx - xr_d + kx1 * e_x1.v,
            a_x.v - xr_dd + kx1 * e_x1.d,
            a_x.d - xr_ddd + kx1 * e_x1.dd.c,
        );
        let bx = Jet::known(xr_dd, xr_ddd, xr_dddd) + e_x1.scale(kx1 * kx1) - e_x2.scale(kx1 + kx2);
        // eq. (24).
        let s_theta_ref =
            bx.scale(m).over(c_phi_g * c_psi_g * u1_j) - (s_phi * s_psi).over(c_phi_g * c_psi_g);
        let s_theta_ref = self.limit_tilt(s_theta_ref, saturation::TILT_THETA, flags);
        // Pitch, eqs. (25)-(30) with the sign of (30)'s first term corrected (errata C7).
        let (kt1, kt2) = (g.ktheta1, g.ktheta2);
        let tilt = Tilt {
            s: s_theta,
            c: c_theta,
            w: w_theta,
            c_g: c_theta_g,
            k1: kt1,
        };
        let (s_theta_ref, [e_theta1, e_theta2], w_theta_ref, w_theta_ref_d) =
            self.angle_chain(TiltAxis::Theta, s_theta_ref, tilt);

        // eq. (30) corrected, affine in (u2, u3) through omega_ref_dot.
        let u2_form = w_theta_ref_d
            .scale(jy / l)
            .plus(-(jz - jx) / l * w_phi * w_psi - jp / l * wp * w_phi - kt2 * jy / l * e_theta2);
        TiltChain {
            position: [e_x1.v, e_x2.v],
            angle: [e_theta1, e_theta2],
            s_ref: s_theta_ref,
            w_ref: w_theta_ref,
            w_ref_d: w_theta_ref_d,
            input: u2_form,
        }
    }

    /// Lateral y via phi: the y errors of eqs. (32)-(33) with -y_ref_ddot (errata C8), the
    /// reference s_phi_ref of eq. (34), the roll errors and omega_phi_ref of eqs. (35)-(37) and the
    /// roll input u3 of eq. (38), affine in (u2, u3).
    fn y_via_phi(
        &mut self,
        state: &VehicleState,
        r: &ReferenceSample,
        t: &TrackedReference,
        att: &Attitude,
        u1_j: Jet,
        flags: &mut u32,
    ) -> TiltChain {
        let g = &self.gains;
        let veh = &self.vehicle;
        let (m, l) = (veh.mass, veh.arm_length);
        let (jx, jy, jz, jp) = (veh.jx, veh.jy, veh.jz, veh.jp);
        let (s_phi, c_phi, s_theta) = (att.s_phi, att.c_phi, att.s_theta);
        let (s_psi, c_psi) = (att.s_psi, att.c_psi);
        let (w_phi, w_theta, w_psi, wp) = (att.w_phi, att.w_theta, att.w_psi, att.wp);
        let (c_phi_g, c_psi_g) = (att.c_phi_g, att.c_psi_g);
        let y = state.position[1];
        let vy = state.velocity[1];
        let (yr, yr_d, yr_dd) = (t.position[1], t.velocity[1], t.acceleration[1]);

        // Thrust acceleration of model (8) (as a jet: its first derivative is y''').
        let a_y = (c_phi * s_theta * s_psi - s_phi * c_psi) * u1_j.scale(1.0 / m);
        let (yr_ddd, yr_dddd) = self.reference_jerk_snap(r, t, 1, a_y);

        // Lateral y, eqs. (32)-(34) with -y_ref_ddot (errata C8).
        let (ky1, ky2) = (g.ky1, g.ky2);
        let e_y1 = Jet::known(y - yr, vy - yr_d, a_y.v - yr_dd);
        let e_y2 = Jet::known(
            vy - yr_d + ky1 * e_y1.v,
            a_y.v - yr_dd + ky1 * e_y1.d,
            a_y.d - yr_ddd + ky1 * e_y1.dd.c,
        );
        let by =
            -Jet::known(yr_dd, yr_ddd, yr_dddd) - e_y1.scale(ky1 * ky1) + e_y2.scale(ky1 + ky2);
        // eq. (34).
        let s_phi_ref = by.scale(m).over(c_psi_g * u1_j) + (s_psi * c_phi * s_theta).over(c_psi_g);
        let s_phi_ref = self.limit_tilt(s_phi_ref, saturation::TILT_PHI, flags);
        // Roll, eqs. (35)-(38).
        let (kp1, kp2) = (g.kphi1, g.kphi2);
        let tilt = Tilt {
            s: s_phi,
            c: c_phi,
            w: w_phi,
            c_g: c_phi_g,
            k1: kp1,
        };
        let (s_phi_ref, [e_phi1, e_phi2], w_phi_ref, w_phi_ref_d) =
            self.angle_chain(TiltAxis::Phi, s_phi_ref, tilt);

        // eq. (38), affine in (u2, u3) through omega_ref_dot.
        let u3_form = w_phi_ref_d
            .scale(jx / l)
            .plus(-(jy - jz) / l * w_theta * w_psi + jp / l * wp * w_theta - kp2 * jx / l * e_phi2);
        TiltChain {
            position: [e_y1.v, e_y2.v],
            angle: [e_phi1, e_phi2],
            s_ref: s_phi_ref,
            w_ref: w_phi_ref,
            w_ref_d: w_phi_ref_d,
            input: u3_form,
        }
    }

    /// One tick of xi_dot = zeta(p - p_ref) with anti-windup: clamped to |k_i xi| <=
    /// integral_limit, and with `integral_freeze` frozen while `flags` has a saturation. Sets which
    /// axes integrate for the next step's derivative terms.
    fn integrate(&mut self, state: &VehicleState, r: &ReferenceSample, flags: u32) {
        let g = &self.gains;
        let saturated = g.integral_freeze && flags & WINDUP_FLAGS != 0;
        for i in 0..3 {
            let k = g.integral_gains[i];
            if k <= 0.0 {
                self.xi_rate_gain[i] = 0.0;
                continue;
            }
            let e = integration_zone(state.position[i] - r.position[i], g.integral_zone)[0];
            let bound = g.integral_limit / k;
            let next = self.xi[i] + e * self.dt;
            let clamped = next.clamp(-bound, bound);
            let running = !saturated && clamped == next;
            if !saturated {
                self.xi[i] = clamped;
            }
            self.xi_rate_gain[i] = if running { k } else { 0.0 };
        }
    }

    /// Keeps |s_ref| <= sin(max tilt) (errata C6): a clipped reference is held (zero derivatives).
    fn limit_tilt(&self, s: Jet, flag: u32, flags: &mut u32) -> Jet {
        if s.v.abs() > self.max_sine || !s.v.is_finite() {
            *flags |= flag;
            let v = if s.v.is_nan() {
                0.0
            } else {
                self.max_sine.copysign(s.v)
            };
            Jet::constant(v)
        } else {
            s
        }
    }
}

/// The integration zone zeta(e) = e / sqrt(1 + (e/e_z)^2) and its first three derivatives in e:
/// with s = 1 + u^2, u = e / e_z: zeta' = s^(-3/2), zeta'' = -3 u s^(-5/2) / e_z,
/// zeta''' = (12 u^2 - 3) s^(-7/2) / e_z^2.
#[inline]
fn integration_zone(e: f64, zone: f64) -> [f64; 4] {
    let u = e / zone;
    let s = 1.0 + u * u;
    let r = 1.0 / s.sqrt();
    let r3 = r * r * r;
    let r5 = r3 * r * r;
    [
        e * r,
        r3,
        -3.0 * u * r5 / zone,
        (12.0 * u * u - 3.0) * r5 * r * r / (zone * zone),
    ]
}

/// d^2/dt^2 zeta(e(t)) = zeta'' e'^2 + zeta' e''.
#[inline]
fn zeta_rate2(z: &[f64; 4], e1: f64, e2: f64) -> f64 {
    z[2] * e1 * e1 + z[1] * e2
}

/// d^3/dt^3 zeta(e(t)) = zeta''' e'^3 + 3 zeta'' e' e'' + zeta' e'''.
#[inline]
fn zeta_rate3(z: &[f64; 4], e1: f64, e2: f64, e3: f64) -> f64 {
    z[3] * e1 * e1 * e1 + 3.0 * z[2] * e1 * e2 + z[1] * e3
}

/// Solves u2 = f2(u2, u3), u3 = f3(u2, u3) for affine f2, f3.
fn solve_inputs(f2: Affine, f3: Affine, flags: &mut u32) -> (f64, f64) {
    let a = 1.0 - f2.u2;
    let b = -f2.u3;
    let c = -f3.u2;
    let d = 1.0 - f3.u3;
    let det = a * d - b * c;
    if det.abs() < 1e-9 || !det.is_finite() {
        *flags |= saturation::COSINE_GUARD;
        return (f2.c, f3.c);
    }
    ((f2.c * d - b * f3.c) / det, (a * f3.c - c * f2.c) / det)
}

impl ControlLaw for Backstepping {
    fn compute(&mut self, state: &VehicleState, reference: &ReferenceSample) -> ControlOutput {
        self.step(state, reference)
    }

    fn reset(&mut self) {
        self.fd = FiniteDifference::default();
        self.last = Errors::default();
        self.xi = [0.0; 3];
        self.xi_rate_gain = self.gains.integral_gains;
        self.monitor.reset();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angle_wrap_stays_in_half_open_interval() {
        use std::f64::consts::PI;
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5) - 0.5).abs() < 1e-15);
        assert!((wrap_angle(-0.5 - 2.0 * PI) + 0.5).abs() < 1e-12);
    }

    #[test]
    fn first_command_of_the_paper_scenario_asks_19_weights() {
        let v = VehicleParams::default();
        let mut c = Backstepping::new(&v, &ControllerConfig::default(), 1e-3).unwrap();
        let mut r = ReferenceSample::default();
        r.position[2] = 1.0;
        let out = c.compute(&VehicleState::default(), &r);
        // eq. (13) at rest on the ground, z_ref = 1: u1 = m (g + k3 + k4 kz1) = 208.8 N.
        let expected = v.mass * (v.gravity + 120.0 + 60.0);
        assert!((out.u[0] - expected).abs() < 1e-9, "{}", out.u[0]);
        assert!((out.u[0] / (v.mass * v.gravity) - 19.35).abs() < 0.01);
    }

    /// Model (8) as the plant, the command held over 1 ms ticks (RK4), a constant disturbance
    /// acceleration `d` added to the translation, from the reference at hover, over `seconds`.
    /// Returns the final position error and the controller.
    fn fly_model_8(
        gains: &ControllerConfig,
        d: [f64; 3],
        seconds: f64,
    ) -> ([f64; 3], Backstepping) {
        use crate::model;
        let v = VehicleParams::default();
        let mut c = Backstepping::new(&v, gains, 1e-3).unwrap();
        let reference = |t: f64| {
            let (s, co) = (0.5 * t).sin_cos();
            ReferenceSample {
                position: [0.5 * t, 0.5 * s, 1.0],
                velocity: [0.5, 0.25 * co, 0.0],
                acceleration: [0.0, -0.125 * s, 0.0],
                jerk: [0.0, -0.0625 * co, 0.0],
                snap: [0.0, 0.03125 * s, 0.0],
                ..ReferenceSample::default()
            }
        };
        let mut x: model::DesignState = [0.0; 12];
        x[2] = 1.0;
        x[3] = 0.5;
        x[4] = 0.25;
        let wp = 0.0;
        let f = |x: &model::DesignState, u: &[f64; 4]| {
            let mut dx = model::derivative(&v, x, u, wp);
            for i in 0..3 {
                dx[3 + i] += d[i];
            }
            dx
        };
        let h = 1e-3;
        let n = (seconds / h).round() as u64;
        for k in 0..n {
            let t = k as f64 * h;
            let euler = [x[6], x[7], x[8]];
            let state = VehicleState {
                position: [x[0], x[1], x[2]],
                velocity: [x[3], x[4], x[5]],
                euler,
                body_rates: model::body_rates(&euler, &[x[9], x[10], x[11]]),
                ..VehicleState::default()
            };
            let u = c.compute(&state, &reference(t)).u;
            let add = |a: &model::DesignState, b: &model::DesignState, s: f64| {
                let mut o = *a;
                for i in 0..12 {
                    o[i] += s * b[i];
                }
                o
            };
            let k1 = f(&x, &u);
            let k2 = f(&add(&x, &k1, h / 2.0), &u);
            let k3 = f(&add(&x, &k2, h / 2.0), &u);
            let k4 = f(&add(&x, &k3, h), &u);
            for i in 0..12 {
                x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
        let r = reference(n as f64 * h);
        (
            [
                x[0] - r.position[0],
                x[1] - r.position[1],
                x[2] - r.position[2],
            ],
            c,
        )
    }

    /// Integral action removes the steady error of a constant disturbance; without it the paper's
    /// law leaves e_x = d / (k_x1 k_x2) (1 + (k_x1 + k_x2) / k_theta1) (the exact derivatives
    /// of s_ref are taken along the undisturbed model (8), so the attitude loop lags by
    /// (k_x1 + k_x2) d / k_theta1 in acceleration) and e_z = d / (k_3 + k_4 k_z1).
    /// Without a disturbance the integral changes nothing.
    #[test]
    fn integral_action_removes_a_constant_disturbance() {
        let d = [0.3, -0.3, 0.2];
        let (e, _) = fly_model_8(&ControllerConfig::default(), d, 30.0);
        let static_xy = 0.3 / 10.0 * (1.0 + 7.0 / 25.0);
        assert!((e[0] - static_xy).abs() < 1e-3, "{e:?}");
        assert!((e[1] + static_xy).abs() < 1e-3, "{e:?}");
        assert!((e[2] - 0.2 / 180.0).abs() < 1e-5, "{e:?}");
        let gains = ControllerConfig {
            integral_gains: [2.0, 2.0, 2.0],
            ..ControllerConfig::default()
        };
        let (e, c) = fly_model_8(&gains, d, 30.0);
        for ei in e {
            assert!(ei.abs() < 2e-4, "{e:?}");
        }
        // The shift k_i xi carries the static error: about d / (k_x1 k_x2) (1 + (k_x1 + k_x2 +
        // k_i) / k_theta1) = 0.041 m (k_i d also enters the shift's third derivative along the
        // undisturbed model).
        let shift = c.errors().integral_shift;
        assert!(
            (shift[0] - 0.3 / 10.0 * (1.0 + 9.0 / 25.0)).abs() < 2e-3,
            "{shift:?}"
        );
        assert!((shift[2] - 0.2 / 180.0).abs() < 1e-5, "{shift:?}");
        let (e, c) = fly_model_8(&gains, [0.0; 3], 10.0);
        for ei in e {
            assert!(ei.abs() < 1e-6, "{e:?}");
        }
        assert!(c.integral_state().iter().all(|x| x.abs() < 1e-6));
    }

    /// With thrust-priority allocation the law asks at most what the rotors give (less headroom)
    /// and every rotor force of the command is inside [F_lo, F_hi], even for the paper's first
    /// command (208.8 N asked at rest on the ground).
    #[test]
    fn thrust_priority_keeps_the_first_command_in_the_rotor_box() {
        let v = VehicleParams::default();
        let gains = ControllerConfig {
            allocation: Allocation::ThrustPriority,
            ..ControllerConfig::default()
        };
        assert!(
            Backstepping::new(&v, &gains, 1e-3).is_err(),
            "needs the limits"
        );
        let limits = RotorLimits::new(0.0, 5.3955).unwrap();
        let mut c = Backstepping::with_limits(&v, &gains, 1e-3, Some(limits)).unwrap();
        let mut r = ReferenceSample::default();
        r.position[2] = 1.0;
        r.velocity = [0.5, 1.67, 0.0];
        let out = c.compute(&VehicleState::default(), &r);
        assert!((out.u[0] - 4.0 * 0.9 * 5.3955).abs() < 1e-9, "{:?}", out.u);
        assert_ne!(out.saturation & saturation::ROTOR_LIMIT, 0);
        let q = out.u[0] / 4.0;
        let yaw = out.u[3] / (4.0 * v.yaw_moment_ratio());
        for f in [
            q - out.u[1] / 2.0 + yaw,
            q + out.u[2] / 2.0 - yaw,
            q + out.u[1] / 2.0 + yaw,
            q - out.u[2] / 2.0 - yaw,
        ] {
            assert!((0.0..=5.3955).contains(&f), "{f}");
        }
    }

    #[test]
    fn bad_gains_are_refused_with_the_field_name() {
        let g = ControllerConfig {
            kphi2: f64::NAN,
            ..ControllerConfig::default()
        };
        let err = Backstepping::new(&VehicleParams::default(), &g, 1e-3).unwrap_err();
        assert!(err.to_string().contains("controller.kphi2"), "{err}");
        let v = VehicleParams {
            mass: 0.0,
            ..VehicleParams::default()
        };
        let err = Backstepping::new(&v, &ControllerConfig::default(), 1e-3).unwrap_err();
        assert!(err.to_string().contains("vehicle.mass"), "{err}");
    }
}
