//! Sirono-specific SPH tests (continuum.md §5): T8 confined piston, T10 simple-shear box and
//! T11 homogeneous compaction. Slow full-resolution variants are `#[ignore]`d:
//! `cargo test --release -p dustcal-sph --test sirono -- --ignored`.

use dustcal_calibration::laws;
use dustcal_sph::constitutive::von_mises;
use dustcal_sph::kernel::KernelKind;
use dustcal_sph::material::{
    KMode, Material, ShearModel, SironoParams, StrengthModel, StrengthSource, sirono_pressure,
};
use dustcal_sph::neighbors::Periodic;
use dustcal_sph::output::Series;
use dustcal_sph::runners::{lattice, run};
use dustcal_sph::scene_file::Scene;
use dustcal_sph::sim::{Effects, Numerics, Particles, Sim};
use nalgebra::{Matrix3, Vector3};

/// Column `name` of a series.
fn col(s: &Series, name: &str) -> Vec<f64> {
    let k = s
        .header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name} in {:?}", s.header));
    s.rows.iter().map(|r| r[k]).collect()
}

/// Y, Σ, K and μ of the scene material at φ (stress-free history).
fn material_at(sc: &Scene, phi: f64) -> (f64, f64, f64, f64) {
    let (mat, _) = sc.material(phi).unwrap();
    let rho = phi * mat.rho_s();
    let r = mat.eval(rho, &mat.fresh(rho));
    let sigma = match &mat {
        Material::Sirono { strengths, .. } => strengths.at(phi).sigma,
        _ => unreachable!(),
    };
    (r.yield_y, sigma, r.eos.k, r.mu)
}

// ---------------------------------------------------------------------------------------
// T8: confined (die) compaction by a piston, 2D plane strain.
// ---------------------------------------------------------------------------------------
//
// Derivation (uniaxial strain along y; ε_xx = 0 by the periodic width, ε_zz = 0 by plane
// strain, so the 2D column is exactly the 3D die):
// * Elastic: p = K ε_v with ε_v = ε_yy, and S = 2μ dev ε gives S_yy = (4/3)μ ε,
//   S_xx = S_zz = −(2/3)μ ε. The piston stress P = p − S_yy... with compression positive,
//   P = (K + 4μ/3) ε (the P-wave modulus), which is 5K/3 for μ = K/2 (continuum.md §1.3).
// * Shear yield: with S_xx = S_zz, √(3J2) = |S_yy − S_xx| = 2μ ε, so yield at ε_y = Y/(2μ),
//   where p = K ε_y = Y K/(2μ) = Y for μ = K/2 ("shear yield at p = Y"), if Y < Σ.
//   That holds at small strain with constant K. With K(ρ) = K0 (ρ/ρ_ref)^γ re-evaluated
//   continuously, p = K(ρ)(ρ/ρ0 − 1) is a secant while the deviator integrates the tangent,
//   q(ρ) = ∫ 2μ dρ/ρ = (K(ρ) − K(ρ0))/γ, so at finite ε_y the pressure at yield exceeds Y:
//   by ≈ 3 % for B (ε_y ≈ 1 %) and ≈ 11 % for A (ε_y ≈ 4 %). The test checks the exact
//   values (q(ρ_y) = Y(φ_y) solved below) and, for B, p = Y within 5 %.
// * Beyond: the radial return holds S on the yield surface with the uniaxial direction,
//   S_yy = −(2/3)Y, so P = p + 2Y/3, and once p reaches Σ(φ), P = Σ + 2Y/3 and the lateral
//   stress is P − Y. Plane strain needs no extra factor: both lateral strains vanish.

fn die_scene(model: &str, phi0: f64, phi_target: f64, speed: f64, dx: f64, h: f64) -> Scene {
    let text = format!(
        "format_version = 1\nkind = \"die-compaction\"\ndim = 2\nshear_model = \"{model}\"\n\
         [numerics]\nkernel = \"wendland-c2\"\ndx_m = {dx}\n\
         [die]\nwidth_m = 1.0e-3\nheight_m = {h}\nphi0 = {phi0}\npiston_speed_m_s = {speed}\n\
         phi_target = {phi_target}\nunload = false\nreport_phi = [0.41, 0.42]\n\
         [output]\nseries_every = 5\n"
    );
    Scene::parse(&text, "t8").unwrap()
}

