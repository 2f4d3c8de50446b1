//! Weighted nonlinear least squares in linear strength space, run through
//! argmin's `Executor`. argmin 0.11 ships Gauss–Newton but no damped variant,
//! and undamped Gauss–Newton can overshoot into the undefined region of the
//! Güttler law; so this module supplies a Levenberg–Marquardt step
//! (Marquardt 1963, diagonal scaling; Nocedal & Wright 2006 §10.3) as an argmin
//! [`Solver`], and the weighted-residual problem as an argmin
//! [`Operator`] + [`Jacobian`].

use argmin::core::{
    Error as ArgminError, Executor, IterState, Jacobian, KV, Operator, Problem, Solver, State,
    TerminationReason, TerminationStatus,
};
use nalgebra::{DMatrix, DVector};

use crate::error::{CalibrationError, Result};
use crate::models::Model;

/// Weighted residuals rᵢ = √wᵢ (S(φᵢ; θ) − Sᵢ) of one data set.
#[derive(Debug, Clone)]
pub struct WeightedResiduals {
    /// Model being fitted.
    pub model: Model,
    /// Filling factors (dimensionless).
    pub phi: Vec<f64>,
    /// Measured strengths (Pa).
    pub strength_pa: Vec<f64>,
    /// Weights wᵢ (1/Pa²); residuals are scaled by √wᵢ.
    pub weight: Vec<f64>,
}

impl WeightedResiduals {
    /// Residual vector at `p` (NaN entries where the model is undefined).
    pub fn residuals(&self, p: &[f64]) -> DVector<f64> {
        DVector::from_iterator(
            self.phi.len(),
            (0..self.phi.len()).map(|i| {
                self.weight[i].sqrt() * (self.model.eval(p, self.phi[i]) - self.strength_pa[i])
            }),
        )
    }

    /// Jacobian ∂rᵢ/∂θⱼ at `p`.
    pub fn jacobian_matrix(&self, p: &[f64]) -> DMatrix<f64> {
        let n = self.phi.len();
        let m = self.model.n_params();
        let mut j = DMatrix::zeros(n, m);
        for i in 0..n {
            let g = self.model.gradient(p, self.phi[i]);
            let sw = self.weight[i].sqrt();
            for k in 0..m {
                j[(i, k)] = sw * g[k];
            }
        }
        j
    }
}

impl Operator for WeightedResiduals {
    type Param = DVector<f64>;
    type Output = DVector<f64>;
    fn apply(&self, p: &Self::Param) -> std::result::Result<Self::Output, ArgminError> {
        Ok(self.residuals(p.as_slice()))
    }
}

impl Jacobian for WeightedResiduals {
    type Param = DVector<f64>;
    type Jacobian = DMatrix<f64>;
    fn jacobian(&self, p: &Self::Param) -> std::result::Result<Self::Jacobian, ArgminError> {
        Ok(self.jacobian_matrix(p.as_slice()))
    }
}

/// Sum of squares, +∞ when any residual is not finite (outside the model domain).
fn sum_sq(r: &DVector<f64>) -> f64 {
    let c = r.norm_squared();
    if c.is_finite() { c } else { f64::INFINITY }
}

/// Levenberg–Marquardt with Marquardt's diagonal scaling, as an argmin solver.
/// The cost carried in the argmin state is χ² = Σ rᵢ².
#[derive(Debug, Clone)]
pub struct LevenbergMarquardt {
    /// Damping λ (dimensionless, relative to diag(JᵀJ)).
    lambda: f64,
    /// Stop when the relative χ² decrease of an accepted step is below this.
    ftol: f64,
    /// Stop when every relative parameter change is below this.
    xtol: f64,
    /// Set when the solver has converged (or cannot improve any further).
    done: bool,
}

impl Default for LevenbergMarquardt {
    fn default() -> Self {
        Self {
            lambda: 1e-3,
            ftol: 1e-15,
            xtol: 1e-13,
            done: false,
        }
    }
}

type LmState = IterState<DVector<f64>, (), DMatrix<f64>, (), DVector<f64>, f64>;

