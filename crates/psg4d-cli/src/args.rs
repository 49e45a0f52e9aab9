//! The command line: every subcommand's arguments, with the help text
//! `psg4d help` prints. Each command's code is in `cmd/`.

use crate::datasets::DataOpts;
use clap::{Parser, Subcommand, ValueEnum};
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "psg4d", version, about = "4D Panoptic Scene Graph generation: datasets, models, evaluation", long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
// Parsed once per run: the size of the largest subcommand's arguments
// does not matter.
#[allow(clippy::large_enum_variant)]
pub enum Command {
    /// Summarise a dataset (any layout) or a single scene-graph JSON file:
    /// videos, frames, resolution, entities per category, relations per
    /// predicate, relation length statistics. Reads annotations only.
    Info(InfoArgs),
    /// Check a dataset or a scene-graph file. Exits 0 and says so when
    /// valid; otherwise lists every problem (file, field, expected, found)
    /// and exits 1. For datasets every frame file is read.
    Validate(ValidateArgs),
    /// Convert a published layout into the native layout. Resumable: a
    /// rerun skips videos already finished; every file is written atomically.
    Convert(ConvertArgs),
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
    Points(PointsArgs),
    /// Replay a saved scene graph as the service robot would live: every
    /// window, the update text (stderr), advice from an LLM or the offline
    /// planner, and one validated action as a JSON line.
    Agent(AgentArgs),
    /// Draw a video with its scene graph: coloured masks with `category-id`
    /// labels and a relation timeline under each frame, as PNG frames and
    /// an animated GIF.
    Viz(VizArgs),
    /// The main job: simulate the paper's robot-demo scene, show its 4D
    /// scene graph as text and pictures, and let the robot choose an action.
    Demo(DemoArgs),
    /// The whole pipeline on a video: stage 1, tracking and the relation
    /// model; writes a native scene graph with entities (tubes, categories,
    /// scores, 3D centroids) and ranked relations.
    Infer(InferArgs),
    /// The service robot live: reads frames as a camera writes them into a
    /// folder, runs the whole pipeline frame by frame and the relation model
    /// over each window, and emits one validated action per window.
    Run(RunArgs),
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
    Segment(SegmentArgs),
    /// Choose stage 1's post-processing thresholds (class score, mask
    /// overlap) on validation videos: the network runs once per frame, then
    /// every pair of the grid is tracked and scored (PQ, VPQ, IDF1, thing
    /// recall). Prints the table with the model's current pair and the best
    /// by PQ marked; --write stores the best in the model folder.
    Calibrate(CalibrateArgs),
    /// Write a tiny example dataset (2 videos × 5 frames of 12×8, known
    /// masks and relations) in a published layout, to try the commands on.
    ExampleData(ExampleDataArgs),
    /// Look at a folder that should hold PSG4D-GTA or PSG4D-HOI: which
    /// layout it looks like, what is present, and for each missing piece
    /// the step that produces it. Exits 1 when a required piece is missing.
    Doctor(DoctorArgs),
    /// Make the frames a published layout needs from what its download ships.
    Prepare {
        #[command(subcommand)]
        what: PrepareCommand,
    },
}

#[derive(Subcommand)]
pub enum PrepareCommand {
    /// Decode HOI4D's image.mp4 and depth_video.avi into align_rgb/00000.jpg
    /// and align_depth/00000.png (ffmpeg, 15 fps, as the official steps do)
    /// for every annotated video that lacks frames. Without ffmpeg on the
    /// PATH, prints the commands instead (and exits 1).
    Hoi(PrepareHoiArgs),
}

