//! Scene files (TOML, `deny_unknown_fields`) and their validation. Errors name the key and
//! the fix.

use crate::constitutive::ReturnForm;
use crate::error::SphError;
use crate::kernel::KernelKind;
use crate::material::{
    KMode, Material, ShearModel, SironoParams, StrengthModel, StrengthSource, check_k0_consistency,
};
use crate::output::SnapshotFormat;
use crate::sim::{Effects, Numerics};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Scene kinds (continuum.md §3.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SceneKind {
    /// S1: die compaction by a piston (uniaxial strain).
    DieCompaction,
    /// S2a: unconfined compression between frictionless platens.
    UnconfinedCompression,
    /// S2b: Brazilian disk loaded diametrally by flat platens.
    BrazilianDisk,
    /// S3: aggregate hitting a rigid wall.
    WallImpact,
    /// T10: constant-volume simple shear between driven no-slip plates (periodic laterally),
    /// the SPH analogue of the MD shear test that defines S_MD.
    SimpleShear,
}

/// What to do when the K0-versus-Σ check fails (continuum.md §4.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum CheckMode {
    /// Stop with an error.
    Error,
    /// Print a warning and record it in the summary.
    #[default]
    Warn,
    /// Skip the check.
    Off,
}

/// `[material]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MaterialSpec {
    /// Matrix density ρ_s (kg/m³).
    pub rho_s_kg_m3: f64,
    /// K0 (Pa) at φ_ref.
    #[serde(rename = "k0_Pa")]
    pub k0_pa: f64,
    /// Reference filling factor of K0.
    pub phi_ref: f64,
    /// Exponent γ_K.
    pub gamma_k: f64,
    /// Floor on K (Pa).
    #[serde(rename = "k_floor_Pa")]
    pub k_floor_pa: f64,
    /// Frozen or continuous K.
    pub k_mode: KMode,
    /// Cap on Σ (Pa).
    #[serde(rename = "sigma_cap_Pa")]
    pub sigma_cap_pa: f64,
    /// Material table (CSV or JSON from the calibration stage); published laws if absent.
    pub table: Option<PathBuf>,
    /// Use the table even where the scene's φ lies outside the φ range its columns were
    /// measured over (the table is then clamped at its ends); refused by default.
    pub allow_extrapolation: bool,
    /// K0-versus-Σ check.
    pub k0_check: CheckMode,
    /// Strain within which the elastic line must meet Σ.
    pub k0_check_strain: f64,
}

impl Default for MaterialSpec {
    fn default() -> Self {
        Self {
            rho_s_kg_m3: 2000.0,
            k0_pa: 4.5e3,
            phi_ref: 0.15,
            gamma_k: 4.0,
            k_floor_pa: 2000.0,
            k_mode: KMode::Continuous,
            sigma_cap_pa: 1e7,
            table: None,
            allow_extrapolation: false,
            k0_check: CheckMode::Warn,
            k0_check_strain: 0.02,
        }
    }
}

/// `[numerics]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NumericsSpec {
    /// Kernel.
    pub kernel: KernelKind,
    /// Particle spacing (m).
    pub dx_m: f64,
    /// h/Δx.
    pub h_over_dx: f64,
    /// Courant factor.
    pub cfl: f64,
    /// AV α.
    pub av_alpha: f64,
    /// AV β.
    pub av_beta: f64,
    /// Von Mises return form.
    pub return_form: ReturnForm,
    /// Kernel correction matrix for ∇v.
    pub correction: bool,
    /// Artificial stress ε (0 = off).
    pub artificial_stress: f64,
    /// Artificial stress exponent n.
    pub artificial_stress_n: i32,
    /// XSPH ε (0 = off).
    pub xsph: f64,
    /// Variable smoothing length.
    pub variable_h: bool,
    /// Lattice jitter as a fraction of Δx.
    pub jitter: f64,
    /// Seed of the jitter.
    pub seed: u64,
}

impl Default for NumericsSpec {
    fn default() -> Self {
        Self {
            kernel: KernelKind::CubicSpline,
            dx_m: 1e-4,
            h_over_dx: 1.3,
            cfl: 0.3,
            av_alpha: 1.0,
            av_beta: 2.0,
            return_form: ReturnForm::Sqrt,
            correction: false,
            artificial_stress: 0.0,
            artificial_stress_n: 4,
            xsph: 0.0,
            variable_h: false,
            jitter: 0.0,
            seed: 1,
        }
    }
}

/// `[output]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputSpec {
    /// Series row every this many steps.
    pub series_every: u64,
    /// Particle snapshot every this many steps (0 = none); with snapshots on, the initial
    /// state (step 0) and the final state are written too.
    pub snapshot_every: u64,
    /// Snapshot format: `"vtu"` (binary VTK XML with a `.pvd` collection; the default) or
    /// `"vtk"` (VTK legacy ASCII).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub snapshot_format: Option<String>,
    /// Older name: `vtk_every = N` (N > 0) is `snapshot_every = N` with
    /// `snapshot_format = "vtk"`, the files it always wrote; 0 leaves snapshots to
    /// `snapshot_every`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vtk_every: Option<u64>,
    /// Write `final_state.csv`: every free particle at the end of the run.
    pub final_state: bool,
}

