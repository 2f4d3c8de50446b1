//! Grain trajectories (`[output] trajectory_every`, `docs/outputs.md`): the frames a tensile
//! run writes, read back with an extended-XYZ reader of the test's own; the bonds and the
//! broken-contact column checked against each other; wall travel, units and the final
//! state checked against the run's summary and sample; an interrupted and resumed run
//! writes the same bytes as an uninterrupted one.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use dustcal::run::{Resume, run_scene_with};
use dustcal::scene::Scene;

/// A BAM cake of ≈ 160 grains pulled at 10 cm/s, with the glue of [P] §4.1.
fn scene(output: &str) -> Scene {
    let text = format!(
        r#"
[scene]
name = "pull-trajectory"
seed = 2
[sample]
method = "bam"
migration = "center"
particles = 1500
m1 = 0.5
m2 = 0.0
slice_um = [8.0, 8.0, 8.0]
[effects.glue]
kappa_max = 2.0
distance_radii = 8.0
[experiment]
kind = "tensile"
pull_speed_cm_s = 10.0
pull_distance_um = 1.5
push = {{ distance_radii = 0.5, speed_cm_s = 10.0 }}
[output]
write_sample = true
{output}
"#
    );
    Scene::parse(&text, Path::new("pull-trajectory")).expect("valid scene")
}

/// One frame of an extended-XYZ file: header keys and the rows split on whitespace.
struct Frame {
    info: BTreeMap<String, String>,
    /// Property name → (first column, columns).
    columns: BTreeMap<String, (usize, usize)>,
    rows: Vec<Vec<String>>,
}

impl Frame {
    fn num(&self, key: &str) -> f64 {
        self.info[key]
            .parse()
            .unwrap_or_else(|_| panic!("{key} is a number"))
    }
    fn col(&self, name: &str, row: usize, k: usize) -> f64 {
        let (c, n) = self.columns[name];
        assert!(k < n);
        self.rows[row][c + k].parse().expect("a number")
    }
    fn vec3(&self, key: &str) -> [f64; 3] {
        let v: Vec<f64> = self.info[key]
            .split_whitespace()
            .map(|x| x.parse().unwrap())
            .collect();
        [v[0], v[1], v[2]]
    }
}

/// The header line's `key=value` and `key="a b c"` pairs.
fn header(line: &str) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    let mut rest = line.trim();
    while let Some(eq) = rest.find('=') {
        let key = rest[..eq].trim().to_string();
        let after = &rest[eq + 1..];
        let (value, next) = if let Some(q) = after.strip_prefix('"') {
            let end = q.find('"').expect("closing quote");
            (q[..end].to_string(), &q[end + 1..])
        } else {
            let end = after.find(' ').unwrap_or(after.len());
            (after[..end].to_string(), &after[end..])
        };
        out.insert(key, value);
        rest = next.trim_start();
    }
    out
}

fn read_frames(path: &Path) -> Vec<Frame> {
    let text = std::fs::read_to_string(path).expect("the file is there");
    let mut lines = text.lines();
    let mut frames = Vec::new();
    while let Some(count) = lines.next() {
        let n: usize = count.trim().parse().expect("an atom count line");
        let info = header(lines.next().expect("a header line"));
        let mut columns = BTreeMap::new();
        let props: Vec<&str> = info["Properties"].split(':').collect();
        let mut at = 0;
        for p in props.chunks(3) {
            let width: usize = p[2].parse().unwrap();
            columns.insert(p[0].to_string(), (at, width));
            at += width;
        }
        let rows: Vec<Vec<String>> = (0..n)
            .map(|_| {
                let r: Vec<String> = lines
                    .next()
                    .expect("a row")
                    .split_whitespace()
                    .map(String::from)
                    .collect();
                assert_eq!(r.len(), at, "row width matches Properties");
                r
            })
            .collect();
        frames.push(Frame {
            info,
            columns,
            rows,
        });
    }
    frames
}

fn bond_set(f: &Frame) -> BTreeSet<(u32, u32)> {
    (0..f.rows.len())
        .map(|r| (f.col("grain_i", r, 0) as u32, f.col("grain_j", r, 0) as u32))
        .collect()
}