/// Elastic slope and stress at first shear yield of a stress-free φ0 = 0.35 column.
fn t8_elastic_branch(model: &str, dx: f64, h: f64) {
    let phi0 = 0.35;
    let sc0 = die_scene(model, phi0, 0.36, 0.005, dx, h);
    let (y, sigma, k, mu) = material_at(&sc0, phi0);
    assert!(y < sigma, "{model}: the test needs Y < Σ");
    // Load to 2.5 ε_y at a slow piston (the elastic wave stress ρ c_L v is ≈ 4 % of Y_B).
    let eps_y = y / (2.0 * mu);
    let phi_t = phi0 / (1.0 - 2.5 * eps_y);
    let sc = die_scene(model, phi0, phi_t, 0.005, dx, h);
    let res = run(&sc, None).unwrap();
    let (eps, sax, p, q, yf) = (
        col(&res.series, "strain"),
        col(&res.series, "column_axial_stress_Pa"),
        col(&res.series, "column_pressure_Pa"),
        col(&res.series, "column_deviator_Pa"),
        col(&res.series, "yielded_fraction"),
    );
    // Least-squares slope through the origin over ε ≤ min(ε_y/2, 0.5 %): nothing has
    // yielded, and the stiffening of K(ρ) adds only ≈ 1.4 % (P ≈ (5/3)K0 ε (1 + 3.8 ε)).
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for i in 0..eps.len() {
        if eps[i] > 0.0 && eps[i] <= (0.5 * eps_y).min(0.005) {
            assert_eq!(yf[i], 0.0, "{model}: yield before ε_y/2");
            sxy += eps[i] * sax[i];
            sxx += eps[i] * eps[i];
        }
    }
    let slope = sxy / sxx;
    let want = k + 4.0 / 3.0 * mu;
    assert!(
        (want / (5.0 / 3.0 * k) - 1.0).abs() < 1e-12,
        "μ = K/2 makes K + 4μ/3 = 5K/3"
    );
    eprintln!("T8 {model}: elastic slope {slope:.4e} Pa vs 5K/3 = {want:.4e} Pa");
    assert!(
        (slope / want - 1.0).abs() < 0.05,
        "{model}: elastic slope {slope:.4e} vs 5K/3 = {want:.4e}"
    );
    // Exact first yield of the uniform column: q(ρ) = (K(ρ) − K(ρ0))/γ meets Y(ρ/ρ_s).
    let (mat, _) = sc.material(phi0).unwrap();
    let Material::Sirono { par, strengths } = &mat else {
        unreachable!()
    };
    let rho0 = phi0 * par.rho_s;
    let q_of = |rho: f64| (par.k_of_rho(rho) - par.k_of_rho(rho0)) / par.gamma_k;
    let y_of = |rho: f64| strengths.at(rho / par.rho_s).yield_y;
    let (mut lo, mut hi) = (rho0, 1.5 * rho0);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if q_of(mid) < y_of(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let rho_y = 0.5 * (lo + hi);
    let fresh = par.fresh(rho0);
    let st = strengths.at(rho_y / par.rho_s);
    let p_y = sirono_pressure(par, rho_y, &fresh, st.sigma, st.tensile).p;
    // Measured first yield: the column pressure when half of the particles sit on the yield
    // surface.
    let i = (0..eps.len())
        .find(|&i| yf[i] >= 0.5)
        .expect("the column must yield");
    eprintln!(
        "T8 {model}: half yielded at ε = {:.4} (exact ε_y = {:.4}), p = {:.1} Pa, exact p_y = {p_y:.1} Pa, Y(φ0) = {y:.1} Pa, p/Y = {:.3}",
        eps[i],
        1.0 - rho0 / rho_y,
        p[i],
        p[i] / y
    );
    assert!(
        (p[i] / p_y - 1.0).abs() < 0.05,
        "{model}: p at yield {} vs exact {p_y}",
        p[i]
    );
    // The small-strain statement "yield at p = Y", with Y at the filling factor of yield.
    let y_y = y_of(rho_y);
    eprintln!("T8 {model}: p at yield / Y(φ_y) = {:.3}", p[i] / y_y);
    if model == "B" {
        assert!(
            (p[i] / y_y - 1.0).abs() < 0.05,
            "{model}: p at yield {} vs Y(φ_y) {y_y}",
            p[i]
        );
    }
    // After yield the column deviator σ_xx − σ_yy sits on Y(φ).
    let phi = col(&res.series, "mean_phi");
    let last = eps.len() - 1;
    let y_last = strengths.at(phi[last]).yield_y;
    assert!(
        (q[last] / y_last - 1.0).abs() < 0.03,
        "{model}: deviator {} vs Y {y_last}",
        q[last]
    );
}

/// Piston stress on the compaction branch, P = Σ + 2Y/3.
fn t8_compaction_branch(model: &str, dx: f64, h: f64, speed: f64) -> Vec<(f64, f64, f64)> {
    let sc = die_scene(model, 0.35, 0.425, speed, dx, h);
    let res = run(&sc, None).unwrap();
    let mut out = Vec::new();
    for phi in [0.41, 0.42] {
        let got = res.summary[&format!("piston_stress_Pa_at_phi_{phi}")]
            .as_f64()
            .unwrap();
        let (y, sigma, _, _) = material_at(&sc, phi);
        let want = sigma + 2.0 / 3.0 * y;
        eprintln!(
            "T8 {model}: φ = {phi}: P = {got:.0} Pa, Σ + 2Y/3 = {want:.0} Pa ({:+.2} %), Σ alone {sigma:.0}",
            100.0 * (got / want - 1.0)
        );
        assert!(
            (got / want - 1.0).abs() < 0.05,
            "{model}: φ = {phi}: P = {got} vs Σ + 2Y/3 = {want}"
        );
        let lateral = res.summary[&format!("lateral_stress_Pa_at_phi_{phi}")]
            .as_f64()
            .unwrap();
        out.push((phi, got, lateral));
    }
    out
}

#[test]
fn t8_confined_piston_elastic_slope_and_yield_at_p_equal_y() {
    // 1 mm × 1 mm column, Δx = 0.1 mm (100 particles); B: Y = 1344 Pa, A: Y = 5200 Pa, both < Σ.
    for model in ["B", "A"] {
        t8_elastic_branch(model, 1e-4, 1e-3);
    }
}

#[test]
fn t8_confined_piston_plateau_sigma_plus_two_thirds_y() {
    // φ 0.35 → 0.425 at 0.02 m/s; A and B differ by 2(Y_A − Y_B)/3 ≈ 15 % of P at φ = 0.42,
    // three times the tolerance, so the test tells the shear models apart.
    for model in ["A", "B"] {
        t8_compaction_branch(model, 1e-4, 1e-3, 0.02);
    }
}

#[test]
#[ignore = "slow: T8 at the S1 column size (1 × 4 mm, 400 particles), A and B, ~3 min"]
fn t8_confined_piston_full_column() {
    for model in ["A", "B"] {
        t8_elastic_branch(model, 1e-4, 4e-3);
        t8_compaction_branch(model, 1e-4, 4e-3, 0.05);
    }
}

// ---------------------------------------------------------------------------------------
// T10: simple-shear box.
// ---------------------------------------------------------------------------------------
//
// Convention (docs/sph.md, "Shear models"): the MD strength S_MD is the peak tangential
// traction of a constant-volume simple-shear test. Under von Mises a simple-shear (pure
// shear) plateau is τ = k = Y/√3. So the crate's model C (Y = √3 S_MD, called "mapping B"
// in continuum.md §1.5) returns τ = S_MD exactly, model B (Y = S_MD, the literal plug-in) returns
// S_MD/√3, and model A returns S_SPH/√3.

fn shear_scene(model: &str, dx: f64, h: f64, w: f64) -> Scene {
    let mut sc = Scene::read(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenes/simple-shear.toml"
    )))
    .unwrap();
    sc.shear_model = model.into();
    sc.numerics.dx_m = dx;
    let s = sc.shear.as_mut().unwrap();
    s.height_m = h;
    s.width_m = w;
    sc.validate().unwrap();
    sc
}

