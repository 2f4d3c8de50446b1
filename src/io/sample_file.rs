//! The dustcal sample file, `.dcs` (format described in `docs/sample-format.md`).
//!
//! ```text
//! DUSTCAL-SAMPLE\n
//! format_version=1\n
//! header_bytes=<n>\n
//! <n bytes of JSON header>\n
//! <payload: little-endian arrays, sizes given in the header>
//! ```
//! Every `Sample` field is stored; floats bit for bit. Written atomically.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::engine::neighbors::HashGrid;
use crate::error::InputError;
use crate::material::{Material, MaterialParams};
use crate::sample::{ContactState, Provenance, Sample};
use nalgebra::Vector3;

/// First line of every file.
pub const MAGIC: &str = "DUSTCAL-SAMPLE";
/// The version this code writes (and the newest it reads).
pub const FORMAT_VERSION: u32 = 1;
/// Conventional file extension.
pub const EXTENSION: &str = "dcs";
/// A pair not in the contact list may overlap at most this many δ₀.
pub const MAX_OVERLAP_NO_CONTACT_DELTA0: f64 = 1.1;
/// No pair may overlap more than this many δ₀.
pub const MAX_OVERLAP_DELTA0: f64 = 10.0;

/// The JSON header.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Header {
    pub format: String,
    pub format_version: u32,
    pub grains: u64,
    pub contacts: u64,
    pub has_forces: bool,
    pub has_torques: bool,
    pub material: MaterialParams,
    pub provenance: Provenance,
    /// Units of each stored quantity.
    pub units: BTreeMap<String, String>,
    /// Names of the payload arrays, in order.
    pub layout: Vec<String>,
    pub payload_bytes: u64,
    /// FNV-1a 64-bit hash of the payload, hex.
    pub payload_fnv1a64: String,
}

/// FNV-1a 64 (Fowler–Noll–Vo), a cheap corruption check: the checkpoints' hash.
use dustcal_persist::fnv1a64;

