//! The point model as the relation model's stage 1: tracked point tubes
//! with feature tubes (mean U-Net features over each segment's sites),
//! feature tubes and 3D centroids for ground-truth point tubes, and the
//! ground truth as point masks over each frame's cloud.

use super::config::CloudConfig;
use super::data::frame_points;
use super::infer::segment_cloud_video;
use super::model::CloudModel;
use crate::engine::run_folder::{RunFolder, RunKind};
use crate::tracker::{TrackOut, TrackerConfig};
use crate::tubes::TubeMaker;
use crate::{ModelError, Result};
use candle_core::{DType, Device};
use candle_nn::VarBuilder;
use psg4d_core::{Mask, SceneGraph4D, Vocabulary};
use std::path::Path;

/// The cloud model's settings at inference: tracking. Run folders keep
/// them in their `"train"` section, beside the settings training used.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct CloudSettings {
    pub tracker: TrackerConfig,
}

/// A point-cloud stage 1 with its tracker settings.
pub struct CloudStage1 {
    pub model: CloudModel,
    pub settings: CloudSettings,
}

impl CloudStage1 {
    /// From a cloud run or model folder.
    pub fn load(dir: &Path, dev: &Device) -> Result<Self> {
        let (model, settings) = load_cloud_model(dir, dev)?;
        Ok(CloudStage1 { model, settings })
    }
}

/// The cloud model of a run or model folder (`"format":
/// "psg4d-cloud-run"`), with its settings at inference.
pub fn load_cloud_model(dir: &Path, dev: &Device) -> Result<(CloudModel, CloudSettings)> {
    let run = RunFolder::expect(dir, RunKind::Cloud)?;
    let cfg: CloudConfig = run.section("model")?;
    cfg.validate()
        .map_err(|m| ModelError::invalid(&run.config_path(), format!("model: {m}")))?;
    let settings: CloudSettings = run.section_or_default("train")?;
    let wp = run.weights();
    crate::engine::checkpoint::check_safetensors(&wp)?;
    let bytes = std::fs::read(&wp).map_err(ModelError::io(&wp))?;
    let vb = VarBuilder::from_buffered_safetensors(bytes, DType::F32, dev)
        .map_err(ModelError::tensor(wp.display().to_string()))?;
    let model = CloudModel::new(&cfg, vb)
        .map_err(|e| ModelError::invalid(&wp, format!("weights do not match config.json ({e})")))?;
    Ok((model, settings))
}

impl TubeMaker for CloudStage1 {
    fn num_classes(&self) -> usize {
        self.model.cfg.num_classes
    }

    fn embed_dim(&self) -> usize {
        self.model.cfg.widths[0]
    }

    fn depth_scale(&self) -> f64 {
        self.model.cfg.max_depth
    }

    fn track(
        &self,
        video: &dyn psg4d_data::Video,
        vocab: &Vocabulary,
        each: &mut dyn FnMut(u32),
    ) -> Result<(SceneGraph4D, Vec<TrackOut>)> {
        crate::tubes::check_vocabulary("point", self.model.cfg.num_classes, vocab)?;
        segment_cloud_video(&self.model, video, vocab, &self.settings.tracker, each)
    }

    fn gt_tracks(
        &self,
        video: &dyn psg4d_data::Video,
        gt: &mut SceneGraph4D,
    ) -> Result<Vec<TrackOut>> {
        let t_n = gt.num_frames as usize;
        let d = self.embed_dim();
        let mut out: Vec<TrackOut> = gt
            .entities
            .iter()
            .map(|e| TrackOut {
                entity: e.clone(),
                features: vec![0f32; t_n * d],
                present: vec![false; t_n],
                dim: d,
            })
            .collect();
        let mut centroids: Vec<Vec<Option<[f64; 3]>>> = gt
            .entities
            .iter()
            .map(|e| vec![None; e.tube.len()])
            .collect();
        for t in 0..gt.num_frames {
            let here: Vec<(usize, usize, &psg4d_core::PointMask)> = gt
                .entities
                .iter()
                .enumerate()
                .filter_map(|(k, e)| {
                    let pos = e.tube.frames().iter().position(|&f| f == t)?;
                    match &e.tube.masks()[pos] {
                        Mask::Points(m) if m.area() > 0 => Some((k, pos, m)),
                        _ => None,
                    }
                })
                .collect();
            if here.is_empty() {
                continue;
            }
            let at = format!("video {}, frame {t}", video.id());
            let cloud = frame_points(video, t, &self.model.cfg)?;
            let (vox, _, o) = super::infer::run_cloud(&self.model, &cloud, &at)?;
            let feats: Vec<f32> = o
                .feats
                .flatten_all()
                .and_then(|f| f.to_vec1())
                .map_err(ModelError::tensor("point features"))?;
            for (k, pos, m) in here {
                let idx = m.indices();
                if idx.iter().any(|&i| i as usize >= cloud.len()) {
                    return Err(ModelError::Mismatch(format!(
                        "{at}: entity {} has point {} but the cloud has {} points (ground truth made with another depth limit?)",
                        gt.entities[k].id,
                        idx.iter().max().copied().unwrap_or(0),
                        cloud.len()
                    )));
                }
                let tu = t as usize;
                let row = &mut out[k].features[tu * d..(tu + 1) * d];
                let mut c = [0f64; 3];
                for &i in idx {
                    let s = vox.point_site[i as usize] as usize;
                    for (a, v) in row.iter_mut().zip(&feats[s * d..(s + 1) * d]) {
                        *a += v / idx.len() as f32;
                    }
                    for (ca, &p) in c.iter_mut().zip(&cloud.xyz[i as usize]) {
                        *ca += p as f64 / idx.len() as f64;
                    }
                }
                out[k].present[tu] = true;
                centroids[k][pos] = Some(c);
            }
        }
        for (e, c) in gt.entities.iter_mut().zip(centroids) {
            e.centroids = Some(c);
        }
        for (o, e) in out.iter_mut().zip(&gt.entities) {
            o.entity = e.clone();
        }
        Ok(out)
    }

    fn ground_truth(&self, ds: &dyn psg4d_data::Dataset, id: &str) -> Result<SceneGraph4D> {
        super::data::point_ground_truth(ds, id, &self.model.cfg)
    }
}
