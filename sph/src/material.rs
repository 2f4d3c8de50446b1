//! Porous-dust material: φ-dependent moduli, the Sirono pressure state machine with
//! compressive and tensile limits, and the mapping of shear strength to the von Mises
//! yield stress Y (models A/B/C/D). Pure functions, unit-tested.
//!
//! Units: Pa, kg/m³; φ = ρ/ρ_s is dimensionless.

use dustcal_calibration::laws;
use serde::{Deserialize, Serialize};

/// Which shear strength sets the von Mises yield stress Y.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
pub enum ShearModel {
    /// Y = S_SPH = √(Σ_SPH T_SPH) (Sirono 2004; Seizinger et al. 2013 Eq. 10).
    A,
    /// Y = S_MD = 21.7 φ^2.65 kPa, the literal plug-in (Seizinger et al. 2013, S fit).
    B,
    /// Y = √3 S_MD: von Mises pure-shear yield k = Y/√3 equals the MD simple-shear strength.
    C,
    /// All strengths from the MD tables: T = T_MD, Σ = Σ table, Y = √3 S_MD (as C).
    D,
}

impl ShearModel {
    /// All models in order.
    pub const ALL: [ShearModel; 4] = [Self::A, Self::B, Self::C, Self::D];
    /// One-letter name.
    pub fn name(self) -> &'static str {
        match self {
            Self::A => "A",
            Self::B => "B",
            Self::C => "C",
            Self::D => "D",
        }
    }
    /// Parse "A".."D" (case-insensitive).
    pub fn parse(s: &str) -> Option<Self> {
        match s.trim().to_ascii_uppercase().as_str() {
            "A" => Some(Self::A),
            "B" => Some(Self::B),
            "C" => Some(Self::C),
            "D" => Some(Self::D),
            _ => None,
        }
    }
}

/// The three strengths at one φ (Pa).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointStrengths {
    /// Compressive strength Σ (Pa).
    pub sigma: f64,
    /// Tensile strength T > 0 (Pa).
    pub tensile: f64,
    /// Von Mises yield stress Y (Pa).
    pub yield_y: f64,
}

pub use dustcal_calibration::table::MaterialTable;

/// Where T, S and Σ come from.
#[derive(Debug, Clone, PartialEq)]
pub enum StrengthSource {
    /// The published laws of `dustcal_calibration::laws`.
    Published,
    /// A material table of the calibration crate (log-linear in φ, clamped at the ends).
    Table(Box<MaterialTable>),
}

/// Strength model: source plus shear model, with the Σ cap.
#[derive(Debug, Clone, PartialEq)]
pub struct StrengthModel {
    /// Source of the strengths.
    pub source: StrengthSource,
    /// Shear model mapping to Y.
    pub model: ShearModel,
    /// Cap on Σ (Pa); continuum.md §4.1 (Σ → ∞ at φ₂).
    pub sigma_cap_pa: f64,
}

impl StrengthModel {
    /// Strengths at φ.
    pub fn at(&self, phi: f64) -> PointStrengths {
        let sqrt3 = 3f64.sqrt();
        let (sigma, tensile, yield_y) = match (&self.source, self.model) {
            // Seizinger et al. 2013 Eqs. 8–10 (Güttler 2009, Blum & Schräpler 2004, Sirono 2004).
            (StrengthSource::Published, ShearModel::A) => (
                laws::sigma_sph_pa(phi),
                laws::tensile_sph_pa(phi),
                laws::shear_sph_pa(phi),
            ),
            (StrengthSource::Published, ShearModel::B) => (
                laws::sigma_sph_pa(phi),
                laws::tensile_sph_pa(phi),
                laws::shear_md_pa(phi),
            ),
            (StrengthSource::Published, ShearModel::C) => (
                laws::sigma_sph_pa(phi),
                laws::tensile_sph_pa(phi),
                sqrt3 * laws::shear_md_pa(phi),
            ),
            // D: T = 12.6 φ^1.77 kPa (Seizinger 2013 §4), Σ_SPH (agrees with MD, Seizinger 2012).
            (StrengthSource::Published, ShearModel::D) => (
                laws::sigma_sph_pa(phi),
                laws::tensile_md_all_pa(phi),
                sqrt3 * laws::shear_md_pa(phi),
            ),
            (StrengthSource::Table(t), m) => {
                let st = t.strengths_at(phi);
                let (ten, sh, sig) = (st.tensile_pa, st.shear_pa, st.compressive_pa);
                match m {
                    // A, B, C take only S from the table: Σ and T stay the SPH laws.
                    ShearModel::A => (
                        laws::sigma_sph_pa(phi),
                        laws::tensile_sph_pa(phi),
                        laws::shear_sph_pa(phi),
                    ),
                    ShearModel::B => (laws::sigma_sph_pa(phi), laws::tensile_sph_pa(phi), sh),
                    ShearModel::C => (
                        laws::sigma_sph_pa(phi),
                        laws::tensile_sph_pa(phi),
                        sqrt3 * sh,
                    ),
                    ShearModel::D => (sig, ten, sqrt3 * sh),
                }
            }
        };
        PointStrengths {
            sigma: sigma.min(self.sigma_cap_pa),
            tensile,
            yield_y,
        }
    }
}

