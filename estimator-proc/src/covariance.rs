//! The covariance prediction of the error-state EKF, P <- F_x P F_x^T (Sola (2017), eq.
//! (269)), by blocks: F_x is the identity but for a few 3x3 blocks, so F_x P changes only the
//! block rows of position, velocity, attitude and the fix error, each by one or two 3x3 times
//! 3xN products. About 2 000 multiplications for the 21 states, where the dense product takes
//! 2 x 21^3 = 18 522 (the `estimator_tick` benchmark, docs/BENCHMARKS.md).

use nalgebra::{Matrix3, SMatrix};

/// The error state's size and block offsets (as `eskf`'s).
const N: usize = crate::eskf::N;
const P: usize = 0;
const V: usize = 3;
const THETA: usize = 6;
const BA: usize = 9;
const BG: usize = 12;
const FB: usize = 18;

type Cov = SMatrix<f64, N, N>;

/// The blocks of F_x that are not the identity's (eq. (269)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// (p, v): dt I.
    pub dt: f64,
    /// (v, theta): -R [a_m - a_b]x dt.
    pub v_theta: Matrix3<f64>,
    /// (v, a_b): -R dt, when the accelerometer's bias enters (an IMU sample).
    pub v_accel_bias: Option<Matrix3<f64>>,
    /// (theta, theta): R{(w_m - w_b) dt}^T.
    pub theta_theta: Matrix3<f64>,
    /// (theta, w_b): -dt I, when the gyroscope's bias enters (an IMU sample).
    pub theta_gyro_bias: Option<f64>,
    /// (b_f, b_f): exp(-dt / T_c) I, the fix error's decay (1: no such error).
    pub fix_keep: f64,
}

/// F_x `p`, with F_x = the identity and the blocks of `t`.
fn left(p: &Cov, t: &Transition) -> Cov {
    let rows = |at: usize| p.fixed_rows::<3>(at).into_owned();
    let mut m = *p;
    m.fixed_rows_mut::<3>(P)
        .copy_from(&(rows(P) + rows(V) * t.dt));
    let mut v = rows(V) + t.v_theta * rows(THETA);
    if let Some(a) = t.v_accel_bias {
        v += a * rows(BA);
    }
    m.fixed_rows_mut::<3>(V).copy_from(&v);
    let mut theta = t.theta_theta * rows(THETA);
    if let Some(s) = t.theta_gyro_bias {
        theta += rows(BG) * s;
    }
    m.fixed_rows_mut::<3>(THETA).copy_from(&theta);
    if t.fix_keep != 1.0 {
        m.fixed_rows_mut::<3>(FB).scale_mut(t.fix_keep);
    }
    m
}

/// F_x `p` F_x^T for a symmetric `p`: F_x (F_x p)^T.
pub fn predict(p: &Cov, t: &Transition) -> Cov {
    left(&left(p, t).transpose(), t)
}

/// F_x itself, dense (for the tests, and as the definition).
pub fn dense(t: &Transition) -> Cov {
    let mut f = Cov::identity();
    let i3 = Matrix3::identity();
    f.fixed_view_mut::<3, 3>(P, V).copy_from(&(i3 * t.dt));
    f.fixed_view_mut::<3, 3>(V, THETA).copy_from(&t.v_theta);
    if let Some(a) = t.v_accel_bias {
        f.fixed_view_mut::<3, 3>(V, BA).copy_from(&a);
    }
    f.fixed_view_mut::<3, 3>(THETA, THETA)
        .copy_from(&t.theta_theta);
    if let Some(s) = t.theta_gyro_bias {
        f.fixed_view_mut::<3, 3>(THETA, BG).copy_from(&(i3 * s));
    }
    f.fixed_view_mut::<3, 3>(FB, FB)
        .copy_from(&(i3 * t.fix_keep));
    f
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Vector3};

    /// A deterministic number in [-1, 1) from a counter.
    fn unit(i: u64) -> f64 {
        let mut z = i.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }

    #[test]
    fn the_block_product_is_the_dense_one() {
        for case in 0..20u64 {
            let at = |i: usize, j: usize| unit(case * 10_000 + (i * N + j) as u64);
            let a = Cov::from_fn(at);
            // Symmetric positive definite, as a covariance.
            let p = a * a.transpose() + Cov::identity();
            let r = Rotation3::from_scaled_axis(Vector3::new(unit(case), unit(case + 1), 0.3))
                .into_inner();
            let dt = 1e-3 * (1.0 + case as f64);
            let t = Transition {
                dt,
                v_theta: -r * Matrix3::new(0.0, -9.8, 0.1, 9.8, 0.0, -0.2, -0.1, 0.2, 0.0) * dt,
                v_accel_bias: (case % 2 == 0).then_some(-r * dt),
                theta_theta: Rotation3::from_scaled_axis(Vector3::new(0.01, -0.02, 0.03))
                    .into_inner()
                    .transpose(),
                theta_gyro_bias: (case % 3 != 1).then_some(-dt),
                fix_keep: if case % 4 == 0 {
                    1.0
                } else {
                    (-dt / 60.0).exp()
                },
            };
            let f = dense(&t);
            let want = f * p * f.transpose();
            let got = predict(&p, &t);
            let scale = want.amax();
            assert!(
                (got - want).amax() <= 1e-13 * scale,
                "case {case}: off by {}",
                (got - want).amax() / scale
            );
        }
    }
}
