//! Shear test ([P] §5.1; model.md §7.3): a 6-wall box fitted only to measure the base
//! area, then top and bottom plates only; plates pushed in, contacts reset, the top plate
//! moved along +x at constant speed with fixed vertical positions and the glue on.
//! Shear strength = maximum tangential traction; the normal load is recorded.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::plates::{PlateRun, PlateSpec, PlateStart, record_strength};
use super::strength::{self, BlockMean, PlateChoice};
use super::{Precompact, Push, positive, um};
use crate::engine::Simulation;
use crate::engine::box_walls::{self, BOTTOM, BoxWalls, TOP};
use crate::engine::effects::Glue;
use crate::engine::walls::{Wall, WallModifiers};
use crate::error::{InputError, RunError};
use crate::material::PA_PER_BA;
use crate::output::{Series, Summary};

type V3 = Vector3<f64>;

/// `[experiment] kind = "shear"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShearParams {
    /// Tangential speed of the top plate along +x [cm s⁻¹] (0 allowed with `steps`).
    pub shear_speed_cm_s: f64,
    /// Distance the top plate travels [µm].
    pub shear_distance_um: f64,
    /// Displacement over which the top plate accelerates linearly from rest to the shear
    /// speed [µm] (default 0.3, as the tensile pull's `pull_ramp_um`; 0 = full speed from
    /// the first step, as the original code): a velocity step launches a shear wave.
    pub shear_ramp_um: f64,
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
            shear_ramp_um: super::DEFAULT_RAMP_UM,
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
        super::validate_ramp("experiment.shear_ramp_um", self.shear_ramp_um)?;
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

/// The shear test's part of a [`PlateRun`]: the tangential motion of the top plate.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct ShearSpec(pub ShearParams);

/// The shear test as a resumable driver.
pub(crate) type Shear = PlateRun<ShearSpec>;

impl Shear {
    /// Starts the test on `sim` (its current sample, no walls), with `glue` at the plates.
    pub fn start(
        glue: Glue,
        sim: &mut Simulation,
        p: &ShearParams,
        wall_seconds: f64,
    ) -> Result<Self, RunError> {
        PlateRun::new(ShearSpec(p.clone()), glue, sim, wall_seconds)
    }
}

/// The shear phase: its start state and loop state.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct ShearMain {
    /// Top plate x at the start [cm].
    x0: f64,
    /// Shear steps done.
    k: u64,
    block: BlockMean,
    xs: Vec<f64>,
    tops: Vec<f64>,
    bots: Vec<f64>,
    normal_sum: f64,
    normal_n: u64,
    max_abs: f64,
    series: Series,
}

impl ShearSpec {
    /// Speed of the top plate during shear step `k` (0-based) [cm s⁻¹].
    fn shear_speed(&self, k: u64, dt: f64) -> f64 {
        super::ramped_speed(self.0.shear_speed_cm_s, self.0.shear_ramp_um, k, dt)
    }
}

impl PlateSpec for ShearSpec {
    type Main = ShearMain;
    const NAME: &'static str = "shear";

    fn precompact(&self) -> Option<&Precompact> {
        self.0.precompact.as_ref()
    }

    fn push(&self) -> &Push {
        &self.0.push
    }

    /// model.md §7.3 step 1: the 6-wall box only measures the area; top and bottom remain.
    fn fit_box(&self, sim: &Simulation) -> Result<(BoxWalls, Vec<Wall>), InputError> {
        let bx = box_walls::fit_box(
            &sim.pos,
            &sim.material,
            self.0.gap_radii,
            true,
            WallModifiers::default(),
        )?;
        let walls = bx.walls[..2].to_vec();
        Ok((bx, walls))
    }

    fn main_steps(&self, dt: f64) -> u64 {
        let p = &self.0;
        p.steps.unwrap_or_else(|| {
            super::ramped_steps(p.shear_distance_um, p.shear_ramp_um, p.shear_speed_cm_s, dt)
        })
    }

    fn begin(&self, sim: &mut Simulation, _: &PlateStart) -> ShearMain {
        sim.walls[TOP].velocity = V3::new(self.shear_speed(0, sim.dt), 0.0, 0.0);
        ShearMain {
            x0: sim.walls[TOP].position.x,
            k: 0,
            block: BlockMean::new(4),
            xs: Vec::new(),
            tops: Vec::new(),
            bots: Vec::new(),
            normal_sum: 0.0,
            normal_n: 0,
            max_abs: 0.0,
            series: Series::new(&[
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
            ]),
        }
    }

    fn step(
        &self,
        sh: &mut ShearMain,
        at: &PlateStart,
        sim: &mut Simulation,
    ) -> Result<bool, RunError> {
        let p = &self.0;
        let n = at.fit.main_steps;
        if sh.k >= n {
            return Ok(false);
        }
        sim.walls[TOP].velocity = V3::new(self.shear_speed(sh.k, sim.dt), 0.0, 0.0);
        sim.step()?;
        sh.k += 1;
        let k = sh.k;
        let area = at.fit.area;
        // Traction = tangential force resisting the plate's motion / initial base area
        // ([P] §5.1); normal load = compressive normal force / area.
        let ft = -sim.walls[TOP].force.x / area * PA_PER_BA;
        let fb = sim.walls[BOTTOM].force.x / area * PA_PER_BA;
        sh.block.add(&[
            ft,
            fb,
            sim.walls[TOP].normal_pressure_pa(area),
            sim.walls[BOTTOM].normal_pressure_pa(area),
        ]);
        if !(k.is_multiple_of(p.window_steps) || k == n) {
            return Ok(true);
        }
        let v = sh.block.take();
        let disp = um(sim.walls[TOP].position.x - sh.x0);
        sh.series.push(vec![
            sim.time,
            disp,
            v[0],
            v[1],
            0.5 * (v[0] + v[1]),
            v[2],
            v[3],
            sim.coordination_number(),
            (sim.ledger.contacts_broken - at.broken0) as f64,
            (sim.ledger.contacts_made - at.made0) as f64,
        ]);
        // Zero speed: index by step so the curve still has an abscissa.
        sh.xs.push(if p.shear_speed_cm_s > 0.0 {
            disp
        } else {
            k as f64
        });
        sh.tops.push(v[0]);
        sh.bots.push(v[1]);
        sh.max_abs = sh.max_abs.max(v[0].abs()).max(v[1].abs());
        sh.normal_sum += 0.5 * (v[2] + v[3]);
        sh.normal_n += 1;
        Ok(true)
    }

    fn finish(
        &self,
        sh: ShearMain,
        at: &PlateStart,
        _: &Glue,
        s: &mut Summary,
        sim: &Simulation,
    ) -> Series {
        let p = &self.0;
        let moving = p.shear_speed_cm_s > 0.0;
        let st = strength::extract(
            &sh.xs,
            &sh.tops,
            &sh.bots,
            if moving { p.peak_smoothing_um } else { 0.0 },
            p.plate,
        );
        if let Some(st) = st {
            record_strength(s, "shear", "shear", &st, if moving { st.at } else { 0.0 });
        }
        s.set("max_abs_traction_Pa", sh.max_abs);
        s.set(
            "mean_normal_load_Pa",
            if sh.normal_n > 0 {
                sh.normal_sum / sh.normal_n as f64
            } else {
                0.0
            },
        );
        s.set("shear_steps", at.fit.main_steps);
        s.set("shear_speed_cm_s", p.shear_speed_cm_s);
        s.set("shear_ramp_um", p.shear_ramp_um);
        s.set("shear_distance_um", um(sim.walls[TOP].position.x - sh.x0));
        sh.series
    }
}
