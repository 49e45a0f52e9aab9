//! The closed vocabulary of a dataset: thing and stuff categories, predicates.

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use std::collections::HashMap;

/// Thing and stuff categories and predicates, looked up by name and index.
///
/// Category indices run over things first, then stuff. The vocabulary always
/// comes from the data (an annotation file or a scene graph), never from code.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(from = "VocabularyRepr", into = "VocabularyRepr")]
pub struct Vocabulary {
    thing: Vec<String>,
    stuff: Vec<String>,
    predicates: Vec<String>,
    category_index: HashMap<String, usize>,
    predicate_index: HashMap<String, usize>,
    extra: Map<String, Value>,
}

impl PartialEq for Vocabulary {
    fn eq(&self, other: &Self) -> bool {
        self.thing == other.thing
            && self.stuff == other.stuff
            && self.predicates == other.predicates
    }
}

#[derive(Serialize, Deserialize)]
struct VocabularyRepr {
    thing: Vec<String>,
    stuff: Vec<String>,
    predicates: Vec<String>,
    #[serde(flatten)]
    extra: Map<String, Value>,
}

impl From<VocabularyRepr> for Vocabulary {
    fn from(r: VocabularyRepr) -> Self {
        let mut v = Vocabulary::new(r.thing, r.stuff, r.predicates);
        v.extra = r.extra;
        v
    }
}

impl From<Vocabulary> for VocabularyRepr {
    fn from(v: Vocabulary) -> Self {
        VocabularyRepr {
            thing: v.thing,
            stuff: v.stuff,
            predicates: v.predicates,
            extra: v.extra,
        }
    }
}

impl Vocabulary {
    /// Builds a vocabulary; a repeated name resolves to its first index.
    pub fn new(thing: Vec<String>, stuff: Vec<String>, predicates: Vec<String>) -> Self {
        let mut category_index = HashMap::new();
        for (i, name) in thing.iter().chain(stuff.iter()).enumerate() {
            category_index.entry(name.clone()).or_insert(i);
        }
        let mut predicate_index = HashMap::new();
        for (i, name) in predicates.iter().enumerate() {
            predicate_index.entry(name.clone()).or_insert(i);
        }
        Vocabulary {
            thing,
            stuff,
            predicates,
            category_index,
            predicate_index,
            extra: Map::new(),
        }
    }

    /// Builds a vocabulary from string slices (convenient in tests and tools).
    pub fn from_strs(thing: &[&str], stuff: &[&str], predicates: &[&str]) -> Self {
        let own = |v: &[&str]| v.iter().map(|s| s.to_string()).collect();
        Self::new(own(thing), own(stuff), own(predicates))
    }

    /// Thing category names.
    pub fn thing(&self) -> &[String] {
        &self.thing
    }

    /// Stuff category names.
    pub fn stuff(&self) -> &[String] {
        &self.stuff
    }

    /// Predicate names.
    pub fn predicates(&self) -> &[String] {
        &self.predicates
    }

    /// Number of categories (things + stuff).
    pub fn num_categories(&self) -> usize {
        self.thing.len() + self.stuff.len()
    }

    /// Index of a category (things first, then stuff).
    pub fn category_index(&self, name: &str) -> Option<usize> {
        self.category_index.get(name).copied()
    }

    /// Name of the category at `index`.
    pub fn category_name(&self, index: usize) -> Option<&str> {
        if index < self.thing.len() {
            Some(&self.thing[index])
        } else {
            self.stuff.get(index - self.thing.len()).map(String::as_str)
        }
    }

    /// Whether `name` is a thing category.
    pub fn is_thing(&self, name: &str) -> bool {
        self.category_index(name)
            .is_some_and(|i| i < self.thing.len())
    }

    /// Whether `name` is a stuff category.
    pub fn is_stuff(&self, name: &str) -> bool {
        self.category_index(name)
            .is_some_and(|i| i >= self.thing.len())
    }

    /// Index of a predicate.
    pub fn predicate_index(&self, name: &str) -> Option<usize> {
        self.predicate_index.get(name).copied()
    }

    /// Name of the predicate at `index`.
    pub fn predicate_name(&self, index: usize) -> Option<&str> {
        self.predicates.get(index).map(String::as_str)
    }

    /// Named groups of predicates (`"predicate_groups": {"temporal": [...],
    /// ...}` in the vocabulary's JSON), for recall by group. Empty when the
    /// vocabulary has none; entries that are not lists of strings are left
    /// out (`schema::validate` reports them).
    pub fn predicate_groups(&self) -> std::collections::BTreeMap<String, Vec<String>> {
        let mut out = std::collections::BTreeMap::new();
        if let Some(Value::Object(m)) = self.extra.get("predicate_groups") {
            for (name, v) in m {
                if let Some(list) = v.as_array() {
                    let names: Option<Vec<String>> = list
                        .iter()
                        .map(|x| x.as_str().map(str::to_string))
                        .collect();
                    if let Some(names) = names {
                        out.insert(name.clone(), names);
                    }
                }
            }
        }
        out
    }

