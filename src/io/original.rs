//! Importer of the original C++ code's binary sample files, `DATA_FILE_VERSION_1_10`
//! (model.md §7.5). Layout (x86-64, little endian; sizes in bytes):
//!
//! | field | size |
//! |---|---|
//! | version string, no terminator | 22 |
//! | DataFileOffsets: 5 × i32 (unused, zero) | 20 |
//! | N, walls, contacts (i32), broken, created (u32), wall contacts (i32) | 24 |
//! | SimInfo: sim_type i32, material id char[12], info_storage f64[8] | 80 |
//! | WallBox (only sim types 3..=11): 7 × f64, 2 × i32 | 64 |
//! | positions, velocities, angular velocities, forces, torques: f64[N][3] each | 120 N |
//! | walls: raw `Wall` structs | 464 each |
//! | contacts (pair + wall): id1, id2 i32; n1⁰, n2⁰, old normal f64[3]; q1, q2 f64[4] (e0..e3); φ, δ_stored f64 | 160 each |
//!
//! Units are CGS and y is vertical, as ours. Pair contacts have id1 = the grain whose list
//! holds the contact; wall contacts have id2 < 0 and are dropped (reported).

use std::path::Path;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::InputError;
use crate::material::Material;
use crate::sample::{ContactState, Provenance, Sample};

/// The version string the importer reads.
pub const VERSION_1_10: &str = "DATA_FILE_VERSION_1_10";
const HEADER_BYTES: usize = 22 + 20 + 24 + 80;
const WALLBOX_BYTES: usize = 64;
const WALL_BYTES: usize = 464;
const CONTACT_BYTES: usize = 160;

/// What the import found besides the grains.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImportReport {
    pub sim_type: i32,
    pub material_identifier: String,
    pub grains: usize,
    pub contacts: usize,
    pub walls_dropped: usize,
    pub wall_contacts_dropped: usize,
    pub broken_contacts: u32,
    pub created_contacts: u32,
    /// SimInfo.info_storage (e.g. [5] = coordination number).
    pub info_storage: [f64; 8],
    /// Notes (dropped walls, contacts the file claimed but did not hold, ...).
    pub notes: Vec<String>,
}

/// printf("%1.2g", v) of C: two significant digits, exponent form if exp < −4 or ≥ 2.
fn c_format_g2(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return "0".into();
    }
    let e = format!("{v:.1e}");
    let (mant, exp) = e.split_once('e').unwrap_or((&e, "0"));
    let exp: i32 = exp.parse().unwrap_or(0);
    let strip = |s: &str| -> String {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s.to_string()
        }
    };
    if !(-4..2).contains(&exp) {
        format!(
            "{}e{}{:02}",
            strip(mant),
            if exp < 0 { '-' } else { '+' },
            exp.abs()
        )
    } else {
        strip(&format!("{v:.*}", (1 - exp).max(0) as usize))
    }
}

/// The 11-character material identifier the original code derives from a material
/// (`Simulation.cpp` setMaterialConstants): 3 letters of the name, then one or two
/// characters of r [cm], ρ, γ and E [Ba] printed with two significant digits.
pub fn original_material_identifier(material: &Material) -> String {
    let name: Vec<char> = material.params.name.chars().collect();
    let mut id: Vec<char> = if name.len() >= 3 {
        name[..3].to_vec()
    } else {
        "UNK".chars().collect()
    };
    let at = |s: &str, k: usize| s.chars().nth(k).unwrap_or('\0');
    let rad = c_format_g2(material.radius);
    let rho = c_format_g2(material.density);
    let gam = c_format_g2(material.gamma);
    let young = c_format_g2(material.young);
    id.extend([
        at(&rad, 0),
        at(&rad, 3),
        at(&rho, 0),
        at(&rho, 2),
        at(&gam, 0),
        at(&gam, 1),
        at(&young, 0),
        at(&young, 2),
    ]);
    id.into_iter().take_while(|&c| c != '\0').collect()
}

struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl Reader<'_> {
    fn take(&mut self, n: usize) -> Option<&[u8]> {
        let s = self.bytes.get(self.pos..self.pos.checked_add(n)?)?;
        self.pos += n;
        Some(s)
    }
    fn i32(&mut self) -> Option<i32> {
        self.take(4)
            .map(|b| i32::from_le_bytes(b.try_into().unwrap()))
    }
    fn u32(&mut self) -> Option<u32> {
        self.take(4)
            .map(|b| u32::from_le_bytes(b.try_into().unwrap()))
    }
    fn f64(&mut self) -> Option<f64> {
        self.take(8)
            .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
    }
    fn vec3(&mut self) -> Option<Vector3<f64>> {
        Some(Vector3::new(self.f64()?, self.f64()?, self.f64()?))
    }
    fn vecs(&mut self, n: usize) -> Option<Vec<Vector3<f64>>> {
        (0..n).map(|_| self.vec3()).collect()
    }
}

