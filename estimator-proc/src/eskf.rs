//! The error-state extended Kalman filter of an INS (J. Solà, "Quaternion kinematics for the
//! error-state Kalman filter", 2017, sections 5 and 6; the equation numbers below are his).
//!
//! Nominal state x = (p, v, q, b_a, b_g, b_m, b_f): position and velocity (earth frame, z up),
//! the attitude quaternion q (body to earth: R(q) is R(alpha) of the paper's eq. (4)), the
//! accelerometer and gyroscope biases, the magnetometer's hard-iron offset, the fix's
//! correlated error. Error state dx = (dp, dv, dtheta, db_a, db_g, db_m, db_f), 21 values, with
//! the attitude error local (q_true = q (x) Exp(dtheta)), and its covariance P.
//!
//! The fix's error b_f is a first-order Gauss-Markov process when the fix source has one
//! (GNSS: `sensors.fix.correlation_time` > 0): b_f <- exp(-dt / T_c) b_f, its variance held at
//! the receiver's sigma^2, the fix y = p + b_f + v. A white fix (T_c = 0, motion capture)
//! leaves the block at zero: the filter is then the 18-state one, value for value.
//!
//! * [`Eskf::predict`] on every IMU sample: the nominal state integrated with the bias-corrected
//!   readings (eq. 260), P <- F P F^T + Q (eqs. 269-270).
//! * [`Eskf::fuse_position`], [`Eskf::fuse_altitude`], [`Eskf::fuse_magnetometer`]: a measurement
//!   y = h(x) + v, gated on its normalised innovation squared (a chi-square test), then
//!   K = P H^T S^-1, dx = K (y - h(x)), P updated in Joseph form, dx injected into x and reset
//!   (eqs. 274-286; the reset's Jacobian taken as the identity).
//! * A fix measured before now (its latency) is compared with the position the filter had at
//!   its measurement time (a short history of positions, shifted by every later correction),
//!   and the correction applied now.
//! * [`Eskf::output`], what a controller flies on: the filter's state, or with
//!   [`Eskf::with_output_time_constant`] the output predictor's (PX4 EKF2's output complementary
//!   filter): each correction's step is held back as an offset that decays with that time
//!   constant, so the output follows the IMU at once and the corrections smoothly.
//!
//! Everything is on the stack (nalgebra's fixed-size matrices) and a fixed ring: nothing
//! allocates after [`Eskf::new`].

use crate::covariance::{self, Transition};
use nalgebra::{Matrix3, SMatrix, SVector, UnitQuaternion, Vector3};

/// The error state's dimension.
pub const N: usize = 21;
type Cov = SMatrix<f64, N, N>;

/// Offsets of the error state's blocks.
const P: usize = 0;
const V: usize = 3;
const THETA: usize = 6;
const BA: usize = 9;
const BG: usize = 12;
const MB: usize = 15;
const FB: usize = 18;

/// Fixes refused by the gate in a row after which the next one is fused ungated: the estimate
/// has left the fixes' reach (a fix lost for a while, an IMU clipped), and the fixes win.
pub const GATED_FIXES_BEFORE_RESET: u32 = 5;

/// Standard deviation of the acceleration an accelerometer at its range did not measure,
/// m/s^2 per sample: a clipped sample's velocity step is uncertain by this much.
pub const CLIPPED_ACCEL_SIGMA: f64 = 30.0;

/// The coasting filter's (no IMU: [`Eskf::coast`]) process noise, what the vehicle's model
/// leaves out (drag, wind, the rotors' gyroscopic torque, its parameters' errors): of the
/// acceleration, m/s^2 per sqrt(s), and of the rotation, rad/s per sqrt(s).
/// (Small: the backstepping law answers the steps of a loosely held estimate; on the mocap
/// slalom 0.2 m/s^2 makes 19 cm of tracking error and 0.5 m/s^2 loses the vehicle,
/// docs/SENSORS.md.)
pub const COAST_ACCEL_SIGMA: f64 = 0.05;
pub const COAST_RATE_SIGMA: f64 = 0.005;

/// A correlated fix's white noise as a share of its sigma, at least (the rest of its error is
/// the Gauss-Markov states').
pub const FIX_WHITE_SHARE: f64 = 0.01;

