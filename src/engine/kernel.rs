//! The pair and wall force kernels, monomorphised for the effect set of a run.
//!
//! Const parameters: `R`, `S`, `T` are the rolling, sliding and twisting springs
//! (0 off, 1 elastic, 2 with inelastic limit), `D` normal damping, `L` the energy
//! ledger. Each pair adds its force and torque on grain i to that grain's running sum
//! (chunks hold whole blocks of grains). Its j side goes into grain j's sum too when j is
//! in the chunk's block (a near pair), or else to the pair's far slot, which the engine
//! gathers in a fixed order (see [`crate::engine`]); so results depend on neither the
//! thread count nor the Verlet skin.
//!
//! Without the ledger, pairs are evaluated four at a time (`pair_batch`, on the lane
//! types of [`crate::engine::lanes`]); a lane that makes, breaks or limits a contact goes to the
//! scalar path (`pair_scalar`), and the sums are still taken pair by pair. Both paths
//! do the same operations in the same order, so they give the same bits
//! (`tests/kernel_lanes.rs`).

use nalgebra::{Matrix3, Vector3};

use crate::engine::contact::pointers::GrainRotation;
use crate::engine::contact::{damping, jkr, pointers, rolling, sliding, twisting};
use crate::engine::effects::{Effects, Glue, GlueReference, Spring};
use crate::engine::lanes::{F4, M4, V4};
use crate::engine::ledger::Tally;
use crate::engine::prefetch::prefetch;
use crate::material::JkrConstants;

type V3 = Vector3<f64>;

/// Calls `V::visit` with the const parameters of the effect set.
pub trait KernelVisitor {
    type Out;
    fn visit<const R: u8, const S: u8, const T: u8, const D: bool, const L: bool>(
        self,
    ) -> Self::Out;
}

pub fn dispatch<V: KernelVisitor>(fx: &Effects, v: V) -> V::Out {
    match fx.rolling {
        Spring::Off => d1::<V, 0>(fx, v),
        Spring::Elastic => d1::<V, 1>(fx, v),
        Spring::Inelastic => d1::<V, 2>(fx, v),
    }
}

fn d1<V: KernelVisitor, const R: u8>(fx: &Effects, v: V) -> V::Out {
    match fx.sliding {
        Spring::Off => d2::<V, R, 0>(fx, v),
        Spring::Elastic => d2::<V, R, 1>(fx, v),
        Spring::Inelastic => d2::<V, R, 2>(fx, v),
    }
}

fn d2<V: KernelVisitor, const R: u8, const S: u8>(fx: &Effects, v: V) -> V::Out {
    match fx.twisting {
        Spring::Off => d3::<V, R, S, 0>(fx, v),
        Spring::Elastic => d3::<V, R, S, 1>(fx, v),
        Spring::Inelastic => d3::<V, R, S, 2>(fx, v),
    }
}

fn d3<V: KernelVisitor, const R: u8, const S: u8, const T: u8>(fx: &Effects, v: V) -> V::Out {
    match (fx.damped(), fx.ledger) {
        (false, false) => v.visit::<R, S, T, false, false>(),
        (false, true) => v.visit::<R, S, T, false, true>(),
        (true, false) => v.visit::<R, S, T, true, false>(),
        (true, true) => v.visit::<R, S, T, true, true>(),
    }
}

/// Read-only inputs shared by all contacts of a step.
pub struct Ctx<'a> {
    /// Grain positions of the evaluation [cm] (after the predictor in a step).
    pub pos: &'a [V3],
    /// Per-grain rotation of the step (θ and Δt ω; all [`GrainRotation::NONE`] when frozen).
    pub rot: &'a [GrainRotation],
    /// Body force on every grain (gravity or zero) [dyn].
    pub base_force: V3,
    pub dt: f64,
    pub radius: f64,
    pub pair: JkrConstants,
    pub wall: JkrConstants,
    pub normal_modifier: f64,
    pub k_roll: f64,
    pub k_slide: f64,
    pub k_twist: f64,
    pub k_roll_wall: f64,
    pub k_slide_wall: f64,
    pub k_twist_wall: f64,
    pub xi_roll: f64,
    pub xi_slide: f64,
    pub xi_slide_wall: f64,
    pub phi_twist: f64,
    /// Damping coefficient = visco·a + constant [g s⁻¹].
    pub damp_visco: f64,
    pub damp_constant: f64,
    /// Stored overlap of a new contact starts at zero (original code) instead of δ.
    pub damp_start_zero: bool,
    pub glue: Option<Glue>,
    /// (point, inward normal) of the glue plates.
    pub glue_planes: &'a [(V3, V3)],
    pub options: KernelOptions,
}

