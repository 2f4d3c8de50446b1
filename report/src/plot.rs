//! Figures as data: a [`Figure`] holds panels of named series; [`Figure::render`] draws it
//! with plotters into an SVG and a PNG and writes the numbers behind it as a CSV. Text is
//! drawn with DejaVu Sans embedded in the binary (no system fonts are read).

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::coord::types::RangedCoordf64;
use plotters::element::{Drawable, PointCollection};
use plotters::prelude::*;
use plotters_backend::{BackendCoord, DrawingErrorKind};

use crate::error::ReportError;

/// Pixel size of one panel (the PNG is drawn at this size; the SVG has the same layout).
const PANEL_W: u32 = 900;
/// Width of the legend column at the right of every panel (legends never cover data).
const LEGEND_W: u32 = 260;
const PANEL_H: u32 = 460;
/// Height of the figure's title band and of its provenance footer (pixels).
const TITLE_H: u32 = 34;
/// Height of one line of the provenance footer.
const FOOTER_LINE_H: u32 = 16;
/// The family name the embedded font is registered under.
const FONT: &str = "sans-serif";

/// Colour-blind-safe palette (Okabe & Ito 2008), cycled by series index.
const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 0, 0),
    RGBColor(240, 228, 66),
];

/// One axis: its label (quantity and unit), scale and optional fixed range.
#[derive(Debug, Clone)]
pub struct Axis {
    pub label: String,
    pub log: bool,
    /// Fixed range; `None` fits the data with a margin.
    pub range: Option<(f64, f64)>,
}

impl Axis {
    pub fn linear(label: impl Into<String>) -> Self {
        Self {
            label: label.into(),
            log: false,
            range: None,
        }
    }
    pub fn log(label: impl Into<String>) -> Self {
        Self {
            label: label.into(),
            log: true,
            range: None,
        }
    }
    pub fn with_range(mut self, lo: f64, hi: f64) -> Self {
        self.range = Some((lo, hi));
        self
    }
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// Markers, with vertical error bars where `y_err` is given.
    Points,
    /// Markers joined by a line (measured curves with few points).
    PointsLine,
    /// A solid line (a curve: time series, a fit).
    Line,
    /// A dashed line (a published law or reference curve).
    Dashed,
    /// A dotted line (a second kind of reference).
    Dotted,
    /// Bars from the axis floor to y, at x positions (categories).
    Bars,
    /// Small dots coloured by the series' `z` (a field over particle positions), with a
    /// colour bar in the legend column.
    Field,
    /// Filled circles of radius `r` in data units of the x axis (grains in a slab: draw
    /// them on a panel with an equal aspect ratio), in the series' colour with a dark rim.
    Disks,
}

/// Marker shapes, for series that must be told apart without colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Marker {
    Circle,
    Square,
    Triangle,
    Cross,
}

/// One named series.
#[derive(Debug, Clone)]
pub struct Series {
    pub name: String,
    pub style: Style,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    /// Symmetric vertical error (same unit as y), e.g. the sample standard deviation.
    pub y_err: Option<Vec<f64>>,
    /// Palette index (default: the series' position in its panel).
    pub color: Option<usize>,
    pub marker: Marker,
    /// The coloured quantity of a [`Style::Field`] series, its label and colour range.
    pub z: Option<Vec<f64>>,
    pub z_label: String,
    pub z_range: Option<(f64, f64)>,
    /// Radii of a [`Style::Disks`] series (x-axis units).
    pub r: Option<Vec<f64>>,
}

impl Series {
    pub fn new(name: impl Into<String>, style: Style, x: Vec<f64>, y: Vec<f64>) -> Self {
        Self {
            name: name.into(),
            style,
            x,
            y,
            y_err: None,
            color: None,
            marker: Marker::Circle,
            z: None,
            z_label: String::new(),
            z_range: None,
            r: None,
        }
    }
    /// Disks: filled circles at (x, y) of radius r (x-axis units), one colour, with the
    /// value each stands for (`z`, written to the CSV) and its label.
    pub fn disks(
        name: impl Into<String>,
        x: Vec<f64>,
        y: Vec<f64>,
        r: Vec<f64>,
        z: Vec<f64>,
        z_label: impl Into<String>,
    ) -> Self {
        let mut s = Self::new(name, Style::Disks, x, y);
        s.r = Some(r);
        s.z = Some(z);
        s.z_label = z_label.into();
        s
    }
    /// A field: dots at (x, y) coloured by z over `range` (viridis, low = dark).
    pub fn field(
        name: impl Into<String>,
        x: Vec<f64>,
        y: Vec<f64>,
        z: Vec<f64>,
        z_label: impl Into<String>,
        range: (f64, f64),
    ) -> Self {
        let mut s = Self::new(name, Style::Field, x, y);
        s.z = Some(z);
        s.z_label = z_label.into();
        s.z_range = Some(range);
        s
    }
    pub fn with_err(mut self, e: Vec<f64>) -> Self {
        self.y_err = Some(e);
        self
    }
    pub fn with_color(mut self, c: usize) -> Self {
        self.color = Some(c);
        self
    }
    pub fn with_marker(mut self, m: Marker) -> Self {
        self.marker = m;
        self
    }
    /// The same series with every y (and error) transformed by `f` (a unit change).
    pub fn map_y(mut self, f: impl Fn(f64) -> f64) -> Self {
        self.y = self.y.iter().map(|&v| f(v)).collect();
        if let Some(e) = &mut self.y_err {
            *e = e.iter().map(|&v| f(v)).collect();
        }
        self
    }
    /// A curve y = f(x) sampled at `n` points between `lo` and `hi` (geometric spacing on a
    /// log axis).
    pub fn curve(
        name: impl Into<String>,
        style: Style,
        (lo, hi): (f64, f64),
        log: bool,
        f: impl Fn(f64) -> f64,
    ) -> Self {
        let n = 120;
        let x: Vec<f64> = (0..n)
            .map(|i| {
                let t = i as f64 / (n - 1) as f64;
                if log {
                    lo * (hi / lo).powf(t)
                } else {
                    lo + t * (hi - lo)
                }
            })
            .collect();
        let y = x.iter().map(|&v| f(v)).collect();
        Self::new(name, style, x, y)
    }
}

