//! Material tables: round trips, interpolation, builders, validation.

use std::path::PathBuf;

use dustcal_calibration::fit::FitOptions;
use dustcal_calibration::laws::{self, PublishedLaw};
use dustcal_calibration::table::{
    CSV_COLUMNS, ColumnSource, FORMAT_VERSION, MaterialTable, PublishedSet, parse_phi_grid,
    sidecar_path,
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
    // The CSV: the header row first, then the rows, no comment line.
    let text = std::fs::read_to_string(dir.join("m.csv")).unwrap();
    let first = text.lines().next().unwrap();
    assert_eq!(
        first,
        "phi,tensile_Pa,tensile_std_Pa,shear_Pa,shear_std_Pa,compressive_Pa,compressive_std_Pa"
    );
    assert!(!text.lines().any(|l| l.starts_with('#')), "{text}");
    assert_eq!(text.lines().count(), 1 + grid.len());
    // The sidecar: its layout, the format version, the units and the provenance.
    let side = sidecar_path(&dir.join("m.csv"));
    assert_eq!(side, dir.join("m.meta.json"));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&side).unwrap()).unwrap();
    assert_eq!(v["format_version"], FORMAT_VERSION);
    assert_eq!(FORMAT_VERSION, 2);
    assert_eq!(v["sidecar_version"], 1);
    assert_eq!(v["file"], "m.csv");
    assert_eq!(v["rows"], grid.len());
    let cols = v["columns"].as_array().unwrap();
    assert_eq!(cols.len(), CSV_COLUMNS.len());
    assert_eq!(cols[0]["name"], "phi");
    assert_eq!(cols[3]["name"], "shear_Pa");
    assert_eq!(cols[3]["unit"], "Pa");
    assert!(v["interpolation"].as_str().unwrap().contains("log-linear"));
    assert_eq!(v["kind"], "material");
    assert_eq!(v["profile"], "cake \"40x40x50\", v2");
    let desc: Vec<&str> = v["description"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l.as_str().unwrap())
        .collect();
    assert!(
        desc.iter().any(|l| l.contains("all other columns in Pa")),
        "{desc:?}"
    );
    assert!(
        desc.iter()
            .any(|l| l.starts_with("shear: published law shear_md")),
        "{desc:?}"
    );
    assert_eq!(v["provenance"]["profile"], "cake \"40x40x50\", v2");
    assert_eq!(v["provenance"]["columns"][1]["law"], "shear_md");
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

    // A table of another kind: the missing column named, with the header a table needs.
    let path = dir.join("plain.csv");
    std::fs::write(&path, "phi,strength_Pa\n0.2,1\n").unwrap();
    let m = MaterialTable::read(&path).unwrap_err().to_string();
    assert!(
        m.contains("missing column `tensile_Pa`")
            && m.contains("header has: phi,strength_Pa")
            && m.contains("phi,tensile_Pa,tensile_std_Pa"),
        "{m}"
    );

    let path = dir.join("cell.csv");
    std::fs::write(&path, good.replace("\n0.3,", "\n0.3,abc")).unwrap();
    let m = MaterialTable::read(&path).unwrap_err().to_string();
    assert!(
        m.contains("line 3") && m.contains("tensile_Pa") && m.contains("not a number"),
        "{m}"
    );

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

/// The committed format-1 table of the smoke profile, in both forms.
const V1_CSV: &str = include_str!("data/material_v1.csv");
const V1_JSON: &str = include_str!("data/material_v1.json");

/// The numbers of the rows of a CSV, header and `#` lines skipped.
fn rows_of(text: &str) -> Vec<Vec<f64>> {
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .skip(1)
        .map(|l| l.split(',').map(|c| c.parse().unwrap()).collect())
        .collect()
}

fn columns_of(t: &MaterialTable) -> [&Vec<f64>; 7] {
    [
        &t.phi,
        &t.tensile_pa,
        &t.tensile_std_pa,
        &t.shear_pa,
        &t.shear_std_pa,
        &t.compressive_pa,
        &t.compressive_std_pa,
    ]
}

