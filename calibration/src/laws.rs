//! Published strength laws of porous silica dust as functions of the filling
//! factor φ (dimensionless volume fraction), all returning pascals.
//!
//! Sources:
//! * [P]  Seizinger, Speith & Kley 2013, A&A — DEM fits (§4 tensile, §5 shear,
//!   §6 the SPH laws it compares against, its Eq. 8 for Σ_SPH).
//! * [G09] Güttler et al. 2009, ApJ 701, 130 — compressive strength Σ_SPH.
//! * [G10] Geretshauser et al. 2010, A&A 513, A58 — SPH model using Σ_SPH, T_SPH.
//! * [B04] Blum & Schräpler 2004, PRL 93, 115503 — T_SPH.
//!
//! Every law carries a [`ValidRange`]; the functions themselves never panic
//! and return finite values for every non-NaN φ (see each function for the
//! clamping at the ends). A NaN φ propagates to a NaN strength, so that an
//! upstream bug stays visible.

use serde::{Deserialize, Serialize};

/// Lower filling factor of the Güttler compressive-strength law (dimensionless) [G09].
pub const PHI_1: f64 = 0.12;
/// Upper filling factor (random close packing limit) of the Güttler law (dimensionless) [G09].
pub const PHI_2: f64 = 0.58;
/// Mean pressure p_m of the Güttler law, in pascals (13 kPa) [G09].
pub const P_M_PA: f64 = 13e3;
/// Power-law index Δ of the Güttler law (dimensionless) [G09].
pub const DELTA: f64 = 0.58;

/// Below this filling factor Σ_SPH is held constant at its value here
/// (dimensionless); the law tends to 0 at φ₁, and miluphcuda uses the same floor.
pub const SIGMA_PHI_FLOOR: f64 = 0.125;
/// Upper cap on Σ_SPH in pascals (10 MPa). The law diverges at φ₂; the cap is
/// reached at φ ≈ 0.5769 and applies for all larger φ, including φ ≥ φ₂.
pub const SIGMA_CAP_PA: f64 = 10e6;

/// Range of filling factors (dimensionless) where a law was fitted or is meant to apply.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ValidRange {
    /// Smallest valid filling factor (inclusive).
    pub phi_min: f64,
    /// Largest valid filling factor (exclusive for the DEM fits, which used φ < 0.5).
    pub phi_max: f64,
}

impl ValidRange {
    /// True when `phi` lies in `[phi_min, phi_max]`.
    pub fn contains(&self, phi: f64) -> bool {
        phi >= self.phi_min && phi <= self.phi_max
    }
}

/// Valid range of Σ_SPH: between φ₁ and φ₂ [G09] (evaluated with floor and cap outside).
pub const SIGMA_SPH_RANGE: ValidRange = ValidRange {
    phi_min: PHI_1,
    phi_max: PHI_2,
};
/// Valid range of T_SPH: the laboratory range of [B04], roughly 0.1 ≤ φ ≤ 0.6.
pub const TENSILE_SPH_RANGE: ValidRange = ValidRange {
    phi_min: 0.1,
    phi_max: 0.6,
};
/// Valid range of S_SPH = √(Σ_SPH T_SPH): the intersection of both ranges.
pub const SHEAR_SPH_RANGE: ValidRange = SIGMA_SPH_RANGE;
/// Valid range of the DEM fits of [P] §4–5: the samples spanned φ ≈ 0.1–0.6,
/// the fits used only φ < 0.5.
pub const MD_FIT_RANGE: ValidRange = ValidRange {
    phi_min: 0.1,
    phi_max: 0.5,
};

/// Compressive strength Σ_SPH(φ) in Pa.
///
/// Σ = p_m ((φ₂ − φ₁)/(φ₂ − φ) − 1)^(Δ ln 10) ([G09]; [P] Eq. 8), with
/// φ < [`SIGMA_PHI_FLOOR`] evaluated at the floor and the result capped at
/// [`SIGMA_CAP_PA`] (which also covers φ ≥ φ₂). Valid range: [`SIGMA_SPH_RANGE`].
pub fn sigma_sph_pa(phi: f64) -> f64 {
    if phi.is_nan() {
        return f64::NAN;
    }
    if phi >= PHI_2 {
        return SIGMA_CAP_PA;
    }
    let phi = phi.max(SIGMA_PHI_FLOOR);
    guttler_pa(phi, P_M_PA, DELTA, PHI_1, PHI_2).min(SIGMA_CAP_PA)
}

/// The raw Güttler law p_m ((φ₂ − φ₁)/(φ₂ − φ) − 1)^(Δ ln 10) in the units of
/// `p_m` ([G09]), with no floor or cap; defined for φ₁ < φ < φ₂ (NaN outside
/// may result). Shared by [`sigma_sph_pa`] and the fitting models.
pub fn guttler_pa(phi: f64, p_m: f64, delta: f64, phi_1: f64, phi_2: f64) -> f64 {
    // [G09] Eq. for the dynamic compressive strength; [P] Eq. 8.
    p_m * ((phi_2 - phi_1) / (phi_2 - phi) - 1.0).powf(delta * std::f64::consts::LN_10)
}

