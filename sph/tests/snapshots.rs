//! Particle snapshots (docs/sph.md, "Snapshots"): binary VTU frames and their `.pvd`
//! collection, read back here by a reader of their own (base64 payloads, u64 byte counts),
//! and checked against the run: frames at step 0, every `snapshot_every`-th step and the
//! last step at the run's times; the final frame holds the final state; the stress tensor
//! is −p I + S. A run interrupted and resumed, also past frames written after its last
//! checkpoint, lists every frame once. The legacy VTK writer keeps its files. ≈ 5 s in
//! release on 2 cores.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use base64::Engine as _;
use dustcal_sph::SphError;
use dustcal_sph::checkpoint::{Checkpointer, FILE_NAME, Policy, scene_identity};
use dustcal_sph::output::Series;
use dustcal_sph::runners::{RunResult, run, run_with};
use dustcal_sph::scene_file::Scene;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dustcal-sph-snap-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const RHO_S: f64 = 2000.0;

/// The 8 × 8-particle plane-strain block of the checkpoint tests, compressed to a strain of
/// 0.3 % (a few tens of steps), a series row every step.
fn block(output: &str) -> Scene {
    Scene::parse(
        &format!(
            r#"format_version = 1
kind = "unconfined-compression"
dim = 2
[material]
rho_s_kg_m3 = {RHO_S:?}
k0_check = "off"
[numerics]
dx_m = 1.0e-4
[unconfined]
width_m = 8.0e-4
height_m = 8.0e-4
phi = 0.35
platen_speed_m_s = 0.05
strain_end = 0.003
plateau_from_strain = 0.0015
[output]
series_every = 1
final_state = true
{output}"#
        ),
        "test",
    )
    .unwrap()
}

/// The two-case wall impact of the checkpoint tests: one sub-run (and collection) per case.
fn impact(output: &str) -> Scene {
    Scene::parse(
        &format!(
            r#"format_version = 1
kind = "wall-impact"
dim = 2
[material]
rho_s_kg_m3 = {RHO_S:?}
k0_check = "off"
[numerics]
dx_m = 1.0e-4
artificial_stress = 0.3
[impact]
diameter_m = 8.0e-4
contact_times = 2.0
cases = [
  {{ phi = 0.35, speed_m_s = 1.0 }},
  {{ phi = 0.2, speed_m_s = 1.0 }},
]
[output]
series_every = 10
{output}"#
        ),
        "test",
    )
    .unwrap()
}

// ---------------------------------------------------------------------------------------
// A reader of the files, independent of the writer.
// ---------------------------------------------------------------------------------------

/// The value of attribute `key` in the start tag `tag`.
fn attr<'a>(tag: &'a str, key: &str) -> Option<&'a str> {
    let pat = format!(" {key}=\"");
    let start = tag.find(&pat)? + pat.len();
    let len = tag[start..].find('"')?;
    Some(&tag[start..start + len])
}

/// One `<DataSet>` of a collection: the timestep and the file.
fn read_pvd(path: &Path) -> Vec<(f64, String)> {
    let text = std::fs::read_to_string(path).unwrap();
    assert!(
        text.contains("<VTKFile type=\"Collection\"") && text.trim_end().ends_with("</VTKFile>"),
        "{}: not a complete collection",
        path.display()
    );
    text.split("<DataSet")
        .skip(1)
        .map(|d| {
            let tag = &d[..d.find("/>").expect("an empty DataSet element")];
            let t = attr(tag, "timestep").unwrap().parse::<f64>().unwrap();
            (t, attr(tag, "file").unwrap().to_string())
        })
        .collect()
}

/// Step from a frame name `…_NNNNNNN.vtu`.
fn step_of(file: &str) -> u64 {
    let stem = file.strip_suffix(".vtu").unwrap();
    stem[stem.rfind('_').unwrap() + 1..].parse().unwrap()
}

/// A VTU file: points, cells, point data (Float64, by name) and the time value.
#[derive(Debug)]
struct Vtu {
    n: usize,
    comps: BTreeMap<String, usize>,
    data: BTreeMap<String, Vec<f64>>,
    points: Vec<f64>,
    connectivity: Vec<i64>,
    offsets: Vec<i64>,
    types: Vec<u8>,
    time: f64,
}

impl Vtu {
    fn field(&self, name: &str) -> &[f64] {
        self.data
            .get(name)
            .unwrap_or_else(|| panic!("no point data `{name}`"))
    }
}

