//! The simulation: grain state, walls, contact lists and the velocity-Verlet step
//! (model.md §5.1).
//!
//! One step: predictor x^{n+1} = x^n + Δt v^n + ½Δt² F^n/m; walls advance; the Verlet
//! list is rebuilt if some grain or wall moved half the skin; the kernels rotate the
//! contact pointers with ω^n and τ^n/I, make and break contacts exactly and evaluate
//! forces at x^{n+1}; grains gather their contacts' results in a fixed order;
//! corrector v^{n+1} = v^n + ½Δt (F^n + F^{n+1})/m (same for ω with I).
//!
//! On two or more threads a step without a rebuild runs as one team ([`crate::engine::team`]):
//! the same passes, separated by barriers instead of three parallel regions.

pub mod box_walls;
pub mod contact;
pub mod effects;
pub mod kernel;
pub mod lanes;
pub mod ledger;
pub mod neighbors;
pub mod parallel;
pub mod phase_clock;
pub mod prefetch;
pub mod team;
pub mod verlet_list;
pub mod walls;

use nalgebra::Vector3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::engine::contact::pointers::{self, GrainRotation};
use crate::engine::effects::{Damping, DampingStart, Effects};
use crate::engine::kernel::{Ctx, KernelOptions, KernelVisitor, PairChunk, WallChunk, WallView};
use crate::engine::ledger::{Ledger, Tally};
use crate::engine::neighbors::HashGrid;
use crate::engine::phase_clock::{Phase, PhaseClock};
use crate::engine::team::{Claims, Shared, SpinBarrier};
use crate::engine::verlet_list::{Layout, PairList, WallList};
use crate::engine::walls::Wall;
use crate::error::{InputError, RunError};
use crate::material::Material;
use crate::sample::Sample;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

type V3 = Vector3<f64>;

/// Gravitational acceleration [cm s⁻²] along −y (model.md §1.1).
pub const GRAVITY_CM_S2: f64 = 981.0;
/// Largest allowed Δt as a fraction of the sliding period (model.md §5.2).
pub const MAX_DT_FRACTION: f64 = 0.05;
/// Default Δt as a fraction of the sliding period (model.md §5.2: P_slide/40).
pub const DEFAULT_DT_FRACTION: f64 = 1.0 / 40.0;
/// Default Verlet skin in grain radii.
pub const DEFAULT_SKIN_RADII: f64 = 0.1;
/// Grains per partial sum of [`det_sum`] (energies): fixed, so that the sums depend on
/// neither the thread count nor the grain count's chunking below.
const SUM_CHUNK: usize = 2048;

/// Grains per parallel work item of the per-grain passes (predictor, gather): the pair
/// kernel's chunks ([`crate::engine::verlet_list::grains_per_chunk`]). Each grain is updated on its
/// own there, so this chunking changes no result; only [`det_sum`] sums across grains,
/// with its own fixed chunk.
fn grain_chunk(grains: usize) -> usize {
    crate::engine::verlet_list::grains_per_chunk(grains)
}

/// The shortest contact spring period, which bounds Δt (docs/model.md §5.2 takes the
/// sliding period, the fastest mode at the paper's modifiers; a soft sliding spring or an
/// extreme rolling or twisting modifier makes another mode the fastest:
/// [`Material::spring_periods`]).
pub fn stability_period(material: &Material) -> f64 {
    material.shortest_spring_period().1
}

/// Time step from a fraction of the sliding period, validated against 0.05 of the
/// shortest spring period.
pub fn time_step(material: &Material, fraction: f64) -> Result<f64, InputError> {
    if !(fraction.is_finite() && fraction > 0.0) {
        return Err(InputError::invalid(
            "integrator.dt_fraction",
            "must be a positive fraction of the sliding period (default 1/40 = 0.025)",
        ));
    }
    let (name, shortest) = material.shortest_spring_period();
    let dt = fraction * material.sliding_period;
    if dt > MAX_DT_FRACTION * shortest * (1.0 + 1e-12) {
        let msg = if shortest < material.sliding_period {
            format!(
                "Δt = {fraction} P_slide = {dt:.3e} s exceeds 0.05 of the shortest spring period, {name} = {shortest:.3e} s, which is shorter than P_slide = {:.3e} s for this material: use dt_fraction ≤ {:.4}",
                material.sliding_period,
                MAX_DT_FRACTION * shortest / material.sliding_period
            )
        } else {
            format!(
                "{fraction} exceeds the stability limit {MAX_DT_FRACTION} of the sliding period P_slide = {:.3e} s (docs/model.md §5.2): use at most 0.05, default 0.025",
                material.sliding_period
            )
        };
        return Err(InputError::invalid("integrator.dt_fraction", msg));
    }
    Ok(dt)
}

/// Sums fixed chunks in parallel, then the partial sums in order: deterministic for any
/// thread count.
fn det_sum<T: Sync>(items: &[T], f: impl Fn(&T) -> f64 + Sync) -> f64 {
    let parts: Vec<f64> = items
        .par_chunks(SUM_CHUNK)
        .map(|c| c.iter().map(&f).sum())
        .collect();
    parts.iter().sum()
}

/// Splits `v` at the given offsets (`bounds[0] = 0 … bounds[last] = len`); an empty `v`
/// (the array of a disabled effect) gives empty slices.
fn split_at_bounds<'v, T>(mut v: &'v mut [T], bounds: &[usize]) -> Vec<&'v mut [T]> {
    let n = bounds.len() - 1;
    if v.is_empty() {
        return (0..n).map(|_| Default::default()).collect();
    }
    let mut out = Vec::with_capacity(n);
    for w in bounds.windows(2) {
        let (a, b) = std::mem::take(&mut v).split_at_mut(w[1] - w[0]);
        out.push(a);
        v = b;
    }
    out
}

/// The kernels' read-only inputs for the positions `pos` and rotations `rot`.
fn step_ctx<'c>(
    m: &'c Material,
    fx: &Effects,
    dt: f64,
    pos: &'c [V3],
    rot: &'c [GrainRotation],
    planes: &'c [(V3, V3)],
    options: KernelOptions,
) -> Ctx<'c> {
    Ctx {
        pos,
        rot,
        base_force: if fx.gravity {
            V3::new(0.0, -GRAVITY_CM_S2 * m.mass, 0.0)
        } else {
            V3::zeros()
        },
        dt,
        radius: m.radius,
        pair: m.pair,
        wall: m.wall,
        normal_modifier: m.normal_modifier,
        k_roll: m.k_roll,
        k_slide: m.k_slide,
        k_twist: m.k_twist,
        k_roll_wall: m.k_roll_wall,
        k_slide_wall: m.k_slide_wall,
        k_twist_wall: m.k_twist_wall,
        xi_roll: m.xi_roll_crit,
        xi_slide: m.xi_slide_crit,
        xi_slide_wall: m.xi_slide_crit_wall,
        phi_twist: m.phi_twist_crit,
        damp_visco: if fx.damping == Damping::Viscoelastic {
            m.visco_constant
        } else {
            0.0
        },
        damp_constant: if fx.damping == Damping::Constant {
            m.constant_damping
        } else {
            0.0
        },
        damp_start_zero: fx.damping_start == DampingStart::Zero,
        glue: fx.glue,
        glue_planes: planes,
        options,
    }
}

/// What the predictor reads (model.md §5.1 step 1).
struct Predictor<'a> {
    vel: &'a [V3],
    omega: &'a [V3],
    force: &'a [V3],
    torque: &'a [V3],
    kin: &'a [bool],
    ref_pos: &'a [V3],
    dt: f64,
    inv_m: f64,
    inv_inertia: f64,
    with_rot: bool,
}