fn layout() -> Vec<String> {
    [
        "positions f64[grains][3]",
        "velocities f64[grains][3]",
        "angular_velocities f64[grains][3]",
        "forces f64[grains if has_forces else 0][3]",
        "torques f64[grains if has_torques else 0][3]",
        "contact_ij u32[contacts][2]",
        "contact_n1 f64[contacts][3]",
        "contact_n2 f64[contacts][3]",
        "contact_twist f64[contacts]",
        "contact_delta_stored f64[contacts]",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

fn units() -> BTreeMap<String, String> {
    [
        ("positions", "cm"),
        ("velocities", "cm s^-1"),
        ("angular_velocities", "rad s^-1"),
        ("forces", "dyn"),
        ("torques", "dyn cm"),
        (
            "contact_n1",
            "unit vector (pointer of grain i, space frame)",
        ),
        (
            "contact_n2",
            "unit vector (pointer of grain j, space frame)",
        ),
        ("contact_twist", "rad"),
        ("contact_delta_stored", "cm"),
        (
            "material",
            "see MaterialParams field names (um, g cm^-3, mJ m^-2, GPa, nm, s, g s^-1)",
        ),
    ]
    .iter()
    .map(|(a, b)| (a.to_string(), b.to_string()))
    .collect()
}

fn payload_len(n: u64, c: u64, forces: bool, torques: bool) -> Option<u64> {
    let vecs = 3u64
        .checked_add(forces as u64 + torques as u64)?
        .checked_mul(n)?;
    vecs.checked_mul(24)?
        .checked_add(c.checked_mul(8 + 48 + 16)?)
}

/// The file's bytes.
pub fn encode(sample: &Sample) -> Vec<u8> {
    let n = sample.len();
    let has_forces = !sample.forces.is_empty();
    let has_torques = !sample.torques.is_empty();
    let mut payload = Vec::with_capacity(
        payload_len(
            n as u64,
            sample.contacts.len() as u64,
            has_forces,
            has_torques,
        )
        .unwrap_or(0) as usize,
    );
    let mut put_vecs = |v: &[Vector3<f64>]| {
        v.iter()
            .for_each(|x| (0..3).for_each(|k| payload.extend_from_slice(&x[k].to_le_bytes())))
    };
    put_vecs(&sample.positions);
    put_vecs(&sample.velocities);
    put_vecs(&sample.angular_velocities);
    put_vecs(&sample.forces);
    put_vecs(&sample.torques);
    for c in &sample.contacts {
        payload.extend_from_slice(&c.i.to_le_bytes());
        payload.extend_from_slice(&c.j.to_le_bytes());
    }
    let mut put = |x: f64| payload.extend_from_slice(&x.to_le_bytes());
    sample
        .contacts
        .iter()
        .for_each(|c| (0..3).for_each(|k| put(c.n1[k])));
    sample
        .contacts
        .iter()
        .for_each(|c| (0..3).for_each(|k| put(c.n2[k])));
    sample.contacts.iter().for_each(|c| put(c.twist));
    sample.contacts.iter().for_each(|c| put(c.delta_stored));
    let header = Header {
        format: "dustcal-sample".into(),
        format_version: FORMAT_VERSION,
        grains: n as u64,
        contacts: sample.contacts.len() as u64,
        has_forces,
        has_torques,
        material: sample.material.clone(),
        provenance: sample.provenance.clone(),
        units: units(),
        layout: layout(),
        payload_bytes: payload.len() as u64,
        payload_fnv1a64: format!("{:016x}", fnv1a64(&payload)),
    };
    let json = serde_json::to_string_pretty(&header).expect("header serialises");
    let mut out = format!(
        "{MAGIC}\nformat_version={FORMAT_VERSION}\nheader_bytes={}\n",
        json.len()
    )
    .into_bytes();
    out.extend_from_slice(json.as_bytes());
    out.push(b'\n');
    out.extend_from_slice(&payload);
    out
}

/// Writes `sample` to `path` atomically (temporary file, fsync, rename).
pub fn write_sample(path: &Path, sample: &Sample) -> Result<(), InputError> {
    if sample.velocities.len() != sample.len() || sample.angular_velocities.len() != sample.len() {
        return Err(InputError::file(
            path,
            "velocities/angular velocities do not match the number of grains: not written",
        ));
    }
    for (name, v) in [("forces", &sample.forces), ("torques", &sample.torques)] {
        if !v.is_empty() && v.len() != sample.len() {
            return Err(InputError::file(
                path,
                format!(
                    "{name} has {} entries for {} grains: not written",
                    v.len(),
                    sample.len()
                ),
            ));
        }
    }
    super::atomic::write_atomic(path, &encode(sample)).map_err(|e| {
        InputError::file(
            path,
            format!(
                "cannot write the sample file: {e} (check the directory exists and is writable)"
            ),
        )
    })
}

/// What the loader checks beyond the format.
#[derive(Debug, Clone, Default)]
pub struct ReadOptions<'a> {
    /// Reject the file unless its material equals this one.
    pub expected_material: Option<&'a MaterialParams>,
    /// Skip the overlap check (default: check).
    pub skip_overlap_check: bool,
}

/// Reads and checks a sample file; `expected` rejects a file of another material.
pub fn read_sample(path: &Path, expected: Option<&MaterialParams>) -> Result<Sample, InputError> {
    read_sample_with(
        path,
        &ReadOptions {
            expected_material: expected,
            skip_overlap_check: false,
        },
    )
}

/// [`read_sample`] with options.
pub fn read_sample_with(path: &Path, options: &ReadOptions) -> Result<Sample, InputError> {
    let bytes = std::fs::read(path)
        .map_err(|e| InputError::file(path, format!("cannot read the sample file: {e}")))?;
    decode(&bytes, path, options)
}

fn take_line<'a>(bytes: &'a [u8], pos: &mut usize) -> Option<&'a str> {
    let rest = bytes.get(*pos..)?;
    let end = rest.iter().take(256).position(|&b| b == b'\n')?;
    *pos += end + 1;
    std::str::from_utf8(&rest[..end]).ok()
}

