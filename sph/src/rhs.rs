//! Right-hand side of the SPH solid equations (continuum.md §1.2), one gather loop per particle.
//!
//! Monomorphised over the dimension `D`, the kernel `K` and the effects a scene switches on
//! (`CORR`: kernel correction matrix, `AS`: artificial stress, `XS`: XSPH), so that a disabled
//! effect has no code in the inner loop.

use crate::constitutive::jaumann_rate;
use crate::kernel::Kernel;
use crate::neighbors::{NeighborList, Periodic};
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

/// Most walls a scene may have (ghost force slots per particle).
pub const MAX_WALLS: usize = 4;

/// Everything the pair loop reads, for real particles followed by mirror ghosts.
#[derive(Debug, Default, Clone)]
pub struct Frame {
    /// Positions (m).
    pub pos: Vec<Vector3<f64>>,
    /// Velocities (m/s).
    pub vel: Vec<Vector3<f64>>,
    /// Densities (kg/m³).
    pub rho: Vec<f64>,
    /// Masses (kg, or kg/m in 2D).
    pub m: Vec<f64>,
    /// Smoothing lengths (m).
    pub h: Vec<f64>,
    /// σ/ρ² (Pa m⁶/kg²).
    pub sr: Vec<Matrix3<f64>>,
    /// Sound speed c_L (m/s).
    pub c: Vec<f64>,
    /// Artificial stress tensors R (already divided by ρ², Gray et al. 2001 Eq. 4.5); empty when off.
    pub rst: Vec<Matrix3<f64>>,
    /// Deviatoric stress of the real particles (Pa).
    pub s: Vec<Matrix3<f64>>,
    /// Shear modulus of the real particles (Pa).
    pub mu: Vec<f64>,
    /// Wall of each ghost (index `n_real + g`).
    pub ghost_wall: Vec<u8>,
    /// Number of real particles (free + boundary).
    pub n_real: usize,
}

/// Scalar parameters of the right-hand side.
#[derive(Debug, Clone, Copy)]
pub struct RhsParams {
    /// Monaghan AV α.
    pub av_alpha: f64,
    /// Monaghan AV β.
    pub av_beta: f64,
    /// Artificial-stress exponent n (Gray et al. 2001).
    pub as_n: i32,
    /// 1/W(Δp, h) is evaluated per pair with h̄; Δp (m).
    pub as_dp: f64,
    /// Variable smoothing length dh/dt = −h/(Dρ) dρ/dt.
    pub variable_h: bool,
    /// Clamp of the correction-matrix entries (miluphcuda: 5).
    pub corr_clamp: f64,
    /// Periodic axes.
    pub per: Periodic,
    /// The periodic box deforms (`per.deforming()`): image velocities are shifted.
    pub deforming: bool,
}

/// Time derivatives and pair diagnostics of one particle.
#[derive(Debug, Clone, Copy)]
pub struct Deriv {
    /// dv/dt (m/s²).
    pub acc: Vector3<f64>,
    /// dρ/dt (kg/m³/s).
    pub drho: f64,
    /// dS/dt (Pa/s).
    pub ds: Matrix3<f64>,
    /// du/dt, mechanical work per mass (W/kg).
    pub du: f64,
    /// AV heating per mass (W/kg).
    pub du_av: f64,
    /// dh/dt (m/s).
    pub dh: f64,
    /// XSPH velocity correction Σ m_b/ρ̄ (v_b − v_a) W (m/s).
    pub xs: Vector3<f64>,
    /// max μ_ab over approaching pairs (m/s).
    pub maxmu: f64,
    /// Acceleration contributed by the ghosts of each wall (m/s²).
    pub wall_acc: [Vector3<f64>; MAX_WALLS],
    /// Velocity gradient used for the stress rate (1/s).
    pub grad_v: Matrix3<f64>,
}

impl Default for Deriv {
    fn default() -> Self {
        Self {
            acc: Vector3::zeros(),
            drho: 0.0,
            ds: Matrix3::zeros(),
            du: 0.0,
            du_av: 0.0,
            dh: 0.0,
            xs: Vector3::zeros(),
            maxmu: 0.0,
            wall_acc: [Vector3::zeros(); MAX_WALLS],
            grad_v: Matrix3::zeros(),
        }
    }
}

