//! Two-body checks of the grain engine against closed forms.

use dustcal::engine::effects::{Damping, Effects, Spring};
use dustcal::engine::walls::Wall;
use dustcal::engine::{DEFAULT_DT_FRACTION, Simulation};
use dustcal::material::Material;
use dustcal::sample::{Provenance, Sample};
use nalgebra::Vector3;
use std::f64::consts::PI;

type V3 = Vector3<f64>;

fn pair_sample(m: &Material, d: f64) -> Sample {
    let mut s = Sample::at_rest(
        m.params.clone(),
        vec![V3::zeros(), V3::new(d, 0.0, 0.0)],
        Provenance::default(),
    );
    s.detect_contacts(m.radius);
    s
}

fn dt(m: &Material) -> f64 {
    DEFAULT_DT_FRACTION * m.sliding_period
}

/// Pulls grain 1 away from grain 0 at `speed` [cm/s]; returns (max attraction [dyn],
/// stretch d − 2r at which the contact broke [cm]).
fn pull_off(fx: Effects, speed: f64) -> (f64, f64) {
    let m = Material::silicate();
    let s = pair_sample(&m, m.equilibrium_distance());
    let mut sim = Simulation::new(m.clone(), fx, dt(&m), &s).unwrap();
    sim.prescribe(0, V3::zeros(), V3::zeros());
    sim.prescribe(1, V3::new(speed, 0.0, 0.0), V3::zeros());
    assert_eq!(sim.contacts(), 1);
    let mut max_attr = 0.0f64;
    for _ in 0..100_000 {
        sim.step().unwrap();
        max_attr = max_attr.max(-sim.force[1].x);
        if sim.contacts() == 0 {
            let stretch = (sim.pos[1] - sim.pos[0]).norm() - 2.0 * m.radius;
            return (max_attr, stretch);
        }
    }
    panic!("contact never broke");
}

#[test]
fn pull_off_force_is_three_pi_gamma_r_and_break_at_delta_c() {
    let m = Material::silicate();
    let (f, stretch) = pull_off(Effects::none(), 0.5);
    let fc = 3.0 * PI * m.gamma * m.pair.reduced_radius;
    assert!(
        (f / fc - 1.0).abs() < 1e-4,
        "max attraction {f:e} dyn vs F_c {fc:e}"
    );
    assert!(
        (f * 1e-5 - 5.655e-8).abs() < 0.001e-8,
        "F_c in N: {}",
        f * 1e-5
    );
    // The break is detected at the first step beyond δ_c: within one step of travel.
    let step = 0.5 * dt(&m);
    assert!(
        stretch > m.pair.delta_c && stretch <= m.pair.delta_c + step * 1.0001,
        "stretch {stretch:e} vs δc {:e}",
        m.pair.delta_c
    );
}

#[test]
fn wall_contact_pulls_off_at_twice_fc() {
    let m = Material::silicate();
    // A grain resting on a floor at the wall equilibrium overlap δ₀,w.
    let y = m.radius - m.wall.delta0;
    let s = Sample::at_rest(
        m.params.clone(),
        vec![V3::new(0.0, y, 0.0)],
        Provenance::default(),
    );
    let mut sim = Simulation::new(m.clone(), Effects::none(), dt(&m), &s).unwrap();
    sim.set_walls(vec![Wall::new("floor", V3::zeros(), V3::y()).unwrap()])
        .unwrap();
    assert_eq!(sim.wall_contacts(), 1);
    assert!(
        sim.force[0].y.abs() < 1e-9 * m.pair.f_c,
        "equilibrium force {}",
        sim.force[0].y
    );
    sim.prescribe(0, V3::new(0.0, 0.5, 0.0), V3::zeros());
    let mut max_attr = 0.0f64;
    while sim.wall_contacts() > 0 {
        sim.step().unwrap();
        max_attr = max_attr.max(-sim.force[0].y);
        // the wall feels the opposite of the JKR force (no damping here)
        assert!((sim.walls[0].force.y + sim.force[0].y).abs() <= 1e-12 * m.pair.f_c);
    }
    assert!(
        (max_attr / (2.0 * m.pair.f_c) - 1.0).abs() < 1e-4,
        "wall pull-off {max_attr:e} vs 2F_c"
    );
}