/// One chart of a figure.
#[derive(Debug, Clone)]
pub struct Panel {
    pub title: String,
    pub x: Axis,
    pub y: Axis,
    pub series: Vec<Series>,
    /// Category names for integer x positions 0, 1, … (bar charts).
    pub x_categories: Option<Vec<String>>,
    /// One data unit is as long on x as on y (pictures): the ranges are widened about
    /// their centres until the plot area's pixel ratio is met.
    pub equal_aspect: bool,
}

impl Panel {
    pub fn new(title: impl Into<String>, x: Axis, y: Axis) -> Self {
        Self {
            title: title.into(),
            x,
            y,
            series: Vec::new(),
            x_categories: None,
            equal_aspect: false,
        }
    }
    /// The panel with equal scales on both axes.
    pub fn with_equal_aspect(mut self) -> Self {
        self.equal_aspect = true;
        self
    }
    pub fn push(&mut self, s: Series) -> &mut Self {
        self.series.push(s);
        self
    }
}

/// A figure: panels on a grid, a title and a provenance footer.
#[derive(Debug, Clone)]
pub struct Figure {
    /// File stem: `<name>.svg`, `<name>.png`, `<name>.csv`.
    pub name: String,
    pub title: String,
    /// Which profile, sample size, seeds and revision made it (drawn under the panels).
    pub footer: String,
    pub panels: Vec<Panel>,
    /// Panels per row.
    pub columns: usize,
}

/// The files a rendered figure wrote.
#[derive(Debug, Clone)]
pub struct Rendered {
    pub svg: PathBuf,
    pub png: PathBuf,
    pub csv: PathBuf,
}

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The embedded DejaVu Sans is a valid TrueType font: registration cannot fail.
        plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular())
            .unwrap_or_else(|_| panic!("the embedded DejaVu Sans font is invalid"));
        plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold())
            .unwrap_or_else(|_| panic!("the embedded DejaVu Sans Bold font is invalid"));
    });
}

impl Figure {
    /// Pixel size of the whole figure.
    pub fn size(&self) -> (u32, u32) {
        let cols = self.columns.clamp(1, self.panels.len().max(1));
        let rows = self.panels.len().div_ceil(cols).max(1);
        let w = PANEL_W * cols as u32;
        (w, PANEL_H * rows as u32 + TITLE_H + self.footer_height(w))
    }

    /// Draws `dir/<name>.svg` and `.png` and writes `dir/<name>.csv` (long format: one row
    /// per point, with panel, series, x, y and y error).
    pub fn render(&self, dir: &Path) -> Result<Rendered, ReportError> {
        register_font();
        std::fs::create_dir_all(dir).map_err(|e| ReportError::io(dir, e))?;
        let svg = dir.join(format!("{}.svg", self.name));
        let png = dir.join(format!("{}.png", self.name));
        let csv = dir.join(format!("{}.csv", self.name));
        let size = self.size();
        let mut svg_text = String::new();
        {
            let root = SVGBackend::with_string(&mut svg_text, size).into_drawing_area();
            self.draw(&root)
                .map_err(|e| ReportError::Draw(self.name.clone(), e))?;
            root.present()
                .map_err(|e| ReportError::Draw(self.name.clone(), e.to_string()))?;
        }
        crate::write_atomic(&svg, svg_text.as_bytes())?;
        // plotters' bitmap encoder writes to a path: draw into a temporary file beside the
        // target and rename it, so that a reader never sees half a PNG.
        let tmp = dir.join(format!(".{}.tmp.png", self.name));
        {
            let root = BitMapBackend::new(&tmp, size).into_drawing_area();
            self.draw(&root)
                .map_err(|e| ReportError::Draw(self.name.clone(), e))?;
            root.present()
                .map_err(|e| ReportError::Draw(self.name.clone(), e.to_string()))?;
        }
        std::fs::rename(&tmp, &png).map_err(|e| ReportError::io(&png, e))?;
        crate::write_atomic(&csv, self.to_csv()?.as_bytes())?;
        Ok(Rendered { svg, png, csv })
    }