/// Inverse of the correction matrix M (embedded 3×3, z set to identity in 2D), clamped.
fn corrected_inverse<const D: usize>(mut m: Matrix3<f64>, clamp: f64) -> Matrix3<f64> {
    for k in D..3 {
        m[(k, k)] = 1.0;
    }
    match m.try_inverse() {
        Some(inv) if inv.iter().all(|x| x.is_finite()) => inv.map(|x| x.clamp(-clamp, clamp)),
        _ => Matrix3::identity(),
    }
}

/// The fields of a neighbour b that the pair loop reads, packed into one 152-byte record
/// (instead of seven arrays: one bounds check and one contiguous load per pair).
#[derive(Debug, Clone, Copy)]
struct Nb {
    /// Position (m).
    pos: Vector3<f64>,
    /// Smoothing length (m).
    h: f64,
    /// Velocity (m/s).
    vel: Vector3<f64>,
    /// Mass (kg, or kg/m in 2D).
    m: f64,
    /// Density (kg/m³).
    rho: f64,
    /// Sound speed (m/s).
    c: f64,
    /// σ/ρ² (Pa m⁶/kg²).
    sr: Matrix3<f64>,
}

/// How the separation of a pair is formed (selected once per call, not per pair).
const OPEN: u8 = 0;
/// Fixed periodic box: minimum image.
const PERIODIC: u8 = 1;
/// Deforming periodic box: minimum image and shifted image velocity.
const DEFORMING: u8 = 2;

/// Evaluate the derivatives of the first `out.len()` (free) particles.
pub fn rhs<const D: usize, K: Kernel, const CORR: bool, const AS: bool, const XS: bool>(
    f: &Frame,
    nl: &NeighborList,
    par: &RhsParams,
    out: &mut [Deriv],
) {
    let nb: Vec<Nb> = (0..f.pos.len())
        .into_par_iter()
        .map(|b| Nb {
            pos: f.pos[b],
            h: f.h[b],
            vel: f.vel[b],
            m: f.m[b],
            rho: f.rho[b],
            c: f.c[b],
            sr: f.sr[b],
        })
        .collect();
    if par.deforming {
        gather::<D, K, CORR, AS, XS, DEFORMING>(f, &nb, nl, par, out);
    } else if par.per.any() {
        gather::<D, K, CORR, AS, XS, PERIODIC>(f, &nb, nl, par, out);
    } else {
        gather::<D, K, CORR, AS, XS, OPEN>(f, &nb, nl, par, out);
    }
}

fn gather<
    const D: usize,
    K: Kernel,
    const CORR: bool,
    const AS: bool,
    const XS: bool,
    const SEP: u8,
