//! Quadratic Lyapunov functions of eqs. (15)-(17) for the designed error dynamics.

use nalgebra::{Matrix2, Matrix4, Vector4};

/// Errors of the Lyapunov equation solver.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LyapunovError {
    #[error("the Lyapunov equation A^T P + P A = -Q has no unique solution (A = {0:?})")]
    Singular([f64; 4]),
    #[error("the solution P = {0:?} is not positive definite: A is not Hurwitz")]
    NotPositiveDefinite([f64; 4]),
}

/// eq. (17): solves A^T P + P A = -Q for symmetric P through the Kronecker form
/// (I (x) A^T + A^T (x) I) vec(P) = -vec(Q).
pub fn solve_lyapunov(a: &Matrix2<f64>, q: &Matrix2<f64>) -> Result<Matrix2<f64>, LyapunovError> {
    let at = a.transpose();
    let i = Matrix2::<f64>::identity();
    let kron = |x: &Matrix2<f64>, y: &Matrix2<f64>| {
        Matrix4::from_fn(|r, c| x[(r / 2, c / 2)] * y[(r % 2, c % 2)])
    };
    let k = kron(&i, &at) + kron(&at, &i);
    // vec() stacks columns.
    let rhs = -Vector4::new(q[(0, 0)], q[(1, 0)], q[(0, 1)], q[(1, 1)]);
    let flat = [a[(0, 0)], a[(0, 1)], a[(1, 0)], a[(1, 1)]];
    let x = k.lu().solve(&rhs).ok_or(LyapunovError::Singular(flat))?;
    let p = Matrix2::new(x[0], x[2], x[1], x[3]);
    let p = (p + p.transpose()) * 0.5;
    if p[(0, 0)] > 0.0 && p.determinant() > 0.0 {
        Ok(p)
    } else {
        Err(LyapunovError::NotPositiveDefinite([
            p[(0, 0)],
            p[(0, 1)],
            p[(1, 0)],
            p[(1, 1)],
        ]))
    }
}

/// eq. (15): V(e) = 1/2 e^T P e.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quadratic {
    pub p: Matrix2<f64>,
}

impl Quadratic {
    pub fn new(a: Matrix2<f64>, q: Matrix2<f64>) -> Result<Self, LyapunovError> {
        Ok(Self {
            p: solve_lyapunov(&a, &q)?,
        })
    }

    pub fn value(&self, e1: f64, e2: f64) -> f64 {
        let p = &self.p;
        0.5 * (p[(0, 0)] * e1 * e1 + 2.0 * p[(0, 1)] * e1 * e2 + p[(1, 1)] * e2 * e2)
    }

    /// Decay rate alpha = lambda_min(Q) / lambda_max(P) of eq. (18) as corrected (errata C2).
    pub fn decay_rate(&self, q: &Matrix2<f64>) -> f64 {
        let lq = q.symmetric_eigenvalues().min();
        let lp = self.p.symmetric_eigenvalues().max();
        lq / lp
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq17_solution_satisfies_the_lyapunov_equation() {
        // A_z of eq. (14) with Table 2 gains.
        let a = Matrix2::new(-0.5, 1.0, -120.0, -120.0);
        let q = Matrix2::identity();
        let p = solve_lyapunov(&a, &q).unwrap();
        let residual = a.transpose() * p + p * a + q;
        assert!(residual.norm() < 1e-10, "{residual}");
        assert!((p - p.transpose()).norm() < 1e-15);
        // errata C2: eigenvalues of A_z are -1.51 and -118.99.
        let eig = a.complex_eigenvalues();
        let mut re: Vec<f64> = eig.iter().map(|c| c.re).collect();
        re.sort_by(f64::total_cmp);
        assert!(
            (re[0] + 118.99).abs() < 0.01 && (re[1] + 1.51).abs() < 0.01,
            "{re:?}"
        );
    }

    #[test]
    fn non_hurwitz_matrix_is_refused() {
        let a = Matrix2::new(0.5, 1.0, 0.0, -1.0);
        assert!(solve_lyapunov(&a, &Matrix2::identity()).is_err());
    }
}
