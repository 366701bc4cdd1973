//! Dotted-path overrides (`--set drive.speed_m_s=2.8`) on any serde configuration.
//!
//! The configuration is serialised to a TOML tree with every default filled in, the
//! override is applied to that tree, and the tree is deserialised again, so the same rules
//! (unknown keys are errors, ranges are checked) hold for files and for overrides. A path
//! that names no existing field is an error; the one exception is switching an effect that
//! is `false` on again by setting one of its parameters, which is refused with a hint.

use serde::{de::DeserializeOwned, Serialize};
use toml::Value;

use crate::TwinError;

/// One `key=value` override. The value is parsed as a TOML value (number, bool, string,
/// inline table); anything that does not parse as TOML is taken as a bare string.
#[derive(Debug, Clone, PartialEq)]
pub struct Override {
    pub path: Vec<String>,
    pub value: Value,
}

impl std::str::FromStr for Override {
    type Err = TwinError;

    fn from_str(text: &str) -> Result<Self, TwinError> {
        let (key, raw) = text.split_once('=').ok_or_else(|| TwinError::Override {
            text: text.to_string(),
            reason: "expected key=value, e.g. drive.speed_m_s=2.8".into(),
        })?;
        let path: Vec<String> = key.trim().split('.').map(str::to_string).collect();
        if path.iter().any(String::is_empty) {
            return Err(TwinError::Override {
                text: text.to_string(),
                reason: "empty path component".into(),
            });
        }
        let raw = raw.trim();
        let value = parse_toml_value(raw).unwrap_or_else(|| Value::String(raw.to_string()));
        Ok(Override { path, value })
    }
}

/// A TOML value, where non-finite numbers may be spelled as people do (`NaN`, `Inf`,
/// `-infinity`): they are numbers, refused by the range checks, not strings.
fn parse_toml_value(raw: &str) -> Option<Value> {
    let special = match raw.to_ascii_lowercase().as_str() {
        "nan" | "+nan" | "-nan" => Some(f64::NAN),
        "inf" | "+inf" | "infinity" | "+infinity" => Some(f64::INFINITY),
        "-inf" | "-infinity" => Some(f64::NEG_INFINITY),
        _ => None,
    };
    if let Some(x) = special {
        return Some(Value::Float(x));
    }
    let doc: toml::Table = format!("v = {raw}").parse().ok()?;
    doc.get("v").cloned()
}

/// Applies overrides to a configuration and returns the re-validated result. Each
/// override is checked on its own, so an error names the override that caused it.
pub fn apply_overrides<T>(config: &T, overrides: &[Override]) -> Result<T, TwinError>
where
    T: Serialize + DeserializeOwned,
{
    let mut tree = to_value(config)?;
    for o in overrides {
        set_path(&mut tree, o)?;
        from_value::<T>(tree.clone()).map_err(|reason| TwinError::Override {
            text: o.path.join("."),
            reason,
        })?;
    }
    from_value(tree).map_err(|reason| TwinError::Override {
        text: String::new(),
        reason,
    })
}

fn to_value<T: Serialize>(config: &T) -> Result<Value, TwinError> {
    Value::try_from(config).map_err(|e| TwinError::Override {
        text: String::new(),
        reason: format!("configuration does not serialise: {e}"),
    })
}

fn from_value<T: DeserializeOwned>(tree: Value) -> Result<T, String> {
    let text = toml::to_string(&tree).map_err(|e| e.to_string())?;
    toml::from_str(&text).map_err(|e| e.message().to_string())
}

