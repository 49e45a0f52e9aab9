//! `psg4d`: the command-line program of the psg4d toolkit. One subcommand
//! per job; all behaviour lives in the library crates, this binary parses
//! arguments, draws progress bars and prints.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use psg4d_core::schema::{parse_scene_graph, validate};
use psg4d_data::stats::{dataset_stats, validate_dataset, Stats};
use psg4d_data::{convert_to_native, open_dataset, Layout, Progress};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

mod datasets;
mod drive;
mod live;
mod rel;
mod rrd;

#[derive(Parser)]
#[command(name = "psg4d", version, about = "4D Panoptic Scene Graph generation: datasets, models, evaluation", long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Summarise a dataset (any layout) or a single scene-graph JSON file:
    /// videos, frames, resolution, entities per category, relations per
    /// predicate, relation length statistics. Reads annotations only.
    Info {
        /// A dataset folder (native, PSG4D-GTA or PSG4D-HOI) or a scene-graph .json file.
        path: PathBuf,
    },
    /// Check a dataset or a scene-graph file. Exits 0 and says so when
    /// valid; otherwise lists every problem (file, field, expected, found)
    /// and exits 1. For datasets every frame file is read.
    Validate {
        /// A dataset folder or a scene-graph .json file.
        path: PathBuf,
        /// Skip and report missing frames, unknown predicates and spans past the end (a dataset's).
        #[arg(long)]
        lenient: bool,
    },
    /// Convert a published layout into the native layout. Resumable: a
    /// rerun skips videos already finished; every file is written atomically.
    Convert {
        /// Layout of the source.
        #[arg(long, value_enum)]
        from: FromLayout,
        /// Source dataset folder.
        src: PathBuf,
        /// Destination folder (created).
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        data: datasets::DataOpts,
    },
    /// Score predicted scene graphs against ground truth: R@K and mR@K
    /// (paper protocol by default, or OpenPVSG's), a table on stdout and
    /// optionally the documented JSON. `psg4d eval merge PARTS...` combines
    /// shard results into exactly the numbers of a single run.
    #[command(args_conflicts_with_subcommands = true)]
    Eval {
        #[command(subcommand)]
        merge: Option<EvalCommand>,
        #[command(flatten)]
        args: EvalArgs,
    },
    /// Generate a synthetic RGB-D dataset with exact panoptic masks and
    /// dynamic scene graphs computed from the simulated world, in the
    /// native or a published layout. Deterministic (same options, same
    /// bytes), parallel over videos, resumable.
    Simulate(SimArgs),
    /// Turn frames of an RGB-D video (any layout) into coloured point
    /// clouds: binary PLY files (x y z float, red green blue uchar, entity
    /// int) and a scene graph with point mask tubes.
    Points {
        /// Dataset folder (native, PSG4D-GTA or PSG4D-HOI).
        dataset: PathBuf,
        /// Video id.
        #[arg(long)]
        video: String,
        /// Frames: `a..b` (a to b−1), `a..=b`, or one index; all by default.
        #[arg(long)]
        frames: Option<String>,
        /// Keep points closer than this depth λ (metres).
        #[arg(long, default_value_t = 20.0)]
        max_depth: f64,
        /// Voxel-grid downsampling with this edge (metres).
        #[arg(long)]
        voxel: Option<f64>,
        /// World coordinates instead of camera coordinates (+Z forward).
        #[arg(long)]
        world: bool,
        /// Destination folder (created).
        #[arg(long)]
        out: PathBuf,
    },
    /// Replay a saved scene graph as the service robot would live: every
    /// window, the update text (stderr), advice from an LLM or the offline
    /// planner, and one validated action as a JSON line.
    Agent(AgentArgs),
    /// Draw a video with its scene graph: coloured masks with `category-id`
    /// labels and a relation timeline under each frame, as PNG frames and
    /// an animated GIF.
    Viz {
        /// A native video folder (with camera.json and rgb/), or a dataset with --id.
        #[arg(long)]
        video: PathBuf,
        /// Video id inside a dataset (any layout) given as --video.
        #[arg(long)]
        id: Option<String>,
        /// Scene graph to draw (default: the video's ground truth).
        #[arg(long)]
        graph: Option<PathBuf>,
        /// Timeline rows at most.
        #[arg(long, default_value_t = 10)]
        rows: usize,
        /// Draw every k-th frame.
        #[arg(long, default_value_t = 1)]
        every: u32,
        /// Destination folder (created): frames/*.png and preview.gif.
        #[arg(long, required_unless_present = "rerun")]
        out: Option<PathBuf>,
        /// Also (or only) write a Rerun recording (`rerun out.rrd` opens it):
        /// images, panoptic ids, depth, the world point cloud, camera,
        /// centroid tracks and relations. Needs a build with `--features rerun`.
        #[arg(long, value_name = "OUT.rrd")]
        rerun: Option<PathBuf>,
    },
    /// The main job: simulate the paper's robot-demo scene, show its 4D
    /// scene graph as text and pictures, and let the robot choose an action.
    Demo {
        /// Where to write the data and the pictures.
        #[arg(long, default_value = "psg4d-demo")]
        out: PathBuf,
        /// The model folder (default: the shipped models/demo).
        #[arg(long)]
        model: Option<PathBuf>,
    },
    /// The whole pipeline on a video: stage 1, tracking and the relation
    /// model; writes a native scene graph with entities (tubes, categories,
    /// scores, 3D centroids) and ranked relations.
    Infer {
        /// A relation run or model folder (config.json, model.safetensors, seg/).
        #[arg(long)]
        model: PathBuf,
        /// A native video folder, or a dataset with --id.
        #[arg(long)]
        video: PathBuf,
        #[arg(long)]
        id: Option<String>,
        /// The scene-graph file to write.
        #[arg(long)]
        out: PathBuf,
        /// Also write a Rerun recording of the video and the inferred graph.
        /// Needs a build with `--features rerun`.
        #[arg(long, value_name = "OUT.rrd")]
        rerun: Option<PathBuf>,
    },
    /// The service robot live: reads frames as a camera writes them into a
    /// folder, runs the whole pipeline frame by frame and the relation model
    /// over each window, and emits one validated action per window.
    Run(live::RunArgs),
    /// Benchmarks that train and score models.
    Bench {
        #[command(subcommand)]
        what: BenchCommand,
    },
    /// Train a model.
    Train {
        #[command(subcommand)]
        what: TrainCommand,
    },
    /// Run a trained stage-1 model on a video: per-frame panoptic segments
    /// tracked into mask tubes (a native scene graph with entities only)
    /// and feature tubes (safetensors).
    Segment {
        /// A model or run folder (config.json + model.safetensors).
        #[arg(long)]
        model: PathBuf,
        /// A native video folder, or a dataset with --id.
        #[arg(long)]
        video: PathBuf,
        #[arg(long)]
        id: Option<String>,
        /// Destination folder (created).
        #[arg(long)]
        out: PathBuf,
    },
    /// Write a tiny example dataset (2 videos × 5 frames of 12×8, known
    /// masks and relations) in a published layout, to try the commands on.
    ExampleData {
        /// Layout to write.
        #[arg(long, value_enum)]
        layout: FromLayout,
        /// Destination folder (created).
        #[arg(long)]
        out: PathBuf,
        /// For PSG4D-HOI: the tree the PSG4D code reads (HOI4D_release, transposed HOI4D_mask, mask_id / object_id) instead of the README's.
        #[arg(long)]
        official: bool,
    },
    /// Look at a folder that should hold PSG4D-GTA or PSG4D-HOI: which
    /// layout it looks like, what is present, and for each missing piece
    /// the step that produces it. Exits 1 when a required piece is missing.
    Doctor {
        /// The dataset folder.
        path: PathBuf,
    },
    /// Make the frames a published layout needs from what its download ships.
    Prepare {
        #[command(subcommand)]
        what: PrepareCommand,
    },
}

