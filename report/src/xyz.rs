//! Reading extended XYZ (the `trajectory.xyz` of a grain run, `docs/outputs.md`): per frame
//! a count line, a header line of `key=value` pairs (values may be double-quoted, with
//! spaces inside and `\"` for a quote; a bare key is a flag, `T`) whose `Properties` key
//! spells the columns as `name:type:count` triples (`species:S:1:pos:R:3:…`), then one line
//! per entry. Only what the report draws needs this: no arrays in braces, no lattice maths.

use std::collections::BTreeMap;
use std::path::Path;

use crate::error::ReportError;

/// One column group of a frame, e.g. `pos:R:3`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Property {
    pub name: String,
    /// `S` (string), `R` (real), `I` (integer) or `L` (logical).
    pub kind: char,
    /// Columns it spans.
    pub width: usize,
}

/// One frame: its header keys and its entries as text cells.
#[derive(Debug, Clone, Default)]
pub struct Frame {
    /// Header keys with their values (quotes removed).
    pub info: BTreeMap<String, String>,
    pub properties: Vec<Property>,
    /// One row of cells per entry.
    pub rows: Vec<Vec<String>>,
}

/// The `Properties` a header without one has (plain XYZ).
const DEFAULT_PROPERTIES: &str = "species:S:1:pos:R:3";

/// The `key=value` pairs of an extended-XYZ header line.
pub fn parse_header(line: &str) -> Result<BTreeMap<String, String>, String> {
    let mut out = BTreeMap::new();
    let mut chars = line.chars().peekable();
    loop {
        while chars.next_if(|c| c.is_whitespace()).is_some() {}
        if chars.peek().is_none() {
            return Ok(out);
        }
        let mut key = String::new();
        while let Some(c) = chars.next_if(|c| !c.is_whitespace() && *c != '=') {
            key.push(c);
        }
        if key.is_empty() {
            return Err(format!("a value without a key in `{line}`"));
        }
        if chars.next_if_eq(&'=').is_none() {
            out.insert(key, "T".into());
            continue;
        }
        let mut value = String::new();
        if chars.next_if_eq(&'"').is_some() {
            loop {
                match chars.next() {
                    None => return Err(format!("the value of `{key}` lacks its closing quote")),
                    Some('"') => break,
                    Some('\\') => match chars.next() {
                        Some(c) => value.push(c),
                        None => {
                            return Err(format!("the value of `{key}` lacks its closing quote"));
                        }
                    },
                    Some(c) => value.push(c),
                }
            }
        } else {
            while let Some(c) = chars.next_if(|c| !c.is_whitespace()) {
                value.push(c);
            }
        }
        out.insert(key, value);
    }
}

/// The column groups of a `Properties` value.
pub fn parse_properties(spec: &str) -> Result<Vec<Property>, String> {
    let parts: Vec<&str> = spec.split(':').collect();
    if !parts.len().is_multiple_of(3) || parts.is_empty() {
        return Err(format!(
            "Properties `{spec}` is not a list of name:type:count triples"
        ));
    }
    parts
        .chunks(3)
        .map(|t| {
            let kind = match t[1] {
                "S" | "R" | "I" | "L" => t[1].chars().next().unwrap_or('S'),
                k => {
                    return Err(format!(
                        "Properties `{spec}`: type `{k}` of `{}` is not S, R, I or L",
                        t[0]
                    ));
                }
            };
            let width = t[2]
                .parse::<usize>()
                .ok()
                .filter(|&w| w > 0)
                .ok_or_else(|| {
                    format!(
                        "Properties `{spec}`: count `{}` of `{}` is not a positive integer",
                        t[2], t[0]
                    )
                })?;
            Ok(Property {
                name: t[0].to_string(),
                kind,
                width,
            })
        })
        .collect()
}

impl Frame {
    /// Entries of the frame.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// The first cell and width of property `name`.
    fn span(&self, name: &str) -> Option<(usize, usize)> {
        let mut at = 0;
        for p in &self.properties {
            if p.name == name {
                return Some((at, p.width));
            }
            at += p.width;
        }
        None
    }

    pub fn has(&self, name: &str) -> bool {
        self.span(name).is_some()
    }

