//! SPH-level physics tests (continuum.md §5). Slow ones are `#[ignore]`d:
//! `cargo test -p dustcal-sph --release -- --ignored`.

use dustcal_sph::diagnostics as dg;
use dustcal_sph::kernel::{CubicSpline, Kernel};
use dustcal_sph::material::{History, Material};
use dustcal_sph::neighbors::{NeighborList, Periodic};
use dustcal_sph::runners::{lattice, run};
use dustcal_sph::scene_file::Scene;
use dustcal_sph::sim::{Effects, Numerics, Particles, Sim};
use nalgebra::{Matrix3, Vector3};

fn elastic(k: f64, mu: f64, rho0: f64) -> Material {
    Material::Elastic {
        rho0,
        k,
        mu,
        yield_y: f64::INFINITY,
    }
}

fn particles(
    pos: &[Vector3<f64>],
    rho: f64,
    dx: f64,
    dim: i32,
    h: f64,
    hist: History,
) -> Particles {
    let mut p = Particles::default();
    for x in pos {
        p.push(*x, Vector3::zeros(), rho * dx.powi(dim), rho, h, hist);
    }
    p.n_free = p.len();
    p
}

#[test]
fn t1_lattice_shepard_sum_is_one_in_the_interior() {
    // Σ_b (m_b/ρ_b) W_ab = 1 ± 1e-3 for M4 at h = 1.2Δx on a 3D lattice (continuum.md §5 T1).
    let dx = 0.1;
    let pos = lattice(3, [0.0; 3], [1.2; 3], dx, |_| true);
    let mut nl = NeighborList::default();
    nl.build(3, &pos, pos.len(), 2.4 * dx, &Periodic::default());
    let c = Vector3::new(0.6, 0.6, 0.6);
    let a = (0..pos.len())
        .min_by(|&i, &j| (pos[i] - c).norm().total_cmp(&(pos[j] - c).norm()))
        .unwrap();
    let h = 1.2 * dx;
    let vol = dx * dx * dx;
    let mut s = vol * CubicSpline::w::<3>(0.0, h);
    for &b in nl.of(a) {
        s += vol * CubicSpline::w::<3>((pos[a] - pos[b as usize]).norm(), h);
    }
    assert!((s - 1.0).abs() < 1e-3, "Shepard sum {s}");
}

#[test]
fn t1_corrected_gradient_is_exact_for_linear_fields_even_at_surfaces() {
    // With the correction matrix, (∇v)_a of v = G x equals G to round-off for every particle,
    // surfaces and corners included (Randles & Libersky 1996); without it the surface is off.
    let dx = 0.1;
    let pos = lattice(2, [0.0; 3], [1.0, 0.8, 0.0], dx, |_| true);
    let g = Matrix3::new(0.3, -1.1, 0.0, 0.7, -0.2, 0.0, 0.0, 0.0, 0.0);
    let mat = elastic(1.0, 0.5, 1.0);
    for corr in [true, false] {
        let mut p = particles(&pos, 1.0, dx, 2, 1.3 * dx, mat.fresh(1.0));
        for i in 0..p.len() {
            p.v[i] = g * p.x[i];
        }
        let fx = Effects {
            correction: corr,
            ..Effects::default()
        };
        let mut sim = Sim::<2>::new(
            p,
            vec![],
            mat.clone(),
            Periodic::default(),
            Numerics::default(),
            fx,
        );
        let worst = sim
            .evaluate()
            .iter()
            .map(|d| (d.grad_v - g).norm())
            .fold(0.0, f64::max);
        if corr {
            assert!(worst < 1e-12, "corrected ∇v error {worst}");
        } else {
            assert!(
                worst > 0.1,
                "uncorrected ∇v should be wrong at the surface: {worst}"
            );
        }
    }
}

