//! Wall time per phase of the step, for the experiment bench scenes (`[output]
//! phase_times = true`): where a run's time goes. Off by default; when on, each phase
//! boundary of a step reads the monotonic clock once (≈ 20–30 ns, against ≈ 200 ns per
//! grain and step), and nothing else changes: the same bits with the clock on or off.
//!
//! Contact making and breaking happen inside the pair and wall kernels (a contact is made
//! or broken where its pair is evaluated), so their time is part of those kernels; the
//! counts are in the ledger (`contacts_made`, `contacts_broken`).

use std::time::Instant;

/// A phase of the step, or the experiment's work between steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Predictor: positions, half-step velocities, rotations, largest displacement.
    Predictor,
    /// Verlet-list rebuild (hash grid and candidate pairs).
    NeighborRebuild,
    /// Pair kernel: forces and torques of every candidate pair, contacts made and broken.
    PairKernel,
    /// Wall kernel: grain–wall contacts, their forces, made and broken.
    WallKernel,
    /// Gather of the far pair sides and the walls, fused with the corrector.
    GatherCorrector,
    /// A step run as one team on two or more threads (predictor, kernels, gather and
    /// corrector fused, with barriers between them).
    TeamStep,
    /// Moving the walls, global velocity damping, the ledger's sums, the wall power.
    StepRest,
    /// The experiment's work between steps: observables, series rows, wall control and
    /// phase changes (everything the driver does besides the step).
    Experiment,
}

impl Phase {
    pub const ALL: [Phase; 8] = [
        Phase::Predictor,
        Phase::NeighborRebuild,
        Phase::PairKernel,
        Phase::WallKernel,
        Phase::GatherCorrector,
        Phase::TeamStep,
        Phase::StepRest,
        Phase::Experiment,
    ];

    /// Summary key stem (`phase_<name>_s`, `phase_<name>_share`).
    pub fn name(self) -> &'static str {
        match self {
            Phase::Predictor => "predictor",
            Phase::NeighborRebuild => "neighbor_rebuild",
            Phase::PairKernel => "pair_kernel",
            Phase::WallKernel => "wall_kernel",
            Phase::GatherCorrector => "gather_corrector",
            Phase::TeamStep => "team_step",
            Phase::StepRest => "step_rest",
            Phase::Experiment => "experiment",
        }
    }
}

/// Accumulated wall time per phase [s].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PhaseClock {
    seconds: [f64; Phase::ALL.len()],
}

impl PhaseClock {
    /// Books the time since `*since` to `phase` and restarts `*since` at now.
    #[inline]
    pub fn lap(&mut self, phase: Phase, since: &mut Instant) {
        let now = Instant::now();
        self.seconds[phase as usize] += (now - *since).as_secs_f64();
        *since = now;
    }

    /// Adds `s` seconds to `phase`.
    pub fn add(&mut self, phase: Phase, s: f64) {
        self.seconds[phase as usize] += s;
    }

    pub fn seconds(&self, phase: Phase) -> f64 {
        self.seconds[phase as usize]
    }

    /// Time of the step's phases alone (every phase but the experiment's) [s].
    pub fn step_seconds(&self) -> f64 {
        Phase::ALL
            .iter()
            .filter(|&&p| p != Phase::Experiment)
            .map(|&p| self.seconds(p))
            .sum()
    }

    pub fn total(&self) -> f64 {
        self.seconds.iter().sum()
    }
}

/// Books the time since `*since` to `phase` in `clock`, when both are there (the clock is
/// on).
#[inline]
pub fn lap(clock: &mut Option<Box<PhaseClock>>, phase: Phase, since: &mut Option<Instant>) {
    if let (Some(c), Some(t)) = (clock.as_deref_mut(), since.as_mut()) {
        c.lap(phase, t);
    }
}

/// Reads the clock only when the phase clock is on: `Some(now)` or `None`.
#[inline]
pub fn start(on: bool) -> Option<Instant> {
    on.then(Instant::now)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn laps_add_up_to_the_elapsed_time_and_leave_other_phases_alone() {
        let mut c = PhaseClock::default();
        let t0 = Instant::now();
        let mut since = t0;
        std::thread::sleep(std::time::Duration::from_millis(2));
        c.lap(Phase::PairKernel, &mut since);
        c.lap(Phase::Predictor, &mut since);
        let elapsed = (since - t0).as_secs_f64();
        assert!(c.seconds(Phase::PairKernel) >= 2e-3);
        assert!(
            (c.total() - elapsed).abs() < 1e-9,
            "{} vs {elapsed}",
            c.total()
        );
        assert_eq!(c.seconds(Phase::WallKernel), 0.0);
        c.add(Phase::Experiment, 1.0);
        assert!((c.total() - c.step_seconds() - 1.0).abs() < 1e-12);
        let names: std::collections::BTreeSet<_> = Phase::ALL.iter().map(|p| p.name()).collect();
        assert_eq!(names.len(), Phase::ALL.len());
    }
}
