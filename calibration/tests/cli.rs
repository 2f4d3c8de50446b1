//! The `fit` and `table` commands, parsed as the `dustcal` binary parses them.

use std::path::PathBuf;

use clap::Parser;
use dustcal_calibration::MaterialTable;
use dustcal_calibration::cli::{FitArgs, TableArgs, run_fit, run_table};
use dustcal_calibration::laws;

#[derive(Parser)]
enum Cmd {
    Fit(FitArgs),
    Table(TableArgs),
}

fn run(args: &[&str]) -> anyhow::Result<()> {
    match Cmd::try_parse_from(std::iter::once("dustcal").chain(args.iter().copied()))? {
        Cmd::Fit(a) => run_fit(&a),
        Cmd::Table(a) => run_table(&a),
    }
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dustcal-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A sweep-style table: SC rows on T_SC, BAM rows on T_BAM, plus rows above 0.5
/// that do not follow either law.
fn sweep_csv() -> String {
    let mut s = String::from(
        "# tensile sweep\nphi,phi_std,strength_Pa,strength_std_Pa,runs,n_c,method,variant\n",
    );
    for phi in [0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.55] {
        for (v, law) in [
            ("SC", laws::tensile_md_sc_pa as fn(f64) -> f64),
            ("BAM", laws::tensile_md_bam_pa),
        ] {
            let t = if phi > 0.5 { 0.5 * law(phi) } else { law(phi) };
            s += &format!("{phi},0.005,{t},{},6,4.0,pull,{v}\n", 0.05 * t);
        }
    }
    s
}

#[test]
fn fit_command_writes_json_with_named_params() {
    let dir = scratch("fit");
    let input = dir.join("tensile.csv");
    std::fs::write(&input, sweep_csv()).unwrap();
    let out = dir.join("fit.json");
    let (i, o) = (input.to_str().unwrap(), out.to_str().unwrap());
    run(&[
        "fit",
        i,
        "--variant",
        "SC",
        "--json",
        o,
        "--bootstrap",
        "200",
    ])
    .unwrap();
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(v["model"], "power");
    assert_eq!(v["points"], 7);
    let a = v["params"]["a"].as_f64().unwrap();
    let b = v["params"]["b"].as_f64().unwrap();
    assert!(
        (a / 13.4e3 - 1.0).abs() < 1e-8 && (b / 1.62 - 1.0).abs() < 1e-8,
        "{a} {b}"
    );
    assert!(v["stderr"]["a"].as_f64().unwrap() >= 0.0);
    assert!(v["chi2_red"].as_f64().unwrap() < 1e-12);
    assert_eq!(
        v["bootstrap"]["resamples"].as_u64().unwrap() + v["bootstrap"]["failed"].as_u64().unwrap(),
        200
    );

    // Combined SC + BAM: a single law between the two (the paper's T lies between too).
    run(&["fit", i, "--json", o, "--bootstrap", "0"]).unwrap();
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(v["points"], 14);
    let b = v["params"]["b"].as_f64().unwrap();
    assert!(b > 1.62 && b < 1.88, "{b}");
    assert!(v["chi2_red"].as_f64().unwrap() > 1.0); // two laws do not fit as one
    assert!(v["bootstrap"].is_null());

    // A bad model name is refused by the parser, an unknown variant by the command.
    assert!(run(&["fit", i, "--model", "spline"]).is_err());
    let e = run(&["fit", i, "--variant", "XYZ"])
        .unwrap_err()
        .to_string();
    assert!(e.contains("SC") && e.contains("BAM"), "{e}");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn table_command_builds_from_raw_fits_and_published() {
    let dir = scratch("table");
    let input = dir.join("tensile.csv");
    std::fs::write(&input, sweep_csv()).unwrap();
    let i = input.to_str().unwrap();

    let out = dir.join("pub.csv");
    run(&["table", "--published", "--out", out.to_str().unwrap()]).unwrap();
    let t = MaterialTable::read(&out).unwrap();
    // The default grid 0.12:0.58:0.01 cut to the MD fits' range φ ≤ 0.5 ([P] §4–5).
    assert_eq!(t.phi.len(), 39);
    assert!((t.phi[0] - 0.12).abs() < 1e-12 && (t.phi[38] - 0.5).abs() < 1e-9);
    assert!(t.provenance.notes.iter().all(|n| !n.contains("exceeds")));
    assert_eq!(t, MaterialTable::from_published_laws(&t.phi.clone()));
    // A grid past the laws' range is refused, naming the law, unless allowed.
    let far = dir.join("far.csv");
    let e = run(&[
        "table",
        "--published",
        "--phi-grid",
        "0.2,0.55",
        "--out",
        far.to_str().unwrap(),
    ])
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("--phi-grid") && e.contains("0.55") && e.contains("--allow-extrapolation"),
        "{e}"
    );
    assert!(!far.exists());
    run(&[
        "table",
        "--published",
        "--phi-grid",
        "0.2,0.55",
        "--allow-extrapolation",
        "--out",
        far.to_str().unwrap(),
    ])
    .unwrap();
    let t = MaterialTable::read(&far).unwrap();
    assert_eq!(t.phi, [0.2, 0.55]);
    assert!(t.provenance.notes.iter().any(|n| n.contains("exceeds")));

    let out = dir.join("fits.json");
    run(&[
        "table",
        "--tensile",
        i,
        "--variant",
        "SC",
        "--from-fits",
        "--published",
        "geretshauser2010",
        "--phi-grid",
        "0.15:0.45:0.05",
        "--profile",
        "unit",
        "--out",
        out.to_str().unwrap(),
    ])
    .unwrap();
    let t = MaterialTable::read(&out).unwrap();
    assert_eq!(t.phi.len(), 7);
    for (k, &p) in t.phi.iter().enumerate() {
        assert!((t.tensile_pa[k] / laws::tensile_md_sc_pa(p) - 1.0).abs() < 1e-8);
        assert!((t.shear_pa[k] / laws::shear_sph_pa(p) - 1.0).abs() < 1e-12);
    }
    assert_eq!(t.provenance.columns[0].method, "fit");
    assert_eq!(t.provenance.profile.as_deref(), Some("unit"));

    let out = dir.join("raw.csv");
    run(&[
        "table",
        "--tensile",
        i,
        "--shear",
        i,
        "--compression",
        i,
        "--variant",
        "BAM",
        "--phi-grid",
        "0.15,0.55",
        "--out",
        out.to_str().unwrap(),
    ])
    .unwrap();
    let t = MaterialTable::read(&out).unwrap();
    assert!(
        dir.join("raw.meta.json").exists(),
        "the sidecar beside raw.csv"
    );
    assert!((t.tensile_pa[1] / (0.5 * laws::tensile_md_bam_pa(0.55)) - 1.0).abs() < 1e-12);

    // A missing column without --published is an error naming the flag.
    let e = run(&["table", "--tensile", i, "--out", out.to_str().unwrap()])
        .unwrap_err()
        .to_string();
    assert!(e.contains("--shear"), "{e}");
    std::fs::remove_dir_all(dir).ok();
}
