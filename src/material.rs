//! Grain material (paper Table 1) and every derived constant of the contact model.
//!
//! Internal unit system: **CGS** (cm, g, s, dyn, erg, Ba), as the original code
//! (model.md §1.1). Inputs are given in the units users read (µm, GPa, mJ m⁻², nm)
//! and converted here. Note that 1 mJ m⁻² = 1 erg cm⁻², 1 GPa = 1e10 Ba.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

use crate::error::InputError;

/// cm per µm.
pub const CM_PER_UM: f64 = 1e-4;
/// cm per nm.
pub const CM_PER_NM: f64 = 1e-7;
/// Ba per GPa.
pub const BA_PER_GPA: f64 = 1e10;
/// N per dyn.
pub const N_PER_DYN: f64 = 1e-5;
/// J per erg.
pub const J_PER_ERG: f64 = 1e-7;
/// Pa per Ba.
pub const PA_PER_BA: f64 = 0.1;

/// Which twisting stiffness to use (model.md §1.3, §10.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum TwistingStiffness {
    /// k_t = m_t (16/3)(G/2) a₀³ — the updated public code (default).
    #[default]
    Updated,
    /// k_t = m_t (16/3) G* a₀³ — the paper-era code.
    PaperEra,
}

/// Which wall rolling stiffness to use (model.md §1.3, §10.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum WallRollingStiffness {
    /// k_r,w = m_r 4F_c,w / R_w (updated code; Seizinger et al. 2012 wording). Default.
    #[default]
    Updated,
    /// k_r,w = m_r 4F_c,w / R (original code, twice as stiff).
    Original,
}

/// User-facing material parameters (units in the field names).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MaterialParams {
    /// Short identifier stored in sample files.
    pub name: String,
    /// Grain radius r [µm].
    pub radius_um: f64,
    /// Bulk density ρ [g cm⁻³].
    pub density_g_cm3: f64,
    /// Surface energy per surface γ [mJ m⁻²]; work of adhesion is 2γ.
    pub surface_energy_mj_m2: f64,
    /// Young's modulus E [GPa].
    pub young_modulus_gpa: f64,
    /// Poisson ratio ν [-].
    pub poisson_ratio: f64,
    /// Critical rolling displacement ξ_crit [nm].
    pub crit_rolling_displacement_nm: f64,
    /// Viscoelastic damping time T_vis [s] (Krijt et al. 2013 form; model.md §2).
    pub t_vis_s: f64,
    /// Constant normal damping coefficient [g s⁻¹] (model.md §1.2 field 7).
    pub constant_damping_g_s: f64,
    /// Rolling modifier m_r (Seizinger et al. 2012).
    pub rolling_modifier: f64,
    /// Sliding modifier m_s (Seizinger et al. 2012).
    pub sliding_modifier: f64,
    /// Twisting modifier m_t.
    pub twisting_modifier: f64,
    /// Normal modifier m_n (paper §4.2): multiplies JKR force and potential.
    pub normal_modifier: f64,
    /// Twisting stiffness variant.
    pub twisting_stiffness: TwistingStiffness,
    /// Wall rolling stiffness variant.
    pub wall_rolling_stiffness: WallRollingStiffness,
}

impl Default for MaterialParams {
    /// Silicate of the paper's Table 1 with m_r = 8, m_s = 2.5 (paper §2).
    fn default() -> Self {
        Self {
            name: "silicate".into(),
            radius_um: 0.6,
            density_g_cm3: 2.65,
            surface_energy_mj_m2: 20.0,
            young_modulus_gpa: 54.0,
            poisson_ratio: 0.17,
            crit_rolling_displacement_nm: 2.0,
            t_vis_s: 1.25e-11,
            constant_damping_g_s: 1e-6,
            rolling_modifier: 8.0,
            sliding_modifier: 2.5,
            twisting_modifier: 1.0,
            normal_modifier: 1.0,
            twisting_stiffness: TwistingStiffness::Updated,
            wall_rolling_stiffness: WallRollingStiffness::Updated,
        }
    }
}