impl Ctx<'_> {
    /// Squared centre distances at which a pair touches, (2r)², and breaks, (2r + δ_c)²
    /// (model.md §2 hysteresis) [cm²].
    #[inline(always)]
    fn contact_range2(&self) -> (f64, f64) {
        let reach = 2.0 * self.radius + self.pair.delta_c;
        (4.0 * self.radius * self.radius, reach * reach)
    }

    #[inline]
    fn kappa(&self, xi: &V3, xj: &V3) -> f64 {
        let Some(g) = &self.glue else { return 1.0 };
        let x = match g.reference {
            GlueReference::Midpoint => 0.5 * (xi + xj),
            GlueReference::HigherIndex => *xj,
        };
        let d = self
            .glue_planes
            .iter()
            .map(|(p, n)| (x - p).dot(n))
            .fold(f64::INFINITY, f64::min);
        g.kappa(d, self.radius)
    }
}

/// Mutable slices of one chunk of the pair list: the pairs of the grains
/// `first_grain .. first_grain + grain_force.len()` (whole grains, so that each grain's
/// own sum belongs to one chunk).
pub struct PairChunk<'a> {
    pub first_grain: usize,
    /// Per-grain sums of the pairs' forces on their grain i (the base force, gravity,
    /// first) [dyn] and torques [dyn cm]; the gather adds the j sides and the walls.
    pub grain_force: &'a mut [V3],
    pub grain_torque: &'a mut [V3],
    pub ij: &'a [[u32; 2]],
    pub active: &'a mut [bool],
    pub ptr: &'a mut [[V3; 2]],
    pub twist: &'a mut [f64],
    pub stored: &'a mut [f64],
    pub damp_force: &'a mut [f64],
    /// κ of the previous step (ledger only).
    pub kappa: &'a mut [f64],
    /// The chunk's far pairs' outputs (`PairList::far_force`, `far_torque`): the pairs
    /// whose grain j lies beyond the chunk, in pair order. A near pair's j side goes
    /// straight into grain j's sum in `grain_force`/`grain_torque`.
    pub far_force: &'a mut [V3],
    pub far_torque: &'a mut [V3],
}

/// Potential energy of a pair's tangential springs [erg].
#[inline]
fn spring_energy<const R: u8, const S: u8>(c: &Ctx, n1: &V3, n2: &V3, n: &V3) -> f64 {
    let mut u = 0.0;
    if S > 0 {
        u += sliding::potential(c.k_slide, c.radius, n1, n2, n);
    }
    if R > 0 {
        u += rolling::potential(c.k_roll, c.pair.reduced_radius, n1, n2);
    }
    u
}

/// How the pair kernel runs; every choice gives the same bits (the tests that say so
/// switch them, and `examples/step_profile.rs` times them). A field of the simulation
/// ([`crate::engine::Simulation::kernel`]), set by its caller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KernelOptions {
    /// Pairs go four at a time through the lane path where it applies (`false`: every
    /// pair takes the scalar path).
    pub lanes: bool,
    /// Grain j's position and rotation are asked for ahead of its pair
    /// ([`crate::engine::prefetch`]).
    pub prefetch: bool,
    /// Which instruction-set build of the pair kernel runs.
    pub isa: Isa,
}

impl Default for KernelOptions {
    fn default() -> Self {
        Self {
            lanes: true,
            prefetch: true,
            isa: Isa::Detect,
        }
    }
}

/// Instruction-set build of the pair kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Isa {
    /// AVX2 where the CPU has it, else the baseline.
    #[default]
    Detect,
    /// The baseline (SSE2) build everywhere.
    Baseline,
}

/// How many pairs ahead of the one being evaluated grain j's data is asked for: at
/// 200,000 grains on one thread, 16 and 32 gave +8–16 % (two windows), 64 less
/// (`docs/performance.md`, "Grain j asked for ahead of its pair").
const PREFETCH_PAIRS: usize = 16;

/// [`pair_chunk`], compiled a second time with AVX2 and run where the CPU has it. The
/// arithmetic is the same IEEE 754 operations in the same order (Rust never fuses a
/// multiply and an add on its own), so both builds give the same bits; AVX2's
/// three-operand instructions save the register copies of the SSE2 build (14 % fewer
/// instructions per step, measured with callgrind).
#[inline]
pub fn pair_chunk_dispatch<const R: u8, const S: u8, const T: u8, const D: bool, const L: bool>(
    c: &Ctx,
    ch: PairChunk,
) -> Tally {
    #[cfg(target_arch = "x86_64")]
    if c.options.isa == Isa::Detect && std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: `pair_chunk_avx2` only requires the CPU to support AVX and AVX2, which
        // was checked at run time on the line above; it has no other precondition.
        return unsafe { pair_chunk_avx2::<R, S, T, D, L>(c, ch) };
    }
    pair_chunk::<R, S, T, D, L>(c, ch)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx,avx2")]
