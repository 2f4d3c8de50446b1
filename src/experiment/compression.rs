//! Compression test for Σ(φ) (Seizinger et al. 2012 procedure; md-model §7.4): the cake
//! in a 6-wall box, only the top wall moving down at constant speed; Σ(φ) = top-wall
//! pressure along the loading curve, φ = φ_box. Also static compaction of a sample to a
//! target φ ([P] §3.1; md-model §6.4 uniaxial variant), used for SC cakes.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::box_walls::{self, BOTTOM, TOP};
use super::strength::BlockMean;
use super::{Outcome, positive, um};
use crate::engine::Simulation;
use crate::error::{InputError, RunError};
use crate::output::{Series, Summary};
use crate::scene::Scene;
use crate::walls::WallModifiers;

type V3 = Vector3<f64>;

/// Σ_SPH(φ) = 13 kPa ((φ₂−φ₁)/(φ₂−φ) − 1)^{0.58 ln 10}, φ₁ = 0.12, φ₂ = 0.58 ([P] §5.3, Güttler et al. 2009) [Pa].
pub fn sigma_sph_pa(phi: f64) -> f64 {
    let (p1, p2) = (0.12, 0.58);
    if phi <= p1 || phi >= p2 {
        return f64::NAN;
    }
    13.0e3 * ((p2 - p1) / (p2 - phi) - 1.0).powf(0.58 * std::f64::consts::LN_10)
}

fn default_grid() -> Vec<f64> {
    vec![0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55]
}

/// `[experiment] kind = "compression"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CompressionParams {
    /// Top-wall speed [cm s⁻¹] ([P] §3.1: about 1 for static compaction).
    pub wall_speed_cm_s: f64,
    /// Stop once φ_box reaches this (or the box height falls below 4 r, md-model §8.5).
    pub phi_stop: f64,
    /// Side-wall rolling and sliding modifiers (md-model §4.6: 0.001) and compression.
    pub side_rolling: f64,
    pub side_sliding: f64,
    pub side_compression: f64,
    pub gap_radii: f64,
    /// Steps per block average of the wall pressures (one series row per block).
    pub window_steps: u64,
    /// φ values of the resampled table and of the summary map.
    pub phi_grid: Vec<f64>,
    /// Write the sample (`sample_phi0.30.dcs`) when φ_box first reaches each of these.
    pub save_at_phi: Vec<f64>,
}

impl Default for CompressionParams {
    fn default() -> Self {
        Self {
            wall_speed_cm_s: 1.0,
            phi_stop: 0.5,
            side_rolling: 0.001,
            side_sliding: 0.001,
            side_compression: 1.0,
            gap_radii: box_walls::DEFAULT_GAP_RADII,
            window_steps: 100,
            phi_grid: default_grid(),
            save_at_phi: Vec::new(),
        }
    }
}

impl CompressionParams {
    pub fn validate(&self) -> Result<(), InputError> {
        positive(
            "experiment.wall_speed_cm_s",
            self.wall_speed_cm_s,
            "give the top-wall speed in cm/s (paper: 1)",
        )?;
        if !(self.phi_stop > 0.0 && self.phi_stop < 0.74) {
            return Err(InputError::invalid(
                "experiment.phi_stop",
                "must lie in (0, 0.74)",
            ));
        }
        if self.window_steps == 0 {
            return Err(InputError::invalid(
                "experiment.window_steps",
                "must be at least 1 step",
            ));
        }
        for (k, v) in [
            ("side_rolling", self.side_rolling),
            ("side_sliding", self.side_sliding),
            ("side_compression", self.side_compression),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(InputError::invalid(
                    format!("experiment.{k}"),
                    "must be a non-negative modifier",
                ));
            }
        }
        Ok(())
    }
}

/// `[experiment.precompact]`: static compaction before a tensile or shear test.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Precompact {
    /// φ_box to reach.
    pub target_phi: f64,
    pub wall_speed_cm_s: f64,
    pub side_rolling: f64,
    pub side_sliding: f64,
    /// Steps with the walls held still at the target before they are removed.
    pub hold_steps: u64,
    pub gap_radii: f64,
}

impl Default for Precompact {
    fn default() -> Self {
        Self {
            target_phi: 0.3,
            wall_speed_cm_s: 1.0,
            side_rolling: 0.001,
            side_sliding: 0.001,
            hold_steps: 0,
            gap_radii: box_walls::DEFAULT_GAP_RADII,
        }
    }
}

impl Precompact {
    pub fn validate(&self) -> Result<(), InputError> {
        positive(
            "experiment.precompact.wall_speed_cm_s",
            self.wall_speed_cm_s,
            "give the compaction speed in cm/s (paper: 1)",
        )?;
        if !(self.target_phi > 0.0 && self.target_phi < 0.74) {
            return Err(InputError::invalid(
                "experiment.precompact.target_phi",
                "must lie in (0, 0.74)",
            ));
        }
        Ok(())
    }
}