fn t10_box(model: &str, dx: f64, h: f64, w: f64) -> (f64, f64) {
    let sc = shear_scene(model, dx, h, w);
    let res = run(&sc, None).unwrap();
    let s = &res.summary;
    let tau = s["plateau_shear_stress_Pa"].as_f64().unwrap();
    let tau_wall = s["plateau_wall_shear_stress_Pa"].as_f64().unwrap();
    let phi = s["phi_final_mean"].as_f64().unwrap();
    let (y, _, _, mu) = material_at(&sc, 0.35);
    let want = y / 3f64.sqrt();
    eprintln!(
        "T10 {model}: plateau τ = {tau:.1} Pa (wall traction {tau_wall:.1}), Y/√3 = {want:.1} Pa ({:+.2} %), φ_end = {phi:.5}",
        100.0 * (tau / want - 1.0)
    );
    assert!(
        (tau / want - 1.0).abs() < 0.05,
        "{model}: τ = {tau} vs Y/√3 = {want}"
    );
    assert!(
        (tau_wall / want - 1.0).abs() < 0.10,
        "{model}: wall traction {tau_wall} vs {want}"
    );
    // Constant volume: no compaction, φ moves only by the continuity-sum error.
    assert!((phi / 0.35 - 1.0).abs() < 2e-3, "{model}: φ = {phi}");
    // Elastic part: τ = μγ (μ = K/2) below half the yield strain.
    let (g, t) = (
        col(&res.series, "shear_strain"),
        col(&res.series, "gauge_shear_stress_Pa"),
    );
    let gy = want / mu;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for i in 0..g.len() {
        if g[i] <= 0.5 * gy {
            sxy += g[i] * t[i];
            sxx += g[i] * g[i];
        }
    }
    let slope = sxy / sxx;
    assert!(
        (slope / mu - 1.0).abs() < 0.05,
        "{model}: elastic τ/γ = {slope} vs μ = {mu}"
    );
    (tau, want)
}

