//! Fitting: recovery of known parameters, calibrated uncertainties, weights,
//! and clear errors for bad input.

use dustcal_calibration::fit::{
    BootstrapKind, BootstrapOptions, CovarianceScaling, FitOptions, Weighting,
};
use dustcal_calibration::laws;
use dustcal_calibration::{Model, PhiRange, StrengthPoint, StrengthTable, fit};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn point(phi: f64, s: f64, std: f64, runs: u32, line: u64) -> StrengthPoint {
    StrengthPoint {
        phi,
        strength_pa: s,
        strength_std_pa: std,
        runs,
        variant: None,
        method: None,
        line,
    }
}

/// Exact samples of `f` on `phis` with a 5 % per-run std and 6 runs.
fn exact_table(phis: &[f64], f: impl Fn(f64) -> f64) -> StrengthTable {
    let pts = phis
        .iter()
        .enumerate()
        .map(|(i, &p)| point(p, f(p), 0.05 * f(p), 6, i as u64 + 2))
        .collect();
    StrengthTable::from_points("exact", pts)
}

fn grid(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64)
        .collect()
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// Standard normal by Box–Muller (independent of the crate's own generator).
fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

#[test]
fn exact_power_law_recovered_and_start_agrees() {
    let (a, b) = (12.6e3, 1.77);
    let t = exact_table(&grid(0.15, 0.45, 7), |p| a * p.powf(b));
    let r = fit(&t, &Model::PowerLaw, &FitOptions::default()).unwrap();
    assert!(rel(r.params[0], a) < 1e-8, "a = {}", r.params[0]);
    assert!(rel(r.params[1], b) < 1e-8, "b = {}", r.params[1]);
    // On exact data the log-log start is already the optimum.
    assert!(rel(r.start[0], r.params[0]) < 1e-8 && rel(r.start[1], r.params[1]) < 1e-8);
    assert!(r.chi2 < 1e-12, "chi2 = {}", r.chi2);
    assert_eq!((r.points, r.dof, r.runs), (7, 5, 42));
    assert_eq!(r.param("a"), Some(r.params[0]));
}

#[test]
fn paper_laws_sampled_on_paper_range_are_recovered() {
    // T_SC, T_BAM, T and S of [P] §4–5, sampled at φ = 0.15 … 0.55 (rows ≥ 0.5 are
    // dropped by the default filter) and perturbed above 0.5 to prove the filter.
    type Law = fn(f64) -> f64;
    let cases: [(Law, f64, f64); 4] = [
        (laws::tensile_md_sc_pa, 13.4e3, 1.62),
        (laws::tensile_md_bam_pa, 11.2e3, 1.88),
        (laws::tensile_md_all_pa, 12.6e3, 1.77),
        (laws::shear_md_pa, 21.7e3, 2.65),
    ];
    for (law, a, b) in cases {
        let phis = [0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55];
        let t = exact_table(&phis, |p| if p >= 0.5 { 0.3 * law(p) } else { law(p) });
        let r = fit(&t, &Model::PowerLaw, &FitOptions::default()).unwrap();
        assert_eq!(r.points, 7);
        assert!(
            rel(r.params[0], a) < 1e-8 && rel(r.params[1], b) < 1e-8,
            "{:?}",
            r.params
        );
    }
}