    /// Problems with `predicate_groups`, as `(JSON path below the
    /// vocabulary, message)`: not an object of string lists, or a name
    /// that is not one of the predicates.
    pub fn predicate_group_problems(&self) -> Vec<(String, String)> {
        let mut out = Vec::new();
        let Some(v) = self.extra.get("predicate_groups") else {
            return out;
        };
        let Value::Object(m) = v else {
            out.push((
                "predicate_groups".into(),
                format!("expected an object of predicate lists, found {v}"),
            ));
            return out;
        };
        for (name, list) in m {
            let at = format!("predicate_groups.{name}");
            let Some(items) = list.as_array() else {
                out.push((
                    at,
                    format!("expected a list of predicate names, found {list}"),
                ));
                continue;
            };
            for (i, x) in items.iter().enumerate() {
                match x.as_str() {
                    Some(p) if self.predicate_index(p).is_some() => {}
                    Some(p) => out.push((
                        format!("{at}[{i}]"),
                        format!("{p:?} is not in the vocabulary's predicates"),
                    )),
                    None => out.push((
                        format!("{at}[{i}]"),
                        format!("expected a predicate name, found {x}"),
                    )),
                }
            }
        }
        out
    }

    /// Sets the predicate groups (written as `predicate_groups`).
    pub fn set_predicate_groups(&mut self, groups: &[(&str, &[&str])]) {
        let mut m = Map::new();
        for (name, preds) in groups {
            m.insert(name.to_string(), Value::from(preds.to_vec()));
        }
        self.extra
            .insert("predicate_groups".into(), Value::Object(m));
    }

    /// Names that occur more than once, as `(list, name)`; a category that is
    /// both thing and stuff is reported under `"stuff"`.
    pub fn duplicates(&self) -> Vec<(&'static str, String)> {
        let mut out = Vec::new();
        let mut seen = std::collections::HashSet::new();
        for (list, names) in [("thing", &self.thing), ("stuff", &self.stuff)] {
            for n in names {
                if !seen.insert(n.as_str()) {
                    out.push((list, n.clone()));
                }
            }
        }
        let mut seen = std::collections::HashSet::new();
        for n in &self.predicates {
            if !seen.insert(n.as_str()) {
                out.push(("predicates", n.clone()));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lookups_by_name_and_index() {
        let v = Vocabulary::from_strs(&["hand", "bottle"], &["floor"], &["holding", "on"]);
        assert_eq!(v.category_index("bottle"), Some(1));
        assert_eq!(v.category_index("floor"), Some(2));
        assert_eq!(v.category_name(2), Some("floor"));
        assert_eq!(v.category_name(3), None);
        assert!(v.is_thing("hand") && !v.is_thing("floor"));
        assert!(v.is_stuff("floor") && !v.is_stuff("cat"));
        assert_eq!(v.predicate_index("on"), Some(1));
        assert_eq!(v.predicate_name(0), Some("holding"));
        let d = Vocabulary::from_strs(&["chair", "bed", "chair"], &["bed"], &["on", "on"]);
        assert_eq!(d.category_index("chair"), Some(0));
        let mut g = Vocabulary::from_strs(&["hand"], &[], &["holding", "picking up"]);
        assert!(g.predicate_groups().is_empty());
        g.set_predicate_groups(&[("temporal", &["picking up"]), ("static", &["holding"])]);
        let text = serde_json::to_string(&g).unwrap();
        assert_eq!(
            text,
            r#"{"thing":["hand"],"stuff":[],"predicates":["holding","picking up"],"predicate_groups":{"temporal":["picking up"],"static":["holding"]}}"#
        );
        let back: Vocabulary = serde_json::from_str(&text).unwrap();
        assert!(back.predicate_group_problems().is_empty());
        let bad: Vocabulary = serde_json::from_str(
            r#"{"thing":[],"stuff":[],"predicates":["on"],"predicate_groups":{"temporal":["on","flying",3],"x":1}}"#,
        )
        .unwrap();
        assert_eq!(
            bad.predicate_group_problems(),
            vec![
                (
                    "predicate_groups.temporal[1]".to_string(),
                    "\"flying\" is not in the vocabulary's predicates".to_string()
                ),
                (
                    "predicate_groups.temporal[2]".to_string(),
                    "expected a predicate name, found 3".to_string()
                ),
                (
                    "predicate_groups.x".to_string(),
                    "expected a list of predicate names, found 1".to_string()
                ),
            ]
        );
        assert_eq!(
            back.predicate_groups()["temporal"],
            vec!["picking up".to_string()]
        );
        assert_eq!(
            d.duplicates(),
            vec![
                ("thing", "chair".to_string()),
                ("stuff", "bed".to_string()),
                ("predicates", "on".to_string())
            ]
        );
    }
}