#[test]
fn t10_simple_shear_plateau_is_y_over_sqrt3_and_model_c_returns_s_md() {
    // 0.6 mm periodic × 1 mm gap, Δx = 0.1 mm (60 particles), γ̇ = 20 /s to γ = 0.1.
    let s_md = laws::shear_md_pa(0.35);
    assert!((s_md - 1344.0).abs() < 2.0);
    let (tau_c, _) = t10_box("C", 1e-4, 1e-3, 6e-4);
    assert!(
        (tau_c / s_md - 1.0).abs() < 0.05,
        "model C must return S_MD: {tau_c} vs {s_md}"
    );
    let (tau_b, _) = t10_box("B", 1e-4, 1e-3, 6e-4);
    assert!(
        (tau_b * 3f64.sqrt() / s_md - 1.0).abs() < 0.05,
        "model B returns S_MD/√3: {tau_b}"
    );
    let (tau_a, _) = t10_box("A", 1e-4, 1e-3, 6e-4);
    let s_sph = laws::shear_sph_pa(0.35);
    assert!((tau_a * 3f64.sqrt() / s_sph - 1.0).abs() < 0.05);
}

#[test]
#[ignore = "slow: T10 at the shipped scene size (1 × 2 mm, 200 particles), ~40 s"]
fn t10_simple_shear_shipped_scene() {
    for model in ["A", "B", "C"] {
        t10_box(model, 1e-4, 2e-3, 1e-3);
    }
}

// ---------------------------------------------------------------------------------------
// T11: homogeneous compaction of a periodic box.
// ---------------------------------------------------------------------------------------

