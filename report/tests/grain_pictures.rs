//! The `grain-pictures` figure from tiny two-frame trajectories written here in the format of
//! `trajectory.xyz` (`docs/outputs.md`): PNG, SVG and CSV are written, the CSV holds one row
//! per grain of the slab and panel, a grain that lost contacts carries their number as its
//! colour value and sits in a "lost" series; without the pictures stage the figure is left
//! out with the reason, and REPORT.md says so.

use std::path::{Path, PathBuf};

use dustcal_report::figures::{Calibration, Outcome, grain_pictures};
use dustcal_report::manifest::Manifest;

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dustcal-pictures-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A calibration directory holding only its manifest.
fn calibration(dir: &Path) {
    Manifest {
        format_version: dustcal_report::manifest::FORMAT_VERSION,
        profile: "pictures-test".into(),
        version: "0.1.0".into(),
        revision: "test".into(),
        ..Default::default()
    }
    .write(dir)
    .unwrap();
}

/// One grain: position [µm], n_c, broken.
type Grain = ([f64; 3], u32, u32);

/// A frame as the engine writes it, with plates at `bottom` and `top` (y, µm) and the top
/// plate at x = `top_x`.
fn frame(step: u64, grains: &[Grain], bottom: f64, top: f64, top_x: f64) -> String {
    let mut s = format!(
        "{}\nLattice=\"10 0 0 0 10 0 0 0 10\" Origin=\"-5 -5 -5\" pbc=\"F F F\" \
         Properties=species:S:1:pos:R:3:velo:R:3:omega:R:3:force:R:3:radius:R:1:n_c:I:1:broken:I:1 \
         Time={t:e} time_s={t:e} step={step} frame={f} length_unit=um \
         wall_bottom_um=\"0.000000 {bottom:.6} 0.000000\" wall_top_um=\"{top_x:.6} {top:.6} 0.000000\" \
         wall_travel_um=0.000000 velocity_unit=m/s omega_unit=rad/s force_unit=N contacts=3 broken_since_last_frame=0\n",
        grains.len(),
        t = step as f64 * 2e-10,
        f = u64::from(step > 0),
    );
    for ([x, y, z], nc, broken) in grains {
        s += &format!("Si {x} {y} {z} 0e0 0e0 0e0 0e0 0e0 0e0 0e0 0e0 0e0 0.6 {nc} {broken}\n");
    }
    s
}

/// A finished picture run: its summary and a two-frame trajectory.
fn run(dir: &Path, name: &str, first: &[Grain], last: &[Grain], moved: [f64; 2]) {
    let d = dir.join("pictures").join(name);
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(d.join("summary.json"), "{\"particles\": 4}").unwrap();
    let text = frame(0, first, -3.0, 3.0, 0.0) + &frame(5000, last, -3.0, 3.0 + moved[1], moved[0]);
    std::fs::write(d.join("trajectory.xyz"), text).unwrap();
}

fn csv_rows(p: &Path) -> Vec<Vec<String>> {
    let mut r = csv::Reader::from_path(p).unwrap();
    assert_eq!(
        r.headers().unwrap().iter().collect::<Vec<_>>(),
        [
            "panel", "series", "x", "y", "radius", "z", "x_label", "y_label", "z_label"
        ]
    );
    r.records()
        .map(|r| r.unwrap().iter().map(str::to_string).collect())
        .collect()
}