/// Whether the columns of `table` that `model` reads were measured over the filling factors
/// `span` = (min, max) a scene sets up: A reads no column, B and C the shear column, D all
/// three. Errors name the column, its measured range and the span. A column without a
/// measured range (a published law) always passes; 0.005 of slack allows for rounding.
pub fn table_coverage(
    table: &MaterialTable,
    model: ShearModel,
    span: (f64, f64),
) -> Result<(), String> {
    use dustcal_calibration::table::Quantity;
    let used: &[Quantity] = match model {
        ShearModel::A => &[],
        ShearModel::B | ShearModel::C => &[Quantity::Shear],
        ShearModel::D => &Quantity::ALL,
    };
    const SLACK: f64 = 0.005;
    for q in used {
        let Some(col) = table.provenance.columns.iter().find(|c| c.quantity == *q) else {
            continue;
        };
        if let Some([lo, hi]) = col.phi_measured
            && (span.0 < lo - SLACK || span.1 > hi + SLACK)
        {
            return Err(format!(
                "the scene spans φ {:.3}–{:.3} but the {} column was measured over φ {lo:.3}–{hi:.3} only (model {} reads it)",
                span.0,
                span.1,
                q.name(),
                model.name()
            ));
        }
    }
    Ok(())
}

/// Read a material table of the calibration crate (`MaterialTable::read`, CSV or JSON).
pub fn load_table(path: &std::path::Path) -> Result<MaterialTable, String> {
    MaterialTable::read(path).map_err(|e| e.to_string())
}

/// How the bulk modulus follows the density.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum KMode {
    /// K re-evaluated only at plastic events (miluphcuda src/pressure.cu).
    Frozen,
    /// K = K(ρ) everywhere (continuum.md §4.2: first yield at φ ≈ 0.165 instead of never).
    #[default]
    Continuous,
}

/// Sirono/Geretshauser EOS parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SironoParams {
    /// Matrix (solid) density ρ_s (kg/m³).
    pub rho_s: f64,
    /// Bulk modulus at φ_ref (Pa).
    pub k0_pa: f64,
    /// Reference filling factor of K0.
    pub phi_ref: f64,
    /// Exponent γ_K of K(φ) = K0 (φ/φ_ref)^γ_K.
    pub gamma_k: f64,
    /// Floor on K (Pa); miluphcuda uses 2000 Pa.
    pub k_floor_pa: f64,
    /// Frozen or continuous K.
    pub k_mode: KMode,
}

impl SironoParams {
    /// K(ρ) = K0 (ρ/ρ_0)^γ_K, floored (Geretshauser 2010; miluphcuda porsirono_K_0, gamma_K).
    pub fn k_of_rho(&self, rho: f64) -> f64 {
        (self.k0_pa * (rho / (self.rho_s * self.phi_ref)).powf(self.gamma_k)).max(self.k_floor_pa)
    }
    /// A stress-free history at density ρ.
    pub fn fresh(&self, rho: f64) -> History {
        History {
            rho0p: rho,
            rho_cp: rho,
            rho_cm: rho,
            k: self.k_of_rho(rho),
        }
    }
}