#[test]
fn t13_rigid_motion_leaves_stress_at_zero() {
    let dx = 0.1;
    let c = Vector3::new(0.5, 0.5, 0.0);
    let pos = lattice(2, [0.0; 3], [1.0, 1.0, 0.0], dx, |x| (x - c).norm() < 0.5);
    let mat = elastic(1.0, 0.5, 1.0);
    // Rigid rotation plus translation: ε̇ = 0 and dρ/dt = 0 with the correction matrix.
    let mut p = particles(&pos, 1.0, dx, 2, 1.3 * dx, mat.fresh(1.0));
    let w = 0.8;
    for i in 0..p.len() {
        let r = p.x[i] - c;
        p.v[i] = Vector3::new(0.2 - w * r[1], -0.1 + w * r[0], 0.0);
    }
    let fx = Effects {
        correction: true,
        ..Effects::default()
    };
    let mut sim = Sim::<2>::new(
        p.clone(),
        vec![],
        mat.clone(),
        Periodic::default(),
        Numerics::default(),
        fx,
    );
    for d in sim.evaluate() {
        assert!(d.ds.norm() < 1e-12, "dS/dt = {}", d.ds.norm());
        assert!(d.drho.abs() < 1e-12, "dρ/dt = {}", d.drho);
    }
    // Pure translation for 200 steps: S stays exactly 0 and φ is unchanged.
    for i in 0..p.len() {
        p.v[i] = Vector3::new(0.3, -0.2, 0.0);
    }
    let mut sim = Sim::<2>::new(
        p,
        vec![],
        mat,
        Periodic::default(),
        Numerics::default(),
        Effects::default(),
    );
    for _ in 0..200 {
        sim.step().unwrap();
    }
    for i in 0..sim.p.len() {
        assert!(sim.p.s[i].norm() < 1e-14 && (sim.p.rho[i] - 1.0).abs() < 1e-14);
    }
}

/// Period of a standing wave in a periodic 2D box (AV off), from the first minimum of the
/// modal amplitude.
fn wave_period(longitudinal: bool, ppw: f64) -> f64 {
    let lambda = 1.0;
    let dx = lambda / ppw;
    let pos = lattice(2, [0.0; 3], [lambda, 6.0 * dx, 0.0], dx, |_| true);
    let mat = elastic(1.0, 0.5, 1.0);
    let mut p = particles(&pos, 1.0, dx, 2, 1.3 * dx, mat.fresh(1.0));
    let k = 2.0 * std::f64::consts::PI / lambda;
    for i in 0..p.len() {
        let a = 1e-4 * (k * p.x[i][0]).sin();
        p.v[i] = if longitudinal {
            Vector3::new(a, 0.0, 0.0)
        } else {
            Vector3::new(0.0, a, 0.0)
        };
    }
    let per = Periodic {
        on: [true, true, false],
        lo: [0.0; 3],
        len: [lambda, 6.0 * dx, 0.0],
        ..Periodic::default()
    };
    let num = Numerics {
        av_alpha: 0.0,
        av_beta: 0.0,
        ..Numerics::default()
    };
    let mut sim = Sim::<2>::new(
        p,
        vec![],
        mat,
        per,
        num,
        Effects {
            correction: true,
            ..Effects::default()
        },
    );
    let amp = |sim: &Sim<2>| -> f64 {
        let comp = if longitudinal { 0 } else { 1 };
        (0..sim.p.len())
            .map(|i| sim.p.v[i][comp] * (k * sim.p.x[i][0]).sin())
            .sum()
    };
    // Three consecutive samples; the first local minimum is refined by a parabola.
    let mut hist = vec![(0.0, amp(&sim))];
    loop {
        sim.step().unwrap();
        hist.push((sim.t, amp(&sim)));
        let n = hist.len();
        if n >= 3 && hist[n - 1].1 > hist[n - 2].1 && hist[n - 2].1 <= hist[n - 3].1 {
            let ((t0, a0), (t1, a1), (t2, a2)) = (hist[n - 3], hist[n - 2], hist[n - 1]);
            // Vertex of the parabola through the three points: half a period.
            let num = (t1 - t0).powi(2) * (a1 - a2) - (t1 - t2).powi(2) * (a1 - a0);
            let den = (t1 - t0) * (a1 - a2) - (t1 - t2) * (a1 - a0);
            return 2.0 * (t1 - 0.5 * num / den);
        }
        assert!(sim.t < 10.0, "no minimum found");
    }
}

