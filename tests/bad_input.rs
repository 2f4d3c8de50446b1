//! Bad input tried as a new user would: every case runs the built
//! `dustcal` binary and must exit non-zero with one clear message on stderr that names
//! the key or file (checked by the listed fragments), no panic, and nothing written
//! into the output directory.
//!
//! The cases are in tables below: grain scenes (`dustcal run` / `generate`), sample
//! files, SPH scenes (`dustcal sph`), sweep files (`dustcal sweep`) and strength tables
//! (`dustcal fit`). Every case is run; none is ignored.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use dustcal::io::sample_file;
use dustcal::material::Material;
use dustcal::sample::{Provenance, Sample};
use nalgebra::Vector3;

/// A valid grain scene: a small lattice, built and written (`generate`).
const SCENE: &str = r#"[scene]
name = "bad-input"
seed = 1

[sample]
method = "lattice"
size_um = [3.0, 3.0, 3.0]

[experiment]
kind = "generate"
"#;

/// A valid scene that loads `sample.dcs` from its directory.
const LOAD_SCENE: &str = r#"[scene]
name = "bad-input-load"

[sample]
method = "load"
path = "sample.dcs"

[experiment]
kind = "generate"
"#;

const SPH_SCENE: &str = include_str!("../sph/scenes/die-compaction.toml");

/// A valid sweep: one lattice point, two seeds, one variant and a `quick` profile (small
/// enough to finish in seconds should a broken copy of it be accepted and run).
fn sweep_text() -> String {
    common::lattice_tensile_sweep("bad-sweep", &[1, 2], 1, [4.0, 5.0, 4.0], 0.003, &[0.6])
        + "\n[[variants]]\nname = \"kappa2\"\nset = { \"effects.glue.kappa_max\" = 2.0 }\n\n\
           [profiles.quick]\nseeds = [1]\n"
}

const TABLE: &str = "phi,strength_Pa,strength_std_Pa,runs\n\
0.2,500,50,4\n0.3,1200,100,4\n0.4,2500,200,4\n0.45,3100,300,4\n";

/// One bad-input case.
struct Case {
    name: &'static str,
    /// Files written into the case directory before the run.
    files: Vec<(&'static str, Vec<u8>)>,
    /// Arguments; `OUT` stands for the output directory.
    args: Vec<&'static str>,
    /// Fragments the error message must contain (the key or file, and the problem).
    expect: Vec<&'static str>,
}

fn case(
    name: &'static str,
    file: &'static str,
    text: impl Into<Vec<u8>>,
    args: &[&'static str],
    expect: &[&'static str],
) -> Case {
    Case {
        name,
        files: vec![(file, text.into())],
        args: args.to_vec(),
        expect: expect.to_vec(),
    }
}

/// `SCENE` with `from` replaced by `to` (which must occur).
fn scene_with(from: &str, to: &str) -> String {
    edit(SCENE, from, to)
}

fn edit(base: &str, from: &str, to: &str) -> String {
    assert!(base.contains(from), "`{from}` not in the base text");
    base.replacen(from, to, 1)
}

fn run_scene(name: &'static str, text: impl Into<Vec<u8>>, expect: &[&'static str]) -> Case {
    case(
        name,
        "scene.toml",
        text,
        &["run", "scene.toml", "--out", "OUT"],
        expect,
    )
}

fn sph_scene(name: &'static str, text: impl Into<Vec<u8>>, expect: &[&'static str]) -> Case {
    case(
        name,
        "scene.toml",
        text,
        &["sph", "scene.toml", "--out", "OUT"],
        expect,
    )
}

fn sweep_file(name: &'static str, text: impl Into<Vec<u8>>, expect: &[&'static str]) -> Case {
    case(
        name,
        "sweep.toml",
        text,
        &["sweep", "sweep.toml", "--out", "OUT"],
        expect,
    )
}

fn fit_table(name: &'static str, text: impl Into<Vec<u8>>, expect: &[&'static str]) -> Case {
    case(
        name,
        "table.csv",
        text,
        &[
            "fit",
            "table.csv",
            "--bootstrap",
            "0",
            "--json",
            "OUT/fit.json",
        ],
        expect,
    )
}

