//! Campaigns (`dustcal sweep plan | task | collect`) against a local sweep of the same file:
//! the tables are byte for byte the same; a task is idempotent and resumes after an
//! interruption; collect lists what is missing and writes a resubmission of exactly it; the
//! Slurm scripts ask for what the tasks need.

use std::path::{Path, PathBuf};

use dustcal::campaign::{Manifest, PlanOptions, TaskOutcome, collect, plan, run_task, task_id};
use dustcal::checkpoint::Policy;
use dustcal::sweep::{SweepFile, SweepOptions, run_sweep};

const SWEEP: &str = "tests/data/campaign/tensile.toml";

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dustcal-campaign-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn opts() -> PlanOptions {
    PlanOptions {
        rate: 3e6,
        threads_per_task: 1,
        sbatch_extra: vec!["--partition=debug".into()],
        dustcal: "/opt/dustcal/bin/dustcal".into(),
    }
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn a_campaign_gives_the_tables_of_a_local_sweep() {
    let camp = tmp("camp");
    let m = plan(&[("tensile".into(), SWEEP.into(), None)], &camp, &opts()).expect("plans");
    assert_eq!(m.tasks.len(), 3);
    assert!(
        m.tasks
            .iter()
            .all(|t| t.expected_s > 0.0 && t.grains > 10.0),
        "{:?}",
        m.tasks
    );
    // Planned once only.
    let e = plan(&[("tensile".into(), SWEEP.into(), None)], &camp, &opts()).unwrap_err();
    assert!(e.to_string().contains("already holds a campaign"), "{e}");

    // The scripts: one array per time class, the task's own command and signal lead.
    let job = read(&camp.join("job.sh"));
    assert!(job.contains("#SBATCH --requeue") && job.contains("#SBATCH --signal=B:TERM@300"));
    assert!(job.contains("#SBATCH --partition=debug"));
    assert!(
        job.contains("'/opt/dustcal/bin/dustcal' sweep task"),
        "{job}"
    );
    let submit = read(&camp.join("submit.sh"));
    assert!(
        submit.contains("sbatch --array=0-2 --time=0-00:20:00"),
        "{submit}"
    );

    // Task 1 stopped midway (the step limit stands in for the scheduler's SIGTERM), then
    // resumed; the others run; a rerun of a finished task does nothing.
    let stop = Policy {
        stop_after_steps: Some(3_000),
        ..Policy::default()
    };
    assert_eq!(run_task(&camp, 1, stop).unwrap(), TaskOutcome::Interrupted);
    let c = collect(&camp).unwrap();
    assert_eq!((c.done, c.missing.clone()), (0, vec![0, 1, 2]));
    for id in [0, 2] {
        assert_eq!(
            run_task(&camp, id, Policy::default()).unwrap(),
            TaskOutcome::Ran
        );
    }
    let c = collect(&camp).unwrap();
    assert_eq!((c.done, c.missing.clone()), (2, vec![1]));
    let re = read(&camp.join("resubmit.sh"));
    assert!(re.contains("--array=1 "), "{re}");
    assert_eq!(
        run_task(&camp, 1, Policy::default()).unwrap(),
        TaskOutcome::Ran
    );
    assert_eq!(
        run_task(&camp, 1, Policy::default()).unwrap(),
        TaskOutcome::AlreadyDone
    );
    let c = collect(&camp).unwrap();
    assert_eq!((c.done, c.missing.len(), c.failed.len()), (3, 0, 0));
    assert!(read(&camp.join("resubmit.sh")).contains("nothing to resubmit"));

    // A local sweep of the same file: the same tables, byte for byte.
    let local = tmp("local");
    let f = SweepFile::read(Path::new(SWEEP)).unwrap();
    run_sweep(
        &f,
        &local,
        &SweepOptions {
            quiet: true,
            threads: Some(2),
            ..Default::default()
        },
    )
    .unwrap();
    for t in ["tensile.csv", "tensile_vs_nc.csv", "runs.csv"] {
        assert_eq!(
            read(&local.join(t)),
            read(&camp.join("tensile").join(t)),
            "{t}"
        );
    }
    let _ = std::fs::remove_dir_all(&camp);
    let _ = std::fs::remove_dir_all(&local);
}

#[test]
fn task_ids_come_from_the_flag_or_the_array_and_are_checked() {
    assert_eq!(task_id(Some(4)).unwrap(), 4);
    let camp = tmp("ids");
    plan(&[("tensile".into(), SWEEP.into(), None)], &camp, &opts()).unwrap();
    let e = run_task(&camp, 7, Policy::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("task 7") && e.contains("0..2"), "{e}");
    let e = Manifest::read(&camp.join("nope")).unwrap_err().to_string();
    assert!(
        e.contains("no campaign here") && e.contains("sweep plan"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&camp);
}