impl Default for OutputSpec {
    fn default() -> Self {
        Self {
            series_every: 20,
            snapshot_every: 0,
            snapshot_format: None,
            vtk_every: None,
            final_state: false,
        }
    }
}

impl OutputSpec {
    /// Snapshot period in steps (0 = none) and format, `vtk_every` resolved.
    pub fn snapshots(&self) -> (u64, SnapshotFormat) {
        match self.vtk_every {
            Some(n) if n > 0 => (n, SnapshotFormat::Vtk),
            _ => (
                self.snapshot_every,
                self.snapshot_format
                    .as_deref()
                    .and_then(SnapshotFormat::parse)
                    .unwrap_or(SnapshotFormat::Vtu),
            ),
        }
    }
}

/// `[die]`: S1.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DieSpec {
    /// Periodic cross-section width (m).
    pub width_m: f64,
    /// Column height (m).
    pub height_m: f64,
    /// Initial filling factor.
    pub phi0: f64,
    /// Piston speed (m/s).
    pub piston_speed_m_s: f64,
    /// Mean φ at which loading stops.
    pub phi_target: f64,
    /// Unload after loading.
    pub unload: bool,
    /// φ at which piston and lateral stresses are reported.
    pub report_phi: Vec<f64>,
}

impl Default for DieSpec {
    fn default() -> Self {
        Self {
            width_m: 1e-3,
            height_m: 4e-3,
            phi0: 0.15,
            piston_speed_m_s: 0.05,
            phi_target: 0.4,
            unload: true,
            report_phi: vec![0.2, 0.3, 0.4],
        }
    }
}

/// `[unconfined]`: S2a.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UnconfinedSpec {
    /// Diameter (3D cylinder) or width (2D block) (m).
    pub width_m: f64,
    /// Height (m).
    pub height_m: f64,
    /// Filling factor.
    pub phi: f64,
    /// Closing speed of the top platen (m/s).
    pub platen_speed_m_s: f64,
    /// Axial engineering strain at which the run stops.
    pub strain_end: f64,
    /// Plateau is averaged for strains above this.
    pub plateau_from_strain: f64,
}

impl Default for UnconfinedSpec {
    fn default() -> Self {
        Self {
            width_m: 2e-3,
            height_m: 2e-3,
            phi: 0.35,
            platen_speed_m_s: 0.01,
            strain_end: 0.06,
            plateau_from_strain: 0.04,
        }
    }
}

/// `[brazilian]`: S2b (2D plane strain).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BrazilianSpec {
    /// Disk diameter (m).
    pub diameter_m: f64,
    /// Filling factor.
    pub phi: f64,
    /// Closing speed of the top platen (m/s).
    pub platen_speed_m_s: f64,
    /// Platen displacement at which the run stops (fraction of D).
    pub displacement_end: f64,
}

impl Default for BrazilianSpec {
    fn default() -> Self {
        Self {
            diameter_m: 4e-3,
            phi: 0.35,
            platen_speed_m_s: 0.02,
            displacement_end: 0.03,
        }
    }
}

/// One impact case.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImpactCase {
    /// Filling factor.
    pub phi: f64,
    /// Impact speed (m/s).
    pub speed_m_s: f64,
}

/// `[impact]`: S3.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImpactSpec {
    /// Sphere (3D) or disk (2D) diameter (m).
    pub diameter_m: f64,
    /// Cases run one after the other.
    pub cases: Vec<ImpactCase>,
    /// Stop after this many estimated contact times after first contact.
    pub contact_times: f64,
}

impl Default for ImpactSpec {
    fn default() -> Self {
        Self {
            diameter_m: 2e-3,
            cases: vec![
                ImpactCase {
                    phi: 0.35,
                    speed_m_s: 1.0,
                },
                ImpactCase {
                    phi: 0.15,
                    speed_m_s: 1.0,
                },
            ],
            contact_times: 5.0,
        }
    }
}

/// `[shear]`: T10 simple-shear box.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShearSpec {
    /// Periodic width along the shear direction x (and along z in 3D) (m).
    pub width_m: f64,
    /// Gap between the plates (m).
    pub height_m: f64,
    /// Filling factor.
    pub phi: f64,
    /// Speed of each plate (m/s): the top moves at +v, the bottom at −v along x, so the
    /// nominal shear rate is γ̇ = 2v/H.
    pub plate_speed_m_s: f64,
    /// Engineering shear strain γ = γ̇ t at which the run stops.
    pub strain_end: f64,
    /// The plateau is averaged over γ ≥ this.
    pub plateau_from_strain: f64,
}

impl Default for ShearSpec {
    fn default() -> Self {
        Self {
            width_m: 1e-3,
            height_m: 2e-3,
            phi: 0.35,
            plate_speed_m_s: 0.01,
            strain_end: 0.1,
            plateau_from_strain: 0.06,
        }
    }
}

