//! A feasible start (`planner.start = "takeoff"`): from the vehicle's initial state into the
//! slalom of eq. (45), smooth up to snap (the controller's exact derivatives use the reference up
//! to its fourth derivative, so the reference must be C4).
//!
//! With tau = (t - t_0) / T for each phase and the smooth steps
//!
//! * S3(tau) = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7 (derivatives 1..3 vanish at 0 and 1),
//! * S4(tau) = 126 tau^5 - 420 tau^6 + 540 tau^7 - 315 tau^8 + 70 tau^9 (derivatives 1..4 vanish),
//!
//! the reference is r(t) = q(t) + sigma(t) (p_s(t) - q(t)), where p_s is the slalom and
//!
//! * q(t) = p_0 + v_0 T_b h(t / T_b) + e3 dz S4((t - t_hold) / T_c): the vehicle's own hover path,
//!   braking an initial velocity v_0 with h(tau) = tau - int_0^tau S3 (h' = 1 - S3: h'(0) = 1,
//!   h^(n)(0) = 0 for n = 2..4, h^(n)(1) = 0 for n = 1..4, h(1) = 1/2) and climbing by
//!   dz = z_ref - (z_0 + v_z0 T_b / 2) from t_hold over T_c;
//! * sigma(t) = S4((t - t_blend) / T_blend), the blend weight.
//!
//! Leibniz gives r^(n) = q^(n) + sum_k C(n, k) sigma^(k) (p_s - q)^(n-k) for n <= 4. At t = 0 the
//! reference is the vehicle's state (p_0, v_0, zero acceleration, jerk and snap when t_hold or
//! t_blend is > 0, as for a vehicle at rest); from t_blend + T_blend on it is the slalom itself,
//! bit for bit. psi_ref blends from psi_0 (taken within pi of the slalom's psi_ref(0)) the same
//! way. [`Takeoff::check`] samples the whole take-off against the thrust and tilt limits and
//! the trees.

use crate::photogrammetry::Tree;
use crate::reference::Slalom;
use shared_types::config::TakeoffConfig;
use shared_types::ReferenceSample;
use std::f64::consts::{PI, TAU};

/// S3 of the module text, coefficients of tau^0..tau^7 (H below is built from it).
#[cfg(test)]
const S3: [f64; 8] = [0.0, 0.0, 0.0, 0.0, 35.0, -84.0, 70.0, -20.0];
/// S4, coefficients of tau^0..tau^9.
const S4: [f64; 10] = [0.0, 0.0, 0.0, 0.0, 0.0, 126.0, -420.0, 540.0, -315.0, 70.0];
/// h(tau) = tau - int_0^tau S3, coefficients of tau^0..tau^8.
const H: [f64; 9] = [0.0, 1.0, 0.0, 0.0, 0.0, -7.0, 14.0, -10.0, 2.5];

/// Value and derivatives 1..4 of the polynomial `c` (ascending powers) at `x`.
fn poly_jet(c: &[f64], x: f64) -> [f64; 5] {
    let mut out = [0.0; 5];
    for (n, o) in out.iter_mut().enumerate() {
        // d^n/dx^n sum c_i x^i = sum_{i >= n} c_i i! / (i - n)! x^(i - n), by Horner.
        let mut acc = 0.0;
        for i in (n..c.len()).rev() {
            let mut f = 1.0;
            for j in 0..n {
                f *= (i - j) as f64;
            }
            acc = acc * x + c[i] * f;
        }
        *o = acc;
    }
    out
}

/// A smooth step s(t) with s = 0 before `start`, 1 after `start + duration` (its time
/// derivatives 0..4).
fn step_jet(c: &[f64], t: f64, start: f64, duration: f64) -> [f64; 5] {
    let tau = (t - start) / duration;
    if tau <= 0.0 {
        return [0.0; 5];
    }
    if tau >= 1.0 {
        let mut end = [0.0; 5];
        end[0] = poly_jet(c, 1.0)[0];
        return end;
    }
    let mut j = poly_jet(c, tau);
    let mut scale = 1.0;
    for d in j.iter_mut().skip(1) {
        scale /= duration;
        *d *= scale;
    }
    j
}

