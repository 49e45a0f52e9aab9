//! `psg4d bench robot`: the robot on unseen robot scenes. Each scene is
//! simulated at each seed (320×240, 15 fps, the demo's camera), the
//! pipeline predicts its graph, the offline planner acts on it window by
//! window, and each video is judged:
//!
//! - **drink-drop**: right when the robot picks up a bottle whose predicted
//!   track has volume IoU ≥ 0.5 with the true bottle, and a `dropping`
//!   relation on that track (after the agent's score threshold and
//!   consistency rules) has temporal IoU ≥ 0.5 with the true drop, and no
//!   pick-up came in a window that ends before the drop starts;
//! - **the negatives** (drink-keep, drink-table, walk-by): right when the
//!   robot never emits `pick_up_litter`.

use crate::args::{parse_seconds, RobotArgs, SceneArg};
use crate::progress::Bar;
use anyhow::{Context, Result};
use psg4d_core::{SceneGraph4D, Span};
use psg4d_sim::Scene;
use serde_json::json;
use std::process::ExitCode;

/// Frames of a span list, as a sorted set.
fn frames(spans: &[Span]) -> std::collections::BTreeSet<u32> {
    spans.iter().flat_map(|s| s.start..=s.end).collect()
}

/// Temporal IoU of two span lists (0 when both are empty).
pub fn span_iou(a: &[Span], b: &[Span]) -> f64 {
    let (a, b) = (frames(a), frames(b));
    let union = a.union(&b).count();
    if union == 0 {
        0.0
    } else {
        a.intersection(&b).count() as f64 / union as f64
    }
}

/// One judged video.
#[derive(Debug, Clone)]
pub struct Judged {
    pub scene: String,
    pub seed: u64,
    /// `[start-end s] action target` per window.
    pub actions: Vec<String>,
    /// Predicted bottle tracks overlapping the true bottle, and the best
    /// one's volume IoU.
    pub bottle_tracks: usize,
    pub bottle_viou: f64,
    /// On a drop: the temporal IoU of the predicted drop on the picked
    /// bottle with the true drop (`None`: nothing picked, or no drop).
    pub drop_tiou: Option<f64>,
    pub right: bool,
}

/// Judges one video's predicted graph `pred` against its truth `gt`, given
/// the robot's actions and the graph the agent read (`read`).
pub fn judge(
    scene: Scene,
    seed: u64,
    gt: &SceneGraph4D,
    pred: &SceneGraph4D,
    read: &SceneGraph4D,
    outs: &[psg4d_agent::ActionOut],
) -> Judged {
    // The act's bottle: the one the person holds or walks past (the
    // bottle with the most ground-truth relations).
    let bottle = gt
        .entities
        .iter()
        .filter(|e| e.category == "bottle")
        .max_by_key(|e| {
            gt.relations
                .iter()
                .filter(|r| r.subject == e.id || r.object == e.id)
                .count()
        });
    let viou = |id: u32| -> f64 {
        match (bottle, pred.entity(id)) {
            (Some(b), Some(p)) => b.tube.volume_iou(&p.tube).unwrap_or(0.0),
            _ => 0.0,
        }
    };
    let overlapping: Vec<f64> = pred
        .entities
        .iter()
        .filter(|e| e.category == "bottle")
        .map(|e| viou(e.id))
        .filter(|&v| v > 0.0)
        .collect();
    let picks: Vec<u32> = outs
        .iter()
        .filter(|o| o.action == "pick_up_litter")
        .filter_map(|o| o.target_id)
        .collect();
    let true_drop: Vec<Span> = gt
        .relations
        .iter()
        .filter(|r| r.predicate == "dropping" && bottle.is_some_and(|b| r.object == b.id))
        .flat_map(|r| r.spans.iter().copied())
        .collect();
    let drop_tiou = picks
        .iter()
        .map(|&id| {
            let spans: Vec<Span> = read
                .relations
                .iter()
                .filter(|r| r.predicate == "dropping" && r.object == id)
                .flat_map(|r| r.spans.iter().copied())
                .collect();
            (id, span_iou(&spans, &true_drop))
        })
        .max_by(|a, b| a.1.total_cmp(&b.1));
    // A pick-up in a window that ends before the true drop starts is wrong
    // whatever comes later.
    let drop_start = true_drop.iter().map(|s| s.start).min();
    let early = outs.iter().any(|o| {
        o.action == "pick_up_litter"
            && drop_start.is_some_and(|d| o.end_s <= d as f64 / gt.fps.unwrap_or(15.0))
    });
    let right = if scene == Scene::DrinkDrop {
        !early && drop_tiou.is_some_and(|(id, t)| t >= 0.5 && viou(id) >= 0.5)
    } else {
        picks.is_empty()
    };
    Judged {
        scene: scene.name().to_string(),
        seed,
        actions: outs.iter().map(super::demo::action_line).collect(),
        bottle_tracks: overlapping.len(),
        bottle_viou: overlapping.iter().copied().fold(0.0, f64::max),
        drop_tiou: (scene == Scene::DrinkDrop)
            .then_some(drop_tiou.map(|d| d.1))
            .flatten(),
        right,
    }
}

