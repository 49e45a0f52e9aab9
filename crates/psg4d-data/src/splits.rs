//! Which videos train, validate and test: the official split lists when a
//! dataset carries them or the user names them, else the annotation's own
//! `split`, else a 70/15/15 rule — and always a sentence saying which.

use crate::error::{DataError, Result};
use crate::lenient::Skip;
use crate::video::{Dataset, Layout, Video};
use psg4d_core::{SceneGraph4D, Vocabulary};
use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

/// Official split lists, relative to a dataset root: HOI4D's 4D
/// segmentation lists and the PSG4D repository's SAIL-VOS 3D lists.
pub const OFFICIAL_LISTS: [&str; 5] = [
    "prepare_4Dseg/datalists/train_all.txt",
    "prepare_4Dseg/datalists/test_all.txt",
    "3d_seg/dataset/sailvos3d/train_list.txt",
    "3d_seg/dataset/sailvos3d/val_list.txt",
    "3d_seg/dataset/sailvos3d/test_list.txt",
];

/// The split a list file names: its stem without `_all` or `_list`
/// (`train_all.txt` → `train`).
pub fn split_name(path: &Path) -> String {
    let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("");
    stem.trim_end_matches("_all")
        .trim_end_matches("_list")
        .to_string()
}

/// The official lists present under `root`.
pub fn official_lists(root: &Path) -> Vec<PathBuf> {
    OFFICIAL_LISTS
        .iter()
        .map(|p| root.join(p))
        .filter(|p| p.is_file())
        .collect()
}

/// The video ids of a list file (one per line; blank lines and `#`
/// comments ignored), each checked against the dataset's ids. A line may
/// carry more than the id (HOI4D lists add fields after a space): the
/// first field is the id.
pub fn read_list(path: &Path, known: &[String]) -> Result<Vec<String>> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    let ids: HashSet<&str> = known.iter().map(String::as_str).collect();
    let mut seen = HashSet::new();
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let id = line.split_whitespace().next().unwrap_or(line);
        let id = id.trim_end_matches('/');
        if !ids.contains(id) {
            return Err(DataError::invalid(
                path,
                format!(
                    "line {}: video {id:?} is not in the dataset ({} videos, e.g. {:?})",
                    n + 1,
                    known.len(),
                    known.first().map(String::as_str).unwrap_or("")
                ),
            ));
        }
        if seen.insert(id) {
            out.push(id.to_string());
        }
    }
    Ok(out)
}

/// The 70/15/15 rule: videos in annotation order, the first 70 % train,
/// the next 15 % val, the rest test (at least one train video).
pub fn default_splits(ids: &[String]) -> BTreeMap<String, Vec<String>> {
    let n = ids.len();
    let train = ((n as f64 * 0.7).round() as usize).clamp(n.min(1), n);
    let val = ((n as f64 * 0.15).round() as usize).min(n - train);
    let mut out = BTreeMap::new();
    out.insert("train".to_string(), ids[..train].to_vec());
    out.insert("val".to_string(), ids[train..train + val].to_vec());
    out.insert("test".to_string(), ids[train + val..].to_vec());
    out
}

/// Where a dataset's splits came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SplitSource {
    /// Lists the user named (`--split-file`).
    Files,
    /// The annotation file's own `split`.
    Annotation,
    /// Official lists the dataset carries.
    Official,
    /// The 70/15/15 rule.
    Rule,
}

