//! Scene graph → the robot's periodic updates, in the paper's words:
//! `In the past 30s, what I captured is: <from 3.2s to 11.0s, person-1
//! holding bottle-2>, <…>.`
//!
//! A span `[s, e]` of inclusive frames covers the time from `s / fps` to
//! `(e + 1) / fps`; a window `k` of length `W` covers `[k·W, (k+1)·W)`.
//! Only relations overlapping a window appear, clipped to it, ordered by
//! start time (then end, subject, predicate, object). Entities are named
//! `<category>-<id>` from the graph's ids, so a name means the same entity
//! in every window.

use psg4d_core::{Entity, SceneGraph4D};
use std::fmt::Write;

/// One window of video time, seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    pub index: usize,
    pub start: f64,
    pub end: f64,
}

/// A relation as it appears in one window.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    pub start: f64,
    pub end: f64,
    pub subject: u32,
    pub predicate: String,
    pub object: u32,
    /// The relation's score, when the graph gives one.
    pub score: Option<f64>,
}

/// The windows covering a graph of `num_frames` at `fps`.
pub fn windows(num_frames: u32, fps: f64, length: f64) -> Vec<Window> {
    let dur = num_frames as f64 / fps;
    let n = (dur / length).ceil().max(1.0) as usize;
    (0..n)
        .map(|k| Window {
            index: k,
            start: k as f64 * length,
            end: ((k + 1) as f64 * length).min(dur),
        })
        .collect()
}

/// A name safe to put in a prompt: the category (ASCII letters, digits,
/// space, `-`, `_` kept, at most 40 characters; anything else dropped, so
/// no quotes, punctuation or newlines reach the model), then `-<id>`.
pub fn entity_name(e: &Entity) -> String {
    let clean: String = e
        .category
        .chars()
        .filter(|c| c.is_ascii_alphanumeric() || matches!(c, ' ' | '-' | '_'))
        .take(40)
        .collect();
    let clean = clean.trim();
    format!(
        "{}-{}",
        if clean.is_empty() { "thing" } else { clean },
        e.id
    )
}

/// Relations overlapping `w`, clipped to it, in order.
pub fn events(g: &SceneGraph4D, fps: f64, w: &Window) -> Vec<Event> {
    let mut out = Vec::new();
    for r in &g.relations {
        for s in &r.spans {
            let (a, b) = (s.start as f64 / fps, (s.end as f64 + 1.0) / fps);
            if b <= w.start || a >= w.end {
                continue;
            }
            out.push(Event {
                start: a.max(w.start),
                end: b.min(w.end),
                subject: r.subject,
                predicate: r.predicate.clone(),
                object: r.object,
                score: r.score,
            });
        }
    }
    out.sort_by(|x, y| {
        x.start
            .total_cmp(&y.start)
            .then(x.end.total_cmp(&y.end))
            .then(x.subject.cmp(&y.subject))
            .then(x.predicate.cmp(&y.predicate))
            .then(x.object.cmp(&y.object))
    });
    out
}

fn seconds(x: f64) -> String {
    if (x - x.round()).abs() < 1e-9 {
        format!("{}", x.round() as i64)
    } else {
        format!("{x}")
    }
}

/// The update text of one window.
pub fn window_text(g: &SceneGraph4D, fps: f64, length: f64, w: &Window) -> String {
    let name = |id: u32| {
        g.entity(id)
            .map(entity_name)
            .unwrap_or_else(|| format!("thing-{id}"))
    };
    let evs = events(g, fps, w);
    let mut s = format!("In the past {}s, what I captured is: ", seconds(length));
    if evs.is_empty() {
        s.push_str("nothing new.");
        return s;
    }
    let parts: Vec<String> = evs
        .iter()
        .map(|e| {
            format!(
                "<from {:.1}s to {:.1}s, {} {} {}>",
                e.start,
                e.end,
                name(e.subject),
                e.predicate,
                name(e.object)
            )
        })
        .collect();
    s.push_str(&parts.join(", "));
    s.push('.');
    s
}

/// Where an entity is, from its last 3D centroid inside the window (camera
/// coordinates: +X right, +Y down, +Z forward): `(ahead, left)` in metres.
pub fn position(e: &Entity, fps: f64, w: &Window) -> Option<(f64, f64)> {
    let cs = e.centroids.as_ref()?;
    let mut best = None;
    for (k, f) in e.tube.frames().iter().enumerate() {
        let t = *f as f64 / fps;
        if t >= w.start && t < w.end {
            if let Some(Some(c)) = cs.get(k) {
                best = Some((c[2], -c[0]));
            }
        }
    }
    best
}

/// Spatial grounding lines for the entities a window's events mention:
/// `bottle-2: 2.4 m ahead, 0.5 m left`.
pub fn grounding(g: &SceneGraph4D, fps: f64, w: &Window) -> Vec<String> {
    let mut ids: Vec<u32> = Vec::new();
    for e in events(g, fps, w) {
        for id in [e.subject, e.object] {
            if !ids.contains(&id) {
                ids.push(id);
            }
        }
    }
    let mut out = Vec::new();
    for id in ids {
        let Some(e) = g.entity(id) else { continue };
        if let Some((ahead, left)) = position(e, fps, w) {
            let mut line = String::new();
            let _ = write!(line, "{}: {:.1} m ahead, ", entity_name(e), ahead);
            if left >= 0.0 {
                let _ = write!(line, "{:.1} m left", left);
            } else {
                let _ = write!(line, "{:.1} m right", -left);
            }
            out.push(line);
        }
    }
    out
}
