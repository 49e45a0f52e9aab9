//! The loop: window by window, tell the model (or the offline planner)
//! what happened, get advice, ask for one action as JSON, validate it, and
//! emit it; every exchange goes to a transcript.

use crate::actions::{validate, ActionList, Choice};
use crate::llm::{LlmClient, Message};
use crate::planner::Planner;
use crate::window::{entity_name, events, grounding, position, window_text, windows, Window};
use psg4d_core::SceneGraph4D;
use serde::Serialize;
use serde_json::{json, Value};
use std::time::Instant;

/// The paper's opening prompt.
pub const OPENING: &str = "I am a service robot. For every 30 seconds, I will give you what I have seen in the last 30 seconds. Please suggest me what I could serve.";

/// Settings of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentConfig {
    /// Window length, seconds.
    pub window: f64,
    pub opening: String,
    /// Messages of earlier windows kept in the conversation (updates and advice).
    pub memory: usize,
    /// Relations scoring below this are left out of the window text and
    /// the planner's evidence (relations without a score, as in ground
    /// truth, always count): [`DEFAULT_MIN_SCORE`].
    pub min_score: f64,
    /// The physical-consistency rules applied before anything else.
    pub rules: crate::consistency::Rules,
}

/// The relation score the agent needs by default, chosen on the robot
/// scenes' validation seeds (`docs/agent.md` gives the sweep and its
/// command).
pub const DEFAULT_MIN_SCORE: f64 = 0.2;

impl Default for AgentConfig {
    fn default() -> Self {
        AgentConfig {
            window: 30.0,
            opening: OPENING.into(),
            memory: 6,
            min_score: DEFAULT_MIN_SCORE,
            rules: crate::consistency::Rules::default(),
        }
    }
}

/// What the agent reads of a graph: relations scoring at least
/// `min_score`, then the consistency rules applied; with the fixes made.
pub fn prepared(
    g: &SceneGraph4D,
    fps: f64,
    cfg: &AgentConfig,
) -> (SceneGraph4D, Vec<crate::consistency::Fix>) {
    let mut kept = g.clone();
    kept.relations
        .retain(|r| r.score.is_none_or(|s| s >= cfg.min_score));
    crate::consistency::resolve(&kept, &cfg.rules, fps)
}

/// One emitted action (a JSON line for the robot's controller).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ActionOut {
    pub window: usize,
    pub start_s: f64,
    pub end_s: f64,
    pub action: String,
    pub target: Option<String>,
    pub target_id: Option<u32>,
    /// `[ahead, left]` metres from the camera, when the target has a centroid.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub position: Option<[f64; 2]>,
    /// `llm` or `planner`.
    pub source: String,
    /// The planner rule, or why the planner was used instead of the model.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    /// What the planner's rule matched: the relations, their spans in the
    /// window (seconds) and their scores (empty when no rule fired or the
    /// model chose).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub evidence: Vec<Evidence>,
}

/// One relation an action rests on.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct Evidence {
    /// `subject-id predicate object-id`, with the entities' names.
    pub relation: String,
    pub start_s: f64,
    pub end_s: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub score: Option<f64>,
    /// Why the relation is there when no model predicted it: a
    /// consistency rule deduced it (`docs/agent.md`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inferred: Option<String>,
}

/// The planner's evidence as entity names and spans.
fn evidence_of(g: &SceneGraph4D, events: &[crate::window::Event]) -> Vec<Evidence> {
    let name = |id: u32| {
        g.entity(id)
            .map(entity_name)
            .unwrap_or_else(|| format!("?-{id}"))
    };
    events
        .iter()
        .map(|e| Evidence {
            relation: format!("{} {} {}", name(e.subject), e.predicate, name(e.object)),
            start_s: e.start,
            end_s: e.end,
            score: e.score,
            inferred: g
                .relations
                .iter()
                .find(|r| {
                    r.subject == e.subject && r.object == e.object && r.predicate == e.predicate
                })
                .and_then(|r| r.extra.get("inferred"))
                .and_then(|v| v.as_str())
                .map(str::to_string),
        })
        .collect()
}

/// For the model: what the offline rules would choose and the relations,
/// spans and scores they rest on, in the window text's own notation;
/// `None` when no rule fired.
pub fn evidence_text(g: &SceneGraph4D, decision: &crate::planner::Decision) -> Option<String> {
    let rule = decision.rule.as_ref()?;
    if decision.evidence.is_empty() {
        return None;
    }
    let target = decision
        .target_id
        .and_then(|id| g.entity(id))
        .map(|e| format!(" {}", entity_name(e)))
        .unwrap_or_default();
    let parts: Vec<String> = evidence_of(g, &decision.evidence)
        .iter()
        .map(|e| {
            format!(
                "<from {:.1}s to {:.1}s, {}{}>",
                e.start_s,
                e.end_s,
                e.relation,
                e.score
                    .map(|s| format!(", score {s:.2}"))
                    .unwrap_or_default()
            )
        })
        .collect();
    Some(format!(
        "The offline rule \"{rule}\" would choose {}{target}, because of: {}.",
        decision.action,
        parts.join(", ")
    ))
}

