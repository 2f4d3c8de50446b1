//! Tensile test ([P] §4.1; model.md §7.2): the sample in a box of walls, top and bottom
//! plates pushed in, contacts reset, then the top plate pulled up at constant speed with
//! the glue on; tension = normal plate force / initial base area, strength = its maximum.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::plates::{PlateRun, PlateSpec, PlateStart, record_strength};
use super::strength::{self, BlockMean, PlateChoice};
use super::{DISSIPATION_COLUMNS, Precompact, Push, dissipation, positive, um};
use crate::engine::Simulation;
use crate::engine::box_walls::{self, BOTTOM, BoxWalls, TOP};
use crate::engine::effects::Glue;
use crate::engine::walls::{Wall, WallModifiers};
use crate::error::{InputError, RunError};
use crate::material::{J_PER_ERG, PA_PER_BA};
use crate::output::{Series, Summary};
use crate::sample::Sample;

type V3 = Vector3<f64>;

/// `[experiment] kind = "tensile"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TensileParams {
    /// Speed of the top plate [cm s⁻¹] (not given in [P]; the original GUI default is 10).
    pub pull_speed_cm_s: f64,
    /// Distance the top plate travels [µm].
    pub pull_distance_um: f64,
    /// Displacement over which the top plate accelerates linearly from rest to the pull
    /// speed [µm] (default 0.3); 0 = constant speed from the first step, as the original
    /// code does. A velocity step launches a stress wave of ρ c v (acoustic impedance ×
    /// speed), kPa-sized at 10 cm/s, which breaks bonds before the quasi-static peak (T
    /// measured 30–50 % low at φ = 0.27–0.40) or passes for the peak in compact cakes; a
    /// ramp longer than the wave's transit (t_r = 2 d_r / v ≫ L / c) removes it
    /// (docs/experiments.md, "Start of the pull").
    pub pull_ramp_um: f64,
    /// Push phase (`[experiment.push]`).
    pub push: Push,
    /// Side walls during push and pull (frictionless, adhesive: model.md §4.6).
    pub side_walls: bool,
    /// Gap between the outermost grain surface and a fitted wall, in radii.
    pub gap_radii: f64,
    /// Steps per block average of the plate forces (one series row per block).
    pub window_steps: u64,
    /// Width of the moving average over displacement used to find the peak [µm].
    pub peak_smoothing_um: f64,
    /// Which plate's curve defines the strength.
    pub plate: PlateChoice,
    /// A rupture closer than this to a plate (in radii) is flagged `rupture_at_plate`.
    pub plate_zone_radii: f64,
    /// Stop early once the tension stayed below this fraction of its maximum for 0.5 µm.
    pub stop_below_fraction: Option<f64>,
    /// The early stop is considered only beyond this pull displacement [µm]: the first
    /// blocks carry the elastic ringing the push left behind, whose spike must not pass
    /// for the peak (a porous cake stopped at 0.03 µm before its real peak at 6 µm).
    pub stop_after_um: f64,
    /// Compact the sample first (static compaction, model.md §6.4): `[experiment.precompact]`.
    pub precompact: Option<Precompact>,
}

impl Default for TensileParams {
    fn default() -> Self {
        Self {
            pull_speed_cm_s: 10.0,
            pull_distance_um: 10.0,
            pull_ramp_um: super::DEFAULT_RAMP_UM,
            push: Push::default(),
            side_walls: true,
            gap_radii: box_walls::DEFAULT_GAP_RADII,
            window_steps: 100,
            peak_smoothing_um: 0.05,
            plate: PlateChoice::Mean,
            plate_zone_radii: 3.0,
            stop_below_fraction: None,
            stop_after_um: 1.0,
            precompact: None,
        }
    }
}