/// A scene file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// File format version (1).
    pub format_version: u32,
    /// Scene kind.
    pub kind: SceneKind,
    /// Free-form name.
    #[serde(default)]
    pub name: String,
    /// Dimension: 2 (plane strain) or 3.
    pub dim: usize,
    /// Shear model A, B, C or D.
    #[serde(default = "default_model")]
    pub shear_model: String,
    /// Material.
    #[serde(default)]
    pub material: MaterialSpec,
    /// Numerics.
    #[serde(default)]
    pub numerics: NumericsSpec,
    /// Output.
    #[serde(default)]
    pub output: OutputSpec,
    /// S1 parameters.
    pub die: Option<DieSpec>,
    /// S2a parameters.
    pub unconfined: Option<UnconfinedSpec>,
    /// S2b parameters.
    pub brazilian: Option<BrazilianSpec>,
    /// S3 parameters.
    pub impact: Option<ImpactSpec>,
    /// T10 parameters.
    pub shear: Option<ShearSpec>,
    /// Where the file was read from (not a key).
    #[serde(skip)]
    pub path: String,
    /// Most steps of each simulation of the run (not a key: tests and fuzzing cap a run
    /// with it); `None`: the runners' own limit of 5·10⁶ steps.
    #[serde(skip)]
    pub max_steps: Option<u64>,
}

/// Most free particles a scene may build. With its neighbour lists and stage buffers an
/// SPH particle takes about 2.5 kB in 3D (≈ 60 neighbours of 4 B, three 330-byte
/// derivative records, the state and the pair-loop frame), so 2·10⁷ particles need ≈ 50 GB.
pub const MAX_PARTICLES: f64 = 2.0e7;

/// Largest bulk modulus a scene's material may reach at φ = 1 (Pa): above diamond's
/// 443 GPa, the stiffest solid.
pub const MAX_BULK_MODULUS_PA: f64 = 1.0e12;

fn default_model() -> String {
    "A".into()
}

impl Scene {
    /// Read and validate a scene file.
    pub fn read(path: &Path) -> Result<Self, SphError> {
        let text = std::fs::read_to_string(path).map_err(|source| SphError::Io {
            path: path.to_path_buf(),
            cause: source,
        })?;
        let mut s = Self::parse(&text, &path.display().to_string())?;
        // Relative table paths are relative to the scene file.
        if let (Some(t), Some(dir)) = (s.material.table.clone(), path.parent())
            && t.is_relative()
        {
            s.material.table = Some(dir.join(t));
        }
        Ok(s)
    }

    /// Parse and validate TOML text.
    pub fn parse(text: &str, path: &str) -> Result<Self, SphError> {
        let mut s: Scene = toml::from_str(text).map_err(|e| SphError::Parse {
            path: path.into(),
            msg: e.to_string(),
        })?;
        s.path = path.into();
        s.validate()?;
        Ok(s)
    }

    fn err(&self, key: &str, msg: impl Into<String>) -> SphError {
        SphError::Scene {
            path: self.path.clone(),
            key: key.into(),
            msg: msg.into(),
        }
    }

    /// The shear model.
    pub fn model(&self) -> ShearModel {
        ShearModel::parse(&self.shear_model).unwrap_or(ShearModel::A)
    }

