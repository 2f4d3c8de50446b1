//! Shear test ([P] §5.1; md-model §7.3): a 6-wall box fitted only to measure the base
//! area, then top and bottom plates only; plates pushed in, contacts reset, the top plate
//! moved along +x at constant speed with fixed vertical positions and the glue on.
//! Shear strength = maximum tangential traction; the normal load is recorded.

use std::time::Instant;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::box_walls::{self, BOTTOM, TOP};
use super::strength::{self, BlockMean, PlateChoice};
use super::{Outcome, Precompact, Push, positive, push_plates, um};
use crate::engine::Simulation;
use crate::error::{InputError, RunError};
use crate::material::{CM_PER_UM, PA_PER_BA};
use crate::observe;
use crate::output::Series;
use crate::scene::Scene;
use crate::walls::WallModifiers;

type V3 = Vector3<f64>;

/// `[experiment] kind = "shear"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShearParams {
    /// Tangential speed of the top plate along +x [cm s⁻¹] (0 allowed with `steps`).
    pub shear_speed_cm_s: f64,
    /// Distance the top plate travels [µm].
    pub shear_distance_um: f64,
    /// Run exactly this many shear steps instead (required when the speed is 0).
    pub steps: Option<u64>,
    pub push: Push,
    pub gap_radii: f64,
    pub window_steps: u64,
    pub peak_smoothing_um: f64,
    pub plate: PlateChoice,
    pub precompact: Option<Precompact>,
}

impl Default for ShearParams {
    fn default() -> Self {
        Self {
            shear_speed_cm_s: 10.0,
            shear_distance_um: 10.0,
            steps: None,
            push: Push::default(),
            gap_radii: box_walls::DEFAULT_GAP_RADII,
            window_steps: 100,
            peak_smoothing_um: 0.05,
            plate: PlateChoice::Mean,
            precompact: None,
        }
    }
}

impl ShearParams {
    pub fn validate(&self) -> Result<(), InputError> {
        if !(self.shear_speed_cm_s.is_finite() && self.shear_speed_cm_s >= 0.0) {
            return Err(InputError::invalid(
                "experiment.shear_speed_cm_s",
                "must be a non-negative speed in cm/s (e.g. 10)",
            ));
        }
        if self.shear_speed_cm_s == 0.0 && self.steps.is_none() {
            return Err(InputError::invalid(
                "experiment.steps",
                "a shear speed of 0 needs `steps` (the distance never ends)",
            ));
        }
        if self.steps.is_none() {
            positive(
                "experiment.shear_distance_um",
                self.shear_distance_um,
                "give the shear distance in µm",
            )?;
        }
        self.push.validate("experiment.push")?;
        super::validate_averaging(self.window_steps, self.peak_smoothing_um)?;
        if let Some(p) = &self.precompact {
            p.validate()?;
        }
        Ok(())
    }
}