#[test]
fn t5_elastic_wave_speeds() {
    // K = 1, μ = 0.5, ρ = 1: c_L = √(5/3) = 1.2910, c_S = 0.7071 (continuum.md §5 T5).
    let lambda = 1.0;
    // 20 particles per wavelength for c_L; the shear wave reads 2.1 % slow at 20 (SPH
    // dispersion, kh = 0.41), so c_S is checked at 40 per wavelength.
    let tl = wave_period(true, 20.0);
    let ts = wave_period(false, 40.0);
    let cl = lambda / tl;
    let cs = lambda / ts;
    assert!((cl / 1.2910 - 1.0).abs() < 0.02, "c_L = {cl}");
    assert!(
        (cs / std::f64::consts::FRAC_1_SQRT_2 - 1.0).abs() < 0.02,
        "c_S = {cs}"
    );
}

/// Two elastic disks colliding head-on (no walls).
fn disks(eps_as: f64, dx: f64, r: f64, gap: f64, v: f64, kmu: (f64, f64)) -> Sim<2> {
    let mat = elastic(kmu.0, kmu.1, 1.0);
    let mut pos = Vec::new();
    let mut vel = Vec::new();
    for s in [-1.0, 1.0] {
        let c = Vector3::new(s * (r + 0.5 * gap), 0.0, 0.0);
        for x in lattice(2, [c[0] - r, -r, 0.0], [c[0] + r, r, 0.0], dx, |x| {
            (x - c).norm() < r
        }) {
            pos.push(x);
            vel.push(Vector3::new(-s * v, 0.0, 0.0));
        }
    }
    let mut p = particles(&pos, 1.0, dx, 2, 1.3 * dx, mat.fresh(1.0));
    p.v = vel;
    let fx = Effects {
        artificial_stress: eps_as,
        as_n: 4,
        as_dp: dx,
        ..Effects::default()
    };
    Sim::<2>::new(p, vec![], mat, Periodic::default(), Numerics::default(), fx)
}

#[test]
fn t12_conservation_in_a_collision() {
    let mut sim = disks(0.0, 0.05, 0.5, 0.15, 0.1, (1.0, 0.5));
    let e0 = dg::energies(&sim.p);
    let p0 = dg::momentum(&sim.p);
    let l0 = dg::angular_momentum(&sim.p);
    let ptot: f64 = (0..sim.p.len())
        .map(|i| sim.p.m[i] * sim.p.v[i].norm())
        .sum();
    while sim.t < 3.0 {
        sim.step().unwrap();
    }
    let e = dg::energies(&sim.p);
    let p = dg::momentum(&sim.p);
    let l = dg::angular_momentum(&sim.p);
    assert!(
        (p - p0).norm() / ptot < 1e-12,
        "momentum drift {}",
        (p - p0).norm() / ptot
    );
    assert!(
        (l - l0).norm() / ptot < 1e-10,
        "angular momentum drift {}",
        (l - l0).norm()
    );
    let etot0 = e0.kinetic + e0.internal;
    let etot = e.kinetic + e.internal;
    assert!(
        ((etot - etot0) / etot0).abs() < 0.02,
        "energy {etot0} -> {etot}"
    );
    assert!(
        e.kinetic < 0.9 * e0.kinetic,
        "the disks must have interacted"
    );
}

#[test]
fn determinism_one_versus_two_threads() {
    let run_with = |n: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
            .install(|| {
                let mut sim = disks(0.3, 0.05, 0.4, 0.15, 0.2, (1.0, 0.5));
                for _ in 0..150 {
                    sim.step().unwrap();
                }
                (sim.p.x.clone(), sim.p.s.clone(), sim.t)
            })
    };
    let a = run_with(1);
    let b = run_with(2);
    assert_eq!(a.2.to_bits(), b.2.to_bits());
    for (x, y) in a.0.iter().zip(&b.0) {
        for k in 0..3 {
            assert_eq!(x[k].to_bits(), y[k].to_bits());
        }
    }
    for (x, y) in a.1.iter().zip(&b.1) {
        assert!(
            x.iter()
                .zip(y.iter())
                .all(|(p, q)| p.to_bits() == q.to_bits())
        );
    }
}

