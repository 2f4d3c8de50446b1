//! Hard cases of the grain engine: each asserts a physical invariant,
//! not just "no panic". The heavy variants are `#[ignore]`d and named `hard_…`:
//!
//! ```text
//! cargo test --release -p dustcal --test hard_cases -- --ignored
//! ```
//!
//! The cases, invariants and measured numbers are tabulated in `docs/hard-cases.md`.
//! Set `HARD_CASES_VERBOSE=1` to print the measured numbers.

use dustcal::engine::box_walls::fit_box;
use dustcal::engine::contact::jkr;
use dustcal::engine::effects::{Damping, Effects, Glue, GlueReference, Spring};
use dustcal::engine::walls::{Wall, WallModifiers};
use dustcal::engine::{MAX_DT_FRACTION, Simulation, time_step};
use dustcal::error::RunError;
use dustcal::generate::{BamParams, LatticeParams, Migration, Stacking, bam, lattice};
use dustcal::material::{Material, MaterialParams};
use dustcal::observe::phi_characteristic;
use dustcal::sample::{ContactState, Provenance, Sample};
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

type V3 = Vector3<f64>;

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

fn default_dt(m: &Material) -> f64 {
    time_step(m, 0.025).unwrap()
}

fn ledger_effects() -> Effects {
    Effects {
        ledger: true,
        ..Effects::default()
    }
}

fn all_finite(sim: &Simulation) -> bool {
    [&sim.pos, &sim.vel, &sim.omega, &sim.force, &sim.torque]
        .iter()
        .all(|v| v.iter().all(|x| x.iter().all(|c| c.is_finite())))
}

fn max_speed2(sim: &Simulation) -> f64 {
    (0..sim.len())
        .filter(|&k| !sim.is_prescribed(k))
        .map(|k| sim.vel[k].norm_squared())
        .fold(0.0, f64::max)
}

/// The lowest potential energy the current contacts can hold: every pair contact at the
/// JKR minimum U(δ₀) and every wall contact at U_w(δ₀,w) times `wall_scale` (the wall's
/// compression modifier); springs and gravity are ≥ 0 or off.
fn potential_floor(sim: &Simulation, pair_scale: f64, wall_scale: f64) -> f64 {
    let m = &sim.material;
    let u_pair = jkr::potential(&m.pair, m.pair.a0);
    let u_wall = jkr::potential(&m.wall, m.wall.a0);
    sim.contacts() as f64 * pair_scale * u_pair + sim.wall_contacts() as f64 * wall_scale * u_wall
}

/// The bound on the fastest grain that the energy ledger allows:
/// ½ m v_max² ≤ E_kin ≤ E_mech(0) + W_ext − E_min, i.e. v_max² ≤ 2(E_mech(0) + W_ext − E_min)/m.
fn speed2_bound(sim: &Simulation, e_mech0: f64, w_ext0: f64, e_min: f64) -> f64 {
    2.0 * (e_mech0 + (sim.ledger.external_work - w_ext0) - e_min) / sim.material.mass
}

/// Positions scaled about their centroid so that a pair at d_eq = 2r − δ₀ ends at
/// 2r − k δ₀ (a uniformly squeezed sample); contacts re-detected, relaxed.
fn squeeze(s: &Sample, m: &Material, k_delta0: f64) -> Sample {
    let n = s.len() as f64;
    let c = s.positions.iter().fold(V3::zeros(), |a, x| a + x) / n;
    let f = (2.0 * m.radius - k_delta0 * m.pair.delta0) / m.equilibrium_distance();
    let pos = s.positions.iter().map(|x| c + (x - c) * f).collect();
    let mut out = Sample::at_rest(m.params.clone(), pos, Provenance::default());
    out.detect_contacts(m.radius);
    out
}

#[derive(Debug, Default)]
#[allow(dead_code)] // fields are read through Debug in the reports
struct ReleaseReport {
    grains: usize,
    phi: f64,
    vmax_hold: f64,
    vmax_release: f64,
    bound_release: f64,
    ledger_err_rel: f64,
    e_avail: f64,
}

/// A compact sample squeezed by `k_delta0` δ₀ per bond, held in a six-wall box for
/// `hold` steps and released (walls removed) for `release` steps. Every step: finite
/// state and v_max² within the ledger bound; the ledger closes to `tol` of the elastic
/// energy available, E_mech(0) − E_min(0).
fn hold_and_release(s: &Sample, k_delta0: f64, hold: usize, release: usize) -> ReleaseReport {
    let m = Material::silicate();
    let sq = squeeze(s, &m, k_delta0);
    let mut sim = Simulation::new(m.clone(), ledger_effects(), default_dt(&m), &sq).unwrap();
    let bx = fit_box(&sim.pos, &m, 1e-4, true, WallModifiers::default()).unwrap();
    sim.set_walls(bx.walls).unwrap();
    let mut rep = ReleaseReport {
        grains: sim.len(),
        phi: phi_characteristic(&sim.pos, m.radius),
        ..Default::default()
    };
    let (v_hold, _, err_hold, avail) = release_phase(&mut sim, hold);
    sim.set_walls(Vec::new()).unwrap();
    let (v_rel, bound_rel, err_rel, _) = release_phase(&mut sim, release);
    rep.vmax_hold = v_hold;
    rep.vmax_release = v_rel;
    rep.bound_release = bound_rel;
    rep.ledger_err_rel = err_hold.max(err_rel);
    rep.e_avail = avail;
    rep
}

/// Steps `steps` times checking the ledger speed bound; returns (v_max, its bound,
/// ledger error relative to the available energy, the available energy).
fn release_phase(sim: &mut Simulation, steps: usize) -> (f64, f64, f64, f64) {
    let (e_mech0, w0, total0) = (
        sim.ledger.mechanical(),
        sim.ledger.external_work,
        sim.ledger.total(),
    );
    let e_avail = e_mech0 - potential_floor(sim, 1.0, 1.0);
    assert!(e_avail > 0.0);
    let (mut vmax2, mut bound_at_max, mut err) = (0.0f64, 0.0, 0.0f64);
    for step in 0..steps {
        sim.step().unwrap_or_else(|e| panic!("step {step}: {e}"));
        assert!(all_finite(sim), "non-finite state at step {step}");
        let v2 = max_speed2(sim);
        let bound = speed2_bound(sim, e_mech0, w0, potential_floor(sim, 1.0, 1.0));
        assert!(
            v2 <= bound * (1.0 + 1e-6),
            "step {step}: v_max = {:.3} cm/s exceeds the ledger bound {:.3} cm/s",
            v2.sqrt(),
            bound.max(0.0).sqrt()
        );
        if v2 > vmax2 {
            vmax2 = v2;
            bound_at_max = bound;
        }
        err = err.max((sim.ledger.total() - total0).abs() / e_avail);
    }
    (vmax2.sqrt(), bound_at_max.sqrt(), err, e_avail)
}

fn compact_lattice(size_um: f64, seed: u64) -> Sample {
    let m = Material::silicate();
    // φ(p) = 0.7405 p (2r/d_eq)³: p = 0.79 gives φ ≈ 0.585.
    let params = LatticeParams {
        size_um: [size_um; 3],
        occupancy: 0.79,
        stacking: Stacking::Abc,
    };
    lattice(&m, &params, seed).unwrap()
}

fn compact_bam(n: usize, seed: u64) -> Sample {
    let m = Material::silicate();
    bam(&m, &BamParams::new(n, Migration::Center, 1.0, 1.0), seed).unwrap()
}

