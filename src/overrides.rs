//! Dotted-path overrides of a TOML table (`{ "sample.m1" = 0.5 }`): how sweeps, profiles and
//! the calibration stages vary a scene or a file without copying it.

use crate::error::InputError;

/// Sets `path` (dotted, e.g. `experiment.push.speed_cm_s`) in `t` to `v`, creating the
/// tables on the way.
pub fn set_path(t: &mut toml::Table, path: &str, v: toml::Value) -> Result<(), InputError> {
    if path.split('.').any(str::is_empty) {
        return Err(InputError::invalid(
            format!("set.{path}"),
            "has an empty key: a dotted path names a key between every two dots",
        ));
    }
    let mut parts = path.split('.').peekable();
    let mut cur = t;
    while let Some(k) = parts.next() {
        if parts.peek().is_none() {
            cur.insert(k.to_string(), v);
            return Ok(());
        }
        let e = cur
            .entry(k.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = e.as_table_mut().ok_or_else(|| {
            InputError::invalid(format!("set.{path}"), format!("`{k}` is not a table"))
        })?;
    }
    Err(InputError::invalid("set", "empty key"))
}

/// Applies every `path = value` of `set` to `t`, in order.
pub fn apply(t: &mut toml::Table, set: &toml::Table) -> Result<(), InputError> {
    for (k, v) in set {
        set_path(t, k, v.clone())?;
    }
    Ok(())
}
