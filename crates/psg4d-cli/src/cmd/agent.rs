//! `psg4d agent`: a saved scene graph replayed to the robot bridge.

use crate::args::{parse_seconds, AgentArgs, AgentOpts, PlannerArg};
use anyhow::{bail, Result};
use std::process::ExitCode;

pub fn run(a: AgentArgs) -> Result<ExitCode> {
    agent(a)
}

impl AgentOpts {
    /// The bridge's options for LLM model `llm_model` and windows of
    /// `window` seconds.
    pub fn bridge(&self, llm_model: &str, window: f64) -> psg4d_agent::BridgeOptions {
        psg4d_agent::BridgeOptions {
            planner: match self.planner {
                PlannerArg::Rules => psg4d_agent::PlannerKind::Rules,
                PlannerArg::Llm => psg4d_agent::PlannerKind::Llm,
            },
            llm_url: self.llm_url.clone(),
            llm_model: llm_model.to_string(),
            api_key_env: self.api_key_env.clone(),
            timeout: self.timeout,
            retries: self.retries,
            temperature: self.temperature,
            max_tokens: self.max_tokens,
            memory: self.memory,
            opening: self.opening.clone(),
            actions: self.actions.clone(),
            rules: self.rules.clone(),
            emit: self.emit.clone(),
            transcript: self.transcript.clone(),
            window,
            min_score: self.min_score,
        }
    }
}

fn agent(a: AgentArgs) -> Result<ExitCode> {
    let window = parse_seconds(&a.window, "--window")?;
    let path = if a.graph.is_dir() {
        a.graph.join("scene_graph.json")
    } else {
        a.graph.clone()
    };
    let g = psg4d_core::read_scene_graph(&path)?;
    let fps = match a.fps.or(g.fps) {
        Some(f) if f.is_finite() && f > 0.0 => f,
        Some(f) => bail!("--fps: expected a positive frame rate, got {f}"),
        None => bail!(
            "{}: fps: the graph has no frame rate; give --fps",
            path.display()
        ),
    };
    let mut bridge = psg4d_agent::Bridge::new(&a.opts.bridge(&a.llm_model, window))?;
    let mut session = psg4d_agent::Session::new();
    for w in psg4d_agent::windows(g.num_frames, fps, window) {
        bridge.window(&mut session, &g, fps, &w, &mut |t| eprintln!("{t}"))?;
    }
    eprintln!("{}", bridge.finish()?);
    Ok(ExitCode::SUCCESS)
}
