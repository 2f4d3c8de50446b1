//! Material tables for the SPH solver: tensile, shear and compressive strength
//! with 1σ uncertainties on a φ grid, plus provenance. Stored as a plain CSV (the
//! header row first, no comment lines: `pandas.read_csv` reads it with no options)
//! with a JSON sidecar `<stem>.meta.json` beside it (format version, units,
//! interpolation rule, where each column came from, the provenance), or as one JSON
//! file. Always written atomically (temporary file in the same directory, fsync,
//! rename, directory fsync). Format version 1 (CSV with a `#` comment header holding
//! the provenance, JSON with `_pa` keys) is still read.

use std::collections::BTreeMap;
use std::fs;
use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use crate::data::{CommentFreeCsv, StrengthTable};
use crate::error::{CalibrationError, CellError, Result};
use crate::fit::FitResult;
use crate::interp;
use crate::laws::PublishedLaw;

/// Current material-table format version: plain CSV with a JSON sidecar, JSON keys
/// with the unit suffix `_Pa`.
pub const FORMAT_VERSION: u32 = 2;
/// Oldest format version still read: CSV with a `#` comment header (the provenance on
/// one `# provenance_json:` line), JSON keys ending in `_pa`.
pub const OLDEST_FORMAT_VERSION: u32 = 1;
/// First comment line of a format-1 CSV material table (followed by
/// `format_version=1`). Format 2 writes no comment lines.
pub const CSV_MAGIC: &str = "# dustcal material table";
/// CSV column names, in file order (φ dimensionless, the rest in Pa).
pub const CSV_COLUMNS: [&str; 7] = [
    "phi",
    "tensile_Pa",
    "tensile_std_Pa",
    "shear_Pa",
    "shear_std_Pa",
    "compressive_Pa",
    "compressive_std_Pa",
];
/// How the SPH solver reads the table between rows (the sidecar's `interpolation`).
pub const INTERPOLATION: &str =
    "log-linear in strength between rows, exact at rows, clamped at the first/last row";
/// Format 1: the comment line holding the provenance JSON.
const PROVENANCE_PREFIX: &str = "# provenance_json: ";

/// Strengths at one filling factor, all in Pa.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Strengths {
    /// Tensile strength T (Pa).
    #[serde(rename = "tensile_Pa", alias = "tensile_pa")]
    pub tensile_pa: f64,
    /// Shear strength S (Pa).
    #[serde(rename = "shear_Pa", alias = "shear_pa")]
    pub shear_pa: f64,
    /// Compressive strength Σ (Pa).
    #[serde(rename = "compressive_Pa", alias = "compressive_pa")]
    pub compressive_pa: f64,
}

/// The three strength quantities of a material table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Quantity {
    /// Tensile strength.
    Tensile,
    /// Shear strength.
    Shear,
    /// Compressive strength.
    Compressive,
}

impl Quantity {
    /// All three, in column order.
    pub const ALL: [Quantity; 3] = [Self::Tensile, Self::Shear, Self::Compressive];
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Tensile => "tensile",
            Self::Shear => "shear",
            Self::Compressive => "compressive",
        }
    }
}

/// Summary of a fit, as recorded in provenance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitRecord {
    /// Model name (`power`, `exp`, `guttler`).
    pub model: String,
    /// Parameters by name.
    pub params: BTreeMap<String, f64>,
    /// 1σ standard errors by name.
    pub stderr: BTreeMap<String, f64>,
    /// Reduced χ².
    pub chi2_red: f64,
    /// Points fitted.
    pub points: usize,
    /// Fit range, lower bound (inclusive).
    pub phi_min: f64,
    /// Fit range, upper bound (exclusive).
    pub phi_max: f64,
}

impl From<&FitResult> for FitRecord {
    fn from(f: &FitResult) -> Self {
        let by_name = |v: &[f64]| f.names.iter().cloned().zip(v.iter().copied()).collect();
        Self {
            model: f.model.name().into(),
            params: by_name(&f.params),
            stderr: by_name(&f.stderr),
            chi2_red: f.chi2_red,
            points: f.points,
            phi_min: f.phi_range.phi_min,
            phi_max: f.phi_range.phi_max,
        }
    }
}

