//! Bounded fuzzing with proptest: random mutations of valid inputs
//! must give an error or a value, never a panic. Drives the grain scene parser (plus the
//! cheap validation behind it), the SPH scene parser and the sample-file reader.
//! Each property runs a few hundred cases (well under 30 s in release).

use std::path::Path;

use dustcal::engine::{Simulation, time_step};
use dustcal::io::sample_file::{self, ReadOptions};
use dustcal::material::Material;
use dustcal::sample::{ContactState, Provenance, Sample};
use nalgebra::Vector3;
use proptest::prelude::*;
use proptest::strategy::ValueTree;
use proptest::test_runner::{RngAlgorithm, TestRng, TestRunner};

const GRAIN_SCENES: [&str; 4] = [
    include_str!("../scenes/cluster-ledger.toml"),
    include_str!("../scenes/pair-pulloff.toml"),
    r#"[scene]
name = "lattice"
seed = 3
[material]
radius_um = 0.6
poisson_ratio = 0.17
[effects]
rolling = "elastic"
damping = "none"
ledger = true
[effects.glue]
kappa_max = 2.0
distance_radii = 8.0
[integrator]
dt_fraction = 0.025
skin_radii = 0.1
[sample]
method = "lattice"
size_um = [3.0, 3.0, 3.0]
occupancy = 0.8
[experiment]
kind = "free"
steps = 100
initial_speed_cm_s = 1.0
[output]
series_every = 10
write_sample = true
"#,
    r#"[scene]
name = "rbd"
[sample]
method = "rbd"
footprint_x_um = 10.0
footprint_z_um = 10.0
height_um = 5.0
target_phi = 0.1
slice_um = [5.0, 3.0, 5.0]
[experiment]
kind = "generate"
"#,
];

const SPH_SCENES: [&str; 4] = [
    include_str!("../sph/scenes/die-compaction.toml"),
    include_str!("../sph/scenes/unconfined-compression.toml"),
    include_str!("../sph/scenes/brazilian-disk.toml"),
    include_str!("../sph/scenes/wall-impact.toml"),
];

/// Replacement values for a number: specials, signs, huge, tiny, wrong types.
const NUMBERS: [&str; 20] = [
    "nan",
    "inf",
    "-inf",
    "+nan",
    "-1",
    "0",
    "-0.0",
    "1e308",
    "1e999",
    "-1e-308",
    "5e-324",
    "18446744073709551616",
    "-9223372036854775809",
    "0.05000001",
    "1.0e",
    "\"1.0\"",
    "true",
    "[]",
    "{}",
    "0x10",
];

/// What replaces a number token.
#[derive(Debug, Clone)]
enum Replacement {
    /// One of [`NUMBERS`].
    Special(usize),
    /// Any f64, NaN, ±inf and subnormals included, written as `{:e}`.
    Float(f64),
}

#[derive(Debug, Clone)]
enum Mutation {
    DeleteLine(usize),
    DuplicateLine(usize),
    SwapLines(usize, usize),
    InsertBytes(usize, Vec<u8>),
    /// Replace the k-th number token.
    Number(usize, Replacement),
    Truncate(usize),
}

/// Half the number replacements are special tokens, half arbitrary floats.
fn replacement() -> impl Strategy<Value = Replacement> {
    prop_oneof![
        (0..NUMBERS.len()).prop_map(Replacement::Special),
        // ANY includes NaN, the infinities, zeros and subnormals (any::<f64>() does not).
        proptest::num::f64::ANY.prop_map(Replacement::Float),
    ]
}

/// Share of mutations that put a special token in place of a number: 3/8 of the
/// mutations replace a number, half of those with a special token.
const SPECIAL_SHARE: f64 = 3.0 / 16.0;

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        1 => any::<usize>().prop_map(Mutation::DeleteLine),
        1 => any::<usize>().prop_map(Mutation::DuplicateLine),
        1 => (any::<usize>(), any::<usize>()).prop_map(|(a, b)| Mutation::SwapLines(a, b)),
        1 => (any::<usize>(), proptest::collection::vec(any::<u8>(), 1..8))
            .prop_map(|(a, b)| Mutation::InsertBytes(a, b)),
        3 => (any::<usize>(), replacement()).prop_map(|(a, r)| Mutation::Number(a, r)),
        1 => any::<usize>().prop_map(Mutation::Truncate),
    ]
}