/// Checks a release with the ledger closing to `tol` of the available energy.
fn check_release(name: &str, r: &ReleaseReport, tol: f64) {
    report!("{name}: {r:?}");
    assert!(
        r.ledger_err_rel < tol,
        "{name}: ledger error {:.3e} of the available energy (bound {tol:e})",
        r.ledger_err_rel
    );
    assert!(r.vmax_release > 0.0, "{name}: nothing moved on release");
}

#[test]
fn compact_lattice_held_and_released_stays_within_the_ledger_bound() {
    let s = compact_lattice(6.0, 3);
    let r = hold_and_release(&s, 3.0, 3000, 12000);
    assert!(
        (0.5..0.66).contains(&r.phi),
        "lattice φ = {} not compact",
        r.phi
    );
    // Measured 6.8e-3; bound 2e-2.
    check_release("lattice p=0.79", &r, 2e-2);
}

#[test]
fn compact_bam_center_held_and_released_stays_within_the_ledger_bound() {
    let s = compact_bam(120, 5);
    let r = hold_and_release(&s, 3.0, 3000, 12000);
    // Measured 1.6e-3; bound 5e-3.
    check_release("bam center", &r, 5e-3);
}

#[test]
#[ignore = "heavy variant (about 1 min)"]
fn hard_compact_samples_released_heavy() {
    for seed in 1..=3 {
        let r = hold_and_release(&compact_lattice(9.0, seed), 5.0, 10_000, 40_000);
        // Ledger error measured 2.0e-3 … 2.3e-3 over the six runs; bound 6e-3.
        check_release("lattice 9 µm, 5 δ₀", &r, 6e-3);
        let r = hold_and_release(&compact_bam(500, seed), 5.0, 10_000, 40_000);
        check_release("bam 500, 5 δ₀", &r, 6e-3);
    }
}

// ---------------------------------------------------------------------------------------
// Deep overlaps: a grain shot into a cake at 10–100 m/s.

#[derive(Debug, Default)]
#[allow(dead_code)] // fields are read through Debug in the reports
struct ShotReport {
    speed_cm_s: f64,
    max_overlap_delta0: f64,
    residual_rel: f64,
    newton_iterations: u32,
    ledger_err_rel: f64,
    e_kin_max_over_input: f64,
    steps: usize,
}

fn shoot(speed: f64, steps: usize) -> ShotReport {
    let m = Material::silicate();
    let r = m.radius;
    let params = LatticeParams {
        size_um: [5.0, 3.0, 5.0],
        occupancy: 1.0,
        stacking: Stacking::Abc,
    };
    let cake = lattice(&m, &params, 1).unwrap();
    let mut pos = cake.positions.clone();
    // The top grain closest to the vertical axis is the target; the shot comes from above
    // with a small sideways offset so that the impact is not perfectly symmetric.
    let top = pos.iter().map(|x| x.y).fold(f64::MIN, f64::max);
    let target = *pos
        .iter()
        .filter(|x| x.y > top - 0.1 * r)
        .min_by(|a, b| (a.x * a.x + a.z * a.z).total_cmp(&(b.x * b.x + b.z * b.z)))
        .unwrap();
    pos.push(target + V3::new(0.2 * r, 2.5 * r, 0.1 * r));
    let shooter = pos.len() - 1;
    let mut s = Sample::at_rest(m.params.clone(), pos, Provenance::default());
    s.detect_contacts(r);
    s.velocities[shooter] = V3::new(0.0, -speed, 0.0);
    let mut sim = Simulation::new(m.clone(), ledger_effects(), default_dt(&m), &s).unwrap();
    let e_in = 0.5 * m.mass * speed * speed;
    let (e_mech0, total0) = (sim.ledger.mechanical(), sim.ledger.total());
    let mut rep = ShotReport {
        speed_cm_s: speed,
        steps,
        ..Default::default()
    };
    let mut max_overlap = 0.0f64;
    for step in 0..steps {
        sim.step()
            .unwrap_or_else(|e| panic!("v = {speed}: step {step}: {e}"));
        assert!(
            all_finite(&sim),
            "v = {speed}: non-finite state at step {step}"
        );
        // Deepest overlap of the shooter (the other pairs stay near δ₀).
        let x = sim.pos[shooter];
        for (k, y) in sim.pos.iter().enumerate() {
            if k != shooter {
                max_overlap = max_overlap.max(2.0 * r - (x - y).norm());
            }
        }
        let e_min = potential_floor(&sim, 1.0, 1.0);
        let e_kin = sim.ledger.kinetic + sim.ledger.rotational;
        assert!(
            e_kin <= e_mech0 - e_min + 1e-9 * e_in,
            "v = {speed}: step {step}: E_kin {e_kin:e} exceeds E_mech(0) − E_min = {:e}",
            e_mech0 - e_min
        );
        rep.e_kin_max_over_input = rep.e_kin_max_over_input.max(e_kin / e_in);
        rep.ledger_err_rel = rep
            .ledger_err_rel
            .max((sim.ledger.total() - total0).abs() / e_in);
    }
    let (a, it) = jkr::contact_radius_counted(&m.pair, max_overlap);
    rep.max_overlap_delta0 = max_overlap / m.pair.delta0;
    rep.residual_rel = (jkr::overlap_from_radius(&m.pair, a) - max_overlap).abs() / max_overlap;
    rep.newton_iterations = it;
    rep
}

fn check_shot(r: &ShotReport, ledger_tol: f64) {
    report!("shot: {r:?}");
    assert!(
        r.max_overlap_delta0 > 10.0,
        "the shot did not reach a deep overlap: {r:?}"
    );
    assert!(
        r.residual_rel < 5e-15,
        "a(δ) residual at the deepest overlap: {r:?}"
    );
    // From the seed table one step reaches round-off; deep overlaps take more (measured 1
    // at 44 δ₀ and 8 at 226 δ₀; bound 12, the guard is MAX_NEWTON_ITERATIONS = 60).
    assert!(r.newton_iterations <= 12, "{r:?}");
    assert!(
        r.e_kin_max_over_input <= 1.0 + 1e-3,
        "kinetic energy above the input: {r:?}"
    );
    assert!(r.ledger_err_rel < ledger_tol, "ledger error: {r:?}");
}

#[test]
fn grain_shot_into_a_cake_at_10_to_100_m_s_keeps_a_solved_and_energy_bounded() {
    // Ledger error measured 1.35e-2 and 1.40e-2 of the input energy; bounds 2e-2 and 3e-2.
    // The a(δ) residual measured 2.9e-16 and 1.1e-16 here, at most 1.8e-15 (140 δ₀) in
    // the heavy scan (bound 5e-15 in `check_shot`).
    check_shot(&shoot(1.0e3, 1500), 2e-2);
    check_shot(&shoot(1.0e4, 600), 3e-2);
}

#[test]
#[ignore = "heavy variant (about 20 s)"]
fn hard_deep_overlap_speed_scan() {
    // Ledger error measured 1.1e-2 … 3.2e-2 (200 m/s); bound 6e-2.
    for v in [1e3, 2e3, 5e3, 1e4, 2e4] {
        check_shot(&shoot(v, 4000), 6e-2);
    }
}

// ---------------------------------------------------------------------------------------
// Contacts hovering at the pull-off point.

