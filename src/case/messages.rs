//! Messages about malformed case text that name the field and the allowed values, with the
//! offending input cut to [`MAX_ECHO`] characters (a 2 MB string is not echoed whole).
//! - TOML syntax errors (an integer beyond 64 bits: `run.steps = 18446744073709551616`) get
//!   the dotted key of the line they point at: `run.steps`, `particles[3].x`.
//! - Deserialisation errors (wrong type, unknown key or variant) get the full path with array
//!   indices from serde_path_to_error (`particles[3].fixed`, not `particles.fixed`), the value
//!   found there, and for an enum field its allowed values.

use serde::Deserialize;
use toml::{Table, Value};

/// Longest piece of user input repeated in a message (characters).
pub const MAX_ECHO: usize = 200;

/// `s` cut to [`MAX_ECHO`] characters, saying how long it was.
pub fn clip(s: &str) -> String {
    clip_to(s, MAX_ECHO)
}

fn clip_to(s: &str, max: usize) -> String {
    let n = s.chars().count();
    if n <= max {
        s.to_string()
    } else {
        let head: String = s.chars().take(max).collect();
        format!("{head}… ({n} characters)")
    }
}

/// Every line of a multi-line message clipped (TOML errors quote the offending line).
pub fn clip_lines(s: &str) -> String {
    s.lines().map(clip).collect::<Vec<_>>().join("\n")
}

/// A TOML syntax error of `text`, with the key it points at when one can be found.
pub fn toml_syntax(text: &str, e: &toml::de::Error) -> String {
    let mut msg = clip_lines(e.to_string().trim_end());
    let key = e.span().and_then(|s| key_at(text, s.start));
    if e.message().contains("i128") || e.message().contains("overflow") {
        msg += "\nTOML integers lie in [-9223372036854775808, 9223372036854775807]";
    }
    match key {
        Some(k) => format!("`{}`: {msg}", clip(&k)),
        None => msg,
    }
}

/// The dotted key of the `key = value` line holding byte `offset`: the last `[table]` or
/// `[[array]]` header above it (with the array index) and the key on the line.
fn key_at(text: &str, offset: usize) -> Option<String> {
    let offset = offset.min(text.len());
    let start = text[..offset].rfind('\n').map_or(0, |i| i + 1);
    let line = text[start..].lines().next().unwrap_or("");
    let (key, _) = line.split_once('=')?;
    let key = unquote(key.trim());
    if key.is_empty() {
        return None;
    }
    let mut section = String::new();
    let mut counts: std::collections::HashMap<String, usize> = Default::default();
    for l in text[..start].lines() {
        let l = l.trim();
        if let Some(name) = l.strip_prefix("[[").and_then(|r| r.split("]]").next()) {
            let name = unquote(name.trim());
            let k = counts.entry(name.clone()).or_insert(0);
            section = format!("{name}[{k}]");
            *k += 1;
        } else if let Some(name) = l.strip_prefix('[').and_then(|r| r.split(']').next()) {
            section = unquote(name.trim());
        }
    }
    Some(if section.is_empty() {
        key
    } else {
        format!("{section}.{key}")
    })
}

fn unquote(s: &str) -> String {
    s.trim_matches(|c| c == '"' || c == '\'').to_string()
}

/// A deserialisation error at `path` of `table`: the path, the value there and, for an enum
/// field, the allowed values.
pub fn deserialize_error(table: &Table, path: &str, message: &str) -> String {
    let mut msg = format!("`{}`", clip(path));
    if let Some(v) = value_at(table, path) {
        msg += &format!(" = {}", clip(&inline(v)));
    }
    match enum_values(path) {
        // serde's own "unknown variant `x`, expected `a` or `b`" already lists them; for a
        // value of another type (`boundary.y = 1`) toml says "invalid type: unit variant,
        // expected string only", which helps nobody.
        Some(allowed) if !message.contains("expected `") => {
            msg += &format!(": must be a string, one of {allowed}")
        }
        _ => msg += &format!(": {}", clip_lines(message)),
    }
    msg
}