/// Where one column of the table came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ColumnProvenance {
    /// Which quantity.
    pub quantity: Quantity,
    /// `fit`, `raw` (log-linear interpolation of a strength table) or `published`.
    pub method: String,
    /// Strength tables used.
    pub files: Vec<String>,
    /// Total runs behind those tables (0 for published laws).
    pub runs: u64,
    /// The fit, when `method` is `fit`.
    pub fit: Option<FitRecord>,
    /// The law, when `method` is `published`.
    pub law: Option<String>,
    /// Smallest and largest φ of the data behind the column (a fit's points or the raw
    /// rows); `None` for a published law. Outside it the column is extrapolated, and the
    /// SPH solver refuses to use it there unless asked to.
    #[serde(default)]
    pub phi_measured: Option<[f64; 2]>,
}

/// Provenance of a material table.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Provenance {
    /// Program and version that wrote the table.
    pub created_by: String,
    /// Simulation or sweep profile the inputs came from, if named.
    pub profile: Option<String>,
    /// One entry per quantity.
    pub columns: Vec<ColumnProvenance>,
    /// Free-form notes (e.g. extrapolation warnings).
    pub notes: Vec<String>,
}

/// A material table on a φ grid. The JSON form is this struct serialised, with the
/// keys of [`CSV_COLUMNS`] (`tensile_Pa`, `tensile_std_Pa`, …); the lower-case `_pa`
/// keys of format 1 are read too.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MaterialTable {
    /// Format version: [`FORMAT_VERSION`] in memory (reading an older file upgrades it).
    pub format_version: u32,
    /// Filling factors (dimensionless), strictly increasing, in (0, 1).
    pub phi: Vec<f64>,
    /// Tensile strength (Pa).
    #[serde(rename = "tensile_Pa", alias = "tensile_pa")]
    pub tensile_pa: Vec<f64>,
    /// Shear strength (Pa).
    #[serde(rename = "shear_Pa", alias = "shear_pa")]
    pub shear_pa: Vec<f64>,
    /// Compressive strength (Pa).
    #[serde(rename = "compressive_Pa", alias = "compressive_pa")]
    pub compressive_pa: Vec<f64>,
    /// 1σ uncertainty of the mean tensile strength (Pa; 0 = unknown).
    #[serde(rename = "tensile_std_Pa", alias = "tensile_std_pa")]
    pub tensile_std_pa: Vec<f64>,
    /// 1σ uncertainty of the mean shear strength (Pa; 0 = unknown).
    #[serde(rename = "shear_std_Pa", alias = "shear_std_pa")]
    pub shear_std_pa: Vec<f64>,
    /// 1σ uncertainty of the mean compressive strength (Pa; 0 = unknown).
    #[serde(rename = "compressive_std_Pa", alias = "compressive_std_pa")]
    pub compressive_std_pa: Vec<f64>,
    /// Where the numbers came from.
    pub provenance: Provenance,
}

/// How one column of a new table is produced.
#[derive(Debug, Clone, Copy)]
pub enum ColumnSource<'a> {
    /// Evaluate a fit (uncertainty by the delta method).
    Fit(&'a FitResult),
    /// Log-linear interpolation of a strength table (uncertainty: standard
    /// error of the mean, linearly interpolated).
    Raw(&'a StrengthTable),
    /// A published law (uncertainty 0 = unknown).
    Published(PublishedLaw),
}

/// Published law sets for [`MaterialTable::from_published_set`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PublishedSet {
    /// DEM fits of Seizinger et al. 2013: T = 12.6 φ^1.77 kPa, S = 21.7 φ^2.65 kPa,
    /// with the Güttler Σ_SPH (the paper fits no Σ of its own).
    Seizinger2013,
    /// The SPH model of Geretshauser et al. 2010: Σ_SPH, T_SPH, S_SPH = √(Σ T).
    Geretshauser2010,
}

impl PublishedSet {
    /// Laws for (tensile, shear, compressive).
    pub fn laws(self) -> [PublishedLaw; 3] {
        match self {
            Self::Seizinger2013 => [
                PublishedLaw::TensileMdAll,
                PublishedLaw::ShearMd,
                PublishedLaw::SigmaSph,
            ],
            Self::Geretshauser2010 => [
                PublishedLaw::TensileSph,
                PublishedLaw::ShearSph,
                PublishedLaw::SigmaSph,
            ],
        }
    }
}

fn bad_table(file: &str, message: impl Into<String>) -> CalibrationError {
    CalibrationError::BadTable {
        file: file.into(),
        message: message.into(),
    }
}