    /// The numbers behind the figure as CSV text. A figure of disks (pictures) writes one
    /// row per disk instead: panel, series, x, y, radius, z and the labels.
    pub fn to_csv(&self) -> Result<String, ReportError> {
        if self
            .panels
            .iter()
            .any(|p| p.series.iter().any(|s| s.style == Style::Disks))
        {
            return self.disks_csv();
        }
        let mut w = csv::Writer::from_writer(Vec::new());
        let err = |e: csv::Error| ReportError::Csv(self.name.clone(), e.to_string());
        w.write_record([
            "panel", "series", "x", "y", "y_err", "z", "x_label", "y_label", "z_label",
        ])
        .map_err(err)?;
        for p in &self.panels {
            for s in &p.series {
                for (i, (&x, &y)) in s.x.iter().zip(&s.y).enumerate() {
                    let e = s
                        .y_err
                        .as_ref()
                        .and_then(|e| e.get(i))
                        .map(|v| v.to_string())
                        .unwrap_or_default();
                    let x_text = match &p.x_categories {
                        Some(c) => c
                            .get(x.round() as usize)
                            .cloned()
                            .unwrap_or_else(|| x.to_string()),
                        None => x.to_string(),
                    };
                    let z =
                        s.z.as_ref()
                            .and_then(|z| z.get(i))
                            .map(|v| v.to_string())
                            .unwrap_or_default();
                    w.write_record([
                        p.title.as_str(),
                        s.name.as_str(),
                        &x_text,
                        &y.to_string(),
                        &e,
                        &z,
                        &p.x.label,
                        &p.y.label,
                        &s.z_label,
                    ])
                    .map_err(err)?;
                }
            }
        }
        let bytes = w
            .into_inner()
            .map_err(|e| ReportError::Csv(self.name.clone(), e.to_string()))?;
        String::from_utf8(bytes).map_err(|e| ReportError::Csv(self.name.clone(), e.to_string()))
    }

    /// The disks of every panel, one row each.
    fn disks_csv(&self) -> Result<String, ReportError> {
        let mut w = csv::Writer::from_writer(Vec::new());
        let err = |e: csv::Error| ReportError::Csv(self.name.clone(), e.to_string());
        w.write_record([
            "panel", "series", "x", "y", "radius", "z", "x_label", "y_label", "z_label",
        ])
        .map_err(err)?;
        let cell = |v: Option<&Vec<f64>>, i: usize| {
            v.and_then(|v| v.get(i))
                .map(|v| v.to_string())
                .unwrap_or_default()
        };
        for p in &self.panels {
            for s in p.series.iter().filter(|s| s.style == Style::Disks) {
                for (i, (&x, &y)) in s.x.iter().zip(&s.y).enumerate() {
                    w.write_record([
                        p.title.as_str(),
                        s.name.as_str(),
                        &x.to_string(),
                        &y.to_string(),
                        &cell(s.r.as_ref(), i),
                        &cell(s.z.as_ref(), i),
                        &p.x.label,
                        &p.y.label,
                        &s.z_label,
                    ])
                    .map_err(err)?;
                }
            }
        }
        let bytes = w
            .into_inner()
            .map_err(|e| ReportError::Csv(self.name.clone(), e.to_string()))?;
        String::from_utf8(bytes).map_err(|e| ReportError::Csv(self.name.clone(), e.to_string()))
    }

    /// The footer wrapped to the figure's width (12 px DejaVu Sans: ≈ 6.6 px a character).
    fn footer_lines(&self, width: u32) -> Vec<String> {
        wrap(
            &self.footer,
            ((width.saturating_sub(24)) as f64 / 6.6) as usize,
        )
    }

    fn footer_height(&self, width: u32) -> u32 {
        FOOTER_LINE_H * self.footer_lines(width).len() as u32 + 8
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let (w, h) = root.dim_in_pixel();
        let (top, rest) = root.split_vertically(TITLE_H);
        let (body, foot) = rest.split_vertically(h - TITLE_H - self.footer_height(w));
        top.draw(&Text::new(
            self.title.clone(),
            (12, 7),
            (FONT, 20).into_font().style(FontStyle::Bold),
        ))
        .map_err(|e| e.to_string())?;
        for (i, line) in self.footer_lines(w).into_iter().enumerate() {
            foot.draw(&Text::new(
                line,
                (12, 3 + (i as u32 * FOOTER_LINE_H) as i32),
                (FONT, 12).into_font().color(&RGBColor(90, 90, 90)),
            ))
            .map_err(|e| e.to_string())?;
        }
        let cols = self.columns.clamp(1, self.panels.len().max(1));
        let rows = self.panels.len().div_ceil(cols).max(1);
        let areas = body.split_evenly((rows, cols));
        for (p, area) in self.panels.iter().zip(areas.iter()) {
            let (aw, _) = area.dim_in_pixel();
            let (chart, legend) = area.split_horizontally(aw.saturating_sub(LEGEND_W));
            draw_panel_any(&chart, p)?;
            draw_legend(&legend, p)?;
        }
        Ok(())
    }
}

