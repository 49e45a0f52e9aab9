//! The offline planner: rules over a window's relations, from a config
//! file. A rule is a list of relation patterns sharing variables (`?p`,
//! `?o`); the first rule, in file order, whose patterns all match events of
//! the window (taken in time order) picks its action and binds its target.

use crate::actions::{ActionList, Target};
use crate::window::Event;
use psg4d_core::SceneGraph4D;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// One relation pattern.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pattern {
    /// A variable (`?x`) the subject binds to.
    #[serde(default)]
    pub subject: Option<String>,
    /// Allowed subject categories (any when absent).
    #[serde(default)]
    pub subject_in: Option<Vec<String>>,
    pub predicate_in: Vec<String>,
    #[serde(default)]
    pub object: Option<String>,
    #[serde(default)]
    pub object_in: Option<Vec<String>>,
}

/// One rule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rule {
    pub name: String,
    pub when: Vec<Pattern>,
    pub action: String,
    /// The variable naming the target entity.
    #[serde(default)]
    pub target: Option<String>,
}

/// The planner file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Planner {
    pub format: String,
    pub version: u32,
    pub rules: Vec<Rule>,
    /// The action when no rule matches (one that takes no target).
    pub otherwise: String,
}

/// The rules shipped with psg4d (`crates/psg4d-agent/config/planner.json`).
pub const DEFAULT_RULES: &str = include_str!("../config/planner.json");

/// What the planner decided and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    pub action: String,
    pub target_id: Option<u32>,
    /// The rule that fired (`None`: the `otherwise` action).
    pub rule: Option<String>,
    /// The window's relations that matched the rule's patterns, one per
    /// pattern in the rule's order (empty for `otherwise`).
    pub evidence: Vec<Event>,
}

impl Planner {
    /// Parses rules and checks them against the action list.
    pub fn parse(text: &str, what: &str, actions: &ActionList) -> Result<Self, String> {
        let p: Planner =
            serde_json::from_str(text).map_err(|e| format!("{what}: not a planner file: {e}"))?;
        if p.format != "psg4d-planner" {
            return Err(format!(
                "{what}: format: expected \"psg4d-planner\", found {:?}",
                p.format
            ));
        }
        for (i, r) in p.rules.iter().enumerate() {
            let a = actions.get(&r.action).ok_or_else(|| {
                format!(
                    "{what}: rules[{i}].action: {:?} is not in the action list",
                    r.action
                )
            })?;
            if r.when.is_empty() {
                return Err(format!(
                    "{what}: rules[{i}].when: expected at least one pattern"
                ));
            }
            match (a.target, &r.target) {
                (Target::Entity, None) => {
                    return Err(format!(
                        "{what}: rules[{i}].target: {:?} needs a target variable",
                        r.action
                    ))
                }
                (Target::None, Some(_)) => {
                    return Err(format!(
                        "{what}: rules[{i}].target: {:?} takes no target",
                        r.action
                    ))
                }
                (Target::Entity, Some(v)) => {
                    let bound = r.when.iter().any(|pt| {
                        pt.subject.as_deref() == Some(v) || pt.object.as_deref() == Some(v)
                    });
                    if !bound {
                        return Err(format!(
                            "{what}: rules[{i}].target: variable {v} is not bound by any pattern"
                        ));
                    }
                }
                _ => {}
            }
        }
        match actions.get(&p.otherwise) {
            Some(a) if a.target == Target::None => {}
            _ => {
                return Err(format!(
                "{what}: otherwise: expected an action without target from the list, found {:?}",
                p.otherwise
            ))
            }
        }
        Ok(p)
    }

    pub fn default_rules(actions: &ActionList) -> Result<Self, String> {
        Self::parse(DEFAULT_RULES, "built-in planner rules", actions)
    }

    /// Decides for one window.
    pub fn decide(&self, g: &SceneGraph4D, events: &[Event]) -> Decision {
        let cat = |id: u32| g.entity(id).map(|e| e.category.as_str()).unwrap_or("");
        for rule in &self.rules {
            let mut binding = BTreeMap::new();
            let mut used = Vec::new();
            if matches(&rule.when, events, &cat, &mut binding, &mut used) {
                return Decision {
                    action: rule.action.clone(),
                    target_id: rule.target.as_ref().and_then(|v| binding.get(v).copied()),
                    rule: Some(rule.name.clone()),
                    evidence: used.into_iter().map(|k| events[k].clone()).collect(),
                };
            }
        }
        Decision {
            action: self.otherwise.clone(),
            target_id: None,
            rule: None,
            evidence: Vec::new(),
        }
    }
}

/// Whether `pats` all match events (binding variables); `used` gets the
/// index of the event each pattern matched, in pattern order.
fn matches<'a>(
    pats: &[Pattern],
    events: &[Event],
    cat: &dyn Fn(u32) -> &'a str,
    binding: &mut BTreeMap<String, u32>,
    used: &mut Vec<usize>,
) -> bool {
    let Some((p, rest)) = pats.split_first() else {
        return true;
    };
    let ok_in = |list: &Option<Vec<String>>, id: u32| {
        list.as_ref().is_none_or(|l| l.iter().any(|c| c == cat(id)))
    };
    for (k, e) in events.iter().enumerate() {
        if !p.predicate_in.contains(&e.predicate)
            || !ok_in(&p.subject_in, e.subject)
            || !ok_in(&p.object_in, e.object)
        {
            continue;
        }
        let mut b = binding.clone();
        let mut bind = |var: &Option<String>, id: u32| -> bool {
            match var {
                None => true,
                Some(v) => *b.entry(v.clone()).or_insert(id) == id,
            }
        };
        let mut u = vec![k];
        if bind(&p.subject, e.subject)
            && bind(&p.object, e.object)
            && matches(rest, events, cat, &mut b, &mut u)
        {
            *binding = b;
            used.extend(u);
            return true;
        }
    }
    false
}
