//! Sweeps: a resumed sweep writes the same tables as an uninterrupted one, bit for bit.

mod common;

use std::path::{Path, PathBuf};

use common::sweep_tables as tables;
use dustcal::sweep::{SweepFile, SweepOptions, run_sweep};

/// Two lattice points, two seeds, the default and a glue variant: 4 runs of ≈ 100 grains.
fn sweep_text() -> String {
    common::lattice_tensile_sweep(
        "resume-test",
        &[1, 2],
        2,
        [4.0, 5.0, 4.0],
        0.003,
        &[0.6, 0.7],
    ) + "\n[[variants]]\nname = \"kappa2\"\nset = { \"effects.glue.kappa_max\" = 2.0 }\n"
}

fn dir(name: &str) -> PathBuf {
    common::tmp("sweep", name)
}

#[test]
fn resumed_sweep_gives_the_same_tables() {
    let f = SweepFile::parse(&sweep_text(), Path::new("resume-test.toml")).unwrap();
    assert_eq!(f.runs().unwrap().len(), 4);
    let quiet = SweepOptions {
        quiet: true,
        ..Default::default()
    };
    let whole = dir("whole");
    let r = run_sweep(&f, &whole, &quiet).unwrap();
    assert_eq!((r.ran, r.skipped, r.failed.len()), (4, 0, 0));
    let parts = dir("parts");
    // "Ctrl-C" after one run, then resume; a half-written run (no summary) is redone.
    let a = run_sweep(
        &f,
        &parts,
        &SweepOptions {
            quiet: true,
            max_new_runs: Some(1),
            threads: Some(1),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(a.ran, 1);
    let b = run_sweep(&f, &parts, &quiet).unwrap();
    assert_eq!((b.ran, b.skipped), (3, 1));
    assert_eq!(tables(&whole), tables(&parts));
    let c = run_sweep(&f, &parts, &quiet).unwrap();
    assert_eq!((c.ran, c.skipped), (0, 4));
    // The throughput counts the runs that ran here: every grain-step of the whole sweep
    // once; none when nothing ran.
    let log: serde_json::Value =
        serde_json::from_slice(&std::fs::read(whole.join("sweep.json")).unwrap()).unwrap();
    let summaries: u64 = f
        .runs()
        .unwrap()
        .iter()
        .map(|run| {
            let s: serde_json::Value = serde_json::from_slice(
                &std::fs::read(whole.join(&run.dir).join("summary.json")).unwrap(),
            )
            .unwrap();
            s["particles"].as_u64().unwrap() * s["steps"].as_u64().unwrap()
        })
        .sum();
    assert_eq!(log["grain_steps_ran"].as_u64(), Some(summaries));
    assert!(r.grain_steps_per_second_total > 0.0);
    assert_eq!(c.grain_steps_per_second_total, 0.0);
    let t = String::from_utf8(std::fs::read(whole.join("tensile.csv")).unwrap()).unwrap();
    assert!(t.lines().any(|l| l.starts_with(
        "method,variant,phi_target,phi,phi_std,n_c,n_c_std,strength_Pa,strength_std_Pa,runs"
    )));
    assert_eq!(
        t.lines()
            .filter(|l| l.starts_with("lattice,kappa2,"))
            .count(),
        2
    );
}

/// `threads` bounds the runs in flight: a pool worker waiting for a run's own pool must not
/// start the next runs meanwhile (it did: with one thread, every run of a sweep started).
#[test]
fn threads_bound_the_runs_in_flight() {
    let f = SweepFile::parse(&sweep_text(), Path::new("resume-test.toml")).unwrap();
    for threads in [1, 2] {
        let out = dir(&format!("in-flight-{threads}"));
        let r = run_sweep(
            &f,
            &out,
            &SweepOptions {
                quiet: true,
                threads: Some(threads),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!((r.ran, r.failed.len()), (4, 0));
        let log: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("sweep.json")).unwrap()).unwrap();
        let max = log["runs_in_flight_max"].as_u64().unwrap();
        assert!(
            (1..=threads as u64).contains(&max),
            "{threads} thread(s): {max} runs were in flight at once"
        );
        assert_eq!(log["threads"].as_u64(), Some(threads as u64));
    }
}

/// Every shipped sweep parses and expands into valid scenes under each of its profiles.
#[test]
fn shipped_sweeps_are_valid() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps");
    let mut n = 0;
    let ours = [
        "tensile-bam",
        "tensile-sc",
        "tensile-sc-uniaxial",
        "tensile-interaction",
        "tensile-cake-types",
        "tensile-energy",
        "tensile-size",
        "tensile-radius",
        "shear",
        "compression",
    ];
    for name in ours {
        let p = dir.join(format!("{name}.toml"));
        {
            let f = SweepFile::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            let profiles: Vec<String> = f.profiles.keys().cloned().collect();
            assert!(
                profiles.iter().any(|p| p == "quick") && profiles.iter().any(|p| p == "paper"),
                "{}: needs quick and paper profiles",
                p.display()
            );
            for prof in profiles {
                let g = f
                    .clone()
                    .with_profile(Some(&prof))
                    .unwrap_or_else(|e| panic!("{} [{prof}]: {e}", p.display()));
                assert!(!g.runs().unwrap().is_empty());
            }
            n += 1;
        }
    }
    assert!(n >= 9, "the paper's sweeps ship: {n}");
}

/// A finished run stays finished when a later build adds a setting: its stored scene lacks
/// the new key, and read back with today's defaults it is the scene the sweep asks for. A
/// changed value in the stored scene still makes it a new run.
#[test]
fn a_run_stays_done_when_a_build_adds_a_default() {
    use dustcal::sweep::run_is_done;
    let f = SweepFile::parse(&sweep_text(), Path::new("resume-test.toml")).unwrap();
    let run = f.runs().unwrap().remove(0);
    let out = dir("done-check");
    std::fs::create_dir_all(&out).unwrap();
    let text = dustcal::run::resolved_scene_text(&run.scene).unwrap();
    std::fs::write(out.join("summary.json"), "{}").unwrap();
    let stored = |t: &str| std::fs::write(out.join(dustcal::run::SCENE_FILE), t).unwrap();
    stored(&text);
    assert!(run_is_done(&out, &run.scene));
    // An older build wrote no `bond_frames_every` (its default, 0, is what the scene has).
    let older: String = text
        .lines()
        .filter(|l| !l.starts_with("bond_frames_every"))
        .map(|l| format!("{l}\n"))
        .collect();
    assert_ne!(older, text, "the resolved scene names bond_frames_every");
    stored(&older);
    assert!(run_is_done(&out, &run.scene));
    // The same scene with another seed is another run.
    let reseeded = text.replacen(&format!("seed = {}", run.scene.scene.seed), "seed = 999", 1);
    assert_ne!(reseeded, text, "the resolved scene names its seed");
    stored(&reseeded);
    assert!(!run_is_done(&out, &run.scene));
}
