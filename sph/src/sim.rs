//! Particle state, walls, effects and the simulation object with its time integrator.
//!
//! Integrator: explicit midpoint (RK2) with the Sirono history committed once per full step
//! (continuum.md §1.10); the von Mises return follows every stress update.

use crate::constitutive::{ReturnForm, radial_return};
use crate::kernel::{CubicSpline, Kernel, KernelKind, WendlandC2};
use crate::material::{Branch, History, Material};
use crate::neighbors::{NeighborList, Periodic};
use crate::rhs::{Deriv, Frame, MAX_WALLS, RhsParams, rhs};
use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rayon::prelude::*;

/// Particle arrays. Particles `0..n_free` are integrated; `n_free..` are *fixed* boundary
/// particles (clamps, driven plates): they enter every pair sum of their free neighbours with
/// their frozen ρ, p, S (continuity, momentum, ∇v, AV), but are not integrated — they move
/// rigidly with their prescribed velocity `v` and get no derivatives of their own. Push the
/// free particles first, then the fixed ones, and set `n_free` (`Sim::new` checks n_free ≤ len).
/// Serde: the checkpoint payload (`crate::checkpoint`).
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct Particles {
    /// Positions (m).
    pub x: Vec<Vector3<f64>>,
    /// Velocities (m/s).
    pub v: Vec<Vector3<f64>>,
    /// Masses (kg; kg/m in 2D).
    pub m: Vec<f64>,
    /// Densities (kg/m³).
    pub rho: Vec<f64>,
    /// Smoothing lengths (m).
    pub h: Vec<f64>,
    /// Deviatoric stress (Pa).
    pub s: Vec<Matrix3<f64>>,
    /// Mechanical work per mass (J/kg).
    pub u: Vec<f64>,
    /// AV heat per mass (J/kg).
    pub u_av: Vec<f64>,
    /// Deviatoric plastic work per mass (J/kg).
    pub w_dev: Vec<f64>,
    /// Compaction work on the Σ branch per mass (J/kg).
    pub w_comp: Vec<f64>,
    /// Accumulated equivalent plastic strain.
    pub eps_p: Vec<f64>,
    /// Committed Sirono history.
    #[serde(with = "crate::checkpoint::history_serde")]
    pub hist: Vec<History>,
    /// Pressure after the last step (Pa).
    pub p: Vec<f64>,
    /// Yield stress after the last step (Pa).
    pub yield_y: Vec<f64>,
    /// Number of integrated particles.
    pub n_free: usize,
}

impl Particles {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.x.len()
    }
    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
    /// Add a particle at rest state `rho` with history `hist`.
    pub fn push(
        &mut self,
        x: Vector3<f64>,
        v: Vector3<f64>,
        m: f64,
        rho: f64,
        h: f64,
        hist: History,
    ) {
        self.x.push(x);
        self.v.push(v);
        self.m.push(m);
        self.rho.push(rho);
        self.h.push(h);
        self.s.push(Matrix3::zeros());
        self.u.push(0.0);
        self.u_av.push(0.0);
        self.w_dev.push(0.0);
        self.w_comp.push(0.0);
        self.eps_p.push(0.0);
        self.hist.push(hist);
        self.p.push(0.0);
        self.yield_y.push(f64::INFINITY);
    }
}

/// How a wall acts on the material.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum WallKind {
    /// Free-slip mirror ghosts (Libersky et al. 1993): carries tension, so material may adhere.
    #[default]
    Mirror,
    /// No-slip ghosts: the ghost velocity is 2 v_wall − v (every component), so a linear
    /// velocity field continues through the wall, and the ghost copies σ unchanged (no flip of
    /// the normal–tangential components): the wall transmits shear traction. Used for the
    /// driven plates of simple shear (continuum.md §5 T10; Libersky et al. 1993 no-slip variant).
    NoSlip,
}

/// A rigid plane wall normal to a coordinate axis.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Wall {
    /// Normal axis (0, 1, 2).
    pub axis: usize,
    /// Plane position along the axis (m).
    pub pos: f64,
    /// +1: material lies at coordinates above `pos`; −1: below.
    pub side: f64,
    /// Velocity along the axis (m/s).
    pub vel: f64,
    /// Tangential velocity of a no-slip wall (m/s; the component along `axis` is ignored,
    /// `vel` is the normal velocity). Has no effect on a free-slip mirror wall.
    pub tvel: Vector3<f64>,
    /// A point of a no-slip wall that moves with `tvel` (m; tangential components used):
    /// the centre of the point reflection that places the ghosts.
    pub origin: Vector3<f64>,
    /// Wall kind.
    pub kind: WallKind,
}

