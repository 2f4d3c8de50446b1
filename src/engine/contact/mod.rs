//! Pair and wall contact sub-models, each a set of pure functions unit-tested against
//! closed forms, composed by the force kernels in [`crate::engine::kernel`].

pub mod damping;
pub mod jkr;
pub mod pointers;
pub mod rolling;
pub mod sliding;
pub mod twisting;