/// Words of `text` in lines of at most `width` characters.
fn wrap(text: &str, width: usize) -> Vec<String> {
    let width = width.max(10);
    let mut lines = Vec::new();
    let mut cur = String::new();
    for word in text.split_whitespace() {
        if !cur.is_empty() && cur.chars().count() + 1 + word.chars().count() > width {
            lines.push(std::mem::take(&mut cur));
        }
        if !cur.is_empty() {
            cur.push(' ');
        }
        cur.push_str(word);
    }
    if !cur.is_empty() {
        lines.push(cur);
    }
    lines
}

/// The legend of a panel in its own column: a glyph and the series name (wrapped).
fn draw_legend<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &Panel) -> Result<(), String> {
    let mut y = 48;
    if let Some(s) = p.series.iter().find(|s| s.style == Style::Field) {
        // A colour bar: 160 px from the top of the range down to its bottom.
        let (z0, z1) = s.z_range.unwrap_or((0.0, 1.0));
        for line in wrap(&s.z_label, 30) {
            area.draw(&Text::new(line, (6, y), (FONT, 12).into_font()))
                .map_err(|e| e.to_string())?;
            y += 15;
        }
        let h = 160;
        for k in 0..h {
            let t = 1.0 - k as f64 / (h - 1) as f64;
            area.draw(&Rectangle::new(
                [(8, y + k), (26, y + k + 1)],
                viridis(t).filled(),
            ))
            .map_err(|e| e.to_string())?;
        }
        for (label, at) in [(tick_label(z1), y), (tick_label(z0), y + h - 12)] {
            area.draw(&Text::new(label, (32, at), (FONT, 12).into_font()))
                .map_err(|e| e.to_string())?;
        }
        return Ok(());
    }
    for (k, s) in p.series.iter().enumerate() {
        // A series without a name has no legend entry (another entry stands for it).
        if s.name.is_empty() {
            continue;
        }
        let color = PALETTE[s.color.unwrap_or(k) % PALETTE.len()];
        area.draw(&Glyph {
            at: (6, y + 7),
            style: s.style,
            marker: s.marker,
            color,
        })
        .map_err(|e| e.to_string())?;
        for line in wrap(&s.name, 30) {
            area.draw(&Text::new(line, (34, y), (FONT, 12).into_font()))
                .map_err(|e| e.to_string())?;
            y += 15;
        }
        y += 6;
    }
    Ok(())
}

/// Data extent of a panel along one axis (positive values only on a log axis), with the
/// error bars included on y.
fn extent(p: &Panel, along_y: bool) -> Option<(f64, f64)> {
    let log = if along_y { p.y.log } else { p.x.log };
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for s in &p.series {
        let vals = if along_y { &s.y } else { &s.x };
        for (i, &v) in vals.iter().enumerate() {
            let e = if let Some(r) = &s.r {
                // A disk reaches r beyond its centre either way.
                r.get(i).copied().filter(|r| r.is_finite()).unwrap_or(0.0)
            } else if along_y {
                s.y_err
                    .as_ref()
                    .and_then(|e| e.get(i))
                    .copied()
                    .filter(|e| e.is_finite())
                    .unwrap_or(0.0)
            } else {
                0.0
            };
            for w in [v - e, v, v + e] {
                if w.is_finite() && (!log || w > 0.0) {
                    lo = lo.min(w);
                    hi = hi.max(w);
                }
            }
            if s.style == Style::Bars && along_y && !log {
                lo = lo.min(0.0);
            }
        }
    }
    (lo.is_finite() && hi.is_finite()).then_some((lo, hi))
}

/// The range of an axis: the fixed one, else the data's with a margin (a decade fraction
/// on a log axis).
fn axis_range(axis: &Axis, data: Option<(f64, f64)>) -> (f64, f64) {
    if let Some(r) = axis.range {
        return r;
    }
    let (lo, hi) = data.unwrap_or(if axis.log { (1.0, 10.0) } else { (0.0, 1.0) });
    if axis.log {
        let (l, h) = (lo.log10(), hi.log10());
        let m = ((h - l) * 0.08).max(0.05);
        (10f64.powf(l - m), 10f64.powf(h + m))
    } else {
        let span = if hi > lo { hi - lo } else { lo.abs().max(1.0) };
        let m = span * 0.06;
        let lo2 = if lo >= 0.0 && lo - m < 0.0 {
            0.0
        } else {
            lo - m
        };
        (lo2, hi + m)
    }
}

