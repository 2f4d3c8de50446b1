//! Bootstrap second opinion on the parameter uncertainties (Efron & Tibshirani
//! 1993). Deterministic: a `ChaCha8Rng` seeded from the options.
//!
//! * [`BootstrapKind::Runs`] — parametric resampling of the runs behind each
//!   row: the nᵢ runs are redrawn from N(Sᵢ, σᵢ²), and the row's mean and
//!   standard deviation recomputed, so weights fluctuate as they would in a new
//!   sweep. Needs σᵢ > 0 and nᵢ ≥ 2 on every row.
//! * [`BootstrapKind::Points`] — case resampling of the rows (with
//!   replacement), for tables with one run per row or without σ.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{Prepared, Weighting, optimum};
use crate::error::{CalibrationError, Result};
use crate::models::Model;

/// Which resampling scheme.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BootstrapKind {
    /// Redraw the runs of each row (parametric).
    Runs,
    /// Resample rows with replacement.
    Points,
}

/// Bootstrap settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BootstrapOptions {
    /// Number of resamples.
    pub resamples: usize,
    /// Seed of the ChaCha8 generator.
    pub seed: u64,
    /// Scheme; None picks Runs when every row has σ > 0 and ≥ 2 runs, else Points.
    pub kind: Option<BootstrapKind>,
}

impl Default for BootstrapOptions {
    fn default() -> Self {
        Self {
            resamples: 1000,
            seed: 1,
            kind: None,
        }
    }
}

/// Bootstrap distribution of the parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BootstrapSummary {
    /// Scheme used.
    pub kind: BootstrapKind,
    /// Seed used.
    pub seed: u64,
    /// Resamples that produced a fit.
    pub resamples: usize,
    /// Resamples that could not be fitted (degenerate draws), skipped.
    pub failed: usize,
    /// Mean of each parameter over the resamples.
    pub mean: Vec<f64>,
    /// Standard deviation of each parameter (the bootstrap standard error).
    pub std: Vec<f64>,
    /// 15.87th percentile of each parameter.
    pub p16: Vec<f64>,
    /// 84.13th percentile of each parameter.
    pub p84: Vec<f64>,
}

/// Standard normal deviate by the Box–Muller transform (Box & Muller 1958).
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Linear-interpolation quantile of sorted data (Hyndman & Fan type 7).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let h = (sorted.len() - 1) as f64 * q;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// One resampled data set.
fn resample(data: &Prepared, kind: BootstrapKind, rng: &mut ChaCha8Rng) -> Prepared {
    let mut out = data.clone();
    match kind {
        BootstrapKind::Runs => {
            for i in 0..data.phi.len() {
                let n = data.runs[i] as usize;
                let draws: Vec<f64> = (0..n)
                    .map(|_| data.strength_pa[i] + data.std_pa[i] * normal(rng))
                    .collect();
                let mean = draws.iter().sum::<f64>() / n as f64;
                let var = draws.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
                out.strength_pa[i] = mean;
                out.std_pa[i] = var.sqrt();
            }
        }
        BootstrapKind::Points => {
            let n = data.phi.len();
            for i in 0..n {
                let k = rng.random_range(0..n);
                out.phi[i] = data.phi[k];
                out.strength_pa[i] = data.strength_pa[k];
                out.std_pa[i] = data.std_pa[k];
                out.runs[i] = data.runs[k];
                out.lines[i] = data.lines[k];
            }
        }
    }
    out
}

/// Run the bootstrap from the full-data optimum `best`.
pub(crate) fn run(
    data: &Prepared,
    model: &Model,
    best: &[f64],
    opts: &BootstrapOptions,
    max_iters: u64,
) -> Result<BootstrapSummary> {
    let runs_ok = data.weighting == Weighting::InverseVariance && data.runs.iter().all(|&n| n >= 2);
    let kind = opts.kind.unwrap_or(if runs_ok {
        BootstrapKind::Runs
    } else {
        BootstrapKind::Points
    });
    if kind == BootstrapKind::Runs && !runs_ok {
        return Err(CalibrationError::InvalidArgument(format!(
            "{}: the runs bootstrap needs strength_std_Pa > 0 and runs >= 2 on every row; use the points bootstrap",
            data.source
        )));
    }
    let m = model.n_params();
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut samples: Vec<Vec<f64>> = vec![Vec::with_capacity(opts.resamples); m];
    let mut failed = 0;
    for _ in 0..opts.resamples {
        let d = resample(data, kind, &mut rng);
        let mut distinct = d.phi.clone();
        distinct.sort_by(f64::total_cmp);
        distinct.dedup();
        let usable = distinct.len() > m && d.strength_pa.iter().all(|&s| s > 0.0);
        match usable.then(|| optimum(&d, model, best, max_iters)) {
            Some(Ok(min)) if min.params.iter().all(|x| x.is_finite()) => {
                for (k, v) in min.params.into_iter().enumerate() {
                    samples[k].push(v);
                }
            }
            _ => failed += 1,
        }
    }
    let ok = opts.resamples - failed;
    if ok < 2 {
        return Err(CalibrationError::FitFailed {
            model: model.name().into(),
            message: format!(
                "bootstrap: only {ok} of {} resamples could be fitted",
                opts.resamples
            ),
        });
    }
    let mut summary = BootstrapSummary {
        kind,
        seed: opts.seed,
        resamples: ok,
        failed,
        mean: vec![],
        std: vec![],
        p16: vec![],
        p84: vec![],
    };
    for mut s in samples {
        let mean = s.iter().sum::<f64>() / ok as f64;
        let var = s.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (ok - 1) as f64;
        s.sort_by(f64::total_cmp);
        summary.mean.push(mean);
        summary.std.push(var.sqrt());
        summary.p16.push(quantile(&s, 0.158_655_25));
        summary.p84.push(quantile(&s, 0.841_344_75));
    }
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_muller_has_unit_moments() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let n = 200_000;
        let xs: Vec<f64> = (0..n).map(|_| normal(&mut rng)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        // Standard errors: 1/√n ≈ 0.0022 for the mean, √(2/n) ≈ 0.0032 for the variance.
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((var - 1.0).abs() < 0.015, "{var}");
        let within = xs.iter().filter(|x| x.abs() < 1.0).count() as f64 / n as f64;
        assert!((within - 0.6827).abs() < 0.005, "{within}");
    }

    #[test]
    fn quantile_interpolates() {
        let s = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(quantile(&s, 0.0), 1.0);
        assert_eq!(quantile(&s, 0.5), 3.0);
        assert_eq!(quantile(&s, 0.625), 3.5);
        assert_eq!(quantile(&s, 1.0), 5.0);
    }
}