/// A load-scene case with the given sample bytes.
fn load_case(name: &'static str, sample: Vec<u8>, expect: &[&'static str]) -> Case {
    Case {
        name,
        files: vec![("scene.toml", LOAD_SCENE.into()), ("sample.dcs", sample)],
        args: vec!["run", "scene.toml", "--out", "OUT"],
        expect: expect.to_vec(),
    }
}

fn good_sample() -> Sample {
    let m = Material::silicate();
    let d = m.equilibrium_distance();
    let pos = (0..8)
        .map(|k| Vector3::new((k % 2) as f64, ((k / 2) % 2) as f64, (k / 4) as f64) * d)
        .collect();
    let mut s = Sample::at_rest(m.params.clone(), pos, Provenance::default());
    s.detect_contacts(m.radius);
    s
}

fn grain_cases() -> Vec<Case> {
    vec![
        run_scene(
            "malformed toml",
            SCENE.replace("[sample]", "[sample"),
            &["scene.toml", "TOML parse error"],
        ),
        run_scene(
            "unknown top-level table",
            scene_with("[sample]", "[integrater]\ndt_fraction = 0.02\n\n[sample]"),
            &["integrater", "expected one of", "integrator"],
        ),
        run_scene(
            "unknown effects key",
            scene_with("[sample]", "[effects]\nrollin = \"off\"\n\n[sample]"),
            &["rollin", "expected one of", "rolling"],
        ),
        run_scene(
            "unknown sample key",
            scene_with("size_um", "size"),
            &["size", "expected one of", "size_um"],
        ),
        run_scene(
            "unknown experiment kind",
            scene_with("\"generate\"", "\"genrate\""),
            &["genrate", "generate"],
        ),
        run_scene(
            "unknown sample method",
            scene_with("\"lattice\"", "\"latice\""),
            &["latice", "lattice"],
        ),
        run_scene(
            "wrong type for a number",
            scene_with(
                "[sample]",
                "[integrator]\ndt_fraction = \"fast\"\n\n[sample]",
            ),
            &["dt_fraction", "expected f64"],
        ),
        run_scene(
            "duplicate key",
            scene_with("seed = 1", "seed = 1\nseed = 2"),
            &["seed", "duplicate"],
        ),
        run_scene(
            "negative size",
            scene_with("[3.0, 3.0, 3.0]", "[-3.0, 3.0, 3.0]"),
            &["sample.size_um"],
        ),
        run_scene(
            "zero size",
            scene_with("[3.0, 3.0, 3.0]", "[3.0, 0.0, 3.0]"),
            &["sample.size_um"],
        ),
        run_scene(
            "size in cm instead of µm",
            scene_with("[3.0, 3.0, 3.0]", "[3e-4, 3e-4, 3e-4]"),
            &["sample.size_um", "larger"],
        ),
        run_scene(
            "NaN size",
            scene_with("[3.0, 3.0, 3.0]", "[nan, 3.0, 3.0]"),
            &["sample.size_um"],
        ),
        run_scene(
            "zero BAM particles",
            scene_with(
                "method = \"lattice\"\nsize_um = [3.0, 3.0, 3.0]",
                "method = \"bam\"\nmigration = \"center\"\nparticles = 0",
            ),
            &["sample.particles"],
        ),
        run_scene(
            "BAM probability above 1",
            scene_with(
                "method = \"lattice\"\nsize_um = [3.0, 3.0, 3.0]",
                "method = \"bam\"\nmigration = \"center\"\nparticles = 50\nm1 = 1.5",
            ),
            &["sample.m1", "[0, 1]"],
        ),
        run_scene(
            "lattice φ beyond close packing",
            scene_with(
                "size_um = [3.0, 3.0, 3.0]",
                "size_um = [3.0, 3.0, 3.0]\ntarget_phi = 0.8",
            ),
            &["sample.target_phi", "cannot be reached"],
        ),
        run_scene(
            "RBD φ beyond what deposition reaches",
            scene_with(
                "method = \"lattice\"\nsize_um = [3.0, 3.0, 3.0]",
                "method = \"rbd\"\nfootprint_x_um = 5.0\nfootprint_z_um = 5.0\nparticles = 20\ntarget_phi = 0.3",
            ),
            &["sample.target_phi", "RBD"],
        ),
        run_scene(
            "lattice occupancy above 1",
            scene_with(
                "size_um = [3.0, 3.0, 3.0]",
                "size_um = [3.0, 3.0, 3.0]\noccupancy = 1.2",
            ),
            &["sample.occupancy"],
        ),
        run_scene(
            "Δt above the stability limit",
            scene_with("[sample]", "[integrator]\ndt_fraction = 0.1\n\n[sample]"),
            &["integrator.dt_fraction", "0.05"],
        ),
        run_scene(
            "zero Δt",
            scene_with("[sample]", "[integrator]\ndt_fraction = 0.0\n\n[sample]"),
            &["integrator.dt_fraction"],
        ),
        run_scene(
            "negative skin",
            scene_with("[sample]", "[integrator]\nskin_radii = -0.1\n\n[sample]"),
            &["integrator.skin_radii"],
        ),
        run_scene(
            "Poisson ratio out of range",
            scene_with("[sample]", "[material]\npoisson_ratio = 0.7\n\n[sample]"),
            &["material.poisson_ratio"],
        ),
        run_scene(
            "negative radius",
            scene_with("[sample]", "[material]\nradius_um = -0.6\n\n[sample]"),
            &["material.radius_um"],
        ),
        run_scene(
            "glue κ below 1",
            scene_with("[sample]", "[effects.glue]\nkappa_max = 0.5\n\n[sample]"),
            &["effects.glue.kappa_max"],
        ),
        run_scene(
            "free run with zero steps",
            scene_with("kind = \"generate\"", "kind = \"free\"\nsteps = 0"),
            &["experiment.steps"],
        ),
        run_scene(
            "NaN initial speed",
            scene_with(
                "kind = \"generate\"",
                "kind = \"free\"\nsteps = 10\ninitial_speed_cm_s = nan",
            ),
            &["experiment.initial_speed_cm_s"],
        ),
        run_scene(
            "negative pull-off speed",
            scene_with(
                "kind = \"generate\"",
                "kind = \"pair-pulloff\"\nspeed_cm_s = -1.0",
            ),
            &["experiment.speed_cm_s"],
        ),
        run_scene(
            "zero series interval",
            format!("{SCENE}\n[output]\nseries_every = 0\n"),
            &["output.series_every"],
        ),
        run_scene(
            "missing experiment",
            SCENE.replace("[experiment]\nkind = \"generate\"\n", ""),
            &["missing field `experiment`"],
        ),
        run_scene(
            "rbd deposit of more grains than the limit",
            scene_with(
                "method = \"lattice\"\nsize_um = [3.0, 3.0, 3.0]",
                "method = \"rbd\"\nfootprint_x_um = 10.0\nfootprint_z_um = 1e290\nheight_um = 5.0",
            ),
            &["sample.height_um", "grains", "smaller footprint"],
        ),
        run_scene(
            "rbd footprint not a number",
            scene_with(
                "method = \"lattice\"\nsize_um = [3.0, 3.0, 3.0]",
                "method = \"rbd\"\nfootprint_x_um = nan\nfootprint_z_um = 10.0\nheight_um = 5.0",
            ),
            &["sample.footprint_x_um"],
        ),
        run_scene("empty scene file", "", &["scene.toml", "missing field"]),
        run_scene(
            "binary garbage",
            vec![0xff, 0xfe, 0x00, 0x12, 0x80],
            &["scene.toml"],
        ),
        case(
            "scene file does not exist",
            "other.toml",
            SCENE,
            &["run", "nope.toml", "--out", "OUT"],
            &["nope.toml", "cannot read"],
        ),
        case(
            "generate: unreachable φ",
            "scene.toml",
            scene_with(
                "size_um = [3.0, 3.0, 3.0]",
                "size_um = [3.0, 3.0, 3.0]\ntarget_phi = 0.9",
            ),
            &["generate", "scene.toml", "--out", "OUT"],
            &["sample.target_phi"],
        ),
    ]
}

