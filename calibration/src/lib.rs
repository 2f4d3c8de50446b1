//! dustcal-calibration: fits of strength tables (power law, exponential,
//! Güttler compressive-strength law), the published strength laws of porous
//! dust, and the material tables read by the SPH solver. Depends on table
//! formats only, never on the grain engine.

pub mod cli;
pub mod columns;
pub mod data;
pub mod error;
pub mod fit;
pub mod interp;
pub mod laws;
pub mod models;
pub mod table;

pub use data::{PhiRange, StrengthPoint, StrengthTable};
pub use error::CalibrationError;
pub use fit::{FitOptions, FitResult, fit};
pub use models::Model;
pub use table::{MaterialTable, Strengths};