/// The pull-off double root: a(δ) near δ = −δ_c is solved to round-off and the force
/// tends continuously to −(5/9) F_c.
#[test]
fn double_root_solve_is_accurate_approaching_pull_off() {
    let m = Material::silicate();
    let c = m.pair;
    for k in 1..=16 {
        let delta = -c.delta_c * (1.0 - 10f64.powi(-k));
        let (a, it) = jkr::contact_radius_counted(&c, delta);
        assert!(it <= jkr::MAX_NEWTON_ITERATIONS);
        // Measured at most 2.0e-16 δ₀ over k = 1…16; bound 1e-15.
        let res = (jkr::overlap_from_radius(&c, a) - delta).abs() / c.delta0;
        report!(
            "double root k = {k}: residual {res:e}, iterations {it}, a/a_c − 1 = {:e}, F/F_c + 5/9 = {:e}",
            a / c.a_c - 1.0,
            jkr::force(&c, a) / c.f_c + 5.0 / 9.0
        );
        assert!(res < 1e-15, "δ = −δ_c(1 − 1e-{k}): residual {res:e}");
        // The stable branch is a > a_c (measured a/a_c − 1 ≥ 1.6e-8 at k = 16).
        assert!(a > c.a_c, "left the stable branch: a = {a}");
        let f = jkr::force(&c, a) / c.f_c;
        assert!(
            (f + 5.0 / 9.0).abs() < 2.0 * 10f64.powf(-(k as f64) / 2.0) + 1e-9,
            "k = {k}: F = {f}"
        );
    }
    // Below −δ_c the solve is clamped to the pull-off point, never NaN (measured
    // a/a_c − 1 = −1.1e-16, one rounding; bound 5e-16).
    for d in [-1.0000001, -1.5, -100.0] {
        let a = jkr::contact_radius(&c, d * c.delta_c);
        report!("clamped δ = {d} δ_c: a/a_c − 1 = {:e}", a / c.a_c - 1.0);
        assert!((a / c.a_c - 1.0).abs() < 5e-16, "δ = {d} δ_c: a = {a}");
    }
}

#[derive(Debug, Default)]
#[allow(dead_code)] // fields are read through Debug in the reports
struct HoverReport {
    made: u64,
    broken: u64,
    expected_made: u64,
    expected_broken: u64,
    worst_force_err: f64,
    steps: usize,
}

/// Two prescribed grains driven so that their distance follows `schedule`; every step
/// the engine's contact state must follow the hysteresis (made at d < 2r, broken at
/// d > 2r + δ_c) and, while in contact, the pair force must equal F(a(δ)).
fn hover(schedule: &[f64]) -> HoverReport {
    let m = Material::silicate();
    let (r, dc) = (m.radius, m.pair.delta_c);
    let dt = default_dt(&m);
    let x0 = V3::zeros();
    let x1 = V3::new(schedule[0], 0.0, 0.0);
    let mut s = Sample::at_rest(m.params.clone(), vec![x0, x1], Provenance::default());
    if schedule[0] <= 2.0 * r + dc {
        s.contacts = vec![ContactState::relaxed(0, 1, &x0, &x1, r)];
    }
    let fx = Effects {
        ledger: true,
        ..Effects::none()
    };
    let mut sim = Simulation::new(m.clone(), fx, dt, &s).unwrap();
    sim.prescribe(0, V3::zeros(), V3::zeros());
    let mut active = !s.contacts.is_empty();
    let mut rep = HoverReport {
        steps: schedule.len() - 1,
        ..Default::default()
    };
    for (k, &target) in schedule.iter().enumerate().skip(1) {
        let v = (target - sim.pos[1].x) / dt;
        sim.prescribe(1, V3::new(v, 0.0, 0.0), V3::zeros());
        sim.step().unwrap();
        let d = (sim.pos[1] - sim.pos[0]).norm();
        // Expected state by the hysteresis, unless the distance sits within round-off of
        // a threshold.
        let near = |t: f64| (d - t).abs() < 1e-9 * dc;
        if active && d > 2.0 * r + dc && !near(2.0 * r + dc) {
            active = false;
            rep.expected_broken += 1;
        } else if !active && d < 2.0 * r && !near(2.0 * r) {
            active = true;
            rep.expected_made += 1;
        }
        if !near(2.0 * r + dc) && !near(2.0 * r) {
            assert_eq!(
                sim.contacts() == 1,
                active,
                "step {k}: d − 2r = {:.6} δ_c, contact {} but the hysteresis says {}",
                (d - 2.0 * r) / dc,
                sim.contacts(),
                active
            );
        }
        if sim.contacts() == 1 {
            let want = jkr::force(&m.pair, jkr::contact_radius(&m.pair, 2.0 * r - d));
            let got = sim.force[1].x; // +x: repulsive pushes grain 1 away
            let err = (got - want).abs() / m.pair.f_c;
            rep.worst_force_err = rep.worst_force_err.max(err);
        } else {
            assert_eq!(sim.force[1], V3::zeros(), "step {k}: force without contact");
        }
    }
    rep.made = sim.ledger.contacts_made;
    rep.broken = sim.ledger.contacts_broken;
    rep
}

fn schedule(r: f64, dc: f64, phases: &[(f64, f64, usize)], period: f64) -> Vec<f64> {
    // Each phase: centre c (in δ_c above 2r), amplitude A (δ_c), steps; joined by ramps.
    let mut out = vec![2.0 * r + dc * (phases[0].0 - phases[0].1)];
    let mut last = phases[0].0 - phases[0].1;
    for &(c, a, n) in phases {
        let start = c - a;
        for k in 1..=200 {
            out.push(2.0 * r + dc * (last + (start - last) * k as f64 / 200.0));
        }
        for k in 1..=n {
            let ph = std::f64::consts::TAU * k as f64 / period;
            out.push(2.0 * r + dc * (c - a * ph.cos()));
        }
        last = c - a;
    }
    out
}

#[test]
fn contact_hovering_at_pull_off_follows_the_hysteresis_without_flip_flop() {
    let m = Material::silicate();
    let (r, dc) = (m.radius, m.pair.delta_c);
    // Hover around 2r + δ_c (breaks once, never re-made), around 2r (made once), again
    // at 2r + δ_c (breaks once), then just inside pull-off (stays), ±1 % of δ_c.
    let phases = [
        (1.0, 0.01, 3000),
        (0.0, 0.01, 3000),
        (1.0, 0.01, 3000),
        (0.0, 0.01, 500),
        (0.985, 0.01, 3000),
    ];
    let rep = hover(&schedule(r, dc, &phases, 37.0));
    report!("hover: {rep:?}");
    assert_eq!((rep.expected_broken, rep.expected_made), (2, 2), "{rep:?}");
    assert_eq!(rep.broken, rep.expected_broken, "{rep:?}");
    assert_eq!(rep.made, rep.expected_made, "{rep:?}");
    // The engine's force is F(a(δ)) to round-off: measured 6.1e-16 F_c; bound 2e-15.
    assert!(rep.worst_force_err < 2e-15, "force error {rep:?}");
}

#[test]
#[ignore = "heavy variant (about 10 s): 10⁶ steps of hovering"]
fn hard_hover_at_pull_off_million_steps() {
    let m = Material::silicate();
    let (r, dc) = (m.radius, m.pair.delta_c);
    let phases = [
        (0.999, 1e-3, 300_000),
        (1.0, 1e-4, 300_000),
        (0.0, 1e-4, 100_000),
        (1.0, 1e-6, 300_000),
    ];
    let rep = hover(&schedule(r, dc, &phases, 11.0));
    report!("hover 1e6: {rep:?}");
    assert_eq!(rep.broken, rep.expected_broken, "{rep:?}");
    assert_eq!(rep.made, rep.expected_made, "{rep:?}");
    assert!(rep.worst_force_err < 2e-15, "{rep:?}");
}

// ---------------------------------------------------------------------------------------
// Grazing pairs: two grains passing each other at an impact parameter near 2r.

