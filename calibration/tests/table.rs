//! Material tables: round trips, interpolation, builders, validation.

use std::path::PathBuf;

use dustcal_calibration::fit::FitOptions;
use dustcal_calibration::laws::{self, PublishedLaw};
use dustcal_calibration::table::{
    ColumnSource, FORMAT_VERSION, MaterialTable, PublishedSet, parse_phi_grid,
};
use dustcal_calibration::{Model, StrengthPoint, StrengthTable, fit};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dustcal-cal-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn csv_and_json_round_trip_exactly() {
    let grid = parse_phi_grid("0.12:0.58:0.01").unwrap();
    assert_eq!(grid.len(), 47);
    assert_eq!(grid[18], 0.3);
    let mut t = MaterialTable::from_published_laws(&grid);
    t.tensile_std_pa[3] = 1.0 / 3.0; // a value that needs all 17 digits
    t.provenance.profile = Some("cake \"40x40x50\", v2".into());
    let dir = scratch("roundtrip");
    for name in ["m.csv", "m.json"] {
        let path = dir.join(name);
        t.write(&path).unwrap();
        let back = MaterialTable::read(&path).unwrap();
        assert_eq!(back, t, "{name}");
        // No temporary file left behind.
        let leftovers: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().contains(".tmp"))
            .collect();
        assert!(leftovers.is_empty());
    }
    let text = std::fs::read_to_string(dir.join("m.csv")).unwrap();
    let first = text.lines().next().unwrap();
    assert_eq!(
        first,
        format!("# dustcal material table format_version={FORMAT_VERSION}")
    );
    assert!(text.contains("all other columns in Pa"));
    assert!(text.contains(
        "\nphi,tensile_Pa,tensile_std_Pa,shear_Pa,shear_std_Pa,compressive_Pa,compressive_std_Pa\n"
    ));
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn interpolation_exact_at_nodes_and_log_linear_between() {
    let grid = [0.15, 0.2, 0.3, 0.45];
    let t = MaterialTable::from_published_laws(&grid);
    for (i, &p) in grid.iter().enumerate() {
        let s = t.strengths_at(p);
        assert_eq!(s.tensile_pa, t.tensile_pa[i]);
        assert_eq!(s.shear_pa, t.shear_pa[i]);
        assert_eq!(s.compressive_pa, t.compressive_pa[i]);
    }
    // Between nodes: the geometric interpolation y0^(1−t) y1^t.
    let (p0, p1) = (0.2, 0.3);
    let x = 0.2 + 0.25 * (p1 - p0);
    let want = laws::tensile_md_all_pa(p0).powf(0.75) * laws::tensile_md_all_pa(p1).powf(0.25);
    assert!(rel(t.strengths_at(x).tensile_pa, want) < 1e-12);
    // Midpoint = geometric mean, which lies below the arithmetic mean.
    let mid = t.strengths_at(0.25).shear_pa;
    assert!(rel(mid, (t.shear_pa[1] * t.shear_pa[2]).sqrt()) < 1e-12);
    assert!(mid < 0.5 * (t.shear_pa[1] + t.shear_pa[2]));
    // An exponential law (T_SPH) is reproduced exactly between nodes.
    let g = MaterialTable::from_published_set(&grid, PublishedSet::Geretshauser2010).unwrap();
    for x in [0.16, 0.27, 0.41] {
        assert!(rel(g.strengths_at(x).tensile_pa, laws::tensile_sph_pa(x)) < 1e-12);
    }
    // Clamped at the ends.
    assert_eq!(t.strengths_at(0.01), t.strengths_at(0.15));
    assert_eq!(t.strengths_at(0.99), t.strengths_at(0.45));
}