/// Committed Sirono history of a particle (continuum.md §1.4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct History {
    /// Zero-pressure density ρ'_0 of the current elastic branch (kg/m³).
    pub rho0p: f64,
    /// Density where it last yielded in compression, ρ_c⁺ (kg/m³).
    pub rho_cp: f64,
    /// Density where it last yielded in tension, ρ_c⁻ (kg/m³).
    pub rho_cm: f64,
    /// Bulk modulus of the current branch (Pa; used with [`KMode::Frozen`]).
    pub k: f64,
}

/// Which branch of the pressure state machine a trial took.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Branch {
    /// Inside the elastic band.
    Elastic,
    /// Compaction on Σ: history moves.
    Compaction,
    /// Tensile yield on −T: history moves.
    Tension,
    /// Over-limit trial back inside (ρ_c⁻, ρ_c⁺): p clamped, history kept.
    Clamped,
}

/// Result of one EOS evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EosResult {
    /// Pressure (Pa), −T ≤ p ≤ Σ.
    pub p: f64,
    /// Bulk modulus in effect (Pa).
    pub k: f64,
    /// Branch taken.
    pub branch: Branch,
    /// History to commit if this is the end of a step.
    pub hist: History,
}

/// Sirono pressure as modified by Geretshauser (continuum.md §1.4; miluphcuda src/pressure.cu).
pub fn sirono_pressure(
    par: &SironoParams,
    rho: f64,
    h: &History,
    sigma: f64,
    tensile: f64,
) -> EosResult {
    let k_el = match par.k_mode {
        KMode::Frozen => h.k,
        KMode::Continuous => par.k_of_rho(rho),
    };
    // Elastic branch p = K(ρ/ρ'_0 − 1).
    let p_trial = k_el * (rho / h.rho0p - 1.0);
    if rho > h.rho_cp && p_trial >= sigma {
        let k = par.k_of_rho(rho);
        EosResult {
            p: sigma,
            k,
            branch: Branch::Compaction,
            hist: History {
                rho0p: rho / (1.0 + sigma / k),
                rho_cp: rho,
                rho_cm: h.rho_cm,
                k,
            },
        }
    } else if rho < h.rho_cm && p_trial <= -tensile {
        let k = par.k_of_rho(rho);
        // Mirror image: ρ'_0 = ρ/(1 − T/K), guarded for T ≥ K.
        let denom = (1.0 - tensile / k).max(0.05);
        EosResult {
            p: -tensile,
            k,
            branch: Branch::Tension,
            hist: History {
                rho0p: rho / denom,
                rho_cp: h.rho_cp,
                rho_cm: rho,
                k,
            },
        }
    } else if p_trial > sigma || p_trial < -tensile {
        EosResult {
            p: p_trial.clamp(-tensile, sigma),
            k: k_el,
            branch: Branch::Clamped,
            hist: *h,
        }
    } else {
        EosResult {
            p: p_trial,
            k: k_el,
            branch: Branch::Elastic,
            hist: *h,
        }
    }
}

/// The constitutive material of a simulation.
#[derive(Debug, Clone, PartialEq)]
pub enum Material {
    /// Porous dust (Sirono/Geretshauser) with μ = K/2.
    Sirono {
        /// EOS parameters.
        par: SironoParams,
        /// Strengths.
        strengths: Box<StrengthModel>,
    },
    /// Linear elastic (test problems): p = K(ρ/ρ0 − 1), constant μ, optional yield Y.
    Elastic {
        /// Reference density (kg/m³).
        rho0: f64,
        /// Bulk modulus (Pa).
        k: f64,
        /// Shear modulus (Pa).
        mu: f64,
        /// Von Mises yield stress (Pa), `f64::INFINITY` for none.
        yield_y: f64,
    },
}