/// The vehicle's state the take-off starts from.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StartState {
    /// m, earth frame.
    pub position: [f64; 3],
    /// m/s, earth frame.
    pub velocity: [f64; 3],
    /// Yaw psi, rad.
    pub psi: f64,
}

/// What the vehicle can do, for [`Takeoff::check`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartLimits {
    /// m, kg.
    pub mass: f64,
    /// g, m/s^2.
    pub gravity: f64,
    /// Highest collective thrust the controller will ask for, N (infinite: unlimited).
    pub max_thrust: f64,
    /// Highest tilt the controller allows, degrees.
    pub max_tilt_deg: f64,
    /// Vehicle radius plus clearance margin the path must keep from every tree, m.
    pub required_clearance: f64,
}

/// The requirements of the take-off reference, from [`Takeoff::check`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TakeoffCheck {
    /// Span checked, s: [0, end] sampled every `step`.
    pub end: f64,
    pub step: f64,
    /// Largest m |r'' + g e3| (the collective thrust the reference needs), N, and when.
    pub max_thrust: f64,
    pub max_thrust_time: f64,
    /// max_thrust / available (the controller's u1 limit); 0 when unlimited.
    pub thrust_ratio: f64,
    /// Largest angle between r'' + g e3 and the vertical (the tilt it needs), degrees, and when.
    pub max_tilt_deg: f64,
    pub max_tilt_time: f64,
    /// Largest |r'|, m/s.
    pub max_speed: f64,
    /// Smallest distance from the path (x, y) to a tree footprint over [0, end], m.
    pub min_tree_distance: f64,
    /// Required distance (vehicle radius + margin), m.
    pub required_clearance: f64,
}

/// Why a take-off is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TakeoffError {
    #[error(
        "the take-off needs {needed:.2} N of collective thrust at t = {t:.3} s but the rotors give \
         {available:.2} N (planner.takeoff: lengthen climb_time or blend_time)"
    )]
    Thrust { needed: f64, available: f64, t: f64 },
    #[error(
        "the take-off needs {needed:.1} deg of tilt at t = {t:.3} s, above controller.max_tilt_deg \
         = {limit} (planner.takeoff: lengthen blend_time)"
    )]
    Tilt { needed: f64, limit: f64, t: f64 },
    #[error(
        "the take-off path passes {distance:.3} m from tree {tree} at t = {t:.3} s, closer than \
         the required {required:.3} m (planner.takeoff: change blend_start or blend_time)"
    )]
    Tree {
        tree: usize,
        distance: f64,
        required: f64,
        t: f64,
    },
}

/// The take-off reference blended into the slalom. Immutable; evaluating it allocates nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Takeoff {
    slalom: Slalom,
    cfg_hold: f64,
    climb_time: f64,
    brake_time: f64,
    blend_start: f64,
    blend_time: f64,
    p0: [f64; 3],
    v0: [f64; 3],
    /// psi_0 unwrapped within pi of the slalom's psi_ref(0).
    psi0: f64,
    /// dz of the module text, m.
    climb: f64,
}

/// psi in (-pi, pi].
fn wrap(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w <= -PI {
        w + TAU
    } else {
        w
    }
}

impl Takeoff {
    /// `cfg` must be valid ([`TakeoffConfig::validate`]).
    pub fn new(slalom: Slalom, cfg: &TakeoffConfig, start: &StartState) -> Self {
        let psi_s0 = slalom.at_time(0.0).psi[0];
        let v0 = start.velocity;
        let climb = slalom.altitude() - (start.position[2] + 0.5 * v0[2] * cfg.brake_time);
        Self {
            slalom,
            cfg_hold: cfg.hold_time,
            climb_time: cfg.climb_time,
            brake_time: cfg.brake_time,
            blend_start: cfg.blend_start,
            blend_time: cfg.blend_time,
            p0: start.position,
            v0,
            psi0: psi_s0 + wrap(start.psi - psi_s0),
            climb,
        }
    }

    /// The slalom the take-off blends into.
    pub fn slalom(&self) -> &Slalom {
        &self.slalom
    }

    /// Time from which the reference is the slalom, s.
    pub fn end(&self) -> f64 {
        self.blend_start + self.blend_time
    }

