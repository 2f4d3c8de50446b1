//! Strength extraction: block-averaged plate forces, the peak of the smoothed curve with
//! its displacement, the top/bottom spread, and where the sample ruptured (model.md §7.2
//! step 5, §10.12).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::generate::fragment_labels;
use crate::sample::Sample;

type V3 = Vector3<f64>;

/// Which plate's curve defines the strength (model.md §10.12).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PlateChoice {
    /// The mean of the top and bottom curves (default: cancels the inertial part m·a of
    /// the sample, which loads the two plates with opposite signs).
    #[default]
    Mean,
    Top,
    Bottom,
}

/// Non-overlapping block average of a per-step signal (model.md §7.3 step 5 form).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct BlockMean {
    sum: Vec<f64>,
    n: u64,
}

impl BlockMean {
    pub fn new(channels: usize) -> Self {
        Self {
            sum: vec![0.0; channels],
            n: 0,
        }
    }

    pub fn add(&mut self, v: &[f64]) {
        for (s, x) in self.sum.iter_mut().zip(v) {
            *s += x;
        }
        self.n += 1;
    }

    pub fn count(&self) -> u64 {
        self.n
    }

    /// The means since the last take, and a reset.
    pub fn take(&mut self) -> Vec<f64> {
        let n = self.n.max(1) as f64;
        let out = self.sum.iter().map(|s| s / n).collect();
        self.sum.iter_mut().for_each(|s| *s = 0.0);
        self.n = 0;
        out
    }
}

/// Centred moving average of y over a window of width `width` in x (x ascending; width ≤ 0
/// returns y unchanged). O(n) with a sliding window.
pub fn smooth(x: &[f64], y: &[f64], width: f64) -> Vec<f64> {
    let n = x.len().min(y.len());
    if width <= 0.0 || n == 0 {
        return y[..n].to_vec();
    }
    let h = 0.5 * width;
    let (mut lo, mut hi, mut sum) = (0usize, 0usize, 0.0f64);
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        while hi < n && x[hi] <= x[i] + h {
            sum += y[hi];
            hi += 1;
        }
        while x[lo] < x[i] - h {
            sum -= y[lo];
            lo += 1;
        }
        out.push(sum / (hi - lo) as f64);
    }
    out
}

/// A curve maximum.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    pub value: f64,
    /// x at the maximum.
    pub at: f64,
    pub index: usize,
}

/// Maximum of y (first one on ties; NaN skipped).
pub fn peak(x: &[f64], y: &[f64]) -> Option<Peak> {
    let mut best: Option<Peak> = None;
    for (i, (&xi, &yi)) in x.iter().zip(y).enumerate() {
        if yi.is_finite() && best.is_none_or(|b| yi > b.value) {
            best = Some(Peak {
                value: yi,
                at: xi,
                index: i,
            });
        }
    }
    best
}

/// Strength of one run from the plate curves (all in Pa, x in µm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Strength {
    /// Peak of the smoothed curve of the chosen plate(s) [Pa].
    pub strength: f64,
    /// Displacement at that peak [µm].
    pub at: f64,
    /// Peaks of the smoothed top and bottom curves [Pa].
    pub top: f64,
    pub bottom: f64,
    /// |top − bottom| / mean of the two peaks (0 when both vanish).
    pub spread_rel: f64,
    /// Peak of the unsmoothed curve of the chosen plate(s) [Pa].
    pub raw: f64,
    /// Whether the peak is the last point (the curve may still rise: pull further).
    pub at_end: bool,
}

/// Extracts the strength: smooth each curve over `width` µm of displacement, take maxima.
pub fn extract(
    x: &[f64],
    top: &[f64],
    bottom: &[f64],
    width: f64,
    choice: PlateChoice,
) -> Option<Strength> {
    let mean: Vec<f64> = top.iter().zip(bottom).map(|(a, b)| 0.5 * (a + b)).collect();
    let chosen: Vec<f64> = match choice {
        PlateChoice::Mean => mean,
        PlateChoice::Top => top.to_vec(),
        PlateChoice::Bottom => bottom.to_vec(),
    };
    let s = smooth(x, &chosen, width);
    let p = peak(x, &s)?;
    let pt = peak(x, &smooth(x, top, width))?.value;
    let pb = peak(x, &smooth(x, bottom, width))?.value;
    let m = 0.5 * (pt + pb);
    Some(Strength {
        strength: p.value,
        at: p.at,
        top: pt,
        bottom: pb,
        spread_rel: if m.abs() > 0.0 {
            (pt - pb).abs() / m.abs()
        } else {
            0.0
        },
        raw: peak(x, &chosen)?.value,
        at_end: p.index + 1 == x.len(),
    })
}

/// Where the sample came apart (heights relative to the plates at the start of the pull).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Rupture {
    /// Start bonds that broke at some time, per r/2-thick layer from the bottom plate.
    pub broken_histogram: Vec<usize>,
    /// Whether no connected path links the grains at the top plate to those at the bottom.
    pub separated: bool,
    /// Height of the rupture above the bottom plate as a fraction of the gap at the start
    /// of the pull (0 = bottom plate, 1 = top plate).
    pub height_fraction: f64,
    /// Distance of the rupture from the nearer plate at the start of the pull [cm].
    pub plate_distance: f64,
    /// Bonds of the start of the pull that cross the separation (or, if not separated,
    /// the bonds broken in the 1.5 r-thick layer where most broke).
    pub crossing_bonds: usize,
    /// Σ |n_y| of those bonds (their projection on the pull axis at the start).
    pub crossing_projection: f64,
    /// Rupture within `plate_zone` of a plate: the glue was too weak (model.md §4.5).
    pub at_plate: bool,
}