    /// Component `component` of property `name` for every entry as numbers (a cell that is
    /// not a number is an error).
    pub fn f64s(&self, name: &str, component: usize) -> Result<Vec<f64>, String> {
        let (at, width) = self.span(name).ok_or_else(|| {
            format!(
                "no property `{name}` (have: {})",
                self.properties
                    .iter()
                    .map(|p| p.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })?;
        if component >= width {
            return Err(format!(
                "property `{name}` has {width} component(s), not {}",
                component + 1
            ));
        }
        self.rows
            .iter()
            .enumerate()
            .map(|(i, r)| {
                let c = &r[at + component];
                c.parse::<f64>()
                    .map_err(|_| format!("entry {i}: `{name}` holds `{c}`, not a number"))
            })
            .collect()
    }

    /// A numeric header value (NaN when absent or not a number).
    pub fn info_f64(&self, key: &str) -> f64 {
        self.info
            .get(key)
            .and_then(|v| v.parse().ok())
            .unwrap_or(f64::NAN)
    }

    /// A header value of whitespace-separated numbers (`wall_top_um="0 7.07 0"`).
    pub fn info_vec(&self, key: &str) -> Option<Vec<f64>> {
        self.info
            .get(key)?
            .split_whitespace()
            .map(|v| v.parse().ok())
            .collect()
    }
}

/// Every frame of an extended-XYZ text.
pub fn parse_frames(text: &str, source: &str) -> Result<Vec<Frame>, ReportError> {
    let bad = |line: usize, why: String| ReportError::bad(format!("{source}:{line}"), why);
    let mut lines = text.lines().enumerate().peekable();
    let mut frames = Vec::new();
    loop {
        while lines.next_if(|(_, l)| l.trim().is_empty()).is_some() {}
        let Some((k, count)) = lines.next() else {
            return Ok(frames);
        };
        let n: usize = count
            .trim()
            .parse()
            .map_err(|_| bad(k + 1, format!("`{}` is not an entry count", count.trim())))?;
        let (h, header) = lines
            .next()
            .ok_or_else(|| bad(k + 2, "the frame has no header line".into()))?;
        let info = parse_header(header).map_err(|e| bad(h + 1, e))?;
        let spec = info
            .get("Properties")
            .map_or(DEFAULT_PROPERTIES, String::as_str);
        let properties = parse_properties(spec).map_err(|e| bad(h + 1, e))?;
        let width: usize = properties.iter().map(|p| p.width).sum();
        let mut rows = Vec::with_capacity(n);
        for _ in 0..n {
            let (i, l) = lines.next().ok_or_else(|| {
                bad(
                    h + 2 + rows.len(),
                    format!("the frame ends after {} of its {n} entries", rows.len()),
                )
            })?;
            let cells: Vec<String> = l.split_whitespace().map(str::to_string).collect();
            if cells.len() != width {
                return Err(bad(
                    i + 1,
                    format!("{} cells where Properties spells {width}", cells.len()),
                ));
            }
            rows.push(cells);
        }
        frames.push(Frame {
            info,
            properties,
            rows,
        });
    }
}

/// Every frame of an extended-XYZ file.
pub fn read_frames(path: &Path) -> Result<Vec<Frame>, ReportError> {
    let text = std::fs::read_to_string(path).map_err(|e| ReportError::io(path, e))?;
    parse_frames(&text, &path.display().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO_FRAMES: &str = "2\n\
Lattice=\"2 0 0 0 2 0 0 0 2\" Properties=species:S:1:pos:R:3:radius:R:1:n_c:I:1 time_s=0e0 step=0 wall_top_um=\"0.000000 7.500000 0.000000\" pbc=\"F F F\" note=\"say \\\"hi\\\"\" flag\n\
Si 0.0 1.0 2.0 0.6 1\n\
Si 1.2 1.0 2.0 0.6 1\n\
1\n\
Properties=species:S:1:pos:R:3:radius:R:1:n_c:I:1 time_s=1.5e-5 step=300\n\
Si 0.5 -1.0 3.0 0.6 0\n";

    #[test]
    fn headers_with_quoted_values_and_properties_are_read_frame_by_frame() {
        let f = parse_frames(TWO_FRAMES, "t").unwrap();
        assert_eq!(f.len(), 2);
        let a = &f[0];
        assert_eq!(a.len(), 2);
        assert_eq!(a.info["Lattice"], "2 0 0 0 2 0 0 0 2");
        assert_eq!(a.info["pbc"], "F F F");
        assert_eq!(a.info["note"], "say \"hi\"");
        assert_eq!(a.info["flag"], "T");
        assert_eq!(a.info_vec("wall_top_um"), Some(vec![0.0, 7.5, 0.0]));
        assert_eq!(a.info_f64("step"), 0.0);
        assert!(a.info_f64("missing").is_nan());
        assert_eq!(
            a.properties[1],
            Property {
                name: "pos".into(),
                kind: 'R',
                width: 3
            }
        );
        assert_eq!(a.f64s("pos", 0).unwrap(), vec![0.0, 1.2]);
        assert_eq!(a.f64s("pos", 2).unwrap(), vec![2.0, 2.0]);
        assert_eq!(a.f64s("radius", 0).unwrap(), vec![0.6, 0.6]);
        assert_eq!(a.f64s("n_c", 0).unwrap(), vec![1.0, 1.0]);
        assert!(a.f64s("pos", 3).unwrap_err().contains("3 component"));
        assert!(
            a.f64s("velo", 0)
                .unwrap_err()
                .contains("no property `velo`")
        );
        let b = &f[1];
        assert_eq!(b.info_f64("time_s"), 1.5e-5);
        assert_eq!(b.f64s("pos", 1).unwrap(), vec![-1.0]);
    }

    #[test]
    fn broken_files_are_refused_with_the_line() {
        let e = parse_frames("2\nProperties=species:S:1:pos:R:3\nSi 0 0 0\n", "f")
            .unwrap_err()
            .to_string();
        assert!(e.contains("f:4") && e.contains("1 of its 2"), "{e}");
        let e = parse_frames("1\nProperties=species:S:1:pos:R:3\nSi 0 0\n", "f")
            .unwrap_err()
            .to_string();
        assert!(e.contains("f:3") && e.contains("3 cells where"), "{e}");
        let e = parse_frames("1\nProperties=species:S:1:pos:Q:3\nSi 0 0 0\n", "f")
            .unwrap_err()
            .to_string();
        assert!(e.contains("type `Q`"), "{e}");
        let e = parse_frames("1\nname=\"open\nSi 0 0 0\n", "f")
            .unwrap_err()
            .to_string();
        assert!(e.contains("closing quote"), "{e}");
        let e = parse_frames("x\n", "f").unwrap_err().to_string();
        assert!(e.contains("not an entry count"), "{e}");
        // A plain XYZ frame: species and positions.
        let f = parse_frames("1\ncomment-free\nSi 1 2 3\n", "f").unwrap();
        assert_eq!(f[0].f64s("pos", 1).unwrap(), vec![2.0]);
    }
}
