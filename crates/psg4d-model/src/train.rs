//! Training and evaluation of stage 1: AdamW with warm-up and cosine decay,
//! gradient clipping, augmentation, atomic checkpoints every epoch, exact
//! resume, validation PQ / IDF1 (psg4d-eval) after each epoch, and the
//! resolved config and metrics (JSONL) in the run folder.

use crate::config::SegConfig;
use crate::data::{augment, batch, inputs, load, Sample};
use crate::infer::{panoptic, PanopticConfig};
use crate::mask2former::criterion::{batch_loss, LossWeights, Target};
use crate::optim::{learning_rate, AdamW};
use crate::seg::SegModel;
use crate::tracker::{tracks_graph, Segment, Tracker, TrackerConfig};
use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use psg4d_core::Rle;
use psg4d_data::Dataset;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// Optimisation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    pub epochs: usize,
    pub batch_size: usize,
    pub lr: f64,
    pub weight_decay: f64,
    pub warmup_steps: u64,
    pub clip: f64,
    pub seed: u64,
    /// Train on every k-th frame of each training video.
    pub frame_stride: u32,
    /// Validation videos evaluated each epoch (all frames).
    pub val_videos: usize,
    pub panoptic: PanopticConfig,
    pub tracker: TrackerConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            epochs: 8,
            batch_size: 4,
            lr: 1e-3,
            weight_decay: 0.05,
            warmup_steps: 50,
            clip: 1.0,
            seed: 0,
            frame_stride: 4,
            val_videos: 3,
            panoptic: PanopticConfig::default(),
            tracker: TrackerConfig::default(),
        }
    }
}

/// What the loop reports to its caller (for progress bars).
pub enum Event<'a> {
    Loaded {
        train: usize,
        val: usize,
        steps: u64,
    },
    Step {
        step: u64,
        loss: f32,
    },
    Epoch(&'a Value),
}

/// Errors as text with context.
pub type Res<T> = std::result::Result<T, String>;

pub(crate) fn ctx<E: std::fmt::Display>(what: &str) -> impl Fn(E) -> String + '_ {
    move |e| format!("{what}: {e}")
}

/// Writes bytes atomically.
fn atomic(path: &Path, bytes: &[u8]) -> Res<()> {
    psg4d_core::io::write_atomic(path, bytes).map_err(ctx(&path.display().to_string()))
}

fn save_tensors(path: &Path, map: &std::collections::HashMap<String, Tensor>) -> Res<()> {
    let tmp = psg4d_core::io::temp_path(path);
    candle_core::safetensors::save(map, &tmp).map_err(ctx(&tmp.display().to_string()))?;
    psg4d_core::io::commit(&tmp, path).map_err(ctx(&path.display().to_string()))
}