impl TensileParams {
    pub fn validate(&self) -> Result<(), InputError> {
        positive(
            "experiment.pull_speed_cm_s",
            self.pull_speed_cm_s,
            "give the plate speed in cm/s (e.g. 10)",
        )?;
        positive(
            "experiment.pull_distance_um",
            self.pull_distance_um,
            "give the pull distance in µm",
        )?;
        super::validate_ramp("experiment.pull_ramp_um", self.pull_ramp_um)?;
        self.push.validate("experiment.push")?;
        if !(self.gap_radii.is_finite() && self.gap_radii >= 0.0) {
            return Err(InputError::invalid(
                "experiment.gap_radii",
                "must be a non-negative number of radii (default 1e-4)",
            ));
        }
        super::validate_averaging(self.window_steps, self.peak_smoothing_um)?;
        if let Some(f) = self.stop_below_fraction
            && !(f > 0.0 && f < 1.0)
        {
            return Err(InputError::invalid(
                "experiment.stop_below_fraction",
                "must lie in (0, 1)",
            ));
        }
        if !(self.stop_after_um.is_finite() && self.stop_after_um >= 0.0) {
            return Err(InputError::invalid(
                "experiment.stop_after_um",
                "must be a non-negative pull displacement in µm (default 1)",
            ));
        }
        if let Some(p) = &self.precompact {
            p.validate()?;
        }
        Ok(())
    }
}

/// The tensile test's part of a [`PlateRun`]: the pull.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct TensileSpec(pub TensileParams);

/// The tensile test as a resumable driver.
pub(crate) type Tensile = PlateRun<TensileSpec>;

impl Tensile {
    /// Starts the test on `sim` (its current sample, no walls), with `glue` at the plates.
    pub fn start(
        glue: Glue,
        sim: &mut Simulation,
        p: &TensileParams,
        wall_seconds: f64,
    ) -> Result<Self, RunError> {
        PlateRun::new(TensileSpec(p.clone()), glue, sim, wall_seconds)
    }
}

/// The pull: its start state and loop state.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct Pull {
    nc_push: f64,
    /// The sample at the start of the pull (positions and contacts).
    #[serde(with = "crate::checkpoint::sample_serde")]
    start: Sample,
    touch_top: u64,
    touch_bottom: u64,
    /// Plate heights at the start of the pull [cm].
    bottom0: f64,
    top0: f64,
    /// Dissipation channels at the start of the pull [erg].
    diss0: [f64; 9],
    t_pull: f64,
    /// Pull steps done.
    k: u64,
    block: BlockMean,
    ever_broken: Vec<bool>,
    xs: Vec<f64>,
    tops: Vec<f64>,
    bots: Vec<f64>,
    max_mean: f64,
    below_since: Option<f64>,
    stopped_early: bool,
    series: Series,
}

/// Side walls of the tensile box: frictionless, adhesive (model.md §4.6).
const SIDE: WallModifiers = WallModifiers {
    compression: 1.0,
    rolling: 0.0,
    sliding: 0.0,
    twisting: 1.0,
};

/// Grains whose centre is closer than r to wall `k`.
fn touching(sim: &Simulation, k: usize) -> u64 {
    let r = sim.material.radius;
    sim.pos
        .iter()
        .filter(|x| sim.walls[k].distance(x) < r)
        .count() as u64
}

impl TensileSpec {
    /// Speed of the top plate during pull step `k` (0-based) [cm s⁻¹].
    fn pull_speed(&self, k: u64, dt: f64) -> f64 {
        super::ramped_speed(self.0.pull_speed_cm_s, self.0.pull_ramp_um, k, dt)
    }
}

impl PlateSpec for TensileSpec {
    type Main = Pull;
    const NAME: &'static str = "tensile";

    fn precompact(&self) -> Option<&Precompact> {
        self.0.precompact.as_ref()
    }

    fn push(&self) -> &Push {
        &self.0.push
    }

    fn fit_box(&self, sim: &Simulation) -> Result<(BoxWalls, Vec<Wall>), InputError> {
        let p = &self.0;
        let bx = box_walls::fit_box(&sim.pos, &sim.material, p.gap_radii, p.side_walls, SIDE)?;
        let walls = bx.walls.clone();
        Ok((bx, walls))
    }