/// What a compaction reached.
#[derive(Debug, Clone, Copy)]
pub struct CompactInfo {
    pub phi_start: f64,
    pub phi_reached: f64,
    pub steps: u64,
    pub pressure_pa: f64,
    pub wall_seconds: f64,
}

impl CompactInfo {
    pub fn record(&self, s: &mut Summary) {
        s.set("precompact_phi_box_start", self.phi_start);
        s.set("precompact_phi_box_reached", self.phi_reached);
        s.set("precompact_steps", self.steps);
        s.set("precompact_final_pressure_Pa", self.pressure_pa);
        s.set("precompact_wall_seconds", self.wall_seconds);
    }
}

/// One block of the loading curve.
struct Block {
    phi: f64,
    top_pa: f64,
    bottom_pa: f64,
}

/// Moves the top wall down at `speed` until φ_box ≥ `phi_stop` or the height < 4 r;
/// `on_block` gets every block of `window` steps. Returns the steps taken.
fn compress_loop(
    sim: &mut Simulation,
    lateral: (f64, f64),
    speed: f64,
    phi_stop: f64,
    window: u64,
    pb: &indicatif::ProgressBar,
    mut on_block: impl FnMut(&Simulation, Block) -> Result<(), RunError>,
) -> Result<u64, RunError> {
    let m = sim.material.clone();
    let n = sim.len();
    let area = lateral.0 * lateral.1;
    sim.walls[TOP].velocity = V3::new(0.0, -speed, 0.0);
    let mut block = BlockMean::new(3);
    let mut steps = 0u64;
    loop {
        sim.step()?;
        steps += 1;
        let size = box_walls::interior(&sim.walls, lateral);
        let phi = box_walls::phi_box(n, &m, &size);
        // Σ = compressive normal force on the top wall / base area (md-model §7.4).
        block.add(&[
            phi,
            sim.walls[TOP].normal_pressure_pa(area),
            sim.walls[BOTTOM].normal_pressure_pa(area),
        ]);
        let done = phi >= phi_stop || size.y < 4.0 * m.radius;
        if block.count() == window || done {
            let v = block.take();
            // φ at the block's end (it changes by < 1e-4 within a block); pressures averaged.
            on_block(
                sim,
                Block {
                    phi,
                    top_pa: v[1],
                    bottom_pa: v[2],
                },
            )?;
            pb.set_position(steps);
        }
        if done {
            break;
        }
    }
    sim.walls[TOP].velocity = V3::zeros();
    Ok(steps)
}

/// Static compaction (md-model §6.4, uniaxial): fits a 6-wall box, moves the top wall
/// down to `target_phi`, holds, then removes the walls. The sample stays in `sim`.
pub fn compact(sim: &mut Simulation, p: &Precompact, quiet: bool) -> Result<CompactInfo, RunError> {
    let t0 = Instant::now();
    let m = sim.material.clone();
    let side = WallModifiers {
        compression: 1.0,
        rolling: p.side_rolling,
        sliding: p.side_sliding,
        twisting: 1.0,
    };
    let bx = box_walls::fit_box(&sim.pos, &m, p.gap_radii, true, side)?;
    let phi_start = box_walls::phi_box(sim.len(), &m, &bx.size);
    let lateral = (bx.size.x, bx.size.z);
    sim.set_walls(bx.walls)?;
    let h_end = bx.size.y * phi_start / p.target_phi;
    let est = ((bx.size.y - h_end).max(0.0) / (p.wall_speed_cm_s * sim.dt)) as u64;
    let pb = crate::run::progress_bar(est, "compaction", quiet);
    let mut last = (phi_start, 0.0);
    let steps = compress_loop(
        sim,
        lateral,
        p.wall_speed_cm_s,
        p.target_phi,
        100,
        &pb,
        |_, b| {
            last = (b.phi, b.top_pa);
            Ok(())
        },
    )?;
    for _ in 0..p.hold_steps {
        sim.step()?;
    }
    pb.finish_and_clear();
    sim.set_walls(Vec::new())?;
    Ok(CompactInfo {
        phi_start,
        phi_reached: last.0,
        steps: steps + p.hold_steps,
        pressure_pa: last.1,
        wall_seconds: t0.elapsed().as_secs_f64(),
    })
}

/// Linear interpolation of y(x) at `at` on an ascending-in-x curve (NaN outside).
fn interp(x: &[f64], y: &[f64], at: f64) -> f64 {
    let n = x.len();
    if n == 0 || at < x[0] || at > x[n - 1] {
        return f64::NAN;
    }
    let k = x.partition_point(|&v| v < at);
    if k == 0 {
        return y[0];
    }
    let (x0, x1, y0, y1) = (x[k - 1], x[k], y[k - 1], y[k]);
    if x1 > x0 {
        y0 + (y1 - y0) * (at - x0) / (x1 - x0)
    } else {
        y1
    }
}

/// Key of a φ grid value in summary maps: "0.2", "0.25".
pub fn phi_key(phi: f64) -> String {
    format!("{}", (phi * 1000.0).round() / 1000.0)
}