/// Decodes one binary DataArray: base64 of [u64 LE byte count][data]; checks the count
/// against the bytes present and against `items` × `size`.
fn payload(body: &str, items: usize, size: usize, what: &str) -> Vec<u8> {
    let raw = base64::engine::general_purpose::STANDARD
        .decode(body.trim())
        .unwrap_or_else(|e| panic!("{what}: not base64: {e}"));
    assert!(raw.len() >= 8, "{what}: no header");
    let count = u64::from_le_bytes(raw[..8].try_into().unwrap()) as usize;
    assert_eq!(count, raw.len() - 8, "{what}: header byte count vs payload");
    assert_eq!(count, items * size, "{what}: byte count vs items × size");
    raw[8..].to_vec()
}

fn f64s(b: &[u8]) -> Vec<f64> {
    b.chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

fn read_vtu(path: &Path) -> Vtu {
    let text = std::fs::read_to_string(path).unwrap();
    let head = &text[text.find("<VTKFile").unwrap()..];
    let head = &head[..head.find('>').unwrap()];
    assert_eq!(attr(head, "type"), Some("UnstructuredGrid"));
    assert_eq!(attr(head, "byte_order"), Some("LittleEndian"));
    assert_eq!(attr(head, "header_type"), Some("UInt64"));
    assert!(text.trim_end().ends_with("</VTKFile>"), "truncated");
    let piece = &text[text.find("<Piece").unwrap()..];
    let piece_tag = &piece[..piece.find('>').unwrap()];
    let n: usize = attr(piece_tag, "NumberOfPoints").unwrap().parse().unwrap();
    let cells: usize = attr(piece_tag, "NumberOfCells").unwrap().parse().unwrap();
    assert_eq!(cells, n, "one vertex cell per point");
    let mut v = Vtu {
        n,
        comps: BTreeMap::new(),
        data: BTreeMap::new(),
        points: Vec::new(),
        connectivity: Vec::new(),
        offsets: Vec::new(),
        types: Vec::new(),
        time: f64::NAN,
    };
    let section = |name: &str| -> &str {
        let a = text.find(&format!("<{name}")).unwrap();
        let b = text.find(&format!("</{name}>")).unwrap();
        &text[a..b]
    };
    let arrays = |sec: &str| -> Vec<(String, String, usize, Option<usize>, String)> {
        sec.split("<DataArray")
            .skip(1)
            .map(|d| {
                let tag = &d[..d.find('>').unwrap()];
                let body = &d[d.find('>').unwrap() + 1..d.find("</DataArray>").unwrap()];
                assert_eq!(attr(tag, "format"), Some("binary"), "{tag}");
                (
                    attr(tag, "Name").unwrap().to_string(),
                    attr(tag, "type").unwrap().to_string(),
                    attr(tag, "NumberOfComponents").map_or(1, |c| c.parse().unwrap()),
                    attr(tag, "NumberOfTuples").map(|c| c.parse().unwrap()),
                    body.to_string(),
                )
            })
            .collect()
    };
    for (name, ty, c, tuples, body) in arrays(section("FieldData")) {
        assert_eq!((name.as_str(), ty.as_str()), ("TimeValue", "Float64"));
        let t = f64s(&payload(&body, tuples.unwrap() * c, 8, &name));
        v.time = t[0];
    }
    for (name, ty, c, _, body) in arrays(section("PointData")) {
        assert_eq!(ty, "Float64", "{name}");
        let vals = f64s(&payload(&body, n * c, 8, &name));
        assert!(vals.iter().all(|x| x.is_finite()), "{name}: non-finite");
        v.comps.insert(name.clone(), c);
        assert!(v.data.insert(name.clone(), vals).is_none(), "{name} twice");
    }
    let pts = arrays(section("Points"));
    assert_eq!(pts.len(), 1);
    assert_eq!((pts[0].1.as_str(), pts[0].2), ("Float64", 3));
    v.points = f64s(&payload(&pts[0].4, n * 3, 8, "Points"));
    for (name, ty, _, _, body) in arrays(section("Cells")) {
        match (name.as_str(), ty.as_str()) {
            ("connectivity" | "offsets", "Int64") => {
                let ints = payload(&body, n, 8, &name)
                    .chunks_exact(8)
                    .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
                    .collect();
                if name == "connectivity" {
                    v.connectivity = ints;
                } else {
                    v.offsets = ints;
                }
            }
            ("types", "UInt8") => v.types = payload(&body, n, 1, &name),
            other => panic!("unexpected cell array {other:?}"),
        }
    }
    v
}

/// Column `name` of a series.
fn col(s: &Series, name: &str) -> Vec<f64> {
    let k = s.col(name).unwrap_or_else(|| panic!("no column {name}"));
    s.rows.iter().map(|r| r[k]).collect()
}

/// The checks every frame passes: cells, point data and its units' relations.
fn check_frame(v: &Vtu, n_free: usize, dim: usize, what: &str) {
    assert_eq!(v.n, n_free, "{what}: points = free particles");
    assert_eq!(
        v.connectivity,
        (0..n_free as i64).collect::<Vec<_>>(),
        "{what}"
    );
    assert_eq!(v.offsets, (1..=n_free as i64).collect::<Vec<_>>(), "{what}");
    assert!(v.types.iter().all(|&t| t == 1), "{what}: VTK_VERTEX cells");
    let mass = if dim == 2 { "mass_kg_per_m" } else { "mass_kg" };
    let want: BTreeMap<&str, usize> = [
        ("density_kg_m3", 1),
        ("phi", 1),
        ("h_m", 1),
        ("pressure_Pa", 1),
        ("stress_Pa", 9),
        ("deviatoric_stress_Pa", 9),
        ("von_mises_Pa", 1),
        ("yield_Pa", 1),
        ("plastic_strain", 1),
        ("velocity_m_s", 3),
        (mass, 1),
    ]
    .into_iter()
    .collect();
    let got: BTreeMap<&str, usize> = v.comps.iter().map(|(k, &c)| (k.as_str(), c)).collect();
    assert_eq!(got, want, "{what}: point data names and components");
    let (rho, phi, p) = (
        v.field("density_kg_m3"),
        v.field("phi"),
        v.field("pressure_Pa"),
    );
    let (sig, dev) = (v.field("stress_Pa"), v.field("deviatoric_stress_Pa"));
    for i in 0..v.n {
        assert_eq!(phi[i], rho[i] / RHO_S, "{what}: φ = ρ/ρ_s at {i}");
        let s = &sig[9 * i..9 * i + 9];
        let d = &dev[9 * i..9 * i + 9];
        let scale = s.iter().fold(p[i].abs(), |a, x| a.max(x.abs())).max(1e-30);
        for r in 0..3 {
            for c in 0..3 {
                assert!(
                    (s[3 * r + c] - s[3 * c + r]).abs() <= 1e-12 * scale,
                    "{what}: σ not symmetric at {i}: {s:?}"
                );
                let iso = if r == c { p[i] } else { 0.0 };
                assert_eq!(
                    s[3 * r + c],
                    d[3 * r + c] - iso,
                    "{what}: σ = −pI + S at {i}"
                );
            }
        }
        let mean = (s[0] + s[4] + s[8]) / 3.0;
        assert!(
            (mean + p[i]).abs() <= 1e-12 * scale,
            "{what}: tr σ / 3 = {mean} but −p = {} at {i}",
            -p[i]
        );
        if dim == 2 {
            assert_eq!(v.points[3 * i + 2], 0.0, "{what}: z = 0 in 2D");
        }
    }
    assert!(v.field("h_m").iter().all(|&h| h > 0.0), "{what}: h > 0");
    assert!(v.field(mass).iter().all(|&m| m > 0.0), "{what}: m > 0");
}

/// The frames a run of `steps` steps writes with `every`: 0, every multiple, the last.
fn expected_steps(steps: u64, every: u64) -> Vec<u64> {
    let mut s: Vec<u64> = (0..=steps).step_by(every as usize).collect();
    if s.last() != Some(&steps) {
        s.push(steps);
    }
    s
}

/// All files under `dir` (relative paths) with their bytes.
fn tree(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().display().to_string();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

fn frame_files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    tree(dir)
        .into_iter()
        .filter(|(k, _)| k.ends_with(".vtu") || k.ends_with(".pvd") || k.ends_with(".vtk"))
        .collect()
}

// ---------------------------------------------------------------------------------------
// Tests.
// ---------------------------------------------------------------------------------------

#[test]
fn vtu_frames_and_collection_match_the_run() {
    let every = 4;
    let sc = block(&format!("snapshot_every = {every}"));
    let dir = tmp("block");
    let r = run(&sc, Some(&dir)).unwrap();
    let steps = r.summary["steps"].as_u64().unwrap();
    let n_free = r.summary["particles"].as_u64().unwrap() as usize;
    assert!(
        steps > 2 * every && !steps.is_multiple_of(every),
        "the run must end between two periodic frames: {steps} steps, every {every}"
    );
    let frames = read_pvd(&dir.join("snapshots.pvd"));
    let listed: Vec<u64> = frames.iter().map(|(_, f)| step_of(f)).collect();
    assert_eq!(listed, expected_steps(steps, every), "frames listed");
    // Times: 0 at step 0, the series time of the step otherwise (a row per step).
    let t = col(&r.series, "time_s");
    assert_eq!(t.len() as u64, steps, "one series row per step");
    for w in frames.windows(2) {
        assert!(w[1].0 > w[0].0, "timesteps increase: {frames:?}");
    }
    for (ts, file) in &frames {
        let k = step_of(file);
        let want = if k == 0 { 0.0 } else { t[k as usize - 1] };
        assert_eq!(*ts, want, "{file}: timestep vs the run's time");
        let v = read_vtu(&dir.join(file));
        assert_eq!(v.time, want, "{file}: TimeValue");
        check_frame(&v, n_free, 2, file);
    }
    assert_eq!(
        frames.last().unwrap().0,
        r.summary["simulated_time_s"].as_f64().unwrap()
    );
    // Nothing else in snapshots/.
    let on_disk: Vec<String> = tree(&dir).into_keys().collect();
    let mut want: Vec<String> = frames.iter().map(|(_, f)| f.clone()).collect();
    want.push("snapshots.pvd".into());
    want.sort();
    assert_eq!(on_disk, want, "files written");

    // The initial frame: the lattice at rest at φ = 0.35.
    let first = read_vtu(&dir.join(&frames[0].1));
    assert!(
        first
            .field("density_kg_m3")
            .iter()
            .all(|&x| x == 0.35 * RHO_S)
    );
    assert!(first.field("velocity_m_s").iter().all(|&x| x == 0.0));
    assert!(first.field("plastic_strain").iter().all(|&x| x == 0.0));
    // The final frame is the final state, value for value.
    let last = read_vtu(&dir.join(&frames.last().unwrap().1));
    let fs = r.final_state.as_ref().unwrap();
    let rho = last.field("density_kg_m3");
    let vel = last.field("velocity_m_s");
    let (phi, p, vm) = (
        col(fs, "phi"),
        col(fs, "pressure_Pa"),
        col(fs, "von_mises_Pa"),
    );
    assert_eq!(fs.rows.len(), n_free);
    for i in 0..n_free {
        assert_eq!(rho[i] / RHO_S, phi[i], "final ρ at {i}");
        assert_eq!(last.field("pressure_Pa")[i], p[i], "final p at {i}");
        assert_eq!(last.field("von_mises_Pa")[i], vm[i], "final σ_vM at {i}");
        for (k, name) in ["x_m", "y_m", "z_m"].iter().enumerate() {
            assert_eq!(last.points[3 * i + k], fs.rows[i][fs.col(name).unwrap()]);
        }
        for (k, name) in ["vx_m_s", "vy_m_s", "vz_m_s"].iter().enumerate() {
            assert_eq!(vel[3 * i + k], fs.rows[i][fs.col(name).unwrap()]);
        }
    }
    // The material moved between the first and the last frame.
    assert!(rho.iter().any(|&x| x != 0.35 * RHO_S));
    let _ = std::fs::remove_dir_all(&dir);
}

fn checkpointer(dir: &Path, sc: &Scene, stop: Option<u64>, load: bool) -> Checkpointer {
    let policy = Policy {
        every_seconds: 0.0,
        every_steps: None,
        stop_after_steps: stop,
    };
    fn never() -> bool {
        false
    }
    let mut ck = Checkpointer::new(
        dir.join(FILE_NAME),
        policy,
        scene_identity(sc).unwrap(),
        never,
    );
    if load {
        ck.load(false).unwrap();
    }
    ck
}

fn stop_at(dir: &Path, sc: &Scene, stop: u64, load: bool) {
    match run_with(sc, Some(dir), &mut checkpointer(dir, sc, Some(stop), load)) {
        Err(SphError::Interrupted { step, .. }) => assert_eq!(step, stop),
        other => panic!("expected an interruption at {stop}, got {other:?}"),
    }
}

/// Runs `sc` whole into one directory and, into another, stopped at `k1`, resumed and
/// stopped at `k2`, then resumed from the checkpoint of `k1` (a kill after the frames up to
/// `k2` were written but before the checkpoint of `k2`): every snapshot file and collection
/// is the same, byte for byte.
fn resume_lists_each_frame_once(sc: &Scene, name: &str, k1: u64, k2: u64) -> RunResult {
    let whole_dir = tmp(&format!("{name}-whole"));
    let whole = run(sc, Some(&whole_dir)).unwrap();
    let dir = tmp(&format!("{name}-resumed"));
    stop_at(&dir, sc, k1, false);
    let saved = std::fs::read(dir.join(FILE_NAME)).unwrap();
    stop_at(&dir, sc, k2, true);
    std::fs::write(dir.join(FILE_NAME), saved).unwrap();
    let resumed = run_with(sc, Some(&dir), &mut checkpointer(&dir, sc, None, true)).unwrap();
    assert_eq!(
        whole.series.rows.len(),
        resumed.series.rows.len(),
        "{name}: the resumed run is the same run"
    );
    let (a, b) = (frame_files(&whole_dir), frame_files(&dir));
    assert_eq!(
        a.keys().collect::<Vec<_>>(),
        b.keys().collect::<Vec<_>>(),
        "{name}: files"
    );
    for (k, bytes) in &a {
        assert!(b[k] == *bytes, "{name}: {k} differs after the resume");
    }
    let _ = std::fs::remove_dir_all(&whole_dir);
    let _ = std::fs::remove_dir_all(&dir);
    whole
}

#[test]
fn a_resumed_run_lists_every_frame_once() {
    let sc = block("snapshot_every = 3");
    let whole = resume_lists_each_frame_once(&sc, "block", 7, 16);
    assert!(whole.summary["steps"].as_u64().unwrap() > 16);
}

#[test]
fn wall_impact_writes_one_collection_per_case_and_resumes() {
    let every = 25;
    let sc = impact(&format!("snapshot_every = {every}"));
    let dir = tmp("impact");
    let r = run(&sc, Some(&dir)).unwrap();
    let case_steps = [
        r.summary["steps_phi_0.35_v_1"].as_u64().unwrap(),
        r.summary["steps_phi_0.2_v_1"].as_u64().unwrap(),
    ];
    for (ci, &steps) in case_steps.iter().enumerate() {
        let key = ["particles_phi_0.35_v_1", "particles_phi_0.2_v_1"][ci];
        let n_free = r.summary[key].as_u64().unwrap() as usize;
        let frames = read_pvd(&dir.join(format!("snapshots_case{ci}.pvd")));
        let listed: Vec<u64> = frames.iter().map(|(_, f)| step_of(f)).collect();
        assert_eq!(listed, expected_steps(steps, every), "case {ci}");
        assert!(
            frames
                .iter()
                .all(|(_, f)| f.starts_with(&format!("snapshots/snap_case{ci}_")))
        );
        assert_eq!(frames[0].0, 0.0);
        for w in frames.windows(2) {
            assert!(w[1].0 > w[0].0, "case {ci}: timesteps increase");
        }
        let last = read_vtu(&dir.join(&frames.last().unwrap().1));
        check_frame(&last, n_free, 2, &format!("case {ci}"));
        assert_eq!(last.time, frames.last().unwrap().0);
    }
    assert!(!dir.join("snapshots.pvd").exists());
    let _ = std::fs::remove_dir_all(&dir);
    // Stopped and resumed in the second case (the first one's collection is complete).
    let first = case_steps[0];
    resume_lists_each_frame_once(&sc, "impact", first + 10, first + 60);
}

#[test]
fn legacy_vtk_every_writes_vtk_files_with_the_first_and_last_frame() {
    let sc = block("vtk_every = 4");
    let dir = tmp("legacy");
    let r = run(&sc, Some(&dir)).unwrap();
    let steps = r.summary["steps"].as_u64().unwrap();
    let n = r.summary["particles"].as_u64().unwrap();
    let files: Vec<String> = tree(&dir).into_keys().collect();
    let want: Vec<String> = expected_steps(steps, 4)
        .iter()
        .map(|k| format!("snap_{k:07}.vtk"))
        .collect();
    assert_eq!(files, want, "legacy files only (no collection)");
    for f in &files {
        let text = std::fs::read_to_string(dir.join(f)).unwrap();
        assert!(text.starts_with("# vtk DataFile Version 3.0\n"), "{f}");
        assert!(text.contains(&format!("\nPOINTS {n} double\n")), "{f}");
        assert!(text.contains("\nSCALARS rho_kg_m3 double 1\n"), "{f}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn snapshots_off_write_nothing() {
    let dir = tmp("off");
    run(&block("snapshot_every = 0"), Some(&dir)).unwrap();
    run(&block("vtk_every = 0"), Some(&dir)).unwrap();
    assert!(tree(&dir).is_empty());
    let _ = std::fs::remove_dir_all(&dir);
}