fn sirono_b() -> Material {
    Material::Sirono {
        par: SironoParams {
            rho_s: 2000.0,
            k0_pa: 4.5e3,
            phi_ref: 0.15,
            gamma_k: 4.0,
            k_floor_pa: 2000.0,
            k_mode: KMode::Continuous,
        },
        strengths: Box::new(StrengthModel {
            source: StrengthSource::Published,
            model: ShearModel::B,
            sigma_cap_pa: 1e7,
        }),
    }
}

/// A periodic 2D box of side `l` compacted by v = −ε̇ (x − lo) in x and y: the box shrinks
/// with it (dL/dt = −ε̇ L0) and every particle keeps its initial velocity (no net force on
/// a uniform periodic state), so the motion is affine, x(t) = x0 (1 − ε̇ t), with
/// ∇v = −ε̇/(1 − ε̇ t) diag(1, 1, 0).
fn compaction_box(correction: bool, edot: f64, phi0: f64) -> Sim<2> {
    let dx = 1e-4;
    let l = 1.2e-3;
    let mat = sirono_b();
    let rho = phi0 * 2000.0;
    let pos = lattice(2, [0.0; 3], [l, l, 0.0], dx, |_| true);
    let mut p = Particles::default();
    for x in &pos {
        p.push(
            *x,
            -edot * Vector3::new(x[0], x[1], 0.0),
            rho * dx * dx,
            rho,
            1.3 * dx,
            mat.fresh(rho),
        );
    }
    p.n_free = p.len();
    let per = Periodic {
        on: [true, true, false],
        lo: [0.0; 3],
        len: [l, l, 0.0],
        rate: [-edot * l, -edot * l, 0.0],
    };
    // Wendland C2: M4 pairs once the compacted spacing falls to ≈ 2h/3 (continuum.md §4.4).
    let num = Numerics {
        kernel: KernelKind::WendlandC2,
        av_alpha: 0.0,
        av_beta: 0.0,
        ..Numerics::default()
    };
    let fx = Effects {
        correction,
        ..Effects::default()
    };
    Sim::<2>::new(p, vec![], mat, per, num, fx)
}

