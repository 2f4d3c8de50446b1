//! Sample files: the `.dcs` round trip and every rejection, the OVITO export, and the
//! importer of the original C++ code's files (fixture of 765 grains).

use std::path::{Path, PathBuf};

use dustcal::generate::{BamParams, GeneratorSpec, Migration, bam};
use dustcal::io::{self, original, sample_file};
use dustcal::material::{Material, MaterialParams};
use dustcal::observe;
use dustcal::sample::Sample;
use nalgebra::Vector3;
use proptest::prelude::*;

const FIXTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/original-bam2-765.dat"
);

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dustcal-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A sample with every field populated (velocities, forces, twisted contacts, provenance).
fn rich_sample(seed: u64) -> Sample {
    let m = Material::silicate();
    let mut s = bam(&m, &BamParams::new(300, Migration::Random, 1.0, 0.5), seed).unwrap();
    let n = s.len();
    let f = |k: usize, a: f64| {
        Vector3::new(
            (k as f64 * a).sin(),
            (k as f64 * a).cos() * 1e-3,
            1.0 / (k as f64 + 0.3),
        )
    };
    s.velocities = (0..n).map(|k| f(k, 0.7)).collect();
    s.angular_velocities = (0..n).map(|k| f(k, 1.3) * 1e5).collect();
    s.forces = (0..n).map(|k| f(k, 2.1) * 1e-3).collect();
    s.torques = (0..n).map(|k| f(k, 0.4) * 1e-9).collect();
    for (k, c) in s.contacts.iter_mut().enumerate() {
        c.twist = 1e-3 * k as f64;
        c.delta_stored = 1e-8 + 1e-12 * k as f64;
        c.n1 = (c.n1 + Vector3::new(1e-4, 0.0, 0.0)).normalize();
    }
    s.provenance.params =
        serde_json::json!({"note": "round trip", "x": 0.1 + 0.2, "list": [1, 2, 3]});
    s
}

fn all_bits(s: &Sample) -> Vec<u64> {
    let mut v = Vec::new();
    for arr in [
        &s.positions,
        &s.velocities,
        &s.angular_velocities,
        &s.forces,
        &s.torques,
    ] {
        arr.iter()
            .for_each(|x| v.extend(x.iter().map(|c| c.to_bits())));
    }
    for c in &s.contacts {
        v.extend([
            c.i as u64,
            c.j as u64,
            c.twist.to_bits(),
            c.delta_stored.to_bits(),
        ]);
        v.extend(c.n1.iter().chain(c.n2.iter()).map(|x| x.to_bits()));
    }
    v
}

#[test]
fn round_trip_is_bit_for_bit() {
    let dir = tmpdir("rt");
    let s = rich_sample(1);
    let p = dir.join("a.dcs");
    sample_file::write_sample(&p, &s).unwrap();
    let back = sample_file::read_sample(&p, Some(&s.material)).unwrap();
    assert_eq!(all_bits(&back), all_bits(&s));
    assert_eq!(back, s);
    // Writing what was read gives the same bytes.
    let p2 = dir.join("b.dcs");
    sample_file::write_sample(&p2, &back).unwrap();
    assert_eq!(std::fs::read(&p).unwrap(), std::fs::read(&p2).unwrap());
    // A sample without forces/torques too.
    let mut bare = s.clone();
    bare.forces.clear();
    bare.torques.clear();
    sample_file::write_sample(&p, &bare).unwrap();
    assert_eq!(sample_file::read_sample(&p, None).unwrap(), bare);
    std::fs::remove_dir_all(&dir).unwrap();
}

fn expect_reject(bytes: &[u8], want: &str, expected: Option<&MaterialParams>) {
    let p = Path::new("case.dcs");
    let e = sample_file::decode(
        bytes,
        p,
        &sample_file::ReadOptions {
            expected_material: expected,
            skip_overlap_check: false,
        },
    )
    .expect_err(want)
    .to_string();
    assert!(e.starts_with("case.dcs"), "names the file: {e}");
    assert!(e.contains(want), "`{e}` should mention `{want}`");
}