fn pair_chunk_avx2<const R: u8, const S: u8, const T: u8, const D: bool, const L: bool>(
    c: &Ctx,
    ch: PairChunk,
) -> Tally {
    pair_chunk::<R, S, T, D, L>(c, ch)
}

/// Evaluates every pair of a chunk (model.md §2–3); returns the chunk's tally.
#[inline(always)]
pub fn pair_chunk<const R: u8, const S: u8, const T: u8, const D: bool, const L: bool>(
    c: &Ctx,
    ch: PairChunk,
) -> Tally {
    let mut t = Tally::default();
    let ptrs = R > 0 || S > 0;
    let torques = ptrs || T > 0;
    // Re-slice every per-contact array to the chunk length once, so that indexing by
    // k < n needs no bounds check in the loop (arrays of disabled effects are empty
    // and never touched).
    let n = ch.ij.len();
    let used = |on: bool| if on { n } else { 0 };
    let ij = &ch.ij[..n];
    let active = &mut ch.active[..n];
    let ptr = &mut ch.ptr[..used(ptrs)];
    let twist = &mut ch.twist[..used(T > 0)];
    let stored = &mut ch.stored[..used(D)];
    let damp_force = &mut ch.damp_force[..used(D && L)];
    let kappa = &mut ch.kappa[..used(L)];
    let far_force = ch.far_force;
    let far_torque = &mut ch.far_torque[..if torques { far_force.len() } else { 0 }];
    let g0 = ch.first_grain;
    let grain_force = ch.grain_force;
    let grain_torque = &mut ch.grain_torque[..grain_force.len()];
    // Grains j >= g_end are outside the chunk: their pairs are far.
    let g_end = g0 + grain_force.len();
    grain_force.fill(c.base_force);
    grain_torque.fill(V3::zeros());
    let mut ch = PairChunk {
        first_grain: g0,
        grain_force,
        grain_torque,
        ij,
        active,
        ptr,
        twist,
        stored,
        damp_force,
        kappa,
        far_force,
        far_torque,
    };
    // Running sums of the current grain i (pairs are sorted by i), written back when i
    // changes. A grain's slot collects, in this order: the base force, the j sides of its
    // near pairs (pairs (i, j) with i < j come before grain j's own), then its own i
    // sides; the gather adds the far j sides and the walls.
    let mut cur = g0;
    let (mut sum_f, mut sum_t) = (c.base_force, V3::zeros());
    // The next far pair's slot.
    let mut q = 0usize;
    // Grain i's step matrix, built when the scalar path first needs it for this grain
    // (the lane path builds its own) and then kept for the grain's pairs.
    let mut m_i: Option<Matrix3<f64>> = None;
    // Pairs go four at a time through the lane path where it applies (no ledger: its
    // tallies stay scalar); the lanes it cannot finish, and the last n mod 4 pairs,
    // take the scalar path. Both give the same bits.
    let lanes = !L && c.options.lanes;
    // Grain j's position and rotation are asked for PREFETCH_PAIRS pairs ahead (the next
    // pair to ask for is `pf`; none when switched off).
    let mut pf = if !c.options.prefetch { n } else { 0 };
    let mut k = 0;
    while k < n {
        let batch = (lanes && k + 4 <= n).then(|| pair_batch::<R, S, T, D>(c, &ch, k));
        let width = if batch.is_some() { 4 } else { 1 };
        while pf < (k + width + PREFETCH_PAIRS).min(n) {
            let j = ch.ij[pf][1] as usize;
            prefetch(&c.pos[j]);
            if torques {
                prefetch(&c.rot[j]);
            }
            pf += 1;
        }
        for l in 0..width {
            let kk = k + l;
            let [i, j] = ch.ij[kk];
            let (i, j) = (i as usize, j as usize);
            if i != cur {
                ch.grain_force[cur - g0] = sum_f;
                ch.grain_torque[cur - g0] = sum_t;
                (cur, sum_f, sum_t) = (i, ch.grain_force[i - g0], ch.grain_torque[i - g0]);
                m_i = None;
            }
            // The far slot of this pair (usize::MAX for a near pair).
            let far = if j >= g_end {
                q += 1;
                q - 1
            } else {
                usize::MAX
            };
            let outcome = match &batch {
                Some(b) if b.regular.lane(l) => {
                    if ptrs {
                        ch.ptr[kk] = [b.n1.lane(l), b.n2.lane(l)];
                    }
                    if T > 0 {
                        ch.twist[kk] = b.phi.0[l];
                    }
                    if D {
                        ch.stored[kk] = b.delta.0[l];
                    }
                    t.active += 1;
                    t.batched += 1;
                    Outcome::Force(b.f.lane(l), b.ti.lane(l), b.tj.lane(l))
                }
                Some(b) if b.idle.lane(l) => Outcome::Idle,
                _ => pair_scalar::<R, S, T, D, L>(c, &mut ch, &mut t, kk, &mut m_i),
            };
            match outcome {
                Outcome::Idle => {}
                Outcome::Broken => {
                    // A far pair's slots go back to zeros; a near pair adds nothing.
                    if far != usize::MAX {
                        ch.far_force[far] = V3::zeros();
                        if torques {
                            ch.far_torque[far] = V3::zeros();
                        }
                    }
                }
                Outcome::Force(f, ti, tj) => {
                    sum_f += f;
                    if torques {
                        sum_t += ti;
                    }
                    if far != usize::MAX {
                        ch.far_force[far] = f;
                        if torques {
                            ch.far_torque[far] = tj;
                        }
                    } else {
                        // Grain j > i is in this chunk and not yet summed as an i
                        // (model.md §5.1: Newton's third law, f_j = -f_i).
                        ch.grain_force[j - g0] -= f;
                        if torques {
                            ch.grain_torque[j - g0] += tj;
                        }
                    }
                }
            }
        }
        k += width;
    }
    if n > 0 {
        ch.grain_force[cur - g0] = sum_f;
        ch.grain_torque[cur - g0] = sum_t;
    }
    t
}