    /// The reference for tick k at t = k dt (same header rules as [`Slalom::sample`]).
    pub fn sample(&self, k: u64, dt: f64) -> ReferenceSample {
        let t = k as f64 * dt;
        if t >= self.end() {
            return self.slalom.sample(k, dt);
        }
        // The slalom sample carries the header of tick k; the blend keeps it.
        self.blend(self.slalom.sample(k, dt), t)
    }

    /// The reference at time t, s (t < 0 is taken as 0).
    pub fn at_time(&self, t: f64) -> ReferenceSample {
        if t >= self.end() {
            return self.slalom.at_time(t);
        }
        self.blend(self.slalom.at_time(t), t.max(0.0))
    }

    /// The hover path q(t) and its derivatives 0..4, per axis.
    fn hover_path(&self, t: f64) -> [[f64; 5]; 3] {
        let tb = self.brake_time;
        let tau = t / tb;
        let brake = if tau >= 1.0 {
            [0.5, 0.0, 0.0, 0.0, 0.0]
        } else {
            let mut h = poly_jet(&H, tau);
            let mut scale = 1.0;
            for d in h.iter_mut().skip(1) {
                scale /= tb;
                *d *= scale;
            }
            h
        };
        let climb = step_jet(&S4, t, self.cfg_hold, self.climb_time);
        let mut q = [[0.0; 5]; 3];
        for (i, qi) in q.iter_mut().enumerate() {
            for n in 0..5 {
                qi[n] = self.v0[i] * tb * brake[n];
            }
            qi[0] += self.p0[i];
        }
        for n in 0..5 {
            q[2][n] += self.climb * climb[n];
        }
        q
    }

    fn blend(&self, s: ReferenceSample, t: f64) -> ReferenceSample {
        const BINOMIAL: [[f64; 5]; 5] = [
            [1.0, 0.0, 0.0, 0.0, 0.0],
            [1.0, 1.0, 0.0, 0.0, 0.0],
            [1.0, 2.0, 1.0, 0.0, 0.0],
            [1.0, 3.0, 3.0, 1.0, 0.0],
            [1.0, 4.0, 6.0, 4.0, 1.0],
        ];
        let sigma = step_jet(&S4, t, self.blend_start, self.blend_time);
        let q = self.hover_path(t);
        let mut out = [[0.0; 3]; 5];
        for i in 0..3 {
            let ps = [
                s.position[i],
                s.velocity[i],
                s.acceleration[i],
                s.jerk[i],
                s.snap[i],
            ];
            let d = [0, 1, 2, 3, 4].map(|n| ps[n] - q[i][n]);
            for n in 0..5 {
                let mut v = q[i][n];
                for k in 0..=n {
                    v += BINOMIAL[n][k] * sigma[k] * d[n - k];
                }
                out[n][i] = v;
            }
        }
        let dpsi = s.psi[0] - self.psi0;
        let psi = [
            self.psi0 + sigma[0] * dpsi,
            sigma[1] * dpsi + sigma[0] * s.psi[1],
            sigma[2] * dpsi + 2.0 * sigma[1] * s.psi[1] + sigma[0] * s.psi[2],
        ];
        ReferenceSample {
            header: s.header,
            position: out[0],
            velocity: out[1],
            acceleration: out[2],
            jerk: out[3],
            snap: out[4],
            psi: [wrap(psi[0]), psi[1], psi[2]],
        }
    }