impl Predictor<'_> {
    /// Advances the grains `first..first + x.len()` and writes their rotation record;
    /// returns their largest squared displacement since the last rebuild (+∞ for a
    /// non-finite position).
    fn grains(&self, first: usize, x: &mut [V3], ks: &mut [GrainRotation]) -> f64 {
        let dt = self.dt;
        let mut m = 0.0f64;
        for (o, (x, k)) in x.iter_mut().zip(ks.iter_mut()).enumerate() {
            let g = first + o;
            let acc = if self.kin[g] {
                V3::zeros()
            } else {
                self.force[g] * self.inv_m
            };
            *x += dt * self.vel[g] + 0.5 * dt * dt * acc;
            let d = (*x - self.ref_pos[g]).norm_squared();
            m = if d.is_finite() {
                m.max(d)
            } else {
                f64::INFINITY
            };
            // Prescribed grains do not accelerate: their ω̇ is zero.
            let w_dot = if self.kin[g] {
                V3::zeros()
            } else {
                self.torque[g] * self.inv_inertia
            };
            k.theta = pointers::rotation_vector(&self.omega[g], &w_dot, dt);
            if self.with_rot {
                k.spin = dt * self.omega[g];
            }
        }
        m
    }
}

/// What the gather reads: the far pairs' j sides and the wall contacts' results.
struct Gather<'a> {
    /// The far pairs' j sides (`PairList::far_force`, `far_torque`) and their index by j.
    far_by_j: &'a [u32],
    far_first: &'a [u32],
    far_force: &'a [V3],
    far_torque: &'a [V3],
    wall_first: &'a [u32],
    wall_force: &'a [V3],
    wall_torque: &'a [V3],
    torques: bool,
    /// Apply the corrector (inside a step), with the previous forces `f0`, `t0`.
    correct: bool,
    f0: &'a [V3],
    t0: &'a [V3],
    kin: &'a [bool],
    dt: f64,
    inv_m: f64,
    inv_i: f64,
}

impl Gather<'_> {
    /// Completes the sums of the grains `first..first + fs.len()` in a fixed order (what
    /// the kernel summed in `fs`/`ts`, then their far j sides, then their walls) and, with
    /// `correct`, applies the velocity-Verlet corrector to each (model.md §5.1 step 5).
    fn grains(&self, first: usize, fs: &mut [V3], ts: &mut [V3], vs: &mut [V3], ws: &mut [V3]) {
        let dt = self.dt;
        for (o, (f, t)) in fs.iter_mut().zip(ts.iter_mut()).enumerate() {
            let g = first + o;
            let mut fa = *f;
            let mut ta = *t;
            let far = self.far_first[g] as usize..self.far_first[g + 1] as usize;
            for &q in &self.far_by_j[far] {
                fa -= self.far_force[q as usize];
                if self.torques {
                    ta += self.far_torque[q as usize];
                }
            }
            let walls = self.wall_first[g] as usize..self.wall_first[g + 1] as usize;
            for fw in &self.wall_force[walls.clone()] {
                fa += fw;
            }
            if self.torques {
                for tw in &self.wall_torque[walls] {
                    ta += tw;
                }
            }
            *f = fa;
            *t = ta;
            if self.correct && !self.kin[g] {
                vs[o] += 0.5 * dt * (self.f0[g] + fa) * self.inv_m;
                ws[o] += 0.5 * dt * (self.t0[g] + ta) * self.inv_i;
            }
        }
    }
}

struct PairPass<'a, 'b> {
    ctx: &'a Ctx<'b>,
    pairs: &'a mut PairList,
    grain_force: &'a mut [V3],
    grain_torque: &'a mut [V3],
}

impl KernelVisitor for PairPass<'_, '_> {
    type Out = Tally;
    fn visit<const R: u8, const S: u8, const T: u8, const D: bool, const L: bool>(self) -> Tally {
        let p = self.pairs;
        let grains = p.chunk_grains().to_vec();
        let pairs: Vec<usize> = grains.iter().map(|&g| p.first[g] as usize).collect();
        let fars: Vec<usize> = p.chunk_far.iter().map(|&q| q as usize).collect();
        let ij: Vec<&[[u32; 2]]> = pairs.windows(2).map(|w| &p.ij[w[0]..w[1]]).collect();
        let mut active = split_at_bounds(&mut p.active, &pairs).into_iter();
        let mut ptr = split_at_bounds(&mut p.ptr, &pairs).into_iter();
        let mut twist = split_at_bounds(&mut p.twist, &pairs).into_iter();
        let mut stored = split_at_bounds(&mut p.stored, &pairs).into_iter();
        let mut damp_force = split_at_bounds(&mut p.damp_force, &pairs).into_iter();
        let mut kappa = split_at_bounds(&mut p.kappa, &pairs).into_iter();
        let mut far_force = split_at_bounds(&mut p.far_force, &fars).into_iter();
        let mut far_torque = split_at_bounds(&mut p.far_torque, &fars).into_iter();
        let mut grain_force = split_at_bounds(self.grain_force, &grains).into_iter();
        let mut grain_torque = split_at_bounds(self.grain_torque, &grains).into_iter();
        let chunks: Vec<PairChunk> = ij
            .into_iter()
            .zip(&grains)
            .map(|(ij, &first_grain)| PairChunk {
                first_grain,
                grain_force: grain_force.next().unwrap(),
                grain_torque: grain_torque.next().unwrap(),
                ij,
                active: active.next().unwrap(),
                ptr: ptr.next().unwrap(),
                twist: twist.next().unwrap(),
                stored: stored.next().unwrap(),
                damp_force: damp_force.next().unwrap(),
                kappa: kappa.next().unwrap(),
                far_force: far_force.next().unwrap(),
                far_torque: far_torque.next().unwrap(),
            })
            .collect();
        let ctx = self.ctx;
        let parts: Vec<Tally> = chunks
            .into_par_iter()
            .map(|c| kernel::pair_chunk_dispatch::<R, S, T, D, L>(ctx, c))
            .collect();
        let mut t = Tally::default();
        parts.iter().for_each(|p| t.add(p));
        t
    }
}

struct WallPass<'a, 'b> {
    ctx: &'a Ctx<'b>,
    walls: &'a [WallView],
    list: &'a mut WallList,
}

impl KernelVisitor for WallPass<'_, '_> {
    type Out = Result<Tally, (u32, u32)>;
    fn visit<const R: u8, const S: u8, const T: u8, const D: bool, const L: bool>(
        self,
    ) -> Self::Out {
        let l = self.list;
        let chunk = WallChunk {
            pw: &l.pw,
            active: &mut l.active,
            ptr: &mut l.ptr,
            anchor: &mut l.anchor,
            twist: &mut l.twist,
            stored: &mut l.stored,
            damp_force: &mut l.damp_force,
            scale: &mut l.scale,
            force: &mut l.force,
            torque: &mut l.torque,
            record: &mut l.record,
        };
        kernel::wall_chunk::<R, S, T, D, L>(self.ctx, self.walls, chunk)
    }
}

/// How far the team got with a step ([`TeamPass`]). Made and moved once per step, so
/// the size of the `Evaluated` variant costs nothing worth a box.
#[allow(clippy::large_enum_variant)]
enum TeamStep {
    /// No team: one thread, another team running, or a wall moved half the skin.
    NotRun,
    /// The predictor ran, and a rebuild is due or a position is not finite: the largest
    /// squared displacement since the last rebuild.
    Predicted(f64),
    /// The whole evaluation ran and the grains are gathered and corrected: the pairs'
    /// tally and the wall pass's result (the gather is skipped if a grain got behind a
    /// wall, as in [`Simulation::evaluate`]).
    Evaluated(Tally, Option<Result<Tally, (u32, u32)>>),
}