/// Frames every 20 000 steps, bonds at every frame: first and last frame present, one row
/// per grain, the final frame equal to the written sample and the summary; each frame's
/// `broken` column equals the bonds of the previous frame missing from it; bond midpoints
/// lie halfway between their grains; the grains glued to the pulled plate move with it
/// (10 cm/s = 0.1 m/s: velocities are in m/s).
#[test]
fn a_pull_writes_every_frame_with_bonds_broken_contacts_and_walls() {
    let dir = common::tmp("traj", "steps");
    let sc = scene("trajectory_every = 20000\nbond_frames_every = 1");
    let summary =
        run_scene_with(&sc, &dir, &common::opts(Resume::Refuse, None)).expect("the run finishes");
    let frames = read_frames(&dir.join("trajectory.xyz"));
    let bonds = read_frames(&dir.join("bonds.xyz"));
    let steps = summary.get_f64("steps").unwrap() as u64;
    let grains = summary.get_f64("particles").unwrap() as usize;
    let expected = 1 + steps / 20000 + u64::from(!steps.is_multiple_of(20000));
    assert_eq!(frames.len() as u64, expected, "{steps} steps");
    assert_eq!(bonds.len(), frames.len(), "bonds at every frame");
    assert_eq!(summary.get_f64("trajectory_frames"), Some(expected as f64));
    for (k, f) in frames.iter().enumerate() {
        assert_eq!(f.rows.len(), grains);
        assert_eq!(f.num("frame") as usize, k);
        let want = if k + 1 == frames.len() {
            steps
        } else {
            20000 * k as u64
        };
        assert_eq!(f.num("step") as u64, want);
        assert_eq!(f.num("Time"), bonds[k].num("Time"));
        // n_c counts each contact at both grains.
        let nc: f64 = (0..grains).map(|r| f.col("n_c", r, 0)).sum();
        assert_eq!(nc, 2.0 * f.num("contacts"));
        assert_eq!(bonds[k].rows.len() as f64, f.num("contacts"));
    }
    let last = frames.last().unwrap();
    assert_eq!(last.num("contacts"), summary.get_f64("contacts").unwrap());
    assert!(
        (last.num("time_s") - summary.get_f64("dt_s").unwrap() * steps as f64).abs()
            < 1e-9 * last.num("time_s")
    );
    // The broken column against the bond lists, frame by frame.
    let mut broken_total = 0.0;
    for k in 1..frames.len() {
        let (before, now) = (bond_set(&bonds[k - 1]), bond_set(&bonds[k]));
        let mut per = vec![0.0; grains];
        for &(i, j) in before.difference(&now) {
            per[i as usize] += 1.0;
            per[j as usize] += 1.0;
        }
        for (g, &want) in per.iter().enumerate() {
            assert_eq!(frames[k].col("broken", g, 0), want, "frame {k}, grain {g}");
        }
        assert_eq!(
            frames[k].num("broken_since_last_frame"),
            before.difference(&now).count() as f64
        );
        broken_total += frames[k].num("broken_since_last_frame");
    }
    assert!(broken_total > 0.0, "the pull breaks contacts");
    // Bond midpoints and stretches from the grain positions of the same frame.
    let r_um = last.col("radius", 0, 0);
    for (f, b) in frames.iter().zip(&bonds) {
        for row in 0..b.rows.len() {
            let (i, j) = (
                b.col("grain_i", row, 0) as usize,
                b.col("grain_j", row, 0) as usize,
            );
            let mut d2 = 0.0;
            for a in 0..3 {
                let (xi, xj) = (f.col("pos", i, a), f.col("pos", j, a));
                assert!((b.col("pos", row, a) - 0.5 * (xi + xj)).abs() < 1e-8);
                d2 += (xj - xi) * (xj - xi);
            }
            let stretch_nm = (d2.sqrt() - 2.0 * r_um) * 1e3;
            assert!((b.col("stretch_nm", row, 0) - stretch_nm).abs() < 1e-5);
        }
    }
    // The last frame is the written sample (same grains, same order, positions in µm).
    let sample = std::fs::read_to_string(dir.join("sample.xyz")).unwrap();
    let sample_rows: Vec<&str> = sample.lines().skip(2).collect();
    assert_eq!(sample_rows.len(), grains);
    for (g, row) in sample_rows.iter().enumerate() {
        let p: Vec<f64> = row
            .split_whitespace()
            .skip(1)
            .take(3)
            .map(|x| x.parse().unwrap())
            .collect();
        for (a, x) in p.iter().enumerate() {
            assert!((x - last.col("pos", g, a)).abs() < 1e-8);
        }
    }
    // Walls: the top plate of the last frame is where the summary's pull left it.
    let (top0, top1) = (frames[0].vec3("wall_top_um"), last.vec3("wall_top_um"));
    assert!(top1[1] > top0[1], "the top plate moved up");
    // Mid-pull, the grains nearest the top plate move up with it at ≈ 0.1 m/s.
    let mid = &frames[frames.len() - 2];
    let top = mid.vec3("wall_top_um")[1];
    let near: Vec<f64> = (0..grains)
        .filter(|&g| top - mid.col("pos", g, 1) < 1.5 * r_um)
        .map(|g| mid.col("velo", g, 1))
        .collect();
    assert!(!near.is_empty());
    let mean = near.iter().sum::<f64>() / near.len() as f64;
    assert!(
        (0.07..0.13).contains(&mean),
        "glued grains at the pulled plate: mean v_y {mean} m/s over {} grains",
        near.len()
    );
}

