//! The phases the tensile and shear tests share, as resumable state ([P] §4.1, §5.1;
//! model.md §7.2–7.3): optional static precompaction, a box fitted around the sample, the
//! plates pushed in and held, every contact reset and the glue switched on, then the
//! test's own main phase (pull or shear).

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use super::precompact::{CompactInfo, Precompaction};
use super::strength::Strength;
use super::{Cx, Driver, Outcome, Precompact, Push, PushPhase, um};
use crate::engine::Simulation;
use crate::engine::box_walls::{self, BOTTOM, BoxWalls, TOP};
use crate::engine::effects::Glue;
use crate::engine::walls::Wall;
use crate::error::{InputError, RunError};
use crate::material::CM_PER_UM;
use crate::observe;
use crate::output::{Series, Summary};

type V3 = nalgebra::Vector3<f64>;

/// The sample and its box before the push.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct Fitted {
    /// Bulk φ (2 r inset, docs/generators.md) and n_c of the sample before the push.
    pub phi0: f64,
    pub nc0: f64,
    /// Base area x·z [cm²] and interior size of the fitted box [cm].
    pub area: f64,
    pub size: V3,
    /// φ_box of the fitted box.
    pub phi_box0: f64,
    /// Push distance of each plate [cm].
    pub per_wall: f64,
    /// Estimated push steps; steps of the main phase.
    pub push_estimate: u64,
    pub main_steps: u64,
}

/// What the main phase starts from.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct PlateStart {
    pub fit: Fitted,
    /// Steps of the push phase (travel + hold).
    pub push_steps: u64,
    /// Wall contacts at the end of the push, before the reset.
    pub wall_contacts_push: u64,
    /// n_c at the end of the push, before the contact reset (model.md §7.1): the
    /// difference to n_c after it counts the bonds the reset cut (stretched past 2r).
    #[serde(default)]
    pub nc_before_reset: f64,
    /// Ledger counts of made and broken contacts at the start of the main phase.
    pub made0: u64,
    pub broken0: u64,
}

/// What distinguishes the tensile from the shear test.
pub(crate) trait PlateSpec {
    type Main;
    /// "tensile" or "shear" (summary key `experiment`).
    const NAME: &'static str;
    fn precompact(&self) -> Option<&Precompact>;
    fn push(&self) -> &Push;
    /// The fitted box (for the base area) and the walls the test keeps.
    fn fit_box(&self, sim: &Simulation) -> Result<(BoxWalls, Vec<Wall>), InputError>;
    /// Steps of the main phase at Δt = `dt` [s].
    fn main_steps(&self, dt: f64) -> u64;
    /// Starts the main phase (contacts already reset, glue on).
    fn begin(&self, sim: &mut Simulation, start: &PlateStart) -> Self::Main;
    /// One step of the main phase; `false` when it is over (no step done).
    fn step(
        &self,
        main: &mut Self::Main,
        start: &PlateStart,
        sim: &mut Simulation,
    ) -> Result<bool, RunError>;
    /// Adds the test's own keys to the summary `s` (which holds the common ones) and
    /// hands back the series.
    fn finish(
        &self,
        main: Self::Main,
        start: &PlateStart,
        glue: &Glue,
        s: &mut Summary,
        sim: &Simulation,
    ) -> Series;
}

/// The strength keys of a summary: `{kind}_strength_Pa` (peak of the smoothed curve of the
/// chosen plates), its displacement `at` [µm], the top and bottom peaks, their spread, the
/// unsmoothed peak and whether the peak is the last point (`peak_at_end_of_{end}`).
pub(crate) fn record_strength(s: &mut Summary, kind: &str, end: &str, st: &Strength, at: f64) {
    s.set(&format!("{kind}_strength_Pa"), st.strength);
    s.set("peak_displacement_um", at);
    s.set(&format!("{kind}_strength_top_Pa"), st.top);
    s.set(&format!("{kind}_strength_bottom_Pa"), st.bottom);
    s.set("plate_spread_rel", st.spread_rel);
    s.set(&format!("{kind}_strength_unsmoothed_Pa"), st.raw);
    s.set(&format!("peak_at_end_of_{end}"), st.at_end);
}

#[derive(Debug, Clone, Serialize, Deserialize)]
enum Phase<M> {
    Precompact(Precompaction),
    Push { fit: Fitted, push: PushPhase },
    Main { start: PlateStart, main: Box<M> },
}

/// A tensile or shear test as a resumable driver.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(bound(
    serialize = "S: Serialize, S::Main: Serialize",
    deserialize = "S: DeserializeOwned, S::Main: DeserializeOwned"
))]
pub(crate) struct PlateRun<S: PlateSpec> {
    spec: S,
    /// The glue of the main phase (the scene's `[effects.glue]`, else the paper's).
    glue: Glue,
    compact: Option<CompactInfo>,
    phase: Phase<S::Main>,
}