    /// Samples [0, end] every `step` s: the thrust and tilt the reference needs against `limits`,
    /// and its distance to every tree. Refuses a take-off the vehicle cannot fly.
    pub fn check(
        &self,
        limits: &StartLimits,
        trees: &[Tree],
        step: f64,
    ) -> Result<TakeoffCheck, TakeoffError> {
        let end = self.end();
        let n = (end / step).ceil() as u64;
        let mut c = TakeoffCheck {
            end,
            step,
            max_thrust: 0.0,
            max_thrust_time: 0.0,
            thrust_ratio: 0.0,
            max_tilt_deg: 0.0,
            max_tilt_time: 0.0,
            max_speed: 0.0,
            min_tree_distance: f64::INFINITY,
            required_clearance: limits.required_clearance,
        };
        let mut closest = (usize::MAX, 0.0);
        for k in 0..=n {
            let t = (k as f64 * step).min(end);
            let r = self.at_time(t);
            let a = [
                r.acceleration[0],
                r.acceleration[1],
                r.acceleration[2] + limits.gravity,
            ];
            let norm = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
            let thrust = limits.mass * norm;
            if thrust > c.max_thrust {
                c.max_thrust = thrust;
                c.max_thrust_time = t;
            }
            let tilt = (a[2] / norm).clamp(-1.0, 1.0).acos().to_degrees();
            if tilt > c.max_tilt_deg {
                c.max_tilt_deg = tilt;
                c.max_tilt_time = t;
            }
            let v = r.velocity;
            c.max_speed = c
                .max_speed
                .max((v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt());
            for tree in trees {
                let d = tree.signed_distance(r.position[0], r.position[1]);
                if d < c.min_tree_distance {
                    c.min_tree_distance = d;
                    closest = (tree.index, t);
                }
            }
        }
        if limits.max_thrust.is_finite() {
            c.thrust_ratio = c.max_thrust / limits.max_thrust;
            if c.max_thrust > limits.max_thrust {
                return Err(TakeoffError::Thrust {
                    needed: c.max_thrust,
                    available: limits.max_thrust,
                    t: c.max_thrust_time,
                });
            }
        }
        if c.max_tilt_deg > limits.max_tilt_deg {
            return Err(TakeoffError::Tilt {
                needed: c.max_tilt_deg,
                limit: limits.max_tilt_deg,
                t: c.max_tilt_time,
            });
        }
        if c.min_tree_distance < limits.required_clearance {
            return Err(TakeoffError::Tree {
                tree: closest.0,
                distance: c.min_tree_distance,
                required: limits.required_clearance,
                t: closest.1,
            });
        }
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::photogrammetry::Scene;
    use shared_types::config::{PlannerConfig, PsiMode};

    fn takeoff(psi_mode: PsiMode, start: StartState) -> Takeoff {
        let geometry = Scene::paper().unwrap().measure().unwrap();
        let cfg = PlannerConfig {
            psi_mode,
            ..PlannerConfig::default()
        };
        let slalom = Slalom::new(&cfg, &geometry).unwrap();
        Takeoff::new(slalom, &cfg.takeoff, &start)
    }

    #[test]
    fn smooth_steps_have_the_stated_end_conditions() {
        for (c, order) in [(&S3[..], 3), (&S4[..], 4)] {
            let (a, b) = (poly_jet(c, 0.0), poly_jet(c, 1.0));
            assert_eq!(a[0], 0.0);
            assert!((b[0] - 1.0).abs() < 1e-12);
            for n in 1..=order {
                assert!(
                    a[n].abs() < 1e-12 && b[n].abs() < 1e-9,
                    "{order} {n}: {}",
                    b[n]
                );
            }
        }
        let (a, b) = (poly_jet(&H, 0.0), poly_jet(&H, 1.0));
        assert_eq!((a[0], a[1], a[2], a[3], a[4]), (0.0, 1.0, 0.0, 0.0, 0.0));
        assert!((b[0] - 0.5).abs() < 1e-12);
        for (n, bn) in b.iter().enumerate().skip(1) {
            assert!(bn.abs() < 1e-9, "h^({n})(1) = {bn}");
        }
    }

    /// Starts at the vehicle's state, ends on the slalom bit for bit.
    #[test]
    fn starts_at_the_state_and_ends_on_the_slalom() {
        let start = StartState {
            position: [0.3, -0.2, 0.0],
            velocity: [0.0; 3],
            psi: 0.2,
        };
        let t = takeoff(PsiMode::Constant, start);
        let r = t.sample(0, 1e-3);
        assert_eq!(r.position, start.position);
        assert_eq!(r.velocity, [0.0; 3]);
        assert_eq!(r.acceleration, [0.0; 3]);
        assert!((r.psi[0] - 0.2).abs() < 1e-15);
        let k_end = (t.end() / 1e-3).round() as u64;
        for k in [k_end, k_end + 1, 20_000] {
            assert_eq!(t.sample(k, 1e-3), t.slalom().sample(k, 1e-3));
        }
        // A moving start: the reference starts with the vehicle's velocity.
        let moving = StartState {
            position: [0.0, 0.0, 2.0],
            velocity: [1.0, -0.5, 0.3],
            psi: 3.0,
        };
        let r = takeoff(PsiMode::PathTangent, moving).at_time(0.0);
        assert_eq!(r.velocity, moving.velocity);
        assert!((wrap(r.psi[0] - 3.0)).abs() < 1e-12);
    }

    /// Analytic derivatives against central differences of the next lower one, across every
    /// phase boundary (C4: continuous up to snap).
    #[test]
    fn derivatives_match_central_differences_and_are_continuous() {
        let start = StartState {
            position: [0.0, 0.0, 0.3],
            velocity: [0.4, -0.3, 0.2],
            psi: -0.4,
        };
        let t = takeoff(PsiMode::PathTangent, start);
        // Continuity at the phase boundaries (hold 0, brake 1, blend 1..4.5, climb 0..2).
        for b in [1.0, 2.0, 4.5] {
            let (lo, hi) = (t.at_time(b - 1e-9), t.at_time(b + 1e-9));
            for (x, y) in [
                (lo.position, hi.position),
                (lo.velocity, hi.velocity),
                (lo.acceleration, hi.acceleration),
                (lo.jerk, hi.jerk),
                (lo.snap, hi.snap),
            ] {
                for i in 0..3 {
                    assert!((x[i] - y[i]).abs() < 1e-6, "t = {b}: {x:?} vs {y:?}");
                }
            }
        }
        // Central differences: at a boundary the fifth derivative jumps (the reference is C4, not
        // C5), so the difference of the jerk is off by O(h) there: h = 1e-6.
        let h = 1e-6;
        for &at in &[
            0.01, 0.5, 0.999, 1.0, 1.2, 1.999, 2.0, 2.5, 3.3, 4.49, 4.5, 4.6,
        ] {
            let (rp, r, rm) = (t.at_time(at + h), t.at_time(at), t.at_time(at - h));
            type Get = fn(&ReferenceSample) -> [f64; 3];
            let chain: [(&str, Get, Get); 4] = [
                ("velocity", |r| r.position, |r| r.velocity),
                ("acceleration", |r| r.velocity, |r| r.acceleration),
                ("jerk", |r| r.acceleration, |r| r.jerk),
                ("snap", |r| r.jerk, |r| r.snap),
            ];
            for (name, lower, upper) in chain {
                for i in 0..3 {
                    let fd = (lower(&rp)[i] - lower(&rm)[i]) / (2.0 * h);
                    let tol = 1e-4 * (1.0 + upper(&r)[i].abs());
                    assert!(
                        (fd - upper(&r)[i]).abs() < tol,
                        "{name}[{i}] at t = {at}: {} vs {fd}",
                        upper(&r)[i]
                    );
                }
            }
            let fd = (rp.psi[0] - rm.psi[0]) / (2.0 * h);
            assert!((fd - r.psi[1]).abs() < 1e-4, "psi' at {at}");
            let fd = (rp.psi[1] - rm.psi[1]) / (2.0 * h);
            assert!((fd - r.psi[2]).abs() < 1e-4, "psi'' at {at}");
        }
    }

    #[test]
    fn check_reports_and_refuses() {
        let t = takeoff(PsiMode::Constant, StartState::default());
        let trees = Scene::paper().unwrap().measure().unwrap().trees;
        let limits = StartLimits {
            mass: 1.1,
            gravity: 9.81,
            max_thrust: 19.4,
            max_tilt_deg: 30.0,
            required_clearance: 0.323,
        };
        let c = t.check(&limits, &trees, 1e-3).unwrap();
        assert!(c.max_thrust > 1.1 * 9.81 && c.max_thrust < 19.4, "{c:?}");
        assert!(c.max_tilt_deg > 1.0 && c.max_tilt_deg < 30.0, "{c:?}");
        assert!(c.min_tree_distance > 0.323, "{c:?}");
        let weak = StartLimits {
            max_thrust: 1.05 * 1.1 * 9.81,
            ..limits
        };
        assert!(matches!(
            t.check(&weak, &trees, 1e-3),
            Err(TakeoffError::Thrust { .. })
        ));
        let stiff = StartLimits {
            max_tilt_deg: 2.0,
            ..limits
        };
        assert!(matches!(
            t.check(&stiff, &trees, 1e-3),
            Err(TakeoffError::Tilt { .. })
        ));
    }
}