impl Wall {
    /// A free-slip mirror wall normal to `axis` at `pos` moving with `vel` along the axis.
    pub fn mirror(axis: usize, pos: f64, side: f64, vel: f64) -> Self {
        Self {
            axis,
            pos,
            side,
            vel,
            tvel: Vector3::zeros(),
            origin: Vector3::zeros(),
            kind: WallKind::Mirror,
        }
    }
    /// A no-slip wall normal to `axis` at `pos`, fixed along the axis, sliding with `tvel`.
    pub fn no_slip(axis: usize, pos: f64, side: f64, tvel: Vector3<f64>) -> Self {
        let mut t = tvel;
        t[axis] = 0.0;
        Self {
            axis,
            pos,
            side,
            vel: 0.0,
            tvel: t,
            origin: Vector3::zeros(),
            kind: WallKind::NoSlip,
        }
    }
    /// Full wall velocity vector (m/s).
    pub fn velocity(&self) -> Vector3<f64> {
        let mut v = self.tvel;
        v[self.axis] = self.vel;
        v
    }
}

/// Effects switched on by the scene (each selects a monomorphised RHS).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Effects {
    /// Kernel correction matrix for ∇v.
    pub correction: bool,
    /// Artificial stress ε (0 = off).
    pub artificial_stress: f64,
    /// Artificial-stress exponent n.
    pub as_n: i32,
    /// Artificial-stress Δp (m).
    pub as_dp: f64,
    /// XSPH ε (0 = off).
    pub xsph: f64,
    /// Variable smoothing length.
    pub variable_h: bool,
    /// Fixed particles carry the Shepard average of the stress of their free neighbours
    /// (false: their frozen initial stress). See [`Particles`] and docs/sph.md (clamps).
    pub fixed_stress_extrapolation: bool,
}

/// Numerical parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Numerics {
    /// Kernel.
    pub kernel: KernelKind,
    /// AV α.
    pub av_alpha: f64,
    /// AV β.
    pub av_beta: f64,
    /// Courant factor C for h = half-support.
    pub cfl: f64,
    /// Force criterion factor: dt ≤ f √(h/|a|).
    pub force_factor: f64,
    /// Largest dt (s).
    pub dt_max: f64,
    /// Fixed dt (s), overrides CFL when set.
    pub dt_fixed: Option<f64>,
    /// Smallest allowed dt (s): the run aborts below it.
    pub dt_min: f64,
    /// Von Mises return form.
    pub return_form: ReturnForm,
    /// Neighbour search radius factor over the support 2h.
    pub skin: f64,
}

impl Default for Numerics {
    fn default() -> Self {
        Self {
            kernel: KernelKind::CubicSpline,
            av_alpha: 1.0,
            av_beta: 2.0,
            cfl: 0.3,
            force_factor: 0.2,
            dt_max: f64::INFINITY,
            dt_fixed: None,
            dt_min: 1e-14,
            return_form: ReturnForm::Sqrt,
            skin: 1.1,
        }
    }
}

/// What one step did.
#[derive(Debug, Clone, Copy)]
pub struct StepInfo {
    /// Time step taken (s).
    pub dt: f64,
    /// Force of the material on each wall along its axis (N; N/m in 2D).
    pub wall_force: [f64; MAX_WALLS],
    /// Full force vector of the material on each wall (N; N/m in 2D).
    pub wall_force_vec: [Vector3<f64>; MAX_WALLS],
}

type StepFn<const D: usize> = fn(&mut Sim<D>) -> Result<StepInfo, crate::error::SphError>;
type EvalFn<const D: usize> = fn(&mut Sim<D>);

/// A simulation in D = 2 (plane strain) or 3 dimensions.
pub struct Sim<const D: usize> {
    /// Particles.
    pub p: Particles,
    /// Walls.
    pub walls: Vec<Wall>,
    /// Material.
    pub material: Material,
    /// Periodic axes.
    pub per: Periodic,
    /// Numerics.
    pub num: Numerics,
    /// Effects.
    pub fx: Effects,
    /// Time (s).
    pub t: f64,
    /// Steps taken.
    pub steps: u64,
    /// Work done by the walls on the material (J; J/m in 2D).
    pub wall_work: f64,
    /// Derivatives of the last stage (diagnostics).
    pub last: Vec<Deriv>,
    nl: NeighborList,
    frame: Frame,
    ghosts: Vec<(u32, u8)>,
    d1: Vec<Deriv>,
    d2: Vec<Deriv>,
    stepper: StepFn<D>,
    evaluator: EvalFn<D>,
}

