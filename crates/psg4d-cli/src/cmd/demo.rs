//! `psg4d demo`: the main job, from simulated pixels to a robot action.

use crate::args::DemoArgs;
use crate::progress::Bar;
use anyhow::Result;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

pub fn run(a: DemoArgs) -> Result<ExitCode> {
    demo(&a.out, a.model.as_deref())
}

/// `[start-end s] action target` of one emitted action.
pub fn action_line(o: &psg4d_agent::ActionOut) -> String {
    format!(
        "[{:.0}-{:.0} s] {}{}",
        o.start_s,
        o.end_s,
        o.action,
        o.target
            .as_ref()
            .map(|t| format!(" {t}"))
            .unwrap_or_default()
    )
}

/// Where a shipped model was found (see [`find_model`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Found {
    /// Given with `--model`.
    Given,
    /// Under the folder the `PSG4D_MODELS` variable names.
    Variable,
    /// In a `models/` folder beside the executable (`above`: in a folder
    /// above it; a checkout's `target/release/psg4d` finds the checkout's
    /// `models/` so).
    Executable { above: bool },
    /// In `models/` in the working directory (`above`: in a folder above it).
    WorkingDirectory { above: bool },
}

/// A shipped model `name` (a folder of `models/`), looked up at run time
/// in this order: `--model` (`given`), `$PSG4D_MODELS/<name>`, a `models/`
/// folder beside the executable or in a folder above it, then one in the
/// working directory or above it. A folder counts when it holds
/// `config.json`. The error lists every place looked at and how to fix it.
pub fn find_model(name: &str, given: Option<&Path>) -> Result<(PathBuf, Found)> {
    if let Some(p) = given {
        return Ok((p.to_path_buf(), Found::Given));
    }
    let holds = |dir: &Path| dir.join("config.json").is_file();
    let mut looked = Vec::new();
    if let Some(root) = std::env::var_os("PSG4D_MODELS").filter(|v| !v.is_empty()) {
        let dir = PathBuf::from(root).join(name);
        if holds(&dir) {
            return Ok((dir, Found::Variable));
        }
        anyhow::bail!(
            "PSG4D_MODELS is set, but {} holds no model (no config.json): point PSG4D_MODELS at the folder that holds {name}/ (a checkout's models/), or pass --model DIR",
            dir.display()
        );
    }
    let up = |start: PathBuf, found: fn(bool) -> Found, looked: &mut Vec<PathBuf>| {
        for (k, dir) in start.ancestors().take(4).enumerate() {
            let cand = dir.join("models").join(name);
            if holds(&cand) {
                return Some((cand, found(k > 0)));
            }
            if !looked.contains(&cand) {
                looked.push(cand);
            }
        }
        None
    };
    let exe_dir = std::env::current_exe()
        .ok()
        .and_then(|e| e.canonicalize().ok())
        .and_then(|e| e.parent().map(Path::to_path_buf));
    let cwd = std::env::current_dir().ok();
    let hit = exe_dir
        .and_then(|d| up(d, |above| Found::Executable { above }, &mut looked))
        .or_else(|| {
            cwd.clone()
                .and_then(|d| up(d, |above| Found::WorkingDirectory { above }, &mut looked))
        });
    if let Some((dir, found)) = hit {
        // Relative to the working directory when it is inside it, as the
        // user would type it.
        let dir = cwd
            .and_then(|c| c.canonicalize().ok())
            .and_then(|c| dir.strip_prefix(c).ok().map(Path::to_path_buf))
            .unwrap_or(dir);
        return Ok((dir, found));
    }
    let list: Vec<String> = looked
        .iter()
        .map(|p| format!("  {}", p.display()))
        .collect();
    anyhow::bail!(
        "the shipped model {name:?} was not found; looked in\n{}\nPass --model DIR, set PSG4D_MODELS to the folder that holds {name}/ (a checkout's models/), or copy that models/ folder beside the psg4d executable",
        list.join("\n")
    )
}