#[derive(Subcommand)]
enum PrepareCommand {
    /// Decode HOI4D's image.mp4 and depth_video.avi into align_rgb/00000.jpg
    /// and align_depth/00000.png (ffmpeg, 15 fps, as the official steps do)
    /// for every annotated video that lacks frames. Without ffmpeg on the
    /// PATH, prints the commands instead (and exits 1).
    Hoi {
        /// The PSG4D-HOI root (with psg4d_hoi.json and HOI4D_release/).
        path: PathBuf,
        /// Only print the commands.
        #[arg(long)]
        dry_run: bool,
    },
}

#[derive(clap::Args)]
struct SimArgs {
    /// World to build: egocentric table-top (hoi) or third-person streets and rooms (gta).
    #[arg(long, value_enum)]
    preset: PresetArg,
    /// Number of videos (split 70/15/15 into train/val/test unless --split is given).
    #[arg(long, default_value_t = 8)]
    videos: usize,
    /// Frames per video.
    #[arg(long, default_value_t = 96)]
    frames: u32,
    /// Frame size, WIDTHxHEIGHT.
    #[arg(long, default_value = "320x240")]
    size: String,
    /// Frames per second.
    #[arg(long, default_value_t = 15.0)]
    fps: f64,
    /// Random seed: the same seed and options give byte-identical output.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output layout.
    #[arg(long, value_enum, default_value = "native")]
    layout: OutLayoutArg,
    /// Put every video in this one split instead of train/val/test.
    #[arg(long)]
    split: Option<String>,
    /// A named scripted scene instead of random ones.
    #[arg(long, value_enum)]
    scene: Option<SceneArg>,
    /// With --scene: only every N-th video of each split plays it, the others are ordinary random scenes.
    #[arg(long)]
    scene_every: Option<usize>,
    /// Simulate depth-sensor noise, quantisation and missing values in the written depth.
    #[arg(long)]
    sensor_noise: bool,
    /// Destination folder (created).
    #[arg(long)]
    out: PathBuf,
}

#[derive(Subcommand)]
enum BenchCommand {
    /// The paper's Table 2 (RGB-D rows #4-#7: 3DSGG, PSG4DFormer/t, /d and
    /// the full model; then the same four on ground-truth tubes): trains
    /// each relation model on the train split and scores the test split.
    Table {
        /// Dataset with train, val and test splits.
        #[arg(long)]
        data: PathBuf,
        /// Stage-1 model (RGB-D) for rows #4, #5, #7.
        #[arg(long)]
        seg: PathBuf,
        /// Stage-1 model without depth (/d) for row #6 (without it, row #6 is left out).
        #[arg(long)]
        seg_no_depth: Option<PathBuf>,
        /// Relation config (as for `train rel --config`).
        #[arg(long)]
        config: Option<PathBuf>,
        #[arg(long)]
        epochs: Option<usize>,
        /// Only these rows, e.g. 6,6* (default: all).
        #[arg(long, value_delimiter = ',')]
        rows: Vec<String>,
        /// Output folder: one run per row, the stage-1 cache, table.md, table.json.
        #[arg(long)]
        out: PathBuf,
    },
}

#[derive(Subcommand)]
enum TrainCommand {
    /// Stage 1 (dual ResNet + SA-Gate + Mask2Former) on a dataset's train
    /// split, validated on its val split each epoch.
    Seg {
        /// Dataset (any layout) with train and val (or test) splits.
        #[arg(long)]
        data: PathBuf,
        /// Run folder: config.json, model.safetensors, optim.safetensors, state.json, metrics.jsonl.
        #[arg(long)]
        out: PathBuf,
        /// JSON with "model" (a SegConfig) and/or "train" (a TrainConfig); defaults to cpu_small().
        #[arg(long)]
        config: Option<PathBuf>,
        /// full (RGB-D) or no-depth (the /d variant).
        #[arg(long, value_enum, default_value = "full")]
        variant: VariantArg,
        /// Epochs (overrides the config).
        #[arg(long)]
        epochs: Option<usize>,
        /// Continue a killed run after its last finished epoch.
        #[arg(long)]
        resume: bool,
        /// Stop after this many epochs in this invocation (continue later with --resume).
        #[arg(long)]
        stop_after: Option<usize>,
        /// Torchvision ResNet weights (.safetensors or .pth) for both branches (needs "width": 1.0).
        #[arg(long)]
        pretrained: Option<PathBuf>,
        #[command(flatten)]
        data_opts: datasets::DataOpts,
    },
    /// Stage 2: the relation model on a stage-1 model's tubes (train split),
    /// validated by R@K on the val split each epoch. The run folder is a
    /// complete model for `psg4d infer` (the stage-1 model is copied into seg/).
    Rel(rel::RelArgs),
    /// Both stages in one go: stage 1 into OUT/seg, then the relation model into OUT.
    Pipeline {
        #[arg(long)]
        data: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Stage-1 config (as for `train seg --config`).
        #[arg(long)]
        seg_config: Option<PathBuf>,
        /// Relation config (as for `train rel --config`).
        #[arg(long)]
        rel_config: Option<PathBuf>,
        /// Stage 1: full (RGB-D) or no-depth (/d).
        #[arg(long, value_enum, default_value = "full")]
        seg_variant: VariantArg,
        /// Stage 2: full, no-temporal (/t) or sgg3d.
        #[arg(long, value_enum, default_value = "full")]
        variant: rel::RelVariantArg,
        /// Continue killed runs.
        #[arg(long)]
        resume: bool,
        #[command(flatten)]
        data_opts: datasets::DataOpts,
    },
}

#[derive(Clone, Copy, PartialEq, ValueEnum)]
enum VariantArg {
    Full,
    NoDepth,
}

#[derive(clap::Args)]
struct AgentArgs {
    /// A scene-graph .json file, or a native video folder holding scene_graph.json.
    #[arg(long)]
    graph: PathBuf,
    /// Window length, e.g. 30s.
    #[arg(long, default_value = "30s")]
    window: String,
    /// Frames per second of the graph (default: the graph's own fps).
    #[arg(long)]
    fps: Option<f64>,
    /// Model name sent to the LLM server.
    #[arg(long, default_value = "default")]
    model: String,
    #[command(flatten)]
    opts: AgentOpts,
}