/// Chi-square gates of the innovations (99.99 %): 1 and 3 degrees of freedom.
pub const GATE_1: f64 = 15.137;
pub const GATE_3: f64 = 21.108;

/// The nominal state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nominal {
    pub position: Vector3<f64>,
    pub velocity: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
    pub accel_bias: Vector3<f64>,
    pub gyro_bias: Vector3<f64>,
    /// The magnetometer's hard-iron offset, body frame, uT.
    pub mag_bias: Vector3<f64>,
    /// The fix's correlated error (fix minus true position), earth frame, m.
    pub fix_bias: Vector3<f64>,
}

impl Nominal {
    /// At rest at `position` with ZYX Euler angles `euler` (the paper's alpha), no bias.
    pub fn at(position: [f64; 3], velocity: [f64; 3], euler: [f64; 3]) -> Self {
        Self {
            position: Vector3::from(position),
            velocity: Vector3::from(velocity),
            attitude: UnitQuaternion::from_euler_angles(euler[0], euler[1], euler[2]),
            accel_bias: Vector3::zeros(),
            gyro_bias: Vector3::zeros(),
            mag_bias: Vector3::zeros(),
            fix_bias: Vector3::zeros(),
        }
    }

    /// ZYX Euler angles (phi, theta, psi) of the attitude, rad (psi in (-pi, pi]).
    pub fn euler(&self) -> [f64; 3] {
        let (r, p, y) = self.attitude.euler_angles();
        [r, p, y]
    }
}

/// The noise the filter assumes: the sensors' datasheet figures (docs/SENSORS.md).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Noise {
    /// Gyroscope and accelerometer noise densities (rad/s/sqrt(Hz), m/s^2/sqrt(Hz)).
    pub gyro_density: f64,
    pub accel_density: f64,
    /// Bias random walks (rad/s^2/sqrt(Hz), m/s^3/sqrt(Hz)).
    pub gyro_walk: f64,
    pub accel_walk: f64,
    /// Standard deviation of a fix, horizontal and vertical, m.
    pub fix: [f64; 2],
    /// Correlation time of the fix's error, s: > 0, a Gauss-Markov error estimated as the
    /// states b_f (the sigmas above are its spread); 0, white noise.
    pub fix_correlation: f64,
    /// The fix's latency, s: how much its error may have changed by the time it is fused.
    pub fix_latency: f64,
    /// Standard deviation of a barometer reading, m.
    pub altitude: f64,
    /// Standard deviation of a magnetometer reading per axis, uT.
    pub magnetometer: f64,
    /// Random walk of the hard-iron offset, uT/sqrt(s).
    pub mag_walk: f64,
    /// Gravity g, m/s^2.
    pub gravity: f64,
}

/// The filter's initial uncertainty (1 sigma per axis).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitialSigma {
    pub position: f64,
    pub velocity: f64,
    /// Attitude, rad.
    pub attitude: f64,
    pub accel_bias: f64,
    pub gyro_bias: f64,
    /// The magnetometer's hard-iron offset, uT.
    pub mag_bias: f64,
}

/// What became of a measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fusion {
    /// Fused; its normalised innovation squared.
    Fused { nis: f64 },
    /// Refused by the gate: its normalised innovation squared was beyond it.
    Gated { nis: f64 },
    /// Refused: its measurement time is older than the history the filter keeps, or the
    /// innovation covariance was not invertible.
    Refused,
}

/// Positions the filter had, for the fixes that arrive late.
#[derive(Debug, Clone)]
struct History {
    t_ns: Vec<u64>,
    position: Vec<Vector3<f64>>,
    /// Index of the oldest entry once full.
    next: usize,
    len: usize,
}

impl History {
    fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            t_ns: vec![0; capacity],
            position: vec![Vector3::zeros(); capacity],
            next: 0,
            len: 0,
        }
    }

    fn push(&mut self, t_ns: u64, p: Vector3<f64>) {
        let cap = self.t_ns.len();
        self.t_ns[self.next] = t_ns;
        self.position[self.next] = p;
        self.next = (self.next + 1) % cap;
        self.len = (self.len + 1).min(cap);
    }

    /// The position at `t_ns`: the newest entry not after it.
    fn at(&self, t_ns: u64) -> Option<Vector3<f64>> {
        let cap = self.t_ns.len();
        (0..self.len)
            .map(|back| (self.next + cap - 1 - back) % cap)
            .find(|&i| self.t_ns[i] <= t_ns)
            .map(|i| self.position[i])
    }

    fn shift(&mut self, dp: &Vector3<f64>) {
        for p in &mut self.position[..] {
            *p += dp;
        }
    }
}

