//! Free evolution of a sample: no walls and no driving, optionally from random initial
//! velocities, with the energy ledger's closure as the observable (docs/model.md §3.6).

use serde::{Deserialize, Serialize};

use super::{Cx, Driver, Outcome, random_velocities};
use crate::engine::Simulation;
use crate::error::RunError;
use crate::material::J_PER_ERG;
use crate::output::Series;

fn ledger_columns() -> Vec<&'static str> {
    vec![
        "time_s",
        "kinetic_FcDc",
        "rotational_FcDc",
        "potential_FcDc",
        "dissipated_rolling_FcDc",
        "dissipated_sliding_FcDc",
        "dissipated_twisting_FcDc",
        "dissipated_damping_FcDc",
        "dissipated_contact_FcDc",
        "dissipated_wall_FcDc",
        "external_work_FcDc",
        "glue_work_FcDc",
        "ledger_error_rel",
        "contacts",
        "contacts_made",
        "contacts_broken",
    ]
}

/// Free evolution of the sample for a number of steps, with the energy ledger's closure
/// error E_mech + E_diss − W_ext − E₀ relative to the initial energy scale (model.md §3.6).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct Free {
    steps: u64,
    /// Initial speed [cm s⁻¹].
    speed: f64,
    done: u64,
    /// Initial ledger total and energy scale [erg]; energy unit F_c δ_c [erg].
    e0: f64,
    scale: f64,
    unit: f64,
    worst: f64,
    series: Series,
}

impl Free {
    pub(crate) fn new(seed: u64, sim: &mut Simulation, steps: u64, speed: f64) -> Self {
        if speed > 0.0 {
            sim.set_velocities(random_velocities(sim.len(), speed, seed ^ 0x005e_ed0f_f7ee));
        }
        let mut f = Self {
            steps,
            speed,
            done: 0,
            e0: sim.ledger.total(),
            scale: (sim.ledger.kinetic + sim.ledger.rotational + sim.ledger.potential().abs())
                .max(f64::MIN_POSITIVE),
            unit: sim.material.energy_unit(),
            worst: 0.0,
            series: Series::new(&ledger_columns()),
        };
        if sim.effects.ledger {
            let row = f.row(sim, 0.0);
            f.series.push(row);
        }
        f
    }

    fn row(&self, sim: &Simulation, err: f64) -> Vec<f64> {
        let (l, unit) = (&sim.ledger, self.unit);
        vec![
            sim.time,
            l.kinetic / unit,
            l.rotational / unit,
            l.potential() / unit,
            l.dissipated_rolling / unit,
            l.dissipated_sliding / unit,
            l.dissipated_twisting / unit,
            l.dissipated_damping / unit,
            l.dissipated_contact / unit,
            l.dissipated_wall / unit,
            l.external_work / unit,
            l.glue_work / unit,
            err,
            sim.contacts() as f64,
            l.contacts_made as f64,
            l.contacts_broken as f64,
        ]
    }
}

impl Driver for Free {
    fn advance(&mut self, sim: &mut Simulation, cx: &Cx) -> Result<bool, RunError> {
        if self.done >= self.steps {
            return Ok(false);
        }
        sim.step()?;
        self.done += 1;
        let err = if sim.effects.ledger {
            (sim.ledger.total() - self.e0).abs() / self.scale
        } else {
            f64::NAN
        };
        self.worst = self.worst.max(if err.is_nan() { 0.0 } else { err });
        if sim.steps.is_multiple_of(cx.series_every) && sim.effects.ledger {
            let row = self.row(sim, err);
            self.series.push(row);
        }
        Ok(true)
    }

    fn estimate(&self) -> u64 {
        self.steps
    }

    fn finish(self, sim: &Simulation, cx: &Cx) -> Result<Outcome, RunError> {
        let mut s = cx.base_summary(sim, self.steps);
        s.set("initial_speed_cm_s", self.speed);
        if sim.effects.ledger {
            let l = &sim.ledger;
            s.set("ledger_error_rel", self.worst);
            s.set("energy_unit_J", self.unit * J_PER_ERG);
            s.set("initial_mechanical_energy_J", self.e0 * J_PER_ERG);
            s.set(
                "final_kinetic_energy_J",
                (l.kinetic + l.rotational) * J_PER_ERG,
            );
            s.set("dissipated_total_J", l.dissipated() * J_PER_ERG);
            for (k, v) in [
                ("dissipated_rolling_J", l.dissipated_rolling),
                ("dissipated_sliding_J", l.dissipated_sliding),
                ("dissipated_twisting_J", l.dissipated_twisting),
                ("dissipated_damping_J", l.dissipated_damping),
                ("dissipated_contact_J", l.dissipated_contact),
                ("dissipated_wall_J", l.dissipated_wall),
            ] {
                s.set(k, v * J_PER_ERG);
            }
            s.set("contacts_made", l.contacts_made);
            s.set("contacts_broken", l.contacts_broken);
        }
        Ok(Outcome {
            summary: s,
            series: self.series,
            tables: Vec::new(),
        })
    }
}