/// Decodes and checks file bytes (`path` only names the file in errors).
pub fn decode(bytes: &[u8], path: &Path, options: &ReadOptions) -> Result<Sample, InputError> {
    let err = |m: String| InputError::file(path, m);
    let mut pos = 0usize;
    let first = take_line(bytes, &mut pos);
    if first != Some(MAGIC) {
        if bytes.starts_with(b"DATA_FILE_VERSION") {
            return Err(err("this is a sample file of the original C++ code, not a dustcal sample: use method = \"import\" instead of \"load\"".into()));
        }
        return Err(err(format!(
            "not a dustcal sample file (the first line must be `{MAGIC}`): give a .dcs file written by dustcal"
        )));
    }
    let version = take_line(bytes, &mut pos)
        .and_then(|l| l.strip_prefix("format_version="))
        .and_then(|v| v.parse::<u32>().ok())
        .ok_or_else(|| {
            err(
                "the second line must be `format_version=<n>`: the file is damaged; regenerate it"
                    .into(),
            )
        })?;
    if version != FORMAT_VERSION {
        return Err(err(if version > FORMAT_VERSION {
            format!(
                "format_version {version} is newer than this dustcal reads ({FORMAT_VERSION}): update dustcal"
            )
        } else {
            format!(
                "format_version {version} is not supported (this dustcal reads {FORMAT_VERSION}): regenerate the sample"
            )
        }));
    }
    let hlen = take_line(bytes, &mut pos)
        .and_then(|l| l.strip_prefix("header_bytes="))
        .and_then(|v| v.parse::<usize>().ok())
        .ok_or_else(|| {
            err(
                "the third line must be `header_bytes=<n>`: the file is damaged; regenerate it"
                    .into(),
            )
        })?;
    let json = bytes.get(pos..pos.saturating_add(hlen)).ok_or_else(|| {
        err("the file ends inside its header: it is truncated; regenerate or copy it again".into())
    })?;
    let header: Header = serde_json::from_slice(json).map_err(|e| {
        err(format!(
            "the JSON header is invalid ({e}): the file is damaged; regenerate it"
        ))
    })?;
    pos += hlen;
    if bytes.get(pos) != Some(&b'\n') {
        return Err(err("the header is not followed by a newline: the file is damaged or truncated; regenerate it".into()));
    }
    pos += 1;
    if header.format != "dustcal-sample" || header.format_version != version {
        return Err(err("the header's format/format_version disagree with the first lines: the file is damaged; regenerate it".into()));
    }
    let payload = &bytes[pos..];
    let want = payload_len(
        header.grains,
        header.contacts,
        header.has_forces,
        header.has_torques,
    )
    .filter(|&w| w == header.payload_bytes)
    .ok_or_else(|| {
        err("the header's sizes are inconsistent: the file is damaged; regenerate it".into())
    })?;
    if (payload.len() as u64) < want {
        return Err(err(format!(
            "the file is truncated: {} of {want} payload bytes present; regenerate it or copy it again",
            payload.len()
        )));
    }
    if payload.len() as u64 > want {
        return Err(err(format!(
            "{} unexpected bytes after the payload: the file is damaged; regenerate it",
            payload.len() as u64 - want
        )));
    }
    if format!("{:016x}", fnv1a64(payload)) != header.payload_fnv1a64 {
        return Err(err("the payload checksum does not match: the file is corrupted; regenerate it or copy it again".into()));
    }
    if let Some(expected) = options.expected_material
        && *expected != header.material
    {
        let a = serde_json::to_value(expected).unwrap_or_default();
        let b = serde_json::to_value(&header.material).unwrap_or_default();
        let diff: Vec<String> = a
            .as_object()
            .into_iter()
            .flatten()
            .filter(|(k, v)| b.get(k.as_str()) != Some(v))
            .map(|(k, v)| {
                format!(
                    "{k}: file {} vs scene {v}",
                    b.get(k.as_str()).cloned().unwrap_or_default()
                )
            })
            .collect();
        return Err(err(format!(
            "the sample was made with a different material ({}): use the sample's material in the scene or regenerate the sample",
            diff.join(", ")
        )));
    }

    let n = header.grains as usize;
    let c = header.contacts as usize;
    let mut off = 0usize;
    let mut f64s = |count: usize| -> Vec<f64> {
        let v = payload[off..off + 8 * count]
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
            .collect();
        off += 8 * count;
        v
    };
    let to_vecs = |v: Vec<f64>| -> Vec<Vector3<f64>> {
        v.chunks_exact(3)
            .map(|x| Vector3::new(x[0], x[1], x[2]))
            .collect()
    };
    let positions = to_vecs(f64s(3 * n));
    let velocities = to_vecs(f64s(3 * n));
    let angular_velocities = to_vecs(f64s(3 * n));
    let forces = to_vecs(f64s(if header.has_forces { 3 * n } else { 0 }));
    let torques = to_vecs(f64s(if header.has_torques { 3 * n } else { 0 }));
    let ids: Vec<u32> = payload[off..off + 8 * c]
        .chunks_exact(4)
        .map(|b| u32::from_le_bytes(b.try_into().unwrap()))
        .collect();
    off += 8 * c;
    let mut f64s = |count: usize| -> Vec<f64> {
        let v = payload[off..off + 8 * count]
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
            .collect();
        off += 8 * count;
        v
    };
    let n1 = to_vecs(f64s(3 * c));
    let n2 = to_vecs(f64s(3 * c));
    let twist = f64s(c);
    let delta = f64s(c);
    let contacts: Vec<ContactState> = (0..c)
        .map(|k| ContactState {
            i: ids[2 * k],
            j: ids[2 * k + 1],
            n1: n1[k],
            n2: n2[k],
            twist: twist[k],
            delta_stored: delta[k],
        })
        .collect();
    let sample = Sample {
        material: header.material,
        positions,
        velocities,
        angular_velocities,
        forces,
        torques,
        contacts,
        provenance: header.provenance,
    };
    check_sample(&sample, !options.skip_overlap_check).map_err(err)?;
    Ok(sample)
}

