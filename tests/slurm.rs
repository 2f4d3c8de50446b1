//! A campaign on a real Slurm: a single-node cluster on loopback (munged, slurmctld and
//! slurmd with a minimal slurm.conf written here into a temporary folder), the campaign of
//! `tests/data/campaign/tensile.toml` submitted as a job array, one task cancelled while it
//! runs, collect, resubmission of exactly the missing task, collect again, and the tables
//! compared with a local sweep of the same file: byte for byte the same.
//!
//! Needs Debian's `slurm-wlm` and `munge` and root (to run the daemons as the test user):
//! `.ci/run` installs them and runs this test, or says why it skipped.
//! Run by hand: `cargo test --release --test slurm -- --ignored --nocapture`.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

const SWEEP: &str = "tests/data/campaign/tensile.toml";

fn sh(cmd: &str, args: &[&str], conf: &Path) -> (bool, String) {
    let o = Command::new(cmd)
        .args(args)
        .env("SLURM_CONF", conf)
        .output()
        .unwrap_or_else(|e| panic!("{cmd}: {e}"));
    (
        o.status.success(),
        format!(
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        ),
    )
}

/// A single-node Slurm cluster in `dir`, shut down on drop.
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
}

/// Whether `.ci/run` asked to skip (with the reason printed) where Slurm cannot start, rather
/// than fail: a machine without the packages, or one whose daemons cannot run.
fn may_skip() -> bool {
    std::env::var("DUSTCAL_SLURM_SKIP_UNAVAILABLE").is_ok_and(|v| v == "1")
}

impl Cluster {
    /// Starts the cluster; `None` (with the reason printed) where it cannot start and
    /// [`may_skip`] allows that.
    fn try_start(dir: &Path) -> Option<Cluster> {
        for bin in ["slurmctld", "slurmd", "sbatch", "munged"] {
            if Command::new("sh")
                .args(["-c", &format!("command -v {bin}")])
                .status()
                .map(|s| !s.success())
                .unwrap_or(true)
            {
                let why = format!("`{bin}` is not installed (Debian packages slurm-wlm and munge)");
                assert!(may_skip(), "{why}");
                eprintln!("SKIPPED: a real Slurm cannot start here: {why}");
                return None;
            }
        }
        match std::panic::catch_unwind(|| Cluster::start(dir)) {
            Ok(c) => Some(c),
            Err(e) if may_skip() => {
                let why = e
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                eprintln!("SKIPPED: a real Slurm cannot start here: {why}");
                None
            }
            Err(e) => std::panic::resume_unwind(e),
        }
    }

    fn start(dir: &Path) -> Cluster {
        let _ = std::fs::remove_dir_all(dir);
        for d in ["state", "spool", "log"] {
            std::fs::create_dir_all(dir.join(d)).unwrap();
        }
        let user = String::from_utf8(Command::new("id").arg("-un").output().unwrap().stdout)
            .unwrap()
            .trim()
            .to_string();
        let conf = dir.join("slurm.conf");
        let d = dir.display();
        // Ports off the defaults, so that a machine's own Slurm is not disturbed.
        std::fs::write(
            &conf,
            format!(
                "ClusterName=dustcal-test\nSlurmctldHost=localhost\nSlurmUser={user}\nSlurmdUser={user}\n\
                 AuthType=auth/munge\nStateSaveLocation={d}/state\nSlurmdSpoolDir={d}/spool\n\
                 SlurmctldPidFile={d}/slurmctld.pid\nSlurmdPidFile={d}/slurmd.pid\n\
                 SlurmctldLogFile={d}/log/slurmctld.log\nSlurmdLogFile={d}/log/slurmd.log\n\
                 SlurmctldPort=16917\nSlurmdPort=16918\nProctrackType=proctrack/linuxproc\n\
                 TaskPlugin=task/none\nJobAcctGatherType=jobacct_gather/none\n\
                 SelectType=select/cons_tres\nSelectTypeParameters=CR_Core_Memory\n\
                 SchedulerType=sched/backfill\nReturnToService=2\nMpiDefault=none\nKillWait=10\n\
                 NodeName=localhost CPUs=2 RealMemory=4000 State=UNKNOWN\n\
                 PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP\n"
            ),
        )
        .unwrap();
        // munged: one is enough for the machine; start it if none answers.
        if !Command::new("sh")
            .args(["-c", "munge -n | unmunge > /dev/null 2>&1"])
            .status()
            .unwrap()
            .success()
        {
            let _ = Command::new("sh")
                .args([
                    "-c",
                    "mkdir -p /run/munge && chown munge:munge /run/munge 2>/dev/null; \
                     test -f /etc/munge/munge.key || mungekey -c 2>/dev/null || \
                     (dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key 2>/dev/null && \
                      chown munge:munge /etc/munge/munge.key && chmod 400 /etc/munge/munge.key); \
                     (sudo -u munge munged 2>/dev/null || munged --force)",
                ])
                .status();
        }
        for daemon in ["slurmctld", "slurmd"] {
            let (ok, out) = sh(daemon, &["-f", conf.to_str().unwrap()], &conf);
            assert!(ok, "{daemon} did not start: {out}");
            std::thread::sleep(Duration::from_secs(2));
        }
        let c = Cluster {
            dir: dir.to_path_buf(),
            conf,
        };
        c.wait(Duration::from_secs(60), "the node to be idle", |c| {
            sh("sinfo", &["-h", "-o", "%t"], &c.conf).1.trim() == "idle"
        });
        c
    }