#[test]
fn format_1_tables_still_read_to_the_same_numbers() {
    assert!(V1_CSV.starts_with("# dustcal material table format_version=1\n"));
    assert!(V1_JSON.contains("\"tensile_std_pa\""));
    let dir = scratch("v1");
    let (csv, json) = (dir.join("material.csv"), dir.join("material.json"));
    std::fs::write(&csv, V1_CSV).unwrap();
    std::fs::write(&json, V1_JSON).unwrap();
    // A stale sidecar beside a format-1 file is not read: its comment header is the record.
    std::fs::write(sidecar_path(&csv), "{\"format_version\": 9}").unwrap();
    let a = MaterialTable::read(&csv).unwrap();
    let b = MaterialTable::read(&json).unwrap();
    assert_eq!(a, b, "the two forms of the format-1 table differ");
    // Every cell as the file has it.
    let rows = rows_of(V1_CSV);
    assert_eq!(rows.len(), 43);
    assert_eq!(a.phi.len(), rows.len());
    for (i, row) in rows.iter().enumerate() {
        for (c, col) in columns_of(&a).iter().enumerate() {
            assert_eq!(col[i], row[c], "row {i}, column {}", CSV_COLUMNS[c]);
        }
    }
    assert_eq!(a.format_version, FORMAT_VERSION, "upgraded in memory");
    assert_eq!(a.provenance.profile.as_deref(), Some("smoke"));
    assert_eq!(a.provenance.columns.len(), 3);
    assert_eq!(
        a.provenance.columns[2].fit.as_ref().unwrap().model,
        "guttler"
    );
    // Written again, it is format 2 and reads back to the same table.
    std::fs::remove_file(sidecar_path(&csv)).unwrap();
    let out = dir.join("v2.csv");
    a.write(&out).unwrap();
    assert!(std::fs::read_to_string(&out).unwrap().starts_with("phi,"));
    assert_eq!(MaterialTable::read(&out).unwrap(), a);
    std::fs::remove_dir_all(dir).ok();
}

/// The tables committed under `reports/` (format 1, or 2 once a calibration wrote them
/// again) read, in both forms, to the same table.
#[test]
fn committed_report_tables_read() {
    let reports = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../reports");
    let mut seen = 0;
    for name in ["quick", "smoke"] {
        let dir = reports.join(name);
        let (csv, json) = (dir.join("material.csv"), dir.join("material.json"));
        if !(csv.exists() && json.exists()) {
            continue;
        }
        let a = MaterialTable::read(&csv).unwrap_or_else(|e| panic!("{e}"));
        let b = MaterialTable::read(&json).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(columns_of(&a), columns_of(&b), "{name}");
        assert_eq!(a.provenance.profile.as_deref(), Some(name));
        seen += 1;
    }
    assert!(
        seen > 0 || !reports.exists(),
        "no material table under reports/"
    );
}

