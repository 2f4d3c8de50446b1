//! Fitting strength tables: closed-form start ([`linear`]), weighted nonlinear
//! least squares in linear strength space ([`nonlinear`]), parameter
//! covariance from the Jacobian ([`covariance`]) and a seeded bootstrap
//! ([`bootstrap`]). [`fit`] runs them in that order.

pub mod bootstrap;
pub mod covariance;
pub mod linear;
pub mod nonlinear;

use serde::{Deserialize, Serialize};

use crate::columns::{PHI, STRENGTH};
use crate::data::{PhiRange, StrengthTable};
use crate::error::{CalibrationError, CellError, Result};
use crate::models::Model;

pub use bootstrap::{BootstrapKind, BootstrapOptions, BootstrapSummary};

/// How points are weighted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Weighting {
    /// Inverse variance when every row has `strength_std_Pa` > 0, unweighted
    /// when every row has 0, an error when mixed.
    #[default]
    Auto,
    /// wᵢ = nᵢ / σᵢ² (inverse squared standard error of the mean); every row needs σᵢ > 0.
    InverseVariance,
    /// wᵢ = 1 (ordinary least squares in Pa).
    Unweighted,
    /// wᵢ = nᵢ / Sᵢ²: every point assumed to carry the same relative error (least squares
    /// in relative residuals), so that a law spanning decades is not fitted to its largest
    /// values alone. For points without a usable spread (one seed, or two seeds whose
    /// standard deviation is itself uncertain by ~70 %); the covariance is scaled by χ²_red.
    Relative,
}

/// Whether the covariance is rescaled by the reduced χ².
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CovarianceScaling {
    /// C = (JᵀWJ)⁻¹ χ²/(N − p): trusts the relative weights, not their scale.
    #[default]
    Scaled,
    /// C = (JᵀWJ)⁻¹: trusts the standard deviations as absolute (inverse-variance only).
    Absolute,
}

/// Options of [`fit`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitOptions {
    /// Rows used: `phi_min <= φ < phi_max` (default φ < 0.5 as in [P]).
    pub phi_range: PhiRange,
    /// Point weights.
    pub weighting: Weighting,
    /// Covariance scaling.
    pub scaling: CovarianceScaling,
    /// Bootstrap second opinion on the uncertainties (None: skip).
    pub bootstrap: Option<BootstrapOptions>,
    /// Iteration cap of the nonlinear solver.
    pub max_iters: u64,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            phi_range: PhiRange::default(),
            weighting: Weighting::Auto,
            scaling: CovarianceScaling::Scaled,
            bootstrap: None,
            max_iters: 500,
        }
    }
}

/// Residual of one point at the optimum.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Residual {
    /// Filling factor (dimensionless).
    pub phi: f64,
    /// Measured strength (Pa).
    #[serde(rename = "observed_Pa", alias = "observed_pa")]
    pub observed_pa: f64,
    /// Model strength (Pa).
    #[serde(rename = "fitted_Pa", alias = "fitted_pa")]
    pub fitted_pa: f64,
    /// (observed − fitted) √wᵢ: in units of the point's standard error when
    /// weighted; in Pa when unweighted.
    pub weighted: f64,
    /// 1-based line in the source file.
    pub line: u64,
}

/// Result of [`fit`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitResult {
    /// The fitted model.
    pub model: Model,
    /// Parameter names (see [`Model::param_names`]).
    pub names: Vec<String>,
    /// Parameter units.
    pub units: Vec<String>,
    /// Parameters at the optimum.
    pub params: Vec<f64>,
    /// 1σ standard errors from the covariance.
    pub stderr: Vec<f64>,
    /// Parameter covariance, row-major p×p.
    pub covariance: Vec<Vec<f64>>,
    /// Parameters of the closed-form linearised (log-space) start.
    pub start: Vec<f64>,
    /// χ² = Σ wᵢ (Sᵢ − S(φᵢ))².
    pub chi2: f64,
    /// Degrees of freedom N − p.
    pub dof: usize,
    /// χ²/(N − p); ≈ 1 when the weights are right and the model fits.
    pub chi2_red: f64,
    /// Number of points fitted.
    pub points: usize,
    /// Total runs behind the points.
    pub runs: u64,
    /// Weighting actually used (Auto resolved).
    pub weighting: Weighting,
    /// Covariance scaling used.
    pub scaling: CovarianceScaling,
    /// Filter applied.
    pub phi_range: PhiRange,
    /// Per-point residuals.
    pub residuals: Vec<Residual>,
    /// Solver iterations.
    pub iterations: u64,
    /// Whether the solver met its convergence test.
    pub converged: bool,
    /// Bootstrap summary, if requested.
    pub bootstrap: Option<BootstrapSummary>,
    /// Source of the data.
    pub source: String,
}