#[derive(Debug, Default)]
#[allow(dead_code)] // fields are read through Debug in the reports
struct GrazeReport {
    /// Impact parameter b − 2r [δ_c] and relative speed [cm/s].
    b_minus_2r_dc: f64,
    speed_cm_s: f64,
    steps: usize,
    made: u64,
    broken: u64,
    /// Smallest centre distance reached, d_min − 2r [δ_c].
    d_min_minus_2r_dc: f64,
    /// Largest |Δp| / (m v) and |ΔL| / (m v b) over the run.
    momentum_err: f64,
    angular_momentum_err: f64,
    /// Largest |E_total(t) − E_total(0)| [F_c δ_c].
    ledger_err_fcdc: f64,
    /// Relative speed at the end [cm/s], and whether the pair is still in contact.
    final_speed_cm_s: f64,
    bonded_at_end: bool,
    /// The sliding yield force k_s ξ_crit [F_c] and its work over one step at the
    /// relative speed, k_s ξ_crit v Δt [F_c δ_c]: the scale of a make or break event's
    /// ledger error once the slip per step passes ξ_crit.
    sliding_yield_fc: f64,
    event_scale_fcdc: f64,
}

/// Two free grains on parallel lines b apart, approaching at relative speed `speed`
/// (each at `speed`/2 in the centre-of-mass frame, no spin) from a centre distance just
/// beyond 2r + δ_c, run until they have passed by 0.3 r (relative) or `max_steps`.
/// Every step: finite state; the engine's contact state is what the hysteresis gives for
/// the positions of that step (made when d² < (2r)², broken when d² > (2r + δ_c)², the
/// kernel's own comparisons on the same positions, so there is no round-off margin), and
/// the made and broken counts follow it exactly (no flip-flop); momentum and angular
/// momentum about the origin are kept and the ledger total is recorded. Run on one
/// thread: two grains are one work chunk, and a two-thread team would only wait at its
/// barriers.
fn graze(b_minus_2r_dc: f64, speed: f64, max_steps: usize) -> GrazeReport {
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| graze_run(b_minus_2r_dc, speed, max_steps))
}

fn graze_run(b_minus_2r_dc: f64, speed: f64, max_steps: usize) -> GrazeReport {
    let m = Material::silicate();
    let (r, dc) = (m.radius, m.pair.delta_c);
    let dt = default_dt(&m);
    let b = 2.0 * r + b_minus_2r_dc * dc;
    // Start 1.1 (2r + δ_c) apart: out of contact, |x| = √(d² − b²) before the closest
    // approach; end as far beyond it.
    let reach = 2.0 * r + dc;
    let x0 = ((1.1 * reach).powi(2) - b * b).sqrt();
    let half = 0.5 * x0.max(0.15 * r);
    let pos = vec![V3::new(-half, -0.5 * b, 0.0), V3::new(half, 0.5 * b, 0.0)];
    let mut s = Sample::at_rest(m.params.clone(), pos, Provenance::default());
    // A common drift (the same for both grains, so the relative motion is the graze) so
    // that the momentum is not zero by symmetry.
    let drift = V3::new(0.31, 0.17, -0.23) * speed;
    s.velocities = vec![
        drift + V3::new(0.5 * speed, 0.0, 0.0),
        drift - V3::new(0.5 * speed, 0.0, 0.0),
    ];
    let steps = ((4.0 * half / (speed * dt)) as usize).min(max_steps);
    let mut sim = Simulation::new(m.clone(), ledger_effects(), dt, &s).unwrap();
    assert_eq!(sim.contacts(), 0, "the pair starts apart");
    let (p0, l0, e0) = (sim.momentum(), sim.angular_momentum(), sim.ledger.total());
    let (p_scale, l_scale) = (m.mass * speed, m.mass * speed * b);
    let (touch2, reach2) = (4.0 * r * r, reach * reach);
    let mut rep = GrazeReport {
        b_minus_2r_dc,
        speed_cm_s: speed,
        steps,
        d_min_minus_2r_dc: f64::INFINITY,
        ..Default::default()
    };
    let (mut active, mut made, mut broken) = (false, 0u64, 0u64);
    for k in 0..steps {
        sim.step()
            .unwrap_or_else(|e| panic!("b − 2r = {b_minus_2r_dc} δ_c, v = {speed}: step {k}: {e}"));
        assert!(
            all_finite(&sim),
            "b − 2r = {b_minus_2r_dc} δ_c, v = {speed}: step {k}"
        );
        let d2 = (sim.pos[0] - sim.pos[1]).norm_squared();
        if !active && d2 < touch2 {
            (active, made) = (true, made + 1);
        } else if active && d2 > reach2 {
            (active, broken) = (false, broken + 1);
        }
        assert_eq!(
            sim.contacts() == 1,
            active,
            "b − 2r = {b_minus_2r_dc} δ_c, v = {speed}: step {k}: d − 2r = {:.6} δ_c, the engine has {} contacts",
            (d2.sqrt() - 2.0 * r) / dc,
            sim.contacts()
        );
        assert_eq!(
            (sim.ledger.contacts_made, sim.ledger.contacts_broken),
            (made, broken),
            "b − 2r = {b_minus_2r_dc} δ_c, v = {speed}: step {k}"
        );
        rep.d_min_minus_2r_dc = rep.d_min_minus_2r_dc.min((d2.sqrt() - 2.0 * r) / dc);
        rep.momentum_err = rep.momentum_err.max((sim.momentum() - p0).norm() / p_scale);
        rep.angular_momentum_err = rep
            .angular_momentum_err
            .max((sim.angular_momentum() - l0).norm() / l_scale);
        rep.ledger_err_fcdc = rep
            .ledger_err_fcdc
            .max((sim.ledger.total() - e0).abs() / m.energy_unit());
    }
    rep.made = made;
    rep.broken = broken;
    rep.final_speed_cm_s = (sim.vel[0] - sim.vel[1]).norm();
    rep.bonded_at_end = active;
    rep.sliding_yield_fc = m.k_slide * m.xi_slide_crit / m.pair.f_c;
    rep.event_scale_fcdc = m.k_slide * m.xi_slide_crit * speed * dt / m.energy_unit();
    rep
}

/// Impact parameters b − 2r [δ_c]: just inside touch, exactly at touch, just outside,
/// and just inside the break distance 2r + δ_c.
const GRAZE_B: [f64; 4] = [-0.01, 0.0, 0.01, 0.99];

