//! Hard cases of the porous SPH solver (continuum.md §4): Σ at φ → φ₁ and
//! φ → φ₂, tension with and without artificial stress, Courant numbers pushed to
//! instability, the compaction freeze, the density watchdog (0 < φ ≤ 1), the physics of
//! the wall-impact scene, and effects switched off against effects at zero strength.
//! Each asserts an invariant. Heavy variants are
//! `#[ignore]`d and named `hard_…`:
//!
//! ```text
//! cargo test --release -p dustcal-sph --test hard_cases -- --ignored
//! ```
//!
//! Set `HARD_CASES_VERBOSE=1` to print the measured numbers (see `docs/hard-cases.md`).

use dustcal_calibration::laws;
use dustcal_sph::diagnostics as dg;
use dustcal_sph::error::SphError;
use dustcal_sph::material::{
    Branch, History, KMode, Material, ShearModel, SironoParams, StrengthModel, StrengthSource,
    sirono_pressure,
};
use dustcal_sph::neighbors::Periodic;
use dustcal_sph::runners::{lattice, run};
use dustcal_sph::scene_file::Scene;
use dustcal_sph::sim::{Effects, Numerics, Particles, Sim};
use nalgebra::Vector3;

fn verbose() -> bool {
    std::env::var_os("HARD_CASES_VERBOSE").is_some()
}

macro_rules! report {
    ($($t:tt)*) => {
        if verbose() {
            eprintln!($($t)*);
        }
    };
}

const RHO_S: f64 = 2000.0;

fn sirono_par(k_mode: KMode) -> SironoParams {
    SironoParams {
        rho_s: RHO_S,
        k0_pa: 4.5e3,
        phi_ref: 0.15,
        gamma_k: 4.0,
        k_floor_pa: 0.0,
        k_mode,
    }
}

fn published(model: ShearModel) -> StrengthModel {
    StrengthModel {
        source: StrengthSource::Published,
        model,
        sigma_cap_pa: 1e7,
    }
}

fn sirono(model: ShearModel, k_mode: KMode) -> Material {
    Material::Sirono {
        par: sirono_par(k_mode),
        strengths: Box::new(published(model)),
    }
}

/// φ values crowding φ₁ = 0.12 and φ₂ = 0.58 from both sides, plus the far ends.
fn phi_grid() -> Vec<f64> {
    let mut v = vec![
        0.0, 1e-300, 1e-12, 0.01, 0.05, 0.1, 0.3, 0.45, 0.5, 0.55, 0.57,
    ];
    for k in 1..=15 {
        let e = 10f64.powi(-k);
        v.extend([
            laws::PHI_1 - e,
            laws::PHI_1 + e,
            laws::PHI_2 - e,
            laws::PHI_2 + e,
        ]);
    }
    v.extend([laws::PHI_1, laws::PHI_2, 0.125, 0.6, 0.74, 0.9, 1.0, 1.5]);
    v.sort_by(f64::total_cmp);
    v
}

// ---------------------------------------------------------------------------------------
// Σ at φ → φ₁ and φ → φ₂.

#[test]
fn strengths_near_phi1_and_phi2_are_finite_clamped_and_monotone() {
    for model in ShearModel::ALL {
        let st = published(model);
        let mut last_sigma = 0.0;
        for phi in phi_grid() {
            let s = st.at(phi);
            assert!(
                s.sigma.is_finite() && s.sigma >= 0.0 && s.sigma <= st.sigma_cap_pa,
                "{model:?} φ = {phi}: Σ = {}",
                s.sigma
            );
            assert!(
                s.tensile.is_finite() && s.tensile >= 0.0,
                "{model:?} φ = {phi}: T = {}",
                s.tensile
            );
            assert!(
                s.yield_y.is_finite() && s.yield_y >= 0.0,
                "{model:?} φ = {phi}: Y = {}",
                s.yield_y
            );
            assert!(
                s.sigma >= last_sigma,
                "{model:?}: Σ falls at φ = {phi}: {} < {last_sigma}",
                s.sigma
            );
            last_sigma = s.sigma;
            if phi >= laws::PHI_2 {
                assert_eq!(
                    s.sigma, st.sigma_cap_pa,
                    "{model:?} φ = {phi}: Σ not capped"
                );
            }
        }
    }
    // Below φ₁ the raw Güttler law is NaN; the clamped law stays at its floor value.
    assert!(laws::guttler_pa(0.1, 13e3, 0.58, laws::PHI_1, laws::PHI_2).is_nan());
    let floor = laws::sigma_sph_pa(0.0);
    assert!(floor > 0.0 && floor == laws::sigma_sph_pa(laws::PHI_1 - 1e-3));
    report!(
        "Σ(0) = {floor} Pa, Σ(φ₂ − 1e-6) = {} Pa",
        laws::sigma_sph_pa(laws::PHI_2 - 1e-6)
    );
}

