//! Closed-form start of the nonlinear fit: a weighted straight-line fit
//! v = α + β u in the model's linearised coordinates (log–log for the power
//! law), solved as a least-squares problem by Householder QR (faer).

use faer::Mat;
use faer::prelude::SolveLstsq;

use crate::error::{CalibrationError, Result};

/// Weighted least-squares line through (u, v) with weights `w` (> 0):
/// minimises Σ wᵢ (vᵢ − α − β uᵢ)²; returns (α, β).
pub fn weighted_line_fit(u: &[f64], v: &[f64], w: &[f64]) -> Result<(f64, f64)> {
    assert!(u.len() == v.len() && u.len() == w.len(), "length mismatch");
    let n = u.len();
    if n < 2 {
        return Err(CalibrationError::FitFailed {
            model: "linear start".into(),
            message: format!("a line needs 2 points, got {n}"),
        });
    }
    let (lo, hi) = u
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| {
            (l.min(x), h.max(x))
        });
    if hi - lo <= 1e-12 * hi.abs().max(lo.abs()).max(1.0) {
        return Err(CalibrationError::FitFailed {
            model: "linear start".into(),
            message: "all points have the same abscissa (same phi); need at least two distinct phi"
                .into(),
        });
    }
    // Row scaling by √w turns the weighted problem into an ordinary one.
    let a = Mat::<f64>::from_fn(n, 2, |i, j| w[i].sqrt() * if j == 0 { 1.0 } else { u[i] });
    let b = Mat::<f64>::from_fn(n, 1, |i, _| w[i].sqrt() * v[i]);
    let x = a.qr().solve_lstsq(&b);
    let (alpha, beta) = (x[(0, 0)], x[(1, 0)]);
    if !(alpha.is_finite() && beta.is_finite()) {
        return Err(CalibrationError::FitFailed {
            model: "linear start".into(),
            message: "singular line fit (all points at the same phi?)".into(),
        });
    }
    Ok((alpha, beta))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_line_is_recovered() {
        let u = [0.0, 1.0, 2.0, 5.0];
        let v: Vec<f64> = u.iter().map(|x| 3.0 - 0.5 * x).collect();
        let (a, b) = weighted_line_fit(&u, &v, &[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert!((a - 3.0).abs() < 1e-12 && (b + 0.5).abs() < 1e-12);
    }

    #[test]
    fn weights_match_normal_equations() {
        // Compare with the textbook weighted-regression formulas.
        let u = [0.1, 0.4, 0.5, 0.9, 1.3];
        let v = [1.0, 1.9, 2.4, 3.1, 4.4];
        let w = [1.0, 0.2, 5.0, 1.0, 0.5];
        let (sw, su, sv, suu, suv) = (0..5).fold((0.0, 0.0, 0.0, 0.0, 0.0), |acc, i| {
            (
                acc.0 + w[i],
                acc.1 + w[i] * u[i],
                acc.2 + w[i] * v[i],
                acc.3 + w[i] * u[i] * u[i],
                acc.4 + w[i] * u[i] * v[i],
            )
        });
        let beta = (sw * suv - su * sv) / (sw * suu - su * su);
        let alpha = (sv - beta * su) / sw;
        let (a, b) = weighted_line_fit(&u, &v, &w).unwrap();
        assert!((a - alpha).abs() < 1e-12 && (b - beta).abs() < 1e-12);
    }

    #[test]
    fn degenerate_u_is_an_error() {
        assert!(weighted_line_fit(&[0.3, 0.3, 0.3], &[1.0, 2.0, 3.0], &[1.0; 3]).is_err());
    }
}
