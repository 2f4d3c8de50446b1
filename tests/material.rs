//! Derived constants against the table of model.md §1.3 (values for Silicate.mat), to 0.1 %.

use dustcal::material::{Material, MaterialParams, TwistingStiffness, WallRollingStiffness};

/// Within 0.1 %, or within half a unit of the last digit printed in the table (several
/// entries are given to three significant digits only).
fn close(name: &str, got: f64, want: f64) {
    let digits = format!("{want:e}")
        .split('e')
        .next()
        .unwrap()
        .replace(['.', '-'], "")
        .len() as i32;
    let half_unit = 0.5 * 10f64.powi(want.abs().log10().floor() as i32 - digits + 1);
    let tol = (1e-3 * want.abs()).max(half_unit);
    assert!(
        (got - want).abs() <= tol,
        "{name}: {got:e} vs {want:e} (±{tol:e})"
    );
}

#[test]
fn derived_constants_match_the_reference_table() {
    let m = Material::silicate();
    close("E*", m.young_reduced, 2.780e11);
    close("G", m.shear_modulus, 2.308e11);
    close("G*", m.shear_modulus_reduced, 6.305e10);
    close("K", m.bulk_modulus, 2.727e11);
    close("a0", m.pair.a0, 1.2233e-6);
    close("delta0", m.pair.delta0, 1.663e-8);
    close("delta_c", m.pair.delta_c, 1.3725e-8);
    close("F_c", m.pair.f_c, 5.655e-3);
    close("F_c delta_c", m.energy_unit(), 7.761e-11);
    close("m", m.mass, 2.398e-12);
    close("I", m.moment_of_inertia, 3.453e-21);
    close("k_r", m.k_roll, 6.03e3);
    close("k_s", m.k_slide, 1.543e6);
    close("k_t", m.k_twist, 1.126e-6);
    close("xi_s,crit", m.xi_slide_crit, 4.45e-8);
    close("phi_t,crit", m.phi_twist_crit, 0.0199);
    close("xi_r,crit", m.xi_roll_crit, 2e-7);
    close("c_v", m.visco_constant, 240.5);
    close("t_c", m.t_c, 2.41e-9);
    close("T_normal", m.normal_period, 1.52e-8);
    close("P_slide", m.sliding_period, 7.83e-9);
    close("d_eq", m.equilibrium_distance(), 2.0 * 6e-5 - 1.663e-8);
    // walls, R_w = r
    close("a0,w", m.wall.a0, 1.942e-6);
    close("delta_c,w", m.wall.delta_c, 1.729e-8);
    close("delta0,w", m.wall.delta0, 2.09e-8);
    close("F_c,w", m.wall.f_c, 2.0 * 5.655e-3);
    close("k_s,w", m.k_slide_wall, 2.45e6);
    close("k_r,w", m.k_roll_wall, 6.03e3);
    close("xi_s,crit,w", m.xi_slide_crit_wall, 7.07e-8);
    close(
        "k_t,w",
        m.k_twist_wall,
        8.0 / 5.0 * 6.305e10 * 1.942e-6f64.powi(3) * 16.0 / 3.0 * 5.0 / 8.0,
    );
}

#[test]
fn documented_variants_of_k_t_and_k_rw() {
    let m = Material::new(MaterialParams {
        twisting_stiffness: TwistingStiffness::PaperEra,
        wall_rolling_stiffness: WallRollingStiffness::Original,
        ..MaterialParams::default()
    })
    .unwrap();
    close("k_t paper-era", m.k_twist, 6.16e-7);
    close("k_r,w original", m.k_roll_wall, 1.21e4);
}

#[test]
fn impossible_materials_are_rejected_naming_the_field() {
    for (params, field) in [
        (
            MaterialParams {
                poisson_ratio: 0.5,
                ..Default::default()
            },
            "material.poisson_ratio",
        ),
        (
            MaterialParams {
                poisson_ratio: -1.0,
                ..Default::default()
            },
            "material.poisson_ratio",
        ),
        (
            MaterialParams {
                radius_um: 0.0,
                ..Default::default()
            },
            "material.radius_um",
        ),
        (
            MaterialParams {
                density_g_cm3: f64::NAN,
                ..Default::default()
            },
            "material.density_g_cm3",
        ),
        (
            MaterialParams {
                young_modulus_gpa: -5.0,
                ..Default::default()
            },
            "material.young_modulus_gpa",
        ),
        (
            MaterialParams {
                rolling_modifier: 0.0,
                ..Default::default()
            },
            "material.rolling_modifier",
        ),
        (
            MaterialParams {
                surface_energy_mj_m2: f64::INFINITY,
                ..Default::default()
            },
            "material.surface_energy_mj_m2",
        ),
    ] {
        let err = Material::new(params).unwrap_err().to_string();
        assert!(err.starts_with(field), "{err}");
    }
}

/// The spring periods that bound Δt, each 2π√(inertia/stiffness) of one grain against a
/// fixed partner, from the table's I, k_r, k_t, k_t,w (hand arithmetic: R = 0.3 µm, r = 0.6 µm):
/// rolling torque k_r R² per radian for a pair, k_r,w r² against a wall.
#[test]
fn spring_periods_of_the_silicate() {
    let m = Material::silicate();
    let p: std::collections::BTreeMap<&str, f64> = m.spring_periods().into_iter().collect();
    close("P_slide", p["P_slide (pair sliding)"], 7.83e-9);
    close("T_n", p["T_n (pair normal)"], 1.52e-8);
    close("P_roll", p["P_roll (pair rolling)"], 1.585e-7);
    close("P_twist", p["P_twist (pair twisting)"], 3.479e-7);
    close("P_roll,w", p["P_roll,w (wall rolling)"], 7.924e-8);
    close("P_twist,w", p["P_twist,w (wall twisting)"], 2.353e-7);
    // At the paper's modifiers sliding is the fastest mode, so Δt = 0.025 P_slide holds.
    assert_eq!(m.shortest_spring_period().0, "P_slide (pair sliding)");
}