/// What the robot bridge needs besides the scene graph.
#[derive(clap::Args, Clone)]
struct AgentOpts {
    /// Who chooses: the offline rule planner, or an LLM (falls back to the rules).
    #[arg(long, value_enum, default_value = "rules")]
    planner: PlannerArg,
    /// Base URL of an OpenAI-compatible server, e.g. http://127.0.0.1:8080/v1 (default: $PSG4D_LLM_URL).
    #[arg(long)]
    llm_url: Option<String>,
    /// Environment variable holding the API key.
    #[arg(long, default_value = "PSG4D_LLM_KEY")]
    api_key_env: String,
    /// Per-request timeout, seconds.
    #[arg(long, default_value_t = 30.0)]
    timeout: f64,
    /// Retries on 429, 5xx and timeouts.
    #[arg(long, default_value_t = 2)]
    retries: u32,
    /// Sampling temperature.
    #[arg(long, default_value_t = 0.2)]
    temperature: f64,
    /// Longest reply, tokens.
    #[arg(long, default_value_t = 256)]
    max_tokens: u32,
    /// Messages of earlier windows kept in the conversation.
    #[arg(long, default_value_t = 6)]
    memory: usize,
    /// The opening prompt (default: the paper's).
    #[arg(long)]
    opening: Option<String>,
    /// Action list (default: the built-in config/actions.json).
    #[arg(long)]
    actions: Option<PathBuf>,
    /// Planner rules (default: the built-in config/planner.json).
    #[arg(long)]
    rules: Option<PathBuf>,
    /// Where actions go: `-` (stdout), a file (appended), or `unix:PATH` (a socket).
    #[arg(long, default_value = "-")]
    emit: String,
    /// JSONL transcript of every exchange with timings.
    #[arg(long)]
    transcript: Option<PathBuf>,
}

#[derive(Clone, Copy, PartialEq, ValueEnum)]
enum PlannerArg {
    Rules,
    Llm,
}

#[derive(Clone, Copy, ValueEnum)]
enum PresetArg {
    Hoi,
    Gta,
}

#[derive(Clone, Copy, ValueEnum)]
enum OutLayoutArg {
    Native,
    Gta,
    Hoi,
}

#[derive(Clone, Copy, ValueEnum)]
enum SceneArg {
    /// The paper's robot demo: a person drinks from a bottle, drops it and walks away (gta).
    DrinkDrop,
}