fn demo(out: &Path, model: Option<&Path>) -> Result<ExitCode> {
    use psg4d_data::Video;
    use psg4d_sim::{write::OutLayout, Preset, Scene, SimConfig};
    let (model_dir, found) = find_model("demo", model)?;
    let t0 = std::time::Instant::now();
    let data = out.join("data");
    let cfg = SimConfig {
        preset: Preset::Gta,
        videos: 1,
        frames: 150,
        width: 320,
        height: 240,
        fps: 15.0,
        seed: 0,
        splits: vec![("demo".into(), 1.0)],
        scene: Some(Scene::DrinkDrop),
        scene_every: None,
        sensor: None,
        sensors: Vec::new(),
        scenes: Default::default(),
    };
    println!("1. simulating the robot-demo scene (a person drinks from a bottle, drops it, walks away): 150 frames of 320x240 RGB-D");
    psg4d_sim::simulate(&cfg, OutLayout::Native, &data, &psg4d_data::Silent)?;
    let video = data.join("gta_demo_0000");
    let gt = psg4d_core::read_scene_graph(&video.join("scene_graph.json"))?;
    let how = match found {
        Found::Given => "",
        Found::Variable => ", found through PSG4D_MODELS",
        Found::Executable { above: false } => ", found beside the executable",
        Found::Executable { above: true } => ", found in a folder above the executable",
        Found::WorkingDirectory { above: false } => ", found in the working directory",
        Found::WorkingDirectory { above: true } => {
            ", found in a folder above the working directory"
        }
    };
    println!(
        "2. running the shipped PSG4DFormer ({}{how}) on the RGB-D frames: stage 1 (dual ResNet + SA-Gate + Mask2Former), tracking, relation model",
        model_dir.display()
    );
    let p = psg4d_model::pipeline::Pipeline::load(&model_dir, &super::device())?;
    let vid = psg4d_data::native::NativeVideo::open(&video, "gta_demo_0000")?;
    let bar = Bar::new(vid.num_frames() as u64, "infer");
    let t1 = std::time::Instant::now();
    let pred = p.infer(&vid, &mut |_| bar.0.inc(1))?;
    bar.0.finish_and_clear();
    let secs = t1.elapsed().as_secs_f64();
    let pred_path = out.join("scene_graph.pred.json");
    psg4d_core::write_scene_graph(&pred_path, &pred)?;
    let matches = psg4d_eval::prediction_matches(&gt, &pred);
    println!(
        "   {} entities and {} ranked relations in {secs:.1} s ({:.1} frames/s), written to {}",
        pred.entities.len(),
        pred.relations.len(),
        vid.num_frames() as f64 / secs,
        pred_path.display()
    );
    let name = |id: u32| {
        pred.entity(id)
            .map(|e| format!("{}-{}", e.category, e.id))
            .unwrap_or_else(|| format!("?-{id}"))
    };
    let mut top: Vec<usize> = (0..pred.relations.len().min(12)).collect();
    top.sort_by_key(|&i| pred.relations[i].spans.first().map_or(0, |s| s.start));
    println!("   its top relations (✓: a ground-truth relation with temporal IoU ≥ 0.5; ≈: the right triplet on other frames):");
    for i in top {
        let r = &pred.relations[i];
        let spans: Vec<String> = r
            .spans
            .iter()
            .map(|s| format!("{}–{}", s.start, s.end))
            .collect();
        println!(
            "   {} frames {}: {} {} {}  (score {:.2}){}",
            match matches[i] {
                Some(t) if t >= 0.5 => "✓",
                Some(_) => "≈",
                None => " ",
            },
            spans.join(", "),
            name(r.subject),
            r.predicate,
            name(r.object),
            r.score.unwrap_or(0.0),
            matches[i]
                .map(|t| format!(", temporal IoU {t:.2}"))
                .unwrap_or_default()
        );
    }
    let right = matches.iter().take(20).filter(|m| m.is_some()).count();
    let on_time = matches
        .iter()
        .take(20)
        .filter(|m| m.is_some_and(|t| t >= 0.5))
        .count();
    println!(
        "   {right} of the top {} relations match one of the {} ground-truth relations, {on_time} of them with temporal IoU ≥ 0.5",
        pred.relations.len().min(20),
        gt.relations.len()
    );
    // How well stage 1 found each ground-truth thing: the volume IoU of the
    // best predicted tube of its category.
    let tubes: Vec<String> = gt
        .entities
        .iter()
        .filter(|e| gt.vocabulary.is_thing(&e.category))
        .map(|g| {
            let best = pred
                .entities
                .iter()
                .filter(|p| p.category == g.category)
                .filter_map(|p| g.tube.volume_iou(&p.tube).ok().map(|v| (v, p.id)))
                .max_by(|a, b| a.0.total_cmp(&b.0));
            match best {
                Some((v, id)) => format!("{}-{} {v:.2} ({}-{id})", g.category, g.id, g.category),
                None => format!("{}-{} not found", g.category, g.id),
            }
        })
        .collect();
    println!(
        "   ground-truth things and the volume IoU of their best predicted tube: {}",
        tubes.join(", ")
    );
    println!(
        "3. the service robot, one update per 5 s window, offline planner{}:",
        if std::env::var("PSG4D_LLM_URL").is_ok() {
            " and the LLM at $PSG4D_LLM_URL"
        } else {
            ""
        }
    );
    // The robot bridge of `psg4d agent` and `psg4d run`, with 5 s windows,
    // its actions collected here rather than sent anywhere.
    let llm_url = std::env::var("PSG4D_LLM_URL").ok();
    let mut opts = psg4d_agent::BridgeOptions::offline("-", 5.0);
    if llm_url.is_some() {
        opts.planner = psg4d_agent::PlannerKind::Llm;
        opts.llm_url = llm_url;
        opts.llm_model = std::env::var("PSG4D_LLM_MODEL").unwrap_or_else(|_| "default".into());
    }
    let replay = |g: &psg4d_core::SceneGraph4D,
                  opts: &psg4d_agent::BridgeOptions,
                  said: &mut Vec<String>|
     -> Result<Vec<psg4d_agent::ActionOut>> {
        let mut bridge =
            psg4d_agent::Bridge::with_sink(opts, Box::new(psg4d_agent::Collect::default()))?;
        let mut session = psg4d_agent::Session::new();
        let mut outs = Vec::new();
        for w in psg4d_agent::windows(g.num_frames, cfg.fps, opts.window) {
            outs.push(bridge.window(&mut session, g, cfg.fps, &w, &mut |t| {
                said.push(t.to_string())
            })?);
        }
        Ok(outs)
    };
    let (_, fixes) = psg4d_agent::prepared(&pred, cfg.fps, &opts.agent_config());
    if fixes.is_empty() {
        println!("   (no relations contradict each other; docs/agent.md has the rules)");
    } else {
        println!(
            "   before the robot reads the graph, {} contradictions are resolved (docs/agent.md):",
            fixes.len()
        );
        for f in &fixes {
            println!(
                "      {}: frames {}–{} of {} {} ({})",
                f.rule,
                f.frames.start,
                f.frames.end,
                f.relation,
                if f.added { "added" } else { "removed" },
                f.why
            );
        }
    }
    let mut said = Vec::new();
    let outs = replay(&pred, &opts, &mut said)?;
    for (o, text) in outs.iter().zip(&said) {
        let short: String = text.chars().take(160).collect();
        println!(
            "   [{:.0}-{:.0} s] {}{}",
            o.start_s,
            o.end_s,
            short,
            if text.chars().count() > 160 {
                "…"
            } else {
                ""
            }
        );
        println!(
            "   -> action: {}{} ({}{})",
            o.action,
            o.target
                .as_ref()
                .map(|t| format!(" {t}"))
                .unwrap_or_default(),
            o.source,
            o.note
                .as_ref()
                .map(|n| format!(", {n}"))
                .unwrap_or_default()
        );
        for e in &o.evidence {
            println!(
                "      because: {} ({:.1}–{:.1} s{}{})",
                e.relation,
                e.start_s,
                e.end_s,
                e.score
                    .map(|s| format!(", score {s:.2}"))
                    .unwrap_or_default(),
                e.inferred
                    .as_ref()
                    .map(|i| format!("; inferred: {i}"))
                    .unwrap_or_default()
            );
        }
    }
    // The same robot on the simulator's ground truth: what a perfect stage 1 would give it.
    let perfect = replay(
        &gt,
        &psg4d_agent::BridgeOptions::offline("-", 5.0),
        &mut Vec::new(),
    )?;
    let choices: Vec<String> = perfect.iter().map(action_line).collect();
    println!(
        "   on the simulator's ground-truth graph instead (a perfect stage 1) the offline planner chooses: {}",
        choices.join(", ")
    );
    println!("4. drawing the predicted masks, labels and relation timeline:");
    let gif = super::viz::viz(
        &video,
        None,
        &Default::default(),
        Some(&pred_path),
        8,
        2,
        &out.join("viz"),
    )?;
    println!(
        "done in {:.1} s: open {} (frames in {})",
        t0.elapsed().as_secs_f64(),
        gif.display(),
        out.join("viz/frames").display()
    );
    Ok(ExitCode::SUCCESS)
}