/// Validate a φ grid: non-empty, finite, strictly increasing, inside (0, 1).
pub fn check_grid(phi: &[f64]) -> Result<()> {
    if phi.is_empty() {
        return Err(CalibrationError::InvalidArgument("empty phi grid".into()));
    }
    for (i, &p) in phi.iter().enumerate() {
        if !(p > 0.0 && p < 1.0) {
            return Err(CalibrationError::InvalidArgument(format!(
                "phi grid entry {i} = {p} is outside 0 < phi < 1"
            )));
        }
        if i > 0 && p <= phi[i - 1] {
            return Err(CalibrationError::InvalidArgument(format!(
                "phi grid is not strictly increasing at entry {i} ({} then {p})",
                phi[i - 1]
            )));
        }
    }
    Ok(())
}

/// Parse a φ grid: `start:stop:step` (stop included when it falls on the
/// grid, within 1e-9 of a step) or a comma-separated list.
pub fn parse_phi_grid(spec: &str) -> Result<Vec<f64>> {
    let bad = |why: &str| {
        CalibrationError::InvalidArgument(format!(
            "phi grid `{spec}`: {why}; write start:stop:step (e.g. 0.12:0.58:0.01) or a list (0.1,0.2,0.3)"
        ))
    };
    let num = |s: &str| s.trim().parse::<f64>().map_err(|_| bad("not a number"));
    let grid = if spec.contains(':') {
        let parts: Vec<&str> = spec.split(':').collect();
        let [a, b, h] = parts[..] else {
            return Err(bad("need three fields"));
        };
        let (a, b, h) = (num(a)?, num(b)?, num(h)?);
        if h.is_nan() || h <= 0.0 || b.is_nan() || b < a {
            return Err(bad("need step > 0 and stop >= start"));
        }
        let n = ((b - a) / h + 1e-9).floor() as usize;
        // Round to 12 decimals so that 0.12 + 18·0.01 prints as 0.3, not 0.30000000000000004.
        (0..=n)
            .map(|i| ((a + i as f64 * h) * 1e12).round() / 1e12)
            .collect()
    } else {
        spec.split(',').map(num).collect::<Result<Vec<_>>>()?
    };
    check_grid(&grid)?;
    Ok(grid)
}

/// Write `bytes` to `path` atomically: temporary file in the same directory, fsynced,
/// renamed over the target, directory fsynced (`dustcal_persist::write_atomic`).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if path.file_name().is_none() {
        return Err(CalibrationError::InvalidArgument(format!(
            "{}: not a file path",
            path.display()
        )));
    }
    dustcal_persist::write_atomic(path, bytes).map_err(|e| CalibrationError::io(path, e))
}

/// Strength table rows merged per distinct φ, sorted: (φ, mean S, SEM).
/// Rows at the same φ are combined run-weighted; their SEMs in quadrature.
fn merged_rows(t: &StrengthTable) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let mut pts: Vec<_> = t.points.iter().collect();
    pts.sort_by(|a, b| a.phi.total_cmp(&b.phi));
    let (mut xs, mut ys, mut es) = (Vec::new(), Vec::new(), Vec::new());
    let mut i = 0;
    while i < pts.len() {
        let j = pts[i..].iter().take_while(|p| p.phi == pts[i].phi).count() + i;
        let group = &pts[i..j];
        let n: f64 = group.iter().map(|p| f64::from(p.runs)).sum();
        let mean = group
            .iter()
            .map(|p| f64::from(p.runs) * p.strength_pa)
            .sum::<f64>()
            / n;
        // SEM of a run-weighted mean of independent means: √(Σ nᵢ² SEMᵢ²)/Σ nᵢ.
        let sem = group
            .iter()
            .map(|p| (f64::from(p.runs) * p.std_error_pa()).powi(2))
            .sum::<f64>()
            .sqrt()
            / n;
        xs.push(pts[i].phi);
        ys.push(mean);
        es.push(sem);
        i = j;
    }
    (xs, ys, es)
}