/// Grazing pairs at 0.1, 1, 10 and 100 m/s for each impact parameter of [`GRAZE_B`].
/// - b = 2r − 0.01 δ_c: the chord of d < 2r is 2√(0.04 r δ_c) ≈ 3.6 nm. Up to 10 m/s
///   (≤ 2 nm per step) a step lands in it and the contact is made once; at 0.1 and 1 m/s
///   the JKR attraction then captures the pair (bonded at the end, never broken); at
///   10 m/s the bond stretches to 2r + δ_c and breaks once, the sliding spring at its
///   limit having slowed the relative motion to 809 cm/s. At 100 m/s a step is 19.6 nm
///   and the sampled positions skip the chord (d_min − 2r = +0.0014 δ_c): no contact, as
///   the geometry of the steps says.
/// - b = 2r, 2r + 0.01 δ_c, 2r + 0.99 δ_c: d ≥ b on the straight lines and a contact is
///   made only at d < 2r, so none is made, not even within the break distance; the
///   grains fly on with their velocities unchanged bit for bit.
///
/// Momentum and angular momentum are kept to round-off (measured at most 3.6e-15 of
/// m v and 4.7e-13 of m v b, the latter in free flight over 56 000 steps: positions
/// rounded each step; bounds 1.5e-14 and 2e-12). The ledger error is the first-order
/// error of the make and break events (O(F v Δt), `docs/engine.md` "The energy ledger"),
/// with F up to the sliding yield force k_s ξ_crit = 12.1 F_c once the slip per step
/// passes ξ_crit, so it grows faster than v: 0.011, 0.97 and 428 F_c δ_c at 0.1, 1 and
/// 10 m/s (the last 2.5 k_s ξ_crit v Δt over its two events); each speed has its
/// measured bound (below).
#[test]
fn grazing_pairs_make_and_break_contacts_by_the_geometry() {
    // (relative speed [cm/s], largest ledger error measured over b [F_c δ_c], bound).
    let speeds = [
        (10.0, 0.0108, 0.03),
        (100.0, 0.967, 3.0),
        (1e3, 428.0, 1300.0),
        (1e4, 0.0, 0.0),
    ];
    for b in GRAZE_B {
        for (v, measured, bound) in speeds {
            let rep = graze(b, v, 60_000);
            report!("graze: {rep:?}");
            let what = format!("b − 2r = {b} δ_c, v = {v} cm/s");
            let touches = b < 0.0 && v <= 1e3;
            if touches {
                let captured = v <= 100.0;
                assert_eq!(
                    (rep.made, rep.broken, rep.bonded_at_end),
                    (1, u64::from(!captured), captured),
                    "{what}: {rep:?}"
                );
                assert!(rep.final_speed_cm_s < v, "{what}: {rep:?}");
            } else {
                assert_eq!((rep.made, rep.broken), (0, 0), "{what}: {rep:?}");
                // Every step stays beyond 2r, and beyond b: the lines come no closer, and
                // no step lands exactly at the closest approach.
                assert!(rep.d_min_minus_2r_dc > b.max(0.0), "{what}: {rep:?}");
                assert_eq!(
                    rep.final_speed_cm_s.to_bits(),
                    v.to_bits(),
                    "{what}: {rep:?}"
                );
                assert_eq!(rep.ledger_err_fcdc, 0.0, "{what}: {rep:?}");
            }
            assert!(rep.momentum_err < 1.5e-14, "{what}: {rep:?}");
            assert!(rep.angular_momentum_err < 2e-12, "{what}: {rep:?}");
            assert!(
                rep.ledger_err_fcdc <= bound,
                "{what}: ledger error {:e} F_c δ_c (measured {measured}, bound {bound}): {rep:?}",
                rep.ledger_err_fcdc
            );
        }
    }
}

// ---------------------------------------------------------------------------------------
// Long runs without damping.

fn tetrahedron(m: &Material, speed: f64, spin: f64, seed: u64) -> Sample {
    let d = m.equilibrium_distance();
    let pos = vec![
        V3::new(0.0, 0.0, 0.0),
        V3::new(d, 0.0, 0.0),
        V3::new(0.5 * d, 0.0, 0.75f64.sqrt() * d),
        V3::new(0.5 * d, (2.0f64 / 3.0).sqrt() * d, 0.75f64.sqrt() * d / 3.0),
    ];
    let mut s = Sample::at_rest(m.params.clone(), pos, Provenance::default());
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut rnd = |a: f64| {
        V3::new(
            rng.random_range(-a..a),
            rng.random_range(-a..a),
            rng.random_range(-a..a),
        )
    };
    let mut v: Vec<V3> = (0..4).map(|_| rnd(speed)).collect();
    let mean = v.iter().fold(V3::zeros(), |a, x| a + x) / 4.0;
    v.iter_mut().for_each(|x| *x -= mean);
    s.velocities = v;
    s.angular_velocities = (0..4).map(|_| rnd(spin)).collect();
    s.detect_contacts(m.radius);
    assert_eq!(s.contacts.len(), 6);
    s
}

fn elastic_undamped() -> Effects {
    Effects {
        rolling: Spring::Elastic,
        sliding: Spring::Elastic,
        twisting: Spring::Elastic,
        damping: Damping::None,
        ledger: true,
        ..Effects::default()
    }
}

#[derive(Debug, Default)]
#[allow(dead_code)] // fields are read through Debug in the reports
struct DriftReport {
    steps: usize,
    first_half_max: f64,
    second_half_max: f64,
    last_tenth_mean: f64,
    first_tenth_mean: f64,
    contacts_end: usize,
}

/// Energy drift |E(t) − E(0)| / E_excitation of an undamped elastic tetrahedron.
fn drift(steps: usize, dt_fraction: f64) -> DriftReport {
    let m = Material::silicate();
    let s = tetrahedron(&m, 2.0, 2e4, 7);
    let mut sim = Simulation::new(
        m.clone(),
        elastic_undamped(),
        time_step(&m, dt_fraction).unwrap(),
        &s,
    )
    .unwrap();
    let e0 = sim.ledger.total();
    let scale = sim.ledger.kinetic + sim.ledger.rotational;
    let mut rep = DriftReport {
        steps,
        ..Default::default()
    };
    let tenth = steps / 10;
    for k in 0..steps {
        sim.step().unwrap();
        let e = (sim.ledger.total() - e0).abs() / scale;
        assert!(e.is_finite(), "step {k}");
        if k < steps / 2 {
            rep.first_half_max = rep.first_half_max.max(e);
        } else {
            rep.second_half_max = rep.second_half_max.max(e);
        }
        if k < tenth {
            rep.first_tenth_mean += e / tenth as f64;
        } else if k >= steps - tenth {
            rep.last_tenth_mean += e / tenth as f64;
        }
    }
    assert!(all_finite(&sim));
    rep.contacts_end = sim.contacts();
    rep
}

fn check_drift(r: &DriftReport, tol: f64) {
    report!("drift: {r:?}");
    assert_eq!(r.contacts_end, 6, "a bond broke: {r:?}");
    assert!(r.first_half_max < tol && r.second_half_max < tol, "{r:?}");
    // Not secular: the second half drifts no more than twice the first.
    assert!(
        r.second_half_max <= 2.0 * r.first_half_max + 1e-12,
        "energy error grows: {r:?}"
    );
    assert!(
        r.last_tenth_mean <= 2.0 * r.first_tenth_mean.max(0.5 * r.first_half_max) + 1e-12,
        "{r:?}"
    );
}

#[test]
fn undamped_elastic_tetrahedron_energy_drift_is_bounded_over_1e5_steps() {
    check_drift(&drift(100_000, 0.025), 5e-2);
}

#[test]
#[ignore = "heavy variant (about 30 s): 10⁶ steps"]
fn hard_undamped_energy_drift_million_steps() {
    check_drift(&drift(1_000_000, 0.025), 5e-2);
}

// ---------------------------------------------------------------------------------------
// Δt at and beyond the stability limit.

#[test]
fn time_step_limit_is_enforced_at_the_boundary() {
    let m = Material::silicate();
    let p = m.sliding_period;
    assert!((time_step(&m, MAX_DT_FRACTION).unwrap() / (0.05 * p) - 1.0).abs() < 1e-15);
    for bad in [0.050_000_1, 0.1, 1.0, 0.0, -0.01, f64::NAN, f64::INFINITY] {
        let e = time_step(&m, bad).expect_err(&format!("fraction {bad} accepted"));
        assert!(e.to_string().contains("integrator.dt_fraction"), "{e}");
    }
    let s = tetrahedron(&m, 1.0, 1e4, 1);
    assert!(Simulation::new(m.clone(), elastic_undamped(), 0.05 * p, &s).is_ok());
    for dt in [
        0.05 * p * 1.001,
        10.0 * p,
        0.0,
        -1e-10,
        f64::NAN,
        f64::INFINITY,
    ] {
        match Simulation::new(m.clone(), elastic_undamped(), dt, &s) {
            Err(RunError::Input(e)) => {
                assert!(e.to_string().contains("integrator.dt"), "{e}")
            }
            Err(e) => panic!("dt = {dt:e}: wrong error {e}"),
            Ok(_) => panic!("dt = {dt:e} accepted"),
        }
    }
}