/// The error-state EKF of one vehicle.
#[derive(Debug, Clone)]
pub struct Eskf {
    x: Nominal,
    cov: Cov,
    noise: Noise,
    history: History,
    t_ns: u64,
    /// Fixes refused by the gate in a row.
    gated_fixes: u32,
    /// The output predictor: its time constant (s; 0: off) and the offset of the output from
    /// the filter's state (position, velocity, and the attitude's local rotation).
    output_tau: f64,
    offset: Offset,
}

/// What the output predictor holds back of the filter's corrections.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Offset {
    position: Vector3<f64>,
    velocity: Vector3<f64>,
    /// q_output = attitude (x) q_filter (earth frame: the IMU's turns leave it unchanged).
    attitude: UnitQuaternion<f64>,
}

impl Offset {
    const ZERO: Self = Self {
        position: Vector3::new(0.0, 0.0, 0.0),
        velocity: Vector3::new(0.0, 0.0, 0.0),
        attitude: UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(1.0, 0.0, 0.0, 0.0)),
    };
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

impl Eskf {
    /// A filter at `initial` with uncertainty `sigma` at time `t_ns`, keeping positions for
    /// fixes up to `history` IMU samples late.
    pub fn new(
        initial: Nominal,
        sigma: InitialSigma,
        noise: Noise,
        t_ns: u64,
        history: usize,
    ) -> Self {
        let mut cov = Cov::zeros();
        for (block, s) in [
            (P, sigma.position),
            (V, sigma.velocity),
            (THETA, sigma.attitude),
            (BA, sigma.accel_bias),
            (BG, sigma.gyro_bias),
            (MB, sigma.mag_bias),
        ] {
            for i in 0..3 {
                cov[(block + i, block + i)] = s * s;
            }
        }
        if noise.fix_correlation > 0.0 {
            let [sh, sv] = noise.fix;
            for (i, s) in [sh, sh, sv].into_iter().enumerate() {
                cov[(FB + i, FB + i)] = s * s;
            }
        }
        let mut h = History::new(history + 1);
        h.push(t_ns, initial.position);
        Self {
            x: initial,
            cov,
            noise,
            history: h,
            t_ns,
            gated_fixes: 0,
            output_tau: 0.0,
            offset: Offset::ZERO,
        }
    }

    /// With an output predictor of time constant `tau` s (0: none, the output is the filter's
    /// state): a correction of the filter reaches [`Eskf::output`] as
    /// dx (1 - exp(-t / tau)), not as a step.
    pub fn with_output_time_constant(mut self, tau: f64) -> Self {
        self.output_tau = if tau.is_finite() && tau > 0.0 {
            tau
        } else {
            0.0
        };
        self
    }

    /// The filter's state.
    pub fn state(&self) -> &Nominal {
        &self.x
    }

    /// What a controller flies on: the filter's state plus what the output predictor still
    /// holds back of its corrections (the filter's state itself without an output predictor).
    pub fn output(&self) -> Nominal {
        if self.output_tau == 0.0 {
            return self.x;
        }
        Nominal {
            position: self.x.position + self.offset.position,
            velocity: self.x.velocity + self.offset.velocity,
            attitude: self.offset.attitude * self.x.attitude,
            ..self.x
        }
    }

    pub fn covariance(&self) -> &SMatrix<f64, N, N> {
        &self.cov
    }

    /// Time of the last IMU sample predicted, ns.
    pub fn time_ns(&self) -> u64 {
        self.t_ns
    }

    /// The 3x3 block of P of the error block starting at `at` (0 position, 3 velocity,
    /// 6 attitude, 9 accelerometer bias, 12 gyroscope bias, 15 hard iron, 18 fix error).
    pub fn block(&self, at: usize) -> Matrix3<f64> {
        self.cov.fixed_view::<3, 3>(at, at).into_owned()
    }