impl FitResult {
    /// Model strength (Pa) at `phi` with these parameters.
    pub fn eval(&self, phi: f64) -> f64 {
        self.model.eval(&self.params, phi)
    }

    /// 1σ uncertainty (Pa) of the model strength at `phi` (delta method).
    pub fn eval_std(&self, phi: f64) -> f64 {
        let n = self.params.len();
        let cov = nalgebra::DMatrix::from_fn(n, n, |i, j| self.covariance[i][j]);
        covariance::propagate(&cov, &self.model.gradient(&self.params, phi)).sqrt()
    }

    /// Value of the named parameter.
    pub fn param(&self, name: &str) -> Option<f64> {
        self.names
            .iter()
            .position(|n| n == name)
            .map(|i| self.params[i])
    }
}

/// Data prepared for fitting: filtered, checked, weights resolved.
#[derive(Debug, Clone)]
pub(crate) struct Prepared {
    pub source: String,
    pub phi: Vec<f64>,
    pub strength_pa: Vec<f64>,
    pub std_pa: Vec<f64>,
    pub runs: Vec<u32>,
    pub lines: Vec<u64>,
    pub weighting: Weighting,
}

impl Prepared {
    /// Weights wᵢ: nᵢ/σᵢ² (1/Pa²), nᵢ/Sᵢ² (1/Pa²) or 1.
    pub fn weights(&self) -> Vec<f64> {
        match self.weighting {
            Weighting::Unweighted => vec![1.0; self.phi.len()],
            Weighting::Relative => self
                .strength_pa
                .iter()
                .zip(&self.runs)
                .map(|(s, &n)| f64::from(n) / (s * s))
                .collect(),
            _ => self
                .std_pa
                .iter()
                .zip(&self.runs)
                .map(|(s, &n)| f64::from(n) / (s * s))
                .collect(),
        }
    }
}

/// Filter, check the model domain and the point count, resolve the weighting.
pub(crate) fn prepare(table: &StrengthTable, model: &Model, opts: &FitOptions) -> Result<Prepared> {
    let t = table.filter_phi(opts.phi_range)?;
    for p in &t.points {
        if let Some(problem) = model.domain_problem(p.phi, p.strength_pa) {
            let column = if p.strength_pa <= 0.0 { STRENGTH } else { PHI };
            return Err(CalibrationError::BadValue(Box::new(CellError {
                file: t.source.clone(),
                line: p.line,
                column: column.into(),
                value: if column == PHI { p.phi } else { p.strength_pa }.to_string(),
                problem,
                fix: "drop the row, restrict the phi range, or choose another model".into(),
            })));
        }
    }
    let needed = model.n_params() + 1;
    let distinct = t.distinct_phi();
    if distinct < needed {
        return Err(CalibrationError::TooFewPoints {
            file: t.source.clone(),
            model: model.name().into(),
            n_params: model.n_params(),
            needed,
            available: distinct,
        });
    }
    let zero = t.points.iter().find(|p| p.strength_std_pa == 0.0);
    let all_zero = t.points.iter().all(|p| p.strength_std_pa == 0.0);
    let weighting = match (opts.weighting, zero) {
        (Weighting::Unweighted, _) => Weighting::Unweighted,
        (Weighting::Relative, _) => Weighting::Relative,
        (Weighting::Auto, None) | (Weighting::InverseVariance, None) => Weighting::InverseVariance,
        (Weighting::Auto, Some(_)) if all_zero => Weighting::Unweighted,
        (_, Some(p)) => {
            return Err(CalibrationError::MixedWeights {
                file: t.source.clone(),
                line: p.line,
            });
        }
    };
    Ok(Prepared {
        source: t.source.clone(),
        phi: t.points.iter().map(|p| p.phi).collect(),
        strength_pa: t.points.iter().map(|p| p.strength_pa).collect(),
        std_pa: t.points.iter().map(|p| p.strength_std_pa).collect(),
        runs: t.points.iter().map(|p| p.runs).collect(),
        lines: t.points.iter().map(|p| p.line).collect(),
        weighting,
    })
}

