//! The robot's predefined actions (a config file) and the validation of a
//! model's choice: the action must be in the list and its target an
//! entity of the current graph. Nothing else is ever emitted.

use crate::llm::inert_quoted;
use crate::window::entity_name;
use psg4d_core::SceneGraph4D;
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// What an action acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Target {
    /// An entity of the scene graph (by its `<category>-<id>` name).
    Entity,
    /// Nothing.
    None,
}

/// One predefined action.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Action {
    pub name: String,
    pub description: String,
    pub target: Target,
}

/// The action list file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionList {
    pub format: String,
    pub version: u32,
    pub actions: Vec<Action>,
}

/// The list shipped with psg4d (`crates/psg4d-agent/config/actions.json`).
pub const DEFAULT_ACTIONS: &str = include_str!("../config/actions.json");

impl ActionList {
    /// Parses and checks an action list (`what` names the source in errors).
    pub fn parse(text: &str, what: &str) -> Result<Self, String> {
        let list: ActionList =
            serde_json::from_str(text).map_err(|e| format!("{what}: not an action list: {e}"))?;
        if list.format != "psg4d-actions" {
            return Err(format!(
                "{what}: format: expected \"psg4d-actions\", found {:?}",
                list.format
            ));
        }
        if list.actions.is_empty() {
            return Err(format!("{what}: actions: expected at least one action"));
        }
        for (i, a) in list.actions.iter().enumerate() {
            if a.name.is_empty()
                || !a
                    .name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_')
            {
                return Err(format!(
                    "{what}: actions[{i}].name: expected letters, digits and _, found {:?}",
                    a.name
                ));
            }
            if list.actions[..i].iter().any(|b| b.name == a.name) {
                return Err(format!(
                    "{what}: actions[{i}].name: {:?} is listed twice",
                    a.name
                ));
            }
        }
        Ok(list)
    }

    pub fn default_list() -> Self {
        Self::parse(DEFAULT_ACTIONS, "built-in actions").expect("the shipped list is valid")
    }

    pub fn get(&self, name: &str) -> Option<&Action> {
        self.actions.iter().find(|a| a.name == name)
    }

    /// The list as the model sees it.
    pub fn describe(&self) -> String {
        self.actions
            .iter()
            .map(|a| {
                format!(
                    "- {}: {}{}",
                    a.name,
                    a.description,
                    if a.target == Target::Entity {
                        " (target: one entity name)"
                    } else {
                        " (no target)"
                    }
                )
            })
            .collect::<Vec<_>>()
            .join("\n")
    }
}

/// A validated choice.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Choice {
    pub action: String,
    /// Entity name and id, for actions that take one.
    pub target: Option<String>,
    pub target_id: Option<u32>,
}

/// The first balanced `{…}` object in a reply (models wrap JSON in prose
/// or code fences).
fn json_object(reply: &str) -> Option<&str> {
    let start = reply.find('{')?;
    let mut depth = 0usize;
    let mut in_str = false;
    let mut esc = false;
    for (i, c) in reply[start..].char_indices() {
        if in_str {
            match c {
                _ if esc => esc = false,
                '\\' => esc = true,
                '"' => in_str = false,
                _ => {}
            }
            continue;
        }
        match c {
            '"' => in_str = true,
            '{' => depth += 1,
            '}' => {
                depth -= 1;
                if depth == 0 {
                    return Some(&reply[start..start + i + 1]);
                }
            }
            _ => {}
        }
    }
    None
}

/// Checks a model's reply against the list and the entities present in
/// `graph` (only `present` ids count); the error says what was wrong, for
/// the one retry.
pub fn validate(
    reply: &str,
    list: &ActionList,
    graph: &SceneGraph4D,
    present: &[u32],
) -> Result<Choice, String> {
    let obj = json_object(reply)
        .ok_or("the reply holds no JSON object; answer with {\"action\": ..., \"target\": ...}")?;
    let v: Value =
        serde_json::from_str(obj).map_err(|e| format!("the JSON object does not parse ({e})"))?;
    let name = v
        .get("action")
        .and_then(Value::as_str)
        .ok_or("\"action\" must be a string naming one action of the list")?;
    let action = list.get(name).ok_or_else(|| {
        format!(
            "\"{}\" is not an action of the list ({})",
            inert_quoted(name, 60),
            list.actions
                .iter()
                .map(|a| a.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        )
    })?;
    let target = v.get("target").filter(|t| !t.is_null());
    match action.target {
        Target::None => {
            if target.is_some() {
                return Err(format!("\"{name}\" takes no target"));
            }
            Ok(Choice {
                action: name.to_string(),
                target: None,
                target_id: None,
            })
        }
        Target::Entity => {
            let t = target.and_then(Value::as_str).ok_or_else(|| {
                format!("\"{name}\" needs \"target\": the name of one entity, such as bottle-2")
            })?;
            let found = graph
                .entities
                .iter()
                .filter(|e| present.contains(&e.id))
                .find(|e| entity_name(e) == t);
            match found {
                Some(e) => Ok(Choice {
                    action: name.to_string(),
                    target: Some(entity_name(e)),
                    target_id: Some(e.id),
                }),
                None => Err(format!(
                    "target \"{}\" is not an entity in the current scene ({})",
                    inert_quoted(t, 60),
                    graph
                        .entities
                        .iter()
                        .filter(|e| present.contains(&e.id))
                        .map(entity_name)
                        .collect::<Vec<_>>()
                        .join(", ")
                )),
            }
        }
    }
}