#[test]
fn table_from_raw_rows_and_from_fits() {
    let law = |p: f64| 21.7e3 * p.powf(2.65);
    let pts: Vec<StrengthPoint> = [0.15, 0.2, 0.3, 0.4, 0.45]
        .iter()
        .enumerate()
        .map(|(i, &p)| StrengthPoint {
            phi: p,
            strength_pa: law(p),
            strength_std_pa: 0.06 * law(p),
            runs: 6,
            variant: None,
            method: None,
            line: i as u64 + 2,
        })
        .collect();
    let raw = StrengthTable::from_points("shear.csv", pts);
    let f = fit(&raw, &Model::PowerLaw, &FitOptions::default()).unwrap();
    let grid = [0.15, 0.25, 0.35, 0.45];
    let t = MaterialTable::build(
        &grid,
        [
            ColumnSource::Raw(&raw),
            ColumnSource::Fit(&f),
            ColumnSource::Published(PublishedLaw::SigmaSph),
        ],
        Some("test".into()),
    )
    .unwrap();
    // Raw at a node: the row itself, with σ/√n as uncertainty.
    assert!(rel(t.tensile_pa[0], law(0.15)) < 1e-12);
    assert!(rel(t.tensile_std_pa[0], 0.06 * law(0.15) / 6f64.sqrt()) < 1e-12);
    // Raw between rows: geometric interpolation of the neighbours.
    assert!(rel(t.tensile_pa[1], (law(0.2) * law(0.3)).sqrt()) < 1e-12);
    // Fit: the law itself (exact data), zero uncertainty (zero residuals).
    for (i, &p) in grid.iter().enumerate() {
        assert!(rel(t.shear_pa[i], law(p)) < 1e-8);
        assert!(t.shear_std_pa[i] < 1e-6 * law(p));
        assert_eq!(t.compressive_pa[i], laws::sigma_sph_pa(p));
    }
    let prov = &t.provenance;
    assert_eq!(prov.profile.as_deref(), Some("test"));
    assert_eq!(prov.columns[0].method, "raw");
    assert_eq!(prov.columns[0].runs, 30);
    assert_eq!(prov.columns[1].fit.as_ref().unwrap().model, "power");
    assert!(rel(prov.columns[1].fit.as_ref().unwrap().params["b"], 2.65) < 1e-8);
    assert_eq!(prov.columns[2].law.as_deref(), Some("sigma_sph"));
}

#[test]
fn invalid_tables_and_grids_are_rejected() {
    let dir = scratch("invalid");
    let good = MaterialTable::from_published_laws(&[0.2, 0.3])
        .to_csv_string()
        .unwrap();

    let path = dir.join("neg.csv");
    std::fs::write(&path, good.replace("\n0.3,", "\n0.3,-").as_bytes()).unwrap();
    let m = MaterialTable::read(&path).unwrap_err().to_string();
    assert!(m.contains("row 1") && m.contains("tensile_Pa"), "{m}");

    let path = dir.join("order.csv");
    std::fs::write(&path, good.replace("\n0.3,", "\n0.1,").as_bytes()).unwrap();
    let m = MaterialTable::read(&path).unwrap_err().to_string();
    assert!(m.contains("strictly increasing"), "{m}");

    let path = dir.join("future.csv");
    std::fs::write(&path, good.replace("format_version=1", "format_version=9")).unwrap();
    let m = MaterialTable::read(&path).unwrap_err().to_string();
    assert!(m.contains("format_version 9"), "{m}");

    let path = dir.join("plain.csv");
    std::fs::write(&path, "phi,strength_Pa\n0.2,1\n").unwrap();
    let m = MaterialTable::read(&path).unwrap_err().to_string();
    assert!(m.contains("format_version"), "{m}");

    let m = MaterialTable::read(&dir.join("x.txt"))
        .unwrap_err()
        .to_string();
    assert!(m.contains(".csv or .json"), "{m}");

    for bad in [
        "0.5:0.1:0.1",
        "0.1:0.5:0",
        "0:0.5:0.1",
        "0.1,0.1",
        "a:b:c",
        "0.2:0.3",
    ] {
        assert!(parse_phi_grid(bad).is_err(), "{bad}");
    }
    assert_eq!(parse_phi_grid("0.1,0.2,0.35").unwrap(), [0.1, 0.2, 0.35]);
    assert_eq!(parse_phi_grid("0.1:0.3:0.1").unwrap(), [0.1, 0.2, 0.3]);
    std::fs::remove_dir_all(dir).ok();
}