#[test]
fn one_sigma_intervals_cover_truth_at_nominal_rate() {
    // 400 independent noisy data sets; with correct weights the fraction of
    // |θ̂ − θ| ≤ σ̂ should be ≈ 0.683 (0.66 for the scaled covariance with 10
    // dof). Binomial sd is 0.023, so 0.68 ± 0.07 is a 3σ band that a biased or
    // mis-scaled covariance (e.g. off by √2) fails.
    let (a, b) = (21.7e3, 2.65);
    let phis = grid(0.12, 0.48, 12);
    let mut rng = ChaCha8Rng::seed_from_u64(2013);
    let trials = 400;
    for scaling in [CovarianceScaling::Scaled, CovarianceScaling::Absolute] {
        let (mut cover_a, mut cover_b, mut chi2_sum) = (0, 0, 0.0);
        for _ in 0..trials {
            let pts = phis
                .iter()
                .enumerate()
                .map(|(i, &p)| {
                    let truth = a * p.powf(b);
                    let sd = 0.2 * truth; // per-run scatter
                    let runs = 6;
                    let mean = truth + sd / f64::from(runs).sqrt() * gauss(&mut rng);
                    point(p, mean, sd, runs, i as u64 + 2)
                })
                .collect();
            let t = StrengthTable::from_points("noisy", pts);
            let opts = FitOptions {
                scaling,
                ..Default::default()
            };
            let r = fit(&t, &Model::PowerLaw, &opts).unwrap();
            cover_a += usize::from((r.params[0] - a).abs() <= r.stderr[0]);
            cover_b += usize::from((r.params[1] - b).abs() <= r.stderr[1]);
            chi2_sum += r.chi2_red;
        }
        let (ca, cb) = (
            cover_a as f64 / trials as f64,
            cover_b as f64 / trials as f64,
        );
        assert!(
            (ca - 0.68).abs() < 0.07,
            "{scaling:?}: coverage of a = {ca}"
        );
        assert!(
            (cb - 0.68).abs() < 0.07,
            "{scaling:?}: coverage of b = {cb}"
        );
        // Mean reduced χ² is 1 with sd √(2/10)/√400 ≈ 0.022.
        let mean_chi2 = chi2_sum / trials as f64;
        assert!((mean_chi2 - 1.0).abs() < 0.1, "mean χ²_red = {mean_chi2}");
    }
}

