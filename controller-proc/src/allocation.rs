//! Thrust-priority rotor allocation: (u1, u2, u3, u4) of eq. (3) -> a command whose rotor forces
//! all lie in [F_lo, F_hi].
//!
//! With q = u1/4, r = u2/2, s = u3/2, y = u4/(4c), the inverse of eq. (3) is
//! F1 = q - r + y, F2 = q + s - y, F3 = q + r + y, F4 = q - s - y. So:
//!
//! 1. thrust first: q is kept in [F_lo, F_hi] (the law already limits u1, with headroom);
//! 2. roll/pitch next: (r, s) is scaled by one factor lambda in [0, 1] (the torque keeps its
//!    direction) until max(|r|, |s|) <= min(F_hi - q, q - F_lo);
//! 3. yaw last: y is clipped to the interval every rotor still allows, which contains 0 after
//!    step 2.
//!
//! The box is shrunk by 1e-9 of its width so that the plant's own inverse mixer, which rounds
//! differently, never finds a force outside the limits.

use shared_types::config::InvalidValue;
use shared_types::saturation;

/// Relative shrink of the force box against rounding in the plant's inverse mixer.
const ROUNDING_MARGIN: f64 = 1e-9;

/// The rotor forces the actuators can give, N (finite, lo < hi).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotorLimits {
    pub force_min: f64,
    pub force_max: f64,
}

impl RotorLimits {
    /// Checks that the box is finite and not empty.
    pub fn new(force_min: f64, force_max: f64) -> Result<Self, InvalidValue> {
        if !(force_min.is_finite() && force_max.is_finite() && force_min < force_max) {
            return Err(shared_types::config::invalid(
                "rotor limits",
                format!("[{force_min}, {force_max}]"),
                "thrust-priority allocation needs finite rotor limits F_lo < F_hi \
                 (plant.rotor_force_min and plant.rotor_force_max or plant.rotor_speed_max)",
            ));
        }
        Ok(Self {
            force_min,
            force_max,
        })
    }
}

/// The thrust-priority allocator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Allocator {
    lo: f64,
    hi: f64,
    /// c of eq. (3), m.
    yaw_moment_ratio: f64,
    /// Collective thrust range the law may ask for, N.
    u1_min: f64,
    u1_max: f64,
}

impl Allocator {
    /// `headroom`: fraction of the force range kept free for torques when u1 is limited.
    pub fn new(limits: RotorLimits, yaw_moment_ratio: f64, headroom: f64) -> Self {
        let width = limits.force_max - limits.force_min;
        let margin = ROUNDING_MARGIN * width;
        Self {
            lo: limits.force_min + margin,
            hi: limits.force_max - margin,
            yaw_moment_ratio,
            u1_min: 4.0 * (limits.force_min + headroom * width),
            u1_max: 4.0 * (limits.force_max - headroom * width),
        }
    }

    /// (u1_min, u1_max): the collective thrust the law may ask for, N.
    pub fn thrust_range(&self) -> (f64, f64) {
        (self.u1_min, self.u1_max)
    }

    /// The allocated command; sets [`saturation::ROTOR_LIMIT`] in `flags` when it had to change
    /// anything.
    #[inline]
    pub fn allocate(&self, u: [f64; 4], flags: &mut u32) -> [f64; 4] {
        let (lo, hi) = (self.lo, self.hi);
        let q_raw = 0.25 * u[0];
        let q = q_raw.clamp(lo, hi);
        let mut changed = q != q_raw;
        // Roll and pitch: one scale factor for both.
        let mut r = 0.5 * u[1];
        let mut s = 0.5 * u[2];
        let need = r.abs().max(s.abs());
        let room = (hi - q).min(q - lo);
        if need > room {
            let lambda = room / need;
            r *= lambda;
            s *= lambda;
            changed = true;
        }
        // Yaw: what is left on every rotor.
        let y_raw = u[3] / (4.0 * self.yaw_moment_ratio);
        let y_lo = (lo - q + r.abs()).max(q + s.abs() - hi);
        let y_hi = (hi - q - r.abs()).min(q - s.abs() - lo);
        let y = y_raw.clamp(y_lo.min(0.0), y_hi.max(0.0));
        if y != y_raw {
            changed = true;
        }
        if !changed {
            return u;
        }
        *flags |= saturation::ROTOR_LIMIT;
        [4.0 * q, 2.0 * r, 2.0 * s, 4.0 * self.yaw_moment_ratio * y]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// eq. (3) inverse, as the plant computes it.
    fn forces(u: &[f64; 4], c: f64) -> [f64; 4] {
        shared_types::mixer::inputs_to_forces(u, c)
    }

    #[test]
    fn feasible_commands_pass_unchanged() {
        let a = Allocator::new(RotorLimits::new(0.0, 5.4).unwrap(), 0.11, 0.1);
        let u = [10.8, 0.3, -0.2, 0.01];
        let mut flags = 0;
        assert_eq!(a.allocate(u, &mut flags), u);
        assert_eq!(flags, 0);
    }

    /// Random commands far outside the box: the allocated forces are always inside it (through
    /// the plant's mixer), thrust is kept when feasible, and the roll/pitch torque direction kept.
    #[test]
    fn allocated_forces_stay_in_the_box() {
        let c = 0.11;
        let (lo, hi) = (0.0, 5.3955);
        let a = Allocator::new(RotorLimits::new(lo, hi).unwrap(), c, 0.1);
        let mut seed = 0x1234_5678_u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for _ in 0..100_000 {
            let u = [
                10.0 + 30.0 * next(),
                20.0 * next(),
                20.0 * next(),
                2.0 * next(),
            ];
            let mut flags = 0;
            let v = a.allocate(u, &mut flags);
            for f in forces(&v, c) {
                assert!((lo..=hi).contains(&f), "{u:?} -> {v:?}: {f}");
            }
            if (0.0..=4.0 * hi).contains(&u[0]) {
                assert!((v[0] - u[0]).abs() < 1e-6, "thrust kept: {u:?} -> {v:?}");
            }
            // Same roll/pitch direction.
            assert!((u[1] * v[2] - u[2] * v[1]).abs() < 1e-9 * (1.0 + u[1].abs() + u[2].abs()));
            assert!(u[1] * v[1] >= 0.0 && u[2] * v[2] >= 0.0);
            let inside = forces(&u, c).iter().all(|f| (lo..=hi).contains(f));
            assert_eq!(flags != 0, !inside || v != u, "{u:?}");
        }
    }

    #[test]
    fn infinite_limits_are_refused() {
        assert!(RotorLimits::new(f64::NEG_INFINITY, 5.0).is_err());
        assert!(RotorLimits::new(3.0, 2.0).is_err());
    }
}