impl<S: PlateSpec> PlateRun<S> {
    /// Starts the test on `sim` (its current sample, no walls); `wall_seconds` = the
    /// run's wall clock [s].
    pub fn new(
        spec: S,
        glue: Glue,
        sim: &mut Simulation,
        wall_seconds: f64,
    ) -> Result<Self, RunError> {
        sim.set_glue(None)?;
        let phase = match spec.precompact() {
            Some(pc) => Phase::Precompact(Precompaction::start(sim, pc, wall_seconds)?),
            None => Self::begin_push(&spec, sim)?,
        };
        Ok(Self {
            spec,
            glue,
            compact: None,
            phase,
        })
    }

    /// Fits the box and starts the push.
    fn begin_push(spec: &S, sim: &mut Simulation) -> Result<Phase<S::Main>, RunError> {
        let m = &sim.material;
        let s0 = sim.to_sample(Default::default());
        let phi0 = observe::phi_bulk(&s0, m, observe::DEFAULT_INSET_RADII);
        let (bx, walls) = spec.fit_box(sim)?;
        let push = spec.push();
        let per_wall = push.per_wall(phi0, m.radius);
        let fit = Fitted {
            phi0,
            nc0: sim.coordination_number(),
            area: bx.base_area(),
            size: bx.size,
            phi_box0: box_walls::phi_box(sim.len(), m, &bx.size),
            per_wall,
            push_estimate: push.estimated_steps(per_wall, sim.dt),
            main_steps: spec.main_steps(sim.dt),
        };
        sim.set_walls(walls)?;
        let push = PushPhase::start(sim, per_wall, push.speed_cm_s, push.hold_steps);
        Ok(Phase::Push { fit, push })
    }

    /// model.md §7.1: stretched bonds are lost and every spring relaxed; then the glue
    /// goes on at both plates and the main phase starts.
    fn begin_main(
        &self,
        sim: &mut Simulation,
        fit: Fitted,
        push_steps: u64,
    ) -> Result<Phase<S::Main>, RunError> {
        let wall_contacts_push = sim.wall_contacts() as u64;
        let nc_before_reset = sim.coordination_number();
        sim.reset_contacts()?;
        sim.walls[BOTTOM].glue = true;
        sim.walls[TOP].glue = true;
        sim.set_glue(Some(self.glue))?;
        let start = PlateStart {
            fit,
            push_steps,
            wall_contacts_push,
            nc_before_reset,
            made0: sim.ledger.contacts_made,
            broken0: sim.ledger.contacts_broken,
        };
        let main = Box::new(self.spec.begin(sim, &start));
        Ok(Phase::Main { start, main })
    }
}

impl<S> Driver for PlateRun<S>
where
    S: PlateSpec + Serialize + DeserializeOwned,
    S::Main: Serialize + DeserializeOwned,
{
    fn advance(&mut self, sim: &mut Simulation, cx: &Cx) -> Result<bool, RunError> {
        loop {
            match &mut self.phase {
                Phase::Precompact(c) => {
                    if let Some(info) = c.step(sim, cx.wall_seconds)? {
                        self.compact = Some(info);
                        self.phase = Self::begin_push(&self.spec, sim)?;
                    }
                    return Ok(true);
                }
                Phase::Push { fit, push } => {
                    if push.finished() {
                        let (fit, steps) = (fit.clone(), push.steps());
                        self.phase = self.begin_main(sim, fit, steps)?;
                        continue;
                    }
                    push.step(sim)?;
                    return Ok(true);
                }
                Phase::Main { start, main } => return self.spec.step(main, start, sim),
            }
        }
    }

    fn estimate(&self) -> u64 {
        match &self.phase {
            Phase::Precompact(c) => c.estimate(),
            Phase::Push { fit, .. } => fit.push_estimate + fit.main_steps,
            Phase::Main { start, .. } => start.push_steps + start.fit.main_steps,
        }
    }

    fn finish(self, sim: &Simulation, cx: &Cx) -> Result<Outcome, RunError> {
        let Phase::Main { start, main } = self.phase else {
            unreachable!("finish() follows advance() == false, which only the main phase returns")
        };
        let fit = &start.fit;
        let mut s = cx.base_summary(sim, sim.steps);
        if let Some(info) = &self.compact {
            info.record(&mut s);
        }
        s.set("experiment", S::NAME);
        s.set("filling_factor", fit.phi0);
        s.set("filling_factor_box", fit.phi_box0);
        s.set("coordination_number", fit.nc0);
        s.set("coordination_number_final", sim.coordination_number());
        s.set("base_area_um2", fit.area / (CM_PER_UM * CM_PER_UM));
        s.set(
            "sample_size_um",
            vec![um(fit.size.x), um(fit.size.y), um(fit.size.z)],
        );
        s.set("push_distance_per_wall_um", um(fit.per_wall));
        s.set("push_steps", start.push_steps);
        s.set("glue_kappa_max", self.glue.kappa_max);
        s.set(
            "contacts_broken",
            sim.ledger.contacts_broken - start.broken0,
        );
        s.set("contacts_made", sim.ledger.contacts_made - start.made0);
        let series = self.spec.finish(*main, &start, &self.glue, &mut s, sim);
        Ok(Outcome {
            summary: s,
            series,
            tables: Vec::new(),
        })
    }
}
