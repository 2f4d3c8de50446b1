//! How numbers are written in the report's text and tables.

/// A duration in seconds as "42 s", "3 min 07 s" or "2 h 05 min" ("–" when not finite).
pub fn dur(s: f64) -> String {
    if !s.is_finite() {
        return "–".into();
    }
    let s = s.round() as u64;
    match (s / 3600, (s % 3600) / 60, s % 60) {
        (0, 0, x) => format!("{x} s"),
        (0, m, x) => format!("{m} min {x:02} s"),
        (h, m, _) => format!("{h} h {m:02} min"),
    }
}

/// Four significant digits, in plain or scientific notation as the magnitude asks.
pub fn sig4(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let e = v.abs().log10().floor() as i32;
    if (-3..5).contains(&e) {
        let d = (3 - e).max(0) as usize;
        format!("{v:.d$}")
    } else {
        format!("{v:.3e}")
    }
}

/// A fraction as a percentage with `digits` decimals ("–" when not finite).
pub fn percent(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{:.digits$} %", 100.0 * v)
    } else {
        "–".into()
    }
}

/// A number with its 1σ error to two significant digits of the error.
pub fn pm(v: f64, e: f64) -> String {
    if !(v.is_finite() && e.is_finite() && e > 0.0) {
        return format!("{v:.3}");
    }
    let digits = (-(e.log10().floor()) + 1.0).max(0.0) as usize;
    format!("{v:.digits$} ± {e:.digits$}")
}