/// Tick positions: 1-2-5 multiples on a linear axis; decades (and 2, 5 where a range spans
/// less than three decades) on a log axis.
pub fn ticks(lo: f64, hi: f64, log: bool) -> Vec<f64> {
    let mut out = Vec::new();
    if log {
        let (a, b) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
        let decades = (hi / lo).log10();
        let mults: &[f64] = if decades <= 0.9 {
            &[1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 7.0]
        } else if decades <= 2.5 {
            &[1.0, 2.0, 3.0, 5.0]
        } else if decades <= 4.0 {
            &[1.0, 3.0]
        } else {
            &[1.0]
        };
        for d in a..=b {
            for m in mults {
                // Rounded to 12 digits: 7 × 10⁻¹ is 0.7, not 0.7000000000000001.
                let v: f64 = format!("{:.11e}", m * 10f64.powi(d))
                    .parse()
                    .unwrap_or(m * 10f64.powi(d));
                if v >= lo * (1.0 - 1e-9) && v <= hi * (1.0 + 1e-9) {
                    out.push(v);
                }
            }
        }
    } else {
        let raw = (hi - lo) / 7.0;
        if !(raw > 0.0 && raw.is_finite()) {
            return vec![lo];
        }
        let mag = 10f64.powf(raw.log10().floor());
        let step = [1.0, 2.0, 2.5, 5.0, 10.0]
            .iter()
            .map(|m| m * mag)
            .find(|s| *s >= raw)
            .unwrap_or(10.0 * mag);
        let mut v = (lo / step).ceil() * step;
        while v <= hi + step * 1e-9 {
            out.push(if v.abs() < step * 1e-9 { 0.0 } else { v });
            v += step;
        }
    }
    out
}

/// A tick label: plain numbers with at most four significant digits, powers of ten as
/// 1e-3 … 1e6 where plain would be long.
pub fn tick_label(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) {
        let e = a.log10().floor() as i32;
        let m = v / 10f64.powi(e);
        if (m.abs() - 1.0).abs() < 1e-9 {
            return format!("{}1e{e}", if v < 0.0 { "-" } else { "" });
        }
        return format!("{m:.3}e{e}")
            .replace(".000e", "e")
            .replace("00e", "e")
            .replace("0e", "e");
    }
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    s.to_string()
}

/// Margin of a chart inside its area, and the sizes of its x and y label areas [px].
const CHART_MARGIN: u32 = 12;
const X_LABEL_AREA: u32 = 44;
const Y_LABEL_AREA: u32 = 66;
/// Font size of a panel's title.
const PANEL_TITLE_PT: u32 = 16;

/// Ranges widened about their centres so that a data unit spans as many pixels on x as on
/// y in a plot area of `w` × `h` pixels.
pub fn equal_aspect(
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
    (w, h): (u32, u32),
) -> ((f64, f64), (f64, f64)) {
    let (w, h) = (f64::from(w.max(1)), f64::from(h.max(1)));
    let per_px = ((x1 - x0) / w).max((y1 - y0) / h);
    if !(per_px.is_finite() && per_px > 0.0) {
        return ((x0, x1), (y0, y1));
    }
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let (hw, hh) = (0.5 * per_px * w, 0.5 * per_px * h);
    // Never narrower than asked (rounding would drop a point at the edge of the range).
    (
        ((cx - hw).min(x0), (cx + hw).max(x1)),
        ((cy - hh).min(y0), (cy + hh).max(y1)),
    )
}

fn draw_panel_any<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    p: &Panel,
) -> Result<(), String> {
    let (mut x0, mut x1) = axis_range(&p.x, extent(p, false));
    let (mut y0, mut y1) = axis_range(&p.y, extent(p, true));
    // An equal-aspect panel lays itself out as a chart would (margin, then the title, then
    // the label areas) to know its plot area, and draws its chart without margin or title.
    let titled;
    let area = if p.equal_aspect && !p.x.log && !p.y.log {
        let m = CHART_MARGIN as i32;
        titled = area
            .margin(m, m, m, m)
            .titled(&p.title, (FONT, PANEL_TITLE_PT))
            .map_err(|e| e.to_string())?;
        let (w, h) = titled.dim_in_pixel();
        ((x0, x1), (y0, y1)) = equal_aspect(
            (x0, x1),
            (y0, y1),
            (
                w.saturating_sub(Y_LABEL_AREA),
                h.saturating_sub(X_LABEL_AREA),
            ),
        );
        &titled
    } else {
        area
    };
    let xt = match &p.x_categories {
        Some(c) => (0..c.len()).map(|i| i as f64).collect(),
        None => ticks(x0, x1, p.x.log),
    };
    let yt = ticks(y0, y1, p.y.log);
    let lin = |a: f64, b: f64, t: Vec<f64>| Ticked {
        inner: RangedCoordf64::from(a..b),
        ticks: t,
    };
    let log = |a: f64, b: f64, t: Vec<f64>| Ticked {
        inner: LogCoord::from((a..b).log_scale()),
        ticks: t,
    };
    let r = (x0, x1, y0, y1);
    let laid_out = p.equal_aspect && !p.x.log && !p.y.log;
    match (p.x.log, p.y.log) {
        (false, false) => draw_panel(area, p, lin(x0, x1, xt), lin(y0, y1, yt), r, laid_out),
        (true, false) => draw_panel(area, p, log(x0, x1, xt), lin(y0, y1, yt), r, laid_out),
        (false, true) => draw_panel(area, p, lin(x0, x1, xt), log(y0, y1, yt), r, laid_out),
        (true, true) => draw_panel(area, p, log(x0, x1, xt), log(y0, y1, yt), r, laid_out),
    }
}

