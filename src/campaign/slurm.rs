//! The Slurm scripts of a campaign: `job.sh` (one array element runs one task), `submit.sh`
//! (one `sbatch --array` per time class, with the class's time and memory limits from the
//! tasks' expected cost and a margin) and `resubmit.sh` (the same for the missing tasks).

use std::fmt::Write as _;
use std::path::Path;

use super::{Manifest, PlanOptions};

/// Time limits of the classes tasks are grouped into [s] (one array per class, so that a
/// short task does not ask for a long task's limit).
const CLASSES_S: [f64; 6] = [
    3600.0,
    4.0 * 3600.0,
    24.0 * 3600.0,
    72.0 * 3600.0,
    7.0 * 86400.0,
    30.0 * 86400.0,
];
/// Requested time = this margin × the class's longest expected task (at least 15 minutes).
const TIME_MARGIN: f64 = 2.0;
/// Requested memory = this margin × the class's largest expected task.
const MEM_MARGIN: f64 = 1.5;
/// Seconds before the time limit at which Slurm sends SIGTERM: the task checkpoints and exits.
const SIGNAL_LEAD_S: u64 = 300;

/// `0-3,5,7-9` for sorted ids.
pub fn id_ranges(ids: &[usize]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < ids.len() {
        let mut j = i;
        while j + 1 < ids.len() && ids[j + 1] == ids[j] + 1 {
            j += 1;
        }
        out.push(if j > i {
            format!("{}-{}", ids[i], ids[j])
        } else {
            ids[i].to_string()
        });
        i = j + 1;
    }
    out.join(",")
}

/// `D-HH:MM:SS`.
pub fn slurm_time(s: f64) -> String {
    let s = s.ceil().max(0.0) as u64;
    let (d, h, m, sec) = (s / 86400, (s % 86400) / 3600, (s % 3600) / 60, s % 60);
    format!("{d}-{h:02}:{m:02}:{sec:02}")
}

fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// The `sbatch` lines for `ids`, one per time class.
fn sbatch_lines(m: &Manifest, ids: &[usize]) -> String {
    // Each task in the first class whose limit holds its expected time with the margin (the
    // last class takes the rest).
    let class_of = |i: usize| {
        let e = m.tasks[i].expected_s * TIME_MARGIN;
        CLASSES_S
            .iter()
            .position(|&hi| e <= hi)
            .unwrap_or(CLASSES_S.len() - 1)
    };
    let mut s = String::new();
    for k in 0..CLASSES_S.len() {
        let mut class: Vec<usize> = ids.iter().copied().filter(|&i| class_of(i) == k).collect();
        class.sort_unstable();
        if class.is_empty() {
            continue;
        }
        let t = class
            .iter()
            .map(|&i| m.tasks[i].expected_s)
            .fold(0.0, f64::max);
        let mem = class
            .iter()
            .map(|&i| m.tasks[i].memory_mb)
            .fold(0.0, f64::max);
        let limit = (t * TIME_MARGIN).max(900.0) + SIGNAL_LEAD_S as f64;
        let _ = writeln!(
            s,
            "# {} task(s), the longest expected {:.1} h at {:.2e} grain-steps/s\nsbatch --array={} --time={} --mem={}M \"$here/job.sh\"",
            class.len(),
            t / 3600.0,
            m.rate_grain_steps_per_s,
            id_ranges(&class),
            slurm_time(limit),
            (mem * MEM_MARGIN).ceil() as u64
        );
    }
    s
}

/// Writes `job.sh` and `submit.sh`.
pub fn write_scripts(out: &Path, m: &Manifest, opts: &PlanOptions) -> anyhow::Result<()> {
    let campaign = std::fs::canonicalize(out)?;
    let c = shell_quote(&campaign.display().to_string());
    let mut job = format!(
        "#!/bin/bash\n\
         # One element of a dustcal campaign's job array: runs task $SLURM_ARRAY_TASK_ID of\n\
         # campaign.json. Idempotent (a finished task does nothing); SIGTERM {SIGNAL_LEAD_S} s before\n\
         # the time limit (or on preemption) writes a checkpoint, and the next start continues\n\
         # from it. Time and memory limits come from submit.sh.\n\
         #SBATCH --job-name=dustcal\n\
         #SBATCH --cpus-per-task={}\n\
         #SBATCH --requeue\n\
         #SBATCH --signal=B:TERM@{SIGNAL_LEAD_S}\n\
         #SBATCH --open-mode=append\n\
         #SBATCH --output={}/logs/task-%a.log\n",
        m.threads_per_task,
        campaign.display()
    );
    for l in &opts.sbatch_extra {
        let _ = writeln!(job, "#SBATCH {l}");
    }
    let _ = write!(
        job,
        "set -u\n\
         echo \"$(date -u +%FT%TZ) task $SLURM_ARRAY_TASK_ID on $(hostname), job $SLURM_JOB_ID\"\n\
         exec {} sweep task {c} --checkpoint-every 600\n",
        shell_quote(&opts.dustcal)
    );
    write_exec(&out.join("job.sh"), &job)?;
    let all: Vec<usize> = (0..m.tasks.len()).collect();
    let submit = format!(
        "#!/bin/bash\n\
         # Submits every task of the campaign as Slurm job arrays, one per time class.\n\
         # Afterwards: `dustcal sweep collect {c}` writes the tables of what finished and\n\
         # resubmit.sh for the rest.\n\
         set -eu\n\
         here={c}\n{}",
        sbatch_lines(m, &all)
    );
    write_exec(&out.join("submit.sh"), &submit)
}

/// Writes `resubmit.sh` for the task ids `redo` (an empty script when nothing is left).
pub fn write_resubmit(campaign: &Path, m: &Manifest, redo: &[usize]) -> anyhow::Result<()> {
    let c = shell_quote(&std::fs::canonicalize(campaign)?.display().to_string());
    let body = if redo.is_empty() {
        "echo 'nothing to resubmit: every task is done'\n".to_string()
    } else {
        sbatch_lines(m, redo)
    };
    let text = format!(
        "#!/bin/bash\n\
         # Resubmits the {} missing or failed task(s) found by `dustcal sweep collect`.\n\
         set -eu\n\
         here={c}\n{body}",
        redo.len()
    );
    write_exec(&campaign.join("resubmit.sh"), &text)
}

fn write_exec(path: &Path, text: &str) -> anyhow::Result<()> {
    dustcal_persist::write_atomic(path, text.as_bytes())?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_compress_to_slurm_ranges_and_times_read_as_slurm_writes_them() {
        assert_eq!(id_ranges(&[0, 1, 2, 3, 5, 7, 8, 9]), "0-3,5,7-9");
        assert_eq!(id_ranges(&[4]), "4");
        assert_eq!(id_ranges(&[]), "");
        assert_eq!(slurm_time(3661.2), "0-01:01:02");
        assert_eq!(slurm_time(2.0 * 86400.0 + 59.0), "2-00:00:59");
    }
}