/// Tensile strength T_SPH(φ) = 10^(2.8 + 1.48 φ) Pa ([B04] as used by [G10]; [P] Eq. 9).
/// Valid range: [`TENSILE_SPH_RANGE`]; evaluated unclamped (finite for finite φ).
pub fn tensile_sph_pa(phi: f64) -> f64 {
    // [B04]; [P] Eq. 9.
    10f64.powf(2.8 + 1.48 * phi)
}

/// Shear strength S_SPH(φ) = √(Σ_SPH T_SPH) in Pa ([G10] following Sirono 2004; [P] §6).
/// Inherits the floor and cap of [`sigma_sph_pa`]. Valid range: [`SHEAR_SPH_RANGE`].
pub fn shear_sph_pa(phi: f64) -> f64 {
    // [P] §6: geometric mean of compressive and tensile strength.
    (sigma_sph_pa(phi) * tensile_sph_pa(phi)).sqrt()
}

/// DEM shear strength S(φ) = 21.7 φ^2.65 kPa, returned in Pa ([P] Eq. for S, §5).
/// Valid range: [`MD_FIT_RANGE`]; φ ≤ 0 gives 0.
pub fn shear_md_pa(phi: f64) -> f64 {
    // [P] §5, S(φ) = 21.7 φ^2.65 kPa.
    power_law_pa(phi, 21.7e3, 2.65)
}

/// DEM tensile strength of static-compaction samples T_SC = 13.4 φ^1.62 kPa, in Pa
/// ([P] §4). Valid range: [`MD_FIT_RANGE`].
pub fn tensile_md_sc_pa(phi: f64) -> f64 {
    // [P] §4, T_SC(φ) = 13.4 φ^1.62 kPa.
    power_law_pa(phi, 13.4e3, 1.62)
}

/// DEM tensile strength of BAM samples T_BAM = 11.2 φ^1.88 kPa, in Pa ([P] §4).
/// Valid range: [`MD_FIT_RANGE`].
pub fn tensile_md_bam_pa(phi: f64) -> f64 {
    // [P] §4, T_BAM(φ) = 11.2 φ^1.88 kPa.
    power_law_pa(phi, 11.2e3, 1.88)
}

/// DEM tensile strength of SC and BAM combined T = 12.6 φ^1.77 kPa, in Pa ([P] §4).
/// Valid range: [`MD_FIT_RANGE`].
pub fn tensile_md_all_pa(phi: f64) -> f64 {
    // [P] §4, T(φ) = 12.6 φ^1.77 kPa.
    power_law_pa(phi, 12.6e3, 1.77)
}

/// a φ^b with φ ≤ 0 mapped to 0 (a power law with b > 0 vanishes there).
fn power_law_pa(phi: f64, a_pa: f64, b: f64) -> f64 {
    if phi <= 0.0 { 0.0 } else { a_pa * phi.powf(b) }
}

/// The published laws by name, for table building and command-line selection.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PublishedLaw {
    /// [`sigma_sph_pa`]
    SigmaSph,
    /// [`tensile_sph_pa`]
    TensileSph,
    /// [`shear_sph_pa`]
    ShearSph,
    /// [`shear_md_pa`]
    ShearMd,
    /// [`tensile_md_sc_pa`]
    TensileMdSc,
    /// [`tensile_md_bam_pa`]
    TensileMdBam,
    /// [`tensile_md_all_pa`]
    TensileMdAll,
}

impl PublishedLaw {
    /// All laws, in declaration order.
    pub const ALL: [PublishedLaw; 7] = [
        Self::SigmaSph,
        Self::TensileSph,
        Self::ShearSph,
        Self::ShearMd,
        Self::TensileMdSc,
        Self::TensileMdBam,
        Self::TensileMdAll,
    ];

    /// Strength in Pa at filling factor `phi`.
    pub fn eval_pa(self, phi: f64) -> f64 {
        match self {
            Self::SigmaSph => sigma_sph_pa(phi),
            Self::TensileSph => tensile_sph_pa(phi),
            Self::ShearSph => shear_sph_pa(phi),
            Self::ShearMd => shear_md_pa(phi),
            Self::TensileMdSc => tensile_md_sc_pa(phi),
            Self::TensileMdBam => tensile_md_bam_pa(phi),
            Self::TensileMdAll => tensile_md_all_pa(phi),
        }
    }

    /// Filling-factor range where the law applies.
    pub fn valid_range(self) -> ValidRange {
        match self {
            Self::SigmaSph => SIGMA_SPH_RANGE,
            Self::TensileSph => TENSILE_SPH_RANGE,
            Self::ShearSph => SHEAR_SPH_RANGE,
            Self::ShearMd | Self::TensileMdSc | Self::TensileMdBam | Self::TensileMdAll => {
                MD_FIT_RANGE
            }
        }
    }