/// A linear or log axis whose ticks are ours ([`ticks`]): plotters' own log axis puts no
/// labels on narrow ranges, and its f64 axes carry no default label format.
struct Ticked<R> {
    inner: R,
    ticks: Vec<f64>,
}

impl<R: Ranged<ValueType = f64>> Ranged for Ticked<R> {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;
    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.inner.map(value, limit)
    }
    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            self.ticks.clone()
        }
    }
    fn range(&self) -> std::ops::Range<f64> {
        self.inner.range()
    }
    fn axis_pixel_range(&self, limit: (i32, i32)) -> std::ops::Range<i32> {
        self.inner.axis_pixel_range(limit)
    }
}

fn draw_panel<'a, DB, X, Y>(
    area: &'a DrawingArea<DB, Shift>,
    p: &Panel,
    xr: X,
    yr: Y,
    (x0, x1, y0, y1): (f64, f64, f64, f64),
    laid_out: bool,
) -> Result<(), String>
where
    DB: DrawingBackend + 'a,
    X: Ranged<ValueType = f64, FormatOption = DefaultFormatting>,
    Y: Ranged<ValueType = f64, FormatOption = DefaultFormatting>,
{
    let e = |e: &dyn std::fmt::Display| e.to_string();
    let mut builder = ChartBuilder::on(area);
    // A panel `laid_out` by its caller has its margin and title drawn already.
    if !laid_out {
        builder
            .caption(p.title.clone(), (FONT, PANEL_TITLE_PT))
            .margin(CHART_MARGIN);
    }
    let mut chart = builder
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(xr, yr)
        .map_err(|x| e(&x))?;
    let cats = p.x_categories.clone();
    let xfmt = move |v: &f64| match &cats {
        Some(c) => c.get(v.round() as usize).cloned().unwrap_or_default(),
        None => tick_label(*v),
    };
    let yfmt = |v: &f64| tick_label(*v);
    chart
        .configure_mesh()
        .x_desc(p.x.label.clone())
        .y_desc(p.y.label.clone())
        .x_label_formatter(&xfmt)
        .y_label_formatter(&yfmt)
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 14))
        .bold_line_style(RGBColor(225, 225, 225))
        .light_line_style(TRANSPARENT)
        .draw()
        .map_err(|x| e(&x))?;
    let inside = |x: f64, y: f64| {
        x.is_finite()
            && y.is_finite()
            && x >= x0.min(x1)
            && x <= x0.max(x1)
            && y >= y0.min(y1)
            && y <= y0.max(y1)
    };
    let nbars = p
        .series
        .iter()
        .filter(|s| s.style == Style::Bars)
        .count()
        .max(1);
    let mut bar_k = 0usize;
    for (k, s) in p.series.iter().enumerate() {
        let color = PALETTE[s.color.unwrap_or(k) % PALETTE.len()];
        let pts: Vec<(f64, f64)> =
            s.x.iter()
                .zip(&s.y)
                .map(|(&x, &y)| (x, y))
                .filter(|&(x, y)| inside(x, y))
                .collect();
        let line = ShapeStyle::from(&color).stroke_width(2);
        match s.style {
            Style::Line | Style::PointsLine => {
                // Lines are cut where a point leaves the plot range (never drawn outside).
                for seg in segments(&s.x, &s.y, &inside) {
                    chart
                        .draw_series(LineSeries::new(seg, line))
                        .map_err(|x| e(&x))?;
                }
            }
            Style::Dashed => {
                for seg in segments(&s.x, &s.y, &inside) {
                    chart
                        .draw_series(DashedLineSeries::new(seg, 8, 5, line))
                        .map_err(|x| e(&x))?;
                }
            }
            Style::Dotted => {
                for seg in segments(&s.x, &s.y, &inside) {
                    chart
                        .draw_series(DashedLineSeries::new(seg, 2, 4, line))
                        .map_err(|x| e(&x))?;
                }
            }
            _ => {}
        }
        if let Some(errs) = &s.y_err {
            let ylo = y0.min(y1);
            let bars: Vec<_> =
                s.x.iter()
                    .zip(&s.y)
                    .zip(errs)
                    .filter(|((x, y), err)| inside(**x, **y) && err.is_finite() && **err > 0.0)
                    .map(|((&x, &y), &err)| {
                        let lo = (y - err).max(ylo);
                        let hi = (y + err).min(y0.max(y1));
                        ErrorBar::new_vertical(x, lo, y, hi, line, 8)
                    })
                    .collect();
            chart.draw_series(bars).map_err(|x| e(&x))?;
        }
        match s.style {
            Style::Field => {
                let zs = s.z.clone().unwrap_or_default();
                let (z0, z1) = s.z_range.unwrap_or((0.0, 1.0));
                // Dots large enough to read a coarse field, small enough not to merge.
                let r = match s.x.len() {
                    0..500 => 4,
                    500..3000 => 3,
                    _ => 2,
                };
                chart
                    .draw_series(
                        s.x.iter()
                            .zip(&s.y)
                            .zip(&zs)
                            .filter(|((x, y), _)| inside(**x, **y))
                            .map(|((&x, &y), &z)| {
                                let t = if z1 > z0 { (z - z0) / (z1 - z0) } else { 0.5 };
                                Circle::new((x, y), r, viridis(t).filled())
                            }),
                    )
                    .map_err(|x| e(&x))?;
            }
            Style::Disks => {
                let rs = s.r.clone().unwrap_or_default();
                // Radii in pixels from the x scale (equal to y's on an equal-aspect panel).
                let disks: Vec<((f64, f64), i32)> =
                    s.x.iter()
                        .zip(&s.y)
                        .zip(&rs)
                        .filter(|((x, y), r)| inside(**x, **y) && r.is_finite())
                        .map(|((&x, &y), &r)| {
                            let (a, _) = chart.backend_coord(&(x, y));
                            let (b, _) = chart.backend_coord(&(x + r, y));
                            ((x, y), (b - a).abs().max(1))
                        })
                        .collect();
                let rim = ShapeStyle::from(&RGBColor(40, 40, 40)).stroke_width(1);
                chart
                    .draw_series(
                        disks
                            .iter()
                            .map(|&(c, r)| Circle::new(c, r, color.filled())),
                    )
                    .map_err(|x| e(&x))?;
                chart
                    .draw_series(disks.iter().map(|&(c, r)| Circle::new(c, r, rim)))
                    .map_err(|x| e(&x))?;
            }
            Style::Points | Style::PointsLine => {
                let m = s.marker;
                chart
                    .draw_series(pts.iter().map(|&c| MarkerAt {
                        at: c,
                        marker: m,
                        color,
                    }))
                    .map_err(|x| e(&x))?;
            }
            Style::Bars => {
                let w = 0.8 / nbars as f64;
                let off = -0.4 + w * (bar_k as f64 + 0.5);
                bar_k += 1;
                let floor = if p.y.log { y0 } else { 0.0f64.max(y0) };
                chart
                    .draw_series(s.x.iter().zip(&s.y).filter(|(_, y)| y.is_finite()).map(
                        |(&x, &y)| {
                            let top = y.clamp(y0.min(y1), y0.max(y1));
                            Rectangle::new(
                                [(x + off - w * 0.45, floor), (x + off + w * 0.45, top)],
                                color.filled(),
                            )
                        },
                    ))
                    .map_err(|x| e(&x))?;
            }
            _ => {}
        }
    }
    Ok(())
}

