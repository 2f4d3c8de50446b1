//! SPH-level physics tests (sph-model §5). Slow ones are `#[ignore]`d:
//! `cargo test -p dustcal-sph --release -- --ignored`.

use dustcal_sph::constitutive::von_mises;
use dustcal_sph::diagnostics as dg;
use dustcal_sph::kernel::{CubicSpline, Kernel, KernelKind};
use dustcal_sph::material::{History, Material};
use dustcal_sph::neighbors::{NeighborList, Periodic};
use dustcal_sph::scene::Scene;
use dustcal_sph::scenes::{lattice, run};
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
    // Σ_b (m_b/ρ_b) W_ab = 1 ± 1e-3 for M4 at h = 1.2Δx on a 3D lattice (sph-model §5 T1).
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
    // K = 1, μ = 0.5, ρ = 1: c_L = √(5/3) = 1.2910, c_S = 0.7071 (sph-model §5 T5).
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
#[ignore = "slow (about 1–2 min): 3D cylinder, the shipped scene resolution"]
fn t9_unconfined_plateau_3d_equals_y() {
    for (model, y) in [("A", 5200.0), ("B", 1344.0)] {
        let res = run(&unconfined_scene(3, model, 2e-4, 0.01), None).unwrap();
        let plateau = res.summary["plateau_stress_Pa"].as_f64().unwrap();
        assert!(
            (plateau / y - 1.0).abs() < 0.05,
            "{model}: plateau {plateau} vs {y}"
        );
    }
}

#[test]
#[ignore = "slow (about 1 min): colliding rubber rings, reduced resolution"]
fn t7_colliding_rings_rebound_without_fracture() {
    // Monaghan 2000 / Gray et al. 2001: K = 1, μ = 0.22, radii 3–4, speeds ±0.059, ε = 0.3, n = 4.
    let dx = 0.15;
    let mat = elastic(1.0, 0.22, 1.0);
    let mut pos = Vec::new();
    let mut vel = Vec::new();
    for s in [-1.0, 1.0] {
        let c = Vector3::new(s * 5.0, 0.0, 0.0);
        for x in lattice(
            2,
            [c[0] - 4.0, -4.0, 0.0],
            [c[0] + 4.0, 4.0, 0.0],
            dx,
            |x| {
                let r = (x - c).norm();
                (3.0..4.0).contains(&r)
            },
        ) {
            pos.push(x);
            vel.push(Vector3::new(-s * 0.059, 0.0, 0.0));
        }
    }
    let mut p = particles(&pos, 1.0, dx, 2, 1.3 * dx, mat.fresh(1.0));
    p.v = vel;
    let fx = Effects {
        artificial_stress: 0.3,
        as_n: 4,
        as_dp: dx,
        ..Effects::default()
    };
    let mut sim = Sim::<2>::new(p, vec![], mat, Periodic::default(), Numerics::default(), fx);
    let n = sim.p.len();
    let p0 = dg::momentum(&sim.p);
    while sim.t < 120.0 {
        sim.step().unwrap();
    }
    let p1 = dg::momentum(&sim.p);
    assert!((p1 - p0).norm() < 1e-10, "momentum {}", (p1 - p0).norm());
    let vl: f64 = (0..n / 2).map(|i| sim.p.v[i][0]).sum::<f64>() / (n / 2) as f64;
    assert!(vl < 0.0, "left ring must rebound: v = {vl}");
    let groups = dg::fof_masses(&sim.p, 2.6 * dx, 2, &Periodic::default());
    assert_eq!(groups.len(), 2, "rings must stay two bodies: {groups:?}");
    let _ = von_mises(&Matrix3::zeros());
    let _ = KernelKind::CubicSpline;
}
