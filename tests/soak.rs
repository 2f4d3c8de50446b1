//! SIGKILL soak of a sweep (docs/hard-cases.md, "Faults"): the built `dustcal sweep` binary
//! runs a small sweep (4 tensile runs of ≈ 1–2 s each, 2 side by side, a checkpoint every
//! 300 steps) and is killed with SIGKILL again and again at moments drawn from a seeded
//! RNG, each time resumed with the same command. Whenever the sweep has finished (a round),
//! its tables and every run's files are compared with an uninterrupted sweep of the same
//! command: the same bytes, the summaries key by key except the keys that measure
//! wall-clock time, and no file more or less (no checkpoint, no temporary file left behind).
//! Rounds start in fresh directories until [`KILLS`] kills have been made. ≈ 25 s in release
//! on 2 shared cores.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use dustcal::checkpoint;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Four runs (2 φ × 2 seeds) of a lattice (≈ 250 grains) pushed and pulled apart over
/// ≈ 10 800 steps.
fn sweep_text() -> String {
    common::lattice_tensile_sweep("soak", &[1, 2], 2, [8.0, 8.0, 8.0], 0.2, &[0.6, 0.7])
}

/// Steps between checkpoints of every run (`--checkpoint-every-steps`).
const EVERY_STEPS: &str = "300";
/// Kills in all rounds together.
const KILLS: usize = 20;
/// The latest kill after a start, as a fraction of the uninterrupted sweep's wall time.
const MAX_DELAY: f64 = 0.15;
/// Seed of the kill moments.
const SEED: u64 = 0x50a4;

/// Summary keys that measure wall-clock time or the machine, not the physics.
const WALL_CLOCK_KEYS: &[&str] = &[
    "wall_seconds",
    "grain_steps_per_second",
    "precompact_wall_seconds",
    "threads",
];

/// `dustcal sweep FILE --out OUT --quiet --checkpoint-every-steps 300`, stderr into `log`.
fn sweep(file: &Path, out: &Path, log: &Path) -> Command {
    common::sweep_logged(file, out, log, &["--checkpoint-every-steps", EVERY_STEPS])
}

/// The unfinished runs' checkpoints under `out` (each must be whole: the atomic write
/// leaves the old one or the new one).
fn checkpoints(out: &Path) -> Vec<PathBuf> {
    let runs = out.join("runs");
    if !runs.exists() {
        return Vec::new();
    }
    let found: Vec<PathBuf> = common::files(&runs)
        .into_values()
        .filter(|p| p.file_name().unwrap() == checkpoint::FILE_NAME)
        .collect();
    for ck in &found {
        let (h, _) = checkpoint::read_file(ck, checkpoint::KIND_GRAIN_RUN)
            .unwrap_or_else(|e| panic!("a checkpoint left by SIGKILL is whole: {e}"));
        assert!(
            h.meta.step > 0,
            "{}: a checkpoint after steps",
            ck.display()
        );
    }
    found
}

#[test]
fn sweep_killed_again_and_again_gives_the_tables_of_an_uninterrupted_one() {
    let base = common::tmp("soak", "sweep");
    std::fs::create_dir_all(&base).unwrap();
    let file = base.join("soak.toml");
    std::fs::write(&file, sweep_text()).unwrap();
    let reference = base.join("reference");
    let t = Instant::now();
    let log = base.join("reference.log");
    common::succeeds_logged(
        sweep(&file, &reference, &log),
        &log,
        "the uninterrupted sweep",
    );
    let wall = t.elapsed().as_secs_f64();

    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let (mut kills, mut attempts, mut rounds) = (0usize, 0usize, 0usize);
    // Kills after which an unfinished run's checkpoint was on disk; resumes of such
    // checkpoints by the next starts; kills before any run had written a checkpoint.
    let (mut with_checkpoint, mut resumed, mut before_any) = (0usize, 0usize, 0usize);
    // Temporary files that kills left mid-write (the next start removes them).
    let mut temps_left = std::collections::BTreeSet::new();
    let mut delays = Vec::new();
    while kills < KILLS {
        rounds += 1;
        assert!(rounds <= KILLS, "every round makes at least one kill");
        let out = base.join(format!("round-{rounds}"));
        let mut kills_this_round = 0;
        // Start, wait, kill; until the kills are made or the sweep finishes first.
        while kills < KILLS {
            attempts += 1;
            let log = base.join(format!("attempt-{attempts}.log"));
            let delay = Duration::from_secs_f64(rng.random_range(0.0..MAX_DELAY) * wall);
            let mut child = common::KillOnDrop(sweep(&file, &out, &log).spawn().unwrap());
            let start = Instant::now();
            while start.elapsed() < delay && child.0.try_wait().unwrap().is_none() {
                std::thread::sleep(Duration::from_millis(2));
            }
            // SIGKILL; a sweep that ended just before it ended successfully.
            let _ = child.0.kill();
            let status = child.0.wait().unwrap();
            resumed += common::resumes_in(&log);
            if status.success() {
                break;
            }
            assert_eq!(status.code(), None, "ended by the signal: {status:?}");
            kills += 1;
            kills_this_round += 1;
            delays.push(delay.as_secs_f64());
            let cks = checkpoints(&out);
            with_checkpoint += usize::from(!cks.is_empty());
            before_any += usize::from(cks.is_empty() && !out.join("runs").exists());
            temps_left.extend(common::temp_files(&out).into_iter().map(|t| out.join(t)));
        }
        assert!(
            kills_this_round > 0,
            "round {rounds} ended before its first kill"
        );
        // The same command once more, to the end.
        attempts += 1;
        let log = base.join(format!("attempt-{attempts}.log"));
        common::succeeds_logged(
            sweep(&file, &out, &log),
            &log,
            "the last resume of the round",
        );
        resumed += common::resumes_in(&log);
        common::assert_same_sweep(
            &reference,
            &out,
            WALL_CLOCK_KEYS,
            4,
            &format!("round {rounds} ({kills_this_round} kills)"),
        );
    }
    eprintln!(
        "soak: reference {wall:.1} s; {kills} kills in {rounds} round(s), {attempts} starts; \
         {with_checkpoint} kills left a run's checkpoint, {resumed} checkpoints resumed, \
         {before_any} kills before any run directory, {} temporary files left by \
         kills (and removed); delays {:.2}–{:.2} s; {:.1} s in all",
        temps_left.len(),
        delays.iter().copied().fold(f64::INFINITY, f64::min),
        delays.iter().copied().fold(0.0, f64::max),
        t.elapsed().as_secs_f64()
    );
    assert_eq!(kills, KILLS);
    // Not vacuous: a third of the kills hit runs mid-way, and their checkpoints were
    // taken up again.
    assert!(
        with_checkpoint >= KILLS / 3 && resumed >= KILLS / 3,
        "{with_checkpoint} of {KILLS} kills left a checkpoint, {resumed} resumed"
    );
    let _ = std::fs::remove_dir_all(&base);
}
