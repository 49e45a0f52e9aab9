//! Run folders: atomic checkpoints every epoch with exact resume, and the
//! safetensors header check that runs before any weights are loaded.

use super::optim::AdamW;
use crate::error::{read_json, ModelError, Result};
use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use serde::Serialize;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// Writes bytes atomically.
pub(crate) fn atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    psg4d_core::io::write_atomic(path, bytes).map_err(ModelError::io(path))
}

pub(crate) fn save_tensors(
    path: &Path,
    map: &std::collections::HashMap<String, Tensor>,
) -> Result<()> {
    let tmp = psg4d_core::io::temp_path(path);
    candle_core::safetensors::save(map, &tmp)
        .map_err(ModelError::tensor(tmp.display().to_string()))?;
    psg4d_core::io::commit(&tmp, path).map_err(ModelError::io(path))
}

/// Replaces `vm`'s weights by those of the model in `dir` (fine-tuning,
/// `--init`): a run or model folder of `kind` whose `"model"` section
/// describes the architecture `ours`, the name aside.
pub fn init_from<C: Serialize + serde::de::DeserializeOwned>(
    vm: &mut VarMap,
    kind: super::RunKind,
    ours: &C,
    dir: &Path,
) -> Result<()> {
    let run = super::RunFolder::expect(dir, kind)?;
    let theirs: C = run.section("model")?;
    let (ours, theirs) = (json!(ours), json!(theirs));
    let differ: Vec<String> = ours
        .as_object()
        .into_iter()
        .flatten()
        .filter(|(k, x)| *k != "name" && theirs[k.as_str()] != **x)
        .map(|(k, x)| format!("{k} {x} here, {} there", theirs[k.as_str()]))
        .collect();
    if !differ.is_empty() {
        return Err(ModelError::invalid(
            &run.config_path(),
            format!(
                "model: --init needs the architecture being trained; differs in {}",
                differ.join(", ")
            ),
        ));
    }
    let weights = run.weights();
    check_safetensors(&weights)?;
    vm.load(&weights)
        .map_err(ModelError::tensor(weights.display().to_string()))
}

/// Checks a safetensors file's header against the file before any tensor
/// is read: the header length fits in the file, the header is JSON, every
/// tensor's dtype is known and its shape matches its byte range, and the
/// ranges follow one another from 0 without gap or overlap up to the end of
/// the file. Only the header is read (at most 100 MB, as the format allows).
/// Returns how many tensors and values the file holds.
pub fn check_safetensors(path: &Path) -> Result<TensorsInfo> {
    use std::io::Read;
    let err = |m: String| ModelError::invalid(path, m);
    let mut f = std::fs::File::open(path).map_err(ModelError::io(path))?;
    let len = f.metadata().map_err(ModelError::io(path))?.len();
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
    f.read_exact(&mut header).map_err(ModelError::io(path))?;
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
pub struct Checkpoint {
    dir: PathBuf,
    _claim: psg4d_core::io::OutputLock,
}

impl Checkpoint {
    /// Claims `dir` and brings it to a consistent epoch.
    pub fn open(dir: &Path) -> Result<Self> {
        let claim = psg4d_core::io::claim_output(dir)?;
        let ck = Checkpoint {
            dir: dir.to_path_buf(),
            _claim: claim,
        };
        let committed = ck.saved_epoch()?;
        let mut found = Vec::new();
        for e in std::fs::read_dir(dir).map_err(ModelError::io(dir))? {
            let e = e.map_err(ModelError::io(dir))?;
            if let Some((name, epoch)) = parse_pending(&e.file_name().to_string_lossy()) {
                found.push((e.path(), name, epoch));
            }
        }
        for (path, name, epoch) in found {
            if Some(epoch) == committed {
                std::fs::rename(&path, dir.join(name)).map_err(ModelError::io(&path))?;
            } else {
                std::fs::remove_file(&path).map_err(ModelError::io(&path))?;
            }
        }
        Ok(ck)
    }

    /// The epoch `state.json` says is saved, if any.
    fn saved_epoch(&self) -> Result<Option<usize>> {
        let path = self.dir.join("state.json");
        if !path.is_file() {
            return Ok(None);
        }
        let st = read_json(&path)?;
        match st["epoch"].as_u64() {
            Some(e) => Ok(Some(e as usize)),
            None => Err(ModelError::invalid(
                &path,
                "epoch: expected the number of the saved epoch",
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
    ) -> Result<usize> {
        let out = &self.dir;
        let state_path = out.join("state.json");
        let cfg_path = out.join("config.json");
        let mut first_epoch = 0usize;
        if resume && state_path.is_file() {
            let have = read_json(&cfg_path)?;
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
                return Err(ModelError::invalid(
                    &cfg_path,
                    "the run was started with other options; resume with the same config",
                ));
            }
            let st = read_json(&state_path)?;
            check_safetensors(&out.join("model.safetensors"))?;
            check_safetensors(&out.join("optim.safetensors"))?;
            vm.load(out.join("model.safetensors"))
                .map_err(ModelError::tensor("model.safetensors"))?;
            let moments =
                candle_core::safetensors::load(out.join("optim.safetensors"), &Device::Cpu)
                    .map_err(ModelError::tensor("optim.safetensors"))?;
            opt.load_state(moments, st["step"].as_u64().unwrap_or(0))
                .map_err(ModelError::tensor("optim.safetensors"))?;
            first_epoch = st["epoch"].as_u64().unwrap_or(0) as usize + 1;
        } else {
            // A fresh run: nothing of an earlier run may be resumed later.
            for f in ["state.json", "metrics.jsonl"] {
                match std::fs::remove_file(out.join(f)) {
                    Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                        return Err(ModelError::io(&out.join(f))(e))
                    }
                    _ => {}
                }
            }
        }
        atomic(
            &cfg_path,
            serde_json::to_string_pretty(config)
                .map_err(ModelError::json(&cfg_path, None))?
                .as_bytes(),
        )?;
        Ok(first_epoch)
    }

    /// Saves weights, optimiser moments and the metrics with this epoch's
    /// line under pending names, commits them by replacing `state.json`,
    /// then renames them into place.
    pub fn save<M: Serialize>(
        &self,
        epoch: usize,
        vm: &VarMap,
        opt: &AdamW,
        metrics: &M,
    ) -> Result<()> {
        let out = &self.dir;
        let model = pending(out, CHECKPOINT_FILES[0], epoch);
        let tmp = psg4d_core::io::temp_path(&model);
        vm.save(&tmp)
            .map_err(ModelError::tensor("saving weights"))?;
        psg4d_core::io::commit(&tmp, &model).map_err(ModelError::io(&model))?;
        save_tensors(&pending(out, CHECKPOINT_FILES[1], epoch), &opt.state())?;
        let mut lines = match std::fs::read(out.join("metrics.jsonl")) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(e) => return Err(ModelError::io(&out.join("metrics.jsonl"))(e)),
        };
        let line = serde_json::to_string(metrics)
            .map_err(ModelError::json(&out.join("metrics.jsonl"), None))?;
        lines.extend_from_slice(format!("{line}\n").as_bytes());
        atomic(&pending(out, CHECKPOINT_FILES[2], epoch), &lines)?;
        atomic(
            &out.join("state.json"),
            json!({"epoch": epoch, "step": opt.step})
                .to_string()
                .as_bytes(),
        )?;
        for name in CHECKPOINT_FILES {
            let p = pending(out, name, epoch);
            std::fs::rename(&p, out.join(name)).map_err(ModelError::io(&p))?;
        }
        Ok(())
    }
}
