//! Pull-off of a grain pair, the two-body check of the JKR contact (docs/model.md §3).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::{Cx, Driver, Outcome};
use crate::engine::Simulation;
use crate::error::RunError;
use crate::material::{CM_PER_NM, N_PER_DYN};
use crate::output::Series;

type V3 = Vector3<f64>;

/// Pull-off of two grains: grain 0 fixed, grain 1 pulled along x at constant speed until
/// the contact breaks (model.md §3; expected F_c m_n and δ_c).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct PairPulloff {
    /// Pull speed [cm s⁻¹].
    speed: f64,
    max_steps: u64,
    max_attraction: f64,
    /// Stretch at the break [cm].
    break_stretch: Option<f64>,
    series: Series,
}

impl PairPulloff {
    pub(crate) fn new(sim: &mut Simulation, speed: f64) -> Self {
        let m = &sim.material;
        // Travel from δ₀ to beyond δ_c, with margin.
        let max_steps =
            ((3.0 * (m.pair.delta0 + m.pair.delta_c)) / (speed * sim.dt)).ceil() as u64 + 10;
        sim.prescribe(0, V3::zeros(), V3::zeros());
        sim.prescribe(1, V3::new(speed, 0.0, 0.0), V3::zeros());
        Self {
            speed,
            max_steps,
            max_attraction: 0.0,
            break_stretch: None,
            series: Series::new(&["time_s", "stretch_nm", "normal_force_N"]),
        }
    }
}

impl Driver for PairPulloff {
    fn advance(&mut self, sim: &mut Simulation, cx: &Cx) -> Result<bool, RunError> {
        if self.break_stretch.is_some() || sim.steps >= self.max_steps {
            return Ok(false);
        }
        sim.step()?;
        let stretch = (sim.pos[1] - sim.pos[0]).norm() - 2.0 * sim.material.radius;
        // Force on the moving grain along the pull direction; attraction is negative.
        let f = sim.force[1].x;
        self.max_attraction = self.max_attraction.max(-f);
        if sim.steps.is_multiple_of(cx.series_every) {
            self.series
                .push(vec![sim.time, stretch / CM_PER_NM, f * N_PER_DYN]);
        }
        if sim.contacts() == 0 {
            self.break_stretch = Some(stretch);
        }
        Ok(true)
    }

    fn estimate(&self) -> u64 {
        self.max_steps
    }

    fn finish(self, sim: &Simulation, cx: &Cx) -> Result<Outcome, RunError> {
        let m = &sim.material;
        let mut s = cx.base_summary(sim, sim.steps);
        s.set("speed_cm_s", self.speed);
        s.set("max_attraction_N", self.max_attraction * N_PER_DYN);
        s.set(
            "expected_pull_off_N",
            m.pair.f_c * m.normal_modifier * N_PER_DYN,
        );
        s.set(
            "break_stretch_nm",
            self.break_stretch.map(|d| d / CM_PER_NM),
        );
        s.set("expected_delta_c_nm", m.pair.delta_c / CM_PER_NM);
        s.set("stretch_resolution_nm", self.speed * sim.dt / CM_PER_NM);
        Ok(Outcome {
            summary: s,
            series: self.series,
            tables: Vec::new(),
        })
    }
}