/// The step and evaluation functions with the kernel correction (`corr`), artificial stress
/// (`art`) and XSPH (`xs`) compiled in or out of the right-hand side.
fn select<const D: usize>(
    k: KernelKind,
    corr: bool,
    art: bool,
    xs: bool,
) -> (StepFn<D>, EvalFn<D>) {
    macro_rules! pick {
        ($k:ty) => {
            match (corr, art, xs) {
                (false, false, false) => (
                    step_impl::<D, $k, false, false, false>,
                    eval_impl::<D, $k, false, false, false>,
                ),
                (true, false, false) => (
                    step_impl::<D, $k, true, false, false>,
                    eval_impl::<D, $k, true, false, false>,
                ),
                (false, true, false) => (
                    step_impl::<D, $k, false, true, false>,
                    eval_impl::<D, $k, false, true, false>,
                ),
                (true, true, false) => (
                    step_impl::<D, $k, true, true, false>,
                    eval_impl::<D, $k, true, true, false>,
                ),
                (false, false, true) => (
                    step_impl::<D, $k, false, false, true>,
                    eval_impl::<D, $k, false, false, true>,
                ),
                (true, false, true) => (
                    step_impl::<D, $k, true, false, true>,
                    eval_impl::<D, $k, true, false, true>,
                ),
                (false, true, true) => (
                    step_impl::<D, $k, false, true, true>,
                    eval_impl::<D, $k, false, true, true>,
                ),
                (true, true, true) => (
                    step_impl::<D, $k, true, true, true>,
                    eval_impl::<D, $k, true, true, true>,
                ),
            }
        };
    }
    match k {
        KernelKind::CubicSpline => pick!(CubicSpline),
        KernelKind::WendlandC2 => pick!(WendlandC2),
    }
}

/// Mirror a symmetric tensor across the plane normal to `axis` (flip normal–tangential parts).
#[inline]
fn mirror_tensor(t: &Matrix3<f64>, axis: usize) -> Matrix3<f64> {
    let mut m = *t;
    for j in 0..3 {
        if j != axis {
            m[(axis, j)] = -m[(axis, j)];
            m[(j, axis)] = -m[(j, axis)];
        }
    }
    m
}

/// Artificial stress R = Q diag(−ε σ_i/ρ² for σ_i > 0) Qᵀ (Gray, Monaghan & Swift 2001 Eq. 4.5).
fn artificial_stress_tensor<const D: usize>(
    sigma: &Matrix3<f64>,
    rho: f64,
    eps: f64,
) -> Matrix3<f64> {
    let mut s = *sigma;
    for k in D..3 {
        for j in 0..3 {
            s[(k, j)] = 0.0;
            s[(j, k)] = 0.0;
        }
    }
    let e = SymmetricEigen::new(s);
    let mut r = Matrix3::zeros();
    for i in 0..3 {
        let l = e.eigenvalues[i];
        if l > 0.0 {
            let q = e.eigenvectors.column(i);
            r += (-eps * l / (rho * rho)) * (q * q.transpose());
        }
    }
    r
}

impl<const D: usize> Sim<D> {
    /// A simulation over `p` (history must be set by the caller).
    pub fn new(
        p: Particles,
        walls: Vec<Wall>,
        material: Material,
        per: Periodic,
        num: Numerics,
        fx: Effects,
    ) -> Self {
        assert!(D == 2 || D == 3, "D must be 2 or 3");
        assert!(walls.len() <= MAX_WALLS);
        assert!(p.n_free <= p.len(), "n_free exceeds the particle count");
        // An effect of strength 0 is compiled out (see `compile_in`).
        let (stepper, evaluator) = select::<D>(
            num.kernel,
            fx.correction,
            fx.artificial_stress > 0.0,
            fx.xsph > 0.0,
        );
        let mut sim = Self {
            p,
            walls,
            material,
            per,
            num,
            fx,
            t: 0.0,
            steps: 0,
            wall_work: 0.0,
            last: Vec::new(),
            nl: NeighborList::default(),
            frame: Frame::default(),
            ghosts: Vec::new(),
            d1: Vec::new(),
            d2: Vec::new(),
            stepper,
            evaluator,
        };
        sim.refresh_outputs();
        sim
    }

    /// Compile artificial stress (`artificial_stress`) and XSPH (`xsph`) into the
    /// right-hand side even where their strength ε is 0; `false` leaves the choice to the
    /// strength as [`Sim::new`] makes it (ε = 0 compiles the term out). At ε = 0 the term
    /// adds nothing: the off-versus-zero tests (`sph/tests/hard_cases.rs`) check that a run
    /// with the term compiled in at ε = 0 has the same bits as one with it compiled out.
    pub fn compile_in(&mut self, artificial_stress: bool, xsph: bool) {
        (self.stepper, self.evaluator) = select::<D>(
            self.num.kernel,
            self.fx.correction,
            artificial_stress || self.fx.artificial_stress > 0.0,
            xsph || self.fx.xsph > 0.0,
        );
    }