/// A step's predictor, pair and wall kernels, gather and corrector as one team
/// ([`crate::engine::team`]): the same chunks with the same arithmetic as the rayon passes
/// ([`Simulation::predict`], [`PairPass`], [`WallPass`], [`Simulation::gather`]), in three
/// phases separated by barriers.
///
/// Why the shared slices are sound. Every array the team writes is reached through a
/// [`Shared`] made from a field borrowed `&mut` for the whole team, and nothing else
/// touches these fields meanwhile. Within a phase:
/// - A (predictor) writes `pos`, `rot` and the `d2` slots of the grain chunks it claims
///   (each claimed once, chunk ranges disjoint) and reads `vel`, `omega` whole (written
///   only in C);
/// - B (kernels) reads `pos` and `rot` whole (written only in A) and writes the pair
///   arrays, far slots and `force_new`/`torque_new` of the pair chunks it claims (the
///   pair, far and grain ranges of distinct chunks are disjoint), one tally slot per
///   chunk, and — on member 0 alone — the wall list;
/// - C (gather) reads the far pairs' `far_force`/`far_torque` and the wall list's
///   `force`/`torque` whole (written only in B) and writes `force_new`, `torque_new`,
///   `vel`, `omega` of the grain chunks it claims.
///
/// Every slice of a phase is dropped before the barrier that ends it, and the barrier
/// orders all writes of a phase before all reads of the next. So no `&mut` slice ever
/// overlaps another live slice. `tests/engine.rs` checks that 1 and 2 threads give the
/// same bits, and the golden test checks the bits themselves.
struct TeamPass<'s> {
    sim: &'s mut Simulation,
}

impl KernelVisitor for TeamPass<'_> {
    type Out = TeamStep;
    fn visit<const R: u8, const S: u8, const T: u8, const D: bool, const L: bool>(
        self,
    ) -> TeamStep {
        let threads = rayon::current_num_threads();
        let sim = self.sim;
        let n = sim.pos.len();
        if threads < 2 || n == 0 {
            return TeamStep::NotRun;
        }
        let planes = sim.glue_planes();
        let views = sim.wall_views();
        let limit = sim.rebuild_threshold();
        let has_walls = !sim.walls.is_empty();
        let gc = grain_chunk(n);
        let grain_chunks = n.div_ceil(gc);
        let grain_range = |c: usize| c * gc..((c + 1) * gc).min(n);
        let p = &sim.pairs;
        let grains = p.chunk_grains().to_vec();
        let bounds: Vec<usize> = grains.iter().map(|&g| p.first[g] as usize).collect();
        let far_bounds: Vec<usize> = p.chunk_far.iter().map(|&q| q as usize).collect();
        let pair_chunks = grains.len().saturating_sub(1);
        let mut d2 = vec![0.0f64; grain_chunks];
        let mut tallies = vec![Tally::default(); pair_chunks];
        let wall_out: Mutex<Option<Result<Tally, (u32, u32)>>> = Mutex::new(None);
        let wall_failed = AtomicBool::new(false);
        let ran = {
            let Simulation {
                material,
                effects,
                dt,
                pos,
                vel,
                omega,
                force,
                torque,
                force_new,
                torque_new,
                rot,
                kinematic,
                pairs,
                wall_list,
                ref_pos,
                layout,
                kernel: options,
                ..
            } = sim;
            let (dt, torques, with_rot) = (*dt, layout.torques, layout.pointers);
            let options = *options;
            let (inv_m, inv_i) = (1.0 / material.mass, 1.0 / material.moment_of_inertia);
            let (force, torque, kin, ref_pos): (&[V3], &[V3], &[bool], &[V3]) =
                (force, torque, kinematic, ref_pos);
            let (pos, rot) = (Shared::new(pos), Shared::new(rot));
            let (vel, omega) = (Shared::new(vel), Shared::new(omega));
            let (force_new, torque_new) = (Shared::new(force_new), Shared::new(torque_new));
            let PairList {
                ij,
                active,
                ptr,
                twist,
                stored,
                damp_force,
                kappa,
                far_force,
                far_torque,
                far_by_j,
                far_first,
                ..
            } = pairs;
            let (ij, far_by_j, far_first): (&[[u32; 2]], &[u32], &[u32]) =
                (ij, far_by_j, far_first);
            let (p_active, p_ptr, p_twist) =
                (Shared::new(active), Shared::new(ptr), Shared::new(twist));
            let (p_stored, p_damp, p_kappa) = (
                Shared::new(stored),
                Shared::new(damp_force),
                Shared::new(kappa),
            );
            let (far_force, far_torque) = (Shared::new(far_force), Shared::new(far_torque));
            let WallList {
                pw,
                first: wall_first,
                active: w_active,
                ptr: w_ptr,
                anchor,
                twist: w_twist,
                stored: w_stored,
                damp_force: w_damp,
                scale,
                force: w_force,
                torque: w_torque,
                record,
                ..
            } = wall_list;
            let (pw, wall_first): (&[[u32; 2]], &[u32]) = (pw, wall_first);
            let (w_active, w_ptr, w_anchor) = (
                Shared::new(w_active),
                Shared::new(w_ptr),
                Shared::new(anchor),
            );
            let (w_twist, w_stored, w_damp) = (
                Shared::new(w_twist),
                Shared::new(w_stored),
                Shared::new(w_damp),
            );
            let (w_scale, w_force, w_torque, w_record) = (
                Shared::new(scale),
                Shared::new(w_force),
                Shared::new(w_torque),
                Shared::new(record),
            );
            let d2_slots = Shared::new(&mut d2);
            let tally_slots = Shared::new(&mut tallies);
            let claims_a = Claims::new(grain_chunks, threads);
            let claims_b = Claims::new(pair_chunks, threads);
            let claims_c = Claims::new(grain_chunks, threads);
            let barrier = SpinBarrier::new(threads);
            team::run(|t, _| {
                // Phase A: the predictor.
                {
                    let src = Predictor {
                        // SAFETY: `vel` and `omega` are written only in phase C.
                        vel: unsafe { vel.all() },
                        omega: unsafe { omega.all() },
                        force,
                        torque,
                        kin,
                        ref_pos,
                        dt,
                        inv_m,
                        inv_inertia: inv_i,
                        with_rot,
                    };
                    while let Some(c) = claims_a.claim(t) {
                        let r = grain_range(c);
                        // SAFETY: chunk c is this member's alone in this phase.
                        let (x, k) = unsafe { (pos.part_mut(r.clone()), rot.part_mut(r.clone())) };
                        let m = src.grains(r.start, x, k);
                        // SAFETY: as above (slot c).
                        let slot = unsafe { d2_slots.part_mut(c..c + 1) };
                        slot[0] = m;
                    }
                }
                barrier.wait();
                // Every member reads the same slots and so takes the same decision.
                // SAFETY: no member writes the slots after phase A.
                let big = unsafe { d2_slots.all() }
                    .iter()
                    .copied()
                    .fold(0.0, f64::max);
                if big >= limit || big.is_nan() {
                    return;
                }
                // Phase B: the pair kernel, and the wall kernel on member 0.
                {
                    // SAFETY: `pos` and `rot` are written only in phase A.
                    let (all_pos, all_rot) = unsafe { (pos.all(), rot.all()) };
                    let ctx = step_ctx(material, effects, dt, all_pos, all_rot, &planes, options);
                    if t == 0 && has_walls {
                        // SAFETY: the wall list is member 0's alone in this phase.
                        let chunk = unsafe {
                            WallChunk {
                                pw,
                                active: w_active.part_mut(0..w_active.len()),
                                ptr: w_ptr.part_mut(0..w_ptr.len()),
                                anchor: w_anchor.part_mut(0..w_anchor.len()),
                                twist: w_twist.part_mut(0..w_twist.len()),
                                stored: w_stored.part_mut(0..w_stored.len()),
                                damp_force: w_damp.part_mut(0..w_damp.len()),
                                scale: w_scale.part_mut(0..w_scale.len()),
                                force: w_force.part_mut(0..w_force.len()),
                                torque: w_torque.part_mut(0..w_torque.len()),
                                record: w_record.part_mut(0..w_record.len()),
                            }
                        };
                        let out = kernel::wall_chunk::<R, S, T, D, L>(&ctx, &views, chunk);
                        wall_failed.store(out.is_err(), Ordering::Relaxed);
                        *wall_out.lock().expect("wall result") = Some(out);
                    }
                    while let Some(c) = claims_b.claim(t) {
                        let (pr, gr) = (bounds[c]..bounds[c + 1], grains[c]..grains[c + 1]);
                        let fr = far_bounds[c]..far_bounds[c + 1];
                        // SAFETY: chunk c's pairs and grains are this member's alone in
                        // this phase.
                        let chunk = unsafe {
                            PairChunk {
                                first_grain: grains[c],
                                grain_force: force_new.part_mut(gr.clone()),
                                grain_torque: torque_new.part_mut(gr),
                                ij: &ij[pr.clone()],
                                active: p_active.part_mut(pr.clone()),
                                ptr: p_ptr.part_mut(pr.clone()),
                                twist: p_twist.part_mut(pr.clone()),
                                stored: p_stored.part_mut(pr.clone()),
                                damp_force: p_damp.part_mut(pr.clone()),
                                kappa: p_kappa.part_mut(pr.clone()),
                                far_force: far_force.part_mut(fr.clone()),
                                far_torque: far_torque.part_mut(fr),
                            }
                        };
                        let tally = kernel::pair_chunk_dispatch::<R, S, T, D, L>(&ctx, chunk);
                        // SAFETY: slot c is this member's alone.
                        let slot = unsafe { tally_slots.part_mut(c..c + 1) };
                        slot[0] = tally;
                    }
                }
                barrier.wait();
                if wall_failed.load(Ordering::Relaxed) {
                    return;
                }
                // Phase C: the gather with the corrector.
                // SAFETY: the pair and wall results are written only in phase B.
                let src = unsafe {
                    Gather {
                        far_by_j,
                        far_first,
                        far_force: far_force.all(),
                        far_torque: far_torque.all(),
                        wall_first,
                        wall_force: w_force.all(),
                        wall_torque: w_torque.all(),
                        torques,
                        correct: true,
                        f0: force,
                        t0: torque,
                        kin,
                        dt,
                        inv_m,
                        inv_i,
                    }
                };
                while let Some(c) = claims_c.claim(t) {
                    let r = grain_range(c);
                    // SAFETY: chunk c is this member's alone in this phase.
                    let (fs, ts, vs, ws) = unsafe {
                        (
                            force_new.part_mut(r.clone()),
                            torque_new.part_mut(r.clone()),
                            vel.part_mut(r.clone()),
                            omega.part_mut(r.clone()),
                        )
                    };
                    src.grains(r.start, fs, ts, vs, ws);
                }
            })
        };
        if ran.is_none() {
            return TeamStep::NotRun;
        }
        let big = d2.iter().copied().fold(0.0, f64::max);
        if big >= limit || big.is_nan() {
            return TeamStep::Predicted(big);
        }
        let mut tally = Tally::default();
        tallies.iter().for_each(|p| tally.add(p));
        TeamStep::Evaluated(tally, wall_out.into_inner().expect("wall result"))
    }
}

