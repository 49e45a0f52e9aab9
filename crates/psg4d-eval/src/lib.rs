//! Evaluation of PSG-4D predictions: R@K / mR@K (paper and OpenPVSG
//! protocols), volume and temporal IoU matching, 4D panoptic segmentation and
//! tracking metrics (`FORMATS.md` §3).
//!
//! Not built yet: this crate is a placeholder in the workspace map; the
//! evaluation issue fills it. The exact tube measures it will use already
//! live in `psg4d-core` (`MaskTube::volume_iou`, `temporal_iou`).
