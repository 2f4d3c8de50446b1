//! dustcal-report: the report of a calibration directory (`dustcal report DIR`). Reads only
//! the files a calibration leaves (sweep tables, run series, fits, the material table, the
//! SPH comparison, the trajectories of the picture runs, `calibrate.json`) and writes
//! `DIR/REPORT.md` with its figures as SVG and PNG, each beside the CSV of the numbers it
//! draws.

pub mod accuracy;
pub mod data;
pub mod error;
pub mod manifest;
pub mod numbers;
pub mod plot;
pub mod xyz;

pub use error::ReportError;

/// Writes `bytes` to `path` atomically (temporary file, fsync, rename).
pub fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> Result<(), ReportError> {
    dustcal_persist::write_atomic(path, bytes).map_err(|e| ReportError::io(path, e))
}

pub mod figures;
pub mod markdown;

pub use markdown::ReportSummary;

/// Writes `dir/REPORT.md` and its figures from the calibration in `dir`.
pub fn write_report(dir: &std::path::Path) -> Result<ReportSummary, ReportError> {
    markdown::write(dir)
}