fn sample_cases() -> Vec<Case> {
    let good = sample_file::encode(&good_sample());
    let truncated = good[..good.len() - 9].to_vec();
    let mut v2 = good.clone();
    let at = good.iter().position(|&b| b == b'\n').unwrap() + 1 + "format_version=".len();
    v2[at] = b'2';
    let mut v0 = good.clone();
    v0[at] = b'0';
    let mut overlapping = good_sample();
    let m = Material::silicate();
    overlapping.positions[1] = overlapping.positions[0] + Vector3::new(0.5 * m.radius, 0.0, 0.0);
    let overlapping = sample_file::encode(&overlapping);
    let no_grains = sample_file::encode(&Sample::at_rest(
        m.params.clone(),
        Vec::new(),
        Provenance::default(),
    ));
    let mut flipped = good.clone();
    let n = flipped.len();
    flipped[n - 20] ^= 0x04;
    vec![
        load_case(
            "truncated sample file",
            truncated,
            &["sample.dcs", "truncated"],
        ),
        load_case(
            "sample file of a newer format",
            v2,
            &["sample.dcs", "format_version 2", "update"],
        ),
        load_case(
            "sample file of an older format",
            v0,
            &["sample.dcs", "format_version 0"],
        ),
        load_case(
            "overlapping grains",
            overlapping,
            &["sample.dcs", "overlap"],
        ),
        load_case(
            "corrupted sample file",
            flipped,
            &["sample.dcs", "checksum"],
        ),
        load_case(
            "original-code file given to load",
            b"DATA_FILE_VERSION_1_10\0\0\0\0\0\0\0\0".to_vec(),
            &["sample.dcs", "import"],
        ),
        load_case(
            "sample of zero grains",
            no_grains,
            &["sample.dcs", "no grains"],
        ),
        load_case(
            "empty sample file",
            Vec::new(),
            &["sample.dcs", "not a dustcal sample"],
        ),
        load_case("text file as sample", b"hello\n".to_vec(), &["sample.dcs"]),
        case(
            "sample file does not exist",
            "scene.toml",
            LOAD_SCENE,
            &["run", "scene.toml", "--out", "OUT"],
            &["sample.dcs", "cannot read"],
        ),
        Case {
            name: "dustcal sample given to import",
            files: vec![
                (
                    "scene.toml",
                    LOAD_SCENE.replace("\"load\"", "\"import\"").into(),
                ),
                ("sample.dcs", good),
            ],
            args: vec!["run", "scene.toml", "--out", "OUT"],
            expect: vec!["sample.dcs"],
        },
    ]
}