    /// Propagates the state with an IMU sample (gyroscope rad/s, accelerometer m/s^2, body
    /// frame) held over `dt` seconds, ending at `t_ns`; `clipped`: an axis was at its range
    /// (the velocity step is then uncertain by [`CLIPPED_ACCEL_SIGMA`]).
    pub fn predict(&mut self, gyro: [f64; 3], accel: [f64; 3], dt: f64, t_ns: u64, clipped: bool) {
        let a_body = Vector3::from(accel) - self.x.accel_bias;
        let w_body = Vector3::from(gyro) - self.x.gyro_bias;
        let clip = if clipped {
            (CLIPPED_ACCEL_SIGMA * dt).powi(2)
        } else {
            0.0
        };
        self.propagate(w_body, a_body, dt, t_ns, [clip, 0.0], true);
    }

    /// Propagates the state over `dt` seconds, ending at `t_ns`, without an IMU sample (the
    /// IMU is not trusted: stuck), on a model's body rates `rates` (rad/s) and specific force
    /// `specific_force` (m/s^2, body frame) in place of the IMU's: what the model leaves out is
    /// process noise, [`COAST_ACCEL_SIGMA`] m/s^2 and [`COAST_RATE_SIGMA`] rad/s per sqrt(s),
    /// on the velocity and the attitude. The biases are not seen (they stay as they were,
    /// their uncertainty growing by their walks).
    pub fn coast(&mut self, rates: [f64; 3], specific_force: [f64; 3], dt: f64, t_ns: u64) {
        let q = [
            COAST_ACCEL_SIGMA * COAST_ACCEL_SIGMA * dt,
            COAST_RATE_SIGMA * COAST_RATE_SIGMA * dt,
        ];
        self.propagate(
            Vector3::from(rates),
            Vector3::from(specific_force),
            dt,
            t_ns,
            q,
            false,
        );
    }

    /// eqs. (260), (269)-(270) with the body's rates `w_body` and specific force `a_body`
    /// (bias-corrected), adding `extra` to the velocity's and the attitude's process noise
    /// per axis; `measured`: they are the IMU's (its biases enter the error's dynamics).
    fn propagate(
        &mut self,
        w_body: Vector3<f64>,
        a_body: Vector3<f64>,
        dt: f64,
        t_ns: u64,
        extra: [f64; 2],
        measured: bool,
    ) {
        let n = &self.noise;
        let r = self.x.attitude.to_rotation_matrix().into_inner();
        let a = r * a_body - Vector3::new(0.0, 0.0, n.gravity);
        // eq. (260): the nominal state.
        self.x.position += self.x.velocity * dt + a * (0.5 * dt * dt);
        self.x.velocity += a * dt;
        let turn = UnitQuaternion::from_scaled_axis(w_body * dt);
        self.x.attitude *= turn;
        let fix_keep = if n.fix_correlation > 0.0 {
            (-dt / n.fix_correlation).exp()
        } else {
            1.0
        };
        self.x.fix_bias *= fix_keep;
        // eq. (269): F_x, and F_x P F_x^T by its blocks (`covariance`).
        let f = Transition {
            dt,
            v_theta: -r * skew(&a_body) * dt,
            v_accel_bias: measured.then(|| -r * dt),
            theta_theta: turn.to_rotation_matrix().into_inner().transpose(),
            theta_gyro_bias: measured.then_some(-dt),
            fix_keep,
        };
        // eq. (270): F_i Q_i F_i^T, the discrete noises of velocity, angle and biases.
        let mut cov = covariance::predict(&self.cov, &f);
        for (block, q) in [
            (V, n.accel_density * n.accel_density * dt + extra[0]),
            (THETA, n.gyro_density * n.gyro_density * dt + extra[1]),
            (BA, n.accel_walk * n.accel_walk * dt),
            (BG, n.gyro_walk * n.gyro_walk * dt),
            (MB, n.mag_walk * n.mag_walk * dt),
        ] {
            for i in 0..3 {
                cov[(block + i, block + i)] += q;
            }
        }
        if n.fix_correlation > 0.0 {
            // The Gauss-Markov error's driving noise keeps its variance at sigma^2.
            let [sh, sv] = n.fix;
            let q = 1.0 - fix_keep * fix_keep;
            for (i, s) in [sh, sh, sv].into_iter().enumerate() {
                cov[(FB + i, FB + i)] += s * s * q;
            }
        }
        self.cov = (cov + cov.transpose()) * 0.5;
        self.t_ns = t_ns;
        self.history.push(t_ns, self.x.position);
        if self.output_tau > 0.0 {
            // The output predictor lets go of exp(-dt / tau) of what it holds back.
            let keep = (-dt / self.output_tau).exp();
            let o = &mut self.offset;
            o.position *= keep;
            o.velocity *= keep;
            o.attitude = UnitQuaternion::from_scaled_axis(o.attitude.scaled_axis() * keep);
        }
    }