#[test]
fn sirono_pressure_and_sound_speed_near_phi1_and_phi2_are_finite_and_elastic() {
    for k_mode in [KMode::Frozen, KMode::Continuous] {
        for model in ShearModel::ALL {
            let mat = sirono(model, k_mode);
            let par = sirono_par(k_mode);
            for h0 in [0.15, 0.3, 0.5] {
                let h = par.fresh(h0 * RHO_S);
                for phi in phi_grid().into_iter().filter(|&p| p > 0.0) {
                    let rho = phi * RHO_S;
                    let r = mat.eval(rho, &h);
                    let st = published(model).at(phi);
                    assert!(
                        r.p.is_finite() && r.c.is_finite() && r.mu.is_finite(),
                        "φ = {phi}: {r:?}"
                    );
                    assert!(
                        r.p <= st.sigma * (1.0 + 1e-12) && r.p >= -st.tensile * (1.0 + 1e-12),
                        "{k_mode:?} {model:?} φ = {phi}: p = {} outside [−T, Σ]",
                        r.p
                    );
                    // The signal speed is the elastic c_L = √(5K/3ρ), never Σ-based
                    // (continuum.md §4.1): at most ≈ 38 m/s up to φ₂ for K0 = 4.5 kPa.
                    let c_l = (5.0 / 3.0 * r.eos.k / rho).sqrt();
                    assert!((r.c - c_l).abs() <= 1e-12 * c_l, "φ = {phi}: c = {}", r.c);
                    // (Only where K is K(ρ): a history yielded at a denser φ keeps its stiffer K.)
                    if phi <= laws::PHI_2 && r.eos.k <= par.k_of_rho(rho) * (1.0 + 1e-12) {
                        assert!(r.c < 40.0, "φ = {phi}: c = {} m/s", r.c);
                    }
                }
            }
        }
    }
}

/// A die compaction in a periodic column from φ = 0.5 to 0.575, just below φ₂, and
/// back: every summary number is finite and the residual φ does not exceed the maximum.
#[test]
fn die_compaction_up_to_just_below_phi2_stays_finite() {
    let text = "format_version = 1\nkind = \"die-compaction\"\ndim = 2\nshear_model = \"A\"\n\
        [material]\nk0_check = \"off\"\n[numerics]\nkernel = \"wendland-c2\"\ndx_m = 1.0e-4\n\
        [die]\nwidth_m = 8.0e-4\nheight_m = 1.2e-3\nphi0 = 0.5\npiston_speed_m_s = 0.05\n\
        phi_target = 0.575\nunload = true\nreport_phi = [0.55, 0.57]\n[output]\nseries_every = 50\n";
    let sc = Scene::parse(text, "die-near-phi2").unwrap();
    let res = run(&sc, None).unwrap();
    report!("die near φ₂: {:?}", res.summary);
    for (k, v) in &res.summary {
        if let Some(x) = v.as_f64() {
            assert!(x.is_finite(), "{k} = {x}");
        }
    }
    let max = res.summary["phi_max_reached"].as_f64().unwrap();
    assert!((0.575..laws::PHI_2).contains(&max), "φ_max = {max}");
    if let Some(r) = res.summary.get("residual_phi").and_then(|v| v.as_f64()) {
        assert!(r <= max, "residual {r} above the maximum {max}");
    }
}

// ---------------------------------------------------------------------------------------
// Tension with and without artificial stress.

fn particles(pos: &[Vector3<f64>], rho: f64, dx: f64, h: f64, hist: History) -> Particles {
    let mut p = Particles::default();
    for x in pos {
        p.push(*x, Vector3::zeros(), rho * dx * dx, rho, h, hist);
    }
    p.n_free = p.len();
    p
}

#[derive(Debug, Default)]
#[allow(dead_code)] // fields are read through Debug in the reports
struct TensionReport {
    artificial_stress: f64,
    steps: u64,
    strain: f64,
    yielded_in_tension: usize,
    min_p_over_t: f64,
    min_pair_distance_over_dx: f64,
    momentum_drift_rel: f64,
}