#[derive(Subcommand)]
enum EvalCommand {
    /// Combine partial results written with --shard into the final numbers.
    Merge {
        /// Partial result files (from `psg4d eval --shard i/n --partial FILE`).
        #[arg(required = true)]
        parts: Vec<PathBuf>,
        /// Also write the report as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

#[derive(clap::Args)]
struct EvalArgs {
    /// Ground truth: a dataset (any layout), a folder of scene-graph files, or one file.
    #[arg(long)]
    gt: Option<PathBuf>,
    /// Predictions: a folder of <video_id>.json or <video_id>/scene_graph.json, a .json or a .jsonl file.
    #[arg(long)]
    pred: Option<PathBuf>,
    /// Scoring rules.
    #[arg(long, value_enum, default_value = "psg4d")]
    protocol: ProtocolArg,
    /// K values, comma-separated [default: 20,50,100; 10,20,50 for vidvrd].
    #[arg(long, value_delimiter = ',')]
    k: Option<Vec<usize>>,
    /// Write the report as JSON (the documented shape, percentages unrounded).
    #[arg(long)]
    json: Option<PathBuf>,
    /// Evaluate only shard i of n (0-based; videos sorted by id, every n-th).
    #[arg(long)]
    shard: Option<String>,
    /// Where a shard writes its partial counts (required with --shard).
    #[arg(long)]
    partial: Option<PathBuf>,
    /// Read a ground-truth dataset leniently: skip and report missing frames, unknown predicates and spans past the end.
    #[arg(long)]
    lenient: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum ProtocolArg {
    /// The paper's: vIoU > 0.5 on both tubes, soft temporal recall (docs/formats.md 3.1).
    Psg4d,
    /// OpenPVSG's test script, reproduced exactly (docs/formats.md 3.2).
    Pvsg,
    /// The PSG4D repository's metric.py: span-restricted vIoU, greedy one-to-one, mAP (docs/formats.md 3.4).
    Vidvrd,
}

#[derive(Clone, Copy, ValueEnum)]
enum FromLayout {
    /// PSG4D-GTA (sailvos3d.json + SAIL-VOS 3D frames).
    Gta,
    /// PSG4D-HOI (psg4d_hoi.json + HOI4D frames).
    Hoi,
}

fn main() -> ExitCode {
    // Output cut short (`psg4d info … | head`) ends the program quietly, as
    // Unix tools do, instead of a panic on a broken pipe.
    // SAFETY: restoring the default disposition of SIGPIPE before any
    // thread starts has no other effect.
    #[cfg(unix)]
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("PSG4D_LOG")
                .unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Info { path } => info(&path),
        Command::Validate { path, lenient } => validate_cmd(&path, lenient),
        Command::Convert {
            from,
            src,
            out,
            data,
        } => convert(from, &src, &out, &data),
        Command::ExampleData {
            layout,
            out,
            official,
        } => example_data(layout, &out, official),
        Command::Doctor { path } => doctor(&path),
        Command::Prepare {
            what: PrepareCommand::Hoi { path, dry_run },
        } => prepare_hoi(&path, dry_run),
        Command::Simulate(args) => simulate(args),
        Command::Agent(args) => agent(args),
        Command::Viz {
            video,
            id,
            graph,
            rows,
            every,
            out,
            rerun,
        } => viz_cmd(
            &video,
            id.as_deref(),
            graph.as_deref(),
            rows,
            every,
            out.as_deref(),
            rerun.as_deref(),
        ),
        Command::Demo { out, model } => demo(&out, model.as_deref()),
        Command::Train {
            what:
                TrainCommand::Seg {
                    data,
                    out,
                    config,
                    variant,
                    epochs,
                    resume,
                    stop_after,
                    pretrained,
                    data_opts,
                },
        } => train_seg(
            &data,
            &out,
            config.as_deref(),
            variant,
            epochs,
            resume,
            stop_after,
            pretrained.as_deref(),
            &data_opts,
        ),
        Command::Segment {
            model,
            video,
            id,
            out,
        } => segment(&model, &video, id.as_deref(), &out),
        Command::Infer {
            model,
            video,
            id,
            out,
            rerun,
        } => rel::infer(&model, &video, id.as_deref(), &out, rerun.as_deref()),
        Command::Train {
            what: TrainCommand::Rel(a),
        } => rel::train_rel(&a),
        Command::Run(a) => live::run(a),
        Command::Bench {
            what:
                BenchCommand::Table {
                    data,
                    seg,
                    seg_no_depth,
                    config,
                    epochs,
                    rows,
                    out,
                },
        } => rel::bench_table(
            &data,
            &seg,
            seg_no_depth.as_deref(),
            config.as_deref(),
            epochs,
            &rows,
            &out,
        ),
        Command::Train {
            what:
                TrainCommand::Pipeline {
                    data,
                    out,
                    seg_config,
                    rel_config,
                    seg_variant,
                    variant,
                    resume,
                    data_opts,
                },
        } => {
            let seg = out.join("seg");
            train_seg(
                &data,
                &seg,
                seg_config.as_deref(),
                seg_variant,
                None,
                resume,
                None,
                None,
                &data_opts,
            )
            .and_then(|_| {
                rel::train_rel(&rel::RelArgs {
                    seg,
                    data,
                    out,
                    config: rel_config,
                    variant,
                    tubes: rel::TubesArg::Predicted,
                    cache: None,
                    association: None,
                    epochs: None,
                    resume,
                    stop_after: None,
                    data_opts,
                })
            })
        }
        Command::Points {
            dataset,
            video,
            frames,
            max_depth,
            voxel,
            world,
            out,
        } => points(
            &dataset,
            &video,
            frames.as_deref(),
            max_depth,
            voxel,
            world,
            &out,
        ),
        Command::Eval {
            merge: Some(EvalCommand::Merge { parts, json }),
            ..
        } => eval_merge(&parts, json.as_deref()),
        Command::Eval { merge: None, args } => eval(args),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn is_graph_file(path: &Path) -> bool {
    path.is_file() && path.extension().is_some_and(|e| e == "json")
}

fn info(path: &Path) -> Result<ExitCode> {
    if is_graph_file(path) {
        let bytes = psg4d_core::io::read_limited(path, psg4d_core::io::max_json_bytes())
            .with_context(|| format!("{}", path.display()))?;
        let g = parse_scene_graph(&bytes, path)?;
        let mut stats = Stats::default();
        stats.add(&g);
        println!(
            "scene graph {} (video {}, {}, {} fps)",
            path.display(),
            g.video_id,
            match g.modality {
                psg4d_core::Modality::Rgbd => "rgbd",
                psg4d_core::Modality::Points => "points",
            },
            g.fps.map_or("?".to_string(), |f| f.to_string())
        );
        print!("{}", stats.report(&g.vocabulary));
        return Ok(ExitCode::SUCCESS);
    }
    if path.join("config.json").is_file() && path.join("model.safetensors").is_file() {
        return model_info(path);
    }
    let ds = open_dataset(path, None)?;
    let stats = dataset_stats(ds.as_ref())?;
    println!("dataset {} ({} layout)", path.display(), ds.layout());
    let splits: Vec<String> = ds
        .splits()
        .iter()
        .map(|(k, v)| format!("{k} {}", v.len()))
        .collect();
    if !splits.is_empty() {
        println!("splits: {}", splits.join(", "));
    }
    let v = ds.vocabulary();
    println!(
        "vocabulary: {} thing, {} stuff, {} predicates",
        v.thing().len(),
        v.stuff().len(),
        v.predicates().len()
    );
    print!("{}", stats.report(v));
    print_notes(&ds.notes());
    Ok(ExitCode::SUCCESS)
}

/// `psg4d info MODEL_DIR`: what the folder holds, then its model card.
fn model_info(dir: &Path) -> Result<ExitCode> {
    let cp = dir.join("config.json");
    let cfg: serde_json::Value = serde_json::from_slice(
        &psg4d_core::io::read_limited(&cp, psg4d_core::io::max_json_bytes())
            .with_context(|| format!("{}", cp.display()))?,
    )
    .with_context(|| format!("{}", cp.display()))?;
    let weights = |d: &Path| {
        psg4d_model::train::check_safetensors(&d.join("model.safetensors"))
            .map_err(anyhow::Error::msg)
    };
    let epochs = |d: &Path| {
        std::fs::read_to_string(d.join("metrics.jsonl"))
            .map(|t| t.lines().count())
            .unwrap_or(0)
    };
    let describe = |d: &Path, what: &str| -> Result<()> {
        let w = weights(d)?;
        println!(
            "{what} {}: {} tensors, {} parameters, {} epochs in metrics.jsonl",
            d.display(),
            w.tensors,
            w.values,
            epochs(d)
        );
        Ok(())
    };
    match cfg["format"].as_str() {
        Some("psg4d-rel-run") => {
            describe(dir, "relation model")?;
            if dir.join("seg/config.json").is_file() {
                describe(&dir.join("seg"), "stage-1 model")?;
            }
        }
        Some("psg4d-seg-run") => describe(dir, "stage-1 model")?,
        other => bail!(
            "{}: format: expected \"psg4d-seg-run\" or \"psg4d-rel-run\", found {other:?}",
            cp.display()
        ),
    }
    let card = dir.join("README.md");
    match std::fs::read_to_string(&card) {
        Ok(text) => print!("\n{text}"),
        Err(_) => println!("no model card ({} is missing)", card.display()),
    }
    Ok(ExitCode::SUCCESS)
}

fn print_notes(notes: &[String]) {
    for n in notes {
        println!("note: {n}");
    }
}

struct Bar(ProgressBar);

/// A line above a progress bar, also when the bar is hidden (no terminal,
/// e.g. a log file), where indicatif's own `println` prints nothing.
fn say(bar: &ProgressBar, line: String) {
    bar.suspend(|| println!("{line}"));
}

impl Bar {
    fn new(total: u64, what: &str) -> Self {
        let bar = ProgressBar::new(total);
        bar.set_style(
            ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} frames {msg} ({eta})")
                .expect("valid template")
                .progress_chars("=> "),
        );
        bar.set_prefix(what.to_string());
        Bar(bar)
    }
}

impl Progress for Bar {
    fn start_video(&self, id: &str, _frames: u32) {
        self.0.set_message(id.to_string());
    }
    fn frame(&self) {
        self.0.inc(1);
    }
}

fn parse_size(s: &str) -> Result<(u32, u32)> {
    let bad = || anyhow::anyhow!("--size: expected WIDTHxHEIGHT such as 320x240, got {s:?}");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    Ok((
        w.trim().parse().map_err(|_| bad())?,
        h.trim().parse().map_err(|_| bad())?,
    ))
}

fn simulate(a: SimArgs) -> Result<ExitCode> {
    use psg4d_sim::{self as sim, write::OutLayout, Preset, Scene, SimConfig};
    let (width, height) = parse_size(&a.size)?;
    let preset = match a.preset {
        PresetArg::Hoi => Preset::Hoi,
        PresetArg::Gta => Preset::Gta,
    };
    let layout = match a.layout {
        OutLayoutArg::Native => OutLayout::Native,
        OutLayoutArg::Gta => OutLayout::Gta,
        OutLayoutArg::Hoi => OutLayout::Hoi,
    };
    let splits = sim::split_fractions(a.split);
    let cfg = SimConfig {
        preset,
        videos: a.videos,
        frames: a.frames,
        width,
        height,
        fps: a.fps,
        seed: a.seed,
        splits,
        scene: a.scene.map(|SceneArg::DrinkDrop| Scene::DrinkDrop),
        scene_every: a.scene_every,
        sensor: a.sensor_noise.then(|| sim::sensor::default_model(preset)),
    };
    if let Err(e) = cfg.check() {
        bail!("{e}");
    }
    let bar = Bar::new(a.videos as u64 * a.frames as u64, "simulate");
    let report = sim::simulate(&cfg, layout, &a.out, &bar)?;
    bar.0.finish_and_clear();
    println!(
        "simulated {} videos ({} already finished) into {}; options and counts in {}",
        report.generated,
        report.skipped,
        a.out.display(),
        a.out.join(sim::write::RUN_FILE).display()
    );
    Ok(ExitCode::SUCCESS)
}

fn parse_frames(s: &str, n: u32) -> Result<std::ops::Range<u32>> {
    let bad = || anyhow::anyhow!("--frames: expected a..b, a..=b or a frame index, got {s:?}");
    let num = |x: &str| x.trim().parse::<u32>().map_err(|_| bad());
    let r = if let Some((a, b)) = s.split_once("..=") {
        num(a)?..num(b)?.checked_add(1).ok_or_else(bad)?
    } else if let Some((a, b)) = s.split_once("..") {
        num(a)?..num(b)?
    } else {
        let a = num(s)?;
        a..a + 1
    };
    if r.start >= r.end || r.end > n {
        bail!("--frames: {s} is not a non-empty range within the video's {n} frames (0..{n})");
    }
    Ok(r)
}

#[allow(clippy::too_many_arguments)]
fn points(
    dataset: &Path,
    video: &str,
    frames: Option<&str>,
    max_depth: f64,
    voxel: Option<f64>,
    world: bool,
    out: &Path,
) -> Result<ExitCode> {
    if !(max_depth.is_finite() && max_depth > 0.0) {
        bail!("--max-depth: expected a positive depth in metres, got {max_depth}");
    }
    if let Some(v) = voxel {
        if !(v.is_finite() && v > 0.0) {
            bail!("--voxel: expected a positive voxel size in metres, got {v}");
        }
    }
    let ds = open_dataset(dataset, None)?;
    if !ds.video_ids().iter().any(|v| v == video) {
        bail!(
            "{}: no video {video:?} (has {} videos, e.g. {:?})",
            dataset.display(),
            ds.video_ids().len(),
            ds.video_ids().first()
        );
    }
    let n = ds.video(video)?.num_frames();
    let range = match frames {
        Some(f) => parse_frames(f, n)?,
        None => 0..n,
    };
    let opts = psg4d_data::points::PointsOptions {
        frames: range.clone(),
        max_depth,
        voxel,
        world,
    };
    let _claim = psg4d_core::io::claim_output(out)?;
    let bar = Bar::new(range.len() as u64, "points");
    let mut total = 0usize;
    let graph = psg4d_data::points::point_video(ds.as_ref(), video, &opts, &mut |t, cloud| {
        let path = out.join(format!("{t:06}.ply"));
        psg4d_core::io::write_atomic(&path, &psg4d_geometry::ply_bytes(cloud))
            .map_err(|e| psg4d_data::DataError::io(&path, e))?;
        total += cloud.len();
        bar.frame();
        Ok(())
    })?;
    bar.0.finish_and_clear();
    psg4d_core::write_scene_graph(&out.join("scene_graph.json"), &graph)?;
    println!(
        "wrote {} point clouds ({} points, {:.0} per frame) and a points-modality scene graph ({} entities, {} relations) to {}",
        range.len(),
        total,
        total as f64 / range.len() as f64,
        graph.entities.len(),
        graph.relations.len(),
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn parse_seconds(s: &str, what: &str) -> Result<f64> {
    let t = s.trim();
    let (num, mul) = if let Some(m) = t.strip_suffix("min") {
        (m, 60.0)
    } else if let Some(x) = t.strip_suffix('s') {
        (x, 1.0)
    } else {
        (t, 1.0)
    };
    match num.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v * mul),
        _ => bail!("{what}: expected a positive duration such as 30s, got {s:?}"),
    }
}

impl AgentOpts {
    /// The bridge's options for LLM model `llm_model` and windows of
    /// `window` seconds.
    fn bridge(&self, llm_model: &str, window: f64) -> psg4d_agent::BridgeOptions {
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
    let mut bridge = psg4d_agent::Bridge::new(&a.opts.bridge(&a.model, window))?;
    let mut session = psg4d_agent::Session::new();
    for w in psg4d_agent::windows(g.num_frames, fps, window) {
        bridge.window(&mut session, &g, fps, &w, &mut |t| eprintln!("{t}"))?;
    }
    eprintln!("{}", bridge.finish()?);
    Ok(ExitCode::SUCCESS)
}

/// Reads a video's ground-truth scene graph (with or without tubes).
type GroundTruth = Box<dyn Fn(bool) -> Result<psg4d_core::SceneGraph4D>>;

/// A video given as a native video folder, or as a dataset folder and
/// `--id`, with a reader for its ground truth.
fn open_video(video: &Path, id: Option<&str>) -> Result<(Box<dyn psg4d_data::Video>, GroundTruth)> {
    match id {
        Some(id) => {
            let ds = open_dataset(video, None)?;
            let vid = ds.video(id)?;
            let id = id.to_string();
            Ok((vid, Box::new(move |tubes| Ok(ds.scene_graph(&id, tubes)?))))
        }
        None => {
            if !video.join("camera.json").is_file() {
                bail!(
                    "{}: not a native video folder (no camera.json); give a dataset with --id ID",
                    video.display()
                );
            }
            let name = video
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            let vid = psg4d_data::native::NativeVideo::open(video, &name)?;
            let path = video.join("scene_graph.json");
            Ok((
                Box::new(vid),
                Box::new(move |_| Ok(psg4d_core::read_scene_graph(&path)?)),
            ))
        }
    }
}

/// `psg4d viz`: PNG frames and a GIF into `out`, and/or a Rerun recording.
fn viz_cmd(
    video: &Path,
    id: Option<&str>,
    graph: Option<&Path>,
    rows: usize,
    every: u32,
    out: Option<&Path>,
    rerun: Option<&Path>,
) -> Result<ExitCode> {
    rrd::check(rerun)?;
    if every == 0 {
        bail!("--every: expected at least 1");
    }
    if let Some(out) = out {
        viz(video, id, graph, rows, every, out)?;
    }
    if let Some(path) = rerun {
        let (vid, ground_truth) = open_video(video, id)?;
        let g = match graph {
            Some(p) => psg4d_core::read_scene_graph(p)?,
            None => ground_truth(true)?,
        };
        rrd::write(path, vid.as_ref(), &g, every)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Draws a video and its graph into `out`; returns the GIF's path.
fn viz(
    video: &Path,
    id: Option<&str>,
    graph: Option<&Path>,
    rows: usize,
    every: u32,
    out: &Path,
) -> Result<PathBuf> {
    if every == 0 {
        bail!("--every: expected at least 1");
    }
    let (vid, ground_truth) = open_video(video, id)?;
    let g = match graph {
        Some(p) => psg4d_core::read_scene_graph(p)?,
        None => ground_truth(true)?,
    };
    let opts = psg4d_viz::VizOptions {
        rows,
        ..Default::default()
    };
    let frames_dir = out.join("frames");
    std::fs::create_dir_all(&frames_dir).with_context(|| format!("{}", frames_dir.display()))?;
    let n = vid.num_frames().min(g.num_frames);
    let bar = Bar::new(n.div_ceil(every) as u64, "viz");
    let mut shown = Vec::new();
    for t in (0..n).step_by(every as usize) {
        let rgb = vid.rgb(t)?;
        let img = psg4d_viz::render_frame(&rgb, &g, t, &opts)?;
        let p = frames_dir.join(format!("{t:06}.png"));
        psg4d_data::frame::write_rgb(&p, &img)?;
        shown.push(img);
        bar.frame();
    }
    bar.0.finish_and_clear();
    let gif = out.join("preview.gif");
    psg4d_viz::write_gif(&gif, &shown, vid.fps().unwrap_or(10.0) / every as f64)?;
    println!(
        "wrote {} frames to {} and {}",
        shown.len(),
        frames_dir.display(),
        gif.display()
    );
    Ok(gif)
}

/// The shipped demo model: `models/demo` under the working directory, else
/// the one in the source tree this binary was built from.
fn default_demo_model() -> PathBuf {
    let here = PathBuf::from("models/demo");
    if here.join("config.json").is_file() {
        return here;
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/demo")
}

fn demo(out: &Path, model: Option<&Path>) -> Result<ExitCode> {
    use psg4d_data::Video;
    use psg4d_sim::{self as sim, write::OutLayout, Preset, Scene, SimConfig};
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
    };
    println!("1. simulating the robot-demo scene (a person drinks from a bottle, drops it, walks away): 150 frames of 320x240 RGB-D");
    sim::simulate(&cfg, OutLayout::Native, &data, &psg4d_data::Silent)?;
    let video = data.join("gta_demo_0000");
    let gt = psg4d_core::read_scene_graph(&video.join("scene_graph.json"))?;
    let model_dir = model
        .map(Path::to_path_buf)
        .unwrap_or_else(default_demo_model);
    println!(
        "2. running the shipped PSG4DFormer ({}) on the RGB-D frames: stage 1 (dual ResNet + SA-Gate + Mask2Former), tracking, relation model",
        model_dir.display()
    );
    let p = psg4d_model::pipeline::Pipeline::load(&model_dir).map_err(anyhow::Error::msg)?;
    let vid = psg4d_data::native::NativeVideo::open(&video, "gta_demo_0000")?;
    let bar = Bar::new(vid.num_frames() as u64, "infer");
    let t1 = std::time::Instant::now();
    let pred = p
        .infer(&vid, &mut |_| bar.0.inc(1))
        .map_err(anyhow::Error::msg)?;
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
    println!("   its top relations (✓: matches the simulator's ground truth by the paper's rule):");
    for i in top {
        let r = &pred.relations[i];
        let spans: Vec<String> = r
            .spans
            .iter()
            .map(|s| format!("{}–{}", s.start, s.end))
            .collect();
        println!(
            "   {} frames {}: {} {} {}  (score {:.2}){}",
            if matches[i].is_some() { "✓" } else { " " },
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
    println!(
        "   {right} of the top {} relations match one of the {} ground-truth relations",
        pred.relations.len().min(20),
        gt.relations.len()
    );
    println!(
        "3. the service robot, one update per 5 s window, offline planner{}:",
        if std::env::var("PSG4D_LLM_URL").is_ok() {
            " and the LLM at $PSG4D_LLM_URL"
        } else {
            ""
        }
    );
    let actions = psg4d_agent::ActionList::default_list();
    let planner = psg4d_agent::Planner::default_rules(&actions).map_err(anyhow::Error::msg)?;
    let client = std::env::var("PSG4D_LLM_URL").ok().map(|u| {
        psg4d_agent::LlmClient::new(psg4d_agent::LlmConfig::new(
            &u,
            &std::env::var("PSG4D_LLM_MODEL").unwrap_or_else(|_| "default".into()),
        ))
    });
    let acfg = psg4d_agent::AgentConfig {
        window: 5.0,
        ..Default::default()
    };
    let mut said = Vec::new();
    let outs = psg4d_agent::run(
        &pred,
        cfg.fps,
        &acfg,
        &actions,
        &planner,
        client.as_ref(),
        &mut |_| Ok(()),
        &mut |_| {},
        &mut |t| said.push(t.to_string()),
    )?;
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
    }
    // The same robot on the simulator's ground truth: what a perfect stage 1 would give it.
    let perfect = psg4d_agent::run(
        &gt,
        cfg.fps,
        &acfg,
        &actions,
        &planner,
        None,
        &mut |_| Ok(()),
        &mut |_| {},
        &mut |_| {},
    )?;
    let choices: Vec<String> = perfect
        .iter()
        .map(|o| {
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
        })
        .collect();
    println!(
        "   on the simulator's ground-truth graph instead (a perfect stage 1) the offline planner chooses: {}",
        choices.join(", ")
    );
    println!("4. drawing the predicted masks, labels and relation timeline:");
    let gif = viz(&video, None, Some(&pred_path), 8, 2, &out.join("viz"))?;
    println!(
        "done in {:.1} s: open {} (frames in {})",
        t0.elapsed().as_secs_f64(),
        gif.display(),
        out.join("viz/frames").display()
    );
    Ok(ExitCode::SUCCESS)
}

#[allow(clippy::too_many_arguments)]
fn train_seg(
    data: &Path,
    out: &Path,
    config: Option<&Path>,
    variant: VariantArg,
    epochs: Option<usize>,
    resume: bool,
    stop_after: Option<usize>,
    pretrained: Option<&Path>,
    data_opts: &datasets::DataOpts,
) -> Result<ExitCode> {
    use psg4d_model::config::SegConfig;
    use psg4d_model::train::{Event, TrainConfig};
    let ds = datasets::open_data(data, None, data_opts)?;
    let splits = ds.splits();
    let train_ids = splits.get("train").cloned().unwrap_or_default();
    let val_ids = splits
        .get("val")
        .or_else(|| splits.get("test"))
        .cloned()
        .unwrap_or_default();
    if train_ids.is_empty() {
        bail!(
            "{}: splits: expected a non-empty \"train\" split",
            data.display()
        );
    }
    let classes = ds.vocabulary().num_categories();
    let (mut mcfg, mut tcfg) = (SegConfig::cpu_small(classes), TrainConfig::default());
    if let Some(p) = config {
        let v: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(p).with_context(|| format!("{}", p.display()))?,
        )
        .with_context(|| format!("{}", p.display()))?;
        if let Some(m) = v.get("model") {
            mcfg = serde_json::from_value(m.clone())
                .with_context(|| format!("{}: model", p.display()))?;
        }
        if let Some(t) = v.get("train") {
            tcfg = serde_json::from_value(t.clone())
                .with_context(|| format!("{}: train", p.display()))?;
        }
    }
    if mcfg.num_classes != classes {
        bail!(
            "model.num_classes is {} but the dataset's vocabulary has {classes} categories",
            mcfg.num_classes
        );
    }
    if variant == VariantArg::NoDepth {
        mcfg = mcfg.without_depth();
    }
    if let Some(e) = epochs {
        tcfg.epochs = e;
    }
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("train [{bar:30}] {pos}/{len} steps loss {msg} ({eta})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let last = psg4d_model::train::train_seg(ds.as_ref(), &train_ids, &val_ids, &mcfg, &tcfg, out, resume, stop_after, pretrained, &mut |ev| match ev {
        Event::Loaded { train, val, steps } => {
            bar.set_length(steps);
            say(&bar, format!("{train} training frames, {val} validation videos, {steps} steps"));
        }
        Event::Step { step, loss } => {
            bar.set_position(step);
            bar.set_message(format!("{loss:.3}"));
        }
        Event::Epoch(m) => say(&bar, format!(
            "epoch {}: loss {:.3}, val PQ {:.1} (things {:.1}, stuff {:.1}), IDF1 {:.1}, {:.0} s",
            m["epoch"], m["loss"].as_f64().unwrap_or(0.0), m["val_pq"].as_f64().unwrap_or(0.0), m["val_pq_things"].as_f64().unwrap_or(0.0),
            m["val_pq_stuff"].as_f64().unwrap_or(0.0), m["val_idf1"].as_f64().unwrap_or(0.0), m["seconds"].as_f64().unwrap_or(0.0)
        )),
    })
    .map_err(anyhow::Error::msg)?;
    bar.finish_and_clear();
    println!("trained into {}: {}", out.display(), last);
    Ok(ExitCode::SUCCESS)
}

fn segment(model: &Path, video: &Path, id: Option<&str>, out: &Path) -> Result<ExitCode> {
    let (m, _cfg) = psg4d_model::train::load_model(model).map_err(anyhow::Error::msg)?;
    let (vid, ground_truth) = open_video(video, id)?;
    let vocab = ground_truth(false)
        .with_context(|| {
            format!(
                "{}: no ground truth to take the vocabulary from",
                video.display()
            )
        })?
        .vocabulary;
    if vocab.num_categories() != m.cfg.num_classes {
        bail!(
            "the model predicts {} categories but the video's vocabulary has {}",
            m.cfg.num_classes,
            vocab.num_categories()
        );
    }
    let cfg_v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model.join("config.json"))?)?;
    let tcfg: psg4d_model::train::TrainConfig = cfg_v
        .get("train")
        .cloned()
        .map(serde_json::from_value)
        .transpose()?
        .unwrap_or_default();
    std::fs::create_dir_all(out).with_context(|| format!("{}", out.display()))?;
    let bar = Bar::new(vid.num_frames() as u64, "segment");
    let t0 = std::time::Instant::now();
    let (g, tracks) = psg4d_model::train::segment_video(
        &m,
        vid.as_ref(),
        &vocab,
        &tcfg.panoptic,
        &tcfg.tracker,
        &mut |_| bar.frame(),
    )
    .map_err(anyhow::Error::msg)?;
    bar.0.finish_and_clear();
    psg4d_core::write_scene_graph(&out.join("scene_graph.json"), &g)?;
    psg4d_model::train::save_features(&out.join("features.safetensors"), &tracks)
        .map_err(anyhow::Error::msg)?;
    println!(
        "{} frames in {:.1} s: {} tracks; scene graph and feature tubes in {}",
        vid.num_frames(),
        t0.elapsed().as_secs_f64(),
        tracks.len(),
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn validate_cmd(path: &Path, lenient: bool) -> Result<ExitCode> {
    let problems: Vec<String> = if is_graph_file(path) {
        let bytes = psg4d_core::io::read_limited(path, psg4d_core::io::max_json_bytes())
            .with_context(|| format!("{}", path.display()))?;
        match parse_scene_graph(&bytes, path) {
            Ok(g) => validate(&g)
                .iter()
                .map(|p| format!("{}: {p}", path.display()))
                .collect(),
            Err(e) => vec![e.to_string()],
        }
    } else {
        match psg4d_data::open_dataset_with(path, None, psg4d_data::ReadOptions { lenient }) {
            Err(e) => vec![e.to_string()],
            Ok(ds) => {
                let total =
                    psg4d_data::convert::total_frames(ds.as_ref(), &ds.video_ids()).unwrap_or(0);
                let bar = Bar::new(total, "validate");
                let p = validate_dataset(ds.as_ref(), &bar);
                bar.0.finish_and_clear();
                print_notes(&ds.notes());
                datasets::print_skipped(ds.as_ref());
                p
            }
        }
    };
    if problems.is_empty() {
        println!("{}: valid", path.display());
        Ok(ExitCode::SUCCESS)
    } else {
        println!("{}: {} problem(s)", path.display(), problems.len());
        for p in &problems {
            println!("- {p}");
        }
        Ok(ExitCode::from(1))
    }
}

fn convert(
    from: FromLayout,
    src: &Path,
    out: &Path,
    opts: &datasets::DataOpts,
) -> Result<ExitCode> {
    let layout = match from {
        FromLayout::Gta => Layout::Gta,
        FromLayout::Hoi => Layout::Hoi,
    };
    if let Some(found) = psg4d_data::detect_layout(src) {
        if found != layout {
            bail!(
                "{}: --from says {layout} but the folder holds a {found} dataset",
                src.display()
            );
        }
    }
    let ds = datasets::open_data(src, Some(layout), opts)?;
    let total = psg4d_data::convert::total_frames(ds.as_ref(), &ds.video_ids())?;
    let bar = Bar::new(total, "convert");
    let report = convert_to_native(ds.as_ref(), out, &bar)?;
    bar.0.finish_and_clear();
    println!(
        "converted {} video(s), skipped {} already finished, into {}",
        report.converted.len(),
        report.skipped.len(),
        out.display()
    );
    if report.depth_out_of_range > 0 {
        println!(
            "note: {} depth pixels beyond 65.535 m written as missing (16-bit millimetres)",
            report.depth_out_of_range
        );
    }
    print_notes(&report.notes);
    datasets::print_skipped(ds.as_ref());
    Ok(ExitCode::SUCCESS)
}

fn example_data(layout: FromLayout, out: &Path, official: bool) -> Result<ExitCode> {
    match (layout, official) {
        (FromLayout::Gta, false) => psg4d_data::fixtures::write_gta(out)?,
        (FromLayout::Gta, true) => bail!("--official: only PSG4D-HOI has two trees"),
        (FromLayout::Hoi, false) => psg4d_data::fixtures::write_hoi(out)?,
        (FromLayout::Hoi, true) => psg4d_data::fixtures::write_hoi_official(out)?,
    }
    println!("wrote an example dataset to {}", out.display());
    Ok(ExitCode::SUCCESS)
}

fn doctor(path: &Path) -> Result<ExitCode> {
    if !path.is_dir() {
        bail!("{}: not a folder", path.display());
    }
    let d = psg4d_data::doctor::diagnose(path);
    println!("psg4d doctor: {}", path.display());
    for line in d.lines() {
        println!("{line}");
    }
    Ok(if d.missing() == 0 && !d.checks.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// `program` on the PATH, if there.
fn on_path(program: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join(program))
        .find(|p| p.is_file())
}

fn prepare_hoi(root: &Path, dry_run: bool) -> Result<ExitCode> {
    use psg4d_data::doctor::{hoi_decodes, shell_line};
    let (steps, lacking) = hoi_decodes(root)?;
    for l in &lacking {
        println!("warning: {l}");
    }
    if steps.is_empty() {
        println!("nothing to decode: every annotated video has its frames or nothing to decode them from");
        return Ok(if lacking.is_empty() {
            ExitCode::SUCCESS
        } else {
            ExitCode::from(1)
        });
    }
    let ffmpeg = on_path("ffmpeg");
    let Some(ffmpeg) = ffmpeg.filter(|_| !dry_run) else {
        if !dry_run {
            println!(
                "ffmpeg is not on the PATH; run these {} command(s):",
                steps.len()
            );
        }
        for s in &steps {
            println!(
                "mkdir -p {} && {}",
                s.dir.display(),
                shell_line("ffmpeg", &s.args)
            );
        }
        return Ok(ExitCode::from(1));
    };
    let bar = Bar::new(steps.len() as u64, "decode");
    for s in &steps {
        std::fs::create_dir_all(&s.dir).with_context(|| format!("{}", s.dir.display()))?;
        let out = std::process::Command::new(&ffmpeg)
            .args(["-loglevel", "error", "-y"])
            .args(&s.args)
            .output()
            .with_context(|| format!("running {}", ffmpeg.display()))?;
        if !out.status.success() {
            bail!(
                "{}: ffmpeg failed ({}): {}",
                s.video.display(),
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            );
        }
        let frames = psg4d_data::doctor::count_frames(&s.dir, &["jpg", "png"]);
        if frames == 0 {
            bail!(
                "{}: ffmpeg wrote no frames into {}",
                s.video.display(),
                s.dir.display()
            );
        }
        say(
            &bar.0,
            format!(
                "decoded {} into {} frames in {}",
                s.video.display(),
                frames,
                s.dir.display()
            ),
        );
        bar.0.inc(1);
    }
    bar.0.finish_and_clear();
    println!(
        "decoded {} video(s); check with psg4d doctor {}",
        steps.len(),
        root.display()
    );
    Ok(if lacking.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

fn parse_shard(s: &str) -> Result<(usize, usize)> {
    let (i, n) = s
        .split_once('/')
        .with_context(|| format!("--shard {s:?}: expected i/n, e.g. 0/4"))?;
    let (i, n): (usize, usize) = (
        i.parse()
            .with_context(|| format!("--shard {s:?}: i is not a number"))?,
        n.parse()
            .with_context(|| format!("--shard {s:?}: n is not a number"))?,
    );
    if n == 0 || i >= n {
        bail!("--shard {s:?}: expected 0 <= i < n");
    }
    Ok((i, n))
}

fn finish_report(report: &psg4d_eval::Report, json: Option<&Path>) -> Result<ExitCode> {
    print!("{}", report.table());
    if let Some(path) = json {
        let mut bytes = serde_json::to_vec_pretty(&report.to_json())?;
        bytes.push(b'\n');
        psg4d_core::io::write_atomic(path, &bytes)
            .with_context(|| format!("{}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// A dataset or folder of scene graphs, for the evaluation engine.
struct Store(psg4d_data::graphs::GraphSource);

impl psg4d_eval::GraphStore for Store {
    fn ids(&self) -> Vec<String> {
        self.0.ids()
    }
    fn contains(&self, id: &str) -> bool {
        self.0.contains(id)
    }
    fn load(&self, id: &str) -> std::result::Result<psg4d_core::SceneGraph4D, String> {
        self.0.load(id).map_err(|e| e.to_string())
    }
}

fn eval(args: EvalArgs) -> Result<ExitCode> {
    use psg4d_data::graphs::GraphSource;
    let (Some(gt_path), Some(pred_path)) = (args.gt.as_deref(), args.pred.as_deref()) else {
        bail!("eval needs --gt and --pred (or the merge subcommand)");
    };
    let protocol = match args.protocol {
        ProtocolArg::Psg4d => psg4d_eval::Protocol::Psg4d,
        ProtocolArg::Pvsg => psg4d_eval::Protocol::Pvsg,
        ProtocolArg::Vidvrd => psg4d_eval::Protocol::Vidvrd,
    };
    let shard = args.shard.as_deref().map(parse_shard).transpose()?;
    if shard.is_some() && args.partial.is_none() {
        bail!("--shard needs --partial FILE for the partial counts");
    }
    let gt = Store(GraphSource::open_with(
        gt_path,
        psg4d_data::ReadOptions {
            lenient: args.lenient,
        },
    )?);
    let pred = Store(GraphSource::open(pred_path)?);
    let n = psg4d_eval::shard_ids(&psg4d_eval::GraphStore::ids(&gt), shard).len();
    let bar = ProgressBar::new(n as u64);
    bar.set_style(
        ProgressStyle::with_template("eval [{bar:30}] {pos}/{len} videos ({eta})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let opts = psg4d_eval::RunOptions {
        protocol,
        k: args.k.clone().unwrap_or_else(|| protocol.default_k()),
        shard,
    };
    let mut partial = psg4d_eval::run(&gt, &pred, &opts, &|| bar.inc(1))?;
    bar.finish_and_clear();
    if let GraphSource::Dataset(d) = &gt.0 {
        datasets::print_skipped(d.as_ref());
    }
    partial
        .inputs
        .insert("ground_truth".into(), gt_path.display().to_string().into());
    partial
        .inputs
        .insert("predictions".into(), pred_path.display().to_string().into());
    if let (Some((i, n)), Some(path)) = (shard, args.partial.as_deref()) {
        let mut bytes = serde_json::to_vec(&partial)?;
        bytes.push(b'\n');
        psg4d_core::io::write_atomic(path, &bytes)
            .with_context(|| format!("{}", path.display()))?;
        println!(
            "shard {i}/{n}: {} videos, {} ground-truth relations; partial counts in {}",
            partial.videos.len(),
            partial.records.len(),
            path.display()
        );
        return Ok(ExitCode::SUCCESS);
    }
    finish_report(&partial.report(), args.json.as_deref())
}

fn eval_merge(parts: &[PathBuf], json: Option<&Path>) -> Result<ExitCode> {
    let mut list = Vec::new();
    for p in parts {
        let bytes = psg4d_core::io::read_limited(p, psg4d_core::io::max_json_bytes())
            .with_context(|| format!("{}", p.display()))?;
        let part: psg4d_eval::Partial = serde_json::from_slice(&bytes).with_context(|| {
            format!(
                "{}: not a partial result of psg4d eval --shard",
                p.display()
            )
        })?;
        if part.format != psg4d_eval::recall::PARTIAL_FORMAT {
            bail!(
                "{}: format: expected {:?}, found {:?}",
                p.display(),
                psg4d_eval::recall::PARTIAL_FORMAT,
                part.format
            );
        }
        list.push(part);
    }
    let merged = psg4d_eval::Partial::merge(list)?;
    finish_report(&merged.report(), json)
}