/// JKR constants for one contact geometry (particle–particle or particle–wall).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JkrConstants {
    /// Reduced radius R [cm].
    pub reduced_radius: f64,
    /// Equilibrium contact radius a₀ = (9πγR²/E*)^{1/3} [cm] (Johnson et al. 1971).
    pub a0: f64,
    /// Equilibrium overlap δ₀ = a₀²/(3R) [cm].
    pub delta0: f64,
    /// Critical pull-off stretch δ_c = a₀²/(2·6^{1/3} R) [cm] (Wada et al. 2007 Eq. 10).
    pub delta_c: f64,
    /// Pull-off force F_c = 3πγR [dyn] (JKR).
    pub f_c: f64,
    /// Contact radius at the pull-off point a_c = 6^{-2/3} a₀ [cm].
    pub a_c: f64,
}

impl JkrConstants {
    fn new(gamma: f64, e_star: f64, reduced_radius: f64) -> Self {
        let a0 = (9.0 * PI * gamma * reduced_radius * reduced_radius / e_star).cbrt();
        Self {
            reduced_radius,
            a0,
            delta0: a0 * a0 / (3.0 * reduced_radius),
            delta_c: a0 * a0 / (2.0 * 6f64.cbrt() * reduced_radius),
            f_c: 3.0 * PI * gamma * reduced_radius,
            a_c: a0 * 6f64.powf(-2.0 / 3.0),
        }
    }

    /// Energy unit F_c δ_c [erg].
    pub fn energy_unit(&self) -> f64 {
        self.f_c * self.delta_c
    }
}

/// Every derived constant of model.md §1.3, in CGS.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Material {
    pub params: MaterialParams,
    /// Grain radius r [cm].
    pub radius: f64,
    /// Density [g cm⁻³].
    pub density: f64,
    /// Surface energy γ [erg cm⁻²].
    pub gamma: f64,
    /// Young's modulus E [Ba].
    pub young: f64,
    pub poisson: f64,
    /// E* = E/(2(1−ν²)) [Ba] (identical spheres).
    pub young_reduced: f64,
    /// G = E/(2(1+ν)) [Ba].
    pub shear_modulus: f64,
    /// G* = G/(2(2−ν)) [Ba].
    pub shear_modulus_reduced: f64,
    /// Bulk modulus K = EG/(3(3G−E)) [Ba].
    pub bulk_modulus: f64,
    /// Grain mass m = (4/3)πρr³ [g].
    pub mass: f64,
    /// Moment of inertia I = (2/5) m r² [g cm²].
    pub moment_of_inertia: f64,
    /// Particle–particle JKR constants (R = r/2).
    pub pair: JkrConstants,
    /// Particle–wall JKR constants (R_w = r; the wall is a sphere of infinite radius).
    pub wall: JkrConstants,
    /// Rolling stiffness k_r = m_r 4F_c/R [dyn cm⁻¹] (Dominik & Tielens 1997; Wada et al. 2007).
    pub k_roll: f64,
    /// Sliding stiffness k_s = m_s 8G* a₀ [dyn cm⁻¹] (Wada et al. 2007 Eq. 47).
    pub k_slide: f64,
    /// Twisting stiffness k_t [erg rad⁻²] (Wada et al. 2007 Eq. 51; variant per params).
    pub k_twist: f64,
    /// Wall rolling stiffness k_r,w [dyn cm⁻¹].
    pub k_roll_wall: f64,
    /// Wall sliding stiffness k_s,w = m_s 8 a₀,w G* [dyn cm⁻¹].
    pub k_slide_wall: f64,
    /// Wall twisting stiffness k_t,w = m_t (16/3) G* a₀,w³ [erg rad⁻²].
    pub k_twist_wall: f64,
    /// Critical rolling displacement ξ_r,crit [cm] (shared with walls).
    pub xi_roll_crit: f64,
    /// Critical sliding displacement ξ_s,crit = (2−ν)/(16π) a₀ [cm] (Wada et al. 2007).
    pub xi_slide_crit: f64,
    /// Critical wall sliding displacement (2−ν)/(16π) a₀,w [cm].
    pub xi_slide_crit_wall: f64,
    /// Critical twisting angle φ_crit = 1/(16π) [rad] (Dominik & Tielens 1997).
    pub phi_twist_crit: f64,
    /// Viscoelastic constant c_v = 2 T_vis E*/ν² [g cm⁻¹ s⁻¹] (model.md §1.3).
    pub visco_constant: f64,
    /// Constant damping coefficient [g s⁻¹].
    pub constant_damping: f64,
    /// Normal modifier m_n.
    pub normal_modifier: f64,
    /// Sliding period P_slide = 2π√(m/k_s) [s] (time-step reference).
    pub sliding_period: f64,
    /// Normal oscillation period T_n = 2π√(5m/(6E*a₀)) [s].
    pub normal_period: f64,
    /// Characteristic time t_c = √(m δ_c/F_c) [s].
    pub t_c: f64,
}

