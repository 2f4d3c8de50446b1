//! Outputs: series CSV (units in the header), summary JSON (units as key suffixes) and
//! particle snapshots: binary VTU (VTK XML UnstructuredGrid) frames listed in a `.pvd`
//! collection, or VTK legacy ASCII polydata. Every file is written atomically (temporary
//! file, fsync, rename, directory fsync).

use crate::constitutive::von_mises;
use crate::error::SphError;
use crate::sim::{Particles, Sim};
use base64::Engine as _;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Format version of the files written here.
pub const FORMAT_VERSION: u32 = 1;

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> SphError + '_ {
    move |source| SphError::Io {
        path: path.to_path_buf(),
        cause: source,
    }
}

/// Write `bytes` to `path` atomically (temporary file, fsync, rename, directory fsync:
/// `dustcal_persist::write_atomic`), creating its directory if needed.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), SphError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    }
    dustcal_persist::write_atomic(path, bytes).map_err(io_err(path))
}

/// A time series with named columns (each name carries its unit, e.g. `time_s`).
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct Series {
    /// Column names with unit suffixes.
    pub header: Vec<String>,
    /// Rows.
    pub rows: Vec<Vec<f64>>,
}

impl Series {
    /// New series with these columns.
    pub fn new(cols: &[&str]) -> Self {
        Self {
            header: cols.iter().map(|s| s.to_string()).collect(),
            rows: Vec::new(),
        }
    }
    /// Append a row (must match the header length).
    pub fn push(&mut self, row: Vec<f64>) {
        debug_assert_eq!(row.len(), self.header.len());
        self.rows.push(row);
    }
    /// Column index by name.
    pub fn col(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }
    /// Render as CSV.
    pub fn to_csv(&self) -> Result<Vec<u8>, SphError> {
        let mut w = csv::Writer::from_writer(Vec::new());
        let map = |e: csv::Error| SphError::Io {
            path: PathBuf::from("series.csv"),
            cause: std::io::Error::other(e.to_string()),
        };
        w.write_record(&self.header).map_err(map)?;
        for r in &self.rows {
            w.write_record(r.iter().map(|x| format!("{x:.9e}")))
                .map_err(map)?;
        }
        w.into_inner().map_err(|e| SphError::Io {
            path: PathBuf::from("series.csv"),
            cause: std::io::Error::other(e.to_string()),
        })
    }
}

/// Write a VTK legacy ASCII polydata snapshot of the free particles (SI units).
pub fn write_vtk(path: &Path, p: &Particles, rho_s: f64, t: f64) -> Result<(), SphError> {
    let n = p.n_free;
    let mut s = String::new();
    s.push_str("# vtk DataFile Version 3.0\n");
    s.push_str(&format!(
        "dustcal-sph snapshot t={t:e} s format_version={FORMAT_VERSION}\n"
    ));
    s.push_str("ASCII\nDATASET POLYDATA\n");
    s.push_str(&format!("POINTS {n} double\n"));
    for i in 0..n {
        let x = p.x[i];
        s.push_str(&format!("{:e} {:e} {:e}\n", x[0], x[1], x[2]));
    }
    s.push_str(&format!("VERTICES {n} {}\n", 2 * n));
    for i in 0..n {
        s.push_str(&format!("1 {i}\n"));
    }
    s.push_str(&format!("POINT_DATA {n}\n"));
    let scalar = |s: &mut String, name: &str, f: &dyn Fn(usize) -> f64| {
        s.push_str(&format!("SCALARS {name} double 1\nLOOKUP_TABLE default\n"));
        for i in 0..n {
            s.push_str(&format!("{:e}\n", f(i)));
        }
    };
    scalar(&mut s, "rho_kg_m3", &|i| p.rho[i]);
    scalar(&mut s, "phi", &|i| p.rho[i] / rho_s);
    scalar(&mut s, "pressure_Pa", &|i| p.p[i]);
    scalar(&mut s, "von_mises_Pa", &|i| von_mises(&p.s[i]));
    scalar(&mut s, "yield_Pa", &|i| p.yield_y[i]);
    scalar(&mut s, "plastic_strain", &|i| p.eps_p[i]);
    s.push_str("VECTORS velocity_m_s double\n");
    for i in 0..n {
        let v = p.v[i];
        s.push_str(&format!("{:e} {:e} {:e}\n", v[0], v[1], v[2]));
    }
    write_atomic(path, s.as_bytes())
}

/// File format of the particle snapshots (`[output] snapshot_format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SnapshotFormat {
    /// Binary VTU frames `snapshots/snap{tag}_{step:07}.vtu` and the collection
    /// `snapshots{tag}.pvd` (ParaView, meshio).
    Vtu,
    /// VTK legacy ASCII polydata `snap{tag}_{step:07}.vtk` ([`write_vtk`]), no collection.
    Vtk,
}

