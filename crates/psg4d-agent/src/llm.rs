//! A small blocking client for the OpenAI-compatible chat-completions API
//! (OpenAI, llama.cpp, vLLM, Ollama), with timeouts and retries. The API
//! key is read from an environment variable and never logged or echoed.

use serde_json::{json, Value};
use std::time::{Duration, Instant};

/// Client settings.
#[derive(Debug, Clone, PartialEq)]
pub struct LlmConfig {
    /// Base URL, e.g. `http://127.0.0.1:8080/v1` (the client appends `/chat/completions`).
    pub base_url: String,
    pub model: String,
    /// Environment variable holding the API key (sent as a bearer token when set).
    pub api_key_env: String,
    pub temperature: f64,
    pub max_tokens: u32,
    /// Per-request timeout.
    pub timeout: Duration,
    /// Attempts after the first on 429, 5xx, timeouts and connection errors.
    pub retries: u32,
    /// First back-off; doubles each retry.
    pub backoff: Duration,
}

impl LlmConfig {
    pub fn new(base_url: &str, model: &str) -> Self {
        LlmConfig {
            base_url: base_url.trim_end_matches('/').to_string(),
            model: model.to_string(),
            api_key_env: "PSG4D_LLM_KEY".into(),
            temperature: 0.2,
            max_tokens: 256,
            timeout: Duration::from_secs(30),
            retries: 2,
            backoff: Duration::from_millis(500),
        }
    }
}

/// One chat message.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Message {
    pub role: String,
    pub content: String,
}

impl Message {
    pub fn new(role: &str, content: impl Into<String>) -> Self {
        Message {
            role: role.into(),
            content: content.into(),
        }
    }
}

/// Why a chat call gave no reply (after all retries).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LlmError {
    #[error("HTTP {status} from the model server: {body}")]
    Status { status: u16, body: String },
    #[error("no reply within {0:?}")]
    Timeout(Duration),
    #[error("cannot reach the model server: {0}")]
    Transport(String),
    #[error("the reply is not a chat completion: {0}")]
    Format(String),
}

/// One attempt's outcome, for the transcript.
#[derive(Debug, Clone, PartialEq)]
pub struct Attempt {
    pub status: Option<u16>,
    pub error: Option<String>,
    pub millis: u128,
}

/// The client.
pub struct LlmClient {
    cfg: LlmConfig,
    agent: ureq::Agent,
}

impl LlmClient {
    pub fn new(cfg: LlmConfig) -> Self {
        let agent = ureq::AgentBuilder::new().timeout(cfg.timeout).build();
        LlmClient { cfg, agent }
    }

    pub fn config(&self) -> &LlmConfig {
        &self.cfg
    }

    fn once(&self, messages: &[Message]) -> Result<String, (LlmError, bool, Option<u16>)> {
        let url = format!("{}/chat/completions", self.cfg.base_url);
        let body = json!({
            "model": self.cfg.model,
            "messages": messages,
            "temperature": self.cfg.temperature,
            "max_tokens": self.cfg.max_tokens,
        });
        let mut req = self
            .agent
            .post(&url)
            .set("Content-Type", "application/json");
        if let Ok(key) = std::env::var(&self.cfg.api_key_env) {
            if !key.is_empty() {
                req = req.set("Authorization", &format!("Bearer {key}"));
            }
        }
        match req.send_string(&body.to_string()) {
            Ok(resp) => {
                let status = resp.status();
                let text = resp
                    .into_string()
                    .map_err(|e| (LlmError::Transport(e.to_string()), true, Some(status)))?;
                let v: Value = serde_json::from_str(&text)
                    .map_err(|e| (LlmError::Format(e.to_string()), false, Some(status)))?;
                v.pointer("/choices/0/message/content")
                    .and_then(Value::as_str)
                    .map(str::to_string)
                    .ok_or((
                        LlmError::Format("no choices[0].message.content".into()),
                        false,
                        Some(status),
                    ))
            }
            Err(ureq::Error::Status(code, resp)) => {
                let body: String = resp
                    .into_string()
                    .unwrap_or_default()
                    .chars()
                    .take(200)
                    .collect();
                let retry = code == 429 || code >= 500;
                Err((LlmError::Status { status: code, body }, retry, Some(code)))
            }
            Err(ureq::Error::Transport(t)) => {
                let msg = t.to_string();
                let timeout =
                    msg.contains("timed out") || msg.contains("Timeout") || msg.contains("timeout");
                let e = if timeout {
                    LlmError::Timeout(self.cfg.timeout)
                } else {
                    LlmError::Transport(msg)
                };
                Err((e, true, None))
            }
        }
    }

    /// Sends a conversation; retries with back-off on 429, 5xx, timeouts
    /// and connection errors. Returns the reply and every attempt.
    pub fn chat(&self, messages: &[Message]) -> (Result<String, LlmError>, Vec<Attempt>) {
        let mut attempts = Vec::new();
        let mut wait = self.cfg.backoff;
        for k in 0..=self.cfg.retries {
            let t0 = Instant::now();
            match self.once(messages) {
                Ok(text) => {
                    attempts.push(Attempt {
                        status: Some(200),
                        error: None,
                        millis: t0.elapsed().as_millis(),
                    });
                    return (Ok(text), attempts);
                }
                Err((e, retry, status)) => {
                    attempts.push(Attempt {
                        status,
                        error: Some(e.to_string()),
                        millis: t0.elapsed().as_millis(),
                    });
                    if !retry || k == self.cfg.retries {
                        return (Err(e), attempts);
                    }
                    std::thread::sleep(wait);
                    wait *= 2;
                }
            }
        }
        unreachable!("the loop returns on its last attempt")
    }
}
