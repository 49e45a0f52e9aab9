//! A small blocking client for the OpenAI-compatible chat-completions API
//! (OpenAI, llama.cpp, vLLM, Ollama), with timeouts and retries. The API
//! key is read from an environment variable and never logged or echoed.
//!
//! The server is not trusted: every attempt has a total deadline (not an
//! idle timeout), the reply body is read only up to a size limit, it must
//! be UTF-8, redirects are never followed, and whatever the server says
//! that ends up in an error message is cut short and has its control
//! characters escaped.

use serde_json::{json, Value};
use std::io::Read;
use std::time::{Duration, Instant};

/// The default [`LlmConfig::max_reply_bytes`]: 10 MiB.
pub const DEFAULT_MAX_REPLY_BYTES: usize = 10 * 1024 * 1024;

/// At most this much of an error reply (4xx, 5xx) is read.
const ERROR_BODY_BYTES: u64 = 4096;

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
    /// Total deadline of one attempt: connecting, sending, the headers and
    /// the whole body together (a server that drips bytes cannot stretch it).
    pub timeout: Duration,
    /// Attempts after the first on 429, 5xx, timeouts and connection errors
    /// (a body cut short included); never on a redirect, an oversized or
    /// malformed reply, or another 4xx.
    pub retries: u32,
    /// First back-off; doubles each retry.
    pub backoff: Duration,
    /// The largest reply body accepted, in bytes (after gzip decoding); a
    /// longer one is refused as soon as the limit is crossed, unbuffered.
    pub max_reply_bytes: usize,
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
            max_reply_bytes: DEFAULT_MAX_REPLY_BYTES,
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
    /// The body is longer than [`LlmConfig::max_reply_bytes`].
    #[error("the reply is larger than the {0}-byte limit")]
    TooLarge(usize),
    /// A 3xx answer; the client never follows one. `location` is the
    /// `Location` header ([`inert_quoted`]), `None` when absent or not
    /// printable ASCII.
    #[error(
        "HTTP {status} redirect {} refused: redirects are not followed",
        match location { Some(l) => format!("to \"{l}\""), None => "without a readable Location".into() }
    )]
    Redirect {
        status: u16,
        location: Option<String>,
    },
}

/// Text from the server made safe to show: at most `max` characters, with
/// control and bidirectional-override characters escaped the way Rust
/// writes them (`\n`, `\u{1b}`), so it can neither break a line nor move
/// a terminal's cursor.
pub fn inert(text: &str, max: usize) -> String {
    escape(text, max, false)
}

/// [`inert`], also escaping `"` and `\`, for text shown between quotes.
pub fn inert_quoted(text: &str, max: usize) -> String {
    escape(text, max, true)
}

fn escape(text: &str, max: usize, quotes: bool) -> String {
    let mut out = String::new();
    for c in text.chars().take(max) {
        let bidi = matches!(c, '\u{200e}' | '\u{200f}' | '\u{202a}'..='\u{202e}' | '\u{2066}'..='\u{2069}');
        if c.is_control() || bidi || (quotes && matches!(c, '"' | '\\')) {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    out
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
        // `timeout` is ureq's overall deadline (it re-arms the socket
        // timeouts before every read with the time left); no redirects, so
        // a 3xx comes back as a response and is refused below. No pooled
        // connections: a request goes out once per window, seconds apart,
        // and a server that closed the idle connection in between made the
        // next request fail with "connection reset" (a POST is not retried
        // on a stale connection); each request now opens its own.
        let agent = ureq::AgentBuilder::new()
            .timeout(cfg.timeout)
            .redirects(0)
            .max_idle_connections(0)
            .build();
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
                if (300..400).contains(&status) {
                    let location = resp.header("location").map(|l| inert_quoted(l, 200));
                    return Err((LlmError::Redirect { status, location }, false, Some(status)));
                }
                let bytes = self
                    .body(resp)
                    .map_err(|(e, retry)| (e, retry, Some(status)))?;
                let text = std::str::from_utf8(&bytes).map_err(|e| {
                    let msg = format!(
                        "the body is not UTF-8 (invalid byte at offset {})",
                        e.valid_up_to()
                    );
                    (LlmError::Format(msg), false, Some(status))
                })?;
                let v: Value = serde_json::from_str(text).map_err(|e| {
                    if e.is_eof() {
                        // A body cut short: what a connection lost
                        // mid-chunk looks like; retried like one.
                        let msg = format!("reading the reply: the body ended early ({e})");
                        (LlmError::Transport(msg), true, Some(status))
                    } else {
                        (LlmError::Format(e.to_string()), false, Some(status))
                    }
                })?;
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
                let mut raw = Vec::new();
                let _ = resp
                    .into_reader()
                    .take(ERROR_BODY_BYTES)
                    .read_to_end(&mut raw);
                let body = inert(&String::from_utf8_lossy(&raw), 200);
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
                    LlmError::Transport(inert(&msg, 300))
                };
                Err((e, true, None))
            }
        }
    }

    /// Reads a reply body: refused unread when its declared length is over
    /// the limit, else read through the limit and one byte more, never
    /// further. A read past the deadline is a timeout; a broken read is
    /// retried like a connection error.
    fn body(&self, resp: ureq::Response) -> Result<Vec<u8>, (LlmError, bool)> {
        let limit = self.cfg.max_reply_bytes;
        let declared = resp
            .header("content-length")
            .and_then(|v| v.trim().parse::<u64>().ok());
        if declared.is_some_and(|n| n > limit as u64) {
            return Err((LlmError::TooLarge(limit), false));
        }
        let mut buf = Vec::new();
        resp.into_reader()
            .take(limit as u64 + 1)
            .read_to_end(&mut buf)
            .map_err(|e| {
                let err = if matches!(
                    e.kind(),
                    std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock
                ) {
                    LlmError::Timeout(self.cfg.timeout)
                } else {
                    LlmError::Transport(format!(
                        "reading the reply: {}",
                        inert(&e.to_string(), 200)
                    ))
                };
                (err, true)
            })?;
        if buf.len() > limit {
            return Err((LlmError::TooLarge(limit), false));
        }
        Ok(buf)
    }

    /// Sends a conversation; retries with back-off on 429, 5xx, timeouts
    /// and connection errors (see [`LlmConfig::retries`]). Returns the
    /// reply and every attempt.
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inert_text_escapes_what_could_steer_a_terminal() {
        let hostile = "ok\u{1b}[2J\r\n\u{7f}\u{9b}\u{202e}txt.exe \"q\" \\ é";
        assert_eq!(
            inert(hostile, 100),
            r#"ok\u{1b}[2J\r\n\u{7f}\u{9b}\u{202e}txt.exe "q" \ é"#
        );
        assert_eq!(
            inert_quoted(hostile, 100),
            r#"ok\u{1b}[2J\r\n\u{7f}\u{9b}\u{202e}txt.exe \"q\" \\ é"#
        );
        assert_eq!(inert("abcdef", 3), "abc");
    }
}
