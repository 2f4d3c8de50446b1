//! Parameter covariance from the Jacobian at the optimum:
//! C = (JᵀWJ)⁻¹ (absolute) or C = (JᵀWJ)⁻¹ s² with s² = χ²/(N − p) (scaled),
//! the linearised least-squares covariance (Press et al., Numerical Recipes §15.5).

use nalgebra::DMatrix;

use crate::error::{CalibrationError, Result};

/// Inverse of JᵀWJ for the weighted Jacobian `jw` (rows already scaled by √wᵢ).
pub fn normal_inverse(jw: &DMatrix<f64>, model: &str) -> Result<DMatrix<f64>> {
    let jtj = jw.transpose() * jw;
    // Equilibrate before inverting: parameters differ by many orders of magnitude (a ~ 1e4 Pa, b ~ 1).
    let d: Vec<f64> = (0..jtj.nrows()).map(|k| jtj[(k, k)].sqrt()).collect();
    if d.iter().any(|x| !(x.is_finite() && *x > 0.0)) {
        return Err(singular(model));
    }
    let scaled = DMatrix::from_fn(jtj.nrows(), jtj.ncols(), |i, j| jtj[(i, j)] / (d[i] * d[j]));
    let chol = scaled.cholesky().ok_or_else(|| singular(model))?;
    // Reject near-singular problems: the scaled matrix has unit diagonal, so a
    // tiny pivot means (numerically) collinear parameters.
    let min_pivot = chol.l_dirty().diagonal().min();
    if min_pivot * min_pivot < 1e-13 {
        return Err(singular(model));
    }
    let inv = chol.inverse();
    Ok(DMatrix::from_fn(inv.nrows(), inv.ncols(), |i, j| {
        inv[(i, j)] / (d[i] * d[j])
    }))
}

fn singular(model: &str) -> CalibrationError {
    CalibrationError::FitFailed {
        model: model.to_string(),
        message: "JᵀWJ is singular at the optimum: the parameters are not identifiable from these phi values".into(),
    }
}

/// Standard errors: square roots of the covariance diagonal.
pub fn std_errors(cov: &DMatrix<f64>) -> Vec<f64> {
    (0..cov.nrows())
        .map(|k| cov[(k, k)].max(0.0).sqrt())
        .collect()
}

/// Variance of a derived quantity with gradient `g` (delta method: gᵀ C g).
pub fn propagate(cov: &DMatrix<f64>, g: &[f64]) -> f64 {
    let n = g.len();
    let mut v = 0.0;
    for i in 0..n {
        for j in 0..n {
            v += g[i] * cov[(i, j)] * g[j];
        }
    }
    v.max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// For a straight line y = α + βx with unit weights, (JᵀJ)⁻¹ has the textbook form.
    #[test]
    fn matches_line_fit_formula() {
        let x = [0.0, 1.0, 2.0, 4.0];
        let j = DMatrix::from_fn(4, 2, |i, k| if k == 0 { 1.0 } else { x[i] });
        let c = normal_inverse(&j, "line").unwrap();
        let n = 4.0;
        let sx: f64 = x.iter().sum();
        let sxx: f64 = x.iter().map(|v| v * v).sum();
        let det = n * sxx - sx * sx;
        assert!((c[(0, 0)] - sxx / det).abs() < 1e-12);
        assert!((c[(1, 1)] - n / det).abs() < 1e-12);
        assert!((c[(0, 1)] + sx / det).abs() < 1e-12);
        assert!((propagate(&c, &[1.0, 0.0]) - sxx / det).abs() < 1e-12);
    }

    #[test]
    fn singular_is_an_error() {
        let j = DMatrix::from_fn(3, 2, |_, k| if k == 0 { 1.0 } else { 2.0 });
        assert!(normal_inverse(&j, "line").is_err());
    }
}