impl<O> Solver<O, LmState> for LevenbergMarquardt
where
    O: Operator<Param = DVector<f64>, Output = DVector<f64>>
        + Jacobian<Param = DVector<f64>, Jacobian = DMatrix<f64>>,
{
    fn name(&self) -> &str {
        "Levenberg-Marquardt"
    }

    fn init(
        &mut self,
        problem: &mut Problem<O>,
        state: LmState,
    ) -> std::result::Result<(LmState, Option<KV>), ArgminError> {
        let p = state
            .get_param()
            .cloned()
            .ok_or_else(|| anyhow_msg("Levenberg-Marquardt needs a start vector"))?;
        let r = problem.apply(&p)?;
        let cost = sum_sq(&r);
        if !cost.is_finite() {
            return Err(anyhow_msg(
                "the start parameters lie outside the model's domain",
            ));
        }
        Ok((state.param(p).residuals(r).cost(cost), None))
    }

    fn next_iter(
        &mut self,
        problem: &mut Problem<O>,
        state: LmState,
    ) -> std::result::Result<(LmState, Option<KV>), ArgminError> {
        let p = state
            .get_param()
            .cloned()
            .ok_or_else(|| anyhow_msg("missing parameters"))?;
        let r = state
            .get_residuals()
            .cloned()
            .ok_or_else(|| anyhow_msg("missing residuals"))?;
        let cost = state.get_cost();
        let j = problem.jacobian(&p)?;
        let jtj = j.transpose() * &j;
        let g = j.transpose() * &r;
        let diag_max = jtj.diagonal().max().max(f64::MIN_POSITIVE);
        // Marquardt: (JᵀJ + λ diag(JᵀJ)) δ = −Jᵀr, retried with larger λ until χ² drops.
        while self.lambda < 1e16 {
            let mut a = jtj.clone();
            for k in 0..a.nrows() {
                a[(k, k)] += self.lambda * jtj[(k, k)].max(1e-15 * diag_max);
            }
            let Some(chol) = a.cholesky() else {
                self.lambda *= 10.0;
                continue;
            };
            let delta = -chol.solve(&g);
            let p_new = &p + &delta;
            let r_new = problem.apply(&p_new)?;
            let cost_new = sum_sq(&r_new);
            if cost_new <= cost {
                self.lambda = (self.lambda * 0.1).max(1e-12);
                let rel_f = (cost - cost_new) / cost.max(f64::MIN_POSITIVE);
                let rel_x = delta
                    .iter()
                    .zip(p.iter())
                    .map(|(d, x)| d.abs() / x.abs().max(1e-12))
                    .fold(0.0, f64::max);
                self.done = cost_new == 0.0 || rel_f < self.ftol || rel_x < self.xtol;
                return Ok((state.param(p_new).residuals(r_new).cost(cost_new), None));
            }
            self.lambda *= 10.0;
        }
        // No step along any damping reduces χ²: at a minimum to working precision.
        self.done = true;
        Ok((state.param(p).residuals(r).cost(cost), None))
    }

    fn terminate(&mut self, _state: &LmState) -> TerminationStatus {
        if self.done {
            TerminationStatus::Terminated(TerminationReason::SolverConverged)
        } else {
            TerminationStatus::NotTerminated
        }
    }
}

fn anyhow_msg(msg: &str) -> ArgminError {
    ArgminError::msg(msg.to_string())
}

/// Outcome of [`minimize`].
#[derive(Debug, Clone)]
pub struct Minimum {
    /// Parameters at the optimum.
    pub params: Vec<f64>,
    /// χ² = Σ wᵢ (S(φᵢ) − Sᵢ)² at the optimum.
    pub chi2: f64,
    /// Iterations used.
    pub iterations: u64,
    /// True when the solver stopped by its convergence test, not the iteration cap.
    pub converged: bool,
}

/// Minimise χ² of `problem` from `start` with at most `max_iters` LM iterations.
pub fn minimize(problem: WeightedResiduals, start: &[f64], max_iters: u64) -> Result<Minimum> {
    let name = problem.model.name().to_string();
    let res = Executor::new(problem, LevenbergMarquardt::default())
        .configure(|s| {
            s.param(DVector::from_column_slice(start))
                .max_iters(max_iters)
        })
        .run()
        .map_err(|e| CalibrationError::FitFailed {
            model: name.clone(),
            message: e.to_string(),
        })?;
    let state = res.state();
    let params = state
        .get_best_param()
        .or(state.get_param())
        .ok_or_else(|| CalibrationError::FitFailed {
            model: name.clone(),
            message: "optimiser returned no parameters".into(),
        })?
        .as_slice()
        .to_vec();
    let converged = matches!(
        state.get_termination_reason(),
        Some(TerminationReason::SolverConverged)
    );
    Ok(Minimum {
        params,
        chi2: state.get_best_cost(),
        iterations: state.get_iter(),
        converged,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// From a start 30 % off, the solver reaches the exact parameters.
    #[test]
    fn converges_from_a_poor_start() {
        let phi: Vec<f64> = (1..=8).map(|i| 0.1 + 0.05 * f64::from(i)).collect();
        let truth = [13e3, 0.58];
        let s: Vec<f64> = phi
            .iter()
            .map(|&x| Model::GUTTLER_FIXED.eval(&truth, x))
            .collect();
        let pr = WeightedResiduals {
            model: Model::GUTTLER_FIXED,
            weight: s.iter().map(|v| 1.0 / (0.05 * v).powi(2)).collect(),
            phi,
            strength_pa: s,
        };
        let m = minimize(pr, &[9e3, 0.8], 200).unwrap();
        assert!(m.converged, "{m:?}");
        assert!((m.params[0] / truth[0] - 1.0).abs() < 1e-9, "{m:?}");
        assert!((m.params[1] / truth[1] - 1.0).abs() < 1e-9, "{m:?}");
    }
}