fn unconfined_scene(dim: usize, model: &str, dx: f64, speed: f64) -> Scene {
    let text = format!(
        "format_version = 1\nkind = \"unconfined-compression\"\ndim = {dim}\nshear_model = \"{model}\"\n\
         [numerics]\ndx_m = {dx}\n[unconfined]\nwidth_m = 2.0e-3\nheight_m = 2.0e-3\nphi = 0.35\n\
         platen_speed_m_s = {speed}\nstrain_end = 0.06\nplateau_from_strain = 0.045\n[output]\nseries_every = 10\n"
    );
    Scene::parse(&text, "test").unwrap()
}

#[test]
fn t9_unconfined_plateau_plane_strain_a_and_b() {
    // Plane strain: the uniaxial plateau is 2Y/√3 (σ_zz = σ_yy/2 in plastic flow); φ unchanged.
    for (model, y) in [("A", 5200.0), ("B", 1344.0)] {
        let res = run(&unconfined_scene(2, model, 1e-4, 0.02), None).unwrap();
        let plateau = res.summary["plateau_stress_Pa"].as_f64().unwrap();
        let phi = res.summary["phi_final_mean"].as_f64().unwrap();
        let want = 2.0 / 3f64.sqrt() * y;
        assert!(
            (plateau / want - 1.0).abs() < 0.05,
            "{model}: plateau {plateau} vs {want}"
        );
        // Elastic volume change only (p/K ≈ 2.3 % under A): no compaction on Σ.
        assert!((phi / 0.35 - 1.0).abs() < 0.035, "{model}: φ = {phi}");
    }
}

#[test]
#[ignore = "slow: T9 3D cylinder at the shipped scene resolution (800 particles), ~1.5 min"]
fn t9_unconfined_plateau_3d_equals_y() {
    for (model, y) in [("A", 5200.0), ("B", 1344.0)] {
        let res = run(&unconfined_scene(3, model, 2e-4, 0.01), None).unwrap();
        let plateau = res.summary["plateau_stress_Pa"].as_f64().unwrap();
        let phi = res.summary["phi_final_mean"].as_f64().unwrap();
        eprintln!(
            "T9 3D {model}: plateau {plateau:.0} Pa vs Y = {y} Pa ({:+.2} %), φ_end = {phi:.4}",
            100.0 * (plateau / y - 1.0)
        );
        assert!(
            (plateau / y - 1.0).abs() < 0.05,
            "{model}: plateau {plateau} vs {y}"
        );
    }
}

/// Outcome of a colliding-rings run.
struct RingsRun {
    /// |Δ momentum| over the run (kg m/s per m).
    dp: f64,
    /// Centre-of-mass x-velocity of the left ring at the end (initially +v0).
    v_left: f64,
    /// Friends-of-friends group masses at the end (link = support).
    groups: Vec<f64>,
    /// Mass of one ring.
    ring_mass: f64,
}