/// Checks a safetensors file's header against the file before any tensor
/// is read: the header length fits in the file, the header is JSON, every
/// tensor's dtype is known and its shape matches its byte range, and the
/// ranges follow one another from 0 without gap or overlap up to the end of
/// the file. Only the header is read (at most 100 MB, as the format allows).
/// Returns how many tensors and values the file holds.
pub fn check_safetensors(path: &Path) -> Res<TensorsInfo> {
    use std::io::Read;
    let err = |m: String| format!("{}: {m}", path.display());
    let mut f = std::fs::File::open(path).map_err(|e| err(e.to_string()))?;
    let len = f.metadata().map_err(|e| err(e.to_string()))?.len();
    let mut n8 = [0u8; 8];
    f.read_exact(&mut n8)
        .map_err(|_| err(format!("{len} bytes, too short for a safetensors header")))?;
    let n = u64::from_le_bytes(n8);
    if n > len - 8 || n > 100_000_000 {
        return Err(err(format!(
            "a header of {n} bytes does not fit in the {len}-byte file"
        )));
    }
    let mut header = vec![0u8; n as usize];
    f.read_exact(&mut header).map_err(|e| err(e.to_string()))?;
    let map: serde_json::Map<String, Value> = serde_json::from_slice(&header)
        .map_err(|e| err(format!("the header is not a JSON object ({e})")))?;
    let mut ranges = Vec::new();
    let mut values = 0u64;
    for (name, t) in &map {
        if name == "__metadata__" {
            continue;
        }
        let size = match t["dtype"].as_str() {
            Some("BOOL" | "U8" | "I8" | "F8_E4M3" | "F8_E5M2") => 1,
            Some("U16" | "I16" | "F16" | "BF16") => 2,
            Some("U32" | "I32" | "F32") => 4,
            Some("U64" | "I64" | "F64") => 8,
            other => return Err(err(format!("tensor {name}: unknown dtype {other:?}"))),
        };
        let shape: Option<Vec<u64>> = t["shape"]
            .as_array()
            .and_then(|a| a.iter().map(Value::as_u64).collect());
        let off: Option<Vec<u64>> = t["data_offsets"]
            .as_array()
            .and_then(|a| a.iter().map(Value::as_u64).collect());
        let (Some(shape), Some([a, b])) = (
            shape,
            off.as_deref()
                .map(|o| o.to_vec())
                .and_then(|o| <[u64; 2]>::try_from(o).ok()),
        ) else {
            return Err(err(format!(
                "tensor {name}: expected a \"shape\" of sizes and two \"data_offsets\""
            )));
        };
        let need = shape.iter().try_fold(size, |x: u64, &d| x.checked_mul(d));
        if b < a || need != Some(b - a) {
            return Err(err(format!(
                "tensor {name}: shape {shape:?} needs {} bytes but data_offsets [{a}, {b}] span {}",
                need.map_or("more than 2^64".into(), |x| x.to_string()),
                b as i128 - a as i128
            )));
        }
        ranges.push((a, b, name.as_str()));
        values += (b - a) / size;
    }
    ranges.sort();
    let mut at = 0;
    for (a, b, name) in &ranges {
        if *a != at {
            return Err(err(format!(
                "tensor {name} starts at byte {a} of the data, expected {at} (tensors follow one another without gap or overlap)"
            )));
        }
        at = *b;
    }
    let data = len - 8 - n;
    if at != data {
        return Err(err(format!(
            "header describes {at} bytes of tensor data, but the file holds {data}"
        )));
    }
    Ok(TensorsInfo {
        tensors: ranges.len(),
        values,
    })
}

/// What a checked safetensors file holds (see [`check_safetensors`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TensorsInfo {
    pub tensors: usize,
    pub values: u64,
}

/// The files a checkpoint replaces together: each epoch writes them under
/// a pending name first (see [`Checkpoint::save`]).
const CHECKPOINT_FILES: [&str; 3] = ["model.safetensors", "optim.safetensors", "metrics.jsonl"];

/// The pending name of checkpoint file `name` for `epoch`: `.NAME.epoch-E`.
fn pending(dir: &Path, name: &str, epoch: usize) -> PathBuf {
    dir.join(format!(".{name}.epoch-{epoch}"))
}

/// The epoch of a pending checkpoint file's name, with its final name.
fn parse_pending(name: &str) -> Option<(&'static str, usize)> {
    let rest = name.strip_prefix('.')?;
    CHECKPOINT_FILES.iter().find_map(|f| {
        let e = rest.strip_prefix(f)?.strip_prefix(".epoch-")?;
        e.bytes()
            .all(|b| b.is_ascii_digit())
            .then(|| e.parse().ok())
            .flatten()
            .map(|e| (*f, e))
    })
}

/// A run folder's checkpoint: `config.json`, `model.safetensors`,
/// `optim.safetensors`, `state.json` (the epoch they hold) and
/// `metrics.jsonl`. The folder is claimed (locked, temporary files of a
/// killed run removed) for as long as this lives.
///
/// An epoch's files are written under pending names, then `state.json`
/// is replaced (the commit), then the pending files are renamed into
/// place. A run killed at any moment resumes from a consistent epoch:
/// [`Checkpoint::open`] finishes the renames of a committed epoch and
/// deletes the pending files of an uncommitted one.
pub(crate) struct Checkpoint {
    dir: PathBuf,
    _claim: psg4d_core::io::OutputLock,
}