/// Energy dissipated by rolling a quarter turn (rolling displacement ξ_r = R(n1+n2)
/// growing to πR/2, the definition of Dominik & Tielens 1997 and Wada et al. 2007):
/// E_roll = 6π²γRξ_crit × m_r.
#[test]
fn rolling_a_quarter_turn_costs_e_roll() {
    let m = Material::silicate();
    let fx = Effects {
        rolling: Spring::Inelastic,
        sliding: Spring::Off,
        twisting: Spring::Off,
        damping: Damping::None,
        ledger: true,
        ..Effects::none()
    };
    let s = pair_sample(&m, m.equilibrium_distance());
    let mut sim = Simulation::new(m.clone(), fx, dt(&m), &s).unwrap();
    // Centres fixed, grains counter-rotating about z: pure rolling (no sliding),
    // |ξ_r| = rθ for each grain's rotation angle θ.
    let w = 2e5; // rad/s
    sim.prescribe(0, V3::zeros(), V3::new(0.0, 0.0, -w));
    sim.prescribe(1, V3::zeros(), V3::new(0.0, 0.0, w));
    let r_red = m.pair.reduced_radius;
    let theta_total = (PI * r_red / 2.0) / m.radius;
    let steps = (theta_total / (w * sim.dt)).round() as u64;
    for _ in 0..steps {
        sim.step().unwrap();
    }
    let path = w * sim.dt * steps as f64 * m.radius;
    let e_roll = 6.0 * PI * PI * m.gamma * r_red * m.xi_roll_crit * m.params.rolling_modifier;
    let diss = sim.ledger.dissipated_rolling;
    let expected = m.k_roll * m.xi_roll_crit * (path - m.xi_roll_crit);
    assert!(
        (diss / expected - 1.0).abs() < 1e-3,
        "dissipated {diss:e} vs kξ(|D|−ξ) {expected:e}"
    );
    assert!(
        (diss / e_roll - 1.0).abs() < 1e-2,
        "dissipated {diss:e} erg vs E_roll {e_roll:e} erg"
    );
    // The spring stays saturated at k_r ξ_crit: torque k_r R ξ_crit.
    let torque = sim.torque[1].norm();
    assert!(
        (torque / (m.k_roll * r_red * m.xi_roll_crit) - 1.0).abs() < 1e-3,
        "torque {torque:e}"
    );
}

/// A small imposed rotation gives the linear spring response; beyond the threshold the
/// response saturates at k ξ_crit and the excess is dissipated as k ξ_crit(|D| − ξ_crit).
type Response = Box<dyn Fn(&Simulation) -> f64>;

