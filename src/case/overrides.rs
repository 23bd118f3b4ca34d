//! `--set key=value`: override any case field by dotted path, value written in TOML
//! (`fluid.body_force=[1e-6,0]`, `obstacles.0.radius=4`, `run.backend=cpu`).

use toml::{Table, Value};

/// Applies one `path=value` override to a parsed case table; the error says why not.
/// A missing component is created: an array when the next component is an index
/// (`obstacles.0.radius` on a case without obstacles), else a table.
pub fn apply_override(table: &mut Table, arg: &str) -> Result<(), String> {
    let err = |reason: String| reason;
    let (path, raw) = arg
        .split_once('=')
        .ok_or_else(|| err("expected key=value, e.g. fluid.yield_stress=2e-6".into()))?;
    let keys: Vec<&str> = path.trim().split('.').collect();
    if keys.iter().any(|k| k.is_empty()) {
        return Err(err(format!("empty component in key path `{path}`")));
    }
    let value = parse_value(raw.trim())?;
    let (last, parents) = keys.split_last().expect("split gives one key");
    let mut root = Value::Table(std::mem::take(table));
    let result = set_path(&mut root, parents, last, value).map_err(err);
    if let Value::Table(t) = root {
        *table = t;
    }
    result
}

fn set_path(root: &mut Value, parents: &[&str], last: &str, value: Value) -> Result<(), String> {
    let mut node = root;
    for (k, key) in parents.iter().enumerate() {
        let next = parents.get(k + 1).unwrap_or(&last);
        node = descend(node, key, is_index(next), &parents[..k])?;
    }
    set(node, last, value, parents)
}

/// A component of digits only is an array index (however large: a too-large one is out of
/// range, not a table key).
fn is_index(key: &str) -> bool {
    !key.is_empty() && key.bytes().all(|b| b.is_ascii_digit())
}

/// The index `key` into an array of `len` under `parents`; appending (index = len) is allowed.
fn index(key: &str, len: usize, parents: &[&str]) -> Result<usize, String> {
    let array = if parents.is_empty() {
        "the case".to_string()
    } else {
        format!("`{}`", parents.join("."))
    };
    let out_of_range = || {
        format!(
            "index {} of {array} is out of range: allowed 0 to {len} (the array has {len} entries; index {len} appends one)",
            crate::case::messages::clip(key)
        )
    };
    if !is_index(key) {
        return Err(format!(
            "`{}` is not an array index: {array} is an array, allowed 0 to {len}",
            crate::case::messages::clip(key)
        ));
    }
    match key.parse::<usize>() {
        Ok(i) if i <= len => Ok(i),
        _ => Err(out_of_range()),
    }
}

fn parse_value(raw: &str) -> Result<Value, String> {
    match format!("v = {raw}").parse::<Table>() {
        Ok(mut t) => Ok(t.remove("v").unwrap_or_else(|| Value::String(raw.into()))),
        Err(_) if looks_like_integer(raw) => Err(format!(
            "`{}` does not fit in a TOML integer: allowed [-9223372036854775808, 9223372036854775807]",
            crate::case::messages::clip(raw)
        )),
        // Bare words such as `cpu` are taken as strings.
        Err(_) => Ok(Value::String(raw.to_string())),
    }
}

fn looks_like_integer(raw: &str) -> bool {
    let digits = raw.strip_prefix(['+', '-']).unwrap_or(raw);
    !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit() || b == b'_')
}

fn descend<'a>(
    node: &'a mut Value,
    key: &str,
    next_is_index: bool,
    parents: &[&str],
) -> Result<&'a mut Value, String> {
    let empty = || {
        if next_is_index {
            Value::Array(Vec::new())
        } else {
            Value::Table(Table::new())
        }
    };
    match node {
        Value::Table(t) => Ok(t.entry(key.to_string()).or_insert_with(empty)),
        Value::Array(a) => {
            let idx = index(key, a.len(), parents)?;
            if idx == a.len() {
                a.push(empty());
            }
            Ok(&mut a[idx])
        }
        _ => Err(format!(
            "`{key}` is inside a value that is not a table or array"
        )),
    }
}

fn set(node: &mut Value, key: &str, value: Value, parents: &[&str]) -> Result<(), String> {
    match node {
        Value::Table(t) => {
            t.insert(key.to_string(), value);
            Ok(())
        }
        Value::Array(a) => {
            let idx = index(key, a.len(), parents)?;
            if idx == a.len() {
                a.push(value);
            } else {
                a[idx] = value;
            }
            Ok(())
        }
        _ => Err(format!("cannot set `{key}` inside a plain value")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn creates_arrays_for_index_paths_and_parses_values() {
        let mut t: Table = "[fluid]\nviscosity = 0.1\n".parse().unwrap();
        apply_override(&mut t, "obstacles.0.radius=4").unwrap();
        apply_override(&mut t, "obstacles.0.shape=circle").unwrap();
        apply_override(&mut t, "fluid.body_force=[1e-6, 0]").unwrap();
        assert_eq!(t["obstacles"][0]["radius"].as_integer(), Some(4));
        assert_eq!(t["obstacles"][0]["shape"].as_str(), Some("circle"));
        assert_eq!(t["fluid"]["body_force"][0].as_float(), Some(1e-6));
        assert!(apply_override(&mut t, "fluid..viscosity=1").is_err());
        assert!(apply_override(&mut t, "obstacles.5.x=1").is_err());
        let e = apply_override(&mut t, "particles.99999999999999999999.x=1").unwrap_err();
        assert!(
            e.contains("`particles`") && e.contains("allowed 0 to 0"),
            "{e}"
        );
        let e = apply_override(&mut t, "run.steps=18446744073709551616").unwrap_err();
        assert!(e.contains("9223372036854775807"), "{e}");
    }
}
