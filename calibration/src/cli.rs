//! Command-line front ends `dustcal fit` and `dustcal table` (wired into the
//! `dustcal` binary by the workspace root). The only module that uses anyhow.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde_json::{Map, Value, json};

use crate::data::{PhiRange, StrengthTable};
use crate::fit::{BootstrapOptions, CovarianceScaling, FitOptions, FitResult, Weighting, fit};
use crate::laws::{PHI_1, PHI_2};
use crate::models::Model;
use crate::table::{ColumnSource, MaterialTable, PublishedSet, parse_phi_grid, write_atomic};

/// Version of the JSON written by `dustcal fit --json` (2: residual keys `observed_Pa`,
/// `fitted_Pa`; version 1 wrote `_pa`, still read).
pub const FIT_JSON_FORMAT_VERSION: u32 = 2;

/// Model names accepted on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ModelArg {
    /// S = a phi^b (a in Pa).
    Power,
    /// S = 10^(a + b phi) Pa.
    Exp,
    /// Güttler et al. 2009 compressive-strength law (p_m in Pa, delta).
    Guttler,
}

impl ModelArg {
    fn model(self, free_phi: bool) -> Model {
        match self {
            Self::Power => Model::PowerLaw,
            Self::Exp => Model::Exponential,
            Self::Guttler => Model::Guttler {
                phi_1: PHI_1,
                phi_2: PHI_2,
                free_phi,
            },
        }
    }
}

/// Published law sets on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PublishedArg {
    /// Seizinger et al. 2013 DEM fits (T = 12.6 phi^1.77 kPa, S = 21.7 phi^2.65 kPa) with Σ_SPH.
    Seizinger2013,
    /// Geretshauser et al. 2010 SPH laws (Σ_SPH, T_SPH, S_SPH).
    Geretshauser2010,
}

impl From<PublishedArg> for PublishedSet {
    fn from(p: PublishedArg) -> Self {
        match p {
            PublishedArg::Seizinger2013 => PublishedSet::Seizinger2013,
            PublishedArg::Geretshauser2010 => PublishedSet::Geretshauser2010,
        }
    }
}

/// Options shared by `fit` and `table --from-fits`.
#[derive(Debug, Clone, clap::Args)]
pub struct FitControl {
    /// Use rows with phi < PHI_MAX (the paper fits phi < 0.5).
    #[arg(long, default_value_t = 0.5)]
    pub phi_max: f64,
    /// Use rows with phi >= PHI_MIN.
    #[arg(long, default_value_t = 0.0)]
    pub phi_min: f64,
    /// Use only rows whose `variant` column equals this (e.g. SC or BAM).
    #[arg(long)]
    pub variant: Option<String>,
    /// Ordinary least squares (ignore strength_std_Pa).
    #[arg(long, conflicts_with = "relative")]
    pub unweighted: bool,
    /// Weight every row by runs/strength² (equal relative errors; ignore strength_std_Pa).
    #[arg(long)]
    pub relative: bool,
    /// Trust strength_std_Pa as absolute: do not rescale the covariance by the reduced chi².
    #[arg(long, conflicts_with = "unweighted")]
    pub absolute_sigma: bool,
    /// Bootstrap resamples for a second opinion on the uncertainties (0: none).
    #[arg(long, default_value_t = 1000)]
    pub bootstrap: usize,
    /// Seed of the bootstrap generator (ChaCha8).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

impl FitControl {
    fn options(&self) -> Result<FitOptions> {
        if self.phi_min >= self.phi_max || self.phi_min.is_nan() || self.phi_max.is_nan() {
            bail!(
                "--phi-min {} must be below --phi-max {}",
                self.phi_min,
                self.phi_max
            );
        }
        Ok(FitOptions {
            phi_range: PhiRange {
                phi_min: self.phi_min,
                phi_max: self.phi_max,
            },
            weighting: if self.unweighted {
                Weighting::Unweighted
            } else if self.relative {
                Weighting::Relative
            } else {
                Weighting::Auto
            },
            scaling: if self.absolute_sigma {
                CovarianceScaling::Absolute
            } else {
                CovarianceScaling::Scaled
            },
            bootstrap: (self.bootstrap > 0).then_some(BootstrapOptions {
                resamples: self.bootstrap,
                seed: self.seed,
                kind: None,
            }),
            ..Default::default()
        })
    }

