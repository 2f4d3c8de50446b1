//! `dustcal study accuracy` on a test-sized study (`tests/data/study/study.toml`): rungs with
//! the same scene share one run; the Verlet skin changes no bit of a result (the skin only
//! decides when the candidate list is rebuilt, contacts are made and broken exactly every
//! step); a deviation within the scatter is reported as not resolved; the report is written.
//! On an SPH base (`tests/data/study/sph.toml`): the jitter seeds are independent samples,
//! the plateau of simple shear under model C is the von Mises traction S_MD(0.35), and a
//! rung whose runs the solver stopped as unstable is reported as failed, never as safe.

use std::path::{Path, PathBuf};

use dustcal::checkpoint::Policy;
use dustcal::study::StudyFile;
use dustcal::study::accuracy::{Finish, StudyOptions, run};

const STUDY: &str = "tests/data/study/study.toml";
const SPH_STUDY: &str = "tests/data/study/sph.toml";

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dustcal-study-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The error of the study file `path` edited by `edit` (it must be refused).
fn refusal(path: &str, tag: &str, edit: &dyn Fn(&str) -> String) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    let p = std::env::temp_dir().join(format!("dustcal-{tag}-{}.toml", std::process::id()));
    std::fs::write(&p, edit(&text)).unwrap();
    let e = StudyFile::find(p.to_str().unwrap())
        .unwrap_err()
        .to_string();
    let _ = std::fs::remove_file(&p);
    e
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
    let plan = f.plan().expect("plans");
    let (cells, runs) = (&plan.cells, &plan.runs);
    assert!(plan.sph_runs.is_empty());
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
    let p = out.join("accuracy.csv");
    let h = csv::Reader::from_path(&p)
        .unwrap()
        .headers()
        .unwrap()
        .clone();
    let acc = rows(&p);
    let get = |knob: &str, rung: &str, name: &str| {
        let i = (0..acc.len())
            .find(|&i| &acc[i][0] == knob && &acc[i][3] == rung)
            .unwrap_or_else(|| panic!("no row {knob} {rung}"));
        col(&acc, &h, name, i)
    };
    // Skin: the same bits at every rung, so the deviation is exactly zero.
    for rung in ["0.05", "0.3"] {
        let d = get("skin", rung, "deviation_rel");
        assert_eq!(d, "0.000000", "skin {rung}: deviation {d}");
        assert_eq!(
            get("skin", rung, "mean"),
            get("skin", "0.1", "mean"),
            "skin {rung}: mean differs"
        );
    }
    // Every non-reference rung has a verdict: a signed percentage or "not resolved (…)".
    for i in 0..acc.len() {
        let v = col(&acc, &h, "verdict", i);
        if col(&acc, &h, "is_reference", i) == "true" {
            assert_eq!(v, "reference");
        } else if col(&acc, &h, "resolved", i) == "true" {
            assert!(v.starts_with('+') || v.starts_with('-'), "{v}");
        } else {
            assert!(v.starts_with("not resolved"), "{v}");
        }
    }
    // The seed-count curve and the report with its figures.
    assert!(!rows(&out.join("seeds.csv")).is_empty());
    // The pooled scatter: one row per base, from more degrees of freedom than one rung has
    // (two seeds per rung: one each), and the standard error of 4 seeds is half that of 1.
    let p = out.join("scatter.csv");
    let hs = csv::Reader::from_path(&p)
        .unwrap()
        .headers()
        .unwrap()
        .clone();
    let sc = rows(&p);
    assert_eq!(sc.len(), 2, "one row per base");
    for i in 0..sc.len() {
        let dof: f64 = col(&sc, &hs, "degrees_of_freedom", i).parse().unwrap();
        assert!(dof > 1.0, "dof {dof}");
        let s1: f64 = col(&sc, &hs, "sem_rel_1_seed", i).parse().unwrap();
        let s4: f64 = col(&sc, &hs, "sem_rel_4_seeds", i).parse().unwrap();
        assert!(s1 > 0.0 && (s4 / s1 - 0.5).abs() < 1e-5, "{s1} {s4}");
    }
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
    let bad = |edit: &dyn Fn(&str) -> String| refusal(STUDY, "bad-study", edit);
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

fn col(rows: &[csv::StringRecord], header: &csv::StringRecord, name: &str, i: usize) -> String {
    let j = header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name}"));
    rows[i][j].to_string()
}