impl SnapshotFormat {
    /// The format named by a scene's `snapshot_format` value (`None` if unknown).
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "vtu" => Some(Self::Vtu),
            "vtk" => Some(Self::Vtk),
            _ => None,
        }
    }
}

/// Directory of the VTU frames inside the output directory.
pub const SNAPSHOT_DIR: &str = "snapshots";

/// A binary DataArray: base64 (standard alphabet, padded) of the byte count as a
/// little-endian u64 (`header_type="UInt64"`) followed by the values as little-endian
/// bytes, one block; VTK calls this `format="binary"` without compression. A scalar
/// array carries no `NumberOfComponents` (VTK's default is 1), so that meshio reads it as
/// an (n,) array rather than (n, 1).
fn binary_array(s: &mut String, ty: &str, name: &str, comps: usize, data: &[u8]) {
    let mut block = Vec::with_capacity(8 + data.len());
    block.extend_from_slice(&(data.len() as u64).to_le_bytes());
    block.extend_from_slice(data);
    let _ = write!(s, "<DataArray type=\"{ty}\" Name=\"{name}\"");
    if comps > 1 {
        let _ = write!(s, " NumberOfComponents=\"{comps}\"");
    }
    s.push_str(" format=\"binary\">");
    base64::engine::general_purpose::STANDARD.encode_string(&block, s);
    s.push_str("</DataArray>\n");
}

/// A Float64 DataArray of `comps` components per point, `f(i, out)` filling point i.
fn f64_array(s: &mut String, name: &str, n: usize, comps: usize, f: impl Fn(usize, &mut [f64])) {
    let mut bytes = Vec::with_capacity(n * comps * 8);
    let mut row = vec![0.0; comps];
    for i in 0..n {
        f(i, &mut row);
        for x in &row {
            bytes.extend_from_slice(&x.to_le_bytes());
        }
    }
    binary_array(s, "Float64", name, comps, &bytes);
}

/// Write a binary VTU snapshot of the free particles at time `t` [s]: one VTK_VERTEX cell
/// (type 1) per particle, Float64 point data in SI units (docs/sph.md, "Snapshots"):
/// `density_kg_m3` ρ, `phi` = ρ/ρ_s, `h_m`, `pressure_Pa` p (compression positive),
/// `stress_Pa` the Cauchy stress σ = −p I + S (tension positive; 9 components, row-major
/// xx xy xz yx yy yz zx zy zz), `deviatoric_stress_Pa` S (9 components), `von_mises_Pa`
/// √(3 J₂), `yield_Pa` Y, `plastic_strain`, `velocity_m_s` (3 components) and
/// `mass_kg` (3D) or `mass_kg_per_m` (2D plane strain: mass per metre of depth). Points
/// are the positions [m], z = 0 in 2D. The field data `TimeValue` holds `t`.
pub fn write_vtu(
    path: &Path,
    p: &Particles,
    rho_s: f64,
    t: f64,
    dim: usize,
) -> Result<(), SphError> {
    let n = p.n_free;
    let mut s = String::new();
    s.push_str("<?xml version=\"1.0\"?>\n");
    let _ = writeln!(
        s,
        "<!-- dustcal-sph snapshot t={t:e} s format_version={FORMAT_VERSION} -->"
    );
    s.push_str(
        "<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n<UnstructuredGrid>\n<FieldData>\n",
    );
    // The field data has one tuple (not one per point): NumberOfTuples says so.
    let mut block = 8u64.to_le_bytes().to_vec();
    block.extend_from_slice(&t.to_le_bytes());
    s.push_str(
        "<DataArray type=\"Float64\" Name=\"TimeValue\" NumberOfTuples=\"1\" format=\"binary\">",
    );
    base64::engine::general_purpose::STANDARD.encode_string(&block, &mut s);
    s.push_str("</DataArray>\n</FieldData>\n");
    let _ = writeln!(s, "<Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{n}\">");
    s.push_str("<PointData Scalars=\"phi\" Vectors=\"velocity_m_s\" Tensors=\"stress_Pa\">\n");
    let scalar = |s: &mut String, name: &str, f: &dyn Fn(usize) -> f64| {
        f64_array(s, name, n, 1, |i, o| o[0] = f(i));
    };
    // 3×3 tensor, row-major.
    let tensor = |s: &mut String, name: &str, f: &dyn Fn(usize) -> nalgebra::Matrix3<f64>| {
        f64_array(s, name, n, 9, |i, o| {
            let m = f(i);
            for r in 0..3 {
                for c in 0..3 {
                    o[3 * r + c] = m[(r, c)];
                }
            }
        });
    };
    scalar(&mut s, "density_kg_m3", &|i| p.rho[i]);
    // Filling factor φ = ρ/ρ_s (ρ_s: matrix density), as in the series and final_state.csv.
    scalar(&mut s, "phi", &|i| p.rho[i] / rho_s);
    scalar(&mut s, "h_m", &|i| p.h[i]);
    scalar(&mut s, "pressure_Pa", &|i| p.p[i]);
    // σ = −p I + S (diagnostics::mean_stress uses the same sum).
    tensor(&mut s, "stress_Pa", &|i| {
        let mut sig = p.s[i];
        for k in 0..3 {
            sig[(k, k)] -= p.p[i];
        }
        sig
    });
    tensor(&mut s, "deviatoric_stress_Pa", &|i| p.s[i]);
    scalar(&mut s, "von_mises_Pa", &|i| von_mises(&p.s[i]));
    scalar(&mut s, "yield_Pa", &|i| p.yield_y[i]);
    scalar(&mut s, "plastic_strain", &|i| p.eps_p[i]);
    f64_array(&mut s, "velocity_m_s", n, 3, |i, o| {
        o.copy_from_slice(p.v[i].as_slice())
    });
    // Plane strain: a particle is a prism of unit depth, its mass in kg per m of depth.
    let mass = if dim == 2 { "mass_kg_per_m" } else { "mass_kg" };
    scalar(&mut s, mass, &|i| p.m[i]);
    s.push_str("</PointData>\n<Points>\n");
    f64_array(&mut s, "position_m", n, 3, |i, o| {
        o.copy_from_slice(p.x[i].as_slice())
    });
    s.push_str("</Points>\n<Cells>\n");
    let ints =
        |f: &dyn Fn(usize) -> i64| -> Vec<u8> { (0..n).flat_map(|i| f(i).to_le_bytes()).collect() };
    // Cell i is the vertex of point i: connectivity i, end offset i + 1, type 1 (VTK_VERTEX).
    binary_array(&mut s, "Int64", "connectivity", 1, &ints(&|i| i as i64));
    binary_array(&mut s, "Int64", "offsets", 1, &ints(&|i| i as i64 + 1));
    binary_array(&mut s, "UInt8", "types", 1, &vec![1u8; n]);
    s.push_str("</Cells>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n");
    write_atomic(path, s.as_bytes())
}