/// Runs the shear test on `sim` (its current sample, no walls).
pub fn run(
    scene: &Scene,
    sim: &mut Simulation,
    p: &ShearParams,
    quiet: bool,
) -> Result<Outcome, RunError> {
    let t0 = Instant::now();
    let m = sim.material.clone();
    let r = m.radius;
    let glue = super::tensile::pull_glue(scene);
    sim.set_glue(None)?;
    let mut extra = crate::output::Summary::default();
    if let Some(pc) = &p.precompact {
        super::compression::compact(sim, pc, quiet)?.record(&mut extra);
    }
    let s0 = sim.to_sample(Default::default());
    let phi0 = observe::phi_bulk(&s0, &m, observe::DEFAULT_INSET_RADII);
    let nc0 = sim.coordination_number();
    // md-model §7.3 step 1: the 6-wall box only measures the area; top and bottom remain.
    let bx = box_walls::fit_box(&sim.pos, &m, p.gap_radii, true, WallModifiers::default())?;
    let area = bx.base_area();
    sim.set_walls(bx.walls[..2].to_vec())?;
    let per_wall = p.push.per_wall(phi0, r);
    let shear_steps = p.steps.unwrap_or_else(|| {
        (p.shear_distance_um * CM_PER_UM / (p.shear_speed_cm_s * sim.dt)).ceil() as u64
    });
    let push_est = p.push.estimated_steps(per_wall, sim.dt);
    let pb = crate::run::progress_bar(push_est + shear_steps, &scene.scene.name, quiet);
    let push_steps = push_plates(sim, per_wall, p.push.speed_cm_s, p.push.hold_steps, &pb)?;
    sim.reset_contacts()?;
    sim.walls[BOTTOM].glue = true;
    sim.walls[TOP].glue = true;
    sim.set_glue(Some(glue))?;
    let x0 = sim.walls[TOP].position.x;
    let (made0, broken0) = (sim.ledger.contacts_made, sim.ledger.contacts_broken);
    let mut series = Series::new(&[
        "time_s",
        "displacement_um",
        "traction_top_Pa",
        "traction_bottom_Pa",
        "traction_mean_Pa",
        "normal_load_top_Pa",
        "normal_load_bottom_Pa",
        "n_c",
        "contacts_broken",
        "contacts_made",
    ]);
    sim.walls[TOP].velocity = V3::new(p.shear_speed_cm_s, 0.0, 0.0);
    let mut block = BlockMean::new(4);
    let (mut xs, mut tops, mut bots) = (Vec::new(), Vec::new(), Vec::new());
    let (mut normal_sum, mut normal_n) = (0.0, 0usize);
    let mut max_abs: f64 = 0.0;
    for k in 1..=shear_steps {
        sim.step()?;
        // Traction = tangential force resisting the plate's motion / initial base area
        // ([P] §5.1); normal load = compressive normal force / area.
        let ft = -sim.walls[TOP].force.x / area * PA_PER_BA;
        let fb = sim.walls[BOTTOM].force.x / area * PA_PER_BA;
        block.add(&[
            ft,
            fb,
            sim.walls[TOP].normal_pressure_pa(area),
            sim.walls[BOTTOM].normal_pressure_pa(area),
        ]);
        if k % p.window_steps == 0 || k == shear_steps {
            let v = block.take();
            let disp = um(sim.walls[TOP].position.x - x0);
            series.push(vec![
                sim.time,
                disp,
                v[0],
                v[1],
                0.5 * (v[0] + v[1]),
                v[2],
                v[3],
                sim.coordination_number(),
                (sim.ledger.contacts_broken - broken0) as f64,
                (sim.ledger.contacts_made - made0) as f64,
            ]);
            // Zero speed: index by step so the curve still has an abscissa.
            xs.push(if p.shear_speed_cm_s > 0.0 {
                disp
            } else {
                k as f64
            });
            tops.push(v[0]);
            bots.push(v[1]);
            max_abs = max_abs.max(v[0].abs()).max(v[1].abs());
            normal_sum += 0.5 * (v[2] + v[3]);
            normal_n += 1;
            pb.set_position(push_steps + k);
        }
    }
    pb.finish_and_clear();
    let st = strength::extract(
        &xs,
        &tops,
        &bots,
        if p.shear_speed_cm_s > 0.0 {
            p.peak_smoothing_um
        } else {
            0.0
        },
        p.plate,
    );
    let wall = t0.elapsed().as_secs_f64();
    let mut s = crate::run::base_summary(scene, sim, sim.steps, wall);
    for (k, v) in extra.0 {
        s.0.insert(k, v);
    }
    s.set("experiment", "shear");
    if let Some(st) = st {
        s.set("shear_strength_Pa", st.strength);
        s.set(
            "peak_displacement_um",
            if p.shear_speed_cm_s > 0.0 { st.at } else { 0.0 },
        );
        s.set("shear_strength_top_Pa", st.top);
        s.set("shear_strength_bottom_Pa", st.bottom);
        s.set("plate_spread_rel", st.spread_rel);
        s.set("shear_strength_unsmoothed_Pa", st.raw);
        s.set("peak_at_end_of_shear", st.at_end);
    }
    s.set("max_abs_traction_Pa", max_abs);
    s.set(
        "mean_normal_load_Pa",
        if normal_n > 0 {
            normal_sum / normal_n as f64
        } else {
            0.0
        },
    );
    s.set("filling_factor", phi0);
    s.set(
        "filling_factor_box",
        box_walls::phi_box(sim.len(), &m, &bx.size),
    );
    s.set("coordination_number", nc0);
    s.set("coordination_number_final", sim.coordination_number());
    s.set("base_area_um2", area / (CM_PER_UM * CM_PER_UM));
    s.set(
        "sample_size_um",
        vec![um(bx.size.x), um(bx.size.y), um(bx.size.z)],
    );
    s.set("push_distance_per_wall_um", um(per_wall));
    s.set("push_steps", push_steps);
    s.set("shear_steps", shear_steps);
    s.set("shear_speed_cm_s", p.shear_speed_cm_s);
    s.set("shear_distance_um", um(sim.walls[TOP].position.x - x0));
    s.set("glue_kappa_max", glue.kappa_max);
    s.set("contacts_broken", sim.ledger.contacts_broken - broken0);
    s.set("contacts_made", sim.ledger.contacts_made - made0);
    Ok(Outcome {
        summary: s,
        series,
        tables: Vec::new(),
    })
}