fn payload_start(bytes: &[u8]) -> usize {
    let text = String::from_utf8_lossy(&bytes[..200]);
    let hl: usize = text
        .lines()
        .nth(2)
        .unwrap()
        .strip_prefix("header_bytes=")
        .unwrap()
        .parse()
        .unwrap();
    text.lines().take(3).map(|l| l.len() + 1).sum::<usize>() + hl + 1
}

/// Re-encodes after editing the sample (keeps the checksum valid) and returns the bytes.
fn encoded_with(edit: impl FnOnce(&mut Sample)) -> Vec<u8> {
    let mut s = rich_sample(2);
    edit(&mut s);
    sample_file::encode(&s)
}

#[test]
fn loader_rejects_each_bad_case() {
    let s = rich_sample(2);
    let good = sample_file::encode(&s);
    let p = Path::new("ok.dcs");
    assert!(sample_file::decode(&good, p, &Default::default()).is_ok());

    // Wrong magic; the original code's file; a newer format version.
    expect_reject(b"HELLO\nworld\n", "not a dustcal sample file", None);
    expect_reject(b"DATA_FILE_VERSION_1_10\0\0\0", "method = \"import\"", None);
    let mut v2 = good.clone();
    let pos = good.iter().position(|&b| b == b'\n').unwrap() + 1;
    v2[pos + "format_version=".len()] = b'2';
    expect_reject(&v2, "newer than this dustcal reads", None);
    // Truncation (inside the payload and inside the header) and trailing bytes.
    expect_reject(&good[..good.len() - 7], "truncated", None);
    expect_reject(&good[..100], "truncated", None);
    let mut longer = good.clone();
    longer.extend_from_slice(b"xx");
    expect_reject(&longer, "unexpected bytes", None);
    // A flipped payload bit.
    let mut flipped = good.clone();
    let at = payload_start(&good) + 13;
    flipped[at] ^= 0x10;
    expect_reject(&flipped, "checksum", None);
    // NaN in positions, in a contact.
    expect_reject(
        &encoded_with(|s| s.velocities[5].y = f64::NAN),
        "velocities of grain 5 is not finite",
        None,
    );
    expect_reject(
        &encoded_with(|s| s.contacts[3].twist = f64::INFINITY),
        "non-finite",
        None,
    );
    // Different material than the scene's.
    let other = MaterialParams {
        surface_energy_mj_m2: 25.0,
        ..MaterialParams::default()
    };
    expect_reject(&good, "different material", Some(&other));
    expect_reject(&good, "surface_energy_mj_m2", Some(&other));
    // Overlap: a pair pushed together without a contact, and any pair beyond 10 δ₀.
    let m = Material::silicate();
    let d0 = m.pair.delta0;
    let unlisted = encoded_with(|s| {
        let c = s.contacts.remove(0);
        let dir = (s.positions[c.i as usize] - s.positions[c.j as usize]).normalize();
        s.positions[c.i as usize] = s.positions[c.j as usize] + dir * (2.0 * m.radius - 2.0 * d0);
    });
    expect_reject(&unlisted, "without a stored contact", None);
    let deep = encoded_with(|s| {
        let c = s.contacts[0];
        let dir = (s.positions[c.i as usize] - s.positions[c.j as usize]).normalize();
        s.positions[c.i as usize] = s.positions[c.j as usize] + dir * (2.0 * m.radius - 12.0 * d0);
    });
    expect_reject(&deep, "more than 10 δ₀", None);
    // A listed pair at 5 δ₀ is accepted (compressed contact).
    let mid = encoded_with(|s| {
        let c = s.contacts[0];
        let dir = (s.positions[c.i as usize] - s.positions[c.j as usize]).normalize();
        s.positions[c.i as usize] = s.positions[c.j as usize] + dir * (2.0 * m.radius - 5.0 * d0);
    });
    // Moving grain i along its bond moves it away from its other neighbours in this
    // sample: the file must be accepted.
    if let Err(e) = sample_file::decode(&mid, p, &Default::default()) {
        panic!("a listed contact compressed by 5 δ₀ was refused: {e}");
    }
    // Contact list damage.
    expect_reject(
        &encoded_with(|s| s.contacts.swap(0, 1)),
        "out of order",
        None,
    );
    expect_reject(
        &encoded_with(|s| s.contacts[0].j = 100_000),
        "not a valid pair",
        None,
    );
}

