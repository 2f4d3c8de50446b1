//! The schema of the sweep tables: every column name of `runs.csv`, `<kind>.csv`,
//! `<kind>_vs_nc.csv` (kind = tensile or shear) and `compression.csv`. dustcal's sweeps
//! write the tables through these names, the fits ([`crate::data`]) and the report read
//! them back through the same names. Units are the names' suffixes (`_Pa`, `_um`, `_J`);
//! names without a suffix are dimensionless or counts.

/// Sample-generation method of the row (e.g. "bam-center", "sc").
pub const METHOD: &str = "method";
/// Variant of the sweep (e.g. a speed or a model choice; "" when the sweep has none).
pub const VARIANT: &str = "variant";
/// The filling factor the run's sample was built for.
pub const PHI_TARGET: &str = "phi_target";
/// RNG seed of the run.
pub const SEED: &str = "seed";
/// Measured filling factor (bulk φ with a 2r inset; φ_box for compression).
pub const PHI: &str = "phi";
/// Sample standard deviation of φ over the runs of a row.
pub const PHI_STD: &str = "phi_std";
/// Initial mean coordination number.
pub const N_C: &str = "n_c";
/// Sample standard deviation of n_c over the runs of a row.
pub const N_C_STD: &str = "n_c_std";
/// Strength [Pa]: a run's value, or the mean over the runs of a row.
pub const STRENGTH: &str = "strength_Pa";
/// Sample standard deviation of the strength over the runs of a row [Pa].
pub const STRENGTH_STD: &str = "strength_std_Pa";
/// Number of runs averaged into the row.
pub const RUNS: &str = "runs";
/// Plate displacement at the peak [µm].
pub const PEAK_DISPLACEMENT: &str = "peak_displacement_um";
/// Sample standard deviation of the peak displacement [µm].
pub const PEAK_DISPLACEMENT_STD: &str = "peak_displacement_std_um";
/// |top − bottom| / mean of the two plates' peaks.
pub const PLATE_SPREAD: &str = "plate_spread_rel";
/// 1 when the run's rupture sat at a plate, else 0.
pub const RUPTURE_AT_PLATE: &str = "rupture_at_plate";
/// Runs of a row whose rupture sat at a plate.
pub const RUPTURE_AT_PLATE_RUNS: &str = "rupture_at_plate_runs";
/// Contacts broken during the run.
pub const CONTACTS_BROKEN: &str = "contacts_broken";
/// Energy dissipated during the run [J].
pub const DISSIPATED_TOTAL: &str = "dissipated_total_J";
/// Grains of the run's sample.
pub const GRAINS: &str = "grains";
/// The run's directory, relative to the sweep's.
pub const DIR: &str = "dir";
/// The SPH compressive law Σ_SPH at the row's φ (Güttler et al. 2009) [Pa].
pub const SIGMA_SPH: &str = "sigma_sph_Pa";

/// `runs.csv`: one row per finished run.
pub const RUNS_TABLE: [&str; 14] = [
    METHOD,
    VARIANT,
    PHI_TARGET,
    SEED,
    PHI,
    N_C,
    STRENGTH,
    PEAK_DISPLACEMENT,
    PLATE_SPREAD,
    RUPTURE_AT_PLATE,
    CONTACTS_BROKEN,
    DISSIPATED_TOTAL,
    GRAINS,
    DIR,
];

/// `tensile.csv` and `shear.csv`: one row per (method, variant, φ point), over seeds.
pub const STRENGTH_TABLE: [&str; 14] = [
    METHOD,
    VARIANT,
    PHI_TARGET,
    PHI,
    PHI_STD,
    N_C,
    N_C_STD,
    STRENGTH,
    STRENGTH_STD,
    RUNS,
    PEAK_DISPLACEMENT,
    PEAK_DISPLACEMENT_STD,
    PLATE_SPREAD,
    RUPTURE_AT_PLATE_RUNS,
];

/// `tensile_vs_nc.csv` and `shear_vs_nc.csv`: the strength table sorted by n_c per
/// method and variant ([P] Fig. 7).
pub const VS_NC_TABLE: [&str; 9] = [
    METHOD,
    VARIANT,
    N_C,
    N_C_STD,
    STRENGTH,
    STRENGTH_STD,
    RUNS,
    PHI,
    PHI_STD,
];

/// `compression.csv`: one row per (method, variant, φ grid value), over seeds.
pub const COMPRESSION_TABLE: [&str; 9] = [
    METHOD,
    VARIANT,
    PHI,
    PHI_STD,
    N_C,
    STRENGTH,
    STRENGTH_STD,
    RUNS,
    SIGMA_SPH,
];

#[cfg(test)]
mod tests {
    use super::*;

    /// Every table the fits read carries the four columns they require.
    #[test]
    fn every_strength_table_has_the_columns_the_fits_require() {
        for t in [
            &STRENGTH_TABLE[..],
            &VS_NC_TABLE[..],
            &COMPRESSION_TABLE[..],
        ] {
            for c in [PHI, STRENGTH, STRENGTH_STD, RUNS] {
                assert!(t.contains(&c), "{c} missing from {t:?}");
            }
        }
    }
}