    fn read(&self, path: &Path) -> Result<StrengthTable> {
        let t = StrengthTable::read_csv(path)?;
        Ok(match &self.variant {
            Some(v) => t.filter_variant(v)?,
            None => t,
        })
    }
}

/// `dustcal fit TABLE.csv [--model power|exp|guttler] [--phi-max 0.5] [--json OUT]`.
#[derive(Debug, Clone, clap::Args)]
pub struct FitArgs {
    /// Strength table (CSV with phi, strength_Pa, strength_std_Pa, runs).
    pub table: PathBuf,
    /// Model to fit.
    #[arg(long, value_enum, default_value_t = ModelArg::Power)]
    pub model: ModelArg,
    /// Güttler only: fit phi_1 and phi_2 too (otherwise fixed at 0.12, 0.58).
    #[arg(long)]
    pub free_phi: bool,
    /// Fit options.
    #[command(flatten)]
    pub control: FitControl,
    /// Also write the result as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// `dustcal table`: write a material table for the SPH solver.
#[derive(Debug, Clone, clap::Args)]
pub struct TableArgs {
    /// Tensile strength table (CSV).
    #[arg(long)]
    pub tensile: Option<PathBuf>,
    /// Shear strength table (CSV).
    #[arg(long)]
    pub shear: Option<PathBuf>,
    /// Compressive strength table (CSV).
    #[arg(long)]
    pub compression: Option<PathBuf>,
    /// Fit the given tables and tabulate the fits (default: log-linear interpolation of the raw rows).
    #[arg(long)]
    pub from_fits: bool,
    /// Model for the tensile fit.
    #[arg(long, value_enum, default_value_t = ModelArg::Power)]
    pub tensile_model: ModelArg,
    /// Model for the shear fit.
    #[arg(long, value_enum, default_value_t = ModelArg::Power)]
    pub shear_model: ModelArg,
    /// Model for the compressive fit.
    #[arg(long, value_enum, default_value_t = ModelArg::Guttler)]
    pub compression_model: ModelArg,
    /// Fill quantities without an input table from a published law set
    /// (alone: the whole table from that set).
    #[arg(long, value_enum, num_args = 0..=1, default_missing_value = "seizinger2013")]
    pub published: Option<PublishedArg>,
    /// Filling-factor grid: start:stop:step or a comma list (default 0.12:0.58:0.01, cut to
    /// the stated valid range of every published law the table uses).
    #[arg(long)]
    pub phi_grid: Option<String>,
    /// Allow a --phi-grid beyond the stated valid range of a published law (the law is
    /// extrapolated there; the table's notes say so).
    #[arg(long)]
    pub allow_extrapolation: bool,
    /// Profile name recorded in the provenance.
    #[arg(long)]
    pub profile: Option<String>,
    /// Output file: .csv (with its sidecar <stem>.meta.json) or .json.
    #[arg(long)]
    pub out: PathBuf,
    /// Fit options (with --from-fits; --variant also filters raw tables).
    #[command(flatten)]
    pub control: FitControl,
}

/// JSON report of a fit: `{"model", "params", "stderr", "chi2_red", "points", ...}`.
pub fn fit_report_json(r: &FitResult) -> Value {
    let named = |v: &[f64]| -> Value {
        Value::Object(
            r.names
                .iter()
                .zip(v)
                .map(|(n, x)| (n.clone(), json!(x)))
                .collect::<Map<_, _>>(),
        )
    };
    let units: Map<_, _> = r
        .names
        .iter()
        .zip(&r.units)
        .map(|(n, u)| (n.clone(), json!(u)))
        .collect();
    json!({
        "format_version": FIT_JSON_FORMAT_VERSION,
        "model": r.model.name(),
        "formula": r.model.formula(),
        "params": named(&r.params),
        "stderr": named(&r.stderr),
        "units": units,
        "covariance": r.covariance,
        "chi2": r.chi2,
        "dof": r.dof,
        "chi2_red": r.chi2_red,
        "points": r.points,
        "runs": r.runs,
        "phi_min": r.phi_range.phi_min,
        "phi_max": r.phi_range.phi_max,
        "weighting": r.weighting,
        "covariance_scaling": r.scaling,
        "converged": r.converged,
        "start": named(&r.start),
        "bootstrap": r.bootstrap.as_ref().map(|b| json!({
            "kind": b.kind,
            "seed": b.seed,
            "resamples": b.resamples,
            "failed": b.failed,
            "std": named(&b.std),
            "p16": named(&b.p16),
            "p84": named(&b.p84),
        })),
        "residuals": r.residuals,
        "source": r.source,
    })
}

/// The weighting as the options name it.
fn weighting_name(w: Weighting) -> &'static str {
    match w {
        Weighting::Auto => "automatic",
        Weighting::InverseVariance => "inverse-variance",
        Weighting::Unweighted => "equal (--unweighted)",
        Weighting::Relative => "equal relative (--relative)",
    }
}

/// Human-readable summary of a fit.
pub fn fit_report_text(r: &FitResult) -> String {
    let mut s = format!(
        "{}: {}  ({} points, {} runs, {} <= phi < {}, {} weights)\n",
        r.source,
        r.model.formula(),
        r.points,
        r.runs,
        r.phi_range.phi_min,
        r.phi_range.phi_max,
        weighting_name(r.weighting)
    );
    for (k, name) in r.names.iter().enumerate() {
        // "1" is the SI unit of a pure number: printed as nothing.
        let unit = if r.units[k] == "1" {
            ""
        } else {
            r.units[k].as_str()
        };
        s += &format!(
            "  {name:>6} = {:.6e} ± {:.3e} {unit}",
            r.params[k], r.stderr[k]
        );
        if let Some(b) = &r.bootstrap {
            s += &format!(
                "   (bootstrap ± {:.3e}, 68% [{:.6e}, {:.6e}])",
                b.std[k], b.p16[k], b.p84[k]
            );
        }
        s.push('\n');
    }
    s += &format!(
        "  chi2 = {:.4}, dof = {}, chi2_red = {:.4}{}\n",
        r.chi2,
        r.dof,
        r.chi2_red,
        if r.converged {
            ""
        } else {
            "  (solver hit its iteration cap)"
        }
    );
    s
}

/// Run `dustcal fit`.
pub fn run_fit(args: &FitArgs) -> Result<()> {
    let opts = args.control.options()?;
    let table = args.control.read(&args.table)?;
    let model = args.model.model(args.free_phi);
    let r =
        fit(&table, &model, &opts).with_context(|| format!("fitting {}", args.table.display()))?;
    print!("{}", fit_report_text(&r));
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&fit_report_json(&r))? + "\n";
        write_atomic(path, text.as_bytes())?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// The grid of `dustcal table`: `spec` as given, or the default cut to the valid range of
/// every published law in `used`; a given grid beyond such a range is refused unless
/// `allow_extrapolation`.
fn published_grid(
    spec: Option<&str>,
    used: &[crate::laws::PublishedLaw],
    allow_extrapolation: bool,
) -> Result<Vec<f64>> {
    const DEFAULT: &str = "0.12:0.58:0.01";
    // Grid values from start + k·step carry rounding of ~1e-16.
    const SLACK: f64 = 1e-9;
    let lo = used
        .iter()
        .map(|l| l.valid_range().phi_min)
        .fold(f64::NEG_INFINITY, f64::max);
    let hi = used
        .iter()
        .map(|l| l.valid_range().phi_max)
        .fold(f64::INFINITY, f64::min);
    let inside = |p: f64| p >= lo - SLACK && p <= hi + SLACK;
    match spec {
        None => {
            let grid: Vec<f64> = parse_phi_grid(DEFAULT)?
                .into_iter()
                .filter(|&p| inside(p))
                .collect();
            if grid.is_empty() {
                bail!(
                    "the published laws' valid ranges do not overlap on the default grid {DEFAULT}: give --phi-grid and --allow-extrapolation"
                );
            }
            Ok(grid)
        }
        Some(spec) => {
            let grid = parse_phi_grid(spec)?;
            if !allow_extrapolation && let Some(&p) = grid.iter().find(|&&p| !inside(p)) {
                let names: Vec<String> = used
                    .iter()
                    .filter(|l| !l.valid_range().contains(p))
                    .map(|l| {
                        let r = l.valid_range();
                        format!("{} (valid for phi {}..{})", l.name(), r.phi_min, r.phi_max)
                    })
                    .collect();
                bail!(
                    "--phi-grid {spec}: phi = {p} lies outside the stated range of {}; keep the grid inside, or pass --allow-extrapolation to extrapolate the law there",
                    names.join(", ")
                );
            }
            Ok(grid)
        }
    }
}

/// Run `dustcal table`.
pub fn run_table(args: &TableArgs) -> Result<()> {
    let opts = args.control.options()?;
    let inputs = [
        ("tensile", &args.tensile, args.tensile_model),
        ("shear", &args.shear, args.shear_model),
        ("compression", &args.compression, args.compression_model),
    ];
    if inputs.iter().all(|(_, p, _)| p.is_none()) && args.published.is_none() {
        bail!("no inputs: give --tensile/--shear/--compression tables, --published, or both");
    }
    let published: PublishedSet = args.published.unwrap_or(PublishedArg::Seizinger2013).into();
    let laws = published.laws();
    let used: Vec<_> = inputs
        .iter()
        .zip(laws)
        .filter(|((_, p, _), _)| p.is_none())
        .map(|(_, l)| l)
        .collect();
    let grid = published_grid(args.phi_grid.as_deref(), &used, args.allow_extrapolation)?;
    // Read and (optionally) fit every input first; ColumnSource borrows them.
    let mut tables = Vec::new();
    let mut fits = Vec::new();
    for (name, path, model) in inputs {
        let Some(path) = path else {
            if args.published.is_none() {
                bail!("no source for the {name} column: give --{name} TABLE.csv or --published");
            }
            tables.push(None);
            fits.push(None);
            continue;
        };
        let t = args.control.read(path)?;
        if args.from_fits {
            let r = fit(&t, &model.model(false), &opts)
                .with_context(|| format!("fitting the {name} table {}", path.display()))?;
            print!("{}", fit_report_text(&r));
            fits.push(Some(r));
        } else {
            fits.push(None);
        }
        tables.push(Some(t));
    }
    let column = |i: usize| match (&fits[i], &tables[i]) {
        (Some(f), _) => ColumnSource::Fit(f),
        (None, Some(t)) => ColumnSource::Raw(t),
        (None, None) => ColumnSource::Published(laws[i]),
    };
    let table = MaterialTable::build(
        &grid,
        [column(0), column(1), column(2)],
        args.profile.clone(),
    )?;
    table.write(&args.out)?;
    for c in &table.provenance.columns {
        let from = match (&c.fit, &c.law) {
            (Some(f), _) => format!("fit ({}) of {}", f.model, c.files.join(", ")),
            (None, Some(l)) => format!("published law {l}"),
            (None, None) => format!("raw rows of {}", c.files.join(", ")),
        };
        println!("  {:<11} <- {from}", c.quantity.name());
    }
    for n in &table.provenance.notes {
        println!("  note: {n}");
    }
    let sidecar = if args
        .out
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"))
    {
        format!(" and {}", crate::table::sidecar_path(&args.out).display())
    } else {
        String::new()
    };
    println!(
        "wrote {}{sidecar} ({} rows, phi {} .. {})",
        args.out.display(),
        grid.len(),
        grid[0],
        grid[grid.len() - 1]
    );
    Ok(())
}