/// Per-particle material response at one stage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointResponse {
    /// Pressure (Pa).
    pub p: f64,
    /// Shear modulus μ (Pa).
    pub mu: f64,
    /// Longitudinal wave speed c_L = √((K + 4μ/3)/ρ) (m/s).
    pub c: f64,
    /// Yield stress Y (Pa).
    pub yield_y: f64,
    /// Branch and history candidate.
    pub eos: EosResult,
}

impl Material {
    /// Stress-free history at ρ.
    pub fn fresh(&self, rho: f64) -> History {
        match self {
            Material::Sirono { par, .. } => par.fresh(rho),
            Material::Elastic { rho0, k, .. } => History {
                rho0p: *rho0,
                rho_cp: f64::INFINITY,
                rho_cm: 0.0,
                k: *k,
            },
        }
    }
    /// Solid density ρ_s used for φ (kg/m³); 1 for the elastic test material.
    pub fn rho_s(&self) -> f64 {
        match self {
            Material::Sirono { par, .. } => par.rho_s,
            Material::Elastic { .. } => 1.0,
        }
    }
    /// Largest physically possible density (kg/m³): the matrix density ρ_s of the porous
    /// material, i.e. φ = ρ/ρ_s ≤ 1 (a porous aggregate is never denser than its solid);
    /// unbounded for the elastic test material, whose ρ_s = 1 is not a matrix density.
    pub fn rho_max(&self) -> f64 {
        match self {
            Material::Sirono { par, .. } => par.rho_s,
            Material::Elastic { .. } => f64::INFINITY,
        }
    }
    /// Evaluate the response at density ρ with committed history `h` (nothing is mutated).
    pub fn eval(&self, rho: f64, h: &History) -> PointResponse {
        match self {
            Material::Sirono { par, strengths } => {
                let st = strengths.at(rho / par.rho_s);
                let eos = sirono_pressure(par, rho, h, st.sigma, st.tensile);
                // μ = K/2 (miluphcuda Sirono branch, src/internal_forces.cu).
                let mu = 0.5 * eos.k;
                PointResponse {
                    p: eos.p,
                    mu,
                    c: ((eos.k + 4.0 / 3.0 * mu) / rho).sqrt(),
                    yield_y: st.yield_y,
                    eos,
                }
            }
            Material::Elastic {
                rho0,
                k,
                mu,
                yield_y,
            } => {
                let p = k * (rho / rho0 - 1.0);
                PointResponse {
                    p,
                    mu: *mu,
                    c: ((k + 4.0 / 3.0 * mu) / rho).sqrt(),
                    yield_y: *yield_y,
                    eos: EosResult {
                        p,
                        k: *k,
                        branch: Branch::Elastic,
                        hist: *h,
                    },
                }
            }
        }
    }
}

/// Outcome of the K0-versus-Σ consistency check (continuum.md §4.2).
#[derive(Debug, Clone, PartialEq)]
pub struct ConsistencyReport {
    /// Filling factor where a stress-free sample, compressed hydrostatically, first reaches Σ
    /// (None: never below φ₂).
    pub phi_first_yield: Option<f64>,
    /// Volumetric strain to first yield, ρ/ρ_init − 1 (None: never).
    pub strain_to_yield: Option<f64>,
    /// K0 (Pa) that would make the elastic line meet Σ within `tolerance` strain.
    pub k0_needed_pa: f64,
    /// Tolerance used (strain).
    pub tolerance: f64,
}

