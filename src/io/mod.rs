//! Sample files and exports: our versioned `.dcs` format, the original C++ code's binary
//! files (import), OVITO extended XYZ (export of a sample, and the multi-frame trajectory of a run) and the atomic-write helper they share
//! (`dustcal-persist`'s, re-exported).

pub mod atomic;
pub mod original;
pub mod sample_file;
pub mod trajectory;
pub mod xyz;

pub use atomic::{write_atomic, write_atomic_with};
pub use original::{ImportReport, import_original};
pub use sample_file::{ReadOptions, read_sample, read_sample_with, write_sample};
pub use xyz::{write_xyz, xyz_string};