/// The normal damping force of contact `k` with overlap `delta` and contact radius `a`:
/// F_d = (c_v a + c) v_n, v_n from the backward difference of δ (model.md §2); stores δ
/// for the next step and, with the ledger, books the damping work.
#[inline(always)]
fn damp_and_book<const L: bool>(
    c: &Ctx,
    delta: f64,
    a: f64,
    k: usize,
    stored: &mut [f64],
    damp_force: &mut [f64],
    t: &mut Tally,
) -> f64 {
    let (fd, vn) = damping::force(c.damp_visco, c.damp_constant, a, delta, stored[k], c.dt);
    stored[k] = delta;
    if L {
        // Trapezoidal work of the damping force over the step, consistent with the
        // velocity-Verlet energy change to O(Δt³) per step.
        t.d_damp += 0.5 * (damp_force[k] + fd) * vn * c.dt;
        damp_force[k] = fd;
    }
    fd
}

/// What one pair adds to the grains' sums in a step.
enum Outcome {
    /// An inactive candidate that stays apart: nothing (its far slots already hold zeros).
    Idle,
    /// A contact broken this step: a far pair's slots are reset to zeros.
    Broken,
    /// A contact: the force on grain i [dyn] and the torques on i and j [dyn cm].
    Force(V3, V3, V3),
}