/// Frames every 0.25 µm of wall travel: frame k is written at the first step the travel
/// reaches 0.25 k µm.
#[test]
fn frames_by_wall_travel_are_written_as_the_travel_is_reached() {
    let dir = common::tmp("traj", "travel");
    let sc = scene("trajectory_every = \"0.25 um\"");
    run_scene_with(&sc, &dir, &common::opts(Resume::Refuse, None)).expect("the run finishes");
    let frames = read_frames(&dir.join("trajectory.xyz"));
    assert!(!dir.join("bonds.xyz").exists(), "no bonds asked for");
    assert!(frames.len() >= 5, "{} frames", frames.len());
    for (k, f) in frames.iter().enumerate().take(frames.len() - 1) {
        let travel = f.num("wall_travel_um");
        let want = 0.25 * k as f64;
        // One step moves a wall by at most 10 cm/s × Δt ≈ 2e-5 µm.
        assert!(
            travel >= want && travel < want + 1e-4,
            "frame {k}: travel {travel} µm"
        );
    }
}

/// An interrupted and resumed run writes the same trajectory and bonds, byte for byte,
/// as an uninterrupted run, also when frames past the checkpoint were written before the
/// interruption (they are cut off and written again).
#[test]
fn a_resumed_run_writes_the_same_trajectory_bytes() {
    let sc = scene("trajectory_every = 15000\nbond_frames_every = 2");
    let whole = common::tmp("traj", "whole");
    run_scene_with(&sc, &whole, &common::opts(Resume::Refuse, None)).expect("the run finishes");
    let parts = common::tmp("traj", "parts");
    common::run_and_stop(&sc, &parts, Resume::Refuse, 40_000, "first part");
    // A frame written after the checkpoint, torn by the interruption.
    use std::io::Write as _;
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(parts.join("trajectory.xyz"))
        .unwrap();
    f.write_all(b"159\nLattice=\"1 0 0 0 1").unwrap();
    drop(f);
    run_scene_with(&sc, &parts, &common::opts(Resume::Require, None)).expect("resumes");
    for name in ["trajectory.xyz", "bonds.xyz"] {
        let (a, b) = (
            std::fs::read(whole.join(name)).unwrap(),
            std::fs::read(parts.join(name)).unwrap(),
        );
        assert!(a == b, "{name}: {} vs {} bytes", a.len(), b.len());
    }
}

/// Bad `[output]` trajectory settings are refused with the field and the fix.
#[test]
fn bad_trajectory_settings_name_the_field() {
    let parse = |output: &str| {
        let text = format!(
            "[scene]\nname = \"t\"\n[sample]\nmethod = \"lattice\"\nsize_um = [4.0, 4.0, 4.0]\n[experiment]\nkind = \"free\"\nsteps = 10\n[output]\n{output}\n"
        );
        Scene::parse(&text, Path::new("t.toml"))
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    };
    for bad in [
        "trajectory_every = 0",
        "trajectory_every = \"0.2 mm\"",
        "trajectory_every = \"-1 um\"",
    ] {
        let e = parse(bad);
        assert!(e.contains("output.trajectory_every"), "{bad}: {e}");
    }
    let e = parse("bond_frames_every = 2");
    assert!(e.contains("output.bond_frames_every") && e.contains("trajectory_every"));
    assert_eq!(
        parse("trajectory_every = \"0.2 um\"\nbond_frames_every = 1"),
        ""
    );
    assert_eq!(parse("trajectory_every = 100"), "");
}