fn sph_cases() -> Vec<Case> {
    let s = |from: &str, to: &str| edit(SPH_SCENE, from, to);
    vec![
        sph_scene(
            "sph: malformed toml",
            s("[numerics]", "[numerics"),
            &["scene.toml"],
        ),
        sph_scene(
            "sph: unknown numerics key",
            s("dx_m = ", "dxm = "),
            &["dxm", "expected one of", "dx_m"],
        ),
        sph_scene(
            "sph: unknown top-level key",
            s("shear_model", "shearmodel"),
            &["shearmodel", "expected one of", "shear_model"],
        ),
        sph_scene(
            "sph: wrong type",
            s("cfl = 0.3", "cfl = \"high\""),
            &["cfl"],
        ),
        sph_scene(
            "sph: unknown scene kind",
            s("kind = \"die-compaction\"", "kind = \"die\""),
            &["die", "die-compaction"],
        ),
        sph_scene(
            "sph: unknown shear model",
            s("shear_model = \"A\"", "shear_model = \"E\""),
            &["shear_model"],
        ),
        sph_scene(
            "sph: format version from the future",
            s("format_version = 1", "format_version = 2"),
            &["format_version"],
        ),
        sph_scene(
            "sph: negative dx",
            s("dx_m = 1.0e-4", "dx_m = -1.0e-4"),
            &["numerics.dx_m"],
        ),
        sph_scene(
            "sph: zero cfl",
            s("cfl = 0.3", "cfl = 0.0"),
            &["numerics.cfl"],
        ),
        sph_scene(
            "sph: φ0 above φ₂",
            s("phi0 = 0.15", "phi0 = 0.7"),
            &["die.phi0"],
        ),
        sph_scene(
            "sph: target below the start",
            s("phi_target = 0.4", "phi_target = 0.1"),
            &["die.phi_target"],
        ),
        sph_scene(
            "sph: negative solid density",
            s("rho_s_kg_m3 = 2000.0", "rho_s_kg_m3 = -2000.0"),
            &["material.rho_s_kg_m3"],
        ),
        sph_scene(
            "sph: NaN K0",
            s("k0_Pa = 4500.0", "k0_Pa = nan"),
            &["k0_Pa"],
        ),
        case(
            "sph: unknown --model",
            "scene.toml",
            SPH_SCENE,
            &["sph", "scene.toml", "--out", "OUT", "--model", "Z"],
            &["--model", "A, B, C or D"],
        ),
        case(
            "sph: negative --dx",
            "scene.toml",
            SPH_SCENE,
            &["sph", "scene.toml", "--out", "OUT", "--dx=-1"],
            &["dx"],
        ),
        case(
            "sph: scene file does not exist",
            "scene.toml",
            SPH_SCENE,
            &["sph", "nope.toml", "--out", "OUT"],
            &["nope.toml"],
        ),
    ]
}

