//! The PSG-4D scene graph: entities with mask tubes, relations with spans.

use crate::points::PointMask;
use crate::rle::Rle;
use crate::span::Span;
use crate::tube::{Mask, MaskTube};
use crate::vocab::Vocabulary;
use serde::de::{self, MapAccess, SeqAccess, Visitor};
use serde::ser::{SerializeMap, SerializeSeq};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use serde_json::{Map, Value};
use std::fmt;

/// The `format` tag of a scene-graph file.
pub const SCENE_GRAPH_FORMAT: &str = "psg4d-scene-graph";
/// The schema version this crate reads and writes.
pub const SCENE_GRAPH_VERSION: u32 = 1;

/// What a video's masks index: image pixels or point-cloud points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Modality {
    Rgbd,
    Points,
}

/// A tracked entity: identity, category, mask tube.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Entity {
    pub id: u32,
    pub category: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub score: Option<f64>,
    #[serde(default)]
    pub tube: MaskTube,
    /// 3D centroid per tube frame (aligned with `tube.frames()`), camera
    /// coordinates in metres; `null` where depth gave none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub centroids: Option<Vec<Option<[f64; 3]>>>,
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

impl Entity {
    /// An entity without score or centroids.
    pub fn new(id: u32, category: impl Into<String>, tube: MaskTube) -> Self {
        Entity {
            id,
            category: category.into(),
            score: None,
            tube,
            centroids: None,
            extra: Map::new(),
        }
    }
}

/// A subject–predicate–object relation holding over one or more spans.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Relation {
    pub subject: u32,
    pub object: u32,
    pub predicate: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub score: Option<f64>,
    pub spans: Vec<Span>,
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

/// The optional field of a predicted relation that holds each span's own
/// score, one per span in span order (`RelInferConfig::span_scores`).
pub const SPAN_SCORES: &str = "span_scores";

impl Relation {
    /// Each span's own score, when the relation carries one per span
    /// ([`SPAN_SCORES`]); `None` when it has none or they do not fit.
    pub fn span_scores(&self) -> Option<Vec<f64>> {
        let a = self.extra.get(SPAN_SCORES)?.as_array()?;
        let v: Option<Vec<f64>> = a.iter().map(|x| x.as_f64()).collect();
        v.filter(|v| v.len() == self.spans.len())
    }

    /// A relation without score.
    pub fn new(subject: u32, object: u32, predicate: impl Into<String>, spans: Vec<Span>) -> Self {
        Relation {
            subject,
            object,
            predicate: predicate.into(),
            score: None,
            spans,
            extra: Map::new(),
        }
    }
}

/// `G = (M, O, R)` for one video, plus the video's shape and vocabulary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneGraph4D {
    format: FormatTag,
    version: VersionTag,
    pub video_id: String,
    pub num_frames: u32,
    pub height: u32,
    pub width: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fps: Option<f64>,
    pub modality: Modality,
    pub vocabulary: Vocabulary,
    #[serde(default)]
    pub entities: Vec<Entity>,
    #[serde(default)]
    pub relations: Vec<Relation>,
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

impl SceneGraph4D {
    /// An empty graph for a video of the given shape.
    pub fn new(
        video_id: impl Into<String>,
        num_frames: u32,
        height: u32,
        width: u32,
        modality: Modality,
        vocabulary: Vocabulary,
    ) -> Self {
        SceneGraph4D {
            format: FormatTag,
            version: VersionTag,
            video_id: video_id.into(),
            num_frames,
            height,
            width,
            fps: None,
            modality,
            vocabulary,
            entities: Vec::new(),
            relations: Vec::new(),
            extra: Map::new(),
        }
    }

    /// A graph of the same video, shape, modality and vocabulary with no
    /// entities or relations (an empty prediction for this ground truth).
    pub fn empty_like(&self) -> Self {
        SceneGraph4D::new(
            &self.video_id,
            self.num_frames,
            self.height,
            self.width,
            self.modality,
            self.vocabulary.clone(),
        )
    }