    /// Check every key; messages name the key and the fix.
    pub fn validate(&self) -> Result<(), SphError> {
        if self.format_version != 1 {
            return Err(self.err(
                "format_version",
                "only version 1 is known; set format_version = 1",
            ));
        }
        if self.dim != 2 && self.dim != 3 {
            return Err(self.err(
                "dim",
                format!("{} is not supported; use 2 (plane strain) or 3", self.dim),
            ));
        }
        if ShearModel::parse(&self.shear_model).is_none() {
            return Err(self.err(
                "shear_model",
                format!(
                    "\"{}\" is unknown; use \"A\", \"B\", \"C\" or \"D\"",
                    self.shear_model
                ),
            ));
        }
        let m = &self.material;
        // Solid matrices lie between ice (917 kg/m³) and osmium (22 590 kg/m³); a much
        // lighter one gives a sound speed √(K/ρ) that collapses the step.
        if !(m.rho_s_kg_m3 >= 100.0 && m.rho_s_kg_m3 <= 3.0e4) {
            return Err(self.err(
                "material.rho_s_kg_m3",
                format!(
                    "{} kg/m³ is not the density of a solid matrix in [100, 30000]; use 2000 (silicate) or 917 (ice)",
                    m.rho_s_kg_m3
                ),
            ));
        }
        pos(self, "material.k0_Pa", m.k0_pa)?;
        pos(self, "material.phi_ref", m.phi_ref)?;
        pos(self, "material.sigma_cap_Pa", m.sigma_cap_pa)?;
        if !(m.k_floor_pa >= 0.0 && m.k_floor_pa.is_finite()) {
            return Err(self.err(
                "material.k_floor_Pa",
                format!(
                    "{} must be a finite number ≥ 0 (Pa); use 2000",
                    m.k_floor_pa
                ),
            ));
        }
        if m.phi_ref > 1.0 {
            return Err(self.err(
                "material.phi_ref",
                format!(
                    "{} is not a filling factor in (0, 1]; use 0.15 (where k0_Pa is measured)",
                    m.phi_ref
                ),
            ));
        }
        // K(φ) = K0 (φ/φ_ref)^γ_K grows with φ (Geretshauser et al. 2010): γ_K < 0 would
        // soften the aggregate as it compacts.
        if !(m.gamma_k >= 0.0 && m.gamma_k.is_finite()) {
            return Err(self.err(
                "material.gamma_k",
                format!("{} must be a finite exponent ≥ 0; use 4", m.gamma_k),
            ));
        }
        // The stiffest the aggregate gets is K at φ = 1 (floored); no porous aggregate is
        // stiffer than its matrix, and none is stiffer than diamond (K = 443 GPa).
        let k_max = (m.k0_pa * (1.0 / m.phi_ref).powf(m.gamma_k)).max(m.k_floor_pa);
        if k_max.is_nan() || k_max > MAX_BULK_MODULUS_PA {
            return Err(self.err(
                "material.k0_Pa",
                format!(
                    "the bulk modulus at φ = 1, max(K0 (1/φ_ref)^γ_K, k_floor_Pa) = {k_max:.3e} Pa, is above {MAX_BULK_MODULUS_PA:e} Pa (stiffer than diamond): lower material.k0_Pa, material.gamma_k or material.k_floor_Pa (4500 Pa, 4 and 2000 Pa are Geretshauser's)"
                ),
            ));
        }
        if !(m.k0_check_strain > 0.0 && m.k0_check_strain < 1.0) {
            return Err(self.err(
                "material.k0_check_strain",
                format!(
                    "{} is not a volumetric strain in (0, 1); use 0.02",
                    m.k0_check_strain
                ),
            ));
        }
        let n = &self.numerics;
        pos(self, "numerics.dx_m", n.dx_m)?;
        if !(1.0..=2.5).contains(&n.h_over_dx) {
            return Err(self.err(
                "numerics.h_over_dx",
                format!("{} is outside [1, 2.5]; use 1.2–1.6", n.h_over_dx),
            ));
        }
        // Below 1e-3 the step only multiplies the steps (and falls below the 1e-14 s floor).
        if !(n.cfl >= 1e-3 && n.cfl <= 0.5) {
            return Err(self.err(
                "numerics.cfl",
                format!("{} is outside [0.001, 0.5]; use 0.3", n.cfl),
            ));
        }
        for (key, v) in [
            ("numerics.av_alpha", n.av_alpha),
            ("numerics.av_beta", n.av_beta),
        ] {
            if !(0.0..=10.0).contains(&v) {
                return Err(self.err(
                    key,
                    format!("{v}: AV coefficients must lie in [0, 10] (use α = 1, β = 2)"),
                ));
            }
        }
        if !(0.0..=1.0).contains(&n.artificial_stress) {
            return Err(self.err(
                "numerics.artificial_stress",
                "ε must lie in [0, 1]; 0.3 is standard",
            ));
        }
        // Gray, Monaghan & Swift 2001 use n = 4; n ≤ 0 makes f^n = (W/W(Δp))^n grow
        // towards the edge of the support, and a large n overflows f^n where r < Δp.
        if !(1..=16).contains(&n.artificial_stress_n) {
            return Err(self.err(
                "numerics.artificial_stress_n",
                format!("{} is outside [1, 16]; use 4", n.artificial_stress_n),
            ));
        }
        if !(0.0..=1.0).contains(&n.xsph) {
            return Err(self.err("numerics.xsph", "ε must lie in [0, 1]; 0.5 is standard"));
        }
        if !(0.0..0.3).contains(&n.jitter) {
            return Err(self.err("numerics.jitter", "must lie in [0, 0.3) of Δx; use 0.01"));
        }
        if self.output.series_every == 0 {
            return Err(self.err("output.series_every", "must be ≥ 1"));
        }
        let o = &self.output;
        if let Some(f) = &o.snapshot_format
            && SnapshotFormat::parse(f).is_none()
        {
            return Err(self.err(
                "output.snapshot_format",
                format!(
                    "\"{f}\" is unknown; use \"vtu\" (binary VTK XML with a .pvd collection, ParaView and meshio) or \"vtk\" (VTK legacy ASCII)"
                ),
            ));
        }
        if o.vtk_every.is_some_and(|n| n > 0)
            && (o.snapshot_every > 0 || o.snapshot_format.is_some())
        {
            return Err(self.err(
                "output.vtk_every",
                "is the older name of snapshot_every with snapshot_format = \"vtk\"; give either vtk_every or snapshot_every (and snapshot_format), not both",
            ));
        }
        let sections = [
            ("die", self.die.is_some(), SceneKind::DieCompaction),
            (
                "unconfined",
                self.unconfined.is_some(),
                SceneKind::UnconfinedCompression,
            ),
            (
                "brazilian",
                self.brazilian.is_some(),
                SceneKind::BrazilianDisk,
            ),
            ("impact", self.impact.is_some(), SceneKind::WallImpact),
            ("shear", self.shear.is_some(), SceneKind::SimpleShear),
        ];
        for (name, present, kind) in sections {
            if present && kind != self.kind {
                return Err(self.err(
                    name,
                    format!(
                        "section [{name}] does not belong to kind = {:?}; remove it",
                        self.kind
                    ),
                ));
            }
        }
        let phi_ok = |key: &str, phi: f64| -> Result<(), SphError> {
            if !(0.125..0.58).contains(&phi) {
                return Err(self.err(
                    key,
                    format!("φ = {phi} is outside the Sirono range [0.125, 0.58)"),
                ));
            }
            Ok(())
        };
        let support = 2.0 * n.h_over_dx * n.dx_m;
        // A periodic box (and the gap between the driven plates of simple shear) holds a
        // whole number of particle spacings: the lattice is laid at (i + ½) Δx from the
        // lower end, so a remainder leaves a seam (a gap across the periodic boundary, a
        // layer too close to the upper plate), a weak plane that lowers the plateau (simple
        // shear at Δx = 1.4e-4 m in the 1 × 2 mm box: 0.62 kPa instead of Y/√3 = 1.34 kPa).
        let whole = |key: &str, len: f64| -> Result<(), SphError> {
            let k = len / n.dx_m;
            if k.is_finite() && (k - k.round()).abs() > 1e-6 * k.max(1.0) {
                return Err(self.err(
                    key,
                    format!(
                        "{len} m is {k:.3} particle spacings; the lattice needs a whole number: \
                         use numerics.dx_m = {:.4e} or {:.4e}",
                        len / k.ceil(),
                        len / k.floor().max(1.0)
                    ),
                ));
            }
            Ok(())
        };
        let across = |key: &str, len: f64, min: f64| -> Result<(), SphError> {
            if !(len.is_finite() && len / n.dx_m >= min) {
                return Err(self.err(
                    key,
                    format!(
                        "{len} m is only {:.1} Δx; need ≥ {min}: lower numerics.dx_m",
                        len / n.dx_m
                    ),
                ));
            }
            Ok(())
        };
        match self.kind {
            SceneKind::DieCompaction => {
                let d = self.die.clone().unwrap_or_default();
                phi_ok("die.phi0", d.phi0)?;
                if !(d.phi_target > d.phi0 && d.phi_target < 0.58) {
                    return Err(self.err("die.phi_target", "must lie between die.phi0 and 0.58"));
                }
                speed(self, "die.piston_speed_m_s", d.piston_speed_m_s)?;
                across("die.width_m", d.width_m, 4.0)?;
                whole("die.width_m", d.width_m)?;
                if d.width_m < 2.0 * support * self.numerics.skin_factor() {
                    return Err(self.err(
                        "die.width_m",
                        format!(
                            "the periodic width must exceed two supports ({:.3e} m)",
                            2.2 * support
                        ),
                    ));
                }
                across("die.height_m", d.height_m, 8.0)?;
            }
            SceneKind::UnconfinedCompression => {
                let u = self.unconfined.clone().unwrap_or_default();
                phi_ok("unconfined.phi", u.phi)?;
                speed(self, "unconfined.platen_speed_m_s", u.platen_speed_m_s)?;
                across("unconfined.width_m", u.width_m, 6.0)?;
                across("unconfined.height_m", u.height_m, 6.0)?;
                if !(u.strain_end > 0.0 && u.strain_end < 0.5) {
                    return Err(self.err("unconfined.strain_end", "must lie in (0, 0.5); use 0.06"));
                }
                if !(u.plateau_from_strain > 0.0 && u.plateau_from_strain < u.strain_end) {
                    return Err(self.err(
                        "unconfined.plateau_from_strain",
                        "must lie in (0, strain_end)",
                    ));
                }
            }
            SceneKind::BrazilianDisk => {
                let b = self.brazilian.clone().unwrap_or_default();
                if self.dim != 2 {
                    return Err(self.err(
                        "dim",
                        "the Brazilian disk runs in 2D plane strain; set dim = 2",
                    ));
                }
                phi_ok("brazilian.phi", b.phi)?;
                speed(self, "brazilian.platen_speed_m_s", b.platen_speed_m_s)?;
                across("brazilian.diameter_m", b.diameter_m, 10.0)?;
                if !(b.displacement_end > 0.0 && b.displacement_end < 0.3) {
                    return Err(self.err(
                        "brazilian.displacement_end",
                        "must lie in (0, 0.3) of D; use 0.03",
                    ));
                }
            }
            SceneKind::WallImpact => {
                let i = self.impact.clone().unwrap_or_default();
                across("impact.diameter_m", i.diameter_m, 6.0)?;
                if i.cases.is_empty() {
                    return Err(self.err("impact.cases", "give at least one {phi, speed_m_s} case"));
                }
                for (k, c) in i.cases.iter().enumerate() {
                    phi_ok(&format!("impact.cases[{k}].phi"), c.phi)?;
                    speed(self, &format!("impact.cases[{k}].speed_m_s"), c.speed_m_s)?;
                }
                pos(self, "impact.contact_times", i.contact_times)?;
            }
            SceneKind::SimpleShear => {
                let sh = self.shear.clone().unwrap_or_default();
                phi_ok("shear.phi", sh.phi)?;
                speed(self, "shear.plate_speed_m_s", sh.plate_speed_m_s)?;
                across("shear.width_m", sh.width_m, 4.0)?;
                whole("shear.width_m", sh.width_m)?;
                if sh.width_m < 2.0 * support * self.numerics.skin_factor() {
                    return Err(self.err(
                        "shear.width_m",
                        format!(
                            "the periodic width must exceed two supports ({:.3e} m)",
                            2.2 * support
                        ),
                    ));
                }
                across("shear.height_m", sh.height_m, 8.0)?;
                whole("shear.height_m", sh.height_m)?;
                if !(sh.strain_end > 0.0 && sh.strain_end <= 2.0) {
                    return Err(self.err("shear.strain_end", "must lie in (0, 2]; use 0.1"));
                }
                if !(sh.plateau_from_strain > 0.0 && sh.plateau_from_strain < sh.strain_end) {
                    return Err(
                        self.err("shear.plateau_from_strain", "must lie in (0, strain_end)")
                    );
                }
            }
        }
        let count = self.particle_estimate();
        if count.is_nan() || count > MAX_PARTICLES {
            return Err(self.err(
                "numerics.dx_m",
                format!(
                    "the scene would build about {count:.2e} particles, more than {MAX_PARTICLES:e}: raise numerics.dx_m or make the body smaller"
                ),
            ));
        }
        Ok(())
    }