fn sweep_cases() -> Vec<Case> {
    let sweep = sweep_text();
    let s = |from: &str, to: &str| edit(&sweep, from, to);
    let kappa = "\"effects.glue.kappa_max\" = 2.0";
    // The one [[methods]] table with its point.
    let method = "[[methods]]\nname = \"lattice\"\nphi_path = \"sample.target_phi\"\n\
                  [[methods.points]]\nphi = 0.6\n";
    vec![
        sweep_file(
            "sweep: malformed toml",
            s("[sweep]", "[sweep"),
            &["sweep.toml", "TOML parse error"],
        ),
        sweep_file(
            "sweep: unknown key",
            s("seeds = [1, 2]", "seedz = [1, 2]"),
            &["seedz", "expected one of", "seeds"],
        ),
        sweep_file(
            "sweep: unknown top-level table",
            format!("{sweep}\n[sweeep]\nname = \"x\"\n"),
            &["sweeep", "expected one of", "sweep"],
        ),
        sweep_file(
            "sweep: unknown profile key",
            s("[profiles.quick]\nseeds", "[profiles.quick]\nseedz"),
            &["seedz", "expected one of", "seeds"],
        ),
        sweep_file(
            "sweep: wrong type for the seeds",
            s("seeds = [1, 2]", "seeds = \"1\""),
            &["seeds", "invalid type", "expected a sequence"],
        ),
        sweep_file(
            "sweep: wrong type for φ",
            s("phi = 0.6", "phi = \"0.6\""),
            &["phi", "invalid type"],
        ),
        sweep_file(
            "sweep: negative seed",
            s("seeds = [1, 2]", "seeds = [-1, 2]"),
            &["seeds = [-1, 2]", "expected u64"],
        ),
        sweep_file(
            "sweep: negative threads",
            s("threads = 1", "threads = -1"),
            &["threads", "expected usize"],
        ),
        sweep_file(
            "sweep: no seeds",
            s("seeds = [1, 2]", "seeds = []"),
            &["sweep.seeds", "at least one seed"],
        ),
        sweep_file(
            "sweep: a seed twice",
            s("seeds = [1, 2]", "seeds = [1, 2, 1]"),
            &["sweep.seeds", "seed 1 appears twice"],
        ),
        sweep_file(
            "sweep: a profile's seed twice",
            s(
                "[profiles.quick]\nseeds = [1]",
                "[profiles.quick]\nseeds = [3, 3]",
            ),
            &["profiles.quick.seeds", "seed 3 appears twice"],
        ),
        sweep_file(
            "sweep: NaN φ",
            s("phi = 0.6", "phi = nan"),
            &["methods.lattice.points[0].phi", "NaN", "(0, 1)"],
        ),
        sweep_file(
            "sweep: φ above 1",
            s("phi = 0.6", "phi = 1.5"),
            &["methods.lattice.points[0].phi", "1.5", "(0, 1)"],
        ),
        sweep_file(
            "sweep: zero φ",
            s("phi = 0.6", "phi = 0.0"),
            &["methods.lattice.points[0].phi", "(0, 1)"],
        ),
        sweep_file(
            "sweep: two points with one φ label",
            s("phi = 0.6", "phi = 0.6\n[[methods.points]]\nphi = 0.6001"),
            &["methods.lattice.points", "0.600 appears twice"],
        ),
        sweep_file(
            "sweep: a variant twice",
            format!("{sweep}\n[[variants]]\nname = \"kappa2\"\n"),
            &["variants", "kappa2", "appears twice"],
        ),
        sweep_file(
            "sweep: empty methods",
            format!("methods = []\n{}", s(method, "")),
            &["methods", "at least one [[methods]]"],
        ),
        sweep_file(
            "sweep: a method without points",
            s("[[methods.points]]\nphi = 0.6\n", "points = []\n"),
            &["methods", "at least one [[methods.points]]"],
        ),
        sweep_file(
            "sweep: override path through a number",
            s(kappa, "\"sample.size_um.x\" = 2.0"),
            &["set.sample.size_um.x", "`size_um` is not a table"],
        ),
        sweep_file(
            "sweep: override of an unknown scene key",
            s(kappa, "\"sample.sizeum\" = 2.0"),
            &["run lattice/kappa2/phi0.600/s1", "sizeum", "size_um"],
        ),
        sweep_file(
            "sweep: override path with an empty key",
            s(kappa, "\"effects..kappa_max\" = 2.0"),
            &["set.effects..kappa_max", "empty key"],
        ),
        sweep_file(
            "sweep: NaN override",
            s(kappa, "\"effects.glue.kappa_max\" = nan"),
            &["run lattice/kappa2/phi0.600/s1", "effects.glue.kappa_max"],
        ),
        sweep_file(
            "sweep: φ path through a number",
            s(
                "phi_path = \"sample.target_phi\"",
                "phi_path = \"sample.size_um.phi\"",
            ),
            &["set.sample.size_um.phi", "not a table"],
        ),
        sweep_file(
            "sweep: a scene table in the base",
            format!("{sweep}\n[base.scene]\nname = \"x\"\n"),
            &["base.scene", "remove it"],
        ),
        sweep_file(
            "sweep: a profile that does not exist",
            s("threads = 1", "threads = 1\nprofile = \"paper\""),
            &["sweep.profile", "paper", "quick"],
        ),
        sweep_file(
            "sweep: a profile keeping a method that does not exist",
            s(
                "[profiles.quick]\n",
                "[profiles.quick]\nmethods = [\"bam\"]\n",
            ),
            &["profiles.quick.methods", "bam"],
        ),
        case(
            "sweep: --profile that does not exist",
            "sweep.toml",
            sweep.as_str(),
            &["sweep", "sweep.toml", "--out", "OUT", "--profile", "paper"],
            &["--profile", "paper"],
        ),
        case(
            "sweep: sweep file does not exist",
            "sweep.toml",
            sweep.as_str(),
            &["sweep", "nope.toml", "--out", "OUT"],
            &["nope.toml", "cannot read"],
        ),
    ]
}

