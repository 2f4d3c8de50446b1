//! Grain trajectories: a multi-frame extended XYZ of the run (`trajectory.xyz`, read by
//! OVITO and ASE) and, at chosen frames, the bond network as a second extended XYZ with one
//! entry per contact at its midpoint (`bonds.xyz`). Both files grow frame by frame; the
//! state here (frames written, byte lengths, the previous frame's bonds) is part of the run's
//! checkpoint, and a resumed run cuts both files back to the lengths of its checkpoint
//! before it goes on, so that an interrupted and resumed run writes the same bytes as an
//! uninterrupted one (`docs/outputs.md`).

use std::fmt::Write as _;
use std::fs::OpenOptions;
use std::io::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::engine::Simulation;
use crate::error::{InputError, RunError};
use crate::material::{CM_PER_UM, N_PER_DYN};
use crate::scene::TrajectoryEvery;

/// File name of the grain trajectory.
pub const TRAJECTORY_FILE: &str = "trajectory.xyz";
/// File name of the bond network frames.
pub const BONDS_FILE: &str = "bonds.xyz";

/// Velocity in m s⁻¹ per cm s⁻¹.
const M_S_PER_CM_S: f64 = 0.01;

/// [`TrajectoryEvery`] as checkpointed (the scene's form is text or an integer, which the
/// checkpoint's binary encoding cannot tell apart).
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
enum Every {
    Steps(u64),
    WallTravelUm(f64),
}

/// Where a trajectory stands: what has been written and what the next frame compares with.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Trajectory {
    every: Every,
    /// Every this many trajectory frames also writes the bonds (0: never) [-].
    bond_frames_every: u64,
    /// Frames written so far [-].
    frames: u64,
    /// Bond frames written so far [-].
    bond_frames: u64,
    /// Byte lengths of the two files after the last frame [B].
    trajectory_bytes: u64,
    bonds_bytes: u64,
    /// Step of the last frame [-].
    last_step: u64,
    /// Wall positions at the first frame [cm] (wall travel is measured from them).
    wall_start: Vec<[f64; 3]>,
    /// Whether the last frame wrote its bonds.
    last_frame_has_bonds: bool,
    /// Contacts (i < j, sorted) at the last frame: a bond of it missing now is broken.
    last_bonds: Vec<[u32; 2]>,
}

impl Trajectory {
    /// A trajectory written every `every` (steps or µm of wall travel), bonds every
    /// `bond_frames_every`-th frame (0: never; the first and the last frame always when on).
    pub fn new(every: TrajectoryEvery, bond_frames_every: u64) -> Self {
        Self {
            every: match every {
                TrajectoryEvery::Steps(n) => Every::Steps(n),
                TrajectoryEvery::WallTravelUm(d) => Every::WallTravelUm(d),
            },
            bond_frames_every,
            frames: 0,
            bond_frames: 0,
            trajectory_bytes: 0,
            bonds_bytes: 0,
            last_step: 0,
            wall_start: Vec::new(),
            last_frame_has_bonds: false,
            last_bonds: Vec::new(),
        }
    }

    /// Frames written so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Bond frames written so far.
    pub fn bond_frames(&self) -> u64 {
        self.bond_frames
    }

    /// Cuts both files of `out` back to the lengths this state recorded (a resumed run:
    /// frames written after its checkpoint are written again, identically).
    pub fn resume(&self, out: &Path) -> Result<(), RunError> {
        for (name, len) in [
            (TRAJECTORY_FILE, self.trajectory_bytes),
            (BONDS_FILE, self.bonds_bytes),
        ] {
            let path = out.join(name);
            let found = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
            if found < len {
                return Err(InputError::file(
                    &path,
                    format!(
                        "holds {found} bytes but the checkpoint recorded {len}: the file was cut or replaced since; delete the checkpoint (or pass --fresh) to start the run over"
                    ),
                )
                .into());
            }
            if len > 0 && found > len {
                let f = OpenOptions::new()
                    .write(true)
                    .open(&path)
                    .map_err(io(&path))?;
                f.set_len(len).map_err(io(&path))?;
                f.sync_all().map_err(io(&path))?;
            }
        }
        Ok(())
    }

    /// Writes the first frame if none is written yet (the state the experiment starts from).
    pub fn start(&mut self, sim: &Simulation, out: &Path) -> Result<(), RunError> {
        if self.frames == 0 {
            self.wall_start = sim.walls.iter().map(|w| w.position.into()).collect();
            self.frame(sim, out, false)?;
        }
        Ok(())
    }