/// One pair on the scalar path (model.md §2–3): makes, breaks or updates the contact's
/// state and books the ledger.
#[inline(always)]
fn pair_scalar<const R: u8, const S: u8, const T: u8, const D: bool, const L: bool>(
    c: &Ctx,
    ch: &mut PairChunk,
    t: &mut Tally,
    k: usize,
    m_i: &mut Option<Matrix3<f64>>,
) -> Outcome {
    let (touch2, reach2) = c.contact_range2();
    let ptrs = R > 0 || S > 0;
    let [i, j] = ch.ij[k];
    let (i, j) = (i as usize, j as usize);
    let (xi, xj) = (c.pos[i], c.pos[j]);
    let dv = xi - xj;
    let d2 = dv.norm_squared();
    let mut created = false;
    if !ch.active[k] {
        // An inactive candidate adds nothing: a near one is skipped, a far one's
        // slots hold zeros (set on breaking and on entering the list).
        if d2 >= touch2 {
            return Outcome::Idle;
        }
        // Contact made on touching, d < 2r (model.md §2 hysteresis).
        created = true;
        ch.active[k] = true;
        t.made += 1;
        let dist = d2.sqrt();
        let n = dv / dist;
        if ptrs {
            ch.ptr[k] = [-n, n];
        }
        if T > 0 {
            ch.twist[k] = 0.0;
        }
        if D {
            ch.stored[k] = if c.damp_start_zero {
                0.0
            } else {
                2.0 * c.radius - dist
            };
            if L {
                ch.damp_force[k] = 0.0;
            }
        }
    } else if d2 > reach2 {
        // Broken beyond 2r + δ_c: book the potential left in the bond (model.md §3.6).
        ch.active[k] = false;
        t.broken += 1;
        if L {
            let n = dv / d2.sqrt();
            let mut u = c.kappa(&xi, &xj) * c.normal_modifier * jkr::potential(&c.pair, c.pair.a_c);
            if ptrs {
                let [n1, n2] = ch.ptr[k];
                u += spring_energy::<R, S>(c, &n1, &n2, &n);
            }
            if T > 0 {
                u += twisting::potential(c.k_twist, ch.twist[k]);
            }
            t.d_contact += u;
        }
        return Outcome::Broken;
    }
    t.active += 1;
    let dist = d2.sqrt();
    let n = dv * (1.0 / dist);
    let delta = 2.0 * c.radius - dist;
    // JKR normal force (Wada et al. 2007 Eq. 3) with m_n and the glue factor κ.
    let (s_a, _) = jkr::solve(&c.pair, delta);
    let a = c.pair.a0 * s_a * s_a;
    let kappa = c.kappa(&xi, &xj);
    let scale = kappa * c.normal_modifier;
    let mut fn_ = scale * jkr::force_s(&c.pair, s_a);
    if L {
        let u0 = c.normal_modifier * jkr::potential_s(&c.pair, s_a);
        let u = kappa * u0;
        t.u_normal += u;
        if created {
            t.d_contact -= u;
        } else {
            // A moving glue plate (or a grain crossing the glue zone) changes κ at
            // fixed δ: the work of the glue field is U₀ Δκ (the force κF₀ has no
            // −U₀∇κ term, model.md §10.1).
            t.w_glue += (kappa - ch.kappa[k]) * u0;
        }
        ch.kappa[k] = kappa;
    }
    if D {
        fn_ += damp_and_book::<L>(c, delta, a, k, ch.stored, ch.damp_force, t);
    }
    let mut f = fn_ * n;
    let mut ti = V3::zeros();
    let mut tj = V3::zeros();
    if ptrs {
        let [mut n1, mut n2] = ch.ptr[k];
        if !created {
            n1 = pointers::apply(m_i.get_or_insert_with(|| c.rot[i].matrix()), &n1);
            n2 = pointers::apply(&c.rot[j].matrix(), &n2);
        }
        // Inelastic limits, sliding first, then rolling on the corrected pointers
        // (model.md §3.5); each dissipates k ξ_crit × slip, the work of the yield
        // force, which matches the trapezoidal work of the integrator.
        let (mut z, mut dn_n) = (V3::zeros(), 0.0);
        if S > 0 {
            let slip;
            (z, dn_n, slip) =
                sliding::limited_zeta(S == 2, &mut n1, &mut n2, &n, c.radius, c.xi_slide);
            if L {
                t.d_slide += c.k_slide * c.xi_slide * slip;
            }
        }
        if R == 2
            && let Some(slip) =
                rolling::limit_pair(&mut n1, &mut n2, c.pair.reduced_radius, c.xi_roll)
        {
            if L {
                t.d_roll += c.k_roll * c.xi_roll * slip;
            }
            if S > 0 {
                (z, dn_n) = sliding::zeta(&n1, &n2, &n);
            }
        }
        if S > 0 {
            let (fs, tsi, tsj) =
                sliding::force_torque_from(c.k_slide, c.radius, &n1, &n2, &z, dn_n, dist);
            f += fs;
            ti += tsi;
            tj += tsj;
        }
        if R > 0 {
            let tr = rolling::torque(c.k_roll, c.pair.reduced_radius, &n1, &n2);
            ti += tr;
            tj -= tr;
        }
        if L {
            if S > 0 {
                t.u_slide += 0.5 * c.k_slide * c.radius * c.radius * z.norm_squared();
            }
            if R > 0 {
                t.u_roll += rolling::potential(c.k_roll, c.pair.reduced_radius, &n1, &n2);
            }
        }
        ch.ptr[k] = [n1, n2];
    }
    if T > 0 {
        let mut phi = ch.twist[k];
        if !created {
            phi = twisting::advance_by(phi, &c.rot[i].theta, &c.rot[j].theta, &n);
        }
        if T == 2 {
            if L {
                t.d_twist += twisting::dissipation(c.k_twist, phi, c.phi_twist);
            }
            phi = twisting::limit(phi, c.phi_twist);
        }
        ch.twist[k] = phi;
        let tt = twisting::torque(c.k_twist, phi, &n);
        ti += tt;
        tj -= tt;
        if L {
            t.u_twist += twisting::potential(c.k_twist, phi);
        }
    }
    Outcome::Force(f, ti, tj)
}

/// Four consecutive pairs evaluated at once, for the lanes that are a plain update of an
/// existing contact (no ledger). The state is not written here.
struct Batch {
    /// Contacts that stay made with every limit inside its threshold: their outputs
    /// below are final.
    regular: M4,
    /// Inactive candidates that stay apart.
    idle: M4,
    /// Force on grain i [dyn], torques on i and j [dyn cm].
    f: V4,
    ti: V4,
    tj: V4,
    /// The updated pointers, twist angle [rad] and stored overlap [cm].
    n1: V4,
    n2: V4,
    phi: F4,
    delta: F4,
}