/// Locates the rupture. `start` is the sample at the start of the pull (positions and
/// contacts), `ever_broken` flags its contacts that were missing at some check, `end` the final state (same grains); `bottom0`/`top0` the plate heights at
/// the start, `bottom1`/`top1` at the end [cm]; `touch` is the centre distance at which a
/// grain counts as attached to a plate; `plate_zone` the distance below which the
/// rupture counts as at the plate [cm].
#[allow(clippy::too_many_arguments)]
pub fn locate_rupture(
    start: &Sample,
    ever_broken: &[bool],
    end: &Sample,
    radius: f64,
    bottom0: f64,
    top0: f64,
    bottom1: f64,
    top1: f64,
    touch: f64,
    plate_zone: f64,
) -> Rupture {
    let labels = fragment_labels(end, radius);
    let n = end.len();
    let mut at_top = vec![false; n];
    let mut at_bot = vec![false; n];
    for (k, p) in end.positions.iter().enumerate() {
        if top1 - p.y < touch {
            at_top[labels[k] as usize] = true;
        }
        if p.y - bottom1 < touch {
            at_bot[labels[k] as usize] = true;
        }
    }
    let separated = (0..n).all(|l| !(at_top[l] && at_bot[l]))
        && at_top.iter().any(|&b| b)
        && at_bot.iter().any(|&b| b);
    let gap = (top0 - bottom0).max(f64::MIN_POSITIVE);
    let mid = |c: &crate::sample::ContactState| {
        0.5 * (start.positions[c.i as usize].y + start.positions[c.j as usize].y)
    };
    let proj = |c: &crate::sample::ContactState| {
        let d: V3 = start.positions[c.i as usize] - start.positions[c.j as usize];
        (d.y / d.norm()).abs()
    };
    let bins = ((gap / (0.5 * radius)).ceil() as usize).max(1);
    let bin =
        |y: f64| (((y - bottom0) / gap * bins as f64).floor().max(0.0) as usize).min(bins - 1);
    let mut count = vec![0usize; bins];
    start
        .contacts
        .iter()
        .zip(ever_broken)
        .filter(|(_, b)| **b)
        .for_each(|(c, _)| count[bin(mid(c))] += 1);
    let (heights, projection): (Vec<f64>, f64) = if separated {
        // Bonds whose ends went with the top plate and with the rest: the crack surface.
        let top_side = |k: u32| at_top[labels[k as usize] as usize];
        let crossing: Vec<_> = start
            .contacts
            .iter()
            .filter(|c| top_side(c.i) != top_side(c.j))
            .collect();
        (
            crossing.iter().map(|c| mid(c)).collect(),
            crossing.iter().map(|c| proj(c)).sum(),
        )
    } else {
        // Not (yet) apart: the 2r-thick layer where most start bonds broke (at any time:
        // halves that snap back re-form contacts).
        let broken: Vec<_> = start
            .contacts
            .iter()
            .zip(ever_broken)
            .filter(|(_, b)| **b)
            .map(|(c, _)| c)
            .collect();
        // Bins of r/2; the layer is the fullest bin and its two neighbours (1.5 r thick).
        let layer = |b: usize| {
            count[b.saturating_sub(1)..(b + 2).min(bins)]
                .iter()
                .sum::<usize>()
        };
        let best = (0..bins)
            .max_by_key(|&b| (layer(b), std::cmp::Reverse(b)))
            .unwrap_or(0);
        let sel: Vec<_> = broken
            .into_iter()
            .filter(|c| bin(mid(c)).abs_diff(best) <= 1)
            .collect();
        (
            sel.iter().map(|c| mid(c)).collect(),
            sel.iter().map(|c| proj(c)).sum(),
        )
    };
    let h = if heights.is_empty() {
        f64::NAN
    } else {
        heights.iter().sum::<f64>() / heights.len() as f64
    };
    let plate_distance = (h - bottom0).min(top0 - h);
    Rupture {
        broken_histogram: count,
        separated,
        height_fraction: (h - bottom0) / gap,
        plate_distance,
        crossing_bonds: heights.len(),
        crossing_projection: projection,
        at_plate: plate_distance.is_finite() && plate_distance < plate_zone,
    }
}

/// Marks the contacts of `start` that are absent from `now`.
pub fn mark_broken(start: &Sample, now: &Sample, ever: &mut [bool]) {
    let alive: rustc_hash::FxHashSet<(u32, u32)> =
        now.contacts.iter().map(|c| (c.i, c.j)).collect();
    for (c, e) in start.contacts.iter().zip(ever.iter_mut()) {
        if !alive.contains(&(c.i, c.j)) {
            *e = true;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smoothing_and_peak() {
        let x: Vec<f64> = (0..11).map(|i| i as f64).collect();
        let y = vec![0.0, 1.0, 2.0, 3.0, 4.0, 9.0, 4.0, 3.0, 2.0, 1.0, 0.0];
        let s = smooth(&x, &y, 2.0);
        assert!((s[5] - 17.0 / 3.0).abs() < 1e-12);
        let p = peak(&x, &s).unwrap();
        assert_eq!(p.at, 5.0);
        let st = extract(&x, &y, &y, 0.0, PlateChoice::Mean).unwrap();
        assert_eq!(st.strength, 9.0);
        assert_eq!(st.spread_rel, 0.0);
        assert!(!st.at_end);
    }
}