impl Checkpoint {
    /// Claims `dir` and brings it to a consistent epoch.
    pub fn open(dir: &Path) -> Res<Self> {
        let claim = psg4d_core::io::claim_output(dir).map_err(|e| e.to_string())?;
        let ck = Checkpoint {
            dir: dir.to_path_buf(),
            _claim: claim,
        };
        let committed = ck.saved_epoch()?;
        let mut found = Vec::new();
        for e in std::fs::read_dir(dir).map_err(ctx(&dir.display().to_string()))? {
            let e = e.map_err(ctx(&dir.display().to_string()))?;
            if let Some((name, epoch)) = parse_pending(&e.file_name().to_string_lossy()) {
                found.push((e.path(), name, epoch));
            }
        }
        for (path, name, epoch) in found {
            if Some(epoch) == committed {
                std::fs::rename(&path, dir.join(name)).map_err(ctx(&path.display().to_string()))?;
            } else {
                std::fs::remove_file(&path).map_err(ctx(&path.display().to_string()))?;
            }
        }
        Ok(ck)
    }

    /// The epoch `state.json` says is saved, if any.
    fn saved_epoch(&self) -> Res<Option<usize>> {
        let path = self.dir.join("state.json");
        if !path.is_file() {
            return Ok(None);
        }
        let st: Value = serde_json::from_str(
            &std::fs::read_to_string(&path).map_err(ctx(&path.display().to_string()))?,
        )
        .map_err(ctx(&path.display().to_string()))?;
        match st["epoch"].as_u64() {
            Some(e) => Ok(Some(e as usize)),
            None => Err(format!(
                "{}: epoch: expected the number of the saved epoch",
                path.display()
            )),
        }
    }

    /// Writes the resolved config; on `resume` with a saved state, first
    /// checks that the config matches the run's (only `train.epochs` may
    /// change) and loads weights and optimiser moments. Returns the first
    /// epoch to run.
    pub fn start(
        &self,
        config: &Value,
        resume: bool,
        vm: &mut VarMap,
        opt: &mut AdamW,
    ) -> Res<usize> {
        let out = &self.dir;
        let state_path = out.join("state.json");
        let cfg_path = out.join("config.json");
        let mut first_epoch = 0usize;
        if resume && state_path.is_file() {
            let have: Value = serde_json::from_str(
                &std::fs::read_to_string(&cfg_path).map_err(ctx("config.json"))?,
            )
            .map_err(ctx("config.json"))?;
            // The epoch count may change (train longer) and so may the
            // inference settings, which training does not use; everything
            // else must match.
            let strip = |v: &Value| {
                let mut t = v.clone();
                if let Some(o) = t.get_mut("train").and_then(|t| t.as_object_mut()) {
                    o.remove("epochs");
                    o.remove("infer");
                }
                t
            };
            if strip(&have) != strip(config) {
                return Err(format!(
                    "{}: the run was started with other options; resume with the same config",
                    cfg_path.display()
                ));
            }
            let st: Value = serde_json::from_str(
                &std::fs::read_to_string(&state_path).map_err(ctx("state.json"))?,
            )
            .map_err(ctx("state.json"))?;
            check_safetensors(&out.join("model.safetensors"))?;
            check_safetensors(&out.join("optim.safetensors"))?;
            vm.load(out.join("model.safetensors"))
                .map_err(ctx("model.safetensors"))?;
            let moments =
                candle_core::safetensors::load(out.join("optim.safetensors"), &Device::Cpu)
                    .map_err(ctx("optim.safetensors"))?;
            opt.load_state(moments, st["step"].as_u64().unwrap_or(0));
            first_epoch = st["epoch"].as_u64().unwrap_or(0) as usize + 1;
        } else {
            // A fresh run: nothing of an earlier run may be resumed later.
            for f in ["state.json", "metrics.jsonl"] {
                match std::fs::remove_file(out.join(f)) {
                    Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                        return Err(format!("{}: {e}", out.join(f).display()))
                    }
                    _ => {}
                }
            }
        }
        atomic(
            &cfg_path,
            serde_json::to_string_pretty(config)
                .map_err(ctx("config"))?
                .as_bytes(),
        )?;
        Ok(first_epoch)
    }

    /// Saves weights, optimiser moments and the metrics with this epoch's
    /// line under pending names, commits them by replacing `state.json`,
    /// then renames them into place.
    pub fn save(&self, epoch: usize, vm: &VarMap, opt: &AdamW, metrics: &Value) -> Res<()> {
        let out = &self.dir;
        let model = pending(out, CHECKPOINT_FILES[0], epoch);
        let tmp = psg4d_core::io::temp_path(&model);
        vm.save(&tmp).map_err(ctx("saving weights"))?;
        psg4d_core::io::commit(&tmp, &model).map_err(ctx(&model.display().to_string()))?;
        save_tensors(&pending(out, CHECKPOINT_FILES[1], epoch), &opt.state())?;
        let mut lines = match std::fs::read(out.join("metrics.jsonl")) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(e) => return Err(format!("{}: {e}", out.join("metrics.jsonl").display())),
        };
        lines.extend_from_slice(format!("{metrics}\n").as_bytes());
        atomic(&pending(out, CHECKPOINT_FILES[2], epoch), &lines)?;
        atomic(
            &out.join("state.json"),
            json!({"epoch": epoch, "step": opt.step})
                .to_string()
                .as_bytes(),
        )?;
        for name in CHECKPOINT_FILES {
            let p = pending(out, name, epoch);
            std::fs::rename(&p, out.join(name)).map_err(ctx(&p.display().to_string()))?;
        }
        Ok(())
    }
}