#[test]
fn run_at_the_largest_allowed_dt_is_stable() {
    let r = drift(20_000, MAX_DT_FRACTION);
    report!("dt = 0.05 P_slide: {r:?}");
    assert_eq!(r.contacts_end, 6);
    assert!(r.first_half_max.max(r.second_half_max) < 0.2, "{r:?}");
    assert!(r.second_half_max <= 2.0 * r.first_half_max, "{r:?}");
}

/// Outcome of stepping a configuration that cannot be integrated.
fn step_until_error(sim: &mut Simulation, steps: usize) -> Option<(usize, String)> {
    for k in 0..steps {
        match sim.step() {
            Ok(()) => assert!(
                all_finite(sim),
                "step {k} returned Ok with a non-finite state"
            ),
            Err(RunError::Unstable { message, .. }) => return Some((k, message)),
            Err(e) => panic!("step {k}: unexpected error {e}"),
        }
    }
    None
}

#[test]
fn coincident_grains_stop_with_unstable_not_nan() {
    let m = Material::silicate();
    let s = Sample::at_rest(
        m.params.clone(),
        vec![
            V3::zeros(),
            V3::zeros(),
            V3::new(m.equilibrium_distance(), 0.0, 0.0),
        ],
        Provenance::default(),
    );
    // The set-up accepts the positions (they are finite); the pair's normal is 0/0, so
    // the first predictor step gives a non-finite position and the step stops there.
    let mut sim = Simulation::new(m.clone(), ledger_effects(), default_dt(&m), &s)
        .expect("coincident grains are refused by the first step, not the set-up");
    let (k, msg) = step_until_error(&mut sim, 10).expect("coincident grains ran on");
    report!("coincident grains: step {k}: {msg}");
    assert_eq!(k, 0, "{msg}");
    assert!(msg.contains("non-finite position"), "{msg}");
}

/// With a sliding modifier of 10⁻⁴, P_slide is 100× longer while the normal JKR mode is
/// unchanged: Δt = 0.05 P_slide would be 5 T_n, far above the normal mode's stability
/// limit. Both the dt_fraction path and an explicit Δt are refused, naming T_n.
#[test]
fn time_step_limit_covers_the_normal_mode_of_soft_sliding_materials() {
    let params = MaterialParams {
        sliding_modifier: 1e-4,
        ..MaterialParams::default()
    };
    let m = Material::new(params).unwrap();
    let (name, shortest) = m.shortest_spring_period();
    assert!(name.starts_with("T_n"), "{name}");
    assert_eq!(shortest, m.normal_period);
    let e = time_step(&m, 0.025).expect_err("Δt = 0.025 P_slide accepted");
    assert!(e.to_string().contains("integrator.dt_fraction"), "{e}");
    assert!(e.to_string().contains("T_n"), "{e}");
    let s = tetrahedron(&m, 1.0, 1e4, 2);
    match Simulation::new(m.clone(), elastic_undamped(), 0.05 * m.sliding_period, &s) {
        Err(RunError::Input(e)) => assert!(e.to_string().contains("T_n"), "{e}"),
        Err(e) => panic!("wrong error {e}"),
        Ok(_) => panic!("Δt = 0.05 P_slide = 5 T_n accepted"),
    }
}

/// An extreme rolling (m_r = 8·10⁴) or twisting (m_t = 10⁵) modifier makes a rotational
/// spring the fastest mode: P_roll,w or P_twist,w drops to about a tenth of P_slide, so the
/// default Δt = 0.025 P_slide is a quarter of that period. The limit names the mode and
/// refuses; at the fraction it proposes a spinning elastic tetrahedron conserves energy.
#[test]
fn time_step_limit_covers_stiff_rolling_and_twisting_springs() {
    let cases = [
        (
            "rolling",
            MaterialParams {
                rolling_modifier: 8e4,
                ..MaterialParams::default()
            },
        ),
        (
            "twisting",
            MaterialParams {
                twisting_modifier: 1e5,
                ..MaterialParams::default()
            },
        ),
    ];
    for (mode, params) in cases {
        let m = Material::new(params).unwrap();
        let (name, shortest) = m.shortest_spring_period();
        assert!(name.contains(mode), "{mode}: shortest is {name}");
        assert!(
            shortest < 0.2 * m.sliding_period,
            "{mode}: {name} = {shortest:e}"
        );
        let e = time_step(&m, 0.025).expect_err("default Δt accepted");
        assert!(e.to_string().contains(name), "{mode}: {e}");
        let s = tetrahedron(&m, 1.0, 2e4, 5);
        match Simulation::new(m.clone(), elastic_undamped(), 0.025 * m.sliding_period, &s) {
            Err(RunError::Input(e)) => assert!(e.to_string().contains(name), "{e}"),
            Err(e) => panic!("{mode}: wrong error {e}"),
            Ok(_) => panic!("{mode}: Δt = 0.025 P_slide accepted"),
        }
        // Half the limit, the ratio the default keeps to P_slide.
        let fraction = 0.5 * MAX_DT_FRACTION * shortest / m.sliding_period;
        let dt = time_step(&m, fraction).unwrap();
        let mut sim = Simulation::new(m.clone(), elastic_undamped(), dt, &s).unwrap();
        let e0 = sim.ledger.total();
        let scale = sim.ledger.kinetic + sim.ledger.rotational;
        let mut worst: f64 = 0.0;
        for _ in 0..20_000 {
            sim.step().unwrap();
            worst = worst.max((sim.ledger.total() - e0).abs() / scale);
        }
        report!("{mode}: {name} = {shortest:e} s, Δt = {dt:e} s, energy error {worst:e}");
        assert!(all_finite(&sim), "{mode}");
        assert_eq!(sim.contacts(), 6, "{mode}: a bond broke");
        // Measured 1.8e-3 (rolling) and 2.3e-3 (twisting) of the excitation: bound 6e-3.
        assert!(worst < 6e-3, "{mode}: energy error {worst:e} × E_kin(0)");
    }
}

// ---------------------------------------------------------------------------------------
// Glue κ = 3 with stiff walls.

#[derive(Debug, Default)]
#[allow(dead_code)] // fields are read through Debug in the reports
struct GlueReport {
    grains: usize,
    max_tension_dyn: f64,
    tension_bound_dyn: f64,
    ledger_err_rel: f64,
    ledger_err_fcdc: f64,
    wall_contacts_max: usize,
    broken: u64,
}

const KAPPA3: Glue = Glue {
    kappa_max: 3.0,
    distance_radii: 8.0,
    reference: GlueReference::Midpoint,
    wall_multiplier: 3.0,
};
/// Compression modifier of the stiff plates.
const STIFF: f64 = 4.0;