/// Colliding rubber rings (Monaghan 2000; Gray, Monaghan & Swift 2001 §5.3; miluphcuda
/// test_cases/colliding_rings): ρ = 1, K = 1, μ = 0.22, radii 3–4, centres ±5, speeds ±0.059,
/// M4 with h = 1.3Δx, AV α = 1, β = 2, artificial stress ε (n = 4, Δp = Δx).
fn rings(dx: f64, eps_as: f64, t_end: f64) -> RingsRun {
    let (v0, mat) = (0.059, elastic(1.0, 0.22, 1.0));
    let mut pos = Vec::new();
    let mut vel = Vec::new();
    for s in [-1.0, 1.0] {
        let c = Vector3::new(s * 5.0, 0.0, 0.0);
        for x in lattice(
            2,
            [c[0] - 4.0, -4.0, 0.0],
            [c[0] + 4.0, 4.0, 0.0],
            dx,
            |x| (3.0..4.0).contains(&(x - c).norm()),
        ) {
            pos.push(x);
            vel.push(Vector3::new(-s * v0, 0.0, 0.0));
        }
    }
    let mut p = particles(&pos, 1.0, dx, 2, 1.3 * dx, mat.fresh(1.0));
    p.v = vel;
    let fx = Effects {
        artificial_stress: eps_as,
        as_n: 4,
        as_dp: dx,
        ..Effects::default()
    };
    let mut sim = Sim::<2>::new(p, vec![], mat, Periodic::default(), Numerics::default(), fx);
    let n = sim.p.len();
    let p0 = dg::momentum(&sim.p);
    while sim.t < t_end {
        sim.step().unwrap();
    }
    let dp = (dg::momentum(&sim.p) - p0).norm();
    let v_left = (0..n / 2).map(|i| sim.p.v[i][0]).sum::<f64>() / (n / 2) as f64;
    let groups = dg::fof_masses(&sim.p, 2.6 * dx, 2, &Periodic::default());
    let ring_mass = sim.p.m[..n / 2].iter().sum();
    eprintln!(
        "T7 Δx = {dx}, ε = {eps_as}, t = {t_end}: |Δp| = {dp:.2e}, v_left = {v_left:+.4} (v0 = {v0}), FoF groups {groups:?}",
    );
    RingsRun {
        dp,
        v_left,
        groups,
        ring_mass,
    }
}

/// With artificial stress: momentum to round-off, the rings rebound and separate as two
/// intact bodies (two FoF groups of one ring mass each).
fn check_rings_rebound(r: &RingsRun) {
    assert!(r.dp < 1e-10, "momentum drift {}", r.dp);
    assert!(
        r.v_left < -0.5 * 0.059,
        "left ring must rebound: v = {}",
        r.v_left
    );
    assert_eq!(r.groups.len(), 2, "two bodies: {:?}", r.groups);
    for g in &r.groups {
        assert!(
            (g / r.ring_mass - 1.0).abs() < 1e-9,
            "intact rings: {:?}",
            r.groups
        );
    }
}

/// Without artificial stress the tensile instability clumps the rings together or breaks
/// them (continuum.md §1.8): no clean two-ring rebound.
fn check_rings_fail(r: &RingsRun) {
    assert!(r.dp < 1e-10, "momentum drift {}", r.dp);
    let intact_pair = r.groups.len() == 2
        && r.groups
            .iter()
            .all(|g| (g / r.ring_mass - 1.0).abs() < 1e-9);
    assert!(
        !(intact_pair && r.v_left < -0.5 * 0.059),
        "without artificial stress the rings should clump or fracture: {:?}, v = {}",
        r.groups,
        r.v_left
    );
}

#[test]
fn t7_colliding_rings_rebound_with_artificial_stress() {
    // Δx = 0.25 (4 particles across the ring wall, 2 × 364 particles): contact at t ≈ 15,
    // separation by more than one support at t ≈ 160; rebound at 0.041 ≈ 0.70 v0.
    check_rings_rebound(&rings(0.25, 0.3, 175.0));
}

#[test]
fn t7_colliding_rings_clump_without_artificial_stress() {
    // Same run with ε = 0: the rings stay stuck together (one FoF group, v ≈ −0.01 at t = 175).
    check_rings_fail(&rings(0.25, 0.0, 175.0));
}

#[test]
#[ignore = "slow: T7 colliding rings at Δx = 0.15 (2 × 976 particles), with and without artificial stress, ~1.5 min"]
fn t7_colliding_rings_finer() {
    check_rings_rebound(&rings(0.15, 0.3, 165.0));
    check_rings_fail(&rings(0.15, 0.0, 165.0));
}

// ---------------------------------------------------------------------------------------
// T6: oscillating plate (Gray, Monaghan & Swift 2001 §5.2; pysph oscillating_plate.py).
// ---------------------------------------------------------------------------------------