#[test]
fn the_pictures_draw_the_slab_grains_and_colour_those_that_lost_contacts() {
    let dir = tmp("drawn");
    calibration(&dir);
    // Tensile: grains 0 and 1 lie in the slab about z = 0 (the middle of -5 … 5); 2 and 3
    // lie outside it. Grain 0 loses two contacts by the last frame.
    let first: Vec<Grain> = vec![
        ([0.0, -2.4, 0.0], 2, 0),
        ([1.2, -2.4, 0.5], 2, 0),
        ([0.0, 0.0, 5.0], 1, 0),
        ([0.0, 0.0, -5.0], 1, 0),
    ];
    let last: Vec<Grain> = vec![
        ([0.0, -2.4, 0.0], 0, 2),
        ([1.2, -1.4, 0.5], 2, 0),
        ([0.0, 1.0, 5.0], 1, 0),
        ([0.0, 1.0, -5.0], 1, 0),
    ];
    run(&dir, "tensile", &first, &last, [0.0, 1.0]);
    // Shear: three grains in the slab, one of them loses one contact.
    let first: Vec<Grain> = vec![
        ([-1.2, 0.0, 0.0], 2, 0),
        ([0.0, 0.0, -1.0], 2, 0),
        ([1.2, 0.0, 1.0], 2, 0),
        ([0.0, 0.0, 4.0], 0, 0),
        ([0.0, 0.0, -4.0], 0, 0),
    ];
    let mut last = first.clone();
    last[2] = ([2.2, 0.0, 1.0], 1, 1);
    run(&dir, "shear", &first, &last, [1.5, 0.0]);

    let c = Calibration::open(&dir).unwrap();
    let Outcome::Drawn { figure, caption } = grain_pictures(&c).unwrap() else {
        panic!("both runs are present: the figure is drawn")
    };
    assert_eq!(figure.panels.len(), 4, "tensile and shear, first and last");
    assert!(figure.panels.iter().all(|p| p.equal_aspect));
    assert!(
        caption.contains("snapshots of the tensile and shear tests"),
        "{caption}"
    );
    assert!(caption.contains("within 2 r"), "{caption}");
    assert!(
        !caption.contains("  "),
        "one space between words: {caption}"
    );
    assert!(caption.contains("+1.00 µm along y"), "{caption}");
    assert!(caption.contains("+1.50 µm along x"), "{caption}");
    let out = figure.render(&dir.join("figures")).unwrap();
    for p in [&out.png, &out.svg, &out.csv] {
        assert!(
            std::fs::metadata(p).unwrap().len() > 500,
            "{} is written",
            p.display()
        );
    }
    let rows = csv_rows(&out.csv);
    assert_eq!(rows.len(), 2 * 2 + 3 * 2, "grains in the slab × panels");
    // The grain that lost two contacts: colour value 2 in a "lost" series of the last frame.
    let lost: Vec<&Vec<String>> = rows
        .iter()
        .filter(|r| r[5].parse::<f64>().unwrap() > 0.0)
        .collect();
    assert_eq!(lost.len(), 2, "{rows:?}");
    let t = lost
        .iter()
        .find(|r| r[0].starts_with("tensile test: last frame"))
        .expect("the tensile grain that lost contacts");
    assert_eq!(
        (t[2].as_str(), t[3].as_str(), t[4].as_str()),
        ("0", "-2.4", "0.6")
    );
    assert_eq!(t[5], "2");
    assert_eq!(t[1], "2 contacts lost");
    let s = lost
        .iter()
        .find(|r| r[0].starts_with("shear test: last frame"))
        .expect("the shear grain that lost a contact");
    assert_eq!((s[2].as_str(), s[5].as_str()), ("2.2", "1"));
    assert_eq!(s[1], "1 contact lost");
    // Every grain of a first frame has lost nothing; no grain outside the slab is drawn.
    assert!(
        rows.iter()
            .filter(|r| r[0].contains("first frame"))
            .all(|r| r[5] == "0")
    );
    assert!(
        rows.iter()
            .all(|r| r[3] != "0" || r[0].starts_with("shear"))
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn without_the_pictures_stage_the_figure_is_left_out_with_the_reason() {
    let dir = tmp("skipped");
    calibration(&dir);
    let c = Calibration::open(&dir).unwrap();
    let Outcome::Skipped { name, why, .. } = grain_pictures(&c).unwrap() else {
        panic!("no pictures ran: the figure is left out")
    };
    assert_eq!(name, "grain-pictures");
    assert!(why.contains("pictures"), "{why}");
    dustcal_report::write_report(&dir).unwrap();
    let report = std::fs::read_to_string(dir.join("REPORT.md")).unwrap();
    assert!(
        report.contains("Grains of the tensile and shear tests"),
        "{report}"
    );
    assert!(!dir.join("figures/grain-pictures.png").exists());

    // A run whose trajectory is gone (not committed) is named, not drawn empty; with no
    // earlier drawing to keep, the report lists it as left out.
    let d = dir.join("pictures").join("shear");
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(d.join("summary.json"), "{}").unwrap();
    let Outcome::InputsAbsent { why, .. } = grain_pictures(&c).unwrap() else {
        panic!("the trajectory is missing: its inputs are absent")
    };
    assert!(why.contains("pictures/shear/trajectory.xyz"), "{why}");
    let r = dustcal_report::write_report(&dir).unwrap();
    assert_eq!((r.kept, r.skipped > 0), (0, true));
    let report = std::fs::read_to_string(dir.join("REPORT.md")).unwrap();
    assert!(
        report.contains("Grains of the tensile and shear tests") && report.contains("left out"),
        "{report}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_figure_whose_trajectories_are_gone_keeps_its_earlier_drawing_and_caption() {
    let dir = tmp("kept");
    calibration(&dir);
    let grains: Vec<Grain> = vec![([0.0, -2.4, 0.0], 2, 0), ([1.2, -2.4, 0.5], 2, 0)];
    let mut last = grains.clone();
    last[0] = ([0.0, -2.4, 0.0], 1, 1);
    run(&dir, "tensile", &grains, &last, [0.0, 1.0]);
    let first = dustcal_report::write_report(&dir).unwrap();
    assert_eq!(first.kept, 0);
    let report = std::fs::read_to_string(dir.join("REPORT.md")).unwrap();
    let caption_line = report
        .lines()
        .find(|l| l.contains("[SVG](figures/grain-pictures.svg)"))
        .expect("the drawn figure's caption")
        .to_string();
    let png = std::fs::read(dir.join("figures/grain-pictures.png")).unwrap();

    // A fresh clone: the summary is committed, the trajectory is not.
    std::fs::remove_file(dir.join("pictures/tensile/trajectory.xyz")).unwrap();
    for _ in 0..2 {
        // Twice: a kept section is kept again, with one note, not two.
        let r = dustcal_report::write_report(&dir).unwrap();
        assert_eq!(r.kept, 1);
        let report = std::fs::read_to_string(dir.join("REPORT.md")).unwrap();
        assert!(report.contains(&caption_line), "{report}");
        assert!(report.contains("![Grains of the tensile and shear tests"));
        assert_eq!(
            report.matches("*Kept from the earlier report").count(),
            1,
            "{report}"
        );
        assert!(
            report.contains("pictures/tensile/trajectory.xyz"),
            "{report}"
        );
        assert_eq!(
            std::fs::read(dir.join("figures/grain-pictures.png")).unwrap(),
            png
        );
    }

    // Without the earlier figure files there is nothing to keep: left out.
    std::fs::remove_file(dir.join("figures/grain-pictures.png")).unwrap();
    let r = dustcal_report::write_report(&dir).unwrap();
    assert_eq!(r.kept, 0);
    let report = std::fs::read_to_string(dir.join("REPORT.md")).unwrap();
    assert!(
        !report.contains("*Kept from the earlier report"),
        "{report}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
