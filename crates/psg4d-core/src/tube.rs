//! Mask tubes: one mask per frame where an entity is visible, stored sparsely.

use crate::error::MaskError;
use crate::points::PointMask;
use crate::rle::Rle;
use serde_json::{Map, Value};
use std::collections::BTreeMap;

/// One frame's mask of an entity: pixels (RGB-D) or points (point clouds).
#[derive(Debug, Clone, PartialEq)]
pub enum Mask {
    Pixels(Rle),
    Points(PointMask),
}

impl Mask {
    /// Set pixels or points.
    pub fn area(&self) -> u64 {
        match self {
            Mask::Pixels(r) => r.area(),
            Mask::Points(p) => p.area(),
        }
    }

    /// Pixels or points in both masks.
    pub fn intersection_area(&self, other: &Mask) -> Result<u64, MaskError> {
        match (self, other) {
            (Mask::Pixels(a), Mask::Pixels(b)) => Ok(a.intersection_area(b)?),
            (Mask::Points(a), Mask::Points(b)) => Ok(a.intersection_area(b)),
            _ => Err(MaskError::KindMismatch),
        }
    }

    /// Pixels or points in either mask.
    pub fn union(&self, other: &Mask) -> Result<Mask, MaskError> {
        match (self, other) {
            (Mask::Pixels(a), Mask::Pixels(b)) => Ok(Mask::Pixels(a.union(b)?)),
            (Mask::Points(a), Mask::Points(b)) => Ok(Mask::Points(a.union(b))),
            _ => Err(MaskError::KindMismatch),
        }
    }

    /// Intersection over union (0 when both are empty).
    pub fn iou(&self, other: &Mask) -> Result<f64, MaskError> {
        let inter = self.intersection_area(other)?;
        let union = self.area() + other.area() - inter;
        Ok(if union == 0 {
            0.0
        } else {
            inter as f64 / union as f64
        })
    }
}

/// The masks of one entity over a video, indexed by frame, sparse: frames
/// where the entity is absent are not stored.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MaskTube {
    frames: Vec<u32>,
    masks: Vec<Mask>,
    /// Unknown fields of individual mask objects, kept for round trips.
    pub(crate) mask_extra: BTreeMap<usize, Map<String, Value>>,
    /// Unknown fields of the tube object.
    pub extra: Map<String, Value>,
}

/// Why a tube could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TubeError {
    #[error("{frames} frame indices but {masks} masks")]
    LengthMismatch { frames: usize, masks: usize },
    #[error("frame {frame} at position {position} does not come after frame {previous}")]
    Unsorted {
        position: usize,
        frame: u32,
        previous: u32,
    },
}

impl MaskTube {
    /// An empty tube.
    pub fn new() -> Self {
        Self::default()
    }

    /// Builds a tube from strictly increasing frame indices and their masks.
    pub fn from_parts(frames: Vec<u32>, masks: Vec<Mask>) -> Result<Self, TubeError> {
        if frames.len() != masks.len() {
            return Err(TubeError::LengthMismatch {
                frames: frames.len(),
                masks: masks.len(),
            });
        }
        if let Some(i) = frames.windows(2).position(|w| w[0] >= w[1]) {
            return Err(TubeError::Unsorted {
                position: i + 1,
                frame: frames[i + 1],
                previous: frames[i],
            });
        }
        Ok(Self::from_parts_unchecked(frames, masks))
    }

    /// Builds a tube without checking order; for readers that validate later.
    pub(crate) fn from_parts_unchecked(frames: Vec<u32>, masks: Vec<Mask>) -> Self {
        MaskTube {
            frames,
            masks,
            mask_extra: BTreeMap::new(),
            extra: Map::new(),
        }
    }

    /// Appends the mask of a frame after the last one stored.
    pub fn push(&mut self, frame: u32, mask: Mask) -> Result<(), TubeError> {
        if let Some(&previous) = self.frames.last() {
            if frame <= previous {
                return Err(TubeError::Unsorted {
                    position: self.frames.len(),
                    frame,
                    previous,
                });
            }
        }
        self.frames.push(frame);
        self.masks.push(mask);
        Ok(())
    }

    /// Stored frame indices, increasing.
    pub fn frames(&self) -> &[u32] {
        &self.frames
    }

    /// Stored masks, aligned with [`MaskTube::frames`].
    pub fn masks(&self) -> &[Mask] {
        &self.masks
    }