/// A model and its weights in a run or model folder (`config.json`,
/// `model.safetensors`), for inference: the weights are plain tensors, so
/// no autograd graph is built as frames run through it.
pub fn load_model(dir: &Path) -> Res<(SegModel, SegConfig)> {
    let dev = &Device::Cpu;
    let cp = dir.join("config.json");
    let text = std::fs::read_to_string(&cp).map_err(ctx(&cp.display().to_string()))?;
    let v: Value = serde_json::from_str(&text).map_err(ctx(&cp.display().to_string()))?;
    let cfg: SegConfig = serde_json::from_value(v.get("model").cloned().unwrap_or(Value::Null))
        .map_err(ctx(&format!("{}: model", cp.display())))?;
    let wp = dir.join("model.safetensors");
    check_safetensors(&wp)?;
    let bytes = std::fs::read(&wp).map_err(ctx(&wp.display().to_string()))?;
    let vb = VarBuilder::from_buffered_safetensors(bytes, DType::F32, dev)
        .map_err(|e| format!("{}: {e}", wp.display()))?;
    let model = SegModel::new(&cfg, vb)
        .map_err(|e| format!("{}: weights do not match config.json ({e})", wp.display()))?;
    Ok((model, cfg))
}

/// The network on frame `t` of a video (resized to the model's input).
pub fn forward_frame(
    model: &SegModel,
    video: &dyn psg4d_data::Video,
    t: u32,
) -> Res<crate::seg::SegOutput> {
    let dev = &Device::Cpu;
    let (rgb, depth) = inputs(video, t, &model.cfg).map_err(|e| e.to_string())?;
    let [ih, iw] = model.cfg.input_size;
    let r = Tensor::from_vec(rgb, (1, 3, ih, iw), dev).map_err(ctx("input"))?;
    let d = Tensor::from_vec(depth, (1, 2, ih, iw), dev).map_err(ctx("input"))?;
    model.forward_t(&r, &d, false).map_err(ctx("forward"))
}

/// Stage 1 on frame `t` of a video: panoptic segments at the video's
/// size with categories, scores, query embeddings and 3D centroids.
pub fn frame_segments(
    model: &SegModel,
    video: &dyn psg4d_data::Video,
    t: u32,
    vocab: &psg4d_core::Vocabulary,
    pcfg: &PanopticConfig,
) -> Res<Vec<Segment>> {
    let (h, w) = video.size();
    let is_stuff = |c: usize| vocab.category_name(c).is_some_and(|n| vocab.is_stuff(n));
    let out = forward_frame(model, video, t)?;
    let segs = panoptic(&out, 0, h as usize, w as usize, pcfg, &is_stuff)
        .map_err(ctx("post-processing"))?;
    let centroids = segment_centroids(video, t, &segs)?;
    Ok(segs
        .into_iter()
        .zip(centroids)
        .map(|(s, centroid)| {
            let bits: Vec<u8> = s.mask.iter().map(|&b| b as u8).collect();
            Segment {
                mask: Rle::encode_row_major(h, w, &bits).expect("size matches"),
                category: vocab.category_name(s.class).unwrap_or("?").to_string(),
                score: s.score,
                embedding: s.embedding,
                centroid,
            }
        })
        .collect())
}

