//! Static compaction, stabilisation, expansion and relaxation (model.md §6.4–6.6).

use dustcal::engine::effects::Effects;
use dustcal::engine::{DEFAULT_DT_FRACTION, Simulation, time_step};
use dustcal::generate::{
    self, CompactionMode, CompactionSpec, Expansion, ExpansionParams, GeneratorSpec, PhiMeasure,
    RelaxDamping, RelaxParams, RelaxSpec, StabiliseParams, TargetReport,
};
use dustcal::material::Material;
use dustcal::observe;
use dustcal::sample::Sample;
use nalgebra::Vector3;

fn rbd(footprint: f64, height: f64) -> GeneratorSpec {
    GeneratorSpec::Rbd {
        footprint_x_um: footprint,
        footprint_z_um: footprint,
        particles: None,
        height_um: Some(height),
        target_phi: None,
        slice_um: None,
        slice_center_um: None,
        // RBD trees standing on the floor are separate fragments: keep them all.
        largest_fragment: false,
    }
}

fn spec(base: GeneratorSpec, mode: CompactionMode, speed: f64, targets: &[f64]) -> CompactionSpec {
    let text = format!(
        "base = {{ method = \"rbd\", footprint_x_um = 1.0, footprint_z_um = 1.0, particles = 1 }}\nmode = \"{}\"\nwall_speed_cm_s = {speed}\ntargets_phi = {targets:?}\n",
        match mode {
            CompactionMode::Uniaxial => "uniaxial",
            CompactionMode::Isotropic => "isotropic",
        }
    );
    let mut s: CompactionSpec = toml::from_str(&text).expect("valid spec");
    s.base = base;
    s
}

fn bits(s: &Sample) -> Vec<u64> {
    s.positions
        .iter()
        .chain(&s.velocities)
        .flat_map(|p| p.iter().map(|x| x.to_bits()).collect::<Vec<_>>())
        .collect()
}

#[test]
fn compaction_reaches_each_target_within_0_01() {
    let m = Material::silicate();
    for (mode, height, targets, measure) in [
        (
            CompactionMode::Isotropic,
            10.0,
            vec![0.2, 0.25],
            PhiMeasure::Bulk,
        ),
        (
            CompactionMode::Uniaxial,
            8.0,
            vec![0.19, 0.22],
            PhiMeasure::Bulk,
        ),
        (CompactionMode::Isotropic, 10.0, vec![0.22], PhiMeasure::Box),
    ] {
        let mut sp = spec(rbd(12.0, height), mode, 20.0, &targets);
        sp.measure = measure;
        let base = sp.base.build(&m, 3, None).unwrap();
        let t = std::time::Instant::now();
        let (s, reports) = generate::compact(&sp, &m, &base, 3, None).unwrap();
        eprintln!(
            "{mode:?} {measure:?}: {} grains, {:.1} s, {:?}",
            s.len(),
            t.elapsed().as_secs_f64(),
            reports
                .iter()
                .map(|r| (
                    r.target_phi,
                    r.phi_reached,
                    r.phi_bulk,
                    r.phi_box,
                    r.n_c,
                    r.steps
                ))
                .collect::<Vec<_>>()
        );
        assert_eq!(reports.len(), targets.len());
        for (r, &t) in reports.iter().zip(&targets) {
            assert!(
                (r.phi_reached - t).abs() < 0.01,
                "{mode:?}: target {t} reached {}",
                r.phi_reached
            );
            let again = match measure {
                PhiMeasure::Bulk => r.phi_bulk,
                PhiMeasure::Box => r.phi_box,
            };
            assert_eq!(again, r.phi_reached);
            assert!(!r.stabilised, "no stabilisation below 0.45");
        }
        // The sample built is the last target's, and no two grains overlap beyond the JKR
        // overlap of the largest wall force carried by a single contact (a strict upper bound:
        // no contact can carry more than the whole wall load in a static pile).
        let last = reports.last().unwrap();
        assert_eq!(s.len(), base.len());
        let bound = generate::jkr_overlap_at_force(&m, last.max_wall_force_dyn);
        let worst = observe::max_overlap(&s, m.radius);
        eprintln!(
            "  max overlap {:.3} δ₀, JKR bound at the wall force {:.3} δ₀, wall pressure {:.1} Pa",
            worst / m.pair.delta0,
            bound / m.pair.delta0,
            last.max_wall_pressure_pa
        );
        assert!(worst <= bound.max(m.pair.delta0) * (1.0 + 1e-9));
        assert!(worst > 0.0);
    }
}

