//! Checks the report of the CI-sized calibration (`.ci/run` runs `dustcal calibrate --profile
//! ci --out out/ci`, then this test with `DUSTCAL_CI_REPORT=out/ci`): every figure the report
//! shows is written, the fits behind the material table are finite with uncertainties, every
//! measured T and S lies within a factor 2 of the paper's law for its cake type at its φ
//! (Seizinger et al. 2013: T_BAM = 11.2 φ^1.88, T_SC = 13.4 φ^1.62, S = 21.7 φ^2.65 kPa), and
//! the SPH comparison ran on this calibration's own material table; every CSV it wrote reads
//! as pandas reads it (header row first, no comment lines, every row as wide as the header)
//! and agrees with its sidecar.

use std::path::{Path, PathBuf};

use dustcal_calibration::data::StrengthTable;
use dustcal_calibration::laws;
use serde_json::Value;

fn dir() -> PathBuf {
    PathBuf::from(std::env::var("DUSTCAL_CI_REPORT").expect(
        "set DUSTCAL_CI_REPORT to a directory written by `dustcal calibrate --profile ci` (see .ci/run)",
    ))
}

fn json(p: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())))
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
#[ignore = "checks the ci profile's report; .ci/run runs it after `dustcal calibrate --profile ci`"]
fn ci_report_has_its_figures_fits_strengths_and_sph_comparison() {
    let d = dir();
    let report = std::fs::read_to_string(d.join("REPORT.md")).expect("REPORT.md is written");

    // Every figure the report links is there as PNG (a real PNG of some size), SVG and CSV.
    let figs: Vec<&str> = report
        .match_indices("](figures/")
        .filter_map(|(i, _)| {
            let rest = &report[i + 10..];
            rest[..rest.find(')')?].strip_suffix(".png")
        })
        .collect();
    for must in [
        "tensile-fit",
        "shear-fit",
        "sph-strengths",
        "sph-comparison",
        "phi-nc",
    ] {
        assert!(
            figs.contains(&must),
            "REPORT.md shows no figure {must}: {figs:?}"
        );
    }
    for f in &figs {
        let png = std::fs::read(d.join("figures").join(format!("{f}.png"))).expect("png");
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{f}.png is not a PNG");
        assert!(
            png.len() > 10_000,
            "{f}.png is nearly empty ({} bytes)",
            png.len()
        );
        let svg = std::fs::read_to_string(d.join("figures").join(format!("{f}.svg"))).expect("svg");
        assert!(svg.contains("<svg") && svg.contains("</svg>"), "{f}.svg");
        let csv = std::fs::read_to_string(d.join("figures").join(format!("{f}.csv"))).expect("csv");
        assert!(csv.lines().count() > 2, "{f}.csv holds no data");
    }

    // The fits behind the material table: finite parameters with finite, positive errors.
    for fit in ["T", "S", "Sigma"] {
        let v = json(&d.join("fits").join(format!("{fit}.json")));
        for (k, p) in v["params"].as_object().expect("params") {
            let p = p.as_f64().expect("number");
            let e = v["stderr"][k].as_f64().expect("stderr");
            assert!(p.is_finite(), "{fit}.{k} = {p}");
            assert!(
                e.is_finite() && e > 0.0,
                "{fit}.{k} has no uncertainty: {e}"
            );
        }
    }

    // Each measured point within a factor 2 of the paper's law for its cake type.
    let check = |file: &str, law: fn(f64) -> f64, what: &str| {
        let t = StrengthTable::read_csv(&d.join("sweeps").join(file)).expect(file);
        assert!(!t.points.is_empty(), "{file} has no rows");
        for p in &t.points {
            let r = p.strength_pa / law(p.phi);
            assert!(
                (0.5..=2.0).contains(&r),
                "{file}: {what} at φ = {:.3} is {:.0} Pa, {r:.2} × the paper's law",
                p.phi,
                p.strength_pa
            );
        }
    };
    check("tensile-bam/tensile.csv", laws::tensile_md_bam_pa, "T_BAM");
    check("tensile-sc/tensile.csv", laws::tensile_md_sc_pa, "T_SC");
    check("shear/shear.csv", laws::shear_md_pa, "S");

    // The SPH comparison: models B, C, D ran on this run's material table.
    let cmp = std::fs::read_to_string(d.join("sph").join("comparison.csv")).expect("comparison");
    let own = d.join("material.csv");
    for m in ["B", "C", "D"] {
        let row = cmp
            .lines()
            .find(|l| l.contains(&format!(",table,{m},")))
            .unwrap_or_else(|| panic!("no table-driven model {m} in the SPH comparison"));
        let dir = row.split(',').nth(5).expect("dir column");
        let s = json(&d.join(dir).join("summary.json"));
        let src = s["strength_source"].as_str().expect("strength_source");
        assert_eq!(
            Path::new(src),
            own.as_path(),
            "model {m} read {src}, not this calibration's table"
        );
    }
}

/// Every CSV of the calibration, read with the `csv` crate as `pandas.read_csv` reads a file
/// with no options: the first line is the header (no `#` line anywhere), every record has
/// the header's width, and the sidecar `<stem>.meta.json` (where there is one) names the
/// same columns and row count.
#[test]
#[ignore = "checks the ci profile's outputs; .ci/run runs it after `dustcal calibrate --profile ci`"]
fn every_csv_reads_with_no_options_and_matches_its_sidecar() {
    fn csvs(d: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                csvs(&p, out);
            } else if p.extension().is_some_and(|x| x == "csv") {
                out.push(p);
            }
        }
    }
    let mut files = Vec::new();
    csvs(&dir(), &mut files);
    let mut kinds = std::collections::BTreeSet::new();
    for p in &files {
        let text = std::fs::read_to_string(p).unwrap();
        assert!(
            !text.lines().any(|l| l.starts_with('#')),
            "{}: a comment line",
            p.display()
        );
        let mut r = csv::ReaderBuilder::new()
            .has_headers(true)
            .from_reader(text.as_bytes());
        let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
        assert!(
            header.iter().all(|h| !h.is_empty() && !h.contains('[')),
            "{}: header {header:?}",
            p.display()
        );
        let rows = r
            .records()
            .map(|rec| {
                let rec = rec.unwrap_or_else(|e| panic!("{}: {e}", p.display()));
                assert_eq!(rec.len(), header.len(), "{}", p.display());
            })
            .count();
        let side = dustcal_persist::sidecar_path(p);
        if side.exists() {
            let m = json(&side);
            let names: Vec<&str> = m["columns"]
                .as_array()
                .unwrap()
                .iter()
                .map(|c| c["name"].as_str().unwrap())
                .collect();
            assert_eq!(names, header, "{}", side.display());
            assert_eq!(m["rows"].as_u64(), Some(rows as u64), "{}", side.display());
        }
        kinds.insert(p.file_name().unwrap().to_string_lossy().to_string());
    }
    for must in [
        "runs.csv",
        "tensile.csv",
        "shear.csv",
        "compression.csv",
        "material.csv",
        "phi_nc.csv",
        "fits.csv",
        "comparison.csv",
    ] {
        assert!(kinds.contains(must), "no {must} among {kinds:?}");
    }
}