fn fit_cases() -> Vec<Case> {
    vec![
        fit_table(
            "fit: φ given in percent",
            TABLE.replace("0.3,1200", "30,1200"),
            &["table.csv", "line 3", "phi", "volume fraction"],
        ),
        fit_table(
            "fit: NaN strength",
            TABLE.replace("1200", "NaN"),
            &["table.csv", "line 3", "strength_Pa", "not finite"],
        ),
        fit_table(
            "fit: zero runs",
            TABLE.replace("100,4", "100,0"),
            &["table.csv", "line 3", "runs"],
        ),
        fit_table(
            "fit: negative standard deviation",
            TABLE.replace("1200,100", "1200,-100"),
            &["table.csv", "strength_std_Pa", "negative"],
        ),
        fit_table(
            "fit: not a number",
            TABLE.replace("1200", "12OO"),
            &["table.csv", "line 3", "not a number"],
        ),
        fit_table(
            "fit: missing column",
            TABLE
                .replace("strength_std_Pa,", "")
                .replace(",50,", ",")
                .replace(",100,", ",")
                .replace(",200,", ",")
                .replace(",300,", ","),
            &["table.csv", "strength_std_Pa"],
        ),
        fit_table(
            "fit: ragged row",
            TABLE.replace("0.4,2500,200,4", "0.4,2500"),
            &["table.csv", "line 4"],
        ),
        fit_table(
            "fit: header only",
            "phi,strength_Pa,strength_std_Pa,runs\n",
            &["table.csv"],
        ),
        fit_table(
            "fit: one row is too few",
            "phi,strength_Pa,strength_std_Pa,runs\n0.3,1200,100,4\n",
            &["table.csv"],
        ),
        fit_table(
            "fit: negative strength",
            TABLE.replace("1200", "-1200"),
            &["table.csv", "strength_Pa"],
        ),
        case(
            "fit: table does not exist",
            "table.csv",
            TABLE,
            &["fit", "nope.csv", "--json", "OUT/fit.json"],
            &["nope.csv"],
        ),
    ]
}