    /// Advance one step.
    pub fn step(&mut self) -> Result<StepInfo, crate::error::SphError> {
        (self.stepper)(self)
    }

    /// Evaluate the derivatives at the current state without stepping (into `self.last`).
    pub fn evaluate(&mut self) -> &[Deriv] {
        (self.evaluator)(self);
        &self.last
    }

    /// The pair-loop input (particles followed by wall ghosts) of the last evaluation or
    /// step stage (benchmarks and diagnostics; rebuilt by every `step`/`evaluate`).
    pub fn frame(&self) -> &Frame {
        &self.frame
    }

    /// The neighbour candidate lists of the last `step`/`evaluate` (indices into `frame()`).
    pub fn neighbors(&self) -> &NeighborList {
        &self.nl
    }

    /// The scalar parameters the right-hand side is evaluated with at the step start.
    pub fn rhs_params(&self) -> RhsParams {
        RhsParams {
            av_alpha: self.num.av_alpha,
            av_beta: self.num.av_beta,
            as_n: self.fx.as_n,
            as_dp: self.fx.as_dp,
            variable_h: self.fx.variable_h,
            corr_clamp: 5.0,
            per: self.per,
            deforming: self.per.deforming(),
        }
    }

    /// Recompute p and Y of all particles from the committed state.
    pub fn refresh_outputs(&mut self) {
        let mat = &self.material;
        let p = &mut self.p;
        let res: Vec<(f64, f64)> = (0..p.len())
            .into_par_iter()
            .map(|i| {
                let r = mat.eval(p.rho[i], &p.hist[i]);
                (r.p, r.yield_y)
            })
            .collect();
        for (i, (pp, y)) in res.into_iter().enumerate() {
            p.p[i] = pp;
            p.yield_y[i] = y;
        }
    }

    fn build_ghosts(&mut self) {
        self.ghosts.clear();
        let rc = 2.0
            * self.num.skin
            * self.p.h[..self.p.n_free]
                .iter()
                .cloned()
                .fold(0.0, f64::max);
        for (w, wall) in self.walls.iter().enumerate() {
            for i in 0..self.p.n_free {
                let d = (self.p.x[i][wall.axis] - wall.pos) * wall.side;
                if d < rc && d > -rc {
                    self.ghosts.push((i as u32, w as u8));
                }
            }
        }
    }