#[test]
fn t11_homogeneous_compaction_gradient_and_state_machine_path() {
    let edot = 20.0; // 1/s
    let phi0 = 0.35;
    let g_at = |t: f64| -edot / (1.0 - edot * t);
    // (a) ∇v: with the correction matrix the SPH gradient equals the imposed one to round-off
    // (the image velocities v_b + n dL/dt make the field affine across the periodic seam);
    // without it, a square lattice at h = 1.3Δx gives ∇v = G·M with M = m I, m − 1 the
    // lattice-sum error of the kernel.
    for corr in [true, false] {
        let mut sim = compaction_box(corr, edot, phi0);
        let mut worst: f64 = 0.0;
        for step in 0..60 {
            if step % 20 == 0 {
                let t = sim.t;
                let g = Matrix3::from_diagonal(&Vector3::new(g_at(t), g_at(t), 0.0));
                for d in sim.evaluate() {
                    worst = worst.max((d.grad_v - g).norm() / g.norm());
                }
            }
            sim.step().unwrap();
        }
        eprintln!("T11: max |∇v − G|/|G| = {worst:.3e} (correction {corr})");
        if corr {
            assert!(worst < 1e-12, "corrected ∇v error {worst}");
        } else {
            assert!(worst > 1e-3 && worst < 5e-2, "uncorrected ∇v error {worst}");
        }
    }

    // (b) p follows the T2 state machine: drive sirono_pressure directly with the same
    // density increments (each committed step) and compare p and the history bit for bit;
    // compare ρ with the imposed ρ0 L0²/L² (continuity is uncorrected, so it carries the
    // lattice-sum error m − 1 of part (a)).
    let mut sim = compaction_box(true, edot, phi0);
    let mat = sim.material.clone();
    let Material::Sirono { par, strengths } = &mat else {
        unreachable!()
    };
    let rho0 = phi0 * par.rho_s;
    let mut h = par.fresh(rho0);
    let (mut compaction_steps, mut worst_rho): (usize, f64) = (0, 0.0);
    let mut worst_uniform: f64 = 0.0;
    let mut yielded_shear = false;
    let l0 = 1.2e-3;
    let mut last_p = 0.0;
    // Load to φ ≈ 0.45 (past the onset of compaction at φ ≈ 0.39).
    while sim.p.rho[0] < 0.45 * par.rho_s {
        sim.step().unwrap();
        let rho = sim.p.rho[0];
        // All particles see the same neighbourhood: the state stays uniform (round-off
        // only: the summation order differs between particles).
        for i in 1..sim.p.len() {
            worst_uniform = worst_uniform.max((sim.p.rho[i] / rho - 1.0).abs());
        }
        let st = strengths.at(rho / par.rho_s);
        let r = sirono_pressure(par, rho, &h, st.sigma, st.tensile);
        h = r.hist;
        assert_eq!(sim.p.p[0].to_bits(), r.p.to_bits(), "p at t = {}", sim.t);
        assert_eq!(sim.p.hist[0], r.hist);
        if r.branch == dustcal_sph::material::Branch::Compaction {
            compaction_steps += 1;
            assert_eq!(sim.p.p[0], st.sigma, "on Σ");
        }
        let l = sim.per.len[0];
        let rho_exact = rho0 * (l0 / l).powi(2);
        worst_rho = worst_rho.max((rho / rho_exact - 1.0).abs());
        yielded_shear |= von_mises(&sim.p.s[0]) >= 0.999 * sim.p.yield_y[0];
        last_p = sim.p.p[0];
    }
    eprintln!(
        "T11: {} steps, {compaction_steps} on the Σ branch, p_end = {last_p:.0} Pa, max |ρ/ρ_exact − 1| = {worst_rho:.2e}",
        sim.steps
    );
    eprintln!("T11: largest density spread between particles {worst_uniform:.2e}");
    assert!(worst_uniform < 1e-10, "uniform state {worst_uniform}");
    assert!(compaction_steps > 100, "the path must reach Σ");
    assert!(
        yielded_shear,
        "S_zz grows under biaxial plane strain: shear yield"
    );
    assert!(worst_rho < 5e-3, "continuity error {worst_rho}");
    // Unload (reverse the box) until p = 0: φ_res = ρ'_0/ρ_s of the last plastic point,
    // ρ'_0 = ρ_c⁺/(1 + Σ/K) (T2).
    let rho_c = sim.p.hist[0].rho_cp;
    let st = strengths.at(rho_c / par.rho_s);
    let phi_res_want = rho_c / (1.0 + st.sigma / par.k_of_rho(rho_c)) / par.rho_s;
    let l_now = sim.per.len[0];
    for i in 0..sim.p.len() {
        sim.p.v[i] = -sim.p.v[i];
    }
    sim.per.rate = [edot * l0, edot * l0, 0.0];
    let mut prev = (sim.p.rho[0], sim.p.p[0]);
    let phi_res = loop {
        sim.step().unwrap();
        let (rho, p) = (sim.p.rho[0], sim.p.p[0]);
        let st = strengths.at(rho / par.rho_s);
        let r = sirono_pressure(par, rho, &h, st.sigma, st.tensile);
        h = r.hist;
        assert_eq!(p.to_bits(), r.p.to_bits());
        assert_eq!(sim.p.hist[0].rho_cp, rho_c, "unloading leaves ρ_c⁺ alone");
        if p <= 0.0 {
            // Linear interpolation to p = 0.
            let t = prev.1 / (prev.1 - p);
            break (prev.0 + t * (rho - prev.0)) / par.rho_s;
        }
        prev = (rho, p);
        assert!(sim.per.len[0] < 1.5 * l_now);
    };
    eprintln!("T11: φ_res = {phi_res:.5} vs ρ_c⁺/(1 + Σ/K)/ρ_s = {phi_res_want:.5}");
    assert!((phi_res / phi_res_want - 1.0).abs() < 1e-4);
}