/// Plausible ranges of the user-facing inputs: a value outside is almost certainly given
/// in other units (e.g. a radius in cm, a modulus in Ba), so it is rejected with a hint.
const PLAUSIBLE: &[(&str, f64, f64, &str)] = &[
    (
        "radius_um",
        1e-3,
        1e3,
        "µm (0.6 for the paper's silicate; a value like 6e-5 is in cm)",
    ),
    (
        "density_g_cm3",
        0.05,
        30.0,
        "g/cm³ (2.65 for silicate; a value like 2650 is in kg/m³)",
    ),
    (
        "surface_energy_mj_m2",
        1e-3,
        1e4,
        "mJ/m² (20 for silicate; a value like 0.02 is in J/m²)",
    ),
    (
        "young_modulus_gpa",
        1e-6,
        1e4,
        "GPa (54 for silicate; a value like 5.4e11 is in Ba, 5.4e10 in Pa)",
    ),
    (
        "crit_rolling_displacement_nm",
        1e-3,
        1e3,
        "nm (2 for silicate; a value like 2e-7 is in cm)",
    ),
    ("t_vis_s", 0.0, 1e-6, "s (1.25e-11 for silicate)"),
];

fn check(field: &str, value: f64, ok: bool, fix: &str) -> Result<(), InputError> {
    if let Some((_, lo, hi, unit)) = PLAUSIBLE.iter().find(|(f, ..)| *f == field)
        && value.is_finite()
        && ok
        && !(value >= *lo && value <= *hi)
    {
        return Err(InputError::invalid(
            format!("material.{field}"),
            format!("{value} lies outside the plausible range [{lo}, {hi}]: give it in {unit}"),
        ));
    }
    if !value.is_finite() || !ok {
        return Err(InputError::invalid(
            format!("material.{field}"),
            format!("{value} is not allowed: {fix}"),
        ));
    }
    Ok(())
}

