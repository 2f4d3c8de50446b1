//! Warnings about runs whose number is not what it claims to be: a rupture at a plate (the
//! glue did not hold, so the number is the plate's strength, not the cake's), a plate that no
//! grain touched when the pull began (nothing was pulled), a peak at the very end of the pull
//! or shear (the curve may still rise), a φ far from the point's label.
//! Kept in `DIR/warnings.csv` (one row per run and kind), shown by the report, counted by
//! `dustcal calibrate` at the end.

use std::path::Path;

use anyhow::Context;
use serde_json::Value;

use crate::sweep::SweepFile;

/// A run's φ further than this from its point's label is flagged [-].
pub const PHI_LABEL_TOLERANCE: f64 = 0.05;

const FILE: &str = "warnings.csv";
const COLUMNS: [&str; 4] = ["sweep", "run", "kind", "message"];

/// One warning.
#[derive(Debug, Clone, PartialEq)]
pub struct Warning {
    pub sweep: String,
    pub run: String,
    pub kind: String,
    pub message: String,
}

fn num(v: &Value, k: &str) -> Option<f64> {
    v.get(k).and_then(Value::as_f64)
}

/// The warnings of the finished runs of one sweep.
pub fn of_sweep(name: &str, file: &SweepFile, sweep_dir: &Path) -> Vec<Warning> {
    let mut out = Vec::new();
    let Ok(runs) = file.runs() else { return out };
    let labelled = file.kind() != "compression";
    for r in runs {
        let Some(s) = std::fs::read(sweep_dir.join(&r.dir).join("summary.json"))
            .ok()
            .and_then(|b| serde_json::from_slice::<Value>(&b).ok())
        else {
            continue;
        };
        let run = r.dir.display().to_string();
        let mut warn = |kind: &str, message: String| {
            out.push(Warning {
                sweep: name.into(),
                run: run.clone(),
                kind: kind.into(),
                message,
            })
        };
        if s.get("rupture_at_plate").and_then(Value::as_bool) == Some(true) {
            warn(
                "rupture-at-plate",
                format!(
                    "the cake ruptured within {} radii of a plate (at {:.0} % of its height): the strength is the grip's, not the cake's",
                    num(&s, "plate_zone_radii").unwrap_or(3.0),
                    100.0 * num(&s, "rupture_height_fraction").unwrap_or(f64::NAN)
                ),
            );
        }
        for plate in ["top", "bottom"] {
            if num(&s, &format!("grains_touching_{plate}_at_pull_start")) == Some(0.0) {
                warn(
                    "plate-not-touching",
                    format!(
                        "no grain touched the {plate} plate when the pull began: the plates pulled no cake, and the tension is not a strength"
                    ),
                );
            }
        }
        for key in ["peak_at_end_of_pull", "peak_at_end_of_shear"] {
            if s.get(key).and_then(Value::as_bool) == Some(true) {
                warn(
                    "peak-at-end",
                    format!(
                        "the peak lies at the end of the {} ({:.2} µm): the curve may still rise",
                        if key.ends_with("pull") {
                            "pull"
                        } else {
                            "shear"
                        },
                        num(&s, "peak_displacement_um").unwrap_or(f64::NAN)
                    ),
                );
            }
        }
        if labelled
            && let Some(phi) = num(&s, "filling_factor")
            && (phi - r.phi_target).abs() > PHI_LABEL_TOLERANCE
        {
            warn(
                "phi-off-target",
                format!(
                    "measured φ = {phi:.3} against the point's target {:.3} (more than {PHI_LABEL_TOLERANCE} apart): the tables use the measured φ",
                    r.phi_target
                ),
            );
        }
        if let (Some(stop), Some(fin)) = (
            s.get("phi_stop").and_then(Value::as_f64),
            num(&s, "filling_factor_final"),
        ) && fin < stop - 0.01
        {
            warn(
                "phi-off-target",
                format!(
                    "the compression stopped at φ_box = {fin:.3}, short of its target {stop:.3}"
                ),
            );
        }
    }
    out
}

/// Every warning recorded in `out`.
pub fn read(out: &Path) -> Vec<Warning> {
    let Ok(mut r) = csv::Reader::from_path(out.join(FILE)) else {
        return Vec::new();
    };
    r.records()
        .flatten()
        .map(|rec| Warning {
            sweep: rec.get(0).unwrap_or_default().into(),
            run: rec.get(1).unwrap_or_default().into(),
            kind: rec.get(2).unwrap_or_default().into(),
            message: rec.get(3).unwrap_or_default().into(),
        })
        .collect()
}

/// Replaces the warnings of sweep `name` in `out/warnings.csv` by those of its runs now.
pub fn update(out: &Path, name: &str, file: &SweepFile) -> anyhow::Result<()> {
    let mut all: Vec<Warning> = read(out).into_iter().filter(|w| w.sweep != name).collect();
    all.extend(of_sweep(name, file, &out.join("sweeps").join(name)));
    all.sort_by(|a, b| (&a.sweep, &a.run, &a.kind).cmp(&(&b.sweep, &b.run, &b.kind)));
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(COLUMNS)?;
    for x in &all {
        w.write_record([&x.sweep, &x.run, &x.kind, &x.message])?;
    }
    let bytes = w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?;
    dustcal_persist::write_atomic(&out.join(FILE), &bytes)
        .with_context(|| out.join(FILE).display().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    const SWEEP: &str = r#"[sweep]
name = "w"
seeds = [1]

[base.sample]
method = "lattice"
size_um = [3.0, 3.0, 3.0]

[base.experiment]
kind = "tensile"

[[methods]]
name = "lattice"
phi_path = "sample.target_phi"
points = [{ phi = 0.3 }]
"#;

    /// The warning kinds of one tensile run with `summary`.
    fn kinds_of(tag: &str, summary: &str) -> Vec<String> {
        let dir =
            std::env::temp_dir().join(format!("dustcal-warnings-{tag}-{}", std::process::id()));
        let file = SweepFile::parse(SWEEP, &dir.join("w.toml")).unwrap();
        let run = &file.runs().unwrap()[0];
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join(&run.dir)).unwrap();
        std::fs::write(dir.join(&run.dir).join("summary.json"), summary).unwrap();
        let out = of_sweep("w", &file, &dir);
        let _ = std::fs::remove_dir_all(&dir);
        out.into_iter().map(|w| w.kind).collect()
    }

    #[test]
    fn a_sound_run_carries_no_warning() {
        let s = r#"{"rupture_at_plate": false, "peak_at_end_of_pull": false, "filling_factor": 0.31,
            "grains_touching_top_at_pull_start": 6, "grains_touching_bottom_at_pull_start": 16}"#;
        assert!(kinds_of("sound", s).is_empty());
    }

    #[test]
    fn a_plate_no_grain_touched_a_plate_rupture_a_late_peak_and_a_far_phi_are_flagged() {
        let s = r#"{"rupture_at_plate": false, "peak_at_end_of_pull": false, "filling_factor": 0.31,
            "grains_touching_top_at_pull_start": 4, "grains_touching_bottom_at_pull_start": 0}"#;
        assert_eq!(kinds_of("plate", s), ["plate-not-touching"]);
        let s = r#"{"rupture_at_plate": true, "peak_at_end_of_pull": true, "filling_factor": 0.2,
            "grains_touching_top_at_pull_start": 4, "grains_touching_bottom_at_pull_start": 3}"#;
        assert_eq!(
            kinds_of("three", s),
            ["rupture-at-plate", "peak-at-end", "phi-off-target"]
        );
    }
}