fn set_path(tree: &mut Value, o: &Override) -> Result<(), TwinError> {
    let dotted = o.path.join(".");
    let unknown = |reason: String| TwinError::Override {
        text: dotted.clone(),
        reason,
    };
    let mut node = tree;
    for (depth, key) in o.path.iter().enumerate() {
        let last = depth + 1 == o.path.len();
        let table = match node {
            Value::Table(t) => t,
            Value::Boolean(false) => {
                let parent = o.path[..depth].join(".");
                return Err(unknown(format!(
                    "`{parent}` is switched off; switch it on first with --set {parent}=true"
                )));
            }
            _ => {
                return Err(unknown(format!(
                    "`{}` is a value, not a section",
                    o.path[..depth].join(".")
                )))
            }
        };
        if !table.contains_key(key) {
            let known: Vec<&str> = table.keys().map(String::as_str).collect();
            return Err(unknown(format!(
                "unknown key `{key}`; known keys here: {}",
                known.join(", ")
            )));
        }
        if last {
            let slot = table.get_mut(key).expect("checked above");
            let value = coerce_like(slot, o.value.clone());
            if let Some(reason) = mismatch(slot, &value) {
                return Err(unknown(reason));
            }
            *slot = value;
            return Ok(());
        }
        node = table.get_mut(key).expect("checked above");
    }
    Ok(())
}

/// Why the new value cannot take the existing field's place, if it cannot. A section
/// or an effect (`false` or a table of parameters) takes a bool or a table (the
/// deserialiser then tells an effect from a section); anything else keeps its kind.
fn mismatch(existing: &Value, new: &Value) -> Option<String> {
    let expected = match (existing, new) {
        (Value::Float(_), Value::Float(_))
        | (Value::Integer(_), Value::Integer(_))
        | (Value::String(_), Value::String(_))
        | (Value::Array(_), Value::Array(_))
        | (Value::Datetime(_), Value::Datetime(_))
        | (Value::Boolean(_), Value::Boolean(_))
        | (Value::Table(_) | Value::Boolean(false), Value::Table(_) | Value::Boolean(_)) => {
            return None
        }
        (Value::Table(t), _) => {
            let known: Vec<&str> = t.keys().map(String::as_str).collect();
            return Some(format!(
                "this is a section, not a value: set one of its fields ({}) or, for an effect, true or false; got {}",
                known.join(", "),
                describe(new)
            ));
        }
        (Value::Float(_), _) => "a number",
        (Value::Integer(_), _) => "a whole number",
        (Value::String(_), _) => "a name",
        (Value::Array(_), _) => "a list [a, b, ...]",
        (Value::Datetime(_), _) => "a date",
        (Value::Boolean(false), _) => "true, false or a table { key = value, ... }",
        (Value::Boolean(_), _) => "true or false",
    };
    Some(format!("expected {expected}, got {}", describe(new)))
}

fn describe(value: &Value) -> String {
    match value {
        Value::String(s) => format!("the text `{s}`"),
        Value::Integer(i) => format!("the whole number {i}"),
        Value::Float(x) => format!("the number {x}"),
        Value::Boolean(b) => format!("`{b}`"),
        Value::Table(_) => "a table".into(),
        Value::Array(_) => "a list".into(),
        Value::Datetime(d) => format!("the date {d}"),
    }
}

/// `--set cell.gap_m=4` should mean 4.0, not the integer 4, when the field is a float.
fn coerce_like(existing: &Value, new: Value) -> Value {
    match (existing, new) {
        (Value::Float(_), Value::Integer(i)) => Value::Float(i as f64),
        (_, v) => v,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Scene;

    fn refused(text: &str) -> String {
        let o: Override = text.parse().unwrap();
        Scene::default()
            .with_overrides(&[o])
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn a_refused_override_is_named_with_what_was_expected() {
        for (text, field, says) in [
            (
                "drive.speed_m_s=abc",
                "drive.speed_m_s",
                "expected a number",
            ),
            ("seed=-1", "override `seed`", "-1"),
            ("contact.friction_law=foo", "contact.friction_law", "foo"),
            ("effects.gravity=maybe", "effects.gravity", "true or false"),
            ("drive=3", "drive", "section"),
        ] {
            let e = refused(text);
            assert!(e.contains(field) && e.contains(says), "{text}: {e}");
            assert!(!e.contains("override ``"), "{text}: {e}");
        }
    }

    #[test]
    fn non_finite_spellings_are_numbers_refused_by_the_range_check() {
        for text in [
            "drive.speed_m_s=NaN",
            "drive.speed_m_s=inf",
            "drive.speed_m_s=-Infinity",
        ] {
            let e = refused(text);
            assert!(e.contains("scene field `drive.speed_m_s`"), "{text}: {e}");
            assert!(e.contains("not a finite number"), "{text}: {e}");
        }
    }
}