#[test]
fn read_sample_names_missing_files() {
    let e = sample_file::read_sample(Path::new("/nonexistent/x.dcs"), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/x.dcs"), "{e}");
}

#[test]
fn xyz_export_is_ovito_extended_xyz() {
    let s = rich_sample(3);
    let text = io::xyz_string(&s);
    let mut lines = text.lines();
    assert_eq!(lines.next().unwrap().parse::<usize>().unwrap(), s.len());
    let comment = lines.next().unwrap();
    assert!(comment.contains("Properties=species:S:1:pos:R:3:radius:R:1:n_c:I:1"));
    assert!(comment.contains("Lattice=\"") && comment.contains("length_unit=um"));
    let counts = observe::contact_counts(&s);
    for (k, l) in lines.enumerate() {
        let f: Vec<&str> = l.split_whitespace().collect();
        assert_eq!(f.len(), 6);
        let x: f64 = f[1].parse().unwrap();
        assert!((x - s.positions[k].x * 1e4).abs() < 1e-8, "µm");
        assert_eq!(f[4], "0.6");
        assert_eq!(f[5].parse::<u32>().unwrap(), counts[k]);
    }
    let dir = tmpdir("xyz");
    let p = dir.join("s.xyz");
    io::write_xyz(&p, &s).unwrap();
    assert_eq!(std::fs::read_to_string(&p).unwrap(), text);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn imports_the_original_bam_cake() {
    let m = Material::silicate();
    let (s, report) = original::import_original(Path::new(FIXTURE), Some(&m)).unwrap();
    assert_eq!(s.len(), 765);
    assert_eq!(s.contacts.len(), 2169);
    assert_eq!(report.material_identifier, "Sil60262054");
    assert_eq!(report.walls_dropped, 0);
    assert_eq!(report.wall_contacts_dropped, 0);
    let nc = s.coordination_number();
    assert!((nc - 2.0 * 2169.0 / 765.0).abs() < 1e-12);
    assert!(
        (report.info_storage[5] - nc).abs() < 1e-9,
        "the file's own n_c"
    );
    let d = m.equilibrium_distance();
    for c in &s.contacts {
        assert!(c.i < c.j);
        let xi = s.positions[c.i as usize];
        let xj = s.positions[c.j as usize];
        let dist = (xi - xj).norm();
        assert!(
            (dist - d).abs() < 0.01 * d,
            "contact distance {dist} vs d_eq {d}"
        );
        // Our convention: n_c from j to i; n1 (of i) ≈ −n_c, n2 (of j) ≈ +n_c.
        let nc_dir = (xi - xj) / dist;
        assert!((c.n1.norm() - 1.0).abs() < 1e-9 && (c.n2.norm() - 1.0).abs() < 1e-9);
        assert!(
            c.n1.dot(&nc_dir) < -0.99,
            "n1 points from i toward j: {}",
            c.n1.dot(&nc_dir)
        );
        assert!(c.n2.dot(&nc_dir) > 0.99, "n2 points from j toward i");
    }
    // Geometric contacts agree with the stored ones.
    let mut geo = s.clone();
    geo.detect_contacts(m.radius);
    assert_eq!(
        geo.contacts.iter().map(|c| (c.i, c.j)).collect::<Vec<_>>(),
        s.contacts.iter().map(|c| (c.i, c.j)).collect::<Vec<_>>()
    );
    // Through the scene entry point, and into our own format and back.
    let spec = GeneratorSpec::Import {
        path: FIXTURE.into(),
    };
    assert_eq!(spec.build(&m, 0, None).unwrap().len(), 765);
    let dir = tmpdir("imp");
    let p = dir.join("cake.dcs");
    sample_file::write_sample(&p, &s).unwrap();
    assert_eq!(sample_file::read_sample(&p, Some(&m.params)).unwrap(), s);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn importer_rejects_bad_files() {
    let m = Material::silicate();
    let bytes = std::fs::read(FIXTURE).unwrap();
    let p = Path::new("orig.dat");
    let e = original::import_original_bytes(&bytes[..bytes.len() - 10], p, &m)
        .unwrap_err()
        .to_string();
    assert!(e.contains("truncated"), "{e}");
    let e = original::import_original_bytes(b"DATA_FILE_VERSION_1_09xxxxxxxxxxxx", p, &m)
        .unwrap_err()
        .to_string();
    assert!(e.contains("DATA_FILE_VERSION_1_10"), "{e}");
    let other = Material::new(MaterialParams {
        radius_um: 0.76,
        ..MaterialParams::default()
    })
    .unwrap();
    let e = original::import_original_bytes(&bytes, p, &other)
        .unwrap_err()
        .to_string();
    assert!(e.contains("material identifier"), "{e}");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 16, ..ProptestConfig::default() })]

    #[test]
    fn any_sample_round_trips(seed in any::<u64>(), vals in proptest::collection::vec(any::<f64>().prop_filter("finite", |x| x.is_finite()), 3..30)) {
        let mut s = rich_sample(seed % 5);
        for (k, v) in vals.iter().enumerate() {
            let i = k % s.len();
            s.velocities[i][k % 3] = *v;
            s.torques[i][(k + 1) % 3] = *v;
        }
        let bytes = sample_file::encode(&s);
        let back = sample_file::decode(&bytes, Path::new("p.dcs"), &Default::default()).unwrap();
        prop_assert_eq!(all_bits(&back), all_bits(&s));
    }
}