#[test]
fn a_csv_without_sidecar_reads_with_an_empty_provenance() {
    let dir = scratch("nosidecar");
    let path = dir.join("material.csv");
    let t = MaterialTable::from_published_laws(&[0.15, 0.25, 0.35]);
    t.write(&path).unwrap();
    std::fs::remove_file(sidecar_path(&path)).unwrap();
    let back = MaterialTable::read(&path).unwrap();
    assert_eq!(back.format_version, FORMAT_VERSION);
    assert_eq!(back.provenance, Default::default());
    assert_eq!(columns_of(&back), columns_of(&t));

    // As pandas writes it (`df.to_csv("mine.csv")`): an index column, columns reordered,
    // exponent notation.
    let path = dir.join("mine.csv");
    std::fs::write(
        &path,
        ",phi,shear_Pa,shear_std_Pa,tensile_Pa,tensile_std_Pa,compressive_Pa,compressive_std_Pa\n\
         0,0.2,1.5e3,0.0,2000.0,10.5,3.25e+04,0.0\n\
         1,0.3,2500.0,1e-3,3000.0,11.0,40000.0,2.0\n",
    )
    .unwrap();
    let m = MaterialTable::read(&path).unwrap();
    assert_eq!(m.phi, [0.2, 0.3]);
    assert_eq!(m.shear_pa, [1500.0, 2500.0]);
    assert_eq!(m.shear_std_pa, [0.0, 1e-3]);
    assert_eq!(m.tensile_pa, [2000.0, 3000.0]);
    assert_eq!(m.compressive_pa, [32500.0, 40000.0]);
    assert!(m.provenance.columns.is_empty());
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn unsupported_format_versions_are_refused_naming_the_field() {
    let dir = scratch("versions");
    let path = dir.join("material.csv");
    let t = MaterialTable::from_published_laws(&[0.2, 0.3]);
    t.write(&path).unwrap();
    let side = sidecar_path(&path);
    let edit = |f: &dyn Fn(&mut serde_json::Value)| {
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&side).unwrap()).unwrap();
        f(&mut v);
        std::fs::write(&side, serde_json::to_string(&v).unwrap()).unwrap();
    };
    let good = std::fs::read_to_string(&side).unwrap();

    edit(&|v| v["format_version"] = 9.into());
    let m = MaterialTable::read(&path).unwrap_err().to_string();
    assert!(
        m.contains("material.meta.json")
            && m.contains("format_version 9 is not supported")
            && m.contains("dustcal table")
            && m.contains("delete"),
        "{m}"
    );

    std::fs::write(&side, &good).unwrap();
    edit(&|v| {
        v.as_object_mut().unwrap().remove("format_version");
    });
    let m = MaterialTable::read(&path).unwrap_err().to_string();
    assert!(m.contains("no format_version"), "{m}");

    std::fs::write(&side, &good).unwrap();
    edit(&|v| v["sidecar_version"] = 7.into());
    let m = MaterialTable::read(&path).unwrap_err().to_string();
    assert!(m.contains("sidecar_version 7"), "{m}");

    std::fs::write(&side, &good).unwrap();
    assert_eq!(MaterialTable::read(&path).unwrap(), t);

    // Format 1 claiming another version in its comment header.
    let future = dir.join("future.csv");
    std::fs::write(
        &future,
        V1_CSV.replace("format_version=1", "format_version=9"),
    )
    .unwrap();
    let m = MaterialTable::read(&future).unwrap_err().to_string();
    assert!(m.contains("format_version 9 is not supported"), "{m}");

    // The JSON form: 1 and 2 are read, 9 is not.
    let json = dir.join("future.json");
    std::fs::write(
        &json,
        V1_JSON.replace("\"format_version\": 1", "\"format_version\": 9"),
    )
    .unwrap();
    let m = MaterialTable::read(&json).unwrap_err().to_string();
    assert!(m.contains("format_version 9 is not supported"), "{m}");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn json_keys_carry_the_unit_suffix_and_old_keys_still_read() {
    let dir = scratch("jsonkeys");
    let path = dir.join("material.json");
    let t = MaterialTable::from_published_laws(&[0.2, 0.3]);
    t.write(&path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["format_version"], 2);
    for key in &CSV_COLUMNS {
        assert!(v[*key].is_array(), "no key {key} in {text}");
    }
    assert!(!text.contains("_pa\""), "{text}");
    // The same table with format-1 keys.
    let old = text
        .replace("_Pa\"", "_pa\"")
        .replace("\"format_version\": 2", "\"format_version\": 1");
    assert!(old.contains("\"tensile_std_pa\""));
    std::fs::write(&path, old).unwrap();
    assert_eq!(MaterialTable::read(&path).unwrap(), t);

    let s = t.strengths_at(0.25);
    let sv = serde_json::to_value(s).unwrap();
    assert_eq!(sv["tensile_Pa"], s.tensile_pa);
    assert_eq!(sv["shear_Pa"], s.shear_pa);
    assert_eq!(sv["compressive_Pa"], s.compressive_pa);
    let back: dustcal_calibration::Strengths =
        serde_json::from_str(&serde_json::to_string(&sv).unwrap().replace("_Pa", "_pa")).unwrap();
    assert_eq!(back, s);
    std::fs::remove_dir_all(dir).ok();
}
