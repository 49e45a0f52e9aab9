//! The service-robot bridge (paper §5): a scene graph becomes periodic
//! language updates for a large language model, the model's advice becomes
//! one action from a predefined, validated list, and an offline rule
//! planner stands in whenever no model is configured or it fails.
//!
//! Depends on `psg4d-core` only (plus a small HTTP client), so it builds
//! and tests without the model crate.

pub mod actions;
pub mod agent;
pub mod bridge;
pub mod consistency;
pub mod llm;
pub mod planner;
pub mod window;

pub use actions::{validate, Action, ActionList, Choice, Target};
pub use agent::{
    evidence_text, prepared, run, update_text, ActionOut, AgentConfig, Evidence, Session,
    DEFAULT_MIN_SCORE, OPENING,
};
pub use bridge::{Bridge, BridgeError, BridgeOptions, Collect, JsonLines, PlannerKind, Sink};
pub use consistency::{Fix, Rules};
pub use llm::{LlmClient, LlmConfig, LlmError, Message};
pub use planner::{Decision, Planner};
pub use window::{entity_name, events, grounding, window_text, windows, Event, Window};
