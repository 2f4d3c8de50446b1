//! Bounded fuzzing of the SPH inputs with proptest (no persistence file). Random mutations
//! of valid inputs must give a clear error or a usable value, never a panic or a NaN:
//!
//! - Scene files: mutations of the five shipped scenes at a coarse Δx (each builds at most
//!   ≈ 260 particles). A number is replaced in 6 of 10 mutations: half the time by a
//!   special token (NaN, ±inf, 1e999, 1e-320, huge and tiny numbers, strings, booleans,
//!   arrays, tables), a quarter by the value scaled by 10^k (|k| ≤ 8), a quarter by any
//!   f64. Every accepted scene of at most [`MAX_PARTICLES`] particles is run with at most
//!   [`STEPS`] steps per simulation (the scene's `max_steps`): the run ends Ok with a
//!   finite series and final state, or with a clear error that is not a non-finite state
//!   (a density the watchdog stops, a time step below its floor); a refusal names the key.
//! - Material tables (`MaterialTable::read`, what `[material] table` loads): byte and token
//!   mutations of a valid format-2 CSV with its `.meta.json` sidecar, of a format-1 CSV
//!   with its `#` header, and of a JSON table. An accepted table has a strictly increasing
//!   φ grid inside (0, 1), finite strengths > 0 and finite std ≥ 0, and every shear model
//!   reads finite strengths ≥ 0 from it at any φ; a refused one names the file, and the
//!   row, line, column or entry where the problem is one.
//!
//! ```text
//! cargo test --release -p dustcal-sph --test fuzz
//! ```
//!
//! Set `SPH_FUZZ_VERBOSE=1` to print what the fuzzed inputs reached.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dustcal_sph::error::SphError;
use dustcal_sph::material::{MaterialTable, ShearModel, StrengthModel, StrengthSource};
use dustcal_sph::runners::run;
use dustcal_sph::scene_file::Scene;
use proptest::prelude::*;
use proptest::strategy::ValueTree;
use proptest::test_runner::{RngAlgorithm, TestRng, TestRunner};

fn verbose() -> bool {
    std::env::var_os("SPH_FUZZ_VERBOSE").is_some()
}

