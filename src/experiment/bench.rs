//! Throughput benchmark as a scene: `warmup_steps` untimed steps, then `steps`
//! timed ones on the scene's sample. The summary holds the speed of the timed steps alone
//! (grain-steps/s, contact-steps/s, ms per step), the Verlet-list work (rebuilds,
//! candidates per contact) and the memory of the process (peak RSS, Linux only): the
//! peak of the whole run, and, since the bench resets the process's peak counter after the
//! set-up, that of the steps alone.
//!
//! Each step is timed by itself and the times are summed, so the run loop's checkpoint
//! and progress checks between steps are not counted, and a resumed run keeps its sum.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::{Cx, Driver, Outcome, random_velocities};
use crate::engine::Simulation;
use crate::error::{InputError, RunError};
use crate::output::Series;

fn default_warmup() -> u64 {
    50
}

/// `[experiment] kind = "bench"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BenchParams {
    /// Untimed steps first (caches, first Verlet-list state).
    #[serde(default = "default_warmup")]
    pub warmup_steps: u64,
    /// Timed steps.
    pub steps: u64,
    /// Worker threads of the run (a pool of its own); omitted: the global pool (one per
    /// core, or `RAYON_NUM_THREADS`). Results are bit-identical for any count.
    #[serde(default)]
    pub threads: Option<usize>,
    /// Random isotropic grain speed at the start [cm s⁻¹] (zero net momentum), so that
    /// the cake moves and the Verlet list is rebuilt (skin studies); 0 = at rest.
    #[serde(default)]
    pub initial_speed_cm_s: f64,
}

impl BenchParams {
    pub fn validate(&self) -> Result<(), InputError> {
        if self.steps == 0 {
            return Err(InputError::invalid(
                "experiment.steps",
                "must be at least 1 timed step (the scene bench-step uses 2000)",
            ));
        }
        if self.threads == Some(0) {
            return Err(InputError::invalid(
                "experiment.threads",
                "must be at least 1; omit it to use the global pool (one thread per core)",
            ));
        }
        if !(self.initial_speed_cm_s.is_finite() && self.initial_speed_cm_s >= 0.0) {
            return Err(InputError::invalid(
                "experiment.initial_speed_cm_s",
                "must be a non-negative speed in cm/s (0 = cake at rest)",
            ));
        }
        Ok(())
    }
}

/// Resident set size of this process, read once from /proc/self/status (Linux).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Rss {
    /// Current resident set size `VmRSS` [bytes].
    pub now: u64,
    /// Peak resident set size `VmHWM` [bytes] (since the start, or since the last
    /// [`reset_peak_rss`]); never below `now` in the same reading.
    pub peak: u64,
}

/// The RSS of this process, or `None` where /proc/self/status cannot be read (other
/// OSes).
pub fn rss() -> Option<Rss> {
    let text = std::fs::read_to_string("/proc/self/status").ok()?;
    let kib = |field: &str| -> Option<u64> {
        let line = text.lines().find(|l| l.starts_with(field))?;
        line[field.len()..]
            .trim()
            .strip_suffix("kB")?
            .trim()
            .parse::<u64>()
            .ok()
    };
    Some(Rss {
        now: kib("VmRSS:")? * 1024,
        peak: kib("VmHWM:")? * 1024,
    })
}

/// Resets the process's peak RSS to its current RSS (`5` into /proc/self/clear_refs,
/// Linux ≥ 4.0); `false` where that is not possible. Affects every later `VmHWM`
/// reading of the process.
pub fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// CPU time of this process, all threads, user + system [s]: fields 14 and 15 of
/// /proc/self/stat, in clock ticks of USER_HZ = 100 s⁻¹ (fixed by the Linux ABI); `None`
/// where that cannot be read (other OSes).
pub fn process_cpu_seconds() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Field 2 (the command name, in parentheses) may hold spaces: count after it, from
    // field 3 on.
    let rest = text.get(text.rfind(')')? + 1..)?;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?;
    Some(ticks as f64 / 100.0)
}

/// The benchmark as a resumable driver.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Bench {
    params: BenchParams,
    /// Steps done (warm-up included).
    done: u64,
    /// Sum of the wall times of the timed steps [s].
    timed_seconds: f64,
    /// Verlet-list rebuilds before the first timed step.
    rebuilds_before: u64,
    /// Sum of the process CPU time (all threads) of the timed steps [s]; `None` where
    /// it cannot be read.
    cpu_seconds: Option<f64>,
    /// Sum over the timed steps of the candidate pairs (Verlet-list length).
    candidate_steps: u64,
    /// Sum over the timed steps of the active pair contacts.
    contact_steps: u64,
    /// Wall time from the start of the run to the first step (sample build and the
    /// simulation set-up) [s].
    setup_seconds: f64,
    /// RSS before the first step (its peak: that of the sample build and set-up) [bytes].
    rss_after_build: Option<Rss>,
    /// Whether the peak RSS was reset after the set-up, so that the peak at the end is
    /// that of the steps alone.
    peak_reset: bool,
    /// Whether this process started the run (false after a resume: the peak RSS then
    /// belongs to the resumed process).
    #[serde(skip)]
    fresh: bool,
}

impl Bench {
    pub fn start(
        seed: u64,
        sim: &mut Simulation,
        p: &BenchParams,
        wall: f64,
    ) -> Result<Self, RunError> {
        p.validate()?;
        if p.initial_speed_cm_s > 0.0 {
            sim.set_velocities(random_velocities(
                sim.len(),
                p.initial_speed_cm_s,
                seed ^ 0x00be_7c40_57e9,
            ));
        }
        Ok(Self {
            params: p.clone(),
            done: 0,
            timed_seconds: 0.0,
            cpu_seconds: process_cpu_seconds().map(|_| 0.0),
            rebuilds_before: sim.rebuilds,
            candidate_steps: 0,
            contact_steps: 0,
            setup_seconds: wall,
            rss_after_build: None,
            peak_reset: false,
            fresh: true,
        })
    }
}