fn spring_response(which: &str) {
    let m = Material::silicate();
    let mut fx = Effects {
        rolling: Spring::Off,
        sliding: Spring::Off,
        twisting: Spring::Off,
        damping: Damping::None,
        ledger: true,
        ..Effects::none()
    };
    // axis of rotation and its sign for the two grains
    let (axis, sign1, crit, stiff_disp): (V3, f64, f64, Response) = match which {
        "sliding" => {
            fx.sliding = Spring::Inelastic;
            // co-rotation about z: contact points move in opposite directions → sliding
            (
                V3::z(),
                -1.0,
                m.xi_slide_crit,
                Box::new(|s: &Simulation| s.torque[1].norm() / s.material.radius),
            )
        }
        "rolling" => {
            fx.rolling = Spring::Inelastic;
            // counter-rotation about z: pure rolling; torque = k_r R ξ_r
            let r_red = m.pair.reduced_radius;
            (
                V3::z(),
                1.0,
                m.xi_roll_crit,
                Box::new(move |s: &Simulation| s.torque[1].norm() / r_red),
            )
        }
        "twisting" => {
            fx.twisting = Spring::Inelastic;
            (
                V3::x(),
                1.0,
                m.phi_twist_crit,
                Box::new(|s: &Simulation| s.torque[1].norm()),
            )
        }
        _ => unreachable!(),
    };
    let s = pair_sample(&m, m.equilibrium_distance());
    let mut sim = Simulation::new(m.clone(), fx, dt(&m), &s).unwrap();
    let w = 1e5;
    sim.prescribe(0, V3::zeros(), sign1 * w * axis);
    sim.prescribe(1, V3::zeros(), -w * axis);
    // displacement per step: sliding r(θ1+θ2)·… = 2rθ... measure it from the response
    let (k, per_step) = match which {
        "sliding" => (m.k_slide, 2.0 * m.radius * w * sim.dt),
        "rolling" => (m.k_roll, 2.0 * m.pair.reduced_radius * w * sim.dt),
        _ => (m.k_twist, 2.0 * w * sim.dt),
    };
    // elastic regime: response = k × displacement
    let n_el = ((0.5 * crit) / per_step) as u64;
    for _ in 0..n_el {
        sim.step().unwrap();
    }
    let disp = per_step * n_el as f64;
    let resp = stiff_disp(&sim);
    assert!(
        (resp / (k * disp) - 1.0).abs() < 2e-3,
        "{which}: elastic response {resp:e} vs k·D {:e}",
        k * disp
    );
    assert!(
        sim.ledger.dissipated_sliding
            + sim.ledger.dissipated_twisting
            + sim.ledger.dissipated_rolling
            == 0.0
    );
    // past the threshold: saturated, dissipating k ξ_crit (|D| − ξ_crit)
    let n_tot = ((5.0 * crit) / per_step) as u64;
    for _ in n_el..n_tot {
        sim.step().unwrap();
    }
    let disp = per_step * n_tot as f64;
    let resp = stiff_disp(&sim);
    assert!(
        (resp / (k * crit) - 1.0).abs() < 5e-3,
        "{which}: saturated response {resp:e} vs k·ξc {:e}",
        k * crit
    );
    let diss = sim.ledger.dissipated_sliding
        + sim.ledger.dissipated_twisting
        + sim.ledger.dissipated_rolling;
    let want = k * crit * (disp - crit);
    assert!(
        (diss / want - 1.0).abs() < 1e-2,
        "{which}: dissipated {diss:e} vs {want:e}"
    );
}

#[test]
fn sliding_spring_linear_then_saturated() {
    spring_response("sliding");
}

#[test]
fn rolling_spring_linear_then_saturated() {
    spring_response("rolling");
}

#[test]
fn twisting_spring_linear_then_saturated_on_both_signs() {
    spring_response("twisting");
}

#[test]
fn twisting_limit_applies_to_negative_angles_too() {
    let m = Material::silicate();
    assert_eq!(
        dustcal::engine::contact::twisting::limit(-1.0, m.phi_twist_crit),
        -m.phi_twist_crit
    );
    assert_eq!(
        dustcal::engine::contact::twisting::limit(1.0, m.phi_twist_crit),
        m.phi_twist_crit
    );
    assert_eq!(
        dustcal::engine::contact::twisting::limit(-0.001, m.phi_twist_crit),
        -0.001
    );
}

/// Two grains colliding obliquely well above the sticking speed separate again: the
/// tangential springs are updated from full-step rotations, not half-step velocities
/// (the "synchronized Verlet" trap of LAMMPS #4351).
#[test]
fn fast_oblique_collision_bounces() {
    let m = Material::silicate();
    let fx = Effects {
        damping: Damping::None,
        ledger: true,
        ..Effects::default()
    };
    let gap = 0.02 * m.radius;
    let mut s = Sample::at_rest(
        m.params.clone(),
        vec![
            V3::new(-m.radius - gap, -0.3 * m.radius, 0.0),
            V3::new(m.radius + gap, 0.3 * m.radius, 0.0),
        ],
        Provenance::default(),
    );
    let v = 300.0; // cm/s, ≫ v_stick ≈ 7 cm/s
    s.velocities = vec![V3::new(v, 0.0, 0.0), V3::new(-v, 0.0, 0.0)];
    // Δt/4: at 3 m/s a default step moves 0.6 nm ≫ δ_c, and the make/break jumps of the
    // JKR force give an O(Δt) ledger error.
    let mut sim = Simulation::new(m.clone(), fx, dt(&m) / 4.0, &s).unwrap();
    let mut touched = false;
    for _ in 0..200_000 {
        sim.step().unwrap();
        touched |= sim.contacts() > 0;
        if touched && sim.contacts() == 0 {
            break;
        }
    }
    assert!(touched, "grains never touched");
    assert_eq!(sim.contacts(), 0, "grains stuck together at 3 m/s");
    let e0 = 2.0 * 0.5 * m.mass * v * v;
    let e = sim.kinetic_energy();
    assert!(
        e < e0 && e > 0.5 * e0,
        "kinetic energy after {e:e} vs before {e0:e}"
    );
    let err = (sim.ledger.total() - (e0)).abs() / e0;
    assert!(err < 2e-3, "ledger error {err:e}");
}