impl Judged {
    fn to_json(&self) -> serde_json::Value {
        json!({
            "scene": self.scene, "seed": self.seed, "actions": self.actions,
            "bottle_tracks": self.bottle_tracks, "bottle_viou": self.bottle_viou,
            "drop_tiou": self.drop_tiou, "right": self.right,
        })
    }
}

pub fn run(a: RobotArgs) -> Result<ExitCode> {
    use psg4d_data::Video;
    let window = parse_seconds(&a.window, "--window")?;
    let (model, _) = super::demo::find_model("demo", a.model.as_deref())?;
    let scenes: Vec<Scene> = if a.scenes.is_empty() {
        Scene::ALL.to_vec()
    } else {
        a.scenes.iter().map(|s| SceneArg::scene(*s)).collect()
    };
    if scenes.contains(&Scene::Robot) {
        anyhow::bail!(
            "--scenes: name the scenes one by one (drink-drop, drink-keep, drink-table, walk-by)"
        );
    }
    if a.seeds.is_empty() {
        anyhow::bail!("--seeds: expected at least one seed");
    }
    if let Some(bad) = a.min_score.iter().find(|m| !(0.0..=1.0).contains(*m)) {
        anyhow::bail!("--min-score: expected scores in [0, 1], found {bad}");
    }
    let p = psg4d_model::pipeline::Pipeline::load(&model, &super::device())?;
    let thresholds: Vec<Option<f64>> = if a.min_score.is_empty() {
        vec![None]
    } else {
        a.min_score.iter().map(|&m| Some(m)).collect()
    };
    let fps = 15.0;
    // Per threshold, the judged videos in order.
    let mut rows: Vec<Vec<Judged>> = thresholds.iter().map(|_| Vec::new()).collect();
    let bar = Bar::new((scenes.len() * a.seeds.len()) as u64, "robot");
    for &scene in &scenes {
        for &seed in &a.seeds {
            bar.0.set_message(format!("{} seed {seed}", scene.name()));
            let data = a.out.join(format!("{}-{seed}", scene.name()));
            let cfg = psg4d_sim::SimConfig {
                preset: psg4d_sim::Preset::Gta,
                videos: 1,
                frames: a.frames,
                width: 320,
                height: 240,
                fps,
                seed,
                splits: vec![("test".into(), 1.0)],
                scene: Some(scene),
                scene_every: None,
                sensor: None,
                sensors: Vec::new(),
                scenes: Default::default(),
            };
            cfg.check().map_err(anyhow::Error::msg)?;
            psg4d_sim::simulate(
                &cfg,
                psg4d_sim::write::OutLayout::Native,
                &data,
                &psg4d_data::Silent,
            )?;
            let video = data.join("gta_test_0000");
            let gt = psg4d_core::read_scene_graph(&video.join("scene_graph.json"))?;
            let vid = psg4d_data::native::NativeVideo::open(&video, "gta_test_0000")?;
            let pred = p.infer(&vid, &mut |_| {})?;
            psg4d_core::write_scene_graph(&data.join("scene_graph.pred.json"), &pred)?;
            for (k, &m) in thresholds.iter().enumerate() {
                let mut opts = psg4d_agent::BridgeOptions::offline("-", window);
                opts.min_score = m;
                let mut bridge = psg4d_agent::Bridge::with_sink(
                    &opts,
                    Box::new(psg4d_agent::Collect::default()),
                )?;
                let mut session = psg4d_agent::Session::new();
                let mut outs = Vec::new();
                for w in psg4d_agent::windows(vid.num_frames(), fps, window) {
                    outs.push(bridge.window(&mut session, &pred, fps, &w, &mut |_| {})?);
                }
                let (read, _) = psg4d_agent::prepared(&pred, fps, &opts.agent_config());
                rows[k].push(judge(scene, seed, &gt, &pred, &read, &outs));
            }
            bar.0.inc(1);
        }
    }
    bar.0.finish_and_clear();
    let score_of = |m: Option<f64>| m.unwrap_or(psg4d_agent::DEFAULT_MIN_SCORE);
    let mut md = String::new();
    if let [one] = rows.as_slice() {
        md += "| scene | seed | the robot's actions | bottle tracks | best bottle volume IoU | drop temporal IoU | right |\n|---|---|---|---|---|---|---|\n";
        for r in one {
            md += &format!(
                "| {} | {} | {} | {} | {:.2} | {} | {} |\n",
                r.scene,
                r.seed,
                r.actions.join(", "),
                r.bottle_tracks,
                r.bottle_viou,
                r.drop_tiou.map_or("—".to_string(), |t| format!("{t:.2}")),
                if r.right { "✓" } else { "✗" }
            );
        }
        md.push('\n');
    }
    md += &format!(
        "| min score | {} | all |\n|---|{}---|\n",
        scenes
            .iter()
            .map(|s| format!("{} right", s.name()))
            .collect::<Vec<_>>()
            .join(" | "),
        "---|".repeat(scenes.len())
    );
    let mut summary = Vec::new();
    for (k, &m) in thresholds.iter().enumerate() {
        let mut cells = Vec::new();
        let mut per = Vec::new();
        for &scene in &scenes {
            let of: Vec<&Judged> = rows[k].iter().filter(|r| r.scene == scene.name()).collect();
            let right = of.iter().filter(|r| r.right).count();
            cells.push(format!("{right} of {}", of.len()));
            per.push(json!({"scene": scene.name(), "videos": of.len(), "right": right}));
        }
        let all = rows[k].iter().filter(|r| r.right).count();
        md += &format!(
            "| {:.2} | {} | {all} of {} |\n",
            score_of(m),
            cells.join(" | "),
            rows[k].len()
        );
        summary.push(
            json!({"min_score": score_of(m), "scenes": per, "right": all,
            "videos": rows[k].iter().map(Judged::to_json).collect::<Vec<_>>()}),
        );
    }
    md += "\nright: on drink-drop, the robot picked up the dropped bottle on a dropping relation within the true drop (temporal IoU ≥ 0.5, the bottle's track at volume IoU ≥ 0.5) and none before it; on the others, it never picked up litter\n";
    std::fs::create_dir_all(&a.out).with_context(|| a.out.display().to_string())?;
    let mdp = a.out.join("robot.md");
    psg4d_core::io::write_atomic(&mdp, md.as_bytes()).with_context(|| mdp.display().to_string())?;
    let js = json!({
        "model": model.display().to_string(), "seeds": a.seeds, "frames": a.frames,
        "window_s": window, "runs": summary,
    });
    let jsp = a.out.join("robot.json");
    let mut bytes = serde_json::to_vec_pretty(&js)?;
    bytes.push(b'\n');
    psg4d_core::io::write_atomic(&jsp, &bytes).with_context(|| jsp.display().to_string())?;
    print!("{md}");
    println!("written to {} and {}", mdp.display(), jsp.display());
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn span_iou_counts_frames() {
        let s = |a: u32, b: u32| Span::new(a, b);
        assert_eq!(span_iou(&[s(118, 124)], &[s(118, 124)]), 1.0);
        assert_eq!(span_iou(&[s(118, 121)], &[s(120, 124)]), 2.0 / 7.0);
        assert_eq!(span_iou(&[s(0, 1), s(10, 11)], &[s(1, 10)]), 2.0 / 12.0);
        assert_eq!(span_iou(&[], &[]), 0.0);
    }
}