    fn wait(&self, limit: Duration, what: &str, ok: impl Fn(&Cluster) -> bool) {
        let t0 = Instant::now();
        while !ok(self) {
            assert!(
                t0.elapsed() < limit,
                "timed out waiting for {what}; slurmctld log:\n{}",
                std::fs::read_to_string(self.dir.join("log/slurmctld.log")).unwrap_or_default()
            );
            std::thread::sleep(Duration::from_millis(500));
        }
    }

    /// Array tasks of the queue: (task index, state).
    fn queue(&self) -> Vec<(String, String)> {
        sh("squeue", &["-h", "-r", "-o", "%K %T"], &self.conf)
            .1
            .lines()
            .filter_map(|l| {
                let mut it = l.split_whitespace();
                Some((it.next()?.to_string(), it.next()?.to_string()))
            })
            .collect()
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = sh("scontrol", &["shutdown"], &self.conf);
    }
}

fn dustcal(args: &[&str], conf: &Path) -> String {
    let (ok, out) = sh(env!("CARGO_BIN_EXE_dustcal"), args, conf);
    assert!(ok, "dustcal {args:?}: {out}");
    out
}

#[test]
#[ignore = "needs slurm-wlm and munge (and root to start them): .ci/run installs them"]
fn a_campaign_on_a_real_slurm_matches_a_local_sweep() {
    let base = std::env::temp_dir().join(format!("dustcal-slurm-{}", std::process::id()));
    let Some(cluster) = Cluster::try_start(&base.join("cluster")) else {
        return;
    };
    let conf = cluster.conf.clone();
    let camp = base.join("campaign");
    dustcal(
        &["sweep", "plan", SWEEP, "--out", camp.to_str().unwrap()],
        &conf,
    );
    let (ok, out) = sh("bash", &[camp.join("submit.sh").to_str().unwrap()], &conf);
    assert!(ok, "submit.sh: {out}");
    assert!(out.contains("Submitted batch job"), "{out}");

    // Cancel task 1 while it runs (it takes seconds: the others go on).
    cluster.wait(Duration::from_secs(120), "task 1 to run", |c| {
        c.queue().iter().any(|(k, s)| k == "1" && s == "RUNNING")
    });
    std::thread::sleep(Duration::from_millis(1500));
    let job = out.split_whitespace().last().unwrap().to_string();
    let (ok, out) = sh("scancel", &[&format!("{job}_1")], &conf);
    assert!(ok, "scancel: {out}");
    cluster.wait(Duration::from_secs(300), "the array to finish", |c| {
        c.queue().is_empty()
    });

    // Collect: task 1 is missing, the resubmission asks for it alone.
    let out = dustcal(&["sweep", "collect", camp.to_str().unwrap()], &conf);
    assert!(out.contains("2 task(s) done, 1 missing, 0 failed"), "{out}");
    let re = std::fs::read_to_string(camp.join("resubmit.sh")).unwrap();
    assert!(re.contains("--array=1 "), "{re}");
    let (ok, out) = sh("bash", &[camp.join("resubmit.sh").to_str().unwrap()], &conf);
    assert!(ok, "resubmit.sh: {out}");
    cluster.wait(Duration::from_secs(300), "the resubmitted task", |c| {
        c.queue().is_empty()
    });
    let out = dustcal(&["sweep", "collect", camp.to_str().unwrap()], &conf);
    assert!(out.contains("3 task(s) done, 0 missing, 0 failed"), "{out}");
    let log = std::fs::read_to_string(camp.join("logs/task-1.log")).unwrap();
    assert!(
        log.matches(" task 1 on ").count() >= 2,
        "task 1 ran twice: {log}"
    );

    // The same tables as a local sweep of the same file.
    let local = base.join("local");
    dustcal(
        &["sweep", SWEEP, "--out", local.to_str().unwrap(), "--quiet"],
        &conf,
    );
    for t in ["tensile.csv", "tensile_vs_nc.csv", "runs.csv"] {
        let a = std::fs::read_to_string(local.join(t)).unwrap();
        let b = std::fs::read_to_string(camp.join("tensile-campaign").join(t)).unwrap();
        assert_eq!(a, b, "{t} differs between Slurm and the local sweep");
    }
    drop(cluster);
    let _ = std::fs::remove_dir_all(&base);
}