/// The value at a serde_path_to_error path (`particles[3].fixed`) of a TOML table.
fn value_at<'a>(table: &'a Table, path: &str) -> Option<&'a Value> {
    let mut node: Option<&Value> = None;
    for part in path.split('.') {
        let (name, indices) = match part.find('[') {
            Some(i) => (&part[..i], &part[i..]),
            None => (part, ""),
        };
        let mut v = match node {
            None => table.get(name)?,
            Some(Value::Table(t)) => t.get(name)?,
            Some(_) => return None,
        };
        for idx in indices.split('[').skip(1) {
            let k: usize = idx.trim_end_matches(']').parse().ok()?;
            v = v.as_array()?.get(k)?;
        }
        node = Some(v);
    }
    node
}

fn inline(v: &Value) -> String {
    match v {
        Value::Table(_) => "a table".into(),
        Value::Array(a) if a.len() > 8 => format!("an array of {} values", a.len()),
        other => other.to_string(),
    }
}

/// The allowed values of an enum field, as serde lists them for an unknown variant.
fn enum_values(path: &str) -> Option<String> {
    // The field without indices: `obstacles[2].shape` → `obstacles.shape`.
    let field: String = path
        .split('.')
        .map(|p| p.split('[').next().unwrap_or(p))
        .collect::<Vec<_>>()
        .join(".");
    fn expected<'de, T: Deserialize<'de>>() -> Option<String> {
        let probe = serde::de::value::StrDeserializer::<serde::de::value::Error>::new("\u{1}");
        let e = T::deserialize(probe).err()?.to_string();
        // "expected one of `a`, `b`, `c`" or "expected `a` or `b`": the list alone, which the
        // message introduces with its own "one of".
        e.split_once("expected ")
            .map(|(_, rest)| rest.trim_start_matches("one of ").to_string())
    }
    use crate::case::{BackendChoice, InitialKind, Precision, SceneKind, SolidFractionMethod};
    match field.as_str() {
        "boundary.x" | "boundary.y" => expected::<crate::fluid::BoundaryKind>(),
        "domain.units" => expected::<crate::units::UnitSystem>(),
        "initial.kind" => expected::<InitialKind>(),
        "run.backend" => expected::<BackendChoice>(),
        "run.precision" => expected::<Precision>(),
        "run.collision" => expected::<crate::fluid::CollisionKind>(),
        "scene.kind" => expected::<SceneKind>(),
        "scene.rock_shape" => expected::<crate::case::RockShapeKind>(),
        "obstacles.solid" => expected::<crate::case::SolidPixels>(),
        "coupling.solid_fraction" => expected::<SolidFractionMethod>(),
        "coupling.obstacles" => expected::<crate::case::ObstacleCoupling>(),
        "dem.normal_force" => expected::<crate::dem::NormalForce>(),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_of_lines_with_sections_and_arrays() {
        let text = "a = 1\n[run]\nsteps = 5\n[[particles]]\nx = 1\n[[particles]]\nx = 2\n";
        assert_eq!(key_at(text, 2).as_deref(), Some("a"));
        assert_eq!(
            key_at(text, text.find("steps").unwrap() + 9).as_deref(),
            Some("run.steps")
        );
        assert_eq!(
            key_at(text, text.rfind("x = 2").unwrap()).as_deref(),
            Some("particles[1].x")
        );
        assert_eq!(key_at(text, text.find("[run]").unwrap()), None);
    }

    #[test]
    fn clip_cuts_long_input() {
        let long = "x".repeat(5000);
        let c = clip(&long);
        assert!(c.chars().count() < MAX_ECHO + 30, "{c}");
        assert!(c.ends_with("(5000 characters)"));
        assert_eq!(clip("short"), "short");
    }

    #[test]
    fn enum_fields_list_their_values() {
        assert_eq!(
            enum_values("boundary.y").as_deref(),
            Some("`periodic` or `wall`")
        );
        assert!(enum_values("run.precision").unwrap().contains("`f64`"));
        let three = enum_values("initial.kind").unwrap();
        assert!(!three.starts_with("one of"), "{three}");
        assert_eq!(enum_values("fluid.viscosity"), None);
    }
}
