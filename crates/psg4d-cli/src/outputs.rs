//! `psg4d run`'s results on ROS 2 topics: per frame `/psg4d/panoptic`
//! and `/psg4d/markers` (and, when recording, the input frames),
//! `/psg4d/panoptic_info` whenever the tracked entities change, and per
//! window `/psg4d/scene_graph` and `/psg4d/action`; to live DDS writers,
//! an MCAP file (`--record`), or both.

use crate::drive::Observer;
use anyhow::Result;
use psg4d_data::ros::mcap_write::cdr;
use psg4d_data::ros::results::{self, InfoEntity, McapOut, Out, OutSink, Seen};
use psg4d_data::Video;
use psg4d_model::pipeline::{Online, WindowGraph};
use std::collections::BTreeMap;

/// The frame id of frame `t`'s images.
pub type FrameIdOf<'a> = Box<dyn Fn(&dyn Video, u32) -> String + 'a>;

/// Where the results go.
pub struct Results<'a> {
    /// Live publishers (`--source ros2`).
    pub live: Option<&'a mut dyn OutSink>,
    /// `--record`: inputs and results.
    pub record: Option<McapOut>,
    pub vocab: psg4d_core::Vocabulary,
    /// The frame id of the source's images (`None`: the recording's own
    /// or [`results::FRAME_ID`]).
    pub frame_id: FrameIdOf<'a>,
    /// Entities of the id table: id → (category, score, last frame seen).
    /// Those not seen in the window that closed last are dropped at its
    /// close, so the table (and its message) stays bounded however long a
    /// stream runs.
    known: BTreeMap<u32, (String, f32, u32)>,
    last_stamp: i64,
    /// Each frame's receipt time (live), for the latency of its results.
    pub on_published: Option<Box<dyn FnMut(u32) + 'a>>,
    /// `--world-frame`: the recording gets each frame's camera pose in it.
    pub world_frame: Option<String>,
}

impl<'a> Results<'a> {
    pub fn new(
        live: Option<&'a mut dyn OutSink>,
        record: Option<McapOut>,
        vocab: psg4d_core::Vocabulary,
    ) -> Self {
        Results {
            live,
            record,
            vocab,
            frame_id: Box::new(|_, _| results::FRAME_ID.to_string()),
            known: BTreeMap::new(),
            last_stamp: 0,
            on_published: None,
            world_frame: None,
        }
    }

    fn send(&mut self, out: Out, stamp: i64, bytes: &[u8]) -> Result<()> {
        if let Some(l) = self.live.as_deref_mut() {
            l.send(out, stamp, bytes)?;
        }
        if let Some(r) = &mut self.record {
            r.send(out, stamp, bytes)?;
        }
        Ok(())
    }

    /// Finishes the recording, if any; returns its message count.
    pub fn finish(self) -> Result<Option<u64>> {
        Ok(match self.record {
            Some(r) => Some(r.finish()?),
            None => None,
        })
    }
}

/// Both sinks at once, for the shared encoders.
struct Both<'r, 'a>(&'r mut Results<'a>);

impl OutSink for Both<'_, '_> {
    fn send(&mut self, out: Out, stamp_ns: i64, cdr: &[u8]) -> psg4d_data::Result<()> {
        self.0
            .send(out, stamp_ns, cdr)
            .map_err(|e| psg4d_data::DataError::Sim(format!("{e:#}")))
    }
}

impl Observer for Results<'_> {
    fn frame(&mut self, video: &dyn Video, t: u32, online: &Online) -> Result<()> {
        if self.live.is_none() && self.record.is_none() {
            // Nowhere to send: decode and encode nothing.
            return Ok(());
        }
        let stamp = results::stamp(video, t);
        self.last_stamp = self.last_stamp.max(stamp);
        let frame_id = (self.frame_id)(video, t);
        let depth = video.depth(t)?;
        let cam = video.camera(t)?;
        let k = cam.intrinsics;
        let now = online.seen();
        let changed = now
            .iter()
            .any(|(id, cat, _, _)| self.known.get(id).map(|k| &k.0) != Some(cat));
        for (id, cat, score, _) in now {
            self.known.insert(*id, (cat.clone(), *score, t));
        }
        if self.record.is_some() {
            let rgb = video.rgb(t)?;
            let world = self.world_frame.clone();
            let pose = world.as_deref().map(|w| (w, &cam.camera_to_world));
            results::input_messages(&mut Both(self), stamp, &frame_id, &rgb, &depth, &k, pose)?;
        }
        if changed || t == 0 {
            let info: Vec<InfoEntity> = self
                .known
                .iter()
                .map(|(id, (c, s, _))| InfoEntity {
                    id: *id,
                    category: c.clone(),
                    score: Some(*s as f64),
                })
                .collect();
            let text = results::panoptic_info(&info, &self.vocab);
            self.send(Out::PanopticInfo, stamp, &cdr::string(&text))?;
        }
        let seen: Vec<Seen> = now
            .iter()
            .map(|(id, cat, _, mask)| Seen {
                id: *id,
                category: cat,
                mask,
            })
            .collect();
        results::frame_messages(&mut Both(self), stamp, &frame_id, &seen, &depth, &k)?;
        if let Some(f) = &mut self.on_published {
            f(t);
        }
        Ok(())
    }

    fn window(&mut self, wg: &WindowGraph, action: &psg4d_agent::ActionOut) -> Result<()> {
        if self.live.is_none() && self.record.is_none() {
            return Ok(());
        }
        self.known.retain(|_, k| k.2 >= wg.start);
        let stamp = self.last_stamp;
        let text = results::graph_json(&wg.graph)?;
        self.send(Out::SceneGraph, stamp, &cdr::string(&text))?;
        let a = serde_json::to_string(action)?;
        self.send(Out::Action, stamp, &cdr::string(&a))
    }
}