    fn main_steps(&self, dt: f64) -> u64 {
        let p = &self.0;
        super::ramped_steps(p.pull_distance_um, p.pull_ramp_um, p.pull_speed_cm_s, dt)
    }

    fn begin(&self, sim: &mut Simulation, _: &PlateStart) -> Pull {
        let start = sim.to_sample(Default::default());
        let mut cols = vec![
            "time_s",
            "displacement_um",
            "gap_um",
            "tension_top_Pa",
            "tension_bottom_Pa",
            "tension_mean_Pa",
            "n_c",
            "contacts_broken",
            "contacts_made",
        ];
        if sim.effects.ledger {
            cols.extend(DISSIPATION_COLUMNS);
        }
        let pull = Pull {
            nc_push: sim.coordination_number(),
            ever_broken: vec![false; start.contacts.len()],
            start,
            touch_top: touching(sim, TOP),
            touch_bottom: touching(sim, BOTTOM),
            bottom0: sim.walls[BOTTOM].position.y,
            top0: sim.walls[TOP].position.y,
            diss0: dissipation(&sim.ledger),
            t_pull: sim.time,
            k: 0,
            block: BlockMean::new(2),
            xs: Vec::new(),
            tops: Vec::new(),
            bots: Vec::new(),
            max_mean: f64::NEG_INFINITY,
            below_since: None,
            stopped_early: false,
            series: Series::new(&cols),
        };
        sim.walls[TOP].velocity = V3::new(0.0, self.pull_speed(0, sim.dt), 0.0);
        pull
    }

    fn step(
        &self,
        pull: &mut Pull,
        at: &PlateStart,
        sim: &mut Simulation,
    ) -> Result<bool, RunError> {
        let p = &self.0;
        let n = at.fit.main_steps;
        if pull.stopped_early || pull.k >= n {
            return Ok(false);
        }
        sim.walls[TOP].velocity = V3::new(0.0, self.pull_speed(pull.k, sim.dt), 0.0);
        sim.step()?;
        pull.k += 1;
        let k = pull.k;
        let area = at.fit.area;
        let tension = |sim: &Simulation, w: usize| {
            sim.walls[w].force.dot(&sim.walls[w].normal) / area * PA_PER_BA
        };
        // [P] §4.1: the normal component of the force on each plate; positive = tension.
        pull.block.add(&[tension(sim, TOP), tension(sim, BOTTOM)]);
        if !(k.is_multiple_of(p.window_steps) || k == n) {
            return Ok(true);
        }
        let v = pull.block.take();
        let disp = um(sim.walls[TOP].position.y - pull.top0);
        let mean = 0.5 * (v[0] + v[1]);
        let mut row = vec![
            sim.time,
            disp,
            um(sim.walls[TOP].position.y - sim.walls[BOTTOM].position.y),
            v[0],
            v[1],
            mean,
            sim.coordination_number(),
            (sim.ledger.contacts_broken - at.broken0) as f64,
            (sim.ledger.contacts_made - at.made0) as f64,
        ];
        if sim.effects.ledger {
            let unit = sim.material.energy_unit();
            let d = dissipation(&sim.ledger);
            row.extend(d.iter().zip(&pull.diss0).map(|(a, b)| (a - b) / unit));
        }
        pull.series.push(row);
        strength::mark_broken(
            &pull.start,
            &sim.to_sample(Default::default()),
            &mut pull.ever_broken,
        );
        pull.xs.push(disp);
        pull.tops.push(v[0]);
        pull.bots.push(v[1]);
        pull.max_mean = pull.max_mean.max(mean);
        if let Some(f) = p.stop_below_fraction
            && disp >= p.stop_after_um
        {
            if pull.max_mean > 0.0 && mean < f * pull.max_mean {
                let since = *pull.below_since.get_or_insert(disp);
                if disp - since >= 0.5 {
                    pull.stopped_early = true;
                }
            } else {
                pull.below_since = None;
            }
        }
        Ok(true)
    }