/// The viridis colour map at t ∈ [0, 1] (linear between five of its stops).
pub fn viridis(t: f64) -> RGBColor {
    const STOPS: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let u = t * 4.0;
    let i = (u.floor() as usize).min(3);
    let f = u - i as f64;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    let c = |x: f64, y: f64| (x + f * (y - x)).round() as u8;
    RGBColor(c(a.0, b.0), c(a.1, b.1), c(a.2, b.2))
}

/// Runs of consecutive points inside the plot range.
fn segments(xs: &[f64], ys: &[f64], inside: &dyn Fn(f64, f64) -> bool) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    let mut cur = Vec::new();
    for (&x, &y) in xs.iter().zip(ys) {
        if inside(x, y) {
            cur.push((x, y));
        } else if !cur.is_empty() {
            out.push(std::mem::take(&mut cur));
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// A marker at a data point, drawn with the backend's primitives (one type for every shape).
struct MarkerAt {
    at: (f64, f64),
    marker: Marker,
    color: RGBColor,
}

impl<'b> PointCollection<'b, (f64, f64)> for &'b MarkerAt {
    type Point = &'b (f64, f64);
    type IntoIter = std::iter::Once<&'b (f64, f64)>;
    fn point_iter(self) -> Self::IntoIter {
        std::iter::once(&self.at)
    }
}

impl<DB: DrawingBackend> Drawable<DB> for MarkerAt {
    fn draw<I: Iterator<Item = BackendCoord>>(
        &self,
        mut pos: I,
        backend: &mut DB,
        _: (u32, u32),
    ) -> Result<(), DrawingErrorKind<DB::ErrorType>> {
        match pos.next() {
            Some(c) => draw_marker(backend, self.marker, c, self.color),
            None => Ok(()),
        }
    }
}

fn draw_marker<DB: DrawingBackend>(
    b: &mut DB,
    m: Marker,
    (x, y): BackendCoord,
    color: RGBColor,
) -> Result<(), DrawingErrorKind<DB::ErrorType>> {
    let fill = ShapeStyle::from(&color).filled();
    let line = ShapeStyle::from(&color).stroke_width(2);
    match m {
        Marker::Circle => b.draw_circle((x, y), 4, &fill, true),
        Marker::Square => b.draw_rect((x - 4, y - 4), (x + 4, y + 4), &fill, true),
        Marker::Triangle => b.fill_polygon(vec![(x, y - 6), (x - 5, y + 4), (x + 5, y + 4)], &fill),
        Marker::Cross => {
            b.draw_line((x - 4, y - 4), (x + 4, y + 4), &line)?;
            b.draw_line((x - 4, y + 4), (x + 4, y - 4), &line)
        }
    }
}

/// A legend entry's glyph: a line, a dashed or dotted line, a bar or a marker.
struct Glyph {
    at: BackendCoord,
    style: Style,
    marker: Marker,
    color: RGBColor,
}

impl<'b> PointCollection<'b, BackendCoord> for &'b Glyph {
    type Point = &'b BackendCoord;
    type IntoIter = std::iter::Once<&'b BackendCoord>;
    fn point_iter(self) -> Self::IntoIter {
        std::iter::once(&self.at)
    }
}