/// What an evaluation is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Pass {
    /// Forces of the current state without advancing it (no rotation, no twist step).
    Frozen,
    /// Inside a step: `kin` written by the predictor, the corrector applied in the gather.
    Step,
}

/// Lengths of the per-contact state arrays ([`Simulation::state_lengths`]). Which arrays
/// exist follows [`Layout::of`]: pointers with rolling or sliding, the wall anchor with
/// sliding, twist angles with twisting, stored overlaps with damping, previous damping
/// forces with damping and the ledger, previous κ (pairs) and force scales (walls) with
/// the ledger, torque slots with any spring. Glue has no array of its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StateLengths {
    pub pair_candidates: usize,
    pub pair_pointers: usize,
    pub pair_twist: usize,
    pub pair_stored: usize,
    pub pair_damp_force: usize,
    pub pair_kappa: usize,
    /// Far pairs (their force slots exist with every effect set).
    pub far_pairs: usize,
    pub far_torque: usize,
    pub wall_candidates: usize,
    pub wall_pointers: usize,
    pub wall_anchor: usize,
    pub wall_twist: usize,
    pub wall_stored: usize,
    pub wall_damp_force: usize,
    pub wall_scale: usize,
    pub wall_torque: usize,
}

/// A grain simulation.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Simulation {
    pub material: Material,
    pub effects: Effects,
    layout: Layout,
    /// Time step [s].
    pub dt: f64,
    /// Simulated time [s].
    pub time: f64,
    pub steps: u64,
    /// Positions [cm], velocities [cm s⁻¹], angular velocities [rad s⁻¹].
    pub pos: Vec<V3>,
    pub vel: Vec<V3>,
    pub omega: Vec<V3>,
    /// Forces [dyn] and torques [dyn cm] of the current step.
    pub force: Vec<V3>,
    pub torque: Vec<V3>,
    force_new: Vec<V3>,
    torque_new: Vec<V3>,
    /// Per-grain rotation of the current step for the kernels (scratch, rebuilt by
    /// every evaluation, so not part of a checkpoint).
    #[serde(skip)]
    rot: Vec<GrainRotation>,
    /// Grains whose velocity is prescribed (they ignore forces and do not rotate).
    kinematic: Vec<bool>,
    /// Indices of the prescribed grains (sorted).
    kinematic_list: Vec<usize>,
    pub walls: Vec<Wall>,
    pairs: PairList,
    wall_list: WallList,
    /// Verlet skin [cm].
    pub skin: f64,
    ref_pos: Vec<V3>,
    ref_walls: Vec<V3>,
    pub rebuilds: u64,
    pub ledger: Ledger,
    /// Global velocity damping factor per step (sample preparation only, model.md §5.3).
    pub velocity_damping: Option<f64>,
    external_power: f64,
    pub last_tally: Tally,
    /// How the pair kernel runs (same bits every way); a run-time choice of the caller,
    /// not part of a checkpoint.
    #[serde(skip)]
    pub kernel: KernelOptions,
    /// Wall time per phase of the step when on (`Some`); a run-time choice of the caller,
    /// not part of a checkpoint, and no bit of the state depends on it.
    #[serde(skip)]
    pub phase_clock: Option<Box<PhaseClock>>,
}

impl Simulation {
    /// A simulation of `sample` (its contacts are kept with their state).
    pub fn new(
        material: Material,
        effects: Effects,
        dt: f64,
        sample: &Sample,
    ) -> Result<Self, RunError> {
        Self::from_sample(material, effects, dt, sample.clone())
    }