    /// Fuses a position fix measured at `measured_ns` (at or before now).
    pub fn fuse_position(&mut self, measured_ns: u64, position: [f64; 3]) -> Fusion {
        let Some(then) = self.history.at(measured_ns) else {
            return Fusion::Refused;
        };
        let mut h = SMatrix::<f64, 3, N>::zeros();
        h.fixed_view_mut::<3, 3>(0, P)
            .copy_from(&Matrix3::identity());
        let [sh, sv] = self.noise.fix;
        let (y, white) = if self.noise.fix_correlation > 0.0 {
            // y = p + b_f + v: v is what b_f changed since the fix was measured (its latency),
            // with a floor.
            h.fixed_view_mut::<3, 3>(0, FB)
                .copy_from(&Matrix3::identity());
            let moved = 1.0 - (-2.0 * self.noise.fix_latency / self.noise.fix_correlation).exp();
            (
                Vector3::from(position) - then - self.x.fix_bias,
                moved.max(FIX_WHITE_SHARE * FIX_WHITE_SHARE),
            )
        } else {
            (Vector3::from(position) - then, 1.0)
        };
        let r = Matrix3::from_diagonal(&Vector3::new(sh * sh, sh * sh, sv * sv)) * white;
        let gate = if self.gated_fixes >= GATED_FIXES_BEFORE_RESET {
            f64::INFINITY
        } else {
            GATE_3
        };
        let fusion = self.update::<3>(&y, &h, &r, gate);
        self.gated_fixes = match fusion {
            Fusion::Gated { .. } => self.gated_fixes + 1,
            _ => 0,
        };
        fusion
    }

    /// Fuses a barometer altitude (the filter's z).
    pub fn fuse_altitude(&mut self, altitude: f64) -> Fusion {
        let y = SVector::<f64, 1>::new(altitude - self.x.position.z);
        let mut h = SMatrix::<f64, 1, N>::zeros();
        h[(0, P + 2)] = 1.0;
        let s = self.noise.altitude;
        self.update::<1>(&y, &h, &SMatrix::<f64, 1, 1>::new(s * s), GATE_1)
    }

    /// Fuses a magnetometer reading `field` (body frame, uT), the earth's field being
    /// `earth_field` (earth frame): y = R^T m_e + b_m + v, whose Jacobian is [R^T m_e]x in the
    /// local attitude error (R_true^T m = (I - [dtheta]x) R^T m) and the identity in the
    /// hard-iron offset b_m.
    pub fn fuse_magnetometer(&mut self, field: [f64; 3], earth_field: [f64; 3]) -> Fusion {
        let r = self.x.attitude.to_rotation_matrix().into_inner();
        let turned = r.transpose() * Vector3::from(earth_field);
        let y = Vector3::from(field) - turned - self.x.mag_bias;
        let mut h = SMatrix::<f64, 3, N>::zeros();
        h.fixed_view_mut::<3, 3>(0, THETA).copy_from(&skew(&turned));
        h.fixed_view_mut::<3, 3>(0, MB)
            .copy_from(&Matrix3::identity());
        let s = self.noise.magnetometer;
        let r = Matrix3::identity() * (s * s);
        self.update::<3>(&y, &h, &r, GATE_3)
    }