/// Byte ranges of number-like tokens (digits with sign, point, exponent).
fn number_spans(text: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut i = 0;
    while i < text.len() {
        let c = text[i];
        let start_ok = c.is_ascii_digit()
            || ((c == b'-' || c == b'+') && text.get(i + 1).is_some_and(u8::is_ascii_digit));
        if start_ok && (i == 0 || !text[i - 1].is_ascii_alphanumeric() && text[i - 1] != b'_') {
            let s = i;
            i += 1;
            while i < text.len()
                && (text[i].is_ascii_digit()
                    || matches!(text[i], b'.' | b'e' | b'E' | b'-' | b'+' | b'_'))
            {
                i += 1;
            }
            spans.push((s, i));
        } else {
            i += 1;
        }
    }
    spans
}

fn apply(text: &[u8], muts: &[Mutation]) -> Vec<u8> {
    let mut t = text.to_vec();
    for m in muts {
        let lines: Vec<Vec<u8>> = t.split(|&b| b == b'\n').map(<[u8]>::to_vec).collect();
        let n = lines.len().max(1);
        match m {
            Mutation::DeleteLine(k) => {
                let mut l = lines;
                if !l.is_empty() {
                    l.remove(k % n);
                }
                t = l.join(&b'\n');
            }
            Mutation::DuplicateLine(k) => {
                let mut l = lines;
                if !l.is_empty() {
                    let line = l[k % n].clone();
                    l.insert(k % n, line);
                }
                t = l.join(&b'\n');
            }
            Mutation::SwapLines(a, b) => {
                let mut l = lines;
                if !l.is_empty() {
                    l.swap(a % n, b % n);
                }
                t = l.join(&b'\n');
            }
            Mutation::InsertBytes(at, bytes) => {
                let at = at % (t.len() + 1);
                t.splice(at..at, bytes.iter().copied());
            }
            Mutation::Number(k, r) => {
                let spans = number_spans(&t);
                if spans.is_empty() {
                    continue;
                }
                let (s, e) = spans[k % spans.len()];
                let v = match r {
                    Replacement::Special(i) => NUMBERS[*i].to_string(),
                    Replacement::Float(x) => format!("{x:e}"),
                };
                t.splice(s..e, v.bytes());
            }
            Mutation::Truncate(at) => {
                let at = at % (t.len() + 1);
                t.truncate(at);
            }
        }
    }
    t
}

/// How far a fuzzed grain scene got.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Reached {
    /// Not UTF-8, not TOML or not a scene.
    Unparsed,
    /// Parsed, then refused by a check with a message.
    Refused,
    /// Accepted and too large to step in a fuzz case (more than [`MAX_GRAINS`]).
    TooLarge,
    /// Accepted, built and stepped [`STEPS`] steps: finite, or stopped with a clear error.
    Stepped,
}

/// Largest expected sample a fuzz case builds and steps.
const MAX_GRAINS: f64 = 3000.0;
/// Steps of an accepted fuzzed scene.
const STEPS: usize = 300;

/// Parses a grain scene, runs the checks a run starts with and, when everything is
/// accepted and the sample is small, builds the sample and steps it: the outcome must be
/// a clear error or a finite state, never a panic or a NaN.
fn drive_grain_scene(bytes: &[u8]) -> Reached {
    let Ok(text) = std::str::from_utf8(bytes) else {
        return Reached::Unparsed;
    };
    let Ok(scene) = dustcal::scene::Scene::parse(text, Path::new("fuzz.toml")) else {
        return Reached::Unparsed;
    };
    let Ok(material) = Material::new(scene.material.clone()) else {
        return Reached::Refused;
    };
    let Ok(dt) = time_step(&material, scene.integrator.dt_fraction) else {
        return Reached::Refused;
    };
    if let Some(spec) = &scene.sample
        && spec.validate(&material).is_err()
    {
        return Reached::Refused;
    }
    let (grains, build_grain_steps, _) = dustcal::campaign::cost::estimate(&scene, 0.3);
    let built = scene
        .sample
        .as_ref()
        .map_or(2.0, |g| dustcal::campaign::cost::built_grains(g, &material));
    if !(grains.max(built) <= MAX_GRAINS && build_grain_steps <= 1e3 * MAX_GRAINS) {
        return Reached::TooLarge;
    }
    let sample = match dustcal::run::build_sample(&scene, &material, true) {
        Ok(s) => s,
        Err(e) => {
            assert!(!e.to_string().is_empty(), "an empty error message");
            return Reached::Refused;
        }
    };
    let mut sim = match Simulation::new(material, scene.effects, dt, &sample) {
        Ok(s) => s,
        Err(e) => {
            assert!(!e.to_string().is_empty(), "an empty error message");
            return Reached::Refused;
        }
    };
    for k in 0..STEPS {
        match sim.step() {
            Ok(()) => assert!(
                sim.pos
                    .iter()
                    .chain(&sim.vel)
                    .chain(&sim.omega)
                    .all(|v| v.iter().all(|c| c.is_finite())),
                "step {k}: Ok with a non-finite state"
            ),
            Err(e) => {
                assert!(!e.to_string().is_empty(), "an empty error message");
                return Reached::Refused;
            }
        }
    }
    Reached::Stepped
}

