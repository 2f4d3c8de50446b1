//! Tensile test ([P] §4.1; md-model §7.2): the sample in a box of walls, top and bottom
//! plates pushed in, contacts reset, then the top plate pulled up at constant speed with
//! the glue on; tension = normal plate force / initial base area, strength = its maximum.

use std::time::Instant;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::box_walls::{self, BOTTOM, TOP};
use super::strength::{self, BlockMean, PlateChoice};
use super::{
    DISSIPATION_COLUMNS, Outcome, Precompact, Push, dissipation, positive, push_plates, um,
};
use crate::effects::Glue;
use crate::engine::Simulation;
use crate::error::{InputError, RunError};
use crate::material::{J_PER_ERG, PA_PER_BA};
use crate::observe;
use crate::output::Series;
use crate::scene::Scene;
use crate::walls::WallModifiers;

type V3 = Vector3<f64>;

/// `[experiment] kind = "tensile"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TensileParams {
    /// Speed of the top plate [cm s⁻¹] (not given in [P]; the original GUI default is 10).
    pub pull_speed_cm_s: f64,
    /// Distance the top plate travels [µm].
    pub pull_distance_um: f64,
    /// Push phase (`[experiment.push]`).
    pub push: Push,
    /// Side walls during push and pull (frictionless, adhesive: md-model §4.6).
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
    /// Compact the sample first (static compaction, md-model §6.4): `[experiment.precompact]`.
    pub precompact: Option<Precompact>,
}

