//! Sample generators: RBD, BAM, lattice, slicing, observables, the `[sample]` spec.

use dustcal::generate::{
    self, BamParams, GeneratorSpec, LatticeParams, Migration, RbdAmount, RbdParams, Stacking,
    Trajectory, bam, bam_with_stats, largest_fragment, lattice, rbd, rbd_bulk_cuboid, slice_cuboid,
};
use dustcal::material::{CM_PER_UM, Material};
use dustcal::observe::{self, Cuboid};
use dustcal::sample::Sample;
use nalgebra::Vector3;
use proptest::prelude::*;

fn silicate() -> Material {
    Material::silicate()
}

/// Every contact either sits at d_eq (1e-9 relative) or is an accidental near-contact in
/// (d_eq, 2r); returns the number of accidental ones. Also: no pair closer than d_eq(1−1e-9)
/// (i.e. no overlap beyond δ₀), and the contact list equals the geometric one.
fn check_geometry(s: &Sample, m: &Material) -> usize {
    let d = m.equilibrium_distance();
    let r = m.radius;
    let mut accidental = 0;
    for c in &s.contacts {
        let dist = (s.positions[c.i as usize] - s.positions[c.j as usize]).norm();
        assert!(
            dist >= d * (1.0 - 1e-9),
            "pair {}-{} at {dist} < d_eq {d}",
            c.i,
            c.j
        );
        assert!(dist < 2.0 * r);
        if (dist - d).abs() > 1e-9 * d {
            accidental += 1;
        }
    }
    let mut again = s.clone();
    again.detect_contacts(r);
    assert_eq!(
        again.contacts.len(),
        s.contacts.len(),
        "contact list is the geometric one"
    );
    accidental
}

fn bits(s: &Sample) -> Vec<u64> {
    s.positions
        .iter()
        .flat_map(|p| p.iter().map(|x| x.to_bits()).collect::<Vec<_>>())
        .collect()
}

#[test]
fn rbd_bulk_phi_is_about_0_15() {
    let m = silicate();
    let p = RbdParams {
        footprint_x_um: 30.0,
        footprint_z_um: 30.0,
        amount: RbdAmount::Particles(12_000),
        target_phi: None,
    };
    let s = rbd(&m, &p, 7).unwrap();
    let slab = rbd_bulk_cuboid(&s, 30.0 * CM_PER_UM, 30.0 * CM_PER_UM).unwrap();
    let phi = observe::phi_in_cuboid(&s.positions, &m, &slab);
    assert!((0.13..=0.17).contains(&phi), "RBD bulk φ = {phi}");
    let acc = check_geometry(&s, &m);
    assert!(
        acc * 200 < s.contacts.len(),
        "{acc} accidental of {}",
        s.contacts.len()
    );
    // Hit-and-stick: one bond per grain except those on the floor.
    let nc = s.coordination_number();
    assert!(nc > 1.9 && nc < 2.1, "RBD n_c = {nc}");
    assert!(
        s.positions.iter().all(|x| x.y >= m.radius * (1.0 - 1e-12)),
        "no grain below the floor"
    );
}

#[test]
fn rbd_thinning_reaches_the_target_and_rejects_the_unreachable() {
    let m = silicate();
    let p = RbdParams {
        footprint_x_um: 20.0,
        footprint_z_um: 20.0,
        amount: RbdAmount::Particles(5000),
        target_phi: Some(0.10),
    };
    let s = rbd(&m, &p, 3).unwrap();
    let slab = rbd_bulk_cuboid(&s, 20.0 * CM_PER_UM, 20.0 * CM_PER_UM).unwrap();
    let phi = observe::phi_in_cuboid(&s.positions, &m, &slab);
    assert!((phi - 0.10).abs() < 0.01, "thinned φ = {phi}");
    let bad = RbdParams {
        target_phi: Some(0.3),
        ..p
    };
    let e = rbd(&m, &bad, 3).unwrap_err().to_string();
    assert!(e.contains("sample.target_phi") && e.contains("bam"), "{e}");
}