/// Panoptic segments of every frame of a video, tracked into a scene
/// graph (entities only), with feature tubes.
pub fn segment_video(
    model: &SegModel,
    video: &dyn psg4d_data::Video,
    vocab: &psg4d_core::Vocabulary,
    pcfg: &PanopticConfig,
    tcfg: &TrackerConfig,
    each: &mut dyn FnMut(u32),
) -> Res<(psg4d_core::SceneGraph4D, Vec<crate::tracker::TrackOut>)> {
    let (h, w) = video.size();
    let mut tracker = Tracker::new(tcfg.clone());
    for t in 0..video.num_frames() {
        tracker.step(t, frame_segments(model, video, t, vocab, pcfg)?);
        each(t);
    }
    let tracks = tracker.finish(video.num_frames());
    Ok((
        tracks_graph(video.id(), video.num_frames(), h, w, vocab.clone(), &tracks),
        tracks,
    ))
}

/// Camera-frame 3D centroid of each segment of frame `t` from the video's
/// depth (`None` where the segment has no valid depth).
pub fn segment_centroids(
    video: &dyn psg4d_data::Video,
    t: u32,
    segs: &[crate::infer::PanopticSegment],
) -> Res<Vec<Option<[f64; 3]>>> {
    let depth = video.depth(t).map_err(|e| e.to_string())?;
    let proj = video.projection(t).map_err(|e| e.to_string())?;
    let mut labels = vec![0u32; depth.metres.len()];
    for (k, s) in segs.iter().enumerate() {
        for (l, &on) in labels.iter_mut().zip(&s.mask) {
            if on {
                *l = k as u32 + 1;
            }
        }
    }
    psg4d_geometry::label_centroids(&proj, &depth.metres, &labels, segs.len(), f64::INFINITY)
        .map_err(|e| format!("{}: frame {t}: {e}", video.id()))
}

/// Writes feature tubes as safetensors: `track_<id>.features` (`T×d`) and
/// `track_<id>.present` (`T`, 0/1).
pub fn save_features(path: &Path, tracks: &[crate::tracker::TrackOut]) -> Res<()> {
    let dev = Device::Cpu;
    let mut feats = std::collections::HashMap::new();
    for t in tracks {
        let n = t.present.len();
        feats.insert(
            format!("track_{}.features", t.entity.id),
            Tensor::from_vec(t.features.clone(), (n, t.dim), &dev).map_err(ctx("features"))?,
        );
        feats.insert(
            format!("track_{}.present", t.entity.id),
            Tensor::from_vec(
                t.present.iter().map(|&p| p as u8).collect::<Vec<_>>(),
                n,
                &dev,
            )
            .map_err(ctx("features"))?,
        );
    }
    save_tensors(path, &feats)
}

/// PQ (things, stuff, all), VPQ and IDF1 of the model on `ids`.
pub fn evaluate(
    model: &SegModel,
    ds: &dyn Dataset,
    ids: &[String],
    pcfg: &PanopticConfig,
    tcfg: &TrackerConfig,
) -> Res<Value> {
    let mut per = Vec::new();
    for id in ids {
        let video = ds.video(id).map_err(|e| e.to_string())?;
        let gt = ds.scene_graph(id, true).map_err(|e| e.to_string())?;
        let (pred, _) = segment_video(
            model,
            video.as_ref(),
            ds.vocabulary(),
            pcfg,
            tcfg,
            &mut |_| {},
        )?;
        per.push(psg4d_eval::stage1_video(&gt, Some(&pred)).map_err(|e| e.to_string())?);
    }
    Ok(psg4d_eval::Stage1Summary::from_videos(per.iter()).to_json())
}