fn drive_sph_scene(bytes: &[u8]) {
    let Ok(text) = std::str::from_utf8(bytes) else {
        return;
    };
    let Ok(scene) = dustcal_sph::scene_file::Scene::parse(text, "fuzz.toml") else {
        return;
    };
    let _ = scene.validate();
}

fn config(cases: u32) -> ProptestConfig {
    ProptestConfig {
        cases,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

proptest! {
    #![proptest_config(config(400))]

    #[test]
    fn grain_scene_parser_never_panics(
        which in 0..GRAIN_SCENES.len(),
        muts in proptest::collection::vec(mutation(), 1..6),
    ) {
        let text = apply(GRAIN_SCENES[which].as_bytes(), &muts);
        let _ = drive_grain_scene(&text);
    }

    #[test]
    fn sph_scene_parser_never_panics(
        which in 0..SPH_SCENES.len(),
        muts in proptest::collection::vec(mutation(), 1..6),
    ) {
        let text = apply(SPH_SCENES[which].as_bytes(), &muts);
        drive_sph_scene(&text);
    }
}

// ---------------------------------------------------------------------------------------
// Sample reader.

fn sample() -> Sample {
    let m = Material::silicate();
    let d = m.equilibrium_distance();
    let pos: Vec<Vector3<f64>> = (0..12)
        .map(|k| Vector3::new((k % 3) as f64, ((k / 3) % 2) as f64, (k / 6) as f64) * d)
        .collect();
    let mut s = Sample::at_rest(m.params.clone(), pos, Provenance::default());
    s.detect_contacts(m.radius);
    s.forces = vec![Vector3::new(1e-3, 0.0, -1e-3); 12];
    s.torques = vec![Vector3::zeros(); 12];
    if let Some(c) = s.contacts.first_mut() {
        *c = ContactState { twist: 0.01, ..*c };
    }
    s
}

fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}

/// Start of the payload (after the three lines, the header and its newline).
fn payload_start(bytes: &[u8]) -> usize {
    let text = String::from_utf8_lossy(&bytes[..bytes.len().min(4096)]).to_string();
    let hl: usize = text.lines().nth(2).unwrap()["header_bytes=".len()..]
        .parse()
        .unwrap();
    text.lines().take(3).map(|l| l.len() + 1).sum::<usize>() + hl + 1
}

/// Re-stamps the payload checksum in the header (same length), so that payload edits
/// reach the physical checks behind it.
fn restamp(bytes: &mut [u8], start: usize) {
    let sum = format!("{:016x}", fnv1a64(&bytes[start..]));
    let key = b"\"payload_fnv1a64\": \"";
    if let Some(p) = bytes[..start].windows(key.len()).position(|w| w == key) {
        let at = p + key.len();
        bytes[at..at + 16].copy_from_slice(sum.as_bytes());
    }
}

#[derive(Debug, Clone)]
enum ByteMutation {
    Flip(usize, u8),
    Set(usize, u8),
    Truncate(usize),
    Insert(usize, Vec<u8>),
    /// Overwrite 8 payload bytes with an f64 (NaN, huge, …) and fix the checksum.
    PayloadF64(usize, f64),
    /// Overwrite 4 payload bytes with a u32 (contact ids) and fix the checksum.
    PayloadU32(usize, u32),
}

fn byte_mutation() -> impl Strategy<Value = ByteMutation> {
    let special = prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(-f64::INFINITY),
        Just(1e300),
        Just(0.0),
        Just(-1e-300),
        any::<f64>(),
    ];
    prop_oneof![
        (any::<usize>(), any::<u8>()).prop_map(|(a, b)| ByteMutation::Flip(a, b)),
        (any::<usize>(), any::<u8>()).prop_map(|(a, b)| ByteMutation::Set(a, b)),
        any::<usize>().prop_map(ByteMutation::Truncate),
        (
            any::<usize>(),
            proptest::collection::vec(any::<u8>(), 1..16)
        )
            .prop_map(|(a, b)| ByteMutation::Insert(a, b)),
        (any::<usize>(), special).prop_map(|(a, x)| ByteMutation::PayloadF64(a, x)),
        (any::<usize>(), any::<u32>()).prop_map(|(a, x)| ByteMutation::PayloadU32(a, x)),
    ]
}