impl ConsistencyReport {
    /// True when the elastic line meets Σ within the tolerance.
    pub fn ok(&self) -> bool {
        self.strain_to_yield.is_some_and(|e| e <= self.tolerance)
    }
    /// A message naming the problem and the fix; `stops`: the check ends the run
    /// (`k0_check = "error"`) rather than warning and going on (`"warn"`).
    pub fn message(&self, par: &SironoParams, phi0: f64, stops: bool) -> String {
        let what = match (self.phi_first_yield, self.strain_to_yield) {
            (Some(p), Some(e)) => format!(
                "first yields at φ = {p:.4} after {:.1} % volumetric strain",
                100.0 * e
            ),
            _ => format!("never reaches Σ(φ) below φ₂ = {}", laws::PHI_2),
        };
        let k_mode = match par.k_mode {
            KMode::Frozen => "frozen",
            KMode::Continuous => "continuous",
        };
        let last = if stops {
            "or set k0_check = \"warn\" to run anyway"
        } else {
            "or set k0_check = \"off\" to skip this check (the run goes on)"
        };
        format!(
            "material: the elastic line from a stress-free φ = {phi0:.3} (k0_Pa = {}, gamma_k = {}, \
             k_mode = \"{k_mode}\") {what}, more than the {:.0} % allowed (docs/continuum.md §4.2, K0 versus Σ). \
             Fix: raise [material] k0_Pa to ≥ {:.3e} Pa{}, {last}",
            par.k0_pa,
            par.gamma_k,
            100.0 * self.tolerance,
            self.k0_needed_pa,
            if par.k_mode == KMode::Frozen {
                ", set k_mode = \"continuous\","
            } else {
                ""
            }
        )
    }
}