    /// As [`Simulation::new`], consuming the sample: its arrays move into the simulation
    /// and its contact list is freed before the Verlet list is built, so a large sample
    /// is never held twice (peak memory of the set-up, `docs/performance.md`).
    pub fn from_sample(
        material: Material,
        effects: Effects,
        dt: f64,
        mut sample: Sample,
    ) -> Result<Self, RunError> {
        effects.validate()?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(
                InputError::invalid("integrator.dt", "must be a positive time step in s").into(),
            );
        }
        let (name, shortest) = material.shortest_spring_period();
        if dt > MAX_DT_FRACTION * shortest * (1.0 + 1e-12) {
            return Err(InputError::invalid(
                "integrator.dt",
                format!(
                    "Δt = {dt:e} s exceeds 0.05 of the shortest spring period, {name} = {shortest:e} s (docs/model.md §5.2)"
                ),
            )
            .into());
        }
        let n = sample.len();
        if n == 0 {
            return Err(InputError::invalid(
                "sample",
                "holds no grains: nothing to simulate (a generator whose box holds no grain, or an empty file); give a larger size_um",
            )
            .into());
        }
        let check = |name: &str, v: &[V3], allow_empty: bool| -> Result<(), InputError> {
            if !(v.len() == n || allow_empty && v.is_empty()) {
                return Err(InputError::invalid(
                    format!("sample.{name}"),
                    format!("has {} entries for {n} grains", v.len()),
                ));
            }
            if let Some(k) = v.iter().position(|x| !x.iter().all(|c| c.is_finite())) {
                return Err(InputError::invalid(
                    format!("sample.{name}"),
                    format!("grain {k} has a non-finite value"),
                ));
            }
            Ok(())
        };
        check("positions", &sample.positions, false)?;
        check("velocities", &sample.velocities, false)?;
        check("angular_velocities", &sample.angular_velocities, false)?;
        check("forces", &sample.forces, true)?;
        check("torques", &sample.torques, true)?;
        let mut last = None;
        for (k, c) in sample.contacts.iter().enumerate() {
            if c.i >= c.j || c.j as usize >= n || last.is_some_and(|l| l >= (c.i, c.j)) {
                return Err(InputError::invalid(
                    "sample.contacts",
                    format!(
                        "contact {k} ({}, {}) is not sorted with i < j < N",
                        c.i, c.j
                    ),
                )
                .into());
            }
            last = Some((c.i, c.j));
        }
        let layout = Layout::of(&effects);
        let pairs = PairList::from_contacts(n, &sample.contacts, layout);
        sample.contacts = Vec::new();
        let mut sim = Self {
            layout,
            dt,
            time: 0.0,
            steps: 0,
            pos: std::mem::take(&mut sample.positions),
            vel: std::mem::take(&mut sample.velocities),
            omega: std::mem::take(&mut sample.angular_velocities),
            force: vec![V3::zeros(); n],
            torque: vec![V3::zeros(); n],
            force_new: vec![V3::zeros(); n],
            torque_new: vec![V3::zeros(); n],
            rot: Vec::new(),
            kinematic: vec![false; n],
            kinematic_list: Vec::new(),
            walls: Vec::new(),
            pairs,
            wall_list: WallList::default(),
            skin: DEFAULT_SKIN_RADII * material.radius,
            ref_pos: Vec::new(),
            ref_walls: Vec::new(),
            rebuilds: 0,
            ledger: Ledger::default(),
            velocity_damping: None,
            external_power: 0.0,
            last_tally: Tally::default(),
            kernel: KernelOptions::default(),
            phase_clock: None,
            material,
            effects,
        };
        sim.wall_list.clear(n);
        sim.rebuild();
        if sample.forces.len() == n && sample.torques.len() == n {
            sim.force = sample.forces;
            sim.torque = sample.torques;
            sim.refresh_ledger_state()?;
        } else {
            sim.prime()?;
        }
        Ok(sim)
    }

    pub fn len(&self) -> usize {
        self.pos.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }

    /// Sets the Verlet skin [cm] (must exceed δ_c so that no bond can be missed).
    pub fn set_skin(&mut self, skin: f64) -> Result<(), InputError> {
        if !(skin.is_finite() && skin > 2.0 * self.material.wall.delta_c) {
            return Err(InputError::invalid(
                "integrator.skin_radii",
                "the Verlet skin must exceed 2δ_c (default 0.1 radii)",
            ));
        }
        if skin != self.skin {
            // The results do not depend on when the list is rebuilt (tests/bench_scene.rs);
            // an unchanged skin keeps the list and saves a second set-up peak of memory.
            self.skin = skin;
            self.rebuild();
        }
        Ok(())
    }

    /// Prescribes the velocity and angular velocity of grain `k` (it then ignores the
    /// forces and torques on it, which are still recorded).
    pub fn prescribe(&mut self, k: usize, velocity: V3, omega: V3) {
        if !self.kinematic[k] {
            self.kinematic[k] = true;
            let at = self.kinematic_list.partition_point(|&g| g < k);
            self.kinematic_list.insert(at, k);
        }
        self.vel[k] = velocity;
        self.omega[k] = omega;
    }

    /// State array lengths (pointers, twist, stored overlap) of the pair list: zero for
    /// a disabled effect.
    pub fn state_sizes(&self) -> [usize; 3] {
        [
            self.pairs.ptr.len(),
            self.pairs.twist.len(),
            self.pairs.stored.len(),
        ]
    }

    /// Lengths of every per-contact state array of the pair and wall lists: zero for the
    /// arrays of a disabled effect, the candidate count otherwise.
    pub fn state_lengths(&self) -> StateLengths {
        let (p, w) = (&self.pairs, &self.wall_list);
        StateLengths {
            pair_candidates: p.len(),
            pair_pointers: p.ptr.len(),
            pair_twist: p.twist.len(),
            pair_stored: p.stored.len(),
            pair_damp_force: p.damp_force.len(),
            pair_kappa: p.kappa.len(),
            far_pairs: p.far_force.len(),
            far_torque: p.far_torque.len(),
            wall_candidates: w.len(),
            wall_pointers: w.ptr.len(),
            wall_anchor: w.anchor.len(),
            wall_twist: w.twist.len(),
            wall_stored: w.stored.len(),
            wall_damp_force: w.damp_force.len(),
            wall_scale: w.scale.len(),
            wall_torque: w.torque.len(),
        }
    }

    pub fn is_prescribed(&self, k: usize) -> bool {
        self.kinematic[k]
    }

    /// Replaces the walls (wall contacts are dropped and re-detected).
    /// Checks a simulation decoded from a checkpoint before it is stepped: a payload whose
    /// hash is valid can still hold arrays that disagree (a build with another layout, a
    /// damaged writer). Every per-grain array has one entry per grain, positions and
    /// velocities are finite, Δt is within the spring-period limit, every contact names
    /// two grains i < j of the sample with its state arrays of one length (or empty when
    /// the effect is off), and the per-grain offsets of the contact list are consistent.
    pub fn check_decoded(&self) -> Result<(), String> {
        let n = self.pos.len();
        if n == 0 {
            return Err("it holds no grains".into());
        }
        for (name, len) in [
            ("velocities", self.vel.len()),
            ("angular velocities", self.omega.len()),
            ("forces", self.force.len()),
            ("torques", self.torque.len()),
            ("prescribed flags", self.kinematic.len()),
        ] {
            if len != n {
                return Err(format!("{len} {name} for {n} grains"));
            }
        }
        self.effects
            .validate()
            .map_err(|e| format!("its effects are invalid: {e}"))?;
        if self.layout != Layout::of(&self.effects) {
            return Err("its contact-state layout does not match its effects".into());
        }
        if let Some(f) = self.velocity_damping
            && !(f > 0.0 && f <= 1.0)
        {
            return Err(format!("velocity damping factor {f} is outside (0, 1]"));
        }
        if !self.external_power.is_finite() || !self.ledger.total().is_finite() {
            return Err("its energy ledger is not finite".into());
        }
        // The derived constants must be the ones the parameters give.
        match Material::new(self.material.params.clone()) {
            Ok(m) if m == self.material => {}
            Ok(_) => {
                return Err("the material's derived constants differ from its parameters".into());
            }
            Err(e) => return Err(format!("its material is invalid: {e}")),
        }
        let finite3 = |v: &[V3]| v.iter().position(|x| !x.iter().all(|c| c.is_finite()));
        for (name, v) in [
            ("position", &self.pos),
            ("velocity", &self.vel),
            ("angular velocity", &self.omega),
            ("force", &self.force),
            ("torque", &self.torque),
            ("next force", &self.force_new),
            ("next torque", &self.torque_new),
            ("Verlet reference position", &self.ref_pos),
            ("wall reference position", &self.ref_walls),
        ] {
            if let Some(i) = finite3(v) {
                return Err(format!("entry {i} of the {name}s is not finite"));
            }
        }
        if !(self.time.is_finite() && self.skin.is_finite() && self.skin > 0.0) {
            return Err(format!(
                "time {:e} s or Verlet skin {:e} cm is not a finite positive number",
                self.time, self.skin
            ));
        }
        if let Some(&k) = self.kinematic_list.iter().find(|&&k| k >= n) {
            return Err(format!("prescribed grain {k} of {n}"));
        }
        let (name, shortest) = self.material.shortest_spring_period();
        if !(self.dt > 0.0 && self.dt <= MAX_DT_FRACTION * shortest * (1.0 + 1e-12)) {
            return Err(format!(
                "Δt = {:e} s is outside (0, 0.05 {name} = {:e} s]",
                self.dt,
                MAX_DT_FRACTION * shortest
            ));
        }
        let p = &self.pairs;
        let m = p.ij.len();
        if let Some((k, ij)) =
            p.ij.iter()
                .enumerate()
                .find(|(_, ij)| !(ij[0] < ij[1] && (ij[1] as usize) < n))
        {
            return Err(format!(
                "contact {k} joins grains {} and {} of {n}",
                ij[0], ij[1]
            ));
        }
        for (name, len) in [
            ("active flags", p.active.len()),
            ("rolling pointers", p.ptr.len()),
            ("twist angles", p.twist.len()),
            ("stored overlaps", p.stored.len()),
            ("damping forces", p.damp_force.len()),
            ("glue factors", p.kappa.len()),
        ] {
            if len != m && len != 0 {
                return Err(format!("{len} {name} for {m} contacts"));
            }
        }
        // A contact is active only while its grains are within the break distance
        // 2r + δ_c (the kernel breaks it beyond, at the positions it ends the step with).
        let reach = 2.0 * self.material.radius + self.material.pair.delta_c;
        if let Some(k) = (0..m).find(|&k| {
            p.active[k] && {
                let [i, j] = p.ij[k];
                (self.pos[i as usize] - self.pos[j as usize]).norm() > reach * (1.0 + 1e-9)
            }
        }) {
            let [i, j] = p.ij[k];
            return Err(format!(
                "contact {k} of grains {i} and {j} is active beyond the break distance 2r + δ_c"
            ));
        }
        let ptr_bad = p
            .ptr
            .iter()
            .position(|pp| !pp.iter().all(|v| v.iter().all(|c| c.is_finite())));
        let scalar_bad = [&p.twist, &p.stored, &p.damp_force, &p.kappa]
            .iter()
            .find_map(|v| v.iter().position(|x| !x.is_finite()));
        if let Some(k) = ptr_bad.or(scalar_bad) {
            return Err(format!("the state of contact {k} is not finite"));
        }
        if p.first.len() != n + 1
            || p.first.first() != Some(&0)
            || p.first.last().map(|&l| l as usize) != Some(m)
            || p.first.windows(2).any(|w| w[0] > w[1])
        {
            return Err(format!(
                "the contact offsets ({} entries) do not match {n} grains and {m} contacts",
                p.first.len()
            ));
        }
        let wl = &self.wall_list;
        let wall_state_bad = wl
            .ptr
            .iter()
            .chain(&wl.anchor)
            .chain(&wl.force)
            .any(|v| !v.iter().all(|c| c.is_finite()))
            || [&wl.twist, &wl.stored, &wl.damp_force, &wl.scale]
                .iter()
                .any(|v| v.iter().any(|x| !x.is_finite()));
        if wall_state_bad {
            return Err("the state of a wall contact is not finite".into());
        }
        if let Some(pw) = wl
            .pw
            .iter()
            .find(|pw| pw[0] as usize >= n || pw[1] as usize >= self.walls.len())
        {
            return Err(format!(
                "a wall contact joins grain {} and wall {}",
                pw[0], pw[1]
            ));
        }
        if let Some((w, _)) = self.walls.iter().enumerate().find(|(_, w)| {
            !(w.distance(&V3::zeros()).is_finite() && w.velocity.iter().all(|c| c.is_finite()))
        }) {
            return Err(format!("wall {w} has a non-finite plane or velocity"));
        }
        Ok(())
    }

    pub fn set_walls(&mut self, walls: Vec<Wall>) -> Result<(), RunError> {
        self.walls = walls;
        self.wall_list.clear(self.len());
        self.rebuild();
        self.prime()
    }

    /// Switches the glue near the plates flagged `glue` on or off (the contact layout does
    /// not change).
    pub fn set_glue(
        &mut self,
        glue: Option<crate::engine::effects::Glue>,
    ) -> Result<(), InputError> {
        if let Some(g) = &glue {
            g.validate()?;
        }
        self.effects.glue = glue;
        Ok(())
    }

    /// Number of active pair contacts.
    pub fn contacts(&self) -> usize {
        self.pairs.active_count()
    }

    /// Number of pair candidates in the Verlet list (active contacts included).
    pub fn candidates(&self) -> usize {
        self.pairs.len()
    }

    /// Number of far pair candidates: grain j outside the kernel chunk of grain i, whose
    /// j side the gather adds (the others' the kernel adds itself).
    pub fn far_candidates(&self) -> usize {
        self.pairs.far_force.len()
    }

    /// Number of active wall contacts.
    pub fn wall_contacts(&self) -> usize {
        self.wall_list.active.iter().filter(|&&a| a).count()
    }

    /// Mean coordination number n_c = 2 N_c / N.
    pub fn coordination_number(&self) -> f64 {
        if self.is_empty() {
            0.0
        } else {
            2.0 * self.contacts() as f64 / self.len() as f64
        }
    }

    /// Contact count of each grain.
    pub fn contact_counts(&self) -> Vec<u32> {
        let mut c = vec![0u32; self.len()];
        for (k, p) in self.pairs.ij.iter().enumerate() {
            if self.pairs.active[k] {
                c[p[0] as usize] += 1;
                c[p[1] as usize] += 1;
            }
        }
        c
    }

    /// The active pair contacts as grain index pairs (i < j), sorted.
    pub fn bonds(&self) -> Vec<[u32; 2]> {
        let mut b: Vec<[u32; 2]> = (0..self.pairs.ij.len())
            .filter(|&k| self.pairs.active[k])
            .map(|k| {
                let [i, j] = self.pairs.ij[k];
                [i.min(j), i.max(j)]
            })
            .collect();
        b.sort_unstable();
        b
    }

    /// The current state as a sample (forces and torques included, so it resumes exactly).
    pub fn to_sample(&self, provenance: crate::sample::Provenance) -> Sample {
        Sample {
            material: self.material.params.clone(),
            positions: self.pos.clone(),
            velocities: self.vel.clone(),
            angular_velocities: self.omega.clone(),
            forces: self.force.clone(),
            torques: self.torque.clone(),
            contacts: self
                .pairs
                .to_contacts(&self.pos, self.material.radius, self.layout),
            provenance,
        }
    }

    /// Deletes every contact and re-detects them at d < 2r with relaxed springs
    /// (model.md §7.1): stretched bonds in (2r, 2r + δ_c) are lost.
    pub fn reset_contacts(&mut self) -> Result<(), RunError> {
        let mut s = self.to_sample(Default::default());
        s.detect_contacts(self.material.radius);
        self.pairs = PairList::from_contacts(self.len(), &s.contacts, self.layout);
        self.wall_list.clear(self.len());
        self.rebuild();
        self.prime()
    }

    fn rebuild(&mut self) {
        let n = self.len();
        let r = self.material.radius;
        let cut = 2.0 * r + self.skin;
        let grid = HashGrid::from_points(cut, &self.pos);
        let pos = &self.pos;
        let cut2 = cut * cut;
        let candidates: Vec<Vec<u32>> = (0..n)
            .into_par_iter()
            .map(|i| {
                let mut v = Vec::new();
                grid.for_each_candidate(&pos[i], cut, |j| {
                    if j as usize > i && (pos[j as usize] - pos[i]).norm_squared() < cut2 {
                        v.push(j);
                    }
                });
                v.sort_unstable();
                v
            })
            .collect();
        drop(grid);
        self.pairs.rebuild(n, &candidates, self.layout);
        drop(candidates);
        let mut wc = Vec::new();
        for (i, x) in self.pos.iter().enumerate() {
            for (w, wall) in self.walls.iter().enumerate() {
                if wall.distance(x) < r + self.skin {
                    wc.push([i as u32, w as u32]);
                }
            }
        }
        self.wall_list.rebuild(n, &wc, self.layout);
        self.ref_pos.clone_from(&self.pos);
        self.ref_walls = self.walls.iter().map(|w| w.position).collect();
        self.rebuilds += 1;
    }

    fn glue_planes(&self) -> Vec<(V3, V3)> {
        self.walls
            .iter()
            .filter(|w| w.glue)
            .map(|w| (w.position, w.normal))
            .collect()
    }

    fn wall_views(&self) -> Vec<WallView> {
        let glue_mult = self.effects.glue.map_or(1.0, |g| g.wall_multiplier);
        self.walls
            .iter()
            .map(|w| WallView {
                position: w.position,
                normal: w.normal,
                compression: w.modifiers.compression
                    * if w.glue && self.effects.glue.is_some() {
                        glue_mult
                    } else {
                        1.0
                    },
                rolling: w.modifiers.rolling,
                sliding: w.modifiers.sliding,
                twisting: w.modifiers.twisting,
            })
            .collect()
    }

    /// Evaluates all contacts at the current positions into `force_new`/`torque_new`.
    /// `Frozen`: pointers are not rotated and twists not advanced (ω and τ taken as zero),
    /// so a fresh or loaded state is evaluated without advancing it. `Step`: the
    /// predictor has written `kin`, and the gather pass also applies the corrector.
    fn evaluate(&mut self, mode: Pass) -> Result<Tally, RunError> {
        let m = &self.material;
        let planes = self.glue_planes();
        let views = self.wall_views();
        if mode == Pass::Frozen {
            self.rot.clear();
            self.rot.resize(self.pos.len(), GrainRotation::NONE);
        }
        let ctx = step_ctx(
            m,
            &self.effects,
            self.dt,
            &self.pos,
            &self.rot,
            &planes,
            self.kernel,
        );
        let mut lap = phase_clock::start(self.phase_clock.is_some());
        let tally = kernel::dispatch(
            &self.effects,
            PairPass {
                ctx: &ctx,
                pairs: &mut self.pairs,
                grain_force: &mut self.force_new,
                grain_torque: &mut self.torque_new,
            },
        );
        phase_clock::lap(&mut self.phase_clock, Phase::PairKernel, &mut lap);
        let walls = (!self.walls.is_empty()).then(|| {
            kernel::dispatch(
                &self.effects,
                WallPass {
                    ctx: &ctx,
                    walls: &views,
                    list: &mut self.wall_list,
                },
            )
        });
        let tally = self.finish_walls(tally, walls)?;
        self.lap(Phase::WallKernel, &mut lap);
        self.gather(mode == Pass::Step);
        self.lap(Phase::GatherCorrector, &mut lap);
        Ok(tally)
    }

    /// Adds the wall pass's tally to the pairs' `tally` (or reports the grain that got
    /// behind a wall) and records each wall's forces, summed in candidate order
    /// (deterministic).
    fn finish_walls(
        &mut self,
        mut tally: Tally,
        walls: Option<Result<Tally, (u32, u32)>>,
    ) -> Result<Tally, RunError> {
        if let Some(wt) = walls {
            let wt = wt.map_err(|(p, w)| RunError::Unstable {
                step: self.steps,
                message: format!(
                    "grain {p} is behind wall '{}' (it overtook the grain): lower the wall speed or Δt",
                    self.walls[w as usize].name
                ),
            })?;
            tally.add(&wt);
        }
        for w in self.walls.iter_mut() {
            w.force = V3::zeros();
            w.force_on_grains = V3::zeros();
        }
        for (k, pw) in self.wall_list.pw.iter().enumerate() {
            let w = &mut self.walls[pw[1] as usize];
            w.force += self.wall_list.record[k];
            w.force_on_grains += self.wall_list.force[k];
        }
        Ok(tally)
    }

    /// Completes the per-grain sums in a fixed order: the pair kernel left gravity plus
    /// the grain's own (i-side) pair forces in `force_new`/`torque_new`; this adds the
    /// pairs where the grain is j, then its wall contacts. With `correct`, the same pass
    /// applies the velocity-Verlet corrector (model.md §5.1 step 5) to each grain as soon
    /// as its new force is complete (one parallel pass instead of two per step).
    fn gather(&mut self, correct: bool) {
        let (p, wl) = (&self.pairs, &self.wall_list);
        let src = Gather {
            far_by_j: &p.far_by_j,
            far_first: &p.far_first,
            far_force: &p.far_force,
            far_torque: &p.far_torque,
            wall_first: &wl.first,
            wall_force: &wl.force,
            wall_torque: &wl.torque,
            torques: self.layout.torques,
            correct,
            f0: &self.force,
            t0: &self.torque,
            kin: &self.kinematic,
            dt: self.dt,
            inv_m: 1.0 / self.material.mass,
            inv_i: 1.0 / self.material.moment_of_inertia,
        };
        let gc = grain_chunk(self.force_new.len());
        self.force_new
            .par_chunks_mut(gc)
            .zip(self.torque_new.par_chunks_mut(gc))
            .zip(self.vel.par_chunks_mut(gc))
            .zip(self.omega.par_chunks_mut(gc))
            .enumerate()
            .for_each(|(c, (((fs, ts), vs), ws))| src.grains(c * gc, fs, ts, vs, ws));
    }

    /// Forces of the current state without advancing it (start of a run).
    fn prime(&mut self) -> Result<(), RunError> {
        let mut t = self.evaluate(Pass::Frozen)?;
        // The stored κ of loaded or re-detected contacts is only refreshed here.
        t.w_glue = 0.0;
        std::mem::swap(&mut self.force, &mut self.force_new);
        std::mem::swap(&mut self.torque, &mut self.torque_new);
        self.book(&t);
        self.external_power = self.external_power_now();
        Ok(())
    }

    fn refresh_ledger_state(&mut self) -> Result<(), RunError> {
        // Potentials of a loaded state: evaluate on a copy so that the state is untouched.
        let mut probe = self.clone();
        let t = probe.evaluate(Pass::Frozen)?;
        self.book(&t);
        self.external_power = self.external_power_now();
        Ok(())
    }

    fn book(&mut self, t: &Tally) {
        self.last_tally = *t;
        let l = &mut self.ledger;
        l.contacts_made += t.made;
        l.contacts_broken += t.broken;
        l.wall_contacts_made += t.wall_made;
        l.wall_contacts_broken += t.wall_broken;
        if !self.effects.ledger {
            return;
        }
        l.book(t);
        let (m, inertia) = (self.material.mass, self.material.moment_of_inertia);
        l.kinetic = 0.5 * m * det_sum(&self.vel, |v| v.norm_squared());
        l.rotational = 0.5 * inertia * det_sum(&self.omega, |w| w.norm_squared());
        l.potential_gravity = if self.effects.gravity {
            m * GRAVITY_CM_S2 * det_sum(&self.pos, |x| x.y)
        } else {
            0.0
        };
    }

    /// Power delivered to the grains by moving walls and prescribed grains [erg s⁻¹].
    fn external_power_now(&self) -> f64 {
        let walls: f64 = self
            .walls
            .iter()
            .map(|w| w.force_on_grains.dot(&w.velocity))
            .sum();
        let grains: f64 = self
            .kinematic_list
            .iter()
            .map(|&k| self.force[k].dot(&self.vel[k]) + self.torque[k].dot(&self.omega[k]))
            .sum();
        walls + grains
    }

    /// Squared displacement since the last rebuild at which the Verlet list is rebuilt:
    /// half the skin.
    fn rebuild_threshold(&self) -> f64 {
        0.25 * self.skin * self.skin
    }

    fn predictor(&self) -> Predictor<'_> {
        Predictor {
            vel: &self.vel,
            omega: &self.omega,
            force: &self.force,
            torque: &self.torque,
            kin: &self.kinematic,
            ref_pos: &self.ref_pos,
            dt: self.dt,
            inv_m: 1.0 / self.material.mass,
            inv_inertia: 1.0 / self.material.moment_of_inertia,
            with_rot: self.layout.pointers,
        }
    }

    /// Predictor (model.md §5.1 step 1), fused with the largest squared displacement
    /// since the last rebuild and with the per-grain rotation record the kernels read
    /// (one parallel pass). Returns that displacement (+∞ for a non-finite position).
    fn predict(&mut self) -> f64 {
        let gc = grain_chunk(self.pos.len());
        let mut pos = std::mem::take(&mut self.pos);
        let mut rot = std::mem::take(&mut self.rot);
        let src = self.predictor();
        let parts: Vec<f64> = pos
            .par_chunks_mut(gc)
            .zip(rot.par_chunks_mut(gc))
            .enumerate()
            .map(|(c, (x, k))| src.grains(c * gc, x, k))
            .collect();
        self.pos = pos;
        self.rot = rot;
        parts.into_iter().fold(0.0, f64::max)
    }

    /// Books the time since `*lap` to `phase` when the phase clock is on.
    #[inline]
    fn lap(&mut self, phase: Phase, lap: &mut Option<std::time::Instant>) {
        phase_clock::lap(&mut self.phase_clock, phase, lap);
    }

    /// One velocity-Verlet step.
    pub fn step(&mut self) -> Result<(), RunError> {
        let mut lap = phase_clock::start(self.phase_clock.is_some());
        let dt = self.dt;
        // The walls advance with the grains (they do not enter the predictor).
        for w in self.walls.iter_mut() {
            w.position += dt * w.velocity;
        }
        let wall_moved = self
            .walls
            .iter()
            .zip(&self.ref_walls)
            .any(|(w, r)| (w.position - r).norm() >= 0.5 * self.skin);
        self.rot.resize(self.pos.len(), GrainRotation::NONE);
        // One team for the whole step where the pool has threads to spare and no rebuild
        // is due; the rayon passes otherwise. Same bits either way.
        let team = if wall_moved {
            TeamStep::NotRun
        } else {
            kernel::dispatch(&self.effects.clone(), TeamPass { sim: self })
        };
        let tally = match team {
            TeamStep::Evaluated(tally, walls) => {
                let tally = self.finish_walls(tally, walls)?;
                self.lap(Phase::TeamStep, &mut lap);
                tally
            }
            other => {
                let d2 = match other {
                    TeamStep::Predicted(d2) => d2,
                    _ => self.predict(),
                };
                self.lap(Phase::Predictor, &mut lap);
                if !d2.is_finite() {
                    let k = self
                        .pos
                        .iter()
                        .position(|x| !x.iter().all(|c| c.is_finite()))
                        .unwrap_or(0);
                    return Err(RunError::Unstable {
                        step: self.steps,
                        message: format!(
                            "grain {k} has a non-finite position: the run is unstable (reduce Δt)"
                        ),
                    });
                }
                if d2 >= self.rebuild_threshold() || wall_moved {
                    self.rebuild();
                    self.lap(Phase::NeighborRebuild, &mut lap);
                }
                // Forces at the new positions; the gather pass applies the corrector.
                let tally = self.evaluate(Pass::Step)?;
                lap = lap.map(|_| std::time::Instant::now());
                tally
            }
        };
        if let Some(f) = self.velocity_damping {
            let before = if self.effects.ledger {
                self.kinetic_energy()
            } else {
                0.0
            };
            for (k, (v, w)) in self.vel.iter_mut().zip(self.omega.iter_mut()).enumerate() {
                if !self.kinematic[k] {
                    *v *= f;
                    *w *= f;
                }
            }
            if self.effects.ledger {
                self.ledger.dissipated_velocity_damping += before - self.kinetic_energy();
            }
        }
        std::mem::swap(&mut self.force, &mut self.force_new);
        std::mem::swap(&mut self.torque, &mut self.torque_new);
        self.book(&tally);
        let p = self.external_power_now();
        self.ledger.external_work += 0.5 * (self.external_power + p) * dt;
        self.external_power = p;
        self.time += dt;
        self.steps += 1;
        self.lap(Phase::StepRest, &mut lap);
        Ok(())
    }

    /// Replaces the grain velocities (e.g. a random start) and updates the ledger.
    pub fn set_velocities(&mut self, vel: Vec<V3>) {
        assert_eq!(vel.len(), self.len());
        self.vel = vel;
        let t = self.last_tally;
        let l = self.ledger;
        self.book(&Tally {
            made: 0,
            broken: 0,
            wall_made: 0,
            wall_broken: 0,
            d_roll: 0.0,
            d_slide: 0.0,
            d_twist: 0.0,
            d_damp: 0.0,
            d_contact: 0.0,
            d_wall: 0.0,
            ..t
        });
        self.ledger.contacts_made = l.contacts_made;
        self.ledger.contacts_broken = l.contacts_broken;
    }

    /// Translational plus rotational kinetic energy [erg].
    pub fn kinetic_energy(&self) -> f64 {
        0.5 * self.material.mass * det_sum(&self.vel, |v| v.norm_squared())
            + 0.5 * self.material.moment_of_inertia * det_sum(&self.omega, |w| w.norm_squared())
    }

    /// Total linear momentum [g cm s⁻¹].
    pub fn momentum(&self) -> V3 {
        self.vel.iter().fold(V3::zeros(), |a, v| a + v) * self.material.mass
    }

    /// Total angular momentum about the origin [g cm² s⁻¹].
    pub fn angular_momentum(&self) -> V3 {
        let m = self.material.mass;
        let i = self.material.moment_of_inertia;
        self.pos
            .iter()
            .zip(&self.vel)
            .zip(&self.omega)
            .fold(V3::zeros(), |a, ((x, v), w)| a + m * x.cross(v) + i * w)
    }
}