fn mutate_sample(good: &[u8], muts: &[ByteMutation]) -> Vec<u8> {
    let start = payload_start(good);
    let mut b = good.to_vec();
    for m in muts {
        let n = b.len().max(1);
        match m {
            ByteMutation::Flip(at, x) => {
                if !b.is_empty() {
                    b[at % n] ^= x | 1;
                }
            }
            ByteMutation::Set(at, x) => {
                if !b.is_empty() {
                    b[at % n] = *x;
                }
            }
            ByteMutation::Truncate(at) => b.truncate(at % n),
            ByteMutation::Insert(at, bytes) => {
                let at = at % (b.len() + 1);
                b.splice(at..at, bytes.iter().copied());
            }
            ByteMutation::PayloadF64(at, x) => {
                if b.len() == good.len() {
                    let k = start + (at % ((b.len() - start) / 8)) * 8;
                    b[k..k + 8].copy_from_slice(&x.to_le_bytes());
                    restamp(&mut b, start);
                }
            }
            ByteMutation::PayloadU32(at, x) => {
                if b.len() == good.len() {
                    let k = start + (at % ((b.len() - start) / 4)) * 4;
                    b[k..k + 4].copy_from_slice(&x.to_le_bytes());
                    restamp(&mut b, start);
                }
            }
        }
    }
    b
}

proptest! {
    #![proptest_config(config(500))]

    #[test]
    fn sample_reader_never_panics(muts in proptest::collection::vec(byte_mutation(), 1..5)) {
        let good = sample_file::encode(&sample());
        let bytes = mutate_sample(&good, &muts);
        let p = Path::new("fuzz.dcs");
        for skip in [false, true] {
            let opts = ReadOptions { expected_material: None, skip_overlap_check: skip };
            if let Ok(s) = sample_file::decode(&bytes, p, &opts) {
                // What the reader accepts must be usable: finite, consistent lengths.
                prop_assert_eq!(s.velocities.len(), s.len());
                prop_assert!(s.positions.iter().all(|x| x.iter().all(|c| c.is_finite())));
            }
        }
    }
}

#[test]
fn the_unmutated_inputs_are_valid() {
    for t in GRAIN_SCENES {
        dustcal::scene::Scene::parse(t, Path::new("x.toml")).unwrap();
    }
    for t in SPH_SCENES {
        dustcal_sph::scene_file::Scene::parse(t, "x.toml").unwrap();
    }
    let good = sample_file::encode(&sample());
    sample_file::decode(&good, Path::new("x.dcs"), &Default::default()).unwrap();
    // A payload edit with a re-stamped checksum reaches the physical checks.
    let bad = mutate_sample(&good, &[ByteMutation::PayloadF64(0, f64::NAN)]);
    let e = sample_file::decode(&bad, Path::new("x.dcs"), &Default::default()).unwrap_err();
    assert!(e.to_string().contains("not finite"), "{e}");
}