/// Splits for a dataset, where they came from, and a sentence saying so:
/// `files` (from `--split-file`) first, then the annotation's own splits,
/// then official lists found in the dataset, then the 70/15/15 rule.
pub fn resolve(
    ds: &dyn Dataset,
    files: &[PathBuf],
) -> Result<(BTreeMap<String, Vec<String>>, SplitSource, String)> {
    let ids = ds.video_ids();
    let from_lists = |lists: &[PathBuf]| -> Result<BTreeMap<String, Vec<String>>> {
        let mut out: BTreeMap<String, Vec<String>> = BTreeMap::new();
        for p in lists {
            let name = split_name(p);
            if out.contains_key(&name) {
                return Err(DataError::invalid(
                    p,
                    format!("a second list for split {name:?}"),
                ));
            }
            out.insert(name, read_list(p, &ids)?);
        }
        Ok(out)
    };
    let describe = |lists: &[PathBuf], m: &BTreeMap<String, Vec<String>>| {
        let parts: Vec<String> = lists
            .iter()
            .map(|p| {
                let name = split_name(p);
                format!("{name} {} ({})", m[&name].len(), p.display())
            })
            .collect();
        parts.join(", ")
    };
    if !files.is_empty() {
        let m = from_lists(files)?;
        let how = format!("splits from --split-file: {}", describe(files, &m));
        return Ok((m, SplitSource::Files, how));
    }
    if ds.splits().values().any(|v| !v.is_empty()) {
        return Ok((
            ds.splits().clone(),
            SplitSource::Annotation,
            "splits from the annotation file".into(),
        ));
    }
    let found = official_lists(ds.root());
    if !found.is_empty() {
        let m = from_lists(&found)?;
        let how = format!(
            "splits from the dataset's official lists: {}",
            describe(&found, &m)
        );
        return Ok((m, SplitSource::Official, how));
    }
    let m = default_splits(&ids);
    let how = format!(
        "no split in the annotation and no official list (e.g. {}): split by the 70/15/15 rule in annotation order: train {}, val {}, test {}",
        OFFICIAL_LISTS[0],
        m["train"].len(),
        m["val"].len(),
        m["test"].len()
    );
    Ok((m, SplitSource::Rule, how))
}

/// A dataset seen through other splits; everything else is the original's.
pub struct WithSplits {
    inner: Box<dyn Dataset>,
    splits: BTreeMap<String, Vec<String>>,
}

impl WithSplits {
    pub fn new(inner: Box<dyn Dataset>, splits: BTreeMap<String, Vec<String>>) -> Self {
        Self { inner, splits }
    }
}

impl Dataset for WithSplits {
    fn layout(&self) -> Layout {
        self.inner.layout()
    }
    fn root(&self) -> &Path {
        self.inner.root()
    }
    fn vocabulary(&self) -> &Vocabulary {
        self.inner.vocabulary()
    }
    fn splits(&self) -> &BTreeMap<String, Vec<String>> {
        &self.splits
    }
    fn video_ids(&self) -> Vec<String> {
        self.inner.video_ids()
    }
    fn video(&self, id: &str) -> Result<Box<dyn Video>> {
        self.inner.video(id)
    }
    fn scene_graph(&self, id: &str, tubes: bool) -> Result<SceneGraph4D> {
        self.inner.scene_graph(id, tubes)
    }
    fn notes(&self) -> Vec<String> {
        self.inner.notes()
    }
    fn skipped(&self) -> Vec<Skip> {
        self.inner.skipped()
    }
}

/// The ids training reads from a dataset at `path`: its `train` split
/// (required, non-empty) and its `val` split (`test` when there is no
/// `val`; empty when neither exists).
pub fn train_and_val(ds: &dyn Dataset, path: &Path) -> Result<(Vec<String>, Vec<String>)> {
    let splits = ds.splits();
    let train = splits.get("train").cloned().unwrap_or_default();
    let val = splits
        .get("val")
        .or_else(|| splits.get("test"))
        .cloned()
        .unwrap_or_default();
    if train.is_empty() {
        return Err(DataError::invalid(
            path,
            "splits: expected a non-empty \"train\" split",
        ));
    }
    Ok((train, val))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rule_and_names() {
        let ids: Vec<String> = (0..10).map(|i| format!("v{i}")).collect();
        let m = default_splits(&ids);
        assert_eq!(
            (m["train"].len(), m["val"].len(), m["test"].len()),
            (7, 2, 1)
        );
        assert_eq!(m["train"][0], "v0");
        assert_eq!(m["test"], vec!["v9".to_string()]);
        let one = default_splits(&ids[..1]);
        assert_eq!(one["train"].len(), 1);
        assert_eq!(split_name(Path::new("a/train_all.txt")), "train");
        assert_eq!(split_name(Path::new("a/val_list.txt")), "val");
        assert_eq!(split_name(Path::new("mine.txt")), "mine");
    }
}
