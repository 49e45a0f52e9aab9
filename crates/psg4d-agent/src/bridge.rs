//! The robot bridge as one value: the action list, the planner, an
//! optional LLM client, where actions go (a [`Sink`]) and the transcript.
//! `psg4d agent` (a recorded graph) and `psg4d run` (a live camera) both
//! drive it window by window.

use crate::actions::ActionList;
use crate::agent::{ActionOut, AgentConfig, Session};
use crate::llm::{LlmClient, LlmConfig};
use crate::planner::Planner;
use crate::window::Window;
use psg4d_core::SceneGraph4D;
use std::io::Write;
use std::path::PathBuf;

/// Who chooses the action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlannerKind {
    /// The offline rule planner only.
    Rules,
    /// An OpenAI-compatible LLM, falling back to the rules.
    Llm,
}

/// Everything the bridge is built from (the CLI's agent options).
#[derive(Debug, Clone)]
pub struct BridgeOptions {
    pub planner: PlannerKind,
    /// Base URL of the LLM server (default: `$PSG4D_LLM_URL`).
    pub llm_url: Option<String>,
    /// Model name sent to the server.
    pub llm_model: String,
    pub api_key_env: String,
    /// Per-request timeout, seconds.
    pub timeout: f64,
    pub retries: u32,
    pub temperature: f64,
    pub max_tokens: u32,
    /// Messages of earlier windows kept in the conversation.
    pub memory: usize,
    pub opening: Option<String>,
    /// Action list file (default: the built-in list).
    pub actions: Option<PathBuf>,
    /// Planner rules file (default: the built-in rules).
    pub rules: Option<PathBuf>,
    /// `-` (stdout), a file (appended), or `unix:PATH` (a socket).
    pub emit: String,
    /// JSONL transcript of every exchange.
    pub transcript: Option<PathBuf>,
    /// Window length, seconds.
    pub window: f64,
    /// Lowest relation score the agent reads (default:
    /// [`crate::DEFAULT_MIN_SCORE`]).
    pub min_score: Option<f64>,
}

impl BridgeOptions {
    /// The agent settings these options give.
    pub fn agent_config(&self) -> AgentConfig {
        let d = AgentConfig::default();
        AgentConfig {
            window: self.window,
            memory: self.memory,
            opening: self.opening.clone().unwrap_or(d.opening.clone()),
            min_score: self.min_score.unwrap_or(d.min_score),
            ..d
        }
    }

    /// The offline rule planner with the CLI's default client settings,
    /// emitting actions to `emit` (a path, or `-` for standard output) in
    /// windows of `window` seconds.
    pub fn offline(emit: &str, window: f64) -> Self {
        BridgeOptions {
            planner: PlannerKind::Rules,
            llm_url: None,
            llm_model: "default".into(),
            api_key_env: "PSG4D_LLM_KEY".into(),
            timeout: 30.0,
            retries: 2,
            temperature: 0.2,
            max_tokens: 256,
            memory: 6,
            opening: None,
            actions: None,
            rules: None,
            emit: emit.into(),
            transcript: None,
            window,
            min_score: None,
        }
    }
}

/// Where chosen actions go, one at a time.
pub trait Sink {
    fn send(&mut self, action: &ActionOut) -> std::io::Result<()>;
}

/// One JSON object per line on any writer (stdout, a file, a socket).
pub struct JsonLines<W: Write>(pub W);

impl<W: Write> Sink for JsonLines<W> {
    fn send(&mut self, action: &ActionOut) -> std::io::Result<()> {
        let mut line = serde_json::to_vec(action)?;
        line.push(b'\n');
        self.0.write_all(&line)?;
        self.0.flush()
    }
}

/// Actions collected in memory (the demo, tests).
#[derive(Debug, Default)]
pub struct Collect(pub Vec<ActionOut>);

impl Sink for Collect {
    fn send(&mut self, action: &ActionOut) -> std::io::Result<()> {
        self.0.push(action.clone());
        Ok(())
    }
}

