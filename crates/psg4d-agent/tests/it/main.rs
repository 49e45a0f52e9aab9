//! The agent tests, one binary: a hostile LLM server, windows and the
//! bridge.

#[path = "../common/mod.rs"]
mod common;

mod llm;
mod llm_server;
mod window;