#[test]
fn an_sph_base_measures_its_ladders_and_reports_failed_rungs() {
    let f = StudyFile::find(SPH_STUDY).expect("the SPH test study parses");
    let plan = f.plan().expect("plans");
    // kernel: 2 rungs × (2 seeds + 1 perturbed) = 6 cells and 6 runs, none of them grain runs.
    assert_eq!(plan.cells.len(), 6);
    assert_eq!(plan.sph_runs.len(), 6);
    assert!(plan.runs.is_empty());

    let out = tmp("sph");
    let opts = StudyOptions {
        study: SPH_STUDY.into(),
        out: out.clone(),
        threads: Some(2),
        quiet: true,
        checkpoint: Policy::default(),
        command: "dustcal study accuracy (test)".into(),
    };
    assert!(matches!(run(&opts).expect("runs"), Finish::Done { .. }));
    let p = out.join("accuracy.csv");
    let h = csv::Reader::from_path(&p)
        .unwrap()
        .headers()
        .unwrap()
        .clone();
    let acc = rows(&p);
    let find = |knob: &str, rung: &str| {
        (0..acc.len())
            .find(|&i| &acc[i][0] == knob && &acc[i][3] == rung)
            .unwrap_or_else(|| panic!("no row {knob} {rung}"))
    };
    let r = find("sph-kernel", "cubic-spline");
    assert_eq!(col(&acc, &h, "unit", r), "Pa");
    // Model C at φ = 0.35: von Mises plateau k = Y/√3 = S_MD(0.35) = 1.344 kPa (the
    // published S law); eight particles across still give it within 10 %.
    let mean: f64 = col(&acc, &h, "mean", r).parse().unwrap();
    assert!((mean / 1344.0 - 1.0).abs() < 0.10, "plateau {mean} Pa");
    // The jitter seeds are different samples: the two seeds do not give the same bits.
    let ss: f64 = col(&acc, &h, "seed_scatter_rel", r).parse().unwrap();
    assert!(ss > 0.0, "seed scatter {ss}");

    // A rung whose runs the solver stopped: every Wendland run replaced by what an unstable
    // run leaves. The rerun runs nothing and reports the rung as failed.
    let cells = &plan.cells;
    for c in cells
        .iter()
        .filter(|c| c.knob == "sph-kernel" && c.rung == "wendland-c2")
    {
        let d = out.join("runs").join(&c.dir);
        std::fs::remove_file(d.join("summary.json")).unwrap();
        std::fs::write(
            d.join("failed.json"),
            r#"{"error": "time step 1e-12 s below the floor at t = 1e-3 s (step 9): the run is unstable"}"#,
        )
        .unwrap();
    }
    run(&opts).expect("reruns");
    let acc = rows(&p);
    let r = (0..acc.len())
        .find(|&i| &acc[i][0] == "sph-kernel" && &acc[i][3] == "wendland-c2")
        .unwrap();
    let v = col(&acc, &h, "verdict", r);
    assert!(v.starts_with("failed in 3 of 3 runs: time step"), "{v}");
    assert_eq!(col(&acc, &h, "resolved", r), "false");
    assert_eq!(col(&acc, &h, "failed_runs", r), "3");
    let cells_csv = std::fs::read_to_string(out.join("cells.csv")).unwrap();
    assert!(cells_csv.contains("the run is unstable"), "{cells_csv}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn bad_sph_bases_are_refused_with_the_field_named() {
    let bad = |edit: &dyn Fn(&str) -> String| refusal(SPH_STUDY, "bad-sph-study", edit);
    // Without a lattice jitter every seed is the same run.
    let e = bad(&|t| t.replace(", \"numerics.jitter\" = 0.01", ""));
    assert!(
        e.contains("bases.shear.set") && e.contains("numerics.jitter"),
        "{e}"
    );
    // Both kinds of base at once.
    let e = bad(&|t| {
        t.replace(
            "[bases.shear]\n",
            "[bases.shear]\nsweep = \"sweeps/shear.toml\"\n",
        )
    });
    assert!(
        e.contains("bases.shear") && e.contains("either sweep"),
        "{e}"
    );
    // A grain field on an SPH base.
    let e = bad(&|t| t.replace("[bases.shear]\n", "[bases.shear]\npoint = 0.35\n"));
    assert!(e.contains("bases.shear.point"), "{e}");
    // A misspelt scene key of a rung.
    let e = bad(&|t| {
        t.replace(
            "keys = [\"numerics.kernel\"]",
            "keys = [\"numerics.kernal\"]",
        )
    });
    assert!(e.contains("sph-kernel") && e.contains("kernal"), "{e}");
}