/// Check whether a stress-free sample at φ0 reaches Σ under hydrostatic compression within
/// `tolerance` volumetric strain (continuum.md §4.2).
pub fn check_k0_consistency(
    par: &SironoParams,
    strengths: &StrengthModel,
    phi0: f64,
    tolerance: f64,
) -> ConsistencyReport {
    let rho_i = phi0 * par.rho_s;
    let h = par.fresh(rho_i);
    let mut first = None;
    let n = 20000;
    let phi_max = laws::PHI_2.max(phi0 * 1.01);
    for i in 1..=n {
        let phi = phi0 + (phi_max - phi0) * i as f64 / n as f64;
        let rho = phi * par.rho_s;
        let st = strengths.at(phi);
        let r = sirono_pressure(par, rho, &h, st.sigma, st.tensile);
        if r.branch == Branch::Compaction {
            first = Some(phi);
            break;
        }
    }
    // K needed: K·ε ≥ Σ(φ0(1+ε)) with frozen K → K0 scales with K(φ0)/K0.
    let eps = tolerance;
    let sig = strengths.at(phi0 * (1.0 + eps)).sigma;
    let k_needed_at_phi0 = sig * (1.0 + eps) / eps;
    let scale = (phi0 / par.phi_ref).powf(par.gamma_k);
    ConsistencyReport {
        phi_first_yield: first,
        strain_to_yield: first.map(|p| p / phi0 - 1.0),
        k0_needed_pa: k_needed_at_phi0 / scale,
        tolerance,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A table whose shear column was measured over φ 0.30–0.45 and tensile over 0.20–0.50.
    fn measured_table() -> MaterialTable {
        let grid: Vec<f64> = (0..=40).map(|i| 0.15 + 0.01 * i as f64).collect();
        let mut t = MaterialTable::from_published_laws(&grid);
        for c in &mut t.provenance.columns {
            c.phi_measured = Some(match c.quantity {
                dustcal_calibration::table::Quantity::Shear => [0.30, 0.45],
                dustcal_calibration::table::Quantity::Tensile => [0.20, 0.50],
                dustcal_calibration::table::Quantity::Compressive => [0.15, 0.45],
            });
        }
        t
    }

    #[test]
    fn a_table_is_refused_outside_the_range_its_columns_were_measured_over() {
        let t = measured_table();
        // Inside the shear range: every model that reads a column passes.
        for m in ShearModel::ALL {
            assert!(table_coverage(&t, m, (0.35, 0.35)).is_ok(), "{m:?}");
        }
        // φ = 0.2: below the shear range, which B, C and D read; A reads no column.
        assert!(table_coverage(&t, ShearModel::A, (0.2, 0.2)).is_ok());
        let e = table_coverage(&t, ShearModel::B, (0.2, 0.2)).unwrap_err();
        assert!(
            e.contains("shear column") && e.contains("0.300–0.450"),
            "{e}"
        );
        // A die compaction from 0.35 to 0.48: within shear's slack? no (0.45 + 0.005).
        let e = table_coverage(&t, ShearModel::C, (0.35, 0.48)).unwrap_err();
        assert!(e.contains("0.350–0.480"), "{e}");
        // D reads every column: the compressive one ends at 0.45 too.
        assert!(table_coverage(&t, ShearModel::D, (0.31, 0.455)).is_ok());
        assert!(table_coverage(&t, ShearModel::D, (0.31, 0.46)).is_err());
        // A published law (no measured range) always passes.
        let p = MaterialTable::from_published_laws(&[0.2, 0.3, 0.4]);
        assert!(table_coverage(&p, ShearModel::D, (0.1, 0.9)).is_ok());
    }

    fn par(k_mode: KMode) -> SironoParams {
        SironoParams {
            rho_s: 2000.0,
            k0_pa: 4.5e3,
            phi_ref: 0.15,
            gamma_k: 4.0,
            k_floor_pa: 0.0,
            k_mode,
        }
    }
    fn published(model: ShearModel) -> StrengthModel {
        StrengthModel {
            source: StrengthSource::Published,
            model,
            sigma_cap_pa: 1e7,
        }
    }

    #[test]
    fn yield_mapping_reference_values() {
        // continuum.md §0 table at φ = 0.35: S_SPH = 5200, S_MD = 1344 Pa.
        let a = published(ShearModel::A).at(0.35);
        let b = published(ShearModel::B).at(0.35);
        let c = published(ShearModel::C).at(0.35);
        assert!((a.yield_y - 5200.0).abs() < 10.0, "{a:?}");
        assert!((b.yield_y - 1344.0).abs() < 2.0, "{b:?}");
        assert!((c.yield_y - 2328.0).abs() < 5.0, "{c:?}");
        assert_eq!(a.sigma, b.sigma);
        let d = published(ShearModel::D).at(0.35);
        assert!((d.tensile - 1965.0).abs() < 2.0);
    }

    #[test]
    fn t2_compaction_path_clamps_at_sigma_and_springs_back() {
        // Large K0 so that the elastic line meets Σ at once (continuum.md §5 T2).
        let mut p = par(KMode::Frozen);
        p.k0_pa = 4.5e6;
        let st = published(ShearModel::A);
        let mut h = p.fresh(300.0);
        let mut last = None;
        for i in 0..=1500 {
            let rho = 300.0 + 0.2 * i as f64;
            let s = st.at(rho / 2000.0);
            let r = sirono_pressure(&p, rho, &h, s.sigma, s.tensile);
            assert!(r.p <= s.sigma && r.p >= -s.tensile);
            assert!(r.hist.rho_cp >= h.rho_cp && r.hist.rho_cm <= h.rho_cm);
            h = r.hist;
            last = Some(r);
        }
        let r = last.unwrap();
        assert_eq!(r.branch, Branch::Compaction);
        assert!((r.p - 7206.0).abs() < 1.0, "p = {}", r.p);
        // Unload along the K(0.3) line of the K0 = 4.5 kPa material: φ_res = 0.2727.
        let p45 = par(KMode::Frozen);
        let k03 = p45.k_of_rho(600.0);
        assert!((k03 - 72e3).abs() < 1e3, "K(0.3) = {k03}");
        let rho0p = 600.0 / (1.0 + 7206.0 / k03);
        assert!((rho0p / 2000.0 - 0.2727).abs() < 2e-4);
        // The state machine reproduces it with the 4.5 kPa material yielding at 0.3.
        let h3 = History {
            rho0p: 600.0 / (1.0 + 7300.0 / k03),
            rho_cp: 599.0,
            rho_cm: 300.0,
            k: k03,
        };
        let s = st.at(0.3);
        let y = sirono_pressure(&p45, 600.0, &h3, s.sigma, s.tensile);
        assert_eq!(y.branch, Branch::Compaction);
        assert!((y.hist.rho0p / 2000.0 - 0.2727).abs() < 2e-4);
        // Elastic branch passes through the last plastic point, and p = 0 at φ_res.
        let at = sirono_pressure(&p45, 600.0, &y.hist, s.sigma, s.tensile);
        assert!((at.p - s.sigma).abs() < 1e-9 * s.sigma);
        let z = sirono_pressure(&p45, y.hist.rho0p, &y.hist, s.sigma, s.tensile);
        assert!(z.p.abs() < 1e-9 && z.branch == Branch::Elastic);
    }

    #[test]
    fn t2_tension_from_stress_free_phi_015() {
        let p = par(KMode::Frozen);
        let st = published(ShearModel::A);
        let mut h = p.fresh(300.0);
        let mut yielded = None;
        for i in 1..=8000 {
            let rho = 300.0 - 0.01 * i as f64;
            let s = st.at(rho / 2000.0);
            let r = sirono_pressure(&p, rho, &h, s.sigma, s.tensile);
            if r.branch == Branch::Tension && yielded.is_none() {
                yielded = Some((rho / 2000.0, r.p));
            }
            h = r.hist;
        }
        let (phi, pr) = yielded.expect("tensile yield");
        assert!((phi - 0.1185).abs() < 3e-4, "φ = {phi}");
        assert!((pr + 945.0).abs() < 5.0, "p = {pr}");
    }

    #[test]
    fn t2_back_inside_clamps_without_history_change() {
        let p = par(KMode::Frozen);
        let h = History {
            rho0p: 500.0,
            rho_cp: 700.0,
            rho_cm: 400.0,
            k: 1e6,
        };
        let s = published(ShearModel::A).at(0.3);
        let r = sirono_pressure(&p, 650.0, &h, s.sigma, s.tensile);
        assert_eq!(r.branch, Branch::Clamped);
        assert_eq!(r.p, s.sigma);
        assert_eq!(r.hist, h);
        let r = sirono_pressure(&p, 450.0, &h, s.sigma, s.tensile);
        assert_eq!(r.branch, Branch::Clamped);
        assert_eq!(r.p, -s.tensile);
    }

    #[test]
    fn k0_check_reports_the_sec_4_2_problem() {
        let st = published(ShearModel::A);
        let frozen = check_k0_consistency(&par(KMode::Frozen), &st, 0.15, 0.02);
        assert!(frozen.phi_first_yield.is_none() && !frozen.ok());
        let cont = check_k0_consistency(&par(KMode::Continuous), &st, 0.15, 0.02);
        let phi = cont.phi_first_yield.unwrap();
        assert!((phi - 0.165).abs() < 0.003, "φ_y = {phi}");
        assert!(!cont.ok());
        // A warning (the run goes on) does not tell the user to set what is already set.
        let warn = cont.message(&par(KMode::Continuous), 0.15, false);
        assert!(warn.contains("k0_Pa") && warn.contains("k_mode = \"continuous\""));
        assert!(warn.contains("k0_check = \"off\"") && !warn.contains("k0_check = \"warn\""));
        let stop = cont.message(&par(KMode::Continuous), 0.15, true);
        assert!(stop.contains("k0_check = \"warn\" to run anyway"));
        let mut big = par(KMode::Frozen);
        big.k0_pa = cont.k0_needed_pa * 1.05;
        assert!(check_k0_consistency(&big, &st, 0.15, 0.02).ok());
    }

    mod props {
        use super::*;
        use proptest::prelude::*;
        proptest! {
            #[test]
            fn t2_invariants_on_random_paths(steps in proptest::collection::vec(-3.0f64..3.0, 1..200)) {
                let p = par(KMode::Continuous);
                let st = published(ShearModel::B);
                let mut h = p.fresh(500.0);
                let mut rho = 500.0;
                for d in steps {
                    rho = (rho + d).clamp(250.0, 1100.0);
                    let s = st.at(rho / 2000.0);
                    let r = sirono_pressure(&p, rho, &h, s.sigma, s.tensile);
                    prop_assert!(r.p <= s.sigma + 1e-9 && r.p >= -s.tensile - 1e-9);
                    prop_assert!(r.hist.rho_cp >= h.rho_cp && r.hist.rho_cm <= h.rho_cm);
                    if r.branch == Branch::Compaction {
                        // The new elastic line passes through the plastic point.
                        let again = sirono_pressure(&p, rho, &r.hist, s.sigma, s.tensile);
                        prop_assert!((again.p - s.sigma).abs() <= 1e-9 * s.sigma.max(1.0));
                    }
                    h = r.hist;
                }
            }
        }
    }
}
