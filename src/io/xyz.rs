//! Extended-XYZ export readable by OVITO: one frame, positions and radii in µm and the
//! number of contacts of each grain.

use std::fmt::Write as _;
use std::path::Path;

use crate::error::InputError;
use crate::material::CM_PER_UM;
use crate::observe;
use crate::sample::Sample;

/// The extended-XYZ text of one frame.
pub fn xyz_string(sample: &Sample) -> String {
    let r_um = sample.material.radius_um;
    let counts = observe::contact_counts(sample);
    let species: String = sample
        .material
        .name
        .chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .collect();
    let species = if species.is_empty() {
        "grain".to_string()
    } else {
        species
    };
    let mut s = String::with_capacity(64 * (sample.len() + 2));
    let _ = writeln!(s, "{}", sample.len());
    if let Some(b) =
        observe::surface_bounding_box(&sample.positions, sample.material.radius_um * CM_PER_UM)
    {
        let (lo, l) = (b.min / CM_PER_UM, b.size() / CM_PER_UM);
        let _ = write!(
            s,
            "Lattice=\"{} 0 0 0 {} 0 0 0 {}\" Origin=\"{} {} {}\" pbc=\"F F F\" ",
            l.x, l.y, l.z, lo.x, lo.y, lo.z
        );
    }
    let _ = writeln!(
        s,
        "Properties=species:S:1:pos:R:3:radius:R:1:n_c:I:1 length_unit=um generator=\"{}\" seed={} contacts={}",
        sample.provenance.generator.replace('"', "'"),
        sample.provenance.seed,
        sample.contacts.len()
    );
    for (p, c) in sample.positions.iter().zip(counts) {
        let q = p / CM_PER_UM;
        let _ = writeln!(s, "{species} {:.9} {:.9} {:.9} {r_um} {c}", q.x, q.y, q.z);
    }
    s
}

/// Writes the extended-XYZ file atomically.
pub fn write_xyz(path: &Path, sample: &Sample) -> Result<(), InputError> {
    super::atomic::write_atomic(path, xyz_string(sample).as_bytes()).map_err(|e| {
        InputError::file(
            path,
            format!("cannot write the XYZ file: {e} (check the directory exists and is writable)"),
        )
    })
}
