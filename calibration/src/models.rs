//! Strength models S(φ; θ) that can be fitted: the power law of [P] §4–5, the
//! exponential of Blum & Schräpler 2004, and the Güttler et al. 2009
//! compressive-strength law. Each model knows its parameters, its Jacobian and
//! a linearising transform that gives the closed-form start of the fit.

use serde::{Deserialize, Serialize};

use crate::laws::{PHI_1, PHI_2, guttler_pa};

const LN_10: f64 = std::f64::consts::LN_10;

/// A fittable model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Model {
    /// S = a φ^b; parameters `a` (Pa) and `b` (dimensionless) ([P] §4–5).
    PowerLaw,
    /// S = 10^(a + b φ) Pa; parameters `a` (log10 Pa) and `b` (log10 Pa per unit φ)
    /// (form of Blum & Schräpler 2004, T_SPH).
    Exponential,
    /// Σ = p_m ((φ₂ − φ₁)/(φ₂ − φ) − 1)^(Δ ln 10) (Güttler et al. 2009; [P] Eq. 8).
    /// Parameters `p_m` (Pa) and `delta`; with `free_phi` also `phi_1`, `phi_2`,
    /// otherwise φ₁, φ₂ are held at the given values.
    Guttler {
        /// φ₁ (dimensionless): fixed value, or start value when `free_phi`.
        phi_1: f64,
        /// φ₂ (dimensionless): fixed value, or start value when `free_phi`.
        phi_2: f64,
        /// Fit φ₁ and φ₂ as well.
        free_phi: bool,
    },
}

impl Model {
    /// The Güttler law with the published φ₁ = 0.12, φ₂ = 0.58 held fixed.
    pub const GUTTLER_FIXED: Model = Model::Guttler {
        phi_1: PHI_1,
        phi_2: PHI_2,
        free_phi: false,
    };

    /// Parse `power`, `exp` or `guttler` (φ₁, φ₂ fixed at the published values).
    pub fn from_name(name: &str) -> Option<Self> {
        match name.to_ascii_lowercase().as_str() {
            "power" | "power_law" | "powerlaw" => Some(Self::PowerLaw),
            "exp" | "exponential" => Some(Self::Exponential),
            "guttler" | "güttler" => Some(Self::GUTTLER_FIXED),
            _ => None,
        }
    }