    /// Free particles the scene builds, estimated from its geometry and Δx: the lattice
    /// cells of the body (a cylinder is π/4 of its box, a sphere π/6; the largest case of a
    /// wall impact, which runs its cases one after the other).
    pub fn particle_estimate(&self) -> f64 {
        use std::f64::consts::PI;
        let dx = self.numerics.dx_m;
        let d = self.dim as i32;
        let cells = |len: f64| len / dx;
        match self.kind {
            SceneKind::DieCompaction => {
                let s = self.die.clone().unwrap_or_default();
                cells(s.width_m).powi(d - 1) * cells(s.height_m)
            }
            SceneKind::UnconfinedCompression => {
                let s = self.unconfined.clone().unwrap_or_default();
                let base = if d == 2 {
                    cells(s.width_m)
                } else {
                    PI / 4.0 * cells(s.width_m).powi(2)
                };
                base * cells(s.height_m)
            }
            SceneKind::BrazilianDisk => {
                let s = self.brazilian.clone().unwrap_or_default();
                PI / 4.0 * cells(s.diameter_m).powi(2)
            }
            SceneKind::WallImpact => {
                let s = self.impact.clone().unwrap_or_default();
                let c = cells(s.diameter_m);
                if d == 2 {
                    PI / 4.0 * c * c
                } else {
                    PI / 6.0 * c * c * c
                }
            }
            SceneKind::SimpleShear => {
                let s = self.shear.clone().unwrap_or_default();
                cells(s.width_m).powi(d - 1) * cells(s.height_m)
            }
        }
    }

