//! Static precompaction before a tensile or shear test (`[experiment.precompact]`; [P]
//! §3.1, docs/model.md §6.4): the sample in a fitted six-wall box, one leg of the sample
//! generator's static compaction ([`crate::generate::compaction::CompactionLeg`]) with the
//! top wall moving down until φ_box reaches the target, a hold, then the walls removed. The
//! sample stays in the simulation.

use serde::{Deserialize, Serialize};

use super::positive;
use crate::engine::Simulation;
use crate::engine::box_walls::{self, TOP};
use crate::engine::walls::WallModifiers;
use crate::error::{InputError, RunError};
use crate::generate::compaction::{
    CompactionLeg, CompactionMode, DEFAULT_WALL_FRICTION, DEFAULT_WALL_SPEED_CM_S, LegStep,
    PhiMeasure, WallDrive,
};
use crate::output::Summary;

/// `[experiment.precompact]`: static compaction before a tensile or shear test.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Precompact {
    /// φ_box to reach.
    pub target_phi: f64,
    pub wall_speed_cm_s: f64,
    pub side_rolling: f64,
    pub side_sliding: f64,
    /// Steps with the walls held still at the target before they are removed.
    pub hold_steps: u64,
    pub gap_radii: f64,
}

impl Default for Precompact {
    fn default() -> Self {
        Self {
            target_phi: 0.3,
            wall_speed_cm_s: DEFAULT_WALL_SPEED_CM_S,
            side_rolling: DEFAULT_WALL_FRICTION,
            side_sliding: DEFAULT_WALL_FRICTION,
            hold_steps: 0,
            gap_radii: box_walls::DEFAULT_GAP_RADII,
        }
    }
}

impl Precompact {
    pub fn validate(&self) -> Result<(), InputError> {
        positive(
            "experiment.precompact.wall_speed_cm_s",
            self.wall_speed_cm_s,
            "give the compaction speed in cm/s (paper: 1)",
        )?;
        if !(self.target_phi > 0.0 && self.target_phi < 0.74) {
            return Err(InputError::invalid(
                "experiment.precompact.target_phi",
                "must lie in (0, 0.74)",
            ));
        }
        Ok(())
    }
}

/// What a compaction reached.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct CompactInfo {
    pub phi_start: f64,
    pub phi_reached: f64,
    pub steps: u64,
    pub pressure_pa: f64,
    pub wall_seconds: f64,
}

impl CompactInfo {
    pub fn record(&self, s: &mut Summary) {
        s.set("precompact_phi_box_start", self.phi_start);
        s.set("precompact_phi_box_reached", self.phi_reached);
        s.set("precompact_steps", self.steps);
        s.set("precompact_final_pressure_Pa", self.pressure_pa);
        s.set("precompact_wall_seconds", self.wall_seconds);
    }
}

/// The precompaction as resumable state.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct Precompaction {
    leg: CompactionLeg,
    drive: WallDrive,
    /// Steps done [-].
    steps: u64,
    /// φ_box of the fitted box [-].
    phi_start: f64,
    /// Interior x and z extent of the box [cm] (the side walls do not move).
    lateral: (f64, f64),
    /// The run's wall clock at the start [s].
    wall_start: f64,
    /// Rough number of steps (progress bars).
    estimate: u64,
}

impl Precompaction {
    /// Fits the box and starts the top wall; `wall_seconds` = the run's wall clock [s].
    pub(crate) fn start(
        sim: &mut Simulation,
        p: &Precompact,
        wall_seconds: f64,
    ) -> Result<Self, RunError> {
        let side = WallModifiers {
            compression: 1.0,
            rolling: p.side_rolling,
            sliding: p.side_sliding,
            twisting: 1.0,
        };
        let bx = box_walls::fit_box(&sim.pos, &sim.material, p.gap_radii, true, side)?;
        let phi_start = box_walls::phi_box(sim.len(), &sim.material, &bx.size);
        let lateral = (bx.size.x, bx.size.z);
        sim.set_walls(bx.walls)?;
        let h_end = bx.size.y * phi_start / p.target_phi;
        let estimate = ((bx.size.y - h_end).max(0.0) / (p.wall_speed_cm_s * sim.dt)) as u64;
        // φ_box is the stop measure: the original code's criterion for its compaction box.
        let drive = WallDrive {
            mode: CompactionMode::Uniaxial,
            wall_speed_cm_s: p.wall_speed_cm_s,
            measure: PhiMeasure::Box,
            hold_steps: p.hold_steps,
        };
        drive.set_motion(sim, true);
        Ok(Self {
            leg: CompactionLeg::new(p.target_phi),
            drive,
            steps: 0,
            phi_start,
            lateral,
            wall_start: wall_seconds,
            estimate,
        })
    }

    pub(crate) fn estimate(&self) -> u64 {
        self.estimate.max(self.steps) + self.drive.hold_steps
    }

    /// One step; when the leg is over, removes the walls and hands back what was reached.
    pub(crate) fn step(
        &mut self,
        sim: &mut Simulation,
        wall_seconds: f64,
    ) -> Result<Option<CompactInfo>, RunError> {
        match self.leg.advance(sim, &self.drive, None)? {
            LegStep::Stepped => {
                self.steps += 1;
                Ok(None)
            }
            LegStep::TooThin(phi) => Err(InputError::invalid(
                "experiment.precompact.target_phi",
                format!(
                    "the box is thinner than 4 r at φ_box = {phi:.4} before the target {} was reached: give a lower target_phi or a thicker sample",
                    self.leg.target()
                ),
            )
            .into()),
            LegStep::Reached(phi) => {
                let area = self.lateral.0 * self.lateral.1;
                let pressure_pa = sim.walls[TOP].normal_pressure_pa(area);
                sim.set_walls(Vec::new())?;
                Ok(Some(CompactInfo {
                    phi_start: self.phi_start,
                    phi_reached: phi,
                    steps: self.steps,
                    pressure_pa,
                    wall_seconds: wall_seconds - self.wall_start,
                }))
            }
        }
    }
}