#[test]
fn rbd_height_target_stops_at_the_height() {
    let m = silicate();
    let p = RbdParams {
        footprint_x_um: 10.0,
        footprint_z_um: 10.0,
        amount: RbdAmount::HeightUm(8.0),
        target_phi: None,
    };
    let s = rbd(&m, &p, 1).unwrap();
    let top = s.positions.iter().map(|x| x.y).fold(0.0, f64::max) + m.radius;
    assert!(
        top <= 8.0 * CM_PER_UM * (1.0 + 1e-12) && top > 6.0 * CM_PER_UM,
        "top {top}"
    );
}

fn bam_case(
    mig: Migration,
    m1: f64,
    m2: f64,
    traj: Trajectory,
    n: usize,
    seed: u64,
) -> (Sample, generate::BamStats) {
    let p = BamParams {
        trajectory: traj,
        ..BamParams::new(n, mig, m1, m2)
    };
    bam_with_stats(&silicate(), &p, seed, None).unwrap()
}

#[test]
fn bam_coordination_follows_the_migration_probabilities() {
    let m = silicate();
    for traj in [Trajectory::RandomImpact, Trajectory::ThroughSeed] {
        for mig in [Migration::Shortest, Migration::Random, Migration::Center] {
            for (m1, m2) in [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)] {
                let (s, st) = bam_case(mig, m1, m2, traj, 2500, 11);
                // One, two or three bonds per added grain: n_c ≈ 2(1 + m1 + m1 m2).
                let want = 2.0 * (1.0 + m1 + m1 * m2);
                let nc = s.coordination_number();
                assert!(
                    (nc - want).abs() <= 0.1 * want,
                    "{mig:?} {traj:?} m1={m1} m2={m2}: n_c {nc} vs {want} ({st:?})"
                );
                let acc = check_geometry(&s, &m);
                assert!(acc * 100 <= s.contacts.len(), "{acc} accidental contacts");
            }
        }
    }
}

#[test]
fn bam_phi_orders_center_random_shortest() {
    let m = silicate();
    for traj in [Trajectory::RandomImpact, Trajectory::ThroughSeed] {
        for (m1, m2) in [(1.0, 0.0), (1.0, 1.0)] {
            let phi: Vec<f64> = [Migration::Center, Migration::Random, Migration::Shortest]
                .iter()
                .map(|&mig| {
                    let (s, _) = bam_case(mig, m1, m2, traj, 4000, 5);
                    observe::aggregate_bulk(&s, &m, 0.5).0
                })
                .collect();
            assert!(
                phi[0] >= phi[1] && phi[1] >= phi[2],
                "{traj:?} m1={m1} m2={m2}: center/random/shortest φ = {phi:?}"
            );
        }
    }
}

#[test]
fn bam_original_mode_and_no_fallback_work() {
    let p = BamParams::original(1500, Migration::Random, 1.0, 1.0);
    let (s, st) = bam_with_stats(&silicate(), &p, 2, None).unwrap();
    assert_eq!(st.fallback_3_to_2, 0);
    assert_eq!(s.len(), 1500);
    check_geometry(&s, &silicate());
}