    /// Short name used in provenance records and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::SigmaSph => "sigma_sph",
            Self::TensileSph => "tensile_sph",
            Self::ShearSph => "shear_sph",
            Self::ShearMd => "shear_md",
            Self::TensileMdSc => "tensile_md_sc",
            Self::TensileMdBam => "tensile_md_bam",
            Self::TensileMdAll => "tensile_md_all",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reference table from the brief (values rounded as printed):
    /// φ, Σ_SPH, T_SPH, T_MD_all, S_SPH, S_MD.
    const TABLE: [(&str, [&str; 5]); 10] = [
        ("0.125", ["31.5", "966", "318", "174", "88"]),
        ("0.15", ["371", "1052", "439", "625", "142"]),
        ("0.20", ["1623", "1247", "730", "1423", "305"]),
        ("0.30", ["7206", "1754", "1496", "3555", "893"]),
        ("0.35", ["13000", "2080", "1965", "5200", "1344"]),
        ("0.40", ["23453", "2466", "2489", "7605", "1914"]),
        ("0.45", ["45107", "2924", "3066", "11485", "2615"]),
        ("0.50", ["1.04e5", "3467", "3694", "19004", "3457"]),
        ("0.55", ["4.55e5", "4112", "4373", "43264", "4451"]),
        ("0.57", ["2.10e6", "4402", "4659", "96096", "4893"]),
    ];

    /// Half a unit in the last printed digit of a decimal literal such as
    /// "31.5" (0.05), "966" (0.5) or "1.04e5" (500).
    fn half_ulp(s: &str) -> f64 {
        let (mantissa, exp) = match s.split_once('e') {
            Some((m, e)) => (m, e.parse::<i32>().unwrap()),
            None => (s, 0),
        };
        let decimals = mantissa.split_once('.').map_or(0, |(_, f)| f.len()) as i32;
        0.5 * 10f64.powi(exp - decimals)
    }

    #[test]
    fn reproduces_reference_table_to_printed_digits() {
        let laws: [fn(f64) -> f64; 5] = [
            sigma_sph_pa,
            tensile_sph_pa,
            tensile_md_all_pa,
            shear_sph_pa,
            shear_md_pa,
        ];
        for (phi_s, row) in TABLE {
            let phi: f64 = phi_s.parse().unwrap();
            for (law, want_s) in laws.iter().zip(row) {
                let want: f64 = want_s.parse().unwrap();
                let got = law(phi);
                // One unit in the last printed digit: the table was rounded
                // (e.g. T_SPH(0.55) = 4111.497 is printed 4112).
                let tol = 2.0 * half_ulp(want_s);
                assert!(
                    (got - want).abs() <= tol,
                    "φ={phi}: got {got}, table {want_s} (tol {tol})"
                );
            }
        }
    }

    #[test]
    fn sigma_is_p_m_at_midpoint() {
        // (φ₂−φ₁)/(φ₂−φ) − 1 = 1 at φ = (φ₁+φ₂)/2, so Σ = p_m exactly.
        let mid = 0.5 * (PHI_1 + PHI_2);
        assert!((sigma_sph_pa(mid) - P_M_PA).abs() < 1e-9 * P_M_PA);
    }

    #[test]
    fn sigma_floor_and_cap_never_nan() {
        let floor = sigma_sph_pa(SIGMA_PHI_FLOOR);
        for phi in [-1.0, 0.0, 0.05, PHI_1, 0.1249, f64::NEG_INFINITY] {
            assert_eq!(sigma_sph_pa(phi), floor, "φ={phi}");
        }
        for phi in [0.577, 0.5799, PHI_2, 0.6, 1.0, 5.0, f64::INFINITY] {
            assert_eq!(sigma_sph_pa(phi), SIGMA_CAP_PA, "φ={phi}");
            assert!(phi.is_infinite() || shear_sph_pa(phi).is_finite());
        }
        // Monotone non-decreasing on a fine grid, and finite everywhere.
        let mut prev = 0.0;
        for i in 0..=2000 {
            let phi = -0.5 + 2.0 * i as f64 / 2000.0;
            let s = sigma_sph_pa(phi);
            assert!(s.is_finite() && s >= prev, "φ={phi}: {s} after {prev}");
            prev = s;
        }
    }

    #[test]
    fn power_laws_scale_with_exponent() {
        // a φ^b: doubling φ multiplies by 2^b.
        let r = shear_md_pa(0.4) / shear_md_pa(0.2);
        assert!((r - 2f64.powf(2.65)).abs() < 1e-12);
        assert_eq!(tensile_md_sc_pa(1.0), 13.4e3);
        assert_eq!(tensile_md_bam_pa(1.0), 11.2e3);
        assert_eq!(tensile_md_all_pa(0.0), 0.0);
    }

    #[test]
    fn published_law_enum_dispatches() {
        for law in PublishedLaw::ALL {
            let r = law.valid_range();
            let mid = 0.5 * (r.phi_min + r.phi_max);
            assert!(r.contains(mid));
            assert!(law.eval_pa(mid) > 0.0, "{}", law.name());
        }
        assert_eq!(PublishedLaw::ShearMd.eval_pa(0.3), shear_md_pa(0.3));
    }
}
