//! Compression test for Σ(φ) (Seizinger et al. 2012 procedure; model.md §7.4): the cake
//! in a 6-wall box, only the top wall moving down at constant speed; Σ(φ) = top-wall
//! pressure along the loading curve, φ = φ_box.

use std::collections::BTreeMap;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::strength::BlockMean;
use super::{Cx, Driver, Outcome, positive, um};
use crate::engine::Simulation;
use crate::engine::box_walls::{self, BOTTOM, TOP};
use crate::engine::walls::WallModifiers;
use crate::error::{InputError, RunError};
use crate::output::Series;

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
    /// Stop once φ_box reaches this (or the box height falls below 4 r, model.md §8.5).
    pub phi_stop: f64,
    /// Side-wall rolling and sliding modifiers (model.md §4.6: 0.001) and compression.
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

/// One block of the loading curve.
struct Block {
    phi: f64,
    top_pa: f64,
    bottom_pa: f64,
}

/// The top wall moving down at constant speed until φ_box ≥ `phi_stop` or the box height
/// falls below 4 r (model.md §8.5), with block averages of the wall pressures.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct CompressPhase {
    /// Interior x and z extent when there are no side walls [cm].
    lateral: (f64, f64),
    phi_stop: f64,
    window: u64,
    block: BlockMean,
    steps: u64,
    done: bool,
}

impl CompressPhase {
    /// Starts the top wall at `speed` [cm s⁻¹] downwards.
    fn start(
        sim: &mut Simulation,
        lateral: (f64, f64),
        speed: f64,
        phi_stop: f64,
        window: u64,
    ) -> Self {
        sim.walls[TOP].velocity = V3::new(0.0, -speed, 0.0);
        Self {
            lateral,
            phi_stop,
            window,
            block: BlockMean::new(3),
            steps: 0,
            done: false,
        }
    }

    /// One step; hands back a block when one of `window` steps (or the last) ends.
    fn step(&mut self, sim: &mut Simulation) -> Result<Option<Block>, RunError> {
        sim.step()?;
        self.steps += 1;
        let area = self.lateral.0 * self.lateral.1;
        let size = box_walls::interior(&sim.walls, self.lateral);
        let phi = box_walls::phi_box(sim.len(), &sim.material, &size);
        // Σ = compressive normal force on the top wall / base area (model.md §7.4).
        self.block.add(&[
            phi,
            sim.walls[TOP].normal_pressure_pa(area),
            sim.walls[BOTTOM].normal_pressure_pa(area),
        ]);
        self.done = phi >= self.phi_stop || size.y < 4.0 * sim.material.radius;
        let block = if self.block.count() == self.window || self.done {
            let v = self.block.take();
            // φ at the block's end (it changes by < 1e-4 within a block); pressures averaged.
            Some(Block {
                phi,
                top_pa: v[1],
                bottom_pa: v[2],
            })
        } else {
            None
        };
        if self.done {
            sim.walls[TOP].velocity = V3::zeros();
        }
        Ok(block)
    }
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

/// The compression test (model.md §7.4) as a resumable driver.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Compression {
    p: CompressionParams,
    phi0: f64,
    area: f64,
    h0: f64,
    top0: f64,
    estimate: u64,
    compress: CompressPhase,
    series: Series,
    /// The loading curve kept ascending in φ: φ, top pressure [Pa], n_c.
    phis: Vec<f64>,
    tops: Vec<f64>,
    ncs: Vec<f64>,
    /// φ values still to save a sample at (ascending), and the files written.
    saves: Vec<f64>,
    saved: Vec<String>,
}

impl Compression {
    /// Fits the 6-wall box around `sim`'s sample (no walls yet) and starts the top wall.
    pub fn new(sim: &mut Simulation, p: &CompressionParams) -> Result<Self, RunError> {
        let side = WallModifiers {
            compression: p.side_compression,
            rolling: p.side_rolling,
            sliding: p.side_sliding,
            twisting: 1.0,
        };
        let bx = box_walls::fit_box(&sim.pos, &sim.material, p.gap_radii, true, side)?;
        let phi0 = box_walls::phi_box(sim.len(), &sim.material, &bx.size);
        let lateral = (bx.size.x, bx.size.z);
        let h0 = bx.size.y;
        let top0 = bx.walls[TOP].position.y;
        sim.set_walls(bx.walls.clone())?;
        let estimate =
            ((h0 - h0 * phi0 / p.phi_stop).max(0.0) / (p.wall_speed_cm_s * sim.dt)) as u64;
        let mut saves = p.save_at_phi.clone();
        saves.sort_by(f64::total_cmp);
        Ok(Self {
            phi0,
            area: bx.base_area(),
            h0,
            top0,
            estimate,
            compress: CompressPhase::start(
                sim,
                lateral,
                p.wall_speed_cm_s,
                p.phi_stop,
                p.window_steps,
            ),
            series: Series::new(&[
                "time_s",
                "displacement_um",
                "height_um",
                "phi_box",
                "pressure_top_Pa",
                "pressure_bottom_Pa",
                "n_c",
            ]),
            phis: Vec::new(),
            tops: Vec::new(),
            ncs: Vec::new(),
            saves,
            saved: Vec::new(),
            p: p.clone(),
        })
    }