/// Trains into `out` (a run folder); `resume` continues after the last
/// finished epoch; `stop_after` ends this invocation after that many epochs
/// (the schedule still spans all of them). Returns the last epoch's metrics.
#[allow(clippy::too_many_arguments)]
pub fn train_seg(
    ds: &dyn Dataset,
    train_ids: &[String],
    val_ids: &[String],
    mcfg: &SegConfig,
    tcfg: &TrainConfig,
    out: &Path,
    resume: bool,
    stop_after: Option<usize>,
    pretrained: Option<&Path>,
    report: &mut dyn FnMut(Event),
) -> Res<Value> {
    let dev = Device::Cpu;
    let config = json!({"format": "psg4d-seg-run", "version": 1, "model": mcfg, "train": tcfg, "train_videos": train_ids, "val_videos": val_ids});
    let mut vm = VarMap::new();
    let model = SegModel::new(mcfg, VarBuilder::from_varmap(&vm, DType::F32, &dev))
        .map_err(ctx("building the model"))?;
    crate::init::seeded_init(&vm, tcfg.seed).map_err(ctx("initialising"))?;
    if let Some(p) = pretrained {
        crate::backbone::import::load_torchvision(&vm, p)?;
    }
    let vars: Vec<(String, candle_core::Var)> = vm
        .data()
        .lock()
        .expect("lock")
        .iter()
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    let mut opt = AdamW::new(vars, tcfg.weight_decay);
    let ck = Checkpoint::open(out)?;
    let first_epoch = ck.start(&config, resume, &mut vm, &mut opt)?;
    let samples: Vec<Sample> =
        load(ds, train_ids, tcfg.frame_stride, mcfg).map_err(|e| e.to_string())?;
    let val: Vec<String> = val_ids.iter().take(tcfg.val_videos).cloned().collect();
    let per_epoch = samples.len().div_ceil(tcfg.batch_size) as u64;
    let total = per_epoch * tcfg.epochs as u64;
    report(Event::Loaded {
        train: samples.len(),
        val: val.len(),
        steps: total,
    });
    let mut last = Value::Null;
    let weights = LossWeights::default();
    let last_epoch = stop_after.map_or(tcfg.epochs, |n| (first_epoch + n).min(tcfg.epochs));
    for epoch in first_epoch..last_epoch {
        let t0 = std::time::Instant::now();
        // A shuffle and augmentation stream per epoch: a resumed run replays it exactly.
        let mut rng = psg4d_core::Rng::derive(tcfg.seed, epoch as u64);
        let mut order: Vec<usize> = (0..samples.len()).collect();
        for i in (1..order.len()).rev() {
            order.swap(i, rng.below(i + 1));
        }
        let mut sum = 0f64;
        for (bi, chunk) in order.chunks(tcfg.batch_size).enumerate() {
            let mut uni = || rng.f() as f32;
            let aug: Vec<Sample> = chunk
                .iter()
                .map(|&i| augment(&samples[i], mcfg, &mut uni))
                .collect();
            let refs: Vec<&Sample> = aug.iter().collect();
            let (r, d) = batch(&refs, mcfg, &dev).map_err(ctx("batch"))?;
            let [mh, mw] = mcfg.mask_size();
            let targets: Vec<Target> = aug
                .iter()
                .map(|s| {
                    Ok(Target {
                        labels: s.labels.clone(),
                        masks: Tensor::from_vec(s.masks.clone(), (s.labels.len(), mh, mw), &dev)?,
                    })
                })
                .collect::<candle_core::Result<_>>()
                .map_err(ctx("targets"))?;
            let outp = model.forward_t(&r, &d, true).map_err(ctx("forward"))?;
            let loss = batch_loss(&outp.predictions, &targets, &weights, tcfg.seed ^ opt.step)
                .map_err(ctx("loss"))?;
            let lv = loss.to_scalar::<f32>().map_err(ctx("loss"))?;
            if !lv.is_finite() {
                return Err(format!(
                    "epoch {epoch}, batch {bi}: the loss is {lv}; lower the learning rate"
                ));
            }
            let grads = loss.backward().map_err(ctx("backward"))?;
            let lr = learning_rate(tcfg.lr, opt.step, tcfg.warmup_steps, total);
            opt.step(&grads, lr, tcfg.clip).map_err(ctx("optimiser"))?;
            sum += lv as f64;
            report(Event::Step {
                step: opt.step,
                loss: lv,
            });
        }
        let train_s = t0.elapsed().as_secs_f64();
        let eval = evaluate(&model, ds, &val, &tcfg.panoptic, &tcfg.tracker)?;
        let m = json!({
            "epoch": epoch, "step": opt.step, "loss": sum / per_epoch.max(1) as f64,
            "val_pq": eval["pq"]["all"]["PQ"], "val_pq_things": eval["pq"]["things"]["PQ"], "val_pq_stuff": eval["pq"]["stuff"]["PQ"],
            "val_vpq": eval["vpq"]["all"]["PQ"], "val_idf1": eval["tracks"]["IDF1"],
            "train_seconds": train_s, "seconds": t0.elapsed().as_secs_f64(),
        });
        ck.save(epoch, &vm, &opt, &m)?;
        report(Event::Epoch(&m));
        last = m;
    }
    Ok(last)
}
