//! Config files as a base plus small overrides. A file is a JSON object
//! with sections (`"model"`, `"train"`); `"base": "other.json"` (relative to
//! the file) names a file it overrides, recursively. Sections merge key by
//! key, objects recursively, and each resolved section is applied over the
//! code's defaults, so a file states only what differs.

use crate::error::{ModelError, Result};
use serde::de::DeserializeOwned;
use serde::Serialize;
use serde_json::Value;
use std::path::Path;

/// Files a chain of `"base"` references may visit.
const MAX_DEPTH: usize = 8;

/// Reads `path` and the files it is based on, merged (without `"base"`).
pub fn read(path: &Path) -> Result<Value> {
    read_chain(path, 0)
}

fn read_chain(path: &Path, depth: usize) -> Result<Value> {
    let mut v = crate::error::read_json(path)?;
    if !v.is_object() {
        return Err(ModelError::invalid(
            path,
            "expected a JSON object with \"model\" and/or \"train\"",
        ));
    }
    let Some(base) = v.as_object_mut().and_then(|o| o.remove("base")) else {
        return Ok(v);
    };
    let Some(name) = base.as_str() else {
        return Err(ModelError::invalid(
            path,
            format!("base: expected the path of another config file, found {base}"),
        ));
    };
    if depth + 1 >= MAX_DEPTH {
        return Err(ModelError::invalid(
            path,
            format!("base: more than {MAX_DEPTH} files in the chain (a loop?)"),
        ));
    }
    let base_path = path.parent().unwrap_or(Path::new("")).join(name);
    let mut merged = read_chain(&base_path, depth + 1)?;
    merge(&mut merged, v);
    Ok(merged)
}

/// Merges `over` into `base`: objects key by key (recursively), anything
/// else replaced.
pub fn merge(base: &mut Value, over: Value) {
    match (base, over) {
        (Value::Object(b), Value::Object(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) => merge(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

/// The `"model"` and `"train"` sections of the config file at `path`
/// over the given defaults; the defaults themselves without a file.
pub fn model_and_train<M, T>(path: Option<&Path>, model: M, train: T) -> Result<(M, T)>
where
    M: Serialize + DeserializeOwned,
    T: Serialize + DeserializeOwned,
{
    let Some(p) = path else {
        return Ok((model, train));
    };
    let file = read(p)?;
    Ok((
        section(p, &file, "model", &model)?,
        section(p, &file, "train", &train)?,
    ))
}

/// Section `name` of a resolved file applied over `default`; `default`
/// itself when the file has no such section. Errors name the file and the
/// section.
pub fn section<T: Serialize + DeserializeOwned>(
    path: &Path,
    file: &Value,
    name: &str,
    default: &T,
) -> Result<T> {
    let mut v = serde_json::to_value(default).map_err(ModelError::json(path, Some(name)))?;
    if let Some(over) = file.get(name) {
        merge(&mut v, over.clone());
    }
    serde_json::from_value(v).map_err(ModelError::json(path, Some(name)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn overrides_merge_key_by_key_over_the_base_chain() {
        let dir = tempfile::tempdir().unwrap();
        let p = |n: &str| dir.path().join(n);
        std::fs::write(
            p("a.json"),
            r#"{"train": {"lr": 1, "tracker": {"gate": 0.5, "max_age": 3}}, "model": {"w": 1}}"#,
        )
        .unwrap();
        std::fs::write(
            p("b.json"),
            r#"{"base": "a.json", "train": {"tracker": {"gate": 0.7}}}"#,
        )
        .unwrap();
        std::fs::write(
            p("c.json"),
            r#"{"base": "b.json", "model": {"w": 2, "x": [1, 2]}}"#,
        )
        .unwrap();
        assert_eq!(
            read(&p("c.json")).unwrap(),
            json!({"train": {"lr": 1, "tracker": {"gate": 0.7, "max_age": 3}}, "model": {"w": 2, "x": [1, 2]}})
        );
    }

    #[test]
    fn loops_and_bad_bases_are_errors_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a.json");
        std::fs::write(&a, r#"{"base": "a.json"}"#).unwrap();
        assert_eq!(
            read(&a).unwrap_err().to_string(),
            format!(
                "{}: base: more than 8 files in the chain (a loop?)",
                a.display()
            )
        );
        std::fs::write(&a, r#"{"base": 3}"#).unwrap();
        assert_eq!(
            read(&a).unwrap_err().to_string(),
            format!(
                "{}: base: expected the path of another config file, found 3",
                a.display()
            )
        );
        std::fs::write(&a, "[1]").unwrap();
        assert_eq!(
            read(&a).unwrap_err().to_string(),
            format!(
                "{}: expected a JSON object with \"model\" and/or \"train\"",
                a.display()
            )
        );
    }

    #[derive(Debug, PartialEq, Serialize, serde::Deserialize)]
    struct S {
        a: u32,
        b: Vec<u32>,
    }

    #[test]
    fn a_section_applies_over_the_defaults() {
        let d = S { a: 1, b: vec![2] };
        let path = Path::new("f.json");
        let f = json!({"s": {"b": [5, 6]}});
        assert_eq!(
            section(path, &f, "s", &d).unwrap(),
            S {
                a: 1,
                b: vec![5, 6]
            }
        );
        assert_eq!(section(path, &f, "t", &d).unwrap(), d);
        let bad = json!({"s": {"a": "x"}});
        assert_eq!(
            section(path, &bad, "s", &d).unwrap_err().to_string(),
            "f.json: s: invalid type: string \"x\", expected u32"
        );
    }
}
