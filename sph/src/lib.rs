//! Porous SPH solid solver (Sirono 2004 as modified by Geretshauser et al. 2010) driven by
//! dustcal material tables, and the scenes that test whether the MD shear strength
//! (Seizinger, Speith & Kley 2013) changes continuum predictions. See `docs/sph.md`.

pub mod constitutive;
pub mod error;
pub mod kernel;
pub mod material;
pub mod neighbors;
pub mod rhs;
pub mod sim;

pub use error::SphError;
pub mod checkpoint;
pub mod cli;
pub mod diagnostics;
pub mod output;
pub mod runners;
pub mod scene_file;
