//! Mask tubes from per-frame panoptic id images.

use crate::error::Result;
use crate::frame::PanopticMap;
use crate::video::Video;
use psg4d_core::{Mask, Rle, SceneGraph4D};
use std::collections::{BTreeMap, HashMap};

/// Pixels whose id matches no entity of the annotation.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct UnknownIds {
    /// id → (pixels, frames)
    pub ids: BTreeMap<u32, (u64, u32)>,
}

impl UnknownIds {
    /// Adds another count of unknown ids (pixels and frames add up).
    pub fn merge(&mut self, other: UnknownIds) {
        for (id, (px, fr)) in other.ids {
            let e = self.ids.entry(id).or_default();
            e.0 += px;
            e.1 += fr;
        }
    }

    /// A one-line summary for notes, or `None` when every pixel was known.
    pub fn summary(&self, video: &str) -> Option<String> {
        if self.ids.is_empty() {
            return None;
        }
        let list: Vec<String> = self
            .ids
            .iter()
            .map(|(id, (px, fr))| format!("{id} ({px} px in {fr} frames)"))
            .collect();
        Some(format!(
            "video {video}: mask ids not in the annotation's object list, treated as void: {}",
            list.join(", ")
        ))
    }
}

/// Adds frame `t` of a panoptic map to the graph's entity tubes.
pub fn add_frame(
    graph: &mut SceneGraph4D,
    index: &HashMap<u32, usize>,
    t: u32,
    map: &PanopticMap,
    unknown: &mut UnknownIds,
) -> Result<()> {
    let masks = Rle::encode_labels(map.height, map.width, &map.ids).expect("map sized by reader");
    for (id, rle) in masks {
        match index.get(&id) {
            Some(&i) => {
                graph.entities[i]
                    .tube
                    .push(t, Mask::Pixels(rle))
                    .expect("frames are added in order");
            }
            None => {
                let e = unknown.ids.entry(id).or_default();
                e.0 += rle.area();
                e.1 += 1;
            }
        }
    }
    Ok(())
}

/// Map from entity id to its index in `graph.entities`.
pub fn entity_index(graph: &SceneGraph4D) -> HashMap<u32, usize> {
    graph
        .entities
        .iter()
        .enumerate()
        .map(|(i, e)| (e.id, i))
        .collect()
}

/// Fills every entity's tube from the video's panoptic frames.
pub fn fill_tubes(graph: &mut SceneGraph4D, video: &dyn Video) -> Result<UnknownIds> {
    let index = entity_index(graph);
    let mut unknown = UnknownIds::default();
    for t in 0..video.num_frames() {
        let map = video.panoptic(t)?;
        add_frame(graph, &index, t, &map, &mut unknown)?;
    }
    Ok(unknown)
}

/// Sets pixels with unknown ids to void, so a written panoptic image agrees
/// with the scene graph.
pub fn clear_unknown(map: &mut PanopticMap, index: &HashMap<u32, usize>) {
    for id in &mut map.ids {
        if *id != 0 && !index.contains_key(id) {
            *id = 0;
        }
    }
}