/// Outcome of one plate run: tip displacement history and the theory.
struct PlateRun {
    /// (t, mean y displacement of the tip column) per step.
    tip: Vec<(f64, f64)>,
    /// Thin-plate (plane-strain) period 2π/ω (s).
    period_theory: f64,
    /// Linear tip amplitude V_f c0/ω (m).
    amp_theory: f64,
}

/// Plate L = 0.2 m, H = 0.02 m, E = 2 MPa, ν = 0.3975, ρ = 1000 kg/m³, plane strain, with the
/// first-mode velocity v_y(x) = V_f c0 [M(cos kx − cosh kx) − N(sin kx − sinh kx)]/Q
/// (kL = 1.875; M = sin kL + sinh kL, N = cos kL + cosh kL, Q = 2(cos kL sinh kL −
/// sin kL cosh kL); c0 = √(K/ρ), as pysph), run to `t_end`.
///
/// Geometry (the benchmark's node lattice: particles at x = iΔx, y = −H/2 + jΔx, so the
/// faces y = ±H/2 and the tip x = L carry particles, H/Δx + 1 rows): the clamped quarter
/// x ∈ [−L/4, 0] plus three jaw layers above, below and behind it are fixed particles
/// (v = 0) whose stress is the Shepard average of their free neighbours' stress
/// (`fixed_stress_extrapolation`); the free plate is x ∈ (0, L].
fn plate(dx: f64, vf: f64, eps_as: f64, t_end: f64) -> PlateRun {
    let (l, hh, e, nu, rho0) = (0.2, 0.02, 2e6, 0.3975, 1000.0);
    let k = e / (3.0 * (1.0 - 2.0 * nu)); // bulk modulus (Pa)
    let mu = e / (2.0 * (1.0 + nu)); // shear modulus (Pa)
    let mat = elastic(k, mu, rho0);
    let c0 = (k / rho0).sqrt(); // m/s
    let kw = 1.875 / l; // 1/m
    let kl: f64 = 1.875;
    let (mm, nn) = (kl.sin() + kl.sinh(), kl.cos() + kl.cosh());
    let q = 2.0 * (kl.cos() * kl.sinh() - kl.sin() * kl.cosh());
    let (nx, nxc, nw) = (
        (l / dx).round() as i64,
        (0.25 * l / dx).round() as i64,
        3i64,
    );
    let ny = (hh / dx).round() as i64 + 1;
    let (mut free, mut fixed) = (Vec::new(), Vec::new());
    for iy in -nw..ny + nw {
        for ix in -(nxc + nw)..=nx {
            let x = Vector3::new(ix as f64 * dx, -0.5 * hh + iy as f64 * dx, 0.0);
            let in_plate = (0..ny).contains(&iy);
            if ix <= 0 {
                fixed.push(x);
            } else if in_plate {
                free.push(x);
            }
        }
    }
    let m = rho0 * dx * dx;
    let mut p = Particles::default();
    for x in &free {
        let z = kw * x[0];
        let vy = vf * c0 * (mm * (z.cos() - z.cosh()) - nn * (z.sin() - z.sinh())) / q;
        p.push(
            *x,
            Vector3::new(0.0, vy, 0.0),
            m,
            rho0,
            1.3 * dx,
            mat.fresh(rho0),
        );
    }
    p.n_free = p.len();
    for x in &fixed {
        p.push(*x, Vector3::zeros(), m, rho0, 1.3 * dx, mat.fresh(rho0));
    }
    let tip: Vec<usize> = (0..free.len())
        .filter(|&i| free[i][0] > l - 0.5 * dx)
        .collect();
    // AV α = β = 1 as in the benchmark; CFL 0.5 (C (c + 1.2(αc + βμ)) ≤ 0.5 h/dt is still a
    // Courant number ≈ 0.2 on c_L).
    let num = Numerics {
        av_alpha: 1.0,
        av_beta: 1.0,
        cfl: 0.5,
        ..Numerics::default()
    };
    let fx = Effects {
        correction: true,
        artificial_stress: eps_as,
        as_n: 4,
        as_dp: dx,
        fixed_stress_extrapolation: true,
        ..Effects::default()
    };
    let mut sim = Sim::<2>::new(p, vec![], mat, Periodic::default(), num, fx);
    let y_tip = |sim: &Sim<2>| tip.iter().map(|&i| sim.p.x[i][1]).sum::<f64>() / tip.len() as f64;
    let y0 = y_tip(&sim);
    let mut out = vec![(0.0, 0.0)];
    while sim.t < t_end {
        sim.step().unwrap();
        out.push((sim.t, y_tip(&sim) - y0));
    }
    // Fixed particles stay where they are.
    assert!(
        sim.p.x[sim.p.n_free..]
            .iter()
            .zip(&fixed)
            .all(|(a, b)| a == b)
    );
    // Thin plate in plane strain: ω² = E H² k⁴ / (12 ρ (1 − ν²)) (Gray et al. 2001 Eq. 5.2).
    let omega = (e * hh * hh * kw.powi(4) / (12.0 * rho0 * (1.0 - nu * nu))).sqrt();
    PlateRun {
        tip: out,
        period_theory: 2.0 * std::f64::consts::PI / omega,
        amp_theory: vf * c0 / omega,
    }
}