/// The step rotations of four grains ([`pointers::step_rotation_from`], lane by lane),
/// as rows of the matrix.
#[inline(always)]
fn step_rotation4(theta: &V4, u: &V4) -> [V4; 3] {
    let h = u.scale(F4::splat(0.5));
    let d = 1.0 - h.dot(u);
    let (hxy, hxz, hyz) = (h.x * u.y, h.x * u.z, h.y * u.z);
    [
        V4 {
            x: d + h.x * u.x,
            y: hxy - theta.z,
            z: hxz + theta.y,
        },
        V4 {
            x: hxy + theta.z,
            y: d + h.y * u.y,
            z: hyz - theta.x,
        },
        V4 {
            x: hxz - theta.y,
            y: hyz + theta.x,
            z: d + h.z * u.z,
        },
    ]
}

/// [`pointers::apply`] in four lanes: M n (each row's sum in nalgebra's order), renormalised.
#[inline(always)]
fn apply4(m: &[V4; 3], n: &V4) -> V4 {
    let v = V4 {
        x: m[0].dot(n),
        y: m[1].dot(n),
        z: m[2].dot(n),
    };
    v.scale(1.0 / v.norm_squared().sqrt())
}

/// The lane path of [`pair_scalar`] for pairs `k0 .. k0 + 4` of the chunk: the same
/// operations in the same order for the lanes it marks regular.
#[inline(always)]
fn pair_batch<const R: u8, const S: u8, const T: u8, const D: bool>(
    c: &Ctx,
    ch: &PairChunk,
    k0: usize,
) -> Batch {
    let (touch2, reach2) = c.contact_range2();
    let ptrs = R > 0 || S > 0;
    let ij: [[u32; 2]; 4] = std::array::from_fn(|l| ch.ij[k0 + l]);
    let (gi, gj) = (ij.map(|p| p[0] as usize), ij.map(|p| p[1] as usize));
    let dv = V4::gather(|l| c.pos[gi[l]]) - V4::gather(|l| c.pos[gj[l]]);
    let d2 = dv.norm_squared();
    let active = M4::from_bools(std::array::from_fn(|l| ch.active[k0 + l]));
    let idle = !active & d2.ge(F4::splat(touch2));
    let mut regular = active & !d2.gt(F4::splat(reach2));
    let dist = d2.sqrt();
    let n = dv.scale(1.0 / dist);
    let delta = 2.0 * c.radius - dist;
    // JKR normal force (Wada et al. 2007 Eq. 3) with m_n and the glue factor κ.
    let (s_a, jkr_scalar, _) = jkr::solve_lanes(&c.pair, delta);
    regular = regular & !jkr_scalar;
    let a = c.pair.a0 * s_a * s_a;
    let kappa = if c.glue.is_some() {
        F4(std::array::from_fn(|l| {
            c.kappa(&c.pos[gi[l]], &c.pos[gj[l]])
        }))
    } else {
        F4::splat(1.0)
    };
    let scale = kappa * c.normal_modifier;
    let mut fn_ = scale * jkr::force_s(&c.pair, s_a);
    if D {
        // F += c a v_n, v_n from the backward difference of δ (model.md §2).
        let stored = F4(std::array::from_fn(|l| ch.stored[k0 + l]));
        let (fd, _) = damping::force(c.damp_visco, c.damp_constant, a, delta, stored, c.dt);
        fn_ = fn_ + fd;
    }
    let mut f = n.scale(fn_);
    let mut ti = V4::ZERO;
    let mut tj = V4::ZERO;
    let (mut n1, mut n2) = (V4::ZERO, V4::ZERO);
    if ptrs {
        let rot_i = |l: usize| c.rot[gi[l]];
        let rot_j = |l: usize| c.rot[gj[l]];
        let m_i = step_rotation4(
            &V4::gather(|l| rot_i(l).theta),
            &V4::gather(|l| rot_i(l).spin),
        );
        let m_j = step_rotation4(
            &V4::gather(|l| rot_j(l).theta),
            &V4::gather(|l| rot_j(l).spin),
        );
        n1 = apply4(&m_i, &V4::gather(|l| ch.ptr[k0 + l][0]));
        n2 = apply4(&m_j, &V4::gather(|l| ch.ptr[k0 + l][1]));
        // A lane past an inelastic threshold goes to the scalar path (sliding::limit,
        // rolling::limit_pair); the test of each is the scalar one.
        let mut z = V4::ZERO;
        let mut dn_n = F4::ZERO;
        if S > 0 {
            (z, dn_n) = sliding::zeta(&n1, &n2, &n);
            if S == 2 {
                let r2 = c.radius * c.radius;
                regular = regular & !(r2 * z.norm_squared()).gt(F4::splat(c.xi_slide * c.xi_slide));
            }
        }
        if R == 2 {
            let rr = c.pair.reduced_radius;
            let roll2 = rr * rr * (n1 + n2).norm_squared();
            regular = regular & roll2.le(F4::splat(c.xi_roll * c.xi_roll));
        }
        if S > 0 {
            let (fs, tsi, tsj) =
                sliding::force_torque_from(c.k_slide, c.radius, &n1, &n2, &z, dn_n, dist);
            f = f + fs;
            ti = ti + tsi;
            tj = tj + tsj;
        }
        if R > 0 {
            let tr = rolling::torque(c.k_roll, c.pair.reduced_radius, &n1, &n2);
            ti = ti + tr;
            tj = tj - tr;
        }
    }
    let mut phi = F4::ZERO;
    if T > 0 {
        let twist = F4(std::array::from_fn(|l| ch.twist[k0 + l]));
        let theta_i = V4::gather(|l| c.rot[gi[l]].theta);
        let theta_j = V4::gather(|l| c.rot[gj[l]].theta);
        phi = twisting::advance_by(twist, &theta_i, &theta_j, &n);
        if T == 2 {
            phi = F4(phi.0.map(|p| twisting::limit(p, c.phi_twist)));
        }
        let tt = twisting::torque(c.k_twist, phi, &n);
        ti = ti + tt;
        tj = tj - tt;
    }
    Batch {
        regular,
        idle,
        f,
        ti,
        tj,
        n1,
        n2,
        phi,
        delta,
    }
}