/// A free 2D Sirono block (φ = 0.35, model A) stretched along x by an initial velocity
/// field v_x = ε̇ (x − x_c). Every step: finite state, −T(φ) ≤ p ≤ Σ(φ), momentum kept.
fn stretch(eps_as: f64, strain_end: f64) -> TensionReport {
    let dx = 1e-4;
    let phi = 0.35;
    let mat = sirono(ShearModel::A, KMode::Continuous);
    let pos = lattice(2, [0.0; 3], [20.0 * dx, 20.0 * dx, 0.0], dx, |_| true);
    let rho = phi * RHO_S;
    let mut p = particles(&pos, rho, dx, 1.3 * dx, mat.fresh(rho));
    let xc = 10.0 * dx;
    let rate = 2000.0;
    for i in 0..p.len() {
        p.v[i] = Vector3::new(rate * (p.x[i][0] - xc), 0.0, 0.0);
    }
    let fx = Effects {
        artificial_stress: eps_as,
        as_n: 4,
        as_dp: dx,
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
    let p0 = dg::momentum(&sim.p);
    let pscale: f64 = (0..sim.p.len())
        .map(|i| sim.p.m[i] * sim.p.v[i].norm())
        .sum();
    let st = published(ShearModel::A);
    let mut rep = TensionReport {
        artificial_stress: eps_as,
        min_p_over_t: f64::INFINITY,
        ..Default::default()
    };
    while sim.t * rate < strain_end {
        sim.step().unwrap_or_else(|e| panic!("AS {eps_as}: {e}"));
        for i in 0..sim.p.len() {
            let (x, v, r, pr) = (sim.p.x[i], sim.p.v[i], sim.p.rho[i], sim.p.p[i]);
            assert!(
                x.iter().chain(v.iter()).all(|c| c.is_finite()) && r.is_finite() && pr.is_finite(),
                "AS {eps_as}: particle {i} not finite at step {}",
                sim.steps
            );
            let s = st.at(r / RHO_S);
            assert!(
                pr >= -s.tensile * (1.0 + 1e-9) && pr <= s.sigma * (1.0 + 1e-9),
                "AS {eps_as}: step {}: p = {pr} outside [−T, Σ] = [{}, {}]",
                sim.steps,
                -s.tensile,
                s.sigma
            );
            rep.min_p_over_t = rep.min_p_over_t.min(pr / s.tensile);
        }
    }
    rep.steps = sim.steps;
    rep.strain = sim.t * rate;
    rep.yielded_in_tension = sim.p.hist.iter().filter(|h| h.rho_cm < rho).count();
    rep.momentum_drift_rel = (dg::momentum(&sim.p) - p0).norm() / pscale;
    let mut dmin = f64::INFINITY;
    for i in 0..sim.p.len() {
        for j in i + 1..sim.p.len() {
            dmin = dmin.min((sim.p.x[i] - sim.p.x[j]).norm());
        }
    }
    rep.min_pair_distance_over_dx = dmin / dx;
    rep
}

#[test]
fn tension_keeps_p_above_minus_t_with_and_without_artificial_stress() {
    for eps in [0.0, 0.3] {
        let r = stretch(eps, 0.15);
        report!("tension: {r:?}");
        assert!(r.yielded_in_tension > 0, "no tensile yield: {r:?}");
        assert!(r.min_p_over_t < -0.99, "p never reached −T: {r:?}");
        assert!(r.momentum_drift_rel < 1e-10, "{r:?}");
        // Tensile yield caps the tension at −T, so the block keeps its spacing (0.97 Δx
        // measured with and without ε); pairing under unbounded tension is tested on the
        // elastic lattice of `tensile_instability_pairs_particles_without_artificial_stress_only`.
        assert!(
            r.min_pair_distance_over_dx > 0.9,
            "particles clumped: {r:?}"
        );
    }
}

#[test]
#[ignore = "heavy variant (a few s): stretched to 60 % strain"]
fn hard_tension_to_large_strain() {
    for eps in [0.0, 0.3] {
        let r = stretch(eps, 0.6);
        report!("tension 60 %: {r:?}");
        assert!(r.momentum_drift_rel < 1e-9, "{r:?}");
    }
}

// ---------------------------------------------------------------------------------------
// Courant number pushed up to instability.

/// Two elastic disks colliding (K = 1, μ = 0.5, ρ = 1) with the given numerics.
fn collision(num: Numerics) -> Sim<2> {
    let (dx, r, gap, v) = (0.05, 0.4, 0.15, 0.2);
    let mat = Material::Elastic {
        rho0: 1.0,
        k: 1.0,
        mu: 0.5,
        yield_y: f64::INFINITY,
    };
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
    let mut p = particles(&pos, 1.0, dx, 1.3 * dx, mat.fresh(1.0));
    p.v = vel;
    Sim::<2>::new(p, vec![], mat, Periodic::default(), num, Effects::default())
}

fn state_finite(sim: &Sim<2>) -> bool {
    (0..sim.p.len()).all(|i| {
        sim.p.x[i]
            .iter()
            .chain(sim.p.v[i].iter())
            .all(|c| c.is_finite())
            && sim.p.rho[i].is_finite()
            && sim.p.s[i].iter().all(|c| c.is_finite())
    })
}

#[derive(Debug)]
#[allow(dead_code)] // fields are read through Debug in the reports
enum CourantOutcome {
    /// Ran all steps; energy relative to the start.
    Bounded { energy_ratio: f64 },
    /// Stopped with the time-step error.
    Stopped { step: u64, message: String },
}

/// Steps until `t_end`, requiring every Ok step to leave a finite state with bounded
/// energy, or a clear time-step error.
fn push_courant(num: Numerics, t_end: f64, max_steps: u64) -> CourantOutcome {
    let mut sim = collision(num);
    let e = |sim: &Sim<2>| {
        let en = dg::energies(&sim.p);
        en.kinetic + en.internal
    };
    let e0 = e(&sim);
    while sim.t < t_end && sim.steps < max_steps {
        match sim.step() {
            Ok(_) => {
                assert!(
                    state_finite(&sim),
                    "cfl {} dt_fixed {:?}: step {} returned Ok with a non-finite state",
                    num.cfl,
                    num.dt_fixed,
                    sim.steps
                );
                let ratio = e(&sim) / e0;
                assert!(
                    ratio < 1e3,
                    "cfl {} dt_fixed {:?}: energy ×{ratio:e} at step {} and no error",
                    num.cfl,
                    num.dt_fixed,
                    sim.steps
                );
            }
            Err(
                err @ (SphError::TimeStep { .. }
                | SphError::NonFinite { .. }
                | SphError::FixedDtUnstable { .. }),
            ) => {
                let message = err.to_string();
                assert!(
                    message.contains("unstable")
                        && (message.contains("cfl") || message.contains("dt_fixed")),
                    "{message}"
                );
                return CourantOutcome::Stopped {
                    step: sim.steps,
                    message,
                };
            }
            Err(err) => panic!("unexpected error {err}"),
        }
    }
    CourantOutcome::Bounded {
        energy_ratio: e(&sim) / e0,
    }
}

/// Up to the Courant limit the adaptive step keeps the colliding disks' energy (measured
/// |E/E₀ − 1| = 2.9e-5 at cfl 0.3 and 6.8e-4 at cfl 1: bounds 10× and 5×); above it the
/// first step stops with an error naming `numerics.cfl`, before anything is integrated.
#[test]
fn courant_number_up_to_the_limit_keeps_energy_and_above_it_stops() {
    for (cfl, bound) in [(0.3, 3e-4), (1.0, 3.5e-3)] {
        let num = Numerics {
            cfl,
            ..Numerics::default()
        };
        let o = push_courant(num, 3.0, 3000);
        report!("cfl {cfl}: {o:?}");
        match o {
            CourantOutcome::Bounded { energy_ratio } => assert!(
                (energy_ratio - 1.0).abs() < bound,
                "cfl {cfl}: energy ratio {energy_ratio}"
            ),
            CourantOutcome::Stopped { message, .. } => panic!("cfl {cfl}: stopped: {message}"),
        }
    }
    for cfl in [1.5, 3.0, 100.0] {
        let mut sim = collision(Numerics {
            cfl,
            ..Numerics::default()
        });
        match sim.step() {
            Err(e @ SphError::CourantAboveLimit { .. }) => {
                assert!(e.to_string().contains("numerics.cfl"), "{e}");
                assert_eq!(sim.steps, 0);
            }
            other => panic!("cfl {cfl}: {other:?}"),
        }
    }
}

/// A fixed Δt above the Courant-number-1 limit bypasses the adaptive step: the run stops
/// at its first step with an error naming `numerics.dt_fixed`, before any NaN.
#[test]
fn fixed_dt_far_above_cfl_stops_before_nan() {
    // CFL step of the collision: ≈ 0.3 · 0.065 / (1.29 · 2.2) ≈ 7e-3; the limit at
    // Courant number 1 is 2.3e-2 s, so 5× the CFL step is already above it.
    for factor in [5.0, 20.0, 100.0] {
        let num = Numerics {
            dt_fixed: Some(factor * 7e-3),
            ..Numerics::default()
        };
        let o = push_courant(num, 50.0, 3000);
        report!("dt_fixed {factor}× CFL: {o:?}");
        match o {
            CourantOutcome::Stopped { step, message } => {
                assert_eq!(step, 0, "{message}");
                assert!(message.contains("numerics.dt_fixed"), "{message}");
            }
            o => panic!("dt_fixed {factor}× CFL ran: {o:?}"),
        }
    }
    // At half the limit the fixed step runs through the collision (the limit drops to
    // 1.95e-2 s as the disks meet) and keeps the energy.
    let o = push_courant(
        Numerics {
            dt_fixed: Some(1.0e-2),
            ..Numerics::default()
        },
        3.0,
        3000,
    );
    report!("dt_fixed 1.0e-2 s: {o:?}");
    match o {
        CourantOutcome::Bounded { energy_ratio } => {
            // Measured 1.06e-4: bound 10×.
            assert!(
                (energy_ratio - 1.0).abs() < 1e-3,
                "energy ratio {energy_ratio}"
            )
        }
        o => panic!("dt_fixed 1e-2 s stopped: {o:?}"),
    }
}

// ---------------------------------------------------------------------------------------
// Compaction freeze (continuum.md §4.1).

/// dΣ/dφ by central differences.
fn dsigma(phi: f64) -> f64 {
    let h = 1e-6;
    (laws::sigma_sph_pa(phi + h) - laws::sigma_sph_pa(phi - h)) / (2.0 * h)
}

/// φ where the Σ curve becomes steeper than the elastic line through the plastic point:
/// frozen K: φΣ' = K + Σ; continuous K(ρ) = K0(φ/φ_ref)^γ: φΣ' = K + (1 + γ)Σ.
fn predicted_freeze(par: &SironoParams) -> f64 {
    let g = |phi: f64| {
        let k = par.k_of_rho(phi * par.rho_s);
        let s = laws::sigma_sph_pa(phi);
        let extra = match par.k_mode {
            KMode::Frozen => s,
            KMode::Continuous => (1.0 + par.gamma_k) * s,
        };
        phi * dsigma(phi) - k - extra
    };
    let (mut a, mut b) = (0.3, 0.57); // Σ < its cap below 0.57
    assert!(g(a) < 0.0 && g(b) > 0.0);
    for _ in 0..100 {
        let m = 0.5 * (a + b);
        if g(m) < 0.0 {
            a = m;
        } else {
            b = m;
        }
    }
    0.5 * (a + b)
}

#[derive(Debug)]
#[allow(dead_code)] // fields are read through Debug in the reports
struct FreezeReport {
    k_mode: KMode,
    predicted: f64,
    last_compaction_phi: f64,
    phi_res_at_freeze: f64,
    phi_res_end: f64,
}

/// Quasi-static monotone loading on the Σ branch from φ = 0.3 up to 0.6 (past φ₂).
fn load_to_freeze(k_mode: KMode) -> FreezeReport {
    let par = sirono_par(k_mode);
    let st = published(ShearModel::A);
    let rho_start = 0.3 * RHO_S;
    let k = par.k_of_rho(rho_start);
    let sig = st.at(0.3).sigma;
    // Start on the compaction branch at φ = 0.3 (just yielded).
    let mut h = History {
        rho0p: rho_start / (1.0 + sig / k),
        rho_cp: rho_start,
        rho_cm: rho_start,
        k,
    };
    let mut last = 0.0;
    let mut res_at_last = 0.0;
    let n = 300_000;
    for i in 1..=n {
        let phi = 0.3 + 0.3 * i as f64 / n as f64;
        let rho = phi * RHO_S;
        let s = st.at(phi);
        let r = sirono_pressure(&par, rho, &h, s.sigma, s.tensile);
        assert!(
            r.p.is_finite() && r.p <= s.sigma * (1.0 + 1e-12),
            "φ = {phi}: {r:?}"
        );
        assert!(
            r.hist.rho0p.is_finite() && r.hist.rho0p <= rho,
            "φ = {phi}: {r:?}"
        );
        if r.branch == Branch::Compaction {
            last = phi;
            res_at_last = r.hist.rho0p / RHO_S;
        }
        h = r.hist;
    }
    FreezeReport {
        k_mode,
        predicted: predicted_freeze(&par),
        last_compaction_phi: last,
        phi_res_at_freeze: res_at_last,
        phi_res_end: h.rho0p / RHO_S,
    }
}

#[test]
fn compaction_freezes_where_sigma_outruns_the_elastic_line() {
    for k_mode in [KMode::Frozen, KMode::Continuous] {
        let r = load_to_freeze(k_mode);
        report!("freeze: {r:?}");
        assert!(
            (r.last_compaction_phi - r.predicted).abs() < 2e-3,
            "last compaction at φ = {} vs predicted {}: {r:?}",
            r.last_compaction_phi,
            r.predicted
        );
        // After the freeze the permanent (zero-pressure) φ no longer grows.
        assert_eq!(r.phi_res_end, r.phi_res_at_freeze, "{r:?}");
    }
    // continuum.md §4.1: for K0 = 4.5 kPa, γ = 4 (frozen K) the freeze is at φ ≈ 0.47.
    let frozen = predicted_freeze(&sirono_par(KMode::Frozen));
    assert!((frozen - 0.47).abs() < 0.01, "φ_freeze = {frozen}");
}

// ---------------------------------------------------------------------------------------
// Tensile instability.

/// Smallest pair distance over Δx of a periodic 2D elastic lattice (K = 1, μ = 0.5,
/// ρ₀ = 1, no yield) held in uniform tension: ρ = 0.9 ρ₀, so p = −0.1 K everywhere, with
/// positions jittered by ±0.5 % Δx. SPH in tension is unstable without a correction
/// (Swegle et al. 1995): the jitter grows and particles clump in pairs. Monaghan's (2000)
/// artificial stress ε adds a repulsion at short range that holds the lattice.
fn tension_lattice(eps: f64, t_end: f64) -> f64 {
    let dx = 0.05;
    let mat = Material::Elastic {
        rho0: 1.0,
        k: 1.0,
        mu: 0.5,
        yield_y: f64::INFINITY,
    };
    let rho = 0.9;
    let mut pos = lattice(2, [0.0; 3], [1.0, 1.0, 0.0], dx, |_| true);
    for (i, x) in pos.iter_mut().enumerate() {
        // A fixed pseudo-random jitter (the fractional part of a large sine).
        let r = |k: f64| ((i as f64 * 12.9898 + k * 78.233).sin() * 43_758.545_3).fract();
        x[0] += 0.005 * dx * r(1.0);
        x[1] += 0.005 * dx * r(2.0);
    }
    let p = particles(&pos, rho, dx, 1.3 * dx, mat.fresh(rho));
    let periodic = Periodic {
        on: [true, true, false],
        lo: [0.0; 3],
        len: [1.0, 1.0, 0.0],
        rate: [0.0; 3],
    };
    let fx = Effects {
        artificial_stress: eps,
        as_n: 4,
        as_dp: dx,
        ..Effects::default()
    };
    let mut sim = Sim::<2>::new(p, vec![], mat, periodic, Numerics::default(), fx);
    let mut dmin = f64::INFINITY;
    while sim.t < t_end {
        sim.step().unwrap_or_else(|e| panic!("ε = {eps}: {e}"));
        assert!(state_finite(&sim), "ε = {eps}: step {}", sim.steps);
    }
    for i in 0..sim.p.len() {
        for j in i + 1..sim.p.len() {
            dmin = dmin.min(periodic.min_image(sim.p.x[i] - sim.p.x[j]).norm());
        }
    }
    dmin / dx
}

#[test]
fn tensile_instability_pairs_particles_without_artificial_stress_only() {
    let t_end = 5.0;
    let without = tension_lattice(0.0, t_end);
    let with = tension_lattice(0.3, t_end);
    report!("tension lattice: min distance {without:.3} Δx without AS, {with:.3} Δx with ε = 0.3");
    // Measured at t = 5 (≈ 100 h/c): 0.037 Δx without, 0.967 Δx with ε = 0.3.
    assert!(
        with > 0.9,
        "with artificial stress the lattice clumped: {with:.3} Δx"
    );
    assert!(
        without < 0.2,
        "no pairing without artificial stress: {without:.3} Δx"
    );
}

// ---------------------------------------------------------------------------------------
// Density watchdog: 0 < φ = ρ/ρ_s ≤ 1.

/// A 2D block of `n` × `n` particles on a lattice of spacing `dx` at density `rho`.
fn block(mat: &Material, n: usize, dx: f64, rho: f64) -> Particles {
    let side = n as f64 * dx;
    let pos = lattice(2, [0.0; 3], [side, side, 0.0], dx, |_| true);
    particles(&pos, rho, dx, 1.3 * dx, mat.fresh(rho))
}

/// A density at or below zero, or a porous material denser than its matrix (φ > 1), stops
/// the run with [`SphError::Density`] naming the particle, its density and φ and the fix;
/// the cases are a state set through the API and a huge expansion, which the CFL step does
/// not see (no approaching pair, so no AV signal) and which would drive the midpoint
/// density negative and its sound speed √(K/ρ) NaN.
#[test]
fn density_watchdog_stops_a_density_at_or_below_zero_or_above_the_matrix() {
    let dx = 0.05;
    let elastic = Material::Elastic {
        rho0: 1.0,
        k: 1.0,
        mu: 0.5,
        yield_y: f64::INFINITY,
    };
    let new = |mat: &Material, p: Particles| {
        Sim::<2>::new(
            p,
            vec![],
            mat.clone(),
            Periodic::default(),
            Numerics::default(),
            Effects::default(),
        )
    };
    // A density set to 0 and one set to −1 through the API: stopped at step 0, before
    // anything is integrated.
    for (k, bad) in [(17, 0.0), (40, -1.0)] {
        let mut p = block(&elastic, 8, dx, 1.0);
        p.rho[k] = bad;
        let mut sim = new(&elastic, p);
        match sim.step() {
            Err(e @ SphError::Density { .. }) => {
                let SphError::Density {
                    particle,
                    rho,
                    step,
                    ..
                } = e
                else {
                    unreachable!()
                };
                assert_eq!((particle, rho, step), (k, bad, 0), "{e}");
                let msg = e.to_string();
                assert!(
                    msg.contains(&format!("particle {k} "))
                        && msg.contains("φ = ρ/ρ_s")
                        && msg.contains("numerics.cfl"),
                    "{msg}"
                );
                assert_eq!(sim.steps, 0);
            }
            other => panic!("ρ = {bad}: {other:?}"),
        }
    }
    // A porous particle denser than its matrix (φ = 1.01): stopped.
    let mat = sirono(ShearModel::A, KMode::Continuous);
    let mut p = block(&mat, 8, 1e-4, 0.35 * RHO_S);
    p.rho[9] = 1.01 * RHO_S;
    let mut sim = new(&mat, p);
    match sim.step() {
        Err(SphError::Density {
            particle,
            phi,
            rho_max,
            ..
        }) => {
            assert_eq!(particle, 9);
            assert!((phi - 1.01).abs() < 1e-12 && rho_max == RHO_S, "φ = {phi}");
        }
        other => panic!("φ = 1.01: {other:?}"),
    }
    // A huge expansion v = ε̇ (x − x_c), ε̇ = 300 /s: the CFL step of the resting-stress
    // block is 6.9e-3 s, over which the continuity equation takes ρ to ρ(1 − 2 ε̇ dt/2) < 0
    // at the midpoint of the interior particles (a corner, with a quarter of the
    // neighbours, stays positive).
    let mut p = block(&elastic, 8, dx, 1.0);
    let c = Vector3::new(4.0 * dx, 4.0 * dx, 0.0);
    for i in 0..p.len() {
        p.v[i] = 300.0 * (p.x[i] - c);
    }
    let mut sim = new(&elastic, p);
    match sim.step() {
        Err(e @ SphError::Density { .. }) => {
            let SphError::Density {
                particle, rho, t, ..
            } = e
            else {
                unreachable!()
            };
            report!("expansion: {e}");
            // The first offending particle: every one before it kept a positive density.
            assert!(rho <= 0.0 && sim.p.rho[particle] == rho, "{e}");
            assert!(
                particle > 0 && (0..particle).all(|i| sim.p.rho[i] > 0.0),
                "{e}"
            );
            assert!(t > 0.0 && sim.steps == 0, "{e}");
        }
        other => panic!("expansion: {other:?}"),
    }
    // Normal runs never trip it: the colliding elastic disks at cfl 0.3 and the stretched
    // Sirono block (its density falls with the tension) run through.
    let o = push_courant(Numerics::default(), 3.0, 3000);
    assert!(matches!(o, CourantOutcome::Bounded { .. }), "{o:?}");
    let r = stretch(0.0, 0.15);
    report!("stretch through the watchdog: {r:?}");
}

// ---------------------------------------------------------------------------------------
// Wall impact (S3): the physics of the shipped scene.

/// `sph/scenes/wall-impact.toml` (3D, model A, artificial stress 0.3, both cases: φ = 0.35
/// and 0.15 at 1 m/s) at Δx = `dx` instead of its 0.2 mm.
fn coarse_wall_impact(dx: f64) -> Scene {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/wall-impact.toml");
    let mut sc = Scene::read(&path).unwrap();
    sc.numerics.dx_m = dx;
    sc.validate().unwrap();
    sc
}

/// The wall impact of `sph/scenes/wall-impact.toml` at Δx = 0.25 mm (280 particles per
/// case, ≈ 10 s of CPU for both): the energy ledger closes, the porous aggregate (φ = 0.15)
/// bounces with a small restitution after a contact of the order of the Hertz time and a
/// compacted layer at the wall, and the denser one (φ = 0.35) sticks to the mirror wall
/// (which carries tension) without compacting. Bounds are the measured values with the
/// margins named; at the shipped Δx = 0.2 mm the φ = 0.35 aggregate bounces with
/// e = 0.11 (docs/sph.md), so its sticking here is a resolution effect.
#[test]
fn wall_impact_keeps_its_energy_ledger_and_bounces_like_measured() {
    let res = run(&coarse_wall_impact(2.5e-4), None).unwrap();
    let s = &res.summary;
    report!("wall impact: {s:?}");
    let get = |key: &str, phi: f64| {
        let k = format!("{key}_phi_{phi}_v_1");
        s.get(&k)
            .and_then(|v| v.as_f64())
            .unwrap_or_else(|| panic!("summary key {k}: {:?}", s.get(&k)))
    };
    for phi in [0.35, 0.15] {
        let ke_in = get("kinetic_in_J", phi);
        let ke_out = get("kinetic_out_J", phi);
        let (av, dev, comp) = (
            get("av_heat_J", phi),
            get("plastic_deviatoric_J", phi),
            get("compaction_J", phi),
        );
        // ½ M v² of the lattice mass at 1 m/s.
        assert!(ke_in > 0.0 && ke_out >= 0.0 && av > 0.0 && dev > 0.0 && comp >= 0.0);
        // Energy conservation with a resting wall: KE_in = KE_out + Σ m u (the stress work
        // and the AV heat). Measured |Δ|/KE_in 1.6e-6 (φ = 0.35) and 6.9e-6 (φ = 0.15):
        // bound 3e-5.
        let exact = (ke_out + get("internal_J", phi) - ke_in) / ke_in;
        assert!(exact.abs() < 3e-5, "φ = {phi}: ledger off by {exact:e}");
        // The booked channels (AV heat, deviatoric plastic and compaction work) account for
        // the lost kinetic energy; they overshoot it slightly, as the compaction work
        // p dρ/ρ² on the Σ branch also books the elastic part of that compression.
        // Measured (KE_out + channels − KE_in)/KE_in = +0.65 % (φ = 0.35), +2.3 %
        // (φ = 0.15): bound ±4 %.
        let channels = (ke_out + av + dev + comp - ke_in) / ke_in;
        assert!(
            channels.abs() < 0.04,
            "φ = {phi}: channels off by {channels}"
        );
        // Compaction raises φ, and never towards φ₂ = 0.58 at 1 m/s. Measured max φ
        // 0.3525 and 0.1830: bounds φ0 + 0.01 and φ0 + 0.05.
        let max_phi = get("max_phi", phi);
        let rise = if phi == 0.35 { 0.01 } else { 0.05 };
        assert!(
            max_phi > phi && max_phi < phi + rise && max_phi < laws::PHI_2,
            "φ = {phi}: max φ {max_phi}"
        );
    }
    // φ = 0.15 bounces: e measured 0.0905 (bound ±0.01), contact time 2.88 ms against the
    // Hertz estimate 1.51 ms (ratio 1.91, bound 1.6–2.2: the plastic contact lasts longer
    // than the elastic one), a compacted layer 0.149 mm deep (bound 0.12–0.18 mm; 0.153 mm
    // at Δx = 0.2 mm, docs/sph.md).
    assert_eq!(s["bounced_phi_0.15_v_1"], true);
    let e = get("restitution", 0.15);
    assert!(e > 0.0 && e < 1.0 && (e - 0.0905).abs() < 0.01, "e = {e}");
    let ratio = get("contact_time_s", 0.15) / get("hertz_time_estimate_s", 0.15);
    assert!((1.6..2.2).contains(&ratio), "contact / Hertz time {ratio}");
    let depth = get("compaction_depth_m", 0.15);
    assert!(
        (1.2e-4..1.8e-4).contains(&depth),
        "compaction depth {depth}"
    );
    assert!(get("compaction_J", 0.15) > 0.0);
    // φ = 0.35 sticks: no rebound until the time limit of 5 Hertz times, no particle 5 %
    // above φ0 (no compaction depth), no compaction work (Σ(0.35) ≈ 20 kPa is not reached).
    assert_eq!(s["bounced_phi_0.35_v_1"], false);
    assert_eq!(s["stop_reason_phi_0.35_v_1"], "time limit (contact times)");
    assert_eq!(get("restitution", 0.35), 0.0);
    assert_eq!(get("compaction_depth_m", 0.35), 0.0);
    assert_eq!(get("compaction_J", 0.35), 0.0);
    // The softer aggregate flattens more: measured 0.317 (φ = 0.15) against 0.175.
    let (f15, f35) = (get("flattening", 0.15), get("flattening", 0.35));
    assert!(f15 > 1.5 * f35 && f35 > 0.1, "flattening {f15} vs {f35}");
}

// ---------------------------------------------------------------------------------------
// Effects off versus on at zero strength.
//
// The effect switches of a scene's `[numerics]` and what each one's "zero strength" is:
// - `artificial_stress` ε (Monaghan 2000; Gray, Monaghan & Swift 2001) and `xsph` ε
//   (Monaghan 1989): a strength whose 0 compiles the term out of the right-hand side
//   (`Sim::new`); `Sim::compile_in` compiles it in at ε = 0, and the run must have the same
//   bits. Only artificial stress allocates state (the tensors R of the pair-loop frame,
//   `Frame::rst`), which must stay empty when it is off.
// - `av_alpha`, `av_beta` (Monaghan 1992 AV): always compiled in, no off switch; α = β = 0
//   is its off, and then the AV heat u_AV must stay exactly 0.
// - plasticity: the von Mises return acts where √(3J₂) > Y; the elastic test material is
//   off with Y = ∞, and a yield stress no state reaches (Y = 10³⁰ Pa) must give the same
//   bits with zero plastic work and strain. The porous material always yields (Y from
//   the strength laws): it has no off switch.
// - `correction` (kernel correction matrix, Randles & Libersky 1996), `variable_h`, and the
//   clamps' `fixed_stress_extrapolation` (API only): booleans with no strength parameter,
//   so there is no zero-strength run to compare. Sirono compaction is the Σ branch of the
//   porous material's pressure, not a switch.

/// Every number of the state of a run, as bits (−0 and +0 differ, so do NaN payloads).
fn state_bits(sim: &Sim<2>) -> Vec<u64> {
    let p = &sim.p;
    let mut b = vec![sim.t.to_bits(), sim.steps, sim.wall_work.to_bits()];
    for i in 0..p.len() {
        let h = p.hist[i];
        let scalars = [
            p.m[i],
            p.rho[i],
            p.h[i],
            p.u[i],
            p.u_av[i],
            p.w_dev[i],
            p.w_comp[i],
            p.eps_p[i],
            p.p[i],
            p.yield_y[i],
            h.rho0p,
            h.rho_cp,
            h.rho_cm,
            h.k,
        ];
        let vectors = p.x[i].iter().chain(p.v[i].iter()).chain(p.s[i].iter());
        b.extend(scalars.iter().chain(vectors).map(|x| x.to_bits()));
    }
    b
}

/// A 2D block of 10 × 10 particles (Δx = 0.1 mm, φ = 0.35 porous model A, or the elastic
/// material with yield stress `yield_y` scaled to kPa) between a resting bottom mirror wall
/// and a top mirror wall pulled up at 0.5 m/s, which the block follows (mirror walls carry
/// tension): the block stretches, its top corners go into tension, and it yields.
fn pulled_block(porous: bool, yield_y: f64, fx: Effects, num: Numerics) -> Sim<2> {
    let dx = 1e-4;
    let n = 10;
    let mat = if porous {
        sirono(ShearModel::A, KMode::Continuous)
    } else {
        Material::Elastic {
            rho0: 700.0,
            k: 1e5,
            mu: 5e4,
            yield_y,
        }
    };
    let mut p = block(&mat, n, dx, 700.0);
    // A fixed jitter of ±1 % Δx breaks the lattice symmetry.
    for (i, x) in p.x.iter_mut().enumerate() {
        let r = |k: f64| ((i as f64 * 12.9898 + k * 78.233).sin() * 43_758.545_3).fract();
        x[0] += 0.01 * dx * r(1.0);
        x[1] += 0.01 * dx * r(2.0);
    }
    let walls = vec![
        dustcal_sph::sim::Wall::mirror(1, 0.0, 1.0, 0.0),
        dustcal_sph::sim::Wall::mirror(1, n as f64 * dx, -1.0, 0.5),
    ];
    let fx = Effects {
        as_n: 4,
        as_dp: dx,
        ..fx
    };
    Sim::<2>::new(p, walls, mat, Periodic::default(), num, fx)
}

const FLAG_STEPS: u64 = 300;

fn run_bits(mut sim: Sim<2>) -> (Vec<u64>, Sim<2>) {
    for _ in 0..FLAG_STEPS {
        sim.step().unwrap_or_else(|e| panic!("{e}"));
    }
    (state_bits(&sim), sim)
}

#[test]
fn artificial_stress_and_xsph_off_equal_compiled_in_at_zero_strength_bit_for_bit() {
    let num = Numerics::default();
    let off = || pulled_block(true, 0.0, Effects::default(), num);
    let (base, sim) = run_bits(off());
    // Off holds no artificial-stress tensors.
    assert!(sim.frame().rst.is_empty(), "R allocated with ε off");
    for (art, xs) in [(true, false), (false, true), (true, true)] {
        let mut s = off();
        s.compile_in(art, xs);
        let (bits, s) = run_bits(s);
        let differ = bits.iter().zip(&base).filter(|(a, b)| a != b).count();
        assert_eq!(
            differ,
            0,
            "artificial stress {art}, XSPH {xs} compiled in at ε = 0: {differ} of {} numbers differ",
            base.len()
        );
        // Compiled in, R is there for every particle and ghost (and is zero).
        let f = s.frame();
        assert_eq!(
            f.rst.len() == f.pos.len(),
            art,
            "R of {} of {}",
            f.rst.len(),
            f.pos.len()
        );
        assert!(f.rst.iter().all(|r| r.iter().all(|&x| x == 0.0)));
    }
    // The block exercises both terms: at ε > 0 they change the run.
    for fx in [
        Effects {
            artificial_stress: 0.3,
            ..Effects::default()
        },
        Effects {
            xsph: 0.5,
            ..Effects::default()
        },
    ] {
        let (bits, _) = run_bits(pulled_block(true, 0.0, fx, num));
        let differ = bits.iter().zip(&base).filter(|(a, b)| a != b).count();
        report!("{fx:?}: {differ} of {} numbers differ", base.len());
        assert!(
            differ > base.len() / 2,
            "{fx:?}: only {differ} numbers differ"
        );
    }
}

#[test]
fn plasticity_and_av_at_zero_strength_add_nothing() {
    let num = Numerics::default();
    // Y = ∞ (off) versus Y = 1e30 Pa (on, never reached): same bits, no plastic work.
    let (off, _) = run_bits(pulled_block(false, f64::INFINITY, Effects::default(), num));
    let (on, sim) = run_bits(pulled_block(false, 1e30, Effects::default(), num));
    let differ = on.iter().zip(&off).filter(|(a, b)| a != b).count();
    // The only difference allowed is the yield stress itself (1e30 against ∞).
    let yields = sim.p.len();
    assert_eq!(
        differ, yields,
        "{differ} numbers differ, {yields} yield stresses"
    );
    assert!(sim.p.w_dev.iter().chain(&sim.p.eps_p).all(|&x| x == 0.0));
    // The block does reach a yield stress of 1 % of K: then it yields.
    let (_, sim) = run_bits(pulled_block(false, 1e3, Effects::default(), num));
    let yielded = sim.p.eps_p.iter().filter(|&&e| e > 0.0).count();
    report!("Y = 1 kPa: {yielded} of {} particles yielded", sim.p.len());
    assert!(yielded > 0, "the elastic block never yields at Y = 1 kPa");
    // AV: α = β = 0 is its off; then no AV heat at all, while α = 1, β = 2 heats.
    let zero = Numerics {
        av_alpha: 0.0,
        av_beta: 0.0,
        ..num
    };
    let (_, sim) = run_bits(pulled_block(true, 0.0, Effects::default(), zero));
    assert!(
        sim.p.u_av.iter().all(|&u| u.to_bits() == 0),
        "AV heat at α = β = 0"
    );
    let (_, sim) = run_bits(pulled_block(true, 0.0, Effects::default(), num));
    let heated = sim.p.u_av.iter().filter(|&&u| u != 0.0).count();
    report!(
        "α = 1, β = 2: {heated} of {} particles AV-heated",
        sim.p.len()
    );
    assert!(heated > 0);
}