    /// Fill the frame from the current stage state; walls advanced by `tau` (s) from their
    /// committed position.
    fn fill_frame<const AS: bool>(&mut self, tau: f64) {
        let n = self.p.len();
        let ng = self.ghosts.len();
        let f = &mut self.frame;
        f.n_real = n;
        let tot = n + ng;
        f.pos.resize(tot, Vector3::zeros());
        f.vel.resize(tot, Vector3::zeros());
        f.rho.resize(tot, 0.0);
        f.m.resize(tot, 0.0);
        f.h.resize(tot, 0.0);
        f.sr.resize(tot, Matrix3::zeros());
        f.c.resize(tot, 0.0);
        f.s.resize(n, Matrix3::zeros());
        f.mu.resize(n, 0.0);
        if AS {
            f.rst.resize(tot, Matrix3::zeros());
        }
        let mat = &self.material;
        let p = &self.p;
        let eps = self.fx.artificial_stress;
        f.pos[..n].copy_from_slice(&p.x);
        f.vel[..n].copy_from_slice(&p.v);
        f.rho[..n].copy_from_slice(&p.rho);
        f.m[..n].copy_from_slice(&p.m);
        f.h[..n].copy_from_slice(&p.h);
        f.s.copy_from_slice(&p.s);
        {
            let sr = &mut f.sr[..n];
            let c = &mut f.c[..n];
            let mu = &mut f.mu[..n];
            let rst: &mut [Matrix3<f64>] = if AS { &mut f.rst[..n] } else { &mut [] };
            let compute = |i: usize| {
                let r = mat.eval(p.rho[i], &p.hist[i]);
                let mut sig = p.s[i];
                for k in 0..3 {
                    sig[(k, k)] -= r.p;
                }
                let rs = if AS {
                    artificial_stress_tensor::<D>(&sig, p.rho[i], eps)
                } else {
                    Matrix3::zeros()
                };
                (sig / (p.rho[i] * p.rho[i]), r.c, r.mu, rs)
            };
            if AS {
                sr.par_iter_mut()
                    .zip(c.par_iter_mut())
                    .zip(mu.par_iter_mut())
                    .zip(rst.par_iter_mut())
                    .enumerate()
                    .for_each(|(i, (((sr, c), mu), rs))| {
                        let v = compute(i);
                        (*sr, *c, *mu, *rs) = v;
                    });
            } else {
                sr.par_iter_mut()
                    .zip(c.par_iter_mut())
                    .zip(mu.par_iter_mut())
                    .enumerate()
                    .for_each(|(i, ((sr, c), mu))| {
                        let v = compute(i);
                        (*sr, *c, *mu) = (v.0, v.1, v.2);
                    });
            }
        }
        f.ghost_wall.clear();
        for (g, &(o, w)) in self.ghosts.iter().enumerate() {
            let (o, wi) = (o as usize, w as usize);
            let wall = &self.walls[wi];
            let k = wall.axis;
            let j = n + g;
            let mut x = p.x[o];
            let wall_pos = wall.pos + tau * wall.vel;
            x[k] = 2.0 * wall_pos - x[k];
            if wall.kind == WallKind::NoSlip {
                // Point reflection through the wall origin, which moves with the wall: the
                // ghost then moves with 2 v_wall − v exactly as its velocity says, and a
                // sheared lattice continues with the same shear through the wall.
                for t in 0..3 {
                    if t != k && (t < D) {
                        x[t] = 2.0 * (wall.origin[t] + tau * wall.tvel[t]) - x[t];
                    }
                }
                self.per.wrap(&mut x);
            }
            f.pos[j] = x;
            f.rho[j] = p.rho[o];
            f.m[j] = p.m[o];
            f.h[j] = p.h[o];
            f.c[j] = f.c[o];
            match wall.kind {
                WallKind::Mirror => {
                    // Free slip: reflect the normal velocity about the wall's, flip the
                    // normal–tangential stress components (zero shear traction).
                    let mut v = p.v[o];
                    v[k] = 2.0 * wall.vel - v[k];
                    f.vel[j] = v;
                    f.sr[j] = mirror_tensor(&f.sr[o], k);
                    if AS {
                        f.rst[j] = mirror_tensor(&f.rst[o], k);
                    }
                }
                WallKind::NoSlip => {
                    // No slip: v_g = 2 v_wall − v, σ copied (shear traction transmitted).
                    f.vel[j] = 2.0 * wall.velocity() - p.v[o];
                    f.sr[j] = f.sr[o];
                    if AS {
                        f.rst[j] = f.rst[o];
                    }
                }
            }
            f.ghost_wall.push(w);
        }
    }
}

/// Stress of the fixed particles from their free neighbours, σ_b = Σ_a σ_a W_ab / Σ_a W_ab
/// (Shepard interpolation; the wall-pressure extrapolation of Adami, Hu & Adams 2012, JCP
/// 231, 7057, Eq. 27 without body force, applied to the full Cauchy stress). A clamp then
/// continues the stress field of the body it holds instead of presenting a stress jump to
/// zero, which the symmetric momentum equation reads as a half-free surface. Fixed particles
/// without free neighbours keep their frozen stress.
fn extrapolate_fixed_stress<const D: usize, K: Kernel, const AS: bool>(sim: &mut Sim<D>) {
    let (nf, n) = (sim.p.n_free, sim.p.len());
    if n == nf {
        return;
    }
    let f = &sim.frame;
    let nl = &sim.nl;
    let per = sim.per;
    let eps = sim.fx.artificial_stress;
    let new: Vec<Option<(Matrix3<f64>, Matrix3<f64>)>> = (nf..n)
        .into_par_iter()
        .map(|b| {
            let (xb, hb) = (f.pos[b], f.h[b]);
            let mut sw = 0.0;
            let mut sig = Matrix3::zeros();
            for &aj in nl.of(b) {
                let a = aj as usize;
                if a >= nf {
                    continue; // other fixed particles and ghosts do not count
                }
                let r = per.min_image(xb - f.pos[a]).norm();
                let w = K::w::<D>(r, 0.5 * (hb + f.h[a]));
                if w > 0.0 {
                    sw += w;
                    sig += (w * f.rho[a] * f.rho[a]) * f.sr[a];
                }
            }
            (sw > 0.0).then(|| {
                let sig = sig / sw;
                let rs = if AS {
                    artificial_stress_tensor::<D>(&sig, f.rho[b], eps)
                } else {
                    Matrix3::zeros()
                };
                (sig / (f.rho[b] * f.rho[b]), rs)
            })
        })
        .collect();
    let f = &mut sim.frame;
    for (k, v) in new.into_iter().enumerate() {
        if let Some((sr, rs)) = v {
            f.sr[nf + k] = sr;
            if AS {
                f.rst[nf + k] = rs;
            }
        }
    }
}

