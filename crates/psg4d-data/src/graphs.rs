//! Scene graphs by video id from a dataset, a folder of scene-graph files,
//! a single scene-graph file or a JSON-lines file: the inputs of evaluation.

use crate::error::{DataError, Result};
use crate::native::video_dir_name;
use crate::video::Dataset;
use psg4d_core::{parse_scene_graph, SceneGraph4D};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Where scene graphs come from; each is read on demand.
pub enum GraphSource {
    /// A dataset in any layout (ground truth with tubes).
    Dataset(Box<dyn Dataset>),
    /// Files by video id: `<id>.json` or `<id>/scene_graph.json`.
    Files(BTreeMap<String, PathBuf>),
    /// Graphs already parsed (a single file or JSON lines).
    Parsed(BTreeMap<String, SceneGraph4D>),
}

fn parse_file(path: &Path) -> Result<SceneGraph4D> {
    let bytes = psg4d_core::io::read_limited(path, psg4d_core::io::max_json_bytes())
        .map_err(|e| DataError::io(path, e))?;
    parse_scene_graph(&bytes, path).map_err(|e| {
        let text = String::from_utf8_lossy(&bytes);
        if text.contains("NaN") || text.contains("Infinity") {
            DataError::invalid(path, format!("{e} (the file holds NaN or Infinity, which JSON cannot represent: scores must be finite numbers)"))
        } else {
            e.into()
        }
    })
}

impl GraphSource {
    /// Opens `path`: a dataset folder, a folder of scene-graph files, a
    /// `.json` scene graph or a `.jsonl` file of scene graphs.
    pub fn open(path: &Path) -> Result<Self> {
        Self::open_with(path, crate::ReadOptions::default())
    }

    /// Opens `path`, reading a dataset with `options` (`--lenient`).
    pub fn open_with(path: &Path, options: crate::ReadOptions) -> Result<Self> {
        if path.is_dir() {
            if crate::detect_layout(path).is_some() {
                return Ok(GraphSource::Dataset(crate::open_dataset_with(
                    path, None, options,
                )?));
            }
            let mut files = BTreeMap::new();
            let entries = std::fs::read_dir(path).map_err(|e| DataError::io(path, e))?;
            let mut list: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
            list.sort();
            for p in list {
                let candidate = if p.is_dir() {
                    let f = p.join("scene_graph.json");
                    f.is_file().then_some(f)
                } else {
                    (p.extension().is_some_and(|e| e == "json")).then(|| p.clone())
                };
                let Some(file) = candidate else { continue };
                let stem = if p.is_dir() {
                    p.file_name()
                } else {
                    p.file_stem()
                };
                let id = stem
                    .and_then(|s| s.to_str())
                    .unwrap_or_default()
                    .replace("__", "/");
                if let Some(prev) = files.insert(id.clone(), file.clone()) {
                    return Err(DataError::invalid(
                        &file,
                        format!(
                            "duplicate video id {id:?}: also given by {}",
                            prev.display()
                        ),
                    ));
                }
            }
            if files.is_empty() {
                return Err(DataError::invalid(path, "no scene graphs: expected <video_id>.json or <video_id>/scene_graph.json files, or a dataset"));
            }
            return Ok(GraphSource::Files(files));
        }
        let mut graphs = BTreeMap::new();
        if path.extension().is_some_and(|e| e == "jsonl") {
            let bytes = psg4d_core::io::read_limited(path, psg4d_core::io::max_json_bytes())
                .map_err(|e| DataError::io(path, e))?;
            let text = String::from_utf8(bytes).map_err(|e| {
                DataError::invalid(
                    path,
                    format!(
                        "not UTF-8 text (invalid byte at offset {})",
                        e.utf8_error().valid_up_to()
                    ),
                )
            })?;
            for (n, line) in text
                .lines()
                .enumerate()
                .filter(|(_, l)| !l.trim().is_empty())
            {
                let g = parse_scene_graph(line.as_bytes(), path)
                    .map_err(|e| DataError::invalid(path, format!("line {}: {e}", n + 1)))?;
                if graphs.contains_key(&g.video_id) {
                    return Err(DataError::invalid(
                        path,
                        format!("line {}: duplicate video id {:?}", n + 1, g.video_id),
                    ));
                }
                graphs.insert(g.video_id.clone(), g);
            }
        } else {
            let g = parse_file(path)?;
            graphs.insert(g.video_id.clone(), g);
        }
        Ok(GraphSource::Parsed(graphs))
    }

    /// Video ids, sorted.
    pub fn ids(&self) -> Vec<String> {
        let mut ids = match self {
            GraphSource::Dataset(d) => d.video_ids(),
            GraphSource::Files(f) => f.keys().cloned().collect(),
            GraphSource::Parsed(g) => g.keys().cloned().collect(),
        };
        ids.sort();
        ids
    }

    /// Whether `id` is present.
    pub fn contains(&self, id: &str) -> bool {
        match self {
            GraphSource::Dataset(d) => d.video_ids().iter().any(|v| v == id),
            GraphSource::Files(f) => f.contains_key(id),
            GraphSource::Parsed(g) => g.contains_key(id),
        }
    }

    /// The graph of video `id`, with tubes.
    pub fn load(&self, id: &str) -> Result<SceneGraph4D> {
        match self {
            GraphSource::Dataset(d) => d.scene_graph(id, true),
            GraphSource::Files(f) => {
                let path = f
                    .get(id)
                    .ok_or_else(|| DataError::invalid(Path::new(id), "no such video"))?;
                let g = parse_file(path)?;
                if g.video_id != id && video_dir_name(&g.video_id) != video_dir_name(id) {
                    return Err(DataError::invalid(
                        path,
                        format!(
                            "video_id: expected {id:?} (from the file name), found {:?}",
                            g.video_id
                        ),
                    ));
                }
                Ok(g)
            }
            GraphSource::Parsed(g) => g
                .get(id)
                .cloned()
                .ok_or_else(|| DataError::invalid(Path::new(id), "no such video")),
        }
    }
}
