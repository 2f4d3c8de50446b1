//! `dustcal study accuracy` on a test-sized study (`tests/data/study/study.toml`): rungs with
//! the same scene share one run; the Verlet skin changes no bit of a result (the skin only
//! decides when the candidate list is rebuilt, contacts are made and broken exactly every
//! step); a deviation within the scatter is reported as not resolved; the report is written.

use std::path::{Path, PathBuf};

use dustcal::checkpoint::Policy;
use dustcal::study::StudyFile;
use dustcal::study::accuracy::{Finish, StudyOptions, run};

const STUDY: &str = "tests/data/study/study.toml";

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dustcal-study-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn rows(p: &Path) -> Vec<csv::StringRecord> {
    csv::Reader::from_path(p)
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        .records()
        .map(Result::unwrap)
        .collect()
}

#[test]
fn the_plan_shares_runs_of_equal_scenes() {
    let f = StudyFile::find(STUDY).expect("the test study parses");
    let (cells, runs) = f.plan().expect("plans");
    // dt: 2 rungs × 2 bases × (2 seeds + 1 perturbed) = 12 cells; skin 3 × 1 × 3 = 9;
    // glue 2 × 1 × 3 = 6.
    assert_eq!(cells.len(), 27);
    // Shared: the tensile base scene (its sweep's Δt 0.05, skin 0.1, κ 2) is the reference
    // of the skin and glue knobs and the dt knob's 0.05 rung: one run stands for the three.
    let dirs: Vec<_> = cells
        .iter()
        .filter(|c| {
            c.base == "tensile"
                && c.seed == 1
                && !c.perturbed
                && ((c.knob != "dt" && c.is_reference) || (c.knob == "dt" && c.rung == "0.05"))
        })
        .map(|c| c.dir.clone())
        .collect();
    assert_eq!(dirs.len(), 3);
    assert!(dirs.windows(2).all(|w| w[0] == w[1]), "{dirs:?}");
    // The dt reference (0.025) is another scene, and there are fewer runs than cells.
    let dt_ref = cells
        .iter()
        .find(|c| c.knob == "dt" && c.is_reference && c.base == "tensile" && c.seed == 1)
        .unwrap();
    assert_ne!(dt_ref.dir, dirs[0]);
    assert!(
        runs.len() < cells.len(),
        "{} runs for {} cells",
        runs.len(),
        cells.len()
    );
}

#[test]
fn a_study_reduces_its_ladders_and_the_skin_changes_no_bit() {
    let out = tmp("run");
    let opts = StudyOptions {
        study: STUDY.into(),
        out: out.clone(),
        threads: Some(2),
        quiet: true,
        checkpoint: Policy::default(),
        command: "dustcal study accuracy (test)".into(),
    };
    let r = run(&opts).expect("the study runs");
    assert!(matches!(r, Finish::Done { .. }), "{r:?}");
    let acc = rows(&out.join("accuracy.csv"));
    let get = |knob: &str, rung: &str| {
        acc.iter()
            .find(|r| &r[0] == knob && &r[3] == rung)
            .unwrap_or_else(|| panic!("no row {knob} {rung}"))
            .clone()
    };
    // Skin: the same bits at every rung, so the deviation is exactly zero.
    for rung in ["0.05", "0.3"] {
        let r = get("skin", rung);
        assert_eq!(&r[15], "0.000000", "skin {rung}: deviation {}", &r[15]);
        assert_eq!(&r[8], &get("skin", "0.1")[8], "skin {rung}: mean differs");
    }
    // Every non-reference rung has a verdict: a signed percentage or "not resolved (…)".
    for r in &acc {
        let v = &r[18];
        if &r[4] == "true" {
            assert_eq!(v, "reference");
        } else if &r[17] == "true" {
            assert!(v.starts_with('+') || v.starts_with('-'), "{v}");
        } else {
            assert!(v.starts_with("not resolved"), "{v}");
        }
    }
    // The seed-count curve and the report with its figures.
    assert!(!rows(&out.join("seeds.csv")).is_empty());
    let rep = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
    assert!(
        rep.contains("figures/accuracy-cost.png") && rep.contains("## Recommendation"),
        "{rep}"
    );
    for f in ["accuracy-cost", "seed-count"] {
        assert!(out.join("figures").join(format!("{f}.png")).exists(), "{f}");
    }
    // Rerun: nothing to do, the same table.
    let before = std::fs::read_to_string(out.join("accuracy.csv")).unwrap();
    run(&opts).expect("reruns");
    assert_eq!(
        before,
        std::fs::read_to_string(out.join("accuracy.csv")).unwrap()
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn bad_studies_are_refused_with_the_field_named() {
    let text = std::fs::read_to_string(STUDY).unwrap();
    let bad = |edit: &dyn Fn(&str) -> String| {
        let p = std::env::temp_dir().join(format!("dustcal-bad-study-{}.toml", std::process::id()));
        std::fs::write(&p, edit(&text)).unwrap();
        let e = StudyFile::find(p.to_str().unwrap())
            .unwrap_err()
            .to_string();
        let _ = std::fs::remove_file(&p);
        e
    };
    let e = bad(&|t| t.replace("reference = 0.025", "reference = 0.03"));
    assert!(e.contains("knobs[0] (dt).reference"), "{e}");
    let e = bad(&|t| {
        t.replace(
            "bases = [\"tensile\", \"shear\"]",
            "bases = [\"tensile\", \"sheer\"]",
        )
    });
    assert!(e.contains("\"sheer\""), "{e}");
    let e = bad(&|t| {
        t.replace(
            "point = 0.4\n\n[bases.shear]",
            "point = 0.45\n\n[bases.shear]",
        )
    });
    assert!(e.contains("bases.tensile") && e.contains("0.45"), "{e}");
    let e = bad(&|t| {
        t.replace(
            "keys = [\"effects.glue.kappa_max\"]",
            "keys = [\"effects.glue.kapa_max\"]",
        )
    });
    assert!(e.contains("glue-kappa") && e.contains("kapa_max"), "{e}");
}
