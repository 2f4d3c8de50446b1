//! The energy ledger (model.md §3.6): mechanical energy by part, dissipated energy by
//! channel and the work of prescribed motion. All sums are in erg; summaries convert to
//! units of F_c δ_c and to J.
//!
//! Closure: E_mech(t) + E_dissipated(t) − W_external(t) = E_mech(0) up to the time
//! discretisation error, where every discontinuity of the contact model (the JKR
//! potential jumps at make and break, the elastic energy released by an inelastic
//! correction) is booked exactly into its channel.

use serde::{Deserialize, Serialize};

/// Sums produced by one evaluation of the contact kernels.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Tally {
    pub u_normal: f64,
    pub u_wall: f64,
    pub u_roll: f64,
    pub u_slide: f64,
    pub u_twist: f64,
    pub d_roll: f64,
    pub d_slide: f64,
    pub d_twist: f64,
    pub d_damp: f64,
    pub d_contact: f64,
    pub d_wall: f64,
    /// Work of the glue field on the bonds this step (U₀ Δκ) [erg].
    pub w_glue: f64,
    pub made: u64,
    pub broken: u64,
    pub wall_made: u64,
    pub wall_broken: u64,
    pub active: u64,
    pub wall_active: u64,
    /// Of the `active` pairs, those finished on the kernel's four-lane path (a
    /// diagnostic of `kernel::pair_chunk`; the rest took the scalar path).
    pub batched: u64,
}

impl Tally {
    pub fn add(&mut self, o: &Tally) {
        self.u_normal += o.u_normal;
        self.u_wall += o.u_wall;
        self.u_roll += o.u_roll;
        self.u_slide += o.u_slide;
        self.u_twist += o.u_twist;
        self.d_roll += o.d_roll;
        self.d_slide += o.d_slide;
        self.d_twist += o.d_twist;
        self.d_damp += o.d_damp;
        self.d_contact += o.d_contact;
        self.d_wall += o.d_wall;
        self.w_glue += o.w_glue;
        self.made += o.made;
        self.broken += o.broken;
        self.wall_made += o.wall_made;
        self.wall_broken += o.wall_broken;
        self.active += o.active;
        self.wall_active += o.wall_active;
        self.batched += o.batched;
    }
}

/// The running ledger of a simulation [erg].
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Ledger {
    pub kinetic: f64,
    pub rotational: f64,
    pub potential_normal: f64,
    pub potential_wall: f64,
    pub potential_rolling: f64,
    pub potential_sliding: f64,
    pub potential_twisting: f64,
    pub potential_gravity: f64,
    pub dissipated_rolling: f64,
    pub dissipated_sliding: f64,
    pub dissipated_twisting: f64,
    pub dissipated_damping: f64,
    pub dissipated_contact: f64,
    pub dissipated_wall: f64,
    /// Energy removed by global velocity damping (sample preparation only).
    pub dissipated_velocity_damping: f64,
    /// Work done on the grains by moving walls and prescribed grains.
    pub external_work: f64,
    /// Work of the glue field: U₀ Δκ summed over bonds and steps (moving glue plates,
    /// glue switched on or off).
    #[serde(default)]
    pub glue_work: f64,
    pub contacts_made: u64,
    pub contacts_broken: u64,
    pub wall_contacts_made: u64,
    pub wall_contacts_broken: u64,
}

impl Ledger {
    pub fn potential(&self) -> f64 {
        self.potential_normal
            + self.potential_wall
            + self.potential_rolling
            + self.potential_sliding
            + self.potential_twisting
            + self.potential_gravity
    }

    pub fn mechanical(&self) -> f64 {
        self.kinetic + self.rotational + self.potential()
    }

    pub fn dissipated(&self) -> f64 {
        self.dissipated_rolling
            + self.dissipated_sliding
            + self.dissipated_twisting
            + self.dissipated_damping
            + self.dissipated_contact
            + self.dissipated_wall
            + self.dissipated_velocity_damping
    }

    /// E_mech + E_diss − W_ext: constant for an exact integration.
    pub fn total(&self) -> f64 {
        self.mechanical() + self.dissipated() - self.external_work - self.glue_work
    }

    /// Books the potentials and the dissipation of one kernel evaluation.
    pub fn book(&mut self, t: &Tally) {
        self.potential_normal = t.u_normal;
        self.potential_wall = t.u_wall;
        self.potential_rolling = t.u_roll;
        self.potential_sliding = t.u_slide;
        self.potential_twisting = t.u_twist;
        self.dissipated_rolling += t.d_roll;
        self.dissipated_sliding += t.d_slide;
        self.dissipated_twisting += t.d_twist;
        self.dissipated_damping += t.d_damp;
        self.dissipated_contact += t.d_contact;
        self.dissipated_wall += t.d_wall;
        self.glue_work += t.w_glue;
    }
}