    /// Writes a frame if one is due after the step just taken.
    pub fn after_step(&mut self, sim: &Simulation, out: &Path) -> Result<(), RunError> {
        let due = match self.every {
            Every::Steps(n) => sim.steps / n > self.last_step / n,
            Every::WallTravelUm(d) => self.wall_travel(sim) / CM_PER_UM >= d * self.frames as f64,
        };
        if due && sim.steps > self.last_step {
            self.frame(sim, out, false)?;
        }
        Ok(())
    }

    /// Writes the last frame (the state the experiment ends with) unless it is written.
    pub fn finish(&mut self, sim: &Simulation, out: &Path) -> Result<(), RunError> {
        if self.frames == 0 || sim.steps > self.last_step {
            self.frame(sim, out, true)?;
        } else if self.bond_frames_every > 0 && !self.last_frame_has_bonds {
            // The last frame was a trajectory frame without bonds: its bonds now.
            // The bonds belong to the grain frame already written.
            let text = self.bonds_text(sim, &sim.bonds(), self.frames.saturating_sub(1));
            self.bonds_bytes = append(&out.join(BONDS_FILE), &text, self.bonds_bytes)?;
            self.bond_frames += 1;
            self.last_frame_has_bonds = true;
        }
        Ok(())
    }

    /// Largest displacement of a wall since the first frame [cm].
    fn wall_travel(&self, sim: &Simulation) -> f64 {
        sim.walls
            .iter()
            .zip(&self.wall_start)
            .map(|(w, s)| (w.position - nalgebra::Vector3::from(*s)).norm())
            .fold(0.0, f64::max)
    }
}

impl Trajectory {
    /// Appends one frame of the grains (and, when due, of the bonds).
    fn frame(&mut self, sim: &Simulation, out: &Path, last: bool) -> Result<(), RunError> {
        let bonds = sim.bonds();
        let broken = broken_per_grain(sim.len(), &self.last_bonds, &bonds);
        let text = self.frame_text(sim, &bonds, &broken);
        self.trajectory_bytes = append(&out.join(TRAJECTORY_FILE), &text, self.trajectory_bytes)?;
        let with_bonds = self.bond_frames_every > 0
            && (last || self.frames.is_multiple_of(self.bond_frames_every));
        if with_bonds {
            let text = self.bonds_text(sim, &bonds, self.frames);
            self.bonds_bytes = append(&out.join(BONDS_FILE), &text, self.bonds_bytes)?;
            self.bond_frames += 1;
        }
        self.last_frame_has_bonds = with_bonds;
        self.frames += 1;
        self.last_step = sim.steps;
        self.last_bonds = bonds;
        Ok(())
    }

    /// The header keys every frame of both files carries: time, step, frame index, units
    /// and the position of every wall.
    fn header_keys(&self, sim: &Simulation, frame: u64, s: &mut String) {
        let _ = write!(
            s,
            "Time={:e} time_s={:e} step={} frame={frame} length_unit=um",
            sim.time, sim.time, sim.steps
        );
        for w in &sim.walls {
            let p = w.position / CM_PER_UM;
            let _ = write!(
                s,
                " wall_{}_um=\"{:.6} {:.6} {:.6}\"",
                key_name(&w.name),
                p.x,
                p.y,
                p.z
            );
        }
        let _ = write!(
            s,
            " wall_travel_um={:.6}",
            self.wall_travel(sim) / CM_PER_UM
        );
    }

    /// The extended-XYZ text of one grain frame.
    fn frame_text(&self, sim: &Simulation, bonds: &[[u32; 2]], broken: &[u32]) -> String {
        let r_um = sim.material.radius / CM_PER_UM;
        let counts = sim.contact_counts();
        let mut s = String::with_capacity(160 * (sim.len() + 2));
        let _ = writeln!(s, "{}", sim.len());
        lattice(sim, &mut s);
        s.push_str(
            "Properties=species:S:1:pos:R:3:velo:R:3:omega:R:3:force:R:3:radius:R:1:n_c:I:1:broken:I:1 ",
        );
        self.header_keys(sim, self.frames, &mut s);
        let _ = writeln!(
            s,
            " velocity_unit=m/s omega_unit=rad/s force_unit=N contacts={} broken_since_last_frame={}",
            bonds.len(),
            broken.iter().map(|&b| b as u64).sum::<u64>() / 2
        );
        for k in 0..sim.len() {
            let (x, v, w, f) = (
                sim.pos[k] / CM_PER_UM,
                sim.vel[k] * M_S_PER_CM_S,
                sim.omega[k],
                sim.force[k] * N_PER_DYN,
            );
            let _ = writeln!(
                s,
                "{SPECIES} {:.9} {:.9} {:.9} {:e} {:e} {:e} {:e} {:e} {:e} {:e} {:e} {:e} {r_um} {} {}",
                x.x, x.y, x.z, v.x, v.y, v.z, w.x, w.y, w.z, f.x, f.y, f.z, counts[k], broken[k]
            );
        }
        s
    }