/// The watchdog over the free particles, one pass. A finite density outside the physical
/// range 0 < ρ ≤ ρ_max ([`Material::rho_max`]: 0 < φ ≤ 1 with φ = ρ/ρ_s for the porous
/// material, which is never denser than its solid matrix) stops the run with
/// [`SphError::Density`](crate::error::SphError::Density) at once; otherwise the first
/// particle with a non-finite density or for which `finite` fails stops it with
/// [`SphError::NonFinite`](crate::error::SphError::NonFinite). The density is the more
/// specific cause, so the scan goes on past a non-finite particle (whose neighbours a bad
/// density turns non-finite) to look for one; that costs nothing on a healthy step.
fn watchdog<const D: usize>(
    sim: &Sim<D>,
    finite: impl Fn(usize) -> bool,
) -> Result<(), crate::error::SphError> {
    let rho_max = sim.material.rho_max();
    let mut non_finite = None;
    for a in 0..sim.p.n_free {
        let rho = sim.p.rho[a];
        // NaN and ±∞ are non-finite states, reported below.
        if rho.is_finite() && !(rho > 0.0 && rho <= rho_max) {
            return Err(density_error(sim, a, sim.t));
        }
        if non_finite.is_none() && !(rho.is_finite() && finite(a)) {
            non_finite = Some(a);
        }
    }
    match non_finite {
        Some(a) => Err(crate::error::SphError::NonFinite {
            particle: a,
            t: sim.t,
            step: sim.steps,
        }),
        None => Ok(()),
    }
}

/// The density error of free particle `a` at time `t` (s), in step `sim.steps`.
fn density_error<const D: usize>(sim: &Sim<D>, a: usize, t: f64) -> crate::error::SphError {
    let rho = sim.p.rho[a];
    crate::error::SphError::Density {
        particle: a,
        rho,
        phi: rho / sim.material.rho_s(),
        rho_max: sim.material.rho_max(),
        t,
        step: sim.steps,
    }
}

/// Saved start-of-step state of the free particles.
struct Saved {
    x: Vec<Vector3<f64>>,
    v: Vec<Vector3<f64>>,
    rho: Vec<f64>,
    s: Vec<Matrix3<f64>>,
    h: Vec<f64>,
    u: Vec<f64>,
    u_av: Vec<f64>,
}