    /// The entity with `id`, if any.
    pub fn entity(&self, id: u32) -> Option<&Entity> {
        self.entities.iter().find(|e| e.id == id)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct FormatTag;

impl Serialize for FormatTag {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(SCENE_GRAPH_FORMAT)
    }
}

impl<'de> Deserialize<'de> for FormatTag {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        if s == SCENE_GRAPH_FORMAT {
            Ok(FormatTag)
        } else {
            Err(de::Error::custom(format!(
                "expected \"{SCENE_GRAPH_FORMAT}\", found {s:?}"
            )))
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct VersionTag;

impl Serialize for VersionTag {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_u32(SCENE_GRAPH_VERSION)
    }
}

impl<'de> Deserialize<'de> for VersionTag {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = u64::deserialize(d)?;
        if v == SCENE_GRAPH_VERSION as u64 {
            Ok(VersionTag)
        } else {
            Err(de::Error::custom(format!(
                "unsupported version {v}, this build reads version {SCENE_GRAPH_VERSION}"
            )))
        }
    }
}

// ---- mask tube (de)serialisation -------------------------------------------

struct MaskOut<'a>(&'a Mask, Option<&'a Map<String, Value>>);

impl Serialize for MaskOut<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self.0 {
            Mask::Pixels(rle) => {
                let extra = self.1.map_or(0, Map::len);
                let mut m = s.serialize_map(Some(2 + extra))?;
                m.serialize_entry("size", &rle.size())?;
                m.serialize_entry("counts", &rle.to_coco_string())?;
                if let Some(extra) = self.1 {
                    for (k, v) in extra {
                        m.serialize_entry(k, v)?;
                    }
                }
                m.end()
            }
            Mask::Points(p) => p.indices().serialize(s),
        }
    }
}

struct MasksOut<'a>(&'a MaskTube);

impl Serialize for MasksOut<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(Some(self.0.masks().len()))?;
        for (i, mask) in self.0.masks().iter().enumerate() {
            seq.serialize_element(&MaskOut(mask, self.0.mask_extra.get(&i)))?;
        }
        seq.end()
    }
}

impl Serialize for MaskTube {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(2 + self.extra.len()))?;
        m.serialize_entry("frames", self.frames())?;
        m.serialize_entry("masks", &MasksOut(self))?;
        for (k, v) in &self.extra {
            m.serialize_entry(k, v)?;
        }
        m.end()
    }
}

/// A mask as read: the mask and any unknown fields of its object.
struct MaskIn(Mask, Option<Map<String, Value>>);

#[derive(Deserialize)]
#[serde(untagged)]
enum CountsIn {
    Compressed(String),
    Runs(Vec<u32>),
}

impl<'de> Deserialize<'de> for MaskIn {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = MaskIn;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("an RLE object {\"size\": [h, w], \"counts\": \"…\"} or a list of point indices")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<MaskIn, A::Error> {
                let mut indices = Vec::with_capacity(seq.size_hint().unwrap_or(0));
                while let Some(i) = seq.next_element::<u32>()? {
                    indices.push(i);
                }
                Ok(MaskIn(Mask::Points(PointMask::from_raw(indices)), None))
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<MaskIn, A::Error> {
                let mut size: Option<[u32; 2]> = None;
                let mut counts: Option<CountsIn> = None;
                let mut extra = Map::new();
                while let Some(key) = map.next_key::<String>()? {
                    match key.as_str() {
                        "size" => size = Some(map.next_value()?),
                        "counts" => counts = Some(map.next_value()?),
                        _ => {
                            extra.insert(key, map.next_value()?);
                        }
                    }
                }
                let [h, w] = size.ok_or_else(|| de::Error::missing_field("size"))?;
                let rle = match counts.ok_or_else(|| de::Error::missing_field("counts"))? {
                    CountsIn::Compressed(s) => Rle::from_coco_string(h, w, &s),
                    CountsIn::Runs(r) => Rle::from_counts(h, w, r),
                }
                .map_err(|e| de::Error::custom(format!("counts: {e}")))?;
                let extra = (!extra.is_empty()).then_some(extra);
                Ok(MaskIn(Mask::Pixels(rle), extra))
            }
        }
        d.deserialize_any(V)
    }
}

#[derive(Deserialize)]
struct TubeIn {
    frames: Vec<u32>,
    masks: Vec<MaskIn>,
    #[serde(flatten)]
    extra: Map<String, Value>,
}

impl<'de> Deserialize<'de> for MaskTube {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let t = TubeIn::deserialize(d)?;
        if t.frames.len() != t.masks.len() {
            return Err(de::Error::custom(format!(
                "tube lists {} frames but {} masks; expected one mask per frame",
                t.frames.len(),
                t.masks.len()
            )));
        }
        let mut mask_extra = std::collections::BTreeMap::new();
        let mut masks = Vec::with_capacity(t.masks.len());
        for (i, MaskIn(mask, extra)) in t.masks.into_iter().enumerate() {
            if let Some(e) = extra {
                mask_extra.insert(i, e);
            }
            masks.push(mask);
        }
        let mut tube = MaskTube::from_parts_unchecked(t.frames, masks);
        tube.mask_extra = mask_extra;
        tube.extra = t.extra;
        Ok(tube)
    }
}