impl Material {
    /// Validates the parameters and derives every constant.
    pub fn new(params: MaterialParams) -> Result<Self, InputError> {
        let p = &params;
        check(
            "radius_um",
            p.radius_um,
            p.radius_um > 0.0,
            "give a positive radius in µm, e.g. 0.6",
        )?;
        check(
            "density_g_cm3",
            p.density_g_cm3,
            p.density_g_cm3 > 0.0,
            "give a positive density in g/cm³, e.g. 2.65",
        )?;
        check(
            "surface_energy_mj_m2",
            p.surface_energy_mj_m2,
            p.surface_energy_mj_m2 > 0.0,
            "give a positive surface energy in mJ/m², e.g. 20",
        )?;
        check(
            "young_modulus_gpa",
            p.young_modulus_gpa,
            p.young_modulus_gpa > 0.0,
            "give a positive Young's modulus in GPa, e.g. 54",
        )?;
        check(
            "poisson_ratio",
            p.poisson_ratio,
            p.poisson_ratio > -1.0 && p.poisson_ratio < 0.5,
            "the Poisson ratio must lie in (-1, 0.5), e.g. 0.17",
        )?;
        check(
            "crit_rolling_displacement_nm",
            p.crit_rolling_displacement_nm,
            p.crit_rolling_displacement_nm > 0.0,
            "give a positive length in nm, e.g. 2",
        )?;
        check(
            "t_vis_s",
            p.t_vis_s,
            p.t_vis_s >= 0.0,
            "give a non-negative time in s, e.g. 1.25e-11",
        )?;
        check(
            "constant_damping_g_s",
            p.constant_damping_g_s,
            p.constant_damping_g_s >= 0.0,
            "give a non-negative coefficient in g/s",
        )?;
        for (f, v) in [
            ("rolling_modifier", p.rolling_modifier),
            ("sliding_modifier", p.sliding_modifier),
            ("twisting_modifier", p.twisting_modifier),
            ("normal_modifier", p.normal_modifier),
        ] {
            check(
                f,
                v,
                v > 0.0,
                "modifiers must be positive (1 = the unmodified model)",
            )?;
        }
        if p.poisson_ratio == 0.0 && p.t_vis_s > 0.0 {
            return Err(InputError::invalid(
                "material.poisson_ratio",
                "ν = 0 makes the viscoelastic constant 2T_vis E*/ν² infinite: use ν ≠ 0 or t_vis_s = 0",
            ));
        }
        let radius = p.radius_um * CM_PER_UM;
        let density = p.density_g_cm3;
        let gamma = p.surface_energy_mj_m2; // mJ m⁻² == erg cm⁻²
        let young = p.young_modulus_gpa * BA_PER_GPA;
        let nu = p.poisson_ratio;
        let young_reduced = young / (2.0 * (1.0 - nu * nu));
        let shear_modulus = young / (2.0 * (1.0 + nu));
        let shear_modulus_reduced = shear_modulus / (2.0 * (2.0 - nu));
        let bulk_modulus = young * shear_modulus / (3.0 * (3.0 * shear_modulus - young));
        let mass = 4.0 / 3.0 * PI * density * radius.powi(3);
        let moment_of_inertia = 0.4 * mass * radius * radius;
        let pair = JkrConstants::new(gamma, young_reduced, 0.5 * radius);
        let wall = JkrConstants::new(gamma, young_reduced, radius);
        let k_roll = p.rolling_modifier * 4.0 * pair.f_c / pair.reduced_radius;
        let k_slide = p.sliding_modifier * 8.0 * shear_modulus_reduced * pair.a0;
        let k_twist = p.twisting_modifier * 16.0 / 3.0
            * match p.twisting_stiffness {
                TwistingStiffness::Updated => 0.5 * shear_modulus,
                TwistingStiffness::PaperEra => shear_modulus_reduced,
            }
            * pair.a0.powi(3);
        let k_roll_wall = p.rolling_modifier * 4.0 * wall.f_c
            / match p.wall_rolling_stiffness {
                WallRollingStiffness::Updated => wall.reduced_radius,
                WallRollingStiffness::Original => pair.reduced_radius,
            };
        let k_slide_wall = p.sliding_modifier * 8.0 * wall.a0 * shear_modulus_reduced;
        let k_twist_wall =
            p.twisting_modifier * 16.0 / 3.0 * shear_modulus_reduced * wall.a0.powi(3);
        let visco_constant = if nu == 0.0 {
            0.0
        } else {
            2.0 * p.t_vis_s * young_reduced / (nu * nu)
        };
        Ok(Self {
            radius,
            density,
            gamma,
            young,
            poisson: nu,
            young_reduced,
            shear_modulus,
            shear_modulus_reduced,
            bulk_modulus,
            mass,
            moment_of_inertia,
            pair,
            wall,
            k_roll,
            k_slide,
            k_twist,
            k_roll_wall,
            k_slide_wall,
            k_twist_wall,
            xi_roll_crit: p.crit_rolling_displacement_nm * CM_PER_NM,
            xi_slide_crit: (2.0 - nu) / (16.0 * PI) * pair.a0,
            xi_slide_crit_wall: (2.0 - nu) / (16.0 * PI) * wall.a0,
            phi_twist_crit: 1.0 / (16.0 * PI),
            visco_constant,
            constant_damping: p.constant_damping_g_s,
            normal_modifier: p.normal_modifier,
            sliding_period: 2.0 * PI * (mass / k_slide).sqrt(),
            normal_period: 2.0 * PI * (5.0 * mass / (6.0 * young_reduced * pair.a0)).sqrt(),
            t_c: (mass * pair.delta_c / pair.f_c).sqrt(),
            params,
        })
    }