    fn finish(
        &self,
        mut pull: Pull,
        at: &PlateStart,
        glue: &Glue,
        s: &mut Summary,
        sim: &Simulation,
    ) -> Series {
        let p = &self.0;
        let m = &sim.material;
        let r = m.radius;
        let end = sim.to_sample(Default::default());
        strength::mark_broken(&pull.start, &end, &mut pull.ever_broken);
        let (bottom0, top0) = (pull.bottom0, pull.top0);
        let rupture = strength::locate_rupture(
            &pull.start,
            &pull.ever_broken,
            &end,
            r,
            bottom0,
            top0,
            sim.walls[BOTTOM].position.y,
            sim.walls[TOP].position.y,
            1.2 * r,
            p.plate_zone_radii * r,
        );
        let st = strength::extract(
            &pull.xs,
            &pull.tops,
            &pull.bots,
            p.peak_smoothing_um,
            p.plate,
        );
        if let Some(st) = st {
            record_strength(s, "tensile", "pull", &st, st.at);
        }
        s.set("coordination_number_before_reset", at.nc_before_reset);
        s.set("coordination_number_after_push", pull.nc_push);
        s.set("gap_at_pull_start_um", um(top0 - bottom0));
        s.set("wall_contacts_after_push", at.wall_contacts_push);
        s.set("grains_touching_top_at_pull_start", pull.touch_top);
        s.set("grains_touching_bottom_at_pull_start", pull.touch_bottom);
        s.set("pull_steps", pull.k);
        s.set("pull_speed_cm_s", p.pull_speed_cm_s);
        s.set("pull_ramp_um", p.pull_ramp_um);
        s.set("pull_distance_um", um(sim.walls[TOP].position.y - top0));
        s.set("pull_time_s", sim.time - pull.t_pull);
        s.set("stopped_early", pull.stopped_early);
        s.set("glue_distance_radii", glue.distance_radii);
        s.set("rupture_separated", rupture.separated);
        s.set(
            "broken_bonds_per_half_radius_layer",
            rupture.broken_histogram.clone(),
        );
        s.set("rupture_height_fraction", rupture.height_fraction);
        s.set("rupture_plate_distance_um", um(rupture.plate_distance));
        s.set("rupture_at_plate", rupture.at_plate);
        s.set("rupture_crossing_bonds", rupture.crossing_bonds as u64);
        // n bonds × F_c (projected on the pull axis) / area: what the crack should need.
        s.set(
            "rupture_bond_strength_Pa",
            rupture.crossing_projection * m.pair.f_c * m.normal_modifier / at.fit.area * PA_PER_BA,
        );
        if sim.effects.ledger {
            let d = dissipation(&sim.ledger);
            for (name, (a, b)) in [
                "rolling", "sliding", "twisting", "damping", "contact", "wall", "total",
            ]
            .iter()
            .zip(d.iter().zip(&pull.diss0))
            {
                s.set(&format!("dissipated_{name}_J"), (a - b) * J_PER_ERG);
            }
        }
        pull.series
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramped_pull_travels_the_pull_distance() {
        let dt = 2e-10; // [s]
        for ramp in [0.0, 0.05, 0.3, 1.0] {
            let spec = TensileSpec(TensileParams {
                pull_speed_cm_s: 10.0,
                pull_distance_um: 2.0,
                pull_ramp_um: ramp,
                ..Default::default()
            });
            let n = spec.main_steps(dt);
            let d: f64 = (0..n).map(|k| spec.pull_speed(k, dt) * dt).sum::<f64>()
                / crate::material::CM_PER_UM;
            // One step moves the plate v Δt = 2e-5 µm: the travel is D to within a step.
            assert!((d - 2.0).abs() < 5e-5, "ramp {ramp} µm: travelled {d} µm");
            assert_eq!(spec.pull_speed(n - 1, dt), 10.0, "ends at the pull speed");
        }
    }

    #[test]
    fn negative_ramp_is_refused_by_name() {
        let p = TensileParams {
            pull_ramp_um: -1.0,
            ..Default::default()
        };
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("experiment.pull_ramp_um"), "{e}");
    }
}
