//! `dustcal calibrate` on a test-sized profile (`tests/data/calibrate/profile.toml`): every
//! stage runs; a calibration whose runs are all stopped mid-way (the checkpoint policy's
//! step limit stands in for a Ctrl-C) and then resumed writes the same tables, fits,
//! material table and SPH comparison as one that ran through; a finished calibration rerun
//! does no work; bad profiles are refused with the field named.

use std::path::{Path, PathBuf};

use dustcal::calibrate::{CalibrateOptions, Finish, Profile, calibrate};
use dustcal::checkpoint::Policy;

const PROFILE: &str = "tests/data/calibrate/profile.toml";

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dustcal-calibrate-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn opts(out: &Path, checkpoint: Policy) -> CalibrateOptions {
    CalibrateOptions {
        profile: PROFILE.into(),
        out: out.to_path_buf(),
        threads: Some(2),
        quiet: true,
        checkpoint,
        command: "dustcal calibrate (test)".into(),
    }
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn manifest(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&read(&dir.join("calibrate.json"))).expect("manifest")
}

#[test]
fn a_calibration_stopped_mid_run_resumes_to_the_tables_of_one_that_ran_through() {
    let whole = tmp("whole");
    let r = calibrate(&opts(&whole, Policy::default())).expect("calibrates");
    assert!(matches!(r, Finish::Done { .. }), "{r:?}");

    let part = tmp("part");
    let stop = Policy {
        stop_after_steps: Some(2_000),
        ..Policy::default()
    };
    let r = calibrate(&opts(&part, stop)).expect("stops cleanly");
    let Finish::Interrupted(msg) = r else {
        panic!("every run stops after 2000 steps, so the calibration must stop: {r:?}")
    };
    assert!(msg.contains("sweeps"), "{msg}");
    let m = manifest(&part);
    let st = m["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == "sweeps")
        .unwrap();
    assert_eq!(st["status"], "interrupted");
    assert!(
        !part.join("material.csv").exists(),
        "no table before the sweeps finished"
    );

    let r = calibrate(&opts(&part, Policy::default())).expect("resumes");
    assert!(matches!(r, Finish::Done { .. }), "{r:?}");
    for f in [
        "sweeps/tensile-bam/tensile.csv",
        "sweeps/tensile-bam/runs.csv",
        "sweeps/shear/shear.csv",
        "sweeps/compression/compression.csv",
        "phi-nc/phi_nc.csv",
        "fits/fits.csv",
        "fits/T.json",
        "material.csv",
        "sph/comparison.csv",
    ] {
        assert_eq!(
            read(&whole.join(f)),
            read(&part.join(f)),
            "{f} differs between the resumed and the uninterrupted calibration"
        );
    }

    // Every stage done, the report written with its figures, the SPH runs on this table.
    let m = manifest(&part);
    for s in m["stages"].as_array().unwrap() {
        assert_eq!(s["status"], "done", "{s}");
    }
    let report = read(&part.join("REPORT.md"));
    for fig in [
        "tensile-fit",
        "shear-fit",
        "sph-strengths",
        "sph-comparison",
        "phi-nc",
    ] {
        assert!(
            report.contains(&format!("](figures/{fig}.png)")),
            "REPORT.md lacks {fig}"
        );
        assert!(part.join("figures").join(format!("{fig}.png")).exists());
        assert!(part.join("figures").join(format!("{fig}.csv")).exists());
    }
    assert!(
        report.contains("left out"),
        "figures of sweeps not run are named as left out"
    );
    let cmp = read(&part.join("sph/comparison.csv"));
    assert!(cmp.contains(",table,B,"), "{cmp}");
    assert!(cmp.contains(",published,A,"), "{cmp}");

    // A finished calibration rerun runs nothing: its sweep note says so.
    calibrate(&opts(&part, Policy::default())).expect("reruns");
    let m = manifest(&part);
    let st = m["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == "sweeps")
        .unwrap();
    assert!(
        st["note"].as_str().unwrap().ends_with(", 0 ran"),
        "{}",
        st["note"]
    );

    // The overall ETA of a finished calibration counts no finished stage and no finished
    // run, however long the profile expects its sweeps to take (10 h each here).
    let slow = part.join("slow-profile.toml");
    let text = read(Path::new(PROFILE)).replace(
        "calibrate/shear.toml\"\n",
        "calibrate/shear.toml\"\nexpected_minutes = 600\n",
    );
    assert!(text.contains("expected_minutes = 600"));
    std::fs::write(&slow, text).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dustcal"))
        .args(["calibrate", "--profile"])
        .arg(&slow)
        .arg("--out")
        .arg(&part)
        .output()
        .expect("runs the binary");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let etas: Vec<&str> = err
        .lines()
        .filter_map(|l| l.split("overall ETA ").nth(1))
        .map(|e| e.split(" · ").next().unwrap_or(e))
        .collect();
    assert!(!etas.is_empty(), "no overall ETA printed: {err}");
    for e in etas {
        assert!(
            e.ends_with('s') && !e.contains('h'),
            "overall ETA {e}: {err}"
        );
    }

    // Another profile into the same directory is refused.
    let mut other = opts(&part, Policy::default());
    other.profile = "ci".into();
    let e = calibrate(&other).unwrap_err().to_string();
    assert!(e.contains("holds a calibration with profile tiny"), "{e}");

    let _ = std::fs::remove_dir_all(&whole);
    let _ = std::fs::remove_dir_all(&part);
}

fn bad_profile(edit: impl Fn(String) -> String) -> String {
    let text = edit(read(Path::new(PROFILE)));
    let p = std::env::temp_dir().join(format!("dustcal-bad-profile-{}.toml", std::process::id()));
    std::fs::write(&p, text).unwrap();
    let e = Profile::read(&p).unwrap_err().to_string();
    let _ = std::fs::remove_file(&p);
    e
}

#[test]
fn bad_profiles_are_refused_with_the_field_named() {
    let e = bad_profile(|t| t.replace("sweeps = [\"shear\"]", "sweeps = [\"sheer\"]"));
    assert!(
        e.contains("fits[1] (S).sweeps") && e.contains("\"sheer\""),
        "{e}"
    );
    let e = bad_profile(|t| t.replace("model = \"guttler\"", "model = \"cubic\""));
    assert!(
        e.contains("fits[2] (Sigma).model") && e.contains("cubic"),
        "{e}"
    );
    let e = bad_profile(|t| t.replace("shear = \"S\"", "shear = \"T\""));
    assert!(
        e.contains("table.shear") && e.contains("tensile fit"),
        "{e}"
    );
    let e = bad_profile(|t| t.replace("models = [\"A\", \"B\"]", "models = [\"A\", \"E\"]"));
    assert!(e.contains("sph.models") && e.contains("\"E\""), "{e}");
    let e = bad_profile(|t| {
        t.replace(
            "weighting = \"relative\"\nphi_max = 0.45",
            "weighting = \"magic\"\nphi_max = 0.45",
        )
    });
    assert!(e.contains("weighting") && e.contains("magic"), "{e}");
    let e = bad_profile(|t| t.replace("[table]", "[tables]"));
    assert!(e.contains("unknown field") || e.contains("tables"), "{e}");
    let e = Profile::find("no-such-profile").unwrap_err().to_string();
    assert!(e.contains("--profile") && e.contains("smoke"), "{e}");
}

const PICTURES: &str = "tests/data/calibrate/pictures.toml";

#[test]
fn the_pictures_stage_runs_its_two_runs_resumes_them_and_the_report_draws_them() {
    let dir = tmp("pictures");
    let mut o = opts(
        &dir,
        Policy {
            stop_after_steps: Some(2_000),
            ..Policy::default()
        },
    );
    o.profile = PICTURES.into();
    let r = calibrate(&o).expect("stops cleanly");
    let Finish::Interrupted(msg) = r else {
        panic!("every run stops after 2000 steps, so the calibration must stop: {r:?}")
    };
    assert!(msg.contains("stage pictures"), "{msg}");
    for run in ["tensile", "shear"] {
        let d = dir.join("pictures").join(run);
        assert!(
            d.join("checkpoint.dcc").exists(),
            "{run} wrote its checkpoint"
        );
        assert!(!d.join("summary.json").exists());
    }

    o.checkpoint = Policy::default();
    let r = calibrate(&o).expect("resumes");
    assert!(matches!(r, Finish::Done { .. }), "{r:?}");
    let names: Vec<String> = manifest(&dir)["stages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(names, ["fits", "table", "pictures", "report"]);
    for run in ["tensile", "shear"] {
        let d = dir.join("pictures").join(run);
        let s: serde_json::Value = serde_json::from_str(&read(&d.join("summary.json"))).unwrap();
        assert_eq!(s["experiment"], run);
        assert_eq!(
            s["trajectory_frames"], 2,
            "the first and the last frame only"
        );
        assert!(!d.join("checkpoint.dcc").exists());
    }
    let report = read(&dir.join("REPORT.md"));
    assert!(report.contains("](figures/grain-pictures.png)"), "{report}");
    for ext in ["png", "svg", "csv"] {
        assert!(dir.join(format!("figures/grain-pictures.{ext}")).exists());
    }

    // A finished stage rerun runs nothing.
    calibrate(&o).expect("reruns");
    let m = manifest(&dir);
    let st = m["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == "pictures")
        .unwrap();
    assert_eq!(st["note"], "2 already done, 0 ran");
    let _ = std::fs::remove_dir_all(&dir);
}

fn bad_pictures(table: &str) -> String {
    let text = read(Path::new(PICTURES)).replace(
        "[pictures]\ntensile = \"tests/data/calibrate/picture-tensile.toml\"\nshear = \"tests/data/calibrate/picture-shear.toml\"\n",
        table,
    );
    assert!(text.contains(table), "the test edits the [pictures] table");
    let p = std::env::temp_dir().join(format!("dustcal-bad-pictures-{}.toml", std::process::id()));
    std::fs::write(&p, text).unwrap();
    let e = match Profile::read(&p) {
        Err(e) => e.to_string(),
        Ok(_) => {
            let out = tmp("bad-pictures");
            let mut o = opts(&out, Policy::default());
            o.profile = p.display().to_string();
            let e = calibrate(&o).map(|_| ()).unwrap_err();
            assert!(
                !out.join("pictures").exists(),
                "refused before anything ran"
            );
            let _ = std::fs::remove_dir_all(&out);
            format!("{e:#}")
        }
    };
    let _ = std::fs::remove_file(&p);
    e
}

#[test]
fn the_pictures_table_is_read_and_bad_ones_refused_with_the_field_named() {
    let p = Profile::read(Path::new(PICTURES)).unwrap();
    let pc = p.pictures.as_ref().expect("[pictures] is read");
    assert_eq!(
        pc.tensile.as_deref(),
        Some(Path::new("tests/data/calibrate/picture-tensile.toml"))
    );
    assert_eq!(pc.runs().len(), 2);
    assert_eq!(pc.expected_minutes, Some(0.1));
    // The shipped profiles that draw pictures name the shipped scenes.
    for name in ["smoke", "quick", "standard", "paper"] {
        let p = Profile::find(name).unwrap();
        let pc = p
            .pictures
            .unwrap_or_else(|| panic!("{name} has [pictures]"));
        assert_eq!(
            pc.shear.as_deref(),
            Some(Path::new("scenes/picture-shear.toml")),
            "{name}"
        );
    }

    let e = bad_pictures(
        "[pictures]\ntensile = \"scenes/picture-tensile.toml\"\nsheer = \"scenes/picture-shear.toml\"\n",
    );
    assert!(e.contains("unknown field") && e.contains("sheer"), "{e}");
    let e = bad_pictures("[pictures]\n");
    assert!(
        e.contains("pictures") && e.contains("name a `tensile` or a `shear`"),
        "{e}"
    );
    let e = bad_pictures("[pictures]\ntensile = \"tests/data/calibrate/picture-shear.toml\"\n");
    assert!(
        e.contains("pictures.tensile") && e.contains("is not a tensile experiment"),
        "{e}"
    );
    let e = bad_pictures("[pictures]\ntensile = \"tests/scenes/tensile-ckpt.toml\"\n");
    assert!(
        e.contains("pictures.tensile") && e.contains("writes no trajectory"),
        "{e}"
    );
    let e = bad_pictures("[pictures]\nshear = \"tests/scenes/no-such-scene.toml\"\n");
    assert!(
        e.contains("pictures.shear") && e.contains("no-such-scene"),
        "{e}"
    );
}