/// A grain grazing a wall (shallow angle, spinning, sliding on) gains no energy (the
/// trap of LAMMPS #5007): its mechanical energy never exceeds the initial one beyond the
/// integrator's bounded oscillation, and the ledger closes. Δt = P_slide/200 keeps the
/// velocity-Verlet oscillation of the stiff wall sliding mode (period ≈ 3.3 ns) small.
#[test]
fn grazing_wall_contact_gains_no_energy() {
    let m = Material::silicate();
    let fx = Effects {
        damping: Damping::None,
        ledger: true,
        ..Effects::default()
    };
    let mut s = Sample::at_rest(
        m.params.clone(),
        vec![V3::new(0.0, 1.05 * m.radius, 0.0)],
        Provenance::default(),
    );
    s.velocities = vec![V3::new(200.0, -10.0, 0.0)];
    s.angular_velocities = vec![V3::new(0.0, 0.0, 3e6)];
    let mut sim = Simulation::new(m.clone(), fx, m.sliding_period / 200.0, &s).unwrap();
    sim.set_walls(vec![Wall::new("floor", V3::zeros(), V3::y()).unwrap()])
        .unwrap();
    let e0 = sim.ledger.total();
    let mut touched = false;
    for _ in 0..250_000 {
        sim.step().unwrap();
        touched |= sim.wall_contacts() > 0;
        let e = sim.ledger.mechanical();
        assert!(
            e <= e0 * (1.0 + 1e-3),
            "mechanical energy grew: {e:e} > {e0:e}"
        );
    }
    assert!(touched);
    let err = (sim.ledger.total() - e0).abs() / e0;
    assert!(err < 1e-3, "ledger error {err:e}");
}

#[test]
fn time_step_above_the_stability_limit_is_rejected() {
    let m = Material::silicate();
    let err = dustcal::engine::time_step(&m, 0.06)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("integrator.dt_fraction") && err.contains("0.05"),
        "{err}"
    );
    assert!(dustcal::engine::time_step(&m, 0.05).is_ok());
}

/// Near a glue plate the pair's pull-off force is κ F_c with
/// κ = 1 + (κ_max − 1)(1 − d/8r) at the pair midpoint's distance d from the plate ([P] §4.1).
#[test]
fn glued_pair_pulls_off_at_kappa_fc() {
    use dustcal::engine::effects::Glue;
    let m = Material::silicate();
    let glue = Glue::default();
    for d_radii in [3.0, 6.0, 10.0] {
        let d = d_radii * m.radius;
        // pair parallel to the plate (pulled along x) at height d above it
        let mut s = Sample::at_rest(
            m.params.clone(),
            vec![
                V3::new(0.0, d, 0.0),
                V3::new(m.equilibrium_distance(), d, 0.0),
            ],
            Provenance::default(),
        );
        s.detect_contacts(m.radius);
        let fx = Effects {
            glue: Some(glue),
            ..Effects::none()
        };
        let mut sim = Simulation::new(m.clone(), fx, dt(&m), &s).unwrap();
        let mut plate = Wall::new("bottom", V3::zeros(), V3::y()).unwrap();
        plate.glue = true;
        sim.set_walls(vec![plate]).unwrap();
        sim.prescribe(0, V3::zeros(), V3::zeros());
        sim.prescribe(1, V3::new(0.5, 0.0, 0.0), V3::zeros());
        let mut max_attr = 0.0f64;
        while sim.contacts() > 0 {
            sim.step().unwrap();
            max_attr = max_attr.max(-sim.force[1].x);
        }
        let kappa = 1.0 + (glue.kappa_max - 1.0) * (1.0 - d_radii / glue.distance_radii).max(0.0);
        assert!(
            (max_attr / (kappa * m.pair.f_c) - 1.0).abs() < 1e-4,
            "d = {d_radii} r: {max_attr:e} vs κF_c = {:e}",
            kappa * m.pair.f_c
        );
    }
}