/// What went wrong building or running the bridge; the message names the
/// option or file.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BridgeError(pub String);

fn read(p: &std::path::Path) -> Result<String, BridgeError> {
    std::fs::read_to_string(p).map_err(|e| BridgeError(format!("{}: {e}", p.display())))
}

/// The sink an `emit` option names.
pub fn open_sink(emit: &str) -> Result<Box<dyn Sink>, BridgeError> {
    Ok(if emit == "-" {
        Box::new(JsonLines(std::io::stdout()))
    } else if let Some(sock) = emit.strip_prefix("unix:") {
        Box::new(JsonLines(
            std::os::unix::net::UnixStream::connect(sock).map_err(|e| {
                BridgeError(format!("--emit: cannot connect to the socket {sock}: {e}"))
            })?,
        ))
    } else {
        Box::new(JsonLines(
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(emit)
                .map_err(|e| BridgeError(format!("--emit: {emit}: {e}")))?,
        ))
    })
}

/// The bridge's parts.
pub struct Bridge {
    actions: ActionList,
    planner: Planner,
    client: Option<LlmClient>,
    sink: Box<dyn Sink>,
    transcript: Option<std::fs::File>,
    cfg: AgentConfig,
    log_err: Option<std::io::Error>,
    /// Windows sent, and how many of their actions the model chose: all
    /// the closing line needs, so a live run keeps no list of its actions.
    windows: usize,
    by_llm: usize,
}

impl Bridge {
    /// Builds the bridge, sending actions where `opts.emit` says.
    pub fn new(opts: &BridgeOptions) -> Result<Self, BridgeError> {
        Self::build(opts, None)
    }

    /// Builds the bridge around a given sink (`opts.emit` is not used).
    pub fn with_sink(opts: &BridgeOptions, sink: Box<dyn Sink>) -> Result<Self, BridgeError> {
        Self::build(opts, Some(sink))
    }

    /// Checks and opens in the order the options are reported: actions,
    /// rules, the LLM settings, the sink, the transcript.
    fn build(opts: &BridgeOptions, sink: Option<Box<dyn Sink>>) -> Result<Self, BridgeError> {
        let actions = match &opts.actions {
            Some(p) => {
                ActionList::parse(&read(p)?, &p.display().to_string()).map_err(BridgeError)?
            }
            None => ActionList::default_list(),
        };
        let planner = match &opts.rules {
            Some(p) => Planner::parse(&read(p)?, &p.display().to_string(), &actions)
                .map_err(BridgeError)?,
            None => Planner::default_rules(&actions).map_err(BridgeError)?,
        };
        let client = if opts.planner == PlannerKind::Llm {
            let url = opts
                .llm_url
                .clone()
                .or_else(|| std::env::var("PSG4D_LLM_URL").ok())
                .ok_or_else(|| {
                    BridgeError("--planner llm needs --llm-url URL or PSG4D_LLM_URL".into())
                })?;
            if !(opts.timeout.is_finite() && opts.timeout > 0.0) {
                return Err(BridgeError(format!(
                    "--timeout: expected positive seconds, got {}",
                    opts.timeout
                )));
            }
            let mut cfg = LlmConfig::new(&url, &opts.llm_model);
            cfg.api_key_env = opts.api_key_env.clone();
            cfg.timeout = std::time::Duration::from_secs_f64(opts.timeout);
            cfg.retries = opts.retries;
            cfg.temperature = opts.temperature;
            cfg.max_tokens = opts.max_tokens;
            Some(LlmClient::new(cfg))
        } else {
            None
        };
        let sink = match sink {
            Some(s) => s,
            None => open_sink(&opts.emit)?,
        };
        let transcript = match &opts.transcript {
            Some(p) => Some(
                std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(p)
                    .map_err(|e| BridgeError(format!("--transcript: {}: {e}", p.display())))?,
            ),
            None => None,
        };
        if let Some(m) = opts.min_score.filter(|m| !(0.0..=1.0).contains(m)) {
            return Err(BridgeError(format!(
                "--min-score: expected a score in [0, 1], found {m}"
            )));
        }
        let cfg = opts.agent_config();
        Ok(Bridge {
            actions,
            planner,
            client,
            sink,
            transcript,
            cfg,
            log_err: None,
            windows: 0,
            by_llm: 0,
        })
    }