/// Runs the compression test on `sim` (its current sample, no walls).
pub fn run(
    scene: &Scene,
    sim: &mut Simulation,
    p: &CompressionParams,
    out: &Path,
    quiet: bool,
) -> Result<Outcome, RunError> {
    let t0 = Instant::now();
    let m = sim.material.clone();
    let side = WallModifiers {
        compression: p.side_compression,
        rolling: p.side_rolling,
        sliding: p.side_sliding,
        twisting: 1.0,
    };
    let bx = box_walls::fit_box(&sim.pos, &m, p.gap_radii, true, side)?;
    let phi0 = box_walls::phi_box(sim.len(), &m, &bx.size);
    let lateral = (bx.size.x, bx.size.z);
    let area = bx.base_area();
    let h0 = bx.size.y;
    sim.set_walls(bx.walls.clone())?;
    let est = ((h0 - h0 * phi0 / p.phi_stop).max(0.0) / (p.wall_speed_cm_s * sim.dt)) as u64;
    let pb = crate::run::progress_bar(est, &scene.scene.name, quiet);
    let mut series = Series::new(&[
        "time_s",
        "displacement_um",
        "height_um",
        "phi_box",
        "pressure_top_Pa",
        "pressure_bottom_Pa",
        "n_c",
    ]);
    let (mut phis, mut tops, mut ncs) = (Vec::new(), Vec::new(), Vec::new());
    let mut saves: Vec<f64> = p.save_at_phi.clone();
    saves.sort_by(f64::total_cmp);
    let mut saved = Vec::new();
    let top0 = bx.walls[TOP].position.y;
    compress_loop(
        sim,
        lateral,
        p.wall_speed_cm_s,
        p.phi_stop,
        p.window_steps,
        &pb,
        |sim, b| {
            let nc = sim.coordination_number();
            let h = sim.walls[TOP].position.y - sim.walls[BOTTOM].position.y;
            series.push(vec![
                sim.time,
                um(top0 - sim.walls[TOP].position.y),
                um(h),
                b.phi,
                b.top_pa,
                b.bottom_pa,
                nc,
            ]);
            // Keep the curve ascending in φ for the resampling.
            if phis.last().is_none_or(|&l| b.phi > l) {
                phis.push(b.phi);
                tops.push(b.top_pa);
                ncs.push(nc);
            }
            while let Some(&target) = saves.first() {
                if b.phi < target {
                    break;
                }
                saves.remove(0);
                let name = format!("sample_phi{target:.2}.dcs");
                let s = sim.to_sample(crate::sample::Provenance { generator: "compaction".into(), seed: scene.scene.seed, params: serde_json::json!({ "phi_box": b.phi, "wall_speed_cm_s": p.wall_speed_cm_s }), software: format!("dustcal {}", env!("CARGO_PKG_VERSION")) });
                crate::io::sample_file::write_sample(&out.join(&name), &s)?;
                saved.push(name);
            }
            Ok(())
        },
    )?;
    pb.finish_and_clear();
    let mut table = Series::new(&["phi", "strength_Pa", "n_c", "sigma_sph_Pa"]);
    let mut at = BTreeMap::new();
    let mut nc_at = BTreeMap::new();
    for &g in &p.phi_grid {
        let v = interp(&phis, &tops, g);
        let nc = interp(&phis, &ncs, g);
        table.push(vec![g, v, nc, sigma_sph_pa(g)]);
        if v.is_finite() {
            at.insert(phi_key(g), serde_json::json!(v));
            nc_at.insert(phi_key(g), serde_json::json!(nc));
        }
    }
    let wall = t0.elapsed().as_secs_f64();
    let mut s = crate::run::base_summary(scene, sim, sim.steps, wall);
    s.set("experiment", "compression");
    s.set(
        "compressive_strength_Pa_at",
        serde_json::Value::Object(at.into_iter().collect()),
    );
    s.set(
        "coordination_number_at",
        serde_json::Value::Object(nc_at.into_iter().collect()),
    );
    s.set("filling_factor_initial", phi0);
    s.set("filling_factor_final", phis.last().copied().unwrap_or(phi0));
    s.set("final_pressure_Pa", tops.last().copied().unwrap_or(0.0));
    s.set(
        "base_area_um2",
        area / (crate::material::CM_PER_UM * crate::material::CM_PER_UM),
    );
    s.set("initial_height_um", um(h0));
    s.set(
        "final_height_um",
        um(sim.walls[TOP].position.y - sim.walls[BOTTOM].position.y),
    );
    s.set("wall_speed_cm_s", p.wall_speed_cm_s);
    s.set("samples_saved", saved);
    let comment = format!(
        "dustcal compression '{}': Σ(φ) resampled on the φ grid; phi [-] = φ_box, strength_Pa = top-wall pressure [Pa], n_c [-], sigma_sph_Pa = Güttler et al. 2009 reference [Pa]",
        scene.scene.name
    );
    Ok(Outcome {
        summary: s,
        series,
        tables: vec![("compression_table.csv".into(), table, comment)],
    })
}