/// The mutation mix does what it says: over 4000 drawn mutations (fixed seed) the share
/// of special number tokens is 3/16 within ±2 points (binomial σ ≈ 0.6 points), every
/// special token and NaN and ±inf floats occur, and fuzzed grain scenes reach every stage:
/// some are refused, and at least an eighth of one-mutation cases are accepted and stepped.
#[test]
fn fuzzing_reaches_its_special_values_and_the_engine() {
    let mut runner = TestRunner::new_with_rng(
        ProptestConfig::default(),
        TestRng::deterministic_rng(RngAlgorithm::ChaCha),
    );
    let strategy = mutation();
    let draws = 4000;
    let mut special = vec![0usize; NUMBERS.len()];
    let (mut nan, mut inf) = (0, 0);
    for _ in 0..draws {
        match strategy.new_tree(&mut runner).unwrap().current() {
            Mutation::Number(_, Replacement::Special(i)) => special[i] += 1,
            Mutation::Number(_, Replacement::Float(x)) if x.is_nan() => nan += 1,
            Mutation::Number(_, Replacement::Float(x)) if x.is_infinite() => inf += 1,
            _ => {}
        }
    }
    let share = special.iter().sum::<usize>() as f64 / draws as f64;
    assert!(
        (share - SPECIAL_SHARE).abs() < 0.02,
        "special share {share}"
    );
    assert!(
        special.iter().all(|&c| c > 0),
        "a special token never drawn: {special:?}"
    );
    assert!(nan > 0 && inf > 0, "NaN drawn {nan}×, ±inf {inf}×");

    let cases = 200;
    let mut reached = std::collections::BTreeMap::new();
    for k in 0..cases {
        let m = strategy.new_tree(&mut runner).unwrap().current();
        let base = GRAIN_SCENES[k % GRAIN_SCENES.len()];
        let r = drive_grain_scene(&apply(base.as_bytes(), &[m]));
        *reached.entry(format!("{r:?}")).or_insert(0usize) += 1;
    }
    let got = |k: &str| reached.get(k).copied().unwrap_or(0);
    assert!(got("Refused") > 0, "{reached:?}");
    // Measured: 38 of 200 stepped (most mutations break the TOML or a check refuses them).
    assert!(
        got("Stepped") * 8 >= cases,
        "too few fuzzed scenes stepped: {reached:?}"
    );
}

// ---------------------------------------------------------------------------------------
// Sweep files.

/// Valid sweep files to mutate: two shipped ones (profiles with seeds, point filters,
/// `set`, `method_set`, per-point `profile_set`, method samples) and two small ones (a
/// `phi_path`, variants, `variant_set`, two methods).
const SWEEP_FILES: [&str; 4] = [
    include_str!("../sweeps/tensile-bam.toml"),
    include_str!("../sweeps/shear.toml"),
    r#"[sweep]
name = "fuzz-lattice"
seeds = [1, 2]
threads = 1
[base.sample]
method = "lattice"
size_um = [4.0, 5.0, 4.0]
[base.experiment]
kind = "tensile"
pull_distance_um = 0.003
pull_ramp_um = 0.0
window_steps = 20
side_walls = false
push = { distance_radii = 0.002, speed_cm_s = 1.0 }
[[methods]]
name = "lattice"
phi_path = "sample.target_phi"
[[methods.points]]
phi = 0.6
[[methods.points]]
phi = 0.7
[[variants]]
name = "kappa2"
set = { "effects.glue.kappa_max" = 2.0 }
[[variants]]
name = "kappa3"
set = { "effects.glue.kappa_max" = 3.0, "material.normal_modifier" = 2.0 }
[profiles.quick]
seeds = [1]
variant_set.kappa3 = { "integrator.dt_fraction" = 0.02 }
"#,
    r#"[sweep]
name = "fuzz-compression"
seeds = [3]
profile = "small"
[base.experiment]
kind = "compression"
wall_speed_cm_s = 10.0
phi_stop = 0.5
phi_grid = [0.2, 0.3, 0.4, 0.5]
[[methods]]
name = "bam"
sample = { method = "bam", migration = "random", particles = 300, m1 = 1.0, m2 = 0.0 }
points = [{ phi = 0.3, set = { "sample.m2" = 0.5 } }, { phi = 0.4 }]
[[methods]]
name = "rbd"
sample = { method = "rbd", footprint_x_um = 10.0, footprint_z_um = 10.0, particles = 200 }
points = [{ phi = 0.2, profile_set = { small = { "sample.particles" = 100 } } }]
[profiles.small]
seeds = [1, 2]
points = [0.3, 0.2]
set = { "experiment.wall_speed_cm_s" = 20.0 }
"#,
];

/// How far a fuzzed sweep file got.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SweepReached {
    /// Not UTF-8, not TOML or not a sweep file.
    Unparsed,
    /// Parsed as TOML into the sweep's tables, then refused by a check with a message
    /// that names a key (`key: problem`).
    Refused,
    /// Accepted and expanded into runs, each checked.
    Expanded,
}