/// Closed-form start: weighted line fit in the model's linearised coordinates,
/// with weights carried over by first-order error propagation (σ_v = σ_S |dv/dS|).
pub(crate) fn linear_start(data: &Prepared, model: &Model) -> Result<Vec<f64>> {
    let w = data.weights();
    let mut u = Vec::with_capacity(w.len());
    let mut v = Vec::with_capacity(w.len());
    let mut wl = Vec::with_capacity(w.len());
    // (Unweighted in Pa, w = 1, means relative weights ∝ S² in log space.)
    for ((&phi, &s), &wi) in data.phi.iter().zip(&data.strength_pa).zip(&w) {
        let (ui, vi) = model.linearize(phi, s).expect("domain checked in prepare");
        let slope = model.linearize_slope(s);
        u.push(ui);
        v.push(vi);
        wl.push(wi / (slope * slope));
    }
    // Normalise weights (scale-free) to keep the QR well conditioned.
    let wmax = wl.iter().cloned().fold(0.0, f64::max);
    wl.iter_mut().for_each(|x| *x /= wmax);
    let (alpha, beta) = linear::weighted_line_fit(&u, &v, &wl)?;
    Ok(model.from_line(alpha, beta))
}

/// Nonlinear optimum of prepared data from `start`.
pub(crate) fn optimum(
    data: &Prepared,
    model: &Model,
    start: &[f64],
    max_iters: u64,
) -> Result<nonlinear::Minimum> {
    let problem = nonlinear::WeightedResiduals {
        model: *model,
        phi: data.phi.clone(),
        strength_pa: data.strength_pa.clone(),
        weight: data.weights(),
    };
    nonlinear::minimize(problem, start, max_iters)
}

/// Fit `model` to `table`: filter by φ, closed-form start, weighted nonlinear
/// least squares, covariance from the Jacobian, optional bootstrap.
pub fn fit(table: &StrengthTable, model: &Model, opts: &FitOptions) -> Result<FitResult> {
    if opts.scaling == CovarianceScaling::Absolute && opts.weighting == Weighting::Unweighted {
        return Err(CalibrationError::InvalidArgument(
            "absolute covariance needs inverse-variance weights; use scaled covariance for an unweighted fit".into(),
        ));
    }
    let data = prepare(table, model, opts)?;
    let start = linear_start(&data, model)?;
    let min = optimum(&data, model, &start, opts.max_iters)?;
    let w = data.weights();
    let problem = nonlinear::WeightedResiduals {
        model: *model,
        phi: data.phi.clone(),
        strength_pa: data.strength_pa.clone(),
        weight: w.clone(),
    };
    let jw = problem.jacobian_matrix(&min.params);
    let inv = covariance::normal_inverse(&jw, model.name())?;
    let n = data.phi.len();
    let dof = n - model.n_params();
    let chi2 = min.chi2;
    let chi2_red = chi2 / dof as f64;
    let scaling = match data.weighting {
        Weighting::Unweighted | Weighting::Relative => CovarianceScaling::Scaled,
        _ => opts.scaling,
    };
    let cov = match scaling {
        CovarianceScaling::Scaled => inv * chi2_red,
        CovarianceScaling::Absolute => inv,
    };
    let residuals = (0..n)
        .map(|i| {
            let fitted = model.eval(&min.params, data.phi[i]);
            Residual {
                phi: data.phi[i],
                observed_pa: data.strength_pa[i],
                fitted_pa: fitted,
                weighted: (data.strength_pa[i] - fitted) * w[i].sqrt(),
                line: data.lines[i],
            }
        })
        .collect();
    let bootstrap = match &opts.bootstrap {
        Some(b) => Some(bootstrap::run(
            &data,
            model,
            &min.params,
            b,
            opts.max_iters,
        )?),
        None => None,
    };
    Ok(FitResult {
        model: *model,
        names: model.param_names().iter().map(|s| s.to_string()).collect(),
        units: model.param_units().iter().map(|s| s.to_string()).collect(),
        stderr: covariance::std_errors(&cov),
        covariance: (0..cov.nrows())
            .map(|i| (0..cov.ncols()).map(|j| cov[(i, j)]).collect())
            .collect(),
        params: min.params,
        start,
        chi2,
        dof,
        chi2_red,
        points: n,
        runs: data.runs.iter().map(|&r| u64::from(r)).sum(),
        weighting: data.weighting,
        scaling,
        phi_range: opts.phi_range,
        residuals,
        iterations: min.iterations,
        converged: min.converged,
        bootstrap,
        source: data.source,
    })
}