    /// The extended-XYZ text of one bond frame: an entry per contact at the midpoint of
    /// the two centres, with the grain indices (0-based, as in `trajectory.xyz`), the
    /// centre distance and the stretch d − 2r (negative: compressed); `frame` is the index of
    /// the grain frame they belong to.
    fn bonds_text(&self, sim: &Simulation, bonds: &[[u32; 2]], frame: u64) -> String {
        let r = sim.material.radius;
        let mut s = String::with_capacity(96 * (bonds.len() + 2));
        let _ = writeln!(s, "{}", bonds.len());
        lattice(sim, &mut s);
        s.push_str("Properties=species:S:1:pos:R:3:grain_i:I:1:grain_j:I:1:distance_um:R:1:stretch_nm:R:1 ");
        self.header_keys(sim, frame, &mut s);
        s.push('\n');
        for &[i, j] in bonds {
            let (a, b) = (sim.pos[i as usize], sim.pos[j as usize]);
            let m = (a + b) / (2.0 * CM_PER_UM);
            let d = (b - a).norm();
            let _ = writeln!(
                s,
                "{BOND_SPECIES} {:.9} {:.9} {:.9} {i} {j} {:.9} {:.6}",
                m.x,
                m.y,
                m.z,
                d / CM_PER_UM,
                (d - 2.0 * r) / crate::material::CM_PER_NM
            );
        }
        s
    }
}

/// Type name of the grains in the files: a chemical symbol, which ASE requires (silicon
/// for the silicate grains; OVITO shows it as the particle type).
const SPECIES: &str = "Si";
/// Type name of the bond entries (a chemical symbol for ASE as well).
const BOND_SPECIES: &str = "X";

/// `Lattice` and `Origin` of a frame: the bounding box of the grain surfaces [µm].
fn lattice(sim: &Simulation, s: &mut String) {
    if let Some(b) = crate::observe::surface_bounding_box(&sim.pos, sim.material.radius) {
        let (lo, l) = (b.min / CM_PER_UM, b.size() / CM_PER_UM);
        let _ = write!(
            s,
            "Lattice=\"{} 0 0 0 {} 0 0 0 {}\" Origin=\"{} {} {}\" pbc=\"F F F\" ",
            l.x, l.y, l.z, lo.x, lo.y, lo.z
        );
    }
}

/// A wall name as a header key part (letters, digits and `_`).
fn key_name(name: &str) -> String {
    name.chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect()
}

/// Per grain, the bonds of `before` (sorted) missing from `now` (sorted): contacts broken
/// between two frames (a contact made and broken between them is not seen).
pub fn broken_per_grain(n: usize, before: &[[u32; 2]], now: &[[u32; 2]]) -> Vec<u32> {
    let mut broken = vec![0u32; n];
    let mut k = 0;
    for b in before {
        while k < now.len() && now[k] < *b {
            k += 1;
        }
        if k >= now.len() || now[k] != *b {
            broken[b[0] as usize] += 1;
            broken[b[1] as usize] += 1;
        }
    }
    broken
}

/// Appends `text` to `path` (created at `at == 0`, truncated to `at` bytes otherwise) and
/// syncs it; returns the new length [B].
fn append(path: &Path, text: &str, at: u64) -> Result<u64, RunError> {
    let mut f = OpenOptions::new()
        .create(true)
        .write(true)
        .truncate(at == 0)
        .open(path)
        .map_err(io(path))?;
    if at > 0 {
        f.set_len(at).map_err(io(path))?;
    }
    use std::io::Seek as _;
    f.seek(std::io::SeekFrom::Start(at)).map_err(io(path))?;
    f.write_all(text.as_bytes()).map_err(io(path))?;
    f.sync_data().map_err(io(path))?;
    Ok(at + text.len() as u64)
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RunError + '_ {
    move |source| RunError::Io {
        path: path.to_path_buf(),
        source,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bond_missing_from_the_next_frame_counts_as_broken_on_both_grains() {
        let before = [[0, 1], [0, 2], [1, 3], [2, 3]];
        let now = [[0, 2], [1, 2], [2, 3]];
        assert_eq!(broken_per_grain(4, &before, &now), vec![1, 2, 0, 1]);
        assert_eq!(broken_per_grain(4, &now, &now), vec![0; 4]);
        assert_eq!(broken_per_grain(4, &[], &now), vec![0; 4]);
    }
}
