//! Fits a box of plane walls around a sample (model.md §4.1, §4.6).
//!
//! Our wall surface is the plane itself (a grain touches when its centre is closer than
//! r), unlike the original slab of half-thickness r. A fitted plane therefore sits at the
//! outermost grain *surface* (centre ± r) plus a gap of `gap_radii`·r; the original's
//! p_w = surface ∓ 1.0001 r convention corresponds to gap_radii = 1e-4.

use nalgebra::Vector3;

use crate::engine::walls::{Wall, WallModifiers};
use crate::error::InputError;
use crate::material::Material;
use crate::observe::centre_bounding_box;

type V3 = Vector3<f64>;

/// Default gap between the outermost grain surface and a fitted wall, in radii (model.md §4.1: 1.0001 r − r).
pub const DEFAULT_GAP_RADII: f64 = 1e-4;

/// Index of the bottom plate (inward normal +y) in every fitted box.
pub const BOTTOM: usize = 0;
/// Index of the top plate (inward normal −y) in every fitted box.
pub const TOP: usize = 1;

/// A fitted box: walls[0] = bottom, walls[1] = top, then (optionally) the four side walls
/// −x, +x, −z, +z.
#[derive(Debug, Clone)]
pub struct BoxWalls {
    pub walls: Vec<Wall>,
    /// Interior edge lengths (distance between opposite wall planes) [cm].
    pub size: V3,
}

impl BoxWalls {
    /// Base area = interior x·z extent [cm²] (model.md §4.3: the lateral area between side-wall surfaces).
    pub fn base_area(&self) -> f64 {
        self.size.x * self.size.z
    }

    /// Box volume [cm³].
    pub fn volume(&self) -> f64 {
        self.size.x * self.size.y * self.size.z
    }

    pub fn has_side_walls(&self) -> bool {
        self.walls.len() == 6
    }
}

/// Fits the box: each wall plane at the outermost grain surface plus `gap_radii`·r.
/// Side walls (if `side_walls`) get `side` modifiers; top and bottom all modifiers 1.
pub fn fit_box(
    positions: &[V3],
    material: &Material,
    gap_radii: f64,
    side_walls: bool,
    side: WallModifiers,
) -> Result<BoxWalls, InputError> {
    let bb = centre_bounding_box(positions).ok_or_else(|| {
        InputError::invalid("sample", "the sample is empty: nothing to put into a box")
    })?;
    let off = material.radius * (1.0 + gap_radii);
    let lo = bb.min.add_scalar(-off);
    let hi = bb.max.add_scalar(off);
    let mut walls = vec![
        Wall::new("bottom", V3::new(0.0, lo.y, 0.0), V3::y())?,
        Wall::new("top", V3::new(0.0, hi.y, 0.0), -V3::y())?,
    ];
    if side_walls {
        for (name, p, n) in [
            ("left", V3::new(lo.x, 0.0, 0.0), V3::x()),
            ("right", V3::new(hi.x, 0.0, 0.0), -V3::x()),
            ("front", V3::new(0.0, 0.0, lo.z), V3::z()),
            ("back", V3::new(0.0, 0.0, hi.z), -V3::z()),
        ] {
            let mut w = Wall::new(name, p, n)?;
            w.modifiers = side;
            walls.push(w);
        }
    }
    Ok(BoxWalls {
        walls,
        size: hi - lo,
    })
}

/// Interior edge lengths of the box formed by `walls` in the layout of [`fit_box`] [cm]
/// (x and z from the side walls if present, else `lateral`).
pub fn interior(walls: &[Wall], lateral: (f64, f64)) -> V3 {
    let h = walls[TOP].position.y - walls[BOTTOM].position.y;
    if walls.len() == 6 {
        V3::new(
            walls[3].position.x - walls[2].position.x,
            h,
            walls[5].position.z - walls[4].position.z,
        )
    } else {
        V3::new(lateral.0, h, lateral.1)
    }
}

/// Box filling factor φ_box = N V_p / V_box ([P] Eq. 1 with V = the box interior).
pub fn phi_box(n: usize, material: &Material, size: &V3) -> f64 {
    let v = size.x * size.y * size.z;
    if v > 0.0 {
        n as f64 * material.grain_volume() / v
    } else {
        0.0
    }
}