    fn on_block(&mut self, sim: &Simulation, b: Block, cx: &Cx) -> Result<(), RunError> {
        let nc = sim.coordination_number();
        let h = sim.walls[TOP].position.y - sim.walls[BOTTOM].position.y;
        self.series.push(vec![
            sim.time,
            um(self.top0 - sim.walls[TOP].position.y),
            um(h),
            b.phi,
            b.top_pa,
            b.bottom_pa,
            nc,
        ]);
        // Keep the curve ascending in φ for the resampling.
        if self.phis.last().is_none_or(|&l| b.phi > l) {
            self.phis.push(b.phi);
            self.tops.push(b.top_pa);
            self.ncs.push(nc);
        }
        while let Some(&target) = self.saves.first() {
            if b.phi < target {
                break;
            }
            self.saves.remove(0);
            let name = format!("sample_phi{target:.2}.dcs");
            let s = sim.to_sample(crate::sample::Provenance {
                generator: "compaction".into(),
                seed: cx.seed,
                params: serde_json::json!({ "phi_box": b.phi, "wall_speed_cm_s": self.p.wall_speed_cm_s }),
                software: crate::sample::Provenance::this_software(),
            });
            crate::io::sample_file::write_sample(&cx.out.join(&name), &s)?;
            self.saved.push(name);
        }
        Ok(())
    }
}

impl Driver for Compression {
    fn advance(&mut self, sim: &mut Simulation, cx: &Cx) -> Result<bool, RunError> {
        if self.compress.done {
            return Ok(false);
        }
        if let Some(b) = self.compress.step(sim)? {
            self.on_block(sim, b, cx)?;
        }
        Ok(true)
    }

    fn estimate(&self) -> u64 {
        self.estimate.max(self.compress.steps)
    }

    fn finish(self, sim: &Simulation, cx: &Cx) -> Result<Outcome, RunError> {
        let p = &self.p;
        let mut table = Series::new(&["phi", "strength_Pa", "n_c", "sigma_sph_Pa"]);
        let mut at = BTreeMap::new();
        let mut nc_at = BTreeMap::new();
        for &g in &p.phi_grid {
            let v = interp(&self.phis, &self.tops, g);
            let nc = interp(&self.phis, &self.ncs, g);
            table.push(vec![g, v, nc, sigma_sph_pa(g)]);
            if v.is_finite() {
                at.insert(phi_key(g), serde_json::json!(v));
                nc_at.insert(phi_key(g), serde_json::json!(nc));
            }
        }
        let mut s = cx.base_summary(sim, sim.steps);
        s.set("experiment", "compression");
        s.set(
            "compressive_strength_Pa_at",
            serde_json::Value::Object(at.into_iter().collect()),
        );
        s.set(
            "coordination_number_at",
            serde_json::Value::Object(nc_at.into_iter().collect()),
        );
        s.set("filling_factor_initial", self.phi0);
        s.set(
            "filling_factor_final",
            self.phis.last().copied().unwrap_or(self.phi0),
        );
        s.set(
            "final_pressure_Pa",
            self.tops.last().copied().unwrap_or(0.0),
        );
        s.set(
            "base_area_um2",
            self.area / (crate::material::CM_PER_UM * crate::material::CM_PER_UM),
        );
        s.set("initial_height_um", um(self.h0));
        s.set(
            "final_height_um",
            um(sim.walls[TOP].position.y - sim.walls[BOTTOM].position.y),
        );
        s.set("wall_speed_cm_s", p.wall_speed_cm_s);
        s.set("samples_saved", self.saved);
        let comment = format!(
            "dustcal compression '{}': Σ(φ) resampled on the φ grid; phi [-] = φ_box, strength_Pa = top-wall pressure [Pa], n_c [-], sigma_sph_Pa = Güttler et al. 2009 reference [Pa]",
            cx.name
        );
        Ok(Outcome {
            summary: s,
            series: self.series,
            tables: vec![("compression_table.csv".into(), table, comment)],
        })
    }
}
