//! A run or model folder's `config.json`, read once and checked: its
//! `format` says which stage wrote it and its `version` which layout.

use crate::error::{read_json, ModelError, Result};
use serde::de::DeserializeOwned;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// Which stage a run folder holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunKind {
    /// Stage 1 (`"format": "psg4d-seg-run"`).
    Seg,
    /// The relation model, with stage 1 in `seg/` (`"psg4d-rel-run"`).
    Rel,
    /// The cloud stage 1 (`"psg4d-cloud-run"`; folders written before the
    /// rename say `"psg4d-points-run"`, which still reads).
    Cloud,
}

impl RunKind {
    /// The `format` tag of this kind.
    pub fn format(self) -> &'static str {
        match self {
            RunKind::Seg => "psg4d-seg-run",
            RunKind::Rel => "psg4d-rel-run",
            RunKind::Cloud => "psg4d-cloud-run",
        }
    }
}

/// The layout version this code reads and writes.
pub const RUN_VERSION: u64 = 1;

/// A run folder's checked `config.json`.
#[derive(Debug, Clone)]
pub struct RunFolder {
    pub dir: PathBuf,
    pub kind: RunKind,
    /// `config.json` as written.
    pub config: Value,
}

impl RunFolder {
    /// Reads `dir/config.json` and checks its `format` and `version`.
    pub fn open(dir: &Path) -> Result<Self> {
        let path = dir.join("config.json");
        let config = read_json(&path)?;
        let kind = match config["format"].as_str() {
            Some("psg4d-seg-run") => RunKind::Seg,
            Some("psg4d-rel-run") => RunKind::Rel,
            Some("psg4d-cloud-run" | "psg4d-points-run") => RunKind::Cloud,
            _ => {
                return Err(ModelError::invalid(
                    &path,
                    format!(
                        "format: expected \"psg4d-seg-run\", \"psg4d-rel-run\" or \"psg4d-cloud-run\", found {}",
                        config["format"]
                    ),
                ))
            }
        };
        if config["version"].as_u64() != Some(RUN_VERSION) {
            return Err(ModelError::invalid(
                &path,
                format!(
                    "version: expected {RUN_VERSION}, found {} (written by another psg4d?)",
                    config["version"]
                ),
            ));
        }
        Ok(RunFolder {
            dir: dir.to_path_buf(),
            kind,
            config,
        })
    }

    /// As [`RunFolder::open`], and the folder must hold `kind`.
    pub fn expect(dir: &Path, kind: RunKind) -> Result<Self> {
        let run = Self::open(dir)?;
        if run.kind != kind {
            return Err(ModelError::invalid(
                &run.config_path(),
                format!(
                    "format: expected {:?}, found {} (a {} model where a {} model is needed)",
                    kind.format(),
                    run.config["format"],
                    run.kind.stage(),
                    kind.stage()
                ),
            ));
        }
        Ok(run)
    }

    /// `dir/config.json`.
    pub fn config_path(&self) -> PathBuf {
        self.dir.join("config.json")
    }

    /// `dir/model.safetensors`.
    pub fn weights(&self) -> PathBuf {
        self.dir.join("model.safetensors")
    }

    /// Section `name` of the config as a `T`; an error naming the file and
    /// the section when it is missing or does not parse.
    pub fn section<T: DeserializeOwned>(&self, name: &str) -> Result<T> {
        let path = self.config_path();
        serde_json::from_value(self.config.get(name).cloned().unwrap_or(Value::Null))
            .map_err(ModelError::json(&path, Some(name)))
    }

    /// Section `name` as a `T`, or `T`'s default when the config has none.
    pub fn section_or_default<T: DeserializeOwned + Default>(&self, name: &str) -> Result<T> {
        crate::error::field(&self.config_path(), &self.config, name)
    }
}

impl RunKind {
    fn stage(self) -> &'static str {
        match self {
            RunKind::Seg => "stage-1",
            RunKind::Rel => "relation",
            RunKind::Cloud => "point-cloud stage-1",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn folder(config: &str) -> (tempfile::TempDir, PathBuf) {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("config.json");
        std::fs::write(&p, config).unwrap();
        (d, p)
    }

    #[test]
    fn format_and_version_are_checked() {
        let (d, p) = folder(r#"{"format": "psg4d-seg-run", "version": 1, "model": {}}"#);
        assert_eq!(RunFolder::open(d.path()).unwrap().kind, RunKind::Seg);
        assert_eq!(
            RunFolder::expect(d.path(), RunKind::Rel).unwrap_err().to_string(),
            format!("{}: format: expected \"psg4d-rel-run\", found \"psg4d-seg-run\" (a stage-1 model where a relation model is needed)", p.display())
        );
        let (d, p) = folder(r#"{"format": "psg4d-points-run", "version": 1}"#);
        assert_eq!(
            RunFolder::expect(d.path(), RunKind::Seg).unwrap_err().to_string(),
            format!("{}: format: expected \"psg4d-seg-run\", found \"psg4d-points-run\" (a point-cloud stage-1 model where a stage-1 model is needed)", p.display())
        );
        // The cloud model's format before the rename still reads.
        assert_eq!(RunFolder::open(d.path()).unwrap().kind, RunKind::Cloud);
        let (d, p) = folder(r#"{"format": "psg4d-rel-run", "version": 2}"#);
        assert_eq!(
            RunFolder::open(d.path()).unwrap_err().to_string(),
            format!(
                "{}: version: expected 1, found 2 (written by another psg4d?)",
                p.display()
            )
        );
        let (d, p) = folder(r#"{"model": {}}"#);
        assert_eq!(
            RunFolder::open(d.path()).unwrap_err().to_string(),
            format!(
                "{}: format: expected \"psg4d-seg-run\", \"psg4d-rel-run\" or \"psg4d-cloud-run\", found null",
                p.display()
            )
        );
    }
}