/// Compares the fixture with our BAM in the original's mode (run with --ignored --nocapture).
#[test]
#[ignore]
fn compare_fixture_with_original_mode_bam() {
    let m = Material::silicate();
    let (s, _) = original::import_original(Path::new(FIXTURE), Some(&m)).unwrap();
    let (phi, nc) = observe::aggregate_bulk(&s, &m, 0.5);
    println!(
        "fixture: n_c {:.3} phi_bulk {phi:.4} nc_bulk {nc:?} phi_c {:.4} hist {:?}",
        s.coordination_number(),
        observe::phi_characteristic(&s.positions, m.radius),
        observe::contact_histogram(&s)
    );
    for (name, p) in [
        (
            "original mode",
            BamParams::original(765, Migration::Random, 1.0, 1.0),
        ),
        (
            "ours (uniform, fallback, random impact)",
            BamParams::new(765, Migration::Random, 1.0, 1.0),
        ),
        (
            "through-seed, first-found, fallback",
            BamParams {
                fallback_3_to_2: true,
                ..BamParams::original(765, Migration::Random, 1.0, 1.0)
            },
        ),
    ] {
        let mut acc = (0.0, 0.0, 0.0);
        for seed in 0..20 {
            let b = bam(&m, &p, seed).unwrap();
            acc.0 += b.coordination_number() / 20.0;
            acc.1 += observe::aggregate_bulk(&b, &m, 0.5).0 / 20.0;
            acc.2 += observe::phi_characteristic(&b.positions, m.radius) / 20.0;
        }
        println!(
            "{name}: n_c {:.3} phi_bulk {:.4} phi_c {:.4}",
            acc.0, acc.1, acc.2
        );
    }
}