    /// eqs. (274)-(286): gate, gain, Joseph update, injection, reset.
    fn update<const M: usize>(
        &mut self,
        y: &SVector<f64, M>,
        h: &SMatrix<f64, M, N>,
        r: &SMatrix<f64, M, M>,
        gate: f64,
    ) -> Fusion {
        let ph = self.cov * h.transpose();
        let s = h * ph + r;
        let Some(s_inv) = s.try_inverse() else {
            return Fusion::Refused;
        };
        let nis = (y.transpose() * s_inv * y)[(0, 0)];
        if !nis.is_finite() {
            return Fusion::Refused;
        }
        if nis > gate {
            return Fusion::Gated { nis };
        }
        let k = ph * s_inv;
        let dx = k * y;
        // Joseph form, (I - K H) P (I - K H)^T + K R K^T, expanded (the same for any K):
        // P - A - A^T + K S K^T with A = K H P = K (P H^T)^T, rank M, about 2 N^2 M
        // multiplications in place of the dense products' 2 N^3.
        let a = k * ph.transpose();
        let cov = self.cov - a - a.transpose() + k * s * k.transpose();
        self.cov = (cov + cov.transpose()) * 0.5;
        // Injection, eq. (283).
        let dp = Vector3::new(dx[P], dx[P + 1], dx[P + 2]);
        let dv = Vector3::new(dx[V], dx[V + 1], dx[V + 2]);
        let turn =
            UnitQuaternion::from_scaled_axis(Vector3::new(dx[THETA], dx[THETA + 1], dx[THETA + 2]));
        let before = self.x.attitude;
        self.x.position += dp;
        self.x.velocity += dv;
        self.x.attitude *= turn;
        if self.output_tau > 0.0 {
            // The output stays where it was: the offset takes the step back.
            let o = &mut self.offset;
            o.position -= dp;
            o.velocity -= dv;
            o.attitude = o.attitude * before * self.x.attitude.inverse();
        }
        self.x.accel_bias += Vector3::new(dx[BA], dx[BA + 1], dx[BA + 2]);
        self.x.gyro_bias += Vector3::new(dx[BG], dx[BG + 1], dx[BG + 2]);
        self.x.mag_bias += Vector3::new(dx[MB], dx[MB + 1], dx[MB + 2]);
        self.x.fix_bias += Vector3::new(dx[FB], dx[FB + 1], dx[FB + 2]);
        self.history.shift(&dp);
        Fusion::Fused { nis }
    }

    /// The error of this filter against the truth, in its own error-state coordinates:
    /// position, velocity, attitude (the local rotation from the estimate to the truth).
    pub fn errors(
        &self,
        position: [f64; 3],
        velocity: [f64; 3],
        euler: [f64; 3],
    ) -> [Vector3<f64>; 3] {
        let truth = UnitQuaternion::from_euler_angles(euler[0], euler[1], euler[2]);
        let dtheta = (self.x.attitude.inverse() * truth).scaled_axis();
        [
            Vector3::from(position) - self.x.position,
            Vector3::from(velocity) - self.x.velocity,
            dtheta,
        ]
    }

    /// Normalised estimation error squared of the block at `at` for the error `e` (its
    /// chi-square has 3 degrees of freedom when the filter is consistent).
    pub fn nees(&self, at: usize, e: &Vector3<f64>) -> f64 {
        match self.block(at).try_inverse() {
            Some(inv) => (e.transpose() * inv * e)[(0, 0)],
            None => f64::INFINITY,
        }
    }
}