/// Physical checks of a sample: finite numbers, a valid sorted contact list and no
/// overlap beyond the limits (see the constants). Errors say what is wrong and the fix.
pub fn check_sample(sample: &Sample, overlaps: bool) -> Result<(), String> {
    if sample.is_empty() {
        return Err(
            "the sample holds no grains: nothing to simulate; generate it again with a larger size_um or target_phi"
                .into(),
        );
    }
    let named: [(&str, &Vec<Vector3<f64>>); 5] = [
        ("positions", &sample.positions),
        ("velocities", &sample.velocities),
        ("angular_velocities", &sample.angular_velocities),
        ("forces", &sample.forces),
        ("torques", &sample.torques),
    ];
    for (name, v) in named {
        if let Some(i) = v.iter().position(|x| !x.iter().all(|c| c.is_finite())) {
            return Err(format!(
                "{name} of grain {i} is not finite (NaN or infinite): the sample is broken; regenerate it"
            ));
        }
    }
    let n = sample.len() as u32;
    for (k, c) in sample.contacts.iter().enumerate() {
        if !(c.i < c.j && c.j < n) {
            return Err(format!(
                "contact {k} ({}, {}) is not a valid pair i < j < {n}: the file is damaged; regenerate it",
                c.i, c.j
            ));
        }
        if k > 0 && (sample.contacts[k - 1].i, sample.contacts[k - 1].j) >= (c.i, c.j) {
            return Err(format!(
                "contact {k} ({}, {}) is out of order or duplicated: contacts must be sorted by (i, j); regenerate the file",
                c.i, c.j
            ));
        }
        if !(c.n1.iter().chain(c.n2.iter()).all(|x| x.is_finite())
            && c.twist.is_finite()
            && c.delta_stored.is_finite())
        {
            return Err(format!(
                "contact {k} ({}, {}) holds a non-finite value: the sample is broken; regenerate it",
                c.i, c.j
            ));
        }
    }
    if !overlaps || sample.is_empty() {
        return Ok(());
    }
    let m = Material::new(sample.material.clone())
        .map_err(|e| format!("the stored material is invalid ({e}); regenerate the sample"))?;
    let (r, d0) = (m.radius, m.pair.delta0);
    let grid = HashGrid::from_points(2.0 * r, &sample.positions);
    for (i, p) in sample.positions.iter().enumerate() {
        for j in grid.within(&sample.positions, p, 2.0 * r) {
            if (j as usize) <= i {
                continue;
            }
            let overlap = 2.0 * r - (sample.positions[j as usize] - p).norm();
            let listed = sample
                .contacts
                .binary_search_by(|c| (c.i, c.j).cmp(&(i as u32, j)))
                .is_ok();
            let limit = if listed {
                MAX_OVERLAP_DELTA0
            } else {
                MAX_OVERLAP_NO_CONTACT_DELTA0
            };
            if overlap > limit * d0 {
                return Err(format!(
                    "grains {i} and {j} overlap by {:.3} nm, more than {limit} δ₀ = {:.3} nm{}: the sample is not physical; regenerate or relax it",
                    overlap * 1e7,
                    limit * d0 * 1e7,
                    if listed {
                        ""
                    } else {
                        " without a stored contact"
                    }
                ));
            }
        }
    }
    Ok(())
}