fn step_impl<const D: usize, K: Kernel, const CORR: bool, const AS: bool, const XS: bool>(
    sim: &mut Sim<D>,
) -> Result<StepInfo, crate::error::SphError> {
    let n = sim.p.len();
    let nf = sim.p.n_free;
    let par = sim.rhs_params();
    // Ghosts and neighbour candidates, fixed for the whole step.
    sim.build_ghosts();
    sim.fill_frame::<AS>(0.0);
    let hmax = sim.frame.h.iter().cloned().fold(0.0, f64::max);
    let radius = 2.0 * sim.num.skin * hmax;
    // Minimum image is unique only while each period exceeds two search radii (this also
    // stops a deforming box before it collapses).
    if let Some(k) = (0..D).find(|&k| sim.per.on[k] && sim.per.len[k] < 2.0 * radius) {
        return Err(crate::error::SphError::PeriodTooShort {
            axis: k,
            len: sim.per.len[k],
            need: 2.0 * radius,
            step: sim.steps,
        });
    }
    let extrap = sim.fx.fixed_stress_extrapolation && n > nf;
    // Fixed particles need their own neighbour lists only for the stress extrapolation.
    let nq = if extrap { n } else { nf };
    sim.nl.build(D, &sim.frame.pos, nq, radius, &sim.per);
    if extrap {
        extrapolate_fixed_stress::<D, K, AS>(sim);
    }
    sim.d1.resize(nf, Deriv::default());
    sim.d2.resize(nf, Deriv::default());
    rhs::<D, K, CORR, AS, XS>(&sim.frame, &sim.nl, &par, &mut sim.d1);
    // Watchdog: a non-finite state or derivative stops the run before NaN spreads
    // (f64::min below would silently ignore a NaN signal speed), and so does an
    // unphysical density of the state the step starts from (set through the API or
    // restored from a checkpoint).
    watchdog(sim, |a| {
        let d = &sim.d1[a];
        d.acc.iter().all(|v| v.is_finite())
            && d.drho.is_finite()
            && sim.p.x[a].iter().all(|v| v.is_finite())
            && sim.p.v[a].iter().all(|v| v.is_finite())
    })?;

    // Time step: CFL on c_L with AV (continuum.md §1.9) and the force criterion.
    if !(sim.num.cfl > 0.0 && sim.num.cfl <= 1.0) {
        return Err(crate::error::SphError::CourantAboveLimit { cfl: sim.num.cfl });
    }
    let dt_cfl = {
        let mut dt = sim.num.dt_max;
        for a in 0..nf {
            let d = &sim.d1[a];
            let c = sim.frame.c[a];
            let h = sim.p.h[a];
            let sig = c + 1.2 * (sim.num.av_alpha * c + sim.num.av_beta * d.maxmu);
            dt = dt.min(sim.num.cfl * h / sig);
            let am = d.acc.norm();
            if am > 0.0 {
                dt = dt.min(sim.num.force_factor * (h / am).sqrt());
            }
        }
        dt
    };
    let dt = if let Some(dt) = sim.num.dt_fixed {
        // A fixed step above the Courant-number-1 limit is unstable: stop before NaN.
        let limit = dt_cfl / sim.num.cfl.max(f64::MIN_POSITIVE);
        if dt > limit {
            return Err(crate::error::SphError::FixedDtUnstable {
                dt,
                limit,
                step: sim.steps,
            });
        }
        dt
    } else {
        dt_cfl
    };
    if dt.is_nan() || dt < sim.num.dt_min || !dt.is_finite() {
        return Err(crate::error::SphError::TimeStep {
            dt,
            t: sim.t,
            step: sim.steps,
        });
    }

    let saved = Saved {
        x: sim.p.x[..nf].to_vec(),
        v: sim.p.v[..nf].to_vec(),
        rho: sim.p.rho[..nf].to_vec(),
        s: sim.p.s[..nf].to_vec(),
        h: sim.p.h[..nf].to_vec(),
        u: sim.p.u[..nf].to_vec(),
        u_av: sim.p.u_av[..nf].to_vec(),
    };
    let xs_eps = sim.fx.xsph;
    let form = sim.num.return_form;

    let rho_max = sim.material.rho_max();
    // Stage update y = y_n + τ d, with the von Mises return. The midpoint stage (`fin`
    // false) returns the first free particle whose stage density is finite but outside
    // (0, ρ_max] (see `watchdog`): its material response would be NaN (c = √(K/ρ) at ρ < 0)
    // and hide the cause behind a non-finite state. The full step returns None; the
    // watchdog after it checks the committed state.
    let update = |p: &mut Particles, mat: &Material, d: &[Deriv], tau: f64, fin: bool| {
        let Particles {
            x,
            v,
            rho,
            s,
            h,
            u,
            u_av,
            w_dev,
            w_comp,
            eps_p,
            hist,
            p: pr,
            yield_y,
            ..
        } = p;
        let bad = x[..nf]
            .par_iter_mut()
            .zip(v[..nf].par_iter_mut())
            .zip(rho[..nf].par_iter_mut())
            .zip(s[..nf].par_iter_mut())
            .zip(h[..nf].par_iter_mut())
            .zip(u[..nf].par_iter_mut())
            .zip(u_av[..nf].par_iter_mut())
            .zip(w_dev[..nf].par_iter_mut())
            .zip(w_comp[..nf].par_iter_mut())
            .zip(eps_p[..nf].par_iter_mut())
            .zip(hist[..nf].par_iter_mut())
            .zip(pr[..nf].par_iter_mut())
            .zip(yield_y[..nf].par_iter_mut())
            .enumerate()
            .filter_map(
                |(
                    i,
                    (
                        (
                            (
                                (((((((((x, v), rho), s), h), u), u_av), w_dev), w_comp), eps_p),
                                hist,
                            ),
                            pr,
                        ),
                        yy,
                    ),
                )| {
                    let di = &d[i];
                    // Midpoint rule: x_{n+1} = x_n + dt v(stage); the stage velocity is *v here.
                    let vpos = if XS { *v + xs_eps * di.xs } else { *v };
                    *x = saved.x[i] + tau * vpos;
                    *v = saved.v[i] + tau * di.acc;
                    *rho = saved.rho[i] + tau * di.drho;
                    *h = saved.h[i] + tau * di.dh;
                    *u = saved.u[i] + tau * di.du;
                    *u_av = saved.u_av[i] + tau * di.du_av;
                    let mut sn = saved.s[i] + tau * di.ds;
                    let r = mat.eval(*rho, hist);
                    let trial = sn;
                    radial_return(&mut sn, r.yield_y, form);
                    if fin {
                        // Plastic work S:Δε_p with Δε_p = (S_trial − S)/(2μ) (radial return).
                        let dep = (trial - sn) / (2.0 * r.mu);
                        if dep.iter().any(|&e| e != 0.0) {
                            *w_dev += sn.component_mul(&dep).sum() / *rho;
                            *eps_p += (2.0 / 3.0 * dep.component_mul(&dep).sum()).sqrt();
                        }
                        if r.eos.branch == Branch::Compaction {
                            *w_comp += r.p * (*rho - saved.rho[i]) / (*rho * *rho);
                        }
                        *hist = r.eos.hist;
                        *pr = r.p;
                        *yy = r.yield_y;
                    }
                    *s = sn;
                    (!fin && rho.is_finite() && !(*rho > 0.0 && *rho <= rho_max)).then_some(i)
                },
            )
            .min();
        // Boundary particles move with their prescribed velocity.
        let _ = n;
        bad
    };

    // Midpoint stage.
    let half = 0.5 * dt;
    {
        let d1 = std::mem::take(&mut sim.d1);
        let bad = update(&mut sim.p, &sim.material, &d1, half, false);
        sim.d1 = d1;
        if let Some(a) = bad {
            return Err(density_error(sim, a, sim.t + half));
        }
    }
    for i in nf..n {
        let v = sim.p.v[i];
        sim.p.x[i] += half * v;
    }
    sim.fill_frame::<AS>(half);
    if extrap {
        extrapolate_fixed_stress::<D, K, AS>(sim);
    }
    let mut par_mid = par;
    for k in 0..3 {
        // Deforming periodic box: the period at the stage time.
        par_mid.per.len[k] += half * par.per.rate[k];
    }
    rhs::<D, K, CORR, AS, XS>(&sim.frame, &sim.nl, &par_mid, &mut sim.d2);

    // Full step from y_n with the midpoint derivatives; history committed here only.
    {
        let d2 = std::mem::take(&mut sim.d2);
        update(&mut sim.p, &sim.material, &d2, dt, true);
        sim.d2 = d2;
    }
    for i in nf..n {
        let v = sim.p.v[i];
        sim.p.x[i] += half * v;
    }
    let mut wall_force = [0.0; MAX_WALLS];
    let mut wall_force_vec = [Vector3::zeros(); MAX_WALLS];
    for (w, wall) in sim.walls.iter_mut().enumerate() {
        let mut f = Vector3::zeros();
        for a in 0..nf {
            f -= sim.p.m[a] * sim.d2[a].wall_acc[w];
        }
        wall_force[w] = f[wall.axis];
        wall_force_vec[w] = f;
        // Work of the wall on the material: −F_on_wall · V dt (tangential part for no-slip).
        sim.wall_work -= match wall.kind {
            WallKind::Mirror => f[wall.axis] * wall.vel * dt,
            WallKind::NoSlip => f.dot(&wall.velocity()) * dt,
        };
        wall.pos += dt * wall.vel;
        wall.origin += dt * wall.tvel;
    }
    for k in 0..3 {
        sim.per.len[k] += dt * sim.per.rate[k];
    }
    if sim.per.any() {
        let per = sim.per;
        for (x, v) in sim.p.x.iter_mut().zip(sim.p.v.iter_mut()) {
            per.wrap_with_velocity(x, v);
        }
    }
    sim.last.clone_from(&sim.d2);
    sim.t += dt;
    sim.steps += 1;
    watchdog(sim, |a| {
        sim.p.x[a].iter().all(|v| v.is_finite()) && sim.p.v[a].iter().all(|v| v.is_finite())
    })?;
    Ok(StepInfo {
        dt,
        wall_force,
        wall_force_vec,
    })
}

fn eval_impl<const D: usize, K: Kernel, const CORR: bool, const AS: bool, const XS: bool>(
    sim: &mut Sim<D>,
) {
    let nf = sim.p.n_free;
    let par = sim.rhs_params();
    sim.build_ghosts();
    sim.fill_frame::<AS>(0.0);
    let hmax = sim.frame.h.iter().cloned().fold(0.0, f64::max);
    let extrap = sim.fx.fixed_stress_extrapolation && sim.p.len() > nf;
    let nq = if extrap { sim.p.len() } else { nf };
    sim.nl
        .build(D, &sim.frame.pos, nq, 2.0 * sim.num.skin * hmax, &sim.per);
    if extrap {
        extrapolate_fixed_stress::<D, K, AS>(sim);
    }
    sim.last.resize(nf, Deriv::default());
    rhs::<D, K, CORR, AS, XS>(&sim.frame, &sim.nl, &par, &mut sim.last);
}