impl Driver for Bench {
    fn advance(&mut self, sim: &mut Simulation, _cx: &Cx) -> Result<bool, RunError> {
        let p = &self.params;
        if self.done >= p.warmup_steps + p.steps {
            return Ok(false);
        }
        if self.done == 0 && self.fresh {
            // Before the first step the scene's sample has been dropped: what is left is
            // the simulation (and the allocator's retained heap).
            self.rss_after_build = rss();
            self.peak_reset = reset_peak_rss();
        }
        let timed = self.done >= p.warmup_steps;
        if self.done == p.warmup_steps {
            self.rebuilds_before = sim.rebuilds;
        }
        let cpu0 = if timed { process_cpu_seconds() } else { None };
        let t = Instant::now();
        sim.step()?;
        let seconds = t.elapsed().as_secs_f64();
        if timed {
            self.timed_seconds += seconds;
            self.cpu_seconds = match (self.cpu_seconds, cpu0, process_cpu_seconds()) {
                (Some(sum), Some(a), Some(b)) => Some(sum + (b - a)),
                _ => None,
            };
            // Counted outside the timed interval.
            self.candidate_steps += sim.candidates() as u64;
            self.contact_steps += sim.contacts() as u64;
        }
        self.done += 1;
        Ok(true)
    }

    fn estimate(&self) -> u64 {
        self.params.warmup_steps + self.params.steps
    }

    fn finish(self, sim: &Simulation, cx: &Cx) -> Result<Outcome, RunError> {
        let p = &self.params;
        let n = sim.len() as f64;
        let t = self.timed_seconds;
        let steps = p.steps as f64;
        let mut s = cx.base_summary(sim, sim.steps);
        let gs = if t > 0.0 { n * steps / t } else { 0.0 };
        // Contact-steps/s from the final contact count, so that the ratio of the two
        // speeds is exactly contacts/particles; the mean over the timed steps is
        // `mean_contacts` (equal to within a fraction of a per cent on a resting cake).
        let contacts = sim.contacts() as f64;
        s.set("grain_steps_per_second", gs);
        s.set("contact_steps_per_second", gs * contacts / n.max(1.0));
        s.set("ms_per_step", 1e3 * t / steps);
        // Time per grain-step, the figure compared across cake sizes.
        let grain_steps = (n * steps).max(1.0);
        s.set("ns_per_grain_step", 1e9 * t / grain_steps);
        if let Some(cpu) = self.cpu_seconds {
            // Process CPU time (all threads, 10 ms ticks) per timed step: less sensitive
            // than the wall time to other processes on a shared machine.
            s.set("cpu_ms_per_step", 1e3 * cpu / steps);
            s.set("cpu_ns_per_grain_step", 1e9 * cpu / grain_steps);
        }
        // Stability of the stepped cake: contact events over the whole run and the fastest
        // grain at the end (a cake at rest that stays stable keeps both near zero).
        s.set("contacts_made", sim.ledger.contacts_made);
        s.set("contacts_broken", sim.ledger.contacts_broken);
        let v_max = sim.vel.iter().map(|v| v.norm()).fold(0.0, f64::max);
        s.set("max_speed_m_s", v_max * 1e-2);
        s.set(
            "state_finite",
            sim.pos
                .iter()
                .chain(&sim.vel)
                .chain(&sim.omega)
                .all(|v| v.iter().all(|c| c.is_finite())),
        );
        s.set("timed_steps", p.steps);
        s.set("timed_seconds", t);
        s.set("warmup_steps", p.warmup_steps);
        // The pool the steps ran on: `run::run_scene_with` runs a bench with `threads` set
        // on a pool of that size, any other on the global pool.
        s.set("threads", rayon::current_num_threads() as u64);
        s.set("neighbour_rebuilds", sim.rebuilds - self.rebuilds_before);
        s.set("mean_contacts", self.contact_steps as f64 / steps);
        s.set(
            "candidates_per_contact",
            self.candidate_steps as f64 / (self.contact_steps as f64).max(1.0),
        );
        s.set("skin_radii", sim.skin / sim.material.radius);
        s.set("initial_speed_cm_s", p.initial_speed_cm_s);
        s.set("setup_seconds", self.setup_seconds);
        if !self.fresh {
            eprintln!(
                "warning: the bench run was resumed from a checkpoint: peak_rss_bytes and setup_seconds refer to other processes"
            );
            s.set("resumed", true);
        }
        match (self.rss_after_build, rss()) {
            (Some(build), Some(end)) => {
                // The peak of the process: the build's or the steps' (after the reset,
                // VmHWM holds the steps' alone). Both include the process baseline
                // (binary, libraries, thread stacks).
                let peak = build.peak.max(end.peak);
                s.set("peak_rss_bytes", peak);
                s.set("bytes_per_grain", peak as f64 / n.max(1.0));
                s.set("peak_rss_build_bytes", build.peak);
                s.set("rss_after_build_bytes", build.now);
                s.set("rss_after_steps_bytes", end.now);
                if self.peak_reset && self.fresh {
                    s.set("peak_rss_steps_bytes", end.peak);
                    s.set("bytes_per_grain_steps", end.peak as f64 / n.max(1.0));
                }
            }
            _ => eprintln!(
                "warning: the RSS is not available on this OS (no /proc/self/status): the peak_rss_* and bytes_per_grain keys are left out of the summary"
            ),
        }
        Ok(Outcome {
            summary: s,
            series: Series::default(),
            tables: Vec::new(),
        })
    }
}