    /// `(frame, mask)` pairs in frame order.
    pub fn iter(&self) -> impl Iterator<Item = (u32, &Mask)> {
        self.frames.iter().copied().zip(self.masks.iter())
    }

    /// Number of stored frames.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether no frame is stored.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// The mask at `frame`, if stored.
    pub fn get(&self, frame: u32) -> Option<&Mask> {
        self.frames
            .binary_search(&frame)
            .ok()
            .map(|i| &self.masks[i])
    }

    /// Total pixels or points over all frames.
    pub fn volume(&self) -> u64 {
        self.masks.iter().map(Mask::area).sum()
    }

    /// Whether every stored mask is empty (or none is stored).
    pub fn is_void(&self) -> bool {
        self.masks.iter().all(|m| m.area() == 0)
    }

    /// `Σ_t |a_t ∩ b_t|` over frames stored in both tubes.
    pub fn volume_intersection(&self, other: &MaskTube) -> Result<u64, MaskError> {
        let (mut i, mut j, mut total) = (0, 0, 0u64);
        while i < self.frames.len() && j < other.frames.len() {
            match self.frames[i].cmp(&other.frames[j]) {
                std::cmp::Ordering::Less => i += 1,
                std::cmp::Ordering::Greater => j += 1,
                std::cmp::Ordering::Equal => {
                    total += self.masks[i].intersection_area(&other.masks[j])?;
                    i += 1;
                    j += 1;
                }
            }
        }
        Ok(total)
    }

    /// Volume IoU `Σ_t |a_t ∩ b_t| / Σ_t |a_t ∪ b_t|` (0 when the union is empty).
    pub fn volume_iou(&self, other: &MaskTube) -> Result<f64, MaskError> {
        let inter = self.volume_intersection(other)?;
        let union = self.volume() + other.volume() - inter;
        Ok(if union == 0 {
            0.0
        } else {
            inter as f64 / union as f64
        })
    }

    /// IoU of the two tubes' masks at `frame` (0 when neither has pixels there).
    pub fn frame_iou(&self, other: &MaskTube, frame: u32) -> Result<f64, MaskError> {
        match (self.get(frame), other.get(frame)) {
            (Some(a), Some(b)) => a.iou(b),
            _ => Ok(0.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn px(h: u32, w: u32, rows: &[&str]) -> Mask {
        let bits: Vec<u8> = rows
            .iter()
            .flat_map(|r| r.bytes().map(|b| (b == b'#') as u8))
            .collect();
        Mask::Pixels(Rle::encode_row_major(h, w, &bits).unwrap())
    }

    #[test]
    fn volume_iou_sums_over_frames() {
        let mut a = MaskTube::new();
        a.push(0, px(1, 4, &["##.."])).unwrap();
        a.push(2, px(1, 4, &["####"])).unwrap();
        let mut b = MaskTube::new();
        b.push(0, px(1, 4, &[".##."])).unwrap();
        b.push(1, px(1, 4, &["#..."])).unwrap();
        b.push(2, px(1, 4, &["##.."])).unwrap();
        // ∩: frame0 1, frame2 2 = 3; |a| = 6, |b| = 5; ∪ = 8.
        assert_eq!(a.volume_intersection(&b).unwrap(), 3);
        assert_eq!(a.volume_iou(&b).unwrap(), 3.0 / 8.0);
        assert_eq!(a.frame_iou(&b, 2).unwrap(), 0.5);
        assert_eq!(a.frame_iou(&b, 1).unwrap(), 0.0);
        assert_eq!(MaskTube::new().volume_iou(&MaskTube::new()).unwrap(), 0.0);
    }

    #[test]
    fn rejects_unsorted_frames_and_mixed_kinds() {
        let mut a = MaskTube::new();
        a.push(3, px(1, 1, &["#"])).unwrap();
        assert_eq!(
            a.push(3, px(1, 1, &["#"])).unwrap_err().to_string(),
            "frame 3 at position 1 does not come after frame 3"
        );
        let mut b = MaskTube::new();
        b.push(3, Mask::Points(PointMask::from_unsorted(vec![0])))
            .unwrap();
        assert_eq!(
            a.volume_iou(&b).unwrap_err().to_string(),
            "cannot compare a pixel mask with a point mask"
        );
        assert_eq!(
            MaskTube::from_parts(vec![1, 2], vec![]).unwrap_err(),
            TubeError::LengthMismatch {
                frames: 2,
                masks: 0
            }
        );
    }
}