>(
    f: &Frame,
    nb: &[Nb],
    nl: &NeighborList,
    par: &RhsParams,
    out: &mut [Deriv],
) {
    let n_real = f.n_real;
    out.par_iter_mut().enumerate().for_each(|(a, d)| {
        let xa = f.pos[a];
        let va = f.vel[a];
        let (ha, rhoa, ca, sra) = (f.h[a], f.rho[a], f.c[a], f.sr[a]);
        let mut acc = Vector3::zeros();
        let mut drho = 0.0;
        let mut du = 0.0;
        let mut du_av = 0.0;
        let mut graw = Matrix3::<f64>::zeros();
        let mut mcor = Matrix3::<f64>::zeros();
        let mut xs = Vector3::zeros();
        let mut maxmu = 0.0f64;
        let mut wall_acc = [Vector3::zeros(); MAX_WALLS];
        for &bj in nl.of(a) {
            let b = bj as usize;
            let q = &nb[b];
            let (dx, vb) = match SEP {
                DEFORMING => {
                    // Deforming periodic box: the image x_b + n L moves with v_b + n dL/dt.
                    let (d, n) = par.per.min_image_shift(xa - q.pos);
                    let rate = Vector3::from(par.per.rate);
                    (d, q.vel + n.component_mul(&rate))
                }
                PERIODIC => (par.per.min_image(xa - q.pos), q.vel),
                _ => (xa - q.pos, q.vel),
            };
            let r2 = dx.norm_squared();
            let hb = 0.5 * (ha + q.h);
            if r2 >= 4.0 * hb * hb || r2 == 0.0 {
                continue;
            }
            let r = r2.sqrt();
            // ∇_a W_ab = (x_a − x_b)/r dW/dr.
            let gw = dx * (K::dw::<D>(r, hb) / r);
            let mb = q.m;
            let rhob = q.rho;
            let vab = va - vb;
            let vg = vab.dot(&gw);
            // Continuity: dρ_a/dt = Σ m_b v_ab·∇W (continuum.md §1.2).
            drho += mb * vg;
            // (∇v)_a = Σ (m_b/ρ_b)(v_b − v_a) ⊗ ∇W (continuum.md §1.2).
            let vol = mb / rhob;
            graw -= (vol * vab) * gw.transpose();
            if CORR {
                // M_a = Σ (m_b/ρ_b)(x_b − x_a) ⊗ ∇W (Randles & Libersky 1996).
                mcor -= (vol * dx) * gw.transpose();
            }
            // Monaghan 1992 AV: Π = (−α c̄ μ + β μ²)/ρ̄ for v_ab·x_ab < 0.
            let vdx = vab.dot(&dx);
            let mut pi = 0.0;
            if vdx < 0.0 {
                let mu = hb * vdx / (r2 + 0.01 * hb * hb);
                let cbar = 0.5 * (ca + q.c);
                let rhobar = 0.5 * (rhoa + rhob);
                pi = (-par.av_alpha * cbar * mu + par.av_beta * mu * mu) / rhobar;
                maxmu = maxmu.max(-mu);
            }
            let mut t = sra + q.sr;
            if AS {
                // Gray, Monaghan & Swift 2001 Eq. 4.5: f^n (R_a + R_b), f = W(r)/W(Δp).
                let fr = K::w::<D>(r, hb) / K::w::<D>(par.as_dp, hb);
                let fnn = fr.powi(par.as_n);
                let rr = fnn * (f.rst[a] + f.rst[b]);
                t += rr;
                du -= 0.5 * mb * (rr * gw).dot(&vab);
            }
            t[(0, 0)] -= pi;
            t[(1, 1)] -= pi;
            t[(2, 2)] -= pi;
            // Momentum: dv_a/dt = Σ m_b (σ_a/ρ_a² + σ_b/ρ_b² − Π I)·∇W (continuum.md §1.2).
            let fa = mb * (t * gw);
            acc += fa;
            // Work: du_a = −Σ m_b (σ_a/ρ_a²):(v_ab ⊗ ∇W) + ½ Σ m_b Π v_ab·∇W.
            du -= mb * (sra * gw).dot(&vab);
            du_av += 0.5 * mb * pi * vg;
            if b >= n_real {
                wall_acc[f.ghost_wall[b - n_real] as usize] += fa;
            }
            if XS {
                // XSPH (Monaghan 1989): Σ m_b/ρ̄ (v_b − v_a) W_ab.
                xs -= vab * (2.0 * mb / (rhoa + rhob) * K::w::<D>(r, hb));
            }
        }
        let grad_v = if CORR {
            graw * corrected_inverse::<D>(mcor, par.corr_clamp)
        } else {
            graw
        };
        d.acc = acc;
        d.drho = drho;
        d.du = du + du_av;
        d.du_av = du_av;
        d.ds = jaumann_rate(&grad_v, &f.s[a], f.mu[a]);
        // dh/dt = −h/(Dρ) dρ/dt (miluphcuda INTEGRATE_SML; continuum.md §1.7).
        d.dh = if par.variable_h {
            -ha / (D as f64 * rhoa) * drho
        } else {
            0.0
        };
        d.xs = xs;
        d.maxmu = maxmu;
        d.wall_acc = wall_acc;
        d.grad_v = grad_v;
    });
}

/// Kernel sums used by the T1 checks: Σ_b (m_b/ρ_b) W_ab and Σ_b (m_b/ρ_b)(x_b − x_a) ⊗ L_a∇W.
pub fn kernel_sums<const D: usize, K: Kernel>(
    f: &Frame,
    nl: &NeighborList,
    a: usize,
    per: &Periodic,
    clamp: f64,
) -> (f64, Matrix3<f64>) {
    let mut shep = 0.0;
    let mut m = Matrix3::zeros();
    let ha = f.h[a];
    for &bj in nl.of(a) {
        let b = bj as usize;
        let dx = per.min_image(f.pos[a] - f.pos[b]);
        let r = dx.norm();
        let hb = 0.5 * (ha + f.h[b]);
        if r >= 2.0 * hb {
            continue;
        }
        let vol = f.m[b] / f.rho[b];
        shep += vol * K::w::<D>(r, hb);
        if r > 0.0 {
            let gw = dx * (K::dw::<D>(r, hb) / r);
            m -= (vol * dx) * gw.transpose();
        }
    }
    shep += f.m[a] / f.rho[a] * K::w::<D>(0.0, ha);
    let l = corrected_inverse::<D>(m, clamp);
    let mut ident = m * l;
    for k in D..3 {
        ident[(k, k)] = 1.0;
    }
    (shep, ident)
}