/// The original code's BAM cake fixture (`original-bam2-765.dat`: m₁ = m₂ = 1, random
/// migration) is a 12 µm cube cut out of an aggregate, largest fragment kept
/// (`main_cake_builder`, model.md §6.2): its bounding box of centres is 10.8 µm = 12 µm − 2r
/// on every axis. Its grains with ≤ 2 contacts sit at the cut faces, where slicing removed
/// their neighbours, not at failed migrations; and our original mode, cut the same way,
/// reproduces its φ, n_c and contact histogram.
#[test]
fn original_mode_bam_cut_like_the_fixture_matches_it() {
    let m = silicate();
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/original-bam2-765.dat"
    );
    let (f, _) = dustcal::io::original::import_original(std::path::Path::new(path), Some(&m))
        .expect("the fixture imports");
    let bb = observe::centre_bounding_box(&f.positions).unwrap();
    for k in 0..3 {
        assert!(
            (bb.size()[k] / CM_PER_UM - 10.8).abs() < 0.1,
            "{:?}",
            bb.size()
        );
    }
    // Low-coordinated grains are at the faces: within 2r of the bounding box.
    let counts = observe::contact_counts(&f);
    let inner = bb.inset(2.0 * m.radius).unwrap();
    let low: Vec<usize> = (0..f.len()).filter(|&k| counts[k] <= 2).collect();
    let low_inside = low
        .iter()
        .filter(|&&k| inner.contains(&f.positions[k]))
        .count();
    assert_eq!(low.len(), 41);
    eprintln!(
        "{low_inside} of {} low-coordinated grains deeper than 2r",
        low.len()
    );
    assert_eq!(low_inside, 0, "{low_inside} of {} inside", low.len());
    let phi_f = observe::phi_bulk(&f, &m, 2.0);
    let nc_f = f.coordination_number();
    let hist_f = observe::contact_histogram(&f);
    // Ours: original mode (through-seed shots, seed as centre, first-found pick in the
    // original's scan order, no 3 → 2 fallback), 2000 grains, the same cut.
    let seeds = 10;
    let (mut phi, mut nc, mut n) = (Vec::new(), Vec::new(), Vec::new());
    let mut hist = [0.0; 16];
    for seed in 0..seeds {
        let b = bam(
            &m,
            &BamParams::original(2000, Migration::Random, 1.0, 1.0),
            seed,
        )
        .unwrap();
        let cut = Cuboid::centered(
            observe::centre_of_mass(&b.positions),
            Vector3::new(12.0, 12.0, 12.0) * CM_PER_UM,
        );
        let s = largest_fragment(&slice_cuboid(&b, &cut, m.radius), m.radius);
        phi.push(observe::phi_bulk(&s, &m, 2.0));
        nc.push(s.coordination_number());
        n.push(s.len() as f64);
        for (k, h) in observe::contact_histogram(&s).iter().enumerate() {
            hist[k] += *h as f64 / s.len() as f64 / seeds as f64;
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let sd = |v: &[f64]| {
        let m = mean(v);
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
    };
    eprintln!(
        "fixture: N {} φ_bulk {phi_f:.4} n_c {nc_f:.3} hist {hist_f:?}\nours (10 seeds): N {:.0} ± {:.0}, φ_bulk {:.4} ± {:.4}, n_c {:.3} ± {:.3}, hist/N {:?}",
        f.len(),
        mean(&n),
        sd(&n),
        mean(&phi),
        sd(&phi),
        mean(&nc),
        sd(&nc),
        hist.iter()
            .map(|h| (h * 1000.0).round() / 1000.0)
            .collect::<Vec<_>>()
    );
    // Within the seed-to-seed scatter.
    assert!((mean(&phi) - phi_f).abs() < 2.0 * sd(&phi).max(0.005), "φ");
    assert!((mean(&nc) - nc_f).abs() < 2.0 * sd(&nc).max(0.02), "n_c");
    assert!(
        (mean(&n) - f.len() as f64).abs() < 2.0 * sd(&n).max(10.0),
        "N"
    );
    // Histograms (fractions of grains per contact count) agree to 0.03 in every bin.
    for (k, &h) in hist.iter().enumerate() {
        let hf = hist_f.get(k).map_or(0.0, |&x| x as f64 / f.len() as f64);
        assert!(
            (h - hf).abs() < 0.03,
            "bin {k}: ours {h:.3}, fixture {hf:.3}"
        );
    }
}

#[test]
fn same_seed_same_sample_bit_for_bit() {
    let m = silicate();
    let a = bam(&m, &BamParams::new(800, Migration::Random, 1.0, 0.5), 42).unwrap();
    let b = bam(&m, &BamParams::new(800, Migration::Random, 1.0, 0.5), 42).unwrap();
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(a, b);
    let c = bam(&m, &BamParams::new(800, Migration::Random, 1.0, 0.5), 43).unwrap();
    assert_ne!(bits(&a), bits(&c));
    let p = RbdParams {
        footprint_x_um: 10.0,
        footprint_z_um: 10.0,
        amount: RbdAmount::Particles(500),
        target_phi: None,
    };
    assert_eq!(rbd(&m, &p, 1).unwrap(), rbd(&m, &p, 1).unwrap());
    let l = LatticeParams {
        size_um: [8.0, 8.0, 8.0],
        occupancy: 0.5,
        stacking: Stacking::Abab,
    };
    assert_eq!(lattice(&m, &l, 9).unwrap(), lattice(&m, &l, 9).unwrap());
}

fn lattice_interior(m: &Material, p: &LatticeParams) -> Cuboid {
    // Period-aligned, and every grain in it has all 12 neighbour sites inside the block.
    generate::lattice_measuring_cuboid(m, p).unwrap()
}

#[test]
fn full_lattice_is_close_packed() {
    let m = silicate();
    for stacking in [Stacking::Abc, Stacking::Abab] {
        let lp = LatticeParams {
            size_um: [24.0, 24.0, 24.0],
            occupancy: 1.0,
            stacking,
        };
        let s = lattice(&m, &lp, 1).unwrap();
        let inner = lattice_interior(&m, &lp);
        let counts = observe::contact_counts(&s);
        let interior: Vec<u32> = s
            .positions
            .iter()
            .zip(&counts)
            .filter(|(p, _)| inner.contains(p))
            .map(|(_, c)| *c)
            .collect();
        assert!(interior.len() > 1000);
        assert!(
            interior.iter().all(|&c| c == 12),
            "{stacking:?}: interior n_c not all 12"
        );
        assert_eq!(check_geometry(&s, &m), 0, "every lattice contact at d_eq");
        let phi = observe::phi_in_cuboid(&s.positions, &m, &inner);
        let exact = generate::lattice_phi(&m, 1.0);
        assert!((exact - 0.7405).abs() < 0.001);
        assert!(
            (phi - exact).abs() < 1e-9,
            "{stacking:?}: φ = {phi} vs {exact}"
        );
        let q = observe::phi_volume_fraction(&s.positions, &m, &inner, 200_000);
        assert!(
            (q - exact).abs() < 0.01 * exact,
            "{stacking:?}: volume fraction {q} vs {exact}"
        );
        // Second neighbours are far: no grain closer than d_eq to anything but its 12.
        let hist = observe::contact_histogram(&s);
        assert_eq!(hist.len(), 13);
    }
}

#[test]
fn half_occupied_lattice() {
    let m = silicate();
    let lp = LatticeParams {
        size_um: [30.0, 30.0, 30.0],
        occupancy: 0.5,
        stacking: Stacking::Abc,
    };
    let s = lattice(&m, &lp, 4).unwrap();
    let inner = lattice_interior(&m, &lp);
    let phi = observe::phi_in_cuboid(&s.positions, &m, &inner);
    let nc = observe::mean_coordination_in(&s, &inner).unwrap();
    assert!((phi - 0.37).abs() < 0.02 * 0.37, "φ = {phi}");
    assert!((nc - 6.0).abs() < 0.02 * 6.0, "n_c = {nc}");
}

#[test]
fn slicing_keeps_whole_spheres_and_the_largest_fragment() {
    let m = silicate();
    let s = bam(&m, &BamParams::new(6000, Migration::Center, 1.0, 1.0), 8).unwrap();
    let size = Vector3::new(10.0, 8.0, 10.0) * CM_PER_UM;
    let cut = Cuboid::centered(Vector3::zeros(), size);
    let sl = slice_cuboid(&s, &cut, m.radius);
    assert!(!sl.is_empty());
    let inner = cut.inset(m.radius).unwrap();
    assert!(sl.positions.iter().all(|p| inner.contains(p)));
    // Exactly the grains whose sphere is inside.
    assert_eq!(
        sl.len(),
        s.positions.iter().filter(|p| inner.contains(p)).count()
    );
    let lf = largest_fragment(&sl, m.radius);
    let labels = generate::fragment_labels(&lf, m.radius);
    assert!(labels.iter().all(|&l| l == 0), "one fragment");
    check_geometry(&lf, &m);
    // Contact indices remapped consistently.
    let mut again = lf.clone();
    again.detect_contacts(m.radius);
    assert_eq!(
        again
            .contacts
            .iter()
            .map(|c| (c.i, c.j))
            .collect::<Vec<_>>(),
        lf.contacts.iter().map(|c| (c.i, c.j)).collect::<Vec<_>>()
    );
}

#[test]
fn generator_spec_from_toml_and_validation() {
    let m = silicate();
    let spec: GeneratorSpec = toml::from_str(
        r#"
        method = "bam"
        migration = "center"
        particles = 3000
        m1 = 1.0
        m2 = 1.0
        slice_um = [10.0, 8.0, 10.0]
        "#,
    )
    .unwrap();
    let s = spec.build(&m, 3, None).unwrap();
    assert!(!s.is_empty());
    assert_eq!(s.provenance.generator, "bam-center");
    assert_eq!(s.provenance.seed, 3);
    let typo: Result<GeneratorSpec, _> =
        toml::from_str("method = \"bam\"\nmigration = \"center\"\nparticle = 10\n");
    assert!(typo.is_err());
    let lat: GeneratorSpec =
        toml::from_str("method = \"lattice\"\nsize_um = [6.0, 6.0, 6.0]\ntarget_phi = 0.9\n")
            .unwrap();
    let e = lat.build(&m, 1, None).unwrap_err().to_string();
    assert!(e.contains("sample.target_phi") && e.contains("0.74"), "{e}");
    let rbd_spec: GeneratorSpec = toml::from_str(
        "method = \"rbd\"\nfootprint_x_um = 10.0\nfootprint_z_um = 10.0\nparticles = 400\n",
    )
    .unwrap();
    assert_eq!(
        rbd_spec.build(&m, 1, None).unwrap().provenance.generator,
        "rbd"
    );
    let both: GeneratorSpec =
        toml::from_str("method = \"rbd\"\nfootprint_x_um = 10.0\nfootprint_z_um = 10.0\n").unwrap();
    assert!(
        both.build(&m, 1, None)
            .unwrap_err()
            .to_string()
            .contains("sample.particles")
    );
    let bad_m: GeneratorSpec =
        toml::from_str("method = \"bam\"\nmigration = \"random\"\nparticles = 10\nm1 = 1.5\n")
            .unwrap();
    assert!(
        bad_m
            .build(&m, 1, None)
            .unwrap_err()
            .to_string()
            .contains("sample.m1")
    );
}

#[test]
fn sweep_writes_a_csv_with_units() {
    let m = silicate();
    let cfg = dustcal::sweep::phi_nc::PhiNcConfig {
        bam_particles: 600,
        migrations: vec![Migration::Center],
        trajectories: vec![Trajectory::RandomImpact],
        m_values: vec![(1.0, 1.0)],
        occupancies: vec![0.5],
        lattice_size_um: [8.0, 8.0, 8.0],
        rbd: Some((8.0, 400)),
        seeds: vec![1],
    };
    let dir = std::env::temp_dir().join(format!("dustcal-sweep-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("phi_nc.csv");
    let rows = dustcal::sweep::phi_nc::phi_nc_sweep(&m, &cfg, Some(&path), None).unwrap();
    assert_eq!(rows.len(), 3);
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.starts_with("method,variant,m1,m2,") && text.contains(",phi_bulk,"));
    assert_eq!(
        text.lines().count(),
        4,
        "header and three rows, no comment lines"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn phi_nc_file_runs_and_rejects_typos() {
    let dir = std::env::temp_dir().join(format!("dustcal-phinc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("phi-nc.toml");
    std::fs::write(
        &file,
        "[sweep]\nbam_particles = 300\nmigrations = [\"random\"]\ntrajectories = [\"random-impact\"]\nm_values = [[1.0, 0.0]]\noccupancies = [0.5]\nlattice_size_um = [6.0, 6.0, 6.0]\nrbd = [6.0, 200]\nseeds = [1, 2]\n",
    )
    .unwrap();
    let out = dir.join("out");
    dustcal::sweep::phi_nc::run_phi_nc(&file, &out, true).unwrap();
    let csv = std::fs::read_to_string(out.join("phi_nc.csv")).unwrap();
    assert!(csv.contains(",n_c_bulk,"));
    assert_eq!(csv.lines().count(), 1 + 6);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["samples"], 6);
    // The shipped file parses; a typo is rejected with the file named.
    let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/sweeps/phi-nc.toml");
    let text = std::fs::read_to_string(shipped).unwrap();
    let f = dustcal::sweep::phi_nc::PhiNcFile::parse(&text, std::path::Path::new(shipped)).unwrap();
    assert_eq!(f.sweep, dustcal::sweep::phi_nc::PhiNcConfig::default());
    assert!(dustcal::sweep::phi_nc::PhiNcFile::parse("[sweep]\nseed = [1]\n", &file).is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Every shipped `scenes/sample-*.toml` parses, is a `generate` scene and validates.
#[test]
fn sample_scenes_parse_and_validate() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes");
    let mut names = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let path = e.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        if !(name.starts_with("sample-") && name.ends_with(".toml")) {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.starts_with('#'), "{name} starts with a comment");
        let scene = dustcal::scene::Scene::parse(&text, &path).unwrap();
        assert!(
            matches!(scene.experiment, dustcal::scene::Experiment::Generate),
            "{name}"
        );
        let m = Material::new(scene.material.clone()).unwrap();
        scene.sample.as_ref().unwrap().validate(&m).unwrap();
        names.push(name);
    }
    names.sort();
    for want in [
        "sample-bam-center.toml",
        "sample-bam-random.toml",
        "sample-bam-shortest.toml",
        "sample-compaction.toml",
        "sample-lattice.toml",
        "sample-rbd.toml",
    ] {
        assert!(names.iter().any(|n| n == want), "{want} ships");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]

    #[test]
    fn bam_invariants(seed in any::<u64>(), n in 2usize..400, mig in 0usize..3, m1 in 0.0f64..=1.0, m2 in 0.0f64..=1.0, traj in any::<bool>()) {
        let m = silicate();
        let mig = [Migration::Shortest, Migration::Random, Migration::Center][mig];
        let p = BamParams { trajectory: if traj { Trajectory::ThroughSeed } else { Trajectory::RandomImpact }, ..BamParams::new(n, mig, m1, m2) };
        let s = bam(&m, &p, seed).unwrap();
        prop_assert_eq!(s.len(), n);
        check_geometry(&s, &m);
        prop_assert_eq!(generate::fragment_labels(&s, m.radius).iter().filter(|&&l| l != 0).count(), 0, "BAM aggregates are connected");
        prop_assert_eq!(&bam(&m, &p, seed).unwrap(), &s);
    }

    #[test]
    fn rbd_and_lattice_invariants(seed in any::<u64>(), n in 1usize..600, edge in 3.0f64..12.0, occ in 0.05f64..=1.0) {
        let m = silicate();
        let s = rbd(&m, &RbdParams { footprint_x_um: edge, footprint_z_um: edge, amount: RbdAmount::Particles(n), target_phi: None }, seed).unwrap();
        prop_assert_eq!(s.len(), n);
        check_geometry(&s, &m);
        let l = lattice(&m, &LatticeParams { size_um: [edge, edge, edge], occupancy: occ, stacking: Stacking::Abc }, seed).unwrap();
        prop_assert_eq!(check_geometry(&l, &m), 0);
        let half = Vector3::from_element(0.5 * edge * CM_PER_UM - m.radius * (1.0 - 1e-9));
        prop_assert!(l.positions.iter().all(|p| p.abs() <= half), "lattice grains wholly inside the cuboid");
    }
}

/// Measurements for docs/generators.md (run with --ignored --nocapture).
#[test]
#[ignore]
fn measure_phi_nc_and_timing() {
    let m = silicate();
    let t = std::time::Instant::now();
    let (s, st) = bam_case(
        Migration::Center,
        1.0,
        1.0,
        Trajectory::RandomImpact,
        100_000,
        1,
    );
    println!(
        "BAM center m1=m2=1 random-impact 1e5 grains: {:.1} s, {st:?}",
        t.elapsed().as_secs_f64()
    );
    let (phi, nc) = observe::aggregate_bulk(&s, &m, 0.5);
    println!(
        "  phi {phi:.4} n_c_bulk {nc:?} n_c_all {:.3}",
        s.coordination_number()
    );
    let t = std::time::Instant::now();
    let (s, _) = bam_case(
        Migration::Random,
        1.0,
        1.0,
        Trajectory::ThroughSeed,
        100_000,
        1,
    );
    println!(
        "BAM random m1=m2=1 through-seed 1e5 grains: {:.1} s, phi {:.4}",
        t.elapsed().as_secs_f64(),
        observe::aggregate_bulk(&s, &m, 0.5).0
    );
    let cfg = dustcal::sweep::phi_nc::PhiNcConfig::default();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/phi_nc_sweep.csv");
    let rows = dustcal::sweep::phi_nc::phi_nc_sweep(&m, &cfg, Some(&path), None).unwrap();
    for r in rows {
        println!(
            "{:8} {:28} m1={:.1} m2={:.1} p={:.2} N={:6} phi={:.4} nc_bulk={:.3} nc_all={:.3} phi_c={:.4}",
            r.method,
            r.variant,
            r.m1,
            r.m2,
            r.occupancy,
            r.grains,
            r.phi,
            r.n_c_bulk,
            r.n_c_all,
            r.phi_characteristic
        );
    }
}
