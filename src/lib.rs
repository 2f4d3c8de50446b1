//! dustcal: a discrete-element engine for porous aggregates of micron-sized silicate
//! grains (JKR adhesion with rolling, sliding and twisting resistance; Dominik & Tielens
//! 1997, Wada et al. 2007, Seizinger et al. 2012), its sample generators and experiments.

pub mod checkpoint;
pub mod engine;
pub mod error;
pub mod material;
pub mod sample;

pub mod calibrate;
pub mod campaign;
pub mod experiment;
pub mod study;
pub mod sweep;

pub mod generate;
pub mod heap;
pub mod io;
pub mod observe;
pub mod output;
pub mod overrides;
pub mod progress;
pub mod run;
pub mod scene;