/// A glued close-packed slab between two stiff glue plates (κ_max = 3, plate adhesion ×3,
/// compression modifier 4): pressed by the top plate for `push_steps`, then pulled apart
/// at `speed` for `pull_steps`. Every step: finite state and a plate tension within
/// N_w · 4 · 3 · F_c,w (the most the wall contacts can pull); the ledger closes relative
/// to the larger of the dissipated energy and the wall work.
fn glued_pull(push_steps: usize, pull_steps: usize, speed: f64) -> GlueReport {
    let m = Material::silicate();
    let params = LatticeParams {
        size_um: [4.0, 3.0, 4.0],
        occupancy: 1.0,
        stacking: Stacking::Abc,
    };
    let s = lattice(&m, &params, 1).unwrap();
    let fx = Effects {
        glue: Some(KAPPA3),
        ledger: true,
        ..Effects::default()
    };
    let mut sim = Simulation::new(m.clone(), fx, default_dt(&m), &s).unwrap();
    let mut bx = fit_box(&sim.pos, &m, 1e-4, false, WallModifiers::default()).unwrap();
    for w in bx.walls.iter_mut() {
        w.glue = true;
        w.modifiers.compression = STIFF;
    }
    bx.walls[1].velocity = V3::new(0.0, -speed, 0.0);
    sim.set_walls(bx.walls).unwrap();
    let mut rep = GlueReport {
        grains: sim.len(),
        ..Default::default()
    };
    let total0 = sim.ledger.total();
    let avail0 = sim.ledger.mechanical() - potential_floor(&sim, 3.0, STIFF * 3.0);
    let fcw = m.wall.f_c * STIFF * KAPPA3.wall_multiplier;
    for k in 0..push_steps + pull_steps {
        if k == push_steps {
            sim.walls[1].velocity = V3::new(0.0, speed, 0.0);
        }
        sim.step().unwrap_or_else(|e| panic!("step {k}: {e}"));
        assert!(all_finite(&sim), "step {k}");
        let tension: f64 = sim
            .walls
            .iter()
            .map(|w| w.force.dot(&w.normal).max(0.0))
            .sum();
        let bound = sim.wall_contacts() as f64 * fcw;
        assert!(
            tension <= bound * (1.0 + 1e-9) + 1e-12 * fcw,
            "step {k}: plate tension {tension:e} dyn above N_w κ_w F_c,w = {bound:e}"
        );
        if tension > rep.max_tension_dyn {
            rep.max_tension_dyn = tension;
            rep.tension_bound_dyn = bound;
        }
        rep.wall_contacts_max = rep.wall_contacts_max.max(sim.wall_contacts());
        let l = &sim.ledger;
        let err = (l.total() - total0).abs();
        let scale = avail0.max(l.external_work.abs()).max(l.dissipated());
        rep.ledger_err_rel = rep.ledger_err_rel.max(err / scale);
        rep.ledger_err_fcdc = rep.ledger_err_fcdc.max(err / m.energy_unit());
    }
    rep.broken = sim.ledger.contacts_broken;
    rep
}

#[test]
fn glue_kappa_3_with_stiff_walls_keeps_tension_bounded_and_the_ledger_closed() {
    let rep = glued_pull(150, 8000, 5.0);
    report!("glue κ=3: {rep:?}");
    assert!(
        rep.wall_contacts_max > 0,
        "the plates never touched: {rep:?}"
    );
    assert!(rep.max_tension_dyn > 0.0, "no tension developed: {rep:?}");
    assert!(rep.broken > 0, "the slab did not break: {rep:?}");
    assert!(rep.ledger_err_rel < 5e-2, "{rep:?}");
}

/// Before any wall contact exists, a glue plate moving at 5 cm/s changes κ(d) of the
/// pairs within 8 r and so their glued potential κU₀; the engine books U₀Δκ as the work
/// of the glue field (`Ledger::glue_work`), so the ledger total stays constant. Without
/// that booking the total drifted by 7.1e-3 F_c δ_c in these 100 steps.
#[test]
fn glue_plate_motion_is_booked_in_the_ledger() {
    let m = Material::silicate();
    let params = LatticeParams {
        size_um: [4.0, 3.0, 4.0],
        occupancy: 1.0,
        stacking: Stacking::Abc,
    };
    let s = lattice(&m, &params, 1).unwrap();
    let fx = Effects {
        glue: Some(KAPPA3),
        ledger: true,
        ..Effects::default()
    };
    let mut sim = Simulation::new(m.clone(), fx, default_dt(&m), &s).unwrap();
    let mut bx = fit_box(&sim.pos, &m, 0.5, false, WallModifiers::default()).unwrap();
    for w in bx.walls.iter_mut() {
        w.glue = true;
    }
    bx.walls[1].velocity = V3::new(0.0, 5.0, 0.0);
    sim.set_walls(bx.walls).unwrap();
    let t0 = sim.ledger.total();
    for _ in 0..100 {
        sim.step().unwrap();
        assert_eq!(sim.wall_contacts(), 0);
    }
    let drift = (sim.ledger.total() - t0) / m.energy_unit();
    report!(
        "glue plate: drift {drift:e} F_c δ_c, glue work {:e} F_c δ_c",
        sim.ledger.glue_work / m.energy_unit()
    );
    // Round-off: measured −6.4e-14 F_c δ_c; bound 3e-13.
    assert!(
        drift.abs() < 3e-13,
        "ledger drift {drift:e} F_c δ_c in 100 steps"
    );
    // The plate really changed the glued bonds: the booked work is the 7.1e-3 F_c δ_c
    // that the total drifted by without it (measured 7.117e-3; bounds ±1e-3).
    let w = sim.ledger.glue_work / m.energy_unit();
    assert!(
        (w - 7.117e-3).abs() < 1e-3,
        "glue work {w:e} F_c δ_c, measured 7.117e-3"
    );
}

// ---------------------------------------------------------------------------------------
// Walls overtaking grains.

#[derive(Debug)]
#[allow(dead_code)] // fields are read through Debug in the reports
enum Overtake {
    Pushed { steps: usize, grain_speed: f64 },
    Detected { step: usize, message: String },
}

/// One silicate grain 0.05 r above a floor (normal +y), the grain moving down at
/// `grain_speed` and the floor up at `wall_speed` [cm/s], with the ledger on.
fn grain_over_floor(wall_speed: f64, grain_speed: f64) -> Simulation {
    let m = Material::silicate();
    let mut s = Sample::at_rest(m.params.clone(), vec![V3::zeros()], Provenance::default());
    s.velocities[0] = V3::new(0.0, -grain_speed, 0.0);
    let mut sim = Simulation::new(m.clone(), ledger_effects(), default_dt(&m), &s).unwrap();
    let mut w = Wall::new("floor", V3::new(0.0, -1.05 * m.radius, 0.0), V3::y()).unwrap();
    w.velocity = V3::new(0.0, wall_speed, 0.0);
    sim.set_walls(vec![w]).unwrap();
    sim
}

/// A grain at rest 0.05 r in front of a wall moving at `wall_speed` toward it (or the
/// grain moving at `grain_speed` toward a resting wall). Every Ok step the grain centre
/// must be in front of the plane; otherwise the step must fail with "behind wall".
fn overtake(wall_speed: f64, grain_speed: f64, steps: usize) -> Overtake {
    let mut sim = grain_over_floor(wall_speed, grain_speed);
    for k in 0..steps {
        match sim.step() {
            Ok(()) => {
                assert!(all_finite(&sim), "step {k}");
                let d = sim.walls[0].distance(&sim.pos[0]);
                assert!(
                    d > 0.0,
                    "wall {wall_speed} cm/s, grain {grain_speed} cm/s: step {k}: the grain is {:.3} r behind the wall and no error was raised",
                    -d / sim.material.radius
                );
            }
            Err(RunError::Unstable { message, .. }) => {
                assert!(message.contains("behind wall"), "{message}");
                return Overtake::Detected { step: k, message };
            }
            Err(e) => panic!("{e}"),
        }
    }
    Overtake::Pushed {
        steps,
        grain_speed: sim.vel[0].y,
    }
}

