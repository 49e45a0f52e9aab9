//! The service-robot bridge: scene graph → language windows, LLM clients,
//! validated action selection and the offline planner.
//!
//! Not built yet: a placeholder in the workspace map for the agent issue.
