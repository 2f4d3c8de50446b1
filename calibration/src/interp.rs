//! One-dimensional interpolation on sorted nodes, clamped at the ends.

/// Index i with xs[i] <= x < xs[i+1] and the fraction t in [0, 1], or the end
/// node when `x` is outside [xs[0], xs[n−1]] (clamping). `xs` strictly increasing.
fn bracket(xs: &[f64], x: f64) -> (usize, usize, f64) {
    let n = xs.len();
    assert!(n > 0, "interpolation needs at least one node");
    if n == 1 || x <= xs[0] {
        return (0, 0, 0.0);
    }
    if x >= xs[n - 1] {
        return (n - 1, n - 1, 0.0);
    }
    let hi = xs.partition_point(|&v| v <= x); // first node > x, in 1..n
    let lo = hi - 1;
    if xs[lo] == x {
        return (lo, lo, 0.0); // exactly at a node: return it untouched
    }
    (lo, hi, (x - xs[lo]) / (xs[hi] - xs[lo]))
}

/// Log-linear interpolation: ln y linear in x between nodes, i.e.
/// y = y_i (y_{i+1}/y_i)^t; clamped to the end values outside the nodes.
/// `ys` must be > 0.
pub fn log_linear(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    let (lo, hi, t) = bracket(xs, x);
    if lo == hi {
        return ys[lo];
    }
    (ys[lo].ln() + t * (ys[hi].ln() - ys[lo].ln())).exp()
}

/// Linear interpolation, clamped to the end values outside the nodes.
pub fn linear(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    let (lo, hi, t) = bracket(xs, x);
    if lo == hi {
        return ys[lo];
    }
    ys[lo] + t * (ys[hi] - ys[lo])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_linear_is_exact_for_exponentials_and_clamps() {
        let xs = [0.1, 0.2, 0.4, 0.5];
        let f = |x: f64| 3.0 * (7.0 * x).exp();
        let ys: Vec<f64> = xs.iter().map(|&x| f(x)).collect();
        for x in [0.1, 0.15, 0.2, 0.33, 0.49, 0.5] {
            assert!(
                (log_linear(&xs, &ys, x) / f(x) - 1.0).abs() < 1e-12,
                "x={x}"
            );
        }
        assert_eq!(log_linear(&xs, &ys, 0.0), ys[0]);
        assert_eq!(log_linear(&xs, &ys, 0.9), ys[3]);
        assert_eq!(linear(&xs, &[1.0, 2.0, 4.0, 5.0], 0.3), 3.0);
        assert_eq!(linear(&[0.3], &[2.0], 0.1), 2.0);
    }
}