#[test]
fn shrinking_periodic_box_stops_with_a_named_error() {
    // A deforming box that collapses below two search radii must stop with PeriodTooShort,
    // not produce ambiguous minimum images. The 1.2 mm box reaches two search radii
    // (2 · 2.2 h = 0.572 mm) at L0/L = 2.1, i.e. φ = 2.1² φ0: from φ0 = 0.2 that is
    // φ = 0.88, still physical.
    let mut sim = compaction_box(false, 2000.0, 0.2);
    let err = loop {
        match sim.step() {
            Ok(_) => assert!(sim.t < 1.0, "no error"),
            Err(e) => break e,
        }
    };
    let msg = err.to_string();
    assert!(
        matches!(err, dustcal_sph::SphError::PeriodTooShort { .. }),
        "{msg}"
    );
    assert!(
        msg.contains("periodic axis") && msg.contains("widen"),
        "{msg}"
    );
    // From φ0 = 0.35 the collapse passes φ = 1 first (at L0/L = 1.69): the density
    // watchdog stops it there.
    let mut sim = compaction_box(false, 2000.0, 0.35);
    let err = loop {
        match sim.step() {
            Ok(_) => assert!(sim.t < 1.0, "no error"),
            Err(e) => break e,
        }
    };
    match err {
        dustcal_sph::SphError::Density { phi, .. } => {
            assert!(phi > 1.0 && phi < 1.01, "{err}")
        }
        e => panic!("φ0 = 0.35: {e}"),
    }
}

#[test]
fn new_boundaries_are_bitwise_deterministic_on_one_and_two_threads() {
    // No-slip driven plates with artificial stress (T10 box) and a deforming periodic box.
    let run_with = |n: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
            .install(|| {
                let mut sc = shear_scene("C", 1e-4, 1e-3, 6e-4);
                sc.shear.as_mut().unwrap().strain_end = 0.01;
                sc.shear.as_mut().unwrap().plateau_from_strain = 0.005;
                let r = run(&sc, None).unwrap();
                let mut sim = compaction_box(true, 20.0, 0.35);
                for _ in 0..200 {
                    sim.step().unwrap();
                }
                // A clamped elastic strip: fixed particles with extrapolated stress.
                let mat = Material::Elastic {
                    rho0: 1.0,
                    k: 1.0,
                    mu: 0.4,
                    yield_y: f64::INFINITY,
                };
                let dx = 0.1;
                let pos = lattice(2, [0.0; 3], [2.0, 0.6, 0.0], dx, |_| true);
                let mut p = Particles::default();
                for fixed in [false, true] {
                    for x in pos.iter().filter(|x| (x[0] < 0.3) == fixed) {
                        let v = if fixed { 0.0 } else { 0.01 * x[0] };
                        p.push(
                            *x,
                            Vector3::new(0.0, v, 0.0),
                            dx * dx,
                            1.0,
                            0.13,
                            mat.fresh(1.0),
                        );
                    }
                    if !fixed {
                        p.n_free = p.len();
                    }
                }
                let fx = Effects {
                    artificial_stress: 0.3,
                    as_n: 4,
                    as_dp: dx,
                    fixed_stress_extrapolation: true,
                    ..Effects::default()
                };
                let mut strip =
                    Sim::<2>::new(p, vec![], mat, Periodic::default(), Numerics::default(), fx);
                for _ in 0..150 {
                    strip.step().unwrap();
                }
                let mut x = sim.p.x;
                x.extend_from_slice(&strip.p.x);
                let mut st = sim.p.s;
                st.extend_from_slice(&strip.p.s);
                (r.series.rows, x, st)
            })
    };
    let (a, b) = (run_with(1), run_with(2));
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for (x, y) in a.0.iter().zip(&b.0) {
        assert_eq!(bits(x), bits(y));
    }
    for (x, y) in a.1.iter().zip(&b.1) {
        assert_eq!(bits(x.as_slice()), bits(y.as_slice()));
    }
    for (x, y) in a.2.iter().zip(&b.2) {
        assert_eq!(bits(x.as_slice()), bits(y.as_slice()));
    }
}