#[test]
fn compaction_is_deterministic_and_writes_its_targets() {
    let m = Material::silicate();
    let dir = std::env::temp_dir().join(format!("dustcal-compaction-{}", std::process::id()));
    let mut sp = spec(
        rbd(10.0, 8.0),
        CompactionMode::Isotropic,
        30.0,
        &[0.18, 0.2],
    );
    sp.save_prefix = Some(dir.join("c_"));
    let full = GeneratorSpec::Compaction(Box::new(sp.clone()));
    let a = full.build(&m, 7, None).unwrap();
    let b = full.build(&m, 7, None).unwrap();
    assert_eq!(bits(&a), bits(&b), "same seed, same sample bit for bit");
    assert_eq!(a.contacts, b.contacts);
    assert_eq!(a.provenance.generator, "compaction");
    let f = dustcal::io::sample_file::read_sample(&dir.join("c_phi0.200.dcs"), None).unwrap();
    assert_eq!(bits(&f), bits(&a));
    assert!(dir.join("c_phi0.180.dcs").exists());
    let csv = std::fs::read_to_string(dir.join("c_targets.csv")).unwrap();
    assert!(csv.starts_with("target_phi,") && csv.contains(",max_wall_pressure_Pa,"));
    assert_eq!(
        csv.lines().count(),
        3,
        "header and two targets, no comment lines"
    );
    assert!(dir.join("c_targets.meta.json").exists(), "the sidecar");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn relaxation_reduces_the_kinetic_energy_below_the_threshold() {
    let m = Material::silicate();
    let base = GeneratorSpec::Bam {
        particles: 300,
        migration: generate::Migration::Random,
        m1: 1.0,
        m2: 0.0,
        trajectory: Default::default(),
        center: Default::default(),
        random_pick: Default::default(),
        fallback_3_to_2: true,
        slice_um: None,
        slice_center_um: None,
        largest_fragment: true,
    }
    .build(&m, 2, None)
    .unwrap();
    let dt = time_step(&m, DEFAULT_DT_FRACTION).unwrap();
    for damping in [RelaxDamping::Velocity, RelaxDamping::Viscoelastic] {
        let mut sim = Simulation::new(m.clone(), Effects::default(), dt, &base).unwrap();
        // Random kick of 5 cm/s per grain (deterministic pattern).
        let vel: Vec<Vector3<f64>> = (0..sim.len())
            .map(|k| {
                let a = k as f64 * 2.399_963;
                5.0 * Vector3::new(a.cos(), (0.7 * a).sin(), (1.3 * a).cos()).normalize()
            })
            .collect();
        sim.set_velocities(vel);
        // Viscoelastic contact damping alone is slow (≈ 0.4 → 8e-3 F_c δ_c in 6e4 steps).
        let threshold = match damping {
            RelaxDamping::Velocity => 1e-5,
            RelaxDamping::Viscoelastic => 2e-2,
        };
        let p = RelaxParams {
            damping,
            ke_per_grain_fcdc: threshold,
            max_steps: 60_000,
            ..RelaxParams::default()
        };
        let before = generate::relax::ke_per_grain_fcdc(&sim);
        let out = generate::relax(&mut sim, &p, None).unwrap();
        eprintln!("{damping:?}: {out:?}");
        assert!(out.converged);
        assert!(before > 0.1 && out.ke_final_fcdc < threshold);
        assert_eq!(sim.velocity_damping, None, "restored");
    }
    // The guard: too few steps fails with a message naming the key, or warns.
    let mut sim = Simulation::new(m.clone(), Effects::default(), dt, &base).unwrap();
    sim.set_velocities(vec![Vector3::new(5.0, 0.0, 0.0); base.len()]);
    let p = RelaxParams {
        max_steps: 10,
        ke_per_grain_fcdc: 1e-12,
        ..RelaxParams::default()
    };
    let e = generate::relax(&mut sim, &p, None).unwrap_err().to_string();
    assert!(e.contains("max_steps"), "{e}");
    let warn = RelaxParams {
        on_max_steps: generate::OnMaxSteps::Warn,
        ..p
    };
    assert!(!generate::relax(&mut sim, &warn, None).unwrap().converged);
    // Through the spec.
    let rs: RelaxSpec = toml::from_str(
        "base = { method = \"lattice\", size_um = [6.0, 6.0, 6.0], occupancy = 0.6 }\n[relax]\nke_per_grain_fcdc = 1e-6\n",
    )
    .unwrap();
    let s = GeneratorSpec::Relax(Box::new(rs))
        .build(&m, 1, None)
        .unwrap();
    assert!(s.provenance.generator.ends_with("+relax"));
}

#[test]
fn spec_parses_from_toml_with_defaults() {
    let text = r#"
method = "compaction"
targets_phi = [0.3, 0.5]
[base]
method = "rbd"
footprint_x_um = 20.0
footprint_z_um = 20.0
particles = 1000
[stabilisation]
disturbance_radii = 0.01
"#;
    let g: GeneratorSpec = toml::from_str(text).unwrap();
    let GeneratorSpec::Compaction(c) = &g else {
        panic!("not a compaction")
    };
    assert_eq!(c.mode, CompactionMode::Uniaxial);
    assert_eq!(c.wall_speed_cm_s, 1.0);
    assert_eq!(c.wall_rolling, 0.001);
    assert_eq!(c.wall_sliding, 0.001);
    assert!(c.stabilise);
    assert_eq!(c.measure, PhiMeasure::Bulk);
    assert_eq!(
        c.stabilisation,
        StabiliseParams {
            disturbance_radii: 0.01,
            ..StabiliseParams::default()
        }
    );
    assert_eq!(c.expansion, ExpansionParams::default());
    let m = Material::silicate();
    g.validate(&m).unwrap();
    let bad = text.replace("[0.3, 0.5]", "[0.9]");
    let g: GeneratorSpec = toml::from_str(&bad).unwrap();
    assert!(
        g.validate(&m)
            .unwrap_err()
            .to_string()
            .contains("targets_phi")
    );
    assert!(toml::from_str::<GeneratorSpec>(&text.replace("[base]", "typo = 1\n[base]")).is_err());
}

/// Compacts an RBD cube isotropically to bulk φ 0.50, then measures the expansion after
/// the walls are removed, raw and stabilised; returns (raw, stabilised, report).
fn expansion_case(edge_um: f64, speed: f64) -> (Expansion, Expansion, TargetReport) {
    let m = Material::silicate();
    let mut sp = spec(
        rbd(edge_um, edge_um),
        CompactionMode::Isotropic,
        speed,
        &[0.5],
    );
    sp.measure_expansion = true;
    let base = sp.base.build(&m, 1, None).unwrap();
    let t = std::time::Instant::now();
    let (_, reports) = generate::compact(&sp, &m, &base, 1, None).unwrap();
    let r = reports[0].clone();
    let raw = r.expansion_raw.unwrap();
    let stab = r.expansion_stabilised.unwrap();
    let st = r.stabilisation.unwrap();
    eprintln!(
        "{} grains, {edge_um} µm, {speed} cm/s, {:.0} s: loaded φ_bulk {:.4} (box {:.4}), wall pressure {:.3e} Pa, max overlap {:.1} δ₀, n_c {:.2}; stabilised: {} round(s), δ_max {:.4} r, wall pressure left {:.3e} Pa, max overlap {:.2} δ₀, n_c {:.2}",
        base.len(),
        t.elapsed().as_secs_f64(),
        r.phi_bulk,
        r.phi_box,
        r.max_wall_pressure_pa,
        r.max_overlap_cm / m.pair.delta0,
        r.n_c,
        st.rounds,
        st.disturbance_cm / m.radius,
        st.max_wall_pressure_pa,
        r.max_overlap_final_cm / m.pair.delta0,
        r.n_c_final,
    );
    for (name, e) in [("raw", &raw), ("stabilised", &stab)] {
        eprintln!(
            "  {name}: φ_bulk {:.4} → {:.4}, φ in the fixed cuboid {:.4}, ΔV/V {:.4}, Δh/h {:.4}",
            e.phi_bulk_before,
            e.phi_bulk_after,
            e.phi_fixed_after,
            e.volume_expansion(),
            e.height_ratio - 1.0
        );
    }
    assert!(r.stabilised);
    (raw, stab, r)
}

/// The claim of [P] §3.1: a sample compacted to φ 0.5 stores elastic energy in its
/// contacts (force chains with overlaps of tens of δ₀) and, freed of its walls, disrupts;
/// stabilised (disturbance + damping in a box, model.md §6.5) it keeps its volume.
/// Measured (16 µm, 583 grains, 10 cm/s): wall pressure 1.7 MPa, raw ΔV/V ≈ 57 and φ in
/// the fixed cuboid 0.50 → 0.04; stabilised in 2 rounds, ΔV/V ≈ 1e-4.
#[test]
#[ignore = "slow: compaction of 583 grains to φ 0.5 and two expansion runs, ~30–75 s"]
fn stabilised_samples_expand_less() {
    let (raw, stab, r) = expansion_case(16.0, 10.0);
    check_expansion_claim(&raw, &stab, &r);
}

/// The same at the paper's wall speed, 1 cm/s ([P] §3.1): the load at φ 0.5 is lower
/// (2.2·10⁵ Pa) but the released sample still disrupts. Measured: raw ΔV/V ≈ 3.6, φ in
/// the fixed cuboid 0.50 → 0.31; stabilised in one round, ΔV/V ≈ 2e-4.
#[test]
#[ignore = "slow: compaction of 583 grains at 1 cm/s (1.5·10⁶ steps), ~5–10 min"]
fn stabilised_samples_expand_less_at_the_paper_speed() {
    let (raw, stab, r) = expansion_case(16.0, 1.0);
    check_expansion_claim(&raw, &stab, &r);
}

/// The same claim on a small cake (192 grains, 20 cm/s; CI-sized, ~10 s). Measured: wall
/// pressure 3.3·10⁵ Pa, raw ΔV/V ≈ 4.1 and φ in the fixed cuboid 0.50 → 0.41; stabilised
/// in one round, ΔV/V ≈ 1e-4. The raw break-up is chaotic: with the pair forces summed in
/// another order (round-off only) it gave ΔV/V ≈ 5.7 and φ 0.50 → 0.28.
#[test]
fn compact_samples_disrupt_unless_stabilised() {
    let (raw, stab, r) = expansion_case(12.0, 20.0);
    check_expansion_claim(&raw, &stab, &r);
}

fn check_expansion_claim(raw: &Expansion, stab: &Expansion, r: &TargetReport) {
    // Loaded past jamming: the walls carry ≳ 10⁵ Pa.
    assert!(r.max_wall_pressure_pa > 1e5, "{r:?}");
    // Raw: the stored energy breaks the sample up; much of it leaves the cuboid it filled
    // (how much is chaotic: a φ drop of 0.10–0.22 measured on the small cake).
    assert!(raw.volume_expansion() > 1.0, "{raw:?}");
    assert!(raw.phi_fixed_after < raw.phi_bulk_before - 0.05, "{raw:?}");
    // Stabilised: the load is gone (< 1 % of the loaded wall pressure, below 0.01 p_c)...
    let st = r.stabilisation.unwrap();
    assert!(st.unloaded, "{st:?}");
    assert!(
        st.max_wall_pressure_pa < 0.01 * r.max_wall_pressure_pa,
        "{r:?}"
    );
    // ... and without walls the sample keeps its volume to 1 % and its φ to 0.01.
    assert!(stab.volume_expansion().abs() < 0.01, "{stab:?}");
    assert!(
        (stab.phi_fixed_after - stab.phi_bulk_before).abs() < 0.01,
        "{stab:?}"
    );
    // The box keeps the volume during the stabilisation; the bulk φ (centres in the centre
    // bounding box shrunk by 2r) moves with the rearranged surface (measured −0.044…+0.021).
    assert!(
        (stab.phi_bulk_before - r.phi_bulk).abs() < 0.06,
        "{stab:?} {r:?}"
    );
}

/// Diagnostic trace of a uniaxial compaction (prints φ_bulk, φ_box, bbox every 20 000 steps).
#[test]
#[ignore = "diagnostic: prints a uniaxial compaction trace, ~2 min"]
fn trace_uniaxial() {
    use dustcal::engine::box_walls;
    let m = Material::silicate();
    let base = rbd(22.0, 12.0).build(&m, 1, None).unwrap();
    let dt = time_step(&m, DEFAULT_DT_FRACTION).unwrap();
    let mut sim = Simulation::new(m.clone(), Effects::default(), dt, &base).unwrap();
    let bx = box_walls::fit_box(&sim.pos, &m, 1e-4, true, Default::default()).unwrap();
    sim.set_walls(bx.walls).unwrap();
    sim.walls[1].velocity = Vector3::new(0.0, -10.0, 0.0);
    for k in 0..400_000u64 {
        if k % 20_000 == 0 {
            let bb = observe::centre_bounding_box(&sim.pos).unwrap();
            let size = box_walls::interior(&sim.walls, (0.0, 0.0));
            eprintln!(
                "step {k}: phi_bulk {:.4} phi_box {:.4} bbox {:?} box {:?} n_c {:.2}",
                observe::phi_bulk_of(&sim.pos, &m, 2.0),
                box_walls::phi_box(sim.len(), &m, &size),
                (bb.size() / 1e-4).as_slice().to_vec(),
                (size / 1e-4).as_slice().to_vec(),
                sim.coordination_number()
            );
            if size.y < 4.0 * m.radius {
                break;
            }
        }
        sim.step().unwrap();
    }
}