/// One frame of a snapshot collection: step and simulated time [s].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// Step number.
    pub step: u64,
    /// Simulated time (s).
    pub t: f64,
}

/// The `.pvd` collection of the VTU frames `frames` of the sub-run `tag`: one
/// `<DataSet timestep="t [s]" file="snapshots/snap{tag}_{step:07}.vtu"/>` per frame, the
/// time written in the shortest form that reads back to the same f64.
pub fn pvd_text(frames: &[Frame], tag: &str) -> String {
    let mut s = String::new();
    s.push_str("<?xml version=\"1.0\"?>\n");
    let _ = writeln!(
        s,
        "<!-- dustcal-sph snapshot collection format_version={FORMAT_VERSION} -->"
    );
    s.push_str(
        "<VTKFile type=\"Collection\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n<Collection>\n",
    );
    for f in frames {
        let _ = writeln!(
            s,
            "<DataSet timestep=\"{:e}\" group=\"\" part=\"0\" file=\"{}\"/>",
            f.t,
            vtu_name(tag, f.step)
        );
    }
    s.push_str("</Collection>\n</VTKFile>\n");
    s
}

/// Path of a VTU frame relative to the output directory.
pub fn vtu_name(tag: &str, step: u64) -> String {
    format!("{SNAPSHOT_DIR}/snap{tag}_{step:07}.vtu")
}

/// Path of the collection of the sub-run `tag` relative to the output directory.
pub fn pvd_name(tag: &str) -> String {
    format!("{SNAPSHOT_DIR}{tag}.pvd")
}

/// The frames listed in a collection written by [`pvd_text`] for the sub-run `tag`
/// (step from the file name, time from `timestep`).
pub fn read_pvd(path: &Path, tag: &str) -> Result<Vec<Frame>, SphError> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    let bad = |line: usize, what: &str| SphError::Io {
        path: path.to_path_buf(),
        cause: std::io::Error::other(format!(
            "line {line}: {what}; this is not a collection written by dustcal-sph: restore it, or rerun with --fresh"
        )),
    };
    let attr = |line: &str, key: &str| -> Option<String> {
        let start = line.find(&format!(" {key}=\""))? + key.len() + 3;
        let len = line[start..].find('"')?;
        Some(line[start..start + len].to_string())
    };
    let prefix = format!("{SNAPSHOT_DIR}/snap{tag}_");
    let mut frames: Vec<Frame> = Vec::new();
    for (k, line) in text.lines().enumerate() {
        if !line.trim_start().starts_with("<DataSet") {
            continue;
        }
        let t = attr(line, "timestep")
            .and_then(|v| v.parse::<f64>().ok())
            .ok_or_else(|| bad(k + 1, "no numeric timestep"))?;
        let step = attr(line, "file")
            .and_then(|f| {
                f.strip_prefix(&prefix)?
                    .strip_suffix(".vtu")?
                    .parse::<u64>()
                    .ok()
            })
            .ok_or_else(|| bad(k + 1, &format!("the file is not {prefix}<step>.vtu")))?;
        if frames.last().is_some_and(|f| f.step >= step) {
            return Err(bad(k + 1, "the steps do not increase"));
        }
        frames.push(Frame { step, t });
    }
    Ok(frames)
}