#[test]
fn a_wall_overtaking_a_grain_pushes_it_or_reports_it() {
    let m = Material::silicate();
    for v in [1e2, 1e3, 1e4, 1e5, 1e6, 1e7] {
        // Long enough for the wall to travel 4 r.
        let steps = ((4.0 * m.radius / (v * default_dt(&m))) as usize).clamp(400, 20_000);
        let o = overtake(v, 0.0, steps);
        report!("wall at {v:e} cm/s: {o:?}");
        // Up to 1000 m/s (0.33 r per step) the wall pushes the grain, which leaves at
        // (1 + e) times the wall speed (measured 1.43, 1.43, 1.30, 1.13 from 1 to 1000 m/s;
        // bounds 1.1–1.5). From 10⁴ m/s (3.3 r per step) the wall is behind the grain's
        // centre after the first step, and that step fails.
        match o {
            Overtake::Pushed { grain_speed, .. } => assert!(
                v <= 1e5 && (1.1 * v..1.5 * v).contains(&grain_speed),
                "wall {v:e} cm/s: the grain left at {grain_speed:e} cm/s"
            ),
            Overtake::Detected { step, .. } => assert!(
                v >= 1e6 && step == 0,
                "wall {v:e} cm/s: reported at step {step}"
            ),
        }
    }
    // A wall that jumps more than the grain in one step (3.3 r per step) must be caught.
    assert!(matches!(overtake(1e6, 0.0, 10), Overtake::Detected { .. }));
    for v in [1e6, 1e7] {
        let o = overtake(0.0, v, 400);
        report!("grain at {v:e} cm/s into a resting wall: {o:?}");
        assert!(matches!(o, Overtake::Detected { .. }), "{v:e} cm/s: {o:?}");
    }
}

/// A grain at speed v into a resting wall and a wall at speed v into a resting grain are
/// the same collision seen from two frames (Galilean invariance): the grain leaves the
/// resting wall at e·v and the moving wall at (1 + e)·v, with the same restitution e.
/// The rebound is inelastic (0 < e < 1) and the kinetic energy lost is, to the ledger's
/// first-order accuracy for impacts, what it books as dissipated once the contact broke.
#[test]
fn restitution_against_a_resting_wall_is_frame_independent_and_booked() {
    let m = Material::silicate();
    let r = m.radius;
    // (speed, e measured, ledger gap measured as a share of ½mv²)
    for (v, e_measured, gap) in [
        (1e2, 0.427_698_8, 3.21e-3),
        (1e3, 0.434_098_8, 1.88e-2),
        (1e4, 0.295_850_8, 3.59e-2),
    ] {
        let steps = ((4.0 * r / (v * default_dt(&m))) as usize).clamp(400, 20_000);
        let Overtake::Pushed {
            grain_speed: pushed,
            ..
        } = overtake(v, 0.0, steps)
        else {
            panic!("wall at {v:e} cm/s: detected")
        };
        // The grain into a resting wall, with the ledger read at the end.
        let mut sim = grain_over_floor(0.0, v);
        for _ in 0..steps {
            sim.step().unwrap();
        }
        assert_eq!(sim.wall_contacts(), 0, "{v:e} cm/s: still in contact");
        let e_rest = sim.vel[0].y / v;
        let e_moving = pushed / v - 1.0;
        report!("{v:e} cm/s: e = {e_rest} (resting wall), {e_moving} (moving wall)");
        // The frames agree to round-off: measured 4.5e-13 (1 m/s), 1.9e-14, 2.0e-15; bound
        // 2e-12.
        assert!(
            (e_rest - e_moving).abs() < 2e-12,
            "{v:e} cm/s: e = {e_rest} against a resting wall, {e_moving} against a moving one"
        );
        assert!(e_rest > 0.0 && e_rest < 1.0, "{v:e} cm/s: e = {e_rest}");
        // Measured to seven digits (the runs are deterministic); a change of the wall
        // contact model or the integrator moves it. Bound 1e-6.
        assert!(
            (e_rest - e_measured).abs() < 1e-6,
            "{v:e} cm/s: e = {e_rest}, was {e_measured}"
        );
        let l = &sim.ledger;
        let lost = 0.5 * m.mass * v * v - l.kinetic - l.rotational;
        let booked = l.dissipated();
        let share = (lost - booked) / (0.5 * m.mass * v * v);
        report!("{v:e} cm/s: kinetic energy lost − dissipation booked = {share:.2e} of ½mv²");
        // The ledger books the impact's damping and the JKR jump at contact creation to
        // first order in Δt over a collision of a few tens of steps: it misses 0.3 % of
        // ½mv² at 1 m/s and 3.6 % at 100 m/s (the same order as the shot into a cake
        // above). Bound: twice the measured gap.
        assert!(
            share.abs() < 2.0 * gap,
            "{v:e} cm/s: kinetic energy lost {lost:e} erg, dissipation booked {booked:e} erg ({share:.2e} of ½mv², measured {gap:e})"
        );
    }
}

#[test]
fn a_grain_placed_behind_a_wall_is_rejected() {
    let m = Material::silicate();
    let r = m.radius;
    let s = Sample::at_rest(
        m.params.clone(),
        vec![V3::zeros(), V3::new(0.0, 50.0 * r, 0.0)],
        Provenance::default(),
    );
    let mut sim = Simulation::new(m.clone(), ledger_effects(), default_dt(&m), &s).unwrap();
    // Grain 1 lies 40 r behind the plane (far outside any contact range).
    let w = Wall::new("lid", V3::new(0.0, 10.0 * r, 0.0), -V3::y()).unwrap();
    match sim.set_walls(vec![w]) {
        Err(RunError::Unstable { message, .. }) => {
            assert!(message.contains("behind wall 'lid'"), "{message}")
        }
        other => panic!("grain behind the wall accepted: {other:?}"),
    }
}

// ---------------------------------------------------------------------------------------
// Degenerate samples.

/// Zero grains are refused with a message naming the sample; one grain is a free body:
/// it moves at constant velocity and spin with no contact made.
#[test]
fn zero_grains_are_refused_and_one_grain_flies_free() {
    let m = Material::silicate();
    let dt = default_dt(&m);
    let empty = Sample::at_rest(m.params.clone(), Vec::new(), Provenance::default());
    match Simulation::new(m.clone(), Effects::default(), dt, &empty) {
        Err(RunError::Input(e)) => assert!(e.to_string().contains("no grains"), "{e}"),
        Err(e) => panic!("wrong error {e}"),
        Ok(_) => panic!("a sample of zero grains was accepted"),
    }
    let mut one = Sample::at_rest(m.params.clone(), vec![V3::zeros()], Provenance::default());
    let v = V3::new(3.0, -1.0, 2.0); // cm/s
    let w = V3::new(1e4, 0.0, -2e4); // rad/s
    one.velocities = vec![v];
    one.angular_velocities = vec![w];
    let mut sim = Simulation::new(m.clone(), Effects::default(), dt, &one).unwrap();
    let steps = 1000;
    for _ in 0..steps {
        sim.step().unwrap();
    }
    let want = v * (steps as f64 * dt);
    report!(
        "one grain: position error {:e} of the distance flown",
        (sim.pos[0] - want).norm() / want.norm()
    );
    // x = v t to the rounding of 1000 position updates: measured 1.6e-14; bound 6e-14.
    assert!(
        (sim.pos[0] - want).norm() <= 6e-14 * want.norm(),
        "{:?}",
        sim.pos[0]
    );
    assert_eq!(sim.vel[0], v);
    assert_eq!(sim.omega[0], w);
    assert_eq!(sim.contacts(), 0);
}