/// Entities seen in a window (a tube frame inside it) or named by its events.
fn present(g: &SceneGraph4D, fps: f64, w: &Window) -> Vec<u32> {
    let mut ids: Vec<u32> = g
        .entities
        .iter()
        .filter(|e| {
            e.tube.frames().iter().any(|&f| {
                let t = f as f64 / fps;
                t >= w.start && t < w.end
            })
        })
        .map(|e| e.id)
        .collect();
    for ev in events(g, fps, w) {
        for id in [ev.subject, ev.object] {
            if !ids.contains(&id) {
                ids.push(id);
            }
        }
    }
    ids.sort_unstable();
    ids
}

/// The update sent for a window: the paper's sentence, then where things are.
pub fn update_text(g: &SceneGraph4D, fps: f64, cfg: &AgentConfig, w: &Window) -> String {
    let mut s = window_text(g, fps, cfg.window, w);
    let ground = grounding(g, fps, w);
    if !ground.is_empty() {
        s.push_str(" Where things are: ");
        s.push_str(&ground.join("; "));
        s.push('.');
    }
    s
}

fn out_of(
    g: &SceneGraph4D,
    fps: f64,
    w: &Window,
    choice: Choice,
    source: &str,
    note: Option<String>,
) -> ActionOut {
    let position = choice
        .target_id
        .and_then(|id| g.entity(id))
        .and_then(|e| position(e, fps, w))
        .map(|(a, l)| [a, l]);
    ActionOut {
        window: w.index,
        start_s: w.start,
        end_s: w.end,
        action: choice.action,
        target: choice.target,
        target_id: choice.target_id,
        position,
        source: source.into(),
        note,
        evidence: Vec::new(),
    }
}

/// The conversation state carried across windows (bounded by
/// `AgentConfig::memory`), for replay and live runs alike.
#[derive(Debug, Default)]
pub struct Session {
    memory: Vec<Message>,
}

impl Session {
    pub fn new() -> Self {
        Session::default()
    }

    /// One window: the update text (to `say`), the planner's or the
    /// model's validated choice; every exchange to `log`.
    #[allow(clippy::too_many_arguments)]
    pub fn window(
        &mut self,
        g: &SceneGraph4D,
        fps: f64,
        w: &Window,
        cfg: &AgentConfig,
        actions: &ActionList,
        planner: &Planner,
        llm: Option<&LlmClient>,
        log: &mut dyn FnMut(Value),
        say: &mut dyn FnMut(&str),
    ) -> ActionOut {
        let memory = &mut self.memory;
        let w = *w;
        let t0 = Instant::now();
        let (resolved, fixes) = prepared(g, fps, cfg);
        let g = &resolved;
        let here: Vec<&crate::consistency::Fix> = fixes
            .iter()
            .filter(|f| {
                (f.frames.start as f64 / fps) < w.end && ((f.frames.end + 1) as f64 / fps) > w.start
            })
            .collect();
        if !here.is_empty() {
            log(json!({"window": w.index, "step": "consistency", "fixes": here}));
        }
        let update = update_text(g, fps, cfg, &w);
        say(&update);
        let ids = present(g, fps, &w);
        let evs = events(g, fps, &w);
        let decision = planner.decide(g, &evs);
        let plan_choice = Choice {
            action: decision.action.clone(),
            target_id: decision.target_id,
            target: decision
                .target_id
                .and_then(|id| g.entity(id))
                .map(entity_name),
        };
        let plan_note = decision.rule.clone().map(|r| format!("rule: {r}"));
        // The planner's evidence goes with its own choices, and with the
        // model's when the model chose the same action for the same target.
        let with_evidence = |mut o: ActionOut| {
            if o.source == "planner"
                || (o.action == decision.action && o.target_id == decision.target_id)
            {
                o.evidence = evidence_of(g, &decision.evidence);
            }
            o
        };
        // The model reads the same evidence after the window's text.
        let update_for_model = match evidence_text(g, &decision) {
            Some(e) => format!("{update} {e}"),
            None => update.clone(),
        };
        let out = with_evidence(match llm {
            None => out_of(g, fps, &w, plan_choice, "planner", plan_note),
            Some(client) => {
                let mut conv = vec![Message::new("user", cfg.opening.clone())];
                conv.extend(memory.iter().cloned());
                conv.push(Message::new("user", update_for_model.clone()));
                let (advice, attempts) = client.chat(&conv);
                log(record(
                    w.index,
                    "advice",
                    &update_for_model,
                    &advice,
                    &attempts,
                ));
                match advice {
                    Err(e) => {
                        let note = format!("model unavailable ({e}); offline planner chose");
                        out_of(g, fps, &w, plan_choice, "planner", Some(note))
                    }
                    Ok(advice) => {
                        memory.push(Message::new("user", update_for_model.clone()));
                        memory.push(Message::new("assistant", advice.clone()));
                        while memory.len() > cfg.memory {
                            memory.remove(0);
                        }
                        conv.push(Message::new("assistant", advice));
                        let names: Vec<String> = ids
                            .iter()
                            .filter_map(|&id| g.entity(id))
                            .map(entity_name)
                            .collect();
                        let ask = format!(
                            "Choose exactly one action from this list and answer only with JSON {{\"action\": \"<name>\", \"target\": \"<entity name or null>\"}}.\n{}\nEntities present: {}.",
                            actions.describe(),
                            if names.is_empty() { "none".to_string() } else { names.join(", ") }
                        );
                        conv.push(Message::new("user", ask.clone()));
                        choose(
                            client,
                            g,
                            fps,
                            &w,
                            actions,
                            &ids,
                            conv,
                            &ask,
                            plan_choice,
                            log,
                        )
                    }
                }
            }
        });
        log(
            json!({"window": w.index, "step": "emit", "action": &out, "millis": t0.elapsed().as_millis() as u64}),
        );
        out
    }
}

