//! The 3DSGG baseline (Wald et al., CVPR 2020) as the paper's Table 2 uses
//! it: a graph network over frame-level object nodes, no temporal
//! modelling. Each frame is its own graph: nodes are the object tokens,
//! edges the candidate pairs with features from their relative geometry.
//! Each round updates an edge from `[subject node, edge, object node]` and
//! a node from the mean of the messages of its edges (as subject and as
//! object); edges are then classified per frame. Its graph is every
//! co-occurring pair, in training as at inference (node updates average
//! over a node's edges, so a sampled training graph would not match).

use crate::nn::{LayerNorm, Mlp};
use crate::relation::tokens::PAIR_GEOM;
use crate::relation::{RelConfig, RelOutput};
use candle_core::{Module, Result, Tensor, D};
use candle_nn::{Linear, VarBuilder};

struct Round {
    edge: Mlp,
    node: Mlp,
}

pub struct Sgg3d {
    input: Linear,
    input_norm: LayerNorm,
    edge_in: Mlp,
    rounds: Vec<Round>,
    classifier: Mlp,
}

impl Sgg3d {
    /// The device of its variables.
    pub fn device(&self) -> &candle_core::Device {
        self.input.weight().device()
    }

    pub fn new(cfg: &RelConfig, vb: VarBuilder) -> Result<Self> {
        let d = cfg.hidden;
        Ok(Sgg3d {
            input: candle_nn::linear(cfg.input_dim(), d, vb.pp("input_proj"))?,
            input_norm: LayerNorm::new(d, vb.pp("input_norm"))?,
            edge_in: Mlp::new(&[PAIR_GEOM, d, d], vb.pp("edge_embed"))?,
            rounds: (0..cfg.gnn_rounds)
                .map(|i| {
                    Ok(Round {
                        edge: Mlp::new(&[3 * d, d, d], vb.pp(format!("gcn.{i}.edge_mlp")))?,
                        node: Mlp::new(&[d, d, d], vb.pp(format!("gcn.{i}.node_mlp")))?,
                    })
                })
                .collect::<Result<_>>()?,
            classifier: Mlp::new(&[d, d, cfg.num_predicates], vb.pp("rel_classifier"))?,
        })
    }

    pub fn forward(
        &self,
        x: &Tensor,
        present: &Tensor,
        pairs: &[(usize, usize)],
        pair_geom: &Tensor,
    ) -> Result<RelOutput> {
        let dev = x.device();
        let (n, _t, _) = x.dims3()?;
        let mut nodes = self.input_norm.forward(&self.input.forward(x)?)?;
        let co = pair_geom
            .narrow(D::Minus1, PAIR_GEOM - 1, 1)?
            .contiguous()?; // P×T×1
        let mut e = self.edge_in.forward(pair_geom)?.broadcast_mul(&co)?;
        let s: Vec<u32> = pairs.iter().map(|p| p.0 as u32).collect();
        let o: Vec<u32> = pairs.iter().map(|p| p.1 as u32).collect();
        let (si, oi) = (
            Tensor::new(s.as_slice(), dev)?,
            Tensor::new(o.as_slice(), dev)?,
        );
        // Edges per node and frame (as subject or object), for the mean.
        let deg = Tensor::zeros((n, pair_geom.dim(1)?, 1), candle_core::DType::F32, dev)?
            .index_add(&si, &co, 0)?
            .index_add(&oi, &co, 0)?;
        let deg = (deg + 1.0)?;
        for r in &self.rounds {
            let ns = nodes.index_select(&si, 0)?;
            let no = nodes.index_select(&oi, 0)?;
            e = (&e + r.edge.forward(&Tensor::cat(&[&ns, &e, &no], D::Minus1)?)?)?
                .broadcast_mul(&co)?;
            let msg = r.node.forward(&e)?.broadcast_mul(&co)?;
            let agg = nodes
                .zeros_like()?
                .index_add(&si, &msg, 0)?
                .index_add(&oi, &msg, 0)?
                .broadcast_div(&deg)?;
            nodes = (nodes + agg)?.broadcast_mul(&present.unsqueeze(2)?)?;
        }
        Ok(RelOutput {
            pair_logits: None,
            frame_logits: self.classifier.forward(&e)?,
        })
    }
}