#[derive(clap::Args)]
pub struct SimArgs {
    /// World to build: egocentric table-top (hoi) or third-person streets and rooms (gta).
    #[arg(long, value_enum)]
    pub preset: PresetArg,
    /// Number of videos (split 70/15/15 into train/val/test unless --split is given).
    #[arg(long, default_value_t = 8)]
    pub videos: usize,
    /// Frames per video.
    #[arg(long, default_value_t = 96)]
    pub frames: u32,
    /// Frame size, WIDTHxHEIGHT.
    #[arg(long, default_value = "320x240")]
    pub size: String,
    /// Frames per second.
    #[arg(long, default_value_t = 15.0)]
    pub fps: f64,
    /// Random seed: the same seed and options give byte-identical output.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output layout.
    #[arg(long, value_enum, default_value = "native")]
    pub layout: OutLayoutArg,
    /// Put every video in this one split instead of train/val/test.
    #[arg(long)]
    pub split: Option<String>,
    /// A named scripted scene instead of random ones.
    #[arg(long, value_enum)]
    pub scene: Option<SceneArg>,
    /// With --scene: only every N-th video of each split plays it, the others are ordinary random scenes.
    #[arg(long)]
    pub scene_every: Option<usize>,
    /// Simulate depth-sensor noise, quantisation and missing values in the written depth (the preset's default sensor).
    #[arg(long, conflicts_with = "sensor")]
    pub sensor_noise: bool,
    /// A depth-sensor model for the written depth: ideal (exact), structured-light, stereo or tof (docs/formats.md, "Sensor models"); mixed (one of the three realistic models per video); or a comma-separated mix such as ideal,mixed, each entry equally likely per video.
    #[arg(long, value_name = "KIND[,KIND…]", value_parser = parse_sensor)]
    pub sensor: Option<SensorValue>,
    /// The colour camera's shutter time in seconds (at most one frame interval): moving things and camera motion blur along their simulated paths. Needs a --sensor with a colour camera (structured-light, stereo, tof or mixed); 0 or absent = no blur.
    #[arg(long, value_name = "SECONDS")]
    pub shutter: Option<f64>,
    /// Which scene generator draws the videos' content.
    #[arg(long, value_enum, default_value_t = ScenesArg::V2)]
    pub scenes: ScenesArg,
    /// Write a frozen benchmark's test sets instead (psg4d-sim-v1: docs/benchmark.md) into OUT/<set>, with OUT/benchmark.json; takes only --preset and --out.
    #[arg(long, value_name = "NAME", conflicts_with_all = ["videos", "frames", "size", "fps", "seed", "layout", "split", "scene", "scene_every", "sensor_noise", "sensor", "shutter", "scenes"])]
    pub benchmark: Option<String>,
    /// Destination folder (created).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Subcommand)]
pub enum BenchCommand {
    /// The paper's Table 2 (RGB-D rows #4-#7: 3DSGG, PSG4DFormer/t, /d and
    /// the full model; then the same four on ground-truth tubes): trains
    /// each relation model on the train split and scores the test split.
    Table(TableArgs),
    /// Scores one model on every set of a frozen benchmark (psg4d simulate
    /// --benchmark; docs/benchmark.md): stage-1 PQ, things, stuff, VPQ, IDF1,
    /// HOTA and per-class recall, and with a pipeline folder R@K/mR@K under
    /// the three protocols; one table, written as suite.md and suite.json.
    Suite(SuiteArgs),
    /// The robot on unseen robot scenes: simulates each scene (drink-drop
    /// and the negatives drink-keep, drink-table, walk-by) at each seed,
    /// runs the pipeline and the offline planner, and says per video what
    /// the robot did and whether it was right: on a drop, picking up the
    /// dropped bottle because a dropping relation lies on its track within
    /// the true drop (temporal IoU ≥ 0.5); otherwise never picking up litter.
    Robot(RobotArgs),
    /// Reads every frame pair of a robot recording (colour and depth
    /// decoded) and reports frame pairs per second, against reading the
    /// file's bytes alone (what `cat BAG > /dev/null` does) in the same run.
    Read(ReadArgs),
}

#[derive(clap::Args)]
pub struct ReadArgs {
    /// The recording (rosbag2 .mcap/.db3 or its folder, ROS 1 .bag).
    pub bag: PathBuf,
    /// Runs of each measurement (the best is reported).
    #[arg(long, default_value_t = 3)]
    pub repeat: usize,
    #[command(flatten)]
    pub opts: BagArgs,
}

#[derive(clap::Args)]
pub struct RobotArgs {
    /// A pipeline folder (default: the shipped demo model, found as `psg4d demo` finds it).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Simulator seeds, one video of each scene per seed (keep them off
    /// every seed a model was trained or chosen on).
    #[arg(long, value_delimiter = ',', default_value = "901,902,903,904,905")]
    pub seeds: Vec<u64>,
    /// Scenes (default: all four robot scenes).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub scenes: Vec<SceneArg>,
    /// Frames per video (15 fps; the drop comes at about 80 % of the video).
    #[arg(long, default_value_t = 150)]
    pub frames: u32,
    /// The agent's window.
    #[arg(long, default_value = "5s")]
    pub window: String,
    /// The agent's relation score threshold (default: its own); several
    /// (comma-separated) judge the same predictions at each, for choosing
    /// one on validation seeds.
    #[arg(long, value_delimiter = ',')]
    pub min_score: Vec<f64>,
    /// Where the videos, predicted graphs, robot.md and robot.json go.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(clap::Args)]
pub struct SuiteArgs {
    /// A stage-1 model folder, or a pipeline folder (relation model with stage 1 in seg/).
    #[arg(long)]
    pub model: PathBuf,
    /// The folder `psg4d simulate --benchmark` wrote (with benchmark.json).
    #[arg(long)]
    pub benchmark: PathBuf,
    /// Where suite.md and suite.json go (default: BENCHMARK/scores/<model folder name>).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Subcommand)]
pub enum TrainCommand {
    /// Stage 1 (dual ResNet + SA-Gate + Mask2Former) on a dataset's train
    /// split, validated on its val split each epoch.
    Seg(SegArgs),
    /// Stage 2: the relation model on a stage-1 model's tubes (train split),
    /// validated by R@K on the val split each epoch. The run folder is a
    /// complete model for `psg4d infer` (the stage-1 model is copied into seg/).
    Rel(RelArgs),
    /// Both stages in one go: stage 1 into OUT/seg, then the relation model into OUT.
    Pipeline(PipelineArgs),
}

#[derive(Clone, Copy, PartialEq, ValueEnum)]
pub enum VariantArg {
    Full,
    NoDepth,
}

/// The input modality of stage 1.
#[derive(Clone, Copy, PartialEq, ValueEnum)]
pub enum ModalityArg {
    Rgbd,
    Cloud,
    /// The cloud model's name before: still accepted, with a note.
    #[value(hide = true)]
    Points,
}

impl ModalityArg {
    /// Whether this is the cloud model; `points` says on stderr that it is
    /// now called `cloud`.
    pub fn is_cloud(self) -> bool {
        if self == ModalityArg::Points {
            eprintln!("note: --modality points is now called --modality cloud");
        }
        self != ModalityArg::Rgbd
    }
}

#[derive(clap::Args)]
pub struct AgentArgs {
    /// A scene-graph .json file, or a native video folder holding scene_graph.json.
    #[arg(long)]
    pub graph: PathBuf,
    /// Window length, e.g. 30s.
    #[arg(long, default_value = "30s")]
    pub window: String,
    /// Frames per second of the graph (default: the graph's own fps).
    #[arg(long)]
    pub fps: Option<f64>,
    /// Model name sent to the LLM server (`--model` is an older name for it).
    #[arg(long, alias = "model", default_value = "default")]
    pub llm_model: String,
    #[command(flatten)]
    pub opts: AgentOpts,
}

/// What the robot bridge needs besides the scene graph.
#[derive(clap::Args, Clone)]
pub struct AgentOpts {
    /// Who chooses: the offline rule planner, or an LLM (falls back to the rules).
    #[arg(long, value_enum, default_value = "rules")]
    pub planner: PlannerArg,
    /// Base URL of an OpenAI-compatible server, e.g. http://127.0.0.1:8080/v1 (default: $PSG4D_LLM_URL).
    #[arg(long)]
    pub llm_url: Option<String>,
    /// Environment variable holding the API key.
    #[arg(long, default_value = "PSG4D_LLM_KEY")]
    pub api_key_env: String,
    /// Per-request timeout, seconds.
    #[arg(long, default_value_t = 30.0)]
    pub timeout: f64,
    /// Retries on 429, 5xx and timeouts.
    #[arg(long, default_value_t = 2)]
    pub retries: u32,
    /// Sampling temperature.
    #[arg(long, default_value_t = 0.2)]
    pub temperature: f64,
    /// Longest reply, tokens.
    #[arg(long, default_value_t = 256)]
    pub max_tokens: u32,
    /// Messages of earlier windows kept in the conversation.
    #[arg(long, default_value_t = 6)]
    pub memory: usize,
    /// The opening prompt (default: the paper's).
    #[arg(long)]
    pub opening: Option<String>,
    /// Action list (default: the built-in crates/psg4d-agent/config/actions.json).
    #[arg(long)]
    pub actions: Option<PathBuf>,
    /// Planner rules (default: the built-in crates/psg4d-agent/config/planner.json).
    #[arg(long)]
    pub rules: Option<PathBuf>,
    /// Where actions go: `-` (stdout), a file (appended), or `unix:PATH` (a socket).
    #[arg(long, default_value = "-")]
    pub emit: String,
    /// JSONL transcript of every exchange with timings.
    #[arg(long)]
    pub transcript: Option<PathBuf>,
    /// Relations scoring below this are not read by the agent (default:
    /// the threshold chosen on the robot scenes' validation seeds, docs/agent.md).
    #[arg(long)]
    pub min_score: Option<f64>,
}

#[derive(Clone, Copy, PartialEq, ValueEnum)]
pub enum PlannerArg {
    Rules,
    Llm,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum PresetArg {
    Hoi,
    Gta,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum OutLayoutArg {
    Native,
    Gta,
    Hoi,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum SceneArg {
    /// The paper's robot demo: a person drinks from a bottle, drops it and walks away (gta).
    DrinkDrop,
    /// A negative: the person drinks and walks away carrying the bottle (gta).
    DrinkKeep,
    /// A negative: the person drinks and puts the bottle on a table (gta).
    DrinkTable,
    /// A negative: a bottle stands on a table and a person walks past (gta).
    WalkBy,
    /// The four robot scenes in turn, by video index (gta).
    Robot,
}

impl SceneArg {
    pub fn scene(self) -> psg4d_sim::Scene {
        use psg4d_sim::Scene;
        match self {
            SceneArg::DrinkDrop => Scene::DrinkDrop,
            SceneArg::DrinkKeep => Scene::DrinkKeep,
            SceneArg::DrinkTable => Scene::DrinkTable,
            SceneArg::WalkBy => Scene::WalkBy,
            SceneArg::Robot => Scene::Robot,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
pub enum UpsampleArg {
    /// Each pixel takes its nearest mask cell.
    Nearest,
    /// Bilinear interpolation of the logits, as Mask2Former's inference.
    Bilinear,
}

impl UpsampleArg {
    pub fn get(self) -> psg4d_model::stage1::MaskUpsample {
        match self {
            UpsampleArg::Nearest => psg4d_model::stage1::MaskUpsample::Nearest,
            UpsampleArg::Bilinear => psg4d_model::stage1::MaskUpsample::Bilinear,
        }
    }
}

/// A parsed `--sensor` value, with the text it was given.
#[derive(Clone)]
pub struct SensorValue {
    pub text: String,
    pub choice: psg4d_sim::sensor::SensorChoice,
}

fn parse_sensor(s: &str) -> Result<SensorValue, String> {
    Ok(SensorValue {
        text: s.to_string(),
        choice: psg4d_sim::sensor::parse_choice(s)?,
    })
}

#[derive(Clone, Copy, Default, ValueEnum)]
pub enum ScenesArg {
    /// The first generator: objects, episodes and acts follow the video's index (datasets written before v2 became the default reproduce with it).
    V1,
    /// Drawn from the seed (the default): hoi tables of 3 to 8 objects dealt from a per-split deck, episode kinds and gta rotations from each video's own stream; cameras, lights and proportions drawn per video.
    #[default]
    V2,
    /// v2's compositions with v1's fixed camera, light and proportions.
    V2Compositions,
    /// v1's compositions with v2's drawn cameras, lights and proportions.
    V2Appearance,
}

impl From<ScenesArg> for psg4d_sim::Scenes {
    fn from(s: ScenesArg) -> Self {
        match s {
            ScenesArg::V1 => psg4d_sim::Scenes::V1,
            ScenesArg::V2 => psg4d_sim::Scenes::V2,
            ScenesArg::V2Compositions => psg4d_sim::Scenes::V2Compositions,
            ScenesArg::V2Appearance => psg4d_sim::Scenes::V2Appearance,
        }
    }
}

#[derive(Subcommand)]
pub enum EvalCommand {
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
pub struct EvalArgs {
    /// Ground truth: a dataset (any layout), a folder of scene-graph files, or one file.
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// Predictions: a folder of <video_id>.json or <video_id>/scene_graph.json, a .json or a .jsonl file.
    #[arg(long)]
    pub pred: Option<PathBuf>,
    /// Scoring rules.
    #[arg(long, value_enum, default_value = "psg4d")]
    pub protocol: ProtocolArg,
    /// K values, comma-separated [default: 20,50,100; 10,20,50 for vidvrd].
    #[arg(long, value_delimiter = ',')]
    pub k: Option<Vec<usize>>,
    /// Write the report as JSON (the documented shape, percentages unrounded).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Evaluate only shard i of n (0-based; videos sorted by id, every n-th).
    #[arg(long)]
    pub shard: Option<String>,
    /// Where a shard writes its partial counts (required with --shard).
    #[arg(long)]
    pub partial: Option<PathBuf>,
    /// Read a ground-truth dataset leniently: skip and report missing frames, unknown predicates and spans past the end.
    #[arg(long)]
    pub lenient: bool,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum ProtocolArg {
    /// The paper's: vIoU > 0.5 on both tubes, soft temporal recall (docs/formats.md 3.1).
    Psg4d,
    /// OpenPVSG's test script, reproduced exactly (docs/formats.md 3.2).
    Pvsg,
    /// The PSG4D repository's metric.py: span-restricted vIoU, greedy one-to-one, mAP (docs/formats.md 3.4).
    Vidvrd,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum FromLayout {
    /// PSG4D-GTA (sailvos3d.json + SAIL-VOS 3D frames).
    Gta,
    /// PSG4D-HOI (psg4d_hoi.json + HOI4D frames).
    Hoi,
    /// A robot recording (rosbag2 MCAP or SQLite3, ROS 1 bag), written as one native video folder (`convert` only).
    Rosbag,
}

#[derive(clap::Args)]
pub struct InfoArgs {
    /// A dataset folder (native, PSG4D-GTA or PSG4D-HOI), a scene-graph .json file, a model folder, or a robot recording (rosbag2 .mcap/.db3 or its folder, ROS 1 .bag).
    pub path: PathBuf,
    #[command(flatten)]
    pub bag: BagArgs,
}

/// How to read a robot recording (rosbag2 MCAP or SQLite3, ROS 1 bag)
/// where a command takes a video.
#[derive(clap::Args, Clone)]
pub struct BagArgs {
    /// The colour image topic (sensor_msgs/Image or CompressedImage); chosen automatically when the recording has one colour stream.
    #[arg(long, value_name = "TOPIC")]
    pub rgb_topic: Option<String>,
    /// The depth image topic (16UC1/mono16 millimetres, 32FC1 metres, or compressedDepth); chosen automatically when there is one.
    #[arg(long, value_name = "TOPIC")]
    pub depth_topic: Option<String>,
    /// The colour camera's sensor_msgs/CameraInfo topic (default: the one named most like the colour topic).
    #[arg(long, value_name = "TOPIC")]
    pub info_topic: Option<String>,
    /// Colour and depth whose header stamps differ by more than this many milliseconds are not a frame pair.
    #[arg(long, value_name = "MS", default_value_t = 20.0)]
    pub sync_tolerance: f64,
    /// The colour camera's intrinsics, for a recording without CameraInfo.
    #[arg(long, value_name = "FX,FY,CX,CY")]
    pub intrinsics: Option<String>,
    /// Metres per count of 16-bit depth images (default: the recording's own Depth Units for a RealSense recording, else 0.001, millimetres).
    #[arg(long, value_name = "METRES")]
    pub depth_unit: Option<f64>,
    /// With --camera-frame: camera poses from /tf and /tf_static, the camera frame's pose in this frame at each frame's stamp (without them every frame has the identity pose).
    #[arg(long, value_name = "FRAME", requires = "camera_frame")]
    pub world_frame: Option<String>,
    /// The colour camera's tf frame (its optical frame: +X right, +Y down, +Z forward).
    #[arg(long, value_name = "FRAME", requires = "world_frame")]
    pub camera_frame: Option<String>,
}

impl Default for BagArgs {
    /// The command line's defaults.
    fn default() -> Self {
        BagArgs {
            rgb_topic: None,
            depth_topic: None,
            info_topic: None,
            sync_tolerance: 20.0,
            intrinsics: None,
            depth_unit: None,
            world_frame: None,
            camera_frame: None,
        }
    }
}

impl BagArgs {
    /// The reader's options, with the arguments checked.
    pub fn options(&self) -> anyhow::Result<psg4d_data::ros::video::BagOptions> {
        let intrinsics = match &self.intrinsics {
            None => None,
            Some(s) => {
                let v: Vec<f64> = s
                    .split(',')
                    .map(|x| x.trim().parse::<f64>())
                    .collect::<Result<_, _>>()
                    .map_err(|_| {
                        anyhow::anyhow!("--intrinsics {s:?}: expected four numbers fx,fy,cx,cy")
                    })?;
                match v.as_slice() {
                    [fx, fy, cx, cy] if *fx > 0.0 && *fy > 0.0 => Some([*fx, *fy, *cx, *cy]),
                    _ => anyhow::bail!(
                        "--intrinsics {s:?}: expected four numbers fx,fy,cx,cy with fx, fy > 0"
                    ),
                }
            }
        };
        if !(self.sync_tolerance.is_finite() && self.sync_tolerance >= 0.0) {
            anyhow::bail!(
                "--sync-tolerance: expected milliseconds >= 0, got {}",
                self.sync_tolerance
            );
        }
        if let Some(u) = self.depth_unit {
            if !(u.is_finite() && u > 0.0) {
                anyhow::bail!("--depth-unit: expected metres per count > 0, got {u}");
            }
        }
        Ok(psg4d_data::ros::video::BagOptions {
            rgb_topic: self.rgb_topic.clone(),
            depth_topic: self.depth_topic.clone(),
            info_topic: self.info_topic.clone(),
            sync_tolerance: self.sync_tolerance / 1e3,
            intrinsics,
            depth_unit: self.depth_unit,
            world_frame: self.world_frame.clone(),
            camera_frame: self.camera_frame.clone(),
        })
    }
}

#[derive(clap::Args)]
pub struct ValidateArgs {
    /// A dataset folder or a scene-graph .json file.
    pub path: PathBuf,
    /// Skip and report missing frames, unknown predicates and spans past the end (a dataset's).
    #[arg(long)]
    pub lenient: bool,
}

#[derive(clap::Args)]
pub struct ConvertArgs {
    /// Layout of the source.
    #[arg(long, value_enum)]
    pub from: FromLayout,
    /// Source dataset folder, or the recording with --from rosbag.
    pub src: PathBuf,
    /// Destination folder (created).
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub data: DataOpts,
    #[command(flatten)]
    pub bag: BagArgs,
}

#[derive(clap::Args)]
pub struct PointsArgs {
    /// Dataset folder (native, PSG4D-GTA or PSG4D-HOI), or a robot recording (rosbag2 .mcap/.db3 or its folder, ROS 1 .bag).
    pub dataset: PathBuf,
    /// Video id (datasets; a recording is one video).
    #[arg(long)]
    pub video: Option<String>,
    #[command(flatten)]
    pub bag: BagArgs,
    /// Frames: `a..b` (a to b−1), `a..=b`, or one index; all by default.
    #[arg(long)]
    pub frames: Option<String>,
    /// Keep points closer than this depth λ (metres).
    #[arg(long, default_value_t = 20.0)]
    pub max_depth: f64,
    /// Voxel-grid downsampling with this edge (metres).
    #[arg(long)]
    pub voxel: Option<f64>,
    /// World coordinates instead of camera coordinates (+Z forward).
    #[arg(long)]
    pub world: bool,
    /// none, or official: the PSG4D repository's GTA preprocessing (the
    /// nearest 70 % of each frame's depths, frames wider than 10 m in the
    /// world dropped, every 10th point), so inputs match the paper's.
    #[arg(long, value_enum, default_value = "none")]
    pub filter: FilterArg,
    /// Destination folder (created).
    #[arg(long)]
    pub out: PathBuf,
}

/// `psg4d points --filter`.
#[derive(Clone, Copy, PartialEq, ValueEnum)]
pub enum FilterArg {
    None,
    Official,
}

#[derive(clap::Args)]
pub struct VizArgs {
    /// A native video folder (with camera.json and rgb/), a dataset with --id, or a robot recording (then --graph is needed).
    #[arg(long)]
    pub video: PathBuf,
    #[command(flatten)]
    pub bag: BagArgs,
    /// Video id inside a dataset (any layout) given as --video.
    #[arg(long)]
    pub id: Option<String>,
    /// Scene graph to draw (default: the video's ground truth).
    #[arg(long)]
    pub graph: Option<PathBuf>,
    /// Timeline rows at most.
    #[arg(long, default_value_t = 10)]
    pub rows: usize,
    /// Draw every k-th frame.
    #[arg(long, default_value_t = 1)]
    pub every: u32,
    /// Destination folder (created): frames/*.png and preview.gif.
    #[arg(long, required_unless_present = "rerun")]
    pub out: Option<PathBuf>,
    /// Also (or only) write a Rerun recording (`rerun out.rrd` opens it):
    /// images, panoptic ids, depth, the world point cloud, camera,
    /// centroid tracks and relations. Needs a build with `--features rerun`.
    #[arg(long, value_name = "OUT.rrd")]
    pub rerun: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct DemoArgs {
    /// Where to write the data and the pictures.
    #[arg(long, default_value = "psg4d-demo")]
    pub out: PathBuf,
    /// The model folder (default: the shipped `demo` model, looked up in
    /// $PSG4D_MODELS, then a models/ folder beside the executable or above
    /// it, then one in the working directory or above it).
    #[arg(long)]
    pub model: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct InferArgs {
    /// A relation run or model folder (config.json, model.safetensors, seg/).
    #[arg(long)]
    pub model: PathBuf,
    /// A native video folder, a dataset with --id, or a robot recording (rosbag2 .mcap/.db3 or its folder, ROS 1 .bag).
    #[arg(long)]
    pub video: PathBuf,
    #[arg(long)]
    pub id: Option<String>,
    #[command(flatten)]
    pub bag: BagArgs,
    /// The scene-graph file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write a Rerun recording of the video and the inferred graph.
    /// Needs a build with `--features rerun`.
    #[arg(long, value_name = "OUT.rrd")]
    pub rerun: Option<PathBuf>,
    /// Also write a ROS 2 recording (MCAP, CDR) of the input frames, the panoptic ids per frame and the scene graph, for ros2 bag play and Foxglove (docs/robots.md, "Results").
    #[arg(long, value_name = "OUT.mcap")]
    pub mcap: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct SegmentArgs {
    /// A model or run folder (config.json + model.safetensors).
    #[arg(long)]
    pub model: PathBuf,
    /// A native video folder, or a dataset with --id.
    #[arg(long)]
    pub video: PathBuf,
    #[arg(long)]
    pub id: Option<String>,
    /// Destination folder (created).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(clap::Args)]
pub struct ExampleDataArgs {
    /// Layout to write.
    #[arg(long, value_enum)]
    pub layout: FromLayout,
    /// Destination folder (created).
    #[arg(long)]
    pub out: PathBuf,
    /// For PSG4D-HOI: the tree the PSG4D code reads (HOI4D_release, transposed HOI4D_mask, mask_id / object_id) instead of the README's.
    #[arg(long)]
    pub official: bool,
}

#[derive(clap::Args)]
pub struct DoctorArgs {
    /// The dataset folder, or a robot recording (rosbag2 .mcap/.db3 or its folder, ROS 1 .bag).
    pub path: PathBuf,
    #[command(flatten)]
    pub bag: BagArgs,
}

#[derive(clap::Args)]
pub struct PrepareHoiArgs {
    /// The PSG4D-HOI root (with psg4d_hoi.json and HOI4D_release/).
    pub path: PathBuf,
    /// Only print the commands.
    #[arg(long)]
    pub dry_run: bool,
}

#[derive(clap::Args)]
pub struct TableArgs {
    /// Dataset with train, val and test splits.
    #[arg(long)]
    pub data: PathBuf,
    /// Stage-1 model: RGB-D for rows #4, #5, #7, or a point-cloud model
    /// (`train seg --modality cloud`) for rows #1–#3.
    #[arg(long)]
    pub seg: PathBuf,
    /// rgbd (rows #4–#7) or cloud (rows #1–#3); must match --seg.
    #[arg(long, value_enum, default_value = "rgbd")]
    pub modality: ModalityArg,
    /// Stage-1 model without depth (/d) for row #6 (without it, row #6 is left out).
    #[arg(long)]
    pub seg_no_depth: Option<PathBuf>,
    /// Relation config (as for `train rel --config`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Only these rows, e.g. 6,6* (default: all).
    #[arg(long, value_delimiter = ',')]
    pub rows: Vec<String>,
    /// Output folder: one run per row, the stage-1 cache, table.md, table.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Score on this dataset's test split instead (unseen simulator seeds):
    /// the rows train on --data as before; tables go to table.<folder name>.md/.json.
    #[arg(long)]
    pub test_data: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct SegArgs {
    /// Dataset (any layout) with train and val (or test) splits.
    #[arg(long)]
    pub data: PathBuf,
    /// Run folder: config.json, model.safetensors, optim.safetensors, state.json, metrics.jsonl.
    #[arg(long)]
    pub out: PathBuf,
    /// JSON with "model" (a SegConfig) and/or "train" (a TrainConfig); defaults to cpu_small().
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// full (RGB-D) or no-depth (the /d variant).
    #[arg(long, value_enum, default_value = "full")]
    pub variant: VariantArg,
    /// rgbd (dual ResNet + Mask2Former) or cloud (the DKNet-style sparse
    /// U-Net on clouds back-projected from the dataset's RGB-D; its config
    /// file's "model" is a CloudConfig, "train" a CloudTrainConfig).
    #[arg(long, value_enum, default_value = "rgbd")]
    pub modality: ModalityArg,
    /// Epochs (overrides the config).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Continue a killed run after its last finished epoch.
    #[arg(long)]
    pub resume: bool,
    /// Stop after this many epochs in this invocation (continue later with --resume).
    #[arg(long)]
    pub stop_after: Option<usize>,
    /// Torchvision ResNet weights (.safetensors or .pth) for both branches (needs "width": 1.0).
    #[arg(long)]
    pub pretrained: Option<PathBuf>,
    /// Start from this stage-1 model's weights (a model or run folder of the same architecture): fine-tuning.
    #[arg(long)]
    pub init: Option<PathBuf>,
    #[command(flatten)]
    pub data_opts: DataOpts,
}

#[derive(clap::Args)]
pub struct PipelineArgs {
    #[arg(long)]
    pub data: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
    /// Stage-1 config (as for `train seg --config`).
    #[arg(long)]
    pub seg_config: Option<PathBuf>,
    /// Relation config (as for `train rel --config`).
    #[arg(long)]
    pub rel_config: Option<PathBuf>,
    /// Stage 1: full (RGB-D) or no-depth (/d).
    #[arg(long, value_enum, default_value = "full")]
    pub seg_variant: VariantArg,
    /// Stage 2: full, no-temporal (/t) or sgg3d.
    #[arg(long, value_enum, default_value = "full")]
    pub variant: RelVariantArg,
    /// Continue killed runs.
    #[arg(long)]
    pub resume: bool,
    #[command(flatten)]
    pub data_opts: DataOpts,
}

/// Options of `psg4d train rel`.
#[derive(clap::Args, Clone)]
pub struct RelArgs {
    /// The stage-1 run or model folder whose tubes the relation model reads.
    #[arg(long)]
    pub seg: PathBuf,
    /// Dataset (any layout) with train and val (or test) splits.
    #[arg(long)]
    pub data: PathBuf,
    /// Run folder: config.json, model.safetensors, optim.safetensors, state.json, metrics.jsonl, seg/.
    #[arg(long)]
    pub out: PathBuf,
    /// JSON with "model" (a RelConfig) and/or "train" (a RelTrainConfig).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// full, no-temporal (/t) or sgg3d (the 3DSGG baseline).
    #[arg(long, value_enum, default_value = "full")]
    pub variant: RelVariantArg,
    /// Tubes the model trains on: predicted (stage 1, end to end),
    /// ground-truth, or both (the train videos twice, once with each; the
    /// val split is scored on predicted tubes).
    #[arg(long, value_enum, default_value = "predicted")]
    pub tubes: TubesArg,
    /// Where stage-1 outputs per video are cached (default: OUT/cache/TUBES;
    /// with --tubes both, the folder holding predicted/ and ground-truth/).
    #[arg(long)]
    pub cache: Option<PathBuf>,
    /// How predicted tubes inherit ground-truth relations: video (volume
    /// IoU ≥ 0.5 over the whole video, the paper's rule) or span (IoU ≥ 0.5
    /// over each relation's span). Overrides the config.
    #[arg(long, value_enum)]
    pub association: Option<AssociationArg>,
    /// Epochs (overrides the config).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Continue a killed run after its last finished epoch.
    #[arg(long)]
    pub resume: bool,
    /// Stop after this many epochs in this invocation.
    #[arg(long)]
    pub stop_after: Option<usize>,
    #[command(flatten)]
    pub data_opts: DataOpts,
}

#[derive(Clone, Copy, PartialEq, clap::ValueEnum)]
pub enum AssociationArg {
    Video,
    Span,
}

#[derive(Clone, Copy, PartialEq, clap::ValueEnum)]
pub enum RelVariantArg {
    Full,
    NoTemporal,
    Sgg3d,
}

#[derive(Clone, Copy, PartialEq, clap::ValueEnum)]
pub enum TubesArg {
    Predicted,
    GroundTruth,
    Both,
}

#[derive(clap::Args)]
pub struct RunArgs {
    /// A model folder for `psg4d infer` (relation run with seg/).
    #[arg(long)]
    pub model: PathBuf,
    /// The folder a camera fills (camera.json, rgb/NNNNNN.png, depth/NNNNNN.png, END at the end), a robot recording (rosbag2 .mcap/.db3 or its folder, ROS 1 .bag) played back, or `ros2`: the camera's topics live over DDS (--rgb-topic, --depth-topic, --info-topic), with the results published on /psg4d/*.
    #[arg(long)]
    pub source: PathBuf,
    /// Also write the input frames and every /psg4d/* result to this ROS 2 MCAP file (for ros2 bag play and Foxglove).
    #[arg(long, value_name = "OUT.mcap")]
    pub record: Option<PathBuf>,
    /// With --source ros2: the ROS 2 domain id (default: $ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    pub domain: Option<u16>,
    /// With --source ros2: colour frames held while the pipeline is busy; older ones are dropped (counted) so the newest frame wins.
    #[arg(long, default_value_t = 4)]
    pub queue: usize,
    /// Frame rate (default: camera.json's fps, or the recording's stamps).
    #[arg(long)]
    pub fps: Option<f64>,
    /// With a recording: play it at the rate it was recorded (by header stamps) instead of as fast as possible.
    #[arg(long)]
    pub realtime: bool,
    #[command(flatten)]
    pub bag: BagArgs,
    /// Window length, e.g. 30s.
    #[arg(long, default_value = "30s")]
    pub window: String,
    /// End the stream when no frame arrives for this long, e.g. 10s.
    #[arg(long, default_value = "10s")]
    pub idle: String,
    /// Model name sent to the LLM server.
    #[arg(long, default_value = "default")]
    pub llm_model: String,
    /// Also write each window's scene graph here (window_<k>.json).
    #[arg(long)]
    pub graphs: Option<PathBuf>,
    #[command(flatten)]
    pub opts: AgentOpts,
}

/// A duration such as `30s`, `2min` or `45` (seconds).
pub fn parse_seconds(s: &str, what: &str) -> anyhow::Result<f64> {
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
        _ => anyhow::bail!("{what}: expected a positive duration such as 30s, got {s:?}"),
    }
}

#[derive(clap::Args)]
pub struct CalibrateArgs {
    /// A stage-1 run or model folder (for a relation model, its seg/);
    /// with --rel-tau, the relation model's folder.
    #[arg(long)]
    pub model: PathBuf,
    /// Dataset (any layout) holding the videos to calibrate on.
    #[arg(long)]
    pub data: PathBuf,
    /// The split to calibrate on (never the one you report).
    #[arg(long, default_value = "val")]
    pub split: String,
    /// Only the first N videos of the split.
    #[arg(long)]
    pub videos: Option<usize>,
    /// Class-score thresholds to try.
    #[arg(long, value_delimiter = ',', default_value = "0.3,0.4,0.5,0.6,0.7")]
    pub scores: Vec<f32>,
    /// Mask-overlap thresholds to try.
    #[arg(long, value_delimiter = ',', default_value = "0.6,0.7,0.8,0.9")]
    pub overlaps: Vec<f32>,
    /// Ways to bring the mask logits (a quarter of the input size) to the
    /// frame's size to try: nearest, bilinear (default: the model's own).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub upsample: Vec<UpsampleArg>,
    /// Tracker mode: re-identification cosines to try (with the model's
    /// own thresholds; any tracker list switches to this mode, scored by
    /// HOTA, then IDF1).
    #[arg(long, value_delimiter = ',')]
    pub reid_cos: Vec<f32>,
    /// Tracker mode: re-identification windows to try, seconds (0: off).
    #[arg(long, value_delimiter = ',')]
    pub reid_window: Vec<f32>,
    /// Tracker mode: largest speeds of the 3D gate to try, m/s.
    #[arg(long, value_delimiter = ',')]
    pub max_speed: Vec<f32>,
    /// Relation mode: strengths τ of the per-predicate logit adjustment
    /// to try (0: none). Each predicate's frame logits are raised by
    /// τ · ln(the most frequent predicate's share / its own share) of the
    /// training split's relations, the relation model runs on stage 1's
    /// tubes of --split, and the τ with the best mean of R@20 and mR@20
    /// (paper protocol) wins.
    #[arg(long, value_delimiter = ',', conflicts_with_all = ["reid_cos", "reid_window", "max_speed"])]
    pub rel_tau: Vec<f32>,
    /// Relation mode: keep stage 1's tubes of the videos here, so a
    /// second calibration reads them instead of recomputing (default: a
    /// temporary folder, removed afterwards).
    #[arg(long)]
    pub cache: Option<PathBuf>,
    /// Store the best setting in the model folder's config.json.
    #[arg(long)]
    pub write: bool,
    /// Also write every trial as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    #[command(flatten)]
    pub data_opts: DataOpts,
}