impl<DB: DrawingBackend> Drawable<DB> for Glyph {
    fn draw<I: Iterator<Item = BackendCoord>>(
        &self,
        mut pos: I,
        b: &mut DB,
        _: (u32, u32),
    ) -> Result<(), DrawingErrorKind<DB::ErrorType>> {
        let Some((x, y)) = pos.next() else {
            return Ok(());
        };
        let line = ShapeStyle::from(&self.color).stroke_width(2);
        let dashes: &[(i32, i32)] = match self.style {
            Style::Line | Style::PointsLine => &[(0, 20)],
            Style::Dashed => &[(0, 7), (12, 20)],
            Style::Dotted => &[(0, 2), (6, 8), (12, 14), (18, 20)],
            Style::Bars => {
                return b.draw_rect(
                    (x, y - 5),
                    (x + 16, y + 5),
                    &ShapeStyle::from(&self.color).filled(),
                    true,
                );
            }
            Style::Points | Style::Field => {
                return draw_marker(b, self.marker, (x + 10, y), self.color);
            }
            Style::Disks => {
                b.draw_circle(
                    (x + 10, y),
                    6,
                    &ShapeStyle::from(&self.color).filled(),
                    true,
                )?;
                return b.draw_circle(
                    (x + 10, y),
                    6,
                    &ShapeStyle::from(&RGBColor(40, 40, 40)).stroke_width(1),
                    false,
                );
            }
        };
        for &(u, v) in dashes {
            b.draw_line((x + u, y), (x + v, y), &line)?;
        }
        if self.style == Style::PointsLine {
            draw_marker(b, self.marker, (x + 10, y), self.color)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_ticks_are_round_and_cover_the_range() {
        let t = ticks(0.0, 3.3, false);
        assert_eq!(t, vec![0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0]);
        let t = ticks(0.13, 0.61, false);
        assert!(t.first().unwrap() >= &0.13 && t.last().unwrap() <= &0.61);
        assert!(t.len() >= 4 && t.len() <= 8, "{t:?}");
    }

    #[test]
    fn log_ticks_are_decades_or_1_2_5() {
        assert_eq!(
            ticks(50.0, 2e5, true),
            vec![100.0, 300.0, 1000.0, 3000.0, 1e4, 3e4, 1e5]
        );
        assert_eq!(
            ticks(90.0, 1100.0, true),
            vec![100.0, 200.0, 300.0, 500.0, 1000.0]
        );
        assert_eq!(ticks(0.7, 4.6, true), vec![0.7, 1.0, 1.5, 2.0, 3.0, 4.0]);
        assert_eq!(ticks(1e-3, 1e5, true).len(), 9);
    }

    #[test]
    fn equal_aspect_widens_the_short_side_only() {
        let ((x0, x1), (y0, y1)) = equal_aspect((0.0, 10.0), (0.0, 10.0), (200, 100));
        assert_eq!((x0, x1, y0, y1), (-5.0, 15.0, 0.0, 10.0));
        let ((x0, x1), (y0, y1)) = equal_aspect((0.0, 30.0), (-1.0, 1.0), (300, 100));
        assert!(((x1 - x0) / 300.0 - (y1 - y0) / 100.0).abs() < 1e-12);
        assert!(x0 <= 0.0 && x1 >= 30.0 && y0 < -1.0 && y1 > 1.0);
    }

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(tick_label(0.25), "0.25");
        assert_eq!(tick_label(1000.0), "1000");
        assert_eq!(tick_label(1e6), "1e6");
        assert_eq!(tick_label(2e-5), "2e-5");
        assert_eq!(tick_label(0.0), "0");
    }
}