/// Parses a sweep file and expands it under its own profile and every other: never a
/// panic; a refusal is a message naming the key; every accepted expansion is a non-empty
/// list of runs with distinct directories whose scenes pass the checks a run starts with
/// (the scene's own, the material, Δt, the generator) and read back from their resolved
/// text (what a finished run stores beside its summary).
fn drive_sweep(bytes: &[u8]) -> SweepReached {
    let Ok(text) = std::str::from_utf8(bytes) else {
        return SweepReached::Unparsed;
    };
    let origin = Path::new("fuzz.toml");
    let file = match dustcal::sweep::SweepFile::parse(text, origin) {
        Ok(f) => f,
        // Errors of the TOML reader name the file and quote the line.
        Err(e) if e.to_string().starts_with("fuzz.toml: not a valid sweep") => {
            return SweepReached::Unparsed;
        }
        Err(e) => {
            let msg = e.to_string();
            let (key, problem) = msg.split_once(": ").unwrap_or(("", ""));
            assert!(
                !key.is_empty() && !problem.is_empty(),
                "a refusal without a key: {msg}"
            );
            return SweepReached::Refused;
        }
    };
    // Parsing expanded the file's own profile: expanding it again succeeds.
    let own = file.runs().expect("an accepted sweep expands");
    check_runs(&file, &own);
    let profiles: Vec<String> = file.profiles.keys().cloned().collect();
    for p in profiles {
        if let Ok(f) = file.clone().with_profile(Some(&p)) {
            let runs = f.runs().expect("an accepted profile expands");
            check_runs(&f, &runs);
        }
    }
    SweepReached::Expanded
}

fn check_runs(file: &dustcal::sweep::SweepFile, runs: &[dustcal::sweep::RunSpec]) {
    assert!(!runs.is_empty());
    let mut dirs = std::collections::BTreeSet::new();
    for r in runs {
        assert!(
            dirs.insert(r.dir.clone()),
            "two runs in {}",
            r.dir.display()
        );
        assert!(r.phi_target.is_finite() && r.phi_target > 0.0 && r.phi_target < 1.0);
        let seeds = file
            .profiles
            .get(file.sweep.profile.as_deref().unwrap_or(""))
            .and_then(|p| p.seeds.clone())
            .unwrap_or_else(|| file.sweep.seeds.clone());
        assert!(seeds.contains(&r.seed), "seed {} of no list", r.seed);
        let s = &r.scene;
        s.validate().unwrap();
        let m = Material::new(s.material.clone()).unwrap();
        time_step(&m, s.integrator.dt_fraction).unwrap();
        if let Some(g) = &s.sample {
            g.validate(&m).unwrap();
        }
        let text = dustcal::run::resolved_scene_text(s).expect("the scene writes as TOML");
        let back =
            dustcal::scene::Scene::parse(&text, Path::new("scene.toml")).unwrap_or_else(|e| {
                panic!(
                    "{}: the resolved scene does not read back: {e}",
                    r.dir.display()
                )
            });
        assert_eq!(
            dustcal::run::resolved_scene_text(&back),
            Some(text),
            "{}: the resolved scene changes on reading it back",
            r.dir.display()
        );
    }
}

proptest! {
    #![proptest_config(config(300))]

    /// The mutations of the scene fuzz (special number tokens at the asserted 3/16 rate,
    /// arbitrary floats, line and byte edits).
    #[test]
    fn sweep_files_parse_and_expand_without_panicking(
        which in 0..SWEEP_FILES.len(),
        muts in proptest::collection::vec(mutation(), 1..6),
    ) {
        let text = apply(SWEEP_FILES[which].as_bytes(), &muts);
        let _ = drive_sweep(&text);
    }
}

/// The unmutated sweep files expand, and fuzzing reaches every stage: of 400 one-mutation
/// cases drawn with a fixed seed, at least 30 are refused with a message naming the key
/// and at least 100 are accepted and expanded.
#[test]
fn sweep_fuzzing_reaches_refusals_and_expansions() {
    for t in SWEEP_FILES {
        assert_eq!(drive_sweep(t.as_bytes()), SweepReached::Expanded);
    }
    let mut runner = TestRunner::new_with_rng(
        ProptestConfig::default(),
        TestRng::deterministic_rng(RngAlgorithm::ChaCha),
    );
    let strategy = mutation();
    let cases = 400;
    let mut reached = std::collections::BTreeMap::new();
    for k in 0..cases {
        let m = strategy.new_tree(&mut runner).unwrap().current();
        let base = SWEEP_FILES[k % SWEEP_FILES.len()];
        let r = drive_sweep(&apply(base.as_bytes(), &[m]));
        *reached.entry(format!("{r:?}")).or_insert(0usize) += 1;
    }
    let got = |k: &str| reached.get(k).copied().unwrap_or(0);
    // Measured: 118 expanded, 53 refused, 229 unparsed (most mutations break the TOML or
    // the sweep's tables); bounds 100 and 30.
    assert!(got("Refused") >= 30, "{reached:?}");
    assert!(got("Expanded") >= 100, "{reached:?}");
}