#[test]
fn weighted_fit_discounts_a_point_with_large_error() {
    // Exact power law except one point 3× too strong but with a huge std:
    // inverse-variance weights ignore it; unweighted least squares is pulled up.
    let (a, b) = (13.4e3, 1.62);
    let phis = grid(0.15, 0.45, 7);
    let pts = phis
        .iter()
        .enumerate()
        .map(|(i, &p)| {
            let s = a * p.powf(b);
            if i == 6 {
                point(p, 3.0 * s, 1e3 * s, 6, 8)
            } else {
                point(p, s, 0.01 * s, 6, i as u64 + 2)
            }
        })
        .collect();
    let t = StrengthTable::from_points("outlier", pts);
    let w = fit(&t, &Model::PowerLaw, &FitOptions::default()).unwrap();
    let u = fit(
        &t,
        &Model::PowerLaw,
        &FitOptions {
            weighting: Weighting::Unweighted,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(w.weighting, Weighting::InverseVariance);
    assert!(rel(w.params[1], b) < 1e-4, "weighted b = {}", w.params[1]);
    // The outlier sits at the largest φ, so it steepens the unweighted law.
    assert!(u.params[1] > b + 0.5, "unweighted b = {}", u.params[1]);
    // The weighted curve passes through the truth at the outlier's φ, leaving
    // it a residual of 2 S but only ~0.002 of its standard error.
    let r = w.residuals.iter().find(|r| r.line == 8).unwrap();
    assert!(rel(r.fitted_pa, r.observed_pa / 3.0) < 1e-4, "{r:?}");
    assert!(r.weighted.abs() < 0.01, "{r:?}");
}

#[test]
fn guttler_fit_recovers_p_m_and_delta() {
    let (p_m, delta) = (20e3, 0.7);
    let phis = grid(0.15, 0.55, 9);
    let f = |p: f64| laws::guttler_pa(p, p_m, delta, laws::PHI_1, laws::PHI_2);
    let t = exact_table(&phis, f);
    let opts = FitOptions {
        phi_range: PhiRange::ALL,
        ..Default::default()
    };
    let r = fit(&t, &Model::GUTTLER_FIXED, &opts).unwrap();
    assert!(
        rel(r.params[0], p_m) < 1e-8 && rel(r.params[1], delta) < 1e-8,
        "{:?}",
        r.params
    );
    assert_eq!(r.names, ["p_m", "delta"]);

    // φ₁, φ₂ free: data generated with φ₁ = 0.10, φ₂ = 0.60, start from 0.12, 0.58.
    let g = |p: f64| laws::guttler_pa(p, p_m, delta, 0.10, 0.60);
    let t = exact_table(&grid(0.13, 0.57, 12), g);
    let model = Model::Guttler {
        phi_1: laws::PHI_1,
        phi_2: laws::PHI_2,
        free_phi: true,
    };
    let r = fit(&t, &model, &opts).unwrap();
    let want = [p_m, delta, 0.10, 0.60];
    for (k, w) in want.iter().enumerate() {
        assert!(rel(r.params[k], *w) < 1e-6, "param {k}: {:?}", r.params);
    }

    // The published Σ_SPH law itself is recovered exactly.
    let t = exact_table(&grid(0.15, 0.55, 9), laws::sigma_sph_pa);
    let r = fit(&t, &Model::GUTTLER_FIXED, &opts).unwrap();
    assert!(rel(r.params[0], laws::P_M_PA) < 1e-8 && rel(r.params[1], laws::DELTA) < 1e-8);
}

#[test]
fn exponential_fit_recovers_tensile_sph() {
    let t = exact_table(&grid(0.15, 0.55, 9), laws::tensile_sph_pa);
    let opts = FitOptions {
        phi_range: PhiRange::ALL,
        ..Default::default()
    };
    let r = fit(&t, &Model::Exponential, &opts).unwrap();
    assert!(
        rel(r.params[0], 2.8) < 1e-8 && rel(r.params[1], 1.48) < 1e-8,
        "{:?}",
        r.params
    );
}

#[test]
fn bootstrap_is_deterministic_and_agrees_with_covariance() {
    // 50 runs per row: the resampled standard deviations (hence weights) are
    // then nearly exact and the runs bootstrap must reproduce the Jacobian
    // covariance. (With few runs it is wider: weights estimated from n runs
    // inflate the estimator's variance, by ≈ (n−2)/(n−4) for a weighted mean.)
    let (a, b) = (12.6e3, 1.77);
    let runs = 50;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let pts = grid(0.12, 0.48, 10)
        .iter()
        .enumerate()
        .map(|(i, &p)| {
            let s = a * p.powf(b);
            let sem = 0.1 / f64::from(runs).sqrt();
            point(
                p,
                s * (1.0 + sem * gauss(&mut rng)),
                0.1 * s,
                runs,
                i as u64 + 2,
            )
        })
        .collect();
    let t = StrengthTable::from_points("boot", pts);
    let opts = FitOptions {
        bootstrap: Some(BootstrapOptions {
            resamples: 400,
            seed: 11,
            kind: None,
        }),
        scaling: CovarianceScaling::Absolute,
        ..Default::default()
    };
    let r1 = fit(&t, &Model::PowerLaw, &opts).unwrap();
    let r2 = fit(&t, &Model::PowerLaw, &opts).unwrap();
    let b1 = r1.bootstrap.as_ref().unwrap();
    assert_eq!(b1, r2.bootstrap.as_ref().unwrap());
    assert_eq!(b1.kind, BootstrapKind::Runs);
    assert_eq!(b1.resamples + b1.failed, 400);
    for k in 0..2 {
        // Both estimate the same sampling spread; 400 resamples give ~3.5 % noise
        // on the bootstrap std.
        let ratio = b1.std[k] / r1.stderr[k];
        assert!((0.85..1.18).contains(&ratio), "param {k}: ratio {ratio}");
        assert!(b1.p16[k] < r1.params[k] && r1.params[k] < b1.p84[k]);
    }
    // A different seed gives a different (but similar) answer.
    let mut o3 = opts.clone();
    o3.bootstrap.as_mut().unwrap().seed = 12;
    let r3 = fit(&t, &Model::PowerLaw, &o3).unwrap();
    assert_ne!(r3.bootstrap.unwrap().std, b1.std);

    // Points bootstrap runs too.
    let mut o4 = opts.clone();
    o4.bootstrap.as_mut().unwrap().kind = Some(BootstrapKind::Points);
    let b4 = fit(&t, &Model::PowerLaw, &o4).unwrap().bootstrap.unwrap();
    assert_eq!(b4.kind, BootstrapKind::Points);
    assert!(b4.std.iter().all(|s| s.is_finite() && *s > 0.0));
}

fn err(csv: &str, model: Model, opts: &FitOptions) -> String {
    match StrengthTable::from_csv_reader(csv.as_bytes(), "in.csv") {
        Err(e) => e.to_string(),
        Ok(t) => fit(&t, &model, opts).unwrap_err().to_string(),
    }
}

#[test]
fn bad_input_gives_clear_errors() {
    let head = "phi,strength_Pa,strength_std_Pa,runs\n";
    let d = FitOptions::default();
    // Fewer points than parameters (+1 for an uncertainty).
    let m = err(
        &format!("{head}0.2,700,10,6\n0.3,1500,10,6\n"),
        Model::PowerLaw,
        &d,
    );
    assert!(
        m.contains("needs at least 3") && m.contains("only 2"),
        "{m}"
    );
    // φ ≤ 0 and ≥ 1.
    let m = err(
        &format!("{head}0.2,700,10,6\n0,1,1,1\n"),
        Model::PowerLaw,
        &d,
    );
    assert!(m.contains("line 3") && m.contains("`phi`"), "{m}");
    let m = err(&format!("{head}1.2,700,10,6\n"), Model::PowerLaw, &d);
    assert!(m.contains("line 2") && m.contains("0 < phi < 1"), "{m}");
    // Non-positive strength for a power law.
    let m = err(
        &format!("{head}0.2,700,10,6\n0.3,-5,10,6\n0.4,2000,10,6\n0.45,2500,10,6\n"),
        Model::PowerLaw,
        &d,
    );
    assert!(
        m.contains("line 3") && m.contains("strength_Pa") && m.contains("power"),
        "{m}"
    );
    // NaN.
    let m = err(&format!("{head}0.2,700,NaN,6\n"), Model::PowerLaw, &d);
    assert!(
        m.contains("line 2") && m.contains("strength_std_Pa") && m.contains("finite"),
        "{m}"
    );
    // Empty range after filtering.
    let m = err(
        &format!("{head}0.52,700,10,6\n0.55,900,10,6\n"),
        Model::PowerLaw,
        &d,
    );
    assert!(m.contains("no rows") && m.contains("--phi-max"), "{m}");
    // Mixed zero/positive std.
    let m = err(
        &format!("{head}0.2,700,10,6\n0.3,1500,0,1\n0.4,2000,10,6\n0.45,2500,10,6\n"),
        Model::PowerLaw,
        &d,
    );
    assert!(m.contains("line 3") && m.contains("--unweighted"), "{m}");
    // Güttler needs φ₁ < φ < φ₂.
    let m = err(
        &format!("{head}0.11,700,10,6\n0.3,1500,10,6\n0.4,2000,10,6\n0.45,2500,10,6\n"),
        Model::GUTTLER_FIXED,
        &d,
    );
    assert!(
        m.contains("line 2") && m.contains("phi_1 < phi < phi_2"),
        "{m}"
    );
    // All rows at one φ.
    let m = err(
        &format!("{head}0.2,700,10,6\n0.2,750,10,6\n0.2,720,10,6\n"),
        Model::PowerLaw,
        &d,
    );
    assert!(m.contains("distinct phi"), "{m}");
}

#[test]
fn zero_std_everywhere_falls_back_to_unweighted() {
    let head = "phi,strength_Pa,strength_std_Pa,runs\n";
    let csv = format!("{head}0.2,730,0,1\n0.3,1496,0,1\n0.4,2489,0,1\n0.45,3066,0,1\n");
    let t = StrengthTable::from_csv_reader(csv.as_bytes(), "z.csv").unwrap();
    let r = fit(&t, &Model::PowerLaw, &FitOptions::default()).unwrap();
    assert_eq!(r.weighting, Weighting::Unweighted);
    // The rows are T_MD_all rounded to 1 Pa: the fit returns 12.6 kPa, 1.77.
    assert!(
        rel(r.params[0], 12.6e3) < 2e-3 && rel(r.params[1], 1.77) < 2e-3,
        "{:?}",
        r.params
    );
    assert!(r.stderr.iter().all(|s| s.is_finite() && *s > 0.0));
}