    /// Writes one transcript record (the first error is kept for the end).
    fn log(&mut self, v: serde_json::Value) {
        if let Some(f) = self.transcript.as_mut() {
            if let Err(e) = writeln!(f, "{v}") {
                self.log_err.get_or_insert(e);
            }
        }
    }

    /// One window through the planner or the model, sent to the sink;
    /// `say` gets the window's update text.
    pub fn window(
        &mut self,
        session: &mut Session,
        g: &SceneGraph4D,
        fps: f64,
        w: &Window,
        say: &mut dyn FnMut(&str),
    ) -> Result<ActionOut, BridgeError> {
        let mut records = Vec::new();
        let out = session.window(
            g,
            fps,
            w,
            &self.cfg,
            &self.actions,
            &self.planner,
            self.client.as_ref(),
            &mut |v| records.push(v),
            say,
        );
        for r in records {
            self.log(r);
        }
        self.sink
            .send(&out)
            .map_err(|e| BridgeError(format!("--emit: writing an action: {e}")))?;
        self.windows += 1;
        self.by_llm += (out.source == "llm") as usize;
        Ok(out)
    }

    /// Ends the run: an error if the transcript could not be written, else
    /// a one-line summary of who chose the actions sent.
    pub fn finish(self) -> Result<String, BridgeError> {
        if let Some(e) = self.log_err {
            return Err(BridgeError(format!("--transcript: {e}")));
        }
        Ok(format!(
            "{} windows, {} actions chosen by the model, {} by the offline planner",
            self.windows,
            self.by_llm,
            self.windows - self.by_llm
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts() -> BridgeOptions {
        BridgeOptions::offline("-", 5.0)
    }

    #[test]
    fn bad_options_name_the_option() {
        let e = |o: BridgeOptions| {
            Bridge::with_sink(&o, Box::new(Collect::default()))
                .err()
                .unwrap()
                .0
        };
        let mut o = opts();
        o.actions = Some("/nonexistent/actions.json".into());
        assert!(e(o).starts_with("/nonexistent/actions.json: "));
        let mut o = opts();
        o.planner = PlannerKind::Llm;
        o.llm_url = Some("http://127.0.0.1:9/v1".into());
        o.timeout = 0.0;
        assert_eq!(e(o), "--timeout: expected positive seconds, got 0");
        let mut o = opts();
        o.emit = "unix:/nonexistent/sock".into();
        assert!(Bridge::new(&o)
            .err()
            .unwrap()
            .0
            .starts_with("--emit: cannot connect to the socket /nonexistent/sock"));
    }

    #[test]
    fn an_empty_graph_gives_one_validated_action_per_window_into_the_sink() {
        let vocab = psg4d_core::Vocabulary::from_strs(&["person"], &["floor"], &["on"]);
        let g = SceneGraph4D::new("v", 20, 4, 4, psg4d_core::Modality::Rgbd, vocab);
        let mut b = Bridge::with_sink(&opts(), Box::new(Collect::default())).unwrap();
        let mut session = Session::new();
        let mut texts = Vec::new();
        let mut outs = Vec::new();
        for w in crate::window::windows(20, 2.0, 5.0) {
            outs.push(
                b.window(&mut session, &g, 2.0, &w, &mut |t| {
                    texts.push(t.to_string())
                })
                .unwrap(),
            );
        }
        assert_eq!(outs.len(), 2);
        assert_eq!(texts.len(), 2);
        assert!(outs.iter().all(|o| o.source == "planner"));
        assert_eq!(
            b.finish().unwrap(),
            "2 windows, 0 actions chosen by the model, 2 by the offline planner"
        );
    }
}