impl MaterialTable {
    /// Check lengths, grid, and values (strengths finite > 0, std finite ≥ 0).
    pub fn validate(&self, file: &str) -> Result<()> {
        if self.format_version != FORMAT_VERSION {
            return Err(bad_table(
                file,
                format!(
                    "format_version {} is not supported (this dustcal reads {FORMAT_VERSION})",
                    self.format_version
                ),
            ));
        }
        let n = self.phi.len();
        let cols = self.columns();
        for (name, col) in CSV_COLUMNS.iter().zip(cols.iter()) {
            if col.len() != n {
                return Err(bad_table(
                    file,
                    format!("column {name} has {} rows, phi has {n}", col.len()),
                ));
            }
        }
        check_grid(&self.phi).map_err(|e| bad_table(file, e.to_string()))?;
        for (c, (name, col)) in CSV_COLUMNS.iter().zip(cols.iter()).enumerate().skip(1) {
            let is_std = c % 2 == 0;
            for (row, &v) in col.iter().enumerate() {
                let ok = v.is_finite() && if is_std { v >= 0.0 } else { v > 0.0 };
                if !ok {
                    return Err(bad_table(
                        file,
                        format!(
                            "row {row} (phi = {}), column {name}: {v} is not {}",
                            self.phi[row],
                            if is_std {
                                "a finite value >= 0"
                            } else {
                                "a finite strength > 0"
                            }
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Columns in CSV order.
    fn columns(&self) -> [&Vec<f64>; 7] {
        [
            &self.phi,
            &self.tensile_pa,
            &self.tensile_std_pa,
            &self.shear_pa,
            &self.shear_std_pa,
            &self.compressive_pa,
            &self.compressive_std_pa,
        ]
    }

    /// Strengths at `phi` by log-linear interpolation (ln S linear in φ between
    /// rows, exact at rows), clamped to the first/last row outside the grid.
    pub fn strengths_at(&self, phi: f64) -> Strengths {
        Strengths {
            tensile_pa: interp::log_linear(&self.phi, &self.tensile_pa, phi),
            shear_pa: interp::log_linear(&self.phi, &self.shear_pa, phi),
            compressive_pa: interp::log_linear(&self.phi, &self.compressive_pa, phi),
        }
    }

    /// 1σ uncertainties at `phi`, linearly interpolated and clamped like [`Self::strengths_at`].
    pub fn std_at(&self, phi: f64) -> Strengths {
        Strengths {
            tensile_pa: interp::linear(&self.phi, &self.tensile_std_pa, phi),
            shear_pa: interp::linear(&self.phi, &self.shear_std_pa, phi),
            compressive_pa: interp::linear(&self.phi, &self.compressive_std_pa, phi),
        }
    }

    /// Table of the published DEM laws of [P] ([`PublishedSet::Seizinger2013`]).
    ///
    /// # Panics
    /// If `phi_grid` is empty, not strictly increasing, or leaves (0, 1); use
    /// [`Self::from_published_set`] for a `Result`.
    pub fn from_published_laws(phi_grid: &[f64]) -> Self {
        Self::from_published_set(phi_grid, PublishedSet::Seizinger2013)
            .unwrap_or_else(|e| panic!("from_published_laws: {e}"))
    }

    /// Table of a published law set.
    pub fn from_published_set(phi_grid: &[f64], set: PublishedSet) -> Result<Self> {
        let [t, s, c] = set.laws();
        Self::build(
            phi_grid,
            [
                ColumnSource::Published(t),
                ColumnSource::Published(s),
                ColumnSource::Published(c),
            ],
            None,
        )
    }

    /// Build a table on `phi_grid` with each column (tensile, shear,
    /// compressive) from a fit, a raw strength table or a published law.
    pub fn build(
        phi_grid: &[f64],
        sources: [ColumnSource<'_>; 3],
        profile: Option<String>,
    ) -> Result<Self> {
        check_grid(phi_grid)?;
        let mut provenance = Provenance {
            created_by: concat!("dustcal-calibration ", env!("CARGO_PKG_VERSION")).into(),
            profile,
            ..Default::default()
        };
        let mut values: Vec<(Vec<f64>, Vec<f64>)> = Vec::new();
        for (q, src) in Quantity::ALL.into_iter().zip(sources) {
            let (lo, hi) = (phi_grid[0], phi_grid[phi_grid.len() - 1]);
            let (v, e, col) = match src {
                ColumnSource::Fit(f) => {
                    if lo
                        < f.phi_range.phi_min.max(
                            f.residuals
                                .iter()
                                .map(|r| r.phi)
                                .fold(f64::INFINITY, f64::min),
                        )
                        || hi > f.residuals.iter().map(|r| r.phi).fold(0.0, f64::max)
                    {
                        provenance.notes.push(format!(
                            "{}: the {} fit is extrapolated outside its data ({} points)",
                            q.name(),
                            f.model.name(),
                            f.points
                        ));
                    }
                    let v: Vec<f64> = phi_grid.iter().map(|&p| f.eval(p)).collect();
                    let e: Vec<f64> = phi_grid.iter().map(|&p| f.eval_std(p)).collect();
                    if let Some(i) = v.iter().position(|x| !(x.is_finite() && *x > 0.0)) {
                        return Err(CalibrationError::InvalidArgument(format!(
                            "{}: the {} fit gives {} at phi = {}; choose a grid inside the model's domain",
                            q.name(),
                            f.model.name(),
                            v[i],
                            phi_grid[i]
                        )));
                    }
                    let col = ColumnProvenance {
                        quantity: q,
                        method: "fit".into(),
                        files: vec![f.source.clone()],
                        runs: f.runs,
                        fit: Some(f.into()),
                        law: None,
                        phi_measured: f.residuals.iter().map(|r| r.phi).fold(None, |acc, p| {
                            Some(match acc {
                                None => [p, p],
                                Some([a, b]) => [f64::min(a, p), f64::max(b, p)],
                            })
                        }),
                    };
                    (v, e, col)
                }
                ColumnSource::Raw(t) => {
                    t.require_positive("log-linear interpolation")?;
                    let (xs, ys, es) = merged_rows(t);
                    if xs.is_empty() {
                        return Err(CalibrationError::InvalidArgument(format!(
                            "{}: strength table {} has no rows",
                            q.name(),
                            t.source
                        )));
                    }
                    if lo < xs[0] || hi > xs[xs.len() - 1] {
                        provenance.notes.push(format!(
                            "{}: grid {lo}..{hi} exceeds the data {}..{}; values are held constant outside",
                            q.name(),
                            xs[0],
                            xs[xs.len() - 1]
                        ));
                    }
                    let v = phi_grid
                        .iter()
                        .map(|&p| interp::log_linear(&xs, &ys, p))
                        .collect();
                    let e = phi_grid
                        .iter()
                        .map(|&p| interp::linear(&xs, &es, p))
                        .collect();
                    let col = ColumnProvenance {
                        quantity: q,
                        method: "raw".into(),
                        files: vec![t.source.clone()],
                        runs: t.total_runs(),
                        fit: None,
                        law: None,
                        phi_measured: Some([xs[0], xs[xs.len() - 1]]),
                    };
                    (v, e, col)
                }
                ColumnSource::Published(law) => {
                    let r = law.valid_range();
                    if lo < r.phi_min || hi > r.phi_max {
                        provenance.notes.push(format!(
                            "{}: grid {lo}..{hi} exceeds the valid range {}..{} of {}",
                            q.name(),
                            r.phi_min,
                            r.phi_max,
                            law.name()
                        ));
                    }
                    let v = phi_grid.iter().map(|&p| law.eval_pa(p)).collect();
                    let col = ColumnProvenance {
                        quantity: q,
                        method: "published".into(),
                        files: vec![],
                        runs: 0,
                        fit: None,
                        law: Some(law.name().into()),
                        phi_measured: None,
                    };
                    (v, vec![0.0; phi_grid.len()], col)
                }
            };
            provenance.columns.push(col);
            values.push((v, e));
        }
        let mut it = values.into_iter();
        let (tensile_pa, tensile_std_pa) = it.next().expect("3 columns");
        let (shear_pa, shear_std_pa) = it.next().expect("3 columns");
        let (compressive_pa, compressive_std_pa) = it.next().expect("3 columns");
        let table = Self {
            format_version: FORMAT_VERSION,
            phi: phi_grid.to_vec(),
            tensile_pa,
            shear_pa,
            compressive_pa,
            tensile_std_pa,
            shear_std_pa,
            compressive_std_pa,
            provenance,
        };
        table.validate("<new table>")?;
        Ok(table)
    }

    /// Read a material table; CSV or JSON chosen by the extension (`.csv`, `.json`).
    ///
    /// A CSV of format 2 takes its format version and provenance from the sidecar
    /// `<stem>.meta.json` beside it ([`dustcal_persist::sidecar_path`]); without a
    /// sidecar (a table made by hand or exported from pandas) it reads with an empty
    /// provenance. A format-1 CSV (with its `#` comment header) ignores any sidecar.
    /// The table comes back at [`FORMAT_VERSION`], whatever version the file had.
    pub fn read(path: &Path) -> Result<Self> {
        let file = path.display().to_string();
        let ext = extension(path)?;
        let text = fs::read_to_string(path).map_err(|e| CalibrationError::io(path, e))?;
        let table = match ext.as_str() {
            "json" => {
                let mut t =
                    serde_json::from_str::<Self>(&text).map_err(|e| CalibrationError::Json {
                        file: file.clone(),
                        message: e.to_string(),
                    })?;
                if !(OLDEST_FORMAT_VERSION..=FORMAT_VERSION).contains(&t.format_version) {
                    return Err(unsupported_version(&file, t.format_version));
                }
                t.format_version = FORMAT_VERSION;
                t
            }
            _ => {
                let (mut t, commented) = Self::parse_csv_text(&text, &file)?;
                if !commented && let Some(provenance) = read_sidecar(path)? {
                    t.provenance = provenance;
                }
                t
            }
        };
        table.validate(&file)?;
        Ok(table)
    }

    /// Parse the CSV form alone, without a sidecar: format 2 (header row first, see
    /// [`Self::to_csv_string`]) with an empty provenance, or format 1 with the
    /// provenance of its comment header. Columns are found by name (order free, extra
    /// columns ignored); lines starting with `#` are skipped.
    pub fn parse_csv(text: &str, file: &str) -> Result<Self> {
        Self::parse_csv_text(text, file).map(|(t, _)| t)
    }

    /// [`Self::parse_csv`], and whether the text had the format-1 comment header.
    fn parse_csv_text(text: &str, file: &str) -> Result<(Self, bool)> {
        let mut version = None;
        let mut provenance = None;
        let mut commented = false;
        for line in text.lines().filter(|l| l.trim_start().starts_with('#')) {
            if let Some(rest) = line.strip_prefix(CSV_MAGIC) {
                commented = true;
                version = rest
                    .trim()
                    .strip_prefix("format_version=")
                    .and_then(|v| v.trim().parse::<u32>().ok());
            } else if let Some(json) = line.strip_prefix(PROVENANCE_PREFIX) {
                provenance = Some(serde_json::from_str::<Provenance>(json).map_err(|e| {
                    CalibrationError::Json {
                        file: file.into(),
                        message: format!("provenance line: {e}"),
                    }
                })?);
            }
        }
        if commented {
            match version {
                Some(OLDEST_FORMAT_VERSION) => {}
                Some(v) => return Err(unsupported_version(file, v)),
                None => {
                    return Err(bad_table(
                        file,
                        format!(
                            "the comment line `{CSV_MAGIC}` lacks `format_version=1`; \
                             remove the `#` lines to read the file as a plain CSV (format_version {FORMAT_VERSION})"
                        ),
                    ));
                }
            }
        }
        let csv_text = CommentFreeCsv::new(text);
        let mut rdr = csv_text.reader();
        let csv_err = |e: csv::Error| CalibrationError::Csv {
            file: file.into(),
            line: e.position().map(|p| csv_text.original_line(p.line())),
            message: e.to_string(),
        };
        let headers = rdr.headers().map_err(csv_err)?.clone();
        let idx: Vec<usize> = CSV_COLUMNS
            .iter()
            .map(|c| {
                headers.iter().position(|h| h == *c).ok_or_else(|| {
                    bad_table(
                        file,
                        format!(
                            "missing column `{c}` (header has: {}); a material table's first line is the header {}; \
                             make one from strength tables with `dustcal table`",
                            headers.iter().collect::<Vec<_>>().join(","),
                            CSV_COLUMNS.join(",")
                        ),
                    )
                })
            })
            .collect::<Result<_>>()?;
        let mut cols: Vec<Vec<f64>> = vec![Vec::new(); CSV_COLUMNS.len()];
        for rec in rdr.records() {
            let rec = rec.map_err(csv_err)?;
            let line = rec
                .position()
                .map_or(0, |p| csv_text.original_line(p.line()));
            for (c, &i) in idx.iter().enumerate() {
                let cell = rec.get(i).unwrap_or("");
                let v: f64 = cell.parse().map_err(|_| {
                    CalibrationError::BadValue(Box::new(CellError {
                        file: file.into(),
                        line,
                        column: CSV_COLUMNS[c].into(),
                        value: cell.into(),
                        problem: "not a number".into(),
                        fix: "material tables hold decimal numbers only".into(),
                    }))
                })?;
                cols[c].push(v);
            }
        }
        let mut it = cols.into_iter();
        let mut next = || it.next().expect("7 columns");
        let (phi, t, ts, s, ss, c, cs) = (next(), next(), next(), next(), next(), next(), next());
        let table = Self {
            format_version: FORMAT_VERSION,
            phi,
            tensile_pa: t,
            tensile_std_pa: ts,
            shear_pa: s,
            shear_std_pa: ss,
            compressive_pa: c,
            compressive_std_pa: cs,
            provenance: provenance.unwrap_or_default(),
        };
        Ok((table, commented))
    }

    /// The table as a [`dustcal_persist::Table`]: the columns of [`CSV_COLUMNS`], cells
    /// in Rust's shortest round-trip formatting (reading back is exact), the sidecar's
    /// description lines and its keys `format_version`, `kind` (`material`), `profile`,
    /// `dustcal_version`, `interpolation` and `provenance`.
    fn persist_table(&self) -> Result<dustcal_persist::Table> {
        let provenance =
            serde_json::to_value(&self.provenance).map_err(|e| CalibrationError::Json {
                file: "<table>".into(),
                message: e.to_string(),
            })?;
        let mut t = dustcal_persist::Table::new(&CSV_COLUMNS);
        for i in 0..self.phi.len() {
            t.push(self.columns().iter().map(|c| format!("{}", c[i])).collect());
        }
        t.describe(
            "dustcal material table: tensile, shear and compressive strength on a filling-factor grid, for the SPH solver",
        );
        t.describe("units: phi dimensionless (filling factor); all other columns in Pa");
        t.describe("*_std_Pa: 1-sigma uncertainty of the mean strength (0 = unknown)");
        t.describe(format!("interpolation: {INTERPOLATION}"));
        if let Some(p) = &self.provenance.profile {
            t.describe(format!("profile: {p}"));
        }
        // Where each column came from, for a reader of the file (`provenance` is the record).
        for c in &self.provenance.columns {
            let from = match (&c.fit, &c.law) {
                (Some(f), _) => format!(
                    "{} fit of {} ({} points, {} runs)",
                    f.model,
                    c.files.join(", "),
                    f.points,
                    c.runs
                ),
                (None, Some(l)) => format!("published law {l}"),
                (None, None) => format!("raw rows of {}", c.files.join(", ")),
            };
            let range = match c.phi_measured {
                Some([a, b]) => format!("; measured over phi {a:.3}-{b:.3}"),
                None => String::new(),
            };
            t.describe(format!("{}: {from}{range}", c.quantity.name()));
        }
        for n in &self.provenance.notes {
            t.describe(format!("note: {n}"));
        }
        t.meta
            .insert("format_version".into(), json!(FORMAT_VERSION));
        t.meta.insert("kind".into(), json!("material"));
        t.meta
            .insert("profile".into(), json!(self.provenance.profile));
        t.meta
            .insert("dustcal_version".into(), json!(env!("CARGO_PKG_VERSION")));
        t.meta.insert("interpolation".into(), json!(INTERPOLATION));
        t.meta.insert("provenance".into(), provenance);
        Ok(t)
    }

    /// The CSV form: the header row of [`CSV_COLUMNS`], then one row per φ, nothing
    /// else. Numbers use Rust's shortest round-trip formatting, so reading back is exact.
    pub fn to_csv_string(&self) -> Result<String> {
        let bytes = self
            .persist_table()?
            .to_csv()
            .map_err(|e| CalibrationError::io("<table>", e))?;
        String::from_utf8(bytes).map_err(|e| CalibrationError::InvalidArgument(e.to_string()))
    }

    /// The sidecar of the CSV form written as `file_name`: `sidecar_version`, `file`,
    /// `description`, `columns` (`name`, `unit`), `rows`, `format_version`, `kind`,
    /// `profile`, `dustcal_version`, `interpolation` and `provenance` (the JSON of
    /// [`Provenance`], the record read back).
    pub fn sidecar(&self, file_name: &str) -> Result<Value> {
        Ok(self.persist_table()?.sidecar(file_name))
    }

    /// Write the CSV form and its sidecar `<stem>.meta.json`, both atomically (the
    /// sidecar first, so that a table on disk always has its provenance).
    pub fn write_csv(&self, path: &Path) -> Result<()> {
        let t = self.persist_table()?;
        let name = file_name(path)?;
        let side = sidecar_path(path);
        let json =
            serde_json::to_vec_pretty(&t.sidecar(&name)).map_err(|e| CalibrationError::Json {
                file: side.display().to_string(),
                message: e.to_string(),
            })?;
        write_atomic(&side, &json)?;
        let csv = t.to_csv().map_err(|e| CalibrationError::io(path, e))?;
        write_atomic(path, &csv)
    }

    /// Write the JSON form atomically (at [`FORMAT_VERSION`]).
    pub fn write_json(&self, path: &Path) -> Result<()> {
        let current = Self {
            format_version: FORMAT_VERSION,
            ..self.clone()
        };
        let json = serde_json::to_string_pretty(&current).map_err(|e| CalibrationError::Json {
            file: path.display().to_string(),
            message: e.to_string(),
        })?;
        write_atomic(path, (json + "\n").as_bytes())
    }

    /// Write CSV (with its sidecar) or JSON chosen by the extension of `path`.
    pub fn write(&self, path: &Path) -> Result<()> {
        match extension(path)?.as_str() {
            "json" => self.write_json(path),
            _ => self.write_csv(path),
        }
    }
}

/// The sidecar of a CSV material table: `dir/<stem>.meta.json` for `dir/<stem>.csv`.
pub fn sidecar_path(csv: &Path) -> std::path::PathBuf {
    dustcal_persist::sidecar_path(csv)
}

/// The error for a format version this dustcal does not read.
fn unsupported_version(file: &str, v: u32) -> CalibrationError {
    bad_table(
        file,
        format!(
            "format_version {v} is not supported (this dustcal reads format_version \
             {OLDEST_FORMAT_VERSION} to {FORMAT_VERSION}); write the table again with this \
             dustcal (`dustcal table ... --out FILE`)"
        ),
    )
}

/// The provenance in the sidecar of the CSV table `csv`; `None` when there is no sidecar.
/// The sidecar must state a `format_version` this dustcal reads.
fn read_sidecar(csv: &Path) -> Result<Option<Provenance>> {
    let path = sidecar_path(csv);
    let text = match fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(CalibrationError::io(&path, e)),
    };
    let file = path.display().to_string();
    let json_err = |message: String| CalibrationError::Json {
        file: file.clone(),
        message,
    };
    let v: Value = serde_json::from_str(&text).map_err(|e| json_err(e.to_string()))?;
    let Some(m) = v.as_object() else {
        return Err(json_err("a table sidecar is a JSON object".into()));
    };
    let remedy = format!(
        "write the table again with this dustcal (`dustcal table ... --out FILE.csv`), or delete \
         {file} to read {} without its provenance",
        csv.display()
    );
    if let Some(sv) = m.get("sidecar_version") {
        match sv.as_u64() {
            Some(n) if n <= u64::from(dustcal_persist::table::SIDECAR_VERSION) => {}
            _ => {
                return Err(bad_table(
                    &file,
                    format!(
                        "sidecar_version {sv} is not supported (this dustcal reads {}); {remedy}",
                        dustcal_persist::table::SIDECAR_VERSION
                    ),
                ));
            }
        }
    }
    match m.get("format_version") {
        Some(fv) if fv.as_u64() == Some(u64::from(FORMAT_VERSION)) => {}
        Some(fv) => {
            return Err(bad_table(
                &file,
                format!(
                    "format_version {fv} is not supported (a material-table sidecar has \
                     \"format_version\": {FORMAT_VERSION}); {remedy}"
                ),
            ));
        }
        None => {
            return Err(bad_table(
                &file,
                format!(
                    "no format_version (a material-table sidecar has \"format_version\": {FORMAT_VERSION}); {remedy}"
                ),
            ));
        }
    }
    match m.get("provenance") {
        None | Some(Value::Null) => Ok(Some(Provenance::default())),
        Some(p) => serde_json::from_value::<Provenance>(p.clone())
            .map(Some)
            .map_err(|e| json_err(format!("provenance: {e}"))),
    }
}

/// The file name of `path`, for the sidecar's `file`.
fn file_name(path: &Path) -> Result<String> {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| {
            CalibrationError::InvalidArgument(format!("{}: not a file path", path.display()))
        })
}

/// Lower-case extension, `csv` or `json`; an error otherwise.
fn extension(path: &Path) -> Result<String> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "csv" | "json" => Ok(ext),
        _ => Err(CalibrationError::InvalidArgument(format!(
            "{}: material tables end in .csv or .json",
            path.display()
        ))),
    }
}