/// Replays a graph window by window. `emit` gets every chosen action,
/// `log` every transcript record, `say` every window's update text.
#[allow(clippy::too_many_arguments)]
pub fn run(
    g: &SceneGraph4D,
    fps: f64,
    cfg: &AgentConfig,
    actions: &ActionList,
    planner: &Planner,
    llm: Option<&LlmClient>,
    emit: &mut dyn FnMut(&ActionOut) -> std::io::Result<()>,
    log: &mut dyn FnMut(Value),
    say: &mut dyn FnMut(&str),
) -> std::io::Result<Vec<ActionOut>> {
    let mut session = Session::new();
    let mut outs = Vec::new();
    for w in windows(g.num_frames, fps, cfg.window) {
        let out = session.window(g, fps, &w, cfg, actions, planner, llm, log, say);
        emit(&out)?;
        outs.push(out);
    }
    Ok(outs)
}

#[allow(clippy::too_many_arguments)]
fn choose(
    client: &LlmClient,
    g: &SceneGraph4D,
    fps: f64,
    w: &Window,
    actions: &ActionList,
    ids: &[u32],
    mut conv: Vec<Message>,
    ask: &str,
    plan_choice: Choice,
    log: &mut dyn FnMut(Value),
) -> ActionOut {
    let mut request = ask.to_string();
    for step in ["action", "retry"] {
        let (reply, attempts) = client.chat(&conv);
        log(record(w.index, step, &request, &reply, &attempts));
        let reply = match reply {
            Ok(r) => r,
            Err(e) => {
                return out_of(
                    g,
                    fps,
                    w,
                    plan_choice,
                    "planner",
                    Some(format!("model unavailable ({e}); offline planner chose")),
                )
            }
        };
        match validate(&reply, actions, g, ids) {
            Ok(choice) => return out_of(g, fps, w, choice, "llm", None),
            Err(why) if step == "action" => {
                conv.push(Message::new("assistant", reply));
                request = format!(
                    "That is not a valid choice: {why}. Answer again with the JSON object only."
                );
                conv.push(Message::new("user", request.clone()));
            }
            Err(why) => {
                return out_of(
                    g,
                    fps,
                    w,
                    plan_choice,
                    "planner",
                    Some(format!(
                        "model's choice rejected twice ({why}); offline planner chose"
                    )),
                );
            }
        }
    }
    unreachable!("the second step returns")
}

fn record(
    window: usize,
    step: &str,
    request: &str,
    reply: &Result<String, crate::llm::LlmError>,
    attempts: &[crate::llm::Attempt],
) -> Value {
    json!({
        "window": window,
        "step": step,
        "request": request,
        "reply": reply.as_ref().ok(),
        "error": reply.as_ref().err().map(|e| e.to_string()),
        "attempts": attempts.iter().map(|a| json!({"status": a.status, "millis": a.millis as u64, "error": a.error})).collect::<Vec<_>>(),
    })
}