fn config(cases: u32) -> ProptestConfig {
    ProptestConfig {
        cases,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// A fresh scratch directory of this test process (numbered: tests run in parallel).
fn scratch(name: &str) -> PathBuf {
    static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let k = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let d = std::env::temp_dir().join(format!(
        "dustcal-sph-fuzz-{}-{k}-{name}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

// ---------------------------------------------------------------------------------------
// Scene files.

/// The shipped scenes with `numerics.dx_m` coarsened so that each builds at most ≈ 260
/// particles (die 256, unconfined 3D ≈ 170, Brazilian 78, wall impact 3D ≈ 110 per case,
/// shear 128; die and shear at a Δx that divides their boxes); every other key is as shipped.
fn base_scenes() -> [(&'static str, String); 5] {
    let coarse = |text: &str, dx: &str| {
        let out: Vec<String> = text
            .lines()
            .map(|l| {
                if l.trim_start().starts_with("dx_m") {
                    format!("dx_m = {dx}")
                } else {
                    l.to_string()
                }
            })
            .collect();
        out.join("\n") + "\n"
    };
    [
        (
            "die-compaction",
            coarse(include_str!("../scenes/die-compaction.toml"), "1.25e-4"),
        ),
        (
            "unconfined-compression",
            coarse(
                include_str!("../scenes/unconfined-compression.toml"),
                "3.3e-4",
            ),
        ),
        (
            "brazilian-disk",
            coarse(include_str!("../scenes/brazilian-disk.toml"), "4.0e-4"),
        ),
        (
            "wall-impact",
            coarse(include_str!("../scenes/wall-impact.toml"), "3.3e-4"),
        ),
        (
            "simple-shear",
            coarse(include_str!("../scenes/simple-shear.toml"), "1.25e-4"),
        ),
    ]
}

/// Replacement tokens for a number: non-finite and out-of-range numbers, huge and tiny
/// ones, signs, integers out of range, and other types in its place.
const SPECIALS: [&str; 26] = [
    "nan",
    "+nan",
    "inf",
    "-inf",
    "1e999",
    "-1e999",
    "1e-320",
    "5e-324",
    "-1e-320",
    "1e308",
    "-1e308",
    "1e30",
    "1e-30",
    "0",
    "-0.0",
    "-1",
    "18446744073709551616",
    "-9223372036854775809",
    "\"1.0\"",
    "'nan'",
    "true",
    "false",
    "[]",
    "[1.0, 2.0]",
    "{}",
    "0x10",
];

/// What replaces a number token.
#[derive(Debug, Clone)]
enum Replacement {
    /// One of [`SPECIALS`].
    Special(usize),
    /// The number times 10^k (stays a valid number of its key's type more often).
    Scale(i32),
    /// Any f64, NaN, ±inf and subnormals included, written as `{:e}`.
    Float(f64),
}

#[derive(Debug, Clone)]
enum Mutation {
    /// Replace the k-th number token (modulo their count).
    Number(usize, Replacement),
    DeleteLine(usize),
    DuplicateLine(usize),
    InsertBytes(usize, Vec<u8>),
    Truncate(usize),
}

fn replacement() -> impl Strategy<Value = Replacement> {
    prop_oneof![
        2 => (0..SPECIALS.len()).prop_map(Replacement::Special),
        1 => (-8i32..=8).prop_map(Replacement::Scale),
        // ANY includes NaN, the infinities, zeros and subnormals (any::<f64>() does not).
        1 => proptest::num::f64::ANY.prop_map(Replacement::Float),
    ]
}

/// Share of mutations that put a special token in place of a number: 6/10 replace a
/// number, half of those with a special token.
const SPECIAL_SHARE: f64 = 0.3;

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        6 => (any::<usize>(), replacement()).prop_map(|(k, r)| Mutation::Number(k, r)),
        1 => any::<usize>().prop_map(Mutation::DeleteLine),
        1 => any::<usize>().prop_map(Mutation::DuplicateLine),
        1 => (any::<usize>(), proptest::collection::vec(any::<u8>(), 1..8))
            .prop_map(|(a, b)| Mutation::InsertBytes(a, b)),
        1 => any::<usize>().prop_map(Mutation::Truncate),
    ]
}

/// Byte ranges of the number values of a TOML text (a digit, or a sign before one, not
/// inside a name, a string or a comment), each with the key it belongs to (the name
/// before the nearest `=` on its line).
fn number_spans(text: &[u8]) -> Vec<(usize, usize, String)> {
    let mut spans = Vec::new();
    let (mut in_string, mut in_comment) = (false, false);
    let mut line_start = 0;
    let mut i = 0;
    while i < text.len() {
        let c = text[i];
        if c == b'\n' {
            (in_string, in_comment) = (false, false);
            line_start = i + 1;
            i += 1;
            continue;
        }
        if in_comment {
            i += 1;
            continue;
        }
        if c == b'"' || c == b'\'' {
            in_string = !in_string;
            i += 1;
            continue;
        }
        if in_string {
            i += 1;
            continue;
        }
        if c == b'#' {
            in_comment = true;
            i += 1;
            continue;
        }
        let starts = c.is_ascii_digit()
            || ((c == b'-' || c == b'+') && text.get(i + 1).is_some_and(u8::is_ascii_digit));
        let after_name = i > 0 && (text[i - 1].is_ascii_alphanumeric() || text[i - 1] == b'_');
        if starts && !after_name {
            let s = i;
            i += 1;
            while i < text.len()
                && (text[i].is_ascii_alphanumeric() || matches!(text[i], b'.' | b'-' | b'+' | b'_'))
            {
                i += 1;
            }
            let before = String::from_utf8_lossy(&text[line_start..s]).to_string();
            let key = before
                .rsplit_once('=')
                .map(|(k, _)| {
                    k.rsplit(|c: char| !(c.is_alphanumeric() || c == '_'))
                        .find(|w| !w.is_empty())
                        .unwrap_or("")
                        .to_string()
                })
                .unwrap_or_default();
            spans.push((s, i, key));
        } else {
            i += 1;
        }
    }
    spans
}

fn apply(text: &[u8], muts: &[Mutation]) -> Vec<u8> {
    let mut t = text.to_vec();
    for m in muts {
        let mut lines: Vec<Vec<u8>> = t.split(|&b| b == b'\n').map(<[u8]>::to_vec).collect();
        let n = lines.len().max(1);
        match m {
            Mutation::Number(k, r) => {
                let spans = number_spans(&t);
                if spans.is_empty() {
                    continue;
                }
                let (s, e, _) = &spans[k % spans.len()];
                let old = String::from_utf8_lossy(&t[*s..*e]).to_string();
                let v = match r {
                    Replacement::Special(i) => SPECIALS[*i].to_string(),
                    Replacement::Scale(k) => match old.replace('_', "").parse::<f64>() {
                        Ok(x) => format!("{:e}", x * 10f64.powi(*k)),
                        Err(_) => old,
                    },
                    Replacement::Float(x) => format!("{x:e}"),
                };
                t.splice(*s..*e, v.bytes());
            }
            Mutation::DeleteLine(k) => {
                lines.remove(k % n);
                t = lines.join(&b'\n');
            }
            Mutation::DuplicateLine(k) => {
                let line = lines[k % n].clone();
                lines.insert(k % n, line);
                t = lines.join(&b'\n');
            }
            Mutation::InsertBytes(at, bytes) => {
                let at = at % (t.len() + 1);
                t.splice(at..at, bytes.iter().copied());
            }
            Mutation::Truncate(at) => {
                let at = at % (t.len() + 1);
                t.truncate(at);
            }
        }
    }
    t
}

/// Most steps of each simulation of a fuzzed scene.
const STEPS: u64 = 60;
/// Largest fuzzed scene that is run (free particles per simulation).
const MAX_PARTICLES: f64 = 1500.0;

/// How far a fuzzed scene got.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
enum Reached {
    /// Not UTF-8, not TOML or not a scene.
    Unparsed,
    /// Parsed, then refused by the validation with a message naming the key.
    Refused,
    /// Accepted but builds more than [`MAX_PARTICLES`] particles: not run here.
    TooLarge,
    /// Accepted and run: stopped with this clear error (its variant; never `NonFinite`).
    Stopped(String),
    /// Accepted and run to its end or its step limit: finite series and final state.
    Ran,
}

/// Parses a fuzzed scene and, when it is accepted and small, runs it with at most
/// [`STEPS`] steps per simulation; asserts a clear error or a finite outcome.
fn drive_scene(bytes: &[u8]) -> Reached {
    let Ok(text) = std::str::from_utf8(bytes) else {
        return Reached::Unparsed;
    };
    let mut sc = match Scene::parse(text, "fuzz.toml") {
        Ok(sc) => sc,
        Err(SphError::Parse { msg, .. }) => {
            assert!(!msg.is_empty(), "an empty parse message");
            return Reached::Unparsed;
        }
        Err(e @ SphError::Scene { .. }) => {
            let SphError::Scene { ref key, .. } = e else {
                unreachable!()
            };
            assert!(
                !key.is_empty() && e.to_string().contains("fuzz.toml"),
                "a refusal without its key or file: {e}"
            );
            return Reached::Refused;
        }
        Err(e) => panic!("parse gave neither a parse error nor a key: {e}"),
    };
    if sc.particle_estimate() > MAX_PARTICLES {
        return Reached::TooLarge;
    }
    sc.max_steps = Some(STEPS);
    sc.output.final_state = true;
    match run(&sc, None) {
        Ok(res) => {
            let finite = |rows: &[Vec<f64>]| rows.iter().flatten().all(|x| x.is_finite());
            assert!(finite(&res.series.rows), "a non-finite series: {text}");
            if let Some(f) = &res.final_state {
                assert!(
                    !f.rows.is_empty() && finite(&f.rows),
                    "a non-finite final state: {text}"
                );
            }
            Reached::Ran
        }
        Err(e) => {
            let msg = e.to_string();
            assert!(!msg.is_empty(), "an empty error message");
            // A NaN reached the state of an accepted scene: the validation let through a
            // value the solver cannot integrate.
            assert!(
                !matches!(e, SphError::NonFinite { .. }),
                "an accepted scene went non-finite: {msg}\n{text}"
            );
            if verbose() {
                // The lines the mutations changed.
                let bases = base_scenes();
                let changed: Vec<&str> = text
                    .lines()
                    .filter(|l| !bases.iter().any(|(_, b)| b.lines().any(|x| x == *l)))
                    .collect();
                eprintln!("stopped: {msg}\n    after {changed:?}");
            }
            let variant = format!("{e:?}");
            let variant = variant
                .split([' ', '(', '{'])
                .next()
                .unwrap_or("")
                .to_string();
            Reached::Stopped(variant)
        }
    }
}

proptest! {
    #![proptest_config(config(400))]

    #[test]
    fn sph_scenes_fuzzed_and_run_give_a_clear_error_or_a_finite_state(
        which in 0..5usize,
        muts in proptest::collection::vec(mutation(), 1..4),
    ) {
        let bases = base_scenes();
        let text = apply(bases[which].1.as_bytes(), &muts);
        let _ = drive_scene(&text);
    }
}

#[test]
fn the_coarse_base_scenes_are_valid_small_and_run() {
    for (name, text) in base_scenes() {
        let sc = Scene::parse(&text, name).unwrap_or_else(|e| panic!("{name}: {e}"));
        let n = sc.particle_estimate();
        assert!((50.0..=260.0).contains(&n), "{name}: {n} particles");
        assert_eq!(drive_scene(text.as_bytes()), Reached::Ran, "{name}");
        // Every number of the file is a key's value the fuzzer can replace.
        assert!(
            number_spans(text.as_bytes())
                .iter()
                .all(|(_, _, k)| !k.is_empty()),
            "{name}"
        );
    }
}

/// The mutation mix does what it says. Over 6000 mutations drawn with a fixed seed, the
/// share of special tokens is 0.3 within ±2 points (binomial σ ≈ 0.6 points); every
/// special token occurs, and so do NaN and ±inf floats; and every numeric key of every
/// base scene receives a special token, at least a third as often as the uniform rate
/// expects. Of 150 one-mutation scenes, some are refused and at least a fifth run.
#[test]
fn scene_fuzzing_reaches_every_numeric_key_with_special_values_and_runs() {
    let mut runner = TestRunner::new_with_rng(
        ProptestConfig::default(),
        TestRng::deterministic_rng(RngAlgorithm::ChaCha),
    );
    let strategy = mutation();
    let bases = base_scenes();
    let spans: Vec<_> = bases
        .iter()
        .map(|(_, t)| number_spans(t.as_bytes()))
        .collect();
    let mut hits: Vec<Vec<usize>> = spans.iter().map(|s| vec![0; s.len()]).collect();
    let mut special = [0usize; SPECIALS.len()];
    let (mut nan, mut inf) = (0, 0);
    let draws = 6000;
    for k in 0..draws {
        let b = k % bases.len();
        match strategy.new_tree(&mut runner).unwrap().current() {
            Mutation::Number(t, Replacement::Special(i)) => {
                special[i] += 1;
                hits[b][t % spans[b].len()] += 1;
            }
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
    assert!(special.iter().all(|&c| c > 0), "{special:?}");
    assert!(nan > 0 && inf > 0, "NaN drawn {nan}×, ±inf {inf}×");
    for (b, h) in hits.iter().enumerate() {
        let expected = SPECIAL_SHARE * (draws / bases.len()) as f64 / h.len() as f64;
        let (min, at) = h.iter().enumerate().map(|(i, &c)| (c, i)).min().unwrap();
        assert!(
            min as f64 >= expected / 3.0,
            "{}: key `{}` got {min} special values, {expected:.1} expected",
            bases[b].0,
            spans[b][at].2
        );
    }

    let cases = 150;
    let mut reached: BTreeMap<Reached, usize> = BTreeMap::new();
    let t0 = std::time::Instant::now();
    for k in 0..cases {
        let m = strategy.new_tree(&mut runner).unwrap().current();
        let text = apply(
            bases[k % bases.len()].1.as_bytes(),
            std::slice::from_ref(&m),
        );
        let r = drive_scene(&text);
        if verbose() && matches!(r, Reached::Stopped(_)) {
            let spans = number_spans(bases[k % bases.len()].1.as_bytes());
            let key = match &m {
                Mutation::Number(t, _) => spans[t % spans.len()].2.clone(),
                _ => String::new(),
            };
            eprintln!("{}: {m:?} on `{key}`: {r:?}", bases[k % bases.len()].0);
        }
        *reached.entry(r).or_insert(0) += 1;
    }
    if verbose() {
        eprintln!(
            "{cases} one-mutation scenes in {:.1} s: {reached:?}",
            t0.elapsed().as_secs_f64()
        );
    }
    assert!(reached.contains_key(&Reached::Refused), "{reached:?}");
    let ran = reached.get(&Reached::Ran).copied().unwrap_or(0);
    assert!(ran * 5 >= cases, "too few fuzzed scenes ran: {reached:?}");
}

// ---------------------------------------------------------------------------------------
// Material tables.

/// A format-2 table of the published laws on φ = 0.15, 0.18, …, 0.57, its columns marked
/// as measured over 0.15–0.57, written as CSV plus sidecar; returns (CSV, sidecar) bytes.
fn format2_table() -> (Vec<u8>, Vec<u8>) {
    let grid: Vec<f64> = (0..15).map(|i| 0.15 + 0.03 * i as f64).collect();
    let mut t = MaterialTable::from_published_laws(&grid);
    for c in &mut t.provenance.columns {
        c.phi_measured = Some([0.15, 0.57]);
    }
    let d = scratch("format2");
    let path = d.join("material.csv");
    t.write_csv(&path).unwrap();
    let csv = std::fs::read(&path).unwrap();
    let side = std::fs::read(dustcal_persist::sidecar_path(&path)).unwrap();
    let _ = std::fs::remove_dir_all(&d);
    (csv, side)
}

/// A table base: (name, file name, bytes, sidecar bytes).
type TableBase = (&'static str, &'static str, Vec<u8>, Option<Vec<u8>>);

/// The table bases, made once (the format-2 table is written with fsyncs).
fn table_bases() -> &'static [TableBase] {
    static BASES: std::sync::OnceLock<Vec<TableBase>> = std::sync::OnceLock::new();
    BASES.get_or_init(make_table_bases)
}

fn make_table_bases() -> Vec<TableBase> {
    let (csv, side) = format2_table();
    vec![
        ("format 2 CSV", "material.csv", csv, Some(side)),
        (
            "format 1 CSV",
            "material.csv",
            include_bytes!("../../calibration/tests/data/material_v1.csv").to_vec(),
            None,
        ),
        (
            "format 1 JSON",
            "material.json",
            include_bytes!("../../calibration/tests/data/material_v1.json").to_vec(),
            None,
        ),
    ]
}

/// Replacement tokens for a table cell or a JSON number.
const CELLS: [&str; 22] = [
    "nan", "NaN", "inf", "-inf", "1e999", "1e-320", "5e-324", "1e308", "-1e308", "0", "-0", "-1",
    "1", "1.5", "0.5", "", "abc", "1,2", "\"3\"", "0x10", "true", "null",
];

#[derive(Debug, Clone)]
enum TableMutation {
    Flip(usize, u8),
    Set(usize, u8),
    Insert(usize, Vec<u8>),
    Delete(usize, usize),
    Truncate(usize),
    /// Replace the k-th number token by one of [`CELLS`].
    Cell(usize, usize),
    /// Scale the k-th number token by 10^e, or negate it (e = 0).
    Scale(usize, i32),
    SwapLines(usize, usize),
    DuplicateLine(usize),
    DeleteLine(usize),
}

fn table_mutation() -> impl Strategy<Value = TableMutation> {
    prop_oneof![
        1 => (any::<usize>(), any::<u8>()).prop_map(|(a, b)| TableMutation::Flip(a, b)),
        1 => (any::<usize>(), any::<u8>()).prop_map(|(a, b)| TableMutation::Set(a, b)),
        1 => (any::<usize>(), proptest::collection::vec(any::<u8>(), 1..6))
            .prop_map(|(a, b)| TableMutation::Insert(a, b)),
        1 => (any::<usize>(), 1..20usize).prop_map(|(a, n)| TableMutation::Delete(a, n)),
        1 => any::<usize>().prop_map(TableMutation::Truncate),
        3 => (any::<usize>(), 0..CELLS.len()).prop_map(|(k, c)| TableMutation::Cell(k, c)),
        2 => (any::<usize>(), -6i32..=6).prop_map(|(k, e)| TableMutation::Scale(k, e)),
        1 => (any::<usize>(), any::<usize>()).prop_map(|(a, b)| TableMutation::SwapLines(a, b)),
        1 => any::<usize>().prop_map(TableMutation::DuplicateLine),
        1 => any::<usize>().prop_map(TableMutation::DeleteLine),
    ]
}

/// Byte ranges of the numbers of a CSV or JSON text (not inside a word).
fn table_numbers(t: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut i = 0;
    while i < t.len() {
        let c = t[i];
        let starts =
            c.is_ascii_digit() || (c == b'-' && t.get(i + 1).is_some_and(u8::is_ascii_digit));
        if starts && (i == 0 || !(t[i - 1].is_ascii_alphanumeric() || t[i - 1] == b'_')) {
            let s = i;
            i += 1;
            while i < t.len()
                && (t[i].is_ascii_digit() || matches!(t[i], b'.' | b'e' | b'E' | b'-' | b'+'))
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

fn mutate_table(good: &[u8], muts: &[TableMutation]) -> Vec<u8> {
    let mut b = good.to_vec();
    for m in muts {
        let n = b.len().max(1);
        match m {
            TableMutation::Flip(at, x) => {
                if !b.is_empty() {
                    b[at % n] ^= x | 1;
                }
            }
            TableMutation::Set(at, x) => {
                if !b.is_empty() {
                    b[at % n] = *x;
                }
            }
            TableMutation::Insert(at, bytes) => {
                let at = at % (b.len() + 1);
                b.splice(at..at, bytes.iter().copied());
            }
            TableMutation::Delete(at, k) => {
                let at = at % n;
                let end = (at + k).min(b.len());
                b.drain(at.min(b.len())..end);
            }
            TableMutation::Truncate(at) => b.truncate(at % n),
            TableMutation::Cell(k, c) => {
                let spans = table_numbers(&b);
                if let Some(&(s, e)) = spans.get(k % spans.len().max(1)) {
                    b.splice(s..e, CELLS[*c].bytes());
                }
            }
            TableMutation::Scale(k, e) => {
                let spans = table_numbers(&b);
                if let Some(&(s, end)) = spans.get(k % spans.len().max(1))
                    && let Ok(x) = String::from_utf8_lossy(&b[s..end]).parse::<f64>()
                {
                    let y = if *e == 0 { -x } else { x * 10f64.powi(*e) };
                    b.splice(s..end, format!("{y}").bytes());
                }
            }
            TableMutation::SwapLines(x, y) => {
                let mut lines: Vec<Vec<u8>> =
                    b.split(|&c| c == b'\n').map(<[u8]>::to_vec).collect();
                let l = lines.len();
                lines.swap(x % l, y % l);
                b = lines.join(&b'\n');
            }
            TableMutation::DuplicateLine(x) => {
                let mut lines: Vec<Vec<u8>> =
                    b.split(|&c| c == b'\n').map(<[u8]>::to_vec).collect();
                let l = lines.len();
                let line = lines[x % l].clone();
                lines.insert(x % l, line);
                b = lines.join(&b'\n');
            }
            TableMutation::DeleteLine(x) => {
                let mut lines: Vec<Vec<u8>> =
                    b.split(|&c| c == b'\n').map(<[u8]>::to_vec).collect();
                let l = lines.len();
                lines.remove(x % l);
                b = lines.join(&b'\n');
            }
        }
    }
    b
}

/// φ at which an accepted table is read: inside, between and outside its rows, over
/// 0 ≤ φ ≤ 1 (the density watchdog keeps the solver inside 0 < φ ≤ 1).
fn probe_phi() -> Vec<f64> {
    let mut v: Vec<f64> = (0..=100).map(|i| 0.01 * i as f64).collect();
    v.extend([1e-300, 0.125, 0.58]);
    v
}

/// How a fuzzed table was read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum TableOutcome {
    Accepted,
    Refused,
}

/// Writes the fuzzed table (and sidecar) into `dir`, reads it as the SPH solver does, and
/// checks what it gives.
fn drive_table(
    dir: &Path,
    file: &str,
    bytes: &[u8],
    side: Option<&[u8]>,
) -> (TableOutcome, String) {
    let path = dir.join(file);
    std::fs::write(&path, bytes).unwrap();
    let side_path = dustcal_persist::sidecar_path(&path);
    match side {
        Some(s) => std::fs::write(&side_path, s).unwrap(),
        None => {
            let _ = std::fs::remove_file(&side_path);
        }
    }
    match dustcal_sph::material::load_table(&path) {
        Ok(t) => {
            let n = t.phi.len();
            assert!(n > 0, "an accepted table without rows");
            assert!(
                t.phi.iter().all(|p| *p > 0.0 && *p < 1.0) && t.phi.windows(2).all(|w| w[0] < w[1]),
                "accepted φ grid not strictly increasing inside (0, 1): {:?}",
                t.phi
            );
            for (name, col, strength) in [
                ("tensile", &t.tensile_pa, true),
                ("shear", &t.shear_pa, true),
                ("compressive", &t.compressive_pa, true),
                ("tensile std", &t.tensile_std_pa, false),
                ("shear std", &t.shear_std_pa, false),
                ("compressive std", &t.compressive_std_pa, false),
            ] {
                assert_eq!(col.len(), n, "{name}");
                assert!(
                    col.iter()
                        .all(|&v| v.is_finite() && if strength { v > 0.0 } else { v >= 0.0 }),
                    "accepted {name} column {col:?}"
                );
            }
            let source = StrengthSource::Table(Box::new(t));
            for model in ShearModel::ALL {
                let st = StrengthModel {
                    source: source.clone(),
                    model,
                    sigma_cap_pa: 1e7,
                };
                for phi in probe_phi() {
                    let s = st.at(phi);
                    for (what, v) in [("Σ", s.sigma), ("T", s.tensile), ("Y", s.yield_y)] {
                        assert!(
                            v.is_finite() && v >= 0.0,
                            "{model:?} φ = {phi}: {what} = {v}"
                        );
                    }
                }
            }
            (TableOutcome::Accepted, String::new())
        }
        Err(msg) => {
            let file_named = msg.contains(&path.display().to_string())
                || msg.contains(&side_path.display().to_string());
            assert!(file_named, "the error names neither file: {msg}");
            (TableOutcome::Refused, msg)
        }
    }
}

/// Where in the file a refusal points: a row, line, column or grid entry, or a problem of
/// the whole file (its encoding, its format version, no rows, a sidecar key).
fn located(msg: &str) -> bool {
    let places = ["line ", "row ", "column", "entry "];
    let whole = [
        "valid UTF-8",
        "format_version",
        "sidecar",
        "empty phi grid",
        "EOF while parsing",
        "provenance",
    ];
    places.iter().chain(&whole).any(|p| msg.contains(p))
}

proptest! {
    #![proptest_config(config(400))]

    #[test]
    fn material_tables_fuzzed_are_read_or_refused_with_file_and_place(
        which in 0..3usize,
        on_sidecar in proptest::bool::weighted(0.25),
        muts in proptest::collection::vec(table_mutation(), 1..4),
    ) {
        let bases = table_bases();
        let (_, file, good, side) = &bases[which];
        let dir = scratch("table");
        let (bytes, side) = match side {
            Some(s) if on_sidecar => (good.clone(), Some(mutate_table(s, &muts))),
            s => (mutate_table(good, &muts), s.clone()),
        };
        let (outcome, msg) = drive_table(&dir, file, &bytes, side.as_deref());
        let _ = std::fs::remove_dir_all(&dir);
        if outcome == TableOutcome::Refused {
            prop_assert!(located(&msg), "a refusal that names no place: {msg}");
        }
    }
}

/// The bases read; a cell with NaN is refused naming the line and column; and the mix of
/// 300 fuzzed tables drawn with a fixed seed reaches both outcomes.
#[test]
fn material_table_fuzzing_reaches_acceptance_and_refusal() {
    let dir = scratch("table-mix");
    for (name, file, good, side) in table_bases() {
        let (o, msg) = drive_table(&dir, file, good, side.as_deref());
        assert_eq!(o, TableOutcome::Accepted, "{name}: {msg}");
    }
    let (_, file, good, side) = &table_bases()[0];
    // The 2nd number token of the format-2 CSV is the first row's tensile strength: "nan"
    // parses as a number, and the table check refuses it by its data row (0) and column.
    let bad = mutate_table(good, &[TableMutation::Cell(1, 0)]);
    let (o, msg) = drive_table(&dir, file, &bad, side.as_deref());
    assert_eq!(o, TableOutcome::Refused);
    assert!(
        msg.contains("row 0 ") && msg.contains("tensile_Pa"),
        "{msg}"
    );
    // "abc" is no number: refused by its line in the file (the header is line 1).
    let bad = mutate_table(good, &[TableMutation::Cell(1, 16)]);
    let (_, msg) = drive_table(&dir, file, &bad, side.as_deref());
    assert!(
        msg.contains("line 2,") && msg.contains("tensile_Pa"),
        "{msg}"
    );

    let mut runner = TestRunner::new_with_rng(
        ProptestConfig::default(),
        TestRng::deterministic_rng(RngAlgorithm::ChaCha),
    );
    let strategy = proptest::collection::vec(table_mutation(), 1..3);
    let mut outcomes: BTreeMap<TableOutcome, usize> = BTreeMap::new();
    let mut kinds: BTreeMap<String, usize> = BTreeMap::new();
    let bases = table_bases();
    for k in 0..300 {
        let (_, file, good, side) = &bases[k % bases.len()];
        let muts = strategy.new_tree(&mut runner).unwrap().current();
        let (o, msg) = drive_table(&dir, file, &mutate_table(good, &muts), side.as_deref());
        *outcomes.entry(o).or_insert(0) += 1;
        if o == TableOutcome::Refused {
            assert!(located(&msg), "{msg}");
            // The message after the file name, its digits blanked (one line per kind).
            let kind: String = msg
                .split_once(": ")
                .map_or("", |(_, rest)| rest)
                .chars()
                .map(|c| if c.is_ascii_digit() { '#' } else { c })
                .take(60)
                .collect();
            *kinds.entry(kind).or_insert(0) += 1;
        }
    }
    if verbose() {
        eprintln!("tables: {outcomes:?}");
        for (k, n) in &kinds {
            eprintln!("  {n:4} {k}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    let acc = outcomes.get(&TableOutcome::Accepted).copied().unwrap_or(0);
    let refused = outcomes.get(&TableOutcome::Refused).copied().unwrap_or(0);
    assert!(acc >= 30 && refused >= 30, "{outcomes:?}");
}