/// The particle snapshots of one simulation (one sub-run of a scene, named by `tag`).
///
/// With snapshots on (`snapshot_every` > 0 and an output directory), [`Snapshots::begin`]
/// writes the initial state (step 0), [`Snapshots::after_step`] every `every`-th step and
/// [`Snapshots::end`] the final state (unless that step was just written). In the VTU
/// format the collection `snapshots{tag}.pvd` is rewritten after each frame, so an
/// interrupted run leaves one listing every frame written so far. A run resumed from a
/// checkpoint at step k reads that collection back and keeps its frames up to step k; the
/// frames after k are written again (identical, the resumed run being bit-identical) and
/// listed again as they are, so no frame is lost or listed twice.
#[derive(Debug, Clone)]
pub struct Snapshots {
    out: Option<PathBuf>,
    every: u64,
    format: SnapshotFormat,
    tag: String,
    frames: Vec<Frame>,
}

impl Snapshots {
    /// Snapshots every `every` steps (0 = none) into `out` (`None` = none) in `format`,
    /// file names carrying `tag` (`""`, or e.g. `"_case0"` for the cases of a wall impact).
    pub fn new(out: Option<&Path>, every: u64, format: SnapshotFormat, tag: &str) -> Self {
        Self {
            out: out.filter(|_| every > 0).map(Path::to_path_buf),
            every,
            format,
            tag: tag.to_string(),
            frames: Vec::new(),
        }
    }

    /// Whether this writes anything.
    pub fn on(&self) -> bool {
        self.out.is_some()
    }

    /// The frames listed so far.
    pub fn frames(&self) -> &[Frame] {
        &self.frames
    }

    /// Start of the step loop (after a resume has restored `sim`): at step 0 writes the
    /// initial frame; at a resumed step k > 0 takes over the frames ≤ k of the collection.
    pub fn begin<const D: usize>(&mut self, sim: &Sim<D>) -> Result<(), SphError> {
        let Some(out) = self.out.clone() else {
            return Ok(());
        };
        self.frames.clear();
        if sim.steps == 0 {
            return self.write(sim);
        }
        if self.format == SnapshotFormat::Vtu {
            let path = out.join(pvd_name(&self.tag));
            if path.exists() {
                let mut frames = read_pvd(&path, &self.tag)?;
                frames.retain(|f| f.step <= sim.steps);
                self.frames = frames;
            } else {
                eprintln!(
                    "warning: {} is missing: the resumed run lists only the frames it writes",
                    path.display()
                );
            }
        }
        Ok(())
    }

    /// After a step: the frame of every `every`-th step.
    pub fn after_step<const D: usize>(&mut self, sim: &Sim<D>) -> Result<(), SphError> {
        if self.on() && sim.steps.is_multiple_of(self.every) {
            self.write(sim)?;
        }
        Ok(())
    }

    /// End of the run: the final frame, unless this step's frame is already written.
    pub fn end<const D: usize>(&mut self, sim: &Sim<D>) -> Result<(), SphError> {
        if self.on() && self.frames.last().is_none_or(|f| f.step != sim.steps) {
            self.write(sim)?;
        }
        Ok(())
    }

    fn write<const D: usize>(&mut self, sim: &Sim<D>) -> Result<(), SphError> {
        let Some(out) = &self.out else {
            return Ok(());
        };
        let rho_s = sim.material.rho_s();
        let frame = Frame {
            step: sim.steps,
            t: sim.t,
        };
        match self.format {
            SnapshotFormat::Vtk => {
                let path = out.join(format!("snap{}_{:07}.vtk", self.tag, sim.steps));
                write_vtk(&path, &sim.p, rho_s, sim.t)?;
            }
            SnapshotFormat::Vtu => {
                write_vtu(
                    &out.join(vtu_name(&self.tag, sim.steps)),
                    &sim.p,
                    rho_s,
                    sim.t,
                    D,
                )?;
            }
        }
        self.frames.retain(|f| f.step < frame.step);
        self.frames.push(frame);
        if self.format == SnapshotFormat::Vtu {
            let pvd = out.join(pvd_name(&self.tag));
            write_atomic(&pvd, pvd_text(&self.frames, &self.tag).as_bytes())?;
        }
        Ok(())
    }
}