/// Reads an original sample file into our `Sample`. With `material`, the file's material
/// identifier must match it (as the original's loader checks); without, silicate is
/// assumed. Contacts are converted to i < j with current pointers n = R(q) n⁰.
pub fn import_original(
    path: &Path,
    material: Option<&Material>,
) -> Result<(Sample, ImportReport), InputError> {
    let bytes = std::fs::read(path).map_err(|e| {
        InputError::file(path, format!("cannot read the original sample file: {e}"))
    })?;
    let silicate;
    let material = match material {
        Some(m) => m,
        None => {
            silicate = Material::silicate();
            &silicate
        }
    };
    import_original_bytes(&bytes, path, material)
}

/// [`import_original`] from bytes (`path` only names the file in errors).
pub fn import_original_bytes(
    bytes: &[u8],
    path: &Path,
    material: &Material,
) -> Result<(Sample, ImportReport), InputError> {
    let err = |m: String| InputError::file(path, m);
    let trunc = |what: &str| {
        err(format!(
            "the file ends inside the {what}: it is truncated; copy it again"
        ))
    };
    if bytes.len() < 22 || &bytes[..22] != VERSION_1_10.as_bytes() {
        let shown: String = bytes
            .iter()
            .take(22)
            .map(|&b| if b.is_ascii_graphic() { b as char } else { '.' })
            .collect();
        if bytes.starts_with(super::sample_file::MAGIC.as_bytes()) {
            return Err(err(
                "this is a dustcal sample file: use method = \"load\" instead of \"import\"".into(),
            ));
        }
        return Err(err(format!(
            "not a {VERSION_1_10} file of the original code (starts with `{shown}`): only that version can be imported; re-save it with the original code's current version"
        )));
    }
    if bytes.len() < HEADER_BYTES {
        return Err(trunc("header"));
    }
    let mut rd = Reader {
        bytes,
        pos: 22 + 20,
    };
    let n = rd.i32().unwrap();
    let n_walls = rd.i32().unwrap();
    let n_contacts = rd.i32().unwrap();
    let broken = rd.u32().unwrap();
    let created = rd.u32().unwrap();
    let n_wall_contacts = rd.i32().unwrap();
    let sim_type = rd.i32().unwrap();
    let id_bytes = rd.take(12).unwrap();
    let id: String = id_bytes
        .iter()
        .take_while(|&&b| b != 0)
        .map(|&b| b as char)
        .collect();
    let mut info = [0.0; 8];
    for v in &mut info {
        *v = rd.f64().unwrap();
    }
    if n < 1 || n_walls < 0 || n_contacts < 0 || n_wall_contacts < 0 {
        return Err(err(format!(
            "the header counts are invalid (grains {n}, walls {n_walls}, contacts {n_contacts}, wall contacts {n_wall_contacts}): the file is damaged"
        )));
    }
    let expect_id = original_material_identifier(material);
    if !id.eq_ignore_ascii_case(&expect_id) {
        return Err(err(format!(
            "the file's material identifier `{id}` does not match the scene's material `{}` (identifier `{expect_id}`): give the material the sample was made with",
            material.params.name
        )));
    }
    let mut notes = Vec::new();
    if (3..=11).contains(&sim_type) {
        rd.take(WALLBOX_BYTES)
            .ok_or_else(|| trunc("box description"))?;
        notes.push(format!(
            "simulation type {sim_type}: its wall box is ignored"
        ));
    }
    let n = n as usize;
    let positions = rd.vecs(n).ok_or_else(|| trunc("positions"))?;
    let velocities = rd.vecs(n).ok_or_else(|| trunc("velocities"))?;
    let angular_velocities = rd.vecs(n).ok_or_else(|| trunc("angular velocities"))?;
    let forces = rd.vecs(n).ok_or_else(|| trunc("forces"))?;
    let torques = rd.vecs(n).ok_or_else(|| trunc("torques"))?;
    rd.take(WALL_BYTES * n_walls as usize)
        .ok_or_else(|| trunc("walls"))?;
    if n_walls > 0 {
        notes.push(format!(
            "{n_walls} walls dropped (dustcal scenes define their own walls)"
        ));
    }
    let declared = n_contacts as usize + n_wall_contacts as usize;
    let remaining = bytes.len() - rd.pos;
    let stored = if remaining == declared * CONTACT_BYTES {
        declared
    } else if n_contacts == 0 && remaining == 0 {
        // saveToFile(save_contacts = false) still writes the wall-contact count (model.md §7.5).
        notes.push(format!("the file claims {n_wall_contacts} wall contacts but stores none (saved without contacts)"));
        0
    } else if remaining < declared * CONTACT_BYTES {
        return Err(trunc("contacts"));
    } else {
        return Err(err(format!(
            "{} unexpected bytes after the contacts: the file is damaged",
            remaining - declared * CONTACT_BYTES
        )));
    };
    let rot = |q: [f64; 4], v: Vector3<f64>| -> Vector3<f64> {
        // n = R(q) n⁰, R the active rotation of the unit quaternion (e0; e1, e2, e3).
        UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3])) * v
    };
    let mut contacts = Vec::with_capacity(n_contacts as usize);
    let mut wall_dropped = 0usize;
    for k in 0..stored {
        let id1 = rd.i32().ok_or_else(|| trunc("contacts"))?;
        let id2 = rd.i32().ok_or_else(|| trunc("contacts"))?;
        let n1_0 = rd.vec3().ok_or_else(|| trunc("contacts"))?;
        let n2_0 = rd.vec3().ok_or_else(|| trunc("contacts"))?;
        let _old_normal = rd.vec3().ok_or_else(|| trunc("contacts"))?;
        let mut q = [[0.0; 4]; 2];
        for qs in &mut q {
            for e in qs.iter_mut() {
                *e = rd.f64().ok_or_else(|| trunc("contacts"))?;
            }
        }
        let twist = rd.f64().ok_or_else(|| trunc("contacts"))?;
        let delta_stored = rd.f64().ok_or_else(|| trunc("contacts"))?;
        if id2 < 0 {
            wall_dropped += 1;
            continue;
        }
        if id1 < 0 || id1 as usize >= n || id2 as usize >= n || id1 == id2 {
            return Err(err(format!(
                "contact {k} joins grains {id1} and {id2}, not a valid pair of {n} grains: the file is damaged"
            )));
        }
        // Original pointers: N1 of id1 (≈ toward id2), N2 of id2 (≈ toward id1).
        let big_n1 = rot(q[0], n1_0);
        let big_n2 = rot(q[1], n2_0);
        // Ours: i < j, n1 the pointer of i, n2 that of j; φ and δ_stored are symmetric.
        let (i, j, n1, n2) = if id1 < id2 {
            (id1, id2, big_n1, big_n2)
        } else {
            (id2, id1, big_n2, big_n1)
        };
        contacts.push(ContactState {
            i: i as u32,
            j: j as u32,
            n1,
            n2,
            twist,
            delta_stored,
        });
    }
    if wall_dropped > 0 {
        notes.push(format!("{wall_dropped} wall contacts dropped"));
    }
    contacts.sort_by_key(|c| (c.i, c.j));
    if let Some(w) = contacts
        .windows(2)
        .find(|w| (w[0].i, w[0].j) == (w[1].i, w[1].j))
    {
        return Err(err(format!(
            "grains {} and {} hold two contacts: the file is damaged",
            w[0].i, w[0].j
        )));
    }
    let report = ImportReport {
        sim_type,
        material_identifier: id,
        grains: n,
        contacts: contacts.len(),
        walls_dropped: n_walls as usize,
        wall_contacts_dropped: wall_dropped,
        broken_contacts: broken,
        created_contacts: created,
        info_storage: info,
        notes,
    };
    let sample = Sample {
        material: material.params.clone(),
        positions,
        velocities,
        angular_velocities,
        forces,
        torques,
        contacts,
        provenance: Provenance {
            generator: "import-v1_10".into(),
            seed: 0,
            params: serde_json::json!({"source": path.display().to_string(), "report": report}),
            software: Provenance::this_software(),
        },
    };
    super::sample_file::check_sample(&sample, true).map_err(err)?;
    Ok((sample, report))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn c_g_format_matches_printf() {
        assert_eq!(c_format_g2(6e-5), "6e-05");
        assert_eq!(c_format_g2(2.65), "2.6");
        assert_eq!(c_format_g2(20.0), "20");
        assert_eq!(c_format_g2(5.4e11), "5.4e+11");
        assert_eq!(c_format_g2(0.5), "0.5");
    }

    #[test]
    fn silicate_identifier() {
        assert_eq!(
            original_material_identifier(&Material::silicate()),
            "sil60262054"
        );
    }
}