    /// The smallest and largest filling factor the scene sets up (a die compaction runs
    /// from `phi0` to `phi_target`; a wall impact spans its cases).
    pub fn phi_span(&self) -> (f64, f64) {
        use SceneKind::*;
        match self.kind {
            DieCompaction => {
                let d = self.die.clone().unwrap_or_default();
                (d.phi0.min(d.phi_target), d.phi0.max(d.phi_target))
            }
            UnconfinedCompression => {
                let p = self.unconfined.clone().unwrap_or_default().phi;
                (p, p)
            }
            BrazilianDisk => {
                let p = self.brazilian.clone().unwrap_or_default().phi;
                (p, p)
            }
            WallImpact => {
                let c = self.impact.clone().unwrap_or_default().cases;
                c.iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), k| {
                        (a.min(k.phi), b.max(k.phi))
                    })
            }
            SimpleShear => {
                let p = self.shear.clone().unwrap_or_default().phi;
                (p, p)
            }
        }
    }

    /// Build the material and run the K0-versus-Σ check at `phi0`; returns warnings.
    pub fn material(&self, phi0: f64) -> Result<(Material, Vec<String>), SphError> {
        let m = &self.material;
        let par = SironoParams {
            rho_s: m.rho_s_kg_m3,
            k0_pa: m.k0_pa,
            phi_ref: m.phi_ref,
            gamma_k: m.gamma_k,
            k_floor_pa: m.k_floor_pa,
            k_mode: m.k_mode,
        };
        let source = match &m.table {
            None => StrengthSource::Published,
            Some(path) => {
                let table = crate::material::load_table(path).map_err(|e| {
                    self.err(
                        "material.table",
                        format!(
                            "{e}; give a table written by `dustcal calibrate` or remove the key"
                        ),
                    )
                })?;
                if !m.allow_extrapolation
                    && let Err(why) =
                        crate::material::table_coverage(&table, self.model(), self.phi_span())
                {
                    return Err(self.err(
                        "material.table",
                        format!(
                            "{}: {why}; measure that range, or set material.allow_extrapolation = true (--allow-extrapolation) to use the table clamped at its ends",
                            path.display()
                        ),
                    ));
                }
                StrengthSource::Table(Box::new(table))
            }
        };
        let strengths = StrengthModel {
            source,
            model: self.model(),
            sigma_cap_pa: m.sigma_cap_pa,
        };
        let mut warnings = Vec::new();
        if m.k0_check != CheckMode::Off {
            let rep = check_k0_consistency(&par, &strengths, phi0, m.k0_check_strain);
            if !rep.ok() {
                let msg = rep.message(&par, phi0, m.k0_check == CheckMode::Error);
                if m.k0_check == CheckMode::Error {
                    return Err(SphError::Material(msg));
                }
                warnings.push(msg);
            }
        }
        Ok((
            Material::Sirono {
                par,
                strengths: Box::new(strengths),
            },
            warnings,
        ))
    }

    /// Numerics and effects of the run.
    pub fn numerics(&self) -> (Numerics, Effects) {
        let n = &self.numerics;
        let num = Numerics {
            kernel: n.kernel,
            av_alpha: n.av_alpha,
            av_beta: n.av_beta,
            cfl: n.cfl,
            return_form: n.return_form,
            ..Numerics::default()
        };
        let fx = Effects {
            correction: n.correction,
            artificial_stress: n.artificial_stress,
            as_n: n.artificial_stress_n,
            as_dp: n.dx_m,
            xsph: n.xsph,
            variable_h: n.variable_h,
            fixed_stress_extrapolation: false,
        };
        (num, fx)
    }
}