    /// Short name (`power`, `exp`, `guttler`).
    pub fn name(&self) -> &'static str {
        match self {
            Self::PowerLaw => "power",
            Self::Exponential => "exp",
            Self::Guttler { .. } => "guttler",
        }
    }

    /// Human-readable formula.
    pub fn formula(&self) -> &'static str {
        match self {
            Self::PowerLaw => "S = a phi^b",
            Self::Exponential => "S = 10^(a + b phi) Pa",
            Self::Guttler { .. } => "S = p_m ((phi_2 - phi_1)/(phi_2 - phi) - 1)^(delta ln 10)",
        }
    }

    /// Names of the free parameters, in order.
    pub fn param_names(&self) -> &'static [&'static str] {
        match self {
            Self::PowerLaw | Self::Exponential => &["a", "b"],
            Self::Guttler {
                free_phi: false, ..
            } => &["p_m", "delta"],
            Self::Guttler { free_phi: true, .. } => &["p_m", "delta", "phi_1", "phi_2"],
        }
    }

    /// Units of the free parameters, in order.
    pub fn param_units(&self) -> &'static [&'static str] {
        match self {
            Self::PowerLaw => &["Pa", "1"],
            Self::Exponential => &["log10(Pa)", "log10(Pa)"],
            Self::Guttler {
                free_phi: false, ..
            } => &["Pa", "1"],
            Self::Guttler { free_phi: true, .. } => &["Pa", "1", "1", "1"],
        }
    }

    /// Number of free parameters.
    pub fn n_params(&self) -> usize {
        self.param_names().len()
    }

    /// (φ₁, φ₂) in effect for parameter vector `p`.
    fn guttler_phis(&self, p: &[f64]) -> (f64, f64) {
        match *self {
            Self::Guttler { free_phi: true, .. } => (p[2], p[3]),
            Self::Guttler { phi_1, phi_2, .. } => (phi_1, phi_2),
            _ => unreachable!("not a Güttler model"),
        }
    }

    /// Model strength in Pa at `phi` for parameters `p`. NaN where the model is
    /// undefined (Güttler outside φ₁ < φ < φ₂).
    pub fn eval(&self, p: &[f64], phi: f64) -> f64 {
        match self {
            // [P] §4–5: S = a φ^b.
            Self::PowerLaw => p[0] * phi.powf(p[1]),
            // Blum & Schräpler 2004 form: S = 10^(a + b φ).
            Self::Exponential => 10f64.powf(p[0] + p[1] * phi),
            Self::Guttler { .. } => {
                let (phi_1, phi_2) = self.guttler_phis(p);
                if phi <= phi_1 || phi >= phi_2 {
                    f64::NAN
                } else {
                    guttler_pa(phi, p[0], p[1], phi_1, phi_2)
                }
            }
        }
    }

    /// ∂S/∂θ at `phi`, one entry per parameter.
    pub fn gradient(&self, p: &[f64], phi: f64) -> Vec<f64> {
        match self {
            Self::PowerLaw => {
                let pb = phi.powf(p[1]);
                vec![pb, p[0] * pb * phi.ln()]
            }
            Self::Exponential => {
                let s = self.eval(p, phi);
                vec![s * LN_10, s * LN_10 * phi]
            }
            Self::Guttler { free_phi, .. } => {
                let (phi_1, phi_2) = self.guttler_phis(p);
                let s = self.eval(p, phi);
                let e = p[1] * LN_10;
                let x = (phi_2 - phi_1) / (phi_2 - phi) - 1.0;
                let mut g = vec![s / p[0], s * LN_10 * x.ln()];
                if *free_phi {
                    // dS/dx = e S / x; dx/dφ₁ = −1/(φ₂−φ); dx/dφ₂ = (φ₁−φ)/(φ₂−φ)².
                    let ds_dx = e * s / x;
                    g.push(-ds_dx / (phi_2 - phi));
                    g.push(ds_dx * (phi_1 - phi) / (phi_2 - phi).powi(2));
                }
                g
            }
        }
    }

    /// Linearising transform (u, v) of a point, with v = α + β u exactly on the
    /// model curve; `None` where the point is outside the model's domain.
    pub fn linearize(&self, phi: f64, s: f64) -> Option<(f64, f64)> {
        if s <= 0.0 {
            return None;
        }
        match self {
            Self::PowerLaw => Some((phi.ln(), s.ln())),
            Self::Exponential => Some((phi, s.log10())),
            Self::Guttler { phi_1, phi_2, .. } => {
                if phi <= *phi_1 || phi >= *phi_2 {
                    return None;
                }
                let x = (phi_2 - phi_1) / (phi_2 - phi) - 1.0;
                Some((LN_10 * x.ln(), s.ln()))
            }
        }
    }

    /// d v / d S of the linearising transform, to carry weights into the line fit.
    pub fn linearize_slope(&self, s: f64) -> f64 {
        match self {
            Self::Exponential => 1.0 / (s * LN_10),
            Self::PowerLaw | Self::Guttler { .. } => 1.0 / s,
        }
    }

    /// Parameters from the intercept α and slope β of the linearised fit.
    pub fn from_line(&self, alpha: f64, beta: f64) -> Vec<f64> {
        match *self {
            Self::PowerLaw => vec![alpha.exp(), beta],
            Self::Exponential => vec![alpha, beta],
            Self::Guttler {
                phi_1,
                phi_2,
                free_phi,
            } => {
                let mut p = vec![alpha.exp(), beta];
                if free_phi {
                    p.extend([phi_1, phi_2]);
                }
                p
            }
        }
    }

    /// Why a point cannot be fitted by this model, if it cannot.
    pub fn domain_problem(&self, phi: f64, s: f64) -> Option<String> {
        if s <= 0.0 {
            return Some(format!(
                "strength must be > 0 for the {} model (it is fitted from log S)",
                self.name()
            ));
        }
        if let Self::Guttler { phi_1, phi_2, .. } = self
            && (phi <= *phi_1 || phi >= *phi_2)
        {
            return Some(format!(
                "the Güttler law needs phi_1 < phi < phi_2 = {phi_1} .. {phi_2} (value {phi})"
            ));
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The analytic gradient agrees with central finite differences.
    #[test]
    fn gradients_match_finite_differences() {
        let cases: [(Model, Vec<f64>); 4] = [
            (Model::PowerLaw, vec![12.6e3, 1.77]),
            (Model::Exponential, vec![2.8, 1.48]),
            (Model::GUTTLER_FIXED, vec![13e3, 0.58]),
            (
                Model::Guttler {
                    phi_1: 0.12,
                    phi_2: 0.58,
                    free_phi: true,
                },
                vec![13e3, 0.58, 0.12, 0.58],
            ),
        ];
        for (model, p) in cases {
            for phi in [0.15, 0.3, 0.45] {
                let g = model.gradient(&p, phi);
                for k in 0..p.len() {
                    let h = 1e-6 * p[k].abs().max(1e-3);
                    let (mut hi, mut lo) = (p.clone(), p.clone());
                    hi[k] += h;
                    lo[k] -= h;
                    let fd = (model.eval(&hi, phi) - model.eval(&lo, phi)) / (2.0 * h);
                    let scale = fd.abs().max(1e-6);
                    assert!(
                        (g[k] - fd).abs() < 1e-5 * scale,
                        "{} param {k} at φ={phi}: {} vs {fd}",
                        model.name(),
                        g[k]
                    );
                }
            }
        }
    }

    /// The linearised line through two model points returns the parameters.
    #[test]
    fn linearisation_inverts() {
        for (model, p) in [
            (Model::PowerLaw, vec![21.7e3, 2.65]),
            (Model::Exponential, vec![2.8, 1.48]),
            (Model::GUTTLER_FIXED, vec![13e3, 0.58]),
        ] {
            let (u1, v1) = model.linearize(0.2, model.eval(&p, 0.2)).unwrap();
            let (u2, v2) = model.linearize(0.4, model.eval(&p, 0.4)).unwrap();
            let beta = (v2 - v1) / (u2 - u1);
            let q = model.from_line(v1 - beta * u1, beta);
            for (a, b) in p.iter().zip(&q) {
                assert!(
                    (a - b).abs() < 1e-9 * a.abs(),
                    "{}: {p:?} vs {q:?}",
                    model.name()
                );
            }
        }
    }

    #[test]
    fn names_round_trip() {
        for m in [Model::PowerLaw, Model::Exponential, Model::GUTTLER_FIXED] {
            assert_eq!(Model::from_name(m.name()), Some(m));
            assert_eq!(m.param_names().len(), m.param_units().len());
        }
        assert_eq!(Model::from_name("spline"), None);
    }
}