/// The wall contacts (model.md §4.2), all in one chunk.
pub struct WallChunk<'a> {
    /// (grain, wall) pairs.
    pub pw: &'a [[u32; 2]],
    pub active: &'a mut [bool],
    /// Grain pointer n1 (rolling or sliding on).
    pub ptr: &'a mut [V3],
    /// Sliding anchor relative to the wall position (sliding on).
    pub anchor: &'a mut [V3],
    pub twist: &'a mut [f64],
    pub stored: &'a mut [f64],
    pub damp_force: &'a mut [f64],
    /// Force scale of the previous step (ledger only).
    pub scale: &'a mut [f64],
    /// Force on the grain, damping included.
    pub force: &'a mut [V3],
    pub torque: &'a mut [V3],
    /// Force on the wall, damping excluded (model.md §4.3).
    pub record: &'a mut [V3],
}

/// What the wall kernel needs of each wall.
#[derive(Clone, Copy)]
pub struct WallView {
    pub position: V3,
    pub normal: V3,
    pub compression: f64,
    pub rolling: f64,
    pub sliding: f64,
    pub twisting: f64,
}

/// Evaluates the wall contacts; a grain found behind a wall is returned as an error
/// (grain, wall) instead of being pulled through (model.md §8.3).
pub fn wall_chunk<const R: u8, const S: u8, const T: u8, const D: bool, const L: bool>(
    c: &Ctx,
    walls: &[WallView],
    ch: WallChunk,
) -> Result<Tally, (u32, u32)> {
    let mut t = Tally::default();
    let w_jkr = &c.wall;
    let ptrs = R > 0 || S > 0;
    let torques = ptrs || T > 0;
    for k in 0..ch.pw.len() {
        let [p, w] = ch.pw[k];
        let wall = &walls[w as usize];
        let g = &c.rot[p as usize];
        let x = c.pos[p as usize];
        let nw = wall.normal;
        let dist = (x - wall.position).dot(&nw);
        let delta = c.radius - dist;
        let mut created = false;
        if !ch.active[k] {
            if delta <= 0.0 {
                ch.force[k] = V3::zeros();
                ch.record[k] = V3::zeros();
                if torques {
                    ch.torque[k] = V3::zeros();
                }
                continue;
            }
            created = true;
            ch.active[k] = true;
            t.wall_made += 1;
            if ptrs {
                ch.ptr[k] = -nw;
            }
            if S > 0 {
                ch.anchor[k] = x - dist * nw - wall.position;
            }
            if T > 0 {
                ch.twist[k] = 0.0;
            }
            if D {
                ch.stored[k] = if c.damp_start_zero { 0.0 } else { delta };
                if L {
                    ch.damp_force[k] = 0.0;
                }
            }
        } else if delta < -w_jkr.delta_c {
            ch.active[k] = false;
            t.wall_broken += 1;
            if L {
                let mut u = wall.compression * c.normal_modifier * jkr::potential(w_jkr, w_jkr.a_c);
                if R > 0 {
                    u +=
                        rolling::potential(wall.rolling * c.k_roll_wall, c.radius, &ch.ptr[k], &nw);
                }
                if S > 0 {
                    let s = x - (ch.anchor[k] + wall.position) + c.radius * ch.ptr[k];
                    let xi = s - s.dot(&nw) * nw;
                    u += 0.5 * wall.sliding * c.k_slide_wall * xi.norm_squared();
                }
                if T > 0 {
                    u += twisting::potential(wall.twisting * c.k_twist_wall, ch.twist[k]);
                }
                t.d_wall += u;
            }
            ch.force[k] = V3::zeros();
            ch.record[k] = V3::zeros();
            if torques {
                ch.torque[k] = V3::zeros();
            }
            continue;
        }
        if dist <= 0.0 {
            return Err((p, w));
        }
        t.wall_active += 1;
        // JKR with the wall's reduced radius R_w = r (paper §4.1).
        let (s_a, _) = jkr::solve(w_jkr, delta);
        let a = w_jkr.a0 * s_a * s_a;
        let scale = wall.compression * c.normal_modifier;
        let mut fn_ = scale * jkr::force_s(w_jkr, s_a);
        if L {
            let u0 = jkr::potential_s(w_jkr, s_a);
            let u = scale * u0;
            t.u_wall += u;
            if created {
                t.d_wall -= u;
            } else {
                // Glue switched on or off at a plate, or its modifiers changed: U₀ Δscale.
                t.w_glue += (scale - ch.scale[k]) * u0;
            }
            ch.scale[k] = scale;
        }
        let mut record = -fn_ * nw;
        if D {
            fn_ += damp_and_book::<L>(c, delta, a, k, ch.stored, ch.damp_force, &mut t);
        }
        let mut f = fn_ * nw;
        let mut tq = V3::zeros();
        if ptrs {
            let mut n1 = ch.ptr[k];
            if !created {
                n1 = pointers::apply(&g.matrix(), &n1);
            }
            let k_r = wall.rolling * c.k_roll_wall;
            let k_s = wall.sliding * c.k_slide_wall;
            let slide_xi = |n1: &V3, anchor: &V3| {
                let s = x - (anchor + wall.position) + c.radius * n1;
                s - s.dot(&nw) * nw
            };
            if R == 2
                && let Some((dn1, slip)) = rolling::limit_wall(&mut n1, &nw, c.radius, c.xi_roll)
            {
                if S > 0 {
                    // Shift the anchor so that the sliding displacement is unchanged.
                    ch.anchor[k] += c.radius * (dn1 - dn1.dot(&nw) * nw);
                }
                if L {
                    t.d_roll += k_r * c.xi_roll * slip;
                }
            }
            if R > 0 {
                tq += rolling::torque(k_r, c.radius, &n1, &nw);
                if L {
                    t.u_roll += rolling::potential(k_r, c.radius, &n1, &nw);
                }
            }
            if S > 0 {
                let mut xi = slide_xi(&n1, &ch.anchor[k]);
                if S == 2 {
                    let m = xi.norm();
                    let crit = c.xi_slide_wall;
                    if m > crit {
                        // The anchor follows the grain: |ξ| back to the threshold.
                        ch.anchor[k] += (1.0 - crit / m) * xi;
                        if L {
                            t.d_slide += k_s * crit * (m - crit);
                        }
                        xi = slide_xi(&n1, &ch.anchor[k]);
                    }
                }
                let fs = -k_s * xi;
                f += fs;
                record -= fs;
                tq += -k_s * c.radius * n1.cross(&xi);
                if L {
                    t.u_slide += 0.5 * k_s * xi.norm_squared();
                }
            }
            ch.ptr[k] = n1;
        }
        if T > 0 {
            let k_t = wall.twisting * c.k_twist_wall;
            let mut phi = ch.twist[k];
            if !created {
                // The wall does not rotate: φ += θ·n_w (twisting::advance_by with θ_w = 0).
                phi = twisting::advance_by(phi, &g.theta, &V3::zeros(), &nw);
            }
            if T == 2 {
                if L {
                    t.d_twist += twisting::dissipation(k_t, phi, c.phi_twist);
                }
                phi = twisting::limit(phi, c.phi_twist);
            }
            ch.twist[k] = phi;
            tq += twisting::torque(k_t, phi, &nw);
            if L {
                t.u_twist += twisting::potential(k_t, phi);
            }
        }
        ch.force[k] = f;
        ch.record[k] = record;
        if torques {
            ch.torque[k] = tq;
        }
    }
    Ok(t)
}
