//! psg4d's results on ROS 2 topics (`psg4d_data::ros::results::Out`):
//! reliable writers keeping the last 5 (a reliable writer also serves
//! best-effort readers such as sensor-data subscribers), and
//! `/psg4d/panoptic_info` latched, so a viewer that joins late still gets
//! the id → category table.

use crate::{Node, Raw, RawWriter, Result};
use psg4d_data::ros::results::{Out, OutSink};

/// One writer per published topic, and how many messages each sent.
pub struct Publishers {
    writers: Vec<(Out, RawWriter, u64)>,
}

impl Publishers {
    pub fn new(node: &Node) -> Result<Self> {
        let mut writers = Vec::new();
        for o in Out::PUBLISHED {
            let qos = if o == Out::PanopticInfo {
                crate::latched_qos()
            } else {
                crate::reliable_qos(5)
            };
            writers.push((o, node.writer(o.topic(), o.msgtype(), &qos)?, 0));
        }
        Ok(Publishers { writers })
    }

    /// Messages sent on `out`'s topic.
    pub fn sent(&self, out: Out) -> u64 {
        self.writers.iter().find(|w| w.0 == out).map_or(0, |w| w.2)
    }
}

impl OutSink for Publishers {
    fn send(&mut self, out: Out, _stamp_ns: i64, cdr: &[u8]) -> psg4d_data::Result<()> {
        let Some(w) = self.writers.iter_mut().find(|w| w.0 == out) else {
            // The inputs are the camera's own topics: not republished.
            return Ok(());
        };
        w.1.write(Raw(cdr.to_vec()), None).map_err(|e| {
            psg4d_data::DataError::Sim(format!("publishing on {}: {e:?}", out.topic()))
        })?;
        w.2 += 1;
        Ok(())
    }
}