/// Period from the zero crossings (T/2 → T) and from the first maximum and minimum, the
/// two amplitudes, all checked against the theory.
fn check_plate(run: &PlateRun, label: &str) {
    let h = &run.tip;
    let crossings: Vec<f64> = (2..h.len())
        .filter(|&i| h[i - 1].1 * h[i].1 < 0.0)
        .map(|i| {
            let ((t0, y0), (t1, y1)) = (h[i - 1], h[i]);
            t0 + (t1 - t0) * y0 / (y0 - y1)
        })
        .collect();
    let (imax, imin) = {
        let half = h.iter().position(|&(t, _)| t > crossings[0]).unwrap();
        let imax = (0..half)
            .max_by(|&a, &b| h[a].1.total_cmp(&h[b].1))
            .unwrap();
        let imin = (half..h.len())
            .min_by(|&a, &b| h[a].1.total_cmp(&h[b].1))
            .unwrap();
        (imax, imin)
    };
    assert!(crossings.len() >= 2, "{label}: need two zero crossings");
    let t_cross = 2.0 * (crossings[1] - crossings[0]);
    let t_ext = 2.0 * (h[imin].0 - h[imax].0);
    let (a1, a2) = (h[imax].1, -h[imin].1);
    eprintln!(
        "T6 {label}: period {t_cross:.4} s (crossings), {t_ext:.4} s (extrema), theory {:.4} s; \
         amplitude {a1:.4} → {a2:.4} m (linear theory {:.4} m)",
        run.period_theory, run.amp_theory
    );
    for t in [t_cross, t_ext] {
        assert!(
            (t / run.period_theory - 1.0).abs() < 0.10,
            "{label}: period {t} vs {}",
            run.period_theory
        );
    }
    assert!(a2 <= 1.02 * a1, "{label}: amplitude grows {a1} → {a2}");
    assert!(a2 >= 0.8 * a1, "{label}: amplitude collapses {a1} → {a2}");
}

#[test]
fn t6_oscillating_plate_period_and_stable_amplitude() {
    // Δx = 4 mm (6 rows across H; 300 free + 204 fixed particles), V_f = 0.05 c0, to t = 0.27 s.
    let run = plate(4e-3, 0.05, 0.5, 0.27);
    check_plate(&run, "Δx = 4 mm, V_f = 0.05 c0");
}

#[test]
#[ignore = "slow: T6 at the benchmark resolution Δx = 2 mm (1100 free + 493 fixed), V_f = 0.05 and 0.01 c0, ~2 min"]
fn t6_oscillating_plate_benchmark_resolution() {
    let run = plate(2e-3, 0.05, 0.5, 0.27);
    check_plate(&run, "Δx = 2 mm, V_f = 0.05 c0");
    let run = plate(2e-3, 0.01, 0.3, 0.27);
    check_plate(&run, "Δx = 2 mm, V_f = 0.01 c0");
}