/// Type errors inside `[sample]`: the message names the key (`sample.size_um`).
fn sample_type_gap_cases() -> Vec<Case> {
    vec![
        run_scene(
            "wrong type for an array",
            scene_with("[3.0, 3.0, 3.0]", "3.0"),
            &["`sample.size_um`", "expected an array"],
        ),
        run_scene(
            "negative BAM particles",
            scene_with(
                "method = \"lattice\"\nsize_um = [3.0, 3.0, 3.0]",
                "method = \"bam\"\nmigration = \"center\"\nparticles = -5",
            ),
            &["`sample.particles`", "-5"],
        ),
    ]
}

/// Values in the wrong units: accepted, or rejected naming another key.
fn gap_cases() -> Vec<Case> {
    vec![
        run_scene(
            "radius in cm instead of µm",
            scene_with("[sample]", "[material]\nradius_um = 6e-5\n\n[sample]"),
            &["material.radius_um"],
        ),
        run_scene(
            "Young's modulus in Ba instead of GPa",
            scene_with(
                "[sample]",
                "[material]\nyoung_modulus_gpa = 5.4e11\n\n[sample]",
            ),
            &["material.young_modulus_gpa"],
        ),
    ]
}

fn scratch() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dustcal-bad-input-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn files_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                out.extend(files_under(&p));
            } else {
                out.push(p);
            }
        }
    }
    out
}

/// Runs one case; returns what is wrong with its outcome (None: as required).
fn check(c: &Case, root: &Path, k: usize) -> Option<String> {
    let dir = root.join(format!("case-{k:02}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for (name, bytes) in &c.files {
        std::fs::write(dir.join(name), bytes).unwrap();
    }
    let out = dir.join("out");
    let args: Vec<String> = c
        .args
        .iter()
        .map(|a| a.replace("OUT", out.to_str().unwrap()))
        .collect();
    let res = Command::new(env!("CARGO_BIN_EXE_dustcal"))
        .args(&args)
        .current_dir(&dir)
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&res.stderr);
    let mut problems = Vec::new();
    match res.status.code() {
        Some(0) => problems.push("exit status 0".to_string()),
        None => problems.push("killed by a signal".to_string()),
        Some(_) => {}
    }
    if stderr.contains("panicked") {
        problems.push("panicked".into());
    }
    for want in &c.expect {
        if !stderr.contains(want) {
            problems.push(format!("message lacks `{want}`"));
        }
    }
    let errors = stderr.lines().filter(|l| l.starts_with("error:")).count();
    if errors != 1 {
        problems.push(format!("{errors} `error:` lines (want one)"));
    }
    let written = files_under(&out);
    if !written.is_empty() {
        problems.push(format!("wrote {written:?}"));
    }
    if problems.is_empty() {
        None
    } else {
        Some(format!(
            "{}: {} — stderr: {}",
            c.name,
            problems.join("; "),
            stderr.trim()
        ))
    }
}

fn check_all(cases: &[Case], root: &Path, first: usize) {
    let failures: Vec<String> = cases
        .iter()
        .enumerate()
        .filter_map(|(k, c)| check(c, root, first + k))
        .collect();
    assert!(
        failures.is_empty(),
        "{} of {} cases failed:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n\n")
    );
}

#[test]
fn bad_grain_scenes_fail_clearly() {
    check_all(&grain_cases(), &scratch(), 0);
}

#[test]
fn bad_sample_files_fail_clearly() {
    check_all(&sample_cases(), &scratch(), 100);
}

#[test]
fn bad_sph_scenes_fail_clearly() {
    check_all(&sph_cases(), &scratch(), 200);
}

/// The broken sweeps fail at parsing or expansion, before any run starts; the unbroken
/// one parses and expands (so each failure is the edit's).
#[test]
fn bad_sweep_files_fail_clearly() {
    let good = dustcal::sweep::SweepFile::parse(&sweep_text(), Path::new("sweep.toml")).unwrap();
    assert_eq!(good.runs().unwrap().len(), 2);
    check_all(&sweep_cases(), &scratch(), 600);
}

#[test]
fn bad_strength_tables_fail_clearly() {
    check_all(&fit_cases(), &scratch(), 300);
}

#[test]
fn wrong_types_inside_the_sample_table_name_the_key() {
    check_all(&sample_type_gap_cases(), &scratch(), 500);
}

#[test]

fn values_in_the_wrong_units_are_rejected() {
    check_all(&gap_cases(), &scratch(), 400);
}