/// The angle `a` in (-pi, pi].
pub fn wrap_pi(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let w = a - t * (a / t).round();
    if w <= -std::f64::consts::PI {
        w + t
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn noise() -> Noise {
        Noise {
            gyro_density: 1e-3,
            accel_density: 1e-2,
            gyro_walk: 1e-5,
            accel_walk: 1e-4,
            fix: [0.1, 0.2],
            altitude: 0.1,
            magnetometer: 0.3,
            mag_walk: 0.0,
            gravity: 9.81,
            fix_correlation: 0.0,
            fix_latency: 0.0,
        }
    }

    fn sigma() -> InitialSigma {
        InitialSigma {
            position: 1.0,
            velocity: 0.5,
            attitude: 0.05,
            accel_bias: 0.1,
            gyro_bias: 0.01,
            mag_bias: 1e-6,
        }
    }

    /// Hand-checked: at rest, level, with exact readings, the state stays put and the
    /// position variance grows as the velocity's does, integrated.
    #[test]
    fn at_rest_with_exact_readings_the_state_holds_and_p_grows_as_computed_by_hand() {
        let mut f = Eskf::new(
            Nominal::at([1.0, 2.0, 3.0], [0.0; 3], [0.0; 3]),
            sigma(),
            noise(),
            0,
            10,
        );
        let dt = 0.001;
        for k in 1..=1000 {
            f.predict([0.0; 3], [0.0, 0.0, 9.81], dt, k * 1_000_000, false);
        }
        let x = f.state();
        assert!((x.position - Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-12);
        assert!(x.velocity.norm() < 1e-12);
        // P_vv(T) = s_v^2 + (accelerometer noise) T + (tilt and bias terms). With only the
        // velocity's own terms: dt sum, P_pp(T) = s_p^2 + s_v^2 T^2 + ... The z axis has no
        // tilt coupling at rest level (a_body is along z: skew(a) z = 0).
        let t = 1.0;
        let pvv_z = f.covariance()[(V + 2, V + 2)];
        let want = 0.25 + 1e-4 * t + 0.01 * t * t + 1e-8 * t * t * t / 3.0;
        assert!((pvv_z / want - 1.0).abs() < 1e-3, "{pvv_z} vs {want}");
    }

    /// A fix of the true position pulls a wrong estimate toward it by the Kalman gain
    /// P / (P + R), computed by hand for the scalar case.
    #[test]
    fn a_fix_moves_the_estimate_by_the_gain_computed_by_hand() {
        let mut f = Eskf::new(
            Nominal::at([0.0; 3], [0.0; 3], [0.0; 3]),
            sigma(),
            noise(),
            0,
            10,
        );
        let before = f.covariance()[(0, 0)];
        let r = f.noise.fix[0].powi(2);
        assert!(matches!(
            f.fuse_position(0, [0.5, 0.0, 0.0]),
            Fusion::Fused { .. }
        ));
        let gain = before / (before + r);
        assert!((f.state().position.x - 0.5 * gain).abs() < 1e-12);
        assert!((f.covariance()[(0, 0)] - before * r / (before + r)).abs() < 1e-12);
        // A fix 100 sigma away is gated, and changes nothing.
        let x = *f.state();
        assert!(matches!(
            f.fuse_position(0, [50.0, 0.0, 0.0]),
            Fusion::Gated { .. }
        ));
        assert_eq!(*f.state(), x);
    }

    #[test]
    fn a_late_fix_is_compared_with_the_position_at_its_measurement_time() {
        let mut f = Eskf::new(
            Nominal::at([0.0; 3], [1.0, 0.0, 0.0], [0.0; 3]),
            sigma(),
            noise(),
            0,
            200,
        );
        for k in 1..=100 {
            f.predict([0.0; 3], [0.0, 0.0, 9.81], 0.001, k * 1_000_000, false);
        }
        // At 0.1 s the filter is at x = 0.1; a fix of x = 0.05 measured at 0.05 s agrees with
        // where it was then: (almost) no correction.
        let x_before = f.state().position.x;
        assert!(matches!(
            f.fuse_position(50_000_000, [0.05, 0.0, 0.0]),
            Fusion::Fused { .. }
        ));
        assert!((f.state().position.x - x_before).abs() < 1e-9);
        // Older than the history: refused.
        let mut g = Eskf::new(
            Nominal::at([0.0; 3], [0.0; 3], [0.0; 3]),
            sigma(),
            noise(),
            1_000_000_000,
            5,
        );
        assert_eq!(g.fuse_position(0, [0.0; 3]), Fusion::Refused);
    }

    /// A field reading corrects the attitude across the field only: a rotation about the
    /// field's own direction does not change the reading (yaw becomes observable once the
    /// tilt is known, from the accelerometer and the fixes).
    #[test]
    fn a_magnetometer_reading_corrects_the_attitude_across_the_field() {
        let mut f = Eskf::new(
            Nominal::at([0.0; 3], [0.0; 3], [0.0, 0.0, 0.3]),
            sigma(),
            noise(),
            0,
            10,
        );
        let earth = Vector3::new(21.0, 0.0, -43.0);
        // The body field of a true yaw of 0.2, level.
        let truth = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.2);
        let m = truth.inverse() * earth;
        for _ in 0..5 {
            let r = f.fuse_magnetometer([m.x, m.y, m.z], earth.into());
            assert!(matches!(r, Fusion::Fused { .. }), "{r:?}");
        }
        let predicted = f.state().attitude.inverse() * earth;
        assert!((predicted - m).norm() < 0.05, "{predicted:?} against {m:?}");
        // What is left of the error is a rotation about the field (body frame).
        let left = (f.state().attitude.inverse() * truth).scaled_axis();
        assert!(left.cross(&m.normalize()).norm() < 1e-3, "{left:?}");
        assert!(
            left.norm() > 0.05,
            "the part along the field stays: {left:?}"
        );
    }

    /// The output predictor: a correction leaves the output where it was, then reaches it as
    /// dx (1 - exp(-t / tau)); without one the output is the filter's state.
    #[test]
    fn the_output_predictor_hands_a_correction_over_its_time_constant() {
        let start = Nominal::at([0.0; 3], [0.0; 3], [0.0; 3]);
        let plain = Eskf::new(start, sigma(), noise(), 0, 10);
        assert_eq!(plain.output(), *plain.state());
        let mut f = Eskf::new(start, sigma(), noise(), 0, 10).with_output_time_constant(0.25);
        assert!(matches!(
            f.fuse_position(0, [0.5, 0.0, 0.0]),
            Fusion::Fused { .. }
        ));
        let dx = f.state().position.x;
        assert!(dx > 0.4);
        assert!(f.output().position.x.abs() < 1e-15, "no step");
        for k in 1..=250 {
            f.predict([0.0; 3], [0.0, 0.0, 9.81], 0.001, k * 1_000_000, false);
        }
        // After one time constant: 1 - 1/e of the correction (the filter's own state holds).
        let seen = f.output().position.x / f.state().position.x;
        assert!((seen - (1.0 - (-1.0f64).exp())).abs() < 1e-9, "{seen}");
        assert!((f.state().position.x - dx).abs() < 1e-9);
    }

    /// A Gauss-Markov fix error as filter states: with the position known well (the pad), a
    /// fix far off is taken as the receiver's error, not as a move of the vehicle; a white fix
    /// (T_c = 0) moves the position.
    #[test]
    fn a_correlated_fix_error_is_estimated_as_its_own_state() {
        let pad = InitialSigma {
            position: 0.05,
            ..sigma()
        };
        let gnss = Noise {
            fix: [1.3, 2.0],
            fix_correlation: 60.0,
            fix_latency: 0.1,
            ..noise()
        };
        let start = Nominal::at([0.0; 3], [0.0; 3], [0.0; 3]);
        let mut f = Eskf::new(start, pad, gnss, 0, 10);
        assert!(matches!(
            f.fuse_position(0, [1.0, 0.0, 0.0]),
            Fusion::Fused { .. }
        ));
        let x = *f.state();
        assert!(x.fix_bias.x > 0.99 && x.position.x.abs() < 0.01, "{x:?}");
        // It wanders back to 0 with the correlation time.
        for k in 1..=1000 {
            f.predict([0.0; 3], [0.0, 0.0, 9.81], 0.001, k * 1_000_000, false);
        }
        let b = f.state().fix_bias.x;
        assert!((b / x.fix_bias.x - (-1.0f64 / 60.0).exp()).abs() < 1e-9);
        let white = Noise {
            fix_correlation: 0.0,
            ..gnss
        };
        let mut g = Eskf::new(start, pad, white, 0, 10);
        g.fuse_position(0, [1.0, 0.0, 0.0]);
        assert_eq!(g.state().fix_bias, Vector3::zeros());
        assert_eq!(g.block(FB), Matrix3::zeros());
        assert!(g.state().position.x > 0.0);
    }

    #[test]
    fn wrap_pi_keeps_angles_in_the_half_open_interval() {
        assert!((wrap_pi(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_pi(-0.5) + 0.5).abs() < 1e-15);
        assert!((wrap_pi(7.0) - (7.0 - std::f64::consts::TAU)).abs() < 1e-12);
    }
}
