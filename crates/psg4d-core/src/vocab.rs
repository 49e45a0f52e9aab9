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