impl Default for TensileParams {
    fn default() -> Self {
        Self {
            pull_speed_cm_s: 10.0,
            pull_distance_um: 10.0,
            push: Push::default(),
            side_walls: true,
            gap_radii: box_walls::DEFAULT_GAP_RADII,
            window_steps: 100,
            peak_smoothing_um: 0.05,
            plate: PlateChoice::Mean,
            plate_zone_radii: 3.0,
            stop_below_fraction: None,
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
        if let Some(p) = &self.precompact {
            p.validate()?;
        }
        Ok(())
    }
}

/// The glue of the pull: the scene's `[effects.glue]`, else the paper's (κ_max = 2 over 8 r).
pub(crate) fn pull_glue(scene: &Scene) -> Glue {
    scene.effects.glue.unwrap_or_default()
}

/// Runs the tensile test on `sim` (its current sample, no walls).
pub fn run(
    scene: &Scene,
    sim: &mut Simulation,
    p: &TensileParams,
    quiet: bool,
) -> Result<Outcome, RunError> {
    let t0 = Instant::now();
    let m = sim.material.clone();
    let r = m.radius;
    let glue = pull_glue(scene);
    sim.set_glue(None)?;
    let mut summary_extra = crate::output::Summary::default();
    if let Some(pc) = &p.precompact {
        let info = super::compression::compact(sim, pc, quiet)?;
        info.record(&mut summary_extra);
    }
    let s0 = sim.to_sample(Default::default());
    let phi0 = observe::phi_bulk(&s0, &m, observe::DEFAULT_INSET_RADII);
    let nc0 = sim.coordination_number();
    let side = WallModifiers {
        compression: 1.0,
        rolling: 0.0,
        sliding: 0.0,
        twisting: 1.0,
    };
    let bx = box_walls::fit_box(&sim.pos, &m, p.gap_radii, p.side_walls, side)?;
    let area = bx.base_area();
    let phi_box0 = box_walls::phi_box(sim.len(), &m, &bx.size);
    sim.set_walls(bx.walls.clone())?;
    let per_wall = p.push.per_wall(phi0, r);
    let push_steps_est = p.push.estimated_steps(per_wall, sim.dt);
    let pull_steps = (p.pull_distance_um * crate::material::CM_PER_UM
        / (p.pull_speed_cm_s * sim.dt))
        .ceil() as u64;
    let pb = crate::run::progress_bar(push_steps_est + pull_steps, &scene.scene.name, quiet);
    let push_steps = push_plates(sim, per_wall, p.push.speed_cm_s, p.push.hold_steps, &pb)?;
    let wall_contacts_push = sim.wall_contacts();
    // md-model §7.1: stretched bonds are lost and every spring relaxed before the pull.
    sim.reset_contacts()?;
    let nc_push = sim.coordination_number();
    sim.walls[BOTTOM].glue = true;
    sim.walls[TOP].glue = true;
    sim.set_glue(Some(glue))?;
    let start = sim.to_sample(Default::default());
    let touching = |sim: &Simulation, k: usize| {
        sim.pos
            .iter()
            .filter(|x| sim.walls[k].distance(x) < r)
            .count()
    };
    let (touch_top, touch_bottom) = (touching(sim, TOP), touching(sim, BOTTOM));
    let (bottom0, top0) = (sim.walls[BOTTOM].position.y, sim.walls[TOP].position.y);
    let (made0, broken0) = (sim.ledger.contacts_made, sim.ledger.contacts_broken);
    let diss0 = dissipation(&sim.ledger);
    let unit = m.energy_unit();
    let ledger = sim.effects.ledger;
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
    if ledger {
        cols.extend(DISSIPATION_COLUMNS);
    }
    let mut series = Series::new(&cols);
    sim.walls[TOP].velocity = V3::new(0.0, p.pull_speed_cm_s, 0.0);
    let t_pull = sim.time;
    let mut block = BlockMean::new(2);
    let mut ever_broken = vec![false; start.contacts.len()];
    let (mut xs, mut tops, mut bots) = (Vec::new(), Vec::new(), Vec::new());
    let mut max_mean = f64::NEG_INFINITY;
    let mut below_since: Option<f64> = None;
    let mut stopped_early = false;
    let tension = |sim: &Simulation, k: usize| {
        sim.walls[k].force.dot(&sim.walls[k].normal) / area * PA_PER_BA
    };
    for k in 1..=pull_steps {
        sim.step()?;
        // [P] §4.1: the normal component of the force on each plate; positive = tension.
        block.add(&[tension(sim, TOP), tension(sim, BOTTOM)]);
        if k % p.window_steps == 0 || k == pull_steps {
            let v = block.take();
            let disp = um(sim.walls[TOP].position.y - top0);
            let mean = 0.5 * (v[0] + v[1]);
            let mut row = vec![
                sim.time,
                disp,
                um(sim.walls[TOP].position.y - sim.walls[BOTTOM].position.y),
                v[0],
                v[1],
                mean,
                sim.coordination_number(),
                (sim.ledger.contacts_broken - broken0) as f64,
                (sim.ledger.contacts_made - made0) as f64,
            ];
            if ledger {
                let d = dissipation(&sim.ledger);
                row.extend(d.iter().zip(&diss0).map(|(a, b)| (a - b) / unit));
            }
            series.push(row);
            strength::mark_broken(&start, &sim.to_sample(Default::default()), &mut ever_broken);
            xs.push(disp);
            tops.push(v[0]);
            bots.push(v[1]);
            pb.set_position(push_steps + k);
            max_mean = max_mean.max(mean);
            if let Some(f) = p.stop_below_fraction {
                if max_mean > 0.0 && mean < f * max_mean {
                    let since = *below_since.get_or_insert(disp);
                    if disp - since >= 0.5 {
                        stopped_early = true;
                        break;
                    }
                } else {
                    below_since = None;
                }
            }
        }
    }
    pb.finish_and_clear();
    let end = sim.to_sample(Default::default());
    strength::mark_broken(&start, &end, &mut ever_broken);
    let zone = p.plate_zone_radii * r;
    let rupture = strength::locate_rupture(
        &start,
        &ever_broken,
        &end,
        r,
        bottom0,
        top0,
        sim.walls[BOTTOM].position.y,
        sim.walls[TOP].position.y,
        1.2 * r,
        zone,
    );
    let st = strength::extract(&xs, &tops, &bots, p.peak_smoothing_um, p.plate);
    let wall = t0.elapsed().as_secs_f64();
    let mut s = crate::run::base_summary(scene, sim, sim.steps, wall);
    for (k, v) in summary_extra.0 {
        s.0.insert(k, v);
    }
    s.set("experiment", "tensile");
    if let Some(st) = st {
        s.set("tensile_strength_Pa", st.strength);
        s.set("peak_displacement_um", st.at);
        s.set("tensile_strength_top_Pa", st.top);
        s.set("tensile_strength_bottom_Pa", st.bottom);
        s.set("plate_spread_rel", st.spread_rel);
        s.set("tensile_strength_unsmoothed_Pa", st.raw);
        s.set("peak_at_end_of_pull", st.at_end);
    }
    s.set("filling_factor", phi0);
    s.set("filling_factor_box", phi_box0);
    s.set("coordination_number", nc0);
    s.set("coordination_number_after_push", nc_push);
    s.set("coordination_number_final", sim.coordination_number());
    s.set(
        "base_area_um2",
        area / (crate::material::CM_PER_UM * crate::material::CM_PER_UM),
    );
    s.set(
        "sample_size_um",
        vec![um(bx.size.x), um(bx.size.y), um(bx.size.z)],
    );
    s.set("gap_at_pull_start_um", um(top0 - bottom0));
    s.set("push_distance_per_wall_um", um(per_wall));
    s.set("push_steps", push_steps);
    s.set("wall_contacts_after_push", wall_contacts_push as u64);
    s.set("grains_touching_top_at_pull_start", touch_top as u64);
    s.set("grains_touching_bottom_at_pull_start", touch_bottom as u64);
    s.set("pull_steps", sim.steps - push_steps);
    s.set("pull_speed_cm_s", p.pull_speed_cm_s);
    s.set("pull_distance_um", um(sim.walls[TOP].position.y - top0));
    s.set("pull_time_s", sim.time - t_pull);
    s.set("stopped_early", stopped_early);
    s.set("glue_kappa_max", glue.kappa_max);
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
        rupture.crossing_projection * m.pair.f_c * m.normal_modifier / area * PA_PER_BA,
    );
    s.set("contacts_broken", sim.ledger.contacts_broken - broken0);
    s.set("contacts_made", sim.ledger.contacts_made - made0);
    if ledger {
        let d = dissipation(&sim.ledger);
        for (name, (a, b)) in [
            "rolling", "sliding", "twisting", "damping", "contact", "wall", "total",
        ]
        .iter()
        .zip(d.iter().zip(&diss0))
        {
            s.set(&format!("dissipated_{name}_J"), (a - b) * J_PER_ERG);
        }
    }
    Ok(Outcome {
        summary: s,
        series,
        tables: Vec::new(),
    })
}