    /// The silicate of the paper's Table 1.
    pub fn silicate() -> Self {
        Self::new(MaterialParams::default()).expect("default material is valid")
    }

    /// Equilibrium centre distance d_eq = 2r − δ₀ [cm].
    pub fn equilibrium_distance(&self) -> f64 {
        2.0 * self.radius - self.pair.delta0
    }

    /// Monomer volume V_p = (4/3)πr³ [cm³].
    pub fn grain_volume(&self) -> f64 {
        4.0 / 3.0 * PI * self.radius.powi(3)
    }

    /// The oscillation periods [s] of the contact springs that bound the time step, each
    /// the period of the spring acting on one grain against a fixed partner (the convention
    /// of P_slide):
    /// - pair sliding P_slide = 2π√(m/k_s) and normal T_n = 2π√(5m/(6E*a₀));
    /// - pair rolling 2π√(I/(k_r R²)) (U_r = ½k_r R²|n₁+n₂|², R = r/2) and twisting
    ///   2π√(I/k_t);
    /// - wall rolling 2π√(I/(k_r,w r²)) and twisting 2π√(I/k_t,w).
    ///
    /// The wall's sliding and normal springs are left out: with R_w = 2R their periods are
    /// always 2^(-1/3) of the pair's (a₀,w = 2^(2/3) a₀), a fixed factor inside the margin
    /// of the 0.05 P_slide limit, which was set with walls present (docs/model.md §5.2).
    /// Rolling and twisting are listed because their modifiers move them freely: at the
    /// paper's m_r = 8 rolling is about 20× slower than sliding, but a large enough m_r or
    /// m_t makes it the fastest mode. A spring of zero stiffness has an infinite period.
    pub fn spring_periods(&self) -> [(&'static str, f64); 6] {
        let period = |inertia: f64, stiffness: f64| {
            if stiffness > 0.0 {
                2.0 * PI * (inertia / stiffness).sqrt()
            } else {
                f64::INFINITY
            }
        };
        let i = self.moment_of_inertia;
        let r_pair = self.pair.reduced_radius;
        [
            ("P_slide (pair sliding)", self.sliding_period),
            ("T_n (pair normal)", self.normal_period),
            (
                "P_roll (pair rolling)",
                period(i, self.k_roll * r_pair * r_pair),
            ),
            ("P_twist (pair twisting)", period(i, self.k_twist)),
            (
                "P_roll,w (wall rolling)",
                period(i, self.k_roll_wall * self.radius * self.radius),
            ),
            ("P_twist,w (wall twisting)", period(i, self.k_twist_wall)),
        ]
    }

    /// The shortest of [`Self::spring_periods`]: its name and value [s].
    pub fn shortest_spring_period(&self) -> (&'static str, f64) {
        self.spring_periods()
            .into_iter()
            .fold(
                ("none", f64::INFINITY),
                |a, b| if b.1 < a.1 { b } else { a },
            )
    }

    /// Energy unit F_c δ_c of the pair contact [erg].
    pub fn energy_unit(&self) -> f64 {
        self.pair.energy_unit()
    }
}