impl NumericsSpec {
    fn skin_factor(&self) -> f64 {
        1.1
    }
}

/// Fastest wall or impact speed a scene may give (m/s): 50 times the sound speed
/// c_L ≈ 20 m/s of an aggregate at φ = 0.35 with K0 = 4.5 kPa. The Sirono model has no
/// shock physics, and far faster speeds overflow the AV term β μ² of the step criterion.
pub const MAX_SPEED_M_S: f64 = 1.0e3;

fn speed(s: &Scene, key: &str, v: f64) -> Result<(), SphError> {
    pos(s, key, v)?;
    if v > MAX_SPEED_M_S {
        return Err(s.err(
            key,
            format!(
                "{v} m/s is above {MAX_SPEED_M_S} m/s, far beyond the aggregate's sound speed (the model has no shock physics): give a speed in m/s"
            ),
        ));
    }
    Ok(())
}

fn pos(s: &Scene, key: &str, v: f64) -> Result<(), SphError> {
    if !(v > 0.0 && v.is_finite()) {
        return Err(s.err(key, format!("{v} must be a positive number")));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_key_and_bad_values_are_named() {
        let e = Scene::parse(
            "format_version = 1\nkind = \"die-compaction\"\ndim = 2\nbogus = 1\n",
            "x",
        )
        .unwrap_err();
        assert!(e.to_string().contains("bogus"), "{e}");
        let e = Scene::parse(
            "format_version = 1\nkind = \"die-compaction\"\ndim = 4\n",
            "x",
        )
        .unwrap_err();
        assert!(e.to_string().contains("dim"), "{e}");
        let e = Scene::parse(
            "format_version = 1\nkind = \"die-compaction\"\ndim = 2\n[unconfined]\nphi = 0.3\n",
            "x",
        )
        .unwrap_err();
        assert!(e.to_string().contains("unconfined"), "{e}");
        let e = Scene::parse(
            "format_version = 1\nkind = \"wall-impact\"\ndim = 3\n[impact]\ncases = [{phi = 0.7, speed_m_s = 1.0}]\n",
            "x",
        )
        .unwrap_err();
        assert!(e.to_string().contains("impact.cases[0].phi"), "{e}");
        let ok = Scene::parse(
            "format_version = 1\nkind = \"unconfined-compression\"\ndim = 3\nshear_model = \"b\"\n",
            "x",
        )
        .unwrap();
        assert_eq!(ok.model(), ShearModel::B);
        let e = Scene::parse(
            "format_version = 1\nkind = \"simple-shear\"\ndim = 2\n[shear]\nstrain_end = 0.1\nplateau_from_strain = 0.2\n",
            "x",
        )
        .unwrap_err();
        assert!(e.to_string().contains("shear.plateau_from_strain"), "{e}");
        let e = Scene::parse(
            "format_version = 1\nkind = \"simple-shear\"\ndim = 2\n[shear]\nwidth_m = 4e-4\n",
            "x",
        )
        .unwrap_err();
        assert!(e.to_string().contains("shear.width_m"), "{e}");
    }

    /// Values that passed the validation once and stopped the run at its first step (or
    /// never let it start): each is refused naming its key.
    #[test]
    fn unphysical_values_are_refused_by_key() {
        let die = |extra: &str| {
            Scene::parse(
                &format!("format_version = 1\nkind = \"die-compaction\"\ndim = 2\n{extra}\n"),
                "x",
            )
        };
        assert!(die("").is_ok());
        for (extra, key) in [
            ("[numerics]\ndx_m = 1e-320", "numerics.dx_m"),
            ("[die]\nwidth_m = nan", "die.width_m"),
            ("[die]\npiston_speed_m_s = 1e30", "die.piston_speed_m_s"),
            ("[material]\ngamma_k = 4e8", "material.k0_Pa"),
            ("[material]\nk0_Pa = 1.5e274", "material.k0_Pa"),
            ("[material]\nphi_ref = 2e-303", "material.k0_Pa"),
            ("[material]\nphi_ref = 1.5", "material.phi_ref"),
            ("[material]\ngamma_k = -1.0", "material.gamma_k"),
            ("[material]\nk_floor_Pa = nan", "material.k_floor_Pa"),
            ("[material]\nrho_s_kg_m3 = 1e-30", "material.rho_s_kg_m3"),
            (
                "[material]\nk0_check_strain = nan",
                "material.k0_check_strain",
            ),
            ("[numerics]\nav_alpha = nan", "numerics.av_alpha"),
            ("[numerics]\nav_beta = 1e308", "numerics.av_beta"),
            (
                "[numerics]\nartificial_stress_n = 0",
                "numerics.artificial_stress_n",
            ),
            ("[numerics]\ncfl = 2.5e-23", "numerics.cfl"),
        ] {
            let e = die(extra).unwrap_err().to_string();
            assert!(e.contains(&format!("{key}:")), "{extra}: {e}");
        }
    }

    #[test]
    fn a_periodic_box_holds_a_whole_number_of_spacings() {
        let shear = |dx: f64, w: f64| {
            Scene::parse(
                &format!(
                    "format_version = 1\nkind = \"simple-shear\"\ndim = 2\n[numerics]\ndx_m = {dx:e}\n\
                     [shear]\nwidth_m = {w:e}\nheight_m = 2.0e-3\n"
                ),
                "x",
            )
        };
        assert!(shear(1e-4, 1e-3).is_ok());
        assert!(shear(1.25e-4, 1e-3).is_ok());
        // 7.14 spacings across: refused, with the two spacings that fit.
        let e = shear(1.4e-4, 1e-3).unwrap_err().to_string();
        assert!(
            e.contains("shear.width_m:") && e.contains("1.2500e-4") && e.contains("1.4286e-4"),
            "{e}"
        );
        // The width fits (10 spacings), the plate gap does not (14.3).
        let e = shear(1.4e-4, 1.4e-3).unwrap_err().to_string();
        assert!(e.contains("shear.height_m:"), "{e}");
        let die = Scene::parse(
            "format_version = 1\nkind = \"die-compaction\"\ndim = 2\n[numerics]\ndx_m = 1.5e-4\n\
             [die]\nwidth_m = 1.2e-3\nheight_m = 4.0e-3\n",
            "x",
        );
        assert!(die.is_ok(), "{die:?}");
        let e = Scene::parse(
            "format_version = 1\nkind = \"die-compaction\"\ndim = 2\n[numerics]\ndx_m = 1.5e-4\n\
             [die]\nwidth_m = 1.0e-3\nheight_m = 4.0e-3\n",
            "x",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("die.width_m:"), "{e}");
    }

    fn output(keys: &str) -> Result<Scene, SphError> {
        Scene::parse(
            &format!(
                "format_version = 1\nkind = \"unconfined-compression\"\ndim = 2\n[output]\n{keys}\n"
            ),
            "x",
        )
    }

    #[test]
    fn snapshot_keys_resolve_and_bad_values_are_named() {
        let on = |keys: &str| output(keys).unwrap().output.snapshots();
        assert_eq!(on(""), (0, SnapshotFormat::Vtu));
        assert_eq!(on("snapshot_every = 5"), (5, SnapshotFormat::Vtu));
        assert_eq!(
            on("snapshot_every = 5\nsnapshot_format = \"vtk\""),
            (5, SnapshotFormat::Vtk)
        );
        // The older key keeps its legacy files; 0 defers to snapshot_every.
        assert_eq!(on("vtk_every = 7"), (7, SnapshotFormat::Vtk));
        assert_eq!(
            on("vtk_every = 0\nsnapshot_every = 3"),
            (3, SnapshotFormat::Vtu)
        );
        let e = output("snapshot_every = 5\nsnapshot_format = \"vtp\"").unwrap_err();
        assert!(
            e.to_string().contains("output.snapshot_format") && e.to_string().contains("\"vtp\""),
            "{e}"
        );
        for both in [
            "vtk_every = 5\nsnapshot_every = 5",
            "vtk_every = 5\nsnapshot_format = \"vtu\"",
        ] {
            let e = output(both).unwrap_err();
            assert!(e.to_string().contains("output.vtk_every"), "{both}: {e}");
        }
        let e = output("snapshot_every = -1").unwrap_err();
        assert!(e.to_string().contains("snapshot_every"), "{e}");
        // A scene serialises without the keys it did not give (the checkpoint identity).
        let s = output("snapshot_every = 2").unwrap();
        let text = serde_json::to_string(&s).unwrap();
        assert!(
            !text.contains("vtk_every") && !text.contains("snapshot_format"),
            "{text}"
        );
    }
}
