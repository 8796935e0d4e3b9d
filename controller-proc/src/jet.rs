//! Second-order jets for the exact analytic derivatives of the virtual controls.
//!
//! A [`Jet`] carries a signal's value, its first and its second time derivative along model (8).
//! The second derivative of any state-dependent quantity depends on omega_phi_dot and
//! omega_theta_dot, which by model (8) are affine in the inputs u2 and u3 that are being computed.
//! So the second derivative is kept as an affine form [`Affine`] in (u2, u3); the laws (30) and
//! (38) then become a 2x2 linear system solved exactly (errata C12: "solves the loop
//! algebraically").

use core::ops::{Add, Mul, Neg, Sub};

/// a0 + a_u2 * u2 + a_u3 * u3.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Affine {
    pub c: f64,
    pub u2: f64,
    pub u3: f64,
}

impl Affine {
    pub const fn constant(c: f64) -> Self {
        Self {
            c,
            u2: 0.0,
            u3: 0.0,
        }
    }

    pub fn scale(self, k: f64) -> Self {
        Self {
            c: self.c * k,
            u2: self.u2 * k,
            u3: self.u3 * k,
        }
    }

    pub fn plus(self, k: f64) -> Self {
        Self {
            c: self.c + k,
            ..self
        }
    }

    /// Value for given inputs.
    pub fn eval(self, u2: f64, u3: f64) -> f64 {
        self.c + self.u2 * u2 + self.u3 * u3
    }
}

impl Add for Affine {
    type Output = Affine;
    fn add(self, o: Affine) -> Affine {
        Affine {
            c: self.c + o.c,
            u2: self.u2 + o.u2,
            u3: self.u3 + o.u3,
        }
    }
}

impl Sub for Affine {
    type Output = Affine;
    fn sub(self, o: Affine) -> Affine {
        Affine {
            c: self.c - o.c,
            u2: self.u2 - o.u2,
            u3: self.u3 - o.u3,
        }
    }
}

/// (value, first derivative, second derivative).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Jet {
    pub v: f64,
    pub d: f64,
    pub dd: Affine,
}

impl Jet {
    pub const fn new(v: f64, d: f64, dd: Affine) -> Self {
        Self { v, d, dd }
    }

    /// A signal with known value and derivatives.
    pub const fn known(v: f64, d: f64, dd: f64) -> Self {
        Self {
            v,
            d,
            dd: Affine::constant(dd),
        }
    }

    pub const fn constant(v: f64) -> Self {
        Self::known(v, 0.0, 0.0)
    }

    pub fn scale(self, k: f64) -> Self {
        Self {
            v: self.v * k,
            d: self.d * k,
            dd: self.dd.scale(k),
        }
    }

    pub fn sin(self) -> Self {
        let (s, c) = self.v.sin_cos();
        Self {
            v: s,
            d: c * self.d,
            dd: self.dd.scale(c).plus(-s * self.d * self.d),
        }
    }

    pub fn cos(self) -> Self {
        let (s, c) = self.v.sin_cos();
        Self {
            v: c,
            d: -s * self.d,
            dd: self.dd.scale(-s).plus(-c * self.d * self.d),
        }
    }

    /// self / o (o.v != 0 is the caller's guard).
    pub fn over(self, o: Jet) -> Self {
        let q = self.v / o.v;
        let qd = (self.d - q * o.d) / o.v;
        let qdd = (self.dd - o.dd.scale(q))
            .plus(-2.0 * qd * o.d)
            .scale(1.0 / o.v);
        Self {
            v: q,
            d: qd,
            dd: qdd,
        }
    }
}

impl Add for Jet {
    type Output = Jet;
    fn add(self, o: Jet) -> Jet {
        Jet {
            v: self.v + o.v,
            d: self.d + o.d,
            dd: self.dd + o.dd,
        }
    }
}

impl Sub for Jet {
    type Output = Jet;
    fn sub(self, o: Jet) -> Jet {
        Jet {
            v: self.v - o.v,
            d: self.d - o.d,
            dd: self.dd - o.dd,
        }
    }
}

impl Neg for Jet {
    type Output = Jet;
    fn neg(self) -> Jet {
        self.scale(-1.0)
    }
}

impl Mul for Jet {
    type Output = Jet;
    fn mul(self, o: Jet) -> Jet {
        Jet {
            v: self.v * o.v,
            d: self.d * o.v + self.v * o.d,
            dd: (self.dd.scale(o.v) + o.dd.scale(self.v)).plus(2.0 * self.d * o.d),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// f(t) = sin(t^2) / (2 + cos t), checked against its closed-form derivatives by central
    /// differences of the jet's own lower derivative.
    fn f(t: f64) -> Jet {
        let t = Jet::known(t, 1.0, 0.0);
        (t * t).sin().over(Jet::constant(2.0) + t.cos())
    }

    #[test]
    fn jet_derivatives_match_central_differences() {
        let h = 1e-5;
        for &t in &[0.1, 0.7, 1.3, 2.9] {
            let j = f(t);
            let d_num = (f(t + h).v - f(t - h).v) / (2.0 * h);
            let dd_num = (f(t + h).d - f(t - h).d) / (2.0 * h);
            assert!(
                (j.d - d_num).abs() < 1e-8 * j.d.abs().max(1.0),
                "t={t}: {} vs {}",
                j.d,
                d_num
            );
            assert!(
                (j.dd.c - dd_num).abs() < 1e-8 * j.dd.c.abs().max(1.0),
                "t={t}: {} vs {}",
                j.dd.c,
                dd_num
            );
        }
    }

    #[test]
    fn affine_part_tracks_the_inputs() {
        // x_ddot = 3 + 2 u2: (x^2)'' = 2 x x'' + 2 x'^2.
        let x = Jet::new(
            1.5,
            0.5,
            Affine {
                c: 3.0,
                u2: 2.0,
                u3: 0.0,
            },
        );
        let sq = x * x;
        assert_eq!(sq.dd.u2, 2.0 * 1.5 * 2.0);
        assert_eq!(sq.dd.c, 2.0 * 1.5 * 3.0 + 2.0 * 0.25);
        assert_eq!(sq.dd.eval(1.0, 7.0), sq.dd.c + sq.dd.u2);
    }
}
